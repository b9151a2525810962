/*
 * tm3emu_main.c - the board program.  `tm3emu --socket PATH` serves hosts on a UNIX
 * socket until SIGINT/SIGTERM; `tm3emu --fd N` serves one already connected host
 * (the embedded board the tm3 tool starts).  `tm3emu --chips LIST` is how the
 * board starts its own chip processes (fabric fd 3, then each chip's control
 * socket and SRAM); it is not for people.
 */
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "board.h"
#include "chip.h"
#include "roles.h"
#include "tm3_placement.h"

static void usage(FILE *f)
{
    fprintf(f,
            "usage: tm3emu --socket PATH [options]\n"
            "       tm3emu --fd N [options]\n"
            "Emulates a Transmogrifier-3a board with four FPGA chip processes, each with\n"
            "2 MiB of SRAM, serving the tm3 host link protocol v1 (docs/protocol.md).\n"
            "  --socket PATH     listen on a UNIX socket (created mode 0600, removed on exit;\n"
            "                    a stale socket nobody serves is replaced)\n"
            "  --fd N            serve the connected socket N; exit when it closes\n"
            "  --link-latency C  inter-chip link latency in cycles (default %u, 1..1024)\n"
            "  --link-width B    inter-chip link width in bits (default %u, 1..1024)\n"
            "  --placement P     which chips share a process: per-chip (default: each FPGA its\n"
            "                    own process, the board's shape), one (all four in one process:\n"
            "                    fastest on few cores), or a process number per chip, e.g.\n"
            "                    0,1,1,0.  Same cycles and images under every placement\n"
            "  --sync-wait W     how a chip process with nothing to do waits: auto (default:\n"
            "                    spin when every chip process has a core of its own, else yield\n"
            "                    the core), spin, or yield; then it sleeps in the kernel\n"
            "  --idle-timeout S  drop a host that sends nothing for S seconds while no run or\n"
            "                    DMA works for it (default %d with --socket, none with --fd;\n"
            "                    0: never; decimals allowed)\n"
            "  --frame-timeout S drop a host that leaves a frame unfinished for S seconds\n"
            "                    (default %d with --socket, none with --fd; 0: never)\n"
            "                    A dropped host is told why (status E_TIMEOUT) first.\n"
            "  -v, --verbose     log connections, runs and chip events to stderr\n"
            "  -h, --help        this text\n"
            "SIGINT or SIGTERM stops the board: chips reaped, socket removed.\n"
            "Exit status: 0 stopped cleanly, 1 the board failed, 2 usage error (a bad\n"
            "option or value, including an --fd N that is not an open socket).\n",
            LINK_DEFAULT_LATENCY, LINK_DEFAULT_WIDTH, BOARD_IDLE_TIMEOUT_MS / 1000, BOARD_FRAME_TIMEOUT_MS / 1000);
}

/* Parse seconds (decimals allowed) in [0, 86400] into milliseconds, or exit 2. */
static int parse_seconds(const char *opt, const char *s)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || *end || !(v >= 0 && v <= 86400)) {
        fprintf(stderr, "tm3emu: %s wants seconds from 0 to 86400 (decimals allowed), not '%s'\n", opt, s);
        exit(2);
    }
    int ms = (int)(v * 1000 + 0.5);
    if (v > 0 && ms == 0) ms = 1;
    return ms;
}

/* Parse a decimal in [lo, hi] or exit 2 with a message naming the option. */
static long parse_num(const char *opt, const char *s, long lo, long hi)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi) {
        fprintf(stderr, "tm3emu: %s wants a number from %ld to %ld, not '%s'\n", opt, lo, hi, s);
        exit(2);
    }
    return v;
}

