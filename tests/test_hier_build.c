/*
 * test_hier_build.c - tests of the bounding-hierarchy builder and the software
 * traversal reference (hostdrv/render/hier_build.c).  Every built image is checked
 * structurally from its bytes alone (headers and nodes decode, levels <= 3,
 * fan-out <= 8, consecutive children, every triangle in exactly one leaf, the
 * records are the compiler's records permuted) and every box is checked for
 * conservativeness exactly, vertex by vertex, on random meshes and on the five
 * built-in scenes.  The exact-rule traversal is compared with brute force over
 * all triangle records (fixed seeds): on random ray groups, many of them aimed at
 * triangle interiors, edges and vertices, and on the jig's own camera rays
 * (render_camera + tm3_camera_ray) of each scene; the paper rule is checked never
 * to lose or invent a hit and never to be nearer.  Every box of every scene is
 * tested against exact integer slab arithmetic (the box entry rule, incl. rays that
 * leave a box exactly through an edge).  Small hand-made scenes pin the two rules'
 * group semantics and counts, and the edge-exit case.  The per-scene tests and
 * hier_build_box_entry print the figures of docs/hierarchy.md (run with -v).
 */
#include "tm3test.h"

#include <math.h>
#include <time.h>

#include "../scenes/scenes.h"
#include "hier_build.h"
#include "isect.h"
#include "mesh.h"
#include "render.h"
#include "scene_compile.h"

/* ---- fixed-seed random inputs ------------------------------------------------ */


enum mesh_kind { MK_SCATTER, MK_CLUSTERS, MK_GROUND, MK_MIXED, MK_COUNT };
static const char *const kind_name[] = {"scatter", "clusters", "ground", "mixed"};

/* A random mesh of n independent triangles: small ones scattered in a cube, ones in
 * a few tight clusters, a flat ground grid (flat leaves), or small ones over a flat
 * ground with a few long slivers. */
static void random_mesh(uint64_t seed, enum mesh_kind kind, uint32_t n, struct mesh *m)
{
    char err[256];
    if (mesh_alloc(m, 3 * n, n, 0, err, sizeof err) != MESH_OK) TM3_FAIL("mesh_alloc: %s", err);
    uint64_t s = seed;
    double cl[8][3];
    for (int c = 0; c < 8; c++)
        for (int a = 0; a < 3; a++) cl[c][a] = 100 * tm3test_unit(&s);
    uint32_t side = (uint32_t)sqrt((double)n / 2);
    if (side < 1) side = 1; /* n = 1: one cell (side 0 would divide by zero below) */
    for (uint32_t i = 0; i < n; i++) {
        double v[3][3];
        if (kind == MK_GROUND || (kind == MK_MIXED && i < n / 4)) {
            /* cells of a flat grid at z = 0 (two triangles a cell, wrapping if n is odd) */
            uint32_t cell = (i / 2) % (side * side), cx = cell % side, cy = cell / side;
            double x0 = 100.0 * cx / side, y0 = 100.0 * cy / side, d = 100.0 / side;
            double q[4][3] = {{x0, y0, 0}, {x0 + d, y0, 0}, {x0 + d, y0 + d, 0}, {x0, y0 + d, 0}};
            int k[2][3] = {{0, 1, 2}, {0, 2, 3}};
            for (int j = 0; j < 3; j++) memcpy(v[j], q[k[i & 1][j]], sizeof v[j]);
        } else {
            double c[3], sz = 2.0;
            if (kind == MK_CLUSTERS) {
                int ci = (int)(tm3test_rng(&s) % 8);
                for (int a = 0; a < 3; a++) c[a] = cl[ci][a] + 5 * tm3test_unit(&s);
            } else {
                for (int a = 0; a < 3; a++) c[a] = 100 * tm3test_unit(&s);
                if (kind == MK_MIXED) c[2] = 1 + 30 * tm3test_unit(&s);
            }
            if (kind == MK_MIXED && i % 97 == 0) sz = 60;
            for (int j = 0; j < 3; j++)
                for (int a = 0; a < 3; a++) v[j][a] = c[a] + sz * (tm3test_unit(&s) - 0.5);
        }
        for (int j = 0; j < 3; j++) {
            for (int a = 0; a < 3; a++) m->verts[3 * i + j][a] = (float)v[j][a];
            m->tris[i][j] = 3 * i + (uint32_t)j;
        }
    }
}

static void scene_or_fail(const char *name, struct mesh *m, struct scene_camera *cam)
{
    char err[512] = "";
    int rc = scene_build(name, m, cam, err, sizeof err);
    if (rc != SCENE_BUILD_OK) TM3_FAIL("scene_build(%s): %s", name, err);
}

/* hier_build with compiler options co (NULL: defaults), failing the test on error. */
static void build_co_or_fail(const struct mesh *m, const struct scene_opts *co, const struct hier_opts *o,
                             struct hier_image *h)
{
    char err[1024] = "";
    int rc = hier_build(m, co, o, h, err, sizeof err);
    if (rc != HIER_OK) TM3_FAIL("hier_build: %s: %s", hier_status_name(rc), err);
}

static void build_or_fail(const struct mesh *m, const struct hier_opts *o, struct hier_image *h)
{
    build_co_or_fail(m, NULL, o, h);
}

/* Ray-group comparison totals (compare_traversal, below). */
struct agree {
    uint64_t rays, hits, ties, paper_diff, paper_ties, interior, interior_hits;
    struct hier_trace_counts exact, paper;
};

static void compare_traversal(const char *name, const struct hier_image *h, uint64_t seed, unsigned ngroups,
                              struct agree *ag);
static void check_meaningful(const struct agree *ag);

/* ---- structural and conservativeness checks, from the image bytes alone ------- */

static void load_rec(const struct hier_image *h, uint32_t r, struct tm3_tri *t)
{
    struct tm3_tri_rec rec;
    CHECK((uint64_t)tm3_tri_addr(r) + TM3_TRI_BYTES <= h->geometry.len);
    tm3_words_load(h->geometry.sram + tm3_tri_addr(r), rec.w, TM3_TRI_WORDS);
    CHECK(tm3_tri_unpack(&rec, t) == 0);
}

/* Subtree record range of node i: [*first, *end), checked contiguous. */
static void subtree_range(const struct hier_image *h, uint32_t i, uint32_t *first, uint32_t *end)
{
    struct tm3_node n;
    CHECK(hier_node_get(h, i, &n) == 0);
    if (n.kind == TM3_NODE_LEAF) {
        *first = n.first_tri;
        *end = n.first_tri + n.ntris;
        return;
    }
    uint32_t f0 = 0, e0 = 0;
    for (uint32_t c = 0; c < n.nchildren; c++) {
        uint32_t f, e;
        subtree_range(h, n.first_child + c, &f, &e);
        if (c == 0) f0 = f;
        else CHECK_EQ_U64(f, e0); /* children's ranges follow each other */
        e0 = e;
    }
    *first = f0;
    *end = e0;
}

/* Everything the format promises (h was built from m with compiler options co,
 * NULL = defaults); returns the number of boxes checked. */
