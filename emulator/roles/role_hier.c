/*
 * role_hier.c - FPGA 1, the bounding hierarchy unit (paper §4.3): controllers, list
 * handlers and the bound object depth sorter, as a chip role.  It takes ray groups
 * (ISECT_REQ from the jig, three rays each), traverses the hierarchy of
 * protocol/tm3_hier.h by sending box and triangle requests to the intersection
 * unit, and answers each group with the nearest hit per ray (ISECT_RES).
 *
 * Controller (Fig. 5): process the root (test its children's boxes); then
 * repeatedly ask the list handler for the next node and process it: an inner node
 * by testing its children's boxes, a leaf by testing its triangles; done when the
 * lists are empty (or every ray is finished).
 * List handler (§4.3.2): one queue per level, each sorted near -> far; the next
 * node is the nearest entry of the deepest non-empty queue (Fig. 6).
 * Depth sorter (§4.3.3): each intersected child is inserted into the sorted list
 * in one cycle.
 * Sharing (§4.3.2): two controller + list-handler sets (up to six for the enhanced
 * profile) work on independent groups and share the intersection pipeline; each has at most one request
 * outstanding, so while one waits for its results the other's request is served:
 * the ownership token passes (counted).
 *
 * Group rules (docs/hierarchy.md "Traversal rules"; hier_trace_ref in
 * hostdrv/render/hier_build.c is the same rule in software): a child box is queued if any
 * ray that took part in its parent's test hit it; its sort key is the smallest
 * entry distance among those rays (ties: lower node id).  A ray takes part in a
 * popped node's test if it is not finished and hit the node's box (exact rule:
 * and its current hit is not strictly nearer than its entry).  Paper rule: a ray
 * that hits a triangle in a leaf is finished.  Exact rule: a ray with a hit is
 * finished when no queued entry is strictly nearer for it; popped entries no ray
 * takes part in are dropped (one list-handler cycle each).
 *
 * Untimed runs (chip_untimed): a controller per ray group in flight (the jig keeps
 * at most CHIP_UNTIMED_WAVE in flight), no cycles for any of it, so every group advances one node per
 * round trip with the isect unit: the tile's groups move as one wavefront.
 *
 * Timing (transaction-timed): reading a node record 2 cycles, a list-handler
 * query 1 cycle, the depth sorter 1 cycle per intersected child, answering the
 * jig 1 cycle; messages take their link time.  Lookahead (link.h): a controller
 * waiting for results sends nothing until one arrives, and then not before 2-3
 * cycles of its own work.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "chip.h"
#include "roles.h"
#include "chipmsg.h"
#include "tm3_hier.h"

#define HIER_MAX_CTRL 6u /* the prototype has 2; the enhanced profile (paper §6, Fig. 10) 3 per pipe */
#define HIER_UNTIMED_CTRL CHIP_UNTIMED_WAVE /* untimed runs: a controller per ray group in flight */
#define HIER_GROUP_QUEUE 16u
#define HIER_NODE_READ_CYCLES 2u
#define HIER_POP_CYCLES 1u
#define HIER_SORT_CYCLES 1u
#define HIER_DONE_CYCLES 1u
#define HIER_NO_HIT 0xffffffffu

struct hier_entry {
    uint32_t node;
    uint32_t key;                      /* smallest entry distance of the taking-part rays */
    uint8_t hit[CHIPMSG_GROUP];        /* which rays hit this box */
    uint32_t entry[CHIPMSG_GROUP];     /* per ray entry distance */
};

struct hier_queue {
    struct hier_entry e[TM3_HIER_MAX_CHILDREN]; /* e[0] nearest */
    unsigned n;
};

struct hier_group {
    uint64_t arrive;
    unsigned from;
    struct chipmsg_isect_req req;      /* rays as they came (tag = the jig's) */
};

enum ctrl_state { CTRL_IDLE, CTRL_READY, CTRL_WAIT };

struct hier_ctrl {
    enum ctrl_state state;
    uint64_t ready_at;                 /* CTRL_READY: cycle of the pending send */
    int finishing;                     /* the pending send is the answer to the jig */
    uint16_t pend_kind;                /* CHIPMSG_BOX_REQ or CHIPMSG_ISECT_REQ */
    uint32_t pend_node;                /* node whose children (box) or triangles (leaf) are tested */
    uint8_t part[CHIPMSG_GROUP];       /* rays taking part in the pending test */
    struct hier_group g;
    struct tm3_hit hit[CHIPMSG_GROUP]; /* nearest so far */
    uint8_t finished[CHIPMSG_GROUP];
    struct hier_queue q[TM3_HIER_LEVELS + 1]; /* q[l]: nodes of level l (1..3) */
};

