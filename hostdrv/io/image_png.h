/*
 * image_png.h - the PNG writer image_write uses without the OpenImageIO module
 * (hostdrv/io/image_png.c, libpng): the same contract as image_write for a .png path.
 */
#ifndef TM3_IMAGE_PNG_H
#define TM3_IMAGE_PNG_H

#include "image.h"

/* Message into err (NULL/0: none), as every image call reports. */
__attribute__((format(printf, 3, 4))) void image_set_err(char *err, size_t errlen, const char *fmt, ...);
/* image_write's argument checks, for every format: IMAGE_OK or IMAGE_E_USAGE. */
int image_check_write(const char *path, const struct image *img, char *err, size_t errlen);
/* 1 if path's extension is .png (any case), else 0. */
int image_path_is_png(const char *path);
/* image_write for a .png path: 8-bit RGB with libpng, via a temporary file renamed into place. */
int image_png_write(const char *path, const struct image *img, char *err, size_t errlen);

#endif
