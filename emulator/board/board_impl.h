/*
 * board_impl.h - what the parts of the board (emulator/board/board*.c) call of each
 * other; not for use outside the board.  The board is cut by concern:
 *   board.c       the host link: commands, the host session, set-up, the loop
 *   board_runs.c  interrupts and sticky errors, chip processes, runs
 *   board_dma.c   the DMA engine and the host memory windows
 *   board_regs.c  the register file: the generic read/write path over tm3_regs.h
 * All of them work on one struct board (board.h).
 */
#ifndef TM3_BOARD_IMPL_H
#define TM3_BOARD_IMPL_H

#include "board.h"
#include "chip.h"

#define DMA_CHUNK_BYTES (64u * 1024u) /* moved per turn of the loop */
#define CHIP_REPLY_TIMEOUT_MS 2000
#define TRACE_DRAIN_MS 1 /* a traced run: the chips' trace rings are drained this often */

/* the host link: commands and the host session (board.c) */
void board_log(const struct board *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
uint32_t board_request(struct board *b, const struct hostlink_req *q, uint8_t *out, size_t *outlen);

/* interrupts, sticky errors, chip processes and runs (board_runs.c) */
void board_chip_died(struct board *b, unsigned i);
void board_chip_error_text(struct board_chip *c, const char *text, size_t cap);
uint32_t board_chip_request(struct board *b, unsigned i, struct ctl_msg *m, struct ctl_msg *reply);
int board_chip_spawn(struct board *b, unsigned i);
void board_chip_take_message(struct board *b, unsigned i);
uint64_t board_cycle_now(const struct board *b);
void board_err_record(struct board *b, uint32_t class_bits, uint32_t code);
int board_host_send(struct board *b, uint16_t id, uint16_t command, uint16_t type, uint32_t status,
                     const void *payload, size_t len);
void board_irq_notify(struct board *b, uint32_t old_active);
void board_irq_raise(struct board *b, uint32_t bits);
void board_run_abort_and_settle(struct board *b);
uint32_t board_run_start(struct board *b);

/* the DMA engine and the memory windows (board_dma.c) */
int board_dma_busy(const struct board *b);
void board_dma_fail(struct board *b, uint32_t code);
void board_dma_sigbus(int sig);
uint32_t board_dma_start(struct board *b, uint32_t ctrl);
uint32_t board_window_map(struct board *b, const struct tm3_window_map *req, struct hostlink *h);
void board_window_unmap(struct board *b, unsigned i);

/* the register file (board_regs.c) */
const char *board_reg_impl_gap(void);
uint64_t board_reg_value(const struct board *b, unsigned k, unsigned chip);
uint32_t board_reg_write(struct board *b, unsigned k, unsigned chip, uint64_t v);
/* REG_READ and REG_WRITE (docs/protocol.md §3): offset, width and access checks,
 * then the register's value into out (8 bytes) or its write rule. */
uint32_t board_reg_read_command(struct board *b, const struct tm3_reg_read *r, uint8_t *out, size_t *outlen);
uint32_t board_reg_write_command(struct board *b, const struct tm3_reg_write *w);

#endif /* TM3_BOARD_IMPL_H */
