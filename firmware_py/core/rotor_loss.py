"""Surviving the total loss of a rotor: detect it, give up yaw, spin, hold position, land.

A quadrotor that loses a rotor cannot hold its heading: the three rotors left cannot cancel
their own drag torque and control roll and pitch at once. Following Mueller and D'Andrea's
"relaxed hover" (ICRA 2014, IJRR 2016), the vehicle gives up yaw: it spins about a
body-fixed *primary axis* n̄, which it points up, and it moves by tilting that axis, the
thrust's mean over a revolution being along it. The controller is the cascaded nonlinear
inversion of Sun et al. (INDI, T-RO 2020, RA-L 2021) in its model-based form (NDI): no
linearisation about the equilibrium, so it also flies the spin-up from a hover. Derivation,
numbers for our airframe and where this differs from both: docs/rotor_loss.md.

Detection (`total_loss_update`): the body's angular impulse against the model's, both over
a leaky window RL_WIN, projected on the torque each rotor gives per newton, over the thrust
impulse that rotor was commanded: each rotor's *missing share* of its torque, ~1 for a lost
rotor, ~the loss for a partial one, ~0 healthy. A share above RL_THR for RL_PERSIST is a
total loss. It reads the measured state and the commands only (never the plant's fault).

The frames and signs are the 6-DOF plant's and the paper's (docs/rigid_body.md): body FLU,
rotor k at (X_ARM[k], Y_ARM[k]) l, thrust torque r × f ẑ = f (y, −x, 0), spin SPIN[k]
(+1 counter-clockwise from above), whose drag torque on the body is −SPIN[k] (d/b) f ẑ; the
rotors' angular momentum about body z is H = I_r Σ SPIN[k] w_k, and the gyroscopic torque is
the physical −ω × H ẑ (the paper's eq 2 has the other sign; its model is not flown here).
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import B, D, G, IR, IX, IY, IZ, KFAX, KFAY, KFAZ, L, M, WMAX
from firmware_py.core.jit import kernel
from firmware_py.core.quad_model import attitude_trig
from firmware_py.core.state import X_P, X_Q, X_R, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z

X_ARM = (-1.0, 0.0, 1.0, 0.0)      # rotor k's position in arm lengths, body FLU
Y_ARM = (0.0, -1.0, 0.0, 1.0)
SPIN = (1.0, -1.0, 1.0, -1.0)

# Recovery phases (RL_PHASE, and the diagnostics' D_RL_PHASE)
OFF, HOLD, GO, DESCEND, LANDED = 0, 1, 2, 3, 4
PHASE_NAMES = ("off", "hold", "go", "descend", "landed")

# Columns of CoreState.rl (per vehicle).
RL_PHASE = 0          # OFF until a total loss is declared
RL_LOST = 1           # the lost rotor's index (-1: none)
RL_T = 2              # time of the declaration (s)
RL_PHASE_T = 3        # time in the current phase (s)
RL_TGT = 4            # the position the vehicle is flown to (3), ENU m
RL_LAND = 7           # the landing point (2): where the loss happened, or set by the vehicle
RL_TOUCH = 9          # time the touchdown test has held (s)
RL_AXIS = 10          # the primary axis n̄ in the body (3), and the equilibrium spin rate (1)
RL_SPIN = 13
RL_W = 14             # the rotors' modelled speeds, the commands through FDI_MTAU's lag (4)
RL_IMP = 18           # leaky angular impulse residual about body x, y (2)
RL_THRUST = 20        # leaky thrust impulse of each rotor (4)
RL_SHARE = 24         # each rotor's missing torque share (4)
RL_TIMER = 28         # time each share has been above RL_THR (4)
RL_RATES = 32         # last period's body rates (3)
RL_READY = 35         # 0 until the detector holds a first sample
NRL = 36

TOUCHDOWN_ALT = 0.3   # m: below this, descending no faster than TOUCHDOWN_SPEED ...
TOUCHDOWN_SPEED = 0.25
TOUCHDOWN_HOLD_S = 0.3  # ... for this long is a touchdown: the rotors stop
THRUST_BOOST_MAX = 2.0  # the thrust sum is raised by at most this for an axis tilted off n̄
SPUN_MIN = 0.2         # the axis gain's share at no spin (all of it from the equilibrium's spin)
SPUN_RATE = 0.8        # body rates asked for: within this times the spin, + 2 rad/s (without
                       # the bound, or without it beyond 0.9 of the spin, fewer recover: 23 of 60)
COUPLING_MIN = 0.02     # N m s: below this the lost axis is not braked through the other one,
W_REDIRECT = 6.0        # nor by turning faster than this (rad/s)
MIN_IMPULSE_N_S = 0.5  # a rotor's thrust impulse over the window (N s at RL_WIN = 1 s) below
                       # which its share is not estimated (near zero speed it tells nothing)


@kernel
def total_loss_update(x, w_cmd, airborne, t, dt, c, af, rl):
    """One period of the total-loss detector on the measured state x and the commands w_cmd
    the rotors followed over the period; c: (threshold, window s, persistence s, motor lag s).
    Returns the index of a rotor newly found lost, or -1."""
    thr, win, persist, mtau = c
    lag = math.exp(-dt / mtau) if mtau > 0.0 else 0.0
    first = rl[RL_READY] == 0.0
    for k in range(4):
        rl[RL_W + k] = w_cmd[k] if first else w_cmd[k] + (rl[RL_W + k] - w_cmd[k]) * lag
    p0, q0, r0 = rl[RL_RATES], rl[RL_RATES + 1], rl[RL_RATES + 2]
    rl[RL_RATES], rl[RL_RATES + 1], rl[RL_RATES + 2] = x[X_P], x[X_Q], x[X_R]
    if first or not airborne or rl[RL_PHASE] != OFF:
        rl[RL_READY] = 1.0
        for k in range(2):
            rl[RL_IMP + k] = 0.0
        for k in range(4):
            rl[RL_THRUST + k] = 0.0
            rl[RL_SHARE + k] = 0.0
            rl[RL_TIMER + k] = 0.0
        return -1
    b, l = af[B], af[L]
    h = 0.0
    tx = 0.0
    ty = 0.0
    keep = math.exp(-dt / win)
    for k in range(4):
        w = rl[RL_W + k]
        f = b * w * w
        h += SPIN[k] * af[IR] * w
        tx += Y_ARM[k] * l * f
        ty -= X_ARM[k] * l * f
        rl[RL_THRUST + k] = keep * rl[RL_THRUST + k] + f * dt
    # Euler's equations at the last period's rates: the torque the model says acted
    tx += -q0 * ((af[IZ] - af[IY]) * r0 + h) - af[KFAX] * p0 * abs(p0)
    ty += p0 * ((af[IZ] - af[IX]) * r0 + h) - af[KFAY] * q0 * abs(q0)
    rl[RL_IMP] = keep * rl[RL_IMP] + af[IX] * (x[X_P] - p0) - tx * dt
    rl[RL_IMP + 1] = keep * rl[RL_IMP + 1] + af[IY] * (x[X_Q] - q0) - ty * dt
    found = -1
    for k in range(4):
        e = rl[RL_THRUST + k]
        if e > MIN_IMPULSE_N_S * win:
            # a rotor's loss removes its torque per newton (y, -x) l times its thrust
            share = -(Y_ARM[k] * rl[RL_IMP] - X_ARM[k] * rl[RL_IMP + 1]) / (l * e)
        else:
            share = 0.0
        rl[RL_SHARE + k] = share
        rl[RL_TIMER + k] = rl[RL_TIMER + k] + dt if share > thr else 0.0
        if rl[RL_TIMER + k] >= persist and (found < 0 or share > rl[RL_SHARE + found]):
            found = k
    return found


@kernel
def _equilibrium_residual(u, lost, rho, af, out):
    """The relaxed hover's six conditions at u = (n_x, n_y, spin, f_a, f_o, f_b): Euler's three,
    the thrust's mean along n̄ holding the weight, the opposite rotor at rho of the mean of its
    neighbours a, b (lost + 1, lost + 3), and the neighbours alike (no roll torque of their own)."""
    nx, ny, om = u[0], u[1], u[2]
    nz = math.sqrt(max(1.0 - nx * nx - ny * ny, 1e-9))
    p, q, r = om * nx, om * ny, om * nz
    a, o, bb = (lost + 1) % 4, (lost + 2) % 4, (lost + 3) % 4
    f = np.zeros(4)
    f[a], f[o], f[bb] = u[3], u[4], u[5]
    b, l, kappa = af[B], af[L], af[D] / af[B]
    h = tx = ty = tz = total = 0.0
    for k in range(4):
        h += SPIN[k] * af[IR] * math.sqrt(max(f[k], 0.0) / b)
        tx += Y_ARM[k] * l * f[k]
        ty -= X_ARM[k] * l * f[k]
        tz -= SPIN[k] * kappa * f[k]
        total += f[k]
    out[0] = tx - q * ((af[IZ] - af[IY]) * r + h) - af[KFAX] * p * abs(p)
    out[1] = ty + p * ((af[IZ] - af[IX]) * r + h) - af[KFAY] * q * abs(q)
    out[2] = tz - af[KFAZ] * r * abs(r)
    out[3] = total * nz - af[M] * af[G]
    out[4] = f[o] - rho * 0.5 * (f[a] + f[bb])
    out[5] = f[a] - f[bb]


@kernel
def equilibrium(lost, rho, af, out):
    """The relaxed hover with rotor `lost` gone: out = (n̄ x, y, z in the body, spin rate about
    n̄ (rad/s, signed), thrust of rotors 0..3 (N)) by Newton's method on the six conditions.
    Returns the largest residual left (a few 1e-10 when it converged)."""
    u = np.empty(6)
    # start: tilted towards the opposite rotor, spinning the way the lost rotor turned (its
    # neighbours turn the other way, and their drag torque spins the body against them)
    u[0] = -0.3 * X_ARM[lost]
    u[1] = -0.3 * Y_ARM[lost]
    u[2] = SPIN[lost] * math.sqrt(af[D] / af[B] * af[M] * af[G] / af[KFAZ])
    share = af[M] * af[G] / (2.0 + rho)
    u[3], u[4], u[5] = share, rho * share, share
    g0, g1, jac, step = np.empty(6), np.empty(6), np.empty((6, 6)), np.empty(6)
    worst = 0.0
    for _ in range(50):
        _equilibrium_residual(u, lost, rho, af, g0)
        worst = 0.0
        for j in range(6):
            worst = max(worst, abs(g0[j]))
        if worst < 1e-11:
            break
        for j in range(6):
            h = 1e-7 * max(abs(u[j]), 1.0)
            u[j] += h
            _equilibrium_residual(u, lost, rho, af, g1)
            u[j] -= h
            for i in range(6):
                jac[i, j] = (g1[i] - g0[i]) / h
        step[:] = np.linalg.solve(jac, g0)
        # damped: no step tilts the axis by more than 0.2 or changes the spin by 5 rad/s
        most = max(abs(step[0]) / 0.2, abs(step[1]) / 0.2, abs(step[2]) / 5.0, 1.0)
        for j in range(6):
            u[j] -= step[j] / most
        u[0] = min(max(u[0], -0.95), 0.95)
        u[1] = min(max(u[1], -0.95), 0.95)
    nz = math.sqrt(max(1.0 - u[0] * u[0] - u[1] * u[1], 1e-9))
    out[0], out[1], out[2], out[3] = u[0], u[1], nz, u[2]
    a, o, bb = (lost + 1) % 4, (lost + 2) % 4, (lost + 3) % 4
    out[4 + lost] = 0.0
    out[4 + a], out[4 + o], out[4 + bb] = u[3], u[4], u[5]
    return worst


def equilibrium_of(airframe_vector: np.ndarray, lost: int, rho: float) -> dict:
    """The relaxed hover of `equilibrium` as a dict (docs, tests): axis, spin, thrusts, speeds."""
    af = np.asarray(airframe_vector, float)
    out = np.zeros(8)
    residual = equilibrium(int(lost), float(rho), af, out)
    f = out[4:]
    return {"axis": out[:3].copy(), "spin_rad_s": float(out[3]), "thrust_n": f.copy(),
            "rotor_speed_rad_s": np.sqrt(np.maximum(f, 0.0) / af[B]),
            "tilt_deg": float(np.degrees(np.arccos(out[2]))), "residual": float(residual)}


@kernel
def declare(k, x, t, rho, af, rl):
    """Rotor k is lost at t: the recovery starts, holding where the vehicle is."""
    rl[RL_PHASE] = HOLD
    rl[RL_LOST] = k
    rl[RL_T] = t
    rl[RL_PHASE_T] = 0.0
    rl[RL_TOUCH] = 0.0
    rl[RL_TGT], rl[RL_TGT + 1], rl[RL_TGT + 2] = x[X_X], x[X_Y], x[X_Z]
    rl[RL_LAND], rl[RL_LAND + 1] = x[X_X], x[X_Y]
    out = np.zeros(8)
    equilibrium(k, rho, af, out)
    for j in range(4):
        rl[RL_AXIS + j] = out[j]


@kernel
def _phase_target(x, mode, c, dt, rl, vel):
    """Move the recovery's target along its phases (HOLD, GO, DESCEND, LANDED); vel <- the
    target's velocity. c: (hold s, speed m/s, descent m/s)."""
    hold_s, speed, descent = c
    rl[RL_PHASE_T] += dt
    vel[0] = vel[1] = vel[2] = 0.0
    phase = rl[RL_PHASE]
    if phase == HOLD and mode == 1 and rl[RL_PHASE_T] >= hold_s:
        rl[RL_PHASE], rl[RL_PHASE_T] = GO, 0.0
    elif phase == GO:
        dx, dy = rl[RL_LAND] - rl[RL_TGT], rl[RL_LAND + 1] - rl[RL_TGT + 1]
        dist = math.hypot(dx, dy)
        if dist > 1e-9:
            s = min(speed * dt, dist)
            rl[RL_TGT] += s * dx / dist
            rl[RL_TGT + 1] += s * dy / dist
            vel[0], vel[1] = speed * dx / dist, speed * dy / dist
        elif math.hypot(x[X_X] - rl[RL_LAND], x[X_Y] - rl[RL_LAND + 1]) < 0.5:
            rl[RL_PHASE], rl[RL_PHASE_T] = DESCEND, 0.0
    elif phase == DESCEND:
        rl[RL_TGT + 2] = max(rl[RL_TGT + 2] - descent * dt, -1.0)
        vel[2] = -descent
        if x[X_Z] < TOUCHDOWN_ALT and x[X_VZ] > -TOUCHDOWN_SPEED:
            rl[RL_TOUCH] += dt
        else:
            rl[RL_TOUCH] = 0.0
        if rl[RL_TOUCH] >= TOUCHDOWN_HOLD_S:
            rl[RL_PHASE], rl[RL_PHASE_T] = LANDED, 0.0


