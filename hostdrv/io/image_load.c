/*
 * image_load.c - hostdrv/io/image.h for the C side: a PNG write goes to libpng
 * (image_png.c) and loads nothing; every other call finds the OpenImageIO
 * shim (libtm3image.so, hostdrv/io/image_oiio.cpp) beside the running executable, in
 * ../lib/tm3/ from it (an installed tree), or at $TM3_IMAGE_MODULE, loads it if this process has not yet, and calls it.  So
 * only the commands that write or read images pay OpenImageIO's start-up (about
 * 0.5 s here, hostdrv/io/image_module.h).  The module is opened RTLD_NODELETE and
 * looked up on every call rather than kept in a static: the dynamic loader holds
 * the one copy, and this file has no mutable state.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "image.h"
#include "image_module.h"
#include "image_png.h"


/* Where the module is: $TM3_IMAGE_MODULE, else beside /proc/self/exe (the build
 * tree), else TM3_IMAGE_MODULE_INSTALL_DIR from the executable's folder (an
 * installed tree, mk/install.mk) if it is there; else the path beside the
 * executable, for the message.  0 or -1. */
static int module_path(char *path, size_t len)
{
    const char *env = getenv("TM3_IMAGE_MODULE");
    if (env && *env) return snprintf(path, len, "%s", env) < (int)len ? 0 : -1;
    ssize_t n = readlink("/proc/self/exe", path, len - 1);
    if (n <= 0 || (size_t)n >= len - 1) return -1;
    path[n] = 0;
    char *slash = strrchr(path, '/');
    if (!slash) return -1;
    size_t dir = (size_t)(slash + 1 - path);
    if (snprintf(path + dir, len - dir, "%s", TM3_IMAGE_MODULE_FILE) >= (int)(len - dir)) return -1;
    if (access(path, F_OK) == 0) return 0;
    char installed[4096];
    if (snprintf(installed, sizeof installed, "%.*s%s/%s", (int)dir, path, TM3_IMAGE_MODULE_INSTALL_DIR,
                 TM3_IMAGE_MODULE_FILE) < (int)sizeof installed && access(installed, F_OK) == 0)
        return snprintf(path, len, "%s", installed) < (int)len ? 0 : -1;
    return 0;
}

/* The module's table, loading it on first use; NULL with the reason in err. */
static const struct image_module_ops *module(char *err, size_t errlen)
{
    char path[4096];
    if (module_path(path, sizeof path) != 0) {
        image_set_err(err, errlen, "image support: cannot tell where %s is (set TM3_IMAGE_MODULE)", TM3_IMAGE_MODULE_FILE);
        return NULL;
    }
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL | RTLD_NODELETE);
    if (!h) {
        const char *why = dlerror();
        image_set_err(err, errlen, "image support (OpenImageIO) is not available: %s (it is built by make beside the "
                "tools; TM3_IMAGE_MODULE may name it)", why ? why : path);
        return NULL;
    }
    const struct image_module_ops *(*entry)(void) = NULL;
    *(void **)&entry = dlsym(h, TM3_IMAGE_MODULE_ENTRY);
    const struct image_module_ops *ops = entry ? entry() : NULL;
    dlclose(h); /* NODELETE: it stays loaded; this only balances the dlopen */
    if (!ops || ops->abi != TM3_IMAGE_MODULE_ABI) {
        image_set_err(err, errlen, "image support: %s is not this build's image module (%s)", path,
                !entry ? "no " TM3_IMAGE_MODULE_ENTRY : !ops ? "no table" : "another ABI");
        return NULL;
    }
    return ops;
}

int image_available(char *err, size_t errlen) { return module(err, errlen) ? IMAGE_OK : IMAGE_E_FORMAT; }

int image_writable(const char *path, char *err, size_t errlen)
{
    return path && image_path_is_png(path) ? IMAGE_OK : image_available(err, errlen);
}

int image_write(const char *path, const struct image *img, char *err, size_t errlen)
{
    int rc = image_check_write(path, img, err, errlen); /* for every format: the module relies on it */
    if (rc != IMAGE_OK) return rc;
    if (image_path_is_png(path)) return image_png_write(path, img, err, errlen); /* no module needed */
    const struct image_module_ops *m = module(err, errlen);
    return m ? m->write(path, img, err, errlen) : IMAGE_E_FORMAT;
}

int image_read_rgb(const char *path, uint32_t *w, uint32_t *h, uint8_t **rgb, char *err, size_t errlen)
{
    const struct image_module_ops *m = module(err, errlen);
    if (!m && rgb) *rgb = NULL;
    return m ? m->read_rgb(path, w, h, rgb, err, errlen) : IMAGE_E_FORMAT;
}

int image_read_channel(const char *path, const char *channel, float **data, uint32_t *w, uint32_t *h, char *err,
                       size_t errlen)
{
    const struct image_module_ops *m = module(err, errlen);
    if (!m && data) *data = NULL;
    return m ? m->read_channel(path, channel, data, w, h, err, errlen) : IMAGE_E_FORMAT;
}

int image_read_channel_u32(const char *path, const char *channel, uint32_t **data, uint32_t *w, uint32_t *h,
                           char *err, size_t errlen)
{
    const struct image_module_ops *m = module(err, errlen);
    if (!m && data) *data = NULL;
    return m ? m->read_channel_u32(path, channel, data, w, h, err, errlen) : IMAGE_E_FORMAT;
}
