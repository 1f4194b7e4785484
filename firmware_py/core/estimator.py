"""The autopilot's state estimator: an error-state (multiplicative) EKF, IMU-driven, fusing GPS
position and velocity, barometric altitude and magnetic heading. docs/estimator.md has the
equations; the vectors' layouts are named in estimator_state.py.

Nominal state: quaternion q (body FLU -> world ENU), v, p (ENU, relative to home), gyro bias
bg, accel bias ba, baro offset. Error state (16): dθ (world frame: R_true = Exp(dθ) R), dv,
dp, dbg, dba, dbaro. Predict at the IMU rate; measurements that describe the past (GPS's
latency, EKF_GPS_DELAY) take their predicted value from a ring of past states and their
Jacobian carried to the present through the transition (`delayed_row`), so the filter stays at
the current time and needs no output predictor.

Written for N vehicles as (N, ...) arrays read with a vehicle index i, as the flight core
(flight_core.py): the state is an `EkfState` (a tuple read by its ES_* constants, never by
attribute or unpacking, as jit.py says why), every per-vehicle kernel is
a `@kernel` inlined into its caller, and `Estimator` wraps one vehicle for Python.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from firmware_py.core.estimator_config import EstimatorConfig
from firmware_py.core.estimator_state import (
    DEAD_RECKONING_S, DID_POS, DID_RESET, DID_VEL, E_BA, E_BARO, E_BG, E_P, E_PZ, E_TH, E_THZ, E_V,
    EC_ABIAS_INIT, EC_ACC_B_NOISE, EC_ACC_MAX, EC_ACC_NOISE, EC_BARO_B_NOISE, EC_BARO_DELAY,
    EC_BARO_GATE, EC_BARO_NOISE, EC_CONV_ATT, EC_CONV_GPS_T, EC_CONV_POS, EC_CONV_RATIO,
    EC_CONV_VEL, EC_CONV_YAW, EC_DT_MAX, EC_GBIAS_INIT, EC_GPS_DELAY, EC_GPS_HGT, EC_GPS_P_GATE,
    EC_GPS_P_NOISE, EC_GPS_V_GATE, EC_GPS_V_NOISE, EC_GYR_B_NOISE, EC_GYR_MAX, EC_GYR_NOISE,
    EC_HDG_GATE, EC_HEAD_NOISE, EC_INIT_ATT, EC_INIT_POS, EC_INIT_VEL, EC_LEVEL_STD, EC_MAG_DECL, EC_MAG_DELAY,
    EC_NOAID_TOUT, EST_ACCEL_ERROR, EST_ATTITUDE, EST_CONST_POS_MODE, EST_GPS_GLITCH,
    EST_POS_HORIZ_ABS, EST_POS_HORIZ_REL, EST_POS_VERT_ABS, EST_PRED_POS_HORIZ_ABS,
    EST_PRED_POS_HORIZ_REL, EST_VELOCITY_HORIZ, EST_VELOCITY_VERT, F_AIDING_TIMEOUT, F_BAD_IMU,
    F_BAD_INPUT, F_BARO_REJECT, F_COV_RESET, F_DEAD_RECKONING, F_GPS_POS_REJECT, F_GPS_RESET,
    F_GPS_VEL_REJECT, F_HIST_SHORT, F_MAG_REJECT, F_NOT_ALIGNED, F_TIME_BACKWARDS, H_PX, H_PZ, H_QW,
    H_T, H_VX, IGNORED_BACKWARDS, IGNORED_BAD, IGNORED_NOT_ALIGNED, LEVEL_GATE, N_BA, N_BARO, N_BG, N_P,
    N_PZ, N_Q, N_QW, N_V, NE, NEC, NH, NHIST, NNOM, NS, NST, R_AIDING_TIMEOUT,
    R_NO_GPS, R_NOT_ALIGNED, R_POS_STD, R_TEST_RATIO, R_TILT_STD, R_VEL_STD, R_YAW_STD, REASONS,
    S_ACC_N, S_ACC_SUM_X, S_ALIGNED, S_AWX, S_BACK_BARO, S_BACK_GPS, S_BACK_IMU, S_BACK_MAG,
    S_BAD_BARO, S_BAD_GPS, S_BAD_IMU, S_BAD_MAG, S_BARO_INIT, S_COUNT, S_COV_RESETS, S_FAULTS,
    S_GPS_RESETS, S_HEAD, S_HIST_SHORT, S_LEVEL, S_POS_INIT, S_REJ_BARO, S_REJ_GPS_POS, S_REJ_GPS_VEL,
    S_REJ_MAG, S_T_BARO, S_T_GPS, S_T_GPS_FUSED, S_T_GPS_RUN, S_T_IMU, S_T_MAG, S_T_START,
    S_TR_BARO, S_TR_GPS_POS_H, S_TR_GPS_POS_V, S_TR_GPS_VEL, S_TR_MAG, S_TRF_BARO, S_TRF_GPS_POS_H,
    S_TRF_GPS_POS_V, S_TRF_GPS_VEL, S_TRF_MAG, S_WX, TR_FILTER, ST_FLAGS,
    ST_HAGL_RATIO, ST_MAG_RATIO, ST_POS_HORIZ_ACCURACY, ST_POS_HORIZ_RATIO, ST_POS_VERT_ACCURACY,
    ST_POS_VERT_RATIO, ST_TAS_RATIO, ST_VEL_RATIO)
from firmware_py.core.jit import big_kernel, kernel, vehicle_loop
from firmware_py.core.state import NX, X_P, X_PHI, X_POS, X_PSI, X_Q, X_R, X_THETA, X_VEL

GRAVITY = 9.80665          # m/s², the accelerometer of a level vehicle at rest reads +GRAVITY on z


class EkfState(NamedTuple):
    """The estimator's memory of N vehicles, passed whole to the kernels (read by ES_*)."""
    nom: np.ndarray        # (N, NNOM) nominal state
    P: np.ndarray          # (N, NE, NE) error-state covariance
    hist: np.ndarray       # (N, NHIST, NH) ring of past t, p, v, q (the delayed horizon)
    st: np.ndarray         # (N, NS) times, flags, counters, test ratios, fault word

    @classmethod
    def new(cls, n: int) -> "EkfState":
        state = cls(np.zeros((n, NNOM)), np.zeros((n, NE, NE)), np.zeros((n, NHIST, NH)), np.zeros((n, NS)))
        for i in range(n):
            ekf_reset(i, tuple(state))
        return state

    def copy(self) -> "EkfState":
        return EkfState(*(a.copy() for a in self))


ES_NOM, ES_P, ES_HIST, ES_ST = range(4)


@kernel
def ekf_reset(i, es):
    """Vehicle i back to its start: not aligned, no sample seen."""
    nom = es[ES_NOM]
    P = es[ES_P]
    st = es[ES_ST]
    for j in range(NNOM):
        nom[i, j] = 0.0
    nom[i, N_QW] = 1.0
    for r in range(NE):
        for c in range(NE):
            P[i, r, c] = 0.0
    for j in range(NS):
        st[i, j] = 0.0
    for j in (S_T_IMU, S_T_GPS, S_T_BARO, S_T_MAG, S_T_GPS_FUSED, S_T_GPS_RUN, S_T_START):
        st[i, j] = np.nan
    st[i, S_FAULTS] = F_NOT_ALIGNED


@kernel
def ekf_scratch():
    """Work arrays of one vehicle's call: R, h, P·h, dx, a history row, GPS rows (y, var, ratio),
    the specific force in ENU."""
    return (np.empty((3, 3)), np.empty(NE), np.empty(NE), np.empty(NE), np.empty(NH), np.empty((3, 6)),
            np.empty(3))


# ---------------------------------------------------------------- rotations

