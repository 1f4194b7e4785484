"""Ground-station connections: pymavlink's mavutil, speaking the project dialect.

mavutil picks its message module from a global (set_dialect only knows the
dialects shipped inside pymavlink), so the generated aftc module is installed
there before a connection is made: MAVLink 2, common + development + aftc.
"""
from __future__ import annotations

from pymavlink import mavutil

from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.link import signing_key

GCS_SYSID = 255
GCS_COMPID = aftc.MAV_COMP_ID_MISSIONPLANNER


def use_dialect() -> None:
    mavutil.mavlink = aftc
    mavutil.current_dialect = "aftc"


def connect(address: str, *, source_system: int = GCS_SYSID, source_component: int = GCS_COMPID,
            key: str | None = None):
    """mavutil connection to `address` (e.g. 'udpin:127.0.0.1:14550'), signing if a key is given."""
    use_dialect()
    conn = mavutil.mavlink_connection(address, source_system=source_system,
                                      source_component=source_component, autoreconnect=False)
    if key is not None:
        conn.setup_signing(signing_key(key), sign_outgoing=True)   # timestamp: now, per the spec
    return conn
