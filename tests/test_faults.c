/*
 * test_faults.c - injected faults, security checks and a short soak against real
 * boards (issue 8 items 3-5; docs/reliability.md says what each fault must do).
 * Faults: kill -9 of each chip in turn in the middle of `tm3 render`; a chip
 * stopped with SIGSTOP (hung) in the middle of a run and while idle, then resumed
 * or killed, or the board stopped around it; the host leaving in the middle of a
 * DMA transfer and of a render; two hosts at once; the board killed -9 mid-render
 * and a new one started on the same socket path; SRAM images corrupted at random
 * before a render.  After every fault: no tm3emu process that is not the board or
 * one of its four chips (the test is a child subreaper, so orphans come to it), no
 * host window left mapped in the board, no tm3 name in /dev/shm, no socket file
 * after a clean stop, and the next render is bit-exact equal (hits, RGB, cycles)
 * to a reference render made on a fresh board and checked against the host's own
 * references.  Security: the socket's mode under a permissive umask, windows that
 * the board may use only as their descriptor allows and only inside their bounds,
 * descriptors sent with the wrong frames closed.  Every wait is bounded.
 */
#include "tm3test.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/mman.h>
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
#include "tm3drv.h"
#include "standalone_util.h"

#define BIG_PX "360"       /* `tm3 render` image side that keeps one tile running for seconds (360²: one tile) */
#define JOB_BIG_PX 512u    /* in-process render whose tiles run well past the first progress call */
#define JOB_SMALL_PX 24u   /* the reference and verification render */
#define KILL_DEADLINE_S 2.0 /* a host must report a dead chip or board this soon */

/* ---- time, paths ------------------------------------------------------------------ */

/* ---- /proc ----------------------------------------------------------------------------- */

/* True while pid exists and is not a zombie. */
static int alive(pid_t pid)
{
    char st;
    return pid > 0 && tm3test_proc_stat(pid, &st, NULL, NULL) == 0 && st != 'Z';
}

/* Wait at most timeout_s for pid to be gone (a zombie counts as gone). */
static void wait_gone(pid_t pid, double timeout_s, const char *what)
{
    double deadline = tm3test_now_s() + timeout_s;
    while (alive(pid)) {
        if (tm3test_now_s() > deadline) TM3_FAIL("%s (process %d) still alive %.1f s later", what, (int)pid, timeout_s);
        tm3test_sleep_ms(2);
    }
    waitpid(pid, NULL, WNOHANG); /* reap it if it was orphaned to us */
}

/* The tm3emu processes below us must be exactly the board and its `procs` chip
 * processes (four unless the chips are placed otherwise; board 0: none at all).
 * An orphaned chip or board comes to us (subreaper). */
static void check_processes_of(pid_t board, int procs)
{
    pid_t d[128];
    int n = tm3test_descendants(getpid(), d, 128), chips = 0;
    for (int i = 0; i < n; i++) {
        char comm[64];
        pid_t pp;
        if (tm3test_proc_stat(d[i], NULL, &pp, comm) != 0 || strcmp(comm, "tm3emu") != 0 || d[i] == board) continue;
        if (board > 0 && pp == board) chips++;
        else TM3_FAIL("orphan tm3emu process %d (parent %d, board %d)", (int)d[i], (int)pp, (int)board);
    }
    if (board > 0 && chips != procs)
        TM3_FAIL("board %d has %d live chip processes, expected %d", (int)board, chips, procs);
}

static void check_processes(pid_t board) { check_processes_of(board, (int)TM3_NUM_CHIPS); }

/* Nothing of ours in /dev/shm (SRAM and windows are anonymous memfds; this catches a
 * change that would leave names behind). */
static void check_no_shm(void)
{
    DIR *dir = opendir("/dev/shm");
    if (!dir) return;
    struct dirent *de;
    while ((de = readdir(dir)))
        if (strstr(de->d_name, "tm3")) TM3_FAIL("/dev/shm/%s is left over", de->d_name);
    closedir(dir);
}

/* Does pid map, or hold a descriptor of, a memfd whose name contains `name`? */
static int proc_has_memfd(pid_t pid, const char *name)
{
    char path[64], line[1024];
    snprintf(path, sizeof path, "/proc/%d/maps", (int)pid);
    FILE *f = fopen(path, "r");
    int found = 0;
    while (f && !found && fgets(line, sizeof line, f)) found = strstr(line, name) != NULL;
    if (f) fclose(f);
    snprintf(path, sizeof path, "/proc/%d/fd", (int)pid);
    DIR *dir = opendir(path);
    struct dirent *de;
    while (dir && !found && (de = readdir(dir))) {
        char link[600], target[512];
        snprintf(link, sizeof link, "%s/%s", path, de->d_name);
        ssize_t n = readlink(link, target, sizeof target - 1);
        if (n > 0) {
            target[n] = 0;
            found = strstr(target, name) != NULL;
        }
    }
    if (dir) closedir(dir);
    return found;
}

/* Open descriptors of pid (fails the test if unreadable). */
static int proc_fd_count(pid_t pid)
{
    int n = proc_fds(pid);
    CHECK(n >= 0);
    return n;
}

/* Wait (at most 2 s) until pid holds `want` descriptors: the board closes a frame's
 * descriptors just after sending its reply. */
static void await_fd_count(pid_t pid, int want, const char *when)
{
    double deadline = tm3test_now_s() + 2;
    int n;
    while ((n = proc_fd_count(pid)) != want) {
        if (tm3test_now_s() > deadline) TM3_FAIL("board holds %d descriptors %s, expected %d", n, when, want);
        tm3test_sleep_ms(2);
    }
}

/* No host window (the driver's "tm3-window", this file's "tm3-fault-window") is
 * left in the board: call with no host connected, or a fresh one that mapped none. */
static void check_board_no_windows(pid_t board)
{
    if (proc_has_memfd(board, "tm3-window") || proc_has_memfd(board, "tm3-fault-window"))
        TM3_FAIL("board %d still maps or holds a host window", (int)board);
}

/* ---- boards ---------------------------------------------------------------------------- */

struct board {
    pid_t pid;
    char sock[300];
    char log[300];
    const char *placement; /* tm3emu --placement, NULL: per-chip */
    int procs;             /* chip processes it runs */
};

/* Start `tm3emu --socket <tmp>/<name> [--placement P]` (stderr to a log beside it)
 * under umask `mask`, its chips in `procs` processes (placement NULL: per-chip, 4),
 * and wait until it serves (a stale socket may be there before it). */
static void board_start_umask(struct board *b, const char *name, mode_t mask, const char *placement, int procs)
{
    static int seq;
    b->placement = placement;
    b->procs = placement ? procs : (int)TM3_NUM_CHIPS;
    snprintf(b->sock, sizeof b->sock, "%s", tm3test_tmp_path(name));
    snprintf(b->log, sizeof b->log, "%s/board-%d.log", tm3test_tmpdir(), seq++);
    const char *exe = tm3test_bin_path("tm3emu");
    fflush(NULL);
    b->pid = fork();
    CHECK(b->pid >= 0);
    if (b->pid == 0) {
        int fd = open(b->log, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
        if (fd >= 0) dup2(fd, 2);
        umask(mask);
        if (b->placement) execl(exe, "tm3emu", "--socket", b->sock, "--placement", b->placement, (char *)NULL);
        else execl(exe, "tm3emu", "--socket", b->sock, (char *)NULL);
        _exit(127);
    }
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    CHECK(strlen(b->sock) < sizeof a.sun_path);
    memcpy(a.sun_path, b->sock, strlen(b->sock) + 1);
    double deadline = tm3test_now_s() + 10;
    for (;;) {
        /* Serving once a connection is accepted; the probe's close frees the board again. */
        int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        int ok = connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
        close(fd);
        if (ok) return;
        int st;
        if (waitpid(b->pid, &st, WNOHANG) == b->pid) TM3_FAIL("tm3emu --socket %s exited early", b->sock);
        if (tm3test_now_s() > deadline) TM3_FAIL("tm3emu did not serve %s within 10 s", b->sock);
        tm3test_sleep_ms(5);
    }
}

static void board_start(struct board *b, const char *name) { board_start_umask(b, name, 022, NULL, 0); }

/* Wait for the board process to end (at most timeout_s); its wait status. */
static int board_reap(struct board *b, double timeout_s)
{
    double deadline = tm3test_now_s() + timeout_s;
    int st = 0;
    while (waitpid(b->pid, &st, WNOHANG) != b->pid) {
        if (tm3test_now_s() > deadline) {
            kill(b->pid, SIGKILL);
            waitpid(b->pid, &st, 0);
            TM3_FAIL("board %d did not exit within %.1f s", (int)b->pid, timeout_s);
        }
        tm3test_sleep_ms(2);
    }
    return st;
}

/* SIGTERM the board: exit 0 within timeout_s, socket removed, no tm3emu left. */
static void board_stop(struct board *b, double timeout_s)
{
    pid_t pid = b->pid;
    kill(pid, SIGTERM);
    int st = board_reap(b, timeout_s);
    if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) TM3_FAIL("board exited with status 0x%x after SIGTERM", st);
    struct stat s;
    if (lstat(b->sock, &s) == 0) TM3_FAIL("socket %s left behind by a clean stop", b->sock);
    double deadline = tm3test_now_s() + 2;
    for (;;) { /* chips are reaped by the board before it exits; this only guards that */
        pid_t d[128];
        int n = tm3test_descendants(getpid(), d, 128), left = 0;
        for (int i = 0; i < n; i++) {
            char comm[64];
            left += tm3test_proc_stat(d[i], NULL, NULL, comm) == 0 && !strcmp(comm, "tm3emu");
        }
        if (!left) break;
        if (tm3test_now_s() > deadline) check_processes(0);
        tm3test_sleep_ms(5);
    }
    check_no_shm();
    b->pid = 0;
}

