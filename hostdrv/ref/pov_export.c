/*
 * pov_export.c - a mesh and a render_view as a POV-Ray 3.7 scene (see
 * pov_export.h).  POV-Ray has no handedness of its own once right, up and
 * direction are given explicitly (and no look_at, which would rebuild right from
 * sky x direction, left-handed): its primary ray is direction + x0 right + y0 up
 * in whatever world the vectors are written in.  So the camera is our right-handed
 * basis itself - forward f, right r = f x up, image up = r x f - scaled so that
 * x0, y0 in [-1/2, 1/2] span the field of view; the mesh is written unchanged.
 * Numbers are printed so they read back exactly: %.9g for the float vertices and
 * colours, %.17g for the double camera.  docs/povray.md.
 */
#include "pov_export.h"
#include "vec3.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

struct pov_export_opts pov_export_opts_default(void)
{
    return (struct pov_export_opts){.flat_rgb = RENDER_DEFAULT_RGB, .background = RENDER_DEFAULT_BACKGROUND,
                                    .ambient = RENDER_DEFAULT_AMBIENT / 256.0};
}

const char *pov_status_name(int status)
{
    switch (status) {
    case POV_OK: return "ok";
    case POV_E_ARG: return "bad argument";
    case POV_E_MESH: return "bad mesh";
    case POV_E_IO: return "I/O error";
    case POV_E_NOMEM: return "out of memory";
    case POV_E_SPAWN: return "cannot start povray";
    case POV_E_RUN: return "povray failed";
    case POV_E_TIMEOUT: return "povray timed out";
    case POV_E_IMAGE: return "bad povray image";
    }
    return "unknown status";
}

int pov_camera_from_view(const struct render_view *v, struct pov_camera *c, char *err, size_t errlen)
{
    if (!v || !c) {
        snprintf(err, errlen, "pov camera: NULL %s", !v ? "view" : "camera");
        return POV_E_ARG;
    }
    /* The basis exactly as the board's camera record and the references take it. */
    struct render_basis bs;
    if (render_view_prepare(v, &bs, err, errlen) != 0) return POV_E_ARG;
    const double *f = bs.f, *r = bs.r, *dn = bs.dn;
    double ty = bs.ty, tx = bs.tx;
    /* Ours: d = f + px r + py dn, px = 2 tx ((x + .5) / w - .5), py = 2 ty ((y + .5) / h - .5).
     * POV-Ray's: d = D + x0 R + y0 U, x0 = (x + .5) / w - .5, y0 = .5 - (y + .5) / h.
     * So D = f, R = 2 tx r, U = -2 ty dn. */
    for (int i = 0; i < 3; i++) {
        c->location[i] = v->eye[i];
        c->direction[i] = f[i];
        c->right[i] = 2 * tx * r[i];
        c->up[i] = -2 * ty * dn[i];
    }
    /* POV-Ray's angle: |direction| = |right| / tan(angle / 2) / 2 = 1. */
    c->angle_deg = 2 * atan(tx) * 180.0 / M_PI;
    return POV_OK;
}

/* Mesh checks beyond mesh_validate: triangles present, colours finite in [0, 1]. */
static int check_mesh(const struct mesh *m, char *err, size_t errlen)
{
    if (!m->ntris || !m->nverts || !m->verts || !m->tris) {
        snprintf(err, errlen, "the mesh has no triangles");
        return POV_E_MESH;
    }
    char e[256];
    if (mesh_validate(m, e, sizeof e) != MESH_OK) {
        snprintf(err, errlen, "%s", e);
        return POV_E_MESH;
    }
    if (m->colors)
        for (uint32_t k = 0; k < m->ntris; k++)
            for (int i = 0; i < 3; i++)
                if (!(m->colors[k][i] >= 0 && m->colors[k][i] <= 1)) {
                    snprintf(err, errlen, "triangle %u has colour component %g outside [0, 1]", k,
                             (double)m->colors[k][i]);
                    return POV_E_MESH;
                }
    return POV_OK;
}

/* The 8-bit code of a colour component, as render_shade_table_build makes it. */
static uint32_t code8(float c)
{
    double cv = c;
    return !(cv > 0) ? 0 : cv >= 1 ? 255 : (uint32_t)lround(cv * 255.0);
}

static int u64_cmp(const void *pa, const void *pb)
{
    uint64_t a = *(const uint64_t *)pa, b = *(const uint64_t *)pb;
    return a < b ? -1 : a > b;
}

/* The distinct 0xRRGGBB codes of m's colours (sorted) into *pal, and each
 * triangle's palette index into *tex.  The shader colours in these 8-bit codes,
 * so POV-Ray gets the same colours and a texture_list no longer than it needs. */
