/*
 * conf_usb.c - tm3-conformance's USB host (docs/protocol.md §10), so the suite
 * judges a USB-attached board with the same cases: conf_usb_connect claims the
 * board and hands back one end of a socketpair; a thread carries the byte stream
 * the cases write as one bulk OUT transfer per frame (a frame cut short by the
 * end of the stream goes out short, which the binding makes the end of the
 * session) and the device's frames back.  The cases' windows are memfds they
 * fill and read: the thread keeps a mapping of each as the host's copy and moves
 * its bytes as the binding says, to the device before a DMA starts (DMA_CTRL
 * START) and back when DMA_STATUS or an interrupt says it ended; a window file
 * the cases cut short is cut short in the device too (WINDOW_TRUNCATE).  The
 * cases' own USB requests (the binding's cases: WINDOW_SEEK, data transfers,
 * SINK_SIZE) go through the same thread, posted to it one at a time, so one
 * thread alone drives libusb.  The board decides every status; this file only
 * carries bytes.
 */
#include "conf_usb.h"

#include <errno.h>
#include <libusb.h>
#include <poll.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include "tm3_proto.h"
#include "tm3_usb.h"

#define RXQ 64      /* device frames waiting to go to the cases */
#define OUT_QUEUE 16 /* frame OUT transfers in flight at once */

struct mirror { uint8_t *p; size_t size; int fd; uint64_t cut; }; /* the cases' window, mapped here; its fd;
                                                                      the size the device's was cut to */

/* A request a case posted for the tunnel thread (conf_usb_control, _bulk, _sink_fetch). */
struct post {
    int op;                 /* 1 control, 2 bulk, 3 sink fetch */
    uint8_t rt, req, ep;
    uint16_t val, idx;
    uint8_t *buf;
    int len, fd;
    int rc, got, done;
};

struct conf_usb {
    int s; /* our end of the socketpair */
    libusb_context *ctx;
    libusb_device_handle *h;
    struct libusb_transfer *in;
    uint8_t inbuf[TM3_MSG_MAX_BYTES];
    uint8_t rxq[RXQ][TM3_MSG_MAX_BYTES];
    int rxn, dev_over;             /* queued frames; the device ended the session */
    uint8_t tx[TM3_USB_FRAMES_MAX_BYTES];
    size_t txlen;
    int fd_in;                     /* an fd that came with the stream, not yet used */
    struct mirror win[TM3_NUM_WINDOWS], pend[TM3_NUM_WINDOWS];
    uint16_t pend_id[TM3_NUM_WINDOWS];
    uint32_t dma_win, dma_len;     /* the DMA descriptor as the board accepted it */
    uint64_t dma_woff;
    struct { uint16_t id; uint32_t off; uint64_t v; int used; } wq[64]; /* descriptor writes awaiting replies */
    int running;                   /* a DMA was started and has not been seen to end */
    int pull;                      /* that DMA is SRAM -> host: pull its bytes when it ends */
    uint32_t pull_win, pull_len;
    uint64_t pull_off;
    uint16_t status_read_id;       /* id of the last REG_READ of DMA_STATUS */
    int sink_fd;                   /* the cases' trace sink while a trace is on, else -1 */
    int out_pending;               /* frame OUT transfers submitted, not yet completed */
    uint16_t stop_id;              /* id of the last TRACE STOP */
    pthread_mutex_t lock;          /* guards post, refs, gone */
    pthread_cond_t cv;
    struct post *post;             /* a case's request waiting for the thread */
    int refs;                      /* the thread and the cases' handle */
    int gone;                      /* the thread has let the device go */
};

/* Drop one reference; the last frees u. */
static void unref(struct conf_usb *u)
{
    pthread_mutex_lock(&u->lock);
    int last = --u->refs == 0;
    pthread_mutex_unlock(&u->lock);
    if (!last) return;
    pthread_mutex_destroy(&u->lock);
    pthread_cond_destroy(&u->cv);
    free(u);
}

int conf_usb_is_usb(const char *board) { return !strcmp(board, "usb") || !strncmp(board, "usb:", 4); }

