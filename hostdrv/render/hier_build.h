/*
 * hier_build.h - the host-side builder of the bounding hierarchy (paper §2.2,
 * §4.3): a float mesh in, the two SRAM images out - FPGA 0's geometry (triangle
 * records in leaf order, then six quad records per bounding box) and FPGA 1's
 * node table (protocol/tm3_hier.h).  Boxes are computed on the exact integer
 * vertices of the compiled records, so they are conservative as the datapath
 * sees the triangles; their quads face outward (e1 x e2 points out of the box).
 * Also the host's software traversal reference (hier_trace_ref): the hierarchy
 * unit's nearest-first traversal of one ray group, paper rule or exact rule,
 * built on isect_fast_test (bit-exact with isect_fixed_ref) - what the chip model
 * is checked against.  Strategy,
 * rules and measured numbers: docs/hierarchy.md.
 */
#ifndef HIER_BUILD_H
#define HIER_BUILD_H

#include <stddef.h>
#include <stdint.h>

#include "isect.h"
#include "mesh.h"
#include "scene_compile.h"
#include "tm3_hier.h"
#include "tm3_scene.h"

enum hier_status {
    HIER_OK = 0,
    HIER_E_ARG,      /* bad options (see message) */
    HIER_E_COMPILE,  /* the scene compiler refused the mesh (its message is passed on) */
    HIER_E_TOO_BIG,  /* triangles + box quads exceed FPGA 0's SRAM, or the node table FPGA 1's */
    HIER_E_BOX,      /* a box cannot be represented (outside the world, or too large) */
    HIER_E_NOMEM,
};

enum hier_strategy {
    HIER_MEDIAN = 0, /* object median of centroids on the longest axis, recursive binary splits */
};

#define HIER_LEVELS_AUTO 255u /* hier_opts.levels: the fewest levels (<= 3) that reach leaf_target */

struct hier_opts {
    unsigned max_children; /* 2..8; 0 = 8 */
    unsigned leaf_target;  /* triangles per leaf aimed at; 0 = per scene (hier_default_leaf_target) */
    unsigned levels;       /* bounding levels below the root, 0..3 (0: the root is the only, leaf,
                              node), or HIER_LEVELS_AUTO */
    int strategy;          /* enum hier_strategy */
};

struct hier_stats {
    uint32_t nodes;                          /* including the root */
    uint32_t levels;                         /* bounding levels below the root */
    uint32_t nodes_per_level[TM3_HIER_LEVELS + 1];
    uint32_t leaves;
    uint32_t leaves_per_level[TM3_HIER_LEVELS + 1];
    uint32_t leaf_target;                    /* the value used */
    uint32_t leaf_min, leaf_max;             /* triangles per leaf */
    double leaf_mean;
    uint32_t box_scale_hist[TM3_NUM_SCALES]; /* boxes per granularity code */
    /* Sum over boxes of surface area / the root bounds' surface area: the expected
     * number of box hits of a ray that crosses the scene's bounds (isotropic rays). */
    double box_area_rel;
    /* SAH-style expected records tested per ray crossing the scene bounds, without
     * early termination: sum over inner nodes of P(node) * 6 * nchildren plus sum
     * over leaves of P(leaf) * ntris, P = surface area / root bounds' area (P(root) = 1). */
    double sah_cost;
    /* Looseness of the leaves.  leaf_crossings: sum over leaves of 2 * triangle area
     * / sum of leaf box surface areas - the mean number of triangles an isotropic ray
     * that hits a leaf box crosses inside it (Cauchy: a flat triangle of area A is
     * hit by a fraction 2A / S of the lines that hit a convex box of surface S).
     * volume_ratio: sum of leaf box volumes / sum of the triangles' own bounding box
     * volumes (each extent at least 1 world unit). */
    double leaf_crossings;
    double volume_ratio;
    uint64_t geometry_bytes; /* FPGA 0: header + triangle and quad records */
    uint64_t node_bytes;     /* FPGA 1: header + node table */
    double build_seconds;    /* wall clock of hier_build (not deterministic; not in any image) */
};

