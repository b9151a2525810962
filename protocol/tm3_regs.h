/*
 * tm3_regs.h - the one register table of protocol v1 (docs/protocol.md §3), in the
 * style of QEMU's registerfields.h and RegisterAccessInfo[]: every register is one
 * X-macro row - C symbol, name, offset, width, access, reset value, the feature bit
 * of the VERSION reply that says a board has it (0: every board), one-line meaning.
 * From it come the offset constants (TM3_REG_ID, TM3_CHIP_ROLE, ...), the descriptor
 * array tm3_reg_info() and the lookup tm3_reg_find() that the board's register path,
 * the driver's names and widths and the tests use.  Per-chip rows are relative to
 * chip i's block, TM3_REG_CHIP_BASE + i * TM3_REG_CHIP_STRIDE (rows at
 * TM3_CHIP_RUN_BLOCK and above are in the chip's second block), and are expanded
 * by chip index in tm3_reg_entry().  tests/test_regs.c checks the protocol doc's
 * table, the conformance suite's list and the fuzz harness's reference map against
 * it.  Included by tm3_proto.h (after the constants the rows name); include that.
 */
#ifndef TM3_REGS_H
#define TM3_REGS_H

#include <stdio.h>

#ifndef TM3_PROTO_H
#error "tm3_regs.h is part of tm3_proto.h: include tm3_proto.h"
#endif

/* Access classes (docs/protocol.md §3). */
enum tm3_reg_access {
    TM3_ACC_NONE = 0, /* no register at that offset */
    TM3_ACC_RO,       /* read-only: a write is E_REG_ACCESS */
    TM3_ACC_RW,       /* read-write */
    TM3_ACC_W1C,      /* write 1 to clear */
    TM3_ACC_WO,       /* write-only: reads as 0 */
};

/* log2 of a power of two below 2^32, as an integer constant expression. */
#define TM3_LOG2_8(v) ((v) >= 128u ? 7 : (v) >= 64u ? 6 : (v) >= 32u ? 5 : (v) >= 16u ? 4 : (v) >= 8u ? 3 : (v) >= 4u ? 2 : (v) >= 2u ? 1 : 0)
#define TM3_LOG2_16(v) ((v) >> 8 ? 8 + TM3_LOG2_8((v) >> 8) : TM3_LOG2_8(v))
#define TM3_LOG2_32(v) ((v) >> 16 ? 16 + TM3_LOG2_16((v) >> 16) : TM3_LOG2_16(v))
#define TM3_SRAM_LOG2 ((uint32_t)TM3_LOG2_32(TM3_SRAM_BYTES))
_Static_assert((1u << TM3_SRAM_LOG2) == TM3_SRAM_BYTES, "SRAM size is a power of two");

/* CAPS: bits 0..7 chips, 8..15 log2 SRAM bytes per chip, 16..23 DMA windows. */
#define TM3_CAPS_CHIPS_SHIFT 0
#define TM3_CAPS_SRAM_LOG2_SHIFT 8
#define TM3_CAPS_WINDOWS_SHIFT 16
#define TM3_CAPS_VALUE                                                                       \
    (TM3_NUM_CHIPS << TM3_CAPS_CHIPS_SHIFT | TM3_SRAM_LOG2 << TM3_CAPS_SRAM_LOG2_SHIFT |     \
     TM3_NUM_WINDOWS << TM3_CAPS_WINDOWS_SHIFT)

#define TM3_LINK_LATENCY_RESET 4u /* LINK_LATENCY of a board started with no other (tm3emu) */
/* The reset "value" of a register the board fills at start (CHIP_PID: a process id). */
#define TM3_RESET_VARIES UINT64_MAX

/* The board's registers: X(sym, name, offset, width, access, reset, feature, meaning).
 * The symbol is the offset constant's name without TM3_. */
