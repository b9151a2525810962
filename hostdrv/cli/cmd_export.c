/*
 * cmd_export.c - `tm3 export-pov SCENE|FILE -o scene.pov [options]`: a built-in
 * scene or a mesh file, with the camera `tm3 render` would use (the same
 * --camera EYE:LOOK[:FOV[:UP]] syntax and defaults), written as a POV-Ray 3.7
 * scene (hostdrv/ref/pov_export.h).  With --render it also runs povray on it
 * (hostdrv/ref/pov_compare.h) and prints povray's own parse and trace times beside
 * its CPU and wall time; with --silhouette as well, the hit/miss disagreement
 * against the double-precision reference tracer.  Needs no board.  Every failure
 * is one line on stderr, exit 1 (2 for usage).  docs/povray.md.
 */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "cli.h"
#include "scenes.h"
#include "cli_scene.h"
#include "image.h"
#include "mesh.h"
#include "pov_compare.h"
#include "pov_export.h"
#include "reftrace.h"
#include "render.h"

#define EXIT_FAIL 1
#define EXIT_USAGE 2
#define DEFAULT_SIZE 256u

static const char help_text[] =
    "usage: tm3 [--timeout SEC] export-pov SCENE -o FILE.pov [options]\n"
    "\n"
    "Write SCENE as a POV-Ray 3.7 scene: one mesh2 with per-triangle colours, the\n"
    "camera `tm3 render` uses (same rays: pixel centres, vertical field of view, row 0\n"
    "at the top, not mirrored), one parallel light as the shader's and its background.\n"
    "SCENE is a built-in scene (landscape-a, landscape-b, rainstorm, sphere, tm3-model)\n"
    "or a mesh file (OBJ, PLY or anything assimp reads).  Needs no board.\n"
    "\n"
    "options:\n"
    "  -o FILE              the .pov file to write (required)\n"
    "  -W, --width N        image width the camera is for, 1..16384 (default 256)\n"
    "  -H, --height N       image height, 1..16384 (default 256); render the .pov at\n"
    "                       exactly this size (+W +H), or the aspect ratio is wrong\n"
    "  --camera EYE:LOOK[:FOV[:UP]]\n"
    "                       as tm3 render: EYE and LOOK as x,y,z, FOV the vertical field\n"
    "                       of view in degrees (default 45), UP as x,y,z (default 0,0,1\n"
    "                       for built-in scenes, 0,1,0 for files).  Default: the scene's\n"
    "                       camera, or one that frames a file's bounding box.\n"
    "  --silhouette         every triangle pure white (ambient 1, diffuse 0), no light,\n"
    "                       black background: the rendered image is the hit/miss mask\n"
    "  --flat               every triangle one colour (#c8c8c8), not the mesh's colours\n"
    "  --render PNG         then run povray on it (+Q0 -A +WT1 -D -V +FN File_Gamma=1.0)\n"
    "                       into PNG and print its parse, bounding and trace times (its\n"
    "                       own figures), its CPU time and the wall time; with\n"
    "                       --silhouette also the pixels whose hit/miss differs from the\n"
    "                       double-precision reference tracer\n"
    "  --quality N          povray's +Q for --render, 0..11 (default 0: flat colours,\n"
    "                       as the benchmarks use; 9 shades with the light)\n"
    "  --json               print the numbers as one JSON object\n"
    "  --quiet              print nothing on success\n"
    "  -h, --help           this text\n"
    "\n"
    "--timeout SEC (before `export-pov`) limits the povray run (default 600 s).\n"
    "POV-Ray is $TM3_POVRAY, else povray on PATH.\n"
    "exit status: 0 written (and rendered), 1 failed, 2 usage error\n";

struct export_args {
    const char *scene, *out, *render, *camera;
    uint32_t width, height, quality;
    int silhouette, flat, json, quiet;
};

/* "tm3 export-pov: message" on stderr (and the --help hint for a usage error); returns code. */
#define fail(code, ...) cli_fail("export-pov", (code), __VA_ARGS__)

/* ---- arguments (the --camera syntax is cmd_render.c's) -------------------------- */

