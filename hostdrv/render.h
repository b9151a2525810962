/*
 * render.h - driving a render on the board from the host: the float camera turned
 * into the jig's fixed-point camera record, the scene and camera loaded by DMA,
 * the chips programmed, the image traced tile by tile (a tile is what fits the
 * jig's 2 MiB SRAM), and the per-pixel results read back.  Plus the host-side
 * bit-exact reference the results are checked against.
 */
#ifndef RENDER_H
#define RENDER_H

#include <stddef.h>
#include <stdint.h>

#include "scene_compile.h"
#include "tm3_render.h"
#include "tm3drv.h"

/* Default chip assignment (docs/architecture.md "The four chips"). */
#define RENDER_CHIP_ISECT 0u
#define RENDER_CHIP_HIERARCHY 1u
#define RENDER_CHIP_JIG 2u
#define RENDER_CHIP_SHADER 3u

#define RENDER_JIG_CAMERA_ADDR 0u      /* camera record and status in the jig's SRAM */
#define RENDER_JIG_RESULTS_ADDR 4096u  /* tile results after it */
#define RENDER_TILE_MAX_PIXELS ((TM3_SRAM_BYTES - RENDER_JIG_RESULTS_ADDR) / TM3_HIT_BYTES)

struct render_view {
    double eye[3], look_at[3], up[3]; /* scene units */
    double vfov_deg;                  /* vertical field of view, (0, 180) */
    uint32_t width, height;           /* pixels, 1 .. TM3_IMAGE_MAX_DIM */
};

struct render_opts {
    uint32_t fidelity;  /* TM3_FIDELITY_CYCLE or TM3_FIDELITY_FAST */
    uint32_t credits;   /* ray groups in flight from the jig, 1..8 */
    int timeout_ms;     /* per tile run */
    void (*progress)(void *ctx, uint64_t done_pixels, uint64_t total_pixels);
    void *progress_ctx;
};

struct render_result {
    struct tm3_hit *hits;     /* width * height, row-major (caller frees with free()) */
    uint64_t run_cycles;      /* sum of RUN_CYCLES over the tiles */
    uint64_t jig_cycles;      /* sum over tiles of the jig's first-ray-to-last-result count */
    uint32_t tiles;
};

/* The fixed-point camera record for `view` in the world of a compiled scene.
 * Fails (message in err) if the eye lies outside the 28-bit world. */
int render_camera(const struct scene_world *world, const struct render_view *view, struct tm3_camera *cam,
                  char *err, size_t errlen);
/* Load the scene into the isect chip and trace every pixel (brute force over all
 * triangles).  0, or negative with the message in err. */
int render_run(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam,
               const struct render_opts *opts, struct render_result *out, char *err, size_t errlen);
/* Host bit-exact reference for one pixel: the nearest of all triangles. */
void render_reference_pixel(const struct scene_image *img, const struct tm3_camera *cam, uint32_t x, uint32_t y,
                            struct tm3_hit *out);
/* Independent double-precision reference for one pixel: the float camera's ray
 * through the pixel centre against the original float mesh (brute force).
 * Returns the nearest triangle id, or UINT32_MAX for a miss; *t gets the distance. */
uint32_t render_reference_double(const struct mesh *m, const struct render_view *view, uint32_t x, uint32_t y,
                                 double *t);
struct render_opts render_opts_default(void);

#endif
