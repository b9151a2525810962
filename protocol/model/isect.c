/*
 * isect.c - the fixed-point ray-triangle datapath of FPGA 0 (paper §2.1, §4.1,
 * §4.2.1, §4.2.2).  Moller-Trumbore by Cramer's rule with integer arithmetic:
 *
 *   e1, e2 = raw offsets of V1, V2 from V0 (granularity units)    stage 1
 *   T = O - V0                                                   stage 1
 *   P = D x e2,  Q = T x e1                                      stage 2
 *   det = P.e1, u = P.T, v = Q.D, t = Q.e2   (products, sums)    stages 3, 4
 *   det < 0: negate all four                                     stage 5
 *   (u, v) >>= 4 * scale                                         stage 6
 *   hit iff det > 0, u >= 0, v >= 0, u + v <= det, t > 0          stage 7
 *   t = t/det (Q15.16), u = u/det, v = v/det (Q1.30)             31 divider steps
 *
 * Why the shift: with true edges E = e << 4k, det scales by 2^8k, the u and v
 * numerators by 2^4k, the t numerator by 2^8k; so u and v computed from raw
 * offsets are 2^4k too large and t is unchanged (§4.1: "only a shift to the right
 * of the resulting (u,v)").  Every register is range-checked against its width
 * in struct isect_widths; a misfit wraps like the hardware register and raises
 * an ISECT_OV bit.  The fast path (isect_fast_*) leaves the checks out only where
 * the widths prove no register can misfit, and runs the checked reference
 * otherwise, so its results are the reference's bit for bit.  No global mutable
 * state.
 */
#include "isect.h"

#include <assert.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct isect_widths isect_widths_default(void)
{
    struct isect_widths w = {
        .world_bits = TM3_WORLD_BITS,
        .offset_bits = TM3_OFFSET_BITS,
        .dir_bits = TM3_DIR_BITS,
        .scale_log2_step = TM3_SCALE_LOG2_STEP,
        .acc_bits = 64,
        .quot_bits = ISECT_DIV_CYCLES,
        .t_frac_bits = 16,
        .uv_frac_bits = 30,
    };
    return isect_widths_derive(&w);
}

struct isect_widths isect_widths_divider(unsigned quot_bits)
{
    struct isect_widths w = isect_widths_default();
    w.quot_bits = quot_bits;
    w.t_frac_bits = quot_bits - 15u;  /* t keeps its 15 integer bits */
    w.uv_frac_bits = quot_bits - 1u;  /* u, v keep their 1 */
    return w;
}

unsigned isect_latency(const struct isect_widths *w) { return ISECT_HIT_CYCLES + w->quot_bits; }

uint64_t isect_group_cycles(const struct isect_widths *w, uint32_t n)
{
    return (uint64_t)ISECT_TRI_READ_CYCLES * ((uint64_t)n + 1) + isect_latency(w) - 1;
}

static unsigned cap(unsigned bits, unsigned limit) { return bits < limit ? bits : limit; }

struct isect_widths isect_widths_derive(const struct isect_widths *in)
{
    /* A product of a-bit and b-bit signed values fits a+b bits; a sum of two
     * adds one bit, of three adds two.  Capped at acc_bits (the one-cycle limit)
     * and det at 62 (the divider's remainder doubles it). */
    struct isect_widths w = *in;
    unsigned acc = w.acc_bits;
    w.tvec_bits = cap(w.world_bits + 1, acc);
    w.p_bits = cap(w.dir_bits + w.offset_bits + 1, acc);
    w.q_bits = cap(w.tvec_bits + w.offset_bits + 1, acc);
    w.det_bits = cap(cap(w.p_bits + w.offset_bits + 2, acc), 62);
    w.u_bits = cap(w.p_bits + w.tvec_bits + 2, acc);
    w.v_bits = cap(w.q_bits + w.dir_bits + 2, acc);
    w.t_bits = cap(w.q_bits + w.offset_bits + 2, acc);
    return w;
}

int isect_widths_check(const struct isect_widths *w, char *err, size_t errlen)
{
    struct { const char *name; unsigned v, lo, hi; } f[] = {
        {"acc_bits", w->acc_bits, 2, 64},
        {"world_bits", w->world_bits, 1, 62},
        {"offset_bits", w->offset_bits, 2, 62},
        {"dir_bits", w->dir_bits, 2, 62},
        {"scale_log2_step", w->scale_log2_step, 0, 20},
        {"tvec_bits", w->tvec_bits, 2, w->acc_bits},
        {"p_bits", w->p_bits, 2, w->acc_bits},
        {"q_bits", w->q_bits, 2, w->acc_bits},
        {"det_bits", w->det_bits, 2, w->acc_bits < 62 ? w->acc_bits : 62},
        {"u_bits", w->u_bits, 2, w->acc_bits},
        {"v_bits", w->v_bits, 2, w->acc_bits},
        {"t_bits", w->t_bits, 2, w->acc_bits},
        {"quot_bits", w->quot_bits, ISECT_DIV_CYCLES_MIN, ISECT_DIV_CYCLES},
        /* the result record holds t as Q15.16 and u, v as Q1.30 (docs/datapath.md) */
        {"t_frac_bits", w->t_frac_bits, w->quot_bits - 15, w->quot_bits - 15},
        {"uv_frac_bits", w->uv_frac_bits, w->quot_bits - 1, w->quot_bits - 1},
    };
    for (size_t i = 0; i < sizeof f / sizeof f[0]; i++) {
        if (f[i].v < f[i].lo || f[i].v > f[i].hi) {
            snprintf(err, errlen, "isect width %s = %u is outside %u..%u", f[i].name, f[i].v,
                     f[i].lo, f[i].hi);
            return -1;
        }
    }
    return 0;
}

void isect_tri_from_scene(const struct tm3_tri *s, uint32_t id, struct isect_tri *t)
{
    for (int i = 0; i < 3; i++) {
        t->v0[i] = s->v0[i];
        t->e1[i] = s->e1[i];
        t->e2[i] = s->e2[i];
    }
    t->scale = s->scale;
    t->quad = s->quad;
    t->id = id;
}

