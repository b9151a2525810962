/*
 * chipmsg.h - the messages the ray-tracing roles exchange over inter-chip links,
 * packed as 64-bit words (the wire time of a message follows from its bits and
 * the link width).  docs/architecture.md "Render traffic" lists who sends what.
 *
 *   ISECT_REQ  (requester -> isect unit), 11 words = 704 bits:
 *     word 0: tag (32) | nrays (32, 1..3)    word 1: first record (32) | count (32)
 *     words 2..10: three ray records (tm3_ray_rec), unused ones zero
 *   ISECT_RES  (isect unit -> requester), 7 words = 448 bits:
 *     word 0: tag (32) | nrays (32)          words 1..6: three hit records (tm3_hit_rec)
 *   BOX_REQ    (hierarchy unit -> isect unit): the layout of ISECT_REQ; the records
 *     first .. first+count-1 are the 6 quads of each of count/6 bounding objects
 *   BOX_RES    (isect unit -> hierarchy unit), 1 + ceil(3*children/2) words:
 *     word 0: tag (32) | nrays (8) | children (8) | reserved (16)
 *     then per child c, per ray r, entry 3c+r as 32 bits, two per word (low first):
 *     bit 31 hit, bits 0..30 entry distance t (Q15.16, units of |d|): the smallest t
 *     of the hit quads the ray enters through; 0 when it enters through none (it
 *     starts inside the box; protocol/tm3_hier.h)
 *   SHADE      (jig -> shader, our extension), 7 words = 448 bits, one per result group:
 *     word 0: x (16) | y (16) | nrays (8, 1..3) | reserved (24, 0)
 *             image coordinates of the group's first ray; the others follow it in
 *             the tile's row-major order (wrapping to the tile's next row)
 *     words 1..6: three hit records (tm3_hit_rec), unused ones zero
 *     Same length as ISECT_RES, so on equal links the shader's input is never
 *     denser than the jig's.
 */
#ifndef TM3_CHIPMSG_H
#define TM3_CHIPMSG_H

#include <stdint.h>
#include <string.h>

#include "tm3_render.h"
#include "tm3_scene.h"

enum chipmsg_kind {
    CHIPMSG_ISECT_REQ = 0x10,
    CHIPMSG_ISECT_RES = 0x11,
    CHIPMSG_BOX_REQ = 0x12,
    CHIPMSG_BOX_RES = 0x13,
    CHIPMSG_SHADE = 0x20, /* jig -> shader: one result group (our extension) */
};

#define CHIPMSG_GROUP 3u /* rays per group: paper §4.2, three rays per triangle read */
#define CHIPMSG_ISECT_REQ_WORDS (2u + CHIPMSG_GROUP * TM3_RAY_WORDS)
#define CHIPMSG_ISECT_RES_WORDS (1u + CHIPMSG_GROUP * TM3_HIT_WORDS)
#define CHIPMSG_SHADE_WORDS (1u + CHIPMSG_GROUP * TM3_HIT_WORDS)

struct chipmsg_isect_req {
    uint32_t tag, nrays, first, count;
    struct tm3_ray ray[CHIPMSG_GROUP];
};

struct chipmsg_isect_res {
    uint32_t tag, nrays;
    struct tm3_hit hit[CHIPMSG_GROUP];
};

/* A tile's corner and size from its two parameter words (TILE_XY, TILE_WH: x or
 * width in bits 0..15, y or height in bits 16..31), as the jig and the shader take
 * them. NULL if the tile is 1..16384 pixels each way and ends inside the 16384-pixel
 * image plane (TM3_IMAGE_MAX_DIM), else why not. */
static inline const char *chipmsg_tile_decode_checked(uint32_t xy, uint32_t wh, uint32_t *x0, uint32_t *y0,
                                                      uint32_t *w, uint32_t *h)
{
    *x0 = xy & 0xffff;
    *y0 = xy >> 16;
    *w = wh & 0xffff;
    *h = wh >> 16;
    if (*w == 0 || *h == 0 || *w > TM3_IMAGE_MAX_DIM || *h > TM3_IMAGE_MAX_DIM)
        return "TILE_WH must be 1..16384 each";
    if (*x0 + *w > TM3_IMAGE_MAX_DIM || *y0 + *h > TM3_IMAGE_MAX_DIM)
        return "the tile (TILE_XY + TILE_WH) reaches past pixel 16383";
    return NULL;
}

/* Two 32-bit fields in one word, low first (tag | nrays << 32, first | count << 32). */
static inline uint64_t chipmsg_pair(uint32_t lo, uint32_t hi) { return (uint64_t)lo | (uint64_t)hi << 32; }

