/*
 * isect_wt.c - the watertight fixed-point ray-triangle test (isect_wt.h, issue
 * 14): Woop, Benthin and Wald's method on the paper's record and formats.
 *
 *   V1, V2 = V0 + (e1, e2) << 4k;  T = O - V0                     stage 1
 *   A_i = V_i - O, permuted (kz = largest |D|);  N = e1 x e2       stages 2, 3
 *   x_i = round((A_ix Dz - Dx A_iz) / 2^s), y_i likewise          stages 3, 4
 *   E_i = x_j y_k - y_j x_k  (j, k = i+1, i+2)                    stages 5, 6
 *   det = E_0 + E_1 + E_2;  T.N, -D.N                             stages 4..7
 *   det < 0: negate det and E;  -D.N < 0: negate it and T.N      stage 8
 *   hit iff det > 0, every E_i >= 0, -D.N > 0, T.N > 0            stage 9
 *   t = T.N / -D.N (Q15.16), u = E_1 / det, v = E_2 / det (Q1.30) divider
 *
 * The shear is Woop's with the division by Dz left out (homogeneous: every
 * sheared coordinate is Dz times pbrt's), then each vertex's coordinates are
 * rounded by s = bit length of |Dz|, the same for every triangle using that
 * vertex; the edge functions are exact integers of the rounded points, so a
 * shared edge gets exactly opposite values in its two triangles.  The reference
 * range-checks every register (widths in isect_wt.h; a misfit wraps and raises
 * an ISECT_OV bit); the fast path computes the same integers in plain int64 when
 * the inputs are in range, where the bounds in isect_wt.h hold.  No global
 * mutable state.
 */
#include "isect_wt.h"

#include <stdio.h>
#include <string.h>

__extension__ typedef __int128 wt_i128;

const char *isect_method_name(uint32_t method)
{
    return method == TM3_METHOD_PAPER ? "paper" : method == TM3_METHOD_WATERTIGHT ? "watertight" : NULL;
}

int isect_method_parse(const char *text, uint32_t *method)
{
    for (uint32_t m = TM3_METHOD_PAPER; m <= TM3_METHOD_WATERTIGHT; m++)
        if (text && !strcmp(text, isect_method_name(m))) {
            *method = m;
            return 0;
        }
    return -1;
}

unsigned isect_method_hit_cycles(uint32_t method)
{
    return method == TM3_METHOD_WATERTIGHT ? ISECT_WT_HIT_CYCLES : ISECT_HIT_CYCLES;
}

unsigned isect_method_latency(uint32_t method, const struct isect_widths *w)
{
    return isect_method_hit_cycles(method) + w->quot_bits;
}

int isect_wt_widths_check(const struct isect_widths *w, char *err, size_t errlen)
{
    struct isect_widths d = isect_widths_default();
    struct { const char *name; unsigned v, want; } f[] = {
        {"world_bits", w->world_bits, d.world_bits},   {"offset_bits", w->offset_bits, d.offset_bits},
        {"dir_bits", w->dir_bits, d.dir_bits},         {"scale_log2_step", w->scale_log2_step, d.scale_log2_step},
        {"acc_bits", w->acc_bits, d.acc_bits},
    };
    for (size_t i = 0; i < sizeof f / sizeof f[0]; i++)
        if (f[i].v != f[i].want) {
            snprintf(err, errlen, "the watertight method is built for the paper's formats: %s = %u, not %u",
                     f[i].name, f[i].v, f[i].want);
            return -1;
        }
    return isect_widths_check(w, err, errlen);
}

/* ---- the checked reference ------------------------------------------------------ */

/* Latch the exact value x into a b-bit signed register; a misfit wraps (two's
 * complement, as the register would hold it) and raises reg's flag. */
