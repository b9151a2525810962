/*
 * test_isect_wt.c - the watertight intersection method (issue 14, deliverable 2;
 * protocol/model/isect_wt.[ch]): the chip's fast path equals the checked reference on
 * 10^6 random and extreme tests, no register of the reference overflows for any
 * input in range (the widths of isect_wt.h), it agrees with the paper's datapath
 * away from edges with the same distance, rays from inside closed integer meshes
 * always hit, renders with `--method watertight` through the board equal the
 * host reference on every built-in scene (hierarchy) and brute force, cost
 * exactly 2 cycles more per ray group when the jig waits for each result, and the
 * CLI takes, refuses and reports the method.
 */
#include "tm3test.h"

#include <stdlib.h>
#include <sys/wait.h>

#include "hier_build.h"
#include "isect_wt.h"
#include "render.h"
#include "render_hier.h"
#include "scene_compile.h"
#include "../scenes/scenes.h"

/* One of the interesting values of [lo, hi]: the ends, near them, 0, or uniform. */
static int64_t pick(uint64_t *rng, int64_t lo, int64_t hi)
{
    uint64_t r = tm3test_rng(rng);
    switch (r % 8) {
    case 0: return lo;
    case 1: return hi;
    case 2: return lo + (int64_t)(r >> 8) % 3;
    case 3: return hi - (int64_t)(r >> 8) % 3;
    case 4: return lo <= 0 && hi >= 0 ? 0 : lo;
    default: return lo + (int64_t)((r >> 8) % (uint64_t)(hi - lo + 1));
    }
}

/* A random record and ray: extremes half the time, a small triangle hit near its
 * edges the other half; out of range (the slow path) when wide is set. */
static void random_case(uint64_t *rng, int wide, struct isect_tri *t, struct isect_ray *r)
{
    const int64_t wmax = TM3_WORLD_MAX, olo = -(1 << 15), ohi = (1 << 15) - 1;
    memset(t, 0, sizeof *t);
    memset(r, 0, sizeof *r);
    t->scale = (unsigned)(tm3test_rng(rng) % TM3_NUM_SCALES);
    t->id = (uint32_t)(tm3test_rng(rng) & 0xffff);
    r->id = (uint32_t)(tm3test_rng(rng) & 0xffff);
    if (tm3test_rng(rng) % 2) {
        for (int i = 0; i < 3; i++) {
            t->v0[i] = pick(rng, 0, wmax);
            t->e1[i] = pick(rng, olo, ohi);
            t->e2[i] = pick(rng, olo, ohi);
            r->o[i] = pick(rng, 0, wmax);
            r->d[i] = pick(rng, olo, ohi);
        }
    } else { /* aimed: the ray from a random origin towards a point near the triangle */
        int64_t sh = (int64_t)t->scale * TM3_SCALE_LOG2_STEP, c[3];
        double a = tm3test_unit(rng) * 1.4 - 0.2, b = tm3test_unit(rng) * 1.4 - 0.2;
        for (int i = 0; i < 3; i++) {
            t->e1[i] = (int64_t)(tm3test_rng(rng) % 20001) - 10000;
            t->e2[i] = (int64_t)(tm3test_rng(rng) % 20001) - 10000;
            t->v0[i] = (1 << 27) + (int64_t)(tm3test_rng(rng) % (1 << 24));
            c[i] = t->v0[i] + (int64_t)((a * (double)t->e1[i] + b * (double)t->e2[i]) * (double)(1 << sh));
            r->o[i] = (1 << 27) + (int64_t)(tm3test_rng(rng) % (1 << 26));
        }
        int64_t m = 1;
        for (int i = 0; i < 3; i++) m = llabs(c[i] - r->o[i]) > m ? llabs(c[i] - r->o[i]) : m;
        for (int i = 0; i < 3; i++) r->d[i] = (c[i] - r->o[i]) * ohi / m;
    }
    if (wide) {
        int k = (int)(tm3test_rng(rng) % 4);
        if (k == 0) t->v0[tm3test_rng(rng) % 3] = wmax + 1 + (int64_t)(tm3test_rng(rng) % 1000);
        if (k == 1) t->e1[tm3test_rng(rng) % 3] = ohi + 1;
        if (k == 2) r->d[tm3test_rng(rng) % 3] = olo - 1;
        if (k == 3) t->scale = TM3_NUM_SCALES;
    }
}

