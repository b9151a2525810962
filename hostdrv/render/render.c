/*
 * render.c - host side of a render (see render.h): camera, shading table, the
 * tile loop that loads, programs, runs and reads back the board, and the host
 * references the results are checked against.
 */
#include "render.h"
#include "vec3.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "isect.h"
#include "tm3_hier.h"

_Static_assert(TM3_IS_COUNT * 8 <= TM3_SRAM_BYTES - RENDER_ISECT_STATS_ADDR, "the counter block fits");

/* Fixed-point scale of camera directions: 2^40 per unit of the forward vector. */
#define CAMERA_DIR_SCALE 1099511627776.0

static const struct render_profile render_profiles[] = {
    {"prototype", 0, 0, 0, 2},              /* 0: the board's own (CLOCK_HZ 50 MHz, 1 pipe, 3 cycles) */
    {"enhanced", 100000000u, 2, 1, 6},
};

const struct render_profile *render_profile_at(unsigned i)
{
    return i < sizeof render_profiles / sizeof render_profiles[0] ? &render_profiles[i] : NULL;
}

const struct render_profile *render_profile_find(const char *name)
{
    for (unsigned i = 0; name && render_profile_at(i); i++)
        if (!strcmp(render_profile_at(i)->name, name)) return render_profile_at(i);
    return NULL;
}

struct render_opts render_opts_default(void)
{
    struct render_opts o = {.fidelity = TM3_FIDELITY_FAST, .credits = 2, .timeout_ms = 60000,
                            .ambient = RENDER_DEFAULT_AMBIENT, .background = RENDER_DEFAULT_BACKGROUND,
                            .target_chip = RENDER_CHIP_ISECT};
    double l[3] = {0.3, -0.5, 0.8};
    render_light_pack(l, &o.light);
    return o;
}

void render_result_free(struct render_result *r)
{
    free(r->hits);
    free(r->rgb);
    r->hits = NULL;
    r->rgb = NULL;
}

int render_view_basis(const struct render_view *v, struct render_basis *b)
{
    for (int i = 0; i < 3; i++) b->f[i] = v->look_at[i] - v->eye[i];
    if (vec3_normalize(b->f)) return -1;
    vec3_cross(b->f, v->up, b->r);
    if (vec3_normalize(b->r)) return -2;
    vec3_cross(b->f, b->r, b->dn); /* right-handed: f x r points down the image */
    b->ty = tan(v->vfov_deg * M_PI / 360.0);
    b->tx = b->ty * v->width / v->height;
    return 0;
}

void render_view_dir(const struct render_view *v, const struct render_basis *b, uint32_t x, uint32_t y, double d[3])
{
    render_view_dir_at(v, b, x + 0.5, y + 0.5, d);
}

void render_view_dir_at(const struct render_view *v, const struct render_basis *b, double fx, double fy, double d[3])
{
    double px = (2.0 * fx / v->width - 1.0) * b->tx, py = (2.0 * fy / v->height - 1.0) * b->ty;
    for (int i = 0; i < 3; i++) d[i] = b->f[i] + px * b->r[i] + py * b->dn[i];
}

int render_view_check(const struct render_view *v, char *err, size_t errlen)
{
    if (v->width < 1 || v->width > TM3_IMAGE_MAX_DIM || v->height < 1 || v->height > TM3_IMAGE_MAX_DIM) {
        snprintf(err, errlen, "image size %ux%u is out of range (1..%u each)", v->width, v->height, TM3_IMAGE_MAX_DIM);
        return -1;
    }
    if (!(v->vfov_deg > 0 && v->vfov_deg < 180)) {
        snprintf(err, errlen, "field of view %g degrees is out of range (0..180)", v->vfov_deg);
        return -1;
    }
    for (int i = 0; i < 3; i++)
        if (!isfinite(v->eye[i]) || !isfinite(v->look_at[i]) || !isfinite(v->up[i])) {
            snprintf(err, errlen, "the camera has a coordinate that is not a finite number");
            return -1;
        }
    return 0;
}