static void in_done(struct libusb_transfer *t)
{
    struct conf_usb *u = t->user_data;
    if (t->status != LIBUSB_TRANSFER_COMPLETED) {
        u->dev_over = 1; /* stall (the board closed the session), disconnect, error */
        return;
    }
    if (t->actual_length < (int)TM3_MSG_HDR_BYTES || tm3_get_le32(u->inbuf) != (uint32_t)t->actual_length ||
        u->rxn == RXQ) {
        u->dev_over = 1; /* not one frame: the stream is unusable */
        return;
    }
    memcpy(u->rxq[u->rxn++], u->inbuf, (size_t)t->actual_length);
    if (libusb_submit_transfer(t) != 0) u->dev_over = 1;
}

static void out_done(struct libusb_transfer *t)
{
    struct conf_usb *u = t->user_data;
    u->out_pending--;
    if (t->status != LIBUSB_TRANSFER_COMPLETED || t->actual_length != t->length) u->dev_over = 1;
}

/* Wait until every queued frame has gone out (frames keep their order). */
static void out_flush(struct conf_usb *u)
{
    for (int k = 0; u->out_pending > 0 && k < 2000; k++) {
        struct timeval tv = {0, 10000};
        libusb_handle_events_timeout_completed(u->ctx, &tv, NULL);
    }
    if (u->out_pending > 0) u->dev_over = 1;
}

/* Queue one transfer of the stream's bytes on the frame endpoint without waiting
 * for it, so frames the cases wrote together reach the board together. */
static void frame_out(struct conf_usb *u, const uint8_t *f, size_t len)
{
    if (u->out_pending >= OUT_QUEUE) out_flush(u);
    struct libusb_transfer *t = libusb_alloc_transfer(0);
    uint8_t *b = malloc(len ? len : 1);
    if (!t || !b) {
        if (t) libusb_free_transfer(t);
        free(b);
        u->dev_over = 1;
        return;
    }
    memcpy(b, f, len);
    libusb_fill_bulk_transfer(t, u->h, TM3_USB_EP_FRAME_OUT, b, (int)len, out_done, u, 10000);
    t->flags = LIBUSB_TRANSFER_FREE_BUFFER | LIBUSB_TRANSFER_FREE_TRANSFER;
    if (libusb_submit_transfer(t) != 0) {
        free(b);
        t->flags = 0;
        t->buffer = NULL;
        libusb_free_transfer(t);
        u->dev_over = 1;
        return;
    }
    u->out_pending++;
}

/* Move [off, +len) of window win between the host's copy and the device. */
static void move(struct conf_usb *u, uint32_t win, uint64_t off, uint32_t len, int to_device)
{
    out_flush(u); /* the frames before this point have reached the board */
    struct stat st;
    if (win >= TM3_NUM_WINDOWS || !u->win[win].p || !len || off > u->win[win].size || len > u->win[win].size - off ||
        fstat(u->win[win].fd, &st) != 0)
        return; /* the board refuses such a transfer itself */
    struct mirror *m = &u->win[win];
    if ((uint64_t)st.st_size < m->cut) {
        /* The cases cut their window file short: so is the device's window (§10
         * WINDOW_TRUNCATE), and the board's transfer meets the end as on the socket. */
        uint8_t b[8];
        tm3_put_le64(b, (uint64_t)st.st_size);
        if (libusb_control_transfer(u->h, 0x41, TM3_USB_REQ_WINDOW_TRUNCATE, (uint16_t)win, 0, b, sizeof b, 2000) ==
            (int)sizeof b)
            m->cut = (uint64_t)st.st_size;
    }
    if (off >= m->cut) return;
    if (len > m->cut - off) len = (uint32_t)(m->cut - off); /* a file cut short is not read past its end */
    uint8_t s[TM3_USB_SEEK_BYTES];
    tm3_put_le64(s, off);
    tm3_put_le32(s + 8, len);
    tm3_put_le32(s + 12, to_device ? TM3_USB_SEEK_TO_WINDOW : TM3_USB_SEEK_FROM_WINDOW);
    if (libusb_control_transfer(u->h, 0x41, TM3_USB_REQ_WINDOW_SEEK, (uint16_t)win, 0, s, sizeof s, 2000) !=
        (int)sizeof s)
        return;
    int got;
    libusb_bulk_transfer(u->h, to_device ? TM3_USB_EP_DATA_OUT : TM3_USB_EP_DATA_IN, u->win[win].p + off,
                         (int)len, &got, 10000);
}

