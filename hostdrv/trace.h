/*
 * trace.h - host side of traffic tracing (docs/tracing.md): read the raw sink the
 * board wrote (protocol/tm3_proto.h "traffic tracing"), write it as pcap
 * (LINKTYPE_USER0, decoded by tools/wireshark/tm3.lua), VCD for GTKWave or
 * Chrome/Perfetto trace-event JSON, summarise a pcap trace (`tm3 trace summary`),
 * and a session API that wraps a whole traced piece of work in two calls:
 *
 *     struct trace_session *ts = trace_session_begin(d, "run.pcap", NULL, err, sizeof err);
 *     ... runs ...
 *     trace_session_end(ts, NULL, err, sizeof err);   // writes run.pcap
 *
 * The format follows the file's extension: .pcap, .vcd, .json (or .tm3trace: the
 * raw sink as the board wrote it).  Everything read from a file is validated.
 */
#ifndef TM3_TRACE_H
#define TM3_TRACE_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "tm3_proto.h"
#include "tm3drv.h"

enum trace_format {
    TRACE_FMT_AUTO = 0, /* from the path's extension */
    TRACE_FMT_PCAP,
    TRACE_FMT_VCD,
    TRACE_FMT_JSON,
    TRACE_FMT_RAW,
};

/* One record of a loaded trace; data points into the trace's mapping. */
struct trace_event {
    struct tm3_trace_rec r;
    const uint8_t *data;
};

/* A raw sink read into memory. */
struct trace_raw {
    struct tm3_trace_file_hdr hdr;
    struct trace_event *ev; /* in file order: sorted by (cycle, link, seq) */
    size_t n;
    uint8_t *map;           /* the file's bytes */
    size_t map_len;
};

/* Load and validate a raw sink from fd (read from offset 0; the fd stays open).
 * A sink whose header is not final yet (COMPLETE clear) is read to its end. */
int trace_raw_load(struct trace_raw *t, int fd, char *err, size_t errlen);
void trace_raw_free(struct trace_raw *t);

/* Format of a path by extension (case-insensitive), TRACE_FMT_AUTO if unknown. */
enum trace_format trace_format_of(const char *path);
/* Can a trace of a known format be written at path?  0, or -1 with the reason. */
int trace_path_check(const char *path, char *err, size_t errlen);
/* Write t at path in format f (AUTO: from the extension), through a temporary
 * file renamed into place.  0, or -1 with the reason in err. */
int trace_write(const struct trace_raw *t, enum trace_format f, const char *path, char *err, size_t errlen);
int trace_write_pcap(const struct trace_raw *t, FILE *out, char *err, size_t errlen);
int trace_write_vcd(const struct trace_raw *t, FILE *out, char *err, size_t errlen);
int trace_write_json(const struct trace_raw *t, FILE *out, char *err, size_t errlen);

/* Name of a chip-link message kind ("ISECT_REQ", ...) or NULL; of a host command. */
const char *trace_kind_name(uint16_t kind);
const char *trace_command_name(uint16_t command);
/* Nanoseconds from cycle 0 to `cycle` at clock_hz (exact for 50 MHz: 20 per cycle). */
uint64_t trace_cycle_ns(uint64_t cycle, uint32_t clock_hz);

/* ---- options and sessions ---- */

struct trace_opts {
    struct tm3_trace_filter filter; /* zeroed: everything */
    enum trace_format format;       /* AUTO: from the path */
};

/* Parse a filter spec into o->filter: comma-separated KEY=VALUE items, values
 * with '+' between list elements:
 *   links=0>1+1>0+host   chips=0+2   from=N   to=N   kinds=0x10+0x11
 *   ring=N   snap=N
 * e.g. "chips=0,kinds=0x10+0x11,ring=5000".  0, or -1 with the reason in err. */
int trace_opts_parse(struct trace_opts *o, const char *spec, char *err, size_t errlen);

struct trace_session;
/* Check path (format and place), make a private sink, start tracing on d with o
 * (NULL: everything, format from the path).  NULL with the reason in err. */
struct trace_session *trace_session_begin(tm3drv *d, const char *path, const struct trace_opts *o, char *err,
                                          size_t errlen);
/* Stop tracing, write the file, free s (always).  *st (may be NULL) gets the
 * board's final counts.  If the board cannot be reached any more, whatever it
 * wrote is still converted, and -1 is returned with the reason.  0 or -1. */
int trace_session_end(struct trace_session *s, struct tm3_trace_status *st, char *err, size_t errlen);

/* ---- summary of a pcap trace ---- */

struct trace_link_summary {
    uint64_t msgs, bytes;   /* messages; payload bytes (chip links) or frame bytes (host) */
    uint64_t busy;          /* cycles the link's wires carried beats (chip links) */
    uint64_t longest_stall; /* most cycles a message waited for the link (cycle - offered) */
};

struct trace_summary {
    uint64_t records;
    uint64_t first_cycle;   /* smallest record cycle */
    uint64_t end_cycle;     /* one past the last cycle anything happened (arrivals included) */
    struct trace_link_summary link[TM3_TRACE_NLINKS];
};

/* Read a pcap trace (LINKTYPE_USER0, tm3 records) into *s.  0, or -1 with the reason. */
int trace_summary_pcap(const char *path, struct trace_summary *s, char *err, size_t errlen);
/* Print a summary as a table, or as one JSON object. */
void trace_summary_print(const struct trace_summary *s, FILE *out, int json);

/* `tm3 trace ...` (hostdrv/cmd_trace.c); argv[0] is "trace".  Exit status 0, 1, 2. */
int tm3_cmd_trace(int argc, char **argv);

#endif
