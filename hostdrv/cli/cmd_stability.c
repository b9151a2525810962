/*
 * cmd_stability.c - `tm3 stability [--json]`: the stability suite of issue 14
 * (hostdrv/ref/stability.h) traced and printed as Markdown tables, or as one JSON
 * object per case per line.  Needs no board.
 */
#include "cli.h"
#include "stability.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int tm3_cmd_stability(int argc, char **argv)
{
    int json = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--json")) {
            json = 1;
        } else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            printf("usage: tm3 stability [--json]\n"
                   "  Trace the stability suite (docs/results.md, \"Stability\"): generated meshes for\n"
                   "  the classic failure cases, every method on both compiles; print the tables\n"
                   "  (Markdown), or with --json one object per case per line.  Needs no board.\n");
            return 0;
        } else {
            fprintf(stderr, "tm3 stability: unknown option '%s' (see tm3 stability --help)\n", argv[i]);
            return 2;
        }
    }
    struct stab_case *c = calloc(STAB_MAX_CASES, sizeof *c);
    size_t n;
    char err[256];
    if (!c || stab_run(c, STAB_MAX_CASES, &n, err, sizeof err) != 0) {
        fprintf(stderr, "tm3 stability: %s\n", c ? err : "out of memory");
        free(c);
        return 1;
    }
    if (!json) {
        stab_markdown(stdout, c, n);
    } else {
        for (size_t i = 0; i < n; i++) {
            printf("{\"case\":\"%s\",\"continuous\":%s,\"triangles\":%u,\"rays\":%u,\"expected\":%u,"
                   "\"float_mesh_double_mt_holes\":%u,\"split_vertices\":[%u,%u],\"max_quant_error\":[%.9g,%.9g]",
                   c[i].name, c[i].continuous ? "true" : "false", c[i].triangles, c[i].rays, c[i].expected,
                   c[i].truth_holes,
                   c[i].split_vertices[0], c[i].split_vertices[1], c[i].max_quant_error[0], c[i].max_quant_error[1]);
            for (int k = 0; k < STAB_COMPILES; k++)
                for (int m = 0; m < STAB_METHODS; m++) {
                    const struct stab_cell *s = &c[i].cell[k][m];
                    static const char *const mk[STAB_METHODS] = {"fixed_mt", "fixed_wt", "double_mt", "double_wt"};
                    printf(",\"%s_%s\":{\"holes\":%u,\"hits\":%u,\"double_hits\":%u,\"depth_error_max\":%.9g,"
                           "\"depth_error_mean\":%.9g}",
                           mk[m], k ? "crack_free" : "as_today", s->holes, s->hits, s->double_hits, s->depth_err_max,
                           s->depth_err_mean);
                }
            printf("}\n");
        }
    }
    free(c);
    return 0;
}
