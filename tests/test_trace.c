/*
 * test_trace.c - inter-chip and host-link traffic tracing (docs/tracing.md):
 * tracing never changes cycle counts or results (linktest rings and a brute-force
 * render, traced and not, also with a full trace ring that makes chips wait);
 * filters by link, chip, cycle window, kind and snap length; ring mode keeping
 * exactly the last N cycles; traces are deterministic; the three formats read by
 * real readers (tshark with tools/wireshark/tm3.lua, gtkwave's vcd2fst/fst2vcd,
 * python3's json); `tm3 trace summary` figures equal the linktest closed form of
 * docs/architecture.md; the driver refuses bad filters and misuse.
 */
#include "tm3test.h"

#include <errno.h>
#include <fcntl.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>

#include "link.h"
#include "mesh.h"
#include "render.h"
#include "scene_compile.h"
#include "tm3drv.h"
#include "trace.h"

static tm3drv *embedded(void) { return tm3test_embedded(20000); }

/* A board process with link options on <tmp>/NAME.sock; returns its pid. */
static pid_t board_spawn(const char *name, const char *latency, const char *width, char *sock, size_t len)
{
    char file[256];
    snprintf(file, sizeof file, "%s.sock", name);
    const char *extra[] = {"--link-latency", latency, "--link-width", width, NULL};
    return tm3test_board_start_args(file, extra, sock, len);
}

static void board_kill(pid_t pid)
{
    kill(pid, SIGTERM);
    waitpid(pid, NULL, 0);
}

static uint64_t ceil_div(uint64_t a, uint64_t b) { return (a + b - 1) / b; }

/* Load and program a 0->1->2->3->0 linktest ring (no run). */
static void ring_setup(tm3drv *d, unsigned words, unsigned burst, uint64_t seed)
{
    static uint64_t buf[65536];
    for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
        for (unsigned i = 0; i < words; i++) buf[i] = tm3test_ring_word(seed, c, i);
        if (words) DRV_OK(d, tm3drv_dma_write(d, c, 0, buf, (size_t)words * 8));
        uint32_t p[TM3_NUM_PARAMS] = {0};
        p[TM3_LINKTEST_DEST] = (c + 1) % TM3_NUM_CHIPS;
        p[TM3_LINKTEST_DST] = 0x100000;
        p[TM3_LINKTEST_WORDS] = words;
        p[TM3_LINKTEST_BURST] = burst;
        p[TM3_LINKTEST_EXPECT] = words;
        DRV_OK(d, tm3drv_program(d, c, TM3_ROLE_LINKTEST, p));
    }
}

/* Check every chip's received words. */
static void ring_check(tm3drv *d, unsigned words, uint64_t seed)
{
    static uint64_t buf[65536];
    for (unsigned c = 0; c < TM3_NUM_CHIPS && words; c++) {
        DRV_OK(d, tm3drv_dma_read(d, c, 0x100000, buf, (size_t)words * 8));
        unsigned from = (c + TM3_NUM_CHIPS - 1) % TM3_NUM_CHIPS;
        uint64_t mask = (uint64_t)(from + 1) * 0x0101010101010101ull;
        for (unsigned i = 0; i < words; i++)
            if (buf[i] != (tm3test_ring_word(seed, from, i) ^ mask)) TM3_FAIL("chip %u word %u differs", c, i);
    }
}

/* Set up, run, check: RUN_CYCLES. */
static uint64_t ring_run(tm3drv *d, unsigned words, unsigned burst, uint64_t seed)
{
    ring_setup(d, words, burst, seed);
    uint64_t cycles = 0;
    DRV_OK(d, tm3drv_run(d, 30000, &cycles));
    ring_check(d, words, seed);
    return cycles;
}

/* Closed form of docs/architecture.md. */
static uint64_t ring_expect(unsigned words, unsigned burst, unsigned latency, unsigned width)
{
    uint64_t m = ceil_div(words, burst), last = words - (m - 1) * burst;
    return (m - 1) * ceil_div(64ull * burst, width) + ceil_div(64ull * last, width) + latency;
}

static int sink_new(void)
{
    int fd = memfd_create("test-trace-sink", MFD_CLOEXEC);
    CHECK(fd >= 0);
    return fd;
}

/* Stop the trace on d and load its sink. */
static void trace_finish(tm3drv *d, int sink, struct trace_raw *t, struct tm3_trace_status *st)
{
    struct tm3_trace_status s;
    DRV_OK(d, tm3drv_trace_stop(d, &s));
    char err[512];
    if (trace_raw_load(t, sink, err, sizeof err) != 0) TM3_FAIL("load trace: %s", err);
    CHECK(t->hdr.flags & TM3_TRACE_F_COMPLETE);
    CHECK_EQ_U64(t->n, s.records);
    if (st) *st = s;
}

