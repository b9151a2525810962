/*
 * test_isect.c - tests of the FPGA 0 datapath arithmetic (protocol/model/isect.c),
 * the SRAM formats (protocol/tm3_scene.h), the mesh loader and the scene
 * compiler (hostdrv/).  Random tests use fixed-seed splitmix64 streams.
 * Three independent evaluations are compared: the cycle-stepped pipeline
 * (isect_pipe), the one-call reference (isect_fixed_ref), and an exact oracle
 * written here in 128-bit integers with the true (scaled) edges, which shares no
 * code with isect.c.  The fast path (isect_fast_*) must equal the reference in
 * every field.  The double-precision reference gives the disagreement rate.
 */
#include "cli.h"
#include "tm3test.h"

#include <fcntl.h>
#include <math.h>
#include <unistd.h>

#include "isect.h"
#include "mesh_load.h"
#include "tm3_hier.h"
#include "scene_compile.h"

/* ---- fixed-seed random inputs ------------------------------------------------ */

/* Uniform in [lo, hi]. */
static int64_t rnd(uint64_t *s, int64_t lo, int64_t hi)
{
    return lo + (int64_t)(tm3test_rng(s) % (uint64_t)(hi - lo + 1));
}


/* A random triangle: random scale and size class, kept inside the world. */
static void gen_tri(uint64_t *s, struct isect_tri *t, uint32_t id)
{
    memset(t, 0, sizeof *t);
    t->scale = (unsigned)rnd(s, 0, 3);
    int bits = (int)rnd(s, 2, 16);
    int64_t lim = (int64_t)1 << (bits - 1);
    int64_t margin = (int64_t)32768 << (4 * t->scale);
    for (int i = 0; i < 3; i++) {
        t->e1[i] = rnd(s, -lim, lim - 1);
        t->e2[i] = rnd(s, -lim, lim - 1);
        t->v0[i] = margin < (1 << 27) ? rnd(s, margin, TM3_WORLD_MAX - margin) : (1 << 27);
    }
    t->id = id;
}

/* A ray aimed near the triangle (7 in 8) or anywhere (1 in 8), from anywhere in
 * the world or from close by; direction scaled so its largest part is 32767. */
static void gen_ray(uint64_t *s, const struct isect_tri *t, struct isect_ray *r, uint32_t id)
{
    double sc = (double)(1ull << (4 * t->scale));
    for (;;) {
        double a = -0.1 + 1.2 * tm3test_unit(s), b = -0.1 + 1.2 * tm3test_unit(s), tgt[3], d[3], m = 0;
        double size = 0;
        for (int i = 0; i < 3; i++) {
            tgt[i] = (double)t->v0[i] + sc * (a * (double)t->e1[i] + b * (double)t->e2[i]);
            size = fmax(size, sc * fmax(fabs((double)t->e1[i]), fabs((double)t->e2[i])));
        }
        int near = rnd(s, 0, 3) == 0, wild = rnd(s, 0, 7) == 0;
        for (int i = 0; i < 3; i++) {
            if (near) {
                double o = tgt[i] + (tm3test_unit(s) * 2 - 1) * 4 * size;
                r->o[i] = (int64_t)fmin(fmax(o, 0), TM3_WORLD_MAX);
            } else {
                r->o[i] = rnd(s, 0, TM3_WORLD_MAX);
            }
            d[i] = wild ? tm3test_unit(s) * 2 - 1 : tgt[i] - (double)r->o[i];
            m = fmax(m, fabs(d[i]));
        }
        if (m < 1e-9) continue;
        int zero = 1;
        for (int i = 0; i < 3; i++) {
            r->d[i] = (int64_t)lround(d[i] / m * TM3_DIR_MAX);
            zero &= r->d[i] == 0;
        }
        if (zero) continue;
        r->id = id;
        return;
    }
}

static void check_same(const struct isect_result *a, const struct isect_result *b, const char *what, uint64_t n)
{
    if (a->tri_id != b->tri_id || a->ray_id != b->ray_id || a->hit != b->hit || a->det_zero != b->det_zero ||
        a->ovf != b->ovf || a->t != b->t || a->u != b->u || a->v != b->v || a->det != b->det ||
        a->un != b->un || a->vn != b->vn || a->tn != b->tn)
        TM3_FAIL("%s: test %" PRIu64 " differs: hit %u/%u t %u/%u u %u/%u v %u/%u det %" PRId64 "/%" PRId64
                 " un %" PRId64 "/%" PRId64 " vn %" PRId64 "/%" PRId64 " tn %" PRId64 "/%" PRId64
                 " ovf %x/%x tri %u/%u ray %u/%u",
                 what, n, a->hit, b->hit, a->t, b->t, a->u, b->u, a->v, b->v, a->det, b->det, a->un, b->un,
                 a->vn, b->vn, a->tn, b->tn, a->ovf, b->ovf, a->tri_id, b->tri_id, a->ray_id, b->ray_id);
}

/* ---- the exact oracle (128-bit, true edges, no code shared with isect.c) ------ */

typedef __int128 i128;

struct oracle {
    int hit;        /* the datapath's rule: (u,v) floored by the scale shift */
    int exact_hit;  /* the exact rational rule u >= 0, v >= 0, u + v <= 1, t > 0 */
    int64_t det, un, vn, tn;
    uint32_t t, u, v;
};

static i128 floordiv(i128 a, i128 b) /* b > 0 */
{
    i128 q = a / b;
    if (a % b != 0 && a < 0) q--;
    return q;
}

static uint32_t oracle_quot(i128 num, i128 den, int frac)
{
    i128 q = (num << frac) / den;
    return q >= ((i128)1 << 31) ? 0x7fffffffu : (uint32_t)q;
}

static void oracle_eval(const struct isect_tri *tr, const struct isect_ray *ry, struct oracle *o)
{
    i128 s = (i128)1 << (4 * tr->scale), E1[3], E2[3], T[3], D[3], P[3], Q[3];
    for (int i = 0; i < 3; i++) {
        E1[i] = tr->e1[i] * s;
        E2[i] = tr->e2[i] * s;
        T[i] = (i128)ry->o[i] - tr->v0[i];
        D[i] = ry->d[i];
    }
    P[0] = D[1] * E2[2] - D[2] * E2[1]; P[1] = D[2] * E2[0] - D[0] * E2[2]; P[2] = D[0] * E2[1] - D[1] * E2[0];
    Q[0] = T[1] * E1[2] - T[2] * E1[1]; Q[1] = T[2] * E1[0] - T[0] * E1[2]; Q[2] = T[0] * E1[1] - T[1] * E1[0];
    i128 det = P[0] * E1[0] + P[1] * E1[1] + P[2] * E1[2];
    i128 un = P[0] * T[0] + P[1] * T[1] + P[2] * T[2];
    i128 vn = Q[0] * D[0] + Q[1] * D[1] + Q[2] * D[2];
    i128 tn = Q[0] * E2[0] + Q[1] * E2[1] + Q[2] * E2[2];
    if (det < 0) { det = -det; un = -un; vn = -vn; tn = -tn; }
    o->exact_hit = det > 0 && un >= 0 && vn >= 0 && un + vn <= det && tn > 0;
    i128 s2 = s * s;
    CHECK(det % s2 == 0 && tn % s2 == 0);
    i128 dr = det / s2, tr2 = tn / s2, ush = floordiv(un, s2), vsh = floordiv(vn, s2);
    o->det = (int64_t)dr; o->tn = (int64_t)tr2; o->un = (int64_t)ush; o->vn = (int64_t)vsh;
    o->hit = dr > 0 && ush >= 0 && vsh >= 0 && ush + vsh <= dr && tr2 > 0;
    o->t = o->u = o->v = 0;
    if (o->hit) {
        o->t = oracle_quot(tr2, dr, 16);
        o->u = oracle_quot(ush, dr, 30);
        o->v = oracle_quot(vsh, dr, 30);
    }
}

/* The reference must equal the oracle bit for bit (default widths, no overflow). */
static void check_oracle(const struct isect_result *r, const struct oracle *o, uint64_t n)
{
    if (r->hit != o->hit || r->det != o->det || r->un != o->un || r->vn != o->vn || r->tn != o->tn ||
        r->t != o->t || r->u != o->u || r->v != o->v)
        TM3_FAIL("oracle: test %" PRIu64 ": hit %u/%d det %" PRId64 "/%" PRId64 " un %" PRId64 "/%" PRId64
                 " vn %" PRId64 "/%" PRId64 " tn %" PRId64 "/%" PRId64 " t %u/%u u %u/%u v %u/%u",
                 n, r->hit, o->hit, r->det, o->det, r->un, o->un, r->vn, o->vn, r->tn, o->tn, r->t, o->t,
                 r->u, o->u, r->v, o->v);
}

static void ray_double(const struct isect_ray *r, double o[3], double d[3])
{
    for (int i = 0; i < 3; i++) { o[i] = (double)r->o[i]; d[i] = (double)r->d[i]; }
}

/* ---- datapath: three evaluations agree ------------------------------------------ */

#define PAIRS_1M 1000002u /* 333334 triangles x 3 rays */

TM3_TEST(isect_pipe_matches_ref)
{
    /* The cycle-stepped pipeline, fed 3 rays per triangle one test per cycle,
     * must give every test's result exactly 37 clocks after it entered, equal
     * to the one-call reference, with equal statistics. */
    struct isect_widths w = isect_widths_default();
    struct isect_pipe *p = malloc(sizeof *p);
    CHECK(p);
    isect_pipe_init(p, &w);
    struct isect_result expect[ISECT_LATENCY];
    uint64_t entered[ISECT_LATENCY];
    struct isect_stats sp = {0}, sr = {0};
    uint64_t seed = 1, issued = 0, done = 0, decided = 0;
    struct isect_tri tri = {0};
    struct isect_ray ray;
    for (uint64_t c = 0; done < PAIRS_1M; c++) {
        int issue = issued < PAIRS_1M;
        if (issue) {
            if (issued % ISECT_RAYS_PER_TRI == 0) gen_tri(&seed, &tri, (uint32_t)(issued / 3));
            gen_ray(&seed, &tri, &ray, (uint32_t)issued);
            struct isect_result *e = &expect[issued % ISECT_LATENCY];
            isect_fixed_ref(&w, &tri, &ray, e);
            isect_stats_add(&sr, e);
            entered[issued % ISECT_LATENCY] = c;
        }
        struct isect_pipe_out out;
        isect_pipe_clock(p, issue ? &tri : NULL, issue ? &ray : NULL, &out);
        if (issue) issued++;
        if (out.decided) {
            const struct isect_result *e = &expect[decided % ISECT_LATENCY];
            CHECK_EQ_U64(c - entered[decided % ISECT_LATENCY], ISECT_HIT_CYCLES - 1);
            CHECK_EQ_U64(out.decided_hit, e->hit);
            CHECK_EQ_U64(out.decided_ray, e->ray_id);
            decided++;
        }
        if (out.done) {
            CHECK_EQ_U64(c - entered[done % ISECT_LATENCY], ISECT_LATENCY - 1);
            check_same(&out.result, &expect[done % ISECT_LATENCY], "pipe vs ref", done);
            isect_stats_add(&sp, &out.result);
            done++;
        }
    }
    CHECK(memcmp(&sp, &sr, sizeof sp) == 0);
    CHECK_EQ_U64(sp.tests, PAIRS_1M);
    printf("pipe vs ref: %" PRIu64 " tests agree bit for bit; hits %" PRIu64 " (%.1f%%), det==0 %" PRIu64
           ", overflowed %" PRIu64 " (quotient saturated %" PRIu64 ")\n",
           sp.tests, sp.hits, 100.0 * (double)sp.hits / (double)sp.tests, sp.det_zero, sp.overflowed,
           sp.overflow[ISECT_R_QUOT]);
    /* default widths never overflow a register; only a far hit can saturate t */
    CHECK_EQ_U64(sp.overflowed, sp.overflow[ISECT_R_QUOT]);
    CHECK(sp.hits > PAIRS_1M / 5);
    free(p);
}

/* A narrower divider (isect_widths_divider, `tm3 render --div-bits`): the pipeline
 * gives each result 7 + n - 1 clocks after entry, equal to the one-call reference
 * with the same widths; and that result is the 31-bit one with its low 31 - n
 * bits cleared (floor division: dropping quotient bits is truncation), with the
 * same hit decision and the same saturation. */
