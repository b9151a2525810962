#!/usr/bin/env python3
"""seeds.py - write the seed corpora of tests/fuzz/corpus/<target>/ (they are
committed; run this again only to change them).  Seeds are small valid inputs:
for hostlink, frame streams exercising each command (see fuzz_hostlink.c for the
meaning of the id field); for dma, little programs of fuzz_dma.c; for mesh, tiny
OBJ and PLY files (ascii and binary); for scene, small meshes in the byte format
of fuzz_scene.c; for sweep, small plans of docs/sweep.md; for trace, raw sinks and
pcap files shaped like the ones `tm3 render sphere -W 2 -H 2 --trace F
--trace-filter ...` writes (fuzz_trace.c: a first byte picks raw or pcap)."""
import os
import struct
import sys

HERE = os.path.dirname(os.path.abspath(__file__))

VERSION, REG_READ, REG_WRITE, WINDOW_MAP, WINDOW_UNMAP, IRQ, CHIP_INFO, TRACE, CHIP_ERROR = 1, 2, 3, 4, 5, 6, 7, 8, 9
NO_FD, FD_PAGE, FD_SRAM, FD_HUGE, FD_PIPE, FD_EMPTY, FD_TWO = 0, 1, 2, 3, 4, 5, 6
ID_NOFD = 7  # id & 7 == 7: no descriptors


def frame(cmd, payload=b"", ident=ID_NOFD, flags=0, reserved=0, status=0, size=None):
    size = 16 + len(payload) if size is None else size
    return struct.pack("<IHHHHI", size, ident, cmd, flags, reserved, status) + payload


def version(major=1):
    return frame(VERSION, struct.pack("<HHII I", major, 0, 4096, 0, 0))


def rd(off, width=4, ident=ID_NOFD):
    return frame(REG_READ, struct.pack("<II", off, width), ident)


def wr(off, value, width=4, ident=ID_NOFD):
    return frame(REG_WRITE, struct.pack("<IIQ", off, width, value), ident)


def wmap(index, prot, size, fd_kind):
    return frame(WINDOW_MAP, struct.pack("<IIQ", index, prot, size), fd_kind)


def chip(i, r):
    return 0x200 + 0x40 * i + r


def program_linktest(i):
    return (wr(chip(i, 0x00), 1) + wr(chip(i, 0x20), (i + 1) % 4) + wr(chip(i, 0x20 + 4 * 4), 1) +
            wr(chip(i, 0x04), 1))


def seed_registers():
    """(offset, width) of the registers the read_all seed reads: the board's and chip 1's,
    the chip's first block in 4-byte steps (0x1c included: a hole).  `seeds.py
    --list-registers` prints them; tests/test_regs.c compares them with the register table."""
    regs = [(0x000, 4), (0x004, 4), (0x008, 4), (0x00c, 4), (0x010, 8), (0x018, 4), (0x020, 4), (0x024, 4),
            (0x028, 4), (0x02c, 4), (0x030, 4), (0x034, 4), (0x038, 8), (0x040, 4), (0x044, 4), (0x048, 4),
            (0x100, 4), (0x104, 4), (0x108, 4), (0x10c, 4), (0x110, 8), (0x118, 4), (0x11c, 4), (0x120, 4)]
    for r in range(0, 0x40, 4):
        regs.append((chip(1, r), 4))
    for r in range(0x100, 0x140, 8):  # the run counters SYNC_STEPS .. RUN_CPU_NS, RUN_LATE, RUN_PROGRESS (second block)
        regs.append((chip(1, r), 8))
    return regs


