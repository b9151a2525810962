/*
 * image_png.c - image_write's PNG path in C with libpng, so that the command users
 * run most (`tm3 render SCENE -o x.png`) does not load the OpenImageIO module and
 * the ~260 shared libraries behind it (0.35-0.4 CPU-s a start here, issue 24 item
 * 6).  Same contract as the module's writer (hostdrv/io/image.h): 8-bit RGB, the
 * hit channels ignored (they go to EXR only), a temporary file in the target
 * directory renamed over the path only when complete, IMAGE_E_* codes and messages
 * naming the path.  Reading PNG still goes through the module.
 */
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <png.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "image_png.h"

void image_set_err(char *err, size_t errlen, const char *fmt, ...)
{
    if (!err || !errlen) return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, errlen, fmt, ap);
    va_end(ap);
}

int image_path_is_png(const char *path)
{
    const char *slash = strrchr(path, '/'), *dot = strrchr(path, '.');
    if (!dot || (slash && dot < slash) || strlen(dot) != 4) return 0;
    return (dot[1] | 0x20) == 'p' && (dot[2] | 0x20) == 'n' && (dot[3] | 0x20) == 'g';
}

/* Create a fresh empty "DIR/.BASE.tmp-PID-N.png" beside path (the module's naming);
 * its descriptor, or -1 with errno set. */
static int make_temp(const char *path, char *tmp, size_t len)
{
    const char *slash = strrchr(path, '/');
    int dirlen = slash ? (int)(slash + 1 - path) : 0;
    const char *base = path + dirlen;
    int baselen = (int)strlen(base) - 4; /* without ".png" */
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    for (int attempt = 0; attempt < 100; attempt++) {
        if (snprintf(tmp, len, "%.*s.%.*s.tmp-%ld-%lx%s", dirlen, path, baselen, base, (long)getpid(),
                     (unsigned long)(ts.tv_nsec + attempt * 7919L), path + dirlen + baselen) >= (int)len) {
            errno = ENAMETOOLONG;
            return -1;
        }
        int fd = open(tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd >= 0 || errno != EEXIST) return fd;
    }
    return -1;
}

/* libpng's error callback: keep its message, then unwind to write_png_rows. */
static void on_png_error(png_structp png, png_const_charp msg)
{
    char *why = png_get_error_ptr(png);
    snprintf(why, 256, "%s", msg);
    png_longjmp(png, 1);
}

static void on_png_warning(png_structp png, png_const_charp msg)
{
    (void)png;
    (void)msg; /* warnings do not fail a write */
}

/* Write img's rows to f; 0, or -1 with libpng's message in why (256 bytes). */
static int write_png_rows(FILE *f, const struct image *img, char *why)
{
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, why, on_png_error, on_png_warning);
    if (!png) {
        snprintf(why, 256, "out of memory");
        return -1;
    }
    png_infop info = png_create_info_struct(png);
    if (!info || setjmp(png_jmpbuf(png))) {
        if (!info) snprintf(why, 256, "out of memory");
        png_destroy_write_struct(&png, &info);
        return -1;
    }
    png_init_io(png, f);
    png_set_IHDR(png, info, img->width, img->height, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(png, info);
    for (uint32_t y = 0; y < img->height; y++)
        png_write_row(png, (png_const_bytep)(img->rgb + (size_t)y * img->width * 3));
    png_write_end(png, info);
    png_destroy_write_struct(&png, &info);
    return 0;
}

int image_check_write(const char *path, const struct image *img, char *err, size_t errlen)
{
    if (!path || !*path) {
        image_set_err(err, errlen, "image_write: no path given");
        return IMAGE_E_USAGE;
    }
    if (!img || !img->rgb) {
        image_set_err(err, errlen, "image_write '%s': no %s given", path, img ? "rgb pixels" : "image");
        return IMAGE_E_USAGE;
    }
    if (img->width < 1 || img->height < 1 || img->width > IMAGE_MAX_DIM || img->height > IMAGE_MAX_DIM) {
        image_set_err(err, errlen,
                "image_write '%s': size %" PRIu32 "x%" PRIu32 " out of range (width and height must be 1..%u)", path,
                img->width, img->height, IMAGE_MAX_DIM);
        return IMAGE_E_USAGE;
    }
    return IMAGE_OK;
}

int image_png_write(const char *path, const struct image *img, char *err, size_t errlen)
{
    int rc = image_check_write(path, img, err, errlen);
    if (rc != IMAGE_OK) return rc;
    char tmp[4200];
    int fd = make_temp(path, tmp, sizeof tmp);
    if (fd < 0) {
        image_set_err(err, errlen, "image_write: cannot write '%s': cannot create a file in its directory: %s", path,
                strerror(errno));
        return IMAGE_E_IO;
    }
    FILE *f = fdopen(fd, "wb");
    char why[256] = "";
    if (!f) {
        snprintf(why, sizeof why, "%s", strerror(errno));
        close(fd);
    } else {
        rc = write_png_rows(f, img, why);
        if (fflush(f) != 0 && rc == 0) snprintf(why, sizeof why, "%s", strerror(errno));
        if (fclose(f) != 0 && !why[0]) snprintf(why, sizeof why, "%s", strerror(errno));
        if (!why[0] && rename(tmp, path) != 0) {
            image_set_err(err, errlen, "image_write: cannot write '%s': rename from '%s': %s", path, tmp, strerror(errno));
            unlink(tmp);
            return IMAGE_E_IO;
        }
    }
    if (!why[0]) return IMAGE_OK;
    unlink(tmp);
    image_set_err(err, errlen, "image_write: cannot write '%s': %s", path, why);
    return IMAGE_E_IO;
}
