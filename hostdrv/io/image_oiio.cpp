/*
 * image_oiio.cpp - the image writer and reader behind hostdrv/io/image.h, a thin shim
 * over OpenImageIO.  It is the project's only C++ file: OpenImageIO has no C API.
 * Built as the shared module libtm3image.so that hostdrv/io/image_load.c loads on
 * first use (hostdrv/io/image_module.h says why); its one export is the table of entry
 * points.  Every entry point catches every exception, and reports failure as
 * an IMAGE_E_* code plus a message; nothing C++ escapes.  Writes go to a temporary
 * file beside the target (created O_EXCL, mode 0666 less umask) and are renamed
 * into place only after OpenImageIO has closed the file without error.
 */
#include "image.h"
#include "image_module.h"

#include <OpenImageIO/half.h>
#include <OpenImageIO/imageio.h>

#include <cerrno>
#include <cinttypes>
#include <cmath>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <exception>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include <fcntl.h>
#include <unistd.h>

using OIIO::ImageInput;
using OIIO::ImageOutput;
using OIIO::ImageSpec;
using OIIO::TypeDesc;

namespace {

enum class fmt { none, png, tiff, exr };

const char *const SUPPORTED = ".png, .tif, .tiff, .exr";

/* printf into the caller's buffer, if it has one. */
void set_err(char *err, size_t errlen, const char *f, ...) __attribute__((format(printf, 3, 4)));
void set_err(char *err, size_t errlen, const char *f, ...)
{
    if (!err || errlen == 0) return;
    va_list ap;
    va_start(ap, f);
    vsnprintf(err, errlen, f, ap);
    va_end(ap);
}

/* OpenImageIO messages can span lines; fold them onto one. */
std::string one_line(std::string s)
{
    for (char &c : s)
        if (c == '\n' || c == '\r') c = ' ';
    while (!s.empty() && s.back() == ' ') s.pop_back();
    return s.empty() ? std::string("(no message from OpenImageIO)") : s;
}

/* The extension of the last path component, including its dot ("" if none). */
std::string extension_of(const std::string &path)
{
    size_t slash = path.find_last_of('/');
    size_t dot = path.find_last_of('.');
    if (dot == std::string::npos || (slash != std::string::npos && dot < slash)) return "";
    return path.substr(dot);
}

fmt format_of(const std::string &ext)
{
    std::string e;
    for (char c : ext) e += (char)((c >= 'A' && c <= 'Z') ? c - 'A' + 'a' : c);
    if (e == ".png") return fmt::png;
    if (e == ".tif" || e == ".tiff") return fmt::tiff;
    if (e == ".exr") return fmt::exr;
    return fmt::none;
}

/* Create a fresh empty file "DIR/.BASE.tmp-PID-N.EXT" beside path; its name goes to
 * tmp.  Returns 0, or errno of the last attempt. */
int make_temp(const std::string &path, const std::string &ext, std::string &tmp)
{
    size_t slash = path.find_last_of('/');
    std::string dir = slash == std::string::npos ? std::string() : path.substr(0, slash + 1);
    std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
    base = base.substr(0, base.size() - ext.size());
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    int e = EEXIST;
    for (int attempt = 0; attempt < 100 && e == EEXIST; attempt++) {
        char tag[64];
        snprintf(tag, sizeof tag, ".tmp-%ld-%lx", (long)getpid(),
                 (unsigned long)(ts.tv_nsec + attempt * 7919L));
        tmp = dir + "." + base + tag + ext;
        int fd = open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd >= 0) {
            close(fd);
            return 0;
        }
        e = errno;
    }
    return e;
}

/* A temporary file that is removed when this goes out of scope, even on an
 * exception, unless name was cleared (renamed into place, or never created). */
struct temp_file {
    std::string name;
    temp_file() = default;
    temp_file(const temp_file &) = delete;
    temp_file &operator=(const temp_file &) = delete;
    ~temp_file()
    {
        if (!name.empty()) unlink(name.c_str());
    }
};

/* The EXR pixels in their native per-channel layout: R, G, B half, then id uint32,
 * t, u, v float for each one present, packed with no padding. */