static int palette(const struct mesh *m, uint32_t **pal, uint32_t *ncol, uint32_t **tex)
{
    uint64_t *k = malloc(sizeof *k * m->ntris);
    *tex = malloc(sizeof **tex * m->ntris);
    *pal = malloc(sizeof **pal * m->ntris);
    if (!k || !*tex || !*pal) {
        free(k);
        free(*tex);
        free(*pal);
        *tex = *pal = NULL;
        return -1;
    }
    for (uint32_t t = 0; t < m->ntris; t++) {
        uint64_t rgb = code8(m->colors[t][0]) << 16 | code8(m->colors[t][1]) << 8 | code8(m->colors[t][2]);
        k[t] = rgb << 32 | t;
    }
    qsort(k, m->ntris, sizeof *k, u64_cmp);
    uint32_t n = 0;
    for (uint32_t t = 0; t < m->ntris; t++) {
        uint32_t rgb = (uint32_t)(k[t] >> 32);
        if (n == 0 || (*pal)[n - 1] != rgb) (*pal)[n++] = rgb;
        (*tex)[(uint32_t)k[t]] = n - 1;
    }
    *ncol = n;
    free(k);
    return 0;
}

static void put_vec(FILE *f, const char *fmt, const double v[3])
{
    fputc('<', f);
    for (int i = 0; i < 3; i++) {
        if (i) fputc(',', f);
        fprintf(f, fmt, v[i] + 0.0); /* + 0.0: no "-0" */
    }
    fputc('>', f);
}

static void put_rgb(FILE *f, uint32_t rgb)
{
    fprintf(f, "rgb <%.9g,%.9g,%.9g>", ((rgb >> 16) & 255) / 255.0, ((rgb >> 8) & 255) / 255.0,
            (rgb & 255) / 255.0);
}

int pov_export_stream(FILE *f, const struct mesh *m, const struct render_view *v, const struct pov_export_opts *o,
                      char *err, size_t errlen)
{
    if (!f || !m || !v || !o) {
        snprintf(err, errlen, "pov export: NULL %s", !f ? "stream" : !m ? "mesh" : !v ? "view" : "options");
        return POV_E_ARG;
    }
    struct pov_camera cam;
    int rc = pov_camera_from_view(v, &cam, err, errlen);
    if (rc) return rc;
    if (!(o->ambient >= 0 && o->ambient <= 1)) {
        snprintf(err, errlen, "ambient %g is outside [0, 1]", o->ambient);
        return POV_E_ARG;
    }
    if (o->flat_rgb > 0xffffffu || o->background > 0xffffffu) {
        snprintf(err, errlen, "a colour is not 0xRRGGBB");
        return POV_E_ARG;
    }
    double light[3];
    if (o->have_light) {
        memcpy(light, o->light_dir, sizeof light);
        if (!isfinite(light[0]) || !isfinite(light[1]) || !isfinite(light[2]) || vec3_normalize(light)) {
            snprintf(err, errlen, "the light direction is zero or not finite");
            return POV_E_ARG;
        }
    } else {
        render_default_light(v, light);
    }
    if ((rc = check_mesh(m, err, errlen))) return rc;

    int per_tri = !o->silhouette && !o->flat && m->colors;
    uint32_t *pal = NULL, *tex = NULL, ncol = 0;
    if (per_tri && palette(m, &pal, &ncol, &tex)) {
        snprintf(err, errlen, "out of memory for the colours of %u triangles", m->ntris);
        return POV_E_NOMEM;
    }

    fprintf(f, "// POV-Ray 3.7 scene written by tm3 export-pov%s%s\n", o->title ? ": " : "", o->title ? o->title : "");
    fprintf(f, "// %u triangles, %u vertices; %s; camera for a %ux%u image, vertical field of view %.17g deg\n",
            m->ntris, m->nverts, o->silhouette ? "silhouette (white on black: the hit mask)" : "shaded", v->width,
            v->height, v->vfov_deg);
    fprintf(f, "// Render at exactly that size: povray +I<file> +O<out>.png +W%u +H%u +Q0 -A +WT1 -D -V +FN "
               "File_Gamma=1.0\n",
            v->width, v->height);
    fputs("// The scene's own right-handed frame (+z up in the built-in scenes) is kept; the camera's\n"
          "// explicit right = forward x up and up vectors make POV-Ray trace the same rays (docs/povray.md).\n",
          f);
    fputs("#version 3.7;\n", f);
    fputs("global_settings { assumed_gamma 1.0 ambient_light rgb <1,1,1> }\n", f);
    fputs("background { color ", f);
    put_rgb(f, o->silhouette ? 0 : o->background);
    fputs(" }\n", f);
    fputs("camera {\n  perspective\n  location ", f);
    put_vec(f, "%.17g", cam.location);
    fputs("\n  direction ", f);
    put_vec(f, "%.17g", cam.direction);
    fputs("\n  right ", f);
    put_vec(f, "%.17g", cam.right);
    fputs("\n  up ", f);
    put_vec(f, "%.17g", cam.up);
    fprintf(f, "\n  angle %.17g // horizontal field of view\n}\n", cam.angle_deg);
    if (!o->silhouette) {
        double dist = 0, pos[3];
        for (int i = 0; i < 3; i++) dist += (v->eye[i] - v->look_at[i]) * (v->eye[i] - v->look_at[i]);
        dist = 10 * sqrt(dist);
        for (int i = 0; i < 3; i++) pos[i] = v->look_at[i] + dist * light[i];
        fputs("light_source {\n  ", f);
        put_vec(f, "%.17g", pos);
        fputs(" color rgb <1,1,1>\n  parallel point_at ", f);
        put_vec(f, "%.17g", v->look_at);
        fputs("\n  shadowless\n}\n", f);
        fprintf(f, "#declare TM3_Finish = finish { ambient %.9g diffuse %.9g specular 0 phong 0 }\n", o->ambient,
                1 - o->ambient);
    }
    fputs("mesh2 {\n  vertex_vectors {\n", f);
    fprintf(f, "    %u", m->nverts);
    for (uint32_t i = 0; i < m->nverts; i++)
        fprintf(f, ",\n    <%.9g,%.9g,%.9g>", (double)m->verts[i][0], (double)m->verts[i][1], (double)m->verts[i][2]);
    fputs("\n  }\n", f);
    if (per_tri) {
        fprintf(f, "  texture_list {\n    %u", ncol);
        for (uint32_t c = 0; c < ncol; c++) {
            fputs(",\n    texture { pigment { color ", f);
            put_rgb(f, pal[c]);
            fputs(" } finish { TM3_Finish } }", f);
        }
        fputs("\n  }\n", f);
    }
    fprintf(f, "  face_indices {\n    %u", m->ntris);
    for (uint32_t k = 0; k < m->ntris; k++) {
        fprintf(f, ",\n    <%u,%u,%u>", m->tris[k][0], m->tris[k][1], m->tris[k][2]);
        if (per_tri) fprintf(f, ", %u", tex[k]);
    }
    fputs("\n  }\n", f);
    if (o->silhouette) {
        fputs("  texture { pigment { color rgb <1,1,1> } finish { ambient 1 diffuse 0 specular 0 phong 0 } }\n", f);
    } else if (!per_tri) {
        fputs("  texture { pigment { color ", f);
        put_rgb(f, o->flat_rgb);
        fputs(" } finish { TM3_Finish } }\n", f);
    }
    fputs("}\n", f);
    free(pal);
    free(tex);
    if (fflush(f) != 0 || ferror(f)) {
        snprintf(err, errlen, "write failed: %s", strerror(errno ? errno : EIO));
        return POV_E_IO;
    }
    return POV_OK;
}

