/*
 * harness_mesh.h - float meshes and compiler options decoded from fuzz bytes, shared
 * by fuzz_scene.c and fuzz_hier.c.  Layout (little-endian):
 *   byte 0       options: bits 0-1 SRAM budget (2 MiB, 1 KiB, 24 bytes, 23 bytes)
 *   byte 1       fill = byte / 128 (0 and above SCENE_FILL_MAX must be refused)
 *   u16, u16     vertex count, triangle count (cut to what the input holds)
 *   3 floats     per vertex (raw: NaN and infinities must be refused)
 *   3 u16        per triangle, vertex indices modulo nverts + 1 (some out of range)
 */
#ifndef HARNESS_MESH_H
#define HARNESS_MESH_H

#include <stddef.h>
#include <stdint.h>

#include "mesh.h"
#include "scene_compile.h"

/* Decode into m (mesh_free it) and o; returns the bytes used, 0 if size < 6. */
size_t fuzz_mesh_decode(const uint8_t *data, size_t size, struct mesh *m, struct scene_opts *o);
/* A little-endian double at p. */
double fuzz_get_f64(const uint8_t *p);

#endif
