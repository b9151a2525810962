/*
 * tm3_proto.h - the whole wire contract between a tm3 host and a TM3a board,
 * protocol version 1.  Board (emulator/) and host driver (hostdrv/) both include
 * this header and nothing else of each other.  docs/protocol.md is its prose.
 *
 * Transport: a UNIX stream socket.  Every message is a 16-byte header followed by
 * a payload; all fields little-endian, fixed width, explicitly padded.  Host
 * memory windows for DMA travel as file descriptors in SCM_RIGHTS ancillary data
 * attached to a WINDOW_MAP request.  Shaped after vfio-user; register blocks after
 * QEMU's edu device and the virtio PCI uapi header.
 */
#ifndef TM3_PROTO_H
#define TM3_PROTO_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

/* ---- version ------------------------------------------------------------ */
#define TM3_PROTO_MAJOR 1u
#define TM3_PROTO_MINOR 0u
#define TM3_PROTO_VERSION ((TM3_PROTO_MAJOR << 16) | TM3_PROTO_MINOR)

/* ---- board constants (what a v1 board reports; hosts read them, not assume) */
#define TM3_NUM_CHIPS 4u
#define TM3_SRAM_BYTES (2u * 1024u * 1024u) /* 2 MiB per chip */
#define TM3_NUM_WINDOWS 8u                  /* host DMA windows */
#define TM3_WINDOW_MAX_BYTES (1ull << 32)   /* largest window a board maps */
#define TM3_CLOCK_HZ 50000000u              /* paper §4.1: SRAM-limited 50 MHz */
#define TM3_BOARD_ID 0x544d3361u            /* ASCII "TM3a" as a big-endian number */
#define TM3_NUM_PARAMS 8u                   /* role parameters per chip */

/* ---- framing -------------------------------------------------------------- */
#define TM3_MSG_HDR_BYTES 16u
#define TM3_MSG_MAX_BYTES 4096u /* largest frame either side may send */

/* Message header.  size counts the header too. */
struct tm3_msg_hdr {
    uint32_t size;    /* total frame bytes, 16 .. TM3_MSG_MAX_BYTES */
    uint16_t id;      /* chosen by the requester, echoed in the reply; 0 in events */
    uint16_t command; /* TM3_CMD_* */
    uint16_t flags;   /* TM3_MSGF_* */
    uint16_t reserved; /* must be 0 */
    uint32_t status;  /* replies: TM3_OK or TM3_E_*; requests: must be 0 */
};
_Static_assert(sizeof(struct tm3_msg_hdr) == TM3_MSG_HDR_BYTES, "header is 16 bytes");
_Static_assert(offsetof(struct tm3_msg_hdr, status) == 12, "status at 12");

/* flags: the message type in bits 0..1 */
#define TM3_MSGF_TYPE_MASK 0x3u
#define TM3_MSGF_REQUEST 0x0u /* host -> board */
#define TM3_MSGF_REPLY 0x1u   /* board -> host, answers one request */
#define TM3_MSGF_EVENT 0x2u   /* board -> host, unsolicited (interrupt) */

/* commands */
enum tm3_command {
    TM3_CMD_VERSION = 1,      /* negotiate; must be the first request */
    TM3_CMD_REG_READ = 2,     /* read one register */
    TM3_CMD_REG_WRITE = 3,    /* write one register */
    TM3_CMD_WINDOW_MAP = 4,   /* map a host memory window (fd in SCM_RIGHTS) */
    TM3_CMD_WINDOW_UNMAP = 5, /* forget a window */
    TM3_CMD_IRQ = 6,          /* event only: interrupt raised */
    TM3_CMD_CHIP_INFO = 7,    /* one chip's role, state, pid, sram size (read-only) */
    TM3_CMD_TRACE = 8,        /* traffic tracing: start (sink fd in SCM_RIGHTS), stop, status;
                                 optional, boards that have it set TM3_FEAT_TRACE */
    TM3_CMD_CHIP_ERROR = 9,   /* one chip's last error as text (read-only); optional,
                                 boards that have it set TM3_FEAT_CHIP_ERROR */
};

