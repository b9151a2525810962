/*
 * trace.c - format dispatch, filter specs and trace sessions (the raw sink is read
 * by trace_raw.c; see trace.h).  A session's sink is an unnamed file: O_TMPFILE beside the
 * output (same file system, no size limit but the disk's), or a memfd where the
 * file system has no O_TMPFILE; either way nothing is left behind by a crash.
 */
#include "trace.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- writing ------------------------------------------------------------------------------ */

enum trace_format trace_format_of(const char *path)
{
    const char *dot = path ? strrchr(path, '.') : NULL, *slash = path ? strrchr(path, '/') : NULL;
    if (!dot || (slash && dot < slash)) return TRACE_FMT_AUTO;
    if (!strcasecmp(dot, ".pcap")) return TRACE_FMT_PCAP;
    if (!strcasecmp(dot, ".vcd")) return TRACE_FMT_VCD;
    if (!strcasecmp(dot, ".json")) return TRACE_FMT_JSON;
    if (!strcasecmp(dot, ".tm3trace")) return TRACE_FMT_RAW;
    return TRACE_FMT_AUTO;
}

/* The directory part of path into dir ("." if none). */
static int dir_of(const char *path, char *dir, size_t len)
{
    const char *slash = strrchr(path, '/');
    if (!slash) return snprintf(dir, len, ".") < (int)len ? 0 : -1;
    size_t n = slash == path ? 1 : (size_t)(slash - path);
    if (n >= len) return -1;
    memcpy(dir, path, n);
    dir[n] = 0;
    return 0;
}

int trace_path_check(const char *path, char *err, size_t errlen)
{
    if (!path || !*path) {
        snprintf(err, errlen, "no trace file name");
        return -1;
    }
    if (strlen(path) >= PATH_MAX - 32) {
        snprintf(err, errlen, "trace file name too long");
        return -1;
    }
    if (trace_format_of(path) == TRACE_FMT_AUTO) {
        snprintf(err, errlen, "trace file '%s': unknown format (use .pcap, .vcd, .json or .tm3trace)", path);
        return -1;
    }
    struct stat st;
    if (stat(path, &st) == 0 && !S_ISREG(st.st_mode)) {
        snprintf(err, errlen, "cannot write trace '%s': it exists and is not a regular file", path);
        return -1;
    }
    char dir[PATH_MAX];
    if (dir_of(path, dir, sizeof dir) != 0 || stat(dir, &st) != 0 || !S_ISDIR(st.st_mode) ||
        access(dir, W_OK | X_OK) != 0) {
        snprintf(err, errlen, "cannot write trace '%s': directory %s is missing or not writable", path, dir);
        return -1;
    }
    return 0;
}

/* Copy the raw sink as it is. */
static int write_raw(const struct trace_raw *t, FILE *out, char *err, size_t errlen)
{
    if (fwrite(t->map, 1, t->map_len, out) != t->map_len) {
        snprintf(err, errlen, "write: %s", strerror(errno));
        return -1;
    }
    return 0;
}

int trace_write(const struct trace_raw *t, enum trace_format f, const char *path, char *err, size_t errlen)
{
    if (f == TRACE_FMT_AUTO) f = trace_format_of(path);
    if (f == TRACE_FMT_AUTO) {
        snprintf(err, errlen, "trace file '%s': unknown format (use .pcap, .vcd, .json or .tm3trace)", path);
        return -1;
    }
    char tmp[PATH_MAX + 32];
    if ((size_t)snprintf(tmp, sizeof tmp, "%s.tmpXXXXXX", path) >= sizeof tmp) {
        snprintf(err, errlen, "trace file name too long");
        return -1;
    }
    int fd = mkstemp(tmp);
    if (fd < 0) {
        snprintf(err, errlen, "cannot create a file beside '%s': %s", path, strerror(errno));
        return -1;
    }
    fchmod(fd, 0644);
    FILE *out = fdopen(fd, "w");
    if (!out) {
        close(fd);
        unlink(tmp);
        snprintf(err, errlen, "fdopen: %s", strerror(errno));
        return -1;
    }
    char why[512] = "";
    int rc = f == TRACE_FMT_PCAP ? trace_write_pcap(t, out, why, sizeof why)
           : f == TRACE_FMT_VCD  ? trace_write_vcd(t, out, why, sizeof why)
           : f == TRACE_FMT_JSON ? trace_write_json(t, out, why, sizeof why)
                                 : write_raw(t, out, why, sizeof why);
    if (fflush(out) != 0 && !rc) {
        rc = -1;
        snprintf(why, sizeof why, "%s", strerror(errno));
    }
    if (fclose(out) != 0 && !rc) {
        rc = -1;
        snprintf(why, sizeof why, "%s", strerror(errno));
    }
    if (!rc && rename(tmp, path) != 0) {
        rc = -1;
        snprintf(why, sizeof why, "rename: %s", strerror(errno));
    }
    if (rc) {
        unlink(tmp);
        snprintf(err, errlen, "cannot write trace '%s': %s", path, why);
    }
    return rc;
}

/* ---- filter specs ---------------------------------------------------------------------------- */

/* An unsigned number (decimal or 0x hex) spanning exactly [s, e). */
static int parse_u64(const char *s, const char *e, uint64_t *v)
{
    char buf[32];
    size_t n = (size_t)(e - s);
    if (n == 0 || n >= sizeof buf || *s == '-' || *s == '+') return -1;
    memcpy(buf, s, n);
    buf[n] = 0;
    char *end;
    errno = 0;
    unsigned long long x = strtoull(buf, &end, 0);
    if (errno || *end) return -1;
    *v = x;
    return 0;
}

