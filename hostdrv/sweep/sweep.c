/*
 * sweep.c - the parts of a design-space sweep (issue 18) that `tm3 sweep` and the
 * MPI `tm3-sweep` share: reading and expanding a JSON plan (jansson, which reports
 * a syntax error's line and column), the option table a plan may name, checking an
 * earlier RESULTS.jsonl for --resume, running points as child processes (each
 * `tm3 render` starts its own embedded board; each child is a process group of its
 * own so a timeout or Ctrl-C takes its board and chips with it), building each run's
 * JSON line, and the progress display.  Plan format: docs/sweep.md.
 */
#include "sweep.h"

#include <errno.h>
#include <fcntl.h>
#include <jansson.h>
#include <limits.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

extern char **environ;

#define EXIT_USAGE 2
#define MAX_JOBS 256u
#define ERROR_TEXT_MAX 400

volatile sig_atomic_t sweep_stop;

/* ---- small helpers ------------------------------------------------------------------ */

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

static void sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&ts, NULL);
}

__attribute__((format(printf, 3, 4)))
static int seterr(char *err, size_t n, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, n, fmt, ap);
    va_end(ap);
    return -1;
}

static uint64_t fnv1a64(const char *s)
{
    uint64_t h = 0xcbf29ce484222325ull;
    for (; *s; s++) h = (h ^ (unsigned char)*s) * 0x100000001b3ull;
    return h;
}

static char *xstrdup(const char *s)
{
    char *d = strdup(s);
    if (!d) {
        fputs("tm3 sweep: out of memory\n", stderr);
        exit(1);
    }
    return d;
}

static void *xrealloc(void *p, size_t n)
{
    void *q = realloc(p, n ? n : 1);
    if (!q) {
        fputs("tm3 sweep: out of memory\n", stderr);
        exit(1);
    }
    return q;
}

/* A growing string. */
struct buf {
    char *s;
    size_t len, cap;
};

static void buf_add(struct buf *b, const char *s, size_t n)
{
    if (b->len + n + 1 > b->cap) {
        b->cap = (b->len + n + 1) * 2;
        b->s = xrealloc(b->s, b->cap);
    }
    memcpy(b->s + b->len, s, n);
    b->len += n;
    b->s[b->len] = 0;
}

static void buf_str(struct buf *b, const char *s) { buf_add(b, s, strlen(s)); }

/* Append s quoted for a POSIX shell when it needs it. */
static void buf_shell(struct buf *b, const char *s)
{
    int plain = *s != 0;
    for (const char *p = s; *p; p++)
        if (!strchr("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_./,:=+@%", *p)) plain = 0;
    if (plain) {
        buf_str(b, s);
        return;
    }
    buf_str(b, "'");
    for (const char *p = s; *p; p++) {
        if (*p == '\'') buf_str(b, "'\\''");
        else buf_add(b, p, 1);
    }
    buf_str(b, "'");
}

/* An index from strings to positions (open addressing over fnv1a64). */
struct strset {
    const char **keys;
    size_t *vals;
    size_t cap;
};

static void strset_init(struct strset *s, size_t n)
{
    s->cap = 16;
    while (s->cap < 2 * n + 16) s->cap *= 2;
    s->keys = calloc(s->cap, sizeof *s->keys);
    s->vals = calloc(s->cap, sizeof *s->vals);
    if (!s->keys || !s->vals) {
        fputs("tm3 sweep: out of memory\n", stderr);
        exit(1);
    }
}

/* The slot of key: where it is, or the empty one where it would go. */
static size_t strset_slot(const struct strset *s, const char *key)
{
    size_t i = (size_t)fnv1a64(key) & (s->cap - 1);
    while (s->keys[i] && strcmp(s->keys[i], key)) i = (i + 1) & (s->cap - 1);
    return i;
}

static void strset_free(struct strset *s)
{
    free(s->keys);
    free(s->vals);
}

/* ---- the options a plan may name ------------------------------------------------------ */

enum { OPT_VALUE, OPT_FLAG };
struct optdef {
    const char *name;
    int kind;
};
/* In the order a point's command line lists them (its identity does not depend on
 * the order of the plan's keys). */
static const struct optdef render_opts[] = {
    {"width", OPT_VALUE},       {"height", OPT_VALUE},      {"camera", OPT_VALUE},   {"hierarchy", OPT_VALUE},
    {"traversal", OPT_VALUE},   {"controllers", OPT_VALUE}, {"profile", OPT_VALUE},  {"fidelity", OPT_VALUE},
    {"dir-bits", OPT_VALUE},    {"div-bits", OPT_VALUE},    {"tile-rows", OPT_VALUE}, {"link-latency", OPT_VALUE},
    {"quantum", OPT_VALUE},     {"trace", OPT_VALUE},       {"trace-filter", OPT_VALUE}, {"no-reference", OPT_FLAG},
    {"leaf-target", OPT_VALUE}, {"watertight", OPT_FLAG},   {"method", OPT_VALUE},   {"rounding", OPT_VALUE},
    {"placement", OPT_VALUE},
};
static const char *const render_reserved[] = {"stats", "quiet", "progress", "help", "list-profiles"};
static const struct optdef pov_opts[] = {
    {"width", OPT_VALUE}, {"height", OPT_VALUE}, {"camera", OPT_VALUE}, {"quality", OPT_VALUE},
    {"silhouette", OPT_FLAG}, {"flat", OPT_FLAG},
};
static const char *const pov_reserved[] = {"render", "json", "quiet", "help"};
/* Keys of a point that are not options of the command. */
static const char *const point_keys[] = {"command", "scene", "size", "image", "tag"};

#define COUNT(a) (sizeof(a) / sizeof((a)[0]))

int sweep_option_known(const char *cmd, const char *name)
{
    int pov = !strcmp(cmd, "export-pov");
    const struct optdef *t = pov ? pov_opts : render_opts;
    size_t n = pov ? COUNT(pov_opts) : COUNT(render_opts);
    for (size_t i = 0; i < n; i++)
        if (!strcmp(t[i].name, name)) return 1;
    const char *const *r = pov ? pov_reserved : render_reserved;
    size_t nr = pov ? COUNT(pov_reserved) : COUNT(render_reserved);
    for (size_t i = 0; i < nr; i++)
        if (!strcmp(r[i], name)) return 2;
    return 0;
}

