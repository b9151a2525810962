/*
 * test_regs.c - the one register table (protocol/tm3_regs.h) and the copies that
 * are kept apart from it on purpose agree with it: the register table of
 * docs/protocol.md §3 (parsed from the markdown: offset, name, width, access, reset,
 * and the feature an optional group names), the conformance suite's literal list
 * (tm3-conformance --list-registers), the fuzz harness's reference map
 * (tests/fuzz/ref_regs.h) and the fuzz seeds' register list (tests/fuzz/seeds.py).
 * A doc edit or a table edit that disagrees fails here.  Also the table itself: no
 * overlaps, lookups round-trip, the driver names and sizes from it, nothing else
 * decodes.
 */
#include "tm3test.h"

#include <errno.h>
#include <limits.h>
#include <stdlib.h>

#include "fuzz/ref_regs.h"
#include "tm3_proto.h"
#include "tm3drv.h"

#define SCAN_END (TM3_REG_CHIP_RUN_END + 0x100u) /* offsets probed: past every register */

static const char *acc_name(uint32_t a)
{
    static const char *const names[] = {"none", "RO", "RW", "W1C", "WO"};
    return a < 5 ? names[a] : "?";
}

/* The table is a map: entries in offset order, aligned, apart; every offset of an
 * entry finds it (and the driver names and sizes it so), every other finds nothing. */
TM3_TEST(regs_table_consistent)
{
    uint32_t prev_end = 0;
    int hit[SCAN_END] = {0};
    for (unsigned e = 0; e < TM3_REG_ENTRIES; e++) {
        uint32_t chip, off, fchip;
        int k = tm3_reg_entry(e, &chip, &off);
        CHECK(k >= 0);
        const struct tm3_reg_info *r = tm3_reg_info((unsigned)k);
        CHECK(r->width == 4 || r->width == 8);
        CHECK(r->access >= TM3_ACC_RO && r->access <= TM3_ACC_WO);
        if (off % r->width || off < prev_end) TM3_FAIL("entry %u (%s) at 0x%03x overlaps or is unaligned", e, r->name, off);
        prev_end = off + r->width;
        CHECK(off < SCAN_END);
        hit[off] = 1;
        CHECK_EQ_I64(tm3_reg_find(off, &fchip), k);
        CHECK_EQ_U64(fchip, chip);
        char name[40], drv[40];
        tm3_reg_name((unsigned)k, chip, name, sizeof name);
        CHECK(tm3drv_reg_name(off, drv, sizeof drv) && !strcmp(drv, name));
        CHECK_EQ_I64(tm3drv_reg_width(off), r->width);
    }
    CHECK(tm3_reg_entry(TM3_REG_ENTRIES, &(uint32_t){0}, &(uint32_t){0}) < 0);
    for (uint32_t off = 0; off < SCAN_END; off++) {
        uint32_t chip;
        if (!hit[off] && tm3_reg_find(off, &chip) >= 0) TM3_FAIL("0x%03x decodes but is no entry", off);
    }
    CHECK_EQ_U64(tm3_reg_info(TM3_RI_REG_CAPS)->reset, 0x00081504); /* 4 chips, 2^21 SRAM bytes, 8 windows */
}

/* ---- docs/protocol.md §3 --------------------------------------------------------- */

struct doc_row {
    uint32_t off;      /* relative to the chip block for per-chip rows */
    int per_chip;
    char name[40];
    uint32_t width;
    char access[8];
    uint64_t reset;    /* TM3_RESET_VARIES: "the pid" */
    uint32_t feature;  /* the TM3_FEAT_* its meaning names, 0 if none */
};

/* The cells of a markdown table row (split at '|' not escaped as "\|"); returns how many. */
static int split_cells(char *line, char *cells[], int max)
{
    int n = 0;
    char *p = line;
    if (*p == '|') p++;
    while (*p && n < max) {
        char *start = p;
        while (*p && !(*p == '|' && (p == start || p[-1] != '\\'))) p++;
        char *end = p;
        if (*p) *p++ = 0;
        while (*start == ' ') start++;
        while (end > start && (end[-1] == ' ' || end[-1] == '\n')) *--end = 0;
        cells[n++] = start;
        if (!*p || *p == '\n') break;
    }
    return n;
}

static const char ELLIPSIS[] = "\xe2\x80\xa6"; /* … */

/* Parse "0x200 + 0x40·i" or "0x220 … 0x23c + 0x40·i" or "0x000": first and last
 * offset, per-chip or not. */
