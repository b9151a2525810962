/*
 * link.c - inter-chip links (SPSC rings with wire timing) and the conservative
 * synchronisation of the chips over a shared memfd: snapshots under one
 * process-shared lock, the channel-clock closure, and spin-then-sleep waiting.
 * See link.h for the model.
 */
#include "link.h"

#include <errno.h>
#include <limits.h>
#include <sched.h>
#include <stdlib.h>
#include <linux/futex.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#define FABRIC_SPIN_DEFAULT 50u   /* polls before FUTEX_WAIT, each a sched_yield (docs/results.md §4) */
#define LOCK_POLL_NS 20000000L   /* a waiter for the lock looks at the abort flag this often */

/* Cross-process futex wait on *addr == val, bounded by timeout_ms. */
static void futex_wait_shared(_Atomic uint32_t *addr, uint32_t val, long timeout_ms)
{
    struct timespec ts = {timeout_ms / 1000, (timeout_ms % 1000) * 1000000L};
    syscall(SYS_futex, (uint32_t *)addr, FUTEX_WAIT, val, &ts, NULL, 0);
}

static void futex_wake_shared(_Atomic uint32_t *addr)
{
    syscall(SYS_futex, (uint32_t *)addr, FUTEX_WAKE, INT_MAX, NULL, NULL, 0);
}

/* Polls a waiting chip makes before it sleeps in the kernel: TM3_SYNC_SPIN (0 ..
 * 10^7) if set, else the default measured best on two cores (docs/results.md §4).
 * Each poll yields the core (sched_yield) unless TM3_SYNC_YIELD=0: with four chip
 * processes on two cores the peer a chip waits for often needs that very core. */
static uint32_t fabric_spin_default(void)
{
    const char *e = getenv("TM3_SYNC_SPIN");
    if (e && *e) {
        char *end;
        unsigned long v = strtoul(e, &end, 10);
        if (!*end && v <= 10000000ul) return (uint32_t)v;
    }
    return FABRIC_SPIN_DEFAULT;
}

int fabric_create(uint32_t latency, uint32_t width_bits, struct fabric **out)
{
    if (latency < 1 || width_bits < 1) return -EINVAL;
    int fd = memfd_create("tm3-fabric", MFD_CLOEXEC);
    if (fd < 0) return -errno;
    if (ftruncate(fd, (off_t)sizeof(struct fabric)) != 0) {
        int e = errno;
        close(fd);
        return -e;
    }
    struct fabric *f = NULL;
    int rc = fabric_attach(fd, &f);
    if (rc < 0) {
        close(fd);
        return rc;
    }
    pthread_mutexattr_t ma;
    if (pthread_mutexattr_init(&ma) != 0 || pthread_mutexattr_setpshared(&ma, PTHREAD_PROCESS_SHARED) != 0 ||
        pthread_mutexattr_setrobust(&ma, PTHREAD_MUTEX_ROBUST) != 0 || pthread_mutex_init(&f->sync.lock, &ma) != 0) {
        fabric_detach(f);
        close(fd);
        return -EINVAL;
    }
    pthread_mutexattr_destroy(&ma);
    f->sync.spin = fabric_spin_default();
    const char *y = getenv("TM3_SYNC_YIELD"); /* 0: poll with the pause instruction instead */
    f->sync.yield = !(y && *y == '0');
    const char *j = getenv("TM3_SYNC_JITTER"); /* test seam: move the OS scheduling around */
    f->sync.jitter = j && *j ? (uint32_t)strtoul(j, NULL, 10) : 0;
    f->magic = FABRIC_MAGIC;
    f->nchips = TM3_NUM_CHIPS;
    f->quantum = latency;
    for (unsigned s = 0; s < TM3_NUM_CHIPS; s++)
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) {
            struct link *l = fabric_link(f, s, d);
            l->src = s;
            l->dst = d;
            l->latency = latency;
            l->width_bits = width_bits;
        }
    *out = f;
    return fd;
}

