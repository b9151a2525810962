/*
 * test_tool.c - tests of the host driver library (hostdrv/driver/tm3drv.*) and the `tm3`
 * tool, end to end against real boards: embedded ones (tm3 without --board, or
 * tm3drv_open_embedded) and background `tm3emu --socket` ones.  They cover process
 * lifetime (no board or chip outlives its owner, on clean exit, signals, kill -9
 * of the tool or of a chip), DMA bit-exactness, the selftest, error messages and
 * usage errors, and the driver against a fake board that misbehaves.  Every wait
 * is bounded; nothing sleeps longer than it must.
 */
#include "tm3test.h"
#include "tm3drv.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

/* ---- helpers ---------------------------------------------------------------- */

/* Kill and reap a child that overstayed, then fail the test. */
static void child_must_exit(struct tm3test_child *c, double timeout_s, const char *what)
{
    if (!tm3test_child_wait(c, timeout_s)) {
        kill(c->pid, SIGKILL);
        waitpid(c->pid, &c->status, 0);
        TM3_FAIL("%s did not exit within %.1f s; stdout: %s stderr: %s", what, timeout_s, c->obuf, c->ebuf);
    }
}

/* Run argv to completion (at most timeout_s) into c; returns its exit code. */
static int run(struct tm3test_child *c, double timeout_s, char *const argv[])
{
    tm3test_child_start(c, argv, 0);
    child_must_exit(c, timeout_s, argv[0]);
    return tm3test_child_code(c);
}

/* True once pid is gone: reaped (ours, as subreaper) or never ours and gone. */
static int pid_gone(pid_t pid)
{
    waitpid(pid, NULL, WNOHANG);
    return kill(pid, 0) != 0 && errno == ESRCH;
}

/* Wait at most timeout_s for every pid to be gone; fails naming a survivor. */
static void pids_gone(const pid_t *pids, int n, double timeout_s)
{
    double deadline = tm3test_now_s() + timeout_s;
    for (int i = 0; i < n; i++) {
        while (!pid_gone(pids[i])) {
            if (tm3test_now_s() > deadline) TM3_FAIL("process %d still exists %.1f s later", (int)pids[i], timeout_s);
            tm3test_sleep_ms(2);
        }
    }
}

/* The 4 chip pids from `tm3 info --json` output; returns how many were found. */
static int json_pids(const char *json, pid_t pids[TM3_NUM_CHIPS])
{
    int n = 0;
    for (const char *p = json; (p = strstr(p, "\"pid\":")) && n < (int)TM3_NUM_CHIPS; p += 6)
        pids[n++] = (pid_t)strtol(p + 6, NULL, 10);
    return n;
}

/* Count of non-overlapping occurrences of needle in hay. */
static int count_str(const char *hay, const char *needle)
{
    int n = 0;
    for (const char *p = hay; (p = strstr(p, needle)); p += strlen(needle)) n++;
    return n;
}

/* A background `tm3emu --socket PATH`, up and accepting once this returns. */
struct emu {
    struct tm3test_child c;
    char sock[256];
};

static void emu_start_placed(struct emu *e, const char *placement)
{
    snprintf(e->sock, sizeof e->sock, "%s/board.sock", tm3test_tmpdir());
    char *argv[] = {(char *)tm3test_bin_path("tm3emu"), "--socket", e->sock, "--placement", (char *)placement, NULL};
    tm3test_child_start(&e->c, argv, 0);
    double deadline = tm3test_now_s() + 5;
    for (;;) {
        /* A probe connection would take the board for a moment; only test the path. */
        struct stat st;
        int up = stat(e->sock, &st) == 0 && S_ISSOCK(st.st_mode);
        if (up) break;
        if (waitpid(e->c.pid, &e->c.status, WNOHANG) == e->c.pid) {
            tm3test_child_pump(&e->c, 50);
            TM3_FAIL("tm3emu --socket exited early: %s", e->c.ebuf);
        }
        if (tm3test_now_s() > deadline) TM3_FAIL("tm3emu did not create %s within 5 s", e->sock);
        tm3test_sleep_ms(2);
    }
}

/* `tm3 --board S info --json`: the chip pids (must be 4 live ones). */
static void emu_chip_pids(struct emu *e, pid_t pids[TM3_NUM_CHIPS])
{
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", e->sock, "info", "--json", NULL};
    double deadline = tm3test_now_s() + 5;
    /* The board accepts the next host once it has noticed the last one left. */
    while (run(&c, 10, argv) != 0) {
        if (!strstr(c.ebuf, "busy") || tm3test_now_s() > deadline) TM3_FAIL("tm3 info --json failed: %s", c.ebuf);
        tm3test_sleep_ms(5);
    }
    CHECK_EQ_I64(json_pids(c.obuf, pids), TM3_NUM_CHIPS);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) CHECK(pids[i] > 0 && kill(pids[i], 0) == 0);
}

/* SIGTERM the background board and check it exits 0 within 5 s. */
/* The board's own shape: a process per chip. */
static void emu_start(struct emu *e) { emu_start_placed(e, "per-chip"); }

