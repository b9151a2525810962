/*
 * tm3usbdev.c - tm3-usbdev, the bridge that presents a standing board (tm3emu
 * --socket) as the USB device of docs/protocol.md §10, for libusb hosts, without a
 * kernel gadget: an umockdev testbed holds the device's sysfs node and
 * descriptors, and an ioctl handler serves usbfs on its device node (capabilities,
 * claim and release, submit, reap and discard URBs).  Frames on the bulk frame
 * endpoints are forwarded to and from the board's socket (an OUT transfer's whole
 * frames in one write; one that ends inside a frame ends the board's input); the DMA windows and the
 * trace sink are memfds the bridge maps on the board in the host's place, their
 * bytes moved by WINDOW_SEEK and the data endpoints.  The command after "--" runs
 * under the testbed (libumockdev-preload) and the bridge exits with its status.
 *
 * Usage: tm3-usbdev --socket PATH [--serial S] [--unplug-after BYTES] [--no-device]
 *                   -- COMMAND [ARG...]
 * Every size and field from the host is checked before it is used; a request the
 * device cannot serve stalls (EPIPE), as a real device would.
 */
#include <errno.h>
#include <fcntl.h>
#include <glib.h>
#include <glib-unix.h>
#include <linux/usbdevice_fs.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <umockdev.h>
#include <unistd.h>

#include "tm3_proto.h"
#include "tm3_socket.h"
#include "tm3_usb.h"

#define DEVNODE "/dev/bus/usb/001/002"
#define REAP_WAIT_MS 2          /* a reap with an IN frame outstanding waits this long for the board */
#define REAP_BLOCK_MS 100       /* the longest a blocking REAPURB waits */
#define REPLY_WAIT_US 1000      /* how long a request transfer waits for the board's reply (reply_wait) */
#define SEND_TIMEOUT_MS 10000   /* the board must take a frame within this */
#define MAX_WINDOW_BYTES (256u << 20) /* largest window this device holds */
#define MAX_URBS 64             /* URBs in flight per host */

/* One URB the host submitted and the device has not given back yet. */
struct urb {
    UMockdevIoctlData *urb;  /* the host's struct usbdevfs_urb (resolved) */
    UMockdevIoctlData *buf;  /* its buffer (resolved; for a frame IN URB only when filled, and only
                              * the frame's bytes, not all 4096) */
    unsigned long addr;      /* host address of the struct, for DISCARDURB */
    UMockdevIoctlClient *c;  /* the host that submitted it */
    int done;                /* completed: status and actual_length are set */
};

/* The window table: the memfds the device mapped on the board per index; avail
 * is how much of it still exists (below size after WINDOW_TRUNCATE). */
struct window { int fd; uint8_t *p; size_t size, avail; };

/* The device and its one host connection (state of one bridge process). */
struct dev {
    const char *sock_path;
    const char *serial;
    uint64_t unplug_after;    /* data bytes after which the device vanishes (0: never) */
    uint64_t data_bytes;      /* window bytes moved so far */
    int gone;                 /* unplugged: every ioctl fails with ENODEV */
    UMockdevTestbed *tb;
    UMockdevIoctlClient *owner; /* the host that claimed interface 0 */
    int board;                /* socket to the board while claimed, else -1 */
    uint8_t rx[2 * TM3_MSG_MAX_BYTES]; /* board bytes not yet given to the host */
    size_t rx_len;
    struct urb urbs[MAX_URBS];
    int nurbs;
    struct window win[TM3_NUM_WINDOWS], pend_win[TM3_NUM_WINDOWS];
    uint16_t pend_win_id[TM3_NUM_WINDOWS];
    uint16_t unmap_id[TM3_NUM_WINDOWS];  /* WINDOW_UNMAP requests awaiting their reply */
    int unmap_pending[TM3_NUM_WINDOWS];
    int sink_fd, pend_sink_fd;
    uint16_t pend_sink_id;
    uint64_t seek_off;        /* WINDOW_SEEK state: what the next data transfer moves */
    uint32_t seek_len, seek_target, seek_index;
    int seek_armed;
    int status;               /* exit status of the command */
    int reap_empty;           /* the owner's last reap found nothing done: it is waiting, not draining */
    uint8_t halted;           /* endpoints that stalled and were not cleared (ep_bit), for GET_STATUS */
    GMainLoop *loop;
};

static void win_drop(struct window *w)
{
    if (w->p) munmap(w->p, w->size);
    if (w->fd >= 0) close(w->fd);
    w->p = NULL;
    w->fd = -1;
    w->size = w->avail = 0;
}

/* A memfd window of size bytes mapped here; 0 or -1. */
static int win_new(struct window *w, size_t size)
{
    w->fd = memfd_create("tm3-usb-window", MFD_CLOEXEC);
    if (w->fd < 0 || ftruncate(w->fd, (off_t)size) != 0) {
        win_drop(w);
        return -1;
    }
    w->p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, w->fd, 0);
    if (w->p == MAP_FAILED) {
        w->p = NULL;
        win_drop(w);
        return -1;
    }
    w->size = w->avail = size;
    return 0;
}

/* Forget the URBs host c submitted. */
static void drop_urbs(struct dev *v, UMockdevIoctlClient *c)
{
    for (int i = 0; i < v->nurbs;) {
        if (v->urbs[i].c != c) { i++; continue; }
        g_object_unref(v->urbs[i].urb);
        if (v->urbs[i].buf) g_object_unref(v->urbs[i].buf);
        v->urbs[i] = v->urbs[--v->nurbs];
    }
}

/* Forget the host's session: board connection, windows, URBs.  The trace sink
 * stays until a TRACE START replaces it (§10): the board completes it when the
 * session ends, and the next host may read it. */
