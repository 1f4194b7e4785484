"""Vehicle-side mission protocol: GCS driver over a (lossy) encoded link, fake clock."""
from __future__ import annotations

import math
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from firmware_py.mavlink.mission import (
    CurrentChanged, MissionCleared, MissionItem, MissionProtocol, MissionUploaded,
    TransferFailed, validate_item,
)

from mavlink_link import Link

VEHICLE = (1, 1)
GCS = (255, 190)
OTHER_GCS = (254, 190)
DT = 0.05


def make_items(n: int) -> list[MissionItem]:
    """n items the default validator accepts; float fields exact in float32."""
    items = []
    for i in range(n):
        frame, command = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT
        x, y, z = 473977420 + 150 * i, 85455940 - 90 * i, 20.0 + 0.5 * i
        p = (float(i % 3), 2.0, 0.0, 1.5 * i)
        if i == 0:
            command, p = mavlink2.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 90.0)
        elif i == n - 1:
            frame, command, x, y, z, p = (mavlink2.MAV_FRAME_MISSION,
                                          mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0.0, (0.0,) * 4)
        elif i % 10 == 5:
            frame, command, x, y, z, p = (mavlink2.MAV_FRAME_MISSION,
                                          mavlink2.MAV_CMD_DO_CHANGE_SPEED, 0, 0, 0.0, (1.0, 5.5, -1.0, 0.0))
        items.append(MissionItem(i, frame, command, int(i == 0), 1, *p, x, y, z))
    return items


def count(n: int, mission_type: int = 0, target: tuple[int, int] = VEHICLE):
    return mavlink2.MAVLink_mission_count_message(*target, n, mission_type)


def ack(result: int, mission_type: int = 0):
    return mavlink2.MAVLink_mission_ack_message(*VEHICLE, result, mission_type)


def request_list(mission_type: int = 0):
    return mavlink2.MAVLink_mission_request_list_message(*VEHICLE, mission_type)


class Uploader:
    """GCS side of an upload: answers requests, resends its last message on timeout,
    starts over (at most max_restarts times) if the vehicle cancels."""

    def __init__(self, items: list[MissionItem], timeout: float = 1.0, max_restarts: int = 0) -> None:
        self.items, self.timeout, self.max_restarts = items, timeout, max_restarts
        self.last = count(len(items))
        self.deadline = 0.0
        self.result: int | None = None
        self.requests: list[int] = []
        self.restarts = 0

    def start(self, now: float) -> list:
        self.last = count(len(self.items))
        self.deadline = now + self.timeout
        return [self.last]

    def on_message(self, msg, now: float) -> list:
        if (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0)) != GCS:
            return []
        if msg.get_type() == "MISSION_REQUEST_INT":
            self.requests.append(msg.seq)
            self.last = self.items[msg.seq].to_message(VEHICLE)
            self.deadline = now + self.timeout
            return [self.last]
        if msg.get_type() == "MISSION_ACK" and self.result is None:
            if (msg.type == mavlink2.MAV_MISSION_OPERATION_CANCELLED
                    and self.restarts < self.max_restarts):
                self.restarts += 1
                return self.start(now)
            self.result = msg.type
        return []

    def on_tick(self, now: float) -> list:
        if self.result is None and now >= self.deadline:
            self.deadline = now + self.timeout
            return [self.last]
        return []


class Downloader:
    """GCS side of a download: requests missing items one by one, re-requests on timeout."""

    def __init__(self, timeout: float = 1.0) -> None:
        self.timeout = timeout
        self.count: int | None = None
        self.items: dict[int, MissionItem] = {}
        self.deadline = 0.0
        self.done = False

    def start(self, now: float) -> list:
        self.deadline = now + self.timeout
        return [request_list()]

    def _next(self, now: float) -> list:
        self.deadline = now + self.timeout
        missing = [s for s in range(self.count) if s not in self.items]
        if not missing:
            self.done = True
            return [ack(mavlink2.MAV_MISSION_ACCEPTED)]
        return [mavlink2.MAVLink_mission_request_int_message(*VEHICLE, missing[0], 0)]

    def on_message(self, msg, now: float) -> list:
        if self.done or getattr(msg, "target_system", None) != GCS[0]:
            return []
        if msg.get_type() == "MISSION_COUNT":
            self.count = msg.count
            return self._next(now)
        if msg.get_type() == "MISSION_ITEM_INT" and self.count is not None:
            self.items[msg.seq] = MissionItem.from_message(msg)
            return self._next(now)
        return []

    def on_tick(self, now: float) -> list:
        if self.done or now < self.deadline:
            return []
        if self.count is None:
            self.deadline = now + self.timeout
            return [request_list()]
        return self._next(now)


