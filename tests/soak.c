/*
 * soak.c - tm3-soak: N renders back to back against one standing board (issue 8
 * item 4; docs/reliability.md "Soak").  It starts `tm3emu --socket` in a scratch
 * directory, prepares the five built-in scenes (their hierarchies, and compiled
 * brute-force images of the two small ones), draws K render configurations from a
 * seed - scene, brute force or hierarchy, traversal rule, 1-6 controllers, fidelity,
 * width and height 8..48 (--max-size), tile rows, jig credits, board profile, shading -
 * and renders them through the host driver library: the first K renders make one
 * reference per configuration, each checked pixel by pixel against the host's own
 * references (hierarchy traversal or brute force, and the shading rule); every later
 * render must equal its configuration's reference bit for bit (hits, RGB, run
 * cycles).  A host connection serves a few renders, then the next one connects, as
 * successive `tm3` commands would.  Every --sample-every renders it samples VmRSS
 * (/proc/PID/status) and open descriptors (/proc/PID/fd) of the board, each chip and
 * itself, always just after connecting.  It fails (exit 1) on any error, any wrong
 * image, a chip that changed process, or growth after the warm-up (the first sample
 * once every configuration has its reference) beyond --rss-bound KiB or --fd-bound
 * descriptors in any process (under AddressSanitizer only descriptors are bounded).
 * Exit 2 on usage errors.
 */
#include <dirent.h>
#include <errno.h>
#include <inttypes.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "scenes.h"
#include "hier_build.h"
#include "render.h"
#include "render_hier.h"
#include "scene_compile.h"
#include "tm3drv.h"
#include "tm3_placement.h"
#include "standalone_util.h"

#define NPROC ((int)(2 + TM3_NUM_CHIPS)) /* board, chips, this process */

/* AddressSanitizer holds freed memory in quarantine (up to 256 MiB a process), so
 * resident memory grows without a leak: a sanitizer build reports it, bounds only fds. */
#if defined(__SANITIZE_ADDRESS__)
#define SOAK_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define SOAK_ASAN 1
#endif
#endif
#ifndef SOAK_ASAN
#define SOAK_ASAN 0
#endif
#define MAX_SAMPLES 1024
#define NSCENES 5

struct scene_data {
    const char *name;
    struct mesh m;
    struct render_view base;     /* the scene's camera (width and height per configuration) */
    struct hier_image h;
    int have_brute;
    struct scene_image brute;    /* compiled for brute force (small scenes only) */
    struct render_shade_table st_hier, st_brute;
};

struct cfg {
    unsigned scene;
    int hier, shade;
    uint32_t traversal, controllers, fidelity, w, h, tile_rows, credits, pipes, read_cycles;
    struct tm3_camera cam;
    uint32_t light;
    int have_ref;
    struct tm3_hit *ref_hits;
    uint8_t *ref_rgb;
    uint64_t ref_cycles;
    uint64_t renders;
};

struct sample {
    uint64_t renders;
    long rss_kib[NPROC];
    int fds[NPROC];
};

static const char *const proc_names[NPROC] = {"board", "chip0", "chip1", "chip2", "chip3", "soak"};

static int verbose;

/* A number in [lo, hi] from the splitmix64 stream: the configurations and their order follow from --seed alone. */
static uint32_t pick(uint64_t *s, uint32_t lo, uint32_t hi) { return lo + (uint32_t)(splitmix64(s) % (hi - lo + 1)); }

/* VmRSS in KiB of pid, -1 if unreadable. */
static long proc_rss_kib(pid_t pid)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%d/status", (int)pid);
    FILE *f = fopen(path, "r");
    long kib = -1;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmRSS:", 6)) kib = strtol(line + 6, NULL, 10);
    if (f) fclose(f);
    return kib;
}

/* ---- the board ---------------------------------------------------------------------- */

static pid_t board_pid;
static char board_sock[256], board_dir[64];

/* Fail: print, stop the board (bounded; it would die with us anyway: PDEATHSIG),
 * remove its directory, exit 1. */