#define TM3_BOARD_REGS(X)                                                                                      \
    X(REG_ID, "ID", 0x000, 4, RO, TM3_BOARD_ID, 0, "board identity")                                         \
    X(REG_VERSION, "VERSION", 0x004, 4, RO, TM3_PROTO_VERSION, 0, "protocol major << 16 | minor")             \
    X(REG_CAPS, "CAPS", 0x008, 4, RO, TM3_CAPS_VALUE, 0, "chips, log2 SRAM bytes, DMA windows")              \
    X(REG_CLOCK_HZ, "CLOCK_HZ", 0x00c, 4, RO, TM3_CLOCK_HZ, 0, "board clock")                                \
    X(REG_CYCLE, "CYCLE", 0x010, 8, RO, 0, 0, "board cycle counter")                                          \
    X(REG_SCRATCH, "SCRATCH", 0x018, 4, RW, 0, 0, "no effect; for host tests")                                \
    X(REG_IRQ_STATUS, "IRQ_STATUS", 0x020, 4, W1C, 0, 0, "raised interrupt causes (TM3_IRQ_*)")               \
    X(REG_IRQ_ENABLE, "IRQ_ENABLE", 0x024, 4, RW, 0, 0, "causes that send an IRQ event")                      \
    X(REG_ERR_STATUS, "ERR_STATUS", 0x028, 4, W1C, 0, 0, "sticky error classes (TM3_ERR_*)")                  \
    X(REG_ERR_CODE, "ERR_CODE", 0x02c, 4, RO, 0, 0, "first error's E_* code; bits 16..23 chip + 1")           \
    X(REG_RUN_CTRL, "RUN_CTRL", 0x030, 4, WO, 0, 0, "bit 0 START, bit 1 ABORT")                               \
    X(REG_RUN_STATUS, "RUN_STATUS", 0x034, 4, RO, 0, 0, "RUNNING, DONE, ABORTED")                             \
    X(REG_RUN_CYCLES, "RUN_CYCLES", 0x038, 8, RO, 0, 0, "cycles of the last run")                             \
    X(REG_LINK_LATENCY, "LINK_LATENCY", 0x040, 4, RW, TM3_LINK_LATENCY_RESET, TM3_FEAT_LINK_LATENCY,           \
      "every inter-chip link's latency in cycles")                                                            \
    X(REG_SYNC_QUANTUM, "SYNC_QUANTUM", 0x044, 4, RW, 0, TM3_FEAT_QUANTUM, "0 exact; N: chips meet every N")  \
    X(REG_UNTIMED, "UNTIMED", 0x048, 4, RW, 0, TM3_FEAT_UNTIMED, "1: runs model no time")                      \
    X(REG_DMA_CHIP, "DMA_CHIP", 0x100, 4, RW, 0, 0, "target chip")                                            \
    X(REG_DMA_WINDOW, "DMA_WINDOW", 0x104, 4, RW, 0, 0, "host window index")                                  \
    X(REG_DMA_SRAM_ADDR, "DMA_SRAM_ADDR", 0x108, 4, RW, 0, 0, "byte address in the chip's SRAM")              \
    X(REG_DMA_LEN, "DMA_LEN", 0x10c, 4, RW, 0, 0, "bytes to move")                                            \
    X(REG_DMA_WIN_OFFSET, "DMA_WIN_OFFSET", 0x110, 8, RW, 0, 0, "byte offset in the window")                  \
    X(REG_DMA_CTRL, "DMA_CTRL", 0x118, 4, RW, 0, 0, "START (reads as BUSY), TO_HOST, IRQ")                    \
    X(REG_DMA_STATUS, "DMA_STATUS", 0x11c, 4, RO, 0, 0, "BUSY, DONE, ERROR; bits 16..23 the code")            \
    X(REG_DMA_DONE_BYTES, "DMA_DONE_BYTES", 0x120, 4, RO, 0, 0, "bytes moved by the current/last transfer")

