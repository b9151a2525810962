/*
 * conformance.c - protocol v1 conformance suite for TM3a boards (tm3-conformance).
 *
 * Judges any program that claims to be a TM3a board speaking the host link protocol
 * v1 of docs/protocol.md: it connects to the board's UNIX stream socket as an
 * ordinary host, with its own minimal client (framing, SCM_RIGHTS windows, IRQ
 * events), and checks the spec's exact status codes, register map, DMA engine,
 * chip control and runs.  It is written against the spec, never against a board's
 * code.  On a freshly started board the first case checks every reset value; on a
 * board that served other hosts it says so, puts the board in a known state first
 * (chips RESET, settable registers written back, errors and interrupts cleared) and
 * judges the reset values of only the registers a host cannot put back.  Later
 * cases change state and each opens its own connection.  Every read has a timeout, every board reply is validated before
 * use, so a broken board yields FAIL lines, never a hang or a crash.
 * Usage: tm3-conformance --board SOCKET|usb[:VID:PID] [-v] [--only NAME] [--list]
 *                        [--idle-timeout S] [--frame-timeout S] [--board-pid PID]
 * (over USB the stream goes through tests/conf_usb.c, and the cases that test fds
 * run the USB binding's counterparts, usbcase_*)
 */
#include "tm3_proto.h"
#include "tm3_usb.h"
#include "conf_usb.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <time.h>
#include <unistd.h>

#define IO_TIMEOUT_MS 5000    /* longest wait for any single frame */
#define DMA_TIMEOUT_MS 20000  /* longest wait for a transfer to finish */
#define RUN_TIMEOUT_MS 30000  /* longest wait for a run to finish */
#define RETRY_MS 5000         /* how long to retry a connection refused as busy */
#define MIB2 0x200000u        /* SRAM bytes per chip (spec §3, CHIP_SRAM_SIZE) */
#define BYTE_X UINT64_C(0x0101010101010101)

static const char *g_board;
static int g_verbose;
static int g_fresh = 1;               /* the board had no other host before the suite (main) */
static int g_idle_ms, g_frame_ms;     /* the board's timeouts, when the user names them */
static int g_frame_zero;              /* --frame-timeout 0: the board has none */
static pid_t g_board_pid;             /* --board-pid: the board's process, where no socket peer names it (USB) */
static uint32_t g_features;           /* the features of the board's last VERSION reply */
static char g_msg[2048]; /* why the current case failed */

/* ---- failure messages --------------------------------------------------- */

/* Record the first failure reason of a case; always returns -1. */
static int failf(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int failf(const char *fmt, ...)
{
    if (g_msg[0]) return -1;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(g_msg, sizeof g_msg, fmt, ap);
    va_end(ap);
    return -1;
}

/* Prefix the recorded failure with the request that caused it; returns -1. */
static int failctx(const char *what)
{
    char tmp[sizeof g_msg];
    size_t n = strlen(what);
    if (n > sizeof tmp / 2) n = sizeof tmp / 2;
    memcpy(tmp, what, n);
    memcpy(tmp + n, ": ", 2);
    const char *rest = g_msg[0] ? g_msg : "failed";
    size_t m = strlen(rest);
    if (m > sizeof tmp - n - 3) m = sizeof tmp - n - 3;
    memcpy(tmp + n + 2, rest, m);
    tmp[n + 2 + m] = 0;
    memcpy(g_msg, tmp, sizeof g_msg);
    return -1;
}

#define TRY(x) do { if ((x) < 0) return -1; } while (0)
#define COUNT_OF(a) (sizeof (a) / sizeof (a)[0])

static void vlog(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static void vlog(const char *fmt, ...)
{
    if (!g_verbose) return;
    va_list ap;
    va_start(ap, fmt);
    fputs("    ", stdout);
    vprintf(fmt, ap);
    fputc('\n', stdout);
    va_end(ap);
}

static const char *const st_names[] = {
    "OK", "E_FRAME", "E_TRUNCATED", "E_NO_CMD", "E_LEN", "E_VERSION",
    "E_NOT_NEGOTIATED", "E_REG_OFFSET", "E_REG_WIDTH", "E_REG_ACCESS", "E_INVAL",
    "E_WINDOW", "E_DMA_BUSY", "E_DMA_RANGE", "E_CHIP", "E_CHIP_BUSY", "E_CHIP_DEAD",
    "E_ROLE", "E_RUN_BUSY", "E_NO_CHIPS", "E_FLAGS", "E_BOARD_BUSY", "E_INTERNAL", "E_TRACE",
    "E_TIMEOUT",
};
_Static_assert(COUNT_OF(st_names) == TM3_E_COUNT, "status names");

/* "E_WINDOW(11)"; a few rotating buffers so one message can hold several. */
static const char *stname(uint32_t s)
{
    static char buf[8][32];
    static int k;
    char *b = buf[k++ & 7];
    snprintf(b, 32, "%s(%u)", s < TM3_E_COUNT ? st_names[s] : "?", s);
    return b;
}

static long long now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

static void sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    nanosleep(&ts, NULL);
}

/* ---- the register map of spec §3 ------------------------------------------ */

enum acc { RO, RW, W1C, WO };
enum rst { R_EXACT, R_PID };
struct reg {
    char name[24];
    uint32_t off, width;
    enum acc acc;
    enum rst rst;
    uint64_t reset;
};
static struct reg g_regs[96];
static int g_nregs;

static void add_reg(const char *name, uint32_t off, uint32_t width, enum acc acc,
                    uint64_t reset, enum rst rst)
{
    struct reg *r = &g_regs[g_nregs++];
    snprintf(r->name, sizeof r->name, "%s", name);
    r->off = off; r->width = width; r->acc = acc; r->reset = reset; r->rst = rst;
}

/* Offsets of the per-chip registers (spec §3), relative to 0x200 + 0x40*i. */
enum { C_ROLE = 0x00, C_CTRL = 0x04, C_STATE = 0x08, C_ERROR = 0x0c, C_PID = 0x10,
       C_SRAM_SIZE = 0x14, C_LOADED_ROLE = 0x18, C_PARAM = 0x20 };
static uint32_t creg(uint32_t chip, uint32_t r) { return 0x200 + 0x40 * chip + r; }

/* Register offsets as the spec table writes them (deliberately literal). */
enum { R_ID = 0x000, R_VERSION = 0x004, R_CAPS = 0x008, R_CLOCK = 0x00c,
       R_CYCLE = 0x010, R_SCRATCH = 0x018, R_IRQ_STATUS = 0x020, R_IRQ_ENABLE = 0x024,
       R_ERR_STATUS = 0x028, R_ERR_CODE = 0x02c, R_RUN_CTRL = 0x030,
       R_RUN_STATUS = 0x034, R_RUN_CYCLES = 0x038, R_DMA_CHIP = 0x100,
       R_DMA_WINDOW = 0x104, R_DMA_SRAM = 0x108, R_DMA_LEN = 0x10c,
       R_DMA_WOFF = 0x110, R_DMA_CTRL = 0x118, R_DMA_STATUS = 0x11c,
       R_DMA_DONE_BYTES = 0x120 };
/* Optional registers (a feature bit of the VERSION reply says the board has them). */
enum { R_LINK_LATENCY = 0x040 /* TM3_FEAT_LINK_LATENCY */, R_SYNC_QUANTUM = 0x044 /* TM3_FEAT_QUANTUM */,
       R_UNTIMED = 0x048 /* TM3_FEAT_UNTIMED */ };
/* The run counters (TM3_FEAT_RUN_STATS): 8-byte RO registers in a second per-chip
 * block at 0x300 + 0x40*i, offsets relative to it. */
enum { R_CHIP_RUN = 0x300, CR_SYNC_STEPS = 0x00, CR_SYNC_WAITS = 0x08, CR_SYNC_SLEEPS = 0x10,
       CR_RUN_WORK_NS = 0x18, CR_RUN_SYNC_NS = 0x20, CR_RUN_CPU_NS = 0x28, CR_COUNT = 6,
       CR_RUN_LATE = 0x30 /* apart from the six: TM3_FEAT_QUANTUM */ };
static const char *const cr_names[CR_COUNT] = {"SYNC_STEPS", "SYNC_WAITS", "SYNC_SLEEPS",
                                               "RUN_WORK_NS", "RUN_SYNC_NS", "RUN_CPU_NS"};
static uint32_t crreg(uint32_t chip, uint32_t r) { return R_CHIP_RUN + 0x40 * chip + r; }

static void build_regs(void)
{
    add_reg("ID", R_ID, 4, RO, 0x544d3361, R_EXACT);
    add_reg("VERSION", R_VERSION, 4, RO, 0x00010000, R_EXACT);
    add_reg("CAPS", R_CAPS, 4, RO, 0x00081504, R_EXACT);
    add_reg("CLOCK_HZ", R_CLOCK, 4, RO, 50000000, R_EXACT);
    add_reg("CYCLE", R_CYCLE, 8, RO, 0, R_EXACT);
    add_reg("SCRATCH", R_SCRATCH, 4, RW, 0, R_EXACT);
    add_reg("IRQ_STATUS", R_IRQ_STATUS, 4, W1C, 0, R_EXACT);
    add_reg("IRQ_ENABLE", R_IRQ_ENABLE, 4, RW, 0, R_EXACT);
    add_reg("ERR_STATUS", R_ERR_STATUS, 4, W1C, 0, R_EXACT);
    add_reg("ERR_CODE", R_ERR_CODE, 4, RO, 0, R_EXACT);
    add_reg("RUN_CTRL", R_RUN_CTRL, 4, WO, 0, R_EXACT);
    add_reg("RUN_STATUS", R_RUN_STATUS, 4, RO, 0, R_EXACT);
    add_reg("RUN_CYCLES", R_RUN_CYCLES, 8, RO, 0, R_EXACT);
    add_reg("DMA_CHIP", R_DMA_CHIP, 4, RW, 0, R_EXACT);
    add_reg("DMA_WINDOW", R_DMA_WINDOW, 4, RW, 0, R_EXACT);
    add_reg("DMA_SRAM_ADDR", R_DMA_SRAM, 4, RW, 0, R_EXACT);
    add_reg("DMA_LEN", R_DMA_LEN, 4, RW, 0, R_EXACT);
    add_reg("DMA_WIN_OFFSET", R_DMA_WOFF, 8, RW, 0, R_EXACT);
    add_reg("DMA_CTRL", R_DMA_CTRL, 4, RW, 0, R_EXACT);
    add_reg("DMA_STATUS", R_DMA_STATUS, 4, RO, 0, R_EXACT);
    add_reg("DMA_DONE_BYTES", R_DMA_DONE_BYTES, 4, RO, 0, R_EXACT);
    for (uint32_t i = 0; i < 4; i++) {
        char n[24];
        snprintf(n, sizeof n, "CHIP%u_ROLE", i);        add_reg(n, creg(i, C_ROLE), 4, RW, 0, R_EXACT);
        snprintf(n, sizeof n, "CHIP%u_CTRL", i);        add_reg(n, creg(i, C_CTRL), 4, WO, 0, R_EXACT);
        snprintf(n, sizeof n, "CHIP%u_STATE", i);       add_reg(n, creg(i, C_STATE), 4, RO, 0, R_EXACT);
        snprintf(n, sizeof n, "CHIP%u_ERROR", i);       add_reg(n, creg(i, C_ERROR), 4, RO, 0, R_EXACT);
        snprintf(n, sizeof n, "CHIP%u_PID", i);         add_reg(n, creg(i, C_PID), 4, RO, 0, R_PID);
        snprintf(n, sizeof n, "CHIP%u_SRAM_SIZE", i);   add_reg(n, creg(i, C_SRAM_SIZE), 4, RO, MIB2, R_EXACT);
        snprintf(n, sizeof n, "CHIP%u_LOADED_ROLE", i); add_reg(n, creg(i, C_LOADED_ROLE), 4, RO, 0, R_EXACT);
        for (uint32_t p = 0; p < 8; p++) {
            snprintf(n, sizeof n, "CHIP%u_PARAM%u", i, p);
            add_reg(n, creg(i, C_PARAM + 4 * p), 4, RW, 0, R_EXACT);
        }
    }
}

static const struct reg *find_reg(uint32_t off)
{
    for (int i = 0; i < g_nregs; i++)
        if (g_regs[i].off == off) return &g_regs[i];
    return NULL;
}

static uint32_t reg_width(uint32_t off)
{
    const struct reg *r = find_reg(off);
    return r ? r->width : 4;
}

/* "DMA_LEN(0x10c)" or "0x01c" for offsets that name no register. */
static const char *rname(uint32_t off)
{
    static char buf[8][40];
    static int k;
    char *b = buf[k++ & 7];
    const struct reg *r = find_reg(off);
    if (r) snprintf(b, 40, "%s(0x%03x)", r->name, off);
    else if (off == R_LINK_LATENCY) snprintf(b, 40, "LINK_LATENCY(0x%03x)", off);
    else if (off == R_SYNC_QUANTUM) snprintf(b, 40, "SYNC_QUANTUM(0x%03x)", off);
    else if (off == R_UNTIMED) snprintf(b, 40, "UNTIMED(0x%03x)", off);
    else if (off >= R_CHIP_RUN && off < R_CHIP_RUN + 4 * 0x40 && (off - R_CHIP_RUN) % 0x40 == 0x38)
        snprintf(b, 40, "CHIP%u_RUN_PROGRESS(0x%03x)", (off - R_CHIP_RUN) / 0x40, off);
    else if (off >= R_CHIP_RUN && off < R_CHIP_RUN + 4 * 0x40 && (off - R_CHIP_RUN) % 0x40 == CR_RUN_LATE)
        snprintf(b, 40, "CHIP%u_RUN_LATE(0x%03x)", (off - R_CHIP_RUN) / 0x40, off);
    else if (off >= R_CHIP_RUN && off < R_CHIP_RUN + 4 * 0x40 && off % 8 == 0 && (off - R_CHIP_RUN) % 0x40 / 8 < CR_COUNT)
        snprintf(b, 40, "CHIP%u_%s(0x%03x)", (off - R_CHIP_RUN) / 0x40, cr_names[(off - R_CHIP_RUN) % 0x40 / 8], off);
    else snprintf(b, 40, "0x%03x", off);
    return b;
}

/* --list-registers: the register map as this suite knows it, one line per register:
 * name, offset, width, access, reset ("pid": the chip's process id) and the feature
 * bit that makes it optional (0: always) - the mandatory ones of build_regs, then
 * the optional ones the cases check.  tests/test_regs.c compares it with the board's
 * table. */
static void print_registers(void)
{
    static const char *const acc_names[] = {"RO", "RW", "W1C", "WO"};
    for (int i = 0; i < g_nregs; i++) {
        const struct reg *r = &g_regs[i];
        if (r->rst == R_PID) printf("%s 0x%03x %u %s pid 0x0\n", r->name, r->off, r->width, acc_names[r->acc]);
        else printf("%s 0x%03x %u %s 0x%" PRIx64 " 0x0\n", r->name, r->off, r->width, acc_names[r->acc], r->reset);
    }
    printf("LINK_LATENCY 0x%03x 4 RW 0x4 0x%x\n", R_LINK_LATENCY, TM3_FEAT_LINK_LATENCY);
    printf("SYNC_QUANTUM 0x%03x 4 RW 0x0 0x%x\n", R_SYNC_QUANTUM, TM3_FEAT_QUANTUM);
    printf("UNTIMED 0x%03x 4 RW 0x0 0x%x\n", R_UNTIMED, TM3_FEAT_UNTIMED);
    for (uint32_t i = 0; i < 4; i++) {
        for (uint32_t k = 0; k < CR_COUNT; k++)
            printf("CHIP%u_%s 0x%03x 8 RO 0x0 0x%x\n", i, cr_names[k], crreg(i, 8 * k), TM3_FEAT_RUN_STATS);
        printf("CHIP%u_RUN_LATE 0x%03x 8 RO 0x0 0x%x\n", i, crreg(i, CR_RUN_LATE), TM3_FEAT_QUANTUM);
        printf("CHIP%u_RUN_PROGRESS 0x%03x 8 RO 0x0 0x%x\n", i, crreg(i, 0x38), TM3_FEAT_RUN_PROGRESS);
    }
}

/* ---- connection and framing ------------------------------------------------ */

#define MAX_EVENTS 256
struct event { uint32_t irq_status; uint64_t cycle; };
struct conn {
    int fd;
    struct conf_usb *usb; /* over USB: the session, for the binding's own requests (§10) */
    uint16_t next_id;
    struct event ev[MAX_EVENTS];
    int nev;
};
struct frame {
    struct tm3_msg_hdr h;
    uint32_t plen;
    uint8_t pl[TM3_MSG_MAX_BYTES];
};

/* Read exactly n bytes by deadline.  Returns bytes read before EOF (n when
 * complete), -1 on timeout, -2 on another error. */
static ssize_t read_full(int fd, uint8_t *buf, size_t n, long long deadline)
{
    size_t got = 0;
    while (got < n) {
        long long left = deadline - now_ms();
        if (left <= 0) return -1;
        struct pollfd p = {fd, POLLIN, 0};
        int pr = poll(&p, 1, (int)left);
        if (pr < 0 && errno == EINTR) continue;
        if (pr < 0) return -2;
        if (pr == 0) return -1;
        ssize_t r = read(fd, buf + got, n - got);
        if (r < 0 && (errno == EINTR || errno == EAGAIN)) continue;
        if (r < 0 && errno == ECONNRESET) return -3; /* spec §1: the board ends streams cleanly */
        if (r < 0) return -2;
        if (r == 0) return (ssize_t)got;
        got += (size_t)r;
    }
    return (ssize_t)got;
}

/* Read one board frame; 1 frame, 0 clean EOF, -1 failure (recorded). */
static int read_frame(struct conn *c, struct frame *f, int timeout_ms)
{
    uint8_t hb[TM3_MSG_HDR_BYTES];
    long long dl = now_ms() + timeout_ms;
    if (c->fd < 0) return failf("no connection");
    ssize_t n = read_full(c->fd, hb, sizeof hb, dl);
    if (n == 0) return 0;
    if (n == -1) return failf("no frame from the board within %d ms", timeout_ms);
    if (n == -3) return failf("the board reset the connection (ECONNRESET) instead of ending it cleanly");
    if (n < 0) return failf("read: %s", strerror(errno));
    if (n < (ssize_t)sizeof hb)
        return failf("board closed the connection inside a frame header (%zd bytes)", n);
    tm3_hdr_decode(hb, &f->h);
    if (f->h.size < TM3_MSG_HDR_BYTES || f->h.size > TM3_MSG_MAX_BYTES)
        return failf("board sent a frame of size %u (allowed 16..4096)", f->h.size);
    f->plen = f->h.size - TM3_MSG_HDR_BYTES;
    n = read_full(c->fd, f->pl, f->plen, dl);
    if (n != (ssize_t)f->plen)
        return failf("board frame (size %u) incomplete: %s", f->h.size,
                     n == -1 ? "timeout" : n == -3 ? "connection reset" : "connection ended");
    uint16_t type = f->h.flags & TM3_MSGF_TYPE_MASK;
    vlog("<- id %u cmd %u type %u status %s size %u", f->h.id, f->h.command, type,
         stname(f->h.status), f->h.size);
    if ((f->h.flags & ~TM3_MSGF_TYPE_MASK) || f->h.reserved)
        return failf("board frame has flags 0x%x reserved 0x%x (must be 0 beyond the type)",
                     f->h.flags, f->h.reserved);
    if (type != TM3_MSGF_REPLY && type != TM3_MSGF_EVENT)
        return failf("board frame has type %u (neither reply nor event)", type);
    return 1;
}

/* Validate an event frame and queue it. */
static int take_event(struct conn *c, const struct frame *f)
{
    if (f->h.command != TM3_CMD_IRQ || f->h.id != 0 || f->h.status != 0 || f->plen != 16)
        return failf("malformed event frame: command %u id %u status %u payload %u bytes "
                     "(want IRQ, id 0, status 0, 16 bytes)", f->h.command, f->h.id,
                     f->h.status, f->plen);
    struct event e = {tm3_get_le32(f->pl), tm3_get_le64(f->pl + 8)};
    vlog("   event irq_status 0x%x cycle %" PRIu64, e.irq_status, e.cycle);
    if (c->nev == MAX_EVENTS) {
        memmove(c->ev, c->ev + 1, sizeof c->ev[0] * (MAX_EVENTS - 1));
        c->nev--;
    }
    c->ev[c->nev++] = e;
    return 0;
}

/* Next reply frame, queueing any events that come before it. */
static int next_reply(struct conn *c, struct frame *f, int timeout_ms)
{
    long long dl = now_ms() + timeout_ms;
    for (;;) {
        long long left = dl - now_ms();
        if (left <= 0) return failf("no reply from the board within %d ms (only events)", timeout_ms);
        int r = read_frame(c, f, (int)left);
        if (r < 0) return -1;
        if (r == 0) return failf("board closed the connection instead of replying");
        if ((f->h.flags & TM3_MSGF_TYPE_MASK) == TM3_MSGF_EVENT) {
            TRY(take_event(c, f));
            continue;
        }
        return 0;
    }
}

/* Write a whole buffer, the optional fd riding on the first byte (SCM_RIGHTS). */
static int send_bytes(struct conn *c, const uint8_t *buf, size_t len, int fd)
{
    size_t off = 0;
    int first = 1;
    while (off < len || first) {
        struct iovec iov = {(void *)(buf + off), len - off};
        union { char b[CMSG_SPACE(sizeof(int))]; struct cmsghdr align; } ctl;
        struct msghdr m = {0};
        m.msg_iov = &iov;
        m.msg_iovlen = 1;
        if (first && fd >= 0) {
            memset(&ctl, 0, sizeof ctl);
            m.msg_control = ctl.b;
            m.msg_controllen = sizeof ctl.b;
            struct cmsghdr *cm = CMSG_FIRSTHDR(&m);
            cm->cmsg_level = SOL_SOCKET;
            cm->cmsg_type = SCM_RIGHTS;
            cm->cmsg_len = CMSG_LEN(sizeof(int));
            memcpy(CMSG_DATA(cm), &fd, sizeof fd);
        }
        ssize_t n = sendmsg(c->fd, &m, MSG_NOSIGNAL);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) return failf("send: %s", strerror(errno));
        off += (size_t)n;
        first = 0;
        if (len == 0) break;
    }
    return 0;
}

/* Encode a frame into buf (header fields as given, size field may lie). */
static size_t frame_encode(uint8_t *buf, uint32_t size, uint16_t id, uint16_t cmd,
                           uint16_t flags, uint16_t rsv, uint32_t status,
                           const uint8_t *pl, size_t plen)
{
    struct tm3_msg_hdr h = {size, id, cmd, flags, rsv, status};
    tm3_hdr_encode(buf, &h);
    if (plen) memcpy(buf + TM3_MSG_HDR_BYTES, pl, plen);
    return TM3_MSG_HDR_BYTES + plen;
}

static uint16_t new_id(struct conn *c)
{
    if (++c->next_id == 0) c->next_id = 1;
    return c->next_id;
}

/* Send a well-formed request; returns its id through *id. */
static int send_req(struct conn *c, uint16_t cmd, const uint8_t *pl, size_t plen, int fd,
                    uint16_t *id)
{
    uint8_t buf[TM3_MSG_MAX_BYTES];
    if (plen > TM3_MSG_MAX_BYTES - TM3_MSG_HDR_BYTES) return failf("payload too big");
    *id = new_id(c);
    size_t n = frame_encode(buf, (uint32_t)(TM3_MSG_HDR_BYTES + plen), *id, cmd,
                            TM3_MSGF_REQUEST, 0, 0, pl, plen);
    vlog("-> id %u cmd %u size %zu%s", *id, cmd, n, fd >= 0 ? " +fd" : "");
    return send_bytes(c, buf, n, fd);
}

/* Check that reply f answers request (id, cmd). */
static int check_echo(const struct frame *f, uint16_t id, uint16_t cmd)
{
    if (f->h.id != id || f->h.command != cmd)
        return failf("reply has id %u command %u, request had id %u command %u (%s)",
                     f->h.id, f->h.command, id, cmd, stname(f->h.status));
    return 0;
}

/* Expected payload length of an OK reply per command (spec §2). */
static uint32_t ok_reply_len(uint16_t cmd)
{
    switch (cmd) {
    case TM3_CMD_VERSION: return 16;
    case TM3_CMD_REG_READ: return 8;
    case TM3_CMD_CHIP_INFO: return 32;
    case TM3_CMD_TRACE: return 48;
    case TM3_CMD_CHIP_ERROR: return 144;
    default: return 0;
    }
}

/* Check a reply's status is `want` and its payload size obeys §1/§2. */
static int check_reply(const char *what, const struct frame *f, uint16_t cmd, uint32_t want)
{
    if (f->h.status != want)
        return failf("%s: expected %s, got %s", what, stname(want), stname(f->h.status));
    uint32_t need = (want == 0 || (cmd == TM3_CMD_VERSION && want == TM3_E_VERSION)) ? ok_reply_len(cmd) : 0;
    if (f->plen != need)
        return failf("%s: reply %s carries %u payload bytes, spec says %u", what,
                     stname(f->h.status), f->plen, need);
    return 0;
}

/* One request, one reply with status `want`. */
static int call(struct conn *c, const char *what, uint16_t cmd, const uint8_t *pl,
                size_t plen, int fd, uint32_t want, struct frame *f)
{
    uint16_t id;
    if (send_req(c, cmd, pl, plen, fd, &id) < 0 || next_reply(c, f, IO_TIMEOUT_MS) < 0 ||
        check_echo(f, id, cmd) < 0)
        return failctx(what);
    return check_reply(what, f, cmd, want);
}

/* ---- payload builders ---------------------------------------------------- */

static size_t pl_version(uint8_t *p, uint16_t major, uint16_t minor, uint32_t max,
                         uint32_t feat, uint32_t rsv)
{
    tm3_put_le16(p, major); tm3_put_le16(p + 2, minor); tm3_put_le32(p + 4, max);
    tm3_put_le32(p + 8, feat); tm3_put_le32(p + 12, rsv);
    return 16;
}
static size_t pl_2x32(uint8_t *p, uint32_t a, uint32_t b)
{
    tm3_put_le32(p, a); tm3_put_le32(p + 4, b);
    return 8;
}
static size_t pl_2x32_64(uint8_t *p, uint32_t a, uint32_t b, uint64_t v)
{
    tm3_put_le32(p, a); tm3_put_le32(p + 4, b); tm3_put_le64(p + 8, v);
    return 16;
}

/* ---- connecting ------------------------------------------------------------ */

static int sock_connect(struct conn *c)
{
    c->usb = NULL;
    if (conf_usb_is_usb(g_board)) { /* the USB binding (§10): a stream carried by conf_usb.c */
        char err[256];
        c->nev = 0;
        c->next_id = 0;
        c->fd = -1;
        c->usb = NULL;
        int rc = conf_usb_connect(g_board, &c->fd, &c->usb, err, sizeof err);
        return rc ? failf("%s", err) : 0;
    }
    struct sockaddr_un sa = {0};
    sa.sun_family = AF_UNIX;
    if (strlen(g_board) >= sizeof sa.sun_path) return failf("socket path too long");
    strcpy(sa.sun_path, g_board);
    c->fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    c->usb = NULL;
    c->nev = 0;
    c->next_id = 0;
    if (c->fd < 0) return failf("socket: %s", strerror(errno));
    if (connect(c->fd, (struct sockaddr *)&sa, sizeof sa) < 0) {
        int e = errno;
        close(c->fd);
        c->fd = -1;
        return failf("connect %s: %s", g_board, strerror(e));
    }
    return 0;
}

static void conn_abort(struct conn *c)
{
    if (c->fd >= 0) close(c->fd);
    c->fd = -1;
    if (c->usb) conf_usb_release(c->usb);
    c->usb = NULL;
}

/* Orderly end: shut down our side and wait until the board closes its side, so
 * the board has seen the disconnect before the next case connects. */
static void conn_close(struct conn *c)
{
    if (c->fd < 0) return;
    shutdown(c->fd, SHUT_WR);
    uint8_t buf[4096];
    long long dl = now_ms() + 2000;
    for (;;) {
        long long left = dl - now_ms();
        struct pollfd p = {c->fd, POLLIN, 0};
        if (left <= 0 || poll(&p, 1, (int)left) <= 0) break;
        ssize_t n = read(c->fd, buf, sizeof buf);
        if (n <= 0) break;
    }
    conn_abort(c);
}

/* Is f the "board busy" frame a second connection receives (spec §1)? */
static int is_busy_frame(const struct frame *f)
{
    return f->h.command == 0 && f->h.id == 0 && f->h.status == TM3_E_BOARD_BUSY;
}

/* Connect without negotiating.  A busy frame arriving at once means the board
 * has not finished with the previous host yet: retry for a while. */
static int open_raw(struct conn *c)
{
    long long dl = now_ms() + RETRY_MS;
    for (;;) {
        g_msg[0] = 0;
        if (sock_connect(c) == 0) {
            struct pollfd p = {c->fd, POLLIN, 0};
            if (poll(&p, 1, 100) == 0) return 0;
            struct frame f;
            int r = read_frame(c, &f, 100);
            conn_abort(c);
            if (r == 1 && !is_busy_frame(&f))
                return failf("board sent an unsolicited frame (command %u, %s) on connect",
                             f.h.command, stname(f.h.status));
            g_msg[0] = 0;
            failf(r == 1 ? "the board kept answering E_BOARD_BUSY although no other host is connected"
                         : "the board closed every connection at once");
            vlog("board busy on connect; retrying");
        }
        if (now_ms() > dl) return failf("could not get the board: %s", g_msg[0] ? g_msg : "busy");
        sleep_ms(20);
    }
}

/* Send VERSION 1 and demand OK with major 1. */
static int negotiate(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    TRY(call(c, "VERSION 1.0", TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1,
             TM3_OK, &f));
    if (tm3_get_le16(f.pl) != 1)
        return failf("VERSION reply has major %u, want 1", tm3_get_le16(f.pl));
    return 0;
}

/* Connect and negotiate, retrying while the board answers "busy". */
static int open_board(struct conn *c)
{
    long long dl = now_ms() + RETRY_MS;
    for (;;) {
        g_msg[0] = 0;
        if (sock_connect(c) == 0) {
            uint8_t pl[16];
            uint16_t id;
            struct frame f;
            /* a send error is not final: the busy frame may be waiting to be read */
            send_req(c, TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, &id);
            g_msg[0] = 0;
            int r = read_frame(c, &f, IO_TIMEOUT_MS);
            if (r < 0) failctx("VERSION 1.0");
            if (r == 1 && !is_busy_frame(&f)) {
                if (check_echo(&f, id, TM3_CMD_VERSION) < 0 ||
                    check_reply("VERSION 1.0", &f, TM3_CMD_VERSION, TM3_OK) < 0) {
                    conn_abort(c);
                    return -1;
                }
                if (tm3_get_le16(f.pl) != 1) {
                    conn_abort(c);
                    return failf("VERSION reply has major %u, want 1", tm3_get_le16(f.pl));
                }
                g_features = tm3_get_le32(f.pl + 8);
                return 0;
            }
            conn_abort(c);
            if (r < 0) return -1;
            failf(r == 0 ? "the board closed every connection without replying to VERSION"
                         : "the board kept answering E_BOARD_BUSY although no other host is connected");
            vlog("board busy or closed on connect; retrying");
        }
        if (now_ms() > dl) return failf("could not get the board: %s", g_msg[0] ? g_msg : "busy");
        sleep_ms(20);
    }
}

