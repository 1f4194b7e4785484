"""PD position loop, eq (37), and the desired attitude, eqs (38)-(40).

Reference r = [xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psid, psid_rate].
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


@kernel
def desired_attitude(x, ref, cp, af):
    """Returns (phi_d, theta_d, psi_d) for one vehicle."""
    ff = cp[FF]
    ax = ff * ref[6] + cp[KP0] * (ref[0] - x[0]) + cp[KD0] * (ff * ref[3] - x[1])
    ay = ff * ref[7] + cp[KP0 + 1] * (ref[1] - x[2]) + cp[KD0 + 1] * (ff * ref[4] - x[3])
    az = ff * ref[8] + cp[KP0 + 2] * (ref[2] - x[4]) + cp[KD0 + 2] * (ff * ref[5] - x[5])
    psi = x[10]
    axb = math.cos(psi) * ax + math.sin(psi) * ay
    ayb = -math.sin(psi) * ax + math.cos(psi) * ay
    azg = max(az + af[G], 0.1 * af[G])          # never ask for a downward thrust
    amax = cp[ANGMAX]
    theta_d = math.atan(axb / azg)                                   # eq (39)
    phi_d = math.atan(-ayb / math.sqrt(axb * axb + azg * azg))       # eq (38)
    theta_d = min(max(theta_d, -amax), amax)
    phi_d = min(max(phi_d, -amax), amax)
    return phi_d, theta_d, ref[9]                                    # eq (40): psi_d from ref
