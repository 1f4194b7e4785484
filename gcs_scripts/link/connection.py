"""Ground-station connections: pymavlink's mavutil, speaking the project dialect.

mavutil picks its message module from a global (set_dialect only knows the
dialects shipped inside pymavlink), so the generated aftc module is installed
there before a connection is made: MAVLink 2, common + development + aftc.
"""
from __future__ import annotations

import socket

from pymavlink import mavutil

from firmware_py.errors import UserError
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.link import enforce_signing_rules, signing_key
from gcs_scripts.link.mission_client import wait_heartbeat

GCS_SYSID = 255
GCS_COMPID = aftc.MAV_COMP_ID_MISSIONPLANNER


def use_dialect() -> None:
    mavutil.mavlink = aftc
    mavutil.current_dialect = "aftc"


class StatusTextChunks:
    """Joins MAVLink 2 chunked STATUSTEXTs (same id, chunk_seq 0, 1, ...; a chunk shorter
    than 50 characters is the last). As a message hook: the last chunk's .text becomes the
    whole text and the earlier chunks' .text is emptied, so readers see each text once."""

    def __init__(self) -> None:
        self._parts: dict = {}

    def __call__(self, conn, msg) -> None:
        if msg.get_type() != "STATUSTEXT" or not getattr(msg, "id", 0):
            return
        key = (msg.get_srcSystem(), msg.get_srcComponent(), msg.id)
        parts = self._parts.setdefault(key, {})
        parts[msg.chunk_seq] = msg.text
        if len(msg.text) < 50:                          # the last chunk
            msg.text = "".join(parts[k] for k in sorted(parts))
            del self._parts[key]
        else:
            msg.text = ""
        if len(self._parts) > 32:                       # a lost last chunk must not pile up
            self._parts.pop(next(iter(self._parts)))


def connect_to_vehicle(address: str, key: str | None, sysid: int, wait_s: float, heard=None):
    """Connect to `address` and wait up to wait_s s for the HEARTBEAT of vehicle `sysid`.

    UserError (one line, exit 2) if the address cannot be opened or the vehicle is not heard
    (the connection then closed). `heard(conn, sysid, wait_s)` does the waiting and returns
    what the caller keeps, or None if the vehicle was not heard; by default
    mission_client.wait_heartbeat waits and the connection is returned."""
    try:
        conn = connect(address, key=key)
    except (OSError, ValueError) as e:
        raise UserError(f"cannot open {address}: {e}") from None
    if heard is None:
        kept = conn if wait_heartbeat(conn, sysid, wait_s) is not None else None
    else:
        kept = heard(conn, sysid, wait_s)
    if kept is None:
        conn.close()
        raise UserError(f"no vehicle (sysid {sysid}) heard on {address} within {wait_s:g} s")
    return kept


RECEIVE_BUFFER_BYTES = 4 << 20


def _deep_receive_buffer(conn) -> None:
    """A lockstep vehicle sends its telemetry many times faster than real time: a script
    busy elsewhere for a second (starting another command, a loaded machine) would find the
    default ~200 KB UDP buffer full and lose what came meanwhile, a STATUSTEXT among it.
    4 MB, or what the system allows (net.core.rmem_max)."""
    sock = getattr(conn, "port", None)
    if isinstance(sock, socket.socket) and sock.type == socket.SOCK_DGRAM:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        except OSError:
            pass


def connect(address: str, *, source_system: int = GCS_SYSID, source_component: int = GCS_COMPID,
            key: str | None = None):
    """mavutil connection to `address` (e.g. 'udpin:127.0.0.1:14550'), signing if a key is given.

    Signed frames are checked by the vehicle's rules (link.check_signed_frame), also when
    signing is set up later: a forged frame cannot lock this station out of a stream."""
    use_dialect()
    conn = mavutil.mavlink_connection(address, source_system=source_system,
                                      source_component=source_component, autoreconnect=False)
    _deep_receive_buffer(conn)
    enforce_signing_rules(conn.mav)
    if key is not None:
        conn.setup_signing(signing_key(key), sign_outgoing=True)   # timestamp: now, per the spec
    conn.message_hooks.append(StatusTextChunks())
    return conn
