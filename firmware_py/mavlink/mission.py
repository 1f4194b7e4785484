"""Vehicle side of the MAVLink mission protocol (upload, download, clear, set current).

Sans-I/O: ``receive(msg, now)``, ``handle_timer(now)`` at ``get_timer()``, then drain
``messages_to_send(now)`` and ``next_event()``.

Choices where the spec allows several:
- Only MAV_MISSION_TYPE_MISSION is stored. MISSION_COUNT, MISSION_REQUEST_LIST and
  MISSION_CLEAR_ALL for FENCE or RALLY are answered MISSION_ACK MAV_MISSION_UNSUPPORTED
  (carrying the request's mission_type); CLEAR_ALL of MAV_MISSION_TYPE_ALL clears the
  mission and is ACCEPTED. Items / requests / acks of other types are ignored.
- One transfer (upload or download) at a time. COUNT, REQUEST_LIST or CLEAR_ALL from
  another sender meanwhile get MAV_MISSION_DENIED; from the transfer partner they
  restart (a GCS that lost track can simply begin again).
- Upload: an item with the wrong seq is ignored and the expected seq re-requested at
  once, without pushing back the deadline (a GCS stuck sending wrong items still times
  out). At the deadline the request is repeated up to ``max_retries`` times, then
  MISSION_ACK MAV_MISSION_OPERATION_CANCELLED (what ArduPilot sends) and TransferFailed.
  A validator rejection ends the upload with its result code. The stored mission is
  replaced only once the last item arrived, so a failed upload keeps the old one. If
  the final ACK is lost the GCS resends the last item: that duplicate, from the same
  partner while idle, is acked ACCEPTED again.
- Download: MISSION_REQUEST_INT / MISSION_REQUEST for a valid seq is answered with
  MISSION_ITEM_INT even outside a download (stateless: changes nothing and lets a GCS
  recover); an out-of-range seq gets ACK MAV_MISSION_INVALID_SEQUENCE. An empty mission
  is MISSION_COUNT 0 with no ACK awaited. At the deadline MISSION_COUNT is resent if no
  item was requested yet (it was probably lost); once every item was sent, a missing
  final ACK ends the download quietly (assumed lost); otherwise after ``max_retries``
  deadlines: ACK OPERATION_CANCELLED and TransferFailed.
- After an upload the current item is 0 (implied by MissionUploaded, no CurrentChanged).
- Legacy MISSION_ITEM (float x/y) is accepted in an upload: global frames to degE7,
  MAV_FRAME_MISSION rounded as is, other (local) frames metres * 1e4 as the
  MISSION_ITEM_INT field definition says. Replies always use MISSION_ITEM_INT.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink2

from .wire import Message, Sender, addressed_to, sender_of, statustext

MISSION = mavlink2.MAV_MISSION_TYPE_MISSION
ACCEPTED = mavlink2.MAV_MISSION_ACCEPTED
UINT16_MAX = 65535
INT32_MAX = 2 ** 31 - 1

_GLOBAL = frozenset({
    mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
})
_GLOBAL_ANY = _GLOBAL | {mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}


class ItemRejected(Exception):
    """An item that cannot be stored; result is the MAV_MISSION_RESULT to ack."""

    def __init__(self, result: int) -> None:
        super().__init__(result)
        self.result = result


def _legacy_xy(value: float, frame: int, invalid: int) -> int:
    """MISSION_ITEM float x/y as the MISSION_ITEM_INT integer."""
    if frame in _GLOBAL_ANY:
        scaled = value * 1e7
    elif frame == mavlink2.MAV_FRAME_MISSION:
        scaled = value
    else:
        scaled = value * 1e4
    if not math.isfinite(scaled) or abs(scaled) > INT32_MAX:
        raise ItemRejected(invalid)
    return round(scaled)


@dataclass(frozen=True)
class MissionItem:
    """One stored mission item, as carried by MISSION_ITEM_INT."""
    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    @classmethod
    def from_message(cls, msg: Message) -> MissionItem:
        """From MISSION_ITEM_INT or legacy MISSION_ITEM (ItemRejected if its x/y cannot be converted)."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            x = _legacy_xy(x, msg.frame, mavlink2.MAV_MISSION_INVALID_PARAM5_X)
            y = _legacy_xy(y, msg.frame, mavlink2.MAV_MISSION_INVALID_PARAM6_Y)
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                   msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z,
                   msg.mission_type)

    def to_message(self, target: Sender) -> Message:
        return mavlink2.MAVLink_mission_item_int_message(
            target[0], target[1], self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type)


