/*
 * test_usb.c - the board over the USB binding (docs/protocol.md §10): a standing
 * tm3emu presented as USB device 1d50:6140 by tm3-usbdev under umockdev, driven
 * through libusb by tm3 and the driver.  A render over USB must be bit-exact with
 * the socket render; an unplug in the middle of DMA must fail at once naming the
 * board; a second host gets the busy error; no board gives "no TM3a board found"
 * and exit 1; the conformance suite passes over USB as many cases as over the
 * socket (the fd cases as the binding's counterparts).
 * Tests that need the driver inside the testbed run this binary again
 * under tm3-usbdev with TM3_USB_INNER set (the inner half of the same test).
 */
#include "tm3test.h"

#include <errno.h>
#include <sys/wait.h>
#include <time.h>

#include "tm3drv.h"

/* Run a shell command, its stdout and stderr into <tmpdir>/NAME; exit status
 * (-1 if it did not exit). */
static int sh(const char *name, const char *cmd)
{
    char full[4096];
    snprintf(full, sizeof full, "%s > %s/%s 2>&1", cmd, tm3test_tmpdir(), name);
    int st = system(full);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

/* The contents of <tmpdir>/NAME (static buffer, NUL-terminated). */
static const char *slurp(const char *name)
{
    static char buf[16384];
    char path[512];
    snprintf(path, sizeof path, "%s/%s", tm3test_tmpdir(), name);
    FILE *f = fopen(path, "rb");
    size_t n = f ? fread(buf, 1, sizeof buf - 1, f) : 0;
    if (f) fclose(f);
    buf[n] = 0;
    return buf;
}

/* Run this test's inner half under tm3-usbdev on the board at sock (extra: bridge
 * options); the inner half must pass. */
static void run_inner(const char *test, const char *sock, const char *extra)
{
    char self[512], cmd[2048];
    ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
    CHECK(n > 0);
    self[n] = 0;
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s %s -- env TM3_USB_INNER=1 %s --bin %s -v %s",
             tm3test_bindir(), sock, extra, self, tm3test_bindir(), test);
    int rc = sh("inner.txt", cmd);
    if (rc != 0) TM3_FAIL("inner half of %s under tm3-usbdev failed (exit %d):\n%s", test, rc, slurp("inner.txt"));
}

/* The same render over the socket and over USB: identical image bytes. */
TM3_TEST(usb_render_bit_exact)
{
    char sock[300], cmd[2048];
    int pid = tm3test_board_start("board.sock", sock, sizeof sock);
    const char *b = tm3test_bindir(), *t = tm3test_tmpdir();
    snprintf(cmd, sizeof cmd, "%s/tm3 --board %s render sphere -W 48 -H 40 -o %s/sock.png", b, sock, t);
    if (sh("sock.txt", cmd) != 0) TM3_FAIL("render over the socket failed:\n%s", slurp("sock.txt"));
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s/tm3 --board usb render sphere -W 48 -H 40 -o %s/usb.png",
             b, sock, b, t);
    if (sh("usb.txt", cmd) != 0) TM3_FAIL("render over USB failed:\n%s", slurp("usb.txt"));
    snprintf(cmd, sizeof cmd, "cmp %s/sock.png %s/usb.png", t, t);
    if (sh("cmp.txt", cmd) != 0) TM3_FAIL("USB and socket images differ: %s", slurp("cmp.txt"));
    /* and info names the board it reached */
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s --serial T3-42 -- %s/tm3 --board usb:1d50:6140:T3-42 info",
             b, sock, b);
    CHECK(sh("info.txt", cmd) == 0);
    CHECK_STR_CONTAINS(slurp("info.txt"), "TM3a (ID 0x544d3361)");
    CHECK_EQ_I64(tm3test_board_stop(pid), 0);
}

