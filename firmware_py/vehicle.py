"""The autopilot's logic without I/O: commander, navigator host and the AFTC core.

`Vehicle.control(t, x)` runs one control period: the measured state in, rotor
commands out. Commands from a ground station (arm, modes, takeoff, land, return,
mission start, reposition, speed) change the mode and the reference path; they
answer None when done or a reason string when refused. Nothing here reads a
clock or a socket: the shell (`firmware_py/autopilot.py`) passes time in, and the
offline runner can fly the very same object.

Choices:
- The core is started afresh at each arming (observer, integrals, FDI), so a
  flight does not depend on what happened on the ground before it.
- Disarmed, the rotors are commanded 0 and the core is not stepped.
- Reference paths are built from the current reference row, so a mode change in
  flight continues the position and velocity of the reference it replaces.
- After takeoff and at the end of a mission that does not land, the vehicle holds
  (PX4's behaviour). A landing ends with touchdown detection and auto-disarm.
- A fault detected by the observer raises a STATUSTEXT, sets the system status
  CRITICAL and, per FS_FAULT_ACTION, may change mode; the reconfiguration itself
  is the core's job.
- The plant's state lost while armed (`plant_lost`) is an emergency for every
  FS_PLANT_ACTION, for as long as it is lost: system status EMERGENCY, which the
  heartbeat repeats (the one STATUSTEXT can be missed). Motors off also disarms; the
  emergency then stays until the state is back (`plant_regained`), since there is
  nothing left to be in emergency about once a disarmed vehicle has its state again
  (it can be armed on the ground again).
- GPS lost while armed on sensors (no fix fused by the estimator for FS_GPS_TIMEOUT s of
  sensor time, counted from arming at the earliest): a CRITICAL STATUSTEXT, system status
  CRITICAL while it lasts and, in the air, FS_GPS_ACTION (continue, hold, land), flown on the
  dead-reckoned estimate; missions, returns and takeoffs are refused until a fix is fused
  again. The action is latched as PX4's failsafes are: GPS back is reported, the vehicle goes
  on landing (or holding) until a mode is commanded.
- A plant back on a new timeline (restarted) is taken back from where the vehicle
  is, not from the controller's memory of before the outage: the core afresh as at
  arming, the reference at the measured position and velocity (at most the speed in
  force), then the current mode from there (hold: a straight flight back to the
  point it was holding; the other modes rebuild their path). A plant that only
  stalled, its clock standing still with its state (lockstep), continues as it was.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.core.config import CoreConfig
from firmware_py.core.estimator_config import EstimatorConfig
from firmware_py.core.fdi import ESTIMATE_TAU_S
from firmware_py.core.flight_core import (D_ATT, D_INJ, D_S, D_U, D_FAPP, D_FFILT, ND, CoreState, FlightCore,
                                          fdi_outputs)
from firmware_py.core.reference import NREF, REF_POS, REF_PSI, REF_VEL, REF_VZ, REF_X, REF_Y, REF_Z
from firmware_py.core.rotor_loss import GO, HOLD, LANDED, OFF, RL_LOST, RL_PHASE, RL_SPIN, RL_TGT
from firmware_py.core.state import NX, X_PHI, X_PSI, X_THETA, X_VEL, X_VZ, X_X, X_Y, X_Z
from firmware_py.estimation import StateEstimation
from firmware_py.fdi_plugin import PluggedDetector
from firmware_py.frames import Home
from firmware_py.health import ACCEL, AHRS, BARO, GPS, GYRO, MAG, HealthInputs, sensor_bits
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil_sensors import FIELDS_ACCEL, FIELDS_GYRO, FIELDS_MAG, FIELDS_PRESSURE_ALT
from firmware_py.mavlink.mission import MissionItem
from firmware_py.mavlink.telemetry import VehicleSnapshot, fault_text
from firmware_py.nav.path import (Path, goto_path, hold_path, land_path, mission_path, rtl_path,
                                  takeoff_path)
from firmware_py.nav.plan import NavItem, PlanError, plan_from_items
from firmware_py.mavlink.params import ParamTable
from firmware_py.params.binding import (core_config_from, estimator_config_from, failsafe_settings_from,
                                       nav_settings_from)
from firmware_py.params.settings import FailsafeSettings, NavSettings, PlantAction

MAX_TILT_TO_ARM = 0.35           # rad: refuse to arm a vehicle lying on its side
MAX_ALT_TO_ARM = 0.5             # m above home: arm on the ground only
TOUCHDOWN_ALT = 0.08             # m: below this, slow and pressing down = landed
TOUCHDOWN_SPEED = 0.15           # m/s
TOUCHDOWN_HOLD_S = 0.5
AIRBORNE_ALT = 0.3               # m: landed state "in air" above this
FAULT_ACTIONS = ("continue", "hold", "land", "rtl")
PLANT_LOST = "plant state lost"  # the emergency of a plant lost while armed
GPS_MODES_REFUSED = ("mission", "rtl", "takeoff")   # modes refused while GPS is lost
_SENSOR_FIELDS = (("gyro", FIELDS_GYRO), ("accel", FIELDS_ACCEL), ("mag", FIELDS_MAG),
                  ("baro", FIELDS_PRESSURE_ALT))


@dataclass(frozen=True)
class VehicleConfig:
    core: CoreConfig
    airframe: Airframe
    nav: NavSettings
    failsafe: FailsafeSettings
    home: Home = field(default_factory=Home)
    control_hz: float = 500.0
    arm_checks: bool = True
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)


def vehicle_config(table: ParamTable, airframe: Airframe, home: Home) -> VehicleConfig:
    """The vehicle's configuration from its parameter table (one source for every setting)."""
    values = table.values()
    return VehicleConfig(core=core_config_from(values), airframe=airframe,
                         nav=nav_settings_from(values), failsafe=failsafe_settings_from(values),
                         home=home, control_hz=float(values["LOOP_RATE"]),
                         arm_checks=bool(values["COM_ARM_CHECKS"]), estimator=estimator_config_from(values))


