/*
 * test_reftrace.c - tests of the double-precision reference tracer
 * (hostdrv/ref/reftrace.h): the hierarchy returns exactly what brute force over all
 * triangles with isect_ref_double returns (id, t, u, v, bit for bit, lowest id on
 * equal t) on random meshes and on paper scenes, for random rays and rays aimed
 * at vertices, edges and shared edges; its eye rays are render_reference_double's;
 * bad meshes and views are refused with a message.  Fixed seeds throughout.
 */
#include <math.h>

#include "isect.h"
#include "mesh.h"
#include "reftrace.h"
#include "render.h"
#include "scenes.h"
#include "tm3test.h"

/* Uniform double in [lo, hi). */
static double rng_range(uint64_t *s, double lo, double hi)
{
    return lo + (hi - lo) * ((double)(tm3test_rng(s) >> 11) * 0x1.0p-53);
}

static uint32_t rng_below(uint64_t *s, uint32_t n) { return (uint32_t)(tm3test_rng(s) % n); }

/* Triangle k of m against the ray by isect_ref_double. */
static void tri_hit(const struct mesh *m, uint32_t k, const double o[3], const double d[3], struct isect_hit_f64 *h)
{
    double tv[3][3];
    for (int a = 0; a < 3; a++)
        for (int i = 0; i < 3; i++) tv[a][i] = m->verts[m->tris[k][a]][i];
    isect_ref_double(tv, o, d, h);
}

/* The brute-force reference: every triangle in id order, a hit replaces the kept
 * one only when strictly nearer, so on equal t the lowest id wins. */
static uint32_t brute(const struct mesh *m, const double o[3], const double d[3], double *t, double *u,
                      double *v)
{
    uint32_t best = UINT32_MAX;
    double bt = INFINITY, bu = 0, bv = 0;
    for (uint32_t k = 0; k < m->ntris; k++) {
        struct isect_hit_f64 h;
        tri_hit(m, k, o, d, &h);
        if (h.hit && h.t < bt) {
            bt = h.t;
            bu = h.u;
            bv = h.v;
            best = k;
        }
    }
    *t = bt;
    *u = bu;
    *v = bv;
    return best;
}

/* One ray through both tracers; fails the test on any difference. */
static void check_ray(const struct mesh *m, const struct reftrace *r, const double o[3], const double d[3],
                      uint64_t *hits)
{
    double bt, bu, bv, rt, ru, rv;
    uint32_t bid = brute(m, o, d, &bt, &bu, &bv);
    uint32_t rid = reftrace_ray(r, o, d, &rt, &ru, &rv);
    if (bid != rid || memcmp(&bt, &rt, sizeof bt) || memcmp(&bu, &ru, sizeof bu) || memcmp(&bv, &rv, sizeof bv))
        TM3_FAIL("ray o=(%a,%a,%a) d=(%a,%a,%a): brute id %u t %a u %a v %a, bvh id %u t %a u %a v %a", o[0], o[1],
                 o[2], d[0], d[1], d[2], bid, bt, bu, bv, rid, rt, ru, rv);
    *hits += bid != UINT32_MAX;
}

static void vert_of(const struct mesh *m, uint32_t tri, int a, double p[3])
{
    for (int i = 0; i < 3; i++) p[i] = m->verts[m->tris[tri][a]][i];
}

/* A ray family aimed at mesh features from origin o: kind 0 a vertex, 1 an edge
 * midpoint, 2 a random edge point, 3 a random interior point; d = target - o. */
static void aimed_dir(const struct mesh *m, uint64_t *s, const double o[3], int kind, double d[3])
{
    uint32_t k = rng_below(s, m->ntris);
    int a = (int)rng_below(s, 3), b = (a + 1) % 3;
    double pa[3], pb[3], pc[3], target[3];
    vert_of(m, k, a, pa);
    vert_of(m, k, b, pb);
    vert_of(m, k, (a + 2) % 3, pc);
    double sa = kind == 1 ? 0.5 : rng_range(s, 0, 1), sb = kind == 3 ? rng_range(s, 0, 1 - sa) : 0;
    for (int i = 0; i < 3; i++) {
        if (kind == 0) target[i] = pa[i];
        else target[i] = pa[i] + sa * (pb[i] - pa[i]) + sb * (pc[i] - pa[i]);
        d[i] = target[i] - o[i];
    }
}

/* n random rays against m: 1/5 each random, vertex-, edge-midpoint-, edge- and interior-aimed;
 * every 7th ray gets one or two direction components zeroed (axis-parallel slabs). */
