/*
 * board.c - the TM3a board: host link commands, the register file, the DMA engine,
 * chip processes and runs (docs/protocol.md is the contract; docs/architecture.md
 * the design).  Every check returns a status and gates its action: a refused
 * request changes nothing but the sticky error registers.
 */
#include "board.h"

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
#include "trace_emu.h"

#define DMA_CHUNK_BYTES (64u * 1024u) /* moved per turn of the loop */
#define CHIP_REPLY_TIMEOUT_MS 2000
#define HOST_SEND_TIMEOUT_S 5
#define TRACE_DRAIN_MS 1 /* a traced run: the chips' trace rings are drained this often */

/* ---- logging ------------------------------------------------------------------ */

static void board_log(const struct board *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void board_log(const struct board *b, const char *fmt, ...)
{
    if (!b->opt.verbose) return;
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "tm3emu: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
}

/* ---- interrupts and sticky errors ---------------------------------------------- */

/* The CYCLE register's value: during a run, sync.window - the cycle below which
 * every chip has offered all its messages - once it has passed the run's start;
 * otherwise the board's own count. */
static uint64_t cycle_now(const struct board *b)
{
    if (b->running && b->fabric && b->fabric->sync.window != TM3_NEVER && b->fabric->sync.window > b->cycle)
        return b->fabric->sync.window;
    return b->cycle;
}

/* Send a frame to the host and, when a trace is on, record it. */
static int host_send(struct board *b, uint16_t id, uint16_t command, uint16_t type, uint32_t status,
                     const void *payload, size_t len)
{
    int rc = hostlink_send(&b->host, id, command, type, status, payload, len);
    if (rc == 0 && b->trace) {
        struct tm3_msg_hdr h = {(uint32_t)(TM3_MSG_HDR_BYTES + len), id, command, type, 0, status};
        trace_board_host(b->trace, cycle_now(b), TM3_TRACE_LINK_B2H, &h, payload, len);
    }
    return rc;
}

/* Send an IRQ event if IRQ_STATUS & IRQ_ENABLE gained bits since `old_active`. */
static void irq_notify(struct board *b, uint32_t old_active)
{
    uint32_t active = b->irq_status & b->irq_enable;
    if (!(active & ~old_active) || b->host.fd < 0) return;
    struct tm3_irq_event ev = {b->irq_status, 0, b->cycle};
    host_send(b, 0, TM3_CMD_IRQ, TM3_MSGF_EVENT, TM3_OK, &ev, sizeof ev);
}

static void irq_raise(struct board *b, uint32_t bits)
{
    uint32_t old = b->irq_status & b->irq_enable;
    b->irq_status |= bits;
    irq_notify(b, old);
}

/* Record an error class and, if none is held, its code. */
static void err_record(struct board *b, uint32_t class_bits, uint32_t code)
{
    if (b->err_status == 0) b->err_code = code;
    b->err_status |= class_bits;
}

/* ---- chip processes ------------------------------------------------------------- */

/* Fork and exec `tm3emu --chip N` with its control socket, SRAM and fabric as fds
 * 3-5; *ctl gets the board's end.  The process id, or -errno. */
static pid_t chip_fork(struct board *b, unsigned i, int *ctl)
{
    struct board_chip *c = &b->chip[i];
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_SEQPACKET | SOCK_CLOEXEC, 0, sv) != 0) return -errno;
    pid_t parent = getpid();
    pid_t pid = fork();
    if (pid < 0) {
        int e = errno;
        close(sv[0]);
        close(sv[1]);
        return -e;
    }
    if (pid == 0) {
        /* Child: die with the board, get a clean signal state, exec the chip. */
        prctl(PR_SET_PDEATHSIG, SIGKILL);
        if (getppid() != parent) _exit(1);
        sigset_t none;
        sigemptyset(&none);
        sigprocmask(SIG_SETMASK, &none, NULL);
        int a = fcntl(sv[1], F_DUPFD, 100), s = fcntl(c->sram.fd, F_DUPFD, 100), f = fcntl(b->fabric_fd, F_DUPFD, 100);
        if (a < 0 || s < 0 || f < 0 || dup2(a, 3) < 0 || dup2(s, 4) < 0 || dup2(f, 5) < 0) _exit(1);
        for (int fd = 6; fd < 1024; fd++) close(fd);
        char idx[8];
        snprintf(idx, sizeof idx, "%u", i);
        execl(b->self_exe, "tm3emu", "--chip", idx, (char *)NULL);
        _exit(127);
    }
    close(sv[1]);
    *ctl = sv[0];
    return pid;
}

/* Start chip i (a process, or the port's stand-in): blank, no error. */
static int chip_spawn(struct board *b, unsigned i)
{
    struct board_chip *c = &b->chip[i];
    int ctl = -1;
    pid_t pid = b->port ? b->port->spawn(b->port->ctx, i) : chip_fork(b, i, &ctl);
    if (pid < 0) return pid;
    c->pid = pid;
    c->ctl = ctl;
    c->state = TM3_CHIP_BLANK;
    c->loaded_role = TM3_ROLE_BLANK;
    c->error = 0;
    c->error_text[0] = 0;
    c->exit_status = 0;
    c->in_run = 0;
    board_log(b, "chip %u started as process %d", i, (int)pid);
    return 0;
}

static void run_chip_finished(struct board *b, unsigned i, const struct ctl_msg *m);

/* Keep what a chip said with its error, as printable ASCII: the text comes from
 * another process and goes to the host (CHIP_ERROR), so it is cleaned here. */
static void chip_error_text(struct board_chip *c, const char *text, size_t cap)
{
    size_t n = 0;
    for (; n < cap && n + 1 < sizeof c->error_text && text[n]; n++)
        c->error_text[n] = text[n] >= 0x20 && text[n] < 0x7f ? text[n] : '?';
    memset(c->error_text + n, 0, sizeof c->error_text - n);
}