/* ---- plan expansion --------------------------------------------------------------------- */

/* A value as a command-line argument: a non-empty string or an integer. */
static int value_text(json_t *v, char *out, size_t n)
{
    if (json_is_string(v) && json_string_length(v) > 0 && !memchr(json_string_value(v), 0, json_string_length(v))) {
        snprintf(out, n, "%s", json_string_value(v));
        return strlen(json_string_value(v)) < n ? 0 : -1;
    }
    if (json_is_integer(v)) {
        snprintf(out, n, "%" JSON_INTEGER_FORMAT, json_integer_value(v));
        return 0;
    }
    return -1;
}

/* Check one expanded point (where names it in messages) and fill pt; 0 or -1. */
static int point_build(json_t *o, const char *where, const char *sweep, struct sweep_point *pt, char *err, size_t n)
{
    memset(pt, 0, sizeof *pt);
    const char *cmd = "render";
    json_t *c = json_object_get(o, "command");
    if (c) {
        if (!json_is_string(c) || (strcmp(json_string_value(c), "render") && strcmp(json_string_value(c), "export-pov")))
            return seterr(err, n, "%s: \"command\": expected \"render\" or \"export-pov\"", where);
        cmd = json_string_value(c);
    }
    int pov = !strcmp(cmd, "export-pov");
    json_t *scene = json_object_get(o, "scene");
    if (!scene) return seterr(err, n, "%s: no \"scene\" (a built-in scene name or a mesh file)", where);
    if (!json_is_string(scene) || !json_string_length(scene) || json_string_value(scene)[0] == '-' ||
        strlen(json_string_value(scene)) != json_string_length(scene))
        return seterr(err, n, "%s: \"scene\": expected a scene name or file (a string not starting with '-')", where);
    const char *key;
    json_t *v;
    char text[4096];
    json_object_foreach(o, key, v) {
        int point_key = 0;
        for (size_t i = 0; i < COUNT(point_keys); i++) point_key |= !strcmp(key, point_keys[i]);
        if (point_key) continue;
        int k = sweep_option_known(cmd, key);
        if (k == 2) return seterr(err, n, "%s: \"%s\": the sweep sets --%s itself", where, key, key);
        if (k == 0) return seterr(err, n, "%s: \"%s\" is not an option of tm3 %s", where, key, cmd);
    }
    json_t *size = json_object_get(o, "size");
    if (size) {
        if (!json_is_integer(size) || json_integer_value(size) < 1 || json_integer_value(size) > 16384)
            return seterr(err, n, "%s: \"size\": expected an integer in 1..16384 (pixels, width = height)", where);
        if (json_object_get(o, "width") || json_object_get(o, "height"))
            return seterr(err, n, "%s: \"size\" and \"width\"/\"height\" both given", where);
    }
    json_t *tag = json_object_get(o, "tag");
    char tagtext[256] = "";
    if (tag && value_text(tag, tagtext, sizeof tagtext))
        return seterr(err, n, "%s: \"tag\": expected a short string or an integer", where);
    json_t *image = json_object_get(o, "image");
    const char *ext = NULL;
    if (image && !json_is_false(image)) {
        if (json_is_true(image)) ext = "png";
        else if (json_is_string(image)) ext = json_string_value(image);
        static const char *const ok[] = {"png", "tif", "tiff", "exr"};
        int good = 0;
        for (size_t i = 0; ext && i < (pov ? 1u : COUNT(ok)); i++) good |= !strcmp(ext, ok[i]);
        if (!good)
            return seterr(err, n, "%s: \"image\": expected true or %s", where,
                          pov ? "\"png\" (povray writes PNG)" : "\"png\", \"tif\", \"tiff\" or \"exr\"");
    }

    /* the command line, options in table order */
    const char **args = NULL;
    size_t na = 0;
#define ADD(s) (args = xrealloc(args, (na + 2) * sizeof *args), args[na++] = xstrdup(s), args[na] = NULL)
    ADD(cmd);
    ADD(json_string_value(scene));
    if (size) {
        snprintf(text, sizeof text, "%" JSON_INTEGER_FORMAT, json_integer_value(size));
        ADD("-W");
        ADD(text);
        ADD("-H");
        ADD(text);
    }
    const struct optdef *t = pov ? pov_opts : render_opts;
    size_t nt = pov ? COUNT(pov_opts) : COUNT(render_opts);
    int bad = 0;
    for (size_t i = 0; i < nt && !bad; i++) {
        v = json_object_get(o, t[i].name);
        if (!v) continue;
        char flag[64];
        snprintf(flag, sizeof flag, "--%s", t[i].name);
        if (t[i].kind == OPT_FLAG) {
            if (!json_is_boolean(v)) {
                seterr(err, n, "%s: \"%s\": a flag takes true or false", where, t[i].name);
                bad = 1;
            } else if (json_is_true(v)) {
                ADD(flag);
            }
        } else if (value_text(v, text, sizeof text)) {
            seterr(err, n, "%s: \"%s\": expected a non-empty string or an integer", where, t[i].name);
            bad = 1;
        } else {
            ADD(flag);
            ADD(text);
        }
    }
#undef ADD
    struct buf k = {0};
    buf_str(&k, "tm3");
    for (size_t i = 0; i < na; i++) {
        buf_str(&k, " ");
        buf_shell(&k, args[i]);
    }
    if (tag) {
        buf_str(&k, "  # tag ");
        buf_shell(&k, tagtext);
    }
    pt->args = (char **)args;
    pt->key = k.s;
    pt->image_ext = ext ? xstrdup(ext) : NULL;
    pt->export_pov = pov;
    pt->point_json = json_dumps(o, JSON_COMPACT);
    pt->sweep = xstrdup(sweep);
    if (!pt->point_json) {
        fputs("tm3 sweep: out of memory\n", stderr);
        exit(1);
    }
    if (bad) return -1;
    return 0;
}

static void point_free(struct sweep_point *pt)
{
    for (size_t i = 0; pt->args && pt->args[i]; i++) free(pt->args[i]);
    free(pt->args);
    free(pt->key);
    free(pt->image_ext);
    free(pt->point_json);
    free(pt->sweep);
}

void sweep_plan_free(struct sweep_plan *p)
{
    for (size_t i = 0; i < p->n; i++) point_free(&p->pts[i]);
    free(p->pts);
    memset(p, 0, sizeof *p);
}

