/*
 * tm3_main.c - the `tm3` command-line tool, a thin layer over the libraries (cli.h):
 * `tm3 [--board SOCKET] [--timeout SEC] COMMAND ...`.  Without --board it starts
 * an embedded board for the length of the command.  Commands: info (board and
 * chip status, text or JSON), selftest (linktest ring over all chips, verified
 * bit-exact), compile (hostdrv/cli/cmd_compile.c, the scene compiler; no board),
 * render (hostdrv/cli/cmd_render.c, a scene traced on the board), reset (chips back
 * to blank, dead ones respawned), trace, export-pov and sweep (hostdrv/cli/cmd_sweep.c,
 * a plan of renders, each its own tm3 render on its own board).  Exit status: 0
 * success, 1 board error or failed check, 2 usage error.
 */
#include "cli_scene.h"     /* cli_json_str */
#include "cli.h"
#include "tm3drv.h"
#include "tm3_placement.h"

#include <errno.h>
#include <inttypes.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define EXIT_BOARD 1
#define EXIT_USAGE 2

#define SELFTEST_SRC 0x000000u   /* SRAM byte address of the words each chip sends */
#define SELFTEST_DST 0x100000u   /* SRAM byte address where received words land */
#define SELFTEST_BURST 16u       /* words per link message */
#define SELFTEST_WORDS_DEFAULT 4096u
#define SELFTEST_WORDS_MAX 65536u
#define SELFTEST_SEED 0x746d3373656c6674ull /* "tm3selft" */

