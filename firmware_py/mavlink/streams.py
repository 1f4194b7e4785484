"""Telemetry rate scheduler (sans-I/O): which streamed messages are due at a given time.

Messages are named as MAVLink names them (the keys of ``telemetry.BUILDERS``);
NAMED_VALUE_FLOAT is the group of per-motor fault estimates, scheduled as one.

Choices where the spec leaves room:
- Default rates (``DEFAULT_RATES_HZ``) follow the brief; CURRENT_MODE is 0.5 Hz, the
  spec's nominal rate (the autopilot also sends it on every mode change).
- MAV_CMD_SET_MESSAGE_INTERVAL: -1 disables, 0 restores the default, > 0 is the
  interval in us, raised to ``MIN_INTERVAL_S`` (500 Hz, the control rate: faster would
  only repeat the same data) and still ACCEPTED, as PX4 clamps. DENIED (as ArduPilot
  answers an id it cannot stream) for: an id not in the table, NaN / inf, a negative
  value other than -1, an interval that MESSAGE_INTERVAL's int32 cannot report, and
  disabling HEARTBEAT (the GCS would drop the link).
- Each message keeps its own grid anchor + n * interval. A message due for the first
  time (at start, or enabled when it had never been sent) goes out at the next
  ``due`` call, which anchors its grid. A new interval re-anchors the grid at the
  message's last send, so a rate change neither bursts nor waits a full old period.
  After a jump over several periods the message goes out once and the grid is kept.
  A clock that goes back before a message's last send re-anchors it (simulator reset).
- REQUEST_DATA_STREAM follows ArduPilot's grouping (GCS_Mavlink.cpp STREAM_*):
  start with a rate > 0 sets every message of the stream to that rate, stop or rate 0
  disables them; HEARTBEAT, CURRENT_MODE and HOME_POSITION belong to no stream.
  RAW_SENSORS is empty: no IMU or pressure messages are simulated.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from .dialect import aftc
from .wire import Message

MAX_RATE_HZ = 500.0
MIN_INTERVAL_S = 1.0 / MAX_RATE_HZ
INT32_MAX = 2 ** 31 - 1
MAX_INTERVAL_S = INT32_MAX * 1e-6    # what MESSAGE_INTERVAL.interval_us can report
_EPS_S = 1e-9            # float slack on deadlines: a step landing on the grid counts

DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 2.0,
    "EXTENDED_SYS_STATE": 2.0,
    "CURRENT_MODE": 0.5,
    "HOME_POSITION": 0.5,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 10.0,
    "LOCAL_POSITION_NED": 30.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 5.0,
    "VFR_HUD": 4.0,
    "SERVO_OUTPUT_RAW": 10.0,
    "ATTITUDE_TARGET": 10.0,
    "POSITION_TARGET_LOCAL_NED": 10.0,
    "MISSION_CURRENT": 2.0,
    "AFTC_FAULT_STATUS": 10.0,
    "AFTC_CONTROL": 10.0,
    "NAMED_VALUE_FLOAT": 2.0,
    "ESTIMATOR_STATUS": 2.0,
}

_ID_OF = {cls.msgname: cls.id for cls in aftc.mavlink_map.values()}
MESSAGE_IDS: dict[str, int] = {name: _ID_OF[name] for name in DEFAULT_RATES_HZ}
_NAME_OF = {i: name for name, i in MESSAGE_IDS.items()}

DATA_STREAMS: dict[int, tuple[str, ...]] = {
    aftc.MAV_DATA_STREAM_RAW_SENSORS: (),
    aftc.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "EXTENDED_SYS_STATE", "MISSION_CURRENT",
                                           "GPS_RAW_INT"),
    aftc.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    # not in ArduPilot; MAVLink defines it for controller outputs
    aftc.MAV_DATA_STREAM_RAW_CONTROLLER: ("ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED", "AFTC_CONTROL"),
    aftc.MAV_DATA_STREAM_POSITION: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),
    aftc.MAV_DATA_STREAM_EXTRA1: ("ATTITUDE", "ATTITUDE_QUATERNION"),
    aftc.MAV_DATA_STREAM_EXTRA2: ("VFR_HUD",),
    # ArduPilot's diagnostics stream (EKF status, vibration, ESC telemetry)
    aftc.MAV_DATA_STREAM_EXTRA3: ("AFTC_FAULT_STATUS", "NAMED_VALUE_FLOAT", "ESTIMATOR_STATUS"),
}
DATA_STREAMS[aftc.MAV_DATA_STREAM_ALL] = tuple(n for names in DATA_STREAMS.values() for n in names)


@dataclass
class _Stream:
    default_s: float
    interval_s: float | None            # None: disabled
    anchor: float = 0.0                 # grid origin, set at the first send
    next: float = -math.inf             # next deadline; -inf until the first send
    last: float | None = None           # time of the last send


class StreamScheduler:
    """Per-message intervals and deadlines; time is a float in seconds, any origin."""

    def __init__(self, rates_hz: Mapping[str, float] = DEFAULT_RATES_HZ) -> None:
        unknown = set(rates_hz) - set(MESSAGE_IDS)
        if unknown:
            raise ValueError(f"not streamable: {sorted(unknown)}")
        if not all(math.isfinite(hz) and hz > 0 for hz in rates_hz.values()):
            raise ValueError("default rates must be finite and > 0 Hz")
        self._streams = {name: _Stream(1.0 / hz, 1.0 / hz) for name, hz in rates_hz.items()}
        # Earliest deadline and last call, so that due() is one comparison when nothing is
        # due: it runs every control period (500 Hz) on the lockstep hot path.
        self._earliest = -math.inf
        self._last_now = -math.inf

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL params 1, 2 -> MAV_RESULT."""
        name = _NAME_OF.get(msg_id)
        stream = self._streams.get(name)
        if stream is None or not math.isfinite(interval_us) or interval_us > INT32_MAX:
            return aftc.MAV_RESULT_DENIED
        if interval_us == -1:
            if name == "HEARTBEAT":
                return aftc.MAV_RESULT_DENIED
            self._set(stream, None)
        elif interval_us == 0:
            self._set(stream, stream.default_s)
        elif interval_us > 0:
            self._set(stream, max(interval_us * 1e-6, MIN_INTERVAL_S))
        else:
            return aftc.MAV_RESULT_DENIED
        return aftc.MAV_RESULT_ACCEPTED

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 disabled, 0 not available, else the interval."""
        stream = self._streams.get(_NAME_OF.get(msg_id))
        if stream is None:
            return 0
        return -1 if stream.interval_s is None else round(stream.interval_s * 1e6)

    def message_interval(self, msg_id: int) -> Message:
        """The MESSAGE_INTERVAL reply to MAV_CMD_GET_MESSAGE_INTERVAL."""
        return aftc.MAVLink_message_interval_message(msg_id & 0xFFFF, self.interval_us(msg_id))

    def request_data_stream(self, stream_id: int, rate_hz: float, start: bool) -> tuple[str, ...]:
        """REQUEST_DATA_STREAM; returns the messages it changed (none for an unknown stream)."""
        names = tuple(n for n in DATA_STREAMS.get(stream_id, ()) if n in self._streams)
        on = start and math.isfinite(rate_hz) and rate_hz > 0
        interval_s = min(max(1.0 / rate_hz, MIN_INTERVAL_S), MAX_INTERVAL_S) if on else None
        for name in names:
            self._set(self._streams[name], interval_s)
        return names

    def due(self, now: float) -> list[str]:
        """Names of the messages to send at now, each once, and advance their deadlines."""
        if self._last_now <= now < self._earliest - _EPS_S:
            self._last_now = now
            return []
        self._last_now = now
        out = []
        for name, s in self._streams.items():
            if s.interval_s is None:
                continue
            fresh = s.last is None or now < s.last
            if not fresh and now < s.next - _EPS_S:
                continue
            if fresh:
                s.anchor = now
            # next grid point strictly after now: one send however many periods were skipped
            s.next = s.anchor + (math.floor((now - s.anchor + _EPS_S) / s.interval_s) + 1) * s.interval_s
            s.last = now
            out.append(name)
        self._earliest = min((s.next for s in self._streams.values() if s.interval_s is not None),
                             default=math.inf)
        return out

    def regrid(self) -> None:
        """Every enabled message due at the next call, which anchors its grid afresh."""
        for s in self._streams.values():
            s.last, s.next = None, -math.inf
        self._earliest = -math.inf

    def next_deadline(self) -> float | None:
        """Earliest deadline; -inf if a message is due at the next call, None if all are off."""
        return min((s.next for s in self._streams.values() if s.interval_s is not None), default=None)

    def _set(self, stream: _Stream, interval_s: float | None) -> None:
        self._earliest = -math.inf
        stream.interval_s = interval_s
        if interval_s is not None and stream.last is not None:
            stream.anchor = stream.last
            stream.next = stream.last + interval_s