/* Connect to the board, retrying while it is busy or not yet listening (8 s). */
static tm3drv *host_open_err(const char *sock, int timeout_ms, char *err, size_t errlen)
{
    double deadline = tm3test_now_s() + 8;
    for (;;) {
        tm3drv *d = tm3drv_open(sock, timeout_ms, err, errlen);
        if (d || tm3test_now_s() > deadline) return d;
        tm3test_sleep_ms(5);
    }
}

static tm3drv *host_open(const char *sock)
{
    char err[512];
    tm3drv *d = host_open_err(sock, 10000, err, sizeof err);
    if (!d) TM3_FAIL("open %s: %s", sock, err);
    return d;
}

/* The chips' pids (all alive). */
static void chip_pids(tm3drv *d, pid_t pids[TM3_NUM_CHIPS])
{
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        struct tm3_chip_info ci;
        DRV_OK(d, tm3drv_chip_info(d, c, &ci));
        if (ci.state == TM3_CHIP_DEAD || ci.pid == 0) TM3_FAIL("chip %u is dead", c);
        pids[c] = (pid_t)ci.pid;
    }
}

/* The chips' pids on the board at sock, read by a host of its own. */
static void board_chip_pids(const char *sock, pid_t pids[TM3_NUM_CHIPS])
{
    tm3drv *d = host_open(sock);
    chip_pids(d, pids);
    tm3drv_close(d);
}

/* What a host does to use a board after a chip fault: RESET every dead chip (a new
 * process), acknowledge every interrupt, clear the sticky errors. */
static void board_recover(tm3drv *d)
{
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        struct tm3_chip_info ci;
        DRV_OK(d, tm3drv_chip_info(d, c, &ci));
        if (ci.state == TM3_CHIP_DEAD) DRV_OK(d, tm3drv_reset_chip(d, c));
    }
    DRV_OK(d, tm3drv_irq_ack(d, TM3_IRQ_ALL));
    DRV_OK(d, tm3drv_write32(d, TM3_REG_ERR_STATUS, TM3_ERR_ALL));
}

/* ---- renders --------------------------------------------------------------------------- */

/* A built-in scene through its own camera, with its hierarchy and shading table. */
struct job {
    struct mesh m;
    struct hier_image h;
    struct render_view v;
    struct tm3_camera cam;
    struct render_shade_table st;
    uint32_t light;
};

/* A render's output kept to compare later renders with. */
struct ref {
    struct tm3_hit *hits;
    uint8_t *rgb;
    size_t n;
    uint64_t cycles;
};

/* Build scene's mesh, hierarchy, camera (w x h), shading table and light. */
static void job_init(struct job *j, const char *scene, uint32_t w, uint32_t h)
{
    char err[512];
    struct scene_camera sc;
    memset(j, 0, sizeof *j);
    if (scene_build(scene, &j->m, &sc, err, sizeof err) != 0) TM3_FAIL("%s: %s", scene, err);
    j->v = tm3test_scene_view(&sc, w, h);
    struct scene_opts co = scene_opts_default();
    co.fill = scene_fill_to_include(&j->m, (const double(*)[3])j->v.eye, 1, co.fill);
    struct hier_opts ho = hier_opts_default();
    if (hier_build(&j->m, &co, &ho, &j->h, err, sizeof err) != 0) TM3_FAIL("hier_build %s: %s", scene, err);
    if (render_camera(&j->h.geometry.world, &j->v, &j->cam, err, sizeof err) != 0) TM3_FAIL("camera: %s", err);
    if (render_shade_table_build(&j->m, j->h.tri_order, j->h.geometry.stats.triangles, RENDER_DEFAULT_RGB, &j->st,
                                 err, sizeof err) != 0)
        TM3_FAIL("shading table: %s", err);
    double l[3];
    render_default_light(&j->v, l);
    CHECK(render_light_pack(l, &j->light) == 0);
}

static void job_free(struct job *j)
{
    render_shade_table_free(&j->st);
    hier_image_free(&j->h);
    mesh_free(&j->m);
}

/* Render j through the hierarchy unit with shading (paper rule, 2 controllers, one
 * tile); timeout_ms limits the run (0: default).  0, or -1 with the message in err. */
static int job_render_img(tm3drv *d, const struct job *j, const struct hier_image *img, int timeout_ms,
                          void (*progress)(void *, uint64_t, uint64_t), void *pctx, struct render_result *r,
                          char *err, size_t errlen)
{
    struct render_opts o = render_opts_default();
    o.shade = &j->st;
    o.light = j->light;
    if (timeout_ms > 0) o.timeout_ms = timeout_ms;
    o.progress = progress;
    o.progress_ctx = pctx;
    struct render_hier rh;
    if (render_hier_attach(&rh, img, TM3_TRAVERSAL_PAPER, 2, &o, err, errlen) != 0) return -1;
    return render_run(d, &img->geometry, &j->cam, &o, r, err, errlen);
}

static int job_render(tm3drv *d, const struct job *j, int timeout_ms, void (*progress)(void *, uint64_t, uint64_t),
                      void *pctx, struct render_result *r, char *err, size_t errlen)
{
    return job_render_img(d, j, &j->h, timeout_ms, progress, pctx, r, err, errlen);
}

/* 0 if r equals the reference bit for bit (hits, RGB, cycles); else why, in why. */
static int same_as_ref(const struct render_result *r, const struct ref *want, char *why, size_t len)
{
    for (size_t i = 0; i < want->n; i++)
        if (memcmp(&r->hits[i], &want->hits[i], sizeof want->hits[i])) {
            snprintf(why, len, "pixel %zu: hit %u tri %u t %u, reference hit %u tri %u t %u", i, r->hits[i].hit,
                     r->hits[i].tri_id, r->hits[i].t, want->hits[i].hit, want->hits[i].tri_id, want->hits[i].t);
            return -1;
        }
    if (!r->rgb || memcmp(r->rgb, want->rgb, want->n * 3)) {
        snprintf(why, len, "the RGB image differs from the reference");
        return -1;
    }
    if (r->run_cycles != want->cycles) {
        snprintf(why, len, "%llu run cycles, reference %llu", (unsigned long long)r->run_cycles,
                 (unsigned long long)want->cycles);
        return -1;
    }
    return 0;
}

/* The reference render of j on the board at sock, checked against the host's
 * hierarchy traversal and shading (the board must not merely agree with itself). */
static void ref_make(const char *sock, const struct job *j, struct ref *out)
{
    tm3drv *d = host_open(sock);
    char err[512];
    struct render_result r;
    if (job_render(d, j, 0, NULL, NULL, &r, err, sizeof err) != 0) TM3_FAIL("reference render: %s", err);
    tm3drv_close(d);
    size_t n = (size_t)j->cam.width * j->cam.height;
    CHECK(r.tiles == 1);
    size_t hits = 0;
    for (size_t k = 0; k < n; k += 3) {
        struct tm3_ray rays[3];
        struct tm3_hit want[3];
        unsigned nr = 0;
        for (; nr < 3 && k + nr < n; nr++) {
            uint32_t p = (uint32_t)(k + nr);
            CHECK(tm3_camera_ray(&j->cam, p % j->cam.width, p / j->cam.width, &rays[nr]) == 0);
        }
        CHECK(hier_trace_ref(&j->h, rays, nr, 0, want, NULL) == 0);
        for (unsigned i = 0; i < nr; i++) {
            if (memcmp(&r.hits[k + i], &want[i], sizeof want[i]))
                TM3_FAIL("reference render pixel %zu differs from the host traversal", k + i);
            uint8_t rgb[3];
            render_shade_reference(&j->st, &want[i], j->light, RENDER_DEFAULT_AMBIENT, RENDER_DEFAULT_BACKGROUND, rgb);
            if (memcmp(rgb, r.rgb + 3 * (k + i), 3)) TM3_FAIL("reference render pixel %zu: RGB differs", k + i);
            hits += want[i].hit;
        }
    }
    CHECK(hits > n / 10); /* the camera sees the scene */
    out->hits = r.hits;
    out->rgb = r.rgb;
    out->n = n;
    out->cycles = r.run_cycles;
}

static void ref_free(struct ref *r)
{
    free(r->hits);
    free(r->rgb);
    memset(r, 0, sizeof *r);
}

/* The next render on the board at sock equals the reference (a new connection). */
static void verify_render(const char *sock, const struct job *j, const struct ref *want, const char *after)
{
    tm3drv *d = host_open(sock);
    char err[512];
    struct render_result r;
    if (job_render(d, j, 0, NULL, NULL, &r, err, sizeof err) != 0) TM3_FAIL("render after %s: %s", after, err);
    if (same_as_ref(&r, want, err, sizeof err) != 0) TM3_FAIL("render after %s: %s", after, err);
    render_result_free(&r);
    tm3drv_close(d);
}

/* ---- hosts in child processes ---------------------------------------------------------- */

/* A forked host rendering a job; it reports on a pipe: 'R' once a run has been going
 * for a progress period, then "O" (rendered, equal to the reference if one was
 * given) or "E" and the error message. */
struct host {
    pid_t pid;
    int fd;
    char msg[1024];
    size_t len;
    int status;
};

struct host_progress {
    int fd;
    int said;
};

/* Progress hook: the first call with pixels left comes from inside a running tile. */
static void host_progress_cb(void *ctx, uint64_t done, uint64_t total)
{
    struct host_progress *p = ctx;
    if (!p->said && done < total) {
        p->said = 1;
        if (write(p->fd, "R", 1) != 1) _exit(3);
    }
}

/* Fork the host: it renders j with timeout_ms (0: defaults) and reports as above. */
static void host_start(struct host *h, const char *sock, const struct job *j, int timeout_ms, const struct ref *want)
{
    int p[2];
    CHECK(pipe2(p, O_CLOEXEC) == 0);
    memset(h, 0, sizeof *h);
    fflush(NULL);
    h->pid = fork();
    CHECK(h->pid >= 0);
    if (h->pid == 0) {
        close(p[0]);
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        char err[900] = "";
        struct render_result r;
        tm3drv *d = host_open_err(sock, timeout_ms > 0 ? timeout_ms : 10000, err, sizeof err);
        struct host_progress hp = {p[1], 0};
        int rc = d ? job_render(d, j, timeout_ms, host_progress_cb, &hp, &r, err, sizeof err) : -1;
        if (rc == 0 && want && same_as_ref(&r, want, err, sizeof err) != 0) rc = -1;
        dprintf(p[1], rc ? "E%s" : "O", err);
        if (d) tm3drv_close(d);
        _exit(rc ? 1 : 0);
    }
    close(p[1]);
    h->fd = p[0];
}