Validator = Callable[[MissionItem], int]   # MAV_MISSION_ACCEPTED or the MAV_MISSION_RESULT error


class _Rule(NamedTuple):
    frames: frozenset[int]
    minimum: dict[int, float]   # param index (1..4) -> its minimum when given (not NaN)
    positioned: bool            # x/y/z are a position: lat/lon range, finite altitude
    required: frozenset[int] = frozenset()   # params without a default: NaN refused


_FREE = -math.inf
# NaN is accepted in a param unless `required`: the spec lets "NaN ... indicate
# optional/default values" (MAVSDK sends NAV_TAKEOFF and NAV_LAND with params 1-4 all NaN);
# the minimum applies to a given value, and infinities are refused.
_RULES: dict[int, _Rule] = {
    mavlink2.MAV_CMD_NAV_WAYPOINT: _Rule(_GLOBAL, {1: 0.0, 2: 0.0, 3: _FREE}, True),
    mavlink2.MAV_CMD_NAV_TAKEOFF: _Rule(_GLOBAL, {1: _FREE, 3: _FREE}, True),
    mavlink2.MAV_CMD_NAV_LAND: _Rule(_GLOBAL, {1: _FREE, 2: _FREE}, True),
    mavlink2.MAV_CMD_NAV_LOITER_TIME: _Rule(_GLOBAL, {1: 0.0, 3: _FREE}, True),
    # NAV_DELAY (what MAVSDK sends for a loiter time): param1 s, params 2-4 time of day (-1: off)
    mavlink2.MAV_CMD_NAV_DELAY: _Rule(_GLOBAL | {mavlink2.MAV_FRAME_MISSION}, {1: 0.0}, False, frozenset({1})),
    mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH: _Rule(_GLOBAL | {mavlink2.MAV_FRAME_MISSION}, {}, False),
    mavlink2.MAV_CMD_DO_CHANGE_SPEED: _Rule(_GLOBAL | {mavlink2.MAV_FRAME_MISSION},
                                            {1: _FREE, 2: -2.0, 3: -2.0}, False, frozenset({2})),
}


def validate_item(item: MissionItem) -> int:
    """Default validator: the commands this autopilot flies, in the frames it understands."""
    rule = _RULES.get(item.command)
    if rule is None:
        return mavlink2.MAV_MISSION_UNSUPPORTED
    if item.frame not in rule.frames:
        return mavlink2.MAV_MISSION_UNSUPPORTED_FRAME
    for index, minimum in rule.minimum.items():
        value = item.params[index - 1]
        if math.isnan(value) and index not in rule.required:
            continue
        if not (math.isfinite(value) and value >= minimum):
            return getattr(mavlink2, f"MAV_MISSION_INVALID_PARAM{index}")
    if rule.positioned:
        if abs(item.x) > 90 * 10**7:
            return mavlink2.MAV_MISSION_INVALID_PARAM5_X
        if abs(item.y) > 180 * 10**7:
            return mavlink2.MAV_MISSION_INVALID_PARAM6_Y
        if not math.isfinite(item.z):
            return mavlink2.MAV_MISSION_INVALID_PARAM7
    return ACCEPTED


@dataclass(frozen=True)
class MissionUploaded:
    items: tuple[MissionItem, ...]


@dataclass(frozen=True)
class MissionCleared:
    pass


@dataclass(frozen=True)
class CurrentChanged:
    seq: int


@dataclass(frozen=True)
class TransferFailed:
    reason: str
    result: int      # MAV_MISSION_RESULT sent or received


MissionEvent = MissionUploaded | MissionCleared | CurrentChanged | TransferFailed


@dataclass
class _Upload:
    partner: Sender
    count: int
    deadline: float
    retries: int = 0
    items: list[MissionItem] = field(default_factory=list)


@dataclass
class _Download:
    partner: Sender
    count: int
    deadline: float
    retries: int = 0
    sent: set[int] = field(default_factory=set)


