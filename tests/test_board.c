/*
 * test_board.c - the board through the host driver: linktest runs whose length must
 * match the link model's closed form (docs/architecture.md) for several latencies,
 * widths and bursts, determinism of CYCLE, role and link errors, socket handling,
 * and the protocol conformance suite run against a fresh board.
 */
#include "tm3test.h"

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "link.h"
#include "tm3drv.h"


struct board_proc {
    pid_t pid;
    char sock[300];
};

static void path_in_bindir(char *out, size_t len, const char *name)
{
    snprintf(out, len, "%s/%s", tm3test_bindir(), name);
}

/* Start tm3emu --socket <tmp>/board.sock with extra args; wait for the socket. */
static void board_start(struct board_proc *b, const char *const *extra)
{
    b->pid = tm3test_board_start_args("board.sock", extra, b->sock, sizeof b->sock);
}

/* SIGTERM the board; it must exit 0 and remove its socket. */
static void board_stop(struct board_proc *b)
{
    int st;
    kill(b->pid, SIGTERM);
    CHECK(waitpid(b->pid, &st, 0) == b->pid);
    CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0);
    CHECK(access(b->sock, F_OK) != 0);
}

static tm3drv *board_open(struct board_proc *b)
{
    char err[256];
    tm3drv *d = tm3drv_open(b->sock, 5000, err, sizeof err);
    if (!d) TM3_FAIL("open %s: %s", b->sock, err);
    return d;
}

static uint64_t ceil_div(uint64_t a, uint64_t b) { return (a + b - 1) / b; }

/* Program a 0->1->2->3->0 linktest ring, run it, check data and return RUN_CYCLES. */
static uint64_t ring_run(tm3drv *d, unsigned words, unsigned burst, uint64_t seed)
{
    static uint64_t buf[65536];
    const uint32_t src = 0, dst = 0x100000;
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        for (unsigned i = 0; i < words; i++) buf[i] = tm3test_ring_word(seed, c, i);
        if (words) DRV_OK(d, tm3drv_dma_write(d, c, src, buf, (size_t)words * 8));
        uint32_t p[TM3_NUM_PARAMS] = {0};
        p[TM3_LINKTEST_DEST] = (c + 1) % TM3_NUM_CHIPS;
        p[TM3_LINKTEST_SRC] = src;
        p[TM3_LINKTEST_DST] = dst;
        p[TM3_LINKTEST_WORDS] = words;
        p[TM3_LINKTEST_BURST] = burst;
        p[TM3_LINKTEST_EXPECT] = words;
        DRV_OK(d, tm3drv_program(d, c, TM3_ROLE_LINKTEST, p));
    }
    uint64_t cycles = 0;
    DRV_OK(d, tm3drv_run(d, 10000, &cycles));
    for (unsigned c = 0; c < TM3_NUM_CHIPS && words; c++) {
        DRV_OK(d, tm3drv_dma_read(d, c, dst, buf, (size_t)words * 8));
        unsigned from = (c + TM3_NUM_CHIPS - 1) % TM3_NUM_CHIPS;
        uint64_t mask = (uint64_t)(from + 1) * 0x0101010101010101ull;
        for (unsigned i = 0; i < words; i++)
            if (buf[i] != (tm3test_ring_word(seed, from, i) ^ mask))
                TM3_FAIL("chip %u word %u: got %016llx want %016llx", c, i, (unsigned long long)buf[i],
                         (unsigned long long)(tm3test_ring_word(seed, from, i) ^ mask));
    }
    return cycles;
}

/* Program chip 0 to send `words` one-word messages to chip 1, which expects them
 * and stores them at dst. */
static void program_pair(tm3drv *d, unsigned words, uint32_t dst)
{
    uint32_t p[TM3_NUM_PARAMS] = {0};
    p[TM3_LINKTEST_DEST] = 1;
    p[TM3_LINKTEST_WORDS] = words;
    p[TM3_LINKTEST_BURST] = 1;
    DRV_OK(d, tm3drv_program(d, 0, TM3_ROLE_LINKTEST, p));
    p[TM3_LINKTEST_DEST] = 0;
    p[TM3_LINKTEST_WORDS] = 0;
    p[TM3_LINKTEST_EXPECT] = words;
    p[TM3_LINKTEST_DST] = dst;
    DRV_OK(d, tm3drv_program(d, 1, TM3_ROLE_LINKTEST, p));
}

