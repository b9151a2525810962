/*
 * test_scenes.c - tests of the built-in test scenes (scenes/scenes.c): the
 * paper's triangle counts, bit-for-bit determinism against recorded hashes,
 * geometric sanity (finite, no degenerate or duplicated triangles, consistent
 * outward / upward winding, colours in range), cameras that frame the scene,
 * the unknown-name error, the OBJ round trip through mesh_load, and that each
 * scene goes through the scene compiler with no triangle lost.
 */
#include "tm3test.h"

#include <math.h>

#include "scenes.h"
#include "mesh_load.h"
#include "scene_compile.h"

/* Table 1 of the paper, in the order of the table. */
static const struct {
    const char *name;
    uint32_t ntris;
    uint64_t geom_hash;  /* FNV-1a 64 of vertex floats then index words, little-endian */
    uint64_t color_hash; /* FNV-1a 64 of the colour floats */
} expected[] = {
    {"landscape-a", 51200, 0x861BF8BA4B2AB4D0ull, 0x66F0859EA8E16721ull},
    {"landscape-b", 51200, 0xE0B20E54A90A3F4Cull, 0xCF89EE0AF26EBD08ull},
    {"rainstorm", 30848, 0x8D961659D5CC0370ull, 0xC5D93C665C8D8C95ull},
    {"sphere", 2048, 0xA0622918CF041545ull, 0x19B20208C5961325ull},
    {"tm3-model", 1304, 0x32F308818ED0741Dull, 0x013E80E15FE7DB79ull},
};
#define NEXPECTED (sizeof expected / sizeof expected[0])

static void build_or_fail(const char *name, struct mesh *m, struct scene_camera *cam)
{
    char err[512] = "";
    int rc = scene_build(name, m, cam, err, sizeof err);
    if (rc != SCENE_BUILD_OK) TM3_FAIL("scene_build(%s): %s: %s", name, scene_build_status_name(rc), err);
}

static uint64_t fnv_word(uint64_t h, uint32_t w)
{
    for (int k = 0; k < 4; k++) {
        h ^= (w >> (8 * k)) & 0xff;
        h *= 0x100000001B3ull;
    }
    return h;
}

static uint64_t fnv_floats(uint64_t h, const float *f, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        uint32_t w;
        memcpy(&w, &f[i], sizeof w);
        h = fnv_word(h, w);
    }
    return h;
}

static uint64_t geom_hash(const struct mesh *m)
{
    uint64_t h = fnv_floats(0xCBF29CE484222325ull, &m->verts[0][0], 3 * (size_t)m->nverts);
    for (uint32_t t = 0; t < m->ntris; t++)
        for (int k = 0; k < 3; k++) h = fnv_word(h, m->tris[t][k]);
    return h;
}

static uint64_t color_hash(const struct mesh *m)
{
    return fnv_floats(0xCBF29CE484222325ull, &m->colors[0][0], 3 * (size_t)m->ntris);
}

