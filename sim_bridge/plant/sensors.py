"""The plant's sensors: IMU, magnetometer, barometer, GPS, as a pure seeded kernel.

Noise models (PX4's Gazebo plugins; docs/world_models.md has the sources):
- white noise of density N sampled every dt: std N / sqrt(dt);
- bias: first-order Gauss-Markov with correlation time tau driven by a random walk of
  density K, discretised exactly: b <- exp(-dt/tau) b + K sqrt(tau/2 (1 - exp(-2 dt/tau))) n
  (tau = inf: the pure random walk b <- b + K sqrt(dt) n), starting at 0; the IMU adds a
  constant turn-on bias drawn once, N(0, sigma_turn_on) per axis (as PX4's plugin: a
  separate term, so it does not decay with tau);
- barometer: ISA pressure of the altitude AMSL + white noise + a linear drift;
- GPS: position + a Gauss-Markov error (stationary from the start, tau 60 s) + white noise,
  velocity + white noise; a fix is taken every 1/rate and delivered `latency` later.

Frames: the IMU and the magnetometer read in body FLU, GPS in ENU metres from home
(sim_bridge converts to lat/lon with `firmware_py.frames.Home`); the HIL codec converts to
FRD / NED. The accelerometer reads the specific force the caller gives (non-gravitational
force / m, body FLU: +g up when resting level); the gyro the mean body rate over the IMU
period, Log(R_prev^T R) / dt from the state's attitudes, as an integrating IMU reports it (the
state's own rates at the first sample): the ground's contact levels a resting body within a
physics step (rigid_body._ground_contact6), a rotation the state's rates never show, and the
mean reads it as a real gyro reads the landing gear's torque.

Random numbers (rng.py, stream STREAM_SENSORS): at start gyro turn-on (x, y, z), accel
turn-on (3), GPS error (3). Every step: gyro white (3), gyro bias walk (3), accel white (3),
accel bias walk (3); then, if the magnetometer samples: mag white (3), mag bias walk (3);
if the barometer samples: baro white (1); if a GPS fix is taken: position white (3),
velocity white (3), position-error walk (3). A measurement uses the bias before its update.

Timing: integer µs. The IMU samples every call; the magnetometer, barometer and GPS at the
first call at or after each multiple of their period from the start time.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np

from firmware_py.core.jit import kernel, vehicle_loop
from firmware_py.core.state import X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z
from firmware_py.frames import Home
from sim_bridge.plant.rng import STREAM_SENSORS, NormalBank
from sim_bridge.plant.sensor_index import (
    C_ACC_PHI, C_ACC_STD, C_ACC_TURN_ON, C_ACC_WALK, C_BARO_DRIFT, C_BARO_PERIOD, C_BARO_STD,
    C_GPS_DRIFT_H, C_GPS_DRIFT_V, C_GPS_EPH, C_GPS_EPV, C_GPS_LATENCY, C_GPS_PERIOD, C_GPS_PHI, C_GPS_STD_H, C_GPS_STD_V,
    C_GPS_VSTD_H, C_GPS_VSTD_V, C_GPS_WALK_H, C_GPS_WALK_V, C_GYRO_PHI, C_GYRO_STD, C_GYRO_TURN_ON,
    C_GYRO_WALK, C_HOME_ALT, C_MAG_E, C_MAG_N, C_MAG_PERIOD, C_MAG_PHI, C_MAG_STD, C_MAG_U,
    C_MAG_WALK, FIELDS_BARO, FIELDS_IMU, FIELDS_MAG, GQ_LEN, GQ_POS, GQ_ROW, GQ_T, GQ_VEL,
    MAX_NORMALS_PER_STEP, N_BARO, N_GPS, N_IMU, N_INIT, N_MAG, NCOEF, NOUT, NST, O_ACC, O_FIELDS,
    O_GPS_DUE, O_GPS_POS, O_GPS_T, O_GPS_VEL, O_GYRO, O_MAG, O_PALT_M, O_PRESS_HPA, O_TEMP_C,
    ST_ACC_B, ST_ACC_T0, ST_BARO_DRIFT, ST_GPS_B, ST_GQ, ST_GQ_COUNT, ST_GQ_HEAD, ST_GYRO_B, ST_GYRO_T0, ST_MAG_B,
    ST_IMU_R, ST_IMU_T, MEAN_RATE_MAX_DT_US,
    ST_NEXT_BARO, ST_NEXT_GPS, ST_NEXT_MAG)

# International Standard Atmosphere, troposphere (ICAO Doc 7488).
ISA_T0_K = 288.15
ISA_P0_PA = 101325.0
ISA_LAPSE_K_M = 0.0065
ISA_EXPONENT = 9.80665 / (287.05287 * ISA_LAPSE_K_M)     # g0 / (R L) = 5.25588
KELVIN_C = 273.15


@dataclass(frozen=True)
class SensorParams:
    """Sensor noise, rates and timing. Defaults: PX4's Gazebo plugins (docs/world_models.md)."""
    gyro_noise_density: float = 3.39e-4       # rad/s/sqrt(Hz)   (ADIS16448: 2*35/3600 deg/s/sqrt(Hz))
    gyro_bias_walk: float = 3.88e-5           # rad/s^2/sqrt(Hz) (2*4/3600 deg/s/sqrt(s))
    gyro_bias_tau_s: float = 1000.0           # s, bias correlation time (inf: pure random walk)
    gyro_turn_on_bias: float = 8.7266e-3      # rad/s, 1 sigma per axis (0.5 deg/s)
    accel_noise_density: float = 4.0e-3       # m/s^2/sqrt(Hz)
    accel_bias_walk: float = 6.0e-3           # m/s^3/sqrt(Hz)
    accel_bias_tau_s: float = 300.0           # s
    accel_turn_on_bias: float = 0.196         # m/s^2 (20 mg)
    mag_noise_density: float = 4.0e-4         # gauss/sqrt(Hz)
    mag_bias_walk: float = 6.4e-6             # gauss/s/sqrt(Hz)
    mag_bias_tau_s: float = 600.0             # s
    mag_rate_hz: float = 100.0
    mag_declination_deg: float = 3.2          # east of true north  } Earth's field at the default
    mag_inclination_deg: float = 63.5         # down from horizontal } home (Zurich), rounded
    mag_strength_gauss: float = 0.48          # total intensity      } WMM values
    baro_noise_pa: float = 1.0                # Pa, 1 sigma per sample
    baro_drift_pa_s: float = 0.0              # Pa/s, linear drift
    baro_rate_hz: float = 50.0
    gps_rate_hz: float = 5.0
    gps_latency_s: float = 0.12               # delivered this long after the fix's time of validity
    # The error a fix carries (0.36 m horizontal, 0.58 m vertical per axis RMS), below the
    # accuracy it reports (eph, epv): receivers report conservatively, and PX4's Gazebo model
    # (eph = epv = 1 m reported, millimetres of actual error) is the far end of that.
    gps_noise_h_m: float = 0.3                # m, white per fix, per horizontal axis
    gps_noise_v_m: float = 0.5                # m, white per fix, vertical
    gps_drift_h_m: float = 0.2                # m, stationary sigma of the correlated error
    gps_drift_v_m: float = 0.3                # m
    gps_drift_tau_s: float = 60.0             # s, its correlation time
    gps_vel_noise_h_mps: float = 0.1          # m/s, white per fix
    gps_vel_noise_v_mps: float = 0.2          # m/s
    gps_eph_m: float = 1.0                    # reported horizontal accuracy (HIL_GPS eph)
    gps_epv_m: float = 1.0                    # reported vertical accuracy (HIL_GPS epv)
    gps_fix_type: int = 3                     # GPS_FIX_TYPE_3D_FIX
    gps_satellites: int = 10

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in ("gps_fix_type", "gps_satellites"):
                if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                    raise ValueError(f"sensor parameter {f.name} must be an integer, got {v!r}")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
                raise ValueError(f"sensor parameter {f.name} must be a number, got {v!r}")
            if f.name.endswith("_tau_s") or f.name.endswith("_rate_hz"):
                if not v > 0 or (f.name.endswith("_rate_hz") and math.isinf(v)):
                    raise ValueError(f"sensor parameter {f.name} must be > 0, got {v!r}")
            elif f.name.startswith("mag_") and f.name.endswith("_deg"):
                if not math.isfinite(v):
                    raise ValueError(f"sensor parameter {f.name} must be finite, got {v!r}")
            elif not (math.isfinite(v) and (v >= 0 or f.name == "baro_drift_pa_s")):
                raise ValueError(f"sensor parameter {f.name} must be finite and >= 0, got {v!r}")
        self._check_ranges()

    def _check_ranges(self) -> None:
        if abs(self.mag_inclination_deg) > 90:
            raise ValueError(f"sensor parameter mag_inclination_deg must be within +-90, got {self.mag_inclination_deg!r}")
        if abs(self.mag_declination_deg) > 180:
            raise ValueError(f"sensor parameter mag_declination_deg must be within +-180, got {self.mag_declination_deg!r}")
        if not 0 <= self.gps_fix_type <= 8:
            raise ValueError(f"sensor parameter gps_fix_type must be a GPS_FIX_TYPE (0-8), got {self.gps_fix_type!r}")
        if not 0 <= self.gps_satellites <= 255:
            raise ValueError(f"sensor parameter gps_satellites must be within 0-255, got {self.gps_satellites!r}")
        if self.gps_latency_s >= (GQ_LEN - 1) / self.gps_rate_hz:
            raise ValueError(f"sensor parameter gps_latency_s must be < {GQ_LEN - 1} GPS periods, "
                             f"got {self.gps_latency_s!r}")

    @classmethod
    def realistic(cls) -> "SensorParams":
        return cls()

    @classmethod
    def ideal(cls) -> "SensorParams":
        """No noise, no bias, no drift; the same rates, latency and Earth's field."""
        zero = {f.name: 0.0 for f in fields(cls)
                if f.name.endswith(("_density", "_walk", "_turn_on_bias", "_noise_pa", "_drift_pa_s",
                                    "_noise_h_m", "_noise_v_m", "_drift_h_m", "_drift_v_m",
                                    "_noise_h_mps", "_noise_v_mps"))}
        return cls(**zero)

    def with_(self, **changes) -> "SensorParams":
        return replace(self, **changes)