/* Copy src's keys into dst; a key dst has already is an error (what names src). */
static int merge(json_t *dst, json_t *src, const char *where, const char *what, char *err, size_t n)
{
    const char *key;
    json_t *v;
    json_object_foreach(src, key, v) {
        if (json_object_get(dst, key))
            return seterr(err, n, "%s: \"%s\" is given twice (in \"set\", a run or %s)", where, key, what);
        json_object_set(dst, key, v);
    }
    return 0;
}

struct expand {
    struct sweep_plan *p;
    struct strset seen;
    const char *name;
    char *err;
    size_t errlen;
};

/* Add one complete point to the plan (dropping a repeat of an earlier command). */
static int add_point(struct expand *x, json_t *o, const char *where, const char *sweep)
{
    if (x->p->n >= SWEEP_MAX_POINTS)
        return seterr(x->err, x->errlen, "%s: %s: the plan expands to more than %u points", x->name, where,
                      SWEEP_MAX_POINTS);
    struct sweep_point pt;
    char msg[600];
    if (point_build(o, where, sweep, &pt, msg, sizeof msg)) {
        point_free(&pt);
        return seterr(x->err, x->errlen, "%s: %s", x->name, msg);
    }
    size_t s = strset_slot(&x->seen, pt.key);
    if (x->seen.keys[s]) {
        x->p->duplicates++;
        point_free(&pt);
        return 0;
    }
    x->p->pts = xrealloc(x->p->pts, (x->p->n + 1) * sizeof *x->p->pts);
    x->p->pts[x->p->n] = pt;
    x->seen.keys[s] = x->p->pts[x->p->n].key;
    x->p->n++;
    /* the keys are the points' own strings, which do not move when pts grows */
    if (2 * x->p->n + 16 > x->seen.cap) {
        strset_free(&x->seen);
        strset_init(&x->seen, 2 * x->p->n);
        for (size_t i = 0; i < x->p->n; i++) x->seen.keys[strset_slot(&x->seen, x->p->pts[i].key)] = x->p->pts[i].key;
    }
    return 0;
}

/* Expand base crossed with axes[ai..] (names/values arrays) into points. */
static int cross(struct expand *x, json_t *base, const char **names, json_t **vals, size_t nax, size_t ai,
                 const char *where, const char *sweep)
{
    if (ai == nax) return add_point(x, base, where, sweep);
    for (size_t i = 0; i < json_array_size(vals[ai]); i++) {
        char w[512];
        snprintf(w, sizeof w, "%s.axes.%s[%zu]", where, names[ai], i);
        json_t *v = json_array_get(vals[ai], i);
        if (json_is_object(v) || json_is_array(v) || json_is_null(v))
            return seterr(x->err, x->errlen, "%s: %s: expected a string, an integer or true/false", x->name, w);
        if (json_object_get(base, names[ai]))
            return seterr(x->err, x->errlen, "%s: %s: \"%s\" is given twice (in an axis and in \"set\" or a run)",
                          x->name, w, names[ai]);
        json_t *o = json_copy(base);
        json_object_set(o, names[ai], v);
        int rc = cross(x, o, names, vals, nax, ai + 1, ai + 1 == nax ? w : where, sweep);
        json_decref(o);
        if (rc) return rc;
    }
    return 0;
}

static int keys_only(json_t *o, const char *const *allowed, size_t n, const char *where, struct expand *x)
{
    const char *key;
    json_t *v;
    json_object_foreach(o, key, v) {
        int ok = 0;
        for (size_t i = 0; i < n; i++) ok |= !strcmp(key, allowed[i]);
        if (!ok) return seterr(x->err, x->errlen, "%s: %s: unknown key \"%s\"", x->name, where, key);
    }
    return 0;
}

/* One entry of "sweeps". */
static int expand_sweep(struct expand *x, json_t *s, size_t si)
{
    char where[512];
    snprintf(where, sizeof where, "sweeps[%zu]", si);
    if (!json_is_object(s)) return seterr(x->err, x->errlen, "%s: %s: expected an object", x->name, where);
    static const char *const allowed[] = {"name", "about", "figures", "set", "axes", "runs"};
    if (keys_only(s, allowed, COUNT(allowed), where, x)) return -1;
    json_t *name = json_object_get(s, "name");
    if (!json_is_string(name) || !json_string_length(name))
        return seterr(x->err, x->errlen, "%s: %s: needs a \"name\" (a string)", x->name, where);
    json_t *about = json_object_get(s, "about"), *figs = json_object_get(s, "figures");
    if (about && !json_is_string(about))
        return seterr(x->err, x->errlen, "%s: %s.about: expected a string", x->name, where);
    if (figs && !json_is_array(figs))
        return seterr(x->err, x->errlen, "%s: %s.figures: expected an array of strings", x->name, where);
    for (size_t i = 0; figs && i < json_array_size(figs); i++)
        if (!json_is_string(json_array_get(figs, i)))
            return seterr(x->err, x->errlen, "%s: %s.figures[%zu]: expected a string", x->name, where, i);
    json_t *set = json_object_get(s, "set"), *axes = json_object_get(s, "axes"), *runs = json_object_get(s, "runs");
    if (set && !json_is_object(set)) return seterr(x->err, x->errlen, "%s: %s.set: expected an object", x->name, where);
    if (axes && !json_is_object(axes))
        return seterr(x->err, x->errlen, "%s: %s.axes: expected an object of arrays", x->name, where);
    if (runs && !json_is_array(runs))
        return seterr(x->err, x->errlen, "%s: %s.runs: expected an array of objects", x->name, where);
    size_t nax = axes ? json_object_size(axes) : 0;
    const char *names[64];
    json_t *vals[64];
    if (nax > 64) return seterr(x->err, x->errlen, "%s: %s.axes: more than 64 axes", x->name, where);
    size_t k = 0;
    const char *key;
    json_t *v;
    if (axes) json_object_foreach(axes, key, v) {
            if (!json_is_array(v) || !json_array_size(v))
                return seterr(x->err, x->errlen, "%s: %s.axes.%s: expected a non-empty array of values", x->name,
                              where, key);
            names[k] = key;
            vals[k++] = v;
        }
    size_t nruns = runs ? json_array_size(runs) : 1;
    if (runs && !nruns) return seterr(x->err, x->errlen, "%s: %s.runs: empty", x->name, where);
    /* refuse an explosion before expanding it */
    size_t total = nruns;
    for (size_t a = 0; a < nax && total <= SWEEP_MAX_POINTS; a++) total *= json_array_size(vals[a]);
    if (total > SWEEP_MAX_POINTS - x->p->n)
        return seterr(x->err, x->errlen, "%s: %s: the plan expands to more than %u points", x->name, where,
                      SWEEP_MAX_POINTS);
    for (size_t r = 0; r < nruns; r++) {
        char w[600];
        if (runs) snprintf(w, sizeof w, "%s.runs[%zu]", where, r);
        else snprintf(w, sizeof w, "%s", where);
        json_t *base = json_object();
        int rc = 0;
        if (set) rc = merge(base, set, w, "an axis", x->err, x->errlen);
        if (!rc && runs) {
            json_t *run = json_array_get(runs, r);
            if (!json_is_object(run)) rc = seterr(x->err, x->errlen, "%s: expected an object", w);
            else rc = merge(base, run, w, "an axis", x->err, x->errlen);
        }
        if (rc) {
            char msg[700];
            snprintf(msg, sizeof msg, "%s", x->err);
            seterr(x->err, x->errlen, "%s: %s", x->name, msg);
        } else {
            rc = cross(x, base, names, vals, nax, 0, w, json_string_value(name));
        }
        json_decref(base);
        if (rc) return rc;
    }
    return 0;
}

