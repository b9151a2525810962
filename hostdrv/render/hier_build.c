/*
 * hier_build.c - the bounding-hierarchy builder and the software traversal
 * reference (docs/hierarchy.md).
 *
 * Build: compile the mesh once (scene_compile: a record depends only on its own
 * triangle, so records can be reordered afterwards), decode every record's three
 * vertices as exact integers, then grow the tree breadth first: node ids are
 * handed out in BFS order, so the children of a node are consecutive; each
 * node's triangles are a contiguous range of one permutation, split in place, so
 * every leaf's records are contiguous.  A node is split into k children by
 * recursive object-median binary splits on the longest axis of its centroid
 * bounds.  Boxes are the exact integer bounds of the subtree's vertices, rounded
 * outward to the finest granularity that spans them, and written as six quads
 * facing outward.  Everything is integer and every sort has a total order, so a
 * mesh gives the same bytes every time.
 *
 * Traversal reference: one ray group, nearest first, one queue per level (the list
 * handler), children sorted into it by entry distance (the depth sorter), the next
 * node the head of the deepest non-empty queue; the paper rule ends a ray in the
 * first leaf it hits a triangle in, the exact rule when no queued box it hit is
 * entered strictly nearer than its hit.  The same rules as emulator/roles/role_hier.c.
 */
#include "hier_build.h"

#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "isect.h"
#include "isect_wt.h"

struct hier_opts hier_opts_default(void)
{
    struct hier_opts o = {.max_children = TM3_HIER_MAX_CHILDREN, .leaf_target = 0,
                          .levels = HIER_LEVELS_AUTO, .strategy = HIER_MEDIAN};
    return o;
}

unsigned hier_default_leaf_target(uint32_t ntris)
{
    uint64_t per = ((uint64_t)ntris + 511) / 512; /* ceil(n / 8^3) */
    return per > HIER_LEAF_MIN ? (unsigned)per : HIER_LEAF_MIN;
}

const char *hier_status_name(int s)
{
    static const char *const names[] = {
        "ok", "bad argument", "scene compile failed", "scene too big", "box not representable", "out of memory",
    };
    return (s >= 0 && (size_t)s < sizeof names / sizeof names[0]) ? names[s] : "unknown";
}

void hier_image_free(struct hier_image *h)
{
    scene_image_free(&h->geometry);
    free(h->nodes);
    free(h->tri_order);
    memset(h, 0, sizeof *h);
}

/* ---- build --------------------------------------------------------------------- */

/* A node while building: its triangle range in the permutation, its children. */
struct bnode {
    uint32_t begin, end;
    uint32_t level;
    uint32_t first_child, nchildren;
    int64_t lo[3], hi[3]; /* exact integer bounds of the subtree's vertices */
};

/* One box as stored: origin corner, extent in granularity units per axis, scale. */
struct box {
    int64_t lo[3];
    int64_t n[3]; /* 1 .. 32768 units */
    unsigned scale;
};

struct builder {
    uint32_t ntris;
    int64_t (*vert)[3][3];  /* exact world vertices of record i (mesh triangle i) */
    int64_t (*cen)[3];      /* sum of the three vertices (3 x centroid) */
    uint32_t *perm;
    uint64_t *keys;         /* 2 x ntris scratch of sort_range_keyed: (centroid - low) << 32 | triangle */
    struct bnode *nodes;
    uint32_t nnodes, cap;
    unsigned axis;          /* sort key axis for cmp_axis (qsort has no context) */
};

/* Order of two triangles along b->axis: centroid, then triangle index. */
static int cmp_tri(const struct builder *b, uint32_t x, uint32_t y)
{
    int64_t a = b->cen[x][b->axis], c = b->cen[y][b->axis];
    if (a != c) return a < c ? -1 : 1;
    return x < y ? -1 : (x > y);
}

/* Heap sift-down of p[r] within p[0 .. n), largest (by cmp_tri) on top. */
static void sift_down(const struct builder *b, uint32_t *p, uint32_t r, uint32_t n)
{
    for (;;) {
        uint32_t c = 2 * r + 1;
        if (c >= n) break;
        if (c + 1 < n && cmp_tri(b, p[c], p[c + 1]) < 0) c++;
        if (cmp_tri(b, p[r], p[c]) >= 0) break;
        uint32_t t = p[r]; p[r] = p[c]; p[c] = t;
        r = c;
    }
}

/* In-place heap sort of p[0..n) by cmp_tri (deterministic, no qsort context). */
static void sort_range(const struct builder *b, uint32_t *p, uint32_t n)
{
    if (n < 2) return;
    for (uint32_t start = n / 2; start-- > 0;) sift_down(b, p, start, n);
    for (uint32_t end = n - 1; end > 0; end--) {
        uint32_t t = p[0]; p[0] = p[end]; p[end] = t;
        sift_down(b, p, 0, end);
    }
}

/* LSD radix sort of a[0..n) (11-bit digits; a digit all keys share is skipped), tmp
 * as large; insertion sort below 64 keys. */
