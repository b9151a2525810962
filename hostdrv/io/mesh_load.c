/*
 * mesh_load.c - the mesh loader (assimp C API) into a struct mesh (scenes/mesh.h).
 * The loader checks the file itself first (so a missing file says so plainly), then
 * lets assimp parse, triangulate and flatten the node hierarchy, and copies every
 * triangle into one struct mesh with checked counts.  Inputs on which assimp 5.2
 * hangs, exhausts memory, overruns its heap or aborts are refused before it sees them
 * (the PLY guard, ai_faces_malformed; docs/reliability.md).
 */
#include "mesh_load.h"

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

/* ---- PLY guard ------------------------------------------------------------------
 * assimp 5.2 trusts what a PLY file says about itself (all found by
 * tests/fuzz/fuzz_mesh.c, docs/reliability.md): it loops forever on a header that
 * does not end in a whole end_header line; allocates and loops over every element a
 * header declares however few bytes follow; overruns a heap buffer when an element is
 * declared twice; and allocates whatever a list's count in the body says (a 300-byte
 * file took 15 GB).  ply_refused checks a file for these before assimp sees it. */
#define PLY_HEADER_MAX 65536u /* bytes searched for end_header */
#define PLY_MAX_ELEMENTS 64u  /* element declarations in one header */
#define PLY_MAX_PROPS 256u    /* properties of one element */

struct ply_prop {
    unsigned list;         /* 0 scalar, 1 list */
    unsigned csize, isize; /* bytes of the list count (lists) and of a value; 0: unknown type */
    int csigned, cfloat;   /* the list count's type */
};
struct ply_elem {
    uint64_t count;
    unsigned nprops;
    size_t name_at, name_len;
    struct ply_prop prop[PLY_MAX_PROPS];
};

/* The bytes after the header: in memory, or the rest of an open file. */
struct ply_src {
    const unsigned char *mem; /* NULL: read f */
    FILE *f;
    uint64_t pos, total;      /* offset in the file, file size */
};

static int ply_getc(struct ply_src *s)
{
    if (s->pos >= s->total) return -1;
    int c = s->mem ? s->mem[s->pos] : getc(s->f);
    if (c != EOF) s->pos++;
    return c == EOF ? -1 : c;
}

static int ply_skip(struct ply_src *s, uint64_t n)
{
    if (n > s->total - s->pos) return -1;
    s->pos += n;
    return s->mem ? 0 : fseeko(s->f, (off_t)s->pos, SEEK_SET);
}

/* Bytes and signedness of a PLY type name at p (len bytes); 0 bytes if unknown. */
static unsigned ply_type(const unsigned char *p, size_t len, int *is_signed, int *is_float)
{
    static const struct { const char *name; unsigned bytes; int sign, flt; } t[] = {
        {"char", 1, 1, 0}, {"int8", 1, 1, 0}, {"uchar", 1, 0, 0}, {"uint8", 1, 0, 0},
        {"short", 2, 1, 0}, {"int16", 2, 1, 0}, {"ushort", 2, 0, 0}, {"uint16", 2, 0, 0},
        {"int", 4, 1, 0}, {"int32", 4, 1, 0}, {"uint", 4, 0, 0}, {"uint32", 4, 0, 0},
        {"float", 4, 1, 1}, {"float32", 4, 1, 1}, {"double", 8, 1, 1}, {"float64", 8, 1, 1},
    };
    for (size_t k = 0; k < sizeof t / sizeof t[0]; k++)
        if (strlen(t[k].name) == len && memcmp(t[k].name, p, len) == 0) {
            *is_signed = t[k].sign;
            *is_float = t[k].flt;
            return t[k].bytes;
        }
    return 0;
}

/* The next word of the header line at head[*e .. n): its start, *e past it. */
static size_t ply_word(const unsigned char *head, size_t n, size_t *e, size_t *len)
{
    while (*e < n && (head[*e] == ' ' || head[*e] == '\t')) (*e)++;
    size_t at = *e;
    while (*e < n && !isspace(head[*e])) (*e)++;
    *len = *e - at;
    return at;
}

