/*
 * test_spine.c - tests of the board's own parts below the protocol: link wire
 * timing, link rings, and the window barrier across real processes (the same
 * agreed windows whatever the OS scheduling).
 */
#include "tm3test.h"

#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "link.h"

TM3_TEST(link_timing)
{
    struct fabric *f;
    int fd = fabric_create(4, 64, &f);
    CHECK(fd >= 0);
    struct link *l = fabric_link(f, 0, 1);
    uint64_t s, a;
    link_timing(l, 10, 64, &s, &a);
    CHECK_EQ_U64(s, 10);
    CHECK_EQ_U64(a, 14); /* one beat, then 4 cycles of latency */
    link_timing(l, 10, 65, &s, &a);
    CHECK_EQ_U64(a, 15); /* two beats */
    struct link_msg m = {.kind = 1, .bits = 128};
    CHECK(link_push(l, 10, &m) == 0);
    CHECK_EQ_U64(m.send_cycle, 10);
    CHECK_EQ_U64(m.arrive_cycle, 15);
    CHECK_EQ_U64(l->next_free, 12);
    /* A second message offered at 10 waits for the wires. */
    struct link_msg m2 = {.kind = 1, .bits = 1};
    CHECK(link_push(l, 10, &m2) == 0);
    CHECK_EQ_U64(m2.send_cycle, 12);
    CHECK_EQ_U64(m2.arrive_cycle, 16);
    CHECK_EQ_U64(l->busy_cycles, 3);
    fabric_detach(f);
    close(fd);
}

TM3_TEST(link_ring_fifo_and_full)
{
    struct fabric *f;
    int fd = fabric_create(2, 32, &f);
    CHECK(fd >= 0);
    struct link *l = fabric_link(f, 2, 3);
    CHECK_EQ_U64(link_peek(l), TM3_NEVER);
    for (unsigned i = 0; i < LINK_SLOTS; i++) {
        struct link_msg m = {.kind = (uint16_t)i, .bits = 32};
        CHECK(link_push(l, i, &m) == 0);
    }
    struct link_msg extra = {.bits = 32};
    CHECK(link_push(l, 0, &extra) == -1); /* full: refused, not overwritten */
    CHECK_EQ_U64(link_in_flight(l), LINK_SLOTS);
    for (unsigned i = 0; i < LINK_SLOTS; i++) {
        struct link_msg m;
        CHECK_EQ_U64(link_peek(l), i + 2);
        CHECK(link_pop(l, &m) == 0);
        CHECK_EQ_U64(m.kind, i);
        CHECK_EQ_U64(m.src, 2);
        CHECK_EQ_U64(m.dst, 3);
    }
    struct link_msg m;
    CHECK(link_pop(l, &m) == -1);
    fabric_detach(f);
    close(fd);
}

static uint64_t splitmix(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

/* Child i: propose a fixed schedule of events with random jitter; hash the windows. */
static void barrier_child(struct fabric *f, unsigned i, uint64_t jitter_seed, int out)
{
    uint64_t js = jitter_seed * 77 + i;
    uint64_t t = 0, h = 1469598103934665603ull, rounds = 0;
    for (;;) {
        /* Chip i has an event every (i + 2) * 3 cycles until cycle 3000. */
        uint64_t period = (i + 2) * 3, next = (t / period + 1) * period;
        if (next < t + f->quantum) next = ((t + f->quantum + period - 1) / period) * period;
        if (next > 3000) next = TM3_NEVER;
        if (splitmix(&js) % 4 == 0) usleep((useconds_t)(splitmix(&js) % 300));
        int aborted;
        t = fabric_barrier(f, i, next, &aborted);
        if (aborted) _exit(3);
        h = (h ^ t) * 1099511628211ull;
        rounds++;
        if (t == TM3_NEVER) break;
    }
    uint64_t msg[2] = {h, rounds};
    if (write(out, msg, sizeof msg) != (ssize_t)sizeof msg) _exit(4);
    _exit(0);
}

/* Same windows in every process, run after run, whatever the scheduling. */
TM3_TEST(barrier_deterministic_across_processes)
{
    uint64_t first_hash = 0, first_rounds = 0;
    for (uint64_t run = 0; run < 4; run++) {
        struct fabric *f;
        int fd = fabric_create(4, 64, &f);
        CHECK(fd >= 0);
        fabric_run_prepare(f, 0xf, 0);
        int p[2];
        CHECK(pipe(p) == 0);
        pid_t kids[4];
        for (unsigned i = 0; i < 4; i++) {
            kids[i] = fork();
            CHECK(kids[i] >= 0);
            if (kids[i] == 0) barrier_child(f, i, run, p[1]);
        }
        close(p[1]);
        for (unsigned i = 0; i < 4; i++) {
            uint64_t msg[2];
            CHECK(read(p[0], msg, sizeof msg) == (ssize_t)sizeof msg);
            if (run == 0 && i == 0) {
                first_hash = msg[0];
                first_rounds = msg[1];
            }
            CHECK_EQ_U64(msg[0], first_hash);
            CHECK_EQ_U64(msg[1], first_rounds);
        }
        for (unsigned i = 0; i < 4; i++) {
            int st;
            CHECK(waitpid(kids[i], &st, 0) == kids[i]);
            CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0);
        }
        close(p[0]);
        fabric_detach(f);
        close(fd);
    }
    /* Windows only where some chip has an event: far fewer than 3000 / quantum. */
    CHECK(first_rounds > 100 && first_rounds < 3000 / 4 + 2);
}

/* An abort releases every waiter promptly. */
TM3_TEST(barrier_abort_releases_waiters)
{
    struct fabric *f;
    int fd = fabric_create(4, 64, &f);
    CHECK(fd >= 0);
    fabric_run_prepare(f, 0x3, 0); /* chips 0 and 1; only 0 will arrive */
    pid_t k = fork();
    CHECK(k >= 0);
    if (k == 0) {
        int aborted = 0;
        uint64_t t = fabric_barrier(f, 0, 100, &aborted);
        _exit(aborted && t == TM3_NEVER ? 0 : 1);
    }
    usleep(50000);
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    fabric_abort(f);
    int st;
    CHECK(waitpid(k, &st, 0) == k);
    clock_gettime(CLOCK_MONOTONIC, &b);
    CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0);
    double dt = (double)(b.tv_sec - a.tv_sec) + (b.tv_nsec - a.tv_nsec) / 1e9;
    CHECK(dt < 0.5);
    fabric_detach(f);
    close(fd);
}
