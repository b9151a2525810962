/*
 * test_render_cmd.c - `tm3 render` end to end: the built tm3 binary with an
 * embedded board (real chip processes, real protocol), run as a child with its
 * stdout and stderr in files.  All five built-in scenes through the hierarchy
 * (both traversal rules), brute force on a subset, both fidelities, the EXR data
 * channels, a mesh file with the automatic camera, the stats JSON (every field
 * present and consistent), the progress bar rule, and every error case: a clear
 * one-line message, the right exit status, and no output file left behind.  The
 * mismatch bounds are justified in docs/render.md ("Mismatch against the reference").
 */
#include "tm3test.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>

#include "image.h"
#include "tm3drv.h"
#include "scenes.h"

/* Bounds on mismatch_vs_reference at 64x64 (docs/render.md). */
#define MISMATCH_EXACT_MAX 0.02 /* nearest-hit rules: fixed-point quantisation only */
#define MISMATCH_PAPER_MAX 0.08 /* the paper's first-leaf rule adds farther hits (6 % on board.obj 48x32) */

struct tool_run {
    int code;            /* exit status, or 128 + signal */
    char out[16384], err[16384];
};

/* Read a whole small file into buf (NUL-terminated; "" if missing). */
static void slurp(const char *path, char *buf, size_t len)
{
    buf[0] = 0;
    FILE *f = fopen(path, "r");
    if (!f) return;
    size_t n = fread(buf, 1, len - 1, f);
    buf[n] = 0;
    fclose(f);
}

/* Run build/tm3 with args (NULL-terminated) for at most timeout_s into r. */
static void tm3(struct tool_run *r, double timeout_s, const char *const *args)
{
    char bin[PATH_MAX + 8], dir[PATH_MAX], opath[512], epath[512];
    if (!realpath(tm3test_bindir(), dir)) TM3_FAIL("bin directory %s: %s", tm3test_bindir(), strerror(errno));
    snprintf(bin, sizeof bin, "%s/tm3", dir); /* absolute: the child runs in the scratch directory */
    snprintf(opath, sizeof opath, "%s/.stdout", tm3test_tmpdir());
    snprintf(epath, sizeof epath, "%s/.stderr", tm3test_tmpdir());
    char *argv[64] = {bin};
    int n = 1;
    for (; args[n - 1] && n < 63; n++) argv[n] = (char *)args[n - 1];
    argv[n] = NULL;
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        int o = open(opath, O_WRONLY | O_CREAT | O_TRUNC, 0600), e = open(epath, O_WRONLY | O_CREAT | O_TRUNC, 0600);
        if (o < 0 || e < 0 || chdir(tm3test_tmpdir()) != 0) _exit(126);
        dup2(o, 1);
        dup2(e, 2);
        execv(bin, argv);
        _exit(127);
    }
    double deadline = tm3test_now_s() + timeout_s;
    int status = 0;
    for (;;) {
        pid_t w = waitpid(pid, &status, WNOHANG);
        if (w == pid) break;
        if (tm3test_now_s() > deadline) {
            kill(pid, SIGKILL);
            waitpid(pid, &status, 0);
            slurp(epath, r->err, sizeof r->err);
            TM3_FAIL("tm3 %s ... did not finish within %.0f s; stderr: %s", args[0] ? args[0] : "", timeout_s, r->err);
        }
        struct timespec ts = {0, 5000000};
        nanosleep(&ts, NULL);
    }
    r->code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    slurp(opath, r->out, sizeof r->out);
    slurp(epath, r->err, sizeof r->err);
    unlink(opath);
    unlink(epath);
    /* a sanitizer build reports through stderr, possibly after the tool's own message */
    if (strstr(r->err, "Sanitizer") || strstr(r->err, "runtime error:"))
        TM3_FAIL("tm3 %s: sanitizer report: %s", args[0] ? args[0] : "", r->err);
}

/* ---- a minimal reader for the flat stats object ----------------------------------- */

/* The text after "key": in js, or NULL. */
static const char *json_at(const char *js, const char *key)
{
    char pat[80];
    snprintf(pat, sizeof pat, "\"%s\":", key);
    const char *p = strstr(js, pat);
    return p ? p + strlen(pat) : NULL;
}

/* The number at key; fails the test if absent or not a number. */
static double json_number(const char *js, const char *key)
{
    const char *p = json_at(js, key);
    if (!p) TM3_FAIL("stats: no key \"%s\" in %s", key, js);
    char *end;
    double v = strtod(p, &end);
    if (end == p) TM3_FAIL("stats: \"%s\" is not a number: %.40s", key, p);
    return v;
}

static int json_is_null(const char *js, const char *key)
{
    const char *p = json_at(js, key);
    if (!p) TM3_FAIL("stats: no key \"%s\"", key);
    return !strncmp(p, "null", 4);
}

/* The string at key must be want. */
static void json_string_is(const char *js, const char *key, const char *want)
{
    const char *p = json_at(js, key);
    if (!p) TM3_FAIL("stats: no key \"%s\"", key);
    char q[300];
    snprintf(q, sizeof q, "\"%s\"", want);
    if (strncmp(p, q, strlen(q))) TM3_FAIL("stats: \"%s\" is %.40s, expected %s", key, p, q);
}

