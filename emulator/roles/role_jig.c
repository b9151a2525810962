/*
 * role_jig.c - the test jig (paper §5): generates the eye rays of one image tile
 * from the camera record in its SRAM, sends them in groups of three to the
 * intersection unit (brute force over NTRIS triangles) or to the hierarchy unit,
 * stores every result in its SRAM, and counts cycles from the first ray sent to
 * the last result received (the paper's cycle-accurate counter).
 *
 * Timing: one ray per cycle from the generator, so a group is ready 3 cycles after
 * the previous one started; a group goes out when it is ready, a credit is free
 * (CREDITS groups in flight at most) and the link is free.  Results are written to
 * SRAM as they arrive (two words per ray, hidden behind the next arrival).
 * Transaction-timed: it wakes only at sends and arrivals.  Lookahead: its next
 * group is known; a result makes it send (next group, SHADE) in its arrival cycle.
 *
 * Untimed runs (chip_untimed): no generator time, and CHIP_UNTIMED_WAVE credits
 * instead of CREDITS, so a tile's groups go out as one wave (the rest as results
 * come back); the results are stored as they come.
 *
 * With a shader (PARAM SHADER = TM3_JIG_SHADER_EN | chip; our extension) every
 * result group is also forwarded, as one SHADE message offered on the jig->shader
 * link at the cycle the group arrived; the link's timing model does the rest.
 */
#include <stdio.h>
#include <string.h>

#include "chip.h"
#include "roles.h"
#include "chipmsg.h"
#include "tm3_render.h"

#define JIG_MAX_CREDITS 8u
#define JIG_RAY_CYCLES 1u /* generator: one ray per cycle */

struct jig_state {
    uint32_t target, camera_addr, results_addr, ntris, credits;
    uint32_t shader;      /* chip to forward result groups to, or TM3_NUM_CHIPS for none */
    uint32_t x0, y0, tw, th;
    struct tm3_camera cam;
    uint64_t rays_total, rays_sent, rays_done;
    uint32_t in_flight;
    uint32_t credits_run; /* credits, or CHIP_UNTIMED_WAVE on an untimed run */
    uint64_t gen_ready;   /* cycle the next group is generated */
    uint64_t not_before;  /* a group waiting for a credit goes out no earlier than this */
    uint64_t first_send, last_result;
    uint64_t groups;
};

static int jig_fail(struct chip_ctx *c, const char *why)
{
    return chip_refuse(c, "jig", "%s", why);
}

static int jig_program(struct chip_ctx *c, void *state, const uint32_t p[TM3_NUM_PARAMS])
{
    struct jig_state *s = state; /* each parameter is checked as it is taken */
    s->target = p[TM3_JIG_TARGET];
    if (s->target >= TM3_NUM_CHIPS || s->target == c->index) return jig_fail(c, "TARGET must be another chip");
    uint32_t sh = p[TM3_JIG_SHADER];
    s->shader = TM3_NUM_CHIPS;
    if (sh != 0) {
        if ((sh & ~0xffu) != TM3_JIG_SHADER_EN) return jig_fail(c, "SHADER must be 0 (none) or 0x100 | chip");
        s->shader = sh & 0xffu;
        if (s->shader >= TM3_NUM_CHIPS || s->shader == c->index || s->shader == s->target)
            return jig_fail(c, "SHADER must name a chip other than the jig and its TARGET");
    }
    const char *bad_tile =
        chipmsg_tile_decode_checked(p[TM3_JIG_TILE_XY], p[TM3_JIG_TILE_WH], &s->x0, &s->y0, &s->tw, &s->th);
    if (bad_tile) return jig_fail(c, bad_tile);
    s->ntris = p[TM3_JIG_NTRIS];
    s->credits = p[TM3_JIG_CREDITS] ? p[TM3_JIG_CREDITS] : 2;
    if (s->credits > JIG_MAX_CREDITS) return jig_fail(c, "CREDITS must be 1..8");
    s->camera_addr = p[TM3_JIG_CAMERA];
    s->results_addr = p[TM3_JIG_RESULTS];
    if ((s->camera_addr | s->results_addr) & 7) return jig_fail(c, "CAMERA and RESULTS must be 8-byte aligned");
    if (!sram_range_ok(&c->sram, s->camera_addr, TM3_JIG_STATUS_OFFSET + TM3_JIG_STATUS_WORDS * 8))
        return jig_fail(c, "the camera record and status lie past the end of SRAM");
    uint64_t bytes = (uint64_t)s->tw * s->th * TM3_HIT_BYTES;
    if (!sram_range_ok(&c->sram, s->results_addr, bytes)) {
        return chip_refuse(c, "jig",
                           "a %ux%u tile needs %llu bytes of results at 0x%x, past the end of the 2 MiB SRAM", s->tw,
                           s->th, (unsigned long long)bytes, s->results_addr);
    }
    uint64_t cam_end = (uint64_t)s->camera_addr + TM3_JIG_STATUS_OFFSET + TM3_JIG_STATUS_WORDS * 8;
    if (s->results_addr < cam_end && s->camera_addr < s->results_addr + bytes)
        return jig_fail(c, "the results overlap the camera record");
    return 0;
}