static void vsub(const double *a, const double *b, double *o)
{
    for (int k = 0; k < 3; k++) o[k] = a[k] - b[k];
}
static void vcross(const double *a, const double *b, double *o)
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}
static double vdot(const double *a, const double *b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static void vert(const struct mesh *m, uint32_t i, double out[3])
{
    for (int k = 0; k < 3; k++) out[k] = m->verts[i][k];
}

/* Unnormalised normal (twice the area) of triangle t. */
static void tri_normal(const struct mesh *m, uint32_t t, double n[3])
{
    double a[3], b[3], c[3], e1[3], e2[3];
    vert(m, m->tris[t][0], a);
    vert(m, m->tris[t][1], b);
    vert(m, m->tris[t][2], c);
    vsub(b, a, e1);
    vsub(c, a, e2);
    vcross(e1, e2, n);
}

TM3_TEST(scenes_table)
{
    CHECK_EQ_U64(scene_count(), NEXPECTED);
    for (size_t i = 0; i < NEXPECTED; i++) {
        CHECK(scene_name(i) != NULL);
        CHECK(strcmp(scene_name(i), expected[i].name) == 0);
        CHECK(scene_description(i) != NULL && strlen(scene_description(i)) > 10);
        CHECK_EQ_U64(scene_triangle_count(i), expected[i].ntris);
    }
    CHECK(scene_name(NEXPECTED) == NULL);
    CHECK(scene_description(NEXPECTED) == NULL);
    CHECK_EQ_U64(scene_triangle_count(NEXPECTED), 0);
}

TM3_TEST(scenes_triangle_counts)
{
    for (size_t i = 0; i < NEXPECTED; i++) {
        struct mesh m;
        build_or_fail(expected[i].name, &m, NULL);
        CHECK_EQ_U64(m.ntris, expected[i].ntris);
        CHECK(m.colors != NULL);
        mesh_free(&m);
    }
}

TM3_TEST(scenes_deterministic)
{
    int missing = 0;
    for (size_t i = 0; i < NEXPECTED; i++) {
        struct mesh a, b;
        struct scene_camera ca, cb;
        build_or_fail(expected[i].name, &a, &ca);
        build_or_fail(expected[i].name, &b, &cb);
        CHECK_EQ_U64(a.nverts, b.nverts);
        CHECK_EQ_U64(a.ntris, b.ntris);
        CHECK(memcmp(a.verts, b.verts, a.nverts * sizeof a.verts[0]) == 0);
        CHECK(memcmp(a.tris, b.tris, a.ntris * sizeof a.tris[0]) == 0);
        CHECK(memcmp(a.colors, b.colors, a.ntris * sizeof a.colors[0]) == 0);
        CHECK(memcmp(&ca, &cb, sizeof ca) == 0);
        uint64_t gh = geom_hash(&a), ch = color_hash(&a);
        if (expected[i].geom_hash == 0) {
            fprintf(stderr, "  %s: geom 0x%016" PRIx64 " color 0x%016" PRIx64 " (%u verts)\n", expected[i].name,
                    gh, ch, a.nverts);
            missing = 1;
        } else {
            CHECK_EQ_U64(gh, expected[i].geom_hash);
            CHECK_EQ_U64(ch, expected[i].color_hash);
        }
        mesh_free(&a);
        mesh_free(&b);
    }
    CHECK(!missing);
}

static int cmp_u64(const void *a, const void *b)
{
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return (x > y) - (x < y);
}

static uint32_t uf_find(uint32_t *p, uint32_t x)
{
    while (p[x] != x) x = p[x] = p[p[x]];
    return x;
}

/* Finite, in-range, non-degenerate, every vertex used, each directed edge once; each
 * closed part (all edges paired) is convex and wound outward, each open part (the
 * landscapes, the rain's ground) faces up. */
static void check_geometry(const char *name, const struct mesh *m)
{
    char err[256];
    int rc = mesh_validate(m, err, sizeof err);
    if (rc != MESH_OK) TM3_FAIL("%s: mesh_validate: %s", name, err);
    double lo[3], hi[3];
    mesh_bounds(m, lo, hi);
    double ext = 0;
    for (int k = 0; k < 3; k++) ext = fmax(ext, hi[k] - lo[k]);
    CHECK(ext > 0 && isfinite(ext));

    uint8_t *used = calloc(m->nverts, 1);
    uint64_t *edges = malloc(3 * (size_t)m->ntris * sizeof *edges);
    uint32_t *parent = malloc(m->nverts * sizeof *parent);
    CHECK(used && edges && parent);
    for (uint32_t v = 0; v < m->nverts; v++) parent[v] = v;
    for (uint32_t t = 0; t < m->ntris; t++) {
        double n[3];
        tri_normal(m, t, n);
        double area2 = sqrt(vdot(n, n));
        /* relative to the scene's extent: rejects zero-area and near-zero slivers */
        if (!(area2 > 1e-9 * ext * ext)) TM3_FAIL("%s: triangle %u is degenerate (2A = %g)", name, t, area2);
        for (int k = 0; k < 3; k++) {
            uint32_t a = m->tris[t][k], b = m->tris[t][(k + 1) % 3];
            CHECK(a != b);
            used[a] = 1;
            edges[3 * (size_t)t + k] = (uint64_t)a << 32 | b;
            parent[uf_find(parent, a)] = uf_find(parent, b);
            float c = m->colors[t][k];
            if (!(c >= 0.0f && c <= 1.0f)) TM3_FAIL("%s: triangle %u colour %d is %g", name, t, k, c);
        }
    }
    for (uint32_t v = 0; v < m->nverts; v++)
        if (!used[v]) TM3_FAIL("%s: vertex %u is used by no triangle", name, v);
    size_t ne = 3 * (size_t)m->ntris;
    qsort(edges, ne, sizeof *edges, cmp_u64);
    for (size_t i = 1; i < ne; i++)
        if (edges[i] == edges[i - 1])
            TM3_FAIL("%s: directed edge %u->%u used twice (inconsistent winding or duplicate face)", name,
                     (uint32_t)(edges[i] >> 32), (uint32_t)edges[i]);

    /* per part: open if some edge has no reverse; centroid of its vertices */
    uint8_t *open = calloc(m->nverts, 1);
    double(*cent)[4] = calloc(m->nverts, sizeof *cent);
    CHECK(open && cent);
    for (uint32_t t = 0; t < m->ntris; t++)
        for (int k = 0; k < 3; k++) {
            uint64_t rev = (uint64_t)m->tris[t][(k + 1) % 3] << 32 | m->tris[t][k];
            if (!bsearch(&rev, edges, ne, sizeof *edges, cmp_u64)) open[uf_find(parent, m->tris[t][0])] = 1;
        }
    for (uint32_t v = 0; v < m->nverts; v++) {
        double *c = cent[uf_find(parent, v)];
        for (int k = 0; k < 3; k++) c[k] += m->verts[v][k];
        c[3] += 1;
    }
    uint32_t nopen = 0, nclosed = 0;
    for (uint32_t t = 0; t < m->ntris; t++) {
        uint32_t root = uf_find(parent, m->tris[t][0]);
        double n[3], a[3], d[3];
        tri_normal(m, t, n);
        if (open[root]) {
            nopen++;
            if (!(n[2] > 0)) TM3_FAIL("%s: open-surface triangle %u faces down (n = %g %g %g)", name, t, n[0], n[1], n[2]);
        } else {
            nclosed++;
            const double *c = cent[root];
            vert(m, m->tris[t][0], a);
            for (int k = 0; k < 3; k++) d[k] = a[k] - c[k] / c[3];
            if (!(vdot(n, d) > 0)) TM3_FAIL("%s: closed-part triangle %u faces inward", name, t);
        }
    }
    CHECK_EQ_U64(nopen + nclosed, m->ntris);
    free(open);
    free(cent);
    free(used);
    free(edges);
    free(parent);
}

TM3_TEST(scenes_geometry_valid)
{
    for (size_t i = 0; i < NEXPECTED; i++) {
        struct mesh m;
        build_or_fail(expected[i].name, &m, NULL);
        check_geometry(expected[i].name, &m);
        mesh_free(&m);
    }
}

/* The sphere is one closed surface: every vertex at the radius, Euler characteristic 2. */
TM3_TEST(scenes_sphere_closed)
{
    struct mesh m;
    build_or_fail("sphere", &m, NULL);
    CHECK_EQ_U64(m.nverts, 1026);
    for (uint32_t v = 0; v < m.nverts; v++) {
        double p[3];
        vert(&m, v, p);
        double r = sqrt(vdot(p, p));
        if (fabs(r - 10.0) > 1e-5) TM3_FAIL("sphere vertex %u at radius %.9g", v, r);
    }
    /* V - E + F = 2 with E = 3F/2 */
    CHECK_EQ_I64((int64_t)m.nverts - 3 * (int64_t)m.ntris / 2 + (int64_t)m.ntris, 2);
    mesh_free(&m);
}

/* Eye outside the bounds, look_at inside, every vertex inside the view cone of a
 * square image with a 5% margin, and the scene filling a fair part of the frame. */
TM3_TEST(scenes_camera)
{
    for (size_t i = 0; i < NEXPECTED; i++) {
        struct mesh m;
        struct scene_camera c;
        const char *name = expected[i].name;
        build_or_fail(name, &m, &c);
        double lo[3], hi[3];
        mesh_bounds(&m, lo, hi);
        int inside_eye = 1;
        for (int k = 0; k < 3; k++) {
            inside_eye &= c.eye[k] >= lo[k] && c.eye[k] <= hi[k];
            if (!(c.look_at[k] >= lo[k] && c.look_at[k] <= hi[k]))
                TM3_FAIL("%s: look_at[%d] = %g outside [%g, %g]", name, k, c.look_at[k], lo[k], hi[k]);
        }
        CHECK(!inside_eye);
        CHECK(c.fov_y_deg > 10 && c.fov_y_deg < 90);
        double f[3], r[3], u[3];
        vsub(c.look_at, c.eye, f);
        double fl = sqrt(vdot(f, f));
        for (int k = 0; k < 3; k++) f[k] /= fl;
        vcross(f, c.up, r);
        double rl = sqrt(vdot(r, r));
        CHECK(rl > 0.1 * sqrt(vdot(c.up, c.up))); /* up not along the view axis */
        for (int k = 0; k < 3; k++) r[k] /= rl;
        vcross(r, f, u);
        double t = tan(c.fov_y_deg * M_PI / 360), maxx = 0, maxy = 0;
        for (uint32_t v = 0; v < m.nverts; v++) {
            double p[3], d[3];
            vert(&m, v, p);
            vsub(p, c.eye, d);
            double z = vdot(d, f);
            if (!(z > 0)) TM3_FAIL("%s: vertex %u behind the eye", name, v);
            double x = fabs(vdot(d, r) / z) / t, y = fabs(vdot(d, u) / z) / t;
            if (!(x < 0.95 && y < 0.95))
                TM3_FAIL("%s: vertex %u at (%.3f, %.3f) of the half-frame: not in view", name, v, x, y);
            maxx = fmax(maxx, x);
            maxy = fmax(maxy, y);
        }
        if (!(fmax(maxx, maxy) > 0.6)) TM3_FAIL("%s: scene fills only %.2f of the half-frame", name, fmax(maxx, maxy));
        mesh_free(&m);
    }
}

TM3_TEST(scenes_unknown_name)
{
    struct mesh m;
    struct scene_camera c;
    char err[512] = "";
    memset(&m, 0xA5, sizeof m);
    CHECK_EQ_I64(scene_build("teapot", &m, &c, err, sizeof err), SCENE_BUILD_E_UNKNOWN);
    CHECK(m.ntris == 0 && m.nverts == 0 && !m.verts && !m.tris && !m.colors);
    CHECK_STR_CONTAINS(err, "teapot");
    for (size_t i = 0; i < NEXPECTED; i++) CHECK_STR_CONTAINS(err, expected[i].name);
    /* a short buffer is truncated, never overrun */
    char small[16];
    CHECK_EQ_I64(scene_build("teapot", &m, NULL, small, sizeof small), SCENE_BUILD_E_UNKNOWN);
    CHECK(strlen(small) == sizeof small - 1);
    CHECK_EQ_I64(scene_build(NULL, &m, NULL, err, sizeof err), SCENE_BUILD_E_ARG);
    CHECK_EQ_I64(scene_build("sphere", NULL, NULL, err, sizeof err), SCENE_BUILD_E_ARG);
    CHECK_STR_CONTAINS(scene_build_status_name(SCENE_BUILD_E_UNKNOWN), "unknown");
}

TM3_TEST(scenes_obj_roundtrip)
{
    struct mesh m, back;
    char path[512], err[512] = "";
    build_or_fail("sphere", &m, NULL);
    snprintf(path, sizeof path, "%s/sphere.obj", tm3test_tmpdir());
    int rc = scene_write_obj(&m, path, err, sizeof err);
    if (rc != SCENE_BUILD_OK) TM3_FAIL("scene_write_obj: %s", err);
    rc = mesh_load(path, &back, err, sizeof err);
    if (rc != MESH_OK) TM3_FAIL("mesh_load: %s", err);
    CHECK_EQ_U64(back.ntris, m.ntris);
    double lo0[3], hi0[3], lo1[3], hi1[3];
    mesh_bounds(&m, lo0, hi0);
    mesh_bounds(&back, lo1, hi1);
    for (int k = 0; k < 3; k++) CHECK(fabs(lo0[k] - lo1[k]) < 1e-5 && fabs(hi0[k] - hi1[k]) < 1e-5);
    /* same triangles in the same order and winding, vertex for vertex */
    for (uint32_t t = 0; t < m.ntris; t++) {
        double n0[3], n1[3];
        tri_normal(&m, t, n0);
        tri_normal(&back, t, n1);
        CHECK(vdot(n0, n1) > 0);
        for (int j = 0; j < 3; j++)
            for (int k = 0; k < 3; k++)
                CHECK(fabs(m.verts[m.tris[t][j]][k] - back.verts[back.tris[t][j]][k]) < 1e-5);
    }
    mesh_free(&back);
    /* an unwritable path is an I/O error naming the path */
    snprintf(path, sizeof path, "%s/no/such/dir/x.obj", tm3test_tmpdir());
    CHECK_EQ_I64(scene_write_obj(&m, path, err, sizeof err), SCENE_BUILD_E_IO);
    CHECK_STR_CONTAINS(err, "no/such/dir");
    mesh_free(&m);
}

/* Every scene fits the hardware format: the compiler takes it whole, no triangle
 * collapses on the 28-bit grid. */
TM3_TEST(scenes_compile)
{
    for (size_t i = 0; i < NEXPECTED; i++) {
        struct mesh m;
        struct scene_image img;
        char err[512] = "";
        build_or_fail(expected[i].name, &m, NULL);
        struct scene_opts o = scene_opts_default();
        int rc = scene_compile(&m, &o, &img, err, sizeof err);
        if (rc != SCENE_OK) TM3_FAIL("%s: scene_compile: %s", expected[i].name, err);
        CHECK_EQ_U64(img.stats.triangles, m.ntris);
        CHECK_EQ_U64(img.stats.degenerate, 0);
        scene_image_free(&img);
        mesh_free(&m);
    }
}
