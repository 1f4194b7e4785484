"""Plant physics: the paper's equations integrated as truth, with motors, faults and ground.

The equations of motion are firmware_py.core.quad_model.derivative (eqs 1-11, one
place for them); here they are integrated by fixed-step RK4, with rotor speeds
bounded to [0, omega_max], an optional first-order motor lag, the physical motor
faults (effectiveness, stuck rotor) and ground contact.

Every kernel works on a batch: X has shape (N, NX), rotor arrays (N, 4). A single
vehicle is N = 1. Compiled with numba so one code path serves both.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import B, G, M, TAU, WMAX
from firmware_py.core.jit import kernel, vehicle_loop
from firmware_py.core.quad_model import derivative
from firmware_py.core.state import NX, X_P, X_PHI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ, X_Z

# Plant status flags, one per vehicle.
AIRBORNE, LANDED, CRASHED = 0, 1, 2


@kernel
def _rk4(x, w, eff, af, h, k1, k2, k3, k4, tmp):
    derivative(x, w, eff, af, k1)
    for j in range(NX):
        tmp[j] = x[j] + 0.5 * h * k1[j]
    derivative(tmp, w, eff, af, k2)
    for j in range(NX):
        tmp[j] = x[j] + 0.5 * h * k2[j]
    derivative(tmp, w, eff, af, k3)
    for j in range(NX):
        tmp[j] = x[j] + h * k3[j]
    derivative(tmp, w, eff, af, k4)
    for j in range(NX):
        x[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@kernel
def _ground_contact(x, w, eff, af, crash_speed, crash_angle):
    """Project the state onto z >= 0. Returns the plant status for this vehicle."""
    if x[X_Z] > 0.0:
        return AIRBORNE
    impact = -x[X_VZ]
    tilted = abs(x[X_PHI]) > crash_angle or abs(x[X_THETA]) > crash_angle
    if impact > crash_speed or (tilted and impact > 0.1):
        return CRASHED
    x[X_Z] = 0.0
    if x[X_VZ] < 0.0:
        x[X_VZ] = 0.0
    lift = 0.0
    for i in range(4):
        lift += af[B] * eff[i] * w[i] * w[i]
    if lift * math.cos(x[X_PHI]) * math.cos(x[X_THETA]) <= af[M] * af[G]:
        # Resting on its legs: the ground holds it flat and still (yaw kept).
        x[X_VX] = 0.0
        x[X_VY] = 0.0
        x[X_VZ] = 0.0
        x[X_PHI] = 0.0
        x[X_P] = 0.0
        x[X_THETA] = 0.0
        x[X_Q] = 0.0
        x[X_R] = 0.0
        return LANDED
    return AIRBORNE


@kernel
def scratch():
    """Work arrays of one vehicle's step: k1..k4, tmp (NX each), w (4)."""
    return np.empty(NX), np.empty(NX), np.empty(NX), np.empty(NX), np.empty(NX), np.empty(4)


@kernel
def step_vehicle(i, X, W, W_cmd, EFF, STUCK, STUCK_W, status, af, physics, scr):
    """Vehicle i of `step`'s arrays over dt (see `step`); physics = (dt, substeps, crash_speed,
    crash_angle)."""
    if status[i] == CRASHED:
        return
    dt, substeps, crash_speed, crash_angle = physics
    k1, k2, k3, k4, tmp, w = scr
    h = dt / substeps
    wmax = af[WMAX]
    tau = af[TAU]
    alpha = math.exp(-h / tau) if tau > 0.0 else 0.0
    for _ in range(substeps):
        for j in range(4):
            c = min(max(W_cmd[i, j], 0.0), wmax)
            W[i, j] = c + alpha * (W[i, j] - c)
            if STUCK[i, j]:
                W[i, j] = STUCK_W[i, j]
            w[j] = W[i, j]
        _rk4(X[i], w, EFF[i], af, h, k1, k2, k3, k4, tmp)
        status[i] = _ground_contact(X[i], w, EFF[i], af, crash_speed, crash_angle)
        if status[i] == CRASHED:
            break


@vehicle_loop
def step(X, W, W_cmd, EFF, STUCK, STUCK_W, status, af, dt, substeps, crash_speed, crash_angle):
    """Advance N vehicles by dt with `substeps` RK4 steps, rotor commands held (ZOH).

    X (N,NX) state and W (N,4) actual rotor speeds are updated in place; status (N,)
    holds AIRBORNE/LANDED/CRASHED (a crashed vehicle is frozen). Commands are
    clipped to [0, omega_max]; with motor_tau > 0 each rotor follows its command
    as a first-order lag (exact over each substep); a stuck rotor keeps STUCK_W.
    """
    scr = scratch()
    physics = (dt, substeps, crash_speed, crash_angle)
    for i in range(X.shape[0]):
        step_vehicle(i, X, W, W_cmd, EFF, STUCK, STUCK_W, status, af, physics, scr)
