/*
 * chip.c - the chip process runtime: the send/receive calls roles use, and the
 * process that hosts one or more chips (placement): the control loop that takes
 * PROGRAM / RESET / RUN / QUIT for each of its chips from the board, and a run's
 * turns, each the step of whichever of its chips may go (sync.h).  See chip.h.
 */
#include "chip.h"
#include "trace_emu.h"

#include <errno.h>
#include <poll.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

struct chip_host;
static enum sync_room host_wait_room(struct chip_host *h, struct chip_ctx *c, unsigned dst, uint64_t now);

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
        enum sync_room rc = c->host ? host_wait_room(c->host, c, dst, now) : SYNC_ROOM_NEVER;
        if (rc == SYNC_ROOM_ABORTED) {
            c->aborted = 1;
            snprintf(c->errmsg, sizeof c->errmsg, "chip %u: run aborted", c->index);
            return TM3_E_INTERNAL;
        }
        if (rc == SYNC_ROOM_NEVER) {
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

/* ---- the chip process: a host of one or more chips -------------------------------- */

/* One chip of the process. */
struct chip_slot {
    struct chip_ctx c;
    int ctl;                          /* its control socket, -1 once the board closed it */
    const struct chip_role_ops *ops;  /* its role, NULL: blank */
    void *state;
    int in_run;                       /* has its RUN and has not reported yet */
    uint32_t run_seq;                 /* the RUN's seq, echoed by RUN_DONE */
    uint64_t start;                   /* the run's start cycle */
    uint64_t t;                       /* exact runs: processed everything before t */
    int rc;                           /* the run's error, 0: none */
};

struct chip_host {
    struct fabric *fabric;
    struct sync_proc sync;
    chip_role_lookup_fn role_find;
    uint32_t local;                   /* chips this process runs */
    struct chip_slot slot[TM3_NUM_CHIPS]; /* by chip index; only local ones used */
    uint64_t work_ns;                 /* wall time in the chips' steps this run */
    int board_gone;                   /* a control socket closed: the board has gone */
};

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

/* Chip i's step: everything before `at` (exact: its horizon), or its window from
 * `at` (--quantum); then what it publishes.  An error stops the run for everyone. */
static void host_step(struct chip_host *h, unsigned i, uint64_t at)
{
    struct chip_slot *s = &h->slot[i];
    struct chip_ctx *c = &s->c;
    uint32_t q = h->fabric->sync.quantum_len;
    uint64_t t0 = mono_ns();
    h->sync.busy |= 1u << i;
    int rc;
    if (!q) {
        c->window_end = at;
        rc = s->ops->run_window(c, s->state, s->t, at);
        s->t = at;
        if (rc == 0) {
            struct sync_snapshot snap;
            chip_snapshot(c, s->ops, s->state, s->t, &snap);
            if (snap.next_event < s->t) rc = chip_event_in_past(c, snap.next_event, s->t);
            else sync_proc_offer(&h->sync, i, &snap);
        }
    } else {
        uint64_t end = at > TM3_NEVER - q ? TM3_NEVER : at + q;
        c->window_start = at;
        c->window_end = end;
        rc = s->ops->run_window(c, s->state, at, end);
        if (rc == 0) {
            uint64_t next = s->ops->next_event(c, s->state);
            if (next < end) rc = chip_event_in_past(c, next, end);
            else sync_proc_arrive(&h->sync, i, end, next);
        }
    }
    h->sync.busy &= ~(1u << i);
    uint64_t dt = mono_ns() - t0;
    h->fabric->sync.chip[i].work_ns += dt;
    h->work_ns += dt;
    if (rc != 0 && s->rc == 0) {
        s->rc = rc;
        fabric_abort(h->fabric); /* the others must not wait for us */
    }
}

static void host_control(struct chip_host *h, unsigned i);

/* Answer what the board asks of the chips in `chips` that are not in the run and
 * still have a control socket, waiting up to timeout_ms for it; returns how many
 * such chips there are (0: nothing to wait for). */
static unsigned host_poll_control(struct chip_host *h, uint32_t chips, int timeout_ms)
{
    struct pollfd p[TM3_NUM_CHIPS];
    unsigned who[TM3_NUM_CHIPS], n = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        if ((chips >> i & 1) && !h->slot[i].in_run && h->slot[i].ctl >= 0) {
            p[n] = (struct pollfd){h->slot[i].ctl, POLLIN, 0};
            who[n++] = i;
        }
    if (n && poll(p, n, timeout_ms) > 0)
        for (unsigned k = 0; k < n; k++)
            if (p[k].revents) host_control(h, who[k]);
    return n;
}

/* Answer what the board asks of this process's chips that are not in the run
 * (within a run, a blank chip may still be programmed); does not block. */
static void host_serve_idle(struct chip_host *h) { host_poll_control(h, h->local, 0); }

/* Does the process have a chip outside the run whose board may ask it something? */
static int host_has_idle(const struct chip_host *h)
{
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        if ((h->local >> i & 1) && !h->slot[i].in_run && h->slot[i].ctl >= 0) return 1;
    return 0;
}

#define HOST_IDLE_POLL_MS 10   /* a process with chips outside the run answers them this often while it sleeps */
#define HOST_IDLE_TURNS 256u   /* ... and every this many turns while it works */

/* Sleep until woken; a process with chips outside the run looks at their control
 * sockets every HOST_IDLE_POLL_MS. */
static void host_wait(struct chip_host *h)
{
    int idle = host_has_idle(h);
    sync_proc_wait(&h->sync, idle ? HOST_IDLE_POLL_MS : -1);
    if (idle) host_serve_idle(h);
}

/* Chip c's link to dst is full mid-step: run the process's other chips that may go
 * (the receiver among them, if it is here) and wait for the rest, until there is
 * room, the receiver can never take a message before c goes on, or an abort. */
static enum sync_room host_wait_room(struct chip_host *h, struct chip_ctx *c, unsigned dst, uint64_t now)
{
    for (;;) {
        enum sync_room r = sync_proc_room(&h->sync, c->index, dst, now);
        if (r != SYNC_ROOM_WAIT) return r;
        unsigned who;
        uint64_t at;
        if (sync_proc_next(&h->sync, &who, &at) != SYNC_GO) return SYNC_ROOM_ABORTED;
        if (who < TM3_NUM_CHIPS) host_step(h, who, at);
        else host_wait(h);
    }
}

/* Chip i begins its part of a run (the old chip_run's start): tracing tap, the
 * role's run_begin, its reaction lookahead.  0, or the role's error. */
static int host_run_begin(struct chip_host *h, unsigned i)
{
    struct chip_slot *s = &h->slot[i];
    struct chip_ctx *c = &s->c;
    c->tap = trace_chip_tap_for(h->fabric); /* tracing: the board armed it before RUN */
    c->tap_ctx = h->fabric;
    c->aborted = 0;
    c->role_name = tm3_role_name(s->ops->role);
    c->last_active = TM3_NEVER;
    c->decoupled = h->fabric->sync.quantum_len != 0;
    c->window_start = s->start;
    s->t = s->start;
    s->rc = s->ops->run_begin ? s->ops->run_begin(c, s->state, s->start) : 0;
    if (s->rc) return s->rc;
    uint32_t react[TM3_NUM_CHIPS][TM3_NUM_CHIPS];
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        for (unsigned d = 0; d < TM3_NUM_CHIPS; d++)
            react[k][d] = k == i || d == i ? LINK_NO_PATH : s->ops->reaction ? s->ops->reaction(c, s->state, k, d) : 0;
    fabric_sync_join(h->fabric, i, react);
    return 0;
}

/* Chip i's part of the run is over: its role's verdict, and RUN_DONE to the board. */
static void host_run_end(struct chip_host *h, unsigned i, int aborted)
{
    struct chip_slot *s = &h->slot[i];
    struct chip_ctx *c = &s->c;
    int rc = s->rc;
    if (rc != 0 && c->aborted) {
        rc = 0; /* the run was aborted under a waiting send: not this chip's error */
        aborted = 1;
    }
    if (rc != 0) fabric_abort(h->fabric);
    if (rc == 0 && !aborted && s->ops->run_end) rc = s->ops->run_end(c, s->state);
    struct ctl_msg done;
    memset(&done, 0, sizeof done);
    done.type = CTL_RUN_DONE;
    done.seq = s->run_seq;
    done.status = (uint32_t)rc;
    done.aborted = (uint32_t)aborted;
    done.last_active = c->last_active;
    snprintf(done.text, sizeof done.text, "%s", rc ? c->errmsg : "");
    s->in_run = 0;
    if (s->ctl >= 0 && send(s->ctl, &done, sizeof done, MSG_NOSIGNAL) != (ssize_t)sizeof done) {
        close(s->ctl);
        s->ctl = -1;
        h->board_gone = 1;
    }
}

#define HOST_GATHER_MS 2000 /* a run starts once every chip of the process in it has its RUN */

/* A run: gather the RUNs of this process's chips in it, then turns of the scheduler
 * until the run is over for all of them. */
static void host_run(struct chip_host *h)
{
    struct fabric *f = h->fabric;
    uint32_t want = f->sync.participants & h->local, have = 0;
    uint64_t t_gather = mono_ns();
    for (;;) {
        have = 0;
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
            if (h->slot[i].in_run) have |= 1u << i;
        if ((have & want) == want || atomic_load(&f->sync.abort) || h->board_gone ||
            mono_ns() - t_gather > (uint64_t)HOST_GATHER_MS * 1000000u)
            break;
        if (!host_poll_control(h, want, 100)) break;
    }
    uint64_t cpu0 = cpu_ns_now(), wall0 = mono_ns();
    uint32_t joined = 0;
    uint64_t start = 0;
    h->work_ns = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (!h->slot[i].in_run) continue;
        start = h->slot[i].start;
        if (host_run_begin(h, i) == 0) joined |= 1u << i;
        else fabric_abort(f);
    }
    sync_proc_begin(&h->sync, joined, start);
    if (!f->sync.quantum_len)
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            if (!(joined >> i & 1)) continue;
            struct chip_slot *s = &h->slot[i];
            struct sync_snapshot snap;
            chip_snapshot(&s->c, s->ops, s->state, s->t, &snap);
            if (snap.next_event < s->t) {
                s->rc = chip_event_in_past(&s->c, snap.next_event, s->t);
                fabric_abort(f);
            }
            sync_proc_offer(&h->sync, i, &snap);
        }
    enum sync_status st = joined ? SYNC_GO : SYNC_OVER;
    for (uint32_t turn = 1; st == SYNC_GO; turn++) {
        unsigned who;
        uint64_t at;
        st = sync_proc_next(&h->sync, &who, &at);
        if (st != SYNC_GO) break;
        if (who < TM3_NUM_CHIPS) host_step(h, who, at);
        else host_wait(h);
        if (turn % HOST_IDLE_TURNS == 0) host_serve_idle(h);
    }
    uint64_t wall = mono_ns() - wall0;
    sync_proc_account(&h->sync, wall > h->work_ns ? wall - h->work_ns : 0, cpu_ns_now() - cpu0);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        if (h->slot[i].in_run) host_run_end(h, i, st == SYNC_ABORTED || !(joined >> i & 1));
}

