/*
 * board_runs.c - the board's interrupts and sticky errors, its chip processes
 * (spawn, requests, death) and runs (start, each chip's end, abort); see board_impl.h.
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
#include "trace_emu.h"

/* ---- interrupts and sticky errors ---------------------------------------------- */

/* The CYCLE register's value: during a run, sync.window - the cycle below which
 * every chip has offered all its messages - once it has passed the run's start;
 * otherwise the board's own count. */
uint64_t board_cycle_now(const struct board *b)
{
    if (b->running && b->fabric && b->fabric->sync.window != TM3_NEVER && b->fabric->sync.window > b->cycle)
        return b->fabric->sync.window;
    return b->cycle;
}

/* Send a frame to the host and, when a trace is on, record it. */
int board_host_send(struct board *b, uint16_t id, uint16_t command, uint16_t type, uint32_t status,
                     const void *payload, size_t len)
{
    int rc = hostlink_send(&b->host, id, command, type, status, payload, len);
    if (rc == 0 && b->trace) {
        struct tm3_msg_hdr h = {(uint32_t)(TM3_MSG_HDR_BYTES + len), id, command, type, 0, status};
        trace_board_host(b->trace, board_cycle_now(b), TM3_TRACE_LINK_B2H, &h, payload, len);
    }
    return rc;
}

/* Send an IRQ event if IRQ_STATUS & IRQ_ENABLE gained bits since `old_active`. */
void board_irq_notify(struct board *b, uint32_t old_active)
{
    uint32_t active = b->irq_status & b->irq_enable;
    if (!(active & ~old_active) || b->host.fd < 0) return;
    struct tm3_irq_event ev = {b->irq_status, 0, b->cycle};
    uint8_t wire[sizeof ev];
    tm3_irq_event_encode(wire, &ev);
    board_host_send(b, 0, TM3_CMD_IRQ, TM3_MSGF_EVENT, TM3_OK, wire, sizeof wire);
}

void board_irq_raise(struct board *b, uint32_t bits)
{
    uint32_t old = b->irq_status & b->irq_enable;
    b->irq_status |= bits;
    board_irq_notify(b, old);
}

/* Record an error class and, if none is held, its code. */
void board_err_record(struct board *b, uint32_t class_bits, uint32_t code)
{
    if (b->err_status == 0) b->err_code = code;
    b->err_status |= class_bits;
}

/* ---- chip processes ------------------------------------------------------------- */

/* The chips placed in the same process as chip i (a mask, i among them). */
static uint32_t proc_chips(const struct board *b, unsigned i)
{
    uint32_t m = 0;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        if (b->chip[k].proc == b->chip[i].proc) m |= 1u << k;
    return m;
}

/* Fork and exec `tm3emu --chips LIST` for the chips in `chips`: the fabric as fd 3,
 * then per chip in index order its control socket and SRAM (fds 4, 5, 6, 7, ...);
 * ctl[k] gets the board's end of chip k's socket.  The process id, or -errno. */
static pid_t chip_fork(struct board *b, uint32_t chips, int ctl[TM3_NUM_CHIPS])
{
    int sv[TM3_NUM_CHIPS][2];
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        sv[k][0] = sv[k][1] = -1;
        if (!(chips >> k & 1)) continue;
        if (socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0, sv[k]) != 0) {
            int e = errno;
            for (unsigned j = 0; j < k; j++)
                if (sv[j][0] >= 0) close(sv[j][0]), close(sv[j][1]);
            return -e;
        }
    }
    char list[2 * TM3_NUM_CHIPS + 1];
    size_t at = 0;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        if (chips >> k & 1) at += (size_t)snprintf(list + at, sizeof list - at, "%s%u", at ? "," : "", k);
    pid_t parent = getpid();
    pid_t pid = fork();
    if (pid < 0) {
        int e = errno;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
            if (sv[k][0] >= 0) close(sv[k][0]), close(sv[k][1]);
        return -e;
    }
    if (pid == 0) {
        /* Child: die with the board, get a clean signal state, exec the chips. */
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        if (getppid() != parent) _exit(1);
        sigset_t none;
        sigemptyset(&none);
        sigprocmask(SIG_SETMASK, &none, NULL);
        int want[1 + 2 * TM3_NUM_CHIPS], n = 0;
        want[n++] = b->fabric_fd;
        for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
            if (chips >> k & 1) {
                want[n++] = sv[k][1];
                want[n++] = b->chip[k].sram.fd;
            }
        int high[1 + 2 * TM3_NUM_CHIPS];
        for (int j = 0; j < n; j++)
            if ((high[j] = fcntl(want[j], F_DUPFD, 100)) < 0) _exit(1);
        for (int j = 0; j < n; j++)
            if (dup2(high[j], 3 + j) < 0) _exit(1);
        for (int fd = 3 + n; fd < 1024; fd++) close(fd);
        execl(b->self_exe, "tm3emu", "--chips", list, (char *)NULL);
        _exit(127);
    }
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        if (sv[k][1] >= 0) close(sv[k][1]);
        ctl[k] = sv[k][0];
    }
    return pid;
}