void isect_ray_from_scene(const struct tm3_ray *s, struct isect_ray *r)
{
    for (int i = 0; i < 3; i++) {
        r->o[i] = s->o[i];
        r->d[i] = s->d[i];
    }
    r->id = s->id;
}

int isect_quad_entered(const struct tm3_tri *q, const struct tm3_ray *ray)
{
    int64_t n[3] = {(int64_t)q->e1[1] * q->e2[2] - (int64_t)q->e1[2] * q->e2[1],
                    (int64_t)q->e1[2] * q->e2[0] - (int64_t)q->e1[0] * q->e2[2],
                    (int64_t)q->e1[0] * q->e2[1] - (int64_t)q->e1[1] * q->e2[0]};
    return ray->d[0] * n[0] + ray->d[1] * n[1] + ray->d[2] * n[2] < 0; /* |.| < 3 * 2^46 */
}

/* ---- register arithmetic ----------------------------------------------------- */

static int fits_signed(int64_t x, unsigned b)
{
    if (b >= 64) return 1;
    int64_t lim = (int64_t)1 << (b - 1);
    return x >= -lim && x < lim;
}

/* Two's-complement truncation to b bits, as a b-bit register holds x. */
static int64_t wrap_signed(int64_t x, unsigned b)
{
    if (b >= 64) return x;
    uint64_t m = (1ull << b) - 1;
    uint64_t u = (uint64_t)x & m;
    if (u >> (b - 1)) return (int64_t)u - (int64_t)m - 1;
    return (int64_t)u;
}

/* Latch x into a b-bit signed register; a misfit wraps and raises reg's flag. */
static int64_t reg_s(int64_t x, unsigned b, enum isect_reg_id reg, uint32_t *ovf)
{
    if (!fits_signed(x, b)) {
        *ovf |= ISECT_OV(reg);
        return wrap_signed(x, b);
    }
    return x;
}

/* An unsigned b-bit input (world coordinate). */
static int64_t reg_u(int64_t x, unsigned b, uint32_t *ovf)
{
    uint64_t m = (b >= 63) ? (uint64_t)INT64_MAX : (1ull << b) - 1;
    if (x < 0 || (uint64_t)x > m) {
        *ovf |= ISECT_OV(ISECT_R_INPUT);
        return (int64_t)((uint64_t)x & m);
    }
    return x;
}

/* a * b in an acc_bits multiplier. */
static int64_t mul(const struct isect_widths *w, int64_t a, int64_t b, uint32_t *ovf)
{
    int64_t r;
    if (__builtin_mul_overflow(a, b, &r)) *ovf |= ISECT_OV(ISECT_R_PROD);
    return reg_s(r, w->acc_bits, ISECT_R_PROD, ovf);
}

/* a + b in an acc_bits adder. */
static int64_t add(const struct isect_widths *w, int64_t a, int64_t b, uint32_t *ovf)
{
    int64_t r;
    if (__builtin_add_overflow(a, b, &r)) *ovf |= ISECT_OV(ISECT_R_PROD);
    return reg_s(r, w->acc_bits, ISECT_R_PROD, ovf);
}

/* a - b in an acc_bits adder. */
static int64_t sub(const struct isect_widths *w, int64_t a, int64_t b, uint32_t *ovf)
{
    int64_t r;
    if (__builtin_sub_overflow(a, b, &r)) *ovf |= ISECT_OV(ISECT_R_PROD);
    return reg_s(r, w->acc_bits, ISECT_R_PROD, ovf);
}

/* -x in a b-bit register. */
static int64_t neg(int64_t x, unsigned b, uint32_t *ovf)
{
    int64_t r;
    if (__builtin_sub_overflow((int64_t)0, x, &r)) {
        *ovf |= ISECT_OV(ISECT_R_NEG);
        return x; /* -INT64_MIN wraps to itself */
    }
    return reg_s(r, b, ISECT_R_NEG, ovf);
}

/* Arithmetic right shift (floor division by 2^s) without relying on the
 * implementation-defined >> of negative values. */
static int64_t asr(int64_t x, unsigned s)
{
    if (s == 0) return x;
    if (s > 63) s = 63;
    return x >= 0 ? x >> s : ~(~x >> s);
}

/* ---- the stages --------------------------------------------------------------- */

void isect_step_edges(const struct isect_widths *w, const struct isect_tri *tri,
                      const struct isect_ray *ray, struct isect_reg *out)
{
    memset(out, 0, sizeof *out);
    out->tri_id = tri->id;
    out->ray_id = ray->id;
    uint32_t ovf = 0;
    out->scale = tri->scale;
    out->quad = tri->quad ? 1 : 0;
    if (tri->scale >= TM3_NUM_SCALES) {
        ovf |= ISECT_OV(ISECT_R_INPUT);
        out->scale = tri->scale & (TM3_NUM_SCALES - 1);
    }
    for (int i = 0; i < 3; i++) {
        int64_t v0 = reg_u(tri->v0[i], w->world_bits, &ovf);
        int64_t o = reg_u(ray->o[i], w->world_bits, &ovf);
        out->e1[i] = reg_s(tri->e1[i], w->offset_bits, ISECT_R_INPUT, &ovf);
        out->e2[i] = reg_s(tri->e2[i], w->offset_bits, ISECT_R_INPUT, &ovf);
        out->d[i] = reg_s(ray->d[i], w->dir_bits, ISECT_R_INPUT, &ovf);
        out->tv[i] = reg_s(sub(w, o, v0, &ovf), w->tvec_bits, ISECT_R_TVEC, &ovf);
    }
    out->ovf = ovf;
}

/* a x b, component i, each component a 2-multiplier, 1-adder unit. */
static int64_t cross_i(const struct isect_widths *w, const int64_t a[3], const int64_t b[3], int i,
                       uint32_t *ovf)
{
    int j = (i + 1) % 3, k = (i + 2) % 3;
    return sub(w, mul(w, a[j], b[k], ovf), mul(w, a[k], b[j], ovf), ovf);
}

void isect_step_cross(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    int64_t p[3], q[3];
    for (int i = 0; i < 3; i++) {
        p[i] = reg_s(cross_i(w, in->d, in->e2, i, &out->ovf), w->p_bits, ISECT_R_P, &out->ovf);
        q[i] = reg_s(cross_i(w, in->tv, in->e1, i, &out->ovf), w->q_bits, ISECT_R_Q, &out->ovf);
    }
    memcpy(out->p, p, sizeof p);
    memcpy(out->q, q, sizeof q);
}

