/*
 * tm3_sweep_mpi.c - tm3-sweep, `tm3 sweep` across hosts with MPI (issue 18):
 *     mpirun -n K build/tm3-sweep PLAN.json -o RESULTS.jsonl [-j N]
 * (or srun under Slurm).  Rank 0 reads the plan and broadcasts it, checks
 * RESULTS.jsonl for --resume, and hands points out one at a time to whichever rank
 * has a free slot, its own -j N slots included: self-scheduling, not a fixed split,
 * because runs differ 100x in length.  Every rank runs its points as child
 * `tm3 render` processes on its own embedded boards (hostdrv/sweep/sweep.c) and sends
 * each finished run's JSON line to rank 0, which writes and flushes it at once, so a
 * job that dies loses only the runs in flight, which --resume runs again.  Built
 * only where Open MPI is installed; docs/sweep.md.
 */
#include "sweep.h"

#include <limits.h>
#include <mpi.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

enum { TAG_WANT = 1, TAG_RESULT = 2, TAG_POINT = 3 };

/* The tm3 beside this binary, unless --tm3 named one. */
static const char *default_tm3(char *buf, size_t n)
{
    ssize_t k = readlink("/proc/self/exe", buf, n - 8);
    if (k <= 0) return "tm3";
    buf[k] = 0;
    char *slash = strrchr(buf, '/');
    if (!slash) return "tm3";
    strcpy(slash + 1, "tm3");
    return buf;
}

/* Rank 0: the plan's text to everyone (length first; (unsigned long)-1 = none). */
static char *share_plan(int rank, const char *path, size_t *len)
{
    char err[1024];
    char *text = NULL;
    unsigned long n = (unsigned long)-1;
    if (rank == 0) {
        text = sweep_read_file(path, len, err, sizeof err);
        if (text) n = (unsigned long)*len;
        else fprintf(stderr, "tm3-sweep: %s\n", err);
    }
    MPI_Bcast(&n, 1, MPI_UNSIGNED_LONG, 0, MPI_COMM_WORLD);
    if (n == (unsigned long)-1) return NULL;
    if (rank != 0) {
        text = malloc(n + 1);
        if (!text) MPI_Abort(MPI_COMM_WORLD, 1);
        text[n] = 0;
        *len = n;
    }
    for (unsigned long off = 0; off < n;) {
        int chunk = n - off > (1u << 30) ? 1 << 30 : (int)(n - off);
        MPI_Bcast(text + off, chunk, MPI_CHAR, 0, MPI_COMM_WORLD);
        off += (unsigned long)chunk;
    }
    return text;
}

/* The next point rank 0 has not handed out or found done, or -1. */
static long next_point(const unsigned char *done, size_t n, size_t *next)
{
    while (*next < n && done[*next]) (*next)++;
    return *next < n ? (long)(*next)++ : -1;
}

