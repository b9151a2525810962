/*
 * runner.c - runs the tests of tests/test_list.h, each in its own child process and
 * process group under a timeout, with a scratch directory of its own.  The runner
 * is a child subreaper, so any process a test leaves behind (a board, a chip) is
 * re-parented here: a test that leaves a live process after it ends fails.  What a
 * test and its processes write to stderr is kept in a file and printed only when the
 * test fails (-v: straight through), and a sanitizer report in it fails the test.
 * Usage: tm3-tests [--bin DIR] [-v] [NAME...]   (NAME: run only tests containing it)
 */
#include "tm3test.h"

#include <errno.h>
#include <ftw.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

struct test_entry {
    const char *name;
    void (*fn)(void);
    int timeout_s;
};

static const struct test_entry tests[] = {
#define TEST_ENTRY(name, timeout_s) {#name, test_##name, timeout_s},
#include "test_list.h"
#undef TEST_ENTRY
};

static const char *bindir_value = "build";
static char tmpdir_value[256];

const char *tm3test_bindir(void) { return bindir_value; }
const char *tm3test_tmpdir(void) { return tmpdir_value; }

/* What a test wrote to stderr (the file behind fd), NUL-terminated; if it is
 * longer than the buffer, its last part, after a note. */
static size_t captured_stderr(int fd, char *buf, size_t len)
{
    buf[0] = 0;
    off_t end = lseek(fd, 0, SEEK_END);
    if (end <= 0) return 0;
    const char cut[] = "[... stderr cut, its end follows ...]\n";
    size_t keep = (size_t)end < len - 1 ? (size_t)end : len - 1 - (sizeof cut - 1);
    size_t at = 0;
    if ((size_t)end > keep) {
        memcpy(buf, cut, sizeof cut - 1);
        at = sizeof cut - 1;
    }
    ssize_t n = pread(fd, buf + at, keep, end - (off_t)keep);
    if (n < 0) n = 0;
    buf[at + (size_t)n] = 0;
    return at + (size_t)n;
}

static int rm_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw)
{
    (void)st; (void)flag; (void)ftw;
    return remove(path);
}

/* Reap re-parented descendants; returns how many were still alive after grace_s. */
static int reap_leftovers(double grace_s, char *names, size_t names_len)
{
    double deadline = tm3test_now_s() + grace_s;
    for (;;) {
        int status;
        pid_t p = waitpid(-1, &status, WNOHANG);
        if (p > 0) continue;
        if (p < 0 && errno == ECHILD) return 0;
        if (tm3test_now_s() > deadline) break;
        usleep(10000);
    }
    /* Something is still alive: name it, kill it, reap it. */
    int alive = 0;
    names[0] = 0;
    /* Kill every remaining child of ours (they are all leftovers). */
    char path[64];
    for (int pid = 2; pid < 4194304 && alive < 64; pid++) {
        snprintf(path, sizeof path, "/proc/%d/stat", pid);
        FILE *f = fopen(path, "r");
        if (!f) continue;
        int ppid = 0; char comm[64] = "";
        if (fscanf(f, "%*d (%63[^)]) %*c %d", comm, &ppid) == 2 && ppid == getpid()) {
            alive++;
            size_t used = strlen(names);
            snprintf(names + used, names_len - used, " %d(%s)", pid, comm);
            kill(pid, SIGKILL);
        }
        fclose(f);
    }
    while (waitpid(-1, NULL, 0) > 0) {}
    return alive;
}