static void emu_stop(struct emu *e, int sig)
{
    kill(e->c.pid, sig);
    child_must_exit(&e->c, 5, "tm3emu --socket");
    if (tm3test_child_code(&e->c) != 0) TM3_FAIL("tm3emu exited %d after signal %d: %s", tm3test_child_code(&e->c), sig, e->c.ebuf);
}

/* Read stdout of c until it contains needle (at most timeout_s). */
static void child_await_output(struct tm3test_child *c, const char *needle, double timeout_s)
{
    double deadline = tm3test_now_s() + timeout_s;
    while (!strstr(c->obuf, needle)) {
        if (tm3test_now_s() > deadline || (c->out < 0 && c->err < 0))
            TM3_FAIL("no \"%s\" on stdout within %.1f s; stdout: %s stderr: %s", needle, timeout_s, c->obuf, c->ebuf);
        tm3test_child_pump(c, 5);
    }
}

/* ---- tests ----------------------------------------------------------------------- */

/* tm3 info --json with an embedded board: 4 live chips of 2 MiB, all gone afterwards. */
TM3_TEST(tool_info_json_embedded)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "info", "--json", NULL};
    int rc = run(&c, 10, argv);
    if (rc != 0) TM3_FAIL("tm3 info --json exited %d: %s", rc, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "{\"protocol_version\":\"1.0\", \"board_id\":\"TM3a\", \"clock_hz\":50000000, ");
    CHECK_STR_CONTAINS(c.obuf, "\"chips\":[{\"index\":0,\"role\":\"blank\",\"state\":\"blank\",\"pid\":");
    CHECK_EQ_I64(count_str(c.obuf, "\"sram_bytes\":2097152,\"error_text\":null}"), 4);
    CHECK_EQ_I64(count_str(c.obuf, "\"state\":\"dead\""), 0);
    pid_t pids[TM3_NUM_CHIPS];
    CHECK_EQ_I64(json_pids(c.obuf, pids), 4);
    for (int i = 0; i < 4; i++) CHECK(pids[i] > 0);
    pids_gone(pids, 4, 2.0);
}

/* tm3 --board S info against a background tm3emu --socket S. */
/* A driver session on the standing board, retried while it starts (5 s). */
static tm3drv *emu_open(const struct emu *e)
{
    char err[256];
    tm3drv *d = NULL;
    for (double deadline = tm3test_now_s() + 5; !d && tm3test_now_s() < deadline;) {
        d = tm3drv_open(e->sock, 5000, err, sizeof err);
        if (!d) tm3test_sleep_ms(5);
    }
    if (!d) TM3_FAIL("tm3drv_open: %s", err);
    return d;
}

/* What a chip said when it refused a PROGRAM reaches tm3 info in words (the
 * CHIP_ERROR command), in text and JSON, until the chip is programmed again. */
TM3_TEST(tool_info_chip_error_text)
{
    struct emu e;
    emu_start(&e);
    tm3drv *d = emu_open(&e);
    uint32_t p[TM3_NUM_PARAMS] = {1}; /* linktest DEST 1 on chip 1: itself */
    CHECK(tm3drv_program(d, 1, TM3_ROLE_LINKTEST, p) != 0);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "role refused: linktest on chip 1: DEST must be another chip");
    tm3drv_close(d);
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "info", NULL};
    int rc = run(&c, 10, argv);
    if (rc != 0) TM3_FAIL("tm3 --board info exited %d: %s", rc, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "      error text: linktest on chip 1: DEST must be another chip\n");
    CHECK_EQ_I64(count_str(c.obuf, "error text:"), 1);
    CHECK(!strstr(c.obuf, "said:"));
    char *argj[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "info", "--json", NULL};
    rc = run(&c, 10, argj);
    if (rc != 0) TM3_FAIL("tm3 --board info --json exited %d: %s", rc, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "\"error_text\":\"linktest on chip 1: DEST must be another chip\"}");
    CHECK_EQ_I64(count_str(c.obuf, "\"error_text\":null"), 3);
    emu_stop(&e, SIGTERM);
}

TM3_TEST(tool_info_board_socket)
{
    struct emu e;
    emu_start(&e);
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "info", NULL};
    int rc = run(&c, 10, argv);
    if (rc != 0) TM3_FAIL("tm3 --board info exited %d: %s", rc, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "TM3a");
    CHECK_STR_CONTAINS(c.obuf, "protocol  1.0");
    CHECK_STR_CONTAINS(c.obuf, "clock     50000000 Hz");
    CHECK_EQ_I64(count_str(c.obuf, "2097152"), 4);
    pid_t pids[TM3_NUM_CHIPS];
    emu_chip_pids(&e, pids);

    /* While a host holds the board, a second one is told it is busy. */
    tm3drv *d = emu_open(&e);
    rc = run(&c, 10, argv);
    CHECK_EQ_I64(rc, 1);
    CHECK_STR_CONTAINS(c.ebuf, "busy");
    tm3drv_close(d);
    emu_stop(&e, SIGTERM);
}

