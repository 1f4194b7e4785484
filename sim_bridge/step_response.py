"""The paper's tuning experiment (§III-A, Appendix C): SMC step responses.

The SMC alone (no position loop) flies the plant from hover at 5 m with steps of
z = +1 m and phi = theta = psi = 0.3 rad, all starting at t = 1 s. Returns the
error series per channel, from which eq (45)'s fitness is computed.
"""
from __future__ import annotations

import numpy as np

from firmware_py.airframe import Airframe
from firmware_py.core.allocation import allocate
from firmware_py.core.config import CoreConfig
from firmware_py.core.smc import smc_controls
from sim_bridge import dynamics

STEP = (1.0, 0.3, 0.3, 0.3)      # z [m], phi, theta, psi [rad]


def step_response(core: CoreConfig, airframe: Airframe, duration_s: float = 5.0,
                  t_step: float = 1.0, control_hz: float = 500.0, substeps: int = 2,
                  channels=(0, 1, 2, 3)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, reference (T,4), response (T,4)) for steps on the given channels [z, phi, theta, psi]."""
    dt = 1.0 / control_hz
    n = int(round(duration_s * control_hz))
    cp, af = core.vector(), airframe.vector()
    X = np.zeros((1, 12))
    X[0, 4] = 5.0
    W = np.full((1, 4), airframe.hover_omega)
    Wc = W.copy()
    eff, stuck, stuck_w = np.ones((1, 4)), np.zeros((1, 4), bool), np.zeros((1, 4))
    status = np.zeros(1, dtype=np.int64)
    integ, u, s, w = np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4)
    gains = np.ones(4)
    zref, att = np.zeros(3), np.zeros(3)
    t = np.arange(n) * dt
    ref = np.zeros((n, 4))
    out = np.zeros((n, 4))
    for k in range(n):
        r = np.array([5.0, 0.0, 0.0, 0.0])
        if t[k] >= t_step:
            for c in channels:
                r[c] += STEP[c]
        zref[0] = r[0]
        att[:] = r[1:]
        x = X[0]
        ref[k] = r
        out[k] = (x[4], x[6], x[8], x[10])
        smc_controls(x, zref, att, integ, cp, af, dt, True, u, s)
        allocate(u, gains, af, w)
        Wc[0] = w
        dynamics.step(X, W, Wc, eff, stuck, stuck_w, status, af, dt, substeps, 3.0, 1.5)
    return t, ref, out


def fitness(t: np.ndarray, ref: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Eq (45) per channel: 1 / (mean squared error + 0.1)."""
    e = ref - out
    return 1.0 / (np.mean(e**2, axis=0) + 0.1)
