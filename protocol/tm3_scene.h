/*
 * tm3_scene.h - the SRAM formats of the ray-triangle intersection unit (FPGA 0,
 * paper §4.1-4.2): the packed triangle record a host scene compiler writes into
 * a chip's SRAM, the scene header in front of the records, the fixed-point ray
 * record and the per-ray result record.  Host (hostdrv/render/scene_compile.c) and chip
 * (protocol/model/isect.c) both include this header; docs/datapath.md is its prose.
 *
 * SRAM word: 64 bits, little-endian.  The paper (§4.2) reads one triangle in 3
 * cycles, one SRAM word per cycle, so a word must hold at least a third of the
 * 182 triangle bits (3 x 28 origin + 6 x 16 offsets + 2 scale bits): 61 bits.
 * 64 is the smallest power-of-two width that does; 3 x 64 = 192 bits per record
 * leaves 10 reserved bits.  2 MiB of SRAM = 262144 words = 87381 records.
 *
 * A triangle's identifier is its record index (§4.2: "triangle identifiers ...
 * are memory pointers"), so no id field is stored: record i lives at byte
 * TM3_SCENE_TRI_BASE + 24 * i.
 */
#ifndef TM3_SCENE_H
#define TM3_SCENE_H

#include <stdint.h>

#include "tm3_proto.h"

/* ---- the number formats (paper §4.1) --------------------------------------- */
#define TM3_WORLD_BITS 28u                           /* unsigned world coordinate */
#define TM3_WORLD_MAX ((1u << TM3_WORLD_BITS) - 1u)  /* largest world coordinate */
#define TM3_OFFSET_BITS 16u                          /* signed vertex offset */
#define TM3_OFFSET_MIN (-32768)
#define TM3_OFFSET_MAX 32767
#define TM3_SCALE_BITS 2u      /* offset granularity code k: x 2^(4k) */
#define TM3_SCALE_LOG2_STEP 4u /* k = 0,1,2,3 -> x1, x16, x256, x4096 */
#define TM3_NUM_SCALES 4u
#define TM3_DIR_BITS 16u       /* signed ray direction component (our choice) */
#define TM3_DIR_MIN (-32768)
#define TM3_DIR_MAX 32767

/* ---- SRAM geometry --------------------------------------------------------- */
#define TM3_SRAM_WORD_BYTES 8u /* one memory-controller read */
#define TM3_TRI_WORDS 3u       /* paper §4.2: 3 reads per triangle */
#define TM3_TRI_BYTES (TM3_TRI_WORDS * TM3_SRAM_WORD_BYTES)
#define TM3_RAY_WORDS 3u
#define TM3_RAY_BYTES (TM3_RAY_WORDS * TM3_SRAM_WORD_BYTES)
#define TM3_HIT_WORDS 2u
#define TM3_HIT_BYTES (TM3_HIT_WORDS * TM3_SRAM_WORD_BYTES)

/* Scene image: one header record at byte 0, then triangle records. */
#define TM3_SCENE_MAGIC 0x53334d54u /* "TM3S" as little-endian bytes */
#define TM3_SCENE_VERSION 1u
#define TM3_SCENE_HDR_BYTES TM3_TRI_BYTES
#define TM3_SCENE_TRI_BASE TM3_SCENE_HDR_BYTES
#define TM3_SCENE_MAX_TRIS ((TM3_SRAM_BYTES - TM3_SCENE_TRI_BASE) / TM3_TRI_BYTES) /* 87380 */

_Static_assert(3 * TM3_WORLD_BITS + 6 * TM3_OFFSET_BITS + TM3_SCALE_BITS <= TM3_TRI_WORDS * 64,
               "a triangle fits in three SRAM words");
_Static_assert(TM3_SRAM_BYTES % TM3_SRAM_WORD_BYTES == 0, "SRAM is whole words");
_Static_assert(TM3_SCENE_MAX_TRIS == 87380u, "2 MiB holds 87380 triangles after the header");

