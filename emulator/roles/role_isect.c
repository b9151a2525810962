/*
 * role_isect.c - FPGA 0, the ray-triangle intersection unit (paper §4.2): memory
 * controller, datapath and nearest comparison unit, as a chip role.  It takes
 * ISECT_REQ messages (three rays and a run of triangle records in its SRAM),
 * tests every record against the three rays and answers ISECT_RES with the
 * nearest hit per ray.
 *
 * Timing: a request starts when it has arrived and the memory controller is free;
 * the controller reads one record per 3 cycles while the datapath tests the
 * previous record against the 3 rays, one test per cycle; the result leaves the
 * divider isect_group_cycles(n) cycles after the start (isect_request_cycles) and goes on the link in
 * the next cycle.  The memory controller is free for the next request 3(n+1)
 * cycles after the start, so a second requester's work overlaps the first one's
 * pipeline drain - the sharing the paper's two controllers exploit (§4.3.2).
 *
 * Fidelity (PARAM0): cycle-stepped runs isect_group_run, the 38-stage pipeline
 * clocked cycle by cycle; fast runs the same arithmetic as one call per test
 * (isect_fast_nearest3: isect_fast_test3, bit-exact with the one-call reference
 * isect_fixed_ref, fused with the nearest units and the counters; each record
 * decoded straight into its prepared form, isect_fast_tri_unpack, once per request
 * for its three rays) and takes the cycle count from the formula.
 * Both give the same bits and cycles (tested).
 *
 * Profiles (PIPES, READ_CYCLES; paper §6): the enhanced system has two memory banks,
 * each feeding its own set of three datapaths one record per cycle.  A request
 * then goes to the pipe whose memory controller is free first (lower pipe on a
 * tie), takes READ_CYCLES per record, and results may overtake each other across
 * pipes; they leave in completion order.  Only the prototype profile (1 pipe, 3
 * cycles per read) has a cycle-stepped model; the enhanced one runs fast.
 *
 * Untimed runs (chip_untimed): every request is answered at its arrival, with no
 * memory-controller or pipeline time; the arithmetic and the counters are the same.
 *
 * Number format (DIV_BITS, docs/datapath.md §8): a divider of n < 31 quotient
 * bits is n steps long, so every result leaves 31 - n cycles earlier; t, u, v
 * keep n bits (the record fields' low bits are 0).
 *
 * Method (METHOD, docs/datapath.md §9): 0 the paper's Moller-Trumbore datapath,
 * 1 the watertight test (isect_wt.h) on the same records: its hit decision takes
 * 9 stages instead of 7, so every triangle request's result leaves 2 cycles later
 * (isect_method_latency); the throughput is the same, one test per cycle.  Fast
 * fidelity only (there is no cycle-stepped model of it); box requests keep the
 * paper's quad test.
 *
 * Bounding objects (BOX_REQ, paper §2.2): the same datapath tests the six quads of
 * each box; the wrapper logic around it reports per box and ray whether any quad
 * was hit and the entry distance - the smallest t among the hit quads the ray
 * enters through (isect_quad_entered: the sign of det before normalisation), or 0
 * when it enters through none (it starts inside).  Box tests take the same
 * cycles as triangle tests; their arithmetic always runs on the fast path
 * (isect_fast_box3: isect_fast_test3, bit-exact with the pipeline, fused with
 * that per-box logic) since the pipeline model keeps only the nearest hit.
 */
#include <stdio.h>
#include <string.h>

#include "chip.h"
#include "roles.h"
#include "chipmsg.h"
#include "isect.h"
#include "isect_wt.h"
#include "tm3_hier.h"
#include "tm3_render.h"

_Static_assert(CHIPMSG_GROUP == ISECT_RAYS_PER_TRI, "a message's ray group is what the datapath tests per record");

#define ISECT_QUEUE 16u /* requests that may wait: more than any requester's credits */
#define ISECT_MAX_PIPES 2u

struct isect_job {
    uint64_t arrive;
    unsigned from; /* requesting chip */
    uint16_t kind; /* CHIPMSG_ISECT_REQ or CHIPMSG_BOX_REQ */
    struct chipmsg_isect_req req;
};