int main(int argc, char **argv)
{
    int verbose = 0;
    int nfilters = 0, nskips = 0;
    const char *filters[64], *skips[64];
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--bin") && i + 1 < argc) bindir_value = argv[++i];
        else if (!strcmp(argv[i], "--skip") && i + 1 < argc && nskips < 64) skips[nskips++] = argv[++i];
        else if (!strcmp(argv[i], "-v")) verbose = 1;
        else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            printf("usage: %s [--bin DIR] [-v] [--skip NAME]... [NAME...]\n"
                   "Runs the tests whose names contain a NAME (all without one), except those whose\n"
                   "names contain a --skip NAME; the skipped ones are counted and listed.\n", argv[0]);
            return 0;
        } else if (argv[i][0] == '-') {
            fprintf(stderr, "%s: unknown option '%s' (see --help)\n", argv[0], argv[i]);
            return 2;
        } else if (nfilters < 64) filters[nfilters++] = argv[i];
    }
    if (prctl(PR_SET_CHILD_SUBREAPER, 1) != 0) perror("prctl(PR_SET_CHILD_SUBREAPER)");
    signal(SIGPIPE, SIG_IGN);

    int passed = 0, failed = 0, skipped = 0;
    size_t n = sizeof tests / sizeof tests[0];
    for (size_t t = 0; t < n; t++) {
        if (nfilters) {
            int hit = 0;
            for (int f = 0; f < nfilters; f++) hit |= strstr(tests[t].name, filters[f]) != NULL;
            if (!hit) continue;
        }
        int skip = 0;
        for (int f = 0; f < nskips; f++) skip |= strstr(tests[t].name, skips[f]) != NULL;
        if (skip) {
            printf("skip   %s\n", tests[t].name);
            skipped++;
            continue;
        }
        snprintf(tmpdir_value, sizeof tmpdir_value, "/tmp/tm3test.XXXXXX");
        if (!mkdtemp(tmpdir_value)) { perror("mkdtemp"); return 2; }
        fflush(stdout);
        /* The test's stderr (and its boards' and tools') goes to a file, shown only if
         * the test fails: expected complaints of passing tests are not noise in the log. */
        int errfd = -1;
        if (!verbose) {
            char errpath[] = "/tmp/tm3test-stderr.XXXXXX";
            errfd = mkstemp(errpath);
            if (errfd >= 0) unlink(errpath);
        }
        double t0 = tm3test_now_s();
        pid_t pid = fork();
        if (pid < 0) { perror("fork"); return 2; }
        if (pid == 0) {
            setpgid(0, 0);
            if (!verbose) {
                /* tests' stdout chatter goes away; stderr is kept for a failure */
                freopen("/dev/null", "w", stdout);
                if (errfd >= 0) dup2(errfd, 2);
            }
            tests[t].fn();
            fflush(NULL);
            _exit(0);
        }
        setpgid(pid, pid);
        int status = 0, timed_out = 0;
        for (;;) {
            pid_t w = waitpid(pid, &status, WNOHANG);
            if (w == pid) break;
            if (tm3test_now_s() - t0 > tests[t].timeout_s) {
                timed_out = 1;
                kill(-pid, SIGKILL);
                waitpid(pid, &status, 0);
                break;
            }
            usleep(2000);
        }
        double dt = tm3test_now_s() - t0;
        char leftovers[1024];
        int alive = reap_leftovers(2.0, leftovers, sizeof leftovers);
        nftw(tmpdir_value, rm_entry, 16, FTW_DEPTH | FTW_PHYS);
        int ok = !timed_out && WIFEXITED(status) && WEXITSTATUS(status) == 0 && alive == 0;
        static char err[1 << 16];
        size_t nerr = errfd >= 0 ? captured_stderr(errfd, err, sizeof err) : 0;
        if (errfd >= 0) close(errfd);
        /* a sanitizer report from any process of a test fails it */
        int sanitizer = strstr(err, "Sanitizer") || strstr(err, "runtime error:");
        if (ok && sanitizer) {
            ok = 0;
            alive = 0;
        }
        if (!ok && nerr) fwrite(err, 1, nerr, stdout);
        if (ok) {
            passed++;
            printf("ok     %-40s %7.2fs\n", tests[t].name, dt);
        } else {
            failed++;
            if (timed_out) printf("FAIL   %-40s timed out after %ds\n", tests[t].name, tests[t].timeout_s);
            else if (WIFSIGNALED(status)) printf("FAIL   %-40s killed by signal %d\n", tests[t].name, WTERMSIG(status));
            else if (alive) printf("FAIL   %-40s left %d process(es) running:%s\n", tests[t].name, alive, leftovers);
            else if (sanitizer && WIFEXITED(status) && WEXITSTATUS(status) == 0)
                printf("FAIL   %-40s a sanitizer report (above)\n", tests[t].name);
            else printf("FAIL   %-40s exit %d\n", tests[t].name, WEXITSTATUS(status));
        }
        fflush(stdout);
    }
    if (skipped) printf("%d passed, %d failed, %d skipped (--skip)\n", passed, failed, skipped);
    else printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