static void radix_sort_u64(uint64_t *a, uint64_t *tmp, uint32_t n)
{
    if (n < 64) {
        for (uint32_t i = 1; i < n; i++) {
            uint64_t v = a[i];
            uint32_t j = i;
            for (; j > 0 && a[j - 1] > v; j--) a[j] = a[j - 1];
            a[j] = v;
        }
        return;
    }
    uint64_t *src = a, *dst = tmp;
    for (unsigned shift = 0; shift < 64; shift += 11) {
        uint32_t count[2048] = {0};
        for (uint32_t i = 0; i < n; i++) count[src[i] >> shift & 2047]++;
        if (count[src[0] >> shift & 2047] == n) continue; /* every key has this digit */
        uint32_t at = 0;
        for (unsigned d = 0; d < 2048; d++) {
            uint32_t c = count[d];
            count[d] = at;
            at += c;
        }
        for (uint32_t i = 0; i < n; i++) dst[count[src[i] >> shift & 2047]++] = src[i];
        uint64_t *t = src;
        src = dst;
        dst = t;
    }
    if (src != a) memcpy(a, src, (size_t)n * sizeof *a);
}

/* The order of sort_range, sorted as packed keys (centroid - lo, then index) in one
 * contiguous array by radix: far faster than the heap sort's scattered centroid
 * reads.  Only where the centroids of the range span less than 2^32. */
static void sort_range_keyed(const struct builder *b, uint32_t *p, uint32_t n, int64_t lo, int64_t hi)
{
    if (n < 2) return;
    if (!b->keys || (uint64_t)(hi - lo) >= (1ull << 32)) {
        sort_range(b, p, n);
        return;
    }
    for (uint32_t i = 0; i < n; i++) b->keys[i] = (uint64_t)(b->cen[p[i]][b->axis] - lo) << 32 | p[i];
    radix_sort_u64(b->keys, b->keys + b->ntris, n);
    for (uint32_t i = 0; i < n; i++) p[i] = (uint32_t)b->keys[i];
}

/* Split perm[begin..end) into k groups (object median, longest centroid axis, lowest
 * axis on ties; the left part gets floor(k/2)/k of the triangles); emits the group
 * boundaries in order into bounds[*nb..]. */
static void split_groups(struct builder *b, uint32_t begin, uint32_t end, unsigned k, uint32_t *bounds,
                         unsigned *nb)
{
    if (k <= 1) {
        bounds[(*nb)++] = end;
        return;
    }
    int64_t lo[3] = {INT64_MAX, INT64_MAX, INT64_MAX}, hi[3] = {INT64_MIN, INT64_MIN, INT64_MIN};
    for (uint32_t i = begin; i < end; i++)
        for (int a = 0; a < 3; a++) {
            int64_t c = b->cen[b->perm[i]][a];
            if (c < lo[a]) lo[a] = c;
            if (c > hi[a]) hi[a] = c;
        }
    unsigned axis = 0;
    for (unsigned a = 1; a < 3; a++)
        if (hi[a] - lo[a] > hi[axis] - lo[axis]) axis = a;
    b->axis = axis;
    sort_range_keyed(b, b->perm + begin, end - begin, lo[axis], hi[axis]);
    unsigned kl = k / 2;
    uint32_t mid = begin + (uint32_t)((uint64_t)(end - begin) * kl / k);
    split_groups(b, begin, mid, kl, bounds, nb);
    split_groups(b, mid, end, k - kl, bounds, nb);
}

/* Exact bounds of the vertices of perm[begin..end). */
static void range_bounds(const struct builder *b, uint32_t begin, uint32_t end, int64_t lo[3], int64_t hi[3])
{
    for (int a = 0; a < 3; a++) { lo[a] = INT64_MAX; hi[a] = INT64_MIN; }
    for (uint32_t i = begin; i < end; i++)
        for (int v = 0; v < 3; v++)
            for (int a = 0; a < 3; a++) {
                int64_t x = b->vert[b->perm[i]][v][a];
                if (x < lo[a]) lo[a] = x;
                if (x > hi[a]) hi[a] = x;
            }
}

/* The representable box around [lo, hi]: finest scale whose units span the longest
 * side, extents rounded up (zero -> one unit), kept inside the world.  0 or -1. */
static int box_fit(const int64_t lo[3], const int64_t hi[3], struct box *bx, char *why, size_t whylen)
{
    for (int a = 0; a < 3; a++)
        if (lo[a] < 0 || hi[a] > (int64_t)TM3_WORLD_MAX) {
            snprintf(why, whylen, "a vertex lies outside the world cube on %c (%" PRId64 "..%" PRId64
                     "); lower the fill", "xyz"[a], lo[a], hi[a]);
            return -1;
        }
    int64_t ext = 0;
    int axis = 0;
    for (int a = 0; a < 3; a++)
        if (hi[a] - lo[a] > ext) { ext = hi[a] - lo[a]; axis = a; }
    for (unsigned s = 0; s < TM3_NUM_SCALES; s++) {
        int64_t g = (int64_t)1 << (TM3_SCALE_LOG2_STEP * s);
        if ((ext + g - 1) / g > -(int64_t)TM3_OFFSET_MIN) continue; /* up to 32768 units */
        bx->scale = s;
        for (int a = 0; a < 3; a++) {
            int64_t n = (hi[a] - lo[a] + g - 1) / g;
            if (n < 1) n = 1; /* flat: one unit thick, so the box has an inside */
            bx->n[a] = n;
            bx->lo[a] = lo[a];
            if (lo[a] + n * g > (int64_t)TM3_WORLD_MAX) bx->lo[a] = (int64_t)TM3_WORLD_MAX - n * g;
            if (bx->lo[a] < 0) {
                snprintf(why, whylen, "box of %" PRId64 " units of %" PRId64 " on %c does not fit the world",
                         n, g, "xyz"[a]);
                return -1;
            }
        }
        return 0;
    }
    snprintf(why, whylen, "box spans %" PRId64 " world units on %c, more than 32768 x 4096; lower the fill",
             ext, "xyz"[axis]);
    return -1;
}