struct isect_done {
    uint64_t at;   /* cycle the result goes on the link */
    unsigned to;
    uint16_t kind; /* CHIPMSG_ISECT_RES or CHIPMSG_BOX_RES */
    struct chipmsg_isect_res res;
    struct chipmsg_box_res box;
};

struct isect_state {
    uint32_t fidelity;
    uint32_t method;                      /* TM3_METHOD_PAPER or TM3_METHOD_WATERTIGHT */
    uint32_t stats_addr;                  /* counter block, 0: none */
    struct isect_widths widths;
    uint32_t tri_count, rec_count;        /* triangle records, all records */
    uint64_t counters[TM3_IS_COUNT];
    uint32_t pipes, read_cycles;          /* profile */
    uint64_t mc_free[ISECT_MAX_PIPES];    /* first cycle each pipe's memory controller is free */
    struct isect_job queue[ISECT_QUEUE];  /* FIFO of waiting requests */
    unsigned q_head, q_len;
    struct isect_done done[ISECT_QUEUE];  /* computed results, in completion order */
    unsigned d_head, d_len;
    struct isect_stats stats;
};

static int isect_program(struct chip_ctx *c, void *state, const uint32_t p[TM3_NUM_PARAMS])
{
    struct isect_state *s = state;
    s->fidelity = p[TM3_ISECT_FIDELITY];
    if (s->fidelity != TM3_FIDELITY_CYCLE && s->fidelity != TM3_FIDELITY_FAST) {
        return chip_refuse(c, "isect", "FIDELITY must be 0 (cycle) or 1 (fast), not %u", s->fidelity);
    }
    s->stats_addr = p[TM3_ISECT_STATS];
    if ((s->stats_addr & 7) || !sram_range_ok(&c->sram, s->stats_addr, TM3_IS_COUNT * 8)) {
        return chip_refuse(c, "isect", "STATS must be 8-aligned and inside SRAM");
    }
    s->pipes = p[TM3_ISECT_PIPES] ? p[TM3_ISECT_PIPES] : 1;
    s->read_cycles = p[TM3_ISECT_READ_CYCLES] ? p[TM3_ISECT_READ_CYCLES] : ISECT_TRI_READ_CYCLES;
    uint32_t div_bits = p[TM3_ISECT_DIV_BITS] ? p[TM3_ISECT_DIV_BITS] : ISECT_DIV_CYCLES;
    const char *why = NULL;
    if (s->pipes > ISECT_MAX_PIPES) why = "PIPES must be 1 or 2";
    else if (div_bits < ISECT_DIV_CYCLES_MIN || div_bits > ISECT_DIV_CYCLES) why = "DIV_BITS must be 16..31 (0: 31)";
    else if (s->read_cycles != 1 && s->read_cycles != ISECT_TRI_READ_CYCLES) why = "READ_CYCLES must be 1 or 3";
    else if (s->fidelity == TM3_FIDELITY_CYCLE && (s->pipes != 1 || s->read_cycles != ISECT_TRI_READ_CYCLES))
        why = "the cycle-stepped model is the prototype's (1 pipe, 3 cycles per read); use FIDELITY 1 (fast)";
    else if (p[TM3_ISECT_METHOD] > TM3_METHOD_WATERTIGHT)
        why = "METHOD must be 0 (paper) or 1 (watertight)";
    else if (p[TM3_ISECT_METHOD] == TM3_METHOD_WATERTIGHT && s->fidelity == TM3_FIDELITY_CYCLE)
        why = "the watertight method has no cycle-stepped model; use FIDELITY 1 (fast)";
    if (why) return chip_refuse(c, "isect", "%s", why);
    s->method = p[TM3_ISECT_METHOD];
    s->widths = isect_widths_divider(div_bits);
    return 0;
}

/* Cycles from a request's start to its result: reads, then the pipeline drain
 * (box requests run the paper's quad test whatever the method). */
