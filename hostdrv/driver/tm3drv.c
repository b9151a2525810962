/*
 * tm3drv.c - the host driver library (see tm3drv.h).  Layers, bottom up:
 * process and socket setup (open, embedded board start and stop), the frame
 * transport (buffered receive with deadlines, events demultiplexed from replies,
 * one outstanding request at a time), registers, interrupts, chips and runs, and
 * DMA through one memfd window per device.  Everything read from the socket is
 * validated before it is used: a board that breaks protocol v1 gets a
 * TM3DRV_E_PROTO and the connection is not used again.
 */
#include "tm3drv.h"
#include "tm3_socket.h"
#include "tm3drv_transport.h"

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <limits.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#define RX_BUF_BYTES (2 * TM3_MSG_MAX_BYTES)
#define EMU_STOP_WAIT_MS 3000 /* embedded board: time to exit after close, then SIGKILL */

struct tm3drv {
    const struct tm3drv_transport *tp; /* socket or USB; NULL once closed */
    void *tp_ctx;       /* the transport's state (&fd for the socket) */
    char label[96];     /* the board in messages: "board", "usb board 1d50:6140 serial ..." */
    int fd;             /* connected stream socket, O_NONBLOCK; -1 once closed or on USB */
    int broken;         /* connection unusable: framing lost or peer gone */
    pid_t board_pid;    /* embedded tm3emu child, 0 if none */
    int timeout_ms;     /* reply timeout and default wait timeout */
    uint16_t next_id;   /* id of the next request (never 0) */
    uint32_t board_version; /* major << 16 | minor from the VERSION reply */
    uint32_t features;      /* TM3_FEAT_* from the VERSION reply */
    uint32_t nchips;        /* from CAPS */
    uint32_t sram_bytes;    /* from CAPS */
    uint32_t irq_pending;   /* IRQ_STATUS bits seen in events, not yet acknowledged */
    uint64_t irq_cycle;     /* CYCLE of the last event */
    uint32_t chip_pid[TM3_NUM_CHIPS]; /* last live pid seen per chip, for messages */
    int irq_enabled;        /* IRQ_ENABLE has been written this session */

    int sink_fd;            /* the caller's trace sink while a trace is on, else -1 */
    int win_fd;             /* memfd of the DMA window, -1 if none */
    uint8_t *win;           /* its mapping */
    size_t win_size;        /* bytes mapped (and mapped on the board) */
    size_t win_want;        /* size to map on first use */

    size_t rx_len;                /* bytes buffered in rx */
    uint8_t rx[RX_BUF_BYTES];     /* receive buffer: frames not yet consumed */
    char err[256];                /* message of the last failure */
};

/* ---- errors and time ---------------------------------------------------------- */

/* Record a message and return code (so callers can `return fail(d, ...)`). */
__attribute__((format(printf, 3, 4)))
static int fail(tm3drv *d, int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(d->err, sizeof d->err, fmt, ap);
    va_end(ap);
    return code;
}

/* Prefix the current message with context ("write DMA_CTRL: <old message>"). */
__attribute__((format(printf, 3, 4)))
static int fail_ctx(tm3drv *d, int code, const char *fmt, ...)
{
    char old[sizeof d->err];
    memcpy(old, d->err, sizeof old);
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(d->err, sizeof d->err, fmt, ap);
    va_end(ap);
    if (n >= 0 && (size_t)n < sizeof d->err) /* the old message after the context, cut to fit */
        snprintf(d->err + n, sizeof d->err - (size_t)n, ": %s", old);
    return code;
}

static int64_t now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

const char *tm3drv_errmsg(const tm3drv *d) { return d ? d->err : "no device"; }
void tm3drv_set_timeout(tm3drv *d, int ms) { d->timeout_ms = ms > 0 ? ms : TM3DRV_TIMEOUT_DEFAULT_MS; }
int tm3drv_timeout(const tm3drv *d) { return d->timeout_ms; }
pid_t tm3drv_board_pid(const tm3drv *d) { return d->board_pid; }
uint32_t tm3drv_board_version(const tm3drv *d) { return d->board_version; }
uint32_t tm3drv_features(const tm3drv *d) { return d->features; }
uint32_t tm3drv_num_chips(const tm3drv *d) { return d->nchips; }
uint32_t tm3drv_sram_bytes(const tm3drv *d) { return d->sram_bytes; }
uint32_t tm3drv_irq_pending(const tm3drv *d) { return d->irq_pending; }

/* ---- register table --------------------------------------------------------- */

/* Both from the one table, protocol/tm3_regs.h (optional registers included). */
int tm3drv_reg_width(uint32_t off)
{
    uint32_t chip;
    int k = tm3_reg_find(off, &chip);
    return k < 0 ? 0 : (int)tm3_reg_info((unsigned)k)->width;
}

const char *tm3drv_reg_name(uint32_t off, char *buf, size_t len)
{
    uint32_t chip;
    int k = tm3_reg_find(off, &chip);
    if (k < 0) return NULL;
    tm3_reg_name((unsigned)k, chip, buf, len);
    return buf;
}

/* Register name for messages, or its offset in hex. */
static const char *regname(uint32_t off, char *buf, size_t len)
{
    if (!tm3drv_reg_name(off, buf, len)) snprintf(buf, len, "register 0x%03x", off);
    return buf;
}

/* ---- frame transport ----------------------------------------------------------- */

/* Mark the connection unusable; keeps the message that explains why. */
static int broken(tm3drv *d, int code)
{
    d->broken = 1;
    return code;
}

/* ---- the socket transport (§1) ---------------------------------------------------- */

/* Send all of buf (one frame) on the socket, optionally with one fd in SCM_RIGHTS. */
static int sock_send(void *ctx, const uint8_t *buf, size_t len, int pass_fd, int64_t deadline,
                     char *msg, size_t msglen)
{
    int fd = *(int *)ctx;
    size_t done = 0;
    while (done < len) {
        ssize_t n = tm3_socket_send(fd, buf, len, done, pass_fd);
        if (n > 0) { done += (size_t)n; continue; }
        if (n < 0 && errno == EINTR) continue;
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            int64_t left = deadline - now_ms();
            if (left <= 0) return TM3DRV_E_TIMEOUT;
            struct pollfd p = {.fd = fd, .events = POLLOUT};
            if (poll(&p, 1, (int)left) < 0 && errno != EINTR) {
                snprintf(msg, msglen, "poll: %s", strerror(errno));
                return TM3DRV_E_IO;
            }
            continue;
        }
        if (n < 0 && (errno == EPIPE || errno == ECONNRESET)) {
            snprintf(msg, msglen, "board closed the connection");
            return TM3DRV_E_CLOSED;
        }
        snprintf(msg, msglen, "send to board: %s", strerror(errno));
        return TM3DRV_E_IO;
    }
    return 0;
}

/* Receive what the socket has (waiting until deadline for something). */
static ssize_t sock_recv(void *ctx, uint8_t *buf, size_t cap, int64_t deadline, char *msg, size_t msglen)
{
    int fd = *(int *)ctx;
    for (;;) {
        ssize_t n = recv(fd, buf, cap, 0);
        if (n > 0) return n;
        if (n == 0) { snprintf(msg, msglen, "%s", ""); return TM3DRV_E_CLOSED; }
        if (errno == EINTR) continue;
        if (errno == ECONNRESET) {
            snprintf(msg, msglen, "board reset the connection");
            return TM3DRV_E_CLOSED;
        }
        if (errno != EAGAIN && errno != EWOULDBLOCK) {
            snprintf(msg, msglen, "receive from board: %s", strerror(errno));
            return TM3DRV_E_IO;
        }
        int64_t left = deadline - now_ms();
        if (left <= 0) return TM3DRV_E_TIMEOUT;
        struct pollfd p = {.fd = fd, .events = POLLIN};
        int r = poll(&p, 1, left > INT_MAX ? INT_MAX : (int)left);
        if (r < 0 && errno != EINTR) {
            snprintf(msg, msglen, "poll: %s", strerror(errno));
            return TM3DRV_E_IO;
        }
    }
}

/* Close the socket (the board unmaps our window on disconnect). */
static void sock_close(void *ctx)
{
    int *fd = ctx;
    if (*fd >= 0) close(*fd);
    *fd = -1;
}

static const struct tm3drv_transport sock_transport = {
    .name = "socket", .passes_fds = 1, .send = sock_send, .recv = sock_recv, .close = sock_close,
};

/* ---- frame transport ----------------------------------------------------------- */

/* Send one frame through the transport, optionally with one fd (socket only). */
static int tx_frame(tm3drv *d, const uint8_t *buf, size_t len, int pass_fd, int64_t deadline)
{
    int rc = d->tp->send(d->tp_ctx, buf, len, d->tp->passes_fds ? pass_fd : -1, deadline, d->err, sizeof d->err);
    if (rc == TM3DRV_E_TIMEOUT)
        return broken(d, fail(d, TM3DRV_E_TIMEOUT, "%s did not accept a request within %d ms", d->label,
                              d->timeout_ms));
    if (rc == TM3DRV_E_CLOSED && !d->err[0]) fail(d, rc, "%s closed the connection", d->label);
    return rc ? broken(d, rc) : 0;
}