/* The six faces of bx as quad records: per axis a the face at lo then at hi (record
 * 2a + side), spanned by the other two axes.  Every face is oriented outward: e1 x e2
 * points out of the box (-a at lo, +a at hi), so the datapath's det (= -D . (e1 x e2),
 * before its sign normalisation) is positive exactly when the ray enters the box
 * through that face.  An in-plane extent of 32768 units (one more than int16 holds)
 * is spanned from the far side with offset -32768. */
static int box_quads(const struct box *bx, struct tm3_tri q[TM3_HIER_BOX_QUADS])
{
    int64_t g = (int64_t)1 << (TM3_SCALE_LOG2_STEP * bx->scale);
    for (int a = 0; a < 3; a++)
        for (int side = 0; side < 2; side++) {
            struct tm3_tri *t = &q[2 * a + side];
            memset(t, 0, sizeof *t);
            t->scale = (uint8_t)bx->scale;
            t->quad = 1;
            int64_t v0[3];
            for (int c = 0; c < 3; c++) v0[c] = bx->lo[c];
            if (side) v0[a] += bx->n[a] * g;
            int b1 = (a + 1) % 3, b2 = (a + 2) % 3; /* cyclic: b1 x b2 = +a */
            int64_t n1 = bx->n[b1], n2 = bx->n[b2];
            if (n1 > TM3_OFFSET_MAX) { v0[b1] += n1 * g; n1 = -n1; }
            if (n2 > TM3_OFFSET_MAX) { v0[b2] += n2 * g; n2 = -n2; }
            for (int c = 0; c < 3; c++) {
                if (v0[c] < 0 || v0[c] > (int64_t)TM3_WORLD_MAX) return -1;
                t->v0[c] = (uint32_t)v0[c];
            }
            /* e1 x e2 = n1 n2 (+a) with e1 on b1; swap the spanning edges when that is inward */
            int outward = ((n1 < 0) != (n2 < 0)) ? !side : side;
            int16_t *p1 = outward ? t->e1 : t->e2, *p2 = outward ? t->e2 : t->e1;
            p1[b1] = (int16_t)n1;
            p2[b2] = (int16_t)n2;
        }
    return 0;
}

/* Surface area and volume of a stored box (world units). */
static double box_area(const struct box *bx)
{
    double g = (double)(1u << (TM3_SCALE_LOG2_STEP * bx->scale));
    double x = (double)bx->n[0] * g, y = (double)bx->n[1] * g, z = (double)bx->n[2] * g;
    return 2.0 * (x * y + y * z + z * x);
}

/* Surface area of the exact bounds [lo, hi] (world units). */
static double bounds_area(const int64_t lo[3], const int64_t hi[3])
{
    double x = (double)(hi[0] - lo[0]), y = (double)(hi[1] - lo[1]), z = (double)(hi[2] - lo[2]);
    return 2.0 * (x * y + y * z + z * x);
}

static double box_volume(const struct box *bx)
{
    double g = (double)(1u << (TM3_SCALE_LOG2_STEP * bx->scale));
    return (double)bx->n[0] * g * (double)bx->n[1] * g * (double)bx->n[2] * g;
}

/* Append a node; -1 when out of memory. */
static int add_node(struct builder *b, uint32_t begin, uint32_t end, uint32_t level)
{
    if (b->nnodes == b->cap) {
        uint32_t cap = b->cap ? 2 * b->cap : 64;
        struct bnode *n = realloc(b->nodes, (size_t)cap * sizeof *n);
        if (!n) return -1;
        b->nodes = n;
        b->cap = cap;
    }
    struct bnode *n = &b->nodes[b->nnodes++];
    memset(n, 0, sizeof *n);
    n->begin = begin;
    n->end = end;
    n->level = level;
    return 0;
}

/* Monotonic wall clock in seconds (build_seconds only). */
static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

int hier_build(const struct mesh *m, const struct scene_opts *copts_in, const struct hier_opts *hopts_in,
               struct hier_image *out, char *err, size_t errlen)
{
    double t0 = now_s();
    memset(out, 0, sizeof *out);
    struct scene_opts copts = copts_in ? *copts_in : scene_opts_default();
    struct hier_opts ho = hopts_in ? *hopts_in : hier_opts_default();
    if (ho.max_children == 0) ho.max_children = TM3_HIER_MAX_CHILDREN;
    if (ho.max_children < 2 || ho.max_children > TM3_HIER_MAX_CHILDREN) {
        snprintf(err, errlen, "max_children %u is outside 2..%u", ho.max_children, TM3_HIER_MAX_CHILDREN);
        return HIER_E_ARG;
    }
    if (ho.levels != HIER_LEVELS_AUTO && ho.levels > TM3_HIER_LEVELS) {
        snprintf(err, errlen, "levels %u is outside 0..%u", ho.levels, TM3_HIER_LEVELS);
        return HIER_E_ARG;
    }
    if (ho.strategy != HIER_MEDIAN) {
        snprintf(err, errlen, "unknown hierarchy strategy %d (only HIER_MEDIAN = 0)", ho.strategy);
        return HIER_E_ARG;
    }