REALISTIC = SensorParams.realistic()
IDEAL = SensorParams.ideal()


def _gauss_markov(walk: float, tau: float, dt: float) -> tuple[float, float]:
    """(phi, std of the driving normal) of a bias over dt, exact (Maybeck 4-114)."""
    if math.isinf(tau):
        return 1.0, walk * math.sqrt(dt)
    return math.exp(-dt / tau), walk * math.sqrt(-tau / 2.0 * math.expm1(-2.0 * dt / tau))


def _period_usec(rate_hz: float) -> int:
    return max(1, round(1e6 / rate_hz))


def earth_field_enu(p: SensorParams) -> np.ndarray:
    """Earth's magnetic field (gauss) in ENU from declination, inclination and strength."""
    dec, inc = math.radians(p.mag_declination_deg), math.radians(p.mag_inclination_deg)
    horizontal = p.mag_strength_gauss * math.cos(inc)
    return np.array([horizontal * math.sin(dec), horizontal * math.cos(dec),
                     -p.mag_strength_gauss * math.sin(inc)])


def coefficients(p: SensorParams, dt: float, home: Home | None = None) -> np.ndarray:
    """The kernel's coefficient vector (NCOEF) for parameters p and an IMU period dt (s)."""
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"IMU period dt must be > 0 s, got {dt!r}")
    home = home or Home()
    c = np.zeros(NCOEF)
    t_mag, t_baro, t_gps = (_period_usec(r) for r in (p.mag_rate_hz, p.baro_rate_hz, p.gps_rate_hz))
    c[C_GYRO_STD] = p.gyro_noise_density / math.sqrt(dt)
    c[C_GYRO_PHI], c[C_GYRO_WALK] = _gauss_markov(p.gyro_bias_walk, p.gyro_bias_tau_s, dt)
    c[C_GYRO_TURN_ON] = p.gyro_turn_on_bias
    c[C_ACC_STD] = p.accel_noise_density / math.sqrt(dt)
    c[C_ACC_PHI], c[C_ACC_WALK] = _gauss_markov(p.accel_bias_walk, p.accel_bias_tau_s, dt)
    c[C_ACC_TURN_ON] = p.accel_turn_on_bias
    c[C_MAG_STD] = p.mag_noise_density / math.sqrt(t_mag * 1e-6)
    c[C_MAG_PHI], c[C_MAG_WALK] = _gauss_markov(p.mag_bias_walk, p.mag_bias_tau_s, t_mag * 1e-6)
    c[C_MAG_E], c[C_MAG_N], c[C_MAG_U] = earth_field_enu(p)
    c[C_BARO_STD] = p.baro_noise_pa
    c[C_BARO_DRIFT] = p.baro_drift_pa_s * t_baro * 1e-6
    c[C_HOME_ALT] = home.alt_m
    c[C_GPS_STD_H], c[C_GPS_STD_V] = p.gps_noise_h_m, p.gps_noise_v_m
    c[C_GPS_VSTD_H], c[C_GPS_VSTD_V] = p.gps_vel_noise_h_mps, p.gps_vel_noise_v_mps
    phi = math.exp(-t_gps * 1e-6 / p.gps_drift_tau_s)
    c[C_GPS_PHI] = phi
    c[C_GPS_WALK_H] = p.gps_drift_h_m * math.sqrt(1.0 - phi * phi)
    c[C_GPS_WALK_V] = p.gps_drift_v_m * math.sqrt(1.0 - phi * phi)
    c[C_GPS_DRIFT_H], c[C_GPS_DRIFT_V] = p.gps_drift_h_m, p.gps_drift_v_m
    c[C_MAG_PERIOD], c[C_BARO_PERIOD], c[C_GPS_PERIOD] = t_mag, t_baro, t_gps
    c[C_GPS_LATENCY] = round(p.gps_latency_s * 1e6)
    c[C_GPS_EPH], c[C_GPS_EPV] = p.gps_eph_m, p.gps_epv_m
    return c


