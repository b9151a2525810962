/*
 * chip.h - one TM3a FPGA: the runtime every chip role runs on, the role interface
 * ("bitstream"), the control messages between the board and its chips, and the
 * chip process, which runs one chip (the default, per-chip placement) or several.
 *
 * A chip starts blank.  The board sends it PROGRAM (a role and eight
 * parameters); the role validates them and sets itself up.  On RUN the chip joins
 * the synchronisation of sync.h: it states its reaction lookahead once, then in
 * each step lets its role process everything before its horizon [t, H) (messages
 * arriving, its own events, in time order) and publishes what it may still do -
 * its next event and a lower bound per destination on its next send.  A role can
 * be written cycle-stepped (step every cycle of the span) or transaction-timed
 * (jump from event to event); both see the same links and the same clock.  Chips
 * placed in one process keep their own SRAM, role state, links and timing; the
 * process runs whichever of them may go.
 */
#ifndef TM3_CHIP_H
#define TM3_CHIP_H

#include <stddef.h>
#include <stdint.h>

#include "link.h"
#include "sram.h"
#include "tm3_proto.h"

struct chip_host; /* the process that runs the chip (chip.c) */

/* What a role sees of its chip. */
struct chip_ctx {
    unsigned index;           /* chip 0..3 */
    struct sram sram;         /* this chip's 2 MiB */
    struct fabric *fabric;    /* links and barrier */
    uint64_t window_end;      /* end of the current step's span (exclusive): its horizon */
    const char *role_name;    /* for messages */
    int aborted;              /* a send found the run aborted */
    uint64_t window_start;    /* --quantum: the window's start; only messages sent before it are seen */
    int decoupled;            /* --quantum is on for this run */
    uint64_t last_active;     /* last cycle this chip did anything, TM3_NEVER if none */
    link_tap_fn tap;          /* tracing tap, NULL when off */
    void *tap_ctx;
    struct chip_host *host;   /* its process; NULL outside one (tests): a full link is then an error */
    char errmsg[128];         /* a role's error text */
};

/* A role: the chip's "bitstream".  State lives in `state` (state_bytes, zeroed at
 * PROGRAM).  All functions return 0 or a TM3_E_* code. */
struct chip_role_ops {
    uint32_t role;            /* TM3_ROLE_* */
    size_t state_bytes;
    /* Check the parameters and set up; refusing leaves the chip as it was. */
    int (*program)(struct chip_ctx *c, void *state, const uint32_t params[TM3_NUM_PARAMS]);
    /* A run begins at `start`. */
    int (*run_begin)(struct chip_ctx *c, void *state, uint64_t start);
    /* Do everything that happens in [start, end). */
    int (*run_window)(struct chip_ctx *c, void *state, uint64_t start, uint64_t end);
    /* Earliest cycle >= end at which the role has work of its own, or TM3_NEVER. */
    uint64_t (*next_event)(struct chip_ctx *c, void *state);
    /* Lookahead (optional; without it: next_event, and 0 for every reaction):
     * next_send - a lower bound of the cycle the role next offers a message to
     * `dst` if nothing more arrives (TM3_NEVER: never); reaction - the fewest cycles
     * from a message arriving from `src` to a message it causes being offered to
     * `dst`, or LINK_NO_PATH if it never causes one (asked once per run, after
     * run_begin).  A message that breaks them stops the run with an error. */
    uint64_t (*next_send)(struct chip_ctx *c, void *state, unsigned dst);
    uint32_t (*reaction)(struct chip_ctx *c, void *state, unsigned src, unsigned dst);
    /* The run is over; is the role's work complete?  0 or an error code. */
    int (*run_end)(struct chip_ctx *c, void *state);
    /* Optional: free what the role allocated beyond its state (before the state is freed). */
    void (*release)(void *state);
};

/* Finds a role's operations by its TM3_ROLE_* number, NULL if not built in; the
 * role table itself lives above this runtime (emulator/roles/roles.h). */
typedef const struct chip_role_ops *(*chip_role_lookup_fn)(uint32_t role);

/* A role's window [.., end) as the merge in time order of its own sends and its
 * arrivals (an arrival first on a tie): send_time gives the cycle of the role's
 * next send (TM3_NEVER: none), send makes that send, receive takes one arrival.
 * Returns 0, or the first error of send or receive. */