static void session_end(struct dev *v)
{
    if (v->board >= 0) close(v->board); /* the board unmaps its windows on disconnect */
    v->board = -1;
    v->rx_len = 0;
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) {
        win_drop(&v->win[i]);
        win_drop(&v->pend_win[i]);
        v->unmap_pending[i] = 0;
    }
    if (v->pend_sink_fd >= 0) close(v->pend_sink_fd);
    v->pend_sink_fd = -1;
    drop_urbs(v, v->owner);
    v->seek_armed = 0;
    v->owner = NULL;
}

/* Connect to the board's socket (at claim). */
static int board_connect(struct dev *v)
{
    struct sockaddr_un sa = {.sun_family = AF_UNIX};
    if (strlen(v->sock_path) >= sizeof sa.sun_path) return -1;
    memcpy(sa.sun_path, v->sock_path, strlen(v->sock_path) + 1);
    int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (fd < 0) return -1;
    if (connect(fd, (struct sockaddr *)&sa, sizeof sa) != 0) {
        fprintf(stderr, "tm3-usbdev: cannot connect to the board at %s: %s\n", v->sock_path, strerror(errno));
        close(fd);
        return -1;
    }
    v->board = fd;
    return 0;
}

/* Send one frame to the board, with fd attached if >= 0.  0 or -1 (board gone). */
static int board_send(struct dev *v, const uint8_t *buf, size_t len, int fd)
{
    size_t done = 0;
    while (done < len) {
        ssize_t n = tm3_socket_send(v->board, buf, len, done, fd);
        if (n > 0) { done += (size_t)n; continue; }
        if (n < 0 && errno == EINTR) continue;
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            struct pollfd p = {.fd = v->board, .events = POLLOUT};
            if (poll(&p, 1, SEND_TIMEOUT_MS) <= 0) return -1;
            continue;
        }
        return -1;
    }
    return 0;
}

/* Read what the board has sent, waiting up to ms.  0, or -1 once the board closed
 * (what it sent before is kept). */
static int board_pull(struct dev *v, int ms)
{
    if (v->board < 0) return -1;
    if (v->rx_len == sizeof v->rx) return 0; /* full: the host must take frames first (a 0-byte recv is no close) */
    struct pollfd p = {.fd = v->board, .events = POLLIN};
    if (poll(&p, 1, ms) <= 0) return 0;
    ssize_t n = recv(v->board, v->rx + v->rx_len, sizeof v->rx - v->rx_len, MSG_DONTWAIT);
    if (n > 0) { v->rx_len += (size_t)n; return 0; }
    if (n < 0 && (errno == EAGAIN || errno == EINTR)) return 0;
    return -1;
}

/* A whole frame at the front of rx: its size, else 0.  A size protocol v1
 * forbids ends the session (the host then sees the device stall). */
static size_t rx_frame_len(struct dev *v)
{
    if (v->rx_len < TM3_MSG_HDR_BYTES) return 0;
    uint32_t size = tm3_get_le32(v->rx);
    if (size < TM3_MSG_HDR_BYTES || size > TM3_MSG_MAX_BYTES) return (size_t)-1;
    return v->rx_len >= size ? size : 0;
}

/* Note a board reply the device must act on (window and trace bookkeeping). */
static void reply_seen(struct dev *v, const uint8_t *f)
{
    struct tm3_msg_hdr h;
    tm3_hdr_decode(f, &h);
    if ((h.flags & TM3_MSGF_TYPE_MASK) != TM3_MSGF_REPLY) return;
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++)
        if (h.command == TM3_CMD_WINDOW_UNMAP && v->unmap_pending[i] && v->unmap_id[i] == h.id) {
            v->unmap_pending[i] = 0;
            if (h.status == 0) win_drop(&v->win[i]);
        }
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++)
        if (h.command == TM3_CMD_WINDOW_MAP && v->pend_win[i].fd >= 0 && v->pend_win_id[i] == h.id) {
            if (h.status == 0) {
                win_drop(&v->win[i]);
                v->win[i] = v->pend_win[i];
                v->pend_win[i] = (struct window){.fd = -1};
            } else {
                win_drop(&v->pend_win[i]);
            }
        }
    if (h.command == TM3_CMD_TRACE && v->pend_sink_fd >= 0 && v->pend_sink_id == h.id) {
        if (h.status == 0) {
            if (v->sink_fd >= 0) close(v->sink_fd);
            v->sink_fd = v->pend_sink_fd;
        } else {
            close(v->pend_sink_fd);
        }
        v->pend_sink_fd = -1;
    }
}

/* A request frame from the host on its way to the board: the device's memfd to
 * attach where the socket binding carries the host's (WINDOW_MAP, TRACE START),
 * else -1; WINDOW_UNMAP noted. */
static int request_fd(struct dev *v, const uint8_t *f, size_t len)
{
    struct tm3_msg_hdr h;
    tm3_hdr_decode(f, &h);
    int fd = -1;
    if (h.command == TM3_CMD_WINDOW_MAP && len == TM3_MSG_HDR_BYTES + 16) {
        uint32_t idx = tm3_get_le32(f + 16);
        uint64_t size = tm3_get_le64(f + 24);
        if (idx < TM3_NUM_WINDOWS && size > 0 && size <= MAX_WINDOW_BYTES) {
            win_drop(&v->pend_win[idx]);
            if (win_new(&v->pend_win[idx], (size_t)size) == 0) {
                v->pend_win_id[idx] = h.id;
                fd = v->pend_win[idx].fd;
            }
        }
    } else if (h.command == TM3_CMD_WINDOW_UNMAP && len == TM3_MSG_HDR_BYTES + 8) {
        uint32_t idx = tm3_get_le32(f + 16);
        if (idx < TM3_NUM_WINDOWS) { /* forgotten when the board says it forgot it */
            v->unmap_id[idx] = h.id;
            v->unmap_pending[idx] = 1;
        }
    } else if (h.command == TM3_CMD_TRACE && len >= TM3_MSG_HDR_BYTES + 4 &&
               tm3_get_le32(f + 16) == TM3_TRACE_OP_START) {
        if (v->pend_sink_fd >= 0) close(v->pend_sink_fd);
        v->pend_sink_fd = memfd_create("tm3-usb-trace", MFD_CLOEXEC);
        v->pend_sink_id = h.id;
        fd = v->pend_sink_fd;
    }
    return fd;
}

