/*
 * board.c - the TM3a board's host side: the commands of the host link, the host
 * session (accept, serve, timeouts, lingering close), set-up, the event loop and
 * shut-down (docs/protocol.md is the contract; docs/architecture.md the design).
 * The other concerns live beside it: board_runs.c (interrupts, chip processes,
 * runs), board_dma.c (DMA engine, windows), board_regs.c (register file); they share
 * board_impl.h.  Every check returns a status and gates its action: a refused
 * request changes nothing but the sticky error registers.
 */
#include "board_impl.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <poll.h>
#include <setjmp.h>
#include <stdarg.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <sys/signalfd.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "chip.h"
#include "roles.h"
#include "tm3_placement.h"
#include "trace_emu.h"

/* ---- logging ------------------------------------------------------------------ */

void board_log(const struct board *b, const char *fmt, ...)
{
    if (!b->opt.verbose) return;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "tm3emu: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

/* ---- commands --------------------------------------------------------------------- */

/* TRACE (docs/protocol.md §9): field checks, then the sink, then the board's state. */
static uint32_t trace_command(struct board *b, const struct tm3_trace_req *q, struct hostlink *h, uint8_t *out,
                              size_t *outlen)
{
    uint32_t rc = trace_req_check(q);
    if (rc != TM3_OK) return rc;
    struct tm3_trace_status st;
    if (q->op == TM3_TRACE_OP_START) {
        if (h->nfds != 1 || trace_sink_check(h->fds[0]) != TM3_OK) return TM3_E_TRACE;
        if (b->running) return TM3_E_RUN_BUSY;
        if (b->trace) return TM3_E_TRACE;
        rc = trace_board_start(&b->trace, b->fabric, q, h->fds[0], board_cycle_now(b), TM3_CLOCK_HZ);
        if (rc != TM3_OK) return rc;
        board_log(b, "trace started at cycle %llu", (unsigned long long)b->cycle);
        trace_board_status(b->trace, b->fabric, board_cycle_now(b), &st);
    } else if (q->op == TM3_TRACE_OP_STOP) {
        if (b->running) return TM3_E_RUN_BUSY;
        if (b->trace) {
            rc = trace_board_stop(b->trace, b->fabric, board_cycle_now(b), &st);
            b->trace = NULL;
            board_log(b, "trace stopped: %llu records", (unsigned long long)st.records);
            if (rc != TM3_OK) return rc;
        } else {
            trace_board_status(NULL, b->fabric, board_cycle_now(b), &st);
        }
    } else {
        trace_board_status(b->trace, b->fabric, board_cycle_now(b), &st);
    }
    tm3_trace_status_encode(out, &st);
    *outlen = sizeof st;
    return TM3_OK;
}

/* End the session's trace, if one is on (the host left, or the board stops). */
static void trace_end(struct board *b)
{
    if (!b->trace) return;
    if (trace_board_stop(b->trace, b->fabric, board_cycle_now(b), NULL) != TM3_OK)
        fprintf(stderr, "tm3emu: the trace sink could not be written\n");
    b->trace = NULL;
}

/* Carry out a request that passed the frame checks; returns the reply status
 * (payload in *out, *outlen). */
uint32_t board_request(struct board *b, const struct hostlink_req *q, uint8_t *out, size_t *outlen)
{
    struct hostlink *h = &b->host;
    switch (q->command) {
    case TM3_CMD_VERSION: {
        struct tm3_version v = q->u.version,
                           mine = {TM3_PROTO_MAJOR, TM3_PROTO_MINOR, TM3_MSG_MAX_BYTES,
                                  TM3_FEAT_TRACE | TM3_FEAT_CHIP_ERROR | TM3_FEAT_LINK_LATENCY |
                                      TM3_FEAT_RUN_STATS | TM3_FEAT_QUANTUM | TM3_FEAT_UNTIMED |
                                      TM3_FEAT_RUN_PROGRESS, 0};
        if (v.reserved) return TM3_E_INVAL;
        tm3_version_encode(out, &mine);
        *outlen = sizeof mine;
        if (v.major != TM3_PROTO_MAJOR) return TM3_E_VERSION;
        h->negotiated = 1;
        return TM3_OK;
    }
    case TM3_CMD_REG_READ:
        return board_reg_read_command(b, &q->u.reg_read, out, outlen);
    case TM3_CMD_REG_WRITE:
        return board_reg_write_command(b, &q->u.reg_write);
    case TM3_CMD_WINDOW_MAP: {
        return board_window_map(b, &q->u.window_map, h);
    }
    case TM3_CMD_WINDOW_UNMAP: {
        struct tm3_window_unmap u = q->u.window_unmap;
        if (u.reserved) return TM3_E_INVAL;
        if (u.index >= TM3_NUM_WINDOWS || !b->win[u.index].mapped) return TM3_E_WINDOW;
        if (board_dma_busy(b) && b->dma_window == u.index) return TM3_E_DMA_BUSY;
        board_window_unmap(b, u.index);
        return TM3_OK;
    }
    case TM3_CMD_CHIP_INFO: {
        struct tm3_chip_info_req r = q->u.chip_info;
        if (r.chip >= TM3_NUM_CHIPS) return TM3_E_CHIP;
        if (r.reserved) return TM3_E_INVAL;
        struct board_chip *c = &b->chip[r.chip];
        struct tm3_chip_info ci = {r.chip, c->loaded_role, c->state, c->error, (uint32_t)c->pid,
                                   TM3_SRAM_BYTES, c->exit_status, 0};
        tm3_chip_info_encode(out, &ci);
        *outlen = sizeof ci;
        return TM3_OK;
    }
    case TM3_CMD_CHIP_ERROR: {
        struct tm3_chip_info_req r = q->u.chip_info;
        if (r.chip >= TM3_NUM_CHIPS) return TM3_E_CHIP;
        if (r.reserved) return TM3_E_INVAL;
        const struct board_chip *c = &b->chip[r.chip];
        struct tm3_chip_error ce = {.chip = r.chip, .error = c->error};
        memcpy(ce.text, c->error_text, sizeof ce.text);
        ce.length = (uint32_t)strnlen(ce.text, sizeof ce.text - 1);
        memset(ce.text + ce.length, 0, sizeof ce.text - ce.length);
        tm3_chip_error_encode(out, &ce);
        *outlen = sizeof ce;
        return TM3_OK;
    }
    case TM3_CMD_TRACE:
        return trace_command(b, &q->u.trace, h, out, outlen);
    }
    return TM3_E_NO_CMD;
}

uint32_t board_command(struct board *b, uint8_t out[TM3_MSG_MAX_BYTES], size_t *outlen)
{
    const struct tm3_msg_hdr *hdr = &b->host.hdr;
    struct hostlink_req q;
    *outlen = 0;
    uint32_t st = hostlink_decode(hdr, b->host.buf + TM3_MSG_HDR_BYTES, hdr->size - TM3_MSG_HDR_BYTES,
                                  b->host.negotiated, &q);
    if (st == TM3_OK) st = board_request(b, &q, out, outlen);
    if (st != TM3_OK) {
        board_err_record(b, TM3_ERR_HOST, st);
        if (hdr->command != TM3_CMD_VERSION) *outlen = 0; /* only VERSION answers a refusal with data */
    }
    return st;
}

static int64_t board_now_ms(void) { return hostlink_now_ms(); }

/* The host left: end its session state (docs/protocol.md §1 "Disconnect"). */
void board_host_gone(struct board *b)
{
    board_log(b, "host disconnected");
    hostlink_end(&b->ending, &b->host, board_now_ms()); /* its last frames, then a clean end (hostlink.h) */
    b->host_frame_ms = 0;
    if (board_dma_busy(b)) board_dma_fail(b, TM3_E_INTERNAL); /* cut short: ERROR, sticky DMA, DMA_ERROR if asked */
    board_run_abort_and_settle(b);
    trace_end(b);
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) board_window_unmap(b, i);
    b->irq_enable = 0;
    if (b->listen_fd < 0) { /* fd mode: one host only; stop once its connection is closed */
        b->quit_when_lingered = 1;
        if (!hostlink_closer_count(&b->ending)) b->quit = 1;
    }
}

