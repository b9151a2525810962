/*
 * bench_trace.c - `make bench`, the wall-time cost of traffic tracing
 * (docs/tracing.md).  Two workloads through the real chip processes, each run
 * untraced, traced into the raw sink only, and traced through a session that
 * also writes pcap, VCD and JSON: a linktest ring of one-beat messages (4 x
 * BENCH_TRACE_WORDS messages in one run: the densest traffic there is, so the
 * chips' trace rings fill and wait for the board) and a brute-force render of a
 * random mesh.  Printed: best-of-three wall time, records, slowdown, time per
 * record; emulated cycles must be equal in every column (the bench fails if not).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include "mesh.h"
#include "render.h"
#include "scene_compile.h"
#include "tm3drv.h"
#include "trace.h"
#include "standalone_util.h"

#define BENCH_TRACE_WORDS 65536u
#define BENCH_TRACE_REPS 3
#define BENCH_TRACE_TRIS 64u
#define BENCH_TRACE_DIM 64u

/* Program the one-beat linktest ring (data is whatever the SRAM holds). */
static int bt_ring_program(tm3drv *d)
{
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        uint32_t p[TM3_NUM_PARAMS] = {0};
        p[TM3_LINKTEST_DEST] = (c + 1) % TM3_NUM_CHIPS;
        p[TM3_LINKTEST_DST] = 0x100000;
        p[TM3_LINKTEST_WORDS] = BENCH_TRACE_WORDS;
        p[TM3_LINKTEST_BURST] = 1;
        p[TM3_LINKTEST_EXPECT] = BENCH_TRACE_WORDS;
        if (tm3drv_program(d, c, TM3_ROLE_LINKTEST, p)) return -1;
    }
    return 0;
}

/* A random mesh in the unit cube, compiled, and a camera looking at it. */
static int bt_scene(struct scene_image *img, struct tm3_camera *cam)
{
    struct mesh m;
    char err[256];
    if (mesh_alloc(&m, 3 * BENCH_TRACE_TRIS, BENCH_TRACE_TRIS, 0, err, sizeof err)) return -1;
    uint64_t s = 99;
    for (uint32_t t = 0; t < BENCH_TRACE_TRIS; t++)
        for (int v = 0; v < 3; v++) {
            for (int k = 0; k < 3; k++) {
                s = s * 6364136223846793005ull + 1442695040888963407ull;
                m.verts[3 * t + v][k] = (float)((double)(s >> 11) / 9007199254740992.0);
            }
            m.tris[t][v] = 3 * t + (uint32_t)v;
        }
    struct scene_opts o = scene_opts_default();
    double lo[3], hi[3], c[3], side = 0;
    mesh_bounds(&m, lo, hi);
    for (int k = 0; k < 3; k++) {
        c[k] = (lo[k] + hi[k]) / 2;
        if (hi[k] - lo[k] > side) side = hi[k] - lo[k];
    }
    int rc = scene_compile(&m, &o, img, err, sizeof err);
    mesh_free(&m);
    /* From 0.9 of the longest side away: inside the compiled world. */
    struct render_view v = {{c[0], c[1], c[2] - 0.9 * side}, {c[0], c[1], c[2]}, {0, 1, 0}, 60, BENCH_TRACE_DIM,
                            BENCH_TRACE_DIM};
    if (!rc) rc = render_camera(&img->world, &v, cam, err, sizeof err);
    if (rc) fprintf(stderr, "bench trace: scene: %s\n", err);
    return rc;
}