static uint64_t isect_request_cycles(const struct isect_state *s, uint32_t n, int box)
{
    unsigned lat = box ? isect_latency(&s->widths) : isect_method_latency(s->method, &s->widths);
    return n ? (uint64_t)s->read_cycles * ((uint64_t)n + 1) + lat - 1 : 0;
}

/* The pipe whose memory controller is free first (lower index on a tie). */
static unsigned isect_free_pipe(const struct isect_state *s)
{
    unsigned best = 0;
    for (unsigned p = 1; p < s->pipes; p++)
        if (s->mc_free[p] < s->mc_free[best]) best = p;
    return best;
}

/* The scene header must be valid when a run starts (the host loads it by DMA). */
static int isect_begin(struct chip_ctx *c, void *state, uint64_t start)
{
    struct isect_state *s = state;
    uint64_t w[3];
    struct tm3_scene_hdr h;
    tm3_words_load(c->sram.base, w, 3);
    if (tm3_scene_hdr_unpack(w, &h) != 0) {
        return chip_refuse(c, "isect", "no valid scene header at SRAM address 0");
    }
    s->tri_count = h.tri_count;
    s->rec_count = h.tri_count + h.quad_count;
    uint64_t recs_end = (uint64_t)h.tri_base + (uint64_t)s->rec_count * TM3_TRI_BYTES;
    if (s->stats_addr && s->stats_addr < recs_end) {
        return chip_refuse(c, "isect", "the counter block at 0x%x overlaps the scene", s->stats_addr);
    }
    memset(s->counters, 0, sizeof s->counters);
    s->counters[TM3_IS_FIRST_CYCLE] = TM3_NEVER;
    for (unsigned p = 0; p < ISECT_MAX_PIPES; p++) s->mc_free[p] = start;
    s->q_head = s->q_len = s->d_head = s->d_len = 0;
    memset(&s->stats, 0, sizeof s->stats);
    return 0;
}

/* The request's records against its rays on the fast paths, each ray prepared once
 * per request: the paper's method (isect_fast_nearest3, bit-exact with
 * isect_fixed_ref: a record decoded once for its 3 rays) or the watertight one
 * (isect_wt_test, bit-exact with isect_wt_ref).  -1 for a record that does not unpack. */
static int isect_compute_records(struct chip_ctx *c, struct isect_state *s, const struct chipmsg_isect_req *q,
                                 const struct isect_ray rays[ISECT_RAYS_PER_TRI],
                                 struct isect_nearest near[ISECT_RAYS_PER_TRI])
{
    int wt = s->method == TM3_METHOD_WATERTIGHT;
    struct isect_fast f;
    struct isect_fast_ray fr[ISECT_RAYS_PER_TRI];
    struct isect_wt wf;
    struct isect_wt_ray wr[ISECT_RAYS_PER_TRI];
    if (wt) isect_wt_init(&wf, &s->widths);
    else isect_fast_init(&f, &s->widths);
    for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
        if (wt) isect_wt_ray_prepare(&wf, &rays[i], &wr[i]);
        else isect_fast_ray_prepare(&f, &rays[i], &fr[i]);
    }
    for (uint32_t id = q->first; id < q->first + q->count; id++) {
        struct tm3_tri_rec rec;
        tm3_words_load(c->sram.base + tm3_tri_addr(id), rec.w, TM3_TRI_WORDS);
        if (!wt) {
            struct isect_fast_tri ft;
            if (isect_fast_tri_unpack(&f, &rec, id, &ft) != 0) return -1; /* = tm3_tri_unpack + prepare */
            isect_fast_nearest3(&f, &ft, fr, near, &s->stats); /* = isect_fast_test3, nearest update, stats */
            continue;
        }
        struct tm3_tri t;
        struct isect_tri tri;
        struct isect_wt_tri wtt;
        if (tm3_tri_unpack(&rec, &t) != 0) return -1;
        isect_tri_from_scene(&t, id, &tri);
        isect_wt_tri_prepare(&wf, &tri, &wtt);
        for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
            struct isect_result r;
            isect_wt_test(&wf, &wtt, &wr[i], &r);
            isect_nearest_update(&near[i], &r);
            isect_stats_add(&s->stats, &r);
        }
    }
    return 0;
}

