/*
 * sync.h - the synchronisation kernel: how the chips of the emulated TM3a keep in
 * step, whichever processes they are placed in (docs/architecture.md "Time and
 * determinism", "Placement").
 *
 * Conservative synchronisation with channel clocks (Chandy-Misra-Bryant; the scheme
 * SST and ns-3 use between ranks, with link latency as lookahead), over shared
 * memory instead of null messages.  Each chip publishes, at the end of each step, a
 * snapshot of what it can still do: the cycle it has processed up to, its earliest
 * own event, a lower bound per destination on its own next send, and (once per run)
 * its reaction lookahead - per input and output link, the fewest cycles from a
 * message arriving to a message it causes being offered, or "never".  From the
 * snapshots and the messages committed to the rings, whoever publishes computes
 * every link's clock - "nothing not yet in the ring arrives before cycle X" - as the
 * shortest-path closure over the chips (what CMB's null messages converge to, in
 * one step rather than one round trip per lookahead), and from the clocks every
 * chip's horizon: the earliest arrival of any message it has not seen.  A chip may
 * process everything before its horizon.  A run ends when no chip has anything left.
 *
 * Placement (SST's components on ranks): a process may run several chips.  Its
 * scheduler (struct sync_proc) publishes what its chips did, runs whichever of them
 * may go, and sleeps on the process's wake word only when none can; the publisher
 * of another process wakes exactly the processes with a chip its closure let go.
 * Between two chips of one process a message costs no syscall and no wait.  The
 * answers do not depend on placement or OS scheduling: a chip only ever processes
 * events below a horizon that no later message can undercut, in time order.
 */
#ifndef TM3_SYNC_H
#define TM3_SYNC_H

#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>

#include "tm3_proto.h"

#define TM3_NEVER UINT64_MAX
#define LINK_NO_PATH UINT32_MAX /* reaction lookahead: an input never causes a send */

/* One chip's published state (written by that chip's process under the fabric
 * lock) and the horizon others computed for it. */
struct chip_sync {
    uint64_t time;                               /* everything before this cycle is processed */
    uint64_t next_event;                         /* earliest own event of any kind, TM3_NEVER: none */
    uint64_t next_send[TM3_NUM_CHIPS];           /* lower bound of the next own send per destination */
    uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];/* [src][dst]: arrival on src->me to a send on me->dst */
    uint64_t horizon;                            /* computed: no unseen message arrives before it */
    uint64_t need;                               /* computed: its next event, own or a committed message */
    uint32_t mute;                               /* no input ever makes it send (react all never) */
    uint32_t sleeping;                           /* its process waits for a publisher to wake it */
    uint32_t room_for;                           /* a chip index: waits mid-step for room on the link to it;
                                                    TM3_NUM_CHIPS: does not */
    uint32_t proc;                               /* the process that runs it (its wake word); the board's placement */
    /* this run's counters (written by the chip's process; read by the board after
     * the run): steps taken, waits for a wake, waits that slept in the kernel, waits
     * a poll ended, wakes sent; nanoseconds of wall time in the role's work and in
     * synchronisation, and of CPU time (user + system) over the run.  A process's
     * waits, sync and CPU time are counted on its lowest chip in the run (zero on
     * the others), so that sums over the chips count each process once. */
    uint64_t steps, waits, futex_waits, spins_won, wakes_sent;
    uint64_t work_ns, sync_ns, cpu_ns;
    uint64_t late;                               /* messages handled after their arrival (--quantum) */
    _Atomic uint64_t progress;                   /* work the role has finished this run (chip_progress);
                                                    read live by the board (RUN_PROGRESS) */
    uint64_t jitter_state;                       /* this chip's generator for the test seam */
};

/* One chip process's wake word. */
struct proc_wake {
    _Alignas(64) _Atomic uint32_t word;          /* futex word, bumped by whoever wakes the process */
    _Atomic uint32_t futex_waiting;              /* the process is (about to be) in FUTEX_WAIT */
};

/* How a process waits when none of its chips may go. */
enum sync_wait_policy {
    SYNC_WAIT_AUTO,  /* spin when every chip process has a core (sched_getaffinity), else yield */
    SYNC_WAIT_SPIN,  /* poll with the pause instruction, then sleep in the kernel */
    SYNC_WAIT_YIELD, /* poll yielding the core, then sleep in the kernel */
    SYNC_WAIT_FIXED, /* exactly `spin` polls, yielding if `yield` (TM3_SYNC_SPIN / TM3_SYNC_YIELD; benches) */
};

/* The synchronisation state of a run. */
struct fabric_sync {
    pthread_mutex_t lock;                        /* process-shared, robust: guards the snapshots */
    _Atomic uint32_t abort;                      /* nonzero: leave the run now */
    _Atomic uint32_t over;                       /* nonzero: no chip has anything left */
    uint32_t participants;                       /* bit i: chip i takes part in this run */
    uint32_t wait_policy;                        /* enum sync_wait_policy (the board's --sync-wait) */
    uint32_t spin;                               /* SYNC_WAIT_FIXED: polls before sleeping in the kernel */
    uint32_t yield;                              /* SYNC_WAIT_FIXED: a poll yields the core */
    uint32_t nprocs;                             /* chip processes of the placement (SYNC_WAIT_AUTO) */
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
    struct proc_wake proc[TM3_NUM_CHIPS];
};

