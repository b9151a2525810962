/*
 * mesh.c - float triangle meshes and their loader (assimp C API).  The loader
 * checks the file itself first (so a missing file says so plainly), then lets
 * assimp parse, triangulate and flatten the node hierarchy, and copies every
 * triangle into one struct mesh with checked counts.
 */
#include "mesh.h"

#include <assimp/cimport.h>
#include <assimp/material.h>
#include <assimp/postprocess.h>
#include <assimp/scene.h>
#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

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

/* Does this assimp mesh carry a colour of its own (vertex colours or a named material)? */
static int ai_mesh_has_color(const struct aiScene *sc, const struct aiMesh *am)
{
    if (am->mColors[0]) return 1;
    if (am->mMaterialIndex >= sc->mNumMaterials) return 0;
    const struct aiMaterial *mat = sc->mMaterials[am->mMaterialIndex];
    struct aiString name;
    if (aiGetMaterialString(mat, AI_MATKEY_NAME, &name) == aiReturn_SUCCESS &&
        strcmp(name.data, AI_DEFAULT_MATERIAL_NAME) == 0)
        return 0;
    struct aiColor4D c;
    return aiGetMaterialColor(mat, AI_MATKEY_COLOR_DIFFUSE, &c) == aiReturn_SUCCESS;
}

/* A colour component in [0, 1]: files hold anything (0..255 vertex colours, NaN), and
 * mesh.h promises [0, 1] (found by tests/fuzz/fuzz_mesh.c); NaN becomes 0. */
static float unit_clamp(float v)
{
    return !(v > 0.0f) ? 0.0f : v > 1.0f ? 1.0f : v;
}

/* Colour of face f of am: averaged vertex colours, else the material diffuse, else grey. */
static void ai_face_color(const struct aiScene *sc, const struct aiMesh *am, const struct aiFace *f,
                          float rgb[3])
{
    if (am->mColors[0]) {
        float s[3] = {0, 0, 0};
        for (unsigned j = 0; j < 3; j++) {
            const struct aiColor4D *c = &am->mColors[0][f->mIndices[j]];
            s[0] += unit_clamp(c->r); s[1] += unit_clamp(c->g); s[2] += unit_clamp(c->b);
        }
        for (int k = 0; k < 3; k++) rgb[k] = unit_clamp(s[k] / 3.0f);
        return;
    }
    struct aiColor4D c;
    if (am->mMaterialIndex < sc->mNumMaterials &&
        aiGetMaterialColor(sc->mMaterials[am->mMaterialIndex], AI_MATKEY_COLOR_DIFFUSE, &c) ==
            aiReturn_SUCCESS) {
        rgb[0] = unit_clamp(c.r); rgb[1] = unit_clamp(c.g); rgb[2] = unit_clamp(c.b);
        return;
    }
    rgb[0] = rgb[1] = rgb[2] = 0.8f;
}

/* assimp 5.2 loops forever on a PLY file whose header does not end in a whole
 * "end_header" line, line end included (found by tests/fuzz/fuzz_mesh.c): does head
 * (a file's first n bytes) start such a file?  PLY is what assimp takes for it:
 * "ply" after any line ends. */
#define PLY_HEADER_MAX 65536u /* bytes searched for end_header */
static int ply_header_unterminated(const unsigned char *head, size_t n)
{
    size_t i = 0;
    while (i < n && (head[i] == '\r' || head[i] == '\n' || head[i] == '\f' || head[i] == 0)) i++;
    if (n - i < 3 || tolower(head[i]) != 'p' || tolower(head[i + 1]) != 'l' || tolower(head[i + 2]) != 'y') return 0;
    for (i += 3; i + 10 <= n; i++) {
        if ((head[i - 1] != '\n' && head[i - 1] != '\r') || memcmp(head + i, "end_header", 10) != 0) continue;
        size_t e = i + 10;
        while (e < n && (head[e] == ' ' || head[e] == '\t')) e++;
        if (e < n && (head[e] == '\n' || head[e] == '\r')) return 0;
    }
    return 1;
}

