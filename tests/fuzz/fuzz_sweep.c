/*
 * fuzz_sweep.c - libFuzzer target: sweep plans (hostdrv/sweep/sweep.c,
 * docs/sweep.md) from a hostile file: the input is the plan's text, parsed and
 * expanded into points by sweep_plan_parse as `tm3 sweep` does before it runs
 * anything.  A refused plan leaves no points and an error naming the file.  An
 * accepted one keeps the plan format's promises: 1..SWEEP_MAX_POINTS points, every
 * command line (the point's identity) told apart from every other, each point's
 * arguments its command, a scene not starting with '-', then -W/-H and options of
 * that command in the table's order, none of them one the sweep sets itself, an
 * image extension of the list; and a point's own JSON, given back to the parser as
 * a plan of one run, is the same point (same command line, image and command).
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "harness_board.h" /* fuzz_fail */
#include "sweep.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define NAME "plan.json"

/* The arguments of one point against its command line and the option tables. */
static void check_point(const struct sweep_point *pt, size_t i)
{
    const char *cmd = pt->export_pov ? "export-pov" : "render";
    char **a = pt->args;
    if (!a || !a[0] || strcmp(a[0], cmd)) fuzz_fail("point %zu: args[0] is not %s", i, cmd);
    if (!a[1] || !a[1][0] || a[1][0] == '-') fuzz_fail("point %zu: scene argument '%s'", i, a[1] ? a[1] : "(none)");
    size_t k = 2;
    if (a[k] && !strcmp(a[k], "-W")) {
        if (!a[k + 1] || !a[k + 2] || strcmp(a[k + 2], "-H") || !a[k + 3] || strcmp(a[k + 1], a[k + 3]))
            fuzz_fail("point %zu: -W without a matching -H", i);
        long v = strtol(a[k + 1], NULL, 10);
        if (v < 1 || v > 16384) fuzz_fail("point %zu: size %s outside 1..16384", i, a[k + 1]);
        k += 4;
    }
    for (; a[k]; k++) {
        if (strncmp(a[k], "--", 2)) fuzz_fail("point %zu: argument %zu '%s' is not an option", i, k, a[k]);
        if (sweep_option_known(cmd, a[k] + 2) != 1)
            fuzz_fail("point %zu: option %s is not one plans may name for %s", i, a[k], cmd);
        /* a value follows unless it is a flag; a value never starts a new option by accident
         * of the table: the next argument is checked as an option or skipped as a value */
        static const char *const flags[] = {"--no-reference", "--watertight", "--silhouette", "--flat"};
        int flag = 0;
        for (size_t f = 0; f < sizeof flags / sizeof flags[0]; f++) flag |= !strcmp(a[k], flags[f]);
        if (!flag) {
            if (!a[k + 1] || !a[k + 1][0]) fuzz_fail("point %zu: option %s without a value", i, a[k]);
            k++;
        }
    }
    if (strncmp(pt->key, "tm3 ", 4) || strncmp(pt->key + 4, cmd, strlen(cmd)))
        fuzz_fail("point %zu: command line '%s' does not start with tm3 %s", i, pt->key, cmd);
    if (pt->image_ext) {
        static const char *const ok[] = {"png", "tif", "tiff", "exr"};
        int good = 0;
        for (size_t e = 0; e < (pt->export_pov ? 1u : 4u); e++) good |= !strcmp(pt->image_ext, ok[e]);
        if (!good) fuzz_fail("point %zu: image extension '%s'", i, pt->image_ext);
    }
    if (!pt->point_json || pt->point_json[0] != '{' || !pt->sweep || !pt->sweep[0])
        fuzz_fail("point %zu: no point JSON or sweep name", i);
}

/* A point's JSON as a plan of one run must give the same point. */
static void check_round_trip(const struct sweep_point *pt, size_t i)
{
    static const char head[] = "{\"tm3_sweep\":1,\"runs\":[", tail[] = "]}";
    size_t n = strlen(pt->point_json);
    char *text = malloc(sizeof head + n + sizeof tail);
    if (!text) return;
    memcpy(text, head, sizeof head - 1);
    memcpy(text + sizeof head - 1, pt->point_json, n);
    memcpy(text + sizeof head - 1 + n, tail, sizeof tail);
    struct sweep_plan q;
    char err[1024];
    if (sweep_plan_parse(text, strlen(text), "again.json", &q, err, sizeof err) != 0)
        fuzz_fail("point %zu's own JSON %s is refused as a run: %s", i, pt->point_json, err);
    if (q.n != 1 || strcmp(q.pts[0].key, pt->key) || q.pts[0].export_pov != pt->export_pov ||
        !pt->image_ext != !q.pts[0].image_ext || (pt->image_ext && strcmp(pt->image_ext, q.pts[0].image_ext)))
        fuzz_fail("point %zu ('%s') read back from its JSON %s is '%s'", i, pt->key, pt->point_json,
                  q.n ? q.pts[0].key : "(nothing)");
    sweep_plan_free(&q);
    free(text);
}

static int key_cmp(const void *a, const void *b) { return strcmp(*(const char *const *)a, *(const char *const *)b); }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_log_input(data, size);
    struct sweep_plan p;
    char err[1024];
    memset(err, 0x55, sizeof err);
    int rc = sweep_plan_parse((const char *)data, size, NAME, &p, err, sizeof err);
    if (rc != 0) {
        if (rc != -1) fuzz_fail("sweep_plan_parse returned %d", rc);
        if (p.pts || p.n) fuzz_fail("a refused plan left %zu points", p.n);
        if (!memchr(err, 0, sizeof err) || strncmp(err, NAME, strlen(NAME)))
            fuzz_fail("refusal message does not name the plan: %.80s", err);
        return 0;
    }
    if (p.n < 1 || p.n > SWEEP_MAX_POINTS || !p.pts) fuzz_fail("an accepted plan has %zu points", p.n);
    for (size_t i = 0; i < p.n; i++) check_point(&p.pts[i], i);
    /* identities are distinct (sort a copy of the keys) */
    const char **keys = malloc(p.n * sizeof *keys);
    if (keys) {
        for (size_t i = 0; i < p.n; i++) keys[i] = p.pts[i].key;
        qsort(keys, p.n, sizeof *keys, key_cmp);
        for (size_t i = 1; i < p.n; i++)
            if (!strcmp(keys[i - 1], keys[i])) fuzz_fail("two points have one command line '%s'", keys[i]);
        free(keys);
    }
    for (size_t i = 0; i < p.n && i < 8; i++) check_round_trip(&p.pts[i], i);
    sweep_plan_free(&p);
    return 0;
}
