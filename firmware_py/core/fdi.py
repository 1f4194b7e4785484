"""Fault detection, isolation and estimation from the observer's injection alone.

Two estimators of the loss F_i of each motor:
  inversion (default): the injection is mapped back to a control deficit
      dU = [m n.a_xyz, Ix a_p, Iy a_q, Iz a_r]   (n: thrust axis)
    and, since a loss F of rotor i removes Gamma[:, i] F_i W_i^2,
      F = -(Gamma^-1 dU) / W^2
    with W the rotor commands over the same period (notes item 9).
  polynomial (the paper's, §III-B): F_i = p_i(v_i), v_i the injection on the axis
    motor i acts on with the sign its loss gives (motors 1, 3: pitch; 2, 4: roll),
    p_i fitted by `aftc calibrate` on flights with known injected faults.
Detection: a motor's filtered estimate above the threshold for the persistence
time isolates it; the first isolation is the detection. FDI runs only airborne.
"""
from __future__ import annotations

import numpy as np

from firmware_py.airframe import B, D, IX, IY, IZ, L, M
from firmware_py.core.config import (FDI_DELAY, FDI_MINALT, FDI_PERSIST, FDI_TAU, FDI_THR, FMAX)
from firmware_py.core.jit import kernel
from firmware_py.core.quad_model import attitude_trig
from firmware_py.core.state import X_Z

# Columns of the FDI state (`fdi_update`'s state, CoreState.fdi): detected (0 or 1), the time
# of detection, the time airborne (FDI starts after cp[FDI_DELAY] of it).
DETECTED, T_DETECT, AIRBORNE_S = range(3)
NFDI = 3

# Sign of the injection on its axis when motor i loses effectiveness.
POLY_AXIS = (4, 3, 4, 3)          # injection channel: q for motors 1, 3; p for 2, 4
POLY_SIGN = (-1.0, 1.0, 1.0, -1.0)
OBSERVABLE_W2 = 100.0**2          # (rad/s)^2: below this a rotor's loss is not estimated


@kernel
def loss_by_inversion(inj, x, w, af, out):
    sph, cph, sth, cth, sps, cps = attitude_trig(x)
    n0 = sps * sph + cps * sth * cph
    n1 = -cps * sph + sps * sth * cph
    n2 = cth * cph
    du1 = af[M] * (n0 * inj[0] + n1 * inj[1] + n2 * inj[2])
    du2 = af[IX] * inj[3]
    du3 = af[IY] * inj[4]
    du4 = af[IZ] * inj[5]
    # Gamma^-1 du, as allocation's inverse (eqs 33-36)
    t = du1 / (4 * af[B])
    r2 = du2 / (2 * af[B] * af[L])
    r3 = du3 / (2 * af[B] * af[L])
    yw = du4 / (4 * af[D])
    y0 = t + r3 - yw
    y1 = t - r2 + yw
    y2 = t - r3 - yw
    y3 = t + r2 + yw
    ys = (y0, y1, y2, y3)
    # A rotor commanded near zero tells nothing about its effectiveness: its estimate
    # is NaN (unobservable) and the filter holds its last value.
    for i in range(4):
        w2 = w[i] * w[i]
        out[i] = min(max(-ys[i] / w2, -1.0), 2.0) if w2 > OBSERVABLE_W2 else np.nan


@kernel
def loss_by_polynomial(inj, poly, out):
    for i in range(4):
        v = max(POLY_SIGN[i] * inj[POLY_AXIS[i]], 0.0)
        acc = 0.0
        for c in poly[i]:
            acc = acc * v + c
        out[i] = acc if v > 0.0 else 0.0


@kernel
def fdi_update(f_raw, f_filt, timers, isolated, state, x, cp, dt, t, f_applied):
    """Filter, detect, isolate. state = [detected, t_detect, airborne_time] (in place, NFDI).

    Writes the loss the reconfiguration may use into f_applied.
    """
    enabled = x[X_Z] > cp[FDI_MINALT]
    if enabled:
        state[AIRBORNE_S] += dt
    else:
        state[AIRBORNE_S] = 0.0
    enabled = enabled and state[AIRBORNE_S] >= cp[FDI_DELAY]
    alpha = dt / (cp[FDI_TAU] + dt)
    for i in range(4):
        if enabled:
            if not np.isnan(f_raw[i]):
                f_filt[i] += alpha * (f_raw[i] - f_filt[i])
            if f_filt[i] > cp[FDI_THR]:
                timers[i] += dt
            else:
                timers[i] = 0.0
            if timers[i] >= cp[FDI_PERSIST] and not isolated[i]:
                isolated[i] = True
                if state[DETECTED] == 0.0:
                    state[DETECTED] = 1.0
                    state[T_DETECT] = t
        else:
            timers[i] = 0.0
            if state[DETECTED] == 0.0:
                f_filt[i] = 0.0      # before any detection, nothing to hold
        f_applied[i] = min(max(f_filt[i], 0.0), cp[FMAX]) if isolated[i] else 0.0
