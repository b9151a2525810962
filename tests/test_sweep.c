/*
 * test_sweep.c - tests of design-space sweeps (issue 18): the plan reader's checks
 * and messages (hostdrv/sweep/sweep.c, no board), that every option `tm3 render --help` and
 * `tm3 export-pov --help` list is known to plans, `tm3 sweep` end to end on small
 * 32x32 plans (records, a failing point, images, --resume after a cut-off line,
 * refusal to overwrite, a timeout that takes the board with it, determinism), and
 * that the MPI tm3-sweep under `mpirun --oversubscribe -n 3` writes the same records
 * (point, status, cycles, image hash) as the local sweep.
 */
#include "tm3test.h"
#include "sweep.h"

#include <errno.h>
#include <fcntl.h>
#include <jansson.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>

/* ---- helpers ---------------------------------------------------------------- */

/* Write a NUL-terminated text to path. */
static void write_text(const char *path, const char *text) { tm3test_write_file(path, text, strlen(text)); }

static char errtext[65536];

/* Run argv (found on PATH; stdout and stderr into files), at most timeout_s; its exit status, and
 * its stderr in errtext. */
static int run(double timeout_s, char *const argv[])
{
    const char *errp = tm3test_tmp_path("run.stderr");
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        int o = open(tm3test_tmp_path("run.stdout"), O_WRONLY | O_CREAT | O_TRUNC, 0600);
        int e = open(errp, O_WRONLY | O_CREAT | O_TRUNC, 0600);
        if (o < 0 || e < 0) _exit(127);
        dup2(o, 1);
        dup2(e, 2);
        execvp(argv[0], argv);
        _exit(127);
    }
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    int st;
    for (;;) {
        pid_t w = waitpid(pid, &st, WNOHANG);
        if (w == pid) break;
        clock_gettime(CLOCK_MONOTONIC, &t);
        if ((double)(t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) / 1e9 > timeout_s) {
            kill(pid, SIGKILL);
            waitpid(pid, &st, 0);
            TM3_FAIL("%s %s did not finish in %.0f s", argv[0], argv[1] ? argv[1] : "", timeout_s);
        }
        struct timespec ms = {0, 5000000};
        nanosleep(&ms, NULL);
    }
    FILE *f = fopen(errp, "r");
    size_t n = f ? fread(errtext, 1, sizeof errtext - 1, f) : 0;
    errtext[n] = 0;
    if (f) fclose(f);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

/* The records of a results file, by command; fails the test on a bad line. */
static json_t *load_results(const char *path, size_t *lines)
{
    FILE *f = fopen(path, "r");
    if (!f) TM3_FAIL("%s: %s", path, strerror(errno));
    json_t *all = json_object();
    char *line = NULL;
    size_t cap = 0;
    *lines = 0;
    while (getline(&line, &cap, f) > 0) {
        (*lines)++;
        json_error_t je;
        json_t *r = json_loads(line, 0, &je);
        if (!r) TM3_FAIL("%s:%zu: not JSON: %s", path, *lines, je.text);
        const char *cmd = json_string_value(json_object_get(r, "command"));
        CHECK(cmd != NULL);
        CHECK(json_is_object(json_object_get(r, "point")));
        CHECK(json_is_boolean(json_object_get(r, "ok")));
        CHECK(json_is_integer(json_object_get(r, "status")));
        CHECK(json_is_string(json_object_get(r, "host")));
        CHECK(json_is_real(json_object_get(r, "wall_s")));
        json_object_set_new(all, cmd, r);
    }
    free(line);
    fclose(f);
    return all;
}

static json_t *stat_of(json_t *rec, const char *key)
{
    return json_object_get(json_object_get(rec, "stats"), key);
}