int render_view_prepare(const struct render_view *v, struct render_basis *b, char *err, size_t errlen)
{
    if (render_view_check(v, err, errlen) != 0) return -1;
    int rc = render_view_basis(v, b);
    if (rc == -1)
        snprintf(err, errlen, "the camera looks at its own eye point (the eye and the look-at point are the same)");
    if (rc == -2) snprintf(err, errlen, "the camera's up vector is parallel to its view direction");
    return rc ? -1 : 0;
}

uint32_t render_reference_double(const struct mesh *m, const struct render_view *v, uint32_t x, uint32_t y,
                                 double *t_out)
{
    struct render_basis b;
    double d[3];
    if (render_view_basis(v, &b)) return UINT32_MAX;
    render_view_dir(v, &b, x, y, d);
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

int render_shade_table_build(const struct mesh *m, const uint32_t *tri_order, uint32_t nrec, uint32_t default_rgb,
                             struct render_shade_table *t, char *err, size_t errlen)
{
    memset(t, 0, sizeof *t);
    if (nrec == 0 || nrec > TM3_SHADE_MAX_RECS) {
        snprintf(err, errlen, "a shading table of %u records is out of range (1..%u)", nrec, TM3_SHADE_MAX_RECS);
        return -1;
    }
    t->len = 8 * ((size_t)nrec + 1);
    t->bytes = malloc(t->len);
    if (!t->bytes) {
        snprintf(err, errlen, "out of memory for a shading table of %u records", nrec);
        return -1;
    }
    t->count = nrec;
    tm3_put_le64(t->bytes, (uint64_t)TM3_SHADE_MAGIC | (uint64_t)nrec << 32);
    for (uint32_t r = 0; r < nrec; r++) {
        uint32_t k = tri_order ? tri_order[r] : r;
        if (k >= m->ntris) {
            snprintf(err, errlen, "record %u names mesh triangle %u; the mesh has %u", r, k, m->ntris);
            render_shade_table_free(t);
            return -1;
        }
        double p[3][3], e1[3], e2[3], n[3];
        for (int a = 0; a < 3; a++)
            for (int i = 0; i < 3; i++) p[a][i] = m->verts[m->tris[k][a]][i];
        for (int i = 0; i < 3; i++) {
            e1[i] = p[1][i] - p[0][i];
            e2[i] = p[2][i] - p[0][i];
        }
        vec3_cross(e1, e2, n);
        struct tm3_shade_rec rec = {{0, 0, 0}, {0, 0, 0}};
        if (vec3_normalize(n) == 0) /* a degenerate triangle keeps n = 0: ambient only */
            for (int i = 0; i < 3; i++) rec.n[i] = (int16_t)lround(n[i] * TM3_SHADE_NORMAL_ONE);
        for (int i = 0; i < 3; i++) {
            if (!m->colors) {
                rec.rgb[i] = (uint8_t)(default_rgb >> (16 - 8 * i));
                continue;
            }
            double cv = m->colors[k][i]; /* [0, 1]; NaN and out-of-range values are clamped */
            rec.rgb[i] = (uint8_t)(!(cv > 0) ? 0 : cv >= 1 ? 255 : lround(cv * 255.0));
        }
        tm3_put_le64(t->bytes + 8 * ((size_t)r + 1), tm3_shade_rec_pack(&rec));
    }
    return 0;
}

void render_shade_table_free(struct render_shade_table *t)
{
    free(t->bytes);
    memset(t, 0, sizeof *t);
}

int render_light_pack(const double dir[3], uint32_t *packed)
{
    double v[3] = {dir[0], dir[1], dir[2]};
    if (vec3_normalize(v)) return -1;
    int32_t l[3];
    for (int i = 0; i < 3; i++) l[i] = (int32_t)lround(v[i] * TM3_SHADE_LIGHT_ONE);
    *packed = tm3_shade_light_pack(l);
    return 0;
}

void render_default_light(const struct render_view *v, double dir[3])
{
    struct render_basis b;
    if (render_view_basis(v, &b)) {
        dir[0] = 0.3, dir[1] = -0.5, dir[2] = 0.8;
        return;
    }
    /* Towards the viewer, up and to the left: -f - 0.6 r - 0.8 dn. */
    for (int i = 0; i < 3; i++) dir[i] = -b.f[i] - 0.6 * b.r[i] - 0.8 * b.dn[i];
    vec3_normalize(dir);
}

void render_shade_reference(const struct render_shade_table *t, const struct tm3_hit *h, uint32_t light,
                            uint32_t ambient, uint32_t background, uint8_t out[3])
{
    int32_t l[3];
    tm3_shade_light_unpack(light, l);
    if (!h->hit || h->tri_id >= t->count) {
        tm3_shade_pixel(NULL, l, ambient, background, out);
        return;
    }
    struct tm3_shade_rec r;
    tm3_shade_rec_unpack(tm3_get_le64(t->bytes + 8 * ((size_t)h->tri_id + 1)), &r);
    tm3_shade_pixel(&r, l, ambient, background, out);
}

int render_camera(const struct scene_world *world, const struct render_view *v, struct tm3_camera *cam,
                  char *err, size_t errlen)
{
    struct render_basis bs;
    if (render_view_prepare(v, &bs, err, errlen) != 0) return -1;
    const double *f = bs.f, *r = bs.r, *dn = bs.dn, tx = bs.tx, ty = bs.ty;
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
    cam->dir_bits = TM3_DIR_BITS;
    uint64_t w[TM3_CAMERA_WORDS];
    tm3_camera_pack(cam, w);
    struct tm3_camera back;
    if (tm3_camera_unpack(w, &back) != 0) {
        snprintf(err, errlen, "the camera does not fit the jig's fixed-point camera record");
        return -1;
    }
    return 0;
}

void render_hit_face_uv(const struct scene_image *img, const struct tm3_hit *h, double *u, double *v)
{
    double ur = h->u / 1073741824.0, vr = h->v / 1073741824.0; /* Q1.30 */
    unsigned c = img->origin_corner && h->tri_id < img->stats.triangles ? img->origin_corner[h->tri_id] : 0;
    scene_uv_to_face(c, ur, vr, u, v);
}

void render_reference_pixel(const struct scene_image *img, const struct tm3_camera *cam, const struct isect_widths *wp,
                            uint32_t x, uint32_t y, struct tm3_hit *out)
{
    render_reference_pixel_method(img, cam, wp, TM3_METHOD_PAPER, x, y, out);
}

/* The watertight method's nearest hit of one ray over every triangle record, by
 * the checked one-call reference isect_wt_ref (not the chip's fast path). */
static void reference_ray_wt(const struct scene_image *img, const struct isect_widths *w, const struct tm3_ray *ray,
                             struct isect_nearest *near)
{
    struct isect_ray r;
    isect_ray_from_scene(ray, &r);
    for (uint32_t k = 0; k < img->stats.triangles; k++) {
        struct tm3_tri_rec rec;
        struct tm3_tri t;
        tm3_words_load(img->sram + tm3_tri_addr(k), rec.w, TM3_TRI_WORDS);
        if (tm3_tri_unpack(&rec, &t) == 0) {
            struct isect_tri tri;
            struct isect_result res;
            isect_tri_from_scene(&t, k, &tri);
            isect_wt_ref(w, &tri, &r, &res);
            isect_nearest_update(near, &res);
        }
    }
}

void render_reference_pixel_method(const struct scene_image *img, const struct tm3_camera *cam,
                                   const struct isect_widths *wp, uint32_t method, uint32_t x, uint32_t y,
                                   struct tm3_hit *out)
{
    struct isect_widths w = wp ? *wp : isect_widths_default();
    struct tm3_ray ray;
    struct isect_nearest near;
    isect_nearest_reset(&near);
    if (method == TM3_METHOD_WATERTIGHT) {
        if (tm3_camera_ray(cam, x, y, &ray) == 0) reference_ray_wt(img, &w, &ray, &near);
    } else if (tm3_camera_ray(cam, x, y, &ray) == 0) {
        struct isect_ray r;
        struct isect_fast f;
        struct isect_fast_ray fr;
        isect_ray_from_scene(&ray, &r);
        isect_fast_init(&f, &w); /* bit-exact with isect_fixed_ref */
        isect_fast_ray_prepare(&f, &r, &fr);
        uint32_t n = img->stats.triangles;
        struct isect_stats st = {0};
        for (uint32_t k = 0; k < n; k++) { /* as the chip: a record decoded once, no division for a farther hit */
            struct tm3_tri_rec rec;
            struct isect_fast_tri ft;
            tm3_words_load(img->sram + tm3_tri_addr(k), rec.w, TM3_TRI_WORDS);
            if (isect_fast_tri_unpack(&f, &rec, k, &ft) != 0) continue;
            isect_fast_nearest(&f, &ft, &fr, &near, &st);
        }
    }
    isect_nearest_to_hit(&near, out);
}

/* Sum the isect unit's counter block, or note that it is not written (still poison). */
static int read_isect_stats(tm3drv *d, struct render_result *out, int *seen)
{
    uint8_t b[TM3_IS_COUNT * 8];
    if (tm3drv_dma_read(d, RENDER_CHIP_ISECT, RENDER_ISECT_STATS_ADDR, b, sizeof b) != 0) return -1;
    uint64_t w[TM3_IS_COUNT];
    tm3_words_load(b, w, TM3_IS_COUNT);
    int poison = 1;
    for (unsigned i = 0; i < TM3_IS_COUNT; i++) poison &= w[i] == UINT64_MAX;
    if (poison) {
        *seen = 0;
        return 0;
    }
    out->isect_requests += w[TM3_IS_REQUESTS];
    out->isect_records += w[TM3_IS_RECORDS];
    out->isect_tests += w[TM3_IS_TESTS];
    out->isect_busy_cycles += w[TM3_IS_BUSY_CYCLES];
    return 0;
}

/* Add the run counters of every chip in `in_runs` after a tile's run: to
 * out->chip_runs with TM3_FEAT_RUN_STATS, RUN_LATE to out->late_messages with
 * TM3_FEAT_QUANTUM. */
static int read_chip_runs(tm3drv *d, uint32_t in_runs, struct render_result *out)
{
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        if (!(in_runs >> c & 1)) continue;
        struct tm3drv_run_stats s;
        if (tm3drv_chip_run_stats(d, c, &s) != 0) return -1;
        out->late_messages += s.late;
        if (!out->have_chip_runs) continue;
        struct tm3drv_run_stats *t = &out->chip_runs[c];
        t->sync_steps += s.sync_steps;
        t->sync_waits += s.sync_waits;
        t->sync_sleeps += s.sync_sleeps;
        t->work_ns += s.work_ns;
        t->sync_ns += s.sync_ns;
        t->cpu_ns += s.cpu_ns;
        t->late += s.late;
    }
    return 0;
}