void isect_step_dot_mul(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    for (int i = 0; i < 3; i++) {
        out->prod[0][i] = mul(w, in->p[i], in->e1[i], &out->ovf);
        out->prod[1][i] = mul(w, in->p[i], in->tv[i], &out->ovf);
        out->prod[2][i] = mul(w, in->q[i], in->d[i], &out->ovf);
        out->prod[3][i] = mul(w, in->q[i], in->e2[i], &out->ovf);
    }
}

/* Sum of three products into a b-bit register. */
static int64_t sum3(const struct isect_widths *w, const int64_t x[3], unsigned b, enum isect_reg_id reg,
                    uint32_t *ovf)
{
    return reg_s(add(w, add(w, x[0], x[1], ovf), x[2], ovf), b, reg, ovf);
}

void isect_step_dot_add(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    out->det = sum3(w, in->prod[0], w->det_bits, ISECT_R_DET, &out->ovf);
    out->un = sum3(w, in->prod[1], w->u_bits, ISECT_R_U, &out->ovf);
    out->vn = sum3(w, in->prod[2], w->v_bits, ISECT_R_V, &out->ovf);
    out->tn = sum3(w, in->prod[3], w->t_bits, ISECT_R_T, &out->ovf);
}

void isect_step_sign(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    out->det_zero = in->det == 0;
    out->flipped = in->det < 0;
    if (out->flipped) {
        out->det = neg(in->det, w->det_bits, &out->ovf);
        out->un = neg(in->un, w->u_bits, &out->ovf);
        out->vn = neg(in->vn, w->v_bits, &out->ovf);
        out->tn = neg(in->tn, w->t_bits, &out->ovf);
    }
}

void isect_step_scale(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    unsigned s = in->scale * w->scale_log2_step;
    out->un = asr(in->un, s);
    out->vn = asr(in->vn, s);
}

void isect_step_hit(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    /* u, v <= det are tested first so that u + v <= 2 det cannot overflow. */
    int hit = in->det > 0 && in->un >= 0 && in->vn >= 0 && in->un <= in->det && in->vn <= in->det &&
              (in->quad || in->un + in->vn <= in->det) && in->tn > 0;
    out->hit = (uint8_t)hit;
    if (hit) {
        isect_div_init(w, &out->div[0], (uint64_t)in->tn, (uint64_t)in->det, w->t_frac_bits);
        isect_div_init(w, &out->div[1], (uint64_t)in->un, (uint64_t)in->det, w->uv_frac_bits);
        isect_div_init(w, &out->div[2], (uint64_t)in->vn, (uint64_t)in->det, w->uv_frac_bits);
        for (int i = 0; i < 3; i++)
            if (out->div[i].saturated) out->ovf |= ISECT_OV(ISECT_R_QUOT);
    } else {
        memset(out->div, 0, sizeof out->div);
    }
}

const isect_stage_fn isect_hit_stages[ISECT_HIT_CYCLES - 1] = {
    isect_step_cross, isect_step_dot_mul, isect_step_dot_add,
    isect_step_sign, isect_step_scale, isect_step_hit,
};

/* ---- the divider ------------------------------------------------------------------ */

void isect_div_init(const struct isect_widths *w, struct isect_div *d, uint64_t num, uint64_t den,
                    unsigned frac)
{
    /* Long division of X = num << frac by den, quot_bits quotient bits.  The part
     * of X above the quotient bits, num >> (quot_bits - frac), must be < den or
     * the quotient does not fit: then it saturates. */
    memset(d, 0, sizeof *d);
    d->num = num;
    d->den = den;
    d->frac = frac;
    d->active = 1;
    d->rem = num >> (w->quot_bits - frac);
    if (den == 0 || d->rem >= den) {
        d->saturated = 1;
        d->active = 0;
        d->rem = 0;
        d->quot = (w->quot_bits >= 32) ? UINT32_MAX : (1u << w->quot_bits) - 1;
        d->step = w->quot_bits;
    }
}

void isect_div_step(const struct isect_widths *w, struct isect_div *d)
{
    if (!d->active || d->step >= w->quot_bits) return;
    unsigned j = w->quot_bits - 1 - d->step; /* quotient bit made this cycle */
    uint64_t bit = (j >= d->frac) ? (d->num >> (j - d->frac)) & 1u : 0;
    d->rem = (d->rem << 1) | bit;
    if (d->rem >= d->den) {
        d->rem -= d->den;
        d->quot |= 1u << j;
    }
    d->step++;
}

void isect_div_finish(const struct isect_widths *w, struct isect_div *d)
{
    /* The same long division, several quotient bits per machine division: with
     * rem < den < 2^L, (rem << c) stays below 2^63 for c = 63 - L. */
    if (!d->active) return;
    unsigned chunk = 63u - (64u - (unsigned)__builtin_clzll(d->den));
    while (d->step < w->quot_bits) {
        unsigned c = w->quot_bits - d->step;
        if (c > chunk) c = chunk;
        unsigned lo = w->quot_bits - d->step - c; /* lowest quotient bit made now */
        uint64_t mask = (1ull << c) - 1;
        uint64_t bits = (lo >= d->frac) ? (d->num >> (lo - d->frac)) & mask : (d->num << (d->frac - lo)) & mask;
        uint64_t x = (d->rem << c) | bits;
        d->quot |= (uint32_t)((x / d->den) << lo);
        d->rem = x % d->den;
        d->step += c;
    }
}

void isect_step_div(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out)
{
    if (out != in) *out = *in;
    for (int i = 0; i < 3; i++) isect_div_step(w, &out->div[i]);
}

/* ---- results and the one-call reference ----------------------------------------- */

