/*
 * mesh.h - an in-memory triangle mesh in float scene units, the input of the
 * scene compiler (hostdrv/render/scene_compile.h).  The built-in scenes (scenes.h)
 * build one directly; hostdrv/io/mesh_load.h reads one from a file.  mesh_report
 * counts what the file's precision did to the mesh, and mesh_report_warn says what
 * to do about it.
 */
#ifndef MESH_H
#define MESH_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#define MESH_MAX_VERTS (1u << 26) /* 64 Mi vertices: far above any 2 MiB scene */
#define MESH_MAX_TRIS (1u << 26)

enum mesh_status {
    MESH_OK = 0,
    MESH_E_ARG,    /* bad argument (NULL, counts over the limits) */
    MESH_E_OPEN,   /* the file cannot be opened or is not a regular file */
    MESH_E_FORMAT, /* assimp cannot parse it */
    MESH_E_EMPTY,  /* parsed, but holds no triangles */
    MESH_E_LIMIT,  /* more vertices or triangles than MESH_MAX_* */
    MESH_E_VALUE,  /* a vertex is NaN or infinite, or an index is out of range */
    MESH_E_NOMEM,
};

struct mesh {
    uint32_t nverts;
    uint32_t ntris;
    float (*verts)[3];     /* nverts positions */
    uint32_t (*tris)[3];   /* ntris vertex-index triples, counter-clockwise as in the file */
    float (*colors)[3];    /* NULL, or ntris RGB colours in [0,1] (vertex colours averaged,
                              else the material's diffuse colour) */
    /* What the loader left out or merged (0 for a mesh not loaded from a file). */
    uint32_t dropped_points, dropped_lines; /* faces of 1 and 2 vertices: not triangles */
    uint32_t joined_vertices;               /* file vertices merged into an equal one */
};

/* What single precision did to a mesh (mesh_report). */
#define MESH_PRECISION_BITS 16 /* a vertex keeps fewer bits than this across the mesh: imprecise */
struct mesh_report {
    uint32_t dropped_points, dropped_lines, joined_vertices; /* copied from the mesh */
    uint32_t degenerate;        /* triangles of zero area as loaded (two equal vertices or collinear) */
    uint32_t imprecise_verts;   /* used vertices with a coordinate whose float spacing exceeds
                                   2^-MESH_PRECISION_BITS of the mesh's extent */
    double extent;              /* longest side of the bounding box */
    double farthest;            /* largest |coordinate| of a used vertex */
};

/* Allocate an uninitialised mesh of the given size (colors only if with_colors). */
int mesh_alloc(struct mesh *m, uint32_t nverts, uint32_t ntris, int with_colors, char *err, size_t errlen);
/* Free what mesh_alloc or a loader allocated in m, and zero it. */
void mesh_free(struct mesh *m);
/* Check indices and finiteness; 0 or a MESH_E_* with a message. */
int mesh_validate(const struct mesh *m, char *err, size_t errlen);
/* Axis-aligned bounds of the vertices used by triangles (m must be valid, ntris > 0). */
void mesh_bounds(const struct mesh *m, double lo[3], double hi[3]);
/* A MESH_E_* status in words ("ok", "cannot open", ...; "unknown" for others). */
const char *mesh_status_name(int status);
/* Count degenerate triangles and imprecise vertices of a valid mesh into r. */
void mesh_report(const struct mesh *m, struct mesh_report *r);
/* One "warning: ..." line to f per problem in r, each saying what to do; prefix
 * (e.g. "tm3 compile: FILE") starts each line.  Returns the number of lines. */
int mesh_report_warn(const struct mesh_report *r, uint32_t ntris, const char *prefix, FILE *f);
/* r as JSON members (",\"dropped_points\":N,..."), for the stats of compile and render. */
void mesh_report_json(const struct mesh_report *r, FILE *f);

#endif /* MESH_H */