/* Receive one whole frame (header decoded into *h, payload copied to payload,
 * which holds TM3_MSG_MAX_BYTES) before deadline. */
static int rx_frame(tm3drv *d, int64_t deadline, struct tm3_msg_hdr *h, uint8_t *payload, size_t *plen)
{
    for (;;) {
        if (d->rx_len >= TM3_MSG_HDR_BYTES) {
            tm3_hdr_decode(d->rx, h);
            if (h->size < TM3_MSG_HDR_BYTES || h->size > TM3_MSG_MAX_BYTES)
                return broken(d, fail(d, TM3DRV_E_PROTO, "%s sent a frame of %" PRIu32
                                      " bytes (allowed 16 .. %u)", d->label, h->size, TM3_MSG_MAX_BYTES));
            if (d->rx_len >= h->size) {
                *plen = h->size - TM3_MSG_HDR_BYTES;
                memcpy(payload, d->rx + TM3_MSG_HDR_BYTES, *plen);
                d->rx_len -= h->size;
                memmove(d->rx, d->rx + h->size, d->rx_len);
                return 0;
            }
        }
        ssize_t n = d->tp->recv(d->tp_ctx, d->rx + d->rx_len, sizeof d->rx - d->rx_len, deadline, d->err,
                                sizeof d->err);
        if (n > 0) { d->rx_len += (size_t)n; continue; }
        if (n == TM3DRV_E_TIMEOUT) return TM3DRV_E_TIMEOUT; /* caller words the message */
        if (n == TM3DRV_E_CLOSED && !d->err[0])
            return broken(d, fail(d, TM3DRV_E_CLOSED, d->rx_len ? "%s closed the connection inside a frame"
                                                                : "%s closed the connection", d->label));
        return broken(d, (int)n);
    }
}

/* Validate an event frame and fold its IRQ status into irq_pending. */
static int take_event(tm3drv *d, const struct tm3_msg_hdr *h, const uint8_t *p, size_t plen)
{
    if (h->command != TM3_CMD_IRQ || plen != sizeof(struct tm3_irq_event) || h->id != 0 ||
        h->status != 0 || h->reserved != 0 || (h->flags & ~TM3_MSGF_TYPE_MASK))
        return broken(d, fail(d, TM3DRV_E_PROTO, "board sent a malformed event (command %u, %zu payload "
                              "bytes, id %u, status %" PRIu32 ")", h->command, plen, h->id, h->status));
    struct tm3_irq_event ev;
    tm3_irq_event_decode(p, &ev);
    if (ev.irq_status & ~TM3_IRQ_ALL || ev.reserved != 0)
        return broken(d, fail(d, TM3DRV_E_PROTO, "board sent an IRQ event with undefined bits "
                              "(irq_status 0x%" PRIx32 ")", ev.irq_status));
    d->irq_pending |= ev.irq_status;
    d->irq_cycle = ev.cycle;
    return 0;
}

/* Wait for one frame until deadline; events are consumed, a reply is returned.
 * Returns 1 when a reply was received, 0 when an event was taken. */
static int rx_one(tm3drv *d, int64_t deadline, struct tm3_msg_hdr *h, uint8_t *payload, size_t *plen)
{
    int rc = rx_frame(d, deadline, h, payload, plen);
    if (rc) return rc;
    uint16_t type = h->flags & TM3_MSGF_TYPE_MASK;
    if (type == TM3_MSGF_EVENT) {
        rc = take_event(d, h, payload, *plen);
        return rc ? rc : 0;
    }
    if (type != TM3_MSGF_REPLY || (h->flags & ~TM3_MSGF_TYPE_MASK) || h->reserved != 0)
        return broken(d, fail(d, TM3DRV_E_PROTO, "board sent a frame with flags 0x%x reserved 0x%x "
                              "(expected a reply or an event)", h->flags, h->reserved));
    return 1;
}

static const char *cmd_name(uint16_t cmd)
{
    static const char *const names[] = {"?", "VERSION", "REG_READ", "REG_WRITE", "WINDOW_MAP",
                                        "WINDOW_UNMAP", "IRQ", "CHIP_INFO", "TRACE", "CHIP_ERROR"};
    return cmd < sizeof names / sizeof names[0] ? names[cmd] : "?";
}

/* Encode request cmd with its payload into frame (TM3_MSG_HDR_BYTES + req_len
 * bytes); returns the request's id. */
static uint16_t frame_request(tm3drv *d, uint8_t *frame, uint16_t cmd, const void *req, size_t req_len)
{
    struct tm3_msg_hdr h = {.size = (uint32_t)(TM3_MSG_HDR_BYTES + req_len), .id = d->next_id,
                            .command = cmd, .flags = TM3_MSGF_REQUEST};
    d->next_id = (uint16_t)(d->next_id + 1);
    if (d->next_id == 0) d->next_id = 1;
    tm3_hdr_encode(frame, &h);
    memcpy(frame + TM3_MSG_HDR_BYTES, req, req_len);
    return h.id;
}

/* TM3DRV_E_CLOSED (saying so unless a message is there) once the connection is
 * unusable, else 0. */
static int closed(tm3drv *d)
{
    if (!d->broken && d->tp) return 0;
    if (!d->err[0]) fail(d, TM3DRV_E_CLOSED, "connection to the board is closed");
    return TM3DRV_E_CLOSED;
}

/* Send frames (len bytes, one or more whole requests) in one transport send.  0;
 * or TM3DRV_E_CLOSED with *deadline shortened so the board's last word can still
 * be read; or another error. */
static int send_requests(tm3drv *d, const uint8_t *frames, size_t len, int pass_fd, int64_t *deadline)
{
    *deadline = now_ms() + d->timeout_ms;
    int rc = tx_frame(d, frames, len, pass_fd, *deadline);
    if (rc == TM3DRV_E_CLOSED) {
        /* The board may have left a last word (BOARD_BUSY) before closing: read it. */
        d->broken = 0;
        *deadline = now_ms() + 200;
    }
    return rc;
}

static int await_reply(tm3drv *d, uint16_t id, uint16_t cmd, int rc, int64_t deadline, uint8_t *resp,
                       size_t resp_len, uint32_t *status);

/* One request / reply exchange.  The reply payload must be exactly resp_len bytes
 * when the status is OK (and empty otherwise, except VERSION).  Returns 0 with
 * *status set, or a negative host-side error. */
static int xact(tm3drv *d, uint16_t cmd, const void *req, size_t req_len, int pass_fd,
                uint8_t *resp, size_t resp_len, uint32_t *status)
{
    uint8_t frame[TM3_MSG_MAX_BYTES];
    int64_t deadline;
    if (closed(d)) return TM3DRV_E_CLOSED;
    uint16_t id = frame_request(d, frame, cmd, req, req_len);
    int rc = send_requests(d, frame, TM3_MSG_HDR_BYTES + req_len, pass_fd, &deadline);
    if (rc && rc != TM3DRV_E_CLOSED) return rc;
    return await_reply(d, id, cmd, rc, deadline, resp, resp_len, status);
}

/* The reply to request (id, cmd), whose send returned rc (0 or TM3DRV_E_CLOSED),
 * by deadline; events met on the way are taken.  As xact. */
static int await_reply(tm3drv *d, uint16_t id, uint16_t cmd, int rc, int64_t deadline, uint8_t *resp,
                       size_t resp_len, uint32_t *status)
{
    struct tm3_msg_hdr h = {.id = id};
    for (;;) {
        struct tm3_msg_hdr r;
        uint8_t p[TM3_MSG_MAX_BYTES];
        size_t plen;
        int got = rx_one(d, deadline, &r, p, &plen);
        if (got == TM3DRV_E_TIMEOUT)
            return broken(d, fail(d, TM3DRV_E_TIMEOUT, "%s did not answer %s within %d ms",
                                  d->label, cmd_name(cmd), d->timeout_ms));
        if (got < 0) {
            if (rc == TM3DRV_E_CLOSED) d->broken = 1;
            return got;
        }
        if (got == 0) continue; /* an event */
        if (r.id == 0 && r.command == 0 && r.status != 0) {
            /* A board-level refusal not tied to our request (busy, framing, a timeout):
             * the board closes the connection after it. */
            if (r.status == TM3_E_TIMEOUT)
                return broken(d, fail(d, -(int)r.status, "board dropped the connection: this host was idle "
                                      "longer than the board's timeout (tm3emu --idle-timeout)"));
            return broken(d, fail(d, -(int)r.status, "board refused the connection: %s",
                                  tm3_status_name(r.status)));
        }
        if (rc == TM3DRV_E_CLOSED) return broken(d, fail(d, TM3DRV_E_CLOSED, "%s closed the connection", d->label));
        if (r.id != h.id || r.command != cmd)
            return broken(d, fail(d, TM3DRV_E_PROTO, "board answered %s id %u with command %u id %u",
                                  cmd_name(cmd), h.id, r.command, r.id));
        if (r.status >= TM3_E_COUNT)
            return broken(d, fail(d, TM3DRV_E_PROTO, "board replied with unknown status %" PRIu32, r.status));
        size_t want = (r.status == 0 || cmd == TM3_CMD_VERSION) ? resp_len : 0;
        if (plen != want)
            return broken(d, fail(d, TM3DRV_E_PROTO, "board's %s reply (status %s) has %zu payload bytes, "
                                  "expected %zu", cmd_name(cmd), tm3_status_name(r.status), plen, want));
        memcpy(resp, p, plen);
        *status = r.status;
        return 0;
    }
}

