"""MAVLink 2 signing against the real autopilot over real sockets (the rules themselves:
tests/unit/firmware_py/mavlink/test_link_signing.py)."""
from __future__ import annotations

import re
import socket

import pytest

from firmware_py.mavlink.dialect import aftc
from signed_frames import KEY, MINUTE, RADIO_STATUS, WRONG, command, frame, now_stamp
from sitl import sitl, start_autopilot, stop


# ---- the real autopilot, real sockets ------------------------------------------------------------

def _summary_refusals(log: str) -> dict:
    gcs = log.split("gcs: ")[1].split(", api:")[0]
    m = re.search(r"\((.*)\)", gcs)
    out = {}
    for part in (m.group(1).split("; ") if m else []):
        name, n = part.rsplit(" ", 1)
        out[name] = int(n)
    return out


def _acked(s, number: int) -> bool:
    """Whether the vehicle acked command `number`, sent just before: a genuine probe sent after
    it on the same port is handled after it (one socket, read in order), so its ack ends the
    wait, where waiting out a timeout for a refusal cost seconds each."""
    probe = aftc.MAV_CMD_REQUEST_MESSAGE
    s.conn.mav.command_long_send(s.sysid, 1, probe, 0, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
    seen = []
    assert s.recv("COMMAND_ACK", timeout=5.0, cond=lambda m: seen.append(m.command) or m.command == probe), seen
    return number in seen


def test_signing_rules_on_real_sockets(tmp_path):
    with sitl(tmp_path, key=KEY, ap_args=("--signing-key", KEY), with_sim=False) as s:
        vehicle = ("127.0.0.1", s.ports["gcs_bind"])
        ours = s.conn.mav.signing.link_id
        probe = aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        assert s.command(*probe) == aftc.MAV_RESULT_ACCEPTED
        attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        radio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        radio.bind(("127.0.0.1", 0))
        try:
            send = lambda data: attacker.sendto(data, vehicle)
            # 1. forged on our stream, a minute ahead (and at the end of time): ignored, and we
            #    are still heard at once
            for k, stamp in enumerate((now_stamp() + MINUTE, now_stamp() + MINUTE + 1, 2 ** 48 - 1)):
                send(frame(command(31001), key=WRONG, link_id=ours, timestamp=stamp))
            assert not _acked(s, 31001)
            assert s.command(*probe, timeout=3.0) == aftc.MAV_RESULT_ACCEPTED
            # 2. a valid frame, replayed
            t40 = now_stamp()
            genuine = frame(command(31002), key=KEY, link_id=40, timestamp=t40)
            send(genuine)
            assert _acked(s, 31002)
            send(genuine)
            assert not _acked(s, 31002)
            # 3. valid signatures, old timestamps: behind its stream; a new stream 2 min behind;
            #    a new stream 30 s behind is still taken
            send(frame(command(31003), key=KEY, link_id=40, timestamp=t40 - 1))
            send(frame(command(31003), key=KEY, link_id=41, timestamp=now_stamp() - 2 * MINUTE))
            assert not _acked(s, 31003)
            send(frame(command(31004), key=KEY, link_id=42, timestamp=now_stamp() - MINUTE // 2))
            assert _acked(s, 31004)
            # 4. a valid frame moved to another link id: its signature no longer matches
            moved = bytearray(frame(command(31005), key=KEY, link_id=43, timestamp=now_stamp()))
            moved[-13] = 44
            send(bytes(moved))
            assert not _acked(s, 31005)
            # 5. unsigned: a command (MAVLink 2 and 1) refused; RADIO_STATUS let through, and
            #    its sender is not taken for a ground station (nothing is sent to it)
            send(frame(command(31006), key=None))
            send(frame(command(31006), key=None, mavlink1=True))
            assert not _acked(s, 31006)
            radio.sendto(frame(RADIO_STATUS, key=None), vehicle)
            radio.settimeout(2.0)                    # 2 heartbeat periods
            with pytest.raises(socket.timeout):
                radio.recvfrom(4096)
            # 6. the genuine GCS is still answered on its own stream
            assert s.command(*probe, timeout=3.0) == aftc.MAV_RESULT_ACCEPTED
            assert s.conn.mav.signing.goodsig_count > 0
        finally:
            attacker.close()
            radio.close()
    refused = _summary_refusals(s.logs["autopilot"][1])
    assert refused == {"bad signature": 4, "old timestamp": 2, "new stream over 1 min behind": 1,
                       "unsigned": 2, "unsigned let through": 1}, s.logs["autopilot"][1][-600:]


def test_signing_timestamp_survives_a_restart(tmp_path):
    """Our GCS's clock is 5 min ahead: the vehicle's timestamps follow it (spec), so after a
    restart the vehicle must start from its stored timestamp, not from its clock, or the
    GCS refuses everything it sends as older than what it saw before."""
    with sitl(tmp_path, key=KEY, ap_args=("--signing-key", KEY), with_sim=False) as s:
        s.conn.mav.signing.timestamp = now_stamp() + 5 * MINUTE
        assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        seen = max(t for (link_id, sysid, _), t in s.conn.mav.signing.stream_timestamps.items()
                   if sysid == s.sysid)
        assert seen > now_stamp() + 4 * MINUTE
        stop(s.autopilot)
        while s.conn.recv_match(blocking=False) is not None:    # what the first one sent
            pass
        stored = int((s.data_dir / "signing_timestamp").read_text())
        assert stored > seen
        again = start_autopilot(s.data_dir, s.ports, 0, True, 1.0, ("--signing-key", KEY))
        try:
            hb = s.recv("HEARTBEAT", timeout=20.0, cond=lambda m: m.get_srcComponent() == 1)
            assert hb is not None, "the GCS refuses the restarted vehicle's frames"
            assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        finally:
            stop(again)
