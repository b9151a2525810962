/*
 * trace_emu.c - the chip tap and the board's trace collector (see trace_emu.h and
 * docs/tracing.md).  The collector keeps three things: `pend`, records not yet
 * known to be final (a run is in progress and they are at or past the chips'
 * agreed window); the output buffer of a full trace, written to the sink with
 * pwrite at the collector's own offset; and in ring mode the kept records, a
 * circular array sorted by cycle from which the oldest fall out.
 */
#include "trace_emu.h"

#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define OUT_BUF_BYTES (64u * 1024u)   /* sink writes in pieces of about this size */
#define KEEP_MAX_RECORDS (1u << 18)   /* ring mode: records kept at most (then the oldest go) */
#define RING_WAIT_NS 20000L           /* a chip with a full ring looks again after this */

/* ---- chip side -------------------------------------------------------------------- */

link_tap_fn trace_chip_tap_for(const struct fabric *f)
{
    return f->trace.enabled ? trace_chip_tap : NULL;
}

/* Does the chip filter keep a message of this kind? */
static int kind_kept(const struct fabric_trace *t, uint16_t kind)
{
    if (!t->nkinds) return 1;
    for (uint32_t i = 0; i < t->nkinds && i < TM3_TRACE_MAX_KINDS; i++)
        if (t->kinds[i] == kind) return 1;
    return 0;
}

void trace_chip_tap(void *ctx, const struct link *l, const struct link_msg *m, uint64_t offered)
{
    struct fabric *f = ctx;
    struct fabric_trace *t = &f->trace;
    unsigned id = TM3_TRACE_LINK_ID(l->src, l->dst);
    if (l->src >= TM3_NUM_CHIPS || l->dst >= TM3_NUM_CHIPS) return;
    if (!(t->link_mask >> id & 1) || !(t->chip_mask & (1u << l->src | 1u << l->dst))) return;
    if (m->send_cycle < t->from || m->send_cycle >= t->to || !kind_kept(t, m->kind)) return;
    struct trace_ring *r = &t->ring[l->src];
    uint64_t head = atomic_load_explicit(&r->head, memory_order_relaxed);
    while (head - atomic_load_explicit(&r->tail, memory_order_acquire) >= TRACE_RING_SLOTS) {
        /* Full: the board drains it within a millisecond.  Wall time only. */
        if (atomic_load(&f->sync.abort)) {
            atomic_fetch_add(&r->dropped, 1);
            return;
        }
        struct timespec ts = {0, RING_WAIT_NS};
        nanosleep(&ts, NULL);
    }
    struct trace_slot *s = &r->slot[head % TRACE_RING_SLOTS];
    uint32_t bytes = (m->bits + 7) / 8, snap = t->snap;
    if (bytes > snap) bytes = snap;
    s->rec = (struct tm3_trace_rec){
        .cycle = m->send_cycle, .arrive = m->arrive_cycle, .offered = offered, .seq = l->msgs - 1,
        .link = (uint16_t)id, .kind = m->kind, .src = (uint8_t)l->src, .dst = (uint8_t)l->dst,
        .caplen = (uint16_t)bytes, .bits = m->bits,
        .aux = (uint32_t)(m->arrive_cycle - l->latency - m->send_cycle + 1),
    };
    memcpy(s->data, m->payload, bytes);
    atomic_store_explicit(&r->head, head + 1, memory_order_release);
}

/* ---- request checks ------------------------------------------------------------------ */