static void parse_offset(const char *cell, uint32_t *first, uint32_t *last, int *per_chip)
{
    char *end;
    *first = *last = (uint32_t)strtoul(cell, &end, 16);
    if (end == cell) TM3_FAIL("docs/protocol.md §3: bad offset cell '%s'", cell);
    while (*end == ' ') end++;
    if (!strncmp(end, ELLIPSIS, 3)) {
        const char *q = end + 3;
        *last = (uint32_t)strtoul(q, &end, 16);
        if (end == q) TM3_FAIL("docs/protocol.md §3: bad offset range '%s'", cell);
        while (*end == ' ') end++;
    }
    *per_chip = 0;
    if (*end == '+') {
        char *q = end + 1;
        unsigned long stride = strtoul(q, &end, 16);
        if (end == q || stride != TM3_REG_CHIP_STRIDE || strcmp(end, "\xc2\xb7i"))
            TM3_FAIL("docs/protocol.md §3: offset '%s' is not '<base> + 0x%x·i'", cell, TM3_REG_CHIP_STRIDE);
        *per_chip = 1;
    } else if (*end) {
        TM3_FAIL("docs/protocol.md §3: trailing text in offset '%s'", cell);
    }
}

/* The feature a meaning cell names (`TM3_FEAT_X`), 0 if none. */
static uint32_t named_feature(const char *meaning)
{
    static const struct { const char *name; uint32_t bit; } feats[] = {
        {"TM3_FEAT_LINK_LATENCY", TM3_FEAT_LINK_LATENCY}, {"TM3_FEAT_RUN_STATS", TM3_FEAT_RUN_STATS},
        {"TM3_FEAT_QUANTUM", TM3_FEAT_QUANTUM},           {"TM3_FEAT_UNTIMED", TM3_FEAT_UNTIMED},
        {"TM3_FEAT_RUN_PROGRESS", TM3_FEAT_RUN_PROGRESS}, {"TM3_FEAT_TRACE", TM3_FEAT_TRACE},
        {"TM3_FEAT_CHIP_ERROR", TM3_FEAT_CHIP_ERROR},
    };
    const char *p = strstr(meaning, "TM3_FEAT_");
    if (!p) return 0;
    for (size_t i = 0; i < sizeof feats / sizeof feats[0]; i++) {
        size_t n = strlen(feats[i].name);
        if (!strncmp(p, feats[i].name, n) && (p[n] == '`' || p[n] == ' ' || p[n] == ';' || p[n] == ')'))
            return feats[i].bit;
    }
    TM3_FAIL("docs/protocol.md §3: unknown feature in '%s'", meaning);
}

/* Read §3's register table rows, ranges expanded (CHIP_PARAM0…7: one row each). */
static int read_doc_rows(struct doc_row *rows, int max)
{
    const char *path = tm3test_repo_path("docs/protocol.md");
    FILE *f = fopen(path, "r");
    if (!f) TM3_FAIL("%s: %s", path, strerror(errno));
    char line[2048];
    int in3 = 0, n = 0;
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, "## ", 3)) in3 = !strncmp(line, "## 3.", 5);
        if (!in3 || strncmp(line, "| 0x", 4)) continue;
        char *c[8];
        if (split_cells(line, c, 8) < 6) TM3_FAIL("§3 row with fewer than 6 cells: %s", line);
        uint32_t first, last;
        int per_chip;
        parse_offset(c[0], &first, &last, &per_chip);
        /* the name: NAME, or PREFIX<a>…<b> for a range of offsets */
        char prefix[28];
        unsigned a = 0, b = 0;
        const char *dots = strstr(c[1], ELLIPSIS);
        if (dots) {
            const char *digits = dots;
            while (digits > c[1] && digits[-1] >= '0' && digits[-1] <= '9') digits--;
            snprintf(prefix, sizeof prefix, "%.*s", (int)(digits - c[1]), c[1]);
            a = (unsigned)strtoul(digits, NULL, 10);
            b = (unsigned)strtoul(dots + 3, NULL, 10);
            if (b <= a || last <= first || (last - first) % (b - a)) TM3_FAIL("§3: bad range row %s | %s", c[0], c[1]);
        } else if (last != first) {
            TM3_FAIL("§3: offset range %s with a single name %s", c[0], c[1]);
        }
        uint64_t reset = TM3_RESET_VARIES;
        if (strcmp(c[4], "the pid")) {
            char *end;
            errno = 0;
            reset = strtoull(c[4], &end, 0);
            if (end == c[4] || *end || errno) TM3_FAIL("§3: bad reset '%s' of %s", c[4], c[1]);
        }
        uint32_t step = dots ? (last - first) / (b - a) : 0;
        for (unsigned i = a; i <= b; i++) {
            if (n >= max) TM3_FAIL("§3: more rows than the table has entries");
            struct doc_row *r = &rows[n++];
            r->off = first + (i - a) * step - (per_chip ? TM3_REG_CHIP_BASE : 0);
            r->per_chip = per_chip;
            if (dots) snprintf(r->name, sizeof r->name, "%s%u", prefix, i);
            else snprintf(r->name, sizeof r->name, "%s", c[1]);
            r->width = (uint32_t)strtoul(c[2], NULL, 10);
            snprintf(r->access, sizeof r->access, "%s", c[3]);
            r->reset = reset;
            r->feature = named_feature(c[5]);
        }
    }
    fclose(f);
    return n;
}

