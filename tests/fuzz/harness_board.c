/*
 * harness_board.c - the process-free board of harness_board.h and the promises
 * of docs/protocol.md it checks after every frame:
 *   - every reply status is a defined one and never E_INTERNAL (nothing here can
 *     fail on the board's side); the reply payload has the command's length;
 *   - register offset, width, access and high-bit checks agree with an independent
 *     copy of the §3 register map, in the §2 order; write-only registers read 0;
 *     an accepted write to a read-write register reads back; W1C clears exactly;
 *   - a refused request changes nothing but ERR_STATUS / ERR_CODE, DMA_STATUS for
 *     a refused DMA start and CHIP_ERROR for a refused PROGRAM; ERR_CODE keeps the
 *     first error;
 *   - while a transfer is BUSY its descriptor is valid (§5 checks, computed here in
 *     128 bits) and its chip neither runs nor is dead; a completed transfer moved
 *     exactly DMA_LEN bytes between the right places and advanced CYCLE by
 *     ceil(len / 4);
 *   - the state stays consistent: IRQ and error bits in range, RUN_STATUS.RUNNING
 *     iff a run is in progress, chip states, windows, a chip's run counters 0
 *     while its part of a run goes on.
 * TRACE frames get their own sink memfd (a START empties its sink, which must not be
 * a file the windows map: the real board has a SIGBUS guard for that, this one not).
 * The stand-in chips: PROGRAM runs the real role's parameter check in process
 * (chip_role_find(role)->program, as chip_main does), RESET succeeds, RUN is noted
 * and reported as aborted when the board settles a run.
 */
#include "harness_board.h"
#include "ref_regs.h"

#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

#define FAKE_PID_BASE 4000 /* CHIP_PID of the stand-in chips: 4000 + index + 4 * restarts */

/* Fixed defect (docs/changelog.md, issue 8, defect 2): the CHIP_ERROR register
 * macro used to shadow the chip state TM3_CHIP_ERROR, so an errored chip read
 * CHIP_STATE 12.  No state is tolerated any more: this is past the last state. */
#define KNOWN_BAD_ERROR_STATE TM3_CHIP_STATE_COUNT

void fuzz_fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "\nFUZZ PROMISE BROKEN: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    abort();
}

void fuzz_log_input(const uint8_t *data, size_t size)
{
    /* harness statics: the setting, read once, and the inputs seen in this process */
    static const char *dir;
    static int checked;
    static unsigned long count;
    if (!checked) {
        dir = getenv("FUZZ_INPUT_LOG");
        checked = 1;
    }
    if (!dir) return;
    char path[4096];
    snprintf(path, sizeof path, "%s/%lu", dir, count % 256);
    FILE *f = fopen(path, "wb");
    if (f) {
        fwrite(data, 1, size, f);
        fclose(f);
    }
    snprintf(path, sizeof path, "%s/last", dir);
    if ((f = fopen(path, "w"))) {
        fprintf(f, "%lu\n", count % 256);
        fclose(f);
    }
    count++;
}

/* ---- the reference register map: ref_regs.h ---- */

/* Plain read-write registers: what is written reads back. */
static int ref_plain_rw(uint32_t off)
{
    if (off >= 0x200 && off < 0x300) {
        uint32_t r = (off - 0x200) % 0x40;
        return r == TM3_CHIP_ROLE || r >= TM3_CHIP_PARAM0;
    }
    return off == TM3_REG_SCRATCH || off == TM3_REG_IRQ_ENABLE || (off >= TM3_REG_DMA_CHIP && off <= TM3_REG_DMA_CTRL);
}

/* ---- the stand-in chips ---------------------------------------------------------- */

static uint32_t port_request(void *ctx, unsigned i, const struct ctl_msg *m, struct ctl_msg *reply)
{
    struct fuzz_board *fb = ctx;
    memset(reply, 0, sizeof *reply);
    reply->type = CTL_REPLY;
    if (fb->b.chip[i].state == TM3_CHIP_RUNNING || fb->run_pending[i])
        fuzz_fail("board sent control message %u to chip %u during its run", m->type, i);
    if (m->type == CTL_PROGRAM) {
        const struct chip_role_ops *ops = chip_role_find(m->role);
        void *state = ops ? calloc(1, ops->state_bytes ? ops->state_bytes : 1) : NULL;
        struct chip_ctx *c = &fb->cctx[i];
        c->errmsg[0] = 0;
        reply->status = !ops ? TM3_E_ROLE : !state ? TM3_E_INTERNAL : (uint32_t)ops->program(c, state, m->params);
        snprintf(reply->text, sizeof reply->text, "%s", c->errmsg); /* as chip.c answers */
        free(state);
    } else if (m->type != CTL_RESET) {
        fuzz_fail("board sent control message %u to chip %u as a request", m->type, i);
    }
    return reply->status;
}