/* ---- register helpers --------------------------------------------------------- */

/* REG_READ with explicit width; demands status `want`. */
static int rd_x(struct conn *c, uint32_t off, uint32_t width, uint32_t want, uint64_t *val)
{
    uint8_t pl[8];
    char what[96];
    struct frame f;
    snprintf(what, sizeof what, "REG_READ %s width %u", rname(off), width);
    TRY(call(c, what, TM3_CMD_REG_READ, pl, pl_2x32(pl, off, width), -1, want, &f));
    if (want == TM3_OK) {
        uint64_t v = tm3_get_le64(f.pl);
        if (width == 4 && v >> 32)
            return failf("%s: value 0x%" PRIx64 " not zero-extended", what, v);
        if (val) *val = v;
    }
    return 0;
}

/* REG_WRITE with explicit width; demands status `want`. */
static int wr_x(struct conn *c, uint32_t off, uint32_t width, uint64_t v, uint32_t want)
{
    uint8_t pl[16];
    char what[128];
    struct frame f;
    snprintf(what, sizeof what, "REG_WRITE %s width %u value 0x%" PRIx64, rname(off), width, v);
    return call(c, what, TM3_CMD_REG_WRITE, pl, pl_2x32_64(pl, off, width, v), -1, want, &f);
}

static int rd(struct conn *c, uint32_t off, uint64_t *v) { return rd_x(c, off, reg_width(off), TM3_OK, v); }
static int wr(struct conn *c, uint32_t off, uint64_t v) { return wr_x(c, off, reg_width(off), v, TM3_OK); }
static int wr_st(struct conn *c, uint32_t off, uint64_t v, uint32_t want)
{
    return wr_x(c, off, reg_width(off), v, want);
}

/* Read a register and demand a value. */
static int expect_reg(struct conn *c, uint32_t off, uint64_t want, const char *why)
{
    uint64_t v;
    TRY(rd(c, off, &v));
    if (v != want)
        return failf("%s reads 0x%" PRIx64 ", expected 0x%" PRIx64 "%s%s", rname(off), v, want,
                     why ? " " : "", why ? why : "");
    return 0;
}

/* An offset naming no register (its feature not advertised): a read and a write of
 * width bytes (value v) are E_REG_OFFSET. */
static int reg_absent(struct conn *c, uint32_t off, uint32_t width, uint64_t v)
{
    TRY(rd_x(c, off, width, TM3_E_REG_OFFSET, NULL));
    return wr_x(c, off, width, v, TM3_E_REG_OFFSET);
}

/* Clear every sticky error and check they read 0. */
static int clear_errors(struct conn *c)
{
    TRY(wr(c, R_ERR_STATUS, 0x7));
    TRY(expect_reg(c, R_ERR_STATUS, 0, "after writing 0x7 (W1C)"));
    return expect_reg(c, R_ERR_CODE, 0, "while ERR_STATUS is 0");
}

static int clear_irqs(struct conn *c)
{
    TRY(wr(c, R_IRQ_STATUS, 0xf));
    c->nev = 0;
    return expect_reg(c, R_IRQ_STATUS, 0, "after writing 0xf (W1C)");
}

/* Wait for a queued or arriving event with any bit of mask in irq_status. */
static int wait_event(struct conn *c, uint32_t mask, int timeout_ms, struct event *out)
{
    long long dl = now_ms() + timeout_ms;
    for (;;) {
        for (int i = 0; i < c->nev; i++) {
            if (c->ev[i].irq_status & mask) {
                if (out) *out = c->ev[i];
                memmove(c->ev + i, c->ev + i + 1, sizeof c->ev[0] * (size_t)(c->nev - i - 1));
                c->nev--;
                return 0;
            }
        }
        long long left = dl - now_ms();
        if (left <= 0) return failf("no IRQ event with bits 0x%x within %d ms", mask, timeout_ms);
        struct frame f;
        int r = read_frame(c, &f, (int)left);
        if (r == 0) return failf("connection closed while waiting for an IRQ event");
        if (r < 0) {
            g_msg[0] = 0;
            return failf("no IRQ event with bits 0x%x within %d ms", mask, timeout_ms);
        }
        if ((f.h.flags & TM3_MSGF_TYPE_MASK) != TM3_MSGF_EVENT)
            return failf("unsolicited reply (id %u command %u) while waiting for an event",
                         f.h.id, f.h.command);
        TRY(take_event(c, &f));
    }
}

/* ---- windows and DMA ------------------------------------------------------------- */

struct win { int fd; uint8_t *p; size_t size; };

/* A memfd of `size` bytes, mapped here shared. */
static int win_new(struct win *w, size_t size)
{
    w->fd = memfd_create("tm3-conf-window", MFD_CLOEXEC);
    w->p = NULL;
    w->size = size;
    if (w->fd < 0) return failf("memfd_create: %s", strerror(errno));
    if (ftruncate(w->fd, (off_t)size) < 0) return failf("ftruncate: %s", strerror(errno));
    w->p = mmap(NULL, size, PROT_READ | PROT_WRITE, MAP_SHARED, w->fd, 0);
    if (w->p == MAP_FAILED) {
        w->p = NULL;
        return failf("mmap: %s", strerror(errno));
    }
    return 0;
}

static void win_free(struct win *w)
{
    if (w->p) munmap(w->p, w->size);
    if (w->fd >= 0) close(w->fd);
    w->p = NULL;
    w->fd = -1;
}

static int map_x(struct conn *c, uint32_t idx, uint32_t prot, uint64_t size, int fd, uint32_t want)
{
    uint8_t pl[16];
    char what[128];
    struct frame f;
    snprintf(what, sizeof what, "WINDOW_MAP index %u prot 0x%x size 0x%" PRIx64 "%s", idx, prot,
             size, fd >= 0 ? " +fd" : " without fd");
    return call(c, what, TM3_CMD_WINDOW_MAP, pl, pl_2x32_64(pl, idx, prot, size), fd, want, &f);
}

static int unmap_x(struct conn *c, uint32_t idx, uint32_t rsv, uint32_t want)
{
    uint8_t pl[8];
    char what[80];
    struct frame f;
    snprintf(what, sizeof what, "WINDOW_UNMAP index %u reserved %u", idx, rsv);
    return call(c, what, TM3_CMD_WINDOW_UNMAP, pl, pl_2x32(pl, idx, rsv), -1, want, &f);
}

/* Write the five descriptor registers. */
static int dma_desc(struct conn *c, uint32_t chip, uint32_t win, uint32_t sram, uint32_t len,
                    uint64_t woff)
{
    TRY(wr(c, R_DMA_CHIP, chip));
    TRY(wr(c, R_DMA_WINDOW, win));
    TRY(wr(c, R_DMA_SRAM, sram));
    TRY(wr(c, R_DMA_LEN, len));
    return wr(c, R_DMA_WOFF, woff);
}

/* Poll DMA_STATUS until BUSY clears. */
static int dma_wait(struct conn *c, uint32_t *status)
{
    long long dl = now_ms() + DMA_TIMEOUT_MS;
    for (;;) {
        uint64_t v;
        TRY(rd(c, R_DMA_STATUS, &v));
        if (!(v & TM3_DMA_STATUS_BUSY)) {
            if (status) *status = (uint32_t)v;
            return 0;
        }
        if (now_ms() > dl) return failf("DMA still BUSY after %d ms", DMA_TIMEOUT_MS);
        usleep(200);
    }
}

/* Start the programmed descriptor with ctrl (START added) and demand DONE. */
static int dma_go(struct conn *c, uint32_t ctrl)
{
    uint32_t st;
    TRY(wr(c, R_DMA_CTRL, ctrl | TM3_DMA_CTRL_START));
    TRY(dma_wait(c, &st));
    if (st != TM3_DMA_STATUS_DONE)
        return failf("DMA_STATUS after a transfer is 0x%x, expected 0x2 (DONE)", st);
    return 0;
}

static int dma_xfer(struct conn *c, uint32_t chip, uint32_t win, uint32_t sram, uint32_t len,
                    uint64_t woff, uint32_t ctrl)
{
    TRY(dma_desc(c, chip, win, sram, len, woff));
    return dma_go(c, ctrl);
}

/* Start with ctrl and demand refusal `code`, DMA_STATUS ERROR|code, ERR_STATUS HOST|DMA. */
static int dma_refused(struct conn *c, uint32_t ctrl, uint32_t code, const char *why)
{
    if (wr_st(c, R_DMA_CTRL, ctrl | TM3_DMA_CTRL_START, code) < 0) return failctx(why);
    uint64_t v;
    TRY(rd(c, R_DMA_STATUS, &v));
    uint64_t want = TM3_DMA_STATUS_ERROR | (uint64_t)code << 16;
    if (v != want)
        return failf("%s: DMA_STATUS after the refused start is 0x%" PRIx64 ", expected 0x%" PRIx64
                     " (ERROR, code %s)", why, v, want, stname(code));
    TRY(rd(c, R_ERR_STATUS, &v));
    if ((v & 3) != 3)
        return failf("%s: ERR_STATUS after the refused start is 0x%" PRIx64
                     ", expected HOST|DMA (0x3) set", why, v);
    return 0;
}

/* Move len bytes between a buffer and a chip's SRAM through window 7. */
static int sram_io(struct conn *c, uint32_t chip, uint32_t addr, void *buf, uint32_t len, int to_host)
{
    struct win w;
    int rc = -1;
    if (win_new(&w, len) == 0) {
        if (!to_host) memcpy(w.p, buf, len);
        if (map_x(c, 7, TM3_WIN_READ | TM3_WIN_WRITE, len, w.fd, TM3_OK) == 0 &&
            dma_xfer(c, chip, 7, addr, len, 0, to_host ? TM3_DMA_CTRL_TO_HOST : 0) == 0 &&
            unmap_x(c, 7, 0, TM3_OK) == 0) {
            if (to_host) memcpy(buf, w.p, len);
            rc = 0;
        }
    }
    win_free(&w);
    return rc;
}
static int sram_put(struct conn *c, uint32_t chip, uint32_t addr, const void *buf, uint32_t len)
{
    return sram_io(c, chip, addr, (void *)buf, len, 0);
}
static int sram_get(struct conn *c, uint32_t chip, uint32_t addr, void *buf, uint32_t len)
{
    return sram_io(c, chip, addr, buf, len, 1);
}

/* Fixed-seed xorshift64* bytes. */
static void fill_pattern(uint8_t *p, size_t n, uint64_t seed)
{
    uint64_t s = seed * 0x9e3779b97f4a7c15ull + 1;
    for (size_t i = 0; i < n; i += 8) {
        s ^= s >> 12; s ^= s << 25; s ^= s >> 27;
        uint8_t w[8];
        tm3_put_le64(w, s * 0x2545f4914f6cdd1dull);
        memcpy(p + i, w, n - i < 8 ? n - i : 8);
    }
}

/* Compare two buffers; describe the first difference. */
static int same_bytes(const uint8_t *got, const uint8_t *want, size_t n, const char *what)
{
    for (size_t i = 0; i < n; i++)
        if (got[i] != want[i])
            return failf("%s: byte 0x%zx is 0x%02x, expected 0x%02x", what, i, got[i], want[i]);
    return 0;
}

/* ---- chip helpers --------------------------------------------------------------- */

static int chip_reset(struct conn *c, uint32_t chip)
{
    TRY(wr(c, creg(chip, C_CTRL), TM3_CHIP_CTRL_RESET));
    TRY(expect_reg(c, creg(chip, C_STATE), 0, "(blank) after RESET"));
    return expect_reg(c, creg(chip, C_LOADED_ROLE), 0, "after RESET");
}

static int reset_all_chips(struct conn *c)
{
    for (uint32_t i = 0; i < 4; i++) TRY(chip_reset(c, i));
    return 0;
}

/* Write CHIP_ROLE and PARAM0..7 of one chip. */
static int chip_setup(struct conn *c, uint32_t chip, uint32_t role, const uint32_t prm[8])
{
    TRY(wr(c, creg(chip, C_ROLE), role));
    for (uint32_t p = 0; p < 8; p++) TRY(wr(c, creg(chip, C_PARAM + 4 * p), prm[p]));
    return 0;
}

/* Linktest parameters: send `words` from SRC to dest, receive `expect` at DST. */
static void lt_params(uint32_t prm[8], uint32_t dest, uint32_t src, uint32_t dst, uint32_t words,
                      uint32_t burst, uint32_t expect)
{
    memset(prm, 0, 8 * sizeof prm[0]);
    prm[0] = dest; prm[1] = src; prm[2] = dst; prm[3] = words; prm[4] = burst; prm[5] = expect;
}

/* ==== the cases ===================================================================== */

/* Registers whose value records what earlier hosts did and that no host can put
 * back (emulated time, the last run's and transfer's outcome). */
static int is_history_reg(uint32_t off)
{
    return off == R_CYCLE || off == R_RUN_STATUS || off == R_RUN_CYCLES || off == R_DMA_STATUS ||
           off == R_DMA_DONE_BYTES;
}

/* Every register of the table reads its reset value (first case).  On a board
 * that served other hosts (g_fresh 0, settled by main) the history registers are
 * not judged. */
static int case_reset_values(struct conn *c)
{
    for (int i = 0; i < g_nregs; i++) {
        const struct reg *r = &g_regs[i];
        uint64_t v;
        TRY(rd(c, r->off, &v));
        if (!g_fresh && is_history_reg(r->off)) continue;
        if (r->rst == R_PID) {
            if (v == 0) return failf("%s is 0 on a fresh board, expected a live pid", rname(r->off));
            if (kill((pid_t)v, 0) < 0 && errno != EPERM)
                return failf("%s = %" PRIu64 " names no live process (kill: %s)", rname(r->off), v,
                             strerror(errno));
            /* Chips placed in one process (tm3emu --placement) each report its pid
             * (spec §4 CHIP_INFO): pids need not differ. */
        } else if (v != r->reset) {
            return failf("%s reset value 0x%" PRIx64 ", expected 0x%" PRIx64, rname(r->off), v, r->reset);
        }
    }
    return 0;
}

/* A request before VERSION is E_NOT_NEGOTIATED; afterwards VERSION works. */
static int case_version_required_first(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    uint64_t v;
    TRY(rd_x(c, R_ID, 4, TM3_E_NOT_NEGOTIATED, NULL));
    TRY(wr_x(c, R_SCRATCH, 4, 1, TM3_E_NOT_NEGOTIATED));
    TRY(call(c, "CHIP_INFO chip 0 before VERSION", TM3_CMD_CHIP_INFO, pl, pl_2x32(pl, 0, 0), -1,
             TM3_E_NOT_NEGOTIATED, &f));
    TRY(unmap_x(c, 0, 0, TM3_E_NOT_NEGOTIATED));
    TRY(negotiate(c));
    TRY(rd(c, R_ID, &v));
    return expect_reg(c, R_SCRATCH, 0, "(the write before VERSION must have had no effect)");
}

/* Wrong major is E_VERSION with the board's version; the session stays un-negotiated. */
static int case_version_mismatch(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    const uint16_t majors[] = {2, 0, 0xffff};
    for (size_t i = 0; i < COUNT_OF(majors); i++) {
        char what[48];
        snprintf(what, sizeof what, "VERSION major %u", majors[i]);
        TRY(call(c, what, TM3_CMD_VERSION, pl, pl_version(pl, majors[i], 0, 4096, 0, 0), -1,
                 TM3_E_VERSION, &f));
        if (tm3_get_le16(f.pl) != 1)
            return failf("%s: E_VERSION reply payload has major %u, expected the board's 1", what,
                         tm3_get_le16(f.pl));
        TRY(rd_x(c, R_ID, 4, TM3_E_NOT_NEGOTIATED, NULL));
    }
    return negotiate(c);
}

/* Correct VERSION: OK, major 1; repeating it (other minor) is fine. */
static int case_version_ok(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    TRY(call(c, "VERSION 1.0", TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, TM3_OK, &f));
    if (tm3_get_le16(f.pl) != 1) return failf("VERSION reply major %u, expected 1", tm3_get_le16(f.pl));
    TRY(call(c, "VERSION 1.7 (minor is informative)", TM3_CMD_VERSION, pl,
             pl_version(pl, 1, 7, 4096, 0, 0), -1, TM3_OK, &f));
    return expect_reg(c, R_VERSION, 0x00010000, NULL);
}

/* VERSION with nonzero reserved is E_INVAL, with no payload (only E_VERSION carries one). */
static int case_version_reserved(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    TRY(call(c, "VERSION with reserved 1", TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 1),
             -1, TM3_E_INVAL, &f));
    return negotiate(c);
}

/* VERSION with a wrong payload length is E_LEN, with no payload. */
static int case_version_wrong_length(struct conn *c)
{
    const size_t lens[] = {0, 8, 15, 17, 32};
    uint8_t pl[32] = {0};
    pl_version(pl, 1, 0, 4096, 0, 0);
    for (size_t i = 0; i < COUNT_OF(lens); i++) {
        uint8_t buf[64];
        char what[48];
        struct frame f;
        uint16_t id = new_id(c);
        snprintf(what, sizeof what, "VERSION with %zu payload bytes", lens[i]);
        size_t n = frame_encode(buf, (uint32_t)(16 + lens[i]), id, TM3_CMD_VERSION, 0, 0, 0, pl, lens[i]);
        if (send_bytes(c, buf, n, -1) < 0 || next_reply(c, &f, IO_TIMEOUT_MS) < 0 ||
            check_echo(&f, id, TM3_CMD_VERSION) < 0)
            return failctx(what);
        TRY(check_reply(what, &f, TM3_CMD_VERSION, TM3_E_LEN));
    }
    return negotiate(c);
}

/* RO registers: writes are E_REG_ACCESS and change nothing. */
static int case_reg_read_only(struct conn *c)
{
    for (int i = 0; i < g_nregs; i++) {
        const struct reg *r = &g_regs[i];
        if (r->acc != RO) continue;
        uint64_t before, after;
        TRY(rd(c, r->off, &before));
        uint64_t v = (before ^ 1) & 0xffffffffu;
        TRY(wr_x(c, r->off, r->width, v, TM3_E_REG_ACCESS));
        TRY(rd(c, r->off, &after));
        if (after != before && r->off != R_ERR_CODE)
            return failf("%s changed from 0x%" PRIx64 " to 0x%" PRIx64 " by a refused write",
                         rname(r->off), before, after);
        if (r->off == R_ERR_CODE && after != before)
            return failf("ERR_CODE changed from 0x%" PRIx64 " to 0x%" PRIx64
                         " although an earlier error was held", before, after);
    }
    return 0;
}

/* RW registers: write and read back; refused writes leave them alone. */
static int case_reg_read_write(struct conn *c)
{
    struct { uint32_t off; uint64_t v; } seq[] = {
        {R_SCRATCH, 0xdeadbeef}, {R_SCRATCH, 0xffffffff}, {R_SCRATCH, 0},
        {R_IRQ_ENABLE, 0xf}, {R_IRQ_ENABLE, 0x5}, {R_IRQ_ENABLE, 0},
        {R_DMA_CHIP, 3}, {R_DMA_CHIP, 0xffffffff}, {R_DMA_CHIP, 0},
        {R_DMA_WINDOW, 7}, {R_DMA_WINDOW, 0x12345678}, {R_DMA_WINDOW, 0},
        {R_DMA_SRAM, 0x1ffff8}, {R_DMA_SRAM, 0xfedcba98}, {R_DMA_SRAM, 0},
        {R_DMA_LEN, 0x200000}, {R_DMA_LEN, 0xffffffff}, {R_DMA_LEN, 0},
        {R_DMA_WOFF, 0x0123456789abcdefull}, {R_DMA_WOFF, ~0ull}, {R_DMA_WOFF, 0},
        {R_DMA_CTRL, 0x6}, {R_DMA_CTRL, 0x2}, {R_DMA_CTRL, 0x4}, {R_DMA_CTRL, 0},
    };
    TRY(clear_irqs(c));
    for (size_t i = 0; i < COUNT_OF(seq); i++) {
        TRY(wr(c, seq[i].off, seq[i].v));
        TRY(expect_reg(c, seq[i].off, seq[i].v, "after writing it"));
    }
    for (uint32_t chip = 0; chip < 4; chip++) {
        TRY(wr(c, creg(chip, C_ROLE), 99));
        TRY(expect_reg(c, creg(chip, C_ROLE), 99, "after writing it"));
        TRY(wr(c, creg(chip, C_ROLE), 0));
        for (uint32_t p = 0; p < 8; p++) {
            uint32_t v = 0xa5a50000u | chip << 8 | p;
            TRY(wr(c, creg(chip, C_PARAM + 4 * p), v));
            TRY(expect_reg(c, creg(chip, C_PARAM + 4 * p), v, "after writing it"));
        }
        for (uint32_t p = 0; p < 8; p++) TRY(wr(c, creg(chip, C_PARAM + 4 * p), 0));
        TRY(expect_reg(c, creg(chip, C_STATE), 0, "(writing role/params must not program)"));
    }
    /* IRQ_ENABLE bits 4..31 are E_INVAL and the write has no effect */
    TRY(wr(c, R_IRQ_ENABLE, 0x3));
    TRY(wr_st(c, R_IRQ_ENABLE, 0x10, TM3_E_INVAL));
    TRY(wr_st(c, R_IRQ_ENABLE, 0x80000001u, TM3_E_INVAL));
    TRY(expect_reg(c, R_IRQ_ENABLE, 0x3, "(refused writes have no effect)"));
    return wr(c, R_IRQ_ENABLE, 0);
}

/* W1C: ERR_STATUS and IRQ_STATUS clear only the bits written as 1. */
static int case_reg_w1c(struct conn *c)
{
    TRY(clear_errors(c));
    TRY(clear_irqs(c));
    TRY(wr(c, R_IRQ_STATUS, 0xf));
    TRY(expect_reg(c, R_IRQ_STATUS, 0, "(writing 1s to clear bits must not set them)"));
    TRY(rd_x(c, 0x01c, 4, TM3_E_REG_OFFSET, NULL));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST, "after a refused request"));
    TRY(wr(c, R_ERR_STATUS, 0));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST, "after writing 0 (W1C clears nothing)"));
    TRY(wr(c, R_ERR_STATUS, 0x6));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST, "after writing 0x6 (bit 0 not written)"));
    TRY(wr(c, R_ERR_STATUS, TM3_ERR_HOST));
    TRY(expect_reg(c, R_ERR_STATUS, 0, "after writing 0x1"));
    return expect_reg(c, R_ERR_CODE, 0, "while ERR_STATUS is 0");
}

/* WO registers read 0, before and after being written. */
static int case_reg_write_only(struct conn *c)
{
    TRY(expect_reg(c, R_RUN_CTRL, 0, "(write-only)"));
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_ABORT));
    TRY(expect_reg(c, R_RUN_CTRL, 0, "(write-only) after writing ABORT"));
    for (uint32_t i = 0; i < 4; i++) {
        TRY(expect_reg(c, creg(i, C_CTRL), 0, "(write-only)"));
        TRY(wr(c, creg(i, C_CTRL), TM3_CHIP_CTRL_RESET));
        TRY(expect_reg(c, creg(i, C_CTRL), 0, "(write-only) after writing RESET"));
    }
    return 0;
}

/* A harmless value for a wrong-width write test of register r. */
static uint64_t harmless_value(const struct reg *r, uint64_t cur)
{
    if (r->off == R_RUN_CTRL) return TM3_RUN_ABORT;
    if (r->off == R_DMA_CTRL) return TM3_DMA_CTRL_IRQ;
    if (r->off == R_IRQ_ENABLE) return cur ^ 1;
    if (r->acc == W1C) return 0;
    if (r->acc == WO) return TM3_CHIP_CTRL_RESET;
    return (cur ^ 1) & 0xffffffffu;
}

/* Every register refuses every other width, for reads and writes. */
static int case_reg_width(struct conn *c)
{
    const uint32_t bad4[] = {0, 1, 2, 3, 8, 16}, bad8[] = {0, 1, 2, 4, 16};
    for (int i = 0; i < g_nregs; i++) {
        const struct reg *r = &g_regs[i];
        const uint32_t *bad = r->width == 4 ? bad4 : bad8;
        size_t nbad = r->width == 4 ? 6 : 5;
        for (size_t k = 0; k < nbad; k++) TRY(rd_x(c, r->off, bad[k], TM3_E_REG_WIDTH, NULL));
        if (r->acc == RO) continue;
        uint64_t before = 0, after = 0;
        if (r->acc == RW) TRY(rd(c, r->off, &before));
        uint64_t v = harmless_value(r, before);
        for (size_t k = 0; k < nbad; k++) TRY(wr_x(c, r->off, bad[k], v, TM3_E_REG_WIDTH));
        if (r->acc == RW) {
            TRY(rd(c, r->off, &after));
            if (after != before)
                return failf("%s changed 0x%" PRIx64 " -> 0x%" PRIx64 " by wrong-width writes",
                             rname(r->off), before, after);
        }
    }
    return 0;
}

/* Offsets that name no register (gaps, inside registers, unaligned, huge). */
static int case_reg_bad_offset(struct conn *c)
{
    const uint32_t offs[] = {
        0x001, 0x002, 0x003, 0x005, 0x00e, 0x014, 0x01c, 0x01a, 0x03c, 0x04c, 0x050, /* 0x040..0x048: optional */
        0x080, 0x0fc, 0x114, 0x11a, 0x124, 0x128, 0x1fc, 0x201, 0x21c, 0x23e, 0x25c,
        0x29c, 0x2dc, 0x2fe, 0x304, 0x33c, 0x3fc, 0x400, 0x1000, 0x10000, 0x7fffffff, /* 0x300: run counters, 0x338 RUN_PROGRESS */
        0x80000000, 0xfffffffc, 0xffffffff,
    };
    for (size_t i = 0; i < COUNT_OF(offs); i++) {
        TRY(rd_x(c, offs[i], 4, TM3_E_REG_OFFSET, NULL));
        TRY(rd_x(c, offs[i], 8, TM3_E_REG_OFFSET, NULL));
        TRY(rd_x(c, offs[i], 3, TM3_E_REG_OFFSET, NULL)); /* offset checked before width */
        TRY(wr_x(c, offs[i], 4, 0, TM3_E_REG_OFFSET));
        TRY(wr_x(c, offs[i], 8, 0, TM3_E_REG_OFFSET));
    }
    return 0;
}

/* A 4-byte write with any of bits 32..63 set is E_INVAL and has no effect. */
static int case_reg_high_bits(struct conn *c)
{
    const uint32_t offs[] = {R_SCRATCH, R_IRQ_ENABLE, R_IRQ_STATUS, R_ERR_STATUS, R_DMA_CHIP,
                             R_DMA_LEN, R_DMA_CTRL, R_RUN_CTRL, 0x200, 0x204, 0x220, 0x2fc};
    uint64_t dma_status;
    TRY(wr(c, R_SCRATCH, 0x1234));
    TRY(rd(c, R_DMA_STATUS, &dma_status));
    for (size_t i = 0; i < COUNT_OF(offs); i++) {
        TRY(wr_x(c, offs[i], 4, 1ull << 32, TM3_E_INVAL));
        TRY(wr_x(c, offs[i], 4, 0x8000000000000000ull, TM3_E_INVAL));
    }
    TRY(wr_x(c, R_SCRATCH, 4, 0xffffffff00005678ull, TM3_E_INVAL));
    TRY(expect_reg(c, R_SCRATCH, 0x1234, "(refused writes have no effect)"));
    TRY(expect_reg(c, R_DMA_CTRL, 0, "(refused writes have no effect)"));
    TRY(expect_reg(c, R_DMA_STATUS, dma_status, "(no transfer may have started)"));
    return wr(c, R_SCRATCH, 0);
}

/* ERR_CODE keeps the first error until ERR_STATUS is cleared entirely. */
static int case_sticky_errors(struct conn *c)
{
    TRY(clear_errors(c));
    TRY(rd_x(c, 0x04c, 4, TM3_E_REG_OFFSET, NULL));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST, "after a refused request"));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_REG_OFFSET, "(the first error)"));
    TRY(rd_x(c, R_ID, 8, TM3_E_REG_WIDTH, NULL));
    TRY(wr_st(c, R_ID, 0, TM3_E_REG_ACCESS));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_REG_OFFSET, "(a later error must not overwrite it)"));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST, NULL));
    TRY(wr(c, R_ERR_STATUS, TM3_ERR_HOST));
    TRY(expect_reg(c, R_ERR_STATUS, 0, "after W1C"));
    TRY(expect_reg(c, R_ERR_CODE, 0, "while ERR_STATUS is 0"));
    TRY(wr_st(c, R_CAPS, 0, TM3_E_REG_ACCESS));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_REG_ACCESS, "(the next error after clearing)"));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST, NULL));
    /* a refused DMA start sets HOST|DMA; clearing only HOST keeps the code */
    TRY(clear_errors(c));
    TRY(dma_desc(c, 0, 0, 0, 0, 0));
    TRY(unmap_x(c, 0, 0, TM3_E_WINDOW));
    TRY(clear_errors(c));
    TRY(dma_refused(c, 0, TM3_E_WINDOW, "DMA start with window 0 unmapped"));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_HOST | TM3_ERR_DMA, NULL));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_WINDOW, NULL));
    TRY(wr(c, R_ERR_STATUS, TM3_ERR_HOST));
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_DMA, "after clearing HOST only"));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_WINDOW, "(kept until every ERR_STATUS bit is clear)"));
    TRY(rd_x(c, 0x124, 4, TM3_E_REG_OFFSET, NULL));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_WINDOW, "(not replaced while DMA is still set)"));
    return clear_errors(c);
}

/* Send a raw frame (header fields as given) and demand reply status `want`. */
static int raw_call(struct conn *c, const char *what, uint32_t size, uint16_t cmd, uint16_t flags,
                    uint16_t rsv, uint32_t status, const uint8_t *pl, size_t plen, int fd,
                    uint32_t want)
{
    uint8_t buf[TM3_MSG_MAX_BYTES + 64];
    struct frame f;
    uint16_t id = new_id(c);
    size_t n = frame_encode(buf, size, id, cmd, flags, rsv, status, pl, plen);
    vlog("-> raw id %u cmd %u size field %u bytes %zu", id, cmd, size, n);
    if (send_bytes(c, buf, n, fd) < 0 || next_reply(c, &f, IO_TIMEOUT_MS) < 0 ||
        check_echo(&f, id, cmd) < 0)
        return failctx(what);
    return check_reply(what, &f, cmd, want);
}

