"""Full 6-DOF rigid-body truth dynamics of the quadrotor, as compiled kernels.

State s (body_state.py, NS = 13): CoM position and velocity in ENU, the quaternion body FLU ->
world ENU, body rates in FLU. Parameters: BodyParams.vector() (body_params.py, BP_*). Newton
in the world frame, Euler's equations with the full inertia in the body frame, quaternion
kinematics; rotor thrust and drag torque per motor, gyroscopic and rotor-reaction torques,
linear drag on the air-relative velocity, quadratic angular drag (docs/rigid_body.md).

`step6` mirrors dynamics.step (same motor lag, clipping, faults, ground contact and status
flags) on this state, and also returns the specific force an accelerometer at the CoM reads.
Every kernel is pure over numpy arrays; batches are (N, ...) arrays, a single vehicle N = 1.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.core.jit import kernel, vehicle_loop
from firmware_py.core.state import (NX, X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ,
                                    X_X, X_Y, X_Z)
from sim_bridge.plant.body_params import (BP_B0, BP_KRD, BP_CPX, BP_CPY, BP_CPZ, BP_G, BP_HR0, BP_INV_M,
                                          BP_IXX, BP_IXY, BP_IXZ, BP_IYY, BP_IYZ, BP_IZZ, BP_JXX,
                                          BP_JXY, BP_JXZ, BP_JYY, BP_JYZ, BP_JZZ, BP_KAX, BP_KAY,
                                          BP_KAZ, BP_KLX, BP_KLY, BP_KLZ, BP_MG, BP_RXN, BP_TAU0,
                                          BP_TX0, BP_TY0, BP_TZ0, BP_WMAX)
from sim_bridge.plant.body_state import (NS, S_PX, S_PY, S_PZ, S_QW, S_QX, S_QY, S_QZ, S_VX, S_VY,
                                         S_VZ, S_WX, S_WY, S_WZ)
from sim_bridge.plant.dynamics import AIRBORNE, CRASHED, LANDED


@kernel
def rotation(s):
    """Rows of R (body -> world) of s's quaternion, exact for any non-zero norm (RK4's
    intermediate stages are not unit): (r11, r12, r13, r21, r22, r23, r31, r32, r33)."""
    qw, qx, qy, qz = s[S_QW], s[S_QX], s[S_QY], s[S_QZ]
    k = 2.0 / (qw * qw + qx * qx + qy * qy + qz * qz)
    return (1.0 - k * (qy * qy + qz * qz), k * (qx * qy - qw * qz), k * (qx * qz + qw * qy),
            k * (qx * qy + qw * qz), 1.0 - k * (qx * qx + qz * qz), k * (qy * qz - qw * qx),
            k * (qx * qz - qw * qy), k * (qy * qz + qw * qx), 1.0 - k * (qx * qx + qy * qy))


@kernel
def euler_zyx(s):
    """(phi, theta, psi) of s's unit quaternion, R = Rz(psi) Ry(theta) Rx(phi); psi in (-pi, pi]."""
    qw, qx, qy, qz = s[S_QW], s[S_QX], s[S_QY], s[S_QZ]
    phi = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    st = min(max(2.0 * (qw * qy - qz * qx), -1.0), 1.0)
    psi = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return phi, math.asin(st), psi


@kernel
def _air_drag(s, w, bp, wind, rot):
    """Drag on the air-relative velocity u = R^T (v - wind), in body axes: -K u, and the
    rotors' drag -c (sum |w_i|) u in the rotor plane (x, y)."""
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = rot
    ax = s[S_VX] - wind[0]
    ay = s[S_VY] - wind[1]
    az = s[S_VZ] - wind[2]
    ux = r11 * ax + r21 * ay + r31 * az
    uy = r12 * ax + r22 * ay + r32 * az
    rd = bp[BP_KRD] * (abs(w[0]) + abs(w[1]) + abs(w[2]) + abs(w[3]))
    return (-(bp[BP_KLX] + rd) * ux, -(bp[BP_KLY] + rd) * uy,
            -bp[BP_KLZ] * (r13 * ax + r23 * ay + r33 * az))


