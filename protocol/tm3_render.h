/*
 * tm3_render.h - what a host writes into and reads from the test jig's SRAM to
 * render (paper §5: "a simple test jig ... to generate the necessary eye rays and
 * store the results ... a cycle accurate counter"), and the eye-ray generator both
 * the jig and the host's references use, so they trace the very same rays.
 *
 * Camera (fixed point, in the jig's SRAM at JIG_PARAM_CAMERA), 13 words:
 *   words 0..2   eye x, y, z      world coordinates, 0 .. TM3_WORLD_MAX
 *   words 3..5   base x, y, z     direction through the centre of pixel (0, 0), int64
 *   words 6..8   dx x, y, z       direction step per pixel to the right, int64
 *   words 9..11  dy x, y, z       direction step per pixel down, int64
 *   word 12      width | height << 32   the whole image, 1 .. 16384 each
 * Directions are in any common fixed-point scale; |base| + width*|dx| +
 * height*|dy| must stay below 2^61 in each component (checked).
 *
 * Jig status (written at JIG_PARAM_CAMERA + TM3_JIG_STATUS_OFFSET at the end of a
 * run), 4 words: first send cycle, last result cycle, ray groups, rays.
 * Results: one tm3_hit_rec (16 bytes) per pixel of the tile, row-major.
 */
#ifndef TM3_RENDER_H
#define TM3_RENDER_H

#include <stdint.h>

#include "tm3_scene.h"

#define TM3_CAMERA_WORDS 13u
#define TM3_CAMERA_BYTES (TM3_CAMERA_WORDS * 8u)
#define TM3_JIG_STATUS_OFFSET 128u
#define TM3_JIG_STATUS_WORDS 4u
#define TM3_IMAGE_MAX_DIM 16384u
#define TM3_CAMERA_DIR_LIMIT (1ll << 61)

/* Jig parameters (CHIP_PARAMn of a TM3_ROLE_JIG chip). */
#define TM3_JIG_TARGET 0  /* chip that answers ray groups: the isect unit or the hierarchy unit */
#define TM3_JIG_CAMERA 1  /* SRAM byte address of the camera record (8-aligned) */
#define TM3_JIG_RESULTS 2 /* SRAM byte address of the tile's results (8-aligned) */
#define TM3_JIG_TILE_XY 3 /* tile origin: x | y << 16 */
#define TM3_JIG_TILE_WH 4 /* tile size: w | h << 16, 1 .. 16384 each */
#define TM3_JIG_NTRIS 5   /* with the isect unit as target: test triangles 0 .. NTRIS-1 */
#define TM3_JIG_CREDITS 6 /* ray groups in flight, 1 .. 8 (0: 2) */

/* Isect unit parameters (CHIP_PARAMn of a TM3_ROLE_ISECT chip). */
#define TM3_ISECT_FIDELITY 0  /* 0: cycle-stepped pipeline; 1: reference arithmetic, timed by formula */
#define TM3_ISECT_STATS 1     /* SRAM byte address (8-aligned) of the counter block (tm3_hier.h), 0: none */
#define TM3_FIDELITY_CYCLE 0u
#define TM3_FIDELITY_FAST 1u

struct tm3_camera {
    uint32_t eye[3];
    int64_t base[3], dx[3], dy[3];
    uint32_t width, height;
};

static inline void tm3_camera_pack(const struct tm3_camera *c, uint64_t w[TM3_CAMERA_WORDS])
{
    for (int i = 0; i < 3; i++) {
        w[i] = c->eye[i];
        w[3 + i] = (uint64_t)c->base[i];
        w[6 + i] = (uint64_t)c->dx[i];
        w[9 + i] = (uint64_t)c->dy[i];
    }
    w[12] = (uint64_t)c->width | (uint64_t)c->height << 32;
}

static inline int64_t tm3_abs64(int64_t x) { return x < 0 ? -x : x; }

/* Unpack and check; returns 0 or -1 (eye outside the world, size or range bad). */
static inline int tm3_camera_unpack(const uint64_t w[TM3_CAMERA_WORDS], struct tm3_camera *c)
{
    c->width = (uint32_t)w[12];
    c->height = (uint32_t)(w[12] >> 32);
    if (c->width < 1 || c->width > TM3_IMAGE_MAX_DIM || c->height < 1 || c->height > TM3_IMAGE_MAX_DIM) return -1;
    for (int i = 0; i < 3; i++) {
        if (w[i] > TM3_WORLD_MAX) return -1;
        c->eye[i] = (uint32_t)w[i];
        c->base[i] = (int64_t)w[3 + i];
        c->dx[i] = (int64_t)w[6 + i];
        c->dy[i] = (int64_t)w[9 + i];
        /* Each term below the limit / 4 keeps base + x*dx + y*dy below the limit. */
        if (tm3_abs64(c->base[i]) >= TM3_CAMERA_DIR_LIMIT / 4) return -1;
        if (tm3_abs64(c->dx[i]) >= TM3_CAMERA_DIR_LIMIT / 4 / TM3_IMAGE_MAX_DIM) return -1;
        if (tm3_abs64(c->dy[i]) >= TM3_CAMERA_DIR_LIMIT / 4 / TM3_IMAGE_MAX_DIM) return -1;
    }
    return 0;
}

/* The eye ray through pixel (x, y): D = base + x*dx + y*dy, then shifted right
 * (arithmetic) until every component fits 16 bits signed - a priority encoder and
 * a barrel shifter in hardware.  Returns -1 for a zero direction. */
static inline int tm3_camera_ray(const struct tm3_camera *c, uint32_t x, uint32_t y, struct tm3_ray *r)
{
    int64_t d[3];
    int64_t big = 0;
    for (int i = 0; i < 3; i++) {
        d[i] = c->base[i] + (int64_t)x * c->dx[i] + (int64_t)y * c->dy[i];
        if (tm3_abs64(d[i]) > big) big = tm3_abs64(d[i]);
    }
    if (big == 0) return -1;
    unsigned shift = 0;
    while ((big >> shift) > TM3_DIR_MAX) shift++;
    for (int i = 0; i < 3; i++) {
        r->o[i] = c->eye[i];
        r->d[i] = (int16_t)(d[i] >> shift);
    }
    if (r->d[0] == 0 && r->d[1] == 0 && r->d[2] == 0) return -1;
    r->id = y * c->width + x;
    return 0;
}

#endif /* TM3_RENDER_H */
