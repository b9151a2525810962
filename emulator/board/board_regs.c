/*
 * board_regs.c - the board's register file: the generic read/write path driven by
 * the one register table (protocol/tm3_regs.h), with each register's own rule in
 * reg_impl (docs/protocol.md §3); see board_impl.h.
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

/* ---- registers ----------------------------------------------------------------------
 * The register map is the table of tm3_regs.h; here each register's storage (a field of
 * struct board, or of struct board_chip for per-chip ones) and, where it has its own
 * rules, a read hook, a write hook or a write guard (QEMU's RegisterAccessInfo).  A
 * read-only register with neither storage nor hook is a constant: its reset value. */

struct reg_impl {
    size_t field, size;                                   /* storage; size 0: none */
    uint64_t (*read)(const struct board *b, unsigned chip); /* own read rule */
    uint32_t (*write)(struct board *b, unsigned chip, uint64_t v); /* own write rule */
    uint32_t (*guard)(const struct board *b, unsigned chip);       /* refuses plain writes in some states */
};
#define BOARD_FIELD(f) .field = offsetof(struct board, f), .size = sizeof(((struct board *)0)->f)
#define CHIP_FIELD(f) .field = offsetof(struct board_chip, f), .size = sizeof(((struct board_chip *)0)->f)

static uint64_t rd_cycle(const struct board *b, unsigned chip) { (void)chip; return board_cycle_now(b); }
/* every link has the same latency (fabric_create, fabric_set_latency) */
static uint64_t rd_link_latency(const struct board *b, unsigned chip)
{
    (void)chip;
    return b->fabric ? fabric_link(b->fabric, 0, 1)->latency : 0;
}
static uint64_t rd_sync_quantum(const struct board *b, unsigned chip)
{
    (void)chip;
    return b->fabric ? b->fabric->sync.quantum_len : 0;
}
static uint64_t rd_untimed(const struct board *b, unsigned chip)
{
    (void)chip;
    return b->fabric ? b->fabric->sync.untimed : 0;
}
static uint64_t rd_run_progress(const struct board *b, unsigned chip)
{
    return b->fabric ? atomic_load_explicit(&b->fabric->sync.chip[chip].progress, memory_order_relaxed) : 0;
}

/* PROGRAM or RESET a chip (CHIP_CTRL write). */
static uint32_t chip_ctrl(struct board *b, unsigned i, uint32_t v)
{
    struct board_chip *c = &b->chip[i];
    if (v != TM3_CHIP_CTRL_PROGRAM && v != TM3_CHIP_CTRL_RESET) return TM3_E_INVAL;
    if (c->state == TM3_CHIP_RUNNING) {
        /* A chip an ABORT could not stop (hung): RESET kills it, which ends its part
         * of the run as a chip fault, and starts a new process (protocol §4). */
        if (v != TM3_CHIP_CTRL_RESET || !b->running || !b->run_unsettled || !c->in_run || b->port || c->pid <= 0)
            return TM3_E_CHIP_BUSY;
        fprintf(stderr, "tm3emu: chip %u (process %d) did not stop after the abort: killed for RESET\n", i,
                (int)c->pid);
        kill(c->pid, SIGKILL);
        board_chip_died(b, i);
        int rc = board_chip_spawn(b, i);
        if (rc < 0) {
            fprintf(stderr, "tm3emu: cannot restart chip %u: %s\n", i, strerror(-rc));
            return TM3_E_INTERNAL;
        }
        return TM3_OK;
    }
    struct ctl_msg m = {0}, r = {0};
    if (v == TM3_CHIP_CTRL_RESET) {
        if (c->state == TM3_CHIP_DEAD) {
            int rc = board_chip_spawn(b, i);
            if (rc < 0) {
                fprintf(stderr, "tm3emu: cannot restart chip %u: %s\n", i, strerror(-rc));
                return TM3_E_INTERNAL;
            }
            return TM3_OK;
        }
        m.type = CTL_RESET;
        uint32_t rc = board_chip_request(b, i, &m, &r);
        if (rc != TM3_OK) return rc;
        c->state = TM3_CHIP_BLANK;
        c->loaded_role = TM3_ROLE_BLANK;
        c->error = 0;
        c->error_text[0] = 0;
        return TM3_OK;
    }
    if (c->state == TM3_CHIP_DEAD) return TM3_E_CHIP_DEAD;
    if (c->role_reg == TM3_ROLE_BLANK || !chip_role_find(c->role_reg)) return TM3_E_ROLE;
    m.type = CTL_PROGRAM;
    m.role = c->role_reg;
    memcpy(m.params, c->params, sizeof m.params);
    uint32_t rc = board_chip_request(b, i, &m, &r);
    if (rc == TM3_E_ROLE) {
        c->error = TM3_E_ROLE;
        board_chip_error_text(c, r.text, sizeof r.text);
        if (r.text[0]) fprintf(stderr, "tm3emu: %s\n", c->error_text);
        return rc;
    }
    if (rc != TM3_OK) return rc;
    c->state = TM3_CHIP_READY;
    c->loaded_role = c->role_reg;
    c->error = 0;
    c->error_text[0] = 0;
    return TM3_OK;
}