/* Status codes: every malformed or refused request gets exactly one of these. */
enum tm3_status {
    TM3_OK = 0,
    TM3_E_FRAME = 1,          /* size field < 16 or > TM3_MSG_MAX_BYTES; connection closed */
    TM3_E_TRUNCATED = 2,      /* stream ended inside a frame; connection closed */
    TM3_E_NO_CMD = 3,         /* unknown command, or an event sent as a request */
    TM3_E_LEN = 4,            /* payload length wrong for the command */
    TM3_E_VERSION = 5,        /* major version mismatch; session stays un-negotiated */
    TM3_E_NOT_NEGOTIATED = 6, /* request before a successful VERSION */
    TM3_E_REG_OFFSET = 7,     /* no register at that offset */
    TM3_E_REG_WIDTH = 8,      /* register exists with another width */
    TM3_E_REG_ACCESS = 9,     /* write to a read-only register */
    TM3_E_INVAL = 10,         /* a field holds a value the command does not accept */
    TM3_E_WINDOW = 11,        /* window index out of range, unmapped, or bad fd */
    TM3_E_DMA_BUSY = 12,      /* DMA start or descriptor write while a transfer runs */
    TM3_E_DMA_RANGE = 13,     /* transfer outside SRAM or the window, zero or wrapping */
    TM3_E_CHIP = 14,          /* chip index out of range */
    TM3_E_CHIP_BUSY = 15,     /* chip is running: no program, no DMA, no reset */
    TM3_E_CHIP_DEAD = 16,     /* chip process has died; reset it to respawn */
    TM3_E_ROLE = 17,          /* unknown role, or the role refused its parameters */
    TM3_E_RUN_BUSY = 18,      /* run start while a run is in progress */
    TM3_E_NO_CHIPS = 19,      /* run start with no chip in state ready */
    TM3_E_FLAGS = 20,         /* reserved header bits, flags or status nonzero */
    TM3_E_BOARD_BUSY = 21,    /* another host holds the board; connection closed */
    TM3_E_INTERNAL = 22,      /* the board failed (host-side resource), not the request */
    TM3_E_TRACE = 23,         /* TRACE: sink fd missing or unusable, a trace already on, or the
                                 board could not write the sink */
    TM3_E_TIMEOUT = 24,       /* the board closed an idle session, or a frame not completed in
                                 time; sent as id 0 command 0 (partial frame: its id, command) */
    TM3_E_COUNT
};

/* A name for every status, for error messages on both sides. */
static inline const char *tm3_status_name(uint32_t s)
{
    static const char *const names[TM3_E_COUNT] = {
        "ok", "bad frame size", "truncated frame", "unknown command",
        "wrong payload length", "version mismatch", "version not negotiated",
        "no register at offset", "wrong register width", "register is read-only",
        "invalid value", "bad window", "DMA busy", "DMA range", "bad chip index",
        "chip busy", "chip dead", "bad role", "run in progress", "no programmed chip",
        "reserved bits set", "board busy (another host connected)", "board internal error",
        "trace sink refused", "connection timed out (idle or incomplete frame)",
    };
    return s < TM3_E_COUNT ? names[s] : "unknown status";
}

/* ---- payloads -------------------------------------------------------------- */

/* VERSION request and reply (same layout). */
struct tm3_version {
    uint16_t major;
    uint16_t minor;
    uint32_t max_msg_bytes; /* largest frame the sender accepts */
    uint32_t features;      /* bit set of TM3_FEAT_*: the board's optional features; hosts send 0 */
    uint32_t reserved;      /* must be 0 */
};
_Static_assert(sizeof(struct tm3_version) == 16, "version payload");
#define TM3_FEAT_TRACE (1u << 0) /* the board serves TM3_CMD_TRACE (docs/protocol.md §9) */
#define TM3_FEAT_CHIP_ERROR (1u << 1) /* the board serves TM3_CMD_CHIP_ERROR (docs/protocol.md §2) */
#define TM3_FEAT_LINK_LATENCY (1u << 2) /* the board has register TM3_REG_LINK_LATENCY (docs/protocol.md §3) */
#define TM3_FEAT_RUN_STATS (1u << 3) /* the board has the per-chip run counters TM3_CHIP_SYNC_STEPS ..
                                        TM3_CHIP_RUN_CPU_NS (docs/protocol.md §3) */
#define TM3_FEAT_QUANTUM (1u << 4) /* the board has registers TM3_REG_SYNC_QUANTUM and the per-chip
                                      TM3_CHIP_RUN_LATE (docs/protocol.md §3) */
#define TM3_FEAT_UNTIMED (1u << 5) /* the board has register TM3_REG_UNTIMED (docs/protocol.md §3) */
#define TM3_FEAT_RUN_PROGRESS (1u << 6) /* the board has the per-chip TM3_CHIP_RUN_PROGRESS (docs/protocol.md §3) */

/* REG_READ request; the reply payload is a struct tm3_reg_value. */
struct tm3_reg_read {
    uint32_t offset; /* byte offset into the register map */
    uint32_t width;  /* 4 or 8 bytes; must equal the register's width */
};
_Static_assert(sizeof(struct tm3_reg_read) == 8, "reg read payload");

struct tm3_reg_value {
    uint64_t value; /* zero-extended for 4-byte registers */
};
_Static_assert(sizeof(struct tm3_reg_value) == 8, "reg value payload");

/* REG_WRITE request; empty reply payload. */
struct tm3_reg_write {
    uint32_t offset;
    uint32_t width;
    uint64_t value; /* for 4-byte registers the high 32 bits must be 0 */
};
_Static_assert(sizeof(struct tm3_reg_write) == 16, "reg write payload");

/* WINDOW_MAP request: exactly one fd in SCM_RIGHTS.  Empty reply payload.
 * The board maps [0, size) of the fd shared; fstat size must be >= size. */