    /* 1. Compile in mesh order; the records are reordered below. */
    struct scene_image img;
    char cerr[512];
    int crc = scene_compile(m, &copts, &img, cerr, sizeof cerr);
    if (crc != SCENE_OK) {
        snprintf(err, errlen, "%s", cerr);
        return crc == SCENE_E_TOO_BIG ? HIER_E_TOO_BIG : crc == SCENE_E_NOMEM ? HIER_E_NOMEM : HIER_E_COMPILE;
    }
    size_t budget = copts.max_bytes ? copts.max_bytes : TM3_SRAM_BYTES;
    uint32_t n = img.stats.triangles;
    unsigned lt = ho.leaf_target ? ho.leaf_target : hier_default_leaf_target(n);
    unsigned levels = 0;
    if (ho.levels == HIER_LEVELS_AUTO) {
        uint64_t cap = lt;
        while (levels < TM3_HIER_LEVELS && n > cap) { levels++; cap *= ho.max_children; }
    } else {
        levels = ho.levels;
    }

    struct builder b = {.ntris = n};
    int rc = HIER_OK;
    b.vert = malloc((size_t)n * sizeof *b.vert);
    b.cen = malloc((size_t)n * sizeof *b.cen);
    b.perm = malloc((size_t)n * sizeof *b.perm);
    b.keys = malloc(2 * (size_t)n * sizeof *b.keys); /* NULL: sort_range_keyed falls back to the heap sort */
    if (!b.vert || !b.cen || !b.perm) goto nomem;

    /* 2. Exact vertices, as the datapath reconstructs them. */
    for (uint32_t i = 0; i < n; i++) {
        struct tm3_tri_rec r;
        struct tm3_tri t;
        tm3_words_load(img.sram + tm3_tri_addr(i), r.w, TM3_TRI_WORDS);
        tm3_tri_unpack(&r, &t);
        int64_t g = (int64_t)1 << (TM3_SCALE_LOG2_STEP * t.scale);
        for (int a = 0; a < 3; a++) {
            b.vert[i][0][a] = t.v0[a];
            b.vert[i][1][a] = (int64_t)t.v0[a] + (int64_t)t.e1[a] * g;
            b.vert[i][2][a] = (int64_t)t.v0[a] + (int64_t)t.e2[a] * g;
            b.cen[i][a] = b.vert[i][0][a] + b.vert[i][1][a] + b.vert[i][2][a];
        }
        b.perm[i] = i;
    }

    /* 3. The tree, breadth first. */
    if (add_node(&b, 0, n, 0) != 0) goto nomem;
    for (uint32_t id = 0; id < b.nnodes; id++) {
        struct bnode nd = b.nodes[id];
        uint32_t cnt = nd.end - nd.begin;
        unsigned rem = levels - nd.level;
        if (rem == 0 || cnt <= lt) continue; /* leaf */
        uint64_t sub = lt; /* triangles one child's subtree can bring to leaf_target */
        for (unsigned r = 1; r < rem; r++) sub *= ho.max_children;
        uint64_t k = ((uint64_t)cnt + sub - 1) / sub;
        if (k < 2) k = 2;
        if (k > ho.max_children) k = ho.max_children;
        if (k > cnt) k = cnt;
        uint32_t bounds[TM3_HIER_MAX_CHILDREN];
        unsigned nb = 0;
        split_groups(&b, nd.begin, nd.end, (unsigned)k, bounds, &nb);
        b.nodes[id].first_child = b.nnodes;
        b.nodes[id].nchildren = nb;
        uint32_t at = nd.begin;
        for (unsigned c = 0; c < nb; c++) {
            if (add_node(&b, at, bounds[c], nd.level + 1) != 0) goto nomem;
            at = bounds[c];
        }
    }
    uint32_t nn = b.nnodes;
    if (nn > TM3_HIER_MAX_NODES) {
        snprintf(err, errlen, "node table needs %" PRIu64 " bytes of FPGA 1 SRAM (%u nodes) but it has %u: "
                 "%" PRIu64 " bytes too many; raise --leaf-target of tm3 render (now %u)",
                 (uint64_t)TM3_HIER_NODE_BASE + (uint64_t)nn * 16, nn, TM3_SRAM_BYTES,
                 (uint64_t)TM3_HIER_NODE_BASE + (uint64_t)nn * 16 - TM3_SRAM_BYTES, lt);
        rc = HIER_E_TOO_BIG;
        goto fail;
    }

    /* 4. Size of FPGA 0's image: refuse before writing, saying by how much. */
    uint64_t quads = (uint64_t)TM3_HIER_BOX_QUADS * (nn - 1);
    uint64_t need = TM3_SCENE_HDR_BYTES + ((uint64_t)n + quads) * TM3_TRI_BYTES;
    if (need > budget) {
        uint64_t fit = (budget - TM3_SCENE_HDR_BYTES) / TM3_TRI_BYTES;
        snprintf(err, errlen, "scene and hierarchy need %" PRIu64 " bytes of FPGA 0 SRAM (%u triangles + %"
                 PRIu64 " box quads for %u boxes, x %u bytes, + %u header) but the budget is %zu: %" PRIu64
                 " bytes too many; raise --leaf-target of tm3 render (now %u), or simplify the mesh to at "
                 "most %" PRIu64 " triangles", need, n, quads, nn - 1, TM3_TRI_BYTES, TM3_SCENE_HDR_BYTES,
                 budget, need - budget, lt, fit > quads ? fit - quads : 0);
        rc = HIER_E_TOO_BIG;
        goto fail;
    }

