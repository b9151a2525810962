/*
 * conf_usb.h - tm3-conformance's USB host (tests/conf_usb.c): the suite's cases
 * speak to a socket; over USB that socket's other end is a thread carrying the
 * stream to the board's USB device (docs/protocol.md §10).  The cases that test
 * the binding itself reach the device's control and data transfers of their own
 * session through the handle.
 */
#ifndef CONF_USB_H
#define CONF_USB_H

#include <stddef.h>
#include <stdint.h>

struct conf_usb; /* one host session: the claim, its thread, the stream */

/* 1 if --board names a USB board ("usb", "usb:VID:PID") rather than a socket. */
int conf_usb_is_usb(const char *board);
/* Claim the USB board and give *fd, the cases' end of the stream, and (when
 * handle is not NULL) *handle for the requests below; release it with
 * conf_usb_release.  0; -2 when another host holds the board (EBUSY on the
 * claim, the binding's busy); -1 with err set otherwise. */
int conf_usb_connect(const char *board, int *fd, struct conf_usb **handle, char *err, size_t errlen);
/* A control transfer in the session (after the frames written so far reached
 * the board): libusb's result (bytes moved, or LIBUSB_ERROR_*). */
int conf_usb_control(struct conf_usb *u, uint8_t rt, uint8_t req, uint16_t val, uint16_t idx, uint8_t *data,
                     uint16_t len);
/* A bulk transfer of len bytes on endpoint ep; *got the bytes moved.  libusb's
 * result; after a stall the halt is cleared, as a host does. */
int conf_usb_bulk(struct conf_usb *u, uint8_t ep, uint8_t *buf, int len, int *got);
/* Copy the device's trace sink into file fd (SINK_SIZE, WINDOW_SEEK target 2).
 * 0, or -1 if the device refused. */
int conf_usb_sink_fetch(struct conf_usb *u, int fd);
/* Results besides byte counts: a stall (LIBUSB_ERROR_PIPE), no board to ask. */
#define CONF_USB_STALL (-9)
#define CONF_USB_NO_BOARD (-1000)
/* A name for a result of the calls above. */
const char *conf_usb_errname(int rc);
/* A second host, which does not claim the board, sends vendor request (rt, req)
 * with len data bytes (out's, or zeros): libusb's result, or CONF_USB_NO_BOARD
 * with err. */
int conf_usb_unclaimed_control(const char *board, uint8_t rt, uint8_t req, const uint8_t *out, uint16_t len,
                               char *err, size_t errlen);
/* The cases are done with the handle. */
void conf_usb_release(struct conf_usb *u);

#endif
