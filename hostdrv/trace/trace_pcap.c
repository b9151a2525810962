/*
 * trace_pcap.c - traces as pcap files through libpcap, and `tm3 trace summary`'s
 * reading of them.  Link type LINKTYPE_USER0 (147), nanosecond timestamps (cycle
 * n at n / CLOCK_HZ seconds).  Each packet is one record exactly as in the raw
 * sink: the 48-byte little-endian tm3_trace_rec (cycle, arrive, offered, seq,
 * link, kind, src, dst, caplen, bits, aux) and its caplen data bytes;
 * tools/wireshark/tm3.lua dissects it.
 */
#include "trace_raw.h"

#include <errno.h>
#include <inttypes.h>
#include <pcap/pcap.h>
#include <string.h>
#include <unistd.h>

int trace_write_pcap(const struct trace_raw *t, FILE *out, char *err, size_t errlen)
{
    pcap_t *p = pcap_open_dead_with_tstamp_precision(DLT_USER0, TM3_TRACE_REC_BYTES + TM3_TRACE_DATA_MAX,
                                                     PCAP_TSTAMP_PRECISION_NANO);
    if (!p) {
        snprintf(err, errlen, "libpcap: cannot open a dead capture");
        return -1;
    }
    /* libpcap closes the FILE it dumps to; give it its own on a copy of the fd. */
    fflush(out);
    int fd = dup(fileno(out));
    FILE *own = fd >= 0 ? fdopen(fd, "w") : NULL;
    if (!own) {
        if (fd >= 0) close(fd);
        snprintf(err, errlen, "cannot write the pcap file: %s", strerror(errno));
        pcap_close(p);
        return -1;
    }
    pcap_dumper_t *dp = pcap_dump_fopen(p, own);
    if (!dp) {
        snprintf(err, errlen, "libpcap: %s", pcap_geterr(p));
        fclose(own);
        pcap_close(p);
        return -1;
    }
    uint8_t pkt[TM3_TRACE_REC_BYTES + TM3_TRACE_DATA_MAX];
    for (size_t i = 0; i < t->n; i++) {
        const struct trace_event *e = &t->ev[i];
        tm3_trace_rec_encode(pkt, &e->r);
        memcpy(pkt + TM3_TRACE_REC_BYTES, e->data, e->r.caplen);
        uint64_t ns = trace_cycle_ns(e->r.cycle, t->hdr.clock_hz);
        struct pcap_pkthdr h;
        memset(&h, 0, sizeof h);
        h.ts.tv_sec = (time_t)(ns / 1000000000u);
        h.ts.tv_usec = (suseconds_t)(ns % 1000000000u); /* nanoseconds: the dead handle's precision */
        h.caplen = h.len = TM3_TRACE_REC_BYTES + e->r.caplen;
        pcap_dump((u_char *)dp, &h, pkt);
    }
    int rc = pcap_dump_flush(dp);
    pcap_dump_close(dp);
    pcap_close(p);
    if (rc != 0) {
        snprintf(err, errlen, "libpcap: writing failed");
        return -1;
    }
    return 0;
}

