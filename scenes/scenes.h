/*
 * scenes.h - the five test scenes of Fender & Rose (2003) §5.1 / Table 1 as
 * deterministic built-in generators: two fractal landscapes, the rain storm, the
 * shaded sphere and a model of the TM3a board, each with exactly the paper's
 * triangle count, per-triangle colours and a camera that frames it.  Every
 * scene is built from a fixed-seed splitmix64 stream and double arithmetic
 * (+ - * / sqrt only, rounded to float at the end), so the same name gives the
 * same bits on every machine.  Also: a Wavefront OBJ writer for any mesh.
 * How each scene is made, and why it stands for the paper's: docs/scenes.md.
 */
#ifndef SCENES_H
#define SCENES_H

#include <stddef.h>
#include <stdint.h>

#include "mesh.h"

/* Status codes of scene_build / scene_write_obj (0 = success). */
enum scene_build_status {
    SCENE_BUILD_OK = 0,
    SCENE_BUILD_E_ARG,     /* NULL name or mesh */
    SCENE_BUILD_E_UNKNOWN, /* no built-in scene of that name (message lists them) */
    SCENE_BUILD_E_NOMEM,
    SCENE_BUILD_E_IO,      /* the OBJ file cannot be written */
};

/* A pinhole camera in scene units, right-handed, +z up in every built-in scene.
 * The whole scene is inside the view cone for a square image (vertical and
 * horizontal field of view both fov_y_deg); wider images only add margin. */
struct scene_camera {
    double eye[3];     /* centre of projection */
    double look_at[3]; /* point on the optical axis, inside the scene bounds */
    double up[3];      /* roughly up; not necessarily orthogonal to the view axis */
    double fov_y_deg;  /* full vertical field of view, degrees */
};

/* Number of built-in scenes, and scene i's name / one-line description /
 * triangle count (NULL or 0 if i >= scene_count()). */
size_t scene_count(void);
/* Scene i's name (NULL if i >= scene_count()). */
const char *scene_name(size_t i);
/* Scene i's one-line description (NULL if i >= scene_count()). */
const char *scene_description(size_t i);
/* Scene i's triangle count (0 if i >= scene_count()). */
uint32_t scene_triangle_count(size_t i);

/* Build the named scene into out (overwritten; mesh_free it after success; on
 * failure it is left empty) with colors filled, and its camera into cam (may be
 * NULL).  An unknown name is SCENE_BUILD_E_UNKNOWN with the known names in err. */
int scene_build(const char *name, struct mesh *out, struct scene_camera *cam, char *err, size_t errlen);

/* Write m as Wavefront OBJ ("v x y z" with round-trip float precision, 1-based
 * "f a b c" in the mesh's winding).  Colours are not written: OBJ has no
 * per-face colour short of one material per colour. */
int scene_write_obj(const struct mesh *m, const char *path, char *err, size_t errlen);

/* A SCENE_BUILD_E_* status in words ("ok", "unknown scene", ...; "unknown" for others). */
const char *scene_build_status_name(int status);

#endif /* SCENES_H */