/* tm3emu on a signal: exit 0, socket file removed, all chip processes gone. */
static void emu_signal_case(int sig)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct emu e;
    emu_start(&e);
    pid_t pids[TM3_NUM_CHIPS];
    emu_chip_pids(&e, pids);
    emu_stop(&e, sig);
    struct stat st;
    CHECK(stat(e.sock, &st) != 0 && errno == ENOENT);
    pids_gone(pids, 4, 2.0);
}

TM3_TEST(tool_emu_sigterm) { emu_signal_case(SIGTERM); }
TM3_TEST(tool_emu_sigint) { emu_signal_case(SIGINT); }

/* kill -9 of chip 2: tm3 --board S info exits nonzero within 2 s naming chip 2. */
TM3_TEST(tool_chip_kill_info)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct emu e;
    emu_start(&e);
    pid_t pids[TM3_NUM_CHIPS];
    emu_chip_pids(&e, pids);
    double t_kill = tm3test_now_s();
    CHECK(kill(pids[2], SIGKILL) == 0);
    /* The board reaps its chip when it notices; then info must report it. */
    pids_gone(&pids[2], 1, 2.0);
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "info", NULL};
    int rc;
    for (;;) {
        rc = run(&c, 2.0, argv);
        if (rc != 0 && !strstr(c.ebuf, "busy")) break;
        if (tm3test_now_s() - t_kill > 2.0) TM3_FAIL("tm3 info still exits %d 2 s after the kill: %s", rc, c.ebuf);
        tm3test_sleep_ms(5);
    }
    if (tm3test_now_s() - t_kill > 2.0) TM3_FAIL("tm3 info took more than 2 s after the kill");
    CHECK_EQ_I64(rc, 1);
    CHECK_STR_CONTAINS(c.ebuf, "chip 2");
    CHECK_STR_CONTAINS(c.obuf, "dead"); /* the info itself is still printed */
    emu_stop(&e, SIGTERM);
}

/* `tm3 reset` after a chip died on a standing board: the chip gets a new process,
 * the board works again (selftest), and bad chip names are usage errors. */
TM3_TEST(tool_reset_dead_chip)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct emu e;
    emu_start(&e);
    pid_t pids[TM3_NUM_CHIPS];
    emu_chip_pids(&e, pids);
    CHECK(kill(pids[1], SIGKILL) == 0);
    pids_gone(&pids[1], 1, 2.0);
    struct tm3test_child c;
    char *selftest[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "selftest", NULL};
    double deadline = tm3test_now_s() + 5;
    while (run(&c, 10, selftest) != 1 || !strstr(c.ebuf, "chip 1")) { /* until the board has seen the death */
        if (tm3test_now_s() > deadline) TM3_FAIL("selftest did not report dead chip 1: exit %d, %s", tm3test_child_code(&c), c.ebuf);
        tm3test_sleep_ms(5);
    }
    char *reset[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "reset", NULL};
    deadline = tm3test_now_s() + 5;
    while (run(&c, 10, reset) != 0) {
        if (!strstr(c.ebuf, "busy") || tm3test_now_s() > deadline) TM3_FAIL("tm3 reset failed: %s", c.ebuf);
        tm3test_sleep_ms(5);
    }
    CHECK_STR_CONTAINS(c.obuf, "chip 1: dead -> blank");
    CHECK_EQ_I64(count_str(c.obuf, "chip "), 1); /* only the broken chip */
    pid_t now[TM3_NUM_CHIPS];
    emu_chip_pids(&e, now);
    CHECK(now[1] != pids[1]);
    CHECK(now[0] == pids[0] && now[2] == pids[2] && now[3] == pids[3]);
    deadline = tm3test_now_s() + 5;
    while (run(&c, 30, selftest) != 0) {
        if (!strstr(c.ebuf, "busy") || tm3test_now_s() > deadline) TM3_FAIL("selftest after reset: %s", c.ebuf);
        tm3test_sleep_ms(5);
    }
    char *bad[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "reset", "4", NULL};
    CHECK_EQ_I64(run(&c, 10, bad), 2);
    CHECK_STR_CONTAINS(c.ebuf, "not a chip");
    emu_stop(&e, SIGTERM);
}

/* `tm3 selftest` on boards whose chips share processes: the ring's links within a
 * process and between processes each carry their words, in the same cycles as on the
 * board's own shape, and `tm3 info` names the placement the pids show. */
