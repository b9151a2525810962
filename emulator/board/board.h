/*
 * board.h - the TM3a board process: owns the host link, the board clock, the DMA
 * engine and the four chip processes (docs/architecture.md).  Single-threaded: one
 * poll loop serves the host, the chips' control channels and signals.
 */
#ifndef TM3_BOARD_H
#define TM3_BOARD_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#include "hostlink.h"
#include "link.h"
#include "sram.h"
#include "tm3_proto.h"

/* What a chip counted in its last run (registers SYNC_STEPS .. RUN_CPU_NS,
 * TM3_FEAT_RUN_STATS, and RUN_LATE, TM3_FEAT_QUANTUM): copied from its struct
 * chip_sync in the fabric when its RUN_DONE arrives, zeroed when a run starts. */
struct board_chip_run {
    uint64_t sync_steps, sync_waits, sync_sleeps; /* steps, waits, waits that slept (futex_waits) */
    uint64_t work_ns, sync_ns, cpu_ns;
    uint64_t late;                                /* messages handled late (SYNC_QUANTUM != 0) */
};

struct board_chip {
    pid_t pid;               /* its process (shared by co-located chips), 0 when dead */
    unsigned proc;           /* its process number in the placement */
    int ctl;                 /* control socket, -1 when dead */
    uint32_t state;          /* TM3_CHIP_* */
    uint32_t role_reg;       /* CHIP_ROLE */
    uint32_t loaded_role;    /* CHIP_LOADED_ROLE */
    uint32_t error;          /* CHIP_ERROR */
    char error_text[TM3_CHIP_ERROR_TEXT_BYTES]; /* what the chip said with it (CHIP_ERROR command) */
    uint32_t params[TM3_NUM_PARAMS];
    int32_t exit_status;     /* how a dead chip ended */
    struct sram sram;
    int in_run;              /* awaiting its RUN_DONE */
    uint32_t ctl_seq;        /* seq of the last control message sent; replies must echo it */
    struct board_chip_run run; /* its last run's counters */
};

struct board_window {
    uint8_t *base;
    uint64_t size;
    uint32_t prot;
    int mapped;
};

struct ctl_msg;
struct trace_board;

/* How the board reaches its chips.  board_init leaves board.port NULL: chip
 * processes over control sockets.  A harness that drives the register file without
 * processes (tests/fuzz/) sets its own; then no chip is ever found dead. */
struct board_chip_port {
    void *ctx;
    /* PROGRAM or RESET chip i (not running): fill *reply, return its status. */
    uint32_t (*request)(void *ctx, unsigned i, const struct ctl_msg *m, struct ctl_msg *reply);
    /* RUN: chip i starts its part of a run at m->cycle. */
    void (*run)(void *ctx, unsigned i, const struct ctl_msg *m);
    /* Chip i's CTL_RUN_DONE report once it has one (1, in *m), else 0. */
    int (*report)(void *ctx, unsigned i, struct ctl_msg *m);
    /* Start dead chip i again: its process id (> 0), or -errno. */
    int (*spawn)(void *ctx, unsigned i);
};

struct board_options {
    const char *socket_path; /* serve this path (NULL: serve fd) */
    int fd;                  /* with socket_path NULL: an already connected host */
    uint32_t link_latency;   /* cycles */
    uint32_t link_width;     /* bits */
    int verbose;
    int idle_timeout_ms;     /* drop a host idle this long (no run, no DMA, no frame); 0: never */
    int frame_timeout_ms;    /* drop a host whose frame is not complete this long after it began; 0: never */
    int placement_set;       /* 0: per-chip, each chip its own process */
    unsigned placement[TM3_NUM_CHIPS]; /* with placement_set: each chip's process (tm3_placement.h) */
    uint32_t sync_wait;      /* enum sync_wait_policy: how a chip process waits (--sync-wait) */
};

/* Defaults of tm3emu --socket (docs/protocol.md §1 "Timeouts"); --fd serves its one
 * host without them. */
#define BOARD_IDLE_TIMEOUT_MS 120000
#define BOARD_FRAME_TIMEOUT_MS 5000

struct board {
    struct board_options opt;
    char self_exe[4096];
    int listen_fd;
    int signal_fd;
    struct hostlink host;
    struct fabric *fabric;
    int fabric_fd;
    struct board_chip chip[TM3_NUM_CHIPS];
    struct board_window win[TM3_NUM_WINDOWS];
    /* registers */
    uint64_t cycle;
    uint32_t scratch, irq_status, irq_enable, err_status, err_code, run_status;
    uint64_t run_cycles;
    uint32_t dma_chip, dma_window, dma_sram_addr, dma_len, dma_ctrl, dma_status, dma_done_bytes;
    uint64_t dma_win_offset;
    /* run in progress */
    int running;
    uint64_t run_start, run_last;
    int run_aborted;
    int run_fault;           /* a role stopped with an error: CHIP_FAULT at the run's end */
    int run_unsettled;       /* an ABORT timed out on a chip still running: RESET may kill it */
    int quit;
    int quit_when_lingered;  /* fd mode: the host left; stop once its connection is closed */
    struct hostlink_closer ending; /* connections the board ended, finishing cleanly (hostlink.h) */
    int64_t host_quiet_ms;   /* when the host last sent a whole frame or the board last worked for it */
    int64_t host_frame_ms;   /* when the host began the frame now partly read */
    const struct board_chip_port *port; /* NULL: real chip processes */
    struct trace_board *trace;          /* traffic trace of the host's session, NULL: off */
};

/* Set up: memfds, fabric, four chip processes, the socket.  0 or -1 (err set). */
int board_init(struct board *b, const struct board_options *opt, char *err, size_t errlen);
/* Serve until SIGINT/SIGTERM, or (fd mode) until the host goes.  Returns exit code. */
int board_serve(struct board *b);
/* The pieces of board_serve's loop, for harnesses that feed frames themselves:
 * answer the whole frame in b->host (hdr, payload, fds, as hostlink_read leaves it;
 * the reply status is returned, its payload in out / *outlen, the sticky error
 * recorded); move one chunk of a DMA transfer in progress; end the host's session. */
uint32_t board_command(struct board *b, uint8_t out[TM3_MSG_MAX_BYTES], size_t *outlen);
void board_dma_step(struct board *b);
void board_host_gone(struct board *b);
/* Stop chips, reap them, remove the socket, free everything. */
void board_shutdown(struct board *b);

#endif
