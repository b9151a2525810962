/*
 * test_fuzz_regress.c - one test per defect the fuzzers found (docs/reliability.md),
 * each the smallest input that showed it, run by the normal suite under gcc, clang
 * and the sanitizers; and the pure seams the fuzzers drive (hostlink_header,
 * hostlink_decode, mesh_load_memory).  The fuzzers' own reproducers are in
 * tests/fuzz/regress/ and are replayed by `make fuzz-smoke`.
 */
#include "tm3test.h"

#include <fcntl.h>
#include <math.h>
#include <unistd.h>

#include "hostlink.h"
#include "mesh_load.h"
#include "trace_raw.h"
#include "tm3drv.h"

static tm3drv *open_board(void)
{
    char err[256];
    tm3drv *d = tm3drv_open_embedded(tm3test_bindir(), 0, err, sizeof err);
    if (!d) TM3_FAIL("embedded board: %s", err);
    return d;
}

/* Write n bytes of data to the scratch file name; its path. */
static const char *tmp_file(const char *name, const void *data, size_t n)
{
    return tm3test_write_file(tm3test_tmp_path(name), data, n);
}

/* Found by fuzz_hostlink: a refused DMA start wrote its TO_HOST and IRQ bits into
 * DMA_CTRL; a refused write must change nothing but DMA_STATUS and the sticky
 * errors (docs/protocol.md §2). */
TM3_TEST(fuzz_regress_dma_ctrl_refused_start)
{
    tm3drv *d = open_board();
    uint32_t v;
    DRV_OK(d, tm3drv_write32(d, TM3_REG_DMA_CHIP, 9));
    CHECK_EQ_I64(tm3drv_write32(d, TM3_REG_DMA_CTRL, TM3_DMA_CTRL_START | TM3_DMA_CTRL_TO_HOST | TM3_DMA_CTRL_IRQ),
                 -TM3_E_CHIP);
    DRV_OK(d, tm3drv_read32(d, TM3_REG_DMA_CTRL, &v));
    CHECK_EQ_U64(v, 0);
    DRV_OK(d, tm3drv_read32(d, TM3_REG_DMA_STATUS, &v));
    CHECK_EQ_U64(v, TM3_DMA_STATUS_ERROR | TM3_E_CHIP << TM3_DMA_STATUS_CODE_SHIFT);
    /* After a transfer DMA_CTRL holds its bits; a refused start keeps them. */
    DRV_OK(d, tm3drv_dma_from_sram(d, 0, 0, 0, 64));
    DRV_OK(d, tm3drv_read32(d, TM3_REG_DMA_CTRL, &v));
    uint32_t after = v;
    CHECK((after & TM3_DMA_CTRL_START) == 0 && (after & TM3_DMA_CTRL_TO_HOST));
    DRV_OK(d, tm3drv_write32(d, TM3_REG_DMA_LEN, 0));
    CHECK_EQ_I64(tm3drv_write32(d, TM3_REG_DMA_CTRL, TM3_DMA_CTRL_START), -TM3_E_DMA_RANGE);
    DRV_OK(d, tm3drv_read32(d, TM3_REG_DMA_CTRL, &v));
    CHECK_EQ_U64(v, after);
    CHECK_EQ_I64(tm3drv_close(d), 0);
}

/* The frame checks the board and fuzz_hostlink share: size, then type and reserved
 * bits, command, length, negotiation (docs/protocol.md §1). */