struct tm3_window_map {
    uint32_t index; /* 0 .. TM3_NUM_WINDOWS-1; remapping a mapped index replaces it */
    uint32_t prot;  /* TM3_WIN_READ | TM3_WIN_WRITE: what the board may do */
    uint64_t size;  /* 1 .. TM3_WINDOW_MAX_BYTES */
};
_Static_assert(sizeof(struct tm3_window_map) == 16, "window map payload");
#define TM3_WIN_READ 0x1u  /* board may read the window (host -> SRAM DMA) */
#define TM3_WIN_WRITE 0x2u /* board may write the window (SRAM -> host DMA) */

/* WINDOW_UNMAP request; empty reply payload. */
struct tm3_window_unmap {
    uint32_t index;
    uint32_t reserved; /* must be 0 */
};
_Static_assert(sizeof(struct tm3_window_unmap) == 8, "window unmap payload");

/* IRQ event payload: IRQ_STATUS after the bits that caused the event were set. */
struct tm3_irq_event {
    uint32_t irq_status;
    uint32_t reserved;
    uint64_t cycle; /* board CYCLE when raised */
};
_Static_assert(sizeof(struct tm3_irq_event) == 16, "irq event payload");

/* CHIP_INFO request and reply. */
struct tm3_chip_info_req {
    uint32_t chip;
    uint32_t reserved; /* must be 0 */
};
_Static_assert(sizeof(struct tm3_chip_info_req) == 8, "chip info request");

struct tm3_chip_info {
    uint32_t chip;
    uint32_t role;       /* TM3_ROLE_* */
    uint32_t state;      /* TM3_CHIP_* */
    uint32_t error;      /* last chip error, TM3_E_* or a role's own code */
    uint32_t pid;        /* OS process id of the chip, 0 when dead */
    uint32_t sram_bytes; /* TM3_SRAM_BYTES */
    int32_t exit_status; /* when dead: signal number as negative, exit code as >= 0 */
    uint32_t reserved;
};
_Static_assert(sizeof(struct tm3_chip_info) == 32, "chip info reply");

/* CHIP_ERROR reply (the request is a tm3_chip_info_req): what the chip said when
 * it last refused a PROGRAM or stopped a run with an error, e.g. "jig on chip 2:
 * the camera record is not valid".  text holds `length` (0 .. 127) printable ASCII
 * bytes and NULs after them; length 0: nothing to say (no error since the chip's
 * last PROGRAM, RESET or restart, or a dead chip: CHIP_INFO tells how it ended). */
#define TM3_CHIP_ERROR_TEXT_BYTES 128u
struct tm3_chip_error {
    uint32_t chip;
    uint32_t error;    /* CHIP_ERROR at the time: TM3_E_* or a role's own code */
    uint32_t length;   /* bytes of text before the NULs */
    uint32_t reserved; /* 0 */
    char text[TM3_CHIP_ERROR_TEXT_BYTES];
};
_Static_assert(sizeof(struct tm3_chip_error) == 144, "chip error reply");

/* ---- traffic tracing (TM3_CMD_TRACE, docs/protocol.md §9, docs/tracing.md) ----
 * START (with exactly one writable regular-file fd in SCM_RIGHTS: the sink) makes
 * the board record every message on every inter-chip link and every host-link
 * frame that passes the filter; STOP finishes the sink and closes the board's copy
 * of the fd; STATUS only reports.  Recording never changes emulated time.  The
 * sink holds a tm3_trace_file_hdr and then records (tm3_trace_rec + data), all
 * little-endian, sorted by (cycle, link, seq) - both host-link directions sort as
 * link 16 and share one seq, the frame number, so a reply follows its request. */
enum tm3_trace_op {
    TM3_TRACE_OP_START = 1,
    TM3_TRACE_OP_STOP = 2,   /* no trace on: OK, nothing happens */
    TM3_TRACE_OP_STATUS = 3,
};

#define TM3_TRACE_LINK_ID(src, dst) ((src) * TM3_NUM_CHIPS + (dst)) /* chip links 0..15 */
#define TM3_TRACE_LINK_H2B 16u        /* record link id: host -> board frames */
#define TM3_TRACE_LINK_B2H 17u        /* record link id: board -> host replies and events */
#define TM3_TRACE_NLINKS 18u
#define TM3_TRACE_HOST_BIT (1u << 16) /* link_mask bit selecting the host link (both ways) */
#define TM3_TRACE_CHIP_LINKS 0x7bdeu  /* link_mask bits of the 12 chip links (src != dst) */
#define TM3_TRACE_NODE_HOST 4u        /* src/dst of host-link records */
#define TM3_TRACE_NODE_BOARD 5u
#define TM3_TRACE_MAX_KINDS 8u
#define TM3_TRACE_DATA_MAX 128u       /* data bytes kept per record at most */
#define TM3_TRACE_RING_MAX (1ull << 48) /* largest ring_cycles */

