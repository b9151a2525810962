/*
 * tm3_placement.h - how a board's four chips are placed in processes: the value of
 * `tm3emu --placement` and `tm3 render --placement`, which both the board program
 * and the hosts that start it parse (docs/architecture.md "Placement").
 *
 * "per-chip" (the default, the board's own shape: each FPGA its own process),
 * "one" (all four in one process), or a LIST of each chip's process number,
 * comma-separated: "0,1,1,0" runs chips 0 and 3 in one process and 1 and 2 in
 * another.  Process numbers are renumbered in order of first appearance, so
 * "1,0,0,1" and "0,1,1,0" are the same placement.
 */
#ifndef TM3_PLACEMENT_H
#define TM3_PLACEMENT_H

#include <stdio.h>
#include <string.h>

#include "tm3_proto.h"

#define TM3_PLACEMENT_VALUES "per-chip|one|LIST"

/* Parse `s` into proc[i], chip i's process (0 .. processes - 1, in order of first
 * appearance).  0, or -1 with a message naming the problem in err. */
static inline int tm3_placement_parse(const char *s, unsigned proc[TM3_NUM_CHIPS], char *err, size_t errlen)
{
    unsigned raw[TM3_NUM_CHIPS];
    if (!s) s = "";
    if (!strcmp(s, "per-chip")) {
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) proc[i] = i;
        return 0;
    }
    if (!strcmp(s, "one")) {
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) proc[i] = 0;
        return 0;
    }
    const char *p = s;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (*p < '0' || *p >= '0' + (int)TM3_NUM_CHIPS || (p[1] != ',' && p[1] != 0) || (p[1] == 0) != (i + 1 == TM3_NUM_CHIPS)) {
            snprintf(err, errlen,
                     "placement '%.64s': expected per-chip, one, or %u process numbers 0..%u separated by "
                     "commas, one per chip (e.g. 0,1,1,0)", s, TM3_NUM_CHIPS, TM3_NUM_CHIPS - 1);
            return -1;
        }
        raw[i] = (unsigned)(*p - '0');
        p += 2;
    }
    unsigned map[TM3_NUM_CHIPS], next = 0;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) map[k] = TM3_NUM_CHIPS;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (map[raw[i]] == TM3_NUM_CHIPS) map[raw[i]] = next++;
        proc[i] = map[raw[i]];
    }
    return 0;
}

/* The number of processes of a placement. */
static inline unsigned tm3_placement_procs(const unsigned proc[TM3_NUM_CHIPS])
{
    unsigned n = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        if (proc[i] + 1 > n) n = proc[i] + 1;
    return n;
}

/* The placement a board reports: chips whose processes have the same id (CHIP_INFO's
 * pid) share one.  A dead chip (pid 0) gets a process of its own. */
static inline void tm3_placement_from_pids(const uint32_t pid[TM3_NUM_CHIPS], unsigned proc[TM3_NUM_CHIPS])
{
    unsigned next = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        proc[i] = TM3_NUM_CHIPS;
        for (unsigned k = 0; k < i && pid[i]; k++)
            if (pid[k] == pid[i]) {
                proc[i] = proc[k];
                break;
            }
        if (proc[i] == TM3_NUM_CHIPS) proc[i] = next++;
    }
}

/* Its canonical name: "per-chip", "one", or the renumbered LIST. */
static inline void tm3_placement_name(const unsigned proc[TM3_NUM_CHIPS], char *out, size_t n)
{
    unsigned procs = tm3_placement_procs(proc);
    if (procs == TM3_NUM_CHIPS) snprintf(out, n, "per-chip");
    else if (procs == 1) snprintf(out, n, "one");
    else {
        size_t at = 0;
        for (unsigned i = 0; i < TM3_NUM_CHIPS && at < n; i++) {
            int w = snprintf(out + at, n - at, "%s%u", i ? "," : "", proc[i]);
            if (w < 0) break;
            at += (size_t)w;
        }
    }
}

#endif
