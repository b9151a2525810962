/*
 * hostlink.c - frame reading and writing for the board's host connection.
 * Frames are read exactly (header, then payload) so that descriptors passed with
 * SCM_RIGHTS are known to belong to the frame being read.  The checks of a frame
 * (hostlink_header, hostlink_decode) are pure functions, so they can be tested and
 * fuzzed without a socket (tests/fuzz/fuzz_hostlink.c).  Sending never blocks:
 * what the socket does not take waits in the connection's bounded queue, and
 * connections the board ends are finished by the closer set at the end of this
 * file (docs/protocol.md §1 "How the board ends a connection", "A host that does
 * not read").
 */
#include "hostlink.h"

#include <errno.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <sys/epoll.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

uint32_t hostlink_header(const uint8_t *p, struct tm3_msg_hdr *hdr)
{
    tm3_hdr_decode(p, hdr);
    if (hdr->size < TM3_MSG_HDR_BYTES || hdr->size > TM3_MSG_MAX_BYTES) return TM3_E_FRAME;
    return TM3_OK;
}

uint32_t hostlink_decode(const struct tm3_msg_hdr *hdr, const uint8_t *payload, size_t len, int negotiated,
                         struct hostlink_req *req)
{
    /* Payload bytes of each command's request; 0: not a request command. */
    static const size_t want[] = {
        [TM3_CMD_VERSION] = sizeof(struct tm3_version), [TM3_CMD_REG_READ] = sizeof(struct tm3_reg_read),
        [TM3_CMD_REG_WRITE] = sizeof(struct tm3_reg_write), [TM3_CMD_WINDOW_MAP] = sizeof(struct tm3_window_map),
        [TM3_CMD_WINDOW_UNMAP] = sizeof(struct tm3_window_unmap),
        [TM3_CMD_CHIP_INFO] = sizeof(struct tm3_chip_info_req), [TM3_CMD_TRACE] = sizeof(struct tm3_trace_req),
        [TM3_CMD_CHIP_ERROR] = sizeof(struct tm3_chip_info_req),
    };
    memset(req, 0, sizeof *req);
    if ((hdr->flags & TM3_MSGF_TYPE_MASK) != TM3_MSGF_REQUEST || (hdr->flags & ~TM3_MSGF_TYPE_MASK) ||
        hdr->reserved || hdr->status)
        return TM3_E_FLAGS;
    if (hdr->command >= sizeof want / sizeof want[0] || want[hdr->command] == 0) return TM3_E_NO_CMD;
    if (len != want[hdr->command]) return TM3_E_LEN;
    /* VERSION is how a session becomes negotiated; everything else needs it. */
    if (hdr->command != TM3_CMD_VERSION && !negotiated) return TM3_E_NOT_NEGOTIATED;
    req->command = hdr->command;
    switch (hdr->command) { /* each payload from its little-endian wire form (tm3_proto.h codec) */
    case TM3_CMD_VERSION: tm3_version_decode(payload, &req->u.version); break;
    case TM3_CMD_REG_READ: tm3_reg_read_decode(payload, &req->u.reg_read); break;
    case TM3_CMD_REG_WRITE: tm3_reg_write_decode(payload, &req->u.reg_write); break;
    case TM3_CMD_WINDOW_MAP: tm3_window_map_decode(payload, &req->u.window_map); break;
    case TM3_CMD_WINDOW_UNMAP: tm3_window_unmap_decode(payload, &req->u.window_unmap); break;
    case TM3_CMD_CHIP_INFO:
    case TM3_CMD_CHIP_ERROR: tm3_chip_info_req_decode(payload, &req->u.chip_info); break;
    case TM3_CMD_TRACE: tm3_trace_req_decode(payload, &req->u.trace); break;
    }
    return TM3_OK;
}

void hostlink_init(struct hostlink *h, int fd)
{
    memset(h, 0, sizeof *h);
    h->fd = fd;
}

static void close_fds(struct hostlink *h)
{
    for (int i = 0; i < h->nfds; i++)
        if (h->fds[i] >= 0) close(h->fds[i]);
    h->nfds = 0;
}

void hostlink_next(struct hostlink *h)
{
    close_fds(h);
    h->have = 0;
}

static void out_free(struct hostlink_out *o)
{
    free(o->buf);
    memset(o, 0, sizeof *o);
}