static uint64_t check_rays(const struct mesh *m, const struct reftrace *r, uint64_t *s, uint32_t n,
                           const double lo[3], const double hi[3], uint64_t *hits)
{
    for (uint32_t i = 0; i < n; i++) {
        double o[3], d[3];
        for (int k = 0; k < 3; k++) {
            double ext = hi[k] - lo[k];
            o[k] = rng_range(s, lo[k] - ext, hi[k] + ext);
        }
        int kind = (int)(i % 5);
        if (kind == 4)
            for (int k = 0; k < 3; k++) d[k] = rng_range(s, -1, 1);
        else aimed_dir(m, s, o, kind, d);
        if (i % 7 == 6) {
            d[rng_below(s, 3)] = 0;
            if (i % 14 == 13) d[rng_below(s, 3)] = 0;
        }
        check_ray(m, r, o, d, hits);
    }
    return n;
}

/* A random soup: mixed sizes, slivers, degenerate and duplicated triangles. */
static void make_soup(struct mesh *m, uint64_t *s, uint32_t ntris)
{
    char err[200];
    CHECK(mesh_alloc(m, ntris * 3, ntris, 0, err, sizeof err) == 0);
    for (uint32_t t = 0; t < ntris; t++) {
        double c[3], size = (t % 3 == 0) ? 0.6 : (t % 3 == 1) ? 0.15 : 0.02;
        for (int i = 0; i < 3; i++) c[i] = rng_range(s, -1, 1);
        for (int a = 0; a < 3; a++)
            for (int i = 0; i < 3; i++) m->verts[t * 3 + a][i] = (float)(c[i] + rng_range(s, -size, size));
        if (t % 17 == 5) /* sliver: third vertex almost on the first edge */
            for (int i = 0; i < 3; i++)
                m->verts[t * 3 + 2][i] = (float)(m->verts[t * 3][i] + 0.5 * (m->verts[t * 3 + 1][i] - m->verts[t * 3][i]) +
                                                 (i == 0 ? 1e-6 : 0));
        if (t % 29 == 7) /* degenerate: a repeated vertex */
            memcpy(m->verts[t * 3 + 2], m->verts[t * 3], sizeof m->verts[0]);
        if (t % 23 == 11 && t > 3) /* a duplicate of an earlier triangle: ties on every hit */
            memcpy(m->verts[t * 3], m->verts[(t - 3) * 3], 3 * sizeof m->verts[0]);
        for (int a = 0; a < 3; a++) m->tris[t][a] = t * 3 + (uint32_t)a;
    }
}

/* A shared-vertex height field of (n x n) cells on a dyadic grid (edge midpoints exact in x, y). */
static void make_grid(struct mesh *m, uint64_t *s, uint32_t n)
{
    char err[200];
    CHECK(mesh_alloc(m, (n + 1) * (n + 1), 2 * n * n, 0, err, sizeof err) == 0);
    for (uint32_t y = 0; y <= n; y++)
        for (uint32_t x = 0; x <= n; x++) {
            float *p = m->verts[y * (n + 1) + x];
            p[0] = (float)x * 0.125f;
            p[1] = (float)y * 0.125f;
            p[2] = (x + y) % 4 == 0 ? 0.0f : (float)rng_range(s, -0.3, 0.3);
        }
    uint32_t t = 0;
    for (uint32_t y = 0; y < n; y++)
        for (uint32_t x = 0; x < n; x++) {
            uint32_t a = y * (n + 1) + x, b = a + 1, c = a + n + 1, d = c + 1;
            m->tris[t][0] = a, m->tris[t][1] = b, m->tris[t][2] = d, t++;
            m->tris[t][0] = a, m->tris[t][1] = d, m->tris[t][2] = c, t++;
        }
}

static void build_ok(const struct mesh *m, struct reftrace **r)
{
    char err[200] = "";
    int rc = reftrace_build(m, r, err, sizeof err);
    if (rc != 0) TM3_FAIL("reftrace_build: %s (%s)", err, reftrace_status_name(rc));
}

TM3_TEST(reftrace_matches_brute_random)
{
    uint64_t s = 0x5EEDBA5Eull, rays = 0, hits = 0;
    for (int round = 0; round < 4; round++) {
        struct mesh m = {0};
        if (round < 3) make_soup(&m, &s, round == 0 ? 64 : 300);
        else make_grid(&m, &s, 14);
        struct reftrace *r;
        build_ok(&m, &r);
        double lo[3], hi[3];
        mesh_bounds(&m, lo, hi);
        rays += check_rays(&m, r, &s, round == 0 ? 20000 : 30000, lo, hi, &hits);
        reftrace_free(r);
        mesh_free(&m);
    }
    CHECK(rays >= 100000);
    CHECK(hits > rays / 5); /* the rays are not all misses */
}