/* One list element of a filter key; 0 or -1. */
static int parse_elem(struct tm3_trace_filter *f, const char *key, const char *s, const char *e)
{
    uint64_t v;
    if (!strcmp(key, "links")) {
        if (e - s == 4 && !strncmp(s, "host", 4)) {
            f->links |= TM3_TRACE_HOST_BIT;
            return 0;
        }
        if (e - s != 3 || s[0] < '0' || s[0] > '3' || s[1] != '>' || s[2] < '0' || s[2] > '3' || s[0] == s[2])
            return -1;
        f->links |= 1u << TM3_TRACE_LINK_ID((unsigned)(s[0] - '0'), (unsigned)(s[2] - '0'));
        return 0;
    }
    if (parse_u64(s, e, &v)) return -1;
    if (!strcmp(key, "chips")) {
        if (v >= TM3_NUM_CHIPS) return -1;
        f->chips |= 1u << v;
    } else if (!strcmp(key, "kinds")) {
        if (v > 0xffff || f->nkinds >= TM3_TRACE_MAX_KINDS) return -1;
        f->kinds[f->nkinds++] = (uint16_t)v;
    } else if (!strcmp(key, "from")) {
        f->cycle_from = v;
    } else if (!strcmp(key, "to")) {
        if (v == 0) return -1;
        f->cycle_to = v;
    } else if (!strcmp(key, "ring")) {
        if (v == 0) return -1;
        f->ring_cycles = v;
    } else if (!strcmp(key, "snap")) {
        if (v == 0 || v > TM3_TRACE_DATA_MAX) return -1;
        f->snap_bytes = (uint32_t)v;
    } else {
        return -1;
    }
    return 0;
}

int trace_opts_parse(struct trace_opts *o, const char *spec, char *err, size_t errlen)
{
    struct tm3_trace_filter f = o->filter;
    const char *p = spec ? spec : "";
    while (*p) {
        const char *item_end = strchr(p, ',');
        if (!item_end) item_end = p + strlen(p);
        const char *eq = memchr(p, '=', (size_t)(item_end - p));
        char key[16];
        if (!eq || eq == p || (size_t)(eq - p) >= sizeof key) goto bad;
        memcpy(key, p, (size_t)(eq - p));
        key[eq - p] = 0;
        for (const char *s = eq + 1; s <= item_end;) {
            const char *e = memchr(s, '+', (size_t)(item_end - s));
            if (!e) e = item_end;
            if (parse_elem(&f, key, s, e)) goto bad;
            s = e + 1;
        }
        p = *item_end ? item_end + 1 : item_end;
        continue;
    bad:
        snprintf(err, errlen, "trace filter '%.*s': expected links=S>D+host, chips=N+N, from=N, to=N, "
                 "kinds=K+K (at most 8), ring=N, snap=1..128", (int)(item_end - p), p);
        return -1;
    }
    if (tm3drv_trace_filter_check(&f, err, errlen)) return -1;
    o->filter = f;
    return 0;
}

/* ---- sessions ------------------------------------------------------------------------------------ */

struct trace_session {
    tm3drv *d;
    int sink;
    enum trace_format format;
    char path[PATH_MAX];
};

/* An unnamed read-write file for the board to write: beside the output, else a memfd. */
static int sink_open(const char *path)
{
    char dir[PATH_MAX];
    int fd = -1;
    if (dir_of(path, dir, sizeof dir) == 0) fd = open(dir, O_TMPFILE | O_RDWR | O_CLOEXEC, 0600);
    if (fd < 0) fd = memfd_create("tm3-trace", MFD_CLOEXEC);
    return fd;
}

struct trace_session *trace_session_begin(tm3drv *d, const char *path, const struct trace_opts *o, char *err,
                                          size_t errlen)
{
    struct trace_opts all = {0};
    if (!o) o = &all;
    if (trace_path_check(path, err, errlen)) return NULL;
    struct trace_session *s = calloc(1, sizeof *s);
    if (!s) {
        snprintf(err, errlen, "out of memory");
        return NULL;
    }
    s->d = d;
    s->format = o->format ? o->format : trace_format_of(path);
    snprintf(s->path, sizeof s->path, "%s", path);
    s->sink = sink_open(path);
    if (s->sink < 0) {
        snprintf(err, errlen, "cannot make a trace sink: %s", strerror(errno));
        free(s);
        return NULL;
    }
    if (tm3drv_trace_start(d, s->sink, &o->filter) != 0) {
        snprintf(err, errlen, "%s", tm3drv_errmsg(d));
        close(s->sink);
        free(s);
        return NULL;
    }
    return s;
}

int trace_session_end(struct trace_session *s, struct tm3_trace_status *st, char *err, size_t errlen)
{
    if (!s) return 0;
    char stop_err[300] = "";
    struct tm3_trace_status fin;
    int rc = tm3drv_trace_stop(s->d, &fin);
    if (rc) snprintf(stop_err, sizeof stop_err, "%s", tm3drv_errmsg(s->d));
    else if (st) *st = fin;
    struct trace_raw t;
    char why[512];
    int wrc = trace_raw_load(&t, s->sink, why, sizeof why);
    if (!wrc) {
        wrc = trace_write(&t, s->format, s->path, why, sizeof why);
        trace_raw_free(&t);
    }
    close(s->sink);
    free(s);
    if (rc) {
        snprintf(err, errlen, "stopping the trace: %s%s", stop_err, wrc ? "" : " (what the board wrote is saved)");
        return -1;
    }
    if (wrc) {
        snprintf(err, errlen, "%s", why);
        return -1;
    }
    return 0;
}