/* Store a group message of `words` words; returns its length in bits. */
static inline uint32_t chipmsg_group_store(uint8_t *out, const uint64_t *w, uint32_t words)
{
    tm3_words_store(out, w, words);
    return words * 64u;
}

/* Load a group message of `words` words into w and check its first word, the tag
 * and a ray count of 1..CHIPMSG_GROUP; 0, or -1 if it is malformed. */
static inline int chipmsg_group_load(const uint8_t *in, uint32_t bits, uint64_t *w, uint32_t words, uint32_t *tag,
                                     uint32_t *nrays)
{
    if (bits != words * 64u) return -1;
    tm3_words_load(in, w, words);
    *tag = (uint32_t)w[0];
    *nrays = (uint32_t)(w[0] >> 32);
    return *nrays < 1 || *nrays > CHIPMSG_GROUP ? -1 : 0;
}

/* Pack into words (payload bytes = words * 8); returns the bit count, 0 if a ray is bad. */
static inline uint32_t chipmsg_isect_req_pack(const struct chipmsg_isect_req *q, uint8_t *out)
{
    uint64_t w[CHIPMSG_ISECT_REQ_WORDS] = {0};
    w[0] = chipmsg_pair(q->tag, q->nrays);
    w[1] = chipmsg_pair(q->first, q->count);
    for (uint32_t i = 0; i < q->nrays && i < CHIPMSG_GROUP; i++) {
        struct tm3_ray_rec r;
        if (tm3_ray_pack(&q->ray[i], &r) != 0) return 0;
        memcpy(&w[2 + i * TM3_RAY_WORDS], r.w, sizeof r.w);
    }
    return chipmsg_group_store(out, w, CHIPMSG_ISECT_REQ_WORDS);
}

/* Unpack; returns 0, or -1 if the message is malformed. */
static inline int chipmsg_isect_req_unpack(const uint8_t *in, uint32_t bits, struct chipmsg_isect_req *q)
{
    uint64_t w[CHIPMSG_ISECT_REQ_WORDS];
    if (chipmsg_group_load(in, bits, w, CHIPMSG_ISECT_REQ_WORDS, &q->tag, &q->nrays) != 0) return -1;
    q->first = (uint32_t)w[1];
    q->count = (uint32_t)(w[1] >> 32);
    for (uint32_t i = 0; i < CHIPMSG_GROUP; i++) {
        struct tm3_ray_rec r;
        memcpy(r.w, &w[2 + i * TM3_RAY_WORDS], sizeof r.w);
        if (i < q->nrays && tm3_ray_unpack(&r, &q->ray[i]) != 0) return -1;
    }
    return 0;
}

static inline uint32_t chipmsg_isect_res_pack(const struct chipmsg_isect_res *s, uint8_t *out)
{
    uint64_t w[CHIPMSG_ISECT_RES_WORDS] = {0};
    w[0] = chipmsg_pair(s->tag, s->nrays);
    for (uint32_t i = 0; i < s->nrays && i < CHIPMSG_GROUP; i++) {
        struct tm3_hit_rec r;
        tm3_hit_pack(&s->hit[i], &r);
        memcpy(&w[1 + i * TM3_HIT_WORDS], r.w, sizeof r.w);
    }
    return chipmsg_group_store(out, w, CHIPMSG_ISECT_RES_WORDS);
}

static inline int chipmsg_isect_res_unpack(const uint8_t *in, uint32_t bits, struct chipmsg_isect_res *s)
{
    uint64_t w[CHIPMSG_ISECT_RES_WORDS];
    if (chipmsg_group_load(in, bits, w, CHIPMSG_ISECT_RES_WORDS, &s->tag, &s->nrays) != 0) return -1;
    for (uint32_t i = 0; i < CHIPMSG_GROUP; i++) {
        struct tm3_hit_rec r;
        memcpy(r.w, &w[1 + i * TM3_HIT_WORDS], sizeof r.w);
        tm3_hit_unpack(&r, &s->hit[i]);
    }
    return 0;
}

#define CHIPMSG_BOX_MAX 8u /* bounding objects per request: the hierarchy's fan-out */
#define CHIPMSG_BOX_RES_MAX_WORDS (1u + (CHIPMSG_BOX_MAX * CHIPMSG_GROUP + 1) / 2)

struct chipmsg_box_res {
    uint32_t tag, nrays, children;
    uint8_t hit[CHIPMSG_BOX_MAX][CHIPMSG_GROUP];
    uint32_t t[CHIPMSG_BOX_MAX][CHIPMSG_GROUP]; /* entry distance, < 2^31 */
};