static uint32_t check_image(const struct mesh *m, const struct scene_opts *co, const struct hier_image *h)
{
    uint32_t n = m->ntris;
    /* FPGA 1 header */
    uint64_t hw[TM3_HIER_HDR_WORDS];
    struct tm3_hier_hdr hdr;
    CHECK(h->nodes_len >= TM3_HIER_NODE_BASE);
    tm3_words_load(h->nodes, hw, TM3_HIER_HDR_WORDS);
    CHECK(tm3_hier_hdr_unpack(hw, &hdr) == 0);
    CHECK_EQ_U64(hdr.tri_count, n);
    CHECK_EQ_U64(hdr.node_count, h->node_count);
    CHECK_EQ_U64(hdr.node_base, TM3_HIER_NODE_BASE);
    CHECK(hdr.levels <= TM3_HIER_LEVELS);
    CHECK_EQ_U64(h->nodes_len, TM3_HIER_NODE_BASE + 16ull * hdr.node_count);
    /* FPGA 0 header */
    uint64_t sw[3];
    struct tm3_scene_hdr sh;
    tm3_words_load(h->geometry.sram, sw, 3);
    CHECK(tm3_scene_hdr_unpack(sw, &sh) == 0);
    CHECK_EQ_U64(sh.tri_count, n);
    CHECK_EQ_U64(sh.quad_count, 6ull * (hdr.node_count - 1));
    CHECK_EQ_U64(h->geometry.len, TM3_SCENE_HDR_BYTES + 24ull * (n + sh.quad_count));
    CHECK(h->geometry.len <= TM3_SRAM_BYTES);

    /* nodes: each non-root node has exactly one parent, one level deeper */
    uint32_t nn = hdr.node_count;
    uint8_t *parents = calloc(nn, 1), *covered = calloc(n ? n : 1, 1);
    CHECK(parents && covered);
    uint32_t leaves = 0, maxlevel = 0;
    for (uint32_t i = 0; i < nn; i++) {
        struct tm3_node nd;
        CHECK(hier_node_get(h, i, &nd) == 0);
        if (i == 0) CHECK_EQ_U64(nd.level, 0);
        if (nd.level > maxlevel) maxlevel = nd.level;
        if (nd.kind == TM3_NODE_INNER) {
            CHECK(nd.nchildren >= 1 && nd.nchildren <= TM3_HIER_MAX_CHILDREN);
            CHECK(nd.first_child > i && (uint64_t)nd.first_child + nd.nchildren <= nn);
            for (uint32_t c = nd.first_child; c < nd.first_child + nd.nchildren; c++) {
                struct tm3_node cn;
                CHECK(hier_node_get(h, c, &cn) == 0);
                CHECK_EQ_U64(cn.level, nd.level + 1u);
                CHECK_EQ_U64(parents[c], 0);
                parents[c] = 1;
            }
        } else {
            leaves++;
            CHECK(nd.ntris >= 1 || n == 0);
            CHECK((uint64_t)nd.first_tri + nd.ntris <= n);
            for (uint32_t r = nd.first_tri; r < nd.first_tri + nd.ntris; r++) {
                CHECK_EQ_U64(covered[r], 0); /* in exactly one leaf */
                covered[r] = 1;
            }
        }
    }
    for (uint32_t i = 1; i < nn; i++) CHECK_EQ_U64(parents[i], 1);
    for (uint32_t r = 0; r < n; r++) CHECK_EQ_U64(covered[r], 1);
    CHECK_EQ_U64(leaves, hdr.leaf_count);
    CHECK(maxlevel <= hdr.levels);

    /* records: the compiler's records of mesh triangles tri_order[r]; a permutation */
    struct scene_image ref;
    char err[512];
    CHECK(scene_compile(m, co, &ref, err, sizeof err) == SCENE_OK);
    memset(covered, 0, n ? n : 1);
    for (uint32_t r = 0; r < n; r++) {
        uint32_t t = h->tri_order[r];
        CHECK(t < n);
        CHECK_EQ_U64(covered[t], 0);
        covered[t] = 1;
        CHECK(memcmp(h->geometry.sram + tm3_tri_addr(r), ref.sram + tm3_tri_addr(t), TM3_TRI_BYTES) == 0);
        struct tm3_tri tt;
        load_rec(h, r, &tt);
        CHECK_EQ_U64(tt.quad, 0);
    }
    scene_image_free(&ref);

    /* boxes: six axis-aligned faces, inside the world, every subtree vertex inside */
    for (uint32_t j = 1; j < nn; j++) {
        int64_t lo[3], hi[3];
        CHECK(hier_box_get(h, j, lo, hi) == 0);
        for (int a = 0; a < 3; a++) {
            CHECK(lo[a] >= 0 && hi[a] <= (int64_t)TM3_WORLD_MAX);
            CHECK(hi[a] > lo[a]); /* flat boxes get one granularity unit */
        }
        /* each face is a full face of [lo, hi] */
        unsigned faces = 0;
        for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
            struct tm3_tri q;
            load_rec(h, tm3_box_record(n, j) + f, &q);
            CHECK_EQ_U64(q.quad, 1);
            int64_t g = (int64_t)1 << (4 * q.scale);
            int64_t nrm[3] = {(int64_t)q.e1[1] * q.e2[2] - (int64_t)q.e1[2] * q.e2[1],
                              (int64_t)q.e1[2] * q.e2[0] - (int64_t)q.e1[0] * q.e2[2],
                              (int64_t)q.e1[0] * q.e2[1] - (int64_t)q.e1[1] * q.e2[0]};
            for (int a = 0; a < 3; a++) {
                int64_t c0 = q.v0[a], c1 = q.v0[a] + (int64_t)(q.e1[a] + q.e2[a]) * g;
                int64_t mn = c0 < c1 ? c0 : c1, mx = c0 < c1 ? c1 : c0;
                if (mn == mx) {
                    CHECK(mn == lo[a] || mn == hi[a]);
                    faces |= 1u << (2 * a + (mn == hi[a]));
                    CHECK(mn == hi[a] ? nrm[a] > 0 : nrm[a] < 0); /* e1 x e2 points out of the box */
                } else {
                    CHECK_EQ_I64(mn, lo[a]);
                    CHECK_EQ_I64(mx, hi[a]);
                }
            }
        }
        CHECK_EQ_U64(faces, 0x3f);
        uint32_t first, end;
        subtree_range(h, j, &first, &end);
        for (uint32_t r = first; r < end; r++) {
            struct tm3_tri t;
            load_rec(h, r, &t);
            int64_t g = (int64_t)1 << (4 * t.scale);
            for (int a = 0; a < 3; a++) {
                int64_t v[3] = {t.v0[a], t.v0[a] + (int64_t)t.e1[a] * g, t.v0[a] + (int64_t)t.e2[a] * g};
                for (int k = 0; k < 3; k++)
                    if (v[k] < lo[a] || v[k] > hi[a])
                        TM3_FAIL("record %u vertex %d %c = %lld outside node %u's box [%lld, %lld]", r, k,
                                 "xyz"[a], (long long)v[k], j, (long long)lo[a], (long long)hi[a]);
            }
        }
    }
    free(parents);
    free(covered);
    return nn - 1;
}

/* One line of build statistics (the figures of docs/hierarchy.md). */
static void print_stats(const char *name, const struct hier_image *h)
{
    const struct hier_stats *s = &h->stats;
    printf("%-12s tris %6u levels %u nodes %5u (L0 %u L1 %u L2 %u L3 %u) leaves %4u (L1 %u L2 %u L3 %u) size "
           "%u/%.1f/%u target %u | box area %.2f sah %.1f crossings %.3f vol ratio %.1f | scales %u/%u/%u/%u | "
           "bytes %llu + %llu | %.3f s\n",
           name, h->tri_count, s->levels, s->nodes, s->nodes_per_level[0], s->nodes_per_level[1],
           s->nodes_per_level[2], s->nodes_per_level[3], s->leaves, s->leaves_per_level[1], s->leaves_per_level[2],
           s->leaves_per_level[3], s->leaf_min, s->leaf_mean, s->leaf_max, s->leaf_target, s->box_area_rel,
           s->sah_cost, s->leaf_crossings, s->volume_ratio, s->box_scale_hist[0], s->box_scale_hist[1],
           s->box_scale_hist[2], s->box_scale_hist[3], (unsigned long long)s->geometry_bytes,
           (unsigned long long)s->node_bytes, s->build_seconds);
}

/* ---- tests ------------------------------------------------------------------ */

TM3_TEST(hier_build_random_meshes)
{
    static const uint32_t sizes[] = {1, 2, 7, 9, 100, 513, 2000, 4097};
    static const unsigned fan[] = {8, 2, 3, 5, 8, 7, 8, 4};
    uint64_t seed = 0x4e1e5eedull;
    for (int k = 0; k < MK_COUNT; k++)
        for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
            struct mesh m;
            random_mesh(seed++, (enum mesh_kind)k, sizes[i], &m);
            struct hier_opts o = hier_opts_default();
            o.max_children = fan[i];
            struct hier_image h;
            build_or_fail(&m, &o, &h);
            check_image(&m, NULL, &h);
            CHECK(h.stats.levels <= 3);
            for (uint32_t j = 0; j < h.node_count; j++) {
                struct tm3_node nd;
                CHECK(hier_node_get(&h, j, &nd) == 0);
                CHECK(nd.nchildren <= fan[i]);
            }
            /* auto levels: the fewest that can reach the target, and then it is reached */
            uint32_t lt = h.stats.leaf_target, lv = h.stats.levels;
            CHECK_EQ_U64(lt, hier_default_leaf_target(sizes[i]));
            uint64_t below = lt, cap = lt; /* leaves of fan^(lv-1) and fan^lv full leaves */
            for (uint32_t l = 0; l < lv; l++) {
                below = cap;
                cap *= fan[i];
            }
            if (lv > 0) CHECK(sizes[i] > below);
            if (lv < 3 || sizes[i] <= cap) CHECK(h.stats.leaf_max <= lt);
            CHECK(h.stats.leaf_min >= 1);
            CHECK(fabs(h.stats.leaf_mean * h.stats.leaves - sizes[i]) < 1e-6 * sizes[i]);
            if (sizes[i] == 4097) print_stats(kind_name[k], &h);
            hier_image_free(&h);
            mesh_free(&m);
        }
}