@dataclass
class Run:
    elapsed: float          # simulated seconds until done()
    timer_fires: int        # vehicle timeouts handled (re-requests, cancels)
    dropped: int            # messages lost, both directions


def run(vehicle: MissionProtocol, gcs, done, *, loss: float = 0.0, seed: int = 0,
        max_time: float = 120.0) -> Run:
    """Lockstep simulation with a fake clock, bounded by max_time simulated seconds."""
    up, down = Link(GCS, loss, seed), Link(VEHICLE, loss, seed + 1000)
    now, fires = 0.0, 0
    pending = up.carry(gcs.start(now))
    for _ in range(int(max_time / DT)):
        for msg in pending:
            vehicle.receive(msg, now)
        timer = vehicle.get_timer()
        if timer is not None and now >= timer:
            vehicle.handle_timer(now)
            fires += 1
        replies = []
        for msg in down.carry(vehicle.messages_to_send(now)):
            replies += gcs.on_message(msg, now)
        if done():
            return Run(now, fires, up.dropped + down.dropped)
        now += DT
        pending = up.carry(replies + gcs.on_tick(now))
    raise AssertionError(f"not done after {max_time} simulated seconds")


def events(vehicle: MissionProtocol) -> list:
    out = []
    while (event := vehicle.next_event()) is not None:
        out.append(event)
    return out


def exchange(vehicle: MissionProtocol, msgs: list, now: float = 0.0, src=GCS) -> list:
    """Deliver msgs (encoded) and return the vehicle's replies (decoded)."""
    for msg in Link(src).carry(msgs):
        vehicle.receive(msg, now)
    return Link(VEHICLE).carry(vehicle.messages_to_send(now))


def upload(vehicle: MissionProtocol, items: list[MissionItem]) -> None:
    gcs = Uploader(items)
    run(vehicle, gcs, lambda: gcs.result is not None)
    assert gcs.result == mavlink2.MAV_MISSION_ACCEPTED


# --- upload ---------------------------------------------------------------------------

def test_upload_50_items_lossless() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(50)
    gcs = Uploader(items)
    run(vehicle, gcs, lambda: gcs.result is not None)
    assert gcs.result == mavlink2.MAV_MISSION_ACCEPTED
    assert gcs.requests == list(range(50))
    assert vehicle.items == tuple(items)
    assert events(vehicle) == [MissionUploaded(tuple(items))]
    assert not vehicle.busy and vehicle.get_timer() is None


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("gcs_timeout", [1.0, 2.5])
def test_upload_50_items_with_20_percent_loss(seed: int, gcs_timeout: float) -> None:
    """A GCS resending faster than the vehicle's 1.5 s timeout drives recovery through
    wrong-seq re-requests; a slower one lets the vehicle's timeouts drive it."""
    vehicle, items = MissionProtocol(*VEHICLE), make_items(50)
    gcs = Uploader(items, timeout=gcs_timeout, max_restarts=2)
    stats = run(vehicle, gcs, lambda: gcs.result is not None, loss=0.2, seed=seed, max_time=300.0)
    assert gcs.result == mavlink2.MAV_MISSION_ACCEPTED
    assert vehicle.items == tuple(items)
    assert stats.dropped >= 10 and stats.elapsed < 300.0
    if gcs_timeout > vehicle.timeout_s:
        assert stats.timer_fires > 0
    uploads = [e for e in events(vehicle) if isinstance(e, MissionUploaded)]
    assert uploads == [MissionUploaded(tuple(items))]


