/*
 * test_stability.c - stability where methods fail (issue 14): the mesh loader
 * never changes a mesh silently (vertices joined only when equal, degenerate and
 * imprecise geometry and dropped faces counted and warned about, in tm3 compile
 * and tm3 render; limit errors name their option); the board's mismatch split into
 * silhouette, ties and real errors, against the pixel-centre reference and the one
 * along the board's own rays, and the paper-rule warning; the crack-free compile;
 * the stability suite's goals.
 */
#include "tm3test.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

#include "mesh_load.h"
#include "reftrace.h"
#include "scene_compile.h"
#include "stability.h"

/* Five vertices 1e-6 apart: assimp's epsilon joining made "4 (2 degenerate)" of them. */
static const char obj_tiny[] =
    "v 0 0 0\nv 0.000001 0 0\nv 0 0.000001 0\nv 0.000001 0.000001 0\nv 0.000002 0.000001 0\n"
    "f 1 2 3\nf 2 4 3\nf 2 5 4\nf 1 2 5\n";

TM3_TEST(mesh_load_joins_only_equal)
{
    struct mesh m;
    struct mesh_report r;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(obj_tiny, sizeof obj_tiny - 1, "obj", &m, err, sizeof err), MESH_OK);
    CHECK_EQ_U64(m.ntris, 4);
    CHECK_EQ_U64(m.nverts, 5); /* the 12 corners join to the file's 5 distinct vertices, no fewer */
    CHECK_EQ_U64(m.joined_vertices, 7);
    mesh_report(&m, &r);
    CHECK_EQ_U64(r.degenerate, 0);
    CHECK_EQ_U64(r.imprecise_verts, 0);
    CHECK_EQ_U64(r.dropped_points + r.dropped_lines, 0);
    /* the triangles keep their own corners */
    CHECK(m.verts[m.tris[2][1]][0] == 0.000002f);
    CHECK(m.tris[0][0] != m.tris[0][1] && m.tris[0][1] != m.tris[0][2]);
    /* no warning for a clean mesh */
    char *buf = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&buf, &len);
    CHECK(f != NULL);
    CHECK_EQ_I64(mesh_report_warn(&r, m.ntris, "t", f), 0);
    fclose(f);
    CHECK_EQ_U64(len, 0);
    free(buf);
    mesh_free(&m);
}

/* An OBJ in memory (open, for more lines): an n x n grid of cells 1/n across at
 * (at, at, at). */
static FILE *grid_obj(int n, double at, char **obj, size_t *len)
{
    FILE *f = open_memstream(obj, len);
    if (!f) TM3_FAIL("open_memstream");
    for (int j = 0; j <= n; j++)
        for (int i = 0; i <= n; i++) fprintf(f, "v %.9g %.9g %.9g\n", at + i / (double)n, at + j / (double)n, at);
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            int a = j * (n + 1) + i + 1, b = a + 1, c = a + n + 1, d = c + 1;
            fprintf(f, "f %d %d %d\nf %d %d %d\n", a, b, d, a, d, c);
        }
    return f;
}

/* A 16x16 grid of unit-sized cells moved to 1e7 (float spacing 1 there), plus a
 * point and a line: every count and its warning, with what to do. */
TM3_TEST(mesh_load_reports_far_and_dropped)
{
    char *obj = NULL;
    size_t len = 0;
    const int n = 16;
    FILE *f = grid_obj(n, 1e7, &obj, &len);
    fprintf(f, "l 1 2\np 3\n");
    fclose(f);
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(obj, len, "obj", &m, err, sizeof err), MESH_OK);
    free(obj);
    CHECK_EQ_U64(m.ntris, 2 * n * n);
    struct mesh_report r;
    mesh_report(&m, &r);
    CHECK_EQ_U64(r.dropped_points, 1);
    CHECK_EQ_U64(r.dropped_lines, 1);
    CHECK(r.degenerate >= 2 * n * n - 2); /* all but the two that span the whole grid */
    CHECK(r.imprecise_verts > 0);
    char *w = NULL;
    f = open_memstream(&w, &len);
    CHECK(f != NULL);
    CHECK_EQ_I64(mesh_report_warn(&r, m.ntris, "tm3 compile: x.obj", f), 3);
    fclose(f);
    CHECK_STR_CONTAINS(w, "translate the mesh to the origin");
    CHECK_STR_CONTAINS(w, "were dropped");
    CHECK_STR_CONTAINS(w, "zero area as loaded");
    free(w);
    mesh_free(&m);

    /* the same grid near the origin: nothing to report */
    fclose(grid_obj(n, 5, &obj, &len));
    CHECK_EQ_U64(mesh_load_memory(obj, len, "obj", &m, err, sizeof err), MESH_OK);
    free(obj);
    mesh_report(&m, &r);
    CHECK_EQ_U64(r.degenerate + r.imprecise_verts + r.dropped_points + r.dropped_lines, 0);
    CHECK_EQ_U64(m.nverts, (n + 1) * (n + 1));
    mesh_free(&m);
}