    /* 5. Bounds bottom-up (children have larger ids) and boxes. */
    struct box *boxes = calloc(nn, sizeof *boxes);
    if (!boxes) goto nomem;
    for (uint32_t id = nn; id-- > 0;) {
        struct bnode *nd = &b.nodes[id];
        if (nd->nchildren == 0) {
            range_bounds(&b, nd->begin, nd->end, nd->lo, nd->hi);
        } else {
            for (int a = 0; a < 3; a++) { nd->lo[a] = INT64_MAX; nd->hi[a] = INT64_MIN; }
            for (uint32_t c = nd->first_child; c < nd->first_child + nd->nchildren; c++)
                for (int a = 0; a < 3; a++) {
                    if (b.nodes[c].lo[a] < nd->lo[a]) nd->lo[a] = b.nodes[c].lo[a];
                    if (b.nodes[c].hi[a] > nd->hi[a]) nd->hi[a] = b.nodes[c].hi[a];
                }
        }
        char why[256];
        if (box_fit(nd->lo, nd->hi, &boxes[id], why, sizeof why) != 0) {
            if (id == 0) { /* the root has no box; only its bounds for the statistics */
                memset(&boxes[0], 0, sizeof boxes[0]);
                continue;
            }
            snprintf(err, errlen, "node %u (level %u, %u triangles): %s", id, nd->level, nd->end - nd->begin, why);
            free(boxes);
            rc = HIER_E_BOX;
            goto fail;
        }
    }

    /* 6. FPGA 0 image: header, triangles in leaf order, quads in node order. */
    uint8_t *sram = calloc(1, (size_t)need), *corner = malloc(n ? n : 1);
    out->tri_order = malloc((size_t)(n ? n : 1) * sizeof *out->tri_order);
    out->nodes_len = TM3_HIER_NODE_BASE + (size_t)nn * TM3_HIER_NODE_WORDS * 8;
    out->nodes = calloc(1, out->nodes_len);
    if (!sram || !corner || !out->tri_order || !out->nodes) {
        free(sram);
        free(corner);
        free(boxes);
        goto nomem;
    }
    for (uint32_t r = 0; r < n; r++) {
        memcpy(sram + tm3_tri_addr(r), img.sram + tm3_tri_addr(b.perm[r]), TM3_TRI_BYTES);
        out->tri_order[r] = b.perm[r];
        corner[r] = img.origin_corner[b.perm[r]];
    }
    for (uint32_t j = 1; j < nn; j++) {
        struct tm3_tri q[TM3_HIER_BOX_QUADS];
        if (box_quads(&boxes[j], q) != 0) {
            snprintf(err, errlen, "node %u: box corner outside the world", j);
            free(sram);
            free(corner);
            free(boxes);
            rc = HIER_E_BOX;
            goto fail;
        }
        for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
            struct tm3_tri_rec rec;
            tm3_tri_pack(&q[f], &rec);
            tm3_words_store(sram + tm3_tri_addr(tm3_box_record(n, j) + f), rec.w, TM3_TRI_WORDS);
        }
    }
    struct tm3_scene_hdr sh = {.magic = TM3_SCENE_MAGIC, .version = TM3_SCENE_VERSION,
                               .rec_bytes = TM3_TRI_BYTES, .tri_count = n, .tri_base = TM3_SCENE_TRI_BASE,
                               .quad_count = (uint32_t)quads};
    uint64_t hw[3];
    tm3_scene_hdr_pack(&sh, hw);
    tm3_words_store(sram, hw, 3);
    out->geometry = img;
    free(out->geometry.sram);
    out->geometry.sram = sram;
    out->geometry.len = (size_t)need;
    out->geometry.stats.sram_bytes = need;
    free(out->geometry.origin_corner);
    out->geometry.origin_corner = corner;
    img.sram = NULL;
    img.origin_corner = NULL;

    /* 7. FPGA 1 image: header and node table. */
    struct hier_stats *st = &out->stats;
    st->leaf_min = UINT32_MAX;
    for (uint32_t id = 0; id < nn; id++) {
        const struct bnode *nd = &b.nodes[id];
        struct tm3_node tn = {0};
        tn.level = (uint8_t)nd->level;
        if (nd->nchildren) {
            tn.kind = TM3_NODE_INNER;
            tn.nchildren = (uint8_t)nd->nchildren;
            tn.first_child = nd->first_child;
        } else {
            tn.kind = TM3_NODE_LEAF;
            tn.first_tri = nd->begin;
            tn.ntris = nd->end - nd->begin;
        }
        uint64_t w[TM3_HIER_NODE_WORDS];
        tm3_node_pack(&tn, w);
        tm3_words_store(out->nodes + TM3_HIER_NODE_BASE + (size_t)id * TM3_HIER_NODE_WORDS * 8, w,
                        TM3_HIER_NODE_WORDS);
        st->nodes_per_level[nd->level]++;
        if (!nd->nchildren) {
            uint32_t c = nd->end - nd->begin;
            st->leaves++;
            st->leaves_per_level[nd->level]++;
            if (c < st->leaf_min) st->leaf_min = c;
            if (c > st->leaf_max) st->leaf_max = c;
        }
    }
    struct tm3_hier_hdr hh = {.magic = TM3_HIER_MAGIC, .version = TM3_HIER_VERSION, .levels = (uint16_t)levels,
                              .node_count = nn, .node_base = TM3_HIER_NODE_BASE, .tri_count = n,
                              .leaf_count = st->leaves};
    uint64_t hhw[TM3_HIER_HDR_WORDS];
    tm3_hier_hdr_pack(&hh, hhw);
    tm3_words_store(out->nodes, hhw, TM3_HIER_HDR_WORDS);
    out->tri_count = n;
    out->node_count = nn;

    /* 8. Statistics. */
    st->nodes = nn;
    st->levels = levels;
    st->leaf_target = lt;
    st->leaf_mean = st->leaves ? (double)n / st->leaves : 0;
    /* P(node) is relative to the exact root bounds (the root has no box of its own, and
     * its rounded box may not even be representable: box_fit's failure is ignored above) */
    double root_area = bounds_area(b.nodes[0].lo, b.nodes[0].hi);
    double area_sum = 0, sah = 0, leaf_area = 0, tri_area = 0, leaf_vol = 0, tri_vol = 0;
    for (uint32_t id = 0; id < nn; id++) {
        const struct bnode *nd = &b.nodes[id];
        double p = id == 0 ? 1.0 : (root_area > 0 ? box_area(&boxes[id]) / root_area : 1.0);
        if (id) {
            area_sum += p;
            st->box_scale_hist[boxes[id].scale]++;
        }
        if (nd->nchildren) {
            sah += p * TM3_HIER_BOX_QUADS * nd->nchildren;
            continue;
        }
        sah += p * (nd->end - nd->begin);
        leaf_area += box_area(&boxes[id]);
        leaf_vol += box_volume(&boxes[id]);
        for (uint32_t i = nd->begin; i < nd->end; i++) {
            int64_t (*v)[3] = b.vert[b.perm[i]];
            double e1[3], e2[3], vol = 1;
            for (int a = 0; a < 3; a++) {
                e1[a] = (double)(v[1][a] - v[0][a]);
                e2[a] = (double)(v[2][a] - v[0][a]);
                int64_t lo = v[0][a], hi = v[0][a];
                for (int k = 1; k < 3; k++) {
                    if (v[k][a] < lo) lo = v[k][a];
                    if (v[k][a] > hi) hi = v[k][a];
                }
                vol *= (double)(hi - lo > 1 ? hi - lo : 1);
            }
            double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2],
                   cz = e1[0] * e2[1] - e1[1] * e2[0];
            tri_area += 0.5 * sqrt(cx * cx + cy * cy + cz * cz);
            tri_vol += vol;
        }
    }
    st->box_area_rel = area_sum;
    st->sah_cost = sah;
    st->leaf_crossings = leaf_area > 0 ? 2.0 * tri_area / leaf_area : 0;
    st->volume_ratio = tri_vol > 0 ? leaf_vol / tri_vol : 0;
    st->geometry_bytes = need;
    st->node_bytes = out->nodes_len;
    if (st->leaf_min == UINT32_MAX) st->leaf_min = 0;
    free(boxes);
    free(b.vert);
    free(b.cen);
    free(b.perm);
    free(b.keys);
    free(b.nodes);
    st->build_seconds = now_s() - t0;
    return HIER_OK;

