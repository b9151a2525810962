/*
 * render_hier.h - plugs the bounding hierarchy unit (FPGA 1, paper §2.2, §4.3)
 * into a render: render_hier_attach fills render_opts' target hooks so that the
 * jig's ray groups go to the hierarchy unit, which walks the node table and sends
 * its box and leaf requests to the intersection unit (FPGA 0).  The caller renders
 * hier_image.geometry (triangles in leaf order, then box quads) and builds its
 * shading table in record order (hier_image.tri_order).  The hooks load the node
 * table into FPGA 1's SRAM, program the unit, and after each tile sum its counter
 * block into render_result (node_tests, triangle_tests) and into render_hier's own
 * totals (the rest of the TM3_HS_* block).  Both render_result counts are ray
 * tests: node_tests = boxes tested x 3 ray slots, triangle_tests = triangle
 * records tested x 3 ray slots (as the isect unit counts TM3_IS_TESTS).
 */
#ifndef RENDER_HIER_H
#define RENDER_HIER_H

#include <stdint.h>

#include "hier_build.h"
#include "render.h"
#include "tm3_hier.h"

/* Where the hierarchy unit writes its counter block: the last 128 bytes of its SRAM. */
#define RENDER_HIER_STATS_ADDR (TM3_SRAM_BYTES - 128u)

struct render_hier {
    const struct hier_image *h;
    uint32_t traversal;           /* TM3_TRAVERSAL_PAPER or TM3_TRAVERSAL_EXACT */
    uint32_t controllers;         /* 1..6 (the prototype has 2) */
    uint64_t stats[TM3_HS_COUNT]; /* TM3_HS_* summed over tiles (FIRST/LAST_CYCLE: of the last tile) */
    uint64_t isect_idle_cycles;   /* TM3_IS_IDLE_CYCLES summed over tiles: datapath bubbles */
};

/* Set rh up and point o's target_chip / setup_target / after_tile / target_ctx at
 * it.  rh must outlive the render.  0, or -1 with a message in err (bad traversal
 * or controller count, a node table that does not fit). */
int render_hier_attach(struct render_hier *rh, const struct hier_image *h, uint32_t traversal,
                       uint32_t controllers, struct render_opts *o, char *err, size_t errlen);

#endif
