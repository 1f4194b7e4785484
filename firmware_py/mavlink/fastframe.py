"""A direct MAVLink 2 codec for the few messages on the lockstep hot path.

pymavlink builds a message object per frame and parses byte by byte (~15 us a
frame here); the HIL link carries two frames per control period, so that alone
would cap a lockstep flight near 20x real time. `FrameCodec` packs and unpacks one
message type straight from the generated class's struct, crc_extra and field
order, so it cannot drift from the dialect, and it is tested byte for byte
against pymavlink. Anything it does not handle (signed frames, several frames in
a datagram, another message) returns None and goes through pymavlink.
"""
from __future__ import annotations

import struct

from fastcrc.crc16 import mcrf4xx

MAGIC_V2 = 0xFD
HEADER = struct.Struct("<BBBBBBBHB")       # magic len incompat compat seq sys comp msgid(lo16, hi8)
HEADER_LEN = 10


class FrameCodec:
    def __init__(self, msg_class):
        self.msg_id = msg_class.id
        self.crc_extra = bytes([msg_class.crc_extra])
        self.payload = msg_class.unpacker
        self.size = msg_class.unpacker.size
        self.id_lo, self.id_hi = self.msg_id & 0xFFFF, self.msg_id >> 16

    def encode(self, mav, values) -> bytes:
        """A frame from the flat payload values in wire order (arrays expanded).

        Uses and advances mav's sequence number and source ids, as pymavlink's pack."""
        if mav.signing.sign_outgoing:
            raise ValueError("FrameCodec does not sign; use pymavlink for signed links")
        payload = self.payload.pack(*values).rstrip(b"\x00") or b"\x00"
        head = HEADER.pack(MAGIC_V2, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                           self.id_lo, self.id_hi)
        mav.seq = (mav.seq + 1) % 256
        body = head + payload
        crc = mcrf4xx(body[1:] + self.crc_extra, 0xFFFF)
        return body + struct.pack("<H", crc)

    def decode(self, frame: bytes) -> tuple[int, int, tuple] | None:
        """(sysid, compid, flat values) if frame is exactly one unsigned frame of this type."""
        if len(frame) < HEADER_LEN + 2 or frame[0] != MAGIC_V2:
            return None
        magic, length, incompat, _, _, sysid, compid, id_lo, id_hi = HEADER.unpack_from(frame)
        if incompat != 0 or id_lo != self.id_lo or id_hi != self.id_hi \
                or len(frame) != HEADER_LEN + length + 2 or length > self.size:
            return None
        end = HEADER_LEN + length
        if mcrf4xx(frame[1:end] + self.crc_extra, 0xFFFF) != frame[end] | frame[end + 1] << 8:
            return None
        payload = frame[HEADER_LEN:end] + bytes(self.size - length)   # MAVLink 2 trims zeros
        return sysid, compid, self.payload.unpack(payload)