def hostlink_seeds():
    regs = seed_registers()
    dma = (wmap(0, 3, 2 * 1024 * 1024, FD_SRAM) + wr(0x100, 2) + wr(0x104, 0) + wr(0x108, 0x100) +
           wr(0x10c, 0x20000) + wr(0x110, 0x40, 8) + wr(0x024, 0xf) + wr(0x118, 0x5) + rd(0x11c) + rd(0x11c) +
           rd(0x120) + wr(0x118, 0x7) + rd(0x11c) + rd(0x11c) + rd(0x020) + wr(0x020, 0xf))
    return {
        "version": version(),
        "version_mismatch": version(2) + version(),
        "read_all": version() + b"".join(rd(o, w) for o, w in regs),
        "write_rw": version() + wr(0x018, 0xdeadbeef) + rd(0x018) + wr(0x024, 0x5) + wr(0x110, 1 << 40, 8) +
                    wr(0x028, 0x7) + wr(0x000, 1) + wr(0x018, 1 << 33) + wr(0x010, 0, 4) + wr(0x044, 1 << 20) +
                    rd(0x044) + wr(0x044, (1 << 20) + 1) + wr(0x044, 0) + wr(0x048, 1) + rd(0x048) + wr(0x048, 2) +
                    wr(0x048, 0),
        "window": version() + wmap(1, 1, 4096, FD_PAGE) + wmap(2, 2, 1 << 32, FD_HUGE) + wmap(3, 3, 1, FD_TWO) +
                  wmap(4, 3, 4096, FD_PIPE) + wmap(5, 1, 1, FD_EMPTY) + wmap(8, 1, 1, FD_PAGE) +
                  frame(WINDOW_UNMAP, struct.pack("<II", 1, 0)) + frame(WINDOW_UNMAP, struct.pack("<II", 1, 0)),
        "dma": version() + dma,
        "dma_refused": version() + wmap(0, 1, 4096, FD_PAGE) + wr(0x10c, 0x1000) + wr(0x110, 1, 8) +
                       wr(0x118, 1) + wr(0x118, 3) + wr(0x100, 9) + wr(0x118, 1) + wr(0x108, 0xffffff00) +
                       wr(0x118, 9),
        "chip_info": version() + b"".join(frame(CHIP_INFO, struct.pack("<II", i, 0)) for i in range(5)),
        "chip_error": version() + wr(chip(1, 0), 1) + wr(chip(1, 0x20), 1) + wr(chip(1, 4), 1) +
                      b"".join(frame(CHIP_ERROR, struct.pack("<II", i, 0)) for i in range(5)) +
                      frame(CHIP_ERROR, struct.pack("<II", 1, 1)) + frame(CHIP_ERROR, b"\0" * 4),
        "run": version() + program_linktest(0) + program_linktest(1) + wr(0x030, 1) + rd(0x034) + rd(0x010, 8) +
               wr(0x030, 1) + wr(chip(0, 0x04), 1) + wr(0x044, 64) + wr(0x030, 2) + rd(0x038, 8) +
               rd(chip(0, 0x100), 8) + rd(chip(3, 0x128), 8) + wr(chip(0, 0x100), 0, 8) + wr(0x044, 64) +
               rd(chip(0, 0x130), 8) + wr(0x048, 1) + wr(0x030, 1) + wr(0x048, 0) + wr(0x030, 2) + wr(0x048, 0),
        "run_fault": version() + program_linktest(2) + frame(REG_WRITE, struct.pack("<IIQ", 0x030, 4, 1),
                                                           0x0a67) + wr(0x030, 2) + rd(0x028) + rd(0x02c),
        "dead_chip": version() + frame(REG_READ, struct.pack("<II", chip(3, 0x08), 4), 0x3f) +
                     program_linktest(3) + wr(chip(3, 0x04), 2) + rd(chip(3, 0x10)),
        "roles": version() + b"".join(wr(chip(1, 0), r) + wr(chip(1, 4), 1) for r in range(7)),
        "bad_frames": version() + frame(REG_READ, b"\0" * 4) + frame(9) + frame(IRQ, b"\0" * 16) +
                      frame(REG_READ, struct.pack("<II", 0, 4), flags=1) +
                      frame(REG_READ, struct.pack("<II", 0, 4), reserved=1) + frame(0, size=8),
        "not_negotiated": rd(0) + wr(0x018, 1) + version(),
        "trace": version() + frame(TRACE, trace_req(1, link_mask=0x10000 | 0x7bde, snap=16), FD_PAGE) +
                 frame(TRACE, trace_req(3)) + program_linktest(0) + program_linktest(1) + wr(0x030, 1) +
                 rd(0x010, 8) + wr(0x030, 2) + frame(TRACE, trace_req(1), FD_PAGE) + frame(TRACE, trace_req(2)) +
                 frame(TRACE, trace_req(2)) + frame(TRACE, trace_req(1, ring=1000, nkinds=1), FD_PIPE) +
                 frame(TRACE, trace_req(1, ring=1000, nkinds=1), FD_PAGE),
    }


def trace_req(op, link_mask=0, chip_mask=0, snap=0, cfrom=0, cto=0, ring=0, nkinds=0, kinds=()):
    k = list(kinds) + [0] * (8 - len(kinds))
    return struct.pack("<IIIIQQQII8H", op, link_mask, chip_mask, snap, cfrom, cto, ring, nkinds, 0, *k)


