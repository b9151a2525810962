/*
 * tm3_render.h - what a host writes into and reads from the test jig's SRAM to
 * render (paper §5: "a simple test jig ... to generate the necessary eye rays and
 * store the results ... a cycle accurate counter"), and the eye-ray generator both
 * the jig and the host's references use, so they trace the very same rays.
 *
 * Camera (fixed point, in the jig's SRAM at JIG_PARAM_CAMERA), 14 words:
 *   words 0..2   eye x, y, z      world coordinates, 0 .. TM3_WORLD_MAX
 *   words 3..5   base x, y, z     direction through the centre of pixel (0, 0), int64
 *   words 6..8   dx x, y, z       direction step per pixel to the right, int64
 *   words 9..11  dy x, y, z       direction step per pixel down, int64
 *   word 12      width | height << 32   the whole image, 1 .. 16384 each
 *   word 13      ray direction precision: significant bits per component,
 *                TM3_CAMERA_DIR_BITS_MIN .. 16 (0: 16, the full field)
 * Directions are in any common fixed-point scale; |base| + width*|dx| +
 * height*|dy| must stay below 2^61 in each component (checked).
 *
 * Jig status (written at JIG_PARAM_CAMERA + TM3_JIG_STATUS_OFFSET at the end of a
 * run), 4 words: first send cycle, last result cycle, ray groups, rays.
 * Results: one tm3_hit_rec (16 bytes) per pixel of the tile, row-major.
 *
 * Shader (FPGA 3, TM3_ROLE_SHADER - our extension, not in the paper): the jig
 * forwards every result group to it; it looks each hit triangle up in a shading
 * table in its own SRAM and writes the tile's RGB8 pixels into a framebuffer in
 * that SRAM.  Formats and the integer shading rule are below ("shader"); the
 * prose is docs/render.md.
 */
#ifndef TM3_RENDER_H
#define TM3_RENDER_H

#include <stdint.h>

#include "tm3_scene.h"

#define TM3_CAMERA_WORDS 14u
#define TM3_CAMERA_BYTES (TM3_CAMERA_WORDS * 8u)
#define TM3_JIG_STATUS_OFFSET 128u
#define TM3_JIG_STATUS_WORDS 4u
#define TM3_IMAGE_MAX_DIM 16384u
#define TM3_CAMERA_DIR_LIMIT (1ll << 61)
#define TM3_CAMERA_DIR_BITS_MIN 4u /* coarsest ray direction precision the generator makes */

/* Jig parameters (CHIP_PARAMn of a TM3_ROLE_JIG chip). */
#define TM3_JIG_TARGET 0  /* chip that answers ray groups: the isect unit or the hierarchy unit */
#define TM3_JIG_CAMERA 1  /* SRAM byte address of the camera record (8-aligned) */
#define TM3_JIG_RESULTS 2 /* SRAM byte address of the tile's results (8-aligned) */
#define TM3_JIG_TILE_XY 3 /* tile origin: x | y << 16 */
#define TM3_JIG_TILE_WH 4 /* tile size: w | h << 16, 1 .. 16384 each */
#define TM3_JIG_NTRIS 5   /* with the isect unit as target: test triangles 0 .. NTRIS-1 */
#define TM3_JIG_CREDITS 6 /* ray groups in flight, 1 .. 8 (0: 2) */
#define TM3_JIG_SHADER 7  /* 0: no shader; TM3_JIG_SHADER_EN | chip: forward every result group to it */
#define TM3_JIG_SHADER_EN 0x100u

/* Isect unit parameters (CHIP_PARAMn of a TM3_ROLE_ISECT chip). */
#define TM3_ISECT_FIDELITY 0  /* 0: cycle-stepped pipeline; 1: reference arithmetic, timed by formula */
#define TM3_ISECT_STATS 1     /* SRAM byte address (8-aligned) of the counter block (tm3_hier.h), 0: none */
/* Board profile (docs/architecture.md, "Enhanced profile"; paper §6): the prototype is
 * 1 pipe reading a record in 3 cycles for one datapath; the enhanced system has 2
 * memory banks (pipes), each reading a record per cycle for 3 datapaths. */
#define TM3_ISECT_PIPES 2       /* memory bank + datapath sets: 1 or 2 (0: 1) */
#define TM3_ISECT_READ_CYCLES 3 /* cycles per record read: 3 (one datapath) or 1 (three; fast fidelity only) (0: 3) */
/* Number format of the divider (docs/datapath.md §8): quotient bits = divider
 * steps, 16 .. 31 (0: 31, the paper's).  t is then Q15.(n-15), u and v Q1.(n-1),
 * still reported as Q15.16 / Q1.30 with the missing low bits 0; the latency is
 * 7 + n cycles. */