static void die(const char *fmt, ...) __attribute__((format(printf, 1, 2), noreturn));
static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fputs("soak: FAIL: ", stdout);
    vprintf(fmt, ap);
    putchar('\n');
    va_end(ap);
    fflush(NULL);
    if (board_pid > 0) {
        kill(board_pid, SIGTERM);
        for (int i = 0; i < 500 && waitpid(board_pid, NULL, WNOHANG) != board_pid; i++) usleep(10000);
        kill(board_pid, SIGKILL);
        waitpid(board_pid, NULL, WNOHANG);
    }
    if (board_dir[0]) {
        unlink(board_sock);
        rmdir(board_dir);
    }
    exit(1);
}

/* Start bindir/tm3emu --socket in a scratch directory; it dies with us. */
static void board_start(const char *bindir, const char *placement)
{
    snprintf(board_dir, sizeof board_dir, "/tmp/tm3-soak.XXXXXX");
    if (!mkdtemp(board_dir)) die("mkdtemp: %s", strerror(errno));
    snprintf(board_sock, sizeof board_sock, "%s/board.sock", board_dir);
    char exe[4200];
    snprintf(exe, sizeof exe, "%s/tm3emu", bindir);
    pid_t parent = getpid();
    fflush(NULL);
    board_pid = fork();
    if (board_pid < 0) die("fork: %s", strerror(errno));
    if (board_pid == 0) {
        prctl(PR_SET_PDEATHSIG, SIGTERM);
        if (getppid() != parent) _exit(1);
        execl(exe, "tm3emu", "--socket", board_sock, "--placement", placement, (char *)NULL);
        fprintf(stderr, "soak: exec %s: %s\n", exe, strerror(errno));
        _exit(127);
    }
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    memcpy(a.sun_path, board_sock, strlen(board_sock) + 1);
    for (double deadline = monotonic_s() + 10;;) {
        int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        int ok = connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
        close(fd);
        if (ok) return;
        if (waitpid(board_pid, NULL, WNOHANG) == board_pid) {
            board_pid = 0;
            die("the board exited at start");
        }
        if (monotonic_s() > deadline) die("the board did not serve %s within 10 s", board_sock);
        usleep(5000);
    }
}

/* SIGTERM the board: it must exit 0, remove its socket and reap its chips. */
static void board_stop(const pid_t chips[TM3_NUM_CHIPS])
{
    kill(board_pid, SIGTERM);
    int st = 0;
    double deadline = monotonic_s() + 10;
    while (waitpid(board_pid, &st, WNOHANG) != board_pid) {
        if (monotonic_s() > deadline) die("the board did not stop within 10 s of SIGTERM");
        usleep(2000);
    }
    board_pid = 0;
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) die("the board ended with status 0x%x", st);
    if (access(board_sock, F_OK) == 0) die("the board left its socket behind");
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++)
        if (chips[c] > 0 && kill(chips[c], 0) == 0) die("chip %u (process %d) outlived the board", c, (int)chips[c]);
    rmdir(board_dir);
}

/* Connect, retrying while the board has not yet seen the last host leave. */
static tm3drv *host_open(void)
{
    char err[512];
    for (double deadline = monotonic_s() + 10;;) {
        tm3drv *d = tm3drv_open(board_sock, 60000, err, sizeof err);
        if (d) return d;
        if (monotonic_s() > deadline) die("cannot open the board: %s", err);
        usleep(2000);
    }
}

/* ---- scenes, configurations, references ---------------------------------------------- */

/* Build a scene, its hierarchy and shading table, and (brute) its compiled image. */
static void scene_prepare(struct scene_data *s, const char *name, int brute)
{
    char err[512];
    struct scene_camera sc;
    memset(s, 0, sizeof *s);
    s->name = name;
    if (scene_build(name, &s->m, &sc, err, sizeof err) != 0) die("%s: %s", name, err);
    s->base = (struct render_view){{sc.eye[0], sc.eye[1], sc.eye[2]},
                                   {sc.look_at[0], sc.look_at[1], sc.look_at[2]},
                                   {sc.up[0], sc.up[1], sc.up[2]}, sc.fov_y_deg, 8, 8};
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(&s->m, (const double(*)[3])s->base.eye, 1, co.fill);
    struct hier_opts ho = hier_opts_default();
    if (hier_build(&s->m, &co, &ho, &s->h, err, sizeof err) != 0) die("hier_build %s: %s", name, err);
    if (render_shade_table_build(&s->m, s->h.tri_order, s->h.geometry.stats.triangles, RENDER_DEFAULT_RGB,
                                 &s->st_hier, err, sizeof err) != 0)
        die("%s: %s", name, err);
    if (brute) {
        if (scene_compile(&s->m, &co, &s->brute, err, sizeof err) != 0) die("compile %s: %s", name, err);
        if (render_shade_table_build(&s->m, NULL, s->brute.stats.triangles, RENDER_DEFAULT_RGB, &s->st_brute, err,
                                     sizeof err) != 0)
            die("%s: %s", name, err);
        s->have_brute = 1;
    }
}