/* Take whatever frames arrive until deadline or until the pending set intersects
 * want; returns 0, TM3DRV_E_TIMEOUT, or a transport error. */
static int pump_events(tm3drv *d, int64_t deadline)
{
    if (d->broken || !d->tp) {
        if (!d->err[0]) fail(d, TM3DRV_E_CLOSED, "connection to the board is closed");
        return TM3DRV_E_CLOSED;
    }
    struct tm3_msg_hdr r;
    uint8_t p[TM3_MSG_MAX_BYTES];
    size_t plen;
    int got = rx_one(d, deadline, &r, p, &plen);
    if (got == 1)
        return broken(d, fail(d, TM3DRV_E_PROTO, "board sent a reply (command %u id %u status %" PRIu32
                              ") with no request outstanding", r.command, r.id, r.status));
    return got;
}

/* ---- registers ------------------------------------------------------------------ */

/* Read a register of the given width after checking it against the table. */
static int reg_read(tm3drv *d, uint32_t off, uint32_t width, uint64_t *value)
{
    char nb[32];
    int w = tm3drv_reg_width(off);
    if (w && (uint32_t)w != width)
        return fail(d, TM3DRV_E_USAGE, "read %s: register is %d bytes wide, not %" PRIu32,
                    regname(off, nb, sizeof nb), w, width);
    uint8_t req[sizeof(struct tm3_reg_read)], resp[sizeof(struct tm3_reg_value)];
    uint32_t st;
    tm3_reg_read_encode(req, &(struct tm3_reg_read){off, width});
    int rc = xact(d, TM3_CMD_REG_READ, req, sizeof req, -1, resp, sizeof resp, &st);
    if (rc) return rc;
    if (st) return fail(d, -(int)st, "read %s: %s", regname(off, nb, sizeof nb), tm3_status_name(st));
    struct tm3_reg_value rv;
    tm3_reg_value_decode(resp, &rv);
    *value = rv.value;
    if (width == 4 && *value >> 32)
        return broken(d, fail(d, TM3DRV_E_PROTO, "read %s: board returned 0x%" PRIx64 " for a 4-byte register",
                              regname(off, nb, sizeof nb), *value));
    return 0;
}

/* Write a register of the given width after checking it against the table. */
static int reg_write(tm3drv *d, uint32_t off, uint32_t width, uint64_t value)
{
    char nb[32];
    int w = tm3drv_reg_width(off);
    if (w && (uint32_t)w != width)
        return fail(d, TM3DRV_E_USAGE, "write %s: register is %d bytes wide, not %" PRIu32,
                    regname(off, nb, sizeof nb), w, width);
    uint8_t req[sizeof(struct tm3_reg_write)], resp[1];
    uint32_t st;
    tm3_reg_write_encode(req, &(struct tm3_reg_write){off, width, value});
    int rc = xact(d, TM3_CMD_REG_WRITE, req, sizeof req, -1, resp, 0, &st);
    if (rc) return rc;
    if (st)
        return fail(d, -(int)st, "write %s = 0x%" PRIx64 ": %s", regname(off, nb, sizeof nb), value,
                    tm3_status_name(st));
    return 0;
}

/* One register access of a batch: a write of val, or (out not NULL) a read into *out. */
struct reg_op { uint32_t off; uint64_t val; uint64_t *out; };

/* n (at most 8) register accesses, each of its table width, in one go: the
 * REG_WRITE / REG_READ frames leave together (one socket write, one OUT transfer
 * over USB, §10), then the replies are checked in order; the first refusal is
 * reported as reg_write / reg_read report it.  Only for accesses that do not
 * depend on each other's outcome. */
static int reg_batch(tm3drv *d, size_t n, const struct reg_op *op)
{
    enum { MAXN = 8, FRAME = TM3_MSG_HDR_BYTES + 16 };
    uint8_t frames[MAXN * FRAME];
    uint16_t ids[MAXN];
    size_t len = 0;
    char nb[32];
    if (n == 0 || n > MAXN) return fail(d, TM3DRV_E_USAGE, "a batch of %zu register accesses (1 .. %d)", n, MAXN);
    if (closed(d)) return TM3DRV_E_CLOSED;
    for (size_t k = 0; k < n; k++) {
        int w = tm3drv_reg_width(op[k].off);
        if (!w) return fail(d, TM3DRV_E_USAGE, "access %s: no such register", regname(op[k].off, nb, sizeof nb));
        uint8_t req[16];
        tm3_put_le32(req, op[k].off);
        tm3_put_le32(req + 4, (uint32_t)w);
        tm3_put_le64(req + 8, op[k].val);
        size_t rl = op[k].out ? 8 : 16;
        ids[k] = frame_request(d, frames + len, op[k].out ? TM3_CMD_REG_READ : TM3_CMD_REG_WRITE, req, rl);
        len += TM3_MSG_HDR_BYTES + rl;
    }
    int64_t deadline;
    int rc = send_requests(d, frames, len, -1, &deadline), first = 0;
    if (rc && rc != TM3DRV_E_CLOSED) return rc;
    for (size_t k = 0; k < n; k++) {
        uint8_t resp[8];
        uint32_t st;
        int r = await_reply(d, ids[k], op[k].out ? TM3_CMD_REG_READ : TM3_CMD_REG_WRITE, rc, deadline, resp,
                            op[k].out ? 8 : 0, &st);
        if (r) return r;
        if (st && !first && op[k].out)
            first = fail(d, -(int)st, "read %s: %s", regname(op[k].off, nb, sizeof nb), tm3_status_name(st));
        else if (st && !first)
            first = fail(d, -(int)st, "write %s = 0x%" PRIx64 ": %s", regname(op[k].off, nb, sizeof nb), op[k].val,
                         tm3_status_name(st));
        if (!st && op[k].out) {
            *op[k].out = tm3_get_le64(resp);
            if (tm3drv_reg_width(op[k].off) == 4 && *op[k].out >> 32)
                return broken(d, fail(d, TM3DRV_E_PROTO, "read %s: board returned 0x%" PRIx64 " for a 4-byte "
                                      "register", regname(op[k].off, nb, sizeof nb), *op[k].out));
        }
    }
    return first;
}

int tm3drv_read32(tm3drv *d, uint32_t off, uint32_t *value)
{
    uint64_t v;
    int rc = reg_read(d, off, 4, &v);
    if (!rc) *value = (uint32_t)v;
    return rc;
}
int tm3drv_read64(tm3drv *d, uint32_t off, uint64_t *value) { return reg_read(d, off, 8, value); }
int tm3drv_write32(tm3drv *d, uint32_t off, uint32_t value) { return reg_write(d, off, 4, value); }
int tm3drv_write64(tm3drv *d, uint32_t off, uint64_t value) { return reg_write(d, off, 8, value); }

/* ---- chips ------------------------------------------------------------------------ */

int tm3drv_chip_info(tm3drv *d, uint32_t chip, struct tm3_chip_info *info)
{
    uint8_t req[sizeof(struct tm3_chip_info_req)], resp[sizeof(struct tm3_chip_info)];
    uint32_t st;
    tm3_chip_info_req_encode(req, &(struct tm3_chip_info_req){chip, 0});
    int rc = xact(d, TM3_CMD_CHIP_INFO, req, sizeof req, -1, resp, sizeof resp, &st);
    if (rc) return rc;
    if (st) return fail(d, -(int)st, "chip info %" PRIu32 ": %s", chip, tm3_status_name(st));
    tm3_chip_info_decode(resp, info);
    if (info->chip != chip)
        return broken(d, fail(d, TM3DRV_E_PROTO, "chip info %" PRIu32 ": board answered for chip %" PRIu32,
                              chip, info->chip));
    if (chip < TM3_NUM_CHIPS && info->pid) d->chip_pid[chip] = info->pid;
    return 0;
}

