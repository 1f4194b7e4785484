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
  residual (the IMU's, after the Delft loss-of-effectiveness estimators): the wrench the
    IMU measures (thrust-axis specific force; angular acceleration from the gyro) against
    the wrench the model gives for the rotor speeds a first-order motor model makes of the
    commands, both through the same low-pass; the deficit is inverted per rotor as above into
    an effectiveness eta_i, and each motor is judged *relative to the other three*:
      r_k = 1 - eta_k / mean(eta_j, j != k)
    so that a uniform deficit (a heavier vehicle, a weaker battery, a wrong thrust
    coefficient) moves no r_k: it is the common mode, estimated as the thrust scale
    (R_SCALE, diagnostic D_SCALE; the allocation adapts to it) and not a motor fault. A learned baseline per motor takes out
    what stays (per-motor scatter, a CoM offset); a CUSUM on r_k - baseline isolates.
Detection: a motor's filtered estimate above the threshold for the persistence
time isolates it (the residual method: its CUSUM above FDI_CUSUM_H); the first isolation
is the detection. FDI runs only airborne.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import B, D, G, IX, IY, IZ, L, M
from firmware_py.core.config import (FDI_BTAU, FDI_CH, FDI_CK, FDI_DELAY, FDI_METHOD, FDI_MINALT, FDI_MTAU,
                                     FDI_EXC, FDI_PERSIST, FDI_RTAU, FDI_TAU, FDI_THR, FMAX)
from firmware_py.core.jit import kernel
from firmware_py.core.quad_model import angular_acceleration, attitude_trig
from firmware_py.core.state import X_P, X_Q, X_R, X_VX, X_VY, X_VZ, X_Z

# Columns of the FDI state (`fdi_update`'s state, CoreState.fdi): detected (0 or 1), the time
# of detection, the time airborne (FDI starts after cp[FDI_DELAY] of it).
DETECTED, T_DETECT, AIRBORNE_S = range(3)
NFDI = 3

# Columns of the residual detector's memory (CoreState.det).
R_W = 0          # the motors' modelled speeds, a first-order lag of the commands (4)
# Eight signals through the same two-pole low-pass (two first-order stages, R_F1 then R_F2):
# body rates (3), measured specific force along the thrust axis (1), modelled thrust
# acceleration and angular accelerations (4). Two poles: the rates are differentiated.
F_RATE, F_ACC, F_MOD = 0, 3, 4
NF = 8
R_F1 = 4
R_F2 = R_F1 + NF
R_V = R_F2 + NF  # last velocity (3): the specific force from the velocity, on the exact state
R_BASE = R_V + 3 # each motor's learned baseline relative loss (4)
R_SCALE = R_BASE + 4  # the common mode: thrust scale, measured over modelled (1)
R_BAND = R_SCALE + 1   # the model's uncertainty in loss units, from the manoeuvre (1)
R_SMAX = R_BAND + 1    # each motor's test statistic's largest value so far (4; the benchmark's ROC)
R_HOLD = R_SMAX + 4    # time left of a hold after a rotor was commanded to zero (1)
R_ADAPT = R_HOLD + 1   # the thrust scale the allocation adapts to (the common mode, slowly) (1)
R_READY = R_ADAPT + 1  # 0 until the filters hold a first sample
# What the core flew on and what a detector plug-in (fdi_plugin.py) gave it, per vehicle:
R_ACC = R_READY + 1    # the specific force of the last period (3; what a plug-in is shown)
R_EXT = R_ACC + 3      # 1 while a plug-in's estimate is the one the reconfiguration uses (1)
R_EXT_LOSS = R_EXT + 1     # its loss estimate (4)
R_EXT_ISO = R_EXT_LOSS + 4  # its isolation flags, 0 or 1 (4)
R_EXT_SCALE = R_EXT_ISO + 4  # its thrust scale (1; 0: none, the allocation as modelled)
R_EXT_T = R_EXT_SCALE + 1  # the time of its first isolation (1; read while one is isolated)
NDET = R_EXT_T + 1
RESIDUAL = 2     # FDI_METHOD of the residual detector (config.FDI_METHODS)
BAND_HOLD_S = 0.25   # the uncertainty band decays this slowly after a manoeuvre (the filters ring)
ESTIMATE_TAU_S = 0.3  # an isolated motor's loss estimate: low-passed over this
HOLD_S = 0.3          # a rotor commanded to zero (a hard manoeuvre at the allocation's floor)
                      # holds the CUSUMs this long: the motors' lag is then all the residual is
ADAPT_TAU_S = 1.0     # the allocation follows the thrust scale this slowly, within ADAPT_RANGE
ADAPT_RANGE = (0.5, 1.5)
BASE_MAX = 0.06       # a baseline holds what the airframe's scatter can be (2x the realistic
                      # draw's 3 % per motor), never a fault that starts as FDI is enabled

# Sign of the injection on its axis when motor i loses effectiveness.
POLY_AXIS = (4, 3, 4, 3)          # injection channel: q for motors 1, 3; p for 2, 4
POLY_SIGN = (-1.0, 1.0, 1.0, -1.0)
OBSERVABLE_W2 = 100.0**2          # (rad/s)^2: below this a rotor's loss is not estimated


@kernel
def thrust_axis(x):
    """The body z axis in the world, n = R e_z, of state x."""
    sph, cph, sth, cth, sps, cps = attitude_trig(x)
    return sps * sph + cps * sth * cph, -cps * sph + sps * sth * cph, cth * cph


@kernel
def loss_by_inversion(inj, x, w, af, out):
    n0, n1, n2 = thrust_axis(x)
    loss_of_deficit(af[M] * (n0 * inj[0] + n1 * inj[1] + n2 * inj[2]), af[IX] * inj[3], af[IY] * inj[4],
                    af[IZ] * inj[5], w, af, out)


@kernel
def loss_of_deficit(du1, du2, du3, du4, w, af, out):
    """Loss per rotor F_i = -(Gamma^-1 dU)_i / w_i^2 of a control deficit dU (what the vehicle
    does less what the model gives, in U's units) at rotor speeds w."""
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
def loss_by_residual(x, acc, w_cmd, isolated, det, cp, af, dt, ones, out):
    """The residual detector's period: each motor's loss relative to the other three (out,
    NaN where unobservable or before the first sample), from the measured state x, the
    specific force acc (world, m/s^2, gravity out; NaN: from the velocity's change, as on the
    exact state) and the command w_cmd the rotors followed over the period."""
    n0, n1, n2 = thrust_axis(x)
    if acc[0] == acc[0]:
        fn = n0 * acc[0] + n1 * acc[1] + n2 * acc[2]
    else:
        fn = (n0 * (x[X_VX] - det[R_V]) + n1 * (x[X_VY] - det[R_V + 1])
              + n2 * (x[X_VZ] - det[R_V + 2] + af[G] * dt)) / dt
    det[R_V], det[R_V + 1], det[R_V + 2] = x[X_VX], x[X_VY], x[X_VZ]
    floored = min(min(w_cmd[0], w_cmd[1]), min(w_cmd[2], w_cmd[3])) <= 0.0
    det[R_HOLD] = HOLD_S if floored else max(det[R_HOLD] - dt, 0.0)
    tau = cp[FDI_MTAU]
    lag = math.exp(-dt / tau) if tau > 0.0 else 0.0
    first = det[R_READY] == 0.0
    for i in range(4):
        det[R_W + i] = w_cmd[i] if first else w_cmd[i] + (det[R_W + i] - w_cmd[i]) * lag
    w = det[R_W:R_W + 4]
    a_p, a_q, a_r = angular_acceleration(x, w, ones, af)
    thrust_acc = af[B] * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + w[3] * w[3]) / af[M]
    k = 1.0 if first else dt / (cp[FDI_RTAU] + dt)
    # the angular acceleration of the filtered rates is the filtered angular acceleration
    r0, r1, r2 = det[R_F2 + F_RATE], det[R_F2 + F_RATE + 1], det[R_F2 + F_RATE + 2]
    u = (x[X_P], x[X_Q], x[X_R], fn, thrust_acc, a_p, a_q, a_r)
    for j in range(NF):
        det[R_F1 + j] += k * (u[j] - det[R_F1 + j])
        det[R_F2 + j] += k * (det[R_F1 + j] - det[R_F2 + j])
    if first:
        det[R_READY] = 1.0
        det[R_ADAPT] = 1.0
        for i in range(4):
            out[i] = np.nan
        return
    f = det[R_F2:R_F2 + NF]
    ap = (f[F_RATE] - r0) / dt
    aq = (f[F_RATE + 1] - r1) / dt
    ar = (f[F_RATE + 2] - r2) / dt
    manoeuvre_band(ap, aq, ar, f, w, det, cp, af, dt)
    loss_of_deficit(af[M] * (f[F_ACC] - f[F_MOD]), af[IX] * (ap - f[F_MOD + 1]),
                    af[IY] * (aq - f[F_MOD + 2]), af[IZ] * (ar - f[F_MOD + 3]), w, af, out)
    relative_losses(w, isolated, det, out)