int pov_export_file(const char *path, const struct mesh *m, const struct render_view *v,
                    const struct pov_export_opts *o, char *err, size_t errlen)
{
    if (!path || !*path) {
        snprintf(err, errlen, "pov export: no output path");
        return POV_E_ARG;
    }
    struct stat st;
    if (stat(path, &st) == 0 && S_ISDIR(st.st_mode)) {
        snprintf(err, errlen, "cannot write '%.400s': it is a directory", path);
        return POV_E_IO;
    }
    size_t n = strlen(path);
    char *tmp = malloc(n + 16);
    if (!tmp) {
        snprintf(err, errlen, "out of memory");
        return POV_E_NOMEM;
    }
    memcpy(tmp, path, n);
    memcpy(tmp + n, ".tmp.XXXXXX", 12);
    int fd = mkstemp(tmp);
    if (fd < 0) {
        snprintf(err, errlen, "cannot write '%.400s': %s", path, strerror(errno));
        free(tmp);
        return POV_E_IO;
    }
    (void)fchmod(fd, 0644);
    FILE *f = fdopen(fd, "w");
    if (!f) {
        snprintf(err, errlen, "cannot write '%.400s': %s", path, strerror(errno));
        close(fd);
        unlink(tmp);
        free(tmp);
        return POV_E_IO;
    }
    char e[512] = "";
    int rc = pov_export_stream(f, m, v, o, e, sizeof e);
    int close_rc = fclose(f);
    if (rc == POV_OK && close_rc != 0) {
        snprintf(e, sizeof e, "write failed: %s", strerror(errno));
        rc = POV_E_IO;
    }
    if (rc == POV_OK && rename(tmp, path) != 0) {
        snprintf(e, sizeof e, "cannot rename the temporary file over it: %s", strerror(errno));
        rc = POV_E_IO;
    }
    if (rc != POV_OK) {
        unlink(tmp);
        if (rc == POV_E_IO) snprintf(err, errlen, "cannot write '%.400s': %s", path, e);
        else snprintf(err, errlen, "%s", e);
    }
    free(tmp);
    return rc;
}
