"""A flight's time series and summary from a telemetry log (.tlog) alone.

``read_flight(path)`` -> ``LogFlight`` (a ``figures.FlightSeries`` and what the summary
needs beyond it); ``series_from_tlog``, ``summary_from_tlog`` are the short forms.

Choices:
- Time is the messages' own time fields (time_boot_ms, time_usec): vehicle time, the
  simulator's in lockstep, never the log's wall timestamps (a lockstep flight runs
  faster than the wall clock). The truth relayed from the plant carries the plant's
  clock, the same as the vehicle's in lockstep. While the vehicle waits disarmed the
  plant's clock stands still and streams repeat one time: per stream, samples are sorted
  by time and the last one of each time kept. In real time the plant's clock is its
  own (its start, and the autopilot's clock falling behind on overruns): the truth's
  times are then mapped onto the vehicle's clock through the messages' arrival (wall)
  times (``plant_clock_mapped``), to a few ms.
- One time base: the LOCAL_POSITION_NED samples within the span every stream used
  covers (so no sample is extrapolated); the other streams are interpolated onto it,
  linearly for measured signals (yaw unwrapped first), holding the last value for the
  piecewise-constant ones (true effectiveness) and for the low-rate fallbacks below
  (SERVO_OUTPUT_RAW, NAMED_VALUE_FLOAT), which are left out of the span.
- Frames: back from NED/FRD to the paper's ENU/FLU through firmware_py.frames, the
  inverse of what the autopilot's telemetry does (x = east, y = north, z = up,
  phi = roll, theta = -pitch, psi = pi/2 - yaw unwrapped). The actual yaw is put on the
  2 pi branch of the desired one, which AFTC_CONTROL carries unwrapped.
- Sources, best first (``LogFlight.sources`` says which were used):
  position and attitude the plant's ground truth HIL_STATE_QUATERNION (realistic sensors;
  placed about the vehicle's HOME_POSITION), as offline figures plot the truth, the
  telemetry's LOCAL_POSITION_NED and ATTITUDE (the autopilot's estimate) then kept in
  ``LogFlight.estimate`` and compared in the summary's ``estimate_error``; else the telemetry;
  desired attitude AFTC_CONTROL.attitude_desired, else ATTITUDE_TARGET.q;
  rotor speeds AFTC_PLANT_TRUTH.rotor_speed (true, as offline figures plot), else
  AFTC_CONTROL.rotor_cmd, else SERVO_OUTPUT_RAW (PWM 1000-2000 over 0-w_max);
  controls AFTC_CONTROL.u, else absent; loss estimates AFTC_FAULT_STATUS.loss_estimate,
  else NAMED_VALUE_FLOAT FLOSS1..4 (standard, 2 Hz by default), else absent;
  detection and isolation AFTC_FAULT_STATUS, else the autopilot's STATUSTEXT
  "Motor N loss X% detected ..." (timed by the last vehicle time before it);
  true loss and fault onsets AFTC_PLANT_TRUTH only (else no onsets, loss_true None).
  A log without the dialect's messages (e.g. recorded by MAVProxy) still gives
  position, reference, attitude and rotor speeds; an absent signal is NaN.
- Fault onsets: each time a motor's true effectiveness drops (or its stuck bit rises),
  with loss 1 - effectiveness (1 for a stuck rotor), as the offline summary takes it.
- Vehicle: ``sysid`` or the first vehicle HEARTBEAT's system (else the system with most
  LOCAL_POSITION_NED); its autopilot is that HEARTBEAT's component, the plant any
  component of the same system sending AFTC_PLANT_TRUTH. A log is assumed to hold one
  boot of that vehicle.
"""
from __future__ import annotations

import math
import os
import re
from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from firmware_py import frames
from firmware_py.core.state import X_POS
from firmware_py.mavlink.hil import PLANT_COMPID as _PLANT_COMPID
from gcs_scripts.logs.figures import FlightSeries

