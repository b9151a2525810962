/*
 * cmd_sweep.c - `tm3 sweep PLAN.json`: a design-space sweep on this machine (issue
 * 18).  It expands the plan (hostdrv/sweep/sweep.c), skips what --resume finds done, and
 * keeps up to -j N child `tm3 render` processes running, each on its own embedded
 * board, writing each run's JSON line as it finishes.  The MPI driver of the same
 * sweep across hosts is hostdrv/sweep/tm3_sweep_mpi.c; docs/sweep.md.
 */
#include "cli.h"
#include "sweep.h"

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>


int tm3_cmd_sweep(int argc, char **argv)
{
    struct sweep_opts o;
    int rc = sweep_parse_args(argc, argv, "tm3 sweep", &o);
    if (rc < 0) {
        fputs(sweep_help_text, stdout);
        return 0;
    }
    if (rc) return rc;
    char self[PATH_MAX];
    if (!o.tm3) {
        ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
        if (n <= 0) {
            fputs("tm3 sweep: cannot find the tm3 binary (/proc/self/exe); give --tm3 PATH\n", stderr);
            return 2;
        }
        self[n] = 0;
        o.tm3 = self;
    }
    char err[1024];
    size_t len;
    char *text = sweep_read_file(o.plan, &len, err, sizeof err);
    if (!text) {
        fprintf(stderr, "tm3 sweep: %s\n", err);
        return 2;
    }
    struct sweep_plan p;
    rc = sweep_plan_parse(text, len, o.plan, &p, err, sizeof err);
    free(text);
    if (rc) {
        fprintf(stderr, "tm3 sweep: %s\n", err);
        return 2;
    }
    if (o.list) {
        for (size_t i = 0; i < p.n; i++) printf("%s\n", p.pts[i].key);
        sweep_plan_free(&p);
        return 0;
    }
    unsigned char *done = calloc(p.n, 1);
    char files[PATH_MAX];
    size_t n_done = 0;
    void *out = NULL;
    if (!done || sweep_files_dir(&o, files, sizeof files, err, sizeof err) ||
        !(out = sweep_results_open(&o, &p, done, &n_done, err, sizeof err))) {
        fprintf(stderr, "tm3 sweep: %s\n", done ? err : "out of memory");
        free(done);
        sweep_plan_free(&p);
        return 2;
    }
    sweep_signals_install();
    struct sweep_runner *r = sweep_runner_new(o.jobs, o.tm3, files, o.timeout_s, -1);
    struct sweep_progress *g = r ? sweep_progress_new(p.n, n_done, o.quiet, 0) : NULL;
    if (!r || !g) {
        fputs("tm3 sweep: cannot make a scratch directory in $TMPDIR or /tmp\n", stderr);
        sweep_runner_free(r);
        fclose(out);
        free(done);
        sweep_plan_free(&p);
        return 2;
    }
    size_t next = 0;
    int write_failed = 0;
    while (!sweep_stop && !write_failed) {
        while (sweep_runner_free_slots(r) && next < p.n) {
            if (!done[next]) sweep_runner_start(r, &p.pts[next], next);
            next++;
        }
        if (!sweep_runner_running(r)) break;
        size_t i;
        char *line;
        if (sweep_runner_poll(r, 50, &i, &line)) {
            if (sweep_results_write(out, line)) write_failed = 1;
            else sweep_progress_done(g, line, sweep_runner_running(r));
            free(line);
        }
        sweep_progress_tick(g, sweep_runner_running(r));
    }
    unsigned lost = sweep_runner_running(r);
    sweep_runner_free(r);
    size_t failed = sweep_progress_end(g, o.out);
    int closed = fclose(out);
    if (write_failed || closed) fprintf(stderr, "tm3 sweep: writing %s failed; stopped\n", o.out);
    else if (sweep_stop)
        fprintf(stderr, "tm3 sweep: stopped by a signal; %u running run(s) were killed and not recorded "
                "(--resume runs them)\n", lost);
    free(done);
    sweep_plan_free(&p);
    return failed || sweep_stop || write_failed || closed ? 1 : 0;
}
