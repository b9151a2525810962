/*
 * sram.c - create, attach and release the per-chip SRAM memfd (see sram.h).
 */
#include "sram.h"

#include <errno.h>
#include <sys/mman.h>
#include <unistd.h>

int sram_create(struct sram *s, size_t bytes, const char *name)
{
    s->fd = memfd_create(name, MFD_CLOEXEC);
    if (s->fd < 0) return -errno;
    if (ftruncate(s->fd, (off_t)bytes) != 0) {
        int e = errno;
        close(s->fd);
        s->fd = -1;
        return -e;
    }
    return sram_attach(s, s->fd, bytes);
}

int sram_attach(struct sram *s, int fd, size_t bytes)
{
    s->fd = fd;
    s->bytes = bytes;
    void *p = mmap(NULL, bytes, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED) {
        s->base = NULL;
        return -errno;
    }
    s->base = p;
    return 0;
}

void sram_destroy(struct sram *s)
{
    if (s->base) munmap(s->base, s->bytes);
    if (s->fd >= 0) close(s->fd);
    s->base = NULL;
    s->fd = -1;
}