/* Copy the device's trace sink into file fd (after STOP).  0 or -1. */
static int sink_pull(struct conf_usb *u, int fd)
{
    uint8_t b[8];
    if (libusb_control_transfer(u->h, 0xc1, TM3_USB_REQ_SINK_SIZE, 0, 0, b, sizeof b, 2000) != (int)sizeof b)
        return -1;
    uint64_t size = tm3_get_le64(b), done = 0;
    const size_t chunk = 1u << 20;
    uint8_t *buf = malloc(chunk);
    if (!buf) return -1;
    while (done < size) {
        uint32_t n = (uint32_t)(size - done < chunk ? size - done : chunk);
        uint8_t s[TM3_USB_SEEK_BYTES];
        tm3_put_le64(s, done);
        tm3_put_le32(s + 8, n);
        tm3_put_le32(s + 12, TM3_USB_SEEK_FROM_SINK);
        int got = 0;
        if (libusb_control_transfer(u->h, 0x41, TM3_USB_REQ_WINDOW_SEEK, 0, 0, s, sizeof s, 2000) != (int)sizeof s ||
            libusb_bulk_transfer(u->h, TM3_USB_EP_DATA_IN, buf, (int)n, &got, 10000) != 0 || got != (int)n ||
            pwrite(fd, buf, n, (off_t)done) != (ssize_t)n) {
            free(buf);
            return -1;
        }
        done += n;
    }
    free(buf);
    return ftruncate(fd, (off_t)size) == 0 ? 0 : -1;
}

/* Serve the request a case posted, if any (on the tunnel thread). */
static void serve_post(struct conf_usb *u)
{
    pthread_mutex_lock(&u->lock);
    struct post *p = u->post;
    pthread_mutex_unlock(&u->lock);
    if (!p) return;
    out_flush(u); /* the frames the case wrote before have reached the board */
    if (p->op == 1) {
        p->rc = libusb_control_transfer(u->h, p->rt, p->req, p->val, p->idx, p->buf, (uint16_t)p->len, 2000);
    } else if (p->op == 2) {
        p->rc = libusb_bulk_transfer(u->h, p->ep, p->buf, p->len, &p->got, 2000);
        if (p->rc == LIBUSB_ERROR_PIPE) libusb_clear_halt(u->h, p->ep); /* as a host does after a stall */
    } else {
        p->rc = sink_pull(u, p->fd);
    }
    pthread_mutex_lock(&u->lock);
    p->done = 1;
    u->post = NULL;
    pthread_cond_broadcast(&u->cv);
    pthread_mutex_unlock(&u->lock);
}

/* Post p to the tunnel thread and wait for it; LIBUSB_ERROR_NO_DEVICE once the
 * thread has let the device go. */
static int post_wait(struct conf_usb *u, struct post *p)
{
    pthread_mutex_lock(&u->lock);
    while (u->post && !u->gone) pthread_cond_wait(&u->cv, &u->lock);
    if (u->gone) {
        pthread_mutex_unlock(&u->lock);
        return LIBUSB_ERROR_NO_DEVICE;
    }
    u->post = p;
    while (!p->done && !u->gone) pthread_cond_wait(&u->cv, &u->lock);
    int rc = p->done ? p->rc : LIBUSB_ERROR_NO_DEVICE;
    pthread_mutex_unlock(&u->lock);
    return rc;
}

int conf_usb_control(struct conf_usb *u, uint8_t rt, uint8_t req, uint16_t val, uint16_t idx, uint8_t *data,
                     uint16_t len)
{
    struct post p = {.op = 1, .rt = rt, .req = req, .val = val, .idx = idx, .buf = data, .len = len};
    return post_wait(u, &p);
}