TM3_TEST(tool_selftest_placed)
{
    static const struct {
        const char *placement, *links;
    } boards[] = {
        {"per-chip", "0->1 between processes, 1->2 between processes, 2->3 between processes, 3->0 between processes"},
        {"one", "0->1 within a process, 1->2 within a process, 2->3 within a process, 3->0 within a process"},
        {"0,0,1,1", "0->1 within a process, 1->2 between processes, 2->3 within a process, 3->0 between processes"},
        {"0,1,1,0", "0->1 between processes, 1->2 within a process, 2->3 between processes, 3->0 within a process"},
    };
    char first_run[128] = "";
    for (size_t k = 0; k < sizeof boards / sizeof boards[0]; k++) {
        struct emu e;
        emu_start_placed(&e, boards[k].placement);
        struct tm3test_child c;
        char *selftest[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "selftest", "--words", "65536", NULL};
        if (run(&c, 60, selftest) != 0) TM3_FAIL("%s: selftest failed: %s%s", boards[k].placement, c.obuf, c.ebuf);
        CHECK_STR_CONTAINS(c.obuf, boards[k].links);
        CHECK_STR_CONTAINS(c.obuf, "selftest: PASS");
        const char *r = strstr(c.obuf, "run: ");
        CHECK(r != NULL);
        char cycles[128];
        snprintf(cycles, sizeof cycles, "%.*s", (int)strcspn(r, "("), r);
        if (!first_run[0]) memcpy(first_run, cycles, sizeof cycles);
        else if (strcmp(first_run, cycles)) TM3_FAIL("%s: selftest %s, per-chip %s", boards[k].placement, cycles, first_run);
        char *info[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "info", "--json", NULL};
        CHECK_EQ_I64(run(&c, 10, info), 0);
        char want[64];
        snprintf(want, sizeof want, "\"placement\":\"%s\"", boards[k].placement);
        CHECK_STR_CONTAINS(c.obuf, want);
        emu_stop(&e, SIGTERM);
    }
}

/* kill -9 of chip 2 while tm3 --board S selftest --words 65536 runs. */
TM3_TEST(tool_chip_kill_selftest)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct emu e;
    emu_start(&e);
    pid_t pids[TM3_NUM_CHIPS];
    emu_chip_pids(&e, pids);
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", e.sock, "selftest", "--words", "65536", NULL};
    tm3test_child_start(&c, argv, 0);
    /* The banner is printed once the tool holds the board, before any transfer. */
    child_await_output(&c, "selftest: 4 chips", 5.0);
    double t_kill = tm3test_now_s();
    CHECK(kill(pids[2], SIGKILL) == 0);
    child_must_exit(&c, 2.0, "tm3 selftest after chip kill");
    if (tm3test_now_s() - t_kill > 2.0) TM3_FAIL("tm3 selftest took %.2f s after the kill", tm3test_now_s() - t_kill);
    if (tm3test_child_code(&c) == 0) TM3_FAIL("selftest passed although chip 2 was killed: %s", c.obuf);
    CHECK_STR_CONTAINS(c.ebuf, "chip 2");
    emu_stop(&e, SIGTERM);
}

/* kill -9 of tm3 while it holds an embedded board leaves no process behind. */
TM3_TEST(tool_kill9_embedded)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "selftest", "--words", "65536", "--repeat", "1000000", NULL};
    tm3test_child_start(&c, argv, 0);
    child_await_output(&c, "selftest: 4 chips", 5.0);
    pid_t desc[16];
    int n = tm3test_descendants(c.pid, desc, 16);
    if (n < 5) TM3_FAIL("expected the board and 4 chips under tm3, found %d processes", n);
    CHECK(kill(c.pid, SIGKILL) == 0);
    child_must_exit(&c, 2.0, "tm3 after kill -9");
    CHECK(WIFSIGNALED(c.status) && WTERMSIG(c.status) == SIGKILL);
    pids_gone(desc, n, 2.0);
}

/* Fixed-seed random bytes. */
static void fill_random(uint8_t *p, size_t n, uint64_t seed)
{
    uint64_t s = seed;
    for (size_t i = 0; i < n; i++) {
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        p[i] = (uint8_t)(s >> 56);
    }
}

/* DMA round trip through the library: random 2 MiB per chip, bit-exact; plus
 * the zero-copy window, an odd window size and odd ranges, and register checks. */