int tm3drv_chip_run_stats(tm3drv *d, uint32_t chip, struct tm3drv_run_stats *s)
{
    memset(s, 0, sizeof *s);
    int six = (d->features & TM3_FEAT_RUN_STATS) != 0, late = (d->features & TM3_FEAT_QUANTUM) != 0;
    if (!six && !late)
        return fail(d, TM3DRV_E_USAGE, "chip %" PRIu32 " run counters: the board has none (no RUN_STATS or "
                    "QUANTUM feature)", chip);
    if (chip >= d->nchips)
        return fail(d, TM3DRV_E_USAGE, "chip %" PRIu32 " run counters: the board has %" PRIu32 " chips", chip,
                    d->nchips);
    /* SYNC_STEPS, SYNC_WAITS, SYNC_SLEEPS, RUN_WORK_NS, RUN_SYNC_NS, RUN_CPU_NS, RUN_LATE */
    uint64_t v[TM3_CHIP_RUN_REGS + 1] = {0};
    /* Last to first: read during a run, a chip's counters go from 0 to final at
     * once, so SLEEPS (read before WAITS) can never be seen above WAITS. */
    if (late) {
        int rc = reg_read(d, tm3_chip_reg(chip, TM3_CHIP_RUN_LATE), 8, &v[TM3_CHIP_RUN_REGS]);
        if (rc) return rc;
    }
    for (unsigned k = six ? TM3_CHIP_RUN_REGS : 0; k-- > 0;) {
        int rc = reg_read(d, tm3_chip_reg(chip, TM3_CHIP_SYNC_STEPS + 8 * k), 8, &v[k]);
        if (rc) return rc;
    }
    if (v[2] > v[1])
        return broken(d, fail(d, TM3DRV_E_PROTO, "chip %" PRIu32 " run counters: SYNC_SLEEPS %" PRIu64
                              " above SYNC_WAITS %" PRIu64, chip, v[2], v[1]));
    *s = (struct tm3drv_run_stats){v[0], v[1], v[2], v[3], v[4], v[5], v[6]};
    return 0;
}

int tm3drv_chip_error_text(tm3drv *d, uint32_t chip, char *text, size_t len)
{
    if (len) text[0] = 0;
    if (!(d->features & TM3_FEAT_CHIP_ERROR)) return 0;
    uint8_t req[sizeof(struct tm3_chip_info_req)], resp[sizeof(struct tm3_chip_error)];
    tm3_chip_info_req_encode(req, &(struct tm3_chip_info_req){chip, 0});
    uint32_t st;
    int rc = xact(d, TM3_CMD_CHIP_ERROR, req, sizeof req, -1, resp, sizeof resp, &st);
    if (rc) return rc;
    if (st) return fail(d, -(int)st, "chip error %" PRIu32 ": %s", chip, tm3_status_name(st));
    struct tm3_chip_error ce;
    tm3_chip_error_decode(resp, &ce);
    uint32_t n = ce.length;
    const char *t = ce.text;
    if (ce.chip != chip || n >= TM3_CHIP_ERROR_TEXT_BYTES)
        return broken(d, fail(d, TM3DRV_E_PROTO, "chip error %" PRIu32 ": malformed reply (chip %" PRIu32
                              ", length %" PRIu32 ")", chip, ce.chip, n));
    for (uint32_t i = 0; i < TM3_CHIP_ERROR_TEXT_BYTES; i++)
        if (i < n ? (t[i] < 0x20 || t[i] > 0x7e) : t[i] != 0)
            return broken(d, fail(d, TM3DRV_E_PROTO, "chip error %" PRIu32 ": the text is not %" PRIu32
                                  " printable bytes and NULs", chip, n));
    if (len) snprintf(text, len, "%.*s", (int)n, t);
    return 0;
}

/* ": what the chip said", or "" (for the messages below). */
static void chip_said(tm3drv *d, uint32_t chip, char *buf, size_t len)
{
    char text[TM3_CHIP_ERROR_TEXT_BYTES];
    buf[0] = 0;
    if (tm3drv_chip_error_text(d, chip, text, sizeof text) == 0 && text[0]) snprintf(buf, len, ": %s", text);
}

/* Describe a dead or failed chip from its info; returns TM3DRV_E_CHIP, or 0 if
 * the chip is neither. */
static int chip_trouble(tm3drv *d, const struct tm3_chip_info *ci)
{
    uint32_t c = ci->chip;
    char proc[48] = ""; /* the pid, if this session saw the chip alive */
    if (c < TM3_NUM_CHIPS && d->chip_pid[c]) snprintf(proc, sizeof proc, "process %" PRIu32 " ", d->chip_pid[c]);
    if (ci->state == TM3_CHIP_DEAD) {
        /* co-located chips (one process, one pid) died with it */
        char with[64] = "";
        size_t at = 0;
        for (uint32_t k = 0; c < TM3_NUM_CHIPS && k < TM3_NUM_CHIPS && at < sizeof with; k++)
            if (k != c && d->chip_pid[c] && d->chip_pid[k] == d->chip_pid[c]) {
                int w = snprintf(with + at, sizeof with - at, "%s%" PRIu32, at ? ", " : "; with it chips ", k);
                at += w > 0 ? (size_t)w : 0;
            }
        if (ci->exit_status < 0)
            return fail(d, TM3DRV_E_CHIP, "chip %" PRIu32 " died (%skilled by signal %d%s)", c, proc,
                        -(int)ci->exit_status, with);
        return fail(d, TM3DRV_E_CHIP, "chip %" PRIu32 " died (%sexited with status %d%s)", c, proc,
                    (int)ci->exit_status, with);
    }
    if (ci->state == TM3_CHIP_ERROR) {
        char said[TM3_CHIP_ERROR_TEXT_BYTES + 2];
        chip_said(d, c, said, sizeof said);
        return fail(d, TM3DRV_E_CHIP, "chip %" PRIu32 " (role %s) stopped with an error: %s (%" PRIu32 ")%s",
                    c, tm3_role_name(ci->role), tm3_status_name(ci->error), ci->error, said);
    }
    return 0;
}

int tm3drv_check_chips(tm3drv *d)
{
    for (uint32_t c = 0; c < d->nchips; c++) {
        struct tm3_chip_info ci;
        int rc = tm3drv_chip_info(d, c, &ci);
        if (rc) return rc;
        if (ci.state == TM3_CHIP_DEAD) return chip_trouble(d, &ci);
    }
    return 0;
}

/* After a board refusal of a chip operation, turn E_CHIP_DEAD into a message
 * naming the chip and how it died; other statuses keep their message. */
static int chip_refusal(tm3drv *d, int rc, uint32_t chip, const char *what)
{
    if (rc == -TM3_E_CHIP_DEAD && chip < d->nchips) {
        struct tm3_chip_info ci;
        if (tm3drv_chip_info(d, chip, &ci) == 0 && chip_trouble(d, &ci))
            return fail_ctx(d, TM3DRV_E_CHIP, "%s", what);
        return fail(d, TM3DRV_E_CHIP, "%s: chip %" PRIu32 " is dead", what, chip);
    }
    if (rc) return fail_ctx(d, rc, "%s", what);
    return 0;
}

int tm3drv_program(tm3drv *d, uint32_t chip, uint32_t role, const uint32_t params[TM3_NUM_PARAMS])
{
    char what[64];
    snprintf(what, sizeof what, "program chip %" PRIu32 " as %s", chip, tm3_role_name(role));
    if (chip >= d->nchips) return fail(d, TM3DRV_E_USAGE, "%s: no such chip (board has %" PRIu32 ")", what, d->nchips);
    int rc = tm3drv_write32(d, tm3_chip_reg(chip, TM3_CHIP_ROLE), role);
    for (uint32_t i = 0; !rc && i < TM3_NUM_PARAMS; i++)
        rc = tm3drv_write32(d, tm3_chip_reg(chip, TM3_CHIP_PARAM0 + 4 * i), params ? params[i] : 0);
    if (!rc) rc = tm3drv_write32(d, tm3_chip_reg(chip, TM3_CHIP_CTRL), TM3_CHIP_CTRL_PROGRAM);
    if (rc == -TM3_E_ROLE) {
        uint32_t e = 0;
        char said[TM3_CHIP_ERROR_TEXT_BYTES + 2];
        if (tm3drv_read32(d, tm3_chip_reg(chip, TM3_CHIP_ERROR_REG), &e) == 0) {
            chip_said(d, chip, said, sizeof said);
            if (said[0]) return fail(d, -TM3_E_ROLE, "%s: role refused%s", what, said);
            return fail(d, -TM3_E_ROLE, "%s: role refused (role unknown or parameters out of range; "
                        "CHIP_ERROR %s)", what, tm3_status_name(e));
        }
    }
    return chip_refusal(d, rc, chip, what);
}

