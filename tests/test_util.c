/*
 * test_util.c - helpers several test files share (declared in tm3test.h): a
 * splitmix64 stream, meshes of random independent triangles, and an embedded
 * board that fails the test when it cannot start.
 */
#include "tm3test.h"

#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <spawn.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>

#include "mesh.h"
#include "tm3drv.h"

uint64_t tm3test_rng(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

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

struct tm3drv *tm3test_embedded(int timeout_ms)
{
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), timeout_ms, err, sizeof err);
    if (!d) TM3_FAIL("embedded board: %s", err);
    return d;
}

int tm3test_board_start(const char *name, char *sock, size_t socklen)
{
    extern char **environ;
    char exe[512];
    snprintf(exe, sizeof exe, "%s/tm3emu", tm3test_bindir());
    snprintf(sock, socklen, "%s/%s", tm3test_tmpdir(), name);
    char *const argv[] = {exe, "--socket", sock, NULL};
    pid_t pid;
    CHECK(posix_spawn(&pid, exe, NULL, NULL, argv, environ) == 0);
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

double tm3test_now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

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
