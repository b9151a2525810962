/*
 * dma_roundtrip.c - the smallest host program of libtm3: open a board, write the
 * SCRATCH register and read it back, DMA a buffer into a chip's SRAM and read it
 * back, and write the bytes read back to a file.  It uses only the installed
 * library (tm3.h, the driver of tm3drv.h), and builds outside the tree with
 *
 *     cc dma_roundtrip.c $(pkg-config --cflags --libs tm3) -o dma-roundtrip
 *
 * Usage: dma-roundtrip [--board SOCKET] OUT.bin [VALUE]
 * Without --board it starts an embedded board (the tm3emu of the installed library,
 * or $TM3EMU).  VALUE (default 0x5eed1234) goes into SCRATCH; the buffer is 65536
 * bytes, byte i = (i * 131 + VALUE) mod 256, to chip 1 at SRAM address 0x1000.
 * Exit 0 when both came back unchanged, 1 if not or on a board error, 2 on usage.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tm3.h"

#define BYTES 65536u
#define CHIP 1u
#define ADDR 0x1000u

int main(int argc, char **argv)
{
    const char *board = NULL;
    int a = 1;
    if (argc > 2 && !strcmp(argv[1], "--board")) board = argv[2], a = 3;
    if (argc - a < 1 || argc - a > 2) {
        fprintf(stderr, "usage: %s [--board SOCKET] OUT.bin [VALUE]\n", argv[0]);
        return 2;
    }
    const char *out = argv[a];
    uint32_t value = argc - a == 2 ? (uint32_t)strtoul(argv[a + 1], NULL, 0) : 0x5eed1234u;
    char err[512];
    tm3drv *d = board ? tm3drv_open(board, 0, err, sizeof err) : tm3drv_open_embedded(NULL, 0, err, sizeof err);
    if (!d) {
        fprintf(stderr, "%s: %s\n", argv[0], err);
        return 1;
    }
    printf("libtm3 %s (compiled against %s), board protocol %u.%u, %u chips\n", tm3_version(), TM3_VERSION_STRING,
           tm3drv_board_version(d) >> 16, tm3drv_board_version(d) & 0xffff, tm3drv_num_chips(d));
    int rc = 1;
    uint8_t *buf = malloc(BYTES), *back = calloc(1, BYTES);
    uint32_t scratch = 0;
    if (!buf || !back) goto out;
    if (tm3drv_write32(d, TM3_REG_SCRATCH, value) || tm3drv_read32(d, TM3_REG_SCRATCH, &scratch)) goto board;
    printf("SCRATCH: wrote 0x%08x, read 0x%08x\n", value, scratch);
    for (uint32_t i = 0; i < BYTES; i++) buf[i] = (uint8_t)(i * 131u + value);
    if (tm3drv_dma_write(d, CHIP, ADDR, buf, BYTES) || tm3drv_dma_read(d, CHIP, ADDR, back, BYTES)) goto board;
    int same = !memcmp(buf, back, BYTES);
    printf("DMA: %u bytes to chip %u at 0x%x and back: %s\n", BYTES, CHIP, ADDR, same ? "same" : "DIFFERENT");
    FILE *f = fopen(out, "wb");
    int written = f && fwrite(back, 1, BYTES, f) == BYTES;
    if (f && fclose(f) != 0) written = 0;
    if (!written) {
        perror(out);
        goto out;
    }
    rc = same && scratch == value ? 0 : 1;
    goto out;
board:
    fprintf(stderr, "%s: %s\n", argv[0], tm3drv_errmsg(d));
out:
    free(buf);
    free(back);
    if (tm3drv_close(d) != 0 && rc == 0) rc = 1;
    return rc;
}
