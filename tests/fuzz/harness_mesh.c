/*
 * harness_mesh.c - the fuzz-byte mesh decoder of harness_mesh.h.
 */
#include "harness_mesh.h"

#include <string.h>

#include "harness_board.h" /* fuzz_fail */

double fuzz_get_f64(const uint8_t *p)
{
    uint64_t u = tm3_get_le64(p);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

size_t fuzz_mesh_decode(const uint8_t *data, size_t size, struct mesh *m, struct scene_opts *o)
{
    static const size_t budgets[4] = {TM3_SRAM_BYTES, 1024, TM3_SCENE_HDR_BYTES, TM3_SCENE_HDR_BYTES - 1};
    memset(m, 0, sizeof *m);
    if (size < 6) return 0;
    *o = scene_opts_default();
    o->max_bytes = budgets[data[0] & 3];
    o->watertight = !(data[0] & 4); /* bit 2 set: the per-triangle rounding; clear: crack-free, the default */
    o->fill = data[1] / 128.0;
    size_t pos = 6;
    uint32_t nv = tm3_get_le16(data + 2), nt = tm3_get_le16(data + 4);
    if (nv > (size - pos) / 12) nv = (uint32_t)((size - pos) / 12);
    if (nt > (size - pos - 12 * (size_t)nv) / 6) nt = (uint32_t)((size - pos - 12 * (size_t)nv) / 6);
    char err[256];
    if (mesh_alloc(m, nv, nt, 0, err, sizeof err) != MESH_OK) fuzz_fail("mesh_alloc: %s", err);
    for (uint32_t i = 0; i < nv; i++, pos += 12)
        for (int k = 0; k < 3; k++) {
            uint32_t u = tm3_get_le32(data + pos + 4 * k);
            memcpy(&m->verts[i][k], &u, sizeof u);
        }
    for (uint32_t t = 0; t < nt; t++, pos += 6)
        for (int k = 0; k < 3; k++) m->tris[t][k] = tm3_get_le16(data + pos + 2 * k) % (nv + 1);
    return pos;
}