/* mode 0: untraced, 1: raw sink, 2: session writing pcap + vcd + json (three runs). */
static int bt_one(tm3drv *d, int workload, int mode, const struct scene_image *img, const struct tm3_camera *cam,
                  const char *dir, double *wall, uint64_t *cycles, uint64_t *records)
{
    static const char *const ext[] = {"pcap", "vcd", "json"};
    char err[512];
    *records = 0;
    double t0 = monotonic_s();
    int nfmt = mode == 2 ? 3 : 1;
    for (int f = 0; f < nfmt; f++) {
        struct trace_session *ts = NULL;
        int sink = -1;
        if (mode == 1) {
            sink = memfd_create("bench-trace", MFD_CLOEXEC);
            if (sink < 0 || tm3drv_trace_start(d, sink, NULL)) return -1;
        } else if (mode == 2) {
            char path[600];
            snprintf(path, sizeof path, "%s/bench.%s", dir, ext[f]);
            if (!(ts = trace_session_begin(d, path, NULL, err, sizeof err))) {
                fprintf(stderr, "bench trace: %s\n", err);
                return -1;
            }
        }
        if (workload == 0) {
            if (bt_ring_program(d) || tm3drv_run(d, 60000, cycles)) return -1;
        } else {
            struct render_opts o = render_opts_default();
            o.fidelity = TM3_FIDELITY_FAST;
            struct render_result r;
            if (render_run(d, img, cam, &o, &r, err, sizeof err)) {
                fprintf(stderr, "bench trace: %s\n", err);
                return -1;
            }
            *cycles = r.run_cycles;
            render_result_free(&r);
        }
        struct tm3_trace_status st = {0};
        if (mode == 1) {
            if (tm3drv_trace_stop(d, &st)) return -1;
            close(sink);
        } else if (mode == 2 && trace_session_end(ts, &st, err, sizeof err)) {
            fprintf(stderr, "bench trace: %s\n", err);
            return -1;
        }
        *records += st.records;
    }
    *wall = (monotonic_s() - t0) / nfmt;
    if (mode == 2) *records /= 3;
    return 0;
}

int bench_trace(FILE *out, const char *bindir)
{
    char err[512], dir[] = "/tmp/tm3-bench-trace.XXXXXX";
    if (!mkdtemp(dir)) return 1;
    struct scene_image img;
    struct tm3_camera cam;
    if (bt_scene(&img, &cam)) return 1;
    tm3drv *d = tm3drv_open_embedded(bindir, 60000, err, sizeof err);
    if (!d) {
        fprintf(stderr, "bench trace: %s\n", err);
        return 1;
    }
    static const char *const wl[] = {"linktest ring, 4 x 65536 one-beat messages", "brute-force render 64x64, 64 triangles"};
    static const char *const modes[] = {"untraced", "traced (raw sink)", "traced + pcap/vcd/json writer"};
    fprintf(out, "## trace: wall-time cost of tracing (tm3-bench trace)\n\n");
    fprintf(out, "| workload | mode | emulated cycles | records | wall s (best of %d) | slowdown | us per record |\n"
                 "|---|---|---:|---:|---:|---:|---:|\n", BENCH_TRACE_REPS);
    int rc = 0;
    for (int w = 0; w < 2 && !rc; w++) {
        double base = 0;
        uint64_t base_cycles = 0;
        for (int m = 0; m < 3 && !rc; m++) {
            double best = 1e30;
            uint64_t cycles = 0, records = 0;
            for (int r = 0; r < BENCH_TRACE_REPS && !rc; r++) {
                double wall;
                if (bt_one(d, w, m, &img, &cam, dir, &wall, &cycles, &records)) {
                    fprintf(stderr, "bench trace: %s\n", tm3drv_errmsg(d));
                    rc = 1;
                } else if (wall < best) {
                    best = wall;
                }
            }
            if (rc) break;
            if (m == 0) {
                base = best;
                base_cycles = cycles;
            } else if (cycles != base_cycles) {
                fprintf(stderr, "bench trace: tracing changed the cycle count (%llu vs %llu)\n",
                        (unsigned long long)cycles, (unsigned long long)base_cycles);
                rc = 1;
            }
            /* (traced - untraced) / records.  Both are best-of-N wall times of runs that
             * jitter by several percent; where tracing costs less than that jitter the
             * traced best can come out below the untraced one, and the difference is
             * noise, not a negative cost: say so rather than print a negative time. */
            char per[32] = "-";
            if (m && records) {
                if (best > base) snprintf(per, sizeof per, "%.3f", 1e6 * (best - base) / (double)records);
                else snprintf(per, sizeof per, "< noise");
            }
            fprintf(out, "| %s | %s | %llu | %llu | %.3f | %.2fx | %s |\n", wl[w], modes[m], (unsigned long long)cycles,
                    (unsigned long long)records, best, base > 0 ? best / base : 0.0, per);
        }
    }
    fprintf(out, "\nus per record = (traced best - untraced best) / records.  \"< noise\": the traced\n"
                 "best was not slower than the untraced best, so the cost per record is below the\n"
                 "run-to-run jitter of the wall times and cannot be read from this run.\n");
    tm3drv_close(d);
    scene_image_free(&img);
    static const char *const ext[] = {"pcap", "vcd", "json"};
    for (int f = 0; f < 3; f++) {
        char path[600];
        snprintf(path, sizeof path, "%s/bench.%s", dir, ext[f]);
        unlink(path);
    }
    rmdir(dir);
    fprintf(out, "\n");
    return rc;
}