std::vector<unsigned char> exr_pixels(const struct image *img, ImageSpec &spec)
{
    const size_t n = (size_t)img->width * img->height;
    spec.channelnames = {"R", "G", "B"};
    spec.channelformats = {TypeDesc::HALF, TypeDesc::HALF, TypeDesc::HALF};
    size_t bpp = 3 * sizeof(half);
    if (img->tri_id) {
        spec.channelnames.push_back("id");
        spec.channelformats.push_back(TypeDesc::UINT);
        bpp += 4;
    }
    const float *data[3] = {img->t, img->u, img->v};
    const char *names[3] = {"t", "u", "v"};
    for (int k = 0; k < 3; k++)
        if (data[k]) {
            spec.channelnames.push_back(names[k]);
            spec.channelformats.push_back(TypeDesc::FLOAT);
            bpp += 4;
        }
    spec.nchannels = (int)spec.channelnames.size();
    spec.format = TypeDesc::HALF;
    std::vector<unsigned char> buf(n * bpp);
    unsigned char *p = buf.data();
    for (size_t i = 0; i < n; i++) {
        for (int c = 0; c < 3; c++) {
            half h((float)img->rgb[i * 3 + c] / 255.0f);
            memcpy(p, &h, sizeof h);
            p += sizeof h;
        }
        if (img->tri_id) {
            memcpy(p, &img->tri_id[i], 4);
            p += 4;
        }
        for (int k = 0; k < 3; k++)
            if (data[k]) {
                memcpy(p, &data[k][i], 4);
                p += 4;
            }
    }
    return buf;
}

/* Open path for reading; on failure fills err and returns null. */
std::unique_ptr<ImageInput> open_input(const char *path, char *err, size_t errlen, int *rc)
{
    auto in = ImageInput::open(path);
    if (!in) {
        set_err(err, errlen, "cannot read image '%s': %s", path,
                one_line(OIIO::geterror()).c_str());
        *rc = IMAGE_E_IO;
        return nullptr;
    }
    const ImageSpec &s = in->spec();
    if (s.width < 1 || s.height < 1 || (uint32_t)s.width > IMAGE_MAX_DIM ||
        (uint32_t)s.height > IMAGE_MAX_DIM || s.depth != 1 || s.nchannels < 1) {
        set_err(err, errlen, "image '%s' is %dx%dx%d with %d channels; only 2D images of "
                "1..%u pixels a side are read", path, s.width, s.height, s.depth,
                s.nchannels, IMAGE_MAX_DIM);
        *rc = IMAGE_E_FORMAT;
        return nullptr;
    }
    return in;
}

/* Index of the named channel in in's spec, or -1 with err naming those there are. */
int find_channel(ImageInput &in, const char *path, const char *channel, char *err, size_t errlen)
{
    const ImageSpec &s = in.spec();
    int idx = s.channelindex(channel);
    if (idx >= 0) return idx;
    std::string have;
    for (const std::string &nm : s.channelnames) have += (have.empty() ? "" : ", ") + nm;
    set_err(err, errlen, "image '%s' has no channel \"%s\" (it has: %s)", path, channel,
            have.c_str());
    return -1;
}

/* A 32-bit integer channel holds data (ids), read as plain values, not normalised. */
bool is_int32(TypeDesc t)
{
    return t.basetype == TypeDesc::UINT32 || t.basetype == TypeDesc::INT32;
}

/* Read channel idx of in as raw 32-bit words (when is_int32) or floats into out. */
bool read_one_channel(ImageInput &in, int idx, bool as_int, void *out)
{
    TypeDesc t = in.spec().channelformat(idx);
    TypeDesc want = as_int ? TypeDesc(t.basetype == TypeDesc::INT32 ? TypeDesc::INT32
                                                                    : TypeDesc::UINT32)
                           : TypeDesc(TypeDesc::FLOAT);
    return in.read_image(0, 0, idx, idx + 1, want, out);
}

/* path, img->rgb and the size were checked by image_write (image_load.c,
 * image_check_write) before it called the module. */