int sweep_plan_parse(const char *text, size_t len, const char *name, struct sweep_plan *p, char *err, size_t errlen)
{
    memset(p, 0, sizeof *p);
    json_error_t je;
    json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &je);
    if (!root)
        return seterr(err, errlen, "%s:%d:%d: not a JSON plan: %s", name, je.line, je.column, je.text);
    struct expand x = {.p = p, .name = name, .err = err, .errlen = errlen};
    strset_init(&x.seen, 64);
    int rc = -1;
    static const char *const allowed[] = {"tm3_sweep", "description", "sweeps", "runs"};
    json_t *ver = json_object_get(root, "tm3_sweep");
    json_t *sweeps = json_object_get(root, "sweeps"), *runs = json_object_get(root, "runs");
    if (!json_is_object(root)) {
        seterr(err, errlen, "%s: a plan is a JSON object (docs/sweep.md)", name);
    } else if (keys_only(root, allowed, COUNT(allowed), "top level", &x)) {
    } else if (!json_is_integer(ver) || json_integer_value(ver) != 1) {
        seterr(err, errlen, "%s: \"tm3_sweep\": expected 1 (the plan format's version)", name);
    } else if (json_object_get(root, "description") && !json_is_string(json_object_get(root, "description"))) {
        seterr(err, errlen, "%s: \"description\": expected a string", name);
    } else if ((sweeps && !json_is_array(sweeps)) || (runs && !json_is_array(runs))) {
        seterr(err, errlen, "%s: \"%s\": expected an array", name, sweeps && !json_is_array(sweeps) ? "sweeps" : "runs");
    } else {
        rc = 0;
        for (size_t i = 0; !rc && sweeps && i < json_array_size(sweeps); i++)
            rc = expand_sweep(&x, json_array_get(sweeps, i), i);
        for (size_t i = 0; !rc && runs && i < json_array_size(runs); i++) {
            char w[64];
            snprintf(w, sizeof w, "runs[%zu]", i);
            json_t *o = json_array_get(runs, i);
            if (!json_is_object(o)) rc = seterr(err, errlen, "%s: %s: expected an object", name, w);
            else rc = add_point(&x, o, w, "runs");
        }
        if (!rc && !p->n) rc = seterr(err, errlen, "%s: the plan has no points (no \"sweeps\" or \"runs\")", name);
    }
    strset_free(&x.seen);
    json_decref(root);
    if (rc) sweep_plan_free(p);
    return rc;
}

/* ---- command line ----------------------------------------------------------------------- */

const char sweep_help_text[] =
    "usage: tm3 sweep PLAN.json [-o RESULTS.jsonl] [-j N] [--resume | --overwrite]\n"
    "                 [-d DIR] [--timeout SEC] [--tm3 PATH] [--list] [--quiet]\n"
    "       mpirun -n K tm3-sweep PLAN.json [the same options]\n"
    "\n"
    "Run every point of a design-space plan, each as its own `tm3 render` (or `tm3\n"
    "export-pov`) process on its own embedded board, and write one JSON line per run:\n"
    "the point, the command, its exit status and error, the render's --stats JSON\n"
    "(export-pov: its --json), the files it wrote, the host, wall and CPU seconds.\n"
    "A plan names axes (scene, size and any tm3 render option) and their values, or\n"
    "lists runs; docs/sweep.md describes the format.  A run that fails is recorded\n"
    "with its error and the sweep goes on.\n"
    "\n"
    "options:\n"
    "  -o FILE          the results, JSON lines (default: PLAN's name with .jsonl,\n"
    "                   in the current directory)\n"
    "  -j, --jobs N     runs at once, 1..256 (default 1); under MPI, per rank\n"
    "  --resume         keep FILE's records and run only the points without an ok\n"
    "                   record (failed points are run again; readers take a point's\n"
    "                   last line); a cut-off last line is dropped\n"
    "  --overwrite      start FILE afresh (without --resume or --overwrite an\n"
    "                   existing non-empty FILE is refused)\n"
    "  -d, --files DIR  where runs write images and .pov files (default: FILE\n"
    "                   without .jsonl, plus .files); under MPI on several hosts\n"
    "                   it must be a shared directory\n"
    "  --timeout SEC    kill a run (its board and chips) after SEC seconds and record\n"
    "                   it as failed (default: no limit)\n"
    "  --tm3 PATH       the tm3 tool the runs use (default: tm3 sweep's own binary;\n"
    "                   for tm3-sweep, the tm3 beside it)\n"
    "  --list           print each point's command, one per line, and exit\n"
    "  --quiet          no progress on stderr\n"
    "  -h, --help       this text\n"
    "\n"
    "Progress on stderr: done/total, failures and an ETA, redrawn on a terminal,\n"
    "else one line per finished run.  Ctrl-C (SIGINT/SIGTERM) kills the running\n"
    "boards; their points are not recorded, and --resume runs them.\n"
    "Under MPI (tm3-sweep) rank 0 reads the plan, hands points out one at a time to\n"
    "whichever rank has a free slot (its own included) and writes FILE.\n"
    "exit status: 0 every run ok, 1 some run failed (see FILE) or the sweep was\n"
    "stopped, 2 usage or plan error\n";