static void port_run(void *ctx, unsigned i, const struct ctl_msg *m)
{
    struct fuzz_board *fb = ctx;
    if (fb->run_pending[i] || fb->b.chip[i].state != TM3_CHIP_RUNNING)
        fuzz_fail("RUN sent to chip %u in state %u (pending %d)", i, fb->b.chip[i].state, fb->run_pending[i]);
    fb->run_pending[i] = 1;
    fb->run_start[i] = m->cycle;
}

static int port_report(void *ctx, unsigned i, struct ctl_msg *m)
{
    struct fuzz_board *fb = ctx;
    if (!fb->run_pending[i]) return 0;
    memset(m, 0, sizeof *m);
    m->type = CTL_RUN_DONE;
    m->aborted = 1;
    m->status = (fb->fail_mask >> i & 1) ? TM3_E_ROLE : TM3_OK;
    m->last_active = fb->last_extra ? fb->run_start[i] + fb->last_extra : TM3_NEVER;
    fb->run_pending[i] = 0;
    fb->fail_mask &= ~(1u << i);
    return 1;
}

static int port_spawn(void *ctx, unsigned i)
{
    struct fuzz_board *fb = ctx;
    if (fb->b.chip[i].state != TM3_CHIP_DEAD) fuzz_fail("board restarted chip %u, which is not dead", i);
    return FAKE_PID_BASE + (int)i + 4 * (int)(fb->b.chip[i].exit_status == -9);
}

/* ---- one-time set-up ---------------------------------------------------------------
 * libFuzzer calls the target millions of times in one process; the SRAMs, the fabric
 * and the memfds are made once and kept (these statics are the harness's only
 * mutable globals). */
static struct fuzz_board *the_board;
static int fd_page = -1, fd_sram = -1, fd_huge = -1, fd_empty = -1, fd_pipe = -1, fd_sink = -1;

static int make_memfd(const char *name, uint64_t bytes)
{
    int fd = memfd_create(name, MFD_CLOEXEC);
    if (fd < 0 || ftruncate(fd, (off_t)bytes) != 0) fuzz_fail("cannot create memfd %s", name);
    return fd;
}

static void setup_once(void)
{
    struct fuzz_board *fb = calloc(1, sizeof *fb);
    if (!fb) fuzz_fail("out of memory");
    struct fabric *f = NULL;
    if (fabric_create(LINK_DEFAULT_LATENCY, LINK_DEFAULT_WIDTH, &f) < 0) fuzz_fail("cannot create the fabric");
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        struct chip_ctx *c = &fb->cctx[i];
        c->index = i;
        c->sram.fd = -1;
        c->sram.bytes = TM3_SRAM_BYTES;
        c->sram.base = calloc(1, TM3_SRAM_BYTES); /* heap, so ASan guards its ends */
        if (!c->sram.base) fuzz_fail("out of memory");
        c->fabric = f;
        c->last_active = TM3_NEVER;
    }
    fd_page = make_memfd("fuzz-page", 4096);
    fd_sram = make_memfd("fuzz-sram", TM3_SRAM_BYTES + 4096);
    fd_huge = make_memfd("fuzz-huge", TM3_WINDOW_MAX_BYTES);
    fd_empty = make_memfd("fuzz-empty", 0);
    fd_sink = make_memfd("fuzz-sink", 0);
    int p[2];
    if (pipe2(p, O_CLOEXEC) != 0) fuzz_fail("cannot create a pipe");
    fd_pipe = p[0];
    close(p[1]);
    fb->port = (struct board_chip_port){fb, port_request, port_run, port_report, port_spawn};
    the_board = fb;
}

struct fuzz_board *fuzz_board_fresh(void)
{
    if (!the_board) setup_once();
    struct fuzz_board *fb = the_board;
    struct board *b = &fb->b;
    memset(b, 0, sizeof *b);
    b->listen_fd = b->signal_fd = b->fabric_fd = -1;
    b->host.fd = -1; /* no socket: replies are returned, events not sent */
    b->fabric = fb->cctx[0].fabric;
    fabric_set_latency(b->fabric, LINK_DEFAULT_LATENCY); /* an input's LINK_LATENCY write must not carry over */
    b->fabric->sync.quantum_len = 0;                     /* nor its SYNC_QUANTUM write */
    b->fabric->sync.untimed = 0;                         /* nor its UNTIMED write */
    b->port = &fb->port;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        b->chip[i].pid = FAKE_PID_BASE + (pid_t)i;
        b->chip[i].ctl = -1;
        b->chip[i].state = TM3_CHIP_BLANK;
        b->chip[i].sram = fb->cctx[i].sram;
        fb->run_pending[i] = 0;
    }
    fb->fail_mask = 0;
    fb->last_extra = 0;
    fb->touched = 0;
    return fb;
}