/* Tell the host E_TIMEOUT (after the frame it is reading, if any; replies not yet
 * begun are dropped) and end its session (§1 "Timeouts"). */
static void host_drop(struct board *b, uint16_t id, uint16_t command, const char *why, int ms)
{
    board_log(b, "host dropped: %s (%d ms)", why, ms);
    hostlink_discard_unsent(&b->host);
    board_host_send(b, id, command, TM3_MSGF_REPLY, TM3_E_TIMEOUT, NULL, 0);
    board_host_gone(b);
}

/* Drop a host that sat idle, left a frame unfinished or left the board's replies
 * unread for longer than the board's timeouts, or filled its reply queue (§1
 * "Timeouts", "A host that does not read"), telling it why first.  Returns the ms
 * until the next deadline (-1: none). */
static int host_timeouts(struct board *b, int64_t now)
{
    struct hostlink *h = &b->host;
    if (h->fd < 0) return -1;
    int whole_hdr = h->have >= TM3_MSG_HDR_BYTES;
    uint16_t id = whole_hdr ? h->hdr.id : 0, cmd = whole_hdr ? h->hdr.command : 0;
    if (h->out.overflow) {
        host_drop(b, 0, 0, "its unread replies filled the queue", (int)HOSTLINK_OUT_MAX);
        return -1;
    }
    /* A frame each way is bounded by the frame timeout, or the idle timeout without one. */
    int frame_ms = b->opt.frame_timeout_ms > 0 ? b->opt.frame_timeout_ms : b->opt.idle_timeout_ms;
    int64_t next = -1;
    if (frame_ms > 0 && hostlink_pending(h)) {
        int64_t left = h->out.since_ms + frame_ms - now;
        if (left <= 0) {
            host_drop(b, 0, 0, "replies left unread", frame_ms);
            return -1;
        }
        next = left;
    }
    if (frame_ms > 0 && h->have > 0 && b->host_frame_ms) {
        int64_t left = b->host_frame_ms + frame_ms - now;
        if (left <= 0) {
            host_drop(b, id, cmd, "frame incomplete", frame_ms);
            return -1;
        }
        if (next < 0 || left < next) next = left;
    }
    /* Idle: no whole frame for that long (a frame begun does not count), no run or DMA. */
    if (b->opt.idle_timeout_ms > 0 && !b->running && !board_dma_busy(b)) {
        int64_t left = b->host_quiet_ms + b->opt.idle_timeout_ms - now;
        if (left <= 0) {
            host_drop(b, id, cmd, "idle", b->opt.idle_timeout_ms);
            return -1;
        }
        if (next < 0 || left < next) next = left;
    }
    return next < 0 ? -1 : next > INT_MAX ? INT_MAX : (int)next;
}

