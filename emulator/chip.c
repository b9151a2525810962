/*
 * chip.c - the chip process runtime: the control loop that takes PROGRAM / RESET /
 * RUN / QUIT from the board, the window loop of a run, and the send/receive calls
 * roles use.  See chip.h.
 */
#include "chip.h"
#include "trace_emu.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

extern const struct chip_role_ops role_linktest_ops, role_isect_ops, role_jig_ops, role_hier_ops, role_shader_ops;

static const struct chip_role_ops *const role_table[] = {
    &role_linktest_ops,
    &role_isect_ops,
    &role_jig_ops,
    &role_hier_ops,
    &role_shader_ops,
};

const struct chip_role_ops *chip_role_find(uint32_t role)
{
    for (size_t i = 0; i < sizeof role_table / sizeof role_table[0]; i++)
        if (role_table[i]->role == role) return role_table[i];
    return NULL;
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
    if (link_push(l, now, &m) != 0) {
        snprintf(c->errmsg, sizeof c->errmsg, "chip %u: link to chip %u overflowed (%u in flight)",
                 c->index, dst, LINK_SLOTS);
        return TM3_E_INTERNAL;
    }
    if (m.arrive_cycle < c->sent_min) c->sent_min = m.arrive_cycle;
    if (c->tap) c->tap(c->tap_ctx, l, &m, now);
    if (arrive) *arrive = m.arrive_cycle;
    return 0;
}

/* The input link whose oldest message arrives first and before `before`
 * (ties to the lower sender), or TM3_NUM_CHIPS; *t gets that arrival. */
static unsigned earliest_input(struct chip_ctx *c, uint64_t before, uint64_t *t)
{
    unsigned best = TM3_NUM_CHIPS;
    uint64_t best_t = TM3_NEVER;
    for (unsigned s = 0; s < TM3_NUM_CHIPS; s++) {
        if (s == c->index) continue;
        uint64_t a = link_peek(fabric_link(c->fabric, s, c->index));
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

/* One run: windows until the fabric agrees nothing is left, or an abort. */
static void chip_run(struct chip_ctx *c, const struct chip_role_ops *ops, void *state,
                     uint64_t start, struct ctl_msg *done)
{
    c->tap = trace_chip_tap_for(c->fabric); /* tracing: the board armed it before RUN */
    c->tap_ctx = c->fabric;
    int rc = ops->run_begin ? ops->run_begin(c, state, start) : 0;
    int aborted = 0;
    uint64_t t = start;
    c->last_active = TM3_NEVER;
    while (rc == 0) {
        uint64_t end = t + c->fabric->quantum;
        c->window_end = end;
        c->sent_min = TM3_NEVER;
        rc = ops->run_window(c, state, t, end);
        if (rc != 0) break;
        uint64_t next = ops->next_event(c, state);
        uint64_t in = chip_peek(c, TM3_NEVER);
        if (in < next) next = in;
        if (c->sent_min < next) next = c->sent_min;
        if (next < end) {
            snprintf(c->errmsg, sizeof c->errmsg, "chip %u: event at %llu inside finished window [%llu,%llu)",
                     c->index, (unsigned long long)next, (unsigned long long)t, (unsigned long long)end);
            rc = TM3_E_INTERNAL;
            break;
        }
        t = fabric_barrier(c->fabric, c->index, next, &aborted);
        if (aborted || t == TM3_NEVER) break;
    }
    if (rc != 0) fabric_abort(c->fabric); /* the others must not wait for us */
    if (rc == 0 && !aborted && ops->run_end) rc = ops->run_end(c, state);
    done->type = CTL_RUN_DONE;
    done->status = (uint32_t)rc;
    done->aborted = (uint32_t)aborted;
    done->last_active = c->last_active;
    snprintf(done->text, sizeof done->text, "%s", rc ? c->errmsg : "");
}

int chip_main(unsigned index, int ctl, int sram_fd, int fabric_fd)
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
            const struct chip_role_ops *nops = chip_role_find(m.role);
            void *nstate = nops ? calloc(1, nops->state_bytes ? nops->state_bytes : 1) : NULL;
            c.errmsg[0] = 0;
            if (!nops) r.status = TM3_E_ROLE;
            else if (!nstate) r.status = TM3_E_INTERNAL;
            else r.status = (uint32_t)nops->program(&c, nstate, m.params);
            if (r.status == TM3_OK) {
                free(state);
                ops = nops;
                state = nstate;
            } else {
                free(nstate);
            }
            snprintf(r.text, sizeof r.text, "%s", c.errmsg);
            break;
        }
        case CTL_RESET:
            free(state);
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
            free(state);
            return 0;
        default:
            r.status = TM3_E_INVAL;
            break;
        }
        if (send(ctl, &r, sizeof r, MSG_NOSIGNAL) != (ssize_t)sizeof r) break;
    }
    free(state);
    return 0;
}
