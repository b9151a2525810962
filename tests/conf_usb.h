/*
 * conf_usb.h - tm3-conformance's USB host (tests/conf_usb.c): the suite's cases
 * speak to a socket; over USB that socket's other end is a thread carrying the
 * stream to the board's USB device (docs/protocol.md §10).
 */
#ifndef CONF_USB_H
#define CONF_USB_H

#include <stddef.h>

/* 1 if --board names a USB board ("usb", "usb:VID:PID") rather than a socket. */
int conf_usb_is_usb(const char *board);
/* Claim the USB board and give *fd, the cases' end of the stream.  0; -2 when
 * another host holds the board (EBUSY on the claim, the binding's busy); -1 with
 * err set otherwise. */
int conf_usb_connect(const char *board, int *fd, char *err, size_t errlen);

#endif
