/*
 * sweep.h - design-space sweeps (issue 18): a JSON plan expanded into points, each
 * point run as a child `tm3 render` (or `tm3 export-pov`) process on its own embedded
 * board, one JSON line per finished run.  The same pieces drive `tm3 sweep` (one
 * machine, -j N children at once; hostdrv/cli/cmd_sweep.c) and `tm3-sweep` under MPI
 * (hostdrv/sweep/tm3_sweep_mpi.c).  The plan format is in docs/sweep.md.
 */
#ifndef TM3_SWEEP_H
#define TM3_SWEEP_H

#include <signal.h>
#include <stddef.h>

#define SWEEP_MAX_POINTS 100000u /* a plan that expands to more is refused */

/* One run of a plan: its point (JSON text, the keys the plan gave), the sweep it
 * came from, the command's arguments after the tm3 binary (without the files the
 * sweep adds), and that command as one shell-quoted line: the point's identity. */
struct sweep_point {
    char *point_json;
    char *sweep;
    char **args; /* NULL-terminated */
    char *key;   /* "tm3 render sphere -W 32 ..." */
    char *image_ext; /* "png", "exr", ... or NULL: no image asked */
    int export_pov;  /* 1 for export-pov, 0 for render */
};

struct sweep_plan {
    struct sweep_point *pts;
    size_t n;
    size_t duplicates; /* points that repeated an earlier one's command (dropped) */
};

/* Parse a plan (text of length len, named name in messages) into p; 0, or -1 with
 * err naming the file and the element (e.g. "plan.json: sweeps[2].axes.size[1]: ..."). */
int sweep_plan_parse(const char *text, size_t len, const char *name, struct sweep_plan *p, char *err, size_t errlen);
void sweep_plan_free(struct sweep_plan *p);
/* Whether `tm3 CMD` (render or export-pov) option --NAME is known to plans (1 passed
 * through, 2 set by the sweep itself, 0 unknown). */
int sweep_option_known(const char *cmd, const char *name);

/* Options of `tm3 sweep` and `tm3-sweep`. */
struct sweep_opts {
    const char *plan, *out, *files, *tm3;
    unsigned jobs;
    double timeout_s; /* per run, 0 = none */
    int resume, overwrite, list, quiet, progress;
};
/* Parse argv[1..] (argv[0] is "sweep" or the program); 0, 2 after a usage message
 * on stderr, or -1 for --help.  prog names the tool in messages. */
int sweep_parse_args(int argc, char **argv, const char *prog, struct sweep_opts *o);
extern const char sweep_help_text[];

/* Read the whole file at path (at most 64 MiB) into a NUL-terminated buffer. */
char *sweep_read_file(const char *path, size_t *len, char *err, size_t errlen);

/* Prepares RESULTS.jsonl: without resume it must not exist or be empty (unless
 * overwrite, which empties it); with resume every line is checked and done[i] set for
 * each point whose command has an ok record.  A last line without its newline (a sweep
 * killed mid-write) is cut off with a warning.  Returns the file open for appending,
 * or NULL with err. *n_done counts the points marked done. */
void *sweep_results_open(const struct sweep_opts *o, const struct sweep_plan *p, unsigned char *done,
                         size_t *n_done, char *err, size_t errlen);

/* The files directory (-d, default RESULTS without .jsonl plus ".files"), created. */
int sweep_files_dir(const struct sweep_opts *o, char *dir, size_t dirlen, char *err, size_t errlen);

/* Up to `slots` runs at once, each a child process group of its own. */
struct sweep_runner;
struct sweep_runner *sweep_runner_new(unsigned slots, const char *tm3, const char *files, double timeout_s,
                                      int rank);
unsigned sweep_runner_free_slots(const struct sweep_runner *r);
unsigned sweep_runner_running(const struct sweep_runner *r);
/* Start point index i; a failure to start is itself a finished (failed) run. */
void sweep_runner_start(struct sweep_runner *r, const struct sweep_point *pt, size_t i);
/* One finished run, if any: 1 with its index and its JSON line (malloc'd, no
 * newline), 0 if none has finished.  Waits at most wait_ms for one. */
int sweep_runner_poll(struct sweep_runner *r, int wait_ms, size_t *i, char **line);
/* Kill every running child's process group and reap them (their runs are lost). */
void sweep_runner_kill_all(struct sweep_runner *r);
void sweep_runner_free(struct sweep_runner *r);

/* Progress on stderr: a redrawn status line on a terminal, else a line per run. */
struct sweep_progress;
struct sweep_progress *sweep_progress_new(size_t total, size_t already, int quiet, int force_line);
/* Account one finished run from its JSON line. */
void sweep_progress_done(struct sweep_progress *g, const char *line, unsigned running);
/* Redraw the terminal's status line if a second has passed (elapsed, ETA). */
void sweep_progress_tick(struct sweep_progress *g, unsigned running);
/* The closing summary; returns the number of failed runs. */
size_t sweep_progress_end(struct sweep_progress *g, const char *out);

/* Write one line to the results file and flush it. */
int sweep_results_write(void *f, const char *line);

/* Set by SIGINT/SIGTERM once sweep_signals_install() ran. */
extern volatile sig_atomic_t sweep_stop; /* the one flag a signal handler may set */
void sweep_signals_install(void);

#endif