TM3_TEST(fuzz_regress_frame_checks)
{
    uint8_t f[TM3_MSG_HDR_BYTES + 16] = {0};
    struct tm3_msg_hdr h = {15, 3, TM3_CMD_REG_READ, TM3_MSGF_REQUEST, 0, 0};
    struct hostlink_req q;
    tm3_hdr_encode(f, &h);
    CHECK_EQ_U64(hostlink_header(f, &h), TM3_E_FRAME);
    h.size = TM3_MSG_MAX_BYTES + 1;
    tm3_hdr_encode(f, &h);
    CHECK_EQ_U64(hostlink_header(f, &h), TM3_E_FRAME);
    h.size = TM3_MSG_HDR_BYTES + 8;
    tm3_hdr_encode(f, &h);
    CHECK_EQ_U64(hostlink_header(f, &h), TM3_OK);
    CHECK_EQ_U64(h.id, 3);
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 8, 0, &q), TM3_E_NOT_NEGOTIATED);
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 7, 0, &q), TM3_E_LEN);
    tm3_put_le32(f + 16, TM3_REG_SCRATCH);
    tm3_put_le32(f + 20, 4);
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 8, 1, &q), TM3_OK);
    CHECK_EQ_U64(q.command, TM3_CMD_REG_READ);
    CHECK_EQ_U64(q.u.reg_read.offset, TM3_REG_SCRATCH);
    CHECK_EQ_U64(q.u.reg_read.width, 4);
    h.flags = TM3_MSGF_REPLY;
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 7, 1, &q), TM3_E_FLAGS); /* flags before length */
    h.flags = 0;
    h.status = 1;
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 8, 1, &q), TM3_E_FLAGS);
    h.status = 0;
    h.command = TM3_CMD_IRQ;
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 16, 1, &q), TM3_E_NO_CMD);
    h.command = 0;
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 0, 1, &q), TM3_E_NO_CMD);
    h.command = TM3_CMD_VERSION; /* the one command allowed before negotiation */
    CHECK_EQ_U64(hostlink_decode(&h, f + 16, 16, 0, &q), TM3_OK);
}

static const char obj_tri[] = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n";

/* mesh_load_memory reads what mesh_load reads. */
TM3_TEST(fuzz_regress_mesh_load_memory)
{
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(obj_tri, sizeof obj_tri - 1, "obj", &m, err, sizeof err), MESH_OK);
    CHECK_EQ_U64(m.ntris, 1);
    CHECK_EQ_U64(m.nverts, 3);
    CHECK(m.verts[1][0] == 1.0f && m.colors == NULL);
    mesh_free(&m);
    CHECK_EQ_U64(mesh_load_memory(obj_tri, 0, "obj", &m, err, sizeof err), MESH_E_ARG);
    CHECK_EQ_U64(mesh_load_memory("garbage", 7, "ply", &m, err, sizeof err), MESH_E_FORMAT);
    CHECK(m.verts == NULL && m.ntris == 0);
}

/* Found by fuzz_mesh: assimp 5.2 loops forever on a PLY header that does not end in
 * an end_header line with its line end (tm3 compile hung on a 19-byte file). */
TM3_TEST(fuzz_regress_ply_header_without_end)
{
    static const char *const bad[] = {
        "ply\nformat ascii 1.0\n",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n0\n",
        "\n\nPLY\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n0000",
        "ply\nformat ascii \noperty list\nend_header", /* end_header without its line end */
        "ply\nformat ascii 1.0\nprend_header\n",
    };
    struct mesh m;
    char err[256];
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        CHECK_EQ_U64(mesh_load_memory(bad[i], strlen(bad[i]), "ply", &m, err, sizeof err), MESH_E_FORMAT);
        CHECK_STR_CONTAINS(err, "end_header");
    }
    const char *path = tmp_file("truncated.ply", bad[0], strlen(bad[0]));
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_E_FORMAT);
    CHECK_STR_CONTAINS(err, "end_header");
    /* a header that does end still loads */
    static const char good[] = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                               "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                               "end_header \r\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    CHECK_EQ_U64(mesh_load_memory(good, sizeof good - 1, "ply", &m, err, sizeof err), MESH_OK);
    CHECK_EQ_U64(m.ntris, 1);
    mesh_free(&m);
}

/* Found by fuzz_mesh: assimp 5.2 allocates and loops over every element a PLY header
 * declares, however few bytes follow (about 140 bytes and 1 us per face: a 300-byte
 * file declaring 61 million faces took a minute and 8 GB). */
