/*
 * sync.c - the synchronisation kernel (sync.h): the run's set-up and abort, the
 * channel-clock closure under the fabric's process-shared lock, the scheduler of
 * a process's chips (publish what they did, pick one that may go, else sleep on
 * the process's wake word), the window barrier of temporal decoupling, and the
 * waiting policy.  The wires themselves (rings, timing) are link.c.
 */
#include "link.h"

#include <errno.h>
#include <limits.h>
#include <linux/futex.h>
#include <sched.h>
#include <stdlib.h>
#include <string.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#define SYNC_YIELD_POLLS 50u     /* yield policy: polls before FUTEX_WAIT, each a sched_yield (results.md §4) */
#define SYNC_SPIN_POLLS 20000u   /* spin policy: pause polls before FUTEX_WAIT (about 0.1-0.3 ms) */
#define LOCK_POLL_NS 20000000L   /* a waiter for the lock looks at the abort flag this often */
#define FUTEX_SLICE_MS 100       /* a sleeping process looks at the abort flag this often */

/* What a chip of a process is doing in the current run (sync_proc.state). */
enum proc_chip_state {
    PC_OUT,      /* not in the run (or its part is over) */
    PC_FRESH,    /* exact: has a snapshot to publish */
    PC_WAITING,  /* exact: published; waits for its horizon to pass its next event */
    PC_START,    /* quantum: runs its first window at end[] */
    PC_ARRIVING, /* quantum: window done; enters the barrier at the next turn */
    PC_BARRIER,  /* quantum: waits for the barrier generation to move past gen[] */
};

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

static int in_set(uint32_t set, unsigned i)
{
    return (int)(set >> i & 1);
}

void fabric_sync_defaults(struct fabric *f)
{
    struct fabric_sync *s = &f->sync;
    s->wait_policy = SYNC_WAIT_AUTO;
    s->spin = SYNC_YIELD_POLLS;
    s->yield = 1;
    s->nprocs = TM3_NUM_CHIPS;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) s->chip[i].proc = i; /* per-chip until the board says */
    const char *w = getenv("TM3_SYNC_WAIT");
    if (w && !strcmp(w, "spin")) s->wait_policy = SYNC_WAIT_SPIN;
    if (w && !strcmp(w, "yield")) s->wait_policy = SYNC_WAIT_YIELD;
    /* TM3_SYNC_SPIN (0 .. 10^7 polls) and TM3_SYNC_YIELD (0: pause polls): a fixed policy */
    const char *e = getenv("TM3_SYNC_SPIN"), *y = getenv("TM3_SYNC_YIELD");
    if (e && *e) {
        char *end;
        unsigned long v = strtoul(e, &end, 10);
        if (!*end && v <= 10000000ul) {
            s->spin = (uint32_t)v;
            s->wait_policy = SYNC_WAIT_FIXED;
        }
    }
    if (y && *y) {
        s->yield = *y != '0';
        s->wait_policy = SYNC_WAIT_FIXED;
    }
    const char *j = getenv("TM3_SYNC_JITTER"); /* test seam: move the OS scheduling around */
    s->jitter = j && *j ? (uint32_t)strtoul(j, NULL, 10) : 0;
}

void fabric_run_prepare(struct fabric *f, uint32_t participants, uint64_t start)
{
    struct fabric_sync *s = &f->sync;
    /* A chip process killed while it held the lock (a hung process the board killed
     * for RESET) left it to be made consistent: everything it guarded is set anew
     * below, so the new run need not abort for it. */
    int rc = pthread_mutex_trylock(&s->lock);
    if (rc == EOWNERDEAD) rc = pthread_mutex_consistent(&s->lock);
    if (rc == 0) pthread_mutex_unlock(&s->lock);
    s->participants = participants;
    atomic_store(&s->abort, 0);
    atomic_store(&s->over, 0);
    atomic_store(&s->window, start);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct chip_sync *c = &s->chip[i];
        int in = in_set(participants, i);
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
        c->room_for = TM3_NUM_CHIPS;
        c->steps = c->waits = c->futex_waits = c->spins_won = c->wakes_sent = 0;
        c->work_ns = c->sync_ns = c->cpu_ns = c->late = 0;
        c->jitter_state = (uint64_t)s->jitter * 0x9e3779b97f4a7c15ull + i + start;
        atomic_store(&s->proc[i].futex_waiting, 0);
    }
    s->q_arrived = 0;
    s->q_start = start;
    /* A run starts with every link idle and empty: messages an aborted run left in
     * flight are dropped, and so is the wire time they booked (a run whose chips all
     * died ends at its start cycle, before the cycles its links had reached). */
    for (unsigned i = 0; i < TM3_NUM_CHIPS * TM3_NUM_CHIPS; i++) {
        struct link *l = &f->link[i];
        l->next_free = start;
        l->zero_time = s->untimed;
        uint64_t h = atomic_load(&l->head);
        atomic_store(&l->tail, h);
        atomic_store(&l->tail_pub, h);
        atomic_store(&l->head_pub, h);
        atomic_store(&l->promise, start);
    }
}