_VEHICLE_TYPES_NOT = {6, 26, 27, 18}      # MAV_TYPE GCS, GIMBAL, ADSB, ONBOARD_CONTROLLER
_AUTOPILOT_INVALID = 8
_MAV_STATE_EMERGENCY = 6
_PLANT_CRASHED = 2
_DETECTED_TEXT = re.compile(r"Motor (\d) loss (\d+|\?)% detected")
_EFF_DROP = 1e-4                            # float32 truth is exact; this only ignores noise
CLOCK_TOL_S = 0.05             # median difference below which plant and vehicle share one clock


# What read_flight reads (`_pick_vehicle`, `_collect`): the rest of a log is not decoded.
_TYPES = frozenset({"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "POSITION_TARGET_LOCAL_NED",
                    "ATTITUDE_TARGET", "AFTC_CONTROL", "AFTC_FAULT_STATUS", "NAMED_VALUE_FLOAT",
                    "SERVO_OUTPUT_RAW", "STATUSTEXT", "AFTC_PLANT_TRUTH", "HIL_STATE_QUATERNION",
                    "HOME_POSITION"})


class LogError(ValueError):
    """The log holds no flight of the requested vehicle."""


@dataclass(frozen=True, eq=False)
class LogFlight:
    """A vehicle's flight read from a log: the plotted series and the rest of the summary."""
    series: FlightSeries
    sysid: int
    sources: dict                       # signal -> message it came from (absent signals omitted)
    rotor_cmd: np.ndarray | None        # (T, 4) commanded rad/s, AFTC_CONTROL
    rotor_true: np.ndarray | None       # (T, 4) true rad/s, AFTC_PLANT_TRUTH
    detected_at: float | None           # s
    isolated_motor: int | None          # 1-4
    isolated_mask: int
    final_loss: list                    # last loss estimate per motor (NaN if unknown)
    faults: list                        # [(t s, motor, loss, "loe" | "off" | "stuck"), ...]
    completed: bool
    end_reason: str
    sim_time_s: float                   # span of the series' time base
    plant_clock_mapped: bool            # truth times mapped onto the vehicle's clock (real time)
    wall_time_s: float                  # wall time the log took over the same messages
    texts: list = field(default_factory=list)     # [(vehicle time s, severity, text), ...]
    counts: dict = field(default_factory=dict)    # message type -> messages of this vehicle
    estimate: "_Estimated | None" = None          # the telemetry's state when pos/att are the truth


def series_from_tlog(path, sysid: int | None = None, **kw) -> FlightSeries:
    """The FlightSeries figures.plot_flight draws, from a .tlog alone."""
    return read_flight(path, sysid, **kw).series


def summary_from_tlog(path, sysid: int | None = None, **kw) -> dict:
    """gcs_scripts.logs.metrics.summarize of the flight in a .tlog (the keys of `aftc simulate`)."""
    return flight_summary(read_flight(path, sysid, **kw))


def flight_summary(f: LogFlight) -> dict:
    from gcs_scripts.logs.metrics import estimate_tracking, summarize

    s = f.series
    first = min(f.faults, default=None)
    onset = first[0] if first else None
    true_loss = None
    if first:
        true_loss = first[2] if first[3] == "loe" else 1.0        # as record_summary does
    summary = summarize(
        t=s.t, pos=s.pos, pos_ref=s.pos_ref, att=s.att, att_ref=s.att_ref,
        rotor_speeds=s.rotor_speeds, onset=onset, loss_est=s.loss_est, completed=f.completed,
        sim_time_s=f.sim_time_s, wall_time_s=f.wall_time_s, detected_at=f.detected_at,
        isolated_motor=f.isolated_motor, final_loss=f.final_loss,
        faulty_motor=first[1] if first else None, true_loss=true_loss, pos_fault_free=None,
        end_reason=f.end_reason)
    if f.estimate is not None:
        armed = [t for t, _, text in f.texts if text == "Armed" and math.isfinite(t)]
        summary["estimate_error"] = _estimate_error(s, f.estimate, armed[0] if armed else -math.inf)
        summary["tracking"].update(estimate_tracking(s.t, f.estimate.pos, s.pos_ref, onset))
    return summary