def test_wrong_seq_is_ignored_and_expected_seq_rerequested() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(3)
    [req] = exchange(vehicle, [count(3)])
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 0)
    [req] = exchange(vehicle, [items[1].to_message(VEHICLE)], now=0.1)
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 0)
    [req] = exchange(vehicle, [items[0].to_message(VEHICLE)], now=0.2)
    assert req.seq == 1
    [req] = exchange(vehicle, [items[0].to_message(VEHICLE)], now=0.3)   # duplicate
    assert req.seq == 1
    exchange(vehicle, [items[1].to_message(VEHICLE)], now=0.4)
    [done] = exchange(vehicle, [items[2].to_message(VEHICLE)], now=0.5)
    assert (done.get_type(), done.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_ACCEPTED)
    assert (done.target_system, done.target_component) == GCS
    assert vehicle.items == tuple(items)


def test_timeout_rerequests_then_cancels() -> None:
    vehicle = MissionProtocol(*VEHICLE, timeout_s=1.5, max_retries=5)
    upload(vehicle, make_items(2))
    old = vehicle.items
    events(vehicle)
    exchange(vehicle, [count(3)])
    requests, times, final = 1, [], None
    for _ in range(20):                     # bounded: 1 + 5 retries + cancel
        timer = vehicle.get_timer()
        if timer is None:
            break
        vehicle.handle_timer(timer)
        for msg in Link(VEHICLE).carry(vehicle.messages_to_send(timer)):
            if msg.get_type() == "MISSION_REQUEST_INT":
                assert msg.seq == 0
                requests += 1
                times.append(timer)
            else:
                final = msg
    assert requests == 6
    assert times == pytest.approx([1.5, 3.0, 4.5, 6.0, 7.5])
    assert (final.get_type(), final.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_OPERATION_CANCELLED)
    [failed] = events(vehicle)
    assert isinstance(failed, TransferFailed)
    assert failed.result == mavlink2.MAV_MISSION_OPERATION_CANCELLED
    assert vehicle.items == old and not vehicle.busy


def test_retries_reset_on_progress() -> None:
    vehicle, items = MissionProtocol(*VEHICLE, timeout_s=1.0, max_retries=2), make_items(3)
    exchange(vehicle, [count(3)])
    vehicle.handle_timer(1.0)
    vehicle.handle_timer(2.0)               # two retries used on seq 0
    exchange(vehicle, [items[0].to_message(VEHICLE)], now=2.5)
    vehicle.handle_timer(3.5)
    vehicle.handle_timer(4.5)               # two retries on seq 1: still alive
    assert vehicle.busy
    [req] = Link(VEHICLE).carry(vehicle.messages_to_send(4.5))[-1:]
    assert req.seq == 1


def test_second_uploader_denied_first_completes() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(3)
    exchange(vehicle, [count(3)])
    [denied] = exchange(vehicle, [count(2)], now=0.1, src=OTHER_GCS)
    assert (denied.get_type(), denied.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_DENIED)
    assert (denied.target_system, denied.target_component) == OTHER_GCS
    [denied] = exchange(vehicle, [request_list()], now=0.1, src=OTHER_GCS)
    assert denied.type == mavlink2.MAV_MISSION_DENIED
    # an item from the other GCS does not disturb the transfer
    assert exchange(vehicle, [items[0].to_message(VEHICLE)], now=0.15, src=OTHER_GCS) == []
    for i, item in enumerate(items):
        replies = exchange(vehicle, [item.to_message(VEHICLE)], now=0.2 + i / 10)
    assert replies[0].type == mavlink2.MAV_MISSION_ACCEPTED
    assert vehicle.items == tuple(items)


def test_count_zero_clears_and_acks() -> None:
    vehicle = MissionProtocol(*VEHICLE)
    upload(vehicle, make_items(4))
    events(vehicle)
    [reply] = exchange(vehicle, [count(0)])
    assert (reply.get_type(), reply.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_ACCEPTED)
    assert vehicle.items == () and not vehicle.busy
    assert events(vehicle) == [MissionCleared()]


