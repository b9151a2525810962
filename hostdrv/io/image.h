/*
 * image.h - writes and reads the images `tm3 render` produces: 8-bit RGB as PNG or
 * TIFF, and OpenEXR with the per-pixel hit data (triangle id, distance t,
 * barycentrics u, v) beside the colour.  This is the C face of a small C++ shim
 * over OpenImageIO (hostdrv/io/image_oiio.cpp), the one library the project uses
 * that has no C API; no C++ type or exception crosses this header.  The shim is a
 * shared module loaded on the first call that needs it (hostdrv/io/image_load.c), so
 * a tool that never touches an image does not pay OpenImageIO's start-up; writing a
 * PNG never needs it (libpng, hostdrv/io/image_png.c).  If it cannot be loaded,
 * every call that needs it fails with IMAGE_E_FORMAT and says why.
 *
 * The format comes from the file extension (case-insensitive): .png, .tif, .tiff,
 * .exr.  A write goes to a temporary file in the target directory which is renamed
 * over the path only when complete, so a failed write leaves no file behind.
 * EXR layout (docs/image.md): R, G, B as half holding the 8-bit codes / 255 (no
 * transfer function applied); "id" as uint32 (exact for every id, 0xffffffff =
 * miss); "t", "u", "v" as float.
 *
 * Error model: functions return IMAGE_OK (0) or a negative IMAGE_E_* code and
 * write a message naming the problem (the path, and OpenImageIO's own message when
 * it has one) into the caller's err buffer (err/errlen may be NULL/0).  No global
 * mutable state; calls on different files may run in different threads.
 */
#ifndef TM3_IMAGE_H
#define TM3_IMAGE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

enum image_error {
    IMAGE_OK = 0,
    IMAGE_E_USAGE = -1,  /* bad argument: NULL pointer, dimensions out of range */
    IMAGE_E_FORMAT = -2, /* unsupported extension, or file lacks the channel asked for */
    IMAGE_E_IO = -3,     /* open, write, rename or read failed; message has the cause */
    IMAGE_E_NOMEM = -4,  /* allocation failed */
};

#define IMAGE_MAX_DIM 16384u   /* width and height are 1..IMAGE_MAX_DIM */
#define IMAGE_ID_MISS 0xffffffffu /* tri_id of a pixel whose ray hit nothing */

struct image {
    uint32_t width, height;
    const uint8_t *rgb;     /* width*height*3, row-major, row 0 at the top */
    /* optional per-pixel data channels, NULL when absent (written to EXR only): */
    const uint32_t *tri_id; /* triangle id, IMAGE_ID_MISS = miss */
    const float *t, *u, *v; /* hit distance and barycentrics (NaN on a miss is fine) */
};

/* ---- public API ------------------------------------------------------------- */

/* IMAGE_OK if the image module loads (checked before long work that ends in an
 * image), else IMAGE_E_FORMAT with the reason in err. */
int image_available(char *err, size_t errlen);
/* IMAGE_OK if an image can be written to path's format: always for .png (written
 * with libpng, no module), else as image_available. */
int image_writable(const char *path, char *err, size_t errlen);
/* Write img to path in the format its extension names (see above); .png with libpng
 * in this process, the others through the module. */
int image_write(const char *path, const struct image *img, char *err, size_t errlen);
/* Read any image OpenImageIO can read as 8-bit RGB (grey is replicated, alpha and
 * other channels dropped; float data is clamped to 0..1 and rounded to 0..255).
 * *rgb is malloc'd, w*h*3 bytes; the caller frees it. */
int image_read_rgb(const char *path, uint32_t *w, uint32_t *h, uint8_t **rgb,
                   char *err, size_t errlen);
/* Read one channel by name ("R", "id", "t", ...) as float; *data is malloc'd, w*h
 * floats; the caller frees it.  Integer channels come back as their plain values
 * (an id of 7 reads 7.0f, exact below 2^24), not normalised to 0..1. */
int image_read_channel(const char *path, const char *channel, float **data,
                       uint32_t *w, uint32_t *h, char *err, size_t errlen);
/* Read one channel as uint32, exact for a uint channel such as "id" (floats are
 * rounded, NaN and out-of-range values give IMAGE_ID_MISS). */
int image_read_channel_u32(const char *path, const char *channel, uint32_t **data,
                           uint32_t *w, uint32_t *h, char *err, size_t errlen);

#ifdef __cplusplus
}
#endif

#endif
