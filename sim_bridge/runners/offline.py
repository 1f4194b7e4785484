"""Offline closed loop: the plant and the firmware core in one process, no network.

The simulator owns time and faults: it steps the physics, applies the faults to
the plant's rotors at their onset, and hands the firmware core what its sensors give
only. Whenever faults are given, the same flight without them is flown alongside
(vehicle 0 faulty, vehicle 1 fault-free, same world and seeds) so the deviation can be
measured.

Two runners: a trajectory flies on the batch simulator's compiled loop (batch.py) with its
twin as a second member; a mission is flown by the autopilot's whole logic (Vehicle) on the
Plant, period by period, exactly as a lockstep flight over MAVLink. The configuration and
the record are flight.py's.
"""
from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from firmware_py import first_period
from firmware_py.core.flight_core import ND, fdi_outputs
from firmware_py.core.reference import NREF
from firmware_py.core.state import NX, X_PSI, X_X, X_Y, X_Z
from firmware_py.fdi_plugin import PluggedDetector, load_detector
from firmware_py.mavlink.hil_sensors import hil_gps_from_message, hil_gps_message
from firmware_py.vehicle import Vehicle, vehicle_config
from sim_bridge.plant.plant import Plant
from sim_bridge.runners.batch import simulate_batch
from sim_bridge.runners.flight import (CHECK_EVERY, SETTLE_MAX_S, FlightRecord, SimConfig,  # noqa: F401 (the API)
                                       autopilot_table, failure, failure_code, failure_text, initial_state)


class _Log:
    """The flight's samples, one row every `every` periods, for n vehicles side by side."""

    def __init__(self, steps: int, every: int, n: int) -> None:
        nlog = (steps + every - 1) // every
        self.every, self.rows = every, 0
        self.t = np.empty(nlog)
        self.x = np.empty((nlog, n, NX))
        self.ref = np.empty((nlog, n, NREF))
        self.w_cmd = np.empty((nlog, n, 4))
        self.w = np.empty((nlog, n, 4))
        self.diag = np.empty((nlog, n, ND))
        self.eff = np.empty((nlog, n, 4))
        self.x_est: np.ndarray | None = None

    def put(self, i, x, ref, w_cmd, w, diag, eff, x_est=None) -> None:
        """Vehicle i's sample (i = slice(None): all at once) into the current row."""
        r = self.rows
        self.x[r, i], self.ref[r, i], self.w_cmd[r, i] = x, ref, w_cmd
        self.w[r, i], self.diag[r, i], self.eff[r, i] = w, diag, eff
        if x_est is not None:
            if self.x_est is None:
                self.x_est = np.full(self.x.shape, np.nan)
            self.x_est[r, i] = x_est

    def next_row(self, t: float) -> None:
        self.t[self.rows] = t
        self.rows += 1

    def record(self, cfg: SimConfig, status: np.ndarray, completed: bool, reason: str, sim_time_s: float,
               wall0: float, **fdi) -> FlightRecord:
        sl = slice(0, self.rows)
        return FlightRecord(
            config=cfg, t=self.t[sl], x=self.x[sl], ref=self.ref[sl], w_cmd=self.w_cmd[sl], w=self.w[sl],
            diag=self.diag[sl], eff_true=self.eff[sl], status=status.copy(), completed=completed,
            end_reason=reason, sim_time_s=sim_time_s, wall_time_s=time.perf_counter() - wall0,
            x_est=None if self.x_est is None else self.x_est[sl], **fdi)


def _diverged(k: int, steps: int, X, REF, status, cfg: SimConfig) -> str:
    """Why the flight (vehicle 0) has failed, checked every CHECK_EVERY periods and at the end."""
    if k % CHECK_EVERY == 0 or k == steps - 1:
        return failure(X[0], REF[0], status[0], cfg)
    return ""


def simulate(cfg: SimConfig) -> FlightRecord:
    """Fly cfg: its mission on the Vehicle, or its trajectory (and fault-free twin) compiled."""
    if cfg.mission:
        return _simulate_vehicle(cfg)
    wall0 = time.perf_counter()
    members = [cfg] + ([replace(cfg, faults=())] if cfg.n_vehicles == 2 else [])
    recs = simulate_batch(members, progress=lambda t, flying: first_period.mark("simulate"))
    main = recs[0]
    rows = len(main.t)

    def side_by_side(name: str):
        parts = [getattr(r, name) for r in recs]
        if parts[0] is None:
            return None
        out = np.full((rows, len(parts)) + parts[0].shape[2:], np.nan)
        for i, a in enumerate(parts):             # the twin stops with the flight (or before)
            out[:min(rows, len(a)), i] = a[:rows, 0]
        return out

    arrays = {name: side_by_side(name) for name in ("x", "ref", "w_cmd", "w", "diag", "eff_true", "x_est")}
    per_vehicle = {name: np.concatenate([getattr(r, name) for r in recs])
                   for name in ("status", "detected", "t_detect", "isolated", "f_est_final", "t_takeoff")}
    return FlightRecord(config=cfg, t=main.t, completed=main.completed, end_reason=main.end_reason,
                        sim_time_s=main.sim_time_s, wall_time_s=time.perf_counter() - wall0,
                        detector_failures=main.detector_failures, **arrays, **per_vehicle)


