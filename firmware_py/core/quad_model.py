"""The paper's quadrotor model, eqs (1)-(11), as one compiled kernel.

It is the model the controller and the observer are designed from, and the plant
(sim_bridge.plant.dynamics) integrates the same equations as physical truth, adding
what only the physical vehicle has: motor lag, faults, ground contact.

Corrections to the printed equations (docs/paper_readings.md): l is counted once
(it is inside U2, U3); angular drag keeps the sign of the rate, -K w|w|;
gamma = W1 - W2 + W3 - W4 is the rotor-speed residue in rad/s.
State X = [x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid], z up.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import (BM, DZ, G, GX, GY, GZ, IRX, IRY, KFAX_I, KFAY_I, KFAZ_I,
                                  KFTX_M, KFTY_M, KFTZ_M, LBX, LBY)
from firmware_py.core.jit import kernel

NX = 12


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
    gam = w[0] - w[1] + w[2] - w[3]                          # eq (7), notes item 1
    sph = math.sin(x[6])
    cph = math.cos(x[6])
    sth = math.sin(x[8])
    cth = math.cos(x[8])
    sps = math.sin(x[10])
    cps = math.cos(x[10])
    p = x[7]
    q = x[9]
    r = x[11]
    out[0] = x[1]
    out[1] = a * (sps * sph + cps * sth * cph) - af[KFTX_M] * x[1]
    out[2] = x[3]
    out[3] = a * (-cps * sph + sps * sth * cph) - af[KFTY_M] * x[3]
    out[4] = x[5]
    out[5] = a * cth * cph - af[KFTZ_M] * x[5] - af[G]
    out[6] = p
    out[7] = af[GX] * q * r + af[IRX] * q * gam - af[KFAX_I] * p * abs(p) + af[LBX] * (q4 - q2)
    out[8] = q
    out[9] = af[GY] * p * r - af[IRY] * p * gam - af[KFAY_I] * q * abs(q) + af[LBY] * (q1 - q3)
    out[10] = r
    out[11] = af[GZ] * p * q - af[KFAZ_I] * r * abs(r) + af[DZ] * (-q1 + q2 - q3 + q4)


def derivative_of(x, w, eff, af) -> np.ndarray:
    """Pure wrapper returning Xdot of one vehicle (tests, analysis)."""
    out = np.empty(NX)
    derivative(np.asarray(x, float), np.asarray(w, float), np.asarray(eff, float),
               np.asarray(af, float), out)
    return out