/* Closed form of docs/architecture.md: (M-1)*beats(burst) + beats(last) + L. */
static uint64_t ring_expect(unsigned words, unsigned burst, unsigned latency, unsigned width)
{
    if (words == 0) return 0;
    uint64_t m = ceil_div(words, burst), last = words - (m - 1) * burst;
    return (m - 1) * ceil_div(64ull * burst, width) + ceil_div(64ull * last, width) + latency;
}

TM3_TEST(board_linktest_closed_form)
{
    static const struct { unsigned latency, width, words, burst; } cases[] = {
        {4, 64, 256, 4}, {4, 64, 1, 1}, {4, 64, 1000, 16}, {1, 64, 300, 3},
        {17, 32, 513, 5}, {4, 1024, 4096, 16}, {64, 7, 100, 2}, {4, 64, 65536, 16},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        char lat[16], wid[16];
        snprintf(lat, sizeof lat, "%u", cases[k].latency);
        snprintf(wid, sizeof wid, "%u", cases[k].width);
        const char *extra[] = {"--link-latency", lat, "--link-width", wid, NULL};
        struct board_proc b;
        board_start(&b, extra);
        tm3drv *d = board_open(&b);
        uint64_t got = ring_run(d, cases[k].words, cases[k].burst, k + 1);
        uint64_t want = ring_expect(cases[k].words, cases[k].burst, cases[k].latency, cases[k].width);
        if (got != want)
            TM3_FAIL("latency %u width %u words %u burst %u: %llu cycles, closed form %llu", cases[k].latency,
                     cases[k].width, cases[k].words, cases[k].burst, (unsigned long long)got,
                     (unsigned long long)want);
        tm3drv_close(d);
        board_stop(&b);
    }
}

/* The same requests give the same CYCLE and RUN_CYCLES on a fresh board, every time. */
TM3_TEST(board_cycle_deterministic)
{
    uint64_t first_cycle = 0, first_run = 0;
    for (int rep = 0; rep < 3; rep++) {
        struct board_proc b;
        board_start(&b, NULL);
        tm3drv *d = board_open(&b);
        uint64_t r1 = ring_run(d, 777, 7, 42);
        uint64_t r2 = ring_run(d, 777, 7, 42);
        CHECK_EQ_U64(r1, r2);
        uint64_t cycle;
        DRV_OK(d, tm3drv_read64(d, TM3_REG_CYCLE, &cycle));
        /* 4 chips x 2 runs x ceil(777*8/4) DMA-in cycles + 2 runs + DMA-out. */
        uint64_t dma = 2 * TM3_NUM_CHIPS * 2 * ceil_div(777 * 8, TM3_DMA_BYTES_PER_CYCLE);
        CHECK_EQ_U64(cycle, dma + 2 * r1);
        if (rep == 0) {
            first_cycle = cycle;
            first_run = r1;
        }
        CHECK_EQ_U64(cycle, first_cycle);
        CHECK_EQ_U64(r1, first_run);
        tm3drv_close(d);
        board_stop(&b);
    }
}