/* TRACE request (64 bytes).  For STOP and STATUS every field but op must be 0. */
struct tm3_trace_req {
    uint32_t op;          /* TM3_TRACE_OP_* */
    uint32_t link_mask;   /* chip link bits TM3_TRACE_CHIP_LINKS | TM3_TRACE_HOST_BIT; 0: all */
    uint32_t chip_mask;   /* bits 0..3: chip links from or to these chips; 0: all */
    uint32_t snap_bytes;  /* data bytes kept per record, 1..128; 0: all (up to 128) */
    uint64_t cycle_from;  /* keep records with cycle >= cycle_from ... */
    uint64_t cycle_to;    /* ... and cycle < cycle_to; 0: no end (else > cycle_from) */
    uint64_t ring_cycles; /* 0: keep everything; N: keep only the last N cycles (<= 2^48) */
    uint32_t nkinds;      /* 0: all kinds; 1..8: chip-link messages of kinds[0..nkinds) only */
    uint32_t reserved;    /* must be 0 */
    uint16_t kinds[TM3_TRACE_MAX_KINDS]; /* entries past nkinds must be 0 */
};
_Static_assert(sizeof(struct tm3_trace_req) == 64, "trace request");

/* TRACE reply (every op, 48 bytes). */
struct tm3_trace_status {
    uint32_t state;       /* 1: a trace is on (after this request), 0: off */
    uint32_t flags;       /* TM3_TRACE_F_* of the trace */
    uint64_t records;     /* records written to the sink or kept in the ring so far */
    uint64_t dropped;     /* records lost: ring overflow, sends during an aborted run */
    uint64_t bytes;       /* sink bytes written so far (STOP: its final length) */
    uint64_t start_cycle; /* CYCLE at START */
    uint64_t end_cycle;   /* CYCLE now (STOP: at the stop) */
};
_Static_assert(sizeof(struct tm3_trace_status) == 48, "trace status");
#define TM3_TRACE_F_COMPLETE (1u << 0) /* sink header: the trace was stopped and is whole */
#define TM3_TRACE_F_RING (1u << 1)     /* ring mode */
#define TM3_TRACE_F_DROPS (1u << 2)    /* some records were lost (see dropped) */

/* The sink's header (128 bytes at offset 0). */
#define TM3_TRACE_MAGIC "TM3TRACE"
#define TM3_TRACE_FORMAT 1u
struct tm3_trace_file_hdr {
    uint8_t magic[8];       /* TM3_TRACE_MAGIC, no NUL */
    uint32_t format;        /* TM3_TRACE_FORMAT */
    uint32_t hdr_bytes;     /* 128: records start here */
    uint32_t clock_hz;      /* board clock: cycle n is at n / clock_hz seconds */
    uint32_t flags;         /* TM3_TRACE_F_*; COMPLETE once stopped */
    uint64_t start_cycle, end_cycle;
    uint64_t records, dropped; /* final at STOP; 0 in a sink still being written */
    uint64_t ring_cycles;
    uint16_t latency[TM3_NUM_CHIPS * TM3_NUM_CHIPS]; /* per chip link id, cycles (0: self) */
    uint16_t width[TM3_NUM_CHIPS * TM3_NUM_CHIPS];   /* per chip link id, bits per cycle */
};
_Static_assert(sizeof(struct tm3_trace_file_hdr) == 128, "trace file header");

/* One record (48 bytes), then caplen data bytes, zero-padded to a multiple of 8. */
#define TM3_TRACE_REC_BYTES 48u
struct tm3_trace_rec {
    uint64_t cycle;   /* chip link: first beat on the wires; host link: board CYCLE */
    uint64_t arrive;  /* chip link: cycle the receiver may act on it; host: = cycle */
    uint64_t offered; /* chip link: cycle the sender offered it (cycle - offered: stall); host: = cycle */
    uint64_t seq;     /* chip link: the link's message number since board start; host: frame
                         number since START, both directions */
    uint16_t link;    /* TM3_TRACE_LINK_ID(src, dst), TM3_TRACE_LINK_H2B or TM3_TRACE_LINK_B2H */
    uint16_t kind;    /* chip link: message kind; host link: command */
    uint8_t src, dst; /* chip 0..3, TM3_TRACE_NODE_HOST, TM3_TRACE_NODE_BOARD */
    uint16_t caplen;  /* data bytes that follow (<= TM3_TRACE_DATA_MAX) */
    uint32_t bits;    /* chip link: payload bits; host link: frame bytes * 8 */
    uint32_t aux;     /* chip link: beats on the wires; host: id | type << 16 | status << 24 */
};
_Static_assert(sizeof(struct tm3_trace_rec) == TM3_TRACE_REC_BYTES, "trace record");