int write_impl(const char *path, const struct image *img, char *err, size_t errlen)
{
    const std::string p(path), ext = extension_of(p);
    const fmt f = format_of(ext);
    if (f == fmt::none) {
        set_err(err, errlen, "image_write '%s': unsupported extension \"%s\" (supported: %s)",
                path, ext.c_str(), SUPPORTED);
        return IMAGE_E_FORMAT;
    }

    ImageSpec spec(img->width, img->height, 3, TypeDesc::UINT8);
    std::vector<unsigned char> native;
    const void *pixels = img->rgb;
    TypeDesc pixfmt = TypeDesc::UINT8;
    if (f == fmt::exr) {
        native = exr_pixels(img, spec);
        pixels = native.data();
        pixfmt = TypeDesc::UNKNOWN; /* = the per-channel native formats of spec */
    }

    temp_file tmp;
    int e = make_temp(p, ext, tmp.name);
    if (e) {
        tmp.name.clear(); /* nothing was created */
        set_err(err, errlen, "image_write: cannot write '%s': cannot create a file in its "
                "directory: %s", path, strerror(e));
        return IMAGE_E_IO;
    }
    std::string why;
    auto out = ImageOutput::create(tmp.name);
    if (!out) why = one_line(OIIO::geterror());
    else if (!out->open(tmp.name, spec) || !out->write_image(pixfmt, pixels) || !out->close())
        why = one_line(out->geterror());
    else if (rename(tmp.name.c_str(), path) != 0)
        why = std::string("rename from '") + tmp.name + "': " + strerror(errno);
    else
        tmp.name.clear(); /* renamed into place: keep it */
    if (why.empty()) return IMAGE_OK;
    out.reset(); /* closes the file, if OpenImageIO still had it open */
    set_err(err, errlen, "image_write: cannot write '%s': %s", path, why.c_str());
    return IMAGE_E_IO; /* ~temp_file removes the temporary */
}

int read_rgb_impl(const char *path, uint32_t *w, uint32_t *h, uint8_t **rgb, char *err,
                  size_t errlen)
{
    int rc = IMAGE_E_IO;
    auto in = open_input(path, err, errlen, &rc);
    if (!in) return rc;
    const ImageSpec &s = in->spec();
    const size_t n = (size_t)s.width * s.height, nch = (size_t)s.nchannels;
    int ch[3] = {s.channelindex("R"), s.channelindex("G"), s.channelindex("B")};
    if (ch[0] < 0 || ch[1] < 0 || ch[2] < 0) {
        for (int c = 0; c < 3; c++) ch[c] = nch >= 3 ? c : 0; /* grey: replicate */
    }
    std::vector<uint8_t> all(n * nch);
    if (!in->read_image(0, 0, 0, (int)nch, TypeDesc::UINT8, all.data())) {
        set_err(err, errlen, "cannot read image '%s': %s", path,
                one_line(in->geterror()).c_str());
        return IMAGE_E_IO;
    }
    uint8_t *outp = (uint8_t *)malloc(n * 3);
    if (!outp) {
        set_err(err, errlen, "image_read_rgb '%s': out of memory", path);
        return IMAGE_E_NOMEM;
    }
    for (size_t i = 0; i < n; i++)
        for (int c = 0; c < 3; c++) outp[i * 3 + c] = all[i * nch + (size_t)ch[c]];
    *w = (uint32_t)s.width;
    *h = (uint32_t)s.height;
    *rgb = outp;
    return IMAGE_OK;
}

