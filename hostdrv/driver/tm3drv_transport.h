/*
 * tm3drv_transport.h - the driver's transports (internal to hostdrv/tm3drv*.c).
 * A tm3drv speaks protocol v1 frames through one table of operations: the UNIX
 * socket of docs/protocol.md §1 (in tm3drv.c) or the USB binding of §10 (in
 * tm3drv_usb.c, libusb).  Operations write a message naming the problem into msg
 * when they fail, except where a comment says the caller words it.
 */
#ifndef TM3DRV_TRANSPORT_H
#define TM3DRV_TRANSPORT_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

struct tm3drv_transport {
    const char *name; /* "socket", "usb" */
    /* 1: windows and trace sinks travel as fds (SCM_RIGHTS); 0: the device holds
     * them and their bytes move through window_move and sink_pull. */
    int passes_fds;
    /* Send one whole frame, with pass_fd attached if >= 0 (passes_fds only).
     * 0, or TM3DRV_E_TIMEOUT (caller words it), TM3DRV_E_CLOSED, TM3DRV_E_IO. */
    int (*send)(void *ctx, const uint8_t *frame, size_t len, int pass_fd, int64_t deadline,
                char *msg, size_t msglen);
    /* Receive bytes into buf (cap >= TM3_MSG_MAX_BYTES for transports that deliver
     * whole frames).  Bytes received (> 0), TM3DRV_E_TIMEOUT (caller words it),
     * TM3DRV_E_CLOSED (msg "" : caller words it), or another negative code. */
    ssize_t (*recv)(void *ctx, uint8_t *buf, size_t cap, int64_t deadline, char *msg, size_t msglen);
    /* Move len bytes between host memory and the device's window at win_offset
     * (to_device 1: host -> window).  NULL when the window is shared memory. */
    int (*window_move)(void *ctx, uint8_t *host, size_t win_offset, size_t len, int to_device,
                       int64_t deadline, char *msg, size_t msglen);
    /* Copy the device's trace sink into sink_fd from offset 0.  NULL with fds. */
    int (*sink_pull)(void *ctx, int sink_fd, int64_t deadline, char *msg, size_t msglen);
    /* Release everything; ctx is gone afterwards. */
    void (*close)(void *ctx);
};

/* Open the USB board that spec names ("usb", "usb:VID:PID", "usb:VID:PID:SERIAL";
 * hex VID and PID).  Returns its context and sets *tp, or NULL with err set
 * ("no TM3a board found ...", "... is busy ...").  label gets "usb board
 * VID:PID serial S" for messages. */
void *tm3drv_usb_open(const char *spec, const struct tm3drv_transport **tp, char *label, size_t labellen,
                      char *err, size_t errlen);
/* 1 if spec names a USB board rather than a socket path. */
int tm3drv_spec_is_usb(const char *spec);

#endif /* TM3DRV_TRANSPORT_H */
