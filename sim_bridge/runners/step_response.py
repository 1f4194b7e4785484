"""The paper's tuning experiment (§III-A, Appendix C): SMC step responses, batched.

The SMC alone (no position loop) flies the plant from hover at 5 m with steps of
z = +1 m and phi = theta = psi = 0.3 rad, all starting at t = 1 s. Returns the
error series per channel, from which eq (45)'s fitness is computed.

One code path: `step_responses` flies N vehicles, each with its own packed core
vector (N, NCP), in one compiled kernel (shares of the vehicles on threads, the time loop
inside each); `step_response` is a batch of one.
"""
from __future__ import annotations

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.core.allocation import allocate
from firmware_py.core.config import CoreConfig
from firmware_py.core.jit import on_threads, thread_loop
from firmware_py.core.smc import smc_controls
from firmware_py.core.state import NX, X_PHI, X_PSI, X_THETA, X_Z
from sim_bridge.plant import dynamics

STEP = (1.0, 0.3, 0.3, 0.3)      # z [m], phi, theta, psi [rad]
HOVER_Z = 5.0
CRASH_SPEED, CRASH_ANGLE = 3.0, 1.5


@thread_loop
def _fly(lo, hi, CP, af, hover_w, n, dt, t_step, amp, substeps, plant, out):
    """Each vehicle i in lo..hi-1 flies its whole step response; out[i, k] = (z, phi, theta,
    psi) at step k. plant = (X, W, Wc, EFF, STUCK, STUCK_W, STATUS), (N, ...) arrays; each
    vehicle works on its own rows and scratch, so shares of them run on threads (jit.py)."""
    X, W, Wc, EFF, STUCK, STUCK_W, STATUS = plant
    physics = (dt, substeps, CRASH_SPEED, CRASH_ANGLE)
    for i in range(lo, hi):
        cp = CP[i]
        pscr = dynamics.scratch()
        X[i, :] = 0.0
        X[i, X_Z] = HOVER_Z
        for j in range(4):
            W[i, j] = hover_w
            Wc[i, j] = hover_w
        integ = np.zeros(4)
        u = np.zeros(4)
        s = np.zeros(4)
        w = np.zeros(4)
        gains = np.ones(4)
        zref = np.zeros(3)
        att = np.zeros(3)
        for k in range(n):
            on = k * dt >= t_step
            zref[0] = HOVER_Z + (amp[0] if on else 0.0)
            for j in range(3):
                att[j] = amp[j + 1] if on else 0.0
            x = X[i]
            out[i, k, 0] = x[X_Z]
            out[i, k, 1] = x[X_PHI]
            out[i, k, 2] = x[X_THETA]
            out[i, k, 3] = x[X_PSI]
            smc_controls(x, zref, att, integ, cp, af, dt, True, u, s)
            allocate(u, gains, af, w)
            for j in range(4):
                Wc[i, j] = w[j]
            dynamics.step_vehicle(i, X, W, Wc, EFF, STUCK, STUCK_W, STATUS, af, physics, pscr)


def step_responses(cps: np.ndarray, airframe: Airframe, duration_s: float = 5.0, t_step: float = 1.0,
                   control_hz: float = 500.0, substeps: int = 2,
                   channels=(0, 1, 2, 3)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (T,), reference (T,4), responses (N,T,4)) of N vehicles with core vectors cps (N, NCP)."""
    cps = np.ascontiguousarray(np.atleast_2d(cps), dtype=np.float64)
    nv = cps.shape[0]
    dt = 1.0 / control_hz
    n = int(round(duration_s * control_hz))
    amp = np.array([STEP[c] if c in channels else 0.0 for c in range(4)])
    t = np.arange(n) * dt
    ref = np.tile([HOVER_Z, 0.0, 0.0, 0.0], (n, 1))
    ref[t >= t_step] += amp
    out = np.zeros((nv, n, 4))
    if nv:
        plant = (np.zeros((nv, NX)), np.zeros((nv, 4)), np.zeros((nv, 4)), np.ones((nv, 4)),
                 np.zeros((nv, 4), np.bool_), np.zeros((nv, 4)), np.zeros(nv, np.int64))
        on_threads(_fly, nv, cps, airframe.vector(), airframe.hover_omega, n, dt, t_step, amp, int(substeps), plant, out)
    return t, ref, out


def step_response(core: CoreConfig, airframe: Airframe, duration_s: float = 5.0,
                  t_step: float = 1.0, control_hz: float = 500.0, substeps: int = 2,
                  channels=(0, 1, 2, 3)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, reference (T,4), response (T,4)) for steps on the given channels [z, phi, theta, psi]."""
    t, ref, out = step_responses(core.vector()[None, :], airframe, duration_s, t_step,
                                 control_hz, substeps, channels)
    return t, ref, out[0]


def fitness(t: np.ndarray, ref: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Eq (45) per channel: 1 / (mean squared error + 0.1); out (T,4) -> (4,), (N,T,4) -> (N,4).

    A response that diverged to inf/NaN scores 0, the worst possible.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        mse = np.mean((ref - out) ** 2, axis=-2)
    return np.where(np.isfinite(mse), 1.0 / (np.nan_to_num(mse, nan=np.inf) + 0.1), 0.0)