/* Read what the host wrote, waiting at most ms; 0 once the pipe is closed. */
static int host_pump(struct host *h, int ms)
{
    if (h->fd < 0) return 0;
    struct pollfd p = {h->fd, POLLIN, 0};
    if (poll(&p, 1, ms) <= 0) return 1;
    ssize_t n = read(h->fd, h->msg + h->len, sizeof h->msg - 1 - h->len);
    if (n <= 0) {
        close(h->fd);
        h->fd = -1;
        return 0;
    }
    h->len += (size_t)n;
    h->msg[h->len] = 0;
    return 1;
}

/* Wait until the host says a run is under way. */
static void host_await_running(struct host *h, double timeout_s)
{
    double deadline = tm3test_now_s() + timeout_s;
    while (!memchr(h->msg, 'R', h->len)) {
        if (!host_pump(h, 10) || tm3test_now_s() > deadline || strchr(h->msg, 'E') || strchr(h->msg, 'O'))
            TM3_FAIL("host never reported a running render (said \"%s\")", h->msg);
    }
}

/* Wait for the host to exit (at most timeout_s: else kill it and fail); its exit
 * code, with its error message (if any) in h->msg. */
static int host_finish(struct host *h, double timeout_s, const char *what)
{
    double deadline = tm3test_now_s() + timeout_s;
    int exited = 0;
    while (!exited || h->fd >= 0) {
        if (!exited && waitpid(h->pid, &h->status, WNOHANG) == h->pid) exited = 1;
        if (tm3test_now_s() > deadline) {
            kill(h->pid, SIGKILL);
            waitpid(h->pid, &h->status, 0);
            TM3_FAIL("%s: the host did not finish within %.1f s (said \"%s\")", what, timeout_s, h->msg);
        }
        host_pump(h, 5);
    }
    char *r = h->msg[0] == 'R' ? h->msg + 1 : h->msg;
    if (*r == 'E' || *r == 'O') r++; /* the report's kind; the exit code says it too */
    memmove(h->msg, r, strlen(r) + 1);
    return WIFEXITED(h->status) ? WEXITSTATUS(h->status) : 128 + WTERMSIG(h->status);
}

/* ---- command-line tools in child processes --------------------------------------------- */

/* Wait for the child to exit (at most timeout_s, else kill it and fail); exit code. */
static int child_finish(struct tm3test_child *c, double timeout_s, const char *what)
{
    if (!tm3test_child_wait(c, timeout_s)) {
        kill(c->pid, SIGKILL);
        waitpid(c->pid, &c->status, 0);
        TM3_FAIL("%s did not exit within %.1f s; stderr: %s", what, timeout_s, c->ebuf);
    }
    return tm3test_child_code(c);
}

/* `tm3 --board S render landscape-a` at BIG_PX in one timed tile with progress, started and
 * awaited until its progress line shows its one tile's run under way. */
static void cli_render_running_at(struct tm3test_child *c, const char *sock, const char *fidelity)
{
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", (char *)sock, "render", "landscape-a", "-W", BIG_PX, "-H",
                    BIG_PX, "--tile-rows", BIG_PX, "--fidelity", (char *)fidelity, "--no-reference", "--progress",
                    "--quiet", "-o", (char *)tm3test_tmp_path("big.png"), NULL};
    tm3test_child_start(c, argv, 1);
    double deadline = tm3test_now_s() + 30;
    while (!strstr(c->ebuf, "render [")) {
        if (tm3test_now_s() > deadline || (c->out < 0 && c->err < 0))
            TM3_FAIL("tm3 render showed no progress; stderr: %s", c->ebuf);
        tm3test_child_pump(c, 5);
    }
}

/* The same with the fast model (a chip per process keeps its one tile running for seconds). */
static void cli_render_running(struct tm3test_child *c, const char *sock) { cli_render_running_at(c, sock, "fast"); }

/* ---- a raw protocol client: for what the driver never does ------------------------------ */

struct raw {
    int fd;
    uint16_t id;
};

/* Send one request frame with nfds descriptors attached (one sendmsg). */
static void raw_send(struct raw *r, uint16_t cmd, const void *pl, size_t len, const int *fds, int nfds)
{
    uint8_t buf[TM3_MSG_MAX_BYTES];
    struct tm3_msg_hdr h = {(uint32_t)(TM3_MSG_HDR_BYTES + len), ++r->id, cmd, TM3_MSGF_REQUEST, 0, 0};
    tm3_hdr_encode(buf, &h);
    if (len) memcpy(buf + TM3_MSG_HDR_BYTES, pl, len);
    struct iovec iov = {buf, TM3_MSG_HDR_BYTES + len};
    struct msghdr msg = {.msg_iov = &iov, .msg_iovlen = 1};
    union {
        char b[CMSG_SPACE(sizeof(int) * 64)];
        struct cmsghdr align;
    } ctl;
    CHECK(nfds <= 64);
    if (nfds) {
        memset(&ctl, 0, sizeof ctl);
        msg.msg_control = ctl.b;
        msg.msg_controllen = CMSG_SPACE(sizeof(int) * (size_t)nfds);
        struct cmsghdr *c = CMSG_FIRSTHDR(&msg);
        c->cmsg_level = SOL_SOCKET;
        c->cmsg_type = SCM_RIGHTS;
        c->cmsg_len = CMSG_LEN(sizeof(int) * (size_t)nfds);
        memcpy(CMSG_DATA(c), fds, sizeof(int) * (size_t)nfds);
    }
    if (sendmsg(r->fd, &msg, MSG_NOSIGNAL) != (ssize_t)iov.iov_len) TM3_FAIL("sendmsg: %s", strerror(errno));
}

/* Read exactly len bytes within the deadline; 1, or 0 at end of stream. */
static int raw_read_all(struct raw *r, uint8_t *p, size_t len, double deadline)
{
    size_t got = 0;
    while (got < len) {
        struct pollfd pf = {r->fd, POLLIN, 0};
        int ms = (int)((deadline - tm3test_now_s()) * 1000);
        if (ms <= 0 || poll(&pf, 1, ms) <= 0) TM3_FAIL("no frame from the board within the deadline");
        ssize_t n = read(r->fd, p + got, len - got);
        if (n == 0) return 0;
        if (n < 0) {
            if (errno == EINTR) continue;
            return 0;
        }
        got += (size_t)n;
    }
    return 1;
}

/* The reply to the last request (events skipped): its status; payload into out. */
static uint32_t raw_reply(struct raw *r, void *out, size_t outlen)
{
    double deadline = tm3test_now_s() + 10;
    for (;;) {
        uint8_t hb[TM3_MSG_HDR_BYTES], pl[TM3_MSG_MAX_BYTES];
        struct tm3_msg_hdr h;
        if (!raw_read_all(r, hb, sizeof hb, deadline)) TM3_FAIL("the board closed the connection");
        tm3_hdr_decode(hb, &h);
        CHECK(h.size >= TM3_MSG_HDR_BYTES && h.size <= TM3_MSG_MAX_BYTES);
        if (!raw_read_all(r, pl, h.size - TM3_MSG_HDR_BYTES, deadline)) TM3_FAIL("frame cut short");
        if ((h.flags & TM3_MSGF_TYPE_MASK) == TM3_MSGF_EVENT) continue;
        if (h.id != r->id) TM3_FAIL("reply id %u to request %u", h.id, r->id);
        if (out) memcpy(out, pl, h.size - TM3_MSG_HDR_BYTES < outlen ? h.size - TM3_MSG_HDR_BYTES : outlen);
        return h.status;
    }
}

/* One request and its reply status. */
static uint32_t raw_call(struct raw *r, uint16_t cmd, const void *pl, size_t len, const int *fds, int nfds,
                         void *out, size_t outlen)
{
    raw_send(r, cmd, pl, len, fds, nfds);
    return raw_reply(r, out, outlen);
}

/* Connect and negotiate VERSION, retrying while the board is busy (8 s). */
static void raw_open(struct raw *r, const char *sock)
{
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    memcpy(a.sun_path, sock, strlen(sock) + 1);
    double deadline = tm3test_now_s() + 8;
    for (;;) {
        r->fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
        r->id = 0;
        CHECK(r->fd >= 0);
        if (connect(r->fd, (struct sockaddr *)&a, sizeof a) == 0) {
            struct tm3_version v = {TM3_PROTO_MAJOR, TM3_PROTO_MINOR, TM3_MSG_MAX_BYTES, 0, 0};
            raw_send(r, TM3_CMD_VERSION, &v, sizeof v, NULL, 0);
            uint8_t hb[TM3_MSG_HDR_BYTES];
            struct tm3_msg_hdr h;
            if (raw_read_all(r, hb, sizeof hb, tm3test_now_s() + 5)) {
                tm3_hdr_decode(hb, &h);
                if (h.status == TM3_OK && h.id == r->id) {
                    uint8_t pl[16];
                    CHECK(raw_read_all(r, pl, h.size - TM3_MSG_HDR_BYTES, tm3test_now_s() + 5));
                    return;
                }
            }
        }
        close(r->fd);
        if (tm3test_now_s() > deadline) TM3_FAIL("raw connection to %s refused for 8 s", sock);
        tm3test_sleep_ms(5);
    }
}

static void raw_close(struct raw *r)
{
    if (r->fd >= 0) close(r->fd);
    r->fd = -1;
}

static uint32_t raw_wr(struct raw *r, uint32_t off, uint32_t width, uint64_t v)
{
    struct tm3_reg_write w = {off, width, v};
    return raw_call(r, TM3_CMD_REG_WRITE, &w, sizeof w, NULL, 0, NULL, 0);
}