/* Read and answer every whole frame available now. */
static void host_serve(struct board *b)
{
    for (;;) {
        int r = hostlink_read(&b->host);
        if (r == HOSTLINK_AGAIN) {
            if (b->host.have && !b->host_frame_ms) b->host_frame_ms = board_now_ms();
            return;
        }
        if (r != HOSTLINK_FRAME) {
            board_host_gone(b);
            return;
        }
        uint8_t out[TM3_MSG_MAX_BYTES];
        size_t outlen = 0;
        if (b->trace)
            trace_board_host(b->trace, board_cycle_now(b), TM3_TRACE_LINK_H2B, &b->host.hdr, b->host.buf + TM3_MSG_HDR_BYTES,
                             b->host.hdr.size - TM3_MSG_HDR_BYTES);
        b->host_frame_ms = 0;
        b->host_quiet_ms = board_now_ms();
        uint32_t st = board_command(b, out, &outlen);
        int sent = board_host_send(b, b->host.hdr.id, b->host.hdr.command, TM3_MSGF_REPLY, st, out, outlen);
        hostlink_next(&b->host);
        if (sent != 0) {
            if (!b->host.out.overflow) board_host_gone(b); /* broken; a full queue: host_timeouts drops it */
            return;
        }
    }
}

static void host_accept(struct board *b)
{
    int fd = accept4(b->listen_fd, NULL, NULL, SOCK_CLOEXEC);
    if (fd < 0) return;
    if (b->host.fd >= 0) {
        /* One host at a time: tell the newcomer, then end its connection cleanly, so a
         * newcomer that writes VERSION first still reads this frame. */
        hostlink_end_busy(&b->ending, fd, board_now_ms());
        return;
    }
    hostlink_init(&b->host, fd);
    b->host_quiet_ms = board_now_ms();
    b->host_frame_ms = 0;
    board_log(b, "host connected");
}

