/*
 * bench_render.c - `make bench`, the emulator's speed on whole renders (issue 12):
 * each built-in scene at 256x256 and 512x512 through `tm3 render` on an embedded
 * board (four chip processes, fast fidelity, no reference), with this build and,
 * when given (--before DIR: the tools of the last commit with the window barrier,
 * which `make bench` builds into $(BUILD)/before), with that one too, the two runs
 * of each configuration back to back so the machine's load hits both alike.
 * Printed per run: emulated cycles, wall seconds, CPU seconds of all processes
 * (the command and every process it waited for: board and chips), emulated cycles
 * per wall second and per CPU-second, the real-time factor (hardware seconds at
 * 50 MHz / wall seconds), context switches of all processes, and synchronisation
 * steps per intersection request (when the board reports them).  Then the ratios
 * after / before, and a data file for the chart (docs/results/emulator_rtf.dat).
 */
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "standalone_util.h"

#define BENCH_SCENES 5
static const char *const bench_scene[BENCH_SCENES] = {"landscape-a", "landscape-b", "rainstorm", "sphere", "tm3-model"};
static const unsigned bench_size[] = {256, 512};
#define BENCH_NSIZES (sizeof bench_size / sizeof bench_size[0])

struct render_run {
    int ok;
    double cycles, hw_s, wall_s, board_s, cpu_s, csw, steps, waits, requests, hash;
};

/* The number after "key": in js, or -1 (absent or null). */
static double stat_num(const char *js, const char *key)
{
    char pat[64];
    snprintf(pat, sizeof pat, "\"%s\":", key);
    const char *p = strstr(js, pat);
    if (!p) return -1;
    p += strlen(pat);
    char *end;
    double v = strtod(p, &end);
    return end == p ? -1 : v;
}

/* The image hash ("image_hash":"hex") of js as a number, or -1. */
static double stat_hash(const char *js)
{
    const char *p = strstr(js, "\"image_hash\":\"");
    return p ? (double)strtoull(p + 14, NULL, 16) : -1;
}

/* One `DIR/tm3 render SCENE -W S -H S` with the extra arguments (NULL-terminated, at
 * most 8, or NULL): its stats and the rusage of it and all it waited for. */
static struct render_run bench_render_args(const char *dir, const char *scene, unsigned size, const char *const *extra)
{
    struct render_run r = {0};
    char bin[PATH_MAX], stats[PATH_MAX], sz[16];
    snprintf(bin, sizeof bin, "%s/tm3", dir);
    snprintf(stats, sizeof stats, "%s/bench-render-%d.json", dir, (int)getpid());
    snprintf(sz, sizeof sz, "%u", size);
    unlink(stats);
    fflush(NULL);
    double t0 = monotonic_s();
    pid_t pid = fork();
    if (pid < 0) return r;
    if (pid == 0) {
        int null = open("/dev/null", O_WRONLY);
        if (null >= 0) dup2(null, 1);
        const char *argv[20] = {bin, "render", scene, "-W", sz, "-H", sz, "--stats", stats, "--quiet", "--no-reference"};
        for (size_t k = 0; extra && extra[k] && k < 8; k++) argv[11 + k] = extra[k];
        execv(bin, (char *const *)argv);
        _exit(127);
    }
    int st;
    struct rusage ru;
    if (wait4(pid, &st, 0, &ru) != pid || !WIFEXITED(st) || WEXITSTATUS(st) != 0) return r;
    double wall = monotonic_s() - t0;
    FILE *f = fopen(stats, "r");
    if (!f) return r;
    char js[8192];
    size_t n = fread(js, 1, sizeof js - 1, f);
    js[n] = 0;
    fclose(f);
    unlink(stats);
    r.cycles = stat_num(js, "cycles");
    r.hw_s = stat_num(js, "hw_seconds");
    r.wall_s = wall;
    r.cpu_s = (double)ru.ru_utime.tv_sec + (double)ru.ru_stime.tv_sec +
              ((double)ru.ru_utime.tv_usec + (double)ru.ru_stime.tv_usec) / 1e6;
    r.csw = (double)ru.ru_nvcsw + (double)ru.ru_nivcsw;
    r.steps = stat_num(js, "sync_steps");
    r.waits = stat_num(js, "sync_waits");
    r.board_s = stat_num(js, "wall_seconds"); /* the board's part: the tiles' loads, runs and reads */
    r.requests = stat_num(js, "isect_requests");
    r.hash = stat_hash(js);
    r.ok = r.cycles > 0 || (r.cycles == -1 && r.hash >= 0); /* untimed renders report no cycles */
    return r;
}