static uint64_t raw_rd(struct raw *r, uint32_t off, uint32_t width)
{
    struct tm3_reg_read q = {off, width};
    struct tm3_reg_value v = {0};
    uint32_t st = raw_call(r, TM3_CMD_REG_READ, &q, sizeof q, NULL, 0, &v, sizeof v);
    if (st != TM3_OK) TM3_FAIL("REG_READ 0x%x: %s", off, tm3_status_name(st));
    return v.value;
}

/* WINDOW_MAP with fd (none if fd < 0); the status. */
static uint32_t raw_map(struct raw *r, uint32_t index, uint32_t prot, uint64_t size, int fd)
{
    struct tm3_window_map m = {index, prot, size};
    return raw_call(r, TM3_CMD_WINDOW_MAP, &m, sizeof m, &fd, fd >= 0, NULL, 0);
}

/* Write the DMA descriptor (chip, window, SRAM address, length, window offset). */
static void raw_desc(struct raw *r, uint32_t chip, uint32_t win, uint32_t sram, uint32_t len, uint64_t woff)
{
    CHECK_EQ_U64(raw_wr(r, TM3_REG_DMA_CHIP, 4, chip), TM3_OK);
    CHECK_EQ_U64(raw_wr(r, TM3_REG_DMA_WINDOW, 4, win), TM3_OK);
    CHECK_EQ_U64(raw_wr(r, TM3_REG_DMA_SRAM_ADDR, 4, sram), TM3_OK);
    CHECK_EQ_U64(raw_wr(r, TM3_REG_DMA_LEN, 4, len), TM3_OK);
    CHECK_EQ_U64(raw_wr(r, TM3_REG_DMA_WIN_OFFSET, 8, woff), TM3_OK);
}

/* Start a transfer and wait for it to leave BUSY; DMA_STATUS at the end. */
static uint64_t raw_dma(struct raw *r, uint32_t ctrl)
{
    uint32_t st = raw_wr(r, TM3_REG_DMA_CTRL, 4, TM3_DMA_CTRL_START | ctrl);
    if (st != TM3_OK) return TM3_DMA_STATUS_ERROR | (uint64_t)st << TM3_DMA_STATUS_CODE_SHIFT;
    double deadline = tm3test_now_s() + 10;
    for (;;) {
        uint64_t s = raw_rd(r, TM3_REG_DMA_STATUS, 4);
        if (!(s & TM3_DMA_STATUS_BUSY)) return s;
        if (tm3test_now_s() > deadline) TM3_FAIL("DMA still busy after 10 s");
    }
}

/* A memfd named tm3-fault-window of len bytes, filled with bytes of seed. */
static int window_fd(size_t len, uint64_t seed, uint8_t **map)
{
    int fd = memfd_create("tm3-fault-window", MFD_CLOEXEC | MFD_ALLOW_SEALING);
    CHECK(fd >= 0 && ftruncate(fd, (off_t)len) == 0);
    uint8_t *p = mmap(NULL, len, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    CHECK(p != MAP_FAILED);
    uint64_t s = seed;
    for (size_t i = 0; i < len; i++) {
        s = s * 6364136223846793005ull + 1442695040888963407ull;
        p[i] = (uint8_t)(s >> 56);
    }
    if (map) *map = p;
    else munmap(p, len);
    return fd;
}

/* ---- faults ------------------------------------------------------------------------------- */

/* What most fault tests start from: the tool as a subreaper (no orphan escapes the
 * test), a standing board, the small job on `scene` with its reference, and with
 * big the landscape-a job that keeps a tile running long enough to fault it. */
struct fixture {
    struct board b;
    struct job small, big;
    int have_big;
    struct ref want;
};

/* fixture_start on a board whose chips are placed as `placement` in `procs` processes. */
static void fixture_start_placed(struct fixture *f, const char *scene, int big, const char *placement, int procs)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    board_start_umask(&f->b, "board.sock", 022, placement, procs);
    job_init(&f->small, scene, JOB_SMALL_PX, JOB_SMALL_PX);
    f->have_big = big;
    if (big) job_init(&f->big, "landscape-a", JOB_BIG_PX, JOB_BIG_PX);
    ref_make(f->b.sock, &f->small, &f->want);
}

static void fixture_start(struct fixture *f, const char *scene, int big)
{
    fixture_start_placed(f, scene, big, NULL, (int)TM3_NUM_CHIPS);
}

/* The jobs and the reference (the board is stopped by the test, where it says). */
static void fixture_free(struct fixture *f)
{
    ref_free(&f->want);
    job_free(&f->small);
    if (f->have_big) job_free(&f->big);
}

/* After a fault: no process astray and the next render equals the reference. */
static void fixture_check(struct fixture *f, const char *after)
{
    check_processes_of(f->b.pid, f->b.procs);
    verify_render(f->b.sock, &f->small, &f->want, after);
}

/* board_recover through d, close it, then fixture_check. */
static void recover_and_check(struct fixture *f, tm3drv *d, const char *after)
{
    board_recover(d);
    tm3drv_close(d);
    fixture_check(f, after);
}

/* The end of a fixture's test: the board stopped (in 5 s), then fixture_free. */
static void fixture_stop(struct fixture *f)
{
    board_stop(&f->b, 5);
    fixture_free(f);
}

/* kill -9 of each chip in turn while `tm3 render` has its one tile running: the tool
 * exits 1 within 2 s naming the chip and its signal; the board reaps the chip and
 * serves on; the next tool run is refused naming the dead chip; a host's RESET
 * starts a new process and the next render equals the reference. */
TM3_TEST(faults_chip_kill_mid_render)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 0);
    for (uint32_t chip = 0; chip < TM3_NUM_CHIPS; chip++) {
        pid_t pids[TM3_NUM_CHIPS];
        board_chip_pids(f.b.sock, pids);
        struct tm3test_child c;
        cli_render_running(&c, f.b.sock);
        double t_kill = tm3test_now_s();
        CHECK(kill(pids[chip], SIGKILL) == 0);
        int rc = child_finish(&c, 10, "tm3 render after a chip kill");
        double dt = tm3test_now_s() - t_kill;
        if (dt > KILL_DEADLINE_S) TM3_FAIL("tm3 render took %.2f s to report chip %u's death", dt, chip);
        CHECK_EQ_I64(rc, 1);
        char want_msg[96];
        snprintf(want_msg, sizeof want_msg, "chip %u died (process %d killed by signal 9)", chip, (int)pids[chip]);
        CHECK_STR_CONTAINS(c.ebuf, want_msg);
        wait_gone(pids[chip], 2, "the killed chip");
        CHECK(access(tm3test_tmp_path("big.png"), F_OK) != 0); /* no output file from a failed render */
        if (chip == 0) { /* a tool on the board with a dead chip is refused, naming it */
            char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", f.b.sock, "render", "sphere", "-W", "8", "-H", "8",
                            "--no-reference", "--quiet", NULL};
            struct tm3test_child c2;
            tm3test_child_start(&c2, argv, 1);
            CHECK_EQ_I64(child_finish(&c2, 20, "tm3 render on a board with a dead chip"), 1);
            CHECK_STR_CONTAINS(c2.ebuf, "chip 0 died");
        }
        tm3drv *d = host_open(f.b.sock);
        check_board_no_windows(f.b.pid);
        struct tm3_chip_info ci;
        DRV_OK(d, tm3drv_chip_info(d, chip, &ci));
        CHECK_EQ_U64(ci.state, TM3_CHIP_DEAD);
        CHECK_EQ_I64(ci.exit_status, -SIGKILL);
        board_recover(d);
        DRV_OK(d, tm3drv_chip_info(d, chip, &ci));
        CHECK(ci.pid != 0 && (pid_t)ci.pid != pids[chip] && alive((pid_t)ci.pid));
        tm3drv_close(d);
        fixture_check(&f, "a chip kill");
        printf("chip %u killed mid-render: tool exit 1 after %.3f s\n", chip, dt);
    }
    check_no_shm();
    fixture_stop(&f);
}

/* The hung chip's state while its run stays open, as any host sees it: the board
 * serves requests, the run is still on, START is E_RUN_BUSY, DMA to the chip is
 * E_CHIP_BUSY. */
static void check_run_held_open(const char *sock, uint32_t chip)
{
    tm3drv *d = host_open(sock);
    uint32_t v;
    DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &v));
    CHECK(v & TM3_RUN_STATUS_RUNNING);
    DRV_OK(d, tm3drv_read32(d, tm3_chip_reg(chip, TM3_CHIP_STATE), &v));
    CHECK_EQ_U64(v, TM3_CHIP_RUNNING);
    CHECK_EQ_I64(tm3drv_write32(d, TM3_REG_RUN_CTRL, TM3_RUN_START), -TM3_E_RUN_BUSY);
    uint8_t buf[64] = {0};
    CHECK_EQ_I64(tm3drv_dma_write(d, chip, 0, buf, sizeof buf), -TM3_E_CHIP_BUSY);
    tm3drv_close(d);
}

/* Stop chip `chip` with SIGSTOP once a host's render is running with a 1 s limit:
 * the host gives up with "did not finish" within 4 s and exits 1; the run stays open
 * (check_run_held_open).  Returns the stopped pid. */
static pid_t hang_mid_run(const struct board *b, const struct job *big, uint32_t chip)
{
    pid_t pids[TM3_NUM_CHIPS];
    board_chip_pids(b->sock, pids);
    struct host h;
    host_start(&h, b->sock, big, 1000, NULL);
    host_await_running(&h, 20);
    double t0 = tm3test_now_s();
    CHECK(kill(pids[chip], SIGSTOP) == 0);
    int rc = host_finish(&h, 6, "render with a hung chip");
    double dt = tm3test_now_s() - t0;
    CHECK_EQ_I64(rc, 1);
    CHECK_STR_CONTAINS(h.msg, "did not finish within 1000 ms");
    if (dt > 4) TM3_FAIL("the host took %.2f s to give up on the hung chip", dt);
    printf("chip %u hung mid-run: host gave up after %.2f s: %s\n", chip, dt, h.msg);
    check_run_held_open(b->sock, chip);
    return pids[chip];
}

