"""Sliding-mode observer, eqs (16)-(22) and Appendix B.

The observer runs the paper's model on the commanded controls and tracks the six
velocity-level states [vx, vy, vz, p, q, r] (the position-level states are
measured, Y = C X). Per channel, with the estimation error e = v - v~:
    dv~/dt = f(X) + g(X) u + L e + K sat(e / delta)
L e is the Luenberger term with a constant gain eta per channel (notes item 8),
K sat(e / delta) is v_dis of eq (22) with the paper's K. Once on the sliding
surface the injection L e + K sat(e / delta) is the equivalent injection v_eq:
the acceleration the model does not explain, i.e. the fault f(t) of eq (16).

Discretised by the trapezoidal rule between two measurements, with the rotor
command held over the period, so that fault-free manoeuvres leave ~no residual.
"""
from __future__ import annotations

from firmware_py.core.config import ODL0, OK0, OL0
from firmware_py.core.jit import kernel
from firmware_py.core.quad_model import derivative
from firmware_py.core.smc import sat
from firmware_py.core.state import X_RATE, X_VEL

VEL = X_VEL + X_RATE        # indices of [vx, vy, vz, p, q, r] in X


@kernel
def injection(e, cp, out):
    """Equivalent injection v_eq = L e + K sat(e / delta), six channels."""
    for j in range(6):
        out[j] = cp[OL0 + j] * e[j] + cp[OK0 + j] * sat(e[j] / cp[ODL0 + j])


@kernel
def observer_update(x_prev, x, w_prev, v_est, e, cp, af, dt, ones, a0, a1, inj):
    """Propagate v~ over the last period and return the new error in e (in place).

    x_prev, w_prev: measured state and rotor command at the previous step.
    """
    derivative(x_prev, w_prev, ones, af, a0)
    derivative(x, w_prev, ones, af, a1)
    injection(e, cp, inj)
    for j in range(6):
        k = VEL[j]
        v_est[j] += dt * (0.5 * (a0[k] + a1[k]) + inj[j])
        e[j] = x[k] - v_est[j]