/* Unknown commands are E_NO_CMD, and the connection keeps serving. */
static int case_frame_unknown_command(struct conn *c)
{
    const uint16_t cmds[] = {0, 10, 11, 100, 0x7fff, 0xffff}; /* 8, 9: TRACE, CHIP_ERROR, optional */
    uint8_t pl[16] = {0};
    for (size_t i = 0; i < COUNT_OF(cmds); i++) {
        char what[48];
        snprintf(what, sizeof what, "command %u", cmds[i]);
        TRY(raw_call(c, what, 16, cmds[i], 0, 0, 0, NULL, 0, -1, TM3_E_NO_CMD));
        TRY(raw_call(c, what, 24, cmds[i], 0, 0, 0, pl, 8, -1, TM3_E_NO_CMD));
        TRY(expect_reg(c, R_ID, 0x544d3361, NULL));
    }
    return 0;
}

/* IRQ is an event; sent as a request it is E_NO_CMD. */
static int case_frame_irq_as_request(struct conn *c)
{
    uint8_t pl[16] = {0};
    TRY(raw_call(c, "IRQ request, empty", 16, TM3_CMD_IRQ, 0, 0, 0, NULL, 0, -1, TM3_E_NO_CMD));
    TRY(raw_call(c, "IRQ request, 16 B payload", 32, TM3_CMD_IRQ, 0, 0, 0, pl, 16, -1, TM3_E_NO_CMD));
    return expect_reg(c, R_ID, 0x544d3361, NULL);
}

/* Every command but VERSION (see version_wrong_length) with a wrong payload length: E_LEN. */
static int case_frame_wrong_length(struct conn *c)
{
    struct { uint16_t cmd; size_t len; } bad[] = {
        {TM3_CMD_REG_READ, 0}, {TM3_CMD_REG_READ, 4}, {TM3_CMD_REG_READ, 7}, {TM3_CMD_REG_READ, 9},
        {TM3_CMD_REG_READ, 16}, {TM3_CMD_REG_WRITE, 0}, {TM3_CMD_REG_WRITE, 8},
        {TM3_CMD_REG_WRITE, 12}, {TM3_CMD_REG_WRITE, 15}, {TM3_CMD_REG_WRITE, 17},
        {TM3_CMD_REG_WRITE, 24}, {TM3_CMD_WINDOW_MAP, 0}, {TM3_CMD_WINDOW_MAP, 8},
        {TM3_CMD_WINDOW_MAP, 15}, {TM3_CMD_WINDOW_MAP, 17}, {TM3_CMD_WINDOW_MAP, 24},
        {TM3_CMD_WINDOW_UNMAP, 0}, {TM3_CMD_WINDOW_UNMAP, 4}, {TM3_CMD_WINDOW_UNMAP, 7},
        {TM3_CMD_WINDOW_UNMAP, 9}, {TM3_CMD_WINDOW_UNMAP, 16}, {TM3_CMD_CHIP_INFO, 0},
        {TM3_CMD_CHIP_INFO, 4}, {TM3_CMD_CHIP_INFO, 9}, {TM3_CMD_CHIP_INFO, 32},
        {TM3_CMD_REG_READ, 4080},
    };
    static uint8_t pl[TM3_MSG_MAX_BYTES];
    memset(pl, 0, sizeof pl);
    pl_version(pl, 1, 0, 4096, 0, 0); /* a plausible prefix */
    struct win w;
    TRY(win_new(&w, 4096));
    int rc = 0;
    for (size_t i = 0; i < COUNT_OF(bad) && rc == 0; i++) {
        char what[64];
        snprintf(what, sizeof what, "command %u with %zu payload bytes", bad[i].cmd, bad[i].len);
        int fd = bad[i].cmd == TM3_CMD_WINDOW_MAP ? w.fd : -1;
        if (bad[i].cmd == TM3_CMD_WINDOW_MAP) pl_2x32_64(pl, 0, TM3_WIN_READ, 4096);
        rc = raw_call(c, what, (uint32_t)(16 + bad[i].len), bad[i].cmd, 0, 0, 0, pl, bad[i].len, fd,
                      TM3_E_LEN);
    }
    win_free(&w);
    TRY(rc);
    TRY(unmap_x(c, 0, 0, TM3_E_WINDOW)); /* no E_LEN map may have mapped anything */
    return expect_reg(c, R_ID, 0x544d3361, NULL);
}

/* Type not request, nonzero flag bits 2..15, reserved or status: E_FLAGS. */
static int case_frame_flags(struct conn *c)
{
    struct { uint16_t flags, rsv; uint32_t status; } bad[] = {
        {1, 0, 0}, {2, 0, 0}, {3, 0, 0}, {4, 0, 0}, {0x100, 0, 0}, {0x8000, 0, 0},
        {0, 1, 0}, {0, 0x8000, 0}, {0, 0, 1}, {0, 0, 0x80000000u}, {0, 0, TM3_E_FRAME},
    };
    uint8_t pl[8];
    pl_2x32(pl, R_ID, 4);
    for (size_t i = 0; i < COUNT_OF(bad); i++) {
        char what[96];
        snprintf(what, sizeof what, "REG_READ ID with flags 0x%x reserved 0x%x status 0x%x",
                 bad[i].flags, bad[i].rsv, bad[i].status);
        TRY(raw_call(c, what, 24, TM3_CMD_REG_READ, bad[i].flags, bad[i].rsv, bad[i].status, pl, 8,
                     -1, TM3_E_FLAGS));
    }
    return expect_reg(c, R_ID, 0x544d3361, NULL);
}

/* Many requests in one write are answered one by one, in order. */
static int case_frame_pipeline(struct conn *c)
{
    static uint8_t buf[64 * 32];
    size_t n = 0;
    uint16_t ids[64];
    for (int i = 0; i < 64; i++) {
        uint8_t pl[16];
        ids[i] = new_id(c);
        if (i % 2 == 0)
            n += frame_encode(buf + n, 32, ids[i], TM3_CMD_REG_WRITE, 0, 0, 0, pl,
                              pl_2x32_64(pl, R_SCRATCH, 4, 0x1000u + (uint32_t)i));
        else
            n += frame_encode(buf + n, 24, ids[i], TM3_CMD_REG_READ, 0, 0, 0, pl,
                              pl_2x32(pl, R_SCRATCH, 4));
    }
    TRY(send_bytes(c, buf, n, -1));
    for (int i = 0; i < 64; i++) {
        struct frame f;
        uint16_t cmd = i % 2 ? TM3_CMD_REG_READ : TM3_CMD_REG_WRITE;
        TRY(next_reply(c, &f, IO_TIMEOUT_MS));
        TRY(check_echo(&f, ids[i], cmd));
        TRY(check_reply("pipelined request", &f, cmd, TM3_OK));
        if (i % 2 && tm3_get_le64(f.pl) != 0x1000u + (uint32_t)i - 1)
            return failf("pipelined read %d got 0x%" PRIx64 ", expected 0x%x", i,
                         tm3_get_le64(f.pl), 0x1000u + i - 1);
    }
    return wr(c, R_SCRATCH, 0);
}

/* The board closes the connection: EOF (events aside) within the timeout. */
static int expect_closed(struct conn *c, const char *what)
{
    long long dl = now_ms() + IO_TIMEOUT_MS;
    for (;;) {
        struct frame f;
        long long left = dl - now_ms();
        if (left <= 0) return failf("%s: the board did not close the connection", what);
        int r = read_frame(c, &f, (int)left);
        if (r == 0) break;
        if (r < 0) return failctx(what);
        if ((f.h.flags & TM3_MSGF_TYPE_MASK) != TM3_MSGF_EVENT)
            return failf("%s: expected the board to close the connection, got another frame "
                         "(id %u command %u %s)", what, f.h.id, f.h.command, stname(f.h.status));
    }
    conn_abort(c);
    return 0;
}

/* Send bytes (already framed), optionally shut down our side, demand one reply
 * (id, cmd, status) and then the close. */
static int error_then_close(const char *what, const uint8_t *bytes, size_t n, int shut,
                            uint16_t id, uint16_t cmd, uint32_t status)
{
    struct conn c;
    struct frame f;
    TRY(open_board(&c));
    vlog("-> %s (%zu bytes%s)", what, n, shut ? ", then SHUT_WR" : "");
    if (send_bytes(&c, bytes, n, -1) < 0) { conn_abort(&c); return failctx(what); }
    if (shut) shutdown(c.fd, SHUT_WR);
    if (next_reply(&c, &f, IO_TIMEOUT_MS) < 0) { conn_abort(&c); return failctx(what); }
    int rc = 0;
    if (f.h.status != status)
        rc = failf("%s: expected %s, got %s", what, stname(status), stname(f.h.status));
    else if (f.h.id != id || f.h.command != cmd)
        rc = failf("%s: %s reply has id %u command %u, expected id %u command %u", what,
                   stname(status), f.h.id, f.h.command, id, cmd);
    else if (f.plen)
        rc = failf("%s: %s reply carries %u payload bytes", what, stname(status), f.plen);
    if (rc == 0) rc = expect_closed(&c, what);
    conn_abort(&c);
    return rc;
}

/* Each of n headers (command cmd, ids from id0) with a size field out of range is
 * E_FRAME, then the connection closes. */
static int frame_sizes_refused(struct conn *c, const uint32_t *sizes, size_t n, uint16_t id0, uint16_t cmd)
{
    conn_close(c);
    for (size_t i = 0; i < n; i++) {
        uint8_t buf[16];
        char what[48];
        uint16_t id = (uint16_t)(id0 + i);
        frame_encode(buf, sizes[i], id, cmd, 0, 0, 0, NULL, 0);
        snprintf(what, sizeof what, "frame with size %u", sizes[i]);
        TRY(error_then_close(what, buf, 16, 0, id, cmd, TM3_E_FRAME));
    }
    return 0;
}

/* A size field below 16 is E_FRAME, then the connection closes. */
static int case_frame_size_small(struct conn *c)
{
    static const uint32_t sizes[] = {0, 1, 15};
    return frame_sizes_refused(c, sizes, COUNT_OF(sizes), 0x4100, TM3_CMD_REG_READ);
}

/* A size field above 4096 is E_FRAME, then the connection closes. */
static int case_frame_size_large(struct conn *c)
{
    static const uint32_t sizes[] = {4097, 8192, 0x80000000u, 0xffffffffu};
    return frame_sizes_refused(c, sizes, COUNT_OF(sizes), 0x4200, TM3_CMD_REG_WRITE);
}

/* End of stream inside a header: E_TRUNCATED with id 0 command 0, then close. */
static int case_frame_truncated_header(struct conn *c)
{
    const size_t cuts[] = {1, 8, 15};
    conn_close(c);
    for (size_t i = 0; i < COUNT_OF(cuts); i++) {
        uint8_t buf[24], pl[8];
        char what[64];
        frame_encode(buf, 24, 0x4300, TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, R_ID, 4));
        snprintf(what, sizeof what, "%zu header bytes then end of stream", cuts[i]);
        TRY(error_then_close(what, buf, cuts[i], 1, 0, 0, TM3_E_TRUNCATED));
    }
    return 0;
}

/* End of stream inside a payload: E_TRUNCATED echoing the header, then close. */
static int case_frame_truncated_payload(struct conn *c)
{
    const size_t cuts[] = {16, 21, 31};
    conn_close(c);
    for (size_t i = 0; i < COUNT_OF(cuts); i++) {
        uint8_t buf[32], pl[16];
        char what[80];
        uint16_t id = (uint16_t)(0x4400 + i);
        frame_encode(buf, 32, id, TM3_CMD_REG_WRITE, 0, 0, 0, pl, pl_2x32_64(pl, R_SCRATCH, 4, 7));
        snprintf(what, sizeof what, "REG_WRITE frame cut after %zu of 32 bytes", cuts[i]);
        TRY(error_then_close(what, buf, cuts[i], 1, id, TM3_CMD_REG_WRITE, TM3_E_TRUNCATED));
    }
    TRY(open_board(c));
    return expect_reg(c, R_SCRATCH, 0, "(a truncated write must have no effect)");
}

/* WINDOW_MAP index >= 8 is E_WINDOW (checked first). */
static int case_window_bad_index(struct conn *c)
{
    struct win w;
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 8, TM3_WIN_READ, 4096, w.fd, TM3_E_WINDOW);
    if (!rc) rc = map_x(c, 0xffffffffu, TM3_WIN_READ, 4096, w.fd, TM3_E_WINDOW);
    if (!rc) rc = map_x(c, 9, 0, 0, -1, TM3_E_WINDOW); /* index before prot and size */
    win_free(&w);
    return rc;
}

/* prot 0 or unknown bits, size 0 or > 2^32: E_INVAL (before the fd check). */
static int case_window_bad_prot_size(struct conn *c)
{
    const uint32_t prots[] = {0, 4, 5, 7, 0x80000000u, 0xffffffffu};
    struct win w;
    TRY(win_new(&w, 4096));
    int rc = 0;
    for (size_t i = 0; i < COUNT_OF(prots) && !rc; i++)
        rc = map_x(c, 0, prots[i], 4096, w.fd, TM3_E_INVAL);
    if (!rc) rc = map_x(c, 1, TM3_WIN_READ, 0, w.fd, TM3_E_INVAL);
    if (!rc) rc = map_x(c, 1, TM3_WIN_READ, (1ull << 32) + 1, w.fd, TM3_E_INVAL);
    if (!rc) rc = map_x(c, 1, TM3_WIN_READ, ~0ull, w.fd, TM3_E_INVAL);
    if (!rc) rc = map_x(c, 1, 0, 4096, -1, TM3_E_INVAL);  /* prot before fd */
    if (!rc) rc = map_x(c, 1, TM3_WIN_WRITE, 0, -1, TM3_E_INVAL); /* size before fd */
    win_free(&w);
    if (!rc) rc = unmap_x(c, 0, 0, TM3_E_WINDOW);
    if (!rc) rc = unmap_x(c, 1, 0, TM3_E_WINDOW);
    return rc;
}

/* Missing fd, a too-short memfd, a pipe, a character device: E_WINDOW. */
static int case_window_bad_fd(struct conn *c)
{
    struct win w;
    int pfd[2] = {-1, -1};
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 0, TM3_WIN_READ, 4096, -1, TM3_E_WINDOW);
    if (!rc) rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 4097, w.fd, TM3_E_WINDOW);
    if (!rc) rc = map_x(c, 0, TM3_WIN_READ, 1ull << 32, w.fd, TM3_E_WINDOW);
    if (!rc && pipe(pfd) < 0) rc = failf("pipe: %s", strerror(errno));
    if (!rc) rc = map_x(c, 0, TM3_WIN_READ, 4096, pfd[0], TM3_E_WINDOW);
    if (!rc) rc = map_x(c, 0, TM3_WIN_WRITE, 4096, pfd[1], TM3_E_WINDOW);
    int dn = open("/dev/null", O_RDWR | O_CLOEXEC);
    if (!rc && dn >= 0) rc = map_x(c, 0, TM3_WIN_READ, 4096, dn, TM3_E_WINDOW);
    if (dn >= 0) close(dn);
    if (pfd[0] >= 0) { close(pfd[0]); close(pfd[1]); }
    if (!rc) rc = map_x(c, 0, TM3_WIN_READ, 4096, w.fd, TM3_OK); /* exact size maps */
    if (!rc) rc = map_x(c, 1, TM3_WIN_READ, 100, w.fd, TM3_OK);  /* fd longer than size maps */
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    if (!rc) rc = unmap_x(c, 1, 0, TM3_OK);
    win_free(&w);
    return rc;
}

/* UNMAP: unmapped or out of range is E_WINDOW, nonzero reserved is E_INVAL. */
static int case_window_unmap(struct conn *c)
{
    struct win w;
    for (uint32_t i = 0; i < 8; i++) TRY(unmap_x(c, i, 0, TM3_E_WINDOW));
    TRY(unmap_x(c, 8, 0, TM3_E_WINDOW));
    TRY(unmap_x(c, 0xffffffffu, 0, TM3_E_WINDOW));
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 3, TM3_WIN_READ, 4096, w.fd, TM3_OK);
    win_free(&w); /* the board holds its own reference */
    if (!rc) rc = unmap_x(c, 3, 1, TM3_E_INVAL);
    if (!rc) rc = unmap_x(c, 3, 0x80000000u, TM3_E_INVAL);
    if (!rc) rc = unmap_x(c, 3, 0, TM3_OK); /* the refused unmaps left it mapped */
    if (!rc) rc = unmap_x(c, 3, 0, TM3_E_WINDOW);
    return rc;
}

/* Mapping a mapped index replaces the window; DMA then uses the new one. */
static int case_window_remap(struct conn *c)
{
    struct win a, b;
    uint8_t got[256], want[256];
    TRY(win_new(&a, 4096));
    if (win_new(&b, 8192) < 0) { win_free(&a); return -1; }
    memset(a.p, 0xaa, 4096);
    memset(b.p, 0xbb, 8192);
    int rc = map_x(c, 2, TM3_WIN_READ, 4096, a.fd, TM3_OK);
    if (!rc) rc = map_x(c, 2, TM3_WIN_READ, 8192, b.fd, TM3_OK);
    /* offset 4096+ exists only in the new, larger window */
    if (!rc) rc = dma_xfer(c, 3, 2, 0x1000, 256, 4096, 0);
    if (!rc) rc = sram_get(c, 3, 0x1000, got, 256);
    memset(want, 0xbb, sizeof want);
    if (!rc) rc = same_bytes(got, want, 256, "SRAM after DMA from the replacing window");
    if (!rc) rc = unmap_x(c, 2, 0, TM3_OK);
    win_free(&a); win_free(&b);
    return rc;
}

/* DMA_LEN 0, SRAM overflow, window overflow, wrapping sums: E_DMA_RANGE. */
static int case_dma_range(struct conn *c)
{
    struct win w;
    struct { uint32_t sram, len; uint64_t woff; uint32_t ctrl; const char *why; } bad[] = {
        {0, 0, 0, 0, "DMA_LEN 0"},
        {0, 0, 0, TM3_DMA_CTRL_TO_HOST, "DMA_LEN 0, to host"},
        {0x1ff000, 0x1001, 0, 0, "SRAM_ADDR+LEN = 2 MiB + 1"},
        {0x200000, 1, 0, TM3_DMA_CTRL_TO_HOST, "SRAM_ADDR = 2 MiB"},
        {0xffffff00u, 0x200, 0, 0, "SRAM_ADDR+LEN wraps 32 bits"},
        {0, 0xffffffffu, 0, 0, "DMA_LEN 0xffffffff"},
        {0, 0x10001, 0, 0, "LEN > window size"},
        {0, 0x1000, 0xf001, TM3_DMA_CTRL_TO_HOST, "WIN_OFFSET+LEN = window size + 1"},
        {0, 1, 0x10000, 0, "WIN_OFFSET = window size"},
        {0, 0x200, 0xffffffffffffff00ull, 0, "WIN_OFFSET+LEN wraps 64 bits"},
        {0, 0x200, 0xffffffffffffff00ull, TM3_DMA_CTRL_TO_HOST, "WIN_OFFSET+LEN wraps, to host"},
        {0, 0x10, 0x8000000000000000ull, 0, "WIN_OFFSET 2^63"},
    };
    TRY(win_new(&w, 0x10000));
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 0x10000, w.fd, TM3_OK);
    for (size_t i = 0; i < COUNT_OF(bad) && !rc; i++) {
        rc = clear_errors(c);
        if (!rc) rc = dma_desc(c, 1, 0, bad[i].sram, bad[i].len, bad[i].woff);
        if (!rc) rc = dma_refused(c, bad[i].ctrl, TM3_E_DMA_RANGE, bad[i].why);
        if (!rc) rc = expect_reg(c, R_ERR_CODE, TM3_E_DMA_RANGE, NULL);
    }
    /* the exact limits are in range */
    if (!rc) rc = dma_xfer(c, 1, 0, 0x1ff000, 0x1000, 0xf000, 0);
    if (!rc) rc = dma_xfer(c, 1, 0, 0x1f0000, 0x10000, 0, TM3_DMA_CTRL_TO_HOST);
    if (!rc) rc = dma_xfer(c, 1, 0, 0x1fffff, 1, 0xffff, 0);
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* Check order: chip before window before range; E_CHIP for chip >= 4. */
static int case_dma_chip_and_order(struct conn *c)
{
    struct win w;
    TRY(clear_errors(c));
    TRY(dma_desc(c, 4, 0, 0, 0, 0)); /* chip bad, window unmapped, len 0 */
    TRY(dma_refused(c, 0, TM3_E_CHIP, "DMA_CHIP 4, window unmapped, LEN 0"));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_CHIP, NULL));
    TRY(wr(c, R_DMA_CHIP, 0xffffffffu));
    TRY(dma_refused(c, TM3_DMA_CTRL_TO_HOST, TM3_E_CHIP, "DMA_CHIP 0xffffffff"));
    TRY(wr(c, R_DMA_CHIP, 0));
    TRY(dma_refused(c, 0, TM3_E_WINDOW, "window 0 unmapped, LEN 0"));
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 0, TM3_WIN_WRITE, 4096, w.fd, TM3_OK);
    if (!rc) rc = dma_refused(c, 0, TM3_E_WINDOW, "write-only window to SRAM, LEN 0");
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* Window checks: index >= 8, unmapped, lacking the direction's permission. */
static int case_dma_window(struct conn *c)
{
    struct win r, wo;
    TRY(clear_errors(c));
    TRY(dma_desc(c, 2, 8, 0, 0x100, 0));
    TRY(dma_refused(c, 0, TM3_E_WINDOW, "DMA_WINDOW 8"));
    TRY(wr(c, R_DMA_WINDOW, 0xffffffffu));
    TRY(dma_refused(c, TM3_DMA_CTRL_TO_HOST, TM3_E_WINDOW, "DMA_WINDOW 0xffffffff"));
    TRY(wr(c, R_DMA_WINDOW, 5));
    TRY(dma_refused(c, 0, TM3_E_WINDOW, "DMA_WINDOW 5 unmapped"));
    TRY(win_new(&r, 4096));
    if (win_new(&wo, 4096) < 0) { win_free(&r); return -1; }
    fill_pattern(r.p, 4096, 31);
    int rc = map_x(c, 5, TM3_WIN_READ, 4096, r.fd, TM3_OK);
    if (!rc) rc = map_x(c, 6, TM3_WIN_WRITE, 4096, wo.fd, TM3_OK);
    if (!rc) rc = dma_refused(c, TM3_DMA_CTRL_TO_HOST, TM3_E_WINDOW, "read-only window, to host");
    if (!rc) rc = expect_reg(c, R_ERR_CODE, TM3_E_WINDOW, NULL);
    if (!rc) rc = dma_go(c, 0); /* read-only window -> SRAM is allowed */
    if (!rc) rc = wr(c, R_DMA_WINDOW, 6);
    if (!rc) rc = dma_refused(c, 0, TM3_E_WINDOW, "write-only window, to SRAM");
    if (!rc) rc = dma_go(c, TM3_DMA_CTRL_TO_HOST); /* SRAM -> write-only window is allowed */
    if (!rc) rc = same_bytes(wo.p, r.p, 0x100, "write-only window after SRAM -> window");
    if (!rc) rc = unmap_x(c, 5, 0, TM3_OK);
    if (!rc) rc = unmap_x(c, 6, 0, TM3_OK);
    win_free(&r); win_free(&wo);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* DMA_CTRL with unknown bits is E_INVAL and starts nothing. */
static int case_dma_ctrl_inval(struct conn *c)
{
    const uint32_t bad[] = {0x8, 0x9, 0xd, 0x10, 0x80000000u, 0xffffffffu};
    struct win w;
    TRY(clear_errors(c));
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 4096, w.fd, TM3_OK);
    if (!rc) rc = dma_xfer(c, 0, 0, 0, 16, 0, 0);
    if (!rc) rc = wr(c, R_DMA_CTRL, 0);
    for (size_t i = 0; i < COUNT_OF(bad) && !rc; i++) {
        rc = wr_st(c, R_DMA_CTRL, bad[i], TM3_E_INVAL);
        if (!rc) rc = expect_reg(c, R_DMA_STATUS, TM3_DMA_STATUS_DONE,
                                 "(a refused DMA_CTRL write starts nothing, changes nothing)");
        if (!rc) rc = expect_reg(c, R_DMA_CTRL, 0, "(refused write has no effect)");
    }
    if (!rc) rc = expect_reg(c, R_ERR_CODE, TM3_E_INVAL, NULL);
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* A refused start moves no byte. */
static int case_dma_refused_moves_nothing(struct conn *c)
{
    static uint8_t pat[0x2000], got[0x2000];
    struct win w;
    fill_pattern(pat, sizeof pat, 77);
    TRY(sram_put(c, 1, 0x1fe000, pat, sizeof pat));
    TRY(win_new(&w, 0x4000));
    memset(w.p, 0xee, 0x4000);
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 0x4000, w.fd, TM3_OK);
    if (!rc) rc = dma_desc(c, 1, 0, 0x1fe000, 0x2001, 0);
    if (!rc) rc = dma_refused(c, 0, TM3_E_DMA_RANGE, "SRAM range overflow by 1");
    if (!rc) rc = dma_desc(c, 1, 0, 0x1fe000, 0x2000, 0x2001);
    if (!rc) rc = dma_refused(c, TM3_DMA_CTRL_TO_HOST, TM3_E_DMA_RANGE, "window overflow by 1");
    if (!rc) rc = sram_get(c, 1, 0x1fe000, got, sizeof got);
    if (!rc) rc = same_bytes(got, pat, sizeof pat, "SRAM after refused starts");
    for (size_t i = 0; i < 0x4000 && !rc; i++)
        if (w.p[i] != 0xee) rc = failf("window byte 0x%zx changed by a refused start", i);
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* Encode a REG_WRITE frame into buf; returns its length. */
static size_t enc_write(struct conn *c, uint8_t *buf, uint16_t *id, uint32_t off, uint32_t w, uint64_t v)
{
    uint8_t pl[16];
    *id = new_id(c);
    return frame_encode(buf, 32, *id, TM3_CMD_REG_WRITE, 0, 0, 0, pl, pl_2x32_64(pl, off, w, v));
}

/* Read the replies of a batch and check each status. */
static int batch_replies(struct conn *c, int n, const uint16_t *ids, const uint16_t *cmds,
                         const uint32_t *want, const char *const *what)
{
    for (int i = 0; i < n; i++) {
        struct frame f;
        if (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, ids[i], cmds[i]) < 0)
            return failctx(what[i]);
        if (i > 0 && want[i] == TM3_E_DMA_BUSY && f.h.status == TM3_OK)
            return failf("%s: got OK, expected E_DMA_BUSY: the 2 MiB transfer started by the "
                         "same write() had already finished, so the board does not move data "
                         "in chunks while serving requests (spec §5)", what[i]);
        TRY(check_reply(what[i], &f, cmds[i], want[i]));
    }
    return 0;
}

/* One REG_WRITE of a batch: 4 bytes of value at off, the status wanted, what it is. */
struct batch_write {
    uint32_t off;
    uint64_t value;
    uint32_t want;
    const char *what;
};

enum { BATCH_MAX = 4 };

/* Send n (<= BATCH_MAX) 4-byte REG_WRITEs in one write() and check each reply in turn. */
static int write_batch(struct conn *c, int n, const struct batch_write *w)
{
    uint8_t buf[BATCH_MAX * 32];
    uint16_t ids[BATCH_MAX], cmds[BATCH_MAX];
    uint32_t want[BATCH_MAX];
    const char *what[BATCH_MAX];
    size_t len = 0;
    if (n > BATCH_MAX) return failf("write_batch: %d writes, at most %d", n, BATCH_MAX);
    for (int i = 0; i < n; i++) {
        len += enc_write(c, buf + len, &ids[i], w[i].off, 4, w[i].value);
        cmds[i] = TM3_CMD_REG_WRITE;
        want[i] = w[i].want;
        what[i] = w[i].what;
    }
    TRY(send_bytes(c, buf, len, -1));
    return batch_replies(c, n, ids, cmds, want, what);
}