static const char usage_text[] =
    "usage: tm3 [--board SOCKET|usb[:VID:PID[:SERIAL]]] [--timeout SEC] COMMAND [ARGS]\n"
    "\n"
    "Drive a TM3a board over the host link protocol v1.  Without --board, tm3 starts\n"
    "an embedded board (tm3emu --fd 3: the tm3emu beside the tm3 binary, or the one\n"
    "named by the environment variable TM3EMU) for the length of the command and\n"
    "shuts it down afterwards.\n"
    "\n"
    "global options (before COMMAND):\n"
    "  --board SOCKET   use the board serving the UNIX socket SOCKET (tm3emu --socket)\n"
    "  --board usb[:VID:PID[:SERIAL]]\n"
    "                   use the USB-attached board (libusb; default 1d50:6140, VID and PID\n"
    "                   in hex; SERIAL picks one of several; docs/protocol.md section 10).\n"
    "                   No such board: \"no TM3a board found\", exit 1.  A socket named\n"
    "                   usb in the current directory is ./usb\n"
    "  --timeout SEC    limit for every reply and every wait, in seconds (default 10)\n"
    "  -h, --help       show this help and exit\n"
    "\n"
    "commands:\n"
    "  info [--json]    board identity (ID register as text), protocol version, clock,\n"
    "                   cycle counter, inter-chip link latency in cycles, and per\n"
    "                   chip: index, role, state, pid, SRAM bytes.  If a chip is\n"
    "                   dead, prints all that, names the chip on stderr and exits 1.\n"
    "  selftest [--words N] [--repeat R]\n"
    "                   programs every chip with the linktest role in a ring\n"
    "                   0->1->2->3->0, DMAs N fixed-seed random 64-bit words (default\n"
    "                   4096, 1..65536) into each chip's SRAM at 0x0, runs, reads each\n"
    "                   chip's received words back from 0x100000 and checks them\n"
    "                   bit-exact; prints the run's cycles and PASS or FAIL; exits 0\n"
    "                   on PASS, 1 on FAIL.  --repeat R does all that R times\n"
    "                   (default 1).  Progress goes to stderr after the first second.\n"
    "  compile FILE [--json] [--fill F] [--rounding crack-free|per-triangle] [-o IMAGE]\n"
    "                   compiles a triangle mesh into the intersection unit's SRAM\n"
    "                   format and reports its cost; -o writes the SRAM image (see\n"
    "                   tm3 compile --help).  Needs no board: none is started and\n"
    "                   --board is ignored.\n"
    "  stability [--json]\n"
    "                   traces the stability suite (generated meshes for the classic\n"
    "                   failure cases, every method on both compiles) and prints its\n"
    "                   tables of holes, double hits and depth error.  Needs no board.\n"
    "  render SCENE [-W N] [-H N] [-o IMAGE] [--camera EYE:LOOK[:FOV[:UP]]]\n"
    "         [--stats FILE] [--hierarchy on|off] [--traversal paper|exact]\n"
    "         [--controllers 1..6] [--profile prototype|enhanced]\n"
    "         [--fidelity cycle|fast|untimed|auto] [--dir-bits N] [--div-bits N]\n"
    "         [--tile-rows N] [--link-latency N] [--quantum N] [--trace FILE]\n"
    "         [--trace-filter SPEC] [--leaf-target N] [--rounding crack-free|per-triangle]\n"
    "         [--no-reference] [--progress] [--quiet]\n"
    "                   renders a built-in scene (landscape-a, landscape-b, rainstorm,\n"
    "                   sphere, tm3-model) or an OBJ/PLY file on the board: uploads it\n"
    "                   by DMA, programs the four chips, traces the image (default\n"
    "                   256x256) and writes it (.png, .tif, .exr with id/t/u/v); prints\n"
    "                   cycles, tests and the mismatch against the double-precision\n"
    "                   reference; --stats writes them as JSON.  tm3 render --help\n"
    "                   describes every option.\n"
    "  trace summary FILE.pcap [--json]\n"
    "                   per link: messages, bytes, busy cycles, utilisation, longest\n"
    "                   stall of a trace written by tm3 render --trace (no board)\n"
    "  export-pov SCENE -o FILE.pov [-W N] [-H N] [--camera ...] [--silhouette]\n"
    "         [--render PNG]\n"
    "                   writes the scene and camera as a POV-Ray 3.7 scene (no board);\n"
    "                   see tm3 export-pov --help\n"
    "  sweep PLAN.json [-o RESULTS.jsonl] [-j N] [--resume] [--list]\n"
    "                   runs every point of a design-space plan (axes of scenes,\n"
    "                   sizes and any render option), each as its own tm3 render on\n"
    "                   its own embedded board, N at once, one JSON line per run;\n"
    "                   see tm3 sweep --help and docs/sweep.md (tm3-sweep: the same\n"
    "                   across hosts under MPI)\n"
    "  reset [CHIP...|all]\n"
    "                   puts chips back to blank (a dead chip gets a new process, so\n"
    "                   does a hung one an abort could not stop); without CHIP,\n"
    "                   every chip that is dead, stopped in error or hung in a run\n"
    "  help             show this help and exit\n"
    "\n"
    "exit status: 0 success, 1 board error or failed check, 2 usage error\n";

struct opts {
    const char *board; /* socket path, or NULL for an embedded board */
    int timeout_ms;
    int timeout_given; /* --timeout was on the command line */
};

/* Print "tm3: message" on stderr and return code. */
__attribute__((format(printf, 2, 3)))
static int die(int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    cli_vreport(NULL, 0, fmt, ap);
    va_end(ap);
    return code;
}

/* A usage error: the message, a pointer to the help, exit status 2. */
#define usage_error(...) cli_fail(NULL, CLI_EXIT_USAGE, __VA_ARGS__)

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

/* Parse a decimal integer in [lo, hi]; 0 on success. */
static int parse_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out)
{
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (!*s || *s == '-' || *end || errno || v < lo || v > hi) return -1;
    *out = (uint32_t)v;
    return 0;
}

/* Open the board the options name: --board SOCKET or an embedded one. */
static tm3drv *open_board(const struct opts *o)
{
    char err[512];
    tm3drv *d = o->board ? tm3drv_open(o->board, o->timeout_ms, err, sizeof err)
                         : tm3drv_open_embedded(NULL, o->timeout_ms, err, sizeof err);
    if (!d) die(EXIT_BOARD, "%s", err);
    return d;
}

