/*
 * test_pov.c - tests of the POV-Ray export and comparison (hostdrv/ref/pov_export.h,
 * hostdrv/ref/pov_compare.h, `tm3 export-pov`): the exported camera's rays are the
 * reference tracer's rays; exported scenes parse and render in POV-Ray 3.7 (which
 * .ci/install-deps installs); the silhouette of every built-in scene agrees with
 * reftrace_view's hit mask on all but edge pixels; an asymmetric one-triangle scene
 * in a wide image lands upper left in both tracers (not mirrored, not transposed,
 * right aspect); unwritable outputs, a missing povray, a broken scene and a
 * timeout give clear errors and leave no files behind.
 */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>

#include "scenes.h"
#include "image.h"
#include "mesh.h"
#include "pov_compare.h"
#include "pov_export.h"
#include "reftrace.h"
#include "render.h"
#include "tm3test.h"

extern char **environ;

#define SIL_SIZE 64u          /* silhouette tests: 64 x 64 */
#define SIL_MAX_DISAGREE 0.02 /* < 2 % of the pixels, and those at edges */

static const char *tmp_path(char *buf, size_t len, const char *name)
{
    snprintf(buf, len, "%s/%s", tm3test_tmpdir(), name);
    return buf;
}

/* Files in the test's scratch directory whose name contains needle. */
static int count_files(const char *needle)
{
    DIR *d = opendir(tm3test_tmpdir());
    CHECK(d != NULL);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)))
        if (strstr(e->d_name, needle)) n++;
    closedir(d);
    return n;
}

static int file_exists(const char *p)
{
    struct stat st;
    return stat(p, &st) == 0;
}

/* Built-in scene name into m, and its camera's view at w x h. */
static struct render_view scene_view(const char *name, struct mesh *m, uint32_t w, uint32_t h)
{
    struct scene_camera cam;
    char err[1024];
    CHECK(scene_build(name, m, &cam, err, sizeof err) == 0);
    return tm3test_scene_view(&cam, w, h);
}

/* ---- the camera, without povray ----------------------------------------------------- */

/* POV-Ray 3.7's primary ray for pixel (x, y): direction + x0 right + y0 up, x0 =
 * (x + 0.5) / w - 0.5, y0 = 0.5 - (y + 0.5) / h, must be reftrace_view_ray's. */
