"""Ground side of the MAVLink mission protocol: upload, download, clear (sans-I/O).

``MissionClient`` takes messages and a time (``receive(msg, now)``, ``handle_timer(now)``
at ``get_timer()``) and gives messages (``messages_to_send(now)``) and events
(``next_event()``: Progress); ``done`` / ``result`` (an Outcome) at the end. One operation
per client. ``upload`` / ``download`` / ``clear`` drive one over a mavutil connection with
bounded waits.

Choices (the vehicle side is ``firmware_py/mavlink/mission.py``):
- Only MAV_MISSION_TYPE_MISSION. Messages count only from the target (system, and component
  unless it is 0) and addressed to us or broadcast.
- Upload: MISSION_COUNT; every MISSION_REQUEST_INT or legacy MISSION_REQUEST for a valid seq
  is answered with MISSION_ITEM_INT (a repeated request is answered again). On a deadline
  with no progress: COUNT again while nothing was requested (never later: a second COUNT
  restarts the vehicle's upload), else the last item sent again (the vehicle re-requests
  what it wants at once, and a lost final ACK is re-sent for a duplicate last item). An
  ACCEPTED ack counts only once the last item was sent (an older transfer's ack does not).
  An error ack ends it with a readable reason: "vehicle refused item 3:
  MAV_MISSION_INVALID_PARAM7".
- Download: MISSION_REQUEST_LIST until MISSION_COUNT, then MISSION_REQUEST_INT per item in
  order (resent on each deadline), MISSION_ACK ACCEPTED after the last. A count of 0 is an
  empty mission (no ACK, as the vehicle expects none). Legacy MISSION_ITEM is accepted.
- Clear: MISSION_CLEAR_ALL until its MISSION_ACK.
- A deadline is ``timeout_s`` after the last progress; after ``max_retries`` resends without
  progress the operation fails (an engaged vehicle is told MAV_MISSION_OPERATION_CANCELLED).
"""
from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MISSION, ItemRejected, MissionItem

ACCEPTED = aftc.MAV_MISSION_ACCEPTED
CANCELLED = aftc.MAV_MISSION_OPERATION_CANCELLED
GCS = (255, aftc.MAV_COMP_ID_MISSIONPLANNER)
MISSION_MESSAGES = ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT",
                    "MISSION_ITEM_INT", "MISSION_ITEM"]
Target = tuple[int, int]


def result_name(code: int | None) -> str:
    """MAV_MISSION_RESULT as its enum name (the dialect's)."""
    if code is None:
        return "no answer"
    entry = aftc.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {code}"


@dataclass(frozen=True)
class Progress:
    operation: str
    done: int          # items sent (upload) or received (download)
    total: int


@dataclass(frozen=True)
class Outcome:
    operation: str                          # "upload", "download", "clear"
    ok: bool
    items: tuple[MissionItem, ...] = ()     # download: the mission; upload: what was accepted
    reason: str = ""                        # failure: one readable line
    result: int | None = None               # MAV_MISSION_RESULT received (or sent when we cancel)