/* The chip's process is gone (its socket closed): reap it and say so. */
static void chip_died(struct board *b, unsigned i)
{
    struct board_chip *c = &b->chip[i];
    if (c->state == TM3_CHIP_DEAD) return;
    int status = 0;
    pid_t w = 0;
    for (int tries = 0; tries < 200 && w == 0; tries++) {
        w = waitpid(c->pid, &status, WNOHANG);
        if (w == 0) usleep(5000);
    }
    if (w == 0) {
        kill(c->pid, SIGKILL);
        waitpid(c->pid, &status, 0);
    }
    c->exit_status = WIFSIGNALED(status) ? -WTERMSIG(status) : WEXITSTATUS(status);
    fprintf(stderr, "tm3emu: chip %u (process %d) died: %s %d\n", i, (int)c->pid,
            WIFSIGNALED(status) ? "killed by signal" : "exit code",
            WIFSIGNALED(status) ? WTERMSIG(status) : WEXITSTATUS(status));
    if (c->ctl >= 0) close(c->ctl);
    c->ctl = -1;
    c->pid = 0;
    c->state = TM3_CHIP_DEAD;
    c->error = TM3_E_CHIP_DEAD;
    c->error_text[0] = 0; /* CHIP_INFO's exit_status tells how it ended */
    err_record(b, TM3_ERR_CHIP, TM3_E_CHIP_DEAD | (i + 1) << 16);
    if (c->in_run) {
        fabric_abort(b->fabric);
        b->run_aborted = 1;
        struct ctl_msg none = {.type = CTL_RUN_DONE, .status = TM3_E_CHIP_DEAD, .aborted = 1, .last_active = TM3_NEVER};
        run_chip_finished(b, i, &none);
    }
    irq_raise(b, TM3_IRQ_CHIP_FAULT);
}

/* Ask a chip that is not running to do something and wait for its reply. */
static uint32_t chip_request(struct board *b, unsigned i, struct ctl_msg *m, struct ctl_msg *reply)
{
    struct board_chip *c = &b->chip[i];
    m->seq = ++c->ctl_seq;
    if (b->port) return b->port->request(b->port->ctx, i, m, reply);
    if (send(c->ctl, m, sizeof *m, MSG_NOSIGNAL) != (ssize_t)sizeof *m) {
        chip_died(b, i);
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
            chip_died(b, i);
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

static uint32_t run_start(struct board *b)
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
        else if (send(b->chip[i].ctl, &m, sizeof m, MSG_NOSIGNAL) != (ssize_t)sizeof m) chip_died(b, i);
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
         * that died keeps the zeros of run_start). */
        const struct chip_sync *cs = &b->fabric->sync.chip[i];
        c->run = (struct board_chip_run){cs->steps, cs->waits, cs->futex_waits, cs->work_ns, cs->sync_ns, cs->cpu_ns,
                                         cs->late};
    }
    if (m->aborted) b->run_aborted = 1;
    if (c->state == TM3_CHIP_RUNNING) {
        if (m->status != TM3_OK) {
            c->state = TM3_CHIP_ERROR;
            c->error = m->status;
            chip_error_text(c, m->text, sizeof m->text);
            b->run_aborted = 1;
            fprintf(stderr, "tm3emu: chip %u stopped with an error: %s%s%s\n", i, tm3_status_name(m->status),
                    m->text[0] ? ": " : "", m->text);
            err_record(b, TM3_ERR_CHIP, m->status | (i + 1) << 16);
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
    irq_raise(b, TM3_IRQ_RUN_DONE | (b->run_fault ? TM3_IRQ_CHIP_FAULT : 0));
    b->run_fault = 0;
}

/* A chip's control socket is readable: a run report, or its end (the chip died). */
static void chip_take_message(struct board *b, unsigned i)
{
    struct ctl_msg m;
    ssize_t got = recv(b->chip[i].ctl, &m, sizeof m, MSG_DONTWAIT);
    if (got == 0 || (got < 0 && errno != EAGAIN && errno != EINTR)) chip_died(b, i);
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
static void run_abort_and_settle(struct board *b)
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
            chip_take_message(b, i);
        }
    }
}

/* ---- DMA engine ------------------------------------------------------------------ */

/* Set only around window copies (SIGBUS guard).  volatile: the stores around the
 * memcpy must stay (a compiler may otherwise drop the first as dead - clang does). */
static sigjmp_buf *volatile dma_fault_jmp;

static void dma_sigbus(int sig)
{
    (void)sig;
    if (dma_fault_jmp) siglongjmp(*dma_fault_jmp, 1);
    signal(SIGBUS, SIG_DFL);
    raise(SIGBUS);
}

/* Fail the transfer: status, sticky error, interrupt. */
static void dma_fail(struct board *b, uint32_t code)
{
    b->dma_status = TM3_DMA_STATUS_ERROR | code << TM3_DMA_STATUS_CODE_SHIFT;
    b->dma_ctrl &= ~TM3_DMA_CTRL_START;
    err_record(b, TM3_ERR_DMA, code);
    if (b->dma_ctrl & TM3_DMA_CTRL_IRQ) irq_raise(b, TM3_IRQ_DMA_ERROR);
}

static int dma_busy(const struct board *b) { return (b->dma_status & TM3_DMA_STATUS_BUSY) != 0; }

