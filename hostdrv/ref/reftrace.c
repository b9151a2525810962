/*
 * reftrace.c - the double-precision reference tracer (see reftrace.h): a binned
 * SAH bounding volume hierarchy over the mesh's triangles, built and traversed in
 * double.  Triangles are tested with isect_ref_double itself on the same double
 * vertices brute force uses, so a triangle the traversal visits gives the same
 * bits; the box test is padded so it never culls a triangle isect_ref_double
 * would hit, and ill-conditioned (sliver or degenerate) triangles, whose rounding
 * error no small padding bounds, sit in a list tested for every ray.  Why the
 * padding is enough: docs/reference.md.
 */
#include "reftrace.h"
#include "vec3.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "isect.h"

#define RT_BINS 16           /* SAH bins per axis */
#define RT_LEAF_MAX 4        /* a node of at most this many triangles is a leaf */
#define RT_SAH_DEPTH 48      /* deeper than this, split at the object median */
#define RT_STACK 160         /* > RT_SAH_DEPTH + log2(MESH_MAX_TRIS) + 2 */
#define RT_SLIVER_MAX 1048576.0 /* 2^20: |e1||e2| / |e1 x e2| above this -> always tested */
#define RT_PAD_REL 9.5367431640625e-07 /* 2^-20: box padding per unit of (scene + origin) magnitude */

struct rt_node {
    double lo[3], hi[3];
    uint32_t first; /* leaf: first triangle slot; inner: index of the right child (left is this + 1) */
    uint32_t count; /* leaf: triangles (>= 1); inner: 0 */
};

struct reftrace {
    uint32_t ntris;   /* triangles in the mesh */
    uint32_t nnodes;
    struct rt_node *nodes;
    uint32_t nbvh;    /* triangles in the hierarchy */
    double (*tv)[3][3]; /* nbvh triangles' vertices, in leaf order */
    uint32_t *id;     /* their mesh ids */
    uint32_t nalways; /* ill-conditioned triangles, tested for every ray */
    double (*atv)[3][3];
    uint32_t *aid;
    double mag;       /* largest |coordinate| of any triangle vertex */
};

/* Per-triangle build record: bounds and centroid. */
struct rt_prim {
    double lo[3], hi[3], c[3];
    uint32_t slot; /* index into the build's tv/id arrays */
};

struct rt_build {
    struct rt_prim *prim;
    struct rt_node *nodes;
    uint32_t nnodes;
};

const char *reftrace_status_name(int s)
{
    static const char *const names[] = {"ok", "bad argument", "bad mesh value", "out of memory"};
    return s >= 0 && s < (int)(sizeof names / sizeof names[0]) ? names[s] : "unknown status";
}

/* ---- build ------------------------------------------------------------------- */

static double box_area(const double lo[3], const double hi[3])
{
    double e0 = hi[0] - lo[0], e1 = hi[1] - lo[1], e2 = hi[2] - lo[2];
    if (!(e0 >= 0)) return 0; /* an empty box */
    return 2.0 * (e0 * e1 + e1 * e2 + e2 * e0);
}

static void box_empty(double lo[3], double hi[3])
{
    for (int i = 0; i < 3; i++) {
        lo[i] = INFINITY;
        hi[i] = -INFINITY;
    }
}

static void box_grow(double lo[3], double hi[3], const double plo[3], const double phi[3])
{
    for (int i = 0; i < 3; i++) {
        if (plo[i] < lo[i]) lo[i] = plo[i];
        if (phi[i] > hi[i]) hi[i] = phi[i];
    }
}

/* 1 when triangle v is too ill-conditioned for the box padding (see docs). */
static int tri_ill_conditioned(const double v[3][3])
{
    double e1[3], e2[3], n[3];
    for (int i = 0; i < 3; i++) {
        e1[i] = v[1][i] - v[0][i];
        e2[i] = v[2][i] - v[0][i];
    }
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double ln = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    double l1 = sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
    double l2 = sqrt(e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2]);
    return 0 && (!(ln > 0) || l1 * l2 > RT_SLIVER_MAX * ln);
}