static int64_t latch(wt_i128 x, unsigned b, enum isect_reg_id reg, uint32_t *ovf)
{
    wt_i128 lim = (wt_i128)1 << (b - 1);
    if (x >= -lim && x < lim) return (int64_t)x;
    *ovf |= ISECT_OV(reg);
    unsigned __int128 m = ((unsigned __int128)1 << b) - 1, u = (unsigned __int128)x & m;
    return (int64_t)(u >> (b - 1) ? (wt_i128)u - (wt_i128)m - 1 : (wt_i128)u);
}

/* An unsigned b-bit input: a misfit keeps its low b bits and flags the input. */
static int64_t input_u(int64_t x, unsigned b, uint32_t *ovf)
{
    uint64_t m = (1ull << b) - 1;
    if (x >= 0 && (uint64_t)x <= m) return x;
    *ovf |= ISECT_OV(ISECT_R_INPUT);
    return (int64_t)((uint64_t)x & m);
}

/* floor((x + 2^(s-1)) / 2^s): x rounded to a multiple of 2^s, half up; the
 * division floors for negative x too. */
static wt_i128 round_shift(wt_i128 x, unsigned s)
{
    if (s == 0) return x;
    wt_i128 y = x + ((wt_i128)1 << (s - 1)), q = y / ((wt_i128)1 << s);
    return (y < 0 && q * ((wt_i128)1 << s) != y) ? q - 1 : q;
}

/* The permutation: kz the first component of largest |d|, then kx, ky cyclic. */
static void permute(const int64_t d[3], unsigned *kx, unsigned *ky, unsigned *kz)
{
    unsigned z = 0;
    for (unsigned i = 1; i < 3; i++)
        if ((d[i] < 0 ? -d[i] : d[i]) > (d[z] < 0 ? -d[z] : d[z])) z = i;
    *kz = z;
    *kx = (z + 1) % 3;
    *ky = (z + 2) % 3;
}

/* Bit length of |x| (0 for 0): the rounding shift. */
static unsigned bitlen(int64_t x)
{
    uint64_t a = x < 0 ? (uint64_t)0 - (uint64_t)x : (uint64_t)x;
    return a ? 64u - (unsigned)__builtin_clzll(a) : 0u;
}

/* Arm and run the three dividers of a hit; the quotients into out. */
static void divide(const struct isect_widths *w, uint64_t tn, uint64_t dmt, uint64_t e1, uint64_t e2, uint64_t det,
                   struct isect_result *out)
{
    struct isect_div dv[3];
    isect_div_init(w, &dv[0], tn, dmt, w->t_frac_bits);
    isect_div_init(w, &dv[1], e1, det, w->uv_frac_bits);
    isect_div_init(w, &dv[2], e2, det, w->uv_frac_bits);
    unsigned align = ISECT_DIV_CYCLES - w->quot_bits;
    uint32_t q[3];
    for (int i = 0; i < 3; i++) {
        if (dv[i].saturated) out->ovf |= ISECT_OV(ISECT_R_QUOT);
        isect_div_finish(w, &dv[i]);
        q[i] = dv[i].quot << align;
    }
    out->t = q[0];
    out->u = q[1];
    out->v = q[2];
}

