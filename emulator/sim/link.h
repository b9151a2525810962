/*
 * link.h - the inter-chip buses of the emulated TM3a and the clock that keeps the
 * four chip processes in step.
 *
 * All links and the synchronisation state live in one shared "fabric" memfd that
 * every chip process maps.  A link is a one-way point-to-point bus (src -> dst) with
 * a latency in cycles and a width in bits; it carries timestamped messages in a
 * single-producer single-consumer ring.  A message of B bits takes ceil(B / width)
 * cycles on the wires, starts when the link is free, and is seen by the receiver
 * `latency` cycles after its last beat (see docs/architecture.md).
 *
 * Time: conservative synchronisation with channel clocks (Chandy-Misra-Bryant; the
 * scheme SST and ns-3 use between ranks, with link latency as lookahead), over
 * shared memory instead of null messages.  Each chip publishes, at the end of each
 * step, a snapshot of what it can still do: the cycle it has processed up to, its
 * earliest own event, a lower bound per destination on its own next send, and (once
 * per run) its reaction lookahead - per input and output link, the fewest cycles
 * from a message arriving to a message it causes being offered, or "never".  From
 * the snapshots and the messages committed to the rings, whoever publishes computes
 * every link's clock - "nothing not yet in the ring arrives before cycle X" - as the
 * shortest-path closure over the chips (what CMB's null messages converge to, in
 * one step rather than one round trip per lookahead), and from the clocks every
 * chip's horizon: the earliest arrival of any message it has not seen.  A chip may
 * process everything before its horizon; it sleeps when its next event (own or a
 * committed message) is not before it, and the publisher wakes exactly those
 * sleepers whose horizon moved past their next event.  A run ends when no chip has
 * anything left.  Links that carry nothing promise "never" and hold no one back.
 * The answers do not depend on OS scheduling: a chip only ever processes events
 * below a horizon that no later message can undercut, in time order.
 */
#ifndef TM3_LINK_H
#define TM3_LINK_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "tm3_proto.h"

#define TM3_NEVER UINT64_MAX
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

#define LINK_NO_PATH UINT32_MAX /* reaction lookahead: an input never causes a send */

/* One chip's published state (written by that chip under the fabric lock) and the
 * horizon others computed for it. */
struct chip_sync {
    uint64_t time;                               /* everything before this cycle is processed */
    uint64_t next_event;                         /* earliest own event of any kind, TM3_NEVER: none */
    uint64_t next_send[TM3_NUM_CHIPS];           /* lower bound of the next own send per destination */
    uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];/* [src][dst]: arrival on src->me to a send on me->dst */
    uint64_t horizon;                            /* computed: no unseen message arrives before it */
    uint64_t need;                               /* computed: its next event, own or a committed message */
    uint32_t mute;                               /* no input ever makes it send (react all never) */
    uint32_t sleeping;                           /* waiting for a publisher to wake it */
    uint32_t reserved;
    _Alignas(64) _Atomic uint32_t wake;          /* futex word, bumped by whoever wakes the chip */
    _Atomic uint32_t futex_waiting;              /* the chip is (about to be) in FUTEX_WAIT */
    /* this run's counters (written by the chip; read by the board after the run):
     * steps taken, waits for a wake, waits that slept in the kernel, waits a poll
     * ended, wakes this chip sent; nanoseconds of wall time in the role's work and
     * in synchronisation, and of CPU time (user + system) over the run */
    uint64_t steps, waits, futex_waits, spins_won, wakes_sent;
    uint64_t work_ns, sync_ns, cpu_ns;
    uint64_t late;                               /* messages handled after their arrival (--quantum) */
    _Atomic uint64_t progress;                   /* work the role has finished this run (chip_progress);
                                                    read live by the board (RUN_PROGRESS) */
    uint64_t jitter_state;                       /* this chip's generator for the test seam */
};