/* Quickselect: place the k-th smallest centroid (axis) at k, smaller ones before it. */
static void select_kth(struct rt_prim *p, uint32_t a, uint32_t b, uint32_t k, int axis)
{
    while (b - a > 1) {
        double pivot = p[a + (b - a) / 2].c[axis];
        uint32_t lt = a, i = a, gt = b; /* three-way: [a,lt) < pivot, [lt,gt) == pivot, [gt,b) > */
        while (i < gt) {
            double c = p[i].c[axis];
            if (c < pivot) {
                struct rt_prim t = p[i];
                p[i++] = p[lt];
                p[lt++] = t;
            } else if (c > pivot) {
                struct rt_prim t = p[i];
                p[i] = p[--gt];
                p[gt] = t;
            } else i++;
        }
        if (k < lt) b = lt;
        else if (k >= gt) a = gt;
        else return;
    }
}

/* Build the subtree over prim[a..b) into node `ni` (already allocated). */
static void build_node(struct rt_build *B, uint32_t ni, uint32_t a, uint32_t b, int depth)
{
    struct rt_node *n = &B->nodes[ni];
    double clo[3], chi[3];
    box_empty(n->lo, n->hi);
    box_empty(clo, chi);
    for (uint32_t i = a; i < b; i++) {
        box_grow(n->lo, n->hi, B->prim[i].lo, B->prim[i].hi);
        box_grow(clo, chi, B->prim[i].c, B->prim[i].c);
    }
    uint32_t cnt = b - a;
    int axis = 0;
    for (int i = 1; i < 3; i++)
        if (chi[i] - clo[i] > chi[axis] - clo[axis]) axis = i;
    if (cnt <= RT_LEAF_MAX || !(chi[axis] > clo[axis])) {
        n->first = a;
        n->count = cnt;
        return;
    }
    uint32_t mid = a;
    if (depth < RT_SAH_DEPTH) {
        /* 1. Bin centroids on every axis; 2. sweep for the cheapest SAH plane. */
        double best_cost = INFINITY;
        int best_axis = -1, best_bin = 0;
        for (int ax = 0; ax < 3; ax++) {
            double ext = chi[ax] - clo[ax];
            if (!(ext > 0)) continue;
            double blo[RT_BINS][3], bhi[RT_BINS][3];
            uint32_t bn[RT_BINS] = {0};
            for (int k = 0; k < RT_BINS; k++) box_empty(blo[k], bhi[k]);
            double scale = RT_BINS / ext;
            for (uint32_t i = a; i < b; i++) {
                int k = (int)((B->prim[i].c[ax] - clo[ax]) * scale);
                if (k >= RT_BINS) k = RT_BINS - 1;
                if (k < 0) k = 0;
                bn[k]++;
                box_grow(blo[k], bhi[k], B->prim[i].lo, B->prim[i].hi);
            }
            double rarea[RT_BINS];
            uint32_t rcount[RT_BINS];
            double rlo[3], rhi[3];
            box_empty(rlo, rhi);
            uint32_t rc = 0;
            for (int k = RT_BINS - 1; k > 0; k--) {
                box_grow(rlo, rhi, blo[k], bhi[k]);
                rc += bn[k];
                rarea[k] = box_area(rlo, rhi);
                rcount[k] = rc;
            }
            double llo[3], lhi[3];
            box_empty(llo, lhi);
            uint32_t lc = 0;
            for (int k = 1; k < RT_BINS; k++) { /* plane between bin k-1 and bin k */
                box_grow(llo, lhi, blo[k - 1], bhi[k - 1]);
                lc += bn[k - 1];
                if (lc == 0 || rcount[k] == 0) continue;
                double cost = box_area(llo, lhi) * lc + rarea[k] * rcount[k];
                if (cost < best_cost) {
                    best_cost = cost;
                    best_axis = ax;
                    best_bin = k;
                }
            }
        }
        /* 3. Leaf if splitting costs more than testing every triangle here. */
        double parea = box_area(n->lo, n->hi);
        if (best_axis >= 0 && cnt <= 16 && parea > 0 && 1.0 + best_cost / parea >= (double)cnt) {
            n->first = a;
            n->count = cnt;
            return;
        }
        if (best_axis >= 0) {
            double ext = chi[best_axis] - clo[best_axis];
            double scale = RT_BINS / ext;
            /* Same bin arithmetic as above, so the partition matches the counted bins. */
            uint32_t i = a, j = b;
            while (i < j) {
                int k = (int)((B->prim[i].c[best_axis] - clo[best_axis]) * scale);
                if (k >= RT_BINS) k = RT_BINS - 1;
                if (k < 0) k = 0;
                if (k < best_bin) i++;
                else {
                    struct rt_prim t = B->prim[i];
                    B->prim[i] = B->prim[--j];
                    B->prim[j] = t;
                }
            }
            mid = i;
        }
    }
    if (mid <= a || mid >= b) { /* no SAH split: object median on the widest centroid axis */
        mid = a + cnt / 2;
        select_kth(B->prim, a, b, mid, axis);
    }
    uint32_t left = B->nnodes++, right;
    build_node(B, left, a, mid, depth + 1);
    right = B->nnodes++;
    build_node(B, right, mid, b, depth + 1);
    n->first = right;
    n->count = 0;
}