static int ep_bit(unsigned ep);

/* Complete URB i with status (0 or -errno) and actual bytes. */
static void urb_finish(struct dev *v, int i, int status, int actual)
{
    struct usbdevfs_urb *u = (struct usbdevfs_urb *)v->urbs[i].urb->data;
    int bit = u->type == USBDEVFS_URB_TYPE_BULK ? ep_bit(u->endpoint) : -1;
    if (status == -EPIPE && bit >= 0) v->halted |= (uint8_t)(1u << bit); /* a stall halts the endpoint */
    u->status = status;
    u->actual_length = actual;
    v->urbs[i].done = 1;
}

/* The device's descriptors (§10): device, then configuration 1 with its interface
 * and endpoints, as the sysfs record and GET_DESCRIPTOR give them. */
static const uint8_t desc[] = {
    /* device: USB 2.0, class per interface, EP0 64, VID, PID, bcdDevice 1.00, strings 1 2 3, 1 config */
    18, 1, 0x00, 0x02, 0, 0, 0, 64, TM3_USB_VID & 0xff, TM3_USB_VID >> 8, TM3_USB_PID & 0xff,
    TM3_USB_PID >> 8, 0x00, 0x01, 1, 2, 3, 1,
    /* configuration 1: 46 bytes, 1 interface, bus powered, 100 mA */
    9, 2, 46, 0, 1, 1, 0, 0x80, 50,
    /* interface 0: 4 endpoints, vendor class */
    9, 4, TM3_USB_INTERFACE, 0, 4, TM3_USB_CLASS, TM3_USB_SUBCLASS, TM3_USB_PROTOCOL, 0,
    7, 5, TM3_USB_EP_FRAME_OUT, 2, TM3_USB_MAX_PACKET & 0xff, TM3_USB_MAX_PACKET >> 8, 0,
    7, 5, TM3_USB_EP_FRAME_IN, 2, TM3_USB_MAX_PACKET & 0xff, TM3_USB_MAX_PACKET >> 8, 0,
    7, 5, TM3_USB_EP_DATA_OUT, 2, TM3_USB_MAX_PACKET & 0xff, TM3_USB_MAX_PACKET >> 8, 0,
    7, 5, TM3_USB_EP_DATA_IN, 2, TM3_USB_MAX_PACKET & 0xff, TM3_USB_MAX_PACKET >> 8, 0,
};
_Static_assert(sizeof desc == 18 + 46, "descriptor lengths");

#define DESC_DEVICE_BYTES 18
#define DESC_CONFIG_BYTES 46
static const char *const lang_strings[] = {"tm3rt", "TM3a ray tracer (emulated board over USB)"};

/* Bit of endpoint address ep in dev.halted, or -1 for none of the four (EP0 included). */
static int ep_bit(unsigned ep)
{
    switch (ep) {
    case TM3_USB_EP_FRAME_OUT: return 0;
    case TM3_USB_EP_FRAME_IN: return 1;
    case TM3_USB_EP_DATA_OUT: return 2;
    case TM3_USB_EP_DATA_IN: return 3;
    default: return -1;
    }
}

/* A standard request (USB 2.0 §9.4) the device answers: its data into d (cap
 * bytes), the length, or -1 for a STALL (a request error). */
static int standard_request(struct dev *v, uint8_t rt, uint8_t req, uint16_t val, uint16_t idx, uint16_t wlen,
                            uint8_t *d, size_t cap)
{
    int in = rt & 0x80, recip = rt & 0x1f, ep0 = idx == 0x00 || idx == 0x80, bit = ep_bit(idx);
    if (cap < 256) return -1;
    if (!in && wlen) return -1; /* none of the OUT requests below has a data stage */
    switch (req) {
    case 0: /* GET_STATUS: bus powered, no remote wakeup; an endpoint's halt */
        if (!in || val || wlen != 2) return -1;
        if (recip == 0 && idx == 0) { d[0] = d[1] = 0; return 2; }
        if (recip == 1 && idx == TM3_USB_INTERFACE) { d[0] = d[1] = 0; return 2; }
        if (recip == 2 && (ep0 || bit >= 0)) { d[0] = bit >= 0 ? (uint8_t)(v->halted >> bit & 1) : 0; d[1] = 0; return 2; }
        return -1;
    case 1: /* CLEAR_FEATURE: ENDPOINT_HALT only (no remote wakeup, no test mode) */
        if (in || rt != 0x02 || val != 0 || !(ep0 || bit >= 0)) return -1;
        if (bit >= 0) v->halted &= (uint8_t)~(1u << bit);
        return 0;
    case 6: { /* GET_DESCRIPTOR */
        if (rt != 0x80) return -1;
        unsigned type = val >> 8, index = val & 0xff;
        size_t n = 0;
        if (type == 1 && index == 0) {
            memcpy(d, desc, n = DESC_DEVICE_BYTES);
        } else if ((type == 2 || type == 7) && index == 0) { /* 7: other speed (full speed: 64-byte bulk) */
            memcpy(d, desc + DESC_DEVICE_BYTES, n = DESC_CONFIG_BYTES);
            if (type == 7) {
                d[1] = 7;
                for (size_t e = 18; e + 7 <= n; e += 7) { d[e + 4] = 64; d[e + 5] = 0; }
            }
        } else if (type == 6 && index == 0) { /* device qualifier: the device at the other speed */
            const uint8_t q[10] = {10, 6, 0x00, 0x02, 0, 0, 0, 64, 1, 0};
            memcpy(d, q, n = sizeof q);
        } else if (type == 3 && index == 0) {
            d[0] = 4; d[1] = 3; d[2] = 0x09; d[3] = 0x04; n = 4; /* one language: English (US) */
        } else if (type == 3 && index <= 3 && idx == 0x0409) { /* strings only in the language listed */
            const char *str = index == 3 ? v->serial : lang_strings[index - 1];
            size_t k = strlen(str);
            if (k > 126) k = 126;
            d[0] = (uint8_t)(2 + 2 * k); d[1] = 3;
            for (size_t j = 0; j < k; j++) { d[2 + 2 * j] = (uint8_t)str[j]; d[3 + 2 * j] = 0; }
            n = 2 + 2 * k;
        } else {
            return -1; /* BOS, unknown strings, other languages, other types */
        }
        return (int)(n < wlen ? n : wlen);
    }
    case 8: /* GET_CONFIGURATION: always configured (value 1) */
        if (rt != 0x80 || val || idx || wlen != 1) return -1;
        d[0] = 1;
        return 1;
    case 9: /* SET_CONFIGURATION 0 or 1 (usbfs sends its own ioctl; accepted here too) */
        return rt == 0x00 && val <= 1 && !idx ? 0 : -1;
    case 10: /* GET_INTERFACE: alternate setting 0 */
        if (rt != 0x81 || val || idx != TM3_USB_INTERFACE || wlen != 1) return -1;
        d[0] = 0;
        return 1;
    case 11: /* SET_INTERFACE: interface 0, setting 0 only */
        return rt == 0x01 && val == 0 && idx == TM3_USB_INTERFACE ? 0 : -1;
    default: /* SET_ADDRESS (the host controller's), SET_FEATURE, SET_DESCRIPTOR, SYNCH_FRAME */
        return -1;
    }
}