/* While a 2 MiB transfer runs, START, descriptor writes and UNMAP are E_DMA_BUSY. */
static int case_dma_busy(struct conn *c)
{
    struct win w;
    uint8_t buf[256];
    uint16_t ids[5];
    const uint16_t cmd_a[3] = {TM3_CMD_REG_WRITE, TM3_CMD_REG_WRITE, TM3_CMD_REG_WRITE};
    const uint16_t cmd_b[5] = {TM3_CMD_REG_WRITE, TM3_CMD_WINDOW_UNMAP, TM3_CMD_REG_WRITE,
                               TM3_CMD_REG_WRITE, TM3_CMD_REG_WRITE};
    const uint32_t want[5] = {TM3_OK, TM3_E_DMA_BUSY, TM3_E_DMA_BUSY, TM3_E_DMA_BUSY, TM3_E_DMA_BUSY};
    const char *const what_a[3] = {"DMA_CTRL START (2 MiB)", "second DMA_CTRL START while busy",
                                   "DMA_LEN write while busy"};
    const char *const what_b[5] = {"DMA_CTRL START|TO_HOST (2 MiB)", "WINDOW_UNMAP of the busy window",
                                   "DMA_WINDOW write while busy", "DMA_SRAM_ADDR write while busy",
                                   "RUN_CTRL START (chip 0 ready) while a transfer runs"};
    uint64_t cyc0, cyc1, run_status0 = 0;
    uint32_t st, prm[8];
    TRY(clear_errors(c));
    TRY(reset_all_chips(c));
    lt_params(prm, 1, 0, 0x1000, 0, 1, 0); /* chip 0 ready, so a run start is only DMA-busy */
    TRY(chip_setup(c, 0, TM3_ROLE_LINKTEST, prm));
    TRY(wr(c, creg(0, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    TRY(win_new(&w, MIB2));
    fill_pattern(w.p, MIB2, 5);
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, MIB2, w.fd, TM3_OK);
    if (!rc) rc = dma_desc(c, 2, 0, 0, MIB2, 0);
    if (!rc) rc = rd(c, R_CYCLE, &cyc0);
    if (!rc) rc = rd(c, R_RUN_STATUS, &run_status0); /* the last run's, maybe another host's */
    if (!rc) {
        size_t n = enc_write(c, buf, &ids[0], R_DMA_CTRL, 4, TM3_DMA_CTRL_START);
        n += enc_write(c, buf + n, &ids[1], R_DMA_CTRL, 4, TM3_DMA_CTRL_START);
        n += enc_write(c, buf + n, &ids[2], R_DMA_LEN, 4, 0x1000);
        rc = send_bytes(c, buf, n, -1);
        if (!rc) rc = batch_replies(c, 3, ids, cmd_a, want, what_a);
    }
    if (!rc) rc = dma_wait(c, &st);
    if (!rc && st != TM3_DMA_STATUS_DONE)
        rc = failf("DMA_STATUS 0x%x after the transfer, expected DONE (0x2): "
                   "E_DMA_BUSY refusals must not change it", st);
    if (!rc) rc = expect_reg(c, R_DMA_LEN, MIB2, "(the busy DMA_LEN write must have no effect)");
    if (!rc) rc = expect_reg(c, R_DMA_DONE_BYTES, MIB2, NULL);
    if (!rc) rc = expect_reg(c, R_ERR_CODE, TM3_E_DMA_BUSY, NULL);
    if (!rc) rc = clear_errors(c);
    /* second transfer back to the window: unmap and other descriptor writes are busy */
    if (!rc) {
        uint8_t pl[8];
        memset(w.p, 0, MIB2);
        size_t n = enc_write(c, buf, &ids[0], R_DMA_CTRL, 4, TM3_DMA_CTRL_START | TM3_DMA_CTRL_TO_HOST);
        ids[1] = new_id(c);
        n += frame_encode(buf + n, 24, ids[1], TM3_CMD_WINDOW_UNMAP, 0, 0, 0, pl, pl_2x32(pl, 0, 0));
        n += enc_write(c, buf + n, &ids[2], R_DMA_WINDOW, 4, 1);
        n += enc_write(c, buf + n, &ids[3], R_DMA_SRAM, 4, 0x100);
        n += enc_write(c, buf + n, &ids[4], R_RUN_CTRL, 4, TM3_RUN_START);
        rc = send_bytes(c, buf, n, -1);
        if (!rc) rc = batch_replies(c, 5, ids, cmd_b, want, what_b);
    }
    if (!rc) rc = dma_wait(c, &st);
    if (!rc && st != TM3_DMA_STATUS_DONE) rc = failf("DMA_STATUS 0x%x, expected DONE (0x2)", st);
    if (!rc) rc = rd(c, R_CYCLE, &cyc1);
    if (!rc && cyc1 - cyc0 != 2 * (MIB2 / 4))
        rc = failf("CYCLE advanced by %" PRIu64 " for two 2 MiB transfers, expected %u", cyc1 - cyc0,
                   2 * (MIB2 / 4));
    if (!rc) {
        static uint8_t pat[MIB2];
        fill_pattern(pat, MIB2, 5);
        rc = same_bytes(w.p, pat, MIB2, "window after round trip through chip 2");
    }
    if (!rc) rc = expect_reg(c, R_DMA_WINDOW, 0, "(busy write must have no effect)");
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK); /* the busy unmap must have left it mapped */
    win_free(&w);
    if (!rc) rc = expect_reg(c, R_RUN_STATUS, run_status0, "(the busy RUN_CTRL START must not start a run)");
    if (!rc) rc = reset_all_chips(c);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* Completion: DMA_DONE event with CYCLE, CYCLE += ceil(len/4), status, done bytes. */
static int case_dma_irq_and_cycles(struct conn *c)
{
    const uint32_t lens[] = {1, 3, 4, 5, 0x1001, 0x10000};
    struct win w;
    TRY(clear_irqs(c));
    TRY(clear_errors(c));
    TRY(win_new(&w, 0x20000));
    int rc = map_x(c, 4, TM3_WIN_READ | TM3_WIN_WRITE, 0x20000, w.fd, TM3_OK);
    if (!rc) rc = wr(c, R_IRQ_ENABLE, TM3_IRQ_DMA_DONE | TM3_IRQ_DMA_ERROR);
    for (size_t i = 0; i < COUNT_OF(lens) && !rc; i++) {
        uint64_t c0, c1, v;
        struct event e;
        rc = rd(c, R_CYCLE, &c0);
        if (!rc) rc = rd(c, R_CYCLE, &v);
        if (!rc && v != c0) rc = failf("CYCLE moved from %" PRIu64 " to %" PRIu64 " with no activity", c0, v);
        if (!rc) rc = dma_xfer(c, 3, 4, 0x100, lens[i], 0x10, (i & 1) ? TM3_DMA_CTRL_TO_HOST | TM3_DMA_CTRL_IRQ : TM3_DMA_CTRL_IRQ);
        if (!rc) rc = wait_event(c, TM3_IRQ_DMA_DONE, IO_TIMEOUT_MS, &e);
        if (!rc) rc = rd(c, R_CYCLE, &c1);
        if (!rc && c1 - c0 != (lens[i] + 3) / 4)
            rc = failf("CYCLE advanced by %" PRIu64 " for a %u-byte transfer, expected %u", c1 - c0,
                       lens[i], (lens[i] + 3) / 4);
        if (!rc && e.cycle != c1)
            rc = failf("DMA_DONE event carries cycle %" PRIu64 ", CYCLE is %" PRIu64, e.cycle, c1);
        if (!rc && (e.irq_status & TM3_IRQ_DMA_ERROR))
            rc = failf("event irq_status 0x%x has DMA_ERROR after a good transfer", e.irq_status);
        if (!rc) rc = expect_reg(c, R_IRQ_STATUS, TM3_IRQ_DMA_DONE, NULL);
        if (!rc) rc = expect_reg(c, R_DMA_DONE_BYTES, lens[i], NULL);
        if (!rc) rc = expect_reg(c, R_DMA_CTRL, (i & 1) ? 0x6 : 0x4, "(START reads as BUSY, now idle)");
        if (!rc) rc = wr(c, R_IRQ_STATUS, 0);
        if (!rc) rc = expect_reg(c, R_IRQ_STATUS, TM3_IRQ_DMA_DONE, "after writing 0 (W1C)");
        if (!rc) rc = wr(c, R_IRQ_STATUS, TM3_IRQ_DMA_DONE);
        if (!rc) rc = expect_reg(c, R_IRQ_STATUS, 0, "after acknowledging DMA_DONE");
    }
    /* a refused start does not advance CYCLE */
    uint64_t c0 = 0, c1 = 0;
    if (!rc) rc = rd(c, R_CYCLE, &c0);
    if (!rc) rc = wr(c, R_DMA_LEN, 0);
    if (!rc) rc = dma_refused(c, 0, TM3_E_DMA_RANGE, "DMA_LEN 0");
    if (!rc) rc = rd(c, R_CYCLE, &c1);
    if (!rc && c1 != c0) rc = failf("a refused start advanced CYCLE by %" PRIu64, c1 - c0);
    if (!rc) rc = wr(c, R_IRQ_ENABLE, 0);
    if (!rc) rc = unmap_x(c, 4, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    if (!rc) rc = clear_irqs(c);
    return rc;
}

/* Without DMA_CTRL.IRQ nothing is raised; enabling a pending cause sends an event. */
static int case_irq_enable_pending(struct conn *c)
{
    struct win w;
    struct event e;
    TRY(clear_irqs(c));
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 4096, w.fd, TM3_OK);
    if (!rc) rc = wr(c, R_IRQ_ENABLE, 0xf);
    if (!rc) rc = dma_xfer(c, 0, 0, 0, 64, 0, 0);
    if (!rc) rc = expect_reg(c, R_IRQ_STATUS, 0, "after a transfer without DMA_CTRL.IRQ");
    if (!rc && c->nev) rc = failf("IRQ event (0x%x) after a transfer without DMA_CTRL.IRQ", c->ev[0].irq_status);
    if (!rc) rc = wr(c, R_IRQ_ENABLE, 0);
    if (!rc) rc = dma_go(c, TM3_DMA_CTRL_IRQ);
    if (!rc) rc = expect_reg(c, R_IRQ_STATUS, TM3_IRQ_DMA_DONE, "after a transfer with DMA_CTRL.IRQ");
    if (!rc && c->nev) rc = failf("IRQ event (0x%x) while IRQ_ENABLE is 0", c->ev[0].irq_status);
    if (!rc) rc = wr(c, R_IRQ_ENABLE, TM3_IRQ_DMA_DONE);
    if (!rc) rc = wait_event(c, TM3_IRQ_DMA_DONE, IO_TIMEOUT_MS, &e);
    if (!rc && e.irq_status != TM3_IRQ_DMA_DONE)
        rc = failf("event irq_status 0x%x, expected 0x1 (IRQ_STATUS at that moment)", e.irq_status);
    if (!rc) rc = wr(c, R_IRQ_STATUS, TM3_IRQ_DMA_DONE);
    if (!rc) rc = dma_go(c, TM3_DMA_CTRL_IRQ | TM3_DMA_CTRL_TO_HOST);
    if (!rc) rc = wait_event(c, TM3_IRQ_DMA_DONE, IO_TIMEOUT_MS, &e);
    if (!rc) rc = wr(c, R_IRQ_ENABLE, 0);
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_irqs(c);
    return rc;
}

/* Odd addresses, offsets and lengths move exactly the bytes asked for. */
static int case_dma_unaligned(struct conn *c)
{
    static uint8_t base[0x400], pat[0x400], got[0x400], want[0x400];
    struct win w;
    fill_pattern(base, sizeof base, 11);
    fill_pattern(pat, sizeof pat, 12);
    TRY(sram_put(c, 3, 0x7000, base, sizeof base));
    TRY(win_new(&w, 0x1000));
    memcpy(w.p + 5, pat, 7);
    int rc = map_x(c, 1, TM3_WIN_READ | TM3_WIN_WRITE, 0x1000, w.fd, TM3_OK);
    if (!rc) rc = dma_xfer(c, 3, 1, 0x7003, 7, 5, 0);
    memcpy(want, base, sizeof want);
    memcpy(want + 3, pat, 7);
    if (!rc) rc = sram_get(c, 3, 0x7000, got, sizeof got);
    if (!rc) rc = same_bytes(got, want, sizeof want, "SRAM after a 7-byte transfer to 0x7003");
    if (!rc) {
        memset(w.p, 0x5a, 0x1000);
        rc = dma_xfer(c, 3, 1, 0x7001, 0x1ff, 0x201, TM3_DMA_CTRL_TO_HOST);
    }
    for (size_t i = 0; i < 0x1000 && !rc; i++) {
        uint8_t e = (i >= 0x201 && i < 0x400) ? want[1 + i - 0x201] : 0x5a;
        if (w.p[i] != e) rc = failf("window byte 0x%zx is 0x%02x after SRAM->window, expected 0x%02x", i, w.p[i], e);
    }
    if (!rc) rc = unmap_x(c, 1, 0, TM3_OK);
    win_free(&w);
    return rc;
}

/* Each chip: 2 MiB random pattern window -> SRAM -> second window, bit-exact. */
static int case_dma_roundtrip(struct conn *c)
{
    struct win in, out;
    static uint8_t pat[MIB2];
    TRY(win_new(&in, MIB2));
    if (win_new(&out, MIB2) < 0) { win_free(&in); return -1; }
    int rc = map_x(c, 0, TM3_WIN_READ, MIB2, in.fd, TM3_OK);
    if (!rc) rc = map_x(c, 1, TM3_WIN_WRITE, MIB2, out.fd, TM3_OK);
    for (uint32_t chip = 0; chip < 4 && !rc; chip++) {
        fill_pattern(in.p, MIB2, 1000 + chip);
        rc = dma_xfer(c, chip, 0, 0, MIB2, 0, 0);
    }
    /* read back after all four are written: the chips' SRAMs are separate */
    for (uint32_t chip = 0; chip < 4 && !rc; chip++) {
        char what[64];
        memset(out.p, 0, MIB2);
        rc = dma_xfer(c, chip, 1, 0, MIB2, 0, TM3_DMA_CTRL_TO_HOST);
        fill_pattern(pat, MIB2, 1000 + chip);
        snprintf(what, sizeof what, "chip %u SRAM read back", chip);
        if (!rc) rc = same_bytes(out.p, pat, MIB2, what);
    }
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    if (!rc) rc = unmap_x(c, 1, 0, TM3_OK);
    win_free(&in); win_free(&out);
    return rc;
}

/* CHIP_INFO request; on OK fills info fields (chip, role, state, error, pid, sram). */
static int chip_info(struct conn *c, uint32_t chip, uint32_t rsv, uint32_t want, uint32_t info[8])
{
    uint8_t pl[8];
    char what[64];
    struct frame f;
    snprintf(what, sizeof what, "CHIP_INFO chip %u reserved %u", chip, rsv);
    TRY(call(c, what, TM3_CMD_CHIP_INFO, pl, pl_2x32(pl, chip, rsv), -1, want, &f));
    if (want == TM3_OK)
        for (int i = 0; i < 8; i++) info[i] = tm3_get_le32(f.pl + 4 * i);
    return 0;
}

/* The facts of CHIP_INFO equal the chip's registers. */
static int chip_info_matches(struct conn *c, uint32_t chip)
{
    uint32_t info[8];
    uint64_t role, state, err, pid;
    TRY(chip_info(c, chip, 0, TM3_OK, info));
    TRY(rd(c, creg(chip, C_LOADED_ROLE), &role));
    TRY(rd(c, creg(chip, C_STATE), &state));
    TRY(rd(c, creg(chip, C_ERROR), &err));
    TRY(rd(c, creg(chip, C_PID), &pid));
    if (info[0] != chip || info[1] != role || info[2] != state || info[3] != err ||
        info[4] != pid || info[5] != MIB2)
        return failf("CHIP_INFO %u = {chip %u role %u state %u error %u pid %u sram %u}, registers "
                     "say {role %" PRIu64 " state %" PRIu64 " error %" PRIu64 " pid %" PRIu64
                     " sram %u}", chip, info[0], info[1], info[2], info[3], info[4], info[5], role,
                     state, err, pid, MIB2);
    return 0;
}

static int case_chip_info(struct conn *c)
{
    uint32_t info[8], prm[8];
    TRY(chip_info(c, 4, 0, TM3_E_CHIP, info));
    TRY(chip_info(c, 0xffffffffu, 0, TM3_E_CHIP, info));
    TRY(chip_info(c, 0, 1, TM3_E_INVAL, info));
    TRY(reset_all_chips(c));
    for (uint32_t i = 0; i < 4; i++) TRY(chip_info_matches(c, i));
    lt_params(prm, 2, 0, 0x1000, 0, 1, 0);
    TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
    TRY(wr(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    TRY(chip_info_matches(c, 1));
    TRY(chip_info(c, 1, 0, TM3_OK, info));
    if (info[1] != 1 || info[2] != 1)
        return failf("CHIP_INFO after PROGRAM linktest: role %u state %u, expected 1 and 1 (ready)",
                     info[1], info[2]);
    TRY(chip_reset(c, 1));
    return chip_info_matches(c, 1);
}

/* CHIP_ERROR (optional, TM3_FEAT_CHIP_ERROR): fetch chip's text into text[128] and
 * check the reply's form: chip echoed, length < 128, printable bytes then NULs. */
static int chip_error(struct conn *c, uint32_t chip, uint32_t rsv, uint32_t want, uint32_t *error,
                      char text[128])
{
    uint8_t pl[8];
    char what[64];
    struct frame f;
    snprintf(what, sizeof what, "CHIP_ERROR chip %u reserved %u", chip, rsv);
    TRY(call(c, what, TM3_CMD_CHIP_ERROR, pl, pl_2x32(pl, chip, rsv), -1, want, &f));
    if (want != TM3_OK) return 0;
    uint32_t n = tm3_get_le32(f.pl + 8);
    if (tm3_get_le32(f.pl) != chip || n > 127 || tm3_get_le32(f.pl + 12) != 0)
        return failf("%s: reply chip %u length %u reserved %u, expected chip %u, length 0..127, reserved 0",
                     what, tm3_get_le32(f.pl), n, tm3_get_le32(f.pl + 12), chip);
    for (uint32_t i = 0; i < 128; i++) {
        uint8_t ch = f.pl[16 + i];
        if (i < n ? (ch < 0x20 || ch > 0x7e) : ch != 0)
            return failf("%s: text byte %u is 0x%02x (length %u: printable ASCII, then NULs)", what, i, ch, n);
    }
    if (error) *error = tm3_get_le32(f.pl + 4);
    memcpy(text, f.pl + 16, 128);
    return 0;
}

/* The features the board advertises (VERSION 1.0 reply) into *feat. */
static int board_features(struct conn *c, uint32_t *feat)
{
    uint8_t pl[16];
    struct frame f;
    TRY(call(c, "VERSION 1.0", TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, TM3_OK, &f));
    *feat = tm3_get_le32(f.pl + 8);
    return 0;
}

/* CHIP_ERROR: bad requests refused; no text on a fresh chip; a refused PROGRAM
 * leaves words naming the problem and CHIP_ERROR; an accepted PROGRAM and a RESET
 * clear them.  Without TM3_FEAT_CHIP_ERROR the command must be E_NO_CMD. */
static int chip_error_feature(struct conn *c, int *yes)
{
    uint32_t feat;
    TRY(board_features(c, &feat));
    *yes = (feat & TM3_FEAT_CHIP_ERROR) != 0;
    return 0;
}

static int case_chip_error_text(struct conn *c)
{
    uint8_t pl[32] = {0};
    char text[128];
    uint32_t err = 0, prm[8];
    int yes;
    TRY(chip_error_feature(c, &yes));
    if (!yes) {
        vlog("the board does not advertise TM3_FEAT_CHIP_ERROR: only E_NO_CMD is checked");
        return chip_error(c, 0, 0, TM3_E_NO_CMD, NULL, text);
    }
    static const size_t lens[] = {0, 4, 7, 9, 16};
    for (size_t i = 0; i < COUNT_OF(lens); i++) {
        char what[64];
        snprintf(what, sizeof what, "CHIP_ERROR with a %zu-byte payload", lens[i]);
        TRY(raw_call(c, what, (uint32_t)(16 + lens[i]), TM3_CMD_CHIP_ERROR, 0, 0, 0, pl, lens[i], -1, TM3_E_LEN));
    }
    TRY(chip_error(c, 4, 0, TM3_E_CHIP, NULL, text));
    TRY(chip_error(c, 0, 1, TM3_E_INVAL, NULL, text));
    TRY(reset_all_chips(c));
    for (uint32_t i = 0; i < 4; i++) {
        TRY(chip_error(c, i, 0, TM3_OK, &err, text));
        if (text[0] || err) return failf("CHIP_ERROR %u after RESET: error %u text \"%s\", expected none", i, err, text);
    }
    lt_params(prm, 1, 0, 0x1000, 16, 4, 16); /* DEST == itself */
    TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
    TRY(wr_st(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM, TM3_E_ROLE));
    TRY(chip_error(c, 1, 0, TM3_OK, &err, text));
    if (!text[0] || err != TM3_E_ROLE)
        return failf("CHIP_ERROR after a refused PROGRAM: error %u text \"%s\", expected %u and words", err,
                     text, TM3_E_ROLE);
    vlog("chip 1 refused PROGRAM saying \"%s\"", text);
    lt_params(prm, 2, 0, 0x1000, 0, 1, 0);
    TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
    TRY(wr(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    TRY(chip_error(c, 1, 0, TM3_OK, &err, text));
    if (text[0] || err) return failf("CHIP_ERROR after an accepted PROGRAM: error %u text \"%s\"", err, text);
    TRY(wr_st(c, creg(1, C_ROLE), 99, TM3_OK));
    TRY(wr_st(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM, TM3_E_ROLE));
    TRY(chip_reset(c, 1));
    TRY(chip_error(c, 1, 0, TM3_OK, &err, text));
    if (text[0] || err) return failf("CHIP_ERROR after RESET: error %u text \"%s\"", err, text);
    for (uint32_t p = 0; p < 8; p++) TRY(wr(c, creg(1, C_PARAM + 4 * p), 0));
    return wr(c, creg(1, C_ROLE), 0);
}

/* CHIP_CTRL accepts exactly PROGRAM or RESET. */
static int case_chip_ctrl_inval(struct conn *c)
{
    const uint32_t bad[] = {0, 3, 4, 5, 0x80, 0xffffffffu};
    TRY(clear_errors(c));
    for (uint32_t chip = 0; chip < 4; chip++)
        for (size_t i = 0; i < COUNT_OF(bad); i++)
            TRY(wr_st(c, creg(chip, C_CTRL), bad[i], TM3_E_INVAL));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_INVAL, NULL));
    return clear_errors(c);
}

/* PROGRAM with a blank or unknown role is E_ROLE; the chip stays blank. */
static int case_chip_program_bad_role(struct conn *c)
{
    const uint32_t roles[] = {0, 6, 99, 0xffffffffu};
    const uint32_t zero[8] = {0};
    TRY(reset_all_chips(c));
    for (size_t i = 0; i < COUNT_OF(roles); i++) {
        TRY(chip_setup(c, 2, roles[i], zero));
        TRY(wr_st(c, creg(2, C_CTRL), TM3_CHIP_CTRL_PROGRAM, TM3_E_ROLE));
        TRY(expect_reg(c, creg(2, C_STATE), 0, "(blank) after a refused PROGRAM"));
        TRY(expect_reg(c, creg(2, C_LOADED_ROLE), 0, "after a refused PROGRAM"));
    }
    return wr(c, creg(2, C_ROLE), 0);
}

/* Linktest refuses bad parameters: E_ROLE, CHIP_ERROR E_ROLE, role and state kept. */
static int case_chip_linktest_bad_params(struct conn *c)
{
    struct { uint32_t p[6]; const char *why; } bad[] = {
        {{1, 0, 0x1000, 16, 4, 16}, "DEST == itself"},
        {{4, 0, 0x1000, 16, 4, 16}, "DEST 4"},
        {{0xffffffffu, 0, 0x1000, 16, 4, 16}, "DEST 0xffffffff"},
        {{2, 4, 0x1000, 16, 4, 16}, "SRC misaligned (4)"},
        {{2, 1, 0x1000, 16, 4, 16}, "SRC misaligned (1)"},
        {{2, 0, 0x1003, 16, 4, 16}, "DST misaligned"},
        {{2, 0, 0x1000, 65537, 4, 16}, "WORDS 65537"},
        {{2, 0, 0x1000, 16, 0, 16}, "BURST 0"},
        {{2, 0, 0x1000, 16, 17, 16}, "BURST 17"},
        {{2, 0x1ff800, 0x1000, 0x101, 4, 16}, "SRC range beyond SRAM"},
        {{2, 0x200000, 0x1000, 1, 4, 16}, "SRC at 2 MiB"},
        {{2, 0, 0x1ff800, 16, 4, 0x101}, "DST range beyond SRAM"},
    };
    uint32_t prm[8];
    TRY(reset_all_chips(c));
    for (int pass = 0; pass < 2; pass++) {
        /* pass 0: chip 1 blank; pass 1: chip 1 ready with a good linktest */
        uint32_t state = pass ? 1 : 0, role = pass ? 1 : 0;
        if (pass) {
            lt_params(prm, 2, 0x1ff800, 0x1000, 0x100, 16, 0); /* limits are in range */
            TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
            TRY(wr(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
            TRY(expect_reg(c, creg(1, C_STATE), 1, "(ready) after PROGRAM"));
            TRY(expect_reg(c, creg(1, C_LOADED_ROLE), 1, "after PROGRAM"));
            TRY(expect_reg(c, creg(1, C_ERROR), 0, "after an accepted PROGRAM"));
        }
        for (size_t i = 0; i < COUNT_OF(bad); i++) {
            lt_params(prm, bad[i].p[0], bad[i].p[1], bad[i].p[2], bad[i].p[3], bad[i].p[4], bad[i].p[5]);
            TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
            if (wr_st(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM, TM3_E_ROLE) < 0) return failctx(bad[i].why);
            char why[96];
            snprintf(why, sizeof why, "after PROGRAM refused for %s", bad[i].why);
            TRY(expect_reg(c, creg(1, C_ERROR), TM3_E_ROLE, why));
            TRY(expect_reg(c, creg(1, C_STATE), state, why));
            TRY(expect_reg(c, creg(1, C_LOADED_ROLE), role, why));
        }
    }
    lt_params(prm, 2, 0, 0x1000, 0, 1, 0);
    TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
    TRY(wr(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    TRY(expect_reg(c, creg(1, C_ERROR), 0, "after an accepted PROGRAM"));
    TRY(chip_reset(c, 1));
    TRY(expect_reg(c, creg(1, C_ERROR), 0, "after RESET"));
    for (uint32_t p = 0; p < 8; p++) TRY(wr(c, creg(1, C_PARAM + 4 * p), 0));
    return wr(c, creg(1, C_ROLE), 0);
}

/* RUN_CTRL: no ready chip is E_NO_CHIPS, START|ABORT or other bits E_INVAL, ABORT idle OK. */
static int case_run_ctrl(struct conn *c)
{
    const uint32_t bad[] = {3, 4, 5, 8, 0x80000000u, 0xffffffffu};
    uint64_t rs, rc0;
    TRY(reset_all_chips(c));
    TRY(clear_irqs(c));
    TRY(rd(c, R_RUN_STATUS, &rs));
    TRY(rd(c, R_RUN_CYCLES, &rc0));
    TRY(wr_st(c, R_RUN_CTRL, TM3_RUN_START, TM3_E_NO_CHIPS));
    for (size_t i = 0; i < COUNT_OF(bad); i++) TRY(wr_st(c, R_RUN_CTRL, bad[i], TM3_E_INVAL));
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_ABORT));
    TRY(expect_reg(c, R_RUN_STATUS, rs, "(nothing may change without a run)"));
    TRY(expect_reg(c, R_RUN_CYCLES, rc0, "(nothing may change without a run)"));
    return expect_reg(c, R_IRQ_STATUS, 0, "(ABORT with no run raises nothing)");
}

/* One linktest ring run 0->1->2->3->0; returns its RUN_CYCLES.  timed 0: the run
 * is untimed (UNTIMED = 1), so its cycle counts are not checked. */
static int linktest_ring_run_x(struct conn *c, const uint8_t src[4][2048], uint64_t *cycles, int timed)
{
    static const uint8_t zero[2048];
    uint32_t prm[8];
    uint64_t c0, c1, rs;
    struct event e;
    for (uint32_t i = 0; i < 4; i++) {
        TRY(sram_put(c, i, 0x0, src[i], 2048));
        TRY(sram_put(c, i, 0x10000, zero, 2048));
        lt_params(prm, (i + 1) % 4, 0x0, 0x10000, 256, 4, 256);
        TRY(chip_setup(c, i, TM3_ROLE_LINKTEST, prm));
        TRY(wr(c, creg(i, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
        TRY(expect_reg(c, creg(i, C_STATE), 1, "(ready) after PROGRAM"));
    }
    TRY(clear_irqs(c));
    TRY(wr(c, R_IRQ_ENABLE, TM3_IRQ_RUN_DONE | TM3_IRQ_CHIP_FAULT));
    TRY(rd(c, R_CYCLE, &c0));
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_START));
    TRY(wait_event(c, TM3_IRQ_RUN_DONE | TM3_IRQ_CHIP_FAULT, RUN_TIMEOUT_MS, &e));
    if (e.irq_status & TM3_IRQ_CHIP_FAULT) {
        if (!(e.irq_status & TM3_IRQ_RUN_DONE)) TRY(wait_event(c, TM3_IRQ_RUN_DONE, RUN_TIMEOUT_MS, NULL));
        return failf("linktest run raised CHIP_FAULT (irq_status 0x%x)", e.irq_status);
    }
    TRY(rd(c, R_RUN_STATUS, &rs));
    if (rs != TM3_RUN_STATUS_DONE)
        return failf("RUN_STATUS 0x%" PRIx64 " after RUN_DONE, expected 0x2 (DONE)", rs);
    TRY(rd(c, R_RUN_CYCLES, cycles));
    TRY(rd(c, R_CYCLE, &c1));
    if (timed && *cycles == 0) return failf("RUN_CYCLES is 0 after a linktest run");
    if (timed && c1 - c0 != *cycles)
        return failf("CYCLE advanced by %" PRIu64 " during the run, RUN_CYCLES is %" PRIu64, c1 - c0, *cycles);
    if (timed && e.cycle != c1) return failf("RUN_DONE event cycle %" PRIu64 ", CYCLE %" PRIu64, e.cycle, c1);
    TRY(wr(c, R_IRQ_ENABLE, 0));
    for (uint32_t j = 0; j < 4; j++) {
        uint8_t got[2048];
        uint32_t p = (j + 3) % 4;
        TRY(expect_reg(c, creg(j, C_STATE), 1, "(ready) after the run"));
        TRY(sram_get(c, j, 0x10000, got, sizeof got));
        for (uint32_t k = 0; k < 256; k++) {
            uint64_t want = tm3_get_le64(src[p] + 8 * k) ^ ((uint64_t)(p + 1) * BYTE_X);
            uint64_t have = tm3_get_le64(got + 8 * k);
            if (have != want)
                return failf("chip %u DST word %u = 0x%016" PRIx64 ", expected chip %u's word XOR "
                             "0x%016" PRIx64 " = 0x%016" PRIx64, j, k, have, p,
                             (uint64_t)(p + 1) * BYTE_X, want);
        }
    }
    return 0;
}

static int linktest_ring_run(struct conn *c, const uint8_t src[4][2048], uint64_t *cycles)
{
    return linktest_ring_run_x(c, src, cycles, 1);
}

/* A real linktest ring run, twice: data exact, RUN_CYCLES reproducible. */
static int case_run_linktest(struct conn *c)
{
    static uint8_t src[4][2048];
    uint64_t cyc1, cyc2, rs;
    for (uint32_t i = 0; i < 4; i++) fill_pattern(src[i], sizeof src[i], 500 + i);
    TRY(reset_all_chips(c));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc1));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc2));
    if (cyc1 != cyc2)
        return failf("identical linktest runs took %" PRIu64 " and %" PRIu64 " cycles", cyc1, cyc2);
    vlog("linktest ring run: %" PRIu64 " cycles", cyc1);
    TRY(clear_irqs(c));
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_ABORT));
    TRY(rd(c, R_RUN_STATUS, &rs));
    if (rs != TM3_RUN_STATUS_DONE) return failf("ABORT with no run changed RUN_STATUS to 0x%" PRIx64, rs);
    TRY(expect_reg(c, R_IRQ_STATUS, 0, "(ABORT with no run raises nothing)"));
    TRY(expect_reg(c, R_RUN_CYCLES, cyc2, NULL));
    return reset_all_chips(c);
}

/* Program a long ring run (65536 words per chip, one word per message). */
static int long_ring_setup(struct conn *c)
{
    uint32_t prm[8];
    TRY(reset_all_chips(c));
    for (uint32_t i = 0; i < 4; i++) {
        lt_params(prm, (i + 1) % 4, 0, 0x80000, 65536, 1, 65536);
        TRY(chip_setup(c, i, TM3_ROLE_LINKTEST, prm));
        TRY(wr(c, creg(i, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    }
    return 0;
}

/* After a run ended by ABORT or disconnect: not RUNNING, no chip running. */
static int run_is_over(struct conn *c, const char *why)
{
    uint64_t rs;
    TRY(rd(c, R_RUN_STATUS, &rs));
    vlog("RUN_STATUS 0x%" PRIx64 " %s", rs, why);
    if (rs != TM3_RUN_STATUS_ABORTED && rs != TM3_RUN_STATUS_DONE) {
        /* for the report: does the run end later, or never? */
        long long t0 = now_ms();
        uint64_t later = rs;
        while ((later & TM3_RUN_STATUS_RUNNING) && now_ms() - t0 < IO_TIMEOUT_MS) {
            sleep_ms(2);
            TRY(rd(c, R_RUN_STATUS, &later));
        }
        char tail[96];
        if (later & TM3_RUN_STATUS_RUNNING) snprintf(tail, sizeof tail, "still RUNNING %d ms later", IO_TIMEOUT_MS);
        else snprintf(tail, sizeof tail, "0x%" PRIx64 " only %lld ms later", later, now_ms() - t0);
        return failf("RUN_STATUS 0x%" PRIx64 " %s, expected 0x4 (ABORTED) or 0x2 (DONE, if the run "
                     "had already ended) at once (%s)", rs, why, tail);
    }
    for (uint32_t i = 0; i < 4; i++) {
        uint64_t st;
        TRY(rd(c, creg(i, C_STATE), &st));
        if (st == TM3_CHIP_RUNNING) return failf("chip %u still running %s", i, why);
    }
    return 0;
}

/* A running chip refuses PROGRAM and RESET (E_CHIP_BUSY) while its run is on and
 * an ABORT has not failed to stop it; the run then ends by ABORT as usual. */
static int case_run_chip_busy(struct conn *c)
{
    const struct batch_write writes[4] = {
        {R_RUN_CTRL, TM3_RUN_START, TM3_OK, "RUN_CTRL START"},
        {creg(0, C_CTRL), TM3_CHIP_CTRL_RESET, TM3_E_CHIP_BUSY, "CHIP0_CTRL RESET during the run"},
        {creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM, TM3_E_CHIP_BUSY, "CHIP1_CTRL PROGRAM during the run"},
        {R_RUN_CTRL, TM3_RUN_ABORT, TM3_OK, "RUN_CTRL ABORT"}};
    TRY(long_ring_setup(c));
    TRY(clear_errors(c));
    TRY(write_batch(c, 4, writes));
    TRY(run_is_over(c, "after ABORT"));
    TRY(clear_irqs(c));
    TRY(clear_errors(c));
    return reset_all_chips(c);
}

/* The rules of an optional 4-byte RW register (LINK_LATENCY, SYNC_QUANTUM, UNTIMED). */
struct rw_rules {
    uint32_t off;
    uint64_t width_probe;       /* the value written at each wrong width */
    const uint64_t *bad_values; /* each written: E_INVAL */
    size_t n_bad;
    const uint64_t *good;       /* each written and read back */
    size_t n_good;
};

/* Wrong widths are E_REG_WIDTH, bad values E_INVAL and leave the register at now,
 * good values read back as written. */
static int rw_reg_rules(struct conn *c, const struct rw_rules *r, uint64_t now)
{
    static const uint32_t bad_widths[] = {0, 1, 2, 3, 8, 16};
    for (size_t k = 0; k < COUNT_OF(bad_widths); k++) {
        TRY(rd_x(c, r->off, bad_widths[k], TM3_E_REG_WIDTH, NULL));
        TRY(wr_x(c, r->off, bad_widths[k], r->width_probe, TM3_E_REG_WIDTH));
    }
    for (size_t k = 0; k < r->n_bad; k++) TRY(wr_st(c, r->off, r->bad_values[k], TM3_E_INVAL));
    TRY(expect_reg(c, r->off, now, "(refused writes change nothing)"));
    for (size_t k = 0; k < r->n_good; k++) {
        TRY(wr(c, r->off, r->good[k]));
        TRY(expect_reg(c, r->off, r->good[k], "after writing it"));
    }
    return 0;
}

/* An 8-byte RO register: other widths E_REG_WIDTH, writes E_REG_ACCESS (a 4-byte
 * write E_REG_WIDTH: the width is checked first), nothing changes, and its upper
 * half names no register. */
static int ro8_reg_rules(struct conn *c, uint32_t off)
{
    static const uint32_t bad_widths[] = {0, 1, 2, 3, 4, 16};
    uint64_t before, after;
    TRY(rd_x(c, off, 8, TM3_OK, &before));
    for (size_t w = 0; w < COUNT_OF(bad_widths); w++) TRY(rd_x(c, off, bad_widths[w], TM3_E_REG_WIDTH, NULL));
    TRY(wr_x(c, off, 8, before ^ 1, TM3_E_REG_ACCESS));
    TRY(wr_x(c, off, 8, 0, TM3_E_REG_ACCESS));
    TRY(wr_x(c, off, 4, 1, TM3_E_REG_WIDTH));
    TRY(rd_x(c, off, 8, TM3_OK, &after));
    if (after != before)
        return failf("%s changed 0x%" PRIx64 " -> 0x%" PRIx64 " by refused writes", rname(off), before, after);
    return rd_x(c, off + 4, 4, TM3_E_REG_OFFSET, NULL); /* inside the register */
}

/* During a (long ring) run a write of v to off, named what, is E_RUN_BUSY and
 * leaves it at now; the run ends by ABORT and the chips are reset. */
static int write_refused_during_run(struct conn *c, uint32_t off, uint64_t v, const char *what, uint64_t now)
{
    const struct batch_write writes[3] = {{R_RUN_CTRL, TM3_RUN_START, TM3_OK, "RUN_CTRL START"},
                                          {off, v, TM3_E_RUN_BUSY, what},
                                          {R_RUN_CTRL, TM3_RUN_ABORT, TM3_OK, "RUN_CTRL ABORT"}};
    TRY(long_ring_setup(c));
    TRY(clear_errors(c));
    TRY(write_batch(c, 3, writes));
    TRY(run_is_over(c, "after ABORT"));
    TRY(expect_reg(c, off, now, "(the write during the run was refused)"));
    TRY(clear_irqs(c));
    TRY(clear_errors(c));
    return reset_all_chips(c);
}

/* After a failed case: on a fresh connection stop any run, for the later cases.
 * The failure's message survives the reconnect (which clears it).  0 if the board
 * took the ABORT. */
static int recover_after_failure(struct conn *c)
{
    char why[sizeof g_msg];
    memcpy(why, g_msg, sizeof why);
    conn_abort(c);
    int rc = open_board(c) == 0 && wr(c, R_RUN_CTRL, TM3_RUN_ABORT) == 0 ? 0 : -1;
    memcpy(g_msg, why, sizeof g_msg);
    return rc;
}

/* After an optional register's checks (checks_rc) put off back to v and read it
 * back; if they failed, on a fresh connection stop any run and put it back anyway. */
static int put_back(struct conn *c, int checks_rc, uint32_t off, uint64_t v)
{
    if (checks_rc == 0) {
        TRY(wr(c, off, v));
        return expect_reg(c, off, v, "after putting it back");
    }
    if (recover_after_failure(c) == 0) (void)wr(c, off, v);
    return -1;
}

/* A register with reset value 0 (SYNC_QUANTUM, UNTIMED) reads 0 on a fresh board. */
static int reads_reset_zero(struct conn *c, uint32_t off, const char *name)
{
    uint64_t v;
    TRY(rd(c, off, &v));
    if (v != 0)
        return failf("%s reads %" PRIu64 " before any write, expected its reset value 0 (a fresh board)", name, v);
    return 0;
}

/* LINK_LATENCY's rules on a board that has it; orig is its value on entry. */
static int link_latency_checks(struct conn *c, uint64_t orig)
{
    static uint8_t src[4][2048];
    static const uint64_t bad_values[] = {0, 1025, 0x10000, 0xffffffffu, 1ull << 32 | 8};
    static const uint64_t good[] = {1, 1024, 8};
    const struct rw_rules rules = {R_LINK_LATENCY, 8, bad_values, COUNT_OF(bad_values), good, COUNT_OF(good)};
    TRY(rw_reg_rules(c, &rules, orig));
    /* It is every link's latency: a linktest ring run (each chip sends to the next)
     * lasts (M - 1) * beats + S + L cycles (§4, docs/architecture.md), so five more
     * cycles of latency make it exactly five cycles longer. */
    uint64_t cyc4, cyc9;
    for (uint32_t i = 0; i < 4; i++) fill_pattern(src[i], sizeof src[i], 700 + i);
    TRY(reset_all_chips(c));
    TRY(wr(c, R_LINK_LATENCY, 4));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc4));
    TRY(wr(c, R_LINK_LATENCY, 9));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc9));
    if (cyc9 != cyc4 + 5)
        return failf("a linktest ring run took %" PRIu64 " cycles with LINK_LATENCY 4 and %" PRIu64
                     " with 9, expected %" PRIu64 " (5 more)", cyc4, cyc9, cyc4 + 5);
    vlog("linktest ring run: %" PRIu64 " cycles at latency 4, %" PRIu64 " at 9", cyc4, cyc9);
    /* During a run a write is E_RUN_BUSY and changes nothing. */
    return write_refused_during_run(c, R_LINK_LATENCY, 2, "LINK_LATENCY = 2 during the run", 9);
}