/* The scratch images a and b have the same size and the same RGB. */
static void same_image(const char *a, const char *b)
{
    uint32_t w, h, w2, h2;
    uint8_t *ia, *ib;
    char err[512];
    CHECK(image_read_rgb(tm3test_tmp_path(a), &w, &h, &ia, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_rgb(tm3test_tmp_path(b), &w2, &h2, &ib, err, sizeof err) == IMAGE_OK);
    CHECK(w == w2 && h == h2 && memcmp(ia, ib, (size_t)w * h * 3) == 0);
    free(ia);
    free(ib);
}

/* Render and read back the stats; fails unless tm3 exits 0. */
static void render_ok(struct tool_run *r, char *js, size_t jslen, double timeout_s, const char *const *args)
{
    tm3(r, timeout_s, args);
    if (r->code != 0) TM3_FAIL("tm3 render %s: exit %d, stderr: %s", args[1], r->code, r->err);
    slurp(tm3test_tmp_path("stats.json"), js, jslen);
    if (!js[0]) TM3_FAIL("tm3 render %s wrote no stats", args[1]);
}

/* Every field of the stats is there and agrees with the run's facts. */
static void check_stats(const char *js, const char *scene, uint32_t tris, uint32_t w, uint32_t h, int hierarchy,
                        const char *traversal, double max_mismatch)
{
    json_string_is(js, "scene", scene);
    CHECK_EQ_U64(json_number(js, "triangles"), tris);
    CHECK_EQ_U64(json_number(js, "width"), w);
    CHECK_EQ_U64(json_number(js, "height"), h);
    double cycles = json_number(js, "cycles"), clock = json_number(js, "clock_hz");
    CHECK(cycles > 0 && clock == 50e6);
    CHECK(json_number(js, "run_cycles") >= cycles);
    CHECK(fabs(json_number(js, "hw_seconds") - cycles / clock) <= 1e-8 * cycles / clock);
    CHECK(json_number(js, "wall_seconds") > 0);
    CHECK(json_number(js, "total_seconds") >= json_number(js, "wall_seconds"));
    double tt = json_number(js, "triangle_tests"), nt = json_number(js, "node_tests");
    CHECK(tt > 0);
    if (hierarchy) CHECK(nt > 0);
    else CHECK(nt == 0 && tt >= (double)w * h * tris); /* brute force: every ray against every triangle */
    double util = json_number(js, "datapath_utilization");
    CHECK(util > 0.3 && util <= 1.0);
    double mm = json_number(js, "mismatch_vs_reference"), px = json_number(js, "pixels");
    CHECK_EQ_U64(px, (uint64_t)w * h);
    CHECK_EQ_U64(json_number(js, "mismatched_pixels"), llround(mm * px));
    double hits = json_number(js, "hit_pixels");
    CHECK(hits > px / 20 && hits < px); /* the scene is in view and does not fill it */
    if (!(mm <= max_mismatch)) TM3_FAIL("%s: mismatch_vs_reference %.4f above the bound %.2f", scene, mm, max_mismatch);
    /* the default formats, and a depth error small against the quantisation of the world */
    CHECK_EQ_U64(json_number(js, "dir_bits"), 16);
    CHECK_EQ_U64(json_number(js, "div_bits"), 31);
    double de = json_number(js, "depth_error_mean"), dm = json_number(js, "depth_error_max");
    if (!(de >= 0 && de < 1e-3 && dm >= de && dm < 0.05))
        TM3_FAIL("%s: depth error mean %.3g, max %.3g", scene, de, dm);
    /* four distinct live-at-the-time chip processes */
    const char *p = json_at(js, "fpga_pids");
    CHECK(p && *p == '[');
    long pid[4];
    CHECK(sscanf(p, "[%ld,%ld,%ld,%ld]", &pid[0], &pid[1], &pid[2], &pid[3]) == 4);
    for (int i = 0; i < 4; i++) {
        CHECK(pid[i] > 1 && pid[i] != getpid());
        for (int k = 0; k < i; k++) CHECK(pid[i] != pid[k]);
    }
    if (hierarchy) {
        json_string_is(js, "traversal", traversal);
        CHECK(json_number(js, "controllers") == 2 && json_number(js, "nodes") > 1);
        CHECK(!strncmp(json_at(js, "hierarchy"), "true", 4));
        /* every leaf test sends its leaf's triangles: at least one record, 3 ray slots */
        double leaves = json_number(js, "leaf_tests");
        CHECK(leaves > 0 && 3 * leaves <= tt);
        CHECK(json_number(js, "token_handovers") > 0); /* two controllers took turns */
        double busy = json_number(js, "datapath_busy_cycles"), bub = json_number(js, "datapath_bubbles");
        CHECK(fabs(busy / cycles - util) < 1e-6);
        CHECK(bub > 0 && busy + bub <= json_number(js, "run_cycles")); /* bubbles fit between first and last */
    } else {
        CHECK(json_is_null(js, "traversal") && json_is_null(js, "controllers"));
        CHECK(json_is_null(js, "leaf_tests") && json_is_null(js, "token_handovers"));
        CHECK(!strncmp(json_at(js, "hierarchy"), "false", 5));
    }
    json_string_is(js, "fidelity", "fast");
    CHECK(json_number(js, "tiles") >= 1);
    double fill = json_number(js, "fill");
    CHECK(fill > 0.3 && fill <= 1.0);
}

/* All five scenes through the hierarchy at 64x64 under one traversal rule. */
static void scenes_through_hierarchy(const char *traversal, double bound)
{
    char js[8192];
    struct tool_run r;
    for (size_t i = 0; i < scene_count(); i++) {
        const char *name = scene_name(i);
        const char *args[] = {"render", name, "-W", "64", "-H", "64", "-o", "out.png", "--stats", "stats.json",
                              "--traversal", traversal, NULL};
        render_ok(&r, js, sizeof js, 60, args);
        check_stats(js, name, scene_triangle_count(i), 64, 64, 1, traversal, bound);
        json_string_is(js, "output", "out.png");
        CHECK_EQ_U64(json_number(js, "tiles"), 8);
        /* the summary paragraph */
        CHECK_STR_CONTAINS(r.out, name);
        CHECK_STR_CONTAINS(r.out, "cycles");
        CHECK_STR_CONTAINS(r.out, "double-precision reference");
        uint32_t w, h;
        uint8_t *rgb;
        char err[512];
        if (image_read_rgb(tm3test_tmp_path("out.png"), &w, &h, &rgb, err, sizeof err) != IMAGE_OK) TM3_FAIL("%s", err);
        CHECK(w == 64 && h == 64);
        /* not a blank picture: the top-left corner is background, some pixel is not */
        int differs = 0;
        for (size_t k = 0; k < 64 * 64 && !differs; k++) differs = memcmp(rgb + 3 * k, rgb, 3) != 0;
        CHECK(differs);
        free(rgb);
        printf("%s %s: mismatch %.4f, %.0f cycles, wall %.2f s\n", name, traversal,
               json_number(js, "mismatch_vs_reference"), json_number(js, "cycles"), json_number(js, "wall_seconds"));
    }
}

TM3_TEST(render_cmd_scenes_paper) { scenes_through_hierarchy("paper", MISMATCH_PAPER_MAX); }
TM3_TEST(render_cmd_scenes_exact) { scenes_through_hierarchy("exact", MISMATCH_EXACT_MAX); }

/* Brute force on FPGA 0 alone: the biggest scene at a tiny size, two small ones at
 * 32x32 in both fidelities (same cycles, same picture); the test count is exact. */
TM3_TEST(render_cmd_brute_force)
{
    static const struct { const char *name; const char *size; uint32_t n; } cases[] = {
        {"landscape-a", "8", 8}, {"sphere", "32", 32}, {"tm3-model", "32", 32}};
    char js[8192], js2[8192];
    struct tool_run r;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const char *args[] = {"render", cases[i].name, "-W", cases[i].size, "-H", cases[i].size, "--hierarchy",
                              "off", "-o", "fast.png", "--stats", "stats.json", NULL};
        render_ok(&r, js, sizeof js, 60, args);
        uint32_t tris = 0;
        for (size_t k = 0; k < scene_count(); k++)
            if (!strcmp(scene_name(k), cases[i].name)) tris = scene_triangle_count(k);
        check_stats(js, cases[i].name, tris, cases[i].n, cases[i].n, 0, NULL, MISMATCH_EXACT_MAX);
        /* tiles of n/8 rows; each group of 3 rays (the last of a tile may be short) tests all triangles in 3 slots */
        uint32_t rows = (cases[i].n + 7) / 8, tile = rows * cases[i].n, tiles = cases[i].n / rows;
        CHECK_EQ_U64(json_number(js, "tiles"), tiles);
        CHECK_EQ_U64(json_number(js, "triangle_tests"), (uint64_t)tiles * ((tile + 2) / 3) * 3 * tris);
        if (i == 0) continue;
        const char *cyc[] = {"render", cases[i].name, "-W", cases[i].size, "-H", cases[i].size, "--hierarchy",
                             "off", "--fidelity", "cycle", "-o", "cycle.png", "--stats", "stats.json", NULL};
        render_ok(&r, js2, sizeof js2, 60, cyc);
        json_string_is(js2, "fidelity", "cycle");
        CHECK_EQ_U64(json_number(js2, "cycles"), json_number(js, "cycles"));
        CHECK_EQ_U64(json_number(js2, "run_cycles"), json_number(js, "run_cycles"));
        same_image("fast.png", "cycle.png");
    }
}

/* EXR: the same RGB as PNG, ids of the mesh (misses 0xffffffff), t the distance
 * from the eye in scene units, u and v barycentrics. */