void fabric_abort(struct fabric *f)
{
    atomic_store(&f->sync.abort, 1);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        atomic_fetch_add(&f->sync.proc[i].word, 1);
        futex_wake_shared(&f->sync.proc[i].word);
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

/* Wake the process that runs chip i (the chip no longer sleeps). */
static void wake_chip(struct fabric *f, unsigned i)
{
    struct chip_sync *c = &f->sync.chip[i];
    struct proc_wake *w = &f->sync.proc[c->proc < TM3_NUM_CHIPS ? c->proc : 0];
    c->sleeping = 0;
    atomic_fetch_add(&w->word, 1);
    if (atomic_load(&w->futex_waiting)) futex_wake_shared(&w->word);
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
        if (f->sync.chip[k].room_for == j) most = LINK_SLOTS; /* its sender waits for room */
    }
    return most;
}

/* May chip j go on now?  For a chip waiting for room on a link: is there room.
 * `quiet`: no chip but sinks has anything left, so sinks drain now. */
static int chip_can_go(struct fabric *f, unsigned j, uint64_t need, int quiet)
{
    struct chip_sync *c = &f->sync.chip[j];
    if (c->room_for < TM3_NUM_CHIPS) {
        struct link *l = fabric_link(f, j, c->room_for);
        return atomic_load(&l->head) - atomic_load(&l->tail_pub) < LINK_SLOTS;
    }
    if (need >= c->horizon) return 0;
    return quiet || !chip_is_sink(c) || chip_backlog(f, j) >= LINK_SLOTS / 2;
}

/* The closure (under the lock): every link's clock from the snapshots and the
 * committed rings, every chip's horizon, the run's end; wakes the processes of the
 * sleepers outside `local` (the publishing process) that may go on, counting the
 * wakes on chip `counter`.  send_bound[i][j] bounds the cycle at which chip i
 * offers its next message to j that is not committed yet: its own next send, or
 * an unseen input plus its reaction to it (shortest paths; every cycle of chips
 * costs at least two link latencies, so the iteration ends).  committed[i][j] is
 * the arrival of the oldest committed, untaken message on link i -> j. */