void isect_result_from_reg(const struct isect_widths *w, const struct isect_reg *r, struct isect_result *out)
{
    unsigned align = ISECT_DIV_CYCLES - w->quot_bits; /* quotient bits fill the record field from the top */
    memset(out, 0, sizeof *out);
    out->tri_id = r->tri_id;
    out->ray_id = r->ray_id;
    out->hit = r->hit;
    out->det_zero = r->det_zero;
    out->ovf = r->ovf;
    out->det = r->det;
    out->un = r->un;
    out->vn = r->vn;
    out->tn = r->tn;
    if (r->hit) {
        out->t = r->div[0].quot << align;
        out->u = r->div[1].quot << align;
        out->v = r->div[2].quot << align;
    }
}

void isect_fixed_ref(const struct isect_widths *w, const struct isect_tri *tri,
                     const struct isect_ray *ray, struct isect_result *out)
{
    struct isect_reg r;
    isect_step_edges(w, tri, ray, &r);
    isect_step_cross(w, &r, &r);
    isect_step_dot_mul(w, &r, &r);
    isect_step_dot_add(w, &r, &r);
    isect_step_sign(w, &r, &r);
    isect_step_scale(w, &r, &r);
    isect_step_hit(w, &r, &r);
    if (r.hit)
        for (int i = 0; i < 3; i++) isect_div_finish(w, &r.div[i]);
    isect_result_from_reg(w, &r, out);
}

/* ---- the fast path ----------------------------------------------------------------- */

void isect_fast_init(struct isect_fast *f, const struct isect_widths *w)
{
    /* The proof.  isect_widths_derive's rule bounds every register by the input
     * widths: T = O - V0 of two W-bit unsigned values fits W + 1 bits, a product
     * of a- and b-bit values a + b bits, a sum of two one more, of three two more;
     * every multiplier and adder output is a product or partial sum inside one of
     * those formulas, so it fits too.  Each bound has slack (no value exceeds
     * half of what its register holds), so none reaches -2^(b-1) and the sign
     * stage's negation cannot wrap.  So when every register of w is at least as
     * wide as the rule gives from w's input widths, and the rule's widths are not
     * capped (u, v, t <= acc_bits <= 64, det <= 62), no register wraps for inputs
     * inside the input widths: every value is the exact integer, below 2^63 in
     * magnitude, which plain int64 holds.  Only the t divider can still flag
     * (saturate).  Anything else is not covered and runs the reference. */
    char err[4];
    memset(f, 0, sizeof *f);
    f->w = *w;
    if (isect_widths_check(w, err, sizeof err) != 0) return;
    unsigned W = w->world_bits, o = w->offset_bits, d = w->dir_bits, acc = w->acc_bits;
    unsigned tv = W + 1, p = d + o + 1, q = tv + o + 1;
    unsigned det = p + o + 2, u = p + tv + 2, v = q + d + 2, t = q + o + 2;
    if (det > 62 || det > acc || u > acc || v > acc || t > acc) return;
    if (w->tvec_bits < tv || w->p_bits < p || w->q_bits < q || w->det_bits < det || w->u_bits < u ||
        w->v_bits < v || w->t_bits < t)
        return;
    f->covered = 1;
    f->step = w->scale_log2_step;
    f->world_max = (int64_t)((1ull << W) - 1);
    f->off_lim = (int64_t)1 << (o - 1);
    f->dir_lim = (int64_t)1 << (d - 1);
    f->t_frac = w->t_frac_bits;
    f->uv_frac = w->uv_frac_bits;
    f->t_sat = w->quot_bits - w->t_frac_bits;
    f->align = ISECT_DIV_CYCLES - w->quot_bits;
    f->sat_quot = (1u << w->quot_bits) - 1;
    f->t_mul = (double)(1ull << f->t_frac) * (1.0 - 0x1p-48); /* exact */
    f->uv_mul = (double)(1ull << f->uv_frac) * (1.0 - 0x1p-48);
    /* every field a packed record can hold (protocol/tm3_scene.h) is inside the
     * input widths: isect_fast_tri_unpack needs no range check */
    f->records_fit = W >= TM3_WORLD_BITS && o >= TM3_OFFSET_BITS;
}

/* -lim <= x < lim, in unsigned arithmetic (one compare, no overflow for any x). */
static int in_signed(int64_t x, uint64_t lim) { return (uint64_t)x + lim < 2 * lim; }

void isect_fast_tri_prepare(const struct isect_fast *f, const struct isect_tri *t, struct isect_fast_tri *p)
{
    uint64_t wm = (uint64_t)f->world_max, ol = (uint64_t)f->off_lim;
    int ok = t->scale < TM3_NUM_SCALES;
    for (int i = 0; i < 3; i++) {
        p->v0[i] = t->v0[i];
        p->e1[i] = t->e1[i];
        p->e2[i] = t->e2[i];
        ok &= ((uint64_t)t->v0[i] <= wm) & in_signed(t->e1[i], ol) & in_signed(t->e2[i], ol);
    }
    p->scale = t->scale;
    p->id = t->id;
    p->quad = t->quad ? 1 : 0;
    p->tri_mask = t->quad ? 0 : -1;
    p->slow = (uint8_t)!(ok & f->covered);
    int in16 = 1;
    for (int i = 0; i < 3; i++) in16 &= in_signed(t->e1[i], 1u << 15) & in_signed(t->e2[i], 1u << 15);
    p->in16 = (uint8_t)in16;
    if (p->slow) { /* raw values may be anything: compute nothing from them */
        memset(p->n, 0, sizeof p->n);
        p->shift = 0;
        return;
    }
    p->shift = t->scale * f->step;
    p->n[0] = t->e1[1] * t->e2[2] - t->e1[2] * t->e2[1];
    p->n[1] = t->e1[2] * t->e2[0] - t->e1[0] * t->e2[2];
    p->n[2] = t->e1[0] * t->e2[1] - t->e1[1] * t->e2[0];
}