/* Serve a control URB at once (the standard requests, the vendor requests). */
static void control_urb(struct dev *v, int i)
{
    struct usbdevfs_urb *u = (struct usbdevfs_urb *)v->urbs[i].urb->data;
    uint8_t *b = v->urbs[i].buf->data;
    if (u->buffer_length < 8) { urb_finish(v, i, -EPIPE, 0); return; }
    uint8_t rt = b[0], req = b[1];
    uint16_t val = (uint16_t)(b[2] | b[3] << 8), wlen = (uint16_t)(b[6] | b[7] << 8);
    uint8_t *data = b + 8;
    if ((int)wlen > u->buffer_length - 8) { urb_finish(v, i, -EPIPE, 0); return; }
    if ((rt & 0x60) == 0) { /* standard requests */
        uint16_t idx = (uint16_t)(b[4] | b[5] << 8);
        uint8_t d[256];
        int n = standard_request(v, rt, req, val, idx, wlen, d, sizeof d);
        if (n < 0) { urb_finish(v, i, -EPIPE, 0); return; }
        memcpy(data, d, (size_t)n);
        urb_finish(v, i, 0, n);
        return;
    }
    if (rt == 0x41 && req == TM3_USB_REQ_WINDOW_SEEK && wlen == TM3_USB_SEEK_BYTES) {
        uint64_t off = tm3_get_le64(data);
        uint32_t len = tm3_get_le32(data + 8), target = tm3_get_le32(data + 12);
        size_t limit = 0;
        if (target == TM3_USB_SEEK_FROM_SINK) {
            struct stat st;
            if (v->sink_fd >= 0 && fstat(v->sink_fd, &st) == 0) limit = (size_t)st.st_size;
        } else if (target <= TM3_USB_SEEK_FROM_WINDOW && val < TM3_NUM_WINDOWS) {
            limit = v->win[val].avail;
        } else {
            limit = 0;
        }
        if (len == 0 || len > TM3_USB_SEEK_MAX_BYTES || off > limit || len > limit - off) {
            v->seek_armed = 0;
            urb_finish(v, i, -EPIPE, 0); /* outside the window, or no window: stall */
            return;
        }
        v->seek_off = off;
        v->seek_len = len;
        v->seek_target = target;
        v->seek_index = val;
        v->seek_armed = 1;
        urb_finish(v, i, 0, TM3_USB_SEEK_BYTES);
        return;
    }
    if (rt == 0x41 && req == TM3_USB_REQ_WINDOW_TRUNCATE && wlen == 8) {
        /* The window's memory from size on goes away, as a host file cut short
         * does on the socket: the board's DMA into it ends in E_WINDOW (§5). */
        uint64_t size = tm3_get_le64(data);
        struct window *w = val < TM3_NUM_WINDOWS ? &v->win[val] : NULL;
        if (!w || !w->p || size > w->avail || ftruncate(w->fd, (off_t)size) != 0) {
            urb_finish(v, i, -EPIPE, 0); /* no such window, or it would grow: stall */
            return;
        }
        w->avail = (size_t)size;
        urb_finish(v, i, 0, 8);
        return;
    }
    if (rt == 0xc1 && req == TM3_USB_REQ_SINK_SIZE && wlen == 8) {
        struct stat st;
        uint64_t size = v->sink_fd >= 0 && fstat(v->sink_fd, &st) == 0 ? (uint64_t)st.st_size : 0;
        tm3_put_le64(data, size);
        urb_finish(v, i, 0, 8);
        return;
    }
    if ((rt == 0x00 && req == 9) || (rt == 0x01 && req == 11)) { /* SET_CONFIGURATION, SET_INTERFACE */
        urb_finish(v, i, 0, 0);
        return;
    }
    urb_finish(v, i, -EPIPE, 0);
}