struct hier_image {
    struct scene_image geometry; /* FPGA 0 image: header (quad_count set), triangles in leaf
                                    order, then 6 quads per node 1..N-1; load at address 0 */
    uint8_t *nodes;              /* FPGA 1 image: tm3_hier header + node table, address 0 */
    size_t nodes_len;
    uint32_t *tri_order;         /* record r holds mesh triangle tri_order[r] */
    uint32_t tri_count;
    uint32_t node_count;
    struct hier_stats stats;
};

/* The default hierarchy options: the widest nodes, automatic leaf target and levels, median split. */
struct hier_opts hier_opts_default(void);
/* The default leaf target for n triangles: max(HIER_LEAF_MIN, ceil(n / 8^3)). */
#define HIER_LEAF_MIN 8u
/* That default for ntris triangles. */
unsigned hier_default_leaf_target(uint32_t ntris);
/* Compile m (copts, NULL = defaults) and build its hierarchy (hopts, NULL = defaults)
 * into out (free with hier_image_free; zeroed on failure).  0 or a HIER_E_* code with
 * a message in err. */
int hier_build(const struct mesh *m, const struct scene_opts *copts, const struct hier_opts *hopts,
               struct hier_image *out, char *err, size_t errlen);
/* Free what hier_build allocated in h, and zero it. */
void hier_image_free(struct hier_image *h);
/* A HIER_E_* status in words ("ok", "scene too big", ...; "unknown" for others). */
const char *hier_status_name(int status);

/* Decoded view of a built image, for tests and tools: node i's record, box bounds. */
int hier_node_get(const struct hier_image *h, uint32_t i, struct tm3_node *n);
/* World-space bounds [lo, hi] of node j's box (j >= 1), decoded from its six quads;
 * 0, or -1 when the quads are not an axis-aligned box. */
int hier_box_get(const struct hier_image *h, uint32_t j, int64_t lo[3], int64_t hi[3]);

/* ---- software traversal reference (docs/hierarchy.md, "Traversal rules") ---- */
struct hier_trace_counts {
    uint64_t requests;   /* requests to the intersection unit (one per node expanded) */
    uint64_t node_tests; /* child boxes tested (one per child per request) */
    uint64_t leaf_tests; /* leaves whose triangles were tested */
    uint64_t tri_tests;  /* triangle records sent (each against the 3 ray slots) */
    uint64_t pops;       /* queue entries removed (expanded or skipped) */
};

/* Node j's box (j >= 1) against one ray, as hier_trace_ref tests it: 1 hit, with
 * *entry the entry distance (below; Q15.16 like a hit's t), 0 miss, -1 not a box. */
int hier_box_entry(const struct hier_image *h, uint32_t j, const struct tm3_ray *ray, uint32_t *entry);

/* Trace nrays (1..3) rays as one group through h, exact = 0 paper rule, 1 exact rule.
 * out[i] is ray i's nearest hit (record index as tri_id); slots >= nrays get misses.
 * counts (may be NULL) are added to.  0, or -1 when the image is malformed.
 * A ray's entry distance into a box is the smallest t among the box's quads it
 * enters through (runs against the outward normal e1 x e2 of: the datapath's det
 * > 0), or 0 when it hits only quads it leaves through (it starts inside).  Exact
 * rule: the same hit and t as brute force over all records (a tie in t may pick
 * another triangle).  Paper rule: a ray ends in the first leaf it hits a triangle
 * in; it hits exactly when brute force does, never nearer. */
int hier_trace_ref(const struct hier_image *h, const struct tm3_ray rays[3], unsigned nrays, int exact,
                   struct tm3_hit out[3], struct hier_trace_counts *counts);
/* The same with the datapath widths w (isect_widths_divider for a narrower divider). */
int hier_trace_ref_widths(const struct hier_image *h, const struct isect_widths *w, const struct tm3_ray rays[3],
                          unsigned nrays, int exact, struct tm3_hit out[3], struct hier_trace_counts *counts);
/* The same with an intersection method for the leaves' triangles: TM3_METHOD_PAPER
 * as above, TM3_METHOD_WATERTIGHT by the checked reference isect_wt_ref (boxes
 * keep the paper's quad test, as on the chip); -1 for any other method. */
int hier_trace_ref_method(const struct hier_image *h, const struct isect_widths *w, uint32_t method,
                          const struct tm3_ray rays[3], unsigned nrays, int exact, struct tm3_hit out[3],
                          struct hier_trace_counts *counts);

#endif /* HIER_BUILD_H */
