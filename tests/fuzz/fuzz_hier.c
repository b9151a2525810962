/*
 * fuzz_hier.c - libFuzzer target: the bounding-hierarchy builder (hostdrv/render/hier_build.c,
 * used as it is) and its traversal reference.  Input: 4 bytes of hierarchy options
 * (max_children = b0 % 10, leaf_target = b1, levels = b2 % 6 with 4 meaning
 * HIER_LEVELS_AUTO and 5 an invalid 4, strategy = b3 & 1), then a mesh as
 * harness_mesh.h decodes it, then rays: 18 bytes each (origin 3 x u32 cut to the
 * world, direction 3 x i16), traced in groups of up to three.
 * A built hierarchy must keep hier_build.h's promises: the geometry image holds the
 * scene compiler's records in tri_order (a permutation) then six quads per box; the
 * node table is a tree whose levels and fan-out are within the options, whose leaves
 * cover every record exactly once; every box holds the exact vertices of the records
 * below it (boxes need not nest: each is rounded outward on its own); the exact-rule
 * traversal finds brute force's hit and t, the paper rule hits exactly when brute
 * force does and never nearer.  A refusal leaves no image.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "harness_board.h" /* fuzz_fail */
#include "harness_mesh.h"
#include "hier_build.h"
#include "isect.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* Record r of an image, decoded. */
static void load_rec(const struct scene_image *g, uint32_t r, struct tm3_tri *t)
{
    struct tm3_tri_rec rec;
    tm3_words_load(g->sram + tm3_tri_addr(r), rec.w, TM3_TRI_WORDS);
    if (tm3_tri_unpack(&rec, t) != 0) fuzz_fail("record %u has reserved bits", r);
}

/* Does box [lo, hi] hold the three exact vertices of triangle record t? */
static int box_holds(const int64_t lo[3], const int64_t hi[3], const struct tm3_tri *t)
{
    int64_t g = (int64_t)1 << (TM3_SCALE_LOG2_STEP * t->scale);
    for (int a = 0; a < 3; a++) {
        int64_t v[3] = {t->v0[a], t->v0[a] + t->e1[a] * g, t->v0[a] + t->e2[a] * g};
        for (int k = 0; k < 3; k++)
            if (v[k] < lo[a] || v[k] > hi[a]) return 0;
    }
    return 1;
}

/* Brute force over the triangle records (the unit without a hierarchy). */
static void brute_force(const struct hier_image *h, const struct tm3_ray *ray, struct tm3_hit *out)
{
    struct isect_widths w = isect_widths_default();
    struct isect_ray r;
    isect_ray_from_scene(ray, &r);
    struct isect_nearest nr;
    isect_nearest_reset(&nr);
    for (uint32_t i = 0; i < h->tri_count; i++) {
        struct tm3_tri rec;
        load_rec(&h->geometry, i, &rec);
        struct isect_tri t;
        isect_tri_from_scene(&rec, i, &t);
        struct isect_result res;
        isect_fixed_ref(&w, &t, &r, &res);
        isect_nearest_update(&nr, &res);
    }
    isect_nearest_to_hit(&nr, out);
}