def normals_bound(coef: np.ndarray, dt_usec: int, steps: int) -> int:
    """The most normals `steps` consecutive IMU periods of dt_usec can consume (sensor_step's
    order: the IMU every period, each slower sensor at most once per its period, plus one)."""
    def most(period_usec: float) -> int:
        return -(-steps * dt_usec // int(period_usec)) + 1
    return (N_IMU * steps + N_MAG * most(coef[C_MAG_PERIOD]) + N_BARO * most(coef[C_BARO_PERIOD])
            + N_GPS * most(coef[C_GPS_PERIOD]))


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure (Pa) at an altitude above mean sea level (troposphere)."""
    return ISA_P0_PA * ((ISA_T0_K - ISA_LAPSE_K_M * alt_amsl_m) / ISA_T0_K) ** ISA_EXPONENT


def pressure_altitude_m(p_pa: float) -> float:
    """ISA altitude (m) of a static pressure: the inverse of isa_pressure_pa."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (p_pa / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))


# ---- the kernel ------------------------------------------------------------------------------

@kernel
def sensor_init(t0_usec, coef, st, nrm, cur):
    """Start a vehicle's sensors at t0: turn-on biases, stationary GPS error, schedules.
    Reads N_INIT normals from nrm at cur; returns the new cursor (-1: too few normals)."""
    if cur + N_INIT > nrm.shape[0]:
        return -1
    st[:] = 0.0
    for k in range(3):
        st[ST_GYRO_T0 + k] = coef[C_GYRO_TURN_ON] * nrm[cur + k]
        st[ST_ACC_T0 + k] = coef[C_ACC_TURN_ON] * nrm[cur + 3 + k]
    st[ST_GPS_B] = coef[C_GPS_DRIFT_H] * nrm[cur + 6]
    st[ST_GPS_B + 1] = coef[C_GPS_DRIFT_H] * nrm[cur + 7]
    st[ST_GPS_B + 2] = coef[C_GPS_DRIFT_V] * nrm[cur + 8]
    st[ST_NEXT_MAG] = t0_usec
    st[ST_NEXT_BARO] = t0_usec
    st[ST_NEXT_GPS] = t0_usec
    st[ST_IMU_T] = -1.0
    return cur + N_INIT


@kernel
def _rot_zyx(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi), body -> world, as 9 values row by row."""
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    sps, cps = math.sin(psi), math.cos(psi)
    return (cps * cth, cps * sth * sph - sps * cph, cps * sth * cph + sps * sph,
            sps * cth, sps * sth * sph + cps * cph, sps * sth * cph - cps * sph,
            -sth, cth * sph, cth * cph)


@kernel
def _rt_r(p, r, a, b):
    """Element (a, b) of P^T R, P and R row-major 3x3 (p an array, r a 9-tuple)."""
    return p[a] * r[b] + p[3 + a] * r[3 + b] + p[6 + a] * r[6 + b]


@kernel
def _mean_rates(t_usec, x, r, st):
    """The body rates the gyro reads at t_usec, r the attitude then (_rot_zyx): Log(R_prev^T
    R) / dt since the last sample, or the state's rates (the first sample, a gap beyond
    MEAN_RATE_MAX_DT_US, time going back). Keeps this sample's attitude and time for the next."""
    wx, wy, wz = x[X_P], x[X_Q], x[X_R]
    dt_us = t_usec - st[ST_IMU_T]
    if st[ST_IMU_T] >= 0.0 and 0.0 < dt_us <= MEAN_RATE_MAX_DT_US:
        p = st[ST_IMU_R:ST_IMU_R + 9]                     # M = R_prev^T R, element (a, b):
        sx = _rt_r(p, r, 2, 1) - _rt_r(p, r, 1, 2)          # (sx, sy, sz) = 2 sin(angle) axis
        sy = _rt_r(p, r, 0, 2) - _rt_r(p, r, 2, 0)
        sz = _rt_r(p, r, 1, 0) - _rt_r(p, r, 0, 1)
        s = 0.5 * math.sqrt(sx * sx + sy * sy + sz * sz)
        trace = _rt_r(p, r, 0, 0) + _rt_r(p, r, 1, 1) + _rt_r(p, r, 2, 2)
        angle = math.atan2(s, 0.5 * (trace - 1.0))
        f = (0.5 if s < 1e-12 else 0.5 * angle / s) / (dt_us * 1e-6)
        wx, wy, wz = f * sx, f * sy, f * sz
    st[ST_IMU_T] = t_usec
    for k in range(9):
        st[ST_IMU_R + k] = r[k]
    return wx, wy, wz


