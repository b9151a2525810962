/*
 * tm3drv_usb.c - the driver's USB transport (docs/protocol.md §10) through libusb:
 * finds a TM3a board by VID:PID (and serial), claims its vendor interface, sends
 * each request frame as one bulk OUT transfer and takes each reply or event as one
 * bulk IN transfer; the DMA window and the trace sink live in the device, their
 * bytes moved by a WINDOW_SEEK control request and one bulk transfer.  Every
 * transfer length and frame size is checked before use; a vanished device is
 * reported by name ("usb board 1d50:6140 serial X disconnected").
 */
#include "tm3drv.h"
#include "tm3drv_transport.h"
#include "tm3_usb.h"

#include <errno.h>
#include <inttypes.h>
#include <libusb.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define USB_CTRL_TIMEOUT_MS 2000 /* a control request the device must answer at once */

struct usb_link {
    libusb_context *ctx;
    libusb_device_handle *h;
    int claimed;     /* interface 0 is ours */
    char label[96];  /* "usb board VID:PID serial S" */
};

static int64_t now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* Milliseconds left to deadline for libusb (at least 1: libusb's 0 means forever). */
static unsigned left_ms(int64_t deadline)
{
    int64_t left = deadline - now_ms();
    return left < 1 ? 1u : left > 0x7fffffff ? 0x7fffffffu : (unsigned)left;
}

/* Turn a libusb failure into a driver code and a message naming the board. */
static int usb_fail(struct usb_link *u, int lrc, const char *what, char *msg, size_t msglen)
{
    switch (lrc) {
    case LIBUSB_ERROR_TIMEOUT:
        return TM3DRV_E_TIMEOUT; /* the caller words it */
    case LIBUSB_ERROR_NO_DEVICE:
        snprintf(msg, msglen, "%s disconnected during %s", u->label, what);
        return TM3DRV_E_CLOSED;
    case LIBUSB_ERROR_PIPE:
        snprintf(msg, msglen, "%s stalled %s (the device refused it)", u->label, what);
        return TM3DRV_E_PROTO;
    default:
        snprintf(msg, msglen, "%s: %s failed: %s", u->label, what, libusb_strerror(lrc));
        return TM3DRV_E_IO;
    }
}

/* A stalled frame endpoint: the board ended the session (§10), as a socket
 * board closes its connection; "" lets the caller word it like a close. */
static int session_over(struct usb_link *u, char *msg, size_t msglen)
{
    (void)u;
    snprintf(msg, msglen, "%s", "");
    return TM3DRV_E_CLOSED;
}

/* One bulk transfer of exactly len bytes on ep; a short one is an error. */
static int bulk_exact(struct usb_link *u, uint8_t ep, uint8_t *buf, size_t len, int64_t deadline,
                      const char *what, char *msg, size_t msglen)
{
    if (len > TM3_USB_SEEK_MAX_BYTES) {
        snprintf(msg, msglen, "%s: %s of %zu bytes is above one transfer", u->label, what, len);
        return TM3DRV_E_USAGE;
    }
    int got = 0;
    int lrc = libusb_bulk_transfer(u->h, ep, buf, (int)len, &got, left_ms(deadline));
    if (lrc == LIBUSB_ERROR_PIPE && ep == TM3_USB_EP_FRAME_OUT) return session_over(u, msg, msglen);
    if (lrc) return usb_fail(u, lrc, what, msg, msglen);
    if (got < 0 || (size_t)got != len) {
        snprintf(msg, msglen, "%s: short transfer in %s (%d of %zu bytes)", u->label, what, got, len);
        return TM3DRV_E_PROTO;
    }
    return 0;
}

static int usb_send(void *ctx, const uint8_t *frame, size_t len, int pass_fd, int64_t deadline, char *msg,
                    size_t msglen)
{
    struct usb_link *u = ctx;
    (void)pass_fd; /* USB carries no descriptors: windows and sinks live in the device */
    return bulk_exact(u, TM3_USB_EP_FRAME_OUT, (uint8_t *)(uintptr_t)frame, len, deadline, "a request frame",
                      msg, msglen);
}

static ssize_t usb_recv(void *ctx, uint8_t *buf, size_t cap, int64_t deadline, char *msg, size_t msglen)
{
    struct usb_link *u = ctx;
    if (cap < TM3_MSG_MAX_BYTES) {
        snprintf(msg, msglen, "%s: receive buffer of %zu bytes is below a frame", u->label, cap);
        return TM3DRV_E_USAGE;
    }
    int got = 0;
    int lrc = libusb_bulk_transfer(u->h, TM3_USB_EP_FRAME_IN, buf, (int)TM3_MSG_MAX_BYTES, &got, left_ms(deadline));
    if (lrc == LIBUSB_ERROR_TIMEOUT && got == 0) return TM3DRV_E_TIMEOUT;
    if (lrc == LIBUSB_ERROR_PIPE) return session_over(u, msg, msglen);
    if (lrc) return usb_fail(u, lrc, "a reply frame", msg, msglen);
    /* One transfer is one whole frame: its length must be the header's size. */
    uint32_t size = got >= 4 ? tm3_get_le32(buf) : 0;
    if (got < (int)TM3_MSG_HDR_BYTES || size != (uint32_t)got) {
        snprintf(msg, msglen, "%s sent a transfer of %d bytes that is not one frame (header size %" PRIu32 ")",
                 u->label, got, size);
        return TM3DRV_E_PROTO;
    }
    return got;
}

/* WINDOW_SEEK: tell the device what the next data transfer moves. */
static int seek(struct usb_link *u, uint64_t off, uint32_t len, uint32_t target, char *msg, size_t msglen)
{
    uint8_t s[TM3_USB_SEEK_BYTES];
    tm3_put_le64(s, off);
    tm3_put_le32(s + 8, len);
    tm3_put_le32(s + 12, target);
    int lrc = libusb_control_transfer(u->h, LIBUSB_REQUEST_TYPE_VENDOR | LIBUSB_RECIPIENT_INTERFACE |
                                      LIBUSB_ENDPOINT_OUT, TM3_USB_REQ_WINDOW_SEEK, 0, TM3_USB_INTERFACE,
                                      s, sizeof s, USB_CTRL_TIMEOUT_MS);
    if (lrc == (int)sizeof s) return 0;
    if (lrc >= 0) {
        snprintf(msg, msglen, "%s took %d of 16 WINDOW_SEEK bytes", u->label, lrc);
        return TM3DRV_E_PROTO;
    }
    char what[96];
    snprintf(what, sizeof what, "WINDOW_SEEK of %" PRIu32 " bytes at %" PRIu64 " (target %" PRIu32 ")", len, off,
             target);
    return usb_fail(u, lrc, what, msg, msglen);
}

static int usb_window_move(void *ctx, uint8_t *host, size_t win_offset, size_t len, int to_device, int64_t deadline,
                           char *msg, size_t msglen)
{
    struct usb_link *u = ctx;
    for (size_t done = 0; done < len;) {
        size_t n = len - done < TM3_USB_SEEK_MAX_BYTES ? len - done : TM3_USB_SEEK_MAX_BYTES;
        int rc = seek(u, win_offset + done, (uint32_t)n,
                      to_device ? TM3_USB_SEEK_TO_WINDOW : TM3_USB_SEEK_FROM_WINDOW, msg, msglen);
        if (!rc)
            rc = bulk_exact(u, to_device ? TM3_USB_EP_DATA_OUT : TM3_USB_EP_DATA_IN, host + done, n, deadline,
                            to_device ? "DMA window bytes to the device" : "DMA window bytes from the device",
                            msg, msglen);
        if (rc == TM3DRV_E_TIMEOUT) snprintf(msg, msglen, "%s: window bytes did not move in time", u->label);
        if (rc) return rc == TM3DRV_E_TIMEOUT ? TM3DRV_E_IO : rc;
        done += n;
    }
    return 0;
}

static int usb_sink_pull(void *ctx, int sink_fd, int64_t deadline, char *msg, size_t msglen)
{
    struct usb_link *u = ctx;
    uint8_t b[8];
    int lrc = libusb_control_transfer(u->h, LIBUSB_REQUEST_TYPE_VENDOR | LIBUSB_RECIPIENT_INTERFACE |
                                      LIBUSB_ENDPOINT_IN, TM3_USB_REQ_SINK_SIZE, 0, TM3_USB_INTERFACE, b, sizeof b,
                                      USB_CTRL_TIMEOUT_MS);
    if (lrc < 0) return usb_fail(u, lrc, "SINK_SIZE", msg, msglen);
    if (lrc != (int)sizeof b) {
        snprintf(msg, msglen, "%s answered SINK_SIZE with %d bytes, not 8", u->label, lrc);
        return TM3DRV_E_PROTO;
    }
    uint64_t size = tm3_get_le64(b);
    if (size > ((uint64_t)1 << 40)) {
        snprintf(msg, msglen, "%s reports a trace sink of %" PRIu64 " bytes", u->label, size);
        return TM3DRV_E_PROTO;
    }
    size_t chunk = TM3_USB_SEEK_MAX_BYTES;
    uint8_t *buf = malloc(chunk);
    if (!buf) {
        snprintf(msg, msglen, "out of memory");
        return TM3DRV_E_IO;
    }
    int rc = 0;
    for (uint64_t done = 0; !rc && done < size;) {
        uint32_t n = (uint32_t)(size - done < chunk ? size - done : chunk);
        rc = seek(u, done, n, TM3_USB_SEEK_FROM_SINK, msg, msglen);
        if (!rc) rc = bulk_exact(u, TM3_USB_EP_DATA_IN, buf, n, deadline, "trace sink bytes", msg, msglen);
        if (!rc && pwrite(sink_fd, buf, n, (off_t)done) != (ssize_t)n) {
            snprintf(msg, msglen, "write the trace sink: %s", strerror(errno));
            rc = TM3DRV_E_IO;
        }
        done += n;
    }
    free(buf);
    if (!rc && ftruncate(sink_fd, (off_t)size) != 0) {
        snprintf(msg, msglen, "truncate the trace sink: %s", strerror(errno));
        rc = TM3DRV_E_IO;
    }
    return rc == TM3DRV_E_TIMEOUT ? TM3DRV_E_IO : rc;
}

static void usb_close(void *ctx)
{
    struct usb_link *u = ctx;
    if (u->h) {
        if (u->claimed) libusb_release_interface(u->h, TM3_USB_INTERFACE);
        libusb_close(u->h);
    }
    if (u->ctx) libusb_exit(u->ctx);
    free(u);
}

static const struct tm3drv_transport usb_transport = {
    .name = "usb", .passes_fds = 0, .send = usb_send, .recv = usb_recv,
    .window_move = usb_window_move, .sink_pull = usb_sink_pull, .close = usb_close,
};

int tm3drv_spec_is_usb(const char *spec)
{
    return !strcmp(spec, "usb") || !strncmp(spec, "usb:", 4);
}

/* Parse one hex field of 1..4 digits ending at ':' or NUL; advances *s. */
static int hex16(const char **s, uint16_t *v)
{
    unsigned x = 0, n = 0;
    const char *p = *s;
    for (; *p && *p != ':'; p++, n++) {
        int c = *p;
        int h = c >= '0' && c <= '9' ? c - '0' : c >= 'a' && c <= 'f' ? c - 'a' + 10
              : c >= 'A' && c <= 'F' ? c - 'A' + 10 : -1;
        if (h < 0 || n >= 4) return -1;
        x = x * 16 + (unsigned)h;
    }
    if (n == 0) return -1;
    *v = (uint16_t)x;
    *s = p;
    return 0;
}

/* 1 if dev's active configuration has the TM3a vendor interface (§10). */
static int has_tm3_interface(libusb_device *dev)
{
    struct libusb_config_descriptor *cfg;
    if (libusb_get_active_config_descriptor(dev, &cfg) != 0 &&
        libusb_get_config_descriptor(dev, 0, &cfg) != 0)
        return 0;
    int ok = 0;
    for (int i = 0; i < cfg->bNumInterfaces && !ok; i++) {
        const struct libusb_interface *it = &cfg->interface[i];
        for (int a = 0; a < it->num_altsetting && !ok; a++) {
            const struct libusb_interface_descriptor *id = &it->altsetting[a];
            ok = id->bInterfaceNumber == TM3_USB_INTERFACE && id->bInterfaceClass == TM3_USB_CLASS &&
                 id->bInterfaceSubClass == TM3_USB_SUBCLASS && id->bInterfaceProtocol == TM3_USB_PROTOCOL &&
                 id->bNumEndpoints == 4;
        }
    }
    libusb_free_config_descriptor(cfg);
    return ok;
}

void *tm3drv_usb_open(const char *spec, const struct tm3drv_transport **tp, char *label, size_t labellen,
                      char *err, size_t errlen)
{
    uint16_t vid = TM3_USB_VID, pid = TM3_USB_PID;
    const char *want_serial = NULL;
    const char *p = spec + 3;
    if (*p == ':') {
        p++;
        if (hex16(&p, &vid) || *p++ != ':' || hex16(&p, &pid) || (*p && *p != ':') || (*p == ':' && !p[1])) {
            snprintf(err, errlen, "bad USB board '%s': use usb, usb:VID:PID or usb:VID:PID:SERIAL (VID, PID in hex)",
                     spec);
            return NULL;
        }
        if (*p == ':') want_serial = p + 1;
    }
    char what[128];
    snprintf(what, sizeof what, "USB %04x:%04x%s%.60s", vid, pid, want_serial ? " serial " : "",
             want_serial ? want_serial : "");
    struct usb_link *u = calloc(1, sizeof *u);
    if (!u) {
        snprintf(err, errlen, "out of memory");
        return NULL;
    }
    int lrc = libusb_init(&u->ctx);
    if (lrc) {
        /* No usbfs at all (a machine without USB): no board either. */
        snprintf(err, errlen, "no TM3a board found (looked for %s; libusb: %s)", what, libusb_strerror(lrc));
        u->ctx = NULL;
        usb_close(u);
        return NULL;
    }
    libusb_device **list;
    ssize_t n = libusb_get_device_list(u->ctx, &list);
    if (n < 0) {
        snprintf(err, errlen, "no TM3a board found (looked for %s; libusb: %s)", what, libusb_strerror((int)n));
        usb_close(u);
        return NULL;
    }
    char serial[64] = "", open_err[160] = "";
    for (ssize_t i = 0; i < n && !u->h; i++) {
        struct libusb_device_descriptor dd;
        if (libusb_get_device_descriptor(list[i], &dd) != 0 || dd.idVendor != vid || dd.idProduct != pid ||
            !has_tm3_interface(list[i]))
            continue;
        libusb_device_handle *h;
        lrc = libusb_open(list[i], &h);
        if (lrc) {
            snprintf(open_err, sizeof open_err, "; %04x:%04x on bus %u device %u cannot be opened: %s", vid, pid,
                     libusb_get_bus_number(list[i]), libusb_get_device_address(list[i]), libusb_strerror(lrc));
            continue;
        }
        serial[0] = 0;
        if (dd.iSerialNumber) {
            int sl = libusb_get_string_descriptor_ascii(h, dd.iSerialNumber, (unsigned char *)serial, sizeof serial);
            if (sl < 0) serial[0] = 0;
            for (int k = 0; serial[k]; k++)
                if (serial[k] < 0x20 || serial[k] > 0x7e) serial[k] = '?';
        }
        if (want_serial && strcmp(serial, want_serial)) {
            libusb_close(h);
            continue;
        }
        u->h = h;
    }
    libusb_free_device_list(list, 1);
    if (!u->h) {
        snprintf(err, errlen, "no TM3a board found (looked for %s with a vendor-class TM3a interface)%s", what,
                 open_err);
        usb_close(u);
        return NULL;
    }
    snprintf(u->label, sizeof u->label, "usb board %04x:%04x%s%.40s", vid, pid, serial[0] ? " serial " : "", serial);
    lrc = libusb_claim_interface(u->h, TM3_USB_INTERFACE);
    if (lrc == LIBUSB_ERROR_BUSY) {
        snprintf(err, errlen, "%s is busy: another host holds it (%s)", u->label, tm3_status_name(TM3_E_BOARD_BUSY));
        usb_close(u);
        return NULL;
    }
    if (lrc) {
        usb_fail(u, lrc, "claiming interface 0", err, errlen);
        usb_close(u);
        return NULL;
    }
    u->claimed = 1;
    snprintf(label, labellen, "%s", u->label);
    *tp = &usb_transport;
    return u;
}