int conf_usb_bulk(struct conf_usb *u, uint8_t ep, uint8_t *buf, int len, int *got)
{
    struct post p = {.op = 2, .ep = ep, .buf = buf, .len = len};
    int rc = post_wait(u, &p);
    *got = p.got;
    return rc;
}

int conf_usb_sink_fetch(struct conf_usb *u, int fd)
{
    struct post p = {.op = 3, .fd = fd};
    return post_wait(u, &p);
}

const char *conf_usb_errname(int rc)
{
    return rc >= 0 ? "taken" : rc == CONF_USB_NO_BOARD ? "no board" : libusb_error_name(rc);
}

int conf_usb_unclaimed_control(const char *board, uint8_t rt, uint8_t req, const uint8_t *out, uint16_t len,
                               char *err, size_t errlen)
{
    unsigned vid = TM3_USB_VID, pid = TM3_USB_PID;
    if (board[3] == ':' && sscanf(board + 4, "%x:%x", &vid, &pid) != 2) {
        snprintf(err, errlen, "bad USB board '%s' (usb or usb:VID:PID)", board);
        return CONF_USB_NO_BOARD;
    }
    uint8_t data[64] = {0};
    if (len > sizeof data) len = sizeof data;
    if (out) memcpy(data, out, len);
    libusb_context *ctx;
    if (libusb_init(&ctx) != 0) {
        snprintf(err, errlen, "libusb_init failed");
        return CONF_USB_NO_BOARD;
    }
    libusb_device_handle *h = libusb_open_device_with_vid_pid(ctx, (uint16_t)vid, (uint16_t)pid);
    int rc = CONF_USB_NO_BOARD;
    if (!h) snprintf(err, errlen, "a second host found no TM3a board (USB %04x:%04x)", vid, pid);
    else rc = libusb_control_transfer(h, rt, req, 0, TM3_USB_INTERFACE, data, len, 2000);
    if (h) libusb_close(h);
    libusb_exit(ctx);
    return rc;
}

void conf_usb_release(struct conf_usb *u)
{
    if (u) unref(u);
}

/* 1 if frame f writes DMA_CTRL with START. */
static int starts_dma(const uint8_t *f, size_t len)
{
    return len == TM3_MSG_HDR_BYTES + 16 && tm3_get_le16(f + 6) == TM3_CMD_REG_WRITE &&
           tm3_get_le32(f + 16) == TM3_REG_DMA_CTRL && (tm3_get_le64(f + 24) & TM3_DMA_CTRL_START);
}

/* A request frame on its way out: window bookkeeping and bytes before DMA starts. */
static void request_seen(struct conf_usb *u, const uint8_t *f, size_t len)
{
    struct tm3_msg_hdr h;
    tm3_hdr_decode(f, &h);
    if (h.command == TM3_CMD_WINDOW_MAP && len == TM3_MSG_HDR_BYTES + 16) {
        uint32_t idx = tm3_get_le32(f + 16);
        uint64_t size = tm3_get_le64(f + 24);
        struct stat st;
        if (idx < TM3_NUM_WINDOWS && u->fd_in >= 0 && fstat(u->fd_in, &st) == 0 && S_ISREG(st.st_mode) &&
            size > 0 && (uint64_t)st.st_size >= size) {
            void *p = mmap(NULL, (size_t)size, PROT_READ | PROT_WRITE, MAP_SHARED, u->fd_in, 0);
            if (p != MAP_FAILED) {
                if (u->pend[idx].p) {
                    munmap(u->pend[idx].p, u->pend[idx].size);
                    close(u->pend[idx].fd);
                }
                u->pend[idx] = (struct mirror){p, (size_t)size, u->fd_in, size};
                u->fd_in = -1; /* kept with the mapping */
                u->pend_id[idx] = h.id;
            }
        }
    }
    if (h.command == TM3_CMD_TRACE && len == TM3_MSG_HDR_BYTES + 64) {
        uint32_t op = tm3_get_le32(f + 16);
        if (op == TM3_TRACE_OP_START && u->fd_in >= 0) {
            if (u->sink_fd >= 0) close(u->sink_fd);
            u->sink_fd = u->fd_in; /* the device holds the sink; its bytes come here at STOP */
            u->fd_in = -1;
        }
        if (op == TM3_TRACE_OP_STOP) u->stop_id = h.id;
    }
    if (h.command == TM3_CMD_REG_READ && len == TM3_MSG_HDR_BYTES + 8 && tm3_get_le32(f + 16) == TM3_REG_DMA_STATUS)
        u->status_read_id = h.id;
    if (h.command != TM3_CMD_REG_WRITE || len != TM3_MSG_HDR_BYTES + 16) return;
    uint32_t off = tm3_get_le32(f + 16);
    uint64_t v = tm3_get_le64(f + 24);
    if (off == TM3_REG_DMA_WINDOW || off == TM3_REG_DMA_LEN || off == TM3_REG_DMA_WIN_OFFSET) {
        unsigned k = h.id % 64; /* the value counts once the board accepts the write */
        u->wq[k].id = h.id;
        u->wq[k].off = off;
        u->wq[k].v = v;
        u->wq[k].used = 1;
    }
    if (off == TM3_REG_DMA_CTRL && (v & TM3_DMA_CTRL_START) && !u->running) {
        /* (a START while one runs is the board's to refuse; the window must not
         * change under a running transfer) */
        u->running = 1;
        /* Both directions: the device's copy equals the host's before the board moves bytes. */
        move(u, u->dma_win, u->dma_woff, u->dma_len, 1);
        if (v & TM3_DMA_CTRL_TO_HOST) {
            u->pull = 1;
            u->pull_win = u->dma_win;
            u->pull_off = u->dma_woff;
            u->pull_len = u->dma_len;
        }
    }
}