static int jig_begin(struct chip_ctx *c, void *state, uint64_t start)
{
    struct jig_state *s = state;
    uint64_t w[TM3_CAMERA_WORDS];
    tm3_words_load(c->sram.base + s->camera_addr, w, TM3_CAMERA_WORDS);
    if (tm3_camera_unpack(w, &s->cam) != 0) return jig_fail(c, "the camera record is not valid");
    if ((uint64_t)s->x0 + s->tw > s->cam.width || (uint64_t)s->y0 + s->th > s->cam.height)
        return jig_fail(c, "the tile lies outside the image");
    s->rays_total = (uint64_t)s->tw * s->th;
    s->rays_sent = s->rays_done = 0;
    s->in_flight = 0;
    s->gen_ready = chip_untimed(c) ? start : start + CHIPMSG_GROUP * JIG_RAY_CYCLES;
    s->credits_run = chip_untimed(c) ? CHIP_UNTIMED_WAVE : s->credits;
    s->not_before = start;
    s->first_send = s->last_result = TM3_NEVER;
    s->groups = 0;
    return 0;
}

/* The cycle the next group may go out, or TM3_NEVER if it must wait for a credit. */
static uint64_t jig_send_time(struct chip_ctx *c, const struct jig_state *s)
{
    if (s->rays_sent == s->rays_total || s->in_flight == s->credits_run) return TM3_NEVER;
    uint64_t t = s->gen_ready, free = chip_link_free(c, s->target);
    if (free > t) t = free;
    return s->not_before > t ? s->not_before : t;
}

/* Store one result record for the ray with pixel id `id`. */
static int jig_store(struct chip_ctx *c, struct jig_state *s, const struct tm3_hit *h, uint32_t id)
{
    uint32_t x = id % s->cam.width, y = id / s->cam.width;
    if (x < s->x0 || x >= s->x0 + s->tw || y < s->y0 || y >= s->y0 + s->th) return -1;
    struct tm3_hit_rec r;
    tm3_hit_pack(h, &r);
    uint64_t at = s->results_addr + ((uint64_t)(y - s->y0) * s->tw + (x - s->x0)) * TM3_HIT_BYTES;
    tm3_words_store(c->sram.base + at, r.w, TM3_HIT_WORDS);
    return 0;
}

/* Forward a result group (tile rays k .. k + nrays - 1) to the shader at `now`. */
static int jig_forward(struct chip_ctx *c, struct jig_state *s, const struct chipmsg_isect_res *res, uint64_t k,
                       uint64_t now)
{
    struct chipmsg_shade m = {0};
    m.x = s->x0 + (uint32_t)(k % s->tw);
    m.y = s->y0 + (uint32_t)(k / s->tw);
    m.nrays = res->nrays;
    memcpy(m.hit, res->hit, sizeof m.hit);
    uint8_t buf[CHIPMSG_SHADE_WORDS * 8];
    uint32_t bits = chipmsg_shade_pack(&m, buf);
    return chip_send(c, s->shader, now, CHIPMSG_SHADE, buf, bits, NULL);
}

/* Take one result message: store its rays, free its credit. */
static int jig_receive(struct chip_ctx *c, struct jig_state *s, const struct link_msg *m)
{
    struct chipmsg_isect_res res;
    if (m->kind != CHIPMSG_ISECT_RES || chipmsg_isect_res_unpack(m->payload, m->bits, &res) != 0 ||
        s->in_flight == 0 || res.tag >= s->groups)
        return jig_fail(c, "unexpected or malformed result message");
    /* The tag is the group number; its rays are tile pixels 3*tag .. 3*tag+2. */
    for (uint32_t i = 0; i < res.nrays; i++) {
        uint64_t k = (uint64_t)res.tag * CHIPMSG_GROUP + i;
        uint32_t id = (s->y0 + (uint32_t)(k / s->tw)) * s->cam.width + s->x0 + (uint32_t)(k % s->tw);
        if (k >= s->rays_total || jig_store(c, s, &res.hit[i], id) != 0)
            return jig_fail(c, "a result names a ray outside the tile");
    }
    if (s->shader < TM3_NUM_CHIPS) {
        int rc = jig_forward(c, s, &res, (uint64_t)res.tag * CHIPMSG_GROUP, m->arrive_cycle);
        if (rc) return rc;
    }
    if (s->in_flight == s->credits_run && m->arrive_cycle > s->not_before) s->not_before = m->arrive_cycle;
    s->rays_done += res.nrays;
    chip_progress(c, s->rays_done);
    s->in_flight--;
    s->last_result = m->arrive_cycle;
    chip_active(c, m->arrive_cycle);
    return 0;
}

