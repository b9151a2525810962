/*
 * test_image.c - tests of the image writer (hostdrv/io/image.h): a generated gradient
 * written as PNG, TIFF and EXR reads back exactly (EXR colour within half
 * precision, and its id/t/u/v data channels bit for bit); refused writes (unknown
 * extension, unwritable path, bad dimensions) name the problem and leave no file.
 */
#include "tm3test.h"

#include "image.h"

#include <dirent.h>
#include <math.h>
#include <sys/stat.h>
#include <unistd.h>

#define GW 97u /* odd sizes, so rows and columns cannot be confused */
#define GH 61u

/* The test picture: red ramps across, green down, blue covers all 256 codes. */
static uint8_t *gradient(uint32_t w, uint32_t h)
{
    uint8_t *p = malloc((size_t)w * h * 3);
    CHECK(p != NULL);
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            uint8_t *px = p + ((size_t)y * w + x) * 3;
            px[0] = (uint8_t)(x * 255u / (w - 1));
            px[1] = (uint8_t)(y * 255u / (h - 1));
            px[2] = (uint8_t)((x * 7u + y * 13u) & 255u);
        }
    return p;
}

/* Number of entries in dir other than . and .. */
static int count_entries(const char *dir)
{
    DIR *d = opendir(dir);
    CHECK(d != NULL);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)))
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) n++;
    closedir(d);
    return n;
}

static int exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0;
}

/* The GW x GH image at path reads back as rgb, code for code. */
static void reads_back(const char *path, const uint8_t *rgb)
{
    char err[512] = "";
    uint32_t w = 0, h = 0;
    uint8_t *back = NULL;
    int rc = image_read_rgb(path, &w, &h, &back, err, sizeof err);
    if (rc) TM3_FAIL("image_read_rgb %s: %d %s", path, rc, err);
    CHECK_EQ_U64(w, GW);
    CHECK_EQ_U64(h, GH);
    for (size_t i = 0; i < (size_t)GW * GH * 3; i++)
        if (back[i] != rgb[i])
            TM3_FAIL("%s: byte %zu (x %zu y %zu c %zu) read %u, wrote %u", path, i, i / 3 % GW, i / 3 / GW, i % 3,
                     back[i], rgb[i]);
    free(back);
}

/* Write the gradient to tmpdir/name and check it reads back code for code. */
static void roundtrip_exact(const char *name)
{
    char path[512], err[512] = "";
    snprintf(path, sizeof path, "%s/%s", tm3test_tmpdir(), name);
    uint8_t *rgb = gradient(GW, GH);
    struct image img = {.width = GW, .height = GH, .rgb = rgb};
    int before = count_entries(tm3test_tmpdir());
    int rc = image_write(path, &img, err, sizeof err);
    if (rc) TM3_FAIL("image_write %s: %d %s", path, rc, err);
    CHECK_EQ_I64(count_entries(tm3test_tmpdir()), before + 1); /* no temporary left */

    reads_back(path, rgb);
    free(rgb);
}

TM3_TEST(image_png_roundtrip) { roundtrip_exact("grad.png"); }

/* A PNG is written without the OpenImageIO module (libpng, image_png.c): with the
 * module made unloadable the write still succeeds (upper-case extension too) and
 * image_writable says so, while a TIFF is refused naming the module; with it back,
 * the file reads back code for code. */