/* Byte address of triangle record `id` in SRAM. */
static inline uint32_t tm3_tri_addr(uint32_t id) { return TM3_SCENE_TRI_BASE + id * TM3_TRI_BYTES; }

/* ---- triangle record --------------------------------------------------------
 *   word 0: bits  0..27 v0.x   28..55 v0.y   56..57 scale   58 quad   59..63 reserved (0)
 *   word 1: bits  0..27 v0.z   28..43 e1.x   44..59 e1.y    60..63 reserved (0)
 *   word 2: bits  0..15 e1.z   16..31 e2.x   32..47 e2.y    48..63 e2.z
 * v0 is the 28-bit origin vertex; e1, e2 the signed 16-bit offsets of the other
 * two vertices, in units of 2^(4 * scale) world units: V1 = V0 + e1 << 4*scale.
 * The scale code is in word 0 so the datapath knows the shift after one read.
 * quad = 1 makes the record a parallelogram V0, V0+e1, V0+e1+e2, V0+e2: a face of
 * a bounding object (paper §2.2: six quadrilaterals, tested on the same datapath;
 * the hit rule becomes u <= det and v <= det instead of u + v <= det). */
struct tm3_tri {
    uint32_t v0[3];  /* 0 .. TM3_WORLD_MAX */
    int16_t e1[3];   /* V1 - V0 in granularity units */
    int16_t e2[3];   /* V2 - V0 in granularity units */
    uint8_t scale;   /* 0..3 */
    uint8_t quad;    /* 0 triangle, 1 parallelogram (bounding-object face) */
};

struct tm3_tri_rec {
    uint64_t w[TM3_TRI_WORDS];
};
_Static_assert(sizeof(struct tm3_tri_rec) == TM3_TRI_BYTES, "triangle record is 24 bytes");

/* Field helper: n bits of w starting at bit lo. */
static inline uint64_t tm3_field(uint64_t w, unsigned lo, unsigned n)
{
    return (w >> lo) & ((n >= 64) ? ~0ull : ((1ull << n) - 1));
}
/* Sign-extend a 16-bit field. */
static inline int16_t tm3_s16(uint64_t v)
{
    uint16_t u = (uint16_t)v;
    return (int16_t)(u >= 0x8000u ? (int32_t)u - 0x10000 : (int32_t)u);
}

/* Pack; returns 0, or -1 when a coordinate or the scale is out of range. */
static inline int tm3_tri_pack(const struct tm3_tri *t, struct tm3_tri_rec *r)
{
    for (int i = 0; i < 3; i++)
        if (t->v0[i] > TM3_WORLD_MAX) return -1;
    if (t->scale >= TM3_NUM_SCALES) return -1;
    if (t->quad > 1) return -1;
    r->w[0] = (uint64_t)t->v0[0] | (uint64_t)t->v0[1] << 28 | (uint64_t)t->scale << 56 |
              (uint64_t)t->quad << 58;
    r->w[1] = (uint64_t)t->v0[2] | (uint64_t)(uint16_t)t->e1[0] << 28 |
              (uint64_t)(uint16_t)t->e1[1] << 44;
    r->w[2] = (uint64_t)(uint16_t)t->e1[2] | (uint64_t)(uint16_t)t->e2[0] << 16 |
              (uint64_t)(uint16_t)t->e2[1] << 32 | (uint64_t)(uint16_t)t->e2[2] << 48;
    return 0;
}