/* Serve a data-endpoint URB against the armed WINDOW_SEEK; -1: unplugged now. */
static int data_urb(struct dev *v, int i, int in)
{
    struct usbdevfs_urb *u = (struct usbdevfs_urb *)v->urbs[i].urb->data;
    uint8_t *b = v->urbs[i].buf->data;
    int want_in = v->seek_target != TM3_USB_SEEK_TO_WINDOW;
    if (!v->seek_armed || want_in != in || (uint32_t)u->buffer_length != v->seek_len) {
        v->seek_armed = 0;
        urb_finish(v, i, -EPIPE, 0); /* no seek, the wrong direction, or not its length: stall */
        return 0;
    }
    v->seek_armed = 0;
    if (v->unplug_after && v->data_bytes + v->seek_len > v->unplug_after) return -1;
    v->data_bytes += v->seek_len;
    if (v->seek_target == TM3_USB_SEEK_FROM_SINK) {
        ssize_t n = pread(v->sink_fd, b, v->seek_len, (off_t)v->seek_off);
        urb_finish(v, i, n == (ssize_t)v->seek_len ? 0 : -EPIPE, n > 0 ? (int)n : 0);
        return 0;
    }
    struct window *w = &v->win[v->seek_index];
    if (!w->p || v->seek_off + v->seek_len > w->avail) { /* unmapped or cut short since the seek */
        urb_finish(v, i, -EPIPE, 0);
        return 0;
    }
    if (in) memcpy(b, w->p + v->seek_off, v->seek_len);
    else memcpy(w->p + v->seek_off, b, v->seek_len);
    urb_finish(v, i, 0, (int)v->seek_len);
    return 0;
}

/* Fill IN frame URBs (in submission order) with whole frames from the board,
 * taking first what the board has sent without waiting (so a frame already in the
 * socket does not cost the host an empty reap). */
static void fill_frames(struct dev *v)
{
    if (v->board >= 0 && board_pull(v, 0) < 0) {
        close(v->board);
        v->board = -1;
    }
    for (int i = 0; i < v->nurbs; i++) {
        struct usbdevfs_urb *u = (struct usbdevfs_urb *)v->urbs[i].urb->data;
        if (v->urbs[i].done || u->endpoint != TM3_USB_EP_FRAME_IN) continue;
        size_t n = rx_frame_len(v);
        if (n == (size_t)-1) { urb_finish(v, i, -EPIPE, 0); continue; } /* the board broke framing */
        if (n == 0) {
            if (v->board < 0) urb_finish(v, i, -EPIPE, 0); /* board closed: stall the frame pipe */
            return;
        }
        if ((size_t)u->buffer_length < n) { urb_finish(v, i, -EOVERFLOW, 0); return; }
        GError *e = NULL;
        v->urbs[i].buf = umockdev_ioctl_data_resolve(v->urbs[i].urb, G_STRUCT_OFFSET(struct usbdevfs_urb, buffer),
                                                     n, &e);
        if (!v->urbs[i].buf) { g_clear_error(&e); urb_finish(v, i, -EFAULT, 0); continue; }
        memcpy(v->urbs[i].buf->data, v->rx, n);
        reply_seen(v, v->rx);
        v->rx_len -= n;
        memmove(v->rx, v->rx + n, v->rx_len);
        urb_finish(v, i, 0, (int)n);
    }
}

/* After request frames went to the board, with a frame IN URB already posted (a
 * host that keeps one posted, §10): wait up to REPLY_WAIT_US for the board's
 * answer and fill the URB, so the host reaps both transfers together instead of
 * coming back for the reply. */
static void reply_wait(struct dev *v)
{
    int posted = 0;
    for (int k = 0; k < v->nurbs && !posted; k++)
        posted = !v->urbs[k].done && v->urbs[k].c == v->owner &&
                 ((struct usbdevfs_urb *)v->urbs[k].urb->data)->endpoint == TM3_USB_EP_FRAME_IN;
    if (!posted) return;
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        if (rx_frame_len(v) != 0) break; /* a whole frame (or broken framing): fill */
        clock_gettime(CLOCK_MONOTONIC, &t);
        long us = (t.tv_sec - t0.tv_sec) * 1000000L + (t.tv_nsec - t0.tv_nsec) / 1000;
        if (us >= REPLY_WAIT_US) break;
        if (board_pull(v, 1) < 0) {
            close(v->board);
            v->board = -1;
            break;
        }
    }
    fill_frames(v);
}

/* The device vanishes (--unplug-after): every later ioctl fails with ENODEV. */
static void unplug(struct dev *v)
{
    fprintf(stderr, "tm3-usbdev: unplugging the device after %llu data bytes\n",
            (unsigned long long)v->data_bytes);
    v->gone = 1;
    session_end(v);
}

static void complete(UMockdevIoctlClient *c, long res, int err) { umockdev_ioctl_client_complete(c, res, err); }

/* The host's buffer at arg (len bytes), or NULL after failing the ioctl with EFAULT. */
static UMockdevIoctlData *resolve_or_fault(UMockdevIoctlClient *c, UMockdevIoctlData *arg, gsize len)
{
    GError *e = NULL;
    UMockdevIoctlData *d = umockdev_ioctl_data_resolve(arg, 0, len, &e);
    if (!d) {
        g_clear_error(&e);
        complete(c, -1, EFAULT);
    }
    return d;
}