/* LINK_LATENCY (optional, TM3_FEAT_LINK_LATENCY, spec §3): every inter-chip link's
 * latency in cycles, 1..1024.  It reads the board's start-up latency (4 on tm3emu
 * with its defaults; any value in range passes), writes read back, wrong widths are
 * E_REG_WIDTH, 0 and 1025 E_INVAL, a write changes the links' timing, and a write
 * during a run is E_RUN_BUSY.  The latency found is put back, for the later cases.
 * Without the feature the offset must name no register. */
static int case_link_latency(struct conn *c)
{
    uint32_t feat;
    uint64_t orig;
    TRY(board_features(c, &feat));
    if (!(feat & TM3_FEAT_LINK_LATENCY)) {
        vlog("the board does not advertise TM3_FEAT_LINK_LATENCY: only E_REG_OFFSET at 0x%03x is checked",
             R_LINK_LATENCY);
        TRY(reg_absent(c, R_LINK_LATENCY, 4, 4));
        return clear_errors(c);
    }
    TRY(rd(c, R_LINK_LATENCY, &orig));
    if (orig < 1 || orig > 1024)
        return failf("LINK_LATENCY reads %" PRIu64 " before any write, expected a latency in 1..1024", orig);
    vlog("LINK_LATENCY reads %" PRIu64 " (4 on a board started with tm3emu's defaults)", orig);
    return put_back(c, link_latency_checks(c, orig), R_LINK_LATENCY, orig);
}

/* Read chip's six run counters into v (SYNC_STEPS .. RUN_CPU_NS). */
static int chip_run_counters(struct conn *c, uint32_t chip, uint64_t v[CR_COUNT])
{
    for (uint32_t k = 0; k < CR_COUNT; k++) TRY(rd_x(c, crreg(chip, 8 * k), 8, TM3_OK, &v[k]));
    return 0;
}

/* The counters of a chip that took part in the last run (it ended): steps taken,
 * sleeps among the waits, and final (a second read gives the same). */
static int chip_took_part(struct conn *c, uint32_t chip, const char *run)
{
    uint64_t v[CR_COUNT], again[CR_COUNT];
    TRY(chip_run_counters(c, chip, v));
    TRY(chip_run_counters(c, chip, again));
    vlog("chip %u after %s: %" PRIu64 " steps, %" PRIu64 " waits, %" PRIu64 " sleeps, work %" PRIu64
         " ns, sync %" PRIu64 " ns, cpu %" PRIu64 " ns", chip, run, v[0], v[1], v[2], v[3], v[4], v[5]);
    if (v[0] == 0) return failf("CHIP%u_SYNC_STEPS is 0 after %s, in which the chip took part", chip, run);
    if (v[2] > v[1])
        return failf("CHIP%u_SYNC_SLEEPS %" PRIu64 " exceeds CHIP%u_SYNC_WAITS %" PRIu64 " after %s", chip, v[2],
                     chip, v[1], run);
    for (uint32_t k = 0; k < CR_COUNT; k++)
        if (again[k] != v[k])
            return failf("CHIP%u_%s read 0x%" PRIx64 ", then 0x%" PRIx64 " with no run between: the last run's "
                         "counters must be final", chip, cr_names[k], v[k], again[k]);
    return 0;
}

/* A chip that took no part in the last run reads 0 in every counter. */
static int chip_sat_out(struct conn *c, uint32_t chip, const char *run)
{
    uint64_t v[CR_COUNT];
    TRY(chip_run_counters(c, chip, v));
    for (uint32_t k = 0; k < CR_COUNT; k++)
        if (v[k])
            return failf("CHIP%u_%s reads %" PRIu64 " after %s, in which the chip took no part: expected 0", chip,
                         cr_names[k], v[k], run);
    return 0;
}

/* The run counters' rules on a board that has them (RUN_LATE, past the six, too
 * when have_late: TM3_FEAT_QUANTUM). */
static int chip_run_stats_checks(struct conn *c, int have_late)
{
    static uint8_t src[4][2048];
    static const uint8_t zero[2048];
    /* Each an 8-byte RO register (ro8_reg_rules). */
    TRY(clear_errors(c));
    for (uint32_t i = 0; i < 4; i++)
        for (uint32_t k = 0; k < CR_COUNT; k++) TRY(ro8_reg_rules(c, crreg(i, 8 * k)));
    /* past RUN_CPU_NS (RUN_LATE; with RUN_PROGRESS the block is full: past the last block) */
    TRY(rd_x(c, !have_late ? crreg(0, 0x30) : !(g_features & TM3_FEAT_RUN_PROGRESS) ? crreg(0, 0x38) : crreg(3, 0x40), 8,
             TM3_E_REG_OFFSET, NULL));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_REG_WIDTH, "(the first refusal of the reads above)"));
    TRY(clear_errors(c));
    /* After a ring run of all four chips, every chip has taken steps. */
    for (uint32_t i = 0; i < 4; i++) fill_pattern(src[i], sizeof src[i], 900 + i);
    uint64_t cycles;
    TRY(reset_all_chips(c));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cycles));
    for (uint32_t i = 0; i < 4; i++) TRY(chip_took_part(c, i, "a ring run of all four chips"));
    /* A ring 0 -> 1 -> 2 -> 0 with chip 3 blank: chip 3's counters of the run before
     * are gone (a run start zeroes every chip's), the others counted again. */
    uint32_t prm[8];
    TRY(chip_reset(c, 3));
    for (uint32_t i = 0; i < 3; i++) {
        TRY(sram_put(c, i, 0x0, src[i], 2048));
        TRY(sram_put(c, i, 0x10000, zero, 2048));
        lt_params(prm, (i + 1) % 3, 0x0, 0x10000, 256, 4, 256);
        TRY(chip_setup(c, i, TM3_ROLE_LINKTEST, prm));
        TRY(wr(c, creg(i, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    }
    struct event e;
    uint64_t rs;
    TRY(clear_irqs(c));
    TRY(wr(c, R_IRQ_ENABLE, TM3_IRQ_RUN_DONE | TM3_IRQ_CHIP_FAULT));
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_START));
    TRY(wait_event(c, TM3_IRQ_RUN_DONE, RUN_TIMEOUT_MS, &e));
    TRY(wr(c, R_IRQ_ENABLE, 0));
    TRY(rd(c, R_RUN_STATUS, &rs));
    if (rs != TM3_RUN_STATUS_DONE || (e.irq_status & TM3_IRQ_CHIP_FAULT))
        return failf("a three-chip linktest ring run ended with RUN_STATUS 0x%" PRIx64 ", IRQ 0x%x", rs, e.irq_status);
    for (uint32_t i = 0; i < 3; i++) TRY(chip_took_part(c, i, "a ring run of chips 0-2"));
    TRY(chip_sat_out(c, 3, "a ring run of chips 0-2"));
    /* During a run a chip's counters read 0 until its part ends: START, a read of
     * chip 0's SYNC_STEPS and ABORT in one write (a long ring run goes on until the
     * ABORT). */
    uint8_t buf[128], pl[8];
    uint16_t ids[3];
    struct frame f;
    TRY(long_ring_setup(c));
    TRY(clear_irqs(c));
    size_t n = enc_write(c, buf, &ids[0], R_RUN_CTRL, 4, TM3_RUN_START);
    ids[1] = new_id(c);
    n += frame_encode(buf + n, 24, ids[1], TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, crreg(0, CR_SYNC_STEPS), 8));
    n += enc_write(c, buf + n, &ids[2], R_RUN_CTRL, 4, TM3_RUN_ABORT);
    TRY(send_bytes(c, buf, n, -1));
    static const uint16_t cmds[3] = {TM3_CMD_REG_WRITE, TM3_CMD_REG_READ, TM3_CMD_REG_WRITE};
    static const char *const what[3] = {"RUN_CTRL START", "REG_READ CHIP0_SYNC_STEPS during the run",
                                        "RUN_CTRL ABORT"};
    uint64_t during = 0;
    for (int k = 0; k < 3; k++) {
        if (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, ids[k], cmds[k]) < 0) return failctx(what[k]);
        TRY(check_reply(what[k], &f, cmds[k], TM3_OK));
        if (k == 1) during = tm3_get_le64(f.pl);
    }
    TRY(run_is_over(c, "after ABORT"));
    if (during)
        return failf("CHIP0_SYNC_STEPS read %" PRIu64 " during a run, before the chip's part of it ended: "
                     "expected 0", during);
    TRY(clear_irqs(c));
    TRY(clear_errors(c));
    return reset_all_chips(c);
}

/* The run counters (optional, TM3_FEAT_RUN_STATS, spec §3): SYNC_STEPS,
 * SYNC_WAITS, SYNC_SLEEPS, RUN_WORK_NS, RUN_SYNC_NS, RUN_CPU_NS of each chip, at
 * 0x300 + 0x40*i + 0x00 .. 0x28, 8-byte RO: what the chip counted in the last run.
 * Only the rules are checked, not the timing values (wall and CPU time).  Without
 * the feature the offsets must name no register. */
static int case_chip_run_stats(struct conn *c)
{
    uint32_t feat;
    TRY(board_features(c, &feat));
    if (!(feat & TM3_FEAT_RUN_STATS)) {
        vlog("the board does not advertise TM3_FEAT_RUN_STATS: only E_REG_OFFSET at 0x%03x.. is checked",
             R_CHIP_RUN);
        for (uint32_t i = 0; i < 4; i++)
            for (uint32_t k = 0; k < CR_COUNT; k++) TRY(reg_absent(c, crreg(i, 8 * k), 8, 0));
        return clear_errors(c);
    }
    if (chip_run_stats_checks(c, (feat & TM3_FEAT_QUANTUM) != 0) == 0) return 0;
    (void)recover_after_failure(c);
    return -1;
}

/* Every chip's RUN_LATE after the last run must be 0 (it was exact). */
static int no_late(struct conn *c, const char *run)
{
    for (uint32_t i = 0; i < 4; i++) {
        uint64_t v;
        TRY(rd_x(c, crreg(i, CR_RUN_LATE), 8, TM3_OK, &v));
        if (v) return failf("CHIP%u_RUN_LATE reads %" PRIu64 " after %s: expected 0", i, v, run);
    }
    return 0;
}

/* SYNC_QUANTUM's and RUN_LATE's rules on a board that has them; SYNC_QUANTUM reads
 * 0 on entry.  have_latency: the board has LINK_LATENCY too. */
static int quantum_checks(struct conn *c, int have_latency)
{
    static uint8_t src[4][2048];
    static const uint64_t bad_values[] = {1048577, 0x200000, 0x7fffffff, 0xffffffffu, 1ull << 32, 1ull << 32 | 8};
    static const uint64_t good[] = {1048576, 1, 64, 0};
    const struct rw_rules rules = {R_SYNC_QUANTUM, 8, bad_values, COUNT_OF(bad_values), good, COUNT_OF(good)};
    TRY(rw_reg_rules(c, &rules, 0));
    /* RUN_LATE: each an 8-byte RO register at 0x30 of the chip's second block. */
    TRY(clear_errors(c));
    for (uint32_t i = 0; i < 4; i++) {
        TRY(ro8_reg_rules(c, crreg(i, CR_RUN_LATE)));
        if (!(g_features & TM3_FEAT_RUN_PROGRESS)) TRY(rd_x(c, crreg(i, CR_RUN_LATE + 8), 8, TM3_E_REG_OFFSET, NULL));
    }
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_REG_WIDTH, "(the first refusal of the reads above)"));
    TRY(clear_errors(c));
    /* A linktest ring run with 0 (exact channel clocks): nothing is handled late.
     * With the links' latency as the window: the same cycles, nothing late.  With
     * the largest window the ring's run fits one window, so the first message to
     * each chip is seen only after it: late on every chip, the data still right. */
    uint64_t cyc0, cyc;
    for (uint32_t i = 0; i < 4; i++) fill_pattern(src[i], sizeof src[i], 1100 + i);
    TRY(reset_all_chips(c));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc0));
    TRY(no_late(c, "a ring run with SYNC_QUANTUM 0"));
    if (have_latency) {
        uint64_t lat;
        TRY(rd(c, R_LINK_LATENCY, &lat));
        TRY(wr(c, R_SYNC_QUANTUM, lat));
        TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc));
        if (cyc != cyc0)
            return failf("a linktest ring run took %" PRIu64 " cycles with SYNC_QUANTUM 0 and %" PRIu64
                         " with SYNC_QUANTUM = LINK_LATENCY = %" PRIu64 ": expected the same", cyc0, cyc, lat);
        TRY(no_late(c, "a ring run with SYNC_QUANTUM = LINK_LATENCY"));
        vlog("linktest ring run: %" PRIu64 " cycles exact and with a %" PRIu64 "-cycle quantum", cyc0, lat);
    }
    TRY(wr(c, R_SYNC_QUANTUM, 1048576));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc));
    for (uint32_t i = 0; i < 4; i++) {
        uint64_t v;
        TRY(rd_x(c, crreg(i, CR_RUN_LATE), 8, TM3_OK, &v));
        if (v == 0)
            return failf("CHIP%u_RUN_LATE reads 0 after a ring run with SYNC_QUANTUM 1048576, in which the chip "
                         "received messages sent in the same window: expected > 0", i);
        vlog("chip %u: %" PRIu64 " messages late with SYNC_QUANTUM 1048576 (run of %" PRIu64 " cycles)", i, v, cyc);
    }
    /* During a run a write is E_RUN_BUSY and changes nothing. */
    TRY(wr(c, R_SYNC_QUANTUM, 0));
    return write_refused_during_run(c, R_SYNC_QUANTUM, 64, "SYNC_QUANTUM = 64 during the run", 0);
}

/* SYNC_QUANTUM and RUN_LATE (optional, TM3_FEAT_QUANTUM, spec §3): the chips'
 * temporal decoupling window in cycles, 0 (exact channel clocks) .. 1048576, reset
 * 0, 4-byte RW; wrong widths E_REG_WIDTH, 1048577 and up E_INVAL, a write during a
 * run E_RUN_BUSY; and per chip the 8-byte RO count of messages handled late in the
 * last run, 0 when the run was exact.  SYNC_QUANTUM is put back to 0 at the end.
 * Without the feature the offsets must name no register. */
static int case_sync_quantum(struct conn *c)
{
    uint32_t feat;
    TRY(board_features(c, &feat));
    if (!(feat & TM3_FEAT_QUANTUM)) {
        vlog("the board does not advertise TM3_FEAT_QUANTUM: only E_REG_OFFSET at 0x%03x and 0x%03x + 0x40*i is "
             "checked", R_SYNC_QUANTUM, crreg(0, CR_RUN_LATE));
        TRY(reg_absent(c, R_SYNC_QUANTUM, 4, 0));
        for (uint32_t i = 0; i < 4; i++) TRY(reg_absent(c, crreg(i, CR_RUN_LATE), 8, 0));
        return clear_errors(c);
    }
    TRY(reads_reset_zero(c, R_SYNC_QUANTUM, "SYNC_QUANTUM"));
    return put_back(c, quantum_checks(c, (feat & TM3_FEAT_LINK_LATENCY) != 0), R_SYNC_QUANTUM, 0);
}

/* UNTIMED's rules on a board that has it; UNTIMED reads 0 on entry. */
static int untimed_checks(struct conn *c)
{
    static uint8_t src[4][2048];
    static const uint64_t bad_values[] = {2, 3, 0xff, 0x80000000u, 0xffffffffu, 1ull << 32, 1ull << 32 | 1};
    static const uint64_t good[] = {1, 0, 1};
    const struct rw_rules rules = {R_UNTIMED, 1, bad_values, COUNT_OF(bad_values), good, COUNT_OF(good)};
    TRY(rw_reg_rules(c, &rules, 0));
    TRY(wr(c, R_UNTIMED, 0));
    TRY(clear_errors(c));
    /* An untimed linktest ring run does the same work: every word arrives,
     * transformed, and the run ends DONE with the chips ready (its cycle counts
     * mean nothing and are not checked).  Twice, then a timed run after it takes
     * exactly the cycles of the timed run before it. */
    uint64_t cyc0, cyc, ucyc;
    for (uint32_t i = 0; i < 4; i++) fill_pattern(src[i], sizeof src[i], 1300 + i);
    TRY(reset_all_chips(c));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc0));
    TRY(wr(c, R_UNTIMED, 1));
    for (int k = 0; k < 2; k++) TRY(linktest_ring_run_x(c, (const uint8_t (*)[2048])src, &ucyc, 0));
    vlog("untimed linktest ring run: RUN_CYCLES %" PRIu64 " (meaningless), %" PRIu64 " timed", ucyc, cyc0);
    TRY(expect_reg(c, R_UNTIMED, 1, "(a run does not change it)"));
    TRY(wr(c, R_UNTIMED, 0));
    TRY(linktest_ring_run(c, (const uint8_t (*)[2048])src, &cyc));
    if (cyc != cyc0)
        return failf("a timed linktest ring run took %" PRIu64 " cycles before untimed runs and %" PRIu64
                     " after them: expected the same", cyc0, cyc);
    /* During a run a write is E_RUN_BUSY and changes nothing. */
    return write_refused_during_run(c, R_UNTIMED, 1, "UNTIMED = 1 during the run", 0);
}

/* UNTIMED (optional, TM3_FEAT_UNTIMED, spec §3): 0 (timed, reset) or 1 (untimed:
 * the chips do the same work and model no time), 4-byte RW; wrong widths
 * E_REG_WIDTH, other values E_INVAL, a write during a run E_RUN_BUSY; an untimed
 * linktest ring run moves every word, and timed runs after it are as before.
 * UNTIMED is put back to 0 at the end.  Without the feature the offset must name no
 * register. */
static int case_untimed(struct conn *c)
{
    uint32_t feat;
    TRY(board_features(c, &feat));
    if (!(feat & TM3_FEAT_UNTIMED)) {
        vlog("the board does not advertise TM3_FEAT_UNTIMED: only E_REG_OFFSET at 0x%03x is checked", R_UNTIMED);
        TRY(reg_absent(c, R_UNTIMED, 4, 0));
        return clear_errors(c);
    }
    TRY(reads_reset_zero(c, R_UNTIMED, "UNTIMED"));
    return put_back(c, untimed_checks(c), R_UNTIMED, 0);
}

/* START then ABORT in one write: the run ends at once and RUN_DONE is raised. */
static int case_run_abort(struct conn *c)
{
    const struct batch_write writes[2] = {{R_RUN_CTRL, TM3_RUN_START, TM3_OK, "RUN_CTRL START"},
                                          {R_RUN_CTRL, TM3_RUN_ABORT, TM3_OK, "RUN_CTRL ABORT right after START"}};
    TRY(long_ring_setup(c));
    TRY(clear_irqs(c));
    TRY(wr(c, R_IRQ_ENABLE, TM3_IRQ_RUN_DONE));
    TRY(write_batch(c, 2, writes));
    TRY(run_is_over(c, "after ABORT"));
    TRY(wait_event(c, TM3_IRQ_RUN_DONE, IO_TIMEOUT_MS, NULL));
    TRY(wr(c, R_IRQ_ENABLE, 0));
    TRY(clear_irqs(c));
    return reset_all_chips(c);
}

/* A host that leaves during a run: the run is aborted, chips keep their roles. */
static int case_disconnect_mid_run(struct conn *c)
{
    uint8_t buf[64];
    uint16_t id;
    TRY(long_ring_setup(c));
    size_t n = enc_write(c, buf, &id, R_RUN_CTRL, 4, TM3_RUN_START);
    TRY(send_bytes(c, buf, n, -1));
    conn_abort(c);
    TRY(open_board(c));
    TRY(run_is_over(c, "after the host left mid-run"));
    for (uint32_t i = 0; i < 4; i++)
        TRY(expect_reg(c, creg(i, C_LOADED_ROLE), TM3_ROLE_LINKTEST, "(chip roles persist across hosts)"));
    TRY(clear_irqs(c));
    return reset_all_chips(c);
}

