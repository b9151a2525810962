/*
 * trace_vcd.c - traces as Value Change Dump files for GTKWave (IEEE 1364 §18).
 * One scope per chip link, link_S_D, with
 *   valid  1 while the message's beats are on the wires: [cycle, cycle + beats)
 *   data   the beat on the wires (link width bits, LSB first from the payload;
 *          x where the trace kept no data, or while nothing is sent)
 *   busy   1 while the link holds a message in flight: [cycle, arrive)
 *   kind   the message kind of the current beat
 * and a scope `host` with h2b / b2h (1 for the cycle of a frame) and h2b_cmd /
 * b2h_cmd.  Time is in nanoseconds of the board clock (20 per cycle at 50 MHz).
 * Changes are made per instant: ends before starts, so back-to-back messages
 * keep valid at 1.
 */
#include "trace_raw.h"

#include <inttypes.h>
#include <stdlib.h>
#include <string.h>

enum vev_type { VEV_END = 0, VEV_BUSY_DOWN = 1, VEV_BUSY_UP = 2, VEV_BEAT = 3 };

struct vev {
    uint64_t t;        /* cycle */
    uint32_t rec;      /* record index */
    uint16_t beat;     /* VEV_BEAT: which beat */
    uint8_t type;
};

struct vsig {               /* the state of one link's (or host direction's) signals */
    int valid, busy;        /* busy: messages in flight */
    uint16_t kind;
    int64_t beat_rec;       /* record whose beat is on the wires, -1: none */
    uint16_t beat;
};

static int vev_cmp(const void *a, const void *b)
{
    const struct vev *x = a, *y = b;
    if (x->t != y->t) return x->t < y->t ? -1 : 1;
    if (x->type != y->type) return x->type < y->type ? -1 : 1;
    if (x->rec != y->rec) return x->rec < y->rec ? -1 : 1;
    return 0;
}

/* VCD identifier for signal number k (printable characters '!'..'~'). */
static void vid(unsigned k, char out[8])
{
    int n = 0;
    do {
        out[n++] = (char)('!' + k % 94);
        k /= 94;
    } while (k && n < 7);
    out[n] = 0;
}

/* Signals per chip link: valid, data, busy, kind; host: h2b, h2b_cmd, b2h, b2h_cmd. */
#define SIG_PER_LINK 4u
#define SIG_HOST (TM3_NUM_CHIPS * TM3_NUM_CHIPS * SIG_PER_LINK)

/* Print beat `beat` of record e on a link `width` bits wide as a VCD vector value. */
static void put_beat(FILE *out, const struct trace_event *e, unsigned beat, unsigned width, const char *id)
{
    fputc('b', out);
    for (unsigned k = width; k-- > 0;) {
        uint64_t bit = (uint64_t)beat * width + k;
        char c;
        if (bit >= e->r.bits) c = '0';
        else if (bit / 8 >= e->r.caplen) c = 'x';
        else c = (e->data[bit / 8] >> (bit % 8)) & 1 ? '1' : '0';
        fputc(c, out);
    }
    fprintf(out, " %s\n", id);
}

static void put_u16(FILE *out, unsigned v, const char *id)
{
    fputc('b', out);
    for (int k = 15; k >= 0; k--) fputc(v >> k & 1 ? '1' : '0', out);
    fprintf(out, " %s\n", id);
}