/* A device frame on its way to the cases: windows installed, bytes pulled when a
 * transfer to the host has ended. */
static void reply_seen(struct conf_usb *u, const uint8_t *f)
{
    struct tm3_msg_hdr h;
    tm3_hdr_decode(f, &h);
    uint16_t type = h.flags & TM3_MSGF_TYPE_MASK;
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++)
        if (type == TM3_MSGF_REPLY && h.command == TM3_CMD_WINDOW_MAP && u->pend[i].p && u->pend_id[i] == h.id) {
            if (h.status == 0) {
                if (u->win[i].p) {
                    munmap(u->win[i].p, u->win[i].size);
                    close(u->win[i].fd);
                }
                u->win[i] = u->pend[i];
            } else {
                munmap(u->pend[i].p, u->pend[i].size);
                close(u->pend[i].fd);
            }
            u->pend[i] = (struct mirror){.fd = -1};
        }
    if (type == TM3_MSGF_REPLY && h.command == TM3_CMD_TRACE && h.id == u->stop_id && h.status == 0 &&
        u->sink_fd >= 0) {
        sink_pull(u, u->sink_fd);
        close(u->sink_fd);
        u->sink_fd = -1;
    }
    unsigned k = h.id % 64;
    if (type == TM3_MSGF_REPLY && h.command == TM3_CMD_REG_WRITE && u->wq[k].used && u->wq[k].id == h.id) {
        u->wq[k].used = 0;
        if (h.status == 0) {
            if (u->wq[k].off == TM3_REG_DMA_WINDOW) u->dma_win = (uint32_t)u->wq[k].v;
            if (u->wq[k].off == TM3_REG_DMA_LEN) u->dma_len = (uint32_t)u->wq[k].v;
            if (u->wq[k].off == TM3_REG_DMA_WIN_OFFSET) u->dma_woff = u->wq[k].v;
        }
    }
    int ended = 0;
    if (type == TM3_MSGF_EVENT && h.command == TM3_CMD_IRQ && h.size >= 20 &&
        (tm3_get_le32(f + 16) & (TM3_IRQ_DMA_DONE | TM3_IRQ_DMA_ERROR)))
        ended = 1;
    if (type == TM3_MSGF_REPLY && h.command == TM3_CMD_REG_READ && h.id == u->status_read_id && h.status == 0 &&
        h.size == 24 && !(tm3_get_le64(f + 16) & TM3_DMA_STATUS_BUSY))
        ended = 1;
    if (ended && u->pull) move(u, u->pull_win, u->pull_off, u->pull_len, 0);
    if (ended) u->running = u->pull = 0;
}

