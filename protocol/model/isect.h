/*
 * isect.h - the fixed-point ray-triangle datapath of FPGA 0 (paper §2.1, §4.1,
 * §4.2): Moller-Trumbore by Cramer's rule on integers, as one pure function per
 * pipeline stage, a bit-serial 31-step divider, the nearest comparison unit, a
 * one-call bit-exact reference (isect_fixed_ref), a fast path bit-exact with it
 * (isect_fast_*: plain int64 where no register can overflow, the reference
 * otherwise), a cycle-stepped model of the pipeline (isect_pipe) and of one
 * intersection unit run over a triangle list (isect_group_run), and a
 * double-precision reference (isect_ref_double).
 *
 * Every width lives in struct isect_widths; isect_widths_default() gives the
 * paper's design point.  A value that does not fit the register it lands in is
 * wrapped as the hardware register would wrap it, flagged in the result
 * (isect_result.ovf, ISECT_OV_* bits) and counted by isect_stats_add - never
 * silent.  docs/datapath.md states every width and why.
 */
#ifndef ISECT_H
#define ISECT_H

#include <stddef.h>
#include <stdint.h>

#include "tm3_scene.h"

/* ---- pipeline timing (paper §4.2, §4.2.1) ------------------------------------ */
#define ISECT_HIT_CYCLES 7       /* stages until the hit decision */
#define ISECT_DIV_CYCLES 31      /* divider steps, one quotient bit per cycle */
#define ISECT_LATENCY (ISECT_HIT_CYCLES + ISECT_DIV_CYCLES) /* input -> result: 38 */
/* Narrower quotients (isect_widths_divider) shorten the divider: 16 .. 31 steps. */
#define ISECT_DIV_CYCLES_MIN 16
#define ISECT_TRI_READ_CYCLES 3  /* SRAM reads per triangle record */
#define ISECT_RAYS_PER_TRI 3     /* rays tested against each triangle read */
/* Cycles isect_group_run takes for n triangles: the first record's read, one
 * test per cycle for 3n cycles, then the last test drains the pipeline; the
 * nearest unit latches in the cycle the result leaves the divider. */
#define ISECT_GROUP_CYCLES(n) ((uint64_t)ISECT_TRI_READ_CYCLES * ((uint64_t)(n) + 1) + ISECT_LATENCY - 1)

_Static_assert(ISECT_TRI_READ_CYCLES == TM3_TRI_WORDS, "one SRAM word per read cycle");
_Static_assert(ISECT_RAYS_PER_TRI == ISECT_TRI_READ_CYCLES, "3 rays hide the 3-cycle read (§4.2.1)");

/* ---- widths ------------------------------------------------------------------ */
struct isect_widths {
    unsigned world_bits;      /* 28: unsigned V0 and ray origin components (§4.1) */
    unsigned offset_bits;     /* 16: signed vertex offsets e1, e2 (§4.1) */
    unsigned dir_bits;        /* 16: signed ray direction components */
    unsigned scale_log2_step; /* 4: scale code k shifts (u,v) right by 4k (§4.1) */
    unsigned acc_bits;        /* 64: widest one-cycle result, every product (§4.1) */
    unsigned tvec_bits;       /* 29: T = O - V0 */
    unsigned p_bits;          /* 33: P = D x e2 */
    unsigned q_bits;          /* 46: Q = T x e1 */
    unsigned det_bits;        /* 51: det = P . e1 (<= 62: the divider doubles it) */
    unsigned u_bits;          /* 64: u numerator P . T */
    unsigned v_bits;          /* 64: v numerator Q . D */
    unsigned t_bits;          /* 64: t numerator Q . e2 */
    unsigned quot_bits;       /* 31: divider quotient bits = its cycles (§4.2.1) */
    unsigned t_frac_bits;     /* 16: t quotient is Q15.16 */
    unsigned uv_frac_bits;    /* 30: u, v quotients are Q1.30 */
};

/* The paper's design point (the values in the comments above). */
struct isect_widths isect_widths_default(void);
/* The design point with a divider of quot_bits steps (ISECT_DIV_CYCLES_MIN ..
 * ISECT_DIV_CYCLES): t becomes Q15.(quot_bits-15), u and v Q1.(quot_bits-1). */
struct isect_widths isect_widths_divider(unsigned quot_bits);
/* Cycles from a test's entry to its result: the hit stages plus the divider. */
unsigned isect_latency(const struct isect_widths *w);
/* Cycles isect_group_run takes for n records (ISECT_GROUP_CYCLES(n) by default). */
uint64_t isect_group_cycles(const struct isect_widths *w, uint32_t n);
/* Register widths that can never overflow, derived from the input widths in w
 * (world, offset, dir, scale step, acc, quotient fields kept). */