/* A linktest chip that receives more than EXPECT stops with an error; error chips sit runs out. */
static int case_run_role_error(struct conn *c)
{
    uint32_t prm[8];
    uint64_t rs, err, code, st;
    struct event e;
    TRY(reset_all_chips(c));
    TRY(clear_errors(c));
    TRY(clear_irqs(c));
    lt_params(prm, 1, 0, 0x1000, 16, 4, 0); /* chip 0 sends 16 words to chip 1 */
    TRY(chip_setup(c, 0, TM3_ROLE_LINKTEST, prm));
    TRY(wr(c, creg(0, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    lt_params(prm, 0, 0, 0x1000, 0, 1, 8);  /* chip 1 expects only 8 */
    TRY(chip_setup(c, 1, TM3_ROLE_LINKTEST, prm));
    TRY(wr(c, creg(1, C_CTRL), TM3_CHIP_CTRL_PROGRAM));
    TRY(wr(c, R_IRQ_ENABLE, TM3_IRQ_RUN_DONE));
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_START));
    TRY(wait_event(c, TM3_IRQ_RUN_DONE, RUN_TIMEOUT_MS, &e));
    TRY(wr(c, R_IRQ_ENABLE, 0));
    TRY(rd(c, R_RUN_STATUS, &rs));
    if (rs != TM3_RUN_STATUS_DONE && rs != TM3_RUN_STATUS_ABORTED)
        return failf("RUN_STATUS 0x%" PRIx64 " after the run ended, expected DONE or ABORTED", rs);
    TRY(rd(c, creg(1, C_STATE), &st));
    TRY(rd(c, creg(1, C_ERROR), &err));
    if (st != TM3_CHIP_ERROR || err == 0)
        return failf("chip 1 received 16 words with EXPECT 8: CHIP_STATE %" PRIu64 " CHIP_ERROR %" PRIu64
                     ", expected state 3 (error) and a nonzero error", st, err);
    TRY(rd(c, R_IRQ_STATUS, &st));
    if (!(st & TM3_IRQ_CHIP_FAULT)) return failf("IRQ_STATUS 0x%" PRIx64 " lacks CHIP_FAULT after a role error", st);
    TRY(rd(c, R_ERR_STATUS, &st));
    if (!(st & TM3_ERR_CHIP)) return failf("ERR_STATUS 0x%" PRIx64 " lacks CHIP after a role error", st);
    TRY(rd(c, R_ERR_CODE, &code));
    if ((code >> 16 & 0xff) != 2 || (code & 0xffff) != (err & 0xffff))
        return failf("ERR_CODE 0x%" PRIx64 " after chip 1's role error (CHIP_ERROR %" PRIu64 "), expected "
                     "0x%" PRIx64 " (the error | (chip + 1) << 16)", code, err, (err & 0xffff) | 2u << 16);
    TRY(chip_info_matches(c, 1));
    int yes;
    TRY(chip_error_feature(c, &yes));
    if (yes) { /* the role said why in words */
        char text[128];
        uint32_t e2;
        TRY(chip_error(c, 1, 0, TM3_OK, &e2, text));
        if (!text[0] || e2 != err)
            return failf("CHIP_ERROR of chip 1 after its role error: error %u text \"%s\", expected %" PRIu64
                         " and words", e2, text, err);
        vlog("chip 1 stopped saying \"%s\"", text);
    }
    TRY(chip_reset(c, 0));
    TRY(wr_st(c, R_RUN_CTRL, TM3_RUN_START, TM3_E_NO_CHIPS)); /* chip 1 in error sits out */
    TRY(chip_reset(c, 1));
    TRY(expect_reg(c, creg(1, C_ERROR), 0, "after RESET"));
    TRY(clear_irqs(c));
    return clear_errors(c);
}

/* Is pid the board's process (socket peer) or one of its descendants? */
static int belongs_to_board(struct conn *c, pid_t pid)
{
    struct ucred cr;
    socklen_t len = sizeof cr;
    if (g_board_pid > 0) cr.pid = g_board_pid; /* named by --board-pid (over USB no peer is the board) */
    else if (getsockopt(c->fd, SOL_SOCKET, SO_PEERCRED, &cr, &len) < 0 || cr.pid <= 0) return 0;
    for (int depth = 0; depth < 16 && pid > 1; depth++) {
        char path[64];
        snprintf(path, sizeof path, "/proc/%d/stat", (int)pid);
        FILE *f = fopen(path, "r");
        if (!f) return 0;
        int ppid = 0;
        int ok = fscanf(f, "%*d (%*[^)]) %*c %d", &ppid) == 1;
        fclose(f);
        if (!ok) return 0;
        if (ppid == cr.pid) return 1;
        pid = ppid;
    }
    return 0;
}

/* Wait until a chip's CHIP_STATE reads `state`. */
static int wait_chip_state(struct conn *c, uint32_t chip, uint64_t state)
{
    long long dl = now_ms() + IO_TIMEOUT_MS;
    uint64_t v;
    for (;;) {
        TRY(rd(c, creg(chip, C_STATE), &v));
        if (v == state) return 0;
        if (now_ms() > dl)
            return failf("chip %u CHIP_STATE %" PRIu64 ", expected %" PRIu64 " within %d ms", chip, v,
                         state, IO_TIMEOUT_MS);
        sleep_ms(5);
    }
}

/* Kill a chip's process: dead state, sticky CHIP error, CHIP_FAULT, E_CHIP_DEAD, RESET respawns. */
static int case_chip_fault(struct conn *c)
{
    uint32_t prm[8], info[8];
    uint64_t pid, npid;
    struct win w;
    struct event e;
    TRY(reset_all_chips(c));
    TRY(clear_errors(c));
    TRY(clear_irqs(c));
    if (conf_usb_is_usb(g_board) && !g_board_pid) {
        snprintf(g_msg, sizeof g_msg, "over USB the board's process is named by --board-pid PID");
        return 1; /* skipped: no socket peer to check CHIP_PID against */
    }
    TRY(wr(c, R_IRQ_ENABLE, TM3_IRQ_CHIP_FAULT));
    TRY(rd(c, creg(2, C_PID), &pid));
    if (pid == 0 || !belongs_to_board(c, (pid_t)pid))
        return failf("CHIP2_PID %" PRIu64 " is not a descendant of the board process (socket peer); "
                     "refusing to kill it", pid);
    /* Chips that share chip 2's process (spec §4: co-located chips report one pid)
     * die with it; ERR_CODE keeps the first, the lowest of them. */
    uint32_t mates = 0, first = TM3_NUM_CHIPS;
    for (uint32_t k = 0; k < TM3_NUM_CHIPS; k++) {
        uint64_t p;
        TRY(rd(c, creg(k, C_PID), &p));
        if (p == pid) {
            mates |= 1u << k;
            if (first == TM3_NUM_CHIPS) first = k;
        }
    }
    if (kill((pid_t)pid, SIGKILL) < 0) return failf("kill(%" PRIu64 ", SIGKILL): %s", pid, strerror(errno));
    TRY(wait_event(c, TM3_IRQ_CHIP_FAULT, IO_TIMEOUT_MS, &e));
    for (uint32_t k = 0; k < TM3_NUM_CHIPS; k++) {
        if (!(mates >> k & 1)) {
            uint64_t p;
            TRY(rd(c, creg(k, C_PID), &p));
            if (p == 0) return failf("chip %u (process %" PRIu64 " of its own) died with chip 2", k, p);
            continue;
        }
        TRY(wait_chip_state(c, k, TM3_CHIP_DEAD));
        TRY(expect_reg(c, creg(k, C_PID), 0, "(dead chip)"));
        TRY(expect_reg(c, creg(k, C_ERROR), TM3_E_CHIP_DEAD, "(a dead chip's error is E_CHIP_DEAD, spec §4)"));
    }
    TRY(expect_reg(c, R_ERR_STATUS, TM3_ERR_CHIP, "after a chip died"));
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_CHIP_DEAD | (first + 1) << 16,
                   "(E_CHIP_DEAD | (the first chip of chip 2's process + 1) << 16)"));
    TRY(chip_info(c, 2, 0, TM3_OK, info));
    if (info[2] != TM3_CHIP_DEAD || info[3] != TM3_E_CHIP_DEAD || info[4] != 0 || (int32_t)info[6] != -SIGKILL)
        return failf("CHIP_INFO of the killed chip: state %u error %u pid %u exit_status %d, expected 4, 16, 0, %d",
                     info[2], info[3], info[4], (int32_t)info[6], -SIGKILL);
    lt_params(prm, 3, 0, 0x1000, 0, 1, 0);
    TRY(chip_setup(c, 2, TM3_ROLE_LINKTEST, prm));
    TRY(wr_st(c, creg(2, C_CTRL), TM3_CHIP_CTRL_PROGRAM, TM3_E_CHIP_DEAD));
    TRY(wr_st(c, R_RUN_CTRL, TM3_RUN_START, TM3_E_NO_CHIPS)); /* dead chips sit runs out */
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 4096, w.fd, TM3_OK);
    if (!rc) rc = dma_desc(c, 2, 0, 0, 64, 0);
    if (!rc) rc = dma_refused(c, 0, TM3_E_CHIP_DEAD, "DMA to a dead chip");
    if (!rc) rc = dma_refused(c, TM3_DMA_CTRL_TO_HOST, TM3_E_CHIP_DEAD, "DMA from a dead chip");
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    TRY(rc);
    TRY(expect_reg(c, R_ERR_CODE, TM3_E_CHIP_DEAD | (first + 1) << 16, "(the first error is kept)"));
    TRY(chip_reset(c, 2));
    TRY(rd(c, creg(2, C_PID), &npid));
    if (npid == 0 || npid == pid || (kill((pid_t)npid, 0) < 0 && errno != EPERM))
        return failf("after RESET of a dead chip CHIP_PID is %" PRIu64 " (old %" PRIu64 "), expected a "
                     "new live process", npid, pid);
    TRY(chip_info_matches(c, 2));
    TRY(wr(c, R_IRQ_ENABLE, 0));
    TRY(clear_irqs(c));
    return clear_errors(c);
}

/* A second host gets one E_BOARD_BUSY frame and is closed; the first is undisturbed. */
static int case_board_busy(struct conn *c)
{
    struct conn b;
    struct frame f;
    TRY(wr(c, R_SCRATCH, 0xb05e));
    if (conf_usb_is_usb(g_board)) { /* §10: the second host's claim fails (EBUSY) */
        char err[256];
        int fd = -1, r = conf_usb_connect(g_board, &fd, NULL, err, sizeof err);
        if (r == 0) close(fd);
        if (r != -2) return failf("a second USB host claimed the board (%s)", r ? err : "claim succeeded");
        TRY(expect_reg(c, R_SCRATCH, 0xb05e, "(first host must be undisturbed)"));
        return wr(c, R_SCRATCH, 0);
    }
    TRY(sock_connect(&b));
    int r = read_frame(&b, &f, IO_TIMEOUT_MS);
    int rc = 0;
    if (r == 0) rc = failf("second connection closed without the E_BOARD_BUSY frame");
    else if (r < 0) rc = failctx("second connection");
    else if (f.h.status != TM3_E_BOARD_BUSY || f.h.id != 0 || f.h.command != 0 || f.plen ||
             (f.h.flags & TM3_MSGF_TYPE_MASK) != TM3_MSGF_REPLY)
        rc = failf("second connection got id %u command %u type %u %s, %u payload bytes; expected "
                   "id 0 command 0 reply E_BOARD_BUSY, no payload", f.h.id, f.h.command,
                   f.h.flags & TM3_MSGF_TYPE_MASK, stname(f.h.status), f.plen);
    if (!rc) rc = expect_closed(&b, "second connection after E_BOARD_BUSY");
    conn_abort(&b);
    TRY(rc);
    TRY(expect_reg(c, R_SCRATCH, 0xb05e, "(first host must be undisturbed)"));
    return wr(c, R_SCRATCH, 0);
}

/* Disconnect mid-transfer: the board aborts it, unmaps windows, IRQ_ENABLE 0, keeps the rest. */
static int case_disconnect_mid_transfer(struct conn *c)
{
    struct win w;
    uint8_t buf[64];
    uint16_t id;
    uint64_t st, done;
    TRY(wr(c, R_SCRATCH, 0x5ca7c4));
    TRY(wr(c, R_IRQ_ENABLE, TM3_IRQ_DMA_DONE | TM3_IRQ_RUN_DONE));
    TRY(win_new(&w, MIB2));
    fill_pattern(w.p, MIB2, 9);
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, MIB2, w.fd, TM3_OK);
    if (!rc) rc = map_x(c, 6, TM3_WIN_READ, 4096, w.fd, TM3_OK);
    if (!rc) rc = dma_desc(c, 1, 0, 0, MIB2, 0);
    if (!rc) {
        size_t n = enc_write(c, buf, &id, R_DMA_CTRL, 4, TM3_DMA_CTRL_START | TM3_DMA_CTRL_IRQ);
        rc = send_bytes(c, buf, n, -1);
    }
    conn_abort(c); /* abrupt close right after the START */
    win_free(&w);
    TRY(rc);
    TRY(open_board(c));
    TRY(rd(c, R_DMA_STATUS, &st));
    if (st & TM3_DMA_STATUS_BUSY) return failf("DMA_STATUS 0x%" PRIx64 " still BUSY after the host left", st);
    TRY(rd(c, R_DMA_DONE_BYTES, &done));
    if (st != (TM3_DMA_STATUS_ERROR | (uint64_t)TM3_E_INTERNAL << 16) &&
        !(st == TM3_DMA_STATUS_DONE && done == MIB2))
        return failf("DMA_STATUS 0x%" PRIx64 " (DONE_BYTES 0x%" PRIx64 ") after the host left "
                     "mid-transfer, expected 0x%x (ERROR, E_INTERNAL) or a completed transfer", st,
                     done, TM3_DMA_STATUS_ERROR | TM3_E_INTERNAL << 16);
    if (done > MIB2) return failf("DMA_DONE_BYTES 0x%" PRIx64 " exceeds the transfer", done);
    if (st & TM3_DMA_STATUS_ERROR) { /* cut short: a failed transfer (spec §3, §5) */
        uint64_t es, is;
        TRY(rd(c, R_ERR_STATUS, &es));
        TRY(rd(c, R_IRQ_STATUS, &is));
        if (!(es & TM3_ERR_DMA) || !(is & TM3_IRQ_DMA_ERROR))
            return failf("a transfer cut short by the disconnect left ERR_STATUS 0x%" PRIx64 " IRQ_STATUS 0x%" PRIx64
                         ", expected the DMA error class and DMA_ERROR (the START asked for an interrupt)", es, is);
    }
    TRY(expect_reg(c, R_IRQ_ENABLE, 0, "after the previous host disconnected"));
    TRY(expect_reg(c, R_SCRATCH, 0x5ca7c4, "(registers persist across hosts)"));
    TRY(dma_desc(c, 1, 0, 0, 16, 0));
    TRY(dma_refused(c, 0, TM3_E_WINDOW, "DMA from window 0 after the host that mapped it left"));
    for (uint32_t i = 0; i < 8; i++) TRY(unmap_x(c, i, 0, TM3_E_WINDOW));
    TRY(wr(c, R_SCRATCH, 0));
    TRY(clear_irqs(c));
    return clear_errors(c);
}

/* ---- tracing (spec §9; optional, TM3_FEAT_TRACE) --------------------------------- */

/* A TRACE request's fields (spec §9 table). */
struct treq {
    uint32_t op, links, chips, snap;
    uint64_t from, to, ring;
    uint32_t nkinds, rsv;
    uint16_t kinds[8];
};

static size_t pl_trace(uint8_t *p, const struct treq *q)
{
    tm3_put_le32(p, q->op); tm3_put_le32(p + 4, q->links); tm3_put_le32(p + 8, q->chips);
    tm3_put_le32(p + 12, q->snap); tm3_put_le64(p + 16, q->from); tm3_put_le64(p + 24, q->to);
    tm3_put_le64(p + 32, q->ring); tm3_put_le32(p + 40, q->nkinds); tm3_put_le32(p + 44, q->rsv);
    for (int i = 0; i < 8; i++) tm3_put_le16(p + 48 + 2 * i, q->kinds[i]);
    return 64;
}

/* TRACE with these fields and fd, demanding status want; st (may be NULL) gets the reply. */
static int trace_x(struct conn *c, const char *what, const struct treq *q, int fd, uint32_t want,
                   struct tm3_trace_status *st)
{
    uint8_t pl[64];
    struct frame f;
    TRY(call(c, what, TM3_CMD_TRACE, pl, pl_trace(pl, q), fd, want, &f));
    if (want == TM3_OK && st) {
        *st = (struct tm3_trace_status){tm3_get_le32(f.pl), tm3_get_le32(f.pl + 4), tm3_get_le64(f.pl + 8),
                                        tm3_get_le64(f.pl + 16), tm3_get_le64(f.pl + 24),
                                        tm3_get_le64(f.pl + 32), tm3_get_le64(f.pl + 40)};
        if (st->state > 1) return failf("%s: reply state %u, expected 0 or 1", what, st->state);
    }
    return 0;
}

/* Does the board advertise TRACE (VERSION reply features)?  *yes = 0 or 1. */
static int trace_feature(struct conn *c, int *yes)
{
    uint32_t feat;
    TRY(board_features(c, &feat));
    *yes = (feat & TM3_FEAT_TRACE) != 0;
    if (!*yes) {
        struct treq q = {.op = TM3_TRACE_OP_STATUS};
        TRY(trace_x(c, "TRACE on a board without TM3_FEAT_TRACE", &q, -1, TM3_E_NO_CMD, NULL));
        vlog("the board does not advertise TM3_FEAT_TRACE: TRACE cases only check E_NO_CMD");
    }
    return 0;
}

/* A parsed sink (spec §9): header, records in order, all fields in range. */
struct sink_view {
    struct tm3_trace_file_hdr h;
    uint64_t n, n_host, n_chip, per_link[16], max_end, min_cycle;
    uint64_t first_link_seen; /* link of the first record */
};

static int sink_parse(int fd, struct sink_view *v)
{
    memset(v, 0, sizeof *v);
    v->min_cycle = UINT64_MAX;
    struct stat st;
    if (fstat(fd, &st) < 0) return failf("fstat sink: %s", strerror(errno));
    size_t len = (size_t)st.st_size;
    if (len < 128) return failf("sink is %zu bytes, shorter than its 128-byte header", len);
    uint8_t *p = mmap(NULL, len, PROT_READ, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED) return failf("mmap sink: %s", strerror(errno));
    tm3_trace_file_hdr_decode(p, &v->h);
    int rc = 0;
    if (memcmp(v->h.magic, "TM3TRACE", 8) || v->h.format != 1 || v->h.hdr_bytes != 128)
        rc = failf("sink header: magic/format/hdr_bytes wrong (format %u, hdr_bytes %u)", v->h.format,
                   v->h.hdr_bytes);
    size_t off = 128;
    struct tm3_trace_rec prev = {0};
    while (!rc && off < len) {
        struct tm3_trace_rec r;
        if (len - off < 48) { rc = failf("sink: %zu bytes left at %zu, a record needs 48", len - off, off); break; }
        tm3_trace_rec_decode(p + off, &r);
        size_t size = 48 + ((r.caplen + 7u) & ~7u);
        if (r.caplen > 128 || size > len - off || r.link > 17) {
            rc = failf("sink record %" PRIu64 ": caplen %u link %u out of range", v->n, r.caplen, r.link);
            break;
        }
        /* Both host-link directions sort as link 16, with one frame number. */
        unsigned lk = r.link < 16 ? r.link : 16, plk = prev.link < 16 ? prev.link : 16;
        if (v->n && (r.cycle < prev.cycle ||
                     (r.cycle == prev.cycle && (lk < plk || (lk == plk && r.seq <= prev.seq))))) {
            rc = failf("sink record %" PRIu64 " (cycle %" PRIu64 " link %u seq %" PRIu64 ") is out of "
                       "(cycle, link, seq) order", v->n, r.cycle, r.link, r.seq);
            break;
        }
        if (r.link < 16) {
            if (r.src > 3 || r.dst > 3 || r.src == r.dst || r.link != r.src * 4 + r.dst || r.arrive < r.cycle ||
                r.offered > r.cycle || r.aux < 1) {
                rc = failf("sink record %" PRIu64 ": chip-link fields inconsistent", v->n);
                break;
            }
            v->n_chip++;
            v->per_link[r.link]++;
            if (r.arrive + 1 > v->max_end) v->max_end = r.arrive + 1;
        } else {
            if (r.src != (r.link == 16 ? 4 : 5) || r.dst != (r.link == 16 ? 5 : 4)) {
                rc = failf("sink record %" PRIu64 ": host-link src %u dst %u", v->n, r.src, r.dst);
                break;
            }
            v->n_host++;
        }
        if (!v->n) v->first_link_seen = r.link;
        if (r.cycle < v->min_cycle) v->min_cycle = r.cycle;
        prev = r;
        v->n++;
        off += size;
    }
    munmap(p, len);
    return rc;
}

/* Field checks: every bad value is E_INVAL, checked before the sink. */
static int case_trace_fields(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    struct tm3_trace_status st;
    const struct { const char *what; struct treq q; } bad[] = {
        {"TRACE op 0", {.op = 0}},
        {"TRACE op 4", {.op = 4}},
        {"TRACE op 0xffffffff", {.op = 0xffffffffu}},
        {"TRACE START reserved 1", {.op = 1, .rsv = 1}},
        {"TRACE START links bit 0 (chip 0 to itself)", {.op = 1, .links = 1}},
        {"TRACE START links bit 15 (chip 3 to itself)", {.op = 1, .links = 1u << 15}},
        {"TRACE START links bit 17", {.op = 1, .links = 1u << 17}},
        {"TRACE START chips 0x10", {.op = 1, .chips = 0x10}},
        {"TRACE START snap 129", {.op = 1, .snap = 129}},
        {"TRACE START to == from", {.op = 1, .from = 100, .to = 100}},
        {"TRACE START to < from", {.op = 1, .from = 100, .to = 50}},
        {"TRACE START ring 2^48 + 1", {.op = 1, .ring = (1ull << 48) + 1}},
        {"TRACE START nkinds 9", {.op = 1, .nkinds = 9}},
        {"TRACE START kinds[2] set with nkinds 2", {.op = 1, .nkinds = 2, .kinds = {1, 2, 3}}},
        {"TRACE STOP with links set", {.op = 2, .links = 2}},
        {"TRACE STATUS with ring set", {.op = 3, .ring = 5}},
    };
    for (size_t i = 0; i < COUNT_OF(bad); i++) TRY(trace_x(c, bad[i].what, &bad[i].q, -1, TM3_E_INVAL, NULL));
    const size_t lens[] = {0, 48, 63, 65};
    for (size_t i = 0; i < COUNT_OF(lens); i++) {
        uint8_t pl[80] = {0};
        char what[48];
        struct frame f;
        tm3_put_le32(pl, TM3_TRACE_OP_STATUS);
        snprintf(what, sizeof what, "TRACE with %zu payload bytes", lens[i]);
        TRY(call(c, what, TM3_CMD_TRACE, pl, lens[i], -1, TM3_E_LEN, &f));
    }
    struct treq status = {.op = TM3_TRACE_OP_STATUS}, stop = {.op = TM3_TRACE_OP_STOP};
    TRY(trace_x(c, "TRACE STATUS with no trace", &status, -1, TM3_OK, &st));
    if (st.state != 0) return failf("TRACE STATUS on a fresh session: state %u, expected 0", st.state);
    TRY(trace_x(c, "TRACE STOP with no trace (does nothing)", &stop, -1, TM3_OK, &st));
    if (st.state != 0) return failf("TRACE STOP with no trace: state %u, expected 0", st.state);
    return clear_errors(c);
}

/* TRACE START (sink fd, -1 over USB) at CYCLE cyc, a second START (fd2) refused,
 * STATUS, STOP, STATUS: the states of §9; *st the STOP reply. */
static int trace_start_stop(struct conn *c, const struct treq *start, int fd, int fd2, uint64_t cyc,
                            struct tm3_trace_status *st)
{
    struct treq status = {.op = TM3_TRACE_OP_STATUS}, stop = {.op = TM3_TRACE_OP_STOP};
    struct tm3_trace_status st2;
    TRY(trace_x(c, "TRACE START", start, fd, TM3_OK, st));
    if (st->state != 1 || st->start_cycle != cyc)
        return failf("TRACE START reply: state %u start_cycle %" PRIu64 ", expected 1 and CYCLE %" PRIu64, st->state,
                     st->start_cycle, cyc);
    TRY(trace_x(c, "a second TRACE START", start, fd2, TM3_E_TRACE, NULL));
    TRY(trace_x(c, "TRACE STATUS", &status, -1, TM3_OK, &st2));
    if (st2.state != 1) return failf("TRACE STATUS while on: state %u", st2.state);
    TRY(trace_x(c, "TRACE STOP", &stop, -1, TM3_OK, st));
    if (st->state != 0) return failf("TRACE STOP reply: state %u, expected 0", st->state);
    TRY(trace_x(c, "TRACE STATUS after STOP", &status, -1, TM3_OK, &st2));
    if (st2.state != 0) return failf("TRACE STATUS after STOP: state %u", st2.state);
    return 0;
}

/* The sink of trace_start_stop: the 6 host frames from the START reply to the STOP
 * request (START reply, second START and its refusal, STATUS and its reply, STOP),
 * COMPLETE, started at cyc. */
static int check_six_frames(const struct sink_view *v, const struct tm3_trace_status *st, uint64_t cyc)
{
    if (v->n != 6 || v->n_host != 6 || v->first_link_seen != 17)
        return failf("sink holds %" PRIu64 " records (%" PRIu64 " host frames, first on link %" PRIu64
                     "), expected the 6 host frames from the START reply to the STOP request", v->n, v->n_host,
                     v->first_link_seen);
    if (!(v->h.flags & TM3_TRACE_F_COMPLETE) || v->h.records != 6 || st->records != 6 || v->h.start_cycle != cyc)
        return failf("sink header flags 0x%x records %" PRIu64 " start %" PRIu64 ", STOP reply records %" PRIu64
                     ": expected COMPLETE, 6, %" PRIu64 ", 6", v->h.flags, v->h.records, v->h.start_cycle,
                     st->records, cyc);
    return 0;
}

/* Sinks: none, a pipe, a character device, a read-only file: E_TRACE; a memfd works,
 * a second START is E_TRACE; the sink records exactly the frames in between. */
static int case_trace_sink(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    struct treq start = {.op = TM3_TRACE_OP_START, .links = TM3_TRACE_HOST_BIT};
    struct tm3_trace_status st;
    int pfd[2] = {-1, -1}, rc = 0;
    struct win w, w2;
    TRY(win_new(&w, 4096));
    if (win_new(&w2, 4096) < 0) { win_free(&w); return -1; }
    char ro_path[64];
    snprintf(ro_path, sizeof ro_path, "/proc/self/fd/%d", w.fd);
    int ro = open(ro_path, O_RDONLY | O_CLOEXEC), dn = open("/dev/null", O_WRONLY | O_CLOEXEC);
    if (ro < 0 || dn < 0) rc = failf("open: %s", strerror(errno));
    if (!rc) rc = trace_x(c, "TRACE START without a sink", &start, -1, TM3_E_TRACE, NULL);
    if (!rc && pipe(pfd) < 0) rc = failf("pipe: %s", strerror(errno));
    if (!rc) rc = trace_x(c, "TRACE START with a pipe", &start, pfd[1], TM3_E_TRACE, NULL);
    if (!rc) rc = trace_x(c, "TRACE START with /dev/null", &start, dn, TM3_E_TRACE, NULL);
    if (!rc) rc = trace_x(c, "TRACE START with a read-only file", &start, ro, TM3_E_TRACE, NULL);
    struct treq bad = start;
    bad.snap = 200;
    if (!rc) rc = trace_x(c, "TRACE START snap 200 with no sink (fields first)", &bad, -1, TM3_E_INVAL, NULL);
    uint64_t cyc = 0;
    if (!rc) rc = rd(c, R_CYCLE, &cyc);
    if (!rc) rc = trace_start_stop(c, &start, w.fd, w2.fd, cyc, &st);
    struct sink_view v;
    if (!rc) rc = sink_parse(w.fd, &v);
    if (!rc) rc = check_six_frames(&v, &st, cyc);
    struct stat sb;
    if (!rc && (fstat(w.fd, &sb) < 0 || (uint64_t)sb.st_size != st.bytes))
        rc = failf("sink is %lld bytes, STOP reply says %" PRIu64, (long long)sb.st_size, st.bytes);
    if (pfd[0] >= 0) { close(pfd[0]); close(pfd[1]); }
    if (ro >= 0) close(ro);
    if (dn >= 0) close(dn);
    win_free(&w);
    win_free(&w2);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* A traced linktest ring: every message is recorded once, in order, and the
 * records span exactly RUN_CYCLES; a link filter keeps only its link. */
static int case_trace_linktest(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    static uint8_t src[4][2048];
    for (uint32_t i = 0; i < 4; i++) fill_pattern(src[i], sizeof src[i], 900 + i);
    struct treq stop = {.op = TM3_TRACE_OP_STOP};
    const uint32_t masks[2] = {TM3_TRACE_CHIP_LINKS, 1u << (0 * 4 + 1)};
    for (int k = 0; k < 2; k++) {
        struct treq start = {.op = TM3_TRACE_OP_START, .links = masks[k]};
        struct win w;
        struct tm3_trace_status st;
        struct sink_view v;
        uint64_t cycles = 0, c0 = 0;
        TRY(reset_all_chips(c));
        TRY(win_new(&w, 4096));
        int rc = trace_x(c, "TRACE START (chip links)", &start, w.fd, TM3_OK, &st);
        if (!rc) rc = rd(c, R_CYCLE, &c0);
        if (!rc) rc = linktest_ring_run(c, (const uint8_t (*)[2048])src, &cycles);
        if (!rc) rc = trace_x(c, "TRACE STOP", &stop, -1, TM3_OK, &st);
        if (!rc) rc = sink_parse(w.fd, &v);
        win_free(&w);
        TRY(rc);
        /* 256 words in bursts of 4: 64 messages on each link of the ring. */
        for (uint32_t l = 0; l < 16; l++) {
            uint64_t want = (masks[k] >> l & 1) && (l == 1 || l == 6 || l == 11 || l == 12) ? 64 : 0;
            if (v.per_link[l] != want)
                return failf("links 0x%x: %" PRIu64 " records on link %u->%u, expected %" PRIu64, masks[k],
                             v.per_link[l], l / 4, l % 4, want);
        }
        if (v.n_host) return failf("links 0x%x (no host bit): %" PRIu64 " host frames recorded", masks[k], v.n_host);
        if (v.min_cycle < c0 || v.max_end - v.min_cycle != cycles)
            return failf("records span cycles %" PRIu64 " .. %" PRIu64 " (trace started at %" PRIu64 "), the run "
                         "took %" PRIu64, v.min_cycle, v.max_end, c0, cycles);
    }
    return reset_all_chips(c);
}

/* START and STOP during a run are E_RUN_BUSY; STATUS works. */
static int case_trace_run_busy(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    struct treq start = {.op = TM3_TRACE_OP_START, .links = TM3_TRACE_HOST_BIT};
    struct treq status = {.op = TM3_TRACE_OP_STATUS}, stop = {.op = TM3_TRACE_OP_STOP};
    struct tm3_trace_status st;
    struct win w, w2;
    TRY(long_ring_setup(c));
    TRY(win_new(&w, 4096));
    if (win_new(&w2, 4096) < 0) { win_free(&w); return -1; }
    int rc = trace_x(c, "TRACE START", &start, w.fd, TM3_OK, &st);
    if (!rc) rc = clear_irqs(c);
    if (!rc) rc = wr(c, R_RUN_CTRL, TM3_RUN_START);
    if (!rc) rc = trace_x(c, "TRACE STOP during a run", &stop, -1, TM3_E_RUN_BUSY, NULL);
    if (!rc) rc = trace_x(c, "TRACE STATUS during a run", &status, -1, TM3_OK, &st);
    if (!rc && st.state != 1) rc = failf("TRACE STATUS during a traced run: state %u", st.state);
    if (!rc) rc = wr(c, R_RUN_CTRL, TM3_RUN_ABORT);
    if (!rc) rc = trace_x(c, "TRACE STOP after the run", &stop, -1, TM3_OK, &st);
    if (!rc) rc = wr(c, R_RUN_CTRL, TM3_RUN_START);
    if (!rc) rc = trace_x(c, "TRACE START during a run", &start, w2.fd, TM3_E_RUN_BUSY, NULL);
    if (!rc) rc = wr(c, R_RUN_CTRL, TM3_RUN_ABORT);
    win_free(&w);
    win_free(&w2);
    if (!rc) rc = clear_irqs(c);
    if (!rc) rc = clear_errors(c);
    if (!rc) rc = reset_all_chips(c);
    return rc;
}

/* A host that leaves ends its trace: the sink is complete, the next host has none. */
static int case_trace_disconnect(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    struct treq start = {.op = TM3_TRACE_OP_START}, status = {.op = TM3_TRACE_OP_STATUS};
    struct tm3_trace_status st;
    struct win w;
    TRY(win_new(&w, 4096));
    int rc = trace_x(c, "TRACE START", &start, w.fd, TM3_OK, &st);
    if (!rc) rc = wr(c, R_SCRATCH, 7);
    conn_close(c);
    if (!rc) rc = open_board(c);
    if (!rc) rc = trace_x(c, "TRACE STATUS after the tracing host left", &status, -1, TM3_OK, &st);
    if (!rc && st.state != 0) rc = failf("the next host finds a trace on (state %u)", st.state);
    /* Over USB the sink is in the device, which keeps it past the session (§10):
     * the next host reads what the board completed when the tracing host left. */
    if (!rc && c->usb && conf_usb_sink_fetch(c->usb, w.fd) != 0)
        rc = failf("the next host could not read the device's sink (SINK_SIZE, WINDOW_SEEK target 2)");
    struct sink_view v;
    if (!rc) rc = sink_parse(w.fd, &v);
    if (!rc && !(v.h.flags & TM3_TRACE_F_COMPLETE)) rc = failf("the sink was not completed when its host left");
    if (!rc && v.n_host < 3) rc = failf("the sink holds %" PRIu64 " host frames, expected at least 3", v.n_host);
    win_free(&w);
    if (!rc) rc = wr(c, R_SCRATCH, 0);
    return rc;
}

/* ---- the case table and main ------------------------------------------------------- */

/* ---- behaviours spec §1/§2/§5 settle (check order, clean close, re-negotiation) ---- */

/* Before VERSION the frame checks still come first, in the order of §1: flags,
 * command, length, then negotiation. */
static int case_frame_check_order(struct conn *c)
{
    uint8_t pl[16] = {0};
    TRY(raw_call(c, "unknown command 100 before VERSION", 16, 100, 0, 0, 0, NULL, 0, -1, TM3_E_NO_CMD));
    TRY(raw_call(c, "REG_READ with 4 payload bytes before VERSION", 20, TM3_CMD_REG_READ, 0, 0, 0, pl, 4, -1,
                 TM3_E_LEN));
    TRY(raw_call(c, "REG_READ with flags 0x100 before VERSION", 24, TM3_CMD_REG_READ, 0x100, 0, 0, pl, 8, -1,
                 TM3_E_FLAGS));
    TRY(raw_call(c, "unknown command 100 with reserved 1", 16, 100, 0, 1, 0, NULL, 0, -1, TM3_E_FLAGS));
    TRY(raw_call(c, "unknown command 100 with 4 payload bytes", 20, 100, 0, 0, 0, pl, 4, -1, TM3_E_NO_CMD));
    TRY(raw_call(c, "REG_READ with 4 payload bytes and status 1", 20, TM3_CMD_REG_READ, 0, 0, 1, pl, 4, -1,
                 TM3_E_FLAGS));
    TRY(rd_x(c, R_ID, 4, TM3_E_NOT_NEGOTIATED, NULL)); /* none of it negotiated the session */
    return negotiate(c);
}

/* After E_FRAME the host reads the reply and then a clean end of stream, even with
 * bytes of the bad frame still unread by the board. */
static int case_frame_error_clean_close(struct conn *c)
{
    uint8_t buf[16 + 200];
    memset(buf, 0x5a, sizeof buf);
    frame_encode(buf, 4097, 0x4500, TM3_CMD_REG_WRITE, 0, 0, 0, NULL, 0);
    conn_close(c);
    return error_then_close("frame of size 4097 followed by 200 payload bytes", buf, sizeof buf, 0, 0x4500,
                            TM3_CMD_REG_WRITE, TM3_E_FRAME);
}

/* A second host that sends VERSION at once (before reading) gets no broken pipe:
 * it reads the E_BOARD_BUSY frame, then a clean end of stream. */
static int case_board_busy_version_first(struct conn *c)
{
    struct conn b;
    struct frame f;
    uint8_t pl[16];
    uint16_t id;
    if (conf_usb_is_usb(g_board)) { /* §10: the second host's claim fails (EBUSY) before any frame */
        char err[256];
        int fd = -1, r = conf_usb_connect(g_board, &fd, NULL, err, sizeof err);
        if (r == 0) close(fd);
        if (r != -2) return failf("a second USB host claimed the board (%s)", r ? err : "claim succeeded");
        return expect_reg(c, R_ID, 0x544d3361, "(the first host keeps the board)");
    }
    TRY(sock_connect(&b));
    int rc = send_req(&b, TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, &id);
    if (rc) rc = failctx("VERSION written by a second host right after connecting");
    int r = rc ? 0 : read_frame(&b, &f, IO_TIMEOUT_MS);
    if (!rc && r <= 0) rc = r == 0 ? failf("second host: connection closed without the E_BOARD_BUSY frame")
                                   : failctx("second host");
    if (!rc && !is_busy_frame(&f))
        rc = failf("second host got id %u command %u %s, expected the E_BOARD_BUSY frame", f.h.id, f.h.command,
                   stname(f.h.status));
    if (!rc) rc = expect_closed(&b, "second host after E_BOARD_BUSY");
    conn_abort(&b);
    TRY(rc);
    return expect_reg(c, R_ID, 0x544d3361, "(the first host keeps the board)");
}

/* VERSION on a negotiated session: a wrong major is E_VERSION and the session stays
 * negotiated; max_msg_bytes is informative (16 is accepted, replies stay as long as
 * the spec's). */
static int case_version_renegotiate(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    TRY(call(c, "VERSION major 2 on a negotiated session", TM3_CMD_VERSION, pl, pl_version(pl, 2, 0, 4096, 0, 0),
             -1, TM3_E_VERSION, &f));
    TRY(expect_reg(c, R_ID, 0x544d3361, "(the session stays negotiated after a refused VERSION)"));
    TRY(call(c, "VERSION 1.0 with max_msg_bytes 16", TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 16, 0, 0), -1,
             TM3_OK, &f));
    if (tm3_get_le32(f.pl + 4) != TM3_MSG_MAX_BYTES)
        return failf("VERSION reply max_msg_bytes %u, expected %u (every v1 frame may be that long)",
                     tm3_get_le32(f.pl + 4), TM3_MSG_MAX_BYTES);
    TRY(call(c, "CHIP_INFO chip 0 (a 48-byte reply) after max_msg_bytes 16", TM3_CMD_CHIP_INFO, pl,
             pl_2x32(pl, 0, 0), -1, TM3_OK, &f));
    return negotiate(c);
}