/* Start chip i's process, with every chip placed in it (or, with a port, the
 * port's stand-in for chip i alone): blank, no error.  0 or -errno. */
int board_chip_spawn(struct board *b, unsigned i)
{
    uint32_t chips = b->port ? 1u << i : proc_chips(b, i);
    int ctl[TM3_NUM_CHIPS];
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) ctl[k] = -1;
    pid_t pid = b->port ? b->port->spawn(b->port->ctx, i) : chip_fork(b, chips, ctl);
    if (pid < 0) return pid;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        if (!(chips >> k & 1)) continue;
        struct board_chip *c = &b->chip[k];
        if (c->ctl >= 0) close(c->ctl);
        c->pid = pid;
        c->ctl = ctl[k];
        c->state = TM3_CHIP_BLANK;
        c->loaded_role = TM3_ROLE_BLANK;
        c->error = 0;
        c->error_text[0] = 0;
        c->exit_status = 0;
        c->in_run = 0;
        board_log(b, "chip %u started as process %d", k, (int)pid);
    }
    return 0;
}

static void run_chip_finished(struct board *b, unsigned i, const struct ctl_msg *m);

/* Keep what a chip said with its error, as printable ASCII: the text comes from
 * another process and goes to the host (CHIP_ERROR), so it is cleaned here. */
void board_chip_error_text(struct board_chip *c, const char *text, size_t cap)
{
    size_t n = 0;
    for (; n < cap && n + 1 < sizeof c->error_text && text[n]; n++)
        c->error_text[n] = text[n] >= 0x20 && text[n] < 0x7f ? text[n] : '?';
    memset(c->error_text + n, 0, sizeof c->error_text - n);
}

/* Chip i's process is gone (a control socket closed, or the board killed it): reap
 * it once and report every chip placed in it dead, with how the process ended. */
void board_chip_died(struct board *b, unsigned i)
{
    if (b->chip[i].state == TM3_CHIP_DEAD) return;
    pid_t pid = b->chip[i].pid;
    int status = 0;
    pid_t w = 0;
    for (int tries = 0; tries < 200 && w == 0 && pid > 0; tries++) {
        w = waitpid(pid, &status, WNOHANG);
        if (w == 0) usleep(5000);
    }
    if (w == 0 && pid > 0) {
        kill(pid, SIGKILL);
        waitpid(pid, &status, 0);
    }
    uint32_t chips = b->port ? 1u << i : proc_chips(b, i);
    int co_located = __builtin_popcount(chips) > 1;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++) {
        struct board_chip *c = &b->chip[k];
        if (!(chips >> k & 1) || c->state == TM3_CHIP_DEAD) continue;
        c->exit_status = WIFSIGNALED(status) ? -WTERMSIG(status) : WEXITSTATUS(status);
        fprintf(stderr, "tm3emu: chip %u (process %d%s) died: %s %d\n", k, (int)pid,
                co_located ? ", shared with co-located chips" : "",
                WIFSIGNALED(status) ? "killed by signal" : "exit code",
                WIFSIGNALED(status) ? WTERMSIG(status) : WEXITSTATUS(status));
        if (c->ctl >= 0) close(c->ctl);
        c->ctl = -1;
        c->pid = 0;
        c->state = TM3_CHIP_DEAD;
        c->error = TM3_E_CHIP_DEAD;
        c->error_text[0] = 0; /* CHIP_INFO's exit_status tells how it ended */
        if (k != i && co_located)
            snprintf(c->error_text, sizeof c->error_text, "its process (shared with chip %u) died", i);
        board_err_record(b, TM3_ERR_CHIP, TM3_E_CHIP_DEAD | (k + 1) << 16);
        if (c->in_run) {
            fabric_abort(b->fabric);
            b->run_aborted = 1;
            struct ctl_msg none = {.type = CTL_RUN_DONE, .status = TM3_E_CHIP_DEAD, .aborted = 1,
                                   .last_active = TM3_NEVER};
            run_chip_finished(b, k, &none);
        }
    }
    board_irq_raise(b, TM3_IRQ_CHIP_FAULT);
}

