/*
 * trace_raw.h - a traffic trace as the board wrote it (protocol/tm3_proto.h
 * "traffic tracing") loaded into memory, the names and times of its records, and the
 * writers and reader of each file format (trace_pcap.c, trace_vcd.c, trace_json.c).
 * The layer below trace.h: the formats use only this, so trace.c can dispatch to
 * them without a cycle.  Everything read from a file is validated.
 */
#ifndef TM3_TRACE_RAW_H
#define TM3_TRACE_RAW_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "tm3_proto.h"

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

/* Whether a record keeps the rules of docs/tracing.md "Formats" (as the board writes
 * them): link, nodes and link id agree; a host-link record has arrive = offered =
 * cycle; a chip message has offered <= cycle <= arrive, at most 8 * TM3_TRACE_DATA_MAX
 * payload bits and 1..max(bits, 1) beats, all before it arrives; caplen is at most
 * TM3_TRACE_DATA_MAX and the payload's bytes.  Every reader of a trace file uses it. */
int trace_rec_valid(const struct tm3_trace_rec *r);

/* Load and validate a raw sink from fd (read from offset 0; the fd stays open).
 * A sink whose header is not final yet (COMPLETE clear) is read to its end. */
int trace_raw_load(struct trace_raw *t, int fd, char *err, size_t errlen);
void trace_raw_free(struct trace_raw *t);

/* The writers of each format (trace_write in trace.h picks one by extension). */
int trace_write_pcap(const struct trace_raw *t, FILE *out, char *err, size_t errlen);
int trace_write_vcd(const struct trace_raw *t, FILE *out, char *err, size_t errlen);
int trace_write_json(const struct trace_raw *t, FILE *out, char *err, size_t errlen);

/* Name of a chip-link message kind ("ISECT_REQ", ...) or NULL; of a host command. */
const char *trace_kind_name(uint16_t kind);
const char *trace_command_name(uint16_t command);
/* Nanoseconds from cycle 0 to `cycle` at clock_hz (exact for 50 MHz: 20 per cycle). */
uint64_t trace_cycle_ns(uint64_t cycle, uint32_t clock_hz);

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

#endif
