/*
 * fuzz_trace.c - libFuzzer target: the trace loaders on damaged files.  The first
 * input byte picks the file the rest is:
 *   even  a raw sink (the board's .tm3trace, hostdrv/trace/trace_raw.c
 *         trace_raw_load), loaded from a memfd as `--trace` does when a trace stops;
 *         a loaded trace is written as pcap, VCD and JSON (trace_write_*), and the
 *         pcap it wrote must read back through `tm3 trace summary`'s reader with
 *         one record per event and the links' counts adding up;
 *   odd   a pcap file for `tm3 trace summary` (trace_summary_pcap) read from a
 *         memfd by its /proc/self/fd path; an accepted file's summary must be
 *         consistent (link counts add up, first cycle before the end).
 * A refusal must come with a message; nothing read from the file may be trusted.
 */
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#include "harness_board.h" /* fuzz_fail */
#include "trace_raw.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

/* A memfd holding exactly data (one per role, reused), rewound; -1 on failure. */
static int memfd_with(int *fd, const char *name, const uint8_t *data, size_t size)
{
    if (*fd < 0) *fd = memfd_create(name, MFD_CLOEXEC);
    if (*fd < 0) return -1;
    if (ftruncate(*fd, 0) != 0 || (size && pwrite(*fd, data, size, 0) != (ssize_t)size)) return -1;
    return lseek(*fd, 0, SEEK_SET) == 0 ? 0 : -1;
}

/* A summary's own consistency. */
static void check_summary(const struct trace_summary *s, const char *what)
{
    uint64_t msgs = 0;
    for (unsigned i = 0; i < TM3_TRACE_NLINKS; i++) {
        msgs += s->link[i].msgs;
        if (i >= TM3_TRACE_LINK_H2B && (s->link[i].busy || s->link[i].longest_stall))
            fuzz_fail("%s: host link %u has busy or stall cycles", what, i);
        if (s->link[i].bytes > s->link[i].msgs * (((uint64_t)UINT32_MAX + 7) / 8))
            fuzz_fail("%s: link %u has %llu bytes in %llu messages", what, i, (unsigned long long)s->link[i].bytes,
                      (unsigned long long)s->link[i].msgs);
    }
    if (msgs != s->records)
        fuzz_fail("%s: %llu records but the links count %llu", what, (unsigned long long)s->records,
                  (unsigned long long)msgs);
    if (s->records && s->first_cycle >= s->end_cycle)
        fuzz_fail("%s: first cycle %llu not before the end %llu", what, (unsigned long long)s->first_cycle,
                  (unsigned long long)s->end_cycle);
    if (!s->records && (s->first_cycle || s->end_cycle)) fuzz_fail("%s: no records but cycles", what);
    static FILE *null;
    if (!null) null = fopen("/dev/null", "w");
    if (null) {
        trace_summary_print(s, null, 0);
        trace_summary_print(s, null, 1);
    }
}

/* Summarise the pcap in fd; 0 and *s, or -1 with err. */
static int summary_of(int fd, struct trace_summary *s, char *err, size_t errlen)
{
    char path[64];
    snprintf(path, sizeof path, "/proc/self/fd/%d", fd);
    memset(err, 0, errlen);
    int rc = trace_summary_pcap(path, s, err, errlen);
    if (rc != 0 && rc != -1) fuzz_fail("trace_summary_pcap returned %d", rc);
    if (rc && !err[0]) fuzz_fail("trace_summary_pcap refused a file without a message");
    return rc;
}

static void raw_case(const uint8_t *data, size_t size)
{
    static int in = -1, out = -1;
    if (memfd_with(&in, "fuzz-sink", data, size) != 0) return;
    struct trace_raw t;
    char err[512] = "";
    int rc = trace_raw_load(&t, in, err, sizeof err);
    if (rc != 0) {
        if (rc != -1 || !err[0]) fuzz_fail("trace_raw_load refused a sink with %d and message '%s'", rc, err);
        if (t.map || t.ev || t.n) fuzz_fail("a refused sink left a loaded trace");
        return;
    }
    uint64_t data_bytes = 0;
    for (size_t i = 0; i < t.n; i++) {
        const struct trace_event *e = &t.ev[i];
        if (e->data < t.map || e->data + e->r.caplen > t.map + t.map_len || e->r.caplen > TM3_TRACE_DATA_MAX ||
            e->r.link >= TM3_TRACE_NLINKS)
            fuzz_fail("event %zu: data outside the file or a bad record kept", i);
        data_bytes += e->r.caplen;
    }
    if (t.n * (uint64_t)TM3_TRACE_REC_BYTES + data_bytes + sizeof(struct tm3_trace_file_hdr) > t.map_len)
        fuzz_fail("%zu events and %llu data bytes in a %zu-byte file", t.n, (unsigned long long)data_bytes,
                  t.map_len);
    static FILE *null;
    if (!null) null = fopen("/dev/null", "w");
    if (null) {
        if (trace_write_vcd(&t, null, err, sizeof err) != 0 && !err[0]) fuzz_fail("VCD writer failed silently");
        if (trace_write_json(&t, null, err, sizeof err) != 0 && !err[0]) fuzz_fail("JSON writer failed silently");
    }
    /* the pcap writer's file must read back through the summary */
    if (memfd_with(&out, "fuzz-pcap", NULL, 0) == 0) {
        int fd = dup(out);
        FILE *f = fd >= 0 ? fdopen(fd, "w") : NULL;
        if (!f && fd >= 0) close(fd);
        if (f) {
            int wrc = trace_write_pcap(&t, f, err, sizeof err);
            fclose(f);
            if (wrc != 0) fuzz_fail("the pcap writer refused a loaded trace: %s", err);
            struct trace_summary s;
            if (summary_of(out, &s, err, sizeof err) != 0)
                fuzz_fail("the pcap of a loaded trace (%zu events) is refused by the summary: %s", t.n, err);
            if (s.records != t.n)
                fuzz_fail("the pcap of %zu events summarises as %llu records", t.n, (unsigned long long)s.records);
            check_summary(&s, "pcap of a loaded sink");
        }
    }
    trace_raw_free(&t);
}

static void pcap_case(const uint8_t *data, size_t size)
{
    static int in = -1;
    if (memfd_with(&in, "fuzz-pcap-in", data, size) != 0) return;
    struct trace_summary s;
    char err[512];
    if (summary_of(in, &s, err, sizeof err) == 0) check_summary(&s, "summary");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    fuzz_log_input(data, size);
    if (data[0] & 1) pcap_case(data + 1, size - 1);
    else raw_case(data + 1, size - 1);
    return 0;
}
