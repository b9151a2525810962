/*
 * bench_usb.c - `make bench` section "usb": the same standing board reached over
 * its UNIX socket and over the USB binding (tm3-usbdev under umockdev, libusb),
 * measured side by side in one run: register round trip (SCRATCH reads) and DMA
 * throughput host -> SRAM and SRAM -> host at 32 KiB, 256 KiB and 1 MiB transfers
 * (the window sized to the transfer).  Each link is measured by this binary run
 * again as `tm3-bench --link-measure SPEC` (under tm3-usbdev for USB), so both
 * run the same code in a process of their own.  With --usb-before DIR the USB link
 * of an older build (DIR's tm3-usbdev and tm3-bench) is measured too, against the
 * same board.  The links are measured LINK_RUNS times, taking turns, and every
 * figure is the median of its runs (each run's figures are medians of its own
 * repetitions): wall-clock time, since a round trip's latency is what is
 * measured, on a noisy shared machine.  MB/s means 10^6 bytes per second.
 */
#include "tm3drv.h"
#include "tm3drv_transport.h"
#include "standalone_util.h"

#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

int bench_usb(FILE *out, const char *bindir, const char *self, const char *mdfile, const char *before);
int bench_link_measure(const char *spec);

#define REG_READS 2000
#define DMA_REPS 24
#define LINK_RUNS 5 /* runs of each link, taking turns */
static const size_t dma_sizes[] = {32u << 10, 256u << 10, 1u << 20};
#define NSIZES (sizeof dma_sizes / sizeof dma_sizes[0])
#define NFIG (3 + 4 * NSIZES) /* rt p50, p99, mean; DMA write/read MB/s per size; raw window bytes out/in */

/* Median of n samples (sorts them). */
static double median(double *v, int n)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    return n % 2 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
}

int bench_link_measure(const char *spec)
{
    char err[256];
    tm3drv *d = tm3drv_open(spec, 10000, err, sizeof err);
    if (!d) {
        fprintf(stderr, "tm3-bench: %s: %s\n", spec, err);
        return 1;
    }
    static double t[REG_READS];
    double fig[NFIG], sum = 0;
    uint32_t v;
    for (int i = 0; i < REG_READS; i++) {
        double t0 = monotonic_s();
        if (tm3drv_read32(d, TM3_REG_SCRATCH, &v)) goto fail;
        t[i] = (monotonic_s() - t0) * 1e6;
        sum += t[i];
    }
    fig[2] = sum / REG_READS;
    fig[0] = median(t, REG_READS);
    fig[1] = t[REG_READS * 99 / 100];
    uint8_t *buf = malloc(1u << 20);
    if (!buf) goto fail;
    memset(buf, 0x5a, 1u << 20);
    for (unsigned s = 0; s < NSIZES; s++) {
        if (tm3drv_set_window_size(d, dma_sizes[s])) goto fail_buf;
        for (int dir = 0; dir < 2; dir++) {
            double dt[DMA_REPS];
            for (int r = 0; r < DMA_REPS; r++) {
                double t0 = monotonic_s();
                int rc = dir ? tm3drv_dma_read(d, (uint32_t)r % 4, 0, buf, dma_sizes[s])
                             : tm3drv_dma_write(d, (uint32_t)r % 4, 0, buf, dma_sizes[s]);
                if (rc) goto fail_buf;
                dt[r] = monotonic_s() - t0;
            }
            fig[3 + 2 * s + (unsigned)dir] = (double)dma_sizes[s] / median(dt, DMA_REPS) / 1e6;
        }
    }
    tm3drv_close(d);
    d = NULL;
    /* The window bytes alone (USB: WINDOW_SEEK and one bulk transfer; the socket
     * moves none, its window is shared memory): a second connection of our own. */
    for (unsigned k = 3 + 2 * NSIZES; k < NFIG; k++) fig[k] = 0;
    if (tm3drv_spec_is_usb(spec)) {
        const struct tm3drv_transport *tp;
        char label[96];
        void *u = tm3drv_usb_open(spec, &tp, label, sizeof label, err, sizeof err);
        if (!u) {
            fprintf(stderr, "tm3-bench: %s: %s\n", spec, err);
            free(buf);
            return 1;
        }
        /* A window on the device: map it through the frame endpoints. */
        uint8_t f[32];
        struct tm3_msg_hdr h = {.size = 32, .id = 1, .command = TM3_CMD_VERSION};
        uint8_t vr[16] = {0};
        tm3_put_le16(vr, TM3_PROTO_MAJOR);
        tm3_put_le32(vr + 4, TM3_MSG_MAX_BYTES);
        tm3_hdr_encode(f, &h);
        memcpy(f + 16, vr, 16);
        uint8_t r[TM3_MSG_MAX_BYTES];
        int bad = tp->send(u, f, 32, -1, (int64_t)(monotonic_s() * 1e3) + 5000, err, sizeof err) ||
                  tp->recv(u, r, sizeof r, (int64_t)(monotonic_s() * 1e3) + 5000, err, sizeof err) <= 0;
        h = (struct tm3_msg_hdr){.size = 32, .id = 2, .command = TM3_CMD_WINDOW_MAP};
        tm3_hdr_encode(f, &h);
        tm3_put_le32(f + 16, 0);
        tm3_put_le32(f + 20, TM3_WIN_READ | TM3_WIN_WRITE);
        tm3_put_le64(f + 24, 1u << 20);
        bad = bad || tp->send(u, f, 32, -1, (int64_t)(monotonic_s() * 1e3) + 5000, err, sizeof err) ||
              tp->recv(u, r, sizeof r, (int64_t)(monotonic_s() * 1e3) + 5000, err, sizeof err) <= 0 || tm3_get_le32(r + 12);
        for (unsigned s = 0; !bad && s < NSIZES; s++)
            for (int dir = 0; !bad && dir < 2; dir++) {
                double dt[DMA_REPS];
                for (int k = 0; !bad && k < DMA_REPS; k++) {
                    double t0 = monotonic_s();
                    bad = tp->window_move(u, buf, 0, dma_sizes[s], !dir, (int64_t)(monotonic_s() * 1e3) + 5000, err,
                                          sizeof err) != 0;
                    dt[k] = monotonic_s() - t0;
                }
                if (!bad) fig[3 + 2 * NSIZES + 2 * s + (unsigned)dir] = (double)dma_sizes[s] / median(dt, DMA_REPS) / 1e6;
            }
        tp->close(u);
        if (bad) {
            fprintf(stderr, "tm3-bench: %s: raw window bytes: %s\n", spec, err);
            free(buf);
            return 1;
        }
    }
    free(buf);
    for (unsigned k = 0; k < NFIG; k++) printf("%s%.3f", k ? " " : "", fig[k]);
    printf("\n");
    return 0;
fail_buf:
    free(buf);
fail:
    fprintf(stderr, "tm3-bench: %s: %s\n", spec, tm3drv_errmsg(d));
    tm3drv_close(d);
    return 1;
}