/* ---- set-up, loop, shut-down -------------------------------------------------- */

/* Remove a socket file nobody serves; refuse to touch anything else. */
static int clear_stale_socket(const char *path, char *err, size_t errlen)
{
    struct stat st;
    if (lstat(path, &st) != 0) return errno == ENOENT ? 0 : (snprintf(err, errlen, "%s: %s", path, strerror(errno)), -1);
    if (!S_ISSOCK(st.st_mode)) {
        snprintf(err, errlen, "%s exists and is not a socket; not removing it", path);
        return -1;
    }
    int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    snprintf(a.sun_path, sizeof a.sun_path, "%s", path);
    int live = fd >= 0 && connect(fd, (struct sockaddr *)&a, sizeof a) == 0;
    if (fd >= 0) close(fd);
    if (live) {
        snprintf(err, errlen, "%s: another board is already serving this socket", path);
        return -1;
    }
    unlink(path);
    return 0;
}

static int listen_on(struct board *b, char *err, size_t errlen)
{
    const char *path = b->opt.socket_path;
    struct sockaddr_un a = {.sun_family = AF_UNIX};
    if (strlen(path) >= sizeof a.sun_path) {
        snprintf(err, errlen, "socket path too long (%zu bytes, at most %zu): %s", strlen(path), sizeof a.sun_path - 1, path);
        return -1;
    }
    if (clear_stale_socket(path, err, errlen) != 0) return -1;
    memcpy(a.sun_path, path, strlen(path) + 1);
    b->listen_fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    if (b->listen_fd < 0) {
        snprintf(err, errlen, "socket: %s", strerror(errno));
        return -1;
    }
    mode_t old = umask(0177); /* the socket is the board: mode 0600 */
    int rc = bind(b->listen_fd, (struct sockaddr *)&a, sizeof a);
    umask(old);
    if (rc != 0 || listen(b->listen_fd, 64) != 0) {
        snprintf(err, errlen, "cannot listen on %s: %s", path, strerror(errno));
        close(b->listen_fd);
        b->listen_fd = -1;
        return -1;
    }
    return 0;
}

