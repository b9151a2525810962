/*
 * test_answers.c - the board's answers do not move.  tests/answers.txt holds, for
 * 38 configurations (five scenes x paper/exact traversal x cycle/fast fidelity x
 * prototype/enhanced profile, brute force, controllers, number formats), the
 * cycle counts, counters and image hash of a 32x32 render as recorded before the
 * synchronisation was rewritten (tools/answers.sh).  Every one must come out the
 * same - and again with random sleeps at every synchronisation step
 * (TM3_SYNC_JITTER), so that no answer depends on how the OS schedules the chips -
 * and under every placement of the chips in processes (--placement one, and two
 * two-process splits: the hot pair isect + hierarchy together, and apart); untimed
 * and quantum renders and traces, too.
 */
#include "tm3test.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <sys/wait.h>

#define ANSWERS_MAX 64

/* tests/answers.txt beside the build directory (the repository root). */
static FILE *open_answers(void)
{
    const char *path = tm3test_repo_path("tests/answers.txt");
    FILE *f = fopen(path, "r");
    if (!f) TM3_FAIL("%s: %s", path, strerror(errno));
    return f;
}

/* Run tm3 render with the configuration's arguments (space-separated) at 32x32 on
 * an embedded board placed as `placement` (NULL: the default); the stats JSON into js. */
static void render_config(const char *config, const char *placement, char *js, size_t jslen)
{
    char dir[PATH_MAX], bin[PATH_MAX + 8], stats[512], buf[2048];
    if (!realpath(tm3test_bindir(), dir)) TM3_FAIL("bin directory: %s", strerror(errno));
    snprintf(bin, sizeof bin, "%s/tm3", dir);
    snprintf(stats, sizeof stats, "%s/stats.json", tm3test_tmpdir());
    snprintf(buf, sizeof buf, "%s", config);
    char *argv[40] = {bin, "render"};
    int n = 2;
    for (char *tok = strtok(buf, " "); tok && n < 30; tok = strtok(NULL, " ")) argv[n++] = tok;
    const char *tail[] = {"-W", "32", "-H", "32", "--stats", stats, "--quiet", "--no-reference", NULL};
    for (int k = 0; tail[k]; k++) argv[n++] = (char *)tail[k];
    if (placement) {
        argv[n++] = "--placement";
        argv[n++] = (char *)placement;
    }
    argv[n] = NULL;
    unlink(stats);
    pid_t pid = tm3test_spawn_quiet(argv);
    int st;
    CHECK(waitpid(pid, &st, 0) == pid);
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) TM3_FAIL("tm3 render %s: status 0x%x", config, st);
    FILE *f = fopen(stats, "r");
    if (!f) TM3_FAIL("tm3 render %s wrote no stats", config);
    size_t got = fread(js, 1, jslen - 1, f);
    js[got] = 0;
    fclose(f);
}

/* Every key=value of the recorded answer must appear as "key":value in js. */
static void check_answer(const char *config, const char *answer, const char *js)
{
    char buf[1024];
    snprintf(buf, sizeof buf, "%s", answer);
    for (char *tok = strtok(buf, " \n"); tok; tok = strtok(NULL, " \n")) {
        char *eq = strchr(tok, '=');
        if (!eq) TM3_FAIL("answers.txt: bad entry '%s'", tok);
        *eq = 0;
        const char *val = eq + 1;
        char want[256];
        if (!strcmp(val, "None")) snprintf(want, sizeof want, "\"%s\":null", tok);
        else if (!strcmp(tok, "image_hash")) snprintf(want, sizeof want, "\"%s\":\"%s\"", tok, val);
        else snprintf(want, sizeof want, "\"%s\":%s,", tok, val);
        if (!strstr(js, want)) {
            const char *at = strstr(js, tok);
            TM3_FAIL("%s: expected %s, got %.40s", config, want, at ? at - 1 : "(missing)");
        }
    }
}

/* Check every `stride`-th configuration (from `first`) with the chips placed as
 * `placement` (NULL: per-chip), which the stats must report. */
static void answers_placed(unsigned first, unsigned stride, const char *placement)
{
    FILE *f = open_answers();
    char line[2048], js[8192];
    unsigned k = 0, checked = 0;
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#' || line[0] == '\n') continue;
        char *bar = strstr(line, " | ");
        if (!bar) TM3_FAIL("answers.txt: no ' | ' in %s", line);
        *bar = 0;
        if (k++ % stride != first) continue;
        render_config(line, placement, js, sizeof js);
        check_answer(line, bar + 3, js);
        char want[64];
        snprintf(want, sizeof want, "\"placement\":\"%s\"", placement ? placement : "per-chip");
        if (!strstr(js, want)) TM3_FAIL("%s: the stats do not report %s", line, want);
        checked++;
    }
    fclose(f);
    CHECK(checked >= (first == 0 && stride == 1 ? 38u : 5u));
}

/* The two-process splits checked: the hot pair (isect, hierarchy) in one process,
 * then apart. */
static const char *const answer_splits[] = {"0,0,1,1", "0,1,1,0"};

TM3_TEST(answers_unchanged) { answers_placed(0, 1, NULL); }

