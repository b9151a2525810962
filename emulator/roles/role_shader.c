/*
 * role_shader.c - FPGA 3, the shading unit and framebuffer: our extension (the
 * paper uses three FPGAs and leaves shading to the host).  The test jig forwards
 * every result group to it (a SHADE message: the group's first pixel and its
 * three hit records); for each pixel it reads the hit triangle's record from the
 * shading table in its SRAM, computes two-sided Lambert with one directional
 * light plus ambient in integer arithmetic (tm3_shade_pixel, protocol/model/tm3_render.h),
 * or takes the background colour for a miss, and writes RGB8 into the tile's
 * framebuffer in its SRAM.  A triangle id the table has no record for, a bad
 * table, a pixel outside the tile or a tile left incomplete stops the run.
 *
 * Timing (transaction-timed, like the jig; docs/render.md "Shader timing"): one
 * single-ported 64-bit SRAM serves the record reads and the pixel writes.  A pixel
 * costs one read cycle plus one write cycle per SRAM word its 3 bytes touch (byte
 * enables; with an 8-aligned framebuffer pixels k = 2 and 5 mod 8 straddle two
 * words), so the port is busy 1 + w cycles and the next pixel issues that much
 * later; the pixel's last write ends SHADER_LATENCY - 2 + w cycles after its issue
 * (read, four arithmetic stages, write).  A group's first pixel issues when the
 * group has arrived and the previous pixel has left the port.  A group costs 6 or 7
 * cycles and a SHADE message is 7 beats on a 64-bit link, so at the default width
 * the shader keeps up with its input; groups that must wait sit in an input FIFO
 * of SHADER_FIFO_GROUPS, and overflowing it (possible only on much wider links)
 * stops the run with an error.  The role jumps from arrival to arrival and
 * proposes the last pixel's write as its event.  Untimed runs: each group is shaded
 * at its arrival, with no port timing.
 */
#include <stdio.h>
#include <string.h>

#include "chip.h"
#include "roles.h"
#include "chipmsg.h"
#include "tm3_render.h"

#define SHADER_LATENCY 6u      /* issue to first write: read, 2 x multiply-add, ambient, colour, write */
#define SHADER_FIFO_GROUPS 16u /* groups that may wait for the pipeline (as the isect unit's queue) */

struct shader_state {
    uint32_t table_addr, fb_addr, status_addr;
    uint32_t x0, y0, tw, th;
    int32_t light[3];
    uint32_t ambient, background;
    uint32_t count;          /* records in the table (from its header) */
    uint64_t pipe_free;      /* first cycle the SRAM port may issue the next pixel */
    uint64_t done_at;        /* last write cycle of the last issued pixel */
    int pending;             /* done_at not yet reached */
    uint64_t fifo_start[SHADER_FIFO_GROUPS]; /* issue cycle of the last FIFO groups, ring */
    uint64_t groups;         /* groups accepted this run */
    uint64_t pixels, hits, first_arrival, last_write;
    uint64_t index_sum;      /* sum of the tile indexes shaded: each pixel once gives n(n-1)/2 */
};

static int shader_fail(struct chip_ctx *c, const char *why)
{
    return chip_refuse(c, "shader", "%s", why);
}

/* Do [a, a + alen) and [b, b + blen) overlap? */
static int overlap(uint64_t a, uint64_t alen, uint64_t b, uint64_t blen) { return a < b + blen && b < a + alen; }

/* SRAM words the 3 bytes of tile pixel k touch in an 8-aligned framebuffer: 1 or 2. */
static uint32_t pixel_words(uint64_t k)
{
    uint64_t b = k * TM3_SHADE_PIXEL_BYTES;
    return (uint32_t)((b + TM3_SHADE_PIXEL_BYTES - 1) / 8 - b / 8 + 1);
}

