/*
 * render_hier.c - the render hooks of the bounding hierarchy unit (render_hier.h):
 * load FPGA 1's node table, program the unit (paper §4.3) once before the first
 * tile, and after each tile sum its counter block.
 */
#include "render_hier.h"

#include <stdio.h>
#include <string.h>

#include "isect.h"

_Static_assert(TM3_HS_COUNT * 8 <= TM3_SRAM_BYTES - RENDER_HIER_STATS_ADDR, "the counter block fits");

/* setup_target: node table into chip 1, then program it. */
static int hier_setup(void *ctx, tm3drv *d, char *err, size_t errlen)
{
    struct render_hier *rh = ctx;
    if (tm3drv_dma_write(d, RENDER_CHIP_HIERARCHY, 0, rh->h->nodes, rh->h->nodes_len) != 0) goto drv_fail;
    uint32_t p[TM3_NUM_PARAMS] = {0};
    p[TM3_HIER_P_TRAVERSAL] = rh->traversal;
    p[TM3_HIER_P_CONTROLLERS] = rh->controllers;
    p[TM3_HIER_P_ISECT] = RENDER_CHIP_ISECT;
    p[TM3_HIER_P_STATS] = RENDER_HIER_STATS_ADDR;
    if (tm3drv_program(d, RENDER_CHIP_HIERARCHY, TM3_ROLE_HIERARCHY, p) != 0) goto drv_fail;
    memset(rh->stats, 0, sizeof rh->stats);
    rh->isect_idle_cycles = 0;
    return 0;
drv_fail:
    snprintf(err, errlen, "hierarchy unit: %s", tm3drv_errmsg(d));
    return -1;
}

/* A unit's counter block of n words at addr in chip's SRAM into w; 0, or -1 with err. */
static int read_counters(tm3drv *d, uint32_t chip, uint32_t addr, uint64_t *w, unsigned n, const char *unit,
                         char *err, size_t errlen)
{
    uint8_t b[64 * 8];
    if (n > 64 || tm3drv_dma_read(d, chip, addr, b, 8 * (size_t)n) != 0) {
        snprintf(err, errlen, "%s counters: %s", unit, n > 64 ? "too many words" : tm3drv_errmsg(d));
        return -1;
    }
    tm3_words_load(b, w, n);
    return 0;
}

/* after_tile: the unit's counters of this tile into the totals. */
static int hier_after_tile(void *ctx, tm3drv *d, struct render_result *out, char *err, size_t errlen)
{
    struct render_hier *rh = ctx;
    uint64_t w[TM3_HS_COUNT];
    if (read_counters(d, RENDER_CHIP_HIERARCHY, RENDER_HIER_STATS_ADDR, w, TM3_HS_COUNT, "hierarchy unit", err,
                      errlen) != 0)
        return -1;
    for (unsigned i = 0; i < TM3_HS_COUNT; i++)
        rh->stats[i] = (i == TM3_HS_FIRST_CYCLE || i == TM3_HS_LAST_CYCLE) ? w[i] : rh->stats[i] + w[i];
    /* The isect unit's bubbles; it has no counter block when the geometry fills its SRAM. */
    if (rh->h->geometry.len <= RENDER_ISECT_STATS_ADDR) {
        uint64_t iw[TM3_IS_COUNT];
        if (read_counters(d, RENDER_CHIP_ISECT, RENDER_ISECT_STATS_ADDR, iw, TM3_IS_COUNT, "intersection unit", err,
                          errlen) != 0)
            return -1;
        if (iw[TM3_IS_IDLE_CYCLES] != UINT64_MAX) rh->isect_idle_cycles += iw[TM3_IS_IDLE_CYCLES];
    }
    out->have_node_tests = out->have_triangle_tests = 1;
    out->node_tests = rh->stats[TM3_HS_NODE_TESTS] * ISECT_RAYS_PER_TRI;
    out->triangle_tests = rh->stats[TM3_HS_TRI_TESTS] * ISECT_RAYS_PER_TRI;
    return 0;
}

int render_hier_attach(struct render_hier *rh, const struct hier_image *h, uint32_t traversal,
                       uint32_t controllers, struct render_opts *o, char *err, size_t errlen)
{
    memset(rh, 0, sizeof *rh);
    if (!h || !h->nodes || h->nodes_len == 0) {
        snprintf(err, errlen, "no hierarchy to render with");
        return -1;
    }
    if (traversal > TM3_TRAVERSAL_EXACT) {
        snprintf(err, errlen, "traversal rule %u is neither paper (0) nor exact (1)", traversal);
        return -1;
    }
    if (controllers < 1 || controllers > 6) {
        snprintf(err, errlen, "the hierarchy unit has 1 to 6 controllers (the prototype 2), not %u", controllers);
        return -1;
    }
    if (h->nodes_len > RENDER_HIER_STATS_ADDR) {
        snprintf(err, errlen, "the node table (%zu bytes) leaves no room for the counter block in FPGA 1's SRAM "
                 "(at most %u bytes)", h->nodes_len, RENDER_HIER_STATS_ADDR);
        return -1;
    }
    rh->h = h;
    rh->traversal = traversal;
    rh->controllers = controllers;
    /* One ray group more in flight than controllers, so a controller that answers
     * finds the next group waiting instead of idling for the jig's round trip
     * (measured: 1.4-2.6% fewer cycles on sphere and tm3-model than credits = 2). */
    if (o->credits < controllers + 1) o->credits = controllers + 1 <= 8 ? controllers + 1 : 8;
    o->target_chip = RENDER_CHIP_HIERARCHY;
    o->setup_target = hier_setup;
    o->after_tile = hier_after_tile;
    o->target_ctx = rh;
    return 0;
}