static uint64_t count_chip(const struct trace_raw *t)
{
    uint64_t n = 0;
    for (size_t i = 0; i < t->n; i++) n += t->ev[i].r.link < TM3_TRACE_LINK_H2B;
    return n;
}

/* ---- a small brute-force render ---- */

static void render_setup(struct scene_image *img, struct tm3_camera *cam, uint32_t ntris, uint32_t w, uint32_t h)
{
    struct mesh m;
    char err[256];
    tm3test_random_mesh(&m, ntris, 11, 0.2, 0.4);
    struct scene_opts o = scene_opts_default();
    if (scene_compile(&m, &o, img, err, sizeof err) != 0) TM3_FAIL("compile: %s", err);
    double lo[3], hi[3], c[3], side = 0;
    mesh_bounds(&m, lo, hi);
    for (int k = 0; k < 3; k++) {
        c[k] = (lo[k] + hi[k]) / 2;
        if (hi[k] - lo[k] > side) side = hi[k] - lo[k];
    }
    struct render_view v = {{c[0], c[1], c[2] - 0.9 * side}, {c[0], c[1], c[2]}, {0, 1, 0}, 60, w, h};
    if (render_camera(&img->world, &v, cam, err, sizeof err) != 0) TM3_FAIL("camera: %s", err);
    mesh_free(&m);
}

static void render_once(tm3drv *d, const struct scene_image *img, const struct tm3_camera *cam, struct render_result *r)
{
    char err[512];
    struct render_opts o = render_opts_default();
    o.fidelity = TM3_FIDELITY_FAST;
    if (render_run(d, img, cam, &o, r, err, sizeof err) != 0) TM3_FAIL("render: %s", err);
}

/* ---- tests ---- */

/* Traced and untraced: the same cycles, CYCLE and results, for linktest and a render. */
TM3_TEST(trace_on_off_identical)
{
    uint64_t cyc[2], clk[2];
    for (int traced = 0; traced < 2; traced++) {
        tm3drv *d = embedded();
        int sink = sink_new();
        if (traced) DRV_OK(d, tm3drv_trace_start(d, sink, NULL));
        cyc[traced] = ring_run(d, 777, 7, 42);
        DRV_OK(d, tm3drv_read64(d, TM3_REG_CYCLE, &clk[traced]));
        if (traced) {
            struct trace_raw t;
            trace_finish(d, sink, &t, NULL);
            CHECK_EQ_U64(count_chip(&t), 4 * ceil_div(777, 7));
            CHECK(t.n > count_chip(&t)); /* host frames too */
            trace_raw_free(&t);
        }
        close(sink);
        tm3drv_close(d);
    }
    CHECK_EQ_U64(cyc[0], cyc[1]);
    CHECK_EQ_U64(cyc[0], ring_expect(777, 7, LINK_DEFAULT_LATENCY, LINK_DEFAULT_WIDTH));
    CHECK_EQ_U64(clk[0], clk[1]);

    struct scene_image img;
    struct tm3_camera cam;
    render_setup(&img, &cam, 30, 24, 18);
    struct render_result r[2];
    for (int traced = 0; traced < 2; traced++) {
        tm3drv *d = embedded();
        char err[512], path[600];
        snprintf(path, sizeof path, "%s/render.pcap", tm3test_tmpdir());
        struct trace_session *ts = traced ? trace_session_begin(d, path, NULL, err, sizeof err) : NULL;
        if (traced && !ts) TM3_FAIL("trace_session_begin: %s", err);
        render_once(d, &img, &cam, &r[traced]);
        if (ts && trace_session_end(ts, NULL, err, sizeof err) != 0) TM3_FAIL("trace_session_end: %s", err);
        tm3drv_close(d);
    }
    CHECK_EQ_U64(r[0].run_cycles, r[1].run_cycles);
    CHECK_EQ_U64(r[0].jig_cycles, r[1].jig_cycles);
    CHECK(memcmp(r[0].hits, r[1].hits, (size_t)cam.width * cam.height * sizeof r[0].hits[0]) == 0);
    render_result_free(&r[0]);
    render_result_free(&r[1]);
    scene_image_free(&img);
}

/* 4 x 65536 one-beat messages: the chips' rings fill and drain many times over;
 * nothing is lost and the run is as long as untraced. */
TM3_TEST(trace_backpressure)
{
    tm3drv *d = embedded();
    uint64_t plain = ring_run(d, 65536, 1, 5);
    int sink = sink_new();
    struct tm3_trace_filter f = {.links = TM3_TRACE_CHIP_LINKS};
    DRV_OK(d, tm3drv_trace_start(d, sink, &f));
    uint64_t traced = ring_run(d, 65536, 1, 5);
    struct trace_raw t;
    struct tm3_trace_status st;
    trace_finish(d, sink, &t, &st);
    CHECK_EQ_U64(plain, traced);
    CHECK_EQ_U64(st.dropped, 0);
    CHECK_EQ_U64(t.n, 4 * 65536);
    /* Each link's messages are back to back: one per cycle, seq consecutive. */
    uint64_t last[16], seen[16] = {0};
    for (size_t i = 0; i < t.n; i++) {
        const struct tm3_trace_rec *r = &t.ev[i].r;
        if (seen[r->link]++ && (r->cycle != last[r->link] + 1)) TM3_FAIL("record %zu: link %u gap", i, r->link);
        last[r->link] = r->cycle;
        CHECK_EQ_U64(r->aux, 1);
        CHECK_EQ_U64(r->arrive, r->cycle + LINK_DEFAULT_LATENCY);
    }
    trace_raw_free(&t);
    close(sink);
    tm3drv_close(d);
}

