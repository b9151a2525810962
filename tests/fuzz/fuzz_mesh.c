/*
 * fuzz_mesh.c - libFuzzer target: the mesh loader (scenes/mesh.c + hostdrv/io/mesh_load.c) on OBJ and PLY
 * bytes through assimp's memory import (mesh_load_memory).  Input: one byte
 * choosing the format hint (even: "obj", odd: "ply"), then the file.  A mesh that
 * loads must keep mesh.h's promises: at least one triangle, every index in range,
 * every coordinate finite, colours (when present) finite and in [0, 1]; a refused
 * one leaves the mesh empty.  A loaded mesh then goes through the scene compiler
 * with default options, as `tm3 compile` does.
 *
 * assimp is a system library without coverage instrumentation, so guidance comes
 * only from mesh.c and the compiler; the seeds and tests/fuzz/mesh.dict carry the
 * formats' syntax.
 */
#include <math.h>
#include <stddef.h>
#include <stdint.h>

#include "harness_board.h" /* fuzz_fail */
#include "mesh_load.h"
#include "scene_compile.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_log_input(data, size);
    if (size < 2) return 0;
    const char *hint = (data[0] & 1) ? "ply" : "obj";
    struct mesh m;
    char err[256];
    int rc = mesh_load_memory(data + 1, size - 1, hint, &m, err, sizeof err);
    if (rc != MESH_OK) {
        if (m.verts || m.tris || m.colors || m.nverts || m.ntris) fuzz_fail("refused mesh (%d) is not empty", rc);
        if (rc < MESH_E_ARG || rc > MESH_E_NOMEM) fuzz_fail("mesh_load_memory returned %d", rc);
        return 0;
    }
    if (m.ntris == 0 || m.ntris > MESH_MAX_TRIS || m.nverts > MESH_MAX_VERTS)
        fuzz_fail("loaded mesh has %u vertices, %u triangles", m.nverts, m.ntris);
    char verr[256];
    if (mesh_validate(&m, verr, sizeof verr) != MESH_OK) fuzz_fail("loaded mesh fails mesh_validate: %s", verr);
    if (m.colors)
        for (uint32_t t = 0; t < m.ntris; t++)
            for (int k = 0; k < 3; k++)
                if (!(m.colors[t][k] >= 0.0f && m.colors[t][k] <= 1.0f))
                    fuzz_fail("triangle %u colour component %d is %g, outside [0, 1]", t, k, (double)m.colors[t][k]);
    double lo[3], hi[3];
    mesh_bounds(&m, lo, hi);
    for (int k = 0; k < 3; k++)
        if (!(lo[k] <= hi[k]) || !isfinite(lo[k]) || !isfinite(hi[k]))
            fuzz_fail("bounds axis %d: %g .. %g", k, lo[k], hi[k]);
    struct scene_image img;
    int src = scene_compile(&m, NULL, &img, err, sizeof err);
    if (src == SCENE_OK && img.len != TM3_SCENE_HDR_BYTES + (size_t)m.ntris * TM3_TRI_BYTES)
        fuzz_fail("compiled image of %u triangles is %zu bytes", m.ntris, img.len);
    if (src != SCENE_OK && img.sram) fuzz_fail("refused compile (%d) left an image", src);
    scene_image_free(&img);
    mesh_free(&m);
    return 0;
}