/* A role that receives more than it expects stops with an error naming its chip. */
TM3_TEST(board_role_error_faults_chip)
{
    struct board_proc b;
    board_start(&b, NULL);
    tm3drv *d = board_open(&b);
    uint32_t p[TM3_NUM_PARAMS] = {0};
    p[TM3_LINKTEST_DEST] = 1;
    p[TM3_LINKTEST_WORDS] = 10;
    p[TM3_LINKTEST_BURST] = 2;
    p[TM3_LINKTEST_DST] = 0x1000;
    DRV_OK(d, tm3drv_program(d, 0, TM3_ROLE_LINKTEST, p));
    p[TM3_LINKTEST_DEST] = 0;
    p[TM3_LINKTEST_WORDS] = 0;
    p[TM3_LINKTEST_EXPECT] = 4; /* chip 1 expects 4 words; 10 come */
    DRV_OK(d, tm3drv_program(d, 1, TM3_ROLE_LINKTEST, p));
    uint64_t cycles;
    int rc = tm3drv_run(d, 5000, &cycles);
    CHECK(rc != 0);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "chip 1");
    uint32_t v;
    DRV_OK(d, tm3drv_read32(d, tm3_chip_reg(1, TM3_CHIP_STATE), &v));
    CHECK_EQ_U64(v, TM3_CHIP_ERROR);
    DRV_OK(d, tm3drv_read32(d, tm3_chip_reg(1, TM3_CHIP_ERROR_REG), &v));
    CHECK_EQ_U64(v, TM3_E_ROLE);
    DRV_OK(d, tm3drv_read32(d, TM3_REG_ERR_CODE, &v));
    CHECK_EQ_U64(v, TM3_E_ROLE | 2u << 16);
    DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &v));
    CHECK_EQ_U64(v, TM3_RUN_STATUS_ABORTED);
    /* The board goes on: reset the chip and run again cleanly. */
    DRV_OK(d, tm3drv_irq_ack(d, TM3_IRQ_ALL));
    DRV_OK(d, tm3drv_write32(d, TM3_REG_ERR_STATUS, TM3_ERR_ALL));
    DRV_OK(d, tm3drv_reset_chip(d, 1));
    DRV_OK(d, tm3drv_reset_chip(d, 0));
    CHECK_EQ_U64(ring_run(d, 64, 4, 9), ring_expect(64, 4, LINK_DEFAULT_LATENCY, LINK_DEFAULT_WIDTH));
    tm3drv_close(d);
    board_stop(&b);
}

/* A sender that runs ahead of its receiver in wall time fills the link's ring
 * (4096 slots: the receiver sends nothing back, so nothing holds the sender);
 * it then waits for the receiver in wall time only, and the run keeps its
 * closed-form cycle count.  A link whose receiver takes no part in the run can
 * never drain, and that is an error naming the sender, not a hang. */
TM3_TEST(board_link_overflow_is_an_error)
{
    const char *extra[] = {"--link-latency", "1024", "--link-width", "1024", NULL};
    struct board_proc b;
    board_start(&b, extra);
    tm3drv *d = board_open(&b);
    program_pair(d, 8000, 0x10000); /* one beat each, all offered in one step: more than the 4096 slots */
    uint64_t cycles;
    DRV_OK(d, tm3drv_run(d, 5000, &cycles));
    CHECK_EQ_U64(cycles, ring_expect(8000, 1, 1024, 1024));
    /* chip 1 blank: nobody takes chip 0's words */
    DRV_OK(d, tm3drv_reset_chip(d, 1));
    CHECK(tm3drv_run(d, 5000, &cycles) != 0);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "chip 0");
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "overflowed");
    uint32_t v;
    DRV_OK(d, tm3drv_read32(d, tm3_chip_reg(0, TM3_CHIP_ERROR_REG), &v));
    CHECK_EQ_U64(v, TM3_E_INTERNAL);
    tm3drv_close(d);
    board_stop(&b);
}

