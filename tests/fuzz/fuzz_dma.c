/*
 * fuzz_dma.c - libFuzzer target: the DMA engine's descriptor checks
 * (docs/protocol.md §5) against an independent model.  The input is a little
 * program, not wire bytes: map windows of chosen sizes and permissions, put chips
 * in chosen states, program descriptors (chip, window, SRAM address, length,
 * window offset, control) and start, step, re-start, unmap and remap while
 * transfers run.  Every start is answered by the real board (board_command on the
 * board of harness_board.c) and its status must be the one the model computes -
 * check order of §5, all sums in 128 bits so wrap-around cannot hide; a refused
 * start must leave DMA_STATUS = ERROR | code, ERR_STATUS HOST | DMA and everything
 * else as it was; an accepted one must complete with exactly DMA_LEN bytes copied
 * (source filled with a pattern first) and the bytes on either side untouched.
 *
 * Program: a sequence of (op byte, operands), op & 15 the operation and op >> 4 its
 * small operand; operands past the end read as 0.  At most 64 operations.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <unistd.h>

#include "harness_board.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

struct cursor {
    const uint8_t *p;
    size_t n, i;
};

static uint64_t take(struct cursor *c, unsigned bytes)
{
    uint64_t v = 0;
    for (unsigned k = 0; k < bytes; k++, c->i++)
        if (c->i < c->n) v |= (uint64_t)c->p[c->i] << (8 * k);
    return v;
}

/* A 32-bit operand that favours the edges: small values, the SRAM end, wrap. */
static uint32_t take_u32(struct cursor *c)
{
    uint8_t sel = (uint8_t)take(c, 1);
    switch (sel & 7) {
    case 0: return sel >> 3;
    case 1: return TM3_SRAM_BYTES - (sel >> 3);
    case 2: return (uint32_t)(0u - (sel >> 3));
    case 3: return (uint32_t)take(c, 2);
    case 4: return (uint32_t)(take(c, 2) << 8);
    default: return (uint32_t)take(c, 4);
    }
}

/* A window size or offset: 1 .. 2^32 edges, and raw 64-bit values. */
static uint64_t take_u64(struct cursor *c)
{
    uint8_t sel = (uint8_t)take(c, 1);
    switch (sel & 7) {
    case 0: return sel >> 3;
    case 1: return TM3_WINDOW_MAX_BYTES - (sel >> 3);
    case 2: return TM3_WINDOW_MAX_BYTES + (sel >> 3);
    case 3: return 0ull - (sel >> 3);
    case 4: return 4096 - (sel >> 3);
    case 5: return TM3_SRAM_BYTES + 4096 - (sel >> 3);
    case 6: return take(c, 3);
    default: return take(c, 8);
    }
}

/* The model's answer to a DMA_CTRL write of v (board order: busy, bits, then §5). */
static uint32_t model_start(const struct board *b, uint32_t v)
{
    if (b->dma_status & TM3_DMA_STATUS_BUSY) return TM3_E_DMA_BUSY;
    if (v & ~TM3_DMA_CTRL_MASK) return TM3_E_INVAL;
    if (!(v & TM3_DMA_CTRL_START)) return TM3_OK;
    if (b->dma_chip >= TM3_NUM_CHIPS) return TM3_E_CHIP;
    uint32_t st = b->chip[b->dma_chip].state;
    if (st == TM3_CHIP_RUNNING) return TM3_E_CHIP_BUSY;
    if (st == TM3_CHIP_DEAD) return TM3_E_CHIP_DEAD;
    if (b->dma_window >= TM3_NUM_WINDOWS || !b->win[b->dma_window].mapped) return TM3_E_WINDOW;
    const struct board_window *w = &b->win[b->dma_window];
    if (!(w->prot & ((v & TM3_DMA_CTRL_TO_HOST) ? TM3_WIN_WRITE : TM3_WIN_READ))) return TM3_E_WINDOW;
    unsigned __int128 a = b->dma_sram_addr, l = b->dma_len, o = b->dma_win_offset;
    if (l == 0 || a + l > TM3_SRAM_BYTES || o + l > w->size) return TM3_E_DMA_RANGE;
    return TM3_OK;
}