struct hier_state {
    uint32_t traversal, nctrl, isect_chip, stats_addr;
    struct tm3_hier_hdr hdr;
    uint32_t nrun;                     /* controllers in use this run: nctrl, or HIER_UNTIMED_CTRL */
    uint32_t c_read, c_pop, c_sort, c_done; /* the cycle costs, 0 on an untimed run */
    uint16_t ready[HIER_UNTIMED_CTRL]; /* untimed: ready controllers in the order they became ready */
    unsigned r_head, r_len;
    struct hier_ctrl *ctrl;            /* ctrl_timed, or on untimed runs `wave` */
    struct hier_ctrl ctrl_timed[HIER_MAX_CTRL];
    struct hier_ctrl *wave;            /* HIER_UNTIMED_CTRL controllers, allocated on the first untimed run */
    struct hier_group queue[HIER_GROUP_QUEUE];
    unsigned q_head, q_len;
    int last_requester;                /* controller of the last request, -1 none */
    uint64_t counters[TM3_HS_COUNT];
};

static int hier_fail(struct chip_ctx *c, const char *why, uint32_t node)
{
    return chip_refuse(c, "hierarchy", "%s (node %u)", why, node);
}

static int hier_program(struct chip_ctx *c, void *state, const uint32_t p[TM3_NUM_PARAMS])
{
    struct hier_state *s = state;
    s->traversal = p[TM3_HIER_P_TRAVERSAL];
    s->nctrl = p[TM3_HIER_P_CONTROLLERS] ? p[TM3_HIER_P_CONTROLLERS] : 2;
    s->isect_chip = p[TM3_HIER_P_ISECT];
    s->stats_addr = p[TM3_HIER_P_STATS];
    const char *why = NULL;
    if (s->traversal > TM3_TRAVERSAL_EXACT) why = "TRAVERSAL must be 0 (paper) or 1 (exact)";
    else if (s->nctrl < 1 || s->nctrl > HIER_MAX_CTRL) why = "CONTROLLERS must be 1 to 6";
    else if (s->isect_chip >= TM3_NUM_CHIPS || s->isect_chip == c->index) why = "ISECT must be another chip";
    else if ((s->stats_addr & 7) || !sram_range_ok(&c->sram, s->stats_addr, TM3_HS_COUNT * 8))
        why = "STATS must be 8-aligned and inside SRAM";
    if (why) return chip_refuse(c, "hierarchy", "%s", why);
    return 0;
}

static int hier_begin(struct chip_ctx *c, void *state, uint64_t start)
{
    (void)start;
    struct hier_state *s = state;
    uint64_t w[TM3_HIER_HDR_WORDS];
    tm3_words_load(c->sram.base, w, TM3_HIER_HDR_WORDS);
    if (tm3_hier_hdr_unpack(w, &s->hdr) != 0) return hier_fail(c, "no valid hierarchy header at SRAM address 0", 0);
    uint64_t table_end = (uint64_t)s->hdr.node_base + (uint64_t)s->hdr.node_count * TM3_HIER_NODE_WORDS * 8;
    if (s->stats_addr && s->stats_addr < table_end && s->stats_addr + TM3_HS_COUNT * 8 > s->hdr.node_base)
        return hier_fail(c, "the counter block overlaps the node table", 0);
    int untimed = chip_untimed(c);
    if (untimed && !s->wave && !(s->wave = calloc(HIER_UNTIMED_CTRL, sizeof *s->wave)))
        return hier_fail(c, "out of memory for an untimed run's controllers", 0);
    s->ctrl = untimed ? s->wave : s->ctrl_timed;
    s->nrun = untimed ? HIER_UNTIMED_CTRL : s->nctrl;
    s->c_read = untimed ? 0 : HIER_NODE_READ_CYCLES;
    s->c_pop = untimed ? 0 : HIER_POP_CYCLES;
    s->c_sort = untimed ? 0 : HIER_SORT_CYCLES;
    s->c_done = untimed ? 0 : HIER_DONE_CYCLES;
    s->r_head = s->r_len = 0;
    memset(s->ctrl, 0, s->nrun * sizeof s->ctrl[0]);
    s->q_head = s->q_len = 0;
    s->last_requester = -1;
    memset(s->counters, 0, sizeof s->counters);
    s->counters[TM3_HS_FIRST_CYCLE] = TM3_NEVER;
    return 0;
}

