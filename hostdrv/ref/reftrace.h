/*
 * reftrace.h - the independent double-precision reference tracer: a bounding
 * volume hierarchy over a float mesh, built and traversed in double, that returns
 * for every ray exactly the triangle brute force over all triangles with
 * isect_ref_double would return (same triangle test, same tie rule), fast enough
 * to trace whole paper scenes (51,200 triangles at 512x512) so every render can
 * report mismatch_vs_reference.  Also the pixel-centre eye ray of a render_view,
 * built exactly as render_reference_double builds it.  docs/reference.md states
 * the hit and tie rules, the conservative box test and measured speed.
 */
#ifndef REFTRACE_H
#define REFTRACE_H

#include <stddef.h>
#include <stdint.h>

#include "mesh.h"
#include "render.h"

#define REFTRACE_MISS UINT32_MAX
/* Rays in a reftrace_ring. */
#define REFTRACE_RING_RAYS 8

/* Status codes (0 = success); messages go to the caller's err buffer. */
enum reftrace_status {
    REFTRACE_OK = 0,
    REFTRACE_E_ARG,   /* NULL argument, empty mesh, bad view */
    REFTRACE_E_VALUE, /* a vertex is NaN or infinite, or an index is out of range */
    REFTRACE_E_NOMEM,
};

struct reftrace; /* a BVH over a float mesh, in double (opaque, immutable after build) */

/* Build the hierarchy over m (copied: m may be freed afterwards).  Refuses an
 * empty mesh, non-finite vertices and out-of-range indices with a message. */
int reftrace_build(const struct mesh *m, struct reftrace **out, char *err, size_t errlen);
void reftrace_free(struct reftrace *r);
/* Triangles and BVH nodes in r (for docs and tests). */
uint32_t reftrace_triangles(const struct reftrace *r);
uint32_t reftrace_nodes(const struct reftrace *r);
/* Ill-conditioned triangles kept outside the hierarchy and tested for every ray. */
uint32_t reftrace_always_tested(const struct reftrace *r);

/* Nearest hit along o + t d (t > 0) by isect_ref_double's rule (two-sided,
 * inclusive edges, no epsilon); among hits of equal t the lowest triangle id wins.
 * Returns the triangle id or REFTRACE_MISS; *t, *u, *v (each optional) get the
 * hit's values (t in units of |d|), or INFINITY, 0, 0 on a miss. */
uint32_t reftrace_ray(const struct reftrace *r, const double o[3], const double d[3], double *t, double *u,
                      double *v);

/* The eye ray through the centre of pixel (x, y) of view, bit for bit the ray
 * render_reference_double uses (o = eye, d = unnormalised).  0, or -1 when the
 * camera has no basis (eye == look_at, or up parallel to the view direction). */
int reftrace_view_ray(const struct render_view *view, uint32_t x, uint32_t y, double o[3], double d[3]);

/* Trace every pixel of view: ids gets width*height triangle ids, row-major
 * (REFTRACE_MISS for a miss); t_out (NULL or width*height) the distances.
 * 0, or a REFTRACE_E_* with a message for a bad view. */
int reftrace_view(const struct reftrace *r, const struct render_view *view, uint32_t *ids, char *err,
                  size_t errlen);
int reftrace_view_t(const struct reftrace *r, const struct render_view *view, uint32_t *ids, double *t_out,
                    char *err, size_t errlen);

/* mismatch_vs_reference: the fraction of the n pixels whose board result (a
 * miss when hit == 0, else tri_id) differs from the reference id; 0 when n == 0. */
double reftrace_mismatch(const uint32_t *ref_ids, const struct tm3_hit *hits, size_t n);

/* The pixels where the board and a reference disagree, split by what the
 * disagreement is (issues 14 and 25; docs/render.md "Error figures"): at an
 * outline one side hits and the other misses (silhouette); inside a surface the
 * reference hits all around, a board miss is a hole and a farther board hit is
 * see-through (a ray through a crack); a tie is another triangle at the same eye
 * distance within the formats' resolution (two triangles meeting at an edge, not
 * an error); a real error is another triangle at another depth. */
struct reftrace_split {
    uint64_t mismatched;          /* all pixels whose ids differ = the seven below */
    uint64_t board_only;          /* silhouette: the board hits, the reference misses, at an outline */
    uint64_t reference_only;      /* silhouette: the reference hits, the board misses, at an outline */
    uint64_t hole;                /* the board misses inside a surface the reference hits */
    uint64_t reference_hole;      /* the reference misses inside a surface (its own hole) */
    uint64_t tie;                 /* |board - reference| <= tol_abs + tol_rel * reference */
    uint64_t see_through;         /* the board's hit is behind a surface the reference hits all around */
    uint64_t real;                /* farther apart than a tie, and not see-through */
    uint64_t reference_nearer;    /* of real: the reference's hit is the nearer one */
};
/* What reftrace_split_classes reads per pixel (n of each); ring and rule_loss may
 * be NULL (no pixel is inside a surface, no board hit is the traversal's). */
struct reftrace_split_in {
    const uint32_t *board_ids, *ref_ids; /* REFTRACE_MISS for a miss */
    const double *board_dist, *ref_dist; /* eye distances */
    /* reftrace_ring: the farthest eye distance of the reference's rays around
     * the pixel, INFINITY when one of them misses (the pixel is at an outline) */
    const double *ring;
    /* 1 where the board's own arithmetic over every record finds a hit nearer than
     * the board's: the hierarchy's traversal rule, not a crack, lost the nearer one */
    const uint8_t *rule_loss;
    /* NULL, or 0 where the reference along the board's own ray finds nothing nearer
     * than the board: then the board's ray passed no crack (another ray, the
     * pixel centre's, may hit elsewhere), so no hole or see-through */
    const uint8_t *own_ray_nearer;
    size_t n;
    double tol_abs, tol_rel;
};
void reftrace_split_classes(const struct reftrace_split_in *in, struct reftrace_split *out);
/* The same without rings (no holes or see-through pixels): ids (REFTRACE_MISS for
 * a miss) and eye distances of the board and the reference. */
void reftrace_split(const uint32_t *board_ids, const double *board_dist, const uint32_t *ref_ids,
                    const double *ref_dist, size_t n, double tol_abs, double tol_rel, struct reftrace_split *out);
/* REFTRACE_RING_RAYS rays from o around direction d, each `angle` radians off it
 * (evenly around): the farthest eye distance of their nearest hits, or INFINITY
 * when one misses (an outline passes within that angle of the ray). */
double reftrace_ring(const struct reftrace *r, const double o[3], const double d[3], double angle);

const char *reftrace_status_name(int status);

#endif /* REFTRACE_H */