static void sync_recompute(struct fabric *f, uint32_t local, unsigned counter)
{
    struct fabric_sync *s = &f->sync;
    uint64_t committed[TM3_NUM_CHIPS][TM3_NUM_CHIPS], send_bound[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
            committed[i][j] = i == j ? TM3_NEVER : committed_oldest(fabric_link(f, i, j));
            send_bound[i][j] = i == j || !in_set(s->participants, i) ? TM3_NEVER : s->chip[i].next_send[j];
        }
    for (unsigned pass = 0, changed = 1; changed && pass < TM3_NUM_CHIPS * TM3_NUM_CHIPS + 1; pass++) {
        changed = 0;
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            if (!in_set(s->participants, i)) continue;
            const struct chip_sync *c = &s->chip[i];
            for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
                if (k == i) continue;
                /* the earliest input on k -> i that i has not yet seen */
                uint64_t unseen = sat_add(send_bound[k][i], fabric_link(f, k, i)->latency);
                if (committed[k][i] < unseen) unseen = committed[k][i];
                if (unseen == TM3_NEVER) continue;
                for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
                    if (j == i || c->react[k][j] == LINK_NO_PATH) continue;
                    uint64_t v = sat_add(unseen, c->react[k][j]);
                    if (v < send_bound[i][j]) {
                        send_bound[i][j] = v;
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
        if (!in_set(s->participants, j)) continue;
        struct chip_sync *c = &s->chip[j];
        uint64_t h = TM3_NEVER;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
            if (k == j) continue;
            struct link *l = fabric_link(f, k, j);
            uint64_t p = sat_add(send_bound[k][j], l->latency);
            if (p > atomic_load_explicit(&l->promise, memory_order_relaxed))
                atomic_store_explicit(&l->promise, p, memory_order_relaxed);
            if (p < h) h = p;
            if (send_bound[j][k] < gvt) gvt = send_bound[j][k];
        }
        if (h > c->horizon) c->horizon = h;
        need[j] = c->next_event;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
            if (committed[k][j] < need[j]) need[j] = committed[k][j];
        c->need = need[j];
        if (need[j] != TM3_NEVER) {
            over = 0;
            if (!chip_is_sink(c)) quiet = 0;
        }
    }
    if (gvt > atomic_load(&s->window)) atomic_store_explicit(&s->window, gvt, memory_order_release);
    if (over) atomic_store(&s->over, 1);
    s->quiet = (uint32_t)quiet;
    for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
        if (in_set(local, j) || !in_set(s->participants, j) || !s->chip[j].sleeping) continue;
        if (over || chip_can_go(f, j, need[j], quiet)) {
            wake_chip(f, j);
            s->chip[counter].wakes_sent++;
        }
    }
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

/* ---- a process's scheduler ------------------------------------------------------ */

/* Cores this process may run on. */
static unsigned usable_cores(void)
{
    cpu_set_t set;
    if (sched_getaffinity(0, sizeof set, &set) != 0) return 1;
    int n = CPU_COUNT(&set);
    return n > 0 ? (unsigned)n : 1;
}

void sync_proc_init(struct sync_proc *p, struct fabric *f, unsigned proc, uint32_t local)
{
    memset(p, 0, sizeof *p);
    p->f = f;
    p->proc = proc < TM3_NUM_CHIPS ? proc : 0;
    p->local = local;
    const struct fabric_sync *s = &f->sync;
    switch (s->wait_policy) {
    case SYNC_WAIT_FIXED:
        p->spin = s->spin;
        p->yield = s->yield;
        break;
    case SYNC_WAIT_SPIN:
        p->spin = SYNC_SPIN_POLLS;
        p->yield = 0;
        break;
    case SYNC_WAIT_YIELD:
        p->spin = SYNC_YIELD_POLLS;
        p->yield = 1;
        break;
    default: /* a core for every process of the board (its chip processes and the board
              * itself): spin; fewer: the peer waited for may need this very core */
        if (usable_cores() >= (s->nprocs ? s->nprocs : TM3_NUM_CHIPS) + 1) {
            p->spin = SYNC_SPIN_POLLS;
            p->yield = 0;
        } else {
            p->spin = SYNC_YIELD_POLLS;
            p->yield = 1;
        }
    }
}

void sync_proc_begin(struct sync_proc *p, uint32_t joined, uint64_t start)
{
    p->joined = joined & p->local;
    p->busy = 0;
    p->lead = TM3_NUM_CHIPS;
    int quantum = p->f->sync.quantum_len != 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        p->state[i] = PC_OUT;
        if (!in_set(p->joined, i)) continue;
        if (p->lead == TM3_NUM_CHIPS) p->lead = i;
        if (quantum) {
            p->state[i] = PC_START;
            p->end[i] = start;
        }
    }
}

void sync_proc_offer(struct sync_proc *p, unsigned chip, const struct sync_snapshot *snap)
{
    p->snap[chip] = *snap;
    p->state[chip] = PC_FRESH;
}

void sync_proc_arrive(struct sync_proc *p, unsigned chip, uint64_t end, uint64_t next)
{
    p->end[chip] = end;
    p->next[chip] = next;
    p->state[chip] = PC_ARRIVING;
}

/* Publish chip i's snapshot and commit its rings (lock held). */
static void publish_snapshot(struct fabric *f, unsigned i, const struct sync_snapshot *snap)
{
    struct chip_sync *c = &f->sync.chip[i];
    c->time = snap->time;
    c->next_event = snap->next_event;
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) {
        uint64_t b = snap->next_send[d];
        c->next_send[d] = d == i ? TM3_NEVER : b < snap->time ? snap->time : b;
    }
    c->room_for = TM3_NUM_CHIPS;
    commit_rings(f, i);
}

