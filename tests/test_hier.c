/*
 * test_hier.c - the bounding hierarchy unit (chip 1) between the jig (chip 2) and
 * the intersection unit (chip 0), through the real processes and protocol.  Each
 * pixel must equal the host's software traversal (hier_trace_ref) under the same
 * rule, the exact rule must find what brute force finds, the unit's counters must
 * equal the reference's counts, and two controllers must beat one.  A narrower
 * divider (render_opts.isect_div_bits) must match the reference with the same
 * widths and save cycles.
 */
#include "tm3test.h"

#include <stdlib.h>

#include "hier_build.h"
#include "render.h"
#include "render_hier.h"
#include "scenes.h"

struct hier_run {
    struct tm3_hit *hits;
    uint64_t cycles;
    uint64_t hs[TM3_HS_COUNT];
    struct render_result r;
};

/* n small random triangles in the unit cube. */
static void random_mesh(struct mesh *m, uint32_t n, uint64_t seed) { tm3test_random_mesh(m, n, seed, 0.02, 0.1); }

/* A view of the mesh from 0.9 of its longest side away along -z. */
static struct render_view front_view(const struct mesh *m, uint32_t w, uint32_t h)
{
    double lo[3], hi[3], c[3], side = 0;
    mesh_bounds(m, lo, hi);
    for (int k = 0; k < 3; k++) {
        c[k] = (lo[k] + hi[k]) / 2;
        if (hi[k] - lo[k] > side) side = hi[k] - lo[k];
    }
    struct render_view v = {{c[0] + 0.2 * side, c[1] + 0.3 * side, c[2] - 0.85 * side}, {c[0], c[1], c[2]},
                            {0, 1, 0}, 50, w, h};
    return v;
}

/* Trace the whole image through jig -> hierarchy -> isect with the render path's
 * hooks (render_hier_attach); tile_rows 0 = one tile. */
static void board_trace_div(tm3drv *d, const struct hier_image *h, const struct tm3_camera *cam, uint32_t traversal,
                            uint32_t controllers, uint32_t fidelity, uint32_t tile_rows, uint32_t div_bits,
                            struct hier_run *out)
{
    char err[512];
    struct render_opts o = render_opts_default();
    o.fidelity = fidelity;
    o.tile_rows = tile_rows;
    o.isect_div_bits = div_bits;
    struct render_hier rh;
    if (render_hier_attach(&rh, h, traversal, controllers, &o, err, sizeof err) != 0)
        TM3_FAIL("render_hier_attach: %s", err);
    if (render_run(d, &h->geometry, cam, &o, &out->r, err, sizeof err) != 0) TM3_FAIL("render_run: %s", err);
    CHECK(out->r.have_isect_stats && out->r.have_node_tests && out->r.have_triangle_tests);
    out->hits = out->r.hits;
    out->cycles = out->r.run_cycles;
    memcpy(out->hs, rh.stats, sizeof out->hs);
}

static void board_trace(tm3drv *d, const struct hier_image *h, const struct tm3_camera *cam, uint32_t traversal,
                        uint32_t controllers, uint32_t fidelity, uint32_t tile_rows, struct hier_run *out)
{
    board_trace_div(d, h, cam, traversal, controllers, fidelity, tile_rows, 0, out);
}

/* The host reference over the same groups the jig forms: 3 consecutive pixels. */
static void reference_trace(const struct hier_image *h, const struct tm3_camera *cam, const struct isect_widths *w,
                            int exact, struct tm3_hit *hits, struct hier_trace_counts *total)
{
    size_t n = (size_t)cam->width * cam->height;
    memset(total, 0, sizeof *total);
    for (size_t k = 0; k < n; k += 3) {
        struct tm3_ray rays[3];
        unsigned nr = 0;
        for (; nr < 3 && k + nr < n; nr++) {
            uint32_t p = (uint32_t)(k + nr);
            CHECK(tm3_camera_ray(cam, p % cam->width, p / cam->width, &rays[nr]) == 0);
        }
        struct tm3_hit out[3];
        CHECK(hier_trace_ref_widths(h, w, rays, nr, exact, out, total) == 0);
        for (unsigned r = 0; r < nr; r++) hits[k + r] = out[r];
    }
}

static void build(const struct mesh *m, const struct render_view *v, struct hier_image *h)
{
    char err[512];
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(m, (const double(*)[3])v->eye, 1, co.fill);
    struct hier_opts ho = hier_opts_default();
    if (hier_build(m, &co, &ho, h, err, sizeof err) != 0) TM3_FAIL("hier_build: %s", err);
}