/* A hung chip resumed: SIGSTOP mid-run, host times out; SIGCONT and the run ends
 * ABORTED with every chip ready; the next render equals the reference.  Then a chip
 * hung while idle: `tm3 --timeout 1 render` fails naming the chip's register; after
 * SIGCONT the next render is right again (the late reply is not taken for another). */
TM3_TEST(faults_chip_hung_resumed)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 1);

    pid_t stopped = hang_mid_run(&f.b, &f.big, 1);
    CHECK(kill(stopped, SIGCONT) == 0);
    tm3drv *d = host_open(f.b.sock);
    double deadline = tm3test_now_s() + 3;
    uint32_t rs;
    for (;;) {
        DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &rs));
        if (!(rs & TM3_RUN_STATUS_RUNNING)) break;
        if (tm3test_now_s() > deadline) TM3_FAIL("the run is still open 3 s after SIGCONT");
        tm3test_sleep_ms(5);
    }
    CHECK_EQ_U64(rs, TM3_RUN_STATUS_ABORTED);
    for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
        struct tm3_chip_info ci;
        DRV_OK(d, tm3drv_chip_info(d, c, &ci));
        CHECK_EQ_U64(ci.state, TM3_CHIP_READY);
    }
    recover_and_check(&f, d, "a hung chip resumed");

    /* Hung while idle: the host's PROGRAM of chip 0 gets no reply in its 1 s. */
    pid_t pids[TM3_NUM_CHIPS];
    board_chip_pids(f.b.sock, pids);
    CHECK(kill(pids[0], SIGSTOP) == 0);
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", f.b.sock, "--timeout", "1", "render", "landscape-a", "-W", "24",
                    "-H", "24", "--no-reference", "--quiet", NULL};
    struct tm3test_child c;
    tm3test_child_start(&c, argv, 1);
    int rc = child_finish(&c, 20, "tm3 render with chip 0 hung");
    CHECK_EQ_I64(rc, 1);
    CHECK_STR_CONTAINS(c.ebuf, "program chip 0 as isect: board did not answer");
    printf("chip 0 hung while idle: %s", c.ebuf);
    CHECK(kill(pids[0], SIGCONT) == 0);
    fixture_check(&f, "an idle hung chip resumed");
    verify_render(f.b.sock, &f.small, &f.want, "an idle hung chip resumed (twice)");
    fixture_stop(&f);
}

/* A hung chip reset by a host: SIGSTOP mid-run, the host's ABORT cannot stop it
 * and the run stays open; `tm3 --board S reset` (no CHIP: every dead, errored or
 * hung chip) kills the hung
 * process and starts a new one; the run ends ABORTED as a chip fault, every chip is
 * usable, and the next render equals the reference. */
/* Chip 1's process stopped mid-run (hang_mid_run), the probes' errors cleared, then
 * `tm3 reset`, which must exit 0 (its output in c, printed under `what`); returns
 * the stopped pid. */
static pid_t hang_then_reset(struct fixture *f, struct tm3test_child *c, const char *what)
{
    pid_t stopped = hang_mid_run(&f->b, &f->big, 1);
    tm3drv *d = host_open(f->b.sock); /* forget the errors the probes of the open run left */
    DRV_OK(d, tm3drv_write32(d, TM3_REG_ERR_STATUS, TM3_ERR_ALL));
    tm3drv_close(d);
    char *argv[] = {(char *)tm3test_bin_path("tm3"), "--board", f->b.sock, "reset", NULL};
    tm3test_child_start(c, argv, 1);
    int rc = child_finish(c, 20, "tm3 reset with a chip process hung");
    if (rc != 0) TM3_FAIL("%s: tm3 reset exited %d: %s", what, rc, c->ebuf);
    printf("%s: tm3 reset: %s", what, c->obuf);
    return stopped;
}

TM3_TEST(faults_chip_hung_reset)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 1);

    struct tm3test_child c;
    pid_t stopped = hang_then_reset(&f, &c, "chip 1");
    CHECK_STR_CONTAINS(c.obuf, "chip 1: running -> blank (pid ");
    CHECK(!strstr(c.obuf, "chip 0:") && !strstr(c.obuf, "chip 2:")); /* the settled ones are left alone */
    wait_gone(stopped, 2, "the hung chip after RESET");
    tm3drv *d = host_open(f.b.sock);
    uint32_t rs, code;
    DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &rs));
    CHECK_EQ_U64(rs, TM3_RUN_STATUS_ABORTED);
    DRV_OK(d, tm3drv_read32(d, TM3_REG_ERR_CODE, &code));
    CHECK_EQ_U64(code, TM3_E_CHIP_DEAD | 2u << 16);
    struct tm3_chip_info ci;
    DRV_OK(d, tm3drv_chip_info(d, 1, &ci));
    CHECK_EQ_U64(ci.state, TM3_CHIP_BLANK);
    CHECK(ci.pid > 0 && (pid_t)ci.pid != stopped);
    recover_and_check(&f, d, "a hung chip reset");
    fixture_stop(&f);
}

/* A chip hung longer than the board waits for a control reply (2 s): the board
 * gives up on the PROGRAM, and the chip's answer arrives only after SIGCONT, while
 * the board waits for the next request's.  That late answer must not be taken for
 * the next one (control messages carry a sequence number): a PROGRAM with bad
 * parameters is refused, not "accepted" by the stale OK; a good one is accepted,
 * and the next render equals the reference. */
TM3_TEST(faults_chip_late_reply)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 0);
    tm3drv *d = host_open(f.b.sock);
    pid_t pids[TM3_NUM_CHIPS];
    chip_pids(d, pids);
    /* linktest to chip 2 (nothing to send), or to itself */
    uint32_t good[TM3_NUM_PARAMS] = {2, 0, 0x1000, 0, 1, 0}, bad[TM3_NUM_PARAMS] = {1, 0, 0x1000, 0, 1, 0};
    CHECK(kill(pids[1], SIGSTOP) == 0);
    double t0 = tm3test_now_s();
    CHECK(tm3drv_program(d, 1, TM3_ROLE_LINKTEST, good) != 0); /* the board's 2 s pass */
    printf("PROGRAM of a stopped chip: %s after %.2f s\n", tm3drv_errmsg(d), tm3test_now_s() - t0);
    CHECK(tm3test_now_s() - t0 >= 1.9);
    /* Resume the chip while the board waits for the next request's reply: the
     * chip then answers the old PROGRAM (OK) and the new one (refused), in that
     * order, inside the board's wait. */
    pid_t waker = fork();
    CHECK(waker >= 0);
    if (waker == 0) {
        usleep(300 * 1000);
        kill(pids[1], SIGCONT);
        _exit(0);
    }
    int rc = tm3drv_program(d, 1, TM3_ROLE_LINKTEST, bad);
    int st;
    CHECK(waitpid(waker, &st, 0) == waker);
    if (rc == 0) TM3_FAIL("a PROGRAM with DEST = itself was accepted: the late OK was taken for its reply");
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "DEST must be another chip");
    DRV_OK(d, tm3drv_program(d, 1, TM3_ROLE_LINKTEST, good));
    DRV_OK(d, tm3drv_reset_chip(d, 1));
    recover_and_check(&f, d, "after a late control reply");
    fixture_stop(&f);
}

/* A hung chip killed: SIGSTOP mid-run, host times out, kill -9 of the stopped
 * process ends the run as a chip fault; RESET and the next render equals the
 * reference.  Then a chip hung while the board is stopped: SIGTERM still stops the
 * board within its bounded waits (exit 0, socket removed, every chip gone), and a
 * new board on the same path renders the reference. */
TM3_TEST(faults_chip_hung_killed)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 1);

    pid_t stopped = hang_mid_run(&f.b, &f.big, 2);
    CHECK(kill(stopped, SIGKILL) == 0);
    wait_gone(stopped, 2, "the killed hung chip");
    tm3drv *d = host_open(f.b.sock);
    double deadline = tm3test_now_s() + 3;
    struct tm3_chip_info ci;
    for (;;) {
        DRV_OK(d, tm3drv_chip_info(d, 2, &ci));
        if (ci.state == TM3_CHIP_DEAD) break;
        if (tm3test_now_s() > deadline) TM3_FAIL("chip 2 not reported dead 3 s after kill -9");
        tm3test_sleep_ms(5);
    }
    uint32_t rs;
    DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &rs));
    CHECK_EQ_U64(rs, TM3_RUN_STATUS_ABORTED);
    recover_and_check(&f, d, "a hung chip killed");

    /* Hung chip 3, then the board is told to stop. */
    pid_t pids[TM3_NUM_CHIPS];
    board_chip_pids(f.b.sock, pids);
    CHECK(kill(pids[3], SIGSTOP) == 0);
    double t0 = tm3test_now_s();
    board_stop(&f.b, 5);
    printf("board stopped with chip 3 hung in %.2f s\n", tm3test_now_s() - t0);
    for (int i = 0; i < 4; i++) CHECK(!alive(pids[i]));
    board_start(&f.b, "board.sock");
    verify_render(f.b.sock, &f.small, &f.want, "a board stopped around a hung chip");
    check_processes(f.b.pid);
    fixture_stop(&f);
}

/* The host leaves in the middle of a 2 MiB DMA (both directions, 16 times):
 * the next host finds the transfer ended (ERROR with E_INTERNAL and the bytes moved so
 * far in place, exactly DMA_DONE_BYTES of them, or DONE), no window left in the board,
 * and a correct render. */
/* Placement (tests/test_faults.c's matrix on boards whose chips share processes):
 * one placement of all four chips, and the split with the hot pair (isect and
 * hierarchy) in one process. */
static const struct {
    const char *placement;
    int procs;
    uint32_t mates; /* the chips that share chip 1's process */
} placed_boards[] = {{"one", 1, 0xf}, {"0,0,1,1", 2, 0x3}};