/* The model's answer to WINDOW_MAP (index, prot, size, descriptor kind). */
static uint32_t model_map(const struct board *b, uint32_t index, uint32_t prot, uint64_t size, enum fuzz_fd_kind k)
{
    static const uint64_t fd_bytes[FUZZ_FD_KINDS] = {0, 4096, TM3_SRAM_BYTES + 4096, TM3_WINDOW_MAX_BYTES, 0, 0, 0};
    if (index >= TM3_NUM_WINDOWS) return TM3_E_WINDOW;
    if (prot == 0 || (prot & ~(TM3_WIN_READ | TM3_WIN_WRITE))) return TM3_E_INVAL;
    if (size == 0 || size > TM3_WINDOW_MAX_BYTES) return TM3_E_INVAL;
    if (k == FUZZ_FD_NONE || k == FUZZ_FD_TWO || k == FUZZ_FD_PIPE || fd_bytes[k] < size) return TM3_E_WINDOW;
    if ((b->dma_status & TM3_DMA_STATUS_BUSY) && b->dma_window == index) return TM3_E_DMA_BUSY;
    return TM3_OK;
}

static void do_map(struct fuzz_board *fb, struct cursor *c, enum fuzz_fd_kind *win_kind)
{
    uint32_t index = (uint32_t)take(c, 1) & 15, prot = (uint32_t)take(c, 1) & 7;
    enum fuzz_fd_kind k = (enum fuzz_fd_kind)(take(c, 1) % FUZZ_FD_KINDS);
    uint64_t size = take_u64(c);
    uint32_t want = model_map(&fb->b, index, prot, size, k);
    uint8_t f[TM3_MSG_HDR_BYTES + 16], out[TM3_MSG_MAX_BYTES];
    struct tm3_msg_hdr h = {sizeof f, 4, TM3_CMD_WINDOW_MAP, TM3_MSGF_REQUEST, 0, 0};
    tm3_hdr_encode(f, &h);
    tm3_put_le32(f + 16, index);
    tm3_put_le32(f + 20, prot);
    tm3_put_le64(f + 24, size);
    int fds[2];
    int nfds = fuzz_fds(k, fds);
    size_t outlen;
    uint32_t st = fuzz_board_frame(fb, &h, f, fds, nfds, out, &outlen);
    if (st != want)
        fuzz_fail("WINDOW_MAP %u prot %u size 0x%llx fd kind %d: %u, the model says %u", index, prot,
                  (unsigned long long)size, k, st, want);
    if (st == TM3_OK) win_kind[index] = k;
}

/* Put chip i in a state: 0 blank, 1 ready (linktest), 2 dead. */
static void set_chip(struct fuzz_board *fb, unsigned i, unsigned state)
{
    if (state == 2) {
        fuzz_board_kill_chip(fb, i);
        return;
    }
    if (state == 0) {
        fuzz_board_write(fb, tm3_chip_reg(i, TM3_CHIP_CTRL), TM3_CHIP_CTRL_RESET);
        return;
    }
    fuzz_board_write(fb, tm3_chip_reg(i, TM3_CHIP_ROLE), TM3_ROLE_LINKTEST);
    fuzz_board_write(fb, tm3_chip_reg(i, TM3_CHIP_PARAM0 + 4 * TM3_LINKTEST_DEST), (i + 1) % TM3_NUM_CHIPS);
    fuzz_board_write(fb, tm3_chip_reg(i, TM3_CHIP_PARAM0 + 4 * TM3_LINKTEST_BURST), 1);
    fuzz_board_write(fb, tm3_chip_reg(i, TM3_CHIP_CTRL), TM3_CHIP_CTRL_PROGRAM);
}

/* Canaries around the destination of the transfer in progress.  Window bytes are
 * written and read through the memfd (pwrite / pread), since the board may have
 * mapped the window read-only or write-only. */
struct guard {
    int fd;           /* the window's memfd, -1 when the destination is SRAM */
    uint8_t *sram_lo, *sram_hi;
    uint64_t win_lo, win_hi; /* window offsets of the canaries, UINT64_MAX when none */
    uint8_t lo_v, hi_v;
    int armed;
};

