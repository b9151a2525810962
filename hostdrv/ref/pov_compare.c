/*
 * pov_compare.c - running POV-Ray and comparing its silhouettes (see
 * pov_compare.h).  povray is started with posix_spawnp (stdin /dev/null, stdout
 * and stderr into one pipe), its output is collected under a deadline with poll,
 * it is killed with SIGKILL when the deadline passes, and it is reaped with wait4
 * for its CPU time.  Its statistics are parsed from that output.
 */
#include "pov_compare.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "image.h"
#include "outpath.h"

extern char **environ;

#define OUTPUT_CAP (4u << 20) /* povray output kept: its statistics come at the end */

struct pov_render_opts pov_render_opts_default(void)
{
    return (struct pov_render_opts){.timeout_ms = POV_DEFAULT_TIMEOUT_MS, .threads = 1, .quality = 0};
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

/* ---- statistics ---------------------------------------------------------------- */

/* "<label> ... (W seconds)\n ... with C CPU-seconds": the figures after label. */
static int find_time(const char *text, const char *label, double *wall, double *cpu)
{
    const char *p = strstr(text, label);
    if (!p) return 0;
    const char *eol = strchr(p, '\n');
    const char *paren = strchr(p, '(');
    if (!paren || (eol && paren > eol)) return 0; /* "No photons" and the like */
    char *end;
    double w = strtod(paren + 1, &end);
    if (end == paren + 1 || strncmp(end, " seconds)", 9)) return 0;
    *wall = w;
    /* the next line: "using N thread(s) with C CPU-seconds total" */
    const char *next = eol ? eol + 1 : NULL, *next_eol = next ? strchr(next, '\n') : NULL;
    const char *with = next ? strstr(next, " with ") : NULL;
    *cpu = NAN;
    if (with && (!next_eol || with < next_eol)) {
        double c = strtod(with + 6, &end);
        if (end != with + 6 && !strncmp(end, " CPU-seconds", 12)) *cpu = c;
    }
    return 1;
}

int pov_parse_stats(const char *text, struct pov_times *t)
{
    if (!text || !t) return 0;
    t->have_parse = find_time(text, "Parse Time:", &t->parse_s, &t->parse_cpu_s);
    t->have_bounding = find_time(text, "Bounding Time:", &t->bounding_s, &t->bounding_cpu_s);
    t->have_trace = find_time(text, "Trace Time:", &t->trace_s, &t->trace_cpu_s);
    return t->have_parse + t->have_bounding + t->have_trace;
}

/* 1 when the line p (len bytes) names an error: povray's "Parse Error", "Fatal
 * error", "Render failed", "cannot ...", "denied", but not its option listing
 * ("  Fatal Stream to console") or the note about a missing ~/.povray config. */
static int error_line(const char *p, size_t len)
{
    static const char *const words[] = {"error", "failed", "cannot", "denied"};
    if (len >= 2 && p[0] == ' ' && p[1] == ' ') return 0;
    static const char note[] = "user configuration file";
    for (size_t i = 0; i + sizeof note - 1 <= len; i++)
        if (!strncmp(p + i, note, sizeof note - 1)) return 0;
    for (size_t w = 0; w < sizeof words / sizeof words[0]; w++) {
        size_t n = strlen(words[w]);
        for (size_t i = 0; i + n <= len; i++)
            if (!strncasecmp(p + i, words[w], n)) return 1;
    }
    return 0;
}

/* povray's error lines, each with its continuation lines (povray wraps at 80
 * columns and indents the rest by one space), joined by " / " into out. */
static void error_lines(const char *text, char *out, size_t outlen)
{
    size_t used = 0;
    int last = 0; /* the previous line was picked */
    out[0] = 0;
    for (const char *p = text; *p && used + 1 < outlen;) {
        const char *eol = strchr(p, '\n');
        size_t len = eol ? (size_t)(eol - p) : strlen(p);
        int cont = last && len >= 2 && p[0] == ' ' && p[1] != ' ';
        int pick = cont || error_line(p, len);
        if (pick) {
            int n = snprintf(out + used, outlen - used, "%s%.*s", cont || !used ? "" : " / ", (int)len, p);
            if (n < 0) break;
            used += (size_t)n < outlen - used ? (size_t)n : outlen - used - 1;
        }
        last = pick;
        if (!eol) break;
        p = eol + 1;
    }
}

/* ---- running povray ----------------------------------------------------------------- */

struct outbuf {
    char *p;
    size_t len, cap;
};

/* Append n bytes, dropping the oldest half when over OUTPUT_CAP; -1 if out of memory. */
static int out_append(struct outbuf *b, const char *s, size_t n)
{
    if (b->len + n + 1 > OUTPUT_CAP && b->len > OUTPUT_CAP / 2) {
        size_t drop = b->len - OUTPUT_CAP / 2;
        memmove(b->p, b->p + drop, b->len - drop);
        b->len -= drop;
    }
    if (b->len + n + 1 > b->cap) {
        size_t cap = b->cap ? b->cap : 16384;
        while (cap < b->len + n + 1) cap *= 2;
        char *q = realloc(b->p, cap);
        if (!q) return -1;
        b->p = q;
        b->cap = cap;
    }
    memcpy(b->p + b->len, s, n);
    b->len += n;
    b->p[b->len] = 0;
    return 0;
}

/* Spawn argv with stdin /dev/null and stdout+stderr into a pipe; *fd gets its read end. */
static int spawn(const char *prog, char *const argv[], pid_t *pid, int *fd, char *err, size_t errlen)
{
    int p[2];
    if (pipe2(p, O_CLOEXEC) != 0) {
        snprintf(err, errlen, "pipe: %s", strerror(errno));
        return POV_E_SPAWN;
    }
    posix_spawn_file_actions_t fa;
    posix_spawnattr_t at;
    posix_spawn_file_actions_init(&fa);
    posix_spawnattr_init(&at);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&fa, p[1], 1);
    posix_spawn_file_actions_adddup2(&fa, p[1], 2);
#if defined(__GLIBC__) && (__GLIBC__ > 2 || (__GLIBC__ == 2 && __GLIBC_MINOR__ >= 34))
    posix_spawn_file_actions_addclosefrom_np(&fa, 3); /* no other descriptor of ours leaks into povray */
#endif
    sigset_t none, all;
    sigemptyset(&none);
    sigfillset(&all);
    sigdelset(&all, SIGKILL);
    sigdelset(&all, SIGSTOP);
    posix_spawnattr_setsigmask(&at, &none);
    posix_spawnattr_setsigdefault(&at, &all);
    posix_spawnattr_setflags(&at, POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    int rc = posix_spawnp(pid, prog, &fa, &at, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    posix_spawnattr_destroy(&at);
    close(p[1]);
    if (rc != 0) {
        close(p[0]);
        if (rc == ENOENT)
            snprintf(err, errlen,
                     "cannot run '%.200s': not found%s (POV-Ray 3.7 is needed: apt-get install povray, "
                     "or sh .ci/install-deps; TM3_POVRAY may name the program)",
                     prog, strchr(prog, '/') ? "" : " on PATH");
        else
            snprintf(err, errlen, "cannot run '%.200s': %s", prog, strerror(rc));
        return POV_E_SPAWN;
    }
    *fd = p[0];
    return POV_OK;
}

/* Collect the child's output until EOF and reap it, all before deadline; on
 * timeout kill it.  *status and *ru from wait4. */
static int collect(pid_t pid, int fd, double deadline, struct outbuf *out, int *status, struct rusage *ru,
                   char *err, size_t errlen)
{
    char buf[65536];
    int rc = POV_OK, open_fd = 1;
    while (open_fd) {
        double left = deadline - now_s();
        if (left <= 0) {
            rc = POV_E_TIMEOUT;
            break;
        }
        struct pollfd pfd = {.fd = fd, .events = POLLIN};
        int n = poll(&pfd, 1, (int)(left * 1000) + 1);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) {
            snprintf(err, errlen, "poll: %s", strerror(errno));
            rc = POV_E_RUN;
            break;
        }
        if (n == 0) continue;
        ssize_t got = read(fd, buf, sizeof buf);
        if (got < 0 && (errno == EINTR || errno == EAGAIN)) continue;
        if (got <= 0) {
            open_fd = 0;
            break;
        }
        if (out_append(out, buf, (size_t)got)) {
            snprintf(err, errlen, "out of memory for povray's output");
            rc = POV_E_NOMEM;
            break;
        }
    }
    close(fd);
    if (rc == POV_OK) {
        /* Output closed: the process is exiting.  Reap it, still under the deadline. */
        for (;;) {
            pid_t w = wait4(pid, status, WNOHANG, ru);
            if (w == pid) return POV_OK;
            if (w < 0 && errno != EINTR) {
                snprintf(err, errlen, "wait for povray: %s", strerror(errno));
                return POV_E_RUN;
            }
            if (now_s() >= deadline) {
                rc = POV_E_TIMEOUT;
                break;
            }
            struct timespec ts = {0, 200000};
            nanosleep(&ts, NULL);
        }
    }
    kill(pid, SIGKILL);
    while (wait4(pid, status, 0, ru) < 0 && errno == EINTR) {
    }
    return rc;
}

/* Write povray's whole output to path (best effort: a failure is reported in err). */
static int save_log(const char *path, const struct outbuf *b, char *err, size_t errlen)
{
    FILE *f = fopen(path, "w");
    if (!f) {
        snprintf(err, errlen, "cannot write the povray log '%.400s': %s", path, strerror(errno));
        return POV_E_IO;
    }
    if (b->len) fwrite(b->p, 1, b->len, f);
    if (fclose(f) != 0) {
        snprintf(err, errlen, "cannot write the povray log '%.400s': %s", path, strerror(errno));
        return POV_E_IO;
    }
    return POV_OK;
}

int pov_render_ex(const struct pov_render_opts *o, const char *pov_path, unsigned w, unsigned h,
                  const char *out_png, struct pov_times *t, char *err, size_t errlen)
{
    struct pov_render_opts def = pov_render_opts_default();
    if (!o) o = &def;
    struct pov_times scratch;
    if (!t) t = &scratch;
    memset(t, 0, sizeof *t);
    if (!pov_path || !*pov_path || !out_png || !*out_png) {
        snprintf(err, errlen, "pov render: no %s", !pov_path || !*pov_path ? "scene file" : "output file");
        return POV_E_ARG;
    }
    if (w < 1 || w > IMAGE_MAX_DIM || h < 1 || h > IMAGE_MAX_DIM) {
        snprintf(err, errlen, "pov render: image size %ux%u is out of range (1..%u each)", w, h, IMAGE_MAX_DIM);
        return POV_E_ARG;
    }
    if (o->quality > 11 || o->threads > 512) {
        snprintf(err, errlen, "pov render: quality %u (0..11) or threads %u (1..512) out of range", o->quality,
                 o->threads);
        return POV_E_ARG;
    }
    size_t olen = strlen(out_png);
    if (olen < 5 || strcasecmp(out_png + olen - 4, ".png")) {
        snprintf(err, errlen, "pov render: the output '%.400s' must be a .png file", out_png);
        return POV_E_ARG;
    }
    /* povray splits its options at white space and treats quotes and ';' specially. */
    if (strpbrk(pov_path, " \t\n\"';") || strpbrk(out_png, " \t\n\"';")) {
        snprintf(err, errlen, "pov render: the path '%.400s' has a space, quote or ';', which povray's "
                 "option syntax cannot carry", strpbrk(pov_path, " \t\n\"';") ? pov_path : out_png);
        return POV_E_ARG;
    }
    if (access(pov_path, R_OK) != 0) {
        snprintf(err, errlen, "cannot read the scene '%.400s': %s", pov_path, strerror(errno));
        return POV_E_IO;
    }
    struct stat st;
    if (stat(out_png, &st) == 0 && S_ISDIR(st.st_mode)) {
        snprintf(err, errlen, "cannot write '%.400s': it is a directory", out_png);
        return POV_E_IO;
    }
    if (outpath_dir_writable(out_png, err, errlen)) return POV_E_IO;

    /* The image goes to DIR/.tm3pov-XXXXXX.png first (povray keeps a .png name as it is). */
    char tmp[4200];
    const char *slash = strrchr(out_png, '/');
    int dl = slash ? (int)(slash - out_png + 1) : 0;
    if (snprintf(tmp, sizeof tmp, "%.*s.tm3pov-XXXXXX.png", dl, out_png) >= (int)sizeof tmp) {
        snprintf(err, errlen, "pov render: the output path is too long");
        return POV_E_ARG;
    }
    int tfd = mkstemps(tmp, 4);
    if (tfd < 0) {
        snprintf(err, errlen, "cannot write '%.400s': %s", out_png, strerror(errno));
        return POV_E_IO;
    }
    close(tfd);

    const char *prog = o->povray ? o->povray : getenv("TM3_POVRAY");
    if (!prog || !*prog) prog = "povray";
    char a_in[4200], a_out[4300], a_w[32], a_h[32], a_q[16], a_wt[16];
    snprintf(a_in, sizeof a_in, "+I%s", pov_path);
    snprintf(a_out, sizeof a_out, "+O%s", tmp);
    snprintf(a_w, sizeof a_w, "+W%u", w);
    snprintf(a_h, sizeof a_h, "+H%u", h);
    snprintf(a_q, sizeof a_q, "+Q%u", o->quality);
    snprintf(a_wt, sizeof a_wt, "+WT%u", o->threads ? o->threads : 1);
    char *argv[] = {(char *)prog, a_in, a_out, a_w, a_h, a_q, "-A", a_wt, "-D", "-V", "+FN", "File_Gamma=1.0",
                    NULL};

    int timeout_ms = o->timeout_ms > 0 ? o->timeout_ms : POV_DEFAULT_TIMEOUT_MS;
    struct outbuf out = {0};
    pid_t pid;
    int fd, status = 0;
    struct rusage ru;
    memset(&ru, 0, sizeof ru);
    double t0 = now_s();
    int rc = spawn(prog, argv, &pid, &fd, err, errlen);
    if (rc == POV_OK) {
        rc = collect(pid, fd, t0 + timeout_ms / 1000.0, &out, &status, &ru, err, errlen);
        t->wall_s = now_s() - t0;
        t->user_s = ru.ru_utime.tv_sec + ru.ru_utime.tv_usec / 1e6;
        t->sys_s = ru.ru_stime.tv_sec + ru.ru_stime.tv_usec / 1e6;
        pov_parse_stats(out.p ? out.p : "", t);
        if (o->log_path) {
            char e[512];
            int lrc = save_log(o->log_path, &out, e, sizeof e);
            if (rc == POV_OK && lrc) {
                snprintf(err, errlen, "%s", e);
                rc = lrc;
            }
        }
        if (rc == POV_E_TIMEOUT) {
            snprintf(err, errlen, "povray did not finish '%.300s' within %.3g s and was killed", pov_path,
                     timeout_ms / 1000.0);
        } else if (rc == POV_OK) {
            char lines[1024];
            error_lines(out.p ? out.p : "", lines, sizeof lines);
            if (WIFSIGNALED(status)) {
                snprintf(err, errlen, "povray was killed by signal %d rendering '%.300s'%s%.600s",
                         WTERMSIG(status), pov_path, *lines ? ": " : "", lines);
                rc = POV_E_RUN;
            } else if (WEXITSTATUS(status) != 0 || strstr(out.p ? out.p : "", "Render failed")) {
                snprintf(err, errlen, "povray failed on '%.300s' (exit status %d)%s%.600s", pov_path,
                         WEXITSTATUS(status), *lines ? ": " : "", *lines ? lines : "");
                rc = POV_E_RUN;
            } else if (!t->have_trace) {
                snprintf(err, errlen, "povray exited without reporting a trace time for '%.300s'%s%.600s",
                         pov_path, *lines ? ": " : "", lines);
                rc = POV_E_RUN;
            }
        }
    }
    free(out.p);
    if (rc == POV_OK) {
        /* The image must be there and of the size asked for. */
        uint32_t iw = 0, ih = 0;
        uint8_t *rgb = NULL;
        char e[512];
        if (image_read_rgb(tmp, &iw, &ih, &rgb, e, sizeof e) != IMAGE_OK) {
            snprintf(err, errlen, "povray's image of '%.300s' cannot be read: %s", pov_path, e);
            rc = POV_E_IMAGE;
        } else if (iw != w || ih != h) {
            snprintf(err, errlen, "povray wrote a %ux%u image of '%.300s'; %ux%u was asked for", iw, ih, pov_path,
                     w, h);
            rc = POV_E_IMAGE;
        }
        free(rgb);
    }
    if (rc == POV_OK && rename(tmp, out_png) != 0) {
        snprintf(err, errlen, "cannot write '%.400s': %s", out_png, strerror(errno));
        rc = POV_E_IO;
    }
    if (rc != POV_OK) unlink(tmp);
    return rc;
}

int pov_render(const char *pov_path, unsigned w, unsigned h, const char *out_png, struct pov_times *t, char *err,
               size_t errlen)
{
    return pov_render_ex(NULL, pov_path, w, h, out_png, t, err, errlen);
}

/* ---- masks ------------------------------------------------------------------------------ */

double pov_mask_disagreement(const uint8_t *rgb, const uint32_t *ids, size_t n)
{
    if (!rgb || !ids || n == 0) return 0;
    size_t bad = 0;
    for (size_t i = 0; i < n; i++) bad += pov_pixel_hit(rgb + 3 * i) != (ids[i] != REFTRACE_MISS);
    return (double)bad / (double)n;
}

void pov_mask_compare(const uint8_t *rgb, const uint32_t *ids, uint32_t w, uint32_t h, struct pov_mask_stats *s)
{
    memset(s, 0, sizeof *s);
    if (!rgb || !ids) return;
    s->pixels = (size_t)w * h;
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            size_t i = (size_t)y * w + x;
            int ph = pov_pixel_hit(rgb + 3 * i), rh = ids[i] != REFTRACE_MISS;
            s->pov_hits += ph;
            s->ref_hits += rh;
            if (ph == rh) continue;
            s->disagree++;
            if (ph) s->pov_only++;
            else s->ref_only++;
            int edge = 0;
            for (int dy = -1; dy <= 1 && !edge; dy++)
                for (int dx = -1; dx <= 1 && !edge; dx++) {
                    int64_t nx = (int64_t)x + dx, ny = (int64_t)y + dy;
                    if (nx < 0 || ny < 0 || nx >= w || ny >= h) continue;
                    edge = (ids[(size_t)ny * w + (size_t)nx] != REFTRACE_MISS) != rh;
                }
            if (!edge) s->off_edge++;
        }
}

