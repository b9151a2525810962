/*
 * pov_export.h - a mesh and a render_view written as a POV-Ray 3.7 scene, so an
 * independent tracer renders exactly what `tm3 render` renders: one `mesh2`
 * (vertex_vectors, face_indices, per-triangle colours through a texture_list with
 * one texture per distinct 8-bit colour, the shader's codes), a camera whose
 * primary rays are those of render_reference_double (same pixel centres, same
 * vertical field of view, row 0 at the top, not mirrored), one parallel
 * shadowless light in the direction of
 * render_default_light, and a background.  A silhouette mode writes every
 * triangle pure white with ambient 1 and diffuse 0 on black, so the rendered image
 * is the hit/miss mask.  Also `tm3 export-pov` (hostdrv/cli/cmd_export.c).  The
 * mapping and its proof: docs/povray.md.
 *
 * Errors: functions return POV_OK (0) or a POV_E_* code with a message in the
 * caller's err buffer (err/errlen may be NULL/0).  No global mutable state.
 */
#ifndef POV_EXPORT_H
#define POV_EXPORT_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "mesh.h"
#include "render.h"

enum pov_status {
    POV_OK = 0,
    POV_E_ARG,     /* NULL argument, bad view, bad option value */
    POV_E_MESH,    /* the mesh is empty or invalid (bad index, non-finite vertex or colour) */
    POV_E_IO,      /* the output cannot be written */
    POV_E_NOMEM,
    POV_E_SPAWN,   /* povray cannot be started (not installed, not executable) */
    POV_E_RUN,     /* povray failed (exit status, signal, parse error) */
    POV_E_TIMEOUT, /* povray did not finish in time (it was killed) */
    POV_E_IMAGE,   /* its output image cannot be read or has the wrong size */
};

/* What the scene looks like.  pov_export_opts_default() matches `tm3 render`'s
 * shading: per-triangle colours (RENDER_DEFAULT_RGB without colours), ambient
 * 51/256, diffuse the rest, the default light, RENDER_DEFAULT_BACKGROUND. */
struct pov_export_opts {
    int silhouette;       /* 1: white triangles, ambient 1, diffuse 0, no light, black background */
    int flat;             /* 1: every triangle flat_rgb, ignoring the mesh's colours */
    uint32_t flat_rgb;    /* 0xRRGGBB: colour when flat or when the mesh has no colours */
    uint32_t background;  /* 0xRRGGBB (ignored in silhouette mode: black) */
    double ambient;       /* 0..1: finish ambient; diffuse is 1 - ambient */
    int have_light;       /* 0: render_default_light(view) */
    double light_dir[3];  /* towards the light, any length > 0 (when have_light) */
    const char *title;    /* NULL, or a line for the header comment (e.g. the scene name) */
};

/* The POV-Ray camera of a view: primary ray of pixel (x, y) of a w x h image is
 * direction + x0 * right + y0 * up with x0 = (x + 0.5) / w - 0.5 and
 * y0 = 0.5 - (y + 0.5) / h (POV-Ray 3.7's perspective camera without
 * antialiasing), which is render_reference_double's ray. */
struct pov_camera {
    double location[3];
    double direction[3]; /* unit forward */
    double right[3];     /* image right, length 2 tan(hfov / 2) = 2 tan(vfov / 2) w / h */
    double up[3];        /* image up, length 2 tan(vfov / 2) */
    double angle_deg;    /* POV-Ray's `angle`: the horizontal field of view */
};

struct pov_export_opts pov_export_opts_default(void);

/* The camera of view (validated: size, field of view, finite, a basis exists). */
int pov_camera_from_view(const struct render_view *view, struct pov_camera *cam, char *err, size_t errlen);

/* Write the scene to an open stream.  The mesh is validated first (indices,
 * finite vertices and colours in [0, 1]); nothing is written when it is refused. */
int pov_export_stream(FILE *f, const struct mesh *m, const struct render_view *view,
                      const struct pov_export_opts *opts, char *err, size_t errlen);
/* Write the scene to path through a temporary file in the same directory, renamed
 * over path only when complete: a failure leaves no file behind. */
int pov_export_file(const char *path, const struct mesh *m, const struct render_view *view,
                    const struct pov_export_opts *opts, char *err, size_t errlen);

const char *pov_status_name(int status);

#endif /* POV_EXPORT_H */