int reftrace_build(const struct mesh *m, struct reftrace **out, char *err, size_t errlen)
{
    char merr[200];
    if (!m || !out) {
        snprintf(err, errlen, "reftrace_build: NULL %s", m ? "output pointer" : "mesh");
        return REFTRACE_E_ARG;
    }
    *out = NULL;
    if (m->ntris == 0) {
        snprintf(err, errlen, "reftrace_build: the mesh is empty (no triangles)");
        return REFTRACE_E_ARG;
    }
    if (!m->verts || !m->tris) {
        snprintf(err, errlen, "reftrace_build: the mesh has no vertex or triangle array");
        return REFTRACE_E_ARG;
    }
    if (m->ntris > MESH_MAX_TRIS || m->nverts > MESH_MAX_VERTS) {
        snprintf(err, errlen, "reftrace_build: %u triangles / %u vertices exceed the mesh limits", m->ntris,
                 m->nverts);
        return REFTRACE_E_ARG;
    }
    if (mesh_validate(m, merr, sizeof merr) != MESH_OK) {
        snprintf(err, errlen, "reftrace_build: %s", merr);
        return REFTRACE_E_VALUE;
    }
    uint32_t n = m->ntris;
    struct reftrace *r = calloc(1, sizeof *r);
    struct rt_build B = {0};
    double(*tv)[3][3] = malloc((size_t)n * sizeof *tv);
    B.prim = malloc((size_t)n * sizeof *B.prim);
    if (!r || !tv || !B.prim) goto fail;
    r->ntris = n;
    /* 1. Double vertices (exact conversions of the floats), magnitude, split off ill-conditioned triangles. */
    uint32_t nb = 0, na = 0;
    for (uint32_t k = 0; k < n; k++) {
        for (int a = 0; a < 3; a++)
            for (int i = 0; i < 3; i++) {
                tv[k][a][i] = m->verts[m->tris[k][a]][i];
                if (fabs(tv[k][a][i]) > r->mag) r->mag = fabs(tv[k][a][i]);
            }
        if (tri_ill_conditioned(tv[k])) na++;
    }
    nb = n - na;
    r->nbvh = nb;
    r->nalways = na;
    r->tv = malloc((size_t)(nb ? nb : 1) * sizeof *r->tv);
    r->id = malloc((size_t)(nb ? nb : 1) * sizeof *r->id);
    r->atv = malloc((size_t)(na ? na : 1) * sizeof *r->atv);
    r->aid = malloc((size_t)(na ? na : 1) * sizeof *r->aid);
    r->nodes = malloc((size_t)(nb ? 2 * nb : 1) * sizeof *r->nodes);
    if (!r->tv || !r->id || !r->atv || !r->aid || !r->nodes) goto fail;
    uint32_t ib = 0, ia = 0;
    for (uint32_t k = 0; k < n; k++) {
        if (tri_ill_conditioned(tv[k])) {
            memcpy(r->atv[ia], tv[k], sizeof tv[k]);
            r->aid[ia++] = k;
            continue;
        }
        struct rt_prim *p = &B.prim[ib];
        box_empty(p->lo, p->hi);
        for (int a = 0; a < 3; a++) box_grow(p->lo, p->hi, tv[k][a], tv[k][a]);
        for (int i = 0; i < 3; i++) p->c[i] = 0.5 * (p->lo[i] + p->hi[i]);
        p->slot = k;
        ib++;
    }
    /* 2. The hierarchy, then triangles copied into leaf order. */
    if (nb) {
        B.nodes = r->nodes;
        B.nnodes = 1;
        build_node(&B, 0, 0, nb, 0);
        r->nnodes = B.nnodes;
        for (uint32_t i = 0; i < nb; i++) {
            memcpy(r->tv[i], tv[B.prim[i].slot], sizeof tv[0]);
            r->id[i] = B.prim[i].slot;
        }
    }
    free(tv);
    free(B.prim);
    *out = r;
    return REFTRACE_OK;
fail:
    snprintf(err, errlen, "reftrace_build: out of memory for %u triangles", n);
    free(tv);
    free(B.prim);
    reftrace_free(r);
    return REFTRACE_E_NOMEM;
}