/* One traced ring run (256 words, bursts of 4: 64 messages per link) with filter f,
 * starting at a known cycle (*c0: CYCLE just before the run). */
static void filtered_run(tm3drv *d, const struct tm3_trace_filter *f, struct trace_raw *t, uint64_t *c0)
{
    ring_setup(d, 256, 4, 3);
    int sink = sink_new();
    DRV_OK(d, tm3drv_read64(d, TM3_REG_CYCLE, c0));
    DRV_OK(d, tm3drv_trace_start(d, sink, f));
    uint64_t cycles;
    DRV_OK(d, tm3drv_run(d, 10000, &cycles));
    CHECK_EQ_U64(cycles, 260);
    trace_finish(d, sink, t, NULL);
    close(sink);
}

TM3_TEST(trace_filters)
{
    tm3drv *d = embedded();
    struct trace_raw t;
    uint64_t c0;
    /* One link. */
    struct tm3_trace_filter f = {.links = 1u << TM3_TRACE_LINK_ID(0, 1)};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(t.n, 64);
    for (size_t i = 0; i < t.n; i++) CHECK(t.ev[i].r.link == 1 && t.ev[i].r.src == 0 && t.ev[i].r.dst == 1);
    trace_raw_free(&t);
    /* One chip: its outgoing and incoming link, and host frames (links 0 = all). */
    f = (struct tm3_trace_filter){.chips = 1u << 2};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(count_chip(&t), 128);
    for (size_t i = 0; i < t.n; i++)
        if (t.ev[i].r.link < 16) CHECK(t.ev[i].r.link == TM3_TRACE_LINK_ID(1, 2) || t.ev[i].r.link == TM3_TRACE_LINK_ID(2, 3));
    CHECK(t.n > 128);
    trace_raw_free(&t);
    /* A cycle window: messages start every 4 cycles; [c0+100, c0+200) holds 25 per link. */
    uint64_t base;
    DRV_OK(d, tm3drv_read64(d, TM3_REG_CYCLE, &base));
    /* The run starts after ring_setup's DMA: 4 x ceil(2048/4) cycles from here. */
    uint64_t start = base + 4 * 512;
    f = (struct tm3_trace_filter){.cycle_from = start + 100, .cycle_to = start + 200};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(c0, start);
    CHECK_EQ_U64(t.n, 100);
    for (size_t i = 0; i < t.n; i++) CHECK(t.ev[i].r.cycle >= start + 100 && t.ev[i].r.cycle < start + 200);
    trace_raw_free(&t);
    /* Kinds: linktest data (kind 1) is all of it; ISECT_REQ none of it. */
    f = (struct tm3_trace_filter){.links = TM3_TRACE_CHIP_LINKS, .nkinds = 1, .kinds = {1}};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(t.n, 256);
    trace_raw_free(&t);
    f = (struct tm3_trace_filter){.nkinds = 2, .kinds = {0x10, 0x11}};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(count_chip(&t), 0);
    CHECK(t.n > 0);
    trace_raw_free(&t);
    /* Host link only; and a snap length. */
    f = (struct tm3_trace_filter){.links = TM3_TRACE_HOST_BIT};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(count_chip(&t), 0);
    int saw_run_ctrl = 0;
    for (size_t i = 0; i < t.n; i++) {
        const struct trace_event *e = &t.ev[i];
        CHECK(e->r.caplen >= 16 && e->r.caplen == e->r.bits / 8);
        struct tm3_msg_hdr h;
        tm3_hdr_decode(e->data, &h);
        CHECK_EQ_U64(h.command, e->r.kind);
        CHECK_EQ_U64(h.size * 8, e->r.bits);
        if (e->r.link == TM3_TRACE_LINK_H2B && h.command == TM3_CMD_REG_WRITE && tm3_get_le32(e->data + 16) == TM3_REG_RUN_CTRL)
            saw_run_ctrl = 1;
    }
    CHECK(saw_run_ctrl);
    trace_raw_free(&t);
    f = (struct tm3_trace_filter){.links = TM3_TRACE_CHIP_LINKS, .snap_bytes = 8};
    filtered_run(d, &f, &t, &c0);
    CHECK_EQ_U64(t.n, 256);
    for (size_t i = 0; i < t.n; i++) CHECK_EQ_U64(t.ev[i].r.caplen, 8);
    trace_raw_free(&t);
    tm3drv_close(d);
}