struct isect_widths isect_widths_derive(const struct isect_widths *w);
/* 0 if w is usable by this model (every field in range), else -1 and a message. */
int isect_widths_check(const struct isect_widths *w, char *err, size_t errlen);

/* ---- inputs -------------------------------------------------------------------- */
/* One triangle as the datapath sees it (widened so widths can be swept). */
struct isect_tri {
    int64_t v0[3];
    int64_t e1[3], e2[3]; /* raw offsets, granularity units */
    unsigned scale;       /* 0 .. 3 */
    unsigned quad;        /* 1: parallelogram (bounding-object face), hit rule u, v <= det */
    uint32_t id;          /* record index */
};

struct isect_ray {
    int64_t o[3];
    int64_t d[3];
    uint32_t id;
};

/* A packed SRAM triangle record as the datapath's widened triangle, with record index id. */
void isect_tri_from_scene(const struct tm3_tri *s, uint32_t id, struct isect_tri *t);
/* A packed SRAM ray record as the datapath's widened ray. */
void isect_ray_from_scene(const struct tm3_ray *s, struct isect_ray *r);
/* Bounding-box entry rule (docs/hierarchy.md): does the ray enter the box through
 * quad q, i.e. run against its outward normal e1 x e2 (the datapath's det > 0
 * before sign normalisation)?  A box's entry distance is the smallest t among the
 * hit quads the ray enters through, 0 when it enters through none (it starts
 * inside). */
int isect_quad_entered(const struct tm3_tri *q, const struct tm3_ray *ray);

/* ---- overflow flags: which register a value did not fit ------------------------ */
enum isect_reg_id {
    ISECT_R_INPUT = 0, /* an input coordinate, offset, direction or scale */
    ISECT_R_TVEC,      /* T = O - V0 */
    ISECT_R_P,         /* P = D x e2 */
    ISECT_R_Q,         /* Q = T x e1 */
    ISECT_R_PROD,      /* a dot-product partial product or partial sum (acc_bits) */
    ISECT_R_DET,
    ISECT_R_U,
    ISECT_R_V,
    ISECT_R_T,
    ISECT_R_NEG,       /* sign normalisation negated the most negative value */
    ISECT_R_QUOT,      /* the quotient did not fit quot_bits: saturated */
    ISECT_R_COUNT
};
#define ISECT_OV(r) (1u << (r))

/* ---- the pipeline register bundle ---------------------------------------------
 * Everything a test carries from stage to stage.  Each step function reads the
 * fields earlier stages wrote and writes its own; in and out may alias. */
struct isect_div {
    uint64_t num;  /* dividend (>= 0) */
    uint64_t den;  /* divisor (> 0) */
    uint64_t rem;  /* partial remainder, < den */
    uint32_t quot; /* quotient bits produced so far */
    unsigned step; /* steps done, 0 .. quot_bits */
    unsigned frac; /* fraction bits of the quotient */
    uint8_t active;
    uint8_t saturated;
};

struct isect_reg {
    uint32_t tri_id, ray_id;
    unsigned scale;
    uint8_t quad;             /* parallelogram record: no u + v <= det term */
    int64_t d[3];             /* the ray direction, needed again in stage 3 */
    int64_t tv[3];            /* stage 1: T = O - V0 */
    int64_t e1[3], e2[3];     /* stage 1: edge vectors (raw offsets) */
    int64_t p[3], q[3];       /* stage 2: P = D x e2, Q = T x e1 */
    int64_t prod[4][3];       /* stage 3: products of P.e1, P.T, Q.D, Q.e2 */
    int64_t det, un, vn, tn;  /* stage 4 sums; 5 sign-normalised; 6 (u,v) shifted */
    uint8_t flipped;          /* stage 5: det was negative */
    uint8_t det_zero;         /* stage 5: det == 0 (parallel or degenerate) */
    uint8_t hit;              /* stage 7 */
    uint32_t ovf;             /* ISECT_OV bits raised so far */
    struct isect_div div[3];  /* t, u, v dividers */
};

/* Stage 1: edge vectors e1, e2 (sign-extended offsets) and T = O - V0. */
void isect_step_edges(const struct isect_widths *w, const struct isect_tri *tri,
                      const struct isect_ray *ray, struct isect_reg *out);
