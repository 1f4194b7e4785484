"""One vehicle's plant as an object: physics state, the plant's clock, run-time faults.

Pure (no I/O, no clock). `step(w_cmd)` advances one period exactly as
`offline.simulate` does (the faults due at t are in force, then `dynamics.step`
over dt with `substeps` RK4 steps, rotor commands held), so a flight over the HIL
link matches the offline runner up to the float32 the wire carries.

Choices:
- The clock is an integer count of microseconds (`time_usec`): exact over any
  flight where a float sum of 0.002 drifts, and it is what ODOMETRY carries.
- A fault is due at the first period whose start time is >= its onset, the rule of
  FaultSchedule.apply (onsets are rounded up to the next whole µs, with FaultSchedule's
  1 ns tolerance). Due faults are activated as soon as the clock reaches them (after
  a step, at injection, at construction), so `truth()` at t already shows what the
  step from t uses: the same flight as applying them just before stepping.
- On one motor the latest onset wins; with equal onsets the later injection wins.
  An onset in the past means now.
- `clear` removes a motor's active fault and its pending ones: the motor is healthy
  until something new is injected.
- Sensor noise (optional, seeded) is added to the measured state only and drawn once
  per period, so a resent state carries the same measurement.
- The world (world.py) picks the physics: the paper's model on X, or the 6-DOF rigid body
  on its own state S (rigid_body.py), X then being S in the paper's layout (the yaw
  continued, body rates in X_P..X_R) for every reader. The true airframe is drawn from the
  world's uncertainty for this vehicle; the wind is the world's, sampled at each period's
  start and held over it.
- Payloads and GPS outages (events.py) are scheduled and announced as faults are. A payload
  changes the true body only (6-DOF: mass, CoM, inertia, rotor positions; paper plant: the
  mass, an offset refused); the state X stays that of the body's reference point (the
  airframe's own CoM: GPS, odometry and truth do not jump when the CoM does), S is the CoM's.
  At a pick-up or a drop every point of the body keeps its velocity (docs/world_models.md).
  A GPS outage stops delivering fixes (`gps_fixes` empty); the sensors keep running, so
  their noise after it is the noise without it.
"""
from __future__ import annotations

import bisect
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from firmware_py.airframe import Airframe, load_airframe
from firmware_py.frames import Home
from firmware_py.core.state import NX, X_ATT, X_POS, X_PSI, X_RATE, X_VEL, X_X, X_Y, X_Z
from sim_bridge.plant import dynamics, rigid_body
from sim_bridge.plant.body_state import S_POS, S_PZ, S_RATE, S_VEL
from sim_bridge.plant.events import GpsChange, GpsOutage, PayloadChange, check_payload
from sim_bridge.plant.faults import FAULT_KINDS, MotorFault
from sim_bridge.plant.sensors import REALISTIC, Sensors
from sim_bridge.plant.wind import Wind
from sim_bridge.plant.world import PAPER, World

# Paper-state indices of each noise group: X = [x x' y y' z z' phi phi' theta theta' psi psi'].
NOISE_GROUPS = {"pos": X_POS, "vel": X_VEL, "att": X_ATT, "rate": X_RATE}


def initial_state(x: float = 0.0, y: float = 0.0, z: float = 0.0, psi: float = 0.0) -> np.ndarray:
    """At rest at (x, y, z) with yaw psi, paper frame (z up; z = 0 is on the ground)."""
    if not all(math.isfinite(v) for v in (x, y, z, psi)):
        raise ValueError("start position and yaw must be finite")
    if z < 0:
        raise ValueError(f"start altitude must be >= 0 (z up), got {z:g}")
    s = np.zeros(NX)
    s[X_X], s[X_Y], s[X_Z], s[X_PSI] = x, y, z, psi
    return s


def noise_std(pos: float = 0.0, vel: float = 0.0, att: float = 0.0, rate: float = 0.0) -> np.ndarray:
    """Per-component std (NX) of the measurement noise from per-group values (SI units)."""
    std = np.zeros(NX)
    for name, value in (("pos", pos), ("vel", vel), ("att", att), ("rate", rate)):
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"noise std {name} must be a finite number >= 0, got {value!r}")
        std[list(NOISE_GROUPS[name])] = value
    return std