__attribute__((format(printf, 2, 3)))
static int usage(const char *prog, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "%s: ", prog);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, "\n(see %s --help)\n", prog);
    return EXIT_USAGE;
}

int sweep_parse_args(int argc, char **argv, const char *prog, struct sweep_opts *o)
{
    memset(o, 0, sizeof *o);
    o->jobs = 1;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "-h") || !strcmp(a, "--help")) return -1;
        if (!strcmp(a, "-o") || !strcmp(a, "-d") || !strcmp(a, "--files") || !strcmp(a, "--tm3")) {
            if (!v || !*v) return usage(prog, "%s needs a %s", a, strcmp(a, "--tm3") ? "path" : "tm3 binary");
            if (a[1] == 'o') o->out = v;
            else if (!strcmp(a, "--tm3")) o->tm3 = v;
            else o->files = v;
            i++;
        } else if (!strcmp(a, "-j") || !strcmp(a, "--jobs")) {
            char *end;
            errno = 0;
            long n = v ? strtol(v, &end, 10) : 0;
            if (!v || !*v || *end || errno || n < 1 || n > (long)MAX_JOBS)
                return usage(prog, "%s '%s': expected an integer in 1..%u", a, v ? v : "", MAX_JOBS);
            o->jobs = (unsigned)n;
            i++;
        } else if (!strcmp(a, "--timeout")) {
            char *end;
            errno = 0;
            double s = v ? strtod(v, &end) : -1;
            if (!v || !*v || *end || errno || !(s >= 0 && s <= 1e6))
                return usage(prog, "--timeout '%s': expected seconds in 0..1000000 (0 = no limit)", v ? v : "");
            o->timeout_s = s;
            i++;
        } else if (!strcmp(a, "--resume")) {
            o->resume = 1;
        } else if (!strcmp(a, "--overwrite")) {
            o->overwrite = 1;
        } else if (!strcmp(a, "--list")) {
            o->list = 1;
        } else if (!strcmp(a, "--quiet") || !strcmp(a, "-q")) {
            o->quiet = 1;
        } else if (a[0] == '-' && a[1]) {
            return usage(prog, "unknown option '%s'", a);
        } else if (o->plan) {
            return usage(prog, "more than one plan given ('%s' and '%s')", o->plan, a);
        } else {
            o->plan = a;
        }
    }
    if (!o->plan) return usage(prog, "no PLAN.json given");
    if (o->resume && o->overwrite) return usage(prog, "--resume and --overwrite exclude each other");
    if (!o->out) {
        const char *base = strrchr(o->plan, '/');
        base = base ? base + 1 : o->plan;
        size_t n = strlen(base);
        if (n > 5 && !strcmp(base + n - 5, ".json")) n -= 5;
        static char out[PATH_MAX];
        snprintf(out, sizeof out, "%.*s.jsonl", (int)(n < 4000 ? n : 4000), base);
        o->out = out;
    }
    if (o->files == NULL) {
        static char files[PATH_MAX];
        size_t n = strlen(o->out);
        if (n > 6 && !strcmp(o->out + n - 6, ".jsonl")) n -= 6;
        snprintf(files, sizeof files, "%.*s.files", (int)(n < 4000 ? n : 4000), o->out);
        o->files = files;
    }
    return 0;
}

char *sweep_read_file(const char *path, size_t *len, char *err, size_t errlen)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        seterr(err, errlen, "%s: %s", path, strerror(errno));
        return NULL;
    }
    struct buf b = {0};
    char chunk[65536];
    size_t n;
    while ((n = fread(chunk, 1, sizeof chunk, f)) > 0) {
        if (b.len + n > (64u << 20)) {
            fclose(f);
            free(b.s);
            seterr(err, errlen, "%s: larger than 64 MiB", path);
            return NULL;
        }
        buf_add(&b, chunk, n);
    }
    int bad = ferror(f);
    fclose(f);
    if (bad) {
        free(b.s);
        seterr(err, errlen, "%s: read error", path);
        return NULL;
    }
    if (!b.s) buf_add(&b, "", 0);
    *len = b.len;
    return b.s;
}

int sweep_files_dir(const struct sweep_opts *o, char *dir, size_t dirlen, char *err, size_t errlen)
{
    if (strlen(o->files) >= dirlen) return seterr(err, errlen, "%s: path too long", o->files);
    snprintf(dir, dirlen, "%s", o->files);
    if (mkdir(dir, 0777) && errno != EEXIST) return seterr(err, errlen, "%s: %s", dir, strerror(errno));
    struct stat st;
    if (stat(dir, &st) || !S_ISDIR(st.st_mode)) return seterr(err, errlen, "%s: not a directory", dir);
    return 0;
}

/* ---- the results file --------------------------------------------------------------------- */

