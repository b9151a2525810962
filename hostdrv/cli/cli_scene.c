/*
 * cli_scene.c - the scene, camera and option parsing the `tm3` commands share
 * (cli_scene.h).
 */
#include "cli_scene.h"
#include "cli.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

int cli_parse_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out)
{
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (!*s || *s == '-' || *s == '+' || *end || errno || v < lo || v > hi) return -1;
    *out = (uint32_t)v;
    return 0;
}

int cli_rounding_option(const char *o, const char *v, int *watertight, int *takes, char *why, size_t whylen)
{
    if (!strcmp(o, "--watertight")) {
        *watertight = 1;
        *takes = 0;
        return 1;
    }
    if (strcmp(o, "--rounding")) return 0;
    if (!v || (strcmp(v, "crack-free") && strcmp(v, "per-triangle"))) {
        snprintf(why, whylen, "--rounding '%s': expected crack-free or per-triangle", v ? v : "");
        return -1;
    }
    *watertight = !strcmp(v, "crack-free");
    *takes = 1;
    return 1;
}

const char *cli_rounding_name(int watertight)
{
    return watertight ? "crack-free" : "per-triangle";
}

int cli_common_option(const char *o, const char *v, uint32_t *width, uint32_t *height, const char **camera, char *why,
                      size_t whylen)
{
    if (!strcmp(o, "-h") || !strcmp(o, "--help")) return CLI_OPT_HELP;
    if (!strcmp(o, "--camera")) {
        struct cli_camera c;
        const char *bad;
        if (!v) {
            snprintf(why, whylen, "--camera needs EYE:LOOK[:FOV[:UP]]");
            return -1;
        }
        if (cli_parse_camera(v, &c, &bad)) {
            snprintf(why, whylen, "--camera '%s': %s", v, bad);
            return -1;
        }
        *camera = v;
        return 1;
    }
    if (strcmp(o, "-W") && strcmp(o, "--width") && strcmp(o, "-H") && strcmp(o, "--height")) return 0;
    int w = o[1] == 'W' || o[2] == 'w';
    if (!v) {
        snprintf(why, whylen, "%s needs a number of pixels", o);
        return -1;
    }
    if (cli_parse_u32(v, 1, TM3_IMAGE_MAX_DIM, w ? width : height)) {
        snprintf(why, whylen, "%s '%s': the image %s must be an integer in 1..%u", o, v, w ? "width" : "height",
                 TM3_IMAGE_MAX_DIM);
        return -1;
    }
    return 1;
}

/* The reason a camera was refused when it is more than its syntax (cli_parse_camera's *why). */
static char camera_why[128];

/* "x,y,z" (exactly three finite numbers) from *s up to its end or the next ':'.
 * A component that reads as a number but is not finite (nan, inf, 1e999) gets
 * its own reason in *why, naming the vector and the component. */
static int parse_vec(const char **s, double v[3], const char *name, const char **why)
{
    const char *p = *s;
    for (int i = 0; i < 3; i++) {
        char *end;
        errno = 0;
        v[i] = strtod(p, &end);
        if (end != p && !isfinite(v[i])) {
            snprintf(camera_why, sizeof camera_why, "%s's %c component '%.*s' is not a finite number", name,
                     "xyz"[i], (int)(end - p > 32 ? 32 : end - p), p);
            *why = camera_why;
            return -1;
        }
        if (end == p || errno) return -1;
        p = end;
        if (i < 2) {
            if (*p != ',') return -1;
            p++;
        }
    }
    if (*p && *p != ':') return -1;
    *s = p;
    return 0;
}

int cli_parse_camera(const char *s, struct cli_camera *c, const char **why)
{
    memset(c, 0, sizeof *c);
    *why = "expected EYE:LOOK[:FOV[:UP]] with EYE, LOOK and UP as x,y,z";
    if (parse_vec(&s, c->eye, "EYE", why) || *s++ != ':' || parse_vec(&s, c->look, "LOOK", why)) return -1;
    if (*s == ':') {
        s++;
        char *end;
        errno = 0;
        c->fov = strtod(s, &end);
        if (end != s && !isfinite(c->fov)) {
            snprintf(camera_why, sizeof camera_why, "FOV '%.*s' is not a finite number",
                     (int)(end - s > 32 ? 32 : end - s), s);
            *why = camera_why;
            return -1;
        }
        if (end == s || errno) return -1;
        if (!(c->fov > 0 && c->fov < 180)) {
            *why = "the field of view must be between 0 and 180 degrees";
            return -1;
        }
        c->have_fov = 1;
        s = end;
        if (*s == ':') {
            s++;
            if (parse_vec(&s, c->up, "UP", why)) return -1;
            c->have_up = 1;
        }
    }
    if (*s) return -1;
    if (c->eye[0] == c->look[0] && c->eye[1] == c->look[1] && c->eye[2] == c->look[2]) {
        *why = "the eye and the look-at point are the same";
        return -1;
    }
    if (c->have_up && c->up[0] == 0 && c->up[1] == 0 && c->up[2] == 0) {
        *why = "the up vector is zero";
        return -1;
    }
    return 0;
}