#define TM3_ISECT_DIV_BITS 4
/* Intersection method (docs/datapath.md §9): 0 the paper's Moller-Trumbore, 1 the
 * watertight test of Woop, Benthin and Wald (fast fidelity only; bounding-object
 * quads keep the paper's test).  Same record format, same number formats; the
 * watertight hit decision takes 9 stages, so its latency is 9 + DIV_BITS cycles. */
#define TM3_ISECT_METHOD 5
#define TM3_METHOD_PAPER 0u
#define TM3_METHOD_WATERTIGHT 1u
#define TM3_FIDELITY_CYCLE 0u
#define TM3_FIDELITY_FAST 1u

struct tm3_camera {
    uint32_t eye[3];
    int64_t base[3], dx[3], dy[3];
    uint32_t width, height;
    uint32_t dir_bits; /* significant bits per direction component, 4 .. TM3_DIR_BITS (0: TM3_DIR_BITS) */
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
    w[13] = c->dir_bits == TM3_DIR_BITS ? 0 : c->dir_bits; /* 0 stays 0 */
}

static inline int64_t tm3_abs64(int64_t x) { return x < 0 ? -x : x; }

/* Unpack and check; returns 0 or -1 (eye outside the world, size or range bad). */
static inline int tm3_camera_unpack(const uint64_t w[TM3_CAMERA_WORDS], struct tm3_camera *c)
{
    c->width = (uint32_t)w[12];
    c->height = (uint32_t)(w[12] >> 32);
    if (c->width < 1 || c->width > TM3_IMAGE_MAX_DIM || c->height < 1 || c->height > TM3_IMAGE_MAX_DIM) return -1;
    if (w[13] != 0 && (w[13] < TM3_CAMERA_DIR_BITS_MIN || w[13] > TM3_DIR_BITS)) return -1;
    c->dir_bits = w[13] ? (uint32_t)w[13] : TM3_DIR_BITS;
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
 * a barrel shifter in hardware.  With dir_bits < 16 each component then keeps only
 * its dir_bits most significant bits of the 16-bit field (the low 16 - dir_bits
 * cleared, magnitude truncated towards zero): a narrower direction format in the
 * same field, so t keeps its range.  Returns -1 for a zero direction. */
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
    unsigned drop = c->dir_bits && c->dir_bits < TM3_DIR_BITS ? TM3_DIR_BITS - c->dir_bits : 0;
    for (int i = 0; i < 3; i++) {
        int64_t m = tm3_abs64(d[i] >> shift);
        m = (m >> drop) << drop;
        r->o[i] = c->eye[i];
        r->d[i] = (int16_t)((d[i] >> shift) < 0 ? -m : m);
    }
    if (r->d[0] == 0 && r->d[1] == 0 && r->d[2] == 0) return -1;
    r->id = y * c->width + x;
    return 0;
}

/* ---- shader (FPGA 3, TM3_ROLE_SHADER: our extension) ---------------------------
 *
 * Shading table (in the shader's SRAM at SHADER_TABLE, 8-aligned), 1 + count words:
 *   header word: bits 0..31 magic TM3_SHADE_MAGIC   32..63 record count (1 .. TM3_SHADE_MAX_RECS)
 *   record i (triangle id i, i.e. the intersection unit's record index), one word:
 *     bits  0..11 n.x   12..23 n.y   24..35 n.z   signed, unit normal x 2047 (TM3_SHADE_NORMAL_ONE)
 *     bits 36..43 R     44..51 G     52..59 B     the surface colour, 0..255
 *     bits 60..63 reserved (0)
 * One word, so the pipeline reads a record in one SRAM cycle.
 *
 * Framebuffer (at SHADER_FB, 8-aligned): the tile's pixels row-major, 3 bytes each
 * (R, G, B), packed (pixel k at byte 3k).
 * Status (at SHADER_STATUS unless 0, written at run end), 4 words:
 *   pixels shaded, pixels that hit, first group's arrival cycle, last pixel's write cycle.
 *
 * Shading of one pixel, all integer (the host recomputes it bit for bit):
 *   miss:  background colour
 *   hit:   dot = n.x*l.x + n.y*l.y + n.z*l.z     (|dot| <= 2047*511*3 < 2^22)
 *          d   = min(255, (|dot| + 2048) >> 12)  two-sided Lambert, 0..255
 *          f   = A + (((256 - A) * d) >> 8)      A = ambient, 0..256; f 0..256
 *          c'  = min(255, (c * f + 128) >> 8)    per channel c of the record
 *   A triangle id at or past the table's count, or a record with reserved bits
 *   set, is an error that stops the run.
 * Light direction l: unit vector x 511 (TM3_SHADE_LIGHT_ONE), three signed 10-bit
 * fields packed in SHADER_LIGHT (bits 0..9 x, 10..19 y, 20..29 z, 30..31 zero).
 * Only its axis matters (two-sided), so l and -l shade alike.
 */