nomem:
    snprintf(err, errlen, "out of memory building the hierarchy of %u triangles", n);
    rc = HIER_E_NOMEM;
fail:
    free(b.vert);
    free(b.cen);
    free(b.perm);
    free(b.keys);
    free(b.nodes);
    scene_image_free(&img);
    hier_image_free(out);
    return rc;
}

/* ---- decoding -------------------------------------------------------------------- */

int hier_node_get(const struct hier_image *h, uint32_t i, struct tm3_node *n)
{
    if (!h->nodes || i >= h->node_count) return -1;
    uint64_t w[TM3_HIER_NODE_WORDS];
    tm3_words_load(h->nodes + TM3_HIER_NODE_BASE + (size_t)i * TM3_HIER_NODE_WORDS * 8, w, TM3_HIER_NODE_WORDS);
    return tm3_node_unpack(w, n);
}

/* Record r of the geometry image; 0, or -1 outside the image or not a record. */
static int get_record(const struct hier_image *h, uint32_t r, struct tm3_tri *t)
{
    if ((uint64_t)tm3_tri_addr(r) + TM3_TRI_BYTES > h->geometry.len) return -1;
    struct tm3_tri_rec rec;
    tm3_words_load(h->geometry.sram + tm3_tri_addr(r), rec.w, TM3_TRI_WORDS);
    return tm3_tri_unpack(&rec, t);
}

int hier_box_get(const struct hier_image *h, uint32_t j, int64_t lo[3], int64_t hi[3])
{
    if (j == 0 || j >= h->node_count) return -1;
    for (int a = 0; a < 3; a++) { lo[a] = INT64_MAX; hi[a] = INT64_MIN; }
    for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
        struct tm3_tri t;
        if (get_record(h, tm3_box_record(h->tri_count, j) + f, &t) != 0 || !t.quad) return -1;
        int64_t g = (int64_t)1 << (TM3_SCALE_LOG2_STEP * t.scale);
        int nz1 = 0, nz2 = 0;
        for (int a = 0; a < 3; a++) {
            nz1 += t.e1[a] != 0;
            nz2 += t.e2[a] != 0;
            int64_t c[4] = {t.v0[a], t.v0[a] + t.e1[a] * g, t.v0[a] + t.e2[a] * g,
                            t.v0[a] + (t.e1[a] + t.e2[a]) * g};
            for (int k = 0; k < 4; k++) {
                if (c[k] < lo[a]) lo[a] = c[k];
                if (c[k] > hi[a]) hi[a] = c[k];
            }
        }
        if (nz1 != 1 || nz2 != 1) return -1;
    }
    return 0;
}