TM3_TEST(hier_build_options)
{
    struct mesh m;
    random_mesh(77, MK_MIXED, 3000, &m);
    char err[1024];
    struct hier_image h;
    /* every explicit level count and a few leaf targets */
    for (unsigned levels = 0; levels <= 3; levels++)
        for (unsigned lt = 1; lt <= 1000; lt *= 10) {
            struct hier_opts o = hier_opts_default();
            o.levels = levels;
            o.leaf_target = lt;
            build_or_fail(&m, &o, &h);
            check_image(&m, NULL, &h);
            CHECK_EQ_U64(h.stats.levels, levels);
            if (levels == 0) {
                CHECK_EQ_U64(h.node_count, 1);
                CHECK_EQ_U64(h.stats.leaf_max, 3000);
            }
            hier_image_free(&h);
        }
    /* auto levels: the fewest that reach the target */
    struct hier_opts o = hier_opts_default();
    o.leaf_target = 3000;
    build_or_fail(&m, &o, &h);
    CHECK_EQ_U64(h.stats.levels, 0);
    hier_image_free(&h);
    o.leaf_target = 375; /* 3000 / 8 */
    build_or_fail(&m, &o, &h);
    CHECK_EQ_U64(h.stats.levels, 1);
    CHECK_EQ_U64(h.stats.leaves, 8);
    CHECK_EQ_U64(h.stats.leaf_max, 375);
    hier_image_free(&h);
    /* 2 levels hold at most 64 leaves: 47 x 64 = 3008 >= 3000 reaches the target, 46 x 64 =
     * 2944 does not, so 46 needs a third level (the boundary, on both sides) */
    o.leaf_target = 47;
    build_or_fail(&m, &o, &h);
    CHECK_EQ_U64(h.stats.levels, 2);
    CHECK(h.stats.leaf_max <= 47);
    CHECK(h.stats.leaves <= 64);
    hier_image_free(&h);
    o.leaf_target = 46;
    build_or_fail(&m, &o, &h);
    CHECK_EQ_U64(h.stats.levels, 3);
    CHECK(h.stats.leaf_max <= 46);
    CHECK(h.stats.nodes_per_level[3] > 0);
    hier_image_free(&h);
    /* fan-out 2 under auto levels: 3000 / 2^3 = 375 per leaf at most with 3 levels */
    o.leaf_target = 375;
    o.max_children = 2;
    build_or_fail(&m, &o, &h);
    check_image(&m, NULL, &h);
    CHECK_EQ_U64(h.stats.levels, 3);
    CHECK_EQ_U64(h.stats.leaves, 8);
    CHECK_EQ_U64(h.stats.leaf_max, 375);
    hier_image_free(&h);
    o.leaf_target = 374; /* cannot be reached in 3 levels: the leaves stay bigger */
    build_or_fail(&m, &o, &h);
    CHECK_EQ_U64(h.stats.levels, 3);
    CHECK_EQ_U64(h.stats.leaf_max, 375);
    hier_image_free(&h);
    o.max_children = 0; /* 0 = 8 */
    CHECK_EQ_U64(hier_default_leaf_target(2048), 8);
    CHECK_EQ_U64(hier_default_leaf_target(51200), 100);
    CHECK_EQ_U64(hier_default_leaf_target(30848), 61);
    /* bad options */
    o = hier_opts_default();
    o.max_children = 9;
    CHECK_EQ_U64(hier_build(&m, NULL, &o, &h, err, sizeof err), HIER_E_ARG);
    CHECK_STR_CONTAINS(err, "max_children 9");
    o.max_children = 1;
    CHECK_EQ_U64(hier_build(&m, NULL, &o, &h, err, sizeof err), HIER_E_ARG);
    o = hier_opts_default();
    o.levels = 4;
    CHECK_EQ_U64(hier_build(&m, NULL, &o, &h, err, sizeof err), HIER_E_ARG);
    CHECK_STR_CONTAINS(err, "levels 4");
    o = hier_opts_default();
    o.strategy = 7;
    CHECK_EQ_U64(hier_build(&m, NULL, &o, &h, err, sizeof err), HIER_E_ARG);
    /* NULL options are the defaults */
    struct hier_image h2;
    CHECK_EQ_U64(hier_build(&m, NULL, NULL, &h2, err, sizeof err), HIER_OK);
    o = hier_opts_default();
    build_or_fail(&m, &o, &h);
    CHECK_EQ_U64(h.geometry.len, h2.geometry.len);
    CHECK(memcmp(h.geometry.sram, h2.geometry.sram, h.geometry.len) == 0);
    hier_image_free(&h);
    hier_image_free(&h2);
    mesh_free(&m);
}

TM3_TEST(hier_build_flat_and_huge_boxes)
{
    /* a flat ground: every box is one granularity unit thick in z */
    struct mesh m;
    random_mesh(5, MK_GROUND, 800, &m);
    struct hier_image h;
    build_or_fail(&m, NULL, &h);
    check_image(&m, NULL, &h);
    for (uint32_t j = 1; j < h.node_count; j++) {
        int64_t lo[3], hi[3];
        struct tm3_tri q;
        CHECK(hier_box_get(&h, j, lo, hi) == 0);
        load_rec(&h, tm3_box_record(h.tri_count, j), &q);
        CHECK_EQ_I64(hi[2] - lo[2], (int64_t)1 << (4 * q.scale));
    }
    /* a ray straight down onto the ground finds it through the flat boxes */
    struct tm3_ray ray[3] = {{.o = {1u << 27, 1u << 27, (1u << 27) + 1000000}, .d = {100, 37, -32767}}};
    struct tm3_hit hit[3];
    CHECK(hier_trace_ref(&h, ray, 1, 1, hit, NULL) == 0);
    CHECK_EQ_U64(hit[0].hit, 1);
    CHECK(hier_trace_ref(&h, ray, 1, 0, hit, NULL) == 0);
    CHECK_EQ_U64(hit[0].hit, 1);
    hier_image_free(&h);
    mesh_free(&m);

    /* two triangles each spanning the whole scene: boxes of ~32767 x 4096 units */
    char err[256];
    CHECK(mesh_alloc(&m, 6, 2, 0, err, sizeof err) == MESH_OK);
    float v[6][3] = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0.5f}, {1, 1, 0}, {0, 1, 0}, {1, 0, 0.5f}};
    memcpy(m.verts, v, sizeof v);
    for (uint32_t i = 0; i < 6; i++) m.tris[i / 3][i % 3] = i;
    struct hier_opts o = hier_opts_default();
    o.levels = 1;
    o.leaf_target = 1;
    build_or_fail(&m, &o, &h);
    check_image(&m, NULL, &h);
    CHECK_EQ_U64(h.node_count, 3);
    CHECK_EQ_U64(h.stats.box_scale_hist[3], 2);
    hier_image_free(&h);
    mesh_free(&m);

    /* a box 32768 units of 4096 long (one more than an offset holds): at a fill just
     * over 1 the longest side is 32767.66 units; the second child {long T3, T2 at the
     * far end} spans all of it, so its faces are spanned from the far side (-32768) */
    CHECK(mesh_alloc(&m, 9, 3, 0, err, sizeof err) == MESH_OK);
    float w[9][3] = {{0, 0, 0},    {0.01f, 0, 0},    {0, 0.01f, 0.01f},  /* T1 */
                     {0, 0.5f, 0}, {0.9f, 0.5f, 0},  {0.45f, 0.6f, 0.1f}, /* T3 */
                     {1, 0, 0},    {0.99f, 0.01f, 0}, {1, 0, 0.01f}};     /* T2 */
    memcpy(m.verts, w, sizeof w);
    for (uint32_t i = 0; i < 9; i++) m.tris[i / 3][i % 3] = i;
    struct scene_opts co = scene_opts_default();
    co.fill = 1.00002;
    o.max_children = 2;
    build_co_or_fail(&m, &co, &o, &h);
    check_image(&m, &co, &h);
    CHECK_EQ_U64(h.node_count, 3);
    int64_t lo[3], hi[3];
    CHECK(hier_box_get(&h, 2, lo, hi) == 0);
    CHECK_EQ_I64(hi[0] - lo[0], 32768ll * 4096);
    unsigned far_side = 0;
    for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
        struct tm3_tri q;
        load_rec(&h, tm3_box_record(h.tri_count, 2) + f, &q);
        far_side += q.e1[0] == TM3_OFFSET_MIN || q.e2[0] == TM3_OFFSET_MIN;
    }
    CHECK_EQ_U64(far_side, 4); /* the four faces parallel to x */
    struct agree ag;
    compare_traversal("32768 units", &h, 0x3276, 300, &ag);
    check_meaningful(&ag);
    hier_image_free(&h);
    mesh_free(&m);
}