/* No board on the bus, or none with that VID:PID or serial: one message, exit 1. */
TM3_TEST(usb_no_board)
{
    char sock[300], cmd[2048];
    const char *b = tm3test_bindir();
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --no-device -- %s/tm3 --board usb info", b, b);
    CHECK_EQ_I64(sh("none.txt", cmd), 1);
    CHECK_STR_CONTAINS(slurp("none.txt"), "tm3: no TM3a board found");
    int pid = tm3test_board_start("board.sock", sock, sizeof sock);
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s/tm3 --board usb:1d50:6141 info", b, sock, b);
    CHECK_EQ_I64(sh("pid.txt", cmd), 1);
    CHECK_STR_CONTAINS(slurp("pid.txt"), "no TM3a board found (looked for USB 1d50:6141");
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s/tm3 --board usb:1d50:6140:NOPE info", b, sock, b);
    CHECK_EQ_I64(sh("serial.txt", cmd), 1);
    CHECK_STR_CONTAINS(slurp("serial.txt"), "no TM3a board found (looked for USB 1d50:6140 serial NOPE");
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s/tm3 --board usb:zz info", b, sock, b);
    CHECK_EQ_I64(sh("spec.txt", cmd), 1);
    CHECK_STR_CONTAINS(slurp("spec.txt"), "bad USB board 'usb:zz'");
    CHECK_EQ_I64(tm3test_board_stop(pid), 0);
}

/* While one host holds the USB board, a second host process gets the busy error;
 * once the first lets go, the second gets in. */
TM3_TEST(usb_second_host_busy)
{
    if (!getenv("TM3_USB_INNER")) {
        char sock[300];
        int pid = tm3test_board_start("board.sock", sock, sizeof sock);
        run_inner("usb_second_host_busy", sock, "");
        CHECK_EQ_I64(tm3test_board_stop(pid), 0);
        return;
    }
    char err[256], cmd[1024];
    tm3drv *d = tm3drv_open("usb", 5000, err, sizeof err);
    if (!d) TM3_FAIL("first host: %s", err);
    uint32_t id = 0;
    CHECK(tm3drv_read32(d, TM3_REG_ID, &id) == 0 && id == TM3_BOARD_ID);
    snprintf(cmd, sizeof cmd, "%s/tm3 --board usb info", tm3test_bindir());
    CHECK_EQ_I64(sh("second.txt", cmd), 1);
    CHECK_STR_CONTAINS(slurp("second.txt"), "usb board 1d50:6140 serial TM3A-EMU-0001 is busy: another host holds it");
    CHECK(tm3drv_read32(d, TM3_REG_ID, &id) == 0 && id == TM3_BOARD_ID); /* the first is undisturbed */
    CHECK_EQ_I64(tm3drv_close(d), 0);
    CHECK_EQ_I64(sh("third.txt", cmd), 0);
}

/* The device vanishes while a 2 MiB DMA write moves its window bytes: the write
 * fails at once (no hang) with a message naming the board, and so does the next
 * call; the board itself is fine afterwards. */
TM3_TEST(usb_unplug_mid_dma)
{
    if (!getenv("TM3_USB_INNER")) {
        char sock[300], cmd[1024];
        int pid = tm3test_board_start("board.sock", sock, sizeof sock);
        run_inner("usb_unplug_mid_dma", sock, "--unplug-after 600000");
        CHECK_STR_CONTAINS(slurp("inner.txt"), "tm3-usbdev: unplugging the device after 524288 data bytes");
        snprintf(cmd, sizeof cmd, "%s/tm3 --board %s info", tm3test_bindir(), sock);
        CHECK_EQ_I64(sh("after.txt", cmd), 0);
        CHECK_EQ_I64(tm3test_board_stop(pid), 0);
        return;
    }
    char err[256];
    tm3drv *d = tm3drv_open("usb", 5000, err, sizeof err);
    if (!d) TM3_FAIL("open: %s", err);
    CHECK(tm3drv_set_window_size(d, 256 * 1024) == 0);
    size_t n = 2u << 20;
    uint8_t *buf = malloc(n);
    CHECK(buf);
    for (size_t i = 0; i < n; i++) buf[i] = (uint8_t)(i * 7 + 1);
    double t0 = tm3test_now_s();
    int rc = tm3drv_dma_write(d, 1, 0, buf, n);
    double dt = tm3test_now_s() - t0;
    fprintf(stderr, "dma_write after unplug: rc %d in %.3f s: %s\n", rc, dt, tm3drv_errmsg(d));
    CHECK_EQ_I64(rc, TM3DRV_E_CLOSED);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "DMA to chip 1 SRAM 0x80000 (262144 bytes): usb board 1d50:6140 serial "
                                         "TM3A-EMU-0001 disconnected during DMA window bytes to the device");
    CHECK(dt < 3.0);
    uint32_t id;
    t0 = tm3test_now_s();
    CHECK_EQ_I64(tm3drv_read32(d, TM3_REG_ID, &id), TM3DRV_E_CLOSED);
    CHECK(tm3test_now_s() - t0 < 1.0);
    tm3drv_close(d);
    free(buf);
}