TM3_TEST(fuzz_regress_ply_declared_counts)
{
    static const char hdr[] = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                              "property float z\nelement face %s\nproperty list uchar int vertex_indices\n"
                              "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    static const char *const counts[] = {"61111111", "4294967297", "99999999999999999999999"};
    struct mesh m;
    char data[512], err[256];
    for (size_t i = 0; i < sizeof counts / sizeof counts[0]; i++) {
        int n = snprintf(data, sizeof data, hdr, counts[i]);
        CHECK_EQ_U64(mesh_load_memory(data, (size_t)n, "ply", &m, err, sizeof err), MESH_E_FORMAT);
        CHECK_STR_CONTAINS(err, "bytes follow");
    }
    int n = snprintf(data, sizeof data, hdr, "61111111");
    const char *path = tmp_file("counts.ply", data, (size_t)n);
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_E_FORMAT);
    n = snprintf(data, sizeof data, hdr, "1");
    CHECK_EQ_U64(mesh_load_memory(data, (size_t)n, "ply", &m, err, sizeof err), MESH_OK);
    CHECK_EQ_U64(m.ntris, 1);
    mesh_free(&m);
}

/* Found by fuzz_mesh (after valgrind named the input of heap damage ASan saw later):
 * assimp 5.2 overruns a heap buffer when a PLY header declares an element twice, the
 * second time with more instances - and then reports success. */
TM3_TEST(fuzz_regress_ply_element_twice)
{
    static const char ply[] = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                              "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                              "element face 3\nproperty list uchar int vertex_indices\nend_header\n"
                              "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n3 0 1 2\n3 0 2 1\n";
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(ply, sizeof ply - 1, "ply", &m, err, sizeof err), MESH_E_FORMAT);
    CHECK_STR_CONTAINS(err, "declares element \"face\" twice");
    const char *path = tmp_file("twice.ply", ply, strlen(ply));
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_E_FORMAT);
}

/* Found by fuzz_mesh: assimp 5.2 allocates whatever a list's count in a PLY body says
 * (an ascii face "1000000000 0 1 2" in a 200-byte file took 24 s and 15 GB). */
TM3_TEST(fuzz_regress_ply_list_counts)
{
    static const char ascii[] = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                                "property float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                                "end_header\n0 0 0\n1 0 0\n0 1 0\n1000000000 0 1 2\n";
    static const char bin_hdr[] = "ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\n"
                                  "property float y\nproperty float z\nelement face 1\n"
                                  "property list uint int vertex_indices\nend_header\n";
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(ascii, sizeof ascii - 1, "ply", &m, err, sizeof err), MESH_E_FORMAT);
    CHECK_STR_CONTAINS(err, "claims 1000000000 values");
    char odd[sizeof ascii + 8];
    for (int k = 0; k < 2; k++) { /* counts the guard itself once mishandled (NaN), and negative ones */
        int keep = (int)(strstr(ascii, "1000000000") - ascii);
        snprintf(odd, sizeof odd, "%.*s%s 0 1 2\n", keep, ascii, k ? "-4" : "nan");
        CHECK_EQ_U64(mesh_load_memory(odd, strlen(odd), "ply", &m, err, sizeof err), MESH_E_FORMAT);
    }
    uint8_t bin[sizeof bin_hdr + 64] = {0};
    size_t n = sizeof bin_hdr - 1;
    memcpy(bin, bin_hdr, n);
    n += 36; /* three vertices, all zero */
    const uint8_t count[4] = {0x1d, 0xcd, 0x65, 0x00}; /* 500000000, big-endian */
    memcpy(bin + n, count, 4);
    n += 4 + 12; /* and three indices */
    CHECK_EQ_U64(mesh_load_memory(bin, n, "ply", &m, err, sizeof err), MESH_E_FORMAT);
    CHECK_STR_CONTAINS(err, "claims 500000000 values");
    const char *path = tmp_file("list.ply", bin, (size_t)n);
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_E_FORMAT);
    /* the same file with a count of 3 loads, from memory and from the file */
    bin[sizeof bin_hdr - 1 + 36] = 0;
    bin[sizeof bin_hdr - 1 + 37] = 0;
    bin[sizeof bin_hdr - 1 + 38] = 0;
    bin[sizeof bin_hdr - 1 + 39] = 3;
    bin[n - 1] = 2; /* indices 0 0 2 ... */
    bin[n - 5] = 1; /* ... 0 1 2 */
    CHECK_EQ_U64(mesh_load_memory(bin, n, "ply", &m, err, sizeof err), MESH_OK);
    CHECK_EQ_U64(m.ntris, 1);
    mesh_free(&m);
    tmp_file("list.ply", bin, n);
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_OK);
    mesh_free(&m);
}

