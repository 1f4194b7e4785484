"""Offline closed loop: the plant and the firmware core in one process, no network.

The simulator owns time and faults: it steps the physics, applies the faults to
the plant's rotors at their onset, and hands the firmware core the measured state
only. Whenever faults are given, the same flight without them is flown alongside
(vehicle 0 faulty, vehicle 1 fault-free) so the deviation can be measured.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from firmware_py.airframe import Airframe, load_airframe
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.fdi import DETECTED, T_DETECT
from firmware_py.core.flight_core import ND, CoreState, FlightCore
from firmware_py.core.jit import kernel
from firmware_py.core.reference import NREF, REF_PSI, REF_X, REF_Y, REF_Z
from firmware_py.core.state import NX, X_PHI, X_PSI, X_THETA, X_X, X_Y, X_Z
from firmware_py.core.trajectories import make_trajectory
from firmware_py.frames import Home
from firmware_py.mavlink.hil_sensors import hil_gps_from_message, hil_gps_message
from firmware_py.mavlink.params import ParamTable
from firmware_py.params.binding import values_from_core
from firmware_py.params.declarations import PARAMS
from firmware_py.vehicle import Vehicle, vehicle_config
from sim_bridge.plant import dynamics
from sim_bridge.plant.dynamics import CRASHED
from sim_bridge.plant.faults import FaultSchedule, MotorFault
from sim_bridge.plant import rigid_body
from sim_bridge.plant.body_state import NS, S_PZ, S_VEL
from sim_bridge.plant.plant import Plant, noise_std
from sim_bridge.plant.wind import Wind
from sim_bridge.plant.world import PAPER, World

CHECK_EVERY = 25           # periods between divergence checks


@dataclass(frozen=True)
class SimConfig:
    trajectory: str = "helix"
    trajectory_params: tuple = ()             # ((name, value), ...)
    duration_s: float = 100.0
    faults: tuple[MotorFault, ...] = ()
    core: CoreConfig = field(default_factory=lambda: CoreConfig(gains=load_gains("default")))
    airframe: Airframe = field(default_factory=lambda: load_airframe("pelican"))
    control_hz: float = 500.0
    physics_substeps: int = 2                 # RK4 steps per control period: 1 kHz
    log_hz: float = 250.0
    fault_free_companion: bool = True
    crash_speed_mps: float = 3.0
    crash_angle_rad: float = 0.8
    diverge_pos_m: float = 50.0
    diverge_angle_rad: float = 1.4
    # A mission instead of an analytic trajectory: the autopilot's whole logic (Vehicle:
    # modes, navigator, core) flies it, armed in mission mode at t = 0, exactly as a
    # lockstep flight over MAVLink does. params: autopilot parameters on top of `core`.
    mission: tuple = ()
    params: tuple = ()                        # ((NAME, value), ...)
    start: tuple | None = None                # (x, y, z, psi) initial pose; None: ref start
    home: Home = field(default_factory=Home)
    # Sensor noise (plant.noise_std groups pos, vel, att, rate; SI std), drawn as the Plant
    # draws it: one standard_normal(NX) per period from default_rng(noise_seed). A fault-free
    # twin gets the same draws, so the two differ by the fault alone.
    noise: tuple = (0.0, 0.0, 0.0, 0.0)
    noise_seed: int = 0
    # The world (sim_bridge/plant/world.py): physics, true airframe draw, wind. A fault-free
    # twin flies the same airframe in the same wind.
    world: World = PAPER

    def __post_init__(self) -> None:
        if not (np.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError("duration must be a finite number of seconds > 0")
        if not (np.isfinite(self.control_hz) and 10 <= self.control_hz <= 10000):
            raise ValueError("control rate must be in [10, 10000] Hz")
        if int(self.physics_substeps) != self.physics_substeps or self.physics_substeps < 1:
            raise ValueError("physics substeps must be an integer >= 1")
        ratio = self.control_hz / self.log_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError("log rate must divide the control rate")
        if len(self.noise) != 4:
            raise ValueError("noise is four std values: pos, vel, att, rate")
        noise_std(*self.noise)                         # raises on a bad value
        if int(self.noise_seed) != self.noise_seed or self.noise_seed < 0:
            raise ValueError("noise seed must be an integer >= 0")

    @property
    def noise_vector(self) -> np.ndarray | None:
        """Per-component std (NX), or None without noise."""
        std = noise_std(*self.noise)
        return std if np.any(std > 0) else None

    @property
    def n_vehicles(self) -> int:
        return 2 if (self.faults and self.fault_free_companion) else 1


@dataclass
class FlightRecord:
    """What a flight produced, sampled at log_hz. Vehicle 0 is the flight asked for."""
    config: SimConfig
    t: np.ndarray            # (T,)
    x: np.ndarray            # (T, N, NX) true state
    ref: np.ndarray          # (T, N, NREF)
    w_cmd: np.ndarray        # (T, N, 4) rotor commands from the firmware
    w: np.ndarray            # (T, N, 4) actual rotor speeds
    diag: np.ndarray         # (T, N, ND) firmware diagnostics
    eff_true: np.ndarray     # (T, N, 4) plant truth, for logs and metrics only
    status: np.ndarray       # (N,) final plant status
    completed: bool
    end_reason: str
    sim_time_s: float
    wall_time_s: float
    detected: np.ndarray     # (N,) bool
    t_detect: np.ndarray     # (N,)
    isolated: np.ndarray     # (N, 4) bool
    f_est_final: np.ndarray  # (N, 4)
    x_est: np.ndarray | None = None   # (T, N, NX) the autopilot's estimate, when it flew on sensors


def initial_state(ref0: np.ndarray) -> np.ndarray:
    """Resting on the ground below the reference's start."""
    x = np.zeros(NX)
    x[X_X], x[X_Y] = ref0[REF_X], ref0[REF_Y]
    x[X_Z] = 0.0
    x[X_PSI] = ref0[REF_PSI]
    return x


