/*
 * pov_compare.h - POV-Ray 3.7 as the independent baseline: run povray on an
 * exported scene (hostdrv/ref/pov_export.h) headless, single-threaded, without
 * antialiasing, under a timeout, and collect its own parse, bounding and trace
 * times from its statistics beside the wall and CPU time we measure; read its PNG
 * back (hostdrv/io/image.h) and compare a silhouette render pixel by pixel with a hit
 * mask (from reftrace_view, or the board).  Groundwork of issue 6 items 2 and 3;
 * docs/povray.md has the flags, why, and measured figures.
 *
 * povray is found as $TM3_POVRAY, else "povray" on PATH, unless the options name
 * it.  Errors: POV_OK (0) or a POV_E_* code (pov_export.h) with a message naming
 * the problem; povray's own error lines are quoted.  No global mutable state.
 */
#ifndef POV_COMPARE_H
#define POV_COMPARE_H

#include <stddef.h>
#include <stdint.h>

#include "mesh.h"
#include "pov_export.h"
#include "reftrace.h"
#include "render.h"

#define POV_DEFAULT_TIMEOUT_MS 600000 /* 10 minutes: a 512x512 paper scene takes seconds */

/* Times of one povray run.  The have_* flags say whether povray reported the
 * figure (a failed run may report none). */
struct pov_times {
    int have_parse, have_bounding, have_trace;
    double parse_s, parse_cpu_s;       /* povray's "Parse Time": wall seconds, CPU-seconds */
    double bounding_s, bounding_cpu_s; /* its "Bounding Time" (building its BVH) */
    double trace_s, trace_cpu_s;       /* its "Trace Time" */
    double wall_s;                     /* spawn to exit, measured here (includes its idle overhead) */
    double user_s, sys_s;              /* the process's CPU time (wait4's rusage) */
};

struct pov_render_opts {
    const char *povray;  /* program name or path; NULL: $TM3_POVRAY, else "povray" on PATH */
    int timeout_ms;      /* <= 0: POV_DEFAULT_TIMEOUT_MS; povray is killed after it */
    unsigned threads;    /* render threads, +WT; 0: 1 */
    unsigned quality;    /* +Q, 0..11 (default 0) */
    const char *log_path; /* NULL, or a file to receive povray's whole output */
};

struct pov_render_opts pov_render_opts_default(void);

/* Render pov_path at w x h into out_png (must end in .png) with
 *   povray +I<pov> +O<tmp>.png +W<w> +H<h> +Q0 -A +WT1 -D -V +FN File_Gamma=1.0
 * (+Q and +WT from opts).  The image goes to a temporary file in out_png's
 * directory and is renamed over out_png only when povray succeeded.  t (may be
 * NULL) gets the times.  0, or a POV_E_* with the message (quoting povray's error
 * lines) in err. */
int pov_render_ex(const struct pov_render_opts *opts, const char *pov_path, unsigned w, unsigned h,
                  const char *out_png, struct pov_times *t, char *err, size_t errlen);
/* pov_render_ex with the default options. */
int pov_render(const char *pov_path, unsigned w, unsigned h, const char *out_png, struct pov_times *t, char *err,
               size_t errlen);

/* Fill the povray-reported fields of t from its statistics text (the rest is left
 * alone); returns how many of parse, bounding, trace were found. */
int pov_parse_stats(const char *text, struct pov_times *t);

/* A pixel of a silhouette render is a hit when any channel is >= 128. */
static inline int pov_pixel_hit(const uint8_t *rgb) { return rgb[0] >= 128 || rgb[1] >= 128 || rgb[2] >= 128; }

/* The fraction of the n pixels where the silhouette rgb (n * 3 bytes) and the
 * reference ids (REFTRACE_MISS = miss) disagree on hit or miss; 0 when n == 0. */
double pov_mask_disagreement(const uint8_t *rgb, const uint32_t *ids, size_t n);

struct pov_mask_stats {
    size_t pixels;
    size_t disagree;  /* hit/miss differs */
    size_t pov_only;  /* povray hit, reference missed */
    size_t ref_only;  /* reference hit, povray missed */
    size_t off_edge;  /* disagreeing pixels none of whose 8 neighbours differs in the reference
                         from the pixel itself: not at a silhouette edge */
    size_t ref_hits, pov_hits;
};
/* The same comparison for a w x h image, with the breakdown. */
void pov_mask_compare(const uint8_t *rgb, const uint32_t *ids, uint32_t w, uint32_t h, struct pov_mask_stats *s);

/* Everything of one silhouette comparison. */
struct pov_silhouette {
    struct pov_times times;
    struct pov_mask_stats mask;
    double disagreement; /* mask.disagree / mask.pixels */
};
/* Export m's silhouette for view to pov_path, render it to png_path, trace the same
 * view with rt (NULL: a tracer is built for m) and compare.  The files are left for
 * the caller. */
int pov_silhouette_compare(const struct mesh *m, const struct render_view *view, const struct reftrace *rt,
                           const char *pov_path, const char *png_path, const struct pov_render_opts *opts,
                           struct pov_silhouette *out, char *err, size_t errlen);

#endif /* POV_COMPARE_H */
