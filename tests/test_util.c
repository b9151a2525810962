/*
 * test_util.c - helpers several test files share (declared in tm3test.h): a
 * splitmix64 stream, meshes of random independent triangles, and an embedded
 * board that fails the test when it cannot start; a standing board; a child
 * process with its output on pipes.
 */
#include "tm3test.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>

#include "mesh.h"
#include "render.h"
#include "scenes.h"
#include "standalone_util.h"
#include "tm3drv.h"

uint64_t tm3test_rng(uint64_t *s) { return splitmix64(s); }

double tm3test_unit(uint64_t *s) { return (double)(tm3test_rng(s) >> 11) / 9007199254740992.0; }

void tm3test_random_mesh(struct mesh *m, uint32_t n, uint64_t seed, double size_min, double size_span)
{
    char err[256];
    CHECK(mesh_alloc(m, 3 * n, n, 0, err, sizeof err) == 0);
    uint64_t s = seed;
    for (uint32_t t = 0; t < n; t++) {
        double c[3] = {tm3test_unit(&s), tm3test_unit(&s), tm3test_unit(&s)};
        double size = size_min + size_span * tm3test_unit(&s);
        for (int v = 0; v < 3; v++) {
            for (int k = 0; k < 3; k++) m->verts[3 * t + v][k] = (float)(c[k] + size * (tm3test_unit(&s) - 0.5));
            m->tris[t][v] = 3 * t + (uint32_t)v;
        }
    }
}

void tm3test_strip_mesh(struct mesh *m, uint32_t n)
{
    char err[256];
    CHECK(mesh_alloc(m, 3 * n, n, 0, err, sizeof err) == MESH_OK);
    for (uint32_t i = 0; i < n; i++) {
        float x = (float)i;
        float v[3][3] = {{x, 0, 0}, {x + 0.5f, 0, 0}, {x, 0.5f, 0.25f}};
        for (int j = 0; j < 3; j++) {
            memcpy(m->verts[3 * i + j], v[j], sizeof v[j]);
            m->tris[i][j] = 3 * i + (uint32_t)j;
        }
    }
}

uint64_t tm3test_ring_word(uint64_t seed, unsigned chip, unsigned i)
{
    uint64_t z = seed * 0x9e3779b97f4a7c15ull + chip * 0x632be59bd9b4e019ull + i * 0xbf58476d1ce4e5b9ull;
    z ^= z >> 31;
    z *= 0x94d049bb133111ebull;
    return z ^ (z >> 29);
}

struct render_view tm3test_scene_view(const struct scene_camera *c, uint32_t w, uint32_t h)
{
    struct render_view v;
    memcpy(v.eye, c->eye, sizeof v.eye);
    memcpy(v.look_at, c->look_at, sizeof v.look_at);
    memcpy(v.up, c->up, sizeof v.up);
    v.vfov_deg = c->fov_y_deg;
    v.width = w;
    v.height = h;
    return v;
}

struct tm3drv *tm3test_embedded(int timeout_ms)
{
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), timeout_ms, err, sizeof err);
    if (!d) TM3_FAIL("embedded board: %s", err);
    return d;
}

int tm3test_board_start(const char *name, char *sock, size_t socklen)
{
    return tm3test_board_start_args(name, NULL, sock, socklen);
}

int tm3test_board_start_args(const char *name, const char *const *extra, char *sock, size_t socklen)
{
    extern char **environ;
    char exe[512];
    snprintf(exe, sizeof exe, "%s/tm3emu", tm3test_bindir());
    snprintf(sock, socklen, "%s/%s", tm3test_tmpdir(), name);
    const char *argv[16] = {exe, "--socket", sock};
    int n = 3;
    for (; extra && *extra && n < 15; extra++) argv[n++] = *extra;
    argv[n] = NULL;
    pid_t pid;
    CHECK(posix_spawn(&pid, exe, NULL, NULL, (char *const *)argv, environ) == 0);
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    CHECK(strlen(sock) < sizeof a.sun_path);
    memcpy(a.sun_path, sock, strlen(sock) + 1);
    for (int i = 0; i < 500; i++) { /* ready when a connection is accepted */
        int fd = socket(AF_UNIX, SOCK_STREAM, 0);
        int ok = connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
        close(fd);
        if (ok) return pid;
        usleep(10000);
    }
    TM3_FAIL("board did not serve %s", sock);
}

int tm3test_board_stop(int pid)
{
    int st;
    kill(pid, SIGTERM);
    CHECK(waitpid(pid, &st, 0) == pid);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

/* dir/name in one of eight rotating buffers. */
static const char *rotating_path(char (*buf)[512], int *next, const char *dir, const char *name)
{
    char *b = buf[(*next)++ & 7];
    snprintf(b, 512, "%s/%s", dir, name);
    return b;
}

const char *tm3test_bin_path(const char *name)
{
    static char buf[8][512];
    static int next;
    return rotating_path(buf, &next, tm3test_bindir(), name);
}

const char *tm3test_tmp_path(const char *name)
{
    static char buf[8][512];
    static int next;
    return rotating_path(buf, &next, tm3test_tmpdir(), name);
}

const char *tm3test_write_file(const char *path, const void *data, size_t len)
{
    FILE *f = fopen(path, "wb");
    if (!f) TM3_FAIL("cannot create %s: %s", path, strerror(errno));
    CHECK(fwrite(data, 1, len, f) == len);
    CHECK(fclose(f) == 0);
    return path;
}

char *tm3test_read_text(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) TM3_FAIL("%s: %s", path, strerror(errno));
    char *buf = malloc(1 << 20);
    size_t n = buf ? fread(buf, 1, (1 << 20) - 1, f) : 0;
    fclose(f);
    if (!buf) TM3_FAIL("out of memory");
    buf[n] = 0;
    return buf;
}