TM3_TEST(tool_dma_roundtrip)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), 10000, err, sizeof err);
    if (!d) TM3_FAIL("open_embedded: %s", err);
    pid_t board = tm3drv_board_pid(d);
    CHECK(board > 0);
    size_t n = TM3_SRAM_BYTES;
    uint8_t *src = malloc(n), *dst = malloc(n);
    CHECK(src && dst);
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        fill_random(src, n, 0x1234 + c);
        memset(dst, 0, n);
        if (tm3drv_dma_write(d, c, 0, src, n)) TM3_FAIL("dma_write chip %u: %s", c, tm3drv_errmsg(d));
        if (tm3drv_dma_read(d, c, 0, dst, n)) TM3_FAIL("dma_read chip %u: %s", c, tm3drv_errmsg(d));
        CHECK(memcmp(src, dst, n) == 0);
    }
    /* Each chip still holds its own data (no cross-talk). */
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        fill_random(src, n, 0x1234 + c);
        if (tm3drv_dma_read(d, c, 0, dst, n)) TM3_FAIL("dma_read chip %u: %s", c, tm3drv_errmsg(d));
        CHECK(memcmp(src, dst, n) == 0);
    }
    /* Odd window size: chunks that do not divide the transfer; unaligned ranges. */
    CHECK_EQ_I64(tm3drv_set_window_size(d, 768 * 1024 + 13), 0);
    fill_random(src, n, 99);
    if (tm3drv_dma_write(d, 1, 12345, src, 1000001)) TM3_FAIL("odd dma_write: %s", tm3drv_errmsg(d));
    memset(dst, 0, n);
    if (tm3drv_dma_read(d, 1, 12345, dst, 1000001)) TM3_FAIL("odd dma_read: %s", tm3drv_errmsg(d));
    CHECK(memcmp(src, dst, 1000001) == 0);
    /* Zero-copy: the window itself, whole SRAM. */
    CHECK_EQ_I64(tm3drv_set_window_size(d, n), 0);
    void *w;
    size_t wn;
    CHECK_EQ_I64(tm3drv_window(d, &w, &wn), 0);
    CHECK_EQ_U64(wn, n);
    fill_random(w, n, 7);
    memcpy(src, w, n);
    if (tm3drv_dma_to_sram(d, 3, 0, 0, n)) TM3_FAIL("dma_to_sram: %s", tm3drv_errmsg(d));
    memset(w, 0, n);
    if (tm3drv_dma_from_sram(d, 3, 0, 0, n)) TM3_FAIL("dma_from_sram: %s", tm3drv_errmsg(d));
    CHECK(memcmp(src, w, n) == 0);
    /* A buffer inside the window is moved in place. */
    memset(dst, 0, n);
    if (tm3drv_dma_read(d, 3, 4096, (uint8_t *)w + 8192, 65536)) TM3_FAIL("in-place read: %s", tm3drv_errmsg(d));
    CHECK(memcmp((uint8_t *)w + 8192, src + 4096, 65536) == 0);
    /* Range checks are made before anything moves. */
    CHECK_EQ_I64(tm3drv_dma_write(d, 0, 1, src, n), TM3DRV_E_USAGE);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "outside");
    CHECK_EQ_I64(tm3drv_dma_write(d, 4, 0, src, 16), TM3DRV_E_USAGE);

    /* Registers: width checks, board statuses as messages, SCRATCH round trip. */
    uint32_t v32;
    uint64_t v64;
    CHECK_EQ_I64(tm3drv_read32(d, TM3_REG_CYCLE, &v32), TM3DRV_E_USAGE);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "CYCLE");
    CHECK_EQ_I64(tm3drv_read64(d, TM3_REG_CYCLE, &v64), 0);
    CHECK(v64 > 0); /* the transfers advanced it */
    CHECK_EQ_I64(tm3drv_read32(d, 0x1c, &v32), -TM3_E_REG_OFFSET);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "no register at offset");
    CHECK_EQ_I64(tm3drv_write32(d, TM3_REG_ID, 1), -TM3_E_REG_ACCESS);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "read-only");
    CHECK_EQ_I64(tm3drv_write32(d, TM3_REG_SCRATCH, 0xdeadbeef), 0);
    CHECK_EQ_I64(tm3drv_read32(d, TM3_REG_SCRATCH, &v32), 0);
    CHECK_EQ_U64(v32, 0xdeadbeef);
    CHECK_EQ_I64(tm3drv_check_chips(d), 0);

    CHECK_EQ_I64(tm3drv_close(d), 0);
    pids_gone(&board, 1, 1.0);
    free(src);
    free(dst);
}

/* A chip killed under the library: waits fail naming it, with the pid and signal. */
TM3_TEST(tool_driver_chip_death)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), 10000, err, sizeof err);
    if (!d) TM3_FAIL("open_embedded: %s", err);
    struct tm3_chip_info ci;
    CHECK_EQ_I64(tm3drv_chip_info(d, 1, &ci), 0);
    CHECK(ci.pid > 0);
    CHECK(kill((pid_t)ci.pid, SIGKILL) == 0);
    uint32_t st = 0;
    CHECK_EQ_I64(tm3drv_wait_irq(d, TM3_IRQ_RUN_DONE, 2000, &st), TM3DRV_E_CHIP);
    char want[64];
    snprintf(want, sizeof want, "chip 1 died (process %u killed by signal 9)", ci.pid);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), want);
    CHECK_EQ_I64(tm3drv_check_chips(d), TM3DRV_E_CHIP);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "chip 1 died");
    uint8_t buf[64] = {0};
    CHECK_EQ_I64(tm3drv_dma_write(d, 1, 0, buf, sizeof buf), TM3DRV_E_CHIP);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "chip 1 died");
    /* Reset respawns it; then all is well again. */
    CHECK_EQ_I64(tm3drv_reset_chip(d, 1), 0);
    CHECK_EQ_I64(tm3drv_check_chips(d), 0);
    CHECK_EQ_I64(tm3drv_dma_write(d, 1, 0, buf, sizeof buf), 0);
    CHECK_EQ_I64(tm3drv_close(d), 0);
}