TM3_TEST(render_cmd_exr_channels)
{
    struct tool_run r;
    char js[8192];
    const char *png[] = {"render", "sphere", "-W", "32", "-H", "32", "-o", "a.png", "--stats", "stats.json", NULL};
    render_ok(&r, js, sizeof js, 30, png);
    const char *exr[] = {"render", "sphere", "-W", "32", "-H", "32", "-o", "a.exr", "--quiet", NULL};
    tm3(&r, 30, exr);
    CHECK_EQ_I64(r.code, 0);
    CHECK(r.out[0] == 0); /* --quiet */
    char err[512];
    uint32_t w, h;
    uint8_t *p, *e;
    uint32_t *id;
    float *t, *u, *v;
    CHECK(image_read_rgb(tm3test_tmp_path("a.png"), &w, &h, &p, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_rgb(tm3test_tmp_path("a.exr"), &w, &h, &e, err, sizeof err) == IMAGE_OK);
    CHECK(w == 32 && h == 32 && memcmp(p, e, 32 * 32 * 3) == 0);
    CHECK(image_read_channel_u32(tm3test_tmp_path("a.exr"), "id", &id, &w, &h, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_channel(tm3test_tmp_path("a.exr"), "t", &t, &w, &h, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_channel(tm3test_tmp_path("a.exr"), "u", &u, &w, &h, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_channel(tm3test_tmp_path("a.exr"), "v", &v, &w, &h, err, sizeof err) == IMAGE_OK);
    uint32_t hits = 0;
    for (uint32_t i = 0; i < 32 * 32; i++) {
        if (id[i] == IMAGE_ID_MISS) {
            CHECK(isnan(t[i]));
            continue;
        }
        hits++;
        CHECK(id[i] < 2048);
        CHECK(u[i] >= 0 && v[i] >= 0 && u[i] + v[i] <= 1.0001f);
        /* eye (0,-32,10), sphere of radius 10 at the origin: every hit lies 23.5 .. 33.5 away */
        CHECK(t[i] > 23.0f && t[i] < 34.0f);
    }
    CHECK_EQ_U64(hits, json_number(js, "hit_pixels"));
    /* the centre pixels look straight at the sphere: t = |eye| - 10 */
    float tc = t[16 * 32 + 16];
    CHECK(fabsf(tc - (float)(sqrt(32.0 * 32 + 10 * 10) - 10)) < 0.2f);
    free(p);
    free(e);
    free(id);
    free(t);
    free(u);
    free(v);
}

/* A mesh file with the automatic camera: framed (no hit on the border, a good
 * share inside), and an explicit camera (with an up vector) works too. */
TM3_TEST(render_cmd_mesh_file)
{
    struct mesh m;
    char err[512], js[8192];
    CHECK(scene_build("tm3-model", &m, NULL, err, sizeof err) == 0);
    CHECK(scene_write_obj(&m, tm3test_tmp_path("board.obj"), err, sizeof err) == 0);
    mesh_free(&m);
    struct tool_run r;
    const char *args[] = {"render", "board.obj", "-W", "48", "-H", "32", "-o", "f.exr", "--stats", "stats.json",
                          NULL};
    render_ok(&r, js, sizeof js, 30, args);
    check_stats(js, "board.obj", 1304, 48, 32, 1, "paper", MISMATCH_PAPER_MAX);
    uint32_t *id, w, h;
    CHECK(image_read_channel_u32(tm3test_tmp_path("f.exr"), "id", &id, &w, &h, err, sizeof err) == IMAGE_OK);
    uint32_t hits = 0;
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            int border = x == 0 || y == 0 || x == w - 1 || y == h - 1;
            if (id[y * w + x] == IMAGE_ID_MISS) continue;
            hits++;
            if (border) TM3_FAIL("the automatic camera cuts the mesh at pixel (%u,%u)", x, y);
        }
    CHECK(hits > w * h / 10);
    free(id);
    const char *cam[] = {"render", "board.obj", "-W", "32", "-H", "32", "--camera", "0,-300,300:0,-6,0:45:0,0,1",
                         "--stats", "stats.json", "--traversal", "exact", NULL};
    render_ok(&r, js, sizeof js, 30, cam);
    check_stats(js, "board.obj", 1304, 32, 32, 1, "exact", MISMATCH_EXACT_MAX);
    /* the mesh the repo ships for README's example, with README's camera */
    char torus[1200], *root = NULL;
    snprintf(torus, sizeof torus, "%s/..", tm3test_bindir());
    CHECK((root = realpath(torus, NULL)) != NULL);
    snprintf(torus, sizeof torus, "%s/scenes/meshes/torus.obj", root);
    free(root);
    const char *shipped[] = {"render", torus, "--camera", "0,-5,2:0,0,0:40", "-W", "32", "-H", "32", "--stats",
                             "stats.json", NULL};
    render_ok(&r, js, sizeof js, 30, shipped);
    CHECK_EQ_I64((int64_t)json_number(js, "triangles"), 1024);
    CHECK(json_number(js, "hit_pixels") > 32 * 32 / 10);
}

/* No file in the scratch directory but the ones named (the inputs). */
static void only_files(const char *const *keep)
{
    DIR *dir = opendir(tm3test_tmpdir());
    CHECK(dir != NULL);
    struct dirent *e;
    while ((e = readdir(dir))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        int ok = 0;
        for (int i = 0; keep[i]; i++) ok |= !strcmp(e->d_name, keep[i]);
        if (!ok) TM3_FAIL("a failed render left '%s' behind", e->d_name);
    }
    closedir(dir);
}

/* Every error: the exit status, a one-line message naming the problem, no output. */
TM3_TEST(render_cmd_errors)
{
    FILE *f = fopen(tm3test_tmp_path("garbage.obj"), "w");
    CHECK(f != NULL);
    fputs("this is not\x01\x02 a mesh {{{\n", f);
    fclose(f);
    f = fopen(tm3test_tmp_path("empty.obj"), "w");
    CHECK(f != NULL);
    fputs("# no faces\nv 0 0 0\nv 1 0 0\n", f);
    fclose(f);
    f = fopen(tm3test_tmp_path("afile"), "w");
    CHECK(f != NULL);
    fclose(f);
    CHECK(mkdir(tm3test_tmp_path("adir"), 0700) == 0);
    static const struct { int code; const char *args[12]; const char *msg; } cases[] = {
        {2, {"render", NULL}, "no scene given"},
        {2, {"render", "sphere", "--bogus", NULL}, "unknown option '--bogus'"},
        {2, {"render", "sphere", "tm3-model", NULL}, "more than one scene"},
        {2, {"render", "sphere", "-W", "0", NULL}, "-W '0': the image width must be an integer in 1..16384"},
        {2, {"render", "sphere", "-H", "16385", NULL}, "-H '16385': the image height must be"},
        {2, {"render", "sphere", "-W", NULL}, "-W needs a number"},
        {2, {"render", "sphere", "--camera", "1,2:3,4,5", NULL}, "--camera '1,2:3,4,5': expected EYE:LOOK"},
        {2, {"render", "sphere", "--camera", "1,2,3:1,2,3", NULL}, "the eye and the look-at point are the same"},
        {2, {"render", "sphere", "--camera", "0,-30,0:0,0,0:200", NULL}, "between 0 and 180 degrees"},
        {2, {"render", "sphere", "--camera", "0,-30,0:0,0,0:40:0,1,0", NULL}, "parallel to its view direction"},
        {2, {"render", "sphere", "--camera", "0,-1e9,0:0,0,0", NULL}, "move the eye closer"},
        {2, {"render", "sphere", "--camera", "nan,0,0:0,0,0", NULL}, "EYE's x component 'nan' is not a finite number"},
        {2, {"render", "sphere", "--hierarchy", "maybe", NULL}, "--hierarchy 'maybe': expected on or off"},
        {2, {"render", "sphere", "--traversal", "fast", NULL}, "expected paper or exact"},
        {2, {"render", "sphere", "--controllers", "7", NULL}, "expected 1 to 6"},
        {2, {"render", "sphere", "--fidelity", "slow", NULL}, "expected cycle, fast, untimed or auto"},
        {2, {"render", "sphere", "--dir-bits", "3", NULL}, "--dir-bits '3': expected an integer in 4..16"},
        {2, {"render", "sphere", "--dir-bits", "17", NULL}, "--dir-bits '17': expected an integer in 4..16"},
        {2, {"render", "sphere", "--div-bits", "15", NULL}, "--div-bits '15': expected an integer in 16..31"},
        {2, {"render", "sphere", "--div-bits", "32x", NULL}, "--div-bits '32x': expected an integer in 16..31"},
        {2, {"render", "sphere", "--div-bits", NULL}, "--div-bits '': expected an integer"},
        {2, {"render", "sphere", "--hierarchy", "off", "--traversal", "exact", NULL}, "means nothing with --hierarchy off"},
        {2, {"render", "sphere", "-o", "out.bmp", NULL}, "unsupported image type"},
        {2, {"render", "sphere", "-o", "x.png", "--stats", "x.png", NULL}, "name the same file"},
        {1, {"render", "nosuchscene", NULL}, "'nosuchscene' is neither a built-in scene (landscape-a"},
        {1, {"render", "/nonexistent/mesh.obj", NULL}, "No such file or directory"},
        {1, {"render", "adir", NULL}, "adir"},
        {1, {"render", "garbage.obj", NULL}, "garbage.obj"},
        {1, {"render", "empty.obj", NULL}, "empty.obj"},
        {1, {"render", "sphere", "-o", "/nonexistent/dir/out.png", NULL}, "cannot write '/nonexistent/dir/out.png'"},
        {2, {"render", "sphere", "-o", "adir", NULL}, "unsupported image type"},
        {1, {"render", "sphere", "-o", "adir.png/x.png", NULL}, "cannot write 'adir.png/x.png'"},
        {1, {"render", "sphere", "-o", "afile/x.png", NULL}, "'afile' is not a directory"},
        {1, {"render", "sphere", "--stats", "/nonexistent/s.json", NULL}, "cannot write '/nonexistent/s.json'"},
        {1, {"--board", "none.sock", "render", "sphere", "-o", "o.png", "--stats", "s.json", NULL}, "none.sock"},
    };
    struct tool_run r;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        tm3(&r, 20, cases[i].args);
        int code = cases[i].code;
        if (r.code != code)
            TM3_FAIL("case %zu (%s): exit %d, expected %d; stderr: %s", i, cases[i].msg, r.code, code, r.err);
        CHECK_STR_CONTAINS(r.err, cases[i].msg);
        CHECK(!strncmp(r.err, "tm3", 3));          /* says who is speaking */
        /* one line, and for a usage error one more pointing at the help */
        const char *nl = strchr(r.err, '\n');
        CHECK(nl != NULL);
        if (code == 2) CHECK_STR_CONTAINS(nl + 1, "(see tm3 render --help)\n");
        else CHECK(nl[1] == 0);
        CHECK(r.out[0] == 0);
        static const char *const keep[] = {"garbage.obj", "empty.obj", "afile", "adir", NULL};
        only_files(keep);
    }
}

/* --help, tm3 --help, the summary, --quiet, and the progress rule: a bar on stderr
 * only with --progress (stderr is no terminal here) and only past one second. */
TM3_TEST(render_cmd_help_and_progress)
{
    struct tool_run r;
    const char *help[] = {"render", "--help", NULL};
    tm3(&r, 10, help);
    CHECK_EQ_I64(r.code, 0);
    static const char *const words[] = {"-W, --width", "-H, --height", "-o FILE", "--camera EYE:LOOK[:FOV[:UP]]",
                                        "--stats FILE", "--traversal paper|exact", "--controllers N",
                                        "--profile prototype|enhanced", "--trace FILE", "--trace-filter SPEC",
                                        "--hierarchy on|off", "--fidelity cycle|fast", "--no-reference",
                                        "--quiet", "--progress", "--tile-rows", "landscape-a", "exit status"};
    for (size_t i = 0; i < sizeof words / sizeof words[0]; i++) CHECK_STR_CONTAINS(r.out, words[i]);
    const char *top[] = {"--help", NULL};
    tm3(&r, 10, top);
    CHECK_STR_CONTAINS(r.out, "render SCENE");
    char js[8192];
    /* not a terminal, no --progress: never a bar; --no-reference: no mismatch */
    const char *plain[] = {"render", "sphere", "-W", "32", "-H", "32", "--no-reference", "--stats", "stats.json",
                           NULL};
    render_ok(&r, js, sizeof js, 30, plain);
    CHECK(!strstr(r.err, "render ["));
    CHECK(json_is_null(js, "mismatch_vs_reference") && json_is_null(js, "mismatched_pixels"));
    CHECK_STR_CONTAINS(r.out, "--no-reference");
    /* --progress: the bar appears iff the render took over a second (both ways checked) */
    const char *prog[] = {"render", "sphere", "-W", "64", "-H", "64", "--hierarchy", "off", "--progress",
                          "--stats", "stats.json", "--quiet", NULL};
    render_ok(&r, js, sizeof js, 60, prog);
    CHECK(r.out[0] == 0);
    double wall = json_number(js, "wall_seconds");
    if (wall > 1.3) {
        CHECK_STR_CONTAINS(r.err, "render [");
        CHECK_STR_CONTAINS(r.err, "100%");
    } else if (wall < 0.9) {
        CHECK(!strstr(r.err, "render ["));
    }
    printf("brute-force sphere 64x64: %.2f s wall; stderr: %s\n", wall, r.err);
    /* one tile: a line before the end can only come from the jig's live count
     * (RUN_PROGRESS), so it must name some pixels, not all, and say what is left */
    const char *one[] = {"render", "landscape-a", "-W", "320", "-H", "320", "--tile-rows", "320", "--progress",
                         "--stats", "stats.json", "--quiet", NULL};
    render_ok(&r, js, sizeof js, 120, one);
    wall = json_number(js, "wall_seconds");
    if (wall > 1.5) { /* the first line comes after 1 s */
        unsigned long long done = 0, total = 0;
        const char *line = strstr(r.err, "render [");
        CHECK(line != NULL);
        const char *nums = strstr(line, "%  ");
        CHECK(nums != NULL && sscanf(nums + 3, "%llu/%llu pixels", &done, &total) == 2);
        CHECK_EQ_U64(total, 320 * 320);
        if (!(done > 0 && done < total)) TM3_FAIL("the first progress line of one tile says %llu of %llu pixels", done, total);
        CHECK_STR_CONTAINS(line, "s left");
    }
    printf("landscape-a 320x320 in one tile: %.2f s wall (live progress checked past 1.5 s)\n", wall);
}

/* --trace through the whole render path (hierarchy unit): same cycles, same
 * pixels, and the trace holds the hierarchy's traffic. */
TM3_TEST(render_cmd_trace_changes_nothing)
{
    struct tool_run r;
    char js[8192], js2[8192];
    const char *plain[] = {"render", "tm3-model", "-W", "24", "-H", "24", "-o", "plain.png", "--stats",
                           "stats.json", "--no-reference", "--quiet", NULL};
    render_ok(&r, js, sizeof js, 60, plain);
    const char *traced[] = {"render", "tm3-model", "-W", "24", "-H", "24", "-o", "traced.png", "--stats",
                            "stats.json", "--no-reference", "--quiet", "--trace", "t.pcap", NULL};
    render_ok(&r, js2, sizeof js2, 60, traced);
    CHECK_EQ_U64(json_number(js, "cycles"), json_number(js2, "cycles"));
    CHECK_EQ_U64(json_number(js, "run_cycles"), json_number(js2, "run_cycles"));
    char err[512];
    uint32_t w, h;
    uint8_t *a, *b;
    CHECK(image_read_rgb(tm3test_tmp_path("plain.png"), &w, &h, &a, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_rgb(tm3test_tmp_path("traced.png"), &w, &h, &b, err, sizeof err) == IMAGE_OK);
    CHECK(memcmp(a, b, (size_t)w * h * 3) == 0);
    free(a);
    free(b);
    const char *sum[] = {"trace", "summary", tm3test_tmp_path("t.pcap"), NULL};
    tm3(&r, 30, sum);
    CHECK_EQ_I64(r.code, 0);
    CHECK(strstr(r.out, "1->0") != NULL && strstr(r.out, "2->1") != NULL); /* hierarchy -> isect, jig -> hierarchy */
    const char *bad[] = {"render", "sphere", "--trace", "t.txt", NULL};
    tm3(&r, 30, bad);
    CHECK_EQ_I64(r.code, 2);
    CHECK(strstr(r.err, "--trace") != NULL);
    const char *orphan[] = {"render", "sphere", "--trace-filter", "chips=0", NULL};
    tm3(&r, 30, orphan);
    CHECK_EQ_I64(r.code, 2);
}

/* The enhanced profile (paper section 6): the same image in fewer cycles at twice
 * the clock; cycle fidelity is refused with it. */
TM3_TEST(render_cmd_profile_enhanced)
{
    struct tool_run r;
    char js[8192], js2[8192];
    const char *proto[] = {"render", "landscape-a", "-W", "32", "-H", "32", "-o", "proto.png", "--stats",
                           "stats.json", "--no-reference", "--quiet", NULL};
    render_ok(&r, js, sizeof js, 60, proto);
    const char *enh[] = {"render", "landscape-a", "-W", "32", "-H", "32", "-o", "enh.png", "--stats", "stats.json",
                         "--no-reference", "--quiet", "--profile", "enhanced", NULL};
    render_ok(&r, js2, sizeof js2, 60, enh);
    json_string_is(js, "profile", "prototype");
    json_string_is(js2, "profile", "enhanced");
    CHECK_EQ_U64(json_number(js2, "controllers"), 6);
    CHECK_EQ_U64(json_number(js2, "clock_hz"), 100000000);
    double c1 = json_number(js, "cycles"), c2 = json_number(js2, "cycles");
    printf("landscape-a 32x32: prototype %.0f cycles, enhanced %.0f (%.2fx)\n", c1, c2, c1 / c2);
    CHECK(c2 * 3 < c1); /* 3x the tests per cycle at the least (2 pipes, 1-cycle reads) */
    CHECK(json_number(js2, "datapath_utilization") <= 1.0);
    char err[512];
    uint32_t w, h;
    uint8_t *a, *b;
    CHECK(image_read_rgb(tm3test_tmp_path("proto.png"), &w, &h, &a, err, sizeof err) == IMAGE_OK);
    CHECK(image_read_rgb(tm3test_tmp_path("enh.png"), &w, &h, &b, err, sizeof err) == IMAGE_OK);
    CHECK(memcmp(a, b, (size_t)w * h * 3) == 0);
    free(a);
    free(b);
    const char *bad[] = {"render", "sphere", "--profile", "enhanced", "--fidelity", "cycle", NULL};
    tm3(&r, 30, bad);
    CHECK_EQ_I64(r.code, 2);
    const char *bad2[] = {"render", "sphere", "--profile", "fastest", NULL};
    tm3(&r, 30, bad2);
    CHECK_EQ_I64(r.code, 2);
}

/* --dir-bits and --div-bits (docs/datapath.md §8): the stats name the formats;
 * coarser directions cost accuracy and no cycles in brute force; a narrower
 * divider costs depth accuracy (the triangle ids stay) and saves cycles. */
TM3_TEST(render_cmd_number_formats)
{
    struct tool_run r;
    char js[8192], jd[8192], jv[8192];
    const char *full[] = {"render", "sphere", "-W", "40", "-H", "40", "--hierarchy", "off", "--stats", "stats.json",
                          "--quiet", NULL};
    render_ok(&r, js, sizeof js, 60, full);
    const char *dir[] = {"render", "sphere", "-W", "40", "-H", "40", "--hierarchy", "off", "--stats", "stats.json",
                         "--dir-bits", "6", NULL};
    render_ok(&r, jd, sizeof jd, 60, dir);
    CHECK_STR_CONTAINS(r.out, "6-bit ray directions");
    const char *div[] = {"render", "sphere", "-W", "40", "-H", "40", "--hierarchy", "off", "--stats", "stats.json",
                         "--div-bits", "16", "--quiet", NULL};
    render_ok(&r, jv, sizeof jv, 60, div);
    CHECK_EQ_U64(json_number(js, "dir_bits"), 16);
    CHECK_EQ_U64(json_number(js, "div_bits"), 31);
    CHECK_EQ_U64(json_number(jd, "dir_bits"), 6);
    CHECK_EQ_U64(json_number(jv, "div_bits"), 16);
    double m0 = json_number(js, "mismatch_vs_reference"), md = json_number(jd, "mismatch_vs_reference");
    double e0 = json_number(js, "depth_error_mean"), ev = json_number(jv, "depth_error_mean");
    printf("sphere 40x40 brute force: mismatch %.4f (16-bit directions) vs %.4f (6-bit); depth error %.3g (31-bit "
           "divider) vs %.3g (16-bit); cycles %.0f / %.0f / %.0f\n", m0, md, e0, ev, json_number(js, "cycles"),
           json_number(jd, "cycles"), json_number(jv, "cycles"));
    CHECK(md > m0);
    CHECK(ev > e0);
    CHECK(e0 >= 0 && e0 < 1e-3);
    CHECK(json_number(jv, "depth_error_max") >= ev);
    CHECK_EQ_U64(json_number(jd, "cycles"), json_number(js, "cycles"));
    CHECK(json_number(jv, "cycles") < json_number(js, "cycles"));
}

/* Without the image module (TM3_IMAGE_MODULE names a missing file) a render that
 * writes an EXR stops before the board starts, says why and leaves no file; one
 * that writes a PNG (libpng, no module) or only its stats still runs; export-pov's
 * silhouette comparison stops before povray. */
TM3_TEST(render_cmd_without_image_module)
{
    CHECK(setenv("TM3_IMAGE_MODULE", "/nonexistent/libtm3image.so", 1) == 0);
    struct tool_run r;
    const char *png[] = {"render", "sphere", "-W", "16", "-H", "16", "-o", "x.png", "--quiet", NULL};
    tm3(&r, 30, png);
    if (r.code != 0) TM3_FAIL("a PNG render without the image module exited %d: %s", r.code, r.err);
    static const char *const png_only[] = {"x.png", NULL};
    only_files(png_only);
    CHECK(unlink(tm3test_tmp_path("x.png")) == 0);
    const char *img[] = {"render", "sphere", "-W", "16", "-H", "16", "-o", "x.exr", "--stats", "stats.json", NULL};
    double t0 = tm3test_now_s();
    tm3(&r, 30, img);
    CHECK_EQ_I64(r.code, 1);
    CHECK_STR_CONTAINS(r.err, "tm3 render: image support (OpenImageIO) is not available: /nonexistent/libtm3image.so");
    CHECK(tm3test_now_s() - t0 < 5);
    static const char *const none[] = {NULL};
    only_files(none);
    char js[8192];
    const char *stats[] = {"render", "sphere", "-W", "16", "-H", "16", "--stats", "stats.json", "--quiet", NULL};
    render_ok(&r, js, sizeof js, 30, stats);
    CHECK(json_number(js, "hit_pixels") > 0);
    /* export-pov --silhouette --render reads povray's PNG back: refused before povray runs */
    const char *pov[] = {"export-pov", "sphere", "-W", "16", "-H", "16", "-o", "s.pov", "--render", "s.png",
                         "--silhouette", NULL};
    tm3(&r, 30, pov);
    CHECK_EQ_I64(r.code, 1);
    CHECK_STR_CONTAINS(r.err, "tm3 export-pov: image support (OpenImageIO) is not available");
    static const char *const stats_only[] = {"stats.json", NULL};
    only_files(stats_only);
    unsetenv("TM3_IMAGE_MODULE");
}

/* Like tm3(), but a standing board may still be busy with the last command's
 * connection for a moment: retry while it says so (at most 5 s). */
static void tm3_board(struct tool_run *r, double timeout_s, const char *const *args)
{
    double deadline = tm3test_now_s() + 5;
    for (;;) {
        tm3(r, timeout_s, args);
        if (r->code == 0 || !strstr(r->err, "busy") || tm3test_now_s() > deadline) return;
        struct timespec ts = {0, 5000000};
        nanosleep(&ts, NULL);
    }
}

/* Start tm3emu on <scratch>/board.sock (into sock), with --link-latency LATENCY
 * unless it is NULL; its pid. */
static pid_t standing_board(char *sock, size_t socklen, const char *latency)
{
    snprintf(sock, socklen, "%s/board.sock", tm3test_tmpdir());
    char emu[PATH_MAX + 16], dir[PATH_MAX];
    if (!realpath(tm3test_bindir(), dir)) TM3_FAIL("bin directory %s: %s", tm3test_bindir(), strerror(errno));
    snprintf(emu, sizeof emu, "%s/tm3emu", dir);
    unlink(sock);
    char *argv[] = {emu, "--socket", sock, latency ? "--link-latency" : NULL, (char *)latency, NULL};
    pid_t pid = tm3test_spawn_quiet(argv);
    double deadline = tm3test_now_s() + 5;
    for (struct stat st; stat(sock, &st) != 0 || !S_ISSOCK(st.st_mode);) {
        if (tm3test_now_s() > deadline || waitpid(pid, NULL, WNOHANG) == pid) {
            kill(pid, SIGKILL);
            TM3_FAIL("tm3emu --socket %s did not come up", sock);
        }
        struct timespec ts = {0, 2000000};
        nanosleep(&ts, NULL);
    }
    return pid;
}

/* SIGTERM the standing board and check it exits 0. */
static void standing_board_stop(pid_t pid)
{
    kill(pid, SIGTERM);
    int status;
    CHECK(waitpid(pid, &status, 0) == pid && WIFEXITED(status) && WEXITSTATUS(status) == 0);
}

/* A render on a standing board (tm3_board) that must exit 0 (what names it in the
 * failure), its stats read into js. */
static void board_render_ok(struct tool_run *r, char *js, size_t jslen, const char *what, const char *const *args)
{
    tm3_board(r, 60, args);
    if (r->code != 0) TM3_FAIL("%s: exit %d, stderr: %s", what, r->code, r->err);
    slurp(tm3test_tmp_path("stats.json"), js, jslen);
}

/* tm3 render's --OPTION: each of the bad values, and the value missing, is a usage
 * error "expected an integer in RANGE (UNIT)" pointing at --help, which names
 * "--OPTION N" (r is left with the --help run). */
static void option_bad_values(struct tool_run *r, const char *option, const char *range, const char *unit,
                              const char *const *bad, size_t nbad)
{
    for (size_t i = 0; i < nbad; i++) {
        const char *args[] = {"render", "sphere", option, bad[i], NULL};
        tm3(r, 20, args);
        CHECK_EQ_I64(r->code, 2);
        char want[112];
        snprintf(want, sizeof want, "tm3 render: %s '%s': expected an integer in %s (%s)\n", option, bad[i], range,
                 unit);
        CHECK_STR_CONTAINS(r->err, want);
        CHECK_STR_CONTAINS(r->err, "(see tm3 render --help)");
    }
    const char *missing[] = {"render", "sphere", option, NULL};
    tm3(r, 20, missing);
    CHECK_EQ_I64(r->code, 2);
    char want[96];
    snprintf(want, sizeof want, "%s '': expected an integer in %s", option, range);
    CHECK_STR_CONTAINS(r->err, want);
    const char *help[] = {"render", "--help", NULL};
    tm3(r, 10, help);
    snprintf(want, sizeof want, "%s N", option);
    CHECK_STR_CONTAINS(r->out, want);
}

/* --link-latency N (register LINK_LATENCY, docs/protocol.md §3): the stats name the
 * latency the render ran with; longer links, same image, more cycles; the trace
 * header names it; a standing board gets its own latency back (tm3 info shows it);
 * bad values are usage errors. */
TM3_TEST(render_cmd_link_latency)
{
    struct tool_run r;
    char js4[8192], js8[8192];
    const char *dflt[] = {"render", "tm3-model", "-W", "24", "-H", "24", "--stats", "stats.json", "--no-reference",
                          "--quiet", NULL};
    render_ok(&r, js4, sizeof js4, 60, dflt);
    const char *longer[] = {"render", "tm3-model", "-W", "24", "-H", "24", "--stats", "stats.json", "--no-reference",
                            "--link-latency", "8", "--trace", "t.tm3trace", NULL};
    render_ok(&r, js8, sizeof js8, 60, longer);
    CHECK_EQ_U64(json_number(js4, "link_latency"), 4); /* tm3emu's default, left as it is */
    CHECK_EQ_U64(json_number(js8, "link_latency"), 8);
    CHECK_STR_CONTAINS(r.out, "8-cycle link latency");
    double c4 = json_number(js4, "cycles"), c8 = json_number(js8, "cycles");
    printf("tm3-model 24x24: %.0f cycles with 4-cycle links, %.0f with 8-cycle links\n", c4, c8);
    CHECK(c8 > c4);
    CHECK(json_number(js8, "run_cycles") > json_number(js4, "run_cycles"));
    const char *h4 = json_at(js4, "image_hash"), *h8 = json_at(js8, "image_hash");
    CHECK(h4 && h8 && !strncmp(h4, h8, 19)); /* "0123456789abcdef" with its quotes */
    /* the trace's header (tm3_trace_file_hdr) names the latency of every chip link */
    uint8_t hdr[128];
    FILE *f = fopen(tm3test_tmp_path("t.tm3trace"), "rb");
    CHECK(f && fread(hdr, 1, sizeof hdr, f) == sizeof hdr);
    fclose(f);
    for (unsigned l = 0; l < 16; l++) CHECK_EQ_U64(hdr[64 + 2 * l] | hdr[65 + 2 * l] << 8, l % 5 ? 8 : 0);

    /* A standing board started with 6-cycle links: a render at 8 leaves it at 6. */
    char sock[600];
    pid_t pid = standing_board(sock, sizeof sock, "6");
    const char *info_json[] = {"--board", sock, "info", "--json", NULL};
    tm3_board(&r, 10, info_json);
    CHECK_EQ_I64(r.code, 0);
    CHECK_STR_CONTAINS(r.out, "\"link_latency\":6,");
    const char *on_board[] = {"--board", sock, "render", "sphere", "-W", "16", "-H", "16", "--hierarchy", "off",
                              "--stats", "stats.json", "--no-reference", "--quiet", "--link-latency", "8", NULL};
    board_render_ok(&r, js8, sizeof js8, "tm3 --board render --link-latency 8", on_board);
    CHECK_EQ_U64(json_number(js8, "link_latency"), 8);
    const char *info[] = {"--board", sock, "info", NULL};
    tm3_board(&r, 10, info);
    CHECK_EQ_I64(r.code, 0);
    CHECK_STR_CONTAINS(r.out, "links     latency 6 cycles");
    const char *as_is[] = {"--board", sock, "render", "sphere", "-W", "16", "-H", "16", "--hierarchy", "off",
                           "--stats", "stats.json", "--no-reference", "--quiet", NULL};
    board_render_ok(&r, js8, sizeof js8, "tm3 --board render", as_is);
    CHECK_EQ_U64(json_number(js8, "link_latency"), 6); /* without the option: the board's latency */
    standing_board_stop(pid);

    /* Bad values: a usage error naming the option and the range; --help tells of it. */
    static const char *const bad[] = {"0", "1025", "4x", "-1", ""};
    option_bad_values(&r, "--link-latency", "1..1024", "cycles", bad, sizeof bad / sizeof bad[0]);
}

/* A 4-entry array at key: each entry a number (have[i] = 1) or null (have[i] = 0);
 * fails the test otherwise. */
static void json_array4(const char *js, const char *key, double v[4], int have[4])
{
    const char *p = json_at(js, key);
    if (!p || *p != '[') TM3_FAIL("stats: \"%s\" is not an array: %.60s", key, p ? p : "(absent)");
    p++;
    for (int i = 0; i < 4; i++) {
        char *end;
        if (!strncmp(p, "null", 4)) {
            have[i] = 0;
            v[i] = 0;
            end = (char *)p + 4;
        } else {
            v[i] = strtod(p, &end);
            if (end == p) TM3_FAIL("stats: \"%s\" entry %d is not a number: %.40s", key, i, p);
            have[i] = 1;
        }
        if (*end != (i < 3 ? ',' : ']')) TM3_FAIL("stats: \"%s\" is not an array of 4: %.60s", key, json_at(js, key));
        p = end + 1;
    }
}

/* The chips' run counters in the stats (registers SYNC_STEPS .. RUN_CPU_NS,
 * docs/protocol.md §3; docs/render.md): steps, waits and sleeps summed over the
 * chips and tiles, steps per isect request, per-chip seconds with null for a chip
 * that took no part - the hierarchy unit (FPGA 1) in brute force; the shader takes
 * part in every tm3 render (it always shades).  Timing values only > 0 / >= 0. */
TM3_TEST(render_cmd_sync_stats)
{
    struct tool_run r;
    char js[8192];
    static const char *const keys[3] = {"chip_work_seconds", "chip_sync_seconds", "chip_cpu_seconds"};
    for (int hier = 0; hier < 2; hier++) {
        const char *args[] = {"render", "sphere", "-W", "24", "-H", "24", "--hierarchy", hier ? "on" : "off",
                              "--stats", "stats.json", "--no-reference", "--quiet", NULL};
        render_ok(&r, js, sizeof js, 60, args);
        double steps = json_number(js, "sync_steps"), waits = json_number(js, "sync_waits"),
               sleeps = json_number(js, "sync_sleeps"), req = json_number(js, "isect_requests"),
               per = json_number(js, "sync_steps_per_request");
        printf("sphere 24x24 %s: %.0f sync steps, %.0f waits, %.0f sleeps, %.3f steps per request\n",
               hier ? "hierarchy" : "brute force", steps, waits, sleeps, per);
        CHECK(steps > 0);
        CHECK(waits >= sleeps && sleeps >= 0);
        CHECK(req > 0 && per > 0);
        CHECK(fabs(per - steps / req) <= 1e-6 * per);
        double v[3][4];
        int have[3][4];
        for (int k = 0; k < 3; k++) json_array4(js, keys[k], v[k], have[k]);
        for (int c = 0; c < 4; c++) {
            int part = hier || c != 1; /* brute force resets the hierarchy unit to blank */
            for (int k = 0; k < 3; k++) {
                if (have[k][c] != part)
                    TM3_FAIL("%s: \"%s\" entry %d is %s, expected %s", hier ? "hierarchy" : "brute force", keys[k],
                             c, have[k][c] ? "a number" : "null", part ? "a number" : "null");
                CHECK(v[k][c] >= 0);
            }
            if (part) CHECK(v[0][c] + v[1][c] > 0); /* it spent wall time in its runs */
        }
    }
}

/* The raw text of key's value in js (up to the next ',' or '}'), into buf. */
static const char *json_raw(const char *js, const char *key, char *buf, size_t len)
{
    const char *p = json_at(js, key);
    if (!p) TM3_FAIL("stats: no key \"%s\" in %s", key, js);
    size_t n = strcspn(p, ",}");
    if (n >= len) n = len - 1;
    memcpy(buf, p, n);
    buf[n] = 0;
    return buf;
}

/* --quantum N (register SYNC_QUANTUM, RUN_LATE; docs/protocol.md §3, docs/render.md):
 * with the link latency (4, tm3emu's default) as the window, tm3-model gives exactly
 * the default render's cycles, image and counters and no late message; with 64 some
 * messages are late and the cycles differ, the image does not (the pixels do not
 * depend on timing).  --quantum 0 is the exact clocks.  A standing board gets its
 * own quantum (0) back.  Bad values are usage errors; --help tells of it. */
TM3_TEST(render_cmd_quantum)
{
    struct tool_run r;
    char js0[8192], js4[8192], js64[8192];
    const char *dflt[] = {"render", "tm3-model", "-W", "24", "-H", "24", "--stats", "stats.json", "--no-reference",
                          "--quiet", NULL};
    render_ok(&r, js0, sizeof js0, 60, dflt);
    const char *q4[] = {"render", "tm3-model", "-W", "24", "-H", "24", "--stats", "stats.json", "--no-reference",
                        "--quantum", "4", NULL};
    render_ok(&r, js4, sizeof js4, 60, q4);
    CHECK_STR_CONTAINS(r.out, ", temporal decoupling, quantum 4 cycles: 0 late messages, cycles exact,");
    const char *q64[] = {"render", "tm3-model", "-W", "24", "-H", "24", "--stats", "stats.json", "--no-reference",
                         "--quantum", "64", NULL};
    render_ok(&r, js64, sizeof js64, 60, q64);
    CHECK_STR_CONTAINS(r.out, ", temporal decoupling, quantum 64 cycles: ");
    CHECK_STR_CONTAINS(r.out, " late messages, cycles approximate,");
    CHECK_EQ_U64(json_number(js0, "quantum"), 0); /* tm3emu's reset value, left as it is */
    CHECK_EQ_U64(json_number(js0, "late_messages"), 0);
    CHECK_EQ_U64(json_number(js4, "link_latency"), 4);
    CHECK_EQ_U64(json_number(js4, "quantum"), 4);
    CHECK_EQ_U64(json_number(js4, "late_messages"), 0);
    CHECK_EQ_U64(json_number(js64, "quantum"), 64);
    double late = json_number(js64, "late_messages"), c0 = json_number(js0, "cycles"),
           c64 = json_number(js64, "cycles");
    printf("tm3-model 24x24: %.0f cycles exact, %.0f with a 64-cycle quantum (%.0f late messages)\n", c0, c64, late);
    CHECK(late > 0);
    CHECK(c64 != c0);
    char a[64], b[64];
    if (strcmp(json_raw(js64, "image_hash", a, sizeof a), json_raw(js0, "image_hash", b, sizeof b)))
        TM3_FAIL("\"image_hash\" is %s with --quantum 64 and %s without: expected the same", a, b);
    static const char *const same[] = {"cycles", "run_cycles", "triangle_tests", "node_tests", "datapath_busy_cycles",
                                       "leaf_tests", "token_handovers", "datapath_bubbles", "isect_requests",
                                       "isect_records", "hit_pixels", "tiles", "image_hash"};
    for (size_t k = 0; k < sizeof same / sizeof same[0]; k++)
        if (strcmp(json_raw(js4, same[k], a, sizeof a), json_raw(js0, same[k], b, sizeof b)))
            TM3_FAIL("\"%s\" is %s with --quantum 4 and %s without: expected the same", same[k], a, b);
    const char *q0[] = {"render", "sphere", "-W", "8", "-H", "8", "--stats", "stats.json", "--no-reference",
                        "--quantum", "0", NULL};
    render_ok(&r, js4, sizeof js4, 60, q0);
    CHECK_EQ_U64(json_number(js4, "quantum"), 0);
    CHECK_EQ_U64(json_number(js4, "late_messages"), 0);
    CHECK(!strstr(r.out, "temporal decoupling"));

    /* A standing board: a render at 64 leaves it at 0. */
    char sock[600];
    pid_t pid = standing_board(sock, sizeof sock, NULL);
    const char *on_board[] = {"--board", sock, "render", "sphere", "-W", "16", "-H", "16", "--hierarchy", "on",
                              "--stats", "stats.json", "--no-reference", "--quiet", "--quantum", "64", NULL};
    board_render_ok(&r, js64, sizeof js64, "tm3 --board render --quantum 64", on_board);
    CHECK_EQ_U64(json_number(js64, "quantum"), 64);
    const char *as_is[] = {"--board", sock, "render", "sphere", "-W", "16", "-H", "16", "--hierarchy", "on",
                           "--stats", "stats.json", "--no-reference", "--quiet", NULL};
    board_render_ok(&r, js0, sizeof js0, "tm3 --board render", as_is);
    CHECK_EQ_U64(json_number(js0, "quantum"), 0); /* without the option: the board's, put back */
    CHECK_EQ_U64(json_number(js0, "late_messages"), 0);
    standing_board_stop(pid);

    /* Bad values: a usage error naming the option and the range; --help tells of it. */
    static const char *const bad[] = {"1048577", "4x", "-1", "", "99999999999"};
    option_bad_values(&r, "--quantum", "0..1048576", "cycles; 0 = exact", bad, sizeof bad / sizeof bad[0]);
    CHECK_STR_CONTAINS(r.out, "It does not pay for this design");
}

/* Write the standing board's UNTIMED register (set >= 0), then read it back. */
static uint32_t board_untimed(const char *sock, int set)
{
    char err[512];
    tm3drv *d = NULL;
    for (double deadline = tm3test_now_s() + 5; !d;) { /* the last command's connection may still be closing */
        d = tm3drv_open(sock, 5000, err, sizeof err);
        if (!d && tm3test_now_s() > deadline) TM3_FAIL("open %s: %s", sock, err);
        if (!d) {
            struct timespec ts = {0, 5000000};
            nanosleep(&ts, NULL);
        }
    }
    CHECK(tm3drv_features(d) & TM3_FEAT_UNTIMED);
    uint32_t v = 0;
    if (set >= 0) CHECK_EQ_I64(tm3drv_write32(d, TM3_REG_UNTIMED, (uint32_t)set), 0);
    CHECK_EQ_I64(tm3drv_read32(d, TM3_REG_UNTIMED, &v), 0);
    tm3drv_close(d);
    return v;
}

/* --fidelity untimed (register UNTIMED, docs/protocol.md §3; docs/render.md): for
 * sphere and landscape-a at 40x40 under both traversal rules, the same image and the
 * same counts of work as --fidelity fast - image_hash, triangle, node and leaf
 * tests, hit pixels, isect requests and records - and every count of cycles null. */
TM3_TEST(render_cmd_untimed_same_counts)
{
    static const char *const scenes[] = {"sphere", "landscape-a"};
    static const char *const traversals[] = {"paper", "exact"};
    static const char *const same[] = {"image_hash", "triangle_tests", "node_tests", "leaf_tests", "hit_pixels",
                                       "isect_requests", "isect_records", "tiles", "triangles", "nodes"};
    static const char *const timing[] = {"cycles", "run_cycles", "hw_seconds", "datapath_busy_cycles",
                                         "datapath_utilization", "token_handovers", "datapath_bubbles"};
    struct tool_run r;
    char jf[8192], ju[8192], a[64], b[64];
    for (size_t s = 0; s < 2; s++)
        for (size_t t = 0; t < 2; t++) {
            const char *fast[] = {"render", scenes[s], "-W", "40", "-H", "40", "--traversal", traversals[t],
                                  "--fidelity", "fast", "--stats", "stats.json", "--no-reference", "--quiet", NULL};
            render_ok(&r, jf, sizeof jf, 60, fast);
            const char *untimed[] = {"render", scenes[s], "-W", "40", "-H", "40", "--traversal", traversals[t],
                                     "--fidelity", "untimed", "--stats", "stats.json", "--no-reference", NULL};
            render_ok(&r, ju, sizeof ju, 60, untimed);
            for (size_t k = 0; k < sizeof same / sizeof same[0]; k++)
                if (strcmp(json_raw(ju, same[k], a, sizeof a), json_raw(jf, same[k], b, sizeof b)))
                    TM3_FAIL("%s %s: \"%s\" is %s untimed and %s fast: expected the same", scenes[s], traversals[t],
                             same[k], a, b);
            for (size_t k = 0; k < sizeof timing / sizeof timing[0]; k++) {
                if (!json_is_null(ju, timing[k]))
                    TM3_FAIL("%s %s untimed: \"%s\" is %s, expected null (it is timing)", scenes[s], traversals[t],
                             timing[k], json_raw(ju, timing[k], a, sizeof a));
                if (json_is_null(jf, timing[k]))
                    TM3_FAIL("%s %s fast: \"%s\" is null", scenes[s], traversals[t], timing[k]);
            }
            CHECK(json_number(jf, "triangle_tests") > 0 && json_number(jf, "node_tests") > 0);
            json_string_is(jf, "fidelity", "fast");
            json_string_is(jf, "fidelity_requested", "fast");
            json_string_is(ju, "fidelity", "untimed");
            json_string_is(ju, "fidelity_requested", "untimed");
            CHECK(json_number(ju, "clock_hz") == 50e6 && json_number(ju, "wall_seconds") > 0);
            CHECK_STR_CONTAINS(r.out, ", untimed (--fidelity untimed: ");
            CHECK_STR_CONTAINS(r.out, "The board ran untimed in ");
            CHECK(!strstr(r.out, "MHz") && !strstr(r.out, "The board took") && !strstr(r.out, "datapath busy"));
            printf("%s 40x40 %s: %.0f sync steps untimed, %.0f fast (%.0f cycles); wall %.3f s / %.3f s\n", scenes[s],
                   traversals[t], json_number(ju, "sync_steps"), json_number(jf, "sync_steps"),
                   json_number(jf, "cycles"), json_number(ju, "wall_seconds"), json_number(jf, "wall_seconds"));
            CHECK(json_number(ju, "sync_steps") < json_number(jf, "sync_steps"));
        }
}

/* --fidelity auto, the default: only an image asked for runs untimed (the summary
 * says so and prints no cycles; the PNG is the fast one's, byte for byte); with
 * --stats (or --quantum) it runs fast and the stats say what was asked.  Untimed
 * with --profile enhanced is the same image; untimed with --quantum is a usage error;
 * a tile of more groups than one untimed wave gives the fast counts; a standing board keeps its own UNTIMED
 * (a timed render on a board left untimed still runs timed). */
TM3_TEST(render_cmd_fidelity_auto)
{
    struct tool_run r;
    char js[8192], jf[8192], jw[8192], a[64], b[64];
    const char *dflt[] = {"render", "sphere", "-W", "40", "-H", "40", "-o", "auto.png", NULL};
    tm3(&r, 60, dflt);
    CHECK_EQ_I64(r.code, 0);
    CHECK_STR_CONTAINS(r.out, ", untimed (auto: only an image was asked for; --stats or --fidelity fast gives the "
                              "board's cycles)");
    CHECK(!strstr(r.out, "MHz") && !strstr(r.out, "The board took"));
    CHECK_STR_CONTAINS(r.out, "double-precision reference"); /* the rest of the summary as usual */
    const char *fast[] = {"render", "sphere", "-W", "40", "-H", "40", "-o", "fast.png", "--fidelity", "fast", NULL};
    tm3(&r, 60, fast);
    CHECK_EQ_I64(r.code, 0);
    CHECK_STR_CONTAINS(r.out, "The board took ");
    CHECK_STR_CONTAINS(r.out, " MHz");
    /* the PNGs, byte for byte */
    static char pa[1 << 16], pf[1 << 16];
    FILE *fa = fopen(tm3test_tmp_path("auto.png"), "rb"), *ff = fopen(tm3test_tmp_path("fast.png"), "rb");
    CHECK(fa && ff);
    size_t na = fread(pa, 1, sizeof pa, fa), nf = fread(pf, 1, sizeof pf, ff);
    fclose(fa);
    fclose(ff);
    CHECK(na > 0 && na < sizeof pa);
    if (na != nf || memcmp(pa, pf, na)) TM3_FAIL("auto.png (%zu bytes) differs from fast.png (%zu bytes)", na, nf);
    /* --stats: fast, requested auto (named or by default) */
    const char *stats[] = {"render", "sphere", "-W", "40", "-H", "40", "--stats", "stats.json", "--fidelity", "auto",
                           "--no-reference", NULL};
    render_ok(&r, js, sizeof js, 60, stats);
    json_string_is(js, "fidelity", "fast");
    json_string_is(js, "fidelity_requested", "auto");
    CHECK(json_number(js, "cycles") > 0);
    CHECK_STR_CONTAINS(r.out, ", fast fidelity (auto: --stats asks for the board's timing)");
    CHECK_STR_CONTAINS(r.out, "The board took ");
    const char *stats_dflt[] = {"render", "sphere", "-W", "40", "-H", "40", "--stats", "stats.json", "--no-reference",
                                "--quiet", NULL};
    render_ok(&r, jf, sizeof jf, 60, stats_dflt);
    json_string_is(jf, "fidelity", "fast");
    json_string_is(jf, "fidelity_requested", "auto");
    if (strcmp(json_raw(js, "cycles", a, sizeof a), json_raw(jf, "cycles", b, sizeof b)))
        TM3_FAIL("\"cycles\" %s with --fidelity auto, %s by default", a, b);
    /* --quantum asks for timed runs: auto runs fast; named untimed refuses it */
    const char *q[] = {"render", "sphere", "-W", "8", "-H", "8", "--quantum", "4", "--no-reference", NULL};
    tm3(&r, 60, q);
    CHECK_EQ_I64(r.code, 0);
    CHECK_STR_CONTAINS(r.out, ", fast fidelity (auto: --quantum applies to timed runs)");
    const char *uq[] = {"render", "sphere", "--fidelity", "untimed", "--quantum", "64", NULL};
    tm3(&r, 20, uq);
    CHECK_EQ_I64(r.code, 2);
    CHECK_STR_CONTAINS(r.err, "tm3 render: --quantum applies to timed runs; --fidelity untimed models no time");
    CHECK_STR_CONTAINS(r.err, "(see tm3 render --help)");
    /* a tile of more ray groups than one untimed wave (4096): 180x100 in one tile is
     * 6000 groups, the jig sends the rest as results come back; the same tiles and
     * counts as fast */
    static const char *const same[] = {"image_hash", "triangle_tests", "node_tests", "leaf_tests", "hit_pixels",
                                       "isect_requests", "isect_records", "tiles"};
    const char *big[] = {"render", "sphere", "-W", "180", "-H", "100", "--tile-rows", "100", "--fidelity",
                         "untimed", "--stats", "stats.json", "--no-reference", NULL};
    render_ok(&r, js, sizeof js, 60, big);
    CHECK_EQ_U64(json_number(js, "tiles"), 1);
    const char *big_fast[] = {"render", "sphere", "-W", "180", "-H", "100", "--tile-rows", "100", "--fidelity",
                              "fast", "--stats", "stats.json", "--no-reference", "--quiet", NULL};
    render_ok(&r, jw, sizeof jw, 60, big_fast);
    for (size_t k = 0; k < sizeof same / sizeof same[0]; k++)
        if (strcmp(json_raw(js, same[k], a, sizeof a), json_raw(jw, same[k], b, sizeof b)))
            TM3_FAIL("180x100 in one tile: \"%s\" is %s untimed and %s fast: expected the same", same[k], a, b);
    /* untimed with --profile enhanced: allowed, the same image, and said so */
    const char *enh[] = {"render", "sphere", "-W", "40", "-H", "40", "-o", "enh.png", "--profile", "enhanced",
                         "--fidelity", "untimed", NULL};
    tm3(&r, 60, enh);
    CHECK_EQ_I64(r.code, 0);
    CHECK_STR_CONTAINS(r.out, "--profile enhanced (it only changes timing: the same image)");
    same_image("auto.png", "enh.png");
    /* --help names the four levels */
    const char *help[] = {"render", "--help", NULL};
    tm3(&r, 10, help);
    CHECK_STR_CONTAINS(r.out, "--fidelity cycle|fast|untimed|auto");
    CHECK_STR_CONTAINS(r.out, "(default auto)");
    CHECK_STR_CONTAINS(r.out, "untimed  the same pixels and triangle/node counts as the");

    /* A standing board: its UNTIMED is its own.  Left at 1 by another client, a
     * --stats render still runs timed (the cycles of the embedded board's) and gives
     * it back at 1; an untimed render on a board at 0 leaves it at 0. */
    char sock[600];
    pid_t pid = standing_board(sock, sizeof sock, NULL);
    CHECK_EQ_U64(board_untimed(sock, -1), 0); /* reset value */
    CHECK_EQ_U64(board_untimed(sock, 1), 1);
    const char *timed[] = {"--board", sock, "render", "sphere", "-W", "40", "-H", "40", "--stats", "stats.json",
                           "--no-reference", "--quiet", NULL};
    board_render_ok(&r, js, sizeof js, "tm3 --board render --stats", timed);
    json_string_is(js, "fidelity", "fast");
    if (strcmp(json_raw(js, "cycles", a, sizeof a), json_raw(jf, "cycles", b, sizeof b)))
        TM3_FAIL("\"cycles\" %s on a standing board left untimed, %s on the embedded one", a, b);
    CHECK_EQ_U64(board_untimed(sock, -1), 1);
    CHECK_EQ_U64(board_untimed(sock, 0), 0);
    const char *on_board[] = {"--board", sock, "render", "sphere", "-W", "40", "-H", "40", "-o", "board.png",
                              "--no-reference", NULL};
    tm3_board(&r, 60, on_board);
    if (r.code != 0) TM3_FAIL("tm3 --board render: exit %d, stderr: %s", r.code, r.err);
    CHECK_STR_CONTAINS(r.out, ", untimed (auto: ");
    CHECK_EQ_U64(board_untimed(sock, -1), 0);
    standing_board_stop(pid);
}