void hostlink_close(struct hostlink *h)
{
    close_fds(h);
    out_free(&h->out);
    if (h->fd >= 0) close(h->fd);
    h->fd = -1;
    h->have = 0;
    h->negotiated = 0;
}

int hostlink_release(struct hostlink *h)
{
    int fd = h->fd;
    h->fd = -1;
    hostlink_close(h);
    return fd;
}

/* recvmsg up to `want` bytes into buf+have, collecting SCM_RIGHTS descriptors. */
static ssize_t read_some(struct hostlink *h, size_t want)
{
    union {
        char buf[CMSG_SPACE(sizeof(int) * 16)];
        struct cmsghdr align;
    } ctl;
    struct iovec iov = {h->buf + h->have, want};
    struct msghdr msg = {0};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = ctl.buf;
    msg.msg_controllen = sizeof ctl.buf;
    ssize_t n = recvmsg(h->fd, &msg, MSG_DONTWAIT | MSG_CMSG_CLOEXEC);
    if (n < 0) return -1;
    for (struct cmsghdr *c = CMSG_FIRSTHDR(&msg); c; c = CMSG_NXTHDR(&msg, c)) {
        if (c->cmsg_level != SOL_SOCKET || c->cmsg_type != SCM_RIGHTS) continue;
        size_t count = (c->cmsg_len - CMSG_LEN(0)) / sizeof(int);
        for (size_t i = 0; i < count; i++) {
            int fd;
            memcpy(&fd, CMSG_DATA(c) + i * sizeof(int), sizeof fd);
            if (h->nfds < HOSTLINK_MAX_FDS) h->fds[h->nfds++] = fd;
            else close(fd); /* more than any command takes */
        }
    }
    return n;
}

int hostlink_read(struct hostlink *h)
{
    for (;;) {
        size_t need = h->have < TM3_MSG_HDR_BYTES ? TM3_MSG_HDR_BYTES - h->have : h->hdr.size - h->have;
        if (need == 0) return HOSTLINK_FRAME;
        ssize_t n = read_some(h, need);
        if (n < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK) return HOSTLINK_AGAIN;
            if (errno == EINTR) continue;
            return h->have ? HOSTLINK_BROKEN : HOSTLINK_CLOSED;
        }
        if (n == 0) {
            if (h->have == 0) return HOSTLINK_CLOSED;
            /* The stream ended inside a frame. */
            if (h->have >= TM3_MSG_HDR_BYTES)
                hostlink_send(h, h->hdr.id, h->hdr.command, TM3_MSGF_REPLY, TM3_E_TRUNCATED, NULL, 0);
            else
                hostlink_send(h, 0, 0, TM3_MSGF_REPLY, TM3_E_TRUNCATED, NULL, 0);
            return HOSTLINK_BROKEN;
        }
        size_t before = h->have;
        h->have += (size_t)n;
        if (before < TM3_MSG_HDR_BYTES && h->have == TM3_MSG_HDR_BYTES) {
            if (hostlink_header(h->buf, &h->hdr) != TM3_OK) {
                hostlink_send(h, h->hdr.id, h->hdr.command, TM3_MSGF_REPLY, TM3_E_FRAME, NULL, 0);
                return HOSTLINK_BROKEN;
            }
        }
    }
}

int64_t hostlink_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* Send bytes without blocking: how many the socket took (0 when full), or -1 when
 * the connection is broken. */
static ssize_t send_now(int fd, const uint8_t *p, size_t n)
{
    for (;;) {
        ssize_t k = send(fd, p, n, MSG_NOSIGNAL | MSG_DONTWAIT);
        if (k >= 0) return k;
        if (errno == EINTR) continue;
        if (errno == EAGAIN || errno == EWOULDBLOCK) return 0;
        return -1;
    }
}

/* Drop the first n bytes of the queue (sent), keeping `head` right. */
static void out_consume(struct hostlink_out *o, size_t n)
{
    if (n >= o->len) {
        o->len = o->head = 0;
        return;
    }
    if (n <= o->head) {
        o->head -= n;
    } else {
        size_t p = o->head; /* whole frames from here; find the one n ends in */
        for (;;) {
            size_t size = tm3_get_le32(o->buf + p);
            if (p + size > n) {
                o->head = p + size - n;
                break;
            }
            p += size;
            if (p == n) {
                o->head = 0;
                break;
            }
        }
    }
    memmove(o->buf, o->buf + n, o->len - n);
    o->len -= n;
}

