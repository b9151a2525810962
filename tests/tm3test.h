/*
 * tm3test.h - the test harness every tm3rt test uses.  Tests are plain functions
 * listed once in tests/test_list.h; the runner (tests/runner.c) runs each in its
 * own child process under a timeout, as libuv's runner does, and prints
 * "N passed, N failed".  Assertions print the expression and both values.
 */
#ifndef TM3TEST_H
#define TM3TEST_H

#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* Directory holding the built binaries (tm3emu, tm3, tm3-conformance). */
const char *tm3test_bindir(void);
/* A fresh scratch directory for this test (removed by the runner afterwards). */
const char *tm3test_tmpdir(void);
/* bindir/name and tmpdir/name (eight rotating buffers each, so a call's result
 * lives through the next seven calls). */
const char *tm3test_bin_path(const char *name);
const char *tm3test_tmp_path(const char *name);
/* The repository's file rel (bindir/../rel, resolved; fails the test if the bin
 * directory cannot be), in the same kind of rotating buffers. */
const char *tm3test_repo_path(const char *rel);
/* Monotonic seconds, and a sleep of ms milliseconds. */
double tm3test_now_s(void);
void tm3test_sleep_ms(int ms);
/* Run a shell command line, its stdout (and whatever the command sends there) into
 * out, NUL-terminated; returns its exit status (128 if it did not exit). */
int tm3test_shell(const char *cmd, char *out, size_t outlen);

#define TM3_FAIL(...)                                                              \
    do {                                                                           \
        fprintf(stderr, "  FAIL %s:%d: ", __FILE__, __LINE__);                     \
        fprintf(stderr, __VA_ARGS__);                                              \
        fputc('\n', stderr);                                                       \
        fflush(NULL);                                                              \
        _exit(1); /* a forked test: no atexit handlers or library destructors */   \
    } while (0)

#define CHECK(expr)                                                                \
    do {                                                                           \
        if (!(expr)) TM3_FAIL("CHECK(%s)", #expr);                                 \
    } while (0)

#define CHECK_EQ_U64(a, b)                                                         \
    do {                                                                           \
        uint64_t a_ = (uint64_t)(a), b_ = (uint64_t)(b);                           \
        if (a_ != b_)                                                              \
            TM3_FAIL("%s == %s: %" PRIu64 " (0x%" PRIx64 ") != %" PRIu64          \
                     " (0x%" PRIx64 ")", #a, #b, a_, a_, b_, b_);                  \
    } while (0)

#define CHECK_EQ_I64(a, b)                                                         \
    do {                                                                           \
        int64_t a_ = (int64_t)(a), b_ = (int64_t)(b);                              \
        if (a_ != b_) TM3_FAIL("%s == %s: %" PRId64 " != %" PRId64, #a, #b, a_, b_); \
    } while (0)

#define CHECK_STR_CONTAINS(hay, needle)                                            \
    do {                                                                           \
        const char *h_ = (hay), *n_ = (needle);                                    \
        if (!h_ || !strstr(h_, n_))                                                \
            TM3_FAIL("%s contains \"%s\": got \"%s\"", #hay, n_, h_ ? h_ : "(null)"); \
    } while (0)

/* Shared helpers (tests/test_util.c). */
struct mesh;
struct tm3drv;
uint64_t tm3test_rng(uint64_t *s); /* splitmix64 */
double tm3test_unit(uint64_t *s);  /* uniform in [0, 1) */
/* n independent triangles around random points of the unit cube, each within a
 * cube of side size_min + size_span * U(0,1); fails the test on allocation failure. */
void tm3test_random_mesh(struct mesh *m, uint32_t n, uint64_t seed, double size_min, double size_span);
/* An embedded board from tm3test_bindir(); fails the test if it cannot start. */
struct tm3drv *tm3test_embedded(int timeout_ms);
/* A standing board: tm3emu --socket <tmpdir>/NAME, started and served before it
 * returns (sock gets the path); fails the test if it cannot start. */
int tm3test_board_start(const char *name, char *sock, size_t socklen);
/* SIGTERM a board tm3test_board_start started and reap it: its exit status, or
 * 128 + signal. */
int tm3test_board_stop(int pid);

#define TM3_TEST(name) void test_##name(void)

#define TEST_ENTRY(name, timeout_s) TM3_TEST(name);
#include "test_list.h"
#undef TEST_ENTRY

#endif