/* One line naming configuration c, for messages. */
static void cfg_describe(const struct scene_data *sc, const struct cfg *c, char *buf, size_t len)
{
    char how[48];
    if (c->hier) snprintf(how, sizeof how, "hierarchy %s ctl=%u", c->traversal ? "exact" : "paper", c->controllers);
    else snprintf(how, sizeof how, "brute-force");
    snprintf(buf, len, "%s %ux%u %s %s tile_rows=%u credits=%u%s%s", sc[c->scene].name, c->w, c->h, how,
             c->fidelity == TM3_FIDELITY_CYCLE ? "cycle" : "fast", c->tile_rows, c->credits,
             c->pipes ? " enhanced" : "", c->shade ? " shaded" : "");
}

/* Draw configuration c from the generator; its camera from the scene's. */
static void cfg_draw(struct cfg *c, const struct scene_data *sc, uint32_t max_px, uint64_t *s)
{
    memset(c, 0, sizeof *c);
    c->hier = splitmix64(s) % 3 != 0;
    if (c->hier) c->scene = pick(s, 0, NSCENES - 1);
    else c->scene = splitmix64(s) % 2 ? 3 : 4; /* brute force: sphere or tm3-model (2,048 / 1,304 triangles) */
    c->traversal = splitmix64(s) % 2 ? TM3_TRAVERSAL_EXACT : TM3_TRAVERSAL_PAPER;
    c->controllers = pick(s, 1, 6);
    c->fidelity = splitmix64(s) % 2 ? TM3_FIDELITY_CYCLE : TM3_FIDELITY_FAST;
    c->w = pick(s, 8, max_px);
    c->h = pick(s, 8, max_px);
    c->tile_rows = splitmix64(s) % 3 == 0 ? pick(s, 1, c->h) : 0;
    c->credits = pick(s, 1, 8);
    if (c->fidelity == TM3_FIDELITY_FAST && splitmix64(s) % 4 == 0) { /* the enhanced system of paper §6 */
        c->pipes = 2;
        c->read_cycles = 1;
    }
    c->shade = splitmix64(s) % 4 != 0;
    const struct scene_data *d = &sc[c->scene];
    struct render_view v = d->base;
    v.width = c->w;
    v.height = c->h;
    char err[512];
    const struct scene_world *world = c->hier ? &d->h.geometry.world : &d->brute.world;
    if (render_camera(world, &v, &c->cam, err, sizeof err) != 0) die("camera of %s: %s", d->name, err);
    double l[3];
    render_default_light(&v, l);
    if (render_light_pack(l, &c->light) != 0) die("no light for %s", d->name);
}

/* Rows per tile render_run will use for this configuration. */
static uint32_t cfg_tile_rows(const struct cfg *c)
{
    uint32_t rows = (uint32_t)(RENDER_TILE_MAX_PIXELS / c->w);
    if (c->tile_rows && c->tile_rows < rows) rows = c->tile_rows;
    return rows;
}

/* Render configuration c on d; 0, or -1 with the message in err. */
static int cfg_render(tm3drv *d, const struct scene_data *sc, const struct cfg *c, struct render_result *r, char *err,
                      size_t errlen)
{
    const struct scene_data *s = &sc[c->scene];
    struct render_opts o = render_opts_default();
    o.fidelity = c->fidelity;
    o.credits = c->credits;
    o.tile_rows = c->tile_rows;
    o.isect_pipes = c->pipes;
    o.isect_read_cycles = c->read_cycles;
    o.light = c->light;
    o.shade = c->shade ? (c->hier ? &s->st_hier : &s->st_brute) : NULL;
    struct render_hier rh;
    if (c->hier && render_hier_attach(&rh, &s->h, c->traversal, c->controllers, &o, err, errlen) != 0) return -1;
    return render_run(d, c->hier ? &s->h.geometry : &s->brute, &c->cam, &o, r, err, errlen);
}

