/*
 * render.h - driving a render on the board from the host: the float camera turned
 * into the jig's fixed-point camera record, the scene and camera loaded by DMA,
 * the chips programmed, the image traced tile by tile (a tile is what fits the
 * jig's 2 MiB SRAM), and the per-pixel results read back.  With a shading table
 * the shader chip (FPGA 3, our extension) turns each tile's results into RGB8,
 * read back by DMA too.  Plus the host-side bit-exact reference the results are
 * checked against, and `tm3 render` (hostdrv/cli/cmd_render.c).  docs/render.md.
 *
 * Plugging in another target (the bounding hierarchy unit): set
 * render_opts.target_chip to its chip, and the two hooks - setup_target, called
 * once after the scene, the camera and the shading table are loaded and the isect
 * unit is programmed, before the first tile (load the node table, program the
 * unit); after_tile, called after each tile's run (read the unit's counter block
 * into render_result: node_tests, triangle_tests with their have_ flags).  The
 * scene image is the caller's: for a hierarchy it is hier_image.geometry, and the
 * shading table is built in record order (render_shade_table_build's tri_order).
 */
#ifndef RENDER_H
#define RENDER_H

#include <stddef.h>
#include <stdint.h>

#include "isect.h"
#include "isect_wt.h"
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

/* The shader's SRAM (chip 3): table at 0 (at most 1 + 87380 words = 699,048 bytes),
 * status words, framebuffer in the upper MiB (room for 349,525 pixels > a tile). */
#define RENDER_SHADER_TABLE_ADDR 0u
#define RENDER_SHADER_STATUS_ADDR 0xf0000u
#define RENDER_SHADER_FB_ADDR 0x100000u
/* The isect unit's counter block: the last 64 bytes of its SRAM (if the scene leaves them). */
#define RENDER_ISECT_STATS_ADDR (TM3_SRAM_BYTES - 64u)

#define RENDER_PROGRESS_MS 200 /* progress hook period while a tile runs */

/* Shading defaults (docs/render.md). */
#define RENDER_DEFAULT_RGB 0xc8c8c8u     /* surface colour of a mesh without colours */
#define RENDER_DEFAULT_AMBIENT 51u       /* 51/256 = 0.2 of the surface colour */
#define RENDER_DEFAULT_BACKGROUND 0x1e2430u

struct render_view {
    double eye[3], look_at[3], up[3]; /* scene units */
    double vfov_deg;                  /* vertical field of view, (0, 180) */
    uint32_t width, height;           /* pixels, 1 .. TM3_IMAGE_MAX_DIM */
};

/* The shading table of the shader chip, as loaded at RENDER_SHADER_TABLE_ADDR:
 * header word + one record per triangle record (protocol/model/tm3_render.h). */
struct render_shade_table {
    uint8_t *bytes;  /* 8 * (1 + count) bytes, little-endian words */
    size_t len;
    uint32_t count;
};

struct render_result;

/* A board profile (docs/architecture.md, "Board profiles"): the hardware a render
 * models.  "prototype" is the Transmogrifier-3a of the paper's Table 1 (50 MHz, one
 * intersection pipe reading a record in 3 cycles, 2 hierarchy controllers);
 * "enhanced" the system of paper section 6 (100 MHz, two memory banks: 2 pipes,
 * 1-cycle reads, 6 controllers).  The profile changes timing, never an image. */
struct render_profile {
    const char *name;
    uint32_t clock_hz;             /* how long one board cycle is; 0: the board's CLOCK_HZ */
    uint32_t isect_pipes;          /* render_opts.isect_pipes (0: the board's 1) */
    uint32_t isect_read_cycles;    /* render_opts.isect_read_cycles (0: the board's 3) */
    uint32_t controllers;          /* hierarchy controllers unless --controllers says */
};
/* The profile called name, NULL if there is none; render_profile_at(i) lists them
 * (NULL past the last). */
const struct render_profile *render_profile_find(const char *name);
/* Profile i, in order (NULL past the last). */
const struct render_profile *render_profile_at(unsigned i);

