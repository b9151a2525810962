/*
 * cmd_trace.c - `tm3 trace`: work with trace files the tracing of docs/tracing.md
 * wrote.  `tm3 trace summary FILE [--json]` reads a pcap trace and prints per
 * link: messages, bytes, busy cycles, utilisation (busy cycles over the trace's
 * span) and the longest stall (cycles a message waited for its link).  Needs no
 * board: none is started and --board is ignored.
 */
#include "cli.h"
#include "trace.h"

#include <stdio.h>
#include <string.h>

#define EXIT_FAIL 1
#define EXIT_USAGE 2

static const char trace_help[] =
    "usage: tm3 trace summary FILE [--json]\n"
    "\n"
    "Summarise a pcap trace written by tm3 render --trace FILE.pcap (or any tm3\n"
    "trace in pcap form, LINKTYPE_USER0): per link, the messages, bytes of payload\n"
    "(host link: bytes of frames), busy cycles (cycles the link's wires carried\n"
    "beats), utilisation (busy cycles / the trace's span, first record to the last\n"
    "arrival) and the longest stall (the most cycles a message waited for a busy\n"
    "link).  --json prints one JSON object instead of the table.\n"
    "Needs no board.  Exit status: 0 ok, 1 unreadable or not a tm3 trace, 2 usage.\n";

int tm3_cmd_trace(int argc, char **argv)
{
    const char *file = NULL, *sub = argc > 1 ? argv[1] : NULL;
    int json = 0;
    if (!sub || !strcmp(sub, "-h") || !strcmp(sub, "--help")) {
        fputs(trace_help, sub ? stdout : stderr);
        return sub ? 0 : EXIT_USAGE;
    }
    if (strcmp(sub, "summary")) {
        fprintf(stderr, "tm3 trace: unknown subcommand '%s' (there is: summary)\n", sub);
        return EXIT_USAGE;
    }
    for (int i = 2; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) json = 1;
        else if (!strcmp(argv[i], "-h") || !strcmp(argv[i], "--help")) {
            fputs(trace_help, stdout);
            return 0;
        } else if (argv[i][0] == '-' && argv[i][1]) {
            fprintf(stderr, "tm3 trace summary: unknown option '%s'\n", argv[i]);
            return EXIT_USAGE;
        } else if (file) {
            fprintf(stderr, "tm3 trace summary: more than one file ('%s' and '%s')\n", file, argv[i]);
            return EXIT_USAGE;
        } else {
            file = argv[i];
        }
    }
    if (!file) {
        fprintf(stderr, "tm3 trace summary: no trace file given\n");
        return EXIT_USAGE;
    }
    struct trace_summary s;
    char err[512];
    if (trace_summary_pcap(file, &s, err, sizeof err) != 0) {
        fprintf(stderr, "tm3 trace summary: %s\n", err);
        return EXIT_FAIL;
    }
    trace_summary_print(&s, stdout, json);
    return 0;
}
