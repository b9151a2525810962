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
 */
#ifndef TM3_CHIPMSG_H
#define TM3_CHIPMSG_H

#include <stdint.h>
#include <string.h>

#include "tm3_scene.h"

enum chipmsg_kind {
    CHIPMSG_ISECT_REQ = 0x10,
    CHIPMSG_ISECT_RES = 0x11,
};

#define CHIPMSG_GROUP 3u /* rays per group: paper §4.2, three rays per triangle read */
#define CHIPMSG_ISECT_REQ_WORDS (2u + CHIPMSG_GROUP * TM3_RAY_WORDS)
#define CHIPMSG_ISECT_RES_WORDS (1u + CHIPMSG_GROUP * TM3_HIT_WORDS)

struct chipmsg_isect_req {
    uint32_t tag, nrays, first, count;
    struct tm3_ray ray[CHIPMSG_GROUP];
};

struct chipmsg_isect_res {
    uint32_t tag, nrays;
    struct tm3_hit hit[CHIPMSG_GROUP];
};

/* Pack into words (payload bytes = words * 8); returns the bit count, 0 if a ray is bad. */
static inline uint32_t chipmsg_isect_req_pack(const struct chipmsg_isect_req *q, uint8_t *out)
{
    uint64_t w[CHIPMSG_ISECT_REQ_WORDS] = {0};
    w[0] = (uint64_t)q->tag | (uint64_t)q->nrays << 32;
    w[1] = (uint64_t)q->first | (uint64_t)q->count << 32;
    for (uint32_t i = 0; i < q->nrays && i < CHIPMSG_GROUP; i++) {
        struct tm3_ray_rec r;
        if (tm3_ray_pack(&q->ray[i], &r) != 0) return 0;
        memcpy(&w[2 + i * TM3_RAY_WORDS], r.w, sizeof r.w);
    }
    tm3_words_store(out, w, CHIPMSG_ISECT_REQ_WORDS);
    return CHIPMSG_ISECT_REQ_WORDS * 64u;
}

/* Unpack; returns 0, or -1 if the message is malformed. */
static inline int chipmsg_isect_req_unpack(const uint8_t *in, uint32_t bits, struct chipmsg_isect_req *q)
{
    if (bits != CHIPMSG_ISECT_REQ_WORDS * 64u) return -1;
    uint64_t w[CHIPMSG_ISECT_REQ_WORDS];
    tm3_words_load(in, w, CHIPMSG_ISECT_REQ_WORDS);
    q->tag = (uint32_t)w[0];
    q->nrays = (uint32_t)(w[0] >> 32);
    q->first = (uint32_t)w[1];
    q->count = (uint32_t)(w[1] >> 32);
    if (q->nrays < 1 || q->nrays > CHIPMSG_GROUP) return -1;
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
    w[0] = (uint64_t)s->tag | (uint64_t)s->nrays << 32;
    for (uint32_t i = 0; i < s->nrays && i < CHIPMSG_GROUP; i++) {
        struct tm3_hit_rec r;
        tm3_hit_pack(&s->hit[i], &r);
        memcpy(&w[1 + i * TM3_HIT_WORDS], r.w, sizeof r.w);
    }
    tm3_words_store(out, w, CHIPMSG_ISECT_RES_WORDS);
    return CHIPMSG_ISECT_RES_WORDS * 64u;
}

static inline int chipmsg_isect_res_unpack(const uint8_t *in, uint32_t bits, struct chipmsg_isect_res *s)
{
    if (bits != CHIPMSG_ISECT_RES_WORDS * 64u) return -1;
    uint64_t w[CHIPMSG_ISECT_RES_WORDS];
    tm3_words_load(in, w, CHIPMSG_ISECT_RES_WORDS);
    s->tag = (uint32_t)w[0];
    s->nrays = (uint32_t)(w[0] >> 32);
    if (s->nrays < 1 || s->nrays > CHIPMSG_GROUP) return -1;
    for (uint32_t i = 0; i < CHIPMSG_GROUP; i++) {
        struct tm3_hit_rec r;
        memcpy(r.w, &w[1 + i * TM3_HIT_WORDS], sizeof r.w);
        tm3_hit_unpack(&r, &s->hit[i]);
    }
    return 0;
}

#endif