/* Ring mode keeps exactly the records of the last N cycles, across runs too. */
TM3_TEST(trace_ring_mode)
{
    const uint64_t n = 50;
    struct trace_raw full, ring;
    for (int k = 0; k < 2; k++) {
        tm3drv *d = embedded();
        int sink = sink_new();
        struct tm3_trace_filter f = {.ring_cycles = k ? n : 0};
        ring_setup(d, 256, 4, 9);
        DRV_OK(d, tm3drv_trace_start(d, sink, &f));
        uint64_t cycles;
        DRV_OK(d, tm3drv_run(d, 10000, &cycles));
        DRV_OK(d, tm3drv_run(d, 10000, &cycles)); /* a second run: the first falls out */
        trace_finish(d, sink, k ? &ring : &full, NULL);
        close(sink);
        tm3drv_close(d);
    }
    CHECK(ring.hdr.flags & TM3_TRACE_F_RING);
    CHECK_EQ_U64(ring.hdr.ring_cycles, n);
    uint64_t end = ring.hdr.end_cycle;
    CHECK_EQ_U64(full.hdr.end_cycle, end);
    /* The chip records of the full trace in the last n cycles, in order, are the ring's. */
    size_t j = 0;
    for (size_t i = 0; i < full.n; i++) {
        const struct tm3_trace_rec *r = &full.ev[i].r;
        if (r->link >= 16 || end - r->cycle > n) continue;
        while (j < ring.n && ring.ev[j].r.link >= 16) j++;
        if (j == ring.n) TM3_FAIL("ring trace lacks full record %zu (cycle %llu)", i, (unsigned long long)r->cycle);
        CHECK(memcmp(&ring.ev[j].r, r, sizeof *r) == 0);
        j++;
    }
    uint64_t ring_chip = count_chip(&ring);
    /* 4 links x messages starting in [end - 50, end): 4-cycle messages, the last run's end at end. */
    CHECK_EQ_U64(ring_chip, 4 * 11); /* messages 53..63 of each link start at end - 48 .. end - 8 */
    for (size_t i = 0; i < ring.n; i++) CHECK(end - ring.ev[i].r.cycle <= n);
    for (; j < ring.n; j++) CHECK(ring.ev[j].r.link >= 16);
    trace_raw_free(&full);
    trace_raw_free(&ring);
}

/* Two fresh boards, the same requests: byte-identical chip-link traces. */
TM3_TEST(trace_deterministic)
{
    uint8_t *bytes[2];
    off_t len[2];
    for (int k = 0; k < 2; k++) {
        tm3drv *d = embedded();
        int sink = sink_new();
        struct tm3_trace_filter f = {.links = TM3_TRACE_CHIP_LINKS};
        DRV_OK(d, tm3drv_trace_start(d, sink, &f));
        ring_run(d, 1000, 3, 77);
        ring_run(d, 100, 16, 78);
        DRV_OK(d, tm3drv_trace_stop(d, NULL));
        len[k] = lseek(sink, 0, SEEK_END);
        CHECK(len[k] > 128);
        bytes[k] = malloc((size_t)len[k]);
        CHECK(pread(sink, bytes[k], (size_t)len[k], 0) == len[k]);
        close(sink);
        tm3drv_close(d);
    }
    CHECK_EQ_U64(len[0], len[1]);
    CHECK(memcmp(bytes[0], bytes[1], (size_t)len[0]) == 0);
    free(bytes[0]);
    free(bytes[1]);
}

/* Run a command, stdout and stderr to files in the tmpdir; its exit status. */
static int run_cmd(const char *cmd)
{
    int rc = system(cmd);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : 128;
}

static int have_tool(const char *name)
{
    char cmd[256];
    snprintf(cmd, sizeof cmd, "command -v %s >/dev/null 2>&1", name);
    return run_cmd(cmd) == 0;
}

/* Read a whole small file into a NUL-terminated buffer (caller frees). */
static char *slurp(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f) TM3_FAIL("open %s: %s", path, strerror(errno));
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *b = malloc((size_t)n + 1);
    CHECK(b && fread(b, 1, (size_t)n, f) == (size_t)n);
    b[n] = 0;
    fclose(f);
    return b;
}

/* A ring run traced into path (any format) through a session. */
static void traced_ring_to(const char *path, const char *spec, unsigned words, unsigned burst)
{
    tm3drv *d = embedded();
    char err[512];
    struct trace_opts o = {0};
    if (spec && trace_opts_parse(&o, spec, err, sizeof err)) TM3_FAIL("spec %s: %s", spec, err);
    struct trace_session *ts = trace_session_begin(d, path, &o, err, sizeof err);
    if (!ts) TM3_FAIL("trace_session_begin %s: %s", path, err);
    ring_run(d, words, burst, 21);
    if (trace_session_end(ts, NULL, err, sizeof err)) TM3_FAIL("trace_session_end %s: %s", path, err);
    tm3drv_close(d);
}