int board_init(struct board *b, const struct board_options *opt, char *err, size_t errlen)
{
    const char *gap = board_reg_impl_gap();
    if (gap) {
        snprintf(err, errlen, "register %s has no implementation in the board (emulator/board/board.c reg_impl)", gap);
        return -1;
    }
    memset(b, 0, sizeof *b);
    b->opt = *opt;
    b->listen_fd = -1;
    b->signal_fd = -1;
    b->fabric_fd = -1;
    b->host.fd = -1;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        b->chip[i].ctl = -1;
        b->chip[i].sram.fd = -1;
    }
    ssize_t n = readlink("/proc/self/exe", b->self_exe, sizeof b->self_exe - 1);
    if (n <= 0) {
        snprintf(err, errlen, "cannot find own executable: %s", strerror(errno));
        return -1;
    }
    b->self_exe[n] = 0;
    /* Signals arrive through signalfd so the loop sees them in order. */
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    sigaddset(&set, SIGCHLD);
    sigprocmask(SIG_BLOCK, &set, NULL);
    b->signal_fd = signalfd(-1, &set, SFD_CLOEXEC | SFD_NONBLOCK);
    signal(SIGPIPE, SIG_IGN);
    struct sigaction sa = {0};
    sa.sa_handler = board_dma_sigbus;
    sigaction(SIGBUS, &sa, NULL);
    int fd = fabric_create(opt->link_latency, opt->link_width, &b->fabric);
    if (fd < 0) {
        snprintf(err, errlen, "cannot create the link fabric: %s", strerror(-fd));
        goto fail;
    }
    b->fabric_fd = fd;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        char name[32];
        snprintf(name, sizeof name, "tm3-sram%u", i);
        int rc = sram_create(&b->chip[i].sram, TM3_SRAM_BYTES, name);
        if (rc < 0) {
            snprintf(err, errlen, "cannot create SRAM of chip %u: %s", i, strerror(-rc));
            goto fail;
        }
    }
    /* Placement: each chip's process; every process is told how many there are
     * (its waiting policy) and which wake word is its own. */
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        b->chip[i].proc = opt->placement_set && opt->placement[i] < TM3_NUM_CHIPS ? opt->placement[i] : i;
        b->fabric->sync.chip[i].proc = b->chip[i].proc;
    }
    uint32_t distinct = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) distinct |= 1u << b->chip[i].proc;
    b->fabric->sync.nprocs = (uint32_t)__builtin_popcount(distinct);
    if (opt->sync_wait != SYNC_WAIT_AUTO) b->fabric->sync.wait_policy = opt->sync_wait;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (b->chip[i].pid > 0) continue; /* started with a chip placed before it */
        int rc = board_chip_spawn(b, i);
        if (rc < 0) {
            snprintf(err, errlen, "cannot start chip %u: %s", i, strerror(-rc));
            goto fail;
        }
    }
    if (opt->socket_path) {
        if (listen_on(b, err, errlen) != 0) goto fail;
    } else {
        fcntl(opt->fd, F_SETFD, FD_CLOEXEC);
        hostlink_init(&b->host, opt->fd);
        b->host_quiet_ms = board_now_ms();
    }
    return 0;
fail:
    board_shutdown(b);
    return -1;
}

static void handle_signals(struct board *b)
{
    struct signalfd_siginfo si;
    while (read(b->signal_fd, &si, sizeof si) == (ssize_t)sizeof si) {
        if (si.ssi_signo == SIGINT || si.ssi_signo == SIGTERM) {
            board_log(b, "signal %u: shutting down", si.ssi_signo);
            b->quit = 1;
        }
        /* SIGCHLD: the chip's control socket closing tells us which chip; see board_chip_died. */
    }
}