TM3_TEST(isect_narrow_divider)
{
    const unsigned bits[] = {16, 20, 27, 31};
    struct isect_widths def = isect_widths_default();
    char err[128];
    for (size_t b = 0; b < sizeof bits / sizeof bits[0]; b++) {
        struct isect_widths w = isect_widths_divider(bits[b]);
        CHECK(isect_widths_check(&w, err, sizeof err) == 0);
        unsigned lat = isect_latency(&w);
        CHECK_EQ_U64(lat, ISECT_HIT_CYCLES + bits[b]);
        uint32_t mask = ~((1u << (ISECT_DIV_CYCLES - bits[b])) - 1u);
        struct isect_pipe *p = malloc(sizeof *p);
        CHECK(p);
        isect_pipe_init(p, &w);
        struct isect_result expect[ISECT_LATENCY];
        uint64_t entered[ISECT_LATENCY];
        uint64_t seed = 40 + b, issued = 0, done = 0, hits = 0, sat = 0;
        const uint64_t tests = 30000;
        struct isect_tri tri = {0};
        struct isect_ray ray;
        for (uint64_t c = 0; done < tests; c++) {
            int issue = issued < tests;
            if (issue) {
                if (issued % ISECT_RAYS_PER_TRI == 0) gen_tri(&seed, &tri, (uint32_t)(issued / 3));
                gen_ray(&seed, &tri, &ray, (uint32_t)issued);
                struct isect_result *e = &expect[issued % lat], full;
                isect_fixed_ref(&w, &tri, &ray, e);
                isect_fixed_ref(&def, &tri, &ray, &full);
                CHECK_EQ_U64(e->hit, full.hit);
                CHECK_EQ_U64(e->t, full.t & mask);
                CHECK_EQ_U64(e->u, full.u & mask);
                CHECK_EQ_U64(e->v, full.v & mask);
                CHECK_EQ_U64(e->ovf, full.ovf);
                hits += e->hit;
                sat += (e->ovf & ISECT_OV(ISECT_R_QUOT)) != 0;
                entered[issued % lat] = c;
            }
            struct isect_pipe_out out;
            isect_pipe_clock(p, issue ? &tri : NULL, issue ? &ray : NULL, &out);
            if (issue) issued++;
            if (out.done) {
                CHECK_EQ_U64(c - entered[done % lat], lat - 1);
                check_same(&out.result, &expect[done % lat], "narrow pipe vs ref", done);
                done++;
            }
        }
        printf("divider %u bits: latency %u, %" PRIu64 " of %" PRIu64 " tests hit, %" PRIu64 " saturated\n", bits[b],
               lat, hits, tests, sat);
        CHECK(hits > tests / 5);
        free(p);
    }
    /* widths the result record cannot hold are refused */
    struct isect_widths bad = isect_widths_divider(31);
    bad.t_frac_bits = 17;
    CHECK(isect_widths_check(&bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "t_frac_bits");
    bad = isect_widths_divider(15);
    CHECK(isect_widths_check(&bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "quot_bits");
}

TM3_TEST(isect_ref_matches_oracle)
{
    struct isect_widths w = isect_widths_default();
    uint64_t seed = 2, n = 0, extra = 0, lost = 0, hits = 0;
    for (uint32_t k = 0; k < 400000; k++) {
        struct isect_tri tri = {0};
        gen_tri(&seed, &tri, k);
        for (int j = 0; j < 3; j++, n++) {
            struct isect_ray ray;
            struct isect_result r;
            struct oracle o;
            gen_ray(&seed, &tri, &ray, (uint32_t)n);
            isect_fixed_ref(&w, &tri, &ray, &r);
            oracle_eval(&tri, &ray, &o);
            check_oracle(&r, &o, n);
            CHECK_EQ_U64(r.ovf & ~ISECT_OV(ISECT_R_QUOT), 0);
            hits += r.hit;
            extra += r.hit && !o.exact_hit;
            lost += !r.hit && o.exact_hit;
        }
    }
    printf("ref vs exact oracle: %" PRIu64 " tests bit-exact; vs exact rational rule: %" PRIu64
           " extra hits from the floored (u,v) shift (%.2e), %" PRIu64 " lost\n",
           n, extra, (double)extra / (double)n, lost);
    /* the floor of the shift only widens the triangle, never narrows it */
    CHECK_EQ_U64(lost, 0);
    CHECK(hits > n / 5);
}

TM3_TEST(isect_fixed_vs_double)
{
    struct isect_widths w = isect_widths_default();
    uint64_t seed = 3, n = 0, fix_only = 0, dbl_only = 0, both = 0, edge_fix_only = 0;
    double max_dt = 0, max_du = 0, max_du0 = 0;
    for (uint32_t k = 0; k < 333334; k++) {
        struct isect_tri tri = {0};
        double v[3][3];
        gen_tri(&seed, &tri, k);
        isect_tri_dequantise(&w, &tri, v);
        for (int j = 0; j < 3; j++, n++) {
            struct isect_ray ray;
            struct isect_result r;
            struct isect_hit_f64 h;
            struct oracle o;
            double org[3], dir[3];
            gen_ray(&seed, &tri, &ray, (uint32_t)n);
            ray_double(&ray, org, dir);
            isect_fixed_ref(&w, &tri, &ray, &r);
            isect_ref_double(v, org, dir, &h);
            if (r.hit && h.hit) {
                both++;
                if (!(r.ovf & ISECT_OV(ISECT_R_QUOT))) {
                    double dt = fabs(r.t / 65536.0 - h.t) / fmax(h.t, 1.0);
                    /* the (u,v) shift drops the low 4k bits of the numerators:
                     * u is then good to 1/det (det of the raw offsets) */
                    double du = fabs(r.u / 1073741824.0 - h.u);
                    if (du > 1.0 / (double)r.det + 1e-6)
                        TM3_FAIL("test %" PRIu64 ": u error %g beyond 1/det = %g", n, du, 1.0 / (double)r.det);
                    if (dt > max_dt) max_dt = dt;
                    if (du > max_du) max_du = du;
                    if (tri.scale == 0 && du > max_du0) max_du0 = du;
                }
            } else if (r.hit) {
                fix_only++;
                oracle_eval(&tri, &ray, &o);
                edge_fix_only += !o.exact_hit;
            } else if (h.hit) {
                dbl_only++;
            }
        }
    }
    /* Second population, where methods fail: rays through exact grid points on an
     * edge or at a vertex (u = 0, v = 0 or u + v = 1 exactly), from far away.
     * Exact integer arithmetic with inclusive tests always hits; double rounds
     * the 2^70-sized numerators and misses some. */
    uint64_t en = 0, e_dbl_miss = 0;
    for (uint32_t k = 0; k < 100000; k++) {
        struct isect_tri tri = {0};
        double v[3][3];
        gen_tri(&seed, &tri, k);
        for (int i = 0; i < 3; i++) { tri.e1[i] &= ~(int64_t)7; tri.e2[i] &= ~(int64_t)7; }
        isect_tri_dequantise(&w, &tri, v);
        for (int j = 0; j < 3; j++) {
            int64_t jj = rnd(&seed, 0, 8), P[3], d[3], sc = (int64_t)1 << (4 * tri.scale);
            int edge = (int)rnd(&seed, 0, 2);
            for (int i = 0; i < 3; i++) {
                int64_t E1 = tri.e1[i] * sc, E2 = tri.e2[i] * sc;
                P[i] = tri.v0[i] + (edge == 0 ? E1 / 8 * jj : edge == 1 ? E2 / 8 * jj : E1 + (E2 - E1) / 8 * jj);
                d[i] = rnd(&seed, -32767, 32767);
            }
            int64_t kk = rnd(&seed, 1, 4000);
            struct isect_ray ray = {.id = (uint32_t)en};
            int inside = 1;
            for (int i = 0; i < 3; i++) {
                ray.o[i] = P[i] - kk * d[i];
                ray.d[i] = d[i];
                inside &= ray.o[i] >= 0 && ray.o[i] <= TM3_WORLD_MAX;
            }
            if (!inside) continue;
            struct isect_result r;
            struct isect_hit_f64 h;
            double org[3], dir[3];
            ray_double(&ray, org, dir);
            isect_fixed_ref(&w, &tri, &ray, &r);
            if (r.det_zero) continue;
            isect_ref_double(v, org, dir, &h);
            en++;
            if (!r.hit) TM3_FAIL("edge population: exact edge point missed (tri %u edge %d j %d)", k, edge, (int)jj);
            e_dbl_miss += !h.hit;
        }
    }
    printf("fixed vs double, rays through exact edge and vertex points: %" PRIu64 " tests, fixed hit all, "
           "double missed %" PRIu64 " (%.3e)\n", en, e_dbl_miss, (double)e_dbl_miss / (double)en);
    double rate = (double)(fix_only + dbl_only) / (double)n;
    printf("fixed vs double: %" PRIu64 " tests, %" PRIu64 " disagree (%.3e): fixed-only %" PRIu64
           " (of which %" PRIu64 " from the (u,v) floor), double-only %" PRIu64 "; both hit %" PRIu64
           ", max rel t error %.3e, max u error %.3e (scale x1 only: %.3e)\n",
           n, fix_only + dbl_only, rate, fix_only, edge_fix_only, dbl_only, both, max_dt, max_du, max_du0);
    CHECK(rate < 1e-4);
    CHECK(max_dt < 1e-4);
    CHECK(max_du0 < 1e-6);
}

/* ---- hand-made cases ------------------------------------------------------------ */

static struct isect_tri mk_tri(const int64_t a[3], const int64_t b[3], const int64_t c[3], unsigned scale,
                               uint32_t id)
{
    struct isect_tri t = {.scale = scale, .id = id};
    int64_t s = (int64_t)1 << (4 * scale);
    for (int i = 0; i < 3; i++) {
        t.v0[i] = a[i];
        CHECK((b[i] - a[i]) % s == 0 && (c[i] - a[i]) % s == 0);
        t.e1[i] = (b[i] - a[i]) / s;
        t.e2[i] = (c[i] - a[i]) / s;
        CHECK(t.e1[i] >= TM3_OFFSET_MIN && t.e1[i] <= TM3_OFFSET_MAX);
        CHECK(t.e2[i] >= TM3_OFFSET_MIN && t.e2[i] <= TM3_OFFSET_MAX);
    }
    return t;
}

/* A ray that passes exactly through integer point p at t = k: o = p - k d. */
static struct isect_ray ray_through(const int64_t p[3], const int64_t d[3], int64_t k, uint32_t id)
{
    struct isect_ray r = {.id = id};
    for (int i = 0; i < 3; i++) {
        r.o[i] = p[i] - k * d[i];
        r.d[i] = d[i];
        CHECK(r.o[i] >= 0 && r.o[i] <= TM3_WORLD_MAX);
    }
    return r;
}

static int dbl_hit(const struct isect_widths *w, const struct isect_tri *t, const struct isect_ray *r)
{
    double v[3][3], o[3], d[3];
    struct isect_hit_f64 h;
    isect_tri_dequantise(w, t, v);
    ray_double(r, o, d);
    isect_ref_double(v, o, d, &h);
    return h.hit;
}

TM3_TEST(isect_shared_edge)
{
    /* Two triangles sharing edge B-C on the same grid points (as the compiler
     * emits them).  Integer arithmetic with inclusive tests: a ray through a
     * point of the shared edge hits both; the nearest unit keeps the first
     * tested (equal t).  The paper promises no watertightness; double may
     * report one, both or neither - counted, not asserted. */
    struct isect_widths w = isect_widths_default();
    uint64_t seed = 4;
    int dbl_counts[3] = {0, 0, 0};
    for (unsigned scale = 0; scale < TM3_NUM_SCALES; scale++) {
        int64_t g = (int64_t)1 << (4 * scale); /* grid of this scale */
        int64_t base = 1 << 27;
        for (int rep = 0; rep < 200; rep++) {
            int64_t A[3], B[3], C[3], D[3];
            for (int i = 0; i < 3; i++) {
                A[i] = base + rnd(&seed, -9000, 9000) * g;
                B[i] = base + rnd(&seed, -9000, 9000) * g;
                C[i] = base + rnd(&seed, -9000, 9000) * g;
                D[i] = base + rnd(&seed, -9000, 9000) * g;
            }
            struct isect_tri t1 = mk_tri(A, B, C, scale, 0), t2 = mk_tri(B, D, C, scale, 1);
            /* an exact grid point on B-C: B + (C-B) * j / 8 with (C-B) made divisible */
            int64_t P[3];
            int j = (int)rnd(&seed, 0, 8);
            for (int i = 0; i < 3; i++) {
                C[i] -= (C[i] - B[i]) % 8;
                P[i] = B[i] + (C[i] - B[i]) / 8 * j;
            }
            t1 = mk_tri(A, B, C, scale, 0);
            t2 = mk_tri(B, D, C, scale, 1);
            int64_t d[3];
            for (int i = 0; i < 3; i++) d[i] = rnd(&seed, -300, 300);
            if (!d[0] && !d[1] && !d[2]) d[0] = 1;
            struct isect_ray ray = ray_through(P, d, rnd(&seed, 1, 3000), 7);
            struct isect_result r1, r2;
            isect_fixed_ref(&w, &t1, &ray, &r1);
            isect_fixed_ref(&w, &t2, &ray, &r2);
            if (r1.det_zero || r2.det_zero) continue; /* ray in a triangle's plane */
            CHECK_EQ_U64(r1.ovf, 0);
            CHECK_EQ_U64(r2.ovf, 0);
            CHECK(r1.hit);
            CHECK(r2.hit);
            CHECK_EQ_U64(r1.t, r2.t);
            struct isect_nearest n;
            isect_nearest_reset(&n);
            CHECK(isect_nearest_update(&n, &r1));
            CHECK(!isect_nearest_update(&n, &r2));
            CHECK_EQ_U64(n.tri_id, 0);
            dbl_counts[dbl_hit(&w, &t1, &ray) + dbl_hit(&w, &t2, &ray)]++;
        }
    }
    printf("shared edge: fixed point hit both triangles every time; double hit neither %d, one %d, both %d\n",
           dbl_counts[0], dbl_counts[1], dbl_counts[2]);
}

TM3_TEST(isect_through_vertex)
{
    /* A fan of 6 triangles around vertex V: a ray through V hits all six. */
    struct isect_widths w = isect_widths_default();
    int64_t V[3] = {1 << 27, 1 << 27, 1 << 27};
    int64_t ring[6][3];
    for (int k = 0; k < 6; k++) {
        ring[k][0] = V[0] + (int64_t)lround(20000 * cos(k * M_PI / 3));
        ring[k][1] = V[1] + (int64_t)lround(20000 * sin(k * M_PI / 3));
        ring[k][2] = V[2] + (k % 2 ? 3000 : -3000);
    }
    int64_t dirs[4][3] = {{0, 0, -32767}, {1234, -5678, 32767}, {-32767, 100, 20000}, {3, 5, 7}};
    for (int di = 0; di < 4; di++) {
        struct isect_ray ray = ray_through(V, dirs[di], di == 3 ? 20000 : 500, 1);
        struct isect_nearest n;
        isect_nearest_reset(&n);
        for (int k = 0; k < 6; k++) {
            /* vary which corner is the origin: V first, second, third */
            struct isect_tri t = k % 3 == 0 ? mk_tri(V, ring[k], ring[(k + 1) % 6], 0, (uint32_t)k)
                               : k % 3 == 1 ? mk_tri(ring[k], ring[(k + 1) % 6], V, 0, (uint32_t)k)
                                            : mk_tri(ring[(k + 1) % 6], V, ring[k], 0, (uint32_t)k);
            struct isect_result r;
            isect_fixed_ref(&w, &t, &ray, &r);
            if (r.det_zero) continue;
            CHECK(r.hit);
            CHECK_EQ_U64(r.ovf, 0);
            isect_nearest_update(&n, &r);
        }
        CHECK(n.valid);
        CHECK_EQ_U64(n.tri_id, 0); /* equal t everywhere: the first keeps it */
    }
}

TM3_TEST(isect_parallel_ray)
{
    /* Direction in the triangle's plane: det = 0, a miss, counted as det_zero. */
    struct isect_widths w = isect_widths_default();
    int64_t A[3] = {1000000, 1000000, 5000000}, B[3] = {1030000, 1000000, 5000000}, C[3] = {1000000, 1030000, 5000000};
    struct isect_tri t = mk_tri(A, B, C, 0, 0);
    int64_t P_in[3] = {1005000, 1005000, 5000000}, P_out[3] = {900000, 900000, 5000000};
    int64_t d[3] = {32767, 12345, 0};
    struct isect_stats st = {0};
    struct isect_ray rays[3] = {ray_through(P_in, d, 10, 0), ray_through(P_out, d, 10, 1)};
    int64_t above[3] = {1005000, 1005000, 5000100};
    rays[2] = ray_through(above, d, 10, 2);
    for (int k = 0; k < 3; k++) {
        struct isect_result r;
        isect_fixed_ref(&w, &t, &rays[k], &r);
        CHECK(!r.hit);
        CHECK(r.det_zero);
        CHECK_EQ_U64(r.ovf, 0);
        CHECK(!dbl_hit(&w, &t, &rays[k]));
        isect_stats_add(&st, &r);
    }
    CHECK_EQ_U64(st.det_zero, 3);
    CHECK_EQ_U64(st.hits, 0);
}

TM3_TEST(isect_degenerate_triangle)
{
    /* Collinear and zero-size triangles have det = 0 for every ray. */
    struct isect_widths w = isect_widths_default();
    uint64_t seed = 5;
    struct isect_tri lines[3] = {
        {.v0 = {1 << 27, 1 << 27, 1 << 27}, .e1 = {100, 200, 300}, .e2 = {200, 400, 600}, .scale = 1},
        {.v0 = {1 << 27, 1 << 27, 1 << 27}, .e1 = {0, 0, 0}, .e2 = {0, 0, 0}, .scale = 0},
        {.v0 = {1 << 27, 1 << 27, 1 << 27}, .e1 = {-32768, 0, 0}, .e2 = {32767, 0, 0}, .scale = 3},
    };
    for (int k = 0; k < 3; k++)
        for (int rep = 0; rep < 1000; rep++) {
            struct isect_ray ray;
            struct isect_result r;
            gen_ray(&seed, &lines[k], &ray, 0);
            isect_fixed_ref(&w, &lines[k], &ray, &r);
            CHECK(!r.hit);
            CHECK(r.det_zero);
            CHECK_EQ_U64(r.ovf, 0);
        }
}

TM3_TEST(isect_largest_triangle_each_scale)
{
    /* The largest right triangle at each scale (offsets +-32767 / -32768), hit
     * from the far corner of the world towards its centroid, and exactly through
     * a grid point; just outside its hypotenuse misses.  No overflow; bit-exact with the oracle; t near double. */
    struct isect_widths w = isect_widths_default();
    for (unsigned scale = 0; scale < TM3_NUM_SCALES; scale++) {
        for (int sign = 0; sign < 2; sign++) {
            int64_t e = sign ? -32768 : 32767, s = (int64_t)1 << (4 * scale);
            int64_t c = 1 << 27;
            struct isect_tri t = {.v0 = {c - e * s / 2, c - e * s / 2, c}, .e1 = {e, 0, 0}, .e2 = {0, e, 0},
                                  .scale = scale, .id = scale};
            double v[3][3];
            isect_tri_dequantise(&w, &t, v);
            double cen[3], m = 0, d[3];
            for (int i = 0; i < 3; i++) cen[i] = (v[0][i] + v[1][i] + v[2][i]) / 3;
            double corner[3] = {0, TM3_WORLD_MAX, TM3_WORLD_MAX};
            for (int i = 0; i < 3; i++) { d[i] = cen[i] - corner[i]; m = fmax(m, fabs(d[i])); }
            struct isect_ray ray = {.o = {0, TM3_WORLD_MAX, TM3_WORLD_MAX}};
            for (int i = 0; i < 3; i++) ray.d[i] = lround(d[i] / m * 32767);
            struct isect_result r;
            struct oracle o;
            isect_fixed_ref(&w, &t, &ray, &r);
            oracle_eval(&t, &ray, &o);
            check_oracle(&r, &o, scale);
            CHECK(r.hit);
            CHECK_EQ_U64(r.ovf, 0);
            struct isect_hit_f64 h;
            double org[3], dir[3];
            ray_double(&ray, org, dir);
            isect_ref_double(v, org, dir, &h);
            CHECK(h.hit);
            CHECK(fabs(r.t / 65536.0 - h.t) < 1e-4 * h.t);
            CHECK(fabs(r.u / 1073741824.0 - h.u) <= 1.0 / (double)r.det + 1e-6);
            /* an exact ray through the grid point nearest (u, v) = (1/4, 1/4), t = 2000 */
            int64_t P[3] = {t.v0[0] + (int64_t)llround((double)(e * s) / 4),
                            t.v0[1] + (int64_t)llround((double)(e * s) / 4), c};
            int64_t dq[3] = {1234, -32767, 32767};
            struct isect_ray exact = ray_through(P, dq, 2000, 2);
            isect_fixed_ref(&w, &t, &exact, &r);
            oracle_eval(&t, &exact, &o);
            check_oracle(&r, &o, scale);
            CHECK(r.hit);
            CHECK_EQ_U64(r.ovf, 0);
            CHECK_EQ_U64(r.t, 2000u << 16);
            CHECK(fabs(r.u / 1073741824.0 - 0.25) < 1e-4);
            CHECK(fabs(r.v / 1073741824.0 - 0.25) < 1e-4);
            /* beyond the hypotenuse: the point V1 + (V2-V1)/2 pushed outwards */
            int64_t out[3];
            for (int i = 0; i < 2; i++) out[i] = (int64_t)((v[1][i] + v[2][i]) / 2) + (sign ? -s : s) * 2;
            out[2] = c;
            int64_t dd[3] = {0, 0, -32767};
            struct isect_ray miss = ray_through(out, dd, 1000, 1);
            isect_fixed_ref(&w, &t, &miss, &r);
            CHECK(!r.hit);
            CHECK_EQ_U64(r.ovf, 0);
        }
    }
}

TM3_TEST(isect_world_extremes)
{
    /* Origins and vertices at both ends of the 28-bit range: |T| = 2^28 - 1, the
     * widest T register value.  No overflow at the default widths, bit-exact
     * with the oracle, and the expected hits. */
    struct isect_widths w = isect_widths_default();
    const int64_t M = TM3_WORLD_MAX;
    int64_t lo[3] = {0, 0, 0}, hi[3] = {M, M, M};
    /* triangle at the low corner, facing the diagonal; ray from the high corner */
    struct isect_tri t_lo = {.v0 = {0, 0, 0}, .e1 = {32767, 0, 0}, .e2 = {0, 32767, 0}, .scale = 3};
    struct isect_tri t_hi = {.v0 = {M, M, M}, .e1 = {-32768, 0, 0}, .e2 = {0, -32768, 0}, .scale = 3};
    struct isect_tri t_hi1 = {.v0 = {M, M, M}, .e1 = {-32768, 0, 0}, .e2 = {0, -32768, 0}, .scale = 0};
    struct {
        struct isect_tri *t;
        int64_t o[3];
        int64_t d[3];
        int hit;
    } cs[] = {
        {&t_lo, {M, M, M}, {-32767, -32767, -32767}, 1}, /* diagonal ends at the vertex V0: inclusive */
        {&t_lo, {M, M, M}, {-32767, -30000, -32767}, 1},
        {&t_lo, {M, M, M}, {32767, 32767, 32767}, 0},    /* pointing away: t < 0 */
        {&t_hi, {0, 0, 0}, {32767, 32767, 32767}, 1},
        {&t_hi, {0, 0, 0}, {32767, 32000, 32767}, 1},
        {&t_hi1, {M, M, 0}, {0, 0, 32767}, 1},          /* along the world's edge to V0 */
        {&t_hi1, {M - 40000, M, 0}, {0, 0, 32767}, 0},
    };
    (void)lo; (void)hi;
    for (size_t k = 0; k < sizeof cs / sizeof cs[0]; k++) {
        struct isect_ray ray = {.id = (uint32_t)k};
        for (int i = 0; i < 3; i++) { ray.o[i] = cs[k].o[i]; ray.d[i] = cs[k].d[i]; }
        struct isect_result r;
        struct oracle o;
        isect_fixed_ref(&w, cs[k].t, &ray, &r);
        oracle_eval(cs[k].t, &ray, &o);
        check_oracle(&r, &o, k);
        CHECK_EQ_U64(r.ovf, 0);
        if (r.hit != cs[k].hit) TM3_FAIL("case %zu: hit %u, expected %d", k, r.hit, cs[k].hit);
    }
}

TM3_TEST(isect_overflow_detected)
{
    /* Deliberately narrowed registers: Q = T x e1 in 40 bits (needs 46), the u
     * numerator in 50 bits (needs 64), a 48-bit multiplier.  Each overflow is
     * flagged in the result, counted in the stats, and the pipeline agrees. */
    struct isect_widths def = isect_widths_default();
    char err[128];
    CHECK(isect_widths_check(&def, err, sizeof err) == 0);
    struct isect_tri t = {.v0 = {1 << 20, 1 << 20, 1 << 20}, .e1 = {30000, -20000, 1000},
                          .e2 = {-1000, 30000, 25000}, .scale = 2};
    struct isect_ray ray = {.o = {TM3_WORLD_MAX - 5, 3 << 26, TM3_WORLD_MAX - 7}, .d = {-32767, -20000, -31000}};
    struct isect_result r0;
    isect_fixed_ref(&def, &t, &ray, &r0);
    CHECK_EQ_U64(r0.ovf, 0);

    struct { unsigned *field; unsigned narrow; enum isect_reg_id reg; } cases[3];
    struct isect_widths w[3] = {def, def, def};
    cases[0].field = &w[0].q_bits; cases[0].narrow = 40; cases[0].reg = ISECT_R_Q;
    cases[1].field = &w[1].u_bits; cases[1].narrow = 50; cases[1].reg = ISECT_R_U;
    cases[2].field = &w[2].acc_bits; cases[2].narrow = 48; cases[2].reg = ISECT_R_PROD;
    for (int k = 0; k < 3; k++) {
        *cases[k].field = cases[k].narrow;
        if (k == 2) { /* every register must fit the narrower accumulator */
            w[2].u_bits = w[2].v_bits = w[2].t_bits = 48;
            w[2].det_bits = 48;
            w[2].q_bits = 46;
        }
        CHECK(isect_widths_check(&w[k], err, sizeof err) == 0);
        struct isect_stats st = {0}, sp = {0};
        struct isect_result r;
        isect_fixed_ref(&w[k], &t, &ray, &r);
        isect_stats_add(&st, &r);
        CHECK(r.ovf & ISECT_OV(cases[k].reg));
        CHECK_EQ_U64(st.overflowed, 1);
        CHECK_EQ_U64(st.overflow[cases[k].reg], 1);
        /* the pipeline flags the same */
        struct isect_pipe *p = malloc(sizeof *p);
        CHECK(p);
        isect_pipe_init(p, &w[k]);
        struct isect_pipe_out out;
        isect_pipe_clock(p, &t, &ray, &out);
        for (int c = 1; c < ISECT_LATENCY; c++) isect_pipe_clock(p, NULL, NULL, &out);
        CHECK(out.done);
        isect_stats_add(&sp, &out.result);
        check_same(&out.result, &r, "narrowed pipe vs ref", (uint64_t)k);
        CHECK(memcmp(&st, &sp, sizeof st) == 0);
        free(p);
    }
    /* a width set the model cannot run is refused with a message */
    struct isect_widths bad = def;
    bad.det_bits = 63;
    CHECK(isect_widths_check(&bad, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "det_bits");
    /* widening the world to 32 bits: derive() caps u at 64 bits; a far origin overflows it */
    struct isect_widths w32 = def;
    w32.world_bits = 32;
    w32 = isect_widths_derive(&w32);
    CHECK_EQ_U64(w32.u_bits, 64);
    CHECK(isect_widths_check(&w32, err, sizeof err) == 0);
    struct isect_tri big = {.v0 = {0, 0, 0}, .e1 = {32767, 0, 0}, .e2 = {-32768, 32767, -32768}, .scale = 0};
    struct isect_ray far = {.o = {0xffffffffll, 0xffffffffll, 0}, .d = {32767, -32768, -32768}};
    struct isect_result rf;
    isect_fixed_ref(&w32, &big, &far, &rf);
    printf("world_bits=32: ovf bits 0x%x\n", rf.ovf);
    CHECK(rf.ovf != 0);
}

TM3_TEST(isect_quotient_saturates)
{
    /* An unnormalised tiny direction makes t exceed Q15.16: saturated, flagged. */
    struct isect_widths w = isect_widths_default();
    int64_t A[3] = {1 << 26, 1 << 26, 1000}, B[3] = {(1 << 26) + 30000, 1 << 26, 1000},
            C[3] = {1 << 26, (1 << 26) + 30000, 1000};
    struct isect_tri t = mk_tri(A, B, C, 0, 0);
    int64_t P[3] = {(1 << 26) + 100, (1 << 26) + 100, 1000};
    int64_t d[3] = {0, 0, -1};
    struct isect_ray ray = ray_through(P, d, 1 << 20, 0);
    struct isect_result r;
    struct isect_stats st = {0};
    isect_fixed_ref(&w, &t, &ray, &r);
    isect_stats_add(&st, &r);
    CHECK(r.hit);
    CHECK_EQ_U64(r.t, 0x7fffffffu);
    CHECK(r.ovf & ISECT_OV(ISECT_R_QUOT));
    CHECK_EQ_U64(st.overflow[ISECT_R_QUOT], 1);
    /* the same ray with a normalised direction: t = 2^20 / 32767 */
    int64_t dn[3] = {0, 0, -32767};
    ray = ray_through(P, dn, 32, 0);
    isect_fixed_ref(&w, &t, &ray, &r);
    CHECK(r.hit);
    CHECK_EQ_U64(r.ovf, 0);
    CHECK_EQ_U64(r.t, 32u << 16);
}

TM3_TEST(isect_nearest_rules)
{
    struct isect_nearest n;
    isect_nearest_reset(&n);
    struct isect_result miss = {.tri_id = 9, .hit = 0, .t = 1};
    struct isect_result a = {.tri_id = 3, .hit = 1, .t = 500, .u = 1, .v = 2};
    struct isect_result b = {.tri_id = 4, .hit = 1, .t = 500};
    struct isect_result c = {.tri_id = 5, .hit = 1, .t = 499};
    struct isect_result d = {.tri_id = 6, .hit = 1, .t = 900};
    CHECK(!isect_nearest_update(&n, &miss));
    CHECK(!n.valid);
    CHECK(isect_nearest_update(&n, &a));
    CHECK(!isect_nearest_update(&n, &b)); /* tie: first stays */
    CHECK(!isect_nearest_update(&n, &d));
    CHECK(isect_nearest_update(&n, &c)); /* strictly closer replaces */
    CHECK(!isect_nearest_update(&n, &miss));
    CHECK_EQ_U64(n.tri_id, 5);
    CHECK_EQ_U64(n.t, 499);
    struct tm3_hit h;
    struct tm3_hit_rec rec;
    isect_nearest_to_hit(&n, &h);
    tm3_hit_pack(&h, &rec);
    struct tm3_hit h2;
    tm3_hit_unpack(&rec, &h2);
    CHECK(memcmp(&h, &h2, sizeof h) == 0);
}

TM3_TEST(isect_group_run_cycles)
{
    /* The unit model over a packed SRAM image: nearest per ray equals a plain
     * loop over the reference, and the run takes 3(n+1) + 37 cycles. */
    struct isect_widths w = isect_widths_default();
    const uint32_t n = 2000;
    size_t len = TM3_SCENE_TRI_BASE + (size_t)n * TM3_TRI_BYTES;
    uint8_t *sram = calloc(1, len);
    CHECK(sram);
    uint64_t seed = 6;
    static struct isect_tri tris[2000];
    for (uint32_t i = 0; i < n; i++) {
        struct isect_tri t = {0};
        gen_tri(&seed, &t, i);
        t.scale = 1; /* a scene of similar triangles, clustered so rays hit several */
        for (int k = 0; k < 3; k++) {
            t.v0[k] = (1 << 27) + rnd(&seed, -200000, 200000);
            t.e1[k] = rnd(&seed, -8000, 8000);
            t.e2[k] = rnd(&seed, -8000, 8000);
        }
        struct tm3_tri st = {.scale = 1};
        for (int k = 0; k < 3; k++) {
            st.v0[k] = (uint32_t)t.v0[k];
            st.e1[k] = (int16_t)t.e1[k];
            st.e2[k] = (int16_t)t.e2[k];
        }
        struct tm3_tri_rec rec;
        CHECK(tm3_tri_pack(&st, &rec) == 0);
        tm3_words_store(sram + tm3_tri_addr(i), rec.w, 3);
        isect_tri_from_scene(&st, i, &tris[i]);
    }
    uint64_t hits = 0;
    for (int g = 0; g < 20; g++) {
        struct isect_ray rays[3];
        for (int k = 0; k < 3; k++) gen_ray(&seed, &tris[rnd(&seed, 0, n - 1)], &rays[k], (uint32_t)(g * 3 + k));
        struct isect_nearest got[3], want[3];
        struct isect_stats st = {0};
        uint64_t cycles;
        CHECK(isect_group_run(&w, sram, len, 0, n, rays, got, &st, &cycles) == 0);
        CHECK_EQ_U64(cycles, ISECT_GROUP_CYCLES(n));
        CHECK_EQ_U64(cycles, 3ull * n + 40);
        /* a 16-bit divider: 15 cycles less; the same rays find a hit */
        struct isect_widths w16 = isect_widths_divider(16);
        struct isect_nearest got16[3];
        uint64_t cycles16;
        CHECK(isect_group_run(&w16, sram, len, 0, n, rays, got16, NULL, &cycles16) == 0);
        CHECK_EQ_U64(cycles16, 3ull * n + 25);
        CHECK_EQ_U64(cycles16, isect_group_cycles(&w16, n));
        for (int k = 0; k < 3; k++) CHECK_EQ_U64(got16[k].valid, got[k].valid);
        CHECK_EQ_U64(st.tests, 3ull * n);
        for (int k = 0; k < 3; k++) {
            isect_nearest_reset(&want[k]);
            for (uint32_t i = 0; i < n; i++) {
                struct isect_result r;
                isect_fixed_ref(&w, &tris[i], &rays[k], &r);
                isect_nearest_update(&want[k], &r);
            }
            CHECK(memcmp(&got[k], &want[k], sizeof got[k]) == 0);
            hits += got[k].valid;
        }
    }
    printf("group run: %" PRIu64 " of 60 rays found a nearest hit; %u triangles in %" PRIu64 " cycles\n", hits, n,
           ISECT_GROUP_CYCLES(n));
    CHECK(hits > 10);
    /* out of range, and a record with reserved bits set, are refused */
    struct isect_ray rays[3] = {{.d = {1, 0, 0}}, {.d = {1, 0, 0}}, {.d = {1, 0, 0}}};
    struct isect_nearest got[3];
    uint64_t cycles;
    CHECK(isect_group_run(&w, sram, len, 1, n, rays, got, NULL, &cycles) == -1);
    sram[tm3_tri_addr(17) + 7] |= 0x80; /* word 0 bit 63: reserved */
    CHECK(isect_group_run(&w, sram, len, 0, n, rays, got, NULL, &cycles) == -1);
    free(sram);
}

/* ---- the fast path (isect_fast_*) against the reference -------------------------- */

/* The width sets the fast-path tests sweep: every divider width, then a narrower
 * derived set and a set with wider registers (both covered by the fast path), then
 * two narrowed sets that overflow (not covered: the reference runs). */
#define FAST_WIDTH_SETS (ISECT_DIV_CYCLES - ISECT_DIV_CYCLES_MIN + 1 + 4)
#define FAST_TRI_OUT_OF_RANGE 11 /* the gen_fast_tri and gen_fast_ray kinds with an input out of range */
#define FAST_RAY_OUT_OF_RANGE 15

static struct isect_widths fast_width_set(unsigned k)
{
    unsigned ndiv = ISECT_DIV_CYCLES - ISECT_DIV_CYCLES_MIN + 1;
    if (k < ndiv) return isect_widths_divider(ISECT_DIV_CYCLES_MIN + k);
    struct isect_widths w = isect_widths_default();
    switch (k - ndiv) {
    case 0: /* narrower inputs, derived registers, 56-bit multipliers */
        w.world_bits = 24, w.offset_bits = 12, w.dir_bits = 12, w.scale_log2_step = 3, w.acc_bits = 56;
        return isect_widths_derive(&w);
    case 1: /* registers wider than they need be */
        w.tvec_bits = 40, w.p_bits = 40, w.q_bits = 56, w.det_bits = 62;
        return w;
    case 2: /* Q and the u numerator too narrow (isect_overflow_detected) */
        w.q_bits = 40, w.u_bits = 50;
        return w;
    default: /* 48-bit multipliers */
        w.acc_bits = 48, w.u_bits = w.v_bits = w.t_bits = w.det_bits = 48, w.q_bits = 46;
        return w;
    }
}

/* A triangle or quad over the whole input range of w, of one of several kinds:
 * random sizes as gen_tri, uniform offsets and vertex, extreme values, tiny,
 * nearly degenerate (e2 almost parallel to e1), or (1 in 12) an input out of range. */
static void gen_fast_tri(uint64_t *s, const struct isect_widths *w, struct isect_tri *t, uint32_t id, int *kind)
{
    int64_t wmax = (int64_t)((1ull << w->world_bits) - 1), ol = (int64_t)1 << (w->offset_bits - 1);
    memset(t, 0, sizeof *t);
    t->id = id;
    t->scale = (unsigned)rnd(s, 0, 3);
    t->quad = rnd(s, 0, 3) == 0;
    *kind = (int)rnd(s, 0, FAST_TRI_OUT_OF_RANGE);
    switch (*kind) {
    case 0: case 1: case 2: { /* random size class, kept inside the world */
        int64_t lim = (int64_t)1 << (rnd(s, 2, w->offset_bits) - 1);
        int64_t margin = ol << (w->scale_log2_step * t->scale);
        for (int i = 0; i < 3; i++) {
            t->e1[i] = rnd(s, -lim, lim - 1);
            t->e2[i] = rnd(s, -lim, lim - 1);
            t->v0[i] = 2 * margin < wmax ? rnd(s, margin, wmax - margin) : rnd(s, 0, wmax);
        }
        break;
    }
    case 3: case 4: /* uniform over the full ranges */
        for (int i = 0; i < 3; i++) {
            t->e1[i] = rnd(s, -ol, ol - 1);
            t->e2[i] = rnd(s, -ol, ol - 1);
            t->v0[i] = rnd(s, 0, wmax);
        }
        break;
    case 5: { /* extremes */
        const int64_t ev[] = {-ol, ol - 1, -ol + 1, 0, 1, -1};
        const int64_t vv[] = {0, wmax, wmax / 2, 1, wmax - 1};
        for (int i = 0; i < 3; i++) {
            t->e1[i] = ev[rnd(s, 0, 5)];
            t->e2[i] = ev[rnd(s, 0, 5)];
            t->v0[i] = rnd(s, 0, 1) ? vv[rnd(s, 0, 4)] : rnd(s, 0, wmax);
        }
        break;
    }
    case 6: /* tiny */
        for (int i = 0; i < 3; i++) {
            t->e1[i] = rnd(s, -2, 2);
            t->e2[i] = rnd(s, -2, 2);
            t->v0[i] = rnd(s, 0, wmax);
        }
        break;
    case 7: case 8: { /* nearly degenerate: e2 = e1 * a / b + a small perturbation */
        int64_t a = rnd(s, -4, 4), b = rnd(s, 1, 4), lim = (int64_t)1 << (rnd(s, 3, w->offset_bits) - 1);
        for (int i = 0; i < 3; i++) {
            t->e1[i] = rnd(s, -lim, lim - 1);
            int64_t e = t->e1[i] * a / b + rnd(s, -1, 1);
            t->e2[i] = e < -ol ? -ol : e > ol - 1 ? ol - 1 : e;
            t->v0[i] = rnd(s, 0, wmax);
        }
        break;
    }
    case 9: case 10: /* huge: offsets near the ends of their range, coarse scale */
        t->scale = (unsigned)rnd(s, 2, 3);
        for (int i = 0; i < 3; i++) {
            t->e1[i] = rnd(s, 0, 1) ? rnd(s, -ol, -ol + 64) : rnd(s, ol - 65, ol - 1);
            t->e2[i] = rnd(s, 0, 1) ? rnd(s, -ol, -ol + 64) : rnd(s, ol - 65, ol - 1);
            t->v0[i] = rnd(s, 0, wmax);
        }
        break;
    default: { /* an input out of range: the reference wraps and flags it */
        for (int i = 0; i < 3; i++) {
            t->e1[i] = rnd(s, -ol, ol - 1);
            t->e2[i] = rnd(s, -ol, ol - 1);
            t->v0[i] = rnd(s, 0, wmax);
        }
        int i = (int)rnd(s, 0, 2);
        switch (rnd(s, 0, 4)) {
        case 0: t->v0[i] = rnd(s, 0, 1) ? -rnd(s, 1, 1000) : wmax + rnd(s, 1, 1000); break;
        case 1: t->e1[i] = rnd(s, 0, 1) ? -ol - rnd(s, 1, 1000) : ol + rnd(s, 0, 1000); break;
        case 2: t->e2[i] = rnd(s, 0, 1) ? INT64_MIN + rnd(s, 0, 9) : INT64_MAX - rnd(s, 0, 9); break;
        case 3: t->v0[i] = (int64_t)(tm3test_rng(s) | 1); break;
        default: t->scale = (unsigned)rnd(s, TM3_NUM_SCALES, 7); break;
        }
    }
    }
}

/* A ray for triangle t over the input range of w: aimed at a point near the
 * triangle (as gen_ray), uniform, exactly through a vertex or edge grid point at
 * an integer t near the Q15 limit or anywhere, tiny (a t that saturates), parallel
 * to the plane (det = 0), or (1 in 16) an input out of range.  wild: t itself is
 * out of range (only the kinds that use it in double). */
static void gen_fast_ray(uint64_t *s, const struct isect_widths *w, const struct isect_tri *t, int wild,
                         struct isect_ray *r, uint32_t id, int *kind)
{
    int64_t wmax = (int64_t)((1ull << w->world_bits) - 1), dl = (int64_t)1 << (w->dir_bits - 1);
    int64_t sc = (int64_t)1 << (w->scale_log2_step * (t->scale & 3));
    memset(r, 0, sizeof *r);
    r->id = id;
    *kind = (int)rnd(s, 0, FAST_RAY_OUT_OF_RANGE);
    if (wild && *kind >= 8 && *kind <= 14) *kind = 6; /* t out of range: no integer arithmetic on it */
    if (*kind <= 5) { /* aimed, from anywhere or from close by */
        double a = -0.1 + 1.2 * tm3test_unit(s), b = -0.1 + 1.2 * tm3test_unit(s), tgt[3], d[3], m = 0, size = 1;
        for (int i = 0; i < 3; i++) {
            tgt[i] = (double)t->v0[i] + (double)sc * (a * (double)t->e1[i] + b * (double)t->e2[i]);
            size = fmax(size, (double)sc * fmax(fabs((double)t->e1[i]), fabs((double)t->e2[i])));
        }
        int near = rnd(s, 0, 2) == 0;
        for (int i = 0; i < 3; i++) {
            double o = near ? tgt[i] + (tm3test_unit(s) * 2 - 1) * 4 * size : (double)rnd(s, 0, wmax);
            r->o[i] = (int64_t)fmin(fmax(o, 0), (double)wmax);
            d[i] = tgt[i] - (double)r->o[i];
            m = fmax(m, fabs(d[i]));
        }
        for (int i = 0; i < 3; i++) r->d[i] = m > 0 ? (int64_t)lround(d[i] / m * (double)(dl - 1)) : (i == 0);
    } else if (*kind <= 7) { /* uniform */
        for (int i = 0; i < 3; i++) {
            r->o[i] = rnd(s, 0, wmax);
            r->d[i] = rnd(s, -dl, dl - 1);
        }
    } else if (*kind <= 10) { /* exactly through V0, V1, V2, V0 + E1 + E2 or an edge's midpoint */
        int64_t P[3], k = rnd(s, 0, 1) ? rnd(s, 32760, 32776) : rnd(s, 1, 40000);
        int which = (int)rnd(s, 0, 5);
        int64_t dm = (int64_t)1 << rnd(s, 0, w->dir_bits - 1);
        for (int i = 0; i < 3; i++) {
            int64_t E1 = t->e1[i] * sc, E2 = t->e2[i] * sc;
            P[i] = t->v0[i] + (which == 1 ? E1 : which == 2 ? E2 : which == 3 ? E1 + E2
                               : which == 4 ? E1 / 2 : which == 5 ? (E1 + E2) / 2 : 0);
            r->d[i] = rnd(s, -dm, dm - 1);
            if (r->d[i] < -dl) r->d[i] = -dl;
            if (r->d[i] > dl - 1) r->d[i] = dl - 1;
        }
        for (int tries = 0; tries < 20; tries++) { /* shorten until the origin is in the world */
            int inside = 1;
            for (int i = 0; i < 3; i++) {
                r->o[i] = P[i] - k * r->d[i];
                inside &= r->o[i] >= 0 && r->o[i] <= wmax;
            }
            if (inside) break;
            k = k / 2 + 1;
        }
    } else if (*kind <= 12) { /* tiny direction at the triangle: t beyond Q15 saturates */
        for (int i = 0; i < 3; i++) {
            r->o[i] = rnd(s, 0, wmax);
            int64_t tgt = t->v0[i] + sc * (t->e1[i] + t->e2[i]) / 3;
            r->d[i] = tgt > r->o[i] ? rnd(s, 0, 3) : -rnd(s, 0, 3);
        }
    } else if (*kind <= 14) { /* in the plane of e1 and e2: det = 0 */
        int64_t a = rnd(s, -1, 1), b = rnd(s, -1, 1);
        for (int i = 0; i < 3; i++) {
            int64_t d = a * t->e1[i] + b * t->e2[i];
            r->d[i] = d < -dl ? -dl : d > dl - 1 ? dl - 1 : d;
            r->o[i] = rnd(s, 0, wmax);
        }
    } else { /* an input out of range */
        for (int i = 0; i < 3; i++) {
            r->o[i] = rnd(s, 0, wmax);
            r->d[i] = rnd(s, -dl, dl - 1);
        }
        int i = (int)rnd(s, 0, 2);
        if (rnd(s, 0, 1)) r->o[i] = rnd(s, 0, 1) ? -rnd(s, 1, 1000) : wmax + rnd(s, 1, 1 << 20);
        else r->d[i] = rnd(s, 0, 1) ? -dl - rnd(s, 1, 1000) : (int64_t)(tm3test_rng(s) >> 1);
    }
}

TM3_TEST(isect_fast_matches_ref)
{
    /* isect_fast_test equals isect_fixed_ref in every field, ovf included, and
     * gives equal statistics, on 1.8 M fixed-seed tests: each triangle prepared
     * once and tested against 3 prepared rays, over every divider width and the
     * other width sets of fast_width_set, every kind of gen_fast_tri and
     * gen_fast_ray. */
    const uint32_t ntri = 600000;
    struct isect_fast f[FAST_WIDTH_SETS];
    for (unsigned k = 0; k < FAST_WIDTH_SETS; k++) {
        struct isect_widths w = fast_width_set(k);
        char err[128];
        CHECK(isect_widths_check(&w, err, sizeof err) == 0);
        isect_fast_init(&f[k], &w);
        CHECK_EQ_U64(f[k].covered, k < FAST_WIDTH_SETS - 2); /* the two narrowed sets are not covered */
    }
    struct isect_stats sf = {0}, sr = {0};
    uint64_t seed = 12, n = 0, fast = 0, slow = 0, hits = 0, quad_hits = 0, sat = 0, ovf_reg = 0, exact_ray_hits = 0;
    uint64_t per_set[FAST_WIDTH_SETS] = {0}, hits_set[FAST_WIDTH_SETS] = {0};
    for (uint32_t k = 0; k < ntri; k++) {
        unsigned ws = (unsigned)rnd(&seed, 0, FAST_WIDTH_SETS - 1);
        const struct isect_widths *w = &f[ws].w;
        struct isect_tri tri;
        struct isect_fast_tri ft;
        int tkind;
        gen_fast_tri(&seed, w, &tri, k, &tkind);
        isect_fast_tri_prepare(&f[ws], &tri, &ft);
        CHECK_EQ_U64(ft.slow, !f[ws].covered || tkind == FAST_TRI_OUT_OF_RANGE);
        struct isect_fast_ray fr3[ISECT_RAYS_PER_TRI];
        struct isect_result a3[ISECT_RAYS_PER_TRI];
        for (int j = 0; j < ISECT_RAYS_PER_TRI; j++, n++) {
            struct isect_ray ray;
            struct isect_fast_ray fr;
            struct isect_result a, b;
            int rkind;
            gen_fast_ray(&seed, w, &tri, tkind == FAST_TRI_OUT_OF_RANGE, &ray, (uint32_t)n, &rkind);
            isect_fast_ray_prepare(&f[ws], &ray, &fr);
            fr3[j] = fr;
            if (rkind == FAST_RAY_OUT_OF_RANGE) CHECK(fr.slow);
            isect_fast_test(&f[ws], &ft, &fr, &a);
            a3[j] = a;
            isect_fixed_ref(w, &tri, &ray, &b);
            check_same(&a, &b, "fast vs ref", n);
            isect_stats_add(&sf, &a);
            isect_stats_add(&sr, &b);
            int path_fast = !ft.slow && !fr.slow;
            fast += path_fast;
            slow += !path_fast;
            per_set[ws]++;
            hits_set[ws] += b.hit;
            hits += b.hit;
            quad_hits += b.hit && tri.quad;
            sat += (b.ovf & ISECT_OV(ISECT_R_QUOT)) != 0;
            ovf_reg += (b.ovf & ~ISECT_OV(ISECT_R_QUOT)) != 0;
            exact_ray_hits += b.hit && rkind >= 8 && rkind <= 10 && path_fast;
            if (path_fast) CHECK_EQ_U64(b.ovf & ~ISECT_OV(ISECT_R_QUOT), 0); /* the proof: no register wraps */
        }
        /* the three-ray form the chip uses gives the same three results */
        struct isect_result g3[ISECT_RAYS_PER_TRI];
        isect_fast_test3(&f[ws], &ft, fr3, g3);
        for (int j = 0; j < ISECT_RAYS_PER_TRI; j++) check_same(&g3[j], &a3[j], "fast3 vs fast", n - 3 + (uint64_t)j);
    }
    CHECK(memcmp(&sf, &sr, sizeof sf) == 0);
    printf("fast vs ref: %" PRIu64 " tests bit for bit (%" PRIu64 " on the fast path, %" PRIu64
           " by the reference); hits %" PRIu64 " (quads %" PRIu64 ", exact grid points %" PRIu64
           "), det==0 %" PRIu64 ", t saturated %" PRIu64 ", a register or input flagged %" PRIu64 "\n",
           n, fast, slow, hits, quad_hits, exact_ray_hits, sr.det_zero, sat, ovf_reg);
    CHECK(n >= 1000000);
    for (unsigned k = 0; k < FAST_WIDTH_SETS; k++) {
        CHECK(per_set[k] > n / FAST_WIDTH_SETS / 2);
        CHECK(hits_set[k] > per_set[k] / 20);
    }
    CHECK(fast > n * 3 / 4);
    CHECK(slow > n / 20);
    CHECK(sat > 1000);
    CHECK(ovf_reg > 1000);
    CHECK(quad_hits > 1000);
    CHECK(exact_ray_hits > 1000);
    CHECK(sr.det_zero > 1000);
}

/* The fast-path state of every width set of fast_width_set. */
static void fast_sets_init(struct isect_fast f[FAST_WIDTH_SETS])
{
    for (unsigned k = 0; k < FAST_WIDTH_SETS; k++) {
        struct isect_widths w = fast_width_set(k);
        isect_fast_init(&f[k], &w);
    }
}

/* A group for the fused-form tests: a random width set (returned), a first record
 * tri0 with id, and three rays aimed at it (ids 3g ..), prepared. */
static unsigned gen_fast_group(uint64_t *s, const struct isect_fast f[FAST_WIDTH_SETS], uint32_t g, uint32_t id,
                               struct isect_tri *tri0, struct isect_ray rays[ISECT_RAYS_PER_TRI],
                               struct isect_fast_ray fr[ISECT_RAYS_PER_TRI])
{
    unsigned ws = (unsigned)rnd(s, 0, FAST_WIDTH_SETS - 1);
    int tkind, rkind;
    gen_fast_tri(s, &f[ws].w, tri0, id, &tkind);
    for (int j = 0; j < ISECT_RAYS_PER_TRI; j++) {
        gen_fast_ray(s, &f[ws].w, tri0, tkind == FAST_TRI_OUT_OF_RANGE, &rays[j], (uint32_t)(3 * g + j), &rkind);
        isect_fast_ray_prepare(&f[ws], &rays[j], &fr[j]);
    }
    return ws;
}

/* A record for the nearest-form test: the group's first record tri0 again (a tie),
 * shifted by a whole multiple of one ray's direction (a hit at t + k on that ray),
 * nudged by a unit or two (t within a quotient step or so of tri0's), or a fresh
 * one from gen_fast_tri (mostly misses, some out of range). */
static void gen_near_tri(uint64_t *s, const struct isect_widths *w, const struct isect_tri *tri0,
                         const struct isect_ray rays[ISECT_RAYS_PER_TRI], struct isect_tri *t, uint32_t id)
{
    int kind = (int)rnd(s, 0, 5), tkind;
    if (kind == 0) {
        gen_fast_tri(s, w, t, id, &tkind);
        return;
    }
    *t = *tri0;
    t->id = id;
    const int64_t *d = rays[rnd(s, 0, ISECT_RAYS_PER_TRI - 1)].d;
    int64_t k = kind == 1 ? 0 : kind <= 3 ? rnd(s, -3, 3) : 0;
    for (int i = 0; i < 3; i++) {
        int64_t nudge = kind >= 4 ? rnd(s, -2, 2) : 0;
        /* in two's complement, wrapping: a ray far out of range gives a vertex far out too */
        t->v0[i] = (int64_t)((uint64_t)tri0->v0[i] + (uint64_t)k * (uint64_t)d[i] + (uint64_t)nudge);
    }
}

TM3_TEST(isect_fast_nearest_matches_ref)
{
    /* isect_fast_nearest3 leaves the three nearest units and the statistics exactly
     * as isect_fixed_ref + isect_nearest_update + isect_stats_add do, compared after
     * every record, on >= 10^6 fixed-seed tests over every width set of
     * fast_width_set: groups of 3 rays aimed at a first record, then records that tie
     * with it, lie a whole t behind or before it, sit within a quotient step of it, or
     * are random (misses, saturated t, det = 0 and out-of-range inputs included). */
    const uint32_t groups = 30000, per_group = 12;
    struct isect_fast f[FAST_WIDTH_SETS];
    fast_sets_init(f);
    uint64_t seed = 31, n = 0, ties = 0, farther = 0, nearer = 0, first = 0, sat_kept = 0, fast_tests = 0;
    uint64_t per_set[FAST_WIDTH_SETS] = {0};
    struct isect_stats sf = {0}, sr = {0};
    for (uint32_t g = 0; g < groups; g++) {
        struct isect_tri tri0;
        struct isect_ray rays[ISECT_RAYS_PER_TRI];
        struct isect_fast_ray fr[ISECT_RAYS_PER_TRI];
        unsigned ws = gen_fast_group(&seed, f, g, g * per_group, &tri0, rays, fr);
        const struct isect_widths *w = &f[ws].w;
        struct isect_nearest nf[ISECT_RAYS_PER_TRI], nr[ISECT_RAYS_PER_TRI];
        for (int j = 0; j < ISECT_RAYS_PER_TRI; j++) {
            isect_nearest_reset(&nf[j]);
            isect_nearest_reset(&nr[j]);
        }
        for (uint32_t k = 0; k < per_group; k++) {
            struct isect_tri tri;
            struct isect_fast_tri ft;
            if (k == 0) tri = tri0;
            else gen_near_tri(&seed, w, &tri0, rays, &tri, g * per_group + k);
            isect_fast_tri_prepare(&f[ws], &tri, &ft);
            for (int j = 0; j < ISECT_RAYS_PER_TRI; j++, n++) {
                struct isect_result b;
                isect_fixed_ref(w, &tri, &rays[j], &b);
                if (b.hit) {
                    if (!nr[j].valid) first++;
                    else if (b.t == nr[j].t) ties++;
                    else if (b.t > nr[j].t) farther++;
                    else nearer++;
                    sat_kept += nr[j].valid && (b.ovf & ISECT_OV(ISECT_R_QUOT));
                }
                fast_tests += !ft.slow && !fr[j].slow;
                isect_nearest_update(&nr[j], &b);
                isect_stats_add(&sr, &b);
            }
            per_set[ws] += ISECT_RAYS_PER_TRI;
            isect_fast_nearest3(&f[ws], &ft, fr, nf, &sf);
            for (int j = 0; j < ISECT_RAYS_PER_TRI; j++)
                if (memcmp(&nf[j], &nr[j], sizeof nf[j]) != 0)
                    TM3_FAIL("nearest3 vs ref: group %u record %u ray %d: valid %u/%u tri %u/%u t %u/%u u %u/%u v %u/%u",
                             g, k, j, nf[j].valid, nr[j].valid, nf[j].tri_id, nr[j].tri_id, nf[j].t, nr[j].t, nf[j].u,
                             nr[j].u, nf[j].v, nr[j].v);
            if (memcmp(&sf, &sr, sizeof sf) != 0) TM3_FAIL("nearest3 vs ref: statistics differ at group %u record %u", g, k);
        }
    }
    printf("nearest3 vs ref: %" PRIu64 " tests (%" PRIu64 " on the fast path), hits %" PRIu64 ": first %" PRIu64
           ", nearer %" PRIu64 ", equal t %" PRIu64 ", farther %" PRIu64 ", saturated with one kept %" PRIu64
           "; det==0 %" PRIu64 ", flagged %" PRIu64 "\n",
           n, fast_tests, sr.hits, first, nearer, ties, farther, sat_kept, sr.det_zero, sr.overflowed);
    CHECK(n >= 1000000);
    CHECK(fast_tests > n / 2);
    for (unsigned k = 0; k < FAST_WIDTH_SETS; k++) CHECK(per_set[k] > n / FAST_WIDTH_SETS / 2);
    CHECK(first > 10000);
    CHECK(nearer > 10000);
    CHECK(ties > 10000);
    CHECK(farther > 10000);
    CHECK(sat_kept > 1000);
    CHECK(sr.det_zero > 1000);
}

/* 1 if x fits a 16-bit signed field. */
static int fits16(int64_t x) { return x >= INT16_MIN && x <= INT16_MAX; }

TM3_TEST(isect_fast_box3_matches_ref)
{
    /* isect_fast_box3 leaves the counters, the per-ray hit counts and the smallest
     * entered t exactly as isect_fixed_ref + isect_stats_add + isect_quad_entered do
     * (the box logic of role_isect before isect_fast_box3), compared after every
     * quad, on >= 10^6 fixed-seed tests over every width set of fast_width_set:
     * boxes of 6 quads from gen_near_tri around a first quad (ties, whole t
     * before or behind, within a quotient step, random ones), and refuses, changing
     * nothing, a record that is not a quad or an offset or direction beyond 16 bits. */
    const uint32_t groups = 68000;
    struct isect_fast f[FAST_WIDTH_SETS];
    fast_sets_init(f);
    uint64_t seed = 53, n = 0, fast_tests = 0, lowered = 0, kept = 0, exits = 0, refused = 0, sat_lowered = 0;
    struct isect_stats sf = {0}, sr = {0};
    for (uint32_t g = 0; g < groups; g++) {
        struct isect_tri q0;
        struct isect_ray rays[ISECT_RAYS_PER_TRI];
        struct isect_fast_ray fr[ISECT_RAYS_PER_TRI];
        unsigned ws = gen_fast_group(&seed, f, g, g * TM3_HIER_BOX_QUADS, &q0, rays, fr);
        const struct isect_widths *w = &f[ws].w;
        q0.quad = 1;
        unsigned hf[ISECT_RAYS_PER_TRI] = {0}, hr[ISECT_RAYS_PER_TRI] = {0};
        uint32_t tf[ISECT_RAYS_PER_TRI] = {UINT32_MAX, UINT32_MAX, UINT32_MAX};
        uint32_t tr[ISECT_RAYS_PER_TRI] = {UINT32_MAX, UINT32_MAX, UINT32_MAX};
        for (uint32_t k = 0; k < TM3_HIER_BOX_QUADS; k++) {
            struct isect_tri q;
            struct isect_fast_tri fq;
            if (k == 0) q = q0;
            else gen_near_tri(&seed, w, &q0, rays, &q, g * TM3_HIER_BOX_QUADS + k);
            if (rnd(&seed, 0, 49)) q.quad = 1; /* 1 in 50 a triangle record: refused */
            isect_fast_tri_prepare(&f[ws], &q, &fq);
            int in16 = q.quad;
            for (int i = 0; i < 3; i++) {
                in16 &= fits16(q.e1[i]) & fits16(q.e2[i]);
                for (int j = 0; j < ISECT_RAYS_PER_TRI; j++) in16 &= fits16(rays[j].d[i]);
            }
            struct isect_stats before = sf;
            int rc = isect_fast_box3(&f[ws], &fq, fr, hf, tf, &sf);
            CHECK_EQ_U64(rc, in16 ? 0 : (uint64_t)-1);
            if (rc != 0) {
                refused++;
                CHECK(memcmp(&before, &sf, sizeof sf) == 0);
                continue;
            }
            struct tm3_tri tt = {.quad = 1};
            for (int i = 0; i < 3; i++) {
                tt.e1[i] = (int16_t)q.e1[i];
                tt.e2[i] = (int16_t)q.e2[i];
            }
            for (int j = 0; j < ISECT_RAYS_PER_TRI; j++, n++) {
                struct isect_result b;
                isect_fixed_ref(w, &q, &rays[j], &b);
                isect_stats_add(&sr, &b);
                fast_tests += !fq.slow && !fr[j].slow;
                if (!b.hit) continue;
                hr[j]++;
                struct tm3_ray tr16 = {.id = rays[j].id};
                for (int i = 0; i < 3; i++) tr16.d[i] = (int16_t)rays[j].d[i];
                if (!isect_quad_entered(&tt, &tr16)) {
                    exits++;
                } else if (b.t < tr[j]) {
                    tr[j] = b.t;
                    lowered++;
                    sat_lowered += (b.ovf & ISECT_OV(ISECT_R_QUOT)) != 0;
                } else {
                    kept++;
                }
            }
            if (memcmp(hf, hr, sizeof hf) != 0 || memcmp(tf, tr, sizeof tf) != 0)
                TM3_FAIL("box3 vs ref: group %u quad %u: hits %u %u %u / %u %u %u, tmin %u %u %u / %u %u %u", g, k,
                         hf[0], hf[1], hf[2], hr[0], hr[1], hr[2], tf[0], tf[1], tf[2], tr[0], tr[1], tr[2]);
            if (memcmp(&sf, &sr, sizeof sf) != 0) TM3_FAIL("box3 vs ref: statistics differ at group %u quad %u", g, k);
        }
    }
    printf("box3 vs ref: %" PRIu64 " tests (%" PRIu64 " on the fast path), hits %" PRIu64 ": lowered tmin %" PRIu64
           " (saturated %" PRIu64 "), entered but not nearer %" PRIu64 ", exit faces %" PRIu64 "; %" PRIu64
           " records refused; det==0 %" PRIu64 "\n",
           n, fast_tests, sr.hits, lowered, sat_lowered, kept, exits, refused, sr.det_zero);
    CHECK(n >= 1000000);
    CHECK(fast_tests > n / 2);
    CHECK(lowered > 10000);
    CHECK(kept > 10000);
    CHECK(exits > 10000);
    CHECK(sat_lowered > 100);
    CHECK(refused > 1000);
    CHECK(sr.det_zero > 1000);
}

TM3_TEST(isect_fast_tri_unpack_matches)
{
    /* isect_fast_tri_unpack gives, field for field, what tm3_tri_unpack +
     * isect_tri_from_scene + isect_fast_tri_prepare give, for random and extreme
     * records under every width set of fast_width_set (records that fit the input
     * widths and ones that do not), and refuses exactly the records tm3_tri_unpack
     * refuses (reserved bits set). */
    struct isect_fast f[FAST_WIDTH_SETS];
    unsigned fit_sets = 0;
    fast_sets_init(f);
    for (unsigned k = 0; k < FAST_WIDTH_SETS; k++) fit_sets += f[k].records_fit;
    CHECK(fit_sets >= 2 && fit_sets < FAST_WIDTH_SETS);
    uint64_t seed = 77, refused = 0, slow = 0, fast = 0;
    const uint64_t ext[] = {0, ~0ull, 0x5555555555555555ull, 0xaaaaaaaaaaaaaaaaull, 1ull << 63, (1ull << 59) - 1,
                            (1ull << 60) - 1, 0x8000800080008000ull};
    for (uint32_t i = 0; i < 400000; i++) {
        struct tm3_tri_rec rec;
        for (unsigned j = 0; j < TM3_TRI_WORDS; j++) rec.w[j] = rnd(&seed, 0, 3) ? tm3test_rng(&seed) : ext[rnd(&seed, 0, 7)];
        if (rnd(&seed, 0, 1)) { /* most records are valid: clear the reserved bits */
            rec.w[0] &= (1ull << 59) - 1;
            rec.w[1] &= (1ull << 60) - 1;
        }
        unsigned ws = (unsigned)rnd(&seed, 0, FAST_WIDTH_SETS - 1);
        struct tm3_tri t;
        int rc = tm3_tri_unpack(&rec, &t);
        struct isect_fast_tri a, b;
        memset(&a, 0, sizeof a);
        memset(&b, 0, sizeof b);
        int rc2 = isect_fast_tri_unpack(&f[ws], &rec, i, &b);
        CHECK_EQ_U64(rc2, rc);
        if (rc != 0) {
            refused++;
            continue;
        }
        struct isect_tri it;
        isect_tri_from_scene(&t, i, &it);
        isect_fast_tri_prepare(&f[ws], &it, &a);
        if (memcmp(a.v0, b.v0, sizeof a.v0) || memcmp(a.e1, b.e1, sizeof a.e1) || memcmp(a.e2, b.e2, sizeof a.e2) ||
            memcmp(a.n, b.n, sizeof a.n) || a.tri_mask != b.tri_mask || a.scale != b.scale || a.shift != b.shift ||
            a.id != b.id || a.quad != b.quad || a.slow != b.slow || a.in16 != b.in16)
            TM3_FAIL("record %u (width set %u): isect_fast_tri_unpack differs from unpack + prepare", i, ws);
        slow += a.slow;
        fast += !a.slow;
    }
    printf("fast unpack: %" PRIu64 " records as unpack + prepare (%" PRIu64 " fast, %" PRIu64 " slow), %" PRIu64
           " refused as by tm3_tri_unpack\n", fast + slow, fast, slow, refused);
    CHECK(refused > 100000);
    CHECK(fast > 100000);
    CHECK(slow > 10000);
}

TM3_TEST(isect_fast_coverage)
{
    /* Which width sets and inputs take the fast path, and hand-made cases at its
     * edges: t exactly at the Q15 limit and one step beyond, u and v exactly 0
     * and 1 (a quad's far corner), det = 0, and the reference's own saturation
     * test case. */
    struct isect_fast f;
    struct isect_widths w = isect_widths_default();
    isect_fast_init(&f, &w);
    CHECK(f.covered);
    for (unsigned b = ISECT_DIV_CYCLES_MIN; b <= ISECT_DIV_CYCLES; b++) {
        struct isect_widths wd = isect_widths_divider(b);
        isect_fast_init(&f, &wd);
        CHECK(f.covered);
    }
    /* derive() caps a 32-bit world's u numerator at 64 bits: not overflow-free */
    struct isect_widths w32 = w;
    w32.world_bits = 32;
    w32 = isect_widths_derive(&w32);
    isect_fast_init(&f, &w32);
    CHECK(!f.covered);
    struct isect_widths nq = w;
    nq.q_bits = 45; /* one bit short */
    isect_fast_init(&f, &nq);
    CHECK(!f.covered);
    struct isect_widths bad = w;
    bad.t_frac_bits = 17; /* refused by isect_widths_check */
    isect_fast_init(&f, &bad);
    CHECK(!f.covered);

    isect_fast_init(&f, &w);
    const int64_t M = TM3_WORLD_MAX, c = 1 << 26;
    struct isect_tri tri = {.v0 = {c, c, 1000}, .e1 = {30000, 0, 0}, .e2 = {0, 30000, 0}, .scale = 0, .quad = 1};
    struct isect_fast_tri ft;
    isect_fast_tri_prepare(&f, &tri, &ft);
    CHECK(!ft.slow);
    struct {
        int64_t p[3], d[3], k; /* o = p - k d */
        int hit, sat;
        uint32_t t;
    } cs[] = {
        {{c + 100, c + 100, 1000}, {0, 0, -1}, 32767, 1, 0, 32767u << 16},  /* t = 32767: the largest */
        {{c + 100, c + 100, 1000}, {0, 0, -1}, 32768, 1, 1, 0x7fffffffu},   /* t = 32768: saturates */
        {{c + 100, c + 100, 1000}, {0, 0, 1}, 500, 1, 0, 500u << 16},       /* from below: det < 0 */
        {{c, c, 1000}, {3, -2, -32767}, 1000, 1, 0, 1000u << 16},           /* V0: u = v = 0 */
        {{c + 30000, c + 30000, 1000}, {0, 7, -32767}, 7, 1, 0, 7u << 16},  /* the quad's far corner */
        {{c + 30001, c + 100, 1000}, {0, 0, -32767}, 7, 0, 0, 0},           /* just outside */
        {{c + 100, c + 100, 1000}, {32767, -5, 0}, 3, 0, 0, 0},             /* in the plane: det = 0 */
    };
    for (size_t k = 0; k < sizeof cs / sizeof cs[0]; k++) {
        struct isect_ray ray = ray_through(cs[k].p, cs[k].d, cs[k].k, (uint32_t)k);
        struct isect_fast_ray fr;
        struct isect_result a, b;
        isect_fast_ray_prepare(&f, &ray, &fr);
        CHECK(!fr.slow);
        isect_fast_test(&f, &ft, &fr, &a);
        isect_fixed_ref(&w, &tri, &ray, &b);
        check_same(&a, &b, "fast edge case", k);
        if (a.hit != cs[k].hit || ((a.ovf & ISECT_OV(ISECT_R_QUOT)) != 0) != cs[k].sat || a.t != cs[k].t)
            TM3_FAIL("case %zu: hit %u t 0x%x ovf 0x%x", k, a.hit, a.t, a.ovf);
        if (k == 4) CHECK(a.u == 1u << 30 && a.v == 1u << 30);
        if (k == 3) CHECK(a.u == 0 && a.v == 0);
        if (k == 6) CHECK(a.det_zero);
    }
    /* out-of-range inputs go to the reference, which wraps and flags them */
    struct isect_tri wide = tri;
    wide.e1[0] = 40000;
    isect_fast_tri_prepare(&f, &wide, &ft);
    CHECK(ft.slow);
    struct isect_ray ray = ray_through(cs[0].p, cs[0].d, 100, 0), far = ray;
    far.o[1] = M + 1;
    struct isect_fast_ray fr;
    struct isect_result a, b;
    isect_fast_ray_prepare(&f, &ray, &fr);
    isect_fast_test(&f, &ft, &fr, &a);
    isect_fixed_ref(&w, &wide, &ray, &b);
    check_same(&a, &b, "wide offset", 0);
    CHECK(a.ovf & ISECT_OV(ISECT_R_INPUT));
    isect_fast_tri_prepare(&f, &tri, &ft);
    isect_fast_ray_prepare(&f, &far, &fr);
    CHECK(fr.slow);
    isect_fast_test(&f, &ft, &fr, &a);
    isect_fixed_ref(&w, &tri, &far, &b);
    check_same(&a, &b, "far origin", 0);
    CHECK(a.ovf & ISECT_OV(ISECT_R_INPUT));
    /* the same answer with a width set the fast path does not cover */
    isect_fast_init(&f, &nq);
    isect_fast_tri_prepare(&f, &tri, &ft);
    isect_fast_ray_prepare(&f, &ray, &fr);
    CHECK(ft.slow && fr.slow);
    isect_fast_test(&f, &ft, &fr, &a);
    isect_fixed_ref(&nq, &tri, &ray, &b);
    check_same(&a, &b, "narrow Q", 0);
}

TM3_TEST(scene_formats_roundtrip)
{
    uint64_t seed = 7;
    uint8_t buf[TM3_TRI_BYTES];
    for (int k = 0; k < 100000; k++) {
        struct tm3_tri t, u;
        for (int i = 0; i < 3; i++) {
            t.v0[i] = (uint32_t)rnd(&seed, 0, TM3_WORLD_MAX);
            t.e1[i] = (int16_t)rnd(&seed, -32768, 32767);
            t.e2[i] = (int16_t)rnd(&seed, -32768, 32767);
        }
        t.scale = (uint8_t)rnd(&seed, 0, 3);
        t.quad = (uint8_t)rnd(&seed, 0, 1);
        struct tm3_tri_rec r, r2;
        CHECK(tm3_tri_pack(&t, &r) == 0);
        tm3_words_store(buf, r.w, 3);
        tm3_words_load(buf, r2.w, 3);
        CHECK(tm3_tri_unpack(&r2, &u) == 0);
        CHECK(memcmp(t.v0, u.v0, sizeof t.v0) == 0 && memcmp(t.e1, u.e1, sizeof t.e1) == 0 &&
              memcmp(t.e2, u.e2, sizeof t.e2) == 0 && t.scale == u.scale && t.quad == u.quad);
        struct tm3_ray ry = {.id = (uint32_t)tm3test_rng(&seed)}, ry2;
        for (int i = 0; i < 3; i++) {
            ry.o[i] = (uint32_t)rnd(&seed, 0, TM3_WORLD_MAX);
            ry.d[i] = (int16_t)rnd(&seed, -32768, 32767);
        }
        struct tm3_ray_rec rr;
        CHECK(tm3_ray_pack(&ry, &rr) == 0);
        CHECK(tm3_ray_unpack(&rr, &ry2) == 0);
        CHECK(memcmp(ry.o, ry2.o, sizeof ry.o) == 0 && memcmp(ry.d, ry2.d, sizeof ry.d) == 0 && ry.id == ry2.id);
    }
    /* byte order: v0.x = 0x0123456 lands in bytes 0..3 of word 0, little-endian */
    struct tm3_tri t = {.v0 = {0x0123456, 0, 0}, .scale = 3};
    struct tm3_tri_rec r;
    CHECK(tm3_tri_pack(&t, &r) == 0);
    tm3_words_store(buf, r.w, 3);
    CHECK_EQ_U64(buf[0], 0x56);
    CHECK_EQ_U64(buf[1], 0x34);
    CHECK_EQ_U64(buf[2], 0x12);
    CHECK_EQ_U64(buf[7], 0x03); /* scale at bits 56..57 */
    t.v0[1] = TM3_WORLD_MAX + 1;
    CHECK(tm3_tri_pack(&t, &r) == -1);
    t.v0[1] = 0;
    t.scale = 4;
    CHECK(tm3_tri_pack(&t, &r) == -1);
    /* header */
    struct tm3_scene_hdr h = {TM3_SCENE_MAGIC, TM3_SCENE_VERSION, TM3_TRI_BYTES, TM3_SCENE_MAX_TRIS,
                              TM3_SCENE_TRI_BASE, 0}, h2;
    uint64_t hw[3];
    tm3_scene_hdr_pack(&h, hw);
    CHECK(tm3_scene_hdr_unpack(hw, &h2) == 0);
    CHECK_EQ_U64(h2.tri_count, TM3_SCENE_MAX_TRIS);
    h.tri_count++;
    tm3_scene_hdr_pack(&h, hw);
    CHECK(tm3_scene_hdr_unpack(hw, &h2) == -1); /* would run past the SRAM */
}

/* ---- mesh loader and compiler ------------------------------------------------------ */

static const char obj_text[] =
    "# two quads and a triangle\n"
    "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
    "v 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1\n"
    "f 1 2 3 4\nf 5 6 7 8\nf 1 2 6\n";

/* Every compiled triangle must decode to its mesh triangle within max_quant_error. */
static void check_decodes(const struct mesh *m, const struct scene_image *img)
{
    struct isect_widths w = isect_widths_default();
    for (uint32_t t = 0; t < m->ntris; t++) {
        struct tm3_tri_rec rec;
        struct tm3_tri tr;
        struct isect_tri it = {0};
        double v[3][3], x[3][3];
        tm3_words_load(img->sram + tm3_tri_addr(t), rec.w, 3);
        CHECK(tm3_tri_unpack(&rec, &tr) == 0);
        isect_tri_from_scene(&tr, t, &it);
        isect_tri_dequantise(&w, &it, v);
        for (int j = 0; j < 3; j++) {
            double p[3] = {m->verts[m->tris[t][j]][0], m->verts[m->tris[t][j]][1], m->verts[m->tris[t][j]][2]};
            scene_to_world(&img->world, p, x[j]);
        }
        int found = 0; /* one of the three cyclic rotations matches */
        for (int r = 0; r < 3 && !found; r++) {
            int ok = 1;
            for (int j = 0; j < 3; j++) {
                double d = 0;
                for (int k = 0; k < 3; k++) d += pow(v[j][k] - x[(j + r) % 3][k], 2);
                ok &= sqrt(d) <= img->stats.max_quant_error + 1e-6;
            }
            found = ok;
        }
        if (!found) TM3_FAIL("triangle %u does not decode to its mesh triangle", t);
    }
}

TM3_TEST(mesh_load_obj)
{
    char path[512], err[512];
    snprintf(path, sizeof path, "%s/quads.obj", tm3test_tmpdir());
    tm3test_write_file(path, obj_text, strlen(obj_text));
    struct mesh m;
    int rc = mesh_load(path, &m, err, sizeof err);
    if (rc != MESH_OK) TM3_FAIL("mesh_load: %s", err);
    CHECK_EQ_U64(m.ntris, 5);
    struct scene_image img;
    rc = scene_compile(&m, NULL, &img, err, sizeof err);
    if (rc != SCENE_OK) TM3_FAIL("scene_compile: %s", err);
    CHECK_EQ_U64(img.stats.triangles, 5);
    CHECK_EQ_U64(img.stats.sram_bytes, 24 + 5 * 24);
    CHECK_EQ_U64(img.len, img.stats.sram_bytes);
    /* unit edges span the whole box: 32767 x 4096 world units at fill 1 -> scale x4096 */
    CHECK_EQ_U64(img.stats.scale_hist[3], 5);
    CHECK(img.stats.max_quant_error <= 0.5 * sqrt(3.0) * 4096 + 1);
    check_decodes(&m, &img);
    uint64_t hw[3];
    struct tm3_scene_hdr h;
    tm3_words_load(img.sram, hw, 3);
    CHECK(tm3_scene_hdr_unpack(hw, &h) == 0);
    CHECK_EQ_U64(h.tri_count, 5);

    /* end to end: a ray from above (the world reaches 1 scene unit past the box
     * centre) hits the z = 1 quad, the nearer one, 0.4 units away */
    double o[3] = {0.3, 0.6, 1.4}, d[3] = {0, 0, -1};
    struct tm3_ray fr;
    CHECK(scene_ray_to_fixed(&img.world, o, d, 42, &fr) == 0);
    CHECK_EQ_U64((uint16_t)fr.d[2], (uint16_t)-32767);
    struct isect_ray rays[3];
    for (int k = 0; k < 3; k++) isect_ray_from_scene(&fr, &rays[k]);
    struct isect_widths w = isect_widths_default();
    struct isect_nearest near[3];
    uint64_t cycles;
    CHECK(isect_group_run(&w, img.sram, img.len, 0, h.tri_count, rays, near, NULL, &cycles) == 0);
    CHECK(near[0].valid);
    CHECK(near[0].tri_id == 2 || near[0].tri_id == 3); /* the quad at z = 1 */
    double t_world = near[0].t / 65536.0 * 32767.0;     /* distance, world units */
    CHECK(fabs(t_world / img.world.scale - 0.4) < 1e-4);
    scene_image_free(&img);
    mesh_free(&m);
}

TM3_TEST(mesh_load_ply)
{
    static const char ply[] =
        "ply\nformat ascii 1.0\nelement vertex 4\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
        "0 0 0 255 0 0\n10 0 0 255 0 0\n10 10 0 0 0 255\n0 10 5 0 0 255\n"
        "3 0 1 2\n3 0 2 3\n";
    char path[512], err[512];
    snprintf(path, sizeof path, "%s/two.ply", tm3test_tmpdir());
    tm3test_write_file(path, ply, strlen(ply));
    struct mesh m;
    int rc = mesh_load(path, &m, err, sizeof err);
    if (rc != MESH_OK) TM3_FAIL("mesh_load: %s", err);
    CHECK_EQ_U64(m.ntris, 2);
    CHECK(m.colors != NULL);
    CHECK(m.colors[0][0] > 0.6f); /* two red vertices of three */
    struct scene_image img;
    rc = scene_compile(&m, NULL, &img, err, sizeof err);
    if (rc != SCENE_OK) TM3_FAIL("scene_compile: %s", err);
    CHECK_EQ_U64(img.stats.triangles, 2);
    check_decodes(&m, &img);
    scene_image_free(&img);
    mesh_free(&m);
}

TM3_TEST(mesh_missing_file)
{
    char path[512], err[512];
    snprintf(path, sizeof path, "%s/no-such-mesh.obj", tm3test_tmpdir());
    struct mesh m;
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_E_OPEN);
    CHECK_STR_CONTAINS(err, path);
    CHECK_STR_CONTAINS(err, "No such file");
    CHECK_EQ_U64(mesh_load(tm3test_tmpdir(), &m, err, sizeof err), MESH_E_OPEN);
    CHECK_STR_CONTAINS(err, "not a regular file");
}

TM3_TEST(mesh_garbage_file)
{
    char path[512], err[512];
    uint8_t junk[4096];
    uint64_t seed = 8;
    for (size_t i = 0; i < sizeof junk; i++) junk[i] = (uint8_t)tm3test_rng(&seed);
    const char *names[] = {"junk.ply", "junk.obj", "junk.stl", "junk.xyz"};
    for (size_t k = 0; k < 4; k++) {
        snprintf(path, sizeof path, "%s/%s", tm3test_tmpdir(), names[k]);
        tm3test_write_file(path, junk, sizeof junk);
        struct mesh m;
        int rc = mesh_load(path, &m, err, sizeof err);
        printf("%s -> %s: %s\n", names[k], mesh_status_name(rc), err);
        CHECK(rc == MESH_E_FORMAT || rc == MESH_E_EMPTY);
        CHECK_STR_CONTAINS(err, path);
    }
    static const char text[] = "this is not a mesh\nnor is this line\n";
    snprintf(path, sizeof path, "%s/words.obj", tm3test_tmpdir());
    tm3test_write_file(path, text, strlen(text));
    struct mesh m;
    int rc = mesh_load(path, &m, err, sizeof err);
    CHECK(rc == MESH_E_FORMAT || rc == MESH_E_EMPTY);
    CHECK_STR_CONTAINS(err, path);
}

TM3_TEST(scene_too_big)
{
    char err[512];
    struct mesh m;
    tm3test_strip_mesh(&m, TM3_SCENE_MAX_TRIS + 1);
    struct scene_image img;
    CHECK_EQ_U64(scene_compile(&m, NULL, &img, err, sizeof err), SCENE_E_TOO_BIG);
    printf("%s\n", err);
    CHECK_STR_CONTAINS(err, "2097168 bytes");
    CHECK_STR_CONTAINS(err, "16 bytes (1 triangles) too many");
    CHECK_STR_CONTAINS(err, "at most 87380 triangles");
    mesh_free(&m);
    /* exactly full fits */
    tm3test_strip_mesh(&m, TM3_SCENE_MAX_TRIS);
    int rc = scene_compile(&m, NULL, &img, err, sizeof err);
    if (rc != SCENE_OK) TM3_FAIL("full scene: %s", err);
    CHECK_EQ_U64(img.stats.sram_bytes, TM3_SRAM_BYTES - 8);
    CHECK_EQ_U64(img.stats.triangles, TM3_SCENE_MAX_TRIS);
    CHECK_EQ_U64(img.stats.degenerate, 0);
    /* 87380 unit-spaced triangles across a 87380-unit box: edges of ~770 world units */
    CHECK_EQ_U64(img.stats.scale_hist[0], TM3_SCENE_MAX_TRIS);
    CHECK(img.stats.max_quant_error <= 0.5 * sqrt(3.0) + 1e-9);
    scene_image_free(&img);
    mesh_free(&m);
}

TM3_TEST(scene_refuses_triangle)
{
    /* One triangle spanning the whole box: fits at fill 1, not at fill 2. */
    char err[512];
    struct mesh m;
    CHECK(mesh_alloc(&m, 3, 1, 0, err, sizeof err) == MESH_OK);
    float v[3][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
    memcpy(m.verts, v, sizeof v);
    m.tris[0][0] = 0; m.tris[0][1] = 1; m.tris[0][2] = 2;
    struct scene_image img;
    struct scene_opts o = scene_opts_default();
    CHECK_EQ_U64(scene_compile(&m, &o, &img, err, sizeof err), SCENE_OK);
    CHECK_EQ_U64(img.stats.scale_hist[3], 1);
    scene_image_free(&img);
    o.fill = 2.0;
    CHECK_EQ_U64(scene_compile(&m, &o, &img, err, sizeof err), SCENE_E_TRIANGLE);
    printf("%s\n", err);
    CHECK_STR_CONTAINS(err, "triangle 0 spans");
    CHECK_STR_CONTAINS(err, "lower --fill");
    const char *at = strstr(err, "at most ");
    CHECK(at);
    o.fill = atof(at + 8);
    CHECK(o.fill > 0.99 && o.fill < 2.0);
    CHECK_EQ_U64(scene_compile(&m, &o, &img, err, sizeof err), SCENE_OK);
    scene_image_free(&img);
    o.fill = 3.0;
    CHECK_EQ_U64(scene_compile(&m, &o, &img, err, sizeof err), SCENE_E_ARG);
    /* zero extent */
    float p[3][3] = {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}};
    memcpy(m.verts, p, sizeof p);
    CHECK_EQ_U64(scene_compile(&m, NULL, &img, err, sizeof err), SCENE_E_EMPTY);
    mesh_free(&m);
}

/* Run tm3_cmd_compile with stdout and stderr captured into files. */
static int run_compile(int argc, char **argv, char *out, size_t outlen, char *errs, size_t errlen)
{
    char po[512], pe[512];
    snprintf(po, sizeof po, "%s/stdout", tm3test_tmpdir());
    snprintf(pe, sizeof pe, "%s/stderr", tm3test_tmpdir());
    fflush(stdout);
    fflush(stderr);
    int so = dup(1), se = dup(2);
    int fo = open(po, O_CREAT | O_TRUNC | O_WRONLY, 0600), fe = open(pe, O_CREAT | O_TRUNC | O_WRONLY, 0600);
    CHECK(so >= 0 && se >= 0 && fo >= 0 && fe >= 0);
    dup2(fo, 1);
    dup2(fe, 2);
    int rc = tm3_cmd_compile(argc, argv);
    fflush(stdout);
    fflush(stderr);
    dup2(so, 1);
    dup2(se, 2);
    close(so); close(se); close(fo); close(fe);
    const char *paths[2] = {po, pe};
    char *bufs[2] = {out, errs};
    size_t lens[2] = {outlen, errlen};
    for (int k = 0; k < 2; k++) {
        FILE *f = fopen(paths[k], "rb");
        CHECK(f);
        size_t n = fread(bufs[k], 1, lens[k] - 1, f);
        bufs[k][n] = 0;
        fclose(f);
    }
    return rc;
}

TM3_TEST(cmd_compile_output)
{
    char path[512], img[512], out[4096], errs[4096];
    snprintf(path, sizeof path, "%s/quads.obj", tm3test_tmpdir());
    snprintf(img, sizeof img, "%s/quads.img", tm3test_tmpdir());
    tm3test_write_file(path, obj_text, strlen(obj_text));
    char *a1[] = {"compile", path, "--json", "-o", img};
    CHECK_EQ_U64(run_compile(5, a1, out, sizeof out, errs, sizeof errs), 0);
    printf("%s", out);
    CHECK(out[0] == '{');
    CHECK_STR_CONTAINS(out, "\"triangles\":5,");
    CHECK_STR_CONTAINS(out, "\"sram_bytes\":144,");
    CHECK_STR_CONTAINS(out, "\"max_quant_error\":");
    CHECK_STR_CONTAINS(out, "\"mean_quant_error\":");
    CHECK_STR_CONTAINS(out, "\"scale_histogram\":[0,0,0,5],");
    CHECK_STR_CONTAINS(out, "\"degenerate_as_loaded\":0,");
    CHECK_STR_CONTAINS(out, "\"rounding\":\"crack-free\",\"watertight\":true,"); /* the default */
    CHECK(out[strlen(out) - 2] == '}');
    FILE *f = fopen(img, "rb");
    CHECK(f);
    fseek(f, 0, SEEK_END);
    CHECK_EQ_U64(ftell(f), 144);
    fclose(f);
    char *a2[] = {"compile", path};
    CHECK_EQ_U64(run_compile(2, a2, out, sizeof out, errs, sizeof errs), 0);
    CHECK_STR_CONTAINS(out, "scale histogram");
    char *a3[] = {"compile", "--help"};
    CHECK_EQ_U64(run_compile(2, a3, out, sizeof out, errs, sizeof errs), 0);
    CHECK_STR_CONTAINS(out, "usage: tm3 compile");
    char missing[512];
    snprintf(missing, sizeof missing, "%s/absent.ply", tm3test_tmpdir());
    char *a4[] = {"compile", missing, "--json"};
    CHECK_EQ_U64(run_compile(3, a4, out, sizeof out, errs, sizeof errs), 1);
    CHECK_STR_CONTAINS(errs, missing);
    CHECK_EQ_U64(strlen(out), 0);
    char *a5[] = {"compile"};
    CHECK_EQ_U64(run_compile(1, a5, out, sizeof out, errs, sizeof errs), 2); /* usage error, as elsewhere */
    CHECK_STR_CONTAINS(errs, "no FILE");
    CHECK_STR_CONTAINS(errs, "usage: tm3 compile");
    char *a6[] = {"compile", path, "--bogus"};
    CHECK_EQ_U64(run_compile(3, a6, out, sizeof out, errs, sizeof errs), 2);
    CHECK_STR_CONTAINS(errs, "--bogus");
}