int fabric_set_latency(struct fabric *f, uint32_t latency)
{
    if (latency < 1) return -EINVAL;
    f->quantum = latency;
    for (unsigned i = 0; i < TM3_NUM_CHIPS * TM3_NUM_CHIPS; i++) f->link[i].latency = latency;
    return 0;
}

int fabric_attach(int fd, struct fabric **out)
{
    /* Populated at once: the rings' pages are then resident from the start instead
     * of a few more each render (what `make soak` watches for growth). */
    void *p = mmap(NULL, sizeof(struct fabric), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_POPULATE, fd, 0);
    if (p == MAP_FAILED) return -errno;
    *out = p;
    return 0;
}

void fabric_detach(struct fabric *f)
{
    if (f) munmap(f, sizeof *f);
}

/* Wire cycles of a message of `bits` (0 on an untimed run). */
static uint64_t link_beats(const struct link *l, uint32_t bits)
{
    if (l->zero_time) return 0;
    return bits ? ((uint64_t)bits + l->width_bits - 1) / l->width_bits : 1;
}

void link_timing(const struct link *l, uint64_t now, uint32_t bits, uint64_t *start, uint64_t *arrive)
{
    uint64_t beats = link_beats(l, bits);
    uint64_t s = now > l->next_free ? now : l->next_free;
    *start = s;
    *arrive = s + (beats ? beats - 1 : 0) + l->latency;
}

int link_push(struct link *l, uint64_t now, struct link_msg *m)
{
    uint64_t head = atomic_load_explicit(&l->head, memory_order_relaxed);
    /* Slots the receiver has taken but not yet committed are still read by the
     * synchronisation (their arrival bounds its reactions): not free yet. */
    uint64_t tail = atomic_load_explicit(&l->tail_pub, memory_order_acquire);
    if (head - tail >= LINK_SLOTS) return -1;
    uint64_t start, arrive;
    link_timing(l, now, m->bits, &start, &arrive);
    uint64_t beats = link_beats(l, m->bits);
    m->send_cycle = start;
    m->arrive_cycle = arrive;
    m->src = (uint8_t)l->src;
    m->dst = (uint8_t)l->dst;
    l->next_free = start + beats;
    l->msgs++;
    l->bits += m->bits;
    l->busy_cycles += beats;
    l->slot[head % LINK_SLOTS] = *m;
    atomic_store_explicit(&l->head, head + 1, memory_order_release);
    return 0;
}

uint64_t link_peek(struct link *l)
{
    uint64_t tail = atomic_load_explicit(&l->tail, memory_order_relaxed);
    uint64_t head = atomic_load_explicit(&l->head, memory_order_acquire);
    if (head == tail) return TM3_NEVER;
    return l->slot[tail % LINK_SLOTS].arrive_cycle;
}

int link_pop(struct link *l, struct link_msg *m)
{
    uint64_t tail = atomic_load_explicit(&l->tail, memory_order_relaxed);
    uint64_t head = atomic_load_explicit(&l->head, memory_order_acquire);
    if (head == tail) return -1;
    *m = l->slot[tail % LINK_SLOTS];
    atomic_store_explicit(&l->tail, tail + 1, memory_order_release);
    return 0;
}

uint64_t link_in_flight(struct link *l)
{
    return atomic_load(&l->head) - atomic_load(&l->tail);
}


static uint64_t sat_add(uint64_t a, uint64_t b)
{
    return a >= TM3_NEVER - b ? TM3_NEVER : a + b;
}

static void cpu_relax(void)
{
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
}