TM3_TEST(pov_camera_rays_match_reference)
{
    uint64_t s = 0x706f7663616d6572ull;
    for (int k = 0; k < 200; k++) {
        struct render_view v;
        for (int i = 0; i < 3; i++) {
            s = s * 6364136223846793005ull + 1442695040888963407ull;
            v.eye[i] = (double)(int64_t)(s >> 40) / 1e4;
            s = s * 6364136223846793005ull + 1442695040888963407ull;
            v.look_at[i] = (double)(int64_t)(s >> 40) / 3e4;
            v.up[i] = i == 2 ? 1 : 0;
        }
        if (k % 3 == 1) v.up[0] = 0.3, v.up[2] = -1;
        v.vfov_deg = 5 + (k * 7) % 170;
        v.width = 1 + (uint32_t)(k * 37) % 700;
        v.height = 1 + (uint32_t)(k * 53) % 500;
        struct pov_camera c;
        char err[256];
        if (pov_camera_from_view(&v, &c, err, sizeof err) != POV_OK) TM3_FAIL("view %d: %s", k, err);
        /* POV-Ray rescales direction to |right| / (2 tan(angle / 2)): must stay 1. */
        double rl = sqrt(c.right[0] * c.right[0] + c.right[1] * c.right[1] + c.right[2] * c.right[2]);
        double dl = rl / tan(c.angle_deg * M_PI / 360.0) / 2.0;
        if (fabs(dl - 1) > 1e-12) TM3_FAIL("view %d: angle gives |direction| %.17g", k, dl);
        /* perpendicular within POV-Ray's EPSILON (1e-10), or it warns */
        double ru = 0, rd = 0, ud = 0;
        for (int i = 0; i < 3; i++) {
            ru += c.right[i] * c.up[i];
            rd += c.right[i] * c.direction[i];
            ud += c.up[i] * c.direction[i];
        }
        CHECK(fabs(ru) < 1e-10 && fabs(rd) < 1e-10 && fabs(ud) < 1e-10);
        uint32_t px[4][2] = {{0, 0}, {v.width - 1, 0}, {0, v.height - 1}, {v.width / 2, v.height / 3}};
        for (int p = 0; p < 4; p++) {
            double o[3], d[3], x0 = (px[p][0] + 0.5) / v.width - 0.5, y0 = 0.5 - (px[p][1] + 0.5) / v.height;
            CHECK(reftrace_view_ray(&v, px[p][0], px[p][1], o, d) == 0);
            for (int i = 0; i < 3; i++) {
                double pd = c.direction[i] + x0 * c.right[i] + y0 * c.up[i];
                if (fabs(pd - d[i]) > 1e-12 * (1 + fabs(d[i])) || o[i] != c.location[i])
                    TM3_FAIL("view %d pixel (%u,%u) axis %d: povray %.17g, reference %.17g", k, px[p][0], px[p][1],
                             i, pd, d[i]);
            }
        }
    }
    /* bad views are refused */
    struct render_view bad = {{0, 0, 0}, {0, 0, 0}, {0, 0, 1}, 45, 8, 8};
    struct pov_camera c;
    char err[256];
    CHECK(pov_camera_from_view(&bad, &c, err, sizeof err) == POV_E_ARG);
    CHECK_STR_CONTAINS(err, "same");
    bad.look_at[2] = 5; /* up parallel to the view */
    CHECK(pov_camera_from_view(&bad, &c, err, sizeof err) == POV_E_ARG);
    CHECK_STR_CONTAINS(err, "parallel");
    bad.look_at[1] = 5, bad.vfov_deg = 180;
    CHECK(pov_camera_from_view(&bad, &c, err, sizeof err) == POV_E_ARG);
    bad.vfov_deg = 45, bad.width = 0;
    CHECK(pov_camera_from_view(&bad, &c, err, sizeof err) == POV_E_ARG);
}

/* povray's statistics are read from its own lines; "No photons" is no figure. */
TM3_TEST(pov_stats_parse)
{
    const char *text =
        "Parser Time\n"
        "  Parse Time:       0 hours  0 minutes  1 seconds (1.250 seconds)\n"
        "              using 1 thread(s) with 1.200 CPU-seconds total\n"
        "  Bounding Time:    0 hours  0 minutes  0 seconds (0.031 seconds)\n"
        "              using 1 thread(s) with 0.030 CPU-seconds total\n"
        "Render Time:\n"
        "  Photon Time:      No photons\n"
        "  Radiosity Time:   No radiosity\n"
        "  Trace Time:       0 hours  0 minutes  2 seconds (2.500 seconds)\n"
        "              using 1 thread(s) with 2.400 CPU-seconds total\n";
    struct pov_times t;
    memset(&t, 0, sizeof t);
    CHECK_EQ_I64(pov_parse_stats(text, &t), 3);
    CHECK(t.have_parse && t.have_bounding && t.have_trace);
    CHECK(t.parse_s == 1.25 && t.parse_cpu_s == 1.2 && t.bounding_s == 0.031 && t.bounding_cpu_s == 0.03);
    CHECK(t.trace_s == 2.5 && t.trace_cpu_s == 2.4);
    memset(&t, 0, sizeof t);
    CHECK_EQ_I64(pov_parse_stats("Parse Error: nothing\n", &t), 0);
    CHECK(!t.have_parse && !t.have_trace);
}