/* Socket file handling: mode 0600, stale sockets replaced, other files left alone. */
TM3_TEST(board_socket_files)
{
    struct board_proc b;
    board_start(&b, NULL);
    struct stat st;
    CHECK(stat(b.sock, &st) == 0);
    CHECK_EQ_U64(st.st_mode & 0777, 0600);
    /* A second board on a live socket refuses. */
    char exe[512];
    path_in_bindir(exe, sizeof exe, "tm3emu");
    char cmd[1400];
    snprintf(cmd, sizeof cmd, "%s --socket %s 2>%s/err.txt", exe, b.sock, tm3test_tmpdir());
    CHECK(WEXITSTATUS(system(cmd)) == 1);
    board_stop(&b);
    /* A stale socket (bound, nobody listening) is replaced. */
    int fd = socket(AF_UNIX, SOCK_STREAM, 0);
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    CHECK(strlen(b.sock) < sizeof a.sun_path);
    memcpy(a.sun_path, b.sock, strlen(b.sock) + 1);
    CHECK(bind(fd, (struct sockaddr *)&a, sizeof a) == 0);
    close(fd);
    board_start(&b, NULL);
    tm3drv *d = board_open(&b);
    tm3drv_close(d);
    board_stop(&b);
    /* A regular file is never removed. */
    FILE *f = fopen(b.sock, "w");
    CHECK(f != NULL);
    fputs("precious", f);
    fclose(f);
    CHECK(WEXITSTATUS(system(cmd)) == 1);
    CHECK(stat(b.sock, &st) == 0 && S_ISREG(st.st_mode) && st.st_size == 8);
    char errpath[400], msg[512] = "";
    snprintf(errpath, sizeof errpath, "%s/err.txt", tm3test_tmpdir());
    f = fopen(errpath, "r");
    CHECK(f && fgets(msg, sizeof msg, f));
    fclose(f);
    CHECK_STR_CONTAINS(msg, "not a socket");
}

/* The protocol conformance suite passes against a fresh board. */
TM3_TEST(board_conformance)
{
    struct board_proc b;
    board_start(&b, NULL);
    char cmd[1200];
    snprintf(cmd, sizeof cmd, "%s/tm3-conformance --board %s > %s/conf.txt 2>&1", tm3test_bindir(), b.sock,
             tm3test_tmpdir());
    int rc = system(cmd);
    if (!WIFEXITED(rc) || WEXITSTATUS(rc) != 0) {
        char show[1400];
        snprintf(show, sizeof show, "grep -v '^ok' %s/conf.txt >&2", tm3test_tmpdir());
        if (system(show) < 0) {}
        TM3_FAIL("tm3-conformance failed (exit %d)", WEXITSTATUS(rc));
    }
    board_stop(&b);
}

/* Run tm3-conformance with extra arguments against b; its output in conf.txt, the
 * lines that are not "ok" shown on failure. */
static void conformance_passes(struct board_proc *b, const char *extra)
{
    char cmd[1400];
    snprintf(cmd, sizeof cmd, "%s/tm3-conformance --board %s %s > %s/conf.txt 2>&1", tm3test_bindir(), b->sock,
             extra, tm3test_tmpdir());
    int rc = system(cmd);
    if (!WIFEXITED(rc) || WEXITSTATUS(rc) != 0) {
        char show[1400];
        snprintf(show, sizeof show, "grep -v '^ok' %s/conf.txt >&2", tm3test_tmpdir());
        if (system(show) < 0) {}
        TM3_FAIL("tm3-conformance %s failed (exit %d)", extra, WEXITSTATUS(rc));
    }
}

/* tm3-conformance against boards whose chips share processes: all four in one, and a
 * two-process split (the suite's chip faults then take a chip's mates along). */
TM3_TEST(board_conformance_placed)
{
    static const char *const placements[] = {"one", "0,1,1,0"};
    for (size_t k = 0; k < sizeof placements / sizeof placements[0]; k++) {
        const char *extra[] = {"--placement", placements[k], NULL};
        struct board_proc b;
        board_start(&b, extra);
        conformance_passes(&b, "");
        board_stop(&b);
    }
}

/* conformance_passes, and the suite's last line (its counts) contains summary. */
static void conformance_summary(struct board_proc *b, const char *extra, const char *summary)
{
    conformance_passes(b, extra);
    char path[400], line[600], last[600] = "";
    snprintf(path, sizeof path, "%s/conf.txt", tm3test_tmpdir());
    FILE *f = fopen(path, "r");
    CHECK(f != NULL);
    while (fgets(line, sizeof line, f)) memcpy(last, line, sizeof last);
    fclose(f);
    CHECK_STR_CONTAINS(last, summary);
}