/* The same mesh (built twice, so at different addresses) gives the same bytes. */
TM3_TEST(hier_build_deterministic)
{
    for (size_t i = 0; i < scene_count() + 2; i++) {
        struct mesh m1, m2;
        const char *name = i < scene_count() ? scene_name(i) : i == scene_count() ? "mixed" : "clusters";
        if (i < scene_count()) {
            scene_or_fail(name, &m1, NULL);
            scene_or_fail(name, &m2, NULL);
        } else {
            enum mesh_kind k = i == scene_count() ? MK_MIXED : MK_CLUSTERS;
            random_mesh(31337, k, 5000, &m1);
            random_mesh(31337, k, 5000, &m2);
        }
        struct hier_image a, b;
        build_or_fail(&m1, NULL, &a);
        build_or_fail(&m2, NULL, &b);
        CHECK_EQ_U64(a.geometry.len, b.geometry.len);
        CHECK_EQ_U64(a.nodes_len, b.nodes_len);
        CHECK(memcmp(a.geometry.sram, b.geometry.sram, a.geometry.len) == 0);
        CHECK(memcmp(a.nodes, b.nodes, a.nodes_len) == 0);
        CHECK(memcmp(a.tri_order, b.tri_order, 4 * (size_t)a.tri_count) == 0);
        printf("%-12s %u triangles, %u nodes: identical images (%zu + %zu bytes)\n", name, a.tri_count,
               a.node_count, a.geometry.len, a.nodes_len);
        hier_image_free(&a);
        hier_image_free(&b);
        mesh_free(&m1);
        mesh_free(&m2);
    }
}

TM3_TEST(hier_build_too_big)
{
    char err[1024];
    struct mesh m;
    struct hier_image h;
    /* the triangles alone fill the SRAM: the boxes do not fit */
    tm3test_strip_mesh(&m, TM3_SCENE_MAX_TRIS);
    CHECK_EQ_U64(hier_build(&m, NULL, NULL, &h, err, sizeof err), HIER_E_TOO_BIG);
    printf("%s\n", err);
    CHECK_STR_CONTAINS(err, "FPGA 0 SRAM");
    CHECK_STR_CONTAINS(err, "bytes too many");
    CHECK_STR_CONTAINS(err, "raise --leaf-target");
    CHECK(h.nodes == NULL && h.geometry.sram == NULL);
    /* the same mesh as one root leaf fits exactly */
    struct hier_opts o = hier_opts_default();
    o.levels = 0;
    CHECK_EQ_U64(hier_build(&m, NULL, &o, &h, err, sizeof err), HIER_OK);
    CHECK_EQ_U64(h.geometry.len, TM3_SRAM_BYTES - 8);
    hier_image_free(&h);
    mesh_free(&m);
    /* more triangles than the SRAM holds: the compiler's refusal */
    tm3test_strip_mesh(&m, TM3_SCENE_MAX_TRIS + 1);
    CHECK_EQ_U64(hier_build(&m, NULL, NULL, &h, err, sizeof err), HIER_E_TOO_BIG);
    printf("%s\n", err);
    CHECK_STR_CONTAINS(err, "too many");
    mesh_free(&m);
    /* a smaller budget given by the scene options: by how much */
    random_mesh(9, MK_SCATTER, 1000, &m);
    struct scene_opts so = scene_opts_default();
    so.max_bytes = TM3_SCENE_HDR_BYTES + 1000 * TM3_TRI_BYTES + 100;
    CHECK_EQ_U64(hier_build(&m, &so, NULL, &h, err, sizeof err), HIER_E_TOO_BIG);
    printf("%s\n", err);
    CHECK_STR_CONTAINS(err, "bytes too many");
    mesh_free(&m);
}

/* ---- traversal against brute force ----------------------------------------------- */

/* The triangle records of h, decoded (the caller frees them). */
static struct tm3_tri *load_recs(const struct hier_image *h)
{
    struct tm3_tri *recs = malloc((size_t)(h->tri_count ? h->tri_count : 1) * sizeof *recs);
    CHECK(recs);
    for (uint32_t i = 0; i < h->tri_count; i++) load_rec(h, i, &recs[i]);
    return recs;
}

/* Nearest hit of ray over all triangle records, in record order (the brute-force unit). */
static void brute_force(const struct hier_image *h, const struct tm3_tri *recs, const struct tm3_ray *ray,
                        struct tm3_hit *out)
{
    struct isect_widths w = isect_widths_default();
    struct isect_ray r;
    isect_ray_from_scene(ray, &r);
    struct isect_nearest nr;
    isect_nearest_reset(&nr);
    for (uint32_t i = 0; i < h->tri_count; i++) {
        struct isect_tri t;
        isect_tri_from_scene(&recs[i], i, &t);
        struct isect_result res;
        isect_fixed_ref(&w, &t, &r, &res);
        isect_nearest_update(&nr, &res);
    }
    isect_nearest_to_hit(&nr, out);
}

/* World bounds of the triangle records. */
static void record_bounds(const struct hier_image *h, const struct tm3_tri *recs, double lo[3], double hi[3])
{
    for (int a = 0; a < 3; a++) { lo[a] = 1e30; hi[a] = -1e30; }
    for (uint32_t i = 0; i < h->tri_count; i++)
        for (int a = 0; a < 3; a++) {
            double g = (double)(1u << (4 * recs[i].scale)), v0 = recs[i].v0[a];
            double v[3] = {v0, v0 + recs[i].e1[a] * g, v0 + recs[i].e2[a] * g};
            for (int k = 0; k < 3; k++) {
                if (v[k] < lo[a]) lo[a] = v[k];
                if (v[k] > hi[a]) hi[a] = v[k];
            }
        }
}

/* The fixed-point ray from o towards tgt (world units): origin rounded and clamped to
 * the world, direction scaled so its largest component is +-32767. */
static void make_ray(const double o[3], const double tgt[3], uint32_t id, struct tm3_ray *r)
{
    double d[3], mx = 0;
    for (int a = 0; a < 3; a++) {
        d[a] = tgt[a] - o[a];
        if (fabs(d[a]) > mx) mx = fabs(d[a]);
    }
    if (mx == 0) { d[0] = 1; mx = 1; }
    memset(r, 0, sizeof *r);
    for (int a = 0; a < 3; a++) {
        double c = floor(o[a] + 0.5);
        if (c < 0) c = 0;
        if (c > TM3_WORLD_MAX) c = TM3_WORLD_MAX;
        r->o[a] = (uint32_t)c;
        r->d[a] = (int16_t)lround(d[a] / mx * 32767);
    }
    r->id = id;
}

enum aim { AIM_NONE, AIM_INTERIOR, AIM_VERTEX, AIM_EDGE };

/* A point of record t (world units): an interior point, a vertex or a point on an edge. */
static void record_point(uint64_t *s, const struct tm3_tri *t, enum aim kind, double p[3])
{
    double g = (double)(1u << (4 * t->scale)), a, b;
    if (kind == AIM_VERTEX) {
        unsigned v = (unsigned)(tm3test_rng(s) % 3);
        a = v == 1;
        b = v == 2;
    } else if (kind == AIM_EDGE) {
        double x = tm3test_unit(s);
        unsigned e = (unsigned)(tm3test_rng(s) % 3);
        a = e == 1 ? 0 : x;
        b = e == 0 ? 0 : e == 1 ? x : 1 - x;
    } else {
        do {
            a = tm3test_unit(s);
            b = tm3test_unit(s);
        } while (a < 0.02 || b < 0.02 || a + b > 0.96);
    }
    for (int k = 0; k < 3; k++) p[k] = t->v0[k] + (a * t->e1[k] + b * t->e2[k]) * g;
}

/* A random group.  Every second group aims its rays at points of random triangle
 * records (interior points, vertices - which lie on box faces - and edge points);
 * the others aim at random points of the bounds, 3 rays from one eye to nearby
 * targets (coherent) or 3 independent rays.  Eyes lie around the bounds (3 in 4)
 * or inside them; an axis of (nearly) zero extent gets a quarter of the longest
 * extent of room, so that eyes are not in the plane of a flat scene.  Every fifth group is
 * axis-parallel: each ray runs along one axis through its target, exactly.
 * Returns the mask of rays aimed at a triangle interior from off-axis eyes. */