/* Run cmd, read one line of NFIG figures from its stdout into fig. */
static int measure(const char *cmd, double fig[NFIG])
{
    FILE *p = popen(cmd, "r");
    if (!p) return -1;
    int n = 0;
    for (unsigned k = 0; k < NFIG; k++) n += fscanf(p, "%lf", &fig[k]) == 1;
    int st = pclose(p);
    return n == (int)NFIG && WIFEXITED(st) && WEXITSTATUS(st) == 0 ? 0 : -1;
}

/* One figure's cells after the socket's: USB, and the older build's USB (fb) when
 * measured; ratio: USB / socket (1) or nothing (0). */
static void cells(FILE *out, const double *fs, const double *fu, const double *fb, unsigned k, int ratio)
{
    fprintf(out, " %.1f |", fu[k]);
    if (fb) fprintf(out, " %.1f |", fb[k]);
    if (ratio) fprintf(out, " %.2fx |", fu[k] / fs[k]);
    else fprintf(out, " |");
    if (fb) fprintf(out, " %.2fx |", fu[k] / fb[k]);
    fprintf(out, "\n");
}

/* The side-by-side table of socket figures fs, USB figures fu and, if measured,
 * the older build's USB figures fb (label: its directory). */
static void table(FILE *out, const double *fs, const double *fu, const double *fb, const char *label,
                  const double load[2])
{
    if (fb)
        fprintf(out, "| figure | socket | USB | USB before (%s) | USB / socket | USB / before |\n"
                "|---|---:|---:|---:|---:|---:|\n", label);
    else
        fprintf(out, "| figure | socket | USB | USB / socket |\n|---|---:|---:|---:|\n");
    static const char *const rt[3] = {"register round trip p50 (us)", "register round trip p99 (us)",
                                      "register round trip mean (us)"};
    for (unsigned k = 0; k < 3; k++) {
        fprintf(out, "| %s | %.1f |", rt[k], fs[k]);
        cells(out, fs, fu, fb, k, 1);
    }
    for (unsigned s = 0; s < NSIZES; s++)
        for (int dir = 0; dir < 2; dir++) {
            unsigned k = 3 + 2 * s + (unsigned)dir;
            fprintf(out, "| DMA %s %zu KiB, median (MB/s) | %.1f |", dir ? "SRAM -> host" : "host -> SRAM",
                    dma_sizes[s] >> 10, fs[k]);
            cells(out, fs, fu, fb, k, 1);
        }
    for (unsigned s = 0; s < NSIZES; s++)
        for (int dir = 0; dir < 2; dir++) {
            fprintf(out, "| window bytes alone %s %zu KiB, median (MB/s) | shared memory |",
                    dir ? "device -> host" : "host -> device", dma_sizes[s] >> 10);
            cells(out, fs, fu, fb, 3 + 2 * NSIZES + 2 * s + (unsigned)dir, 0);
        }
    fprintf(out, "\n(%d SCRATCH reads; %d transfers per DMA row, each through tm3drv_dma_write/read with the window "
            "the transfer's size; window bytes alone: WINDOW_SEEK and one bulk transfer on a second connection, "
            "no DMA registers; every figure the median of %d runs per link, the links taking turns; wall-clock "
            "time; 1-minute load average %.1f before, %.1f after)\n", REG_READS, DMA_REPS, LINK_RUNS, load[0], load[1]);
}

