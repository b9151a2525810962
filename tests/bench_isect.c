/*
 * bench_isect.c - host cost of the emulated FPGA 0 datapath: nanoseconds per
 * intersection test and tests per host second for the one-call fixed-point
 * reference, its bit-exact fast path (isect_fast_*, with and without the
 * per-record and per-ray preparation), the cycle-stepped pipeline, the whole
 * unit (memory controller + pipeline + nearest units over an SRAM image) and the
 * double reference, on fixed-seed inputs.  The board at 50 MHz does one test per cycle (§4.2.1), so
 * "x slower" compares against 50 M tests/s.  The unit's-loop rows time the fast
 * fidelity's inner loop before and after isect_fast_nearest3 and
 * isect_fast_tri_unpack, side by side in one run (interleaved passes, median):
 * that loop, records decoded from SRAM once per request, is what
 * docs/datapath.md §6 holds to 15 ns per test.  Called by tests/bench.c.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "isect.h"
#include "tm3_hier.h"
#include "standalone_util.h"

#define BENCH_PAIRS 65536u  /* distinct inputs, cycled */
#define BENCH_TESTS 4000000u

/* This thread's CPU time: the rows are single-threaded arithmetic, and on a shared
 * machine wall time would count the turns other processes take on the core. */
static double bench_now(void) { return clock_s(CLOCK_THREAD_CPUTIME_ID); }

static int64_t bench_rnd(uint64_t *s, int64_t lo, int64_t hi)
{
    return lo + (int64_t)(splitmix64(s) % (uint64_t)(hi - lo + 1));
}

/* Scene-like inputs: triangles of ~1000-unit offsets clustered in the middle of
 * the world, rays from a far eye aimed into the cluster (roughly 1 in 4 hits). */
static void bench_inputs(uint64_t *s, struct isect_tri *t, struct isect_ray *r, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        t[i].scale = (unsigned)bench_rnd(s, 0, 3);
        t[i].id = i;
        for (int k = 0; k < 3; k++) {
            t[i].v0[k] = (1 << 27) + bench_rnd(s, -2000000, 2000000);
            t[i].e1[k] = bench_rnd(s, -3000, 3000);
            t[i].e2[k] = bench_rnd(s, -3000, 3000);
        }
        double tgt[3], d[3], m = 0, sc = (double)(1u << (4 * t[i].scale));
        double a = bench_rnd(s, 0, 1000) / 1000.0, b = bench_rnd(s, 0, 1000) / 1000.0;
        for (int k = 0; k < 3; k++) {
            tgt[k] = (double)t[i].v0[k] + sc * (a * (double)t[i].e1[k] + b * (double)t[i].e2[k]);
            r[i].o[k] = (k == 2) ? 20000000 : (1 << 27);
            d[k] = tgt[k] - (double)r[i].o[k];
            m = fmax(m, fabs(d[k]));
        }
        for (int k = 0; k < 3; k++) r[i].d[k] = lround(d[k] / m * TM3_DIR_MAX);
        r[i].id = i;
    }
}

static void bench_row(FILE *out, const char *name, uint64_t tests, double secs, uint64_t hits)
{
    double ns = secs * 1e9 / (double)tests, rate = (double)tests / secs;
    fprintf(out, "  %-34s %10.1f %14.3g %10.0f %8.1f%%\n", name, ns, rate, TM3_CLOCK_HZ / rate,
            100.0 * (double)hits / (double)tests);
}

/* ---- the intersection unit's loop, before and after isect_fast_nearest3 ---------- */

#define BENCH_REQ_RECORDS 48u /* records per request in the request rows */
#define BENCH_REPEATS 5u      /* repeats of each before/after row, interleaved */

struct bench_unit {
    const struct isect_fast *f;
    const struct isect_fast_tri *ft;
    const struct isect_fast_ray *fr;
    const struct isect_ray *r; /* the rays fr was prepared from */
    const uint8_t *sram;   /* records 0 .. nrec-1 packed as the chip reads them */
    const uint8_t *qsram;  /* the same records as quads (bounding-object faces) */
    uint32_t nrec;
};

/* One bounding object of 6 quads from u->qsram (records first ..) against rays
 * g .. g+2 as role_isect's box logic did before isect_fast_box3 (form 0:
 * tm3_tri_unpack, isect_tri_from_scene, isect_fast_tri_prepare, isect_fast_test3,
 * isect_stats_add and isect_quad_entered) or does now (form 1).  Returns 0, or -1
 * when a record is refused. */