/* tm3 compile, tm3 render and tm3 export-pov say what loading did, on stderr (and the first two in the JSON). */
TM3_TEST(mesh_load_warnings_in_tools)
{
    char path[512], json[512], cmd[2048], out[16384];
    snprintf(path, sizeof path, "%s/far.obj", tm3test_tmpdir());
    snprintf(json, sizeof json, "%s/far.json", tm3test_tmpdir());
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    fprintf(f, "v 1e7 1e7 1e7\nv 10000001 1e7 1e7\nv 1e7 10000001 1e7\nv 10000000.2 10000000.2 1e7\n"
               "f 1 2 3\nf 1 4 3\np 2\n");
    fclose(f);
    snprintf(cmd, sizeof cmd, "%s/tm3 compile %s --json 2>&1", tm3test_bindir(), path);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "\"degenerate_as_loaded\":1");
    CHECK_STR_CONTAINS(out, "\"dropped_points\":1");
    CHECK_STR_CONTAINS(out, "warning: 1 of 2 triangles have zero area as loaded");
    CHECK_STR_CONTAINS(out, "translate the mesh to the origin");
    snprintf(cmd, sizeof cmd, "%s/tm3 render %s -W 8 -H 8 --stats %s 2>&1", tm3test_bindir(), path, json);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "tm3 render: ");
    CHECK_STR_CONTAINS(out, "warning: 1 points and 0 lines");
    snprintf(cmd, sizeof cmd, "cat %s", json);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "\"imprecise_vertices\":");
    CHECK_STR_CONTAINS(out, "\"degenerate_as_loaded\":1");
    /* tm3 export-pov warns the same way */
    snprintf(cmd, sizeof cmd, "%s/tm3 export-pov %s -o %s/far.pov 2>&1", tm3test_bindir(), path, tm3test_tmpdir());
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
    CHECK_STR_CONTAINS(out, "tm3 export-pov: ");
    CHECK_STR_CONTAINS(out, "warning: 1 of 2 triangles have zero area as loaded");
    /* a limit error names the option that changes it */
    snprintf(cmd, sizeof cmd, "%s/tm3 render %s --hierarchy off --leaf-target 9 2>&1", tm3test_bindir(), path);
    CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 2);
    CHECK_STR_CONTAINS(out, "--leaf-target applies to the hierarchy unit");
}

/* reftrace_split sorts each disagreement into exactly one class. */
TM3_TEST(mismatch_split_classes)
{
    const uint32_t M = REFTRACE_MISS;
    uint32_t board[7] = {1, 2, M, 4, 5, 6, M};
    uint32_t ref[7] = {1, M, 3, 9, 9, 9, M};
    double bd[7] = {10, 10, INFINITY, 10.0005, 12, 10, INFINITY};
    double rd[7] = {10, INFINITY, 10, 10, 10, 12, INFINITY};
    struct reftrace_split s;
    reftrace_split(board, bd, ref, rd, 7, 0.001, 0, &s);
    CHECK_EQ_U64(s.mismatched, 5);
    CHECK_EQ_U64(s.board_only, 1);
    CHECK_EQ_U64(s.reference_only, 1);
    CHECK_EQ_U64(s.tie, 1);             /* 10.0005 against 10 */
    CHECK_EQ_U64(s.real, 2);            /* 12 against 10 and 10 against 12 */
    CHECK_EQ_U64(s.reference_nearer, 1);
    /* a relative tolerance widens the ties */
    reftrace_split(board, bd, ref, rd, 7, 0.001, 0.25, &s);
    CHECK_EQ_U64(s.tie, 3);
    CHECK_EQ_U64(s.real, 0);
}