/* The 1-minute load average (/proc/loadavg), or -1. */
static double loadavg(void)
{
    FILE *f = fopen("/proc/loadavg", "r");
    double l = -1;
    if (f && fscanf(f, "%lf", &l) != 1) l = -1;
    if (f) fclose(f);
    return l;
}

/* fig[k] = the median over runs r of runs[r][k]. */
static void median_runs(double runs[LINK_RUNS][NFIG], double *fig)
{
    for (unsigned k = 0; k < NFIG; k++) {
        double v[LINK_RUNS];
        for (int r = 0; r < LINK_RUNS; r++) v[r] = runs[r][k];
        fig[k] = median(v, LINK_RUNS);
    }
}

int bench_usb(FILE *out, const char *bindir, const char *self, const char *mdfile, const char *before)
{
    extern char **environ;
    char dir[] = "/tmp/tm3-bench-usb.XXXXXX";
    if (!mkdtemp(dir)) return 1;
    char sock[96], exe[512], cmd[2048];
    snprintf(sock, sizeof sock, "%s/board.sock", dir);
    snprintf(exe, sizeof exe, "%s/tm3emu", bindir);
    char *const argv[] = {exe, "--socket", sock, NULL};
    pid_t pid;
    if (posix_spawn(&pid, exe, NULL, NULL, argv, environ) != 0) return 1;
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    memcpy(a.sun_path, sock, strlen(sock) + 1);
    for (int i = 0; i < 500; i++) {
        int fd = socket(AF_UNIX, SOCK_STREAM, 0);
        int ok = connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
        close(fd);
        if (ok) break;
        usleep(10000);
    }
    static double rs[LINK_RUNS][NFIG], ru[LINK_RUNS][NFIG], rb[LINK_RUNS][NFIG];
    double fs[NFIG], fu[NFIG], fb[NFIG];
    int rc = 0;
    double load[2] = {loadavg(), 0};
    for (int r = 0; !rc && r < LINK_RUNS; r++) {
        snprintf(cmd, sizeof cmd, "%s --link-measure %s", self, sock);
        rc = measure(cmd, rs[r]);
        snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s --link-measure usb", bindir, sock, self);
        if (!rc) rc = measure(cmd, ru[r]);
        if (before)
            snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s/tm3-bench --link-measure usb", before, sock,
                     before);
        if (!rc && before && measure(cmd, rb[r]) != 0) {
            fprintf(stderr, "tm3-bench: the USB link of %s could not be measured\n", before);
            rc = -1;
        }
    }
    load[1] = loadavg();
    median_runs(rs, fs);
    median_runs(ru, fu);
    if (before) median_runs(rb, fb);
    kill(pid, SIGTERM);
    waitpid(pid, NULL, 0);
    rmdir(dir);
    if (rc) {
        fprintf(out, "usb: measuring failed\n");
        return 1;
    }
    fprintf(out, "## usb: one board over its socket and over USB (tm3-usbdev, umockdev + libusb)\n\n");
    table(out, fs, fu, before ? fb : NULL, before, load);
    FILE *md = mdfile ? fopen(mdfile, "w") : NULL;
    if (mdfile && !md) {
        fprintf(stderr, "tm3-bench: cannot write %s\n", mdfile);
        return 1;
    }
    if (md) {
        table(md, fs, fu, before ? fb : NULL, before, load);
        fclose(md);
    }
    return 0;
}