/* ---- chip roles (the "bitstreams") and states ------------------------------ */
enum tm3_role {
    TM3_ROLE_BLANK = 0,     /* unprogrammed */
    TM3_ROLE_LINKTEST = 1,  /* spine test role: SRAM -> link -> neighbour's SRAM */
    TM3_ROLE_ISECT = 2,     /* FPGA 0: ray-triangle intersection unit (paper §4.2) */
    TM3_ROLE_HIERARCHY = 3, /* FPGA 1: bounding hierarchy unit (paper §4.3) */
    TM3_ROLE_JIG = 4,       /* test jig / eye-ray generator (paper §5) */
    TM3_ROLE_SHADER = 5,    /* our extension: shading + framebuffer */
    TM3_ROLE_COUNT
};

static inline const char *tm3_role_name(uint32_t r)
{
    static const char *const names[TM3_ROLE_COUNT] = {
        "blank", "linktest", "isect", "hierarchy", "jig", "shader",
    };
    return r < TM3_ROLE_COUNT ? names[r] : "unknown";
}

enum tm3_chip_state {
    TM3_CHIP_BLANK = 0,   /* process up, no role */
    TM3_CHIP_READY = 1,   /* programmed, idle */
    TM3_CHIP_RUNNING = 2, /* taking part in a run */
    TM3_CHIP_ERROR = 3,   /* the role stopped with an error; CHIP_ERROR says which */
    TM3_CHIP_DEAD = 4,    /* the process is gone */
    TM3_CHIP_STATE_COUNT
};

static inline const char *tm3_chip_state_name(uint32_t s)
{
    static const char *const names[TM3_CHIP_STATE_COUNT] = {
        "blank", "ready", "running", "error", "dead",
    };
    return s < TM3_CHIP_STATE_COUNT ? names[s] : "unknown";
}

/* ---- register map ----------------------------------------------------------
 * The registers themselves - offsets TM3_REG_* (board) and TM3_CHIP_* (per chip),
 * widths, access, reset values, feature bits - are the one table of tm3_regs.h,
 * included below.  Access: RO read-only, RW read-write, W1C write 1 to clear, WO
 * reads as 0.  Any offset not in the table is TM3_E_REG_OFFSET.  Here: the fields
 * of the registers and the geometry of the per-chip blocks. */

/* IRQ_STATUS / IRQ_ENABLE bits */
#define TM3_IRQ_DMA_DONE (1u << 0)   /* a transfer finished without error */
#define TM3_IRQ_DMA_ERROR (1u << 1)  /* a transfer stopped with an error */
#define TM3_IRQ_RUN_DONE (1u << 2)   /* a run ended (see RUN_STATUS) */
#define TM3_IRQ_CHIP_FAULT (1u << 3) /* a chip died or stopped with an error */
#define TM3_IRQ_ALL 0xfu

/* Sticky errors (ERR_STATUS): the first error since the last clear is kept; ERR_CODE
 * holds its TM3_E_* (0 when ERR_STATUS is 0), bits 16..23 chip index + 1 for chip
 * errors, 0 otherwise. */
#define TM3_ERR_HOST (1u << 0)   /* a host request was refused (any TM3_E_* reply) */
#define TM3_ERR_DMA (1u << 1)    /* a DMA transfer failed */
#define TM3_ERR_CHIP (1u << 2)   /* a chip faulted */
#define TM3_ERR_ALL 0x7u

/* Runs (RUN_CTRL, RUN_STATUS): every chip in state ready takes part; the board clock
 * advances with them. */
#define TM3_RUN_START (1u << 0)
#define TM3_RUN_ABORT (1u << 1)
#define TM3_RUN_STATUS_RUNNING (1u << 0)
#define TM3_RUN_STATUS_DONE (1u << 1)    /* last run ended normally */
#define TM3_RUN_STATUS_ABORTED (1u << 2) /* last run was aborted or a chip faulted */

/* LINK_LATENCY (optional, TM3_FEAT_LINK_LATENCY): every link's latency in cycles; reset:
 * the board's start-up latency (tm3emu: 4, or --link-latency).  A write sets all links;
 * 1 .. TM3_LINK_LATENCY_MAX, else E_INVAL; during a run (RUN_STATUS.RUNNING) E_RUN_BUSY. */
#define TM3_LINK_LATENCY_MIN 1u
#define TM3_LINK_LATENCY_MAX 1024u

/* SYNC_QUANTUM (optional, TM3_FEAT_QUANTUM): 0 = exact channel clocks; 1 ..
 * TM3_SYNC_QUANTUM_MAX = the chips run windows of that many cycles and meet after each
 * (cycles approximate; = the link latency: exact).  Else E_INVAL; during a run
 * E_RUN_BUSY.  UNTIMED (optional, TM3_FEAT_UNTIMED): 0 = timed runs; 1 = untimed: the
 * chips do the same work (the same messages, results and counters) but model no time,
 * so CYCLE, RUN_CYCLES and the roles' timings mean nothing.  Other values E_INVAL;
 * during a run E_RUN_BUSY. */
#define TM3_SYNC_QUANTUM_MAX 1048576u

/* DMA engine: one descriptor, one transfer at a time.  DMA_CTRL holds the DIR and IRQ
 * bits; writing START begins a transfer; START reads as BUSY. */
