/*
 * bench.c - `make bench`: speed figures measured side by side in one run on this
 * machine.  Each section prints its own table; ratios, not absolute times, are
 * what to compare across machines.
 *   - fabric: cost of one message hand-off between two chip processes (each one
 *     wakes the receiver), per spin setting: the synchronisation's cost per message;
 *   - host link: DMA throughput and register round-trip latency (bench_hostdrv.c);
 *   - datapath: host time per emulated intersection test (bench_isect.c);
 *   - hier: the bounding hierarchy unit per scene and configuration (bench_hier.c);
 *   - trace: wall-time cost of traffic tracing, raw and with the writers (bench_trace.c);
 *   - render: whole renders per scene, this build against an older one (bench_render.c);
 *   - usb: one board over its socket and over USB, side by side (bench_usb.c);
 *   - placement: whole renders with the chips in 4, 2 and 1 processes (bench_render.c).
 * Usage: tm3-bench [--bin DIR] [SECTION...]   (no SECTION: all of them; --link-measure SPEC is
 * the usb section's measuring child)
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "link.h"
#include "standalone_util.h"

int bench_hostdrv(FILE *out, const char *bindir);
int bench_isect(FILE *out);
int bench_hier(FILE *out, const char *bindir);
int bench_trace(FILE *out, const char *bindir);
int bench_render(FILE *out, const char *bindir, const char *before, const char *datfile);
int bench_render_policies(FILE *out, const char *bindir);
int bench_usb(FILE *out, const char *bindir, const char *self, const char *mdfile, const char *before);
int bench_link_measure(const char *spec);
int bench_placement(FILE *out, const char *bindir, const char *mdfile);

static const char *const bench_sections[] = {"fabric", "hostlink", "datapath", "hier", "trace", "render", "usb",
                                             "placement"};
#define BENCH_NSECTIONS (sizeof bench_sections / sizeof bench_sections[0])

/* Hand-offs per second when two chip processes pass one message back and forth
 * (each message wakes the other: the synchronisation's cost per message), with
 * `spin` polls before a waiter sleeps. */
static double handoff_rate(uint32_t spin, uint32_t yield, uint64_t messages, double *cpu_s)
{
    struct fabric *f;
    int fd = fabric_create(4, 64, &f);
    if (fd < 0) return 0;
    f->sync.wait_policy = SYNC_WAIT_FIXED;
    f->sync.spin = spin;
    f->sync.yield = yield;
    fabric_run_prepare(f, 0x3, 0);
    struct rusage r0, r1;
    getrusage(RUSAGE_CHILDREN, &r0);
    double t0 = monotonic_s();
    pid_t kids[2];
    for (unsigned i = 0; i < 2; i++) {
        kids[i] = fork();
        if (kids[i] == 0) {
            uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
            for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
                for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) react[k][d] = k == 1 - i && d == 1 - i ? 1 : LINK_NO_PATH;
            fabric_sync_join(f, i, react);
            struct sync_proc sp;
            sync_proc_init(&sp, f, i, 1u << i);
            sync_proc_begin(&sp, 1u << i, 0);
            uint64_t t = 0, pending = i == 0 ? 0 : TM3_NEVER, sent = 0;
            for (;;) {
                struct sync_snapshot snap = {.time = t, .next_event = pending};
                for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) snap.next_send[d] = d == 1 - i ? pending : TM3_NEVER;
                uint64_t h;
                enum sync_status st = sync_proc_step(&sp, i, &snap, &h);
                if (st != SYNC_GO) _exit(st == SYNC_OVER ? 0 : 1);
                struct link_msg m = {.kind = 1, .bits = 64};
                if (pending < h) {
                    if (link_push(fabric_link(f, i, 1 - i), pending, &m) != 0) _exit(2);
                    pending = TM3_NEVER;
                    sent++;
                }
                while (link_peek(fabric_link(f, 1 - i, i)) < h) {
                    link_pop(fabric_link(f, 1 - i, i), &m);
                    if (sent < messages / 2) pending = m.arrive_cycle + 1;
                }
                t = h;
            }
        }
    }
    for (unsigned i = 0; i < 2; i++) waitpid(kids[i], NULL, 0);
    double dt = monotonic_s() - t0;
    getrusage(RUSAGE_CHILDREN, &r1);
    *cpu_s = (double)(r1.ru_utime.tv_sec - r0.ru_utime.tv_sec + r1.ru_stime.tv_sec - r0.ru_stime.tv_sec) +
             (double)(r1.ru_utime.tv_usec - r0.ru_utime.tv_usec + r1.ru_stime.tv_usec - r0.ru_stime.tv_usec) / 1e6;
    fabric_detach(f);
    close(fd);
    return (double)messages / dt;
}