static int bench_unit_box(const struct bench_unit *u, int form, uint32_t first, uint32_t g, unsigned hits[3],
                          uint32_t tmin[3], struct isect_stats *st)
{
    for (uint32_t k = first; k < first + TM3_HIER_BOX_QUADS; k++) {
        struct tm3_tri_rec rec;
        struct isect_fast_tri ft;
        tm3_words_load(u->qsram + tm3_tri_addr(k), rec.w, TM3_TRI_WORDS);
        if (form) {
            if (isect_fast_tri_unpack(u->f, &rec, k, &ft) != 0 || isect_fast_box3(u->f, &ft, &u->fr[g], hits, tmin, st))
                return -1;
            continue;
        }
        struct tm3_tri tt;
        struct isect_tri it;
        if (tm3_tri_unpack(&rec, &tt) != 0 || !tt.quad) return -1;
        isect_tri_from_scene(&tt, k, &it);
        isect_fast_tri_prepare(u->f, &it, &ft);
        struct isect_result res[ISECT_RAYS_PER_TRI];
        isect_fast_test3(u->f, &ft, &u->fr[g], res);
        for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
            isect_stats_add(st, &res[i]);
            if (!res[i].hit) continue;
            hits[i]++;
            struct tm3_ray sr = {.id = u->r[g + i].id};
            for (int j = 0; j < 3; j++) {
                sr.o[j] = (uint32_t)u->r[g + i].o[j];
                sr.d[j] = (int16_t)u->r[g + i].d[j];
            }
            if (isect_quad_entered(&tt, &sr) && res[i].t < tmin[i]) tmin[i] = res[i].t;
        }
    }
    return 0;
}

/* The unit's bookkeeping for one record as role_isect did it before
 * isect_fast_nearest3 (form 0: isect_fast_test3, then a nearest update and a
 * counter update per ray) or does now (form 1). */
static void bench_unit_record(const struct bench_unit *u, int form, const struct isect_fast_tri *t,
                              const struct isect_fast_ray *r, struct isect_nearest near[3], struct isect_stats *st)
{
    if (form) {
        isect_fast_nearest3(u->f, t, r, near, st);
        return;
    }
    struct isect_result res[ISECT_RAYS_PER_TRI];
    isect_fast_test3(u->f, t, r, res);
    for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
        isect_nearest_update(&near[i], &res[i]);
        isect_stats_add(st, &res[i]);
    }
}

/* One pass of a before/after row; returns its thread CPU seconds, *tests and
 * *found (rays with a nearest hit).  kind 0: the chip pattern (record k against
 * rays k .. k+2, prepared, the three nearest units reset every 48 records);
 * kind 1: requests (rays g .. g+2 against the 48 prepared records around record
 * g); kind 2: the same requests with each record loaded from the SRAM image and
 * decoded once per request, as role_isect does (form 0: tm3_tri_unpack,
 * isect_tri_from_scene, isect_fast_tri_prepare; form 1: isect_fast_tri_unpack);
 * kind 3: the same requests' records as 8 bounding objects of 6 quads
 * (bench_unit_box; *found counts box-ray pairs hit).  *check sums what the
 * nearest units or the box logic kept, to compare the forms. */