static int shader_program(struct chip_ctx *c, void *state, const uint32_t p[TM3_NUM_PARAMS])
{
    struct shader_state *s = state; /* each parameter is checked as it is taken */
    s->table_addr = p[TM3_SHADER_TABLE];
    s->fb_addr = p[TM3_SHADER_FB];
    if ((s->table_addr | s->fb_addr) & 7) return shader_fail(c, "TABLE and FB must be 8-byte aligned");
    if (!sram_range_ok(&c->sram, s->table_addr, 8)) return shader_fail(c, "TABLE lies past the end of SRAM");
    const char *bad_tile =
        chipmsg_tile_decode_checked(p[TM3_SHADER_TILE_XY], p[TM3_SHADER_TILE_WH], &s->x0, &s->y0, &s->tw, &s->th);
    if (bad_tile) return shader_fail(c, bad_tile);
    uint64_t fb_bytes = (uint64_t)s->tw * s->th * TM3_SHADE_PIXEL_BYTES;
    if (!sram_range_ok(&c->sram, s->fb_addr, fb_bytes)) {
        return chip_refuse(c, "shader",
                           "a %ux%u tile needs %llu framebuffer bytes at 0x%x, past the end of the 2 MiB SRAM", s->tw,
                           s->th, (unsigned long long)fb_bytes, s->fb_addr);
    }
    if (tm3_shade_light_unpack(p[TM3_SHADER_LIGHT], s->light) != 0)
        return shader_fail(c, "LIGHT must hold three signed 10-bit components -511..511 (bits 30..31 zero)");
    if (s->light[0] == 0 && s->light[1] == 0 && s->light[2] == 0) return shader_fail(c, "LIGHT is the zero vector");
    s->ambient = p[TM3_SHADER_AMBIENT];
    if (s->ambient > TM3_SHADE_AMBIENT_MAX) return shader_fail(c, "AMBIENT must be 0..256");
    s->background = p[TM3_SHADER_BACKGROUND];
    if (s->background > 0xffffffu) return shader_fail(c, "BACKGROUND must be 0xRRGGBB");
    s->status_addr = p[TM3_SHADER_STATUS];
    if (s->status_addr) {
        if ((s->status_addr & 7) || !sram_range_ok(&c->sram, s->status_addr, TM3_SHADE_STATUS_WORDS * 8))
            return shader_fail(c, "STATUS must be 8-byte aligned and inside SRAM");
        if (overlap(s->status_addr, TM3_SHADE_STATUS_WORDS * 8, s->fb_addr, fb_bytes))
            return shader_fail(c, "STATUS overlaps the framebuffer");
    }
    return 0;
}

/* The table header must be valid when a run starts (the host loads it by DMA). */
static int shader_begin(struct chip_ctx *c, void *state, uint64_t start)
{
    struct shader_state *s = state;
    uint64_t h = tm3_get_le64(c->sram.base + s->table_addr);
    if ((uint32_t)h != TM3_SHADE_MAGIC) return shader_fail(c, "no shading table (magic TM3C) at TABLE");
    s->count = (uint32_t)(h >> 32);
    uint64_t tbytes = 8 * ((uint64_t)s->count + 1);
    if (s->count == 0 || !sram_range_ok(&c->sram, s->table_addr, tbytes))
        return shader_fail(c, "the shading table's record count is 0 or runs past the end of SRAM");
    uint64_t fb_bytes = (uint64_t)s->tw * s->th * TM3_SHADE_PIXEL_BYTES;
    if (overlap(s->table_addr, tbytes, s->fb_addr, fb_bytes)) return shader_fail(c, "the framebuffer overlaps the table");
    if (s->status_addr && overlap(s->table_addr, tbytes, s->status_addr, TM3_SHADE_STATUS_WORDS * 8))
        return shader_fail(c, "STATUS overlaps the table");
    s->pipe_free = start;
    s->pending = 0;
    s->groups = 0;
    s->pixels = s->hits = s->index_sum = 0;
    s->first_arrival = s->last_write = TM3_NEVER;
    return 0;
}

/* Shade one pixel of the tile (index k, row-major) into the framebuffer. */
static int shader_pixel(struct chip_ctx *c, struct shader_state *s, uint64_t k, const struct tm3_hit *h)
{
    uint8_t rgb[3];
    if (h->hit) {
        if (h->tri_id >= s->count) {
            return chip_refuse(c, "shader", "triangle %u has no record (the table holds %u)", h->tri_id, s->count);
        }
        struct tm3_shade_rec r;
        if (tm3_shade_rec_unpack(tm3_get_le64(c->sram.base + s->table_addr + 8 + 8 * (uint64_t)h->tri_id), &r)) {
            return chip_refuse(c, "shader", "record %u has reserved bits set", h->tri_id);
        }
        tm3_shade_pixel(&r, s->light, s->ambient, s->background, rgb);
        s->hits++;
    } else {
        tm3_shade_pixel(NULL, s->light, s->ambient, s->background, rgb);
    }
    memcpy(c->sram.base + s->fb_addr + k * TM3_SHADE_PIXEL_BYTES, rgb, 3);
    s->pixels++;
    s->index_sum += k;
    return 0;
}