#define TM3_DMA_CTRL_START (1u << 0)
#define TM3_DMA_CTRL_TO_HOST (1u << 1) /* 0: window -> SRAM, 1: SRAM -> window */
#define TM3_DMA_CTRL_IRQ (1u << 2)     /* raise DMA_DONE / DMA_ERROR at the end */
#define TM3_DMA_CTRL_MASK 0x7u
#define TM3_DMA_STATUS_BUSY (1u << 0)
#define TM3_DMA_STATUS_DONE (1u << 1)  /* last transfer completed */
#define TM3_DMA_STATUS_ERROR (1u << 2) /* last transfer failed; code in bits 16..23 */
#define TM3_DMA_STATUS_CODE_SHIFT 16
#define TM3_DMA_BYTES_PER_CYCLE 4u   /* 32-bit PCI data path: 4 bytes per board cycle */

/* Per-chip blocks: chip i at TM3_REG_CHIP_BASE + i * TM3_REG_CHIP_STRIDE. */
#define TM3_REG_CHIP_BASE 0x200
#define TM3_REG_CHIP_STRIDE 0x40
#define TM3_CHIP_CTRL_PROGRAM (1u << 0)
#define TM3_CHIP_CTRL_RESET (1u << 1)  /* back to blank; respawns a dead chip */
#define TM3_REG_CHIP_END (TM3_REG_CHIP_BASE + TM3_NUM_CHIPS * TM3_REG_CHIP_STRIDE)

/* Per-chip run counters (optional: boards that have them set TM3_FEAT_RUN_STATS).
 * The first block is full, so each chip has a second one, one whole chip area
 * above its first: chip i's at TM3_REG_CHIP_RUN_BASE + i * TM3_REG_CHIP_STRIDE, and
 * their offsets (TM3_CHIP_SYNC_STEPS ..) are relative to the chip's first block, so
 * that tm3_chip_reg(i, TM3_CHIP_SYNC_STEPS) names chip i's register.  All RO, 64-bit:
 * what the chip counted in its part of the last run.  They read 0 from the start
 * of a run until that chip's part of it has ended (then they are final), and 0 for
 * a chip that took no part in the last run or died in it.  Timing values are the emulator's
 * wall and CPU time, not emulated cycles: they differ from run to run.  RUN_LATE
 * (optional apart from the six: TM3_FEAT_QUANTUM) counts messages handled after their
 * arrival cycle (SYNC_QUANTUM != 0); RUN_PROGRESS (TM3_FEAT_RUN_PROGRESS) the work the
 * chip's role has finished in the run in progress or the last one, read live. */
#define TM3_REG_CHIP_RUN_BASE TM3_REG_CHIP_END /* 0x300 */
#define TM3_CHIP_RUN_BLOCK (TM3_REG_CHIP_RUN_BASE - TM3_REG_CHIP_BASE) /* 0x100 */
#define TM3_CHIP_RUN_REGS 6u       /* SYNC_STEPS .. RUN_CPU_NS, 8 bytes apart */
#define TM3_REG_CHIP_RUN_END (TM3_REG_CHIP_RUN_BASE + TM3_NUM_CHIPS * TM3_REG_CHIP_STRIDE) /* 0x400 */

#include "tm3_regs.h"

_Static_assert(TM3_CHIP_ERROR == 3, "no register constant may shadow a chip state");
_Static_assert(TM3_CHIP_RUN_BLOCK == TM3_CHIP_SYNC_STEPS, "the run counters start the second block");
_Static_assert(TM3_CHIP_RUN_PROGRESS + 8 - TM3_CHIP_RUN_BLOCK <= TM3_REG_CHIP_STRIDE, "the run counters fit a block");
_Static_assert(TM3_CHIP_PARAM7 == TM3_CHIP_PARAM0 + 4 * (TM3_NUM_PARAMS - 1), "a PARAM row per role parameter");
_Static_assert(TM3_CHIP_RUN_CPU_NS == TM3_CHIP_SYNC_STEPS + 8 * (TM3_CHIP_RUN_REGS - 1), "six run counters");

static inline uint32_t tm3_chip_reg(uint32_t chip, uint32_t reg)
{
    return TM3_REG_CHIP_BASE + chip * TM3_REG_CHIP_STRIDE + reg;
}

/* ---- linktest role parameters (TM3_ROLE_LINKTEST) ---------------------------
 * Each linktest chip reads PARAM_WORDS 64-bit words from its SRAM at SRC, sends
 * them in messages of PARAM_BURST words to chip DEST, and writes every word it
 * receives, XORed with (sender index + 1) * 0x0101010101010101, to its SRAM at
 * DST in arrival order.  The run ends when all words have landed. */