/* Shared by both channel readers: want_u32 selects the element type of *data. */
int read_channel_impl(const char *path, const char *channel, void **data, bool want_u32,
                      uint32_t *w, uint32_t *h, char *err, size_t errlen)
{
    int rc = IMAGE_E_IO;
    auto in = open_input(path, err, errlen, &rc);
    if (!in) return rc;
    int idx = find_channel(*in, path, channel, err, errlen);
    if (idx < 0) return IMAGE_E_FORMAT;
    const ImageSpec &s = in->spec();
    const size_t n = (size_t)s.width * s.height;
    const TypeDesc t = s.channelformat(idx);
    const bool as_int = is_int32(t);
    std::unique_ptr<void, void (*)(void *)> owner(malloc(n * 4), free);
    void *buf = owner.get();
    if (!buf) {
        set_err(err, errlen, "image_read_channel '%s': out of memory", path);
        return IMAGE_E_NOMEM;
    }
    if (!read_one_channel(*in, idx, as_int, buf)) {
        set_err(err, errlen, "cannot read channel \"%s\" of '%s': %s", channel, path,
                one_line(in->geterror()).c_str());
        return IMAGE_E_IO;
    }
    if (as_int && !want_u32) { /* plain value to float, in place (both 4 bytes) */
        for (size_t i = 0; i < n; i++) {
            uint32_t u;
            memcpy(&u, (char *)buf + i * 4, 4);
            float v = t.basetype == TypeDesc::INT32 ? (float)(int32_t)u : (float)u;
            memcpy((char *)buf + i * 4, &v, 4);
        }
    } else if (!as_int && want_u32) { /* float to id: rounded, else the miss id */
        for (size_t i = 0; i < n; i++) {
            float v;
            memcpy(&v, (char *)buf + i * 4, 4);
            uint32_t u = (std::isfinite(v) && v >= 0.0f && v < 4294967296.0f)
                             ? (uint32_t)std::lround((double)v) : IMAGE_ID_MISS;
            memcpy((char *)buf + i * 4, &u, 4);
        }
    }
    *w = (uint32_t)s.width;
    *h = (uint32_t)s.height;
    *data = owner.release();
    return IMAGE_OK;
}

/* Run body, turning any C++ exception into an error code and message. */
template <class F> int guarded(const char *what, const char *path, char *err, size_t errlen, F body)
{
    try {
        return body();
    } catch (const std::bad_alloc &) {
        set_err(err, errlen, "%s '%s': out of memory", what, path ? path : "(null)");
        return IMAGE_E_NOMEM;
    } catch (const std::exception &ex) {
        set_err(err, errlen, "%s '%s': %s", what, path ? path : "(null)", ex.what());
        return IMAGE_E_IO;
    } catch (...) {
        set_err(err, errlen, "%s '%s': unknown C++ exception", what, path ? path : "(null)");
        return IMAGE_E_IO;
    }
}

} // namespace

static int oiio_write(const char *path, const struct image *img, char *err, size_t errlen)
{
    return guarded("image_write", path, err, errlen,
                   [&] { return write_impl(path, img, err, errlen); });
}

static int oiio_read_rgb(const char *path, uint32_t *w, uint32_t *h, uint8_t **rgb,
                              char *err, size_t errlen)
{
    if (!path || !w || !h || !rgb) {
        set_err(err, errlen, "image_read_rgb: NULL argument");
        return IMAGE_E_USAGE;
    }
    *rgb = nullptr;
    return guarded("image_read_rgb", path, err, errlen,
                   [&] { return read_rgb_impl(path, w, h, rgb, err, errlen); });
}

/* image_read_channel / image_read_channel_u32: a channel as float or uint32. */
static int read_channel_checked(const char *name, const char *path, const char *channel, void **data, bool as_u32,
                                uint32_t *w, uint32_t *h, char *err, size_t errlen)
{
    if (!path || !channel || !data || !w || !h) {
        set_err(err, errlen, "%s: NULL argument", name);
        return IMAGE_E_USAGE;
    }
    *data = nullptr;
    return guarded(name, path, err, errlen,
                   [&] { return read_channel_impl(path, channel, data, as_u32, w, h, err, errlen); });
}

static int oiio_read_channel(const char *path, const char *channel, float **data,
                                  uint32_t *w, uint32_t *h, char *err, size_t errlen)
{
    void *p = nullptr;
    int rc = read_channel_checked("image_read_channel", path, channel, data ? &p : nullptr, false, w, h, err, errlen);
    if (data) *data = (float *)p;
    return rc;
}

static int oiio_read_channel_u32(const char *path, const char *channel, uint32_t **data,
                                      uint32_t *w, uint32_t *h, char *err, size_t errlen)
{
    void *p = nullptr;
    int rc = read_channel_checked("image_read_channel_u32", path, channel, data ? &p : nullptr, true, w, h, err,
                                  errlen);
    if (data) *data = (uint32_t *)p;
    return rc;
}

extern "C" const struct image_module_ops *tm3_image_module(void)
{
    static const struct image_module_ops ops = {TM3_IMAGE_MODULE_ABI, oiio_write, oiio_read_rgb, oiio_read_channel,
                                                oiio_read_channel_u32};
    return &ops;
}