/* The post-processing of both loaders: triangles only, one flat list, checked by
 * assimp.  The validation runs at import (as aiImportFile(path, MESH_AI_FLAGS) runs
 * it), the other steps after mesh_from_scene has checked the faces. */
#define MESH_AI_FLAGS (aiProcess_Triangulate | aiProcess_JoinIdenticalVertices | aiProcess_PreTransformVertices | \
                       aiProcess_SortByPType | aiProcess_ValidateDataStructure)
#define MESH_AI_IMPORT aiProcess_ValidateDataStructure

/* assimp 5.2 (Debian's, assertions on) aborts in its triangulation on a mesh marked
 * as having polygons with none among its faces, as its PLY importer makes of a face
 * with no vertices (found by fuzz_mesh.c).  What, if anything, would trip it. */
static const char *ai_faces_malformed(const struct aiScene *sc)
{
    for (unsigned i = 0; i < sc->mNumMeshes; i++) {
        const struct aiMesh *am = sc->mMeshes[i];
        unsigned types = 0;
        for (unsigned fi = 0; fi < am->mNumFaces; fi++) {
            unsigned n = am->mFaces[fi].mNumIndices;
            if (n == 0 || !am->mFaces[fi].mIndices) return "a face with no vertices";
            types |= n == 1 ? aiPrimitiveType_POINT : n == 2 ? aiPrimitiveType_LINE
                   : n == 3 ? aiPrimitiveType_TRIANGLE : aiPrimitiveType_POLYGON;
        }
        if ((am->mPrimitiveTypes & aiPrimitiveType_POLYGON) && !(types & aiPrimitiveType_POLYGON))
            return "polygons announced but none among the faces";
    }
    return NULL;
}

static int mesh_from_scene(const struct aiScene *sc, const char *path, struct mesh *m, char *err, size_t errlen);

int mesh_load(const char *path, struct mesh *m, char *err, size_t errlen)
{
    memset(m, 0, sizeof *m);
    if (!path) {
        snprintf(err, errlen, "no mesh file given");
        return MESH_E_ARG;
    }
    struct stat st;
    if (stat(path, &st) != 0) {
        snprintf(err, errlen, "%s: cannot open: %s", path, strerror(errno));
        return MESH_E_OPEN;
    }
    if (!S_ISREG(st.st_mode)) {
        snprintf(err, errlen, "%s: cannot open: not a regular file", path);
        return MESH_E_OPEN;
    }
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(err, errlen, "%s: cannot open: %s", path, strerror(errno));
        return MESH_E_OPEN;
    }
    unsigned char *head = malloc(PLY_HEADER_MAX);
    size_t nhead = head ? fread(head, 1, PLY_HEADER_MAX, f) : 0;
    fclose(f);
    int unterminated = head && ply_header_unterminated(head, nhead);
    free(head);
    if (unterminated) {
        snprintf(err, errlen, "%s: a PLY file whose header has no end_header line (ended by a line end) in its first %u bytes", path,
                 PLY_HEADER_MAX);
        return MESH_E_FORMAT;
    }

    const struct aiScene *sc = aiImportFile(path, MESH_AI_IMPORT);
    if (!sc) {
        snprintf(err, errlen, "%s: not a mesh file assimp can read: %s", path, aiGetErrorString());
        return MESH_E_FORMAT;
    }
    return mesh_from_scene(sc, path, m, err, errlen);
}

int mesh_load_memory(const void *data, size_t len, const char *hint, struct mesh *m, char *err, size_t errlen)
{
    memset(m, 0, sizeof *m);
    const char *name = hint && *hint ? hint : "mesh data";
    if (!data || len == 0 || len > UINT_MAX) {
        snprintf(err, errlen, "%s: %zu bytes in memory is no mesh", name, len);
        return MESH_E_ARG;
    }
    if (ply_header_unterminated(data, len < PLY_HEADER_MAX ? len : PLY_HEADER_MAX)) {
        snprintf(err, errlen, "%s: PLY data whose header has no end_header line (ended by a line end) in its first %u bytes", name,
                 PLY_HEADER_MAX);
        return MESH_E_FORMAT;
    }
    const struct aiScene *sc = aiImportFileFromMemory(data, (unsigned)len, MESH_AI_IMPORT, hint ? hint : "");
    if (!sc) {
        snprintf(err, errlen, "%s: not a mesh assimp can read: %s", name, aiGetErrorString());
        return MESH_E_FORMAT;
    }
    return mesh_from_scene(sc, name, m, err, errlen);
}