@kernel
def rotation(q, k, R):
    """R (3, 3), body -> world, of the quaternion q[k:k+4] (w, x, y, z)."""
    w, x, y, z = q[k], q[k + 1], q[k + 2], q[k + 3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@kernel
def euler(q, k):
    """(φ, θ, ψ), Euler ZYX (R = Rz(ψ) Ry(θ) Rx(φ)), of the quaternion q[k:k+4]."""
    w, x, y, z = q[k], q[k + 1], q[k + 2], q[k + 3]
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(min(1.0, max(-1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


@kernel
def set_quat_euler(q, k, phi, theta, psi):
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q[k] = cr * cp * cy + sr * sp * sy
    q[k + 1] = sr * cp * cy - cr * sp * sy
    q[k + 2] = cr * sp * cy + sr * cp * sy
    q[k + 3] = cr * cp * sy - sr * sp * cy


@kernel
def exp_half(ax, ay, az):
    """The unit quaternion Exp(a) of the rotation vector a, as (w, x, y, z)."""
    angle = math.sqrt(ax * ax + ay * ay + az * az)
    if angle < 1e-9:
        return 1.0, 0.5 * ax, 0.5 * ay, 0.5 * az
    s = math.sin(0.5 * angle) / angle
    return math.cos(0.5 * angle), s * ax, s * ay, s * az


@kernel
def rotate_quat(q, k, ax, ay, az, right):
    """q[k:k+4] <- q ⊗ Exp(a) (right: a in the body frame) or Exp(a) ⊗ q (a in the world frame),
    normalised."""
    w1, x1, y1, z1 = q[k], q[k + 1], q[k + 2], q[k + 3]
    w2, x2, y2, z2 = exp_half(ax, ay, az)
    if not right:
        w1, x1, y1, z1, w2, x2, y2, z2 = w2, x2, y2, z2, w1, x1, y1, z1
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    q[k], q[k + 1], q[k + 2], q[k + 3] = w * n, x * n, y * n, z * n


@kernel
def wrap_pi(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def mag_heading(phi, theta, mag, decl):
    """Yaw ψ (ENU, 0 facing east) from the body field mag, de-rotated by roll and pitch."""
    cr, sr = math.cos(phi), math.sin(phi)
    cp, sp = math.cos(theta), math.sin(theta)
    uy = cr * mag[1] - sr * mag[2]              # Rx(φ) m
    uz = sr * mag[1] + cr * mag[2]
    hx = cp * mag[0] + sp * uz                  # Ry(θ) Rx(φ) m: the field in a yaw-only frame
    return wrap_pi(0.5 * math.pi - decl - math.atan2(uy, hx))


# ---------------------------------------------------------------- covariance

@kernel
def block_ops(P, R, aw, dt, rows):
    """P <- Φ P (rows) or P Φ^T (columns), Φ = I + F dt with F's blocks θ<-bg: -R,
    v<-θ: -[aw]x, v<-ba: -R, p<-v: I. In place, each block from blocks not yet changed."""
    for m in range(NE):
        for j in range(3):                     # p += dt v
            if rows:
                P[E_P + j, m] += dt * P[E_V + j, m]
            else:
                P[m, E_P + j] += dt * P[m, E_V + j]
        if rows:
            t0, t1, t2 = P[E_TH, m], P[E_TH + 1, m], P[E_TH + 2, m]
            a0, a1, a2 = P[E_BA, m], P[E_BA + 1, m], P[E_BA + 2, m]
            g0, g1, g2 = P[E_BG, m], P[E_BG + 1, m], P[E_BG + 2, m]
        else:
            t0, t1, t2 = P[m, E_TH], P[m, E_TH + 1], P[m, E_TH + 2]
            a0, a1, a2 = P[m, E_BA], P[m, E_BA + 1], P[m, E_BA + 2]
            g0, g1, g2 = P[m, E_BG], P[m, E_BG + 1], P[m, E_BG + 2]
        for j in range(3):
            if j == 0:                         # ([aw]x θ)_j
                c = aw[1] * t2 - aw[2] * t1
            elif j == 1:
                c = aw[2] * t0 - aw[0] * t2
            else:
                c = aw[0] * t1 - aw[1] * t0
            dv = -dt * (c + R[j, 0] * a0 + R[j, 1] * a1 + R[j, 2] * a2)
            dth = -dt * (R[j, 0] * g0 + R[j, 1] * g1 + R[j, 2] * g2)
            if rows:
                P[E_V + j, m] += dv
                P[E_TH + j, m] += dth
            else:
                P[m, E_V + j] += dv
                P[m, E_TH + j] += dth


@kernel
def propagate_covariance(P, R, aw, dt, ecp):
    """P <- Φ P Φ^T + Q, Q from the noise densities (variance density · dt)."""
    block_ops(P, R, aw, dt, True)
    block_ops(P, R, aw, dt, False)
    qg = ecp[EC_GYR_NOISE] ** 2 * dt
    qa = ecp[EC_ACC_NOISE] ** 2 * dt
    qbg = ecp[EC_GYR_B_NOISE] ** 2 * dt
    qba = ecp[EC_ACC_B_NOISE] ** 2 * dt
    for j in range(3):
        P[E_TH + j, E_TH + j] += qg
        P[E_V + j, E_V + j] += qa
        P[E_BG + j, E_BG + j] += qbg
        P[E_BA + j, E_BA + j] += qba
    if ecp[EC_GPS_HGT] != 0.0:                 # with the baro as the height reference its offset
        P[E_BARO, E_BARO] += ecp[EC_BARO_B_NOISE] ** 2 * dt     # is fixed: nothing else sees z


@kernel
def initial_covariance(P, ecp, yaw_std):
    for r in range(NE):
        for c in range(NE):
            P[r, c] = 0.0
    for j in range(3):
        P[E_TH + j, E_TH + j] = ecp[EC_INIT_ATT] ** 2
        P[E_V + j, E_V + j] = ecp[EC_INIT_VEL] ** 2
        P[E_P + j, E_P + j] = ecp[EC_INIT_POS] ** 2
        P[E_BG + j, E_BG + j] = ecp[EC_GBIAS_INIT] ** 2
        P[E_BA + j, E_BA + j] = ecp[EC_ABIAS_INIT] ** 2
    P[E_THZ, E_THZ] = yaw_std ** 2
    P[E_BARO, E_BARO] = ecp[EC_INIT_POS] ** 2


@kernel
def covariance_ok(P):
    for r in range(NE):
        if not (P[r, r] > 0.0 and P[r, r] < 1e12):
            return False
    return True


# ---------------------------------------------------------------- scalar Kalman update

@kernel
def innovation_variance(P, h, var, pht):
    """S = h P h^T + var; pht <- P h^T."""
    s = var
    for r in range(NE):
        acc = 0.0
        for c in range(NE):
            acc += P[r, c] * h[c]
        pht[r] = acc
    for r in range(NE):
        s += h[r] * pht[r]
    return s


@kernel
def kalman_update(P, dx, h, y, var, pht):
    """One scalar measurement with innovation y (of the prior state: dx's part is removed here)
    into the error estimate dx and P (sequential fusion: P holds the earlier rows' updates)."""
    s = innovation_variance(P, h, var, pht)
    for r in range(NE):
        y -= h[r] * dx[r]
    for r in range(NE):
        dx[r] += pht[r] / s * y
    for r in range(NE):
        kr = pht[r] / s
        for c in range(NE):
            P[r, c] -= kr * pht[c]


@kernel
def test_ratio(P, h, y, var, gate, pht):
    """EKF2's test ratio y² / (gate² S): above 1, the measurement fails its gate."""
    return y * y / (gate * gate * innovation_variance(P, h, var, pht))


@kernel
def delayed_row(h, delta, R, aw):
    """A measurement row on the error at t - delta carried to the error now, h Φ(delta)^-1 ≈
    h (I - F delta): dp(t-Δ) = dp - Δ dv, dv(t-Δ) = dv + Δ([aw]x dθ + R dba),
    dθ(t-Δ) = dθ + Δ R dbg (first order; the process noise in between is neglected)."""
    if delta <= 0.0:
        return
    for j in range(3):
        for k in range(3):
            h[E_BG + k] += delta * h[E_TH + j] * R[j, k]
            h[E_BA + k] += delta * h[E_V + j] * R[j, k]
    v0, v1, v2 = h[E_V], h[E_V + 1], h[E_V + 2]
    h[E_TH] += delta * (v1 * aw[2] - v2 * aw[1])      # h_v [aw]x = h_v x aw
    h[E_TH + 1] += delta * (v2 * aw[0] - v0 * aw[2])
    h[E_TH + 2] += delta * (v0 * aw[1] - v1 * aw[0])
    for j in range(3):
        h[E_V + j] -= delta * h[E_P + j]


@kernel
def unit_row(h, k, delta, R, aw):
    """h <- the row measuring error component k at t - delta."""
    for j in range(NE):
        h[j] = 0.0
    h[k] = 1.0
    delayed_row(h, delta, R, aw)


# ---------------------------------------------------------------- bookkeeping

@kernel
def set_fault(st, i, bit, on):
    word = int(st[i, S_FAULTS])
    st[i, S_FAULTS] = float(word | bit) if on else float(word & ~bit)


@kernel
def since_aiding(st, i, t):
    """Seconds since GPS was last fused (since the first IMU sample if never)."""
    last = st[i, S_T_GPS_FUSED]
    return t - (last if last == last else st[i, S_T_START])


@kernel
def aiding_flags(st, i, ecp, t):
    since = since_aiding(st, i, t)
    set_fault(st, i, F_DEAD_RECKONING, since > DEAD_RECKONING_S)
    set_fault(st, i, F_AIDING_TIMEOUT, since > ecp[EC_NOAID_TOUT])


@kernel
def record_ratio(st, i, k, ratio, k_filtered):
    """The last test ratio, and its low-passed value (what the convergence check reads: one
    measurement in a hundred beyond 2.6 σ should not hold the vehicle on the ground)."""
    st[i, k] = ratio
    st[i, k_filtered] += TR_FILTER * (min(ratio, 10.0) - st[i, k_filtered])


@kernel
def gps_fused_at(st, i, t):
    """GPS aided the filter at t: a gap longer than DEAD_RECKONING_S starts a new fused run."""
    if not (t - st[i, S_T_GPS_FUSED] <= DEAD_RECKONING_S):
        st[i, S_T_GPS_RUN] = t
    st[i, S_T_GPS_FUSED] = t


# ---------------------------------------------------------------- the delayed horizon

@kernel
def hist_push(i, es):
    """The state after this IMU step into the ring."""
    nom = es[ES_NOM]
    hist = es[ES_HIST]
    st = es[ES_ST]
    head = (int(st[i, S_HEAD]) + 1) % NHIST
    st[i, S_HEAD] = head
    st[i, S_COUNT] = min(st[i, S_COUNT] + 1.0, float(NHIST))
    hist[i, head, H_T] = st[i, S_T_IMU]
    for j in range(3):
        hist[i, head, H_PX + j] = nom[i, N_P + j]
        hist[i, head, H_VX + j] = nom[i, N_V + j]
    for j in range(4):
        hist[i, head, H_QW + j] = nom[i, N_Q + j]


@kernel
def hist_restart(i, es):
    es[ES_ST][i, S_COUNT] = 0.0
    hist_push(i, es)


@kernel
def hist_lookup(i, es, t_m, row):
    """row <- the state at time t_m (p, v interpolated, q of the nearer row); returns the delay
    t_now - t_m. Older than the ring: its oldest row, counted in S_HIST_SHORT."""
    hist = es[ES_HIST]
    st = es[ES_ST]
    t_now = st[i, S_T_IMU]
    n = int(st[i, S_COUNT])
    head = int(st[i, S_HEAD])
    if not t_m < t_now or n == 0:                # the present: the nominal state itself
        nom = es[ES_NOM]
        row[H_T] = t_now
        for j in range(3):
            row[H_PX + j] = nom[i, N_P + j]
            row[H_VX + j] = nom[i, N_V + j]
        for j in range(4):
            row[H_QW + j] = nom[i, N_Q + j]
        return 0.0
    newer = head
    for k in range(n):
        idx = (head - k) % NHIST
        t_k = hist[i, idx, H_T]
        if t_k <= t_m:
            w = 0.0 if k == 0 else (t_m - t_k) / (hist[i, newer, H_T] - t_k)
            for j in range(H_PX, H_VX + 3):
                row[j] = hist[i, idx, j] + w * (hist[i, newer, j] - hist[i, idx, j])
            src = idx if w < 0.5 else newer
            for j in range(4):
                row[H_QW + j] = hist[i, src, H_QW + j]
            row[H_T] = t_m
            return t_now - t_m
        newer = idx
    for j in range(NH):
        row[j] = hist[i, newer, j]
    st[i, S_HIST_SHORT] += 1.0
    set_fault(st, i, F_HIST_SHORT, True)
    return t_now - row[H_T]


@kernel
def hist_correct(i, es, ecp, dx):
    """A correction of the present applied to the rows a delayed measurement may still read
    (as EKF2 corrects its output buffer): p and v shifted; q rotated if the magnetometer is
    delayed."""
    hist = es[ES_HIST]
    st = es[ES_ST]
    window = max(ecp[EC_GPS_DELAY], max(ecp[EC_BARO_DELAY], ecp[EC_MAG_DELAY])) + ecp[EC_DT_MAX]
    t_old = st[i, S_T_IMU] - window
    head = int(st[i, S_HEAD])
    for k in range(int(st[i, S_COUNT])):
        idx = (head - k) % NHIST
        if hist[i, idx, H_T] < t_old:
            break
        for j in range(3):
            hist[i, idx, H_PX + j] += dx[E_P + j]
            hist[i, idx, H_VX + j] += dx[E_V + j]
        if ecp[EC_MAG_DELAY] > 0.0:
            rotate_quat(hist[i, idx], H_QW, dx[E_TH], dx[E_TH + 1], dx[E_TH + 2], False)


# ---------------------------------------------------------------- the error reset

@kernel
def reset_jacobian(P, dx):
    """P <- G P G^T, G = I + ½[dθ]x on the attitude block (global error: Exp(dθ+) = Exp(dθ)
    Exp(-dθ^)), then symmetrised."""
    d0, d1, d2 = 0.5 * dx[E_TH], 0.5 * dx[E_TH + 1], 0.5 * dx[E_TH + 2]
    for m in range(NE):
        t0, t1, t2 = P[E_TH, m], P[E_TH + 1, m], P[E_TH + 2, m]
        P[E_TH, m] = t0 + d1 * t2 - d2 * t1
        P[E_TH + 1, m] = t1 + d2 * t0 - d0 * t2
        P[E_TH + 2, m] = t2 + d0 * t1 - d1 * t0
    for m in range(NE):
        t0, t1, t2 = P[m, E_TH], P[m, E_TH + 1], P[m, E_TH + 2]
        P[m, E_TH] = t0 + d1 * t2 - d2 * t1
        P[m, E_TH + 1] = t1 + d2 * t0 - d0 * t2
        P[m, E_TH + 2] = t2 + d0 * t1 - d1 * t0
    for r in range(NE):
        for c in range(r + 1, NE):
            s = 0.5 * (P[r, c] + P[c, r])
            P[r, c] = s
            P[c, r] = s


@kernel
def guard_covariance(i, es, ecp):
    """A non-finite or non-positive variance: the covariance re-initialised, counted."""
    P = es[ES_P]
    st = es[ES_ST]
    ok = covariance_ok(P[i])
    if not ok:
        initial_covariance(P[i], ecp, 2.0 * ecp[EC_INIT_ATT])
        st[i, S_COV_RESETS] += 1.0
    set_fault(st, i, F_COV_RESET, not ok)


@kernel
def inject(i, es, ecp, dx):
    """The error estimate dx into the nominal state (and the ring), then the error reset."""
    nom = es[ES_NOM]
    rotate_quat(nom[i], N_Q, dx[E_TH], dx[E_TH + 1], dx[E_TH + 2], False)
    for j in range(3):
        nom[i, N_V + j] += dx[E_V + j]
        nom[i, N_P + j] += dx[E_P + j]
        nom[i, N_BG + j] += dx[E_BG + j]
        nom[i, N_BA + j] += dx[E_BA + j]
    nom[i, N_BARO] += dx[E_BARO]
    hist_correct(i, es, ecp, dx)
    reset_jacobian(es[ES_P][i], dx)
    guard_covariance(i, es, ecp)


# ---------------------------------------------------------------- prediction

@kernel
def imu_sane(t, gyro, accel, ecp):
    g2 = gyro[0] * gyro[0] + gyro[1] * gyro[1] + gyro[2] * gyro[2]
    a2 = accel[0] * accel[0] + accel[1] * accel[1] + accel[2] * accel[2]
    return t == t and g2 <= ecp[EC_GYR_MAX] ** 2 and a2 <= ecp[EC_ACC_MAX] ** 2


@kernel
def propagate_nominal(i, es, dt, gyro, accel, R, aw):
    """q, v, p over dt from the bias-corrected gyro and accelerometer; R and aw (the specific
    force in ENU) of the start of the step, for the covariance."""
    nom = es[ES_NOM]
    st = es[ES_ST]
    rotation(nom[i], N_Q, R)
    a0 = accel[0] - nom[i, N_BA]
    a1 = accel[1] - nom[i, N_BA + 1]
    a2 = accel[2] - nom[i, N_BA + 2]
    for j in range(3):
        aw[j] = R[j, 0] * a0 + R[j, 1] * a1 + R[j, 2] * a2
        st[i, S_AWX + j] = aw[j]
        st[i, S_WX + j] = gyro[j] - nom[i, N_BG + j]
    for j in range(3):
        acc = aw[j] - (GRAVITY if j == 2 else 0.0)
        nom[i, N_P + j] += nom[i, N_V + j] * dt + 0.5 * acc * dt * dt
        nom[i, N_V + j] += acc * dt
    rotate_quat(nom[i], N_Q, st[i, S_WX] * dt, st[i, S_WX + 1] * dt, st[i, S_WX + 2] * dt, True)


@big_kernel
def ekf_predict(i, es, ecp, t, gyro, accel, scr):
    """One IMU sample at time t (s): gyro (rad/s, body) and specific force (m/s², body).
    Returns 1 (integrated), 0 (kept for the alignment), IGNORED_BAD or IGNORED_BACKWARDS."""
    st = es[ES_ST]
    R = scr[0]
    aw = scr[6]
    if not imu_sane(t, gyro, accel, ecp):
        st[i, S_BAD_IMU] += 1.0
        set_fault(st, i, F_BAD_IMU, True)
        return IGNORED_BAD
    if t <= st[i, S_T_IMU]:
        st[i, S_BACK_IMU] += 1.0
        set_fault(st, i, F_TIME_BACKWARDS, True)
        return IGNORED_BACKWARDS
    set_fault(st, i, F_BAD_IMU, False)
    t_last = st[i, S_T_IMU]
    st[i, S_T_IMU] = t
    if t_last != t_last:
        st[i, S_T_START] = t
    if st[i, S_ALIGNED] == 0.0:
        for j in range(3):
            st[i, S_ACC_SUM_X + j] += accel[j]
            st[i, S_WX + j] = gyro[j]
        st[i, S_ACC_N] += 1.0
        return 0
    propagate_nominal(i, es, min(t - t_last, ecp[EC_DT_MAX]), gyro, accel, R, aw)
    propagate_covariance(es[ES_P][i], R, aw, min(t - t_last, ecp[EC_DT_MAX]), ecp)
    guard_covariance(i, es, ecp)
    hist_push(i, es)
    aiding_flags(st, i, ecp, t)
    return 1


# ---------------------------------------------------------------- initialisation

@kernel
def start_aligned(i, es, ecp, yaw_std):
    st = es[ES_ST]
    initial_covariance(es[ES_P][i], ecp, yaw_std)
    st[i, S_ALIGNED] = 1.0
    set_fault(st, i, F_NOT_ALIGNED, False)
    hist_restart(i, es)


@kernel
def ekf_align(i, es, ecp, mag):
    """Roll and pitch from the mean accelerometer sample so far, yaw from the magnetometer."""
    nom = es[ES_NOM]
    st = es[ES_ST]
    n = st[i, S_ACC_N]
    fx, fy, fz = st[i, S_ACC_SUM_X] / n, st[i, S_ACC_SUM_X + 1] / n, st[i, S_ACC_SUM_X + 2] / n
    phi = math.atan2(fy, fz)
    theta = math.atan2(-fx, math.sqrt(fy * fy + fz * fz))
    set_quat_euler(nom[i], N_Q, phi, theta, mag_heading(phi, theta, mag, ecp[EC_MAG_DECL]))
    start_aligned(i, es, ecp, max(2.0 * ecp[EC_HEAD_NOISE], ecp[EC_INIT_ATT]))


@kernel
def ekf_init_state(i, es, ecp, t, q, p, v):
    """Vehicle i started at time t from a known attitude q (w, x, y, z), position p and velocity
    v (ENU), with the initial stds of the configuration (no alignment, no first-fix reset)."""
    ekf_reset(i, es)
    nom = es[ES_NOM]
    st = es[ES_ST]
    n = 1.0 / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for j in range(4):
        nom[i, N_Q + j] = q[j] * n
    for j in range(3):
        nom[i, N_P + j] = p[j]
        nom[i, N_V + j] = v[j]
    st[i, S_T_IMU] = t
    st[i, S_T_START] = t
    st[i, S_POS_INIT] = 1.0
    start_aligned(i, es, ecp, 2.0 * ecp[EC_INIT_ATT])


# ---------------------------------------------------------------- measurements

@kernel
def measurement_gate(i, es, t, sane, t_idx, bad_idx, back_idx):
    """The checks every measurement passes first: 0 to go on, or why it is ignored (counted)."""
    st = es[ES_ST]
    if not (sane and t == t):
        st[i, bad_idx] += 1.0
        set_fault(st, i, F_BAD_INPUT, True)
        return IGNORED_BAD
    if t <= st[i, t_idx]:
        st[i, back_idx] += 1.0
        set_fault(st, i, F_TIME_BACKWARDS, True)
        return IGNORED_BACKWARDS
    st[i, t_idx] = t
    set_fault(st, i, F_BAD_INPUT, False)
    set_fault(st, i, F_TIME_BACKWARDS, False)
    if st[i, S_ALIGNED] == 0.0:
        return IGNORED_NOT_ALIGNED
    return 0


@kernel
def present_jacobian_inputs(i, es, R, aw):
    """R and the last specific force in ENU, the transition's terms in delayed_row."""
    st = es[ES_ST]
    rotation(es[ES_NOM][i], N_Q, R)
    for j in range(3):
        aw[j] = st[i, S_AWX + j]


@kernel
def scalar_fusion(i, es, ecp, h, y, var, gate, scr):
    """One scalar measurement (row h on the present error, innovation y): its test ratio, and
    if it passes (ratio <= 1) the update and the error reset. Returns the test ratio."""
    pht = scr[2]
    dx = scr[3]
    ratio = test_ratio(es[ES_P][i], h, y, var, gate, pht)
    if ratio <= 1.0:
        for j in range(NE):
            dx[j] = 0.0
        kalman_update(es[ES_P][i], dx, h, y, var, pht)
        inject(i, es, ecp, dx)
    return ratio


@kernel
def gps_sane(pos, vel, eph, epv, sacc):
    ok = 0.0 <= eph <= 1e4 and 0.0 <= epv <= 1e4 and 0.0 <= sacc <= 1e3
    for j in range(3):
        ok = ok and abs(pos[j]) <= 1e6 and abs(vel[j]) <= 150.0
    return ok


@kernel
def gps_reset(i, es, ecp, t, meas, scr):
    """Position and velocity set to the fix (carried to now by the filter's own motion since
    the fix's time), their covariance to the fix's; the ring shifted alike; the baro offset
    re-anchored at its next sample."""
    nom = es[ES_NOM]
    P = es[ES_P][i]
    st = es[ES_ST]
    dx = scr[3]
    for j in range(NE):
        dx[j] = 0.0
    baro_ref = ecp[EC_GPS_HGT] == 0.0           # the height stays the barometer's
    for j in range(3):
        dz = 0.0 if j == 2 and baro_ref else meas[0, 3 + j]
        dx[E_V + j] = meas[0, j]
        dx[E_P + j] = dz
        nom[i, N_V + j] += meas[0, j]
        nom[i, N_P + j] += dz
    hist_correct(i, es, ecp, dx)
    for k in range(6 - int(baro_ref)):
        e = E_V + k if k < 3 else E_P + k - 3
        for m in range(NE):
            P[e, m] = 0.0
            P[m, e] = 0.0
        P[e, e] = meas[1, k]
    st[i, S_POS_INIT] = 1.0
    if not baro_ref:
        st[i, S_BARO_INIT] = 0.0               # the next baro sample re-anchors its offset to the new z
    st[i, S_GPS_RESETS] += 1.0
    set_fault(st, i, F_GPS_RESET, True)
    gps_fused_at(st, i, t)
    return DID_RESET


@kernel
def gps_rows(i, es, ecp, pos, vel, eph, epv, sacc, scr):
    """meas <- innovations (row 0), variances (1) of [vx, vy, vz, x, y, z] against the state
    at the fix's time; returns that time's delay."""
    row = scr[4]
    meas = scr[5]
    delta = hist_lookup(i, es, es[ES_ST][i, S_T_IMU] - ecp[EC_GPS_DELAY], row)
    var_v = max(sacc, ecp[EC_GPS_V_NOISE]) ** 2
    for j in range(3):
        meas[0, j] = vel[j] - row[H_VX + j]
        meas[0, 3 + j] = pos[j] - row[H_PX + j]
        meas[1, j] = var_v
        meas[1, 3 + j] = max(eph if j < 2 else epv, ecp[EC_GPS_P_NOISE]) ** 2
    return delta


@kernel
def gps_gates(i, es, ecp, delta, scr):
    """meas row 2 <- each component's test ratio (prior covariance); returns the groups that
    pass: horizontal velocity, vertical velocity, horizontal position, vertical position."""
    R, h, pht, dx, row, meas, aw = scr
    for k in range(6):
        unit_row(h, E_V + k if k < 3 else E_P + k - 3, delta, R, aw)
        gate = ecp[EC_GPS_V_GATE] if k < 3 else ecp[EC_GPS_P_GATE]
        meas[2, k] = test_ratio(es[ES_P][i], h, meas[0, k], meas[1, k], gate, pht)
    st = es[ES_ST]
    record_ratio(st, i, S_TR_GPS_VEL, max(meas[2, 0], max(meas[2, 1], meas[2, 2])), S_TRF_GPS_VEL)
    record_ratio(st, i, S_TR_GPS_POS_H, max(meas[2, 3], meas[2, 4]), S_TRF_GPS_POS_H)
    record_ratio(st, i, S_TR_GPS_POS_V, meas[2, 5], S_TRF_GPS_POS_V)
    return (meas[2, 0] <= 1.0 and meas[2, 1] <= 1.0, meas[2, 2] <= 1.0,
            meas[2, 3] <= 1.0 and meas[2, 4] <= 1.0, meas[2, 5] <= 1.0)


@big_kernel
def ekf_fuse_gps(i, es, ecp, t, pos, vel, eph, epv, sacc, scr):
    """A GPS fix arriving at t: position and velocity (ENU, relative to home) measured
    EKF_GPS_DELAY earlier, horizontal/vertical position std eph/epv (m), speed std sacc (m/s).
    Returns DID_POS | DID_VEL (what was fused), DID_RESET, or IGNORED_*."""
    st = es[ES_ST]
    R, h, pht, dx, row, meas, aw = scr
    code = measurement_gate(i, es, t, gps_sane(pos, vel, eph, epv, sacc), S_T_GPS, S_BAD_GPS, S_BACK_GPS)
    if code != 0:
        return code
    delta = gps_rows(i, es, ecp, pos, vel, eph, epv, sacc, scr)
    if st[i, S_POS_INIT] == 0.0:
        return gps_reset(i, es, ecp, t, meas, scr)
    present_jacobian_inputs(i, es, R, aw)
    vel_h, vel_v, pos_h, pos_v = gps_gates(i, es, ecp, delta, scr)
    set_fault(st, i, F_GPS_RESET, False)
    set_fault(st, i, F_GPS_VEL_REJECT, not (vel_h and vel_v))
    set_fault(st, i, F_GPS_POS_REJECT, not (pos_h and pos_v))
    st[i, S_REJ_GPS_VEL] += 0.0 if vel_h and vel_v else 1.0
    st[i, S_REJ_GPS_POS] += 0.0 if pos_h and pos_v else 1.0
    if not (pos_h and vel_h) and since_aiding(st, i, t) > ecp[EC_NOAID_TOUT]:
        return gps_reset(i, es, ecp, t, meas, scr)
    for j in range(NE):
        dx[j] = 0.0
    pos_z = pos_v and ecp[EC_GPS_HGT] != 0.0    # GPS height fused only if it is the reference
    for k in range(6):
        if (vel_h, vel_h, vel_v, pos_h, pos_h, pos_z)[k]:
            unit_row(h, E_V + k if k < 3 else E_P + k - 3, delta, R, aw)
            kalman_update(es[ES_P][i], dx, h, meas[0, k], meas[1, k], pht)
    inject(i, es, ecp, dx)
    if pos_h or vel_h:
        gps_fused_at(st, i, t)
        aiding_flags(st, i, ecp, t)
    return (DID_POS if pos_h or pos_v else 0) | (DID_VEL if vel_h or vel_v else 0)


@big_kernel
def ekf_fuse_baro(i, es, ecp, t, alt, scr):
    """A barometric altitude (m, any datum: the filter estimates the offset to z) measured
    EKF_BARO_DELAY before t. Returns DID_POS, 0 (gated out), DID_RESET (first sample) or IGNORED_*."""
    nom = es[ES_NOM]
    P = es[ES_P][i]
    st = es[ES_ST]
    R, h, pht, dx, row, meas, aw = scr
    code = measurement_gate(i, es, t, abs(alt) <= 1e5, S_T_BARO, S_BAD_BARO, S_BACK_BARO)
    if code != 0:
        return code
    var = ecp[EC_BARO_NOISE] ** 2
    if st[i, S_BARO_INIT] == 0.0:              # offset = alt - z: its error is -dz's, plus the noise
        nom[i, N_BARO] = alt - nom[i, N_PZ]
        baro_ref = ecp[EC_GPS_HGT] == 0.0      # the reference: z is the baro's from here, offset exact
        for m in range(NE):
            P[E_BARO, m] = 0.0 if baro_ref else -P[E_PZ, m]
            P[m, E_BARO] = 0.0 if baro_ref else -P[m, E_PZ]
        P[E_BARO, E_BARO] = 0.0 if baro_ref else P[E_PZ, E_PZ] + var
        st[i, S_BARO_INIT] = 1.0
        return DID_RESET
    delta = hist_lookup(i, es, t - ecp[EC_BARO_DELAY], row)
    present_jacobian_inputs(i, es, R, aw)
    unit_row(h, E_PZ, delta, R, aw)
    h[E_BARO] = 1.0
    ratio = scalar_fusion(i, es, ecp, h, alt - row[H_PZ] - nom[i, N_BARO], var, ecp[EC_BARO_GATE], scr)
    record_ratio(st, i, S_TR_BARO, ratio, S_TRF_BARO)
    set_fault(st, i, F_BARO_REJECT, not ratio <= 1.0)
    st[i, S_REJ_BARO] += 0.0 if ratio <= 1.0 else 1.0
    return DID_POS if ratio <= 1.0 else 0


@kernel
def heading_row(row, mag, decl, R, h):
    """The heading innovation of the body field mag against the attitude in row, and h <- its
    row on the error: the azimuth of m = R mag in ENU against the field's, α = π/2 - decl. With
    R_true = Exp(dθ) R the azimuth error is H dθ, H = (-m_z m_x, -m_z m_y, m_x² + m_y²) / (m_x² +
    m_y²): the tilt terms are the field's inclination, which a plain yaw row would miss. H takes
    the field's expected azimuth (m_x, m_y = |m_h| (cos α, sin α)), not the measured one, whose
    noise is the innovation's: their product would push the tilt steadily (a biased update).
    Returns the innovation, NaN for a near-vertical field."""
    rotation(row, H_QW, R)
    m0 = R[0, 0] * mag[0] + R[0, 1] * mag[1] + R[0, 2] * mag[2]
    m1 = R[1, 0] * mag[0] + R[1, 1] * mag[1] + R[1, 2] * mag[2]
    m2 = R[2, 0] * mag[0] + R[2, 1] * mag[1] + R[2, 2] * mag[2]
    h2 = m0 * m0 + m1 * m1
    for j in range(NE):
        h[j] = 0.0
    if not h2 >= 0.01 * (h2 + m2 * m2):         # inclination above ~84°: no heading in it
        return np.nan
    azimuth = 0.5 * math.pi - decl
    dip = m2 / math.sqrt(h2)                      # m_z / |m_h|
    h[E_TH] = -dip * math.cos(azimuth)
    h[E_TH + 1] = -dip * math.sin(azimuth)
    h[E_THZ] = 1.0
    return wrap_pi(azimuth - math.atan2(m1, m0))


@big_kernel
def ekf_fuse_mag(i, es, ecp, t, mag, scr):
    """A magnetometer sample (body field, Gauss) measured EKF_MAG_DELAY before t, fused as the
    field's azimuth (heading_row). The first one aligns the filter. Returns DID_POS (fused),
    0 (gated out), DID_RESET (aligned) or IGNORED_*."""
    st = es[ES_ST]
    R, h, pht, dx, row, meas, aw = scr
    n2 = mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2]
    code = measurement_gate(i, es, t, 1e-4 <= n2 <= 16.0, S_T_MAG, S_BAD_MAG, S_BACK_MAG)
    if code == IGNORED_NOT_ALIGNED and st[i, S_ACC_N] > 0.0:
        ekf_align(i, es, ecp, mag)
        return DID_RESET
    if code != 0:
        return code
    delta = hist_lookup(i, es, t - ecp[EC_MAG_DELAY], row)
    y = heading_row(row, mag, ecp[EC_MAG_DECL], R, h)
    if y != y:
        st[i, S_BAD_MAG] += 1.0
        set_fault(st, i, F_BAD_INPUT, True)
        return IGNORED_BAD
    present_jacobian_inputs(i, es, R, aw)
    delayed_row(h, delta, R, aw)
    ratio = scalar_fusion(i, es, ecp, h, y, ecp[EC_HEAD_NOISE] ** 2, ecp[EC_HDG_GATE], scr)
    record_ratio(st, i, S_TR_MAG, ratio, S_TRF_MAG)
    set_fault(st, i, F_MAG_REJECT, not ratio <= 1.0)
    st[i, S_REJ_MAG] += 0.0 if ratio <= 1.0 else 1.0
    return DID_POS if ratio <= 1.0 else 0


@kernel
def level_innovation(i, es, axis, R):
    """The tilt about world axis 0 (x) or 1 (y) that would make the body z axis vertical: with
    R_true = Exp(dθ) R and R_true's z axis up, dθ ≈ z_b × e_z = (R[1, 2], -R[0, 2], 0)."""
    rotation(es[ES_NOM][i], N_Q, R)
    return R[1, 2] if axis == 0 else -R[0, 2]


@big_kernel
def ekf_fuse_level(i, es, ecp, scr):
    """The vehicle rests on ground level to EKF_LEVEL_STD: roll and pitch fused as zero, once,
    at rest before the first take-off (the caller knows when; ArduPilot's simple accelerometer
    calibration and PX4's level horizon make the same assumption). At rest a horizontal
    accelerometer bias b and a tilt of b/g are one direction to every sensor, and a heading
    held in flight never separates them; this row does, as well as the ground is level. Both
    rows pass their gate (LEVEL_GATE) or neither is fused: a sloping pad is refused, not half
    taken. Returns DID_POS (fused), 0 (refused), IGNORED_NOT_ALIGNED, or IGNORED_BAD (off:
    EKF_LEVEL_STD 0); st[S_LEVEL] <- 1 (fused) or -1 (refused)."""
    st = es[ES_ST]
    R, h, pht, aw = scr[0], scr[1], scr[2], scr[6]
    if st[i, S_ALIGNED] == 0.0:
        return IGNORED_NOT_ALIGNED
    var = ecp[EC_LEVEL_STD] ** 2
    if not var > 0.0:
        return IGNORED_BAD
    worst = 0.0
    for axis in range(2):
        y = level_innovation(i, es, axis, R)
        unit_row(h, E_TH + axis, 0.0, R, aw)
        worst = max(worst, test_ratio(es[ES_P][i], h, y, var, LEVEL_GATE, pht))
    if not worst <= 1.0:
        st[i, S_LEVEL] = -1.0
        return 0
    for axis in range(2):
        y = level_innovation(i, es, axis, R)
        unit_row(h, E_TH + axis, 0.0, R, aw)
        scalar_fusion(i, es, ecp, h, y, var, 1e9, scr)      # gated above, on both rows
    st[i, S_LEVEL] = 1.0
    return DID_POS


# ---------------------------------------------------------------- outputs

@kernel
def ekf_output(i, es, x):
    """x (NX) <- the paper's state: position, velocity (ENU), Euler ZYX, body rates (gyro - bias)."""
    nom = es[ES_NOM]
    st = es[ES_ST]
    x[X_POS[0]], x[X_POS[1]], x[X_POS[2]] = nom[i, N_P], nom[i, N_P + 1], nom[i, N_P + 2]
    x[X_VEL[0]], x[X_VEL[1]], x[X_VEL[2]] = nom[i, N_V], nom[i, N_V + 1], nom[i, N_V + 2]
    x[X_PHI], x[X_THETA], x[X_PSI] = euler(nom[i], N_Q)
    x[X_P], x[X_Q], x[X_R] = st[i, S_WX], st[i, S_WX + 1], st[i, S_WX + 2]


@kernel
def ekf_status(i, es, ecp, out):
    """out (NST) <- MAVLink ESTIMATOR_STATUS's fields (but time_usec)."""
    P = es[ES_P][i]
    st = es[ES_ST]
    t = st[i, S_T_IMU]
    faults = int(st[i, S_FAULTS])
    aligned = st[i, S_ALIGNED] != 0.0
    aided = st[i, S_POS_INIT] != 0.0 and (faults & F_AIDING_TIMEOUT) == 0
    flags = EST_ATTITUDE | EST_VELOCITY_VERT if aligned else 0
    if aligned and (st[i, S_BARO_INIT] != 0.0 or aided):
        flags |= EST_POS_VERT_ABS
    if aided:
        flags |= EST_VELOCITY_HORIZ | EST_POS_HORIZ_REL | EST_POS_HORIZ_ABS
    elif aligned:
        flags |= EST_CONST_POS_MODE
    if t - st[i, S_T_GPS] <= DEAD_RECKONING_S:
        flags |= EST_PRED_POS_HORIZ_REL | EST_PRED_POS_HORIZ_ABS
    if faults & (F_GPS_POS_REJECT | F_GPS_VEL_REJECT):
        flags |= EST_GPS_GLITCH
    if faults & F_BAD_IMU:
        flags |= EST_ACCEL_ERROR
    out[ST_FLAGS] = flags
    out[ST_VEL_RATIO] = st[i, S_TR_GPS_VEL]
    out[ST_POS_HORIZ_RATIO] = st[i, S_TR_GPS_POS_H]
    out[ST_POS_VERT_RATIO] = max(st[i, S_TR_GPS_POS_V], st[i, S_TR_BARO])
    out[ST_MAG_RATIO] = st[i, S_TR_MAG]
    out[ST_HAGL_RATIO] = 0.0                  # no range finder
    out[ST_TAS_RATIO] = 0.0                   # no airspeed sensor
    out[ST_POS_HORIZ_ACCURACY] = math.sqrt(P[E_P, E_P] + P[E_P + 1, E_P + 1])
    out[ST_POS_VERT_ACCURACY] = math.sqrt(P[E_PZ, E_PZ])


@kernel
def ekf_converged(i, es, ecp):
    """0 when the estimate is fit to fly on (a pre-arm check), else the R_* bits of what is not."""
    P = es[ES_P][i]
    st = es[ES_ST]
    if st[i, S_ALIGNED] == 0.0:
        return R_NOT_ALIGNED
    t = st[i, S_T_IMU]
    why = 0
    if not t - st[i, S_T_GPS_RUN] >= ecp[EC_CONV_GPS_T] or not t - st[i, S_T_GPS_FUSED] <= DEAD_RECKONING_S:
        why |= R_NO_GPS
    if not max(P[E_TH, E_TH], P[E_TH + 1, E_TH + 1]) <= ecp[EC_CONV_ATT] ** 2:
        why |= R_TILT_STD
    if not P[E_THZ, E_THZ] <= ecp[EC_CONV_YAW] ** 2:
        why |= R_YAW_STD
    if not max(P[E_V, E_V], P[E_V + 1, E_V + 1]) <= ecp[EC_CONV_VEL] ** 2:
        why |= R_VEL_STD
    if not max(P[E_P, E_P], P[E_P + 1, E_P + 1]) <= ecp[EC_CONV_POS] ** 2:
        why |= R_POS_STD
    worst = max(max(st[i, S_TRF_GPS_VEL], st[i, S_TRF_GPS_POS_H]),
                max(st[i, S_TRF_GPS_POS_V], max(st[i, S_TRF_BARO], st[i, S_TRF_MAG])))
    if not worst < ecp[EC_CONV_RATIO]:
        why |= R_TEST_RATIO
    if int(st[i, S_FAULTS]) & F_AIDING_TIMEOUT:
        why |= R_AIDING_TIMEOUT
    return why


def reason_text(why: int) -> str:
    """The R_* bits of ekf_converged as one line ('' when converged)."""
    return "; ".join(text for bit, text in REASONS if why & bit)


# ---------------------------------------------------------------- loops Python calls

# Columns of one vehicle's row of the batch's sensor arrays.
GPS_POS, GPS_VEL, GPS_EPH, GPS_EPV, GPS_SACC, NGPS = 0, 3, 6, 7, 8, 9   # GPS row: pos, vel, eph, epv, sacc
IMU_GYRO, IMU_ACCEL, NIMU = 0, 3, 6                                      # IMU row: gyro, accel
NEW_GPS, NEW_BARO, NEW_MAG, NNEW = 0, 1, 2, 3                            # which sensors have a sample
# (Estimator.step fills the IMU row as gyro then accel, and the NEW_* flags in this order)


@kernel
def ekf_vehicle_step(i, es, ecp, t, imu, gps, baro, mag, new, scr):
    """One IMU period of vehicle i at time t: the IMU row, then whichever of magnetometer,
    baro and GPS came in (new[NEW_*]), in that order (the autopilot's, estimation.py)."""
    ekf_predict(i, es, ecp, t, imu[IMU_GYRO:IMU_GYRO + 3], imu[IMU_ACCEL:IMU_ACCEL + 3], scr)
    if new[NEW_MAG]:
        ekf_fuse_mag(i, es, ecp, t, mag, scr)
    if new[NEW_BARO]:
        ekf_fuse_baro(i, es, ecp, t, baro, scr)
    if new[NEW_GPS]:
        ekf_fuse_gps(i, es, ecp, t, gps[GPS_POS:GPS_POS + 3], gps[GPS_VEL:GPS_VEL + 3], gps[GPS_EPH],
                     gps[GPS_EPV], gps[GPS_SACC], scr)


@vehicle_loop
def ekf_batch_step(es, ECP, t, IMU, GPS, BARO, MAG, NEW, X_out):
    """One IMU period of N vehicles: IMU (N, NIMU), GPS (N, NGPS), BARO (N,), MAG (N, 3),
    NEW (N, NNEW) bool, each vehicle its configuration ECP[i] (N, NEC); X_out (N, NX) <- the estimates."""
    scr = ekf_scratch()
    for i in range(IMU.shape[0]):
        ekf_vehicle_step(i, es, ECP[i], t, IMU[i], GPS[i], BARO[i], MAG[i], NEW[i], scr)
        ekf_output(i, es, X_out[i])


@vehicle_loop
def _step(es, ecp, t, imu, gps, baro, mag, new, scr, x, status):
    """One IMU period of the one vehicle (ekf_vehicle_step) and its outputs in one call from
    Python: x <- the estimate, status <- ESTIMATOR_STATUS's fields; returns ekf_converged."""
    ekf_vehicle_step(0, es, ecp, t, imu, gps, baro, mag, new, scr)
    ekf_output(0, es, x)
    ekf_status(0, es, ecp, status)
    return ekf_converged(0, es, ecp)


@vehicle_loop
def _predict(es, ecp, t, gyro, accel, scr):
    return ekf_predict(0, es, ecp, t, gyro, accel, scr)


@vehicle_loop
def _fuse_gps(es, ecp, t, pos, vel, eph, epv, sacc, scr):
    return ekf_fuse_gps(0, es, ecp, t, pos, vel, eph, epv, sacc, scr)


@vehicle_loop
def _fuse_baro(es, ecp, t, alt, scr):
    return ekf_fuse_baro(0, es, ecp, t, alt, scr)


@vehicle_loop
def _fuse_mag(es, ecp, t, mag, scr):
    return ekf_fuse_mag(0, es, ecp, t, mag, scr)


@vehicle_loop
def _fuse_level(es, ecp, scr):
    return ekf_fuse_level(0, es, ecp, scr)


@vehicle_loop
def _init_state(es, ecp, t, q, p, v):
    ekf_init_state(0, es, ecp, t, q, p, v)


@vehicle_loop
def _outputs(es, ecp, x, status):
    ekf_output(0, es, x)
    ekf_status(0, es, ecp, status)
    return ekf_converged(0, es, ecp)


def _vec(a, n: int) -> np.ndarray:
    out = np.asarray(a, dtype=np.float64).reshape(n)
    return out if out.flags.c_contiguous else out.copy()


class Estimator:
    """One vehicle's estimator for Python over the compiled kernels (the node, the tests).

    Times are seconds on one clock (the IMU's); each call returns the kernel's code (DID_* bits
    or IGNORED_*, estimator_state.py).
    """

    def __init__(self, config: EstimatorConfig | None = None):
        self.config = config or EstimatorConfig()
        self.ecp = self.config.vector()
        self.state = EkfState.new(1)
        self._es = tuple(self.state)            # a plain tuple: numba types it in C (jit.py)
        self._scr = ekf_scratch()
        self._x = np.empty(NX)
        self._status = np.empty(NST)
        self._imu, self._gps, self._mag = np.zeros(NIMU), np.zeros(NGPS), np.zeros(3)
        self._new = np.zeros(NNEW, dtype=np.bool_)
        self.why = -1                           # ekf_converged after the last step (-1: none since)

    def step(self, t: float, gyro, accel, mag=None, baro_alt: float | None = None, gps=None) -> int:
        """One IMU period in one compiled call: predict, then the magnetometer sample, the
        barometer altitude and the GPS fix (pos, vel, eph, epv, sacc) given, in that order.
        Returns ekf_converged's bits (0: fit to fly), kept in `why` until another call changes
        the state; `x()`'s estimate is then `last_x`."""
        imu, g, m, new = self._imu, self._gps, self._mag, self._new
        imu[:] = (*gyro, *accel)                 # one conversion each (the lockstep hot path)
        new[:] = (gps is not None, baro_alt is not None, mag is not None)
        if mag is not None:
            m[:] = mag
        if gps is not None:
            g[GPS_POS:GPS_POS + 3], g[GPS_VEL:GPS_VEL + 3] = gps[0], gps[1]
            g[GPS_EPH], g[GPS_EPV], g[GPS_SACC] = gps[2], gps[3], gps[4]
        self.why = int(_step(self._es, self.ecp, float(t), imu, g, 0.0 if baro_alt is None else float(baro_alt),
                             m, new, self._scr, self._x, self._status))
        return self.why

    @property
    def last_x(self) -> np.ndarray:
        """The estimate after the last `step` (a copy)."""
        return self._x.copy()

    def predict(self, t: float, gyro, accel) -> int:
        self.why = -1                           # the state changes: `step`'s outputs are stale
        return int(_predict(self._es, self.ecp, float(t), _vec(gyro, 3), _vec(accel, 3), self._scr))

    def fuse_gps(self, t: float, pos, vel, eph: float, epv: float, sacc: float = 0.0) -> int:
        self.why = -1
        return int(_fuse_gps(self._es, self.ecp, float(t), _vec(pos, 3), _vec(vel, 3), float(eph),
                             float(epv), float(sacc), self._scr))

    def fuse_baro(self, t: float, alt: float) -> int:
        self.why = -1
        return int(_fuse_baro(self._es, self.ecp, float(t), float(alt), self._scr))

    def fuse_mag(self, t: float, mag) -> int:
        self.why = -1
        return int(_fuse_mag(self._es, self.ecp, float(t), _vec(mag, 3), self._scr))

    def level(self) -> int:
        """The vehicle rests on level ground: roll and pitch fused as zero (ekf_fuse_level)."""
        self.why = -1
        return int(_fuse_level(self._es, self.ecp, self._scr))

    @property
    def levelled(self) -> int:
        """The level calibration: 0 not done, 1 fused, -1 refused (the ground not level)."""
        return int(self.state.st[0, S_LEVEL])

    def initialize(self, t: float, q, p, v) -> None:
        """Start from a known state (no alignment, no first-fix reset), at the configured stds."""
        self.why = -1
        _init_state(self._es, self.ecp, float(t), _vec(q, 4), _vec(p, 3), _vec(v, 3))

    def x(self) -> np.ndarray:
        """The paper's 12-state estimate (state.py's X_* layout), for the controller."""
        _outputs(self._es, self.ecp, self._x, self._status)
        return self._x.copy()

    def converged(self) -> tuple[bool, str]:
        """(True, '') when fit to fly, else (False, the reasons): the pre-arm check (as the last
        `step` left it when nothing has changed the state since)."""
        why = self.why if self.why >= 0 else int(_outputs(self._es, self.ecp, self._x, self._status))
        return why == 0, reason_text(why)

    def estimator_status(self) -> dict[str, float | int]:
        """MAVLink ESTIMATOR_STATUS's fields but time_usec (flags: ESTIMATOR_STATUS_FLAGS)."""
        _outputs(self._es, self.ecp, self._x, self._status)
        s = self._status
        return {"flags": int(s[ST_FLAGS]), "vel_ratio": s[ST_VEL_RATIO],
                "pos_horiz_ratio": s[ST_POS_HORIZ_RATIO], "pos_vert_ratio": s[ST_POS_VERT_RATIO],
                "mag_ratio": s[ST_MAG_RATIO], "hagl_ratio": s[ST_HAGL_RATIO], "tas_ratio": s[ST_TAS_RATIO],
                "pos_horiz_accuracy": s[ST_POS_HORIZ_ACCURACY], "pos_vert_accuracy": s[ST_POS_VERT_ACCURACY]}

    @property
    def quaternion(self) -> np.ndarray:
        return self.state.nom[0, N_Q:N_Q + 4].copy()

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.state.nom[0, N_BG:N_BG + 3].copy()

    @property
    def accel_bias(self) -> np.ndarray:
        return self.state.nom[0, N_BA:N_BA + 3].copy()

    @property
    def baro_offset(self) -> float:
        return float(self.state.nom[0, N_BARO])

    @property
    def covariance_diagonal(self) -> np.ndarray:
        return np.diag(self.state.P[0]).copy()

    @property
    def faults(self) -> int:
        return int(self.state.st[0, S_FAULTS])

    @property
    def aligned(self) -> bool:
        return bool(self.state.st[0, S_ALIGNED])

    def counters(self) -> dict[str, int]:
        st = self.state.st[0]
        names = {"rejected_gps_pos": S_REJ_GPS_POS, "rejected_gps_vel": S_REJ_GPS_VEL,
                 "rejected_baro": S_REJ_BARO, "rejected_mag": S_REJ_MAG, "bad_imu": S_BAD_IMU,
                 "bad_gps": S_BAD_GPS, "bad_baro": S_BAD_BARO, "bad_mag": S_BAD_MAG,
                 "backwards_imu": S_BACK_IMU, "backwards_gps": S_BACK_GPS, "backwards_baro": S_BACK_BARO,
                 "backwards_mag": S_BACK_MAG, "gps_resets": S_GPS_RESETS, "covariance_resets": S_COV_RESETS,
                 "beyond_history": S_HIST_SHORT}
        return {name: int(st[k]) for name, k in names.items()}

    def test_ratios(self) -> dict[str, float]:
        st = self.state.st[0]
        return {"gps_vel": st[S_TR_GPS_VEL], "gps_pos_horiz": st[S_TR_GPS_POS_H],
                "gps_pos_vert": st[S_TR_GPS_POS_V], "baro": st[S_TR_BARO], "mag": st[S_TR_MAG]}