/* ---- software traversal reference --------------------------------------------------- */

#define RAYS ISECT_RAYS_PER_TRI

/* A queued node: its sort key and, per ray slot, whether the ray hit its box and where. */
struct qentry {
    uint32_t node;
    uint32_t key;
    unsigned mask;
    uint32_t entry[RAYS];
};

/* One level's queue: the children of one node at most (it is filled only while the
 * deeper queues are empty), so TM3_HIER_MAX_CHILDREN entries. */
struct queue {
    struct qentry e[TM3_HIER_MAX_CHILDREN];
    unsigned n;
};

/* Insert sorted by (key, node id), ascending; the head is e[0]. */
static void queue_insert(struct queue *q, const struct qentry *x)
{
    TM3_HIER_SORTED_INSERT(q->e, q->n, *x);
}

/* Node j's box against one ray (scene form and prepared datapath form, the fast
 * path bit-exact with isect_fixed_ref): 1 hit with *entry the smallest t of the
 * quads the ray enters through (0: none, it starts inside), 0 miss, -1 a record
 * that is not a quad. */
static int box_entry(const struct hier_image *h, uint32_t tri_count, uint32_t j, const struct tm3_ray *ray,
                     const struct isect_fast_ray *ir, const struct isect_fast *fast, uint32_t *entry)
{
    unsigned hits = 0;
    uint32_t tmin = UINT32_MAX;
    for (unsigned f = 0; f < TM3_HIER_BOX_QUADS; f++) {
        uint32_t rec = tm3_box_record(tri_count, j) + f;
        struct tm3_tri t;
        if (get_record(h, rec, &t) != 0 || !t.quad) return -1;
        struct isect_tri it;
        struct isect_fast_tri ft;
        isect_tri_from_scene(&t, rec, &it);
        isect_fast_tri_prepare(fast, &it, &ft);
        struct isect_result res;
        isect_fast_test(fast, &ft, ir, &res);
        if (!res.hit) continue;
        hits++;
        if (isect_quad_entered(&t, ray) && res.t < tmin) tmin = res.t;
    }
    *entry = tmin == UINT32_MAX ? 0 : tmin;
    return hits > 0;
}

int hier_box_entry(const struct hier_image *h, uint32_t j, const struct tm3_ray *ray, uint32_t *entry)
{
    *entry = 0;
    if (j == 0 || j >= h->node_count) return -1;
    struct isect_widths w = isect_widths_default();
    struct isect_fast fast;
    struct isect_ray ir;
    struct isect_fast_ray fr;
    isect_fast_init(&fast, &w);
    isect_ray_from_scene(ray, &ir);
    isect_fast_ray_prepare(&fast, &ir, &fr);
    return box_entry(h, h->tri_count, j, ray, &fr, &fast, entry);
}

/* Steps per popped node: 1 read it; 2 a leaf: test its triangles for the rays that
 * take part (paper rule: a ray with a hit is done); an inner node: test its
 * children's boxes, queue the ones hit with per-ray entry distances; 3 exact rule:
 * finish the rays no queued box can improve; 4 pop the next node and its rays. */
int hier_trace_ref(const struct hier_image *h, const struct tm3_ray rays_in[3], unsigned nrays, int exact,
                   struct tm3_hit out[3], struct hier_trace_counts *counts)
{
    struct isect_widths w = isect_widths_default();
    return hier_trace_ref_widths(h, &w, rays_in, nrays, exact, out, counts);
}

int hier_trace_ref_widths(const struct hier_image *h, const struct isect_widths *wp, const struct tm3_ray rays_in[3],
                          unsigned nrays, int exact, struct tm3_hit out[3], struct hier_trace_counts *counts)
{
    return hier_trace_ref_method(h, wp, TM3_METHOD_PAPER, rays_in, nrays, exact, out, counts);
}

int hier_trace_ref_method(const struct hier_image *h, const struct isect_widths *wp, uint32_t method,
                          const struct tm3_ray rays_in[3], unsigned nrays, int exact, struct tm3_hit out[3],
                          struct hier_trace_counts *counts)
{
    if (!isect_method_name(method)) return -1;
    struct hier_trace_counts cnt = {0};
    struct isect_fast fast; /* the fast path, bit-exact with isect_fixed_ref */
    struct isect_fast_ray rays[RAYS];
    struct isect_nearest near[RAYS];
    unsigned active = 0;
    isect_fast_init(&fast, wp);
    for (unsigned r = 0; r < RAYS; r++) {
        isect_nearest_reset(&near[r]);
        memset(&out[r], 0, sizeof out[r]);
        if (r < nrays) {
            struct isect_ray ir;
            isect_ray_from_scene(&rays_in[r], &ir);
            isect_fast_ray_prepare(&fast, &ir, &rays[r]);
            active |= 1u << r;
        }
    }
    if (nrays < 1 || nrays > RAYS || !h->nodes) return -1;
    uint64_t hw[TM3_HIER_HDR_WORDS];
    struct tm3_hier_hdr hdr;
    tm3_words_load(h->nodes, hw, TM3_HIER_HDR_WORDS);
    if (tm3_hier_hdr_unpack(hw, &hdr) != 0 || hdr.node_count != h->node_count ||
        hdr.tri_count != h->tri_count)
        return -1;