static int run_rank0(const struct sweep_opts *o, const struct sweep_plan *p, int size, const char *files,
                     unsigned char *done, size_t n_done, void *out)
{
    struct sweep_runner *r = sweep_runner_new(o->jobs, o->tm3, files, o->timeout_s, 0);
    struct sweep_progress *g = r ? sweep_progress_new(p->n, n_done, o->quiet, 0) : NULL;
    if (!r || !g) {
        fputs("tm3-sweep: cannot make a scratch directory in $TMPDIR or /tmp\n", stderr);
        MPI_Abort(MPI_COMM_WORLD, 2);
    }
    size_t next = 0, outstanding = 0;
    long stops_needed = (long)(size - 1) * (long)o->jobs, stops_sent = 0;
    int write_failed = 0;
    char *msg = NULL;
    int msgcap = 0;
    while (!sweep_stop && !write_failed) {
        long idx;
        while (sweep_runner_free_slots(r) && (idx = next_point(done, p->n, &next)) >= 0)
            sweep_runner_start(r, &p->pts[idx], (size_t)idx);
        int flag;
        MPI_Status st;
        MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &st);
        if (flag) {
            if (st.MPI_TAG == TAG_RESULT) {
                int n;
                MPI_Get_count(&st, MPI_CHAR, &n);
                if (n + 1 > msgcap) {
                    msgcap = n + 1;
                    msg = realloc(msg, (size_t)msgcap);
                    if (!msg) MPI_Abort(MPI_COMM_WORLD, 1);
                }
                MPI_Recv(msg, n, MPI_CHAR, st.MPI_SOURCE, TAG_RESULT, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
                msg[n] = 0;
                outstanding--;
                if (sweep_results_write(out, msg)) write_failed = 1;
                else sweep_progress_done(g, msg, sweep_runner_running(r) + (unsigned)outstanding);
            } else {
                int dummy;
                MPI_Recv(&dummy, 1, MPI_INT, st.MPI_SOURCE, TAG_WANT, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
            }
            idx = next_point(done, p->n, &next);
            MPI_Send(&idx, 1, MPI_LONG, st.MPI_SOURCE, TAG_POINT, MPI_COMM_WORLD);
            if (idx >= 0) outstanding++;
            else stops_sent++;
            continue;
        }
        if (next_point(done, p->n, &(size_t){next}) < 0 && !sweep_runner_running(r) && !outstanding &&
            stops_sent == stops_needed)
            break;
        size_t i;
        char *line;
        if (sweep_runner_poll(r, 2, &i, &line)) {
            if (sweep_results_write(out, line)) write_failed = 1;
            else sweep_progress_done(g, line, sweep_runner_running(r) + (unsigned)outstanding);
            free(line);
        }
        sweep_progress_tick(g, sweep_runner_running(r) + (unsigned)outstanding);
    }
    free(msg);
    sweep_runner_free(r);
    size_t failed = sweep_progress_end(g, o->out);
    int closed = fclose(out);
    if (write_failed || closed) {
        fprintf(stderr, "tm3-sweep: writing %s failed; stopping every rank\n", o->out);
        MPI_Abort(MPI_COMM_WORLD, 1);
    }
    if (sweep_stop) {
        fputs("tm3-sweep: stopped by a signal; runs in flight were not recorded (--resume runs them)\n", stderr);
        MPI_Abort(MPI_COMM_WORLD, 1);
    }
    return failed ? 1 : 0;
}

static int run_worker(const struct sweep_opts *o, const struct sweep_plan *p, int rank, const char *files)
{
    struct sweep_runner *r = sweep_runner_new(o->jobs, o->tm3, files, o->timeout_s, rank);
    if (!r) {
        fprintf(stderr, "tm3-sweep: rank %d: cannot make a scratch directory in $TMPDIR or /tmp\n", rank);
        MPI_Abort(MPI_COMM_WORLD, 2);
    }
    int zero = 0;
    for (unsigned s = 0; s < o->jobs; s++) MPI_Send(&zero, 1, MPI_INT, 0, TAG_WANT, MPI_COMM_WORLD);
    unsigned stops = 0;
    while (!sweep_stop) {
        int flag;
        MPI_Iprobe(0, TAG_POINT, MPI_COMM_WORLD, &flag, MPI_STATUS_IGNORE);
        if (flag) {
            long idx;
            MPI_Recv(&idx, 1, MPI_LONG, 0, TAG_POINT, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
            if (idx < 0) stops++;
            else if ((size_t)idx < p->n) sweep_runner_start(r, &p->pts[idx], (size_t)idx);
            else MPI_Abort(MPI_COMM_WORLD, 1); /* the ranks' plans differ: cannot be */
            continue;
        }
        if (stops == o->jobs && !sweep_runner_running(r)) break;
        size_t i;
        char *line;
        if (sweep_runner_poll(r, 2, &i, &line)) {
            MPI_Send(line, (int)strlen(line), MPI_CHAR, 0, TAG_RESULT, MPI_COMM_WORLD);
            free(line);
        }
    }
    sweep_runner_free(r);
    if (sweep_stop) MPI_Abort(MPI_COMM_WORLD, 1);
    return 0;
}

int main(int argc, char **argv)
{
    MPI_Init(&argc, &argv);
    int rank, size;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    MPI_Comm_size(MPI_COMM_WORLD, &size);
    struct sweep_opts o;
    int rc = sweep_parse_args(argc, argv, "tm3-sweep", &o);
    if (rc) {
        if (rc < 0 && rank == 0) fputs(sweep_help_text, stdout);
        MPI_Finalize();
        return rc < 0 ? 0 : rc;
    }
    char self[PATH_MAX];
    if (!o.tm3) o.tm3 = default_tm3(self, sizeof self);
    size_t len = 0;
    char *text = share_plan(rank, o.plan, &len);
    if (!text) {
        MPI_Finalize();
        return 2;
    }
    struct sweep_plan p;
    char err[1024];
    rc = sweep_plan_parse(text, len, o.plan, &p, err, sizeof err);
    free(text);
    if (rc) { /* every rank parsed the same text: every rank stops here */
        if (rank == 0) fprintf(stderr, "tm3-sweep: %s\n", err);
        MPI_Finalize();
        return 2;
    }
    if (o.list) {
        if (rank == 0)
            for (size_t i = 0; i < p.n; i++) printf("%s\n", p.pts[i].key);
        sweep_plan_free(&p);
        MPI_Finalize();
        return 0;
    }
    sweep_signals_install();
    char files[PATH_MAX];
    int ready = 1;
    unsigned char *done = NULL;
    void *out = NULL;
    size_t n_done = 0;
    if (rank == 0) {
        done = calloc(p.n, 1);
        if (!done || sweep_files_dir(&o, files, sizeof files, err, sizeof err) ||
            !(out = sweep_results_open(&o, &p, done, &n_done, err, sizeof err))) {
            fprintf(stderr, "tm3-sweep: %s\n", done ? err : "out of memory");
            ready = 0;
        }
    }
    MPI_Bcast(&ready, 1, MPI_INT, 0, MPI_COMM_WORLD);
    if (ready && rank != 0 && sweep_files_dir(&o, files, sizeof files, err, sizeof err)) {
        fprintf(stderr, "tm3-sweep: rank %d: %s\n", rank, err);
        MPI_Abort(MPI_COMM_WORLD, 2);
    }
    if (!ready) {
        free(done);
        sweep_plan_free(&p);
        MPI_Finalize();
        return 2;
    }
    rc = rank == 0 ? run_rank0(&o, &p, size, files, done, n_done, out) : run_worker(&o, &p, rank, files);
    free(done);
    sweep_plan_free(&p);
    MPI_Finalize();
    return rc;
}