static inline uint32_t chipmsg_box_res_words(uint32_t children)
{
    return 1u + (children * CHIPMSG_GROUP + 1) / 2;
}

static inline uint32_t chipmsg_box_res_pack(const struct chipmsg_box_res *s, uint8_t *out)
{
    uint64_t w[CHIPMSG_BOX_RES_MAX_WORDS] = {0};
    if (s->children < 1 || s->children > CHIPMSG_BOX_MAX) return 0;
    w[0] = (uint64_t)s->tag | (uint64_t)(s->nrays & 0xff) << 32 | (uint64_t)(s->children & 0xff) << 40;
    for (uint32_t c = 0; c < s->children; c++)
        for (uint32_t r = 0; r < CHIPMSG_GROUP; r++) {
            uint32_t e = (s->t[c][r] & 0x7fffffffu) | (uint32_t)(s->hit[c][r] ? 1u : 0u) << 31;
            uint32_t k = c * CHIPMSG_GROUP + r;
            w[1 + k / 2] |= (uint64_t)e << (32 * (k % 2));
        }
    uint32_t n = chipmsg_box_res_words(s->children);
    tm3_words_store(out, w, n);
    return n * 64u;
}

static inline int chipmsg_box_res_unpack(const uint8_t *in, uint32_t bits, struct chipmsg_box_res *s)
{
    if (bits < 64 || bits % 64 || bits / 64 > CHIPMSG_BOX_RES_MAX_WORDS) return -1;
    uint64_t w[CHIPMSG_BOX_RES_MAX_WORDS] = {0};
    tm3_words_load(in, w, bits / 64);
    s->tag = (uint32_t)w[0];
    s->nrays = (uint32_t)(w[0] >> 32) & 0xff;
    s->children = (uint32_t)(w[0] >> 40) & 0xff;
    if (s->nrays < 1 || s->nrays > CHIPMSG_GROUP || s->children < 1 || s->children > CHIPMSG_BOX_MAX ||
        bits / 64 != chipmsg_box_res_words(s->children) || (w[0] >> 48))
        return -1;
    for (uint32_t c = 0; c < s->children; c++)
        for (uint32_t r = 0; r < CHIPMSG_GROUP; r++) {
            uint32_t k = c * CHIPMSG_GROUP + r;
            uint32_t e = (uint32_t)(w[1 + k / 2] >> (32 * (k % 2)));
            s->hit[c][r] = (uint8_t)(e >> 31);
            s->t[c][r] = e & 0x7fffffffu;
        }
    return 0;
}

struct chipmsg_shade {
    uint32_t x, y, nrays;
    struct tm3_hit hit[CHIPMSG_GROUP];
};

static inline uint32_t chipmsg_shade_pack(const struct chipmsg_shade *s, uint8_t *out)
{
    uint64_t w[CHIPMSG_SHADE_WORDS] = {0};
    w[0] = (uint64_t)(s->x & 0xffffu) | (uint64_t)(s->y & 0xffffu) << 16 | (uint64_t)(s->nrays & 0xffu) << 32;
    for (uint32_t i = 0; i < s->nrays && i < CHIPMSG_GROUP; i++) {
        struct tm3_hit_rec r;
        tm3_hit_pack(&s->hit[i], &r);
        memcpy(&w[1 + i * TM3_HIT_WORDS], r.w, sizeof r.w);
    }
    tm3_words_store(out, w, CHIPMSG_SHADE_WORDS);
    return CHIPMSG_SHADE_WORDS * 64u;
}

/* Unpack; returns 0, or -1 if the message is malformed. */
static inline int chipmsg_shade_unpack(const uint8_t *in, uint32_t bits, struct chipmsg_shade *s)
{
    if (bits != CHIPMSG_SHADE_WORDS * 64u) return -1;
    uint64_t w[CHIPMSG_SHADE_WORDS];
    tm3_words_load(in, w, CHIPMSG_SHADE_WORDS);
    s->x = (uint32_t)(w[0] & 0xffffu);
    s->y = (uint32_t)((w[0] >> 16) & 0xffffu);
    s->nrays = (uint32_t)((w[0] >> 32) & 0xffu);
    if (s->nrays < 1 || s->nrays > CHIPMSG_GROUP || (w[0] >> 40)) return -1;
    for (uint32_t i = 0; i < CHIPMSG_GROUP; i++) {
        struct tm3_hit_rec r;
        memcpy(r.w, &w[1 + i * TM3_HIT_WORDS], sizeof r.w);
        tm3_hit_unpack(&r, &s->hit[i]);
    }
    return 0;
}

#endif