static void check_same(const struct isect_result *a, const struct isect_result *b, uint64_t k)
{
    if (a->hit != b->hit || a->t != b->t || a->u != b->u || a->v != b->v || a->ovf != b->ovf ||
        a->det_zero != b->det_zero || a->det != b->det || a->un != b->un || a->vn != b->vn || a->tn != b->tn ||
        a->tri_id != b->tri_id || a->ray_id != b->ray_id)
        TM3_FAIL("test %llu: fast hit=%u t=%u u=%u v=%u ovf=%#x det=%lld, reference hit=%u t=%u u=%u v=%u ovf=%#x "
                 "det=%lld", (unsigned long long)k, a->hit, a->t, a->u, a->v, a->ovf, (long long)a->det, b->hit,
                 b->t, b->u, b->v, b->ovf, (long long)b->det);
}

/* The chip's fast path is the reference, field for field, on 10^6 tests in range
 * (and no register overflows there), plus out-of-range ones (the slow path). */
TM3_TEST(isect_wt_fast_matches_ref)
{
    uint64_t rng = 0x77a7e1u;
    struct isect_widths wd[3] = {isect_widths_default(), isect_widths_divider(20), isect_widths_divider(16)};
    struct isect_wt f[3];
    for (int k = 0; k < 3; k++) isect_wt_init(&f[k], &wd[k]);
    CHECK(f[0].covered && f[1].covered && f[2].covered);
    uint64_t hits = 0, slow = 0, sat = 0;
    const uint64_t n = 1000000;
    for (uint64_t k = 0; k < n + 20000; k++) {
        int wide = k >= n, ws = (int)(k % 7 == 0 ? 1 + k % 2 : 0);
        struct isect_tri t;
        struct isect_ray r;
        random_case(&rng, wide, &t, &r);
        struct isect_wt_tri pt;
        struct isect_wt_ray pr;
        isect_wt_tri_prepare(&f[ws], &t, &pt);
        isect_wt_ray_prepare(&f[ws], &r, &pr);
        struct isect_result a, b;
        isect_wt_test(&f[ws], &pt, &pr, &a);
        isect_wt_ref(&wd[ws], &t, &r, &b);
        check_same(&a, &b, k);
        if (!wide && (b.ovf & ~ISECT_OV(ISECT_R_QUOT)))
            TM3_FAIL("test %llu: a register overflowed (ovf %#x) for inputs in range", (unsigned long long)k, b.ovf);
        hits += b.hit;
        slow += pt.slow | pr.slow;
        sat += !!(b.ovf & ISECT_OV(ISECT_R_QUOT));
        if (wide) CHECK(pt.slow | pr.slow);
    }
    printf("%llu tests in range and 20000 out of range: %llu hits, %llu slow, %llu saturated quotients\n",
           (unsigned long long)n, (unsigned long long)hits, (unsigned long long)slow, (unsigned long long)sat);
    CHECK(hits > n / 10);
    CHECK_EQ_U64(slow, 20000);
    /* widths it is not built for are refused, naming the field */
    struct isect_widths bad = isect_widths_default();
    bad.offset_bits = 12;
    char err[160];
    CHECK_EQ_I64(isect_wt_widths_check(&bad, err, sizeof err), -1);
    CHECK_STR_CONTAINS(err, "offset_bits = 12");
}

/* Against the paper's datapath on aimed rays: the same distance whenever both
 * hit (t is the same integer quotient), and the same decision except within a
 * rounding unit of an edge - a small share. */
TM3_TEST(isect_wt_agrees_with_paper)
{
    uint64_t rng = 0x5eedu;
    struct isect_widths w = isect_widths_default();
    uint64_t both = 0, differ = 0, n = 200000;
    for (uint64_t k = 0; k < n; k++) {
        struct isect_tri t;
        struct isect_ray r;
        do random_case(&rng, 0, &t, &r);
        while (t.v0[0] < (1 << 27)); /* the aimed cases */
        struct isect_result a, b;
        isect_wt_ref(&w, &t, &r, &a);
        isect_fixed_ref(&w, &t, &r, &b);
        if (a.hit && b.hit) {
            both++;
            if (a.t != b.t) TM3_FAIL("test %llu: watertight t=%u, paper t=%u", (unsigned long long)k, a.t, b.t);
        }
        differ += a.hit != b.hit;
    }
    printf("%llu both hit, %llu of %llu decisions differ\n", (unsigned long long)both, (unsigned long long)differ,
           (unsigned long long)n);
    CHECK(both > n / 10);
    CHECK(differ < n / 200);
}

