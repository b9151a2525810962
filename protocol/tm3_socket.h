/*
 * tm3_socket.h - the socket binding's one send primitive (docs/protocol.md §1, §4):
 * a frame's bytes on a UNIX stream socket, with a memory window's or trace sink's
 * fd riding on the frame's first byte in SCM_RIGHTS.  The driver's socket transport
 * and the USB bridge, which forwards frames to a standing board, both send with it.
 */
#ifndef TM3_SOCKET_H
#define TM3_SOCKET_H

#include <stdint.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>

/* Send from buf[done .. len) once (MSG_NOSIGNAL); with pass_fd >= 0 and done == 0
 * the fd goes with the first byte.  What send / sendmsg return (errno set). */
static inline ssize_t tm3_socket_send(int sock, const uint8_t *buf, size_t len, size_t done, int pass_fd)
{
    if (pass_fd < 0 || done != 0) return send(sock, buf + done, len - done, MSG_NOSIGNAL);
    union {
        char b[CMSG_SPACE(sizeof(int))];
        struct cmsghdr align;
    } ctl;
    struct iovec iov = {.iov_base = (void *)buf, .iov_len = len};
    struct msghdr mh = {.msg_iov = &iov, .msg_iovlen = 1, .msg_control = ctl.b, .msg_controllen = sizeof ctl.b};
    memset(ctl.b, 0, sizeof ctl.b);
    struct cmsghdr *c = CMSG_FIRSTHDR(&mh);
    c->cmsg_level = SOL_SOCKET;
    c->cmsg_type = SCM_RIGHTS;
    c->cmsg_len = CMSG_LEN(sizeof(int));
    memcpy(CMSG_DATA(c), &pass_fd, sizeof(int));
    return sendmsg(sock, &mh, MSG_NOSIGNAL);
}

#endif /* TM3_SOCKET_H */