int main(int argc, char **argv)
{
    struct board_options opt = {.socket_path = NULL, .fd = -1, .link_latency = LINK_DEFAULT_LATENCY,
                                .link_width = LINK_DEFAULT_WIDTH, .idle_timeout_ms = -1, .frame_timeout_ms = -1,
                                .sync_wait = SYNC_WAIT_AUTO};
    int have_fd = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int more = i + 1 < argc;
        if (!strcmp(a, "--chips") && more) {
            uint32_t chips = 0;
            int ctl[TM3_NUM_CHIPS], sram[TM3_NUM_CHIPS], fd = 4;
            for (const char *p = argv[++i]; *p; p++) {
                if (*p == ',') continue;
                if (*p < '0' || *p >= '0' + (int)TM3_NUM_CHIPS || (chips >> (*p - '0') & 1)) {
                    fprintf(stderr, "tm3emu: --chips wants distinct chip numbers 0..%u, not '%s'\n",
                            TM3_NUM_CHIPS - 1, argv[i]);
                    return 2;
                }
                chips |= 1u << (*p - '0');
            }
            if (!chips) {
                fprintf(stderr, "tm3emu: --chips wants at least one chip number 0..%u, not '%s'\n", TM3_NUM_CHIPS - 1,
                        argv[i]);
                return 2;
            }
            for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
                if (chips >> k & 1) {
                    ctl[k] = fd++;
                    sram[k] = fd++;
                } else {
                    ctl[k] = sram[k] = -1;
                }
            signal(SIGINT, SIG_IGN); /* Ctrl-C stops the board, which stops its chips */
            return chip_host_main(chips, ctl, sram, 3, chip_role_find);
        } else if (!strcmp(a, "--placement") && more) {
            char err[256];
            if (tm3_placement_parse(argv[++i], opt.placement, err, sizeof err) != 0) {
                fprintf(stderr, "tm3emu: --placement %s\n", err);
                return 2;
            }
            opt.placement_set = 1;
        } else if (!strcmp(a, "--sync-wait") && more) {
            const char *w = argv[++i];
            if (!strcmp(w, "auto")) opt.sync_wait = SYNC_WAIT_AUTO;
            else if (!strcmp(w, "spin")) opt.sync_wait = SYNC_WAIT_SPIN;
            else if (!strcmp(w, "yield")) opt.sync_wait = SYNC_WAIT_YIELD;
            else {
                fprintf(stderr, "tm3emu: --sync-wait wants auto, spin or yield, not '%s'\n", w);
                return 2;
            }
        } else if (!strcmp(a, "--socket") && more) {
            opt.socket_path = argv[++i];
        } else if (!strcmp(a, "--fd") && more) {
            opt.fd = (int)parse_num(a, argv[++i], 0, INT_MAX);
            have_fd = 1;
        } else if (!strcmp(a, "--link-latency") && more) {
            opt.link_latency = (uint32_t)parse_num(a, argv[++i], 1, 1024);
        } else if (!strcmp(a, "--link-width") && more) {
            opt.link_width = (uint32_t)parse_num(a, argv[++i], 1, 1024);
        } else if (!strcmp(a, "--idle-timeout") && more) {
            opt.idle_timeout_ms = parse_seconds(a, argv[++i]);
        } else if (!strcmp(a, "--frame-timeout") && more) {
            opt.frame_timeout_ms = parse_seconds(a, argv[++i]);
        } else if (!strcmp(a, "-v") || !strcmp(a, "--verbose")) {
            opt.verbose = 1;
        } else if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        } else {
            fprintf(stderr, "tm3emu: %s '%s'\n", more || a[0] != '-' ? "unknown argument" : "missing value for", a);
            usage(stderr);
            return 2;
        }
    }
    if (!!opt.socket_path == have_fd) {
        fprintf(stderr, "tm3emu: give exactly one of --socket PATH or --fd N\n");
        usage(stderr);
        return 2;
    }
    /* Timeouts guard a board that several hosts share; --fd serves one host only. */
    if (opt.idle_timeout_ms < 0) opt.idle_timeout_ms = have_fd ? 0 : BOARD_IDLE_TIMEOUT_MS;
    if (opt.frame_timeout_ms < 0) opt.frame_timeout_ms = have_fd ? 0 : BOARD_FRAME_TIMEOUT_MS;
    if (have_fd) {
        /* A closed fd would otherwise read as a host that left at once: exit 0, silent. */
        struct stat st;
        if (fcntl(opt.fd, F_GETFD) < 0 || fstat(opt.fd, &st) < 0) {
            fprintf(stderr, "tm3emu: --fd %d: not an open file descriptor (%s)\n", opt.fd, strerror(errno));
            return 2;
        }
        if (!S_ISSOCK(st.st_mode)) {
            fprintf(stderr, "tm3emu: --fd %d: not a socket (--fd wants a connected UNIX stream socket)\n", opt.fd);
            return 2;
        }
    }
    struct board *b = calloc(1, sizeof *b);
    if (!b) {
        fprintf(stderr, "tm3emu: out of memory\n");
        return 1;
    }
    char err[512];
    if (board_init(b, &opt, err, sizeof err) != 0) {
        fprintf(stderr, "tm3emu: %s\n", err);
        free(b);
        return 1;
    }
    int rc = board_serve(b);
    board_shutdown(b);
    free(b);
    return rc;
}
