/*
 * hostlink.h - the board's end of the host link (docs/protocol.md §1): reads
 * frames from a UNIX stream socket one at a time, with any file descriptors that
 * came with them, and writes replies and events.  It knows framing and the frame
 * checks of §1 (size, type bits, command, payload length, negotiation); what a
 * command means is board.c's business.  Nothing here blocks: frames the socket
 * cannot take at once wait in a bounded queue per connection (struct hostlink_out),
 * and connections the board ends are finished by a struct hostlink_closer (their
 * last frames, then end of stream, then their input drained until the peer closes),
 * so a host that stops reading never stalls the board's one event loop.
 */
#ifndef TM3_HOSTLINK_H
#define TM3_HOSTLINK_H

#include <stddef.h>
#include <stdint.h>

#include "tm3_proto.h"

#define HOSTLINK_MAX_FDS 4
#define HOSTLINK_OUT_MAX (64u * 1024u) /* frame bytes a connection may leave queued (docs/protocol.md §1) */
#define HOSTLINK_END_MS 1000           /* an ended connection may still send this long (read and dropped) */
#define HOSTLINK_ENDING_MAX 256        /* connections being ended at once; beyond, newcomers wait in the backlog */

/* Frames a socket has not taken yet, back to back.  The first `head` bytes are the
 * rest of a frame partly sent; whole frames follow. */
struct hostlink_out {
    uint8_t *buf;
    size_t len, cap, head;
    int64_t since_ms; /* CLOCK_MONOTONIC ms when the queue last became non-empty or the socket last took from it */
    int overflow;     /* a frame did not fit under HOSTLINK_OUT_MAX: the host must go */
    int broken;       /* the socket refused bytes for good (EPIPE, reset) */
};

struct hostlink {
    int fd;                             /* -1 when no host is connected */
    uint8_t buf[TM3_MSG_MAX_BYTES];     /* the frame being read */
    size_t have;                        /* bytes of it read so far */
    struct tm3_msg_hdr hdr;             /* decoded once 16 bytes are in */
    int fds[HOSTLINK_MAX_FDS];          /* descriptors received with this frame */
    int nfds;
    int negotiated;                     /* a VERSION succeeded */
    struct hostlink_out out;            /* replies and events the socket has not taken */
};

/* A connection the board has ended: its queued frames go out, then its sending side
 * is shut; what the peer still sends is read and dropped until it closes, or
 * HOSTLINK_END_MS pass without progress; so it reads the board's last frame and a
 * clean end of stream, never a reset. */
struct hostlink_ending {
    int fd;
    struct hostlink_out out;
    int shut;         /* SHUT_WR done */
    int peer_eof;     /* the peer's input ended (its frames still go out) */
    int64_t until_ms; /* closed at this time whatever state it is in */
};

/* Every connection being ended, behind one epoll descriptor that a poll loop
 * watches (hostlink_closer_fd).  All zero is a valid empty set. */
struct hostlink_closer {
    struct hostlink_ending v[HOSTLINK_ENDING_MAX + 1]; /* one more: the host's own end always fits */
    unsigned n;
    int epfd, have_epfd;
};

enum hostlink_result {
    HOSTLINK_FRAME = 1,   /* a whole frame is in buf (hdr valid, payload at buf+16) */
    HOSTLINK_AGAIN = 0,   /* nothing more to read now */
    HOSTLINK_CLOSED = -1, /* the host closed between frames */
    HOSTLINK_BROKEN = -2, /* a framing error was answered; close the connection */
};

/* A request frame that passed the checks of hostlink_decode, its payload decoded. */
struct hostlink_req {
    uint16_t command; /* TM3_CMD_*, one of those with a request payload */
    union {
        struct tm3_version version;
        struct tm3_reg_read reg_read;
        struct tm3_reg_write reg_write;
        struct tm3_window_map window_map;
        struct tm3_window_unmap window_unmap;
        struct tm3_chip_info_req chip_info; /* CHIP_INFO and CHIP_ERROR */
        struct tm3_trace_req trace;
    } u;
};

/* Decode the 16 header bytes at p into *hdr: TM3_OK, or TM3_E_FRAME for a size
 * outside 16 .. TM3_MSG_MAX_BYTES.  Pure: no I/O. */
uint32_t hostlink_header(const uint8_t *p, struct tm3_msg_hdr *hdr);
/* Check a whole frame (hdr from hostlink_header, len payload bytes at payload) as
 * a request: type and reserved bits, command, payload length, then negotiation,
 * in that order; decode the payload into *req.  TM3_OK or the reply status.  Pure. */
uint32_t hostlink_decode(const struct tm3_msg_hdr *hdr, const uint8_t *payload, size_t len, int negotiated,
                         struct hostlink_req *req);

void hostlink_init(struct hostlink *h, int fd);
/* Read without blocking until a frame is complete.  Framing errors (bad size,
 * truncation) are answered here and return HOSTLINK_BROKEN. */
int hostlink_read(struct hostlink *h);
/* Forget the current frame (closing fds nobody took) to read the next one. */
void hostlink_next(struct hostlink *h);
/* Send a frame without blocking: header fields, payload.  What the socket does not
 * take now is queued.  Returns 0, or -1: the connection is broken (out.broken) or the
 * queue would pass HOSTLINK_OUT_MAX (out.overflow; the frame is not queued). */
int hostlink_send(struct hostlink *h, uint16_t id, uint16_t command, uint16_t type,
                  uint32_t status, const void *payload, size_t len);
/* Send what is queued, as far as the socket takes it now: 0, or -1 when broken. */
int hostlink_flush(struct hostlink *h);
/* Bytes queued and not yet taken by the socket. */
size_t hostlink_pending(const struct hostlink *h);
/* Forget the queued frames not yet begun (a frame partly sent stays, so the
 * stream stays framed); clears out.overflow.  Used before a last E_TIMEOUT. */
void hostlink_discard_unsent(struct hostlink *h);
/* Monotonic milliseconds (the clock of out.since_ms). */
int64_t hostlink_now_ms(void);

/* End connection h cleanly through set c: h's socket and queued frames move into c
 * (h is left closed, its fds closed).  A full set closes the socket at once. */
void hostlink_end(struct hostlink_closer *c, struct hostlink *h, int64_t now);
/* Tell newcomer fd the board is busy (the E_BOARD_BUSY frame) and end it through c. */
void hostlink_end_busy(struct hostlink_closer *c, int fd, int64_t now);
/* The descriptor to poll for POLLIN (-1 while the set is empty). */
int hostlink_closer_fd(const struct hostlink_closer *c);
/* Move every ended connection on: send, shut, drain, close at its end or deadline.
 * Returns the ms until the next deadline, -1 for none. */
int hostlink_closer_serve(struct hostlink_closer *c, int64_t now);
/* The ms until the next deadline of the set, -1 for none (no I/O). */
int hostlink_closer_next(const struct hostlink_closer *c, int64_t now);
/* Connections being ended; room for another newcomer. */
unsigned hostlink_closer_count(const struct hostlink_closer *c);
int hostlink_closer_has_room(const struct hostlink_closer *c);
/* Close everything at once (board shut-down), after a last try at sending. */
void hostlink_closer_close_all(struct hostlink_closer *c);
/* Close the connection and anything pending. */
void hostlink_close(struct hostlink *h);
/* Forget the connection without closing its socket: the socket is returned (or -1
 * when there was none), everything else pending is closed. */
int hostlink_release(struct hostlink *h);

#endif