/* Generate the next group and send it at cycle t. */
static int jig_send(struct chip_ctx *c, struct jig_state *s, uint64_t t)
{
    struct chipmsg_isect_req q = {0};
    q.tag = (uint32_t)s->groups;
    q.first = 0;
    q.count = s->ntris;
    for (; q.nrays < CHIPMSG_GROUP && s->rays_sent < s->rays_total; q.nrays++, s->rays_sent++) {
        uint32_t x = s->x0 + (uint32_t)(s->rays_sent % s->tw), y = s->y0 + (uint32_t)(s->rays_sent / s->tw);
        if (tm3_camera_ray(&s->cam, x, y, &q.ray[q.nrays]) != 0) return jig_fail(c, "the camera gives a zero direction");
    }
    uint8_t buf[CHIPMSG_ISECT_REQ_WORDS * 8];
    uint32_t bits = chipmsg_isect_req_pack(&q, buf);
    if (!bits) return jig_fail(c, "a ray does not pack");
    int rc = chip_send(c, s->target, t, CHIPMSG_ISECT_REQ, buf, bits, NULL);
    if (rc) return rc;
    if (s->first_send == TM3_NEVER) s->first_send = t;
    chip_active(c, t);
    s->groups++;
    s->in_flight++;
    s->gen_ready = chip_untimed(c) ? t : t + CHIPMSG_GROUP * JIG_RAY_CYCLES;
    return 0;
}

/* chip_window_merge's hooks over jig_send_time, jig_send and jig_receive. */
static uint64_t jig_next_send_at(struct chip_ctx *c, void *state) { return jig_send_time(c, state); }
static int jig_send_at(struct chip_ctx *c, void *state, uint64_t t) { return jig_send(c, state, t); }
static int jig_take(struct chip_ctx *c, void *state, const struct link_msg *m) { return jig_receive(c, state, m); }

/* Sends and arrivals in time order (an arrival first on a tie, so its credit counts). */
static int jig_window(struct chip_ctx *c, void *state, uint64_t start, uint64_t end)
{
    (void)start;
    return chip_window_merge(c, state, end, jig_next_send_at, jig_send_at, jig_take);
}

static uint64_t jig_next(struct chip_ctx *c, void *state)
{
    return jig_send_time(c, state);
}

/* Lookahead: only ray groups to the target go out on their own. */
static uint64_t jig_next_send(struct chip_ctx *c, void *state, unsigned dst)
{
    const struct jig_state *s = state;
    return dst == s->target ? jig_send_time(c, s) : TM3_NEVER;
}

/* A result may free a credit (the next group can go at once) and is forwarded to
 * the shader in its arrival cycle; nothing else makes the jig send. */
static uint32_t jig_reaction(struct chip_ctx *c, void *state, unsigned src, unsigned dst)
{
    (void)c;
    const struct jig_state *s = state;
    return src == s->target && (dst == s->target || dst == s->shader) ? 0 : LINK_NO_PATH;
}

/* Write the status record: the cycle counter and what was done. */
static int jig_end(struct chip_ctx *c, void *state)
{
    struct jig_state *s = state;
    uint64_t w[TM3_JIG_STATUS_WORDS] = {s->first_send, s->last_result, s->groups, s->rays_done};
    tm3_words_store(c->sram.base + s->camera_addr + TM3_JIG_STATUS_OFFSET, w, TM3_JIG_STATUS_WORDS);
    if (s->rays_done != s->rays_total) {
        return chip_refuse(c, "jig", "%llu of %llu rays came back", (unsigned long long)s->rays_done,
                           (unsigned long long)s->rays_total);
    }
    return 0;
}

const struct chip_role_ops role_jig_ops = {CHIP_ROLE_OPS_FIELDS(jig, TM3_ROLE_JIG, struct jig_state)};
