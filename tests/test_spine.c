/*
 * test_spine.c - tests of the board's own parts below the protocol: link wire
 * timing, link rings, and the synchronisation of the chips across real processes
 * (the same events in the same order whatever the OS scheduling).
 */
#include "tm3test.h"

#include <sys/wait.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "chip.h"
#include "link.h"

/* A fabric of links of latency cycles and width bits (fabric_create); its descriptor. */
static int fabric_or_fail(uint32_t latency, uint32_t width_bits, struct fabric **f)
{
    int fd = fabric_create(latency, width_bits, f);
    CHECK(fd >= 0);
    return fd;
}

/* Detach from the fabric and close its descriptor. */
static void fabric_done(struct fabric *f, int fd)
{
    fabric_detach(f);
    close(fd);
}

TM3_TEST(link_timing)
{
    struct fabric *f;
    int fd = fabric_or_fail(4, 64, &f);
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
    fabric_done(f, fd);
}

TM3_TEST(link_ring_fifo_and_full)
{
    struct fabric *f;
    int fd = fabric_or_fail(2, 32, &f);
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
    fabric_done(f, fd);
}

/* ---- a small model of four chips on the synchronisation of link.h -------------
 * Chip i ticks every SYNC_PERIOD cycles (phase 7i) and sends a "ping" to chip
 * i + 1 at each tick; a chip answers some pings (chosen by a hash of the arrival)
 * with a "pong" SYNC_REPLY cycles after the arrival.  Lookahead: the next tick,
 * the earliest pending pong, and a reaction of SYNC_REPLY to the ping's sender.
 * Every event a chip handles goes into a hash; random sleeps move the OS
 * scheduling around, and the hash must not move. */
#define SYNC_PERIOD 50u
#define SYNC_TICKS 40u
#define SYNC_REPLY 3u
#define SYNC_MAXPEND 64u

struct sync_model {
    unsigned me, ticks;
    uint64_t pend_at[SYNC_MAXPEND];
    unsigned pend_to[SYNC_MAXPEND], npend;
    uint64_t hash, events, steps;
};

static uint64_t model_tick_at(const struct sync_model *m)
{
    return m->ticks < SYNC_TICKS ? 7u * m->me + (uint64_t)SYNC_PERIOD * m->ticks : TM3_NEVER;
}

static void model_note(struct sync_model *m, uint64_t t, uint64_t what)
{
    m->hash = (m->hash ^ t) * 1099511628211ull;
    m->hash = (m->hash ^ what) * 1099511628211ull;
    m->events++;
}

static void model_send(struct fabric *f, struct sync_model *m, unsigned dst, uint64_t t, uint16_t kind)
{
    struct link_msg msg = {.kind = kind, .bits = 64};
    memcpy(msg.payload, &t, 8);
    struct link *l = fabric_link(f, m->me, dst);
    uint64_t s, a;
    link_timing(l, t, 64, &s, &a);
    if (a < fabric_link_promise(f, m->me, dst)) _exit(5); /* the lookahead would be broken */
    if (link_push(l, t, &msg) != 0) _exit(6);
}

/* Process every event before h, in time order (arrivals, then pongs, then the tick). */
static void model_window(struct fabric *f, struct sync_model *m, uint64_t h)
{
    for (;;) {
        uint64_t ta = TM3_NEVER;
        unsigned src = TM3_NUM_CHIPS;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
            if (k == m->me) continue;
            uint64_t a = link_peek(fabric_link(f, k, m->me));
            if (a < ta) ta = a, src = k;
        }
        unsigned pi = 0;
        for (unsigned i = 1; i < m->npend; i++)
            if (m->pend_at[i] < m->pend_at[pi]) pi = i;
        uint64_t tp = m->npend ? m->pend_at[pi] : TM3_NEVER, tt = model_tick_at(m);
        if (ta < h && ta <= tp && ta <= tt) {
            struct link_msg msg;
            link_pop(fabric_link(f, src, m->me), &msg);
            model_note(m, ta, msg.kind * 16u + src);
            uint64_t x = ta * 31 + src;
            if (msg.kind == 1 && tm3test_rng(&x) % 3 == 0) {
                if (m->npend == SYNC_MAXPEND) _exit(7);
                m->pend_at[m->npend] = ta + SYNC_REPLY;
                m->pend_to[m->npend++] = src;
            }
        } else if (tp < h && tp <= tt) {
            model_note(m, tp, 100u + m->pend_to[pi]);
            model_send(f, m, m->pend_to[pi], tp, 2);
            m->pend_at[pi] = m->pend_at[--m->npend];
            m->pend_to[pi] = m->pend_to[m->npend];
        } else if (tt < h) {
            model_note(m, tt, 200u);
            model_send(f, m, (m->me + 1) % TM3_NUM_CHIPS, tt, 1);
            m->ticks++;
        } else {
            return;
        }
    }
}