/* Check and post-process an imported scene, copy every triangle into m (zeroed) and
 * release the scene; path names the mesh in messages. */
static int mesh_from_scene(const struct aiScene *sc, const char *path, struct mesh *m, char *err, size_t errlen)
{
    const char *why = ai_faces_malformed(sc);
    if (why) {
        snprintf(err, errlen, "%s: not a mesh assimp can read: %s", path, why);
        aiReleaseImport(sc);
        return MESH_E_FORMAT;
    }
    sc = aiApplyPostProcessing(sc, MESH_AI_FLAGS & ~MESH_AI_IMPORT); /* releases the scene on failure */
    if (!sc) {
        snprintf(err, errlen, "%s: not a mesh assimp can read: %s", path, aiGetErrorString());
        return MESH_E_FORMAT;
    }
    /* Count, with the limits checked in 64 bits so nothing wraps. */
    uint64_t nv = 0, nt = 0;
    int colored = 0;
    for (unsigned i = 0; i < sc->mNumMeshes; i++) {
        const struct aiMesh *am = sc->mMeshes[i];
        if (!(am->mPrimitiveTypes & aiPrimitiveType_TRIANGLE)) continue;
        nv += am->mNumVertices;
        for (unsigned fi = 0; fi < am->mNumFaces; fi++) nt += am->mFaces[fi].mNumIndices == 3;
        colored |= ai_mesh_has_color(sc, am);
    }
    int rc;
    if (nt == 0) {
        snprintf(err, errlen, "%s: contains no triangles", path);
        rc = MESH_E_EMPTY;
        goto fail;
    }
    if (nv > MESH_MAX_VERTS || nt > MESH_MAX_TRIS) {
        snprintf(err, errlen, "%s: %llu vertices and %llu triangles exceed the limit of %u each", path,
                 (unsigned long long)nv, (unsigned long long)nt, MESH_MAX_VERTS);
        rc = MESH_E_LIMIT;
        goto fail;
    }
    char aerr[200];
    rc = mesh_alloc(m, (uint32_t)nv, (uint32_t)nt, colored, aerr, sizeof aerr);
    if (rc != MESH_OK) {
        snprintf(err, errlen, "%s: %s", path, aerr);
        goto fail;
    }

    uint32_t vbase = 0, t = 0;
    for (unsigned i = 0; i < sc->mNumMeshes; i++) {
        const struct aiMesh *am = sc->mMeshes[i];
        if (!(am->mPrimitiveTypes & aiPrimitiveType_TRIANGLE)) continue;
        for (unsigned v = 0; v < am->mNumVertices; v++) {
            m->verts[vbase + v][0] = am->mVertices[v].x;
            m->verts[vbase + v][1] = am->mVertices[v].y;
            m->verts[vbase + v][2] = am->mVertices[v].z;
        }
        for (unsigned fi = 0; fi < am->mNumFaces; fi++) {
            const struct aiFace *fc = &am->mFaces[fi];
            if (fc->mNumIndices != 3) continue;
            for (int k = 0; k < 3; k++) m->tris[t][k] = vbase + fc->mIndices[k];
            if (m->colors) ai_face_color(sc, am, fc, m->colors[t]);
            t++;
        }
        vbase += am->mNumVertices;
    }
    aiReleaseImport(sc);
    sc = NULL;
    rc = mesh_validate(m, aerr, sizeof aerr);
    if (rc != MESH_OK) {
        snprintf(err, errlen, "%s: %s", path, aerr);
        mesh_free(m);
    }
    return rc;

fail:
    if (sc) aiReleaseImport(sc);
    mesh_free(m);
    return rc;
}