/* Found by fuzz_mesh: a binary PLY face with no vertices made assimp 5.2's
 * triangulation assert and abort the process (tm3 compile died of SIGABRT). */
TM3_TEST(fuzz_regress_ply_face_without_vertices)
{
    static const char hdr[] = "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
                              "property float y\nproperty float z\nelement face 1\n"
                              "property list uchar int vertex_indices\nend_header\n";
    uint8_t buf[sizeof hdr + 37];
    memcpy(buf, hdr, sizeof hdr - 1);
    size_t n = sizeof hdr - 1;
    const float v[9] = {0, 0, 0, 1, 0, 0, 0, 1, 0};
    memcpy(buf + n, v, sizeof v); /* little-endian host, as the rest of tm3rt */
    n += sizeof v;
    buf[n++] = 0; /* the face: zero vertex indices */
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(buf, n, "ply", &m, err, sizeof err), MESH_E_FORMAT);
    CHECK_STR_CONTAINS(err, "no vertices");
    const char *path = tmp_file("zeroface.ply", buf, (size_t)n);
    CHECK_EQ_U64(mesh_load(path, &m, err, sizeof err), MESH_E_FORMAT);
}

/* Found by fuzz_mesh: colours outside [0, 1] (OBJ vertex colours of 0..255, NaN)
 * came out of the loader as they were, against mesh.h's promise. */
TM3_TEST(fuzz_regress_mesh_colours_clamped)
{
    static const char obj[] = "v 0 0 0 255 0.5 nan\nv 1 0 0 255 0.5 nan\nv 0 1 0 255 0.5 nan\n"
                              "v 0 0 1 -3 2 0.25\nf 1 2 3\nf 1 2 4\n";
    struct mesh m;
    char err[256];
    CHECK_EQ_U64(mesh_load_memory(obj, sizeof obj - 1, "obj", &m, err, sizeof err), MESH_OK);
    CHECK(m.colors != NULL);
    CHECK_EQ_U64(m.ntris, 2);
    for (uint32_t t = 0; t < m.ntris; t++)
        for (int k = 0; k < 3; k++)
            if (!(m.colors[t][k] >= 0.0f && m.colors[t][k] <= 1.0f))
                TM3_FAIL("triangle %u colour %d is %g", t, k, (double)m.colors[t][k]);
    CHECK(m.colors[0][0] == 1.0f && m.colors[0][1] == 0.5f && m.colors[0][2] == 0.0f);
    CHECK(fabsf(m.colors[1][0] - 2.0f / 3.0f) < 1e-6f && fabsf(m.colors[1][2] - 0.25f / 3.0f) < 1e-6f);
    mesh_free(&m);
}

/* A raw sink of one record (a 2 -> 1 ISECT_RES as the board writes it, then edited by
 * edit); whether trace_raw_load takes it, and whether its pcap reads back. */
