/*
 * hostlink.c - frame reading and writing for the board's host connection.
 * Frames are read exactly (header, then payload) so that descriptors passed with
 * SCM_RIGHTS are known to belong to the frame being read.  The checks of a frame
 * (hostlink_header, hostlink_decode) are pure functions, so they can be tested and
 * fuzzed without a socket (tests/fuzz/fuzz_hostlink.c).
 */
#include "hostlink.h"

#include <errno.h>
#include <string.h>
#include <sys/socket.h>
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

void hostlink_close(struct hostlink *h)
{
    close_fds(h);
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

int hostlink_send(struct hostlink *h, uint16_t id, uint16_t command, uint16_t type,
                  uint32_t status, const void *payload, size_t len)
{
    if (h->fd < 0 || len > TM3_MSG_MAX_BYTES - TM3_MSG_HDR_BYTES) return -1;
    uint8_t out[TM3_MSG_MAX_BYTES];
    struct tm3_msg_hdr hdr = {(uint32_t)(TM3_MSG_HDR_BYTES + len), id, command, type, 0, status};
    tm3_hdr_encode(out, &hdr);
    if (len) memcpy(out + TM3_MSG_HDR_BYTES, payload, len);
    size_t total = TM3_MSG_HDR_BYTES + len, done = 0;
    while (done < total) {
        ssize_t n = send(h->fd, out + done, total - done, MSG_NOSIGNAL);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return -1; /* includes SO_SNDTIMEO expiry: a host that never reads */
        done += (size_t)n;
    }
    return 0;
}