class Vehicle:
    def __init__(self, cfg: VehicleConfig, detector: PluggedDetector | None = None):
        """detector: a detector plug-in in the loop of this one vehicle (fdi_plugin.py), if any."""
        self.cfg = cfg
        self.dt = 1.0 / cfg.control_hz
        self.core = FlightCore(cfg.core, cfg.airframe, self.dt)
        self.cstate = CoreState.new(1)
        self.detector = detector
        self.armed = False
        self.mode = "hold"
        self.t = 0.0
        self.x: np.ndarray | None = None
        self.plant_ok = False
        self.gcs_ok = False
        self.emergency = ""
        self.items: tuple[MissionItem, ...] = ()
        self.plan: tuple[NavItem, ...] = ()
        self.plan_error: str | None = None
        self.mission_seq = 0
        self.speed = cfg.nav.speed_m_s
        self._path: Path | None = None
        self._path_t0 = 0.0
        self._path_kind = ""
        self._path_first = 0
        self._reached_sent = -1
        self._airborne = False
        self._touchdown_s = 0.0
        self._fault_reported = False
        self._isolated_reported = np.zeros(4, dtype=bool)
        self._retake = False             # the plant came back restarted: next period retakes
        self._takeoff_alt = cfg.nav.takeoff_alt_m
        self._ref = np.zeros(NREF)
        self._w = np.zeros(4)
        self._diag = np.zeros((1, ND))
        self._X = np.zeros((1, NX))
        self._ACC = np.full((1, 3), np.nan)      # the estimator's specific force (NaN on the exact state)
        self._REF = np.zeros((1, NREF))
        self._W = np.zeros((1, 4))
        self.events: list[tuple[str, object]] = []   # ("text", (severity, str)), ("reached", seq), ("log", str)
        self.estimation: StateEstimation | None = None   # flying on sensors (estimation.py)
        self._sensor_t = -math.inf       # newest sensor sample's time (the estimator's clock)
        self._seen = {name: math.nan for name in ("gyro", "accel", "mag", "baro", "gps")}
        self._gps_pending = False        # a HIL_GPS came since the last sensor sample
        self._armed_at = -math.inf       # sensor time of the arming
        self._gps_lost_at: float | None = None   # sensor time GPS was declared lost, while it is
        self._rotor_lost = -1            # the rotor the core found lost (rotor_loss.py), said once

    # ---- the control period -------------------------------------------------
    def control(self, t: float, x: np.ndarray) -> np.ndarray:
        """One control period at time t on measured state x (NX): rotor commands (4, rad/s).
        The first state counts as the plant's (for a caller that does not call
        plant_regained itself)."""
        if not self.plant_ok:
            self.plant_regained()
        self.t, self.x = float(t), x
        if not self.armed:
            self._w[:] = 0.0
            self._ref = self._rest_row(x)
            return self._w
        if self._retake:
            self._retake_from(x)
        if self._path is None:
            self._set_path("hold", hold_path(self._ref, self.cfg.nav.accel_m_s2), 0)
        tau = self.t - self._path_t0
        self._ref = self._path.ref(tau)
        self._X[0] = x
        if self.estimation is not None:
            self._ACC[0] = self.estimation.specific_force
        self._REF[0] = self._ref
        self.core.step(self.cstate, self._X, self._ACC, self._REF, self.t, self._W, self._diag)
        self._w[:] = self._W[0]
        if self.detector is not None:
            self._plug_in()
        if self.cstate.rl[0, RL_PHASE] != OFF:
            self._rotor_loss()             # the core flies the recovery: no path, no failsafe
            return self._w
        self._progress(tau)
        self._landing_check(x)
        self._fault_check()
        self._gps_check()
        return self._w

    def _rotor_loss(self) -> None:
        """A total rotor loss, the core flying its relaxed hover (rotor_loss.py): the mode and
        the texts once, the target as the reference, disarmed once it has landed."""
        rl = self.cstate.rl[0]
        if self._rotor_lost < 0:
            self._rotor_lost = int(rl[RL_LOST])
            self._fault_reported = True
            self._isolated_reported[self._rotor_lost] = True
            self.mode = "rotor_loss"
            self._path, self._path_kind = None, ""
            how = "holding" if self.cfg.core.rotor_loss == "hold" else "holding, then landing"
            self._text(aftc.MAV_SEVERITY_EMERGENCY, f"Motor {self._rotor_lost + 1} lost: spinning, no yaw, {how}")
            self._text(aftc.MAV_SEVERITY_INFO, f"Relaxed hover on 3 rotors, spin {abs(rl[RL_SPIN]):.0f} rad/s")
        self._ref[REF_POS] = rl[RL_TGT:RL_TGT + 3]
        self._ref[REF_VEL] = 0.0
        if rl[RL_PHASE] == LANDED:
            self._text(aftc.MAV_SEVERITY_INFO, f"Landed on 3 rotors after losing motor {self._rotor_lost + 1}, disarmed")
            self._disarm()

    @property
    def rotor_lost(self) -> int | None:
        """The rotor (1-4) found lost altogether while the vehicle recovers from it, else None."""
        return self._rotor_lost + 1 if self._rotor_lost >= 0 and self.armed else None

    def sense(self, t: float, gyro, accel, mag, pressure_alt_m: float, fields: int) -> np.ndarray:
        """One control period on the sensors (HIL_SENSOR): the estimator's state, then
        `control` on it; rotors at rest until the estimator has a state."""
        x = self.estimate(t, gyro, accel, mag, pressure_alt_m, fields)
        if x is not None:
            return self.control(t, x)
        self._w[:] = 0.0
        return self._w

    def estimate(self, t: float, gyro, accel, mag, pressure_alt_m: float, fields: int) -> np.ndarray | None:
        """The estimator's step on one sensor sample: the state to fly on, None before alignment."""
        if self.estimation is None:
            self.estimation = StateEstimation(self.cfg.estimator)
        if not self.plant_ok:
            self.plant_regained()
        self.t = float(t)
        self._sensor_t = max(self._sensor_t, self.t)
        for name, bits in _SENSOR_FIELDS:
            if fields & bits:
                self._seen[name] = self.t
        if self._gps_pending:
            self._seen["gps"], self._gps_pending = self.t, False
        levelled = self.estimation.ekf.levelled
        x = self.estimation.step(t, gyro, accel, mag, pressure_alt_m, fields, at_rest=not self.armed)
        if self.estimation.ekf.levelled != levelled:
            self._level_text()
        return x

    def _level_text(self) -> None:
        ekf = self.estimation.ekf
        if ekf.levelled > 0:
            bx, by = ekf.accel_bias[:2]
            self._text(aftc.MAV_SEVERITY_INFO, f"Level calibration: accel bias {bx:+.3f} {by:+.3f} m/s^2")
        else:
            self._text(aftc.MAV_SEVERITY_WARNING, "Ground not level: level calibration refused")

    def gps(self, pos_enu, vel_enu, eph_m: float, epv_m: float) -> None:
        """A GPS fix (HIL_GPS) that has just arrived: fused with the next sensor period."""
        if self.estimation is None:
            self.estimation = StateEstimation(self.cfg.estimator)
        self.estimation.gps(pos_enu, vel_enu, eph_m, epv_m)
        self._gps_pending = True

    @property
    def settling(self) -> bool:
        """On the ground waiting for the estimator to converge (lockstep: keep time running)."""
        return not self.armed and self.estimation is not None and self.estimation.settling

    def warm_up(self) -> None:
        """Run the compiled core once on a scratch state (loading its cache takes ~0.5 s),
        and import what the navigator imports on first use (scipy.interpolate, 0.5 s, for a
        curved mission), so that no control period of a flight pays for either."""
        import scipy.interpolate  # noqa: F401
        self.core.step(CoreState.new(1), np.zeros((1, NX)), np.full((1, 3), np.nan), np.zeros((1, NREF)), 0.0,
                       np.zeros((1, 4)), np.zeros((1, ND)))

    def _progress(self, tau: float) -> None:
        if self._path_kind == "mission":
            reached = self._path.reached
            while self._next_reach < len(reached) and tau >= reached[self._next_reach][1]:
                seq = reached[self._next_reach][0]
                self._next_reach += 1
                if seq > self._reached_sent:
                    self._reached_sent = seq
                    self.events.append(("reached", seq))
            self.mission_seq = max(self.mission_seq, self._path.item_at(tau))
            if tau > self._path.duration and not self._lands(self._path_kind):
                self._text(aftc.MAV_SEVERITY_INFO, "Mission finished, holding")
                self._switch("hold")
        elif self._path_kind == "takeoff" and tau > self._path.duration:
            self._switch("hold")

    def _lands(self, kind: str) -> bool:
        if kind in ("land", "rtl"):
            return True
        return kind == "mission" and bool(self.plan) and self.plan[-1].kind in ("land", "rtl")

    def _landing_check(self, x: np.ndarray) -> None:
        if x[X_Z] > AIRBORNE_ALT:
            self._airborne = True
        pressing_down = self._ref[REF_Z] < x[X_Z] + 0.01 and self._lands(self._path_kind)
        if self._airborne and pressing_down and x[X_Z] < TOUCHDOWN_ALT and abs(x[X_VZ]) < TOUCHDOWN_SPEED:
            self._touchdown_s += self.dt
            if self._touchdown_s >= TOUCHDOWN_HOLD_S:
                self._text(aftc.MAV_SEVERITY_INFO, "Landing detected, disarmed")
                if self._path_kind == "mission":
                    self.mission_seq = len(self.items) - 1 if self.items else 0
                self._disarm()
        else:
            self._touchdown_s = 0.0

    def gps_age(self) -> float:
        """Sensor time since the estimator last fused a GPS fix, counted from the arming at the
        earliest (inf without an estimator)."""
        if self.estimation is None:
            return math.inf
        fused = self.estimation.t_gps_fused
        return self._sensor_t - max(fused if math.isfinite(fused) else -math.inf, self._armed_at)

    def _gps_check(self) -> None:
        """The GPS-loss failsafe (FS_GPS_TIMEOUT, FS_GPS_ACTION), every armed control period."""
        if self.estimation is None:
            return
        fs = self.cfg.failsafe
        age = self.gps_age()
        if self._gps_lost_at is None:
            if fs.gps_timeout_s > 0 and age > fs.gps_timeout_s:
                self._gps_lost_at = self._sensor_t
                action = FAULT_ACTIONS[fs.gps_action]
                acts = action != "continue" and self._airborne
                self._text(aftc.MAV_SEVERITY_CRITICAL,
                           f"GPS lost {age:.1f} s" + (f": {action} on dead reckoning" if acts else ""))
                if acts:
                    self._switch(action)
        elif self._sensor_t - age > self._gps_lost_at:      # fused (sensor_t - age) since declared lost
            self._gps_lost_at = None
            latched = self.mode in ("hold", "land") and FAULT_ACTIONS[fs.gps_action] == self.mode
            self._text(aftc.MAV_SEVERITY_NOTICE, "GPS regained" + (f", {self.mode} latched" if latched else ""))

    @property
    def gps_lost(self) -> bool:
        return self._gps_lost_at is not None

    def _plug_in(self) -> None:
        """The detector plug-in's period, contained; its failure said once, the bundled detector on."""
        self.detector.after_period(self.cstate, self.t, self._diag)
        for t, _, why, tb in self.detector.new_failures():
            text = (f"FDI plug-in {self.detector.name} {why}; "
                    f"the bundled {self.cfg.core.fdi_method} detector flies on")
            self._text(aftc.MAV_SEVERITY_ERROR, text)
            self.events.append(("log", f"t = {t:.3f} s: {text}" + (f"\n{tb}" if tb else "")))

    def _fault_check(self) -> None:
        fdi = fdi_outputs(self.cstate, 0)
        if not fdi.detected:                         # nothing detected (isolation implies detection)
            return
        if (not self._fault_reported and not fdi.plugged and self.cfg.core.fdi_method == "residual"
                and self.t < fdi.t_detect + ESTIMATE_TAU_S):
            return             # the residual detector's estimate rises for ESTIMATE_TAU_S after isolating
        iso = fdi.isolated
        if self._fault_reported and iso.sum() == self._isolated_reported.sum():
            return
        if not self._fault_reported:
            self._fault_reported = True
            motors = np.flatnonzero(iso)
            est = fdi.estimate
            motor = int(motors[0]) + 1 if motors.size else int(np.argmax(est)) + 1
            self._text(aftc.MAV_SEVERITY_CRITICAL,
                       fault_text(motor, float(est[motor - 1]), self.cfg.core.reconfig))
            action = FAULT_ACTIONS[self.cfg.failsafe.fault_action]
            if action != "continue":
                self._text(aftc.MAV_SEVERITY_WARNING, f"Fault failsafe: {action}")
                self._switch(action)
        for j in np.flatnonzero(iso & ~self._isolated_reported):
            self._isolated_reported[j] = True
            if self._fault_reported and j != int(np.flatnonzero(iso)[0]):
                self._text(aftc.MAV_SEVERITY_CRITICAL,
                           f"Motor {j + 1} also isolated, loss {100 * fdi.estimate[j]:.0f}%")

    # ---- commands ------------------------------------------------------------
    def arm(self, force: bool = False) -> str | None:
        if self.armed:
            return None
        if not force and self.cfg.arm_checks:
            why = self.prearm_failure()
            if why:
                return why
        if self.x is None:
            return "no vehicle state yet"
        self.armed = True
        self._armed_at, self._gps_lost_at = self._sensor_t, None
        self._restart_core(self.x)
        self._ref = self._rest_row(self.x)
        self._text(aftc.MAV_SEVERITY_INFO, "Armed")
        self._switch(self.mode)          # (re)build the path of the current mode from rest
        return None

    def prearm_failure(self) -> str | None:
        if self._rotor_lost >= 0:
            return f"motor {self._rotor_lost + 1} lost"
        x = self.x
        if self.estimation is not None:
            ok, why = self.estimation.ready()
            if not ok:
                return why
            why = self._sensor_failure()
            if why:
                return why
        if x is None or not self.plant_ok:
            return "no vehicle state (plant not running?)"
        if abs(x[X_PHI]) > MAX_TILT_TO_ARM or abs(x[X_THETA]) > MAX_TILT_TO_ARM:
            return "vehicle not level"
        if x[X_Z] > MAX_ALT_TO_ARM:
            return "not on the ground"
        if self.emergency:
            return self.emergency
        if self.mode == "mission":
            if not self.plan:
                return self.plan_error or "no mission"
        return None

    def disarm(self, force: bool = False) -> str | None:
        if not self.armed:
            return None
        if not force and self.x is not None and self.x[X_Z] > AIRBORNE_ALT:
            return "in the air (force to disarm)"
        self._disarm()
        return None

    def _disarm(self) -> None:
        self.armed = False
        self._path = None
        self._path_kind = ""
        self._text(aftc.MAV_SEVERITY_INFO, "Disarmed")

    def set_mode(self, mode: str) -> str | None:
        if mode == "rotor_loss":
            return "rotor loss mode is the autopilot's own, on a total rotor loss"
        if self.rotor_lost is not None:
            if mode != "land":
                return "rotor lost: land only"
            rl = self.cstate.rl[0]
            if rl[RL_PHASE] == HOLD:
                rl[RL_PHASE] = GO          # the recovery's landing, from where it holds
            return None
        if self.gps_lost and mode in GPS_MODES_REFUSED:
            return "GPS lost: hold or land only"
        if mode == "mission" and not self.plan:
            return self.plan_error or "no mission"
        if mode == "takeoff" and self.armed and self._airborne:
            return "already flying"
        self._switch(mode)
        return None

    def takeoff(self, altitude: float | None = None) -> str | None:
        if self.rotor_lost is not None:
            return "rotor lost: land only"
        if altitude is not None and not (math.isfinite(altitude) and 0.5 <= altitude <= 100.0):
            return "takeoff altitude must be within [0.5, 100] m"
        if self.armed and self._airborne:
            return "already flying"
        if self.gps_lost:
            return "GPS lost: hold or land only"
        self._takeoff_alt = altitude if altitude is not None else self.cfg.nav.takeoff_alt_m
        self._switch("takeoff")
        return None

    def start_mission(self, first: int = 0) -> str | None:
        if self.rotor_lost is not None:
            return "rotor lost: land only"
        if not self.plan:
            return self.plan_error or "no mission"
        if self.gps_lost:
            return "GPS lost: hold or land only"
        if not 0 <= first < len(self.items):
            return f"mission item {first} out of range"
        self.mission_seq = first
        self._resume_speed(first)
        self._switch("mission")
        return None

    def _resume_speed(self, first: int) -> None:
        """Entering a mission at `first`: the speed its DO_CHANGE_SPEED items set before it."""
        for item in self.plan[:first]:
            if item.kind == "speed" and item.speed > 0:
                self.speed = item.speed
            elif item.kind == "speed" and item.speed == -2.0:
                self.speed = self.cfg.nav.speed_m_s

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT (already validated by the mission protocol)."""
        self.mission_seq = seq
        self._resume_speed(seq)
        if self.mode == "mission":
            self._switch("mission")

    def reposition(self, target: np.ndarray, speed: float | None = None) -> str | None:
        if self.rotor_lost is not None:
            return "rotor lost: land only"
        if not self.armed or not self._airborne:
            return "not flying"
        if not np.all(np.isfinite(target)) or target[2] < 0.5:
            return "target must be finite and at least 0.5 m above home"
        self.mode = "hold"
        self._goto(target, speed if speed and speed > 0 else self.speed)
        return None

    def _goto(self, target: np.ndarray, speed: float, yaw: float = math.nan) -> None:
        """Hold mode's path to a point: from the reference, straight there, held."""
        self._set_path("goto", goto_path(self._ref, target, speed, self.cfg.nav.accel_m_s2, yaw=yaw), 0)

    def change_speed(self, speed: float) -> str | None:
        if not (math.isfinite(speed) and 0.1 <= speed <= 20.0):
            return "speed must be within [0.1, 20] m/s"
        self.speed = speed
        if self.mode == "mission" and self.armed:
            self._switch("mission", from_seq=self._path.item_at(self.t - self._path_t0))
        return None

    def set_mission(self, items: tuple[MissionItem, ...]) -> str | None:
        """A newly uploaded mission; a reason if it cannot be flown (it stays stored)."""
        self.items = tuple(items)
        self.mission_seq = 0
        try:
            self.plan = plan_from_items(self.items, self.cfg.home) if self.items else ()
            self.plan_error = None if self.items else "no mission"
        except PlanError as err:
            self.plan, self.plan_error = (), f"mission item {err.seq}: {err.reason}"
        if self.mode == "mission" and self.armed:
            self._switch("hold")
        return self.plan_error if self.items else None

    def reconfigure(self, cfg: VehicleConfig) -> None:
        """New parameters: gains apply from the next period, navigation from the next path."""
        self.cfg = cfg
        self.core = FlightCore(cfg.core, cfg.airframe, self.dt)

    def reference_position(self) -> np.ndarray:
        """Where the reference is now (the vehicle's position when disarmed)."""
        return self._ref[REF_POS].copy()

    def plant_lost(self) -> None:
        """The plant's state stopped arriving (the node's failsafe timer). Armed, an
        emergency until plant_regained whatever FS_PLANT_ACTION: motors off disarms,
        hold the last command keeps the rotors at it (the node stops stepping the core)."""
        if not self.plant_ok:
            return
        self.plant_ok = False
        self._text(aftc.MAV_SEVERITY_EMERGENCY, "Plant state lost")
        if not self.armed:
            return
        self.emergency = PLANT_LOST
        if self.cfg.failsafe.plant_action == PlantAction.MOTORS_OFF:
            self._disarm()

    def plant_regained(self, same_timeline: bool = False) -> None:
        """The plant's state arrives: the first one, or the first after plant_lost. Then a
        STATUSTEXT, the lost plant's emergency over and, armed, unless the plant continues
        the timeline it stopped on (lockstep: its clock stood still with its state, the
        controller missed nothing), the next control period takes the vehicle back from
        where it is (see the module's notes)."""
        if self.plant_ok:
            return
        self.plant_ok = True
        if self.x is None:
            return
        self._text(aftc.MAV_SEVERITY_INFO, "Plant state regained")
        if self.emergency == PLANT_LOST:
            self.emergency = ""
        self._retake = self.armed and not same_timeline

    def gcs_lost(self) -> None:
        if not self.gcs_ok:
            return
        self.gcs_ok = False
        action = FAULT_ACTIONS[self.cfg.failsafe.gcs_action]
        self._text(aftc.MAV_SEVERITY_WARNING, "GCS link lost" + (f": {action}" if action != "continue" else ""))
        if self.armed and self._airborne and action != "continue":
            self._switch(action)

    # ---- mode and path switching ---------------------------------------------
    def _switch(self, mode: str, from_seq: int | None = None) -> None:
        self.mode = mode
        if not self.armed:
            self._path = None
            return
        nav = self.cfg.nav
        start = self._ref
        if mode == "hold":
            self._set_path("hold", hold_path(start, nav.accel_m_s2), 0)
        elif mode == "takeoff":
            alt = self._takeoff_alt
            self._set_path("takeoff", takeoff_path(start, alt, nav.climb_speed_m_s, nav.accel_m_s2), 0)
        elif mode == "land":
            self._set_path("land", land_path(start, nav.land_speed_m_s, nav.accel_m_s2), 0)
        elif mode == "rtl":
            self._set_path("rtl", rtl_path(start, np.zeros(3), nav.rtl_alt_m, self.speed,
                                           nav.climb_speed_m_s, nav.land_speed_m_s, nav.accel_m_s2), 0)
        elif mode == "mission":
            first = self.mission_seq if from_seq is None else from_seq
            path = mission_path(start, self.plan, first, self.speed, nav.accel_m_s2,
                                "steps" if nav.steps else "smooth")
            self._set_path("mission", path, first)
            self._reached_sent = first - 1
        else:
            raise ValueError(f"unknown mode {mode!r}")

    def _set_path(self, kind: str, path: Path, first: int) -> None:
        self._path, self._path_kind, self._path_t0, self._path_first = path, kind, self.t, first
        self._next_reach = 0

    def _rest_row(self, x: np.ndarray) -> np.ndarray:
        row = np.zeros(NREF)
        row[REF_X], row[REF_Y], row[REF_Z] = x[X_X], x[X_Y], max(0.0, x[X_Z])
        row[REF_PSI] = x[X_PSI]
        return row

    def _restart_core(self, x: np.ndarray) -> None:
        """The core afresh (observer, integrals, FDI) and the flight's own state from x."""
        self.cstate = CoreState.new(1)
        self._rotor_lost = -1
        if self.detector is not None:
            self.detector.reset()
        self._fault_reported, self._retake = False, False
        self._isolated_reported[:] = False
        self._airborne, self._touchdown_s = bool(x[X_Z] > AIRBORNE_ALT), 0.0

    def _retake_from(self, x: np.ndarray) -> None:
        """A restarted plant's first period: the vehicle taken back from where it is."""
        held = self._path.ref(math.inf) if self._path is not None else None
        self._restart_core(x)
        self._airborne |= self.mode == "land"        # a landing restarted on the ground ends
        self._ref = self._rest_row(x)
        v = x[list(X_VEL)]
        self._ref[REF_VEL] = v * min(1.0, self.speed / max(float(np.linalg.norm(v)), 1e-9))
        if self.mode == "hold" and held is not None:
            self._goto(held[REF_POS], self.speed, yaw=held[REF_PSI])     # back to the point it held
        else:
            self._switch(self.mode)

    def _text(self, severity: int, text: str) -> None:
        self.events.append(("text", (severity, text)))

    def drain_events(self) -> list[tuple[str, object]]:
        out, self.events = self.events, []
        return out

    # ---- status ----------------------------------------------------------------
    @property
    def landed_state(self) -> str:
        if not self.armed:
            return "on_ground"
        z = self.x[X_Z] if self.x is not None else 0
        if self._path_kind == "land" or (self._lands(self._path_kind) and self._ref[REF_VZ] < -1e-3
                                         and self._ref[REF_Z] < 0.2 + z):
            return "landing"
        if not self._airborne:
            return "takeoff"
        return "in_air"

    @property
    def system_status(self) -> str:
        if self.emergency or (self.armed and not self.plant_ok):
            return "emergency"
        if self.armed and (fdi_outputs(self.cstate, 0).detected or self.gps_lost):
            return "critical"
        if self.x is None:
            return "boot"
        return "active" if self.armed else "standby"

    def snapshot(self) -> VehicleSnapshot:
        d = self._diag[0].copy()           # one copy; the fields below are views of it
        fdi = fdi_outputs(self.cstate, 0)
        iso = fdi.isolated
        af = self.cfg.airframe
        n_items = len(self.items)
        mstate, _ = self.mission_state()
        detected = fdi.detected
        return VehicleSnapshot(
            time_s=self.t, x=None if self.x is None else self.x.copy(), ref=self._ref.copy(),
            att_desired=d[D_ATT:D_ATT + 3], u=d[D_U:D_U + 4], sliding=d[D_S:D_S + 4],
            w_cmd=self._w.copy(), w_max=af.omega_max_rad_s,
            thrust_max=4.0 * af.thrust_coeff_b * af.omega_max_rad_s ** 2,
            armed=self.armed, mode=self.mode, landed=self.landed_state, status=self.system_status,
            loss_estimate=d[D_FFILT:D_FFILT + 4], loss_applied=d[D_FAPP:D_FAPP + 4],
            residual=d[D_INJ:D_INJ + 6], detected=detected,
            isolated_mask=int(sum(1 << j for j in range(4) if iso[j])),
            detection_time_s=fdi.t_detect,
            reconfig=self.cfg.core.reconfig, mission_seq=self.mission_seq, mission_total=n_items,
            mission_state=mstate, home=self.cfg.home, plant_ok=self.plant_ok, gcs_ok=self.gcs_ok,
            speed_mps=self.speed, load=0.0,
            estimator=None if self.estimation is None else self.estimation.status(),
            heading_held=self.rotor_lost is None, **self._sensor_health())

    def _sensor_failure(self) -> str | None:
        """The first unhealthy sensor (a pre-arm check: the estimator's convergence is judged on
        its own clock, which stops while every IMU sample is refused)."""
        bits = sensor_bits(self.health_inputs(prearm_ok=False)).health
        for bit, name in ((GYRO, "gyro"), (ACCEL, "accelerometer"), (MAG, "magnetometer"),
                          (BARO, "barometer"), (GPS, "GPS"), (AHRS, "attitude estimate")):
            if not bits & bit:
                return f"{name} unhealthy (stale or refused samples)"
        return None

    def health_inputs(self, prearm_ok: bool | None = None) -> HealthInputs | None:
        """What the SYS_STATUS sensor bits are made of (firmware_py/health.py); None on the
        plant's exact state. prearm_ok: the pre-arm verdict, else computed."""
        est = self.estimation
        if est is None:
            return None
        if prearm_ok is None:
            prearm_ok = not self.armed and self.prearm_failure() is None
        ekf = est.ekf
        return HealthInputs(now=self._sensor_t, plant_ok=self.plant_ok, seen=dict(self._seen),
                            accepted=est.health_inputs(), ratios=ekf.test_ratios(), faults=ekf.faults,
                            aligned=ekf.aligned, armed=self.armed, prearm_ok=prearm_ok)

    def _sensor_health(self) -> dict:
        """The snapshot's sensor_bits and error counts (the estimator's refusals), flying on sensors."""
        h = self.health_inputs()
        if h is None:
            return {}
        bits = sensor_bits(h)
        c = self.estimation.ekf.counters()
        errors = (sum(c[f"bad_{s}"] for s in ("imu", "gps", "baro", "mag")),
                  sum(c[f"backwards_{s}"] for s in ("imu", "gps", "baro", "mag")),
                  sum(c[f"rejected_{s}"] for s in ("gps_pos", "gps_vel", "baro", "mag")),
                  c["gps_resets"] + c["covariance_resets"])
        return {"sensor_bits": (bits.present, bits.enabled, bits.health), "errors": errors}

    def mission_state(self) -> tuple[int, int]:
        """(MISSION_STATE, mission_mode) for MISSION_CURRENT: mode 1 in mission mode, else 2."""
        n_items = len(self.items)
        if not n_items:
            state = aftc.MISSION_STATE_NO_MISSION
        elif self.mode == "mission" and self.armed:
            state = aftc.MISSION_STATE_ACTIVE
        elif self.mission_seq >= n_items - 1 and self._reached_sent >= n_items - 1:
            state = aftc.MISSION_STATE_COMPLETE
        elif self.mission_seq > 0:
            state = aftc.MISSION_STATE_PAUSED
        else:
            state = aftc.MISSION_STATE_NOT_STARTED
        return state, 1 if self.mode == "mission" else 2
