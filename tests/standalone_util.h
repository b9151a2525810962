/*
 * standalone_util.h - what the benchmarks and the soak share; they are programs of
 * their own and do not link tests/test_util.c (the fault tests use it too): a
 * splitmix64 stream, the clocks they time with, the qsort order of doubles, and
 * a process's count of open descriptors.
 */
#ifndef TM3_STANDALONE_UTIL_H
#define TM3_STANDALONE_UTIL_H

#include <dirent.h>
#include <stdint.h>
#include <stdio.h>
#include <sys/types.h>
#include <time.h>

/* The next number of the splitmix64 stream *s (advances *s). */
static inline uint64_t splitmix64(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

/* Seconds on clock id (CLOCK_MONOTONIC, CLOCK_THREAD_CPUTIME_ID, ...). */
static inline double clock_s(clockid_t id)
{
    struct timespec ts;
    clock_gettime(id, &ts);
    return (double)ts.tv_sec + ts.tv_nsec / 1e9;
}

/* Monotonic wall-clock seconds. */
static inline double monotonic_s(void) { return clock_s(CLOCK_MONOTONIC); }

/* qsort's comparison for doubles in ascending order. */
static inline int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Open descriptors of pid, -1 if unreadable. */
static inline int proc_fds(pid_t pid)
{
    char path[64];
    snprintf(path, sizeof path, "/proc/%d/fd", (int)pid);
    DIR *d = opendir(path);
    if (!d) return -1;
    int n = 0;
    struct dirent *de;
    while ((de = readdir(d))) n += de->d_name[0] != '.';
    closedir(d);
    return n;
}

#endif