int trace_write_vcd(const struct trace_raw *t, FILE *out, char *err, size_t errlen)
{
    uint32_t clock = t->hdr.clock_hz;
    int ns = 1000000000u % clock == 0;
    /* Events: chip messages (beats, end, busy up and down), host frames (pulse). */
    size_t nev = 0;
    for (size_t i = 0; i < t->n; i++) nev += t->ev[i].r.link < TM3_TRACE_LINK_H2B ? t->ev[i].r.aux + 3u : 2u;
    struct vev *ev = malloc((nev ? nev : 1) * sizeof *ev);
    if (!ev) {
        snprintf(err, errlen, "out of memory for %zu VCD events", nev);
        return -1;
    }
    size_t k = 0;
    for (size_t i = 0; i < t->n; i++) {
        const struct tm3_trace_rec *r = &t->ev[i].r;
        if (r->link < TM3_TRACE_LINK_H2B) {
            for (uint32_t b = 0; b < r->aux; b++) ev[k++] = (struct vev){r->cycle + b, (uint32_t)i, (uint16_t)b, VEV_BEAT};
            ev[k++] = (struct vev){r->cycle + r->aux, (uint32_t)i, 0, VEV_END};
            ev[k++] = (struct vev){r->cycle, (uint32_t)i, 0, VEV_BUSY_UP};
            ev[k++] = (struct vev){r->arrive, (uint32_t)i, 0, VEV_BUSY_DOWN};
        } else {
            ev[k++] = (struct vev){r->cycle, (uint32_t)i, 0, VEV_BEAT};
            ev[k++] = (struct vev){r->cycle + 1, (uint32_t)i, 0, VEV_END};
        }
    }
    qsort(ev, nev, sizeof *ev, vev_cmp);

    fprintf(out, "$comment tm3rt inter-chip and host-link trace (docs/tracing.md) $end\n");
    fprintf(out, "$version tm3rt trace format %u $end\n", t->hdr.format);
    fprintf(out, "$timescale 1 %s $end\n", ns ? "ns" : "ps");
    fprintf(out, "$scope module tm3 $end\n");
    char id[8];
    for (unsigned l = 0; l < TM3_NUM_CHIPS * TM3_NUM_CHIPS; l++) {
        if (l / TM3_NUM_CHIPS == l % TM3_NUM_CHIPS) continue;
        unsigned w = t->hdr.width[l] ? t->hdr.width[l] : 1;
        fprintf(out, "$scope module link_%u_%u $end\n", l / TM3_NUM_CHIPS, l % TM3_NUM_CHIPS);
        vid(l * SIG_PER_LINK, id), fprintf(out, "$var wire 1 %s valid $end\n", id);
        vid(l * SIG_PER_LINK + 1, id), fprintf(out, "$var wire %u %s data $end\n", w, id);
        vid(l * SIG_PER_LINK + 2, id), fprintf(out, "$var wire 1 %s busy $end\n", id);
        vid(l * SIG_PER_LINK + 3, id), fprintf(out, "$var wire 16 %s kind $end\n", id);
        fprintf(out, "$upscope $end\n");
    }
    fprintf(out, "$scope module host $end\n");
    static const char *const hn[] = {"h2b", "h2b_cmd", "b2h", "b2h_cmd"};
    for (unsigned s = 0; s < 4; s++) {
        vid(SIG_HOST + s, id);
        fprintf(out, "$var wire %u %s %s $end\n", s % 2 ? 16u : 1u, id, hn[s]);
    }
    fprintf(out, "$upscope $end\n$upscope $end\n$enddefinitions $end\n");

    struct vsig sig[TM3_TRACE_NLINKS], dumped[TM3_TRACE_NLINKS];
    for (unsigned l = 0; l < TM3_TRACE_NLINKS; l++) sig[l] = (struct vsig){0, 0, 0, -1, 0};
    /* Initial values. */
    fprintf(out, "#0\n$dumpvars\n");
    for (unsigned l = 0; l < TM3_NUM_CHIPS * TM3_NUM_CHIPS; l++) {
        if (l / TM3_NUM_CHIPS == l % TM3_NUM_CHIPS) continue;
        vid(l * SIG_PER_LINK, id), fprintf(out, "0%s\n", id);
        vid(l * SIG_PER_LINK + 1, id), fprintf(out, "bx %s\n", id);
        vid(l * SIG_PER_LINK + 2, id), fprintf(out, "0%s\n", id);
        vid(l * SIG_PER_LINK + 3, id), put_u16(out, 0, id);
    }
    for (unsigned s = 0; s < 4; s++) {
        vid(SIG_HOST + s, id);
        if (s % 2) put_u16(out, 0, id);
        else fprintf(out, "0%s\n", id);
    }
    fprintf(out, "$end\n");
    memcpy(dumped, sig, sizeof sig);
    uint64_t last_t = 0;
    for (size_t i = 0; i < nev;) {
        uint64_t now = ev[i].t;
        for (; i < nev && ev[i].t == now; i++) {
            const struct trace_event *e = &t->ev[ev[i].rec];
            struct vsig *s = &sig[e->r.link];
            switch (ev[i].type) {
            case VEV_END:
                if (s->beat_rec == (int64_t)ev[i].rec) s->valid = 0, s->beat_rec = -1;
                break;
            case VEV_BUSY_DOWN: if (s->busy) s->busy--; break;
            case VEV_BUSY_UP: s->busy++; break;
            case VEV_BEAT:
                s->valid = 1;
                s->kind = e->r.kind;
                s->beat_rec = ev[i].rec;
                s->beat = ev[i].beat;
                break;
            }
        }
        /* Dump what changed at this instant. */
        int stamped = 0;
        for (unsigned l = 0; l < TM3_TRACE_NLINKS; l++) {
            struct vsig *s = &sig[l], *d = &dumped[l];
            int beat_changed = s->beat_rec != d->beat_rec || s->beat != d->beat;
            if (s->valid == d->valid && (s->busy > 0) == (d->busy > 0) && s->kind == d->kind && !beat_changed) continue;
            if (!stamped) {
                uint64_t ts = ns ? trace_cycle_ns(now, clock) : (uint64_t)((unsigned __int128)now * 1000000000000ull / clock);
                if (ts < last_t) ts = last_t;
                fprintf(out, "#%" PRIu64 "\n", ts);
                last_t = ts;
                stamped = 1;
            }
            if (l < TM3_TRACE_LINK_H2B) {
                unsigned w = t->hdr.width[l] ? t->hdr.width[l] : 1;
                if (s->valid != d->valid) vid(l * SIG_PER_LINK, id), fprintf(out, "%d%s\n", s->valid, id);
                if (beat_changed) {
                    vid(l * SIG_PER_LINK + 1, id);
                    if (s->beat_rec < 0) fprintf(out, "bx %s\n", id);
                    else put_beat(out, &t->ev[s->beat_rec], s->beat, w, id);
                }
                if ((s->busy > 0) != (d->busy > 0)) vid(l * SIG_PER_LINK + 2, id), fprintf(out, "%d%s\n", s->busy > 0, id);
                if (s->kind != d->kind) vid(l * SIG_PER_LINK + 3, id), put_u16(out, s->kind, id);
            } else {
                unsigned base = SIG_HOST + 2 * (l - TM3_TRACE_LINK_H2B);
                if (s->valid != d->valid) vid(base, id), fprintf(out, "%d%s\n", s->valid, id);
                if (s->kind != d->kind) vid(base + 1, id), put_u16(out, s->kind, id);
            }
            *d = *s;
        }
    }
    free(ev);
    if (ferror(out)) {
        snprintf(err, errlen, "write error");
        return -1;
    }
    return 0;
}