/* Read and check node `id` of the table. */
static int read_node(struct chip_ctx *c, struct hier_state *s, uint32_t id, struct tm3_node *n)
{
    if (id >= s->hdr.node_count) return hier_fail(c, "node id past the end of the table", id);
    uint64_t w[TM3_HIER_NODE_WORDS];
    tm3_words_load(c->sram.base + s->hdr.node_base + (uint64_t)id * TM3_HIER_NODE_WORDS * 8, w, TM3_HIER_NODE_WORDS);
    if (tm3_node_unpack(w, n) != 0) return hier_fail(c, "malformed node record", id);
    if (n->kind == TM3_NODE_INNER &&
        ((uint64_t)n->first_child + n->nchildren > s->hdr.node_count || n->level >= TM3_HIER_LEVELS))
        return hier_fail(c, "children past the end of the table or below level 3", id);
    if (n->kind == TM3_NODE_LEAF && (uint64_t)n->first_tri + n->ntris > s->hdr.tri_count)
        return hier_fail(c, "leaf triangles past the end of the scene", id);
    return 0;
}

/* Does ray r take part in testing a popped entry with these per-ray results?
 * Exact rule: not when its hit is already strictly nearer than its entry. */
static int takes_part(const struct hier_state *s, const struct hier_ctrl *k, unsigned r, int hit, uint32_t entry)
{
    if (r >= k->g.req.nrays || k->finished[r] || !hit) return 0;
    if (s->traversal == TM3_TRAVERSAL_EXACT && k->hit[r].hit && k->hit[r].t < entry) return 0;
    return 1;
}

/* Exact rule: a ray with a hit is finished when no queued entry it hit is strictly
 * nearer for it than that hit (a comparator per queue slot; no cycle of its own). */
static void finish_rays_exact(struct hier_ctrl *k)
{
    for (unsigned r = 0; r < k->g.req.nrays; r++) {
        if (k->finished[r] || !k->hit[r].hit) continue;
        int nearer = 0;
        for (unsigned l = 1; l <= TM3_HIER_LEVELS && !nearer; l++)
            for (unsigned i = 0; i < k->q[l].n && !nearer; i++)
                nearer = k->q[l].e[i].hit[r] && k->q[l].e[i].entry[r] < k->hit[r].t;
        if (!nearer) k->finished[r] = 1;
    }
}

/* Controller k has become ready; untimed runs keep the ready ones in a queue, since
 * thousands of them would make the timed scan for the earliest quadratic. */
static void ctrl_ready(struct hier_state *s, struct hier_ctrl *k)
{
    k->state = CTRL_READY;
    if (s->nrun == HIER_UNTIMED_CTRL) {
        s->ready[(s->r_head + s->r_len) % HIER_UNTIMED_CTRL] = (uint16_t)(k - s->ctrl);
        s->r_len++;
    }
}

/* Prepare the test of node `id` (its children's boxes, or its triangles) to be
 * sent at cycle t.  Returns 0 or an error. */
static int visit(struct chip_ctx *c, struct hier_state *s, struct hier_ctrl *k, uint32_t id, uint64_t t)
{
    struct tm3_node n;
    int rc = read_node(c, s, id, &n);
    if (rc) return rc;
    k->pend_node = id;
    if (n.kind == TM3_NODE_LEAF) {
        k->pend_kind = CHIPMSG_ISECT_REQ;
        k->g.req.first = n.first_tri;
        k->g.req.count = n.ntris;
    } else {
        k->pend_kind = CHIPMSG_BOX_REQ;
        k->g.req.first = tm3_box_record(s->hdr.tri_count, n.first_child);
        k->g.req.count = TM3_HIER_BOX_QUADS * n.nchildren;
    }
    k->finishing = 0;
    k->ready_at = t + s->c_read;
    ctrl_ready(s, k);
    return 0;
}

/* Ask the list handler for the next node from cycle t on; schedule its test or the
 * group's answer.  Entries no ray takes part in any more are dropped (1 cycle each). */