/* The conformance suite over USB: the same number of cases pass as over the
 * socket against the same kind of fresh board, none is left out, and the three
 * that test fds run as the binding's counterparts (docs/protocol.md §10). */
/* The suite over USB against boards whose chips share processes (all four in one; a
 * two-process split), both at once (each run mostly waits on the emulated bus): every
 * case passes. */
TM3_TEST(usb_conformance_placed)
{
    static const char *const placements[] = {"one", "0,1,1,0"};
    enum { N = sizeof placements / sizeof placements[0] };
    const char *b = tm3test_bindir(), *t = tm3test_tmpdir();
    int board[N];
    pid_t run[N];
    for (size_t k = 0; k < N; k++) {
        char sock[300], name[32], cmd[2048];
        const char *extra[] = {"--placement", placements[k], NULL};
        snprintf(name, sizeof name, "usbp%zu.sock", k);
        board[k] = tm3test_board_start_args(name, extra, sock, sizeof sock);
        snprintf(cmd, sizeof cmd,
                 "%s/tm3-usbdev --socket %s -- %s/tm3-conformance --board usb --board-pid %d > %s/usbp%zu-conf.txt 2>/dev/null",
                 b, sock, b, board[k], t, k);
        fflush(NULL);
        run[k] = fork();
        CHECK(run[k] >= 0);
        if (run[k] == 0) {
            int rc = system(cmd);
            _exit(WIFEXITED(rc) ? WEXITSTATUS(rc) : 127);
        }
    }
    for (size_t k = 0; k < N; k++) {
        int st;
        CHECK(waitpid(run[k], &st, 0) == run[k]);
        CHECK_EQ_I64(tm3test_board_stop(board[k]), 0);
        char path[512], line[512];
        snprintf(path, sizeof path, "%s/usbp%zu-conf.txt", t, k);
        FILE *f = fopen(path, "r");
        CHECK(f);
        int passed = -1, failed = -1, skipped = -1;
        while (fgets(line, sizeof line, f)) {
            if (!strncmp(line, "FAIL", 4)) fprintf(stderr, "%s: %s", placements[k], line);
            sscanf(line, "%d passed, %d failed, %d skipped", &passed, &failed, &skipped);
        }
        fclose(f);
        int rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
        if (rc != 0 || failed != 0 || passed < 50)
            TM3_FAIL("tm3-conformance over USB on --placement %s: exit %d, %d passed, %d failed", placements[k], rc,
                     passed, failed);
        printf("%s over USB: %d passed, %d skipped\n", placements[k], passed, skipped);
    }
}

