/*
 * isect_wt.h - the second intersection method of FPGA 0 (issue 14): the
 * watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013, the test
 * pbrt-v4 and Embree use) in fixed point, on the paper's number formats and the
 * paper's triangle record (V0 and two edges, unchanged in SRAM).  The record's
 * vertices are rebuilt exactly (V0 + e << 4k), taken relative to the ray origin,
 * permuted so the ray's largest component is z, sheared into ray space in
 * homogeneous form (x Dz - Dx z, no division) and rounded per vertex, so every
 * triangle that shares a vertex sees the same 2-D point; the three edge functions
 * are exact products of those points, so a shared edge has exactly opposite
 * values in its two triangles and no ray passes between them.  The distance is
 * the paper's t = T.N / -D.N (N = e1 x e2, the same integers as the paper path),
 * u and v are edge functions over their sum.  Two-sided, edges inclusive.
 *
 * One checked one-call reference (isect_wt_ref: every register range-checked,
 * a misfit wrapped and flagged in isect_result.ovf like the paper path) and a
 * fast path bit-exact with it (isect_wt_test: plain int64 where docs/datapath.md
 * §9 proves no register can overflow, the reference otherwise), which the chip
 * runs.  docs/datapath.md §9 has the widths, the hit rule and the cost.
 */
#ifndef ISECT_WT_H
#define ISECT_WT_H

#include <stddef.h>
#include <stdint.h>

#include "isect.h"
#include "tm3_render.h"

/* ---- pipeline timing ----------------------------------------------------------
 * Hit stages: 1 vertices and T, 2 relative to O and permuted, N products, 3 shear
 * products, N sums, 4 shear sums rounded, T.N and D.N products, 5 edge products,
 * T.N and D.N sums, 6 edge functions, 7 their sum, 8 sign, 9 hit; then the same
 * divider as the paper path.  Fully pipelined: one test per cycle. */
#define ISECT_WT_HIT_CYCLES 9
#define ISECT_WT_LATENCY (ISECT_WT_HIT_CYCLES + ISECT_DIV_CYCLES) /* 40 */
#define ISECT_WT_MULTIPLIERS 30 /* 12 shear, 6 edge, 6 N, 3 T.N, 3 D.N (paper path: 24) */

/* ---- register widths (signed bits) for the paper's input formats ---------------- */
#define ISECT_WT_VERT_BITS 30   /* V1, V2 = V0 + e << 4k: [-2^27, 2^28 + 2^27) */
#define ISECT_WT_REL_BITS 30    /* A = V - O: |A| < 1.5 * 2^28 */
#define ISECT_WT_TVEC_BITS 29   /* T = O - V0 */
#define ISECT_WT_SPROD_BITS 45  /* a shear product A * D: < 1.5 * 2^43 */
#define ISECT_WT_SHEAR_BITS 46  /* A_x Dz - D_x A_z: < 3 * 2^28 * |Dz| */
#define ISECT_WT_COORD_BITS 31  /* the sheared coordinate rounded by 2^s: |x| <= 3 * 2^28 */
#define ISECT_WT_EPROD_BITS 61  /* an edge product: <= 9 * 2^56 */
#define ISECT_WT_EDGE_BITS 62   /* an edge function: < 18 * 2^56 */
#define ISECT_WT_DET_BITS 63    /* their sum: < 54 * 2^56 < 2^62 (the divider's limit) */
#define ISECT_WT_NPROD_BITS 32  /* a product of two offsets */
#define ISECT_WT_N_BITS 33      /* N = e1 x e2 */
#define ISECT_WT_TNPROD_BITS 61 /* T_i N_i: < 2^59 */
#define ISECT_WT_TN_BITS 62     /* T.N: < 3 * 2^59 */
#define ISECT_WT_DNPROD_BITS 48 /* D_i N_i: <= 2^46 */
#define ISECT_WT_DN_BITS 49     /* D.N: < 3 * 2^46 */

/* The method's name for `--method` and the stats ("paper", "watertight"), NULL
 * for an unknown one. */
const char *isect_method_name(uint32_t method);
/* "paper" or "watertight" into *method; 0, or -1 for any other text. */
int isect_method_parse(const char *text, uint32_t *method);
/* Hit stages of a method (7 paper, 9 watertight), and input-to-result cycles. */
unsigned isect_method_hit_cycles(uint32_t method);
/* Input-to-result cycles of a method with widths w: its hit stages plus the divider. */
unsigned isect_method_latency(uint32_t method, const struct isect_widths *w);
/* 0 if the watertight method runs with widths w (the paper's world, offset,
 * direction and scale-step formats, a 64-bit accumulator; any divider width),
 * else -1 and a message naming the field. */
int isect_wt_widths_check(const struct isect_widths *w, char *err, size_t errlen);

/* The one-call reference: every register checked against the widths above (with
 * w's divider).  A quad record (a bounding-object face) is tested by the paper's
 * rule (isect_fixed_ref).  out->det is the edge functions' sum, un and vn the
 * edge functions of V1 and V2 (u, v = them over det), tn = T.N; det_zero: the
 * sum or D.N is 0.  Overflow flags reuse the paper's ids: ISECT_R_INPUT inputs,
 * _TVEC V, A and T, _P the sheared coordinates, _Q N, _PROD any product, _DET
 * the edge function of V0, the sum and D.N, _U and _V those of V1 and V2, _T T.N,
 * _NEG a negation, _QUOT a saturated quotient. */
void isect_wt_ref(const struct isect_widths *w, const struct isect_tri *tri, const struct isect_ray *ray,
                  struct isect_result *out);

/* ---- fast path, bit-exact with isect_wt_ref (the chip's) -------------------------- */
struct isect_wt {
    struct isect_widths w;
    uint8_t covered;        /* 1: isect_wt_widths_check passes: inputs in range run in plain int64 */
};
struct isect_wt_tri {
    struct isect_tri raw;   /* as given (the reference runs on it when slow) */
    int64_t v[3][3];        /* V0, V1, V2 */
    int64_t n[3];           /* e1 x e2 */
    uint8_t slow;           /* out of range, a quad, or widths not covered */
};
struct isect_wt_ray {
    struct isect_ray raw;
    unsigned kx, ky, kz;    /* permutation: kz the largest |D| component (first of equals) */
    unsigned s;             /* rounding shift: bit length of |Dz| */
    uint8_t slow;
};
/* The watertight fast path for widths w (which records and rays it covers). */
void isect_wt_init(struct isect_wt *f, const struct isect_widths *w);
/* Range-check a record against f's widths and compute its invariants. */
void isect_wt_tri_prepare(const struct isect_wt *f, const struct isect_tri *t, struct isect_wt_tri *p);
/* A ray's axis permutation and rounding shift for the watertight test, range-checked against f. */
void isect_wt_ray_prepare(const struct isect_wt *f, const struct isect_ray *r, struct isect_wt_ray *p);
/* One test; *out is exactly what isect_wt_ref(&f->w, tri, ray, out) gives. */
void isect_wt_test(const struct isect_wt *f, const struct isect_wt_tri *t, const struct isect_wt_ray *r,
                   struct isect_result *out);

#endif /* ISECT_WT_H */