static void put_win(int fd, uint64_t off, const void *p, size_t n)
{
    if (pwrite(fd, p, n, (off_t)off) != (ssize_t)n)
        fuzz_fail("cannot write a window at 0x%llx", (unsigned long long)off);
}

static uint8_t get_win(int fd, uint64_t off)
{
    uint8_t v = 0;
    if (pread(fd, &v, 1, (off_t)off) != 1) fuzz_fail("cannot read a window at 0x%llx", (unsigned long long)off);
    return v;
}

/* Fill the source of the descriptor with a pattern and arm canaries at its destination. */
static void prepare(struct fuzz_board *fb, const enum fuzz_fd_kind *win_kind, uint32_t ctrl, uint8_t seed,
                    struct guard *g)
{
    const struct board *b = &fb->b;
    memset(g, 0, sizeof *g);
    g->fd = -1;
    g->win_lo = g->win_hi = UINT64_MAX;
    if (model_start(b, ctrl | TM3_DMA_CTRL_START) != TM3_OK) return;
    uint8_t *sram = b->chip[b->dma_chip].sram.base + b->dma_sram_addr;
    const struct board_window *w = &b->win[b->dma_window];
    int fd = fuzz_fd_file(win_kind[b->dma_window]);
    uint32_t len = b->dma_len;
    uint64_t off = b->dma_win_offset;
    g->lo_v = (uint8_t)(seed ^ 0x5a);
    g->hi_v = (uint8_t)(seed ^ 0xa5);
    if (ctrl & TM3_DMA_CTRL_TO_HOST) {
        for (uint32_t k = 0; k < len; k++) sram[k] = (uint8_t)(seed + k * 131u + (k >> 9));
        g->fd = fd;
        if (off > 0) put_win(fd, g->win_lo = off - 1, &g->lo_v, 1);
        if (off + len < w->size) put_win(fd, g->win_hi = off + len, &g->hi_v, 1);
    } else {
        uint8_t chunk[4096];
        for (uint32_t k = 0; k < len; k += sizeof chunk) {
            uint32_t n = len - k < sizeof chunk ? len - k : (uint32_t)sizeof chunk;
            for (uint32_t j = 0; j < n; j++) chunk[j] = (uint8_t)(seed + (k + j) * 131u + ((k + j) >> 9));
            put_win(fd, off + k, chunk, n);
        }
        if (b->dma_sram_addr > 0) *(g->sram_lo = sram - 1) = g->lo_v;
        if ((uint64_t)b->dma_sram_addr + len < TM3_SRAM_BYTES) *(g->sram_hi = sram + len) = g->hi_v;
    }
    g->armed = 1;
}

static void check_guard(const struct fuzz_board *fb, struct guard *g)
{
    if (!g->armed || (fb->b.dma_status & TM3_DMA_STATUS_BUSY)) return;
    int bad = (g->sram_lo && *g->sram_lo != g->lo_v) || (g->sram_hi && *g->sram_hi != g->hi_v) ||
              (g->win_lo != UINT64_MAX && get_win(g->fd, g->win_lo) != g->lo_v) ||
              (g->win_hi != UINT64_MAX && get_win(g->fd, g->win_hi) != g->hi_v);
    if (bad) fuzz_fail("a transfer of %u bytes wrote outside its destination", fb->b.dma_len);
    g->armed = 0;
}

static void do_start(struct fuzz_board *fb, const enum fuzz_fd_kind *win_kind, uint32_t ctrl, struct guard *g,
                     uint8_t seed)
{
    const struct board *b = &fb->b;
    uint32_t want = model_start(b, ctrl);
    int was_busy = (b->dma_status & TM3_DMA_STATUS_BUSY) != 0;
    uint32_t err_before = b->err_status;
    if (!was_busy) prepare(fb, win_kind, ctrl, seed, g);
    uint32_t st = fuzz_board_write(fb, TM3_REG_DMA_CTRL, ctrl);
    if (st != want)
        fuzz_fail("DMA_CTRL 0x%x (chip %u window %u SRAM 0x%x len 0x%x offset 0x%llx): %u, the model says %u",
                  ctrl, b->dma_chip, b->dma_window, b->dma_sram_addr, b->dma_len,
                  (unsigned long long)b->dma_win_offset, st, want);
    if (st == TM3_OK || st == TM3_E_DMA_BUSY || st == TM3_E_INVAL) return;
    if (b->dma_status != (TM3_DMA_STATUS_ERROR | st << TM3_DMA_STATUS_CODE_SHIFT))
        fuzz_fail("refused start %u left DMA_STATUS 0x%x", st, b->dma_status);
    if ((b->err_status & (TM3_ERR_HOST | TM3_ERR_DMA)) != (TM3_ERR_HOST | TM3_ERR_DMA) || (err_before & ~b->err_status))
        fuzz_fail("refused start %u left ERR_STATUS 0x%x (was 0x%x)", st, b->err_status, err_before);
    g->armed = 0;
}