@kernel
def _imu(t_usec, x, r, f_body, coef, st, out, nrm, cur):
    wx, wy, wz = _mean_rates(t_usec, x, r, st)
    out[O_GYRO] = wx + st[ST_GYRO_T0] + st[ST_GYRO_B] + coef[C_GYRO_STD] * nrm[cur]
    out[O_GYRO + 1] = wy + st[ST_GYRO_T0 + 1] + st[ST_GYRO_B + 1] + coef[C_GYRO_STD] * nrm[cur + 1]
    out[O_GYRO + 2] = wz + st[ST_GYRO_T0 + 2] + st[ST_GYRO_B + 2] + coef[C_GYRO_STD] * nrm[cur + 2]
    for k in range(3):
        st[ST_GYRO_B + k] = coef[C_GYRO_PHI] * st[ST_GYRO_B + k] + coef[C_GYRO_WALK] * nrm[cur + 3 + k]
        out[O_ACC + k] = f_body[k] + st[ST_ACC_T0 + k] + st[ST_ACC_B + k] + coef[C_ACC_STD] * nrm[cur + 6 + k]
        st[ST_ACC_B + k] = coef[C_ACC_PHI] * st[ST_ACC_B + k] + coef[C_ACC_WALK] * nrm[cur + 9 + k]
    return cur + N_IMU