@pytest.mark.parametrize("capacity, n, result", [
    (1024, 65535, mavlink2.MAV_MISSION_NO_SPACE),
    (10, 11, mavlink2.MAV_MISSION_NO_SPACE),
])
def test_count_above_capacity_refused(capacity: int, n: int, result: int) -> None:
    vehicle = MissionProtocol(*VEHICLE, capacity=capacity)
    [reply] = exchange(vehicle, [count(n)])
    assert (reply.get_type(), reply.type) == ("MISSION_ACK", result)
    assert not vehicle.busy


def test_count_at_capacity_accepted() -> None:
    vehicle = MissionProtocol(*VEHICLE, capacity=10)
    [reply] = exchange(vehicle, [count(10)])
    assert reply.get_type() == "MISSION_REQUEST_INT"


def test_capacity_must_fit_uint16() -> None:
    with pytest.raises(ValueError):
        MissionProtocol(*VEHICLE, capacity=65535)


def test_lost_final_ack_is_repeated_for_duplicate_last_item() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(2)
    exchange(vehicle, [count(2)])
    exchange(vehicle, [items[0].to_message(VEHICLE)])
    exchange(vehicle, [items[1].to_message(VEHICLE)])       # ACK "lost": not looked at
    [again] = exchange(vehicle, [items[1].to_message(VEHICLE)], now=1.0)
    assert (again.get_type(), again.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_ACCEPTED)
    assert [type(e) for e in events(vehicle)] == [MissionUploaded]


def _quiet_for(vehicle: MissionProtocol, start: float, seconds: float) -> list:
    """Run the fake clock (timer fired whenever due) and return all the vehicle sent."""
    sent, now = [], start
    while now < start + seconds:
        timer = vehicle.get_timer()
        if timer is not None and now >= timer:
            vehicle.handle_timer(now)
        sent += Link(VEHICLE).carry(vehicle.messages_to_send(now))
        now += DT
    return sent


def test_back_to_back_uploads_nothing_sent_after_each_ack() -> None:
    """The vehicle's half of the MAVSDK back-to-back uploads (tests/test_mavsdk.py): after
    the final ACK it sends nothing unasked (no request retransmit, no second ACK, no
    MISSION_COUNT) however long the clock runs, which a GCS could take for a new
    transfer; a lost ACK is repeated once per duplicate last item; a late duplicate of the
    previous upload's last item during the next upload is not acked (it re-requests)."""
    vehicle, items = MissionProtocol(*VEHICLE, timeout_s=1.5), make_items(3)
    # first upload, lossless: exactly the requests and one ACK, then silence
    replies = exchange(vehicle, [count(3)])
    for i, item in enumerate(items):
        replies += exchange(vehicle, [item.to_message(VEHICLE)], now=0.1 * (i + 1))
    assert [(m.get_type(), m.type if m.get_type() == "MISSION_ACK" else m.seq) for m in replies] == [
        ("MISSION_REQUEST_INT", 0), ("MISSION_REQUEST_INT", 1), ("MISSION_REQUEST_INT", 2),
        ("MISSION_ACK", mavlink2.MAV_MISSION_ACCEPTED)]
    assert vehicle.get_timer() is None
    assert _quiet_for(vehicle, 0.3, 10 * vehicle.timeout_s) == []
    # second upload at once, its ACK lost: the GCS resends the last item, acked again, once
    second = make_items(2)
    now = 20.0
    exchange(vehicle, [count(2)], now=now)
    exchange(vehicle, [second[0].to_message(VEHICLE)], now=now)
    exchange(vehicle, [second[1].to_message(VEHICLE)], now=now)      # its ACK "lost"
    [again] = exchange(vehicle, [second[1].to_message(VEHICLE)], now=now + 1.0)
    assert (again.get_type(), again.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_ACCEPTED)
    assert _quiet_for(vehicle, now + 1.0, 10 * vehicle.timeout_s) == []
    # third upload; the second's last item arriving late in it is a wrong seq, not acked
    now = 40.0
    [req] = exchange(vehicle, [count(3)], now=now)
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 0)
    [req] = exchange(vehicle, [second[1].to_message(VEHICLE)], now=now + 0.05)
    assert (req.get_type(), req.seq) == ("MISSION_REQUEST_INT", 0)
    for i, item in enumerate(items):
        replies = exchange(vehicle, [item.to_message(VEHICLE)], now=now + 0.1 * (i + 1))
    assert [(m.get_type(), m.type) for m in replies] == [("MISSION_ACK", mavlink2.MAV_MISSION_ACCEPTED)]
    assert _quiet_for(vehicle, now + 0.3, 10 * vehicle.timeout_s) == []
    assert vehicle.items == tuple(items)
    assert [type(e) for e in events(vehicle)] == [MissionUploaded] * 3