static void *tunnel(void *arg)
{
    struct conf_usb *u = arg;
    int eof = 0;
    long long quiet_until = 0;
    while (!u->dev_over || u->rxn) {
        struct timeval tv = {0, 1000};
        libusb_handle_events_timeout_completed(u->ctx, &tv, NULL);
        serve_post(u);
        for (int i = 0; i < u->rxn; i++) {
            reply_seen(u, u->rxq[i]);
            size_t n = tm3_get_le32(u->rxq[i]);
            if (send(u->s, u->rxq[i], n, MSG_NOSIGNAL) != (ssize_t)n) u->dev_over = 1;
        }
        u->rxn = 0;
        if (eof) {
            if (quiet_until == 0) {
                struct timespec ts;
                clock_gettime(CLOCK_MONOTONIC, &ts);
                quiet_until = ts.tv_sec * 1000LL + ts.tv_nsec / 1000000 + 300;
            }
            struct timespec ts;
            clock_gettime(CLOCK_MONOTONIC, &ts);
            if (ts.tv_sec * 1000LL + ts.tv_nsec / 1000000 > quiet_until) break; /* last words delivered */
            continue;
        }
        struct pollfd p = {u->s, POLLIN, 0};
        if (poll(&p, 1, 0) <= 0) continue;
        union { char b[CMSG_SPACE(sizeof(int))]; struct cmsghdr align; } ctl;
        struct iovec iov = {u->tx + u->txlen, sizeof u->tx - u->txlen};
        struct msghdr m = {.msg_iov = &iov, .msg_iovlen = 1, .msg_control = ctl.b, .msg_controllen = sizeof ctl.b};
        ssize_t r = recvmsg(u->s, &m, MSG_CMSG_CLOEXEC);
        if (r < 0 && errno == EINTR) continue;
        for (struct cmsghdr *c = CMSG_FIRSTHDR(&m); r >= 0 && c; c = CMSG_NXTHDR(&m, c))
            if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_RIGHTS) {
                int fd;
                memcpy(&fd, CMSG_DATA(c), sizeof fd);
                if (u->fd_in >= 0) close(u->fd_in);
                u->fd_in = fd;
            }
        if (r <= 0) eof = 1;
        else u->txlen += (size_t)r;
        /* Whole frames go out together, in one transfer (§10), except that the
         * window bytes of a DMA go to the device before the frame that starts it. */
        size_t batch = 0;
        while (u->txlen - batch >= TM3_MSG_HDR_BYTES) {
            uint8_t *f = u->tx + batch;
            uint32_t size = tm3_get_le32(f);
            if (size < TM3_MSG_HDR_BYTES || size > TM3_MSG_MAX_BYTES) break; /* framing lost: goes out as it is */
            if (size > u->txlen - batch) break;
            if (starts_dma(f, size) && !u->running && batch) {
                frame_out(u, u->tx, batch);
                u->txlen -= batch;
                memmove(u->tx, u->tx + batch, u->txlen);
                batch = 0;
                f = u->tx;
            }
            request_seen(u, f, size);
            if (u->fd_in >= 0) { close(u->fd_in); u->fd_in = -1; }
            batch += size;
        }
        if (batch) {
            frame_out(u, u->tx, batch);
            u->txlen -= batch;
            memmove(u->tx, u->tx + batch, u->txlen);
        }
        if (u->txlen >= TM3_MSG_HDR_BYTES) {
            uint32_t size = tm3_get_le32(u->tx);
            if (size < TM3_MSG_HDR_BYTES || size > TM3_MSG_MAX_BYTES) { /* the board judges these bytes */
                frame_out(u, u->tx, u->txlen);
                u->txlen = 0;
            }
        }
        if (eof && u->txlen) { /* the stream ended inside a frame: it goes out short */
            frame_out(u, u->tx, u->txlen);
            u->txlen = 0;
        }
        out_flush(u);
    }
    out_flush(u);
    if (u->in) {
        libusb_cancel_transfer(u->in);
        for (int k = 0; k < 100 && !u->dev_over; k++) {
            struct timeval tv = {0, 10000};
            libusb_handle_events_timeout_completed(u->ctx, &tv, NULL);
        }
        struct timeval tv = {0, 10000};
        libusb_handle_events_timeout_completed(u->ctx, &tv, NULL);
        libusb_free_transfer(u->in);
    }
    serve_post(u); /* a request posted while the session ended */
    pthread_mutex_lock(&u->lock);
    u->gone = 1; /* later requests fail as the device's would */
    pthread_cond_broadcast(&u->cv);
    pthread_mutex_unlock(&u->lock);
    libusb_release_interface(u->h, 0);
    libusb_close(u->h);
    libusb_exit(u->ctx);
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) {
        if (u->win[i].p) { munmap(u->win[i].p, u->win[i].size); close(u->win[i].fd); }
        if (u->pend[i].p) { munmap(u->pend[i].p, u->pend[i].size); close(u->pend[i].fd); }
    }
    if (u->fd_in >= 0) close(u->fd_in);
    if (u->sink_fd >= 0) close(u->sink_fd);
    close(u->s); /* the cases see the end of the session */
    unref(u);
    return NULL;
}