int tm3drv_reset_chip(tm3drv *d, uint32_t chip)
{
    char what[32];
    snprintf(what, sizeof what, "reset chip %" PRIu32, chip);
    if (chip >= d->nchips) return fail(d, TM3DRV_E_USAGE, "%s: no such chip (board has %" PRIu32 ")", what, d->nchips);
    return chip_refusal(d, tm3drv_write32(d, tm3_chip_reg(chip, TM3_CHIP_CTRL), TM3_CHIP_CTRL_RESET), chip, what);
}

/* ---- interrupts -------------------------------------------------------------------- */

int tm3drv_irq_ack(tm3drv *d, uint32_t bits)
{
    bits &= TM3_IRQ_ALL;
    int rc = tm3drv_write32(d, TM3_REG_IRQ_STATUS, bits);
    if (!rc) d->irq_pending &= ~bits;
    return rc;
}

/* A CHIP_FAULT is pending: acknowledge it (so a later fault raises a new event),
 * then name the first dead or failed chip.  0 if all chips are fine (stale fault). */
static int chip_fault(tm3drv *d)
{
    int rc = tm3drv_irq_ack(d, TM3_IRQ_CHIP_FAULT);
    if (rc) return rc;
    for (uint32_t c = 0; c < d->nchips; c++) {
        struct tm3_chip_info ci;
        rc = tm3drv_chip_info(d, c, &ci);
        if (rc) return rc;
        if ((rc = chip_trouble(d, &ci))) return rc;
    }
    return 0;
}

/* Make sure IRQ_ENABLE selects every cause (the board clears it on disconnect). */
static int irq_enable_all(tm3drv *d)
{
    if (d->irq_enabled) return 0;
    int rc = tm3drv_write32(d, TM3_REG_IRQ_ENABLE, TM3_IRQ_ALL);
    if (!rc) d->irq_enabled = 1;
    return rc;
}

int tm3drv_wait_irq(tm3drv *d, uint32_t mask, int timeout_ms, uint32_t *status)
{
    int64_t deadline = now_ms() + (timeout_ms > 0 ? timeout_ms : d->timeout_ms);
    int rc = irq_enable_all(d);
    if (rc) return rc;
    for (;;) {
        if (!(mask & TM3_IRQ_CHIP_FAULT) && (d->irq_pending & TM3_IRQ_CHIP_FAULT)) {
            if ((rc = chip_fault(d))) return rc;
        }
        if (d->irq_pending & mask) {
            if (status) *status = d->irq_pending & mask;
            return 0;
        }
        rc = pump_events(d, deadline);
        if (rc == TM3DRV_E_TIMEOUT)
            return fail(d, TM3DRV_E_TIMEOUT, "no interrupt (waiting for IRQ_STATUS & 0x%" PRIx32 ") within %d ms",
                        mask, timeout_ms > 0 ? timeout_ms : d->timeout_ms);
        if (rc) return rc;
    }
}

/* ---- runs -------------------------------------------------------------------------- */

int tm3drv_run_start(tm3drv *d)
{
    int rc = irq_enable_all(d);
    if (!rc && (d->irq_pending & TM3_IRQ_CHIP_FAULT)) rc = chip_fault(d);
    if (!rc) rc = tm3drv_irq_ack(d, TM3_IRQ_RUN_DONE);
    if (!rc) rc = tm3drv_write32(d, TM3_REG_RUN_CTRL, TM3_RUN_START);
    if (rc && rc > TM3DRV_E_IO) return fail_ctx(d, rc, "start run");
    return rc;
}

int tm3drv_run_wait(tm3drv *d, int timeout_ms, uint64_t *cycles)
{
    uint32_t got;
    int rc = tm3drv_wait_irq(d, TM3_IRQ_RUN_DONE, timeout_ms, &got);
    if (rc == TM3DRV_E_TIMEOUT)
        return fail(d, rc, "run did not finish within %d ms", timeout_ms > 0 ? timeout_ms : d->timeout_ms);
    if (rc) return rc;
    uint32_t rs;
    if ((rc = tm3drv_read32(d, TM3_REG_RUN_STATUS, &rs))) return rc;
    if ((rc = tm3drv_irq_ack(d, TM3_IRQ_RUN_DONE))) return rc;
    if (rs & TM3_RUN_STATUS_RUNNING)
        return fail(d, TM3DRV_E_PROTO, "RUN_DONE raised but RUN_STATUS 0x%" PRIx32 " says running", rs);
    if (!(rs & TM3_RUN_STATUS_DONE)) {
        /* Aborted: a chip probably faulted; name it if so. */
        if ((rc = tm3drv_check_chips(d))) return rc;
        return fail(d, TM3DRV_E_RUN, "run was aborted (RUN_STATUS 0x%" PRIx32 ")", rs);
    }
    uint64_t c = 0;
    if ((rc = tm3drv_read64(d, TM3_REG_RUN_CYCLES, &c))) return rc;
    if (cycles) *cycles = c;
    return 0;
}

int tm3drv_run_abort(tm3drv *d) { return tm3drv_write32(d, TM3_REG_RUN_CTRL, TM3_RUN_ABORT); }

int tm3drv_run(tm3drv *d, int timeout_ms, uint64_t *cycles)
{
    int rc = tm3drv_run_start(d);
    if (rc) return rc;
    rc = tm3drv_run_wait(d, timeout_ms, cycles);
    if (rc == TM3DRV_E_TIMEOUT) {
        char msg[sizeof d->err];
        memcpy(msg, d->err, sizeof msg);
        if (tm3drv_run_abort(d) == 0) fail(d, rc, "%s (aborted)", msg);
        else fail(d, rc, "%s (and abort failed)", msg);
    }
    return rc;
}

/* ---- DMA ------------------------------------------------------------------------- */

int tm3drv_set_window_size(tm3drv *d, size_t bytes)
{
    if (bytes == 0 || bytes > TM3_WINDOW_MAX_BYTES || bytes > SIZE_MAX / 2)
        return fail(d, TM3DRV_E_USAGE, "window size %zu out of range 1 .. 2^32", bytes);
    d->win_want = bytes;
    if (d->win && d->win_size != bytes) {
        void *buf;
        size_t n;
        return tm3drv_window(d, &buf, &n);
    }
    return 0;
}

int tm3drv_window(tm3drv *d, void **buf, size_t *bytes)
{
    if (d->win && d->win_size == d->win_want) {
        *buf = d->win;
        *bytes = d->win_size;
        return 0;
    }
    size_t size = d->win_want;
    int fd = memfd_create("tm3-window", MFD_CLOEXEC);
    if (fd < 0) return fail(d, TM3DRV_E_IO, "memfd_create: %s", strerror(errno));
    if (ftruncate(fd, (off_t)size) != 0) {
        int e = errno;
        close(fd);
        return fail(d, TM3DRV_E_IO, "ftruncate window to %zu bytes: %s", size, strerror(e));
    }
    void *m = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (m == MAP_FAILED) {
        int e = errno;
        close(fd);
        return fail(d, TM3DRV_E_IO, "mmap window of %zu bytes: %s", size, strerror(e));
    }
    uint8_t req[sizeof(struct tm3_window_map)], resp[1];
    uint32_t st;
    tm3_window_map_encode(req, &(struct tm3_window_map){TM3DRV_WINDOW_INDEX, TM3_WIN_READ | TM3_WIN_WRITE, size});
    int rc = xact(d, TM3_CMD_WINDOW_MAP, req, sizeof req, fd, resp, 0, &st);
    if (!rc && st) rc = fail(d, -(int)st, "map DMA window (%zu bytes): %s", size, tm3_status_name(st));
    if (rc) {
        munmap(m, size);
        close(fd);
        return rc;
    }
    /* The board now holds the new window in place of any old one. */
    if (d->win) munmap(d->win, d->win_size);
    if (d->win_fd >= 0) close(d->win_fd);
    d->win = m;
    d->win_fd = fd;
    d->win_size = size;
    *buf = d->win;
    *bytes = d->win_size;
    return 0;
}

/* Where the window lives in the device (USB), move its bytes [off, +len) there
 * (to_device) or back; nothing to do when the board shares our memory. */
static int window_move(tm3drv *d, size_t off, size_t len, int to_device)
{
    if (!d->tp || !d->tp->window_move) return 0;
    int rc = d->tp->window_move(d->tp_ctx, d->win + off, off, len, to_device, now_ms() + d->timeout_ms, d->err,
                                sizeof d->err);
    return rc ? broken(d, rc) : 0;
}

/* One transfer: program the descriptor, start with IRQ, wait for DMA_DONE or
 * DMA_ERROR (and chip faults), then check DMA_STATUS. */
