/*
 * cmd_compile.c - `tm3 compile`: load a mesh (OBJ, PLY, ...), compile it to the
 * FPGA 0 SRAM format (paper §4.1) and print what it costs: triangles, SRAM bytes
 * per chip, quantisation error, scale histogram; optionally write the image.
 * Exit 0 when the scene compiles, 1 (message on stderr) when it does not, 2 on a
 * usage error (the message and the usage on stderr), as the other tm3 commands.
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "cli_scene.h"
#include "mesh_load.h"
#include "scene_compile.h"

#define EXIT_FAIL 1
#define EXIT_USAGE 2

static void usage(FILE *f)
{
    fprintf(f,
            "usage: tm3 compile FILE [--json] [--fill F] [--rounding crack-free|per-triangle] [-o IMAGE]\n"
            "  Compile a triangle mesh (OBJ, PLY or any format assimp reads) into the\n"
            "  ray-triangle unit's SRAM format and report its cost.\n"
            "  --json     print one JSON object: triangles, sram_bytes, max_quant_error,\n"
            "             mean_quant_error (world units), scale_histogram [x1,x16,x256,x4096],\n"
            "             degenerate_after_quantisation and what loading did: dropped_points,\n"
            "             dropped_lines, joined_vertices, degenerate_as_loaded, imprecise_vertices\n"
            "  --fill F   longest scene side as a fraction of the largest triangle edge\n"
            "             (default 1.0: every triangle fits; at most %.4f)\n"
            "  --rounding crack-free|per-triangle\n"
            "             crack-free (default): snap every vertex to the grid of the coarsest\n"
            "             scale of its triangles, so it decodes to one point in all of them\n"
            "             and no ray passes between two triangles (docs/datapath.md §5);\n"
            "             per-triangle: each triangle rounds its offsets on its own, as the\n"
            "             paper's format allows (smaller vertex error; cracks can open).\n"
            "             --watertight is crack-free\n"
            "  -o IMAGE   write the SRAM image (load at chip SRAM address 0)\n"
            "  --help     this text\n"
            "exit status: 0 compiled, 1 failed (unreadable mesh, scene does not compile,\n"
            "unwritable image), 2 usage error\n",
            SCENE_FILL_MAX);
}

static int write_image(const char *path, const struct scene_image *img, char *err, size_t errlen)
{
    FILE *f = fopen(path, "wb");
    if (!f) {
        snprintf(err, errlen, "%s: cannot create: %s", path, strerror(errno));
        return -1;
    }
    size_t n = fwrite(img->sram, 1, img->len, f);
    int bad = n != img->len;
    if (fclose(f) != 0) bad = 1;
    if (bad) {
        snprintf(err, errlen, "%s: write failed: %s", path, strerror(errno));
        return -1;
    }
    return 0;
}

int tm3_cmd_compile(int argc, char **argv)
{
    const char *file = NULL, *out = NULL;
    int json = 0;
    struct scene_opts opts = scene_opts_default();
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        char why[128];
        int rounded, takes = 0;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            return 0;
        } else if (!strcmp(a, "--json")) {
            json = 1;
        } else if ((rounded = cli_rounding_option(a, i + 1 < argc ? argv[i + 1] : NULL, &opts.watertight, &takes,
                                                  why, sizeof why)) != 0) {
            if (rounded < 0) {
                fprintf(stderr, "tm3 compile: %s\n", why);
                usage(stderr);
                return EXIT_USAGE;
            }
            i += takes;
        } else if (!strcmp(a, "--fill") || !strcmp(a, "-o")) {
            if (i + 1 >= argc) {
                fprintf(stderr, "tm3 compile: %s needs a value\n", a);
                usage(stderr);
                return EXIT_USAGE;
            }
            const char *v = argv[++i];
            if (!strcmp(a, "-o")) {
                out = v;
            } else {
                char *end;
                errno = 0;
                opts.fill = strtod(v, &end);
                if (errno || end == v || *end) {
                    fprintf(stderr, "tm3 compile: --fill %s is not a number\n", v);
                    return EXIT_USAGE;
                }
            }
        } else if (a[0] == '-' && a[1]) {
            fprintf(stderr, "tm3 compile: unknown option %s\n", a);
            usage(stderr);
            return EXIT_USAGE;
        } else if (file) {
            fprintf(stderr, "tm3 compile: one FILE only (got %s and %s)\n", file, a);
            usage(stderr);
            return EXIT_USAGE;
        } else {
            file = a;
        }
    }
    if (!file) {
        fprintf(stderr, "tm3 compile: no FILE given\n");
        usage(stderr);
        return EXIT_USAGE;
    }

    char err[512];
    struct mesh m;
    if (mesh_load(file, &m, err, sizeof err) != MESH_OK) {
        fprintf(stderr, "tm3 compile: %s\n", err);
        return EXIT_FAIL;
    }
    struct mesh_report rep;
    mesh_report(&m, &rep);
    char prefix[600];
    snprintf(prefix, sizeof prefix, "tm3 compile: %s", file);
    mesh_report_warn(&rep, m.ntris, prefix, stderr);
    struct scene_image img;
    int rc = scene_compile(&m, &opts, &img, err, sizeof err);
    uint32_t m_nverts = m.nverts;
    mesh_free(&m);
    if (rc != SCENE_OK) {
        fprintf(stderr, "tm3 compile: %s: %s\n", file, err);
        return EXIT_FAIL;
    }
    if (img.stats.unsnapped_triangles)
        fprintf(stderr, "%s: warning: %u triangles no longer fit once snapped (they span nearly the largest "
                        "offset) and keep the per-triangle rounding, so their edges may crack; lower --fill\n",
                prefix, img.stats.unsnapped_triangles);
    if (out && write_image(out, &img, err, sizeof err) != 0) {
        fprintf(stderr, "tm3 compile: %s\n", err);
        scene_image_free(&img);
        return EXIT_FAIL;
    }
    const struct scene_stats *s = &img.stats;
    if (json) {
        printf("{\"triangles\":%u,\"sram_bytes\":%llu,\"max_quant_error\":%.9g,\"mean_quant_error\":%.9g,"
               "\"scale_histogram\":[%u,%u,%u,%u],\"degenerate_after_quantisation\":%u",
               s->triangles, (unsigned long long)s->sram_bytes, s->max_quant_error, s->mean_quant_error,
               s->scale_hist[0], s->scale_hist[1], s->scale_hist[2], s->scale_hist[3], s->degenerate);
        mesh_report_json(&rep, stdout);
        printf(",\"rounding\":\"%s\",\"watertight\":%s,\"split_vertices\":%u,\"snapped_vertices\":%u,"
               "\"unsnapped_triangles\":%u}\n",
               cli_rounding_name(opts.watertight), opts.watertight ? "true" : "false", s->split_vertices,
               s->snapped_vertices, s->unsnapped_triangles);
    } else {
        printf("%s\n", file);
        printf("  triangles         %u (%u degenerate after quantisation)\n", s->triangles, s->degenerate);
        printf("  as loaded         %u vertices (%u equal copies joined), %u degenerate triangles, %u imprecise "
               "vertices, %u points and %u lines dropped\n",
               m_nverts, rep.joined_vertices, rep.degenerate, rep.imprecise_verts, rep.dropped_points,
               rep.dropped_lines);
        printf("  sram bytes        %llu per chip (%.1f%% of %u)\n", (unsigned long long)s->sram_bytes,
               100.0 * (double)s->sram_bytes / TM3_SRAM_BYTES, TM3_SRAM_BYTES);
        printf("  world scale       %.6g world units per scene unit (fill %g)\n", img.world.scale, opts.fill);
        printf("  quant error       max %.4g, mean %.4g world units\n", s->max_quant_error,
               s->mean_quant_error);
        printf("  scale histogram   x1 %u, x16 %u, x256 %u, x4096 %u\n", s->scale_hist[0], s->scale_hist[1],
               s->scale_hist[2], s->scale_hist[3]);
        printf("  shared vertices   %u decode to more than one point (cracks can open there)%s\n", s->split_vertices,
               opts.watertight ? "" : "; --rounding crack-free (the default) snaps them");
        if (opts.watertight)
            printf("  crack-free        %u vertices snapped, %u triangles no longer fit snapped\n", s->snapped_vertices,
                   s->unsnapped_triangles);
        if (out) printf("  image             %s (%zu bytes)\n", out, img.len);
    }
    scene_image_free(&img);
    return 0;
}