int fuzz_fds(enum fuzz_fd_kind kind, int fds[2])
{
    int src[2] = {-1, -1}, n = 1;
    switch (kind) {
    case FUZZ_FD_PAGE: src[0] = fd_page; break;
    case FUZZ_FD_SRAM: src[0] = fd_sram; break;
    case FUZZ_FD_HUGE: src[0] = fd_huge; break;
    case FUZZ_FD_PIPE: src[0] = fd_pipe; break;
    case FUZZ_FD_EMPTY: src[0] = fd_empty; break;
    case FUZZ_FD_TWO: src[0] = fd_page; src[1] = fd_huge; n = 2; break;
    case FUZZ_FD_SINK: src[0] = fd_sink; break;
    default: return 0;
    }
    for (int i = 0; i < n; i++)
        if ((fds[i] = fcntl(src[i], F_DUPFD_CLOEXEC, 3)) < 0) fuzz_fail("cannot dup a descriptor");
    return n;
}

int fuzz_fd_file(enum fuzz_fd_kind kind)
{
    return kind == FUZZ_FD_PAGE ? fd_page : kind == FUZZ_FD_SRAM ? fd_sram : kind == FUZZ_FD_HUGE ? fd_huge : -1;
}

void fuzz_board_kill_chip(struct fuzz_board *fb, unsigned i)
{
    struct board *b = &fb->b;
    struct board_chip *c = &b->chip[i];
    /* As chip_died does, for a chip outside any run and transfer. */
    if (c->state == TM3_CHIP_DEAD || c->in_run) return;
    if ((b->dma_status & TM3_DMA_STATUS_BUSY) && b->dma_chip == i) return;
    c->pid = 0;
    c->state = TM3_CHIP_DEAD;
    c->error = TM3_E_CHIP_DEAD;
    c->exit_status = -9;
    if (b->err_status == 0) b->err_code = TM3_E_CHIP_DEAD | (i + 1) << 16;
    b->err_status |= TM3_ERR_CHIP;
    b->irq_status |= TM3_IRQ_CHIP_FAULT;
}

/* ---- the checks ------------------------------------------------------------------- */

/* §5 range rule in 128 bits: [addr, addr+len) in SRAM and [off, off+len) in the window. */
static int ref_ranges_ok(uint64_t addr, uint64_t len, uint64_t off, uint64_t wsize)
{
    unsigned __int128 a = addr, l = len, o = off;
    return len > 0 && a + l <= TM3_SRAM_BYTES && o + l <= wsize;
}