/* Monotonic wall clock in milliseconds. */
static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + ts.tv_nsec / 1e6;
}

/* One of the board's optional render settings: its register, the feature that says
 * the board has it, the values it takes, and what the messages call it. */
struct board_setting {
    uint32_t feature, reg, lo, hi;
    const char *range_fmt; /* printf format of a value outside lo..hi: value, lo, hi */
    const char *lacks;     /* the message when the board lacks the feature */
    const char *what;      /* the register's name in messages */
};

static const struct board_setting setting_link_latency = {
    TM3_FEAT_LINK_LATENCY, TM3_REG_LINK_LATENCY, TM3_LINK_LATENCY_MIN, TM3_LINK_LATENCY_MAX,
    "a link latency of %u cycles is outside %u..%u",
    "this board cannot set its link latency (its VERSION reply lacks TM3_FEAT_LINK_LATENCY: no LINK_LATENCY "
    "register)",
    "link latency"};
static const struct board_setting setting_quantum = {
    TM3_FEAT_QUANTUM, TM3_REG_SYNC_QUANTUM, 0, TM3_SYNC_QUANTUM_MAX, "a quantum of %u cycles is outside %u..%u",
    "this board cannot decouple its chips (its VERSION reply lacks TM3_FEAT_QUANTUM: no SYNC_QUANTUM register)",
    "sync quantum"};