/* Test the request's records against its rays; the nearest per ray and the cycles. */
static int isect_compute(struct chip_ctx *c, struct isect_state *s, const struct chipmsg_isect_req *q,
                         struct chipmsg_isect_res *res, uint64_t *cycles)
{
    struct isect_ray rays[ISECT_RAYS_PER_TRI];
    for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++)
        isect_ray_from_scene(&q->ray[i < q->nrays ? i : 0], &rays[i]); /* idle slots repeat ray 0 */
    struct isect_nearest near[ISECT_RAYS_PER_TRI];
    for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) isect_nearest_reset(&near[i]);
    if (s->fidelity == TM3_FIDELITY_CYCLE) {
        if (isect_group_run(&s->widths, c->sram.base, c->sram.bytes, q->first, q->count, rays, near, &s->stats,
                            cycles) != 0)
            return -1;
    } else {
        if (isect_compute_records(c, s, q, rays, near) != 0) return -1;
        *cycles = isect_request_cycles(s, q->count, 0);
    }
    res->tag = q->tag;
    res->nrays = q->nrays;
    for (unsigned i = 0; i < CHIPMSG_GROUP; i++) isect_nearest_to_hit(&near[i], &res->hit[i]);
    return 0;
}

/* Box request: per bounding object and ray, hit and entry distance. */
static int isect_compute_boxes(struct chip_ctx *c, struct isect_state *s, const struct chipmsg_isect_req *q,
                               struct chipmsg_box_res *res)
{
    struct isect_ray rays[ISECT_RAYS_PER_TRI];
    struct isect_fast f;
    struct isect_fast_ray fr[ISECT_RAYS_PER_TRI];
    isect_fast_init(&f, &s->widths); /* bit-exact with isect_fixed_ref */
    for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
        isect_ray_from_scene(&q->ray[i < q->nrays ? i : 0], &rays[i]);
        isect_fast_ray_prepare(&f, &rays[i], &fr[i]);
    }
    memset(res, 0, sizeof *res);
    res->tag = q->tag;
    res->nrays = q->nrays;
    res->children = q->count / TM3_HIER_BOX_QUADS;
    for (uint32_t b = 0; b < res->children; b++) {
        unsigned hits[ISECT_RAYS_PER_TRI] = {0};
        uint32_t tmin[ISECT_RAYS_PER_TRI] = {UINT32_MAX, UINT32_MAX, UINT32_MAX};
        for (uint32_t k = 0; k < TM3_HIER_BOX_QUADS; k++) {
            uint32_t id = q->first + b * TM3_HIER_BOX_QUADS + k;
            struct tm3_tri_rec rec;
            struct isect_fast_tri ft;
            tm3_words_load(c->sram.base + tm3_tri_addr(id), rec.w, TM3_TRI_WORDS);
            if (isect_fast_tri_unpack(&f, &rec, id, &ft) != 0) return -1; /* = tm3_tri_unpack + prepare */
            /* = isect_fast_test3, then per ray the stats, the hit count and the
             * smallest t of the hit quads it enters by (isect_quad_entered); -1: not a quad */
            if (isect_fast_box3(&f, &ft, fr, hits, tmin, &s->stats) != 0) return -1;
        }
        for (unsigned r = 0; r < ISECT_RAYS_PER_TRI; r++) {
            res->hit[b][r] = hits[r] > 0;
            res->t[b][r] = tmin[r] == UINT32_MAX ? 0 : tmin[r]; /* entered through none: starts inside */
        }
    }
    return 0;
}

