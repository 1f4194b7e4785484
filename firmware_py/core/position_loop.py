"""PD position loop, eq (37), and the desired attitude, eqs (38)-(40).

Reference r = [xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psid, psid_rate] (reference.py).
With feedforward off this is the paper's form: acc = kp (pd - p) - kd v.
With feedforward on: acc = a_d + kp (pd - p) + kd (v_d - v) (notes item 6).
Eqs (38)-(39) hold for psi = 0; the commanded acceleration is first rotated into
the yaw frame so they hold for any heading. Angles are clamped (notes item 7).
"""
from __future__ import annotations

import math

from firmware_py.airframe import G
from firmware_py.core.config import ANGMAX, FF, KD0, KP0
from firmware_py.core.jit import kernel
from firmware_py.core.reference import (REF_AX, REF_AY, REF_AZ, REF_PSI, REF_VX, REF_VY, REF_VZ,
                                        REF_X, REF_Y, REF_Z)
from firmware_py.core.state import X_PSI, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z


@kernel
def desired_attitude(x, ref, cp, af):
    """Returns (phi_d, theta_d, psi_d) for one vehicle."""
    ff = cp[FF]
    ax = ff * ref[REF_AX] + cp[KP0] * (ref[REF_X] - x[X_X]) + cp[KD0] * (ff * ref[REF_VX] - x[X_VX])
    ay = (ff * ref[REF_AY] + cp[KP0 + 1] * (ref[REF_Y] - x[X_Y])
          + cp[KD0 + 1] * (ff * ref[REF_VY] - x[X_VY]))
    az = (ff * ref[REF_AZ] + cp[KP0 + 2] * (ref[REF_Z] - x[X_Z])
          + cp[KD0 + 2] * (ff * ref[REF_VZ] - x[X_VZ]))
    psi = x[X_PSI]
    axb = math.cos(psi) * ax + math.sin(psi) * ay
    ayb = -math.sin(psi) * ax + math.cos(psi) * ay
    azg = max(az + af[G], 0.1 * af[G])          # never ask for a downward thrust
    amax = cp[ANGMAX]
    theta_d = math.atan(axb / azg)                                   # eq (39)
    phi_d = math.atan(-ayb / math.sqrt(axb * axb + azg * azg))       # eq (38)
    theta_d = min(max(theta_d, -amax), amax)
    phi_d = min(max(phi_d, -amax), amax)
    return phi_d, theta_d, ref[REF_PSI]                              # eq (40): psi_d from ref