/* Built-in scene name, its camera and its tree. */
static void scene_tree(const char *name, struct mesh *m, struct scene_camera *cam, struct reftrace **r)
{
    char err[300];
    CHECK(scene_build(name, m, cam, err, sizeof err) == 0);
    build_ok(m, r);
}

/* A paper scene: camera pixel rays, eye rays at features, and outside rays, all against brute force. */
static void scene_vs_brute(const char *name, uint32_t n)
{
    struct mesh m;
    struct scene_camera cam;
    struct reftrace *r;
    scene_tree(name, &m, &cam, &r);
    uint64_t s = 0xC0FFEEull ^ m.ntris, hits = 0;
    struct render_view view = tm3test_scene_view(&cam, 512, 512);
    double lo[3], hi[3];
    mesh_bounds(&m, lo, hi);
    for (uint32_t i = 0; i < n; i++) {
        double o[3], d[3];
        if (i % 3 == 0) {
            CHECK(reftrace_view_ray(&view, rng_below(&s, 512), rng_below(&s, 512), o, d) == 0);
        } else if (i % 3 == 1) {
            memcpy(o, cam.eye, sizeof o);
            aimed_dir(&m, &s, o, (int)(i / 3 % 4), d);
        } else {
            check_rays(&m, r, &s, 1, lo, hi, &hits);
            continue;
        }
        check_ray(&m, r, o, d, &hits);
    }
    CHECK(hits > n / 4);
    reftrace_free(r);
    mesh_free(&m);
}

TM3_TEST(reftrace_matches_brute_scenes)
{
    scene_vs_brute("sphere", 6000);
    scene_vs_brute("tm3-model", 6000);
    scene_vs_brute("landscape-a", 1200);
    scene_vs_brute("rainstorm", 600);
}

/* reftrace_view == render_reference_double pixel for pixel (id and t bits), so the eye rays are the same. */
static void view_vs_render(const char *name, uint32_t w, uint32_t h)
{
    struct mesh m;
    struct scene_camera cam;
    struct reftrace *r;
    scene_tree(name, &m, &cam, &r);
    char err[300];
    struct render_view view = tm3test_scene_view(&cam, w, h);
    uint32_t *ids = malloc((size_t)w * h * sizeof *ids);
    double *ts = malloc((size_t)w * h * sizeof *ts);
    CHECK(ids && ts);
    CHECK(reftrace_view_t(r, &view, ids, ts, err, sizeof err) == 0);
    uint32_t hits = 0;
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            double t;
            uint32_t id = render_reference_double(&m, &view, x, y, &t);
            size_t i = (size_t)y * w + x;
            if (id != ids[i] || memcmp(&t, &ts[i], sizeof t))
                TM3_FAIL("%s %ux%u pixel (%u,%u): render_reference_double %u t %a, reftrace %u t %a", name, w, h, x,
                         y, id, t, ids[i], ts[i]);
            hits += id != UINT32_MAX;
        }
    CHECK(hits > w * h / 8);
    /* reftrace_view without distances gives the same ids. */
    uint32_t *ids2 = malloc((size_t)w * h * sizeof *ids2);
    CHECK(ids2);
    CHECK(reftrace_view(r, &view, ids2, err, sizeof err) == 0);
    CHECK(memcmp(ids, ids2, (size_t)w * h * sizeof *ids) == 0);
    free(ids2);
    free(ids);
    free(ts);
    reftrace_free(r);
    mesh_free(&m);
}

TM3_TEST(reftrace_view_matches_render_reference)
{
    view_vs_render("sphere", 40, 40);
    view_vs_render("tm3-model", 48, 27); /* wide: the horizontal half extent follows the aspect */
    view_vs_render("landscape-b", 20, 24);
}

/* A ray at a tie: the tree gives triangle want_id at exactly want_t, as brute force does. */
static void check_tie(const struct mesh *m, const struct reftrace *r, const double o[3], const double d[3],
                      uint32_t want_id, double want_t)
{
    double t;
    CHECK_EQ_U64(reftrace_ray(r, o, d, &t, NULL, NULL), want_id);
    CHECK(t == want_t);
    uint64_t hits = 0;
    check_ray(m, r, o, d, &hits);
}

/* Two triangles sharing an edge, plus filler so they land in different leaves:
 * a ray through a point of the shared edge hits both at the same t, and the lower id wins. */