TM3_TEST(answers_unchanged_under_jitter)
{
    setenv("TM3_SYNC_JITTER", "12345", 1); /* the embedded board's chips inherit it */
    answers_placed(1, 5, NULL);
}

TM3_TEST(answers_unchanged_placed_one) { answers_placed(0, 1, "one"); }

TM3_TEST(answers_unchanged_placed_split)
{
    for (size_t k = 0; k < sizeof answer_splits / sizeof answer_splits[0]; k++) answers_placed(0, 1, answer_splits[k]);
}

TM3_TEST(answers_unchanged_placed_under_jitter)
{
    setenv("TM3_SYNC_JITTER", "12345", 1);
    answers_placed(2, 5, "one");
    for (size_t k = 0; k < sizeof answer_splits / sizeof answer_splits[0]; k++)
        answers_placed(3 + (unsigned)k, 5, answer_splits[k]);
}

/* ---- the other levels and the traces under every placement ---------------------- */

static const char *const level_placements[] = {"per-chip", "one", "0,1,1,0"};
#define LEVEL_PLACEMENTS (sizeof level_placements / sizeof level_placements[0])

/* The value text after "key": in js (up to the next ',' or '}'), into out. */
static void stat_text(const char *js, const char *key, char *out, size_t len)
{
    char pat[80];
    snprintf(pat, sizeof pat, "\"%s\":", key);
    const char *p = strstr(js, pat);
    if (!p) TM3_FAIL("the stats have no %s", key);
    p += strlen(pat);
    size_t n = strcspn(p, ",}");
    snprintf(out, len, "%.*s", (int)(n < len ? n : len - 1), p);
}

/* Untimed and quantum renders: under every placement the same image hash and
 * counters (and, with a quantum, the same cycles and late messages). */
TM3_TEST(answers_levels_placed)
{
    static const char *const configs[] = {"sphere --fidelity untimed", "landscape-a --fidelity untimed --traversal exact",
                                          "landscape-a --quantum 64", "tm3-model --quantum 1024"};
    static const char *const keys[] = {"image_hash", "cycles", "late_messages", "triangle_tests", "node_tests",
                                       "isect_requests", "hit_pixels"};
    for (size_t c = 0; c < sizeof configs / sizeof configs[0]; c++) {
        char base[sizeof keys / sizeof keys[0]][64];
        for (size_t p = 0; p < LEVEL_PLACEMENTS; p++) {
            char js[8192];
            render_config(configs[c], level_placements[p], js, sizeof js);
            for (size_t k = 0; k < sizeof keys / sizeof keys[0]; k++) {
                char v[64];
                stat_text(js, keys[k], v, sizeof v);
                if (p == 0) memcpy(base[k], v, sizeof v);
                else if (strcmp(v, base[k]))
                    TM3_FAIL("%s --placement %s: %s %s, per-chip %s", configs[c], level_placements[p], keys[k], v, base[k]);
            }
        }
    }
}

/* The whole file at path, its length in *len. */
static unsigned char *slurp(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) TM3_FAIL("%s: %s", path, strerror(errno));
    CHECK(fseek(f, 0, SEEK_END) == 0);
    long n = ftell(f);
    CHECK(n >= 0 && fseek(f, 0, SEEK_SET) == 0);
    unsigned char *b = malloc((size_t)n + 1);
    CHECK(b != NULL);
    CHECK(fread(b, 1, (size_t)n, f) == (size_t)n);
    fclose(f);
    *len = (size_t)n;
    return b;
}

/* Traces (pcap, VCD, Perfetto JSON) of the twelve chip links of one render under
 * every placement: the same bytes.  (The host link is left out: the frames that
 * cross it during a run - their cycle stamps, the board's CYCLE then, which is the
 * channel clocks' window; the order of a reply and an interrupt event; the values
 * of pids and wall-time counters - differ between any two runs, per-chip too.) */
TM3_TEST(answers_traces_placed)
{
    static const char *const exts[] = {"pcap", "vcd", "json"};
    for (size_t e = 0; e < sizeof exts / sizeof exts[0]; e++) {
        unsigned char *first = NULL;
        size_t first_len = 0;
        for (size_t p = 0; p < LEVEL_PLACEMENTS; p++) {
            char config[512], path[400], js[8192];
            snprintf(path, sizeof path, "%s/t%zu.%s", tm3test_tmpdir(), p, exts[e]);
            snprintf(config, sizeof config,
                     "tm3-model --fidelity cycle --trace %s --trace-filter links=0>1+0>2+0>3+1>0+1>2+1>3+2>0+2>1+2>3+3>0+3>1+3>2",
                     path);
            render_config(config, level_placements[p], js, sizeof js);
            size_t len;
            unsigned char *b = slurp(path, &len);
            CHECK(len > 1000);
            if (!first) {
                first = b;
                first_len = len;
                continue;
            }
            if (len != first_len || memcmp(b, first, len)) {
                size_t at = 0;
                while (at < len && at < first_len && b[at] == first[at]) at++;
                TM3_FAIL("%s trace --placement %s: %zu bytes, per-chip %zu; first difference at byte %zu", exts[e],
                         level_placements[p], len, first_len, at);
            }
            free(b);
        }
        free(first);
    }
}
