"""Control allocation, eqs (25) and (33)-(36), reconfiguration gains and saturation.

Gamma maps squared rotor speeds to U = [U1, U2, U3, U4]. Its exact inverse is used:
the printed eqs (33) and (35) carry the U3 term with the sign flipped relative to
eqs (10) and (25) (docs/paper_readings.md).

Reconfiguration multiplies each rotor's squared speed by a gain from the estimated
loss F^ (computed by the observer, never read from the plant):
    addition (eq 30): W^2 = (1 + F^) W_R^2  - adds back the lost control, Gamma F^ W_R^2
    scaling  (eq 32): W^2 = W_R^2 / (1 - F^)
    none            : W^2 = W_R^2 (passive SMC)
Saturation to [0, omega_max^2] with priority: roll/pitch torque first, then thrust
(scaled down or up to fit), then yaw torque (scaled to what is left), then a clip.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import B, D, L, WMAX
from firmware_py.core.jit import kernel

NONE, ADDITION, SCALING = 0, 1, 2


def gamma_matrix(af: np.ndarray) -> np.ndarray:
    """Gamma of eq (25): U = Gamma @ W^2."""
    b, l, d = af[B], af[L], af[D]
    return np.array([[b, b, b, b],
                     [0.0, -b * l, 0.0, b * l],
                     [b * l, 0.0, -b * l, 0.0],
                     [-d, d, -d, d]])


@kernel
def motor_gains(f_hat, mode, out):
    for i in range(4):
        f = f_hat[i]
        if mode == ADDITION:
            out[i] = 1.0 + f
        elif mode == SCALING:
            out[i] = 1.0 / (1.0 - f)
        else:
            out[i] = 1.0


@kernel
def allocate(u, gains, af, w_out):
    """Rotor speed commands (4,) for controls u (4,) with per-rotor gains (4,)."""
    b = af[B]
    bl = af[B] * af[L]
    d = af[D]
    wmax2 = af[WMAX] * af[WMAX]
    thr = u[0] / (4.0 * b)
    # Components of Gamma^-1 u: collective, roll/pitch, yaw.
    r2 = u[1] / (2.0 * bl)
    r3 = u[2] / (2.0 * bl)
    y4 = u[3] / (4.0 * d)
    rp = (r3, -r2, -r3, r2)
    yw = (-y4, y4, -y4, y4)
    t = np.empty(4)
    r = np.empty(4)
    y = np.empty(4)
    for i in range(4):
        t[i] = gains[i] * thr
        r[i] = gains[i] * rp[i]
        y[i] = gains[i] * yw[i]
    # 1. roll/pitch alone must fit in the range.
    spread = r.max() - r.min()
    if spread > wmax2:
        r *= wmax2 / spread
    # 2. thrust scaled by a in [lo, hi] so that 0 <= a t + r <= wmax2, closest to 1.
    lo = 0.0
    hi = 1e9
    for i in range(4):
        if t[i] > 1e-12:
            lo = max(lo, -r[i] / t[i])
            hi = min(hi, (wmax2 - r[i]) / t[i])
    a = 1.0
    if lo <= hi:
        a = min(max(1.0, lo), hi)
    # 3. yaw scaled by c in [0, 1] to the room left.
    c = 1.0
    for i in range(4):
        base = a * t[i] + r[i]
        if y[i] > 1e-12:
            c = min(c, max(wmax2 - base, 0.0) / y[i])
        elif y[i] < -1e-12:
            c = min(c, max(base, 0.0) / -y[i])
    for i in range(4):
        w2 = min(max(a * t[i] + r[i] + c * y[i], 0.0), wmax2)
        w_out[i] = math.sqrt(w2)


@kernel
def controls_of(w, af, u_out):
    """U = Gamma W^2 for the commanded rotor speeds (what the observer assumes applied)."""
    b = af[B]
    l = af[L]
    d = af[D]
    w1 = w[0] * w[0]
    w2 = w[1] * w[1]
    w3 = w[2] * w[2]
    w4 = w[3] * w[3]
    u_out[0] = b * (w1 + w2 + w3 + w4)
    u_out[1] = b * l * (w4 - w2)
    u_out[2] = b * l * (w1 - w3)
    u_out[3] = d * (-w1 + w2 - w3 + w4)