/* SUBMITURB: take the URB; OUT frames go to the board now, the rest when served. */
static void submit(struct dev *v, UMockdevIoctlClient *c, UMockdevIoctlData *arg)
{
    if (v->nurbs >= MAX_URBS) { complete(c, -1, ENOMEM); return; }
    UMockdevIoctlData *ud = resolve_or_fault(c, arg, sizeof(struct usbdevfs_urb));
    if (!ud) return;
    struct usbdevfs_urb *u = (struct usbdevfs_urb *)ud->data;
    int is_ctrl = u->type == USBDEVFS_URB_TYPE_CONTROL && u->endpoint == 0;
    int is_bulk = u->type == USBDEVFS_URB_TYPE_BULK &&
                  (u->endpoint == TM3_USB_EP_FRAME_OUT || u->endpoint == TM3_USB_EP_FRAME_IN ||
                   u->endpoint == TM3_USB_EP_DATA_OUT || u->endpoint == TM3_USB_EP_DATA_IN);
    if (is_bulk && c != v->owner) { /* bulk endpoints need the claimed interface */
        g_object_unref(ud);
        complete(c, -1, EPERM);
        return;
    }
    if ((!is_ctrl && !is_bulk) || u->buffer_length < 0 || (uint32_t)u->buffer_length > TM3_USB_SEEK_MAX_BYTES + 8) {
        g_object_unref(ud);
        complete(c, -1, EINVAL);
        return;
    }
    int frame_in = is_bulk && u->endpoint == TM3_USB_EP_FRAME_IN; /* its buffer: resolved when filled */
    GError *e = NULL;
    UMockdevIoctlData *bd = frame_in ? NULL : umockdev_ioctl_data_resolve(ud, G_STRUCT_OFFSET(struct usbdevfs_urb,
                                                                                           buffer),
                                                                          (gsize)u->buffer_length, &e);
    if (!bd && !frame_in) { g_clear_error(&e); g_object_unref(ud); complete(c, -1, EFAULT); return; }
    int to_intf = is_ctrl && u->buffer_length >= 8 && ((bd->data[0] & 0x1f) == 1 || (bd->data[0] & 0x1f) == 2);
    if (is_ctrl && c != v->owner && u->buffer_length >= 8 && ((bd->data[0] & 0x60) == 0x40 || (to_intf && v->owner))) {
        /* The vendor requests, like the bulk endpoints, belong to the claim of
         * interface 0, their recipient: EBUSY as usbfs says it, a stall unclaimed.
         * Standard requests to the interface or an endpoint are another host's
         * only while nobody holds the claim (usbfs would claim it for them). */
        g_object_unref(bd);
        g_object_unref(ud);
        complete(c, -1, v->owner ? EBUSY : EPIPE);
        return;
    }
    int i = v->nurbs++;
    v->urbs[i] = (struct urb){.urb = ud, .buf = bd, .addr = ud->client_addr, .c = c};
    if (is_ctrl) {
        control_urb(v, i);
    } else if (u->endpoint == TM3_USB_EP_FRAME_OUT) {
        /* A transfer carries whole frames back to back.  One that ends inside a
         * frame (or in a header whose size protocol v1 forbids) ends the stream
         * there: the board gets the bytes and the end of its input, and answers
         * as §1 says (E_TRUNCATED or E_FRAME, then it ends the session). */
        /* The frames go to the board in one write, as the host wrote them, except
         * that a frame carrying an fd goes with its own. */
        size_t len = (size_t)u->buffer_length, off = 0, run = 0;
        int rc = len > TM3_USB_FRAMES_MAX_BYTES || v->board < 0 ? -1 : 0;
        while (!rc && off < len) {
            size_t left = len - off, size = left >= TM3_MSG_HDR_BYTES ? tm3_get_le32(bd->data + off) : 0;
            if (size < TM3_MSG_HDR_BYTES || size > TM3_MSG_MAX_BYTES || size > left) {
                rc = board_send(v, bd->data + run, len - run, -1);
                if (!rc) shutdown(v->board, SHUT_WR);
                run = off = len;
                break;
            }
            int fd = request_fd(v, bd->data + off, size);
            if (fd >= 0) {
                if (off > run) rc = board_send(v, bd->data + run, off - run, -1);
                if (!rc) rc = board_send(v, bd->data + off, size, fd);
                run = off + size;
            }
            off += size;
        }
        if (!rc && off > run) rc = board_send(v, bd->data + run, off - run, -1);
        if (rc) urb_finish(v, i, -EPIPE, 0); /* board gone: the frame pipe stalls */
        else urb_finish(v, i, 0, (int)len);
        if (!rc) reply_wait(v);
    } else if (u->endpoint == TM3_USB_EP_DATA_OUT || u->endpoint == TM3_USB_EP_DATA_IN) {
        if (data_urb(v, i, u->endpoint == TM3_USB_EP_DATA_IN) < 0) {
            unplug(v);
            complete(c, -1, ENODEV);
            return;
        }
    } else {
        fill_frames(v);
    }
    complete(c, 0, 0);
}

/* Index of the first completed URB of host c, or -1. */
static int first_done(const struct dev *v, UMockdevIoctlClient *c)
{
    for (int i = 0; i < v->nurbs; i++)
        if (v->urbs[i].done && v->urbs[i].c == c) return i;
    return -1;
}

/* REAPURB(NDELAY): hand back the first completed URB; with an IN frame URB
 * outstanding and the host's last reap empty too (it is waiting for a frame, not
 * collecting what just completed), wait up to REAP_WAIT_MS for the board first.  The blocking REAPURB
 * waits up to REAP_BLOCK_MS, then says EINTR (retry), so no host can hold the
 * handler, which serves every host, for long. */
static void reap(struct dev *v, UMockdevIoctlClient *c, UMockdevIoctlData *arg, int block)
{
    if (c == v->owner) fill_frames(v);
    int i = first_done(v, c);
    int wait = block || v->reap_empty;
    for (int waited = 0; i < 0 && c == v->owner && wait; waited += REAP_WAIT_MS) {
        int waiting_in = 0;
        for (int k = 0; k < v->nurbs; k++)
            if (((struct usbdevfs_urb *)v->urbs[k].urb->data)->endpoint == TM3_USB_EP_FRAME_IN) waiting_in = 1;
        if (!waiting_in || v->board < 0) break;
        if (board_pull(v, REAP_WAIT_MS) < 0) {
            close(v->board);
            v->board = -1;
        }
        fill_frames(v);
        i = first_done(v, c);
        if (!block || waited >= REAP_BLOCK_MS) break;
    }
    if (c == v->owner) v->reap_empty = i < 0;
    if (i < 0) { complete(c, -1, block ? EINTR : EAGAIN); return; }
    UMockdevIoctlData *p = resolve_or_fault(c, arg, sizeof(void *));
    if (!p) return;
    umockdev_ioctl_data_set_ptr(p, 0, v->urbs[i].urb);
    g_object_unref(p);
    g_object_unref(v->urbs[i].urb);
    if (v->urbs[i].buf) g_object_unref(v->urbs[i].buf);
    v->urbs[i] = v->urbs[--v->nurbs];
    complete(c, 0, 0);
}