@kernel
def rotation_zyx(x):
    """R = Rz(psi) Ry(theta) Rx(phi) of state x, row by row (body to world)."""
    sph, cph, sth, cth, sps, cps = attitude_trig(x)
    return (cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph,
            sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph,
            -sth, cth * sph, cth * cph)


@kernel
def relaxed_hover(x, mode, gains, limits, scale, af, rl, w_out, diag):
    """The rotor commands w_out (4, rad/s) that spin the vehicle about its primary axis and fly
    it to the recovery's target. gains: (position kp, kd, axis k_n, rate k_w) in 1/s², 1/s,
    1/s, 1/s; limits: (tilt max rad, hold s, speed m/s, descent m/s, dt s); scale: the thrust
    scale the FDI adapted to (0 or 1: as modelled). diag <- (n_des body x, y, z, f_sum N)."""
    kp, kd, kn, kw = gains
    tilt, hold_s, speed, descent, dt = limits
    vel = np.empty(3)
    _phase_target(x, mode, (hold_s, speed, descent), dt, rl, vel)
    lost = int(rl[RL_LOST])
    for k in range(4):
        w_out[k] = 0.0
    if rl[RL_PHASE] == LANDED:
        return
    g, m = af[G], af[M]
    # 1. position -> wanted acceleration, its horizontal part within the tilt limit
    ax = kp * (rl[RL_TGT] - x[X_X]) + kd * (vel[0] - x[X_VX])
    ay = kp * (rl[RL_TGT + 1] - x[X_Y]) + kd * (vel[1] - x[X_VY])
    az = kp * (rl[RL_TGT + 2] - x[X_Z]) + kd * (vel[2] - x[X_VZ])
    az = min(max(az, -0.5 * g), 0.5 * g)
    horiz = math.hypot(ax, ay)
    most = (az + g) * math.tan(tilt)
    if horiz > most:
        ax *= most / horiz
        ay *= most / horiz
    # 2. the primary axis wanted in the world, seen from the body (n_b = R^T n_w)
    norm = math.sqrt(ax * ax + ay * ay + (az + g) * (az + g))
    nwx, nwy, nwz = ax / norm, ay / norm, (az + g) / norm
    r11, r12, r13, r21, r22, r23, r31, r32, r33 = rotation_zyx(x)
    nbx = r11 * nwx + r21 * nwy + r31 * nwz
    nby = r12 * nwx + r22 * nwy + r32 * nwz
    nbz = r13 * nwx + r23 * nwy + r33 * nwz
    # the thrust's share along the wanted axis is n_b z: make up for it, within a bound
    f_sum = m * norm / max(nbz, 1.0 / THRUST_BOOST_MAX)
    nbz = max(nbz, 0.2)
    if scale > 0.0:
        f_sum /= scale
    # 3. reduced attitude: n_b -> n̄ at k_n through the rates it takes (n_b' = -w x n_b)
    r = x[X_R]
    ex, ey = nbx - rl[RL_AXIS], nby - rl[RL_AXIS + 1]
    # while the spin builds up the axis is chased gently and the rates asked for stay within
    # what the spin can turn (the lost axis is braked only through the coupling, below)
    spun = min(max(abs(r / rl[RL_SPIN]), SPUN_MIN), 1.0) if rl[RL_SPIN] != 0.0 else 1.0
    most_rate = SPUN_RATE * abs(r) + 2.0
    p_c = min(max((r * nbx - spun * kn * ey) / nbz, -most_rate), most_rate)
    q_c = min(max((r * nby + spun * kn * ex) / nbz, -most_rate), most_rate)
    # 4. rates by inversion of Euler's equations
    tx, ty = _rate_torques(x, p_c, q_c, kw, lost, af, rl)
    # 5. the three rotors left: thrust sum and the two torques, exactly (3 x 3)
    allocate3(lost, f_sum, tx, ty, af, w_out)
    diag[0], diag[1], diag[2], diag[3] = nbx, nby, nbz, f_sum


