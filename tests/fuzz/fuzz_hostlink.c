/*
 * fuzz_hostlink.c - libFuzzer target: arbitrary bytes as the stream a host sends
 * on the link.  They are cut into frames as hostlink_read does (16 header bytes
 * checked by hostlink_header, then size - 16 payload bytes) and each frame is
 * answered by board_command - frame checks, register file, windows, DMA
 * descriptor, chip control, runs - on the process-free board of harness_board.c,
 * which checks the protocol's promises after every frame.  A bad size or a stream
 * that ends inside a frame ends the session, as on the wire; the end of the input
 * is the host disconnecting (board_host_gone).
 *
 * The id field is the host's own to choose, so it doubles as the side channel for
 * what the wire bytes cannot say:
 *   bits 0-2   descriptors that come with the frame (enum fuzz_fd_kind; 7: none); a
 *              TRACE frame's single file is the sink memfd instead
 *   bit  3     before the frame, chip (bits 4-5) dies (if outside runs and transfers)
 *   bit  6     chip (bits 4-5) reports an error at the end of its current run
 *   bits 8-15  cycles after its start that each chip reports as its last active one
 */
#include <stddef.h>
#include <stdint.h>

#include "harness_board.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    struct fuzz_board *fb = fuzz_board_fresh();
    size_t pos = 0;
    while (size - pos >= TM3_MSG_HDR_BYTES) {
        struct tm3_msg_hdr hdr;
        if (hostlink_header(data + pos, &hdr) != TM3_OK) break; /* E_FRAME: connection closed */
        if (size - pos < hdr.size) break;                       /* E_TRUNCATED: connection closed */
        unsigned chip = hdr.id >> 4 & 3;
        if (hdr.id & 0x8) fuzz_board_kill_chip(fb, chip);
        if (hdr.id & 0x40) fb->fail_mask |= 1u << chip;
        fb->last_extra = hdr.id >> 8;
        int fds[2];
        enum fuzz_fd_kind kind = (enum fuzz_fd_kind)(hdr.id & 7);
        if (hdr.command == TM3_CMD_TRACE && kind != FUZZ_FD_PIPE && kind != FUZZ_FD_TWO) kind = FUZZ_FD_SINK;
        int nfds = (hdr.id & 7) == 7 ? 0 : fuzz_fds(kind, fds);
        uint8_t out[TM3_MSG_MAX_BYTES];
        size_t outlen;
        fuzz_board_frame(fb, &hdr, data + pos, fds, nfds, out, &outlen);
        pos += hdr.size;
    }
    fuzz_board_end(fb);
    return 0;
}
