/*
 * scene_compile.c - float mesh -> FPGA 0 SRAM image (paper §4.1).
 *
 * World mapping: one uniform scale, chosen so the longest side of the scene's
 * bounding box spans fill * SCENE_MAX_EDGE world units, centred on world
 * coordinate 2^27.  Vertices are rounded to the world grid once, so triangles
 * sharing a vertex share its grid point exactly.  Each triangle is then tried
 * with each of its three vertices as origin (cyclic order, so the winding and
 * the sign of det are kept); the rotation needing the finest scale wins, ties go
 * to the smaller quantisation error, then to the first rotation.  Offsets are
 * rounded to the scale's granularity, half away from zero.
 *
 * Crack-free compile (opts.watertight, the default; not in the paper): a vertex shared by
 * triangles of different origins decodes, in the paper's format, to a point
 * rounded relative to each origin.  Snapping every grid point to the grid of the
 * coarsest scale among the triangles that use it (2^(4K) in world units, absolute)
 * makes every offset an exact multiple of its triangle's granularity, so every
 * copy decodes to the same point; snapping can lengthen an edge into a coarser
 * scale, so it repeats until no scale changes.
 */
#include "scene_compile.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct scene_opts scene_opts_default(void)
{
    struct scene_opts o = {.fill = 1.0, .max_bytes = TM3_SRAM_BYTES, .watertight = 1};
    return o;
}

double scene_fill_to_include(const struct mesh *m, const double (*pts)[3], unsigned n, double fill)
{
    double lo[3], hi[3], c[3], extent = 0, far = 0;
    mesh_bounds(m, lo, hi);
    for (int k = 0; k < 3; k++) {
        c[k] = 0.5 * (lo[k] + hi[k]);
        if (hi[k] - lo[k] > extent) extent = hi[k] - lo[k];
    }
    for (unsigned i = 0; i < n; i++)
        for (int k = 0; k < 3; k++)
            if (fabs(pts[i][k] - c[k]) > far) far = fabs(pts[i][k] - c[k]);
    if (!(extent > 0) || !isfinite(extent) || !(far > 0) || !isfinite(far)) return fill;
    /* world offset of the farthest point = far * fill * SCENE_MAX_EDGE / extent */
    double room = SCENE_WORLD_CENTER * (1.0 - 1.0 / 64.0);
    double most = room * extent / (far * SCENE_MAX_EDGE);
    return most < fill ? most : fill;
}

const char *scene_status_name(int s)
{
    static const char *const names[] = {
        "ok", "bad argument", "empty scene", "scene too big", "triangle not representable", "out of memory",
    };
    return (s >= 0 && (size_t)s < sizeof names / sizeof names[0]) ? names[s] : "unknown";
}

void scene_image_free(struct scene_image *img)
{
    free(img->sram);
    free(img->origin_corner);
    memset(img, 0, sizeof *img);
}

void scene_uv_to_face(unsigned corner, double ur, double vr, double *u, double *v)
{
    /* weights of the record's vertices 0, 1, 2 = face corners c, c+1, c+2 */
    double w[3] = {1.0 - ur - vr, ur, vr};
    *u = w[(4 - corner % 3) % 3]; /* face corner 1 is record vertex (1 - c) mod 3 */
    *v = w[(5 - corner % 3) % 3];
}

void scene_to_world(const struct scene_world *w, const double p[3], double out[3])
{
    for (int k = 0; k < 3; k++) out[k] = SCENE_WORLD_CENTER + (p[k] - w->center[k]) * w->scale;
}

int scene_point_to_fixed(const struct scene_world *w, const double p[3], uint32_t out[3])
{
    double q[3];
    scene_to_world(w, p, q);
    for (int k = 0; k < 3; k++) {
        double r = floor(q[k] + 0.5);
        if (!(r >= 0.0 && r <= (double)TM3_WORLD_MAX)) return -1;
        out[k] = (uint32_t)r;
    }
    return 0;
}

int scene_ray_to_fixed(const struct scene_world *w, const double o[3], const double d[3], uint32_t id,
                       struct tm3_ray *out)
{
    memset(out, 0, sizeof *out);
    if (scene_point_to_fixed(w, o, out->o) != 0) return -1;
    double m = 0;
    for (int k = 0; k < 3; k++) {
        if (!isfinite(d[k])) return -1;
        if (fabs(d[k]) > m) m = fabs(d[k]);
    }
    if (m == 0) return -1;
    for (int k = 0; k < 3; k++) out->d[k] = (int16_t)lround(d[k] / m * TM3_DIR_MAX);
    out->id = id;
    return 0;
}