/* Parse argv (argv[0] "export-pov"); 0, EXIT_USAGE after a message, or -1 for --help. */
static int parse_args(int argc, char **argv, struct export_args *a)
{
    *a = (struct export_args){.width = DEFAULT_SIZE, .height = DEFAULT_SIZE};
    for (int i = 1; i < argc; i++) {
        const char *o = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        int takes = 1, sized;
        char size_why[160];
        if ((sized = cli_common_option(o, v, &a->width, &a->height, &a->camera, size_why, sizeof size_why)) != 0) {
            if (sized == CLI_OPT_HELP) return -1;
            if (sized < 0) return fail(EXIT_USAGE, "%s", size_why);
        } else if (!strcmp(o, "-o") || !strcmp(o, "--render")) {
            if (!v || !*v) return fail(EXIT_USAGE, "%s needs a file name", o);
            if (o[1] == 'o') {
                a->out = v;
            } else {
                size_t n = strlen(v);
                if (n < 5 || strcasecmp(v + n - 4, ".png"))
                    return fail(EXIT_USAGE, "--render '%s': povray's image is written as PNG: use a .png name", v);
                a->render = v;
            }
        } else if (!strcmp(o, "--quality")) {
            if (!v || cli_parse_u32(v, 0, 11, &a->quality))
                return fail(EXIT_USAGE, "--quality '%s': expected an integer in 0..11", v ? v : "");
        } else {
            takes = 0;
            if (!strcmp(o, "--silhouette")) a->silhouette = 1;
            else if (!strcmp(o, "--flat")) a->flat = 1;
            else if (!strcmp(o, "--json")) a->json = 1;
            else if (!strcmp(o, "--quiet") || !strcmp(o, "-q")) a->quiet = 1;
            else if (o[0] == '-' && o[1]) return fail(EXIT_USAGE, "unknown option '%s'", o);
            else if (a->scene) return fail(EXIT_USAGE, "more than one scene given ('%s' and '%s')", a->scene, o);
            else a->scene = o;
        }
        i += takes;
    }
    if (!a->scene) return fail(EXIT_USAGE, "no scene given (a built-in name or a mesh file)");
    if (!a->out) return fail(EXIT_USAGE, "no output given: -o FILE.pov");
    if (a->silhouette && a->flat) return fail(EXIT_USAGE, "--silhouette and --flat exclude each other");
    if (a->render && !strcmp(a->render, a->out)) return fail(EXIT_USAGE, "-o and --render name the same file");
    return 0;
}

/* ---- scene and camera ------------------------------------------------------------- */

/* ---- output ------------------------------------------------------------------------- */

static void json_num(FILE *f, const char *key, int have, double v)
{
    fprintf(f, ", \"%s\": ", key);
    if (have && isfinite(v)) fprintf(f, "%.6g", v);
    else fputs("null", f);
}

static void print_json(const struct export_args *a, const struct mesh *m, const struct render_view *v,
                       const struct pov_silhouette *r, int rendered)
{
    const struct pov_times *t = &r->times;
    fputs("{\"scene\": ", stdout);
    cli_json_str(stdout, a->scene);
    fputs(", \"pov\": ", stdout);
    cli_json_str(stdout, a->out);
    printf(", \"triangles\": %u, \"vertices\": %u, \"width\": %u, \"height\": %u, \"silhouette\": %s", m->ntris,
           m->nverts, v->width, v->height, a->silhouette ? "true" : "false");
    if (rendered) {
        fputs(", \"png\": ", stdout);
        cli_json_str(stdout, a->render);
        json_num(stdout, "parse_s", t->have_parse, t->parse_s);
        json_num(stdout, "parse_cpu_s", t->have_parse, t->parse_cpu_s);
        json_num(stdout, "bounding_s", t->have_bounding, t->bounding_s);
        json_num(stdout, "bounding_cpu_s", t->have_bounding, t->bounding_cpu_s);
        json_num(stdout, "trace_s", t->have_trace, t->trace_s);
        json_num(stdout, "trace_cpu_s", t->have_trace, t->trace_cpu_s);
        json_num(stdout, "cpu_s", 1, t->user_s + t->sys_s);
        json_num(stdout, "user_s", 1, t->user_s);
        json_num(stdout, "sys_s", 1, t->sys_s);
        json_num(stdout, "wall_s", 1, t->wall_s);
        if (a->silhouette)
            printf(", \"pixels\": %zu, \"disagree\": %zu, \"pov_only\": %zu, \"ref_only\": %zu, \"off_edge\": %zu, "
                   "\"disagreement\": %.9g",
                   r->mask.pixels, r->mask.disagree, r->mask.pov_only, r->mask.ref_only, r->mask.off_edge,
                   r->disagreement);
    }
    fputs("}\n", stdout);
}