def _simulate_vehicle(cfg: SimConfig) -> FlightRecord:
    """A mission flown by the Vehicle (the autopilot's logic) on the Plant (the simulator's)."""
    wall0 = time.perf_counter()
    n = cfg.n_vehicles
    vcfg = vehicle_config(autopilot_table(cfg), cfg.airframe, cfg.home)
    period_usec = int(round(1e6 / cfg.control_hz))
    x0 = initial_state_at(cfg.start)
    plants = [Plant(cfg.airframe, x0=x0, period_usec=period_usec, substeps=cfg.physics_substeps,
                    faults=cfg.faults if i == 0 else (), noise=cfg.noise_vector, noise_seed=cfg.noise_seed,
                    crash_speed_mps=cfg.crash_speed_mps, crash_angle_rad=cfg.crash_angle_rad,
                    world=cfg.world) for i in range(n)]
    plugged = [PluggedDetector(load_detector(cfg.fdi_plugin), 1, cfg.airframe, 1.0 / cfg.control_hz)
               if cfg.fdi_plugin else None for _ in range(n)]
    vehicles = [Vehicle(vcfg, d) for d in plugged]
    for v, p in zip(vehicles, plants):
        _settle(v, p, cfg)
        reason = v.set_mission(tuple(cfg.mission)) or v.start_mission(0) or v.arm()
        if reason:
            raise ValueError(f"mission cannot be flown: {reason}")
    first = [True] * n
    t0 = plants[0].time_s              # the flight starts when the estimator is ready
    t_takeoff = np.array([p.time_s for p in plants])
    steps = int(round(cfg.duration_s * cfg.control_hz))
    every = int(round(cfg.control_hz / cfg.log_hz))
    log = _Log(steps, every, n)
    X = np.empty((n, NX))
    REF = np.empty((n, NREF))
    status = np.empty(n, dtype=np.int64)
    completed, reason, k_end = True, "duration reached", steps
    for k in range(steps):
        for i, (v, p) in enumerate(zip(vehicles, plants)):
            # armed on the sample the estimator settled on, the first period flies its estimate
            w = v.control(p.time_s, v.x) if first[i] and p.sensors is not None else _period(v, p)
            first[i] = False
            if k % every == 0:
                log.put(i, p.X[0], v._ref, w, p.W[0], v._diag[0], p.eff[0],
                        None if p.sensors is None else v.x)
            p.step(w)
            X[i], REF[i], status[i] = p.X[0], v._ref, p.status[0]
        if k % every == 0:
            log.next_row(t0 + k / cfg.control_hz)
        why = _diverged(k, steps, X, REF, status, cfg)
        if why:
            completed, reason, k_end = False, why, k + 1
            break
    fdi = [fdi_outputs(v.cstate, 0) for v in vehicles]
    return log.record(cfg, status, completed, reason, k_end / cfg.control_hz, wall0,
                      detected=np.array([f.detected for f in fdi]),
                      t_detect=np.array([f.t_detect if f.detected else 0.0 for f in fdi]),
                      isolated=np.array([f.isolated for f in fdi]),
                      f_est_final=np.array([f.estimate for f in fdi]), t_takeoff=t_takeoff,
                      detector_failures=plugged[0].failures_of(0) if plugged[0] else ())



def _period(v: Vehicle, p: Plant) -> np.ndarray:
    """One control period of the Vehicle on what the Plant's sensors give, as over the HIL
    link: the exact state (ODOMETRY), or the period's GPS fixes then HIL_SENSOR."""
    if p.sensors is None:
        return v.control(p.time_s, p.measured())
    for f in p.gps_fixes:        # as the wire carries them: degE7, mm, cm/s
        g = hil_gps_from_message(hil_gps_message(p.time_usec, f.pos_enu, f.vel_enu, p.sensors.home, eph_m=f.eph_m,
                                                 epv_m=f.epv_m, fix_type=f.fix_type, satellites=f.satellites),
                                 v.cfg.home)
        v.gps(g.pos_enu, g.vel_enu, g.eph_m, g.epv_m)
    r = p.reading                # and float32
    return v.sense(p.time_s, _f32(r.gyro), _f32(r.accel), _f32(r.mag), float(np.float32(r.pressure_alt_m)),
                   r.fields_updated)


def _f32(v) -> tuple[float, float, float]:
    return tuple(float(c) for c in np.asarray(v, dtype=np.float32))


def _settle(v: Vehicle, p: Plant, cfg: SimConfig) -> None:
    """On the ground, disarmed, until the vehicle's estimator is ready (at once on the exact
    state): the lockstep plant's clock runs while the autopilot says it is settling."""
    w = _period(v, p)
    while v.settling:
        if p.time_s > SETTLE_MAX_S:
            raise ValueError(f"the estimator did not converge within {SETTLE_MAX_S:g} s on the ground: "
                             f"{v.estimation.ready()[1]}")
        p.step(w)
        w = _period(v, p)


def initial_state_at(start) -> np.ndarray:
    """Resting pose (x, y, z, psi) as a state; None: the origin."""
    x = np.zeros(NX)
    if start is not None:
        x[X_X], x[X_Y], x[X_Z], x[X_PSI] = start
    return x