/* Every record of a equals b's for the same command: ok, status, cycles, image hash. */
static void same_runs(json_t *a, json_t *b)
{
    CHECK_EQ_U64(json_object_size(a), json_object_size(b));
    const char *cmd;
    json_t *ra;
    json_object_foreach(a, cmd, ra) {
        json_t *rb = json_object_get(b, cmd);
        if (!rb) TM3_FAIL("'%s' is in one results file only", cmd);
        CHECK(json_equal(json_object_get(ra, "point"), json_object_get(rb, "point")));
        CHECK(json_equal(json_object_get(ra, "ok"), json_object_get(rb, "ok")));
        CHECK(json_equal(json_object_get(ra, "status"), json_object_get(rb, "status")));
        if (!json_is_true(json_object_get(ra, "ok"))) continue;
        if (!json_equal(stat_of(ra, "cycles"), stat_of(rb, "cycles")) ||
            !json_equal(stat_of(ra, "image_hash"), stat_of(rb, "image_hash")))
            TM3_FAIL("'%s': cycles %" JSON_INTEGER_FORMAT " / %" JSON_INTEGER_FORMAT ", image %s / %s", cmd,
                     json_integer_value(stat_of(ra, "cycles")), json_integer_value(stat_of(rb, "cycles")),
                     json_string_value(stat_of(ra, "image_hash")), json_string_value(stat_of(rb, "image_hash")));
    }
}

/* As a subreaper, reap every child and orphan within timeout_s; fail if some
 * process (named by what) is still alive then. */
static void no_children_left(double timeout_s, const char *what)
{
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        pid_t w = waitpid(-1, NULL, WNOHANG);
        if (w < 0 && errno == ECHILD) return;
        clock_gettime(CLOCK_MONOTONIC, &t);
        if ((double)(t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) / 1e9 > timeout_s)
            TM3_FAIL("%s outlived the sweep by %.0f s", what, timeout_s);
        if (w == 0) {
            struct timespec ms = {0, 10000000};
            nanosleep(&ms, NULL);
        }
    }
}

/* A plan of six 32x32 points: four renders over two axes, a point that fails and one with an image. */
static const char small_plan[] =
    "{\"tm3_sweep\": 1,\n"
    " \"sweeps\": [\n"
    "  {\"name\": \"grid\", \"set\": {\"size\": 32, \"fidelity\": \"fast\"},\n"
    "   \"axes\": {\"scene\": [\"sphere\", \"tm3-model\"], \"dir-bits\": [8, 16]}},\n"
    "  {\"name\": \"odd\", \"set\": {\"size\": 32},\n"
    "   \"runs\": [{\"scene\": \"no-such-scene\"}, {\"scene\": \"sphere\", \"image\": true, \"controllers\": 1}]}\n"
    " ]}\n";

/* ---- the plan reader ------------------------------------------------------------ */

static void plan_error(const char *text, const char *want)
{
    struct sweep_plan p;
    char err[1024] = "";
    if (sweep_plan_parse(text, strlen(text), "p.json", &p, err, sizeof err) == 0)
        TM3_FAIL("plan accepted, expected \"%s\": %s", want, text);
    CHECK_STR_CONTAINS(err, want);
    CHECK_STR_CONTAINS(err, "p.json");
}

