/*
 * fuzz_scene.c - libFuzzer target: the scene compiler (hostdrv/render/scene_compile.c) on
 * float meshes decoded from the input (harness_mesh.h: options, fill, vertices,
 * triangles), and the ray conversion of the world mapping it returns: the bytes
 * after the mesh are eye rays, 6 doubles each, converted with scene_ray_to_fixed.
 * A compiled image must keep scene_compile.h's promises: header + 24 bytes per
 * triangle, a valid scene header, every record unpacks with no reserved bit and the
 * scale it was counted under, every decoded vertex lies within the rounding of its
 * scale of the exact world point (and within the reported maximum error), the
 * statistics add up.  A refused mesh leaves no image.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "harness_board.h" /* fuzz_fail */
#include "harness_mesh.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* The promises of a compiled image. */
static void check_image(const struct mesh *m, const struct scene_opts *o, const struct scene_image *img)
{
    if (img->len != TM3_SCENE_HDR_BYTES + (size_t)m->ntris * TM3_TRI_BYTES || img->len > o->max_bytes)
        fuzz_fail("image of %u triangles is %zu bytes (budget %zu)", m->ntris, img->len, o->max_bytes);
    const struct scene_stats *st = &img->stats;
    if (st->triangles != m->ntris || st->sram_bytes != img->len || st->degenerate > m->ntris)
        fuzz_fail("stats: %u triangles, %llu bytes, %u degenerate", st->triangles,
                  (unsigned long long)st->sram_bytes, st->degenerate);
    if (!(st->mean_quant_error >= 0 && st->mean_quant_error <= st->max_quant_error + 1e-9))
        fuzz_fail("stats: mean error %g, max %g", st->mean_quant_error, st->max_quant_error);
    if (!(img->world.scale > 0) || !isfinite(img->world.scale)) fuzz_fail("world scale %g", img->world.scale);
    uint64_t hw[3];
    tm3_words_load(img->sram, hw, 3);
    struct tm3_scene_hdr h;
    if (tm3_scene_hdr_unpack(hw, &h) != 0 || h.tri_count != m->ntris || h.tri_base != TM3_SCENE_TRI_BASE ||
        h.rec_bytes != TM3_TRI_BYTES || h.quad_count != 0)
        fuzz_fail("scene header does not describe %u triangles", m->ntris);
    uint32_t hist[TM3_NUM_SCALES] = {0};
    for (uint32_t t = 0; t < m->ntris; t++) {
        struct tm3_tri_rec r;
        struct tm3_tri tri;
        tm3_words_load(img->sram + tm3_tri_addr(t), r.w, TM3_TRI_WORDS);
        if (tm3_tri_unpack(&r, &tri) != 0 || tri.quad) fuzz_fail("record %u has reserved bits or the quad bit", t);
        hist[tri.scale]++;
        unsigned sh = TM3_SCALE_LOG2_STEP * tri.scale;
        double slack = 0.5 + (sh ? (double)(1u << (sh - 1)) : 0.0);
        /* the record's three vertices are a rotation of the mesh triangle's */
        double best = INFINITY;
        for (int rot = 0; rot < 3; rot++) {
            double worst = 0;
            for (int j = 0; j < 3; j++) {
                const float *v = m->verts[m->tris[t][(j + rot) % 3]];
                double p[3] = {v[0], v[1], v[2]}, x[3];
                scene_to_world(&img->world, p, x);
                for (int k = 0; k < 3; k++) {
                    double e = j == 0 ? 0 : (double)(j == 1 ? tri.e1[k] : tri.e2[k]) * (double)(1u << sh);
                    double d = fabs((double)tri.v0[k] + e - x[k]);
                    if (d > worst) worst = d;
                }
            }
            if (worst < best) best = worst;
        }
        /* per-triangle rounding: each vertex within half its record's unit; the crack-free
         * compile moves shared vertices to one point (docs/datapath.md §5), bounded only by
         * the maximum it reports (below) */
        if (!o->watertight && !(best <= slack * (1 + 1e-9) + 1e-6))
            fuzz_fail("record %u (scale %u) is %g world units from its triangle, rounding allows %g", t,
                      tri.scale, best, slack);
        if (!(best <= st->max_quant_error * (1 + 1e-9) + 1e-6))
            fuzz_fail("record %u is %g world units off, above the reported maximum %g", t, best, st->max_quant_error);
    }
    if (memcmp(hist, st->scale_hist, sizeof hist) != 0) fuzz_fail("scale histogram does not match the records");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct mesh m;
    struct scene_opts o;
    size_t pos = fuzz_mesh_decode(data, size, &m, &o);
    if (pos == 0) return 0;
    char err[512];
    struct scene_image img;
    int rc = scene_compile(&m, &o, &img, err, sizeof err);
    if (rc == SCENE_OK) {
        check_image(&m, &o, &img);
        for (; pos + 48 <= size; pos += 48) {
            double eye[3], dir[3];
            for (int k = 0; k < 3; k++) {
                eye[k] = fuzz_get_f64(data + pos + 8 * k);
                dir[k] = fuzz_get_f64(data + pos + 24 + 8 * k);
            }
            struct tm3_ray ray;
            if (scene_ray_to_fixed(&img.world, eye, dir, 7, &ray) != 0) continue;
            int big = 0;
            for (int k = 0; k < 3; k++) {
                if (ray.o[k] > TM3_WORLD_MAX) fuzz_fail("ray origin %u outside the world", ray.o[k]);
                if (ray.d[k] == TM3_DIR_MAX || ray.d[k] == -TM3_DIR_MAX) big = 1;
                if (ray.d[k] < -TM3_DIR_MAX) fuzz_fail("ray direction component %d", ray.d[k]);
            }
            if (!big || ray.id != 7)
                fuzz_fail("ray direction (%d, %d, %d) not scaled to +-32767", ray.d[0], ray.d[1], ray.d[2]);
        }
    } else {
        if (img.sram || img.len) fuzz_fail("refused compile (%d: %s) left an image", rc, err);
        if (rc < SCENE_E_ARG || rc > SCENE_E_NOMEM) fuzz_fail("scene_compile returned %d", rc);
        if (!memchr(err, 0, sizeof err) || !err[0]) fuzz_fail("refusal %d without a message", rc);
    }
    scene_image_free(&img);
    mesh_free(&m);
    return 0;
}