int isect_fast_tri_unpack(const struct isect_fast *f, const struct tm3_tri_rec *rec, uint32_t id,
                          struct isect_fast_tri *p)
{
    /* The fields of tm3_tri_unpack, straight into the prepared record. */
    uint64_t w0 = rec->w[0], w1 = rec->w[1], w2 = rec->w[2];
    if ((w0 >> 59) | (w1 >> 60)) return -1; /* reserved bits: not a triangle record */
    const uint64_t m28 = (1ull << 28) - 1;
    p->v0[0] = (int64_t)(w0 & m28);
    p->v0[1] = (int64_t)((w0 >> 28) & m28);
    p->v0[2] = (int64_t)(w1 & m28);
    p->e1[0] = tm3_s16(w1 >> 28);
    p->e1[1] = tm3_s16(w1 >> 44);
    p->e1[2] = tm3_s16(w2);
    p->e2[0] = tm3_s16(w2 >> 16);
    p->e2[1] = tm3_s16(w2 >> 32);
    p->e2[2] = tm3_s16(w2 >> 48);
    p->scale = (unsigned)(w0 >> 56) & 3u;
    p->quad = (uint8_t)((w0 >> 58) & 1u);
    p->id = id;
    if (!f->records_fit) { /* f's input widths may refuse a record field: range-check it */
        struct isect_tri t = {.scale = p->scale, .quad = p->quad, .id = id};
        memcpy(t.v0, p->v0, sizeof t.v0);
        memcpy(t.e1, p->e1, sizeof t.e1);
        memcpy(t.e2, p->e2, sizeof t.e2);
        isect_fast_tri_prepare(f, &t, p);
        return 0;
    }
    p->tri_mask = p->quad ? 0 : -1;
    p->slow = 0;
    p->in16 = 1; /* 16-bit record fields */
    p->shift = p->scale * f->step;
    p->n[0] = p->e1[1] * p->e2[2] - p->e1[2] * p->e2[1];
    p->n[1] = p->e1[2] * p->e2[0] - p->e1[0] * p->e2[2];
    p->n[2] = p->e1[0] * p->e2[1] - p->e1[1] * p->e2[0];
    return 0;
}

void isect_fast_ray_prepare(const struct isect_fast *f, const struct isect_ray *r, struct isect_fast_ray *p)
{
    uint64_t wm = (uint64_t)f->world_max, dl = (uint64_t)f->dir_lim;
    int ok = f->covered;
    for (int i = 0; i < 3; i++) {
        p->o[i] = r->o[i];
        p->d[i] = r->d[i];
        ok &= ((uint64_t)r->o[i] <= wm) & in_signed(r->d[i], dl);
    }
    p->id = r->id;
    p->slow = (uint8_t)!ok;
    p->in16 = (uint8_t)(in_signed(r->d[0], 1u << 15) & in_signed(r->d[1], 1u << 15) & in_signed(r->d[2], 1u << 15));
}

/* asr for a shift below 64, without asr's branches (compiles to one sar). */
static int64_t asr_lt64(int64_t x, unsigned s) { return x >= 0 ? x >> s : ~(~x >> s); }

/* The reference on the raw record and ray the prepared ones were made from. */
static __attribute__((noinline)) void fast_fallback(const struct isect_fast *f, const struct isect_fast_tri *t,
                                                    const struct isect_fast_ray *r, struct isect_result *out)
{
    struct isect_tri it = {.scale = t->scale, .quad = t->quad, .id = t->id};
    struct isect_ray ir = {.id = r->id};
    for (int i = 0; i < 3; i++) {
        it.v0[i] = t->v0[i];
        it.e1[i] = t->e1[i];
        it.e2[i] = t->e2[i];
        ir.o[i] = r->o[i];
        ir.d[i] = r->d[i];
    }
    isect_fixed_ref(&f->w, &it, &ir, out);
}

/* floor(num * 2^frac / den), below 2^31, from an estimate est in (Q - 1, Q) for
 * the exact quotient Q = num * 2^frac / den (or est = Q = 0): floor(est) is
 * floor(Q) or one less, and the remainder num * 2^frac - floor(est) * den, which
 * is in [0, 2 den) and so exact when taken modulo 2^64 (den < 2^61), says which. */
static uint32_t fast_quot(uint64_t num, uint64_t den, unsigned frac, double est)
{
    uint64_t q = (uint64_t)(int64_t)est;
    uint64_t r = (num << frac) - q * den;
    return (uint32_t)(q + (r >= den));
}

/* The four numerators of a fast-path test, sign-normalised and (u, v) shifted
 * (fast_hit_rule then decides the hit).  In the covered range every value is the exact
 * integer the reference registers hold (isect_fast_init), so the identities hold
 * exactly. */
struct fast_nums {
    int64_t det, tn, un, vn;
};

static inline __attribute__((always_inline)) struct fast_nums fast_numerators(const struct isect_fast_tri *t,
                                                                              const struct isect_fast_ray *r)
{
    const int64_t *d = r->d;
    int64_t T0 = r->o[0] - t->v0[0], T1 = r->o[1] - t->v0[1], T2 = r->o[2] - t->v0[2];
    int64_t C0 = d[1] * T2 - d[2] * T1, C1 = d[2] * T0 - d[0] * T2, C2 = d[0] * T1 - d[1] * T0; /* D x T */
    int64_t det = -(d[0] * t->n[0] + d[1] * t->n[1] + d[2] * t->n[2]); /* (D x e2) . e1 */
    int64_t tn = T0 * t->n[0] + T1 * t->n[1] + T2 * t->n[2];            /* (T x e1) . e2 */
    int64_t un = -(C0 * t->e2[0] + C1 * t->e2[1] + C2 * t->e2[2]);      /* (D x e2) . T */
    int64_t vn = C0 * t->e1[0] + C1 * t->e1[1] + C2 * t->e1[2];         /* (T x e1) . D */
    int64_t m = asr_lt64(det, 63); /* all ones when det < 0: negate all four */
    struct fast_nums x;
    x.det = (det ^ m) - m;
    x.tn = (tn ^ m) - m;
    x.un = asr_lt64((un ^ m) - m, t->shift);
    x.vn = asr_lt64((vn ^ m) - m, t->shift);
    return x;
}

/* The hit rule as one sign test: each term is >= 0 iff one of the rule's
 * comparisons holds (isect_step_hit), a quad's mask clears the u + v <= det one.
 * No term overflows: |u|, |v| <= 3 2^60 and det <= 3 2^58 (the bounds of
 * isect_fast_init with u, det at most 64, 62 bits). */
static inline int64_t fast_hit_rule(const struct isect_fast_tri *t, const struct fast_nums *x)
{
    return (x->det - 1) | x->un | x->vn | (x->det - x->un) | (x->det - x->vn) | ((x->det - x->un - x->vn) & t->tri_mask) |
           (x->tn - 1);
}

