/*
 * bench.c - `make bench`: speed figures measured side by side in one run on this
 * machine.  Each section prints its own table; ratios, not absolute times, are
 * what to compare across machines.
 *   - fabric: cost of one window barrier across four chip processes, which bounds
 *     how fast any busy multi-chip run can go;
 *   - host link: DMA throughput and register round-trip latency (bench_hostdrv.c);
 *   - datapath: host time per emulated intersection test (bench_isect.c).
 * Usage: tm3-bench [--bin DIR]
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
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--bin") && i + 1 < argc) bindir = argv[++i];
        else if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) {
            printf("usage: %s [--bin DIR]\n", argv[0]);
            return 0;
        } else {
            fprintf(stderr, "tm3-bench: unknown argument '%s'\n", argv[i]);
            return 2;
        }
    }
    printf("## fabric: window barrier (tm3-bench)\n\n");
    printf("| chips | windows | windows/s | us/window | emulated MHz at 1 window per 4 cycles |\n|---:|---:|---:|---:|---:|\n");
    for (unsigned n = 2; n <= 4; n++) {
        uint64_t w = 200000;
        double r = barrier_rate(n, w);
        printf("| %u | %llu | %.0f | %.2f | %.2f |\n", n, (unsigned long long)w, r, 1e6 / r, r * 4 / 1e6);
    }
    printf("\n");
    int rc = 0;
    rc |= bench_hostdrv(stdout, bindir);
    printf("\n");
    rc |= bench_isect(stdout);
    return rc ? 1 : 0;
}
