/*
 * link.h - the inter-chip buses of the emulated TM3a and the clock that keeps the
 * four chip processes in step.
 *
 * All links and the synchronisation page live in one shared "fabric" memfd that
 * every chip process maps.  A link is a one-way point-to-point bus (src -> dst) with
 * a latency in cycles and a width in bits; it carries timestamped messages in a
 * single-producer single-consumer ring.  A message of B bits takes ceil(B / width)
 * cycles on the wires, starts when the link is free, and is seen by the receiver
 * `latency` cycles after its last beat (see docs/architecture.md).
 *
 * Time advances in windows.  Because every message arrives at least `quantum`
 * (the smallest link latency) cycles after it is sent, the chips can each run the
 * window [T, T + quantum) without hearing from each other; at its end they meet
 * at a barrier and agree on the next T: the earliest pending event anywhere.  Idle
 * stretches are skipped, busy ones are stepped.  The result does not depend on OS
 * scheduling: it is the conservative lookahead scheme of FireSim's token links and
 * Simics' link timing, in its barrier (YAWNS) form.
 */
#ifndef TM3_LINK_H
#define TM3_LINK_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "tm3_proto.h"

#define TM3_NEVER UINT64_MAX
#define LINK_SLOTS 256u            /* messages a link can hold in flight */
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
    /* producer-owned */
    uint64_t next_free;     /* first cycle a new message may start */
    uint64_t msgs, bits, busy_cycles;
    _Alignas(64) _Atomic uint64_t head; /* messages pushed (producer) */
    _Alignas(64) _Atomic uint64_t tail; /* messages popped (consumer) */
    struct link_msg slot[LINK_SLOTS];
};

/* The barrier at the end of each window. */
struct fabric_sync {
    _Alignas(64) _Atomic uint32_t gen;  /* bumped when a window is agreed */
    _Atomic uint32_t arrived;           /* participants at the barrier */
    _Atomic uint32_t abort;             /* nonzero: leave the run now */
    uint32_t participants;              /* bit i: chip i takes part in this run */
    uint64_t window;                    /* start of the agreed next window */
    uint64_t proposal[TM3_NUM_CHIPS];   /* each chip's earliest pending event */
};

/* Tracing (emulator/trace_emu.h, docs/tracing.md).  Each chip records what it sends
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
    uint32_t quantum;       /* window length = smallest link latency */
    uint32_t reserved;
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

/* Prepare the barrier for a run of the chips in `participants` starting at `start`
 * (board side, while no chip runs). */
void fabric_run_prepare(struct fabric *f, uint32_t participants, uint64_t start);
/* Chip `chip` proposes its earliest pending event and waits for the others.
 * Returns the agreed start of the next window (TM3_NEVER: the run is over), or
 * sets *aborted and returns TM3_NEVER when the run was aborted. */
uint64_t fabric_barrier(struct fabric *f, unsigned chip, uint64_t proposal, int *aborted);
/* Abort the current run and wake every waiter (board, or a chip that failed). */
void fabric_abort(struct fabric *f);

#endif