/* The mask comparison counts hit/miss differences and tells edges from the rest. */
TM3_TEST(pov_mask_counts)
{
    enum { W = 4, H = 3 };
    uint32_t ids[W * H];
    uint8_t rgb[W * H * 3];
    memset(rgb, 0, sizeof rgb);
    for (int i = 0; i < W * H; i++) ids[i] = REFTRACE_MISS;
    /* reference: left column hit; povray: left column and (1,1) hit, (0,2) missed, (3,0) hit */
    for (int y = 0; y < H; y++) ids[y * W] = 7;
    int pov_hit[][2] = {{0, 0}, {0, 1}, {1, 1}, {3, 0}};
    for (size_t k = 0; k < sizeof pov_hit / sizeof pov_hit[0]; k++)
        memset(rgb + 3 * (pov_hit[k][1] * W + pov_hit[k][0]), 255, 3);
    struct pov_mask_stats s;
    pov_mask_compare(rgb, ids, W, H, &s);
    CHECK_EQ_U64(s.pixels, 12);
    CHECK_EQ_U64(s.disagree, 3);
    CHECK_EQ_U64(s.pov_only, 2);
    CHECK_EQ_U64(s.ref_only, 1);
    CHECK_EQ_U64(s.off_edge, 1); /* (3,0): no reference hit near it */
    CHECK(fabs(pov_mask_disagreement(rgb, ids, W * H) - 3.0 / 12) < 1e-15);
    CHECK(pov_mask_disagreement(rgb, ids, 0) == 0);
}

/* ---- povray renders ------------------------------------------------------------------- */

/* A shaded export (per-triangle colours) and a flat one parse and render. */
TM3_TEST(pov_export_renders)
{
    struct mesh m;
    char err[1024], pov[512], png[512];
    struct render_view v = scene_view("tm3-model", &m, 40, 30);
    for (int flat = 0; flat < 2; flat++) {
        struct pov_export_opts o = pov_export_opts_default();
        o.flat = flat;
        o.title = "tm3-model";
        tmp_path(pov, sizeof pov, flat ? "flat.pov" : "shaded.pov");
        tmp_path(png, sizeof png, flat ? "flat.png" : "shaded.png");
        if (pov_export_file(pov, &m, &v, &o, err, sizeof err) != POV_OK) TM3_FAIL("export: %s", err);
        /* the file is a mesh2 with a texture per colour (or one texture) */
        FILE *f = fopen(pov, "r");
        CHECK(f != NULL);
        static char text[1 << 20];
        size_t n = fread(text, 1, sizeof text - 1, f);
        text[n] = 0;
        fclose(f);
        CHECK_STR_CONTAINS(text, "#version 3.7;");
        CHECK_STR_CONTAINS(text, "mesh2 {");
        CHECK_STR_CONTAINS(text, "face_indices {\n    1304,");
        CHECK_STR_CONTAINS(text, "light_source {");
        CHECK(!flat == (strstr(text, "texture_list {") != NULL));
        struct pov_times t;
        if (pov_render(pov, v.width, v.height, png, &t, err, sizeof err) != POV_OK) TM3_FAIL("render: %s", err);
        CHECK(t.have_parse && t.have_trace);
        CHECK(t.parse_s >= 0 && t.trace_s >= 0 && t.wall_s > 0 && t.user_s + t.sys_s > 0);
        CHECK(t.wall_s >= t.parse_s + t.trace_s);
        uint32_t w, h;
        uint8_t *rgb;
        CHECK(image_read_rgb(png, &w, &h, &rgb, err, sizeof err) == IMAGE_OK);
        CHECK_EQ_U64(w, 40);
        CHECK_EQ_U64(h, 30);
        /* the corner is background (File_Gamma 1: the exported code comes back), the
         * middle is the board */
        uint32_t bg = RENDER_DEFAULT_BACKGROUND;
        CHECK(abs(rgb[0] - (int)(bg >> 16)) <= 1 && abs(rgb[1] - (int)((bg >> 8) & 255)) <= 1 &&
              abs(rgb[2] - (int)(bg & 255)) <= 1);
        const uint8_t *mid = rgb + 3 * (15 * 40 + 20);
        CHECK(memcmp(mid, rgb, 3) != 0);
        free(rgb);
    }
    CHECK_EQ_I64(count_files(".tmp."), 0);
    CHECK_EQ_I64(count_files(".tm3pov-"), 0);
    mesh_free(&m);
}