/* e / 2^sh rounded half away from zero. */
static int64_t round_shift(int64_t e, unsigned sh)
{
    if (sh == 0) return e;
    int64_t half = (int64_t)1 << (sh - 1);
    return e >= 0 ? (e + half) >> sh : -((-e + half) >> sh);
}

/* One candidate encoding of a triangle. */
struct cand {
    struct tm3_tri tri;
    double err[3];  /* displacement of each vertex (origin, V1, V2), world units */
    double err2;    /* sum of squared displacements */
    int64_t span;   /* largest |offset| in world units (for the refusal message) */
    int axis;
    int rot;        /* encode_best: the mesh corner that is the origin */
};

/* Encode triangle with vertices a, b, c (grid points g, exact world points x);
 * returns 0, or -1 when no scale holds the offsets. */
static int encode(const int64_t g[3][3], const double x[3][3], struct cand *c)
{
    memset(c, 0, sizeof *c);
    int64_t e[2][3];
    for (int k = 0; k < 3; k++) {
        e[0][k] = g[1][k] - g[0][k];
        e[1][k] = g[2][k] - g[0][k];
        for (int j = 0; j < 2; j++) {
            int64_t a = e[j][k] < 0 ? -e[j][k] : e[j][k];
            if (a > c->span) { c->span = a; c->axis = k; }
        }
    }
    for (unsigned s = 0; s < TM3_NUM_SCALES; s++) {
        unsigned sh = s * TM3_SCALE_LOG2_STEP;
        int ok = 1;
        int64_t q[2][3];
        for (int j = 0; j < 2; j++)
            for (int k = 0; k < 3; k++) {
                q[j][k] = round_shift(e[j][k], sh);
                if (q[j][k] < TM3_OFFSET_MIN || q[j][k] > TM3_OFFSET_MAX) ok = 0;
            }
        if (!ok) continue;
        c->tri.scale = (uint8_t)s;
        double e0 = 0, e1 = 0, e2 = 0;
        for (int k = 0; k < 3; k++) {
            c->tri.v0[k] = (uint32_t)g[0][k];
            c->tri.e1[k] = (int16_t)q[0][k];
            c->tri.e2[k] = (int16_t)q[1][k];
            double d0 = (double)g[0][k] - x[0][k];
            double d1 = (double)(g[0][k] + q[0][k] * ((int64_t)1 << sh)) - x[1][k];
            double d2 = (double)(g[0][k] + q[1][k] * ((int64_t)1 << sh)) - x[2][k];
            e0 += d0 * d0; e1 += d1 * d1; e2 += d2 * d2;
        }
        c->err[0] = sqrt(e0); c->err[1] = sqrt(e1); c->err[2] = sqrt(e2);
        c->err2 = e0 + e1 + e2;
        return 0;
    }
    return -1;
}

/* A grid point onto the absolute grid of scale code k: nearest multiple of 2^(4k)
 * (halves up), inside the world. */
static int64_t snap(int64_t g, unsigned k)
{
    int64_t step = (int64_t)1 << (TM3_SCALE_LOG2_STEP * k);
    int64_t s = (g + step / 2) / step * step;
    return s > (int64_t)TM3_WORLD_MAX ? s - step : s;
}

/* Group ids of equal grid points: gid[v] for each of n vertices; *ngroups distinct.
 * 0, or -1 out of memory. */
static int group_grid_points(const int64_t (*grid)[3], uint32_t n, uint32_t *gid, uint32_t *ngroups)
{
    size_t cap = 16;
    while (cap < 2 * (size_t)n) cap *= 2;
    uint32_t *slot = malloc(cap * sizeof *slot), *rep = malloc((size_t)(n ? n : 1) * sizeof *rep);
    if (!slot || !rep) {
        free(slot);
        free(rep);
        return -1;
    }
    memset(slot, 0xff, cap * sizeof *slot);
    uint32_t ng = 0;
    for (uint32_t v = 0; v < n; v++) {
        uint64_t h = 0xcbf29ce484222325ull;
        for (int k = 0; k < 3; k++) h = (h ^ (uint64_t)grid[v][k]) * 0x100000001b3ull;
        for (size_t i = (size_t)(h ^ h >> 31) & (cap - 1);; i = (i + 1) & (cap - 1)) {
            if (slot[i] == UINT32_MAX) {
                slot[i] = ng;
                rep[ng] = v;
                gid[v] = ng++;
                break;
            }
            const int64_t *a = grid[rep[slot[i]]];
            if (a[0] == grid[v][0] && a[1] == grid[v][1] && a[2] == grid[v][2]) {
                gid[v] = slot[i];
                break;
            }
        }
    }
    free(slot);
    free(rep);
    *ngroups = ng;
    return 0;
}

