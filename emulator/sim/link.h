/*
 * link.h - the inter-chip buses of the emulated TM3a and the shared region (the
 * "fabric") that holds them with the synchronisation state.
 *
 * All links and the synchronisation state live in one shared "fabric" memfd that
 * every chip process maps.  A link is a one-way point-to-point bus (src -> dst) with
 * a latency in cycles and a width in bits; it carries timestamped messages in a
 * single-producer single-consumer ring.  A message of B bits takes ceil(B / width)
 * cycles on the wires, starts when the link is free, and is seen by the receiver
 * `latency` cycles after its last beat (see docs/architecture.md).
 *
 * Time: the chips keep in step by the synchronisation kernel of sync.h, whose
 * state lives in the same region; this file is the wires.
 */
#ifndef TM3_LINK_H
#define TM3_LINK_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "sync.h"
#include "tm3_proto.h"

#define LINK_SLOTS 4096u           /* messages a link's ring holds (an untimed wave of a tile fits) */
#define LINK_PAYLOAD_BYTES 128u    /* largest message payload: 1024 bits */
#define LINK_DEFAULT_LATENCY 4u    /* cycles, see docs/architecture.md */
#define LINK_DEFAULT_WIDTH 64u     /* bits per cycle */
#define FABRIC_MAGIC 0x54334642u   /* "BF3T" */

/* One message as the receiver sees it. */
struct link_msg {
    uint64_t send_cycle;   /* cycle the first beat went on the wires */
    uint64_t arrive_cycle; /* cycle the receiver may act on it */
    uint16_t kind;         /* role-defined message kind */
    uint8_t src, dst;      /* chip indices */
    uint32_t bits;         /* payload bits (sets the wire time) */
    uint8_t payload[LINK_PAYLOAD_BYTES];
};

/* One direction of one bus, in shared memory.  Producer-owned fields are written
 * only by the sending chip, consumer-owned only by the receiving chip. */
struct link {
    uint32_t src, dst;
    uint32_t latency;       /* cycles from last beat to arrival, >= 1 */
    uint32_t width_bits;    /* bits per cycle, >= 1 */
    uint32_t zero_time;     /* this run is untimed: a message takes no wire time */
    uint32_t reserved;
    /* producer-owned */
    uint64_t next_free;     /* first cycle a new message may start */
    uint64_t msgs, bits, busy_cycles;
    _Alignas(64) _Atomic uint64_t head; /* messages pushed (producer) */
    _Alignas(64) _Atomic uint64_t tail; /* messages popped (consumer) */
    /* under the fabric lock: what the last snapshots of sender and receiver said */
    _Alignas(64) _Atomic uint64_t head_pub; /* messages the sender has committed */
    _Atomic uint64_t tail_pub;              /* messages the receiver has committed as taken */
    _Atomic uint64_t promise;               /* channel clock: nothing uncommitted arrives before it */
    struct link_msg slot[LINK_SLOTS];
};

/* Tracing (emulator/sim/trace_emu.h, docs/tracing.md).  Each chip records what it sends
 * into its own ring (single producer: that chip; single consumer: the board, which
 * drains the rings while a run goes on and merges them at its end).  A chip whose
 * ring is full waits for the board in wall time only; emulated time stands still. */
#define TRACE_RING_SLOTS 8192u

struct trace_slot {
    struct tm3_trace_rec rec;             /* native layout; encoded when written out */
    uint8_t data[TM3_TRACE_DATA_MAX];
};

struct trace_ring {
    _Alignas(64) _Atomic uint64_t head;   /* records pushed (the chip) */
    _Alignas(64) _Atomic uint64_t tail;   /* records taken (the board) */
    _Atomic uint64_t dropped;             /* records the chip gave up on (run aborted) */
    struct trace_slot slot[TRACE_RING_SLOTS];
};

/* The filter as chips apply it; written by the board only while no chip runs. */
struct fabric_trace {
    uint32_t enabled;                     /* chips install their tap at run begin */
    uint32_t link_mask;                   /* chip link ids to keep (no "0 = all" here) */
    uint32_t chip_mask;                   /* chips whose links are kept */
    uint32_t snap;                        /* data bytes kept, 0..TM3_TRACE_DATA_MAX */
    uint64_t from, to;                    /* send cycles kept: [from, to) */
    uint32_t nkinds;                      /* 0: every kind */
    uint16_t kinds[TM3_TRACE_MAX_KINDS];
    struct trace_ring ring[TM3_NUM_CHIPS];
};

/* The whole shared fabric region. */
struct fabric {
    uint32_t magic;
    uint32_t nchips;
    struct fabric_sync sync;
    struct link link[TM3_NUM_CHIPS * TM3_NUM_CHIPS]; /* index src * 4 + dst; src == dst unused */
    struct fabric_trace trace;
};

/* Tracing tap: called in the sending process for every message it sends, after
 * link_push decided its timing; `offered` is the cycle the sender offered it at. */
typedef void (*link_tap_fn)(void *ctx, const struct link *l, const struct link_msg *m, uint64_t offered);

/* Create the fabric memfd (all links latency / width); returns fd or -errno. */
int fabric_create(uint32_t latency, uint32_t width_bits, struct fabric **out);
/* Set every link's latency (cycles, >= 1); board side, while no chip runs.
 * Returns 0, or -EINVAL for 0. */
int fabric_set_latency(struct fabric *f, uint32_t latency);
/* Map a fabric from an inherited fd; returns 0 or -errno. */
int fabric_attach(int fd, struct fabric **out);
/* Unmap. */
void fabric_detach(struct fabric *f);

static inline struct link *fabric_link(struct fabric *f, unsigned src, unsigned dst)
{
    return &f->link[src * TM3_NUM_CHIPS + dst];
}

/* Wire timing of a message of `bits` offered at `now`: start and arrival cycles.
 * Does not change the link. */
void link_timing(const struct link *l, uint64_t now, uint32_t bits, uint64_t *start, uint64_t *arrive);
/* Push a message sent at `now` (producer side); fills m->send/arrive cycles.
 * Returns 0, or -1 if the ring is full (the role broke its flow control). */
int link_push(struct link *l, uint64_t now, struct link_msg *m);
/* Arrival cycle of the oldest unconsumed message, or TM3_NEVER (consumer side). */
uint64_t link_peek(struct link *l);
/* Pop the oldest message into *m (consumer side); 0, or -1 if empty. */
int link_pop(struct link *l, struct link_msg *m);
/* Messages pushed but not popped. */
uint64_t link_in_flight(struct link *l);

/* The clock of link src -> dst: no message pushed from now on may arrive before it. */
static inline uint64_t fabric_link_promise(struct fabric *f, unsigned src, unsigned dst)
{
    return atomic_load_explicit(&fabric_link(f, src, dst)->promise, memory_order_relaxed);
}

#endif
