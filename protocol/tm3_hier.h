/*
 * tm3_hier.h - the bounding hierarchy as the host compiles it and the board holds
 * it (paper §2.2, §4.3): at most three levels of bounding objects below a root,
 * each bounding object an axis-aligned box made of six quadrilaterals that the
 * intersection datapath tests like triangles.
 *
 * FPGA 0's SRAM (tm3_scene.h) holds the geometry: the triangle records, ordered so
 * that every leaf's triangles are contiguous, then `quad_count` quad records: six
 * per bounding object, for nodes 1 .. node_count-1 in node order (the root has no
 * box: processing a node means testing its children's boxes).  The box of node j
 * is records tri_count + 6 (j - 1) .. + 5, each quad oriented outward (e1 x e2
 * points out of the box).  A box test answers, per ray, hit (any quad hit) and
 * the entry distance: the smallest t among the hit quads the ray enters through
 * (runs against e1 x e2), 0 when it enters through none (it starts inside).
 *
 * FPGA 1's SRAM holds the structure: a header, then the node table, two words per
 * node, node 0 the root.  The children of a node are consecutive node ids, so one
 * request tests them all: records tri_count + 6 (first_child - 1), 6 * nchildren.
 *
 *   header word 0: magic TM3_HIER_MAGIC (32) | version (16) | levels (16: 0 = the root is a leaf)
 *   header word 1: node count (32) | byte address of the node table (32)
 *   header word 2: triangle count (32) | leaf count (32)
 *   node word 0:   kind (8: 0 inner, 1 leaf) | level (8: 0 root .. 3) | nchildren (8) |
 *                  reserved (8) | first child id (32)
 *   node word 1:   first triangle (32) | triangle count (32)   (leaves; 0 for inner nodes)
 */
#ifndef TM3_HIER_H
#define TM3_HIER_H

#include <stdint.h>

#include "tm3_proto.h"
#include "tm3_scene.h"

#define TM3_HIER_MAGIC 0x48334d54u /* "TM3H" as little-endian bytes */
#define TM3_HIER_VERSION 1u
#define TM3_HIER_LEVELS 3u          /* bounding levels below the root (paper §2.2) */
#define TM3_HIER_MAX_CHILDREN 8u    /* fan-out: a queue entry per child, one sorter slot each */
#define TM3_HIER_BOX_QUADS 6u       /* six quadrilaterals per bounding object */
#define TM3_HIER_HDR_WORDS 3u
#define TM3_HIER_NODE_WORDS 2u
#define TM3_HIER_NODE_BASE (TM3_HIER_HDR_WORDS * 8u)
#define TM3_HIER_MAX_NODES ((TM3_SRAM_BYTES - TM3_HIER_NODE_BASE) / (TM3_HIER_NODE_WORDS * 8u))

enum tm3_hier_kind { TM3_NODE_INNER = 0, TM3_NODE_LEAF = 1 };

struct tm3_hier_hdr {
    uint32_t magic;
    uint16_t version;
    uint16_t levels;
    uint32_t node_count;
    uint32_t node_base;
    uint32_t tri_count;
    uint32_t leaf_count;
};

struct tm3_node {
    uint8_t kind;        /* TM3_NODE_INNER or TM3_NODE_LEAF */
    uint8_t level;       /* 0 (root) .. TM3_HIER_LEVELS */
    uint8_t nchildren;   /* inner: 1 .. TM3_HIER_MAX_CHILDREN; leaf: 0 */
    uint32_t first_child;
    uint32_t first_tri;  /* leaf: its triangles are records first_tri .. first_tri + ntris - 1 */
    uint32_t ntris;
};

static inline void tm3_hier_hdr_pack(const struct tm3_hier_hdr *h, uint64_t w[TM3_HIER_HDR_WORDS])
{
    w[0] = (uint64_t)h->magic | (uint64_t)h->version << 32 | (uint64_t)h->levels << 48;
    w[1] = (uint64_t)h->node_count | (uint64_t)h->node_base << 32;
    w[2] = (uint64_t)h->tri_count | (uint64_t)h->leaf_count << 32;
}

/* Unpack and check it fits the SRAM; 0 or -1. */
static inline int tm3_hier_hdr_unpack(const uint64_t w[TM3_HIER_HDR_WORDS], struct tm3_hier_hdr *h)
{
    h->magic = (uint32_t)w[0];
    h->version = (uint16_t)(w[0] >> 32);
    h->levels = (uint16_t)(w[0] >> 48);
    h->node_count = (uint32_t)w[1];
    h->node_base = (uint32_t)(w[1] >> 32);
    h->tri_count = (uint32_t)w[2];
    h->leaf_count = (uint32_t)(w[2] >> 32);
    if (h->magic != TM3_HIER_MAGIC || h->version != TM3_HIER_VERSION ||
        h->levels > TM3_HIER_LEVELS || h->node_count < 1 || h->node_base % 8)
        return -1;
    if (h->node_base > TM3_SRAM_BYTES ||
        (uint64_t)h->node_count * TM3_HIER_NODE_WORDS * 8 > TM3_SRAM_BYTES - h->node_base)
        return -1;
    return 0;
}

