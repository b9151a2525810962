/*
 * role_linktest.c - the spine's test role (docs/protocol.md §4): stream words from
 * this chip's SRAM over one link to a neighbour, which stores them, transformed,
 * in its own SRAM.  It exercises SRAM, links, wire timing and the window clock,
 * and its run length has a closed form (docs/architecture.md) that tests check.
 * Transaction-timed: it jumps from message to message.
 */
#include <stdio.h>
#include <string.h>

#include "chip.h"
#include "roles.h"

#define LINKTEST_KIND_DATA 1u

struct linktest {
    uint32_t dest, src, dst, words, burst, expect;
    uint32_t sent, received;
    uint64_t next_send; /* cycle of the next message, TM3_NEVER when all sent */
};

static int linktest_program(struct chip_ctx *c, void *state, const uint32_t p[TM3_NUM_PARAMS])
{
    struct linktest *s = state;
    s->dest = p[TM3_LINKTEST_DEST];
    s->src = p[TM3_LINKTEST_SRC];
    s->dst = p[TM3_LINKTEST_DST];
    s->words = p[TM3_LINKTEST_WORDS];
    s->burst = p[TM3_LINKTEST_BURST];
    s->expect = p[TM3_LINKTEST_EXPECT];
    const char *why = NULL;
    if (s->dest >= TM3_NUM_CHIPS || s->dest == c->index) why = "DEST must be another chip";
    else if ((s->src | s->dst) & 7) why = "SRC and DST must be 8-byte aligned";
    else if (s->words > 65536 || s->expect > 65536) why = "WORDS and EXPECT must be at most 65536";
    else if (s->burst < 1 || s->burst > 16) why = "BURST must be 1..16";
    else if (!sram_range_ok(&c->sram, s->src, (uint64_t)s->words * 8)) why = "SRC + 8*WORDS is past the end of SRAM";
    else if (!sram_range_ok(&c->sram, s->dst, (uint64_t)s->expect * 8)) why = "DST + 8*EXPECT is past the end of SRAM";
    if (why) return chip_refuse(c, "linktest", "%s", why);
    return 0;
}

static int linktest_begin(struct chip_ctx *c, void *state, uint64_t start)
{
    (void)c;
    struct linktest *s = state;
    s->sent = s->received = 0;
    s->next_send = s->words ? start : TM3_NEVER;
    return 0;
}

static int linktest_window(struct chip_ctx *c, void *state, uint64_t start, uint64_t end)
{
    (void)start;
    struct linktest *s = state;
    struct link_msg m;
    while (chip_recv(c, end, &m)) {
        uint32_t n = m.bits / 64;
        if (m.kind != LINKTEST_KIND_DATA || n == 0 || n > s->expect - s->received) {
            return chip_refuse(c, "linktest", "%u unexpected words from chip %u", n, m.src);
        }
        uint64_t mask = (uint64_t)(m.src + 1) * 0x0101010101010101ull;
        for (uint32_t i = 0; i < n; i++) {
            uint64_t w;
            memcpy(&w, m.payload + 8 * i, 8);
            w ^= mask;
            memcpy(c->sram.base + s->dst + 8 * (uint64_t)s->received, &w, 8);
            s->received++;
        }
        chip_active(c, m.arrive_cycle);
    }
    while (s->next_send < end) {
        uint32_t n = s->words - s->sent < s->burst ? s->words - s->sent : s->burst;
        uint64_t arrive;
        int rc = chip_send(c, s->dest, s->next_send, LINKTEST_KIND_DATA,
                           c->sram.base + s->src + 8 * (uint64_t)s->sent, n * 64, &arrive);
        if (rc) return rc;
        s->sent += n;
        chip_active(c, chip_link_free(c, s->dest) - 1);
        s->next_send = s->sent < s->words ? chip_link_free(c, s->dest) : TM3_NEVER;
    }
    return 0;
}

static uint64_t linktest_next(struct chip_ctx *c, void *state)
{
    (void)c;
    return ((struct linktest *)state)->next_send;
}

/* Words go out on their own schedule; what arrives is only stored. */
static uint64_t linktest_next_send(struct chip_ctx *c, void *state, unsigned dst)
{
    (void)c;
    const struct linktest *s = state;
    return dst == s->dest ? s->next_send : TM3_NEVER;
}

static uint32_t linktest_reaction(struct chip_ctx *c, void *state, unsigned src, unsigned dst)
{
    (void)c, (void)state, (void)src, (void)dst;
    return LINK_NO_PATH;
}

static int linktest_end(struct chip_ctx *c, void *state)
{
    struct linktest *s = state;
    if (s->received != s->expect) {
        return chip_refuse(c, "linktest", "received %u of %u words", s->received, s->expect);
    }
    return 0;
}

const struct chip_role_ops role_linktest_ops = {
    CHIP_ROLE_OPS_FIELDS(linktest, TM3_ROLE_LINKTEST, struct linktest)};
