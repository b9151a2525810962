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
/* Write len bytes of data to path (created or truncated); path.  Fails the test on any error. */
const char *tm3test_write_file(const char *path, const void *data, size_t len);
/* The text of a file up to 1 MiB, NUL-terminated, malloc'd (free it).  Fails the test if unreadable. */
char *tm3test_read_text(const char *path);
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
struct render_view;
struct scene_camera;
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

/* As tm3test_board_start, with the extra arguments (NULL-terminated, or NULL) after
 * --socket <tmpdir>/NAME. */
int tm3test_board_start_args(const char *name, const char *const *extra, char *sock, size_t socklen);
/* n small disjoint triangles on a line (triangle i at x = i); fails the test on
 * allocation failure. */
void tm3test_strip_mesh(struct mesh *m, uint32_t n);
/* The render view of a built-in scene's camera at w x h pixels. */
struct render_view tm3test_scene_view(const struct scene_camera *c, uint32_t w, uint32_t h);
/* Word i of chip's linktest data for seed: distinct per seed, chip and index. */
uint64_t tm3test_ring_word(uint64_t seed, unsigned chip, unsigned i);

/* State, parent and command name (comm may be NULL) of pid from /proc; 0, or -1 if
 * it is gone. */
int tm3test_proc_stat(pid_t pid, char *state, pid_t *ppid, char comm[64]);
/* Every live (not zombie) descendant of root, breadth first through /proc ppid
 * links, up to max into out; how many. */
int tm3test_descendants(pid_t root, pid_t *out, int max);

/* A call to the driver that must return 0; fails naming it and the driver's message. */
#define DRV_OK(d, call)                                                            \
    do {                                                                           \
        int rc_ = (call);                                                          \
        if (rc_ != 0) TM3_FAIL("%s: %d %s", #call, rc_, tm3drv_errmsg(d));        \
    } while (0)

/* Start argv (argv[0] a path) with its stdout on /dev/null; its pid. */
int tm3test_spawn_quiet(char *const argv[]);
/* A child process with its stdout and stderr on pipes (-1 once closed), read into
 * obuf and ebuf (NUL-terminated). */
struct tm3test_child {
    pid_t pid;
    int out, err;
    char obuf[65536], ebuf[65536];
    size_t olen, elen;
    int status; /* valid once exited */
    int exited;
};
/* Start argv (argv[0] a path) with its output on pipes; with die_with_test it is
 * killed if the test's process dies. */
void tm3test_child_start(struct tm3test_child *c, char *const argv[], int die_with_test);
/* Read whatever the pipes have, waiting at most ms. */
void tm3test_child_pump(struct tm3test_child *c, int ms);
/* Wait until the child exits and its pipes are drained, at most timeout_s; 1 if it
 * did (status in c->status), 0 on timeout (the child is left running). */
int tm3test_child_wait(struct tm3test_child *c, double timeout_s);
/* Exit code of an exited child, or 128 + signal. */
int tm3test_child_code(const struct tm3test_child *c);

#define TM3_TEST(name) void test_##name(void)

#define TEST_ENTRY(name, timeout_s) TM3_TEST(name);
#include "test_list.h"
#undef TEST_ENTRY

#endif