void fabric_run_prepare(struct fabric *f, uint32_t participants, uint64_t start)
{
    struct fabric_sync *s = &f->sync;
    s->participants = participants;
    atomic_store(&s->abort, 0);
    atomic_store(&s->over, 0);
    atomic_store(&s->window, start);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct chip_sync *c = &s->chip[i];
        int in = participants >> i & 1;
        /* Until a participant joins, assume it may do anything from `start` on. */
        c->time = in ? start : TM3_NEVER;
        c->next_event = in ? start : TM3_NEVER;
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) {
            c->next_send[d] = in && d != i ? start : TM3_NEVER;
            for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) c->react[k][d] = in ? 0 : LINK_NO_PATH;
        }
        c->horizon = start;
        c->need = in ? start : TM3_NEVER;
        c->mute = 0;
        c->sleeping = 0;
        c->reserved = TM3_NUM_CHIPS;
        atomic_store(&c->futex_waiting, 0);
        c->steps = c->waits = c->futex_waits = c->spins_won = c->wakes_sent = 0;
        c->work_ns = c->sync_ns = c->cpu_ns = c->late = 0;
        c->jitter_state = (uint64_t)s->jitter * 0x9e3779b97f4a7c15ull + i + start;
    }
    s->q_arrived = 0;
    s->q_start = start;
    /* A run starts with every link idle and empty: messages an aborted run left in
     * flight are dropped. */
    for (unsigned i = 0; i < TM3_NUM_CHIPS * TM3_NUM_CHIPS; i++) {
        struct link *l = &f->link[i];
        if (l->next_free < start) l->next_free = start;
        l->zero_time = s->untimed;
        uint64_t h = atomic_load(&l->head);
        atomic_store(&l->tail, h);
        atomic_store(&l->tail_pub, h);
        atomic_store(&l->head_pub, h);
        atomic_store(&l->promise, start);
    }
}

/* Take the fabric lock; -1 if the run was aborted while waiting for it.  A holder
 * that died is survived (robust mutex) by aborting the run: its snapshot may be torn. */
static int sync_lock(struct fabric *f)
{
    struct fabric_sync *s = &f->sync;
    int rc = pthread_mutex_trylock(&s->lock);
    while (rc == EBUSY || rc == ETIMEDOUT) {
        if (atomic_load(&s->abort)) return -1;
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        ts.tv_nsec += LOCK_POLL_NS;
        if (ts.tv_nsec >= 1000000000L) {
            ts.tv_sec++;
            ts.tv_nsec -= 1000000000L;
        }
        rc = pthread_mutex_timedlock(&s->lock, &ts);
    }
    if (rc == EOWNERDEAD) {
        pthread_mutex_consistent(&s->lock);
        atomic_store(&s->abort, 1);
        return 0;
    }
    return rc == 0 ? 0 : -1;
}

static void sync_unlock(struct fabric *f)
{
    pthread_mutex_unlock(&f->sync.lock);
}

static void wake_chip(struct fabric *f, unsigned i)
{
    struct chip_sync *c = &f->sync.chip[i];
    c->sleeping = 0;
    atomic_fetch_add(&c->wake, 1);
    if (atomic_load(&c->futex_waiting)) futex_wake_shared(&c->wake);
}

/* Commit chip i's pushes (its output rings) and pops (its input rings). */
static void commit_rings(struct fabric *f, unsigned i)
{
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        if (k == i) continue;
        struct link *out = fabric_link(f, i, k), *in = fabric_link(f, k, i);
        atomic_store_explicit(&out->head_pub, atomic_load_explicit(&out->head, memory_order_relaxed),
                              memory_order_release);
        atomic_store_explicit(&in->tail_pub, atomic_load_explicit(&in->tail, memory_order_relaxed),
                              memory_order_release);
    }
}

/* Arrival of the oldest committed message on l not yet committed as taken. */
static uint64_t committed_oldest(struct link *l)
{
    uint64_t tp = atomic_load_explicit(&l->tail_pub, memory_order_acquire);
    uint64_t hp = atomic_load_explicit(&l->head_pub, memory_order_acquire);
    return tp < hp ? l->slot[tp % LINK_SLOTS].arrive_cycle : TM3_NEVER;
}

/* Earliest cycle chip j must process something at (own event or committed message). */
static uint64_t chip_need(struct fabric *f, unsigned j)
{
    uint64_t need = f->sync.chip[j].next_event;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        if (k == j) continue;
        uint64_t a = committed_oldest(fabric_link(f, k, j));
        if (a < need) need = a;
    }
    return need;
}