#define TM3_LINKTEST_DEST 0  /* destination chip index (not itself) */
#define TM3_LINKTEST_SRC 1   /* SRAM byte address of words to send (8-aligned) */
#define TM3_LINKTEST_DST 2   /* SRAM byte address for received words (8-aligned) */
#define TM3_LINKTEST_WORDS 3 /* number of 64-bit words to send, 0 .. 65536 */
#define TM3_LINKTEST_BURST 4 /* words per message, 1 .. 16 */
#define TM3_LINKTEST_EXPECT 5 /* words this chip will receive in all */

/* ---- little-endian helpers (both sides) ------------------------------------ */
static inline void tm3_put_le32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static inline uint32_t tm3_get_le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}
static inline void tm3_put_le16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8);
}
static inline uint16_t tm3_get_le16(const uint8_t *p)
{
    return (uint16_t)(p[0] | p[1] << 8);
}
static inline void tm3_put_le64(uint8_t *p, uint64_t v)
{
    tm3_put_le32(p, (uint32_t)v); tm3_put_le32(p + 4, (uint32_t)(v >> 32));
}
static inline uint64_t tm3_get_le64(const uint8_t *p)
{
    return (uint64_t)tm3_get_le32(p) | (uint64_t)tm3_get_le32(p + 4) << 32;
}

/* ---- the payload codec (both sides) ----------------------------------------
 * Every structure that crosses the wire or lands in a trace sink has one field table
 * below: each field's name and byte offset in the little-endian wire form.  From the
 * table TM3_CODEC makes tm3_NAME_encode(p, &s) and tm3_NAME_decode(p, &s), which
 * move each field by itself (never a copy of the C struct, whose layout and byte
 * order are the host compiler's), and asserts at compile time that each offset is
 * the struct's own, so the table, the struct and docs/protocol.md "Payload layouts"
 * cannot drift apart.  The board (emulator/board) and the driver (hostdrv/driver)
 * both code through these; the conformance suite reads and writes the message
 * payloads at the spec's offsets by itself, so that it checks the bytes, not the table.
 * A table entry is X(kind, field, offset): kind U8, U16, U32, I32, U64, or
 * B (bytes: a char or uint8_t array, copied whole) or A16 (a uint16_t array). */
#define TM3_CODEC_FIELD_ENC(kind, f, off) TM3_ENC_##kind(p + (off), s->f);
#define TM3_CODEC_FIELD_DEC(kind, f, off) TM3_DEC_##kind(p + (off), s->f);
#define TM3_CODEC_FIELD_OFF(kind, f, off) _Static_assert(offsetof(tm3_codec_t_, f) == (off), #f " offset");
#define TM3_ENC_U8(q, v) (*(q) = (uint8_t)(v))
#define TM3_DEC_U8(q, v) ((v) = *(q))
#define TM3_ENC_U16(q, v) tm3_put_le16((q), (v))
#define TM3_DEC_U16(q, v) ((v) = tm3_get_le16(q))
#define TM3_ENC_U32(q, v) tm3_put_le32((q), (v))
#define TM3_DEC_U32(q, v) ((v) = tm3_get_le32(q))
#define TM3_ENC_I32(q, v) tm3_put_le32((q), (uint32_t)(v))
#define TM3_DEC_I32(q, v) ((v) = (int32_t)tm3_get_le32(q))
#define TM3_ENC_U64(q, v) tm3_put_le64((q), (v))
#define TM3_DEC_U64(q, v) ((v) = tm3_get_le64(q))
#define TM3_ENC_B(q, v) memcpy((q), (v), sizeof(v))
#define TM3_DEC_B(q, v) memcpy((v), (q), sizeof(v))
#define TM3_ENC_A16(q, v) for (size_t k_ = 0; k_ < sizeof(v) / 2; k_++) tm3_put_le16((q) + 2 * k_, (v)[k_])
#define TM3_DEC_A16(q, v) for (size_t k_ = 0; k_ < sizeof(v) / 2; k_++) (v)[k_] = tm3_get_le16((q) + 2 * k_)
/* tm3_NAME_encode(p, s): s into its wire bytes at p; tm3_NAME_decode(p, s): back. */
#define TM3_CODEC(name, FIELDS)                                                                \
    static inline void tm3_##name##_encode(uint8_t *p, const struct tm3_##name *s)             \
    {                                                                                          \
        typedef struct tm3_##name tm3_codec_t_; /* each offset checked against the struct */   \
        FIELDS(TM3_CODEC_FIELD_OFF)                                                            \
        FIELDS(TM3_CODEC_FIELD_ENC)                                                            \
    }                                                                                          \
    static inline void tm3_##name##_decode(const uint8_t *p, struct tm3_##name *s)             \
    {                                                                                          \
        FIELDS(TM3_CODEC_FIELD_DEC)                                                            \
    }

#define TM3_MSG_HDR_FIELDS(X) \
    X(U32, size, 0) X(U16, id, 4) X(U16, command, 6) X(U16, flags, 8) X(U16, reserved, 10) X(U32, status, 12)
#define TM3_VERSION_FIELDS(X) \
    X(U16, major, 0) X(U16, minor, 2) X(U32, max_msg_bytes, 4) X(U32, features, 8) X(U32, reserved, 12)
