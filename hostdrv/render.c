/*
 * render.c - host side of a render (see render.h).
 */
#include "render.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "isect.h"

/* Fixed-point scale of camera directions: 2^40 per unit of the forward vector. */
#define CAMERA_DIR_SCALE 1099511627776.0

struct render_opts render_opts_default(void)
{
    struct render_opts o = {TM3_FIDELITY_FAST, 2, 60000, NULL, NULL};
    return o;
}

static void cross(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

static int normalize(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (!(n > 0) || !isfinite(n)) return -1;
    for (int i = 0; i < 3; i++) v[i] /= n;
    return 0;
}

/* Camera basis: forward f, right r, down dn, and the half extents tx, ty. */
static int camera_basis(const struct render_view *v, double f[3], double r[3], double dn[3], double *tx,
                        double *ty)
{
    for (int i = 0; i < 3; i++) f[i] = v->look_at[i] - v->eye[i];
    if (normalize(f)) return -1;
    cross(f, v->up, r);
    if (normalize(r)) return -2;
    cross(f, r, dn); /* right-handed: f x r points down the image */
    *ty = tan(v->vfov_deg * M_PI / 360.0);
    *tx = *ty * v->width / v->height;
    return 0;
}

uint32_t render_reference_double(const struct mesh *m, const struct render_view *v, uint32_t x, uint32_t y,
                                 double *t_out)
{
    double f[3], r[3], dn[3], tx, ty, d[3];
    if (camera_basis(v, f, r, dn, &tx, &ty)) return UINT32_MAX;
    double px = (2.0 * (x + 0.5) / v->width - 1.0) * tx, py = (2.0 * (y + 0.5) / v->height - 1.0) * ty;
    for (int i = 0; i < 3; i++) d[i] = f[i] + px * r[i] + py * dn[i];
    uint32_t best = UINT32_MAX;
    double best_t = INFINITY;
    for (uint32_t k = 0; k < m->ntris; k++) {
        double tv[3][3];
        for (int a = 0; a < 3; a++)
            for (int i = 0; i < 3; i++) tv[a][i] = m->verts[m->tris[k][a]][i];
        struct isect_hit_f64 h = {0};
        isect_ref_double(tv, v->eye, d, &h);
        if (h.hit && h.t < best_t) {
            best_t = h.t;
            best = k;
        }
    }
    if (t_out) *t_out = best_t;
    return best;
}

int render_camera(const struct scene_world *world, const struct render_view *v, struct tm3_camera *cam,
                  char *err, size_t errlen)
{
    if (v->width < 1 || v->width > TM3_IMAGE_MAX_DIM || v->height < 1 || v->height > TM3_IMAGE_MAX_DIM) {
        snprintf(err, errlen, "image size %ux%u is out of range (1..%u each)", v->width, v->height, TM3_IMAGE_MAX_DIM);
        return -1;
    }
    if (!(v->vfov_deg > 0 && v->vfov_deg < 180)) {
        snprintf(err, errlen, "field of view %g degrees is out of range (0..180)", v->vfov_deg);
        return -1;
    }
    double f[3], r[3], dn[3], tx, ty;
    int b = camera_basis(v, f, r, dn, &tx, &ty);
    if (b) {
        snprintf(err, errlen, b == -1 ? "the camera looks at its own eye point"
                                      : "the camera's up vector is parallel to its view direction");
        return -1;
    }
    memset(cam, 0, sizeof *cam);
    if (scene_point_to_fixed(world, v->eye, cam->eye) != 0) {
        snprintf(err, errlen, "the eye point lies outside the board's 28-bit world; move it closer to the scene");
        return -1;
    }
    for (int i = 0; i < 3; i++) {
        double sx = 2.0 * tx / v->width, sy = 2.0 * ty / v->height;
        double base = f[i] + (0.5 * sx - tx) * r[i] + (0.5 * sy - ty) * dn[i];
        cam->base[i] = llround(base * CAMERA_DIR_SCALE);
        cam->dx[i] = llround(sx * r[i] * CAMERA_DIR_SCALE);
        cam->dy[i] = llround(sy * dn[i] * CAMERA_DIR_SCALE);
    }
    cam->width = v->width;
    cam->height = v->height;
    uint64_t w[TM3_CAMERA_WORDS];
    tm3_camera_pack(cam, w);
    struct tm3_camera back;
    if (tm3_camera_unpack(w, &back) != 0) {
        snprintf(err, errlen, "the camera does not fit the jig's fixed-point camera record");
        return -1;
    }
    return 0;
}

void render_reference_pixel(const struct scene_image *img, const struct tm3_camera *cam, uint32_t x, uint32_t y,
                            struct tm3_hit *out)
{
    struct isect_widths w = isect_widths_default();
    struct tm3_ray ray;
    struct isect_nearest near;
    isect_nearest_reset(&near);
    if (tm3_camera_ray(cam, x, y, &ray) == 0) {
        struct isect_ray r;
        isect_ray_from_scene(&ray, &r);
        uint32_t n = img->stats.triangles;
        for (uint32_t k = 0; k < n; k++) {
            struct tm3_tri_rec rec;
            struct tm3_tri t;
            struct isect_tri tri;
            tm3_words_load(img->sram + tm3_tri_addr(k), rec.w, TM3_TRI_WORDS);
            if (tm3_tri_unpack(&rec, &t) != 0) continue;
            isect_tri_from_scene(&t, k, &tri);
            struct isect_result res;
            isect_fixed_ref(&w, &tri, &r, &res);
            isect_nearest_update(&near, &res);
        }
    }
    isect_nearest_to_hit(&near, out);
}

int render_run(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam,
               const struct render_opts *opts, struct render_result *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    uint64_t pixels = (uint64_t)cam->width * cam->height;
    struct tm3_hit *hits = calloc(pixels, sizeof *hits);
    struct tm3_hit_rec *recs = malloc(RENDER_TILE_MAX_PIXELS * sizeof *recs);
    int rc = -1;
    if (!hits || !recs) {
        snprintf(err, errlen, "out of memory for a %ux%u image", cam->width, cam->height);
        goto fail;
    }
    /* The scene into the isect unit's SRAM, the camera into the jig's. */
    if (tm3drv_dma_write(d, RENDER_CHIP_ISECT, 0, img->sram, img->len) != 0) goto drv_fail;
    uint64_t camw[TM3_CAMERA_WORDS];
    uint8_t camb[TM3_CAMERA_BYTES];
    tm3_camera_pack(cam, camw);
    tm3_words_store(camb, camw, TM3_CAMERA_WORDS);
    if (tm3drv_dma_write(d, RENDER_CHIP_JIG, RENDER_JIG_CAMERA_ADDR, camb, sizeof camb) != 0) goto drv_fail;
    uint32_t ip[TM3_NUM_PARAMS] = {0};
    ip[TM3_ISECT_FIDELITY] = opts->fidelity;
    if (tm3drv_program(d, RENDER_CHIP_ISECT, TM3_ROLE_ISECT, ip) != 0) goto drv_fail;
    /* Tiles: whole rows, as many as the jig's SRAM holds. */
    uint32_t rows = (uint32_t)(RENDER_TILE_MAX_PIXELS / cam->width);
    if (rows == 0) {
        snprintf(err, errlen, "an image %u pixels wide does not fit the jig's SRAM (at most %u)", cam->width,
                 (unsigned)RENDER_TILE_MAX_PIXELS);
        goto fail;
    }
    for (uint32_t y0 = 0; y0 < cam->height; y0 += rows) {
        uint32_t th = cam->height - y0 < rows ? cam->height - y0 : rows;
        uint32_t jp[TM3_NUM_PARAMS] = {0};
        jp[TM3_JIG_TARGET] = RENDER_CHIP_ISECT;
        jp[TM3_JIG_CAMERA] = RENDER_JIG_CAMERA_ADDR;
        jp[TM3_JIG_RESULTS] = RENDER_JIG_RESULTS_ADDR;
        jp[TM3_JIG_TILE_XY] = y0 << 16;
        jp[TM3_JIG_TILE_WH] = cam->width | th << 16;
        jp[TM3_JIG_NTRIS] = img->stats.triangles;
        jp[TM3_JIG_CREDITS] = opts->credits;
        if (tm3drv_program(d, RENDER_CHIP_JIG, TM3_ROLE_JIG, jp) != 0) goto drv_fail;
        uint64_t cycles;
        if (tm3drv_run(d, opts->timeout_ms, &cycles) != 0) goto drv_fail;
        size_t n = (size_t)cam->width * th;
        if (tm3drv_dma_read(d, RENDER_CHIP_JIG, RENDER_JIG_RESULTS_ADDR, recs, n * sizeof *recs) != 0) goto drv_fail;
        uint8_t stb[TM3_JIG_STATUS_WORDS * 8];
        if (tm3drv_dma_read(d, RENDER_CHIP_JIG, RENDER_JIG_CAMERA_ADDR + TM3_JIG_STATUS_OFFSET, stb, sizeof stb) != 0)
            goto drv_fail;
        uint64_t st[TM3_JIG_STATUS_WORDS];
        tm3_words_load(stb, st, TM3_JIG_STATUS_WORDS);
        for (size_t i = 0; i < n; i++) {
            struct tm3_hit_rec r;
            tm3_words_load((const uint8_t *)&recs[i], r.w, TM3_HIT_WORDS);
            tm3_hit_unpack(&r, &hits[(size_t)y0 * cam->width + i]);
        }
        out->run_cycles += cycles;
        out->jig_cycles += st[1] - st[0] + 1;
        out->tiles++;
        if (opts->progress) opts->progress(opts->progress_ctx, (uint64_t)(y0 + th) * cam->width, pixels);
    }
    out->hits = hits;
    hits = NULL;
    rc = 0;
    goto fail;
drv_fail:
    snprintf(err, errlen, "%s", tm3drv_errmsg(d));
fail:
    free(hits);
    free(recs);
    return rc;
}