/* The checks of docs/protocol.md §5, in order. */
static uint32_t dma_check(struct board *b, uint32_t ctrl)
{
    if (b->dma_chip >= TM3_NUM_CHIPS) return TM3_E_CHIP;
    struct board_chip *c = &b->chip[b->dma_chip];
    if (c->state == TM3_CHIP_RUNNING) return TM3_E_CHIP_BUSY;
    if (c->state == TM3_CHIP_DEAD) return TM3_E_CHIP_DEAD;
    if (b->dma_window >= TM3_NUM_WINDOWS || !b->win[b->dma_window].mapped) return TM3_E_WINDOW;
    struct board_window *w = &b->win[b->dma_window];
    uint32_t need = (ctrl & TM3_DMA_CTRL_TO_HOST) ? TM3_WIN_WRITE : TM3_WIN_READ;
    if (!(w->prot & need)) return TM3_E_WINDOW;
    uint64_t len = b->dma_len;
    if (len == 0 || !sram_range_ok(&c->sram, b->dma_sram_addr, len)) return TM3_E_DMA_RANGE;
    if (b->dma_win_offset > w->size || len > w->size - b->dma_win_offset) return TM3_E_DMA_RANGE;
    return TM3_OK;
}

static uint32_t dma_start(struct board *b, uint32_t ctrl)
{
    uint32_t rc = dma_check(b, ctrl);
    if (rc != TM3_OK) {
        /* refused: DMA_STATUS and the sticky errors change, DMA_CTRL keeps its value (§2) */
        b->dma_status = TM3_DMA_STATUS_ERROR | rc << TM3_DMA_STATUS_CODE_SHIFT;
        err_record(b, TM3_ERR_DMA, rc);
        return rc;
    }
    b->dma_ctrl = ctrl;
    b->dma_status = TM3_DMA_STATUS_BUSY;
    b->dma_done_bytes = 0;
    return TM3_OK;
}

/* Move one chunk of the running transfer; finish it when all is moved. */
static void dma_step(struct board *b)
{
    struct board_chip *c = &b->chip[b->dma_chip];
    struct board_window *w = &b->win[b->dma_window];
    uint32_t n = b->dma_len - b->dma_done_bytes;
    if (n > DMA_CHUNK_BYTES) n = DMA_CHUNK_BYTES;
    uint8_t *sram = c->sram.base + b->dma_sram_addr + b->dma_done_bytes;
    uint8_t *host = w->base + b->dma_win_offset + b->dma_done_bytes;
    sigjmp_buf jb;
    if (sigsetjmp(jb, 1)) {
        dma_fault_jmp = NULL;
        fprintf(stderr, "tm3emu: DMA fault: host window %u shrank under the transfer\n", b->dma_window);
        dma_fail(b, TM3_E_WINDOW);
        return;
    }
    dma_fault_jmp = &jb;
    if (b->dma_ctrl & TM3_DMA_CTRL_TO_HOST) memcpy(host, sram, n);
    else memcpy(sram, host, n);
    dma_fault_jmp = NULL;
    b->dma_done_bytes += n;
    if (b->dma_done_bytes == b->dma_len) {
        b->cycle += ((uint64_t)b->dma_len + TM3_DMA_BYTES_PER_CYCLE - 1) / TM3_DMA_BYTES_PER_CYCLE;
        b->dma_status = TM3_DMA_STATUS_DONE;
        b->dma_ctrl &= ~TM3_DMA_CTRL_START;
        if (b->dma_ctrl & TM3_DMA_CTRL_IRQ) irq_raise(b, TM3_IRQ_DMA_DONE);
    }
}

void board_dma_step(struct board *b)
{
    if (dma_busy(b)) dma_step(b);
}

/* ---- windows --------------------------------------------------------------------- */

static void window_unmap(struct board *b, unsigned i)
{
    struct board_window *w = &b->win[i];
    if (w->mapped) munmap(w->base, w->size);
    memset(w, 0, sizeof *w);
}

static uint32_t window_map(struct board *b, const struct tm3_window_map *req, struct hostlink *h)
{
    if (req->index >= TM3_NUM_WINDOWS) return TM3_E_WINDOW;
    if (req->prot == 0 || (req->prot & ~(TM3_WIN_READ | TM3_WIN_WRITE))) return TM3_E_INVAL;
    if (req->size == 0 || req->size > TM3_WINDOW_MAX_BYTES) return TM3_E_INVAL;
    if (h->nfds != 1) return TM3_E_WINDOW;
    int fd = h->fds[0];
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode) || (uint64_t)st.st_size < req->size) return TM3_E_WINDOW;
    if (dma_busy(b) && b->dma_window == req->index) return TM3_E_DMA_BUSY;
    int prot = ((req->prot & TM3_WIN_READ) ? PROT_READ : 0) | ((req->prot & TM3_WIN_WRITE) ? PROT_WRITE : 0);
    void *p = mmap(NULL, req->size, prot, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED) return TM3_E_WINDOW;
    window_unmap(b, req->index);
    b->win[req->index] = (struct board_window){p, req->size, req->prot, 1};
    return TM3_OK;
}

/* ---- registers ----------------------------------------------------------------------
 * The register map is the table of tm3_regs.h; here each register's storage (a field of
 * struct board, or of struct board_chip for per-chip ones) and, where it has its own
 * rules, a read hook, a write hook or a write guard (QEMU's RegisterAccessInfo).  A
 * read-only register with neither storage nor hook is a constant: its reset value. */

struct reg_impl {
    size_t field, size;                                   /* storage; size 0: none */
    uint64_t (*read)(const struct board *b, unsigned chip); /* own read rule */
    uint32_t (*write)(struct board *b, unsigned chip, uint64_t v); /* own write rule */
    uint32_t (*guard)(const struct board *b, unsigned chip);       /* refuses plain writes in some states */
};
#define BOARD_FIELD(f) .field = offsetof(struct board, f), .size = sizeof(((struct board *)0)->f)
#define CHIP_FIELD(f) .field = offsetof(struct board_chip, f), .size = sizeof(((struct board_chip *)0)->f)