/* DISCARDURB: an URB the host gave up on (a timed-out transfer) comes back -ENOENT. */
static void discard(struct dev *v, UMockdevIoctlClient *c, UMockdevIoctlData *arg)
{
    unsigned long addr = 0;
    if (arg->data_len >= (int)sizeof addr) memcpy(&addr, arg->data, sizeof addr);
    for (int i = 0; i < v->nurbs; i++)
        if (v->urbs[i].addr == addr && v->urbs[i].c == c && !v->urbs[i].done) {
            urb_finish(v, i, -ENOENT, 0);
            complete(c, 0, 0);
            return;
        }
    complete(c, -1, EINVAL);
}

/* GET_CAPABILITIES: what the board's usbfs node offers. */
static void get_capabilities(UMockdevIoctlClient *c, UMockdevIoctlData *arg)
{
    UMockdevIoctlData *d = resolve_or_fault(c, arg, sizeof(uint32_t));
    if (!d) return;
    uint32_t caps = USBDEVFS_CAP_BULK_SCATTER_GATHER | USBDEVFS_CAP_NO_PACKET_SIZE_LIM | USBDEVFS_CAP_ZERO_PACKET;
    memcpy(d->data, &caps, sizeof caps);
    g_object_unref(d);
    complete(c, 0, 0);
}

/* CLAIMINTERFACE: one host at a time; the first claim connects to the board. */
static void claim(struct dev *v, UMockdevIoctlClient *c, UMockdevIoctlData *arg)
{
    UMockdevIoctlData *d = resolve_or_fault(c, arg, sizeof(unsigned int));
    if (!d) return;
    unsigned ifn;
    memcpy(&ifn, d->data, sizeof ifn);
    g_object_unref(d);
    if (ifn != TM3_USB_INTERFACE) complete(c, -1, ENOENT);
    else if (v->owner && v->owner != c) complete(c, -1, EBUSY);
    else if (!v->owner && board_connect(v) != 0) complete(c, -1, EIO);
    else {
        v->owner = c;
        complete(c, 0, 0);
    }
}

/* CLEAR_HALT (libusb_clear_halt): CLEAR_FEATURE(ENDPOINT_HALT) on one of the four
 * bulk endpoints; ENOENT for any other, EBUSY while another host holds the claim. */
static void clear_halt(struct dev *v, UMockdevIoctlClient *c, UMockdevIoctlData *arg)
{
    UMockdevIoctlData *d = resolve_or_fault(c, arg, sizeof(unsigned int));
    if (!d) return;
    unsigned int ep;
    memcpy(&ep, d->data, sizeof ep);
    g_object_unref(d);
    int bit = ep_bit(ep);
    if (bit < 0) { complete(c, -1, ENOENT); return; }
    if (v->owner && v->owner != c) { complete(c, -1, EBUSY); return; }
    v->halted &= (uint8_t)~(1u << bit);
    complete(c, 0, 0);
}

/* Every usbfs ioctl of every host: each is completed here, so the handler always claims it. */
static gboolean on_ioctl(UMockdevIoctlBase *h, UMockdevIoctlClient *c, gpointer data)
{
    struct dev *v = data;
    (void)h;
    UMockdevIoctlData *arg = umockdev_ioctl_client_get_arg(c);
    unsigned long req = umockdev_ioctl_client_get_request(c);
    if (v->gone) {
        complete(c, -1, ENODEV);
        return TRUE;
    }
    switch (req) {
    case USBDEVFS_GET_CAPABILITIES: get_capabilities(c, arg); break;
    case USBDEVFS_CLAIMINTERFACE: claim(v, c, arg); break;
    case USBDEVFS_RELEASEINTERFACE:
        if (v->owner == c) session_end(v);
        complete(c, 0, 0);
        break;
    case USBDEVFS_SUBMITURB: submit(v, c, arg); break;
    case USBDEVFS_REAPURB:
    case USBDEVFS_REAPURBNDELAY: reap(v, c, arg, req == USBDEVFS_REAPURB); break;
    case USBDEVFS_DISCARDURB: discard(v, c, arg); break;
    case USBDEVFS_CLEAR_HALT: clear_halt(v, c, arg); break;
    case USBDEVFS_RESETEP:
    case USBDEVFS_SETINTERFACE:
    case USBDEVFS_SETCONFIGURATION: complete(c, 0, 0); break;
    default: complete(c, -1, ENOTTY); break;
    }
    return TRUE;
}

/* A host closed the device node (or died): its claim and session end. */
static void on_vanished(UMockdevIoctlBase *h, UMockdevIoctlClient *c, gpointer data)
{
    struct dev *v = data;
    (void)h;
    if (v->owner == c) session_end(v);
    drop_urbs(v, c);
}

/* The sysfs record of the device: descriptors as §10 gives them. */
static char *device_record(const struct dev *v)
{
    char hex[2 * sizeof desc + 1];
    for (size_t i = 0; i < sizeof desc; i++) snprintf(hex + 2 * i, 3, "%02x", desc[i]);
    return g_strdup_printf("P: /devices/pci0000:00/0000:00:14.0/usb1/1-1\n"
                           "N: bus/usb/001/002\n"
                           "E: SUBSYSTEM=usb\nE: DEVTYPE=usb_device\nE: DRIVER=usb\n"
                           "E: DEVNAME=" DEVNODE "\nE: BUSNUM=001\nE: DEVNUM=002\n"
                           "A: busnum=1\\n\nA: devnum=2\\n\nA: bConfigurationValue=1\\n\nA: speed=480\\n\n"
                           "A: idVendor=%04x\\n\nA: idProduct=%04x\\n\nA: serial=%s\\n\n"
                           "A: manufacturer=%s\\n\nA: product=%s\\n\n"
                           "H: descriptors=%s\n",
                           TM3_USB_VID, TM3_USB_PID, v->serial, lang_strings[0], lang_strings[1], hex);
}

