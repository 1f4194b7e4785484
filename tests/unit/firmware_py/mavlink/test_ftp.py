"""MAVLink FTP's no-files answer (firmware_py/mavlink/ftp.py), on messages as a ground
station sends them: each request's reply, by the spec's header layout."""
import struct

import pytest

from firmware_py.mavlink import ftp
from firmware_py.mavlink.dialect import aftc

HEADER = struct.Struct("<HBBBBBBI")


def request(opcode: int, seq: int = 7, session: int = 3, data: bytes = b""):
    body = HEADER.pack(seq, session, opcode, len(data), 0, 0, 0, 0) + data
    msg = aftc.MAVLink_file_transfer_protocol_message(0, 1, 1, list(body.ljust(251, b"\0")))
    mav = aftc.MAVLink(None, srcSystem=255, srcComponent=190)
    return mav.decode(bytearray(msg.pack(mav)))        # as it arrives: its sender's ids set


def header(reply):
    assert reply.get_type() == "FILE_TRANSFER_PROTOCOL" and len(reply.payload) == 251
    assert (reply.target_network, reply.target_system, reply.target_component) == (0, 255, 190)
    return HEADER.unpack_from(bytes(reply.payload)), bytes(reply.payload)[HEADER.size:]


@pytest.mark.parametrize("opcode,error", [
    (4, aftc.MAV_FTP_ERR_FILENOTFOUND),        # OpenFileRO "@PARAM/param.pck", MAVProxy's first ask
    (3, aftc.MAV_FTP_ERR_FILENOTFOUND),        # ListDirectory
    (14, aftc.MAV_FTP_ERR_FILENOTFOUND),       # CalcFileCRC32
    (5, aftc.MAV_FTP_ERR_INVALIDSESSION),      # ReadFile: no session is ever open
    (15, aftc.MAV_FTP_ERR_INVALIDSESSION),     # BurstReadFile
    (1, aftc.MAV_FTP_ERR_INVALIDSESSION),      # TerminateSession
    (6, aftc.MAV_FTP_ERR_UNKNOWNCOMMAND),      # CreateFile
    (13, aftc.MAV_FTP_ERR_UNKNOWNCOMMAND),     # Rename
])
def test_requests_are_naked_with_the_specs_error(opcode, error):
    (seq, session, op, size, req_op, _, _, offset), data = header(ftp.answer(request(opcode, data=b"@PARAM/param.pck")))
    assert (seq, session, op, size, req_op, offset) == (8, 3, aftc.MAV_FTP_OPCODE_NAK, 1, opcode, 0)
    assert data[0] == error


@pytest.mark.parametrize("opcode", [0, 2])         # None, ResetSessions
def test_none_and_reset_sessions_are_acked(opcode):
    (seq, _, op, size, req_op, _, _, _), _ = header(ftp.answer(request(opcode, seq=65535)))
    assert (seq, op, size, req_op) == (0, aftc.MAV_FTP_OPCODE_ACK, 0, opcode)   # seq wraps


def test_replies_and_short_payloads_get_no_answer():
    assert ftp.answer(request(aftc.MAV_FTP_OPCODE_ACK)) is None
    assert ftp.answer(request(aftc.MAV_FTP_OPCODE_NAK)) is None
    short = request(4)
    short.payload = short.payload[:5]
    assert ftp.answer(short) is None