@kernel
def _mag(r, coef, st, out, nrm, cur):
    """Earth's field (ENU) into body FLU: b = R^T w, r = R row by row (_rot_zyx)."""
    we, wn, wu = coef[C_MAG_E], coef[C_MAG_N], coef[C_MAG_U]
    bx = r[0] * we + r[3] * wn + r[6] * wu
    by = r[1] * we + r[4] * wn + r[7] * wu
    bz = r[2] * we + r[5] * wn + r[8] * wu
    out[O_MAG] = bx + st[ST_MAG_B] + coef[C_MAG_STD] * nrm[cur]
    out[O_MAG + 1] = by + st[ST_MAG_B + 1] + coef[C_MAG_STD] * nrm[cur + 1]
    out[O_MAG + 2] = bz + st[ST_MAG_B + 2] + coef[C_MAG_STD] * nrm[cur + 2]
    for k in range(3):
        st[ST_MAG_B + k] = coef[C_MAG_PHI] * st[ST_MAG_B + k] + coef[C_MAG_WALK] * nrm[cur + 3 + k]
    return cur + N_MAG


@kernel
def _baro(x, coef, st, out, nrm, cur):
    alt = coef[C_HOME_ALT] + x[X_Z]
    temp_k = ISA_T0_K - ISA_LAPSE_K_M * alt
    st[ST_BARO_DRIFT] += coef[C_BARO_DRIFT]
    p = ISA_P0_PA * (temp_k / ISA_T0_K) ** ISA_EXPONENT + coef[C_BARO_STD] * nrm[cur] + st[ST_BARO_DRIFT]
    out[O_PRESS_HPA] = p * 0.01
    out[O_PALT_M] = ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (p / ISA_P0_PA) ** (1.0 / ISA_EXPONENT))
    out[O_TEMP_C] = temp_k - KELVIN_C
    return cur + N_BARO


