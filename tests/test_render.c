/*
 * test_render.c - renders through the real board processes and protocol: the jig
 * (chip 2) sends eye rays to the intersection unit (chip 0), which tests them
 * against every triangle.  Every pixel must equal the host's bit-exact reference,
 * the cycle-stepped and fast fidelities must agree on bits and cycles, and the
 * cycle count must follow the timing model.  With a shading table the shader
 * (chip 3) must give the host's RGB bit for bit, in any tiling, on the cycle its
 * timing model says, and stop the run on a bad table or parameter.
 */
#include "tm3test.h"

#include <fcntl.h>
#include <math.h>
#include <stdlib.h>

#include "isect.h"
#include "mesh.h"
#include "render.h"
#include "scene_compile.h"

/* n random triangles in the unit cube, sizes ~0.15 .. 0.6. */
static void random_mesh(struct mesh *m, uint32_t n, uint64_t seed) { tm3test_random_mesh(m, n, seed, 0.15, 0.45); }

static tm3drv *embedded(void) { return tm3test_embedded(10000); }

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
            render_reference_pixel(&img, &cam, NULL, x, y, &ref);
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

static void render_opts_or_fail(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam,
                                const struct render_opts *o, struct render_result *r)
{
    char err[512];
    if (render_run(d, img, cam, o, r, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
}

/* Number formats (docs/datapath.md §8).  Ray directions of dir_bits significant
 * bits: every ray the jig makes has the low bits clear, the image still equals
 * the host reference for the same camera, and it is another image.  A narrower
 * divider: bit-exact with the reference of the same widths in both fidelities,
 * and the timing model's 31 - n cycles fewer per ray group. */
TM3_TEST(render_number_formats)
{
    struct scene_image img;
    struct tm3_camera cam;
    setup(&img, &cam, 60, 40, 30);
    tm3drv *d = embedded();
    size_t n = (size_t)cam.width * cam.height;
    struct render_result full, coarse;
    render_or_fail(d, &img, &cam, TM3_FIDELITY_FAST, 2, &full);
    struct tm3_camera cam8 = cam;
    cam8.dir_bits = 8;
    render_or_fail(d, &img, &cam8, TM3_FIDELITY_FAST, 2, &coarse);
    size_t differ = 0;
    for (uint32_t y = 0; y < cam.height; y++)
        for (uint32_t x = 0; x < cam.width; x++) {
            struct tm3_ray r16, r8;
            CHECK(tm3_camera_ray(&cam, x, y, &r16) == 0);
            CHECK(tm3_camera_ray(&cam8, x, y, &r8) == 0);
            for (int k = 0; k < 3; k++) {
                CHECK((r8.d[k] < 0 ? -r8.d[k] : r8.d[k]) % 256 == 0);
                CHECK(abs(r8.d[k] - r16.d[k]) < 256); /* truncated towards zero */
            }
            struct tm3_hit ref;
            render_reference_pixel(&img, &cam8, NULL, x, y, &ref);
            size_t i = (size_t)y * cam.width + x;
            if (memcmp(&coarse.hits[i], &ref, sizeof ref))
                TM3_FAIL("dir_bits 8, pixel (%u,%u): board tri=%u t=%u, reference tri=%u t=%u", x, y,
                         coarse.hits[i].tri_id, coarse.hits[i].t, ref.tri_id, ref.t);
            differ += memcmp(&coarse.hits[i], &full.hits[i], sizeof ref) != 0;
        }
    printf("8-bit ray directions: %zu of %zu pixels differ from the 16-bit render\n", differ, n);
    CHECK(differ > 0);
    CHECK_EQ_U64(coarse.jig_cycles, full.jig_cycles); /* brute force: the same work per ray */
    render_result_free(&coarse);

    struct isect_widths w20 = isect_widths_divider(20);
    struct render_opts o = render_opts_default();
    o.isect_div_bits = 20;
    struct render_result cyc, fast;
    o.fidelity = TM3_FIDELITY_CYCLE;
    render_opts_or_fail(d, &img, &cam, &o, &cyc);
    o.fidelity = TM3_FIDELITY_FAST;
    render_opts_or_fail(d, &img, &cam, &o, &fast);
    CHECK_EQ_U64(cyc.jig_cycles, fast.jig_cycles);
    CHECK(fast.jig_cycles < full.jig_cycles);
    for (uint32_t y = 0; y < cam.height; y++)
        for (uint32_t x = 0; x < cam.width; x++) {
            struct tm3_hit ref;
            render_reference_pixel(&img, &cam, &w20, x, y, &ref);
            size_t i = (size_t)y * cam.width + x;
            CHECK(memcmp(&cyc.hits[i], &ref, sizeof ref) == 0);
            CHECK(memcmp(&fast.hits[i], &ref, sizeof ref) == 0);
            CHECK_EQ_U64(ref.t & 0x7ffu, 0); /* 11 quotient bits fewer */
        }
    render_result_free(&cyc);
    render_result_free(&fast);
    render_result_free(&full);

    /* the timing model with one credit (render_brute_force_cycle_model) */
    struct scene_image small;
    struct tm3_camera scam;
    const uint32_t ntris = 25;
    scene_image_free(&img);
    mesh_free(&last_mesh);
    setup(&small, &scam, ntris, 9, 2);
    struct isect_widths w16 = isect_widths_divider(16);
    o = render_opts_default();
    o.credits = 1;
    o.isect_div_bits = 16;
    struct render_result r1;
    render_opts_or_fail(d, &small, &scam, &o, &r1);
    uint64_t group = (11 - 1 + 4) + isect_group_cycles(&w16, ntris) + (7 - 1 + 4);
    CHECK_EQ_U64(r1.jig_cycles, 6 * group + 1);
    render_result_free(&r1);

    /* out-of-range formats are refused before anything is loaded; the jig and the
     * unit check them again (protocol: every role validates its parameters) */
    char err[512];
    struct render_result bad;
    struct tm3_camera cbad = scam;
    cbad.dir_bits = 17;
    CHECK(render_run(d, &small, &cbad, &o, &bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "direction bits 17");
    o.isect_div_bits = 32;
    CHECK(render_run(d, &small, &scam, &o, &bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "divider of 32");
    uint64_t w[TM3_CAMERA_WORDS];
    struct tm3_camera back;
    tm3_camera_pack(&scam, w);
    CHECK_EQ_U64(w[13], 0); /* 16 bits: the word a 13-word record left 0 */
    CHECK(tm3_camera_unpack(w, &back) == 0);
    CHECK_EQ_U64(back.dir_bits, TM3_DIR_BITS);
    w[13] = TM3_CAMERA_DIR_BITS_MIN - 1;
    CHECK(tm3_camera_unpack(w, &back) != 0);
    w[13] = TM3_CAMERA_DIR_BITS_MIN;
    CHECK(tm3_camera_unpack(w, &back) == 0);
    CHECK_EQ_U64(back.dir_bits, TM3_CAMERA_DIR_BITS_MIN);
    tm3drv_close(d);
    scene_image_free(&small);
    mesh_free(&last_mesh);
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
            render_reference_pixel(&img, &cam, NULL, x, y, &ref);
            CHECK(memcmp(&r.hits[(size_t)y * cam.width + x], &ref, sizeof ref) == 0);
        }
    free(r.hits);
    tm3drv_close(d);
    scene_image_free(&img);
}

/* ---- the shader (chip 3, our extension) ------------------------------------------- */

/* Give last_mesh a random colour per triangle, so every channel of the rule is exercised. */
static void colour_last_mesh(uint64_t seed)
{
    uint64_t s = seed;
    last_mesh.colors = malloc((size_t)last_mesh.ntris * sizeof *last_mesh.colors);
    CHECK(last_mesh.colors);
    for (uint32_t t = 0; t < last_mesh.ntris; t++)
        for (int i = 0; i < 3; i++) last_mesh.colors[t][i] = (float)tm3test_unit(&s);
}

static void shade_table_or_fail(const struct scene_image *img, struct render_shade_table *t)
{
    char err[256];
    if (render_shade_table_build(&last_mesh, NULL, img->stats.triangles, RENDER_DEFAULT_RGB, t, err, sizeof err))
        TM3_FAIL("shading table: %s", err);
}

/* Shaded render options for the last view. */
static struct render_opts shaded_opts(const struct render_shade_table *t)
{
    struct render_opts o = render_opts_default();
    double l[3];
    render_default_light(&last_view, l);
    CHECK(render_light_pack(l, &o.light) == 0);
    o.shade = t;
    return o;
}

/* The 60x40 setup (30 triangles) with its mesh coloured from seed, and its
 * shading table. */
static void coloured_setup(struct scene_image *img, struct tm3_camera *cam, struct render_shade_table *t,
                           uint64_t seed)
{
    setup(img, cam, 60, 40, 30);
    colour_last_mesh(seed);
    shade_table_or_fail(img, t);
}

/* The shader's RGB is the host's recomputation for every pixel, bit for bit; with
 * full ambient a hit pixel is exactly its record's colour, a miss the background. */
TM3_TEST(render_shader_bit_exact)
{
    struct scene_image img;
    struct tm3_camera cam;
    struct render_shade_table t;
    coloured_setup(&img, &cam, &t, 11);
    tm3drv *d = embedded();
    char err[512];
    for (int pass = 0; pass < 3; pass++) {
        struct render_opts o = shaded_opts(&t);
        o.ambient = pass == 0 ? RENDER_DEFAULT_AMBIENT : pass == 1 ? 0 : TM3_SHADE_AMBIENT_MAX;
        o.background = pass == 2 ? 0x123456 : RENDER_DEFAULT_BACKGROUND;
        o.fidelity = pass == 1 ? TM3_FIDELITY_CYCLE : TM3_FIDELITY_FAST;
        struct render_result r;
        if (render_run(d, &img, &cam, &o, &r, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
        CHECK(r.rgb != NULL);
        uint64_t hits = 0;
        for (uint32_t y = 0; y < cam.height; y++)
            for (uint32_t x = 0; x < cam.width; x++) {
                size_t i = (size_t)y * cam.width + x;
                uint8_t want[3];
                render_shade_reference(&t, &r.hits[i], o.light, o.ambient, o.background, want);
                if (memcmp(&r.rgb[3 * i], want, 3))
                    TM3_FAIL("pass %d pixel (%u,%u) hit %u tri %u: shader %02x%02x%02x, host %02x%02x%02x", pass, x, y,
                             r.hits[i].hit, r.hits[i].tri_id, r.rgb[3 * i], r.rgb[3 * i + 1], r.rgb[3 * i + 2],
                             want[0], want[1], want[2]);
                hits += r.hits[i].hit;
                if (!r.hits[i].hit) {
                    CHECK(r.rgb[3 * i] == (uint8_t)(o.background >> 16) && r.rgb[3 * i + 2] == (uint8_t)o.background);
                } else if (pass == 2) {
                    struct tm3_shade_rec rec;
                    CHECK(tm3_shade_rec_unpack(tm3_get_le64(t.bytes + 8 * ((size_t)r.hits[i].tri_id + 1)), &rec) == 0);
                    CHECK(memcmp(&r.rgb[3 * i], rec.rgb, 3) == 0);
                }
            }
        CHECK_EQ_U64(r.shaded_hits, hits);
        CHECK(hits > 0 && hits < (uint64_t)cam.width * cam.height);
        render_result_free(&r);
    }
    tm3drv_close(d);
    render_shade_table_free(&t);
    scene_image_free(&img);
    mesh_free(&last_mesh);
}

/* Small tiles give the same image, pixel for pixel, as one tile. */
TM3_TEST(render_shader_tiles)
{
    struct scene_image img;
    struct tm3_camera cam;
    struct render_shade_table t;
    coloured_setup(&img, &cam, &t, 12);
    tm3drv *d = embedded();
    char err[512];
    static const uint32_t rows[] = {0, 1, 7};
    static const uint32_t tiles[] = {1, 30, 5};
    struct render_result r[3];
    for (int k = 0; k < 3; k++) {
        struct render_opts o = shaded_opts(&t);
        o.tile_rows = rows[k];
        if (render_run(d, &img, &cam, &o, &r[k], err, sizeof err) != 0) TM3_FAIL("render: %s", err);
        CHECK_EQ_U64(r[k].tiles, tiles[k]);
        if (k) {
            CHECK(memcmp(r[k].rgb, r[0].rgb, (size_t)cam.width * cam.height * 3) == 0);
            CHECK(memcmp(r[k].hits, r[0].hits, (size_t)cam.width * cam.height * sizeof *r[0].hits) == 0);
            CHECK_EQ_U64(r[k].shaded_hits, r[0].shaded_hits);
        }
    }
    for (int k = 0; k < 3; k++) render_result_free(&r[k]);
    tm3drv_close(d);
    render_shade_table_free(&t);
    scene_image_free(&img);
    mesh_free(&last_mesh);
}

/* Shader timing (docs/render.md): the jig's count is unchanged; the run ends at
 * the last pixel's write: SHADE wire time (7 beats - 1 + latency 4) after the last
 * result, then 1 + w cycles per pixel (w = SRAM words its 3 bytes touch) and the
 * last pixel's write LATENCY - 2 + w after its issue. */
TM3_TEST(render_shader_cycle_model)
{
    static const struct { uint32_t w, h; uint64_t tail; } shapes[] = {
        /* 18 pixels: last group 15, 16, 17 (one word each): issue +0, +2, +4, done +4 + 6 - 2 + 1 */
        {9, 2, 10 + 9},
        /* 14 pixels: last group 12 (one word), 13 (bytes 39..41, two words): issue +0, +2, done +2 + 6 - 2 + 2 */
        {7, 2, 10 + 8},
    };
    for (size_t k = 0; k < sizeof shapes / sizeof shapes[0]; k++) {
        struct scene_image img;
        struct tm3_camera cam;
        setup(&img, &cam, 25, shapes[k].w, shapes[k].h);
        struct render_shade_table t;
        shade_table_or_fail(&img, &t);
        tm3drv *d = embedded();
        char err[512];
        struct render_result plain, shaded;
        struct render_opts o = render_opts_default();
        o.credits = 1; /* groups far apart: the shader is idle when each arrives */
        if (render_run(d, &img, &cam, &o, &plain, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
        o = shaded_opts(&t);
        o.credits = 1;
        if (render_run(d, &img, &cam, &o, &shaded, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
        CHECK_EQ_U64(shaded.jig_cycles, plain.jig_cycles);
        CHECK(memcmp(shaded.hits, plain.hits, (size_t)cam.width * cam.height * sizeof *plain.hits) == 0);
        /* first send at relative cycle 3, so the last result arrives at jig_cycles + 2 */
        CHECK_EQ_U64(plain.run_cycles, plain.jig_cycles + 3);
        CHECK_EQ_U64(shaded.run_cycles, shaded.jig_cycles + 2 + shapes[k].tail + 1);
        /* the status words: every pixel, and the last write where the run ends */
        uint8_t st[TM3_SHADE_STATUS_WORDS * 8];
        CHECK(tm3drv_dma_read(d, RENDER_CHIP_SHADER, RENDER_SHADER_STATUS_ADDR, st, sizeof st) == 0);
        CHECK_EQ_U64(tm3_get_le64(st), (uint64_t)cam.width * cam.height);
        CHECK_EQ_U64(tm3_get_le64(st + 8), shaded.shaded_hits);
        CHECK(tm3_get_le64(st + 16) < tm3_get_le64(st + 24));
        render_result_free(&plain);
        render_result_free(&shaded);
        tm3drv_close(d);
        render_shade_table_free(&t);
        scene_image_free(&img);
        mesh_free(&last_mesh);
    }
}

/* An embedded board whose stderr (its role messages) goes to `path`. */
static tm3drv *embedded_logging(const char *path)
{
    fflush(stderr);
    int saved = dup(2), fd = open(path, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    CHECK(saved >= 0 && fd >= 0);
    dup2(fd, 2);
    close(fd);
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), 10000, err, sizeof err);
    dup2(saved, 2);
    close(saved);
    if (!d) TM3_FAIL("embedded board: %s", err);
    return d;
}

/* What the board has written to its log so far. */
static void read_log(const char *path, char *buf, size_t len)
{
    FILE *f = fopen(path, "r");
    CHECK(f != NULL);
    size_t n = fread(buf, 1, len - 1, f);
    buf[n] = 0;
    fclose(f);
}

/* One parameter a role refuses at PROGRAM, and words its message holds. */
struct param_case {
    unsigned param;
    uint32_t value;
    const char *msg;
};

/* The base set programs; each case (base with one word changed) is refused with its
 * message in the board's log.  A case on tile_xy also gets a 1000x1 tile (tile_wh),
 * so the corner alone puts it past the image plane. */
static void params_refused(tm3drv *d, const char *logpath, unsigned chip, uint32_t role,
                           const uint32_t base[TM3_NUM_PARAMS], unsigned tile_xy, unsigned tile_wh,
                           const struct param_case *cases, size_t n)
{
    char log[8192];
    CHECK(tm3drv_program(d, chip, role, base) == 0);
    for (size_t k = 0; k < n; k++) {
        uint32_t p[TM3_NUM_PARAMS];
        memcpy(p, base, sizeof p);
        p[cases[k].param] = cases[k].value;
        if (cases[k].param == tile_xy) p[tile_wh] = 1000 | 1u << 16;
        if (tm3drv_program(d, chip, role, p) == 0) TM3_FAIL("parameter case %zu (%s) was accepted", k, cases[k].msg);
        read_log(logpath, log, sizeof log);
        CHECK_STR_CONTAINS(log, cases[k].msg);
    }
}

/* A bad shading table, an id past its end, or bad parameters (the shader's, and
 * the jig's, which take the tile by the same rule) stop the run (or the PROGRAM)
 * with a chip error and a message naming the problem; the board renders again
 * afterwards. */
TM3_TEST(render_shader_faults)
{
    struct scene_image img;
    struct tm3_camera cam;
    setup(&img, &cam, 60, 40, 30);
    struct render_shade_table good, bad;
    shade_table_or_fail(&img, &good);
    char logpath[300], log[8192], err[512];
    snprintf(logpath, sizeof logpath, "%s/board.log", tm3test_tmpdir());
    tm3drv *d = embedded_logging(logpath);
    static const struct { int kind; const char *msg; } cases[] = {
        {0, "has no record (the table holds 1)"}, /* header count 1: every id >= 1 is out of range */
        {1, "no shading table (magic TM3C)"},
        {2, "reserved bits set"},
        {3, "record count is 0"},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        bad = good;
        bad.bytes = malloc(good.len);
        CHECK(bad.bytes);
        memcpy(bad.bytes, good.bytes, good.len);
        if (cases[k].kind == 0) tm3_put_le64(bad.bytes, (uint64_t)TM3_SHADE_MAGIC | 1ull << 32);
        if (cases[k].kind == 1) bad.bytes[0] ^= 1;
        if (cases[k].kind == 2)
            for (uint32_t r = 0; r < bad.count; r++)
                tm3_put_le64(bad.bytes + 8 * (r + 1), tm3_get_le64(bad.bytes + 8 * (r + 1)) | 1ull << 63);
        if (cases[k].kind == 3) tm3_put_le64(bad.bytes, (uint64_t)TM3_SHADE_MAGIC);
        struct render_opts o = shaded_opts(&bad);
        struct render_result r;
        CHECK(render_run(d, &img, &cam, &o, &r, err, sizeof err) != 0);
        CHECK_STR_CONTAINS(err, "chip 3 (role shader) stopped with an error");
        CHECK_STR_CONTAINS(err, cases[k].msg); /* the chip's own words reach the host */
        read_log(logpath, log, sizeof log);
        CHECK_STR_CONTAINS(log, cases[k].msg);
        free(bad.bytes);
        /* and the board still renders */
        o = shaded_opts(&good);
        if (render_run(d, &img, &cam, &o, &r, err, sizeof err) != 0) TM3_FAIL("render after fault %zu: %s", k, err);
        render_result_free(&r);
    }
    /* The host refuses a table whose size does not match the scene before touching the board. */
    bad = good;
    bad.count = good.count - 1;
    bad.len = 8 * ((size_t)bad.count + 1);
    struct render_opts o = shaded_opts(&bad);
    struct render_result r;
    CHECK(render_run(d, &img, &cam, &o, &r, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "the shading table has 59 records but the scene has 60");
    /* Parameters the shader refuses at PROGRAM. */
    static const struct param_case shader_cases[] = {
        {TM3_SHADER_FB, RENDER_SHADER_FB_ADDR + 4, "8-byte aligned"},
        {TM3_SHADER_TABLE, 4, "8-byte aligned"},
        {TM3_SHADER_TILE_WH, 0, "TILE_WH must be 1..16384"},
        {TM3_SHADER_TILE_XY, 16000, "reaches past pixel 16383"},
        {TM3_SHADER_FB, 0x1ff000, "past the end of the 2 MiB SRAM"},
        {TM3_SHADER_LIGHT, 0, "LIGHT is the zero vector"},
        {TM3_SHADER_LIGHT, 1u << 30, "bits 30..31 zero"},
        {TM3_SHADER_LIGHT, 0x200, "-511..511"},
        {TM3_SHADER_AMBIENT, 257, "AMBIENT must be 0..256"},
        {TM3_SHADER_BACKGROUND, 0x1000000, "BACKGROUND must be 0xRRGGBB"},
        {TM3_SHADER_STATUS, RENDER_SHADER_FB_ADDR, "STATUS overlaps the framebuffer"},
        {TM3_SHADER_STATUS, RENDER_SHADER_STATUS_ADDR + 4, "STATUS must be 8-byte aligned"},
    };
    uint32_t shader_base[TM3_NUM_PARAMS] = {0};
    shader_base[TM3_SHADER_TABLE] = RENDER_SHADER_TABLE_ADDR;
    shader_base[TM3_SHADER_FB] = RENDER_SHADER_FB_ADDR;
    shader_base[TM3_SHADER_TILE_WH] = 100 | 100u << 16;
    shader_base[TM3_SHADER_LIGHT] = render_opts_default().light;
    shader_base[TM3_SHADER_AMBIENT] = 51;
    shader_base[TM3_SHADER_STATUS] = RENDER_SHADER_STATUS_ADDR;
    params_refused(d, logpath, RENDER_CHIP_SHADER, TM3_ROLE_SHADER, shader_base, TM3_SHADER_TILE_XY, TM3_SHADER_TILE_WH,
                   shader_cases,
                   sizeof shader_cases / sizeof shader_cases[0]);
    /* and the jig's, with the same tile rule */
    static const struct param_case jig_cases[] = {
        {TM3_JIG_TARGET, RENDER_CHIP_JIG, "TARGET must be another chip"},
        {TM3_JIG_TARGET, TM3_NUM_CHIPS, "TARGET must be another chip"},
        {TM3_JIG_SHADER, RENDER_CHIP_SHADER, "SHADER must be 0 (none) or 0x100 | chip"},
        {TM3_JIG_SHADER, TM3_JIG_SHADER_EN | RENDER_CHIP_ISECT, "SHADER must name a chip other than"},
        {TM3_JIG_TILE_WH, 0, "TILE_WH must be 1..16384"},
        {TM3_JIG_TILE_WH, 16385 | 1u << 16, "TILE_WH must be 1..16384"},
        {TM3_JIG_TILE_XY, 16000, "reaches past pixel 16383"},
        {TM3_JIG_CREDITS, 9, "CREDITS must be 1..8"},
        {TM3_JIG_CAMERA, 4, "8-byte aligned"},
        {TM3_JIG_CAMERA, TM3_SRAM_BYTES - 8, "the camera record and status lie past the end of SRAM"},
        {TM3_JIG_RESULTS, TM3_SRAM_BYTES - 4096, "past the end of the 2 MiB SRAM"},
        {TM3_JIG_RESULTS, 0, "the results overlap the camera record"},
    };
    uint32_t jig_base[TM3_NUM_PARAMS] = {0};
    jig_base[TM3_JIG_TARGET] = RENDER_CHIP_ISECT;
    jig_base[TM3_JIG_CAMERA] = RENDER_JIG_CAMERA_ADDR;
    jig_base[TM3_JIG_RESULTS] = RENDER_JIG_RESULTS_ADDR;
    jig_base[TM3_JIG_TILE_WH] = 100 | 100u << 16;
    jig_base[TM3_JIG_NTRIS] = 60;
    params_refused(d, logpath, RENDER_CHIP_JIG, TM3_ROLE_JIG, jig_base, TM3_JIG_TILE_XY, TM3_JIG_TILE_WH, jig_cases,
                   sizeof jig_cases / sizeof jig_cases[0]);
    tm3drv_close(d);
    render_shade_table_free(&good);
    scene_image_free(&img);
    mesh_free(&last_mesh);
}

/* The chips check the number formats themselves, whatever a host sends: the isect
 * unit refuses a divider outside 16..31 at PROGRAM, the jig a camera record whose
 * direction-bits word is out of range when the run starts. */
TM3_TEST(render_format_refusals)
{
    struct scene_image img;
    struct tm3_camera cam;
    setup(&img, &cam, 20, 12, 6);
    char logpath[300], log[8192], err[512];
    snprintf(logpath, sizeof logpath, "%s/board.log", tm3test_tmpdir());
    tm3drv *d = embedded_logging(logpath);
    static const uint32_t div[] = {0, 16, 31, 15, 32, 1000};
    for (size_t k = 0; k < sizeof div / sizeof div[0]; k++) {
        uint32_t p[TM3_NUM_PARAMS] = {0};
        p[TM3_ISECT_FIDELITY] = TM3_FIDELITY_CYCLE;
        p[TM3_ISECT_DIV_BITS] = div[k];
        int ok = div[k] == 0 || (div[k] >= 16 && div[k] <= 31);
        int rc = tm3drv_program(d, RENDER_CHIP_ISECT, TM3_ROLE_ISECT, p);
        if ((rc == 0) != ok) TM3_FAIL("DIV_BITS %u: program returned %d", div[k], rc);
        if (!ok) {
            read_log(logpath, log, sizeof log);
            CHECK_STR_CONTAINS(log, "DIV_BITS must be 16..31 (0: 31)");
            /* and the host hears it in words (CHIP_ERROR) */
            CHECK_STR_CONTAINS(tm3drv_errmsg(d), "role refused: isect on chip 0: DIV_BITS must be 16..31");
        }
    }
    /* a good render leaves the jig programmed; a bad word 13 then stops the next run */
    struct render_opts o = render_opts_default();
    struct render_result r;
    if (render_run(d, &img, &cam, &o, &r, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
    render_result_free(&r);
    uint8_t word[8];
    tm3_put_le64(word, 17);
    CHECK(tm3drv_dma_write(d, RENDER_CHIP_JIG, RENDER_JIG_CAMERA_ADDR + 13 * 8, word, sizeof word) == 0);
    uint64_t cycles;
    CHECK(tm3drv_run(d, 10000, &cycles) != 0);
    read_log(logpath, log, sizeof log);
    CHECK_STR_CONTAINS(log, "the camera record is not valid");
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "(role jig) stopped with an error: bad role (17): jig on chip 2: the camera "
                                         "record is not valid");
    char said[TM3_CHIP_ERROR_TEXT_BYTES];
    CHECK(tm3drv_chip_error_text(d, RENDER_CHIP_JIG, said, sizeof said) == 0);
    CHECK(!strcmp(said, "jig on chip 2: the camera record is not valid"));
    CHECK(tm3drv_reset_chip(d, RENDER_CHIP_JIG) == 0);
    CHECK(tm3drv_chip_error_text(d, RENDER_CHIP_JIG, said, sizeof said) == 0);
    CHECK(said[0] == 0); /* RESET clears it */
    tm3drv_close(d);
    scene_image_free(&img);
    mesh_free(&last_mesh);
}
