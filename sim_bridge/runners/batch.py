"""Many offline flights stepped together: plant, controller, observer and reconfiguration
for N vehicles as arrays (N, ...), each vehicle with its own gains, faults, noise and reference.

One compiled loop flies every vehicle through a stretch of time (`_fly`, parallel over the
vehicles on all cores), calling the single flight's kernels: the firmware core's
`core_vehicle`, the plant's `step_vehicle`, the fault schedule's `apply_due` and the
divergence rule `failure_code`. So each member's record equals `offline.simulate` of its
config flown alone (without the fault-free twin). The configurations must share what the
loop shares: airframe, duration, control and log rates, physics substeps and the
divergence limits.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
from numba import prange

from firmware_py.core.fdi import DETECTED, T_DETECT
from firmware_py.core.flight_core import ND, CoreState, FlightCore, core_vehicle, scratch
from firmware_py.core.jit import parallel_loop
from firmware_py.core.state import NX
from firmware_py.core.trajectories import make_trajectory
from sim_bridge.plant import dynamics, rigid_body, wind
from sim_bridge.plant.body_params import NBP
from sim_bridge.plant.body_state import NS, S_PZ, S_VX, S_VZ
from sim_bridge.plant.rng import STREAM_WIND, NormalBank
from sim_bridge.plant.faults import FaultSchedule, apply_due
from sim_bridge.runners.offline import ON_SENSORS_NEEDS_A_MISSION, CHECK_EVERY, FlightRecord, SimConfig, failure_code, failure_text, initial_state

SHARED = ("airframe", "duration_s", "control_hz", "physics_substeps", "log_hz", "crash_speed_mps",
          "crash_angle_rad", "diverge_pos_m", "diverge_angle_rad")
CHUNK_S = 2.0              # simulated time per call of the compiled loop (progress, noise draws)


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


@parallel_loop
def _fly(span, refs, which, plant, core, cs, faults, draws, limits, outcome, logs, world):
    """Periods k0..k1-1 of every vehicle still flying; vehicle i stops at its failure.

    The arrays come in tuples, unpacked here, outside the prange (jit.py), as simulate_batch
    builds them: span (k0, k1, steps, every, dt); plant (X, W, W_cmd, status); core (CP, af,
    poly, diag); cs the CoreState; faults FaultSchedule.arrays; draws (noise, std); limits
    (substeps, crash_speed, crash_angle, diverge_angle, diverge_pos); outcome (alive, k_end,
    why); logs (x, ref, w_cmd, w, diag, eff); world _WorldArrays.arrays().
    """
    k0, k1, steps, every, dt = span
    X, W, W_cmd, status = plant
    CP, af, poly, diag = core
    f_onset, f_motor, f_stuck, f_eff, f_count, f_next, EFF, STUCK, STUCK_W = faults
    noise, std = draws
    substeps, crash_speed, crash_angle, diverge_angle, diverge_pos = limits
    alive, k_end, why = outcome
    log_x, log_ref, log_wc, log_w, log_d, log_eff = logs
    six_dof, windy, S, BP, AF_PLANT, F_SPEC, WIND, wcoef, wgusts, wst, wnrm, wcur = world
    physics = (dt, substeps, crash_speed, crash_angle)
    dt_usec = round(dt * 1e6)
    n = X.shape[0]
    noisy = noise.shape[0] > 0
    for i in prange(n):
        cscr = scratch()
        pscr = dynamics.scratch()
        sscr = rigid_body.scratch6()
        xm = np.empty(NX)
        for k in range(k0, k1):
            if not alive[i]:
                break
            t = k * dt
            apply_due(i, t, W, f_onset, f_motor, f_stuck, f_eff, f_count, f_next, EFF, STUCK, STUCK_W)
            ref = refs[k, which[i]]
            if noisy:
                for j in range(NX):
                    xm[j] = X[i, j] + std[i, j] * noise[i, k - k0, j]
            else:
                for j in range(NX):
                    xm[j] = X[i, j]
            core_vehicle(i, xm, ref, t, dt, CP[i], af, poly, cs, W_cmd, diag, cscr)
            if k % every == 0:
                li = k // every
                log_x[i, li] = X[i]
                log_ref[i, li] = ref
                log_wc[i, li] = W_cmd[i]
                log_w[i, li] = W[i]
                log_d[i, li] = diag[i]
                log_eff[i, li] = EFF[i]
            if six_dof:
                if windy:
                    wcur[i] = wind.wind_step(k * dt_usec, dt, S[i, S_PZ], S[i, S_VX:S_VZ + 1], wcoef[i],
                                             wgusts[i], wst[i], WIND[i], wnrm[i], wcur[i])
                rigid_body.step6_vehicle(i, S, W, W_cmd, (EFF, STUCK, STUCK_W), status, BP[i], WIND, F_SPEC,
                                         physics, sscr)
                rigid_body.paper_state_near(S[i], X[i])
            else:
                dynamics.step_vehicle(i, X, W, W_cmd, EFF, STUCK, STUCK_W, status, AF_PLANT[i], physics, pscr)
            if k % CHECK_EVERY == 0 or k == steps - 1:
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


def simulate_batch(cfgs: Sequence[SimConfig],
                   progress: Callable[[float, int], None] | None = None) -> list[FlightRecord]:
    """One FlightRecord per config, as if each had been flown alone. progress(t, flying) is
    called after each stretch of CHUNK_S simulated seconds."""
    cfgs = [replace(c, fault_free_companion=False) for c in cfgs]
    if not cfgs:
        raise ValueError("an empty batch")
    base = cfgs[0]
    for c in cfgs:
        if c.mission:
            raise ValueError("missions fly one by one (offline.simulate): the batch flies trajectories")
        for name in SHARED:
            if getattr(c, name) != getattr(base, name):
                raise ValueError(f"a batch shares {name}: {getattr(c, name)!r} != {getattr(base, name)!r}")
        if c.world.sensors != "ideal":
            raise ValueError(ON_SENSORS_NEEDS_A_MISSION)
        if c.world.plant != base.world.plant:
            raise ValueError(f"a batch shares its plant: {c.world.plant!r} != {base.world.plant!r}")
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
    chunk = max(1, int(round(CHUNK_S * base.control_hz)))

    nlog = (steps + every - 1) // every
    # vehicle-major, so that each vehicle's samples are contiguous and its record is a view
    log = [np.empty((n, nlog, width)) for width in (NX, refs.shape[2], 4, 4, ND, 4)]
    alive = np.ones(n, dtype=np.bool_)
    k_end = np.full(n, steps, dtype=np.int64)
    why = np.zeros(n, dtype=np.int64)
    world = _WorldArrays(cfgs, X, chunk)
    limits = (base.physics_substeps, base.crash_speed_mps, base.crash_angle_rad, base.diverge_angle_rad,
              base.diverge_pos_m)
    for k0 in range(0, steps, chunk):
        k1 = min(steps, k0 + chunk)
        noise = np.zeros((0, 0, NX))
        if noisy:
            # the Plant's draws: one standard_normal(NX) per period, in order
            noise = np.zeros((n, k1 - k0, NX))
            for i in noisy:
                noise[i] = rngs[i].standard_normal((k1 - k0, NX))
        _fly((k0, k1, steps, every, dt), refs, which, (X, W, W_cmd, status),
             (core._cp_for(n), core.af, core.poly, diag), cs, faults.arrays, (noise, std), limits,
             (alive, k_end, why), tuple(log), world.arrays())
        if progress:
            progress(k1 * dt, int(alive.sum()))
        if not alive.any():
            break
    wall = time.perf_counter() - wall0
    log_t = (np.arange(nlog) * every) * dt
    records = []
    for i, c in enumerate(cfgs):
        n_i = (k_end[i] + every - 1) // every            # the samples it flew
        x, ref, wc, w, d, eff = (a[i, :n_i, None] for a in log)        # (T, 1, width) views
        records.append(FlightRecord(
            config=c, t=log_t[:n_i], x=x, ref=ref, w_cmd=wc, w=w, diag=d, eff_true=eff,
            status=status[i:i + 1].copy(), completed=bool(alive[i]),
            end_reason=failure_text(int(why[i]), c) or "duration reached",
            sim_time_s=k_end[i] * dt, wall_time_s=wall / n,
            detected=cs.fdi[i:i + 1, DETECTED] > 0.5, t_detect=cs.fdi[i:i + 1, T_DETECT].copy(),
            isolated=cs.isolated[i:i + 1].copy(), f_est_final=cs.f_filt[i:i + 1].copy()))
    return records