@kernel
def _gps_take(t_usec, x, coef, st, nrm, cur):
    """Take a fix (time of validity t) into the latency queue; the oldest goes if it is full."""
    count = int(st[ST_GQ_COUNT])
    head = int(st[ST_GQ_HEAD])
    if count == GQ_LEN:
        head = (head + 1) % GQ_LEN
        count -= 1
    row = ST_GQ + ((head + count) % GQ_LEN) * GQ_ROW
    st[row + GQ_T] = t_usec
    st[row + GQ_POS] = x[X_X] + st[ST_GPS_B] + coef[C_GPS_STD_H] * nrm[cur]
    st[row + GQ_POS + 1] = x[X_Y] + st[ST_GPS_B + 1] + coef[C_GPS_STD_H] * nrm[cur + 1]
    st[row + GQ_POS + 2] = x[X_Z] + st[ST_GPS_B + 2] + coef[C_GPS_STD_V] * nrm[cur + 2]
    st[row + GQ_VEL] = x[X_VX] + coef[C_GPS_VSTD_H] * nrm[cur + 3]
    st[row + GQ_VEL + 1] = x[X_VY] + coef[C_GPS_VSTD_H] * nrm[cur + 4]
    st[row + GQ_VEL + 2] = x[X_VZ] + coef[C_GPS_VSTD_V] * nrm[cur + 5]
    st[ST_GPS_B] = coef[C_GPS_PHI] * st[ST_GPS_B] + coef[C_GPS_WALK_H] * nrm[cur + 6]
    st[ST_GPS_B + 1] = coef[C_GPS_PHI] * st[ST_GPS_B + 1] + coef[C_GPS_WALK_H] * nrm[cur + 7]
    st[ST_GPS_B + 2] = coef[C_GPS_PHI] * st[ST_GPS_B + 2] + coef[C_GPS_WALK_V] * nrm[cur + 8]
    st[ST_GQ_HEAD] = head
    st[ST_GQ_COUNT] = count + 1
    return cur + N_GPS