static int sink_loads(void (*edit)(struct tm3_trace_rec *), const char *name)
{
    uint8_t buf[128 + TM3_TRACE_REC_BYTES + 8] = {0};
    struct tm3_trace_file_hdr h = {.format = TM3_TRACE_FORMAT, .hdr_bytes = 128, .clock_hz = TM3_CLOCK_HZ,
                                   .flags = TM3_TRACE_F_COMPLETE, .end_cycle = 30000, .records = 1};
    memcpy(h.magic, TM3_TRACE_MAGIC, 8);
    struct tm3_trace_rec r = {.cycle = 28127, .arrive = 28141, .offered = 28127, .link = 9, .kind = 0x11,
                              .src = 2, .dst = 1, .caplen = 8, .bits = 704, .aux = 11};
    edit(&r);
    tm3_trace_file_hdr_encode(buf, &h);
    tm3_trace_rec_encode(buf + 128, &r);
    const char *path = tmp_file(name, buf, sizeof buf);
    int fd = open(path, O_RDONLY);
    CHECK(fd >= 0);
    struct trace_raw t;
    char err[256];
    int rc = trace_raw_load(&t, fd, err, sizeof err);
    close(fd);
    if (rc) {
        CHECK_STR_CONTAINS(err, "record 0 at byte 128 is malformed");
        return 0;
    }
    trace_raw_free(&t);
    return 1;
}

static void rec_as_written(struct tm3_trace_rec *r) { (void)r; }
static void rec_beats_huge(struct tm3_trace_rec *r) { r->aux = 0xf0000000u, r->arrive = 1ull << 40; }
static void rec_beats_past_arrival(struct tm3_trace_rec *r) { r->aux = 16; }
static void rec_bits_past_payload(struct tm3_trace_rec *r) { r->bits = 8 * TM3_TRACE_DATA_MAX + 1; }
static void rec_host_late(struct tm3_trace_rec *r)
{
    r->link = TM3_TRACE_LINK_H2B, r->src = TM3_TRACE_NODE_HOST, r->dst = TM3_TRACE_NODE_BOARD, r->arrive = r->cycle - 1;
}
static void rec_host_reversed(struct tm3_trace_rec *r)
{
    r->link = TM3_TRACE_LINK_H2B, r->src = TM3_TRACE_NODE_BOARD, r->dst = TM3_TRACE_NODE_HOST, r->arrive = r->cycle;
}
static void rec_host_ok(struct tm3_trace_rec *r)
{
    r->link = TM3_TRACE_LINK_H2B, r->src = TM3_TRACE_NODE_HOST, r->dst = TM3_TRACE_NODE_BOARD, r->arrive = r->cycle;
}

/* Found by fuzz_trace: a damaged raw sink whose chip record claimed 4 billion beats on
 * the wires was loaded, and the VCD writer then asked for 64 GB (an event per beat);
 * host records with arrive before cycle, or host and board swapped, were loaded too,
 * and the pcap written from them was refused by `tm3 trace summary`.  Every reader now
 * holds a record to one rule (trace_rec_valid, docs/tracing.md "Formats"): a chip
 * message has at most 1024 payload bits and 1..max(bits, 1) beats, all before it
 * arrives; a host record has arrive = offered = cycle and the right nodes. */
TM3_TEST(fuzz_regress_trace_record_rules)
{
    CHECK_EQ_I64(sink_loads(rec_as_written, "ok.tm3trace"), 1);
    CHECK_EQ_I64(sink_loads(rec_host_ok, "host.tm3trace"), 1);
    CHECK_EQ_I64(sink_loads(rec_beats_huge, "beats.tm3trace"), 0);
    CHECK_EQ_I64(sink_loads(rec_beats_past_arrival, "arrival.tm3trace"), 0);
    CHECK_EQ_I64(sink_loads(rec_bits_past_payload, "bits.tm3trace"), 0);
    CHECK_EQ_I64(sink_loads(rec_host_late, "late.tm3trace"), 0);
    CHECK_EQ_I64(sink_loads(rec_host_reversed, "reversed.tm3trace"), 0);
}