void *sweep_results_open(const struct sweep_opts *o, const struct sweep_plan *p, unsigned char *done,
                         size_t *n_done, char *err, size_t errlen)
{
    *n_done = 0;
    struct stat st;
    int exists = stat(o->out, &st) == 0;
    if (exists && S_ISDIR(st.st_mode)) {
        seterr(err, errlen, "%s: is a directory", o->out);
        return NULL;
    }
    if (!o->resume) {
        if (exists && st.st_size > 0 && !o->overwrite) {
            seterr(err, errlen, "%s exists (%lld bytes): --resume continues it, --overwrite starts it afresh",
                   o->out, (long long)st.st_size);
            return NULL;
        }
        FILE *f = fopen(o->out, "w");
        if (!f) seterr(err, errlen, "%s: %s", o->out, strerror(errno));
        return f;
    }
    FILE *f = fopen(o->out, exists ? "r+" : "w+");
    if (!f) {
        seterr(err, errlen, "%s: %s", o->out, strerror(errno));
        return NULL;
    }
    struct strset idx;
    strset_init(&idx, p->n);
    for (size_t i = 0; i < p->n; i++) {
        size_t s = strset_slot(&idx, p->pts[i].key);
        idx.keys[s] = p->pts[i].key;
        idx.vals[s] = i;
    }
    char *line = NULL;
    size_t cap = 0, lineno = 0, foreign = 0;
    ssize_t n;
    off_t good = 0;
    int rc = 0;
    while ((n = getline(&line, &cap, f)) > 0) {
        lineno++;
        if (line[n - 1] != '\n') {
            fprintf(stderr, "tm3 sweep: warning: %s:%zu: the last line is cut off (a sweep killed while writing it?); "
                    "dropped, its point is run again\n", o->out, lineno);
            break;
        }
        json_error_t je;
        json_t *r = json_loadb(line, (size_t)n - 1, 0, &je);
        json_t *cmd = r ? json_object_get(r, "command") : NULL, *ok = r ? json_object_get(r, "ok") : NULL;
        if (!r) {
            rc = seterr(err, errlen, "%s:%zu: not a JSON record (column %d: %s); not a tm3 sweep results file?",
                        o->out, lineno, je.column, je.text);
        } else if (!json_is_object(r) || !json_is_string(cmd) || !json_is_boolean(ok)) {
            rc = seterr(err, errlen, "%s:%zu: not a sweep record (needs \"command\" and \"ok\")", o->out, lineno);
        } else {
            size_t s = strset_slot(&idx, json_string_value(cmd));
            if (!idx.keys[s]) foreign++;
            else if (json_is_true(ok) && !done[idx.vals[s]]) {
                done[idx.vals[s]] = 1;
                (*n_done)++;
            }
        }
        json_decref(r);
        if (rc) break;
        good += n;
    }
    free(line);
    strset_free(&idx);
    if (!rc && ferror(f)) rc = seterr(err, errlen, "%s: read error", o->out);
    if (!rc && (fflush(f) || ftruncate(fileno(f), good) || fseeko(f, good, SEEK_SET)))
        rc = seterr(err, errlen, "%s: %s", o->out, strerror(errno));
    if (rc) {
        fclose(f);
        return NULL;
    }
    if (foreign)
        fprintf(stderr, "tm3 sweep: %s: %zu record(s) are not points of this plan (kept)\n", o->out, foreign);
    return f;
}

int sweep_results_write(void *fp, const char *line)
{
    FILE *f = fp;
    if (fputs(line, f) < 0 || fputc('\n', f) < 0 || fflush(f)) return -1;
    return 0;
}

/* ---- running points -------------------------------------------------------------------------- */

struct slot {
    pid_t pid; /* 0 = free */
    size_t index;
    const struct sweep_point *pt;
    double t0, started; /* monotonic, and the Unix time at the start */
    double load1;       /* the 1-minute load average at the start (-1 unknown) */
    int timed_out;
    char dir[PATH_MAX];
    char image[PATH_MAX], pov[PATH_MAX];
    char *spawn_error; /* the run could not start: finished at once with this */
};

struct sweep_runner {
    struct slot *slots;
    unsigned n;
    char *tm3, *files;
    char tmp[PATH_MAX / 2];
    double timeout_s;
    int rank;
    char host[256];
    unsigned seq;
};

struct sweep_runner *sweep_runner_new(unsigned slots, const char *tm3, const char *files, double timeout_s, int rank)
{
    struct sweep_runner *r = calloc(1, sizeof *r);
    if (!r) return NULL;
    r->slots = calloc(slots, sizeof *r->slots);
    const char *td = getenv("TMPDIR");
    snprintf(r->tmp, sizeof r->tmp, "%s/tm3-sweep-XXXXXX", td && *td ? td : "/tmp");
    if (!r->slots || !mkdtemp(r->tmp)) {
        free(r->slots);
        free(r);
        return NULL;
    }
    r->n = slots;
    r->tm3 = xstrdup(tm3);
    r->files = xstrdup(files);
    r->timeout_s = timeout_s;
    r->rank = rank;
    if (gethostname(r->host, sizeof r->host - 1)) snprintf(r->host, sizeof r->host, "?");
    return r;
}

unsigned sweep_runner_running(const struct sweep_runner *r)
{
    unsigned k = 0;
    for (unsigned i = 0; i < r->n; i++) k += r->slots[i].pid != 0 || r->slots[i].spawn_error != NULL;
    return k;
}

unsigned sweep_runner_free_slots(const struct sweep_runner *r) { return r->n - sweep_runner_running(r); }

/* The file name a point's outputs get: scene, size and a hash of its command. */
static void out_name(const struct sweep_runner *r, const struct sweep_point *pt, const char *ext, char *out, size_t n)
{
    const char *s = strrchr(pt->args[1], '/');
    s = s ? s + 1 : pt->args[1];
    char base[48];
    size_t k = 0;
    for (; *s && k < sizeof base - 1; s++) base[k++] = strchr("._-", *s) || (*s >= '0' && *s <= '9') ||
                                                      ((*s | 32) >= 'a' && (*s | 32) <= 'z') ? *s : '_';
    base[k] = 0;
    snprintf(out, n, "%s/%s-%016llx.%s", r->files, base, (unsigned long long)fnv1a64(pt->key), ext);
}