int main(int argc, char **argv)
{
    const char *bindir = "build", *before = NULL, *datfile = NULL, *usbmd = NULL, *usb_before = NULL, *placemd = NULL;
    int want[BENCH_NSECTIONS] = {0}, any = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--bin") && i + 1 < argc) {
            bindir = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "--before") && i + 1 < argc) {
            before = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "--render-dat") && i + 1 < argc) {
            datfile = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "--usb-md") && i + 1 < argc) {
            usbmd = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "--placement-md") && i + 1 < argc) {
            placemd = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "--usb-before") && i + 1 < argc) {
            usb_before = argv[++i];
            continue;
        }
        if (!strcmp(argv[i], "--link-measure") && i + 1 < argc) /* the usb section's measuring child */
            return bench_link_measure(argv[i + 1]);
        if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) {
            printf("usage: %s [--bin DIR] [--before DIR] [--render-dat FILE] [--usb-md FILE] [--usb-before DIR]\n"
                   "       [--placement-md FILE] [SECTION...]\n"
                   "sections: fabric hostlink datapath hier trace render usb placement (default: all)\n"
                   "--before DIR: the render section also times DIR/tm3 (an older build) side by side\n"
                   "--render-dat FILE: the render section writes its real-time factors there\n"
                   "--usb-md FILE: the usb section writes its table there (docs/results/tables.md includes it)\n"
                   "--placement-md FILE: the placement section writes its tables there\n"
                   "--usb-before DIR: the usb section also measures the USB link of DIR's tm3-usbdev and\n"
                   "                  tm3-bench (an older build) against the same board, side by side\n",
                   argv[0]);
            return 0;
        }
        size_t k = 0;
        while (k < BENCH_NSECTIONS && strcmp(argv[i], bench_sections[k])) k++;
        if (k == BENCH_NSECTIONS) {
            fprintf(stderr, "tm3-bench: unknown argument '%s' (sections: fabric hostlink datapath hier trace render usb placement)\n",
                    argv[i]);
            return 2;
        }
        want[k] = any = 1;
    }
    if (!any)
        for (size_t k = 0; k < BENCH_NSECTIONS; k++) want[k] = 1;
    int rc = 0;
    if (want[0]) {
        printf("## fabric: one message hand-off between two chip processes (tm3-bench)\n\n");
        printf("| waiting | messages | hand-offs/s | us/hand-off | CPU-s |\n|---|---:|---:|---:|---:|\n");
        static const struct { uint32_t spin, yield; } pol[] = {{0, 0}, {200, 0}, {2000, 0}, {10, 1}, {50, 1}, {400, 1}};
        for (unsigned k = 0; k < sizeof pol / sizeof pol[0]; k++) {
            uint64_t n = 100000;
            double cpu = 0, r = handoff_rate(pol[k].spin, pol[k].yield, n, &cpu);
            char what[64];
            if (!pol[k].spin) snprintf(what, sizeof what, "futex at once");
            else snprintf(what, sizeof what, "%u %s, then futex", pol[k].spin, pol[k].yield ? "yields" : "pause polls");
            printf("| %s | %llu | %.0f | %.2f | %.2f |\n", what, (unsigned long long)n, r, 1e6 / r, cpu);
        }
        printf("\n");
        rc |= bench_render_policies(stdout, bindir);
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
    if (want[5]) {
        printf("\n");
        rc |= bench_render(stdout, bindir, before, datfile);
    }
    if (want[6]) {
        char self[512];
        ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
        self[n > 0 ? n : 0] = 0;
        printf("\n");
        rc |= bench_usb(stdout, bindir, self, usbmd, usb_before);
    }
    if (want[7]) {
        printf("\n");
        rc |= bench_placement(stdout, bindir, placemd);
    }
    return rc ? 1 : 0;
}