/* The first render of c against the host's references: the hierarchy traversal over
 * the jig's groups (3 consecutive pixels of a tile) or brute force, and shading. */
static void cfg_check_host(const struct scene_data *sc, const struct cfg *c, const struct render_result *r,
                           const char *what)
{
    const struct scene_data *s = &sc[c->scene];
    uint32_t rows = cfg_tile_rows(c);
    size_t n = (size_t)c->w * c->h;
    struct tm3_hit *want = calloc(n, sizeof *want);
    if (!want) die("out of memory");
    for (uint32_t y0 = 0; y0 < c->h; y0 += rows) {
        size_t first = (size_t)y0 * c->w, end = (size_t)(y0 + rows < c->h ? y0 + rows : c->h) * c->w;
        for (size_t k = first; k < end; k += 3) {
            struct tm3_ray rays[3];
            unsigned nr = 0;
            for (; nr < 3 && k + nr < end; nr++)
                if (tm3_camera_ray(&c->cam, (uint32_t)((k + nr) % c->w), (uint32_t)((k + nr) / c->w), &rays[nr]) != 0)
                    die("%s: no camera ray for pixel %zu", what, k + nr);
            if (c->hier) {
                struct tm3_hit out[3]; /* all three slots are written */
                if (hier_trace_ref(&s->h, rays, nr, c->traversal == TM3_TRAVERSAL_EXACT, out, NULL) != 0)
                    die("%s: the host traversal refused the hierarchy", what);
                memcpy(&want[k], out, nr * sizeof *out);
            } else {
                for (unsigned i = 0; i < nr; i++)
                    render_reference_pixel(&s->brute, &c->cam, NULL, (uint32_t)((k + i) % c->w), (uint32_t)((k + i) / c->w),
                                           &want[k + i]);
            }
        }
    }
    const struct render_shade_table *t = c->hier ? &s->st_hier : &s->st_brute;
    for (size_t i = 0; i < n; i++) {
        if (memcmp(&r->hits[i], &want[i], sizeof want[i]))
            die("%s: pixel %zu: board hit %u tri %u t %u, host reference hit %u tri %u t %u", what, i, r->hits[i].hit,
                r->hits[i].tri_id, r->hits[i].t, want[i].hit, want[i].tri_id, want[i].t);
        if (c->shade) {
            uint8_t rgb[3];
            render_shade_reference(t, &want[i], c->light, RENDER_DEFAULT_AMBIENT, RENDER_DEFAULT_BACKGROUND, rgb);
            if (memcmp(rgb, r->rgb + 3 * i, 3)) die("%s: pixel %zu: RGB differs from the host's shading", what, i);
        }
    }
    free(want);
}

/* ---- samples ------------------------------------------------------------------------- */

/* RSS and descriptors of every process now; fails if a chip died or was restarted.
 * board_fd_floor is the board's count in the first sample (-1 while taking it). */