/* The silhouette of a built-in scene at 64 x 64 against the reference's hit mask. */
static void silhouette_case(const char *name)
{
    struct mesh m;
    char err[1024], pov[512], png[512];
    struct render_view v = scene_view(name, &m, SIL_SIZE, SIL_SIZE);
    struct pov_silhouette r;
    int rc = pov_silhouette_compare(&m, &v, NULL, tmp_path(pov, sizeof pov, "sil.pov"),
                                    tmp_path(png, sizeof png, "sil.png"), NULL, &r, err, sizeof err);
    if (rc != POV_OK) TM3_FAIL("%s: %s", name, err);
    fprintf(stderr, "  %s: %zu of %zu pixels differ (%zu povray-only, %zu reference-only, %zu off edges); "
            "reference hits %zu, povray hits %zu; parse %.3f s trace %.3f s wall %.3f s\n",
            name, r.mask.disagree, r.mask.pixels, r.mask.pov_only, r.mask.ref_only, r.mask.off_edge,
            r.mask.ref_hits, r.mask.pov_hits, r.times.parse_s, r.times.trace_s, r.times.wall_s);
    CHECK(r.mask.ref_hits > r.mask.pixels / 10); /* the scene is in view */
    if (!(r.disagreement < SIL_MAX_DISAGREE))
        TM3_FAIL("%s: %.3f %% of the pixels disagree (limit %.1f %%)", name, 100 * r.disagreement,
                 100 * SIL_MAX_DISAGREE);
    if (r.mask.off_edge) TM3_FAIL("%s: %zu disagreeing pixels are away from any edge", name, r.mask.off_edge);
    mesh_free(&m);
}

TM3_TEST(pov_silhouette_landscape_a) { silhouette_case("landscape-a"); }
TM3_TEST(pov_silhouette_landscape_b) { silhouette_case("landscape-b"); }
TM3_TEST(pov_silhouette_rainstorm) { silhouette_case("rainstorm"); }
TM3_TEST(pov_silhouette_sphere) { silhouette_case("sphere"); }
TM3_TEST(pov_silhouette_tm3_model) { silhouette_case("tm3-model"); }

/* One right-angled triangle in the upper left of a 48 x 32 view, seen from -y
 * with +z up: the right angle at the top left.  Both tracers must put it there;
 * a mirror in x or y, a transpose or a wrong aspect would move or reshape it. */
TM3_TEST(pov_orientation_upper_left)
{
    struct mesh m;
    char err[1024], pov[512], png[512];
    CHECK(mesh_alloc(&m, 3, 1, 0, err, sizeof err) == MESH_OK);
    float vx[3][3] = {{-7, 0, 4.5f}, {-2, 0, 4.5f}, {-7, 0, 1}};
    memcpy(m.verts, vx, sizeof vx);
    m.tris[0][0] = 0, m.tris[0][1] = 1, m.tris[0][2] = 2;
    struct render_view v = {{0, -10, 0}, {0, 0, 0}, {0, 0, 1}, 60, 48, 32};
    struct pov_silhouette r;
    int rc = pov_silhouette_compare(&m, &v, NULL, tmp_path(pov, sizeof pov, "tri.pov"),
                                    tmp_path(png, sizeof png, "tri.png"), NULL, &r, err, sizeof err);
    if (rc != POV_OK) TM3_FAIL("%s", err);
    uint32_t w, h;
    uint8_t *rgb;
    CHECK(image_read_rgb(png, &w, &h, &rgb, err, sizeof err) == IMAGE_OK);
    CHECK_EQ_U64(w, 48);
    CHECK_EQ_U64(h, 32);
    struct reftrace *rt;
    CHECK(reftrace_build(&m, &rt, err, sizeof err) == REFTRACE_OK);
    uint32_t ids[48 * 32];
    CHECK(reftrace_view(rt, &v, ids, err, sizeof err) == REFTRACE_OK);
    /* Where it must be: x = -7..-2 is columns 4.6..18.5 of 48 (half width 10 tan 30 * 1.5),
     * z = 4.5..1 is rows 3.5..13.2 of 32. */
    size_t ph = 0, rh = 0;
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            int p = pov_pixel_hit(rgb + 3 * (y * w + x)), q = ids[y * w + x] != REFTRACE_MISS;
            ph += p;
            rh += q;
            if ((p || q) && (x < 4 || x > 19 || y < 3 || y > 14))
                TM3_FAIL("pixel (%u,%u) is hit (povray %d, reference %d) outside the upper-left box", x, y, p, q);
        }
    /* the right angle (top left) is filled, the opposite corner of its box is not */
    CHECK(pov_pixel_hit(rgb + 3 * (4 * w + 5)) && ids[4 * w + 5] == 0);
    CHECK(!pov_pixel_hit(rgb + 3 * (12 * w + 17)) && ids[12 * w + 17] == REFTRACE_MISS);
    CHECK(rh > 50 && ph > 50);
    fprintf(stderr, "  %zu reference hits, %zu povray hits, %zu differ\n", rh, ph, r.mask.disagree);
    CHECK(r.mask.disagree <= 2 && r.mask.off_edge == 0);
    free(rgb);
    reftrace_free(rt);
    mesh_free(&m);
}