static void on_child_exit(GPid pid, gint status, gpointer data)
{
    struct dev *v = data;
    (void)pid;
    v->status = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    g_main_loop_quit(v->loop);
}

/* Start the command under the testbed's preload (ASan tolerates a preload first). */
static int spawn(char **argv, GPid *pid)
{
    const char *pre = getenv("LD_PRELOAD");
    char *lp = g_strdup_printf("libumockdev-preload.so.0%s%s", pre && *pre ? ":" : "", pre ? pre : "");
    const char *asan = getenv("ASAN_OPTIONS");
    char *ao = g_strdup_printf("%s%sverify_asan_link_order=0", asan ? asan : "", asan && *asan ? ":" : "");
    pid_t p = fork();
    if (p == 0) {
        setenv("LD_PRELOAD", lp, 1);
        setenv("ASAN_OPTIONS", ao, 1);
        execvp(argv[0], argv);
        fprintf(stderr, "tm3-usbdev: cannot run %s: %s\n", argv[0], strerror(errno));
        _exit(127);
    }
    g_free(lp);
    g_free(ao);
    if (p < 0) return -1;
    *pid = p;
    return 0;
}

/* The usage text: on stdout for --help (why NULL, exit 0), else after why on stderr (exit 2). */
static int usage(const char *why)
{
    FILE *f = why ? stderr : stdout;
    if (why) fprintf(f, "tm3-usbdev: %s\n", why);
    fprintf(f, "usage: tm3-usbdev --socket PATH [--serial S] [--unplug-after BYTES] -- COMMAND [ARG...]\n"
            "       tm3-usbdev --no-device -- COMMAND [ARG...]\n"
            "Presents the board serving PATH (tm3emu --socket) as USB device %04x:%04x (docs/protocol.md §10)\n"
            "to COMMAND, run under an umockdev testbed; exits with COMMAND's status.\n"
            "  --socket PATH         the standing board to present (required unless --no-device)\n"
            "  --serial S            the device's serial number, 1 .. 60 characters (default TM3A-EMU-0001)\n"
            "  --unplug-after BYTES  unplug the device when more than BYTES window bytes would have moved\n"
            "  --no-device           run COMMAND on a bus with no board\n"
            "  -h, --help            this text\n", TM3_USB_VID, TM3_USB_PID);
    return why ? 2 : 0;
}

int main(int argc, char **argv)
{
    struct dev v = {.serial = "TM3A-EMU-0001", .board = -1, .sink_fd = -1, .pend_sink_fd = -1};
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) v.win[i].fd = v.pend_win[i].fd = -1;
    int no_device = 0, i = 1;
    for (; i < argc && strcmp(argv[i], "--"); i++) {
        if (!strcmp(argv[i], "--socket") && i + 1 < argc) v.sock_path = argv[++i];
        else if (!strcmp(argv[i], "--serial") && i + 1 < argc) v.serial = argv[++i];
        else if (!strcmp(argv[i], "--unplug-after") && i + 1 < argc) {
            char *end;
            v.unplug_after = strtoull(argv[++i], &end, 10);
            if (*end || !v.unplug_after) return usage("--unplug-after needs a byte count above 0");
        } else if (!strcmp(argv[i], "--no-device")) no_device = 1;
        else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) return usage(NULL);
        else return usage("unknown option");
    }
    if (i + 1 >= argc) return usage("no command after --");
    if (!no_device && !v.sock_path) return usage("--socket PATH names the board");
    if (strlen(v.serial) > 60 || !*v.serial) return usage("--serial must be 1 .. 60 characters");
    signal(SIGPIPE, SIG_IGN);
    /* umockdev's preload calls usleep(0) in every emulated ioctl; with Linux's
     * default 50 us timer slack each sleeps about 50 us, 5 or 6 per register round
     * trip (strace).  A 1 ns slack, inherited by the command, makes them yields
     * (docs/protocol.md §10 "Round trips", docs/results/bench_usb.md). */
    if (prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL) != 0)
        fprintf(stderr, "tm3-usbdev: cannot lower the timer slack (%s): USB round trips stay slow\n", strerror(errno));

    v.tb = umockdev_testbed_new();
    UMockdevIoctlBase *handler = umockdev_ioctl_base_new();
    g_signal_connect(handler, "handle-ioctl", G_CALLBACK(on_ioctl), &v);
    g_signal_connect(handler, "client-vanished", G_CALLBACK(on_vanished), &v);
    if (!no_device) {
        GError *e = NULL;
        if (!umockdev_testbed_attach_ioctl(v.tb, DEVNODE, handler, &e)) {
            fprintf(stderr, "tm3-usbdev: umockdev cannot serve %s: %s\n", DEVNODE, e ? e->message : "?");
            return 1;
        }
        char *rec = device_record(&v);
        if (!umockdev_testbed_add_from_string(v.tb, rec, &e)) {
            fprintf(stderr, "tm3-usbdev: umockdev refused the device record: %s\n", e ? e->message : "?");
            return 1;
        }
        g_free(rec);
    }
    GPid pid;
    if (spawn(argv + i + 1, &pid) != 0) {
        fprintf(stderr, "tm3-usbdev: fork: %s\n", strerror(errno));
        return 1;
    }
    v.loop = g_main_loop_new(NULL, FALSE);
    g_child_watch_add(pid, on_child_exit, &v);
    g_main_loop_run(v.loop);
    session_end(&v);
    if (v.sink_fd >= 0) close(v.sink_fd);
    g_main_loop_unref(v.loop);
    g_object_unref(handler);
    g_object_unref(v.tb);
    return v.status;
}