def dma_prog():
    """Little programs for fuzz_dma.c (op byte, operands)."""
    def desc(ctrl_hi, chip_, win, addr, length, off):
        # op 0: whole descriptor then start; ctrl = op >> 4 | START
        return bytes([0x00 | ctrl_hi << 4, chip_, win]) + addr + length + off

    def u32raw(v):
        return bytes([5]) + struct.pack("<I", v)

    def u64raw(v):
        return bytes([7]) + struct.pack("<Q", v)

    def wmap_(index, prot, kind, size):
        return bytes([6, index, prot, kind]) + u64raw(size)

    return {
        "to_sram": wmap_(0, 1, 2, 1 << 21) + desc(0, 1, 0, u32raw(0), u32raw(0x1000), u64raw(0)) + bytes([5]),
        "to_host": wmap_(1, 3, 3, 1 << 32) + desc(6, 2, 1, u32raw(0x1000), u32raw(0x20000), u64raw(0xfffe0000)) +
                   bytes([4, 4, 5]),
        "edges": wmap_(2, 2, 1, 4096) + desc(2, 0, 2, u32raw(0x1fff00), u32raw(0x100), u64raw(0xf00)) +
                 desc(2, 0, 2, u32raw(0x1fff00), u32raw(0x101), u64raw(0)) +
                 desc(6, 0, 2, u32raw(0), u32raw(0x10), u64raw((1 << 64) - 8)) +
                 desc(2, 0, 2, u32raw(0xffffff00), u32raw(0x200), u64raw(0)),
        "busy": wmap_(0, 3, 2, 1 << 21) + desc(0, 0, 0, u32raw(0), u32raw(1 << 21), u64raw(0)) +
                bytes([3, 1, 7, 0, 6, 0, 3, 2, 1]) + bytes([1, 2]) + u32raw(5) + bytes([5]),
        "chips": bytes([0x58, 0x68, 9]) + wmap_(0, 3, 1, 4096) +
                 desc(0, 1, 0, u32raw(0), u32raw(16), u64raw(0)) + desc(0, 2, 0, u32raw(0), u32raw(16), u64raw(0)) +
                 bytes([9 | 0x10]) + desc(0, 2, 0, u32raw(0), u32raw(16), u64raw(0)) + bytes([5]),
        "refusals": desc(0, 4, 0, u32raw(0), u32raw(1), u64raw(0)) + desc(0, 0, 9, u32raw(0), u32raw(1), u64raw(0)) +
                    wmap_(3, 0, 1, 1) + wmap_(3, 1, 5, 1) + wmap_(3, 1, 4, 1) + wmap_(3, 1, 6, 1) +
                    wmap_(3, 1, 1, 4097) + wmap_(3, 1, 3, (1 << 32) + 1) + bytes([3, 0x09]),
    }


OBJ_TRI = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"
OBJ_QUAD = (b"# a quad and a triangle, with vertex colours and normals\n"
            b"o thing\nv -1 -1 0 1 0 0\nv 1 -1 0 0 1 0\nv 1 1 0 0 0 1\nv -1 1 0 1 1 1\nv 0 0 2\n"
            b"vn 0 0 1\nvt 0 0\nf 1/1/1 2/1/1 3/1/1 4/1/1\nf -1 -2 -3\ng second\nusemtl red\nf 1 2 5\n")
PLY_ASCII = (b"ply\nformat ascii 1.0\ncomment tiny\nelement vertex 4\nproperty float x\nproperty float y\n"
             b"property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
             b"element face 2\nproperty list uchar int vertex_indices\nend_header\n"
             b"0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 1 10 20 30\n3 0 1 2\n4 0 1 2 3\n")