static double bench_unit_pass(const struct bench_unit *u, int kind, int form, uint64_t *tests, uint64_t *found,
                              uint64_t *check, struct isect_stats *st)
{
    uint32_t nreq = BENCH_TESTS / (ISECT_RAYS_PER_TRI * BENCH_REQ_RECORDS);
    uint32_t span = (kind == 0 ? BENCH_PAIRS : u->nrec) - BENCH_REQ_RECORDS - ISECT_RAYS_PER_TRI;
    *tests = 0;
    *found = 0;
    *check = 0;
    double t0 = bench_now();
    for (uint32_t q = 0; q < nreq; q++) {
        struct isect_nearest near[ISECT_RAYS_PER_TRI];
        for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) isect_nearest_reset(&near[i]);
        uint32_t base = (q * BENCH_REQ_RECORDS) % span; /* first record */
        uint32_t g = base + BENCH_REQ_RECORDS / 2;      /* the request's rays, aimed at records g .. g+2 */
        *tests += (uint64_t)ISECT_RAYS_PER_TRI * BENCH_REQ_RECORDS;
        if (kind == 3) { /* 8 bounding objects of 6 quads */
            for (uint32_t b = base; b < base + BENCH_REQ_RECORDS; b += TM3_HIER_BOX_QUADS) {
                unsigned hits[ISECT_RAYS_PER_TRI] = {0};
                uint32_t tmin[ISECT_RAYS_PER_TRI] = {UINT32_MAX, UINT32_MAX, UINT32_MAX};
                if (bench_unit_box(u, form, b, g, hits, tmin, st) != 0) return -1.0;
                for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
                    *found += hits[i] > 0;
                    *check = *check * 31 + hits[i] * 7 + tmin[i];
                }
            }
            continue;
        }
        for (uint32_t k = base; k < base + BENCH_REQ_RECORDS; k++) {
            if (kind == 0) {
                bench_unit_record(u, form, &u->ft[k], &u->fr[k], near, st);
            } else if (kind == 1) {
                bench_unit_record(u, form, &u->ft[k], &u->fr[g], near, st);
            } else {
                struct tm3_tri_rec rec;
                struct isect_fast_tri ft;
                tm3_words_load(u->sram + tm3_tri_addr(k), rec.w, TM3_TRI_WORDS);
                if (form) { /* the record decoded straight into the prepared form */
                    if (isect_fast_tri_unpack(u->f, &rec, k, &ft) != 0) return -1.0;
                } else {
                    struct tm3_tri tt;
                    struct isect_tri it;
                    if (tm3_tri_unpack(&rec, &tt) != 0) return -1.0;
                    isect_tri_from_scene(&tt, k, &it);
                    isect_fast_tri_prepare(u->f, &it, &ft);
                }
                bench_unit_record(u, form, &ft, &u->fr[g], near, st);
            }
        }
        for (unsigned i = 0; i < ISECT_RAYS_PER_TRI; i++) {
            *found += near[i].valid;
            *check = *check * 31 + near[i].tri_id + ((uint64_t)near[i].t << 1) + ((uint64_t)near[i].u << 2) + near[i].v;
        }
    }
    return bench_now() - t0;
}

/* The three before/after rows: BENCH_REPEATS passes of each form, interleaved
 * (before, after, before, ...), median ns per test; the two forms must leave the
 * same nearest hits and counters.  Returns 0, or 1 when they do not. */
static int bench_unit_rows(FILE *out, const struct bench_unit *u)
{
    static const char *const kinds[] = {"chip pattern (k, rays k..k+2)", "requests, prepared records",
                                        "requests, records from SRAM", "boxes (6 quads), from SRAM"};
    fprintf(out, "  the unit's loop per test, %u passes each interleaved, median [min..max] ns, thread CPU time:\n",
            BENCH_REPEATS);
    fprintf(out, "  %-31s %22s %22s %7s %6s %6s\n", "case", "before (test3 + ...)", "after (nearest3, box3)",
            "after/", "hits", "found");
    for (int kind = 0; kind < 4; kind++) {
        double ns[2][BENCH_REPEATS];
        uint64_t tests = 0, found[2] = {0, 0}, check[2] = {0, 0};
        struct isect_stats st[2];
        for (unsigned rep = 0; rep < BENCH_REPEATS; rep++) {
            for (int form = 0; form < 2; form++) {
                memset(&st[form], 0, sizeof st[form]);
                double secs = bench_unit_pass(u, kind, form, &tests, &found[form], &check[form], &st[form]);
                if (secs < 0) {
                    fprintf(out, "bench_isect: a record did not unpack\n");
                    return 1;
                }
                ns[form][rep] = secs * 1e9 / (double)tests;
            }
            if (found[0] != found[1] || check[0] != check[1] || memcmp(&st[0], &st[1], sizeof st[0]) != 0) {
                fprintf(out, "bench_isect: the two forms disagree (%s)\n", kinds[kind]);
                return 1;
            }
        }
        for (int form = 0; form < 2; form++) qsort(ns[form], BENCH_REPEATS, sizeof ns[form][0], cmp_double);
        double m0 = ns[0][BENCH_REPEATS / 2], m1 = ns[1][BENCH_REPEATS / 2];
        fprintf(out, "  %-31s %6.1f [%5.1f..%5.1f] %6.1f [%5.1f..%5.1f] %6.2fx %5.1f%% %5.1f%%\n", kinds[kind], m0,
                ns[0][0], ns[0][BENCH_REPEATS - 1], m1, ns[1][0], ns[1][BENCH_REPEATS - 1], m1 / m0,
                100.0 * (double)st[0].hits / (double)tests,
                100.0 * (double)found[0] /
                    (double)(tests / (kind == 3 ? TM3_HIER_BOX_QUADS : BENCH_REQ_RECORDS)));
    }
    return 0;
}