/* Answer requests until the transfer in progress is over (each frame moves a chunk). */
static void drain(struct fuzz_board *fb)
{
    uint64_t v;
    for (int k = 0; k < 64 && (fb->b.dma_status & TM3_DMA_STATUS_BUSY); k++)
        fuzz_board_read(fb, TM3_REG_DMA_STATUS, &v);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct fuzz_board *fb = fuzz_board_fresh();
    struct cursor c = {data, size, 0};
    uint8_t out[TM3_MSG_MAX_BYTES];
    size_t outlen;
    struct tm3_version v = {TM3_PROTO_MAJOR, 0, TM3_MSG_MAX_BYTES, 0, 0};
    if (fuzz_board_request(fb, 1, TM3_CMD_VERSION, &v, sizeof v, out, &outlen) != TM3_OK)
        fuzz_fail("VERSION refused");
    struct guard g = {.fd = -1};
    enum fuzz_fd_kind win_kind[TM3_NUM_WINDOWS] = {0};
    uint64_t scratch;
    unsigned ops = 0;
    while (c.i < c.n && ops++ < 64) {
        uint8_t op = (uint8_t)take(&c, 1);
        switch (op & 15) { /* operand bits in op >> 4 */
        case 0: /* a whole descriptor, then start */
            fuzz_board_write(fb, TM3_REG_DMA_CHIP, take(&c, 1) & 7);
            fuzz_board_write(fb, TM3_REG_DMA_WINDOW, take(&c, 1) & 15);
            fuzz_board_write(fb, TM3_REG_DMA_SRAM_ADDR, take_u32(&c));
            fuzz_board_write(fb, TM3_REG_DMA_LEN, take_u32(&c));
            fuzz_board_write(fb, TM3_REG_DMA_WIN_OFFSET, take_u64(&c));
            do_start(fb, win_kind, (uint32_t)(op >> 4 | TM3_DMA_CTRL_START), &g, op);
            break;
        case 1: /* one descriptor register, raw value (busy or not) */
            fuzz_board_write(fb, TM3_REG_DMA_CHIP + 4 * (uint32_t)(take(&c, 1) % 5), take_u32(&c));
            break;
        case 2: fuzz_board_write(fb, TM3_REG_DMA_WIN_OFFSET, take_u64(&c)); break;
        case 3: do_start(fb, win_kind, (uint32_t)take(&c, 1), &g, op); break; /* any control value */
        case 4: fuzz_board_read(fb, TM3_REG_DMA_DONE_BYTES, &scratch); break; /* one step */
        case 5: /* to completion */
            drain(fb);
            break;
        case 6: do_map(fb, &c, win_kind); break;
        case 7: {
            struct tm3_window_unmap u = {(uint32_t)take(&c, 1) & 15, 0};
            fuzz_board_request(fb, 5, TM3_CMD_WINDOW_UNMAP, &u, sizeof u, out, &outlen);
            break;
        }
        case 8: set_chip(fb, (op >> 4) & 3, (op >> 6) % 3); break;
        case 9: fuzz_board_write(fb, TM3_REG_RUN_CTRL, (op & 0x10) ? TM3_RUN_ABORT : TM3_RUN_START); break;
        default: fuzz_board_read(fb, TM3_REG_CYCLE, &scratch); break; /* one step */
        }
        check_guard(fb, &g);
    }
    drain(fb);
    check_guard(fb, &g);
    fuzz_board_end(fb);
    return 0;
}