TM3_TEST(reftrace_shared_edge_tie)
{
    for (int order = 0; order < 2; order++) {
        const uint32_t nfill = 200, ia = order ? 150 : 7, ib = order ? 7 : 150;
        struct mesh m;
        char err[200];
        CHECK(mesh_alloc(&m, 3 * (nfill + 2), nfill + 2, 0, err, sizeof err) == 0);
        uint64_t s = 42;
        for (uint32_t t = 0, f = 0; t < nfill + 2; t++) {
            float (*v)[3] = &m.verts[3 * t];
            if (t == ia) { /* A: (0,0) (1,0) (0,1) */
                const float a[3][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
                memcpy(v, a, sizeof a);
            } else if (t == ib) { /* B: (1,0) (1,1) (0,1), shares edge (1,0)-(0,1) */
                const float b[3][3] = {{1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
                memcpy(v, b, sizeof b);
            } else { /* filler far away in x, spread so the hierarchy splits */
                double cx = 10 + 2.0 * f++, cy = rng_range(&s, -3, 3);
                for (int a = 0; a < 3; a++) {
                    v[a][0] = (float)(cx + rng_range(&s, -0.4, 0.4));
                    v[a][1] = (float)(cy + rng_range(&s, -0.4, 0.4));
                    v[a][2] = (float)rng_range(&s, -0.4, 0.4);
                }
            }
            for (int a = 0; a < 3; a++) m.tris[t][a] = 3 * t + (uint32_t)a;
        }
        struct reftrace *r;
        build_ok(&m, &r);
        CHECK(reftrace_nodes(r) > 1);
        const double pts[][2] = {{0.5, 0.5}, {0.25, 0.75}, {0.875, 0.125}, {1, 0}, {0, 1}};
        for (size_t p = 0; p < sizeof pts / sizeof pts[0]; p++)
            for (int side = 0; side < 2; side++) {
                double o[3] = {pts[p][0], pts[p][1], side ? -2.0 : 2.0}, d[3] = {0, 0, side ? 1.0 : -1.0};
                /* Both triangles really are hit at the same t (a genuine tie). */
                struct isect_hit_f64 ha, hb;
                tri_hit(&m, ia, o, d, &ha);
                tri_hit(&m, ib, o, d, &hb);
                CHECK(ha.hit && hb.hit);
                CHECK(ha.t == hb.t && ha.t == 2.0);
                check_tie(&m, r, o, d, 7, 2.0);
            }
        reftrace_free(r);
        mesh_free(&m);
    }
}

/* A fan of 8 triangles around one vertex: a ray through the vertex hits them all
 * at t = 1; the lowest id wins whatever order the fan is listed in. */
TM3_TEST(reftrace_shared_vertex_tie)
{
    const double ring[8][2] = {{1, 0}, {1, 1}, {0, 1}, {-1, 1}, {-1, 0}, {-1, -1}, {0, -1}, {1, -1}};
    for (int rot = 0; rot < 8; rot++) {
        struct mesh m;
        char err[200];
        CHECK(mesh_alloc(&m, 9, 8, 0, err, sizeof err) == 0);
        m.verts[0][0] = m.verts[0][1] = m.verts[0][2] = 0;
        for (int k = 0; k < 8; k++) {
            m.verts[1 + k][0] = (float)ring[k][0];
            m.verts[1 + k][1] = (float)ring[k][1];
            m.verts[1 + k][2] = 0;
        }
        for (uint32_t t = 0; t < 8; t++) { /* triangle t is fan wedge (t + rot) % 8, centre as a varying corner */
            uint32_t w = (t + (uint32_t)rot) % 8, c[3] = {0, 1 + w, 1 + (w + 1) % 8};
            for (int a = 0; a < 3; a++) m.tris[t][a] = c[(a + t) % 3];
        }
        struct reftrace *r;
        build_ok(&m, &r);
        double o[3] = {0, 0, 1}, d[3] = {0, 0, -1};
        check_tie(&m, r, o, d, 0, 1.0);
        reftrace_free(r);
        mesh_free(&m);
    }
}

TM3_TEST(reftrace_refuses_bad_mesh)
{
    char err[200];
    struct reftrace *r = (struct reftrace *)&err; /* must be reset to NULL on failure */
    struct mesh m = {0};
    CHECK_EQ_I64(reftrace_build(&m, &r, err, sizeof err), REFTRACE_E_ARG);
    CHECK_STR_CONTAINS(err, "empty");
    CHECK(r == NULL);
    CHECK_EQ_I64(reftrace_build(NULL, &r, err, sizeof err), REFTRACE_E_ARG);
    CHECK_STR_CONTAINS(err, "NULL mesh");
    CHECK(mesh_alloc(&m, 3, 1, 0, err, sizeof err) == 0);
    const float v[3][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    memcpy(m.verts, v, sizeof v);
    m.tris[0][0] = 0, m.tris[0][1] = 1, m.tris[0][2] = 2;
    m.verts[1][2] = NAN;
    CHECK_EQ_I64(reftrace_build(&m, &r, err, sizeof err), REFTRACE_E_VALUE);
    CHECK_STR_CONTAINS(err, "vertex 1 has a non-finite coordinate");
    m.verts[1][2] = INFINITY;
    CHECK_EQ_I64(reftrace_build(&m, &r, err, sizeof err), REFTRACE_E_VALUE);
    CHECK_STR_CONTAINS(err, "non-finite");
    m.verts[1][2] = 0;
    m.tris[0][2] = 3;
    CHECK_EQ_I64(reftrace_build(&m, &r, err, sizeof err), REFTRACE_E_VALUE);
    CHECK_STR_CONTAINS(err, "triangle 0 uses vertex 3 of 3");
    m.tris[0][2] = 2;
    CHECK_EQ_I64(reftrace_build(&m, &r, err, sizeof err), 0);
    /* Non-finite or zero rays miss; a valid one hits. */
    double o[3] = {0.25, 0.25, 1}, d[3] = {0, 0, -1}, z[3] = {0, 0, 0}, nan3[3] = {NAN, 0, -1}, t;
    CHECK_EQ_U64(reftrace_ray(r, o, d, &t, NULL, NULL), 0);
    CHECK_EQ_U64(reftrace_ray(r, o, z, &t, NULL, NULL), REFTRACE_MISS);
    CHECK(t == INFINITY);
    CHECK_EQ_U64(reftrace_ray(r, o, nan3, NULL, NULL, NULL), REFTRACE_MISS);
    reftrace_free(r);
    mesh_free(&m);
}

TM3_TEST(reftrace_refuses_bad_view)
{
    struct mesh m;
    char err[200];
    CHECK(mesh_alloc(&m, 3, 1, 0, err, sizeof err) == 0);
    const float v[3][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    memcpy(m.verts, v, sizeof v);
    m.tris[0][0] = 0, m.tris[0][1] = 1, m.tris[0][2] = 2;
    struct reftrace *r;
    build_ok(&m, &r);
    uint32_t ids[4];
    struct render_view good = {{0.2, 0.2, 3}, {0.2, 0.2, 0}, {0, 1, 0}, 5, 2, 2};
    CHECK_EQ_I64(reftrace_view(r, &good, ids, err, sizeof err), 0);
    CHECK_EQ_U64(ids[0], 0);
    struct render_view bad = good;
    bad.vfov_deg = 180;
    CHECK_EQ_I64(reftrace_view(r, &bad, ids, err, sizeof err), REFTRACE_E_ARG);
    CHECK_STR_CONTAINS(err, "field of view");
    bad = good;
    bad.width = 0;
    CHECK_EQ_I64(reftrace_view(r, &bad, ids, err, sizeof err), REFTRACE_E_ARG);
    CHECK_STR_CONTAINS(err, "image size 0x2");
    bad = good;
    bad.up[0] = 0, bad.up[1] = 0, bad.up[2] = 1;
    CHECK_EQ_I64(reftrace_view(r, &bad, ids, err, sizeof err), REFTRACE_E_ARG);
    CHECK_STR_CONTAINS(err, "parallel");
    double o[3], d[3];
    CHECK_EQ_I64(reftrace_view_ray(&bad, 0, 0, o, d), -1);
    bad = good;
    memcpy(bad.look_at, bad.eye, sizeof bad.eye);
    CHECK_EQ_I64(reftrace_view(r, &bad, ids, err, sizeof err), REFTRACE_E_ARG);
    CHECK_STR_CONTAINS(err, "its own eye");
    CHECK_EQ_I64(reftrace_view(r, &good, NULL, err, sizeof err), REFTRACE_E_ARG);
    reftrace_free(r);
    mesh_free(&m);
}

TM3_TEST(reftrace_mismatch_fraction)
{
    uint32_t ref[4] = {1, 2, REFTRACE_MISS, 4};
    struct tm3_hit h[4] = {{1, 1, 0, 0, 0}, {1, 3, 0, 0, 0}, {0, 9, 0, 0, 0}, {0, 4, 0, 0, 0}};
    CHECK(reftrace_mismatch(ref, h, 4) == 0.5); /* pixel 1: other triangle; pixel 3: board missed */
    CHECK(reftrace_mismatch(ref, h, 0) == 0);
}