/* Ask a chip that is not running to do something and wait for its reply. */
uint32_t board_chip_request(struct board *b, unsigned i, struct ctl_msg *m, struct ctl_msg *reply)
{
    struct board_chip *c = &b->chip[i];
    m->seq = ++c->ctl_seq;
    if (b->port) return b->port->request(b->port->ctx, i, m, reply);
    if (send(c->ctl, m, sizeof *m, MSG_NOSIGNAL) != (ssize_t)sizeof *m) {
        board_chip_died(b, i);
        return TM3_E_CHIP_DEAD;
    }
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (;;) {
        clock_gettime(CLOCK_MONOTONIC, &t);
        long left = CHIP_REPLY_TIMEOUT_MS - ((t.tv_sec - t0.tv_sec) * 1000 + (t.tv_nsec - t0.tv_nsec) / 1000000);
        struct pollfd p = {c->ctl, POLLIN, 0};
        int n = left > 0 ? poll(&p, 1, (int)left) : 0;
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return TM3_E_INTERNAL; /* a hung chip: report, do not block the board */
        ssize_t got = recv(c->ctl, reply, sizeof *reply, 0);
        if (got <= 0) {
            board_chip_died(b, i);
            return TM3_E_CHIP_DEAD;
        }
        if (got != (ssize_t)sizeof *reply) return TM3_E_INTERNAL;
        if (reply->seq == m->seq && reply->type == CTL_REPLY) return reply->status;
        /* the late answer to a request that timed out (the chip was hung): not ours */
        fprintf(stderr, "tm3emu: chip %u: dropped a late control message (type %u, seq %u; waiting for seq %u)\n",
                i, reply->type, reply->seq, m->seq);
    }
}

/* ---- runs ----------------------------------------------------------------------- */

uint32_t board_run_start(struct board *b)
{
    uint32_t participants = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
        if (b->chip[i].state == TM3_CHIP_READY) participants |= 1u << i;
    if (!participants) return TM3_E_NO_CHIPS;
    fabric_run_prepare(b->fabric, participants, b->cycle);
    b->running = 1;
    b->run_aborted = 0;
    b->run_fault = 0;
    b->run_unsettled = 0;
    b->run_start = b->cycle;
    b->run_last = TM3_NEVER;
    b->run_status = TM3_RUN_STATUS_RUNNING;
    trace_board_run_begin(b->trace);
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        memset(&b->chip[i].run, 0, sizeof b->chip[i].run); /* every chip's: the last run is this one */
        if (b->fabric) atomic_store(&b->fabric->sync.chip[i].progress, 0);
        if (!(participants >> i & 1)) continue;
        b->chip[i].state = TM3_CHIP_RUNNING;
        b->chip[i].in_run = 1;
    }
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        if (!(participants >> i & 1)) continue;
        struct ctl_msg m = {.type = CTL_RUN, .seq = ++b->chip[i].ctl_seq, .cycle = b->cycle};
        if (b->port) b->port->run(b->port->ctx, i, &m);
        else if (send(b->chip[i].ctl, &m, sizeof m, MSG_NOSIGNAL) != (ssize_t)sizeof m) board_chip_died(b, i);
    }
    board_log(b, "run started at cycle %llu (chips 0x%x)", (unsigned long long)b->cycle, participants);
    return TM3_OK;
}