@kernel
def manoeuvre_band(ap, aq, ar, f, w, det, cp, af, dt):
    """det[R_BAND] <- the model's uncertainty in loss units. The model is least sure when the
    vehicle manoeuvres hard (inertia scatter, motor lag): the band is FDI_EXC_K of the angular
    acceleration's share of a rotor's effectiveness, held and decaying over BAND_HOLD_S. The
    acceleration is the one the IMU (ap, aq, ar) and the model (f) agree on, per axis the
    smaller: at a corner both are large; at a loss the vehicle tips before the controller
    answers, and then the model's is the fault's own."""
    mp = min(abs(ap), abs(f[F_MOD + 1]))
    mq = min(abs(aq), abs(f[F_MOD + 2]))
    mr = min(abs(ar), abs(f[F_MOD + 3]))
    w2 = 0.25 * (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] + w[3] * w[3])
    if w2 > OBSERVABLE_W2:
        band = cp[FDI_EXC] * (math.sqrt((af[IX] * mp) ** 2 + (af[IY] * mq) ** 2) / (2.0 * af[B] * af[L])
                              + af[IZ] * mr / (4.0 * af[D])) / w2
    else:
        band = 1.0
    det[R_BAND] = max(band, det[R_BAND] * math.exp(-dt / BAND_HOLD_S))