/* Unpack; returns 0, or -1 when reserved bits are set (not a triangle record). */
static inline int tm3_tri_unpack(const struct tm3_tri_rec *r, struct tm3_tri *t)
{
    t->v0[0] = (uint32_t)tm3_field(r->w[0], 0, 28);
    t->v0[1] = (uint32_t)tm3_field(r->w[0], 28, 28);
    t->scale = (uint8_t)tm3_field(r->w[0], 56, 2);
    t->quad = (uint8_t)tm3_field(r->w[0], 58, 1);
    t->v0[2] = (uint32_t)tm3_field(r->w[1], 0, 28);
    t->e1[0] = tm3_s16(tm3_field(r->w[1], 28, 16));
    t->e1[1] = tm3_s16(tm3_field(r->w[1], 44, 16));
    t->e1[2] = tm3_s16(tm3_field(r->w[2], 0, 16));
    t->e2[0] = tm3_s16(tm3_field(r->w[2], 16, 16));
    t->e2[1] = tm3_s16(tm3_field(r->w[2], 32, 16));
    t->e2[2] = tm3_s16(tm3_field(r->w[2], 48, 16));
    return (tm3_field(r->w[0], 59, 5) || tm3_field(r->w[1], 60, 4)) ? -1 : 0;
}

/* Load / store n little-endian SRAM words at p. */
static inline void tm3_words_store(uint8_t *p, const uint64_t *w, unsigned n)
{
    for (unsigned i = 0; i < n; i++) tm3_put_le64(p + 8 * i, w[i]);
}
static inline void tm3_words_load(const uint8_t *p, uint64_t *w, unsigned n)
{
    for (unsigned i = 0; i < n; i++) w[i] = tm3_get_le64(p + 8 * i);
}

/* ---- scene header (record 0) ------------------------------------------------
 *   word 0: bits 0..31 magic TM3_SCENE_MAGIC  32..47 version  48..63 record bytes (24)
 *   word 1: bits 0..31 triangle count         32..63 byte address of record 0
 *   word 2: bits 0..31 quad records after the triangles (6 per bounding object)
 *           32..63 reserved (0)
 * Written by the compiler, checked by the chip before a run. */
struct tm3_scene_hdr {
    uint32_t magic;
    uint16_t version;
    uint16_t rec_bytes;
    uint32_t tri_count;
    uint32_t tri_base;
    uint32_t quad_count;  /* records tri_count .. tri_count + quad_count - 1 are quads */
};

static inline void tm3_scene_hdr_pack(const struct tm3_scene_hdr *h, uint64_t w[3])
{
    w[0] = (uint64_t)h->magic | (uint64_t)h->version << 32 | (uint64_t)h->rec_bytes << 48;
    w[1] = (uint64_t)h->tri_count | (uint64_t)h->tri_base << 32;
    w[2] = h->quad_count;
}

/* Unpack and validate against SRAM size; returns 0 or -1 (not a v1 scene / too big). */
static inline int tm3_scene_hdr_unpack(const uint64_t w[3], struct tm3_scene_hdr *h)
{
    h->magic = (uint32_t)w[0];
    h->version = (uint16_t)(w[0] >> 32);
    h->rec_bytes = (uint16_t)(w[0] >> 48);
    h->tri_count = (uint32_t)w[1];
    h->tri_base = (uint32_t)(w[1] >> 32);
    h->quad_count = (uint32_t)w[2];
    if (h->magic != TM3_SCENE_MAGIC || h->version != TM3_SCENE_VERSION ||
        h->rec_bytes != TM3_TRI_BYTES || (w[2] >> 32) != 0 || h->tri_base % TM3_SRAM_WORD_BYTES)
        return -1;
    if (h->tri_base > TM3_SRAM_BYTES ||
        ((uint64_t)h->tri_count + h->quad_count) * TM3_TRI_BYTES > TM3_SRAM_BYTES - h->tri_base)
        return -1;
    return 0;
}

/* ---- ray record --------------------------------------------------------------
 *   word 0: bits  0..27 o.x    28..55 o.y    56..63 reserved (0)
 *   word 1: bits  0..27 o.z    28..43 d.x    44..59 d.y    60..63 reserved (0)
 *   word 2: bits  0..15 d.z    16..47 ray id 48..63 reserved (0)
 * Origin in the 28-bit world space (so the eye must lie inside the world cube;
 * the compiler leaves room around the scene).  Direction: signed 16-bit
 * components, not normalised; the generator scales the largest |component| to
 * 32767.  16 bits is the widest direction that keeps the u and v numerators
 * within 64 bits (docs/datapath.md).  t is in units of |d|. */