static struct render_run bench_render_one(const char *dir, const char *scene, unsigned size)
{
    return bench_render_args(dir, scene, size, NULL);
}

static void bench_render_row(FILE *out, const char *build, const char *scene, unsigned size, const struct render_run *r)
{
    if (!r->ok) {
        fprintf(out, "| `%s` | %u² | %s | failed |||||||\n", scene, size, build);
        return;
    }
    char spr[32] = "-";
    if (r->steps >= 0 && r->requests > 0) snprintf(spr, sizeof spr, "%.2f", r->steps / r->requests);
    fprintf(out, "| `%s` | %u² | %s | %.0f | %.2f | %.2f | %.2f M | %.2f M | %.3f | %.0f | %s |\n", scene, size, build,
            r->cycles, r->wall_s, r->cpu_s, r->cycles / r->wall_s / 1e6, r->cycles / r->cpu_s / 1e6,
            r->hw_s / r->wall_s, r->csw, spr);
}

/* The table again, as markdown, beside the data file (FILE.dat -> FILE.md), for
 * docs/results/tables.md (tools/results.py puts it there; the page §4 links it). */
static void bench_render_md(const char *datfile, int have_before, struct render_run now[][BENCH_NSIZES],
                            struct render_run old[][BENCH_NSIZES])
{
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s", datfile);
    char *dot = strrchr(path, '.');
    if (!dot || strlen(dot) < 3) return;
    strcpy(dot, ".md");
    FILE *f = fopen(path, "w");
    if (!f) return;
    fprintf(f, "| scene | size | build | cycles | wall s | CPU s | cycles/wall-s | cycles/CPU-s | real-time factor | "
               "context switches | sync steps/request |\n|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    for (size_t z = 0; z < BENCH_NSIZES; z++)
        for (int s = 0; s < BENCH_SCENES; s++) {
            if (have_before) bench_render_row(f, "barrier", bench_scene[s], bench_size[z], &old[s][z]);
            bench_render_row(f, "channel clocks", bench_scene[s], bench_size[z], &now[s][z]);
        }
    if (have_before) {
        fprintf(f, "\n| scene | size | wall speed-up | CPU speed-up | context switches, barrier / clocks |\n"
                   "|---|---:|---:|---:|---:|\n");
        for (size_t z = 0; z < BENCH_NSIZES; z++)
            for (int s = 0; s < BENCH_SCENES; s++) {
                const struct render_run *a = &old[s][z], *b = &now[s][z];
                if (a->ok && b->ok)
                    fprintf(f, "| `%s` | %u² | %.1f× | %.1f× | %.1f× |\n", bench_scene[s], bench_size[z],
                            a->wall_s / b->wall_s, a->cpu_s / b->cpu_s, a->csw / b->csw);
            }
    }
    fclose(f);
}

int bench_render_policies(FILE *out, const char *bindir);

/* landscape-a at 256x256 once per waiting policy (TM3_SYNC_SPIN / TM3_SYNC_YIELD,
 * read by the board when it creates the fabric): how chips should wait, on whole
 * renders with four chip processes, the board and the host on this machine. */
int bench_render_policies(FILE *out, const char *bindir)
{
    static const struct { const char *spin, *yield, *what; } pol[] = {
        {"0", "0", "futex at once"},           {"200", "0", "200 pause polls, then futex"},
        {"2000", "0", "2000 pause polls, then futex"}, {"10", "1", "10 yields, then futex"},
        {"50", "1", "50 yields, then futex (default)"}, {"400", "1", "400 yields, then futex"},
    };
    fprintf(out, "## fabric: how a waiting chip waits, on landscape-a 256x256 (tm3-bench)\n\n"
                 "| waiting | wall s | CPU s | context switches |\n|---|---:|---:|---:|\n");
    int rc = 0;
    for (size_t k = 0; k < sizeof pol / sizeof pol[0]; k++) {
        setenv("TM3_SYNC_SPIN", pol[k].spin, 1);
        setenv("TM3_SYNC_YIELD", pol[k].yield, 1);
        struct render_run r = bench_render_one(bindir, "landscape-a", 256);
        if (!r.ok) rc = 1;
        fprintf(out, "| %s | %.2f | %.2f | %.0f |\n", pol[k].what, r.wall_s, r.cpu_s, r.csw);
        fflush(out);
    }
    unsetenv("TM3_SYNC_SPIN");
    unsetenv("TM3_SYNC_YIELD");
    return rc;
}

int bench_render(FILE *out, const char *bindir, const char *before, const char *datfile);

int bench_render(FILE *out, const char *bindir, const char *before, const char *datfile)
{
    char before_tm3[PATH_MAX];
    snprintf(before_tm3, sizeof before_tm3, "%s/tm3", before ? before : "");
    int have_before = before && access(before_tm3, X_OK) == 0;
    fprintf(out, "## render: emulator speed on whole renders (tm3-bench)\n\n");
    if (!have_before)
        fprintf(out, "(no `before` build%s%s: only this build is measured)\n\n", before ? " at " : "",
                before ? before : "");
    fprintf(out, "| scene | size | build | cycles | wall s | CPU s | cycles/wall-s | cycles/CPU-s | real-time factor | "
                 "context switches | sync steps/request |\n|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    struct render_run now[BENCH_SCENES][BENCH_NSIZES], old[BENCH_SCENES][BENCH_NSIZES];
    memset(old, 0, sizeof old);
    int rc = 0;
    for (size_t z = 0; z < BENCH_NSIZES; z++)
        for (int s = 0; s < BENCH_SCENES; s++) {
            if (have_before) {
                old[s][z] = bench_render_one(before, bench_scene[s], bench_size[z]);
                bench_render_row(out, "before", bench_scene[s], bench_size[z], &old[s][z]);
            }
            now[s][z] = bench_render_one(bindir, bench_scene[s], bench_size[z]);
            bench_render_row(out, "after", bench_scene[s], bench_size[z], &now[s][z]);
            if (!now[s][z].ok) rc = 1;
            if (have_before && old[s][z].ok && now[s][z].ok && old[s][z].cycles != now[s][z].cycles) {
                fprintf(out, "| | | **cycles differ** |||||||||\n");
                rc = 1;
            }
            fflush(out);
        }
    if (have_before) {
        fprintf(out, "\n| scene | size | wall speed-up | CPU speed-up | context switches before / after |\n"
                     "|---|---:|---:|---:|---:|\n");
        for (size_t z = 0; z < BENCH_NSIZES; z++)
            for (int s = 0; s < BENCH_SCENES; s++) {
                const struct render_run *a = &old[s][z], *b = &now[s][z];
                if (!a->ok || !b->ok) continue;
                fprintf(out, "| `%s` | %u² | %.1f× | %.1f× | %.1f× |\n", bench_scene[s], bench_size[z],
                        a->wall_s / b->wall_s, a->cpu_s / b->cpu_s, a->csw / b->csw);
            }
    }
    fprintf(out, "\n");
    if (datfile) bench_render_md(datfile, have_before, now, old);
    FILE *d = datfile ? fopen(datfile, "w") : NULL;
    if (d) {
        fprintf(d, "# scene rtf_before_256 rtf_after_256 rtf_before_512 rtf_after_512 (tm3-bench render; -1: not run)\n");
        for (int s = 0; s < BENCH_SCENES; s++) {
            fprintf(d, "%s", bench_scene[s]);
            for (size_t z = 0; z < BENCH_NSIZES; z++)
                fprintf(d, " %.5f %.5f", old[s][z].ok ? old[s][z].hw_s / old[s][z].wall_s : -1,
                        now[s][z].ok ? now[s][z].hw_s / now[s][z].wall_s : -1);
            fprintf(d, "\n");
        }
        fclose(d);
    }
    return rc;
}

/* ---- placement (issue 24) ------------------------------------------------------------ */

#define PLACE_REPS 3
static const char *const place_name[] = {"per-chip", "one", "0,0,0,1", "0,0,1,1"};
#define PLACE_N (sizeof place_name / sizeof place_name[0])

/* The median run of n by wall time (n odd, n <= PLACE_REPS); any failed run fails it. */
static struct render_run place_median(struct render_run *r, int n)
{
    for (int i = 0; i < n; i++)
        if (!r[i].ok) return r[i];
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && r[j].wall_s < r[j - 1].wall_s; j--) {
            struct render_run t = r[j];
            r[j] = r[j - 1];
            r[j - 1] = t;
        }
    return r[n / 2];
}

static void place_row(FILE *out, const char *scene, unsigned size, const char *fid, const char *placement,
                      const struct render_run *r, const struct render_run *base)
{
    if (!r->ok) {
        fprintf(out, "| `%s` | %u² | %s | `%s` | failed |||||||||\n", scene, size, fid, placement);
        return;
    }
    char cyc[32] = "-", cps[48] = "-", rtf[48] = "-";
    if (r->cycles > 0) {
        snprintf(cyc, sizeof cyc, "%.0f", r->cycles);
        snprintf(cps, sizeof cps, "%.1f M / %.1f M", r->cycles / r->wall_s / 1e6, r->cycles / r->board_s / 1e6);
        snprintf(rtf, sizeof rtf, "%.2f / %.2f", r->hw_s / r->wall_s, r->hw_s / r->board_s);
    }
    fprintf(out, "| `%s` | %u² | %s | `%s` | %s | %.3f | %.3f | %.3f | %s | %s | %.0f | %.0f | %.0f | %.2f× |\n", scene, size,
            fid, placement, cyc, r->wall_s, r->board_s, r->cpu_s, cps, rtf, r->steps, r->waits, r->csw,
            base && base->ok ? base->wall_s / r->wall_s : 1.0);
}

int bench_placement(FILE *out, const char *bindir, const char *mdfile);

/* Each scene at 324x324 (the paper's size) and 512x512, fast fidelity, under each
 * placement, PLACE_REPS runs each interleaved (placement by placement within a
 * repetition, so the machine's load hits all alike), medians by wall time; then
 * untimed; then how a split's processes wait (spin or yield).  Every placement's
 * cycles and image hash must equal per-chip's. */
int bench_placement(FILE *out, const char *bindir, const char *mdfile)
{
    static const unsigned sizes[] = {324, 512};
    static const char *const fids[] = {"fast", "untimed"};
    FILE *md = mdfile ? fopen(mdfile, "w") : NULL;
    FILE *outs[2] = {out, md};
    const char *head = "| scene | size | fidelity | placement | cycles | wall s, whole command | board wall s | CPU s, "
                       "all processes | cycles/wall-s, whole / board | real-time factor, whole / board | sync steps | "
                       "sync waits | context switches | speed-up on per-chip (whole) |\n"
                       "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    fprintf(out, "## placement: the same renders with the chips in 4, 2 and 1 processes (tm3-bench, medians of %d)\n\n%s",
            PLACE_REPS, head);
    if (md) fprintf(md, "%s", head);
    int rc = 0;
    for (size_t fi = 0; fi < 2; fi++)
        for (size_t z = 0; z < 2; z++)
            for (int s = 0; s < BENCH_SCENES; s++) {
                if (fi == 1 && z == 0) continue; /* untimed: 512² only, it is quick */
                struct render_run runs[PLACE_N][PLACE_REPS], med[PLACE_N];
                for (int k = 0; k < PLACE_REPS; k++)
                    for (size_t p = 0; p < PLACE_N; p++) {
                        const char *extra[] = {"--fidelity", fids[fi], "--placement", place_name[p], NULL};
                        runs[p][k] = bench_render_args(bindir, bench_scene[s], sizes[z], extra);
                    }
                for (size_t p = 0; p < PLACE_N; p++) {
                    med[p] = place_median(runs[p], PLACE_REPS);
                    for (size_t o = 0; o < 2; o++)
                        if (outs[o]) place_row(outs[o], bench_scene[s], sizes[z], fids[fi], place_name[p], &med[p], &med[0]);
                    if (!med[p].ok || med[p].cycles != med[0].cycles || med[p].hash != med[0].hash) {
                        fprintf(out, "| | | | **%s differs from per-chip or failed** |||||||||||\n", place_name[p]);
                        rc = 1;
                    }
                }
                fflush(out);
            }
    static const char *const waits[] = {"yield", "spin"};
    const char *whead = "\n| waiting (`tm3emu --sync-wait`; landscape-a 324², fast) | placement | wall s | CPU s | sync waits | "
                        "context switches |\n"
                        "|---|---|---:|---:|---:|---:|\n";
    fprintf(out, "%s", whead);
    if (md) fprintf(md, "%s", whead);
    for (size_t p = 0; p < PLACE_N; p++)
        for (size_t w = 0; w < 2; w++) {
            if (!strcmp(place_name[p], "one")) continue; /* one process never waits for another */
            struct render_run runs[PLACE_REPS];
            setenv("TM3_SYNC_WAIT", waits[w], 1); /* what tm3emu --sync-wait sets, for the embedded board */
            for (int k = 0; k < PLACE_REPS; k++) {
                const char *extra[] = {"--fidelity", "fast", "--placement", place_name[p], NULL};
                runs[k] = bench_render_args(bindir, "landscape-a", 324, extra);
            }
            unsetenv("TM3_SYNC_WAIT");
            struct render_run m = place_median(runs, PLACE_REPS);
            for (size_t o = 0; o < 2; o++)
                if (outs[o])
                    fprintf(outs[o], "| %s | `%s` | %.3f | %.3f | %.0f | %.0f |\n", waits[w], place_name[p], m.wall_s,
                            m.cpu_s, m.waits, m.csw);
            if (!m.ok) rc = 1;
        }
    fprintf(out, "\n");
    if (md) fclose(md);
    return rc;
}