static int next_node(struct chip_ctx *c, struct hier_state *s, struct hier_ctrl *k, uint64_t t)
{
    for (;;) {
        t += s->c_pop;
        if (s->traversal == TM3_TRAVERSAL_EXACT) finish_rays_exact(k);
        int all_done = 1;
        for (unsigned r = 0; r < k->g.req.nrays; r++) all_done &= k->finished[r];
        int level = TM3_HIER_LEVELS;
        while (level >= 1 && k->q[level].n == 0) level--;
        if (level < 1 || all_done) {
            k->finishing = 1;
            k->ready_at = t + s->c_done;
            ctrl_ready(s, k);
            return 0;
        }
        struct hier_queue *q = &k->q[level];
        struct hier_entry e = q->e[0];
        memmove(&q->e[0], &q->e[1], (q->n - 1) * sizeof q->e[0]);
        q->n--;
        int any = 0;
        for (unsigned r = 0; r < CHIPMSG_GROUP; r++) {
            k->part[r] = (uint8_t)takes_part(s, k, r, e.hit[r], e.entry[r]);
            any |= k->part[r];
        }
        if (any) return visit(c, s, k, e.node, t);
    }
}

/* Depth sorter: insert an intersected child into the level's queue, near -> far. */
static int sorter_insert(struct chip_ctx *c, struct hier_queue *q, const struct hier_entry *e)
{
    if (q->n == TM3_HIER_MAX_CHILDREN) return hier_fail(c, "list handler queue overflow", e->node);
    TM3_HIER_SORTED_INSERT(q->e, q->n, *e);
    return 0;
}

/* Box results for the children of k->pend_node arrived at cycle a. */
static int on_boxes(struct chip_ctx *c, struct hier_state *s, struct hier_ctrl *k, const struct chipmsg_box_res *b,
                    uint64_t a)
{
    struct tm3_node n;
    int rc = read_node(c, s, k->pend_node, &n);
    if (rc) return rc;
    if (b->children != n.nchildren) return hier_fail(c, "box result for the wrong number of children", k->pend_node);
    s->counters[TM3_HS_NODE_TESTS] += n.nchildren;
    unsigned inserted = 0;
    for (uint32_t ch = 0; ch < n.nchildren; ch++) {
        struct hier_entry e = {n.first_child + ch, HIER_NO_HIT, {0}, {0}};
        int any = 0;
        for (unsigned r = 0; r < CHIPMSG_GROUP; r++) {
            e.hit[r] = (uint8_t)(k->part[r] && b->hit[ch][r]);
            e.entry[r] = b->t[ch][r];
            if (e.hit[r]) {
                any = 1;
                if (e.entry[r] < e.key) e.key = e.entry[r];
            }
        }
        if (!any) continue;
        rc = sorter_insert(c, &k->q[n.level + 1], &e);
        if (rc) return rc;
        inserted++;
    }
    return next_node(c, s, k, a + (uint64_t)inserted * s->c_sort);
}

/* Triangle results of the leaf k->pend_node arrived at cycle a. */
static int on_triangles(struct chip_ctx *c, struct hier_state *s, struct hier_ctrl *k,
                        const struct chipmsg_isect_res *res, uint64_t a)
{
    s->counters[TM3_HS_LEAF_TESTS]++;
    for (unsigned r = 0; r < k->g.req.nrays; r++) {
        if (!k->part[r] || !res->hit[r].hit) continue;
        /* Leaves hold disjoint triangles: strictly nearer replaces, as the nearest unit does. */
        if (!k->hit[r].hit || res->hit[r].t < k->hit[r].t) k->hit[r] = res->hit[r];
        if (s->traversal == TM3_TRAVERSAL_PAPER) k->finished[r] = 1;
    }
    return next_node(c, s, k, a);
}

/* Controller k takes group g at cycle t: process the root. */
static int start_group(struct chip_ctx *c, struct hier_state *s, struct hier_ctrl *k, const struct hier_group *g,
                       uint64_t t)
{
    memset(k, 0, sizeof *k);
    k->g = *g;
    for (unsigned r = 0; r < CHIPMSG_GROUP; r++) k->part[r] = r < g->req.nrays;
    s->counters[TM3_HS_GROUPS]++;
    return visit(c, s, k, 0, t);
}