/* A wide image: the sphere must stay round (the horizontal angle is right). */
TM3_TEST(pov_silhouette_wide_image)
{
    struct mesh m;
    char err[1024], pov[512], png[512];
    struct render_view v = scene_view("sphere", &m, 96, 40);
    struct pov_silhouette r;
    if (pov_silhouette_compare(&m, &v, NULL, tmp_path(pov, sizeof pov, "wide.pov"),
                               tmp_path(png, sizeof png, "wide.png"), NULL, &r, err, sizeof err) != POV_OK)
        TM3_FAIL("%s", err);
    fprintf(stderr, "  %zu of %zu pixels differ\n", r.mask.disagree, r.mask.pixels);
    CHECK(r.disagreement < SIL_MAX_DISAGREE && r.mask.off_edge == 0);
    mesh_free(&m);
}

/* ---- errors ------------------------------------------------------------------------------- */

TM3_TEST(pov_errors)
{
    struct mesh m;
    char err[1024], pov[512], png[512], path[512];
    struct render_view v = scene_view("sphere", &m, 16, 16);
    struct pov_export_opts eo = pov_export_opts_default();

    /* export: a missing directory, a directory as the file, a bad mesh */
    CHECK(pov_export_file(tmp_path(path, sizeof path, "no/such/dir/x.pov"), &m, &v, &eo, err, sizeof err) ==
          POV_E_IO);
    CHECK_STR_CONTAINS(err, "no/such/dir/x.pov");
    CHECK_STR_CONTAINS(err, "No such file or directory");
    CHECK(pov_export_file(tm3test_tmpdir(), &m, &v, &eo, err, sizeof err) == POV_E_IO);
    CHECK_STR_CONTAINS(err, "is a directory");
    tmp_path(pov, sizeof pov, "s.pov");
    m.tris[5][1] = m.nverts;
    CHECK(pov_export_file(pov, &m, &v, &eo, err, sizeof err) == POV_E_MESH);
    CHECK_STR_CONTAINS(err, "triangle 5");
    CHECK(!file_exists(pov));
    m.tris[5][1] = 0;
    m.colors[3][1] = NAN;
    CHECK(pov_export_file(pov, &m, &v, &eo, err, sizeof err) == POV_E_MESH);
    CHECK_STR_CONTAINS(err, "colour");
    m.colors[3][1] = 0.5f;
    CHECK(!file_exists(pov));
    CHECK(pov_export_file(pov, &m, &v, &eo, err, sizeof err) == POV_OK);

    /* render: a missing povray */
    struct pov_render_opts ro = pov_render_opts_default();
    ro.povray = "tm3-no-such-povray";
    tmp_path(png, sizeof png, "s.png");
    CHECK(pov_render_ex(&ro, pov, 16, 16, png, NULL, err, sizeof err) == POV_E_SPAWN);
    CHECK_STR_CONTAINS(err, "tm3-no-such-povray");
    CHECK_STR_CONTAINS(err, "not found");
    CHECK_STR_CONTAINS(err, "apt-get install povray");
    ro.povray = "/nonexistent/bin/povray";
    CHECK(pov_render_ex(&ro, pov, 16, 16, png, NULL, err, sizeof err) == POV_E_SPAWN);
    CHECK_STR_CONTAINS(err, "not found");
    CHECK(!file_exists(png));

    /* render: unwritable output, not a .png, a missing scene, bad sizes */
    CHECK(pov_render(pov, 16, 16, tmp_path(path, sizeof path, "no/dir/x.png"), NULL, err, sizeof err) == POV_E_IO);
    CHECK_STR_CONTAINS(err, "no/dir");
    CHECK(pov_render(pov, 16, 16, tmp_path(path, sizeof path, "x.tif"), NULL, err, sizeof err) == POV_E_ARG);
    CHECK_STR_CONTAINS(err, ".png");
    CHECK(pov_render(tmp_path(path, sizeof path, "missing.pov"), 16, 16, png, NULL, err, sizeof err) == POV_E_IO);
    CHECK_STR_CONTAINS(err, "missing.pov");
    CHECK(pov_render(pov, 0, 16, png, NULL, err, sizeof err) == POV_E_ARG);

    /* render: a scene povray cannot parse - its own error line is quoted */
    tmp_path(path, sizeof path, "broken.pov");
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    fputs("#version 3.7;\ncamera { location <0,0,-5> look_at <0,0,0> }\nnot_a_keyword { }\n", f);
    fclose(f);
    CHECK(pov_render(path, 16, 16, png, NULL, err, sizeof err) == POV_E_RUN);
    CHECK_STR_CONTAINS(err, "broken.pov");
    CHECK_STR_CONTAINS(err, "Parse Error");
    CHECK(!file_exists(png));
    CHECK_EQ_I64(count_files(".tm3pov-"), 0);
    CHECK_EQ_I64(count_files(".tmp."), 0);
    mesh_free(&m);
}