def ply_binary():
    verts = [(0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]
    faces = [(0, 1, 2), (0, 1, 3), (1, 2, 3)]
    hdr = (b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
           b"property float z\nelement face 3\nproperty list uchar int vertex_indices\nend_header\n")
    body = b"".join(struct.pack("<fff", *v) for v in verts)
    body += b"".join(struct.pack("<B3i", 3, *f) for f in faces)
    return hdr + body


def ply_binary_colors():
    hdr = (b"ply\nformat binary_big_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
           b"property float z\nproperty float red\nproperty float green\nproperty float blue\n"
           b"element face 1\nproperty list uchar uint vertex_indices\nend_header\n")
    body = b"".join(struct.pack(">6f", *v) for v in [(0, 0, 0, .5, .5, .5), (2, 0, 0, 1, 0, 0), (0, 2, 0, 0, 1, 0)])
    return hdr + body + struct.pack(">B3I", 3, 0, 1, 2)


def mesh_seeds():
    # first byte: format hint (fuzz_mesh.c: even = obj, odd = ply)
    return {
        "obj_tri": b"\0" + OBJ_TRI,
        "obj_quad": b"\0" + OBJ_QUAD,
        "ply_ascii": b"\1" + PLY_ASCII,
        "ply_binary": b"\1" + ply_binary(),
        "ply_binary_be_colors": b"\1" + ply_binary_colors(),
    }


def scene_mesh(opts, verts, tris):
    """fuzz_scene.c format: opts byte, fill byte, nverts u16, ntris u16, floats, index triples (u16)."""
    out = bytes(opts) + struct.pack("<HH", len(verts), len(tris))
    out += b"".join(struct.pack("<3f", *v) for v in verts)
    out += b"".join(struct.pack("<3H", *t) for t in tris)
    return out


def scene_seeds():
    tet = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
    tet_t = [(0, 1, 2), (0, 1, 3), (1, 2, 3), (0, 2, 3)]
    grid = [(x, y, (x * y) % 3) for y in range(5) for x in range(5)]
    grid_t = []
    for y in range(4):
        for x in range(4):
            a = y * 5 + x
            grid_t += [(a, a + 1, a + 6), (a, a + 6, a + 5)]
    return {
        "tri": scene_mesh([0, 128], [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 2)]),
        "tet": scene_mesh([1, 255], tet, tet_t),
        "grid": scene_mesh([2, 64], grid, grid_t),
        "long_and_tiny": scene_mesh([0, 200], [(0, 0, 0), (1e6, 0, 0), (0, 1e-3, 0), (1e6, 1e-3, 1e-3)],
                                    [(0, 1, 2), (1, 2, 3)]),
        "huge_coords": scene_mesh([3, 128], [(-3e38, 0, 0), (3e38, 0, 0), (0, 1, 0)], [(0, 1, 2)]),
        "degenerate": scene_mesh([0, 128], [(1, 1, 1), (1, 1, 1), (1, 1, 1), (2, 2, 2)], [(0, 1, 2), (0, 1, 3)]),
    }


def hier_seeds():
    """fuzz_hier.c: 4 option bytes, a scene mesh, rays (3 x u32 origin, 3 x i16 direction)."""
    def ray(o, d):
        return struct.pack("<3I3h", *o, *d)
    c = 1 << 27
    rays = ray((c, c, 0), (0, 0, 32767)) + ray((0, 0, 0), (32767, 32767, 32767)) + ray((c, c, c), (-5, 3, 1))
    out = {}
    for i, (name, mesh) in enumerate(scene_seeds().items()):
        opts = [bytes([0, 0, 4, 0]), bytes([2, 1, 3, 0]), bytes([8, 2, 1, 0]), bytes([3, 0, 2, 0])][i % 4]
        out[name] = opts + mesh + rays
    out["options_refused"] = bytes([1, 0, 5, 1]) + scene_seeds()["tet"]
    return out


def sweep_seeds():
    """fuzz_sweep.c: plan texts (docs/sweep.md), accepted and refused."""
    return {
        "doc_example": b"""{"tm3_sweep": 1, "description": "divider width against controllers",
 "sweeps": [{"name": "formats", "about": "a", "figures": ["my_chart"],
   "set": {"size": 128, "profile": "prototype", "fidelity": "fast"},
   "axes": {"scene": ["sphere", "rainstorm"], "controllers": [1, 2], "div-bits": [16, 24, 31]}},
  {"name": "by hand", "set": {"size": 64},
   "runs": [{"scene": "sphere", "image": true}, {"scene": "mesh.obj", "camera": "3,-4,2:0,0,0:40"}]}],
 "runs": [{"scene": "landscape-a", "size": 256, "traversal": "exact"}]}
""",
        "pov_and_tags": b"""{"tm3_sweep": 1, "sweeps": [{"name": "pov", "set": {"command": "export-pov", "width": 64,
 "height": 48, "quality": 9, "silhouette": true, "flat": false, "image": "png"},
 "axes": {"scene": ["sphere", "it's a file.obj"], "tag": [1, 2, "three"]}}]}
""",
        "render_options": b"""{"tm3_sweep": 1, "runs": [{"scene": "tm3-model", "width": 33, "height": 17,
 "hierarchy": "off", "traversal": "paper", "controllers": 2, "dir-bits": 12, "tile-rows": 4,
 "link-latency": 8, "quantum": 100, "trace": "t.pcap", "trace-filter": "chips=0+1", "no-reference": true,
 "leaf-target": 4, "watertight": true, "method": "sah", "image": "exr"},
 {"scene": "sphere", "size": 8, "tag": "a"}, {"scene": "sphere", "size": 8, "tag": "a"}]}
""",
        "refused_reserved": b'{"tm3_sweep": 1, "runs": [{"scene": "sphere", "stats": "x"}]}',
        "refused_twice": b'{"tm3_sweep": 1, "sweeps": [{"name": "s", "set": {"size": 4}, "axes": {"size": [1, 2]}}]}',
        "refused_syntax": b'{"tm3_sweep": 1, "runs": [{"scene": "sphere",}]}',
    }


