"""Offline closed-loop speed: real-time factor of the 100 s helix and per-step costs.

Run: make bench  (or .venv/bin/python benchmarks/bench_offline.py). Results go in
docs/performance.md by hand, with the machine they were measured on.
"""
from __future__ import annotations

import os
import platform
import time

import numpy as np
from numba import njit

from firmware_py.airframe import load_airframe
from firmware_py.core.allocation import allocate
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.fdi import fdi_update, loss_by_inversion
from firmware_py.core.observer import injection, observer_update
from firmware_py.core.observer import VEL
from firmware_py.core.position_loop import desired_attitude
from firmware_py.core.reference import NREF, REF_Z
from firmware_py.core.smc import smc_controls
from firmware_py.core.state import NX, X_Z
from sim_bridge.plant import dynamics
from sim_bridge.plant.faults import MotorFault
from sim_bridge.plant.world import PAPER, from_flags
from sim_bridge.runners.offline import SimConfig, simulate

REPEAT = 5


def best_of(fn, repeat=REPEAT):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


@njit(cache=True)
def _loop_plant(X, W, Wc, E, S, SW, st, af, dt, n):
    for _ in range(n):
        dynamics.step(X, W, Wc, E, S, SW, st, af, dt, 2, 3.0, 1.5)


@njit(cache=True)
def _loop_control(x, ref, integ, cp, af, dt, n):
    u = np.zeros(4)
    s = np.zeros(4)
    w = np.zeros(4)
    g = np.ones(4)
    zr = np.zeros(3)
    att = np.zeros(3)
    for _ in range(n):
        a, b, c = desired_attitude(x, ref, cp, af)
        att[0] = a
        att[1] = b
        att[2] = c
        zr[0] = ref[REF_Z]
        smc_controls(x, zr, att, integ, cp, af, dt, True, u, s)
        allocate(u, g, af, w)


@njit(cache=True)
def _loop_observer(xp, x, w, v, e, cp, af, dt, n):
    ones = np.ones(4)
    a0 = np.zeros(NX)
    a1 = np.zeros(NX)
    inj = np.zeros(6)
    f = np.zeros(4)
    ff = np.zeros(4)
    tm = np.zeros(4)
    iso = np.zeros(4, dtype=np.bool_)
    st = np.zeros(3)
    fa = np.zeros(4)
    for _ in range(n):
        observer_update(xp, x, w, v, e, cp, af, dt, ones, a0, a1, inj)
        injection(e, cp, inj)
        loss_by_inversion(inj, x, w, af, f)
        fdi_update(f, ff, tm, iso, st, x, cp, dt, 0.0, fa)


def main() -> None:
    af = load_airframe("pelican")
    core = CoreConfig(gains=load_gains("default"))
    print(f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    simulate(SimConfig(duration_s=1.0))                      # compile / load the kernels
    real = from_flags(["--turbulence", "moderate"])          # 6-DOF, realistic sensors + EKF, gusts
    simulate(SimConfig(duration_s=1.0, world=real))
    twin = (MotorFault(1, 0.55, 40.0),)
    speed = {}
    for label, faults, world in (("helix 100 s, fault-free (1 vehicle), paper's world", (), PAPER),
                                 ("helix 100 s, 1:0.55@40 + fault-free twin (2 vehicles), paper's world", twin, PAPER),
                                 ("helix 100 s, fault-free (1 vehicle), 6-DOF + sensors + EKF + moderate turbulence",
                                  (), real),
                                 ("helix 100 s, 1:0.55@40 + twin, 6-DOF + sensors + EKF + moderate turbulence",
                                  twin, real)):
        cfg = SimConfig(trajectory="helix", duration_s=100.0, faults=faults, world=world)
        best, med = best_of(lambda: simulate(cfg))
        speed[(bool(faults), world is real)] = 100 / best
        print(f"{label}: best {best:.3f} s, median {med:.3f} s -> {100 / best:.0f}x real time (best), "
              f"{100 / med:.0f}x (median); {best / 50000 * 1e6:.1f} us per 2 ms control period "
              f"(the real world's: settling on the ground included)")
    for twin_too in (False, True):
        print(f"real world / paper's world, {'2 vehicles' if twin_too else '1 vehicle'}: "
              f"{speed[(twin_too, True)] / speed[(twin_too, False)]:.0%} of the speed")
    n = 100_000
    X = np.zeros((1, NX))
    X[0, X_Z] = 5
    W = np.full((1, 4), af.hover_omega)
    args = (X, W, W.copy(), np.ones((1, 4)), np.zeros((1, 4), bool), np.zeros((1, 4)),
            np.zeros(1, dtype=np.int64), af.vector(), 0.002)
    _loop_plant(*args, 10)
    best, _ = best_of(lambda: _loop_plant(*args, n))
    print(f"plant: {best / n * 1e6:.2f} us per control period (2 RK4 steps)")
    x = X[0].copy()
    ref = np.zeros(NREF)
    ref[REF_Z] = 5
    cp = core.vector()
    _loop_control(x, ref, np.zeros(4), cp, af.vector(), 0.002, 10)
    best, _ = best_of(lambda: _loop_control(x, ref, np.zeros(4), cp, af.vector(), 0.002, n))
    print(f"controller (position loop + SMC + allocation): {best / n * 1e6:.2f} us per period")
    w = np.full(4, af.hover_omega)
    v = x[list(VEL)]                                        # [vx, vy, vz, p, q, r]
    _loop_observer(x.copy(), x, w, v.copy(), np.zeros(6), cp, af.vector(), 0.002, 10)
    best, _ = best_of(lambda: _loop_observer(x.copy(), x, w, v.copy(), np.zeros(6), cp, af.vector(), 0.002, n))
    print(f"observer + FDI: {best / n * 1e6:.2f} us per period")


if __name__ == "__main__":
    main()