/* Send controller k's pending message at its ready cycle. */
static int ctrl_send(struct chip_ctx *c, struct hier_state *s, struct hier_ctrl *k)
{
    uint8_t buf[LINK_PAYLOAD_BYTES];
    uint64_t t = k->ready_at;
    int rc;
    if (s->nrun == HIER_UNTIMED_CTRL) { /* k is the head of the ready queue */
        s->r_head = (s->r_head + 1) % HIER_UNTIMED_CTRL;
        s->r_len--;
    }
    if (k->finishing) {
        struct chipmsg_isect_res res = {0};
        res.tag = k->g.req.tag;
        res.nrays = k->g.req.nrays;
        memcpy(res.hit, k->hit, sizeof res.hit);
        rc = chip_send(c, k->g.from, t, CHIPMSG_ISECT_RES, buf, chipmsg_isect_res_pack(&res, buf), NULL);
        if (rc) return rc;
        chip_active(c, t);
        k->state = CTRL_IDLE;
        if (s->q_len) { /* the next waiting group */
            struct hier_group g = s->queue[s->q_head];
            s->q_head = (s->q_head + 1) % HIER_GROUP_QUEUE;
            s->q_len--;
            return start_group(c, s, k, &g, t);
        }
        return 0;
    }
    int me = (int)(k - s->ctrl);
    struct chipmsg_isect_req q = k->g.req;
    q.tag = (uint32_t)me;
    uint32_t bits = chipmsg_isect_req_pack(&q, buf);
    if (!bits) return hier_fail(c, "a ray does not pack", k->pend_node);
    rc = chip_send(c, s->isect_chip, t, k->pend_kind, buf, bits, NULL);
    if (rc) return rc;
    chip_active(c, t);
    if (s->last_requester >= 0 && s->last_requester != me) s->counters[TM3_HS_HANDOVERS]++;
    s->last_requester = me;
    s->counters[TM3_HS_REQUESTS]++;
    if (k->pend_kind == CHIPMSG_ISECT_REQ) s->counters[TM3_HS_TRI_TESTS] += q.count;
    if (s->counters[TM3_HS_FIRST_CYCLE] == TM3_NEVER) s->counters[TM3_HS_FIRST_CYCLE] = t;
    k->state = CTRL_WAIT;
    return 0;
}

/* Controller `tag` exists and waits for the answer to a request of `kind`. */
static int ctrl_waits_for(const struct hier_state *s, uint32_t tag, uint16_t kind)
{
    return tag < s->nrun && s->ctrl[tag].state == CTRL_WAIT && s->ctrl[tag].pend_kind == kind;
}

/* One message: a new group from the jig, or a result for a controller. */
static int hier_receive(struct chip_ctx *c, struct hier_state *s, const struct link_msg *m)
{
    uint64_t a = m->arrive_cycle;
    chip_active(c, a);
    if (m->kind == CHIPMSG_ISECT_REQ && m->src != s->isect_chip) {
        struct hier_group g = {a, m->src, {0}};
        if (chipmsg_isect_req_unpack(m->payload, m->bits, &g.req) != 0) return hier_fail(c, "malformed ray group", 0);
        for (unsigned i = 0; i < s->nrun; i++)
            if (s->ctrl[i].state == CTRL_IDLE) return start_group(c, s, &s->ctrl[i], &g, a);
        if (s->q_len == HIER_GROUP_QUEUE) return hier_fail(c, "ray group queue overflow", 0);
        s->queue[(s->q_head + s->q_len) % HIER_GROUP_QUEUE] = g;
        s->q_len++;
        return 0;
    }
    if (m->src != s->isect_chip) return hier_fail(c, "unexpected message", 0);
    s->counters[TM3_HS_LAST_CYCLE] = a;
    if (m->kind == CHIPMSG_BOX_RES) {
        struct chipmsg_box_res b;
        if (chipmsg_box_res_unpack(m->payload, m->bits, &b) != 0 || !ctrl_waits_for(s, b.tag, CHIPMSG_BOX_REQ))
            return hier_fail(c, "unexpected box result", 0);
        return on_boxes(c, s, &s->ctrl[b.tag], &b, a);
    }
    if (m->kind == CHIPMSG_ISECT_RES) {
        struct chipmsg_isect_res r;
        if (chipmsg_isect_res_unpack(m->payload, m->bits, &r) != 0 || !ctrl_waits_for(s, r.tag, CHIPMSG_ISECT_REQ))
            return hier_fail(c, "unexpected triangle result", 0);
        return on_triangles(c, s, &s->ctrl[r.tag], &r, a);
    }
    return hier_fail(c, "unexpected message kind", 0);
}