static int dma_one(tm3drv *d, uint32_t chip, uint32_t sram_addr, size_t win_offset, size_t len, int to_host)
{
    char what[96];
    snprintf(what, sizeof what, "DMA %s chip %" PRIu32 " SRAM 0x%" PRIx32 " (%zu bytes)",
             to_host ? "from" : "to", chip, sram_addr, len);
    if (chip >= d->nchips) return fail(d, TM3DRV_E_USAGE, "%s: no such chip (board has %" PRIu32 ")", what, d->nchips);
    if (len == 0 || len > d->sram_bytes || sram_addr > d->sram_bytes - len)
        return fail(d, TM3DRV_E_USAGE, "%s: outside the chip's %" PRIu32 "-byte SRAM", what, d->sram_bytes);
    void *buf;
    size_t wsize;
    int rc = tm3drv_window(d, &buf, &wsize);
    if (rc) return rc;
    if (win_offset > wsize || len > wsize - win_offset)
        return fail(d, TM3DRV_E_USAGE, "%s: window offset %zu + length exceeds the %zu-byte window",
                    what, win_offset, wsize);
    if ((rc = irq_enable_all(d))) return rc;
    if (d->irq_pending & TM3_IRQ_CHIP_FAULT && (rc = chip_fault(d))) return rc;
    if (!to_host && (rc = window_move(d, win_offset, len, 1))) return fail_ctx(d, rc, "%s", what);
    /* The old interrupt's acknowledgement and the descriptor go out together (one
     * round trip, not six); START only after every one of them was accepted. */
    const struct reg_op desc[] = {
        {TM3_REG_IRQ_STATUS, TM3_IRQ_DMA_DONE | TM3_IRQ_DMA_ERROR, NULL}, {TM3_REG_DMA_CHIP, chip, NULL},
        {TM3_REG_DMA_WINDOW, TM3DRV_WINDOW_INDEX, NULL}, {TM3_REG_DMA_SRAM_ADDR, sram_addr, NULL},
        {TM3_REG_DMA_LEN, len, NULL}, {TM3_REG_DMA_WIN_OFFSET, win_offset, NULL},
    };
    rc = reg_batch(d, sizeof desc / sizeof desc[0], desc);
    if (!rc) d->irq_pending &= ~(uint32_t)(TM3_IRQ_DMA_DONE | TM3_IRQ_DMA_ERROR);
    if (!rc)
        rc = tm3drv_write32(d, TM3_REG_DMA_CTRL,
                            TM3_DMA_CTRL_START | TM3_DMA_CTRL_IRQ | (to_host ? TM3_DMA_CTRL_TO_HOST : 0));
    if (rc) return chip_refusal(d, rc, chip, what);
    uint32_t got = 0;
    rc = tm3drv_wait_irq(d, TM3_IRQ_DMA_DONE | TM3_IRQ_DMA_ERROR, 0, &got);
    if (rc == TM3DRV_E_TIMEOUT) {
        uint32_t ds = 0, db = 0;
        if (tm3drv_read32(d, TM3_REG_DMA_STATUS, &ds) == 0 && tm3drv_read32(d, TM3_REG_DMA_DONE_BYTES, &db) == 0)
            return fail(d, rc, "%s: no completion within %d ms (DMA_STATUS 0x%" PRIx32 ", %" PRIu32
                        " bytes moved)", what, d->timeout_ms, ds, db);
        return fail_ctx(d, rc, "%s: no completion within %d ms", what, d->timeout_ms);
    }
    if (rc) return fail_ctx(d, rc, "%s", what);
    uint64_t ds64 = 0; /* DMA_STATUS and the interrupt's acknowledgement: one round trip */
    const struct reg_op fin[] = {{TM3_REG_DMA_STATUS, 0, &ds64}, {TM3_REG_IRQ_STATUS, got & TM3_IRQ_ALL, NULL}};
    if ((rc = reg_batch(d, 2, fin))) return fail_ctx(d, rc, "%s", what);
    d->irq_pending &= ~(got & TM3_IRQ_ALL);
    uint32_t ds = (uint32_t)ds64;
    if (ds & TM3_DMA_STATUS_ERROR) {
        uint32_t code = (ds >> TM3_DMA_STATUS_CODE_SHIFT) & 0xff;
        if (code == TM3_E_CHIP_DEAD) return chip_refusal(d, -(int)code, chip, what);
        return fail(d, TM3DRV_E_DMA, "%s failed: %s (DMA_STATUS 0x%" PRIx32 ")", what, tm3_status_name(code), ds);
    }
    if ((ds & (TM3_DMA_STATUS_BUSY | TM3_DMA_STATUS_DONE)) != TM3_DMA_STATUS_DONE || !(got & TM3_IRQ_DMA_DONE))
        return fail(d, TM3DRV_E_PROTO, "%s: interrupt 0x%" PRIx32 " but DMA_STATUS 0x%" PRIx32 " is not DONE",
                    what, got, ds);
    if (to_host && (rc = window_move(d, win_offset, len, 0))) return fail_ctx(d, rc, "%s", what);
    return 0;
}

int tm3drv_dma_to_sram(tm3drv *d, uint32_t chip, uint32_t sram_addr, size_t win_offset, size_t len)
{
    return dma_one(d, chip, sram_addr, win_offset, len, 0);
}

int tm3drv_dma_from_sram(tm3drv *d, uint32_t chip, uint32_t sram_addr, size_t win_offset, size_t len)
{
    return dma_one(d, chip, sram_addr, win_offset, len, 1);
}

/* Copying DMA in window-sized chunks; buffers inside the window move in place. */
static int dma_copy(tm3drv *d, uint32_t chip, uint32_t sram_addr, uint8_t *host, size_t len, int to_host)
{
    if (len == 0) return 0;
    if (chip >= d->nchips || len > d->sram_bytes || sram_addr > d->sram_bytes - len)
        return fail(d, TM3DRV_E_USAGE, "DMA %s chip %" PRIu32 " SRAM 0x%" PRIx32 " (%zu bytes): %s",
                    to_host ? "from" : "to", chip, sram_addr, len,
                    chip >= d->nchips ? "no such chip" : "outside the chip's SRAM");
    void *wbuf;
    size_t wsize;
    int rc = tm3drv_window(d, &wbuf, &wsize);
    if (rc) return rc;
    uint8_t *w = wbuf;
    int in_place = host >= w && host <= w + wsize && len <= (size_t)(w + wsize - host);
    for (size_t done = 0; done < len;) {
        size_t n = len - done < wsize ? len - done : wsize;
        size_t woff = in_place ? (size_t)(host - w) + done : 0;
        if (!to_host && !in_place) memcpy(w, host + done, n);
        rc = dma_one(d, chip, sram_addr + (uint32_t)done, woff, n, to_host);
        if (rc) return rc;
        if (to_host && !in_place) memcpy(host + done, w, n);
        done += n;
    }
    return 0;
}

int tm3drv_dma_write(tm3drv *d, uint32_t chip, uint32_t sram_addr, const void *src, size_t len)
{
    return dma_copy(d, chip, sram_addr, (uint8_t *)(uintptr_t)src, len, 0);
}

int tm3drv_dma_read(tm3drv *d, uint32_t chip, uint32_t sram_addr, void *dst, size_t len)
{
    return dma_copy(d, chip, sram_addr, dst, len, 1);
}

/* ---- tracing ------------------------------------------------------------------------ */

int tm3drv_trace_filter_check(const struct tm3_trace_filter *f, char *msg, size_t msglen)
{
    const char *why = NULL;
    if (f->links & ~(TM3_TRACE_CHIP_LINKS | TM3_TRACE_HOST_BIT))
        why = "links names a link that does not exist (a chip to itself, or beyond the host bit)";
    else if (f->chips & ~((1u << TM3_NUM_CHIPS) - 1)) why = "chips names a chip beyond 3";
    else if (f->cycle_to && f->cycle_to <= f->cycle_from) why = "the cycle window is empty (to <= from)";
    else if (f->nkinds > TM3_TRACE_MAX_KINDS) why = "more than 8 message kinds";
    else if (f->ring_cycles > TM3_TRACE_RING_MAX) why = "ring_cycles is above 2^48";
    else if (f->snap_bytes > TM3_TRACE_DATA_MAX) why = "snap_bytes is above 128";
    if (why && msg && msglen) snprintf(msg, msglen, "trace filter: %s", why);
    return why ? TM3DRV_E_USAGE : 0;
}