static const char *ply_too_long(double count, char *why, size_t whylen)
{
    snprintf(why, whylen, "a list in its PLY data claims %.0f values, more than follow it", count);
    return why;
}

/* Walk the body (src at its first byte; fmt 1 ascii, 2 little-, 3 big-endian): every
 * list must fit in what follows it.  NULL, or why not. */
static const char *ply_body_refused(const struct ply_elem *el, unsigned nel, int fmt, struct ply_src *src, char *why,
                                    size_t whylen)
{
    for (unsigned k = 0; k < nel; k++)
        for (uint64_t i = 0; i < el[k].count; i++)
            for (unsigned j = 0; j < el[k].nprops; j++) {
                const struct ply_prop *pp = &el[k].prop[j];
                if (pp->isize == 0 || (pp->list && pp->csize == 0)) return NULL; /* assimp refuses those */
                double count = 0;
                if (fmt == 1) { /* a word; a list's count is a number */
                    int c;
                    while ((c = ply_getc(src)) >= 0 && isspace(c)) {}
                    if (c < 0) return NULL;
                    char word[64];
                    size_t w = 0;
                    for (; c >= 0 && !isspace(c); c = ply_getc(src))
                        if (w < sizeof word - 1) word[w++] = (char)c;
                    word[w] = 0;
                    if (!pp->list) continue;
                    char *end;
                    count = strtod(word, &end);
                    if (end == word) return NULL;
                    /* each value takes a digit and a separator at least */
                    if (!(count >= 0) || count > (double)(src->total - src->pos) / 2 + 1) /* NaN and < 0 too */
                        return ply_too_long(count, why, whylen);
                    for (uint64_t v = 0; v < (uint64_t)count; v++) {
                        while ((c = ply_getc(src)) >= 0 && isspace(c)) {}
                        while (c >= 0 && !isspace(c)) c = ply_getc(src);
                        if (c < 0) return NULL;
                    }
                    continue;
                }
                if (!pp->list) {
                    if (ply_skip(src, pp->isize) != 0) return NULL;
                    continue;
                }
                unsigned char b[8];
                for (unsigned q = 0; q < pp->csize; q++) {
                    int c = ply_getc(src);
                    if (c < 0) return NULL;
                    b[fmt == 2 ? q : pp->csize - 1 - q] = (unsigned char)c; /* little-endian in b */
                }
                uint64_t u = 0;
                for (unsigned q = pp->csize; q-- > 0;) u = u << 8 | b[q];
                if (pp->cfloat) {
                    if (pp->csize == 4) {
                        float fl;
                        uint32_t u32 = (uint32_t)u;
                        memcpy(&fl, &u32, sizeof fl);
                        count = fl;
                    } else {
                        memcpy(&count, &u, sizeof count);
                    }
                } else if (pp->csigned && (u >> (8 * pp->csize - 1))) {
                    count = -1; /* negative */
                } else {
                    count = (double)u;
                }
                if (!(count >= 0) || count * pp->isize > (double)(src->total - src->pos))
                    return ply_too_long(count, why, whylen);
                if (ply_skip(src, (uint64_t)count * pp->isize) != 0) return NULL;
            }
    return NULL;
}

/* Would assimp choke on this file?  head: its first n bytes; src: the whole file,
 * positioned at its start (its pos and total are used); NULL, or why (in why).  PLY is
 * what assimp takes for it: "ply" after any line ends. */