@dataclass(frozen=True)
class FaultEvent:
    """A fault that took effect (or a clear), a payload picked up or dropped, the GPS off or
    back, for the plant's STATUSTEXT."""
    time_usec: int
    motor: int                 # 1-4; 0 = all motors (clear) or none (payload, gps)
    kind: str                  # loe / off / stuck / clear / payload / drop / gps_off / gps_on
    loss: float = 0.0
    rotor_speed: float = 0.0   # a stuck rotor's speed (rad/s)
    mass_kg: float = 0.0       # payload picked up or dropped
    offset_flu: tuple = (0.0, 0.0, 0.0)

    @property
    def is_recovery(self) -> bool:
        """Back to health (announced as INFO, the rest as WARNING)."""
        return self.kind in ("clear", "gps_on")

    def text(self) -> str:
        who = "all motors" if self.motor == 0 else f"motor {self.motor}"
        at = f"at {self.time_usec / 1e6:.3f} s"
        if self.kind == "payload":
            x, y, z = self.offset_flu
            return f"Plant: payload {self.mass_kg:g} kg picked up at ({x:g}, {y:g}, {z:g}) m FLU {at}"
        if self.kind == "drop":
            return f"Plant: payload {self.mass_kg:g} kg dropped {at}"
        if self.kind in ("gps_off", "gps_on"):
            return f"Plant: GPS {'off (no fixes delivered)' if self.kind == 'gps_off' else 'back'} {at}"
        if self.kind == "clear":
            return f"Plant: {who} healthy {at}"
        if self.kind == "stuck":
            return f"Plant: {who} stuck at {self.rotor_speed:.0f} rad/s {at}"
        return f"Plant: {who} loss {self.loss * 100:.0f}% ({self.kind}) {at}"


class Truth(NamedTuple):
    """What AFTC_PLANT_TRUTH reports."""
    time_usec: int
    effectiveness: np.ndarray   # (4)
    rotor_speed: np.ndarray     # (4) rad/s
    fault_type: tuple[int, int, int, int]   # AFTC_FAULT_TYPE (index in FAULT_KINDS)
    stuck_mask: int
    status: int                 # dynamics.AIRBORNE / LANDED / CRASHED
    payload_kg: float = 0.0     # carried now
    payload_offset_flu: tuple = (0.0, 0.0, 0.0)
    gps_delivered: bool = True


