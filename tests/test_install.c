/*
 * test_install.c - `make install` (mk/install.mk, issue 29): the exported symbols of
 * libtm3.so are exactly the functions and variables its installed headers declare,
 * each documented there; every man page lists exactly its program's --help options
 * and renders without a warning; the bash completion reads the tool's options; a
 * program outside the tree builds with nothing but `pkg-config --cflags --libs tm3`
 * against an installed copy and runs on an embedded and a standing board; and
 * `make uninstall` takes away everything install wrote, and nothing else.  Each test
 * installs into a DESTDIR of its own with the make variables of this build.
 */
#include "tm3test.h"

#include <ctype.h>
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <stdarg.h>
#include <sys/stat.h>
#include <sys/wait.h>

#include "tm3_version.h"

#ifndef TM3_MAKE_VARS
#define TM3_MAKE_VARS ""
#endif
#ifndef TM3_BUILD_CC
#define TM3_BUILD_CC "cc"
#endif

#define PFX "/usr/local"
/* snprintf into an array, failing the test if it does not fit. */
#define FMT(buf, len, ...)                                                         \
    do {                                                                           \
        if ((size_t)snprintf(buf, len, __VA_ARGS__) >= (size_t)(len)) TM3_FAIL("%s: too long", #buf); \
    } while (0)
static char out_buf[1 << 20]; /* one shell command's stdout */

/* Run a shell command (stderr joined to stdout) into out_buf; its exit status. */
static int sh(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int sh(const char *fmt, ...)
{
    char cmd[8192];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(cmd, sizeof cmd - 8, fmt, ap);
    va_end(ap);
    if (n < 0 || (size_t)n >= sizeof cmd - 8) TM3_FAIL("command too long");
    strcat(cmd, " 2>&1");
    return tm3test_shell(cmd, out_buf, sizeof out_buf);
}

/* The repository's root and a DESTDIR (tmpdir/NAME), both absolute. */
static const char *repo_root(void)
{
    static char root[PATH_MAX];
    if (!realpath(tm3test_repo_path("."), root)) TM3_FAIL("repository root: %s", strerror(errno));
    return root;
}

/* `make install DESTDIR=dest` with this build's variables (no outer make's jobserver). */
static void make_target(const char *target, const char *dest)
{
    if (sh("env -u MAKEFLAGS -u MFLAGS -u MAKELEVEL make -s -C '%s' %s %s DESTDIR='%s'", repo_root(), TM3_MAKE_VARS,
           target, dest) != 0)
        TM3_FAIL("make %s DESTDIR=%s failed:\n%s", target, dest, out_buf);
}

static const char *install_into(const char *name)
{
    static char dest[PATH_MAX];
    char tmp[PATH_MAX];
    if (!realpath(tm3test_tmpdir(), tmp)) TM3_FAIL("tmpdir: %s", strerror(errno));
    FMT(dest, sizeof dest, "%s/%s", tmp, name);
    make_target("install", dest);
    return dest;
}

/* Does path (a file, or a symbolic link) exist? */
static int exists(const char *path)
{
    struct stat st;
    return lstat(path, &st) == 0;
}

/* The words of a newline-separated list as a sorted, deduplicated list in out. */
static int cmp_str(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }
static size_t word_set(char *text, char **out, size_t max)
{
    size_t n = 0;
    for (char *s = strtok(text, "\n"); s; s = strtok(NULL, "\n"))
        if (*s && n < max) out[n++] = s;
    qsort(out, n, sizeof *out, cmp_str);
    size_t k = 0;
    for (size_t i = 0; i < n; i++)
        if (!k || strcmp(out[k - 1], out[i])) out[k++] = out[i];
    return k;
}

/* Fail naming what is in a but not in b and the other way round. */
static void same_sets(const char *what, char **a, size_t na, const char *an, char **b, size_t nb, const char *bn)
{
    char msg[8192] = "";
    size_t i = 0, j = 0, bad = 0;
    while (i < na || j < nb) {
        int c = i == na ? 1 : j == nb ? -1 : strcmp(a[i], b[j]);
        if (c == 0) i++, j++;
        else {
            size_t l = strlen(msg);
            if (l < sizeof msg - 200)
                snprintf(msg + l, sizeof msg - l, "\n  %s only in %s", c < 0 ? a[i] : b[j], c < 0 ? an : bn);
            if (c < 0) i++;
            else j++;
            bad++;
        }
    }
    if (bad) TM3_FAIL("%s: %zu differ:%s", what, bad, msg);
}

/* libtm3.so exports exactly what its installed headers declare (tools/api_check.py),
 * every declaration has its comment, all in version node TM3_1 under soname
 * libtm3.so.MAJOR; tm3_version() of the installed library is the header's; every
 * installed header compiles on its own (tm3_regs.h is part of tm3_proto.h). */
TM3_TEST(install_api_symbols)
{
    const char *d = install_into("dest");
    char lib[PATH_MAX], inc[PATH_MAX];
    FMT(lib, sizeof lib, "%s" PFX "/lib/libtm3.so.%s", d, TM3_VERSION_STRING);
    FMT(inc, sizeof inc, "%s" PFX "/include/tm3", d);
    CHECK(exists(lib));
    if (sh("python3 '%s/tools/api_check.py' --undocumented '%s'/*.h", repo_root(), inc) != 0 || out_buf[0])
        TM3_FAIL("public declarations without a comment:\n%s", out_buf);
    if (sh("python3 '%s/tools/api_check.py' '%s'/*.h", repo_root(), inc) != 0) TM3_FAIL("api_check: %s", out_buf);
    static char declared_text[1 << 16], exported_text[1 << 16];
    FMT(declared_text, sizeof declared_text, "%s", out_buf);
    if (sh("nm -D --defined-only '%s' | awk '$2 != \"A\" {print $3}'", lib) != 0) TM3_FAIL("nm: %s", out_buf);
    FMT(exported_text, sizeof exported_text, "%s", out_buf);
    /* every exported name carries the version node */
    static char *exported[4096], *declared[4096];
    size_t ne = word_set(exported_text, exported, 4096);
    for (size_t i = 0; i < ne; i++) {
        char *at = strstr(exported[i], "@@TM3_1");
        if (!at || at[7]) TM3_FAIL("%s is not in version node TM3_1", exported[i]);
        *at = 0;
    }
    qsort(exported, ne, sizeof *exported, cmp_str);
    size_t nd = word_set(declared_text, declared, 4096);
    if (nd < 100) TM3_FAIL("only %zu declarations in %s: is the scan broken?", nd, inc);
    same_sets("exported symbols vs public declarations", exported, ne, "libtm3.so", declared, nd, "the headers");
    fprintf(stderr, "%zu public functions and variables, all exported, nothing else\n", nd);
    /* soname and links */
    if (sh("readelf -d '%s' | sed -n 's/.*Library soname: \\[\\(.*\\)\\]/\\1/p'", lib) != 0) TM3_FAIL("readelf");
    char want[64];
    FMT(want, sizeof want, "libtm3.so.%d\n", TM3_VERSION_MAJOR);
    CHECK(!strcmp(out_buf, want));
    char link[PATH_MAX], target[PATH_MAX];
    FMT(link, sizeof link, "%s" PFX "/lib/libtm3.so.%d", d, TM3_VERSION_MAJOR);
    ssize_t n = readlink(link, target, sizeof target - 1);
    CHECK(n > 0);
    target[n] = 0;
    CHECK(!strcmp(strrchr(lib, '/') + 1, target));
    /* the version the installed library reports */
    void *h = dlopen(lib, RTLD_NOW | RTLD_LOCAL);
    if (!h) TM3_FAIL("dlopen %s: %s", lib, dlerror());
    const char *(*ver)(void);
    *(void **)&ver = dlsym(h, "tm3_version");
    CHECK(ver != NULL);
    CHECK(!strcmp(ver(), TM3_VERSION_STRING));
    char parts[32];
    FMT(parts, sizeof parts, "%d.%d.%d", TM3_VERSION_MAJOR, TM3_VERSION_MINOR, TM3_VERSION_PATCH);
    CHECK(!strcmp(parts, TM3_VERSION_STRING));
    CHECK_EQ_U64(TM3_VERSION, (TM3_VERSION_MAJOR << 16) | (TM3_VERSION_MINOR << 8) | TM3_VERSION_PATCH);
    dlclose(h);
    /* each installed header is self-contained and clean */
    if (sh("for h in '%s'/*.h; do case $h in */tm3_regs.h) continue;; esac; printf '#include \"%%s\"\\n' \"$h\" | %s -std=c11 -Wall -Wextra -Werror "
           "-fsyntax-only -x c - || echo \"FAILED: $h\"; done",
           inc, TM3_BUILD_CC) != 0 || strstr(out_buf, "FAILED"))
        TM3_FAIL("headers that do not compile alone:\n%s", out_buf);
}

/* The options a text names: every -x or --word not inside another word, one per line. */
static size_t options_of(const char *text, char **out, size_t max, char *store, size_t storelen)
{
    size_t used = 0, n = 0;
    for (const char *p = text; *p; p++) {
        if (*p != '-' || (p > text && (isalnum((unsigned char)p[-1]) || p[-1] == '_' || p[-1] == '-'))) continue;
        const char *q = p + (p[1] == '-' ? 2 : 1);
        if (!isalpha((unsigned char)*q)) continue;
        while (isalnum((unsigned char)*q) || *q == '_' || *q == '-') q++;
        while (q[-1] == '-') q--;
        size_t len = (size_t)(q - p);
        if (used + len + 1 > storelen || n == max) TM3_FAIL("too many options");
        memcpy(store + used, p, len);
        store[used + len] = 0;
        out[n++] = store + used;
        used += len + 1;
        p = q - 1;
    }
    qsort(out, n, sizeof *out, cmp_str);
    size_t k = 0;
    for (size_t i = 0; i < n; i++)
        if (!k || strcmp(out[k - 1], out[i])) out[k++] = out[i];
    return k;
}

/* Append the help of `bindir/prog args` to buf unless buf has it already (a command
 * whose help is the main one adds nothing new). */
static void add_help(char *buf, size_t len, const char *prog, const char *args)
{
    /* (tm3-sweep under a sanitizer: LeakSanitizer reports what Open MPI's MPI_Init keeps) */
    if (sh("%s'%s' %s", strcmp(prog, "tm3-sweep") ? "" : "ASAN_OPTIONS=detect_leaks=0 ", tm3test_bin_path(prog),
           args) != 0)
        TM3_FAIL("%s %s: %s", prog, args, out_buf);
    if (strstr(buf, out_buf)) return;
    size_t l = strlen(buf);
    if ((size_t)snprintf(buf + l, len - l, "%s\n", out_buf) >= len - l) TM3_FAIL("helps too long");
}

/* One page: rendered by man -l without a warning, it names exactly the options of helps. */
static void check_page(const char *page, const char *helps)
{
    const char *path = tm3test_bin_path(page);
    CHECK(exists(path));
    char errf[PATH_MAX];
    FMT(errf, sizeof errf, "%s.err", tm3test_tmp_path(strrchr(page, '/') + 1));
    if (sh("LC_ALL=C MANWIDTH=80 MAN_KEEP_FORMATTING= man --warnings=w -l '%s' 2>'%s' | col -b", path, errf) != 0)
        TM3_FAIL("man -l %s: %s", page, out_buf);
    static char rendered[1 << 20];
    FMT(rendered, sizeof rendered, "%s", out_buf);
    char *warn = tm3test_read_text(errf);
    if (warn[0]) TM3_FAIL("man -l %s warns:\n%s", page, warn);
    free(warn);
    if (strlen(rendered) < 400) TM3_FAIL("%s renders to only %zu bytes", page, strlen(rendered));
    static char *in_help[1024], *in_page[1024];
    static char store_h[1 << 16], store_p[1 << 16];
    size_t nh = options_of(helps, in_help, 1024, store_h, sizeof store_h);
    size_t np = options_of(rendered, in_page, 1024, store_p, sizeof store_p);
    if (nh < 3) TM3_FAIL("only %zu options in the help for %s", nh, page);
    same_sets(page, in_help, nh, "--help", in_page, np, "the page");
    fprintf(stderr, "%s: %zu options, the same as --help\n", page, nh);
}

/* Each installed program's page lists exactly the options of its --help (tm3's: of
 * tm3 --help and of every command with a help of its own), and renders cleanly;
 * tm3-protocol(7) renders and points to the protocol document. */
TM3_TEST(install_man_pages)
{
    static char helps[1 << 18];
    /* tm3: the main help and each command's own (the commands read from the main help) */
    helps[0] = 0;
    add_help(helps, sizeof helps, "tm3", "--help");
    char *cmds = strstr(helps, "\ncommands:\n");
    CHECK(cmds != NULL);
    char names[32][32];
    int nc = 0;
    for (char *l = cmds + 11; *l && *l != '\n' && nc < 32; l = strchr(l, '\n') + 1) {
        if (l[0] == ' ' && l[1] == ' ' && islower((unsigned char)l[2]) && sscanf(l, " %31[a-z-]", names[nc]) == 1)
            nc++;
        if (!strchr(l, '\n')) break;
    }
    if (nc < 8) TM3_FAIL("only %d commands in tm3 --help", nc);
    for (int i = 0; i < nc; i++) {
        char args[64];
        FMT(args, sizeof args, "%s --help", names[i]);
        add_help(helps, sizeof helps, "tm3", args);
    }
    check_page("man/tm3.1", helps);
    static const char *const progs[] = {"tm3emu", "tm3-conformance", "tm3-usbdev", "tm3-sweep"};
    for (size_t i = 0; i < sizeof progs / sizeof progs[0]; i++) {
        if (!exists(tm3test_bin_path(progs[i]))) continue; /* tm3-sweep: built only with Open MPI */
        helps[0] = 0;
        add_help(helps, sizeof helps, progs[i], "--help");
        char page[64];
        FMT(page, sizeof page, "man/%s.1", progs[i]);
        check_page(page, helps);
    }
    const char *p7 = tm3test_bin_path("man/tm3-protocol.7");
    if (sh("LC_ALL=C MANWIDTH=80 man --warnings=w -l '%s' | col -b", p7) != 0) TM3_FAIL("man -l: %s", out_buf);
    CHECK_STR_CONTAINS(out_buf, "share/doc/tm3/protocol.md");
    CHECK_STR_CONTAINS(out_buf, "docs/protocol.md");
    CHECK(!strstr(out_buf, "warning"));
}

/* The bash completion (tools/bash-completion/tm3) offers tm3's commands, a command's
 * options from its help, and the global options. */
TM3_TEST(install_bash_completion)
{
    static const struct { const char *words, *want, *not; } cases[] = {
        {"\"\"", "info render sweep reset", "--json"}, /* the commands */
        {"re", "render reset", "info"},
        {"render --st", "--stats", NULL},    /* a command's options, from its help */
        {"info --", "--json", "--words"},    /* a command without a help of its own */
        {"--", "--board --help --timeout", "--socket"}, /* the global options */
        {"--board /x selftest --w", "--words", NULL},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        if (sh("bash -c 'source \"%s/tools/bash-completion/tm3\"; COMP_WORDS=(\"%s\" %s); "
               "COMP_CWORD=$((${#COMP_WORDS[@]} - 1)); _tm3; echo \"${COMPREPLY[*]}\"'",
               repo_root(), tm3test_bin_path("tm3"), cases[i].words) != 0)
            TM3_FAIL("bash: %s", out_buf);
        out_buf[strcspn(out_buf, "\n")] = 0;
        char reply[4096], want[256], word[260];
        FMT(reply, sizeof reply, " %s ", out_buf);
        FMT(want, sizeof want, "%s", cases[i].want);
        for (char *w = strtok(want, " "); w; w = strtok(NULL, " ")) {
            FMT(word, sizeof word, " %s ", w);
            if (!strstr(reply, word)) TM3_FAIL("completing tm3 %s: \"%s\" lacks %s", cases[i].words, out_buf, w);
        }
        if (cases[i].not) {
            FMT(word, sizeof word, " %s ", cases[i].not);
            if (strstr(reply, word)) TM3_FAIL("completing tm3 %s offers %s: \"%s\"", cases[i].words, cases[i].not, out_buf);
        }
    }
}

/* Compile an installed example with pkg-config alone into tmpdir/out. */
static const char *build_example(const char *d, const char *src, const char *out)
{
    static char exe[4][PATH_MAX];
    static int next;
    char *e = exe[next++ & 3];
    FMT(e, PATH_MAX, "%s", tm3test_tmp_path(out));
    if (sh("export PKG_CONFIG_PATH='%s" PFX "/lib/pkgconfig' PKG_CONFIG_SYSROOT_DIR='%s' PKG_CONFIG_LIBDIR=; "
           "%s -std=c11 -Wall -Wextra -Werror $(pkg-config --cflags tm3) '%s" PFX "/share/doc/tm3/examples/%s' "
           "$(pkg-config --libs tm3) -o '%s'",
           d, d, TM3_BUILD_CC, d, src, e) != 0)
        TM3_FAIL("building %s against the installed libtm3 failed:\n%s", src, out_buf);
    if (sh("readelf -d '%s' | grep -c 'NEEDED.*libtm3.so.%d'", e, TM3_VERSION_MAJOR) != 0)
        TM3_FAIL("%s does not load libtm3.so.%d: %s", out, TM3_VERSION_MAJOR, out_buf);
    return e;
}

/* Run an out-of-tree program with only the DESTDIR's library path: no TM3EMU and
 * no tm3emu beside it, so an embedded board is the installed library's tm3emu. */
static int run_outside(const char *d, const char *cmd)
{
    return sh("cd '%s' && env -u TM3EMU -u TM3_IMAGE_MODULE LD_LIBRARY_PATH='%s" PFX "/lib' %s", tm3test_tmpdir(), d,
              cmd);
}

/* Check dma-roundtrip's file and words for value. */
static void check_dma(const char *file, uint32_t value)
{
    char want[128];
    FMT(want, sizeof want, "SCRATCH: wrote 0x%08x, read 0x%08x", value, value);
    CHECK_STR_CONTAINS(out_buf, want);
    CHECK_STR_CONTAINS(out_buf, "DMA: 65536 bytes to chip 1 at 0x1000 and back: same");
    CHECK_STR_CONTAINS(out_buf, "libtm3 " TM3_VERSION_STRING " (compiled against " TM3_VERSION_STRING ")");
    FILE *f = fopen(file, "rb");
    CHECK(f != NULL);
    static uint8_t got[65537];
    size_t n = fread(got, 1, sizeof got, f);
    fclose(f);
    CHECK_EQ_U64(n, 65536);
    for (uint32_t i = 0; i < 65536; i++)
        if (got[i] != (uint8_t)(i * 131u + value)) TM3_FAIL("byte %u read back 0x%02x, wrote 0x%02x", i, got[i],
                                                           (uint8_t)(i * 131u + value));
}

/* The PGM the in-tree example-render writes for sphere 24 (the reference image). */
static char *file_bytes(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) TM3_FAIL("%s: %s", path, strerror(errno));
    char *b = malloc(1 << 20);
    CHECK(b != NULL);
    *len = fread(b, 1, 1 << 20, f);
    fclose(f);
    return b;
}

static void same_image(const char *a, const char *b)
{
    size_t la, lb;
    char *x = file_bytes(a, &la), *y = file_bytes(b, &lb);
    if (la != lb || memcmp(x, y, la)) TM3_FAIL("%s and %s differ (%zu, %zu bytes)", a, b, la, lb);
    CHECK(la == 13 + 24 * 24); /* "P5\n24 24\n255\n" + pixels */
    free(x);
    free(y);
}

/* docs/examples/render_library.c and dma_roundtrip.c, built from the installed copy
 * with pkg-config alone, run on an embedded board (the installed tm3emu, found by
 * the library) and on a standing one (the installed tm3emu --socket): the image is
 * the in-tree example's, bit-exact with the reference, and the bytes come back.
 * The installed tm3 renders a PNG (its image module in ../lib/tm3). */
TM3_TEST(install_out_of_tree)
{
    const char *d = install_into("dest");
    char dest[PATH_MAX];
    FMT(dest, sizeof dest, "%s", d);
    const char *render = build_example(dest, "render_library.c", "render-outside");
    const char *dma = build_example(dest, "dma_roundtrip.c", "dma-outside");
    /* the reference image from the in-tree build */
    const char *ref = tm3test_tmp_path("ref.pgm");
    if (sh("'%s' sphere 24 '%s'", tm3test_bin_path("example-render"), ref) != 0) TM3_FAIL("in tree: %s", out_buf);
    char cmd[2 * PATH_MAX];
    /* embedded */
    FMT(cmd, sizeof cmd, "'%s' sphere 24 emb.pgm", render);
    if (run_outside(dest, cmd) != 0) TM3_FAIL("render, embedded: %s", out_buf);
    CHECK_STR_CONTAINS(out_buf, "sphere 24x24: ");
    CHECK_STR_CONTAINS(out_buf, ", 0 differ from the host reference");
    same_image(ref, tm3test_tmp_path("emb.pgm"));
    FMT(cmd, sizeof cmd, "'%s' emb.bin 0x0badf00d", dma);
    if (run_outside(dest, cmd) != 0) TM3_FAIL("dma, embedded: %s", out_buf);
    check_dma(tm3test_tmp_path("emb.bin"), 0x0badf00d);
    /* standing: the installed tm3emu */
    char emu[PATH_MAX], sock[PATH_MAX];
    FMT(emu, sizeof emu, "%s" PFX "/bin/tm3emu", dest);
    FMT(sock, sizeof sock, "%s", tm3test_tmp_path("b.sock"));
    char *argv[] = {emu, "--socket", sock, NULL};
    int pid = tm3test_spawn_quiet(argv);
    for (int i = 0; i < 500 && !exists(sock); i++) tm3test_sleep_ms(10);
    CHECK(exists(sock));
    FMT(cmd, sizeof cmd, "'%s' --board '%s' sphere 24 std.pgm", render, sock);
    if (run_outside(dest, cmd) != 0) TM3_FAIL("render, standing: %s", out_buf);
    CHECK_STR_CONTAINS(out_buf, ", 0 differ from the host reference");
    same_image(ref, tm3test_tmp_path("std.pgm"));
    FMT(cmd, sizeof cmd, "'%s' --board '%s' std.bin 0x600dcafe", dma, sock);
    if (run_outside(dest, cmd) != 0) TM3_FAIL("dma, standing: %s", out_buf);
    check_dma(tm3test_tmp_path("std.bin"), 0x600dcafe);
    kill(pid, SIGTERM);
    int st;
    CHECK(waitpid(pid, &st, 0) == pid && WIFEXITED(st) && WEXITSTATUS(st) == 0);
    /* the installed tm3: an embedded board and a PNG through the installed module */
    FMT(cmd, sizeof cmd, "'%s" PFX "/bin/tm3' render sphere -W 16 -H 16 -o inst.png --quiet", dest);
    if (run_outside(dest, cmd) != 0) TM3_FAIL("installed tm3 render: %s", out_buf);
    CHECK(exists(tm3test_tmp_path("inst.png")));
}

/* make install writes every kind of file where its readers look (the Lua dissector in
 * tshark's global Lua plugin folder), and make uninstall removes them all and the
 * folders it made, leaving a file of someone else's in the same tree. */
TM3_TEST(install_uninstall_leaves_nothing)
{
    const char *d = install_into("dest");
    char dest[PATH_MAX];
    FMT(dest, sizeof dest, "%s", d);
    if (sh("tshark -G folders | sed -n 's/^Global Lua Plugins:[[:space:]]*//p'") != 0 || !out_buf[0])
        TM3_FAIL("tshark -G folders: %s", out_buf);
    out_buf[strcspn(out_buf, "\n")] = 0;
    char lua[PATH_MAX];
    FMT(lua, sizeof lua, "%s/tm3.lua", out_buf);
    const char *const want[] = {
        PFX "/bin/tm3", PFX "/bin/tm3emu", PFX "/bin/tm3-conformance", PFX "/bin/tm3-usbdev",
        PFX "/lib/libtm3.so", PFX "/lib/libtm3.so.1", PFX "/lib/libtm3.so." TM3_VERSION_STRING,
        PFX "/lib/tm3/libtm3image.so", PFX "/lib/pkgconfig/tm3.pc", PFX "/include/tm3/tm3.h",
        PFX "/include/tm3/tm3drv.h", PFX "/include/tm3/render.h", PFX "/share/man/man1/tm3.1",
        PFX "/share/man/man1/tm3emu.1", PFX "/share/man/man1/tm3-conformance.1", PFX "/share/man/man1/tm3-usbdev.1",
        PFX "/share/man/man7/tm3-protocol.7", PFX "/share/doc/tm3/protocol.md",
        PFX "/share/doc/tm3/examples/render_library.c", PFX "/share/doc/tm3/examples/dma_roundtrip.c",
        PFX "/share/bash-completion/completions/tm3", "/etc/udev/rules.d/70-tm3.rules", lua};
    for (size_t i = 0; i < sizeof want / sizeof want[0]; i++) {
        char p[2 * PATH_MAX];
        FMT(p, sizeof p, "%s%s", dest, want[i]);
        if (!exists(p)) TM3_FAIL("make install wrote no %s", want[i]);
    }
    char p[2 * PATH_MAX];
    FMT(p, sizeof p, "%s" PFX "/bin/tm3-sweep", dest);
    CHECK(exists(p) == exists(tm3test_bin_path("tm3-sweep")));
    FMT(p, sizeof p, "%s/etc/udev/rules.d/70-tm3.rules", dest);
    char *rule = tm3test_read_text(p);
    CHECK_STR_CONTAINS(rule, "ATTR{idVendor}==\"1d50\", ATTR{idProduct}==\"6140\"");
    CHECK_STR_CONTAINS(rule, "GROUP=\"plugdev\"");
    free(rule);
    if (sh("find '%s' -type f -o -type l | wc -l", dest) != 0) TM3_FAIL("find");
    long files = strtol(out_buf, NULL, 10);
    if (files < (long)(sizeof want / sizeof want[0])) TM3_FAIL("only %ld files installed", files);
    fprintf(stderr, "make install wrote %ld files and links\n", files);
    /* someone else's file in the tree stays */
    FMT(p, sizeof p, "%s" PFX "/bin/other-tool", dest);
    tm3test_write_file(p, "x", 1);
    make_target("uninstall", dest);
    if (sh("find '%s' -mindepth 1 ! -path '%s" PFX "/bin/other-tool' ! -path '%s" PFX "/bin' ! -path '%s" PFX "' "
           "! -path '%s/usr'", dest, dest, dest, dest, dest) != 0 || out_buf[0])
        TM3_FAIL("make uninstall left behind:\n%s", out_buf);
    CHECK(exists(p));
    CHECK(unlink(p) == 0);
    /* and on a tree with nothing else: nothing at all */
    make_target("install", dest);
    make_target("uninstall", dest);
    if (sh("find '%s' -mindepth 1", dest) != 0 || out_buf[0]) TM3_FAIL("make uninstall left behind:\n%s", out_buf);
}
