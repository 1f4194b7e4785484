"""The navigator's reference: a trajectory as a function of time since its start.

A Path is a table of quintic Hermite intervals, precomputed when it is built: on each
interval position and yaw are one quintic in time, and the velocity, acceleration and yaw
rate columns are its exact derivatives, so the reference row is self-consistent and
continuous in position, velocity and acceleration inside every continuous stretch.
ref(t) is a bisection and one (6,) x (6, 11) product. Holds are one interval whatever
their length; curved flight is sampled every motion.NODE_DT (0.1 s).

Choices:
- Every builder first brakes from the start row (motion.brake: cubic velocity, continuing
  the start acceleration, peak deceleration `decel`, stop distance 0.75 v²/decel from
  constant speed), then flies its plan from rest. So a path replacing another continues
  its position, velocity and acceleration whatever the direction of the new target.
- Yaw is continuous too: the start yaw rate is braked at YAW_ACCEL, and a turn (shortest
  way) peaks at YAW_RATE. A mission item's yaw turn starts when the item becomes current.
- Speed profiles ramp at `accel` (peak, motion.profile); a curve also slows where its
  curvature would need more than `accel` sideways.
- land: descend at the descent speed through the ground (touchdown at the descent speed)
  to LAND_BELOW_M under it, then hold there: the reference keeps pressing down gently
  while the vehicle detects touchdown and disarms.
- Mission "smooth": the reference stops (at rest) at takeoff (vertical climb first; if
  the takeoff has a position, a straight flight to it after the climb), at loiter items,
  waypoints with hold > 0, waypoints where the path turns by more than SHARP_TURN_DEG
  (a spline through a near reversal has a cusp: random legs with turns up to 120 deg keep
  its chord-length speed above 0.3), before a land (it descends where the leg ends) and
  an RTL, and at the end. Between stops it flies through the waypoints along
  motion.curve_motion's C2 curve, each section at the speed in force when its waypoint
  became current.
- Mission "steps" (the paper's square): the reference jumps to each waypoint or loiter
  point (position discontinuous, velocity and acceleration 0) and holds it for its hold
  time, or distance / speed when that is 0. Takeoff, land and RTL are flown smoothly.
- reached lists every item flown, in seq order: a waypoint when the reference is at it,
  a takeoff at the top of the climb (or at its position), land and RTL at touchdown
  (z = ground), DO_CHANGE_SPEED when the item before it is done. item_at(t) is the item
  in progress: an item is done when reached, plus its hold; then the next is current.
- `speed` is the speed in force at first_index: the caller tracks DO_CHANGE_SPEED items
  already passed. DO_CHANGE_SPEED -2 returns to it.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from firmware_py.core.reference import NREF, REF_ACC, REF_POS, REF_PSI, REF_PSI_RATE, REF_VEL
from firmware_py.frames import wrap_pi
from firmware_py.nav.motion import Piece, Track, brake, curve_motion, profile
from firmware_py.nav.plan import NavItem

# Defaults, the same as params.settings.NavSettings'
MISSION_SPEED = 1.0      # m/s
ACCEL = 1.0              # m/s², peak of speed ramps and of lateral acceleration on curves
DECEL = 1.0              # m/s², peak when braking the start velocity
CLIMB_SPEED = 1.0        # m/s
DESCENT_SPEED = 0.5      # m/s
RTL_ALT = 5.0            # m above home
LAND_BELOW_M = 1.0       # m below the ground where a landing reference ends
YAW_RATE = 0.5           # rad/s
YAW_ACCEL = 1.0          # rad/s²
SAME_POINT_M = 1e-3      # consecutive points closer than this are one
SHARP_TURN_DEG = 120.0   # a smooth leg stops at a waypoint where it turns more than this


@dataclass(frozen=True, eq=False)
class Path:
    """Reference rows [x y z vx vy vz ax ay az psi psi_rate] (paper frame; core/reference.py) over
    time since the start. Before 0 it gives the start row, after `duration` the end point at rest."""
    duration: float
    reached: tuple[tuple[int, float], ...]          # (mission seq, time the reference reaches it)
    _starts: list[float] = field(repr=False)        # interval k covers [starts[k], starts[k+1])
    _coef: np.ndarray = field(repr=False)           # (K, 6, NREF): row = sum_j coef[k, j] tau^j
    _final: np.ndarray = field(repr=False)
    _switch_t: list[float] = field(repr=False)      # item_at: _switch_seq[i] from _switch_t[i]
    _switch_seq: tuple[int, ...] = field(repr=False)

    def ref(self, t: float) -> np.ndarray:
        if t >= self.duration:
            return self._final.copy()
        k = bisect_right(self._starts, t) - 1
        tau = t - self._starts[k] if k >= 0 else 0.0
        t2 = tau * tau
        return np.dot((1.0, tau, t2, t2 * tau, t2 * t2, t2 * t2 * tau), self._coef[max(k, 0)])

    def refs(self, t) -> np.ndarray:
        """Vectorised ref: (T,) -> (T, NREF)."""
        t = np.atleast_1d(np.asarray(t, float))
        starts = np.asarray(self._starts)
        k = np.clip(np.searchsorted(starts, t, "right") - 1, 0, None)
        tau = np.clip(t - starts[k], 0.0, None)
        out = np.zeros((t.size, NREF))
        for j in range(5, -1, -1):       # Horner, one power at a time (no (T, 6, NREF) temporary)
            out = out * tau[:, None] + self._coef[k, j]
        out[t >= self.duration] = self._final
        return out

    def item_at(self, t: float) -> int:
        """Mission seq in progress at t (the last one after the end); -1 if not a mission."""
        if not self._switch_seq:
            return -1
        return self._switch_seq[max(bisect_right(self._switch_t, t) - 1, 0)]


def hold_path(start, decel: float = DECEL) -> Path:
    """Brake to rest from the start row and hold there."""
    return _Builder(start, ACCEL, decel).finish()


def goto_path(start, target, speed: float = MISSION_SPEED, accel: float = ACCEL, *,
              decel: float = DECEL, yaw: float = math.nan) -> Path:
    """Brake, then a straight line to target (3,) at up to speed; hold. yaw (psi) if given."""
    b = _Builder(start, accel, decel)
    b.line(_point(target), _positive("speed", speed))
    if math.isfinite(yaw):
        b.turns.append((0.0, yaw))
    return b.finish()


def takeoff_path(start, altitude: float, climb_speed: float = CLIMB_SPEED, accel: float = ACCEL, *,
                 decel: float = DECEL) -> Path:
    """Brake, climb vertically to z = altitude (no descent if already higher); hold."""
    b = _Builder(start, accel, decel)
    b.line((b.pos[0], b.pos[1], max(b.pos[2], _finite("altitude", altitude))),
           _positive("climb_speed", climb_speed))
    return b.finish()


def land_path(start, descent_speed: float = DESCENT_SPEED, accel: float = ACCEL, *,
              decel: float = DECEL, ground: float = 0.0) -> Path:
    """Brake, descend vertically through z = ground to ground - LAND_BELOW_M; hold."""
    b = _Builder(start, accel, decel)
    b.land(_positive("descent_speed", descent_speed), _finite("ground", ground))
    return b.finish()


def rtl_path(start, home_pos=(0.0, 0.0, 0.0), rtl_alt: float = RTL_ALT, speed: float = MISSION_SPEED,
             climb_speed: float = CLIMB_SPEED, descent_speed: float = DESCENT_SPEED, accel: float = ACCEL, *,
             decel: float = DECEL) -> Path:
    """Brake, climb to rtl_alt above home if lower, fly straight above home, land there."""
    b = _Builder(start, accel, decel)
    b.rtl(_point(home_pos), _finite("rtl_alt", rtl_alt), _positive("speed", speed),
          _positive("climb_speed", climb_speed), _positive("descent_speed", descent_speed))
    return b.finish()


def mission_path(start, plan: Sequence[NavItem], first_index: int = 0, speed: float = MISSION_SPEED,
                 accel: float = ACCEL, mode: str = "smooth", *, decel: float = DECEL,
                 climb_speed: float = CLIMB_SPEED, descent_speed: float = DESCENT_SPEED,
                 home_pos=(0.0, 0.0, 0.0), rtl_alt: float = RTL_ALT) -> Path:
    """Fly plan[first_index:] ("smooth" or "steps", see the module's notes)."""
    if mode not in ("smooth", "steps"):
        raise ValueError(f"mission mode must be 'smooth' or 'steps', got {mode!r}")
    if first_index < 0:
        raise ValueError(f"first_index must be >= 0, got {first_index}")
    steps = mode == "steps"
    v = default = _positive("speed", speed)
    climb_speed = _positive("climb_speed", climb_speed)
    descent_speed = _positive("descent_speed", descent_speed)
    b = _Builder(start, accel, decel)
    for item in plan[first_index:]:
        b.order.append(item.seq)
        if math.isfinite(item.yaw):
            b.yaw_of[item.seq] = item.yaw
        if item.kind == "speed":
            v = default if item.speed == -2 else item.speed if item.speed > 0 else v
            b.attach(item.seq)
        elif item.kind in ("waypoint", "loiter"):
            p = b.resolve(item.pos)
            if steps:
                b.stop()
                b.mark(item.seq)
                b.hold(item.hold_s if item.hold_s > 0 else float(np.linalg.norm(p - b.pos)) / v, at=p)
                b.done[item.seq] = b.t
            else:
                b.via(p, v, item.seq)
                if item.hold_s > 0 or item.kind == "loiter":
                    b.stop()
                    b.hold(item.hold_s)
                    b.done[item.seq] = b.t
        elif item.kind == "takeoff":
            x, y, alt = item.pos
            b.stop()
            b.line((b.pos[0], b.pos[1], max(b.pos[2], alt)), climb_speed, item.seq)
            if math.isfinite(x):
                b.line((x, y, b.pos[2]), v, item.seq)
        elif item.kind == "land":
            x, y, _ = item.pos
            if math.isfinite(x):
                p = b.resolve((x, y, math.nan))
                if steps:
                    b.stop()
                    b.hold(float(np.linalg.norm(p - b.pos)) / v, at=p)
                else:
                    b.via(p, v)
            b.land(descent_speed, 0.0, item.seq)
            break
        elif item.kind == "rtl":
            b.rtl(_point(home_pos), _finite("rtl_alt", rtl_alt), v, climb_speed, descent_speed, item.seq)
            break
    return b.finish()


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return float(value)


def _finite(name: str, value: float) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return float(value)


def _point(p) -> np.ndarray:
    p = np.asarray(p, float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"a point must be 3 finite coordinates, got {p!r}")
    return p


class _Builder:
    """Accumulates translation moves, yaw turns and mission progress; finish() -> Path.

    Waypoints flown without stopping collect in a leg (points, the speed cap of the
    section ending at each, the seqs reached there) until stop() flies it."""

    def __init__(self, start, accel: float, decel: float) -> None:
        row = np.asarray(start, float)
        if row.shape != (NREF,) or not np.all(np.isfinite(row)):
            raise ValueError(f"start must be a finite reference row ({NREF},), got {row!r}")
        self.row, self.accel = row, _positive("accel", accel)
        self.t, self.pos = 0.0, row[REF_POS].copy()
        self.moves: list[tuple[float, float, np.ndarray, object]] = []   # (t0, duration, nodes, motion)
        self.turns: list[tuple[float, float]] = []                       # (time, psi)
        self.yaw_of: dict[int, float] = {}                               # seq -> psi, turn when current
        self.order: list[int] = []
        self.reached: dict[int, float] = {}
        self.done: dict[int, float] = {}
        self._new_leg()
        piece = brake(row[REF_VEL], row[REF_ACC], _positive("decel", decel))
        if piece is not None:
            self._track(Track.of([piece], self.pos))

    def _new_leg(self) -> None:
        self.leg_pts, self.leg_caps, self.leg_seqs = [self.pos.copy()], [], [[]]

    def _track(self, track: Track) -> None:
        self.moves.append((self.t, track.duration, track.knots, track))
        self.t += track.duration
        self.pos = track.end()
        self._new_leg()

    def resolve(self, pos) -> np.ndarray:
        """NaN components: those of where the leg so far ends."""
        pos = np.asarray(pos, float)
        return np.where(np.isnan(pos), self.leg_pts[-1], pos)

    def attach(self, seq: int) -> None:
        self.leg_seqs[-1].append(seq)

    def via(self, p, cap: float, seq: int | None = None) -> None:
        p = np.asarray(p, float)
        if len(self.leg_pts) > 1:
            a, b = self.leg_pts[-1] - self.leg_pts[-2], p - self.leg_pts[-1]
            if np.dot(a, b) < math.cos(math.radians(SHARP_TURN_DEG)) * np.linalg.norm(a) * np.linalg.norm(b):
                self.stop()
        if np.linalg.norm(p - self.leg_pts[-1]) >= SAME_POINT_M:
            self.leg_pts.append(p)
            self.leg_caps.append(cap)
            self.leg_seqs.append([])
        if seq is not None:
            self.attach(seq)

    def stop(self) -> None:
        """Fly the leg collected so far, to rest at its last point."""
        times = [0.0]
        if len(self.leg_pts) > 1:
            duration, nodes, motion, times = curve_motion(np.array(self.leg_pts), self.leg_caps, self.accel)
            self.moves.append((self.t, duration, nodes, motion))
        for seqs, t in zip(self.leg_seqs, times):
            for seq in seqs:
                self.mark(seq, self.t + t)
        if len(self.leg_pts) > 1:
            self.t += duration
            self.pos = self.leg_pts[-1]
        self._new_leg()

    def line(self, p, cap: float, seq: int | None = None) -> None:
        self.stop()
        self.via(p, cap, seq)
        self.stop()

    def hold(self, seconds: float, at: np.ndarray | None = None) -> None:
        """Stop, then hold for seconds where the leg ends, or at `at` (a jump)."""
        self.stop()
        if at is not None:
            self.pos = np.asarray(at, float)
            self._new_leg()
        if seconds > 0:
            self._track(Track.of([Piece.rest(seconds, 3)], self.pos))

    def mark(self, seq: int, t: float | None = None) -> None:
        self.reached[seq] = self.done[seq] = self.t if t is None else t

    def land(self, descent_speed: float, ground: float, seq: int | None = None) -> None:
        """Stop, then descend; seq is reached at the ground, done at the end."""
        self.stop()
        x, y, z = self.pos
        if z > ground:
            self.via((x, y, ground), descent_speed)
        if seq is not None:
            self.attach(seq)
        if z > ground - LAND_BELOW_M:
            self.via((x, y, ground - LAND_BELOW_M), descent_speed)
        self.stop()
        if seq is not None:
            self.done[seq] = self.t

    def rtl(self, home: np.ndarray, rtl_alt: float, speed: float, climb_speed: float,
            descent_speed: float, seq: int | None = None) -> None:
        self.stop()
        if self.pos[2] < home[2] + rtl_alt:
            self.line((self.pos[0], self.pos[1], home[2] + rtl_alt), climb_speed)
        self.line((home[0], home[1], self.pos[2]), speed)
        self.land(descent_speed, home[2], seq)

    def finish(self) -> Path:
        self.stop()
        switch_t = [0.0] + [float(self.done[s]) for s in self.order[:-1]]
        self.turns += [(t, self.yaw_of[s]) for t, s in zip(switch_t, self.order) if s in self.yaw_of]
        yaw, yaw_end = self._yaw_track()
        if yaw_end > self.t:
            self.hold(yaw_end - self.t)
        if not self.moves:       # nothing to fly: a short hold keeps the table non-empty
            self.hold(1.0)
        starts, coefs = [], []
        for t0, duration, nodes, motion in self.moves:
            tn = np.union1d(nodes, yaw.knots - t0)
            tn = np.concatenate([[0.0], tn[(tn > 1e-9) & (tn < duration - 1e-9)], [duration]])
            tn = tn[np.concatenate([[True], np.diff(tn) > 1e-9])]
            p, v, a = motion(tn)
            psi, r, ra = yaw(t0 + tn)
            coefs.append(_quintic(np.hstack([p, psi]), np.hstack([v, r]), np.hstack([a, ra]), np.diff(tn)))
            starts.append(t0 + tn[:-1])
        coef = _row_coefficients(np.concatenate(coefs))
        coef.setflags(write=False)
        final = np.zeros(NREF)
        final[REF_POS], final[REF_PSI] = self.pos, yaw.end()[0]
        return Path(float(self.t), tuple((s, float(self.reached[s])) for s in self.order),
                    np.concatenate(starts).tolist(), coef, final, switch_t, tuple(self.order))

    def _yaw_track(self) -> tuple[Track, float]:
        """Brake the start yaw rate, then the turns in time order, each after the last."""
        pieces, psi, t = [], float(self.row[REF_PSI]), 0.0
        first = brake([self.row[REF_PSI_RATE]], [0.0], YAW_ACCEL)
        if first is not None:
            pieces.append(first)
            t = first.duration
            psi += float(first.displacement()[0])
        for when, target in sorted(self.turns):
            if when > t:
                pieces.append(Piece.rest(when - t, 1))
                t = when
            turn = wrap_pi(target - psi)
            if abs(turn) > 1e-9:
                ramp, _ = profile([abs(turn)], [YAW_RATE], YAW_ACCEL)
                sign = math.copysign(1.0, turn)
                pieces += [Piece(pc.duration, sign * pc.v0, sign * pc.a0, sign * pc.v1, sign * pc.a1)
                           for pc in ramp]
                t += sum(pc.duration for pc in ramp)
                psi += turn
        return Track.of(pieces, [self.row[REF_PSI]]), t


def _quintic(y: np.ndarray, dy: np.ndarray, ddy: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Quintic Hermite coefficients (N-1, 6, n) in tau = t - t_k from values and two
    derivatives at N nodes: exact for polynomials of degree <= 5."""
    h = h[:, None]
    y0, y1, v0, v1, a0, a1 = y[:-1], y[1:], dy[:-1], dy[1:], ddy[:-1], ddy[1:]
    c3 = (20 * (y1 - y0) - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h ** 2) / (2 * h ** 3)
    c4 = (30 * (y0 - y1) + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h ** 2) / (2 * h ** 4)
    c5 = (12 * (y1 - y0) - 6 * (v1 + v0) * h - (a0 - a1) * h ** 2) / (2 * h ** 5)
    return np.stack([y0, v0, a0 / 2, c3, c4, c5], axis=1)


def _row_coefficients(c: np.ndarray) -> np.ndarray:
    """(K, 6, 4) quintics of [x y z psi] -> (K, 6, NREF) for the whole row (derivatives)."""
    d1 = np.arange(1, 6)[:, None]
    d2 = (np.arange(2, 6) * np.arange(1, 5))[:, None]
    out = np.zeros((c.shape[0], 6, NREF))
    out[:, :, REF_POS], out[:, :, REF_PSI] = c[:, :, 0:3], c[:, :, 3]
    out[:, :5, REF_VEL], out[:, :5, REF_PSI_RATE] = c[:, 1:, 0:3] * d1, c[:, 1:, 3] * d1[:, 0]
    out[:, :4, REF_ACC] = c[:, 2:, 0:3] * d2
    return out
