/*
 * image_module.h - the boundary between hostdrv/io/image_load.c (C, in every tool)
 * and the OpenImageIO shim hostdrv/io/image_oiio.cpp, built as its own shared module
 * (libtm3image.so beside the tools, or in lib/tm3/ of an installed tree).  OpenImageIO pulls in some 260 shared
 * libraries, which cost every `tm3` start about half a second; loaded on demand,
 * only the commands that write or read an image pay it.  The module exports one
 * function, TM3_IMAGE_MODULE_ENTRY, returning its table; the loader checks the ABI
 * number before it calls anything.
 */
#ifndef TM3_IMAGE_MODULE_H
#define TM3_IMAGE_MODULE_H

#include "image.h"

#ifdef __cplusplus
extern "C" {
#endif

#define TM3_IMAGE_MODULE_ABI 1u
#define TM3_IMAGE_MODULE_FILE "libtm3image.so"
/* Where an installed tree keeps it, from the tools' folder (bin/ -> lib/tm3/, mk/install.mk). */
#define TM3_IMAGE_MODULE_INSTALL_DIR "../lib/tm3"
#define TM3_IMAGE_MODULE_ENTRY "tm3_image_module"

struct image_module_ops {
    unsigned abi; /* TM3_IMAGE_MODULE_ABI */
    int (*write)(const char *path, const struct image *img, char *err, size_t errlen);
    int (*read_rgb)(const char *path, uint32_t *w, uint32_t *h, uint8_t **rgb, char *err, size_t errlen);
    int (*read_channel)(const char *path, const char *channel, float **data, uint32_t *w, uint32_t *h, char *err,
                        size_t errlen);
    int (*read_channel_u32)(const char *path, const char *channel, uint32_t **data, uint32_t *w, uint32_t *h,
                            char *err, size_t errlen);
};

/* The module's entry point (defined in image_oiio.cpp). */
const struct image_module_ops *tm3_image_module(void);

#ifdef __cplusplus
}
#endif

#endif
