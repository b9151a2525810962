-- tm3.lua - Wireshark / tshark dissector for tm3rt traffic traces (docs/tracing.md).
--
-- A tm3 trace in pcap form has link type LINKTYPE_USER0 (147) and one packet per
-- record: the 48-byte little-endian record header of protocol/tm3_proto.h
-- (struct tm3_trace_rec) followed by caplen data bytes: the first bytes of an
-- inter-chip message's payload, or of a host-link frame (16-byte header first).
--
--   tshark -X lua_script:tools/wireshark/tm3.lua -r trace.pcap
--   wireshark -X lua_script:tools/wireshark/tm3.lua trace.pcap
--   (or copy it into ~/.local/lib/wireshark/plugins/)
--
-- Fields: tm3.cycle tm3.arrive tm3.offered tm3.stall tm3.seq tm3.link tm3.kind
-- tm3.src tm3.dst tm3.caplen tm3.bits tm3.beats, host frames tm3.host.*, and the
-- payload fields of the render messages of emulator/roles/chipmsg.h (tm3.msg.*).

local tm3 = Proto("tm3", "tm3rt inter-chip and host-link trace")

local nodes = { [0] = "chip 0", [1] = "chip 1", [2] = "chip 2", [3] = "chip 3", [4] = "host", [5] = "board" }
local kinds = {
    [0x01] = "LINKTEST_DATA", [0x10] = "ISECT_REQ", [0x11] = "ISECT_RES",
    [0x12] = "BOX_REQ", [0x13] = "BOX_RES", [0x20] = "SHADE",
}
local commands = {
    [1] = "VERSION", [2] = "REG_READ", [3] = "REG_WRITE", [4] = "WINDOW_MAP",
    [5] = "WINDOW_UNMAP", [6] = "IRQ", [7] = "CHIP_INFO", [8] = "TRACE",
    [9] = "CHIP_ERROR",
}
local types = { [0] = "request", [1] = "reply", [2] = "event" }
local links = { [16] = "host -> board", [17] = "board -> host" }
for s = 0, 3 do
    for d = 0, 3 do
        if s ~= d then links[s * 4 + d] = string.format("chip %d -> chip %d", s, d) end
    end
end

local f = tm3.fields
f.cycle = ProtoField.uint64("tm3.cycle", "Cycle", base.DEC)
f.arrive = ProtoField.uint64("tm3.arrive", "Arrival cycle", base.DEC)
f.offered = ProtoField.uint64("tm3.offered", "Offered at cycle", base.DEC)
f.stall = ProtoField.uint64("tm3.stall", "Stall (cycles waiting for the link)", base.DEC)
f.seq = ProtoField.uint64("tm3.seq", "Sequence", base.DEC)
f.link = ProtoField.uint16("tm3.link", "Link", base.DEC, links)
f.kind = ProtoField.uint16("tm3.kind", "Kind", base.HEX)
f.kindname = ProtoField.string("tm3.kind_name", "Kind name")
f.src = ProtoField.uint8("tm3.src", "Source", base.DEC, nodes)
f.dst = ProtoField.uint8("tm3.dst", "Destination", base.DEC, nodes)
f.caplen = ProtoField.uint16("tm3.caplen", "Captured bytes", base.DEC)
f.bits = ProtoField.uint32("tm3.bits", "Message bits", base.DEC)
f.beats = ProtoField.uint32("tm3.beats", "Beats on the wires", base.DEC)
f.data = ProtoField.bytes("tm3.data", "Data")
f.h_id = ProtoField.uint16("tm3.host.id", "Frame id", base.DEC)
f.h_type = ProtoField.uint8("tm3.host.type", "Frame type", base.DEC, types)
f.h_status = ProtoField.uint8("tm3.host.status", "Status", base.DEC)
f.h_cmd = ProtoField.uint16("tm3.host.command", "Command", base.DEC, commands)
f.h_size = ProtoField.uint32("tm3.host.size", "Frame size", base.DEC)
f.m_tag = ProtoField.uint32("tm3.msg.tag", "Tag", base.DEC)
f.m_nrays = ProtoField.uint32("tm3.msg.nrays", "Rays", base.DEC)
f.m_first = ProtoField.uint32("tm3.msg.first", "First record", base.DEC)
f.m_count = ProtoField.uint32("tm3.msg.count", "Record count", base.DEC)
f.m_children = ProtoField.uint8("tm3.msg.children", "Children", base.DEC)
f.m_x = ProtoField.uint16("tm3.msg.x", "x", base.DEC)
f.m_y = ProtoField.uint16("tm3.msg.y", "y", base.DEC)
f.m_words = ProtoField.uint32("tm3.msg.words", "Words", base.DEC)