/* Append bytes (part of one frame when head_part, else whole frames); -1 when
 * they would pass `limit`. */
static int out_append(struct hostlink_out *o, const uint8_t *p, size_t n, size_t limit, int head_part)
{
    if (o->len + n > limit) return -1;
    if (o->len + n > o->cap) {
        size_t cap = o->cap ? o->cap : 4096;
        while (cap < o->len + n) cap *= 2;
        uint8_t *nb = realloc(o->buf, cap);
        if (!nb) return -1;
        o->buf = nb;
        o->cap = cap;
    }
    if (o->len == 0) o->since_ms = hostlink_now_ms();
    memcpy(o->buf + o->len, p, n);
    if (head_part) o->head = n;
    o->len += n;
    return 0;
}

/* Send what the queue holds as far as the socket takes it; -1 when broken. */
static int out_flush(struct hostlink_out *o, int fd)
{
    while (o->len) {
        ssize_t k = send_now(fd, o->buf, o->len);
        if (k < 0) {
            o->broken = 1;
            return -1;
        }
        if (k == 0) return 0;
        out_consume(o, (size_t)k);
        o->since_ms = hostlink_now_ms(); /* the peer reads: the wait starts again */
    }
    return 0;
}

int hostlink_send(struct hostlink *h, uint16_t id, uint16_t command, uint16_t type,
                  uint32_t status, const void *payload, size_t len)
{
    if (h->fd < 0 || len > TM3_MSG_MAX_BYTES - TM3_MSG_HDR_BYTES || h->out.broken) return -1;
    uint8_t out[TM3_MSG_MAX_BYTES];
    struct tm3_msg_hdr hdr = {(uint32_t)(TM3_MSG_HDR_BYTES + len), id, command, type, 0, status};
    tm3_hdr_encode(out, &hdr);
    if (len) memcpy(out + TM3_MSG_HDR_BYTES, payload, len);
    size_t total = TM3_MSG_HDR_BYTES + len, done = 0;
    if (h->out.len == 0) { /* nothing ahead of it: straight to the socket */
        ssize_t k = send_now(h->fd, out, total);
        if (k < 0) {
            h->out.broken = 1;
            return -1;
        }
        done = (size_t)k;
        if (done == total) return 0;
    }
    if (out_append(&h->out, out + done, total - done, HOSTLINK_OUT_MAX, done > 0) != 0) {
        h->out.overflow = 1;
        return -1;
    }
    return 0;
}

int hostlink_flush(struct hostlink *h)
{
    if (h->fd < 0) return -1;
    return out_flush(&h->out, h->fd);
}

size_t hostlink_pending(const struct hostlink *h) { return h->out.len; }

void hostlink_discard_unsent(struct hostlink *h)
{
    h->out.len = h->out.head;
    h->out.overflow = 0;
}

/* ---- ending connections --------------------------------------------------------- */

int hostlink_closer_fd(const struct hostlink_closer *c) { return c->n && c->have_epfd ? c->epfd : -1; }
unsigned hostlink_closer_count(const struct hostlink_closer *c) { return c->n; }
int hostlink_closer_has_room(const struct hostlink_closer *c) { return c->n < HOSTLINK_ENDING_MAX; }

/* Watch e for input, and for room to send while it has frames queued. */
static void ending_watch(struct hostlink_closer *c, struct hostlink_ending *e, int op)
{
    struct epoll_event ev = {.events = (e->peer_eof ? 0u : EPOLLIN) | (e->out.len ? EPOLLOUT : 0u), .data.fd = e->fd};
    if (c->have_epfd) epoll_ctl(c->epfd, op, e->fd, &ev);
}

/* Close ending i and take it out of the set. */
static void closer_remove(struct hostlink_closer *c, unsigned i)
{
    struct hostlink_ending *e = &c->v[i];
    if (c->have_epfd) epoll_ctl(c->epfd, EPOLL_CTL_DEL, e->fd, NULL);
    close(e->fd);
    out_free(&e->out);
    c->v[i] = c->v[--c->n];
}

static int ending_step(struct hostlink_closer *c, struct hostlink_ending *e, int64_t now);