/* The doc's name of a row: the per-chip first block's carry CHIP_ (CHIP_ROLE), the
 * second block's (the run counters) are bare (SYNC_STEPS), as §3 writes them. */
static void doc_name(const struct tm3_reg_info *r, char *buf, size_t len)
{
    if (r->per_chip && r->offset < TM3_CHIP_RUN_BLOCK) snprintf(buf, len, "CHIP_%s", r->name);
    else snprintf(buf, len, "%s", r->name);
}

/* Row for row, in order, §3's table is the X-macro table; a row that names a feature
 * names the row's own, and each optional group's first row names it. */
TM3_TEST(regs_doc_table_matches)
{
    struct doc_row rows[TM3_RI_COUNT + 8];
    int n = read_doc_rows(rows, (int)(sizeof rows / sizeof rows[0]));
    uint32_t prev_feature = 0;
    for (unsigned k = 0; k < TM3_RI_COUNT; k++) {
        const struct tm3_reg_info *t = tm3_reg_info(k);
        char name[40];
        doc_name(t, name, sizeof name);
        if ((int)k >= n) TM3_FAIL("docs/protocol.md §3 ends before %s (0x%03x)", name, t->offset);
        const struct doc_row *d = &rows[k];
        if (strcmp(d->name, name) || d->off != t->offset || d->per_chip != (int)t->per_chip)
            TM3_FAIL("docs/protocol.md §3 row %u is %s at 0x%03x%s, the table's %s at 0x%03x%s", k, d->name, d->off,
                     d->per_chip ? " (per chip)" : "", name, t->offset, t->per_chip ? " (per chip)" : "");
        if (d->width != t->width) TM3_FAIL("§3 %s: width %u, the table's %u", name, d->width, t->width);
        if (strcmp(d->access, acc_name(t->access)))
            TM3_FAIL("§3 %s: access %s, the table's %s", name, d->access, acc_name(t->access));
        if (d->reset != t->reset)
            TM3_FAIL("§3 %s: reset 0x%" PRIx64 ", the table's 0x%" PRIx64, name, d->reset, t->reset);
        if (d->feature && d->feature != t->feature)
            TM3_FAIL("§3 %s names feature 0x%x, the table's is 0x%x", name, d->feature, t->feature);
        if (t->feature && t->feature != prev_feature && !d->feature)
            TM3_FAIL("§3 %s starts an optional group (feature 0x%x) but does not name it", name, t->feature);
        prev_feature = t->feature;
    }
    if (n != (int)TM3_RI_COUNT) TM3_FAIL("docs/protocol.md §3 has %d rows (ranges expanded), the table %u", n, TM3_RI_COUNT);
}

/* ---- tm3-conformance --list-registers ---------------------------------------------- */

/* Every register the suite lists is the table's entry at that offset, with the same
 * name, width, access, reset and feature, and it lists every entry once. */
TM3_TEST(regs_conformance_list_matches)
{
    char cmd[PATH_MAX + 64];
    snprintf(cmd, sizeof cmd, "%s/tm3-conformance --list-registers", tm3test_bindir());
    FILE *p = popen(cmd, "r");
    if (!p) TM3_FAIL("%s: %s", cmd, strerror(errno));
    char line[256];
    int seen[TM3_REG_ENTRIES] = {0}, lines = 0;
    while (fgets(line, sizeof line, p)) {
        char name[40], acc[8], reset[24];
        unsigned off, width, feature;
        if (sscanf(line, "%39s %x %u %7s %23s %x", name, &off, &width, acc, reset, &feature) != 6)
            TM3_FAIL("tm3-conformance --list-registers: bad line '%s'", line);
        lines++;
        uint32_t chip;
        int k = tm3_reg_find(off, &chip);
        if (k < 0) TM3_FAIL("the suite lists %s at 0x%03x: no register there in the table", name, off);
        const struct tm3_reg_info *t = tm3_reg_info((unsigned)k);
        char tname[40];
        tm3_reg_name((unsigned)k, chip, tname, sizeof tname);
        if (tm3_reg_offset((unsigned)k, chip) != off) TM3_FAIL("the suite's %s at 0x%03x is inside %s", name, off, tname);
        if (strcmp(name, tname)) TM3_FAIL("0x%03x: the suite says %s, the table %s", off, name, tname);
        if (width != t->width) TM3_FAIL("%s: the suite's width %u, the table's %u", name, width, t->width);
        if (strcmp(acc, acc_name(t->access))) TM3_FAIL("%s: the suite's access %s, the table's %s", name, acc, acc_name(t->access));
        uint64_t r = !strcmp(reset, "pid") ? TM3_RESET_VARIES : strtoull(reset, NULL, 0);
        if (r != t->reset) TM3_FAIL("%s: the suite's reset %s, the table's 0x%" PRIx64, name, reset, t->reset);
        if (feature != t->feature) TM3_FAIL("%s: the suite's feature 0x%x, the table's 0x%x", name, feature, t->feature);
        for (unsigned e = 0; e < TM3_REG_ENTRIES; e++) {
            uint32_t ec, eo;
            tm3_reg_entry(e, &ec, &eo);
            if (eo == off) {
                if (seen[e]++) TM3_FAIL("the suite lists %s twice", name);
                break;
            }
        }
    }
    int rc = pclose(p);
    if (rc != 0) TM3_FAIL("%s: exit status %d", cmd, rc);
    for (unsigned e = 0; e < TM3_REG_ENTRIES; e++) {
        uint32_t chip, off;
        int k = tm3_reg_entry(e, &chip, &off);
        char tname[40];
        tm3_reg_name((unsigned)k, chip, tname, sizeof tname);
        if (!seen[e]) TM3_FAIL("the suite does not list %s (0x%03x)", tname, off);
    }
    CHECK_EQ_I64(lines, TM3_REG_ENTRIES);
}