static void print_text(const struct export_args *a, const struct mesh *m, const struct render_view *v,
                       const struct pov_silhouette *r, int rendered)
{
    struct pov_camera cam;
    pov_camera_from_view(v, &cam, NULL, 0);
    printf("wrote %s: %u triangles, %u vertices, %s, camera for %ux%u, field of view %.6g deg vertical, "
           "%.6g deg horizontal (the POV-Ray angle)\n",
           a->out, m->ntris, m->nverts, a->silhouette ? "silhouette" : a->flat ? "flat colour" : "shaded", v->width,
           v->height, v->vfov_deg, cam.angle_deg);
    if (!rendered) return;
    const struct pov_times *t = &r->times;
    printf("povray: parse %.3f s (%.3f CPU-s), bounding %.3f s, trace %.3f s (%.3f CPU-s) by its own "
           "count; process CPU %.3f s, wall %.3f s -> %s\n",
           t->parse_s, t->parse_cpu_s, t->bounding_s, t->trace_s, t->trace_cpu_s, t->user_s + t->sys_s, t->wall_s,
           a->render);
    if (a->silhouette)
        printf("silhouette vs double reference: %zu of %zu pixels differ (%.3f %%; %zu povray-only, %zu "
               "reference-only, %zu away from an edge)\n",
               r->mask.disagree, r->mask.pixels, 100 * r->disagreement, r->mask.pov_only, r->mask.ref_only,
               r->mask.off_edge);
}

int tm3_cmd_export_pov(int timeout_ms, int argc, char **argv)
{
    struct export_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc < 0) {
        fputs(help_text, stdout);
        return 0;
    }
    if (rc) return rc;
    char ierr[1024];
    if (a.render && a.silhouette && image_available(ierr, sizeof ierr) != IMAGE_OK) /* it reads povray's PNG */
        return fail(EXIT_FAIL, "%s", ierr);
    struct mesh m;
    struct scene_camera scam;
    int builtin;
    memset(&m, 0, sizeof m);
    char lerr[1024];
    struct mesh_report mrep; /* what loading did to the mesh: warned about on stderr, as by tm3 render */
    if (cli_load_scene_warned("tm3 export-pov", a.scene, &m, &scam, &builtin, &mrep, lerr, sizeof lerr))
        return fail(EXIT_FAIL, "%s", lerr);
    struct render_view v;
    cli_make_view(a.camera, &m, &scam, builtin, a.width, a.height, &v);

    char err[1024];
    struct pov_silhouette r;
    memset(&r, 0, sizeof r);
    struct pov_render_opts ro = pov_render_opts_default();
    if (timeout_ms > 0) ro.timeout_ms = timeout_ms;
    ro.quality = a.quality;
    if (a.render && a.silhouette) {
        rc = pov_silhouette_compare(&m, &v, NULL, a.out, a.render, &ro, &r, err, sizeof err);
    } else {
        struct pov_export_opts eo = pov_export_opts_default();
        eo.silhouette = a.silhouette;
        eo.flat = a.flat;
        eo.title = a.scene;
        rc = pov_export_file(a.out, &m, &v, &eo, err, sizeof err);
        if (rc == POV_OK && a.render) rc = pov_render_ex(&ro, a.out, v.width, v.height, a.render, &r.times, err,
                                                         sizeof err);
    }
    if (rc == POV_OK && !a.quiet) {
        if (a.json) print_json(&a, &m, &v, &r, a.render != NULL);
        else print_text(&a, &m, &v, &r, a.render != NULL);
    }
    mesh_free(&m);
    if (rc != POV_OK) return fail(rc == POV_E_ARG && a.camera ? EXIT_USAGE : EXIT_FAIL, "%s", err);
    return 0;
}
