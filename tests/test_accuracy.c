/*
 * test_accuracy.c - what a user of the images can rely on (issue 25).  The EXR's
 * id, t, u, v rebuild the hit point: (1 - u - v) v0 + u v1 + v v2 over the face's
 * vertices as loaded lies at distance t along the pixel's ray (the board's own
 * quantised eye ray) within the formats' error, for every hit pixel.  And the
 * default compile (crack-free) leaves no holes and no see-through pixels on the
 * five scenes and a closed mesh under --traversal exact, where the per-triangle
 * rounding does leave some (the control that shows the count can fail).
 */
#include "tm3test.h"

#include <math.h>

#include "cli_scene.h"
#include "hier_build.h"
#include "image.h"
#include "reftrace.h"
#include "render.h"
#include "scene_compile.h"
#include "scenes.h"

/* `tm3 render ARGS` with its stdout and stderr in out; the exit status. */
static int tm3_render(const char *args, char *out, size_t outlen)
{
    char cmd[4096];
    snprintf(cmd, sizeof cmd, "%s/tm3 render %s 2>&1", tm3test_bindir(), args);
    return tm3test_shell(cmd, out, outlen);
}

/* A JSON number member of text; the test fails when it is absent. */
static double stat_of(const char *text, const char *key)
{
    char k[128];
    snprintf(k, sizeof k, "\"%s\":", key);
    const char *p = strstr(text, k);
    if (!p) TM3_FAIL("stats without %s", key);
    return strtod(p + strlen(k), NULL);
}

/* Every hit pixel of scene at size x size (default compile and camera): the EXR's
 * id, u, v on the float mesh against t along the board's own ray. */
static void uv_rebuilds_hit(const char *scene, uint32_t size)
{
    char exr[512], args[1024], out[8192], err[512];
    snprintf(exr, sizeof exr, "%s/uv_%s.exr", tm3test_tmpdir(), scene);
    snprintf(args, sizeof args, "%s -W %u -H %u --no-reference --quiet -o %s", scene, size, size, exr);
    if (tm3_render(args, out, sizeof out) != 0) TM3_FAIL("tm3 render %s: %s", args, out);
    uint32_t *id = NULL, w, h;
    float *t = NULL, *u = NULL, *v = NULL;
    CHECK_EQ_I64(image_read_channel_u32(exr, "id", &id, &w, &h, err, sizeof err), IMAGE_OK);
    CHECK_EQ_I64(image_read_channel(exr, "t", &t, &w, &h, err, sizeof err), IMAGE_OK);
    CHECK_EQ_I64(image_read_channel(exr, "u", &u, &w, &h, err, sizeof err), IMAGE_OK);
    CHECK_EQ_I64(image_read_channel(exr, "v", &v, &w, &h, err, sizeof err), IMAGE_OK);
    CHECK(w == size && h == size);
    /* The board's rays, as tm3 render makes them: the same view, fill and world. */
    struct mesh m;
    struct scene_camera sc;
    CHECK_EQ_I64(scene_build(scene, &m, &sc, err, sizeof err), 0);
    struct render_view view;
    cli_make_view(NULL, &m, &sc, 1, size, size, &view);
    struct scene_opts so = scene_opts_default();
    so.fill = scene_fill_to_include(&m, (const double(*)[3])view.eye, 1, 1.0);
    struct scene_image img;
    CHECK_EQ_I64(scene_compile(&m, &so, &img, err, sizeof err), SCENE_OK);
    struct tm3_camera cam;
    CHECK_EQ_I64(render_camera(&img.world, &view, &cam, err, sizeof err), 0);
    const struct scene_world *wd = &img.world;
    /* the formats' error: a vertex's quantisation, t's step (|d| / 2^16 <= 1 world
     * unit) and u, v's (2^-30 of an edge), and float t, u, v in the file */
    double tol_abs = (img.stats.max_quant_error + 4) / wd->scale;
    uint64_t hits = 0, rotated = 0;
    double worst = 0;
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            size_t i = (size_t)y * w + x;
            if (id[i] == IMAGE_ID_MISS) continue;
            CHECK(id[i] < m.ntris && isfinite(t[i]) && isfinite(u[i]) && isfinite(v[i]));
            struct tm3_ray ray;
            CHECK_EQ_I64(tm3_camera_ray(&cam, x, y, &ray), 0);
            double o[3], d[3], dl = 0, p[3], e = 0;
            for (int k = 0; k < 3; k++) {
                o[k] = wd->center[k] + ((double)ray.o[k] - SCENE_WORLD_CENTER) / wd->scale;
                d[k] = ray.d[k];
                dl += d[k] * d[k];
            }
            dl = sqrt(dl);
            const uint32_t *f = m.tris[id[i]];
            for (int k = 0; k < 3; k++) {
                p[k] = (1.0 - u[i] - v[i]) * m.verts[f[0]][k] + u[i] * m.verts[f[1]][k] + v[i] * m.verts[f[2]][k];
                double q = o[k] + t[i] * d[k] / dl;
                e += (p[k] - q) * (p[k] - q);
            }
            e = sqrt(e);
            if (e > worst) worst = e;
            if (e > tol_abs + 1e-6 * t[i])
                TM3_FAIL("%s pixel (%u, %u), triangle %u: (u, v) = (%.6f, %.6f) gives a point %.3g from t = %.6f "
                         "along the ray (the formats allow %.3g)", scene, x, y, id[i], u[i], v[i], e, t[i],
                         tol_abs + 1e-6 * t[i]);
            hits++;
            rotated += img.origin_corner[id[i]] != 0;
        }
    printf("%s %ux%u: %llu hit pixels rebuilt from id, u, v (%llu on records whose origin is not the face's v0), "
           "worst %.3g scene units (allowed %.3g + 1e-6 t)\n", scene, size, size, (unsigned long long)hits,
           (unsigned long long)rotated, worst, tol_abs);
    CHECK(hits > 0);
    CHECK(rotated > 0); /* the rotation is exercised */
    scene_image_free(&img);
    mesh_free(&m);
    free(id), free(t), free(u), free(v);
}

