"""Many offline flights stepped together: plant, controller, observer and reconfiguration
for N vehicles as arrays (N, ...), each vehicle with its own gains, faults and reference.

The per-vehicle arithmetic is the single flight's (the kernels loop over vehicles), so
each member's record equals `offline.simulate` of its config flown alone (without the
fault-free twin). The configurations must share what the loop shares: airframe, duration,
control and log rates, physics substeps and the divergence limits.
"""
from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from firmware_py.core.flight_core import ND, CoreState, FlightCore
from firmware_py.core.trajectories import make_trajectory
from sim_bridge import dynamics
from sim_bridge.faults import FaultSchedule
from sim_bridge.offline import FlightRecord, SimConfig, failure, initial_state

SHARED = ("airframe", "duration_s", "control_hz", "physics_substeps", "log_hz", "crash_speed_mps",
          "crash_angle_rad", "diverge_pos_m", "diverge_angle_rad")


def simulate_batch(cfgs: Sequence[SimConfig]) -> list[FlightRecord]:
    """One FlightRecord per config, as if each had been flown alone."""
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
    wall0 = time.perf_counter()
    n = len(cfgs)
    dt = 1.0 / base.control_hz
    steps = int(round(base.duration_s * base.control_hz))
    every = int(round(base.control_hz / base.log_hz))
    t_all = np.arange(steps) * dt
    # one reference table per distinct trajectory, not per vehicle (a herd shares one)
    keys = [(c.trajectory, tuple(c.trajectory_params)) for c in cfgs]
    tables: dict = {}
    for k in keys:
        if k not in tables:
            tables[k] = make_trajectory(k[0], **dict(k[1]))(t_all)
    uniq = list(tables)
    which = np.array([uniq.index(k) for k in keys])
    refs = np.stack([tables[k] for k in uniq], axis=1)            # (steps, distinct, 11)

    core = FlightCore.batch([c.core for c in cfgs], base.airframe, dt)
    cstate = CoreState.new(n)
    af = base.airframe.vector()
    X = np.array([initial_state(refs[0, which[i]]) for i in range(n)])
    W = np.zeros((n, 4))
    W_cmd = np.zeros((n, 4))
    status = np.full(n, dynamics.LANDED, dtype=np.int64)
    diag = np.zeros((n, ND))
    faults = FaultSchedule([list(c.faults) for c in cfgs])
    REF = np.empty((n, refs.shape[2]))

    nlog = (steps + every - 1) // every
    log = {name: np.empty((nlog, n, width)) for name, width in
           (("x", 12), ("ref", refs.shape[2]), ("w_cmd", 4), ("w", 4), ("diag", ND), ("eff", 4))}
    log_t = np.empty(nlog)
    k_end = np.full(n, steps)
    reason = ["duration reached"] * n
    alive = np.ones(n, dtype=bool)
    final = [None] * n                    # (status, fdi, isolated, f_filt) at each one's end
    li = 0
    for k in range(steps):
        t = k * dt
        faults.apply(t, W)
        REF[:] = refs[k, which]
        core.step(cstate, X, REF, t, W_cmd, diag)
        if k % every == 0:
            log_t[li] = t
            for name, arr in (("x", X), ("ref", REF), ("w_cmd", W_cmd), ("w", W), ("diag", diag),
                              ("eff", faults.eff)):
                log[name][li] = arr
            li += 1
        dynamics.step(X, W, W_cmd, faults.eff, faults.stuck, faults.stuck_w, status, af, dt,
                      base.physics_substeps, base.crash_speed_mps, base.crash_angle_rad)
        if k % 25 == 0 or k == steps - 1:
            for i in np.flatnonzero(alive):
                why = failure(X[i], REF[i], status[i], cfgs[i])
                if why:
                    alive[i], k_end[i], reason[i] = False, k + 1, why
                    final[i] = (int(status[i]), cstate.fdi[i].copy(), cstate.isolated[i].copy(),
                                cstate.f_filt[i].copy())
            if not alive.any():
                break
    wall = time.perf_counter() - wall0
    records = []
    for i, c in enumerate(cfgs):
        st, fdi, iso, ff = final[i] or (int(status[i]), cstate.fdi[i], cstate.isolated[i], cstate.f_filt[i])
        n_i = min(li, (k_end[i] + every - 1) // every)            # the samples it flew
        sl = slice(0, n_i)
        records.append(FlightRecord(
            config=c, t=log_t[sl].copy(), x=log["x"][sl, i:i + 1].copy(), ref=log["ref"][sl, i:i + 1].copy(),
            w_cmd=log["w_cmd"][sl, i:i + 1].copy(), w=log["w"][sl, i:i + 1].copy(),
            diag=log["diag"][sl, i:i + 1].copy(), eff_true=log["eff"][sl, i:i + 1].copy(),
            status=np.array([st]), completed=bool(alive[i]), end_reason=reason[i],
            sim_time_s=k_end[i] * dt, wall_time_s=wall / n,
            detected=np.array([fdi[0] > 0.5]), t_detect=np.array([fdi[1]]),
            isolated=np.array([iso]).astype(bool), f_est_final=np.array([ff])))
    return records