@kernel
def relative_losses(w, isolated, det, out):
    """out (each rotor's loss F_i) <- its loss relative to the other three; det[R_SCALE] <-
    the common mode. The others' common effectiveness is their thrust-weighted mean (what
    they deliver over what they were commanded), which a rotor near zero speed, its own
    estimate noisy, hardly moves. After an isolation the isolated rotor is nobody's yardstick
    (the healthy then read ~0); before, the common mode is the three best's."""
    total = 0.0
    total_w2 = 0.0
    worst = 0
    for i in range(4):
        out[i] = 1.0 - out[i]                     # effectiveness eta_i
        q = w[i] * w[i]
        total += out[i] * q
        total_w2 += q
        if out[i] < out[worst]:
            worst = i
    if not total == total:                        # a rotor near zero: nothing to compare
        for i in range(4):
            out[i] = np.nan
        return
    for i in range(4):
        if isolated[i]:
            worst = i
    q_worst = w[worst] * w[worst]
    det[R_SCALE] = (total - out[worst] * q_worst) / (total_w2 - q_worst)
    any_isolated = isolated[0] or isolated[1] or isolated[2] or isolated[3]
    eta = (out[0], out[1], out[2], out[3])
    for i in range(4):
        q = w[i] * w[i]
        num = total - eta[i] * q
        den = total_w2 - q
        if any_isolated and i != worst:
            num -= eta[worst] * q_worst
            den -= q_worst
        others = num / den if den > 0.0 else 0.0
        out[i] = 1.0 - eta[i] / others if others > 0.05 else np.nan