TM3_TEST(sweep_plan_checks)
{
    struct sweep_plan p;
    char err[1024];
    CHECK_EQ_I64(sweep_plan_parse(small_plan, strlen(small_plan), "small.json", &p, err, sizeof err), 0);
    CHECK_EQ_U64(p.n, 6);
    /* the grid's first axis varies slowest; options in the command's own order */
    CHECK(!strcmp(p.pts[0].key, "tm3 render sphere -W 32 -H 32 --fidelity fast --dir-bits 8"));
    CHECK(!strcmp(p.pts[1].key, "tm3 render sphere -W 32 -H 32 --fidelity fast --dir-bits 16"));
    CHECK(!strcmp(p.pts[3].key, "tm3 render tm3-model -W 32 -H 32 --fidelity fast --dir-bits 16"));
    CHECK(!strcmp(p.pts[5].key, "tm3 render sphere -W 32 -H 32 --controllers 1"));
    CHECK(!strcmp(p.pts[5].image_ext, "png"));
    CHECK(!strcmp(p.pts[4].sweep, "odd"));
    sweep_plan_free(&p);
    /* a repeated command is one point; a tag keeps repetitions apart; flags and quoting */
    const char *dup = "{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"size\":8},{\"size\":8,\"scene\":\"sphere\"},"
                      "{\"scene\":\"sphere\",\"size\":8,\"tag\":1},{\"scene\":\"a b.obj\",\"no-reference\":true},"
                      "{\"command\":\"export-pov\",\"scene\":\"sphere\",\"silhouette\":true,\"image\":\"png\"}]}";
    CHECK_EQ_I64(sweep_plan_parse(dup, strlen(dup), "d.json", &p, err, sizeof err), 0);
    CHECK_EQ_U64(p.n, 4);
    CHECK_EQ_U64(p.duplicates, 1);
    CHECK(!strcmp(p.pts[1].key, "tm3 render sphere -W 8 -H 8  # tag 1"));
    CHECK(!strcmp(p.pts[2].key, "tm3 render 'a b.obj' --no-reference"));
    CHECK(!strcmp(p.pts[3].key, "tm3 export-pov sphere --silhouette"));
    CHECK(p.pts[3].export_pov);
    sweep_plan_free(&p);

    plan_error("{\"tm3_sweep\": 1,\n \"runs\": [\n  {\"scene\": \"sphere\",}]}", "p.json:3:");
    plan_error("[]", "a plan is a JSON object");
    plan_error("{\"runs\":[{\"scene\":\"sphere\"}]}", "\"tm3_sweep\": expected 1");
    plan_error("{\"tm3_sweep\":1}", "no points");
    plan_error("{\"tm3_sweep\":1,\"sweep\":[]}", "unknown key \"sweep\"");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"size\":8}]}", "runs[0]: no \"scene\"");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\"},{\"scene\":\"sphere\",\"dir-bit\":8}]}",
               "runs[1]: \"dir-bit\" is not an option of tm3 render");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"stats\":\"x.json\"}]}", "the sweep sets --stats itself");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"quantum\":1.5}]}",
               "\"quantum\": expected a non-empty string or an integer");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"no-reference\":\"yes\"}]}", "a flag takes true or false");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"size\":0}]}", "\"size\": expected an integer in 1..16384");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"size\":8,\"width\":9}]}", "both given");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"command\":\"info\"}]}", "\"command\": expected");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"command\":\"export-pov\",\"image\":\"exr\"}]}",
               "povray writes PNG");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"command\":\"export-pov\",\"traversal\":\"paper\"}]}",
               "\"traversal\" is not an option of tm3 export-pov");
    plan_error("{\"tm3_sweep\":1,\"sweeps\":[{\"set\":{\"scene\":\"sphere\"}}]}", "sweeps[0]: needs a \"name\"");
    plan_error("{\"tm3_sweep\":1,\"sweeps\":[{\"name\":\"s\",\"set\":{\"scene\":\"sphere\"},\"axes\":{\"size\":[]}}]}",
               "sweeps[0].axes.size: expected a non-empty array");
    plan_error("{\"tm3_sweep\":1,\"sweeps\":[{\"name\":\"s\",\"set\":{\"scene\":\"sphere\",\"size\":8},"
               "\"axes\":{\"size\":[8,16]}}]}", "sweeps[0].axes.size[0]: \"size\" is given twice");
    plan_error("{\"tm3_sweep\":1,\"sweeps\":[{\"name\":\"s\",\"set\":{\"scene\":\"sphere\"},\"runs\":[{\"scene\":\"x\"}]}]}",
               "sweeps[0].runs[0]: \"scene\" is given twice");
    plan_error("{\"tm3_sweep\":1,\"sweeps\":[{\"name\":\"s\",\"set\":{\"scene\":\"sphere\"},"
               "\"axes\":{\"size\":[8,[16]]}}]}", "sweeps[0].axes.size[1]: expected a string");
    plan_error("{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\"}],\"runs\":[]}", "duplicate object key");
    /* an explosion is refused, not expanded: 10^6 points */
    char big[4096];
    int k = snprintf(big, sizeof big, "{\"tm3_sweep\":1,\"sweeps\":[{\"name\":\"b\",\"set\":{\"scene\":\"s\"},\"axes\":{");
    const char *ax[] = {"width", "height", "quantum", "dir-bits", "div-bits", "tile-rows"};
    for (int a = 0; a < 6; a++) {
        k += snprintf(big + k, sizeof big - (size_t)k, "%s\"%s\":[1,2,3,4,5,6,7,8,9,10]", a ? "," : "", ax[a]);
    }
    snprintf(big + k, sizeof big - (size_t)k, "}}]}");
    plan_error(big, "more than 100000 points");
}

/* Every long option tm3 render --help and tm3 export-pov --help list is known to
 * plans, and every option plans pass through is one the command lists. */