/* A JSON number member of text, or -1 when absent. */
static double json_field(const char *text, const char *key)
{
    char k[128];
    snprintf(k, sizeof k, "\"%s\":", key);
    const char *p = strstr(text, k);
    return p ? strtod(p + strlen(k), NULL) : -1;
}

/* tm3 render splits its mismatch, compares along its own rays, and names
 * --traversal exact where the paper's first-leaf rule shows (tm3-model: it does). */
TM3_TEST(render_mismatch_split)
{
    char json[512], cmd[2048], out[16384];
    snprintf(json, sizeof json, "%s/split.json", tm3test_tmpdir());
    for (int exact = 0; exact < 2; exact++) {
        snprintf(cmd, sizeof cmd, "%s/tm3 render tm3-model -W 48 -H 48 --traversal %s --stats %s 2>&1",
                 tm3test_bindir(), exact ? "exact" : "paper", json);
        CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
        int warned = strstr(out, "--traversal exact finds the nearest hit") != NULL;
        CHECK_EQ_I64(warned, !exact);
        if (!exact) CHECK_STR_CONTAINS(out, "Along the board's own quantised eye rays"); /* printed with a mismatch */
        snprintf(cmd, sizeof cmd, "cat %s", json);
        CHECK_EQ_I64(tm3test_shell(cmd, out, sizeof out), 0);
        double mis = json_field(out, "mismatched_pixels");
        double sum = json_field(out, "silhouette_board_only_pixels") + json_field(out, "silhouette_reference_only_pixels") +
                     json_field(out, "tie_pixels") + json_field(out, "real_error_pixels");
        CHECK(mis >= 0 && sum == mis);
        double qmis = json_field(out, "quantised_ray_mismatched_pixels");
        double qsum = json_field(out, "quantised_ray_silhouette_board_only_pixels") +
                      json_field(out, "quantised_ray_silhouette_reference_only_pixels") +
                      json_field(out, "quantised_ray_tie_pixels") + json_field(out, "quantised_ray_real_error_pixels");
        CHECK(qmis >= 0 && qsum == qmis);
        double near = json_field(out, "quantised_ray_reference_nearer_pixels");
        if (exact) CHECK(near <= 0.005 * 48 * 48);
        else CHECK(near > 0.005 * 48 * 48);
        CHECK_STR_CONTAINS(out, exact ? "\"paper_rule_warning\":false" : "\"paper_rule_warning\":true");
    }
}

/* The crack-free compile: a jittered grid whose shared vertices round apart at
 * x4096 (per-triangle rounding, watertight 0) decodes every shared vertex to one
 * point, at a bounded cost; it is the default compile, byte for byte. */