void isect_wt_ref(const struct isect_widths *w, const struct isect_tri *tri, const struct isect_ray *ray,
                  struct isect_result *out)
{
    if (tri->quad) {
        isect_fixed_ref(w, tri, ray, out);
        return;
    }
    memset(out, 0, sizeof *out);
    out->tri_id = tri->id;
    out->ray_id = ray->id;
    uint32_t ovf = 0;
    unsigned scale = tri->scale;
    if (scale >= TM3_NUM_SCALES) {
        ovf |= ISECT_OV(ISECT_R_INPUT);
        scale &= TM3_NUM_SCALES - 1;
    }
    /* inputs */
    int64_t v0[3], e1[3], e2[3], o[3], d[3];
    for (int i = 0; i < 3; i++) {
        v0[i] = input_u(tri->v0[i], w->world_bits, &ovf);
        o[i] = input_u(ray->o[i], w->world_bits, &ovf);
        e1[i] = latch(tri->e1[i], w->offset_bits, ISECT_R_INPUT, &ovf);
        e2[i] = latch(tri->e2[i], w->offset_bits, ISECT_R_INPUT, &ovf);
        d[i] = latch(ray->d[i], w->dir_bits, ISECT_R_INPUT, &ovf);
    }
    /* stage 1: the vertices, T, the permutation */
    unsigned sh = scale * w->scale_log2_step, kx, ky, kz;
    int64_t v[3][3], tv[3];
    for (int i = 0; i < 3; i++) {
        v[0][i] = v0[i];
        v[1][i] = latch((wt_i128)v0[i] + (wt_i128)e1[i] * ((wt_i128)1 << sh), ISECT_WT_VERT_BITS, ISECT_R_TVEC, &ovf);
        v[2][i] = latch((wt_i128)v0[i] + (wt_i128)e2[i] * ((wt_i128)1 << sh), ISECT_WT_VERT_BITS, ISECT_R_TVEC, &ovf);
        tv[i] = latch((wt_i128)o[i] - v0[i], ISECT_WT_TVEC_BITS, ISECT_R_TVEC, &ovf);
    }
    permute(d, &kx, &ky, &kz);
    unsigned s = bitlen(d[kz]);
    /* stage 2: relative to the origin; N's products */
    int64_t a[3][3], np[3][2];
    for (int j = 0; j < 3; j++)
        for (int i = 0; i < 3; i++) a[j][i] = latch((wt_i128)v[j][i] - o[i], ISECT_WT_REL_BITS, ISECT_R_TVEC, &ovf);
    for (int i = 0; i < 3; i++) {
        int j = (i + 1) % 3, k = (i + 2) % 3;
        np[i][0] = latch((wt_i128)e1[j] * e2[k], ISECT_WT_NPROD_BITS, ISECT_R_PROD, &ovf);
        np[i][1] = latch((wt_i128)e1[k] * e2[j], ISECT_WT_NPROD_BITS, ISECT_R_PROD, &ovf);
    }
    /* stage 3: the shear products; N */
    int64_t sp[3][4], n[3];
    for (int j = 0; j < 3; j++) {
        sp[j][0] = latch((wt_i128)a[j][kx] * d[kz], ISECT_WT_SPROD_BITS, ISECT_R_PROD, &ovf);
        sp[j][1] = latch((wt_i128)d[kx] * a[j][kz], ISECT_WT_SPROD_BITS, ISECT_R_PROD, &ovf);
        sp[j][2] = latch((wt_i128)a[j][ky] * d[kz], ISECT_WT_SPROD_BITS, ISECT_R_PROD, &ovf);
        sp[j][3] = latch((wt_i128)d[ky] * a[j][kz], ISECT_WT_SPROD_BITS, ISECT_R_PROD, &ovf);
    }
    for (int i = 0; i < 3; i++) n[i] = latch((wt_i128)np[i][0] - np[i][1], ISECT_WT_N_BITS, ISECT_R_Q, &ovf);
    /* stage 4: sheared and rounded coordinates; T.N and D.N products */
    int64_t x[3], y[3], tnp[3], dnp[3];
    for (int j = 0; j < 3; j++) {
        int64_t sx = latch((wt_i128)sp[j][0] - sp[j][1], ISECT_WT_SHEAR_BITS, ISECT_R_P, &ovf);
        int64_t sy = latch((wt_i128)sp[j][2] - sp[j][3], ISECT_WT_SHEAR_BITS, ISECT_R_P, &ovf);
        x[j] = latch(round_shift(sx, s), ISECT_WT_COORD_BITS, ISECT_R_P, &ovf);
        y[j] = latch(round_shift(sy, s), ISECT_WT_COORD_BITS, ISECT_R_P, &ovf);
    }
    for (int i = 0; i < 3; i++) {
        tnp[i] = latch((wt_i128)tv[i] * n[i], ISECT_WT_TNPROD_BITS, ISECT_R_PROD, &ovf);
        dnp[i] = latch((wt_i128)d[i] * n[i], ISECT_WT_DNPROD_BITS, ISECT_R_PROD, &ovf);
    }
    /* stage 5: edge products; T.N and D.N */
    int64_t ep[3][2];
    for (int i = 0; i < 3; i++) {
        int j = (i + 1) % 3, k = (i + 2) % 3;
        ep[i][0] = latch((wt_i128)x[j] * y[k], ISECT_WT_EPROD_BITS, ISECT_R_PROD, &ovf);
        ep[i][1] = latch((wt_i128)y[j] * x[k], ISECT_WT_EPROD_BITS, ISECT_R_PROD, &ovf);
    }
    int64_t tn = latch((wt_i128)tnp[0] + tnp[1] + tnp[2], ISECT_WT_TN_BITS, ISECT_R_T, &ovf);
    int64_t dn = latch((wt_i128)dnp[0] + dnp[1] + dnp[2], ISECT_WT_DN_BITS, ISECT_R_DET, &ovf);
    /* stage 6: the edge functions */
    static const enum isect_reg_id edge_reg[3] = {ISECT_R_DET, ISECT_R_U, ISECT_R_V};
    int64_t e[3];
    for (int i = 0; i < 3; i++) e[i] = latch((wt_i128)ep[i][0] - ep[i][1], ISECT_WT_EDGE_BITS, edge_reg[i], &ovf);
    /* stage 7: their sum; the distance's denominator -D.N */
    int64_t det = latch((wt_i128)e[0] + e[1] + e[2], ISECT_WT_DET_BITS, ISECT_R_DET, &ovf);
    int64_t dmt = latch(-(wt_i128)dn, ISECT_WT_DN_BITS, ISECT_R_NEG, &ovf);
    /* stage 8: signs */
    if (det < 0) {
        det = latch(-(wt_i128)det, ISECT_WT_DET_BITS, ISECT_R_NEG, &ovf);
        for (int i = 0; i < 3; i++) e[i] = latch(-(wt_i128)e[i], ISECT_WT_EDGE_BITS, ISECT_R_NEG, &ovf);
    }
    if (dmt < 0) {
        dmt = latch(-(wt_i128)dmt, ISECT_WT_DN_BITS, ISECT_R_NEG, &ovf);
        tn = latch(-(wt_i128)tn, ISECT_WT_TN_BITS, ISECT_R_NEG, &ovf);
    }
    /* stage 9: the hit decision; the divider */
    out->det_zero = det == 0 || dmt == 0;
    out->hit = det > 0 && e[0] >= 0 && e[1] >= 0 && e[2] >= 0 && dmt > 0 && tn > 0;
    out->det = det;
    out->un = e[1];
    out->vn = e[2];
    out->tn = tn;
    out->ovf = ovf;
    if (out->hit) divide(w, (uint64_t)tn, (uint64_t)dmt, (uint64_t)e[1], (uint64_t)e[2], (uint64_t)det, out);
}