int chip_window_merge(struct chip_ctx *c, void *state, uint64_t end, uint64_t (*send_time)(struct chip_ctx *, void *),
                      int (*send)(struct chip_ctx *, void *, uint64_t),
                      int (*receive)(struct chip_ctx *, void *, const struct link_msg *));

/* A role's refusal or error: "ROLE on chip N: message" into c->errmsg; returns
 * TM3_E_ROLE (the code a role returns for it). */
int chip_refuse(struct chip_ctx *c, const char *role, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/* Send `bits` of payload to chip `dst`, offered at cycle `now` (inside the current
 * step's span).  A full link waits for the receiver.  Returns 0, or TM3_E_INTERNAL
 * if the message breaks the link's promised clock or the link can never drain (a
 * lookahead or flow-control bug of the role) - or the run was aborted while it
 * waited (c->aborted set; the role just returns the code).  *arrive, if given,
 * gets the arrival cycle. */
int chip_send(struct chip_ctx *c, unsigned dst, uint64_t now, uint16_t kind,
              const void *payload, uint32_t bits, uint64_t *arrive);
/* Take the earliest message arriving before `before` from any input link (ties go
 * to the lower sender index).  Returns 1 with *m filled, 0 if none. */
int chip_recv(struct chip_ctx *c, uint64_t before, struct link_msg *m);
/* Arrival cycle of the message chip_recv(c, before, ...) would return, or TM3_NEVER. */
uint64_t chip_peek(struct chip_ctx *c, uint64_t before);
/* First cycle the link to `dst` can start a new message. */
uint64_t chip_link_free(struct chip_ctx *c, unsigned dst);
/* Is this run untimed (--fidelity untimed)?  Roles then do all their work - the
 * same messages, the same arithmetic - but spend no cycles on it. */
static inline int chip_untimed(const struct chip_ctx *c)
{
    return c->fabric->sync.untimed != 0;
}
/* Ray groups an untimed run keeps in flight per tile: the jig holds back the rest
 * until results come back, the hierarchy unit has a controller for each, and a
 * link's ring (LINK_SLOTS) holds a whole wave. */
#define CHIP_UNTIMED_WAVE 4096u
/* Publish how much of its work the role has finished in this run (RUN_PROGRESS:
 * the jig counts eye rays with results).  For a host's progress display only. */
static inline void chip_progress(struct chip_ctx *c, uint64_t done)
{
    atomic_store_explicit(&c->fabric->sync.chip[c->index].progress, done, memory_order_relaxed);
}
/* Note that the chip did something at `cycle` (sets the run's length). */
static inline void chip_active(struct chip_ctx *c, uint64_t cycle)
{
    if (c->last_active == TM3_NEVER || cycle > c->last_active) c->last_active = cycle;
}

/* ---- board <-> chip control channel (SOCK_SEQPACKET, one message per packet) ---- */
enum ctl_type {
    CTL_PROGRAM = 1, /* board -> chip: role, params */
    CTL_RESET,       /* board -> chip: back to blank */
    CTL_RUN,         /* board -> chip: run from `cycle` */
    CTL_QUIT,        /* board -> chip: exit */
    CTL_REPLY,       /* chip -> board: answer to PROGRAM / RESET (status) */
    CTL_RUN_DONE,    /* chip -> board: run over (status, last_active, aborted) */
};

struct ctl_msg {
    uint32_t type;
    uint32_t seq;           /* board -> chip: numbered per chip; chip -> board: the seq answered */
    uint32_t role;
    uint32_t params[TM3_NUM_PARAMS];
    uint32_t status;        /* TM3_OK or TM3_E_* */
    uint32_t aborted;
    uint64_t cycle;         /* RUN: start cycle */
    uint64_t last_active;   /* RUN_DONE: last active cycle or TM3_NEVER */
    char text[128];         /* error text */
};

/* A chip process running the chips in the mask `chips` (placement): for each chip i
 * in it, its control socket ctl[i] and SRAM fd sram_fd[i]; the fabric fd; roles
 * PROGRAM names come from role_find.  Serves until the board has gone or every
 * chip had its QUIT; returns the process exit code. */
int chip_host_main(uint32_t chips, const int ctl[TM3_NUM_CHIPS], const int sram_fd[TM3_NUM_CHIPS], int fabric_fd,
                   chip_role_lookup_fn role_find);

#endif
