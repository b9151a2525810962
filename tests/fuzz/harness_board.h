/*
 * harness_board.h - a TM3a board with no chip process and no socket, for the
 * libFuzzer targets of the host link (fuzz_hostlink.c) and the DMA engine
 * (fuzz_dma.c).  The board's own code runs unchanged: frames go through
 * hostlink_header and board_command exactly as hostlink_read leaves them; only
 * the chip control channel is a stand-in (struct board_chip_port, board.h).
 * After every frame the harness checks what docs/protocol.md promises and
 * aborts - a libFuzzer crash - when a promise is broken (harness_board.c).
 */
#ifndef HARNESS_BOARD_H
#define HARNESS_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "board.h"
#include "chip.h"
#include "roles.h"

/* Descriptors a frame can carry (fuzz_fd): what a host could pass in SCM_RIGHTS. */
enum fuzz_fd_kind {
    FUZZ_FD_NONE = 0,
    FUZZ_FD_PAGE,   /* memfd of 4096 bytes */
    FUZZ_FD_SRAM,   /* memfd of 2 MiB + 4096 bytes */
    FUZZ_FD_HUGE,   /* sparse memfd of 2^32 bytes: the largest window */
    FUZZ_FD_PIPE,   /* a pipe: not a regular file */
    FUZZ_FD_EMPTY,  /* memfd of 0 bytes */
    FUZZ_FD_TWO,    /* two descriptors (page and huge) */
    FUZZ_FD_KINDS,
    FUZZ_FD_SINK = FUZZ_FD_KINDS, /* memfd for TRACE sinks only (START empties its sink) */
};

struct fuzz_board {
    struct board b;
    struct board_chip_port port;
    struct chip_ctx cctx[TM3_NUM_CHIPS]; /* what a role's program() sees */
    int run_pending[TM3_NUM_CHIPS];      /* RUN received, no report given yet */
    uint64_t run_start[TM3_NUM_CHIPS];
    uint32_t fail_mask;   /* bit i: chip i's next run report says it stopped with an error */
    uint32_t last_extra;  /* cycles after its start that a chip reports as its last active one */
    int touched;          /* a DMA moved bytes in this input (memfds need clearing) */
};

/* The process-wide harness board (created on first use), reset to a fresh board. */
struct fuzz_board *fuzz_board_fresh(void);
/* Fill fds (room for 2) with new descriptors of a kind; returns how many. */
int fuzz_fds(enum fuzz_fd_kind kind, int fds[2]);
/* The file behind a kind (not a duplicate; do not close), -1 if none: for writing
 * and reading window contents whatever the board's mapping allows. */
int fuzz_fd_file(enum fuzz_fd_kind kind);
/* Answer one whole frame (hdr checked by hostlink_header, frame = header + payload)
 * carrying nfds descriptors (the board closes them), check every promise, then let
 * the DMA engine move one chunk.  Returns the reply status; *outlen payload bytes. */
uint32_t fuzz_board_frame(struct fuzz_board *fb, const struct tm3_msg_hdr *hdr, const uint8_t *frame,
                          const int *fds, int nfds, uint8_t *out, size_t *outlen);
/* Build and answer a request frame (id, command, payload) with no descriptors. */
uint32_t fuzz_board_request(struct fuzz_board *fb, uint16_t id, uint16_t command, const void *payload,
                            size_t len, uint8_t *out, size_t *outlen);
/* REG_WRITE / REG_READ helpers (width from the reference map, 4 if unknown). */
uint32_t fuzz_board_write(struct fuzz_board *fb, uint32_t offset, uint64_t value);
uint32_t fuzz_board_read(struct fuzz_board *fb, uint32_t offset, uint64_t *value);
/* Mark chip i dead as the board does when its process goes (the port never dies). */
void fuzz_board_kill_chip(struct fuzz_board *fb, unsigned i);
/* End the input: the host disconnects (board_host_gone), memfds are cleared. */
void fuzz_board_end(struct fuzz_board *fb);
/* With FUZZ_INPUT_LOG=DIR set, keep the last 256 inputs as DIR/0..255 (DIR/last holds
 * the newest's number): for finding the input behind a crash that shows later, such
 * as heap damage done by an uninstrumented library.  No-op otherwise. */
void fuzz_log_input(const uint8_t *data, size_t size);
/* Report a broken promise with the frame that broke it and abort. */
void fuzz_fail(const char *fmt, ...) __attribute__((format(printf, 1, 2), noreturn));

#endif