#define TM3_SHADER_TABLE 0      /* SRAM byte address of the shading table (8-aligned) */
#define TM3_SHADER_FB 1         /* SRAM byte address of the framebuffer (8-aligned) */
#define TM3_SHADER_TILE_XY 2    /* tile origin: x | y << 16 (the jig's TILE_XY) */
#define TM3_SHADER_TILE_WH 3    /* tile size: w | h << 16, 1 .. 16384 each */
#define TM3_SHADER_LIGHT 4      /* light direction, packed (tm3_shade_light_pack) */
#define TM3_SHADER_AMBIENT 5    /* ambient share of the colour, 0 .. 256 (256 = full colour) */
#define TM3_SHADER_BACKGROUND 6 /* colour of a miss: 0xRRGGBB */
#define TM3_SHADER_STATUS 7     /* SRAM byte address (8-aligned) of the status words, 0: none */

#define TM3_SHADE_MAGIC 0x43334d54u /* "TM3C" as little-endian bytes */
#define TM3_SHADE_NORMAL_ONE 2047
#define TM3_SHADE_LIGHT_ONE 511
#define TM3_SHADE_AMBIENT_MAX 256u
#define TM3_SHADE_MAX_RECS (TM3_SRAM_BYTES / 8u - 1u)
#define TM3_SHADE_STATUS_WORDS 4u
#define TM3_SHADE_PIXEL_BYTES 3u

struct tm3_shade_rec {
    int16_t n[3];   /* -2048 .. 2047 (a unit normal uses +-2047) */
    uint8_t rgb[3];
};

/* Sign-extend the n-bit field of w at lo. */
static inline int32_t tm3_sfield(uint64_t w, unsigned lo, unsigned n)
{
    uint64_t v = tm3_field(w, lo, n);
    return (int32_t)(v >= (1ull << (n - 1)) ? (int64_t)v - (1ll << n) : (int64_t)v);
}

static inline uint64_t tm3_shade_rec_pack(const struct tm3_shade_rec *r)
{
    uint64_t w = 0;
    for (int i = 0; i < 3; i++) {
        w |= ((uint64_t)(uint16_t)r->n[i] & 0xfffu) << (12 * i);
        w |= (uint64_t)r->rgb[i] << (36 + 8 * i);
    }
    return w;
}

/* Unpack; returns 0, or -1 when reserved bits are set. */
static inline int tm3_shade_rec_unpack(uint64_t w, struct tm3_shade_rec *r)
{
    for (int i = 0; i < 3; i++) {
        r->n[i] = (int16_t)tm3_sfield(w, 12 * (unsigned)i, 12);
        r->rgb[i] = (uint8_t)tm3_field(w, 36 + 8 * (unsigned)i, 8);
    }
    return tm3_field(w, 60, 4) ? -1 : 0;
}

/* Light components (each -511 .. 511) into the SHADER_LIGHT parameter. */
static inline uint32_t tm3_shade_light_pack(const int32_t l[3])
{
    uint32_t p = 0;
    for (int i = 0; i < 3; i++) p |= ((uint32_t)l[i] & 0x3ffu) << (10 * i);
    return p;
}

/* Unpack; returns 0, or -1 when bits 30..31 are set or a component is -512. */
static inline int tm3_shade_light_unpack(uint32_t p, int32_t l[3])
{
    for (int i = 0; i < 3; i++) {
        l[i] = tm3_sfield(p, 10 * (unsigned)i, 10);
        if (l[i] < -TM3_SHADE_LIGHT_ONE) return -1;
    }
    return (p >> 30) ? -1 : 0;
}

/* The shading rule above for one hit pixel (rec) or a miss (rec NULL). */
static inline void tm3_shade_pixel(const struct tm3_shade_rec *rec, const int32_t l[3], uint32_t ambient,
                                   uint32_t background, uint8_t out[3])
{
    if (!rec) {
        out[0] = (uint8_t)(background >> 16);
        out[1] = (uint8_t)(background >> 8);
        out[2] = (uint8_t)background;
        return;
    }
    int32_t dot = rec->n[0] * l[0] + rec->n[1] * l[1] + rec->n[2] * l[2];
    uint32_t mag = (uint32_t)(dot < 0 ? -dot : dot);
    uint32_t d = (mag + 2048u) >> 12;
    if (d > 255) d = 255;
    uint32_t f = ambient + (((TM3_SHADE_AMBIENT_MAX - ambient) * d) >> 8);
    for (int i = 0; i < 3; i++) {
        uint32_t c = (rec->rgb[i] * f + 128u) >> 8;
        out[i] = (uint8_t)(c > 255 ? 255 : c);
    }
}

#endif /* TM3_RENDER_H */