/* Close the board; an embedded board that had to be killed is worth a word. */
static void close_board(tm3drv *d)
{
    if (tm3drv_close(d) != 0) die(EXIT_BOARD, "warning: embedded board did not exit in time and was killed");
}

/* The ID register as text ("TM3a", most significant byte first), or hex. */
static void id_text(uint32_t id, char out[16])
{
    char t[5];
    for (int i = 0; i < 4; i++) {
        unsigned char c = (unsigned char)(id >> (24 - 8 * i));
        if (c < 0x20 || c > 0x7e || c == '"' || c == '\\') {
            snprintf(out, 16, "0x%08" PRIx32, id);
            return;
        }
        t[i] = (char)c;
    }
    t[4] = 0;
    snprintf(out, 16, "%s", t);
}

/* ---- reset ----------------------------------------------------------------------- */

/* `reset [CHIP...|all]`: chips back to blank; a dead chip gets a new process.  With
 * no CHIP, every chip that is dead, in error, or still running: a run this host
 * finds open was left by an earlier one and could not be aborted (a hung chip). */
static int cmd_reset(const struct opts *o, int argc, char **argv)
{
    int want[TM3_NUM_CHIPS] = {0}, any = 0, all = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            fputs(usage_text, stdout);
            return 0;
        }
        if (!strcmp(argv[i], "all")) {
            all = any = 1;
            continue;
        }
        char *end;
        errno = 0;
        unsigned long c = strtoul(argv[i], &end, 10);
        if (!argv[i][0] || *end || errno || c >= TM3_NUM_CHIPS || argv[i][0] == '-' || argv[i][0] == '+')
            return usage_error("reset: '%s' is not a chip (0..%u or all)", argv[i], TM3_NUM_CHIPS - 1);
        want[c] = any = 1;
    }
    tm3drv *d = open_board(o);
    if (!d) return EXIT_BOARD;
    int rc = 0;
    for (uint32_t c = 0; c < tm3drv_num_chips(d) && c < TM3_NUM_CHIPS && !rc; c++) {
        struct tm3_chip_info ci;
        if ((rc = tm3drv_chip_info(d, c, &ci)) != 0) break;
        int broken = ci.state == TM3_CHIP_DEAD || ci.state == TM3_CHIP_ERROR || ci.state == TM3_CHIP_RUNNING;
        if (!(all || want[c] || (!any && broken))) continue;
        if ((rc = tm3drv_reset_chip(d, c)) != 0) break;
        struct tm3_chip_info after;
        if ((rc = tm3drv_chip_info(d, c, &after)) != 0) break;
        printf("chip %u: %s -> %s (pid %u)\n", c, tm3_chip_state_name(ci.state), tm3_chip_state_name(after.state),
               after.pid);
    }
    if (rc) {
        die(EXIT_BOARD, "reset: %s", tm3drv_errmsg(d));
        close_board(d);
        return EXIT_BOARD;
    }
    close_board(d);
    return 0;
}

/* ---- info ---------------------------------------------------------------------- */

/* The placement the chips' pids show, named into out; returns its process count.  A
 * board with other than TM3_NUM_CHIPS chips is named by its pids alone. */
static unsigned board_placement(const struct tm3_chip_info *ci, uint32_t n, char *out, size_t len)
{
    uint32_t pid[TM3_NUM_CHIPS] = {0};
    for (uint32_t c = 0; c < n && c < TM3_NUM_CHIPS; c++) pid[c] = ci[c].pid;
    unsigned proc[TM3_NUM_CHIPS];
    tm3_placement_from_pids(pid, proc);
    tm3_placement_name(proc, out, len);
    return tm3_placement_procs(proc);
}