static void option_table_matches(const char *cmd)
{
    char *argv[] = {(char *)tm3test_bin_path("tm3"), (char *)cmd, "--help", NULL};
    CHECK_EQ_I64(run(10, argv), 0);
    FILE *f = fopen(tm3test_tmp_path("run.stdout"), "r");
    CHECK(f != NULL);
    char line[512], listed[4096] = " ";
    int n = 0;
    while (fgets(line, sizeof line, f)) {
        const char *p = line;
        while (*p == ' ') p++;
        if (!strncmp(p, "-W, ", 4) || !strncmp(p, "-H, ", 4) || !strncmp(p, "-h, ", 4)) p += 4;
        if (strncmp(p, "--", 2) || p == line) continue;
        char name[64];
        size_t k = 0;
        for (p += 2; *p && *p != ' ' && *p != '\n' && k < sizeof name - 1; p++) name[k++] = *p;
        name[k] = 0;
        if (!sweep_option_known(cmd, name)) TM3_FAIL("tm3 %s --help lists --%s, which plans do not know", cmd, name);
        strncat(listed, name, sizeof listed - strlen(listed) - 2);
        strcat(listed, " ");
        n++;
    }
    fclose(f);
    CHECK(n >= 4);
    static const char *const render_names[] = {"width", "height", "camera", "hierarchy", "traversal", "controllers",
                                               "profile", "fidelity", "dir-bits", "div-bits", "tile-rows",
                                               "link-latency", "quantum", "trace", "trace-filter", "no-reference",
                                               "placement"};
    static const char *const pov_names[] = {"width", "height", "camera", "quality", "silhouette", "flat"};
    int pov = !strcmp(cmd, "export-pov");
    for (size_t i = 0; i < (pov ? 6u : 17u); i++) {
        const char *nm = pov ? pov_names[i] : render_names[i];
        char pat[80];
        snprintf(pat, sizeof pat, " %s ", nm);
        CHECK_EQ_I64(sweep_option_known(cmd, nm), 1);
        if (!strstr(listed, pat)) TM3_FAIL("plans pass --%s to tm3 %s, whose --help does not list it", nm, cmd);
    }
    CHECK_EQ_I64(sweep_option_known(cmd, "no-such-option"), 0);
}

TM3_TEST(sweep_options_match_help)
{
    option_table_matches("render");
    option_table_matches("export-pov");
    char *help[] = {(char *)tm3test_bin_path("tm3"), "sweep", "--help", NULL};
    CHECK_EQ_I64(run(10, help), 0);
    static const char *const usage_cases[][4] = {
        {"sweep", NULL}, {"sweep", "p.json", "-j", "0"}, {"sweep", "p.json", "--resume", "--overwrite"},
        {"sweep", "p.json", "--bogus"}, {"sweep", "p.json", "--timeout", "-1"},
    };
    static const char *const msgs[] = {"no PLAN.json given", "-j '0'", "exclude each other", "unknown option '--bogus'",
                                       "--timeout '-1'"};
    for (size_t i = 0; i < sizeof msgs / sizeof msgs[0]; i++) {
        char *argv[6] = {(char *)tm3test_bin_path("tm3")};
        int k = 1;
        for (int j = 0; j < 4 && usage_cases[i][j]; j++) argv[k++] = (char *)usage_cases[i][j];
        argv[k] = NULL;
        CHECK_EQ_I64(run(10, argv), 2);
        CHECK_STR_CONTAINS(errtext, msgs[i]);
    }
    /* a plan error is exit 2 naming the file and the place */
    write_text(tm3test_tmp_path("bad.json"), "{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"dir-bit\":8}]}");
    char *bad[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)tm3test_tmp_path("bad.json"), "-o", (char *)tm3test_tmp_path("bad.jsonl"), NULL};
    CHECK_EQ_I64(run(10, bad), 2);
    CHECK_STR_CONTAINS(errtext, "bad.json: runs[0]: \"dir-bit\" is not an option of tm3 render");
}

/* ---- tm3 sweep end to end ---------------------------------------------------------- */

/* A placement axis: each point's embedded board places its chips as told (the stats
 * say so) and every point has the cycles and image of the board's own shape. */