/* ---- the fuzz harness's reference map ------------------------------------------------ */

/* At every offset the harness's independent map and the table agree on whether a
 * register is there, its width and its access. */
TM3_TEST(regs_fuzz_reference_matches)
{
    static const uint32_t ref_to_acc[] = {[REF_NONE] = TM3_ACC_NONE, [REF_RO] = TM3_ACC_RO, [REF_RW] = TM3_ACC_RW,
                                          [REF_W1C] = TM3_ACC_W1C, [REF_WO] = TM3_ACC_WO};
    int compared = 0;
    for (uint32_t off = 0; off < SCAN_END; off++) {
        uint32_t rw, chip;
        int ra = ref_lookup(off, &rw);
        int k = tm3_reg_find(off, &chip);
        uint32_t ta = k < 0 ? TM3_ACC_NONE : tm3_reg_info((unsigned)k)->access;
        uint32_t tw = k < 0 ? 0 : tm3_reg_info((unsigned)k)->width;
        if (ref_to_acc[ra] != ta || rw != tw)
            TM3_FAIL("0x%03x: the fuzz reference says %s width %u, the table %s width %u", off, acc_name(ref_to_acc[ra]),
                     rw, acc_name(ta), tw);
        compared += k >= 0;
    }
    CHECK_EQ_I64(compared, TM3_REG_ENTRIES);
}

/* ---- tests/fuzz/seeds.py ------------------------------------------------------------- */

/* The register list the fuzz seeds read (seeds.py --list-registers) has every board
 * register and every one of chip 1's with the table's width; anything else it reads
 * is a hole (no register), read on purpose. */
TM3_TEST(regs_fuzz_seeds_match)
{
    if (system("command -v python3 > /dev/null 2>&1") != 0) {
        printf("SKIP: python3 not installed\n");
        return;
    }
    char cmd[PATH_MAX + 64];
    snprintf(cmd, sizeof cmd, "python3 %s --list-registers", tm3test_repo_path("tests/fuzz/seeds.py"));
    FILE *p = popen(cmd, "r");
    if (!p) TM3_FAIL("%s: %s", cmd, strerror(errno));
    char line[128];
    int covered[TM3_RI_COUNT] = {0};
    while (fgets(line, sizeof line, p)) {
        unsigned off, width;
        if (sscanf(line, "%x %u", &off, &width) != 2) TM3_FAIL("seeds.py --list-registers: bad line '%s'", line);
        uint32_t chip;
        int k = tm3_reg_find(off, &chip);
        if (k < 0) continue; /* a hole */
        const struct tm3_reg_info *t = tm3_reg_info((unsigned)k);
        if (tm3_reg_offset((unsigned)k, chip) != off || width != t->width)
            TM3_FAIL("seeds.py reads 0x%03x width %u: the table has %s there, width %u", off, width, t->name, t->width);
        if (!t->per_chip || chip == 1) covered[k] = 1;
    }
    int rc = pclose(p);
    if (rc != 0) TM3_FAIL("%s: exit status %d", cmd, rc);
    for (unsigned k = 0; k < TM3_RI_COUNT; k++)
        if (!covered[k]) TM3_FAIL("seeds.py's register list misses %s%s", tm3_reg_info(k)->per_chip ? "CHIP1_" : "",
                                  tm3_reg_info(k)->name);
}
