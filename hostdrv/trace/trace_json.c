/*
 * trace_json.c - traces as Chrome / Perfetto trace-event JSON (the "JSON Object
 * Format": {"traceEvents": [...]}).  One process per chip (pid 0..3, "chip N")
 * and one for the host link (pid 4).  In a chip, thread 1 + D is "to chip D": a
 * complete event ("X") spanning the message's beats on the wires; thread 11 + S is
 * "from chip S": a one-cycle event at the arrival.  A flow arrow (ph "s" at the
 * sender, "f" with binding point "e" at the receiver, both with the message's
 * flow id) joins the two.  Host frames are one-cycle events on pid 4, thread 1
 * (host -> board) or 2 (board -> host).  Timestamps are microseconds of the board
 * clock (0.02 per cycle at 50 MHz); args carry the cycles exactly.
 */
#include "trace_raw.h"

#include <inttypes.h>
#include <string.h>

/* Microseconds of cycle c as a decimal with nanosecond digits. */
static void put_us(FILE *out, uint64_t c, uint32_t clock)
{
    uint64_t ns = trace_cycle_ns(c, clock);
    fprintf(out, "%" PRIu64 ".%03" PRIu64, ns / 1000, ns % 1000);
}

/* Name of a record's event: kind or command name, else the number. */
static const char *ev_name(const struct tm3_trace_rec *r, char *buf, size_t len)
{
    const char *n = r->link < TM3_TRACE_LINK_H2B ? trace_kind_name(r->kind) : trace_command_name(r->kind);
    if (n) return n;
    snprintf(buf, len, "%s 0x%x", r->link < TM3_TRACE_LINK_H2B ? "kind" : "command", r->kind);
    return buf;
}

int trace_write_json(const struct trace_raw *t, FILE *out, char *err, size_t errlen)
{
    uint32_t clock = t->hdr.clock_hz;
    fprintf(out, "{\"displayTimeUnit\":\"ns\",\"otherData\":{\"source\":\"tm3rt\",\"clock_hz\":%" PRIu32
            ",\"start_cycle\":%" PRIu64 ",\"end_cycle\":%" PRIu64 ",\"records\":%zu},\n\"traceEvents\":[\n",
            clock, t->hdr.start_cycle, t->hdr.end_cycle, t->n);
    /* Metadata: processes and threads. */
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        fprintf(out, "{\"ph\":\"M\",\"name\":\"process_name\",\"pid\":%u,\"tid\":0,\"args\":{\"name\":\"chip %u\"}},\n", c, c);
        fprintf(out, "{\"ph\":\"M\",\"name\":\"process_sort_index\",\"pid\":%u,\"tid\":0,\"args\":{\"sort_index\":%u}},\n", c, c);
        for (unsigned o = 0; o < TM3_NUM_CHIPS; o++) {
            if (o == c) continue;
            fprintf(out, "{\"ph\":\"M\",\"name\":\"thread_name\",\"pid\":%u,\"tid\":%u,\"args\":{\"name\":\"to chip %u\"}},\n",
                    c, 1 + o, o);
            fprintf(out, "{\"ph\":\"M\",\"name\":\"thread_name\",\"pid\":%u,\"tid\":%u,\"args\":{\"name\":\"from chip %u\"}},\n",
                    c, 11 + o, o);
        }
    }
    fprintf(out, "{\"ph\":\"M\",\"name\":\"process_name\",\"pid\":4,\"tid\":0,\"args\":{\"name\":\"host link\"}},\n");
    fprintf(out, "{\"ph\":\"M\",\"name\":\"thread_name\",\"pid\":4,\"tid\":1,\"args\":{\"name\":\"host -> board\"}},\n");
    fprintf(out, "{\"ph\":\"M\",\"name\":\"thread_name\",\"pid\":4,\"tid\":2,\"args\":{\"name\":\"board -> host\"}}");
    char nb[32];
    for (size_t i = 0; i < t->n; i++) {
        const struct tm3_trace_rec *r = &t->ev[i].r;
        const char *name = ev_name(r, nb, sizeof nb);
        if (r->link >= TM3_TRACE_LINK_H2B) {
            fprintf(out, ",\n{\"ph\":\"X\",\"cat\":\"host\",\"name\":\"%s\",\"pid\":4,\"tid\":%u,\"ts\":", name,
                    r->link == TM3_TRACE_LINK_H2B ? 1u : 2u);
            put_us(out, r->cycle, clock);
            fprintf(out, ",\"dur\":");
            put_us(out, 1, clock);
            fprintf(out, ",\"args\":{\"cycle\":%" PRIu64 ",\"seq\":%" PRIu64 ",\"id\":%u,\"type\":%u,\"status\":%u,"
                    "\"bytes\":%u}}", r->cycle, r->seq, r->aux & 0xffffu, (r->aux >> 16) & 0xffu, r->aux >> 24,
                    r->bits / 8);
            continue;
        }
        /* Sender slice, receiver slice, and the flow between them. */
        fprintf(out, ",\n{\"ph\":\"X\",\"cat\":\"link\",\"name\":\"%s\",\"pid\":%u,\"tid\":%u,\"ts\":", name, r->src,
                1 + r->dst);
        put_us(out, r->cycle, clock);
        fprintf(out, ",\"dur\":");
        put_us(out, r->aux, clock);
        fprintf(out, ",\"args\":{\"to\":%u,\"cycle\":%" PRIu64 ",\"arrive\":%" PRIu64 ",\"offered\":%" PRIu64
                ",\"stall\":%" PRIu64 ",\"seq\":%" PRIu64 ",\"bits\":%u,\"beats\":%u}}", r->dst, r->cycle, r->arrive,
                r->offered, r->cycle - r->offered, r->seq, r->bits, r->aux);
        fprintf(out, ",\n{\"ph\":\"s\",\"cat\":\"link\",\"name\":\"%s\",\"id\":%zu,\"pid\":%u,\"tid\":%u,\"ts\":", name,
                i + 1, r->src, 1 + r->dst);
        put_us(out, r->cycle, clock);
        fprintf(out, "}");
        fprintf(out, ",\n{\"ph\":\"X\",\"cat\":\"link\",\"name\":\"%s\",\"pid\":%u,\"tid\":%u,\"ts\":", name, r->dst,
                11 + r->src);
        put_us(out, r->arrive, clock);
        fprintf(out, ",\"dur\":");
        put_us(out, 1, clock);
        fprintf(out, ",\"args\":{\"from\":%u,\"arrive\":%" PRIu64 ",\"seq\":%" PRIu64 "}}", r->src, r->arrive, r->seq);
        fprintf(out, ",\n{\"ph\":\"f\",\"bp\":\"e\",\"cat\":\"link\",\"name\":\"%s\",\"id\":%zu,\"pid\":%u,\"tid\":%u,\"ts\":",
                name, i + 1, r->dst, 11 + r->src);
        put_us(out, r->arrive, clock);
        fprintf(out, "}");
    }
    fprintf(out, "\n]}\n");
    if (ferror(out)) {
        snprintf(err, errlen, "write error");
        return -1;
    }
    return 0;
}
