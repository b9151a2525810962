/*
 * tm3drv.h - the host driver library for a TM3a board (protocol v1, see
 * docs/protocol.md).  A tm3drv is one connection to one board: a board serving a
 * UNIX socket (tm3emu --socket), an already connected socket, or an embedded board
 * this library starts as a child process (tm3emu --fd 3) and stops again on close.
 * On top of the frame transport it offers register access, DMA to and from chip
 * SRAM through one shared-memory window, interrupt waits, chip programming and runs.
 *
 * Error model: functions return 0 on success and a negative code on failure:
 * -TM3_E_* (1..24) when the board refused a request with that status, or one of
 * the TM3DRV_E_* host-side codes below.  After any failure tm3drv_errmsg() holds a
 * human-readable message naming the problem.  The open functions, which have no
 * device yet, write their message into a caller-supplied buffer.
 * The library has no global mutable state; a tm3drv must not be shared between
 * threads without a lock of the caller's.
 */
#ifndef TM3DRV_H
#define TM3DRV_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#include "tm3_proto.h"
#include "tm3_version.h"

/* Host-side error codes (board statuses are returned as -TM3_E_*). */
enum tm3drv_error {
    TM3DRV_E_IO = -100,      /* socket, memory or process failure; see errmsg */
    TM3DRV_E_TIMEOUT = -101, /* no reply or interrupt within the timeout */
    TM3DRV_E_PROTO = -102,   /* the board sent something protocol v1 forbids */
    TM3DRV_E_CLOSED = -103,  /* the connection is gone (board closed it, or earlier error) */
    TM3DRV_E_USAGE = -104,   /* bad argument from the caller (range, width, size) */
    TM3DRV_E_CHIP = -105,    /* a chip died or stopped with an error */
    TM3DRV_E_DMA = -106,     /* a DMA transfer ended in error */
    TM3DRV_E_RUN = -107,     /* a run was aborted */
    TM3DRV_E_VERSION = -108, /* protocol major version mismatch */
};

#define TM3DRV_TIMEOUT_DEFAULT_MS 10000 /* replies and waits, unless set otherwise */
#define TM3DRV_WINDOW_DEFAULT_BYTES (1u << 20) /* DMA window size unless set */
#define TM3DRV_WINDOW_INDEX 0u                 /* board window index the driver uses */

typedef struct tm3drv tm3drv;

/* ---- public API --------------------------------------------------------------
 * timeout_ms <= 0 means TM3DRV_TIMEOUT_DEFAULT_MS.  err/errlen may be NULL/0. */

/* Connect to a board serving the UNIX socket at path; negotiates VERSION. */
tm3drv *tm3drv_open(const char *path, int timeout_ms, char *err, size_t errlen);
/* Use an already connected stream socket (ownership passes; closed on failure). */
tm3drv *tm3drv_open_fd(int fd, int timeout_ms, char *err, size_t errlen);
/* Start an embedded board (tm3emu --fd 3) as a child and connect to it.  The binary
 * is $TM3EMU if set, else bindir/tm3emu, else tm3emu beside the running executable,
 * or, with none there, the installed tm3emu of this libtm3.so (its folder's ../bin). */
tm3drv *tm3drv_open_embedded(const char *bindir, int timeout_ms, char *err, size_t errlen);
#define TM3DRV_EMBEDDED_ARGS_MAX 16u /* extra tm3emu arguments tm3drv_open_embedded_args takes */
/* The same, with extra tm3emu arguments (NULL-terminated, at most
 * TM3DRV_EMBEDDED_ARGS_MAX; e.g. {"--placement", "one", NULL}).  A bad argument
 * makes the board exit with a usage error, which the message reports. */
tm3drv *tm3drv_open_embedded_args(const char *bindir, const char *const *args, int timeout_ms, char *err,
                                  size_t errlen);
/* Close: unmap the window, close the socket, stop and reap an embedded board.
 * Returns 0, or negative if the embedded board had to be killed. */
int tm3drv_close(tm3drv *d);