/* Whether a hit's t quotient does not fit: the t divider saturates (isect_div_init). */
static inline int fast_t_saturates(const struct isect_fast *f, const struct fast_nums *x)
{
    return ((uint64_t)x->tn >> f->t_sat) >= (uint64_t)x->det;
}

/* The three quotients of a hit, aligned to the record formats (as isect_result t, u, v).
 * One reciprocal for all three, scaled by c = 2^frac (1 - 2^-48): the estimate
 * carries at most five roundings (den, 1/den, the scaling, num, the product;
 * relative error < 2^-50.6) of Q (1 - 2^-48), so it lies in (Q - 1, Q) for any
 * Q < 2^31, as fast_quot needs.  u and v never saturate: that needs u >> 1 >= det
 * (isect_widths_check pins uv_frac_bits to quot_bits - 1), and a hit has u, v <= det. */
static inline __attribute__((always_inline)) void fast_quotients(const struct isect_fast *f,
                                                                 const struct fast_nums *x, int sat,
                                                                 uint32_t *t, uint32_t *u, uint32_t *v)
{
    uint64_t ud = (uint64_t)x->det;
    double inv = 1.0 / (double)x->det;
    uint32_t qt = sat ? f->sat_quot : fast_quot((uint64_t)x->tn, ud, f->t_frac, (double)x->tn * (inv * f->t_mul));
    double iuv = inv * f->uv_mul;
    *t = qt << f->align;
    *u = fast_quot((uint64_t)x->un, ud, f->uv_frac, (double)x->un * iuv) << f->align;
    *v = fast_quot((uint64_t)x->vn, ud, f->uv_frac, (double)x->vn * iuv) << f->align;
}

/* One test (isect_fast_test), inlined into the one- and three-ray entry points. */
static inline __attribute__((always_inline)) void fast_test_one(const struct isect_fast *f,
                                                                const struct isect_fast_tri *t,
                                                                const struct isect_fast_ray *r,
                                                                struct isect_result *out)
{
    if (__builtin_expect(t->slow | r->slow, 0)) {
        fast_fallback(f, t, r, out);
        return;
    }
    struct fast_nums x = fast_numerators(t, r);
    memset(out, 0, sizeof *out);
    out->tri_id = t->id;
    out->ray_id = r->id;
    out->det_zero = x.det == 0;
    out->det = x.det;
    out->un = x.un;
    out->vn = x.vn;
    out->tn = x.tn;
    if (fast_hit_rule(t, &x) < 0) return;
    out->hit = 1;
    int sat = fast_t_saturates(f, &x);
    if (sat) out->ovf = ISECT_OV(ISECT_R_QUOT);
    fast_quotients(f, &x, sat, &out->t, &out->u, &out->v);
}

void isect_fast_test(const struct isect_fast *f, const struct isect_fast_tri *t, const struct isect_fast_ray *r,
                     struct isect_result *out)
{
    fast_test_one(f, t, r, out);
}

/* The record stays in registers and the three tests' chains overlap. */
void isect_fast_test3(const struct isect_fast *f, const struct isect_fast_tri *t,
                      const struct isect_fast_ray r[ISECT_RAYS_PER_TRI], struct isect_result out[ISECT_RAYS_PER_TRI])
{
    _Static_assert(ISECT_RAYS_PER_TRI == 3, "three inlined tests");
    fast_test_one(f, t, &r[0], &out[0]);
    fast_test_one(f, t, &r[1], &out[1]);
    fast_test_one(f, t, &r[2], &out[2]);
}

/* A slow record or ray in the nearest form: the reference's result, kept and counted. */
static __attribute__((noinline)) void fast_nearest_fallback(const struct isect_fast *f, const struct isect_fast_tri *t,
                                                            const struct isect_fast_ray *r, struct isect_nearest *n,
                                                            struct isect_stats *st)
{
    struct isect_result res;
    fast_fallback(f, t, r, &res);
    isect_nearest_update(n, &res);
    isect_stats_add(st, &res);
}

/* Count a fast-path test in *st as isect_stats_add counts its result: 1 and
 * *sat (its t saturates: the only flag a fast-path test can raise) on a hit. */
static inline __attribute__((always_inline)) int fast_count(const struct isect_fast *f, const struct isect_fast_tri *t,
                                                            const struct fast_nums *x, struct isect_stats *st, int *sat)
{
    st->tests++;
    st->det_zero += x->det == 0;
    if (fast_hit_rule(t, x) < 0) return 0;
    st->hits++;
    *sat = fast_t_saturates(f, x);
    if (*sat) {
        st->overflowed++;
        st->overflow[ISECT_R_QUOT]++;
    }
    return 1;
}

/* One test in the nearest form (isect_fast_nearest3): what isect_nearest_update and
 * isect_stats_add would make of fast_test_one's result. */
static inline __attribute__((always_inline)) void fast_nearest_one(const struct isect_fast *f,
                                                                   const struct isect_fast_tri *t,
                                                                   const struct isect_fast_ray *r,
                                                                   struct isect_nearest *n, struct isect_stats *st)
{
    if (__builtin_expect(t->slow | r->slow, 0)) {
        fast_nearest_fallback(f, t, r, n, st);
        return;
    }
    struct fast_nums x = fast_numerators(t, r);
    int sat;
    if (!fast_count(f, t, &x, st, &sat)) return;
    if (n->valid) {
        /* Replaced only by a strictly smaller t (isect_nearest_update).  With c the
         * kept quotient and X the dividend tn 2^frac, floor(X / det) < c iff
         * X < c det (det > 0), exact in 128 bits (X < 2^79, c det < 2^93), so a
         * farther hit needs no division.  A saturated t (X >= det 2^quot_bits > c det)
         * is never nearer, as its all-ones quotient is not. */
        unsigned __int128 X = (unsigned __int128)(uint64_t)x.tn << f->t_frac;
        uint64_t c = ((uint64_t)n->t + (1u << f->align) - 1) >> f->align; /* qt << align < n->t iff qt < c */
        unsigned __int128 cd = (unsigned __int128)c * (uint64_t)x.det;
        if (X >= cd) return;
    }
    n->valid = 1;
    n->tri_id = t->id;
    fast_quotients(f, &x, sat, &n->t, &n->u, &n->v);
}