/* Each chip's registers, offsets relative to its block; same columns. */
#define TM3_CHIP_REGS(X)                                                                                       \
    X(CHIP_ROLE, "ROLE", 0x00, 4, RW, 0, 0, "role to load on PROGRAM")                                        \
    X(CHIP_CTRL, "CTRL", 0x04, 4, WO, 0, 0, "bit 0 PROGRAM, bit 1 RESET")                                     \
    X(CHIP_STATE, "STATE", 0x08, 4, RO, TM3_CHIP_BLANK, 0, "TM3_CHIP_* state")                                \
    X(CHIP_ERROR_REG, "ERROR", 0x0c, 4, RO, 0, 0, "last chip error")                                          \
    X(CHIP_PID, "PID", 0x10, 4, RO, TM3_RESET_VARIES, 0, "OS process id of the chip, 0 when dead")           \
    X(CHIP_SRAM_SIZE, "SRAM_SIZE", 0x14, 4, RO, TM3_SRAM_BYTES, 0, "SRAM bytes")                              \
    X(CHIP_LOADED_ROLE, "LOADED_ROLE", 0x18, 4, RO, 0, 0, "role now loaded")                                  \
    X(CHIP_PARAM0, "PARAM0", 0x20, 4, RW, 0, 0, "role parameter 0")                                           \
    X(CHIP_PARAM1, "PARAM1", 0x24, 4, RW, 0, 0, "role parameter 1")                                           \
    X(CHIP_PARAM2, "PARAM2", 0x28, 4, RW, 0, 0, "role parameter 2")                                           \
    X(CHIP_PARAM3, "PARAM3", 0x2c, 4, RW, 0, 0, "role parameter 3")                                           \
    X(CHIP_PARAM4, "PARAM4", 0x30, 4, RW, 0, 0, "role parameter 4")                                           \
    X(CHIP_PARAM5, "PARAM5", 0x34, 4, RW, 0, 0, "role parameter 5")                                           \
    X(CHIP_PARAM6, "PARAM6", 0x38, 4, RW, 0, 0, "role parameter 6")                                           \
    X(CHIP_PARAM7, "PARAM7", 0x3c, 4, RW, 0, 0, "role parameter 7")                                           \
    X(CHIP_SYNC_STEPS, "SYNC_STEPS", 0x100, 8, RO, 0, TM3_FEAT_RUN_STATS, "synchronisation steps taken")      \
    X(CHIP_SYNC_WAITS, "SYNC_WAITS", 0x108, 8, RO, 0, TM3_FEAT_RUN_STATS, "times it waited to be woken")      \
    X(CHIP_SYNC_SLEEPS, "SYNC_SLEEPS", 0x110, 8, RO, 0, TM3_FEAT_RUN_STATS, "waits that slept in the kernel") \
    X(CHIP_RUN_WORK_NS, "RUN_WORK_NS", 0x118, 8, RO, 0, TM3_FEAT_RUN_STATS, "wall ns in the role's work")     \
    X(CHIP_RUN_SYNC_NS, "RUN_SYNC_NS", 0x120, 8, RO, 0, TM3_FEAT_RUN_STATS, "wall ns in synchronisation")     \
    X(CHIP_RUN_CPU_NS, "RUN_CPU_NS", 0x128, 8, RO, 0, TM3_FEAT_RUN_STATS, "CPU ns of the chip over its part") \
    X(CHIP_RUN_LATE, "RUN_LATE", 0x130, 8, RO, 0, TM3_FEAT_QUANTUM, "messages handled late")                  \
    X(CHIP_RUN_PROGRESS, "RUN_PROGRESS", 0x138, 8, RO, 0, TM3_FEAT_RUN_PROGRESS, "work finished, read live")

/* The offset constants: TM3_REG_ID = 0x000, ..., TM3_CHIP_ROLE = 0x00, ... */
#define TM3_REG_X_OFFSET(sym, name, off, width, acc, reset, feat, meaning) TM3_##sym = (off),
enum { TM3_BOARD_REGS(TM3_REG_X_OFFSET) TM3_CHIP_REGS(TM3_REG_X_OFFSET) };

/* Row indices: TM3_RI_REG_ID = 0, ..., TM3_RI_CHIP_ROLE, ...; board rows first. */
#define TM3_REG_X_INDEX(sym, name, off, width, acc, reset, feat, meaning) TM3_RI_##sym,
enum { TM3_BOARD_REGS(TM3_REG_X_INDEX) TM3_RI_BOARD_END, TM3_RI_CHIP_FIRST = TM3_RI_BOARD_END,
       TM3_RI_CHIP_BEFORE = TM3_RI_CHIP_FIRST - 1, TM3_CHIP_REGS(TM3_REG_X_INDEX) TM3_RI_COUNT };
#define TM3_REG_BOARD_ROWS ((unsigned)TM3_RI_BOARD_END)
#define TM3_REG_CHIP_ROWS ((unsigned)(TM3_RI_COUNT - TM3_RI_CHIP_FIRST))
/* Concrete registers: the board's and every chip's. */
#define TM3_REG_ENTRIES (TM3_REG_BOARD_ROWS + TM3_NUM_CHIPS * TM3_REG_CHIP_ROWS)

struct tm3_reg_info {
    const char *name;    /* "ID"; per-chip rows without the chip: "ROLE" (chip 2's: CHIP2_ROLE) */
    uint32_t offset;     /* byte offset; per-chip rows: relative to the chip's block */
    uint32_t width;      /* 4 or 8 bytes */
    uint32_t access;     /* enum tm3_reg_access */
    uint32_t per_chip;   /* 1: one per chip (offset relative), 0: the board's */
    uint32_t feature;    /* TM3_FEAT_* the board sets when it has the register; 0: always */
    uint64_t reset;      /* value on a freshly started board, or TM3_RESET_VARIES */
    const char *meaning; /* one line */
};