void reftrace_free(struct reftrace *r)
{
    if (!r) return;
    free(r->nodes);
    free(r->tv);
    free(r->id);
    free(r->atv);
    free(r->aid);
    free(r);
}

uint32_t reftrace_triangles(const struct reftrace *r) { return r ? r->ntris : 0; }
uint32_t reftrace_nodes(const struct reftrace *r) { return r ? r->nnodes : 0; }
uint32_t reftrace_always_tested(const struct reftrace *r) { return r ? r->nalways : 0; }

/* ---- traversal ---------------------------------------------------------------- */

struct rt_ray {
    double o[3], d[3], inv[3], pad;
    uint32_t best;
    double t, u, v;
};

/* Padded slab test: 1 and the entry distance when the ray's line meets the box
 * (grown by pad) at some t in [tmin, tmax] with tmax >= 0 and tmin <= the best t. */
static int box_hit(const struct rt_ray *ry, const struct rt_node *n, double *tenter)
{
    double t0 = -INFINITY, t1 = INFINITY;
    for (int i = 0; i < 3; i++) {
        double lo = n->lo[i] - ry->pad, hi = n->hi[i] + ry->pad;
        if (ry->d[i] == 0) {
            if (ry->o[i] < lo || ry->o[i] > hi) return 0;
            continue;
        }
        double a = (lo - ry->o[i]) * ry->inv[i], b = (hi - ry->o[i]) * ry->inv[i];
        if (a > b) {
            double s = a;
            a = b;
            b = s;
        }
        if (a > t0) t0 = a;
        if (b < t1) t1 = b;
    }
    if (t0 > t1 || t1 < 0 || t0 > ry->t) return 0;
    *tenter = t0;
    return 1;
}

/* Offer triangle (v, id) to the ray: brute force's rule plus the lower id on equal t. */
static void tri_offer(struct rt_ray *ry, const double v[3][3], uint32_t id)
{
    struct isect_hit_f64 h;
    isect_ref_double(v, ry->o, ry->d, &h);
    if (!h.hit) return;
    if (h.t < ry->t || (h.t == ry->t && ry->best != REFTRACE_MISS && id < ry->best)) {
        ry->best = id;
        ry->t = h.t;
        ry->u = h.u;
        ry->v = h.v;
    }
}

