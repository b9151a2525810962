/*
 * test_codec.c - the payload codec of protocol/tm3_proto.h: every field table covers
 * its struct byte for byte (offsets in order, no gap, no overlap, the struct's size),
 * decode then encode gives back any bytes unchanged, fields land little-endian, and
 * docs/protocol.md states the same offsets and widths (the header table, "Payload
 * layouts" and §9's TRACE request table).  A table, struct or doc edit that disagrees
 * fails here.
 */
#include "tm3test.h"

#include <errno.h>
#include <limits.h>
#include <stdlib.h>

#include "tm3_proto.h"

struct codec_field {
    const char *name;
    size_t off, width;
};

#define FIELD_DESC(kind, f, off) {#f, off, sizeof(((CODEC_T *)0)->f)},

struct codec_payload {
    const char *name; /* the struct's name without tm3_ */
    size_t size;
    const struct codec_field *f;
    size_t n;
    void (*enc)(uint8_t *, const void *);
    void (*dec)(const uint8_t *, void *);
};

/* Each payload's field list, from the same X-macro table the codec is made of. */
#define PAYLOAD_FIELDS(name, FIELDS)                                                             \
    static const struct codec_field name##_fields[] = {FIELDS(FIELD_DESC)};                      \
    static void name##_enc(uint8_t *p, const void *s) { tm3_##name##_encode(p, s); }           \
    static void name##_dec(const uint8_t *p, void *s) { tm3_##name##_decode(p, s); }