/* Stage 2: cross products P = D x e2, Q = T x e1 (6 multipliers, 3 adders each). */
void isect_step_cross(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);
/* Stage 3: the 12 products of det = P.e1, u = P.T, v = Q.D, t = Q.e2. */
void isect_step_dot_mul(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);
/* Stage 4: sum the products into the determinant and the u, v, t numerators. */
void isect_step_dot_add(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);
/* Stage 5: sign handling - if det < 0, negate det, u, v, t so det >= 0. */
void isect_step_sign(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);
/* Stage 6: the scale right-shift of (u, v) by scale_log2_step * scale (§4.1). */
void isect_step_scale(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);
/* Stage 7: hit iff det > 0, u >= 0, v >= 0, u + v <= det (a quad: u <= det and
 * v <= det), t > 0; arms dividers. */
void isect_step_hit(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);
/* Stages 8..38: one restoring-division step of each armed divider. */
void isect_step_div(const struct isect_widths *w, const struct isect_reg *in, struct isect_reg *out);

/* Hit stages 2..7 in order, for pipelined models (stage 1, isect_step_edges,
 * takes the inputs instead of a bundle). */
typedef void (*isect_stage_fn)(const struct isect_widths *, const struct isect_reg *, struct isect_reg *);
/* The hit stages 2..7 (isect_step_cross .. isect_step_hit), in pipeline order. */
extern const isect_stage_fn isect_hit_stages[ISECT_HIT_CYCLES - 1];

/* Divider: floor(num * 2^frac / den) in quot_bits bits, one bit per step. */
void isect_div_init(const struct isect_widths *w, struct isect_div *d, uint64_t num, uint64_t den,
                    unsigned frac);
/* One divider step: the next quotient bit (nothing once all quot_bits are done). */
void isect_div_step(const struct isect_widths *w, struct isect_div *d);
/* All remaining steps at once (a few machine divisions; bit-exact with the steps). */
void isect_div_finish(const struct isect_widths *w, struct isect_div *d);

/* ---- results ---------------------------------------------------------------------- */
struct isect_result {
    uint32_t tri_id, ray_id;
    uint8_t hit;
    uint8_t det_zero;
    uint32_t ovf;              /* ISECT_OV bits; nonzero means the value is not trustworthy */
    uint32_t t, u, v;          /* quotients (0 when no hit) as Q15.16, Q1.30, Q1.30: a
                                  narrower divider's bits fill the top, zeros below */
    int64_t det, un, vn, tn;   /* normalised, shifted numerators (for debugging / tests) */
};

/* Copy the finished bundle into a result (quotients aligned to the record formats). */
void isect_result_from_reg(const struct isect_widths *w, const struct isect_reg *r, struct isect_result *out);

/* One test, all stages in one call (divider via isect_div_finish): the bit-exact
 * reference the cycle-stepped models are checked against. */
void isect_fixed_ref(const struct isect_widths *w, const struct isect_tri *tri,
                     const struct isect_ray *ray, struct isect_result *out);

/* ---- fast path: bit-exact with isect_fixed_ref, plain int64 ---------------------
 * For a width set whose registers are all at least as wide as isect_widths_derive
 * says (uncapped: none can overflow) and inputs inside the input widths, every
 * register value is the exact integer, so the arithmetic runs in plain int64 with
 * no per-operation checks (det = -D.(e1 x e2), t = T.(e1 x e2), u = -e2.(D x T),
 * v = e1.(D x T): the same integers by the triple-product identities) and only
 * the quotient can saturate.  Anything else - widths not covered (isect_fast.covered
 * = 0), an input out of range or a scale code >= 4 (the prepared record's slow
 * flag) - runs isect_fixed_ref itself, so every result field, ovf included, is
 * the reference's.  docs/datapath.md §3 ("Fast path") has the proof, §6 the numbers.
 *
 * Use: isect_fast_init once per width set (e.g. per request), isect_fast_tri_prepare
 * once per record, isect_fast_ray_prepare once per ray, then isect_fast_test for
 * each pair, all with the same struct isect_fast. */
struct isect_fast {
    struct isect_widths w;     /* the widths (the fallback runs isect_fixed_ref with them) */
    uint8_t covered;           /* 1: w is a width set the no-overflow proof covers */
    unsigned step;             /* scale_log2_step */
    int64_t world_max;         /* inputs the proof covers: 0 <= V0, O <= world_max, */
    int64_t off_lim, dir_lim;  /* -lim <= e < lim, -lim <= d < lim */
    unsigned t_frac, uv_frac;  /* quotient fraction bits */
    unsigned t_sat;            /* the t divider saturates iff (tn >> t_sat) >= det */
    unsigned align;            /* ISECT_DIV_CYCLES - quot_bits */
    uint32_t sat_quot;         /* a saturated quotient, quot_bits ones */
    double t_mul, uv_mul;      /* 2^t_frac, 2^uv_frac, times 1 - 2^-48 (isect_fast_test) */
    uint8_t records_fit;       /* 1: covered, and every packed record's fields are in range */
};