/* kill -9 of chip 1's process mid-render: the tool exits 1 within 2 s naming chip 0
 * (the first dead chip) and the chips that died with it; every chip of that
 * process is dead with the signal, the others are not; one RESET starts a new
 * process for them all (one pid), and the next render equals the reference. */
TM3_TEST(faults_placed_chip_kill)
{
    for (size_t k = 0; k < sizeof placed_boards / sizeof placed_boards[0]; k++) {
        struct fixture f;
        fixture_start_placed(&f, "landscape-a", 0, placed_boards[k].placement, placed_boards[k].procs);
        pid_t pids[TM3_NUM_CHIPS];
        board_chip_pids(f.b.sock, pids);
        for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++)
            CHECK_EQ_I64(pids[c] == pids[1], (int)(placed_boards[k].mates >> c & 1));
        struct tm3test_child c;
        cli_render_running_at(&c, f.b.sock, "cycle"); /* co-located chips render faster: the slower model */
        double t_kill = tm3test_now_s();
        CHECK(kill(pids[1], SIGKILL) == 0);
        int rc = child_finish(&c, 10, "tm3 render after a shared chip process was killed");
        double dt = tm3test_now_s() - t_kill;
        if (dt > KILL_DEADLINE_S) TM3_FAIL("tm3 render took %.2f s to report the death", dt);
        CHECK_EQ_I64(rc, 1);
        char want_msg[128];
        snprintf(want_msg, sizeof want_msg, "chip 0 died (process %d killed by signal 9; with it chips 1",
                 (int)pids[1]);
        CHECK_STR_CONTAINS(c.ebuf, want_msg);
        wait_gone(pids[1], 2, "the killed chip process");
        tm3drv *d = host_open(f.b.sock);
        for (uint32_t chip = 0; chip < TM3_NUM_CHIPS; chip++) {
            struct tm3_chip_info ci;
            DRV_OK(d, tm3drv_chip_info(d, chip, &ci));
            if (placed_boards[k].mates >> chip & 1) {
                CHECK_EQ_U64(ci.state, TM3_CHIP_DEAD);
                CHECK_EQ_I64(ci.exit_status, -SIGKILL);
            } else {
                CHECK(ci.state != TM3_CHIP_DEAD && (pid_t)ci.pid == pids[chip]);
            }
        }
        DRV_OK(d, tm3drv_reset_chip(d, 1)); /* one RESET restarts the whole process */
        pid_t now[TM3_NUM_CHIPS];
        chip_pids(d, now);
        for (uint32_t chip = 0; chip < TM3_NUM_CHIPS; chip++)
            if (placed_boards[k].mates >> chip & 1) CHECK(now[chip] == now[1] && now[1] != pids[1] && alive(now[1]));
        recover_and_check(&f, d, "a shared chip process killed");
        printf("%s: chip 1's process killed mid-render: tool exit 1 after %.3f s\n", placed_boards[k].placement, dt);
        fixture_stop(&f);
    }
}

/* A shared chip process stopped mid-run (SIGSTOP): the host gives up, the run stays
 * open, and `tm3 reset` kills the process and starts a new one for all its chips;
 * the next render equals the reference. */
TM3_TEST(faults_placed_chip_hung_reset)
{
    for (size_t k = 0; k < sizeof placed_boards / sizeof placed_boards[0]; k++) {
        struct fixture f;
        fixture_start_placed(&f, "landscape-a", 1, placed_boards[k].placement, placed_boards[k].procs);
        struct tm3test_child c;
        pid_t stopped = hang_then_reset(&f, &c, placed_boards[k].placement);
        wait_gone(stopped, 2, "the hung chip process after RESET");
        tm3drv *d = host_open(f.b.sock);
        uint32_t rs;
        DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &rs));
        CHECK_EQ_U64(rs, TM3_RUN_STATUS_ABORTED);
        pid_t now[TM3_NUM_CHIPS];
        chip_pids(d, now);
        for (uint32_t chip = 0; chip < TM3_NUM_CHIPS; chip++)
            if (placed_boards[k].mates >> chip & 1) CHECK(now[chip] == now[1] && now[1] != stopped);
        recover_and_check(&f, d, "a hung shared chip process reset");
        fixture_stop(&f);
    }
}

TM3_TEST(faults_host_gone_mid_dma)
{
    struct fixture f;
    fixture_start(&f, "sphere", 0);
    const size_t len = TM3_SRAM_BYTES;
    uint8_t *before = malloc(len), *after = malloc(len);
    CHECK(before && after);
    int aborted = 0, completed = 0, partial = 0;
    for (int rep = 0; rep < 16; rep++) {
        int to_host = rep % 2;
        /* A known SRAM image first. */
        tm3drv *d = host_open(f.b.sock);
        check_board_no_windows(f.b.pid);
        for (size_t i = 0; i < len; i++) before[i] = (uint8_t)(i * 7 + rep);
        DRV_OK(d, tm3drv_dma_write(d, 1, 0, before, len));
        tm3drv_close(d);
        /* The raw host: map, start, see it busy, vanish. */
        struct raw r;
        raw_open(&r, f.b.sock);
        uint8_t *win;
        int fd = window_fd(len, 100 + (uint64_t)rep, &win);
        CHECK_EQ_U64(raw_map(&r, 0, TM3_WIN_READ | TM3_WIN_WRITE, len, fd), TM3_OK);
        raw_desc(&r, 1, 0, 0, (uint32_t)len, 0);
        /* Leave with START (the board stopped meanwhile, so it finds the end of stream
         * queued behind START and moves no byte), once part has moved (the board
         * stopped as it is seen), after START's reply, or after one more request. */
        struct tm3_reg_write go = {TM3_REG_DMA_CTRL, 4, TM3_DMA_CTRL_START | (to_host ? TM3_DMA_CTRL_TO_HOST : 0)};
        int how = rep / 2 % 4;
        if (how == 0) CHECK(kill(f.b.pid, SIGSTOP) == 0);
        raw_send(&r, TM3_CMD_REG_WRITE, &go, sizeof go, NULL, 0);
        uint64_t st = TM3_DMA_STATUS_BUSY;
        if (how == 0) CHECK(shutdown(r.fd, SHUT_WR) == 0 && kill(f.b.pid, SIGCONT) == 0);
        if (how >= 1) CHECK_EQ_U64(raw_reply(&r, NULL, 0), TM3_OK);
        if (how == 1) { /* watch it move; stop the board once part of it has */
            for (;;) {
                uint64_t moved = raw_rd(&r, TM3_REG_DMA_DONE_BYTES, 4);
                if (moved >= len) break;
                if (moved > 0) {
                    CHECK(kill(f.b.pid, SIGSTOP) == 0);
                    CHECK(shutdown(r.fd, SHUT_WR) == 0 && kill(f.b.pid, SIGCONT) == 0);
                    break;
                }
            }
        }
        if (how == 3) st = raw_rd(&r, TM3_REG_DMA_STATUS, 4);
        if (how == 0) { /* the board answers START, then closes */
            uint8_t hb[16];
            CHECK(raw_read_all(&r, hb, sizeof hb, tm3test_now_s() + 5) == 1);
            CHECK(raw_read_all(&r, hb, 1, tm3test_now_s() + 5) == 0);
        }
        raw_close(&r);
        /* The next host. */
        d = host_open(f.b.sock);
        check_board_no_windows(f.b.pid);
        uint32_t s, done;
        DRV_OK(d, tm3drv_read32(d, TM3_REG_DMA_STATUS, &s));
        DRV_OK(d, tm3drv_read32(d, TM3_REG_DMA_DONE_BYTES, &done));
        CHECK(done <= len);
        if (s == (TM3_DMA_STATUS_ERROR | (uint32_t)TM3_E_INTERNAL << TM3_DMA_STATUS_CODE_SHIFT)) {
            CHECK(done < len);
            aborted++;
            partial += done > 0;
        } else {
            CHECK_EQ_U64(s, TM3_DMA_STATUS_DONE);
            CHECK_EQ_U64(done, len);
            completed++;
        }
        DRV_OK(d, tm3drv_dma_read(d, 1, 0, after, len));
        if (to_host) {
            CHECK(memcmp(after, before, len) == 0); /* SRAM -> window leaves SRAM alone */
            CHECK(memcmp(win, before, done) == 0);  /* the host's window got the moved prefix */
        } else {
            CHECK(memcmp(after, win, done) == 0);
            CHECK(memcmp(after + done, before + done, len - done) == 0);
        }
        DRV_OK(d, tm3drv_write32(d, TM3_REG_ERR_STATUS, TM3_ERR_ALL));
        tm3drv_close(d);
        printf("rep %d (%s): DMA_STATUS 0x%llx when seen, then 0x%x with %u of %zu bytes moved\n", rep,
               to_host ? "to host" : "to SRAM", (unsigned long long)st, s, done, len);
        munmap(win, len);
        close(fd);
    }
    printf("host gone mid-DMA: %d transfers cut short (%d after moving part), %d had completed\n", aborted,
           partial, completed);
    CHECK(aborted >= 4); /* at least the four that left with their START */
    fixture_check(&f, "hosts gone mid-DMA");
    board_stop(&f.b, 5);
    free(before);
    free(after);
    fixture_free(&f);
}

/* The host killed -9 in the middle of a render (its tile running): the board aborts
 * the run, unmaps the host's window, and the next host renders the reference. */
TM3_TEST(faults_host_killed_mid_render)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 0);
    for (int rep = 0; rep < 2; rep++) {
        struct tm3test_child c;
        cli_render_running(&c, f.b.sock);
        CHECK(kill(c.pid, SIGKILL) == 0);
        CHECK_EQ_I64(child_finish(&c, 5, "tm3 render after kill -9"), 128 + SIGKILL);
        tm3drv *d = host_open(f.b.sock);
        check_board_no_windows(f.b.pid);
        uint32_t rs;
        DRV_OK(d, tm3drv_read32(d, TM3_REG_RUN_STATUS, &rs));
        CHECK_EQ_U64(rs, TM3_RUN_STATUS_ABORTED);
        DRV_OK(d, tm3drv_check_chips(d));
        tm3drv_close(d);
        fixture_check(&f, "a host killed mid-render");
    }
    fixture_stop(&f);
}