/* Closed integer meshes: a random octahedron (8 records sharing 6 vertices
 * exactly, on the lattice of scale code m % 4), rays from an inside point in
 * every direction: the watertight method never misses (the paper's misses are
 * counted). */
TM3_TEST(isect_wt_closed_mesh_no_holes)
{
    uint64_t rng = 0xc105edu;
    struct isect_widths w = isect_widths_default();
    struct isect_wt f;
    isect_wt_init(&f, &w);
    uint64_t rays = 0, wt_miss = 0, paper_miss = 0;
    for (int m = 0; m < 300; m++) {
        int64_t c[3], p[6][3];
        unsigned scale = (unsigned)m % TM3_NUM_SCALES;
        int64_t unit = (int64_t)1 << (scale * TM3_SCALE_LOG2_STEP);
        for (int i = 0; i < 3; i++) c[i] = (1 << 27) + unit * (int64_t)(tm3test_rng(&rng) % 1024);
        for (int a = 0; a < 3; a++)
            for (int sgn = 0; sgn < 2; sgn++) {
                int64_t *v = p[2 * a + sgn];
                for (int i = 0; i < 3; i++) v[i] = c[i] + unit * ((int64_t)(tm3test_rng(&rng) % 2001) - 1000);
                v[a] = c[a] + unit * (sgn ? 1 : -1) * (4000 + (int64_t)(tm3test_rng(&rng) % 12000));
            }
        struct isect_tri tri[8];
        struct isect_wt_tri wt[8];
        for (int k = 0; k < 8; k++) { /* faces: one of x-/x+, y-/y+, z-/z+ each */
            const int64_t *a = p[0 + (k & 1)], *b = p[2 + (k >> 1 & 1)], *cc = p[4 + (k >> 2 & 1)];
            memset(&tri[k], 0, sizeof tri[k]);
            for (int i = 0; i < 3; i++) {
                tri[k].v0[i] = a[i];
                tri[k].e1[i] = (b[i] - a[i]) / unit;
                tri[k].e2[i] = (cc[i] - a[i]) / unit;
            }
            tri[k].scale = scale;
            tri[k].id = (uint32_t)k;
            isect_wt_tri_prepare(&f, &tri[k], &wt[k]);
            CHECK(!wt[k].slow);
        }
        for (int q = 0; q < 200; q++) {
            struct isect_ray r = {.id = (uint32_t)q};
            for (int i = 0; i < 3; i++) {
                r.o[i] = c[i] + (int64_t)(tm3test_rng(&rng) % (uint64_t)(200 * unit + 1)) - 100 * unit;
                r.d[i] = (int64_t)(tm3test_rng(&rng) % 65536) - 32768;
            }
            if (q % 4 == 0) r.d[q / 4 % 3] = 0; /* axis-parallel planes: ties in the permutation */
            if (!r.d[0] && !r.d[1] && !r.d[2]) continue;
            struct isect_wt_ray wr;
            isect_wt_ray_prepare(&f, &r, &wr);
            int wt_hit = 0, paper_hit = 0;
            for (int k = 0; k < 8; k++) {
                struct isect_result a, b;
                isect_wt_test(&f, &wt[k], &wr, &a);
                isect_fixed_ref(&w, &tri[k], &r, &b);
                wt_hit |= a.hit;
                paper_hit |= b.hit;
            }
            rays++;
            wt_miss += !wt_hit;
            paper_miss += !paper_hit;
        }
    }
    printf("%llu rays from inside 300 octahedra: %llu holes watertight, %llu paper\n", (unsigned long long)rays,
           (unsigned long long)wt_miss, (unsigned long long)paper_miss);
    CHECK(rays > 50000);
    CHECK_EQ_U64(wt_miss, 0);
}

/* ---- through the board ------------------------------------------------------------------ */

struct scene_setup {
    struct mesh m;
    struct render_view v;
};

static void scene_view(const char *name, uint32_t w, uint32_t h, struct scene_setup *s)
{
    struct scene_camera sc;
    char err[256];
    if (scene_build(name, &s->m, &sc, err, sizeof err) != 0) TM3_FAIL("%s", err);
    struct render_view v = tm3test_scene_view(&sc, w, h);
    s->v = v;
}

/* A built-in scene through the hierarchy with the watertight method: every pixel
 * equals hier_trace_ref_method (the checked reference for the triangles) under
 * both traversal rules; the paper method's nearest hits (triangle and t) differ on
 * at most 5 % of the pixels. */