/* A triangle or quad record, decoded and widened once per request. */
struct isect_fast_tri {
    int64_t v0[3], e1[3], e2[3]; /* as given (the fallback rebuilds the isect_tri from them) */
    int64_t n[3];                /* e1 x e2 (fast records only) */
    int64_t tri_mask;            /* -1: a triangle (u + v <= det), 0: a quad */
    unsigned scale;              /* as given */
    unsigned shift;              /* scale * scale_log2_step */
    uint32_t id;
    uint8_t quad;                /* 0 / 1 */
    uint8_t slow;                /* 1: not covered, run isect_fixed_ref */
    uint8_t in16;                /* 1: e1, e2 fit 16 bits (isect_fast_box3's entry rule) */
};

struct isect_fast_ray {
    int64_t o[3], d[3];
    uint32_t id;
    uint8_t slow;                /* 1: not covered, run isect_fixed_ref */
    uint8_t in16;                /* 1: d fits 16 bits (isect_fast_box3's entry rule) */
};

/* Whether w is covered (any w is accepted: one not covered makes every record slow). */
void isect_fast_init(struct isect_fast *f, const struct isect_widths *w);
/* Range-check a record against f's input widths and compute its invariants. */
void isect_fast_tri_prepare(const struct isect_fast *f, const struct isect_tri *t, struct isect_fast_tri *p);
/* A packed SRAM record (protocol/tm3_scene.h) decoded straight into the prepared
 * form: *p is exactly what tm3_tri_unpack, isect_tri_from_scene(.., id, ..) and
 * isect_fast_tri_prepare give.  Returns 0, or -1 (as tm3_tri_unpack) when reserved
 * bits are set: not a triangle record. */
int isect_fast_tri_unpack(const struct isect_fast *f, const struct tm3_tri_rec *rec, uint32_t id,
                          struct isect_fast_tri *p);
/* Range-check a ray against f's input widths. */
void isect_fast_ray_prepare(const struct isect_fast *f, const struct isect_ray *r, struct isect_fast_ray *p);
/* One test; *out is exactly what isect_fixed_ref(&f->w, tri, ray, out) gives. */
void isect_fast_test(const struct isect_fast *f, const struct isect_fast_tri *t, const struct isect_fast_ray *r,
                     struct isect_result *out);
/* A record against the three rays of a group (as FPGA 0 tests each triangle it
 * reads against three rays, paper §4.2.1): out[i] is isect_fast_test(f, t, &r[i]),
 * faster because the record is loaded once and the three tests overlap. */
void isect_fast_test3(const struct isect_fast *f, const struct isect_fast_tri *t,
                      const struct isect_fast_ray r[ISECT_RAYS_PER_TRI], struct isect_result out[ISECT_RAYS_PER_TRI]);

/* ---- statistics --------------------------------------------------------------- */
struct isect_stats {
    uint64_t tests;
    uint64_t hits;
    uint64_t det_zero;
    uint64_t overflowed;               /* tests with any ovf bit */
    uint64_t overflow[ISECT_R_COUNT];  /* tests per overflowing register */
};
/* Count one result into s: a test, and its hit, det == 0 and overflow flags. */
void isect_stats_add(struct isect_stats *s, const struct isect_result *r);

/* ---- nearest comparison unit (§4.2.2) -----------------------------------------
 * Keeps the id and distance of the nearest hit.  A hit replaces the kept one only
 * when its t is strictly smaller; on equal t the earlier-tested triangle stays
 * (memory order decides ties). */
struct isect_nearest {
    uint8_t valid;
    uint32_t tri_id;
    uint32_t t, u, v;
};
/* Forget the kept hit (start of a ray group's run). */
void isect_nearest_reset(struct isect_nearest *n);
/* Offer one result; returns 1 when it replaced the kept hit. */
int isect_nearest_update(struct isect_nearest *n, const struct isect_result *r);
/* The kept hit as the board's result record (a miss if none is kept). */
void isect_nearest_to_hit(const struct isect_nearest *n, struct tm3_hit *h);

/* One test in the nearest form: *n and *st become what isect_fast_test followed by
 * isect_nearest_update(n, ..) and isect_stats_add(st, ..) would leave, with no
 * division for a hit that cannot replace *n (the host references' loop). */