def _estimate_error(s: FlightSeries, est: "_Estimated", t_from: float) -> dict:
    """metrics.estimate_error of the telemetry's state against the plant's truth from t_from
    (the arming: offline's counts from take-off), the offline summary's key; velocities left
    out (HIL_STATE_QUATERNION's cm/s are coarse)."""
    from firmware_py.core.state import NX, X_ATT
    from gcs_scripts.logs.metrics import estimate_error
    sel = s.t >= t_from
    x, xe = np.zeros((int(sel.sum()), NX)), np.zeros((int(sel.sum()), NX))
    x[:, list(X_POS)], x[:, list(X_ATT)] = s.pos[sel], s.att[sel]
    xe[:, list(X_POS)], xe[:, list(X_ATT)] = est.pos[sel], est.att[sel]
    e = estimate_error(x, xe)
    return {k: v for k, v in e.items() if not k.startswith("velocity")}


# ---------------------------------------------------------------------------- reading

class _Stream:
    """Rows (time s, values...) of one message type, in file order."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.wall: list[float] = []

    def add(self, t: float, wall: float, *values) -> None:
        self.rows.append((t, *values))
        self.wall.append(wall)

    def array(self) -> np.ndarray:
        """(n, k) sorted by time, the last row of each time kept."""
        a = np.array(self.rows, dtype=float)
        order = np.argsort(a[:, 0], kind="stable")
        a = a[order]
        keep = np.append(a[1:, 0] != a[:-1, 0], True)
        return a[keep]

    def __bool__(self) -> bool:
        return bool(self.rows)


def _pick_vehicle(msgs, sysid: int | None) -> tuple[int, int | None]:
    hb = [(m.get_srcSystem(), m.get_srcComponent()) for m in msgs
          if m.get_type() == "HEARTBEAT" and m.type not in _VEHICLE_TYPES_NOT
          and m.autopilot != _AUTOPILOT_INVALID]
    if sysid is None:
        if hb:
            sysid = hb[0][0]
        else:
            pos = Counter(m.get_srcSystem() for m in msgs if m.get_type() == "LOCAL_POSITION_NED")
            if not pos:
                raise LogError("no vehicle in the log (no HEARTBEAT, no LOCAL_POSITION_NED)")
            sysid = pos.most_common(1)[0][0]
    comps = [c for s, c in hb if s == sysid]
    return sysid, (comps[0] if comps else None)


def _unwrap_u32_us(t_us: list[float]) -> list[float]:
    """uint32 us times (SERVO_OUTPUT_RAW) made monotonic across their 71.6 min wrap."""
    out, offset, last = [], 0.0, None
    for v in t_us:
        if last is not None and v < last - 2.0 ** 31:
            offset += 2.0 ** 32
        last = v
        out.append(v + offset)
    return out


def _collect(msgs, sysid: int, compid: int | None):
    """Streams of the vehicle's messages, texts and heartbeats timed by vehicle time."""
    st: dict[str, _Stream] = defaultdict(_Stream)
    texts, counts = [], Counter()
    servo_t, servo_rows, servo_wall = [], [], []
    t_last = math.nan                    # newest vehicle time seen, for messages without one
    emergency_at = None
    for m in msgs:
        if m.get_srcSystem() != sysid:
            continue
        kind = m.get_type()
        if kind == "AFTC_PLANT_TRUTH":   # the plant: another component of the same system
            t = m.time_usec * 1e-6
            st[kind].add(t, m._timestamp, *m.effectiveness, *m.rotor_speed, *m.fault_type,
                         m.stuck_mask, m.status)
            counts[kind] += 1
            continue
        if kind == "HIL_STATE_QUATERNION" and m.get_srcComponent() == _PLANT_COMPID:   # its ground truth
            st[kind].add(m.time_usec * 1e-6, m._timestamp, m.lat, m.lon, m.alt, m.vx, m.vy, m.vz,
                         *m.attitude_quaternion)
            counts[kind] += 1
            continue
        if compid is not None and m.get_srcComponent() != compid:
            continue
        counts[kind] += 1
        w = m._timestamp
        if kind == "LOCAL_POSITION_NED":
            t = m.time_boot_ms * 1e-3
            st[kind].add(t, w, m.x, m.y, m.z, m.vx, m.vy, m.vz)
        elif kind == "ATTITUDE":
            t = m.time_boot_ms * 1e-3
            st[kind].add(t, w, m.roll, m.pitch, m.yaw)
        elif kind == "POSITION_TARGET_LOCAL_NED":
            t = m.time_boot_ms * 1e-3
            st[kind].add(t, w, m.x, m.y, m.z, m.yaw)
        elif kind == "HOME_POSITION":
            t = None
            if "HOME_POSITION" not in st:
                st[kind].add(0.0, w, m.latitude, m.longitude, m.altitude)
        elif kind == "ATTITUDE_TARGET":
            t = m.time_boot_ms * 1e-3
            st[kind].add(t, w, *m.q)
        elif kind == "AFTC_CONTROL":
            t = m.time_usec * 1e-6
            st[kind].add(t, w, *m.u, *m.rotor_cmd, *m.attitude_desired)
        elif kind == "AFTC_FAULT_STATUS":
            t = m.time_usec * 1e-6
            st[kind].add(t, w, *m.loss_estimate, m.detection_time, m.detected, m.isolated_mask)
        elif kind == "NAMED_VALUE_FLOAT":
            name = m.name if isinstance(m.name, str) else m.name.decode(errors="replace")
            if not re.fullmatch(r"FLOSS[1-4]", name):
                continue
            t = m.time_boot_ms * 1e-3
            st[name].add(t, w, m.value)
        elif kind == "SERVO_OUTPUT_RAW":
            servo_t.append(float(m.time_usec))
            servo_rows.append((m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw))
            servo_wall.append(w)
            t = None
        elif kind == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
            texts.append((t_last, m.severity, text))
            t = None
        elif kind == "HEARTBEAT":
            if m.system_status == _MAV_STATE_EMERGENCY and emergency_at is None:
                emergency_at = t_last
            t = None
        else:
            t = None
        if t is not None and not t <= t_last:     # NaN before the first
            t_last = t
    if servo_t:
        s = st["SERVO_OUTPUT_RAW"]
        for t_us, row, w in zip(_unwrap_u32_us(servo_t), servo_rows, servo_wall):
            s.add(t_us * 1e-6, w, *row)
    return st, texts, counts, emergency_at