TM3_TEST(scene_compile_watertight)
{
    char *obj = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&obj, &len);
    CHECK(f != NULL);
    uint64_t s = 14;
    const int n = 8;
    for (int j = 0; j <= n; j++)
        for (int i = 0; i <= n; i++) {
            int in = i > 0 && i < n && j > 0 && j < n;
            double jx = in ? 0.6 * tm3test_unit(&s) - 0.3 : 0, jy = in ? 0.6 * tm3test_unit(&s) - 0.3 : 0;
            fprintf(f, "v %.9g %.9g %.9g\n", (i + jx) * 4096, (j + jy) * 4096, in ? (0.4 * tm3test_unit(&s) - 0.2) * 4096 : 0);
        }
    for (int j = 0; j < n; j++)
        for (int i = 0; i < n; i++) {
            int a = j * (n + 1) + i + 1, b = a + 1, c = a + n + 2, d = a + n + 1;
            fprintf(f, "f %d %d %d\nf %d %d %d\n", a, b, c, a, c, d);
        }
    fclose(f);
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(obj, len, "obj", &m, err, sizeof err), MESH_OK);
    free(obj);
    struct scene_opts o = scene_opts_default();
    struct scene_image paper, wt;
    o.watertight = 0;
    CHECK_EQ_I64(scene_compile(&m, &o, &paper, err, sizeof err), SCENE_OK);
    o.watertight = 1;
    CHECK_EQ_I64(scene_compile(&m, &o, &wt, err, sizeof err), SCENE_OK);
    CHECK(paper.stats.split_vertices > 40); /* most of the 49 interior vertices */
    CHECK_EQ_U64(wt.stats.split_vertices, 0);
    CHECK_EQ_U64(wt.stats.unsnapped_triangles, 0);
    CHECK(wt.stats.snapped_vertices > 0);
    CHECK_EQ_U64(paper.stats.snapped_vertices, 0);
    /* snapping moves a grid point by at most half a x4096 step per axis */
    CHECK(wt.stats.max_quant_error <= paper.stats.max_quant_error + 2048 * sqrt(3.0) + 1);
    CHECK(wt.stats.max_quant_error > paper.stats.max_quant_error);
    /* every mesh vertex decodes to one world point in all its triangles */
    int64_t (*pt)[3] = calloc(m.nverts, sizeof *pt);
    uint8_t *seen = calloc(m.nverts, 1);
    CHECK(pt && seen);
    for (uint32_t t = 0; t < m.ntris; t++) {
        struct tm3_tri_rec rec;
        struct tm3_tri tr;
        tm3_words_load(wt.sram + tm3_tri_addr(t), rec.w, TM3_TRI_WORDS);
        CHECK_EQ_I64(tm3_tri_unpack(&rec, &tr), 0);
        int64_t g = (int64_t)1 << (TM3_SCALE_LOG2_STEP * tr.scale), p[3][3];
        for (int k = 0; k < 3; k++) {
            p[0][k] = tr.v0[k];
            p[1][k] = (int64_t)tr.v0[k] + tr.e1[k] * g;
            p[2][k] = (int64_t)tr.v0[k] + tr.e2[k] * g;
        }
        /* the origin is one of the three corners in cyclic order: find it by the
         * points already seen, else any (the first triangle) */
        int found = 0;
        for (int r = 0; r < 3 && !found; r++) {
            int ok = 1;
            for (int j = 0; j < 3; j++) {
                uint32_t v = m.tris[t][(j + r) % 3];
                if (seen[v] && memcmp(pt[v], p[j], sizeof p[j])) ok = 0;
            }
            if (!ok) continue;
            found = 1;
            for (int j = 0; j < 3; j++) {
                uint32_t v = m.tris[t][(j + r) % 3];
                memcpy(pt[v], p[j], sizeof p[j]);
                seen[v] = 1;
            }
        }
        if (!found) TM3_FAIL("triangle %u decodes a shared vertex to another point", t);
    }
    free(pt);
    free(seen);
    /* the crack-free compile is the default, byte for byte */
    struct scene_image def;
    o = scene_opts_default();
    CHECK_EQ_I64(scene_compile(&m, &o, &def, err, sizeof err), SCENE_OK);
    CHECK_EQ_U64(def.len, wt.len);
    CHECK(memcmp(def.sram, wt.sram, wt.len) == 0);
    scene_image_free(&def);
    scene_image_free(&wt);
    scene_image_free(&paper);
    mesh_free(&m);
}

/* A triangle that spans nearly the largest offset can be pushed past it by the
 * snapping (only with a fill above 1: at most 1 the scene's box itself fits one
 * offset): it keeps the per-triangle rounding, counted. */