/* One TRACE exchange: op with the request fields, fd for START. */
static int trace_xact(tm3drv *d, const struct tm3_trace_req *q, int fd, struct tm3_trace_status *st)
{
    static const char *const ops[] = {"?", "start", "stop", "status"};
    const char *what = ops[q->op < 4 ? q->op : 0];
    if (!(d->features & TM3_FEAT_TRACE))
        return fail(d, TM3DRV_E_USAGE, "trace %s: the board does not offer tracing (no TRACE feature)", what);
    uint8_t req[sizeof(struct tm3_trace_req)], resp[sizeof(struct tm3_trace_status)];
    tm3_trace_req_encode(req, q);
    uint32_t status;
    int rc = xact(d, TM3_CMD_TRACE, req, sizeof req, fd, resp, sizeof resp, &status);
    if (rc) return rc;
    if (status == TM3_E_TRACE && q->op == TM3_TRACE_OP_START)
        return fail(d, -(int)status, "trace start: the board refused the sink (not a writable regular file) "
                    "or a trace is already on");
    if (status == TM3_E_TRACE)
        return fail(d, -(int)status, "trace %s: the board could not write the trace sink", what);
    if (status == TM3_E_RUN_BUSY)
        return fail(d, -(int)status, "trace %s: not while a run is in progress", what);
    if (status) return fail(d, -(int)status, "trace %s: %s", what, tm3_status_name(status));
    struct tm3_trace_status s;
    tm3_trace_status_decode(resp, &s);
    if (s.state > 1 || (q->op == TM3_TRACE_OP_START && s.state != 1) || (q->op == TM3_TRACE_OP_STOP && s.state))
        return broken(d, fail(d, TM3DRV_E_PROTO, "trace %s: board reports trace state %" PRIu32, what, s.state));
    if (q->op == TM3_TRACE_OP_STOP && d->sink_fd >= 0 && d->tp->sink_pull) {
        /* The sink is in the device: bring its bytes into the caller's file. */
        rc = d->tp->sink_pull(d->tp_ctx, d->sink_fd, now_ms() + d->timeout_ms, d->err, sizeof d->err);
        if (rc) return fail_ctx(d, broken(d, rc), "trace stop: read the trace sink");
    }
    if (q->op == TM3_TRACE_OP_START) d->sink_fd = fd;
    if (q->op == TM3_TRACE_OP_STOP) d->sink_fd = -1;
    if (st) *st = s;
    return 0;
}

int tm3drv_trace_start(tm3drv *d, int sink_fd, const struct tm3_trace_filter *f)
{
    struct tm3_trace_filter all = {0};
    if (!f) f = &all;
    if (tm3drv_trace_filter_check(f, d->err, sizeof d->err)) return TM3DRV_E_USAGE;
    if (sink_fd < 0) return fail(d, TM3DRV_E_USAGE, "trace start: no sink descriptor");
    struct tm3_trace_req q = {.op = TM3_TRACE_OP_START, .link_mask = f->links, .chip_mask = f->chips,
                              .snap_bytes = f->snap_bytes, .cycle_from = f->cycle_from, .cycle_to = f->cycle_to,
                              .ring_cycles = f->ring_cycles, .nkinds = f->nkinds};
    memcpy(q.kinds, f->kinds, f->nkinds * sizeof f->kinds[0]);
    return trace_xact(d, &q, sink_fd, NULL);
}

int tm3drv_trace_stop(tm3drv *d, struct tm3_trace_status *st)
{
    struct tm3_trace_req q = {.op = TM3_TRACE_OP_STOP};
    return trace_xact(d, &q, -1, st);
}

int tm3drv_trace_status(tm3drv *d, struct tm3_trace_status *st)
{
    struct tm3_trace_req q = {.op = TM3_TRACE_OP_STATUS};
    return trace_xact(d, &q, -1, st);
}

/* ---- open and close ------------------------------------------------------------------ */

/* Negotiate VERSION and read the board's identity and capabilities. */
static int handshake(tm3drv *d)
{
    uint8_t req[sizeof(struct tm3_version)], resp[sizeof(struct tm3_version)];
    uint32_t st;
    tm3_version_encode(req, &(struct tm3_version){TM3_PROTO_MAJOR, TM3_PROTO_MINOR, TM3_MSG_MAX_BYTES, 0, 0});
    int rc = xact(d, TM3_CMD_VERSION, req, sizeof req, -1, resp, sizeof resp, &st);
    if (rc) return rc;
    struct tm3_version bv;
    tm3_version_decode(resp, &bv);
    uint16_t maj = bv.major, min = bv.minor;
    if (st == TM3_E_VERSION || (st == 0 && maj != TM3_PROTO_MAJOR))
        return fail(d, TM3DRV_E_VERSION, "protocol version mismatch: board speaks %u.%u, this driver speaks %u.%u",
                    maj, min, TM3_PROTO_MAJOR, TM3_PROTO_MINOR);
    if (st) return fail(d, -(int)st, "VERSION refused: %s", tm3_status_name(st));
    d->board_version = (uint32_t)maj << 16 | min;
    d->features = bv.features;

    uint32_t id, caps;
    if ((rc = tm3drv_read32(d, TM3_REG_ID, &id))) return rc;
    if (id != TM3_BOARD_ID)
        return fail(d, TM3DRV_E_PROTO, "not a TM3a board: ID register is 0x%08" PRIx32 ", expected 0x%08x",
                    id, TM3_BOARD_ID);
    if ((rc = tm3drv_read32(d, TM3_REG_CAPS, &caps))) return rc;
    uint32_t nchips = (caps >> TM3_CAPS_CHIPS_SHIFT) & 0xff;
    uint32_t lg = (caps >> TM3_CAPS_SRAM_LOG2_SHIFT) & 0xff;
    if (nchips == 0 || nchips > TM3_NUM_CHIPS || lg < 3 || lg > 31)
        return fail(d, TM3DRV_E_PROTO, "board CAPS 0x%08" PRIx32 " (%" PRIu32 " chips, 2^%" PRIu32
                    " SRAM bytes) is beyond this driver (at most %u chips)", caps, nchips, lg, TM3_NUM_CHIPS);
    d->nchips = nchips;
    d->sram_bytes = 1u << lg;
    if ((rc = irq_enable_all(d))) return rc;
    for (uint32_t c = 0; c < d->nchips; c++) {
        struct tm3_chip_info ci;
        if ((rc = tm3drv_chip_info(d, c, &ci))) return rc;
    }
    return 0;
}

/* The fields every new device starts with, whatever its transport. */
static void dev_init(tm3drv *d, int timeout_ms)
{
    d->fd = -1;
    d->win_fd = -1;
    d->sink_fd = -1;
    d->next_id = 1;
    d->win_want = TM3DRV_WINDOW_DEFAULT_BYTES;
    d->nchips = TM3_NUM_CHIPS;
    d->sram_bytes = TM3_SRAM_BYTES;
    tm3drv_set_timeout(d, timeout_ms);
}

/* Allocate a device around a connected fd; the fd belongs to it from now on. */
static tm3drv *dev_new(int fd, int timeout_ms, char *err, size_t errlen)
{
    tm3drv *d = calloc(1, sizeof *d);
    if (!d) {
        snprintf(err, errlen, "out of memory");
        close(fd);
        return NULL;
    }
    dev_init(d, timeout_ms);
    d->fd = fd;
    d->tp = &sock_transport;
    d->tp_ctx = &d->fd;
    snprintf(d->label, sizeof d->label, "board");
    int fl = fcntl(fd, F_GETFL);
    if (fl < 0 || fcntl(fd, F_SETFL, fl | O_NONBLOCK) < 0) {
        snprintf(d->err, sizeof d->err, "fcntl on board socket: %s", strerror(errno));
        snprintf(err, errlen, "%s", d->err);
        close(fd);
        free(d);
        return NULL;
    }
    return d;
}

tm3drv *tm3drv_open_fd(int fd, int timeout_ms, char *err, size_t errlen)
{
    tm3drv *d = dev_new(fd, timeout_ms, err, errlen);
    if (!d) return NULL;
    if (handshake(d)) {
        snprintf(err, errlen, "%s", d->err);
        tm3drv_close(d);
        return NULL;
    }
    return d;
}

/* Open the USB board spec names (tm3drv_open with "usb[:VID:PID[:SERIAL]]"). */
static tm3drv *open_usb(const char *spec, int timeout_ms, char *err, size_t errlen)
{
    tm3drv *d = calloc(1, sizeof *d);
    if (!d) {
        snprintf(err, errlen, "out of memory");
        return NULL;
    }
    d->tp_ctx = tm3drv_usb_open(spec, &d->tp, d->label, sizeof d->label, err, errlen);
    if (!d->tp_ctx) {
        free(d);
        return NULL;
    }
    dev_init(d, timeout_ms);
    if (handshake(d)) {
        snprintf(err, errlen, "%s", d->err);
        tm3drv_close(d);
        return NULL;
    }
    return d;
}

tm3drv *tm3drv_open(const char *path, int timeout_ms, char *err, size_t errlen)
{
    char msg[256];
    if (path && tm3drv_spec_is_usb(path)) return open_usb(path, timeout_ms, err, errlen);
    struct sockaddr_un sa = {.sun_family = AF_UNIX};
    if (!path || strlen(path) >= sizeof sa.sun_path) {
        snprintf(err, errlen, "board socket path %s", path ? "too long" : "missing");
        return NULL;
    }
    memcpy(sa.sun_path, path, strlen(path) + 1);
    int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0) {
        snprintf(err, errlen, "socket: %s", strerror(errno));
        return NULL;
    }
    if (connect(fd, (struct sockaddr *)&sa, sizeof sa) != 0) {
        snprintf(err, errlen, "cannot connect to board at %s: %s", path, strerror(errno));
        close(fd);
        return NULL;
    }
    tm3drv *d = tm3drv_open_fd(fd, timeout_ms, msg, sizeof msg);
    if (!d) snprintf(err, errlen, "board at %s: %s", path, msg);
    return d;
}