/* The synchronisation state of a run. */
struct fabric_sync {
    pthread_mutex_t lock;                        /* process-shared, robust: guards the snapshots */
    _Atomic uint32_t abort;                      /* nonzero: leave the run now */
    _Atomic uint32_t over;                       /* nonzero: no chip has anything left */
    uint32_t participants;                       /* bit i: chip i takes part in this run */
    uint32_t spin;                               /* polls before a waiting chip sleeps in the kernel */
    uint32_t yield;                              /* a waiting chip yields its core between polls */
    uint32_t quiet;                              /* under the lock: only sinks have work left */
    /* temporal decoupling (--quantum): 0 = exact channel clocks; else every chip runs
     * windows of this many cycles and meets the others at the end of each; a
     * message is seen from the window after the one it was sent in, and one that
     * arrived before that window began is handled at its start ("late") */
    uint32_t quantum_len;
    /* untimed (--fidelity untimed): roles do their work but model no time, and a
     * message takes no wire time; set by the board between runs */
    uint32_t untimed;
    uint32_t q_arrived, q_gen;                   /* under the lock: the window barrier */
    uint64_t q_start;                            /* start of the agreed next window */
    uint32_t jitter;                             /* test seam: nonzero seeds random sleeps at each step */
    /* every message offered before this cycle has been pushed (trace drain, CYCLE) */
    _Atomic uint64_t window;
    struct chip_sync chip[TM3_NUM_CHIPS];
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
    uint32_t quantum;       /* smallest link latency (every link has the same one today) */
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

/* ---- synchronisation (one chip's side) ---- */

/* What a chip publishes at the end of a step. */
struct sync_snapshot {
    uint64_t time;                     /* processed everything before this cycle */
    uint64_t next_event;               /* earliest own event, TM3_NEVER: none */
    uint64_t next_send[TM3_NUM_CHIPS]; /* per destination, TM3_NEVER: none without new input */
};

enum sync_status { SYNC_GO, SYNC_OVER, SYNC_ABORTED };

/* Prepare a run of the chips in `participants` starting at `start` (board side,
 * while no chip runs).  Messages an earlier run left in flight are dropped. */
void fabric_run_prepare(struct fabric *f, uint32_t participants, uint64_t start);
/* Chip `chip` joins the run with its reaction lookahead (react[src][dst], cycles or
 * LINK_NO_PATH).  Call once, after the role's run_begin, before the first step. */
void fabric_sync_join(struct fabric *f, unsigned chip, const uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS]);
/* Publish the snapshot, commit the chip's pushes and pops, and wait until it may
 * process something: SYNC_GO with *horizon (process every event before it),
 * SYNC_OVER (nothing is left anywhere), or SYNC_ABORTED. */
enum sync_status fabric_sync_step(struct fabric *f, unsigned chip, const struct sync_snapshot *snap,
                                  uint64_t *horizon);
/* Temporal decoupling: chip `chip` has done everything before `end` (its window)
 * and its next own event is `next_event`; commit and wait for the others.  SYNC_GO
 * with *start, the next window's start (the earliest event anywhere, at least
 * `end`), SYNC_OVER, or SYNC_ABORTED. */
enum sync_status fabric_quantum_barrier(struct fabric *f, unsigned chip, uint64_t end, uint64_t next_event,
                                        uint64_t *start);
/* Mid-step, the link chip -> dst is full: publish "nothing before `now`" (the role
 * processes in time order), commit, and wait for the receiver to take messages.
 * 0 when there is room, -1 on abort, -2 when the receiver can never take the oldest
 * message before this chip goes on (the role sent faster than its flow control). */
int fabric_sync_wait_room(struct fabric *f, unsigned chip, unsigned dst, uint64_t now);
/* The clock of link src -> dst: no message pushed from now on may arrive before it. */
static inline uint64_t fabric_link_promise(struct fabric *f, unsigned src, unsigned dst)
{
    return atomic_load_explicit(&fabric_link(f, src, dst)->promise, memory_order_relaxed);
}
/* Abort the current run and wake every waiter (board, or a chip that failed). */
void fabric_abort(struct fabric *f);

#endif