TM3_TEST(sweep_placement_axis)
{
    const char *plan = tm3test_tmp_path("placed.json"), *out = tm3test_tmp_path("placed.jsonl");
    write_text(plan, "{\"tm3_sweep\":1,\"sweeps\":[{\"name\":\"placed\",\"set\":{\"scene\":\"tm3-model\","
                     "\"size\":48,\"tile-rows\":16},\"axes\":{\"placement\":[\"per-chip\",\"one\",\"0,1,1,0\"]}}]}");
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, "-j", "2", "--quiet", NULL};
    CHECK_EQ_I64(run(120, argv), 0);
    size_t lines;
    json_t *a = load_results(out, &lines);
    CHECK_EQ_U64(lines, 3);
    static const char *const names[] = {"per-chip", "one", "0,1,1,0"};
    static const unsigned procs[] = {4, 1, 2};
    json_t *base = NULL;
    for (size_t k = 0; k < 3; k++) {
        char key[128];
        snprintf(key, sizeof key, "tm3 render tm3-model -W 48 -H 48 --tile-rows 16 --placement %s", names[k]);
        json_t *r = json_object_get(a, key);
        if (!r) TM3_FAIL("no result for \"%s\"", key);
        CHECK(json_is_true(json_object_get(r, "ok")));
        CHECK(!strcmp(json_string_value(stat_of(r, "placement")), names[k]));
        CHECK_EQ_I64(json_integer_value(stat_of(r, "chip_processes")), procs[k]);
        if (!base) base = r;
        CHECK(json_integer_value(stat_of(r, "cycles")) > 0);
        CHECK(json_equal(stat_of(r, "cycles"), stat_of(base, "cycles")));
        CHECK(json_equal(stat_of(r, "image_hash"), stat_of(base, "image_hash")));
    }
    json_decref(a);
}

TM3_TEST(sweep_local_resume)
{
    const char *plan = tm3test_tmp_path("small.json"), *out = tm3test_tmp_path("small.jsonl");
    write_text(plan, small_plan);
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, "-j", "2", NULL};
    /* one point fails: recorded, the sweep goes on, exit 1 */
    CHECK_EQ_I64(run(120, argv), 1);
    CHECK_STR_CONTAINS(errtext, "sweep: [6/6]");
    CHECK_STR_CONTAINS(errtext, "1 failed");
    size_t lines;
    json_t *a = load_results(out, &lines);
    CHECK_EQ_U64(lines, 6);
    json_t *bad = json_object_get(a, "tm3 render no-such-scene -W 32 -H 32");
    CHECK(bad != NULL);
    CHECK(json_is_false(json_object_get(bad, "ok")));
    CHECK_EQ_I64(json_integer_value(json_object_get(bad, "status")), 1);
    CHECK_STR_CONTAINS(json_string_value(json_object_get(bad, "error")), "no-such-scene");
    json_t *img = json_object_get(a, "tm3 render sphere -W 32 -H 32 --controllers 1");
    CHECK(json_is_true(json_object_get(img, "ok")));
    const char *png = json_string_value(json_object_get(json_object_get(img, "files"), "image"));
    struct stat st;
    CHECK(png && stat(png, &st) == 0 && st.st_size > 100);
    CHECK_STR_CONTAINS(png, "small.files/sphere-");
    CHECK_EQ_I64(json_integer_value(stat_of(img, "controllers")), 1);
    json_t *d8 = json_object_get(a, "tm3 render sphere -W 32 -H 32 --fidelity fast --dir-bits 8");
    json_t *d16 = json_object_get(a, "tm3 render sphere -W 32 -H 32 --fidelity fast --dir-bits 16");
    CHECK(json_integer_value(stat_of(d8, "cycles")) > 0);
    CHECK_EQ_I64(json_integer_value(stat_of(d8, "dir_bits")), 8);
    CHECK(!json_equal(stat_of(d8, "image_hash"), stat_of(d16, "image_hash"))); /* the axis reached the render */

    /* without --resume an existing file is refused and left alone */
    char *again[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, NULL};
    CHECK_EQ_I64(run(30, again), 2);
    CHECK_STR_CONTAINS(errtext, "--resume continues it");
    json_decref(load_results(out, &lines));
    CHECK_EQ_U64(lines, 6);

    /* a sweep killed while writing leaves a cut-off line: --resume drops it and runs
     * only the failed point again (readers take a point's last line) */
    FILE *f = fopen(out, "a");
    CHECK(f && fputs("{\"point\":{\"scene\":\"sph", f) >= 0 && fclose(f) == 0);
    char *resume[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, "--resume", NULL};
    CHECK_EQ_I64(run(60, resume), 1);
    CHECK_STR_CONTAINS(errtext, "the last line is cut off");
    CHECK_STR_CONTAINS(errtext, "5 of 6 points already done");
    CHECK_STR_CONTAINS(errtext, "1 run(s)");
    json_decref(load_results(out, &lines));
    CHECK_EQ_U64(lines, 7);
    /* a damaged line in the middle is an error naming the file and line */
    f = fopen(out, "a");
    CHECK(f && fputs("not json\n", f) >= 0 && fclose(f) == 0);
    CHECK_EQ_I64(run(30, resume), 2);
    CHECK_STR_CONTAINS(errtext, "small.jsonl:8: not a JSON record");

    /* the same points again, one at a time: the same cycles and images */
    char *fresh[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, "--overwrite", "--quiet", NULL};
    CHECK_EQ_I64(run(120, fresh), 1);
    CHECK(!strstr(errtext, "sweep: ["));
    json_t *b = load_results(out, &lines);
    CHECK_EQ_U64(lines, 6);
    same_runs(a, b);
    json_decref(a);
    json_decref(b);
}