TRACE_HDR = b"TM3TRACE"


def trace_rec(cycle, arrive, offered, seq, link, kind, src, dst, data, bits, aux):
    pad = (-len(data)) % 8
    return struct.pack("<QQQQHHBBHII", cycle, arrive, offered, seq, link, kind, src, dst, len(data), bits,
                       aux) + data + b"\0" * pad


def trace_sink(recs, flags=1, end=31672):
    lat = [0 if i % 5 == 0 else 4 for i in range(16)]
    wid = [0 if i % 5 == 0 else 64 for i in range(16)]
    hdr = TRACE_HDR + struct.pack("<IIII", 1, 128, 50000000, flags) + struct.pack("<QQQQQ", 0, end, len(recs),
                                                                                0, 0)
    hdr += struct.pack("<16H", *lat) + struct.pack("<16H", *wid)
    return hdr + b"".join(recs)


def trace_pcap(recs):
    out = struct.pack("<IHHiIII", 0xa1b23c4d, 2, 4, 0, 0, 48 + 128, 147)
    for r in recs:
        cycle = struct.unpack_from("<Q", r)[0]
        ns = cycle * 20
        cap = 48 + struct.unpack_from("<H", r, 38)[0]
        out += struct.pack("<IIII", ns // 10**9, ns % 10**9, cap, cap) + r[:cap]
    return out


def trace_seeds():
    """fuzz_trace.c: byte 0 even = a raw sink follows, odd = a pcap file follows."""
    chip = [trace_rec(28127, 28141, 28127, 0, 9, 16, 2, 1, bytes(range(8)), 704, 11),
            trace_rec(28143, 28157, 28140, 0, 4, 18, 1, 0, bytes(8), 704, 11),
            trace_rec(28269, 28279, 28269, 0, 1, 19, 0, 1, b"\xff" * 3, 448, 7),
            trace_rec(28286, 28300, 28286, 1, 4, 18, 1, 0, b"", 704, 11)]
    host = [trace_rec(0, 0, 0, 0, 17, 8, 5, 4, bytes(8), 512, 65548),
            trace_rec(0, 0, 0, 1, 16, 2, 4, 5, bytes(range(16)), 192, 13),
            trace_rec(5, 5, 5, 2, 17, 2, 5, 4, bytes(8), 192, 65549)]
    both = sorted(chip + host, key=lambda r: struct.unpack_from("<Q", r)[0])
    return {
        "raw_chip_links": b"\0" + trace_sink(chip),
        "raw_host_link": b"\0" + trace_sink(host),
        "raw_mixed": b"\0" + trace_sink(both),
        "raw_unfinished": b"\0" + trace_sink(chip[:2], flags=0, end=0)[:128] + chip[0] + chip[1][:30],
        "raw_empty": b"\0" + trace_sink([]),
        "pcap_chip_links": b"\1" + trace_pcap(chip),
        "pcap_mixed": b"\1" + trace_pcap(both),
        "pcap_empty": b"\1" + trace_pcap([]),
    }


def main():
    targets = {"hostlink": hostlink_seeds(), "dma": dma_prog(), "mesh": mesh_seeds(), "scene": scene_seeds(),
               "hier": hier_seeds(), "sweep": sweep_seeds(), "trace": trace_seeds()}
    if sys.argv[1:] == ["--list-registers"]:
        for off, width in seed_registers():
            print(f"0x{off:03x} {width}")
        return
    only = sys.argv[1:]
    for t, seeds in targets.items():
        if only and t not in only:
            continue
        d = os.path.join(HERE, "corpus", t)
        os.makedirs(d, exist_ok=True)
        for name, data in seeds.items():
            with open(os.path.join(d, name), "wb") as f:
                f.write(data)
        print(f"{t}: {len(seeds)} seeds in {d}")


if __name__ == "__main__":
    main()