struct tm3_ray {
    uint32_t o[3];  /* 0 .. TM3_WORLD_MAX */
    int16_t d[3];   /* not all zero */
    uint32_t id;    /* caller's tag (e.g. pixel index), returned with the result */
};

struct tm3_ray_rec {
    uint64_t w[TM3_RAY_WORDS];
};
_Static_assert(sizeof(struct tm3_ray_rec) == TM3_RAY_BYTES, "ray record is 24 bytes");

static inline int tm3_ray_pack(const struct tm3_ray *r, struct tm3_ray_rec *p)
{
    for (int i = 0; i < 3; i++)
        if (r->o[i] > TM3_WORLD_MAX) return -1;
    p->w[0] = (uint64_t)r->o[0] | (uint64_t)r->o[1] << 28;
    p->w[1] = (uint64_t)r->o[2] | (uint64_t)(uint16_t)r->d[0] << 28 |
              (uint64_t)(uint16_t)r->d[1] << 44;
    p->w[2] = (uint64_t)(uint16_t)r->d[2] | (uint64_t)r->id << 16;
    return 0;
}

static inline int tm3_ray_unpack(const struct tm3_ray_rec *p, struct tm3_ray *r)
{
    r->o[0] = (uint32_t)tm3_field(p->w[0], 0, 28);
    r->o[1] = (uint32_t)tm3_field(p->w[0], 28, 28);
    r->o[2] = (uint32_t)tm3_field(p->w[1], 0, 28);
    r->d[0] = tm3_s16(tm3_field(p->w[1], 28, 16));
    r->d[1] = tm3_s16(tm3_field(p->w[1], 44, 16));
    r->d[2] = tm3_s16(tm3_field(p->w[2], 0, 16));
    r->id = (uint32_t)tm3_field(p->w[2], 16, 32);
    return (tm3_field(p->w[0], 56, 8) || tm3_field(p->w[1], 60, 4) || tm3_field(p->w[2], 48, 16))
               ? -1 : 0;
}

/* ---- result record (nearest comparison unit output, §4.2.2) ------------------
 *   word 0: bits  0..30 t (unsigned Q15.16, units of |d|)  31 hit
 *           32..63 triangle id (record index; 0 when no hit)
 *   word 1: bits  0..30 u (Q1.30)  31 reserved  32..62 v (Q1.30)  63 reserved
 * A miss is hit = 0 with every other field 0. */
struct tm3_hit {
    uint32_t hit;     /* 0 or 1 */
    uint32_t tri_id;
    uint32_t t;       /* < 2^31 */
    uint32_t u, v;    /* < 2^31 */
};

struct tm3_hit_rec {
    uint64_t w[TM3_HIT_WORDS];
};
_Static_assert(sizeof(struct tm3_hit_rec) == TM3_HIT_BYTES, "result record is 16 bytes");

static inline void tm3_hit_pack(const struct tm3_hit *h, struct tm3_hit_rec *p)
{
    p->w[0] = (uint64_t)(h->t & 0x7fffffffu) | (uint64_t)(h->hit & 1u) << 31 |
              (uint64_t)h->tri_id << 32;
    p->w[1] = (uint64_t)(h->u & 0x7fffffffu) | (uint64_t)(h->v & 0x7fffffffu) << 32;
}

static inline void tm3_hit_unpack(const struct tm3_hit_rec *p, struct tm3_hit *h)
{
    h->t = (uint32_t)tm3_field(p->w[0], 0, 31);
    h->hit = (uint32_t)tm3_field(p->w[0], 31, 1);
    h->tri_id = (uint32_t)tm3_field(p->w[0], 32, 32);
    h->u = (uint32_t)tm3_field(p->w[1], 0, 31);
    h->v = (uint32_t)tm3_field(p->w[1], 32, 31);
}

#endif /* TM3_SCENE_H */