static void scene_wt_matches_reference(const char *name, uint32_t size)
{
    struct scene_setup s;
    scene_view(name, size, size, &s);
    char err[512];
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(&s.m, (const double(*)[3])s.v.eye, 1, co.fill);
    struct hier_opts ho = hier_opts_default();
    struct hier_image h;
    if (hier_build(&s.m, &co, &ho, &h, err, sizeof err) != 0) TM3_FAIL("hier_build: %s", err);
    struct tm3_camera cam;
    if (render_camera(&h.geometry.world, &s.v, &cam, err, sizeof err) != 0) TM3_FAIL("camera: %s", err);
    tm3drv *d = tm3test_embedded(10000);
    struct isect_widths w = isect_widths_default();
    size_t n = (size_t)size * size;
    for (int exact = 0; exact <= 1; exact++) {
        struct render_result res[2];
        for (uint32_t method = 0; method <= 1; method++) {
            struct render_opts o = render_opts_default();
            o.isect_method = method;
            struct render_hier rh;
            if (render_hier_attach(&rh, &h, exact ? TM3_TRAVERSAL_EXACT : TM3_TRAVERSAL_PAPER, 2, &o, err,
                                   sizeof err) != 0)
                TM3_FAIL("render_hier_attach: %s", err);
            if (render_run(d, &h.geometry, &cam, &o, &res[method], err, sizeof err) != 0)
                TM3_FAIL("render_run: %s", err);
        }
        size_t hits = 0, differ = 0, uv = 0;
        for (size_t k = 0; k < n; k += 3) {
            struct tm3_ray rays[3];
            unsigned nr = 0;
            for (; nr < 3 && k + nr < n; nr++)
                CHECK(tm3_camera_ray(&cam, (uint32_t)((k + nr) % size), (uint32_t)((k + nr) / size), &rays[nr]) == 0);
            struct tm3_hit ref[3];
            CHECK(hier_trace_ref_method(&h, &w, TM3_METHOD_WATERTIGHT, rays, nr, exact, ref, NULL) == 0);
            if (k == 0) { /* an unknown method is refused */
                struct tm3_hit bogus[3];
                CHECK(hier_trace_ref_method(&h, &w, 2, rays, nr, exact, bogus, NULL) == -1);
            }
            for (unsigned r = 0; r < nr; r++) {
                const struct tm3_hit *b = &res[1].hits[k + r];
                if (memcmp(b, &ref[r], sizeof ref[r]))
                    TM3_FAIL("%s, %s rule, pixel %zu: board hit=%u tri=%u t=%u, reference hit=%u tri=%u t=%u", name,
                             exact ? "exact" : "paper", k + r, b->hit, b->tri_id, b->t, ref[r].hit, ref[r].tri_id,
                             ref[r].t);
                hits += ref[r].hit;
                const struct tm3_hit *pa = &res[0].hits[k + r]; /* u, v differ in their low bits */
                differ += b->hit != pa->hit || (b->hit && (b->tri_id != pa->tri_id || b->t != pa->t));
                uv += b->hit && pa->hit && (b->u != pa->u || b->v != pa->v);
            }
        }
        printf("%s %s rule: %zu of %zu pixels hit, %zu differ from the paper method (%zu in u, v only); cycles %llu "
               "watertight, %llu paper\n", name, exact ? "exact" : "paper", hits, n, differ, uv,
               (unsigned long long)res[1].run_cycles,
               (unsigned long long)res[0].run_cycles);
        CHECK(hits > 0);
        CHECK(uv > 0); /* the unit ran the other method: its barycentrics come from the edge functions */
        CHECK(differ <= n / 20);
        CHECK(res[1].run_cycles >= res[0].run_cycles);
        render_result_free(&res[0]);
        render_result_free(&res[1]);
    }
    tm3drv_close(d);
    hier_image_free(&h);
    mesh_free(&s.m);
}

TM3_TEST(isect_wt_scenes_bit_exact)
{
    static const char *const names[] = {"landscape-a", "landscape-b", "rainstorm", "sphere", "tm3-model"};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) scene_wt_matches_reference(names[i], 24);
}

/* Brute force on FPGA 0 with one credit (the jig waits for every result): each
 * pixel equals render_reference_pixel_method, and the run takes exactly 2 cycles
 * more per ray group than the paper method's - the two extra hit stages. */