/* Free a role's state and what it allocated. */
static void chip_state_free(const struct chip_role_ops *ops, void *state)
{
    if (state && ops && ops->release) ops->release(state);
    free(state);
}

/* One control message for chip i (its socket is readable): PROGRAM, RESET and QUIT
 * are answered at once; RUN marks the chip for the run host_run starts. */
static void host_control(struct chip_host *h, unsigned i)
{
    struct chip_slot *s = &h->slot[i];
    struct chip_ctx *c = &s->c;
    struct ctl_msg m, r;
    ssize_t n = recv(s->ctl, &m, sizeof m, MSG_DONTWAIT);
    if (n < 0 && (errno == EINTR || errno == EAGAIN)) return;
    if (n <= 0) { /* board gone */
        close(s->ctl);
        s->ctl = -1;
        h->board_gone = 1;
        return;
    }
    if ((size_t)n != sizeof m) return; /* the board sends whole messages only */
    memset(&r, 0, sizeof r);
    r.type = CTL_REPLY;
    r.seq = m.seq; /* so the board can tell this answer from a late one */
    switch (m.type) {
    case CTL_PROGRAM: {
        const struct chip_role_ops *nops = h->role_find(m.role);
        void *nstate = nops ? calloc(1, nops->state_bytes ? nops->state_bytes : 1) : NULL;
        c->errmsg[0] = 0;
        if (!nops) r.status = TM3_E_ROLE;
        else if (!nstate) r.status = TM3_E_INTERNAL;
        else r.status = (uint32_t)nops->program(c, nstate, m.params);
        if (r.status == TM3_OK) {
            chip_state_free(s->ops, s->state);
            s->ops = nops;
            s->state = nstate;
        } else {
            free(nstate);
        }
        snprintf(r.text, sizeof r.text, "%s", c->errmsg);
        break;
    }
    case CTL_RESET:
        chip_state_free(s->ops, s->state);
        s->state = NULL;
        s->ops = NULL;
        break;
    case CTL_RUN:
        if (s->ops && !s->in_run && (h->fabric->sync.participants >> i & 1)) {
            s->in_run = 1;
            s->run_seq = m.seq;
            s->start = m.cycle;
            return; /* answered by RUN_DONE when the run is over */
        }
        r.type = CTL_RUN_DONE;
        r.status = s->ops ? TM3_E_CHIP_BUSY : TM3_E_ROLE;
        r.last_active = TM3_NEVER;
        break;
    case CTL_QUIT:
        chip_state_free(s->ops, s->state);
        s->ops = NULL;
        s->state = NULL;
        close(s->ctl);
        s->ctl = -1;
        return;
    default:
        r.status = TM3_E_INVAL;
        break;
    }
    if (send(s->ctl, &r, sizeof r, MSG_NOSIGNAL) != (ssize_t)sizeof r) {
        close(s->ctl);
        s->ctl = -1;
        h->board_gone = 1;
    }
}