/* The dissector in the repo, found from the build directory or the working directory. */
static void lua_path(char *out, size_t len)
{
    snprintf(out, len, "%s/../tools/wireshark/tm3.lua", tm3test_bindir());
    if (access(out, R_OK) != 0) snprintf(out, len, "tools/wireshark/tm3.lua");
    if (access(out, R_OK) != 0) TM3_FAIL("tools/wireshark/tm3.lua not found (from %s or the working directory)",
                                         tm3test_bindir());
    char *abs = realpath(out, NULL);
    CHECK(abs);
    snprintf(out, len, "%s", abs);
    free(abs);
}

TM3_TEST(trace_pcap_tshark)
{
    char pcap[512], lua[1024], cmd[4096], outp[600];
    snprintf(pcap, sizeof pcap, "%s/ring.pcap", tm3test_tmpdir());
    traced_ring_to(pcap, NULL, 256, 4);
    struct trace_summary s;
    char err[512];
    if (trace_summary_pcap(pcap, &s, err, sizeof err)) TM3_FAIL("summary: %s", err);
    CHECK_EQ_U64(s.link[TM3_TRACE_LINK_ID(0, 1)].msgs, 64);
    CHECK(s.link[TM3_TRACE_LINK_H2B].msgs > 0 && s.link[TM3_TRACE_LINK_B2H].msgs > 0);
    if (!have_tool("tshark")) {
        printf("SKIP: tshark not installed\n");
        fprintf(stderr, "  SKIP: tshark not installed\n");
        return;
    }
    lua_path(lua, sizeof lua);
    snprintf(outp, sizeof outp, "%s/tshark.txt", tm3test_tmpdir());
    /* HOME in the scratch dir: tshark may create its profile there, root or not. */
    snprintf(cmd, sizeof cmd,
             "HOME=%s tshark -n -X lua_script:%s -r %s -T fields -E separator=, -e tm3.link -e tm3.src -e tm3.dst "
             "-e tm3.kind_name -e tm3.cycle -e tm3.beats -e tm3.msg.words > %s 2>%s/tshark.err",
             tm3test_tmpdir(), lua, pcap, outp, tm3test_tmpdir());
    if (run_cmd(cmd) != 0) {
        snprintf(cmd, sizeof cmd, "cat %s/tshark.err >&2", tm3test_tmpdir());
        run_cmd(cmd);
        TM3_FAIL("tshark failed");
    }
    char *txt = slurp(outp);
    uint64_t lines = 0, data01 = 0, host = 0;
    for (char *line = strtok(txt, "\n"); line; line = strtok(NULL, "\n")) {
        unsigned link, src, dst;
        char kind[64] = "";
        unsigned long long cycle;
        lines++;
        if (sscanf(line, "%u,%u,%u,%63[^,],%llu", &link, &src, &dst, kind, &cycle) != 5)
            TM3_FAIL("tshark line '%s' lacks tm3 fields", line);
        if (link < 16) {
            CHECK_EQ_U64(link, src * 4 + dst);
            CHECK(!strcmp(kind, "LINKTEST_DATA"));
            CHECK(strstr(line, ",4,4") != NULL); /* 4 beats, 4 words */
            data01 += link == 1;
        } else {
            host++;
            CHECK(strcmp(kind, "") != 0);
        }
    }
    free(txt);
    CHECK_EQ_U64(lines, s.records);
    CHECK_EQ_U64(data01, 64);
    CHECK_EQ_U64(host, s.link[16].msgs + s.link[17].msgs);
    /* A display filter on a tm3 field. */
    snprintf(cmd, sizeof cmd, "HOME=%s tshark -n -X lua_script:%s -r %s -Y 'tm3.link == 6' 2>/dev/null | wc -l > %s",
             tm3test_tmpdir(), lua, pcap, outp);
    CHECK(run_cmd(cmd) == 0);
    txt = slurp(outp);
    CHECK_EQ_U64(strtoull(txt, NULL, 10), 64);
    free(txt);
}