def test_gcs_cancel_keeps_old_mission() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(3)
    upload(vehicle, items[:2])
    events(vehicle)
    exchange(vehicle, [count(3), items[0].to_message(VEHICLE)])
    assert exchange(vehicle, [ack(mavlink2.MAV_MISSION_OPERATION_CANCELLED)]) == []
    [failed] = events(vehicle)
    assert isinstance(failed, TransferFailed) and not vehicle.busy
    assert vehicle.items == tuple(items[:2])


def test_legacy_mission_item_accepted() -> None:
    vehicle = MissionProtocol(*VEHICLE)
    exchange(vehicle, [count(1)])
    legacy = mavlink2.MAVLink_mission_item_message(
        *VEHICLE, 0, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_CMD_NAV_WAYPOINT,
        0, 1, 0.0, 2.0, 0.0, 0.0, 47.397742, 8.545594, 30.0)
    [reply] = exchange(vehicle, [legacy])
    assert reply.type == mavlink2.MAV_MISSION_ACCEPTED
    [item] = vehicle.items
    # float32 on the wire: about 1e-6 deg of resolution at these magnitudes
    assert abs(item.x - 473977420) < 50 and abs(item.y - 85455940) < 50
    assert item.z == 30.0


def test_not_addressed_to_us_ignored() -> None:
    vehicle = MissionProtocol(*VEHICLE)
    assert exchange(vehicle, [count(3, target=(7, 1))]) == []
    assert exchange(vehicle, [count(3, target=(1, 42))]) == []
    assert not vehicle.busy


# --- validation -------------------------------------------------------------------------

def _item(**changes) -> MissionItem:
    base = dict(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                command=mavlink2.MAV_CMD_NAV_WAYPOINT, current=0, autocontinue=1,
                param1=0.0, param2=1.0, param3=0.0, param4=math.nan,
                x=473977420, y=85455940, z=25.0)
    return MissionItem(**{**base, **changes})


@pytest.mark.parametrize("changes, result", [
    ({}, mavlink2.MAV_MISSION_ACCEPTED),                                       # NaN yaw allowed
    ({"frame": mavlink2.MAV_FRAME_GLOBAL}, mavlink2.MAV_MISSION_ACCEPTED),
    ({"command": mavlink2.MAV_CMD_NAV_LOITER_UNLIM}, mavlink2.MAV_MISSION_UNSUPPORTED),
    ({"frame": mavlink2.MAV_FRAME_MISSION}, mavlink2.MAV_MISSION_UNSUPPORTED_FRAME),
    ({"frame": mavlink2.MAV_FRAME_LOCAL_NED}, mavlink2.MAV_MISSION_UNSUPPORTED_FRAME),
    ({"param1": math.nan}, mavlink2.MAV_MISSION_ACCEPTED),                     # NaN: the default
    ({"param1": -1.0}, mavlink2.MAV_MISSION_INVALID_PARAM1),
    ({"command": mavlink2.MAV_CMD_NAV_TAKEOFF, "param1": math.nan, "param2": math.nan,
      "param3": math.nan}, mavlink2.MAV_MISSION_ACCEPTED),                    # as MAVSDK sends it
    ({"command": mavlink2.MAV_CMD_NAV_LAND, "param1": math.nan, "param2": math.nan},
     mavlink2.MAV_MISSION_ACCEPTED),
    ({"command": mavlink2.MAV_CMD_NAV_DELAY, "frame": mavlink2.MAV_FRAME_MISSION, "param1": 3.0,
      "param2": -1.0, "param3": -1.0, "param4": -1.0}, mavlink2.MAV_MISSION_ACCEPTED),
    ({"command": mavlink2.MAV_CMD_NAV_DELAY, "frame": mavlink2.MAV_FRAME_MISSION,
      "param1": math.nan}, mavlink2.MAV_MISSION_INVALID_PARAM1),              # no default
    ({"param2": math.inf}, mavlink2.MAV_MISSION_INVALID_PARAM2),
    ({"x": 910000000}, mavlink2.MAV_MISSION_INVALID_PARAM5_X),
    ({"y": -1810000000}, mavlink2.MAV_MISSION_INVALID_PARAM6_Y),
    ({"z": math.nan}, mavlink2.MAV_MISSION_INVALID_PARAM7),
    ({"command": mavlink2.MAV_CMD_DO_CHANGE_SPEED, "frame": mavlink2.MAV_FRAME_MISSION,
      "param1": 1.0, "param2": 5.0, "param3": -1.0, "param4": 0.0}, mavlink2.MAV_MISSION_ACCEPTED),
    ({"command": mavlink2.MAV_CMD_DO_CHANGE_SPEED, "frame": mavlink2.MAV_FRAME_MISSION,
      "param1": 1.0, "param2": math.nan}, mavlink2.MAV_MISSION_INVALID_PARAM2),
    ({"command": mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, "frame": mavlink2.MAV_FRAME_MISSION,
      "z": math.nan}, mavlink2.MAV_MISSION_ACCEPTED),                         # params empty
])
def test_default_validator(changes: dict, result: int) -> None:
    assert validate_item(_item(**changes)) == result


