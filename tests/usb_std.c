/*
 * usb_std.c - tm3-usbstd: checks, with one libusb call each, that a USB device
 * 1d50:6140 answers the standard requests of USB 2.0 §9.4 a device must
 * (GET_STATUS of device, interface and every endpoint, GET_DESCRIPTOR of the device,
 * its configuration, qualifier and every string it announces in the language it
 * lists, GET_CONFIGURATION, GET_INTERFACE, CLEAR_FEATURE(ENDPOINT_HALT) on each
 * endpoint) and refuses others with a STALL.  Run under tm3-usbdev by
 * tests/test_usb.c; prints "ok WHAT" or "FAIL WHAT: why" per check, exits 0 if all
 * passed.  Usage: tm3-usbstd [SERIAL]
 */
#include <libusb.h>
#include <stdio.h>
#include <string.h>

#include "tm3_usb.h"

static int failures;

/* Record one check's verdict. */
static void verdict(const char *what, int ok, const char *why)
{
    if (ok) printf("ok %s\n", what);
    else printf("FAIL %s: %s\n", what, why), failures++;
}

/* One standard IN request; its length or a libusb error. */
static int std_in(libusb_device_handle *h, uint8_t rt, uint8_t req, uint16_t val, uint16_t idx, uint8_t *buf,
                  uint16_t len)
{
    return libusb_control_transfer(h, rt, req, val, idx, buf, len, 2000);
}

/* The request must STALL (LIBUSB_ERROR_PIPE). */
static void must_stall(libusb_device_handle *h, const char *what, uint8_t rt, uint8_t req, uint16_t val, uint16_t idx,
                       uint16_t len)
{
    uint8_t buf[256];
    int r = libusb_control_transfer(h, rt, req, val, idx, len ? buf : NULL, len, 2000);
    verdict(what, r == LIBUSB_ERROR_PIPE, r >= 0 ? "answered, expected a STALL" : libusb_error_name(r));
}

/* String descriptor idx in language 0x0409 as ASCII must equal want. */
static void string_is(libusb_device_handle *h, uint8_t idx, const char *want)
{
    uint8_t buf[256];
    char what[64], got[128] = "";
    snprintf(what, sizeof what, "GET_DESCRIPTOR string %u (0x0409)", idx);
    int r = std_in(h, 0x80, LIBUSB_REQUEST_GET_DESCRIPTOR, (uint16_t)(3 << 8 | idx), 0x0409, buf, sizeof buf);
    if (r < 2 || buf[1] != 3 || buf[0] != r || (r & 1)) {
        verdict(what, 0, r < 0 ? libusb_error_name(r) : "malformed string descriptor");
        return;
    }
    size_t k = 0;
    for (int j = 2; j + 1 < r && k + 1 < sizeof got; j += 2) got[k++] = buf[j + 1] ? '?' : (char)buf[j];
    got[k] = 0;
    verdict(what, !strcmp(got, want), got);
}