TM3_TEST(trace_vcd_reader)
{
    char vcd[512], fst[512], cmd[2048];
    snprintf(vcd, sizeof vcd, "%s/ring.vcd", tm3test_tmpdir());
    snprintf(fst, sizeof fst, "%s/ring.fst", tm3test_tmpdir());
    traced_ring_to(vcd, "links=0>1+1>2+host", 64, 16);
    char *txt = slurp(vcd);
    CHECK_STR_CONTAINS(txt, "$scope module link_0_1 $end");
    CHECK_STR_CONTAINS(txt, "$var wire 64 ");
    free(txt);
    if (!have_tool("vcd2fst")) {
        printf("SKIP: vcd2fst (gtkwave) not installed\n");
        fprintf(stderr, "  SKIP: vcd2fst (gtkwave) not installed\n");
        return;
    }
    snprintf(cmd, sizeof cmd, "vcd2fst -v %s -f %s > %s/vcd2fst.txt 2>&1", vcd, fst, tm3test_tmpdir());
    if (run_cmd(cmd) != 0) TM3_FAIL("vcd2fst failed on the trace");
    snprintf(cmd, sizeof cmd, "grep -i -E 'error|warn|unknown' %s/vcd2fst.txt >&2", tm3test_tmpdir());
    CHECK(run_cmd(cmd) != 0); /* no complaint */
    /* Back to VCD through the FST reader: the link scopes and their changes survive. */
    char back[600];
    snprintf(back, sizeof back, "%s/back.vcd", tm3test_tmpdir());
    snprintf(cmd, sizeof cmd, "fst2vcd -f %s -o %s > /dev/null 2>&1", fst, back);
    CHECK(run_cmd(cmd) == 0);
    txt = slurp(back);
    CHECK_STR_CONTAINS(txt, "link_0_1");
    CHECK_STR_CONTAINS(txt, "valid");
    CHECK_STR_CONTAINS(txt, "busy");
    free(txt);
}

TM3_TEST(trace_json_python)
{
    char json[512], py[600], cmd[2048];
    snprintf(json, sizeof json, "%s/ring.json", tm3test_tmpdir());
    traced_ring_to(json, NULL, 256, 4);
    if (!have_tool("python3")) {
        printf("SKIP: python3 not installed\n");
        fprintf(stderr, "  SKIP: python3 not installed\n");
        return;
    }
    snprintf(py, sizeof py, "%s/check.py", tm3test_tmpdir());
    FILE *f = fopen(py, "w");
    CHECK(f);
    fputs("import json, sys\n"
          "d = json.load(open(sys.argv[1]))\n"
          "ev = d['traceEvents']\n"
          "names = {e['pid']: e['args']['name'] for e in ev if e['ph'] == 'M' and e['name'] == 'process_name'}\n"
          "assert all(names[c] == 'chip %d' % c for c in range(4)), names\n"
          "s = {e['id']: e for e in ev if e['ph'] == 's'}\n"
          "fl = {e['id']: e for e in ev if e['ph'] == 'f'}\n"
          "assert len(s) == 256 and set(s) == set(fl), (len(s), len(fl))\n"
          "for i, a in s.items():\n"
          "    b = fl[i]\n"
          "    assert b['pid'] == (a['pid'] + 1) % 4 and b['ts'] > a['ts'] and b.get('bp') == 'e', (a, b)\n"
          "x = [e for e in ev if e['ph'] == 'X' and e['cat'] == 'link' and 'to' in e['args']]\n"
          "assert len(x) == 256 and all(e['dur'] > 0 and e['name'] == 'LINKTEST_DATA' for e in x)\n"
          "assert any(e['ph'] == 'X' and e['cat'] == 'host' for e in ev)\n"
          "print('ok', len(ev))\n",
          f);
    fclose(f);
    snprintf(cmd, sizeof cmd, "python3 %s %s >&2", py, json);
    CHECK(run_cmd(cmd) == 0);
}