struct fabric;

/* What a chip publishes at the end of a step. */
struct sync_snapshot {
    uint64_t time;                     /* processed everything before this cycle */
    uint64_t next_event;               /* earliest own event, TM3_NEVER: none */
    uint64_t next_send[TM3_NUM_CHIPS]; /* per destination, TM3_NEVER: none without new input */
};

enum sync_status { SYNC_GO, SYNC_OVER, SYNC_ABORTED };

/* What a chip that found its output link full learns (sync_proc_room). */
enum sync_room {
    SYNC_ROOM_FREE,    /* the link has room now */
    SYNC_ROOM_WAIT,    /* not yet: the receiver may still take messages (run others, or wait) */
    SYNC_ROOM_NEVER,   /* the receiver can never take the oldest message before this chip goes on */
    SYNC_ROOM_ABORTED, /* the run was aborted */
};

/* ---- the board's side (no chip runs) ---- */

/* Prepare a run of the chips in `participants` starting at `start`.  Messages an
 * earlier run left in flight are dropped. */
void fabric_run_prepare(struct fabric *f, uint32_t participants, uint64_t start);
/* Abort the current run and wake every waiting process (board, or a chip that failed). */
void fabric_abort(struct fabric *f);
/* Wait policy from the environment (TM3_SYNC_WAIT=auto|spin|yield, or TM3_SYNC_SPIN /
 * TM3_SYNC_YIELD for a fixed one), into f->sync; fabric_create calls it. */
void fabric_sync_defaults(struct fabric *f);

/* ---- one process's side ---- */

/* Chip `chip` joins the run with its reaction lookahead (react[src][dst], cycles or
 * LINK_NO_PATH).  Call once, after the role's run_begin, before the first step. */
void fabric_sync_join(struct fabric *f, unsigned chip, const uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS]);

/* A process's scheduler of its chips in a run (process-local memory). */
struct sync_proc {
    struct fabric *f;
    unsigned proc;                      /* its wake word */
    uint32_t local;                     /* chips this process runs */
    uint32_t joined;                    /* chips in the current run */
    uint32_t busy;                      /* chips inside a step (on the stack) */
    unsigned lead;                      /* lowest joined chip: the process's counters go there */
    uint32_t spin, yield;               /* the waiting policy in force */
    uint32_t seen;                      /* wake word read before the process went to sleep */
    uint8_t state[TM3_NUM_CHIPS];       /* per chip: enum in sync.c */
    struct sync_snapshot snap[TM3_NUM_CHIPS]; /* to publish (exact) */
    uint64_t end[TM3_NUM_CHIPS];        /* --quantum: its window's end ... */
    uint64_t next[TM3_NUM_CHIPS];       /* ... and its next own event */
    uint32_t gen[TM3_NUM_CHIPS];        /* --quantum: the barrier generation it waits past */
};

/* Set up the scheduler of process `proc` running the chips in `local`. */
void sync_proc_init(struct sync_proc *p, struct fabric *f, unsigned proc, uint32_t local);
/* A run begins with the chips in `joined` (each has joined; exact runs then offer a
 * first snapshot, quantum runs start with a window at `start`). */
void sync_proc_begin(struct sync_proc *p, uint32_t joined, uint64_t start);
/* Chip `chip` has done its step: publish `snap` at the next turn (exact runs). */
void sync_proc_offer(struct sync_proc *p, unsigned chip, const struct sync_snapshot *snap);
/* Chip `chip` has done everything before `end` and its next own event is `next`:
 * it enters the window barrier at the next turn (--quantum). */
void sync_proc_arrive(struct sync_proc *p, unsigned chip, uint64_t end, uint64_t next);
/* One turn: publish what the process's chips did, compute the clocks, pick a chip
 * that may go and is not busy.  SYNC_GO: run chip *chip's step up to *at (exact:
 * its horizon) or from *at (--quantum: its window's start); SYNC_OVER / SYNC_ABORTED:
 * the run has ended for every joined chip; *chip = TM3_NUM_CHIPS with SYNC_GO: none
 * may go now (call sync_proc_wait, or do other work first). */
enum sync_status sync_proc_next(struct sync_proc *p, unsigned *chip, uint64_t *at);
/* Sleep until a publisher wakes the process, the run aborts, or timeout_ms passes
 * (< 0: no limit): poll first (spin or yield), then the kernel. */
void sync_proc_wait(struct sync_proc *p, int timeout_ms);
/* Mid-step, chip `chip`'s link to `dst` is full: publish "nothing before `now`" (a
 * role works in time order), commit, and say whether there is room. */
enum sync_room sync_proc_room(struct sync_proc *p, unsigned chip, unsigned dst, uint64_t now);
/* Add the process's wall time outside its chips' steps and its CPU time to its lead chip. */
void sync_proc_account(struct sync_proc *p, uint64_t sync_ns, uint64_t cpu_ns);

/* A one-chip process stepping chip `chip` in a loop (tests, benches): publish the
 * snapshot, commit, wait until it may go: SYNC_GO with *horizon, SYNC_OVER or
 * SYNC_ABORTED.  `p` must have been set up with sync_proc_init and sync_proc_begin
 * for that one chip. */
enum sync_status sync_proc_step(struct sync_proc *p, unsigned chip, const struct sync_snapshot *snap,
                                uint64_t *horizon);

#endif