uint32_t reftrace_ray(const struct reftrace *r, const double o[3], const double d[3], double *t, double *u,
                      double *v)
{
    struct rt_ray ry;
    ry.best = REFTRACE_MISS;
    ry.t = INFINITY;
    ry.u = ry.v = 0;
    int ok = r != NULL;
    double omag = 0;
    for (int i = 0; ok && i < 3; i++) {
        ry.o[i] = o[i];
        ry.d[i] = d[i];
        ry.inv[i] = 1.0 / d[i];
        ok = isfinite(o[i]) && isfinite(d[i]);
        if (fabs(o[i]) > omag) omag = fabs(o[i]);
    }
    if (ok && (d[0] != 0 || d[1] != 0 || d[2] != 0)) {
        ry.pad = RT_PAD_REL * (r->mag + omag);
        /* 1. Ill-conditioned triangles, every ray. */
        for (uint32_t k = 0; k < r->nalways; k++) tri_offer(&ry, r->atv[k], r->aid[k]);
        /* 2. The hierarchy, nearer child first; a node entered beyond the best t is skipped. */
        uint32_t stack[RT_STACK];
        double stack_t[RT_STACK];
        int sp = 0;
        double te;
        uint32_t ni = 0;
        int have = r->nnodes > 0 && box_hit(&ry, &r->nodes[0], &te);
        while (have) {
            const struct rt_node *n = &r->nodes[ni];
            if (n->count) {
                for (uint32_t k = n->first; k < n->first + n->count; k++) tri_offer(&ry, r->tv[k], r->id[k]);
            } else {
                uint32_t c0 = ni + 1, c1 = n->first;
                double t0, t1;
                int h0 = box_hit(&ry, &r->nodes[c0], &t0), h1 = box_hit(&ry, &r->nodes[c1], &t1);
                if (h0 && h1) {
                    if (t1 < t0) {
                        uint32_t s = c0;
                        c0 = c1;
                        c1 = s;
                        double st = t0;
                        t0 = t1;
                        t1 = st;
                    }
                    stack[sp] = c1;
                    stack_t[sp++] = t1;
                    ni = c0;
                    continue;
                }
                if (h0 || h1) {
                    ni = h0 ? c0 : c1;
                    continue;
                }
            }
            have = 0;
            while (sp > 0) {
                sp--;
                if (stack_t[sp] <= ry.t) {
                    ni = stack[sp];
                    have = 1;
                    break;
                }
            }
        }
    }
    if (t) *t = ry.t;
    if (u) *u = ry.u;
    if (v) *v = ry.v;
    return ry.best;
}

/* ---- eye rays ------------------------------------------------------------------
 * The render library's camera basis and pixel directions (render_view_basis,
 * render_view_dir), so the rays are the double reference's (test
 * reftrace_view_ray_matches). */

int reftrace_view_ray(const struct render_view *view, uint32_t x, uint32_t y, double o[3], double d[3])
{
    struct render_basis c;
    if (render_view_basis(view, &c)) return -1;
    render_view_dir(view, &c, x, y, d);
    for (int i = 0; i < 3; i++) o[i] = view->eye[i];
    return 0;
}

int reftrace_view_t(const struct reftrace *r, const struct render_view *view, uint32_t *ids, double *t_out,
                    char *err, size_t errlen)
{
    if (!r || !view || !ids) {
        snprintf(err, errlen, "reftrace_view: NULL %s", !r ? "tracer" : !view ? "view" : "id buffer");
        return REFTRACE_E_ARG;
    }
    char why[160];
    struct render_basis c;
    if (render_view_prepare(view, &c, why, sizeof why) != 0) {
        snprintf(err, errlen, "reftrace_view: %s", why);
        return REFTRACE_E_ARG;
    }
    for (uint32_t y = 0; y < view->height; y++)
        for (uint32_t x = 0; x < view->width; x++) {
            double d[3], t;
            render_view_dir(view, &c, x, y, d);
            size_t i = (size_t)y * view->width + x;
            ids[i] = reftrace_ray(r, view->eye, d, &t, NULL, NULL);
            if (t_out) t_out[i] = t;
        }
    return REFTRACE_OK;
}