/* A run over its --timeout is killed with its board and recorded; no chip outlives it. */
TM3_TEST(sweep_timeout_kills_board)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    const char *plan = tm3test_tmp_path("slow.json"), *out = tm3test_tmp_path("slow.jsonl");
    write_text(plan, "{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"landscape-a\",\"size\":512,\"fidelity\":\"cycle\"},"
                     "{\"scene\":\"sphere\",\"size\":16}]}");
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, "--timeout", "1", NULL};
    CHECK_EQ_I64(run(60, argv), 1);
    size_t lines;
    json_t *a = load_results(out, &lines);
    CHECK_EQ_U64(lines, 2);
    json_t *slow = json_object_get(a, "tm3 render landscape-a -W 512 -H 512 --fidelity cycle");
    CHECK_STR_CONTAINS(json_string_value(json_object_get(slow, "error")), "timed out after 1 s");
    CHECK_EQ_I64(json_integer_value(json_object_get(slow, "status")), 128 + SIGKILL);
    CHECK(json_is_true(json_object_get(json_object_get(a, "tm3 render sphere -W 16 -H 16"), "ok")));
    json_decref(a);
    /* no tm3emu or chip of that run is left */
    no_children_left(2.0, "a process of the timed-out run");
}

/* SIGINT stops the sweep: the running board is killed, its run not recorded, exit 1
 * with a word about --resume, nothing left behind; --resume then runs it. */
TM3_TEST(sweep_sigint_then_resume)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    const char *plan = tm3test_tmp_path("int.json"), *out = tm3test_tmp_path("int.jsonl");
    write_text(plan, "{\"tm3_sweep\":1,\"runs\":[{\"scene\":\"sphere\",\"size\":16},"
                     "{\"scene\":\"landscape-a\",\"size\":512,\"fidelity\":\"cycle\"}]}");
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        int e = open(tm3test_tmp_path("int.stderr"), O_WRONLY | O_CREAT | O_TRUNC, 0600);
        if (e < 0) _exit(127);
        dup2(e, 2);
        execl(tm3test_bin_path("tm3"), "tm3", "sweep", plan, "-o", out, (char *)NULL);
        _exit(127);
    }
    /* wait for the first record (the slow run is then under way), then interrupt */
    struct stat st;
    for (int i = 0; i < 3000 && (stat(out, &st) || st.st_size == 0); i++) {
        struct timespec ms = {0, 10000000};
        nanosleep(&ms, NULL);
    }
    CHECK(st.st_size > 0);
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    CHECK(kill(pid, SIGINT) == 0);
    int ws;
    CHECK(waitpid(pid, &ws, 0) == pid);
    clock_gettime(CLOCK_MONOTONIC, &t);
    CHECK((double)(t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) / 1e9 < 5.0);
    CHECK(WIFEXITED(ws) && WEXITSTATUS(ws) == 1);
    FILE *f = fopen(tm3test_tmp_path("int.stderr"), "r");
    CHECK(f != NULL);
    size_t n = fread(errtext, 1, sizeof errtext - 1, f);
    errtext[n] = 0;
    fclose(f);
    CHECK_STR_CONTAINS(errtext, "stopped by a signal; 1 running run(s) were killed and not recorded");
    size_t lines;
    json_t *a = load_results(out, &lines);
    CHECK_EQ_U64(lines, 1);
    CHECK(json_object_get(a, "tm3 render sphere -W 16 -H 16") != NULL);
    json_decref(a);
    no_children_left(2.0, "a process of the interrupted run");
    /* --resume runs only the lost point (here with a timeout: it is slow) */
    char *resume[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)out, "--resume", "--timeout", "0.5",
                      NULL};
    CHECK_EQ_I64(run(60, resume), 1);
    CHECK_STR_CONTAINS(errtext, "1 of 2 points already done");
    a = load_results(out, &lines);
    CHECK_EQ_U64(lines, 2);
    CHECK_STR_CONTAINS(json_string_value(json_object_get(
                           json_object_get(a, "tm3 render landscape-a -W 512 -H 512 --fidelity cycle"), "error")),
                       "timed out");
    json_decref(a);
}

