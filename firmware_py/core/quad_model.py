"""The paper's quadrotor model, eqs (1)-(11), as one compiled kernel.

It is the model the controller and the observer are designed from, and the plant
(sim_bridge.dynamics) integrates the same equations as physical truth, adding
what only the physical vehicle has: motor lag, faults, ground contact.

Corrections to the printed equations (docs/paper_readings.md): l is counted once
(it is inside U2, U3); angular drag keeps the sign of the rate, -K w|w|;
gamma = W1 - W2 + W3 - W4 is the rotor-speed residue in rad/s.
State X = [x, xd, y, yd, z, zd, phi, phid, theta, thetad, psi, psid], z up.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from firmware_py.airframe import (B, D, G, IR, IX, IY, IZ, KFAX, KFAY, KFAZ, KFTX, KFTY,
                                  KFTZ, L, M)

NX = 12


@njit(cache=True)
def derivative(x, w, eff, af, out):
    """Xdot of one vehicle. w: rotor speeds (4,) rad/s, eff: 1 - loss per rotor (4,)."""
    b = af[B]
    d = af[D]
    l = af[L]
    t1 = b * eff[0] * w[0] * w[0]
    t2 = b * eff[1] * w[1] * w[1]
    t3 = b * eff[2] * w[2] * w[2]
    t4 = b * eff[3] * w[3] * w[3]
    u1 = t1 + t2 + t3 + t4                                   # eq (8)
    u2 = l * (t4 - t2)                                       # eq (9)
    u3 = l * (t1 - t3)                                       # eq (10)
    u4 = d / b * (-t1 + t2 - t3 + t4)                        # eq (11)
    gam = w[0] - w[1] + w[2] - w[3]                          # eq (7), notes item 1
    m = af[M]
    ix = af[IX]
    iy = af[IY]
    iz = af[IZ]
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
    out[1] = u1 / m * (sps * sph + cps * sth * cph) - af[KFTX] / m * x[1]
    out[2] = x[3]
    out[3] = u1 / m * (-cps * sph + sps * sth * cph) - af[KFTY] / m * x[3]
    out[4] = x[5]
    out[5] = u1 / m * cth * cph - af[KFTZ] / m * x[5] - af[G]
    out[6] = p
    out[7] = (iy - iz) / ix * q * r + af[IR] / ix * q * gam - af[KFAX] / ix * p * abs(p) + u2 / ix
    out[8] = q
    out[9] = (iz - ix) / iy * p * r - af[IR] / iy * p * gam - af[KFAY] / iy * q * abs(q) + u3 / iy
    out[10] = r
    out[11] = (ix - iy) / iz * p * q - af[KFAZ] / iz * r * abs(r) + u4 / iz


def derivative_of(x, w, eff, af) -> np.ndarray:
    """Pure wrapper returning Xdot of one vehicle (tests, analysis)."""
    out = np.empty(NX)
    derivative(np.asarray(x, float), np.asarray(w, float), np.asarray(eff, float),
               np.asarray(af, float), out)
    return out
