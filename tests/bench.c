/*
 * bench.c - `make bench`: speed figures measured side by side in one run on this
 * machine.  Each section prints its own table; ratios, not absolute times, are
 * what to compare across machines.
 *   - fabric: cost of one window barrier across four chip processes, which bounds
 *     how fast any busy multi-chip run can go;
 *   - host link: DMA throughput and register round-trip latency (bench_hostdrv.c);
 *   - datapath: host time per emulated intersection test (bench_isect.c);
 *   - hier: the bounding hierarchy unit per scene and configuration (bench_hier.c);
 *   - trace: wall-time cost of traffic tracing, raw and with the writers (bench_trace.c).
 * Usage: tm3-bench [--bin DIR] [SECTION...]   (no SECTION: all of them)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "link.h"

int bench_hostdrv(FILE *out, const char *bindir);
int bench_isect(FILE *out);
int bench_hier(FILE *out, const char *bindir);
int bench_trace(FILE *out, const char *bindir);

static const char *const bench_sections[] = {"fabric", "hostlink", "datapath", "hier", "trace"};
#define BENCH_NSECTIONS (sizeof bench_sections / sizeof bench_sections[0])

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

/* Windows per second when `nchips` processes meet at the barrier every window. */
static double barrier_rate(unsigned nchips, uint64_t windows)
{
    struct fabric *f;
    int fd = fabric_create(4, 64, &f);
    if (fd < 0) return 0;
    fabric_run_prepare(f, (1u << nchips) - 1, 0);
    double t0 = now_s();
    pid_t kids[TM3_NUM_CHIPS];
    for (unsigned i = 0; i < nchips; i++) {
        kids[i] = fork();
        if (kids[i] == 0) {
            uint64_t t = 0;
            while (t != TM3_NEVER) {
                int aborted;
                uint64_t next = t + f->quantum < windows * f->quantum ? t + f->quantum : TM3_NEVER;
                t = fabric_barrier(f, i, next, &aborted);
                if (aborted) _exit(1);
            }
            _exit(0);
        }
    }
    for (unsigned i = 0; i < nchips; i++) waitpid(kids[i], NULL, 0);
    double dt = now_s() - t0;
    fabric_detach(f);
    close(fd);
    return (double)windows / dt;
}

int main(int argc, char **argv)
{
    const char *bindir = "build";
    int want[BENCH_NSECTIONS] = {0}, any = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--bin") && i + 1 < argc) {
            bindir = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) {
            printf("usage: %s [--bin DIR] [SECTION...]\nsections: fabric hostlink datapath hier trace (default: all)\n",
                   argv[0]);
            return 0;
        }
        size_t k = 0;
        while (k < BENCH_NSECTIONS && strcmp(argv[i], bench_sections[k])) k++;
        if (k == BENCH_NSECTIONS) {
            fprintf(stderr, "tm3-bench: unknown argument '%s' (sections: fabric hostlink datapath hier trace)\n", argv[i]);
            return 2;
        }
        want[k] = any = 1;
    }
    if (!any)
        for (size_t k = 0; k < BENCH_NSECTIONS; k++) want[k] = 1;
    int rc = 0;
    if (want[0]) {
        printf("## fabric: window barrier (tm3-bench)\n\n");
        printf("| chips | windows | windows/s | us/window | emulated MHz at 1 window per 4 cycles |\n"
               "|---:|---:|---:|---:|---:|\n");
        for (unsigned n = 2; n <= 4; n++) {
            uint64_t w = 200000;
            double r = barrier_rate(n, w);
            printf("| %u | %llu | %.0f | %.2f | %.2f |\n", n, (unsigned long long)w, r, 1e6 / r, r * 4 / 1e6);
        }
        printf("\n");
    }
    if (want[1]) {
        rc |= bench_hostdrv(stdout, bindir);
        printf("\n");
    }
    if (want[2]) {
        rc |= bench_isect(stdout);
        printf("\n");
    }
    if (want[3]) rc |= bench_hier(stdout, bindir);
    if (want[4]) {
        printf("\n");
        rc |= bench_trace(stdout, bindir);
    }
    return rc ? 1 : 0;
}
