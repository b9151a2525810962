/*
 * cli.h - the entry points of the `tm3` commands (hostdrv/cli/cmd_*.c), each called
 * by tm3_main.c with its own argv (argv[0] is the command's name) and returning the
 * exit status: 0 ok, 1 failure, 2 usage.  The commands are clients of the libraries
 * below them (driver, trace, render, ref, io, sweep); nothing in a library calls them.
 */
#ifndef TM3_CLI_H
#define TM3_CLI_H

#include <stdarg.h>

#define CLI_EXIT_USAGE 2 /* the exit status of a usage error */

/* "tm3 CMD: message" (cmd NULL: "tm3: message") on stderr, then with `hint` the
 * line "(see tm3 CMD --help)". */
void cli_vreport(const char *cmd, int hint, const char *fmt, va_list ap);
/* cli_vreport with the hint when code is CLI_EXIT_USAGE; returns code. */
int cli_fail(const char *cmd, int code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

/* `tm3 render`.  board: socket path, "usb[:...]" or NULL (embedded); timeout_ms:
 * --timeout, or 0 when not given. */
int tm3_cmd_render(const char *board, int timeout_ms, int argc, char **argv);
/* `tm3 compile FILE [--json] [--fill F] [-o IMAGE]`. */
int tm3_cmd_compile(int argc, char **argv);
/* `tm3 export-pov`; timeout_ms: tm3's --timeout for a povray run (--render), or 0. */
int tm3_cmd_export_pov(int timeout_ms, int argc, char **argv);
/* `tm3 trace ...`. */
int tm3_cmd_trace(int argc, char **argv);
/* `tm3 sweep PLAN.json ...`. */
int tm3_cmd_sweep(int argc, char **argv);
/* `tm3 stability [--json]`. */
int tm3_cmd_stability(int argc, char **argv);

#endif /* TM3_CLI_H */