/* Does no chip's horizon depend on chip j (it never sends, whatever arrives)?
 * Such a sink - the shader - is left asleep while its input rings fill: waking it
 * per message would cost a context switch and let nobody else go on sooner. */
static int chip_is_sink(const struct chip_sync *c)
{
    if (!c->mute) return 0;
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++)
        if (c->next_send[d] != TM3_NEVER) return 0;
    return 1;
}

/* Messages committed to chip j and not yet taken, on its fullest input link. */
static uint64_t chip_backlog(struct fabric *f, unsigned j)
{
    uint64_t most = 0;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        if (k == j) continue;
        struct link *l = fabric_link(f, k, j);
        uint64_t n = atomic_load(&l->head_pub) - atomic_load(&l->tail_pub);
        if (n > most) most = n;
        if (f->sync.chip[k].reserved == j) most = LINK_SLOTS; /* its sender waits for room */
    }
    return most;
}

/* May chip j go on now?  For a chip waiting for room on a link: is there room.
 * `quiet`: no chip but sinks has anything left, so sinks drain now. */
static int chip_can_go(struct fabric *f, unsigned j, uint64_t need, int quiet)
{
    struct chip_sync *c = &f->sync.chip[j];
    if (c->reserved < TM3_NUM_CHIPS) {
        struct link *l = fabric_link(f, j, c->reserved);
        return atomic_load(&l->head) - atomic_load(&l->tail_pub) < LINK_SLOTS;
    }
    if (need >= c->horizon) return 0;
    return quiet || !chip_is_sink(c) || chip_backlog(f, j) >= LINK_SLOTS / 2;
}

/* The closure (under the lock): every link's clock from the snapshots and the
 * committed rings, every chip's horizon, the run's end; wakes the sleepers that
 * may go on.  S[i][j] bounds the cycle at which chip i offers its next message to
 * j that is not committed yet: its own next send, or an unseen input plus its
 * reaction to it (shortest paths; every cycle of chips costs at least two link
 * latencies, so the iteration ends). */
static void sync_recompute(struct fabric *f, unsigned self)
{
    struct fabric_sync *s = &f->sync;
    uint64_t A[TM3_NUM_CHIPS][TM3_NUM_CHIPS], S[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
            A[i][j] = i == j ? TM3_NEVER : committed_oldest(fabric_link(f, i, j));
            S[i][j] = i == j || !(s->participants >> i & 1) ? TM3_NEVER : s->chip[i].next_send[j];
        }
    for (unsigned pass = 0, changed = 1; changed && pass < TM3_NUM_CHIPS * TM3_NUM_CHIPS + 1; pass++) {
        changed = 0;
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            if (!(s->participants >> i & 1)) continue;
            const struct chip_sync *c = &s->chip[i];
            for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
                if (k == i) continue;
                uint64_t u = sat_add(S[k][i], fabric_link(f, k, i)->latency);
                if (A[k][i] < u) u = A[k][i];
                if (u == TM3_NEVER) continue;
                for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
                    if (j == i || c->react[k][j] == LINK_NO_PATH) continue;
                    uint64_t v = sat_add(u, c->react[k][j]);
                    if (v < S[i][j]) {
                        S[i][j] = v;
                        changed = 1;
                    }
                }
            }
        }
    }
    uint64_t gvt = TM3_NEVER;
    int over = 1, quiet = 1;
    uint64_t need[TM3_NUM_CHIPS];
    for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
        need[j] = TM3_NEVER;
        if (!(s->participants >> j & 1)) continue;
        struct chip_sync *c = &s->chip[j];
        uint64_t h = TM3_NEVER;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
            if (k == j) continue;
            struct link *l = fabric_link(f, k, j);
            uint64_t p = sat_add(S[k][j], l->latency);
            if (p > atomic_load_explicit(&l->promise, memory_order_relaxed))
                atomic_store_explicit(&l->promise, p, memory_order_relaxed);
            if (p < h) h = p;
            if (S[j][k] < gvt) gvt = S[j][k];
        }
        if (h > c->horizon) c->horizon = h;
        need[j] = c->next_event;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
            if (A[k][j] < need[j]) need[j] = A[k][j];
        c->need = need[j];
        if (need[j] != TM3_NEVER) {
            over = 0;
            if (!chip_is_sink(c)) quiet = 0;
        }
    }
    if (gvt > atomic_load(&s->window)) atomic_store_explicit(&s->window, gvt, memory_order_release);
    if (over) atomic_store(&s->over, 1);
    s->quiet = quiet;
    for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
        if (j == self || !(s->participants >> j & 1) || !s->chip[j].sleeping) continue;
        if (over || chip_can_go(f, j, need[j], quiet)) {
            wake_chip(f, j);
            s->chip[self].wakes_sent++;
        }
    }
}