/* Row k (0 .. TM3_RI_COUNT-1) of the table, NULL past the end. */
static inline const struct tm3_reg_info *tm3_reg_info(unsigned k)
{
#define TM3_REG_X_BOARD(sym, name, off, width, acc, reset, feat, meaning) \
    {name, off, width, TM3_ACC_##acc, 0, feat, reset, meaning},
#define TM3_REG_X_CHIP(sym, name, off, width, acc, reset, feat, meaning) \
    {name, off, width, TM3_ACC_##acc, 1, feat, reset, meaning},
    static const struct tm3_reg_info rows[TM3_RI_COUNT] = {TM3_BOARD_REGS(TM3_REG_X_BOARD)
                                                               TM3_CHIP_REGS(TM3_REG_X_CHIP)};
#undef TM3_REG_X_BOARD
#undef TM3_REG_X_CHIP
    return k < TM3_RI_COUNT ? &rows[k] : NULL;
}

/* The absolute offset of row k for chip `chip` (board rows: their own offset). */
static inline uint32_t tm3_reg_offset(unsigned k, uint32_t chip)
{
    const struct tm3_reg_info *r = tm3_reg_info(k);
    return r->per_chip ? TM3_REG_CHIP_BASE + chip * TM3_REG_CHIP_STRIDE + r->offset : r->offset;
}

/* The row index of the register at byte offset `off` (*chip: its chip, 0 for the
 * board's), or -1 when no register is there. */
static inline int tm3_reg_find(uint32_t off, uint32_t *chip)
{
    *chip = 0;
    unsigned first = 0, end = TM3_REG_BOARD_ROWS;
    uint32_t rel = off;
    if (off >= TM3_REG_CHIP_BASE && off < TM3_REG_CHIP_RUN_END) {
        uint32_t area = off < TM3_REG_CHIP_END ? TM3_REG_CHIP_BASE : TM3_REG_CHIP_RUN_BASE;
        *chip = (off - area) / TM3_REG_CHIP_STRIDE;
        rel = (off - area) % TM3_REG_CHIP_STRIDE + (area - TM3_REG_CHIP_BASE);
        first = TM3_RI_CHIP_FIRST;
        end = TM3_RI_COUNT;
    }
    for (unsigned k = first; k < end; k++)
        if (tm3_reg_info(k)->offset == rel) return (int)k;
    *chip = 0;
    return -1;
}

/* Concrete register e (0 .. TM3_REG_ENTRIES-1) in offset order: its row index,
 * *chip and *offset; -1 past the end. */
static inline int tm3_reg_entry(unsigned e, uint32_t *chip, uint32_t *offset)
{
    if (e >= TM3_REG_ENTRIES) return -1;
    unsigned k;
    *chip = 0;
    if (e < TM3_REG_BOARD_ROWS) {
        k = e;
    } else {
        /* chips' first blocks, then their second blocks, each chip's rows in order */
        unsigned c = e - TM3_REG_BOARD_ROWS, first_rows = 0;
        while (first_rows < TM3_REG_CHIP_ROWS && tm3_reg_info(TM3_RI_CHIP_FIRST + first_rows)->offset < TM3_CHIP_RUN_BLOCK)
            first_rows++;
        unsigned n = TM3_NUM_CHIPS * first_rows;
        if (c < n) {
            *chip = c / first_rows;
            k = TM3_RI_CHIP_FIRST + c % first_rows;
        } else {
            c -= n;
            unsigned second_rows = TM3_REG_CHIP_ROWS - first_rows;
            *chip = c / second_rows;
            k = TM3_RI_CHIP_FIRST + first_rows + c % second_rows;
        }
    }
    *offset = tm3_reg_offset(k, *chip);
    return (int)k;
}

/* A concrete register's name: "ID", "CHIP2_ROLE". */
static inline void tm3_reg_name(unsigned k, uint32_t chip, char *buf, size_t len)
{
    const struct tm3_reg_info *r = tm3_reg_info(k);
    if (r->per_chip) snprintf(buf, len, "CHIP%u_%s", (unsigned)chip, r->name);
    else snprintf(buf, len, "%s", r->name);
}

#endif /* TM3_REGS_H */