#define TM3_REG_READ_FIELDS(X) X(U32, offset, 0) X(U32, width, 4)
#define TM3_REG_VALUE_FIELDS(X) X(U64, value, 0)
#define TM3_REG_WRITE_FIELDS(X) X(U32, offset, 0) X(U32, width, 4) X(U64, value, 8)
#define TM3_WINDOW_MAP_FIELDS(X) X(U32, index, 0) X(U32, prot, 4) X(U64, size, 8)
#define TM3_WINDOW_UNMAP_FIELDS(X) X(U32, index, 0) X(U32, reserved, 4)
#define TM3_IRQ_EVENT_FIELDS(X) X(U32, irq_status, 0) X(U32, reserved, 4) X(U64, cycle, 8)
#define TM3_CHIP_INFO_REQ_FIELDS(X) X(U32, chip, 0) X(U32, reserved, 4)
#define TM3_CHIP_INFO_FIELDS(X)                                                                  \
    X(U32, chip, 0) X(U32, role, 4) X(U32, state, 8) X(U32, error, 12) X(U32, pid, 16)        \
    X(U32, sram_bytes, 20) X(I32, exit_status, 24) X(U32, reserved, 28)
#define TM3_CHIP_ERROR_FIELDS(X) \
    X(U32, chip, 0) X(U32, error, 4) X(U32, length, 8) X(U32, reserved, 12) X(B, text, 16)
#define TM3_TRACE_REQ_FIELDS(X)                                                                  \
    X(U32, op, 0) X(U32, link_mask, 4) X(U32, chip_mask, 8) X(U32, snap_bytes, 12)              \
    X(U64, cycle_from, 16) X(U64, cycle_to, 24) X(U64, ring_cycles, 32) X(U32, nkinds, 40)     \
    X(U32, reserved, 44) X(A16, kinds, 48)
#define TM3_TRACE_STATUS_FIELDS(X)                                                               \
    X(U32, state, 0) X(U32, flags, 4) X(U64, records, 8) X(U64, dropped, 16) X(U64, bytes, 24) \
    X(U64, start_cycle, 32) X(U64, end_cycle, 40)
#define TM3_TRACE_FILE_HDR_FIELDS(X)                                                             \
    X(B, magic, 0) X(U32, format, 8) X(U32, hdr_bytes, 12) X(U32, clock_hz, 16) X(U32, flags, 20) \
    X(U64, start_cycle, 24) X(U64, end_cycle, 32) X(U64, records, 40) X(U64, dropped, 48)      \
    X(U64, ring_cycles, 56) X(A16, latency, 64) X(A16, width, 96)
#define TM3_TRACE_REC_FIELDS(X)                                                                  \
    X(U64, cycle, 0) X(U64, arrive, 8) X(U64, offered, 16) X(U64, seq, 24) X(U16, link, 32)    \
    X(U16, kind, 34) X(U8, src, 36) X(U8, dst, 37) X(U16, caplen, 38) X(U32, bits, 40) X(U32, aux, 44)

TM3_CODEC(msg_hdr, TM3_MSG_HDR_FIELDS)
TM3_CODEC(version, TM3_VERSION_FIELDS)
TM3_CODEC(reg_read, TM3_REG_READ_FIELDS)
TM3_CODEC(reg_value, TM3_REG_VALUE_FIELDS)
TM3_CODEC(reg_write, TM3_REG_WRITE_FIELDS)
TM3_CODEC(window_map, TM3_WINDOW_MAP_FIELDS)
TM3_CODEC(window_unmap, TM3_WINDOW_UNMAP_FIELDS)
TM3_CODEC(irq_event, TM3_IRQ_EVENT_FIELDS)
TM3_CODEC(chip_info_req, TM3_CHIP_INFO_REQ_FIELDS)
TM3_CODEC(chip_info, TM3_CHIP_INFO_FIELDS)
TM3_CODEC(chip_error, TM3_CHIP_ERROR_FIELDS)
TM3_CODEC(trace_req, TM3_TRACE_REQ_FIELDS)
TM3_CODEC(trace_status, TM3_TRACE_STATUS_FIELDS)
TM3_CODEC(trace_file_hdr, TM3_TRACE_FILE_HDR_FIELDS)
TM3_CODEC(trace_rec, TM3_TRACE_REC_FIELDS)

/* Encode / decode a header at p (16 bytes): the names the code has always used. */
static inline void tm3_hdr_encode(uint8_t *p, const struct tm3_msg_hdr *h) { tm3_msg_hdr_encode(p, h); }
static inline void tm3_hdr_decode(const uint8_t *p, struct tm3_msg_hdr *h) { tm3_msg_hdr_decode(p, h); }
/* Bytes a record with caplen data bytes takes in a sink. */
static inline uint32_t tm3_trace_rec_size(uint32_t caplen)
{
    return TM3_TRACE_REC_BYTES + ((caplen + 7u) & ~7u);
}

#endif /* TM3_PROTO_H */