TM3_TEST(usb_conformance)
{
    char sock[300], cmd[2048];
    const char *b = tm3test_bindir(), *t = tm3test_tmpdir();
    int pid = tm3test_board_start("sock.sock", sock, sizeof sock);
    snprintf(cmd, sizeof cmd, "%s/tm3-conformance --board %s > %s/sock-conf.txt 2>/dev/null", b, sock, t);
    CHECK(system(cmd) == 0);
    CHECK_EQ_I64(tm3test_board_stop(pid), 0);
    pid = tm3test_board_start("usb.sock", sock, sizeof sock);
    snprintf(cmd, sizeof cmd,
             "%s/tm3-usbdev --socket %s -- %s/tm3-conformance --board usb --board-pid %d > %s/usb-conf.txt 2>/dev/null",
             b, sock, b, pid, t);
    int rc = system(cmd);
    CHECK_EQ_I64(tm3test_board_stop(pid), 0);
    char path[512], line[512];
    int sp = -1, sf = -1, up = -1, uf = -1, ok_lines = 0, as_lines = 0, other_lines = 0;
    snprintf(path, sizeof path, "%s/sock-conf.txt", t);
    FILE *f = fopen(path, "r");
    CHECK(f);
    int ss = -1, us = -1;
    while (fgets(line, sizeof line, f)) sscanf(line, "%d passed, %d failed, %d skipped", &sp, &sf, &ss);
    fclose(f);
    snprintf(path, sizeof path, "%s/usb-conf.txt", t);
    f = fopen(path, "r");
    CHECK(f);
    while (fgets(line, sizeof line, f)) {
        if (!strncmp(line, "FAIL", 4)) fprintf(stderr, "%s", line);
        if (!strncmp(line, "ok   ", 5)) ok_lines++;
        if (!strncmp(line, "ok   ", 5) && strstr(line, " (over USB as usb_")) as_lines++;
        if (strncmp(line, "ok   ", 5) && strncmp(line, "skip ", 5) && strncmp(line, "FAIL", 4) && strncmp(line, "note", 4) &&
            !strstr(line, " passed, "))
            other_lines++; /* no n/a or any other verdict */
        sscanf(line, "%d passed, %d failed, %d skipped", &up, &uf, &us);
    }
    fclose(f);
    if (rc != 0) TM3_FAIL("tm3-conformance over USB exited %d (%d passed, %d failed)", rc, up, uf);
    CHECK(sp > 50 && sf == 0);
    CHECK_EQ_I64(uf, 0);
    CHECK_EQ_I64(up, sp);
    CHECK_EQ_I64(ok_lines, up);
    CHECK_EQ_I64(as_lines, 3); /* window_bad_fd, window_fd_placement, trace_sink */
    CHECK_EQ_I64(other_lines, 0);
    CHECK_EQ_I64(us, ss);
}

/* The device answers the standard requests a USB 2.0 device must (docs/protocol.md
 * §10 "Standard requests"): tm3-usbstd makes one libusb call per request (and per
 * refusal, a STALL), and lsusb -v, a plain libusb client, prints the device's
 * status, qualifier and every string it announces. */
TM3_TEST(usb_standard_requests)
{
    char sock[300], cmd[1024];
    int pid = tm3test_board_start("board.sock", sock, sizeof sock);
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- %s/tm3-usbstd", tm3test_bindir(), sock, tm3test_bindir());
    int rc = sh("std.txt", cmd);
    if (rc != 0) TM3_FAIL("tm3-usbstd under tm3-usbdev exited %d:\n%s", rc, slurp("std.txt"));
    CHECK_STR_CONTAINS(slurp("std.txt"), "\n0 failed");
    snprintf(cmd, sizeof cmd, "%s/tm3-usbdev --socket %s -- lsusb -v -d 1d50:6140", tm3test_bindir(), sock);
    rc = sh("lsusb.txt", cmd);
    const char *out = slurp("lsusb.txt");
    if (rc != 0) TM3_FAIL("lsusb -v under tm3-usbdev exited %d (usbutils installed? .ci/install-deps):\n%s", rc, out);
    CHECK(strstr(out, "cannot read") == NULL);
    CHECK_STR_CONTAINS(out, "iManufacturer           1 tm3rt");
    CHECK_STR_CONTAINS(out, "iProduct                2 TM3a ray tracer (emulated board over USB)");
    CHECK_STR_CONTAINS(out, "iSerial                 3 TM3A-EMU-0001");
    CHECK_STR_CONTAINS(out, "Device Qualifier (for other device speed):");
    CHECK_STR_CONTAINS(out, "Device Status:     0x0000");
    CHECK_EQ_I64(tm3test_board_stop(pid), 0);
}