/* Message describing the last failure on d ("" if none). */
const char *tm3drv_errmsg(const tm3drv *d);
/* Set the reply/wait timeout in milliseconds (<= 0: default). */
void tm3drv_set_timeout(tm3drv *d, int timeout_ms);
/* The timeout in milliseconds now in force. */
int tm3drv_timeout(const tm3drv *d);
/* Process id of the embedded board, 0 if the board is not embedded. */
pid_t tm3drv_board_pid(const tm3drv *d);
/* Protocol version the board answered VERSION with, as major << 16 | minor. */
uint32_t tm3drv_board_version(const tm3drv *d);
/* Number of chips, as read from CAPS at open. */
uint32_t tm3drv_num_chips(const tm3drv *d);
/* SRAM bytes per chip, as read from CAPS at open. */
uint32_t tm3drv_sram_bytes(const tm3drv *d);

/* Width in bytes (4 or 8) of the register at offset, 0 if protocol v1 has none. */
int tm3drv_reg_width(uint32_t offset);
/* Name of the register at offset ("CHIP2_PARAM3", ...), or NULL. */
const char *tm3drv_reg_name(uint32_t offset, char *buf, size_t len);
/* Register access.  A width that does not match a known register fails locally
 * (TM3DRV_E_USAGE); unknown offsets go to the board, which refuses them. */
/* Read a 4-byte register. */
int tm3drv_read32(tm3drv *d, uint32_t offset, uint32_t *value);
/* Read an 8-byte register. */
int tm3drv_read64(tm3drv *d, uint32_t offset, uint64_t *value);
/* Write a 4-byte register. */
int tm3drv_write32(tm3drv *d, uint32_t offset, uint32_t value);
/* Write an 8-byte register. */
int tm3drv_write64(tm3drv *d, uint32_t offset, uint64_t value);

/* IRQ_STATUS bits seen in interrupt events and not yet acknowledged. */
uint32_t tm3drv_irq_pending(const tm3drv *d);
/* Acknowledge bits: write them to IRQ_STATUS (W1C) and forget them locally. */
int tm3drv_irq_ack(tm3drv *d, uint32_t bits);
/* Wait until one of mask is pending (*status gets pending & mask; not acknowledged).
 * Unless mask has CHIP_FAULT, a chip fault meanwhile fails with a message naming
 * the chip (TM3DRV_E_CHIP).  timeout_ms <= 0: the device timeout. */
int tm3drv_wait_irq(tm3drv *d, uint32_t mask, int timeout_ms, uint32_t *status);

/* CHIP_INFO of one chip. */
int tm3drv_chip_info(tm3drv *d, uint32_t chip, struct tm3_chip_info *info);
/* What chip said with its last error (CHIP_ERROR, docs/protocol.md §2) into text
 * (NUL-terminated, "" when it said nothing or the board lacks TM3_FEAT_CHIP_ERROR).
 * 0, or negative with the message in tm3drv_errmsg. */
int tm3drv_chip_error_text(tm3drv *d, uint32_t chip, char *text, size_t len);
/* What one chip counted in its part of the last run (registers SYNC_STEPS ..
 * RUN_CPU_NS and RUN_LATE, docs/protocol.md §3): all 0 for a chip that took no
 * part, or while its part of a run goes on.  The times are the emulator's wall and
 * CPU time. */
struct tm3drv_run_stats {
    uint64_t sync_steps;  /* synchronisation steps taken */
    uint64_t sync_waits;  /* times it waited to be woken */
    uint64_t sync_sleeps; /* of those, waits that slept in the kernel */
    uint64_t work_ns;     /* wall ns in its role's work */
    uint64_t sync_ns;     /* wall ns in synchronisation, waiting included */
    uint64_t cpu_ns;      /* CPU ns (user + system) of the chip process */
    uint64_t late;        /* messages handled late, after their arrival (SYNC_QUANTUM != 0) */
};
/* Read the run counters of chip into *s (zeroed on failure): the six SYNC_STEPS ..
 * RUN_CPU_NS if the board has TM3_FEAT_RUN_STATS (else they are 0), RUN_LATE if
 * it has TM3_FEAT_QUANTUM (else late is 0).  Fails with TM3DRV_E_USAGE on a board
 * with neither or for a chip past the board's; a board refusal as -TM3_E_*. */
int tm3drv_chip_run_stats(tm3drv *d, uint32_t chip, struct tm3drv_run_stats *s);
/* Fail (TM3DRV_E_CHIP) naming the first chip that is dead or stopped in error. */
int tm3drv_check_chips(tm3drv *d);
/* Load a role with its 8 parameters (CHIP_ROLE, CHIP_PARAM0..7, then PROGRAM). */
int tm3drv_program(tm3drv *d, uint32_t chip, uint32_t role, const uint32_t params[TM3_NUM_PARAMS]);
/* Reset a chip to blank (respawns a dead chip). */
int tm3drv_reset_chip(tm3drv *d, uint32_t chip);

