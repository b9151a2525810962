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
#include "trace_raw.h"

enum trace_format {
    TRACE_FMT_AUTO = 0, /* from the path's extension */
    TRACE_FMT_PCAP,
    TRACE_FMT_VCD,
    TRACE_FMT_JSON,
    TRACE_FMT_RAW,
};

/* Format of a path by extension (case-insensitive), TRACE_FMT_AUTO if unknown. */
enum trace_format trace_format_of(const char *path);
/* Can a trace of a known format be written at path?  0, or -1 with the reason. */
int trace_path_check(const char *path, char *err, size_t errlen);
/* Write t at path in format f (AUTO: from the extension), through a temporary
 * file renamed into place.  0, or -1 with the reason in err. */
int trace_write(const struct trace_raw *t, enum trace_format f, const char *path, char *err, size_t errlen);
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

#endif