struct render_opts {
    uint32_t fidelity;  /* TM3_FIDELITY_CYCLE or TM3_FIDELITY_FAST */
    uint32_t credits;   /* ray groups in flight from the jig, 1..8 */
    int timeout_ms;     /* per tile run; <= 0: the driver's timeout */
    /* Called after each tile, and every RENDER_PROGRESS_MS while a tile runs. */
    void (*progress)(void *ctx, uint64_t done_pixels, uint64_t total_pixels);
    void *progress_ctx;
    uint32_t tile_rows; /* image rows per tile; 0: as many as the jig's SRAM holds */
    /* Board profile of the isect unit (docs/architecture.md, "Board profiles"): 0, 0 =
     * the prototype (1 pipe, 3 cycles per record); the enhanced system is 2, 1. */
    uint32_t isect_pipes, isect_read_cycles;
    /* Divider quotient bits of the isect unit, 16..31 (0: 31; TM3_ISECT_DIV_BITS). */
    uint32_t isect_div_bits;
    /* Intersection method of the isect unit: TM3_METHOD_PAPER (0, the default) or
     * TM3_METHOD_WATERTIGHT (fast fidelity only; TM3_ISECT_METHOD, docs/datapath.md §9). */
    uint32_t isect_method;
    /* Inter-chip link latency for the render in cycles, TM3_LINK_LATENCY_MIN..MAX
     * (register LINK_LATENCY, boards with TM3_FEAT_LINK_LATENCY); 0: the board's
     * as it is.  render_run writes it before the first tile and leaves it so:
     * putting the board's earlier latency back is the caller's (render_link_latency_set). */
    uint32_t link_latency;
    /* Temporal decoupling for the render: the chips' window in cycles,
     * 1..TM3_SYNC_QUANTUM_MAX (register SYNC_QUANTUM, boards with TM3_FEAT_QUANTUM;
     * docs/protocol.md §3); 0: the board's as it is (its reset value 0 is the exact
     * channel clocks).  render_run writes it before the first tile and leaves it so:
     * putting the board's earlier value back is the caller's (render_quantum_set,
     * which also sets 0). */
    uint32_t quantum;
    /* Untimed runs (register UNTIMED, boards with TM3_FEAT_UNTIMED; docs/protocol.md
     * §3): 1 = the chips do the same work (same pixels and counts of tests) but model
     * no time, so the cycle counts of the result mean nothing; the tiles are the
     * same as a timed render's.  0 = timed.  render_run writes it, 0 or 1, before
     * the first tile on a board that has the register (a timed render is timed
     * whatever the board had) and leaves it so: putting the board's earlier value
     * back is the caller's (render_untimed_set). */
    uint32_t untimed;
    /* Shading: NULL = none (the shader chip is reset to blank and takes no part). */
    const struct render_shade_table *shade;
    uint32_t light;      /* SHADER_LIGHT, packed (render_light_pack) */
    uint32_t ambient;    /* 0..256 */
    uint32_t background; /* 0xRRGGBB */
    /* Target of the jig's ray groups: RENDER_CHIP_ISECT = brute force over all
     * triangles (no hooks needed), or a unit the hooks set up (see the top). */
    uint32_t target_chip;
    int (*setup_target)(void *ctx, tm3drv *d, char *err, size_t errlen);
    int (*after_tile)(void *ctx, tm3drv *d, struct render_result *out, char *err, size_t errlen);
    void *target_ctx;
};