uint32_t trace_req_check(const struct tm3_trace_req *q)
{
    if (q->op == TM3_TRACE_OP_STOP || q->op == TM3_TRACE_OP_STATUS) {
        struct tm3_trace_req zero = {.op = q->op};
        return memcmp(q, &zero, sizeof zero) ? TM3_E_INVAL : TM3_OK;
    }
    if (q->op != TM3_TRACE_OP_START || q->reserved) return TM3_E_INVAL;
    if (q->link_mask & ~(TM3_TRACE_CHIP_LINKS | TM3_TRACE_HOST_BIT)) return TM3_E_INVAL;
    if (q->chip_mask & ~((1u << TM3_NUM_CHIPS) - 1)) return TM3_E_INVAL;
    if (q->snap_bytes > TM3_TRACE_DATA_MAX) return TM3_E_INVAL;
    if (q->cycle_to && q->cycle_to <= q->cycle_from) return TM3_E_INVAL;
    if (q->ring_cycles > TM3_TRACE_RING_MAX) return TM3_E_INVAL;
    if (q->nkinds > TM3_TRACE_MAX_KINDS) return TM3_E_INVAL;
    for (uint32_t i = q->nkinds; i < TM3_TRACE_MAX_KINDS; i++)
        if (q->kinds[i]) return TM3_E_INVAL;
    return TM3_OK;
}

uint32_t trace_sink_check(int fd)
{
    struct stat st;
    int fl = fcntl(fd, F_GETFL);
    if (fd < 0 || fl < 0 || fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) return TM3_E_TRACE;
    if ((fl & O_ACCMODE) != O_WRONLY && (fl & O_ACCMODE) != O_RDWR) return TM3_E_TRACE;
    return TM3_OK;
}

/* ---- the collector ---------------------------------------------------------------------- */

struct trace_board {
    int fd;                       /* the board's copy of the sink */
    struct tm3_trace_req q;       /* the filter as asked */
    struct tm3_trace_file_hdr hdr;
    int running;                  /* a run is in progress: records wait in pend */
    int werr;                     /* errno of a failed sink write, 0 if none */
    uint64_t records, dropped;    /* written (or kept) / lost by the collector */
    uint64_t chip_dropped0[TM3_NUM_CHIPS]; /* rings' drop counters at START */
    uint64_t host_seq;            /* host-link frames seen (both directions) */
    uint64_t last_cycle;          /* cycle of the last record made final */
    uint64_t bytes;               /* sink bytes written */
    struct trace_slot *pend;      /* not yet final */
    size_t npend, cap_pend;
    uint8_t *out;                 /* full mode: encoded records not yet written */
    size_t nout;
    struct trace_slot *keep;      /* ring mode: circular, oldest at keep_head */
    size_t keep_head, nkeep, cap_keep;
};

/* pwrite all of buf at the collector's offset; remembers the first error. */
static void sink_write(struct trace_board *t, const uint8_t *buf, size_t len, uint64_t at)
{
    while (len && !t->werr) {
        ssize_t n = pwrite(t->fd, buf, len, (off_t)at);
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) {
            t->werr = n < 0 ? errno : EIO;
            return;
        }
        buf += n;
        len -= (size_t)n;
        at += (uint64_t)n;
    }
}

static void out_flush(struct trace_board *t)
{
    if (!t->nout) return;
    sink_write(t, t->out, t->nout, t->bytes);
    if (!t->werr) t->bytes += t->nout;
    t->nout = 0;
}

/* Append one record (encoded) to the output buffer. */
static void out_record(struct trace_board *t, const struct trace_slot *s)
{
    if (t->werr) {
        t->dropped++;
        return;
    }
    uint32_t size = tm3_trace_rec_size(s->rec.caplen);
    if (t->nout + size > OUT_BUF_BYTES) out_flush(t);
    uint8_t *p = t->out + t->nout;
    tm3_trace_rec_encode(p, &s->rec);
    memcpy(p + TM3_TRACE_REC_BYTES, s->data, s->rec.caplen);
    memset(p + TM3_TRACE_REC_BYTES + s->rec.caplen, 0, size - TM3_TRACE_REC_BYTES - s->rec.caplen);
    t->nout += size;
    t->records++;
}

/* Ring mode: drop kept records older than the last ring_cycles before `end`. */
static void keep_trim(struct trace_board *t, uint64_t end)
{
    while (t->nkeep) {
        const struct trace_slot *s = &t->keep[t->keep_head];
        if (end - s->rec.cycle <= t->q.ring_cycles || s->rec.cycle > end) break;
        t->keep_head = (t->keep_head + 1) % t->cap_keep;
        t->nkeep--;
    }
}