/* Wait (lock not held) until chip i's wake word moves from w or the run aborts:
 * spin first, then sleep in the kernel. */
static void sync_wait(struct fabric *f, unsigned i, uint32_t w)
{
    struct fabric_sync *s = &f->sync;
    struct chip_sync *c = &s->chip[i];
    c->waits++;
    for (uint32_t n = 0; n < s->spin; n++) {
        if (atomic_load_explicit(&c->wake, memory_order_acquire) != w || atomic_load(&s->abort)) {
            c->spins_won++;
            return;
        }
        if (s->yield) sched_yield();
        else cpu_relax();
    }
    c->futex_waits++;
    atomic_store(&c->futex_waiting, 1);
    while (atomic_load(&c->wake) == w && !atomic_load(&s->abort)) futex_wait_shared(&c->wake, w, 100);
    atomic_store(&c->futex_waiting, 0);
}

/* Test seam (TM3_SYNC_JITTER): sleep 0-200 us before one step in four. */
static void jitter_sleep(struct chip_sync *c)
{
    uint64_t z = (c->jitter_state += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    z ^= z >> 31;
    if (z % 4 == 0) {
        struct timespec ts = {0, (long)(z >> 8) % 200000L};
        nanosleep(&ts, NULL);
    }
}

void fabric_sync_join(struct fabric *f, unsigned chip, const uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS])
{
    /* Written before the chip's first snapshot, which the lock publishes. */
    struct chip_sync *c = &f->sync.chip[chip];
    memcpy(c->react, react, sizeof c->react);
    c->mute = 1;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++)
            if (react[k][d] != LINK_NO_PATH) c->mute = 0;
}

enum sync_status fabric_sync_step(struct fabric *f, unsigned chip, const struct sync_snapshot *snap,
                                  uint64_t *horizon)
{
    struct fabric_sync *s = &f->sync;
    struct chip_sync *c = &s->chip[chip];
    if (s->jitter) jitter_sleep(c);
    if (sync_lock(f) != 0) return SYNC_ABORTED;
    c->time = snap->time;
    c->next_event = snap->next_event;
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) {
        uint64_t b = snap->next_send[d];
        c->next_send[d] = d == chip ? TM3_NEVER : b < snap->time ? snap->time : b;
    }
    c->reserved = TM3_NUM_CHIPS;
    commit_rings(f, chip);
    for (;;) {
        sync_recompute(f, chip);
        if (atomic_load(&s->abort)) {
            c->sleeping = 0;
            sync_unlock(f);
            return SYNC_ABORTED;
        }
        if (chip_can_go(f, chip, c->need, s->quiet)) {
            c->sleeping = 0;
            c->steps++;
            *horizon = c->horizon;
            sync_unlock(f);
            return SYNC_GO;
        }
        if (atomic_load(&s->over)) {
            c->sleeping = 0;
            sync_unlock(f);
            return SYNC_OVER;
        }
        c->sleeping = 1;
        uint32_t w = atomic_load(&c->wake);
        sync_unlock(f);
        sync_wait(f, chip, w);
        if (sync_lock(f) != 0) return SYNC_ABORTED;
    }
}