struct render_result {
    struct tm3_hit *hits;     /* width * height, row-major (caller frees with free()) */
    uint64_t run_cycles;      /* sum of RUN_CYCLES over the tiles */
    uint32_t link_latency;    /* LINK_LATENCY read back before the first tile: the runs' link
                                 latency in cycles; 0 if the board lacks TM3_FEAT_LINK_LATENCY */
    int have_quantum;         /* the board has TM3_FEAT_QUANTUM; else the two below are 0 */
    uint32_t quantum;         /* SYNC_QUANTUM read back before the first tile: 0 = exact channel
                                 clocks, else the runs' window in cycles */
    uint64_t late_messages;   /* RUN_LATE summed over the chips and tiles: messages handled
                                 after their arrival cycle (0 when quantum is 0) */
    uint32_t untimed;         /* UNTIMED read back before the first tile (0 on a board without
                                 TM3_FEAT_UNTIMED): 1 = the cycle counts here mean nothing */
    uint64_t jig_cycles;      /* sum over tiles of the jig's first-ray-to-last-result count */
    uint32_t tiles;
    uint8_t *rgb;             /* width * height * 3 RGB8 from the shader, NULL without shading (free()) */
    uint64_t shaded_hits;     /* pixels the shader found a triangle for (sum of its status words) */
    /* Counters from the chips' counter blocks, summed over tiles; have_* = 0: not
     * reported (the unit does not write the block), the value is then 0. */
    int have_isect_stats;
    uint64_t isect_requests, isect_records, isect_tests, isect_busy_cycles; /* TM3_IS_* */
    int have_triangle_tests;  /* brute force: = isect_tests; else set by after_tile */
    uint64_t triangle_tests;
    int have_node_tests;      /* brute force: 0 (no bounding objects); else set by after_tile */
    uint64_t node_tests;
    /* Each chip's run counters (SYNC_STEPS .. RUN_CPU_NS, TM3_FEAT_RUN_STATS; late:
     * RUN_LATE, TM3_FEAT_QUANTUM, 0 without), read
     * after each tile's run and summed over the tiles, for the chips in chips_in_runs
     * (bit i: chip i took part; a chip reset to blank does not, its sums stay 0).
     * have_chip_runs 0: the board lacks the feature, everything here is 0. */
    int have_chip_runs;
    uint32_t chips_in_runs;
    struct tm3drv_run_stats chip_runs[TM3_NUM_CHIPS];
};

/* A view's float camera basis: forward f, right r, down dn (unit vectors,
 * right-handed: f x r points down the image) and the half extents tx, ty of the
 * image plane at distance 1.  The one definition the board's camera record, the
 * double references and the POV-Ray export are all built from. */
struct render_basis {
    double f[3], r[3], dn[3], tx, ty;
};
/* The view's size, field of view and coordinates are in range: 0, or -1 with the
 * reason in err ("image size ...", "field of view ...", "the camera has ..."). */
int render_view_check(const struct render_view *v, char *err, size_t errlen);
/* The basis of a checked view: 0, -1 (the eye is the look-at point) or -2 (up is
 * parallel to the view direction). */
int render_view_basis(const struct render_view *v, struct render_basis *b);
/* render_view_check, then render_view_basis with its failure in words ("the camera
 * looks at its own eye point (...)", "... up vector is parallel to its view direction"). */
int render_view_prepare(const struct render_view *v, struct render_basis *b, char *err, size_t errlen);
/* The (unnormalised) direction through the centre of pixel (x, y). */
void render_view_dir(const struct render_view *v, const struct render_basis *b, uint32_t x, uint32_t y, double d[3]);
/* The direction through image point (fx, fy) in pixels (the centre of pixel (x, y)
 * is (x + 0.5, y + 0.5)). */
void render_view_dir_at(const struct render_view *v, const struct render_basis *b, double fx, double fy, double d[3]);

/* The fixed-point camera record for `view` in the world of a compiled scene.
 * Fails (message in err) if the eye lies outside the 28-bit world. */
int render_camera(const struct scene_world *world, const struct render_view *view, struct tm3_camera *cam,
                  char *err, size_t errlen);
/* Load the scene into the isect chip and trace every pixel (brute force over all
 * triangles).  0, or negative with the message in err. */
int render_run(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam,
               const struct render_opts *opts, struct render_result *out, char *err, size_t errlen);
/* A hit's barycentrics (record id, Q1.30 u, v as the board returns them) in the
 * vertex order of its mesh face as loaded: hit = (1 - u - v) v0 + u v1 + v v2
 * (img->origin_corner; the record's own order when that is NULL). */