/* Start every waiting request whose start cycle falls before `end`. */
static int isect_start_jobs(struct chip_ctx *c, struct isect_state *s, uint64_t end)
{
    while (s->q_len) {
        struct isect_job *j = &s->queue[s->q_head];
        unsigned pipe = isect_free_pipe(s);
        int untimed = chip_untimed(c);
        uint64_t start = j->arrive > s->mc_free[pipe] || untimed ? j->arrive : s->mc_free[pipe];
        if (start >= end) return 0;
        if (s->d_len == ISECT_QUEUE) break;
        const struct chipmsg_isect_req *q = &j->req;
        int box = j->kind == CHIPMSG_BOX_REQ;
        uint32_t limit = box ? s->rec_count : s->tri_count;
        if ((uint64_t)q->first + q->count > limit ||
            (box && (q->count == 0 || q->count % TM3_HIER_BOX_QUADS || q->count / TM3_HIER_BOX_QUADS > CHIPMSG_BOX_MAX))) {
            return chip_refuse(c, "isect", "%s request for records %u..%llu, the scene has %u%s",
                               box ? "box" : "triangle", q->first, (unsigned long long)q->first + q->count - 1, limit,
                               box ? " (and boxes come as 6 quads each, at most 8 boxes)" : "");
        }
        struct isect_done *d = &s->done[(s->d_head + s->d_len) % ISECT_QUEUE];
        uint64_t cycles = isect_request_cycles(s, q->count, box);
        int bad = box ? isect_compute_boxes(c, s, q, &d->box) : isect_compute(c, s, q, &d->res, &cycles);
        if (bad) {
            return chip_refuse(c, "isect", "a record in %u..%u is not a %s record", q->first, q->first + q->count - 1,
                               box ? "quad" : "triangle");
        }
        d->kind = box ? CHIPMSG_BOX_RES : CHIPMSG_ISECT_RES;
        if (untimed) cycles = 0;
        d->at = start + cycles;
        d->to = j->from;
        /* keep the done list in completion order: a short request on the other pipe
         * may finish before a long one (equal cycles: the earlier request first) */
        for (unsigned i = s->d_len; i > 0; i--) {
            struct isect_done *prev = &s->done[(s->d_head + i - 1) % ISECT_QUEUE];
            struct isect_done *cur = &s->done[(s->d_head + i) % ISECT_QUEUE];
            if (prev->at <= cur->at) break;
            struct isect_done tmp = *prev;
            *prev = *cur;
            *cur = tmp;
        }
        s->counters[TM3_IS_REQUESTS]++;
        s->counters[TM3_IS_RECORDS] += q->count;
        s->counters[TM3_IS_TESTS] += (uint64_t)q->count * ISECT_RAYS_PER_TRI;
        s->counters[TM3_IS_BUSY_CYCLES] += (uint64_t)q->count * s->read_cycles;
        if (s->counters[TM3_IS_FIRST_CYCLE] == TM3_NEVER) s->counters[TM3_IS_FIRST_CYCLE] = start;
        if (q->count && start + cycles - 1 > s->counters[TM3_IS_LAST_CYCLE])
            s->counters[TM3_IS_LAST_CYCLE] = start + cycles - 1;
        s->d_len++;
        if (!untimed) s->mc_free[pipe] = start + (q->count ? (uint64_t)s->read_cycles * (q->count + 1) : 1);
        chip_active(c, start);
        s->q_head = (s->q_head + 1) % ISECT_QUEUE;
        s->q_len--;
    }
    return 0;
}

/* Start what may start before `end` and send every result due before it; results
 * leave in completion order, and finishing work frees room to start more. */
static int isect_drain(struct chip_ctx *c, struct isect_state *s, uint64_t end)
{
    for (;;) {
        int rc = isect_start_jobs(c, s, end);
        if (rc) return rc;
        if (!s->d_len || s->done[s->d_head].at >= end) return 0;
        struct isect_done *d = &s->done[s->d_head];
        uint8_t buf[LINK_PAYLOAD_BYTES];
        uint32_t bits = d->kind == CHIPMSG_BOX_RES ? chipmsg_box_res_pack(&d->box, buf)
                                                   : chipmsg_isect_res_pack(&d->res, buf);
        rc = chip_send(c, d->to, d->at, d->kind, buf, bits, NULL);
        if (rc) return rc;
        chip_active(c, d->at);
        s->d_head = (s->d_head + 1) % ISECT_QUEUE;
        s->d_len--;
    }
}