static uint32_t wr_irq_enable(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v & ~TM3_IRQ_ALL) return TM3_E_INVAL;
    uint32_t old = b->irq_status & b->irq_enable;
    b->irq_enable = (uint32_t)v;
    board_irq_notify(b, old);
    return TM3_OK;
}

static uint32_t wr_err_status(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    b->err_status &= ~(uint32_t)v;
    if (!b->err_status) b->err_code = 0;
    return TM3_OK;
}

static uint32_t wr_run_ctrl(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v == TM3_RUN_ABORT) {
        board_run_abort_and_settle(b); /* "ends a run at once": the reply follows the end */
        return TM3_OK;
    }
    if (v != TM3_RUN_START) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (board_dma_busy(b)) return TM3_E_DMA_BUSY;
    return board_run_start(b);
}

/* the value, then the run (as RUN_CTRL); chips read the fabric only in a run */
static uint32_t wr_link_latency(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v < TM3_LINK_LATENCY_MIN || v > TM3_LINK_LATENCY_MAX) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (!b->fabric || fabric_set_latency(b->fabric, (uint32_t)v) != 0) return TM3_E_INTERNAL;
    board_log(b, "link latency set to %u cycles", (unsigned)v);
    return TM3_OK;
}

/* the value, then the run (as LINK_LATENCY); chips read it at their run's start */
static uint32_t wr_sync_quantum(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v > TM3_SYNC_QUANTUM_MAX) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (!b->fabric) return TM3_E_INTERNAL;
    b->fabric->sync.quantum_len = (uint32_t)v;
    board_log(b, "sync quantum set to %u cycles%s", (unsigned)v, v ? "" : " (exact channel clocks)");
    return TM3_OK;
}

/* the value, then the run (as SYNC_QUANTUM); fabric_run_prepare and the roles read it in a run */
static uint32_t wr_untimed(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v > 1) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (!b->fabric) return TM3_E_INTERNAL;
    b->fabric->sync.untimed = (uint32_t)v;
    board_log(b, "runs %s", v ? "untimed (no cycles modelled)" : "timed");
    return TM3_OK;
}

/* DMA_CTRL after its guard: the DIR and IRQ bits, or START. */
static uint32_t wr_dma_ctrl(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v & ~TM3_DMA_CTRL_MASK) return TM3_E_INVAL;
    if (!(v & TM3_DMA_CTRL_START)) {
        b->dma_ctrl = (uint32_t)v;
        return TM3_OK;
    }
    return board_dma_start(b, (uint32_t)v);
}

static uint32_t wr_chip_ctrl(struct board *b, unsigned chip, uint64_t v) { return chip_ctrl(b, chip, (uint32_t)v); }

/* The DMA descriptor is not written while a transfer runs. */
static uint32_t guard_dma_idle(const struct board *b, unsigned chip)
{
    (void)chip;
    return board_dma_busy(b) ? TM3_E_DMA_BUSY : TM3_OK;
}

/* A chip's ROLE and PARAMs are not written while it runs. */
static uint32_t guard_chip_idle(const struct board *b, unsigned chip)
{
    return b->chip[chip].state == TM3_CHIP_RUNNING ? TM3_E_CHIP_BUSY : TM3_OK;
}