/* One chip reported the end of its part of the run. */
static void run_chip_finished(struct board *b, unsigned i, const struct ctl_msg *m)
{
    struct board_chip *c = &b->chip[i];
    if (!c->in_run) return;
    c->in_run = 0;
    if (c->state != TM3_CHIP_DEAD) {
        /* Its counters are final: the chip wrote them before sending RUN_DONE (a chip
         * that died keeps the zeros of board_run_start). */
        const struct chip_sync *cs = &b->fabric->sync.chip[i];
        c->run = (struct board_chip_run){cs->steps, cs->waits, cs->futex_waits, cs->work_ns, cs->sync_ns, cs->cpu_ns,
                                         cs->late};
    }
    if (m->aborted) b->run_aborted = 1;
    if (c->state == TM3_CHIP_RUNNING) {
        if (m->status != TM3_OK) {
            c->state = TM3_CHIP_ERROR;
            c->error = m->status;
            board_chip_error_text(c, m->text, sizeof m->text);
            b->run_aborted = 1;
            fprintf(stderr, "tm3emu: chip %u stopped with an error: %s%s%s\n", i, tm3_status_name(m->status),
                    m->text[0] ? ": " : "", m->text);
            board_err_record(b, TM3_ERR_CHIP, m->status | (i + 1) << 16);
            fabric_abort(b->fabric); /* the others stop too; the fault is raised when they have */
            b->run_fault = 1;
        } else {
            c->state = TM3_CHIP_READY;
        }
    }
    if (m->last_active != TM3_NEVER && (b->run_last == TM3_NEVER || m->last_active > b->run_last))
        b->run_last = m->last_active;
    for (unsigned k = 0; k < TM3_NUM_CHIPS; k++)
        if (b->chip[k].in_run) return;
    /* Everyone has reported: the run is over. */
    uint64_t cycles = b->run_last == TM3_NEVER ? 0 : b->run_last + 1 - b->run_start;
    trace_board_run_end(b->trace, b->fabric); /* before the RUN_DONE event it would precede */
    b->running = 0;
    b->run_unsettled = 0;
    b->run_cycles = cycles;
    b->cycle = b->run_start + cycles;
    b->run_status = b->run_aborted ? TM3_RUN_STATUS_ABORTED : TM3_RUN_STATUS_DONE;
    board_log(b, "run %s after %llu cycles", b->run_aborted ? "aborted" : "done", (unsigned long long)cycles);
    board_irq_raise(b, TM3_IRQ_RUN_DONE | (b->run_fault ? TM3_IRQ_CHIP_FAULT : 0));
    b->run_fault = 0;
}

/* A chip's control socket is readable: a run report, or its end (the chip died). */
void board_chip_take_message(struct board *b, unsigned i)
{
    struct ctl_msg m;
    ssize_t got = recv(b->chip[i].ctl, &m, sizeof m, MSG_DONTWAIT);
    if (got == 0 || (got < 0 && errno != EAGAIN && errno != EINTR)) board_chip_died(b, i);
    else if (got == (ssize_t)sizeof m && m.type == CTL_RUN_DONE && m.seq == b->chip[i].ctl_seq)
        run_chip_finished(b, i, &m);
    else if (got == (ssize_t)sizeof m)
        fprintf(stderr, "tm3emu: chip %u: dropped a late control message (type %u, seq %u; the run is seq %u)\n",
                i, m.type, m.seq, b->chip[i].ctl_seq);
}

static void run_abort(struct board *b)
{
    if (!b->running) return;
    b->run_aborted = 1;
    fabric_abort(b->fabric);
}

/* Abort a run and take every chip's report before going on (bounded: a chip that
 * does not report within the reply timeout is left running and reported later). */
void board_run_abort_and_settle(struct board *b)
{
    run_abort(b);
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    while (b->running) {
        clock_gettime(CLOCK_MONOTONIC, &t);
        long ms = (t.tv_sec - t0.tv_sec) * 1000 + (t.tv_nsec - t0.tv_nsec) / 1000000;
        if (ms > CHIP_REPLY_TIMEOUT_MS) {
            if (!b->run_unsettled)
                for (unsigned i = 0; i < TM3_NUM_CHIPS; i++)
                    if (b->chip[i].in_run)
                        fprintf(stderr, "tm3emu: chip %u (process %d) did not stop after the abort; the run stays "
                                "open until it does, or a host RESETs it (which kills it)\n", i,
                                (int)b->chip[i].pid);
            b->run_unsettled = 1;
            return;
        }
        trace_board_drain(b->trace, b->fabric);
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            struct board_chip *c = &b->chip[i];
            if (!c->in_run) continue;
            struct ctl_msg m;
            if (b->port) {
                if (b->port->report(b->port->ctx, i, &m) == 1 && m.type == CTL_RUN_DONE) run_chip_finished(b, i, &m);
                continue;
            }
            struct pollfd p = {c->ctl, POLLIN, 0};
            if (poll(&p, 1, 10) <= 0) continue;
            board_chip_take_message(b, i);
        }
    }
}