/* ---- the fast path -------------------------------------------------------------------- */

void isect_wt_init(struct isect_wt *f, const struct isect_widths *w)
{
    char err[8];
    memset(f, 0, sizeof *f);
    f->w = *w;
    f->covered = isect_wt_widths_check(w, err, sizeof err) == 0;
}

/* -lim <= x < lim in one unsigned compare. */
static int within(int64_t x, uint64_t lim) { return (uint64_t)x + lim < 2 * lim; }

void isect_wt_tri_prepare(const struct isect_wt *f, const struct isect_tri *t, struct isect_wt_tri *p)
{
    memset(p, 0, sizeof *p);
    p->raw = *t;
    uint64_t wm = TM3_WORLD_MAX, ol = 1ull << (TM3_OFFSET_BITS - 1);
    int ok = f->covered && !t->quad && t->scale < TM3_NUM_SCALES;
    for (int i = 0; i < 3; i++) ok &= ((uint64_t)t->v0[i] <= wm) & within(t->e1[i], ol) & within(t->e2[i], ol);
    p->slow = (uint8_t)!ok;
    if (p->slow) return; /* raw values may be anything: compute nothing from them */
    unsigned sh = t->scale * TM3_SCALE_LOG2_STEP;
    for (int i = 0; i < 3; i++) {
        p->v[0][i] = t->v0[i];
        p->v[1][i] = t->v0[i] + t->e1[i] * ((int64_t)1 << sh);
        p->v[2][i] = t->v0[i] + t->e2[i] * ((int64_t)1 << sh);
    }
    p->n[0] = t->e1[1] * t->e2[2] - t->e1[2] * t->e2[1];
    p->n[1] = t->e1[2] * t->e2[0] - t->e1[0] * t->e2[2];
    p->n[2] = t->e1[0] * t->e2[1] - t->e1[1] * t->e2[0];
}