/* build, and the board's camera for v in the built world. */
static void build_with_camera(const struct mesh *m, const struct render_view *v, struct hier_image *h,
                              struct tm3_camera *cam)
{
    char err[256];
    build(m, v, h);
    if (render_camera(&h->geometry.world, v, cam, err, sizeof err) != 0) TM3_FAIL("camera: %s", err);
}

static tm3drv *embedded(void) { return tm3test_embedded(10000); }

/* Board == software traversal, bit for bit and count for count, under both rules,
 * with a divider of div_bits quotient bits (0: the paper's 31). */
static void unit_matches_reference_div(const struct mesh *m, const struct render_view *v, uint32_t fidelity,
                                       uint32_t tile_rows, uint32_t div_bits)
{
    struct isect_widths w = isect_widths_divider(div_bits ? div_bits : ISECT_DIV_CYCLES);
    struct hier_image h;
    struct tm3_camera cam;
    build_with_camera(m, v, &h, &cam);
    tm3drv *d = embedded();
    size_t n = (size_t)v->width * v->height;
    struct tm3_hit *ref = calloc(n, sizeof *ref);
    CHECK(ref != NULL);
    for (int exact = 0; exact <= 1; exact++) {
        struct hier_run r;
        struct hier_trace_counts c;
        board_trace_div(d, &h, &cam, exact ? TM3_TRAVERSAL_EXACT : TM3_TRAVERSAL_PAPER, 2, fidelity, tile_rows,
                        div_bits, &r);
        reference_trace(&h, &cam, &w, exact, ref, &c);
        size_t hits = 0;
        for (size_t i = 0; i < n; i++) {
            if (memcmp(&r.hits[i], &ref[i], sizeof ref[i]))
                TM3_FAIL("%s rule, pixel %zu: board hit=%u tri=%u t=%u, reference hit=%u tri=%u t=%u",
                         exact ? "exact" : "paper", i, r.hits[i].hit, r.hits[i].tri_id, r.hits[i].t, ref[i].hit,
                         ref[i].tri_id, ref[i].t);
            hits += ref[i].hit;
        }
        CHECK(hits > n / 20);
        CHECK_EQ_U64(r.hs[TM3_HS_GROUPS], (n + 2) / 3);
        CHECK_EQ_U64(r.hs[TM3_HS_REQUESTS], c.requests);
        CHECK_EQ_U64(r.hs[TM3_HS_NODE_TESTS], c.node_tests);
        CHECK_EQ_U64(r.hs[TM3_HS_LEAF_TESTS], c.leaf_tests);
        CHECK_EQ_U64(r.hs[TM3_HS_TRI_TESTS], c.tri_tests);
        CHECK_EQ_U64(r.r.isect_requests, c.requests);
        CHECK_EQ_U64(r.r.isect_records, c.tri_tests + TM3_HIER_BOX_QUADS * c.node_tests);
        CHECK_EQ_U64(r.r.node_tests, 3 * c.node_tests);
        CHECK_EQ_U64(r.r.triangle_tests, 3 * c.tri_tests);
        /* Exact rule: the nearest triangle of all, as brute force finds it. */
        if (exact)
            for (size_t i = 0; i < n; i += 7) {
                struct tm3_hit bf;
                render_reference_pixel(&h.geometry, &cam, &w, (uint32_t)(i % v->width), (uint32_t)(i / v->width), &bf);
                if (bf.hit != r.hits[i].hit || (bf.hit && bf.t != r.hits[i].t))
                    TM3_FAIL("exact rule, pixel %zu: hierarchy t=%u hit=%u, brute force t=%u hit=%u", i,
                             r.hits[i].t, r.hits[i].hit, bf.t, bf.hit);
            }
        printf("%s rule: %zu of %zu pixels hit, %llu cycles, %llu requests\n", exact ? "exact" : "paper", hits, n,
               (unsigned long long)r.cycles, (unsigned long long)c.requests);
        render_result_free(&r.r);
    }
    free(ref);
    tm3drv_close(d);
    hier_image_free(&h);
}

static void unit_matches_reference(const struct mesh *m, const struct render_view *v, uint32_t fidelity,
                                   uint32_t tile_rows)
{
    unit_matches_reference_div(m, v, fidelity, tile_rows, 0);
}

TM3_TEST(hier_unit_random_mesh)
{
    struct mesh m;
    random_mesh(&m, 700, 11);
    struct render_view v = front_view(&m, 36, 30);
    unit_matches_reference(&m, &v, TM3_FIDELITY_FAST, 0);
    unit_matches_reference(&m, &v, TM3_FIDELITY_CYCLE, 7); /* five tiles: counters summed */
    mesh_free(&m);
}