/* A povray run over its time is killed, reported, and leaves nothing behind. */
TM3_TEST(pov_timeout)
{
    struct mesh m;
    char err[1024], pov[512], png[512];
    struct render_view v = scene_view("landscape-a", &m, 64, 64);
    struct pov_export_opts eo = pov_export_opts_default();
    CHECK(pov_export_file(tmp_path(pov, sizeof pov, "la.pov"), &m, &v, &eo, err, sizeof err) == POV_OK);
    struct pov_render_opts ro = pov_render_opts_default();
    ro.timeout_ms = 100; /* povray needs about 0.6 s to start up and parse 51,200 triangles */
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    CHECK(pov_render_ex(&ro, pov, 64, 64, tmp_path(png, sizeof png, "la.png"), NULL, err, sizeof err) ==
          POV_E_TIMEOUT);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double dt = (t1.tv_sec - t0.tv_sec) + (t1.tv_nsec - t0.tv_nsec) / 1e9;
    CHECK(dt < 2.0);
    CHECK_STR_CONTAINS(err, "killed");
    CHECK(!file_exists(png));
    CHECK_EQ_I64(count_files(".tm3pov-"), 0);
    mesh_free(&m);
}

/* ---- the tool ------------------------------------------------------------------------------- */

/* Run build/tm3 with args (env: extra "NAME=VALUE" or NULL); output into out; the exit status. */
static int run_tm3(char *const args[], const char *env, char *out, size_t outlen)
{
    char prog[1024];
    snprintf(prog, sizeof prog, "%s/tm3", tm3test_bindir());
    char *argv[32];
    int n = 0;
    argv[n++] = prog;
    for (int i = 0; args[i] && n < 31; i++) argv[n++] = args[i];
    argv[n] = NULL;
    char *envp[512];
    int e = 0;
    for (char **p = environ; *p && e < 510; p++)
        if (!env || strncmp(*p, env, (size_t)(strchr(env, '=') - env + 1))) envp[e++] = *p;
    if (env) envp[e++] = (char *)env;
    envp[e] = NULL;
    int pfd[2];
    CHECK(pipe(pfd) == 0);
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, pfd[1], 1);
    posix_spawn_file_actions_adddup2(&fa, pfd[1], 2);
    posix_spawn_file_actions_addclose(&fa, pfd[0]);
    pid_t pid;
    int src = posix_spawn(&pid, prog, &fa, NULL, argv, envp);
    if (src != 0) TM3_FAIL("cannot run %s: %s", prog, strerror(src));
    posix_spawn_file_actions_destroy(&fa);
    close(pfd[1]);
    size_t used = 0;
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        struct pollfd p = {.fd = pfd[0], .events = POLLIN};
        int r = poll(&p, 1, 1000);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (t1.tv_sec - t0.tv_sec > 60) {
            kill(pid, SIGKILL);
            waitpid(pid, NULL, 0);
            TM3_FAIL("tm3 %s did not finish in 60 s", args[0]);
        }
        if (r <= 0) continue;
        char buf[4096];
        ssize_t got = read(pfd[0], buf, sizeof buf);
        if (got <= 0) break;
        size_t k = (size_t)got < outlen - 1 - used ? (size_t)got : outlen - 1 - used;
        memcpy(out + used, buf, k);
        used += k;
    }
    out[used] = 0;
    close(pfd[0]);
    int status;
    CHECK(waitpid(pid, &status, 0) == pid);
    CHECK(WIFEXITED(status));
    return WEXITSTATUS(status);
}