static int cmd_info(const struct opts *o, int argc, char **argv)
{
    int json = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) { fputs(usage_text, stdout); return 0; }
        else return usage_error("info: unknown argument '%s'", argv[i]);
    }
    tm3drv *d = open_board(o);
    if (!d) return EXIT_BOARD;
    uint32_t id, clock_hz;
    uint64_t cycle;
    int rc = tm3drv_read32(d, TM3_REG_ID, &id);
    if (!rc) rc = tm3drv_read32(d, TM3_REG_CLOCK_HZ, &clock_hz);
    if (!rc) rc = tm3drv_read64(d, TM3_REG_CYCLE, &cycle);
    uint32_t latency = 0; /* inter-chip link latency in cycles; 0: the board has no LINK_LATENCY */
    if (!rc && (tm3drv_features(d) & TM3_FEAT_LINK_LATENCY)) rc = tm3drv_read32(d, TM3_REG_LINK_LATENCY, &latency);
    uint32_t n = tm3drv_num_chips(d);
    struct tm3_chip_info ci[TM3_NUM_CHIPS];
    char said[TM3_NUM_CHIPS][TM3_CHIP_ERROR_TEXT_BYTES]; /* each chip's last error in words */
    for (uint32_t c = 0; !rc && c < n; c++) rc = tm3drv_chip_info(d, c, &ci[c]);
    for (uint32_t c = 0; !rc && c < n; c++) rc = tm3drv_chip_error_text(d, c, said[c], sizeof said[c]);
    if (rc) {
        die(EXIT_BOARD, "info: %s", tm3drv_errmsg(d));
        close_board(d);
        return EXIT_BOARD;
    }
    char idt[16];
    id_text(id, idt);
    uint32_t ver = tm3drv_board_version(d);
    char placement[32]; /* co-located chips report one pid (docs/protocol.md CHIP_INFO) */
    unsigned procs = board_placement(ci, n, placement, sizeof placement);
    if (json) {
        printf("{\"protocol_version\":\"%u.%u\", \"board_id\":\"%s\", \"clock_hz\":%" PRIu32
               ", \"cycle\":%" PRIu64 ", \"link_latency\":", ver >> 16, ver & 0xffff, idt, clock_hz, cycle);
        if (latency) printf("%" PRIu32, latency);
        else fputs("null", stdout);
        printf(", \"placement\":\"%s\", \"chip_processes\":%u, \"chips\":[", placement, procs);
        for (uint32_t c = 0; c < n; c++)
        {
            printf("%s{\"index\":%" PRIu32 ",\"role\":\"%s\",\"state\":\"%s\",\"pid\":%" PRIu32
                   ",\"sram_bytes\":%" PRIu32 ",\"error_text\":", c ? ", " : "", c, tm3_role_name(ci[c].role),
                   tm3_chip_state_name(ci[c].state), ci[c].pid, ci[c].sram_bytes);
            if (said[c][0]) cli_json_str(stdout, said[c]);
            else fputs("null", stdout);
            fputc('}', stdout);
        }
        printf("]}\n");
    } else {
        printf("board     %s (ID 0x%08" PRIx32 ")%s%s\n", idt, id, o->board ? " at " : " (embedded)",
               o->board ? o->board : "");
        printf("protocol  %u.%u\n", ver >> 16, ver & 0xffff);
        printf("clock     %" PRIu32 " Hz\n", clock_hz);
        printf("cycle     %" PRIu64 "\n", cycle);
        if (latency) printf("links     latency %" PRIu32 " cycles\n", latency);
        else printf("links     latency not reported by the board\n");
        printf("placement %s (%u chip process%s)\n", placement, procs, procs == 1 ? "" : "es");
        printf("chip  role       state    pid      sram_bytes\n");
        for (uint32_t c = 0; c < n; c++)
        {
            printf("%-4" PRIu32 "  %-9s  %-7s  %-7" PRIu32 "  %" PRIu32 "\n", c, tm3_role_name(ci[c].role),
                   tm3_chip_state_name(ci[c].state), ci[c].pid, ci[c].sram_bytes);
            if (said[c][0]) printf("      error text: %s\n", said[c]);
        }
    }
    fflush(stdout);
    rc = tm3drv_check_chips(d);
    if (rc) die(EXIT_BOARD, "%s", tm3drv_errmsg(d));
    close_board(d);
    return rc ? EXIT_BOARD : 0;
}