int chip_host_main(uint32_t chips, const int ctl[TM3_NUM_CHIPS], const int sram_fd[TM3_NUM_CHIPS], int fabric_fd,
                   chip_role_lookup_fn role_find)
{
    struct chip_host *h = calloc(1, sizeof *h);
    if (!h) return 3;
    h->role_find = role_find;
    h->local = chips & ((1u << TM3_NUM_CHIPS) - 1);
    int rc = 0;
    if (!h->local || fabric_attach(fabric_fd, &h->fabric) != 0) {
        fprintf(stderr, "tm3emu chips 0x%x: cannot map the fabric: %s\n", chips, strerror(errno));
        free(h);
        return 3;
    }
    unsigned lead = TM3_NUM_CHIPS;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct chip_slot *s = &h->slot[i];
        s->ctl = -1;
        if (!(h->local >> i & 1)) continue;
        if (lead == TM3_NUM_CHIPS) lead = i;
        s->ctl = ctl[i];
        s->c.index = i;
        s->c.fabric = h->fabric;
        s->c.host = h;
        s->c.last_active = TM3_NEVER;
        if (sram_attach(&s->c.sram, sram_fd[i], TM3_SRAM_BYTES) != 0) {
            fprintf(stderr, "tm3emu chip %u: cannot map SRAM: %s\n", i, strerror(errno));
            rc = 3;
        }
    }
    sync_proc_init(&h->sync, h->fabric, h->fabric->sync.chip[lead].proc, h->local);
    while (rc == 0 && !h->board_gone) {
        struct pollfd p[TM3_NUM_CHIPS];
        unsigned who[TM3_NUM_CHIPS], n = 0;
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
            if (h->slot[i].ctl >= 0) {
                p[n] = (struct pollfd){h->slot[i].ctl, POLLIN, 0};
                who[n++] = i;
            }
        if (!n) break; /* every chip had its QUIT */
        if (poll(p, n, -1) < 0) {
            if (errno == EINTR) continue;
            break;
        }
        for (unsigned k = 0; k < n; k++)
            if (p[k].revents && h->slot[who[k]].ctl >= 0) host_control(h, who[k]);
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
            if (h->slot[i].in_run) {
                host_run(h);
                break;
            }
    }
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        chip_state_free(h->slot[i].ops, h->slot[i].state);
        if (h->slot[i].ctl >= 0) close(h->slot[i].ctl);
    }
    fabric_detach(h->fabric);
    free(h);
    return rc;
}