void isect_wt_ray_prepare(const struct isect_wt *f, const struct isect_ray *r, struct isect_wt_ray *p)
{
    memset(p, 0, sizeof *p);
    p->raw = *r;
    uint64_t wm = TM3_WORLD_MAX, dl = 1ull << (TM3_DIR_BITS - 1);
    int ok = f->covered;
    for (int i = 0; i < 3; i++) ok &= ((uint64_t)r->o[i] <= wm) & within(r->d[i], dl);
    p->slow = (uint8_t)!ok;
    if (p->slow) return;
    permute(r->d, &p->kx, &p->ky, &p->kz);
    p->s = bitlen(r->d[p->kz]);
}

/* x rounded by 2^s half up, for |x| < 2^62 (one add, one arithmetic shift). */
static int64_t round_fast(int64_t x, unsigned s)
{
    if (s == 0) return x;
    int64_t y = x + ((int64_t)1 << (s - 1));
    return y >= 0 ? y >> s : ~(~y >> s);
}

void isect_wt_test(const struct isect_wt *f, const struct isect_wt_tri *t, const struct isect_wt_ray *r,
                   struct isect_result *out)
{
    if (t->slow | r->slow) {
        isect_wt_ref(&f->w, &t->raw, &r->raw, out);
        return;
    }
    const int64_t *o = r->raw.o, *d = r->raw.d;
    int64_t dz = d[r->kz], dx = d[r->kx], dy = d[r->ky], x[3], y[3];
    for (int j = 0; j < 3; j++) {
        int64_t az = t->v[j][r->kz] - o[r->kz];
        x[j] = round_fast((t->v[j][r->kx] - o[r->kx]) * dz - dx * az, r->s);
        y[j] = round_fast((t->v[j][r->ky] - o[r->ky]) * dz - dy * az, r->s);
    }
    int64_t e0 = x[1] * y[2] - y[1] * x[2], e1 = x[2] * y[0] - y[2] * x[0], e2 = x[0] * y[1] - y[0] * x[1];
    int64_t det = e0 + e1 + e2;
    int64_t tn = 0, dmt = 0;
    for (int i = 0; i < 3; i++) {
        tn += (o[i] - t->v[0][i]) * t->n[i];
        dmt -= d[i] * t->n[i];
    }
    if (det < 0) det = -det, e0 = -e0, e1 = -e1, e2 = -e2;
    if (dmt < 0) dmt = -dmt, tn = -tn;
    memset(out, 0, sizeof *out);
    out->tri_id = t->raw.id;
    out->ray_id = r->raw.id;
    out->det_zero = det == 0 || dmt == 0;
    out->hit = det > 0 && e0 >= 0 && e1 >= 0 && e2 >= 0 && dmt > 0 && tn > 0;
    out->det = det;
    out->un = e1;
    out->vn = e2;
    out->tn = tn;
    if (out->hit) divide(&f->w, (uint64_t)tn, (uint64_t)dmt, (uint64_t)e1, (uint64_t)e2, (uint64_t)det, out);
}