static int isect_window(struct chip_ctx *c, void *state, uint64_t start, uint64_t end)
{
    (void)start;
    struct isect_state *s = state;
    struct link_msg m;
    while (chip_recv(c, end, &m)) {
        int known = m.kind == CHIPMSG_ISECT_REQ || m.kind == CHIPMSG_BOX_REQ;
        if (!known || s->q_len == ISECT_QUEUE) {
            return chip_refuse(c, "isect", "%s from chip %u at cycle %llu",
                               !known ? "unexpected message" : "request queue overflow", m.src,
                               (unsigned long long)m.arrive_cycle);
        }
        struct isect_job *j = &s->queue[(s->q_head + s->q_len) % ISECT_QUEUE];
        if (chipmsg_isect_req_unpack(m.payload, m.bits, &j->req) != 0) {
            return chip_refuse(c, "isect", "malformed request from chip %u", m.src);
        }
        j->arrive = m.arrive_cycle;
        j->from = m.src;
        j->kind = m.kind;
        s->q_len++;
        chip_active(c, m.arrive_cycle);
        if (chip_untimed(c)) { /* a wavefront of a whole tile: answer each request as it comes */
            int rc = isect_drain(c, s, end);
            if (rc) return rc;
        }
    }
    return isect_drain(c, s, end);
}

static uint64_t isect_next(struct chip_ctx *c, void *state)
{
    (void)c;
    struct isect_state *s = state;
    uint64_t next = TM3_NEVER;
    if (s->d_len) next = s->done[s->d_head].at;
    if (s->q_len) {
        uint64_t a = s->queue[s->q_head].arrive, f = s->mc_free[isect_free_pipe(s)], st = a > f ? a : f;
        if (st < next) next = st;
    }
    return next;
}

/* Lookahead: results computed or queued for `dst` leave no earlier than their
 * cycle (a queued request: once a memory controller is free, plus its length). */
static uint64_t isect_next_send(struct chip_ctx *c, void *state, unsigned dst)
{
    (void)c;
    const struct isect_state *s = state;
    uint64_t t = TM3_NEVER;
    for (unsigned i = 0; i < s->d_len; i++) {
        const struct isect_done *d = &s->done[(s->d_head + i) % ISECT_QUEUE];
        if (d->to == dst && d->at < t) t = d->at;
    }
    uint64_t free = s->mc_free[isect_free_pipe(s)];
    for (unsigned i = 0; i < s->q_len; i++) {
        const struct isect_job *j = &s->queue[(s->q_head + i) % ISECT_QUEUE];
        uint64_t at = (j->arrive > free ? j->arrive : free) +
                      isect_request_cycles(s, j->req.count, j->kind == CHIPMSG_BOX_REQ);
        if (j->from == dst && at < t) t = at;
    }
    return t;
}

/* A request is answered to its sender only, no sooner than an empty one (0 cycles). */
static uint32_t isect_reaction(struct chip_ctx *c, void *state, unsigned src, unsigned dst)
{
    (void)c, (void)state;
    return src == dst ? (uint32_t)isect_request_cycles(state, 0, 0) : LINK_NO_PATH;
}

static int isect_end(struct chip_ctx *c, void *state)
{
    struct isect_state *s = state;
    if (s->counters[TM3_IS_REQUESTS]) { /* pipe-cycles from the first start to the last pipe's end, minus busy */
        uint64_t last = 0;
        for (unsigned p = 0; p < s->pipes; p++)
            if (s->mc_free[p] > last) last = s->mc_free[p];
        s->counters[TM3_IS_IDLE_CYCLES] =
            s->pipes * (last - s->counters[TM3_IS_FIRST_CYCLE]) - s->counters[TM3_IS_BUSY_CYCLES];
    }
    if (s->stats_addr) tm3_words_store(c->sram.base + s->stats_addr, s->counters, TM3_IS_COUNT);
    if (s->stats.overflowed) {
        return chip_refuse(c, "isect", "%llu of %llu tests overflowed a register",
                           (unsigned long long)s->stats.overflowed, (unsigned long long)s->stats.tests);
    }
    return 0;
}

const struct chip_role_ops role_isect_ops = {CHIP_ROLE_OPS_FIELDS(isect, TM3_ROLE_ISECT, struct isect_state)};
