"""The paper's quadrotor model, eqs (1)-(11), as one compiled kernel.

It is the model the controller and the observer are designed from, and the plant
(sim_bridge.plant.dynamics) integrates the same equations as physical truth, adding
what only the physical vehicle has: motor lag, faults, ground contact.

Corrections to the printed equations (docs/paper_readings.md): l is counted once
(it is inside U2, U3); angular drag keeps the sign of the rate, -K w|w|;
gamma = W1 - W2 + W3 - W4 is the rotor-speed residue in rad/s.
State X = [x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid], z up (indices: state.py).
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import (BM, DZ, G, GX, GY, GZ, IRX, IRY, KFAX_I, KFAY_I, KFAZ_I,
                                  KFTX_M, KFTY_M, KFTZ_M, LBX, LBY)
from firmware_py.core.jit import kernel
from firmware_py.core.state import (NX, X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ,
                                    X_X, X_Y, X_Z)


@kernel
def attitude_trig(x):
    """(sin phi, cos phi, sin theta, cos theta, sin psi, cos psi) of state x."""
    return (math.sin(x[X_PHI]), math.cos(x[X_PHI]), math.sin(x[X_THETA]), math.cos(x[X_THETA]),
            math.sin(x[X_PSI]), math.cos(x[X_PSI]))


@kernel
def angular_acceleration(x, w, eff, af):
    """The rotational half of `derivative` (eq 2): (p', q', r') of state x at rotor speeds w,
    without the translational half's trigonometry (the residual detector's model, fdi.py)."""
    q1 = eff[0] * w[0] * w[0]
    q2 = eff[1] * w[1] * w[1]
    q3 = eff[2] * w[2] * w[2]
    q4 = eff[3] * w[3] * w[3]
    gam = w[0] - w[1] + w[2] - w[3]                          # eq (7), notes item 1
    p = x[X_P]
    q = x[X_Q]
    r = x[X_R]
    return (af[GX] * q * r + af[IRX] * q * gam - af[KFAX_I] * p * abs(p) + af[LBX] * (q4 - q2),
            af[GY] * p * r - af[IRY] * p * gam - af[KFAY_I] * q * abs(q) + af[LBY] * (q1 - q3),
            af[GZ] * p * q - af[KFAZ_I] * r * abs(r) + af[DZ] * (-q1 + q2 - q3 + q4))


@kernel
def derivative(x, w, eff, af, out):
    """Xdot of one vehicle. w: rotor speeds (4,) rad/s, eff: 1 - loss per rotor (4,)."""
    # Effective Omega^2 per rotor: thrust T_i = b e_i w_i^2 (eq 8's terms), so that
    # U1 = b sum, U2 = l b (q4 - q2), U3 = l b (q1 - q3), U4 = d (-q1 + q2 - q3 + q4) (eqs 8-11).
    q1 = eff[0] * w[0] * w[0]
    q2 = eff[1] * w[1] * w[1]
    q3 = eff[2] * w[2] * w[2]
    q4 = eff[3] * w[3] * w[3]
    a = (q1 + q2 + q3 + q4) * af[BM]                         # U1 / m
    sph, cph, sth, cth, sps, cps = attitude_trig(x)
    out[X_X] = x[X_VX]
    out[X_VX] = a * (sps * sph + cps * sth * cph) - af[KFTX_M] * x[X_VX]
    out[X_Y] = x[X_VY]
    out[X_VY] = a * (-cps * sph + sps * sth * cph) - af[KFTY_M] * x[X_VY]
    out[X_Z] = x[X_VZ]
    out[X_VZ] = a * cth * cph - af[KFTZ_M] * x[X_VZ] - af[G]
    out[X_PHI] = x[X_P]
    out[X_THETA] = x[X_Q]
    out[X_PSI] = x[X_R]
    out[X_P], out[X_Q], out[X_R] = angular_acceleration(x, w, eff, af)


def derivative_of(x, w, eff, af) -> np.ndarray:
    """Pure wrapper returning Xdot of one vehicle (tests, analysis)."""
    out = np.empty(NX)
    derivative(np.asarray(x, float), np.asarray(w, float), np.asarray(eff, float),
               np.asarray(af, float), out)
    return out