@kernel
def _gps_deliver(t_usec, coef, st, out):
    """Deliver the oldest pending fix if its latency has passed (one per step)."""
    out[O_GPS_DUE] = 0.0
    head = int(st[ST_GQ_HEAD])
    row = ST_GQ + head * GQ_ROW
    if st[ST_GQ_COUNT] > 0 and t_usec >= st[row + GQ_T] + coef[C_GPS_LATENCY]:
        out[O_GPS_DUE] = 1.0
        out[O_GPS_T] = st[row + GQ_T]
        for k in range(3):
            out[O_GPS_POS + k] = st[row + GQ_POS + k]
            out[O_GPS_VEL + k] = st[row + GQ_VEL + k]
        st[ST_GQ_HEAD] = (head + 1) % GQ_LEN
        st[ST_GQ_COUNT] -= 1


@kernel
def _due(t_usec, st, index, period):
    """Whether the sensor whose next sample time is st[index] samples now; advances it."""
    if t_usec < st[index]:
        return False
    while st[index] <= t_usec:
        st[index] += period
    return True


@kernel
def sensor_step(t_usec, x, f_body, coef, st, out, nrm, cur):
    """One IMU period of one vehicle at time t_usec (µs). x: the true state (NX), f_body: the
    true specific force (3, m/s^2, body FLU). Reads normals from nrm at cur (at most
    MAX_NORMALS_PER_STEP); returns the new cursor, or -1 (nothing done) if nrm has too few."""
    mag = t_usec >= st[ST_NEXT_MAG]
    baro = t_usec >= st[ST_NEXT_BARO]
    gps = t_usec >= st[ST_NEXT_GPS]
    if cur + N_IMU + N_MAG * int(mag) + N_BARO * int(baro) + N_GPS * int(gps) > nrm.shape[0]:
        return -1
    fields = FIELDS_IMU
    r = _rot_zyx(x[X_PHI], x[X_THETA], x[X_PSI])        # the gyro's and the magnetometer's
    cur = _imu(t_usec, x, r, f_body, coef, st, out, nrm, cur)
    if _due(t_usec, st, ST_NEXT_MAG, coef[C_MAG_PERIOD]):
        cur = _mag(r, coef, st, out, nrm, cur)
        fields |= FIELDS_MAG
    if _due(t_usec, st, ST_NEXT_BARO, coef[C_BARO_PERIOD]):
        cur = _baro(x, coef, st, out, nrm, cur)
        fields |= FIELDS_BARO
    if _due(t_usec, st, ST_NEXT_GPS, coef[C_GPS_PERIOD]):
        cur = _gps_take(t_usec, x, coef, st, nrm, cur)
    _gps_deliver(t_usec, coef, st, out)
    out[O_FIELDS] = fields
    return cur


@vehicle_loop
def sensors_init(t0_usec, coef, ST, NRM, CUR):
    """sensor_init for each of N vehicles (coef shared; CUR updated in place)."""
    for i in range(ST.shape[0]):
        CUR[i] = sensor_init(t0_usec, coef, ST[i], NRM[i], CUR[i])


@vehicle_loop
def sensors_run(t0_usec, dt_usec, steps, X, F, coef, ST, OUT, NRM, CUR):
    """`steps` IMU periods of N vehicles from t0 (X (N, NX), F (N, 3) held; coef shared)."""
    for n in range(steps):
        t = t0_usec + n * dt_usec
        for i in range(X.shape[0]):
            CUR[i] = sensor_step(t, X[i], F[i], coef, ST[i], OUT[i], NRM[i], CUR[i])


@vehicle_loop
def sensors_record(t0_usec, dt_usec, X, F, coef, ST, OUT, NRM, CUR, cols, REC):
    """As sensors_run over REC.shape[0] steps, keeping OUT[:, cols] of each step in REC
    (steps, N, len(cols)): for analysis (Allan deviation, spectra) and tests."""
    for n in range(REC.shape[0]):
        t = t0_usec + n * dt_usec
        for i in range(X.shape[0]):
            CUR[i] = sensor_step(t, X[i], F[i], coef, ST[i], OUT[i], NRM[i], CUR[i])
            for j in range(cols.shape[0]):
                REC[n, i, j] = OUT[i, cols[j]]