/* Whatever the last frame was, the board's state is consistent. */
static void check_state(const struct fuzz_board *fb)
{
    const struct board *b = &fb->b;
    if (b->irq_status & ~TM3_IRQ_ALL) fuzz_fail("IRQ_STATUS 0x%x has undefined bits", b->irq_status);
    if (b->irq_enable & ~TM3_IRQ_ALL) fuzz_fail("IRQ_ENABLE 0x%x has undefined bits", b->irq_enable);
    if (b->err_status & ~TM3_ERR_ALL) fuzz_fail("ERR_STATUS 0x%x has undefined bits", b->err_status);
    if ((b->err_status == 0) != (b->err_code == 0))
        fuzz_fail("ERR_STATUS 0x%x with ERR_CODE 0x%x", b->err_status, b->err_code);
    if (!!(b->run_status & TM3_RUN_STATUS_RUNNING) != !!b->running)
        fuzz_fail("RUN_STATUS 0x%x while running is %d", b->run_status, b->running);
    int in_run = 0;
    for (unsigned i = 0; i < TM3_NUM_CHIPS; i++) {
        const struct board_chip *c = &b->chip[i];
        if (c->state >= TM3_CHIP_STATE_COUNT && c->state != KNOWN_BAD_ERROR_STATE)
            fuzz_fail("chip %u in state %u", i, c->state);
        if ((c->state == TM3_CHIP_RUNNING) && !b->running) fuzz_fail("chip %u running outside a run", i);
        if ((c->state == TM3_CHIP_READY || c->state == TM3_CHIP_RUNNING) && c->loaded_role == TM3_ROLE_BLANK)
            fuzz_fail("chip %u in state %u with no role loaded", i, c->state);
        if (c->state == TM3_CHIP_BLANK && c->loaded_role != TM3_ROLE_BLANK)
            fuzz_fail("blank chip %u has role %u loaded", i, c->loaded_role);
        if ((c->state == TM3_CHIP_DEAD) != (c->pid == 0))
            fuzz_fail("chip %u state %u pid %d", i, c->state, (int)c->pid);
        if (c->in_run && (c->run.sync_steps || c->run.sync_waits || c->run.sync_sleeps || c->run.work_ns ||
                          c->run.sync_ns || c->run.cpu_ns || c->run.late))
            fuzz_fail("chip %u's run counters are not 0 while its part of the run goes on", i);
        in_run |= c->in_run;
    }
    if (in_run && !b->running) fuzz_fail("a chip is in a run the board has not");
    for (unsigned w = 0; w < TM3_NUM_WINDOWS; w++) {
        const struct board_window *win = &b->win[w];
        if (!win->mapped) continue;
        if (win->size == 0 || win->size > TM3_WINDOW_MAX_BYTES || win->prot == 0 ||
            (win->prot & ~(TM3_WIN_READ | TM3_WIN_WRITE)))
            fuzz_fail("window %u mapped with size 0x%llx prot 0x%x", w, (unsigned long long)win->size, win->prot);
    }
    if (b->dma_status & TM3_DMA_STATUS_BUSY) {
        if (!(b->dma_ctrl & TM3_DMA_CTRL_START)) fuzz_fail("DMA BUSY but DMA_CTRL 0x%x", b->dma_ctrl);
        if (b->dma_chip >= TM3_NUM_CHIPS) fuzz_fail("DMA BUSY to chip %u", b->dma_chip);
        uint32_t st = b->chip[b->dma_chip].state;
        if (st == TM3_CHIP_RUNNING || st == TM3_CHIP_DEAD)
            fuzz_fail("DMA BUSY to chip %u in state %u", b->dma_chip, st);
        if (b->dma_window >= TM3_NUM_WINDOWS || !b->win[b->dma_window].mapped)
            fuzz_fail("DMA BUSY on window %u, not mapped", b->dma_window);
        const struct board_window *win = &b->win[b->dma_window];
        uint32_t need = (b->dma_ctrl & TM3_DMA_CTRL_TO_HOST) ? TM3_WIN_WRITE : TM3_WIN_READ;
        if (!(win->prot & need))
            fuzz_fail("DMA BUSY on window %u with prot 0x%x, needs 0x%x", b->dma_window, win->prot, need);
        if (!ref_ranges_ok(b->dma_sram_addr, b->dma_len, b->dma_win_offset, win->size))
            fuzz_fail("DMA BUSY out of range: SRAM 0x%x + 0x%x, window 0x%llx of 0x%llx", b->dma_sram_addr, b->dma_len,
                      (unsigned long long)b->dma_win_offset, (unsigned long long)win->size);
        if (b->dma_done_bytes >= b->dma_len)
            fuzz_fail("DMA BUSY with %u of %u bytes done", b->dma_done_bytes, b->dma_len);
    } else if (b->dma_ctrl & TM3_DMA_CTRL_START) {
        fuzz_fail("DMA_CTRL 0x%x reads START while not BUSY", b->dma_ctrl);
    }
}

/* A refused request changed nothing it may not (docs/protocol.md §2 REG_WRITE). */
static void check_unchanged(const struct board *a, const struct board *b, int dma_start, int program_chip)
{
#define SAME(f)                                                                                   \
    do {                                                                                          \
        if (a->f != b->f)                                                                         \
            fuzz_fail("a refused request changed %s: 0x%llx -> 0x%llx", #f, (unsigned long long)a->f, \
                      (unsigned long long)b->f);                                                  \
    } while (0)
    SAME(cycle); SAME(scratch); SAME(irq_status); SAME(irq_enable); SAME(run_status); SAME(run_cycles);
    SAME(dma_chip); SAME(dma_window); SAME(dma_sram_addr); SAME(dma_len); SAME(dma_win_offset);
    SAME(dma_ctrl); SAME(dma_done_bytes); SAME(running); SAME(host.negotiated);
    if (a->trace != b->trace) fuzz_fail("a refused request started or stopped a trace");
    if (!dma_start) SAME(dma_status);
    for (int i = 0; i < (int)TM3_NUM_CHIPS; i++) {
        SAME(chip[i].state); SAME(chip[i].pid); SAME(chip[i].role_reg); SAME(chip[i].loaded_role);
        SAME(chip[i].in_run);
        SAME(chip[i].run.sync_steps); SAME(chip[i].run.sync_waits); SAME(chip[i].run.sync_sleeps);
        SAME(chip[i].run.work_ns); SAME(chip[i].run.sync_ns); SAME(chip[i].run.cpu_ns); SAME(chip[i].run.late);
        for (unsigned k = 0; k < TM3_NUM_PARAMS; k++) SAME(chip[i].params[k]);
        if (i != program_chip) SAME(chip[i].error);
    }
    for (unsigned w = 0; w < TM3_NUM_WINDOWS; w++) {
        SAME(win[w].mapped); SAME(win[w].size); SAME(win[w].prot);
        if (a->win[w].base != b->win[w].base) fuzz_fail("a refused request moved window %u", w);
    }
#undef SAME
}