/* The structure of a built image. */
static void check_tree(const struct mesh *m, const struct scene_opts *co, const struct hier_opts *ho,
                       const struct hier_image *h)
{
    uint32_t n = h->node_count, nt = m->ntris;
    if (h->tri_count != nt || n < 1 || n > TM3_HIER_MAX_NODES)
        fuzz_fail("%u records, %u nodes for %u triangles", h->tri_count, n, nt);
    const struct scene_image *g = &h->geometry;
    uint64_t quads = (uint64_t)TM3_HIER_BOX_QUADS * (n - 1);
    if (g->len != TM3_SCENE_HDR_BYTES + (nt + quads) * TM3_TRI_BYTES) fuzz_fail("geometry image of %zu bytes", g->len);
    uint64_t hw[3];
    tm3_words_load(g->sram, hw, 3);
    struct tm3_scene_hdr sh;
    if (tm3_scene_hdr_unpack(hw, &sh) != 0 || sh.tri_count != nt || sh.quad_count != quads)
        fuzz_fail("geometry header");
    /* records are the scene compiler's, in tri_order */
    uint8_t *seen = calloc(nt ? nt : 1, 1);
    struct scene_image plain;
    char err[256];
    if (!seen || scene_compile(m, co, &plain, err, sizeof err) != SCENE_OK)
        fuzz_fail("scene_compile refuses a built mesh: %s", err);
    for (uint32_t r = 0; r < nt; r++) {
        uint32_t t = h->tri_order[r];
        if (t >= nt || seen[t]++) fuzz_fail("tri_order[%u] = %u is not a permutation", r, t);
        if (memcmp(g->sram + tm3_tri_addr(r), plain.sram + tm3_tri_addr(t), TM3_TRI_BYTES) != 0)
            fuzz_fail("record %u differs from the compiled triangle %u", r, t);
    }
    scene_image_free(&plain);
    /* the node table: a tree, breadth first from the root */
    unsigned maxc = ho->max_children ? ho->max_children : TM3_HIER_MAX_CHILDREN;
    uint32_t *level = malloc((size_t)n * sizeof *level), *queue = malloc((size_t)n * sizeof *queue);
    uint32_t *parent = calloc(n, sizeof *parent);
    memset(seen, 0, nt ? nt : 1);
    uint8_t *visited = calloc(n, 1);
    if (!level || !queue || !visited || !parent) fuzz_fail("out of memory");
    uint32_t qh = 0, qt = 0, covered = 0;
    queue[qt++] = 0;
    visited[0] = 1;
    level[0] = 0;
    while (qh < qt) {
        uint32_t i = queue[qh++];
        struct tm3_node nd;
        if (hier_node_get(h, i, &nd) != 0 || nd.level != level[i] || nd.level > TM3_HIER_LEVELS)
            fuzz_fail("node %u unreadable or at level %u, expected %u", i, nd.level, level[i]);
        int64_t lo[3], hi[3];
        if (i > 0 && hier_box_get(h, i, lo, hi) != 0) fuzz_fail("node %u has no box", i);
        if (nd.kind == TM3_NODE_LEAF) {
            if ((uint64_t)nd.first_tri + nd.ntris > nt)
                fuzz_fail("leaf %u holds records %u+%u of %u", i, nd.first_tri, nd.ntris, nt);
            for (uint32_t r = nd.first_tri; r < nd.first_tri + nd.ntris; r++) {
                if (seen[r]++) fuzz_fail("record %u in two leaves", r);
                struct tm3_tri t;
                load_rec(g, r, &t);
                /* every box on the way down holds it (boxes need not nest: each is rounded alone) */
                for (uint32_t a = i; a > 0; a = parent[a]) {
                    int64_t alo[3], ahi[3];
                    hier_box_get(h, a, alo, ahi);
                    if (!box_holds(alo, ahi, &t))
                        fuzz_fail("node %u's box does not hold record %u of leaf %u", a, r, i);
                }
            }
            covered += nd.ntris;
            continue;
        }
        if (nd.nchildren < 1 || nd.nchildren > maxc || (uint64_t)nd.first_child + nd.nchildren > n)
            fuzz_fail("node %u: %u children from %u (max %u, %u nodes)", i, nd.nchildren, nd.first_child, maxc, n);
        for (uint32_t c = nd.first_child; c < nd.first_child + nd.nchildren; c++) {
            if (visited[c]++) fuzz_fail("node %u has two parents", c);
            level[c] = level[i] + 1;
            parent[c] = i;
            queue[qt++] = c;
        }
    }
    if (qt != n || covered != nt) fuzz_fail("tree reaches %u of %u nodes, %u of %u records", qt, n, covered, nt);
    if (ho->levels <= TM3_HIER_LEVELS && h->stats.levels > ho->levels)
        fuzz_fail("%u levels, %u asked", h->stats.levels, ho->levels);
    free(level);
    free(parent);
    free(queue);
    free(visited);
    free(seen);
}

/* Trace a group both ways and hold each ray's results against brute force. */
static void trace_group(const struct hier_image *h, const struct tm3_ray rays[3], unsigned nr)
{
    for (int exact = 0; exact < 2; exact++) {
        struct tm3_hit out[3];
        if (hier_trace_ref(h, rays, nr, exact, out, NULL) != 0) fuzz_fail("hier_trace_ref refuses a built image");
        for (unsigned i = 0; i < nr; i++) {
            struct tm3_hit bf;
            brute_force(h, &rays[i], &bf);
            if (out[i].hit != bf.hit || (out[i].hit && (exact ? out[i].t != bf.t : out[i].t < bf.t)))
                fuzz_fail("%s rule, ray %u of %u (o %u %u %u d %d %d %d): hit %u t %u, brute force hit %u t %u",
                          exact ? "exact" : "paper", i, nr, rays[i].o[0], rays[i].o[1], rays[i].o[2], rays[i].d[0],
                          rays[i].d[1], rays[i].d[2], out[i].hit, out[i].t, bf.hit, bf.t);
        }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 10) return 0;
    struct hier_opts ho = hier_opts_default();
    ho.max_children = data[0] % 10;
    ho.leaf_target = data[1];
    ho.levels = data[2] % 6 == 4 ? HIER_LEVELS_AUTO : data[2] % 6 == 5 ? 4 : data[2] % 6;
    ho.strategy = data[3] & 1;
    struct mesh m;
    struct scene_opts co;
    size_t pos = 4 + fuzz_mesh_decode(data + 4, size - 4, &m, &co);
    struct hier_image h;
    char err[512];
    int rc = hier_build(&m, &co, &ho, &h, err, sizeof err);
    if (rc != HIER_OK) {
        if (h.geometry.sram || h.nodes || h.tri_order) fuzz_fail("refused build (%d: %s) left an image", rc, err);
        if (rc < HIER_E_ARG || rc > HIER_E_NOMEM || !memchr(err, 0, sizeof err) || !err[0])
            fuzz_fail("hier_build returned %d (%s)", rc, err);
        mesh_free(&m);
        return 0;
    }
    check_tree(&m, &co, &ho, &h);
    struct tm3_ray rays[3];
    unsigned nr = 0;
    for (; pos + 18 <= size; pos += 18) {
        struct tm3_ray *r = &rays[nr];
        memset(r, 0, sizeof *r);
        for (int k = 0; k < 3; k++) {
            r->o[k] = tm3_get_le32(data + pos + 4 * k) & TM3_WORLD_MAX;
            r->d[k] = (int16_t)tm3_get_le16(data + pos + 12 + 2 * k);
        }
        if (!r->d[0] && !r->d[1] && !r->d[2]) continue;
        r->id = nr;
        if (++nr == 3) {
            trace_group(&h, rays, nr);
            nr = 0;
        }
    }
    if (nr) trace_group(&h, rays, nr);
    hier_image_free(&h);
    mesh_free(&m);
    return 0;
}