class MissionProtocol:
    """Vehicle-side mission manager for one autopilot component (sans-I/O)."""

    def __init__(self, sysid: int, compid: int, *, capacity: int = 1024,
                 timeout_s: float = 1.5, max_retries: int = 5,
                 validator: Validator = validate_item) -> None:
        if not 1 <= capacity < UINT16_MAX:   # UINT16_MAX means "no mission" in MISSION_CURRENT
            raise ValueError("capacity must be in 1..65534")
        self.sysid, self.compid = sysid, compid
        self.capacity, self.timeout_s, self.max_retries = capacity, timeout_s, max_retries
        self.validator = validator
        self._items: tuple[MissionItem, ...] = ()
        self._current = 0
        self._transfer: _Upload | _Download | None = None
        self._last_upload: tuple[Sender, int] | None = None   # to re-ack a duplicate last item
        self._out: list[Message] = []
        self._events: list[MissionEvent] = []

    # --- state for the autopilot -------------------------------------------------
    @property
    def items(self) -> tuple[MissionItem, ...]:
        return self._items

    @property
    def current(self) -> int:
        return self._current

    @property
    def busy(self) -> bool:
        return self._transfer is not None

    # (mission_state, mission_mode) for MISSION_CURRENT; the autopilot knows them, the
    # protocol does not (left at 0, "not reported", when nobody tells it).
    state_of: Callable[[], tuple[int, int]] | None = None

    def set_current(self, seq: int) -> bool:
        """The autopilot moved on to item seq: announce it (MISSION_CURRENT)."""
        if not 0 <= seq < len(self._items):
            return False
        self._current = seq
        self._out.append(self.current_message())
        return True

    def current_message(self) -> Message:
        """MISSION_CURRENT, also for the shell's 1 Hz stream."""
        if not self._items:
            return mavlink2.MAVLink_mission_current_message(
                0, UINT16_MAX, mavlink2.MISSION_STATE_NO_MISSION)
        state, mode = self.state_of() if self.state_of is not None else (0, 0)
        return mavlink2.MAVLink_mission_current_message(self._current, len(self._items), state, mode)

    # --- sans-I/O surface -------------------------------------------------------
    def receive(self, msg: Message, now: float) -> None:
        if not addressed_to(msg, self.sysid, self.compid):
            return
        handler = self._HANDLERS.get(msg.get_type())
        if handler is not None:
            handler(self, msg, sender_of(msg), now)

    def messages_to_send(self, now: float) -> list[Message]:
        out, self._out = self._out, []
        return out

    def next_event(self) -> MissionEvent | None:
        return self._events.pop(0) if self._events else None

    def get_timer(self) -> float | None:
        return self._transfer.deadline if self._transfer else None

    def handle_timer(self, now: float) -> None:
        t = self._transfer
        if t is None or now < t.deadline:
            return
        if isinstance(t, _Download) and len(t.sent) == t.count:
            self._transfer = None          # everything was sent: the final ACK was lost
            return
        if t.retries >= self.max_retries:
            kind = "upload" if isinstance(t, _Upload) else "download"
            self._ack(t.partner, mavlink2.MAV_MISSION_OPERATION_CANCELLED)
            self._fail(f"mission {kind} timed out", mavlink2.MAV_MISSION_OPERATION_CANCELLED)
            return
        t.retries += 1
        t.deadline = now + self.timeout_s
        if isinstance(t, _Upload):
            self._request(t)
        elif not t.sent:
            self._send_count(t.partner)

    # --- message handlers ---------------------------------------------------------
    def _on_count(self, msg: Message, sender: Sender, now: float) -> None:
        if not self._may_start(sender, msg.mission_type):
            return
        if msg.count == 0:
            self._clear()
            self._ack(sender, ACCEPTED)
        elif msg.count > self.capacity:
            self._ack(sender, mavlink2.MAV_MISSION_NO_SPACE)
        else:
            self._transfer = _Upload(sender, msg.count, now + self.timeout_s)
            self._request(self._transfer)

    def _on_item(self, msg: Message, sender: Sender, now: float) -> None:
        if msg.mission_type != MISSION:
            return
        t = self._transfer
        if not (isinstance(t, _Upload) and t.partner == sender):
            if t is None and self._last_upload == (sender, msg.seq + 1):
                self._ack(sender, ACCEPTED)          # our final ACK was lost
            return
        if msg.seq != len(t.items):
            self._request(t)                          # ignore it, ask again for the right one
            return
        try:
            item = MissionItem.from_message(msg)
            result = self.validator(item)
        except ItemRejected as reject:
            result = reject.result
        if result != ACCEPTED:
            self._ack(sender, result)
            self._fail(f"mission item {msg.seq} rejected", result)
            return
        t.items.append(item)
        if len(t.items) < t.count:
            t.retries, t.deadline = 0, now + self.timeout_s
            self._request(t)
            return
        self._transfer = None
        self._items, self._current = tuple(t.items), 0
        self._last_upload = (sender, t.count)
        self._ack(sender, ACCEPTED)
        self._events.append(MissionUploaded(self._items))

    def _on_request_list(self, msg: Message, sender: Sender, now: float) -> None:
        if not self._may_start(sender, msg.mission_type):
            return
        self._send_count(sender)
        if self._items:
            self._transfer = _Download(sender, len(self._items), now + self.timeout_s)

    def _on_request(self, msg: Message, sender: Sender, now: float) -> None:
        if msg.mission_type != MISSION:
            return
        t = self._transfer
        ours = isinstance(t, _Download) and t.partner == sender
        if not 0 <= msg.seq < len(self._items):
            self._ack(sender, mavlink2.MAV_MISSION_INVALID_SEQUENCE)
            if ours:
                self._fail(f"mission download: no item {msg.seq}", mavlink2.MAV_MISSION_INVALID_SEQUENCE)
            return
        self._out.append(self._items[msg.seq].to_message(sender))
        if ours:
            t.sent.add(msg.seq)
            t.retries, t.deadline = 0, now + self.timeout_s

    def _on_ack(self, msg: Message, sender: Sender, now: float) -> None:
        t = self._transfer
        if t is None or t.partner != sender or msg.mission_type != MISSION:
            return
        if isinstance(t, _Download) and msg.type == ACCEPTED:
            self._transfer = None
            return
        kind = "upload" if isinstance(t, _Upload) else "download"
        self._fail(f"mission {kind} ended by GCS", msg.type)

    def _on_clear_all(self, msg: Message, sender: Sender, now: float) -> None:
        if self._may_start(sender, msg.mission_type, accept_all=True):
            self._clear()
            self._ack(sender, ACCEPTED, msg.mission_type)

    def _on_set_current(self, msg: Message, sender: Sender, now: float) -> None:
        if 0 <= msg.seq < len(self._items):
            self._current = msg.seq
            self._events.append(CurrentChanged(msg.seq))
        else:
            self._out.extend(statustext(f"MISSION_SET_CURRENT: no item {msg.seq}"))
        self._out.append(self.current_message())   # the spec: emit whether or not it changed

    _HANDLERS: dict[str, Callable[[MissionProtocol, Message, Sender, float], None]] = {
        "MISSION_COUNT": _on_count,
        "MISSION_ITEM_INT": _on_item,
        "MISSION_ITEM": _on_item,
        "MISSION_REQUEST_LIST": _on_request_list,
        "MISSION_REQUEST_INT": _on_request,
        "MISSION_REQUEST": _on_request,
        "MISSION_ACK": _on_ack,
        "MISSION_CLEAR_ALL": _on_clear_all,
        "MISSION_SET_CURRENT": _on_set_current,
    }

    # --- helpers ------------------------------------------------------------------
    def _may_start(self, sender: Sender, mission_type: int, accept_all: bool = False) -> bool:
        """Gate for operations that begin a transaction; answers a refusal itself."""
        if mission_type != MISSION and not (accept_all and mission_type == mavlink2.MAV_MISSION_TYPE_ALL):
            self._ack(sender, mavlink2.MAV_MISSION_UNSUPPORTED, mission_type)
            return False
        if self._transfer is not None and self._transfer.partner != sender:
            self._ack(sender, mavlink2.MAV_MISSION_DENIED, mission_type)
            return False
        self._transfer = None            # the partner starting over abandons its transfer
        self._last_upload = None
        return True

    def _clear(self) -> None:
        self._items, self._current = (), 0
        self._events.append(MissionCleared())

    def _fail(self, reason: str, result: int) -> None:
        self._transfer = None
        self._events.append(TransferFailed(reason, result))

    def _request(self, t: _Upload) -> None:
        self._out.append(mavlink2.MAVLink_mission_request_int_message(
            t.partner[0], t.partner[1], len(t.items), MISSION))

    def _send_count(self, target: Sender) -> None:
        self._out.append(mavlink2.MAVLink_mission_count_message(
            target[0], target[1], len(self._items), MISSION))

    def _ack(self, target: Sender, result: int, mission_type: int = MISSION) -> None:
        self._out.append(mavlink2.MAVLink_mission_ack_message(
            target[0], target[1], result, mission_type))