static unsigned random_group(uint64_t *s, const double lo[3], const double hi[3], const struct tm3_tri *recs,
                             uint32_t nrec, struct tm3_ray rays[3])
{
    int aimed = (tm3test_rng(s) & 1) != 0, coherent = (tm3test_rng(s) & 1) != 0, axial = tm3test_rng(s) % 5 == 0;
    double room[3], longest = 0;
    for (int a = 0; a < 3; a++)
        if (hi[a] - lo[a] > longest) longest = hi[a] - lo[a];
    for (int a = 0; a < 3; a++) room[a] = fmax(hi[a] - lo[a], 0.25 * longest) + 1;
    double eye[3], tgt[3];
    unsigned interior = 0;
    for (int r = 0; r < 3; r++) {
        enum aim kind = AIM_NONE;
        if (aimed && nrec) {
            kind = (enum aim)(1 + tm3test_rng(s) % 3);
            record_point(s, &recs[tm3test_rng(s) % nrec], kind, tgt);
        } else if (r == 0 || !coherent || axial) {
            for (int a = 0; a < 3; a++) tgt[a] = lo[a] + (hi[a] - lo[a] + 1) * tm3test_unit(s);
        } else {
            for (int a = 0; a < 3; a++) tgt[a] += 0.01 * room[a] * (tm3test_unit(s) - 0.5);
        }
        if (axial) {
            int ax = (int)(tm3test_rng(s) % 3), far = (int)(tm3test_rng(s) & 1);
            memcpy(eye, tgt, sizeof eye);
            eye[ax] = far ? hi[ax] + 0.3 * room[ax] : lo[ax] - 0.3 * room[ax];
            for (int a = 0; a < 3; a++) eye[a] = floor(eye[a] + 0.5); /* the ray passes through tgt exactly
                                                                        when tgt is a grid point */
        } else if (r == 0 || !coherent) {
            int inside = tm3test_rng(s) % 4 == 0;
            for (int a = 0; a < 3; a++) {
                double mid = 0.5 * (lo[a] + hi[a]);
                eye[a] = inside ? mid + room[a] * (tm3test_unit(s) - 0.5)
                                : lo[a] - 0.4 * room[a] + (hi[a] - lo[a] + 0.8 * room[a]) * tm3test_unit(s);
            }
        }
        make_ray(eye, tgt, (uint32_t)r, &rays[r]);
        if (kind == AIM_INTERIOR && !axial) interior |= 1u << r;
    }
    return interior;
}

/* Trace ngroups random groups through h under both rules: the exact rule must give
 * brute force's hit and t (a different triangle only on a tie in t); the paper rule
 * must hit exactly when brute force does, never nearer. */
static void compare_traversal(const char *name, const struct hier_image *h, uint64_t seed, unsigned ngroups,
                              struct agree *ag)
{
    struct tm3_tri *recs = load_recs(h);
    double lo[3], hi[3];
    record_bounds(h, recs, lo, hi);
    uint64_t s = seed;
    memset(ag, 0, sizeof *ag);
    for (unsigned g = 0; g < ngroups; g++) {
        struct tm3_ray rays[3];
        unsigned interior = random_group(&s, lo, hi, recs, h->tri_count, rays);
        unsigned nrays = 3 - (g % 7 == 0) - (g % 13 == 0); /* some partial groups */
        struct tm3_hit ex[3], pa[3];
        CHECK(hier_trace_ref(h, rays, nrays, 1, ex, &ag->exact) == 0);
        CHECK(hier_trace_ref(h, rays, nrays, 0, pa, &ag->paper) == 0);
        for (unsigned r = 0; r < 3; r++) {
            if (r >= nrays) {
                CHECK_EQ_U64(ex[r].hit, 0);
                CHECK_EQ_U64(pa[r].hit, 0);
                continue;
            }
            struct tm3_hit bf;
            brute_force(h, recs, &rays[r], &bf);
            ag->rays++;
            ag->hits += bf.hit;
            if (interior >> r & 1) {
                ag->interior++;
                ag->interior_hits += bf.hit;
            }
            if (ex[r].hit != bf.hit || ex[r].t != bf.t)
                TM3_FAIL("%s group %u ray %u (o %u %u %u d %d %d %d): exact traversal hit %u t %u tri %u, "
                         "brute force hit %u t %u tri %u", name, g, r, rays[r].o[0], rays[r].o[1], rays[r].o[2],
                         rays[r].d[0], rays[r].d[1], rays[r].d[2], ex[r].hit, ex[r].t, ex[r].tri_id, bf.hit,
                         bf.t, bf.tri_id);
            if (ex[r].tri_id != bf.tri_id) ag->ties++; /* same t: a different triangle on a tie */
            CHECK_EQ_U64(pa[r].hit, bf.hit);             /* the paper rule never loses or invents a hit */
            if (pa[r].t != bf.t) {
                ag->paper_diff++;
                CHECK(pa[r].t > bf.t);                   /* never nearer than the nearest */
            } else if (pa[r].tri_id != bf.tri_id) {
                ag->paper_ties++;
            }
        }
    }
    printf("%-12s %u random groups, %llu rays, %llu hits (%llu of %llu interior-aimed): exact = brute force "
           "(%llu ties on t); paper rule farther on %llu (%.2f%% of hits) | per group exact %.1f boxes %.2f "
           "leaves %.1f tris, paper %.1f boxes %.2f leaves %.1f tris\n",
           name, ngroups, (unsigned long long)ag->rays, (unsigned long long)ag->hits,
           (unsigned long long)ag->interior_hits, (unsigned long long)ag->interior, (unsigned long long)ag->ties,
           (unsigned long long)ag->paper_diff, ag->hits ? 100.0 * ag->paper_diff / ag->hits : 0.0,
           (double)ag->exact.node_tests / ngroups, (double)ag->exact.leaf_tests / ngroups,
           (double)ag->exact.tri_tests / ngroups, (double)ag->paper.node_tests / ngroups,
           (double)ag->paper.leaf_tests / ngroups, (double)ag->paper.tri_tests / ngroups);
    free(recs);
}

/* The rays are meaningful: a good share hits, and rays aimed at triangle interiors
 * from off-axis eyes nearly all hit something (the 16-bit direction may just miss
 * a small triangle, then usually hits another). */
static void check_meaningful(const struct agree *ag)
{
    CHECK(ag->hits > ag->rays / 4);
    CHECK(ag->interior > ag->rays / 20);
    CHECK(ag->interior_hits * 10 >= ag->interior * 9);
}

TM3_TEST(hier_build_traversal_random)
{
    static const uint32_t sizes[MK_COUNT] = {1500, 2000, 1200, 2500};
    for (int k = 0; k < MK_COUNT; k++) {
        struct mesh m;
        random_mesh(1000 + (uint64_t)k, (enum mesh_kind)k, sizes[k], &m);
        struct hier_opts o = hier_opts_default();
        o.max_children = k == 2 ? 3 : 8;
        struct hier_image h;
        build_or_fail(&m, &o, &h);
        struct agree ag;
        compare_traversal(kind_name[k], &h, 0xabc0 + (uint64_t)k, 600, &ag);
        check_meaningful(&ag);
        hier_image_free(&h);
        mesh_free(&m);
    }
    /* a root leaf and a one-level hierarchy: the same answers; a root leaf has one
     * leaf, so the paper rule is exact there */
    struct mesh m;
    random_mesh(4242, MK_CLUSTERS, 600, &m);
    for (unsigned levels = 0; levels <= 1; levels++) {
        struct hier_opts o = hier_opts_default();
        o.levels = levels;
        struct hier_image h;
        build_or_fail(&m, &o, &h);
        struct agree ag;
        compare_traversal(levels ? "1 level" : "root leaf", &h, 0x5151, 200, &ag);
        check_meaningful(&ag);
        if (levels == 0) {
            CHECK_EQ_U64(ag.paper_diff, 0);
            CHECK_EQ_U64(ag.exact.node_tests, 0);
            CHECK_EQ_U64(ag.exact.requests, 200); /* one request (the root leaf) per group */
        }
        hier_image_free(&h);
    }
    mesh_free(&m);
}

/* ---- the group rules on a hand-made scene ---------------------------------------- */