void render_hit_face_uv(const struct scene_image *img, const struct tm3_hit *h, double *u, double *v);
/* Host bit-exact reference for one pixel: the nearest of all triangles, with the
 * datapath widths w (NULL: isect_widths_default; isect_widths_divider for a
 * render_opts.isect_div_bits). */
void render_reference_pixel(const struct scene_image *img, const struct tm3_camera *cam, const struct isect_widths *w,
                            uint32_t x, uint32_t y, struct tm3_hit *out);
/* The same for an intersection method (render_opts.isect_method): the paper's
 * as render_reference_pixel, the watertight one by its checked one-call reference
 * isect_wt_ref. */
void render_reference_pixel_method(const struct scene_image *img, const struct tm3_camera *cam,
                                   const struct isect_widths *w, uint32_t method, uint32_t x, uint32_t y,
                                   struct tm3_hit *out);
/* Independent double-precision reference for one pixel: the float camera's ray
 * through the pixel centre against the original float mesh (brute force).
 * Returns the nearest triangle id, or UINT32_MAX for a miss; *t gets the distance. */
uint32_t render_reference_double(const struct mesh *m, const struct render_view *view, uint32_t x, uint32_t y,
                                 double *t);
/* The defaults: fast fidelity, 2 credits, 60 s per tile, brute force on the isect
 * chip, no shading (with the default ambient, background and a light). */
struct render_opts render_opts_default(void);
/* Set every inter-chip link's latency (register LINK_LATENCY) to `cycles`,
 * TM3_LINK_LATENCY_MIN..MAX; *was (may be NULL) gets the latency before.  0, or -1
 * with the message in err (out of range, a board without TM3_FEAT_LINK_LATENCY,
 * or the board refused: E_RUN_BUSY during a run). */
int render_link_latency_set(tm3drv *d, uint32_t cycles, uint32_t *was, char *err, size_t errlen);
/* Set the chips' temporal decoupling window (register SYNC_QUANTUM) to `cycles`,
 * 0 (exact channel clocks) .. TM3_SYNC_QUANTUM_MAX; *was (may be NULL) gets the
 * value before.  0, or -1 with the message in err (out of range, a board without
 * TM3_FEAT_QUANTUM, or the board refused: E_RUN_BUSY during a run). */
int render_quantum_set(tm3drv *d, uint32_t cycles, uint32_t *was, char *err, size_t errlen);
/* Set whether the board's runs are untimed (register UNTIMED): on 0 or 1; *was (may
 * be NULL) gets the value before.  0, or -1 with the message in err (on not 0 or 1,
 * a board without TM3_FEAT_UNTIMED, or the board refused: E_RUN_BUSY during a run). */
int render_untimed_set(tm3drv *d, uint32_t on, uint32_t *was, char *err, size_t errlen);
/* Free what render_run allocated in r (hits, rgb). */
void render_result_free(struct render_result *r);

/* The shading table for nrec triangle records: record r is mesh triangle
 * tri_order[r] (NULL: r), flat normal from the float vertices, colour from
 * m->colors or default_rgb (0xRRGGBB).  0, or -1 with the message in err. */
int render_shade_table_build(const struct mesh *m, const uint32_t *tri_order, uint32_t nrec, uint32_t default_rgb,
                             struct render_shade_table *t, char *err, size_t errlen);
/* Free the table's bytes and zero it. */
void render_shade_table_free(struct render_shade_table *t);
/* A light direction (any length > 0) as the SHADER_LIGHT parameter; -1 if zero or not finite. */
int render_light_pack(const double dir[3], uint32_t *packed);
/* The default light of a view: over the viewer's left shoulder (unit vector). */
void render_default_light(const struct render_view *v, double dir[3]);
/* Host recomputation of one shaded pixel from a result (the shader's rule); an id
 * past the table gives the background here, where the chip stops the run. */
void render_shade_reference(const struct render_shade_table *t, const struct tm3_hit *h, uint32_t light,
                            uint32_t ambient, uint32_t background, uint8_t out[3]);

#endif