/* Chip i enters the window barrier (lock held): every message it sent before its
 * window's end is committed.  The last chip to arrive opens the next window, at
 * the earliest event anywhere (a late message counts at the window's end), so idle
 * stretches are skipped. */
static void barrier_arrive(struct sync_proc *p, unsigned i)
{
    struct fabric *f = p->f;
    struct fabric_sync *s = &f->sync;
    struct chip_sync *c = &s->chip[i];
    uint64_t end = p->end[i];
    c->time = end;
    c->next_event = p->next[i];
    commit_rings(f, i);
    p->gen[i] = s->q_gen;
    p->state[i] = PC_BARRIER;
    if (++s->q_arrived < (uint32_t)__builtin_popcount(s->participants)) return;
    uint64_t next = TM3_NEVER;
    for (unsigned j = 0; j < TM3_NUM_CHIPS; j++) {
        if (!in_set(s->participants, j)) continue;
        uint64_t need = chip_need(f, j);
        if (need < next) next = need;
    }
    s->q_start = next == TM3_NEVER ? TM3_NEVER : next > end ? next : end;
    s->q_arrived = 0;
    s->q_gen++;
    if (s->q_start > atomic_load(&s->window)) atomic_store_explicit(&s->window, s->q_start, memory_order_release);
    if (s->q_start == TM3_NEVER) atomic_store(&s->over, 1);
    for (unsigned j = 0; j < TM3_NUM_CHIPS; j++)
        if (!in_set(p->local, j) && in_set(s->participants, j) && s->chip[j].sleeping) {
            wake_chip(f, j);
            c->wakes_sent++;
        }
}

enum sync_status sync_proc_next(struct sync_proc *p, unsigned *chip, uint64_t *at)
{
    struct fabric *f = p->f;
    struct fabric_sync *s = &f->sync;
    *chip = TM3_NUM_CHIPS;
    if (p->lead >= TM3_NUM_CHIPS) return SYNC_OVER;
    if (s->jitter) jitter_sleep(&s->chip[p->lead]);
    if (sync_lock(f) != 0) return SYNC_ABORTED;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (p->state[i] == PC_FRESH) {
            publish_snapshot(f, i, &p->snap[i]);
            p->state[i] = PC_WAITING;
        } else if (p->state[i] == PC_ARRIVING) {
            barrier_arrive(p, i);
        }
        if (in_set(p->joined, i)) s->chip[i].sleeping = 0; /* the process is awake */
    }
    /* Even with nothing published here, other processes' snapshots may have moved. */
    if (!s->quantum_len) sync_recompute(f, p->local, p->lead);
    if (atomic_load(&s->abort)) {
        sync_unlock(f);
        return SYNC_ABORTED;
    }
    /* Pick the chip that may go with the earliest next event (ties: lower index).
     * Which one goes first does not change any answer, only how soon. */
    unsigned best = TM3_NUM_CHIPS;
    uint64_t best_need = TM3_NEVER, best_at = 0;
    int ended = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (!in_set(p->joined, i) || in_set(p->busy, i)) continue;
        struct chip_sync *c = &s->chip[i];
        uint64_t need, go_at;
        if (p->state[i] == PC_WAITING) {
            if (!chip_can_go(f, i, c->need, (int)s->quiet)) continue;
            need = c->need;
            go_at = c->horizon;
        } else if (p->state[i] == PC_START) {
            need = go_at = p->end[i];
        } else if (p->state[i] == PC_BARRIER && s->q_gen != p->gen[i]) {
            if (s->q_start == TM3_NEVER) {
                ended = 1;
                continue;
            }
            need = go_at = s->q_start;
        } else {
            continue;
        }
        if (best == TM3_NUM_CHIPS || need < best_need) {
            best = i;
            best_need = need;
            best_at = go_at;
        }
    }
    if (best < TM3_NUM_CHIPS) {
        s->chip[best].steps++;
        if (p->state[best] != PC_WAITING) p->state[best] = PC_OUT; /* quantum: runs its window */
        *chip = best;
        *at = best_at;
        sync_unlock(f);
        return SYNC_GO;
    }
    if (ended || (atomic_load(&s->over) && !p->busy)) {
        sync_unlock(f);
        return SYNC_OVER;
    }
    /* Nothing may go: sleep until a publisher elsewhere wakes the process. */
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        if (in_set(p->joined, i)) s->chip[i].sleeping = 1;
    p->seen = atomic_load(&s->proc[p->proc].word);
    sync_unlock(f);
    return SYNC_GO;
}