/* Ring mode: keep one record (the newest so far). */
static void keep_record(struct trace_board *t, const struct trace_slot *s)
{
    keep_trim(t, s->rec.cycle);
    if (t->nkeep == t->cap_keep) {
        size_t ncap = t->cap_keep ? 2 * t->cap_keep : 1024;
        struct trace_slot *n = ncap <= KEEP_MAX_RECORDS ? malloc(ncap * sizeof *n) : NULL;
        if (n) {
            for (size_t i = 0; i < t->nkeep; i++) n[i] = t->keep[(t->keep_head + i) % t->cap_keep];
            free(t->keep);
            t->keep = n;
            t->keep_head = 0;
            t->cap_keep = ncap;
        } else {
            /* At the limit (or out of memory): the oldest record goes. */
            t->keep_head = (t->keep_head + 1) % t->cap_keep;
            t->nkeep--;
            t->dropped++;
        }
    }
    t->keep[(t->keep_head + t->nkeep) % t->cap_keep] = *s;
    t->nkeep++;
}

/* A record is final: out it goes, in order. */
static void emit(struct trace_board *t, const struct trace_slot *s)
{
    t->last_cycle = s->rec.cycle;
    if (t->q.ring_cycles) keep_record(t, s);
    else out_record(t, s);
}

/* Queue a record that may not be final yet. */
static void pend_add(struct trace_board *t, const struct trace_slot *s)
{
    if (t->npend == t->cap_pend) {
        size_t ncap = t->cap_pend ? 2 * t->cap_pend : 1024;
        struct trace_slot *n = realloc(t->pend, ncap * sizeof *n);
        if (!n) {
            t->dropped++;
            return;
        }
        t->pend = n;
        t->cap_pend = ncap;
    }
    t->pend[t->npend++] = *s;
}

/* Order of records in a trace: (cycle, link, seq), both host-link directions
 * counting as link 16 (their seq is one frame number, so a reply follows its request). */
static int slot_cmp(const void *a, const void *b)
{
    const struct tm3_trace_rec *x = &((const struct trace_slot *)a)->rec, *y = &((const struct trace_slot *)b)->rec;
    unsigned xl = x->link < TM3_TRACE_LINK_H2B ? x->link : TM3_TRACE_LINK_H2B;
    unsigned yl = y->link < TM3_TRACE_LINK_H2B ? y->link : TM3_TRACE_LINK_H2B;
    if (x->cycle != y->cycle) return x->cycle < y->cycle ? -1 : 1;
    if (xl != yl) return xl < yl ? -1 : 1;
    if (x->seq != y->seq) return x->seq < y->seq ? -1 : 1;
    return 0;
}

/* Emit, sorted, every pending record with cycle < before. */
static void pend_emit(struct trace_board *t, uint64_t before)
{
    if (!t->npend) return;
    qsort(t->pend, t->npend, sizeof *t->pend, slot_cmp);
    size_t k = 0;
    while (k < t->npend && t->pend[k].rec.cycle < before) emit(t, &t->pend[k++]);
    memmove(t->pend, t->pend + k, (t->npend - k) * sizeof *t->pend);
    t->npend -= k;
}

/* Move everything the chips have pushed into pend. */
static void rings_take(struct trace_board *t, struct fabric *f)
{
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        struct trace_ring *r = &f->trace.ring[c];
        uint64_t tail = atomic_load_explicit(&r->tail, memory_order_relaxed);
        uint64_t head = atomic_load_explicit(&r->head, memory_order_acquire);
        for (; tail != head; tail++) pend_add(t, &r->slot[tail % TRACE_RING_SLOTS]);
        atomic_store_explicit(&r->tail, tail, memory_order_release);
    }
}

/* Drops: the collector's own plus the chips' since START. */
static uint64_t all_dropped(const struct trace_board *t, const struct fabric *f)
{
    uint64_t d = t->dropped;
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++)
        d += atomic_load((_Atomic uint64_t *)&f->trace.ring[c].dropped) - t->chip_dropped0[c];
    return d;
}