static void sample_take(struct sample *sm, uint64_t renders, tm3drv *d, pid_t chips[TM3_NUM_CHIPS], int board_fd_floor)
{
    pid_t pids[NPROC];
    pids[0] = board_pid;
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        struct tm3_chip_info ci;
        if (tm3drv_chip_info(d, c, &ci) != 0) die("chip info: %s", tm3drv_errmsg(d));
        if (ci.state == TM3_CHIP_DEAD || ci.pid == 0) die("chip %u is dead after %" PRIu64 " renders", c, renders);
        if (chips[c] && (pid_t)ci.pid != chips[c])
            die("chip %u is process %u now, %d before: it was restarted", c, ci.pid, (int)chips[c]);
        chips[c] = (pid_t)ci.pid;
        pids[1 + c] = chips[c];
    }
    pids[NPROC - 1] = getpid();
    sm->renders = renders;
    for (int p = 0; p < NPROC; p++) {
        sm->rss_kib[p] = proc_rss_kib(pids[p]);
        sm->fds[p] = proc_fds(pids[p]);
        /* The board may still hold the connection it just ended or refused (a busy
         * frame while it had not yet read the last host's close): it drops such a
         * socket within BOARD_LINGER_MS (1 s).  Above the first sample's count, look
         * again for up to 1.5 s: a descriptor still open then is a leak. */
        for (int k = 0; p == 0 && board_fd_floor >= 0 && sm->fds[p] > board_fd_floor && k < 30; k++) {
            struct timespec ts = {0, 50 * 1000000L};
            nanosleep(&ts, NULL);
            int again = proc_fds(pids[p]);
            if (again >= 0 && again < sm->fds[p]) sm->fds[p] = again;
        }
        if (sm->rss_kib[p] < 0 || sm->fds[p] < 0) die("cannot read /proc of %s (process %d)", proc_names[p], (int)pids[p]);
    }
    if (verbose) {
        printf("sample at %6" PRIu64 " renders:", renders);
        for (int p = 0; p < NPROC; p++) printf("  %s %ld KiB %d fds", proc_names[p], sm->rss_kib[p], sm->fds[p]);
        putchar('\n');
    }
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: tm3-soak [--bin DIR] [-n N] [--configs K] [--seed S] [--max-size PX]\n"
            "                [--sample-every M] [--per-connection C] [--rss-bound KIB] [--fd-bound N]\n"
            "                [--placement P] [--json FILE] [-v]\n"
            "Starts DIR/tm3emu --socket (a standing board) and renders N times back to back\n"
            "(default 1000): K configurations (default 48) drawn from seed S (default 1) over\n"
            "the built-in scenes, brute force or hierarchy, traversal rule, controllers,\n"
            "fidelity, width and height 8..PX (default 48), tile rows, credits, profile and\n"
            "shading.  The first K renders are the references, checked against the host's;\n"
            "every render after must equal its configuration's reference bit for bit.  C\n"
            "renders per host connection (default 5).  VmRSS and open descriptors of the\n"
            "board, every chip and itself are sampled every M renders (default 100); growth\n"
            "from the first sample after the warm-up (every reference made) to any later one\n"
            "must stay within KIB (default 512) and N descriptors (default 0) per process.\n"
            "--placement P starts the board with tm3emu --placement P (per-chip, the default,\n"
            "one, or a process per chip such as 0,1,1,0); a process hosting several chips is\n"
            "sampled under each of their names, and none may change process.\n"
            "--json writes the figures.\n"
            "Exit status: 0 pass, 1 failure, 2 usage error.\n");
}

/* Parse a decimal in [lo, hi] or exit 2. */
static uint64_t num_arg(const char *opt, const char *s, uint64_t lo, uint64_t hi)
{
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi) {
        fprintf(stderr, "tm3-soak: %s wants a number from %" PRIu64 " to %" PRIu64 ", not '%s'\n", opt, lo, hi, s);
        exit(2);
    }
    return v;
}