/* A WINDOW_MAP whose fd comes on a later piece of the frame (its payload) maps; an
 * fd sent with another frame is dropped, not kept for the next WINDOW_MAP. */
static int case_window_fd_placement(struct conn *c)
{
    struct win w;
    uint8_t buf[32], pl[16];
    struct frame f;
    TRY(win_new(&w, 4096));
    uint16_t id = new_id(c);
    size_t n = frame_encode(buf, 32, id, TM3_CMD_WINDOW_MAP, 0, 0, 0, pl, pl_2x32_64(pl, 2, TM3_WIN_READ, 4096));
    int rc = send_bytes(c, buf, 16, -1);
    if (!rc) sleep_ms(20); /* let the board read the header alone */
    if (!rc) rc = send_bytes(c, buf + 16, n - 16, w.fd);
    if (!rc && (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, id, TM3_CMD_WINDOW_MAP) < 0))
        rc = failctx("WINDOW_MAP with its fd on the payload's sendmsg");
    if (!rc) rc = check_reply("WINDOW_MAP with its fd on the payload's sendmsg", &f, TM3_CMD_WINDOW_MAP, TM3_OK);
    if (!rc) rc = unmap_x(c, 2, 0, TM3_OK);
    if (!rc) rc = raw_call(c, "REG_READ ID carrying an fd", 24, TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, R_ID, 4),
                           w.fd, TM3_OK);
    if (!rc) rc = map_x(c, 2, TM3_WIN_READ, 4096, -1, TM3_E_WINDOW); /* the stray fd was not kept */
    win_free(&w);
    return rc;
}

/* A window that shrinks under a transfer (the file truncated after WINDOW_MAP) ends
 * the transfer in E_WINDOW: DMA_STATUS ERROR, sticky DMA error, DMA_ERROR. */
static int case_dma_window_shrunk(struct conn *c)
{
    struct win w;
    uint32_t st;
    TRY(clear_errors(c));
    TRY(clear_irqs(c));
    TRY(reset_all_chips(c));
    TRY(win_new(&w, 0x10000));
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 0x10000, w.fd, TM3_OK);
    if (!rc && ftruncate(w.fd, 0) < 0) rc = failf("ftruncate: %s", strerror(errno));
    if (!rc) rc = dma_desc(c, 1, 0, 0, 0x10000, 0);
    if (!rc) rc = wr(c, R_DMA_CTRL, TM3_DMA_CTRL_START | TM3_DMA_CTRL_IRQ); /* accepted: the size is WINDOW_MAP's */
    if (!rc) rc = dma_wait(c, &st);
    if (!rc && st != (TM3_DMA_STATUS_ERROR | (uint32_t)TM3_E_WINDOW << 16))
        rc = failf("DMA_STATUS 0x%x after a transfer from a window truncated to 0 bytes, expected 0x%x "
                   "(ERROR, E_WINDOW)", st, TM3_DMA_STATUS_ERROR | TM3_E_WINDOW << 16);
    if (!rc) rc = expect_reg(c, R_ERR_STATUS, TM3_ERR_DMA, "(a failed transfer sets the DMA error class)");
    if (!rc) rc = expect_reg(c, R_ERR_CODE, TM3_E_WINDOW, NULL);
    if (!rc) rc = expect_reg(c, R_IRQ_STATUS, TM3_IRQ_DMA_ERROR, "(the START asked for an interrupt)");
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    win_free(&w);
    if (!rc) rc = clear_irqs(c);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* Read the board's last frame and a clean end of stream after a timeout: the
 * frame must be id, command, E_TIMEOUT, and come no sooner than `min_ms`. */
static int expect_timeout_drop(struct conn *c, const char *what, long long t0, int min_ms, uint16_t id,
                               uint16_t cmd)
{
    struct frame f;
    int r = read_frame(c, &f, min_ms + IO_TIMEOUT_MS);
    long long took = now_ms() - t0;
    if (r <= 0) return r == 0 ? failf("%s: connection closed without the E_TIMEOUT frame", what) : failctx(what);
    if (f.h.status != TM3_E_TIMEOUT || f.h.id != id || f.h.command != cmd || f.plen)
        return failf("%s: got id %u command %u %s (%u payload bytes), expected id %u command %u E_TIMEOUT, "
                     "no payload", what, f.h.id, f.h.command, stname(f.h.status), f.plen, id, cmd);
    if (took < min_ms * 9 / 10)
        return failf("%s: dropped after %lld ms, before the timeout of %d ms", what, took, min_ms);
    return expect_closed(c, what);
}

/* (--idle-timeout S) A host that sends nothing is told E_TIMEOUT and dropped after
 * the board's idle timeout; until then a second host is busy, afterwards it gets
 * the board. */
static int case_timeout_idle(struct conn *c)
{
    if (!g_idle_ms) return 1; /* skipped: the board's timeout is not known */
    struct conn b;
    struct frame f;
    long long t0 = now_ms();
    TRY(sock_connect(&b));
    int r = read_frame(&b, &f, IO_TIMEOUT_MS);
    conn_abort(&b);
    if (r != 1 || !is_busy_frame(&f)) return failf("a second host while the first is idle was not told E_BOARD_BUSY");
    TRY(expect_timeout_drop(c, "a negotiated host that then sends nothing", t0, g_idle_ms, 0, 0));
    return open_board(c);
}

/* (--frame-timeout S) A host that sends 24 bytes of a frame claiming 4096 is told
 * E_TIMEOUT (echoing the header) and dropped after the board's frame timeout. */
static int case_timeout_partial_frame(struct conn *c)
{
    if (!g_frame_ms) return 1; /* skipped */
    uint8_t buf[24] = {0};
    uint16_t id = new_id(c);
    frame_encode(buf, 4096, id, TM3_CMD_REG_WRITE, 0, 0, 0, NULL, 0);
    long long t0 = now_ms();
    TRY(send_bytes(c, buf, sizeof buf, -1));
    TRY(expect_timeout_drop(c, "24 bytes of a frame claiming 4096", t0, g_frame_ms, id, TM3_CMD_REG_WRITE));
    return open_board(c);
}

/* ---- a host that does not read, many newcomers, partial frames (spec §1) ---------- */

#define BUSY_WITHIN_MS 100 /* §1: a newcomer is answered busy this soon, whatever the host does */

static int usbcase_window_seek_order(struct conn *c);

/* Write n pipelined REG_READ ID frames (ids from id0) without reading, by deadline:
 * 0, or -1 (the board stopped taking them). */
static int pipeline_reads(struct conn *c, int n, uint16_t id0, int deadline_ms)
{
    enum { PER = 1024 };
    static uint8_t buf[PER * 24];
    long long dl = now_ms() + deadline_ms;
    for (int i = 0; i < n;) {
        int k = n - i < PER ? n - i : PER;
        for (int j = 0; j < k; j++) {
            uint8_t pl[8];
            frame_encode(buf + 24 * j, 24, (uint16_t)(id0 + i + j), TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, R_ID, 4));
        }
        size_t off = 0, len = (size_t)k * 24;
        while (off < len) {
            long long left = dl - now_ms();
            struct pollfd p = {c->fd, POLLOUT, 0};
            if (left <= 0) return failf("the board stopped reading requests (%d of %d written in %d ms)", i, n, deadline_ms);
            if (poll(&p, 1, (int)left) <= 0) continue;
            ssize_t w = send(c->fd, buf + off, len - off, MSG_NOSIGNAL | MSG_DONTWAIT);
            if (w < 0 && (errno == EAGAIN || errno == EINTR)) continue;
            if (w < 0) return failf("writing pipelined requests: %s (after %d of %d)", strerror(errno), i, n);
            off += (size_t)w;
        }
        i += k;
    }
    c->next_id = (uint16_t)(id0 + n - 1);
    return 0;
}

/* A second host while the first holds the board: told busy (over USB: its claim
 * fails) and, on the socket, then a clean end of stream; *ms how long the answer took. */
static int second_host_busy(const char *what, long long *ms)
{
    long long t0 = now_ms();
    if (conf_usb_is_usb(g_board)) {
        char err[256];
        int fd = -1, r = conf_usb_connect(g_board, &fd, NULL, err, sizeof err);
        if (r == 0) close(fd);
        *ms = now_ms() - t0;
        return r == -2 ? 0 : failf("%s: a second USB host claimed the board (%s)", what, r ? err : "claim succeeded");
    }
    struct conn b;
    struct frame f;
    uint8_t pl[16];
    uint16_t id;
    TRY(sock_connect(&b));
    int rc = send_req(&b, TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, &id);
    int r = rc ? -1 : read_frame(&b, &f, IO_TIMEOUT_MS);
    *ms = now_ms() - t0;
    if (!rc && r <= 0) rc = r == 0 ? failf("%s: closed without the E_BOARD_BUSY frame", what) : failctx(what);
    if (!rc && !is_busy_frame(&f)) rc = failf("%s: got id %u command %u %s, expected E_BOARD_BUSY", what, f.h.id,
                                              f.h.command, stname(f.h.status));
    if (!rc) rc = expect_closed(&b, what);
    conn_abort(&b);
    return rc;
}

/* Read n replies to REG_READ ID with ids from id0, in order. */
static int read_id_replies(struct conn *c, int n, uint16_t id0)
{
    for (int i = 0; i < n; i++) {
        struct frame f;
        if (next_reply(c, &f, IO_TIMEOUT_MS) < 0) return failctx("reading the pipelined replies");
        if (check_echo(&f, (uint16_t)(id0 + i), TM3_CMD_REG_READ) < 0 ||
            check_reply("pipelined REG_READ ID", &f, TM3_CMD_REG_READ, TM3_OK) < 0)
            return failf("reply %d of %d: %s", i + 1, n, g_msg);
        if (tm3_get_le64(f.pl) != 0x544d3361) return failf("reply %d: ID reads 0x%" PRIx64, i + 1, tm3_get_le64(f.pl));
    }
    return 0;
}

/* A host that stops reading does not hold up the board: with 2,000 pipelined REG_READ
 * replies unread (more than a socket holds, less than the board's 64 KiB queue), a
 * newcomer is told busy within 100 ms; the host then reads every reply, in order. */
static int case_host_not_reading(struct conn *c)
{
    const int n = 2000;
    uint16_t id0 = (uint16_t)(c->next_id + 1);
    TRY(pipeline_reads(c, n, id0, IO_TIMEOUT_MS));
    sleep_ms(50); /* the board reads them and cannot send all the replies */
    long long ms = 0;
    TRY(second_host_busy("a newcomer while the host leaves 2000 replies unread", &ms));
    if (ms > BUSY_WITHIN_MS) { /* one more try: a loaded machine may have delayed this one */
        long long first = ms;
        TRY(second_host_busy("a second newcomer", &ms));
        if (ms > BUSY_WITHIN_MS)
            return failf("newcomers were told busy after %lld and %lld ms while the host did not read (spec: "
                         "within %d ms)", first, ms, BUSY_WITHIN_MS);
    }
    vlog("newcomer told busy after %lld ms", ms);
    TRY(read_id_replies(c, n, id0));
    return expect_reg(c, R_ID, 0x544d3361, "(the host keeps the board after reading)");
}

/* A host whose unread replies reach the board's bound is dropped at once: it reads
 * the replies its socket held, in order, then E_TIMEOUT (id 0, command 0), then a
 * clean end of stream; ERR_STATUS is not touched (§1). */
static int case_host_reply_queue_full(struct conn *c)
{
    const int n = 40000; /* 960 KB of replies: more than a socket and the 64 KiB queue hold */
    TRY(clear_errors(c));
    if (c->usb) { /* the device holds what the host does not reap; a second claim stays refused */
        long long ms;
        return second_host_busy("a second USB host", &ms);
    }
    uint16_t id0 = 1;
    c->next_id = 0;
    TRY(pipeline_reads(c, n, id0, 2 * IO_TIMEOUT_MS));
    int got = 0;
    for (;;) {
        struct frame f;
        int r = read_frame(c, &f, IO_TIMEOUT_MS);
        if (r < 0) return failf("after %d replies: %s", got, g_msg);
        if (r == 0) return failf("the connection ended after %d replies without E_TIMEOUT", got);
        if ((f.h.flags & TM3_MSGF_TYPE_MASK) == TM3_MSGF_EVENT) continue;
        if (f.h.status == TM3_E_TIMEOUT) {
            if (f.h.id || f.h.command || f.plen)
                return failf("E_TIMEOUT frame has id %u command %u, %u payload bytes (expected 0, 0, none)", f.h.id,
                             f.h.command, f.plen);
            break;
        }
        if (check_echo(&f, (uint16_t)(id0 + got), TM3_CMD_REG_READ) < 0 ||
            check_reply("pipelined REG_READ ID", &f, TM3_CMD_REG_READ, TM3_OK) < 0)
            return failf("reply %d: %s", got + 1, g_msg);
        if (++got >= n) return failf("all %d replies came: the board held them all (no bound)", n);
    }
    vlog("%d replies, then E_TIMEOUT", got);
    TRY(expect_closed(c, "after E_TIMEOUT for a full reply queue"));
    TRY(open_board(c));
    return expect_reg(c, R_ERR_STATUS, 0, "(a host dropped with E_TIMEOUT leaves no sticky error)");
}

/* Many newcomers while a host holds the board, 24 one after another and 24 at once,
 * each writing VERSION before it reads and staying connected: every one reads the
 * E_BOARD_BUSY frame and a clean end of stream, never EPIPE or ECONNRESET. */
static int case_newcomers_many(struct conn *c)
{
    enum { N = 24 };
    if (c->usb) {
        for (int i = 0; i < N; i++) {
            long long ms;
            TRY(second_host_busy("one of many second USB hosts", &ms));
        }
        return expect_reg(c, R_ID, 0x544d3361, "(the first host keeps the board)");
    }
    TRY(wr(c, R_SCRATCH, 0x6e77));
    for (int round = 0; round < 2; round++) {
        struct conn b[N];
        uint8_t pl[16];
        uint16_t id;
        int rc = 0, nb = 0;
        for (int i = 0; i < N && !rc; i++) {
            rc = sock_connect(&b[i]);
            if (rc) break;
            nb++;
            if (round == 0 && send_req(&b[i], TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, &id))
                rc = failf("newcomer %d of %d (one after another): VERSION write: %s", i + 1, N, g_msg);
        }
        for (int i = 0; i < nb && !rc && round == 1; i++)
            if (send_req(&b[i], TM3_CMD_VERSION, pl, pl_version(pl, 1, 0, 4096, 0, 0), -1, &id))
                rc = failf("newcomer %d of %d (all connected first): VERSION write: %s", i + 1, N, g_msg);
        for (int i = 0; i < nb && !rc; i++) {
            struct frame f;
            char what[80];
            snprintf(what, sizeof what, "newcomer %d of %d (%s)", i + 1, N, round ? "at once" : "one after another");
            int r = read_frame(&b[i], &f, IO_TIMEOUT_MS);
            if (r <= 0) rc = r == 0 ? failf("%s: closed without the E_BOARD_BUSY frame", what) : failctx(what);
            else if (!is_busy_frame(&f)) rc = failf("%s: got %s, expected E_BOARD_BUSY", what, stname(f.h.status));
            else rc = expect_closed(&b[i], what);
        }
        for (int i = 0; i < nb; i++) conn_abort(&b[i]);
        TRY(rc);
    }
    TRY(expect_reg(c, R_SCRATCH, 0x6e77, "(the first host must be undisturbed)"));
    return wr(c, R_SCRATCH, 0);
}

/* (--frame-timeout or --idle-timeout S) A host that leaves 2,000 replies unread is
 * dropped after the frame timeout (the idle timeout when there is none): until then
 * a newcomer is busy; afterwards the host reads what its socket held, E_TIMEOUT (id
 * 0, command 0) and a clean end of stream, and a newcomer gets the board. */
static int case_timeout_unread_replies(struct conn *c)
{
    int limit = g_frame_ms > 0 ? g_frame_ms : g_idle_ms;
    if (limit <= 0) return 1; /* skipped: the board's timeouts are not known */
    if (c->usb) return snprintf(g_msg, sizeof g_msg, "over USB the device holds the replies a host does not reap"), 1;
    const int n = 2000;
    uint16_t id0 = (uint16_t)(c->next_id + 1);
    long long t0 = now_ms(), ms;
    TRY(pipeline_reads(c, n, id0, IO_TIMEOUT_MS));
    sleep_ms(limit / 4);
    if (now_ms() - t0 < limit / 2) /* else too loaded a machine to judge "before the timeout" */
        TRY(second_host_busy("a newcomer before the timeout", &ms));
    sleep_ms(limit + 300);
    struct conn other;
    int rc = open_board(&other); /* the board is free again: the silent host was dropped */
    if (rc) return failctx("a newcomer after the timeout for unread replies");
    conn_close(&other);
    int got = 0;
    for (;;) {
        struct frame f;
        int r = read_frame(c, &f, IO_TIMEOUT_MS);
        if (r <= 0) return r == 0 ? failf("ended after %d replies without E_TIMEOUT", got) : failctx("dropped host");
        if ((f.h.flags & TM3_MSGF_TYPE_MASK) == TM3_MSGF_EVENT) continue;
        if (f.h.status == TM3_E_TIMEOUT && !f.h.id && !f.h.command && !f.plen) break;
        if (check_echo(&f, (uint16_t)(id0 + got), TM3_CMD_REG_READ) < 0) return failctx("dropped host");
        if (++got >= n) return failf("all %d replies came and no E_TIMEOUT", n);
    }
    return expect_closed(c, "a host dropped for unread replies");
}

/* (--frame-timeout 0 --idle-timeout S) With no frame timeout, a frame left unfinished
 * is bounded by the idle timeout: E_TIMEOUT echoing its header, then the close. */
static int case_timeout_partial_frame_idle(struct conn *c)
{
    if (!g_frame_zero || !g_idle_ms)
        return snprintf(g_msg, sizeof g_msg, "needs a board without a frame timeout (--frame-timeout 0 --idle-timeout S)"), 1;
    uint8_t buf[20] = {0};
    uint16_t id = new_id(c);
    frame_encode(buf, 4096, id, TM3_CMD_REG_WRITE, 0, 0, 0, NULL, 0);
    long long t0 = now_ms();
    TRY(send_bytes(c, buf, sizeof buf, -1));
    TRY(expect_timeout_drop(c, "20 bytes of a frame claiming 4096, no frame timeout", t0, g_idle_ms, id,
                            TM3_CMD_REG_WRITE));
    return open_board(c);
}

/* ---- the gaps of §1-§3 and §9 settled (issue 28) ------------------------------- */

/* Frames that end a connection (E_FRAME, E_TRUNCATED) and the busy frame leave
 * ERR_STATUS alone: it records refused requests of a session that goes on. */
static int case_connection_errors_not_sticky(struct conn *c)
{
    uint8_t buf[16];
    TRY(clear_errors(c));
    conn_close(c);
    frame_encode(buf, 8, 0x4600, TM3_CMD_REG_READ, 0, 0, 0, NULL, 0);
    TRY(error_then_close("frame with size 8", buf, 16, 0, 0x4600, TM3_CMD_REG_READ, TM3_E_FRAME));
    TRY(error_then_close("8 header bytes then end of stream", buf, 8, 1, 0, 0, TM3_E_TRUNCATED));
    TRY(open_board(c));
    long long ms;
    TRY(second_host_busy("a newcomer", &ms));
    TRY(expect_reg(c, R_ERR_STATUS, 0, "(E_FRAME, E_TRUNCATED and E_BOARD_BUSY are not sticky errors)"));
    return expect_reg(c, R_ERR_CODE, 0, NULL);
}

/* A connection the board has ended no longer holds it: right after E_FRAME, with the
 * old connection still open and unread, a newcomer negotiates. */
static int case_ended_connection_frees_board(struct conn *c)
{
    uint8_t buf[16];
    struct frame f;
    frame_encode(buf, 5000, 0x4700, TM3_CMD_REG_READ, 0, 0, 0, NULL, 0);
    TRY(send_bytes(c, buf, 16, -1));
    if (next_reply(c, &f, IO_TIMEOUT_MS) < 0) return failctx("frame with size 5000");
    if (f.h.status != TM3_E_FRAME) return failf("size 5000: got %s, expected E_FRAME", stname(f.h.status));
    if (c->usb) conn_abort(c); /* §10: the session is the claim; once released, the next host gets it at once */
    struct conn b = {.fd = -1};
    TRY(sock_connect(&b));
    int rc = negotiate(&b);
    if (rc) rc = failctx("a newcomer right after the board ended the other connection (still open)");
    conn_close(&b);
    conn_abort(c);
    return rc;
}

/* The checks' order of VERSION (reserved, then major) and WINDOW_UNMAP (reserved, then
 * index and mapping); a refused VERSION of any kind leaves the session as it was. */
static int case_version_unmap_check_order(struct conn *c)
{
    uint8_t pl[16];
    struct frame f;
    TRY(call(c, "VERSION major 2 with reserved 1", TM3_CMD_VERSION, pl, pl_version(pl, 2, 0, 4096, 0, 1), -1,
             TM3_E_INVAL, &f));
    TRY(rd_x(c, R_ID, 4, TM3_E_NOT_NEGOTIATED, NULL)); /* a refused VERSION did not negotiate */
    TRY(call(c, "VERSION 1.0 with a 12-byte payload", TM3_CMD_VERSION, pl, 12, -1, TM3_E_LEN, &f));
    TRY(rd_x(c, R_ID, 4, TM3_E_NOT_NEGOTIATED, NULL));
    TRY(negotiate(c));
    TRY(call(c, "VERSION 1.0 with reserved 1 on a negotiated session", TM3_CMD_VERSION, pl,
             pl_version(pl, 1, 0, 4096, 0, 1), -1, TM3_E_INVAL, &f));
    TRY(expect_reg(c, R_ID, 0x544d3361, "(a refused VERSION leaves the session negotiated)"));
    TRY(unmap_x(c, 9, 1, TM3_E_INVAL));  /* reserved first ... */
    TRY(unmap_x(c, 3, 1, TM3_E_INVAL));  /* ... also for an unmapped index */
    TRY(unmap_x(c, 9, 0, TM3_E_WINDOW)); /* then the index */
    return clear_errors(c);
}

/* W1C registers: bits with no meaning may be written as 1 (accepted, no effect,
 * they read 0). */
static int case_reg_w1c_undefined_bits(struct conn *c)
{
    TRY(clear_irqs(c));
    TRY(clear_errors(c));
    TRY(wr(c, R_IRQ_STATUS, 0xfffffff0u));
    TRY(expect_reg(c, R_IRQ_STATUS, 0, "(undefined IRQ_STATUS bits read 0)"));
    TRY(wr(c, R_ERR_STATUS, 0xfffffff8u));
    TRY(expect_reg(c, R_ERR_STATUS, 0, "(undefined ERR_STATUS bits read 0; the write was accepted)"));
    return expect_reg(c, R_ERR_CODE, 0, NULL);
}

/* An fd belongs to the frame holding the first byte of the sendmsg that carried it:
 * one sendmsg with a REG_READ and a WINDOW_MAP, fd attached, maps nothing (the fd
 * was the REG_READ's); one that ends a WINDOW_MAP and holds a whole REG_READ maps.
 * TRACE START follows the same rule. */
static int case_window_fd_two_frames(struct conn *c)
{
    if (c->usb) return usbcase_window_seek_order(c); /* no fds over USB: the seek rule instead */
    struct win w;
    uint8_t buf[80], pl[16];
    struct frame f;
    TRY(win_new(&w, 4096));
    uint16_t id1 = new_id(c), id2 = new_id(c);
    size_t n = frame_encode(buf, 24, id1, TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, R_ID, 4));
    n += frame_encode(buf + n, 32, id2, TM3_CMD_WINDOW_MAP, 0, 0, 0, pl, pl_2x32_64(pl, 1, TM3_WIN_READ, 4096));
    int rc = send_bytes(c, buf, n, w.fd);
    if (!rc && (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, id1, TM3_CMD_REG_READ) < 0 ||
                check_reply("REG_READ carrying the fd", &f, TM3_CMD_REG_READ, TM3_OK) < 0))
        rc = failctx("REG_READ + WINDOW_MAP in one sendmsg, fd attached");
    if (!rc && (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, id2, TM3_CMD_WINDOW_MAP) < 0 ||
                check_reply("WINDOW_MAP after a REG_READ that carried the fd", &f, TM3_CMD_WINDOW_MAP,
                            TM3_E_WINDOW) < 0))
        rc = failctx("REG_READ + WINDOW_MAP in one sendmsg, fd attached");
    /* header alone, then one sendmsg: the WINDOW_MAP payload and a whole REG_READ, fd attached */
    uint16_t id3 = new_id(c), id4 = new_id(c);
    n = frame_encode(buf, 32, id3, TM3_CMD_WINDOW_MAP, 0, 0, 0, pl, pl_2x32_64(pl, 1, TM3_WIN_READ, 4096));
    n += frame_encode(buf + n, 24, id4, TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, R_ID, 4));
    if (!rc) rc = send_bytes(c, buf, 16, -1);
    if (!rc) sleep_ms(20);
    if (!rc) rc = send_bytes(c, buf + 16, n - 16, w.fd);
    if (!rc && (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, id3, TM3_CMD_WINDOW_MAP) < 0 ||
                check_reply("WINDOW_MAP whose payload's sendmsg also held a REG_READ", &f, TM3_CMD_WINDOW_MAP,
                            TM3_OK) < 0))
        rc = failctx("WINDOW_MAP payload + REG_READ in one sendmsg, fd attached");
    if (!rc && (next_reply(c, &f, IO_TIMEOUT_MS) < 0 || check_echo(&f, id4, TM3_CMD_REG_READ) < 0))
        rc = failctx("the REG_READ after it");
    if (!rc) rc = unmap_x(c, 1, 0, TM3_OK);
    int yes = 0;
    if (!rc) rc = trace_feature(c, &yes);
    if (!rc && yes) { /* TRACE START's fd: the same rule (a stray fd is not kept for it) */
        struct treq start = {.op = TM3_TRACE_OP_START};
        rc = raw_call(c, "REG_READ ID carrying the sink fd", 24, TM3_CMD_REG_READ, 0, 0, 0, pl, pl_2x32(pl, R_ID, 4),
                      w.fd, TM3_OK);
        if (!rc) rc = trace_x(c, "TRACE START without its own fd", &start, -1, TM3_E_TRACE, NULL);
    }
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    return rc;
}

