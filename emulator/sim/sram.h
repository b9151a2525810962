/*
 * sram.h - the 2 MiB external SRAM of one TM3a FPGA (paper §3), as a memfd that
 * the board (DMA engine) and the chip process both map shared.  A memfd has no
 * name in the file system, so no exit path can leave a shared-memory object behind.
 */
#ifndef TM3_SRAM_H
#define TM3_SRAM_H

#include <stddef.h>
#include <stdint.h>

struct sram {
    int fd;          /* memfd, TM3_SRAM_BYTES long */
    uint8_t *base;   /* shared mapping */
    size_t bytes;
};

/* Create a zeroed SRAM of `bytes`; returns 0 or -errno. */
int sram_create(struct sram *s, size_t bytes, const char *name);
/* Map an SRAM from an inherited fd; returns 0 or -errno. */
int sram_attach(struct sram *s, int fd, size_t bytes);
/* Unmap and close. */
void sram_destroy(struct sram *s);

/* True iff [addr, addr+len) lies inside the SRAM (no wrap). */
static inline int sram_range_ok(const struct sram *s, uint64_t addr, uint64_t len)
{
    return addr <= s->bytes && len <= s->bytes - addr;
}

#endif