int main(int argc, char **argv)
{
    const char *serial = argc > 1 ? argv[1] : "TM3A-EMU-0001";
    libusb_context *ctx;
    if (libusb_init(&ctx) != 0) { fprintf(stderr, "libusb_init failed\n"); return 2; }
    libusb_device_handle *h = libusb_open_device_with_vid_pid(ctx, TM3_USB_VID, TM3_USB_PID);
    if (!h) { fprintf(stderr, "no device %04x:%04x\n", TM3_USB_VID, TM3_USB_PID); libusb_exit(ctx); return 2; }
    uint8_t buf[256];
    int r = std_in(h, 0x80, LIBUSB_REQUEST_GET_STATUS, 0, 0, buf, 2);
    verdict("GET_STATUS device", r == 2 && buf[0] == 0 && buf[1] == 0, r < 0 ? libusb_error_name(r) : "not 2 zero bytes");
    r = std_in(h, 0x81, LIBUSB_REQUEST_GET_STATUS, 0, TM3_USB_INTERFACE, buf, 2);
    verdict("GET_STATUS interface 0", r == 2 && buf[0] == 0, r < 0 ? libusb_error_name(r) : "not 2 zero bytes");
    const uint8_t eps[] = {0x00, TM3_USB_EP_FRAME_OUT, TM3_USB_EP_FRAME_IN, TM3_USB_EP_DATA_OUT, TM3_USB_EP_DATA_IN};
    for (size_t i = 0; i < sizeof eps; i++) {
        char what[48];
        snprintf(what, sizeof what, "GET_STATUS endpoint 0x%02x", eps[i]);
        r = std_in(h, 0x82, LIBUSB_REQUEST_GET_STATUS, 0, eps[i], buf, 2);
        verdict(what, r == 2 && buf[1] == 0 && buf[0] <= 1, r < 0 ? libusb_error_name(r) : "not a halt status");
    }
    r = std_in(h, 0x80, LIBUSB_REQUEST_GET_DESCRIPTOR, 1 << 8, 0, buf, 64);
    verdict("GET_DESCRIPTOR device", r == 18 && buf[1] == 1 && buf[14] == 1 && buf[15] == 2 && buf[16] == 3,
            r < 0 ? libusb_error_name(r) : "not the 18-byte device descriptor with strings 1 2 3");
    r = std_in(h, 0x80, LIBUSB_REQUEST_GET_DESCRIPTOR, 2 << 8, 0, buf, 255);
    verdict("GET_DESCRIPTOR configuration", r == 46 && buf[1] == 2 && buf[5] == 1,
            r < 0 ? libusb_error_name(r) : "not the 46-byte configuration 1");
    r = std_in(h, 0x80, LIBUSB_REQUEST_GET_DESCRIPTOR, 2 << 8, 0, buf, 9);
    verdict("GET_DESCRIPTOR configuration, first 9 bytes", r == 9 && buf[2] == 46, "not cut to wLength");
    r = std_in(h, 0x80, LIBUSB_REQUEST_GET_DESCRIPTOR, 6 << 8, 0, buf, 10);
    verdict("GET_DESCRIPTOR device qualifier", r == 10 && buf[1] == 6, r < 0 ? libusb_error_name(r) : "malformed");
    r = std_in(h, 0x80, LIBUSB_REQUEST_GET_DESCRIPTOR, 3 << 8, 0, buf, 255);
    verdict("GET_DESCRIPTOR string 0 (languages: 0x0409)", r == 4 && buf[1] == 3 && buf[2] == 0x09 && buf[3] == 0x04,
            r < 0 ? libusb_error_name(r) : "not the one language 0x0409");
    string_is(h, 1, "tm3rt");
    string_is(h, 2, "TM3a ray tracer (emulated board over USB)");
    string_is(h, 3, serial);
    r = std_in(h, 0x80, LIBUSB_REQUEST_GET_CONFIGURATION, 0, 0, buf, 1);
    verdict("GET_CONFIGURATION", r == 1 && buf[0] == 1, r < 0 ? libusb_error_name(r) : "not configuration 1");
    r = std_in(h, 0x81, LIBUSB_REQUEST_GET_INTERFACE, 0, TM3_USB_INTERFACE, buf, 1);
    verdict("GET_INTERFACE 0", r == 1 && buf[0] == 0, r < 0 ? libusb_error_name(r) : "not setting 0");
    r = libusb_claim_interface(h, TM3_USB_INTERFACE);
    verdict("claim interface 0", r == 0, libusb_error_name(r));
    for (size_t i = 1; i < sizeof eps; i++) {
        char what[64];
        snprintf(what, sizeof what, "libusb_clear_halt 0x%02x", eps[i]);
        r = libusb_clear_halt(h, eps[i]);
        verdict(what, r == 0, libusb_error_name(r));
        snprintf(what, sizeof what, "CLEAR_FEATURE(ENDPOINT_HALT) 0x%02x", eps[i]);
        r = libusb_control_transfer(h, 0x02, LIBUSB_REQUEST_CLEAR_FEATURE, 0, eps[i], NULL, 0, 2000);
        verdict(what, r == 0, libusb_error_name(r));
        r = std_in(h, 0x82, LIBUSB_REQUEST_GET_STATUS, 0, eps[i], buf, 2);
        snprintf(what, sizeof what, "GET_STATUS 0x%02x after the clear", eps[i]);
        verdict(what, r == 2 && buf[0] == 0, r < 0 ? libusb_error_name(r) : "still halted");
    }
    r = libusb_clear_halt(h, 0x03);
    verdict("libusb_clear_halt 0x03 (no such endpoint) refused", r < 0, "accepted");
    must_stall(h, "GET_DESCRIPTOR string 1 in language 0x0407", 0x80, 6, 3 << 8 | 1, 0x0407, 255);
    must_stall(h, "GET_DESCRIPTOR string 4 (not announced)", 0x80, 6, 3 << 8 | 4, 0x0409, 255);
    must_stall(h, "GET_DESCRIPTOR BOS (USB 2.0 device)", 0x80, 6, 15 << 8, 0, 255);
    must_stall(h, "GET_DESCRIPTOR configuration 1 (there is one)", 0x80, 6, 2 << 8 | 1, 0, 255);
    must_stall(h, "GET_STATUS endpoint 0x03 (no such endpoint)", 0x82, 0, 0, 0x03, 2);
    must_stall(h, "SET_FEATURE(DEVICE_REMOTE_WAKEUP)", 0x00, 3, 1, 0, 0);
    must_stall(h, "CLEAR_FEATURE(DEVICE_REMOTE_WAKEUP)", 0x00, 1, 1, 0, 0);
    must_stall(h, "SET_ADDRESS", 0x00, 5, 9, 0, 0);
    must_stall(h, "SET_DESCRIPTOR", 0x00, 7, 1 << 8, 0, 18);
    must_stall(h, "SYNCH_FRAME on a bulk endpoint", 0x82, 12, 0, TM3_USB_EP_DATA_IN, 2);
    must_stall(h, "standard request 0x42", 0x80, 0x42, 0, 0, 8);
    libusb_release_interface(h, TM3_USB_INTERFACE);
    libusb_close(h);
    libusb_exit(ctx);
    printf("%d failed\n", failures);
    return failures ? 1 : 0;
}