static void model_child(struct fabric *f, unsigned me, uint64_t jitter_seed, int out)
{
    struct sync_model m = {.me = me, .hash = 1469598103934665603ull};
    uint64_t js = jitter_seed * 77 + me, t = 0;
    uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) react[k][d] = k == d && k != me ? SYNC_REPLY : LINK_NO_PATH;
    fabric_sync_join(f, me, react);
    struct sync_proc sp;
    sync_proc_init(&sp, f, me, 1u << me);
    sync_proc_begin(&sp, 1u << me, 0);
    for (;;) {
        struct sync_snapshot snap = {.time = t};
        unsigned next = (me + 1) % TM3_NUM_CHIPS;
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) snap.next_send[d] = d == next ? model_tick_at(&m) : TM3_NEVER;
        for (unsigned i = 0; i < m.npend; i++)
            if (m.pend_at[i] < snap.next_send[m.pend_to[i]]) snap.next_send[m.pend_to[i]] = m.pend_at[i];
        snap.next_event = TM3_NEVER;
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++)
            if (snap.next_send[d] < snap.next_event) snap.next_event = snap.next_send[d];
        if (tm3test_rng(&js) % 4 == 0) usleep((useconds_t)(tm3test_rng(&js) % 300));
        uint64_t h;
        enum sync_status st = sync_proc_step(&sp, me, &snap, &h);
        if (st == SYNC_ABORTED) _exit(3);
        if (st == SYNC_OVER) break;
        if (h <= t) _exit(8); /* a horizon never goes back, and a step always moves */
        model_window(f, &m, h);
        t = h;
        m.steps++;
    }
    uint64_t msg[4] = {me, m.hash, m.events, m.steps};
    if (write(out, msg, sizeof msg) != (ssize_t)sizeof msg) _exit(4);
    _exit(0);
}

/* The same events in the same order in every chip, run after run, whatever the
 * scheduling; and far fewer steps than a step per link latency would take. */
TM3_TEST(sync_deterministic_across_processes)
{
    uint64_t first[TM3_NUM_CHIPS][2] = {{0}};
    uint64_t steps = 0, events = 0;
    for (uint64_t run = 0; run < 4; run++) {
        struct fabric *f;
        int fd = fabric_or_fail(4, 64, &f);
        fabric_run_prepare(f, 0xf, 0);
        int p[2];
        CHECK(pipe(p) == 0);
        pid_t kids[4];
        for (unsigned i = 0; i < 4; i++) {
            kids[i] = fork();
            CHECK(kids[i] >= 0);
            if (kids[i] == 0) {
                close(p[0]);
                model_child(f, i, run, p[1]);
            }
        }
        close(p[1]);
        for (unsigned i = 0; i < 4; i++) {
            int st;
            CHECK(waitpid(kids[i], &st, 0) == kids[i]);
            if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) TM3_FAIL("chip model %u ended with status 0x%x", i, st);
        }
        for (unsigned i = 0; i < 4; i++) {
            uint64_t msg[4];
            CHECK(read(p[0], msg, sizeof msg) == (ssize_t)sizeof msg);
            CHECK(msg[0] < TM3_NUM_CHIPS);
            if (run == 0) {
                first[msg[0]][0] = msg[1];
                first[msg[0]][1] = msg[2];
                events += msg[2];
                steps += msg[3];
            } else {
                CHECK_EQ_U64(msg[1], first[msg[0]][0]);
                CHECK_EQ_U64(msg[2], first[msg[0]][1]);
            }
        }
        close(p[0]);
        fabric_done(f, fd);
    }
    /* every tick, and a pong for about a third of the pings, were handled */
    CHECK(events >= 2 * TM3_NUM_CHIPS * SYNC_TICKS + TM3_NUM_CHIPS * SYNC_TICKS / 4);
    CHECK(steps < SYNC_TICKS * SYNC_PERIOD / 4);
}