@kernel
def _rate_torques(x, p_c, q_c, kw, lost, af, rl):
    """Body torques (x, y) that bring the rates to (p_c, q_c) at kw by inverting Euler's
    equations, the lost rotor's axis pushed only the way the opposite rotor can."""
    p, q, r = x[X_P], x[X_Q], x[X_R]
    # In the lost rotor's axes: e_k, the torque axis the lost rotor pushed along (only the
    # opposite rotor acts on it, and only against it: tau_k <= 0), and e_p = z x e_k, which
    # the two neighbours hold both ways. In the plane, I w' = tau + c z x w - drag, with
    # c = (I_z - I) r + H coupling the two (the rotors' momentum H from the first instant,
    # the body's spin as it builds up).
    h = 0.0
    for k in range(4):
        h += SPIN[k] * af[IR] * rl[RL_W + k]
    inertia = 0.5 * (af[IX] + af[IY])
    c = (af[IZ] - inertia) * r + h
    ekx, eky = Y_ARM[lost], -X_ARM[lost]
    epx, epy = -eky, ekx
    w_k, w_p = p * ekx + q * eky, p * epx + q * epy
    drag_x, drag_y = af[KFAX] * p * abs(p), af[KFAY] * q * abs(q)
    drag_k, drag_p = drag_x * ekx + drag_y * eky, drag_x * epx + drag_y * epy
    wc_k, wc_p = p_c * ekx + q_c * eky, p_c * epx + q_c * epy
    # The coupling is cancelled only as the spin nears the equilibrium's: before, it turns the
    # rates through the half-plane where the opposite rotor can brake them (tau_k <= 0).
    blend = min(1.0, (r / rl[RL_SPIN]) ** 2) if rl[RL_SPIN] != 0.0 else 1.0
    if r * rl[RL_SPIN] < 0.0:
        blend = 0.0
    t_k = inertia * kw * (wc_k - w_k) + blend * c * w_p + drag_k
    if t_k > 0.0:
        # the lost axis cannot be pushed that way: turn about e_p instead, so that the
        # coupling (I w_k' = tau_k - c w_p - drag_k) does it, within W_REDIRECT
        if abs(c) > COUPLING_MIN:
            want = -(inertia * kw * (wc_k - w_k) + drag_k) / c
            wc_p = min(max(want, -W_REDIRECT), W_REDIRECT)
        t_k = 0.0
    t_p = inertia * kw * (wc_p - w_p) - blend * c * w_k + drag_p
    tx = t_k * ekx + t_p * epx
    ty = t_k * eky + t_p * epy
    return tx, ty


@kernel
def allocate3(lost, f_sum, tx, ty, af, w_out):
    """Rotor speeds for thrust sum f_sum and body torques tx, ty from the three rotors other
    than `lost` (its own at 0), each within [0, w_max]."""
    idx = np.empty(3, dtype=np.int64)
    n = 0
    for k in range(4):
        if k != lost:
            idx[n] = k
            n += 1
    l = af[L]
    a = np.empty((3, 3))
    for j in range(3):
        k = idx[j]
        a[0, j] = 1.0
        a[1, j] = Y_ARM[k] * l
        a[2, j] = -X_ARM[k] * l
    f = np.linalg.solve(a, np.array([f_sum, tx, ty]))
    fmax = af[B] * af[WMAX] * af[WMAX]
    w_out[lost] = 0.0
    for j in range(3):
        w_out[idx[j]] = math.sqrt(min(max(f[j], 0.0), fmax) / af[B])