/* Path of the tm3emu binary to start: $TM3EMU, bindir/tm3emu, or beside us; when
 * there is none beside us, the installed one of the libtm3.so this code is in
 * (its folder's ../bin, mk/install.mk), if that exists. */
static int emu_path(const char *bindir, char *out, size_t len, char *msg, size_t msglen)
{
    const char *env = getenv("TM3EMU");
    if (env && *env) {
        if ((size_t)snprintf(out, len, "%s", env) >= len) goto too_long;
        return 0;
    }
    char dir[PATH_MAX];
    if (bindir && *bindir) {
        if ((size_t)snprintf(dir, sizeof dir, "%s", bindir) >= sizeof dir) goto too_long;
    } else {
        ssize_t n = readlink("/proc/self/exe", dir, sizeof dir - 1);
        if (n < 0) {
            snprintf(msg, msglen, "readlink /proc/self/exe: %s", strerror(errno));
            return -1;
        }
        dir[n] = 0;
        char *slash = strrchr(dir, '/');
        if (slash) *slash = 0;
        else snprintf(dir, sizeof dir, ".");
    }
    if ((size_t)snprintf(out, len, "%s/tm3emu", dir) >= len) goto too_long;
    Dl_info info;
    if (!(bindir && *bindir) && access(out, X_OK) != 0 && dladdr((void *)emu_path, &info) && info.dli_fname &&
        strchr(info.dli_fname, '/')) {
        const char *slash = strrchr(info.dli_fname, '/');
        char lib_emu[PATH_MAX];
        if ((size_t)snprintf(lib_emu, sizeof lib_emu, "%.*s/../bin/tm3emu", (int)(slash - info.dli_fname),
                             info.dli_fname) < sizeof lib_emu && access(lib_emu, X_OK) == 0)
            snprintf(out, len, "%s", lib_emu);
    }
    return 0;
too_long:
    snprintf(msg, msglen, "tm3emu path too long");
    return -1;
}

/* Child side of the embedded start: never returns.  Reports exec failure's errno
 * through report_fd (close-on-exec, so success closes it silently). */
static void emu_child(pid_t parent, int sock, int report_fd, const char *path, const char *const *args)
{
    if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent) _exit(127);
    /* Move both descriptors above 4 first so neither is clobbered, then place the
     * socket at 3 (inherited) and the report pipe at 4 (close-on-exec). */
    int r = fcntl(report_fd, F_DUPFD_CLOEXEC, 5);
    int s = fcntl(sock, F_DUPFD_CLOEXEC, 5);
    if (r < 0 || s < 0 || dup2(s, 3) != 3 || dup3(r, 4, O_CLOEXEC) != 4) {
        if (r >= 0) report_fd = r;
        goto out;
    }
    report_fd = 4;
    /* Close every other descriptor. */
    if (close_range(5, ~0u, 0) != 0) {
        long maxfd = sysconf(_SC_OPEN_MAX);
        if (maxfd < 0 || maxfd > 65536) maxfd = 65536;
        for (int fd = 5; fd < maxfd; fd++) close(fd);
    }
    /* Signals the tool may ignore must be default again for the board. */
    signal(SIGPIPE, SIG_DFL);
    signal(SIGCHLD, SIG_DFL); /* the board reaps its chips */
    {
        sigset_t none;
        sigemptyset(&none);
        sigprocmask(SIG_SETMASK, &none, NULL);
    }
    char *argv[4 + TM3DRV_EMBEDDED_ARGS_MAX] = {(char *)path, "--fd", "3"};
    int n = 3;
    for (; args && args[n - 3] && n - 3 < (int)TM3DRV_EMBEDDED_ARGS_MAX; n++) argv[n] = (char *)args[n - 3];
    argv[n] = NULL;
    execv(path, argv);
out:;
    int e = errno;
    ssize_t w = write(report_fd, &e, sizeof e);
    (void)w;
    _exit(127);
}

/* Wait up to ms for pid to exit; returns 1 and *status if it did, 0 if not. */
static int wait_child(pid_t pid, int ms, int *status)
{
    int64_t deadline = now_ms() + ms;
    for (;;) {
        pid_t w = waitpid(pid, status, WNOHANG);
        if (w == pid) return 1;
        if (w < 0 && errno != EINTR) { *status = 0; return 1; } /* not ours to wait for any more */
        if (now_ms() >= deadline) return 0;
        struct timespec ts = {0, 2 * 1000 * 1000};
        nanosleep(&ts, NULL);
    }
}

tm3drv *tm3drv_open_embedded(const char *bindir, int timeout_ms, char *err, size_t errlen)
{
    return tm3drv_open_embedded_args(bindir, NULL, timeout_ms, err, errlen);
}

tm3drv *tm3drv_open_embedded_args(const char *bindir, const char *const *args, int timeout_ms, char *err,
                                  size_t errlen)
{
    size_t nargs = 0;
    while (args && args[nargs]) nargs++;
    if (nargs > TM3DRV_EMBEDDED_ARGS_MAX) {
        snprintf(err, errlen, "embedded board: %zu arguments for tm3emu, at most %u", nargs,
                 TM3DRV_EMBEDDED_ARGS_MAX);
        return NULL;
    }
    char path[PATH_MAX];
    if (emu_path(bindir, path, sizeof path, err, errlen)) return NULL;
    if (access(path, X_OK) != 0) {
        snprintf(err, errlen, "cannot start embedded board %.200s: %s", path, strerror(errno));
        return NULL;
    }
    int sv[2], rp[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
        snprintf(err, errlen, "socketpair: %s", strerror(errno));
        return NULL;
    }
    if (pipe2(rp, O_CLOEXEC) != 0) {
        snprintf(err, errlen, "pipe: %s", strerror(errno));
        close(sv[0]);
        close(sv[1]);
        return NULL;
    }
    pid_t parent = getpid();
    pid_t pid = fork();
    if (pid < 0) {
        snprintf(err, errlen, "fork: %s", strerror(errno));
        close(sv[0]); close(sv[1]); close(rp[0]); close(rp[1]);
        return NULL;
    }
    if (pid == 0) {
        close(sv[0]);
        close(rp[0]);
        emu_child(parent, sv[1], rp[1], path, args);
    }
    close(sv[1]);
    close(rp[1]);
    int e = 0;
    ssize_t n;
    do n = read(rp[0], &e, sizeof e); while (n < 0 && errno == EINTR);
    close(rp[0]);
    if (n == (ssize_t)sizeof e) {
        int st;
        waitpid(pid, &st, 0);
        close(sv[0]);
        snprintf(err, errlen, "cannot start embedded board %.200s: %s", path, strerror(e));
        return NULL;
    }
    tm3drv *d = dev_new(sv[0], timeout_ms, err, errlen);
    if (!d) {
        int st;
        if (!wait_child(pid, EMU_STOP_WAIT_MS, &st)) { kill(pid, SIGKILL); waitpid(pid, &st, 0); }
        return NULL;
    }
    d->board_pid = pid;
    if (handshake(d)) {
        /* If the board died, say how. */
        int st;
        if (d->broken && wait_child(pid, 500, &st) && (WIFEXITED(st) || WIFSIGNALED(st))) {
            d->board_pid = 0;
            if (WIFEXITED(st))
                snprintf(err, errlen, "embedded board %.200s exited with status %d: %s", path,
                         WEXITSTATUS(st), d->err);
            else
                snprintf(err, errlen, "embedded board %.200s killed by signal %d: %s", path,
                         WTERMSIG(st), d->err);
        } else {
            snprintf(err, errlen, "embedded board %.200s: %s", path, d->err);
        }
        tm3drv_close(d);
        return NULL;
    }
    return d;
}

int tm3drv_close(tm3drv *d)
{
    if (!d) return 0;
    int rc = 0;
    if (d->tp) d->tp->close(d->tp_ctx); /* the board unmaps our window on disconnect */
    d->tp = NULL;
    d->tp_ctx = NULL;
    if (d->win) munmap(d->win, d->win_size);
    if (d->win_fd >= 0) close(d->win_fd);
    if (d->board_pid > 0) {
        int st;
        if (!wait_child(d->board_pid, EMU_STOP_WAIT_MS, &st)) {
            kill(d->board_pid, SIGKILL);
            waitpid(d->board_pid, &st, 0);
            rc = TM3DRV_E_TIMEOUT;
        }
    }
    free(d);
    return rc;
}
