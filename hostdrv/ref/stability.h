/*
 * stability.h - the stability suite of issue 14: small generated meshes built to
 * hit the classic failure cases of ray-triangle intersection (rays aimed at shared
 * edges and vertices, fans of slivers, zero-area triangles and T-junctions,
 * jittered grids whose vertices round apart, closed meshes seen from inside and
 * outside, grazing and near-parallel rays, meshes far from the origin, tiny and
 * huge extents), each traced by brute force with every method on both compiles:
 * the paper's fixed-point Moller-Trumbore (the chip's arithmetic, isect_fast_test,
 * bit-exact with isect_fixed_ref), the watertight test of Woop, Benthin and Wald
 * (2013) in fixed point (the chip's `--method watertight`, isect_wt_test, bit-exact
 * with isect_wt_ref), Moller-Trumbore in double and the watertight test in
 * double, on the vertices as the board
 * decodes them from the per-triangle rounding and from the crack-free compile (the default)
 * (scene_opts.watertight).  Rays are the board's: integer origins, 16-bit
 * directions, the same for every method.  `tm3 stability` prints the tables
 * (docs/results.md, "Stability"); tests/test_stability.c checks the goals.
 */
#ifndef STABILITY_H
#define STABILITY_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

enum stab_method { STAB_FIXED_MT, STAB_FIXED_WT, STAB_DOUBLE_MT, STAB_DOUBLE_WT, STAB_METHODS };
enum stab_compile { STAB_AS_TODAY, STAB_CRACK_FREE, STAB_COMPILES };

/* One method on one compile of one case. */
struct stab_cell {
    uint32_t holes;       /* rays that must hit the surface and hit nothing */
    uint32_t double_hits; /* hitting rays whose nearest depth two or more triangles share */
    uint32_t hits;        /* rays that must hit and did */
    double depth_err_max; /* over those: largest |t - t_true| / t_true, t_true from the float mesh */
    double depth_err_mean;
};

struct stab_case {
    const char *name, *what;
    int continuous;          /* a closed or continuous surface: the goal is 0 holes */
    uint32_t triangles, rays, expected; /* expected: rays that must hit */
    uint32_t truth_holes;    /* of those, missed by Moller-Trumbore in double on the float mesh's
                                own (unquantised) vertices: the reference tracer's method */
    uint32_t split_vertices[STAB_COMPILES]; /* shared vertices decoded to more than one point */
    double max_quant_error[STAB_COMPILES];  /* world units */
    struct stab_cell cell[STAB_COMPILES][STAB_METHODS];
};

#define STAB_MAX_CASES 24

/* Run every case into out[0 .. *n); 0, or -1 with the message in err. */
int stab_run(struct stab_case *out, size_t max, size_t *n, char *err, size_t errlen);
/* The results as Markdown tables. */
void stab_markdown(FILE *f, const struct stab_case *c, size_t n);
const char *stab_method_name(int method);
const char *stab_compile_name(int compile);

#endif /* STABILITY_H */