/* Two leaves seen along +x from x = -10: a slanted triangle A whose box starts at
 * x = 0 but which the ray meets at x = 9, and a small triangle B facing the ray at
 * x = bx.  Box A is entered first.  The paper rule ends the ray in leaf A; the
 * exact rule goes on to leaf B when B's box is entered before x = 9. */
static void two_leaf_mesh(double bx, struct mesh *m)
{
    char err[256];
    CHECK(mesh_alloc(m, 6, 2, 0, err, sizeof err) == MESH_OK);
    float v[6][3] = {{0, -3, -18}, {0, 3, -18}, {10, 0, 2},                          /* A: x = 9 + z / 2 */
                     {(float)bx, -1, -1}, {(float)bx, 1, -1}, {(float)bx, 0, 1}};   /* B */
    memcpy(m->verts, v, sizeof v);
    for (uint32_t i = 0; i < 6; i++) m->tris[i / 3][i % 3] = i;
}

/* m built one level deep (leaf_target; max_children, 0 for the default) and
 * checked: a root and two leaves. */
static void build_two_leaves(const struct mesh *m, unsigned leaf_target, unsigned max_children, struct hier_image *h)
{
    struct hier_opts o = hier_opts_default();
    o.levels = 1;
    o.leaf_target = leaf_target;
    if (max_children) o.max_children = max_children;
    build_or_fail(m, &o, h);
    check_image(m, NULL, h);
    CHECK_EQ_U64(h->node_count, 3);
}

TM3_TEST(hier_build_trace_rules)
{
    for (int far = 0; far <= 1; far++) {
        struct mesh m;
        two_leaf_mesh(far ? 9.8 : 5, &m);
        struct hier_image h;
        build_two_leaves(&m, 1, 0, &h);
        /* records in leaf order: which record is A, which B */
        uint32_t rec_a = h.tri_order[0] == 0 ? 0 : 1, rec_b = 1 - rec_a;
        double eye[3] = {-10, 0, 0}, dir[3] = {1, 0, 0};
        struct tm3_ray rays[3];
        CHECK(scene_ray_to_fixed(&h.geometry.world, eye, dir, 7, &rays[0]) == 0);
        struct tm3_hit pa[3], ex[3];
        struct hier_trace_counts cp = {0}, ce = {0};
        CHECK(hier_trace_ref(&h, rays, 1, 0, pa, &cp) == 0);
        CHECK(hier_trace_ref(&h, rays, 1, 1, ex, &ce) == 0);
        CHECK_EQ_U64(pa[0].hit, 1);
        CHECK_EQ_U64(ex[0].hit, 1);
        CHECK_EQ_U64(pa[0].tri_id, rec_a);             /* the paper rule stops in the first leaf hit */
        CHECK_EQ_U64(ex[0].tri_id, far ? rec_a : rec_b); /* the exact rule finds the nearer B */
        /* paper: root (2 boxes), leaf A; done */
        CHECK_EQ_U64(cp.requests, 2);
        CHECK_EQ_U64(cp.node_tests, 2);
        CHECK_EQ_U64(cp.leaf_tests, 1);
        CHECK_EQ_U64(cp.tri_tests, 1);
        CHECK_EQ_U64(cp.pops, 1);
        /* exact: B's box entered before A's hit -> leaf B too; else B is never popped */
        CHECK_EQ_U64(ce.requests, far ? 2 : 3);
        CHECK_EQ_U64(ce.node_tests, 2);
        CHECK_EQ_U64(ce.leaf_tests, far ? 1 : 2);
        CHECK_EQ_U64(ce.pops, far ? 1 : 2);
        if (!far) CHECK(ex[0].t < pa[0].t);
        /* slots past nrays are misses; a group of three (one ray missing everything) */
        double up[3] = {1, 0, 40};
        CHECK(scene_ray_to_fixed(&h.geometry.world, eye, up, 8, &rays[1]) == 0);
        rays[2] = rays[0];
        CHECK(hier_trace_ref(&h, rays, 3, 1, ex, NULL) == 0);
        CHECK_EQ_U64(ex[1].hit, 0);
        CHECK_EQ_U64(ex[2].tri_id, ex[0].tri_id);
        CHECK(hier_trace_ref(&h, rays, 2, 1, ex, NULL) == 0);
        CHECK_EQ_U64(ex[2].hit, 0);
        /* malformed input: no rays, too many, a node record no builder writes */
        CHECK(hier_trace_ref(&h, rays, 0, 1, ex, NULL) == -1);
        CHECK(hier_trace_ref(&h, rays, 4, 1, ex, NULL) == -1);
        struct hier_image bad = h;
        bad.nodes = malloc(h.nodes_len);
        CHECK(bad.nodes);
        memcpy(bad.nodes, h.nodes, h.nodes_len);
        bad.nodes[TM3_HIER_NODE_BASE + 3] = 0xff; /* node 0, reserved byte of word 0 */
        CHECK(hier_trace_ref(&bad, rays, 1, 1, ex, NULL) == -1);
        free(bad.nodes);
        hier_image_free(&h);
        mesh_free(&m);
    }
}

/* A ray that starts inside box B and leaves it exactly through an edge hits two of
 * B's quads at one point.  Counting hit quads (odd = inside) would take that exit
 * as B's entry distance; box C, entered earlier, is then traced first, its hit ends
 * the ray, and B's nearer triangle is lost.  The entry rule (only quads the ray
 * enters through give the entry distance; none: the ray starts inside) keeps it.
 * B = {T3, T1}: T3 sets B's x-hi and y-hi, T1 is hit first; C = {T2, T4}: T2 is hit
 * second, T4 moves C's centroid to the right. */
TM3_TEST(hier_build_exact_edge_exit)
{
    struct mesh m;
    char err[256];
    CHECK(mesh_alloc(&m, 12, 4, 0, err, sizeof err) == MESH_OK);
    float v[12][3] = {{0, 0, -1},          {4, 0, 1},           {0, 4, 1},          /* T3 */
                      {2.8f, 2.2f, -0.3f}, {2.2f, 2.8f, -0.3f}, {2.5f, 2.5f, 0.4f}, /* T1: x + y = 5 */
                      {3.8f, 3.2f, -0.3f}, {3.2f, 3.8f, -0.3f}, {3.5f, 3.5f, 0.4f}, /* T2: x + y = 7 */
                      {10, 3, -1},         {10.5f, 3, 1},       {10, 3.5f, 0}};     /* T4 */
    memcpy(m.verts, v, sizeof v);
    for (uint32_t i = 0; i < 12; i++) m.tris[i / 3][i % 3] = i;
    struct hier_image h;
    build_two_leaves(&m, 2, 2, &h);
    struct tm3_node n1;
    CHECK(hier_node_get(&h, 1, &n1) == 0);
    CHECK_EQ_U64(n1.ntris, 2);
    CHECK(h.tri_order[n1.first_tri] <= 1 && h.tri_order[n1.first_tri + 1] <= 1); /* B = {T3, T1} */
    int64_t lo[3], hi[3];
    CHECK(hier_box_get(&h, 1, lo, hi) == 0);
    /* from 5/8 of B's x extent before its x-hi/y-hi edge, diagonally towards that edge */
    int64_t k = (hi[0] - lo[0]) * 5 / 8;
    struct tm3_ray rays[3] = {{.o = {(uint32_t)(hi[0] - k), (uint32_t)(hi[1] - k), (uint32_t)((lo[2] + hi[2]) / 2)},
                               .d = {32767, 32767, 0}}};
    struct tm3_tri *recs = load_recs(&h);
    struct tm3_hit bf, ex[3], pa[3];
    brute_force(&h, recs, &rays[0], &bf);
    CHECK_EQ_U64(bf.hit, 1);
    CHECK_EQ_U64(h.tri_order[bf.tri_id], 1); /* T1 */
    /* the exit: B's x-hi and y-hi quads both hit, at the same t */
    struct isect_widths w = isect_widths_default();
    struct isect_ray ir;
    isect_ray_from_scene(&rays[0], &ir);
    unsigned hits = 0;
    uint32_t texit = 0;
    for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
        struct tm3_tri q;
        load_rec(&h, tm3_box_record(h.tri_count, 1) + f, &q);
        struct isect_tri it;
        isect_tri_from_scene(&q, 0, &it);
        struct isect_result res;
        isect_fixed_ref(&w, &it, &ir, &res);
        if (!res.hit) continue;
        CHECK(f == 1 || f == 3); /* x-hi, y-hi */
        CHECK(hits == 0 || res.t == texit);
        texit = res.t;
        hits++;
    }
    CHECK_EQ_U64(hits, 2);
    CHECK(bf.t < texit);
    struct hier_trace_counts c = {0};
    CHECK(hier_trace_ref(&h, rays, 1, 1, ex, &c) == 0);
    CHECK_EQ_U64(ex[0].hit, 1);
    CHECK_EQ_U64(ex[0].t, bf.t);
    CHECK_EQ_U64(ex[0].tri_id, bf.tri_id);
    CHECK_EQ_U64(c.leaf_tests, 1); /* B's entry is 0: B first, and C (entered after T1) is skipped */
    CHECK(hier_trace_ref(&h, rays, 1, 0, pa, NULL) == 0);
    CHECK_EQ_U64(pa[0].tri_id, bf.tri_id);
    free(recs);
    hier_image_free(&h);
    mesh_free(&m);
}

