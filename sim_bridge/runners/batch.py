"""Many offline flights stepped together: plant, controller, observer and reconfiguration
for N vehicles as arrays (N, ...), each vehicle with its own gains, faults, noise and reference.

One compiled loop flies every vehicle through a stretch of time (`_fly`, parallel over the
vehicles on all cores), calling the single flight's kernels: the firmware core's
`core_vehicle`, the plant's `step_vehicle` (or the rigid body's `step6_vehicle` in its wind),
the fault schedule's `apply_due` and the divergence rule `failure_code`; with realistic
sensors, the plant's `sensor_step` and the autopilot's estimator (`ekf_vehicle_step`), the
controller flying on the estimate. `offline.simulate` flies a trajectory (and its fault-free
twin) through this loop, so each member's record is that config flown alone. The
configurations must share what the loop shares: airframe, duration, control and log rates,
physics substeps, the divergence limits and the world's plant and sensors.

With realistic sensors a flight starts as the autopilot's does (offline._settle, the lockstep
SITL): on the ground, motors off, the plant's clock running, until the estimator has
converged (`_fly`'s settling phase, each vehicle for as long as its own sensors take). The
trajectory's time, its faults and the log count from that moment (t = 0: take-off); the
plant's clock (sensor samples, gusts) from power-on. The sensor samples reach the estimator
as HIL_SENSOR carries them (float32); GPS fixes as numbers (HIL_GPS's degE7 and mm rounding,
~1 cm, is the mission runner's and the SITL's only).
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from firmware_py.core.estimator import (GPS_EPH, GPS_EPV, GPS_POS, GPS_SACC, GPS_VEL, IMU_ACCEL, IMU_GYRO, NEW_BARO,
                                        NEW_GPS, NEW_MAG, NGPS, NIMU, NNEW, ES_ST, EkfState, ekf_converged, ekf_fuse_level,
                                        ekf_output, ekf_scratch, ekf_vehicle_step, wrap_pi)
from firmware_py.core.estimator_state import DID_POS, NEC, S_ALIGNED, S_AWX
from firmware_py.core.flight_core import ND, CoreState, FlightCore, core_vehicle, fdi_outputs, scratch
from firmware_py.core.jit import big_kernel, kernel, on_threads, thread_loop
from firmware_py.core.reference import NREF, REF_X, REF_Y, REF_Z
from firmware_py.core.state import NX, X_PSI, X_X, X_Y, X_Z
from firmware_py.core.trajectories import make_trajectory
from firmware_py.mavlink.hil_sensors import FIELDS_MAG, FIELDS_PRESSURE_ALT
from firmware_py.fdi_plugin import Detector, PluggedDetector, load_detector
from firmware_py.vehicle import vehicle_config
from sim_bridge.plant import dynamics, rigid_body, sensors, wind
from sim_bridge.plant.body_params import BP_G, NBP
from sim_bridge.plant.body_state import NS, S_PZ, S_VX, S_VZ
from sim_bridge.plant.rng import STREAM_SENSORS, STREAM_WIND, NormalBank
from sim_bridge.plant.faults import FaultSchedule, apply_due
from sim_bridge.plant.sensor_index import (C_GPS_EPH, C_GPS_EPV, N_INIT, NCOEF, NOUT, O_ACC, O_FIELDS, O_GPS_DUE, O_GPS_POS, O_GPS_VEL,
                                           O_GYRO, O_MAG, O_PALT_M)
from sim_bridge.plant.sensor_index import NST as NSENS
from sim_bridge.runners.flight import (CHECK_EVERY, FAIL_NOT_SETTLED, SETTLE_MAX_S, FlightRecord, SimConfig,
                                        autopilot_table, failure_code, failure_text, initial_state)

SHARED = ("airframe", "duration_s", "control_hz", "physics_substeps", "log_hz", "crash_speed_mps",
          "crash_angle_rad", "diverge_pos_m", "diverge_angle_rad", "fdi_plugin")
CHUNK_S = 2.0              # simulated time per call of the compiled loop (progress, noise draws)
SENSED_CHUNK_S = 2.0       # with sensors: their normals for a chunk are ~13 per period per vehicle (0.1 MB each)


class _WorldArrays:
    """Each member's world as arrays for `_fly`: its true airframe (paper plant) or rigid body
    and state S (6-DOF), its wind coefficients, gusts, turbulence state and normals (row i is
    vehicle 0 of the member's wind seed, as the member flown alone draws them)."""

    def __init__(self, cfgs: Sequence[SimConfig], X: np.ndarray, chunk: int) -> None:
        worlds = [c.world for c in cfgs]
        self.six_dof = worlds[0].plant == "6dof"
        self.af_plant = np.array([w.true_airframe(c.airframe).vector() for w, c in zip(worlds, cfgs)])
        n = len(cfgs)
        self.S = np.zeros((n, NS))
        self.bp = np.zeros((n, NBP))
        if self.six_dof:
            self.bp = np.array([w.body(c.airframe).vector() for w, c in zip(worlds, cfgs)])
            self.S = np.array([rigid_body.body_state_of(x) for x in X])
        self.f_spec = np.zeros((n, 3))
        self.wind = np.zeros((n, 3))
        self.windy = any(w.windy for w in worlds)
        self.coef = np.array([wind.coefficients(w.wind) for w in worlds])
        rows = [wind.gust_rows(w.wind) for w in worlds]
        g = max(1, max(len(r) for r in rows))
        self.gusts = np.zeros((n, g, wind.NG))
        self.gusts[:, :, wind.G_ONSET], self.gusts[:, :, wind.G_DURATION] = 1e30, 1.0   # never
        for i, r in enumerate(rows):
            self.gusts[i, :len(r)] = r
        self.st = np.zeros((n, wind.NWS))
        self.per_chunk = wind.N_TURB * chunk
        self.bank = NormalBank.of_seeds([w.wind_seed for w in worlds], STREAM_WIND,
                                             self.per_chunk + wind.N_TURB)
        for i in range(n):
            self.bank.cur[i] = wind.wind_init(self.coef[i], self.st[i], self.bank.buf[i], self.bank.cur[i])

    def arrays(self) -> tuple:
        """The tuple `_fly` takes, its normals topped up for one chunk."""
        self.bank.ensure(self.per_chunk)
        return (self.six_dof, self.windy, self.S, self.bp, self.af_plant, self.f_spec, self.wind,
                self.coef, self.gusts, self.st, self.bank.buf, self.bank.cur)


class _Sensing:
    """Each member's sensors (the plant's) and estimator (the autopilot's) as arrays for `_fly`
    when the world's sensors are realistic: row i draws as vehicle 0 of its sensor seed, as
    the member's Plant flown alone does; the estimator configured from its EKF_* parameters."""

    def __init__(self, cfgs: Sequence[SimConfig], world: _WorldArrays, chunk: int, dt: float) -> None:
        n = len(cfgs)
        self.on = cfgs[0].world.sensors == "realistic"
        m = n if self.on else 0
        self.t0 = np.zeros(n, dtype=np.int64)            # plant µs at take-off (the end of settling)
        self.settled = np.zeros(n, dtype=np.bool_)
        self.coef = np.zeros((m, NCOEF))
        self.st = np.zeros((m, NSENS))
        self.out = np.zeros((m, NOUT))
        self.ecp = np.zeros((m, NEC))
        self.es = EkfState.new(m)
        self.xe = np.zeros((m, NX))
        self.off = np.zeros((n, 3))                     # the reference's shift at take-off (x, y, z)
        self.per_chunk = 1
        self.bank = NormalBank.of_seeds([c.world.sensor_seed for c in cfgs[:m]] or [0], STREAM_SENSORS, 1)
        if not self.on:
            return
        self.coef[:] = [sensors.coefficients(sensors.REALISTIC, dt, c.home) for c in cfgs]
        self.ecp[:] = [_ecp(c) for c in cfgs]
        self.per_chunk = max(sensors.normals_bound(cf, round(dt * 1e6), chunk) for cf in self.coef)
        self.bank = NormalBank.of_seeds([c.world.sensor_seed for c in cfgs], STREAM_SENSORS,
                                        self.per_chunk + N_INIT)
        for i in range(n):
            self.bank.cur[i] = sensors.sensor_init(0, self.coef[i], self.st[i], self.bank.buf[i], self.bank.cur[i])
        world.f_spec[:, 2] = world.bp[:, BP_G]           # at rest on its legs: the accelerometer reads +g

    def arrays(self) -> tuple:
        self.bank.ensure(self.per_chunk)
        return (self.on, self.t0, self.settled, self.coef, self.st, self.out, self.bank.buf, self.bank.cur,
                tuple(self.es), self.ecp, self.xe, self.off)


def _ecp(cfg: SimConfig) -> np.ndarray:
    """The member's estimator configuration, as its autopilot would have it (EKF_* parameters)."""
    return vehicle_config(autopilot_table(cfg), cfg.airframe, cfg.home).estimator.vector()


@big_kernel
def _sense(i, t_usec, X, F_SPEC, coef, sst, sout, snrm, scur, es, ecp, xe, io, scr):
    """Vehicle i's sensors sampled at t_usec and its estimator's period on them (the
    autopilot's order, estimation.py): xe[i] <- the estimate, its yaw continued. Returns
    ekf_converged (0: fit to fly), or -1 if the normals ran out (a bug of the chunk's bound).
    Called, not inlined: one compiled function, where inlined into `_fly` it grew the
    loop's compile by minutes."""
    cur = sensors.sensor_step(t_usec, X[i], F_SPEC[i], coef[i], sst[i], sout[i], snrm[i], scur[i])
    if cur < 0:
        return -1
    scur[i] = cur
    o = sout[i]
    imu, gps, mag, new = io
    for k in range(3):                   # as HIL_SENSOR carries them: float32
        imu[IMU_GYRO + k] = np.float32(o[O_GYRO + k])
        imu[IMU_ACCEL + k] = np.float32(o[O_ACC + k])
        mag[k] = np.float32(o[O_MAG + k])
        gps[GPS_POS + k] = o[O_GPS_POS + k]
        gps[GPS_VEL + k] = o[O_GPS_VEL + k]
    fields = int(o[O_FIELDS])
    new[NEW_MAG] = fields & FIELDS_MAG == FIELDS_MAG
    new[NEW_BARO] = fields & FIELDS_PRESSURE_ALT != 0
    new[NEW_GPS] = o[O_GPS_DUE] != 0.0
    gps[GPS_EPH], gps[GPS_EPV], gps[GPS_SACC] = coef[i, C_GPS_EPH], coef[i, C_GPS_EPV], 0.0
    st = es[ES_ST]
    was_aligned = st[i, S_ALIGNED] != 0.0
    psi_prev = xe[i, X_PSI]
    ekf_vehicle_step(i, es, ecp[i], t_usec / 1e6, imu, gps, float(np.float32(o[O_PALT_M])), mag, new, scr)
    if st[i, S_ALIGNED] != 0.0:
        ekf_output(i, es, xe[i])
        if was_aligned:
            xe[i, X_PSI] = psi_prev + wrap_pi(xe[i, X_PSI] - psi_prev)
    return ekf_converged(i, es, ecp[i])


@big_kernel
def _level(i, es, ecp, xe, scr):
    """The estimator's level calibration at rest on the ground, when it has first converged
    (the autopilot's, vehicle.py): xe[i] <- the estimate after it, its yaw continued."""
    if ekf_fuse_level(i, es, ecp[i], scr) == DID_POS:
        psi_prev = xe[i, X_PSI]
        ekf_output(i, es, xe[i])
        xe[i, X_PSI] = psi_prev + wrap_pi(xe[i, X_PSI] - psi_prev)


@kernel
def _plant_period(i, t_usec, dt, X, W, W_cmd, faults, status, six_dof, windy, S, BP, AF_PLANT, F_SPEC, WIND,
                  wcoef, wgusts, wst, wnrm, wcur, physics, pscr, sscr):
    """Vehicle i's physics over one period from t_usec: the gust at t_usec, then the rigid
    body (or the paper's model) with the rotor commands W_cmd[i]. The world's arrays come one
    by one, as `_fly` unpacked them."""
    EFF, STUCK, STUCK_W = faults
    if six_dof:
        if windy:
            wcur[i] = wind.wind_step(t_usec, dt, S[i, S_PZ], S[i, S_VX:S_VZ + 1], wcoef[i],
                                     wgusts[i], wst[i], WIND[i], wnrm[i], wcur[i])
        rigid_body.step6_vehicle(i, S, W, W_cmd, faults, status, BP[i], WIND, F_SPEC, physics, sscr)
        rigid_body.paper_state_near(S[i], X[i])
    else:
        dynamics.step_vehicle(i, X, W, W_cmd, EFF, STUCK, STUCK_W, status, AF_PLANT[i], physics, pscr)


@kernel
def _reference(i, k, refs, which, XE, OFF, sensed, ref):
    """ref <- vehicle i's reference at period k; on sensors shifted by OFF[i], the estimate's
    offset from the reference's start at take-off (set at k = 0, the settled estimate), as
    an autopilot takes off from where it estimates it is (on the truth's ground, an estimate
    above the reference's start made the controller hold the vehicle down, rocking on its legs)."""
    for j in range(NREF):
        ref[j] = refs[k, which[i], j]
    if sensed and k == 0:
        OFF[i, 0] = XE[i, X_X] - ref[REF_X]
        OFF[i, 1] = XE[i, X_Y] - ref[REF_Y]
        OFF[i, 2] = XE[i, X_Z] - ref[REF_Z]
    if sensed:
        ref[REF_X] += OFF[i, 0]
        ref[REF_Y] += OFF[i, 1]
        ref[REF_Z] += OFF[i, 2]


@kernel
def _log_row(i, li, log_x, log_ref, log_wc, log_w, log_d, log_eff, log_xe, X, ref, W_cmd, W, diag, EFF, x_est):
    """Vehicle i's sample li: truth, reference, commands, rotors, diagnostics, effectiveness,
    and the estimate it flew on (when the log has room for one). The log's arrays come one
    by one, as `_fly` unpacked them."""
    log_x[i, li] = X[i]
    log_ref[i, li] = ref
    log_wc[i, li] = W_cmd[i]
    log_w[i, li] = W[i]
    log_d[i, li] = diag[i]
    log_eff[i, li] = EFF[i]
    if log_xe.shape[1] > 0:
        log_xe[i, li] = x_est


@thread_loop
def _fly(lo, hi, span, refs, which, plant, core, cs, faults, draws, limits, outcome, logs, world, sensing):
    """Periods k0..k1-1 of vehicles lo..hi-1 still flying; vehicle i stops at its failure.
    Without the GIL: `on_threads` runs it on the cores, a share of the vehicles on each (jit.py).
    The arrays come in tuples, as simulate_batch builds them: span (k0, k1, steps, every, dt, settling); plant (X, W, W_cmd, status); core
    (CP, af, poly, diag); cs the CoreState; faults FaultSchedule.arrays; draws (noise, std);
    limits (substeps, crash_speed, crash_angle, diverge_angle, diverge_pos); outcome (alive,
    k_end, why); logs (x, ref, w_cmd, w, diag, eff, x_est); world _WorldArrays.arrays();
    sensing _Sensing.arrays().

    Settling (sensors on): periods k0..k1-1 on the ground from power-on, motors off, until the
    vehicle's estimator has converged; its take-off time t0 is then that period's, and its
    first flying period flies on that period's estimate.
    """
    k0, k1, steps, every, dt, settling = span
    X, W, W_cmd, status = plant
    CP, af, poly, diag = core
    f_onset, f_motor, f_stuck, f_eff, f_count, f_next, EFF, STUCK, STUCK_W = faults
    noise, std = draws
    substeps, crash_speed, crash_angle, diverge_angle, diverge_pos = limits
    alive, k_end, why = outcome
    log_x, log_ref, log_wc, log_w, log_d, log_eff, log_xe = logs
    six_dof, windy, S, BP, AF_PLANT, F_SPEC, WIND, wcoef, wgusts, wst, wnrm, wcur = world
    sensed, T0, settled, scoef, sst, sout, snrm, scur, es, ECP, XE, OFF = sensing
    physics = (dt, substeps, crash_speed, crash_angle)
    dt_usec = round(dt * 1e6)
    noisy = noise.shape[0] > 0
    for i in range(lo, hi):
        cscr = scratch()
        pscr = dynamics.scratch()
        sscr = rigid_body.scratch6()
        escr = ekf_scratch()
        io = (np.zeros(NIMU), np.zeros(NGPS), np.zeros(3), np.zeros(NNEW, dtype=np.bool_))
        xm = np.empty(NX)
        acc = np.full(3, np.nan)           # on the exact state: the core takes it from the velocity
        ref = np.empty(NREF)
        for k in range(k0, k1):
            if not alive[i] or (settling and settled[i]):
                break
            t = k * dt
            t_usec = k * dt_usec if settling else T0[i] + k * dt_usec
            if sensed and (settling or k > 0):
                code = _sense(i, t_usec, X, F_SPEC, scoef, sst, sout, snrm, scur, es, ECP, XE, io, escr)
                if code < 0:
                    alive[i] = False
                    k_end[i] = k
                    why[i] = FAIL_NOT_SETTLED
                    break
                if settling and code == 0:
                    _level(i, es, ECP, XE, escr)
                    settled[i] = True
                    T0[i] = t_usec
                    break
            if not settling:
                _reference(i, k, refs, which, XE, OFF, sensed, ref)
                apply_due(i, t, W, f_onset, f_motor, f_stuck, f_eff, f_count, f_next, EFF, STUCK, STUCK_W)
                for j in range(NX):
                    if sensed:
                        xm[j] = XE[i, j]
                    elif noisy:
                        xm[j] = X[i, j] + std[i, j] * noise[i, k - k0, j]
                    else:
                        xm[j] = X[i, j]
                if sensed:
                    for j in range(3):
                        acc[j] = es[ES_ST][i, S_AWX + j]
                core_vehicle(i, xm, acc, ref, t, dt, CP[i], af, poly, cs, W_cmd, diag, cscr)
                if k % every == 0:
                    _log_row(i, k // every, log_x, log_ref, log_wc, log_w, log_d, log_eff, log_xe, X, ref,
                             W_cmd, W, diag, EFF, xm)
            _plant_period(i, t_usec, dt, X, W, W_cmd, (EFF, STUCK, STUCK_W), status, six_dof, windy, S, BP,
                          AF_PLANT, F_SPEC, WIND, wcoef, wgusts, wst, wnrm, wcur, physics, pscr, sscr)
            if not settling and (k % CHECK_EVERY == 0 or k == steps - 1):
                code = failure_code(X[i], ref, status[i], diverge_angle, diverge_pos)
                if code:
                    alive[i] = False
                    k_end[i] = k + 1
                    why[i] = code


def _reference_tables(cfgs: Sequence[SimConfig], t_all: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """refs (steps, distinct, NREF) and which (N,): one reference table per distinct trajectory,
    not per vehicle (a herd shares one); vehicle i flies refs[:, which[i]]."""
    keys = [(c.trajectory, tuple(c.trajectory_params)) for c in cfgs]
    tables: dict = {}
    for k in keys:
        if k not in tables:
            tables[k] = make_trajectory(k[0], **dict(k[1]))(t_all)
    uniq = list(tables)
    which = np.array([uniq.index(k) for k in keys], dtype=np.int64)
    return np.ascontiguousarray(np.stack([tables[k] for k in uniq], axis=1)), which


def _check_shared(cfgs: Sequence[SimConfig]) -> None:
    if not cfgs:
        raise ValueError("an empty batch")
    base = cfgs[0]
    for c in cfgs:
        if c.mission:
            raise ValueError("missions fly one by one (offline.simulate): the batch flies trajectories")
        for name in SHARED:
            if getattr(c, name) != getattr(base, name):
                raise ValueError(f"a batch shares {name}: {getattr(c, name)!r} != {getattr(base, name)!r}")
        for name in ("plant", "sensors"):
            if getattr(c.world, name) != getattr(base.world, name):
                raise ValueError(f"a batch shares its {name}: {getattr(c.world, name)!r} != "
                                 f"{getattr(base.world, name)!r}")


def simulate_batch(cfgs: Sequence[SimConfig],
                   progress: Callable[[float, int], None] | None = None,
                   detector: Detector | None = None) -> list[FlightRecord]:
    """One FlightRecord per config, as if each had been flown alone. progress(t, flying) is
    called after each stretch of simulated time (CHUNK_S; SENSED_CHUNK_S with sensors).
    detector: a detector plug-in object for the whole batch (else the configs' fdi_plugin
    spec, if any): the loop then steps a period at a time, the plug-in called after each."""
    cfgs = [replace(c, fault_free_companion=False) for c in cfgs]
    _check_shared(cfgs)
    base = cfgs[0]
    wall0 = time.perf_counter()
    n = len(cfgs)
    dt = 1.0 / base.control_hz
    steps = int(round(base.duration_s * base.control_hz))
    every = int(round(base.control_hz / base.log_hz))
    refs, which = _reference_tables(cfgs, np.arange(steps) * dt)

    core = FlightCore.batch([c.core for c in cfgs], base.airframe, dt)
    cs = CoreState.new(n)
    X = np.array([initial_state(refs[0, which[i]]) for i in range(n)])
    W = np.zeros((n, 4))
    W_cmd = np.zeros((n, 4))
    status = np.full(n, dynamics.LANDED, dtype=np.int64)
    diag = np.zeros((n, ND))
    faults = FaultSchedule([list(c.faults) for c in cfgs])
    stds = [c.noise_vector for c in cfgs]
    noisy = [i for i, s in enumerate(stds) if s is not None]
    std = np.array([np.zeros(NX) if s is None else s for s in stds])
    rngs = {i: np.random.default_rng(cfgs[i].noise_seed) for i in noisy}
    sensed = base.world.sensors == "realistic"
    chunk = max(1, int(round((SENSED_CHUNK_S if sensed else CHUNK_S) * base.control_hz)))
    if detector is None and base.fdi_plugin:
        detector = load_detector(base.fdi_plugin)
    plugged = None if detector is None else PluggedDetector(detector, n, base.airframe, dt)
    fly_chunk = 1 if plugged else chunk            # the plug-in: after every period

    nlog = (steps + every - 1) // every
    # vehicle-major, so that each vehicle's samples are contiguous and its record is a view
    log = [np.empty((n, nlog, width)) for width in (NX, refs.shape[2], 4, 4, ND, 4)]
    log.append(np.full((n, nlog if sensed else 0, NX), np.nan))          # the estimate
    alive = np.ones(n, dtype=np.bool_)
    k_end = np.full(n, steps, dtype=np.int64)
    why = np.zeros(n, dtype=np.int64)
    outcome = (alive, k_end, why)
    world = _WorldArrays(cfgs, X, chunk)
    sensing = _Sensing(cfgs, world, chunk, dt)
    limits = (base.physics_substeps, base.crash_speed_mps, base.crash_angle_rad, base.diverge_angle_rad,
              base.diverge_pos_m)
    bundles = ((X, W, W_cmd, status), (core._cp_for(n), core.af, core.poly, diag), cs, faults.arrays)
    no_noise = (np.zeros((0, 0, NX)), std)
    if sensed:                  # on the ground until each estimator has converged
        settle_steps = int(round(SETTLE_MAX_S * base.control_hz))
        for k0 in range(0, settle_steps, chunk):
            on_threads(_fly, n, (k0, min(settle_steps, k0 + chunk), steps, every, dt, True), refs, which, *bundles, no_noise,
                 limits, outcome, tuple(log), world.arrays(), sensing.arrays())
            if sensing.settled[alive].all():
                break
        late = alive & ~sensing.settled
        alive[late], k_end[late], why[late] = False, 0, FAIL_NOT_SETTLED
    for k0 in range(0, steps, fly_chunk):
        if not alive.any():
            break
        k1 = min(steps, k0 + fly_chunk)
        noise = no_noise[0]
        if noisy:
            # the Plant's draws: one standard_normal(NX) per period, in order
            noise = np.zeros((n, k1 - k0, NX))
            for i in noisy:
                noise[i] = rngs[i].standard_normal((k1 - k0, NX))
        on_threads(_fly, n, (k0, k1, steps, every, dt, False), refs, which, *bundles, (noise, std), limits,
             outcome, tuple(log), world.arrays(), sensing.arrays())
        if plugged:
            plugged.after_period(cs, k0 * dt, diag, alive)
        if progress and (not plugged or k1 % chunk == 0 or k1 == steps):
            progress(k1 * dt, int(alive.sum()))
    return _records(cfgs, log, outcome, status, cs, sensing, every, dt, time.perf_counter() - wall0, plugged)


def _records(cfgs, log, outcome, status, cs, sensing: _Sensing, every: int, dt: float, wall: float,
             plugged: PluggedDetector | None = None):
    """Each member's FlightRecord: views of the batch's log up to the samples it flew; its FDI's
    outputs (a plug-in's while it flew, fdi_outputs) and its plug-in's failures."""
    alive, k_end, why = outcome
    n = len(cfgs)
    log_t = (np.arange(log[0].shape[1]) * every) * dt
    records = []
    for i, c in enumerate(cfgs):
        n_i = (k_end[i] + every - 1) // every            # the samples it flew
        fdi = fdi_outputs(cs, i)
        x, ref, wc, w, d, eff = (a[i, :n_i, None] for a in log[:6])        # (T, 1, width) views
        records.append(FlightRecord(
            config=c, t=log_t[:n_i], x=x, ref=ref, w_cmd=wc, w=w, diag=d, eff_true=eff,
            status=status[i:i + 1].copy(), completed=bool(alive[i]),
            end_reason=failure_text(int(why[i]), c) or "duration reached",
            sim_time_s=k_end[i] * dt, wall_time_s=wall / n,
            detected=np.array([fdi.detected]), t_detect=np.array([fdi.t_detect if fdi.detected else 0.0]),
            isolated=fdi.isolated[None], f_est_final=fdi.estimate[None],
            x_est=log[6][i, :n_i, None] if sensing.on else None, t_takeoff=sensing.t0[i:i + 1] / 1e6,
            detector_failures=plugged.failures_of(i) if plugged else ()))
    return records