int bench_isect(FILE *out)
{
    struct isect_widths w = isect_widths_default();
    struct isect_tri *t = calloc(BENCH_PAIRS, sizeof *t);
    struct isect_ray *r = malloc(BENCH_PAIRS * sizeof *r);
    struct isect_pipe *p = malloc(sizeof *p);
    size_t sram_len = TM3_SCENE_TRI_BASE + (size_t)BENCH_PAIRS / 4 * TM3_TRI_BYTES;
    uint8_t *sram = calloc(1, sram_len);
    if (!t || !r || !p || !sram) {
        fprintf(out, "bench_isect: out of memory\n");
        free(t); free(r); free(p); free(sram);
        return 1;
    }
    uint64_t seed = 0x15ec7;
    bench_inputs(&seed, t, r, BENCH_PAIRS);

    fprintf(out, "datapath (protocol/model/isect.c), %u fixed-seed tests per row, thread CPU time:\n", BENCH_TESTS);
    fprintf(out, "  %-34s %10s %14s %10s %9s\n", "evaluation", "ns/test", "tests/s", "x slower", "hits");

    /* 1. one-call reference */
    uint64_t hits = 0;
    double t0 = bench_now();
    for (uint32_t i = 0; i < BENCH_TESTS; i++) {
        struct isect_result res;
        uint32_t k = i % BENCH_PAIRS;
        isect_fixed_ref(&w, &t[k], &r[k], &res);
        hits += res.hit;
    }
    double ref_secs = bench_now() - t0;
    bench_row(out, "isect_fixed_ref (one call)", BENCH_TESTS, ref_secs, hits);

    /* 1b. the fast path on the same pairs: records and rays prepared beforehand
     * (as a request prepares each record once for its 3 rays), then with both
     * prepared inside the loop, once per test (the worst case: 1 ray per record) */
    struct isect_fast fast;
    isect_fast_init(&fast, &w);
    struct isect_fast_tri *ft = malloc(BENCH_PAIRS * sizeof *ft);
    struct isect_fast_ray *fr = malloc(BENCH_PAIRS * sizeof *fr);
    if (!ft || !fr) {
        fprintf(out, "bench_isect: out of memory\n");
        free(ft); free(fr); free(t); free(r); free(p); free(sram);
        return 1;
    }
    for (uint32_t k = 0; k < BENCH_PAIRS; k++) {
        isect_fast_tri_prepare(&fast, &t[k], &ft[k]);
        isect_fast_ray_prepare(&fast, &r[k], &fr[k]);
    }
    hits = 0;
    t0 = bench_now();
    for (uint32_t i = 0; i < BENCH_TESTS; i++) {
        struct isect_result res;
        uint32_t k = i % BENCH_PAIRS;
        isect_fast_test(&fast, &ft[k], &fr[k], &res);
        hits += res.hit;
    }
    double fast_secs = bench_now() - t0;
    bench_row(out, "isect_fast_test (prepared inputs)", BENCH_TESTS, fast_secs, hits);
    hits = 0;
    t0 = bench_now();
    for (uint32_t i = 0; i < BENCH_TESTS; i++) {
        struct isect_result res;
        struct isect_fast_tri pt;
        struct isect_fast_ray pr;
        uint32_t k = i % BENCH_PAIRS;
        isect_fast_tri_prepare(&fast, &t[k], &pt);
        isect_fast_ray_prepare(&fast, &r[k], &pr);
        isect_fast_test(&fast, &pt, &pr, &res);
        hits += res.hit;
    }
    double prep_secs = bench_now() - t0;
    bench_row(out, "isect_fast + prepare, every test", BENCH_TESTS, prep_secs, hits);
    fprintf(out, "  fast path vs isect_fixed_ref in this run: %.1fx faster prepared, %.1fx with the prepares\n",
            ref_secs / fast_secs, ref_secs / prep_secs);
    /* 1c. as the intersection chip tests: each record against the three rays of a
     * group (record k, rays k .. k+2, so most are misses), one call per ray and
     * then one isect_fast_test3 call per record */
    double g1_secs = 0, g3_secs = 0;
    for (int form = 0; form < 2; form++) {
        hits = 0;
        t0 = bench_now();
        for (uint32_t i = 0; i < BENCH_TESTS / ISECT_RAYS_PER_TRI; i++) {
            uint32_t k = i % (BENCH_PAIRS - ISECT_RAYS_PER_TRI + 1);
            struct isect_result res[ISECT_RAYS_PER_TRI];
            if (form)
                isect_fast_test3(&fast, &ft[k], &fr[k], res);
            else
                for (unsigned g = 0; g < ISECT_RAYS_PER_TRI; g++) isect_fast_test(&fast, &ft[k], &fr[k + g], &res[g]);
            for (unsigned g = 0; g < ISECT_RAYS_PER_TRI; g++) hits += res[g].hit;
        }
        *(form ? &g3_secs : &g1_secs) = bench_now() - t0;
        bench_row(out, form ? "isect_fast_test3 (record, 3 rays)" : "isect_fast_test x3 (record, 3 rays)",
                  BENCH_TESTS / ISECT_RAYS_PER_TRI * ISECT_RAYS_PER_TRI, form ? g3_secs : g1_secs, hits);
    }
    fprintf(out, "  a record's three rays in one call (the chip's form): %.2fx the three calls\n", g1_secs / g3_secs);

    /* 2. cycle-stepped pipeline, one test entering per clock */
    hits = 0;
    isect_pipe_init(p, &w);
    t0 = bench_now();
    uint64_t done = 0;
    for (uint32_t i = 0; done < BENCH_TESTS; i++) {
        struct isect_pipe_out o;
        uint32_t k = i % BENCH_PAIRS;
        int in = i < BENCH_TESTS;
        isect_pipe_clock(p, in ? &t[k] : NULL, in ? &r[k] : NULL, &o);
        if (o.done) { done++; hits += o.result.hit; }
    }
    bench_row(out, "isect_pipe (cycle-stepped)", BENCH_TESTS, bench_now() - t0, hits);

    /* 3. the unit over an SRAM image: 16384 triangles x 3 rays per group */
    uint32_t ntri = BENCH_PAIRS / 4;
    for (uint32_t i = 0; i < ntri; i++) {
        struct tm3_tri st = {.scale = (uint8_t)t[i].scale};
        for (int k = 0; k < 3; k++) {
            st.v0[k] = (uint32_t)t[i].v0[k];
            st.e1[k] = (int16_t)t[i].e1[k];
            st.e2[k] = (int16_t)t[i].e2[k];
        }
        struct tm3_tri_rec rec;
        tm3_tri_pack(&st, &rec);
        tm3_words_store(sram + tm3_tri_addr(i), rec.w, TM3_TRI_WORDS);
    }
    struct isect_stats st = {0};
    uint64_t cycles = 0, groups = BENCH_TESTS / (3ull * ntri) + 1, found = 0;
    t0 = bench_now();
    for (uint64_t g = 0; g < groups; g++) {
        struct isect_nearest n[3];
        uint64_t c;
        if (isect_group_run(&w, sram, sram_len, 0, ntri, &r[(g * 3) % BENCH_PAIRS], n, &st, &c) != 0) {
            fprintf(out, "bench_isect: group run refused\n");
            break;
        }
        cycles += c;
        found += n[0].valid + n[1].valid + n[2].valid;
    }
    double secs = bench_now() - t0;
    bench_row(out, "isect_group_run (unit, cycles)", st.tests, secs, st.hits);

    /* 3b. the unit's loop as role_isect runs it, before and after the fused form */
    uint8_t *qsram = malloc(sram_len);
    int unit_rc = 1;
    if (qsram) {
        memcpy(qsram, sram, sram_len);
        for (uint32_t i = 0; i < ntri; i++) { /* the quad bit of word 0 */
            uint64_t w0;
            tm3_words_load(qsram + tm3_tri_addr(i), &w0, 1);
            w0 |= 1ull << 58;
            tm3_words_store(qsram + tm3_tri_addr(i), &w0, 1);
        }
        struct bench_unit unit = {.f = &fast, .ft = ft, .fr = fr, .r = r, .sram = sram, .qsram = qsram, .nrec = ntri};
        unit_rc = bench_unit_rows(out, &unit);
    } else {
        fprintf(out, "bench_isect: out of memory\n");
    }
    free(qsram);
    free(ft); free(fr);
    if (unit_rc) {
        free(t); free(r); free(p); free(sram);
        return 1;
    }

    /* 4. double reference */
    hits = 0;
    t0 = bench_now();
    for (uint32_t i = 0; i < BENCH_TESTS; i++) {
        double v[3][3], o[3], d[3];
        struct isect_hit_f64 h;
        uint32_t k = i % BENCH_PAIRS;
        isect_tri_dequantise(&w, &t[k], v);
        for (int j = 0; j < 3; j++) { o[j] = (double)r[k].o[j]; d[j] = (double)r[k].d[j]; }
        isect_ref_double(v, o, d, &h);
        hits += (uint64_t)h.hit;
    }
    bench_row(out, "isect_ref_double", BENCH_TESTS, bench_now() - t0, hits);
    fprintf(out, "  unit model: %llu emulated cycles in %.3f s = %.3g emulated cycles per host second;"
            " %llu of %llu rays found a nearest hit\n",
            (unsigned long long)cycles, secs, (double)cycles / secs, (unsigned long long)found,
            (unsigned long long)(3 * groups));

    free(t); free(r); free(p); free(sram);
    return 0;
}