#define CODEC_T struct tm3_msg_hdr
PAYLOAD_FIELDS(msg_hdr, TM3_MSG_HDR_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_version
PAYLOAD_FIELDS(version, TM3_VERSION_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_reg_read
PAYLOAD_FIELDS(reg_read, TM3_REG_READ_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_reg_value
PAYLOAD_FIELDS(reg_value, TM3_REG_VALUE_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_reg_write
PAYLOAD_FIELDS(reg_write, TM3_REG_WRITE_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_window_map
PAYLOAD_FIELDS(window_map, TM3_WINDOW_MAP_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_window_unmap
PAYLOAD_FIELDS(window_unmap, TM3_WINDOW_UNMAP_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_irq_event
PAYLOAD_FIELDS(irq_event, TM3_IRQ_EVENT_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_chip_info_req
PAYLOAD_FIELDS(chip_info_req, TM3_CHIP_INFO_REQ_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_chip_info
PAYLOAD_FIELDS(chip_info, TM3_CHIP_INFO_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_chip_error
PAYLOAD_FIELDS(chip_error, TM3_CHIP_ERROR_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_trace_req
PAYLOAD_FIELDS(trace_req, TM3_TRACE_REQ_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_trace_status
PAYLOAD_FIELDS(trace_status, TM3_TRACE_STATUS_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_trace_file_hdr
PAYLOAD_FIELDS(trace_file_hdr, TM3_TRACE_FILE_HDR_FIELDS)
#undef CODEC_T
#define CODEC_T struct tm3_trace_rec
PAYLOAD_FIELDS(trace_rec, TM3_TRACE_REC_FIELDS)
#undef CODEC_T

#define PAYLOAD(name)                                                                             \
    {#name, sizeof(struct tm3_##name), name##_fields, sizeof name##_fields / sizeof name##_fields[0], name##_enc, \
     name##_dec}
static const struct codec_payload payloads[] = {
    PAYLOAD(msg_hdr),       PAYLOAD(version),   PAYLOAD(reg_read),     PAYLOAD(reg_value),
    PAYLOAD(reg_write),     PAYLOAD(window_map), PAYLOAD(window_unmap), PAYLOAD(irq_event),
    PAYLOAD(chip_info_req), PAYLOAD(chip_info), PAYLOAD(chip_error),   PAYLOAD(trace_req),
    PAYLOAD(trace_status),  PAYLOAD(trace_file_hdr), PAYLOAD(trace_rec),
};
#define NPAYLOADS (sizeof payloads / sizeof payloads[0])

/* Every table tiles its struct: offsets in order, each field right after the last. */
TM3_TEST(codec_tables_cover_structs)
{
    for (size_t i = 0; i < NPAYLOADS; i++) {
        const struct codec_payload *p = &payloads[i];
        size_t at = 0;
        for (size_t k = 0; k < p->n; k++) {
            if (p->f[k].off != at)
                TM3_FAIL("tm3_%s.%s at %zu: the fields before end at %zu (a gap or an overlap)", p->name,
                         p->f[k].name, p->f[k].off, at);
            at += p->f[k].width;
        }
        if (at != p->size) TM3_FAIL("tm3_%s: the table covers %zu bytes, the struct is %zu", p->name, at, p->size);
    }
}

/* Decode then encode gives back any bytes; one field set to a known value lands
 * little-endian at its offset and nowhere else. */
TM3_TEST(codec_round_trip_little_endian)
{
    uint64_t seed = 12;
    for (size_t i = 0; i < NPAYLOADS; i++) {
        const struct codec_payload *p = &payloads[i];
        uint8_t in[256], out[256];
        _Alignas(8) uint8_t s[256];
        CHECK(p->size <= sizeof in);
        for (int rep = 0; rep < 100; rep++) {
            for (size_t b = 0; b < p->size; b++) in[b] = (uint8_t)tm3test_rng(&seed);
            memset(out, 0xa5, sizeof out);
            p->dec(in, s);
            p->enc(out, s);
            if (memcmp(in, out, p->size)) TM3_FAIL("tm3_%s: decode then encode changed the bytes", p->name);
            if (out[p->size] != 0xa5) TM3_FAIL("tm3_%s: encode wrote past %zu bytes", p->name, p->size);
        }
        /* a scalar field of a zeroed struct set to 0x0807..01 (its width) */
        for (size_t k = 0; k < p->n; k++) {
            const struct codec_field *f = &p->f[k];
            if (f->width > 8) continue;
            memset(s, 0, sizeof s);
            for (size_t b = 0; b < f->width; b++) s[f->off + b] = 0; /* zero */
            uint64_t v = 0x0807060504030201ull & (f->width == 8 ? ~0ull : ((1ull << (8 * f->width)) - 1));
            memcpy(s + f->off, &v, f->width); /* native order on purpose: this host's struct */
            memset(out, 0, sizeof out);
            p->enc(out, s);
            for (size_t b = 0; b < p->size; b++) {
                uint8_t want = (b >= f->off && b < f->off + f->width) ? (uint8_t)(b - f->off + 1) : 0;
                if (out[b] != want)
                    TM3_FAIL("tm3_%s.%s: byte %zu is 0x%02x, not 0x%02x (little-endian at %zu)", p->name, f->name, b,
                             out[b], want, f->off);
            }
        }
    }
}

/* The line of doc that starts with `start`, copied into line (NUL-terminated). */
static int doc_line(const char *doc, const char *start, char *line, size_t len)
{
    for (const char *p = doc; p && *p; p = strchr(p, '\n') ? strchr(p, '\n') + 1 : NULL) {
        if (strncmp(p, start, strlen(start))) continue;
        const char *e = strchr(p, '\n');
        size_t n = e ? (size_t)(e - p) : strlen(p);
        if (n >= len) n = len - 1;
        memcpy(line, p, n);
        line[n] = 0;
        return 0;
    }
    return -1;
}

/* "Payload layouts" gives each message payload as "OFF: field (WIDTH", in order; the
 * header table and §9's TRACE request table give theirs as rows. */
TM3_TEST(codec_doc_layouts_match)
{
    char *doc = tm3test_read_text(tm3test_repo_path("docs/protocol.md"));
    char line[2048], want[160];
    int checked = 0;
    for (size_t i = 0; i < NPAYLOADS; i++) {
        const struct codec_payload *p = &payloads[i];
        if (!strcmp(p->name, "trace_file_hdr") || !strcmp(p->name, "trace_rec")) continue; /* docs/tracing.md */
        for (size_t k = 0; k < p->n; k++) {
            const struct codec_field *f = &p->f[k];
            const char *found = NULL;
            if (!strcmp(p->name, "msg_hdr")) {
                snprintf(want, sizeof want, "| %zu ", f->off);
                if (doc_line(doc, want, line, sizeof line) == 0) {
                    char name[64], w[16];
                    snprintf(name, sizeof name, "| %s ", f->name);
                    snprintf(w, sizeof w, "| %zu |", f->width);
                    if (strstr(line, name) && strstr(line, w)) found = line;
                }
                snprintf(want, sizeof want, "header row \"| %zu | %s | %zu |\"", f->off, f->name, f->width);
            } else if (!strcmp(p->name, "trace_req")) {
                snprintf(want, sizeof want, "| %zu | %s", f->off, f->name);
                if (doc_line(doc, want, line, sizeof line) == 0) found = line;
                snprintf(want, sizeof want, "§9 row \"| %zu | %s ...\"", f->off, f->name);
            } else {
                snprintf(want, sizeof want, "| `tm3_%s`", p->name);
                if (doc_line(doc, want, line, sizeof line) != 0) {
                    free(doc);
                    TM3_FAIL("docs/protocol.md \"Payload layouts\" has no row for tm3_%s", p->name);
                }
                snprintf(want, sizeof want, "%zu: %s (%zu", f->off, f->name, f->width);
                found = strstr(line, want);
            }
            if (!found) {
                free(doc);
                TM3_FAIL("docs/protocol.md does not give tm3_%s.%s as %s", p->name, f->name, want);
            }
            checked++;
        }
    }
    free(doc);
    CHECK(checked > 50);
}