/* The conformance suite passes on a board that other hosts used and left in
 * another state (a render, a run, registers written), and says so. */
TM3_TEST(board_conformance_after_other_hosts)
{
    struct board_proc b;
    board_start(&b, NULL);
    char cmd[1200];
    snprintf(cmd, sizeof cmd, "%s/tm3 --board %s render sphere -W 32 -H 32 --stats %s/s.json > /dev/null 2>&1",
             tm3test_bindir(), b.sock, tm3test_tmpdir());
    CHECK(system(cmd) == 0);
    tm3drv *d = board_open(&b);
    ring_run(d, 64, 4, 7);
    DRV_OK(d, tm3drv_write32(d, TM3_REG_SCRATCH, 0x5eed));
    DRV_OK(d, tm3drv_write32(d, TM3_REG_UNTIMED, 1));
    DRV_OK(d, tm3drv_write32(d, TM3_REG_IRQ_ENABLE, TM3_IRQ_ALL));
    tm3drv_close(d);
    conformance_passes(&b, "");
    char path[400], line[600];
    snprintf(path, sizeof path, "%s/conf.txt", tm3test_tmpdir());
    FILE *f = fopen(path, "r");
    CHECK(f && fgets(line, sizeof line, f));
    fclose(f);
    CHECK_STR_CONTAINS(line, "note: the board has served other hosts");
    board_stop(&b);
}

/* Idle and partial-frame timeouts (docs/protocol.md §1 "Timeouts"): the suite's
 * two timeout cases pass; a host waiting for a run that outlasts the idle timeout
 * (a chip stopped by SIGSTOP) is not dropped; an idle driver gets an error that
 * says why. */
TM3_TEST(board_timeouts)
{
    struct board_proc b;
    const char *extra[] = {"--idle-timeout", "0.4", "--frame-timeout", "0.3", NULL};
    board_start(&b, extra);
    /* timeout_partial_frame_idle needs frame timeout 0 */
    conformance_summary(&b, "--only timeout_ --idle-timeout 0.4 --frame-timeout 0.3", "3 passed, 0 failed, 1 skipped");

    tm3drv *d = board_open(&b);
    uint32_t pid;
    program_pair(d, 8, 0x1000);
    DRV_OK(d, tm3drv_read32(d, tm3_chip_reg(1, TM3_CHIP_PID), &pid));
    CHECK(pid > 0 && kill((pid_t)pid, SIGSTOP) == 0);
    DRV_OK(d, tm3drv_run_start(d));
    struct timespec nap = {0, 700 * 1000000L}; /* longer than the idle timeout */
    nanosleep(&nap, NULL);
    CHECK(kill((pid_t)pid, SIGCONT) == 0);
    uint64_t cycles = 0;
    DRV_OK(d, tm3drv_run_wait(d, 5000, &cycles));
    CHECK(cycles > 0);
    nanosleep(&nap, NULL); /* now idle for longer than the timeout */
    uint32_t v;
    CHECK(tm3drv_read32(d, TM3_REG_ID, &v) != 0);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "idle");
    tm3drv_close(d);
    d = board_open(&b); /* the board is free for the next host */
    DRV_OK(d, tm3drv_read32(d, TM3_REG_ID, &v));
    CHECK_EQ_U64(v, TM3_BOARD_ID);
    tm3drv_close(d);
    board_stop(&b);
}

/* With no frame timeout (--frame-timeout 0), the idle timeout bounds a frame left
 * unfinished and replies left unread (docs/protocol.md §1 "Timeouts"): the suite's
 * timeout cases for such a board pass. */
TM3_TEST(board_timeouts_no_frame_timeout)
{
    struct board_proc b;
    const char *extra[] = {"--idle-timeout", "0.4", "--frame-timeout", "0", NULL};
    board_start(&b, extra);
    /* timeout_partial_frame needs a frame timeout */
    conformance_summary(&b, "--only timeout_ --idle-timeout 0.4 --frame-timeout 0", "3 passed, 0 failed, 1 skipped");
    board_stop(&b);
}
