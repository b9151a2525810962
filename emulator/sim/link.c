/*
 * link.c - the shared fabric region (create, attach) and the inter-chip links in
 * it: SPSC rings with wire timing.  See link.h; the synchronisation that uses
 * them is sync.c.
 */
#include "link.h"

#include <errno.h>
#include <pthread.h>
#include <sys/mman.h>
#include <unistd.h>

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
    fabric_sync_defaults(f);
    f->magic = FABRIC_MAGIC;
    f->nchips = TM3_NUM_CHIPS;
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