static const struct board_setting setting_untimed = {
    TM3_FEAT_UNTIMED, TM3_REG_UNTIMED, 0, 1, "UNTIMED %u: expected %u (timed) or %u (untimed)",
    "this board cannot run untimed (its VERSION reply lacks TM3_FEAT_UNTIMED: no UNTIMED register)", "untimed"};

/* Check value against s, write it, and give the register's earlier value in *was. */
static int board_setting_apply(tm3drv *d, const struct board_setting *s, uint32_t value, uint32_t *was, char *err,
                               size_t errlen)
{
    if (value < s->lo || value > s->hi) {
        snprintf(err, errlen, s->range_fmt, value, s->lo, s->hi);
        return -1;
    }
    if (!(tm3drv_features(d) & s->feature)) {
        snprintf(err, errlen, "%s", s->lacks);
        return -1;
    }
    uint32_t before;
    if (tm3drv_read32(d, s->reg, &before) != 0 || tm3drv_write32(d, s->reg, value) != 0) {
        snprintf(err, errlen, "%s: %s", s->what, tm3drv_errmsg(d));
        return -1;
    }
    if (was) *was = before;
    return 0;
}

int render_link_latency_set(tm3drv *d, uint32_t cycles, uint32_t *was, char *err, size_t errlen)
{
    return board_setting_apply(d, &setting_link_latency, cycles, was, err, errlen);
}