class _Physics:
    """The plant of the compiled-core loop in the config's world: the paper's model on X, or
    the rigid body on S with X its paper-layout view (rigid_body.paper_states)."""

    def __init__(self, cfg: SimConfig, X: np.ndarray) -> None:
        w = cfg.world
        self.cfg, self.dt = cfg, 1.0 / cfg.control_hz
        self.af = w.true_airframe(cfg.airframe).vector()
        self.six_dof = w.plant == "6dof"
        n = X.shape[0]
        if self.six_dof:
            self.bp = w.body(cfg.airframe).vector()
            self.S = np.array([rigid_body.body_state_of(x) for x in X]).reshape(n, NS)
            self.wind = np.zeros((n, 3))
            self.f_spec = np.zeros((n, 3))
        # every vehicle of the run (the flight and its twin) in vehicle 0's wind
        self.winds = [Wind(w.wind, seed=w.wind_seed) for _ in range(n)] if w.windy else []

    def step(self, k: int, X, W, W_cmd, faults: FaultSchedule, status) -> None:
        c = self.cfg
        if not self.six_dof:
            dynamics.step(X, W, W_cmd, faults.eff, faults.stuck, faults.stuck_w, status, self.af, self.dt,
                          c.physics_substeps, c.crash_speed_mps, c.crash_angle_rad)
            return
        usec = k * round(1e6 / c.control_hz)           # the Plant's clock
        for i, wind in enumerate(self.winds):
            s = self.S[i]
            self.wind[i] = wind.step(usec, self.dt, s[S_PZ], s[list(S_VEL)])
        rigid_body.step6(self.S, W, W_cmd, (faults.eff, faults.stuck, faults.stuck_w), status, self.bp,
                         self.wind, self.f_spec, self.dt, c.physics_substeps, c.crash_speed_mps,
                         c.crash_angle_rad)
        rigid_body.paper_states(self.S, X)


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


ON_SENSORS_NEEDS_A_MISSION = (
    "--sensors realistic flies through the autopilot's Vehicle and its estimator: give a mission "
    "(or use aftc sitl); the compiled loop of a trajectory and the batch fly on the exact state")