/* mpirun -n 3 tm3-sweep writes the local sweep's records, point for point. */
TM3_TEST(sweep_mpi_equals_local)
{
    struct stat st;
    if (stat(tm3test_bin_path("tm3-sweep"), &st))
        TM3_FAIL("%s is not built: Open MPI is missing (sh .ci/install-deps installs openmpi-bin, libopenmpi-dev)",
                 tm3test_bin_path("tm3-sweep"));
    const char *plan = tm3test_tmp_path("small.json"), *local = tm3test_tmp_path("local.jsonl"), *mpi = tm3test_tmp_path("mpi.jsonl");
    write_text(plan, small_plan);
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "sweep", (char *)plan, "-o", (char *)local, "-j", "2", "--quiet", NULL};
    CHECK_EQ_I64(run(120, argv), 1);
    setenv("OMPI_ALLOW_RUN_AS_ROOT", "1", 1);
    setenv("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1", 1);
    setenv("OMPI_MCA_btl", "self,vader", 1); /* one machine: shared memory, no network probing */
    char *mp[] = {"mpirun", "--oversubscribe", "-n", "3", (char *)tm3test_bin_path("tm3-sweep"), (char *)plan, "-o",
                  (char *)mpi, NULL};
    int rc = run(180, mp);
    if (rc != 1) TM3_FAIL("mpirun tm3-sweep: exit %d (want 1: one point fails), stderr %s", rc, errtext);
    CHECK_STR_CONTAINS(errtext, "sweep: [6/6]");
    size_t la, lb;
    json_t *a = load_results(local, &la), *b = load_results(mpi, &lb);
    CHECK_EQ_U64(la, 6);
    CHECK_EQ_U64(lb, 6);
    same_runs(a, b);
    /* the points were spread over ranks (rank 0 runs points too) */
    int ranks[3] = {0};
    const char *cmd;
    json_t *r;
    json_object_foreach(b, cmd, r) {
        json_int_t k = json_integer_value(json_object_get(r, "rank"));
        CHECK(k >= 0 && k < 3);
        ranks[k]++;
    }
    CHECK((ranks[0] > 0) + (ranks[1] > 0) + (ranks[2] > 0) >= 2);
    json_decref(b);
    /* a job killed after three records: --resume under MPI runs the other points */
    FILE *f = fopen(mpi, "r");
    CHECK(f != NULL);
    char keep[3][65536];
    for (int i = 0; i < 3; i++) CHECK(fgets(keep[i], sizeof keep[i], f) != NULL);
    fclose(f);
    f = fopen(mpi, "w");
    CHECK(f != NULL);
    for (int i = 0; i < 3; i++) fputs(keep[i], f);
    CHECK(fclose(f) == 0);
    char *mr[] = {"mpirun", "--oversubscribe", "-n", "3", (char *)tm3test_bin_path("tm3-sweep"), (char *)plan, "-o",
                  (char *)mpi, "--resume", NULL};
    rc = run(180, mr);
    json_t *c = load_results(mpi, &lb);
    int failed_kept = strstr(keep[0], "no-such-scene") || strstr(keep[1], "no-such-scene") ||
                      strstr(keep[2], "no-such-scene");
    /* 3 kept + the 3 others; a kept failed point is run again (one more line) */
    CHECK_EQ_U64(lb, 6 + (size_t)failed_kept);
    CHECK_EQ_I64(rc, 1);
    same_runs(a, c);
    json_decref(a);
    json_decref(c);
}