void sweep_runner_start(struct sweep_runner *r, const struct sweep_point *pt, size_t index)
{
    struct slot *s = NULL;
    for (unsigned i = 0; i < r->n && !s; i++)
        if (!r->slots[i].pid && !r->slots[i].spawn_error) s = &r->slots[i];
    if (!s) return;
    memset(s, 0, sizeof *s);
    s->index = index;
    s->pt = pt;
    s->t0 = now_s();
    struct timespec rt;
    clock_gettime(CLOCK_REALTIME, &rt);
    s->started = (double)rt.tv_sec + rt.tv_nsec / 1e9;
    if (getloadavg(&s->load1, 1) != 1) s->load1 = -1;
    snprintf(s->dir, sizeof s->dir, "%s/run%u", r->tmp, r->seq++);
    char stats[PATH_MAX + 16], outp[PATH_MAX + 16], errp[PATH_MAX + 16];
    snprintf(stats, sizeof stats, "%s/stats.json", s->dir);
    snprintf(outp, sizeof outp, "%s/stdout", s->dir);
    snprintf(errp, sizeof errp, "%s/stderr", s->dir);
    if (mkdir(s->dir, 0700)) {
        char m[PATH_MAX + 64];
        snprintf(m, sizeof m, "cannot make %s: %s", s->dir, strerror(errno));
        s->spawn_error = xstrdup(m);
        return;
    }
    size_t na = 0;
    while (pt->args[na]) na++;
    char **argv = calloc(na + 8, sizeof *argv);
    if (!argv) {
        s->spawn_error = xstrdup("out of memory");
        return;
    }
    size_t k = 0;
    argv[k++] = r->tm3;
    for (size_t i = 0; i < na; i++) argv[k++] = pt->args[i];
    if (pt->export_pov) {
        out_name(r, pt, "pov", s->pov, sizeof s->pov);
        argv[k++] = "-o";
        argv[k++] = s->pov;
        if (pt->image_ext) {
            out_name(r, pt, "png", s->image, sizeof s->image);
            argv[k++] = "--render";
            argv[k++] = s->image;
        }
        argv[k++] = "--json";
    } else {
        argv[k++] = "--stats";
        argv[k++] = stats;
        argv[k++] = "--quiet";
        if (pt->image_ext) {
            out_name(r, pt, pt->image_ext, s->image, sizeof s->image);
            argv[k++] = "-o";
            argv[k++] = s->image;
        }
    }
    argv[k] = NULL;
    posix_spawn_file_actions_t fa;
    posix_spawnattr_t at;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_addopen(&fa, 1, outp, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    posix_spawn_file_actions_addopen(&fa, 2, errp, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    posix_spawnattr_init(&at);
    sigset_t none, def;
    sigemptyset(&none);
    sigemptyset(&def);
    sigaddset(&def, SIGINT);
    sigaddset(&def, SIGTERM);
    sigaddset(&def, SIGPIPE);
    posix_spawnattr_setsigmask(&at, &none);
    posix_spawnattr_setsigdefault(&at, &def);
    posix_spawnattr_setpgroup(&at, 0);
    posix_spawnattr_setflags(&at, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    pid_t pid;
    int e = posix_spawn(&pid, r->tm3, &fa, &at, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    posix_spawnattr_destroy(&at);
    free(argv);
    if (e) {
        char m[PATH_MAX + 64];
        snprintf(m, sizeof m, "cannot run %s: %s", r->tm3, strerror(e));
        s->spawn_error = xstrdup(m);
        return;
    }
    s->pid = pid;
}

/* The first non-empty line of a file, at most ERROR_TEXT_MAX bytes, or NULL. */
static char *first_line(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) return NULL;
    char buf[ERROR_TEXT_MAX + 1];
    char *res = NULL;
    while (fgets(buf, sizeof buf, f)) {
        size_t n = strcspn(buf, "\r\n");
        buf[n] = 0;
        if (n) {
            res = xstrdup(buf);
            break;
        }
    }
    fclose(f);
    return res;
}

/* Remove a run's scratch directory and what is in it. */
static void rm_run_dir(const char *dir)
{
    static const char *const names[] = {"stats.json", "stdout", "stderr"};
    for (size_t i = 0; i < COUNT(names); i++) {
        char p[PATH_MAX + 16];
        snprintf(p, sizeof p, "%s/%s", dir, names[i]);
        unlink(p);
    }
    rmdir(dir);
}

/* The JSON line of a finished run. */
static char *record(struct sweep_runner *r, struct slot *s, int status, const struct rusage *ru)
{
    double wall = now_s() - s->t0;
    json_error_t je;
    json_t *rec = json_object();
    json_t *pt = json_loads(s->pt->point_json, 0, &je);
    json_object_set_new(rec, "point", pt ? pt : json_null());
    json_object_set_new(rec, "sweep", json_string(s->pt->sweep));
    json_object_set_new(rec, "command", json_string(s->pt->key));
    char *error = NULL;
    int code = -1, ok = 0;
    if (s->spawn_error) {
        error = s->spawn_error;
        s->spawn_error = NULL;
    } else if (WIFSIGNALED(status)) {
        code = 128 + WTERMSIG(status);
        char m[128];
        if (s->timed_out) snprintf(m, sizeof m, "timed out after %g s (killed)", r->timeout_s);
        else snprintf(m, sizeof m, "killed by signal %d (%s)", WTERMSIG(status), strsignal(WTERMSIG(status)));
        error = xstrdup(m);
    } else {
        code = WEXITSTATUS(status);
        char p[PATH_MAX + 16];
        if (code != 0) {
            snprintf(p, sizeof p, "%s/stderr", s->dir);
            error = first_line(p);
            if (!error) {
                char m[64];
                snprintf(m, sizeof m, "exit status %d", code);
                error = xstrdup(m);
            }
        } else {
            const char *what = s->pt->export_pov ? "stdout" : "stats.json";
            snprintf(p, sizeof p, "%s/%s", s->dir, what);
            json_t *res = json_load_file(p, 0, &je);
            if (!json_is_object(res)) {
                char m[400];
                snprintf(m, sizeof m, "the run's %s is not a JSON object: %s", s->pt->export_pov ? "--json output" : "--stats file",
                         res ? "another JSON value" : je.text);
                error = xstrdup(m);
                json_decref(res);
            } else {
                json_object_set_new(rec, s->pt->export_pov ? "result" : "stats", res);
                ok = 1;
            }
        }
    }
    json_object_set_new(rec, "ok", json_boolean(ok));
    json_object_set_new(rec, "status", json_integer(code));
    json_object_set_new(rec, "error", error ? json_string(error) : json_null());
    if (error && !json_is_string(json_object_get(rec, "error")))
        json_object_set_new(rec, "error", json_string("(the error text is not UTF-8)"));
    free(error);
    if (s->image[0] || s->pov[0]) {
        json_t *files = json_object();
        if (s->image[0]) json_object_set_new(files, "image", json_string(s->image));
        if (s->pov[0]) json_object_set_new(files, "pov", json_string(s->pov));
        json_object_set_new(rec, "files", files);
    }
    json_object_set_new(rec, "host", json_string(r->host));
    if (r->rank >= 0) json_object_set_new(rec, "rank", json_integer(r->rank));
    json_object_set_new(rec, "started", json_real(s->started));
    if (s->load1 >= 0) json_object_set_new(rec, "load1", json_real(s->load1));
    json_object_set_new(rec, "wall_s", json_real(wall));
    if (ru) {
        double cpu = (double)ru->ru_utime.tv_sec + ru->ru_utime.tv_usec / 1e6 + (double)ru->ru_stime.tv_sec +
                     ru->ru_stime.tv_usec / 1e6;
        json_object_set_new(rec, "cpu_s", json_real(cpu));
        json_object_set_new(rec, "csw", json_integer((json_int_t)(ru->ru_nvcsw + ru->ru_nivcsw)));
    }
    char *line = json_dumps(rec, JSON_COMPACT | JSON_REAL_PRECISION(15));
    json_decref(rec);
    if (!line) {
        fputs("tm3 sweep: out of memory\n", stderr);
        exit(1);
    }
    rm_run_dir(s->dir);
    return line;
}

int sweep_runner_poll(struct sweep_runner *r, int wait_ms, size_t *index, char **line)
{
    double until = now_s() + wait_ms / 1000.0;
    for (;;) {
        for (unsigned i = 0; i < r->n; i++) {
            struct slot *s = &r->slots[i];
            if (s->spawn_error) {
                *index = s->index;
                *line = record(r, s, 0, NULL);
                memset(s, 0, sizeof *s);
                return 1;
            }
            if (!s->pid) continue;
            int st;
            struct rusage ru;
            pid_t w = wait4(s->pid, &st, WNOHANG, &ru);
            if (w == s->pid) {
                kill(-s->pid, SIGKILL); /* whatever of its group outlived it (nothing, normally) */
                *index = s->index;
                *line = record(r, s, st, &ru);
                memset(s, 0, sizeof *s);
                return 1;
            }
            if (r->timeout_s > 0 && !s->timed_out && now_s() - s->t0 > r->timeout_s) {
                s->timed_out = 1;
                kill(-s->pid, SIGKILL);
            }
        }
        if (now_s() >= until || sweep_stop) return 0;
        sleep_ms(2);
    }
}

void sweep_runner_kill_all(struct sweep_runner *r)
{
    for (unsigned i = 0; i < r->n; i++) {
        struct slot *s = &r->slots[i];
        if (s->pid) {
            kill(-s->pid, SIGKILL);
            while (waitpid(s->pid, NULL, 0) < 0 && errno == EINTR) {
            }
            rm_run_dir(s->dir);
        }
        free(s->spawn_error);
        memset(s, 0, sizeof *s);
    }
}

void sweep_runner_free(struct sweep_runner *r)
{
    if (!r) return;
    sweep_runner_kill_all(r);
    rmdir(r->tmp);
    free(r->slots);
    free(r->tm3);
    free(r->files);
    free(r);
}

/* ---- progress ----------------------------------------------------------------------------------- */

struct sweep_progress {
    size_t total, already, done, failed;
    double t0, drawn; /* start, and when the status line was last drawn */
    int tty, quiet;
};

static void hms(double s, char *out, size_t n)
{
    long t = (long)(s + 0.5);
    if (t >= 3600) snprintf(out, n, "%ld:%02ld:%02ld", t / 3600, t / 60 % 60, t % 60);
    else snprintf(out, n, "%ld:%02ld", t / 60, t % 60);
}

struct sweep_progress *sweep_progress_new(size_t total, size_t already, int quiet, int force_line)
{
    struct sweep_progress *g = calloc(1, sizeof *g);
    if (!g) return NULL;
    g->total = total;
    g->already = already;
    g->t0 = now_s();
    g->quiet = quiet;
    g->tty = !force_line && isatty(2);
    if (!quiet && already)
        fprintf(stderr, "tm3 sweep: %zu of %zu points already done (--resume); %zu to run\n", already, total,
                total - already);
    return g;
}

/* The terminal's status line: done/total, failures, running, elapsed, ETA. */
static void status_line(struct sweep_progress *g, unsigned running)
{
    double el = now_s() - g->t0;
    size_t left = g->total - g->already - g->done, d = g->already + g->done;
    char e[32], eta[32];
    hms(el, e, sizeof e);
    if (!left) snprintf(eta, sizeof eta, "0:00");
    else if (g->done) hms(el / (double)g->done * (double)left, eta, sizeof eta);
    else snprintf(eta, sizeof eta, "?");
    fprintf(stderr, "\r\033[Ksweep: %zu/%zu (%.0f %%), %zu failed, %u running, %s elapsed, ETA %s", d, g->total,
            100.0 * (double)d / (double)g->total, g->failed, running, e, eta);
    fflush(stderr);
    g->drawn = now_s();
}

void sweep_progress_tick(struct sweep_progress *g, unsigned running)
{
    if (!g->quiet && g->tty && now_s() - g->drawn >= 1.0) status_line(g, running);
}

void sweep_progress_done(struct sweep_progress *g, const char *line, unsigned running)
{
    json_t *r = json_loads(line, 0, NULL);
    int ok = r && json_is_true(json_object_get(r, "ok"));
    const char *cmd = r ? json_string_value(json_object_get(r, "command")) : NULL;
    const char *error = r ? json_string_value(json_object_get(r, "error")) : NULL;
    double wall = r ? json_number_value(json_object_get(r, "wall_s")) : 0;
    g->done++;
    g->failed += !ok;
    if (!g->quiet) {
        double el = now_s() - g->t0;
        size_t left = g->total - g->already - g->done;
        char eta[32];
        hms(g->done ? el / (double)g->done * (double)left : 0, eta, sizeof eta);
        size_t d = g->already + g->done;
        if (g->tty) {
            if (!ok) fprintf(stderr, "\r\033[Kfailed: %s: %s\n", cmd ? cmd : "?", error ? error : "?");
            status_line(g, running);
        } else {
            fprintf(stderr, "sweep: [%zu/%zu] %s %.1f s %s%s%s; ETA %s\n", d, g->total, ok ? "ok" : "FAILED", wall,
                    cmd ? cmd : "?", ok ? "" : ": ", ok ? "" : (error ? error : "?"), left ? eta : "0:00");
        }
        fflush(stderr);
    }
    json_decref(r);
}

size_t sweep_progress_end(struct sweep_progress *g, const char *out)
{
    size_t failed = g->failed;
    if (!g->quiet) {
        char e[32];
        hms(now_s() - g->t0, e, sizeof e);
        fprintf(stderr, "%stm3 sweep: %zu run(s) in %s (%.1f s), %zu failed%s; results in %s\n",
                g->tty && g->done ? "\r\033[K" : "", g->done, e, now_s() - g->t0, failed,
                g->already ? " (the rest were done before)" : "", out);
    }
    free(g);
    return failed;
}

/* ---- signals ------------------------------------------------------------------------------------- */

static void on_signal(int sig)
{
    (void)sig;
    sweep_stop = 1;
}

void sweep_signals_install(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
}