TM3_TEST(isect_wt_brute_force_timing)
{
    struct scene_setup s;
    scene_view("sphere", 21, 12, &s);
    char err[512];
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(&s.m, (const double(*)[3])s.v.eye, 1, co.fill);
    struct scene_image img;
    if (scene_compile(&s.m, &co, &img, err, sizeof err) != 0) TM3_FAIL("compile: %s", err);
    struct tm3_camera cam;
    if (render_camera(&img.world, &s.v, &cam, err, sizeof err) != 0) TM3_FAIL("camera: %s", err);
    tm3drv *d = tm3test_embedded(20000);
    struct render_result res[2];
    for (uint32_t method = 0; method <= 1; method++) {
        struct render_opts o = render_opts_default();
        o.isect_method = method;
        o.credits = 1;
        if (render_run(d, &img, &cam, &o, &res[method], err, sizeof err) != 0) TM3_FAIL("render_run: %s", err);
    }
    uint64_t groups = (21 * 12 + 2) / 3, hits = 0;
    for (uint32_t y = 0; y < cam.height; y++)
        for (uint32_t x = 0; x < cam.width; x++) {
            struct tm3_hit ref;
            render_reference_pixel_method(&img, &cam, NULL, TM3_METHOD_WATERTIGHT, x, y, &ref);
            const struct tm3_hit *b = &res[1].hits[y * cam.width + x];
            if (memcmp(b, &ref, sizeof ref))
                TM3_FAIL("pixel (%u,%u): board hit=%u tri=%u t=%u, reference hit=%u tri=%u t=%u", x, y, b->hit,
                         b->tri_id, b->t, ref.hit, ref.tri_id, ref.t);
            hits += ref.hit;
        }
    CHECK(hits > 0);
    printf("jig cycles %llu watertight, %llu paper, %llu groups\n", (unsigned long long)res[1].jig_cycles,
           (unsigned long long)res[0].jig_cycles, (unsigned long long)groups);
    CHECK_EQ_U64(res[1].jig_cycles, res[0].jig_cycles + 2 * groups);
    CHECK_EQ_U64(res[1].isect_tests, res[0].isect_tests);
    /* the unit refuses what it cannot model */
    struct render_opts o = render_opts_default();
    o.isect_method = TM3_METHOD_WATERTIGHT;
    o.fidelity = TM3_FIDELITY_CYCLE;
    struct render_result bad;
    CHECK(render_run(d, &img, &cam, &o, &bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "no cycle-stepped model");
    o.fidelity = TM3_FIDELITY_FAST;
    o.isect_method = 2;
    CHECK(render_run(d, &img, &cam, &o, &bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "intersection method 2");
    render_result_free(&res[0]);
    render_result_free(&res[1]);
    tm3drv_close(d);
    scene_image_free(&img);
    mesh_free(&s.m);
}

/* tm3 render --method: a clear usage error for anything else, the method and its
 * latency in the stats and the summary, the default the paper's. */
TM3_TEST(isect_wt_cli)
{
    char cmd[2048], out[16384];
    const char *bin = tm3test_bindir(), *js = tm3test_tmp_path("wt.json");
    snprintf(cmd, sizeof cmd, "%s/tm3 render sphere -W 8 -H 8 --method bogus 2>&1", bin);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 2);
    CHECK_STR_CONTAINS(out, "--method 'bogus': expected paper or watertight");
    snprintf(cmd, sizeof cmd, "%s/tm3 render sphere -W 8 -H 8 --method 2>&1", bin);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 2);
    CHECK_STR_CONTAINS(out, "expected paper or watertight");
    snprintf(cmd, sizeof cmd, "%s/tm3 render sphere -W 8 -H 8 --method watertight --fidelity cycle 2>&1", bin);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 2);
    CHECK_STR_CONTAINS(out, "no cycle-stepped model");
    snprintf(cmd, sizeof cmd, "%s/tm3 render sphere -W 12 -H 12 --method watertight --stats %s 2>&1 && cat %s", bin,
             js, js);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "watertight intersection method");
    CHECK_STR_CONTAINS(out, "\"method\":\"watertight\",\"isect_latency\":40");
    snprintf(cmd, sizeof cmd, "%s/tm3 render sphere -W 12 -H 12 --div-bits 20 --stats %s 2>&1 && cat %s", bin, js,
             js);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "\"method\":\"paper\",\"isect_latency\":27");
    snprintf(cmd, sizeof cmd, "%s/tm3 render --help 2>&1", bin);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "--method paper|watertight");
}