-- Payload fields of a chip message (word 0 and 1 layouts of emulator/roles/chipmsg.h).
local function chip_payload(kind, data, bits, t)
    local n = data:len()
    if kind == 0x01 then
        t:add(f.m_words, math.floor(bits / 64)):set_generated()
    elseif (kind == 0x10 or kind == 0x12) and n >= 16 then
        t:add_le(f.m_tag, data(0, 4)); t:add_le(f.m_nrays, data(4, 4))
        t:add_le(f.m_first, data(8, 4)); t:add_le(f.m_count, data(12, 4))
    elseif kind == 0x11 and n >= 8 then
        t:add_le(f.m_tag, data(0, 4)); t:add_le(f.m_nrays, data(4, 4))
    elseif kind == 0x13 and n >= 8 then
        t:add_le(f.m_tag, data(0, 4)); t:add_le(f.m_nrays, data(4, 1)); t:add_le(f.m_children, data(5, 1))
    elseif kind == 0x20 and n >= 8 then
        t:add_le(f.m_x, data(0, 2)); t:add_le(f.m_y, data(2, 2)); t:add_le(f.m_nrays, data(4, 1))
    end
end

function tm3.dissector(buf, pinfo, tree)
    if buf:len() < 48 then return 0 end
    pinfo.cols.protocol = "TM3"
    local caplen = buf(38, 2):le_uint()
    local t = tree:add(tm3, buf(0, math.min(buf:len(), 48 + caplen)), "tm3rt trace record")
    local cycle, offered = buf(0, 8):le_uint64(), buf(16, 8):le_uint64()
    t:add_le(f.cycle, buf(0, 8))
    t:add_le(f.arrive, buf(8, 8))
    t:add_le(f.offered, buf(16, 8))
    t:add(f.stall, cycle - offered):set_generated()
    t:add_le(f.seq, buf(24, 8))
    local link, kind = buf(32, 2):le_uint(), buf(34, 2):le_uint()
    t:add_le(f.link, buf(32, 2))
    local src, dst = buf(36, 1):uint(), buf(37, 1):uint()
    t:add(f.src, buf(36, 1))
    t:add(f.dst, buf(37, 1))
    t:add_le(f.caplen, buf(38, 2))
    local bits = buf(40, 4):le_uint()
    t:add_le(f.bits, buf(40, 4))
    local data = caplen > 0 and buf:len() >= 48 + caplen and buf(48, caplen) or nil
    pinfo.cols.src = nodes[src] or tostring(src)
    pinfo.cols.dst = nodes[dst] or tostring(dst)
    if link < 16 then
        local name = kinds[kind] or string.format("kind 0x%x", kind)
        t:add_le(f.kind, buf(34, 2))
        t:add(f.kindname, name):set_generated()
        t:add_le(f.beats, buf(44, 4))
        pinfo.cols.info = string.format("%s %d bits, cycle %s -> %s", name, bits, tostring(cycle),
                                        tostring(buf(8, 8):le_uint64()))
        if data then
            t:add(f.data, data)
            chip_payload(kind, data, bits, t)
        end
    else
        local aux = buf(44, 4):le_uint()
        local ty, st = bit.band(bit.rshift(aux, 16), 0xff), bit.rshift(aux, 24)
        t:add_le(f.h_cmd, buf(34, 2))
        t:add(f.kindname, commands[kind] or string.format("command %d", kind)):set_generated()
        t:add_le(f.h_id, buf(44, 2))
        t:add(f.h_type, buf(46, 1))
        t:add(f.h_status, buf(47, 1))
        t:add(f.h_size, bits / 8):set_generated()
        pinfo.cols.info = string.format("%s %s id %d%s", commands[kind] or tostring(kind), types[ty] or "?",
                                        bit.band(aux, 0xffff), st ~= 0 and (" status " .. st) or "")
        if data then t:add(f.data, data) end
    end
    return buf:len()
end

DissectorTable.get("wtap_encap"):add(wtap_encaps.USER0, tm3)
