/*
 * mesh_load.h - read a mesh file (OBJ, PLY, or anything else libassimp reads) into a
 * struct mesh (scenes/mesh.h) through assimp's C API.  All meshes of a file are merged,
 * node transforms applied, polygons triangulated; points and lines are dropped (and
 * counted).  Vertices are joined only when their coordinates are equal (assimp's own
 * joining, which merges vertices closer than an epsilon, is not used).  Errors name
 * the file and the problem.
 */
#ifndef MESH_LOAD_H
#define MESH_LOAD_H

#include "mesh.h"

/* Load path into m (which is overwritten; mesh_free it after success). */
int mesh_load(const char *path, struct mesh *m, char *err, size_t errlen);
/* Load a mesh file held in memory (len bytes at data); hint is its extension ("obj",
 * "ply", ...) or NULL for assimp to guess.  As mesh_load; used by tests/fuzz/. */
int mesh_load_memory(const void *data, size_t len, const char *hint, struct mesh *m, char *err, size_t errlen);

#endif /* MESH_LOAD_H */