int conf_usb_connect(const char *board, int *fd, struct conf_usb **handle, char *err, size_t errlen)
{
    unsigned vid = TM3_USB_VID, pid = TM3_USB_PID;
    if (board[3] == ':' && sscanf(board + 4, "%x:%x", &vid, &pid) != 2) {
        snprintf(err, errlen, "bad USB board '%s' (usb or usb:VID:PID)", board);
        return -1;
    }
    struct conf_usb *u = calloc(1, sizeof *u);
    if (!u) { snprintf(err, errlen, "out of memory"); return -1; }
    u->fd_in = -1;
    u->sink_fd = -1;
    pthread_mutex_init(&u->lock, NULL);
    pthread_cond_init(&u->cv, NULL);
    u->refs = handle ? 2 : 1;
    if (libusb_init(&u->ctx) != 0) { free(u); snprintf(err, errlen, "no TM3a board found (libusb)"); return -1; }
    u->h = libusb_open_device_with_vid_pid(u->ctx, (uint16_t)vid, (uint16_t)pid);
    if (!u->h) {
        libusb_exit(u->ctx);
        free(u);
        snprintf(err, errlen, "no TM3a board found (looked for USB %04x:%04x)", vid, pid);
        return -1;
    }
    int rc = libusb_claim_interface(u->h, TM3_USB_INTERFACE);
    if (rc) {
        snprintf(err, errlen, rc == LIBUSB_ERROR_BUSY ? "usb board %04x:%04x is busy: another host holds it"
                                                       : "usb board %04x:%04x: claim failed", vid, pid);
        libusb_close(u->h);
        libusb_exit(u->ctx);
        free(u);
        return rc == LIBUSB_ERROR_BUSY ? -2 : -1;
    }
    int sv[2];
    u->in = libusb_alloc_transfer(0);
    if (!u->in || socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) {
        snprintf(err, errlen, "socketpair: %s", strerror(errno));
        if (u->in) libusb_free_transfer(u->in);
        libusb_release_interface(u->h, 0);
        libusb_close(u->h);
        libusb_exit(u->ctx);
        free(u);
        return -1;
    }
    u->s = sv[1];
    libusb_fill_bulk_transfer(u->in, u->h, TM3_USB_EP_FRAME_IN, u->inbuf, sizeof u->inbuf, in_done, u, 0);
    if (libusb_submit_transfer(u->in) != 0) u->dev_over = 1;
    pthread_t t;
    if (pthread_create(&t, NULL, tunnel, u) != 0) {
        snprintf(err, errlen, "pthread_create failed");
        close(sv[0]);
        close(sv[1]);
        libusb_free_transfer(u->in);
        libusb_release_interface(u->h, 0);
        libusb_close(u->h);
        libusb_exit(u->ctx);
        free(u);
        return -1;
    }
    pthread_detach(t);
    *fd = sv[0];
    if (handle) *handle = u;
    return 0;
}