/* The best encoding of triangle t from the grid points g (vertex -> point): the
 * rotation needing the finest scale, ties to the smaller error, then the first.
 * 0, or -1 when no rotation fits (*span, *axis: the smallest failing span). */
static int encode_best(const struct mesh *m, uint32_t t, const int64_t (*g)[3], const double (*exact)[3],
                       struct cand *best, int64_t *span, int *axis)
{
    struct cand c;
    int have = 0;
    *span = INT64_MAX;
    *axis = 0;
    for (int r = 0; r < 3; r++) {
        int64_t gg[3][3];
        double x[3][3];
        for (int j = 0; j < 3; j++) {
            uint32_t vi = m->tris[t][(j + r) % 3];
            memcpy(gg[j], g[vi], sizeof gg[j]);
            memcpy(x[j], exact[vi], sizeof x[j]);
        }
        if (encode(gg, x, &c) != 0) {
            if (c.span < *span) { *span = c.span; *axis = c.axis; }
            continue;
        }
        if (!have || c.tri.scale < best->tri.scale || (c.tri.scale == best->tri.scale && c.err2 < best->err2)) {
            *best = c;
            best->rot = r;
            have = 1;
        }
    }
    return have ? 0 : -1;
}

/* Crack-free snapping (opts.watertight): grid -> snapped (per vertex), the scale
 * each group of equal grid points (gid, ng groups) needs raised until stable; fallback[t] = 1 for a
 * triangle that fits only unsnapped.  0, or -1 out of memory. */
static int snap_watertight(const struct mesh *m, const int64_t (*grid)[3], const double (*exact)[3],
                           const uint32_t *gid, uint32_t ng, int64_t (*snapped)[3], uint8_t *fallback,
                           struct scene_stats *st)
{
    uint8_t *level = calloc(ng ? ng : 1, 1);
    if (!level) return -1;
    /* A pass starts from snapped points consistent with the levels; a level raised
     * moves that triangle's copies at once and the others at the next pass; a pass
     * that raises nothing saw consistent points throughout.  Levels only rise (at
     * most 3 per group), so this ends. */
    for (int changed = 1; changed;) {
        changed = 0;
        for (uint32_t v = 0; v < m->nverts; v++)
            for (int k = 0; k < 3; k++) snapped[v][k] = snap(grid[v][k], level[gid[v]]);
        for (uint32_t t = 0; t < m->ntris; t++) {
            struct cand c;
            int64_t span;
            int axis;
            fallback[t] = encode_best(m, t, (const int64_t(*)[3])snapped, exact, &c, &span, &axis) != 0;
            if (fallback[t]) continue;
            for (int j = 0; j < 3; j++) {
                uint32_t v = m->tris[t][j];
                if (level[gid[v]] >= c.tri.scale) continue;
                level[gid[v]] = c.tri.scale;
                for (int k = 0; k < 3; k++) snapped[v][k] = snap(grid[v][k], level[gid[v]]);
                changed = 1;
            }
        }
    }
    uint8_t *moved = calloc(ng ? ng : 1, 1);
    if (moved) {
        for (uint32_t v = 0; v < m->nverts; v++)
            if (memcmp(snapped[v], grid[v], sizeof snapped[v]) != 0) moved[gid[v]] = 1;
        for (uint32_t i = 0; i < ng; i++) st->snapped_vertices += moved[i];
    }
    for (uint32_t t = 0; t < m->ntris; t++) st->unsnapped_triangles += fallback[t];
    free(moved);
    free(level);
    return moved ? 0 : -1;
}
/* The working arrays of scene_compile, freed on every way out. */
#define SCRATCH_FREE()                                                                          \
    do {                                                                                        \
        free(grid), free(exact), free(snapped), free(fallback), free(gid), free(first), free(seen); \
    } while (0)


