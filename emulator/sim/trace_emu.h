/*
 * trace_emu.h - traffic tracing inside the emulator (docs/tracing.md).
 *
 * Chip side: a link tap (link_tap_fn) that a chip installs at the start of a run
 * when the board has tracing on.  It applies the filter and writes one record per
 * message into the chip's own ring in the fabric (struct fabric_trace, link.h).
 * It runs after link_push has fixed the message's timing and touches nothing the
 * roles or links read, so it cannot change emulated time; a full ring makes the
 * chip wait for the board in wall time only.
 *
 * Board side: the collector of one trace (struct trace_board).  It drains the four
 * rings while a run goes on and takes the host-link frames the board serves;
 * records whose cycle is below the window every chip has agreed on are final, so
 * they are sorted by (cycle, link, seq) and written to the host's sink (or, in
 * ring mode, kept in memory, the oldest cycles dropped); the rest wait.  At the
 * end of a run everything is final.  STOP writes what is left and the header.
 */
#ifndef TM3_TRACE_EMU_H
#define TM3_TRACE_EMU_H

#include <stddef.h>
#include <stdint.h>

#include "link.h"
#include "tm3_proto.h"

/* ---- chip side ---- */

/* The tap to install for a run on fabric f: trace_chip_tap when tracing is on, else NULL. */
link_tap_fn trace_chip_tap_for(const struct fabric *f);
/* The tap itself; ctx is the struct fabric * the chip maps. */
void trace_chip_tap(void *ctx, const struct link *l, const struct link_msg *m, uint64_t offered);

/* ---- board side ---- */

struct trace_board;

/* The checks of a TRACE request's fields (docs/protocol.md §9), no fd or state:
 * TM3_OK or TM3_E_INVAL.  Pure. */
uint32_t trace_req_check(const struct tm3_trace_req *q);
/* Check the sink fd (a writable regular file): TM3_OK or TM3_E_TRACE.  Pure but for fstat/fcntl. */
uint32_t trace_sink_check(int fd);
/* START: q has passed trace_req_check and fd trace_sink_check.  Takes a copy of fd,
 * empties the sink, writes its header and arms the chips' filter in f.  TM3_OK
 * with *out set, or TM3_E_TRACE / TM3_E_INTERNAL with nothing changed. */
uint32_t trace_board_start(struct trace_board **out, struct fabric *f, const struct tm3_trace_req *q, int fd,
                           uint64_t cycle, uint32_t clock_hz);
/* STOP: take everything, write it and the final header, close the sink, disarm
 * the chips and free t.  *st (may be NULL) gets the final status.  TM3_OK, or
 * TM3_E_TRACE if the sink could not be written (the trace is ended all the same). */
uint32_t trace_board_stop(struct trace_board *t, struct fabric *f, uint64_t cycle, struct tm3_trace_status *st);
/* The status of a trace (t NULL: none is on). */
void trace_board_status(const struct trace_board *t, const struct fabric *f, uint64_t cycle,
                        struct tm3_trace_status *st);
/* A host-link frame (link TM3_TRACE_LINK_H2B or _B2H) at board cycle `cycle`. */
void trace_board_host(struct trace_board *t, uint64_t cycle, unsigned link, const struct tm3_msg_hdr *h,
                      const void *payload, size_t len);
/* A run begins: from now on records wait until the chips' window passes them. */
void trace_board_run_begin(struct trace_board *t);
/* During a run: take what the chips recorded and write what is final. */
void trace_board_drain(struct trace_board *t, struct fabric *f);
/* The run is over (every chip reported): everything is final. */
void trace_board_run_end(struct trace_board *t, struct fabric *f);

#endif