/* Storage and hooks of every row of the table (tm3_regs.h), by row index. */
static const struct reg_impl reg_impl[TM3_RI_COUNT] = {
    [TM3_RI_REG_CYCLE] = {.read = rd_cycle},
    [TM3_RI_REG_SCRATCH] = {BOARD_FIELD(scratch)},
    [TM3_RI_REG_IRQ_STATUS] = {BOARD_FIELD(irq_status)},
    [TM3_RI_REG_IRQ_ENABLE] = {BOARD_FIELD(irq_enable), .write = wr_irq_enable},
    [TM3_RI_REG_ERR_STATUS] = {BOARD_FIELD(err_status), .write = wr_err_status},
    [TM3_RI_REG_ERR_CODE] = {BOARD_FIELD(err_code)},
    [TM3_RI_REG_RUN_CTRL] = {.write = wr_run_ctrl},
    [TM3_RI_REG_RUN_STATUS] = {BOARD_FIELD(run_status)},
    [TM3_RI_REG_RUN_CYCLES] = {BOARD_FIELD(run_cycles)},
    [TM3_RI_REG_LINK_LATENCY] = {.read = rd_link_latency, .write = wr_link_latency},
    [TM3_RI_REG_SYNC_QUANTUM] = {.read = rd_sync_quantum, .write = wr_sync_quantum},
    [TM3_RI_REG_UNTIMED] = {.read = rd_untimed, .write = wr_untimed},
    [TM3_RI_REG_DMA_CHIP] = {BOARD_FIELD(dma_chip), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_WINDOW] = {BOARD_FIELD(dma_window), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_SRAM_ADDR] = {BOARD_FIELD(dma_sram_addr), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_LEN] = {BOARD_FIELD(dma_len), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_WIN_OFFSET] = {BOARD_FIELD(dma_win_offset), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_CTRL] = {BOARD_FIELD(dma_ctrl), .guard = guard_dma_idle, .write = wr_dma_ctrl},
    [TM3_RI_REG_DMA_STATUS] = {BOARD_FIELD(dma_status)},
    [TM3_RI_REG_DMA_DONE_BYTES] = {BOARD_FIELD(dma_done_bytes)},
    [TM3_RI_CHIP_ROLE] = {CHIP_FIELD(role_reg), .guard = guard_chip_idle},
    [TM3_RI_CHIP_CTRL] = {.write = wr_chip_ctrl},
    [TM3_RI_CHIP_STATE] = {CHIP_FIELD(state)},
    [TM3_RI_CHIP_ERROR_REG] = {CHIP_FIELD(error)},
    [TM3_RI_CHIP_PID] = {CHIP_FIELD(pid)},
    [TM3_RI_CHIP_LOADED_ROLE] = {CHIP_FIELD(loaded_role)},
    [TM3_RI_CHIP_PARAM0] = {CHIP_FIELD(params[0]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM1] = {CHIP_FIELD(params[1]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM2] = {CHIP_FIELD(params[2]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM3] = {CHIP_FIELD(params[3]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM4] = {CHIP_FIELD(params[4]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM5] = {CHIP_FIELD(params[5]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM6] = {CHIP_FIELD(params[6]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM7] = {CHIP_FIELD(params[7]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_SYNC_STEPS] = {CHIP_FIELD(run.sync_steps)},
    [TM3_RI_CHIP_SYNC_WAITS] = {CHIP_FIELD(run.sync_waits)},
    [TM3_RI_CHIP_SYNC_SLEEPS] = {CHIP_FIELD(run.sync_sleeps)},
    [TM3_RI_CHIP_RUN_WORK_NS] = {CHIP_FIELD(run.work_ns)},
    [TM3_RI_CHIP_RUN_SYNC_NS] = {CHIP_FIELD(run.sync_ns)},
    [TM3_RI_CHIP_RUN_CPU_NS] = {CHIP_FIELD(run.cpu_ns)},
    [TM3_RI_CHIP_RUN_LATE] = {CHIP_FIELD(run.late)},
    [TM3_RI_CHIP_RUN_PROGRESS] = {.read = rd_run_progress},
};
_Static_assert(sizeof(pid_t) == 4, "CHIP_PID reads the pid field as 4 bytes");
_Static_assert(LINK_DEFAULT_LATENCY == TM3_LINK_LATENCY_RESET, "tm3emu starts with the table's LINK_LATENCY reset");

/* The name of a table row reg_impl cannot serve (a writable one with nowhere to
 * write, a read-only one with no value to read, storage of the wrong width), NULL
 * when every row is served: a board bug, refused at start. */
const char *board_reg_impl_gap(void)
{
    for (unsigned k = 0; k < TM3_RI_COUNT; k++) {
        const struct tm3_reg_info *info = tm3_reg_info(k);
        const struct reg_impl *im = &reg_impl[k];
        int stored = im->size != 0, writes = stored || im->write, reads = stored || im->read;
        if (stored && im->size != info->width) return info->name;
        if ((info->access == TM3_ACC_RW || info->access == TM3_ACC_W1C) && !(writes && reads)) return info->name;
        if (info->access == TM3_ACC_WO && !im->write) return info->name;
        if (info->access == TM3_ACC_RO && !reads && info->reset == TM3_RESET_VARIES) return info->name;
    }
    return NULL;
}

/* The storage of row k for chip `chip`, NULL when it has none. */
static void *reg_storage(const struct board *b, unsigned k, unsigned chip)
{
    const struct reg_impl *im = &reg_impl[k];
    if (!im->size) return NULL;
    const char *base = tm3_reg_info(k)->per_chip ? (const char *)&b->chip[chip] : (const char *)b;
    return (void *)(base + im->field);
}

/* The value a read of row k for chip `chip` returns (write-only registers: 0). */
uint64_t board_reg_value(const struct board *b, unsigned k, unsigned chip)
{
    const struct tm3_reg_info *info = tm3_reg_info(k);
    const struct reg_impl *im = &reg_impl[k];
    if (info->access == TM3_ACC_WO) return 0;
    if (im->read) return im->read(b, chip);
    const void *p = reg_storage(b, k, chip);
    if (!p) return info->reset; /* a constant */
    if (im->size == 8) {
        uint64_t v;
        memcpy(&v, p, 8);
        return v;
    }
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}

/* A write of row k for chip `chip` that passed offset, width and access checks:
 * the guard, then the register's own rule or the plain store (RW) / clear (W1C). */
uint32_t board_reg_write(struct board *b, unsigned k, unsigned chip, uint64_t v)
{
    const struct reg_impl *im = &reg_impl[k];
    if (im->guard) {
        uint32_t rc = im->guard(b, chip);
        if (rc != TM3_OK) return rc;
    }
    if (im->write) return im->write(b, chip, v);
    void *p = reg_storage(b, k, chip);
    if (!p) return TM3_E_INTERNAL; /* the table and reg_impl disagree: a board bug */
    if (im->size == 8) {
        memcpy(p, &v, 8);
        return TM3_OK;
    }
    uint32_t v32 = (uint32_t)v, cur;
    if (tm3_reg_info(k)->access == TM3_ACC_W1C) {
        memcpy(&cur, p, 4);
        v32 = cur & ~v32;
    }
    memcpy(p, &v32, 4);
    return TM3_OK;
}

/* The register row at offset (and its chip) for an access of `width` bytes: TM3_OK,
 * TM3_E_REG_OFFSET (no register there) or TM3_E_REG_WIDTH (not its width). */
static uint32_t reg_lookup(uint32_t offset, uint32_t width, unsigned *k, uint32_t *chip)
{
    int row = tm3_reg_find(offset, chip);
    if (row < 0) return TM3_E_REG_OFFSET;
    if (width != tm3_reg_info((unsigned)row)->width) return TM3_E_REG_WIDTH;
    *k = (unsigned)row;
    return TM3_OK;
}

uint32_t board_reg_read_command(struct board *b, const struct tm3_reg_read *r, uint8_t *out, size_t *outlen)
{
    uint32_t chip;
    unsigned k;
    uint32_t rc = reg_lookup(r->offset, r->width, &k, &chip);
    if (rc != TM3_OK) return rc;
    struct tm3_reg_value v = {board_reg_value(b, k, chip)};
    tm3_reg_value_encode(out, &v);
    *outlen = sizeof v;
    return TM3_OK;
}

uint32_t board_reg_write_command(struct board *b, const struct tm3_reg_write *w)
{
    uint32_t chip;
    unsigned k;
    uint32_t rc = reg_lookup(w->offset, w->width, &k, &chip);
    if (rc != TM3_OK) return rc;
    const struct tm3_reg_info *info = tm3_reg_info(k);
    if (info->access == TM3_ACC_RO) return TM3_E_REG_ACCESS;
    if (info->width == 4 && (w->value >> 32)) return TM3_E_INVAL;
    return board_reg_write(b, k, chip, w->value);
}