int board_serve(struct board *b)
{
    while (!b->quit) {
        int64_t now = board_now_ms();
        int host_left = host_timeouts(b, now);
        struct pollfd p[4 + TM3_NUM_CHIPS];
        int n = 0, host_i = -1, listen_i = -1, end_i = -1, chip_i[TM3_NUM_CHIPS];
        p[n++] = (struct pollfd){b->signal_fd, POLLIN, 0};
        if (b->listen_fd >= 0 && hostlink_closer_has_room(&b->ending)) { /* else newcomers wait in the backlog */
            listen_i = n;
            p[n++] = (struct pollfd){b->listen_fd, POLLIN, 0};
        }
        if (b->host.fd >= 0) {
            host_i = n;
            p[n++] = (struct pollfd){b->host.fd, (short)(POLLIN | (hostlink_pending(&b->host) ? POLLOUT : 0)), 0};
        }
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            chip_i[i] = -1;
            if (b->chip[i].ctl >= 0) {
                chip_i[i] = n;
                p[n++] = (struct pollfd){b->chip[i].ctl, POLLIN, 0};
            }
        }
        int timeout = board_dma_busy(b) ? 0 : (b->trace && b->running) ? TRACE_DRAIN_MS : -1;
        if (host_left >= 0 && (timeout < 0 || host_left < timeout)) timeout = host_left;
        int end_left = hostlink_closer_next(&b->ending, now);
        if (hostlink_closer_fd(&b->ending) >= 0) {
            end_i = n;
            p[n++] = (struct pollfd){hostlink_closer_fd(&b->ending), POLLIN, 0};
        }
        if (end_left >= 0 && (timeout < 0 || end_left < timeout)) timeout = end_left;
        if (poll(p, (nfds_t)n, timeout) < 0 && errno != EINTR) {
            fprintf(stderr, "tm3emu: poll: %s\n", strerror(errno));
            return 1;
        }
        int64_t now_before = now;
        now = board_now_ms();
        if (b->running || board_dma_busy(b)) b->host_quiet_ms = now; /* busy for the host: not idle */
        if (p[0].revents) handle_signals(b);
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            /* (a chip whose co-located chip's death closed its socket has nothing to say) */
            if (chip_i[i] < 0 || !p[chip_i[i]].revents || b->chip[i].ctl < 0) continue;
            board_chip_take_message(b, i);
        }
        if (host_i >= 0 && b->host.fd >= 0 && (p[host_i].revents & POLLOUT) && hostlink_flush(&b->host) != 0)
            board_host_gone(b);
        if (host_i >= 0 && b->host.fd >= 0 && (p[host_i].revents & ~POLLOUT)) host_serve(b);
        if ((end_i >= 0 && p[end_i].revents) || (end_left >= 0 && now >= now_before + end_left))
            hostlink_closer_serve(&b->ending, now);
        if (b->quit_when_lingered && !hostlink_closer_count(&b->ending)) b->quit = 1;
        if (listen_i >= 0 && p[listen_i].revents) host_accept(b);
        board_dma_step(b);
        trace_board_drain(b->trace, b->fabric);
    }
    return 0;
}

void board_shutdown(struct board *b)
{
    if (b->running && b->fabric) fabric_abort(b->fabric);
    if (b->fabric) trace_end(b);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct board_chip *c = &b->chip[i];
        if (c->ctl >= 0) {
            struct ctl_msg m = {.type = CTL_QUIT};
            send(c->ctl, &m, sizeof m, MSG_NOSIGNAL | MSG_DONTWAIT);
        }
    }
    /* Reap every chip process (co-located chips share one): a bounded wait, then SIGKILL. */
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct board_chip *c = &b->chip[i];
        if (c->pid <= 0) continue;
        for (unsigned k = i + 1; k < TM3_NUM_CHIPS; k++)
            if (b->chip[k].pid == c->pid) b->chip[k].pid = 0;
        int done = 0;
        for (int t = 0; t < 100 && !done; t++) {
            if (waitpid(c->pid, NULL, WNOHANG) == c->pid) done = 1;
            else usleep(10000);
        }
        if (!done) {
            kill(c->pid, SIGKILL);
            waitpid(c->pid, NULL, 0);
        }
        c->pid = 0;
    }
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (b->chip[i].ctl >= 0) close(b->chip[i].ctl);
        b->chip[i].ctl = -1;
        if (b->chip[i].sram.fd >= 0 || b->chip[i].sram.base) sram_destroy(&b->chip[i].sram);
    }
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) board_window_unmap(b, i);
    if (b->host.fd >= 0) hostlink_flush(&b->host); /* a last try: replies already queued */
    hostlink_close(&b->host);
    hostlink_closer_close_all(&b->ending);
    if (b->listen_fd >= 0) {
        close(b->listen_fd);
        unlink(b->opt.socket_path);
        b->listen_fd = -1;
    }
    if (b->fabric) fabric_detach(b->fabric);
    b->fabric = NULL;
    if (b->fabric_fd >= 0) close(b->fabric_fd);
    b->fabric_fd = -1;
    if (b->signal_fd >= 0) close(b->signal_fd);
    b->signal_fd = -1;
}