/* The sink header as it stands. */
static void header_write(struct trace_board *t)
{
    uint8_t h[sizeof t->hdr];
    tm3_trace_file_hdr_encode(h, &t->hdr);
    sink_write(t, h, sizeof h, 0);
}

uint32_t trace_board_start(struct trace_board **out, struct fabric *f, const struct tm3_trace_req *q, int fd,
                           uint64_t cycle, uint32_t clock_hz)
{
    struct trace_board *t = calloc(1, sizeof *t);
    uint8_t *obuf = malloc(OUT_BUF_BYTES);
    if (!t || !obuf) {
        free(t);
        free(obuf);
        return TM3_E_INTERNAL;
    }
    t->out = obuf;
    t->fd = fcntl(fd, F_DUPFD_CLOEXEC, 3);
    if (t->fd < 0 || ftruncate(t->fd, 0) != 0) {
        if (t->fd >= 0) close(t->fd);
        free(obuf);
        free(t);
        return TM3_E_TRACE;
    }
    t->q = *q;
    memcpy(t->hdr.magic, TM3_TRACE_MAGIC, 8);
    t->hdr.format = TM3_TRACE_FORMAT;
    t->hdr.hdr_bytes = sizeof t->hdr;
    t->hdr.clock_hz = clock_hz;
    t->hdr.flags = q->ring_cycles ? TM3_TRACE_F_RING : 0;
    t->hdr.start_cycle = cycle;
    t->hdr.ring_cycles = q->ring_cycles;
    for (unsigned i = 0; i < TM3_NUM_CHIPS * TM3_NUM_CHIPS; i++) {
        const struct link *l = &f->link[i];
        if (l->src == l->dst) continue;
        t->hdr.latency[i] = (uint16_t)l->latency;
        t->hdr.width[i] = (uint16_t)l->width_bits;
    }
    header_write(t);
    if (t->werr) {
        close(t->fd);
        free(obuf);
        free(t);
        return TM3_E_TRACE;
    }
    t->bytes = sizeof t->hdr;
    t->last_cycle = cycle;
    /* Arm the chips (none runs now): the filter with "0 = all" spelled out. */
    struct fabric_trace *ft = &f->trace;
    ft->link_mask = (q->link_mask ? q->link_mask : TM3_TRACE_CHIP_LINKS) & TM3_TRACE_CHIP_LINKS;
    ft->chip_mask = q->chip_mask ? q->chip_mask : (1u << TM3_NUM_CHIPS) - 1;
    ft->snap = q->snap_bytes ? q->snap_bytes : TM3_TRACE_DATA_MAX;
    ft->from = q->cycle_from;
    ft->to = q->cycle_to ? q->cycle_to : TM3_NEVER;
    ft->nkinds = q->nkinds;
    memcpy(ft->kinds, q->kinds, sizeof ft->kinds);
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        struct trace_ring *r = &ft->ring[c];
        atomic_store(&r->tail, atomic_load(&r->head)); /* nothing stale */
        t->chip_dropped0[c] = atomic_load(&r->dropped);
    }
    ft->enabled = 1;
    *out = t;
    return TM3_OK;
}