def simulate(cfg: SimConfig) -> FlightRecord:
    if cfg.mission:
        return _simulate_vehicle(cfg)
    if cfg.world.sensors != "ideal":
        raise ValueError(ON_SENSORS_NEEDS_A_MISSION)
    wall0 = time.perf_counter()
    n = cfg.n_vehicles
    dt = 1.0 / cfg.control_hz
    steps = int(round(cfg.duration_s * cfg.control_hz))
    every = int(round(cfg.control_hz / cfg.log_hz))
    traj = make_trajectory(cfg.trajectory, **dict(cfg.trajectory_params))
    t_all = np.arange(steps) * dt
    ref_all = traj(t_all)                                   # (steps, NREF)
    core = FlightCore(cfg.core, cfg.airframe, dt)
    cstate = CoreState.new(n)

    X = np.tile(initial_state(ref_all[0]), (n, 1))
    W = np.zeros((n, 4))
    W_cmd = np.zeros((n, 4))
    status = np.full(n, dynamics.LANDED, dtype=np.int64)
    diag = np.zeros((n, ND))
    faults = FaultSchedule([list(cfg.faults)] + [[] for _ in range(n - 1)])
    REF = np.empty((n, ref_all.shape[1]))
    physics = _Physics(cfg, X)

    log = _Log(steps, every, n)
    std = cfg.noise_vector
    rng = np.random.default_rng(cfg.noise_seed)
    completed, reason, k_end = True, "duration reached", steps
    for k in range(steps):
        t = k * dt
        faults.apply(t, W)
        REF[:] = ref_all[k]
        core.step(cstate, X if std is None else X + std * rng.standard_normal(NX), REF, t, W_cmd, diag)
        if k % every == 0:
            log.put(slice(None), X, REF, W_cmd, W, diag, faults.eff)
            log.next_row(t)
        physics.step(k, X, W, W_cmd, faults, status)
        why = _diverged(k, steps, X, REF, status, cfg)
        if why:
            completed, reason, k_end = False, why, k + 1
            break
    return log.record(cfg, status, completed, reason, k_end * dt, wall0,
                      detected=cstate.fdi[:, DETECTED] > 0.5, t_detect=cstate.fdi[:, T_DETECT].copy(),
                      isolated=cstate.isolated.copy(), f_est_final=cstate.f_filt.copy())


# Why a flight ended early: failure_code's answers, failure's words.
FAIL_NONE, FAIL_CRASHED, FAIL_NON_FINITE, FAIL_ATTITUDE, FAIL_POSITION = range(5)


@kernel
def failure_code(x, ref, status, diverge_angle, diverge_pos):
    """The one divergence rule, compiled for the batch simulator's loop: FAIL_* (0: fly on)."""
    if status == CRASHED:
        return FAIL_CRASHED
    for j in range(NX):
        if not math.isfinite(x[j]):
            return FAIL_NON_FINITE
    if abs(x[X_PHI]) > diverge_angle or abs(x[X_THETA]) > diverge_angle:
        return FAIL_ATTITUDE
    if math.hypot(math.hypot(x[X_X] - ref[REF_X], x[X_Y] - ref[REF_Y]),
                  x[X_Z] - ref[REF_Z]) > diverge_pos:
        return FAIL_POSITION
    return FAIL_NONE


def failure_text(code: int, cfg: SimConfig) -> str:
    return ("", "crashed (hard ground impact)", "diverged (non-finite state)",
            "diverged (attitude beyond %.2f rad)" % cfg.diverge_angle_rad,
            "diverged (position error beyond %.0f m)" % cfg.diverge_pos_m)[code]


def failure(x, ref, status: int, cfg: SimConfig) -> str:
    """Why a vehicle (state x, reference ref) cannot go on ('' if it can)."""
    return failure_text(failure_code(x, ref, int(status), cfg.diverge_angle_rad, cfg.diverge_pos_m), cfg)


def autopilot_table(cfg: SimConfig) -> ParamTable:
    """The autopilot's parameters for cfg: its core settings, then cfg.params."""
    table = ParamTable(PARAMS)
    for name, value in list(values_from_core(cfg.core).items()) + list(cfg.params):
        if (reason := table.set(name, value)) is not None:
            raise ValueError(f"parameter {name} = {value!r}: {reason}")
    table.set("LOOP_RATE", int(round(cfg.control_hz)))
    return table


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
    vehicles = [Vehicle(vcfg) for _ in range(n)]
    for v, p in zip(vehicles, plants):
        _settle(v, p, cfg)
        reason = v.set_mission(tuple(cfg.mission)) or v.start_mission(0) or v.arm()
        if reason:
            raise ValueError(f"mission cannot be flown: {reason}")
    first = [True] * n
    t0 = plants[0].time_s              # the flight starts when the estimator is ready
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
    cs = [v.cstate for v in vehicles]
    return log.record(cfg, status, completed, reason, k_end / cfg.control_hz, wall0,
                      detected=np.array([c.fdi[0, DETECTED] > 0.5 for c in cs]),
                      t_detect=np.array([c.fdi[0, T_DETECT] for c in cs]),
                      isolated=np.array([c.isolated[0] for c in cs]),
                      f_est_final=np.array([c.f_filt[0] for c in cs]))


SETTLE_MAX_S = 120.0       # simulated: an estimator not ready by then will not be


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