TM3_TEST(pov_tool_export)
{
    char out[16384], pov[512], png[512], bad[512];
    tmp_path(pov, sizeof pov, "cli.pov");
    tmp_path(png, sizeof png, "cli.png");
    char *a1[] = {"export-pov", "sphere", "-W", "48", "-H", "32", "--camera", "0,-32,10:0,0,0:45", "--silhouette",
                  "-o", pov, "--render", png, "--json", NULL};
    int rc = run_tm3(a1, NULL, out, sizeof out);
    if (rc != 0) TM3_FAIL("exit %d: %s", rc, out);
    CHECK_STR_CONTAINS(out, "\"triangles\": 2048");
    CHECK_STR_CONTAINS(out, "\"parse_s\": ");
    CHECK_STR_CONTAINS(out, "\"trace_s\": ");
    CHECK_STR_CONTAINS(out, "\"disagreement\": ");
    CHECK(file_exists(pov) && file_exists(png));
    /* usage errors: exit 2 */
    char *a2[] = {"export-pov", "sphere", NULL};
    CHECK_EQ_I64(run_tm3(a2, NULL, out, sizeof out), 2);
    CHECK_STR_CONTAINS(out, "-o");
    char *a3[] = {"export-pov", "sphere", "-o", pov, "--camera", "1,2:3,4,5", NULL};
    CHECK_EQ_I64(run_tm3(a3, NULL, out, sizeof out), 2);
    CHECK_STR_CONTAINS(out, "--camera");
    char *a4[] = {"export-pov", "sphere", "-o", pov, "--render", "x.jpg", NULL};
    CHECK_EQ_I64(run_tm3(a4, NULL, out, sizeof out), 2);
    /* an unwritable output and a missing povray: exit 1, one clear line */
    tmp_path(bad, sizeof bad, "nodir/x.pov");
    char *a5[] = {"export-pov", "sphere", "-o", bad, NULL};
    CHECK_EQ_I64(run_tm3(a5, NULL, out, sizeof out), 1);
    CHECK_STR_CONTAINS(out, "cannot write");
    CHECK_STR_CONTAINS(out, "nodir/x.pov");
    char *a6[] = {"export-pov", "tm3-model", "-W", "16", "-H", "16", "-o", pov, "--render", png, NULL};
    CHECK_EQ_I64(run_tm3(a6, "TM3_POVRAY=/nonexistent/povray", out, sizeof out), 1);
    CHECK_STR_CONTAINS(out, "not found");
    /* the help names the command; tm3 --help lists it */
    char *a7[] = {"export-pov", "--help", NULL};
    CHECK_EQ_I64(run_tm3(a7, NULL, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "--silhouette");
    char *a8[] = {"--help", NULL};
    CHECK_EQ_I64(run_tm3(a8, NULL, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "export-pov");
}