/* Two hosts connect at the same moment: exactly one gets the board, the other is
 * told it is busy (protocol §1); a third that tries while the first renders is
 * refused too, and the first's render is undisturbed; afterwards the board serves
 * the next host. */
TM3_TEST(faults_two_hosts)
{
    struct fixture f;
    fixture_start(&f, "tm3-model", 0);
    for (int rep = 0; rep < 3; rep++) {
        int go[2], rel[2], rep_fd[2][2];
        CHECK(pipe(go) == 0 && pipe(rel) == 0);
        pid_t pid[2];
        for (int k = 0; k < 2; k++) {
            CHECK(pipe(rep_fd[k]) == 0);
            fflush(NULL);
            pid[k] = fork();
            CHECK(pid[k] >= 0);
            if (pid[k] == 0) {
                prctl(PR_SET_PDEATHSIG, SIGKILL);
                close(rep_fd[k][0]);
                char x, err[512] = "";
                if (read(go[0], &x, 1) != 1) _exit(3);
                tm3drv *d = tm3drv_open(f.b.sock, 10000, err, sizeof err);
                if (!d) {
                    dprintf(rep_fd[k][1], "B%s", err);
                    _exit(1);
                }
                if (write(rep_fd[k][1], "W", 1) != 1) _exit(3);
                struct render_result r;
                int rc = job_render(d, &f.small, 0, NULL, NULL, &r, err, sizeof err);
                if (rc == 0) rc = same_as_ref(&r, &f.want, err, sizeof err);
                dprintf(rep_fd[k][1], rc ? "E%s" : "O", err);
                close(rep_fd[k][1]);
                if (read(rel[0], &x, 1) != 1) _exit(3); /* hold the board until told */
                tm3drv_close(d);
                _exit(rc ? 1 : 0);
            }
            close(rep_fd[k][1]);
        }
        CHECK(write(go[1], "gg", 2) == 2);
        char said[2][600];
        for (int k = 0; k < 2; k++) {
            size_t n = 0;
            double deadline = tm3test_now_s() + 20;
            for (;;) {
                struct pollfd p = {rep_fd[k][0], POLLIN, 0};
                if (tm3test_now_s() > deadline) TM3_FAIL("host %d said nothing within 20 s", k);
                if (poll(&p, 1, 10) <= 0) continue;
                ssize_t m = read(rep_fd[k][0], said[k] + n, sizeof said[k] - 1 - n);
                if (m <= 0) break;
                n += (size_t)m;
                said[k][n] = 0;
                if (said[k][0] == 'W' && n == 1) { /* the winner holds the board: a third host is refused */
                    char err[512];
                    tm3drv *d3 = tm3drv_open(f.b.sock, 5000, err, sizeof err);
                    if (d3) TM3_FAIL("a third host got the board while host %d held it", k);
                    CHECK_STR_CONTAINS(err, "busy");
                }
            }
            said[k][n] = 0;
        }
        int winners = (said[0][0] == 'W') + (said[1][0] == 'W');
        if (winners != 1) TM3_FAIL("%d hosts got the board (said \"%s\" and \"%s\")", winners, said[0], said[1]);
        for (int k = 0; k < 2; k++) {
            if (said[k][0] == 'W') {
                if (strcmp(said[k], "WO")) TM3_FAIL("the host that got the board: %s", said[k] + 1);
            } else {
                CHECK(said[k][0] == 'B');
                CHECK_STR_CONTAINS(said[k], "busy");
            }
        }
        char err3[512]; /* the winner still holds the board: a third host is refused */
        tm3drv *d3 = tm3drv_open(f.b.sock, 5000, err3, sizeof err3);
        if (d3) TM3_FAIL("a third host got the board while another held it");
        CHECK_STR_CONTAINS(err3, "busy");
        CHECK(write(rel[1], "rr", 2) == 2);
        for (int k = 0; k < 2; k++) {
            int st;
            CHECK(waitpid(pid[k], &st, 0) == pid[k]);
            CHECK(WIFEXITED(st) && WEXITSTATUS(st) == (said[k][0] == 'W' ? 0 : 1));
            close(rep_fd[k][0]);
        }
        close(go[0]);
        close(go[1]);
        close(rel[0]);
        close(rel[1]);
        fixture_check(&f, "two hosts at once");
    }
    fixture_stop(&f);
}

/* The board killed -9 in the middle of a render: the tool exits 1 within 2 s; every
 * chip dies with the board (PDEATHSIG); the socket file stays, refusing connections;
 * a new board on the same path replaces it and renders what the first one did. */
TM3_TEST(faults_board_crash_restart)
{
    struct fixture f;
    fixture_start(&f, "landscape-a", 0);
    for (int rep = 0; rep < 2; rep++) {
        pid_t pids[TM3_NUM_CHIPS];
        board_chip_pids(f.b.sock, pids);
        struct tm3test_child c;
        cli_render_running(&c, f.b.sock);
        double t_kill = tm3test_now_s();
        CHECK(kill(f.b.pid, SIGKILL) == 0);
        int rc = child_finish(&c, 10, "tm3 render after the board was killed");
        double dt = tm3test_now_s() - t_kill;
        CHECK_EQ_I64(rc, 1);
        if (dt > KILL_DEADLINE_S) TM3_FAIL("tm3 render took %.2f s to notice the board's death", dt);
        printf("board killed mid-render: tool exit 1 after %.3f s: %s", dt, c.ebuf);
        int st = board_reap(&f.b, 2);
        CHECK(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL);
        for (int i = 0; i < 4; i++) wait_gone(pids[i], 2, "a chip of the killed board");
        check_processes(0);
        check_no_shm();
        struct stat s;
        CHECK(lstat(f.b.sock, &s) == 0 && S_ISSOCK(s.st_mode)); /* stale: nobody could remove it */
        char err[256];
        CHECK(tm3drv_open(f.b.sock, 1000, err, sizeof err) == NULL);
        CHECK_STR_CONTAINS(err, "cannot connect");
        board_start(&f.b, "board.sock");
        fixture_check(&f, "the board restarted after a crash");
    }
    fixture_stop(&f);
}

/* Random bytes flipped in the scene, node table, camera and shading images before a
 * render (host data the chips read from SRAM: nothing in it is trusted): every chip
 * survives each render (it may fail with an error), and a clean render afterwards
 * equals the reference. */
TM3_TEST(faults_corrupt_sram)
{
    struct fixture f;
    fixture_start(&f, "tm3-model", 0);
    uint64_t s = 0x5eed;
    int failed = 0, rounds = 40;
    tm3drv *d = host_open(f.b.sock);
    pid_t pids[TM3_NUM_CHIPS];
    chip_pids(d, pids);
    for (int rep = 0; rep < rounds; rep++) {
        struct hier_image img = f.small.h;
        struct job j = f.small;
        uint8_t *geo = malloc(img.geometry.len), *nodes = malloc(img.nodes_len), *tab = malloc(f.small.st.len);
        CHECK(geo && nodes && tab);
        memcpy(geo, img.geometry.sram, img.geometry.len);
        memcpy(nodes, img.nodes, img.nodes_len);
        memcpy(tab, f.small.st.bytes, f.small.st.len);
        img.geometry.sram = geo;
        img.nodes = nodes;
        j.st.bytes = tab;
        int flips = 1 + rep % 8;
        for (int k = 0; k < flips; k++) {
            s = s * 6364136223846793005ull + 1442695040888963407ull;
            uint64_t x = s >> 16;
            uint8_t bit = (uint8_t)(1u << (x & 7));
            switch ((x >> 3) % 5) {
            case 0: geo[(x >> 8) % 64] ^= bit; break;        /* the scene header and first records */
            case 1: geo[(x >> 8) % img.geometry.len] ^= bit; break;
            case 2: nodes[(x >> 8) % 64] ^= bit; break;      /* the hierarchy header */
            case 3: nodes[(x >> 8) % img.nodes_len] ^= bit; break;
            default: tab[(x >> 8) % (f.small.st.len < 64 ? f.small.st.len : 64)] ^= bit; break;
            }
        }
        if (rep % 10 == 9) j.cam.base[rep % 3] ^= 1ll << (rep % 40); /* a wild camera */
        char err[512];
        struct render_result r;
        int rc = job_render_img(d, &j, &img, 3000, NULL, NULL, &r, err, sizeof err);
        if (rc == 0) render_result_free(&r);
        else {
            failed++;
            printf("round %d: %s\n", rep, err);
        }
        for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) {
            struct tm3_chip_info ci;
            DRV_OK(d, tm3drv_chip_info(d, c, &ci));
            if (ci.state == TM3_CHIP_DEAD || (pid_t)ci.pid != pids[c])
                TM3_FAIL("round %d: chip %u died (exit status %d) on corrupted SRAM; the render said: %s", rep, c,
                         ci.exit_status, rc ? err : "ok");
        }
        if (rc) { /* an aborted render leaves chips in error: reset them as a host would */
            for (uint32_t c = 0; c < TM3_NUM_CHIPS; c++) DRV_OK(d, tm3drv_reset_chip(d, c));
            board_recover(d);
            chip_pids(d, pids);
        }
        free(geo);
        free(nodes);
        free(tab);
    }
    tm3drv_close(d);
    printf("corrupted SRAM: %d rounds, %d renders refused or failed, no chip died\n", rounds, failed);
    fixture_check(&f, "corrupted SRAM images");
    fixture_stop(&f);
}

/* ---- security ------------------------------------------------------------------------------ */

/* The socket is mode 0600 and ours even under umask 0; a board on another path
 * cannot take a live board's socket (covered by board_socket_files) . */
TM3_TEST(faults_security_socket_mode)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct board b;
    board_start_umask(&b, "open.sock", 0, NULL, 0);
    struct stat st;
    CHECK(lstat(b.sock, &st) == 0 && S_ISSOCK(st.st_mode));
    CHECK_EQ_U64(st.st_mode & 07777, 0600);
    CHECK_EQ_U64(st.st_uid, getuid());
    board_stop(&b, 5);
}