int pov_silhouette_compare(const struct mesh *m, const struct render_view *v, const struct reftrace *rt,
                           const char *pov_path, const char *png_path, const struct pov_render_opts *opts,
                           struct pov_silhouette *out, char *err, size_t errlen)
{
    if (!m || !v || !pov_path || !png_path || !out) {
        snprintf(err, errlen, "pov silhouette: NULL argument");
        return POV_E_ARG;
    }
    memset(out, 0, sizeof *out);
    struct pov_export_opts eo = pov_export_opts_default();
    eo.silhouette = 1;
    int rc = pov_export_file(pov_path, m, v, &eo, err, errlen);
    if (rc) return rc;
    if ((rc = pov_render_ex(opts, pov_path, v->width, v->height, png_path, &out->times, err, errlen))) return rc;
    uint32_t w = 0, h = 0;
    uint8_t *rgb = NULL;
    char e[512];
    if (image_read_rgb(png_path, &w, &h, &rgb, e, sizeof e) != IMAGE_OK) {
        snprintf(err, errlen, "%s", e);
        return POV_E_IMAGE;
    }
    struct reftrace *own = NULL;
    size_t n = (size_t)w * h;
    uint32_t *ids = malloc(sizeof *ids * n);
    if (!ids) {
        free(rgb);
        snprintf(err, errlen, "out of memory for %ux%u ids", w, h);
        return POV_E_NOMEM;
    }
    if (!rt) {
        if (reftrace_build(m, &own, e, sizeof e) != REFTRACE_OK) {
            snprintf(err, errlen, "reference tracer: %s", e);
            rc = POV_E_MESH;
        }
        rt = own;
    }
    if (rc == POV_OK && reftrace_view(rt, v, ids, e, sizeof e) != REFTRACE_OK) {
        snprintf(err, errlen, "reference tracer: %s", e);
        rc = POV_E_ARG;
    }
    if (rc == POV_OK) {
        pov_mask_compare(rgb, ids, w, h, &out->mask);
        out->disagreement = n ? (double)out->mask.disagree / (double)n : 0;
    }
    reftrace_free(own);
    free(ids);
    free(rgb);
    return rc;
}