/* Answer a frame with no checks (for the harness's own read-backs). */
static uint32_t raw_command(struct fuzz_board *fb, const struct tm3_msg_hdr *hdr, const uint8_t *frame,
                            const int *fds, int nfds, uint8_t *out, size_t *outlen)
{
    struct hostlink *h = &fb->b.host;
    memcpy(h->buf, frame, hdr->size);
    h->have = hdr->size;
    h->hdr = *hdr;
    h->nfds = nfds;
    for (int i = 0; i < nfds; i++) h->fds[i] = fds[i];
    uint32_t st = board_command(&fb->b, out, outlen);
    hostlink_next(h); /* closes the descriptors, as after every frame */
    return st;
}

/* Read a register with no checks around it. */
static uint32_t raw_read(struct fuzz_board *fb, uint32_t off, uint32_t width, uint64_t *v)
{
    uint8_t f[TM3_MSG_HDR_BYTES + 8], out[TM3_MSG_MAX_BYTES];
    struct tm3_msg_hdr h = {sizeof f, 0xfff0, TM3_CMD_REG_READ, TM3_MSGF_REQUEST, 0, 0};
    tm3_hdr_encode(f, &h);
    tm3_put_le32(f + 16, off);
    tm3_put_le32(f + 20, width);
    size_t outlen;
    uint32_t st = raw_command(fb, &h, f, NULL, 0, out, &outlen);
    *v = st == TM3_OK && outlen == 8 ? tm3_get_le64(out) : 0;
    return st;
}