int main(int argc, char **argv)
{
    const char *bindir = "build", *json = NULL, *placement = "per-chip";
    uint64_t n = 1000, k = 48, seed = 1, every = 100, per_conn = 5, rss_bound = 512, fd_bound = 0, max_px = 48;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        int more = i + 1 < argc;
        if (!strcmp(a, "--bin") && more) bindir = argv[++i];
        else if (!strcmp(a, "-n") && more) n = num_arg(a, argv[++i], 1, 10000000);
        else if (!strcmp(a, "--configs") && more) k = num_arg(a, argv[++i], 1, 4096);
        else if (!strcmp(a, "--seed") && more) seed = num_arg(a, argv[++i], 0, UINT64_MAX);
        else if (!strcmp(a, "--sample-every") && more) every = num_arg(a, argv[++i], 1, 10000000);
        else if (!strcmp(a, "--per-connection") && more) per_conn = num_arg(a, argv[++i], 1, 10000000);
        else if (!strcmp(a, "--rss-bound") && more) rss_bound = num_arg(a, argv[++i], 0, 1u << 30);
        else if (!strcmp(a, "--fd-bound") && more) fd_bound = num_arg(a, argv[++i], 0, 1u << 20);
        else if (!strcmp(a, "--max-size") && more) max_px = num_arg(a, argv[++i], 8, 4096);
        else if (!strcmp(a, "--json") && more) json = argv[++i];
        else if (!strcmp(a, "--placement") && more) {
            unsigned proc[TM3_NUM_CHIPS];
            char why[256];
            placement = argv[++i];
            if (tm3_placement_parse(placement, proc, why, sizeof why)) {
                fprintf(stderr, "tm3-soak: --placement: %s\n", why);
                return 2;
            }
        }
        else if (!strcmp(a, "-v")) verbose = 1;
        else if (!strcmp(a, "-h") || !strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        } else {
            usage(stderr);
            return 2;
        }
    }
    if (n / every + 2 > MAX_SAMPLES) {
        fprintf(stderr, "tm3-soak: at most %d samples: raise --sample-every\n", MAX_SAMPLES - 2);
        return 2;
    }
    setvbuf(stdout, NULL, _IOLBF, 0);
    signal(SIGPIPE, SIG_IGN);
    double t_prep = monotonic_s();
    static const char *const names[NSCENES] = {"landscape-a", "landscape-b", "rainstorm", "sphere", "tm3-model"};
    static struct scene_data sc[NSCENES];
    for (unsigned i = 0; i < NSCENES; i++) scene_prepare(&sc[i], names[i], i >= 3);
    uint64_t s = seed;
    struct cfg *cfgs = calloc(k, sizeof *cfgs);
    if (!cfgs) die("out of memory");
    for (uint64_t i = 0; i < k; i++) cfg_draw(&cfgs[i], sc, (uint32_t)max_px, &s);
    board_start(bindir, placement);
    printf("soak: %" PRIu64 " renders, %" PRIu64 " configurations (seed %" PRIu64 "), %" PRIu64
           " per connection, samples every %" PRIu64 "; board %d on %s; scenes ready in %.2f s\n",
           n, k, seed, per_conn, every, (int)board_pid, board_sock, monotonic_s() - t_prep);

    static struct sample samples[MAX_SAMPLES];
    int nsamples = 0, baseline = -1;
    pid_t chips[TM3_NUM_CHIPS] = {0};
    tm3drv *d = NULL;
    double t0 = monotonic_s(), tmin = 1e9, tmax = 0;
    uint64_t pixels = 0, hier_renders = 0, shaded = 0;
    char err[1024], what[256];
    for (uint64_t i = 0; i <= n; i++) {
        int sample_now = i % every == 0 || i == n;
        if (!d || i % per_conn == 0 || sample_now) {
            if (d) tm3drv_close(d);
            d = host_open();
        }
        if (sample_now) {
            sample_take(&samples[nsamples], i, d, chips, nsamples ? samples[0].fds[0] : -1);
            if (baseline < 0 && i >= k) baseline = nsamples;
            nsamples++;
        }
        if (i == n) break;
        struct cfg *c = &cfgs[i < k ? i : splitmix64(&s) % k];
        cfg_describe(sc, c, what, sizeof what);
        struct render_result r;
        double tr = monotonic_s();
        if (cfg_render(d, sc, c, &r, err, sizeof err) != 0)
            die("render %" PRIu64 " (%s): %s", i, what, err);
        tr = monotonic_s() - tr;
        if (tr < tmin) tmin = tr;
        if (tr > tmax) tmax = tr;
        size_t np = (size_t)c->w * c->h;
        if (!c->have_ref) {
            cfg_check_host(sc, c, &r, what);
            c->ref_hits = r.hits;
            c->ref_rgb = r.rgb;
            c->ref_cycles = r.run_cycles;
            c->have_ref = 1;
            r.hits = NULL;
            r.rgb = NULL;
        } else {
            if (memcmp(r.hits, c->ref_hits, np * sizeof *r.hits))
                die("render %" PRIu64 " (%s): hits differ from render 1 of this configuration", i, what);
            if (c->shade && memcmp(r.rgb, c->ref_rgb, np * 3))
                die("render %" PRIu64 " (%s): RGB differs from render 1 of this configuration", i, what);
            if (r.run_cycles != c->ref_cycles)
                die("render %" PRIu64 " (%s): %" PRIu64 " cycles, %" PRIu64 " the first time", i, what, r.run_cycles,
                    c->ref_cycles);
        }
        if (verbose) printf("render %5" PRIu64 ": %-80s %7.3f s %9" PRIu64 " cycles\n", i, what, tr, r.run_cycles);
        render_result_free(&r);
        c->renders++;
        pixels += np;
        hier_renders += c->hier;
        shaded += c->shade;
    }
    double wall = monotonic_s() - t0;
    tm3drv_close(d);
    board_stop(chips);

    /* Report: per process, first sample, warm-up baseline, last, growths. */
    if (baseline < 0) baseline = nsamples - 1;
    const struct sample *first = &samples[0], *base = &samples[baseline], *last = &samples[nsamples - 1];
    printf("soak: %" PRIu64 " renders in %.1f s (%.1f ms mean, %.1f ms min, %.1f ms max), %" PRIu64
           " pixels; %" PRIu64 " through the hierarchy, %" PRIu64 " shaded; every image correct\n",
           n, wall, 1e3 * wall / (double)n, 1e3 * tmin, 1e3 * tmax, pixels, hier_renders, shaded);
    printf("soak: warm-up baseline: the sample at %" PRIu64 " renders\n", base->renders);
    printf("%-6s %12s %12s %12s %12s %14s | %5s %5s %5s %9s\n", "proc", "rss@0 KiB", "rss@base", "rss@end",
           "grow total", "grow>base max", "fd@0", "fd@end", "fdmax", "fd>base");
    int bad = 0;
    for (int p = 0; p < NPROC; p++) {
        long gmax = 0;
        int fmax = 0, fhi = 0;
        for (int k2 = baseline; k2 < nsamples; k2++) {
            long g = samples[k2].rss_kib[p] - base->rss_kib[p];
            if (g > gmax) gmax = g;
            int f = samples[k2].fds[p] - base->fds[p];
            if (f > fmax) fmax = f;
        }
        for (int k2 = 0; k2 < nsamples; k2++)
            if (samples[k2].fds[p] > fhi) fhi = samples[k2].fds[p];
        printf("%-6s %12ld %12ld %12ld %+12ld %+14ld | %5d %5d %5d %+9d\n", proc_names[p], first->rss_kib[p],
               base->rss_kib[p], last->rss_kib[p], last->rss_kib[p] - first->rss_kib[p], gmax, first->fds[p],
               last->fds[p], fhi, fmax);
        if ((!SOAK_ASAN && gmax > (long)rss_bound) || fmax > (int)fd_bound) bad = 1;
    }
    if (json) {
        FILE *f = fopen(json, "w");
        if (!f) die("%s: %s", json, strerror(errno));
        fprintf(f, "{\"renders\":%" PRIu64 ", \"configurations\":%" PRIu64 ", \"seed\":%" PRIu64
                   ", \"seconds\":%.3f, \"baseline_renders\":%" PRIu64 ", \"rss_bound_kib\":%" PRIu64
                   ", \"fd_bound\":%" PRIu64 ", \"samples\":[",
                n, k, seed, wall, base->renders, rss_bound, fd_bound);
        for (int k2 = 0; k2 < nsamples; k2++) {
            fprintf(f, "%s{\"renders\":%" PRIu64, k2 ? ", " : "", samples[k2].renders);
            for (int p = 0; p < NPROC; p++)
                fprintf(f, ", \"%s\":{\"rss_kib\":%ld, \"fds\":%d}", proc_names[p], samples[k2].rss_kib[p],
                        samples[k2].fds[p]);
            fputc('}', f);
        }
        fputs("]}\n", f);
        fclose(f);
    }
    if (SOAK_ASAN) printf("soak: AddressSanitizer build: resident memory reported, not bounded (quarantine)\n");
    if (bad)
        die("growth after the warm-up beyond the bounds (%" PRIu64 " KiB resident, %" PRIu64 " descriptors)", rss_bound,
            fd_bound);
    printf("soak: PASS\n");
    for (unsigned i = 0; i < NSCENES; i++) {
        hier_image_free(&sc[i].h);
        render_shade_table_free(&sc[i].st_hier);
        if (sc[i].have_brute) {
            scene_image_free(&sc[i].brute);
            render_shade_table_free(&sc[i].st_brute);
        }
        mesh_free(&sc[i].m);
    }
    for (uint64_t i = 0; i < k; i++) {
        free(cfgs[i].ref_hits);
        free(cfgs[i].ref_rgb);
    }
    free(cfgs);
    return 0;
}