def test_rejected_item_ends_upload_with_its_result() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(3)
    upload(vehicle, items[:1])
    events(vehicle)
    bad = _item(seq=1, command=mavlink2.MAV_CMD_NAV_LOITER_UNLIM)
    exchange(vehicle, [count(3), items[0].to_message(VEHICLE)])
    [reply] = exchange(vehicle, [bad.to_message(VEHICLE)])
    assert (reply.get_type(), reply.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_UNSUPPORTED)
    [failed] = events(vehicle)
    assert failed == TransferFailed("mission item 1 rejected", mavlink2.MAV_MISSION_UNSUPPORTED)
    assert vehicle.items == tuple(items[:1]) and not vehicle.busy


def test_custom_validator() -> None:
    only_takeoff = lambda item: (mavlink2.MAV_MISSION_ACCEPTED
                                 if item.command == mavlink2.MAV_CMD_NAV_TAKEOFF
                                 else mavlink2.MAV_MISSION_UNSUPPORTED)
    vehicle, items = MissionProtocol(*VEHICLE, validator=only_takeoff), make_items(2)
    exchange(vehicle, [count(2), items[0].to_message(VEHICLE)])
    [reply] = exchange(vehicle, [items[1].to_message(VEHICLE)])
    assert reply.type == mavlink2.MAV_MISSION_UNSUPPORTED


# --- download -----------------------------------------------------------------------------

@pytest.mark.parametrize("loss, seed", [(0.0, 0), (0.2, 7), (0.2, 8)])
def test_download_round_trip(loss: float, seed: int) -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(50)
    upload(vehicle, items)
    gcs = Downloader()
    run(vehicle, gcs, lambda: gcs.done, loss=loss, seed=seed, max_time=200.0)
    assert [gcs.items[s] for s in range(gcs.count)] == items
    for _ in range(400):                    # bounded: the vehicle ends the download
        if not vehicle.busy:
            break
        vehicle.handle_timer(vehicle.get_timer())
        vehicle.messages_to_send(0.0)
    assert not vehicle.busy
    assert [type(e) for e in events(vehicle)] == [MissionUploaded]   # no failure


def test_download_of_empty_mission() -> None:
    vehicle = MissionProtocol(*VEHICLE)
    [reply] = exchange(vehicle, [request_list()])
    assert (reply.get_type(), reply.count) == ("MISSION_COUNT", 0)
    assert not vehicle.busy


def test_download_answers_legacy_request_with_item_int_and_bad_seq() -> None:
    vehicle, items = MissionProtocol(*VEHICLE), make_items(3)
    upload(vehicle, items)
    exchange(vehicle, [request_list()])
    [reply] = exchange(vehicle, [mavlink2.MAVLink_mission_request_message(*VEHICLE, 2, 0)])
    assert reply.get_type() == "MISSION_ITEM_INT"
    assert MissionItem.from_message(reply) == items[2]
    [reply] = exchange(vehicle, [mavlink2.MAVLink_mission_request_int_message(*VEHICLE, 3, 0)])
    assert (reply.get_type(), reply.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_INVALID_SEQUENCE)


