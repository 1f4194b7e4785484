"""Sliding-mode controller on z, phi, theta, psi: eqs (13)-(15) and (44).

Per channel, with e = q_d - q (notes item 3, error at rate level):
    s = de + c e
    u = g^-1(X) [ qdd_d + c de - f~(X) + k sat(s / phi) + ki int(e) ]
f~ is the model without the gamma (rotor gyroscopic) term, which the paper treats
as an unmeasured disturbance. The integral (eq 44) sits inside g^-1 so that ki has
the units of the channel's acceleration per (error x second); it integrates only
inside the boundary layer, is clamped, and is frozen while the vehicle rests on
the ground.
"""
from __future__ import annotations

import math


from firmware_py.airframe import G, GX, GY, GZ, IX, IY, IZ, KFAX_I, KFAY_I, KFAZ_I, KFTZ_M, M
from firmware_py.core.config import C0, IMAX0, K0, KI0, PHI0
from firmware_py.core.jit import kernel
from firmware_py.core.state import X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VZ, X_Z


@kernel
def sat(v):
    return min(max(v, -1.0), 1.0)


@kernel
def smc_controls(x, zref, att_d, integ, cp, af, dt, integrate, u_out, s_out):
    """Controls U_R = [U1, U2, U3, U4] (N, N.m) for one vehicle; updates integ in place.

    zref = (zd, vzd, azd); att_d = (phi_d, theta_d, psi_d) with zero rate/acc refs.
    """
    m = af[M]
    ix = af[IX]
    iy = af[IY]
    iz = af[IZ]
    p = x[X_P]
    q = x[X_Q]
    r = x[X_R]
    # Channel errors and reference accelerations [z, phi, theta, psi].
    e0 = zref[0] - x[X_Z]
    de0 = zref[1] - x[X_VZ]
    e1 = att_d[0] - x[X_PHI]
    de1 = -p
    e2 = att_d[1] - x[X_THETA]
    de2 = -q
    e3 = att_d[2] - x[X_PSI]
    e3 = math.atan2(math.sin(e3), math.cos(e3))      # shortest way round in yaw
    de3 = -r
    # f~(X): the model's drift without the gamma term.
    f0 = -af[KFTZ_M] * x[X_VZ] - af[G]
    f1 = af[GX] * q * r - af[KFAX_I] * p * abs(p)
    f2 = af[GY] * p * r - af[KFAY_I] * q * abs(q)
    f3 = af[GZ] * p * q - af[KFAZ_I] * r * abs(r)
    es = (e0, e1, e2, e3)
    des = (de0, de1, de2, de3)
    fs = (f0, f1, f2, f3)
    acc_ref = (zref[2], 0.0, 0.0, 0.0)
    v = [0.0, 0.0, 0.0, 0.0]
    for j in range(4):
        c = cp[C0 + j]
        s = des[j] + c * es[j]
        # Conditional integration (anti-windup): only inside the boundary layer, where
        # the loop is linear; a large step does not wind the integral up.
        if integrate and abs(s) < cp[PHI0 + j]:
            lim = cp[IMAX0 + j]
            integ[j] = min(max(integ[j] + es[j] * dt, -lim), lim)
        v[j] = (acc_ref[j] + c * des[j] - fs[j] + cp[K0 + j] * sat(s / cp[PHI0 + j])
                + cp[KI0 + j] * integ[j])
        s_out[j] = s
    tilt = max(math.cos(x[X_PHI]) * math.cos(x[X_THETA]), 0.5)
    u_out[0] = max(m / tilt * v[0], 0.0)       # g_z = cos(phi) cos(theta) / m
    u_out[1] = ix * v[1]                       # g = 1 / Ix (l once, notes item 2)
    u_out[2] = iy * v[2]
    u_out[3] = iz * v[3]