/* ---- selftest -------------------------------------------------------------------- */

/* splitmix64: the fixed-seed generator of the selftest words. */
static uint64_t splitmix64(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

struct selftest {
    tm3drv *d;
    double t0;        /* start time, for progress after the first second */
    uint32_t n;       /* chips */
    uint32_t words;
    uint8_t *buf;     /* words * 8 bytes of scratch */
};

/* Progress on stderr, but only once the selftest has taken more than a second. */
__attribute__((format(printf, 2, 3)))
static void progress(const struct selftest *st, const char *fmt, ...)
{
    double dt = now_s() - st->t0;
    if (dt < 1.0) return;
    va_list ap;
    fprintf(stderr, "selftest: [%.1fs] ", dt);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

/* The word chip c sends as its k-th. */
static void fill_src(uint8_t *buf, uint32_t chip, uint32_t words)
{
    uint64_t s = SELFTEST_SEED ^ ((uint64_t)chip << 56);
    for (uint32_t k = 0; k < words; k++) tm3_put_le64(buf + 8 * (size_t)k, splitmix64(&s));
}

/* The XOR mask the linktest role applies to words from sender s. */
static uint64_t xor_mask(uint32_t sender) { return (uint64_t)(sender + 1) * 0x0101010101010101ull; }

/* One round: load, program, run, verify.  Returns 0 pass, 1 fail, -1 board error
 * (message already printed). */
static int selftest_round(struct selftest *st, int round, int rounds)
{
    tm3drv *d = st->d;
    size_t bytes = (size_t)st->words * 8;
    int rc = 0;
    for (uint32_t c = 0; c < st->n && !rc; c++) {
        progress(st, "loading chip %u", c);
        uint32_t from = (c + st->n - 1) % st->n;
        /* poison DST with the complement of what must arrive, so stale data never passes */
        fill_src(st->buf, from, st->words);
        for (uint32_t k = 0; k < st->words; k++)
            tm3_put_le64(st->buf + 8 * (size_t)k, ~(tm3_get_le64(st->buf + 8 * (size_t)k) ^ xor_mask(from)));
        rc = tm3drv_dma_write(d, c, SELFTEST_DST, st->buf, bytes);
        if (!rc) {
            fill_src(st->buf, c, st->words);
            rc = tm3drv_dma_write(d, c, SELFTEST_SRC, st->buf, bytes);
        }
        if (!rc) {
            uint32_t p[TM3_NUM_PARAMS] = {0};
            p[TM3_LINKTEST_DEST] = (c + 1) % st->n;
            p[TM3_LINKTEST_SRC] = SELFTEST_SRC;
            p[TM3_LINKTEST_DST] = SELFTEST_DST;
            p[TM3_LINKTEST_WORDS] = st->words;
            p[TM3_LINKTEST_BURST] = SELFTEST_BURST;
            p[TM3_LINKTEST_EXPECT] = st->words;
            rc = tm3drv_program(d, c, TM3_ROLE_LINKTEST, p);
        }
    }
    if (rc) return die(-1, "selftest: %s", tm3drv_errmsg(d));

    progress(st, "running");
    if ((rc = tm3drv_run_start(d))) return die(-1, "selftest: %s", tm3drv_errmsg(d));
    double run_t0 = now_s();
    uint64_t cycles = 0;
    for (;;) {
        int left = tm3drv_timeout(d) - (int)((now_s() - run_t0) * 1000);
        if (left <= 0) {
            tm3drv_run_abort(d);
            return die(-1, "selftest: run did not finish within %d ms (aborted)", tm3drv_timeout(d));
        }
        rc = tm3drv_run_wait(d, left < 1000 ? left : 1000, &cycles);
        if (rc != TM3DRV_E_TIMEOUT) break;
        progress(st, "run in progress");
    }
    if (rc) return die(-1, "selftest: %s", tm3drv_errmsg(d));
    double run_s = now_s() - run_t0;
    if (rounds > 1) printf("round %d: ", round + 1);
    printf("run: %" PRIu64 " cycles (%.3f ms of board time at %u MHz; %.3f s wall)\n", cycles,
           (double)cycles * 1e3 / TM3_CLOCK_HZ, TM3_CLOCK_HZ / 1000000u, run_s);

    int failed = 0;
    for (uint32_t c = 0; c < st->n; c++) {
        progress(st, "reading back chip %u", c);
        uint32_t from = (c + st->n - 1) % st->n;
        if ((rc = tm3drv_dma_read(d, c, SELFTEST_DST, st->buf, bytes)))
            return die(-1, "selftest: %s", tm3drv_errmsg(d));
        uint64_t s = SELFTEST_SEED ^ ((uint64_t)from << 56);
        uint32_t bad = 0, first = 0;
        uint64_t got0 = 0, want0 = 0;
        for (uint32_t k = 0; k < st->words; k++) {
            uint64_t want = splitmix64(&s) ^ xor_mask(from);
            uint64_t got = tm3_get_le64(st->buf + 8 * (size_t)k);
            if (got != want && bad++ == 0) { first = k; got0 = got; want0 = want; }
        }
        if (bad) {
            failed = 1;
            printf("chip %u: FAIL: %u of %u words from chip %u wrong; first at word %u: got 0x%016" PRIx64
                   ", expected 0x%016" PRIx64 "\n", c, bad, st->words, from, first, got0, want0);
        } else if (rounds == 1) {
            printf("chip %u: %u words from chip %u ok\n", c, st->words, from);
        }
    }
    return failed;
}

/* Which links of the ring join chips of one process (a message costs no syscall) and
 * which cross between processes, as the chips' pids show: the ring tests both kinds
 * on a board whose chips are placed together (tm3emu --placement). */
static int selftest_links(const struct selftest *st)
{
    struct tm3_chip_info ci[TM3_NUM_CHIPS];
    uint32_t n = st->n < TM3_NUM_CHIPS ? st->n : TM3_NUM_CHIPS;
    for (uint32_t c = 0; c < n; c++)
        if (tm3drv_chip_info(st->d, c, &ci[c]) != 0) return -1;
    char placement[32];
    unsigned procs = board_placement(ci, n, placement, sizeof placement);
    printf("selftest: placement %s (%u chip process%s); links", placement, procs, procs == 1 ? "" : "es");
    for (uint32_t c = 0; c < n; c++) {
        uint32_t to = (c + 1) % n;
        printf("%s %u->%u %s", c ? "," : "", c, to,
               ci[c].pid && ci[c].pid == ci[to].pid ? "within a process" : "between processes");
    }
    printf("\n");
    return 0;
}

static int cmd_selftest(const struct opts *o, int argc, char **argv)
{
    uint32_t words = SELFTEST_WORDS_DEFAULT, rounds = 1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--words") || !strcmp(argv[i], "--repeat")) {
            int is_words = argv[i][2] == 'w';
            if (i + 1 >= argc) return usage_error("selftest: %s needs a number", argv[i]);
            if (parse_u32(argv[i + 1], 1, is_words ? SELFTEST_WORDS_MAX : 1000000000u, is_words ? &words : &rounds))
                return usage_error("selftest: %s '%s': expected an integer in 1..%u", argv[i], argv[i + 1],
                                   is_words ? SELFTEST_WORDS_MAX : 1000000000u);
            i++;
        } else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            fputs(usage_text, stdout);
            return 0;
        } else {
            return usage_error("selftest: unknown argument '%s'", argv[i]);
        }
    }
    struct selftest st = {.t0 = now_s(), .words = words};
    st.d = open_board(o);
    if (!st.d) return EXIT_BOARD;
    st.n = tm3drv_num_chips(st.d);
    if (st.n < 2) {
        tm3drv_close(st.d);
        return die(EXIT_BOARD, "selftest: the board has %u chip(s); a ring needs at least 2", st.n);
    }
    st.buf = malloc((size_t)words * 8);
    if (!st.buf) {
        tm3drv_close(st.d);
        return die(EXIT_BOARD, "selftest: out of memory");
    }
    printf("selftest: %u chips in a ring ", st.n);
    for (uint32_t c = 0; c <= st.n; c++) printf("%s%u", c ? "->" : "", c % st.n);
    printf(", %u words each, %u words per message\n", words, SELFTEST_BURST);
    if (selftest_links(&st) != 0) {
        free(st.buf);
        close_board(st.d);
        return die(EXIT_BOARD, "selftest: %s", tm3drv_errmsg(st.d));
    }
    fflush(stdout);
    int result = 0;
    for (uint32_t r = 0; r < rounds && result == 0; r++) {
        result = selftest_round(&st, (int)r, (int)rounds);
        fflush(stdout);
    }
    free(st.buf);
    close_board(st.d);
    if (result < 0) {
        printf("selftest: FAIL (board error)\n");
        return EXIT_BOARD;
    }
    printf("selftest: %s\n", result ? "FAIL" : "PASS");
    return result ? 1 : 0;
}

