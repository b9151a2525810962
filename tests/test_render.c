/*
 * test_render.c - renders through the real board processes and protocol: the jig
 * (chip 2) sends eye rays to the intersection unit (chip 0), which tests them
 * against every triangle.  Every pixel must equal the host's bit-exact reference,
 * the cycle-stepped and fast fidelities must agree on bits and cycles, and the
 * cycle count must follow the timing model.
 */
#include "tm3test.h"

#include <math.h>
#include <stdlib.h>

#include "isect.h"
#include "mesh.h"
#include "render.h"
#include "scene_compile.h"

static uint64_t rng(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static double unit(uint64_t *s) { return (double)(rng(s) >> 11) / 9007199254740992.0; }

/* n random triangles in the unit cube, sizes ~0.15 .. 0.6. */
static void random_mesh(struct mesh *m, uint32_t n, uint64_t seed)
{
    char err[256];
    CHECK(mesh_alloc(m, 3 * n, n, 0, err, sizeof err) == 0);
    uint64_t s = seed;
    for (uint32_t t = 0; t < n; t++) {
        double c[3] = {unit(&s), unit(&s), unit(&s)}, size = 0.15 + 0.45 * unit(&s);
        for (int v = 0; v < 3; v++) {
            for (int k = 0; k < 3; k++) m->verts[3 * t + v][k] = (float)(c[k] + size * (unit(&s) - 0.5));
            m->tris[t][v] = 3 * t + (uint32_t)v;
        }
    }
}

static tm3drv *embedded(void)
{
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), 10000, err, sizeof err);
    if (!d) TM3_FAIL("embedded board: %s", err);
    return d;
}

static struct mesh last_mesh;       /* the float mesh of the last setup, for the double reference */
static struct render_view last_view;

static void setup(struct scene_image *img, struct tm3_camera *cam, uint32_t ntris, uint32_t w, uint32_t h)
{
    struct mesh m;
    char err[256];
    random_mesh(&m, ntris, 7);
    struct scene_opts o = scene_opts_default();
    if (scene_compile(&m, &o, img, err, sizeof err) != 0) TM3_FAIL("compile: %s", err);
    /* Look down +z at the middle from 0.9 of the longest side away: inside the world. */
    double lo[3], hi[3], c[3], side = 0;
    mesh_bounds(&m, lo, hi);
    last_mesh = m;
    for (int k = 0; k < 3; k++) {
        c[k] = (lo[k] + hi[k]) / 2;
        if (hi[k] - lo[k] > side) side = hi[k] - lo[k];
    }
    struct render_view v = {{c[0], c[1], c[2] - 0.9 * side}, {c[0], c[1], c[2]}, {0, 1, 0}, 60, w, h};
    if (render_camera(&img->world, &v, cam, err, sizeof err) != 0) TM3_FAIL("camera: %s", err);
    last_view = v;
}