void sync_proc_wait(struct sync_proc *p, int timeout_ms)
{
    struct fabric_sync *s = &p->f->sync;
    struct proc_wake *w = &s->proc[p->proc];
    struct chip_sync *c = &s->chip[p->lead < TM3_NUM_CHIPS ? p->lead : 0];
    c->waits++;
    for (uint32_t n = 0; n < p->spin; n++) {
        if (atomic_load_explicit(&w->word, memory_order_acquire) != p->seen || atomic_load(&s->abort)) {
            c->spins_won++;
            return;
        }
        if (p->yield) sched_yield();
        else cpu_relax();
    }
    c->futex_waits++;
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    atomic_store(&w->futex_waiting, 1);
    while (atomic_load(&w->word) == p->seen && !atomic_load(&s->abort)) {
        long slice = FUTEX_SLICE_MS;
        if (timeout_ms >= 0) {
            clock_gettime(CLOCK_MONOTONIC, &t);
            long left = timeout_ms - ((t.tv_sec - t0.tv_sec) * 1000 + (t.tv_nsec - t0.tv_nsec) / 1000000);
            if (left <= 0) break;
            if (left < slice) slice = left;
        }
        futex_wait_shared(&w->word, p->seen, slice);
    }
    atomic_store(&w->futex_waiting, 0);
}

enum sync_room sync_proc_room(struct sync_proc *p, unsigned chip, unsigned dst, uint64_t now)
{
    struct fabric *f = p->f;
    struct fabric_sync *s = &f->sync;
    struct chip_sync *c = &s->chip[chip];
    struct link *l = fabric_link(f, chip, dst);
    if (s->quantum_len) return SYNC_ROOM_NEVER; /* the receiver sees nothing of this window before its end */
    if (sync_lock(f) != 0) return SYNC_ROOM_ABORTED;
    /* Everything before `now` is done (a role works in time order): say so. */
    if (now > c->time) c->time = now;
    c->next_event = c->time;
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++) c->next_send[d] = d == chip ? TM3_NEVER : c->time;
    commit_rings(f, chip);
    c->room_for = dst;
    sync_recompute(f, p->local, p->lead < TM3_NUM_CHIPS ? p->lead : chip);
    enum sync_room r;
    struct chip_sync *rc = &s->chip[dst];
    if (atomic_load(&s->abort)) r = SYNC_ROOM_ABORTED;
    else if (atomic_load(&l->head) - atomic_load(&l->tail_pub) < LINK_SLOTS) r = SYNC_ROOM_FREE;
    /* The receiver takes the oldest message only if it may reach its arrival without
     * us going on, does not itself wait for room on a link to us, and is not below
     * us on this process's stack (it cannot go on before we return). */
    else if (!in_set(s->participants, dst) || rc->room_for == chip || in_set(p->busy, dst) ||
             committed_oldest(l) >= sat_add(c->time, l->latency))
        r = SYNC_ROOM_NEVER;
    else r = SYNC_ROOM_WAIT;
    if (r != SYNC_ROOM_WAIT) c->room_for = TM3_NUM_CHIPS;
    sync_unlock(f);
    return r;
}

void sync_proc_account(struct sync_proc *p, uint64_t sync_ns, uint64_t cpu_ns)
{
    if (p->lead >= TM3_NUM_CHIPS) return;
    struct chip_sync *c = &p->f->sync.chip[p->lead];
    c->sync_ns += sync_ns;
    c->cpu_ns += cpu_ns;
}

enum sync_status sync_proc_step(struct sync_proc *p, unsigned chip, const struct sync_snapshot *snap,
                                uint64_t *horizon)
{
    sync_proc_offer(p, chip, snap);
    for (;;) {
        unsigned who;
        enum sync_status st = sync_proc_next(p, &who, horizon);
        if (st != SYNC_GO || who == chip) return st;
        sync_proc_wait(p, -1);
    }
}