int reftrace_view(const struct reftrace *r, const struct render_view *view, uint32_t *ids, char *err, size_t errlen)
{
    return reftrace_view_t(r, view, ids, NULL, err, errlen);
}

void reftrace_split_classes(const struct reftrace_split_in *in, struct reftrace_split *out)
{
    memset(out, 0, sizeof *out);
    for (size_t i = 0; i < in->n; i++) {
        uint32_t b = in->board_ids[i], r = in->ref_ids[i];
        if (b == r) continue;
        out->mismatched++;
        double bd = in->board_dist[i], rd = in->ref_dist[i], ring = in->ring ? in->ring[i] : INFINITY;
        /* every ray around hits, and the board's own ray hits nearer */
        int inside = isfinite(ring) && !(in->own_ray_nearer && !in->own_ray_nearer[i]);
        if (r == REFTRACE_MISS) {
            if (inside) out->reference_hole++;
            else out->board_only++;
        } else if (b == REFTRACE_MISS) {
            if (inside) out->hole++;
            else out->reference_only++;
        } else if (fabs(bd - rd) <= in->tol_abs + in->tol_rel * rd) {
            out->tie++;
        } else if (inside && rd < bd && ring < rd + 0.5 * (bd - rd) && !(in->rule_loss && in->rule_loss[i])) {
            /* the surface in front is all around the pixel (every ray around it
             * nearer than halfway to the board's hit), and the board's arithmetic
             * finds nothing nearer either: its ray went through a crack */
            out->see_through++;
        } else {
            out->real++;
            out->reference_nearer += rd < bd;
        }
    }
}

void reftrace_split(const uint32_t *board_ids, const double *board_dist, const uint32_t *ref_ids,
                    const double *ref_dist, size_t n, double tol_abs, double tol_rel, struct reftrace_split *out)
{
    struct reftrace_split_in in = {.board_ids = board_ids, .ref_ids = ref_ids, .board_dist = board_dist,
                                   .ref_dist = ref_dist, .n = n, .tol_abs = tol_abs, .tol_rel = tol_rel};
    reftrace_split_classes(&in, out);
}

double reftrace_ring(const struct reftrace *r, const double o[3], const double d[3], double angle)
{
    /* two unit vectors across d: e1 from the axis d leans on least, e2 = d x e1 */
    double dl = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]), u[3], e1[3], e2[3], a[3] = {0, 0, 0};
    if (!(dl > 0)) return INFINITY;
    for (int k = 0; k < 3; k++) u[k] = d[k] / dl;
    int m = fabs(u[0]) <= fabs(u[1]) && fabs(u[0]) <= fabs(u[2]) ? 0 : fabs(u[1]) <= fabs(u[2]) ? 1 : 2;
    a[m] = 1;
    vec3_cross(u, a, e1);
    double el = sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]);
    for (int k = 0; k < 3; k++) e1[k] /= el;
    vec3_cross(u, e1, e2);
    double far = 0;
    for (int j = 0; j < REFTRACE_RING_RAYS; j++) {
        double th = 2 * M_PI * j / REFTRACE_RING_RAYS, c = cos(th) * angle, s = sin(th) * angle, dj[3], t;
        for (int k = 0; k < 3; k++) dj[k] = u[k] + c * e1[k] + s * e2[k];
        if (reftrace_ray(r, o, dj, &t, NULL, NULL) == REFTRACE_MISS) return INFINITY;
        double dist = t * sqrt(dj[0] * dj[0] + dj[1] * dj[1] + dj[2] * dj[2]);
        if (dist > far) far = dist;
    }
    return far;
}

double reftrace_mismatch(const uint32_t *ref_ids, const struct tm3_hit *hits, size_t n)
{
    if (n == 0) return 0;
    size_t bad = 0;
    for (size_t i = 0; i < n; i++) {
        uint32_t id = hits[i].hit ? hits[i].tri_id : REFTRACE_MISS;
        bad += id != ref_ids[i];
    }
    return (double)bad / (double)n;
}
