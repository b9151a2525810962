/*
 * tm3_usb.h - the USB binding of host link protocol v1 (docs/protocol.md §10):
 * the numbers a USB-attached TM3a board and the host driver's USB transport
 * share.  The frames are those of tm3_proto.h in bulk transfers (whole frames back
 * to back going out, one frame per transfer coming in); the
 * DMA window lives in the device and its bytes move in bulk transfers on a second
 * pair of endpoints, addressed by a vendor control request (WINDOW_SEEK).  The
 * bridge that presents an emulated board as this device is emulator/usbdev/tm3usbdev.c.
 */
#ifndef TM3_USB_H
#define TM3_USB_H

#include <stdint.h>

/* Identity: the default the host looks for (openmoko-style test VID:PID). */
#define TM3_USB_VID 0x1d50u
#define TM3_USB_PID 0x6140u

/* Interface 0: vendor class, subclass 'T', protocol = protocol major version. */
#define TM3_USB_INTERFACE 0u
#define TM3_USB_CLASS 0xffu
#define TM3_USB_SUBCLASS 0x54u
#define TM3_USB_PROTOCOL 0x01u

/* Endpoints (all bulk, wMaxPacketSize 512). */
#define TM3_USB_EP_FRAME_OUT 0x01u /* request frames, whole frames back to back in a transfer */
#define TM3_USB_FRAMES_MAX_BYTES 65536u /* largest transfer on FRAME_OUT */
#define TM3_USB_EP_FRAME_IN 0x81u  /* reply and event frames, one per transfer */
#define TM3_USB_EP_DATA_OUT 0x02u  /* window bytes host -> device, after WINDOW_SEEK */
#define TM3_USB_EP_DATA_IN 0x82u   /* window (or trace sink) bytes device -> host */
#define TM3_USB_MAX_PACKET 512u

/* Vendor requests on interface 0 (bmRequestType 0x41 OUT / 0xc1 IN). */
#define TM3_USB_REQ_WINDOW_SEEK 0x01u /* OUT, 16-byte tm3_usb_seek: the next data transfer */
#define TM3_USB_REQ_SINK_SIZE 0x02u   /* IN, 8 bytes: le64 bytes in the device's trace sink */

/* WINDOW_SEEK data stage: le64 offset, le32 length, le32 target.  The next transfer
 * on DATA_OUT (target WINDOW, host to window) or DATA_IN (WINDOW or SINK) moves
 * exactly length bytes at offset.  The device stalls the request when the range is
 * outside the window (or sink), no window is mapped, or length is 0 or above
 * TM3_USB_SEEK_MAX_BYTES. */
#define TM3_USB_SEEK_BYTES 16u
#define TM3_USB_SEEK_MAX_BYTES (16u << 20) /* largest single data transfer */
enum tm3_usb_seek_target {
    TM3_USB_SEEK_TO_WINDOW = 0,   /* DATA_OUT writes window[offset, +length) */
    TM3_USB_SEEK_FROM_WINDOW = 1, /* DATA_IN reads window[offset, +length) */
    TM3_USB_SEEK_FROM_SINK = 2,   /* DATA_IN reads trace sink[offset, +length) */
};

#endif /* TM3_USB_H */