# ---- the one-vehicle wrapper ---------------------------------------------------------------

class SensorReading(NamedTuple):
    """One IMU period's HIL_SENSOR content (our frames); mag and baro hold their last sample."""
    time_usec: int
    gyro: tuple[float, float, float]          # rad/s, body FLU
    accel: tuple[float, float, float]         # m/s^2, body FLU (specific force)
    mag: tuple[float, float, float]           # gauss, body FLU
    abs_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float
    fields_updated: int


class GpsFix(NamedTuple):
    """A fix as HIL_GPS carries it: time of validity, position, velocity, quality."""
    time_usec: int                            # time of validity (delivered latency later)
    lat_deg: float
    lon_deg: float
    alt_m: float                              # AMSL
    pos_enu: tuple[float, float, float]       # m from home
    vel_enu: tuple[float, float, float]       # m/s
    eph_m: float
    epv_m: float
    fix_type: int
    satellites: int


class Sensors:
    """One vehicle's sensors: the kernel above on a bank of one stream (same numbers as
    vehicle `vehicle` of a batch with the same seed). Pure: time and truth are passed in."""

    def __init__(self, params: SensorParams = REALISTIC, dt: float = 0.002, *, seed: int = 0,
                 vehicle: int = 0, home: Home | None = None, t0_usec: int = 0, block: int = 64):
        self.params = params
        self.home = home or Home()
        self.coef = coefficients(params, dt, self.home)
        self.bank = NormalBank(seed, 1, STREAM_SENSORS, MAX_NORMALS_PER_STEP * max(1, block),
                               first_vehicle=vehicle)
        self.st = np.zeros(NST)
        self.out = np.zeros(NOUT)
        self._fixes: list[GpsFix] = []
        self.bank.cur[0] = sensor_init(int(t0_usec), self.coef, self.st, self.bank.buf[0], self.bank.cur[0])

    def step(self, time_usec: int, x, specific_force_flu: Sequence[float]) -> SensorReading:
        """Sample at time_usec (µs) from the true state x (NX) and specific force (3, FLU)."""
        self.bank.ensure(MAX_NORMALS_PER_STEP)
        f = np.asarray(specific_force_flu, dtype=np.float64)
        cur = sensor_step(int(time_usec), np.asarray(x, dtype=np.float64), f, self.coef, self.st,
                          self.out, self.bank.buf[0], self.bank.cur[0])
        self.bank.cur[0] = cur
        o = self.out
        if o[O_GPS_DUE]:
            self._fixes.append(self._fix(o))
        v = o.tolist()
        return SensorReading(int(time_usec), tuple(v[O_GYRO:O_GYRO + 3]), tuple(v[O_ACC:O_ACC + 3]),
                             tuple(v[O_MAG:O_MAG + 3]), v[O_PRESS_HPA], v[O_PALT_M], v[O_TEMP_C],
                             int(v[O_FIELDS]))

    def due(self, time_usec: int) -> list[GpsFix]:
        """The fixes whose delivery time (validity + latency) is <= time_usec, oldest first,
        each returned once. Fixes are taken and delayed by `step`: call it up to time_usec."""
        latency = self.coef[C_GPS_LATENCY]
        ready = [f for f in self._fixes if f.time_usec + latency <= time_usec]
        self._fixes = self._fixes[len(ready):]
        return ready

    def _fix(self, o) -> GpsFix:
        v = o.tolist()
        pos, vel = tuple(v[O_GPS_POS:O_GPS_POS + 3]), tuple(v[O_GPS_VEL:O_GPS_VEL + 3])
        lat, lon, alt = self.home.to_global(*pos)
        p = self.params
        return GpsFix(int(v[O_GPS_T]), lat, lon, alt, pos, vel, p.gps_eph_m, p.gps_epv_m,
                      p.gps_fix_type, p.gps_satellites)