/* Start a run of every ready chip. */
int tm3drv_run_start(tm3drv *d);
/* Wait for the run to end; *cycles gets RUN_CYCLES.  On timeout the run goes on
 * (TM3DRV_E_TIMEOUT) so the caller may wait again or abort. */
int tm3drv_run_wait(tm3drv *d, int timeout_ms, uint64_t *cycles);
/* Abort a run in progress (no effect without one). */
int tm3drv_run_abort(tm3drv *d);
/* Start, wait, and abort on timeout: a whole run; *cycles gets RUN_CYCLES. */
int tm3drv_run(tm3drv *d, int timeout_ms, uint64_t *cycles);

/* Size of the DMA window to use from now on (remaps a mapped window). */
int tm3drv_set_window_size(tm3drv *d, size_t bytes);
/* Zero-copy access: map the window (once) and return its buffer and size. */
int tm3drv_window(tm3drv *d, void **buf, size_t *bytes);
/* One transfer window[win_offset, +len) -> chip SRAM at sram_addr, no copying. */
int tm3drv_dma_to_sram(tm3drv *d, uint32_t chip, uint32_t sram_addr, size_t win_offset, size_t len);
/* One transfer chip SRAM at sram_addr -> window[win_offset, +len), no copying. */
int tm3drv_dma_from_sram(tm3drv *d, uint32_t chip, uint32_t sram_addr, size_t win_offset, size_t len);
/* Copy host memory into chip SRAM via the window, in window-sized chunks
 * (a src inside the window is used in place). */
int tm3drv_dma_write(tm3drv *d, uint32_t chip, uint32_t sram_addr, const void *src, size_t len);
/* Copy chip SRAM into host memory via the window, in window-sized chunks
 * (a dst inside the window is used in place). */
int tm3drv_dma_read(tm3drv *d, uint32_t chip, uint32_t sram_addr, void *dst, size_t len);

/* ---- traffic tracing (docs/tracing.md, protocol §9) ---------------------------
 * The board records inter-chip messages and host-link frames into a sink: a
 * writable regular file (a memfd, a temporary file) the caller owns and reads
 * after tracing stops; hostdrv/trace/trace.h turns it into pcap, VCD or JSON.  A zeroed
 * filter keeps everything. */
struct tm3_trace_filter {
    uint32_t links;        /* bits TM3_TRACE_LINK_ID(src, dst) and TM3_TRACE_HOST_BIT; 0: all */
    uint32_t chips;        /* bit i: chip links from or to chip i; 0: all */
    uint64_t cycle_from;   /* records with cycle >= cycle_from ... */
    uint64_t cycle_to;     /* ... and < cycle_to; 0: no end */
    uint16_t kinds[TM3_TRACE_MAX_KINDS]; /* chip-link message kinds kept (first nkinds) */
    uint32_t nkinds;       /* 0: all kinds */
    uint64_t ring_cycles;  /* 0: keep everything; N: keep only the last N cycles */
    uint32_t snap_bytes;   /* data bytes kept per record, 1..128; 0: all */
};

/* Optional features the board advertised in its VERSION reply (TM3_FEAT_*). */
uint32_t tm3drv_features(const tm3drv *d);
/* Check a filter without a board: 0, or TM3DRV_E_USAGE with the reason in msg. */
int tm3drv_trace_filter_check(const struct tm3_trace_filter *f, char *msg, size_t msglen);
/* Start tracing into sink_fd (filter NULL: everything).  The board keeps its own
 * copy of the descriptor until the trace stops; do not move its file offset. */
int tm3drv_trace_start(tm3drv *d, int sink_fd, const struct tm3_trace_filter *f);
/* Stop tracing: the board writes what is left and the final header.  *st (may be
 * NULL) gets the final counts.  Without a trace on, succeeds with state 0. */
int tm3drv_trace_stop(tm3drv *d, struct tm3_trace_status *st);
/* The counts of the trace in progress (state 0: none). */
int tm3drv_trace_status(tm3drv *d, struct tm3_trace_status *st);

/* ---- end of public API ---------------------------------------------------- */

#endif /* TM3DRV_H */