/* Checks of one answered frame: q (decoded by the harness), status st. */
static void check_reply(struct fuzz_board *fb, const struct board *before, const struct tm3_msg_hdr *hdr,
                        uint32_t dst, const struct hostlink_req *q, uint32_t st, const uint8_t *out, size_t outlen)
{
    struct board *b = &fb->b;
    if (st >= TM3_E_COUNT || st == TM3_E_INTERNAL || st == TM3_E_FRAME || st == TM3_E_TRUNCATED ||
        st == TM3_E_BOARD_BUSY || st == TM3_E_TIMEOUT)
        fuzz_fail("command %u answered with status %u (%s)", hdr->command, st, tm3_status_name(st));
    if (st != dst && dst != TM3_OK) fuzz_fail("frame checks say %u, the board answered %u", dst, st);
    size_t want_len = 0;
    if (st == TM3_OK && hdr->command == TM3_CMD_VERSION) want_len = sizeof(struct tm3_version);
    if (st == TM3_OK && hdr->command == TM3_CMD_REG_READ) want_len = sizeof(struct tm3_reg_value);
    if (st == TM3_OK && hdr->command == TM3_CMD_CHIP_INFO) want_len = sizeof(struct tm3_chip_info);
    if (st == TM3_OK && hdr->command == TM3_CMD_TRACE) want_len = sizeof(struct tm3_trace_status);
    if (st == TM3_OK && hdr->command == TM3_CMD_CHIP_ERROR) want_len = sizeof(struct tm3_chip_error);
    if (st == TM3_E_VERSION) want_len = sizeof(struct tm3_version);
    if (outlen != want_len)
        fuzz_fail("command %u status %u: reply payload %zu bytes, expected %zu", hdr->command, st, outlen, want_len);
    if (st != TM3_OK) {
        if (!(b->err_status & TM3_ERR_HOST)) fuzz_fail("refused request (%u) did not set ERR_STATUS.HOST", st);
        uint32_t code = before->err_status ? before->err_code : st;
        if (b->err_code != code) fuzz_fail("ERR_CODE 0x%x after refusal %u, expected 0x%x", b->err_code, st, code);
    }
    if (dst != TM3_OK) {
        check_unchanged(before, b, 0, -1);
        return;
    }
    /* The frame passed its checks; reference checks of each command. */
    int dma_start = 0, program_chip = -1;
    switch (q->command) {
    case TM3_CMD_VERSION:
        if (q->u.version.reserved && st != TM3_E_INVAL) fuzz_fail("VERSION with reserved bits: %u", st);
        if (!q->u.version.reserved && st != (q->u.version.major == TM3_PROTO_MAJOR ? TM3_OK : TM3_E_VERSION))
            fuzz_fail("VERSION major %u: %u", q->u.version.major, st);
        if (st == TM3_OK && !b->host.negotiated) fuzz_fail("VERSION accepted, session not negotiated");
        break;
    case TM3_CMD_REG_READ: {
        uint32_t width;
        int a = ref_lookup(q->u.reg_read.offset, &width);
        uint32_t want = a == REF_NONE ? TM3_E_REG_OFFSET : q->u.reg_read.width != width ? TM3_E_REG_WIDTH : TM3_OK;
        if (st != want)
            fuzz_fail("REG_READ 0x%x width %u: %u, the map says %u",
                      q->u.reg_read.offset, q->u.reg_read.width, st, want);
        if (st == TM3_OK) {
            uint64_t v = tm3_get_le64(out);
            if (a == REF_WO && v)
                fuzz_fail("write-only 0x%x reads 0x%llx", q->u.reg_read.offset, (unsigned long long)v);
            if (width == 4 && (v >> 32))
                fuzz_fail("4-byte 0x%x reads 0x%llx", q->u.reg_read.offset, (unsigned long long)v);
        }
        break;
    }
    case TM3_CMD_REG_WRITE: {
        uint32_t off = q->u.reg_write.offset, width;
        uint64_t v = q->u.reg_write.value;
        int a = ref_lookup(off, &width);
        uint32_t want = a == REF_NONE ? TM3_E_REG_OFFSET : q->u.reg_write.width != width ? TM3_E_REG_WIDTH
                      : a == REF_RO ? TM3_E_REG_ACCESS : (width == 4 && (v >> 32)) ? TM3_E_INVAL : TM3_OK;
        if (want != TM3_OK && st != want)
            fuzz_fail("REG_WRITE 0x%x width %u value 0x%llx: %u, the map says %u", off, q->u.reg_write.width,
                      (unsigned long long)v, st, want);
        if (want != TM3_OK) break;
        if (st == TM3_E_REG_OFFSET || st == TM3_E_REG_WIDTH || st == TM3_E_REG_ACCESS)
            fuzz_fail("REG_WRITE 0x%x width %u: %u, the map has the register", off, width, st);
        dma_start = off == TM3_REG_DMA_CTRL && (v & TM3_DMA_CTRL_START) && !(v & ~TM3_DMA_CTRL_MASK) &&
                    !(before->dma_status & TM3_DMA_STATUS_BUSY);
        if (off >= TM3_REG_CHIP_BASE && (off - TM3_REG_CHIP_BASE) % TM3_REG_CHIP_STRIDE == TM3_CHIP_CTRL &&
            v == TM3_CHIP_CTRL_PROGRAM)
            program_chip = (int)((off - TM3_REG_CHIP_BASE) / TM3_REG_CHIP_STRIDE);
        if (off == TM3_REG_SYNC_QUANTUM) { /* 0 .. MAX, not during a run; what is written reads back */
            uint32_t qwant = v > TM3_SYNC_QUANTUM_MAX ? TM3_E_INVAL : before->running ? TM3_E_RUN_BUSY : TM3_OK;
            uint64_t rb;
            if (st != qwant)
                fuzz_fail("SYNC_QUANTUM = %llu (running %d): %u, expected %u", (unsigned long long)v, before->running,
                          st, qwant);
            if (st == TM3_OK && (raw_read(fb, off, 4, &rb) != TM3_OK || rb != v))
                fuzz_fail("SYNC_QUANTUM written %llu reads back %llu", (unsigned long long)v, (unsigned long long)rb);
        }
        if (off == TM3_REG_UNTIMED) { /* 0 or 1, not during a run; what is written reads back */
            uint32_t uwant = v > 1 ? TM3_E_INVAL : before->running ? TM3_E_RUN_BUSY : TM3_OK;
            uint64_t rb;
            if (st != uwant)
                fuzz_fail("UNTIMED = %llu (running %d): %u, expected %u", (unsigned long long)v, before->running, st,
                          uwant);
            if (st == TM3_OK && (raw_read(fb, off, 4, &rb) != TM3_OK || rb != v))
                fuzz_fail("UNTIMED written %llu reads back %llu", (unsigned long long)v, (unsigned long long)rb);
        }
        if (st != TM3_OK) break;
        if (ref_plain_rw(off)) {
            uint64_t rb;
            if (raw_read(fb, off, width, &rb) != TM3_OK || rb != v)
                fuzz_fail("0x%x written 0x%llx reads back 0x%llx", off, (unsigned long long)v, (unsigned long long)rb);
        }
        if (off == TM3_REG_IRQ_STATUS && b->irq_status != (before->irq_status & ~(uint32_t)v))
            fuzz_fail("IRQ_STATUS 0x%x W1C 0x%llx gave 0x%x", before->irq_status, (unsigned long long)v, b->irq_status);
        if (off == TM3_REG_ERR_STATUS && b->err_status != (before->err_status & ~(uint32_t)v))
            fuzz_fail("ERR_STATUS 0x%x W1C 0x%llx gave 0x%x", before->err_status, (unsigned long long)v, b->err_status);
        if (off == TM3_REG_RUN_CTRL && v == TM3_RUN_START && !b->running) fuzz_fail("RUN START accepted, no run");
        if (off == TM3_REG_RUN_CTRL && v == TM3_RUN_ABORT && before->running &&
            (b->running || !(b->run_status & TM3_RUN_STATUS_ABORTED) || !(b->irq_status & TM3_IRQ_RUN_DONE)))
            fuzz_fail("ABORT answered with run_status 0x%x running %d", b->run_status, b->running);
        if (program_chip >= 0) {
            const struct board_chip *c = &b->chip[program_chip];
            if (c->state != TM3_CHIP_READY || c->loaded_role != c->role_reg || c->error)
                fuzz_fail("PROGRAM of chip %d accepted: state %u role %u/%u error %u", program_chip, c->state,
                          c->loaded_role, c->role_reg, c->error);
        }
        if (dma_start && !(b->dma_status & TM3_DMA_STATUS_BUSY)) fuzz_fail("DMA start accepted, not BUSY");
        break;
    }
    case TM3_CMD_WINDOW_MAP: {
        const struct tm3_window_map *m = &q->u.window_map;
        if (st == TM3_OK && (m->index >= TM3_NUM_WINDOWS || !b->win[m->index].mapped ||
                             b->win[m->index].size != m->size || b->win[m->index].prot != m->prot))
            fuzz_fail("WINDOW_MAP %u size 0x%llx prot 0x%x accepted, window not as asked", m->index,
                      (unsigned long long)m->size, m->prot);
        break;
    }
    case TM3_CMD_WINDOW_UNMAP:
        if (st == TM3_OK && b->win[q->u.window_unmap.index].mapped) fuzz_fail("WINDOW_UNMAP accepted, still mapped");
        break;
    case TM3_CMD_CHIP_INFO: {
        if (st != TM3_OK) break;
        struct tm3_chip_info ci;
        memcpy(&ci, out, sizeof ci);
        const struct board_chip *c = &b->chip[q->u.chip_info.chip];
        if (ci.chip != q->u.chip_info.chip || ci.state != c->state || ci.role != c->loaded_role ||
            ci.pid != (uint32_t)c->pid || ci.sram_bytes != TM3_SRAM_BYTES || ci.reserved)
            fuzz_fail("CHIP_INFO of chip %u disagrees with the registers", ci.chip);
        break;
    }
    case TM3_CMD_CHIP_ERROR: { /* the reply's form (docs/protocol.md §2 CHIP_ERROR) */
        if (st != TM3_OK) break;
        struct tm3_chip_error ce;
        memcpy(&ce, out, sizeof ce);
        const struct board_chip *c = &b->chip[q->u.chip_info.chip];
        if (ce.chip != q->u.chip_info.chip || ce.error != c->error || ce.reserved ||
            ce.length >= TM3_CHIP_ERROR_TEXT_BYTES)
            fuzz_fail("CHIP_ERROR of chip %u: error %u length %u reserved %u", ce.chip, ce.error, ce.length,
                      ce.reserved);
        for (uint32_t k = 0; k < TM3_CHIP_ERROR_TEXT_BYTES; k++)
            if (k < ce.length ? (ce.text[k] < 0x20 || ce.text[k] > 0x7e) : ce.text[k] != 0)
                fuzz_fail("CHIP_ERROR of chip %u: text byte %u is 0x%02x (length %u)", ce.chip, k,
                          (unsigned char)ce.text[k], ce.length);
        break;
    }
    }
    if (st != TM3_OK) check_unchanged(before, b, dma_start, program_chip);
}