static const char *ply_refused(const unsigned char *head, size_t n, struct ply_src *src, char *why, size_t whylen)
{
    size_t i = 0;
    while (i < n && (head[i] == '\r' || head[i] == '\n' || head[i] == '\f' || head[i] == 0)) i++;
    if (n - i < 3 || tolower(head[i]) != 'p' || tolower(head[i + 1]) != 'l' || tolower(head[i + 2]) != 'y')
        return NULL;
    struct ply_elem *el = calloc(PLY_MAX_ELEMENTS, sizeof *el);
    if (!el) return NULL; /* assimp will run short of memory before we would */
    unsigned nel = 0;
    int fmt = 0;
    uint64_t declared = 0; /* element instances, saturating */
    const char *res = NULL;
    for (i += 3; i < n; i++) {
        if (head[i - 1] != '\n' && head[i - 1] != '\r') continue;
        size_t e = i, len, at = ply_word(head, n, &e, &len);
        if (at != i) continue; /* assimp wants keywords at the start of the line */
        if (len == 6 && memcmp(head + at, "format", 6) == 0) {
            at = ply_word(head, n, &e, &len);
            fmt = len == 5 && memcmp(head + at, "ascii", 5) == 0 ? 1
                : len == 20 && memcmp(head + at, "binary_little_endian", 20) == 0 ? 2
                : len == 17 && memcmp(head + at, "binary_big_endian", 17) == 0 ? 3 : 0;
        } else if (len == 7 && memcmp(head + at, "element", 7) == 0) {
            at = ply_word(head, n, &e, &len);
            for (unsigned k = 0; k < nel; k++)
                if (el[k].name_len == len && memcmp(head + el[k].name_at, head + at, len) == 0) {
                    snprintf(why, whylen, "its PLY header declares element \"%.*s\" twice", (int)(len > 40 ? 40 : len),
                             (const char *)head + at);
                    res = why;
                    goto done;
                }
            if (nel == PLY_MAX_ELEMENTS) {
                snprintf(why, whylen, "its PLY header declares more than %u elements", PLY_MAX_ELEMENTS);
                res = why;
                goto done;
            }
            struct ply_elem *x = &el[nel++];
            x->name_at = at;
            x->name_len = len;
            at = ply_word(head, n, &e, &len);
            for (size_t d = at; d < at + len && isdigit(head[d]); d++)
                x->count = x->count > (UINT64_MAX - 9) / 10 ? UINT64_MAX : x->count * 10 + (uint64_t)(head[d] - '0');
            declared = declared > UINT64_MAX - x->count ? UINT64_MAX : declared + x->count;
        } else if (len == 8 && memcmp(head + at, "property", 8) == 0 && nel > 0) {
            struct ply_elem *x = &el[nel - 1];
            if (x->nprops == PLY_MAX_PROPS) {
                snprintf(why, whylen, "its PLY header gives an element more than %u properties", PLY_MAX_PROPS);
                res = why;
                goto done;
            }
            struct ply_prop *pp = &x->prop[x->nprops++];
            int sg, fl;
            at = ply_word(head, n, &e, &len);
            if (len == 4 && memcmp(head + at, "list", 4) == 0) {
                pp->list = 1;
                at = ply_word(head, n, &e, &len);
                pp->csize = ply_type(head + at, len, &pp->csigned, &pp->cfloat);
                at = ply_word(head, n, &e, &len);
            }
            pp->isize = ply_type(head + at, len, &sg, &fl);
        } else if (len == 10 && memcmp(head + at, "end_header", 10) == 0) {
            while (e < n && (head[e] == ' ' || head[e] == '\t')) e++;
            if (e == n || (head[e] != '\n' && head[e] != '\r')) continue;
            e += e + 1 < n && head[e] == '\r' && head[e + 1] == '\n' ? 2 : 1;
            uint64_t body = src->total > e ? src->total - e : 0;
            if (declared > body) { /* every element instance takes a byte at least */
                snprintf(why, whylen, "its PLY header declares %llu elements, but only %llu bytes follow it",
                         (unsigned long long)declared, (unsigned long long)body);
                res = why;
            } else if (fmt && ply_skip(src, e) == 0) {
                res = ply_body_refused(el, nel, fmt, src, why, whylen);
            }
            goto done;
        }
    }
    snprintf(why, whylen, "a PLY header with no end_header line (with its line end) in its first %u bytes",
             PLY_HEADER_MAX);
    res = why;
done:
    free(el);
    return res;
}

/* The post-processing of both loaders: triangles only, one flat list, checked by
 * assimp.  Not aiProcess_JoinIdenticalVertices: it merges vertices closer than an
 * epsilon, which collapsed small meshes (issue 14); join_equal_vertices does it exactly.  The validation runs at import (as aiImportFile(path, MESH_AI_FLAGS) runs
 * it), the other steps after mesh_from_scene has checked the faces. */
#define MESH_AI_FLAGS (aiProcess_Triangulate | aiProcess_PreTransformVertices | aiProcess_SortByPType | \
                       aiProcess_ValidateDataStructure)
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

