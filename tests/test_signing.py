"""MAVLink 2 signing by the spec's rules (mavlink.io, "Message Signing"), on the link
alone and against the real autopilot over real sockets.

The case that motivated these tests: pymavlink's own check records a stream's
timestamp before it compares the signature, so two frames forged with a wrong key and
a timestamp a minute ahead on the genuine GCS's (sysid, compid, link id) made the
vehicle refuse that GCS from then on. Only a frame whose signature is valid may move
a stream's timestamp.
"""
from __future__ import annotations

import re
import socket
import time

import pytest

from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.link import (MAX_STREAMS, Link, check_signed_frame, signing_key,
                                      signing_timestamp)
from sitl import sitl, start_autopilot, stop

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


# ---- the link alone (sans I/O) ----------------------------------------------------------------

@pytest.fixture
def link():
    lk = Link("gcs", 1, 1, 0, ("127.0.0.1", 14550))
    lk.set_key(signing_key(KEY), now_stamp())
    return lk


PEER = ("127.0.0.1", 40000)


def test_a_forged_future_timestamp_moves_nothing(link):
    t = now_stamp()
    streams = link.mav.signing.stream_timestamps
    assert len(link.receive(frame(command(1), key=KEY, link_id=3, timestamp=t), PEER, 0.0)) == 1
    ours = link.mav.signing.timestamp
    for k in range(2):                               # a wrong key, a minute ahead, on the same stream
        forged = frame(command(2), key=WRONG, link_id=3, timestamp=t + MINUTE + k)
        assert link.receive(forged, PEER, 0.0) == []
    assert streams[(3, *GCS)] == t and link.mav.signing.timestamp == ours
    assert link.stats.refused == {"bad signature": 2} and link.stats.bad_signature == 2
    # the genuine sender goes on, a few ms later by its clock
    msgs = link.receive(frame(command(3), key=KEY, link_id=3, timestamp=t + 500), PEER, 0.0)
    assert [m.command for m in msgs] == [3] and streams[(3, *GCS)] == t + 500


def test_replays_and_old_timestamps_are_refused(link):
    t = now_stamp()
    genuine = frame(command(1), key=KEY, link_id=3, timestamp=t)
    assert len(link.receive(genuine, PEER, 0.0)) == 1
    assert link.receive(genuine, PEER, 0.0) == []                       # the same frame again
    older = frame(command(1), key=KEY, link_id=3, timestamp=t - 1)    # valid, but behind its stream
    assert link.receive(older, PEER, 0.0) == []
    assert link.stats.refused == {"old timestamp": 2}
    # a new stream may start up to a minute behind us, not more
    ours = link.mav.signing.timestamp
    late = frame(command(1), key=KEY, link_id=4, timestamp=ours - 2 * MINUTE)
    assert link.receive(late, PEER, 0.0) == []
    assert link.stats.refused["new stream over 1 min behind"] == 1
    recent = frame(command(1), key=KEY, link_id=5, timestamp=ours - MINUTE // 2)
    assert len(link.receive(recent, PEER, 0.0)) == 1
    assert (4, *GCS) not in link.mav.signing.stream_timestamps


def test_streams_are_per_link_id_system_and_component(link):
    t = now_stamp()
    for link_id, src in ((3, GCS), (4, GCS), (3, (254, 190)), (3, (255, 191))):
        assert len(link.receive(frame(command(1), key=KEY, link_id=link_id, timestamp=t, src=src),
                                PEER, 0.0)) == 1, (link_id, src)
    assert len(link.mav.signing.stream_timestamps) == 4


def test_the_signature_covers_the_link_id_and_the_timestamp(link):
    t = now_stamp()
    genuine = bytearray(frame(command(1), key=KEY, link_id=3, timestamp=t))
    other_link = bytearray(genuine)
    other_link[-13] = 4                              # replayed as if on another link
    later = bytearray(genuine)
    later[-12] += 1                                  # or a little later
    for forged in (other_link, later):
        assert link.receive(bytes(forged), PEER, 0.0) == []
    assert link.stats.refused == {"bad signature": 2}
    assert len(link.receive(bytes(genuine), PEER, 0.0)) == 1


def test_unsigned_frames_are_refused_but_radio_status(link):
    assert link.receive(frame(command(1), key=None), PEER, 0.0) == []
    assert link.receive(frame(command(1), key=None, mavlink1=True), PEER, 0.0) == []
    radio = link.receive(frame(RADIO_STATUS, key=None), PEER, 0.0)
    assert [m.get_type() for m in radio] == ["RADIO_STATUS"]
    # a RADIO_STATUS under a wrong key is not unsigned: refused
    assert link.receive(frame(RADIO_STATUS, key=WRONG, timestamp=now_stamp()), PEER, 0.0) == []
    assert link.stats.refused == {"unsigned": 2, "bad signature": 1}
    assert link.stats.accepted_unsigned == 1
    assert PEER not in link.destinations(0.0)        # nobody is answered on an unsigned frame
    link.receive(frame(command(1), key=KEY, timestamp=now_stamp()), PEER, 0.0)
    assert PEER in link.destinations(0.0)


def test_the_stream_table_is_bounded(link):
    t = now_stamp()
    for k in range(MAX_STREAMS + 10):
        link.receive(frame(command(1), key=KEY, link_id=k % 256, timestamp=t + k,
                           src=(1 + k // 256, 190)), PEER, 0.0)
    streams = link.mav.signing.stream_timestamps
    assert len(streams) == MAX_STREAMS and (0, 1, 190) not in streams     # the stalest went


def test_an_unsigned_link_takes_everything():
    lk = Link("gcs", 1, 1, 0, None)
    assert len(lk.receive(frame(command(1), key=None), PEER, 0.0)) == 1
    assert len(lk.receive(frame(command(1), key=KEY, timestamp=5), PEER, 0.0)) == 1


def test_check_signed_frame_is_the_spec_order():
    """A frame that fails both checks is refused for its signature, and changes nothing."""
    lk = Link("gcs", 1, 1, 0, None)
    lk.set_key(signing_key(KEY), 10 * MINUTE)
    s = lk.mav.signing
    s.stream_timestamps[(0, *GCS)] = 10 * MINUTE
    stale_and_forged = frame(command(1), key=WRONG, timestamp=MINUTE)
    assert check_signed_frame(s, stale_and_forged, *GCS) == "bad signature"
    assert s.stream_timestamps == {(0, *GCS): 10 * MINUTE} and s.timestamp == 10 * MINUTE


# ---- the real autopilot, real sockets ------------------------------------------------------------

def _summary_refusals(log: str) -> dict:
    gcs = log.split("gcs: ")[1].split(", api:")[0]
    m = re.search(r"\((.*)\)", gcs)
    out = {}
    for part in (m.group(1).split("; ") if m else []):
        name, n = part.rsplit(" ", 1)
        out[name] = int(n)
    return out


def _acked(s, number: int, timeout: float = 2.0) -> bool:
    return s.recv("COMMAND_ACK", timeout=timeout, cond=lambda m: m.command == number) is not None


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