@kernel
def loss_by_polynomial(inj, poly, out):
    for i in range(4):
        v = max(POLY_SIGN[i] * inj[POLY_AXIS[i]], 0.0)
        acc = 0.0
        for c in poly[i]:
            acc = acc * v + c
        out[i] = acc if v > 0.0 else 0.0


@kernel
def fdi_update(f_raw, f_filt, timers, isolated, state, x, cp, dt, t, f_applied, det):
    """Filter, detect, isolate. state = [detected, t_detect, airborne_time] (in place, NFDI).

    Writes the loss the reconfiguration may use into f_applied. The residual method's f_raw
    is filtered already; its f_filt is f_raw less the motor's baseline, learned while every
    CUSUM (timers) is at zero and nothing is detected, and its timers are the CUSUMs.
    """
    enabled = x[X_Z] > cp[FDI_MINALT]
    if enabled:
        state[AIRBORNE_S] += dt
    else:
        state[AIRBORNE_S] = 0.0
    enabled = enabled and state[AIRBORNE_S] >= cp[FDI_DELAY]
    residual = cp[FDI_METHOD] == RESIDUAL
    alpha = dt / (cp[FDI_TAU] + dt)
    quiet = state[DETECTED] == 0.0
    for i in range(4):
        quiet = quiet and timers[i] == 0.0
    # the baseline is a running mean of the first FDI_BASE_TAU enabled, then a low-pass of it
    learn = dt / (min(cp[FDI_BTAU], max(state[AIRBORNE_S] - cp[FDI_DELAY], 0.0)) + dt)
    for i in range(4):
        if enabled:
            if residual:
                trip = False
                if not np.isnan(f_raw[i]) and det[R_HOLD] == 0.0:   # NaN or a hold: everything holds
                    d = f_raw[i] - det[R_BASE + i]
                    if state[DETECTED] == 0.0:
                        f_filt[i] = d                # what the CUSUM reads
                    else:
                        # from the isolation, for the reconfiguration and the ground, averaged
                        # over ESTIMATE_TAU_S (raw, its swings at losses above 85 % halved the
                        # vehicles that survived them: 45 % against 66 %)
                        f_filt[i] += dt / (ESTIMATE_TAU_S + dt) * (d - f_filt[i])
                    if quiet and det[R_BAND] < 0.5 * cp[FDI_CK]:
                        b = det[R_BASE + i] + learn * (f_raw[i] - det[R_BASE + i])
                        det[R_BASE + i] = min(max(b, -BASE_MAX), BASE_MAX)
                    timers[i] = max(timers[i] + (d - cp[FDI_CK] - det[R_BAND]) * dt, 0.0)
                    trip = timers[i] >= cp[FDI_CH]
            else:
                if not np.isnan(f_raw[i]):
                    f_filt[i] += alpha * (f_raw[i] - f_filt[i])
                if f_filt[i] > cp[FDI_THR]:
                    timers[i] += dt
                else:
                    timers[i] = 0.0
                trip = timers[i] >= cp[FDI_PERSIST]
            if residual and state[DETECTED] != 0.0 and not isolated[i]:
                trip = False                 # one motor: a lost rotor upsets the others' ratios
            if trip and not isolated[i]:
                isolated[i] = True
                if state[DETECTED] == 0.0:
                    state[DETECTED] = 1.0
                    state[T_DETECT] = t
        else:
            timers[i] = 0.0
            if state[DETECTED] == 0.0:
                f_filt[i] = 0.0      # before any detection, nothing to hold
        f_applied[i] = min(max(f_filt[i], 0.0), cp[FMAX]) if isolated[i] else 0.0
    # A uniform deficit is adapted to, not isolated: the allocation follows the thrust scale
    # (flight_core), learned airborne and steady, held through a manoeuvre.
    if residual and enabled and det[R_HOLD] == 0.0 and det[R_BAND] < cp[FDI_CK] and det[R_SCALE] == det[R_SCALE]:
        a = det[R_ADAPT] + dt / (ADAPT_TAU_S + dt) * (det[R_SCALE] - det[R_ADAPT])
        det[R_ADAPT] = min(max(a, ADAPT_RANGE[0]), ADAPT_RANGE[1])