/* Summary figures of linktest rings against the closed form, two link configurations. */
TM3_TEST(trace_summary_closed_form)
{
    static const struct { const char *lat, *wid; unsigned latency, width, words, burst; } cases[] = {
        {"4", "64", 4, 64, 256, 4},
        {"17", "32", 17, 32, 513, 5},
    };
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        char sock[400], err[512], pcap[512];
        pid_t pid = board_spawn("sum", cases[k].lat, cases[k].wid, sock, sizeof sock);
        tm3drv *d = tm3drv_open(sock, 10000, err, sizeof err);
        if (!d) TM3_FAIL("open: %s", err);
        snprintf(pcap, sizeof pcap, "%s/sum%zu.pcap", tm3test_tmpdir(), k);
        struct trace_opts o = {.filter = {.links = TM3_TRACE_CHIP_LINKS}};
        struct trace_session *ts = trace_session_begin(d, pcap, &o, err, sizeof err);
        if (!ts) TM3_FAIL("begin: %s", err);
        uint64_t cycles = ring_run(d, cases[k].words, cases[k].burst, 31);
        if (trace_session_end(ts, NULL, err, sizeof err)) TM3_FAIL("end: %s", err);
        tm3drv_close(d);
        board_kill(pid);
        uint64_t want = ring_expect(cases[k].words, cases[k].burst, cases[k].latency, cases[k].width);
        CHECK_EQ_U64(cycles, want);
        uint64_t m = ceil_div(cases[k].words, cases[k].burst), last = cases[k].words - (m - 1) * cases[k].burst;
        uint64_t busy = (m - 1) * ceil_div(64ull * cases[k].burst, cases[k].width) + ceil_div(64ull * last, cases[k].width);
        struct trace_summary s;
        if (trace_summary_pcap(pcap, &s, err, sizeof err)) TM3_FAIL("summary: %s", err);
        CHECK_EQ_U64(s.records, 4 * m);
        CHECK_EQ_U64(s.end_cycle - s.first_cycle, want);
        for (unsigned c = 0; c < TM3_NUM_CHIPS; c++) {
            const struct trace_link_summary *l = &s.link[TM3_TRACE_LINK_ID(c, (c + 1) % 4)];
            CHECK_EQ_U64(l->msgs, m);
            CHECK_EQ_U64(l->bytes, 8ull * cases[k].words);
            CHECK_EQ_U64(l->busy, busy);
            CHECK_EQ_U64(l->longest_stall, 0);
        }
        /* The tool prints the same figures. */
        char cmd[2048], outp[600], expect[128];
        snprintf(outp, sizeof outp, "%s/sum.txt", tm3test_tmpdir());
        snprintf(cmd, sizeof cmd, "%s/tm3 trace summary %s > %s", tm3test_bindir(), pcap, outp);
        CHECK(run_cmd(cmd) == 0);
        char *txt = slurp(outp);
        snprintf(expect, sizeof expect, "%-12s %10llu %12llu %12llu %11.2f%% %14u", "2->3", (unsigned long long)m,
                 8ull * cases[k].words, (unsigned long long)busy, 100.0 * (double)busy / (double)want, 0);
        CHECK_STR_CONTAINS(txt, expect);
        snprintf(expect, sizeof expect, "(%llu cycles)", (unsigned long long)want);
        CHECK_STR_CONTAINS(txt, expect);
        free(txt);
        snprintf(cmd, sizeof cmd, "%s/tm3 trace summary --json %s > %s", tm3test_bindir(), pcap, outp);
        CHECK(run_cmd(cmd) == 0);
        txt = slurp(outp);
        snprintf(expect, sizeof expect, "\"link\":\"0->1\", \"messages\":%llu, \"bytes\":%u, \"busy_cycles\":%llu",
                 (unsigned long long)m, 8 * cases[k].words, (unsigned long long)busy);
        CHECK_STR_CONTAINS(txt, expect);
        free(txt);
    }
    /* Not a trace: refused with a message, exit 1; usage errors exit 2. */
    char cmd[2048];
    snprintf(cmd, sizeof cmd, "%s/tm3 trace summary %s/nothing.pcap 2>/dev/null", tm3test_bindir(), tm3test_tmpdir());
    CHECK_EQ_U64(run_cmd(cmd), 1);
    snprintf(cmd, sizeof cmd, "%s/tm3 trace frobnicate 2>/dev/null", tm3test_bindir());
    CHECK_EQ_U64(run_cmd(cmd), 2);
}

/* A brute-force render traced: per link message counts agree with the isect unit's counters. */
TM3_TEST(trace_render_summary)
{
    struct scene_image img;
    struct tm3_camera cam;
    render_setup(&img, &cam, 20, 30, 12);
    tm3drv *d = embedded();
    char err[512], pcap[512], json[512];
    snprintf(pcap, sizeof pcap, "%s/render.pcap", tm3test_tmpdir());
    snprintf(json, sizeof json, "%s/render.json", tm3test_tmpdir());
    struct trace_opts o = {0};
    CHECK(trace_opts_parse(&o, "kinds=0x10+0x11+0x20", err, sizeof err) == 0);
    struct trace_session *ts = trace_session_begin(d, pcap, &o, err, sizeof err);
    if (!ts) TM3_FAIL("begin: %s", err);
    struct render_result r;
    render_once(d, &img, &cam, &r);
    struct tm3_trace_status st;
    if (trace_session_end(ts, &st, err, sizeof err)) TM3_FAIL("end: %s", err);
    struct trace_summary s;
    if (trace_summary_pcap(pcap, &s, err, sizeof err)) TM3_FAIL("summary: %s", err);
    uint64_t groups = ceil_div((uint64_t)cam.width * cam.height, 3);
    const struct trace_link_summary *req = &s.link[TM3_TRACE_LINK_ID(RENDER_CHIP_JIG, RENDER_CHIP_ISECT)];
    const struct trace_link_summary *res = &s.link[TM3_TRACE_LINK_ID(RENDER_CHIP_ISECT, RENDER_CHIP_JIG)];
    CHECK(req->msgs >= groups);
    CHECK_EQ_U64(req->msgs, res->msgs);
    if (r.have_isect_stats) CHECK_EQ_U64(req->msgs, r.isect_requests);
    CHECK_EQ_U64(req->bytes, req->msgs * 88);  /* 704 bits */
    CHECK_EQ_U64(res->bytes, res->msgs * 56);  /* 448 bits */
    CHECK_EQ_U64(req->busy, req->msgs * 11);
    CHECK(st.dropped == 0);
    render_result_free(&r);
    /* The same render as JSON through a second session. */
    ts = trace_session_begin(d, json, NULL, err, sizeof err);
    if (!ts) TM3_FAIL("begin: %s", err);
    render_once(d, &img, &cam, &r);
    if (trace_session_end(ts, NULL, err, sizeof err)) TM3_FAIL("end: %s", err);
    render_result_free(&r);
    tm3drv_close(d);
    scene_image_free(&img);
}

