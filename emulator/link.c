/*
 * link.c - inter-chip links (SPSC rings with wire timing) and the window barrier
 * over a shared memfd.  See link.h for the timing model.
 */
#include "link.h"

#include <errno.h>
#include <limits.h>
#include <linux/futex.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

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
    void *p = mmap(NULL, sizeof(struct fabric), PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED) return -errno;
    *out = p;
    return 0;
}

void fabric_detach(struct fabric *f)
{
    if (f) munmap(f, sizeof *f);
}

void link_timing(const struct link *l, uint64_t now, uint32_t bits, uint64_t *start, uint64_t *arrive)
{
    uint64_t beats = bits ? ((uint64_t)bits + l->width_bits - 1) / l->width_bits : 1;
    uint64_t s = now > l->next_free ? now : l->next_free;
    *start = s;
    *arrive = s + beats - 1 + l->latency;
}

int link_push(struct link *l, uint64_t now, struct link_msg *m)
{
    uint64_t head = atomic_load_explicit(&l->head, memory_order_relaxed);
    uint64_t tail = atomic_load_explicit(&l->tail, memory_order_acquire);
    if (head - tail >= LINK_SLOTS) return -1;
    uint64_t start, arrive;
    link_timing(l, now, m->bits, &start, &arrive);
    uint64_t beats = arrive - l->latency - start + 1;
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

void fabric_run_prepare(struct fabric *f, uint32_t participants, uint64_t start)
{
    struct fabric_sync *s = &f->sync;
    s->participants = participants;
    s->window = start;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) s->proposal[i] = TM3_NEVER;
    atomic_store(&s->arrived, 0);
    atomic_store(&s->abort, 0);
    /* A run starts with every link idle and empty: messages an aborted run left in
     * flight are dropped. */
    for (unsigned i = 0; i < TM3_NUM_CHIPS * TM3_NUM_CHIPS; i++) {
        struct link *l = &f->link[i];
        if (l->next_free < start) l->next_free = start;
        atomic_store(&l->tail, atomic_load(&l->head));
    }
}

uint64_t fabric_barrier(struct fabric *f, unsigned chip, uint64_t proposal, int *aborted)
{
    struct fabric_sync *s = &f->sync;
    unsigned n = (unsigned)__builtin_popcount(s->participants);
    uint32_t gen = atomic_load(&s->gen);
    s->proposal[chip] = proposal;
    *aborted = 0;
    if (atomic_fetch_add(&s->arrived, 1) + 1 == n) {
        /* Last to arrive: agree on the next window and release the others. */
        uint64_t next = TM3_NEVER;
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
            if ((s->participants >> i & 1) && s->proposal[i] < next) next = s->proposal[i];
        /* Release: whoever reads the window (the board's trace drain) also sees
         * everything every chip did before it arrived here. */
        __atomic_store_n(&s->window, next, __ATOMIC_RELEASE);
        atomic_store(&s->arrived, 0);
        atomic_store(&s->gen, gen + 1);
        futex_wake_shared(&s->gen);
    } else {
        while (atomic_load(&s->gen) == gen) {
            if (atomic_load(&s->abort)) break;
            futex_wait_shared(&s->gen, gen, 100);
        }
    }
    if (atomic_load(&s->abort)) {
        *aborted = 1;
        return TM3_NEVER;
    }
    return s->window;
}

void fabric_abort(struct fabric *f)
{
    atomic_store(&f->sync.abort, 1);
    atomic_fetch_add(&f->sync.gen, 1);
    futex_wake_shared(&f->sync.gen);
}