TM3_TEST(image_png_without_module)
{
    char path[512], tif[512], err[512] = "";
    snprintf(path, sizeof path, "%s/grad.PNG", tm3test_tmpdir());
    snprintf(tif, sizeof tif, "%s/grad.tif", tm3test_tmpdir());
    uint8_t *rgb = gradient(GW, GH);
    struct image img = {.width = GW, .height = GH, .rgb = rgb};
    const char *had = getenv("TM3_IMAGE_MODULE");
    char saved[4096] = "";
    if (had) snprintf(saved, sizeof saved, "%s", had);
    setenv("TM3_IMAGE_MODULE", "/nonexistent/libtm3image.so", 1);
    CHECK_EQ_I64(image_writable(path, err, sizeof err), IMAGE_OK);
    int rc = image_write(path, &img, err, sizeof err);
    if (rc) TM3_FAIL("image_write %s without the module: %d %s", path, rc, err);
    CHECK_EQ_I64(image_writable(tif, err, sizeof err), IMAGE_E_FORMAT);
    CHECK_STR_CONTAINS(err, "libtm3image.so");
    CHECK_EQ_I64(image_write(tif, &img, err, sizeof err), IMAGE_E_FORMAT);
    if (had) setenv("TM3_IMAGE_MODULE", saved, 1);
    else unsetenv("TM3_IMAGE_MODULE");
    reads_back(path, rgb);
    free(rgb);
}

TM3_TEST(image_tiff_roundtrip)
{
    roundtrip_exact("grad.tif");
    roundtrip_exact("grad.TIFF"); /* extensions are case-insensitive */
}

TM3_TEST(image_exr_channels)
{
    char path[512], err[512] = "";
    snprintf(path, sizeof path, "%s/grad.exr", tm3test_tmpdir());
    const size_t n = (size_t)GW * GH;
    uint8_t *rgb = gradient(GW, GH);
    uint32_t *id = malloc(n * sizeof *id);
    float *t = malloc(n * sizeof *t), *u = malloc(n * sizeof *u), *v = malloc(n * sizeof *v);
    CHECK(id && t && u && v);
    for (size_t i = 0; i < n; i++) {
        int miss = i % 5 == 3;
        /* ids beyond 2^24 (where float loses integers) and next to the miss value */
        id[i] = miss ? IMAGE_ID_MISS : i % 7 == 0 ? 0xfffffffeu - (uint32_t)i
                                                  : (1u << 24) + 1u + (uint32_t)i;
        t[i] = miss ? NAN : 1.0f + (float)i * 0.3333f;
        u[i] = miss ? NAN : (float)(i % GW) / GW;
        v[i] = miss ? NAN : (float)(i / GW) / GH * 0.999f;
    }
    struct image img = {.width = GW, .height = GH, .rgb = rgb, .tri_id = id, .t = t, .u = u, .v = v};
    int rc = image_write(path, &img, err, sizeof err);
    if (rc) TM3_FAIL("image_write %s: %d %s", path, rc, err);
    CHECK_EQ_I64(count_entries(tm3test_tmpdir()), 1);

    /* colour: each channel within half precision of code/255, and exact as 8 bits */
    uint32_t w = 0, h = 0;
    const char *rgbname[3] = {"R", "G", "B"};
    for (int c = 0; c < 3; c++) {
        float *ch = NULL;
        rc = image_read_channel(path, rgbname[c], &ch, &w, &h, err, sizeof err);
        if (rc) TM3_FAIL("read %s: %d %s", rgbname[c], rc, err);
        CHECK_EQ_U64(w, GW);
        CHECK_EQ_U64(h, GH);
        for (size_t i = 0; i < n; i++) {
            float want = rgb[i * 3 + (size_t)c] / 255.0f;
            if (fabsf(ch[i] - want) > want * (1.0f / 2048.0f) + 1e-7f)
                TM3_FAIL("%s[%zu] = %.7f, want %.7f within half precision", rgbname[c], i,
                         ch[i], want);
        }
        free(ch);
    }
    uint8_t *back = NULL;
    rc = image_read_rgb(path, &w, &h, &back, err, sizeof err);
    if (rc) TM3_FAIL("image_read_rgb: %d %s", rc, err);
    CHECK(memcmp(back, rgb, n * 3) == 0);
    free(back);

    /* id: a uint channel, exact, and as float its plain value */
    uint32_t *idb = NULL;
    rc = image_read_channel_u32(path, "id", &idb, &w, &h, err, sizeof err);
    if (rc) TM3_FAIL("read id: %d %s", rc, err);
    for (size_t i = 0; i < n; i++)
        if (idb[i] != id[i]) TM3_FAIL("id[%zu] = 0x%x, wrote 0x%x", i, idb[i], id[i]);
    free(idb);
    float *idf = NULL;
    rc = image_read_channel(path, "id", &idf, &w, &h, err, sizeof err);
    if (rc) TM3_FAIL("read id as float: %d %s", rc, err);
    for (size_t i = 0; i < n; i++)
        if (idf[i] != (float)id[i]) TM3_FAIL("id[%zu] as float %.1f, want %.1f", i, idf[i], (float)id[i]);
    free(idf);

    /* t, u, v: float channels, bit for bit (NaN stays NaN) */
    const char *names[3] = {"t", "u", "v"};
    const float *want[3] = {t, u, v};
    for (int k = 0; k < 3; k++) {
        float *ch = NULL;
        rc = image_read_channel(path, names[k], &ch, &w, &h, err, sizeof err);
        if (rc) TM3_FAIL("read %s: %d %s", names[k], rc, err);
        for (size_t i = 0; i < n; i++) {
            int ok = isnan(want[k][i]) ? isnan(ch[i]) : ch[i] == want[k][i];
            if (!ok) TM3_FAIL("%s[%zu] = %.9g, wrote %.9g", names[k], i, ch[i], want[k][i]);
        }
        free(ch);
    }

    /* a channel the file lacks is named in the error, beside those it has */
    float *none = NULL;
    rc = image_read_channel(path, "Z", &none, &w, &h, err, sizeof err);
    CHECK_EQ_I64(rc, IMAGE_E_FORMAT);
    CHECK(none == NULL);
    CHECK_STR_CONTAINS(err, "\"Z\"");
    CHECK_STR_CONTAINS(err, "id");

    /* without data channels an EXR holds colour only */
    snprintf(path, sizeof path, "%s/plain.exr", tm3test_tmpdir());
    struct image plain = {.width = GW, .height = GH, .rgb = rgb};
    rc = image_write(path, &plain, err, sizeof err);
    if (rc) TM3_FAIL("image_write %s: %d %s", path, rc, err);
    rc = image_read_channel(path, "id", &none, &w, &h, err, sizeof err);
    CHECK_EQ_I64(rc, IMAGE_E_FORMAT);
    CHECK_STR_CONTAINS(err, "has no channel \"id\"");
    free(rgb); free(id); free(t); free(u); free(v);
}