/* ---- the box entry rule against exact slab arithmetic ---------------------------- */

/* A ray parameter num / den, den > 0. */
struct frac {
    int64_t num, den;
};

static int frac_lt(struct frac a, struct frac b) { return a.num * b.den < b.num * a.den; } /* |.| < 2^44 */

/* Exact slab test of ray against the closed box [lo, hi]: 1 when a point of the ray
 * with t > 0 lies in the box; *inside: the origin lies in the box; *tin: the entry
 * parameter (the last entering plane, in units of the ray's d). */
static int slab(const struct tm3_ray *r, const int64_t lo[3], const int64_t hi[3], int *inside, struct frac *tin)
{
    struct frac in = {0, 1}, out = {0, 1};
    int have = 0;
    *inside = 1;
    for (int a = 0; a < 3; a++) {
        int64_t o = r->o[a], d = r->d[a];
        if (o < lo[a] || o > hi[a]) *inside = 0;
        if (d == 0) {
            if (o < lo[a] || o > hi[a]) return 0;
            continue;
        }
        int64_t sg = d > 0 ? 1 : -1;
        struct frac e = {((d > 0 ? lo[a] : hi[a]) - o) * sg, d * sg}, x = {((d > 0 ? hi[a] : lo[a]) - o) * sg, d * sg};
        if (!have || frac_lt(in, e)) in = e;
        if (!have || frac_lt(x, out)) out = x;
        have = 1;
    }
    *tin = in;
    return have && !frac_lt(out, in) && out.num > 0;
}

/* A direction with its largest component +-32767 from three random components. */
static void random_dir(uint64_t *s, int16_t d[3])
{
    double v[3], mx = 0;
    for (int a = 0; a < 3; a++) {
        v[a] = 2 * tm3test_unit(s) - 1;
        if (fabs(v[a]) > mx) mx = fabs(v[a]);
    }
    for (int a = 0; a < 3; a++) d[a] = (int16_t)lround(v[a] / mx * 32767);
}

struct entry_tally {
    uint64_t rays, tests, geo_hits, hits, extra, inside, exact, lower, parity_diff, parity_wrong;
};

/* One ray against every box of h: the entry rule (hier_box_entry) is conservative
 * against the exact slab test; the old parity rule is tallied beside it. */
static void entry_check(const struct hier_image *h, const struct tm3_ray *ray, struct entry_tally *t)
{
    struct isect_widths w = isect_widths_default();
    struct isect_ray ir;
    isect_ray_from_scene(ray, &ir);
    t->rays++;
    for (uint32_t j = 1; j < h->node_count; j++) {
        int64_t lo[3], hi[3];
        CHECK(hier_box_get(h, j, lo, hi) == 0);
        int inside;
        struct frac tin;
        int geo = slab(ray, lo, hi, &inside, &tin);
        uint32_t entry;
        int hit = hier_box_entry(h, j, ray, &entry);
        CHECK(hit >= 0);
        t->tests++;
        t->geo_hits += geo;
        t->hits += hit;
        if (geo && !hit)
            TM3_FAIL("box %u [%lld %lld]x[%lld %lld]x[%lld %lld] missed by ray o %u %u %u d %d %d %d that meets it",
                     j, (long long)lo[0], (long long)hi[0], (long long)lo[1], (long long)hi[1], (long long)lo[2],
                     (long long)hi[2], ray->o[0], ray->o[1], ray->o[2], ray->d[0], ray->d[1], ray->d[2]);
        if (!hit) continue;
        t->extra += !geo; /* the scale floor widens quads: a box hit just outside it */
        uint32_t want = 0; /* the exact entry distance, Q15.16 floor like the divider's */
        if (inside) {
            t->inside++;
            CHECK_EQ_U64(entry, 0);
        } else if (geo) {
            want = (uint32_t)(tin.num * 65536 / tin.den);
            CHECK(entry <= want);
            t->exact += entry == want;
            t->lower += entry < want;
        }
        /* the parity rule: smallest t of all hit quads, 0 when an odd number is hit */
        unsigned n = 0;
        uint32_t tmin = UINT32_MAX;
        for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
            struct tm3_tri q;
            load_rec(h, tm3_box_record(h->tri_count, j) + f, &q);
            struct isect_tri it;
            isect_tri_from_scene(&q, 0, &it);
            struct isect_result res;
            isect_fixed_ref(&w, &it, &ir, &res);
            if (res.hit) {
                n++;
                if (res.t < tmin) tmin = res.t;
            }
        }
        uint32_t parity = (n & 1) ? 0 : tmin;
        t->parity_diff += parity != entry;
        t->parity_wrong += (inside || geo) && parity > want; /* could skip a nearer triangle */
    }
}

/* Every box of every scene against camera rays (from outside), rays from inside random
 * boxes, rays aimed at random boxes from around them, and per box one ray that starts
 * inside it and leaves exactly through an edge (or, every fourth, a corner): a hit
 * box's entry distance must be 0 from inside and at most the exact slab entry from
 * outside, and a box the ray meets is always hit. */
TM3_TEST(hier_build_box_entry)
{
    for (size_t i = 0; i < scene_count(); i++) {
        const char *name = scene_name(i);
        struct mesh m;
        struct scene_camera sc;
        scene_or_fail(name, &m, &sc);
        struct render_view v = tm3test_scene_view(&sc, 128, 128);
        struct scene_opts co = scene_opts_default();
        co.fill = scene_fill_to_include(&m, (const double(*)[3])v.eye, 1, co.fill);
        struct hier_image h;
        build_co_or_fail(&m, &co, NULL, &h);
        struct tm3_camera cam;
        char err[256];
        if (render_camera(&h.geometry.world, &v, &cam, err, sizeof err) != 0) TM3_FAIL("render_camera: %s", err);
        struct entry_tally cam_t = {0}, in_t = {0}, out_t = {0}, edge_t = {0};
        for (uint32_t p = 0; p < 128 * 128; p += 32) {
            struct tm3_ray r;
            CHECK(tm3_camera_ray(&cam, p % 128, p / 128, &r) == 0);
            entry_check(&h, &r, &cam_t);
        }
        uint64_t s = 0xe17e + i;
        for (unsigned k = 0; k < 768; k++) {
            uint32_t j = 1 + (uint32_t)(tm3test_rng(&s) % (h.node_count - 1));
            int64_t lo[3], hi[3];
            CHECK(hier_box_get(&h, j, lo, hi) == 0);
            struct tm3_ray r = {.id = k};
            int from_inside = k & 1;
            double tgt[3], eye[3];
            for (int a = 0; a < 3; a++) {
                double e = (double)(hi[a] - lo[a]);
                tgt[a] = (double)lo[a] + e * tm3test_unit(&s);
                eye[a] = from_inside ? tgt[a] : (double)lo[a] - e + 3 * e * tm3test_unit(&s);
            }
            if (from_inside) {
                for (int a = 0; a < 3; a++) r.o[a] = (uint32_t)floor(eye[a]);
                random_dir(&s, r.d);
            } else {
                make_ray(eye, tgt, k, &r);
            }
            entry_check(&h, &r, from_inside ? &in_t : &out_t);
        }
        for (uint32_t j = 1; j < h.node_count; j++) {
            int64_t lo[3], hi[3];
            CHECK(hier_box_get(&h, j, lo, hi) == 0);
            int corner = j % 4 == 0, a0 = (int)(j % 3);
            int64_t k = INT64_MAX;
            for (int a = 0; a < 3; a++)
                if (hi[a] - lo[a] < k) k = hi[a] - lo[a];
            k = k * 5 / 8; /* the same distance to the exit planes on every exit axis */
            struct tm3_ray r = {.id = j};
            for (int a = 0; a < 3; a++) {
                int exit_axis = corner || a != (a0 + 2) % 3, up = (j >> (a + 2)) & 1;
                r.o[a] = (uint32_t)(exit_axis ? (up ? hi[a] - k : lo[a] + k) : (lo[a] + hi[a]) / 2);
                r.d[a] = (int16_t)(exit_axis ? (up ? 32767 : -32767) : 0);
            }
            entry_check(&h, &r, &edge_t);
        }
        const struct entry_tally *all[4] = {&cam_t, &in_t, &out_t, &edge_t};
        const char *what[4] = {"camera", "from inside", "from around", "edge/corner exit"};
        for (int k = 0; k < 4; k++) {
            const struct entry_tally *t = all[k];
            printf("%-12s %-16s %5llu rays x %u boxes: %7llu box hits (exact slab test %llu; from inside %llu; "
                   "only from the scale floor %llu); entry = exact slab entry %llu, lower %llu; parity rule "
                   "differs on %llu, too far (could lose a hit) on %llu\n",
                   name, what[k], (unsigned long long)t->rays, h.node_count - 1, (unsigned long long)t->hits,
                   (unsigned long long)t->geo_hits, (unsigned long long)t->inside, (unsigned long long)t->extra,
                   (unsigned long long)t->exact, (unsigned long long)t->lower, (unsigned long long)t->parity_diff,
                   (unsigned long long)t->parity_wrong);
        }
        CHECK(cam_t.hits > 0 && cam_t.inside == 0);     /* the eye is outside every box */
        CHECK(in_t.inside >= in_t.rays);                /* each starts inside its box (at least) */
        CHECK(edge_t.parity_wrong > 0);                 /* the edge exits are the hard case */
        hier_image_free(&h);
        mesh_free(&m);
    }
}

