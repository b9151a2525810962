/*
 * cli_scene.h - what the `tm3` commands that take a scene share (render,
 * export-pov): the SCENE argument (a built-in scene or a mesh file), the --camera
 * syntax EYE:LOOK[:FOV[:UP]], the automatic camera that frames a file's bounds,
 * integer options and JSON string output.  One definition, so the POV-Ray export
 * sees exactly the view the board renders.
 */
#ifndef CLI_SCENE_H
#define CLI_SCENE_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "scenes.h"
#include "mesh_load.h"
#include "render.h"

#define CLI_AUTO_FOV_DEG 45.0 /* vertical fov of a file's automatic camera and --camera's default */

/* A parsed --camera argument. */
struct cli_camera {
    double eye[3], look[3], up[3], fov;
    int have_fov, have_up;
};

/* A decimal integer in [lo, hi] (no sign); 0, or -1. */
int cli_parse_u32(const char *s, uint32_t lo, uint32_t hi, uint32_t *out);
/* The compile's vertex rounding (docs/datapath.md §5): "--rounding crack-free|per-triangle"
 * with its value v, or "--watertight" (= crack-free, the default; kept for scripts).
 * 0 when o is neither (*takes untouched), 1 set *watertight and *takes (1: the
 * value v was taken, 0: --watertight takes none), -1 with the usage message in why. */
int cli_rounding_option(const char *o, const char *v, int *watertight, int *takes, char *why, size_t whylen);
/* The rounding's name for the stats and the summary. */
const char *cli_rounding_name(int watertight);
/* The options every command that takes a scene has: -h/--help (CLI_OPT_HELP),
 * -W/--width or -H/--height N (1 .. TM3_IMAGE_MAX_DIM) and --camera SPEC (checked by
 * cli_parse_camera) with its value v (NULL when missing): 0 when o is none of them,
 * 1 parsed into *width, *height or *camera, -1 with the usage message in why. */
#define CLI_OPT_HELP 2
int cli_common_option(const char *o, const char *v, uint32_t *width, uint32_t *height, const char **camera, char *why,
                      size_t whylen);
/* EYE:LOOK[:FOV[:UP]], vectors as x,y,z; 0, or -1 with the reason in *why. */
int cli_parse_camera(const char *s, struct cli_camera *c, const char **why);
/* The built-in scene `s` (with its camera into *cam, *builtin = 1) or the mesh file
 * `s` (*builtin = 0) into m; 0, or -1 with the message in err. */
int cli_load_scene(const char *s, struct mesh *m, struct scene_camera *cam, int *builtin, char *err,
                   size_t errlen);
/* cli_load_scene, then what loading did to the mesh into *rep and one warning line
 * per problem on stderr, each starting "TOOL: SCENE" (mesh_report_warn). */
int cli_load_scene_warned(const char *tool, const char *s, struct mesh *m, struct scene_camera *cam, int *builtin,
                          struct mesh_report *rep, char *err, size_t errlen);
/* The view of width x height: camera_arg (already checked by cli_parse_camera;
 * its UP defaults to +z for a built-in scene, +y for a file), else the built-in
 * camera scam (builtin != 0), else one that frames m's bounds from the front
 * right, above (+y up). */
void cli_make_view(const char *camera_arg, const struct mesh *m, const struct scene_camera *scam, int builtin,
                   uint32_t width, uint32_t height, struct render_view *v);
/* s as a JSON string literal. */
void cli_json_str(FILE *f, const char *s);

#endif