/* The board uses a window only as its descriptor allows and only inside it: a
 * read-only or write-only descriptor, or a write-sealed memfd, is refused as a
 * window the board would write; DMA never touches window bytes past the mapped
 * size; an unmapped index is refused and no longer mapped in the board. */
TM3_TEST(faults_security_windows)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct board b;
    board_start(&b, "board.sock");
    struct raw r;
    raw_open(&r, b.sock);
    uint8_t *p;
    int fd = window_fd(8192, 1, &p);
    char path[64];
    snprintf(path, sizeof path, "/proc/self/fd/%d", fd);
    int ro = open(path, O_RDONLY | O_CLOEXEC), wo = open(path, O_WRONLY | O_CLOEXEC);
    CHECK(ro >= 0 && wo >= 0);
    CHECK_EQ_U64(raw_map(&r, 0, TM3_WIN_WRITE, 4096, ro), TM3_E_WINDOW);
    CHECK_EQ_U64(raw_map(&r, 0, TM3_WIN_READ | TM3_WIN_WRITE, 4096, ro), TM3_E_WINDOW);
    CHECK_EQ_U64(raw_map(&r, 0, TM3_WIN_READ, 4096, wo), TM3_E_WINDOW);
    CHECK_EQ_U64(raw_map(&r, 0, TM3_WIN_WRITE, 4096, wo), TM3_E_WINDOW);
    CHECK_EQ_U64(raw_map(&r, 0, TM3_WIN_READ, 4096, ro), TM3_OK); /* what the descriptor allows */
    /* A read-only window is never written: SRAM -> window is refused. */
    raw_desc(&r, 0, 0, 0, 4096, 0);
    uint64_t st = raw_dma(&r, TM3_DMA_CTRL_TO_HOST);
    CHECK_EQ_U64(st, TM3_DMA_STATUS_ERROR | (uint64_t)TM3_E_WINDOW << TM3_DMA_STATUS_CODE_SHIFT);
    /* A memfd sealed against writes cannot be a window the board writes. */
    int sealed = window_fd(4096, 2, NULL);
    CHECK(fcntl(sealed, F_ADD_SEALS, F_SEAL_WRITE | F_SEAL_SHRINK | F_SEAL_GROW) == 0);
    CHECK_EQ_U64(raw_map(&r, 1, TM3_WIN_WRITE, 4096, sealed), TM3_E_WINDOW);
    CHECK_EQ_U64(raw_map(&r, 1, TM3_WIN_READ, 4096, sealed), TM3_OK);
    /* Only the mapped size: a 4096-byte window on an 8192-byte memfd. */
    uint8_t copy[8192];
    memcpy(copy, p, sizeof copy);
    CHECK_EQ_U64(raw_map(&r, 2, TM3_WIN_READ | TM3_WIN_WRITE, 4096, fd), TM3_OK);
    raw_desc(&r, 0, 2, 0, 4096, 0);
    CHECK_EQ_U64(raw_dma(&r, TM3_DMA_CTRL_TO_HOST), TM3_DMA_STATUS_DONE);
    CHECK(memcmp(p + 4096, copy + 4096, 4096) == 0); /* past the window: untouched */
    raw_desc(&r, 0, 2, 0, 4096, 1);
    CHECK_EQ_U64(raw_dma(&r, TM3_DMA_CTRL_TO_HOST), TM3_DMA_STATUS_ERROR | (uint64_t)TM3_E_DMA_RANGE << 16);
    raw_desc(&r, 0, 2, 0, 1, 4096);
    CHECK_EQ_U64(raw_dma(&r, 0), TM3_DMA_STATUS_ERROR | (uint64_t)TM3_E_DMA_RANGE << 16);
    CHECK(memcmp(p + 4096, copy + 4096, 4096) == 0);
    /* Unmapped: refused, and gone from the board's address space. */
    struct tm3_window_unmap u = {0, 0};
    for (uint32_t i = 0; i < 3; i++) {
        u.index = i;
        CHECK_EQ_U64(raw_call(&r, TM3_CMD_WINDOW_UNMAP, &u, sizeof u, NULL, 0, NULL, 0), TM3_OK);
    }
    raw_desc(&r, 0, 2, 0, 16, 0);
    CHECK_EQ_U64(raw_dma(&r, 0), TM3_DMA_STATUS_ERROR | (uint64_t)TM3_E_WINDOW << 16);
    check_board_no_windows(b.pid);
    raw_close(&r);
    close(sealed);
    close(ro);
    close(wo);
    munmap(p, 8192);
    close(fd);
    board_stop(&b, 5);
}

/* Descriptors are never kept by accident: fds sent with frames that take none, too
 * many with a WINDOW_MAP, more than the board reads in one go, or with a request
 * before VERSION, are all closed; after the host leaves the board holds exactly
 * what it held before it came. */
TM3_TEST(faults_security_descriptors)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    struct board b;
    board_start(&b, "board.sock");
    tm3test_sleep_ms(50); /* the readiness probe's close has been seen */
    int idle = proc_fd_count(b.pid);
    struct raw r;
    raw_open(&r, b.sock);
    int base = idle + 1; /* the host's socket */
    await_fd_count(b.pid, base, "with one host");
    int fds[40];
    for (int i = 0; i < 40; i++) fds[i] = window_fd(4096, (uint64_t)i, NULL);
    struct tm3_reg_read q = {TM3_REG_ID, 4};
    struct tm3_reg_value v;
    for (int i = 0; i < 50; i++) /* one fd with a frame that takes none */
        CHECK_EQ_U64(raw_call(&r, TM3_CMD_REG_READ, &q, sizeof q, &fds[i % 40], 1, &v, sizeof v), TM3_OK);
    struct tm3_window_map m = {0, TM3_WIN_READ, 4096};
    for (int i = 0; i < 20; i++) /* three with a WINDOW_MAP: refused, all closed */
        CHECK_EQ_U64(raw_call(&r, TM3_CMD_WINDOW_MAP, &m, sizeof m, &fds[i], 3, NULL, 0), TM3_E_WINDOW);
    for (int i = 0; i < 5; i++) /* forty at once: more than one read takes */
        CHECK_EQ_U64(raw_call(&r, TM3_CMD_REG_READ, &q, sizeof q, fds, 40, &v, sizeof v), TM3_OK);
    struct tm3_window_unmap u = {9, 0};
    CHECK_EQ_U64(raw_call(&r, TM3_CMD_WINDOW_UNMAP, &u, sizeof u, fds, 2, NULL, 0), TM3_E_WINDOW);
    await_fd_count(b.pid, base, "after 75 frames with stray descriptors");
    /* A window mapped, replaced and unmapped holds nothing afterwards. */
    CHECK_EQ_U64(raw_map(&r, 4, TM3_WIN_READ, 4096, fds[0]), TM3_OK);
    CHECK_EQ_U64(raw_map(&r, 4, TM3_WIN_READ, 4096, fds[1]), TM3_OK);
    u.index = 4;
    CHECK_EQ_U64(raw_call(&r, TM3_CMD_WINDOW_UNMAP, &u, sizeof u, NULL, 0, NULL, 0), TM3_OK);
    await_fd_count(b.pid, base, "after a window was mapped, replaced and unmapped");
    check_board_no_windows(b.pid);
    raw_close(&r);
    /* Before VERSION: refused, fd closed, and so is a connection refused as busy. */
    struct raw r2;
    raw_open(&r2, b.sock);
    struct raw r3 = {socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0), 0};
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    memcpy(a.sun_path, b.sock, strlen(b.sock) + 1);
    CHECK(connect(r3.fd, (struct sockaddr *)&a, sizeof a) == 0);
    uint8_t hb[16];
    CHECK(raw_read_all(&r3, hb, 16, tm3test_now_s() + 5)); /* the busy frame */
    raw_close(&r3);
    raw_close(&r2);
    await_fd_count(b.pid, idle, "after the hosts left"); /* the board has seen both leave */
    struct raw r4 = {socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0), 0};
    CHECK(connect(r4.fd, (struct sockaddr *)&a, sizeof a) == 0);
    raw_send(&r4, TM3_CMD_REG_READ, &q, sizeof q, fds, 4);
    CHECK_EQ_U64(raw_reply(&r4, NULL, 0), TM3_E_NOT_NEGOTIATED);
    raw_close(&r4);
    await_fd_count(b.pid, idle, "after every host left");
    for (int i = 0; i < 40; i++) close(fds[i]);
    board_stop(&b, 5);
}

/* ---- soak ---------------------------------------------------------------------------------- */

/* tm3-soak, short: 50 varied renders (8..24 px) against one board, every image checked, memory
 * and descriptors of every process sampled (the full 1,000: `make soak`). */
/* tm3-soak -n N on a board placed as `placement`: every render equal to its
 * configuration's reference, no growth, no chip restarted. */
static void soak_short(const char *placement, const char *n)
{
    prctl(PR_SET_CHILD_SUBREAPER, 1);
    char *argv[] = {(char *)tm3test_bin_path("tm3-soak"), "--bin", (char *)tm3test_bindir(), "-n", (char *)n, "--configs", "10",
                    "--max-size", "24", "--sample-every", "10", "--placement", (char *)placement, NULL};
    struct tm3test_child c;
    tm3test_child_start(&c, argv, 1);
    int rc = child_finish(&c, 170, "tm3-soak");
    printf("%s", c.obuf);
    if (rc != 0) TM3_FAIL("tm3-soak --placement %s exited %d: %s %s", placement, rc, c.obuf, c.ebuf);
    CHECK_STR_CONTAINS(c.obuf, "soak: PASS");
    check_processes(0);
}

TM3_TEST(faults_soak_short) { soak_short("per-chip", "50"); }

/* The same soak on a board with all chips in one process and on a two-process split. */
TM3_TEST(faults_soak_placed)
{
    soak_short("one", "30");
    soak_short("0,1,1,0", "30");
}
