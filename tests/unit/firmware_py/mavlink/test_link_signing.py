"""MAVLink 2 signing by the spec's rules (mavlink.io, "Message Signing"), on the link
alone and against the real autopilot over real sockets.

The case that motivated these tests: pymavlink's own check records a stream's
timestamp before it compares the signature, so two frames forged with a wrong key and
a timestamp a minute ahead on the genuine GCS's (sysid, compid, link id) made the
vehicle refuse that GCS from then on. Only a frame whose signature is valid may move
a stream's timestamp.
"""
from __future__ import annotations

import pytest

from firmware_py.mavlink.link import MAX_STREAMS, Link, check_signed_frame, signing_key
from signed_frames import GCS, KEY, MINUTE, RADIO_STATUS, WRONG, command, frame, now_stamp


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
