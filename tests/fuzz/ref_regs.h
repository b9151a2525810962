/*
 * ref_regs.h - the fuzz harness's own copy of the register map of docs/protocol.md
 * §3 (offset, width, access), written from the spec and kept apart from the board's
 * table (protocol/tm3_regs.h) so that the harness judges the board's register path
 * independently.  tests/test_regs.c checks that the two agree at every offset.
 */
#ifndef REF_REGS_H
#define REF_REGS_H

#include <stddef.h>
#include <stdint.h>

enum { REF_NONE, REF_RO, REF_RW, REF_W1C, REF_WO };

struct ref_reg {
    uint32_t off;
    uint32_t width;
    int access;
};

static const struct ref_reg ref_top[] = {
    {0x000, 4, REF_RO}, {0x004, 4, REF_RO}, {0x008, 4, REF_RO}, {0x00c, 4, REF_RO},
    {0x010, 8, REF_RO}, {0x018, 4, REF_RW}, {0x020, 4, REF_W1C}, {0x024, 4, REF_RW},
    {0x028, 4, REF_W1C}, {0x02c, 4, REF_RO}, {0x030, 4, REF_WO}, {0x034, 4, REF_RO},
    {0x038, 8, REF_RO}, {0x040, 4, REF_RW}, {0x044, 4, REF_RW}, {0x048, 4, REF_RW}, {0x100, 4, REF_RW},
    {0x104, 4, REF_RW}, {0x108, 4, REF_RW}, {0x10c, 4, REF_RW}, {0x110, 8, REF_RW}, {0x118, 4, REF_RW}, {0x11c, 4, REF_RO},
    {0x120, 4, REF_RO},
};
static const struct ref_reg ref_chip[] = {
    {0x00, 4, REF_RW}, {0x04, 4, REF_WO}, {0x08, 4, REF_RO}, {0x0c, 4, REF_RO}, {0x10, 4, REF_RO},
    {0x14, 4, REF_RO}, {0x18, 4, REF_RO}, {0x20, 4, REF_RW}, {0x24, 4, REF_RW}, {0x28, 4, REF_RW},
    {0x2c, 4, REF_RW}, {0x30, 4, REF_RW}, {0x34, 4, REF_RW}, {0x38, 4, REF_RW}, {0x3c, 4, REF_RW},
};
/* the second per-chip block at 0x300 + 0x40 * i: the run counters (TM3_FEAT_RUN_STATS;
 * RUN_LATE at 0x30: TM3_FEAT_QUANTUM; RUN_PROGRESS at 0x38: TM3_FEAT_RUN_PROGRESS) */
static const struct ref_reg ref_chip_run[] = {
    {0x00, 8, REF_RO}, {0x08, 8, REF_RO}, {0x10, 8, REF_RO}, {0x18, 8, REF_RO}, {0x20, 8, REF_RO}, {0x28, 8, REF_RO},
    {0x30, 8, REF_RO}, {0x38, 8, REF_RO},
};

/* Access class and width of offset by the reference map. */
static inline int ref_lookup(uint32_t off, uint32_t *width)
{
    *width = 0;
    for (size_t i = 0; i < sizeof ref_top / sizeof ref_top[0]; i++)
        if (ref_top[i].off == off) return *width = ref_top[i].width, ref_top[i].access;
    if (off >= 0x200 && off < 0x200 + 4 * 0x40)
        for (size_t i = 0; i < sizeof ref_chip / sizeof ref_chip[0]; i++)
            if (ref_chip[i].off == (off - 0x200) % 0x40) return *width = ref_chip[i].width, ref_chip[i].access;
    if (off >= 0x300 && off < 0x300 + 4 * 0x40)
        for (size_t i = 0; i < sizeof ref_chip_run / sizeof ref_chip_run[0]; i++)
            if (ref_chip_run[i].off == (off - 0x300) % 0x40)
                return *width = ref_chip_run[i].width, ref_chip_run[i].access;
    return REF_NONE;
}

#endif /* REF_REGS_H */