/* Refusals: bad filters, bad paths, a second trace, stopping during a run. */
TM3_TEST(trace_refusals)
{
    char err[512], path[600];
    struct tm3_trace_filter bad[] = {
        {.links = 1}, {.links = 1u << 17}, {.chips = 0x10}, {.cycle_from = 10, .cycle_to = 10},
        {.nkinds = 9}, {.ring_cycles = (1ull << 48) + 1}, {.snap_bytes = 129},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++)
        CHECK(tm3drv_trace_filter_check(&bad[i], err, sizeof err) == TM3DRV_E_USAGE);
    struct trace_opts o = {0};
    CHECK(trace_opts_parse(&o, "links=0>1+3>2+host,chips=1+2,from=5,to=900,kinds=0x10+17,ring=400,snap=16", err,
                           sizeof err) == 0);
    CHECK_EQ_U64(o.filter.links, 1u << 1 | 1u << 14 | TM3_TRACE_HOST_BIT);
    CHECK_EQ_U64(o.filter.chips, 6);
    CHECK_EQ_U64(o.filter.cycle_from, 5);
    CHECK_EQ_U64(o.filter.cycle_to, 900);
    CHECK_EQ_U64(o.filter.nkinds, 2);
    CHECK_EQ_U64(o.filter.kinds[1], 17);
    CHECK_EQ_U64(o.filter.ring_cycles, 400);
    CHECK_EQ_U64(o.filter.snap_bytes, 16);
    const char *bad_specs[] = {"links=0>0", "links=4>1", "chips=4", "kinds=1+2+3+4+5+6+7+8+9", "to=0", "snap=0",
                               "snap=129", "ring=-1", "from=5,to=5", "colour=red", "links", "=3", "from=12x"};
    for (size_t i = 0; i < sizeof bad_specs / sizeof bad_specs[0]; i++) {
        struct trace_opts p = {0};
        if (trace_opts_parse(&p, bad_specs[i], err, sizeof err) == 0) TM3_FAIL("spec '%s' accepted", bad_specs[i]);
    }
    tm3drv *d = embedded();
    CHECK(tm3drv_features(d) & TM3_FEAT_TRACE);
    CHECK(trace_session_begin(d, "x.txt", NULL, err, sizeof err) == NULL);
    CHECK_STR_CONTAINS(err, "unknown format");
    CHECK(trace_session_begin(d, tm3test_tmpdir(), NULL, err, sizeof err) == NULL);
    snprintf(path, sizeof path, "%s/no/such/dir/t.pcap", tm3test_tmpdir());
    CHECK(trace_session_begin(d, path, NULL, err, sizeof err) == NULL);
    CHECK_STR_CONTAINS(err, "not writable");
    CHECK(tm3drv_trace_start(d, -1, NULL) == TM3DRV_E_USAGE);
    int pfd[2];
    CHECK(pipe(pfd) == 0);
    CHECK_EQ_I64(tm3drv_trace_start(d, pfd[1], NULL), -TM3_E_TRACE);
    close(pfd[0]);
    close(pfd[1]);
    int sink = sink_new(), sink2 = sink_new();
    DRV_OK(d, tm3drv_trace_start(d, sink, NULL));
    CHECK_EQ_I64(tm3drv_trace_start(d, sink2, NULL), -TM3_E_TRACE);
    CHECK_STR_CONTAINS(tm3drv_errmsg(d), "already on");
    ring_setup(d, 65536, 1, 1);
    DRV_OK(d, tm3drv_run_start(d));
    CHECK_EQ_I64(tm3drv_trace_stop(d, NULL), -TM3_E_RUN_BUSY);
    struct tm3_trace_status st;
    DRV_OK(d, tm3drv_trace_status(d, &st));
    CHECK_EQ_U64(st.state, 1);
    uint64_t cycles;
    DRV_OK(d, tm3drv_run_wait(d, 30000, &cycles));
    DRV_OK(d, tm3drv_trace_stop(d, &st));
    CHECK_EQ_U64(st.state, 0);
    CHECK(st.records >= 4 * 65536);
    DRV_OK(d, tm3drv_trace_stop(d, &st)); /* none on: fine */
    /* A sink that is not a trace is refused by the reader. */
    CHECK(ftruncate(sink2, 4096) == 0);
    struct trace_raw t;
    CHECK(trace_raw_load(&t, sink2, err, sizeof err) != 0);
    CHECK_STR_CONTAINS(err, "not a tm3 trace");
    close(sink);
    close(sink2);
    tm3drv_close(d);
}