/* tm3 selftest passes (default and 65536 words). */
TM3_TEST(tool_selftest)
{
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "selftest", NULL};
    int rc = run(&c, 20, argv);
    if (rc != 0) TM3_FAIL("tm3 selftest exited %d: %s %s", rc, c.obuf, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "selftest: PASS");
    CHECK_STR_CONTAINS(c.obuf, " cycles");
    CHECK_EQ_I64(count_str(c.obuf, " ok\n"), 4);
    char *argv2[] = {(char *)tm3test_bin_path("tm3"), "--timeout", "20", "selftest", "--words", "65536", NULL};
    rc = run(&c, 30, argv2);
    if (rc != 0) TM3_FAIL("tm3 selftest --words 65536 exited %d: %s %s", rc, c.obuf, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "selftest: PASS");
}

/* Usage errors exit 2 with a message; help names every command and option. */
TM3_TEST(tool_bad_usage)
{
    static const struct { const char *args[4]; const char *msg; } cases[] = {
        {{"frobnicate"}, "unknown command 'frobnicate'"},
        {{"--bogus", "info"}, "unknown option '--bogus'"},
        {{"info", "--bogus"}, "unknown argument '--bogus'"},
        {{"selftest", "--words", "0"}, "--words '0'"},
        {{"selftest", "--words", "65537"}, "--words '65537'"},
        {{"selftest", "--words"}, "--words needs a number"},
        {{"--timeout", "soon", "info"}, "--timeout 'soon'"},
        {{"--board"}, "--board needs a socket path"},
        {{NULL}, "no command given"},
    };
    struct tm3test_child c;
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        char *argv[8] = {(char *)tm3test_bin_path("tm3")};
        int k = 1;
        for (int j = 0; j < 4 && cases[i].args[j]; j++) argv[k++] = (char *)cases[i].args[j];
        argv[k] = NULL;
        int rc = run(&c, 5, argv);
        if (rc != 2) TM3_FAIL("case %zu (%s): exit %d, stderr %s", i, cases[i].msg, rc, c.ebuf);
        CHECK_STR_CONTAINS(c.ebuf, cases[i].msg);
    }
    char *help[] = {(char *)tm3test_bin_path("tm3"), "--help", NULL};
    CHECK_EQ_I64(run(&c, 5, help), 0);
    static const char *const words[] = {"--board SOCKET", "--timeout SEC", "info [--json]", "selftest [--words N]",
                                        "--repeat", "compile FILE [--json]", "help", "TM3EMU", "exit status"};
    for (size_t i = 0; i < sizeof words / sizeof words[0]; i++) CHECK_STR_CONTAINS(c.obuf, words[i]);
    char *help2[] = {(char *)tm3test_bin_path("tm3"), "help", NULL};
    CHECK_EQ_I64(run(&c, 5, help2), 0);
    CHECK_STR_CONTAINS(c.obuf, "usage: tm3");
    /* Board errors are exit 1 with the reason. */
    char nosock[300];
    snprintf(nosock, sizeof nosock, "%s/none.sock", tm3test_tmpdir());
    char *noboard[] = {(char *)tm3test_bin_path("tm3"), "--board", nosock, "info", NULL};
    CHECK_EQ_I64(run(&c, 5, noboard), 1);
    CHECK_STR_CONTAINS(c.ebuf, "cannot connect to board");
    CHECK_STR_CONTAINS(c.ebuf, "none.sock");
    setenv("TM3EMU", "/nonexistent/tm3emu", 1);
    char *info[] = {(char *)tm3test_bin_path("tm3"), "info", NULL};
    CHECK_EQ_I64(run(&c, 5, info), 1);
    CHECK_STR_CONTAINS(c.ebuf, "/nonexistent/tm3emu");
    /* compile needs no board: it must not try to start one (nor use --board). */
    char *comp[] = {(char *)tm3test_bin_path("tm3"), "--board", nosock, "compile", "--help", NULL};
    run(&c, 5, comp);
    CHECK(!strstr(c.ebuf, "/nonexistent/tm3emu") && !strstr(c.ebuf, "cannot connect"));
    CHECK(!strstr(c.ebuf, "not built in"));
    unsetenv("TM3EMU");
}

/* Rough edges of the tools (issue 15): exit statuses, messages that name things once
 * and say which part of an argument is wrong, the synopsis in tm3 --help.  No board. */