static inline void tm3_node_pack(const struct tm3_node *n, uint64_t w[TM3_HIER_NODE_WORDS])
{
    w[0] = (uint64_t)n->kind | (uint64_t)n->level << 8 | (uint64_t)n->nchildren << 16 |
           (uint64_t)n->first_child << 32;
    w[1] = (uint64_t)n->first_tri | (uint64_t)n->ntris << 32;
}

/* Unpack; 0, or -1 for a record no valid builder writes (checked by the chip). */
static inline int tm3_node_unpack(const uint64_t w[TM3_HIER_NODE_WORDS], struct tm3_node *n)
{
    n->kind = (uint8_t)w[0];
    n->level = (uint8_t)(w[0] >> 8);
    n->nchildren = (uint8_t)(w[0] >> 16);
    n->first_child = (uint32_t)(w[0] >> 32);
    n->first_tri = (uint32_t)w[1];
    n->ntris = (uint32_t)(w[1] >> 32);
    if ((w[0] >> 24) & 0xff) return -1;
    if (n->level > TM3_HIER_LEVELS) return -1;
    if (n->kind == TM3_NODE_INNER)
        return (n->nchildren >= 1 && n->nchildren <= TM3_HIER_MAX_CHILDREN && n->first_child >= 1 && w[1] == 0) ? 0 : -1;
    if (n->kind == TM3_NODE_LEAF) return (n->nchildren == 0 && n->first_child == 0) ? 0 : -1;
    return -1;
}

/* Record index of the first quad of node j's box (j >= 1). */
static inline uint32_t tm3_box_record(uint32_t tri_count, uint32_t node)
{
    return tri_count + TM3_HIER_BOX_QUADS * (node - 1);
}

/* ---- the hierarchy unit's parameters and counters ------------------------------
 * CHIP_PARAMn of a TM3_ROLE_HIERARCHY chip.  The node table is at SRAM address 0. */
#define TM3_HIER_P_TRAVERSAL 0   /* 0: paper rule (a ray ends in the first leaf it hits in), 1: exact */
#define TM3_HIER_P_CONTROLLERS 1 /* controller + list-handler sets sharing the pipeline: 1..6 (0: 2; the prototype has 2) */
#define TM3_HIER_P_ISECT 2       /* chip of the intersection unit */
#define TM3_HIER_P_STATS 3       /* SRAM byte address (8-aligned) of the counter block written at run end */
#define TM3_TRAVERSAL_PAPER 0u
#define TM3_TRAVERSAL_EXACT 1u

/* Counter block of the hierarchy unit, 64-bit words in this order. */
enum tm3_hier_stat {
    TM3_HS_GROUPS,         /* ray groups traced */
    TM3_HS_NODE_TESTS,     /* bounding objects tested (one per child box per request) */
    TM3_HS_LEAF_TESTS,     /* leaves whose triangles were tested */
    TM3_HS_TRI_TESTS,      /* triangle records sent for testing (each against 3 ray slots) */
    TM3_HS_REQUESTS,       /* requests sent to the intersection unit */
    TM3_HS_HANDOVERS,      /* ownership token passed between controllers */
    TM3_HS_FIRST_CYCLE,    /* first request sent */
    TM3_HS_LAST_CYCLE,     /* last answer received */
    TM3_HS_COUNT
};

/* Counter block of the intersection unit (TM3_ISECT_STATS param), 64-bit words. */
enum tm3_isect_stat {
    TM3_IS_REQUESTS,       /* requests served */
    TM3_IS_RECORDS,        /* records read (triangles and quads) */
    TM3_IS_TESTS,          /* ray-record tests issued to the datapath */
    TM3_IS_BUSY_CYCLES,    /* cycles the datapath issued a test */
    TM3_IS_FIRST_CYCLE,    /* first request started */
    TM3_IS_LAST_CYCLE,     /* last result left the divider */
    TM3_IS_IDLE_CYCLES,    /* bubbles: cycles from the first request's start to the memory
                              controller's end of the last in which no test was issued */
    TM3_IS_COUNT
};

/* The depth sorter's order (paper §4.3): insert x into a[0 .. n) kept ascending by
 * (key, node), and count it.  One definition for the hierarchy unit's sorter
 * (emulator/roles/role_hier.c) and the host's software traversal that must visit
 * children in the same order (hostdrv/render/hier_build.c); a and x are structs
 * with uint32_t key and node members. */
#define TM3_HIER_SORTED_INSERT(a, n, x)                                                             \
    do {                                                                                            \
        unsigned i_ = (n);                                                                          \
        while (i_ > 0 &&                                                                            \
               ((a)[i_ - 1].key > (x).key || ((a)[i_ - 1].key == (x).key && (a)[i_ - 1].node > (x).node))) { \
            (a)[i_] = (a)[i_ - 1];                                                                  \
            i_--;                                                                                   \
        }                                                                                           \
        (a)[i_] = (x);                                                                              \
        (n)++;                                                                                      \
    } while (0)

#endif /* TM3_HIER_H */