static uint64_t rd_cycle(const struct board *b, unsigned chip) { (void)chip; return cycle_now(b); }
/* every link has the same latency (fabric_create, fabric_set_latency) */
static uint64_t rd_link_latency(const struct board *b, unsigned chip)
{
    (void)chip;
    return b->fabric ? fabric_link(b->fabric, 0, 1)->latency : 0;
}
static uint64_t rd_sync_quantum(const struct board *b, unsigned chip)
{
    (void)chip;
    return b->fabric ? b->fabric->sync.quantum_len : 0;
}
static uint64_t rd_untimed(const struct board *b, unsigned chip)
{
    (void)chip;
    return b->fabric ? b->fabric->sync.untimed : 0;
}
static uint64_t rd_run_progress(const struct board *b, unsigned chip)
{
    return b->fabric ? atomic_load_explicit(&b->fabric->sync.chip[chip].progress, memory_order_relaxed) : 0;
}

/* PROGRAM or RESET a chip (CHIP_CTRL write). */
static uint32_t chip_ctrl(struct board *b, unsigned i, uint32_t v)
{
    struct board_chip *c = &b->chip[i];
    if (v != TM3_CHIP_CTRL_PROGRAM && v != TM3_CHIP_CTRL_RESET) return TM3_E_INVAL;
    if (c->state == TM3_CHIP_RUNNING) {
        /* A chip an ABORT could not stop (hung): RESET kills it, which ends its part
         * of the run as a chip fault, and starts a new process (protocol §4). */
        if (v != TM3_CHIP_CTRL_RESET || !b->running || !b->run_unsettled || !c->in_run || b->port || c->pid <= 0)
            return TM3_E_CHIP_BUSY;
        fprintf(stderr, "tm3emu: chip %u (process %d) did not stop after the abort: killed for RESET\n", i,
                (int)c->pid);
        kill(c->pid, SIGKILL);
        chip_died(b, i);
        int rc = chip_spawn(b, i);
        if (rc < 0) {
            fprintf(stderr, "tm3emu: cannot restart chip %u: %s\n", i, strerror(-rc));
            return TM3_E_INTERNAL;
        }
        return TM3_OK;
    }
    struct ctl_msg m = {0}, r = {0};
    if (v == TM3_CHIP_CTRL_RESET) {
        if (c->state == TM3_CHIP_DEAD) {
            int rc = chip_spawn(b, i);
            if (rc < 0) {
                fprintf(stderr, "tm3emu: cannot restart chip %u: %s\n", i, strerror(-rc));
                return TM3_E_INTERNAL;
            }
            return TM3_OK;
        }
        m.type = CTL_RESET;
        uint32_t rc = chip_request(b, i, &m, &r);
        if (rc != TM3_OK) return rc;
        c->state = TM3_CHIP_BLANK;
        c->loaded_role = TM3_ROLE_BLANK;
        c->error = 0;
        c->error_text[0] = 0;
        return TM3_OK;
    }
    if (c->state == TM3_CHIP_DEAD) return TM3_E_CHIP_DEAD;
    if (c->role_reg == TM3_ROLE_BLANK || !chip_role_find(c->role_reg)) return TM3_E_ROLE;
    m.type = CTL_PROGRAM;
    m.role = c->role_reg;
    memcpy(m.params, c->params, sizeof m.params);
    uint32_t rc = chip_request(b, i, &m, &r);
    if (rc == TM3_E_ROLE) {
        c->error = TM3_E_ROLE;
        chip_error_text(c, r.text, sizeof r.text);
        if (r.text[0]) fprintf(stderr, "tm3emu: %s\n", c->error_text);
        return rc;
    }
    if (rc != TM3_OK) return rc;
    c->state = TM3_CHIP_READY;
    c->loaded_role = c->role_reg;
    c->error = 0;
    c->error_text[0] = 0;
    return TM3_OK;
}

static uint32_t wr_irq_enable(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v & ~TM3_IRQ_ALL) return TM3_E_INVAL;
    uint32_t old = b->irq_status & b->irq_enable;
    b->irq_enable = (uint32_t)v;
    irq_notify(b, old);
    return TM3_OK;
}

static uint32_t wr_err_status(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    b->err_status &= ~(uint32_t)v;
    if (!b->err_status) b->err_code = 0;
    return TM3_OK;
}

static uint32_t wr_run_ctrl(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v == TM3_RUN_ABORT) {
        run_abort_and_settle(b); /* "ends a run at once": the reply follows the end */
        return TM3_OK;
    }
    if (v != TM3_RUN_START) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (dma_busy(b)) return TM3_E_DMA_BUSY;
    return run_start(b);
}

/* the value, then the run (as RUN_CTRL); chips read the fabric only in a run */
static uint32_t wr_link_latency(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v < TM3_LINK_LATENCY_MIN || v > TM3_LINK_LATENCY_MAX) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (!b->fabric || fabric_set_latency(b->fabric, (uint32_t)v) != 0) return TM3_E_INTERNAL;
    board_log(b, "link latency set to %u cycles", (unsigned)v);
    return TM3_OK;
}

/* the value, then the run (as LINK_LATENCY); chips read it at their run's start */
static uint32_t wr_sync_quantum(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v > TM3_SYNC_QUANTUM_MAX) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (!b->fabric) return TM3_E_INTERNAL;
    b->fabric->sync.quantum_len = (uint32_t)v;
    board_log(b, "sync quantum set to %u cycles%s", (unsigned)v, v ? "" : " (exact channel clocks)");
    return TM3_OK;
}