int render_quantum_set(tm3drv *d, uint32_t cycles, uint32_t *was, char *err, size_t errlen)
{
    return board_setting_apply(d, &setting_quantum, cycles, was, err, errlen);
}

int render_untimed_set(tm3drv *d, uint32_t on, uint32_t *was, char *err, size_t errlen)
{
    return board_setting_apply(d, &setting_untimed, on, was, err, errlen);
}

/* One tile's run: start, wait in slices so the progress hook hears from us while
 * the run goes on - pixels done before the tile plus the jig's live RUN_PROGRESS
 * (eye rays with results) where the board has it - abort after opts->timeout_ms. */
static int run_tile(tm3drv *d, const struct render_opts *opts, uint64_t done, uint64_t tile_pixels, uint64_t total,
                    uint64_t *cycles, char *err, size_t errlen)
{
    int live = (tm3drv_features(d) & TM3_FEAT_RUN_PROGRESS) != 0;
    int limit = opts->timeout_ms > 0 ? opts->timeout_ms : tm3drv_timeout(d);
    if (tm3drv_run_start(d) != 0) {
        snprintf(err, errlen, "%s", tm3drv_errmsg(d));
        return -1;
    }
    double t0 = now_ms();
    for (;;) {
        double left = limit - (now_ms() - t0);
        if (left <= 0) {
            tm3drv_run_abort(d);
            snprintf(err, errlen, "a tile's run did not finish within %d ms (aborted)", limit);
            return -1;
        }
        int slice = opts->progress ? RENDER_PROGRESS_MS : limit;
        int rc = tm3drv_run_wait(d, left < slice ? (int)left + 1 : slice, cycles);
        if (rc == 0) return 0;
        if (rc != TM3DRV_E_TIMEOUT) {
            snprintf(err, errlen, "%s", tm3drv_errmsg(d));
            return -1;
        }
        if (!opts->progress) continue;
        uint64_t in_tile = 0;
        if (live && tm3drv_read64(d, tm3_chip_reg(RENDER_CHIP_JIG, TM3_CHIP_RUN_PROGRESS), &in_tile) != 0) {
            snprintf(err, errlen, "%s", tm3drv_errmsg(d));
            return -1;
        }
        if (in_tile > tile_pixels) in_tile = tile_pixels; /* a board's word, not trusted past the tile */
        opts->progress(opts->progress_ctx, done + in_tile, total);
    }
}