TM3_TEST(image_unknown_extension)
{
    char path[512], err[512] = "";
    uint8_t *rgb = gradient(8, 8);
    struct image img = {.width = 8, .height = 8, .rgb = rgb};
    const char *names[] = {"pic.jpg", "pic", "pic.png.bak", "dir.exr/pic"};
    for (size_t k = 0; k < sizeof names / sizeof names[0]; k++) {
        snprintf(path, sizeof path, "%s/%s", tm3test_tmpdir(), names[k]);
        err[0] = 0;
        CHECK_EQ_I64(image_write(path, &img, err, sizeof err), IMAGE_E_FORMAT);
        CHECK_STR_CONTAINS(err, path);
        CHECK_STR_CONTAINS(err, "unsupported extension");
        CHECK_STR_CONTAINS(err, ".png, .tif, .tiff, .exr");
    }
    CHECK_STR_CONTAINS(err, "\"\""); /* the last had no extension at all */
    CHECK_EQ_I64(count_entries(tm3test_tmpdir()), 0);
    free(rgb);
}

TM3_TEST(image_unwritable_path)
{
    char path[512], err[512] = "";
    uint8_t *rgb = gradient(8, 8);
    struct image img = {.width = 8, .height = 8, .rgb = rgb};

    /* a directory that does not exist */
    snprintf(path, sizeof path, "%s/no/such/dir/pic.png", tm3test_tmpdir());
    CHECK_EQ_I64(image_write(path, &img, err, sizeof err), IMAGE_E_IO);
    CHECK_STR_CONTAINS(err, path);
    CHECK_STR_CONTAINS(err, "No such file or directory");
    CHECK_EQ_I64(count_entries(tm3test_tmpdir()), 0);

    /* the target is a directory: the file is written, the rename fails, and the
     * temporary is removed */
    snprintf(path, sizeof path, "%s/taken.exr", tm3test_tmpdir());
    CHECK(mkdir(path, 0755) == 0);
    err[0] = 0;
    CHECK_EQ_I64(image_write(path, &img, err, sizeof err), IMAGE_E_IO);
    CHECK_STR_CONTAINS(err, path);
    CHECK_STR_CONTAINS(err, "rename");
    CHECK_EQ_I64(count_entries(tm3test_tmpdir()), 1);
    CHECK(rmdir(path) == 0);

    /* a directory without write permission (root ignores permissions: skip) */
    if (geteuid() != 0) {
        char dir[400];
        snprintf(dir, sizeof dir, "%s/ro", tm3test_tmpdir());
        CHECK(mkdir(dir, 0555) == 0);
        snprintf(path, sizeof path, "%s/pic.tif", dir);
        err[0] = 0;
        CHECK_EQ_I64(image_write(path, &img, err, sizeof err), IMAGE_E_IO);
        CHECK_STR_CONTAINS(err, path);
        CHECK_STR_CONTAINS(err, "Permission denied");
        CHECK_EQ_I64(count_entries(dir), 0);
        chmod(dir, 0755);
    }

    /* reading a file that is not there names it */
    uint32_t w, h;
    uint8_t *back = (uint8_t *)1;
    snprintf(path, sizeof path, "%s/absent.png", tm3test_tmpdir());
    CHECK_EQ_I64(image_read_rgb(path, &w, &h, &back, err, sizeof err), IMAGE_E_IO);
    CHECK(back == NULL);
    CHECK_STR_CONTAINS(err, path);
    free(rgb);
}