const char *tm3test_repo_path(const char *rel)
{
    static char buf[8][512];
    static int next;
    char dir[PATH_MAX];
    if (!realpath(tm3test_bindir(), dir)) TM3_FAIL("bin directory %s: %s", tm3test_bindir(), strerror(errno));
    char *b = buf[next++ & 7];
    if ((size_t)snprintf(b, 512, "%s/../%s", dir, rel) >= 512) TM3_FAIL("path of %s too long", rel);
    return b;
}

double tm3test_now_s(void) { return monotonic_s(); }

void tm3test_sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&ts, NULL);
}

int tm3test_shell(const char *cmd, char *out, size_t outlen)
{
    FILE *p = popen(cmd, "r");
    if (!p) TM3_FAIL("popen %s", cmd);
    size_t n = fread(out, 1, outlen - 1, p);
    out[n] = 0;
    int st = pclose(p);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128;
}

int tm3test_spawn_quiet(char *const argv[])
{
    fflush(NULL);
    pid_t pid = fork();
    CHECK(pid >= 0);
    if (pid == 0) {
        int null = open("/dev/null", O_WRONLY);
        if (null >= 0) dup2(null, 1);
        execv(argv[0], argv);
        _exit(127);
    }
    return pid;
}

void tm3test_child_start(struct tm3test_child *c, char *const argv[], int die_with_test)
{
    int po[2], pe[2];
    CHECK(pipe2(po, O_CLOEXEC) == 0 && pipe2(pe, O_CLOEXEC) == 0);
    memset(c, 0, sizeof *c);
    fflush(NULL);
    c->pid = fork();
    CHECK(c->pid >= 0);
    if (c->pid == 0) {
        if (die_with_test) prctl(PR_SET_PDEATHSIG, SIGKILL);
        dup2(po[1], 1);
        dup2(pe[1], 2);
        execv(argv[0], argv);
        fprintf(stderr, "exec %s: %s\n", argv[0], strerror(errno));
        _exit(127);
    }
    close(po[1]);
    close(pe[1]);
    c->out = po[0];
    c->err = pe[0];
}

void tm3test_child_pump(struct tm3test_child *c, int ms)
{
    struct pollfd p[2] = {{.fd = c->out, .events = POLLIN}, {.fd = c->err, .events = POLLIN}};
    if (c->out < 0 && c->err < 0) {
        if (ms > 0) tm3test_sleep_ms(ms < 5 ? ms : 5);
        return;
    }
    if (poll(p, 2, ms) <= 0) return;
    for (int i = 0; i < 2; i++) {
        int *fd = i ? &c->err : &c->out;
        char *b = i ? c->ebuf : c->obuf;
        size_t *len = i ? &c->elen : &c->olen;
        if (*fd < 0 || !(p[i].revents & (POLLIN | POLLHUP | POLLERR))) continue;
        ssize_t n = read(*fd, b + *len, sizeof c->obuf - 1 - *len);
        if (n > 0) {
            *len += (size_t)n;
            b[*len] = 0;
        } else {
            close(*fd);
            *fd = -1;
        }
    }
}

int tm3test_child_wait(struct tm3test_child *c, double timeout_s)
{
    double deadline = tm3test_now_s() + timeout_s;
    while (!c->exited || c->out >= 0 || c->err >= 0) {
        if (!c->exited && waitpid(c->pid, &c->status, WNOHANG) == c->pid) c->exited = 1;
        if (tm3test_now_s() > deadline) return 0;
        tm3test_child_pump(c, 5);
    }
    return 1;
}

int tm3test_child_code(const struct tm3test_child *c)
{
    return WIFEXITED(c->status) ? WEXITSTATUS(c->status) : 128 + WTERMSIG(c->status);
}

int tm3test_proc_stat(pid_t pid, char *state, pid_t *ppid, char comm[64])
{
    char path[64];
    snprintf(path, sizeof path, "/proc/%d/stat", (int)pid);
    FILE *f = fopen(path, "r");
    if (!f) return -1;
    int pp = 0;
    char st = 0, cm[64] = "";
    int n = fscanf(f, "%*d (%63[^)]) %c %d", cm, &st, &pp);
    fclose(f);
    if (n != 3) return -1;
    if (state) *state = st;
    if (ppid) *ppid = pp;
    if (comm) memcpy(comm, cm, sizeof cm);
    return 0;
}

int tm3test_descendants(pid_t root, pid_t *out, int max)
{
    int n = 0, done = 0;
    pid_t parent = root;
    for (;;) {
        DIR *dir = opendir("/proc");
        CHECK(dir != NULL);
        struct dirent *de;
        while ((de = readdir(dir))) {
            int pid = atoi(de->d_name);
            pid_t pp;
            char st;
            if (pid <= 0 || tm3test_proc_stat(pid, &st, &pp, NULL) != 0) continue;
            if (pp == parent && st != 'Z' && n < max) out[n++] = pid;
        }
        closedir(dir);
        if (done >= n) return n;
        parent = out[done++];
    }
}