int scene_compile(const struct mesh *m, const struct scene_opts *opts_in, struct scene_image *img,
                  char *err, size_t errlen)
{
    memset(img, 0, sizeof *img);
    struct scene_opts opts = opts_in ? *opts_in : scene_opts_default();
    if (!(opts.fill > 0 && opts.fill <= SCENE_FILL_MAX)) {
        snprintf(err, errlen, "fill %g is outside (0, %.4f]", opts.fill, SCENE_FILL_MAX);
        return SCENE_E_ARG;
    }
    if (opts.max_bytes > TM3_SRAM_BYTES || opts.max_bytes < TM3_SCENE_HDR_BYTES) {
        snprintf(err, errlen, "SRAM budget %zu bytes is outside %u..%u", opts.max_bytes,
                 TM3_SCENE_HDR_BYTES, TM3_SRAM_BYTES);
        return SCENE_E_ARG;
    }
    char merr[200];
    int mrc = mesh_validate(m, merr, sizeof merr);
    if (mrc != MESH_OK) {
        snprintf(err, errlen, "%s", merr);
        return mrc == MESH_E_EMPTY ? SCENE_E_EMPTY : SCENE_E_ARG;
    }

    /* 1. Size: refuse before any work, saying by how much. */
    uint64_t max_tris = (opts.max_bytes - TM3_SCENE_HDR_BYTES) / TM3_TRI_BYTES;
    uint64_t need = TM3_SCENE_HDR_BYTES + (uint64_t)m->ntris * TM3_TRI_BYTES;
    if (m->ntris > max_tris) {
        snprintf(err, errlen,
                 "scene needs %llu bytes of SRAM (%u triangles x %u bytes + %u header) but a chip has "
                 "%zu: %llu bytes (%llu triangles) too many; simplify the mesh to at most %llu triangles",
                 (unsigned long long)need, m->ntris, TM3_TRI_BYTES, TM3_SCENE_HDR_BYTES, opts.max_bytes,
                 (unsigned long long)(need - opts.max_bytes),
                 (unsigned long long)(m->ntris - max_tris), (unsigned long long)max_tris);
        return SCENE_E_TOO_BIG;
    }

    /* 2. World mapping from the bounding box. */
    double lo[3], hi[3], extent = 0;
    mesh_bounds(m, lo, hi);
    for (int k = 0; k < 3; k++) {
        img->world.center[k] = 0.5 * (lo[k] + hi[k]);
        if (hi[k] - lo[k] > extent) extent = hi[k] - lo[k];
    }
    if (!(extent > 0) || !isfinite(extent)) {
        snprintf(err, errlen, "scene bounding box has zero size (all %u triangles are one point)", m->ntris);
        return SCENE_E_EMPTY;
    }
    img->world.scale = opts.fill * SCENE_MAX_EDGE / extent;

    /* 3. Every vertex onto the world grid once. */
    int64_t (*grid)[3] = malloc((size_t)(m->nverts ? m->nverts : 1) * sizeof grid[0]), (*snapped)[3] = NULL;
    int64_t (*first)[3] = NULL; /* per grid point: the world point its first copy decodes to */
    uint8_t *fallback = NULL, *seen = NULL; /* seen: 0 no copy yet, 1 one point, 2 split */
    uint32_t *gid = NULL, ngroups = 0;
    double (*exact)[3] = malloc((size_t)(m->nverts ? m->nverts : 1) * sizeof exact[0]);
    img->sram = calloc(1, (size_t)need);
    img->origin_corner = malloc(m->ntris ? m->ntris : 1);
    int rc = SCENE_OK;
    if (!grid || !exact || !img->sram || !img->origin_corner) {
        snprintf(err, errlen, "out of memory compiling %u triangles", m->ntris);
        rc = SCENE_E_NOMEM;
        goto fail;
    }
    for (uint32_t i = 0; i < m->nverts; i++) {
        double p[3] = {m->verts[i][0], m->verts[i][1], m->verts[i][2]};
        scene_to_world(&img->world, p, exact[i]);
        for (int k = 0; k < 3; k++) {
            double r = floor(exact[i][k] + 0.5);
            if (r < 0) r = 0;
            if (r > TM3_WORLD_MAX) r = TM3_WORLD_MAX;
            grid[i][k] = (int64_t)r;
        }
    }

    /* 3b. Equal grid points, and for the crack-free compile their snapped points. */
    struct scene_stats *st = &img->stats;
    gid = malloc((size_t)(m->nverts ? m->nverts : 1) * sizeof *gid);
    if (!gid || group_grid_points((const int64_t(*)[3])grid, m->nverts, gid, &ngroups) != 0 ||
        !(first = malloc((size_t)(ngroups ? ngroups : 1) * sizeof first[0])) || !(seen = calloc(ngroups ? ngroups : 1, 1))) {
        snprintf(err, errlen, "out of memory compiling %u triangles", m->ntris);
        rc = SCENE_E_NOMEM;
        goto fail;
    }
    if (opts.watertight) {
        snapped = malloc((size_t)(m->nverts ? m->nverts : 1) * sizeof snapped[0]);
        fallback = calloc(m->ntris, 1);
        if (!snapped || !fallback ||
            snap_watertight(m, (const int64_t(*)[3])grid, (const double(*)[3])exact, gid, ngroups, snapped, fallback,
                            st) != 0) {
            snprintf(err, errlen, "out of memory compiling %u triangles", m->ntris);
            rc = SCENE_E_NOMEM;
            goto fail;
        }
    }

    /* 4. Each triangle: best rotation, pack. */
    double err_sum = 0;
    for (uint32_t t = 0; t < m->ntris; t++) {
        struct cand best = {0};
        int64_t worst_span; /* smallest span among rotations that failed */
        int worst_axis;
        const int64_t(*g)[3] = (const int64_t(*)[3])(snapped && !fallback[t] ? snapped : grid);
        int have = encode_best(m, t, g, (const double(*)[3])exact, &best, &worst_span, &worst_axis) == 0;
        if (!have) {
            /* the span shrinks with fill; this fill makes it fit */
            double fit = opts.fill * SCENE_MAX_EDGE / (double)worst_span;
            snprintf(err, errlen,
                     "triangle %u spans %lld world units along %c, more than the largest offset "
                     "%d x 4096 = %.0f; lower --fill of tm3 compile from %g to at most %.4f (or split the triangle)",
                     t, (long long)worst_span, "xyz"[worst_axis], TM3_OFFSET_MAX, SCENE_MAX_EDGE, opts.fill,
                     fit * 0.9999);
            rc = SCENE_E_TRIANGLE;
            goto fail;
        }
        struct tm3_tri_rec rec;
        if (tm3_tri_pack(&best.tri, &rec) != 0) {
            snprintf(err, errlen, "triangle %u: internal packing error", t);
            rc = SCENE_E_TRIANGLE;
            goto fail;
        }
        tm3_words_store(img->sram + tm3_tri_addr(t), rec.w, TM3_TRI_WORDS);
        img->origin_corner[t] = (uint8_t)best.rot;
        st->scale_hist[best.tri.scale]++;
        for (int j = 0; j < 3; j++) {
            err_sum += best.err[j];
            if (best.err[j] > st->max_quant_error) st->max_quant_error = best.err[j];
        }
        /* zero area on the grid: e1 x e2 == 0 (16-bit offsets, products fit easily) */
        int64_t cx = (int64_t)best.tri.e1[1] * best.tri.e2[2] - (int64_t)best.tri.e1[2] * best.tri.e2[1];
        int64_t cy = (int64_t)best.tri.e1[2] * best.tri.e2[0] - (int64_t)best.tri.e1[0] * best.tri.e2[2];
        int64_t cz = (int64_t)best.tri.e1[0] * best.tri.e2[1] - (int64_t)best.tri.e1[1] * best.tri.e2[0];
        if (cx == 0 && cy == 0 && cz == 0) st->degenerate++;
        /* the world point each corner decodes to, against its grid point's other copies */
        int64_t sc = (int64_t)1 << (TM3_SCALE_LOG2_STEP * best.tri.scale);
        for (int j = 0; j < 3; j++) {
            uint32_t grp = gid[m->tris[t][(j + best.rot) % 3]];
            int64_t p[3];
            for (int k = 0; k < 3; k++)
                p[k] = (int64_t)best.tri.v0[k] + (j == 0 ? 0 : (int64_t)(j == 1 ? best.tri.e1[k] : best.tri.e2[k]) * sc);
            if (!seen[grp]) {
                memcpy(first[grp], p, sizeof p);
                seen[grp] = 1;
            } else if (seen[grp] == 1 && memcmp(first[grp], p, sizeof p) != 0) {
                seen[grp] = 2;
                st->split_vertices++;
            }
        }
    }

    /* 5. Header. */
    struct tm3_scene_hdr h = {
        .magic = TM3_SCENE_MAGIC, .version = TM3_SCENE_VERSION, .rec_bytes = TM3_TRI_BYTES,
        .tri_count = m->ntris, .tri_base = TM3_SCENE_TRI_BASE,
    };
    uint64_t hw[3];
    tm3_scene_hdr_pack(&h, hw);
    tm3_words_store(img->sram, hw, 3);
    st->triangles = m->ntris;
    st->sram_bytes = need;
    st->mean_quant_error = err_sum / (3.0 * m->ntris);
    img->len = (size_t)need;
    SCRATCH_FREE();
    return SCENE_OK;

fail:
    SCRATCH_FREE();
    {
        struct scene_world w = img->world;
        scene_image_free(img);
        img->world = w;
    }
    return rc;
}
#undef SCRATCH_FREE