void trace_board_host(struct trace_board *t, uint64_t cycle, unsigned link, const struct tm3_msg_hdr *h,
                      const void *payload, size_t len)
{
    if (!t || (link != TM3_TRACE_LINK_H2B && link != TM3_TRACE_LINK_B2H)) return;
    uint64_t seq = t->host_seq++;
    if (t->q.link_mask && !(t->q.link_mask & TM3_TRACE_HOST_BIT)) return;
    /* During a run, never behind what is already final (docs/tracing.md). */
    if (cycle < t->last_cycle) cycle = t->last_cycle;
    if (cycle < t->q.cycle_from || (t->q.cycle_to && cycle >= t->q.cycle_to)) return;
    struct trace_slot s;
    uint8_t frame[TM3_MSG_HDR_BYTES];
    struct tm3_msg_hdr hh = *h;
    hh.size = (uint32_t)(TM3_MSG_HDR_BYTES + len);
    tm3_hdr_encode(frame, &hh);
    uint32_t snap = t->q.snap_bytes ? t->q.snap_bytes : TM3_TRACE_DATA_MAX;
    size_t total = TM3_MSG_HDR_BYTES + len, cap = total < snap ? total : snap;
    size_t from_hdr = cap < TM3_MSG_HDR_BYTES ? cap : TM3_MSG_HDR_BYTES;
    memcpy(s.data, frame, from_hdr);
    if (cap > from_hdr) memcpy(s.data + from_hdr, payload, cap - from_hdr);
    s.rec = (struct tm3_trace_rec){
        .cycle = cycle, .arrive = cycle, .offered = cycle, .seq = seq, .link = (uint16_t)link,
        .kind = h->command,
        .src = (uint8_t)(link == TM3_TRACE_LINK_H2B ? TM3_TRACE_NODE_HOST : TM3_TRACE_NODE_BOARD),
        .dst = (uint8_t)(link == TM3_TRACE_LINK_H2B ? TM3_TRACE_NODE_BOARD : TM3_TRACE_NODE_HOST),
        .caplen = (uint16_t)cap, .bits = (uint32_t)(total * 8),
        .aux = (uint32_t)h->id | (uint32_t)(h->flags & TM3_MSGF_TYPE_MASK) << 16 | (h->status & 0xffu) << 24,
    };
    if (t->running) pend_add(t, &s);
    else emit(t, &s);
}

void trace_board_run_begin(struct trace_board *t)
{
    if (t) t->running = 1;
}

void trace_board_drain(struct trace_board *t, struct fabric *f)
{
    if (!t || !t->running) return;
    /* The agreed window first: every record below it has been pushed already. */
    uint64_t w = atomic_load_explicit(&f->sync.window, memory_order_acquire);
    rings_take(t, f);
    pend_emit(t, w);
}

void trace_board_run_end(struct trace_board *t, struct fabric *f)
{
    if (!t) return;
    rings_take(t, f);
    pend_emit(t, TM3_NEVER);
    t->running = 0;
    out_flush(t);
}

void trace_board_status(const struct trace_board *t, const struct fabric *f, uint64_t cycle,
                        struct tm3_trace_status *st)
{
    memset(st, 0, sizeof *st);
    st->end_cycle = cycle;
    if (!t) return;
    st->state = 1;
    st->flags = t->hdr.flags;
    st->records = t->q.ring_cycles ? t->nkeep : t->records;
    st->dropped = all_dropped(t, f);
    if (st->dropped) st->flags |= TM3_TRACE_F_DROPS;
    st->bytes = t->bytes + t->nout;
    st->start_cycle = t->hdr.start_cycle;
}

uint32_t trace_board_stop(struct trace_board *t, struct fabric *f, uint64_t cycle, struct tm3_trace_status *st)
{
    f->trace.enabled = 0;
    rings_take(t, f);
    pend_emit(t, TM3_NEVER);
    if (t->q.ring_cycles) {
        keep_trim(t, cycle);
        for (size_t i = 0; i < t->nkeep; i++) out_record(t, &t->keep[(t->keep_head + i) % t->cap_keep]);
    }
    out_flush(t);
    t->hdr.flags |= TM3_TRACE_F_COMPLETE;
    t->hdr.end_cycle = cycle;
    t->hdr.records = t->records;
    t->hdr.dropped = all_dropped(t, f);
    if (t->hdr.dropped) t->hdr.flags |= TM3_TRACE_F_DROPS;
    header_write(t);
    if (st) {
        trace_board_status(t, f, cycle, st);
        st->state = 0;
        st->flags = t->hdr.flags;
        st->records = t->records;
        st->bytes = t->bytes;
    }
    int werr = t->werr;
    close(t->fd);
    free(t->pend);
    free(t->keep);
    free(t->out);
    free(t);
    return werr ? TM3_E_TRACE : TM3_OK;
}
