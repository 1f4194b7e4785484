"""MAVLink FTP (FILE_TRANSFER_PROTOCOL), the no-files answer: every request gets its reply at
once, so a ground station that probes for files (MAVProxy asks for parameter and
component-metadata files on connecting) hears "none" instead of timing out.

The vehicle serves no file system and does not advertise MAV_PROTOCOL_CAPABILITY_FTP. Per
the spec (mavlink.io/en/services/ftp.html): the reply's seq_number is the request's + 1, its
req_opcode the request's opcode; None and ResetSessions are ACKed (there is never a session
to reset); reads of a path (ListDirectory, OpenFileRO, CalcFileCRC32) are NAKed FileNotFound;
what needs an open session (ReadFile, BurstReadFile, WriteFile, TerminateSession)
InvalidSession; anything else (creating, writing, removing) UnknownCommand. Sans-I/O: a
request in, its reply message out.
"""
from __future__ import annotations

import struct

from firmware_py.mavlink.dialect import aftc

# seq_number (u16), session, opcode, size, req_opcode, burst_complete, padding (u8), offset (u32)
HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251

NONE, TERMINATE, RESET = 0, 1, 2
ACK, NAK = aftc.MAV_FTP_OPCODE_ACK, aftc.MAV_FTP_OPCODE_NAK
_NOT_FOUND = {3, 4, 14}                      # ListDirectory, OpenFileRO, CalcFileCRC32
_NEEDS_SESSION = {TERMINATE, 5, 7, 15}       # TerminateSession, ReadFile, WriteFile, BurstReadFile


def answer(msg):
    """The reply to a FILE_TRANSFER_PROTOCOL request addressed to us, or None (a reply of
    someone else's, or a payload too short to carry a header)."""
    payload = bytes(msg.payload)
    if len(payload) < HEADER.size:
        return None
    seq, session, opcode, _, _, _, _, _ = HEADER.unpack_from(payload)
    if opcode in (ACK, NAK):
        return None
    if opcode in (NONE, RESET):
        body = HEADER.pack((seq + 1) % 65536, session, ACK, 0, opcode, 0, 0, 0)
    else:
        error = (aftc.MAV_FTP_ERR_FILENOTFOUND if opcode in _NOT_FOUND else
                 aftc.MAV_FTP_ERR_INVALIDSESSION if opcode in _NEEDS_SESSION else
                 aftc.MAV_FTP_ERR_UNKNOWNCOMMAND)
        body = HEADER.pack((seq + 1) % 65536, session, NAK, 1, opcode, 0, 0, 0) + bytes([error])
    return aftc.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(),
                                                       list(body.ljust(PAYLOAD_LEN, b"\0")))