static void render_or_fail(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam, uint32_t fidelity,
                           uint32_t credits, struct render_result *r)
{
    char err[512];
    struct render_opts o = render_opts_default();
    o.fidelity = fidelity;
    o.credits = credits;
    if (render_run(d, img, cam, &o, r, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
}

/* Every pixel equals the host reference, in both fidelities, with equal cycles. */
TM3_TEST(render_brute_force_bit_exact)
{
    struct scene_image img;
    struct tm3_camera cam;
    setup(&img, &cam, 60, 40, 30);
    tm3drv *d = embedded();
    struct render_result cyc, fast;
    render_or_fail(d, &img, &cam, TM3_FIDELITY_CYCLE, 2, &cyc);
    render_or_fail(d, &img, &cam, TM3_FIDELITY_FAST, 2, &fast);
    CHECK_EQ_U64(cyc.run_cycles, fast.run_cycles);
    CHECK_EQ_U64(cyc.jig_cycles, fast.jig_cycles);
    uint32_t hits = 0, differ = 0;
    for (uint32_t y = 0; y < cam.height; y++)
        for (uint32_t x = 0; x < cam.width; x++) {
            struct tm3_hit ref;
            render_reference_pixel(&img, &cam, x, y, &ref);
            size_t i = (size_t)y * cam.width + x;
            const struct tm3_hit *a = &cyc.hits[i], *b = &fast.hits[i];
            if (memcmp(a, &ref, sizeof ref) || memcmp(b, &ref, sizeof ref))
                TM3_FAIL("pixel (%u,%u): cycle hit=%u tri=%u t=%u, fast hit=%u tri=%u t=%u, reference hit=%u tri=%u t=%u",
                         x, y, a->hit, a->tri_id, a->t, b->hit, b->tri_id, b->t, ref.hit, ref.tri_id, ref.t);
            hits += ref.hit;
            uint32_t dbl = render_reference_double(&last_mesh, &last_view, x, y, NULL);
            if ((dbl == UINT32_MAX ? 0 : 1) != ref.hit || (ref.hit && dbl != ref.tri_id)) differ++;
        }
    /* The scene is in view: a good share of pixels hit, not all. */
    printf("%u of %u pixels hit; %u differ from the double-precision reference\n", hits, cam.width * cam.height,
           differ);
    /* Quantisation moves edges by a fraction of a pixel: only edge pixels may differ. */
    CHECK(differ <= cam.width * cam.height / 50);
    CHECK(hits > cam.width * cam.height / 10 && hits < cam.width * cam.height);
    free(cyc.hits);
    free(fast.hits);
    tm3drv_close(d);
    scene_image_free(&img);
}

/* Timing model: with one credit the jig and the unit alternate, so each group costs
 * request wire time + latency + unit time + result wire time + latency + 1. */
TM3_TEST(render_brute_force_cycle_model)
{
    struct scene_image img;
    struct tm3_camera cam;
    const uint32_t ntris = 25;
    setup(&img, &cam, ntris, 9, 2); /* 18 pixels: 6 groups of 3 */
    tm3drv *d = embedded();
    struct render_result r1, r2;
    render_or_fail(d, &img, &cam, TM3_FIDELITY_FAST, 1, &r1);
    uint64_t req_beats = 11, res_beats = 7, lat = 4; /* 704 and 448 bits on 64-bit links */
    uint64_t group = (req_beats - 1 + lat) + ISECT_GROUP_CYCLES(ntris) + (res_beats - 1 + lat);
    /* First group starts at cycle 3 (generator); each next one goes out when the
     * previous result has arrived. */
    uint64_t groups = 6;
    CHECK_EQ_U64(r1.jig_cycles, groups * group + (groups - 1) * 0 + 1);
    /* Two credits overlap the second group's trip with the first's work. */
    render_or_fail(d, &img, &cam, TM3_FIDELITY_FAST, 2, &r2);
    CHECK(r2.jig_cycles < r1.jig_cycles);
    for (size_t i = 0; i < 18; i++) CHECK(memcmp(&r1.hits[i], &r2.hits[i], sizeof r1.hits[i]) == 0);
    free(r1.hits);
    free(r2.hits);
    tm3drv_close(d);
    scene_image_free(&img);
}

/* An image taller than one tile is traced in several runs and still matches. */
TM3_TEST(render_tiles)
{
    struct scene_image img;
    struct tm3_camera cam;
    setup(&img, &cam, 4, 1000, 140); /* 140,000 pixels > one tile's 130,816 */
    tm3drv *d = embedded();
    struct render_result r;
    render_or_fail(d, &img, &cam, TM3_FIDELITY_FAST, 4, &r);
    CHECK_EQ_U64(r.tiles, 2);
    for (uint32_t y = 0; y < cam.height; y += 13)
        for (uint32_t x = 0; x < cam.width; x += 17) {
            struct tm3_hit ref;
            render_reference_pixel(&img, &cam, x, y, &ref);
            CHECK(memcmp(&r.hits[(size_t)y * cam.width + x], &ref, sizeof ref) == 0);
        }
    free(r.hits);
    tm3drv_close(d);
    scene_image_free(&img);
}