void isect_fast_nearest(const struct isect_fast *f, const struct isect_fast_tri *t, const struct isect_fast_ray *r,
                        struct isect_nearest *n, struct isect_stats *st)
{
    fast_nearest_one(f, t, r, n, st);
}

void isect_fast_nearest3(const struct isect_fast *f, const struct isect_fast_tri *t,
                         const struct isect_fast_ray r[ISECT_RAYS_PER_TRI], struct isect_nearest near[ISECT_RAYS_PER_TRI],
                         struct isect_stats *st)
{
    fast_nearest_one(f, t, &r[0], &near[0], st);
    fast_nearest_one(f, t, &r[1], &near[1], st);
    fast_nearest_one(f, t, &r[2], &near[2], st);
}

/* The entry rule of isect_quad_entered on 16-bit inputs: D . (e1 x e2) < 0. */
static int fast_box_entered(const struct isect_fast_tri *q, const struct isect_fast_ray *r)
{
    int64_t n0 = q->e1[1] * q->e2[2] - q->e1[2] * q->e2[1], n1 = q->e1[2] * q->e2[0] - q->e1[0] * q->e2[2],
            n2 = q->e1[0] * q->e2[1] - q->e1[1] * q->e2[0];
    return r->d[0] * n0 + r->d[1] * n1 + r->d[2] * n2 < 0; /* |.| < 3 * 2^46 */
}

/* A slow quad or ray in the box form: the reference's result, counted and kept. */
static __attribute__((noinline)) void fast_box_fallback(const struct isect_fast *f, const struct isect_fast_tri *q,
                                                        const struct isect_fast_ray *r, unsigned *hits,
                                                        uint32_t *tmin, struct isect_stats *st)
{
    struct isect_result res;
    fast_fallback(f, q, r, &res);
    isect_stats_add(st, &res);
    if (!res.hit) return;
    (*hits)++;
    if (fast_box_entered(q, r) && res.t < *tmin) *tmin = res.t;
}

/* One test in the box form (isect_fast_box3). */
static inline __attribute__((always_inline)) void fast_box_one(const struct isect_fast *f,
                                                               const struct isect_fast_tri *q,
                                                               const struct isect_fast_ray *r, unsigned *hits,
                                                               uint32_t *tmin, struct isect_stats *st)
{
    if (__builtin_expect(q->slow | r->slow, 0)) {
        fast_box_fallback(f, q, r, hits, tmin, st);
        return;
    }
    struct fast_nums x = fast_numerators(q, r);
    int sat;
    if (!fast_count(f, q, &x, st, &sat)) return;
    (*hits)++;
    /* entered: the ray runs against the outward normal, det > 0 before the sign
     * stage (-D . N > 0, N = e1 x e2 of the fast record) */
    if (r->d[0] * q->n[0] + r->d[1] * q->n[1] + r->d[2] * q->n[2] >= 0) return;
    if (sat) { /* the quotient is all ones, not floor(X / det) */
        uint32_t ts = f->sat_quot << f->align;
        if (ts < *tmin) *tmin = ts;
        return;
    }
    /* t = qt 2^align < tmin iff qt < c = ceil(tmin / 2^align) iff X < c det, with
     * X = tn 2^frac (isect_fast_nearest3; c det < 2^33 2^62 here) */
    uint64_t c = ((uint64_t)*tmin + (1u << f->align) - 1) >> f->align;
    if (((unsigned __int128)(uint64_t)x.tn << f->t_frac) >= (unsigned __int128)c * (uint64_t)x.det) return;
    uint32_t t, u, v;
    fast_quotients(f, &x, 0, &t, &u, &v);
    *tmin = t;
}

int isect_fast_box3(const struct isect_fast *f, const struct isect_fast_tri *q,
                    const struct isect_fast_ray r[ISECT_RAYS_PER_TRI], unsigned hits[ISECT_RAYS_PER_TRI],
                    uint32_t tmin[ISECT_RAYS_PER_TRI], struct isect_stats *st)
{
    if (!(q->quad & q->in16 & r[0].in16 & r[1].in16 & r[2].in16)) return -1;
    fast_box_one(f, q, &r[0], &hits[0], &tmin[0], st);
    fast_box_one(f, q, &r[1], &hits[1], &tmin[1], st);
    fast_box_one(f, q, &r[2], &hits[2], &tmin[2], st);
    return 0;
}

void isect_stats_add(struct isect_stats *s, const struct isect_result *r)
{
    s->tests++;
    s->hits += r->hit;
    s->det_zero += r->det_zero;
    if (r->ovf) {
        s->overflowed++;
        for (int i = 0; i < ISECT_R_COUNT; i++)
            if (r->ovf & ISECT_OV(i)) s->overflow[i]++;
    }
}

/* ---- nearest comparison unit -------------------------------------------------------- */

void isect_nearest_reset(struct isect_nearest *n) { memset(n, 0, sizeof *n); }

int isect_nearest_update(struct isect_nearest *n, const struct isect_result *r)
{
    if (!r->hit) return 0;
    if (n->valid && r->t >= n->t) return 0; /* ties keep the earlier triangle */
    n->valid = 1;
    n->tri_id = r->tri_id;
    n->t = r->t;
    n->u = r->u;
    n->v = r->v;
    return 1;
}

void isect_nearest_to_hit(const struct isect_nearest *n, struct tm3_hit *h)
{
    memset(h, 0, sizeof *h);
    if (!n->valid) return;
    h->hit = 1;
    h->tri_id = n->tri_id;
    h->t = n->t;
    h->u = n->u;
    h->v = n->v;
}

/* ---- cycle-stepped pipeline ----------------------------------------------------------- */

void isect_pipe_init(struct isect_pipe *p, const struct isect_widths *w)
{
    assert(w->quot_bits <= ISECT_DIV_CYCLES); /* the slot arrays hold ISECT_LATENCY tests */
    memset(p, 0, sizeof *p);
    p->w = *w;
}