@kernel
def _rotor_sums(w, eff, bp):
    """Thrust sum eff_i b_i w_i^2, the rotors' torque about x, y, z, and their angular
    momentum about body z (sum spin_i I_r w_i; a lost blade still spins its motor)."""
    thrust = tx = ty = tz = hz = 0.0
    for i in range(4):
        q = eff[i] * w[i] * w[i]
        thrust += bp[BP_B0 + i] * q
        tx += bp[BP_TX0 + i] * q
        ty += bp[BP_TY0 + i] * q
        tz += bp[BP_TZ0 + i] * q
        hz += bp[BP_HR0 + i] * w[i]
    return thrust, tx, ty, tz, hz


@kernel
def derivative6(s, w, eff, bp, wind, out):
    """sdot of one vehicle. w rotor speeds (4,) rad/s, eff 1 - loss per rotor (4,) on thrust
    and drag torque, wind (3,) world air velocity m/s."""
    rot = rotation(s)
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = rot
    dx, dy, dz = _air_drag(s, w, bp, wind, rot)
    thrust, tx, ty, tz, hz = _rotor_sums(w, eff, bp)
    fz = dz + thrust
    im = bp[BP_INV_M]
    out[S_PX] = s[S_VX]
    out[S_PY] = s[S_VY]
    out[S_PZ] = s[S_VZ]
    out[S_VX] = (r11 * dx + r12 * dy + r13 * fz) * im
    out[S_VY] = (r21 * dx + r22 * dy + r23 * fz) * im
    out[S_VZ] = (r31 * dx + r32 * dy + r33 * fz) * im - bp[BP_G]
    p, q, r = s[S_WX], s[S_WY], s[S_WZ]
    # Drag acting away from the CoM (a payload moved it) adds its moment.
    tx += bp[BP_CPY] * dz - bp[BP_CPZ] * dy
    ty += bp[BP_CPZ] * dx - bp[BP_CPX] * dz
    tz += bp[BP_CPX] * dy - bp[BP_CPY] * dx
    # Euler: I wdot = tau - w x (I w + H_rotors) - K w|w|.
    lx = bp[BP_IXX] * p + bp[BP_IXY] * q + bp[BP_IXZ] * r
    ly = bp[BP_IXY] * p + bp[BP_IYY] * q + bp[BP_IYZ] * r
    lz = bp[BP_IXZ] * p + bp[BP_IYZ] * q + bp[BP_IZZ] * r + hz
    tx += -(q * lz - r * ly) - bp[BP_KAX] * p * abs(p)
    ty += -(r * lx - p * lz) - bp[BP_KAY] * q * abs(q)
    tz += -(p * ly - q * lx) - bp[BP_KAZ] * r * abs(r)
    out[S_WX] = bp[BP_JXX] * tx + bp[BP_JXY] * ty + bp[BP_JXZ] * tz
    out[S_WY] = bp[BP_JXY] * tx + bp[BP_JYY] * ty + bp[BP_JYZ] * tz
    out[S_WZ] = bp[BP_JXZ] * tx + bp[BP_JYZ] * ty + bp[BP_JZZ] * tz
    # qdot = q (x) (0, w) / 2: w is in the body frame.
    qw, qx, qy, qz = s[S_QW], s[S_QX], s[S_QY], s[S_QZ]
    out[S_QW] = 0.5 * (-qx * p - qy * q - qz * r)
    out[S_QX] = 0.5 * (qw * p + qy * r - qz * q)
    out[S_QY] = 0.5 * (qw * q - qx * r + qz * p)
    out[S_QZ] = 0.5 * (qw * r + qx * q - qy * p)


@kernel
def specific_force(s, w, eff, bp, wind, out):
    """What an accelerometer at the CoM reads in flight, body FLU (m/s^2): (thrust + drag)/m."""
    dx, dy, dz = _air_drag(s, w, bp, wind, rotation(s))
    thrust = _rotor_sums(w, eff, bp)[0]
    out[0] = dx * bp[BP_INV_M]
    out[1] = dy * bp[BP_INV_M]
    out[2] = (dz + thrust) * bp[BP_INV_M]


