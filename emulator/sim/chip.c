/*
 * chip.c - the chip process runtime: the control loop that takes PROGRAM / RESET /
 * RUN / QUIT from the board, the step loop of a run, and the send/receive calls
 * roles use.  See chip.h.
 */
#include "chip.h"
#include "trace_emu.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

int chip_window_merge(struct chip_ctx *c, void *state, uint64_t end, uint64_t (*send_time)(struct chip_ctx *, void *),
                      int (*send)(struct chip_ctx *, void *, uint64_t),
                      int (*receive)(struct chip_ctx *, void *, const struct link_msg *))
{
    for (;;) {
        uint64_t ta = chip_peek(c, end), ts = send_time(c, state);
        int rc;
        if (ts < end && ts < ta) {
            rc = send(c, state, ts);
        } else if (ta < end) {
            struct link_msg m;
            chip_recv(c, end, &m);
            rc = receive(c, state, &m);
        } else {
            break;
        }
        if (rc) return rc;
    }
    return 0;
}

int chip_refuse(struct chip_ctx *c, const char *role, const char *fmt, ...)
{
    int n = snprintf(c->errmsg, sizeof c->errmsg, "%s on chip %u: ", role, c->index);
    if (n >= 0 && (size_t)n < sizeof c->errmsg) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(c->errmsg + n, sizeof c->errmsg - (size_t)n, fmt, ap);
        va_end(ap);
    }
    return TM3_E_ROLE;
}

int chip_send(struct chip_ctx *c, unsigned dst, uint64_t now, uint16_t kind,
              const void *payload, uint32_t bits, uint64_t *arrive)
{
    if (dst >= TM3_NUM_CHIPS || dst == c->index || bits > LINK_PAYLOAD_BYTES * 8) {
        snprintf(c->errmsg, sizeof c->errmsg, "chip %u: bad send to %u (%u bits)", c->index, dst, bits);
        return TM3_E_INTERNAL;
    }
    struct link *l = fabric_link(c->fabric, c->index, dst);
    struct link_msg m;
    m.kind = kind;
    m.bits = bits;
    memset(m.payload, 0, sizeof m.payload);
    memcpy(m.payload, payload, (bits + 7) / 8);
    uint64_t start, at;
    link_timing(l, now, bits, &start, &at);
    uint64_t promised = fabric_link_promise(c->fabric, c->index, dst);
    if (at < promised) {
        snprintf(c->errmsg, sizeof c->errmsg,
                 "chip %u (%s): lookahead broken: message to chip %u at cycle %llu, link promised %llu",
                 c->index, c->role_name, dst, (unsigned long long)at, (unsigned long long)promised);
        return TM3_E_INTERNAL;
    }
    while (link_push(l, now, &m) != 0) {
        int rc = fabric_sync_wait_room(c->fabric, c->index, dst, now);
        if (rc == -1) {
            c->aborted = 1;
            snprintf(c->errmsg, sizeof c->errmsg, "chip %u: run aborted", c->index);
            return TM3_E_INTERNAL;
        }
        if (rc == -2) {
            snprintf(c->errmsg, sizeof c->errmsg, "chip %u (%s): link to chip %u overflowed (%u in flight)",
                     c->index, c->role_name, dst, LINK_SLOTS);
            return TM3_E_INTERNAL;
        }
    }
    if (c->tap) c->tap(c->tap_ctx, l, &m, now);
    if (arrive) *arrive = m.arrive_cycle;
    return 0;
}

/* Arrival of link l's oldest message as this chip sees it, or TM3_NEVER.  With
 * --quantum: only messages sent before the window began, and one that arrived
 * before it counts as arriving at its start. */
static uint64_t input_arrival(const struct chip_ctx *c, struct link *l)
{
    uint64_t tail = atomic_load_explicit(&l->tail, memory_order_relaxed);
    uint64_t head = atomic_load_explicit(&l->head, memory_order_acquire);
    if (head == tail) return TM3_NEVER;
    const struct link_msg *m = &l->slot[tail % LINK_SLOTS];
    if (!c->decoupled) return m->arrive_cycle;
    if (m->send_cycle >= c->window_start) return TM3_NEVER;
    return m->arrive_cycle > c->window_start ? m->arrive_cycle : c->window_start;
}

/* The input link whose oldest message arrives first and before `before`
 * (ties to the lower sender), or TM3_NUM_CHIPS; *t gets that arrival. */
