/*
 * bench_hostdrv.c - host driver benchmark, called by tests/bench.c:
 * bench_hostdrv(out, bindir) starts one embedded board and measures, side by side
 * in that run, DMA throughput host -> SRAM and SRAM -> host (2 MiB transfers,
 * through the copying API and zero-copy from the window) and the register
 * round-trip latency (10,000 SCRATCH reads: mean, p50, p99).  Wall-clock times;
 * MB/s means 10^6 bytes per second.  Returns 0, or 1 on a board error.
 */
#include "tm3drv.h"
#include "standalone_util.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

int bench_hostdrv(FILE *out, const char *bindir);

#define BENCH_DMA_BYTES TM3_SRAM_BYTES /* one whole SRAM per transfer */
#define BENCH_DMA_MIN_S 0.3            /* each DMA row runs at least this long */
#define BENCH_DMA_MIN_REPS 8
#define BENCH_REG_READS 10000

enum dma_kind { DMA_WRITE, DMA_READ, DMA_TO_SRAM, DMA_FROM_SRAM };

/* Repeat one kind of 2 MiB transfer (rotating over the chips) for at least
 * BENCH_DMA_MIN_S; prints a row, returns 0 or the driver error. */
static int bench_dma(FILE *out, tm3drv *d, enum dma_kind kind, uint8_t *host, const char *label)
{
    double t0 = monotonic_s(), dt;
    int reps = 0, rc = 0;
    do {
        uint32_t chip = (uint32_t)reps % tm3drv_num_chips(d);
        switch (kind) {
        case DMA_WRITE: rc = tm3drv_dma_write(d, chip, 0, host, BENCH_DMA_BYTES); break;
        case DMA_READ: rc = tm3drv_dma_read(d, chip, 0, host, BENCH_DMA_BYTES); break;
        case DMA_TO_SRAM: rc = tm3drv_dma_to_sram(d, chip, 0, 0, BENCH_DMA_BYTES); break;
        case DMA_FROM_SRAM: rc = tm3drv_dma_from_sram(d, chip, 0, 0, BENCH_DMA_BYTES); break;
        }
        if (rc) return rc;
        reps++;
        dt = monotonic_s() - t0;
    } while (dt < BENCH_DMA_MIN_S || reps < BENCH_DMA_MIN_REPS);
    double mbs = (double)BENCH_DMA_BYTES * reps / dt / 1e6;
    fprintf(out, "  %-36s %4d x 2 MiB  %9.1f MB/s  %8.1f us/transfer\n", label, reps, mbs, dt * 1e6 / reps);
    return 0;
}

int bench_hostdrv(FILE *out, const char *bindir)
{
    char err[512];
    tm3drv *d = tm3drv_open_embedded(bindir, 0, err, sizeof err);
    if (!d) {
        fprintf(out, "bench_hostdrv: %s\n", err);
        return 1;
    }
    uint8_t *host = malloc(BENCH_DMA_BYTES);
    double *lat = malloc(sizeof(double) * BENCH_REG_READS);
    int rc = host && lat ? 0 : TM3DRV_E_IO;
    void *win = NULL;
    size_t wn = 0;
    if (!rc) rc = tm3drv_set_window_size(d, BENCH_DMA_BYTES);
    if (!rc) rc = tm3drv_window(d, &win, &wn);
    if (!rc) {
        for (size_t i = 0; i < BENCH_DMA_BYTES; i++) host[i] = (uint8_t)(i * 2654435761u >> 13);
        memcpy(win, host, BENCH_DMA_BYTES);
        fprintf(out, "host driver (embedded board, window %zu KiB, one transfer per 2 MiB)\n", wn / 1024);
        fprintf(out, "  %-36s %-11s  %14s  %19s\n", "what", "count", "throughput", "time");
        rc = bench_dma(out, d, DMA_WRITE, host, "DMA host -> SRAM (tm3drv_dma_write)");
    }
    if (!rc) rc = bench_dma(out, d, DMA_READ, host, "DMA SRAM -> host (tm3drv_dma_read)");
    if (!rc) rc = bench_dma(out, d, DMA_TO_SRAM, host, "DMA window -> SRAM (zero-copy)");
    if (!rc) rc = bench_dma(out, d, DMA_FROM_SRAM, host, "DMA SRAM -> window (zero-copy)");
    if (!rc) {
        uint32_t v;
        double sum = 0;
        for (int i = 0; i < BENCH_REG_READS && !rc; i++) {
            double t = monotonic_s();
            rc = tm3drv_read32(d, TM3_REG_SCRATCH, &v);
            lat[i] = (monotonic_s() - t) * 1e6;
            sum += lat[i];
        }
        if (!rc) {
            qsort(lat, BENCH_REG_READS, sizeof lat[0], cmp_double);
            fprintf(out, "  %-36s %-11d  mean %6.2f us  p50 %6.2f us  p99 %6.2f us  max %7.1f us\n",
                    "REG_READ SCRATCH round trip", BENCH_REG_READS, sum / BENCH_REG_READS,
                    lat[BENCH_REG_READS / 2], lat[BENCH_REG_READS * 99 / 100], lat[BENCH_REG_READS - 1]);
        }
    }
    if (rc) fprintf(out, "bench_hostdrv: %s\n", host && lat ? tm3drv_errmsg(d) : "out of memory");
    free(host);
    free(lat);
    tm3drv_close(d);
    return rc ? 1 : 0;
}