/* A float's bits with -0 as +0, so equal coordinates have equal keys. */
static uint32_t coord_key(float f)
{
    uint32_t u;
    if (f == 0.0f) f = 0.0f;
    memcpy(&u, &f, sizeof u);
    return u;
}

static uint64_t vert_hash(const float v[3])
{
    uint64_t h = 0xcbf29ce484222325ull;
    for (int k = 0; k < 3; k++) h = (h ^ coord_key(v[k])) * 0x100000001b3ull;
    return h ^ h >> 29;
}

/* Merge vertices whose three coordinates are equal (never merely close), renumber
 * the triangles, count the merged copies in m->joined_vertices.  m must be valid. */
static int join_equal_vertices(struct mesh *m, char *err, size_t errlen)
{
    size_t cap = 16;
    while (cap < 2 * (size_t)m->nverts) cap *= 2;
    uint32_t *slot = malloc(cap * sizeof *slot), *remap = malloc((size_t)(m->nverts ? m->nverts : 1) * sizeof *remap);
    if (!slot || !remap) {
        free(slot);
        free(remap);
        snprintf(err, errlen, "out of memory joining %u vertices", m->nverts);
        return MESH_E_NOMEM;
    }
    memset(slot, 0xff, cap * sizeof *slot);
    uint32_t kept = 0;
    for (uint32_t i = 0; i < m->nverts; i++) {
        size_t h = (size_t)vert_hash(m->verts[i]) & (cap - 1);
        for (;; h = (h + 1) & (cap - 1)) {
            if (slot[h] == UINT32_MAX) {
                memmove(m->verts[kept], m->verts[i], sizeof m->verts[0]);
                slot[h] = kept;
                remap[i] = kept++;
                break;
            }
            const float *a = m->verts[slot[h]], *b = m->verts[i];
            if (a[0] == b[0] && a[1] == b[1] && a[2] == b[2]) {
                remap[i] = slot[h];
                break;
            }
        }
    }
    for (uint32_t t = 0; t < m->ntris; t++)
        for (int k = 0; k < 3; k++) m->tris[t][k] = remap[m->tris[t][k]];
    m->joined_vertices = m->nverts - kept;
    m->nverts = kept;
    free(slot);
    free(remap);
    return MESH_OK;
}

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
    char why[160];
    struct ply_src src = {NULL, f, 0, (uint64_t)st.st_size};
    const char *refused = head && fseeko(f, 0, SEEK_SET) == 0 ? ply_refused(head, nhead, &src, why, sizeof why) : NULL;
    fclose(f);
    free(head);
    if (refused) {
        snprintf(err, errlen, "%s: %s", path, refused);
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
    char why[160];
    struct ply_src src = {data, NULL, 0, len};
    const char *refused = ply_refused(data, len < PLY_HEADER_MAX ? len : PLY_HEADER_MAX, &src, why, sizeof why);
    if (refused) {
        snprintf(err, errlen, "%s: %s", name, refused);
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
    uint64_t nv = 0, nt = 0, npoints = 0, nlines = 0;
    int colored = 0;
    for (unsigned i = 0; i < sc->mNumMeshes; i++) {
        const struct aiMesh *am = sc->mMeshes[i];
        for (unsigned fi = 0; fi < am->mNumFaces; fi++) {
            npoints += am->mFaces[fi].mNumIndices == 1;
            nlines += am->mFaces[fi].mNumIndices == 2;
        }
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
    if (rc == MESH_OK) rc = join_equal_vertices(m, aerr, sizeof aerr);
    if (rc != MESH_OK) {
        snprintf(err, errlen, "%s: %s", path, aerr);
        mesh_free(m);
        return rc;
    }
    /* <= nt <= MESH_MAX_TRIS faces each */
    m->dropped_points = (uint32_t)(npoints > UINT32_MAX ? UINT32_MAX : npoints);
    m->dropped_lines = (uint32_t)(nlines > UINT32_MAX ? UINT32_MAX : nlines);
    return rc;

fail:
    if (sc) aiReleaseImport(sc);
    mesh_free(m);
    return rc;
}