enum sync_status fabric_quantum_barrier(struct fabric *f, unsigned chip, uint64_t end, uint64_t next_event,
                                        uint64_t *start)
{
    struct fabric_sync *s = &f->sync;
    struct chip_sync *c = &s->chip[chip];
    if (s->jitter) jitter_sleep(c);
    if (sync_lock(f) != 0) return SYNC_ABORTED;
    c->time = end;
    c->next_event = next_event;
    commit_rings(f, chip);
    uint32_t gen = s->q_gen;
    if (++s->q_arrived == (uint32_t)__builtin_popcount(s->participants)) {
        /* Last to arrive: every message sent before `end` is committed.  The next
         * window starts at the earliest event anywhere (a late message counts at
         * `end`), so idle stretches are skipped. */
        uint64_t next = TM3_NEVER;
        for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
            if (!(s->participants >> j & 1)) continue;
            uint64_t need = chip_need(f, j);
            if (need < next) next = need;
        }
        s->q_start = next == TM3_NEVER ? TM3_NEVER : next > end ? next : end;
        s->q_arrived = 0;
        s->q_gen++;
        if (s->q_start > atomic_load(&s->window)) atomic_store_explicit(&s->window, s->q_start, memory_order_release);
        if (s->q_start == TM3_NEVER) atomic_store(&s->over, 1);
        for (unsigned j = 0; j < TM3_NUM_CHIPS; j++)
            if (j != chip && (s->participants >> j & 1) && s->chip[j].sleeping) {
                wake_chip(f, j);
                c->wakes_sent++;
            }
    } else {
        while (s->q_gen == gen && !atomic_load(&s->abort)) {
            c->sleeping = 1;
            uint32_t w = atomic_load(&c->wake);
            sync_unlock(f);
            sync_wait(f, chip, w);
            if (sync_lock(f) != 0) return SYNC_ABORTED;
        }
    }
    c->sleeping = 0;
    c->steps++;
    *start = s->q_start;
    enum sync_status st = atomic_load(&s->abort) ? SYNC_ABORTED : *start == TM3_NEVER ? SYNC_OVER : SYNC_GO;
    sync_unlock(f);
    return st;
}

int fabric_sync_wait_room(struct fabric *f, unsigned chip, unsigned dst, uint64_t now)
{
    struct fabric_sync *s = &f->sync;
    struct chip_sync *c = &s->chip[chip];
    struct link *l = fabric_link(f, chip, dst);
    if (s->quantum_len) return -2; /* the receiver sees nothing of this window before its end */
    if (sync_lock(f) != 0) return -1;
    /* Everything before `now` is done (a role works in time order): say so. */
    if (now > c->time) c->time = now;
    c->next_event = c->time;
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) c->next_send[d] = d == chip ? TM3_NEVER : c->time;
    commit_rings(f, chip);
    int rc;
    for (;;) {
        c->reserved = dst;
        sync_recompute(f, chip);
        if (atomic_load(&s->abort)) {
            rc = -1;
            break;
        }
        if (atomic_load(&l->head) - atomic_load(&l->tail_pub) < LINK_SLOTS) {
            rc = 0;
            break;
        }
        /* The receiver takes the oldest message only if it may reach its arrival
         * without us going on, and does not itself wait for room on a link to us. */
        struct chip_sync *r = &s->chip[dst];
        if (!(s->participants >> dst & 1) || r->reserved == chip ||
            committed_oldest(l) >= sat_add(c->time, l->latency)) {
            rc = -2;
            break;
        }
        c->sleeping = 1;
        uint32_t w = atomic_load(&c->wake);
        sync_unlock(f);
        sync_wait(f, chip, w);
        if (sync_lock(f) != 0) return -1;
    }
    c->sleeping = 0;
    c->reserved = TM3_NUM_CHIPS;
    sync_unlock(f);
    return rc;
}

void fabric_abort(struct fabric *f)
{
    atomic_store(&f->sync.abort, 1);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        atomic_fetch_add(&f->sync.chip[i].wake, 1);
        futex_wake_shared(&f->sync.chip[i].wake);
    }
}