TM3_TEST(image_bad_dimensions)
{
    char path[512], err[512] = "";
    snprintf(path, sizeof path, "%s/bad.png", tm3test_tmpdir());
    uint8_t px[3] = {1, 2, 3};
    const uint32_t dims[][2] = {{0, 1}, {1, 0}, {0, 0}, {IMAGE_MAX_DIM + 1, 1},
                                {1, IMAGE_MAX_DIM + 1}, {UINT32_MAX, UINT32_MAX}};
    for (size_t k = 0; k < sizeof dims / sizeof dims[0]; k++) {
        struct image img = {.width = dims[k][0], .height = dims[k][1], .rgb = px};
        err[0] = 0;
        CHECK_EQ_I64(image_write(path, &img, err, sizeof err), IMAGE_E_USAGE);
        CHECK_STR_CONTAINS(err, "out of range");
        CHECK_STR_CONTAINS(err, "1..16384");
    }
    struct image norgb = {.width = 1, .height = 1, .rgb = NULL};
    CHECK_EQ_I64(image_write(path, &norgb, err, sizeof err), IMAGE_E_USAGE);
    CHECK_STR_CONTAINS(err, "no rgb");
    CHECK_EQ_I64(image_write(path, NULL, err, sizeof err), IMAGE_E_USAGE);
    CHECK_EQ_I64(image_write(NULL, &norgb, NULL, 0), IMAGE_E_USAGE); /* no err buffer */
    CHECK_EQ_I64(count_entries(tm3test_tmpdir()), 0);
    CHECK(!exists(path));

    /* the smallest image is fine */
    struct image one = {.width = 1, .height = 1, .rgb = px};
    CHECK_EQ_I64(image_write(path, &one, err, sizeof err), IMAGE_OK);
    uint32_t w, h;
    uint8_t *back = NULL;
    CHECK_EQ_I64(image_read_rgb(path, &w, &h, &back, err, sizeof err), IMAGE_OK);
    CHECK_EQ_U64(w, 1);
    CHECK_EQ_U64(h, 1);
    CHECK(memcmp(back, px, 3) == 0);
    free(back);
}