/* ---- main --------------------------------------------------------------------------- */

int main(int argc, char **argv)
{
    signal(SIGPIPE, SIG_IGN);
    struct opts o = {.board = NULL, .timeout_ms = TM3DRV_TIMEOUT_DEFAULT_MS};
    int i = 1;
    for (; i < argc && argv[i][0] == '-'; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            fputs(usage_text, stdout);
            return 0;
        } else if (!strcmp(a, "--board")) {
            if (i + 1 >= argc || !argv[i + 1][0]) return usage_error("--board needs a socket path or usb");
            o.board = argv[++i];
        } else if (!strcmp(a, "--timeout")) {
            if (i + 1 >= argc) return usage_error("--timeout needs a number of seconds");
            char *end;
            errno = 0;
            double s = strtod(argv[i + 1], &end);
            if (!argv[i + 1][0] || *end || errno || !(s >= 0.001 && s <= 86400))
                return usage_error("--timeout '%s': expected seconds between 0.001 and 86400", argv[i + 1]);
            o.timeout_ms = (int)(s * 1000 + 0.5);
            o.timeout_given = 1;
            i++;
        } else {
            return usage_error("unknown option '%s'", a);
        }
    }
    if (i >= argc) return usage_error("no command given");
    const char *cmd = argv[i];
    int cargc = argc - i;
    char **cargv = argv + i;
    if (!strcmp(cmd, "help")) {
        fputs(usage_text, stdout);
        return 0;
    }
    if (!strcmp(cmd, "info")) return cmd_info(&o, cargc, cargv);
    if (!strcmp(cmd, "selftest")) return cmd_selftest(&o, cargc, cargv);
    if (!strcmp(cmd, "reset")) return cmd_reset(&o, cargc, cargv);
    if (!strcmp(cmd, "compile")) return tm3_cmd_compile(cargc, cargv);
    if (!strcmp(cmd, "stability")) return tm3_cmd_stability(cargc, cargv);
    if (!strcmp(cmd, "trace")) return tm3_cmd_trace(cargc, cargv);
    if (!strcmp(cmd, "render")) return tm3_cmd_render(o.board, o.timeout_given ? o.timeout_ms : 0, cargc, cargv);
    if (!strcmp(cmd, "export-pov")) return tm3_cmd_export_pov(o.timeout_given ? o.timeout_ms : 0, cargc, cargv);
    if (!strcmp(cmd, "sweep")) return tm3_cmd_sweep(cargc, cargv);
    return usage_error("unknown command '%s'", cmd);
}