int render_run(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam,
               const struct render_opts *opts, struct render_result *out, char *err, size_t errlen)
{
    memset(out, 0, sizeof *out);
    uint64_t pixels = (uint64_t)cam->width * cam->height;
    const struct render_shade_table *shade = opts->shade;
    struct tm3_hit *hits = calloc(pixels, sizeof *hits);
    struct tm3_hit_rec *recs = malloc(RENDER_TILE_MAX_PIXELS * sizeof *recs);
    uint8_t *rgb = shade ? malloc(pixels * TM3_SHADE_PIXEL_BYTES) : NULL;
    int rc = -1;
    if (!hits || !recs || (shade && !rgb)) {
        snprintf(err, errlen, "out of memory for a %ux%u image", cam->width, cam->height);
        goto fail;
    }
    if (opts->target_chip != RENDER_CHIP_ISECT && !opts->setup_target) {
        snprintf(err, errlen, "target chip %u needs a setup_target hook (only the isect unit needs none)",
                 opts->target_chip);
        goto fail;
    }
    if (opts->isect_div_bits && (opts->isect_div_bits < ISECT_DIV_CYCLES_MIN || opts->isect_div_bits > ISECT_DIV_CYCLES)) {
        snprintf(err, errlen, "a divider of %u quotient bits is outside %u..%u", opts->isect_div_bits,
                 ISECT_DIV_CYCLES_MIN, ISECT_DIV_CYCLES);
        goto fail;
    }
    if (!isect_method_name(opts->isect_method) ||
        (opts->isect_method == TM3_METHOD_WATERTIGHT && opts->fidelity == TM3_FIDELITY_CYCLE)) {
        snprintf(err, errlen, isect_method_name(opts->isect_method)
                                  ? "the watertight method has no cycle-stepped model (use the fast fidelity)"
                                  : "intersection method %u is neither 0 (paper) nor 1 (watertight)",
                 opts->isect_method);
        goto fail;
    }
    if (opts->target_chip >= TM3_NUM_CHIPS || opts->target_chip == RENDER_CHIP_JIG ||
        (shade && opts->target_chip == RENDER_CHIP_SHADER)) {
        snprintf(err, errlen, "target chip %u is not a unit the jig can send rays to", opts->target_chip);
        goto fail;
    }
    if (shade && (!shade->bytes || shade->len != 8 * ((size_t)shade->count + 1) ||
                  shade->len > RENDER_SHADER_STATUS_ADDR - RENDER_SHADER_TABLE_ADDR)) {
        snprintf(err, errlen, "the shading table (%u records) does not fit the shader's SRAM layout",
                 shade->count);
        goto fail;
    }
    if (shade && shade->count != img->stats.triangles) {
        snprintf(err, errlen, "the shading table has %u records but the scene has %u triangle records",
                 shade->count, img->stats.triangles);
        goto fail;
    }
    uint64_t camw[TM3_CAMERA_WORDS];
    uint8_t camb[TM3_CAMERA_BYTES];
    struct tm3_camera back;
    tm3_camera_pack(cam, camw);
    if (tm3_camera_unpack(camw, &back) != 0) {
        snprintf(err, errlen, "the camera record is not valid (image %ux%u, eye inside the world, directions in "
                 "range, direction bits %u in %u..%u)", cam->width, cam->height, cam->dir_bits,
                 TM3_CAMERA_DIR_BITS_MIN, TM3_DIR_BITS);
        goto fail;
    }
    if (opts->untimed > 1) {
        snprintf(err, errlen, "untimed %u: expected 0 or 1", opts->untimed);
        goto fail;
    }
    /* The link latency of every tile's run, and what the board says it is. */
    if (opts->link_latency && render_link_latency_set(d, opts->link_latency, NULL, err, errlen) != 0) goto fail;
    if ((tm3drv_features(d) & TM3_FEAT_LINK_LATENCY) &&
        tm3drv_read32(d, TM3_REG_LINK_LATENCY, &out->link_latency) != 0)
        goto drv_fail;
    /* The same for the chips' decoupling window (0: the exact channel clocks). */
    if (opts->quantum && render_quantum_set(d, opts->quantum, NULL, err, errlen) != 0) goto fail;
    out->have_quantum = (tm3drv_features(d) & TM3_FEAT_QUANTUM) != 0;
    if (out->have_quantum && tm3drv_read32(d, TM3_REG_SYNC_QUANTUM, &out->quantum) != 0) goto drv_fail;
    /* Timed or untimed, whatever the board had (a board without the register is timed). */
    if ((opts->untimed || (tm3drv_features(d) & TM3_FEAT_UNTIMED)) &&
        render_untimed_set(d, opts->untimed, NULL, err, errlen) != 0)
        goto fail;
    if ((tm3drv_features(d) & TM3_FEAT_UNTIMED) && tm3drv_read32(d, TM3_REG_UNTIMED, &out->untimed) != 0)
        goto drv_fail;
    /* The scene into the isect unit's SRAM, the camera into the jig's. */
    if (tm3drv_dma_write(d, RENDER_CHIP_ISECT, 0, img->sram, img->len) != 0) goto drv_fail;
    tm3_words_store(camb, camw, TM3_CAMERA_WORDS);
    if (tm3drv_dma_write(d, RENDER_CHIP_JIG, RENDER_JIG_CAMERA_ADDR, camb, sizeof camb) != 0) goto drv_fail;
    /* The shading table into the shader's SRAM. */
    if (shade && tm3drv_dma_write(d, RENDER_CHIP_SHADER, RENDER_SHADER_TABLE_ADDR, shade->bytes, shade->len) != 0)
        goto drv_fail;
    /* Every chip that takes no part (the shader without shading, the hierarchy unit
     * in brute force) goes back to blank, so a role left over from an earlier
     * command does not join the runs. */
    for (uint32_t c = 0; c < TM3_NUM_CHIPS && c < tm3drv_num_chips(d); c++) {
        if (c == RENDER_CHIP_ISECT || c == RENDER_CHIP_JIG || c == opts->target_chip ||
            (shade && c == RENDER_CHIP_SHADER))
            continue;
        struct tm3_chip_info ci;
        if (tm3drv_chip_info(d, c, &ci) != 0) goto drv_fail;
        if (ci.role != TM3_ROLE_BLANK && tm3drv_reset_chip(d, c) != 0) goto drv_fail;
    }
    int stats_room = img->len <= RENDER_ISECT_STATS_ADDR;
    uint32_t ip[TM3_NUM_PARAMS] = {0};
    ip[TM3_ISECT_FIDELITY] = opts->fidelity;
    ip[TM3_ISECT_STATS] = stats_room ? RENDER_ISECT_STATS_ADDR : 0;
    ip[TM3_ISECT_PIPES] = opts->isect_pipes;
    ip[TM3_ISECT_READ_CYCLES] = opts->isect_read_cycles;
    ip[TM3_ISECT_DIV_BITS] = opts->isect_div_bits;
    ip[TM3_ISECT_METHOD] = opts->isect_method;
    if (tm3drv_program(d, RENDER_CHIP_ISECT, TM3_ROLE_ISECT, ip) != 0) goto drv_fail;
    if (opts->setup_target && opts->setup_target(opts->target_ctx, d, err, errlen) != 0) goto fail;
    /* Tiles: whole rows, as many as the jig's SRAM holds (or tile_rows). */
    uint32_t rows = (uint32_t)(RENDER_TILE_MAX_PIXELS / cam->width);
    if (rows == 0) {
        snprintf(err, errlen, "an image %u pixels wide does not fit the jig's SRAM (at most %u)", cam->width,
                 (unsigned)RENDER_TILE_MAX_PIXELS);
        goto fail;
    }
    if (opts->tile_rows && opts->tile_rows < rows) rows = opts->tile_rows;
    int isect_seen = stats_room;
    /* The chips every tile's run has: those the loop above did not reset. */
    uint32_t in_runs = 1u << RENDER_CHIP_ISECT | 1u << RENDER_CHIP_JIG | 1u << opts->target_chip |
                       (shade ? 1u << RENDER_CHIP_SHADER : 0);
    out->have_chip_runs = (tm3drv_features(d) & TM3_FEAT_RUN_STATS) != 0;
    if (out->have_chip_runs) out->chips_in_runs = in_runs;
    for (uint32_t y0 = 0; y0 < cam->height; y0 += rows) {
        uint32_t th = cam->height - y0 < rows ? cam->height - y0 : rows;
        uint32_t jp[TM3_NUM_PARAMS] = {0};
        jp[TM3_JIG_TARGET] = opts->target_chip;
        jp[TM3_JIG_CAMERA] = RENDER_JIG_CAMERA_ADDR;
        jp[TM3_JIG_RESULTS] = RENDER_JIG_RESULTS_ADDR;
        jp[TM3_JIG_TILE_XY] = y0 << 16;
        jp[TM3_JIG_TILE_WH] = cam->width | th << 16;
        jp[TM3_JIG_NTRIS] = img->stats.triangles;
        jp[TM3_JIG_CREDITS] = opts->credits;
        jp[TM3_JIG_SHADER] = shade ? TM3_JIG_SHADER_EN | RENDER_CHIP_SHADER : 0;
        if (tm3drv_program(d, RENDER_CHIP_JIG, TM3_ROLE_JIG, jp) != 0) goto drv_fail;
        if (shade) {
            uint32_t sp[TM3_NUM_PARAMS] = {0};
            sp[TM3_SHADER_TABLE] = RENDER_SHADER_TABLE_ADDR;
            sp[TM3_SHADER_FB] = RENDER_SHADER_FB_ADDR;
            sp[TM3_SHADER_TILE_XY] = y0 << 16;
            sp[TM3_SHADER_TILE_WH] = cam->width | th << 16;
            sp[TM3_SHADER_LIGHT] = opts->light;
            sp[TM3_SHADER_AMBIENT] = opts->ambient;
            sp[TM3_SHADER_BACKGROUND] = opts->background;
            sp[TM3_SHADER_STATUS] = RENDER_SHADER_STATUS_ADDR;
            if (tm3drv_program(d, RENDER_CHIP_SHADER, TM3_ROLE_SHADER, sp) != 0) goto drv_fail;
        }
        if (isect_seen) { /* poison the counter block: a unit that does not write it is seen */
            uint8_t poison[TM3_IS_COUNT * 8];
            memset(poison, 0xff, sizeof poison);
            if (tm3drv_dma_write(d, RENDER_CHIP_ISECT, RENDER_ISECT_STATS_ADDR, poison, sizeof poison) != 0)
                goto drv_fail;
        }
        uint64_t cycles;
        uint64_t done_before = (uint64_t)y0 * cam->width;
        if (run_tile(d, opts, done_before, (uint64_t)cam->width * th, pixels, &cycles, err, errlen) != 0) goto fail;
        if ((out->have_chip_runs || out->have_quantum) && read_chip_runs(d, in_runs, out) != 0) goto drv_fail;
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
        if (shade) {
            uint8_t *dst = rgb + (size_t)y0 * cam->width * TM3_SHADE_PIXEL_BYTES;
            if (tm3drv_dma_read(d, RENDER_CHIP_SHADER, RENDER_SHADER_FB_ADDR, dst, n * TM3_SHADE_PIXEL_BYTES) != 0)
                goto drv_fail;
            uint8_t ssb[TM3_SHADE_STATUS_WORDS * 8];
            if (tm3drv_dma_read(d, RENDER_CHIP_SHADER, RENDER_SHADER_STATUS_ADDR, ssb, sizeof ssb) != 0) goto drv_fail;
            out->shaded_hits += tm3_get_le64(ssb + 8);
        }
        if (isect_seen && read_isect_stats(d, out, &isect_seen) != 0) goto drv_fail;
        out->run_cycles += cycles;
        out->jig_cycles += st[1] - st[0] + 1;
        out->tiles++;
        if (opts->after_tile && opts->after_tile(opts->target_ctx, d, out, err, errlen) != 0) goto fail;
        if (opts->progress) opts->progress(opts->progress_ctx, (uint64_t)(y0 + th) * cam->width, pixels);
    }
    out->have_isect_stats = isect_seen;
    if (!isect_seen) out->isect_requests = out->isect_records = out->isect_tests = out->isect_busy_cycles = 0;
    if (opts->target_chip == RENDER_CHIP_ISECT) {
        out->have_triangle_tests = isect_seen;
        out->triangle_tests = isect_seen ? out->isect_tests : 0;
        out->have_node_tests = 1; /* brute force tests no bounding objects */
        out->node_tests = 0;
    }
    out->hits = hits;
    out->rgb = rgb;
    hits = NULL;
    rgb = NULL;
    rc = 0;
    goto fail;
drv_fail:
    snprintf(err, errlen, "%s", tm3drv_errmsg(d));
fail:
    free(hits);
    free(rgb);
    free(recs);
    return rc;
}
