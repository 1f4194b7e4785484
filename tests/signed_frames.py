"""MAVLink 2 frames signed (or not) as a test needs them: any key, link id and timestamp."""
from __future__ import annotations

import time

from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.link import signing_key, signing_timestamp

KEY = "correct horse battery staple"
WRONG = "not the key"
GCS = (255, aftc.MAV_COMP_ID_MISSIONPLANNER)
MINUTE = 6_000_000                                  # in signing units of 10 us


def frame(msg, *, key: str | None, link_id: int = 0, timestamp: int = 0, src=GCS,
          mavlink1: bool = False) -> bytes:
    """msg packed by (src), signed with `key` on `link_id` at `timestamp` (unsigned: key None)."""
    mav = aftc.MAVLink(None, srcSystem=src[0], srcComponent=src[1])
    if key is not None:
        s = mav.signing
        s.secret_key, s.sign_outgoing, s.link_id, s.timestamp = signing_key(key), True, link_id, timestamp
    return msg.pack(mav, force_mavlink1=mavlink1)


def command(number: int, target: int = 1):
    return aftc.MAVLink_command_long_message(target, 1, number, 0, 0, 0, 0, 0, 0, 0, 0)


RADIO_STATUS = aftc.MAVLink_radio_status_message(200, 190, 80, 20, 18, 0, 0)


def now_stamp() -> int:
    return signing_timestamp(time.time())