/* Take one SHADE message: check it, shade its pixels, time them through the port. */
static int shader_receive(struct chip_ctx *c, struct shader_state *s, const struct link_msg *m)
{
    struct chipmsg_shade g;
    if (m->kind != CHIPMSG_SHADE || chipmsg_shade_unpack(m->payload, m->bits, &g) != 0) {
        return chip_refuse(c, "shader", "unexpected or malformed message from chip %u", m->src);
    }
    if (g.x < s->x0 || g.x >= s->x0 + s->tw || g.y < s->y0 || g.y >= s->y0 + s->th) {
        return chip_refuse(c, "shader", "pixel (%u,%u) lies outside the tile", g.x, g.y);
    }
    uint64_t k0 = (uint64_t)(g.y - s->y0) * s->tw + (g.x - s->x0);
    if (k0 + g.nrays > (uint64_t)s->tw * s->th) return shader_fail(c, "a group runs past the end of the tile");
    uint64_t issue = m->arrive_cycle > s->pipe_free || chip_untimed(c) ? m->arrive_cycle : s->pipe_free;
    /* The FIFO holds groups that have arrived but not issued; the group accepted
     * SHADER_FIFO_GROUPS ago still waiting means this one finds it full. */
    uint64_t *slot = &s->fifo_start[s->groups % SHADER_FIFO_GROUPS];
    if (!chip_untimed(c) && issue > m->arrive_cycle && s->groups >= SHADER_FIFO_GROUPS && *slot > m->arrive_cycle) {
        return chip_refuse(c, "shader", "input FIFO overflow at cycle %llu (%u groups waiting)",
                           (unsigned long long)m->arrive_cycle, SHADER_FIFO_GROUPS);
    }
    *slot = issue;
    s->groups++;
    for (uint32_t i = 0; i < g.nrays; i++) {
        int rc = shader_pixel(c, s, k0 + i, &g.hit[i]);
        if (rc) return rc;
        uint32_t w = pixel_words(k0 + i);
        s->done_at = issue + SHADER_LATENCY - 2 + w;
        issue += 1 + w;
    }
    s->pipe_free = issue;
    s->pending = 1;
    if (s->first_arrival == TM3_NEVER) s->first_arrival = m->arrive_cycle;
    chip_active(c, m->arrive_cycle);
    return 0;
}

static int shader_window(struct chip_ctx *c, void *state, uint64_t start, uint64_t end)
{
    (void)start;
    struct shader_state *s = state;
    struct link_msg m;
    for (;;) {
        /* The last pixel's write retires before a later arrival is taken. */
        uint64_t ta = chip_peek(c, end);
        if (s->pending && s->done_at < end && s->done_at < ta) {
            chip_active(c, s->done_at);
            s->last_write = s->done_at;
            s->pending = 0;
            continue;
        }
        if (!chip_recv(c, end, &m)) break;
        int rc = shader_receive(c, s, &m);
        if (rc) return rc;
    }
    return 0;
}

static uint64_t shader_next(struct chip_ctx *c, void *state)
{
    (void)c;
    const struct shader_state *s = state;
    return s->pending ? s->done_at : TM3_NEVER;
}

/* Every pixel of the tile must have been shaded exactly once; write the status words. */
static int shader_end(struct chip_ctx *c, void *state)
{
    struct shader_state *s = state;
    if (s->status_addr) {
        uint64_t w[TM3_SHADE_STATUS_WORDS] = {s->pixels, s->hits, s->first_arrival, s->last_write};
        tm3_words_store(c->sram.base + s->status_addr, w, TM3_SHADE_STATUS_WORDS);
    }
    uint64_t want = (uint64_t)s->tw * s->th;
    if (s->pixels != want) {
        return chip_refuse(c, "shader", "%llu of %llu tile pixels shaded (does the jig forward to this chip?)",
                           (unsigned long long)s->pixels, (unsigned long long)want);
    }
    if (s->index_sum != want * (want - 1) / 2)
        return shader_fail(c, "some tile pixels were shaded twice and others never");
    return 0;
}

/* The shader sends nothing. */
static uint64_t shader_next_send(struct chip_ctx *c, void *state, unsigned dst)
{
    (void)c, (void)state, (void)dst;
    return TM3_NEVER;
}

static uint32_t shader_reaction(struct chip_ctx *c, void *state, unsigned src, unsigned dst)
{
    (void)c, (void)state, (void)src, (void)dst;
    return LINK_NO_PATH;
}

const struct chip_role_ops role_shader_ops = {CHIP_ROLE_OPS_FIELDS(shader, TM3_ROLE_SHADER, struct shader_state)};