void isect_fast_nearest(const struct isect_fast *f, const struct isect_fast_tri *t, const struct isect_fast_ray *r,
                        struct isect_nearest *n, struct isect_stats *st);
/* The same three tests as the intersection unit keeps them: near[i] and *st end
 * exactly as isect_fast_test3 followed by isect_nearest_update(&near[i], &out[i])
 * and isect_stats_add(st, &out[i]) for i = 0, 1, 2 would leave them, but a hit
 * that cannot replace near[i] (not strictly nearer) is ruled out by one multiply
 * and compare instead of the three divisions. */
void isect_fast_nearest3(const struct isect_fast *f, const struct isect_fast_tri *t,
                         const struct isect_fast_ray r[ISECT_RAYS_PER_TRI], struct isect_nearest near[ISECT_RAYS_PER_TRI],
                         struct isect_stats *st);

/* A bounding-object quad against the group's three rays as the box logic of the
 * intersection unit keeps them (emulator/roles/role_isect.c): for each ray i, *st counts
 * the test as isect_stats_add does, a hit adds 1 to hits[i], and a hit the ray
 * enters the quad by (isect_quad_entered: D . (e1 x e2) < 0) lowers tmin[i] to its
 * t when that is smaller - exactly what isect_fast_test3 and those updates give,
 * but a hit that cannot lower tmin[i] needs no division.  Returns 0, or -1 (and
 * changes nothing) when q is not a quad or an offset or direction does not fit
 * 16 bits (the packed record and scene ray formats the entry rule is defined on). */
int isect_fast_box3(const struct isect_fast *f, const struct isect_fast_tri *q,
                    const struct isect_fast_ray r[ISECT_RAYS_PER_TRI], unsigned hits[ISECT_RAYS_PER_TRI],
                    uint32_t tmin[ISECT_RAYS_PER_TRI], struct isect_stats *st);

/* ---- cycle-stepped pipeline model ----------------------------------------------
 * 7 hit stages and quot_bits (31) divider stages; a test entering in the clock
 * call of cycle c has its hit decision at the end of cycle c+6 and its result at
 * the end of cycle c+isect_latency-1 (c+37), returned by that clock call. */
struct isect_pipe {
    struct isect_widths w;
    struct isect_reg slot[ISECT_LATENCY];
    uint64_t enter[ISECT_LATENCY];  /* cycle each slot's test entered */
    uint8_t busy[ISECT_LATENCY];
    uint64_t cycle;                 /* clock calls so far */
};

struct isect_pipe_out {
    uint8_t decided;             /* a hit decision left stage 7 this cycle */
    uint8_t decided_hit;
    uint32_t decided_tri, decided_ray;
    uint8_t done;                /* a result left the divider this cycle */
    struct isect_result result;
};

/* An empty pipeline with widths w, at cycle 0. */
void isect_pipe_init(struct isect_pipe *p, const struct isect_widths *w);
/* One clock.  tri/ray: the test entering stage 1 (both NULL for a bubble). */
void isect_pipe_clock(struct isect_pipe *p, const struct isect_tri *tri, const struct isect_ray *ray,
                      struct isect_pipe_out *out);

/* One run of the unit (memory controller + datapath + 3 nearest units): tests
 * ray group `rays` against records first .. first+n-1 of the scene image in sram,
 * reading each record in 3 cycles while the previous one is tested against the 3
 * rays.  Returns 0, or -1 when a record lies outside sram or is not a triangle
 * record.  *cycles gets the cycle count (isect_group_cycles). */
int isect_group_run(const struct isect_widths *w, const uint8_t *sram, size_t sram_len,
                    uint32_t first, uint32_t n, const struct isect_ray rays[ISECT_RAYS_PER_TRI],
                    struct isect_nearest nearest[ISECT_RAYS_PER_TRI], struct isect_stats *st,
                    uint64_t *cycles);

/* ---- double-precision reference ------------------------------------------------- */
struct isect_hit_f64 {
    int hit;
    double t, u, v;  /* t in units of |d| as in the fixed format */
};
/* World-unit vertices of a datapath triangle: V0, V0 + e1 * 2^(4k), V0 + e2 * 2^(4k). */
void isect_tri_dequantise(const struct isect_widths *w, const struct isect_tri *t, double v[3][3]);
/* Moller-Trumbore in double, same rules as the fixed datapath (two-sided,
 * inclusive edges, t > 0), no epsilon. */
void isect_ref_double(const double v[3][3], const double o[3], const double d[3], struct isect_hit_f64 *out);

#endif /* ISECT_H */
