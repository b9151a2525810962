/*
 * bench_hier.c - `make bench`, the bounding hierarchy unit (issue 4's figures): for
 * each built-in scene, one board render per configuration - paper rule with two
 * controllers (the paper's design), exact rule, paper rule with one controller -
 * at BENCH_HIER_W x BENCH_HIER_H through the real chip processes.  Printed per
 * scene: emulated cycles, host wall time, ray-box and ray-triangle tests per
 * pixel, datapath utilisation (isect busy cycles / jig cycles), bubbles (isect
 * idle cycles between its first and last request), token hand-overs,
 * pixels whose triangle differs between the paper and the exact rule, and each
 * rule's mismatch against the double-precision reference (reftrace).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "scenes.h"
#include "hier_build.h"
#include "reftrace.h"
#include "render.h"
#include "render_hier.h"
#include "standalone_util.h"

#define BENCH_HIER_W 128u
#define BENCH_HIER_H 128u

struct bench_cfg {
    const char *name;
    uint32_t traversal, controllers;
};

static const struct bench_cfg bench_cfgs[] = {
    {"paper, 2 ctrl", TM3_TRAVERSAL_PAPER, 2},
    {"exact, 2 ctrl", TM3_TRAVERSAL_EXACT, 2},
    {"paper, 1 ctrl", TM3_TRAVERSAL_PAPER, 1},
};
#define BENCH_NCFG (sizeof bench_cfgs / sizeof bench_cfgs[0])

/* Mesh triangle of each pixel (REFTRACE_MISS on a miss), record ids mapped back. */
static void bench_mesh_ids(const struct hier_image *h, const struct tm3_hit *hits, size_t n, uint32_t *ids)
{
    for (size_t i = 0; i < n; i++)
        ids[i] = hits[i].hit && hits[i].tri_id < h->tri_count ? h->tri_order[hits[i].tri_id] : REFTRACE_MISS;
}

static double bench_id_mismatch(const uint32_t *a, const uint32_t *b, size_t n)
{
    size_t d = 0;
    for (size_t i = 0; i < n; i++) d += a[i] != b[i];
    return n ? (double)d / (double)n : 0;
}

/* One scene: build, trace the reference, render each configuration, print rows. */
static int bench_hier_scene(FILE *out, tm3drv *d, const char *scene)
{
    char err[512];
    struct mesh m;
    struct scene_camera sc;
    if (scene_build(scene, &m, &sc, err, sizeof err) != 0) {
        fprintf(stderr, "bench hier: %s\n", err);
        return -1;
    }
    struct render_view v = {{sc.eye[0], sc.eye[1], sc.eye[2]},
                            {sc.look_at[0], sc.look_at[1], sc.look_at[2]},
                            {sc.up[0], sc.up[1], sc.up[2]},
                            sc.fov_y_deg,
                            BENCH_HIER_W,
                            BENCH_HIER_H};
    size_t n = (size_t)v.width * v.height;
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(&m, (const double(*)[3])v.eye, 1, co.fill);
    struct hier_opts ho = hier_opts_default();
    struct hier_image h;
    struct reftrace *rt = NULL;
    uint32_t *ref = malloc(n * sizeof *ref), *ids[BENCH_NCFG] = {0};
    int rc = -1;
    if (hier_build(&m, &co, &ho, &h, err, sizeof err) != 0) {
        fprintf(stderr, "bench hier: %s: %s\n", scene, err);
        free(ref);
        mesh_free(&m);
        return -1;
    }
    struct tm3_camera cam;
    if (!ref || render_camera(&h.geometry.world, &v, &cam, err, sizeof err) != 0 ||
        reftrace_build(&m, &rt, err, sizeof err) != 0 || reftrace_view(rt, &v, ref, err, sizeof err) != 0) {
        fprintf(stderr, "bench hier: %s: %s\n", scene, err);
        goto done;
    }
    for (size_t c = 0; c < BENCH_NCFG; c++) {
        struct render_opts o = render_opts_default();
        struct render_hier rh;
        struct render_result r;
        if (render_hier_attach(&rh, &h, bench_cfgs[c].traversal, bench_cfgs[c].controllers, &o, err, sizeof err))
            goto fail_err;
        double t0 = monotonic_s();
        if (render_run(d, &h.geometry, &cam, &o, &r, err, sizeof err) != 0) goto fail_err;
        double wall = monotonic_s() - t0;
        ids[c] = malloc(n * sizeof *ids[c]);
        if (!ids[c]) {
            render_result_free(&r);
            goto done;
        }
        bench_mesh_ids(&h, r.hits, n, ids[c]);
        double changed = c ? bench_id_mismatch(ids[0], ids[c], n) : 0;
        fprintf(out, "| %s | %s | %llu | %.2f | %.1f | %.1f | %.3f | %llu | %llu | %.4f | %.4f |\n", scene,
                bench_cfgs[c].name, (unsigned long long)r.jig_cycles, wall, (double)r.node_tests / (double)n,
                (double)r.triangle_tests / (double)n, (double)r.isect_busy_cycles / (double)r.jig_cycles,
                (unsigned long long)rh.isect_idle_cycles, (unsigned long long)rh.stats[TM3_HS_HANDOVERS], changed, bench_id_mismatch(ids[c], ref, n));
        fflush(out);
        render_result_free(&r);
    }
    rc = 0;
    goto done;
fail_err:
    fprintf(stderr, "bench hier: %s: %s\n", scene, err);
done:
    for (size_t c = 0; c < BENCH_NCFG; c++) free(ids[c]);
    free(ref);
    reftrace_free(rt);
    hier_image_free(&h);
    mesh_free(&m);
    return rc;
}

int bench_hier(FILE *out, const char *bindir)
{
    char err[256];
    tm3drv *d = tm3drv_open_embedded(bindir, 10000, err, sizeof err);
    if (!d) {
        fprintf(stderr, "bench hier: embedded board: %s\n", err);
        return -1;
    }
    fprintf(out, "## bounding hierarchy unit at %ux%u (tm3-bench)\n\n", BENCH_HIER_W, BENCH_HIER_H);
    fprintf(out, "Tests are ray tests (3 ray slots per box or triangle request). \"changed\": pixels whose triangle "
                 "differs from the paper rule with 2 controllers; \"vs ref\": from the double reference.\n\n");
    fprintf(out, "| scene | config | cycles | wall s | box tests/px | tri tests/px | datapath util | bubbles | "
                 "hand-overs | changed | vs ref |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
    int rc = 0;
    for (size_t i = 0; i < scene_count(); i++) rc |= bench_hier_scene(out, d, scene_name(i));
    tm3drv_close(d);
    return rc;
}