/* Take ownership of fd and the frames *out still has to send (moved; may be NULL). */
static void closer_add(struct hostlink_closer *c, int fd, struct hostlink_out *out, int64_t now)
{
    if (fd < 0) {
        if (out) out_free(out);
        return;
    }
    if (!c->have_epfd) {
        c->epfd = epoll_create1(EPOLL_CLOEXEC);
        c->have_epfd = c->epfd >= 0;
    }
    if (!c->have_epfd || c->n >= HOSTLINK_ENDING_MAX + 1) { /* cannot happen in a board that checks has_room */
        if (out) out_free(out);
        close(fd);
        return;
    }
    struct hostlink_ending *e = &c->v[c->n++];
    memset(e, 0, sizeof *e);
    e->fd = fd;
    if (out) {
        e->out = *out;
        memset(out, 0, sizeof *out);
    }
    e->out.overflow = 0;
    e->until_ms = now + HOSTLINK_END_MS;
    ending_watch(c, e, EPOLL_CTL_ADD);
    if (ending_step(c, e, now)) closer_remove(c, c->n - 1); /* send and shut now: epoll may never wake for it */
}

void hostlink_end(struct hostlink_closer *c, struct hostlink *h, int64_t now)
{
    int fd = h->fd;
    struct hostlink_out out = h->out;
    memset(&h->out, 0, sizeof h->out);
    h->fd = -1;
    hostlink_close(h);
    if (out.broken) { /* nothing more can reach the peer */
        out_free(&out);
        if (fd >= 0) close(fd);
        return;
    }
    closer_add(c, fd, &out, now);
}

void hostlink_end_busy(struct hostlink_closer *c, int fd, int64_t now)
{
    struct hostlink other;
    hostlink_init(&other, fd);
    hostlink_send(&other, 0, 0, TM3_MSGF_REPLY, TM3_E_BOARD_BUSY, NULL, 0);
    hostlink_end(c, &other, now);
}

/* Move ending e on; 1 when it is finished (to be closed). */
static int ending_step(struct hostlink_closer *c, struct hostlink_ending *e, int64_t now)
{
    size_t before = e->out.len;
    if (e->out.len && out_flush(&e->out, e->fd) != 0) return 1; /* the peer is gone */
    if (e->out.len != before) e->until_ms = now + HOSTLINK_END_MS; /* it reads: give it time */
    if (!e->out.len && !e->shut) {
        shutdown(e->fd, SHUT_WR);
        e->shut = 1;
        e->until_ms = now + HOSTLINK_END_MS;
        ending_watch(c, e, EPOLL_CTL_MOD);
    }
    if (!e->peer_eof) {
        char sink[4096];
        for (;;) { /* what the peer still sends is dropped, so closing never resets it */
            ssize_t n = recv(e->fd, sink, sizeof sink, MSG_DONTWAIT);
            if (n > 0) continue;
            if (n < 0 && errno == EINTR) continue;
            if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) break;
            if (n < 0) return 1; /* an error: nothing more to do */
            e->peer_eof = 1;     /* its input is over; ours may still be going out */
            ending_watch(c, e, EPOLL_CTL_MOD);
            break;
        }
    }
    if (e->shut && e->peer_eof) return 1;
    return now >= e->until_ms;
}

int hostlink_closer_serve(struct hostlink_closer *c, int64_t now)
{
    for (unsigned i = 0; i < c->n;) {
        if (ending_step(c, &c->v[i], now)) closer_remove(c, i);
        else i++;
    }
    return hostlink_closer_next(c, now);
}

int hostlink_closer_next(const struct hostlink_closer *c, int64_t now)
{
    int64_t next = -1;
    for (unsigned i = 0; i < c->n; i++)
        if (next < 0 || c->v[i].until_ms < next) next = c->v[i].until_ms;
    if (next < 0) return -1;
    int64_t left = next - now;
    return left < 0 ? 0 : left > INT_MAX ? INT_MAX : (int)left;
}

void hostlink_closer_close_all(struct hostlink_closer *c)
{
    for (unsigned i = 0; i < c->n; i++) {
        struct hostlink_ending *e = &c->v[i];
        if (e->out.len) out_flush(&e->out, e->fd);
        close(e->fd);
        out_free(&e->out);
    }
    c->n = 0;
    if (c->have_epfd) close(c->epfd);
    c->have_epfd = 0;
    c->epfd = -1;
}