TM3_TEST(tool_cli_messages)
{
    struct tm3test_child c;
    /* compile without a FILE is a usage error: exit 2 and the usage. */
    char *comp[] = {(char *)tm3test_bin_path("tm3"), "compile", NULL};
    CHECK_EQ_I64(run(&c, 5, comp), 2);
    CHECK_STR_CONTAINS(c.ebuf, "no FILE given");
    CHECK_STR_CONTAINS(c.ebuf, "usage: tm3 compile FILE");
    /* trace summary of a missing file names the file once. */
    char missing[400];
    snprintf(missing, sizeof missing, "%s/missing.pcap", tm3test_tmpdir());
    char *trace[] = {(char *)tm3test_bin_path("tm3"), "trace", "summary", missing, NULL};
    CHECK_EQ_I64(run(&c, 5, trace), 1);
    CHECK_STR_CONTAINS(c.ebuf, "missing.pcap");
    CHECK_EQ_I64(count_str(c.ebuf, "missing.pcap"), 1);
    /* The render synopsis of tm3 --help carries the options tm3 render --help has. */
    char *help[] = {(char *)tm3test_bin_path("tm3"), "--help", NULL};
    CHECK_EQ_I64(run(&c, 5, help), 0);
    static const char *const syn[] = {"[--dir-bits N]", "[--div-bits N]", "[--link-latency N]", "[--quantum N]",
                                      "[--fidelity cycle|fast|untimed|auto]", "[--leaf-target N]",
                                      "[--rounding crack-free|per-triangle]"};
    for (size_t i = 0; i < sizeof syn / sizeof syn[0]; i++) CHECK_STR_CONTAINS(c.obuf, syn[i]);
    char *rhelp[] = {(char *)tm3test_bin_path("tm3"), "render", "--help", NULL};
    CHECK_EQ_I64(run(&c, 5, rhelp), 0);
    static const char *const opt[] = {"--dir-bits N", "--div-bits N", "--link-latency N", "--quantum N",
                                      "--fidelity cycle|fast|untimed|auto", "--leaf-target N",
                                      "--rounding crack-free|per-triangle", "--watertight"};
    for (size_t i = 0; i < sizeof opt / sizeof opt[0]; i++) CHECK_STR_CONTAINS(c.obuf, opt[i]);
    /* A camera component that is not a finite number is named (render and export-pov). */
    static const struct { const char *cam, *msg; } cams[] = {
        {"nan,0,0:0,0,1", "EYE's x component 'nan' is not a finite number"},
        {"0,0,0:0,inf,1", "LOOK's y component 'inf' is not a finite number"},
        {"0,0,5:0,0,0:45:0,1,1e999", "UP's z component '1e999' is not a finite number"},
        {"0,0,5:0,0,0:nan", "FOV 'nan' is not a finite number"},
    };
    for (size_t i = 0; i < sizeof cams / sizeof cams[0]; i++) {
        for (int cmd = 0; cmd < 2; cmd++) {
            char pov[400];
            snprintf(pov, sizeof pov, "%s/cam.pov", tm3test_tmpdir());
            char *r[] = {(char *)tm3test_bin_path("tm3"), "render", "sphere", "--camera", (char *)cams[i].cam, NULL};
            char *x[] = {(char *)tm3test_bin_path("tm3"), "export-pov", "sphere", "-o", pov, "--camera", (char *)cams[i].cam, NULL};
            int rc = run(&c, 5, cmd ? x : r);
            if (rc != 2) TM3_FAIL("%s --camera %s: exit %d, stderr %s", cmd ? "export-pov" : "render", cams[i].cam, rc,
                                  c.ebuf);
            CHECK_STR_CONTAINS(c.ebuf, cams[i].msg);
        }
    }
    /* export-pov states both fields of view; the POV-Ray angle is the horizontal one. */
    char pov[400];
    snprintf(pov, sizeof pov, "%s/fov.pov", tm3test_tmpdir());
    char *exp[] = {(char *)tm3test_bin_path("tm3"), "export-pov", "sphere", "-o", pov, "-W", "64", "-H", "32", "--camera",
                   "0,-5,0:0,0,0:45", NULL};
    int rc = run(&c, 10, exp);
    if (rc != 0) TM3_FAIL("export-pov exited %d: %s", rc, c.ebuf);
    /* 2 atan(2 tan 22.5 deg) = 79.2785 deg horizontal for a 2:1 image */
    CHECK_STR_CONTAINS(c.obuf, "field of view 45 deg vertical, 79.2785 deg horizontal (the POV-Ray angle)");
    unlink(pov);
}

/* tm3emu --fd on a descriptor that is not an open socket: an error naming it, exit 2. */
TM3_TEST(tool_emu_bad_fd)
{
    struct tm3test_child c;
    char *closed[] = {(char *)tm3test_bin_path("tm3emu"), "--fd", "99", NULL};
    CHECK_EQ_I64(run(&c, 5, closed), 2);
    CHECK_STR_CONTAINS(c.ebuf, "--fd 99");
    CHECK_STR_CONTAINS(c.ebuf, "not an open file descriptor");
    /* An open fd that is not a socket: the child inherits our fd 0 (checked only
     * when it is not a socket here). */
    struct stat st;
    if (fstat(0, &st) == 0 && !S_ISSOCK(st.st_mode)) {
        char *notsock[] = {(char *)tm3test_bin_path("tm3emu"), "--fd", "0", NULL};
        CHECK_EQ_I64(run(&c, 5, notsock), 2);
        CHECK_STR_CONTAINS(c.ebuf, "--fd 0: not a socket");
    }
    char *help[] = {(char *)tm3test_bin_path("tm3emu"), "--help", NULL};
    CHECK_EQ_I64(run(&c, 5, help), 0);
    CHECK_STR_CONTAINS(c.obuf, "Exit status:");
}

