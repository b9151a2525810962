/*
 * scene_compile.h - the host scene compiler: a float mesh (scenes/mesh.h) in,
 * the SRAM image of FPGA 0 (protocol/tm3_scene.h, paper §4.1) out.  It maps the
 * scene's bounding box into the 28-bit world space with one uniform scale,
 * rounds every vertex to the world grid, stores each triangle as a 28-bit
 * origin vertex plus two 16-bit offsets at the finest of the four granularities
 * that holds them, and refuses - saying by how much and what to change - a
 * scene that does not fit the SRAM or a triangle the format cannot hold.
 */
#ifndef SCENE_COMPILE_H
#define SCENE_COMPILE_H

#include <stddef.h>
#include <stdint.h>

#include "mesh.h"
#include "tm3_scene.h"

/* The largest edge component one triangle can hold: 32767 units of 4096. */
#define SCENE_MAX_EDGE ((double)TM3_OFFSET_MAX * (double)(1u << (TM3_SCALE_LOG2_STEP * (TM3_NUM_SCALES - 1))))
/* World coordinate the scene's bounding-box centre maps to. */
#define SCENE_WORLD_CENTER ((double)(1u << (TM3_WORLD_BITS - 1)))
/* Largest fill that keeps the scene inside the world cube. */
#define SCENE_FILL_MAX ((double)TM3_WORLD_MAX / SCENE_MAX_EDGE)

enum scene_status {
    SCENE_OK = 0,
    SCENE_E_ARG,      /* bad options or mesh (see message) */
    SCENE_E_EMPTY,    /* no triangles, or a bounding box of zero size */
    SCENE_E_TOO_BIG,  /* more triangle records than the SRAM holds */
    SCENE_E_TRIANGLE, /* a triangle the offsets cannot represent at any scale */
    SCENE_E_NOMEM,
};

struct scene_opts {
    /* Longest bounding-box side, in world units, as a multiple of SCENE_MAX_EDGE.
     * 1.0 (default): any triangle of the scene fits, and the scene occupies the
     * middle half of the world cube, leaving room for eye points around it.
     * Up to SCENE_FILL_MAX (~2.0) for finer quantisation; then long triangles
     * may be refused. */
    double fill;
    size_t max_bytes; /* SRAM bytes available, default TM3_SRAM_BYTES */
    /* Crack-free compile (the default, 1; docs/datapath.md §5): every vertex is
     * snapped to the grid of the coarsest scale any triangle using it needs, so it
     * decodes to the same world point in every triangle.  0 (`--rounding
     * per-triangle`): each triangle rounds its offsets on its own, as the paper's
     * format allows, and shared vertices may decode apart (cracks). */
    int watertight;
};

/* world = SCENE_WORLD_CENTER + (scene - center) * scale, per axis. */
struct scene_world {
    double scale;     /* world units per scene unit */
    double center[3]; /* scene-space centre of the bounding box */
};

struct scene_stats {
    uint32_t triangles;
    uint32_t degenerate;           /* zero area after quantisation (never hit) */
    uint64_t sram_bytes;           /* header + records, bytes per chip */
    double max_quant_error;        /* largest vertex displacement, world units */
    double mean_quant_error;       /* mean over all 3 * triangles vertices */
    uint32_t scale_hist[TM3_NUM_SCALES]; /* triangles per scale code (x1 x16 x256 x4096) */
    /* With opts.watertight: distinct grid points moved by the snapping, and triangles
     * that no longer fit once snapped (they keep the per-triangle rounding, so their
     * edges may still crack).  0 without. */
    uint32_t snapped_vertices;
    uint32_t unsnapped_triangles;
    /* Distinct grid points that decode to more than one world point (some triangle
     * using them rounds them elsewhere): where cracks can open.  Counted always. */
    uint32_t split_vertices;
};

struct scene_image {
    uint8_t *sram;   /* stats.sram_bytes bytes: load at SRAM address 0 */
    size_t len;
    /* Host side, not in SRAM: per triangle record, the corner (0..2) of its mesh
     * face that is the record's origin; the record's vertices are the face's
     * corners c, c+1, c+2 (mod 3).  NULL when not known. */
    uint8_t *origin_corner;
    struct scene_world world;
    struct scene_stats stats;
};

/* The default compile options: fill 1.0, the whole SRAM (max_bytes), nothing else set. */
struct scene_opts scene_opts_default(void);
/* Compile m into img (free with scene_image_free).  Triangle id i = mesh triangle i. */
int scene_compile(const struct mesh *m, const struct scene_opts *opts, struct scene_image *img,
                  char *err, size_t errlen);
/* Free what scene_compile allocated in img, and zero it. */
void scene_image_free(struct scene_image *img);
/* The board's barycentrics (ur, vr) of a hit on a record whose origin is mesh
 * corner `corner` (scene_image.origin_corner) in the face's vertex order as
 * loaded: hit = (1 - u - v) v0 + u v1 + v v2. */
void scene_uv_to_face(unsigned corner, double ur, double vr, double *u, double *v);
/* A SCENE_* status of scene_compile in words ("ok", "scene too big", ...; "unknown" for others). */
const char *scene_status_name(int status);

/* The largest fill <= `fill` that keeps the n scene-space points (eye points)
 * inside the world cube with 1/64 of its half-size to spare: a camera far from a
 * small scene costs the scene quantisation steps.  `fill` when n == 0 or the mesh
 * has no extent. */
double scene_fill_to_include(const struct mesh *m, const double (*pts)[3], unsigned n, double fill);
/* A scene-space point in world units (unrounded). */
void scene_to_world(const struct scene_world *w, const double p[3], double out[3]);
/* A scene-space point on the world grid; -1 if it falls outside the world cube. */
int scene_point_to_fixed(const struct scene_world *w, const double p[3], uint32_t out[3]);
/* A ray (scene space) in the fixed format: origin rounded to the grid, direction
 * scaled so its largest component is +-32767.  -1 if the origin is outside the
 * world or the direction is zero or not finite. */
int scene_ray_to_fixed(const struct scene_world *w, const double o[3], const double d[3], uint32_t id,
                       struct tm3_ray *out);

#endif /* SCENE_COMPILE_H */