static unsigned earliest_input(struct chip_ctx *c, uint64_t before, uint64_t *t)
{
    unsigned best = TM3_NUM_CHIPS;
    uint64_t best_t = TM3_NEVER;
    for (unsigned s = 0; s < TM3_NUM_CHIPS; s++) {
        if (s == c->index) continue;
        uint64_t a = input_arrival(c, fabric_link(c->fabric, s, c->index));
        if (a < before && a < best_t) {
            best_t = a;
            best = s;
        }
    }
    *t = best_t;
    return best;
}

int chip_recv(struct chip_ctx *c, uint64_t before, struct link_msg *m)
{
    uint64_t t;
    unsigned s = earliest_input(c, before, &t);
    if (s == TM3_NUM_CHIPS) return 0;
    link_pop(fabric_link(c->fabric, s, c->index), m);
    if (m->arrive_cycle < t) { /* --quantum: handled late, at the window's start */
        m->arrive_cycle = t;
        c->fabric->sync.chip[c->index].late++;
    }
    return 1;
}

uint64_t chip_peek(struct chip_ctx *c, uint64_t before)
{
    uint64_t t;
    earliest_input(c, before, &t);
    return t;
}

uint64_t chip_link_free(struct chip_ctx *c, unsigned dst)
{
    return fabric_link(c->fabric, c->index, dst)->next_free;
}

static uint64_t mono_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

/* User + system CPU time of this process so far. */
static uint64_t cpu_ns_now(void)
{
    struct rusage r;
    if (getrusage(RUSAGE_SELF, &r) != 0) return 0;
    return ((uint64_t)r.ru_utime.tv_sec + (uint64_t)r.ru_stime.tv_sec) * 1000000000u +
           ((uint64_t)r.ru_utime.tv_usec + (uint64_t)r.ru_stime.tv_usec) * 1000u;
}

/* The role's snapshot after it has processed everything before t. */
static void chip_snapshot(struct chip_ctx *c, const struct chip_role_ops *ops, void *state, uint64_t t,
                          struct sync_snapshot *snap)
{
    snap->time = t;
    snap->next_event = ops->next_event(c, state);
    for (unsigned d = 0; d < TM3_NUM_CHIPS; d++)
        snap->next_send[d] = d == c->index ? TM3_NEVER : ops->next_send ? ops->next_send(c, state, d) : snap->next_event;
}

/* A role's own event at `next` lies before `done`, the cycle it has finished: an error. */
static int chip_event_in_past(struct chip_ctx *c, uint64_t next, uint64_t done)
{
    snprintf(c->errmsg, sizeof c->errmsg, "chip %u (%s): event at cycle %llu, before cycle %llu it has finished",
             c->index, c->role_name, (unsigned long long)next, (unsigned long long)done);
    return TM3_E_INTERNAL;
}

/* A run with --quantum: windows of q cycles from `t`, a barrier after each, until
 * nothing is left anywhere; 0 or an error (*aborted set on an abort). */
static int chip_run_decoupled(struct chip_ctx *c, const struct chip_role_ops *ops, void *state, uint64_t t, uint32_t q,
                              int *aborted)
{
    struct chip_sync *cs = &c->fabric->sync.chip[c->index];
    uint64_t t0 = mono_ns();
    for (;;) {
        uint64_t end = t > TM3_NEVER - q ? TM3_NEVER : t + q;
        c->window_start = t;
        c->window_end = end;
        int rc = ops->run_window(c, state, t, end);
        if (rc) return rc;
        uint64_t next = ops->next_event(c, state);
        if (next < end) return chip_event_in_past(c, next, end);
        uint64_t t1 = mono_ns();
        cs->work_ns += t1 - t0;
        enum sync_status st = fabric_quantum_barrier(c->fabric, c->index, end, next, &t);
        t0 = mono_ns();
        cs->sync_ns += t0 - t1;
        if (st == SYNC_ABORTED) *aborted = 1;
        if (st != SYNC_GO) return 0;
    }
}