/* tm3-conformance against a socket nobody serves: one error, no cases run, exit 1. */
TM3_TEST(tool_conformance_no_board)
{
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("tm3-conformance"), "--board", "/nonexistent", NULL};
    CHECK_EQ_I64(run(&c, 10, argv), 1);
    CHECK_STR_CONTAINS(c.ebuf, "cannot connect to /nonexistent: No such file or directory");
    CHECK_EQ_I64(count_str(c.ebuf, "cannot connect"), 1);
    CHECK(!strstr(c.obuf, "FAIL") && !strstr(c.obuf, "ok   ") && !strstr(c.obuf, "passed"));
}

/* ---- the driver against a fake board on a socketpair ------------------------------- */

/* Fake board: reads one frame, then acts per mode; exits when the host closes. */
static void fake_board(int fd, int mode)
{
    uint8_t buf[4096];
    ssize_t n = read(fd, buf, sizeof buf);
    if (n < 16) _exit(0);
    struct tm3_msg_hdr h;
    tm3_hdr_decode(buf, &h);
    uint8_t out[64];
    struct tm3_msg_hdr r = {.size = 32, .id = h.id, .command = h.command, .flags = TM3_MSGF_REPLY};
    if (mode == 0) { /* never answer */
        while (read(fd, buf, sizeof buf) > 0) {}
        _exit(0);
    } else if (mode == 1) { /* a version-2 board */
        r.status = TM3_E_VERSION;
        tm3_hdr_encode(out, &r);
        memset(out + 16, 0, 16);
        tm3_put_le16(out + 16, 2);
        tm3_put_le16(out + 18, 3);
    } else { /* a reply of the wrong size for VERSION */
        r.size = 24;
        tm3_hdr_encode(out, &r);
        memset(out + 16, 0, 8);
    }
    if (write(fd, out, r.size) != (ssize_t)r.size) _exit(1);
    while (read(fd, buf, sizeof buf) > 0) {}
    _exit(0);
}

/* Open against a fake board in mode; returns the error message, checks the code. */
static void fake_case(int mode, int timeout_ms, const char *want, double max_s)
{
    int sv[2];
    CHECK(socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) == 0);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        close(sv[0]);
        fake_board(sv[1], mode);
    }
    close(sv[1]);
    char err[256] = "";
    double t0 = tm3test_now_s();
    tm3drv *d = tm3drv_open_fd(sv[0], timeout_ms, err, sizeof err);
    double dt = tm3test_now_s() - t0;
    CHECK(d == NULL);
    CHECK_STR_CONTAINS(err, want);
    if (dt > max_s) TM3_FAIL("open took %.2f s, more than %.2f", dt, max_s);
    int st;
    CHECK(waitpid(pid, &st, 0) == pid);
}

TM3_TEST(tool_driver_fake_board)
{
    fake_case(0, 200, "did not answer VERSION within 200 ms", 1.0);
    fake_case(1, 2000, "board speaks 2.3, this driver speaks 1.0", 1.0);
    fake_case(2, 2000, "8 payload bytes, expected 16", 1.0);
}

/* docs/examples/render_library.c, built as build/example-render: a program outside
 * the CLI renders through the libraries alone, bit-exact with the host reference
 * (it says how many pixels differ and exits 1 if any do), and writes its PGM. */
TM3_TEST(example_render_library)
{
    const char *out = tm3test_tmp_path("example.pgm");
    struct tm3test_child c;
    char *argv[] = {(char *)tm3test_bin_path("example-render"), "sphere", "32", (char *)out, NULL};
    int code = run(&c, 60, argv);
    if (code != 0) TM3_FAIL("example-render exited %d; stdout: %s stderr: %s", code, c.obuf, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "sphere 32x32: ");
    CHECK_STR_CONTAINS(c.obuf, ", 0 differ from the host reference");
    FILE *f = fopen(out, "rb");
    CHECK(f != NULL);
    char magic[3] = {0};
    unsigned w = 0, h = 0, maxv = 0;
    CHECK(fscanf(f, "%2s %u %u %u", magic, &w, &h, &maxv) == 4);
    fgetc(f);
    unsigned lit = 0;
    for (int i = 0, ch; i < 32 * 32 && (ch = fgetc(f)) != EOF; i++) lit += ch != 0;
    fclose(f);
    CHECK(!strcmp(magic, "P5") && w == 32 && h == 32 && maxv == 255);
    CHECK(lit > 0 && lit < 32 * 32);
    /* a bad size is a usage error */
    char *bad[] = {(char *)tm3test_bin_path("example-render"), "sphere", "0", NULL};
    CHECK(run(&c, 10, bad) == 2);
    CHECK_STR_CONTAINS(c.ebuf, "usage:");
}