/* the value, then the run (as SYNC_QUANTUM); fabric_run_prepare and the roles read it in a run */
static uint32_t wr_untimed(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v > 1) return TM3_E_INVAL;
    if (b->running) return TM3_E_RUN_BUSY;
    if (!b->fabric) return TM3_E_INTERNAL;
    b->fabric->sync.untimed = (uint32_t)v;
    board_log(b, "runs %s", v ? "untimed (no cycles modelled)" : "timed");
    return TM3_OK;
}

/* DMA_CTRL after its guard: the DIR and IRQ bits, or START. */
static uint32_t wr_dma_ctrl(struct board *b, unsigned chip, uint64_t v)
{
    (void)chip;
    if (v & ~TM3_DMA_CTRL_MASK) return TM3_E_INVAL;
    if (!(v & TM3_DMA_CTRL_START)) {
        b->dma_ctrl = (uint32_t)v;
        return TM3_OK;
    }
    return dma_start(b, (uint32_t)v);
}

static uint32_t wr_chip_ctrl(struct board *b, unsigned chip, uint64_t v) { return chip_ctrl(b, chip, (uint32_t)v); }

/* The DMA descriptor is not written while a transfer runs. */
static uint32_t guard_dma_idle(const struct board *b, unsigned chip)
{
    (void)chip;
    return dma_busy(b) ? TM3_E_DMA_BUSY : TM3_OK;
}

/* A chip's ROLE and PARAMs are not written while it runs. */
static uint32_t guard_chip_idle(const struct board *b, unsigned chip)
{
    return b->chip[chip].state == TM3_CHIP_RUNNING ? TM3_E_CHIP_BUSY : TM3_OK;
}

