/*
 * render_library.c - a program other than `tm3` that renders through the libraries
 * alone (docs/render.md "Rendering from your own program"): build a paper scene,
 * compile it for the board, start an embedded board, trace every pixel by brute
 * force on the intersection chip, check each pixel against the host's bit-exact
 * reference, and write a PGM depth image.  `make` builds it as build/example-render:
 *
 *     build/example-render [--board SOCKET] [SCENE [SIZE [OUT.pgm]]]   (default: sphere 64 example.pgm)
 *
 * --board renders on the standing board serving SOCKET (tm3emu --socket) instead.
 * In the tree it links libtm3render (compile, camera, render_run), libtm3driver (the
 * board), libtm3scenes (the paper's scenes) and libtm3model (the shared bit-exact
 * model); against an installed libtm3 it builds with just
 *
 *     cc render_library.c $(pkg-config --cflags --libs tm3)
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "render.h"
#include "scene_compile.h"
#include "scenes.h"
#include "tm3drv.h"

int main(int argc, char **argv)
{
    const char *prog = argv[0], *board = NULL;
    if (argc > 2 && !strcmp(argv[1], "--board")) {
        board = argv[2];
        argv += 2;
        argc -= 2;
    }
    const char *name = argc > 1 ? argv[1] : "sphere", *out = argc > 3 ? argv[3] : "example.pgm";
    long size = argc > 2 ? strtol(argv[2], NULL, 10) : 64;
    if (argc > 4 || size < 1 || size > 1024) {
        fprintf(stderr, "usage: %s [--board SOCKET] [SCENE [SIZE (1..1024) [OUT.pgm]]]\n", prog);
        return 2;
    }
    argv[0] = (char *)prog;
    char err[512];
    struct mesh mesh;
    struct scene_camera sc;
    if (scene_build(name, &mesh, &sc, err, sizeof err) != 0) {
        fprintf(stderr, "%s: %s\n", argv[0], err);
        return 1;
    }
    /* 1. compile the mesh into the board's SRAM image (paper §4.1 formats) */
    struct scene_opts so = scene_opts_default();
    so.fill = scene_fill_to_include(&mesh, (const double(*)[3])sc.eye, 1, 1.0); /* the eye inside the world */
    struct scene_image img;
    if (scene_compile(&mesh, &so, &img, err, sizeof err) != SCENE_OK) {
        fprintf(stderr, "%s: compile: %s\n", argv[0], err);
        mesh_free(&mesh);
        return 1;
    }
    /* 2. the camera record in the compiled scene's fixed-point world */
    struct render_view view = {.vfov_deg = sc.fov_y_deg, .width = (uint32_t)size, .height = (uint32_t)size};
    memcpy(view.eye, sc.eye, sizeof view.eye);
    memcpy(view.look_at, sc.look_at, sizeof view.look_at);
    memcpy(view.up, sc.up, sizeof view.up);
    struct tm3_camera cam;
    int rc = 1;
    tm3drv *d = NULL;
    struct render_result res = {0};
    if (render_camera(&img.world, &view, &cam, err, sizeof err) != 0) {
        fprintf(stderr, "%s: camera: %s\n", argv[0], err);
        goto out;
    }
    /* 3. a standing board, or an embedded one (tm3emu beside this program or an
     * installed libtm3, or $TM3EMU), and the render */
    d = board ? tm3drv_open(board, 10000, err, sizeof err) : tm3drv_open_embedded(NULL, 10000, err, sizeof err);
    if (!d) {
        fprintf(stderr, "%s: board: %s\n", argv[0], err);
        goto out;
    }
    struct render_opts ro = render_opts_default(); /* brute force on the isect chip, no shading */
    if (render_run(d, &img, &cam, &ro, &res, err, sizeof err) != 0) {
        fprintf(stderr, "%s: render: %s\n", argv[0], err);
        goto out;
    }
    /* 4. every pixel against the host's bit-exact reference; a depth image */
    uint32_t hits = 0, mismatches = 0, tmax = 1;
    for (uint32_t i = 0; i < view.width * view.height; i++) {
        struct tm3_hit ref;
        render_reference_pixel(&img, &cam, NULL, i % view.width, i / view.width, &ref);
        if (memcmp(&ref, &res.hits[i], sizeof ref)) mismatches++;
        if (res.hits[i].hit) hits++, tmax = res.hits[i].t > tmax ? res.hits[i].t : tmax;
    }
    FILE *f = fopen(out, "wb");
    if (!f) {
        perror(out);
        goto out;
    }
    fprintf(f, "P5\n%u %u\n255\n", view.width, view.height);
    for (uint32_t i = 0; i < view.width * view.height; i++)
        fputc(res.hits[i].hit ? 255 - (int)(200.0 * res.hits[i].t / tmax) : 0, f);
    if (fclose(f) != 0) {
        perror(out);
        goto out;
    }
    printf("%s %ux%u: %u of %u pixels hit, %" PRIu64 " board cycles, %u differ from the host reference; "
           "wrote %s\n", name, view.width, view.height, hits, view.width * view.height, res.run_cycles, mismatches,
           out);
    rc = mismatches ? 1 : 0;
out:
    render_result_free(&res);
    if (d) tm3drv_close(d);
    scene_image_free(&img);
    mesh_free(&mesh);
    return rc;
}