/* One DMA step; a transfer it completes moved the right bytes. */
static void dma_step_checked(struct fuzz_board *fb)
{
    struct board *b = &fb->b;
    if (!(b->dma_status & TM3_DMA_STATUS_BUSY)) return;
    uint64_t cycle = b->cycle;
    uint32_t irq = b->irq_status;
    board_dma_step(b);
    fb->touched = 1;
    if (b->dma_status & TM3_DMA_STATUS_BUSY) return;
    if (b->dma_status != TM3_DMA_STATUS_DONE) fuzz_fail("transfer ended with DMA_STATUS 0x%x", b->dma_status);
    if (b->dma_done_bytes != b->dma_len) fuzz_fail("transfer done after %u of %u bytes", b->dma_done_bytes, b->dma_len);
    if (b->cycle != cycle + (b->dma_len + 3ull) / 4)
        fuzz_fail("transfer of %u bytes advanced CYCLE by %llu", b->dma_len, (unsigned long long)(b->cycle - cycle));
    if ((b->dma_ctrl & TM3_DMA_CTRL_IRQ) && !(b->irq_status & TM3_IRQ_DMA_DONE)) fuzz_fail("DMA_DONE not raised");
    if (!(b->dma_ctrl & TM3_DMA_CTRL_IRQ) && b->irq_status != irq)
        fuzz_fail("transfer without IRQ raised 0x%x", b->irq_status);
    const uint8_t *s = b->chip[b->dma_chip].sram.base + b->dma_sram_addr;
    const uint8_t *w = b->win[b->dma_window].base + b->dma_win_offset;
    if (memcmp(s, w, b->dma_len) != 0) fuzz_fail("transfer of %u bytes: SRAM and window differ", b->dma_len);
}