int cli_load_scene_warned(const char *tool, const char *s, struct mesh *m, struct scene_camera *cam, int *builtin,
                          struct mesh_report *rep, char *err, size_t errlen)
{
    if (cli_load_scene(s, m, cam, builtin, err, errlen) != 0) return -1;
    mesh_report(m, rep);
    char prefix[600];
    snprintf(prefix, sizeof prefix, "%s: %s", tool, s);
    mesh_report_warn(rep, m->ntris, prefix, stderr);
    return 0;
}

int cli_load_scene(const char *s, struct mesh *m, struct scene_camera *cam, int *builtin, char *err,
                   size_t errlen)
{
    *builtin = 0;
    for (size_t i = 0; i < scene_count(); i++)
        if (!strcmp(s, scene_name(i))) *builtin = 1;
    if (*builtin) return scene_build(s, m, cam, err, errlen) ? -1 : 0;
    char why[512];
    int rc = mesh_load(s, m, why, sizeof why);
    if (rc == MESH_OK) return 0;
    if (rc == MESH_E_OPEN && !strchr(s, '/') && !strchr(s, '.')) {
        char names[256] = "";
        for (size_t i = 0; i < scene_count(); i++)
            snprintf(names + strlen(names), sizeof names - strlen(names), "%s%s", i ? ", " : "", scene_name(i));
        snprintf(err, errlen, "'%s' is neither a built-in scene (%s) nor a readable file: %s", s, names, why);
    } else {
        snprintf(err, errlen, "%s", why);
    }
    return -1;
}

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static void cross3(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}
static void unit3(double v[3])
{
    double n = sqrt(dot3(v, v));
    for (int i = 0; i < 3; i++) v[i] /= n;
}

/* The automatic camera of a mesh file: +y up, looking at the bounding box's centre
 * from the front right, above, just far enough back (fov) that all eight corners
 * are in view, with a 5 % margin. */
static void frame_bounds(const double lo[3], const double hi[3], double fov, struct render_view *v)
{
    double c[3], f[3] = {-0.5, -0.4, -0.75}, up[3] = {0, 1, 0}, r[3], u[3];
    for (int i = 0; i < 3; i++) c[i] = (lo[i] + hi[i]) / 2;
    unit3(f);
    cross3(f, up, r);
    unit3(r);
    cross3(r, f, u);
    double ty = tan(fov * M_PI / 360.0), tx = ty * v->width / v->height, dist = 0;
    for (int k = 0; k < 8; k++) {
        double p[3] = {k & 1 ? hi[0] : lo[0], k & 2 ? hi[1] : lo[1], k & 4 ? hi[2] : lo[2]}, q[3];
        for (int i = 0; i < 3; i++) q[i] = p[i] - c[i];
        double x = fabs(dot3(q, r)), y = fabs(dot3(q, u)), z = dot3(q, f);
        /* corner depth dist + z must see x within tx and y within ty */
        double need = fmax(x / tx, y / ty) - z;
        if (need > dist) dist = need;
    }
    dist *= 1.05;
    if (!(dist > 0)) dist = 1;
    for (int i = 0; i < 3; i++) {
        v->look_at[i] = c[i];
        v->eye[i] = c[i] - dist * f[i];
        v->up[i] = up[i];
    }
    v->vfov_deg = fov;
}

void cli_make_view(const char *camera_arg, const struct mesh *m, const struct scene_camera *scam, int builtin,
                   uint32_t width, uint32_t height, struct render_view *v)
{
    v->width = width;
    v->height = height;
    if (camera_arg) {
        struct cli_camera c;
        const char *why;
        cli_parse_camera(camera_arg, &c, &why); /* checked when the arguments were parsed */
        double up_builtin[3] = {0, 0, 1}, up_file[3] = {0, 1, 0};
        memcpy(v->eye, c.eye, sizeof v->eye);
        memcpy(v->look_at, c.look, sizeof v->look_at);
        memcpy(v->up, c.have_up ? c.up : builtin ? up_builtin : up_file, sizeof v->up);
        v->vfov_deg = c.have_fov ? c.fov : CLI_AUTO_FOV_DEG;
    } else if (builtin) {
        memcpy(v->eye, scam->eye, sizeof v->eye);
        memcpy(v->look_at, scam->look_at, sizeof v->look_at);
        memcpy(v->up, scam->up, sizeof v->up);
        v->vfov_deg = scam->fov_y_deg;
    } else {
        double lo[3], hi[3];
        mesh_bounds(m, lo, hi);
        frame_bounds(lo, hi, CLI_AUTO_FOV_DEG, v);
    }
}

void cli_json_str(FILE *f, const char *s)
{
    fputc('"', f);
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        if (c == '"' || c == '\\') fprintf(f, "\\%c", c);
        else if (c < 0x20) fprintf(f, "\\u%04x", c);
        else fputc(c, f);
    }
    fputc('"', f);
}

void cli_vreport(const char *cmd, int hint, const char *fmt, va_list ap)
{
    fprintf(stderr, "tm3%s%s: ", cmd ? " " : "", cmd ? cmd : "");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    if (hint) fprintf(stderr, "(see tm3%s%s --help)\n", cmd ? " " : "", cmd ? cmd : "");
}

int cli_fail(const char *cmd, int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    cli_vreport(cmd, code == CLI_EXIT_USAGE, fmt, ap);
    va_end(ap);
    return code;
}
