/*
 * hostlink.h - the board's end of the host link (docs/protocol.md §1): reads
 * frames from a UNIX stream socket one at a time, with any file descriptors that
 * came with them, and writes replies and events.  It knows framing and the frame
 * checks of §1 (size, type bits, command, payload length, negotiation); what a
 * command means is board.c's business.
 */
#ifndef TM3_HOSTLINK_H
#define TM3_HOSTLINK_H

#include <stddef.h>
#include <stdint.h>

#include "tm3_proto.h"

#define HOSTLINK_MAX_FDS 4

struct hostlink {
    int fd;                             /* -1 when no host is connected */
    uint8_t buf[TM3_MSG_MAX_BYTES];     /* the frame being read */
    size_t have;                        /* bytes of it read so far */
    struct tm3_msg_hdr hdr;             /* decoded once 16 bytes are in */
    int fds[HOSTLINK_MAX_FDS];          /* descriptors received with this frame */
    int nfds;
    int negotiated;                     /* a VERSION succeeded */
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
/* Send a frame: header fields, payload.  Returns 0 or -1 (connection unusable). */
int hostlink_send(struct hostlink *h, uint16_t id, uint16_t command, uint16_t type,
                  uint32_t status, const void *payload, size_t len);
/* Close the connection and anything pending. */
void hostlink_close(struct hostlink *h);
/* Forget the connection without closing its socket: the socket is returned (or -1
 * when there was none), everything else pending is closed. */
int hostlink_release(struct hostlink *h);

#endif