/* A built-in scene at w x h through its own camera. */
static void scene_matches_reference(const char *name, uint32_t w, uint32_t h)
{
    struct mesh m;
    struct scene_camera sc;
    char err[256];
    if (scene_build(name, &m, &sc, err, sizeof err) != 0) TM3_FAIL("%s", err);
    struct render_view v = tm3test_scene_view(&sc, w, h);
    unit_matches_reference(&m, &v, TM3_FIDELITY_FAST, 0);
    mesh_free(&m);
}

TM3_TEST(hier_unit_sphere_scene) { scene_matches_reference("sphere", 40, 40); }

/* Boxy, overlapping leaves: where the paper and exact rules differ most. */
TM3_TEST(hier_unit_tm3_model_scene) { scene_matches_reference("tm3-model", 48, 48); }

/* The loose hierarchy of scattered raindrops. */
TM3_TEST(hier_unit_rainstorm_scene) { scene_matches_reference("rainstorm", 32, 32); }

/* Two controllers share the pipeline: fewer cycles, token hand-overs, same image;
 * and runs are deterministic. */
TM3_TEST(hier_two_controllers)
{
    struct mesh m;
    random_mesh(&m, 700, 5);
    struct render_view v = front_view(&m, 30, 24);
    struct hier_image h;
    struct tm3_camera cam;
    build_with_camera(&m, &v, &h, &cam);
    tm3drv *d = embedded();
    struct hier_run one, two, again;
    board_trace(d, &h, &cam, TM3_TRAVERSAL_PAPER, 1, TM3_FIDELITY_FAST, 0, &one);
    board_trace(d, &h, &cam, TM3_TRAVERSAL_PAPER, 2, TM3_FIDELITY_FAST, 0, &two);
    board_trace(d, &h, &cam, TM3_TRAVERSAL_PAPER, 2, TM3_FIDELITY_FAST, 0, &again);
    size_t n = (size_t)v.width * v.height;
    CHECK(memcmp(one.hits, two.hits, n * sizeof *one.hits) == 0);
    CHECK(memcmp(two.hits, again.hits, n * sizeof *two.hits) == 0);
    CHECK_EQ_U64(two.cycles, again.cycles);
    CHECK_EQ_U64(one.hs[TM3_HS_HANDOVERS], 0);
    CHECK(two.hs[TM3_HS_HANDOVERS] > 0);
    CHECK(two.cycles < one.cycles);
    double u1 = (double)one.r.isect_busy_cycles / (double)one.cycles;
    double u2 = (double)two.r.isect_busy_cycles / (double)two.cycles;
    printf("datapath utilisation: one controller %.3f, two %.3f; cycles %llu vs %llu; %llu hand-overs\n", u1, u2,
           (unsigned long long)one.cycles, (unsigned long long)two.cycles,
           (unsigned long long)two.hs[TM3_HS_HANDOVERS]);
    CHECK(u2 > u1);
    render_result_free(&one.r);
    render_result_free(&two.r);
    render_result_free(&again.r);
    tm3drv_close(d);
    hier_image_free(&h);
    mesh_free(&m);
}

/* A 16- or 20-bit divider: still bit for bit the software traversal with the same
 * widths, in both fidelities; with one controller every leaf waits for its
 * results, so the 15 cycles the divider saves show in the count. */
TM3_TEST(hier_unit_narrow_divider)
{
    struct mesh m;
    random_mesh(&m, 700, 11);
    struct render_view v = front_view(&m, 36, 30);
    unit_matches_reference_div(&m, &v, TM3_FIDELITY_FAST, 0, 16);
    unit_matches_reference_div(&m, &v, TM3_FIDELITY_CYCLE, 7, 20);
    struct hier_image h;
    struct tm3_camera cam;
    build_with_camera(&m, &v, &h, &cam);
    tm3drv *d = embedded();
    struct hier_run full, narrow;
    board_trace_div(d, &h, &cam, TM3_TRAVERSAL_EXACT, 1, TM3_FIDELITY_FAST, 0, 0, &full);
    board_trace_div(d, &h, &cam, TM3_TRAVERSAL_EXACT, 1, TM3_FIDELITY_FAST, 0, 16, &narrow);
    printf("one controller, exact rule: %llu cycles with a 31-bit divider, %llu with 16 bits\n",
           (unsigned long long)full.cycles, (unsigned long long)narrow.cycles);
    CHECK(narrow.cycles < full.cycles);
    render_result_free(&full.r);
    render_result_free(&narrow.r);
    tm3drv_close(d);
    hier_image_free(&h);
    mesh_free(&m);
}