void isect_pipe_clock(struct isect_pipe *p, const struct isect_tri *tri, const struct isect_ray *ray,
                      struct isect_pipe_out *out)
{
    /* Every test in flight advances one stage; age a (cycles since entry) means
     * stage a+1 runs this cycle.  Slots are indexed by entry cycle mod the latency
     * (38), so a test never moves in memory - only its age changes. */
    memset(out, 0, sizeof *out);
    uint64_t c = p->cycle;
    unsigned lat = isect_latency(&p->w);
    for (unsigned s = 0; s < lat; s++) {
        if (!p->busy[s]) continue;
        uint64_t age = c - p->enter[s];
        struct isect_reg *r = &p->slot[s];
        assert(age >= 1 && age < lat);
        if (age < ISECT_HIT_CYCLES) {
            isect_hit_stages[age - 1](&p->w, r, r);
            if (age == ISECT_HIT_CYCLES - 1) {
                out->decided = 1;
                out->decided_hit = r->hit;
                out->decided_tri = r->tri_id;
                out->decided_ray = r->ray_id;
            }
        } else {
            isect_step_div(&p->w, r, r);
        }
        if (age == lat - 1) {
            out->done = 1;
            isect_result_from_reg(&p->w, r, &out->result);
            p->busy[s] = 0;
        }
    }
    if (tri && ray) {
        unsigned s = (unsigned)(c % lat);
        assert(!p->busy[s]);
        isect_step_edges(&p->w, tri, ray, &p->slot[s]);
        p->enter[s] = c;
        p->busy[s] = 1;
    }
    p->cycle++;
}

int isect_group_run(const struct isect_widths *w, const uint8_t *sram, size_t sram_len,
                    uint32_t first, uint32_t n, const struct isect_ray rays[ISECT_RAYS_PER_TRI],
                    struct isect_nearest nearest[ISECT_RAYS_PER_TRI], struct isect_stats *st,
                    uint64_t *cycles)
{
    for (int i = 0; i < ISECT_RAYS_PER_TRI; i++) isect_nearest_reset(&nearest[i]);
    *cycles = 0;
    if (n == 0) return 0;
    if (sram_len < TM3_SCENE_TRI_BASE ||
        (uint64_t)first + n > (sram_len - TM3_SCENE_TRI_BASE) / TM3_TRI_BYTES)
        return -1;

    struct isect_pipe *p = malloc(sizeof *p);
    if (!p) return -1;
    isect_pipe_init(p, w);
    struct tm3_tri_rec rd;       /* memory controller's read buffer */
    struct isect_tri cur = {0};  /* triangle register the datapath tests */
    struct isect_tri next = {0}; /* record completed by the last read */
    uint64_t total = isect_group_cycles(w, n);
    uint64_t issue_end = (uint64_t)ISECT_TRI_READ_CYCLES * (n + 1);
    int rc = 0;
    for (uint64_t c = 0; c < total; c++) {
        /* Memory controller: one word per cycle, record c/3. */
        uint64_t rec = c / ISECT_TRI_READ_CYCLES;
        unsigned word = (unsigned)(c % ISECT_TRI_READ_CYCLES);
        if (c % ISECT_TRI_READ_CYCLES == 0 && c > 0) cur = next; /* latch the finished read */
        if (rec < n) {
            uint64_t addr = tm3_tri_addr((uint32_t)(first + rec)) + (uint64_t)word * TM3_SRAM_WORD_BYTES;
            tm3_words_load(sram + addr, &rd.w[word], 1);
            if (word == ISECT_TRI_READ_CYCLES - 1) {
                struct tm3_tri t;
                if (tm3_tri_unpack(&rd, &t) != 0) { rc = -1; break; }
                isect_tri_from_scene(&t, (uint32_t)(first + rec), &next);
            }
        }
        /* Datapath: from cycle 3, the current triangle against ray (c mod 3). */
        int issue = c >= ISECT_TRI_READ_CYCLES && c < issue_end;
        struct isect_pipe_out out;
        isect_pipe_clock(p, issue ? &cur : NULL, issue ? &rays[c % ISECT_RAYS_PER_TRI] : NULL, &out);
        /* Nearest units: the result's ray slot follows from when it entered. */
        if (out.done) {
            uint64_t entered = c - (isect_latency(w) - 1);
            isect_nearest_update(&nearest[entered % ISECT_RAYS_PER_TRI], &out.result);
            if (st) isect_stats_add(st, &out.result);
        }
    }
    free(p);
    if (rc == 0) *cycles = total;
    return rc;
}

/* ---- double-precision reference ----------------------------------------------------- */

void isect_tri_dequantise(const struct isect_widths *w, const struct isect_tri *t, double v[3][3])
{
    double s = (double)(1ull << (t->scale * w->scale_log2_step));
    for (int i = 0; i < 3; i++) {
        v[0][i] = (double)t->v0[i];
        v[1][i] = (double)t->v0[i] + (double)t->e1[i] * s;
        v[2][i] = (double)t->v0[i] + (double)t->e2[i] * s;
    }
}

static void cross_d(const double a[3], const double b[3], double r[3])
{
    r[0] = a[1] * b[2] - a[2] * b[1];
    r[1] = a[2] * b[0] - a[0] * b[2];
    r[2] = a[0] * b[1] - a[1] * b[0];
}

static double dot_d(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

void isect_ref_double(const double v[3][3], const double o[3], const double d[3], struct isect_hit_f64 *out)
{
    double e1[3], e2[3], tv[3], p[3], q[3];
    for (int i = 0; i < 3; i++) {
        e1[i] = v[1][i] - v[0][i];
        e2[i] = v[2][i] - v[0][i];
        tv[i] = o[i] - v[0][i];
    }
    cross_d(d, e2, p);
    cross_d(tv, e1, q);
    double det = dot_d(p, e1), un = dot_d(p, tv), vn = dot_d(q, d), tn = dot_d(q, e2);
    if (det < 0) { det = -det; un = -un; vn = -vn; tn = -tn; }
    memset(out, 0, sizeof *out);
    if (!(det > 0) || un < 0 || vn < 0 || un + vn > det || !(tn > 0)) return;
    out->hit = 1;
    out->t = tn / det;
    out->u = un / det;
    out->v = vn / det;
}