def _plant_times_on_vehicle_clock(vehicle: _Stream, truth: _Stream) -> np.ndarray | None:
    """The truth's times on the vehicle's clock, None when the two are one clock (lockstep).

    Both are compared at the same wall moments: each truth message against the vehicle
    time interpolated at its arrival. In lockstep they differ by the few ms the clock
    runs during a datagram's trip. In real time the plant's clock runs from its own
    start, and the autopilot's falls behind it when its loop overruns (its clock never
    bursts to catch up): each truth message then takes the vehicle time of its arrival.
    """
    vw, vt = np.array(vehicle.wall), np.array([r[0] for r in vehicle.rows])
    tw, tt = np.array(truth.wall), np.array([r[0] for r in truth.rows])
    order = np.argsort(vw, kind="stable")
    vw, vt = vw[order], vt[order]
    inside = (tw >= vw[0]) & (tw <= vw[-1])
    if vw.size < 2 or not inside.any():
        return None
    on_vehicle = np.interp(tw, vw, vt)
    if np.median(np.abs(tt[inside] - on_vehicle[inside])) <= CLOCK_TOL_S:
        return None
    return on_vehicle


def _f32(v: float) -> float:
    """A float32 field as the decimal it was meant to be (0.4, not 0.39999998), for reports."""
    return float(str(np.float32(v)))