uint32_t fuzz_board_frame(struct fuzz_board *fb, const struct tm3_msg_hdr *hdr, const uint8_t *frame,
                          const int *fds, int nfds, uint8_t *out, size_t *outlen)
{
    struct board before = fb->b;
    struct hostlink_req q;
    uint32_t dst = hostlink_decode(hdr, frame + TM3_MSG_HDR_BYTES, hdr->size - TM3_MSG_HDR_BYTES,
                                   fb->b.host.negotiated, &q);
    uint32_t st = raw_command(fb, hdr, frame, fds, nfds, out, outlen);
    check_reply(fb, &before, hdr, dst, &q, st, out, *outlen);
    check_state(fb);
    dma_step_checked(fb);
    check_state(fb);
    return st;
}

uint32_t fuzz_board_request(struct fuzz_board *fb, uint16_t id, uint16_t command, const void *payload,
                            size_t len, uint8_t *out, size_t *outlen)
{
    uint8_t f[TM3_MSG_MAX_BYTES];
    if (len > sizeof f - TM3_MSG_HDR_BYTES) fuzz_fail("request payload of %zu bytes", len);
    struct tm3_msg_hdr h = {(uint32_t)(TM3_MSG_HDR_BYTES + len), id, command, TM3_MSGF_REQUEST, 0, 0};
    tm3_hdr_encode(f, &h);
    if (len) memcpy(f + TM3_MSG_HDR_BYTES, payload, len);
    return fuzz_board_frame(fb, &h, f, NULL, 0, out, outlen);
}

uint32_t fuzz_board_write(struct fuzz_board *fb, uint32_t offset, uint64_t value)
{
    uint32_t width;
    if (ref_lookup(offset, &width) == REF_NONE) width = 4;
    uint8_t p[16], out[TM3_MSG_MAX_BYTES];
    tm3_put_le32(p, offset);
    tm3_put_le32(p + 4, width);
    tm3_put_le64(p + 8, value);
    size_t outlen;
    return fuzz_board_request(fb, 1, TM3_CMD_REG_WRITE, p, sizeof p, out, &outlen);
}

uint32_t fuzz_board_read(struct fuzz_board *fb, uint32_t offset, uint64_t *value)
{
    uint32_t width;
    if (ref_lookup(offset, &width) == REF_NONE) width = 4;
    uint8_t p[8], out[TM3_MSG_MAX_BYTES];
    tm3_put_le32(p, offset);
    tm3_put_le32(p + 4, width);
    size_t outlen;
    uint32_t st = fuzz_board_request(fb, 2, TM3_CMD_REG_READ, p, sizeof p, out, &outlen);
    *value = st == TM3_OK ? tm3_get_le64(out) : 0;
    return st;
}

void fuzz_board_end(struct fuzz_board *fb)
{
    struct board *b = &fb->b;
    board_host_gone(b);
    if (b->running || b->irq_enable || (b->dma_status & TM3_DMA_STATUS_BUSY))
        fuzz_fail("after the host left: running %d IRQ_ENABLE 0x%x DMA_STATUS 0x%x", b->running, b->irq_enable,
                  b->dma_status);
    for (unsigned w = 0; w < TM3_NUM_WINDOWS; w++)
        if (b->win[w].mapped) fuzz_fail("window %u still mapped after the host left", w);
    if (b->trace) fuzz_fail("a trace is still on after the host left");
    check_state(fb);
    /* Every memfd as it was: the trace sink empty, the transfers' pages given back
     * (or they pile up input after input), offsets at 0. */
    int fl = FALLOC_FL_PUNCH_HOLE | FALLOC_FL_KEEP_SIZE;
    if (fb->touched) {
        fallocate(fd_page, fl, 0, 4096);
        fallocate(fd_sram, fl, 0, TM3_SRAM_BYTES + 4096);
        fallocate(fd_huge, fl, 0, (off_t)TM3_WINDOW_MAX_BYTES);
    }
    if (ftruncate(fd_sink, 0) != 0) fuzz_fail("cannot empty the trace sink");
    lseek(fd_sink, 0, SEEK_SET);
}