/* An abort releases every waiter promptly. */
TM3_TEST(sync_abort_releases_waiters)
{
    struct fabric *f;
    int fd = fabric_or_fail(4, 64, &f);
    fabric_run_prepare(f, 0x3, 0); /* chips 0 and 1; chip 1 never joins */
    pid_t k = fork();
    CHECK(k >= 0);
    if (k == 0) {
        struct sync_snapshot snap = {.time = 0, .next_event = TM3_NEVER};
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) snap.next_send[d] = TM3_NEVER;
        uint64_t h;
        struct sync_proc sp;
        sync_proc_init(&sp, f, 0, 1u);
        sync_proc_begin(&sp, 1u, 0);
        _exit(sync_proc_step(&sp, 0, &snap, &h) == SYNC_ABORTED ? 0 : 1);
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
    fabric_done(f, fd);
}

/* A message that would arrive before its link's promised clock is refused with an
 * error naming the chip and its role (a role whose lookahead is wrong would
 * otherwise be answered late, and the answers would depend on scheduling). */
TM3_TEST(sync_broken_lookahead_is_an_error)
{
    struct fabric *f;
    int fd = fabric_or_fail(4, 64, &f);
    fabric_run_prepare(f, 0x3, 0);
    uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) react[k][d] = LINK_NO_PATH;
    fabric_sync_join(f, 0, react);
    react[0][0] = 5; /* chip 1 answers chip 0 (so it is no sink, which would be left asleep) */
    fabric_sync_join(f, 1, react);
    pid_t k = fork();
    CHECK(k >= 0);
    if (k == 0) { /* chip 0: "my next message to chip 1 goes out at cycle 100" */
        struct sync_snapshot snap = {.time = 0, .next_event = 100};
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) snap.next_send[d] = d == 1 ? 100 : TM3_NEVER;
        uint64_t h;
        struct sync_proc sp;
        sync_proc_init(&sp, f, 0, 1u);
        sync_proc_begin(&sp, 1u, 0);
        enum sync_status st = sync_proc_step(&sp, 0, &snap, &h);
        _exit(st == SYNC_ABORTED || (st == SYNC_GO && h > 100) ? 0 : 1);
    }
    /* chip 1 may now run to 104; wait until chip 0's promise is there */
    struct sync_snapshot snap = {.time = 0, .next_event = 10};
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) snap.next_send[d] = TM3_NEVER;
    uint64_t h = 0;
    struct sync_proc sp1;
    sync_proc_init(&sp1, f, 1, 2u);
    sync_proc_begin(&sp1, 2u, 0);
    for (int tries = 0; tries < 500 && h < 104; tries++) {
        CHECK(sync_proc_step(&sp1, 1, &snap, &h) == SYNC_GO);
        if (h < 104) usleep(2000);
    }
    CHECK_EQ_U64(h, 104);
    CHECK_EQ_U64(fabric_link_promise(f, 0, 1), 104);
    /* chip 0 breaks its word: a message at cycle 50 */
    struct chip_ctx c;
    memset(&c, 0, sizeof c);
    c.index = 0;
    c.fabric = f;
    c.role_name = "test";
    uint64_t w = 1;
    CHECK_EQ_U64(chip_send(&c, 1, 50, 1, &w, 64, NULL), TM3_E_INTERNAL);
    CHECK_STR_CONTAINS(c.errmsg, "chip 0 (test): lookahead broken");
    CHECK_EQ_U64(link_in_flight(fabric_link(f, 0, 1)), 0);
    /* keeping it is fine */
    CHECK_EQ_U64(chip_send(&c, 1, 100, 1, &w, 64, NULL), 0);
    fabric_abort(f);
    int st;
    CHECK(waitpid(k, &st, 0) == k);
    CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0);
    fabric_done(f, fd);
}