def _interp(t: np.ndarray, ts: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Columns of y (n, k) at times t, linear, NaN outside ts."""
    y = y.reshape(len(ts), -1)
    return np.column_stack([np.interp(t, ts, y[:, j], left=np.nan, right=np.nan)
                            for j in range(y.shape[1])])


def _hold(t: np.ndarray, ts: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Columns of y at times t, the last value at or before t (NaN before ts[0])."""
    y = y.reshape(len(ts), -1)
    i = np.searchsorted(ts, t, side="right") - 1
    out = y[np.clip(i, 0, None)].astype(float)
    out[i < 0] = np.nan
    return out


def _paper_positions(a: np.ndarray) -> np.ndarray:
    """(n, >=3) NED x, y, z -> (n, 3) paper x, y, z through frames.state_from_ned."""
    out = np.empty((len(a), 3))
    for k, (n, e, d) in enumerate(a[:, :3]):
        x = frames.state_from_ned(frames.NedState((n, e, d), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                                                  (0.0, 0.0, 0.0)))
        out[k] = x[list(X_POS)]
    return out


def _paper_euler(roll, pitch, yaw) -> np.ndarray:
    """NED Euler arrays -> (n, 3) paper phi, theta, psi with psi unwrapped."""
    out = np.array([frames.euler_from_ned(r, p, y) for r, p, y in zip(roll, pitch, yaw)],
                   dtype=float).reshape(-1, 3)
    out[:, 2] = np.unwrap(out[:, 2])
    return out


def read_flight(path, sysid: int | None = None, *, w_max: float | None = None) -> LogFlight:
    """Read a .tlog into a LogFlight. w_max (rad/s) scales SERVO_OUTPUT_RAW when it is the
    only rotor-speed source (default: the bundled Pelican's). Raises LogError (a
    ValueError) when the vehicle has no LOCAL_POSITION_NED and ATTITUDE."""
    from gcs_scripts.logs.tlog import messages

    msgs = list(messages(path, types=_TYPES))
    sysid, compid = _pick_vehicle(msgs, sysid)
    st, texts, counts, emergency_at = _collect(msgs, sysid, compid)
    for need in ("LOCAL_POSITION_NED", "ATTITUDE"):
        if not st.get(need):
            raise LogError(f"no {need} from system {sysid} in the log")
    arrays, truth_mapped = _arrays(st)
    t = _time_base(arrays, sysid)
    sources: dict[str, str] = {"pos": "LOCAL_POSITION_NED", "att": "ATTITUDE"}
    pos, pos_ref = _positions(t, arrays, sources)
    att, att_ref, controls, rotor_cmd = _attitudes_and_controls(t, arrays, sources)
    estimate = None
    if "HIL_STATE_QUATERNION" in arrays and "HOME_POSITION" in arrays:
        # the plant's ground truth: what the vehicle did, the telemetry what it thought
        estimate = _Estimated(pos, att)
        pos, att = _ground_truth(t, arrays, att)
        sources.update(pos="HIL_STATE_QUATERNION", att="HIL_STATE_QUATERNION",
                       estimate="LOCAL_POSITION_NED, ATTITUDE")
    truth = _truth(t, arrays, sources)
    rotor = _rotor_speeds(t, arrays, rotor_cmd, truth.rotor_true, w_max, sources)
    est = _fault_estimate(t, arrays, texts, sources)
    completed, end_reason = True, "log ends"
    if truth.crashed_at is not None:
        completed, end_reason = False, f"crashed at {truth.crashed_at:.2f} s"
    elif emergency_at is not None:
        completed, end_reason = False, "emergency" + ("" if math.isnan(emergency_at)
                                                      else f" at {emergency_at:.2f} s")
    faults = truth.faults
    onsets = [(t0, motor, loss) for t0, motor, loss, _ in faults]
    label = f"system {sysid}, {os.path.basename(os.fspath(path))}"
    if faults:
        label += ", faults: " + ", ".join(f"{m}:{loss:.2f}@{t0:.2f}"
                                          + ("" if kind == "loe" else f":{kind}")
                                          for t0, m, loss, kind in faults)
    series = FlightSeries(t=t, pos=pos, pos_ref=pos_ref, att=att, att_ref=att_ref,
                          controls=controls, rotor_speeds=rotor, loss_est=est.loss_est,
                          loss_true=truth.loss_true, fault_onsets=onsets, label=label)
    return LogFlight(series=series, sysid=sysid, sources=sources, rotor_cmd=rotor_cmd,
                     rotor_true=truth.rotor_true, detected_at=est.detected_at,
                     isolated_motor=est.isolated_motor, isolated_mask=est.isolated_mask,
                     final_loss=est.final_loss, faults=faults, completed=completed,
                     end_reason=end_reason, sim_time_s=float(t[-1] - t[0]),
                     plant_clock_mapped=truth_mapped, wall_time_s=_wall_span(st["LOCAL_POSITION_NED"], t),
                     texts=texts, counts=dict(counts), estimate=estimate)


@dataclass(frozen=True)
class _Estimated:
    """The autopilot's own state from its telemetry, when the plant's truth is the series'."""
    pos: np.ndarray                     # (T, 3) paper frame, LOCAL_POSITION_NED
    att: np.ndarray                     # (T, 3) phi, theta, psi, ATTITUDE


def _ground_truth(t: np.ndarray, arrays: dict, att_est: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and attitude (paper frame) on t from HIL_STATE_QUATERNION, about the
    vehicle's HOME_POSITION; the true yaw on the estimate's 2 pi branch."""
    a, h = arrays["HIL_STATE_QUATERNION"], arrays["HOME_POSITION"][0]
    home = frames.Home(h[1] * 1e-7, h[2] * 1e-7, h[3] * 1e-3)
    enu = np.array([home.to_local(lat * 1e-7, lon * 1e-7, alt * 1e-3) for lat, lon, alt in a[:, 1:4]])
    e = np.array([frames.euler_from_quaternion(q) for q in a[:, 7:11]])
    att_p = _paper_euler(e[:, 0], e[:, 1], e[:, 2])
    pos, att = _interp(t, a[:, 0], enu), _interp(t, a[:, 0], att_p)
    known = np.isfinite(att[:, 2]) & np.isfinite(att_est[:, 2])
    if known.any():
        k0 = int(np.argmax(known))
        att[:, 2] += 2 * np.pi * np.round((att_est[k0, 2] - att[k0, 2]) / (2 * np.pi))
    return pos, att


def _arrays(st: dict) -> tuple[dict, bool]:
    """Each stream as an array, the truth's times on the vehicle's clock; and whether they
    had to be mapped (real time)."""
    arrays = {k: v.array() for k, v in st.items() if v}
    any_mapped = False
    for kind in ("AFTC_PLANT_TRUTH", "HIL_STATE_QUATERNION"):
        if kind in arrays:
            mapped = _plant_times_on_vehicle_clock(st["LOCAL_POSITION_NED"], st[kind])
            if mapped is not None:
                truth = st[kind]
                truth.rows = [(tm, *r[1:]) for tm, r in zip(mapped, truth.rows)]
                arrays[kind] = truth.array()
                any_mapped = True
    return arrays, any_mapped


def _time_base(arrays: dict, sysid: int) -> np.ndarray:
    """The position samples inside every used stream's span."""
    lpn = arrays["LOCAL_POSITION_NED"]
    spans = [arrays[k][[0, -1], 0] for k in arrays if not k.startswith("FLOSS")
             and k not in ("SERVO_OUTPUT_RAW", "HOME_POSITION")]
    lo, hi = max(s[0] for s in spans), min(s[1] for s in spans)
    t = lpn[(lpn[:, 0] >= lo) & (lpn[:, 0] <= hi), 0]
    if t.size == 0:
        raise LogError(f"system {sysid}: its streams share no time span")
    return t


def _positions(t: np.ndarray, arrays: dict, sources: dict) -> tuple[np.ndarray, np.ndarray]:
    """Position and reference position (NaN if not logged), paper frame, on t."""
    lpn = arrays["LOCAL_POSITION_NED"]
    pos = _interp(t, lpn[:, 0], _paper_positions(lpn[:, 1:]))
    pos_ref = np.full((t.size, 3), np.nan)
    if "POSITION_TARGET_LOCAL_NED" in arrays:
        a = arrays["POSITION_TARGET_LOCAL_NED"]
        pos_ref = _interp(t, a[:, 0], _paper_positions(a[:, 1:]))
        sources["pos_ref"] = "POSITION_TARGET_LOCAL_NED"
    return pos, pos_ref


def _attitudes_and_controls(t: np.ndarray, arrays: dict, sources: dict):
    """(attitude, desired attitude, controls, commanded rotor speeds or None) on t."""
    n = t.size
    att_a = arrays["ATTITUDE"]
    att_p = _paper_euler(att_a[:, 1], att_a[:, 2], att_a[:, 3])
    att_ref = np.full((n, 3), np.nan)
    controls = np.full((n, 4), np.nan)
    rotor_cmd = None
    if "AFTC_CONTROL" in arrays:
        a = arrays["AFTC_CONTROL"]
        controls = _interp(t, a[:, 0], a[:, 1:5])
        rotor_cmd = _interp(t, a[:, 0], a[:, 5:9])
        att_ref = _interp(t, a[:, 0], a[:, 9:12])
        sources.update(controls="AFTC_CONTROL", att_ref="AFTC_CONTROL")
    elif "ATTITUDE_TARGET" in arrays:
        a = arrays["ATTITUDE_TARGET"]
        e = np.array([frames.euler_from_quaternion(q) for q in a[:, 1:5]])
        att_ref = _interp(t, a[:, 0], _paper_euler(e[:, 0], e[:, 1], e[:, 2]))
        sources["att_ref"] = "ATTITUDE_TARGET"
    # The actual yaw on the desired yaw's 2 pi branch, at the first time both are known.
    both = np.isfinite(att_ref[:, 2])
    if both.any():
        k0 = int(np.argmax(both))
        att_p[:, 2] += 2 * np.pi * np.round((att_ref[k0, 2] - np.interp(t[k0], att_a[:, 0], att_p[:, 2]))
                                            / (2 * np.pi))
    att = _interp(t, att_a[:, 0], att_p)
    return att, att_ref, controls, rotor_cmd


@dataclass(frozen=True)
class _Truth:
    """What the plant's truth tells (all None / empty without AFTC_PLANT_TRUTH)."""
    loss_true: np.ndarray | None = None     # (T, 4) 1 - effectiveness, held
    rotor_true: np.ndarray | None = None    # (T, 4) rad/s
    faults: list = field(default_factory=list)
    crashed_at: float | None = None


def _truth(t: np.ndarray, arrays: dict, sources: dict) -> _Truth:
    if "AFTC_PLANT_TRUTH" not in arrays:
        return _Truth()
    a = arrays["AFTC_PLANT_TRUTH"]
    eff, w_true, ftype, stuck, status = a[:, 1:5], a[:, 5:9], a[:, 9:13], a[:, 13], a[:, 14]
    crashed = np.nonzero(status == _PLANT_CRASHED)[0]
    sources.update(loss_true="AFTC_PLANT_TRUTH", fault_onsets="AFTC_PLANT_TRUTH")
    return _Truth(loss_true=1.0 - _hold(t, a[:, 0], eff), rotor_true=_interp(t, a[:, 0], w_true),
                  faults=_onsets(a[:, 0], eff, ftype, stuck.astype(int)),
                  crashed_at=float(a[crashed[0], 0]) if crashed.size else None)


def _rotor_speeds(t, arrays: dict, rotor_cmd, rotor_true, w_max: float | None, sources: dict) -> np.ndarray:
    """The best rotor-speed source on t: the truth, the commands, the servo outputs, or NaN."""
    if rotor_true is not None:
        rotor, sources["rotor_speeds"] = rotor_true, "AFTC_PLANT_TRUTH"
    elif rotor_cmd is not None:
        rotor, sources["rotor_speeds"] = rotor_cmd, "AFTC_CONTROL"
    elif "SERVO_OUTPUT_RAW" in arrays:
        a = arrays["SERVO_OUTPUT_RAW"]
        if w_max is None:
            from firmware_py.airframe import load_airframe
            w_max = load_airframe("pelican").omega_max_rad_s
        w = np.clip((a[:, 1:5] - 1000.0) / 1000.0, 0.0, 1.0) * w_max   # 900 (disarmed) -> 0
        rotor, sources["rotor_speeds"] = _hold(t, a[:, 0], w), "SERVO_OUTPUT_RAW"
    else:
        rotor = np.full((t.size, 4), np.nan)
    return rotor


@dataclass(frozen=True)
class _Estimate:
    """What the autopilot estimated and reported of the fault."""
    loss_est: np.ndarray                    # (T, 4), NaN if unknown
    final_loss: list                        # last estimate per motor (NaN if unknown)
    detected_at: float | None = None
    isolated_motor: int | None = None
    isolated_mask: int = 0


def _fault_estimate(t: np.ndarray, arrays: dict, texts: list, sources: dict) -> _Estimate:
    """From AFTC_FAULT_STATUS, else NAMED_VALUE_FLOAT FLOSS1..4 and the detection STATUSTEXT."""
    n = t.size
    if "AFTC_FAULT_STATUS" in arrays:
        a = arrays["AFTC_FAULT_STATUS"]
        detected_at, isolated_motor = None, None
        det = np.nonzero(a[:, 6] > 0)[0]
        if det.size:
            dt_field = a[det[0], 5]
            detected_at = _f32(dt_field) if math.isfinite(dt_field) else float(a[det[0], 0])
        isolated_mask = int(a[-1, 7])
        final_loss = [_f32(v) for v in a[-1, 1:5]]
        if isolated_mask:
            iso = [j for j in range(4) if isolated_mask >> j & 1]
            isolated_motor = 1 + max(iso, key=lambda j: final_loss[j])
        sources.update(loss_est="AFTC_FAULT_STATUS", detection="AFTC_FAULT_STATUS")
        return _Estimate(_interp(t, a[:, 0], a[:, 1:5]), final_loss, detected_at, isolated_motor, isolated_mask)
    loss_est, final_loss = np.full((n, 4), np.nan), [math.nan] * 4
    floss = [arrays.get(f"FLOSS{i}") for i in range(1, 5)]
    if any(v is not None for v in floss):
        loss_est = np.column_stack([_hold(t, v[:, 0], v[:, 1])[:, 0] if v is not None
                                    else np.full(n, np.nan) for v in floss])
        final_loss = [_f32(v[-1, 1]) if v is not None else math.nan for v in floss]
        sources["loss_est"] = "NAMED_VALUE_FLOAT"
    for tt, _, text in texts:
        m = _DETECTED_TEXT.search(text)
        if m:
            motor = int(m[1])
            sources["detection"] = "STATUSTEXT"
            return _Estimate(loss_est, final_loss, None if math.isnan(tt) else tt, motor, 1 << (motor - 1))
    return _Estimate(loss_est, final_loss)


def _wall_span(lpn: _Stream, t: np.ndarray) -> float:
    """The wall time the log took over the series' LOCAL_POSITION_NED messages."""
    lw = np.array(lpn.wall)
    lt = np.array([r[0] for r in lpn.rows])
    sel = (lt >= t[0]) & (lt <= t[-1])
    return float(lw[sel].max() - lw[sel].min()) if sel.any() else 0.0


_KIND = {0: "loe", 1: "off", 2: "stuck"}


def _onsets(ts, eff, ftype, stuck) -> list:
    """[(t, motor, loss, kind)] at each drop of a motor's effectiveness or rise of its stuck bit."""
    out = []
    for j in range(4):
        prev_eff, prev_stuck = 1.0, False
        for k in range(len(ts)):
            e, s = _f32(eff[k, j]), bool(stuck[k] >> j & 1)
            if e < prev_eff - _EFF_DROP or (s and not prev_stuck):
                kind = "stuck" if s else _KIND.get(int(ftype[k, j]), "loe")
                out.append((float(ts[k]), j + 1, 1.0 if s else 1.0 - e, kind))
            prev_eff, prev_stuck = e, s
    return sorted(out)