int trace_summary_pcap(const char *path, struct trace_summary *s, char *err, size_t errlen)
{
    memset(s, 0, sizeof *s);
    char ebuf[PCAP_ERRBUF_SIZE] = "";
    pcap_t *p = pcap_open_offline_with_tstamp_precision(path, PCAP_TSTAMP_PRECISION_NANO, ebuf);
    if (!p) {
        /* libpcap's message usually names the file already ("PATH: No such file
         * or directory"): name it once. */
        if (strstr(ebuf, path)) snprintf(err, errlen, "%s", ebuf);
        else snprintf(err, errlen, "%s: %s", path, ebuf);
        return -1;
    }
    if (pcap_datalink(p) != DLT_USER0) {
        snprintf(err, errlen, "%s: link type %d is not a tm3 trace (LINKTYPE_USER0, %d)", path, pcap_datalink(p),
                 DLT_USER0);
        pcap_close(p);
        return -1;
    }
    s->first_cycle = UINT64_MAX;
    struct pcap_pkthdr *h;
    const u_char *d;
    int r;
    uint64_t n = 0;
    while ((r = pcap_next_ex(p, &h, &d)) == 1) {
        n++;
        struct tm3_trace_rec rec;
        if (h->caplen < TM3_TRACE_REC_BYTES) goto bad;
        tm3_trace_rec_decode(d, &rec);
        if (h->caplen != TM3_TRACE_REC_BYTES + rec.caplen || !trace_rec_valid(&rec)) goto bad;
        int chip = rec.link < TM3_TRACE_LINK_H2B;
        struct trace_link_summary *l = &s->link[rec.link];
        l->msgs++;
        l->bytes += (rec.bits + 7) / 8;
        if (chip) {
            l->busy += rec.aux;
            if (rec.cycle - rec.offered > l->longest_stall) l->longest_stall = rec.cycle - rec.offered;
        }
        if (rec.cycle < s->first_cycle) s->first_cycle = rec.cycle;
        if (rec.arrive + 1 > s->end_cycle) s->end_cycle = rec.arrive + 1;
        s->records++;
        continue;
    bad:
        snprintf(err, errlen, "%s: packet %" PRIu64 " is not a tm3 trace record", path, n);
        pcap_close(p);
        return -1;
    }
    if (r == PCAP_ERROR) {
        snprintf(err, errlen, "%s: %s", path, pcap_geterr(p));
        pcap_close(p);
        return -1;
    }
    pcap_close(p);
    if (!s->records) s->first_cycle = 0;
    return 0;
}

/* "0->1", "host->board", "board->host". */
static const char *link_label(unsigned link, char *buf, size_t len)
{
    if (link == TM3_TRACE_LINK_H2B) return "host->board";
    if (link == TM3_TRACE_LINK_B2H) return "board->host";
    snprintf(buf, len, "%u->%u", link / TM3_NUM_CHIPS, link % TM3_NUM_CHIPS);
    return buf;
}

void trace_summary_print(const struct trace_summary *s, FILE *out, int json)
{
    uint64_t span = s->end_cycle > s->first_cycle ? s->end_cycle - s->first_cycle : 0;
    char lb[16];
    if (json) {
        fprintf(out, "{\"records\":%" PRIu64 ", \"first_cycle\":%" PRIu64 ", \"end_cycle\":%" PRIu64
                ", \"span_cycles\":%" PRIu64 ", \"links\":[", s->records, s->first_cycle, s->end_cycle, span);
        const char *sep = "";
        for (unsigned i = 0; i < TM3_TRACE_NLINKS; i++) {
            const struct trace_link_summary *l = &s->link[i];
            if (!l->msgs) continue;
            int chip = i < TM3_TRACE_LINK_H2B;
            fprintf(out, "%s{\"link\":\"%s\", \"messages\":%" PRIu64 ", \"bytes\":%" PRIu64, sep,
                    link_label(i, lb, sizeof lb), l->msgs, l->bytes);
            if (chip)
                fprintf(out, ", \"busy_cycles\":%" PRIu64 ", \"utilisation\":%.6f, \"longest_stall\":%" PRIu64,
                        l->busy, span ? (double)l->busy / (double)span : 0.0, l->longest_stall);
            fputc('}', out);
            sep = ", ";
        }
        fprintf(out, "]}\n");
        return;
    }
    fprintf(out, "%" PRIu64 " records, cycles %" PRIu64 " .. %" PRIu64 " (%" PRIu64 " cycles)\n", s->records,
            s->first_cycle, s->end_cycle, span);
    fprintf(out, "%-12s %10s %12s %12s %12s %14s\n", "link", "messages", "bytes", "busy cycles", "utilisation",
            "longest stall");
    for (unsigned i = 0; i < TM3_TRACE_NLINKS; i++) {
        const struct trace_link_summary *l = &s->link[i];
        if (!l->msgs) continue;
        if (i < TM3_TRACE_LINK_H2B)
            fprintf(out, "%-12s %10" PRIu64 " %12" PRIu64 " %12" PRIu64 " %11.2f%% %14" PRIu64 "\n",
                    link_label(i, lb, sizeof lb), l->msgs, l->bytes, l->busy,
                    span ? 100.0 * (double)l->busy / (double)span : 0.0, l->longest_stall);
        else
            fprintf(out, "%-12s %10" PRIu64 " %12" PRIu64 " %12s %12s %14s\n", link_label(i, lb, sizeof lb), l->msgs,
                    l->bytes, "-", "-", "-");
    }
}