/* Storage and hooks of every row of the table (tm3_regs.h), by row index. */
static const struct reg_impl reg_impl[TM3_RI_COUNT] = {
    [TM3_RI_REG_CYCLE] = {.read = rd_cycle},
    [TM3_RI_REG_SCRATCH] = {BOARD_FIELD(scratch)},
    [TM3_RI_REG_IRQ_STATUS] = {BOARD_FIELD(irq_status)},
    [TM3_RI_REG_IRQ_ENABLE] = {BOARD_FIELD(irq_enable), .write = wr_irq_enable},
    [TM3_RI_REG_ERR_STATUS] = {BOARD_FIELD(err_status), .write = wr_err_status},
    [TM3_RI_REG_ERR_CODE] = {BOARD_FIELD(err_code)},
    [TM3_RI_REG_RUN_CTRL] = {.write = wr_run_ctrl},
    [TM3_RI_REG_RUN_STATUS] = {BOARD_FIELD(run_status)},
    [TM3_RI_REG_RUN_CYCLES] = {BOARD_FIELD(run_cycles)},
    [TM3_RI_REG_LINK_LATENCY] = {.read = rd_link_latency, .write = wr_link_latency},
    [TM3_RI_REG_SYNC_QUANTUM] = {.read = rd_sync_quantum, .write = wr_sync_quantum},
    [TM3_RI_REG_UNTIMED] = {.read = rd_untimed, .write = wr_untimed},
    [TM3_RI_REG_DMA_CHIP] = {BOARD_FIELD(dma_chip), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_WINDOW] = {BOARD_FIELD(dma_window), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_SRAM_ADDR] = {BOARD_FIELD(dma_sram_addr), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_LEN] = {BOARD_FIELD(dma_len), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_WIN_OFFSET] = {BOARD_FIELD(dma_win_offset), .guard = guard_dma_idle},
    [TM3_RI_REG_DMA_CTRL] = {BOARD_FIELD(dma_ctrl), .guard = guard_dma_idle, .write = wr_dma_ctrl},
    [TM3_RI_REG_DMA_STATUS] = {BOARD_FIELD(dma_status)},
    [TM3_RI_REG_DMA_DONE_BYTES] = {BOARD_FIELD(dma_done_bytes)},
    [TM3_RI_CHIP_ROLE] = {CHIP_FIELD(role_reg), .guard = guard_chip_idle},
    [TM3_RI_CHIP_CTRL] = {.write = wr_chip_ctrl},
    [TM3_RI_CHIP_STATE] = {CHIP_FIELD(state)},
    [TM3_RI_CHIP_ERROR_REG] = {CHIP_FIELD(error)},
    [TM3_RI_CHIP_PID] = {CHIP_FIELD(pid)},
    [TM3_RI_CHIP_LOADED_ROLE] = {CHIP_FIELD(loaded_role)},
    [TM3_RI_CHIP_PARAM0] = {CHIP_FIELD(params[0]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM1] = {CHIP_FIELD(params[1]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM2] = {CHIP_FIELD(params[2]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM3] = {CHIP_FIELD(params[3]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM4] = {CHIP_FIELD(params[4]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM5] = {CHIP_FIELD(params[5]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM6] = {CHIP_FIELD(params[6]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_PARAM7] = {CHIP_FIELD(params[7]), .guard = guard_chip_idle},
    [TM3_RI_CHIP_SYNC_STEPS] = {CHIP_FIELD(run.sync_steps)},
    [TM3_RI_CHIP_SYNC_WAITS] = {CHIP_FIELD(run.sync_waits)},
    [TM3_RI_CHIP_SYNC_SLEEPS] = {CHIP_FIELD(run.sync_sleeps)},
    [TM3_RI_CHIP_RUN_WORK_NS] = {CHIP_FIELD(run.work_ns)},
    [TM3_RI_CHIP_RUN_SYNC_NS] = {CHIP_FIELD(run.sync_ns)},
    [TM3_RI_CHIP_RUN_CPU_NS] = {CHIP_FIELD(run.cpu_ns)},
    [TM3_RI_CHIP_RUN_LATE] = {CHIP_FIELD(run.late)},
    [TM3_RI_CHIP_RUN_PROGRESS] = {.read = rd_run_progress},
};
_Static_assert(sizeof(pid_t) == 4, "CHIP_PID reads the pid field as 4 bytes");
_Static_assert(LINK_DEFAULT_LATENCY == TM3_LINK_LATENCY_RESET, "tm3emu starts with the table's LINK_LATENCY reset");

/* The name of a table row reg_impl cannot serve (a writable one with nowhere to
 * write, a read-only one with no value to read, storage of the wrong width), NULL
 * when every row is served: a board bug, refused at start. */
static const char *reg_impl_gap(void)
{
    for (unsigned k = 0; k < TM3_RI_COUNT; k++) {
        const struct tm3_reg_info *info = tm3_reg_info(k);
        const struct reg_impl *im = &reg_impl[k];
        int stored = im->size != 0, writes = stored || im->write, reads = stored || im->read;
        if (stored && im->size != info->width) return info->name;
        if ((info->access == TM3_ACC_RW || info->access == TM3_ACC_W1C) && !(writes && reads)) return info->name;
        if (info->access == TM3_ACC_WO && !im->write) return info->name;
        if (info->access == TM3_ACC_RO && !reads && info->reset == TM3_RESET_VARIES) return info->name;
    }
    return NULL;
}

/* The storage of row k for chip `chip`, NULL when it has none. */
static void *reg_storage(const struct board *b, unsigned k, unsigned chip)
{
    const struct reg_impl *im = &reg_impl[k];
    if (!im->size) return NULL;
    const char *base = tm3_reg_info(k)->per_chip ? (const char *)&b->chip[chip] : (const char *)b;
    return (void *)(base + im->field);
}

/* The value a read of row k for chip `chip` returns (write-only registers: 0). */
static uint64_t reg_value(const struct board *b, unsigned k, unsigned chip)
{
    const struct tm3_reg_info *info = tm3_reg_info(k);
    const struct reg_impl *im = &reg_impl[k];
    if (info->access == TM3_ACC_WO) return 0;
    if (im->read) return im->read(b, chip);
    const void *p = reg_storage(b, k, chip);
    if (!p) return info->reset; /* a constant */
    if (im->size == 8) {
        uint64_t v;
        memcpy(&v, p, 8);
        return v;
    }
    uint32_t v;
    memcpy(&v, p, 4);
    return v;
}

/* A write of row k for chip `chip` that passed offset, width and access checks:
 * the guard, then the register's own rule or the plain store (RW) / clear (W1C). */
static uint32_t reg_write(struct board *b, unsigned k, unsigned chip, uint64_t v)
{
    const struct reg_impl *im = &reg_impl[k];
    if (im->guard) {
        uint32_t rc = im->guard(b, chip);
        if (rc != TM3_OK) return rc;
    }
    if (im->write) return im->write(b, chip, v);
    void *p = reg_storage(b, k, chip);
    if (!p) return TM3_E_INTERNAL; /* the table and reg_impl disagree: a board bug */
    if (im->size == 8) {
        memcpy(p, &v, 8);
        return TM3_OK;
    }
    uint32_t v32 = (uint32_t)v, cur;
    if (tm3_reg_info(k)->access == TM3_ACC_W1C) {
        memcpy(&cur, p, 4);
        v32 = cur & ~v32;
    }
    memcpy(p, &v32, 4);
    return TM3_OK;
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
        rc = trace_board_start(&b->trace, b->fabric, q, h->fds[0], cycle_now(b), TM3_CLOCK_HZ);
        if (rc != TM3_OK) return rc;
        board_log(b, "trace started at cycle %llu", (unsigned long long)b->cycle);
        trace_board_status(b->trace, b->fabric, cycle_now(b), &st);
    } else if (q->op == TM3_TRACE_OP_STOP) {
        if (b->running) return TM3_E_RUN_BUSY;
        if (b->trace) {
            rc = trace_board_stop(b->trace, b->fabric, cycle_now(b), &st);
            b->trace = NULL;
            board_log(b, "trace stopped: %llu records", (unsigned long long)st.records);
            if (rc != TM3_OK) return rc;
        } else {
            trace_board_status(NULL, b->fabric, cycle_now(b), &st);
        }
    } else {
        trace_board_status(b->trace, b->fabric, cycle_now(b), &st);
    }
    memcpy(out, &st, sizeof st);
    *outlen = sizeof st;
    return TM3_OK;
}

/* End the session's trace, if one is on (the host left, or the board stops). */
static void trace_end(struct board *b)
{
    if (!b->trace) return;
    if (trace_board_stop(b->trace, b->fabric, cycle_now(b), NULL) != TM3_OK)
        fprintf(stderr, "tm3emu: the trace sink could not be written\n");
    b->trace = NULL;
}

/* Carry out a request that passed the frame checks; returns the reply status
 * (payload in *out, *outlen). */
static uint32_t request(struct board *b, const struct hostlink_req *q, uint8_t *out, size_t *outlen)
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
        memcpy(out, &mine, sizeof mine);
        *outlen = sizeof mine;
        if (v.major != TM3_PROTO_MAJOR) return TM3_E_VERSION;
        h->negotiated = 1;
        return TM3_OK;
    }
    case TM3_CMD_REG_READ: {
        struct tm3_reg_read r = q->u.reg_read;
        uint32_t chip;
        int k = tm3_reg_find(r.offset, &chip);
        if (k < 0) return TM3_E_REG_OFFSET;
        if (r.width != tm3_reg_info((unsigned)k)->width) return TM3_E_REG_WIDTH;
        struct tm3_reg_value v = {reg_value(b, (unsigned)k, chip)};
        memcpy(out, &v, sizeof v);
        *outlen = sizeof v;
        return TM3_OK;
    }
    case TM3_CMD_REG_WRITE: {
        struct tm3_reg_write w = q->u.reg_write;
        uint32_t chip;
        int k = tm3_reg_find(w.offset, &chip);
        if (k < 0) return TM3_E_REG_OFFSET;
        const struct tm3_reg_info *info = tm3_reg_info((unsigned)k);
        if (w.width != info->width) return TM3_E_REG_WIDTH;
        if (info->access == TM3_ACC_RO) return TM3_E_REG_ACCESS;
        if (info->width == 4 && (w.value >> 32)) return TM3_E_INVAL;
        return reg_write(b, (unsigned)k, chip, w.value);
    }
    case TM3_CMD_WINDOW_MAP: {
        return window_map(b, &q->u.window_map, h);
    }
    case TM3_CMD_WINDOW_UNMAP: {
        struct tm3_window_unmap u = q->u.window_unmap;
        if (u.reserved) return TM3_E_INVAL;
        if (u.index >= TM3_NUM_WINDOWS || !b->win[u.index].mapped) return TM3_E_WINDOW;
        if (dma_busy(b) && b->dma_window == u.index) return TM3_E_DMA_BUSY;
        window_unmap(b, u.index);
        return TM3_OK;
    }
    case TM3_CMD_CHIP_INFO: {
        struct tm3_chip_info_req r = q->u.chip_info;
        if (r.chip >= TM3_NUM_CHIPS) return TM3_E_CHIP;
        if (r.reserved) return TM3_E_INVAL;
        struct board_chip *c = &b->chip[r.chip];
        struct tm3_chip_info ci = {r.chip, c->loaded_role, c->state, c->error, (uint32_t)c->pid,
                                   TM3_SRAM_BYTES, c->exit_status, 0};
        memcpy(out, &ci, sizeof ci);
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
        memcpy(out, &ce, sizeof ce);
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
    if (st == TM3_OK) st = request(b, &q, out, outlen);
    if (st != TM3_OK) {
        err_record(b, TM3_ERR_HOST, st);
        if (hdr->command != TM3_CMD_VERSION) *outlen = 0; /* only VERSION answers a refusal with data */
    }
    return st;
}

static int64_t board_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* End a connection cleanly (struct board_linger): shut its sending side, keep
 * reading until the peer closes or BOARD_LINGER_MS pass. */
static void linger_add(struct board *b, int fd)
{
    if (fd < 0) return;
    shutdown(fd, SHUT_WR);
    for (unsigned i = 0; i < BOARD_LINGER_MAX; i++) {
        if (b->linger[i].fd < 0) {
            b->linger[i] = (struct board_linger){fd, board_now_ms() + BOARD_LINGER_MS};
            return;
        }
    }
    close(fd); /* too many at once: this one may see a reset */
}

/* Drop what lingering connection i sent; close it at its end of stream or deadline. */
static void linger_serve(struct board *b, unsigned i, int64_t now)
{
    struct board_linger *l = &b->linger[i];
    char sink[4096];
    for (;;) {
        ssize_t n = recv(l->fd, sink, sizeof sink, MSG_DONTWAIT);
        if (n > 0) continue;
        if (n < 0 && errno == EINTR) continue;
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK) && now < l->until_ms) return;
        break; /* end of stream, an error, or out of time */
    }
    close(l->fd);
    l->fd = -1;
}

static int lingering(const struct board *b)
{
    for (unsigned i = 0; i < BOARD_LINGER_MAX; i++)
        if (b->linger[i].fd >= 0) return 1;
    return 0;
}

/* The host left: end its session state (docs/protocol.md §1 "Disconnect"). */
void board_host_gone(struct board *b)
{
    board_log(b, "host disconnected");
    int fd = hostlink_release(&b->host);
    linger_add(b, fd);
    b->host_frame_ms = 0;
    if (dma_busy(b)) dma_fail(b, TM3_E_INTERNAL); /* cut short: ERROR, sticky DMA, DMA_ERROR if asked */
    run_abort_and_settle(b);
    trace_end(b);
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) window_unmap(b, i);
    b->irq_enable = 0;
    if (b->listen_fd < 0) { /* fd mode: one host only; stop once its connection is closed */
        b->quit_when_lingered = 1;
        if (!lingering(b)) b->quit = 1;
    }
}

/* Drop a host that sat idle or left a frame unfinished for longer than the board's
 * timeouts (§1 "Timeouts"), telling it why first.  Returns the ms until the next
 * deadline (-1: none). */
static int host_timeouts(struct board *b, int64_t now)
{
    if (b->host.fd < 0) return -1;
    int partial = b->host.have > 0;
    int limit = partial ? b->opt.frame_timeout_ms : b->opt.idle_timeout_ms;
    if (limit <= 0) return -1;
    if (!partial && (b->running || dma_busy(b))) return -1; /* the board works for the host */
    int64_t since = partial ? b->host_frame_ms : b->host_quiet_ms;
    int64_t left = since + limit - now;
    if (left > 0) return left > INT_MAX ? INT_MAX : (int)left;
    int whole_hdr = b->host.have >= TM3_MSG_HDR_BYTES;
    board_log(b, partial ? "host dropped: frame incomplete for %d ms" : "host dropped: idle for %d ms", limit);
    host_send(b, whole_hdr ? b->host.hdr.id : 0, whole_hdr ? b->host.hdr.command : 0, TM3_MSGF_REPLY,
              TM3_E_TIMEOUT, NULL, 0);
    board_host_gone(b);
    return -1;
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
            trace_board_host(b->trace, cycle_now(b), TM3_TRACE_LINK_H2B, &b->host.hdr, b->host.buf + TM3_MSG_HDR_BYTES,
                             b->host.hdr.size - TM3_MSG_HDR_BYTES);
        b->host_frame_ms = 0;
        b->host_quiet_ms = board_now_ms();
        uint32_t st = board_command(b, out, &outlen);
        int sent = host_send(b, b->host.hdr.id, b->host.hdr.command, TM3_MSGF_REPLY, st, out, outlen);
        hostlink_next(&b->host);
        if (sent != 0) {
            board_host_gone(b);
            return;
        }
    }
}

static void host_accept(struct board *b)
{
    int fd = accept4(b->listen_fd, NULL, NULL, SOCK_CLOEXEC);
    if (fd < 0) return;
    struct timeval tv = {HOST_SEND_TIMEOUT_S, 0};
    setsockopt(fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
    if (b->host.fd >= 0) {
        /* One host at a time: tell the newcomer, then end its connection cleanly, so a
         * newcomer that writes VERSION first still reads this frame. */
        struct hostlink other;
        hostlink_init(&other, fd);
        hostlink_send(&other, 0, 0, TM3_MSGF_REPLY, TM3_E_BOARD_BUSY, NULL, 0);
        linger_add(b, hostlink_release(&other));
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
    if (rc != 0 || listen(b->listen_fd, 4) != 0) {
        snprintf(err, errlen, "cannot listen on %s: %s", path, strerror(errno));
        close(b->listen_fd);
        b->listen_fd = -1;
        return -1;
    }
    return 0;
}

int board_init(struct board *b, const struct board_options *opt, char *err, size_t errlen)
{
    const char *gap = reg_impl_gap();
    if (gap) {
        snprintf(err, errlen, "register %s has no implementation in the board (emulator/board.c reg_impl)", gap);
        return -1;
    }
    memset(b, 0, sizeof *b);
    b->opt = *opt;
    b->listen_fd = -1;
    b->signal_fd = -1;
    b->fabric_fd = -1;
    b->host.fd = -1;
    for (unsigned i = 0; i < BOARD_LINGER_MAX; i++) b->linger[i].fd = -1;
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
    sa.sa_handler = dma_sigbus;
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
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        int rc = chip_spawn(b, i);
        if (rc < 0) {
            snprintf(err, errlen, "cannot start chip %u: %s", i, strerror(-rc));
            goto fail;
        }
    }
    if (opt->socket_path) {
        if (listen_on(b, err, errlen) != 0) goto fail;
    } else {
        struct timeval tv = {HOST_SEND_TIMEOUT_S, 0};
        setsockopt(opt->fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof tv);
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
        /* SIGCHLD: the chip's control socket closing tells us which chip; see chip_died. */
    }
}

int board_serve(struct board *b)
{
    while (!b->quit) {
        int64_t now = board_now_ms();
        int host_left = host_timeouts(b, now);
        struct pollfd p[3 + TM3_NUM_CHIPS + BOARD_LINGER_MAX];
        int n = 0, host_i = -1, listen_i = -1, chip_i[TM3_NUM_CHIPS];
        p[n++] = (struct pollfd){b->signal_fd, POLLIN, 0};
        if (b->listen_fd >= 0) {
            listen_i = n;
            p[n++] = (struct pollfd){b->listen_fd, POLLIN, 0};
        }
        if (b->host.fd >= 0) {
            host_i = n;
            p[n++] = (struct pollfd){b->host.fd, POLLIN, 0};
        }
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            chip_i[i] = -1;
            if (b->chip[i].ctl >= 0) {
                chip_i[i] = n;
                p[n++] = (struct pollfd){b->chip[i].ctl, POLLIN, 0};
            }
        }
        int timeout = dma_busy(b) ? 0 : (b->trace && b->running) ? TRACE_DRAIN_MS : -1;
        if (host_left >= 0 && (timeout < 0 || host_left < timeout)) timeout = host_left;
        int linger_i[BOARD_LINGER_MAX];
        for (unsigned i = 0; i < BOARD_LINGER_MAX; i++) {
            linger_i[i] = -1;
            if (b->linger[i].fd < 0) continue;
            linger_i[i] = n;
            p[n++] = (struct pollfd){b->linger[i].fd, POLLIN, 0};
            int64_t left = b->linger[i].until_ms - now;
            int ms = left < 0 ? 0 : left > INT_MAX ? INT_MAX : (int)left;
            if (timeout < 0 || ms < timeout) timeout = ms;
        }
        if (poll(p, (nfds_t)n, timeout) < 0 && errno != EINTR) {
            fprintf(stderr, "tm3emu: poll: %s\n", strerror(errno));
            return 1;
        }
        now = board_now_ms();
        if (b->running || dma_busy(b)) b->host_quiet_ms = now; /* busy for the host: not idle */
        if (p[0].revents) handle_signals(b);
        for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
            if (chip_i[i] < 0 || !p[chip_i[i]].revents) continue;
            chip_take_message(b, i);
        }
        if (host_i >= 0 && p[host_i].revents) host_serve(b);
        for (unsigned i = 0; i < BOARD_LINGER_MAX; i++)
            if (linger_i[i] >= 0 && b->linger[i].fd >= 0 && (p[linger_i[i]].revents || now >= b->linger[i].until_ms))
                linger_serve(b, i, now);
        if (b->quit_when_lingered && !lingering(b)) b->quit = 1;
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
    /* Reap every chip: a bounded wait, then SIGKILL. */
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct board_chip *c = &b->chip[i];
        if (c->pid <= 0) continue;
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
    for (unsigned i = 0; i < TM3_NUM_WINDOWS; i++) window_unmap(b, i);
    hostlink_close(&b->host);
    for (unsigned i = 0; i < BOARD_LINGER_MAX; i++) {
        if (b->linger[i].fd >= 0) close(b->linger[i].fd);
        b->linger[i].fd = -1;
    }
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
