"""Wind for the plant's drag model: steady wind, Dryden turbulence, discrete 1 - cos gusts.

Steady wind `SPEED@DIR`: m/s, DIR the direction it comes FROM in degrees clockwise from
north (meteorological): "5@270" is a 5 m/s westerly, blowing east: (+5, 0, 0) ENU.

Dryden turbulence, MIL-F-8785C low-altitude form (h in ft, 10 <= h <= 1000):
    L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
    sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4,
    W20 (wind speed at 20 ft) = 15 / 30 / 45 kt for light / moderate / severe;
spectra (time domain, T = L / V):
    u:    Phi(w) = sigma^2 (2T/pi) / (1 + (T w)^2)                  (first order)
    v, w: Phi(w) = sigma^2 (T/pi) (1 + 3 (T w)^2) / (1 + (T w)^2)^2 (second order)
with V the airspeed relative to the mean wind, floored at `min_airspeed_mps` (hover: the
frozen-field time scale L / V is then finite; MATLAB's Dryden block takes V as an input and
has no such floor). h below 10 ft is taken as 10 ft, above 1000 ft as 1000 ft (the medium /
high-altitude model is not implemented). Components are in the mean-wind frame (u along the
wind, v to its left, w up) rotated to ENU; with no mean wind, along DIR.

Discretisation: exact for each step dt (the sampled process has the continuous covariance at
the sample times, whatever dt): u is a Gauss-Markov state u <- e^-r u + sqrt(1 - e^-2r) n,
r = V dt / L; v and w are two-state realisations of (1 + sqrt3 T s) / (1 + T s)^2 scaled so
that the stationary covariance of the state is the identity, then
    z <- Phi z + chol(Q) n,  Phi = e^-r [[1 + r, r], [-r, 1 - r]],
    Q = I - Phi Phi^T = [[G2(2r), 2 r^2 e^-2r], [2 r^2 e^-2r, 1 - e^-2r (1 - 2r + 2r^2)]],
    output sigma (z1 + sqrt3 z2) / 2,
G2(x) = 1 - e^-x (1 + x + x^2/2) summed as a series for small x. Because the state is kept
at unit variance, sigma and L may change every step (altitude, airspeed) with the output's
variance exactly sigma^2 throughout. The states start from their stationary distribution.

Gusts: each a full 1 - cos pulse, v(t) = A/2 (1 - cos(2 pi (t - onset) / duration)) along its
direction for onset <= t <= onset + duration (peak A at mid-duration), summed.

Random numbers (rng.py, stream STREAM_WIND): at start u, v1, v2, w1, w2; every step the same
five, only if turbulence is on.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_py.core.jit import kernel, vehicle_loop
from sim_bridge.plant.rng import STREAM_WIND, NormalBank
from sim_bridge.plant.wind_params import (W20_KT, Gust, WindParams, parse_gust, parse_turbulence,  # noqa: F401
                                         parse_wind, to_enu)

FT = 0.3048
KT = 1852.0 / 3600.0
H_MIN_FT, H_MAX_FT = 10.0, 1000.0
SQRT3 = math.sqrt(3.0)

# coefficient vector
(WC_MEAN_E, WC_MEAN_N, WC_MEAN_U, WC_SIGMA_W, WC_DIR_E, WC_DIR_N, WC_VMIN, WC_TURB) = range(8)
NWC = 8
# state vector: the turbulence's unit-variance states
WS_U, WS_V1, WS_V2, WS_W1, WS_W2 = range(5)
NWS = 5
N_TURB = 5          # normals a step consumes (turbulence on)
# gust rows
G_E, G_N, G_U, G_DURATION, G_ONSET = range(5)
NG = 5


def coefficients(p: WindParams) -> np.ndarray:
    c = np.zeros(NWC)
    c[WC_MEAN_E], c[WC_MEAN_N] = to_enu(p.speed_mps, p.from_deg)
    c[WC_DIR_E], c[WC_DIR_N] = to_enu(1.0, p.from_deg)
    c[WC_SIGMA_W] = 0.1 * W20_KT[p.turbulence] * KT
    c[WC_VMIN] = p.min_airspeed_mps
    c[WC_TURB] = 1.0 if p.turbulence != "none" else 0.0
    return c


def gust_rows(p: WindParams) -> np.ndarray:
    rows = np.zeros((len(p.gusts), NG))
    for i, g in enumerate(p.gusts):
        rows[i] = g.row()
    return rows


def dryden_scales(h_m: float, sigma_w: float) -> tuple[float, float, float, float]:
    """(sigma_u = sigma_v, sigma_w, L_u = L_v, L_w), m/s and m, at height h (m), clamped."""
    h = min(max(h_m / FT, H_MIN_FT), H_MAX_FT)
    k = (0.177 + 0.000823 * h) ** 0.4
    return sigma_w / k, sigma_w, h / (k * k * k) * FT, h * FT


# ---- kernels ---------------------------------------------------------------------------------

@kernel
def _g2(x):
    """1 - e^-x (1 + x + x^2/2), without cancellation for small x."""
    if x >= 1.0:
        return 1.0 - math.exp(-x) * (1.0 + x + 0.5 * x * x)
    term = x * x * x / 6.0
    s = term
    for k in range(4, 24):
        term *= x / k
        s += term
        if term < 1e-17 * s:
            break
    return math.exp(-x) * s


@kernel
def dryden2(r):
    """(phi11, phi12, phi21, phi22, l11, l21, l22) of the unit-variance second-order Dryden
    state over r = V dt / L: z <- Phi z + L n with L L^T = I - Phi Phi^T."""
    e = math.exp(-r)
    e2 = e * e
    q11 = _g2(2.0 * r)
    q12 = 2.0 * r * r * e2
    q22 = -math.expm1(-2.0 * r) + e2 * 2.0 * r * (1.0 - r)
    l11 = math.sqrt(q11)
    l21 = q12 / l11 if l11 > 0.0 else 0.0
    l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return e * (1.0 + r), e * r, -e * r, e * (1.0 - r), l11, l21, l22


@kernel
def _second_order(st, i1, i2, r, n1, n2):
    p11, p12, p21, p22, l11, l21, l22 = dryden2(r)
    a, b = st[i1], st[i2]
    st[i1] = p11 * a + p12 * b + l11 * n1
    st[i2] = p21 * a + p22 * b + l21 * n1 + l22 * n2


@kernel
def wind_init(coef, st, nrm, cur):
    """Stationary start of the turbulence states (N_TURB normals if on); returns the cursor."""
    st[:] = 0.0
    if coef[WC_TURB] == 0.0:
        return cur
    if cur + N_TURB > nrm.shape[0]:
        return -1
    for k in range(N_TURB):
        st[WS_U + k] = nrm[cur + k]
    return cur + N_TURB


@kernel
def _turbulence(dt, z, vel, coef, st, out, nrm, cur):
    """Advance the states over dt and add the turbulence (ENU) to out."""
    ve = vel[0] - coef[WC_MEAN_E]
    vn = vel[1] - coef[WC_MEAN_N]
    vu = vel[2] - coef[WC_MEAN_U]
    v_air = max(math.sqrt(ve * ve + vn * vn + vu * vu), coef[WC_VMIN])
    h = min(max(z / FT, H_MIN_FT), H_MAX_FT)
    k = (0.177 + 0.000823 * h) ** 0.4
    sigma_w = coef[WC_SIGMA_W]
    sigma_uv = sigma_w / k
    r_uv = v_air * dt / (h / (k * k * k) * FT)
    r_w = v_air * dt / (h * FT)
    a = math.exp(-r_uv)
    st[WS_U] = a * st[WS_U] + math.sqrt(-math.expm1(-2.0 * r_uv)) * nrm[cur]
    _second_order(st, WS_V1, WS_V2, r_uv, nrm[cur + 1], nrm[cur + 2])
    _second_order(st, WS_W1, WS_W2, r_w, nrm[cur + 3], nrm[cur + 4])
    u = sigma_uv * st[WS_U]
    v = sigma_uv * 0.5 * (st[WS_V1] + SQRT3 * st[WS_V2])
    w = sigma_w * 0.5 * (st[WS_W1] + SQRT3 * st[WS_W2])
    de, dn = coef[WC_DIR_E], coef[WC_DIR_N]            # along the wind; left of it: (-dn, de)
    out[0] += u * de - v * dn
    out[1] += u * dn + v * de
    out[2] += w
    return cur + N_TURB


@kernel
def wind_step(t_usec, dt, z, vel, coef, gusts, st, out, nrm, cur):
    """Wind velocity (ENU, m/s) into out (3) at time t_usec after a step of dt s, for a vehicle
    at height z (m above home) moving at vel (3, ENU). Returns the cursor (-1: too few normals)."""
    out[0] = coef[WC_MEAN_E]
    out[1] = coef[WC_MEAN_N]
    out[2] = coef[WC_MEAN_U]
    if coef[WC_TURB] != 0.0:
        if cur + N_TURB > nrm.shape[0]:
            return -1
        cur = _turbulence(dt, z, vel, coef, st, out, nrm, cur)
    t = t_usec * 1e-6
    for g in range(gusts.shape[0]):
        s = t - gusts[g, G_ONSET]
        if 0.0 <= s <= gusts[g, G_DURATION]:
            f = 0.5 * (1.0 - math.cos(2.0 * math.pi * s / gusts[g, G_DURATION]))
            out[0] += f * gusts[g, G_E]
            out[1] += f * gusts[g, G_N]
            out[2] += f * gusts[g, G_U]
    return cur


@vehicle_loop
def winds_init(coef, ST, NRM, CUR):
    for i in range(ST.shape[0]):
        CUR[i] = wind_init(coef, ST[i], NRM[i], CUR[i])


@vehicle_loop
def winds_record(t0_usec, dt_usec, Z, VEL, coef, gusts, ST, NRM, CUR, REC):
    """REC.shape[0] steps of N vehicles at heights Z (N,) and velocities VEL (N, 3), held;
    REC (steps, N, 3) the wind after each step (analysis, tests, benchmarks)."""
    dt = dt_usec * 1e-6
    for n in range(REC.shape[0]):
        t = t0_usec + (n + 1) * dt_usec
        for i in range(Z.shape[0]):
            CUR[i] = wind_step(t, dt, Z[i], VEL[i], coef, gusts, ST[i], REC[n, i], NRM[i], CUR[i])


class Wind:
    """One vehicle's wind: the kernels above on a bank of one stream (the same numbers as
    vehicle `vehicle` of a batch with the same seed). Pure: time and state are passed in."""

    def __init__(self, params: WindParams = WindParams(), *, seed: int = 0, vehicle: int = 0,
                 block: int = 256):
        self.params = params
        self.coef = coefficients(params)
        self.gusts = gust_rows(params)
        self.bank = NormalBank(seed, 1, STREAM_WIND, N_TURB * max(1, block), first_vehicle=vehicle)
        self.st = np.zeros(NWS)
        self.out = np.zeros(3)
        self.bank.cur[0] = wind_init(self.coef, self.st, self.bank.buf[0], self.bank.cur[0])

    def step(self, time_usec: int, dt: float, z: float, vel_enu) -> np.ndarray:
        """The wind (3, ENU m/s) at time_usec, the turbulence advanced over dt (s)."""
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"wind step dt must be > 0 s, got {dt!r}")
        self.bank.ensure(N_TURB)
        self.bank.cur[0] = wind_step(int(time_usec), float(dt), float(z), np.asarray(vel_enu, dtype=np.float64),
                                     self.coef, self.gusts, self.st, self.out, self.bank.buf[0], self.bank.cur[0])
        return self.out.copy()