@kernel
def _rk4(s, w, eff, bp, wind, h, k1, k2, k3, k4, tmp):
    derivative6(s, w, eff, bp, wind, k1)
    for j in range(NS):
        tmp[j] = s[j] + 0.5 * h * k1[j]
    derivative6(tmp, w, eff, bp, wind, k2)
    for j in range(NS):
        tmp[j] = s[j] + 0.5 * h * k2[j]
    derivative6(tmp, w, eff, bp, wind, k3)
    for j in range(NS):
        tmp[j] = s[j] + h * k3[j]
    derivative6(tmp, w, eff, bp, wind, k4)
    for j in range(NS):
        s[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    # RK4 does not keep |q| = 1; drift would scale R.
    n = 1.0 / math.sqrt(s[S_QW] ** 2 + s[S_QX] ** 2 + s[S_QY] ** 2 + s[S_QZ] ** 2)
    s[S_QW] *= n
    s[S_QX] *= n
    s[S_QY] *= n
    s[S_QZ] *= n


GROUND_FRICTION = 0.5     # Coulomb coefficient of the legs on the ground: a slide brakes at 0.5 g
GROUND_LEVEL_RATE = 10.0  # rad/s: a tilted body settles onto its legs this fast (6 deg in 10 ms)


@kernel
def _ground_contact6(s, w, eff, bp, crash_speed, crash_angle, h):
    """Project s onto z >= 0 as dynamics._ground_contact does, but for the slide: a body
    resting on its legs keeps its horizontal velocity less what friction (GROUND_FRICTION)
    takes over the substep h, and settles level at GROUND_LEVEL_RATE, where the paper's model
    stops and levels it at once (a 1 m/s skim stopped in one 1 ms substep is 100 g, a 6 deg
    tilt levelled in one is 100 rad/s: beyond any IMU's range, so the estimator never saw
    either). Returns the plant status."""
    if s[S_PZ] > 0.0:
        return AIRBORNE
    impact = -s[S_VZ]
    phi, theta, psi = euler_zyx(s)
    tilted = abs(phi) > crash_angle or abs(theta) > crash_angle
    if impact > crash_speed or (tilted and impact > 0.1):
        return CRASHED
    s[S_PZ] = 0.0
    if s[S_VZ] < 0.0:
        s[S_VZ] = 0.0
    thrust = _rotor_sums(w, eff, bp)[0]
    r33 = rotation(s)[8]                                     # cos(phi) cos(theta)
    if thrust * r33 <= bp[BP_MG]:
        # Resting on its legs: the ground holds it level (yaw kept), friction brakes its slide.
        speed = math.hypot(s[S_VX], s[S_VY])
        brake = GROUND_FRICTION * bp[BP_G] * h
        keep = 0.0 if speed <= brake else 1.0 - brake / speed
        s[S_VX] *= keep
        s[S_VY] *= keep
        s[S_VZ] = 0.0
        s[S_WX] = 0.0
        s[S_WY] = 0.0
        s[S_WZ] = 0.0
        _level_toward(s, psi, GROUND_LEVEL_RATE * h)
        return LANDED
    return AIRBORNE


@kernel
def _level_toward(s, psi, most):
    """Rotate s's attitude toward level at yaw psi by at most `most` rad (all the way when
    nearer): q <- Exp(a) q with a along the rotation from q to the level quaternion."""
    qw, qx, qy, qz = s[S_QW], s[S_QX], s[S_QY], s[S_QZ]
    if qx == 0.0 and qy == 0.0:                        # level already (resting): nothing to do
        return
    tw, tz = math.cos(0.5 * psi), math.sin(0.5 * psi)
    # d = t conj(q): the world-frame rotation from q to t
    dw = tw * qw + tz * qz
    dx = -tw * qx + tz * qy
    dy = -tw * qy - tz * qx
    dz = -tw * qz + tz * qw
    if dw < 0.0:
        dw, dx, dy, dz = -dw, -dx, -dy, -dz
    half = math.atan2(math.sqrt(dx * dx + dy * dy + dz * dz), dw)
    if 2.0 * half <= most:
        s[S_QW], s[S_QX], s[S_QY], s[S_QZ] = tw, 0.0, 0.0, tz
        return
    f = math.sin(0.5 * most) / math.sin(half)          # d^(most / angle): the same axis, less angle
    ew, ex, ey, ez = math.cos(0.5 * most), f * dx, f * dy, f * dz
    s[S_QW] = ew * qw - ex * qx - ey * qy - ez * qz
    s[S_QX] = ew * qx + ex * qw + ey * qz - ez * qy
    s[S_QY] = ew * qy - ex * qz + ey * qw + ez * qx
    s[S_QZ] = ew * qz + ex * qy - ey * qx + ez * qw


@kernel
def _rotor_reaction(s, dh, bp):
    """The body's share of a step dh in the rotors' angular momentum (about body z): the
    motors' torque that changed their speed reacts on the body, I dw = -dh z."""
    s[S_WX] -= bp[BP_JXZ] * dh
    s[S_WY] -= bp[BP_JYZ] * dh
    s[S_WZ] -= bp[BP_JZZ] * dh


@kernel
def scratch6():
    """Work arrays of one vehicle's step: k1..k4, tmp (NS each), w, alpha (4 each)."""
    return (np.empty(NS), np.empty(NS), np.empty(NS), np.empty(NS), np.empty(NS), np.empty(4),
            np.empty(4))


@kernel
def step6_vehicle(i, S, W, W_cmd, faults, status, bp, WIND, F_SPEC, physics, scr):
    """Vehicle i of `step6`'s arrays over dt (see `step6`); faults = (EFF, STUCK, STUCK_W),
    physics = (dt, substeps, crash_speed, crash_angle); bp is this vehicle's parameters."""
    if status[i] == CRASHED:
        return
    EFF, STUCK, STUCK_W = faults
    dt, substeps, crash_speed, crash_angle = physics
    k1, k2, k3, k4, tmp, w, alpha = scr
    h = dt / substeps
    wmax = bp[BP_WMAX]
    for j in range(4):
        tau = bp[BP_TAU0 + j]
        alpha[j] = math.exp(-h / tau) if tau > 0.0 else 0.0
    v0x, v0y, v0z = S[i, S_VX], S[i, S_VY], S[i, S_VZ]
    gx, gy, gz = 0.0, 0.0, 0.0              # velocity the ground's contact changed this period (world)
    for _ in range(substeps):
        dh = 0.0
        for j in range(4):
            c = min(max(W_cmd[i, j], 0.0), wmax)
            before = W[i, j]
            W[i, j] = c + alpha[j] * (W[i, j] - c)
            if STUCK[i, j]:
                W[i, j] = STUCK_W[i, j]
            w[j] = W[i, j]
            dh += bp[BP_HR0 + j] * (w[j] - before)
        if bp[BP_RXN] > 0.0:
            _rotor_reaction(S[i], dh, bp)
        _rk4(S[i], w, EFF[i], bp, WIND[i], h, k1, k2, k3, k4, tmp)
        vx, vy, vz = S[i, S_VX], S[i, S_VY], S[i, S_VZ]
        status[i] = _ground_contact6(S[i], w, EFF[i], bp, crash_speed, crash_angle, h)
        if status[i] == CRASHED:
            break
        gx, gy, gz = gx + S[i, S_VX] - vx, gy + S[i, S_VY] - vy, gz + S[i, S_VZ] - vz
    landed = status[i] == LANDED
    if landed:
        # the whole period's velocity change is the ground's (a touchdown's impulse, friction
        # braking a slide): the rest is the weight, carried by thrust and normal force
        gx, gy, gz = S[i, S_VX] - v0x, S[i, S_VY] - v0y, S[i, S_VZ] - v0z
    else:
        specific_force(S[i], w, EFF[i], bp, WIND[i], F_SPEC[i])
    if landed or (status[i] != CRASHED and (gx != 0.0 or gy != 0.0 or gz != 0.0)):
        # Held by the ground, g up in the body frame; and the ground's impulse, a contact force
        # the accelerometer feels (the legs stopping a fall or a slide), its mean over the period.
        r = rotation(S[i])
        for k in range(3):
            if landed:
                F_SPEC[i, k] = r[6 + k] * bp[BP_G]
            F_SPEC[i, k] += (r[k] * gx + r[3 + k] * gy + r[6 + k] * gz) / dt


@vehicle_loop
def step6(S, W, W_cmd, faults, status, bp, WIND, F_SPEC, dt, substeps, crash_speed, crash_angle):
    """Advance N vehicles by dt with `substeps` RK4 steps, rotor commands held (ZOH).

    S (N,NS) state and W (N,4) actual rotor speeds are updated in place; status (N,) holds
    AIRBORNE/LANDED/CRASHED (a crashed vehicle is frozen, F_SPEC too); faults = (EFF, STUCK, STUCK_W) as
    dynamics.step's; WIND (N,3) world air velocity; F_SPEC (N,3) receives the specific force
    at the CoM in body FLU at the end of the step. Commands are clipped to [0, omega_max];
    each rotor follows its command through its own first-order lag tau_i (exact over each
    substep; 0 = instant); a stuck rotor keeps STUCK_W. bp: BodyParams.vector(), shared.
    """
    scr = scratch6()
    physics = (dt, substeps, crash_speed, crash_angle)
    for i in range(S.shape[0]):
        step6_vehicle(i, S, W, W_cmd, faults, status, bp, WIND, F_SPEC, physics, scr)


@kernel
def paper_state(s, out):
    """The paper's X (NX) of s: position, velocity, Euler ZYX angles (psi wrapped to
    (-pi, pi]) and the body rates p, q, r in X_P, X_Q, X_R (not Euler-angle rates)."""
    phi, theta, psi = euler_zyx(s)
    out[X_X] = s[S_PX]
    out[X_Y] = s[S_PY]
    out[X_Z] = s[S_PZ]
    out[X_VX] = s[S_VX]
    out[X_VY] = s[S_VY]
    out[X_VZ] = s[S_VZ]
    out[X_PHI] = phi
    out[X_THETA] = theta
    out[X_PSI] = psi
    out[X_P] = s[S_WX]
    out[X_Q] = s[S_WY]
    out[X_R] = s[S_WZ]


@kernel
def body_state(x, out):
    """s (NS) of the paper's X: the quaternion of its Euler ZYX angles, X_P..X_R as body rates."""
    cf, sf = math.cos(0.5 * x[X_PHI]), math.sin(0.5 * x[X_PHI])
    ct, st = math.cos(0.5 * x[X_THETA]), math.sin(0.5 * x[X_THETA])
    cp, sp = math.cos(0.5 * x[X_PSI]), math.sin(0.5 * x[X_PSI])
    out[S_PX] = x[X_X]
    out[S_PY] = x[X_Y]
    out[S_PZ] = x[X_Z]
    out[S_VX] = x[X_VX]
    out[S_VY] = x[X_VY]
    out[S_VZ] = x[X_VZ]
    out[S_QW] = cf * ct * cp + sf * st * sp
    out[S_QX] = sf * ct * cp - cf * st * sp
    out[S_QY] = cf * st * cp + sf * ct * sp
    out[S_QZ] = cf * ct * sp - sf * st * cp
    out[S_WX] = x[X_P]
    out[S_WY] = x[X_Q]
    out[S_WZ] = x[X_R]


@kernel
def paper_state_near(s, out):
    """paper_state, its yaw continued from out's previous one (no 2 pi jump for a controller)."""
    prev = out[X_PSI]
    paper_state(s, out)
    d = out[X_PSI] - prev
    out[X_PSI] = prev + (d - 2.0 * math.pi * math.floor((d + math.pi) / (2.0 * math.pi)))


@vehicle_loop
def paper_states(S, X):
    """X[i] = paper_state_near(S[i]) for N vehicles, (N,NS) -> (N,NX): X holds the previous
    states on entry (their yaw is continued)."""
    for i in range(S.shape[0]):
        paper_state_near(S[i], X[i])


def derivative6_of(s, w, eff, bp, wind=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Pure wrapper returning sdot of one vehicle (tests, analysis)."""
    out = np.empty(NS)
    derivative6(np.asarray(s, float), np.asarray(w, float), np.asarray(eff, float),
                np.asarray(bp, float), np.asarray(wind, float), out)
    return out


def paper_state_of(s) -> np.ndarray:
    """The paper's X (NX) of one 6-DOF state s."""
    out = np.empty(NX)
    paper_state(np.asarray(s, float), out)
    return out


def body_state_of(x) -> np.ndarray:
    """The 6-DOF state s (NS) of one paper state X."""
    out = np.empty(NS)
    body_state(np.asarray(x, float), out)
    return out