    struct queue q[TM3_HIER_LEVELS + 1]; /* q[l]: level-l nodes; q[0] unused */
    memset(q, 0, sizeof q);
    struct qentry cur = {.node = 0, .key = 0, .mask = active};
    int rc = 0;
    for (;;) {
        /* Expand cur for the rays in cur.mask. */
        struct tm3_node nd;
        if (hier_node_get(h, cur.node, &nd) != 0) { rc = -1; break; }
        cnt.requests++;
        if (nd.kind == TM3_NODE_LEAF) {
            if ((uint64_t)nd.first_tri + nd.ntris > hdr.tri_count) { rc = -1; break; }
            cnt.leaf_tests++;
            cnt.tri_tests += nd.ntris;
            struct isect_stats st = {0}; /* the nearest form counts; this reference keeps its own counts */
            for (uint32_t i = nd.first_tri; i < nd.first_tri + nd.ntris; i++) {
                struct tm3_tri t;
                if (get_record(h, i, &t) != 0 || t.quad) { rc = -1; break; }
                struct isect_tri it;
                struct isect_fast_tri ft;
                isect_tri_from_scene(&t, i, &it);
                isect_fast_tri_prepare(&fast, &it, &ft);
                for (unsigned r = 0; r < RAYS; r++) {
                    if (!(cur.mask >> r & 1)) continue;
                    struct isect_result res;
                    if (method == TM3_METHOD_WATERTIGHT) {
                        struct isect_ray ir;
                        isect_ray_from_scene(&rays_in[r], &ir);
                        isect_wt_ref(wp, &it, &ir, &res);
                        isect_nearest_update(&near[r], &res);
                    } else {
                        isect_fast_nearest(&fast, &ft, &rays[r], &near[r], &st); /* the chip's nearest form */
                    }
                }
            }
            if (rc) break;
            if (!exact)
                for (unsigned r = 0; r < RAYS; r++)
                    if ((cur.mask >> r & 1) && near[r].valid) active &= ~(1u << r);
        } else {
            unsigned lvl = nd.level + 1u;
            if (lvl > TM3_HIER_LEVELS || (uint64_t)nd.first_child + nd.nchildren > hdr.node_count) {
                rc = -1;
                break;
            }
            cnt.node_tests += nd.nchildren;
            for (uint32_t c = nd.first_child; c < nd.first_child + nd.nchildren; c++) {
                struct qentry e = {.node = c, .key = UINT32_MAX};
                for (unsigned r = 0; r < RAYS; r++) {
                    if (!(cur.mask >> r & 1)) continue;
                    uint32_t entry;
                    int hit = box_entry(h, hdr.tri_count, c, &rays_in[r], &rays[r], &fast, &entry);
                    if (hit < 0) { rc = -1; break; }
                    if (!hit) continue;
                    e.mask |= 1u << r;
                    e.entry[r] = entry;
                    if (e.entry[r] < e.key) e.key = e.entry[r];
                }
                if (rc) break;
                if (e.mask) {
                    if (q[lvl].n >= TM3_HIER_MAX_CHILDREN) { rc = -1; break; }
                    queue_insert(&q[lvl], &e);
                }
            }
            if (rc) break;
        }

        /* Choose the next node: finish rays, then the nearest entry of the deepest
         * non-empty queue; entries left with no ray to serve are dropped. */
        int found = 0;
        while (!found) {
            if (exact) {
                for (unsigned r = 0; r < RAYS; r++) {
                    if (!(active >> r & 1) || !near[r].valid) continue;
                    int done = 1;
                    for (unsigned l = 1; l <= TM3_HIER_LEVELS && done; l++)
                        for (unsigned i = 0; i < q[l].n && done; i++)
                            if ((q[l].e[i].mask >> r & 1) && near[r].t > q[l].e[i].entry[r]) done = 0;
                    if (done) active &= ~(1u << r);
                }
            }
            if (!active) break;
            unsigned l = TM3_HIER_LEVELS;
            while (l > 0 && q[l].n == 0) l--;
            if (l == 0) break;
            cur = q[l].e[0];
            memmove(&q[l].e[0], &q[l].e[1], (q[l].n - 1) * sizeof q[l].e[0]);
            q[l].n--;
            cnt.pops++;
            cur.mask &= active;
            if (exact)
                for (unsigned r = 0; r < RAYS; r++)
                    if ((cur.mask >> r & 1) && near[r].valid && near[r].t < cur.entry[r]) cur.mask &= ~(1u << r);
            found = cur.mask != 0;
        }
        if (!found) break;
    }
    for (unsigned r = 0; r < nrays; r++) isect_nearest_to_hit(&near[r], &out[r]);
    if (counts) {
        counts->requests += cnt.requests;
        counts->node_tests += cnt.node_tests;
        counts->leaf_tests += cnt.leaf_tests;
        counts->tri_tests += cnt.tri_tests;
        counts->pops += cnt.pops;
    }
    return rc;
}