/* TRACE status flags (bit 0 COMPLETE, 1 RING, 2 DROPS) and what the next host reads
 * after a trace its host's disconnect stopped: state 0, flags and counts 0. */
static int case_trace_status_flags(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    struct treq start = {.op = TM3_TRACE_OP_START, .ring = 1000}, status = {.op = TM3_TRACE_OP_STATUS},
                stop = {.op = TM3_TRACE_OP_STOP};
    struct tm3_trace_status st;
    struct win w;
    TRY(win_new(&w, 4096));
    int rc = trace_x(c, "TRACE START ring 1000", &start, c->usb ? -1 : w.fd, TM3_OK, &st);
    if (!rc && st.flags != TM3_TRACE_F_RING) rc = failf("START ring: flags 0x%x, expected 0x2 (RING)", st.flags);
    if (!rc) rc = trace_x(c, "TRACE STOP", &stop, -1, TM3_OK, &st);
    if (!rc && st.flags != (TM3_TRACE_F_RING | TM3_TRACE_F_COMPLETE))
        rc = failf("STOP of a ring trace: flags 0x%x, expected 0x3 (COMPLETE|RING)", st.flags);
    struct treq plain = {.op = TM3_TRACE_OP_START};
    if (!rc) rc = trace_x(c, "TRACE START", &plain, c->usb ? -1 : w.fd, TM3_OK, &st);
    if (!rc && st.flags != 0) rc = failf("START: flags 0x%x, expected 0", st.flags);
    if (!rc) rc = wr(c, R_SCRATCH, 1);
    conn_close(c); /* the disconnect stops the trace */
    if (!rc) rc = open_board(c);
    if (!rc) rc = trace_x(c, "TRACE STATUS after the tracing host left", &status, -1, TM3_OK, &st);
    if (!rc && (st.state || st.flags || st.records || st.dropped || st.bytes || st.start_cycle))
        rc = failf("STATUS after a disconnect-stopped trace: state %u flags 0x%x records %" PRIu64 " bytes %" PRIu64
                   " start %" PRIu64 ", expected all 0 (the counts are in the sink)", st.state, st.flags, st.records,
                   st.bytes, st.start_cycle);
    win_free(&w);
    if (!rc) rc = wr(c, R_SCRATCH, 0);
    return rc;
}

/* RUN_PROGRESS (optional, TM3_FEAT_RUN_PROGRESS, spec §3): an 8-byte read-only
 * register at 0x38 of each chip's second block; absent, E_REG_OFFSET. */
static int case_chip_run_progress(struct conn *c)
{
    for (uint32_t i = 0; i < 4; i++) {
        uint32_t off = crreg(i, 0x38);
        uint64_t before, after;
        if (!(g_features & TM3_FEAT_RUN_PROGRESS)) {
            TRY(rd_x(c, off, 8, TM3_E_REG_OFFSET, NULL));
            continue;
        }
        TRY(rd_x(c, off, 8, TM3_OK, &before));
        TRY(rd_x(c, off, 4, TM3_E_REG_WIDTH, NULL));
        TRY(wr_x(c, off, 8, before ^ 1, TM3_E_REG_ACCESS));
        TRY(rd_x(c, off + 4, 4, TM3_E_REG_OFFSET, NULL)); /* inside the register */
        TRY(rd_x(c, off, 8, TM3_OK, &after));
        if (after != before)
            return failf("CHIP%u_RUN_PROGRESS changed 0x%" PRIx64 " -> 0x%" PRIx64 " by a refused write", i, before,
                         after);
    }
    return clear_errors(c);
}

/* Has the board served other hosts?  Any register a host can change away from
 * its reset value says so (main reports it and settles the board). */
static int board_is_fresh(struct conn *c, char *why, size_t len)
{
    for (int i = 0; i < g_nregs; i++) {
        const struct reg *r = &g_regs[i];
        uint64_t v;
        if (r->rst != R_EXACT || r->acc == WO) continue;
        if (rd(c, r->off, &v) < 0) return -1;
        if (v != r->reset) {
            snprintf(why, len, "%s is 0x%" PRIx64 ", not its reset value 0x%" PRIx64, rname(r->off), v, r->reset);
            return 0;
        }
    }
    return 1;
}

/* Put a used board in the state the cases start from: every chip RESET, every RW
 * register of the table back to its reset value, SYNC_QUANTUM and UNTIMED 0 where
 * the board has them, errors and interrupts cleared. */
static int board_settle(struct conn *c)
{
    TRY(wr(c, R_RUN_CTRL, TM3_RUN_ABORT));
    TRY(reset_all_chips(c));
    for (int i = 0; i < g_nregs; i++)
        if (g_regs[i].acc == RW && g_regs[i].rst == R_EXACT) TRY(wr(c, g_regs[i].off, g_regs[i].reset));
    for (uint32_t off = R_SYNC_QUANTUM; off <= R_UNTIMED; off += 4) {
        uint64_t v;
        g_msg[0] = 0;
        if (rd(c, off, &v) == 0) TRY(wr(c, off, 0));
        else g_msg[0] = 0; /* an optional register this board does not have */
    }
    TRY(clear_irqs(c));
    return clear_errors(c);
}

/* ---- the USB binding's counterparts of the fd cases (§10) --------------------------- */

/* WINDOW_SEEK in this USB session: 1 taken, 0 stalled (else a failure). */
static int usb_seek(struct conn *c, const char *what, uint16_t win, uint64_t off, uint32_t len, uint32_t target,
                    int want_taken)
{
    uint8_t s[TM3_USB_SEEK_BYTES];
    tm3_put_le64(s, off);
    tm3_put_le32(s + 8, len);
    tm3_put_le32(s + 12, target);
    int r = conf_usb_control(c->usb, 0x41, TM3_USB_REQ_WINDOW_SEEK, win, 0, s, sizeof s);
    if (r != (int)sizeof s && r != CONF_USB_STALL)
        return failf("WINDOW_SEEK (%s): %s, expected it taken or stalled", what, conf_usb_errname(r));
    if ((r == (int)sizeof s) != want_taken)
        return failf("WINDOW_SEEK (%s) was %s, expected it %s", what, want_taken ? "stalled" : "taken",
                     want_taken ? "taken" : "stalled (§10)");
    return 0;
}

/* One data transfer of len bytes on ep in this session; taken or stalled as wanted. */
static int usb_data(struct conn *c, const char *what, uint8_t ep, uint8_t *buf, int len, int want_taken)
{
    int got = 0, r = conf_usb_bulk(c->usb, ep, buf, len, &got);
    if (r != 0 && r != CONF_USB_STALL)
        return failf("data transfer on 0x%02x (%s): %s", ep, what, conf_usb_errname(r));
    if ((r == 0) != want_taken)
        return failf("data transfer of %d bytes on 0x%02x (%s) was %s, expected it %s", len, ep, what,
                     want_taken ? "stalled" : "taken", want_taken ? "taken" : "stalled (§10)");
    if (r == 0 && got != len) return failf("data transfer on 0x%02x (%s) moved %d of %d bytes", ep, what, got, len);
    return 0;
}

/* A second host, without the claim, is refused the vendor request (rt, req) with
 * data out (len bytes), which the claiming host would have been answered. */
static int usb_other_host_refused(const char *what, uint8_t rt, uint8_t req, const uint8_t *out, uint16_t len)
{
    char err[256];
    int r = conf_usb_unclaimed_control(g_board, rt, req, out, len, err, sizeof err);
    if (r == CONF_USB_NO_BOARD) return failf("%s: %s", what, err);
    if (r >= 0) return failf("%s: a host without the claim was answered (%d bytes)", what, r);
    return 0;
}

/* USB counterpart of window_bad_fd (a window the board cannot use is refused):
 * a WINDOW_MAP the device cannot hold is E_WINDOW and leaves no window; WINDOW_SEEK
 * stalls with no window there, a range outside it, length 0, an unknown target or
 * index; the whole of a mapped window seeks and moves; an unmapped one stalls; a
 * host without the claim is refused. */
static int usbcase_window_bad(struct conn *c)
{
    struct win w;
    uint8_t buf[4096];
    memset(buf, 0x3c, sizeof buf);
    TRY(win_new(&w, 4096));
    int rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, (256ull << 20) + 4096, -1, TM3_E_WINDOW); /* above the device's RAM */
    if (!rc) rc = map_x(c, 0, TM3_WIN_READ, 1ull << 32, -1, TM3_E_WINDOW);
    if (!rc) rc = usb_seek(c, "index 0 after the refused maps", 0, 0, 16, TM3_USB_SEEK_TO_WINDOW, 0);
    if (!rc) rc = map_x(c, 0, TM3_WIN_READ | TM3_WIN_WRITE, 4096, w.fd, TM3_OK);
    if (!rc) rc = usb_seek(c, "the whole 4096-byte window", 0, 0, 4096, TM3_USB_SEEK_TO_WINDOW, 1);
    if (!rc) rc = usb_data(c, "the whole window", TM3_USB_EP_DATA_OUT, buf, 4096, 1);
    if (!rc) rc = usb_seek(c, "one byte past the end", 0, 4095, 2, TM3_USB_SEEK_FROM_WINDOW, 0);
    if (!rc) rc = usb_seek(c, "offset past the end", 0, 4097, 1, TM3_USB_SEEK_FROM_WINDOW, 0);
    if (!rc) rc = usb_seek(c, "offset 2^64-1", 0, UINT64_MAX, 16, TM3_USB_SEEK_FROM_WINDOW, 0);
    if (!rc) rc = usb_seek(c, "length 0", 0, 0, 0, TM3_USB_SEEK_FROM_WINDOW, 0);
    if (!rc) rc = usb_seek(c, "target 3", 0, 0, 16, 3, 0);
    if (!rc) rc = usb_seek(c, "index 1, not mapped", 1, 0, 16, TM3_USB_SEEK_FROM_WINDOW, 0);
    if (!rc) rc = usb_seek(c, "index 8", 8, 0, 16, TM3_USB_SEEK_FROM_WINDOW, 0);
    uint8_t sk[TM3_USB_SEEK_BYTES];
    tm3_put_le64(sk, 0);
    tm3_put_le32(sk + 8, 16);
    tm3_put_le32(sk + 12, TM3_USB_SEEK_FROM_WINDOW);
    if (!rc) rc = usb_seek(c, "16 bytes from the window (the claiming host)", 0, 0, 16, TM3_USB_SEEK_FROM_WINDOW, 1);
    if (!rc) rc = usb_data(c, "the 16 bytes", TM3_USB_EP_DATA_IN, buf, 16, 1);
    if (!rc) rc = usb_other_host_refused("the same WINDOW_SEEK from a second host", 0x41, TM3_USB_REQ_WINDOW_SEEK, sk,
                                         sizeof sk);
    if (!rc) rc = unmap_x(c, 0, 0, TM3_OK);
    if (!rc) rc = usb_seek(c, "an unmapped window", 0, 0, 16, TM3_USB_SEEK_FROM_WINDOW, 0);
    win_free(&w);
    return rc;
}

/* USB counterpart of window_fd_placement (what describes a window belongs to the
 * frame it came with and to no other): window bytes belong to the one data
 * transfer their WINDOW_SEEK describes.  With no seek a data transfer stalls; one
 * in the other direction or of another length stalls and uses the seek up; a seek
 * is used by one transfer, not kept for the next; the bytes a seek moved in come
 * back at the same place. */
static int usbcase_window_seek_order(struct conn *c)
{
    struct win w;
    uint8_t pat[256], got[256];
    fill_pattern(pat, sizeof pat, 4242);
    TRY(win_new(&w, 4096));
    /* Steps in order: a seek (ep 0) of len at off to target, or a data transfer on
     * ep of len bytes; taken or stalled. */
    static const struct { const char *what; uint8_t ep; uint32_t off, len, target; int taken; } step[] = {
        {"no WINDOW_SEEK before it", TM3_USB_EP_DATA_OUT, 0, 16, 0, 0},
        {"no WINDOW_SEEK before it", TM3_USB_EP_DATA_IN, 0, 16, 0, 0},
        {"64 bytes to the window", 0, 0, 64, TM3_USB_SEEK_TO_WINDOW, 1},
        {"IN after a seek to the window", TM3_USB_EP_DATA_IN, 0, 64, 0, 0},
        {"OUT after that seek was used up", TM3_USB_EP_DATA_OUT, 0, 64, 0, 0},
        {"64 bytes to the window", 0, 0, 64, TM3_USB_SEEK_TO_WINDOW, 1},
        {"32 bytes after a 64-byte seek", TM3_USB_EP_DATA_OUT, 0, 32, 0, 0},
        {"OUT after that seek was used up", TM3_USB_EP_DATA_OUT, 0, 64, 0, 0},
        {"256 bytes to window offset 100", 0, 100, 256, TM3_USB_SEEK_TO_WINDOW, 1},
        {"the 256 bytes", TM3_USB_EP_DATA_OUT, 0, 256, 0, 1},
        {"a second transfer on one seek", TM3_USB_EP_DATA_OUT, 0, 256, 0, 0},
        {"256 bytes from window offset 100", 0, 100, 256, TM3_USB_SEEK_FROM_WINDOW, 1},
        {"the 256 bytes back", TM3_USB_EP_DATA_IN, 0, 256, 0, 1},
    };
    int rc = map_x(c, 2, TM3_WIN_READ | TM3_WIN_WRITE, 4096, w.fd, TM3_OK);
    for (size_t k = 0; !rc && k < COUNT_OF(step); k++)
        rc = step[k].ep ? usb_data(c, step[k].what, step[k].ep, step[k].ep & 0x80 ? got : pat, (int)step[k].len,
                                   step[k].taken)
                        : usb_seek(c, step[k].what, 2, step[k].off, step[k].len, step[k].target, step[k].taken);
    if (!rc) rc = same_bytes(got, pat, sizeof pat, "window bytes read back by WINDOW_SEEK");
    if (!rc) rc = unmap_x(c, 2, 0, TM3_OK);
    win_free(&w);
    return rc;
}

/* USB counterpart of trace_sink (START needs a sink the board can write; the sink
 * holds the host frames START .. STOP): over USB the device holds the sink, so
 * START needs none of the host's; the field checks and the one-trace rule hold;
 * after STOP, SINK_SIZE is the STOP reply's byte count and the sink read by
 * WINDOW_SEEK target 2 holds the 6 host frames, COMPLETE; a seek past its end
 * stalls; a host without the claim is refused SINK_SIZE. */
static int usbcase_trace_sink(struct conn *c)
{
    int yes;
    TRY(trace_feature(c, &yes));
    if (!yes) return 0;
    struct treq start = {.op = TM3_TRACE_OP_START, .links = TM3_TRACE_HOST_BIT};
    struct treq bad = start;
    bad.snap = 200;
    struct tm3_trace_status st;
    struct win w;
    TRY(win_new(&w, 16));
    uint64_t cyc = 0;
    int rc = trace_x(c, "TRACE START snap 200 (fields first)", &bad, -1, TM3_E_INVAL, NULL);
    if (!rc) rc = rd(c, R_CYCLE, &cyc);
    if (!rc) rc = trace_start_stop(c, &start, -1, -1, cyc, &st); /* the device's sink */
    uint8_t sz[8] = {0};
    int r = rc ? 0 : conf_usb_control(c->usb, 0xc1, TM3_USB_REQ_SINK_SIZE, 0, 0, sz, sizeof sz);
    if (!rc && r != 8) rc = failf("SINK_SIZE after STOP: %s", conf_usb_errname(r));
    if (!rc && tm3_get_le64(sz) != st.bytes)
        rc = failf("SINK_SIZE says %" PRIu64 " bytes, the STOP reply %" PRIu64, tm3_get_le64(sz), st.bytes);
    if (!rc) rc = usb_seek(c, "one byte past the sink's end", 0, st.bytes, 1, TM3_USB_SEEK_FROM_SINK, 0);
    if (!rc && conf_usb_sink_fetch(c->usb, w.fd) != 0) rc = failf("reading the sink (WINDOW_SEEK target 2) failed");
    struct sink_view v;
    if (!rc) rc = sink_parse(w.fd, &v);
    if (!rc) rc = check_six_frames(&v, &st, cyc);
    if (!rc) rc = usb_other_host_refused("SINK_SIZE from a second host", 0xc1, TM3_USB_REQ_SINK_SIZE, NULL, 8);
    win_free(&w);
    if (!rc) rc = clear_errors(c);
    return rc;
}

struct tcase {
    const char *name;
    int (*fn)(struct conn *);
    int raw; /* 1: the case gets an un-negotiated connection */
};

/* Over USB, the cases that test what only the socket has (fds for windows and
 * sinks) run the binding's counterpart that tests the same guarantee (§10). */
static const struct usb_counterpart {
    const char *name, *usb_name;
    int (*fn)(struct conn *);
} usb_counterparts[] = {
    {"window_bad_fd", "usb_window_bad", usbcase_window_bad},
    {"trace_sink", "usb_trace_sink", usbcase_trace_sink},
    {"window_fd_placement", "usb_window_seek_order", usbcase_window_seek_order},
};

/* The USB counterpart of case name, or NULL (the case itself runs over USB). */
static const struct usb_counterpart *usb_counterpart(const char *name)
{
    for (size_t i = 0; i < COUNT_OF(usb_counterparts); i++)
        if (!strcmp(name, usb_counterparts[i].name)) return &usb_counterparts[i];
    return NULL;
}

static const struct tcase cases[] = {
    {"reset_values", case_reset_values, 0}, /* must stay first: fresh board */
    {"version_required_first", case_version_required_first, 1},
    {"version_mismatch", case_version_mismatch, 1},
    {"version_ok", case_version_ok, 1},
    {"version_reserved", case_version_reserved, 0},
    {"version_wrong_length", case_version_wrong_length, 0},
    {"reg_read_only", case_reg_read_only, 0},
    {"reg_read_write", case_reg_read_write, 0},
    {"reg_w1c", case_reg_w1c, 0},
    {"reg_write_only", case_reg_write_only, 0},
    {"reg_width", case_reg_width, 0},
    {"reg_bad_offset", case_reg_bad_offset, 0},
    {"reg_high_bits", case_reg_high_bits, 0},
    {"sticky_errors", case_sticky_errors, 0},
    {"frame_unknown_command", case_frame_unknown_command, 0},
    {"frame_irq_as_request", case_frame_irq_as_request, 0},
    {"frame_wrong_length", case_frame_wrong_length, 0},
    {"frame_flags", case_frame_flags, 0},
    {"frame_pipeline", case_frame_pipeline, 0},
    {"frame_size_small", case_frame_size_small, 0},
    {"frame_size_large", case_frame_size_large, 0},
    {"frame_truncated_header", case_frame_truncated_header, 0},
    {"frame_truncated_payload", case_frame_truncated_payload, 0},
    {"window_bad_index", case_window_bad_index, 0},
    {"window_bad_prot_size", case_window_bad_prot_size, 0},
    {"window_bad_fd", case_window_bad_fd, 0},
    {"window_unmap", case_window_unmap, 0},
    {"window_remap", case_window_remap, 0},
    {"dma_range", case_dma_range, 0},
    {"dma_chip_and_order", case_dma_chip_and_order, 0},
    {"dma_window", case_dma_window, 0},
    {"dma_ctrl_inval", case_dma_ctrl_inval, 0},
    {"dma_refused_moves_nothing", case_dma_refused_moves_nothing, 0},
    {"dma_busy", case_dma_busy, 0},
    {"dma_irq_and_cycles", case_dma_irq_and_cycles, 0},
    {"irq_enable_pending", case_irq_enable_pending, 0},
    {"dma_unaligned", case_dma_unaligned, 0},
    {"dma_roundtrip", case_dma_roundtrip, 0},
    {"chip_info", case_chip_info, 0},
    {"chip_error_text", case_chip_error_text, 0},
    {"chip_ctrl_inval", case_chip_ctrl_inval, 0},
    {"chip_program_bad_role", case_chip_program_bad_role, 0},
    {"chip_linktest_bad_params", case_chip_linktest_bad_params, 0},
    {"run_ctrl", case_run_ctrl, 0},
    {"run_linktest", case_run_linktest, 0},
    {"run_abort", case_run_abort, 0},
    {"run_role_error", case_run_role_error, 0},
    {"run_chip_busy", case_run_chip_busy, 0},
    {"link_latency", case_link_latency, 0},
    {"chip_run_stats", case_chip_run_stats, 0},
    {"sync_quantum", case_sync_quantum, 0},
    {"untimed", case_untimed, 0},
    {"chip_fault", case_chip_fault, 0},
    {"board_busy", case_board_busy, 0},
    {"disconnect_mid_transfer", case_disconnect_mid_transfer, 0},
    {"disconnect_mid_run", case_disconnect_mid_run, 0},
    {"trace_fields", case_trace_fields, 0},
    {"trace_sink", case_trace_sink, 0},
    {"trace_linktest", case_trace_linktest, 0},
    {"trace_run_busy", case_trace_run_busy, 0},
    {"trace_disconnect", case_trace_disconnect, 0},
    {"frame_check_order", case_frame_check_order, 1},
    {"frame_error_clean_close", case_frame_error_clean_close, 0},
    {"board_busy_version_first", case_board_busy_version_first, 0},
    {"version_renegotiate", case_version_renegotiate, 0},
    {"window_fd_placement", case_window_fd_placement, 0},
    {"dma_window_shrunk", case_dma_window_shrunk, 0},
    {"chip_run_progress", case_chip_run_progress, 0},
    {"timeout_idle", case_timeout_idle, 0},
    {"timeout_partial_frame", case_timeout_partial_frame, 0},
    {"host_not_reading", case_host_not_reading, 0},
    {"host_reply_queue_full", case_host_reply_queue_full, 0},
    {"newcomers_many", case_newcomers_many, 0},
    {"timeout_unread_replies", case_timeout_unread_replies, 0},
    {"timeout_partial_frame_idle", case_timeout_partial_frame_idle, 0},
    {"connection_errors_not_sticky", case_connection_errors_not_sticky, 0},
    {"ended_connection_frees_board", case_ended_connection_frees_board, 0},
    {"version_unmap_check_order", case_version_unmap_check_order, 1},
    {"reg_w1c_undefined_bits", case_reg_w1c_undefined_bits, 0},
    {"window_fd_two_frames", case_window_fd_two_frames, 0},
    {"trace_status_flags", case_trace_status_flags, 0},
};

/* Run one case on its own connection, then check the board still serves.
 * 0 passed, 1 skipped (the case needs an option), -1 failed. */
static int run_case(const struct tcase *t)
{
    struct conn c = {.fd = -1};
    g_msg[0] = 0;
    int rc = t->raw ? open_raw(&c) : open_board(&c);
    const struct usb_counterpart *u = c.usb ? usb_counterpart(t->name) : NULL;
    if (rc == 0) rc = u ? u->fn(&c) : t->fn(&c);
    if (rc == 1) {
        conn_close(&c);
        return 1;
    }
    if (rc == 0) {
        if (c.fd < 0) rc = open_board(&c);
        if (rc == 0 && expect_reg(&c, R_ID, 0x544d3361, NULL) < 0)
            rc = failctx("afterwards the board no longer serves");
    }
    conn_close(&c);
    return rc;
}

static void usage(FILE *f, const char *argv0)
{
    fprintf(f,
            "usage: %s --board SOCKET|usb[:VID:PID] [-v] [--only NAME] [--list] [--idle-timeout S]\n"
            "       [--frame-timeout S] [--board-pid PID]\n"
            "Protocol v1 conformance suite: connects to the TM3a board listening on the UNIX\n"
            "stream socket SOCKET and runs every case, printing \"ok   NAME\", \"skip NAME: why\"\n"
            "or \"FAIL NAME: reason\" per case and \"N passed, N failed, N skipped\".\n"
            "On a board that has served other hosts it says so, first puts the board in a\n"
            "known state (chips RESET, settable registers back to their reset values, errors\n"
            "and interrupts cleared) and does not judge the reset values of CYCLE, RUN_STATUS,\n"
            "RUN_CYCLES, DMA_STATUS and DMA_DONE_BYTES; a freshly started board gets every check.\n"
            "  --board SOCKET      the board's socket path (required)\n"
            "  --board usb[:VID:PID]  the USB-attached board (docs/protocol.md section 10); the\n"
            "                  cases that test fds run the binding's counterparts (window_bad_fd as\n"
            "                  usb_window_bad, window_fd_placement as usb_window_seek_order,\n"
            "                  trace_sink as usb_trace_sink)\n"
            "  --board-pid PID the board's process (tm3emu), whose chip processes case chip_fault\n"
            "                  may kill; over USB, where no socket peer names it, chip_fault is\n"
            "                  skipped without it\n"
            "  -v                  log every frame sent and received\n"
            "  --only NAME         run only the cases whose name contains NAME (repeatable)\n"
            "  --list              print the case names and exit\n"
            "  --list-registers    print the register map the suite checks (name, offset,\n"
            "                      width, access, reset, feature bit) and exit\n"
            "  --idle-timeout S    the board drops a host idle for S seconds (tm3emu\n"
            "                      --idle-timeout): run case timeout_idle (skipped without)\n"
            "  --frame-timeout S   the board drops a host whose frame stays unfinished for S\n"
            "                      seconds: run case timeout_partial_frame (skipped without)\n"
            "Case chip_fault sends SIGKILL to chip 2's process (CHIP_PID, only if it descends\n"
            "from the board process: the socket peer, or --board-pid) to test chip faults;\n"
            "RESET then respawns it.\n"
            "If SOCKET cannot be connected to, says so once and runs no case (exit 1).\n"
            "Exit status: 0 if every case passed, 1 if any failed or the board could not\n"
            "be reached, 2 on usage errors.\n",
            argv0);
}

int main(int argc, char **argv)
{
    const char *only[32];
    int nonly = 0, list = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--board") && i + 1 < argc) g_board = argv[++i];
        else if (!strcmp(argv[i], "-v")) g_verbose = 1;
        else if (!strcmp(argv[i], "--only") && i + 1 < argc && nonly < 32) only[nonly++] = argv[++i];
        else if (!strcmp(argv[i], "--list")) list = 1;
        else if (!strcmp(argv[i], "--board-pid") && i + 1 < argc) {
            char *end;
            long v = strtol(argv[i + 1], &end, 10);
            if (end == argv[i + 1] || *end || v <= 1 || v > 0x3fffffff) {
                fprintf(stderr, "%s: --board-pid wants the board's process id, not '%s'\n", argv[0], argv[i + 1]);
                return 2;
            }
            g_board_pid = (pid_t)v;
            i++;
        }
        else if (!strcmp(argv[i], "--list-registers")) list = 2;
        else if ((!strcmp(argv[i], "--idle-timeout") || !strcmp(argv[i], "--frame-timeout")) && i + 1 < argc) {
            char *end;
            double v = strtod(argv[i + 1], &end);
            int frame = argv[i][2] == 'f';
            if (end == argv[i + 1] || *end || !(v >= 0 && v <= 600) || (v == 0 && !frame)) {
                fprintf(stderr, "%s: %s wants seconds from 0 to 600 (%s), not '%s'\n", argv[0], argv[i],
                        frame ? "0: the board has none" : "exclusive of 0", argv[i + 1]);
                return 2;
            }
            *(frame ? &g_frame_ms : &g_idle_ms) = (int)(v * 1000 + 0.5);
            if (frame) g_frame_zero = v == 0;
            i++;
        }
        else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) { usage(stdout, argv[0]); return 0; }
        else { usage(stderr, argv[0]); return 2; }
    }
    size_t n = COUNT_OF(cases);
    if (list == 2) {
        build_regs();
        print_registers();
        return 0;
    }
    if (list) {
        for (size_t i = 0; i < n; i++) puts(cases[i].name);
        return 0;
    }
    if (!g_board) { usage(stderr, argv[0]); return 2; }
    signal(SIGPIPE, SIG_IGN);
    setvbuf(stdout, NULL, _IOLBF, 0);
    /* One clear error, not every case failing on connect: can SOCKET be reached at all? */
    struct sockaddr_un sa = {0};
    sa.sun_family = AF_UNIX;
    if (strlen(g_board) >= sizeof sa.sun_path) {
        fprintf(stderr, "%s: cannot connect to %s: socket path too long (at most %zu bytes)\n", argv[0], g_board,
                sizeof sa.sun_path - 1);
        return 1;
    }
    strcpy(sa.sun_path, g_board);
    struct conn probe = {.fd = -1};
    if (conf_usb_is_usb(g_board)) {
        if (sock_connect(&probe) < 0) {
            fprintf(stderr, "%s: %s\n", argv[0], g_msg);
            return 1;
        }
    } else if ((probe.fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0)) < 0 ||
               connect(probe.fd, (struct sockaddr *)&sa, sizeof sa) < 0) {
        fprintf(stderr, "%s: cannot connect to %s: %s\n", argv[0], g_board, strerror(errno));
        return 1;
    }
    conn_close(&probe); /* waits until the board has seen us go, so the first case gets the board */
    build_regs();
    /* A board that served other hosts: say so, and settle it before the cases. */
    struct conn first = {.fd = -1};
    char why[160] = "";
    g_msg[0] = 0;
    int fresh = open_board(&first) == 0 ? board_is_fresh(&first, why, sizeof why) : -1;
    if (fresh == 0) {
        g_fresh = 0;
        printf("note: the board has served other hosts (%s): putting it in a known state first; the reset "
               "values of CYCLE, RUN_STATUS, RUN_CYCLES, DMA_STATUS and DMA_DONE_BYTES are not judged "
               "(restart the board for that check)\n", why);
        if (board_settle(&first) < 0) fresh = -1;
    }
    conn_close(&first);
    if (fresh < 0) {
        printf("FAIL the board could not be read or settled before the cases: %s\n", g_msg[0] ? g_msg : "failed");
        printf("0 passed, 1 failed\n");
        return 1;
    }
    int passed = 0, failed = 0, skipped = 0;
    for (size_t i = 0; i < n; i++) {
        int hit = !nonly;
        for (int k = 0; k < nonly; k++) hit |= strstr(cases[i].name, only[k]) != NULL;
        if (!hit) continue;
        const struct usb_counterpart *u = conf_usb_is_usb(g_board) ? usb_counterpart(cases[i].name) : NULL;
        char as[80] = "";
        if (u) snprintf(as, sizeof as, " (over USB as %s)", u->usb_name);
        int rc = run_case(&cases[i]);
        if (rc == 0) {
            passed++;
            printf("ok   %s%s\n", cases[i].name, as);
        } else if (rc == 1) {
            skipped++;
            if (g_msg[0]) printf("skip %s: %s\n", cases[i].name, g_msg);
            else printf("skip %s: the board's timeout was not given (%s)\n", cases[i].name,
                        strstr(cases[i].name, "idle") ? "--idle-timeout S" : "--frame-timeout S");
        } else {
            failed++;
            printf("FAIL %s%s: %s\n", cases[i].name, as, g_msg[0] ? g_msg : "failed");
        }
    }
    printf("%d passed, %d failed, %d skipped\n", passed, failed, skipped);
    return failed ? 1 : 0;
}