TM3_TEST(exr_uv_rebuild_hit_point)
{
    uv_rebuilds_hit("tm3-model", 64);
    uv_rebuilds_hit("rainstorm", 64);
}

/* holes and see-through pixels of one render (both splits: against the pixel-centre
 * reference and along the board's own rays), untimed (the pixels of a timed run). */
static void holes_of(const char *scene, const char *extra, double counts[4])
{
    char json[512], args[2048], out[16384];
    snprintf(json, sizeof json, "%s/holes.json", tm3test_tmpdir());
    snprintf(args, sizeof args, "%s --traversal exact --fidelity untimed --quiet --stats %s %s", scene, json, extra);
    if (tm3_render(args, out, sizeof out) != 0) TM3_FAIL("tm3 render %s: %s", args, out);
    char *js = tm3test_read_text(json);
    static const char *const keys[4] = {"hole_pixels", "see_through_pixels", "quantised_ray_hole_pixels",
                                        "quantised_ray_see_through_pixels"};
    for (int k = 0; k < 4; k++) counts[k] = stat_of(js, keys[k]);
    printf("%s %s: holes %.0f, see-through %.0f; along the board's rays %.0f, %.0f\n", scene, extra, counts[0],
           counts[1], counts[2], counts[3]);
    free(js);
}

/* The default compile: 0 holes and 0 see-through on the five scenes at 128² and on
 * the torus (a closed mesh); the per-triangle rounding leaves holes on landscape-a. */
TM3_TEST(render_no_holes_by_default)
{
    static const char *const scenes[] = {"landscape-a", "landscape-b", "rainstorm", "sphere", "tm3-model"};
    double c[4];
    for (size_t s = 0; s < sizeof scenes / sizeof scenes[0]; s++) {
        holes_of(scenes[s], "-W 128 -H 128", c);
        for (int k = 0; k < 4; k++)
            if (c[k] != 0) TM3_FAIL("%s 128x128: %.0f holes, %.0f see-through (%.0f, %.0f along the board's rays)",
                                    scenes[s], c[0], c[1], c[2], c[3]);
    }
    holes_of(tm3test_repo_path("scenes/meshes/torus.obj"), "-W 128 -H 128", c);
    for (int k = 0; k < 4; k++) CHECK_EQ_I64((int64_t)c[k], 0);
    /* the control: today's per-triangle rounding cracks, and the counts see it */
    holes_of("landscape-a", "-W 128 -H 128 --rounding per-triangle", c);
    CHECK(c[0] + c[1] > 0 && c[2] + c[3] > 0);
}

/* The split's classes: outline against inside a surface, crack against the
 * traversal rule (reftrace_split_classes). */
TM3_TEST(mismatch_split_holes)
{
    const uint32_t M = REFTRACE_MISS;
    /* pixel: 0 silhouette, 1 hole, 2 reference hole, 3 see-through, 4 far behind but
     * an outline (a ring ray reaches the far surface), 5 behind, lost by the rule */
    uint32_t board[6] = {M, M, 7, 8, 9, 10};
    uint32_t ref[6] = {1, 2, M, 4, 5, 6};
    double bd[6] = {INFINITY, INFINITY, 10, 40, 40, 40};
    double rd[6] = {10, 10, INFINITY, 20, 20, 20};
    double ring[6] = {INFINITY, 10.5, 10.5, 21, 39, 21};
    uint8_t loss[6] = {0, 0, 0, 0, 0, 1};
    struct reftrace_split_in in = {.board_ids = board, .ref_ids = ref, .board_dist = bd, .ref_dist = rd,
                                   .ring = ring, .rule_loss = loss, .n = 6, .tol_abs = 0.001};
    struct reftrace_split s;
    reftrace_split_classes(&in, &s);
    CHECK_EQ_U64(s.mismatched, 6);
    CHECK_EQ_U64(s.reference_only, 1);
    CHECK_EQ_U64(s.hole, 1);
    CHECK_EQ_U64(s.reference_hole, 1);
    CHECK_EQ_U64(s.board_only, 0);
    CHECK_EQ_U64(s.see_through, 1);
    CHECK_EQ_U64(s.real, 2);
    CHECK_EQ_U64(s.reference_nearer, 2);
    CHECK_EQ_U64(s.tie, 0);
    /* without rings every miss is a silhouette and no hit see-through */
    in.ring = NULL;
    reftrace_split_classes(&in, &s);
    CHECK_EQ_U64(s.hole + s.reference_hole + s.see_through, 0);
    CHECK_EQ_U64(s.reference_only + s.board_only, 3);
}
