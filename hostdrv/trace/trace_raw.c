/*
 * trace_raw.c - reading the raw sink the board wrote into memory, and the names
 * and times of its records (trace_raw.h).
 */
#include "trace_raw.h"

#include <errno.h>
#include <inttypes.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- names and time ----------------------------------------------------------------- */

const char *trace_kind_name(uint16_t kind)
{
    switch (kind) {
    case 0x01: return "LINKTEST_DATA";
    case 0x10: return "ISECT_REQ";
    case 0x11: return "ISECT_RES";
    case 0x12: return "BOX_REQ";
    case 0x13: return "BOX_RES";
    case 0x20: return "SHADE";
    default: return NULL;
    }
}

const char *trace_command_name(uint16_t command)
{
    static const char *const names[] = {NULL, "VERSION", "REG_READ", "REG_WRITE", "WINDOW_MAP",
                                        "WINDOW_UNMAP", "IRQ", "CHIP_INFO", "TRACE"};
    return command < sizeof names / sizeof names[0] ? names[command] : NULL;
}

uint64_t trace_cycle_ns(uint64_t cycle, uint32_t clock_hz)
{
    if (!clock_hz) clock_hz = TM3_CLOCK_HZ;
    return (uint64_t)((unsigned __int128)cycle * 1000000000u / clock_hz);
}

/* ---- reading a raw sink ---------------------------------------------------------------- */

int trace_rec_valid(const struct tm3_trace_rec *r)
{
    if (r->link >= TM3_TRACE_NLINKS || r->caplen > TM3_TRACE_DATA_MAX || r->caplen > ((uint64_t)r->bits + 7) / 8)
        return 0;
    if (r->link == TM3_TRACE_LINK_H2B || r->link == TM3_TRACE_LINK_B2H) {
        int h2b = r->link == TM3_TRACE_LINK_H2B;
        return r->src == (h2b ? TM3_TRACE_NODE_HOST : TM3_TRACE_NODE_BOARD) &&
               r->dst == (h2b ? TM3_TRACE_NODE_BOARD : TM3_TRACE_NODE_HOST) && r->arrive == r->cycle &&
               r->offered == r->cycle;
    }
    /* a chip message: at most TM3_TRACE_DATA_MAX payload bytes, so at most that many
     * bits' beats on the wires (one beat for an empty one), all of them before it arrives */
    uint32_t max_beats = r->bits ? r->bits : 1;
    return r->src < TM3_NUM_CHIPS && r->dst < TM3_NUM_CHIPS && r->src != r->dst &&
           r->link == TM3_TRACE_LINK_ID(r->src, r->dst) && r->offered <= r->cycle && r->arrive >= r->cycle &&
           r->bits <= 8 * TM3_TRACE_DATA_MAX && r->aux >= 1 && r->aux <= max_beats &&
           r->aux - 1 <= r->arrive - r->cycle;
}

int trace_raw_load(struct trace_raw *t, int fd, char *err, size_t errlen)
{
    memset(t, 0, sizeof *t);
    struct stat st;
    if (fstat(fd, &st) != 0) {
        snprintf(err, errlen, "trace sink: %s", strerror(errno));
        return -1;
    }
    if (!S_ISREG(st.st_mode) || (uint64_t)st.st_size < sizeof(struct tm3_trace_file_hdr) ||
        (uint64_t)st.st_size > SIZE_MAX / 2) {
        snprintf(err, errlen, "trace sink: %lld bytes, not a tm3 trace (too short for its header)",
                 (long long)st.st_size);
        return -1;
    }
    size_t len = (size_t)st.st_size;
    uint8_t *p = mmap(NULL, len, PROT_READ, MAP_PRIVATE, fd, 0);
    if (p == MAP_FAILED) {
        snprintf(err, errlen, "trace sink: mmap: %s", strerror(errno));
        return -1;
    }
    t->map = p;
    t->map_len = len;
    tm3_trace_file_hdr_decode(p, &t->hdr);
    const struct tm3_trace_file_hdr *h = &t->hdr;
    if (memcmp(h->magic, TM3_TRACE_MAGIC, 8) || h->format != TM3_TRACE_FORMAT ||
        h->hdr_bytes != sizeof(struct tm3_trace_file_hdr) || h->clock_hz == 0) {
        snprintf(err, errlen, "trace sink: not a tm3 trace of format %u (bad magic, format or header)",
                 TM3_TRACE_FORMAT);
        trace_raw_free(t);
        return -1;
    }
    /* Count, then index, checking each record against the file and the spec. */
    for (int pass = 0; pass < 2; pass++) {
        size_t off = h->hdr_bytes, n = 0;
        while (off < len) {
            if (len - off < TM3_TRACE_REC_BYTES) goto bad_at;
            struct tm3_trace_rec r;
            tm3_trace_rec_decode(p + off, &r);
            uint32_t size = tm3_trace_rec_size(r.caplen);
            if (!trace_rec_valid(&r) || size > len - off) goto bad_at;
            if (pass) t->ev[n] = (struct trace_event){r, p + off + TM3_TRACE_REC_BYTES};
            n++;
            off += size;
            continue;
        bad_at:
            snprintf(err, errlen, "trace sink: record %zu at byte %zu is malformed", n, off);
            trace_raw_free(t);
            return -1;
        }
        if (!pass) {
            t->ev = calloc(n ? n : 1, sizeof *t->ev);
            if (!t->ev) {
                snprintf(err, errlen, "trace sink: out of memory for %zu records", n);
                trace_raw_free(t);
                return -1;
            }
        }
        t->n = n;
    }
    if ((h->flags & TM3_TRACE_F_COMPLETE) && h->records != t->n) {
        snprintf(err, errlen, "trace sink: header says %" PRIu64 " records, the file holds %zu", h->records, t->n);
        trace_raw_free(t);
        return -1;
    }
    return 0;
}

void trace_raw_free(struct trace_raw *t)
{
    if (t->map) munmap(t->map, t->map_len);
    free(t->ev);
    memset(t, 0, sizeof *t);
}