def test_download_count_resent_then_cancelled() -> None:
    vehicle = MissionProtocol(*VEHICLE, timeout_s=1.5, max_retries=2)
    upload(vehicle, make_items(3))
    events(vehicle)
    exchange(vehicle, [request_list()])          # MISSION_COUNT "lost"
    kinds = []
    for _ in range(10):
        timer = vehicle.get_timer()
        if timer is None:
            break
        vehicle.handle_timer(timer)
        kinds += [m.get_type() for m in Link(VEHICLE).carry(vehicle.messages_to_send(timer))]
    assert kinds == ["MISSION_COUNT", "MISSION_COUNT", "MISSION_ACK"]
    assert isinstance(events(vehicle)[0], TransferFailed)


# --- other mission types, clear, set current ------------------------------------------------

@pytest.mark.parametrize("mission_type", [mavlink2.MAV_MISSION_TYPE_FENCE, mavlink2.MAV_MISSION_TYPE_RALLY])
def test_fence_and_rally_unsupported(mission_type: int) -> None:
    vehicle = MissionProtocol(*VEHICLE)
    for msg in (count(3, mission_type), request_list(mission_type),
                mavlink2.MAVLink_mission_clear_all_message(*VEHICLE, mission_type)):
        [reply] = exchange(vehicle, [msg])
        assert (reply.get_type(), reply.type) == ("MISSION_ACK", mavlink2.MAV_MISSION_UNSUPPORTED)
        assert reply.mission_type == mission_type
    assert not vehicle.busy


@pytest.mark.parametrize("mission_type", [mavlink2.MAV_MISSION_TYPE_MISSION, mavlink2.MAV_MISSION_TYPE_ALL])
def test_clear_all(mission_type: int) -> None:
    vehicle = MissionProtocol(*VEHICLE)
    upload(vehicle, make_items(3))
    events(vehicle)
    [reply] = exchange(vehicle, [mavlink2.MAVLink_mission_clear_all_message(*VEHICLE, mission_type)])
    assert (reply.type, reply.mission_type) == (mavlink2.MAV_MISSION_ACCEPTED, mission_type)
    assert vehicle.items == () and events(vehicle) == [MissionCleared()]


def test_clear_all_denied_during_other_transfer() -> None:
    vehicle = MissionProtocol(*VEHICLE)
    exchange(vehicle, [count(3)])
    [reply] = exchange(vehicle, [mavlink2.MAVLink_mission_clear_all_message(*VEHICLE, 0)], src=OTHER_GCS)
    assert reply.type == mavlink2.MAV_MISSION_DENIED and vehicle.busy


def test_set_current() -> None:
    vehicle = MissionProtocol(*VEHICLE)
    upload(vehicle, make_items(3))
    events(vehicle)
    [cur] = exchange(vehicle, [mavlink2.MAVLink_mission_set_current_message(*VEHICLE, 2)])
    assert (cur.get_type(), cur.seq, cur.total) == ("MISSION_CURRENT", 2, 3)
    assert events(vehicle) == [CurrentChanged(2)] and vehicle.current == 2
    text, cur = exchange(vehicle, [mavlink2.MAVLink_mission_set_current_message(*VEHICLE, 7)])
    assert text.get_type() == "STATUSTEXT" and text.severity == mavlink2.MAV_SEVERITY_WARNING
    assert cur.seq == 2 and events(vehicle) == []
    assert vehicle.set_current(1)
    [cur] = Link(VEHICLE).carry(vehicle.messages_to_send(0.0))
    assert cur.seq == 1


def test_mission_current_when_empty() -> None:
    [cur] = Link(VEHICLE).carry([MissionProtocol(*VEHICLE).current_message()])
    assert (cur.seq, cur.total, cur.mission_state) == (0, 65535, mavlink2.MISSION_STATE_NO_MISSION)