class Plant:
    """One vehicle: X (1, NX), rotor speeds W (1, 4), status, faults, clock (µs)."""

    def __init__(self, airframe: Airframe | None = None, *, x0=None, period_usec: int = 2000,
                 substeps: int = 2, faults: Iterable[MotorFault] = (), noise=None,
                 noise_seed: int = 0, crash_speed_mps: float = 3.0, crash_angle_rad: float = 0.8,
                 world: World = PAPER, vehicle: int = 0, home: Home | None = None,
                 gps_outages: Iterable[GpsOutage] = ()):
        if int(period_usec) != period_usec or period_usec < 1:
            raise ValueError("period must be a whole number of microseconds >= 1")
        if int(substeps) != substeps or substeps < 1:
            raise ValueError("substeps must be an integer >= 1")
        self.airframe = airframe or load_airframe("pelican")
        self.world = world
        self.six_dof = world.plant == "6dof"
        self._true_af = world.true_airframe(self.airframe, vehicle)
        self._af = self._true_af.vector()
        self.period_usec = int(period_usec)
        self.dt = self.period_usec / 1_000_000       # == 1 / rate, as offline's dt
        self.substeps = int(substeps)
        self.crash_speed, self.crash_angle = crash_speed_mps, crash_angle_rad
        self.X = np.array([initial_state() if x0 is None else np.asarray(x0, float)])
        if self.X.shape != (1, NX) or not np.all(np.isfinite(self.X)):
            raise ValueError(f"initial state must be {NX} finite numbers")
        if self.six_dof:
            self.body = world.body(self.airframe, vehicle)        # the true body, unloaded
            self._bp = self.body.vector()
            self.S = rigid_body.body_state_of(self.X[0])[None].copy()
            self.wind = np.zeros((1, 3))
            self.specific_force = np.zeros((1, 3))
            if self.X[0, X_Z] <= 0.0:
                self.specific_force[0, 2] = self.body.gravity_mps2        # resting on its legs
        self.sensors = None                 # realistic: IMU, magnetometer, barometer, GPS
        self.reading = None                 # the period's HIL_SENSOR content
        self.gps_fixes: list = []           # fixes delivered this period (HIL_GPS)
        self.gps_delivered = True           # False during a GPS outage
        self.payload_kg, self.payload_offset = 0.0, (0.0, 0.0, 0.0)   # carried now
        self._com = np.zeros(3)             # CoM from the reference point, body FLU (6-DOF)
        self._com_offset = False            # _com != 0 (a Python bool: tested every step)
        if world.sensors == "realistic":
            self.sensors = Sensors(REALISTIC, dt=self.dt, seed=world.sensor_seed, vehicle=vehicle, home=home)
        self._wind = Wind(world.wind, seed=world.wind_seed, vehicle=vehicle) if world.windy else None
        self.W = np.zeros((1, 4))
        self._w_cmd = np.zeros((1, 4))
        self.eff = np.ones((1, 4))
        self.stuck = np.zeros((1, 4), dtype=np.bool_)
        self.stuck_w = np.zeros((1, 4))
        self._kind = ["loe"] * 4                       # active fault kind per motor
        on_ground = self.X[0, X_Z] <= 0.0
        self.status = np.array([dynamics.LANDED if on_ground else dynamics.AIRBORNE], dtype=np.int64)
        self.time_usec = 0
        self._pending: list[tuple[int, int, object]] = []   # (onset µs, order, event), sorted
        self._order = 0
        self._events: list[FaultEvent] = []
        if noise is not None:
            noise = np.broadcast_to(np.asarray(noise, float), (NX,)).copy()
            if not (np.all(np.isfinite(noise)) and np.all(noise >= 0)):
                raise ValueError("noise std must be finite and >= 0")
        self._noise = noise if noise is not None and np.any(noise > 0) else None
        self._rng = np.random.default_rng(noise_seed)
        for fault in faults:
            self._schedule(fault)
        gps_outages = tuple(gps_outages)
        if gps_outages and self.sensors is None:
            raise ValueError("a GPS outage needs realistic sensors (--sensors realistic): ideal ones send no GPS")
        for outage in gps_outages:
            for change in outage.changes:
                self._schedule(change)
        self._activate_due()
        self._measure()

    @property
    def time_s(self) -> float:
        return self.time_usec / 1_000_000

    def step(self, w_cmd) -> None:
        """Advance one period with rotor commands w_cmd (4, rad/s, held over the period)."""
        self._w_cmd[0] = w_cmd
        if self.six_dof:
            if self._wind is not None:
                s = self.S[0]
                self.wind[0] = self._wind.step(self.time_usec, self.dt, s[S_PZ], s[list(S_VEL)])
            rigid_body.step6(self.S, self.W, self._w_cmd, (self.eff, self.stuck, self.stuck_w), self.status,
                             self._bp, self.wind, self.specific_force, self.dt, self.substeps,
                             self.crash_speed, self.crash_angle)
            self._reference_state()
        else:
            dynamics.step(self.X, self.W, self._w_cmd, self.eff, self.stuck, self.stuck_w, self.status,
                          self._af, self.dt, self.substeps, self.crash_speed, self.crash_angle)
        self.time_usec += self.period_usec
        self._activate_due()
        self._measure()

    def inject(self, motor: int, loss: float, kind: str = "loe", onset_s: float | None = None) -> MotorFault:
        """Schedule a fault (onset None or past: now). ValueError if a value is invalid."""
        onset = self.time_s if onset_s is None else max(float(onset_s), self.time_s)
        if kind == "off":
            loss = 1.0
        fault = MotorFault(motor, float(loss), onset, kind)
        self._schedule(fault)
        self._activate_due()
        return fault

    def clear(self, motor: int = 0) -> None:
        """Make a motor (1-4) or all (0) healthy now, dropping its pending faults too."""
        if motor not in range(5):
            raise ValueError(f"motor must be 0 (all) or 1-4, got {motor!r}")
        motors = range(1, 5) if motor == 0 else (motor,)
        for m in motors:
            self.eff[0, m - 1] = 1.0
            self.stuck[0, m - 1] = False
            self._kind[m - 1] = "loe"
        self._pending = [p for p in self._pending if not (isinstance(p[2], MotorFault) and p[2].motor in motors)]
        self._events.append(FaultEvent(self.time_usec, motor, "clear"))

    def payload(self, mass_kg: float, offset_flu=(0.0, 0.0, 0.0), onset_s: float | None = None) -> PayloadChange:
        """Schedule picking up a point mass (kg) at offset_flu (m, body FLU, from the reference
        point); mass 0 drops what is carried. Onset None or past: now. ValueError (naming the
        values) if it cannot happen: see events.py."""
        onset = self.time_s if onset_s is None else max(float(onset_s), self.time_s)
        change = PayloadChange(mass_kg, offset_flu, onset)
        if not self.six_dof and any(change.offset_flu):
            raise ValueError(f"payload offset {list(change.offset_flu)} m: the paper plant has no centre of "
                             "mass to move (it takes the mass only, at offset 0,0,0; --plant 6dof models the offset)")
        planned = [p for p in self._pending if isinstance(p[2], PayloadChange)]
        onset_usec = _usec(onset)
        if planned and planned[-1][0] > onset_usec:
            raise ValueError(f"a payload change is already scheduled at {planned[-1][0] / 1e6:g} s, "
                             f"after {onset:g} s: schedule this one after it")
        carried = planned[-1][2].mass_kg if planned else self.payload_kg
        check_payload(change, carried, **self._lift())
        self._schedule(change)
        self._activate_due()
        return change

    def drop_payload(self, onset_s: float | None = None) -> PayloadChange:
        """Schedule dropping what is carried (ValueError if nothing will be)."""
        return self.payload(0.0, onset_s=onset_s)

    def set_gps(self, on: bool, onset_s: float | None = None) -> GpsChange:
        """Schedule the GPS fixes' delivery off (an outage) or on again; onset None or past: now."""
        if self.sensors is None:
            raise ValueError("no GPS to switch: the plant has ideal sensors (ODOMETRY); --sensors realistic sends HIL_GPS")
        onset = self.time_s if onset_s is None else max(float(onset_s), self.time_s)
        change = GpsChange(bool(on), onset)
        self._schedule(change)
        self._activate_due()
        return change

    def _lift(self) -> dict:
        """What check_payload needs of the true vehicle, unloaded."""
        if self.six_dof:
            b = self.body
            return dict(mass_kg=b.mass_kg, thrust_max_n=float(b.b.sum()) * b.omega_max_rad_s ** 2,
                        gravity=b.gravity_mps2, arm_m=float(np.linalg.norm(b.motor_pos_m, axis=1).max()))
        a = self._true_af
        return dict(mass_kg=a.mass_kg, thrust_max_n=4 * a.thrust_coeff_b * a.omega_max_rad_s ** 2,
                    gravity=a.gravity_mps2, arm_m=a.arm_length_m)

    def drain_events(self) -> list[FaultEvent]:
        events, self._events = self._events, []
        return events

    def measured(self) -> np.ndarray:
        """The state the sensors report (NX): truth plus noise if any."""
        return self._meas.copy()

    @property
    def state(self) -> np.ndarray:
        """The true state (NX)."""
        return self.X[0].copy()

    def truth(self) -> Truth:
        eff = self.eff[0].copy()
        kinds = tuple(FAULT_KINDS.index(k) for k in self._kind)
        mask = sum(1 << j for j in range(4) if self.stuck[0, j])
        return Truth(self.time_usec, eff, self.W[0].copy(), kinds, mask, int(self.status[0]),
                     self.payload_kg, self.payload_offset, self.gps_delivered)

    def _schedule(self, event) -> None:
        bisect.insort(self._pending, (_usec(event.onset_s), self._order, event), key=lambda p: p[:2])
        self._order += 1

    def _activate_due(self) -> None:
        while self._pending and self._pending[0][0] <= self.time_usec:
            event = self._pending.pop(0)[2]
            if isinstance(event, PayloadChange):
                self._carry(event)
            elif isinstance(event, GpsChange):
                self.gps_delivered = event.on
                self._events.append(FaultEvent(self.time_usec, 0, "gps_on" if event.on else "gps_off"))
            else:
                self._fault(event)

    def _carry(self, change: PayloadChange) -> None:
        """The true body with the change's payload (or none). 6-DOF: the CoM moves to
        c = m r / (M + m) from the reference point; S, the CoM's state, moves with it, every
        body point keeping its velocity (p += R dc, v += R (w x dc))."""
        event = FaultEvent(self.time_usec, 0, "drop" if change.is_drop else "payload",
                           mass_kg=self.payload_kg if change.is_drop else change.mass_kg,
                           offset_flu=self.payload_offset if change.is_drop else change.offset_flu)
        m, r = change.mass_kg, np.array(change.offset_flu)
        self.payload_kg, self.payload_offset = m, change.offset_flu
        if not self.six_dof:
            self._af = self._true_af.with_(mass_kg=self._true_af.mass_kg + m).vector()
        else:
            loaded = self.body.with_payload(m, r) if m > 0 else self.body
            com = m * r / (self.body.mass_kg + m)
            dc, s = com - self._com, self.S[0]
            rot = self._rotation()
            s[list(S_POS)] += rot @ dc
            s[list(S_VEL)] += rot @ np.cross(s[list(S_RATE)], dc)
            self._com, self._bp = com, loaded.vector()
            self._com_offset = bool(np.any(com != 0.0))
            self._reference_state()
        self._events.append(event)

    def _rotation(self) -> np.ndarray:
        return np.array(rigid_body.rotation(self.S[0])).reshape(3, 3)

    def _reference_state(self) -> None:
        """X of S: the paper's layout, at the reference point (the CoM less R c)."""
        rigid_body.paper_states(self.S, self.X)
        if self._com_offset:
            rot, x = self._rotation(), self.X[0]
            x[list(X_POS)] -= rot @ self._com
            x[list(X_VEL)] -= rot @ np.cross(self.S[0, list(S_RATE)], self._com)

    def _fault(self, fault: MotorFault) -> None:
        j = fault.motor - 1
        if fault.kind == "stuck":
            self.stuck[0, j] = True
            self.stuck_w[0, j] = self.W[0, j]
            self.eff[0, j] = 1.0
        else:
            self.stuck[0, j] = False
            self.eff[0, j] = fault.effectiveness
        self._kind[j] = fault.kind
        self._events.append(FaultEvent(self.time_usec, fault.motor, fault.kind, fault.loss,
                                       float(self.W[0, j])))

    def _measure(self) -> None:
        x = self.X[0]
        if self.sensors is not None:
            self.reading = self.sensors.step(self.time_usec, x, self.specific_force[0])
            fixes = self.sensors.due(self.time_usec)       # taken (and drawn) whether delivered or not
            self.gps_fixes = fixes if self.gps_delivered else []
        self._meas = x.copy() if self._noise is None else x + self._noise * self._rng.standard_normal(NX)


def _usec(onset_s: float) -> int:
    """An onset's µs: ceil with FaultSchedule's 1 ns tolerance (0.005 s -> 5000 µs despite
    float rounding)."""
    return math.ceil(onset_s * 1e6 - 1e-3)
