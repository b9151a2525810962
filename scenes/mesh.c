/*
 * mesh.c - the in-memory float triangle mesh (scenes/mesh.h): allocation, checks,
 * bounds, and the report of what single precision did to it.  Files are read into
 * it by hostdrv/io/mesh_load.c; the built-in scenes (scenes.c) build it directly.
 */
#include "mesh.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *mesh_status_name(int s)
{
    static const char *const names[] = {
        "ok", "bad argument", "cannot open", "unreadable format", "no triangles",
        "too large", "bad value", "out of memory",
    };
    return (s >= 0 && (size_t)s < sizeof names / sizeof names[0]) ? names[s] : "unknown";
}

int mesh_alloc(struct mesh *m, uint32_t nverts, uint32_t ntris, int with_colors, char *err, size_t errlen)
{
    memset(m, 0, sizeof *m);
    if (nverts > MESH_MAX_VERTS || ntris > MESH_MAX_TRIS) {
        snprintf(err, errlen, "mesh of %u vertices and %u triangles exceeds the limit of %u each",
                 nverts, ntris, MESH_MAX_VERTS);
        return MESH_E_LIMIT;
    }
    /* counts are <= 2^26, so the byte sizes below cannot overflow size_t */
    m->verts = malloc((size_t)(nverts ? nverts : 1) * sizeof m->verts[0]);
    m->tris = malloc((size_t)(ntris ? ntris : 1) * sizeof m->tris[0]);
    if (with_colors) m->colors = malloc((size_t)(ntris ? ntris : 1) * sizeof m->colors[0]);
    if (!m->verts || !m->tris || (with_colors && !m->colors)) {
        mesh_free(m);
        snprintf(err, errlen, "out of memory for %u vertices and %u triangles", nverts, ntris);
        return MESH_E_NOMEM;
    }
    m->nverts = nverts;
    m->ntris = ntris;
    return MESH_OK;
}

void mesh_free(struct mesh *m)
{
    free(m->verts);
    free(m->tris);
    free(m->colors);
    memset(m, 0, sizeof *m);
}

int mesh_validate(const struct mesh *m, char *err, size_t errlen)
{
    if (m->ntris == 0) {
        snprintf(err, errlen, "mesh has no triangles");
        return MESH_E_EMPTY;
    }
    for (uint32_t i = 0; i < m->nverts; i++)
        for (int k = 0; k < 3; k++)
            if (!isfinite(m->verts[i][k])) {
                snprintf(err, errlen, "vertex %u has a non-finite coordinate", i);
                return MESH_E_VALUE;
            }
    for (uint32_t t = 0; t < m->ntris; t++)
        for (int k = 0; k < 3; k++)
            if (m->tris[t][k] >= m->nverts) {
                snprintf(err, errlen, "triangle %u uses vertex %u of %u", t, m->tris[t][k], m->nverts);
                return MESH_E_VALUE;
            }
    return MESH_OK;
}

void mesh_bounds(const struct mesh *m, double lo[3], double hi[3])
{
    for (int k = 0; k < 3; k++) {
        lo[k] = INFINITY;
        hi[k] = -INFINITY;
    }
    for (uint32_t t = 0; t < m->ntris; t++)
        for (int j = 0; j < 3; j++)
            for (int k = 0; k < 3; k++) {
                double v = m->verts[m->tris[t][j]][k];
                if (v < lo[k]) lo[k] = v;
                if (v > hi[k]) hi[k] = v;
            }
}

void mesh_report(const struct mesh *m, struct mesh_report *r)
{
    memset(r, 0, sizeof *r);
    r->dropped_points = m->dropped_points;
    r->dropped_lines = m->dropped_lines;
    r->joined_vertices = m->joined_vertices;
    double lo[3], hi[3];
    mesh_bounds(m, lo, hi);
    for (int k = 0; k < 3; k++)
        if (hi[k] - lo[k] > r->extent) r->extent = hi[k] - lo[k];
    double limit = ldexp(r->extent, -MESH_PRECISION_BITS);
    for (uint32_t t = 0; t < m->ntris; t++) {
        const float *a = m->verts[m->tris[t][0]], *b = m->verts[m->tris[t][1]], *c = m->verts[m->tris[t][2]];
        double e1[3], e2[3];
        for (int k = 0; k < 3; k++) {
            e1[k] = (double)b[k] - a[k];
            e2[k] = (double)c[k] - a[k];
        }
        double cx = e1[1] * e2[2] - e1[2] * e2[1], cy = e1[2] * e2[0] - e1[0] * e2[2],
               cz = e1[0] * e2[1] - e1[1] * e2[0];
        r->degenerate += cx == 0 && cy == 0 && cz == 0;
    }
    /* a vertex is counted once, however many triangles use it */
    uint8_t *seen = calloc(m->nverts ? m->nverts : 1, 1);
    for (uint32_t t = 0; t < m->ntris; t++)
        for (int j = 0; j < 3; j++) {
            uint32_t vi = m->tris[t][j];
            if (seen && seen[vi]) continue;
            if (seen) seen[vi] = 1;
            int bad = 0;
            for (int k = 0; k < 3; k++) {
                float f = fabsf(m->verts[vi][k]);
                if (f > r->farthest) r->farthest = f;
                bad |= (double)nextafterf(f, INFINITY) - f > limit;
            }
            r->imprecise_verts += bad;
        }
    free(seen);
}

int mesh_report_warn(const struct mesh_report *r, uint32_t ntris, const char *prefix, FILE *f)
{
    int n = 0;
    if (r->dropped_points || r->dropped_lines) {
        fprintf(f, "%s: warning: %u points and %u lines in the file are not triangles and were dropped; "
                   "make them faces in the modeller if they belong to a surface\n",
                prefix, r->dropped_points, r->dropped_lines);
        n++;
    }
    if (r->imprecise_verts) {
        fprintf(f, "%s: warning: %u vertices lie up to %.3g from the origin, %.3g times the mesh's extent of %.3g, "
                   "where single precision keeps fewer than %d bits across the mesh (vertices are moved by up to "
                   "%.3g of the extent); translate the mesh to the origin in the file\n",
                prefix, r->imprecise_verts, r->farthest, r->extent > 0 ? r->farthest / r->extent : INFINITY,
                r->extent, MESH_PRECISION_BITS,
                r->extent > 0 ? ((double)nextafterf((float)r->farthest, INFINITY) - r->farthest) / 2 / r->extent
                              : INFINITY);
        n++;
    }
    if (r->degenerate) {
        fprintf(f, "%s: warning: %u of %u triangles have zero area as loaded (single precision) and can never be "
                   "hit; %s\n",
                prefix, r->degenerate, ntris,
                r->imprecise_verts ? "they collapsed far from the origin: translate the mesh to the origin in the file"
                                   : "remove them from the mesh, or keep them: they are invisible");
        n++;
    }
    return n;
}

void mesh_report_json(const struct mesh_report *r, FILE *f)
{
    fprintf(f, ",\"dropped_points\":%u,\"dropped_lines\":%u,\"joined_vertices\":%u,\"degenerate_as_loaded\":%u,"
               "\"imprecise_vertices\":%u",
            r->dropped_points, r->dropped_lines, r->joined_vertices, r->degenerate, r->imprecise_verts);
}