/* The controller with the earliest pending send (lower index on a tie), or -1. */
static int next_ready(const struct hier_state *s, uint64_t *t)
{
    int best = -1;
    *t = TM3_NEVER;
    if (s->nrun == HIER_UNTIMED_CTRL) { /* untimed: the queue is in ready order */
        if (!s->r_len) return -1;
        best = s->ready[s->r_head];
        *t = s->ctrl[best].ready_at;
        return best;
    }
    for (unsigned i = 0; i < s->nctrl; i++)
        if (s->ctrl[i].state == CTRL_READY && s->ctrl[i].ready_at < *t) {
            *t = s->ctrl[i].ready_at;
            best = (int)i;
        }
    return best;
}

/* The cycle of the next controller's send, TM3_NEVER if none is ready. */
static uint64_t hier_send_time(struct chip_ctx *c, void *state)
{
    (void)c;
    uint64_t t;
    return next_ready(state, &t) >= 0 ? t : TM3_NEVER;
}

/* The send of the controller next_ready names (hier_send_time said when). */
static int hier_send_ready(struct chip_ctx *c, void *state, uint64_t t)
{
    (void)t;
    struct hier_state *s = state;
    uint64_t tc;
    return ctrl_send(c, s, &s->ctrl[next_ready(s, &tc)]);
}

static int hier_take(struct chip_ctx *c, void *state, const struct link_msg *m) { return hier_receive(c, state, m); }

/* Arrivals and sends in time order; an arrival first on a tie. */
static int hier_window(struct chip_ctx *c, void *state, uint64_t start, uint64_t end)
{
    (void)start;
    return chip_window_merge(c, state, end, hier_send_time, hier_send_ready, hier_take);
}

static uint64_t hier_next(struct chip_ctx *c, void *state)
{
    (void)c;
    uint64_t t;
    next_ready(state, &t);
    return t;
}

/* Lookahead: a ready controller's send; a finishing one with a group waiting asks
 * the isect unit about the new group's root HIER_NODE_READ_CYCLES later. */
static uint64_t hier_next_send(struct chip_ctx *c, void *state, unsigned dst)
{
    (void)c;
    const struct hier_state *s = state;
    uint64_t t = TM3_NEVER;
    if (s->nrun == HIER_UNTIMED_CTRL) { /* ready in time order: the head is the earliest */
        (void)dst;
        return s->r_len ? s->ctrl[s->ready[s->r_head]].ready_at : TM3_NEVER;
    }
    for (unsigned i = 0; i < s->nctrl; i++) {
        const struct hier_ctrl *k = &s->ctrl[i];
        if (k->state != CTRL_READY) continue;
        uint64_t at = TM3_NEVER;
        if (dst == s->isect_chip) at = !k->finishing ? k->ready_at : s->q_len ? k->ready_at + s->c_read : TM3_NEVER;
        else if (k->finishing && k->g.from == dst) at = k->ready_at;
        if (at < t) t = at;
    }
    return t;
}

/* A result lets a controller ask for its next node (a list-handler query and a node
 * read later) or answer its group (a query and the answer cycle); a new group
 * starts with its root's read and is never answered before the isect unit has
 * been asked. */
static uint32_t hier_reaction(struct chip_ctx *c, void *state, unsigned src, unsigned dst)
{
    (void)c;
    const struct hier_state *s = state;
    if (src == s->isect_chip)
        return dst == s->isect_chip ? s->c_pop + s->c_read : s->c_pop + s->c_done;
    return dst == s->isect_chip ? s->c_read : LINK_NO_PATH;
}

static int hier_end(struct chip_ctx *c, void *state)
{
    struct hier_state *s = state;
    if (s->stats_addr) tm3_words_store(c->sram.base + s->stats_addr, s->counters, TM3_HS_COUNT);
    for (unsigned i = 0; i < s->nrun; i++)
        if (s->ctrl[i].state != CTRL_IDLE) return hier_fail(c, "a controller was still tracing at the end", 0);
    if (s->q_len) return hier_fail(c, "ray groups left unanswered", 0);
    return 0;
}

/* Free what an untimed run allocated. */
static void hier_release(void *state)
{
    struct hier_state *s = state;
    free(s->wave);
    s->wave = NULL;
}

const struct chip_role_ops role_hier_ops = {CHIP_ROLE_OPS_FIELDS(hier, TM3_ROLE_HIERARCHY, struct hier_state),
                                            .release = hier_release};