/* One run: steps until no chip has anything left, or an abort. */
static void chip_run(struct chip_ctx *c, const struct chip_role_ops *ops, void *state,
                     uint64_t start, struct ctl_msg *done)
{
    c->tap = trace_chip_tap_for(c->fabric); /* tracing: the board armed it before RUN */
    c->tap_ctx = c->fabric;
    c->aborted = 0;
    c->role_name = tm3_role_name(ops->role);
    int rc = ops->run_begin ? ops->run_begin(c, state, start) : 0;
    int aborted = 0;
    uint64_t t = start;
    c->last_active = TM3_NEVER;
    if (rc == 0) {
        uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
            for (unsigned d = 0; d < TM3_NUM_CHIPS; d++)
                react[k][d] = k == c->index || d == c->index ? LINK_NO_PATH : ops->reaction ? ops->reaction(c, state, k, d) : 0;
        fabric_sync_join(c->fabric, c->index, react);
    }
    struct chip_sync *cs = &c->fabric->sync.chip[c->index];
    uint64_t cpu0 = cpu_ns_now(), t0 = mono_ns();
    uint32_t q = c->fabric->sync.quantum_len;
    c->decoupled = q != 0;
    if (rc == 0 && q) rc = chip_run_decoupled(c, ops, state, t, q, &aborted);
    while (rc == 0 && !q) { /* exact: steps to each horizon */
        struct sync_snapshot snap;
        chip_snapshot(c, ops, state, t, &snap);
        if (snap.next_event < t) {
            rc = chip_event_in_past(c, snap.next_event, t);
            break;
        }
        uint64_t h;
        enum sync_status st = fabric_sync_step(c->fabric, c->index, &snap, &h);
        uint64_t t1 = mono_ns();
        cs->sync_ns += t1 - t0;
        if (st == SYNC_ABORTED) aborted = 1;
        if (st != SYNC_GO) break;
        c->window_end = h;
        rc = ops->run_window(c, state, t, h);
        t = h;
        t0 = mono_ns();
        cs->work_ns += t0 - t1;
    }
    cs->cpu_ns = cpu_ns_now() - cpu0;
    if (rc != 0 && c->aborted) {
        rc = 0; /* the run was aborted under a waiting send: not this chip's error */
        aborted = 1;
    }
    if (rc != 0) fabric_abort(c->fabric); /* the others must not wait for us */
    if (rc == 0 && !aborted && ops->run_end) rc = ops->run_end(c, state);
    done->type = CTL_RUN_DONE;
    done->status = (uint32_t)rc;
    done->aborted = (uint32_t)aborted;
    done->last_active = c->last_active;
    snprintf(done->text, sizeof done->text, "%s", rc ? c->errmsg : "");
}

/* Free a role's state and what it allocated. */
static void chip_state_free(const struct chip_role_ops *ops, void *state)
{
    if (state && ops && ops->release) ops->release(state);
    free(state);
}

int chip_main(unsigned index, int ctl, int sram_fd, int fabric_fd, chip_role_lookup_fn role_find)
{
    struct chip_ctx c;
    memset(&c, 0, sizeof c);
    c.index = index;
    c.last_active = TM3_NEVER;
    if (sram_attach(&c.sram, sram_fd, TM3_SRAM_BYTES) != 0 || fabric_attach(fabric_fd, &c.fabric) != 0) {
        fprintf(stderr, "tm3emu chip %u: cannot map SRAM or fabric: %s\n", index, strerror(errno));
        return 3;
    }
    const struct chip_role_ops *ops = NULL;
    void *state = NULL;
    for (;;) {
        struct ctl_msg m, r;
        ssize_t n = recv(ctl, &m, sizeof m, 0);
        if (n == 0) break; /* board gone */
        if (n < 0) {
            if (errno == EINTR) continue;
            break;
        }
        if ((size_t)n != sizeof m) continue; /* the board sends whole messages only */
        memset(&r, 0, sizeof r);
        r.type = CTL_REPLY;
        r.seq = m.seq; /* so the board can tell this answer from a late one */
        switch (m.type) {
        case CTL_PROGRAM: {
            const struct chip_role_ops *nops = role_find(m.role);
            void *nstate = nops ? calloc(1, nops->state_bytes ? nops->state_bytes : 1) : NULL;
            c.errmsg[0] = 0;
            if (!nops) r.status = TM3_E_ROLE;
            else if (!nstate) r.status = TM3_E_INTERNAL;
            else r.status = (uint32_t)nops->program(&c, nstate, m.params);
            if (r.status == TM3_OK) {
                chip_state_free(ops, state);
                ops = nops;
                state = nstate;
            } else {
                free(nstate);
            }
            snprintf(r.text, sizeof r.text, "%s", c.errmsg);
            break;
        }
        case CTL_RESET:
            chip_state_free(ops, state);
            state = NULL;
            ops = NULL;
            break;
        case CTL_RUN:
            if (!ops) {
                r.type = CTL_RUN_DONE;
                r.status = TM3_E_ROLE;
                r.last_active = TM3_NEVER;
            } else {
                chip_run(&c, ops, state, m.cycle, &r);
            }
            break;
        case CTL_QUIT:
            chip_state_free(ops, state);
            return 0;
        default:
            r.status = TM3_E_INVAL;
            break;
        }
        if (send(ctl, &r, sizeof r, MSG_NOSIGNAL) != (ssize_t)sizeof r) break;
    }
    chip_state_free(ops, state);
    return 0;
}