/* ---- the five scenes: structure, statistics, camera view, random groups ---------- */

/* Brute-force budget per scene test: ray-triangle tests (~140 ns each). */
#define SCENE_BF_TESTS 16000000.0
#define SCENE_BF_DIFF_MAX 100u /* pixels where the rules differ, brute-forced on top */

/* One built-in scene, as a render sees it: compiled at the largest fill <= 1 that
 * keeps the camera's eye inside the world (scene_fill_to_include), the hierarchy
 * built with default options and checked; its statistics printed (and those at
 * fill 1.0 for comparison); the W x W camera view traced in the jig's groups of 3
 * consecutive pixels under both rules, the exact rule checked against brute force
 * on a pixel subsample (every stride-th pixel, plus up to SCENE_BF_DIFF_MAX pixels
 * where the rules differ); then `groups` random groups against brute force. */
static void scene_suite(const char *name, unsigned W, unsigned groups)
{
    double t_start = tm3test_now_s();
    struct mesh m;
    struct scene_camera sc;
    scene_or_fail(name, &m, &sc);
    struct render_view v = tm3test_scene_view(&sc, W, W);
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(&m, (const double(*)[3])v.eye, 1, co.fill);
    CHECK(co.fill > 0.1 && co.fill <= 1.0);

    struct hier_image h1; /* default fill, for comparison */
    build_or_fail(&m, NULL, &h1);
    printf("%-12s fill 1.00: ", name);
    print_stats(name, &h1);
    hier_image_free(&h1);

    struct hier_image h;
    build_co_or_fail(&m, &co, NULL, &h);
    CHECK_EQ_U64(h.stats.levels, 3);
    double t0 = tm3test_now_s();
    uint32_t boxes = check_image(&m, &co, &h);
    double tcheck = tm3test_now_s() - t0;
    printf("%-12s fill %.2f: ", name, co.fill);
    print_stats(name, &h);
    printf("%-12s checked %u boxes in %.2f s\n", name, boxes, tcheck);

    /* the camera view, as the jig forms its groups */
    struct tm3_camera cam;
    char err[256];
    if (render_camera(&h.geometry.world, &v, &cam, err, sizeof err) != 0) TM3_FAIL("render_camera: %s", err);
    struct tm3_tri *recs = load_recs(&h);
    uint32_t npix = W * W;
    double bf_pixels = SCENE_BF_TESTS / (h.tri_count ? h.tri_count : 1);
    uint32_t stride = bf_pixels >= npix ? 1 : (uint32_t)ceil(npix / bf_pixels);
    struct hier_trace_counts ce = {0}, cp = {0};
    uint64_t hits = 0, diff = 0, ties = 0, groups_v = 0, bf_done = 0, bf_diff = 0, bf_ties = 0;
    double t_trace = 0, t_bf = 0;
    for (uint32_t p = 0; p < npix; p += 3) {
        struct tm3_ray r[3];
        unsigned nr = 0;
        for (; nr < 3 && p + nr < npix; nr++)
            CHECK(tm3_camera_ray(&cam, (p + nr) % W, (p + nr) / W, &r[nr]) == 0);
        struct tm3_hit ex[3], pa[3];
        t0 = tm3test_now_s();
        CHECK(hier_trace_ref(&h, r, nr, 1, ex, &ce) == 0);
        CHECK(hier_trace_ref(&h, r, nr, 0, pa, &cp) == 0);
        t_trace += tm3test_now_s() - t0;
        groups_v++;
        for (unsigned k = 0; k < nr; k++) {
            hits += ex[k].hit;
            CHECK_EQ_U64(pa[k].hit, ex[k].hit); /* the paper rule never loses or invents a hit */
            int differs = pa[k].t != ex[k].t;
            if (differs) {
                diff++;
                CHECK(pa[k].t > ex[k].t);
            } else if (pa[k].tri_id != ex[k].tri_id) {
                ties++;
            }
            if ((p + k) % stride == 0 || (differs && bf_diff < SCENE_BF_DIFF_MAX)) {
                struct tm3_hit bf;
                t0 = tm3test_now_s();
                brute_force(&h, recs, &r[k], &bf);
                t_bf += tm3test_now_s() - t0;
                bf_done++;
                bf_diff += differs;
                if (bf.hit != ex[k].hit || bf.t != ex[k].t)
                    TM3_FAIL("%s pixel (%u, %u): exact traversal hit %u t %u tri %u, brute force hit %u t %u "
                             "tri %u", name, (p + k) % W, (p + k) / W, ex[k].hit, ex[k].t, ex[k].tri_id, bf.hit,
                             bf.t, bf.tri_id);
                bf_ties += bf.tri_id != ex[k].tri_id;
            }
        }
    }
    CHECK(hits > npix / 10); /* the camera sees the scene */
    double rays = npix;
    printf("%-12s view %ux%u: %u rays %llu hits (%.1f%%); per ray exact %.2f boxes %.3f leaves %.1f tris, paper "
           "%.2f boxes %.3f leaves %.1f tris; records read per group exact %.0f paper %.0f (brute force %u); "
           "paper farther on %llu pixels (%.2f%% of hits), same t other triangle %llu; trace %.2f s\n",
           name, W, W, npix, (unsigned long long)hits, 100.0 * hits / rays, ce.node_tests / rays,
           ce.leaf_tests / rays, ce.tri_tests / rays, cp.node_tests / rays, cp.leaf_tests / rays,
           cp.tri_tests / rays, (6.0 * ce.node_tests + ce.tri_tests) / groups_v,
           (6.0 * cp.node_tests + cp.tri_tests) / groups_v, h.tri_count, (unsigned long long)diff,
           hits ? 100.0 * diff / hits : 0.0, (unsigned long long)ties, t_trace);
    printf("%-12s brute force on %llu pixels (every %u-th, + %llu where the rules differ): exact rule equal on all "
           "(%llu ties on t) in %.2f s\n",
           name, (unsigned long long)bf_done, stride, (unsigned long long)bf_diff, (unsigned long long)bf_ties,
           t_bf);
    free(recs);

    /* random groups, eyes around and inside the bounds */
    if (groups) {
        struct agree ag;
        compare_traversal(name, &h, 0x77 + h.tri_count, groups, &ag);
        check_meaningful(&ag);
    }
    hier_image_free(&h);
    mesh_free(&m);
    printf("%-12s scene test %.2f s\n", name, tm3test_now_s() - t_start);
}

TM3_TEST(hier_build_scene_landscape_a) { scene_suite("landscape-a", 128, 80); }
TM3_TEST(hier_build_scene_landscape_b) { scene_suite("landscape-b", 128, 80); }
TM3_TEST(hier_build_scene_rainstorm) { scene_suite("rainstorm", 128, 120); }
TM3_TEST(hier_build_scene_sphere) { scene_suite("sphere", 128, 1500); }
TM3_TEST(hier_build_scene_tm3_model) { scene_suite("tm3-model", 128, 1500); }