class MissionClient:
    """One mission operation with one vehicle component, sans-I/O."""

    def __init__(self, operation: str, target: Target, now: float, *,
                 items: Sequence[MissionItem] = (), own: Target = GCS,
                 timeout_s: float = 1.5, max_retries: int = 5) -> None:
        if operation not in ("upload", "download", "clear"):
            raise ValueError(f"unknown mission operation {operation!r}")
        if not (timeout_s > 0 and max_retries >= 0):
            raise ValueError("timeout_s must be > 0 and max_retries >= 0")
        if operation == "upload" and len(items) > 65534:
            raise ValueError("a mission has at most 65534 items")
        self.operation, self.target, self.own = operation, target, own
        self.timeout_s, self.max_retries = timeout_s, max_retries
        # the vehicle stores items by position: make seq and type what it will request
        self.items = tuple(it if (it.seq, it.mission_type) == (k, MISSION)
                           else dataclasses.replace(it, seq=k, mission_type=MISSION)
                           for k, it in enumerate(items))
        self.result: Outcome | None = None
        self.sends = 0                          # messages sent, resends included
        self._deadline = now + timeout_s
        self._retries = 0
        self._out: list = []
        self._events: list[Progress] = []
        self._last_sent: int | None = None      # upload: seq of the item sent last
        self._max_sent = -1                     # upload: highest seq sent
        self._count: int | None = None          # download: the vehicle's count
        self._received: list[MissionItem] = []  # download
        self._send(self._opening())

    @classmethod
    def upload(cls, target: Target, items: Sequence[MissionItem], now: float, **kw) -> MissionClient:
        return cls("upload", target, now, items=items, **kw)

    @classmethod
    def download(cls, target: Target, now: float, **kw) -> MissionClient:
        return cls("download", target, now, **kw)

    @classmethod
    def clear(cls, target: Target, now: float, **kw) -> MissionClient:
        return cls("clear", target, now, **kw)

    # --- sans-I/O surface -------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.result is not None

    @property
    def progress(self) -> tuple[int, int]:
        if self.operation == "upload":
            return self._max_sent + 1, len(self.items)
        if self.operation == "download":
            return len(self._received), self._count or 0
        return 0, 0

    def messages_to_send(self, now: float) -> list:
        out, self._out = self._out, []
        return out

    def next_event(self) -> Progress | None:
        return self._events.pop(0) if self._events else None

    def get_timer(self) -> float | None:
        return None if self.done else self._deadline

    def receive(self, msg, now: float) -> None:
        if self.done or not self._ours(msg):
            return
        kind = msg.get_type()
        if self.operation == "upload":
            if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                self._on_request(msg, now)
            elif kind == "MISSION_ACK":
                self._on_upload_ack(msg)
        elif self.operation == "download":
            if kind == "MISSION_COUNT":
                self._on_count(msg, now)
            elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
                self._on_item(msg, now)
            elif kind == "MISSION_ACK" and msg.type != ACCEPTED:
                self._finish(False, f"vehicle {self.target[0]} refused the download: "
                                    f"{result_name(msg.type)}", msg.type)
        elif kind == "MISSION_ACK":
            if msg.type == ACCEPTED:
                self._finish(True)
            else:
                self._finish(False, f"vehicle {self.target[0]} refused to clear the mission: "
                                    f"{result_name(msg.type)}", msg.type)

    def handle_timer(self, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self._retries >= self.max_retries:
            self._give_up(now)
            return
        self._retries += 1
        self._deadline = now + self.timeout_s
        if self.operation == "upload" and self._last_sent is not None:
            self._send(self.items[self._last_sent].to_message(self.target))
        elif self.operation == "download" and self._count is not None:
            self._send(self._request(len(self._received)))
        else:
            self._send(self._opening())

    # --- handlers ---------------------------------------------------------------------------
    def _ours(self, msg) -> bool:
        if msg.get_srcSystem() != self.target[0]:
            return False
        if self.target[1] != 0 and msg.get_srcComponent() != self.target[1]:
            return False
        if getattr(msg, "target_system", 0) not in (0, self.own[0]):
            return False
        if getattr(msg, "target_component", 0) not in (0, self.own[1]):
            return False
        return getattr(msg, "mission_type", MISSION) == MISSION

    def _on_request(self, msg, now: float) -> None:
        n = len(self.items)
        if not 0 <= msg.seq < n:
            self._send(self._ack(CANCELLED))
            self._finish(False, f"vehicle {self.target[0]} requested item {msg.seq} of a "
                                f"{n}-item mission", CANCELLED)
            return
        self._send(self.items[msg.seq].to_message(self.target))
        self._last_sent = msg.seq
        if msg.seq > self._max_sent:
            self._max_sent = msg.seq
            self._progress(now)

    def _on_upload_ack(self, msg) -> None:
        n = len(self.items)
        if msg.type == ACCEPTED:
            if n == 0 or self._max_sent == n - 1:   # else an older transfer's ack
                self._finish(True, items=self.items)
            return
        v = f"vehicle {self.target[0]}"
        if self._last_sent is None:
            reason = f"{v} refused the mission of {n} items: {result_name(msg.type)}"
        elif msg.type == CANCELLED:
            reason = f"{v} cancelled the upload after item {self._max_sent} of {n}: {result_name(msg.type)}"
        else:
            reason = f"{v} refused item {self._last_sent}: {result_name(msg.type)}"
        self._finish(False, reason, msg.type)

    def _on_count(self, msg, now: float) -> None:
        if self._count is not None and (msg.count == self._count or self._received):
            if not self._received:                # a repeated COUNT: our request may be lost
                self._send(self._request(0))
            return
        self._count = msg.count
        self._received = []
        if msg.count == 0:
            self._finish(True)
            return
        self._send(self._request(0))
        self._progress(now)

    def _on_item(self, msg, now: float) -> None:
        if self._count is None or msg.seq != len(self._received):
            return                                  # a duplicate, or before the count
        try:
            item = MissionItem.from_message(msg)
        except ItemRejected as e:
            self._send(self._ack(e.result))
            self._finish(False, f"vehicle {self.target[0]} sent item {msg.seq} that cannot be "
                                f"represented: {result_name(e.result)}", e.result)
            return
        self._received.append(item)
        self._progress(now)
        if len(self._received) == self._count:
            self._send(self._ack(ACCEPTED))
            self._finish(True, items=tuple(self._received))
        else:
            self._send(self._request(len(self._received)))

    # --- helpers ----------------------------------------------------------------------------
    def _opening(self):
        t = self.target
        if self.operation == "upload":
            return aftc.MAVLink_mission_count_message(t[0], t[1], len(self.items), MISSION)
        if self.operation == "download":
            return aftc.MAVLink_mission_request_list_message(t[0], t[1], MISSION)
        return aftc.MAVLink_mission_clear_all_message(t[0], t[1], MISSION)

    def _request(self, seq: int):
        return aftc.MAVLink_mission_request_int_message(self.target[0], self.target[1], seq, MISSION)

    def _ack(self, result: int):
        return aftc.MAVLink_mission_ack_message(self.target[0], self.target[1], result, MISSION)

    def _send(self, msg) -> None:
        self.sends += 1
        self._out.append(msg)

    def _progress(self, now: float) -> None:
        self._retries, self._deadline = 0, now + self.timeout_s
        done, total = self.progress
        self._events.append(Progress(self.operation, done, total))

    def _give_up(self, now: float) -> None:
        v = f"vehicle {self.target[0]}"
        span = f"{self._retries + 1} tries, {self.timeout_s:g} s apart"
        if self.operation == "upload":
            if self._last_sent is None:
                reason = f"no answer from {v} to MISSION_COUNT ({span})"
            else:
                reason = (f"upload stalled: {v} requested nothing after item {self._last_sent} "
                          f"of {len(self.items)} ({span})")
        elif self.operation == "download":
            if self._count is None:
                reason = f"no answer from {v} to MISSION_REQUEST_LIST ({span})"
            else:
                reason = (f"download stalled: {v} did not send item {len(self._received)} "
                          f"of {self._count} ({span})")
        else:
            reason = f"no answer from {v} to MISSION_CLEAR_ALL ({span})"
        engaged = self._last_sent is not None or self._count is not None
        if engaged:            # free the vehicle's side of the transfer now, not at its timeout
            self._send(self._ack(CANCELLED))
        self._finish(False, reason, CANCELLED if engaged else None)

    def _finish(self, ok: bool, reason: str = "", result: int | None = None,
                items: tuple[MissionItem, ...] = ()) -> None:
        self.result = Outcome(self.operation, ok, items, reason, ACCEPTED if ok else result)


# --- blocking drivers over a pymavlink mavutil connection -------------------------------------

def run_client(conn, client: MissionClient, *, timeout: float,
               on_event: Callable[[Progress], None] | None = None) -> Outcome:
    """Pump a client over conn until it is done or `timeout` s passed (a backstop: the client
    fails on its own once the vehicle stops answering). Waits are at most 0.25 s."""
    deadline = time.monotonic() + timeout
    while True:
        now = time.monotonic()
        for msg in client.messages_to_send(now):
            conn.mav.send(msg)
        while (event := client.next_event()) is not None:
            if on_event is not None:
                on_event(event)
        if client.done:
            return client.result
        if now >= deadline:
            done, total = client.progress
            return Outcome(client.operation, False,
                           reason=f"mission {client.operation} did not finish within {timeout:g} s "
                                  f"({done} of {total} items)")
        timer = client.get_timer()
        wait = min(0.25, deadline - now, (timer - now) if timer is not None else 0.25)
        # mavutil's recv_match returns before reading anything when its timeout is ~0
        msg = conn.recv_match(type=MISSION_MESSAGES, blocking=True, timeout=max(wait, 0.005))
        now = time.monotonic()
        if msg is not None:
            client.receive(msg, now)
        client.handle_timer(now)


def _own(conn) -> Target:
    return (conn.mav.srcSystem, conn.mav.srcComponent)


def _drive(conn, operation: str, target: Target, items: Sequence[MissionItem], timeout: float,
           item_timeout: float, retries: int, on_event) -> Outcome:
    client = MissionClient(operation, target, time.monotonic(), items=items, own=_own(conn),
                           timeout_s=item_timeout, max_retries=retries)
    return run_client(conn, client, timeout=timeout, on_event=on_event)


def upload(conn, items: Sequence[MissionItem], target_system: int, target_component: int = 1, *,
           timeout: float = 60.0, item_timeout: float = 1.5, retries: int = 5,
           on_event: Callable[[Progress], None] | None = None) -> Outcome:
    """Upload items to the vehicle; the Outcome says whether it accepted them and why not."""
    return _drive(conn, "upload", (target_system, target_component), items, timeout,
                  item_timeout, retries, on_event)


def download(conn, target_system: int, target_component: int = 1, *, timeout: float = 60.0,
             item_timeout: float = 1.5, retries: int = 5,
             on_event: Callable[[Progress], None] | None = None) -> Outcome:
    """The vehicle's mission (Outcome.items)."""
    return _drive(conn, "download", (target_system, target_component), (), timeout,
                  item_timeout, retries, on_event)


def clear(conn, target_system: int, target_component: int = 1, *, timeout: float = 30.0,
          item_timeout: float = 1.5, retries: int = 5) -> Outcome:
    return _drive(conn, "clear", (target_system, target_component), (), timeout,
                  item_timeout, retries, None)


def wait_heartbeat(conn, target_system: int, timeout: float):
    """The target system's next HEARTBEAT (any vehicle component; not a GCS's), or None.

    On a udpin connection this is also what tells mavutil where to send."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 0.25))
        if m is not None and m.get_srcSystem() == target_system and m.type != aftc.MAV_TYPE_GCS:
            return m
    return None


def request_home(conn, target_system: int, target_component: int = 1, *,
                 timeout: float = 3.0) -> Home | None:
    """The vehicle's home (HOME_POSITION, asked with MAV_CMD_REQUEST_MESSAGE every 0.5 s), or None."""
    deadline = time.monotonic() + timeout
    confirmation = 0
    while (left := deadline - time.monotonic()) > 0:
        conn.mav.command_long_send(target_system, target_component, aftc.MAV_CMD_REQUEST_MESSAGE,
                                   min(confirmation, 255), aftc.MAVLINK_MSG_ID_HOME_POSITION,
                                   0, 0, 0, 0, 0, 0)
        confirmation += 1
        resend = time.monotonic() + min(left, 0.5)
        while (wait := resend - time.monotonic()) > 0:
            m = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=max(wait, 0.005))
            if m is not None and m.get_srcSystem() == target_system:
                lat, lon, alt = m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1e3
                if math.isfinite(alt):
                    try:
                        return Home(lat, lon, alt)
                    except ValueError:
                        return None
    return None
