/*
 * board_dma.c - the board's DMA engine between SRAM and the host's memory windows,
 * and the windows themselves (docs/protocol.md §4-§5); see board_impl.h.
 */
#include "board_impl.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <poll.h>
#include <setjmp.h>
#include <stdarg.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "chip.h"
#include "roles.h"
#include "trace_emu.h"

/* ---- DMA engine ------------------------------------------------------------------ */

/* Set only around window copies (SIGBUS guard).  volatile: the stores around the
 * memcpy must stay (a compiler may otherwise drop the first as dead - clang does). */
static sigjmp_buf *volatile dma_fault_jmp;

void board_dma_sigbus(int sig)
{
    (void)sig;
    if (dma_fault_jmp) siglongjmp(*dma_fault_jmp, 1);
    signal(SIGBUS, SIG_DFL);
    raise(SIGBUS);
}

/* Fail the transfer: status, sticky error, interrupt. */
void board_dma_fail(struct board *b, uint32_t code)
{
    b->dma_status = TM3_DMA_STATUS_ERROR | code << TM3_DMA_STATUS_CODE_SHIFT;
    b->dma_ctrl &= ~TM3_DMA_CTRL_START;
    board_err_record(b, TM3_ERR_DMA, code);
    if (b->dma_ctrl & TM3_DMA_CTRL_IRQ) board_irq_raise(b, TM3_IRQ_DMA_ERROR);
}

int board_dma_busy(const struct board *b) { return (b->dma_status & TM3_DMA_STATUS_BUSY) != 0; }

/* The checks of docs/protocol.md §5, in order. */
static uint32_t dma_check(struct board *b, uint32_t ctrl)
{
    if (b->dma_chip >= TM3_NUM_CHIPS) return TM3_E_CHIP;
    struct board_chip *c = &b->chip[b->dma_chip];
    if (c->state == TM3_CHIP_RUNNING) return TM3_E_CHIP_BUSY;
    if (c->state == TM3_CHIP_DEAD) return TM3_E_CHIP_DEAD;
    if (b->dma_window >= TM3_NUM_WINDOWS || !b->win[b->dma_window].mapped) return TM3_E_WINDOW;
    struct board_window *w = &b->win[b->dma_window];
    uint32_t need = (ctrl & TM3_DMA_CTRL_TO_HOST) ? TM3_WIN_WRITE : TM3_WIN_READ;
    if (!(w->prot & need)) return TM3_E_WINDOW;
    uint64_t len = b->dma_len;
    if (len == 0 || !sram_range_ok(&c->sram, b->dma_sram_addr, len)) return TM3_E_DMA_RANGE;
    if (b->dma_win_offset > w->size || len > w->size - b->dma_win_offset) return TM3_E_DMA_RANGE;
    return TM3_OK;
}

uint32_t board_dma_start(struct board *b, uint32_t ctrl)
{
    uint32_t rc = dma_check(b, ctrl);
    if (rc != TM3_OK) {
        /* refused: DMA_STATUS and the sticky errors change, DMA_CTRL keeps its value (§2) */
        b->dma_status = TM3_DMA_STATUS_ERROR | rc << TM3_DMA_STATUS_CODE_SHIFT;
        board_err_record(b, TM3_ERR_DMA, rc);
        return rc;
    }
    b->dma_ctrl = ctrl;
    b->dma_status = TM3_DMA_STATUS_BUSY;
    b->dma_done_bytes = 0;
    return TM3_OK;
}

/* Move one chunk of the running transfer; finish it when all is moved. */
static void dma_step(struct board *b)
{
    struct board_chip *c = &b->chip[b->dma_chip];
    struct board_window *w = &b->win[b->dma_window];
    uint32_t n = b->dma_len - b->dma_done_bytes;
    if (n > DMA_CHUNK_BYTES) n = DMA_CHUNK_BYTES;
    uint8_t *sram = c->sram.base + b->dma_sram_addr + b->dma_done_bytes;
    uint8_t *host = w->base + b->dma_win_offset + b->dma_done_bytes;
    sigjmp_buf jb;
    if (sigsetjmp(jb, 1)) {
        dma_fault_jmp = NULL;
        fprintf(stderr, "tm3emu: DMA fault: host window %u shrank under the transfer\n", b->dma_window);
        board_dma_fail(b, TM3_E_WINDOW);
        return;
    }
    dma_fault_jmp = &jb;
    if (b->dma_ctrl & TM3_DMA_CTRL_TO_HOST) memcpy(host, sram, n);
    else memcpy(sram, host, n);
    dma_fault_jmp = NULL;
    b->dma_done_bytes += n;
    if (b->dma_done_bytes == b->dma_len) {
        b->cycle += ((uint64_t)b->dma_len + TM3_DMA_BYTES_PER_CYCLE - 1) / TM3_DMA_BYTES_PER_CYCLE;
        b->dma_status = TM3_DMA_STATUS_DONE;
        b->dma_ctrl &= ~TM3_DMA_CTRL_START;
        if (b->dma_ctrl & TM3_DMA_CTRL_IRQ) board_irq_raise(b, TM3_IRQ_DMA_DONE);
    }
}

void board_dma_step(struct board *b)
{
    if (board_dma_busy(b)) dma_step(b);
}

/* ---- windows --------------------------------------------------------------------- */

void board_window_unmap(struct board *b, unsigned i)
{
    struct board_window *w = &b->win[i];
    if (w->mapped) munmap(w->base, w->size);
    memset(w, 0, sizeof *w);
}

uint32_t board_window_map(struct board *b, const struct tm3_window_map *req, struct hostlink *h)
{
    if (req->index >= TM3_NUM_WINDOWS) return TM3_E_WINDOW;
    if (req->prot == 0 || (req->prot & ~(TM3_WIN_READ | TM3_WIN_WRITE))) return TM3_E_INVAL;
    if (req->size == 0 || req->size > TM3_WINDOW_MAX_BYTES) return TM3_E_INVAL;
    if (h->nfds != 1) return TM3_E_WINDOW;
    int fd = h->fds[0];
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode) || (uint64_t)st.st_size < req->size) return TM3_E_WINDOW;
    if (board_dma_busy(b) && b->dma_window == req->index) return TM3_E_DMA_BUSY;
    int prot = ((req->prot & TM3_WIN_READ) ? PROT_READ : 0) | ((req->prot & TM3_WIN_WRITE) ? PROT_WRITE : 0);
    void *p = mmap(NULL, req->size, prot, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED) return TM3_E_WINDOW;
    board_window_unmap(b, req->index);
    b->win[req->index] = (struct board_window){p, req->size, req->prot, 1};
    return TM3_OK;
}