TM3_TEST(scene_compile_watertight_unsnapped)
{
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_alloc(&m, 9, 3, 0, err, sizeof err), MESH_OK);
    /* the box is [0, 1] on x (two small triangles); with fill 1.5, world x =
     * 2^27 + (x - 0.5) * 1.5 * 32767 * 4096: the long triangle runs from 20000.3 to
     * 52768.7 steps of 4096 (offsets reach -32768 from the far end), so snapped it
     * spans 32769 */
    double step = 4096, unit = 1.5 * SCENE_MAX_EDGE;
    double lo = 0.5 + (step * (20000 + 0.3) - SCENE_WORLD_CENTER) / unit, hi = lo + 32768.4 * step / unit;
    float v[9][3] = {{0, 0, 0}, {0.001f, 0, 0}, {0, 0.001f, 0}, {1, 0, 0}, {0.999f, 0, 0}, {1, 0.001f, 0},
                     {(float)lo, 0.5f, 0}, {(float)hi, 0.5f, 0}, {(float)lo, 0.6f, 0}};
    memcpy(m.verts, v, sizeof v);
    uint32_t t[3][3] = {{0, 1, 2}, {3, 4, 5}, {6, 7, 8}};
    memcpy(m.tris, t, sizeof t);
    struct scene_opts o = scene_opts_default();
    o.fill = 1.5;
    o.watertight = 0;
    struct scene_image img;
    CHECK_EQ_I64(scene_compile(&m, &o, &img, err, sizeof err), SCENE_OK);
    CHECK_EQ_U64(img.stats.unsnapped_triangles, 0);
    scene_image_free(&img);
    o.watertight = 1;
    CHECK_EQ_I64(scene_compile(&m, &o, &img, err, sizeof err), SCENE_OK);
    CHECK_EQ_U64(img.stats.unsnapped_triangles, 1);
    CHECK_EQ_U64(img.stats.triangles, 3);
    scene_image_free(&img);
    mesh_free(&m);
}

/* The stability suite (hostdrv/ref/stability.c): the goals of issue 14 hold, and the
 * suite sees what it is there to see. */
TM3_TEST(stability_suite)
{
    struct stab_case *c = calloc(STAB_MAX_CASES, sizeof *c);
    size_t n = 0;
    char err[256];
    CHECK(c != NULL);
    if (stab_run(c, STAB_MAX_CASES, &n, err, sizeof err) != 0) TM3_FAIL("stab_run: %s", err);
    CHECK(n >= 15);
    int cracked = 0, parallel = 0;
    for (size_t i = 0; i < n; i++) {
        const struct stab_case *s = &c[i];
        CHECK(s->expected > 0 && s->expected <= s->rays);
        /* every ray that must hit lands somewhere for each method (hits + holes) */
        for (int k = 0; k < STAB_COMPILES; k++)
            for (int m = 0; m < STAB_METHODS; m++)
                CHECK_EQ_U64(s->cell[k][m].hits + s->cell[k][m].holes, s->expected);
        CHECK_EQ_U64(s->split_vertices[STAB_CRACK_FREE], 0);
        if (s->continuous) {
            /* the goal: 0 holes with the crack-free compile, fixed point and watertight */
            const struct stab_cell *cf = s->cell[STAB_CRACK_FREE];
            if (cf[STAB_FIXED_MT].holes || cf[STAB_FIXED_WT].holes || cf[STAB_DOUBLE_WT].holes)
                TM3_FAIL("%s: %u holes (paper MT, fixed point), %u (watertight, fixed point) and %u (watertight, "
                         "double) crack-free", s->name, cf[STAB_FIXED_MT].holes, cf[STAB_FIXED_WT].holes,
                         cf[STAB_DOUBLE_WT].holes);
            /* and the depth stays within the formats' resolution */
            CHECK(cf[STAB_FIXED_MT].depth_err_max < 1e-3);
            CHECK(cf[STAB_FIXED_WT].depth_err_max < 1e-3);
        }
        if (!strcmp(s->name, "jittered-x4096") || !strcmp(s->name, "fan-slivers")) {
            /* the per-triangle rounding cracks there: the suite can fail */
            CHECK(s->split_vertices[STAB_AS_TODAY] > 0);
            CHECK(s->cell[STAB_AS_TODAY][STAB_FIXED_MT].holes > 0);
            CHECK(s->cell[STAB_AS_TODAY][STAB_FIXED_WT].holes > 0); /* no method closes a crack in the data */
            cracked++;
        }
        if (!strcmp(s->name, "near-parallel")) {
            CHECK(s->expected < s->rays); /* the 16-bit direction makes some rays parallel */
            parallel = 1;
        }
    }
    CHECK_EQ_I64(cracked, 2);
    CHECK(parallel);
    /* the tables */
    char *md = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&md, &len);
    CHECK(f != NULL);
    stab_markdown(f, c, n);
    fclose(f);
    CHECK_STR_CONTAINS(md, "| `jittered-x4096` |");
    CHECK_STR_CONTAINS(md, "holes: watertight, double, crack-free");
    CHECK_STR_CONTAINS(md, "holes: watertight, fixed point, crack-free");
    free(md);
    free(c);
}
