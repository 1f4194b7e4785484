"""Sensor models: noise statistics (Allan deviation), rates and latency, fields_updated,
frames of the magnetometer and accelerometer, ISA barometer, determinism across paths."""
from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.core.state import NX, X_PSI, X_Z
from firmware_py.frames import Home
from sim_bridge.plant import sensors as S
from sim_bridge.plant.rng import STREAM_SENSORS, NormalBank, generator
from sim_bridge.plant.sensor_index import (C_ACC_PHI, C_ACC_WALK, FIELDS_ACCEL, FIELDS_BARO, FIELDS_GYRO, FIELDS_MAG,
                                           MAX_NORMALS_PER_STEP, NOUT, NST, O_ACC, O_FIELDS,
                                           O_GPS_POS, O_GYRO, O_MAG, O_PALT_M, O_PRESS_HPA,
                                           O_TEMP_C, ST_ACC_B, ST_ACC_T0, ST_GPS_B, ST_GYRO_B,
                                           ST_GYRO_T0)

DT = 0.002
DT_US = 2000
G = 9.80665


def overlapping_adev(rate: np.ndarray, dt: float, m: int) -> float:
    """Overlapping Allan deviation of a rate series at tau = m dt (IEEE Std 952 / 1554)."""
    theta = np.concatenate(([0.0], np.cumsum(rate) * dt))
    d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
    tau = m * dt
    return math.sqrt(np.mean(d * d) / (2.0 * tau * tau))


def record_stationary(params: S.SensorParams, seconds: float, n: int, seed: int = 11) -> np.ndarray:
    """Gyro and accel (steps, n, 6) of n vehicles at rest, level, for `seconds`."""
    steps = int(round(seconds / DT))
    coef = S.coefficients(params, DT)
    bank = NormalBank(seed, n, STREAM_SENSORS, MAX_NORMALS_PER_STEP * steps + 16)
    st, out = np.zeros((n, NST)), np.zeros((n, NOUT))
    S.sensors_init(0, coef, st, bank.buf, bank.cur)
    x = np.zeros((n, NX))
    f = np.tile([0.0, 0.0, G], (n, 1))
    cols = np.array([O_GYRO, O_GYRO + 1, O_GYRO + 2, O_ACC, O_ACC + 1, O_ACC + 2], dtype=np.int64)
    rec = np.empty((steps, n, 6))
    S.sensors_record(0, DT_US, x, f, coef, st, out, bank.buf, bank.cur, cols, rec)
    assert np.all(bank.cur > 0)
    return rec


def adev_mean(rec, group: slice, m: int) -> float:
    """Allan deviation at m steps, the Allan variance averaged over vehicles and axes."""
    avar = [overlapping_adev(rec[:, i, j], DT, m) ** 2
            for i in range(rec.shape[1]) for j in range(group.start, group.stop)]
    return math.sqrt(np.mean(avar))


def test_allan_deviation_at_1s_is_the_noise_density():
    """600 s at rest without bias walk: ADEV(1 s) = N (white noise), within 10 %."""
    p = S.REALISTIC.with_(gyro_bias_walk=0.0, accel_bias_walk=0.0)
    rec = record_stationary(p, 600.0, 1)
    m = int(round(1.0 / DT))
    for group, density in ((slice(0, 3), p.gyro_noise_density), (slice(3, 6), p.accel_noise_density)):
        for j in range(group.start, group.stop):
            assert overlapping_adev(rec[:, 0, j], DT, m) == pytest.approx(density, rel=0.10)


def test_allan_deviation_with_bias_walk_shows_rate_random_walk():
    """Realistic model (walk on, pure random walk for the check): ADEV^2 = N^2/tau + K^2 tau/3
    at 1 s within 10 %, and the long-tau branch rises as sqrt(tau) (slope +1/2)."""
    p = S.REALISTIC.with_(gyro_bias_tau_s=math.inf, accel_bias_tau_s=math.inf)
    rec = record_stationary(p, 600.0, 4)

    def model(n_density, k_walk, tau):
        return math.sqrt(n_density ** 2 / tau + k_walk ** 2 * tau / 3.0)

    for group, n_d, k_w in ((slice(0, 3), p.gyro_noise_density, p.gyro_bias_walk),
                            (slice(3, 6), p.accel_noise_density, p.accel_bias_walk)):
        a1 = adev_mean(rec, group, int(1.0 / DT))
        assert a1 == pytest.approx(model(n_d, k_w, 1.0), rel=0.10)
        a30, a100 = adev_mean(rec, group, int(30.0 / DT)), adev_mean(rec, group, int(100.0 / DT))
        assert a100 == pytest.approx(model(n_d, k_w, 100.0), rel=0.35)
        assert a100 > 1.4 * a30 > 1.4 * model(n_d, 0.0, 30.0)          # white noise alone falls
        slope = math.log(a100 / a30) / math.log(100.0 / 30.0)
        assert 0.25 < slope < 0.75


def test_realistic_defaults_gauss_markov_bias_stays_below_the_random_walk():
    """PX4's correlation times (1000 s, 300 s): the same ADEV at 1 s, no more than the pure
    random walk at 100 s (the turn-on bias is constant, it does not decay into a drift)."""
    p = S.REALISTIC
    rec = record_stationary(p, 600.0, 4)
    for group, n_d, k_w in ((slice(0, 3), p.gyro_noise_density, p.gyro_bias_walk),
                            (slice(3, 6), p.accel_noise_density, p.accel_bias_walk)):
        assert adev_mean(rec, group, int(1.0 / DT)) == pytest.approx(math.sqrt(n_d ** 2 + k_w ** 2 / 3), rel=0.10)
        assert adev_mean(rec, group, int(100.0 / DT)) < 1.3 * math.sqrt(n_d ** 2 / 100 + k_w ** 2 * 100 / 3)


def test_gauss_markov_bias_is_bounded_by_its_correlation_time():
    """With tau = 300 s the accel bias's stationary sigma is K sqrt(tau/2) (discrete exact)."""
    c = S.coefficients(S.REALISTIC, DT)
    phi, walk = c[C_ACC_PHI], c[C_ACC_WALK]
    p = S.REALISTIC
    assert walk / math.sqrt(1 - phi * phi) == pytest.approx(p.accel_bias_walk * math.sqrt(p.accel_bias_tau_s / 2),
                                                            rel=1e-9)


def test_turn_on_bias_statistics_over_many_seeds():
    n = 4000
    coef = S.coefficients(S.REALISTIC, DT)
    bank = NormalBank(3, n, STREAM_SENSORS, 16)
    st = np.zeros((n, NST))
    S.sensors_init(0, coef, st, bank.buf, bank.cur)
    gyro = st[:, ST_GYRO_T0:ST_GYRO_T0 + 3].ravel()
    acc = st[:, ST_ACC_T0:ST_ACC_T0 + 3].ravel()
    assert np.std(gyro) == pytest.approx(S.REALISTIC.gyro_turn_on_bias, rel=0.03)
    assert np.std(acc) == pytest.approx(S.REALISTIC.accel_turn_on_bias, rel=0.03)
    assert abs(np.mean(gyro)) < 4 * S.REALISTIC.gyro_turn_on_bias / math.sqrt(gyro.size)
    assert np.all(st[:, ST_GYRO_B:ST_GYRO_B + 3] == 0) and np.all(st[:, ST_ACC_B:ST_ACC_B + 3] == 0)
    gps = st[:, ST_GPS_B:ST_GPS_B + 3]
    assert np.std(gps[:, 0]) == pytest.approx(S.REALISTIC.gps_drift_h_m, rel=0.05)


def run(sensors: S.Sensors, seconds: float, x=None, f=(0.0, 0.0, G)):
    """(readings, [(delivery time, fix)]) of `seconds` of steps from t = 0."""
    x = np.zeros(NX) if x is None else x
    readings, fixes = [], []
    for k in range(int(round(seconds / DT))):
        t = k * DT_US
        readings.append(sensors.step(t, x, f))
        fixes += [(t, fix) for fix in sensors.due(t)]
    return readings, fixes


def test_rates_latency_and_fields_updated():
    readings, fixes = run(S.Sensors(S.REALISTIC, DT, seed=1), 2.0)
    fields = np.array([r.fields_updated for r in readings])
    assert np.all(fields & (FIELDS_ACCEL | FIELDS_GYRO) == 0x3F)                 # IMU every step
    assert np.sum(fields & FIELDS_MAG == FIELDS_MAG) == 200                       # 100 Hz
    assert np.sum(fields & FIELDS_BARO == FIELDS_BARO) == 100                     # 50 Hz
    assert np.all(np.flatnonzero(fields & FIELDS_MAG) % 5 == 0)                   # every 10 ms
    assert np.all(np.flatnonzero(fields & FIELDS_BARO) % 10 == 0)                 # every 20 ms
    assert fields[0] == 0x7 | 0x38 | 0x1C0 | 0x1A00 and fields[1] == 0x3F
    assert [f.time_usec for _, f in fixes] == [200_000 * k for k in range(10)]    # 5 Hz
    assert all(t - f.time_usec == 120_000 for t, f in fixes)                      # 120 ms late
    assert all(f.fix_type == 3 and f.satellites == 10 and f.eph_m == 1.0 for _, f in fixes)


def test_due_returns_each_fix_once_and_only_when_late_enough():
    s = S.Sensors(S.IDEAL, DT)
    x = np.zeros(NX)
    s.step(0, x, (0, 0, G))
    assert s.due(0) == [] and s.due(10**9) == []                     # taken, not yet delivered
    for k in range(1, 61):
        s.step(k * DT_US, x, (0, 0, G))
    got = s.due(120_000)
    assert [f.time_usec for f in got] == [0] and s.due(120_000) == []


def test_ideal_sensors_read_the_truth_in_body_flu():
    home = Home()
    s = S.Sensors(S.IDEAL, DT, home=home)
    x = np.zeros(NX)
    x[X_Z] = 12.0
    x[X_PSI] = math.pi / 2                    # facing north
    r = s.step(0, x, (0.0, 0.0, G))
    assert r.accel == (0.0, 0.0, G) and r.gyro == (0.0, 0.0, 0.0)
    field = S.earth_field_enu(S.IDEAL)        # east, north, up
    assert r.mag == pytest.approx((field[1], -field[0], field[2]), abs=1e-12)   # x north, y west
    assert r.mag[0] > 0.2 and r.mag[2] < -0.4
    alt = home.alt_m + 12.0
    assert r.abs_pressure_hpa == pytest.approx(S.isa_pressure_pa(alt) / 100, rel=1e-12)
    assert r.pressure_alt_m == pytest.approx(alt, abs=1e-6)
    assert r.temperature_c == pytest.approx(15.0 - 0.0065 * alt, abs=1e-9)
    assert S.isa_pressure_pa(0.0) == 101325.0 and S.isa_pressure_pa(11000) == pytest.approx(22632, rel=1e-3)


def test_gps_error_and_baro_noise_statistics():
    n = 3000
    coef = S.coefficients(S.REALISTIC, DT)
    bank = NormalBank(5, n, STREAM_SENSORS, 64)
    st, out = np.zeros((n, NST)), np.zeros((n, NOUT))
    S.sensors_init(0, coef, st, bank.buf, bank.cur)
    x, f = np.zeros((n, NX)), np.tile([0, 0, G], (n, 1))
    S.sensors_run(0, DT_US, 1, x, f, coef, st, out, bank.buf, bank.cur)
    baro = out[:, O_PRESS_HPA] * 100 - S.isa_pressure_pa(Home().alt_m)
    assert np.std(baro) == pytest.approx(1.0, rel=0.05)
    S.sensors_run(DT_US, DT_US, 60, x, f, coef, st, out, bank.buf, bank.cur)      # fix of t=0 due
    err = out[:, O_GPS_POS:O_GPS_POS + 3]
    p = S.REALISTIC
    horizontal = math.hypot(p.gps_noise_h_m, p.gps_drift_h_m)          # white and correlated
    vertical = math.hypot(p.gps_noise_v_m, p.gps_drift_v_m)
    assert np.std(err, axis=0) == pytest.approx([horizontal, horizontal, vertical], rel=0.05)
    assert horizontal < p.gps_eph_m and vertical < p.gps_epv_m             # reported conservatively


def moving_truth(k: int, rng) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=NX) * 0.3, rng.normal(size=3) + [0, 0, G]


def test_same_seed_same_noise_and_batch_equals_wrapper_bit_for_bit():
    n, vehicle, steps = 5, 3, 700
    rng = np.random.default_rng(0)
    truths = [moving_truth(k, rng) for k in range(steps)]
    a, b = S.Sensors(S.REALISTIC, DT, seed=7, vehicle=vehicle), S.Sensors(S.REALISTIC, DT, seed=7, vehicle=vehicle)
    other = S.Sensors(S.REALISTIC, DT, seed=8, vehicle=vehicle)
    coef = S.coefficients(S.REALISTIC, DT)
    bank = NormalBank(7, n, STREAM_SENSORS, MAX_NORMALS_PER_STEP * 50)
    st, out = np.zeros((n, NST)), np.zeros((n, NOUT))
    S.sensors_init(0, coef, st, bank.buf, bank.cur)
    fa, fb = [], []
    for k, (x, f) in enumerate(truths):
        ra, rb, ro = a.step(k * DT_US, x, f), b.step(k * DT_US, x, f), other.step(k * DT_US, x, f)
        assert ra == rb and ra.gyro != ro.gyro
        bank.ensure(MAX_NORMALS_PER_STEP)
        S.sensors_run(k * DT_US, DT_US, 1, np.tile(x, (n, 1)), np.tile(f, (n, 1)), coef, st, out,
                      bank.buf, bank.cur)
        o = out[vehicle]
        assert np.array_equal(ra.gyro + ra.accel + ra.mag,
                              tuple(o[O_GYRO:O_GYRO + 3]) + tuple(o[O_ACC:O_ACC + 3]) + tuple(o[O_MAG:O_MAG + 3]))
        assert (ra.abs_pressure_hpa, ra.pressure_alt_m, ra.temperature_c, ra.fields_updated) == \
            (o[O_PRESS_HPA], o[O_PALT_M], o[O_TEMP_C], int(o[O_FIELDS]))
        fa += a.due(k * DT_US)
        fb += b.due(k * DT_US)
    assert np.array_equal(a.st, st[vehicle]) and fa == fb and len(fa) == 7


def test_streams_do_not_depend_on_block_sizes():
    g1, g2 = generator(9, 2, STREAM_SENSORS), generator(9, 2, STREAM_SENSORS)
    whole = g1.standard_normal(1000)
    parts = np.concatenate([g2.standard_normal(k) for k in (1, 28, 300, 671)])
    assert np.array_equal(whole, parts)
    bank = NormalBank(9, 3, STREAM_SENSORS, 40, first_vehicle=0)
    seen = []
    for _ in range(30):
        bank.ensure(28)
        seen.extend(bank.buf[2, bank.cur[2]:bank.cur[2] + 13])
        bank.cur[2] += 13
    assert np.array_equal(np.array(seen), whole[:390])


@pytest.mark.parametrize("field, value", [
    ("gyro_noise_density", -1.0), ("accel_bias_walk", math.nan), ("mag_rate_hz", 0.0),
    ("gps_latency_s", 0.7), ("gps_fix_type", 9), ("gps_satellites", 2.5),
    ("mag_inclination_deg", 95.0), ("baro_noise_pa", math.inf), ("gyro_bias_tau_s", -3.0)])
def test_bad_parameters_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        S.SensorParams(**{field: value})


def test_ideal_preset_has_no_noise_and_bad_dt_is_refused():
    p = S.IDEAL
    assert p.gyro_noise_density == 0 and p.gps_drift_h_m == 0 and p.accel_turn_on_bias == 0
    assert p.gps_rate_hz == 5.0 and p.mag_strength_gauss > 0
    with pytest.raises(ValueError, match="dt"):
        S.coefficients(p, 0.0)


def test_the_gyro_reads_the_mean_rate_of_the_attitude_change():
    """An integrating IMU: the gyro sample is Log(R_prev^T R) / dt, not the state's rates
    (they are garbage here, 9 rad/s, read only at the first sample); a step of the attitude no
    rate shows (the ground levelling a body) is read as its rotation over the period."""
    from scipy.spatial.transform import Rotation
    from firmware_py.core.state import X_P, X_PHI, X_Q, X_R, X_THETA
    s = S.Sensors(S.IDEAL, DT)
    w = np.array([0.3, -0.5, 0.8])
    r = Rotation.from_euler("ZYX", [0.4, 0.1, -0.2])

    def sample(k, rot):
        x = np.zeros(NX)
        x[X_PSI], x[X_THETA], x[X_PHI] = rot.as_euler("ZYX")
        x[X_P] = x[X_Q] = x[X_R] = 9.0
        return np.array(s.step(k * DT_US, x, (0.0, 0.0, G)).gyro)

    assert np.allclose(sample(0, r), 9.0)
    for k in range(1, 5):
        r = r * Rotation.from_rotvec(w * DT)
        np.testing.assert_allclose(sample(k, r), w, atol=1e-9)
    step = Rotation.from_rotvec([0.0, 0.04, 0.0])          # 0.04 rad in one period
    np.testing.assert_allclose(sample(5, r * step), (0.0, 0.04 / DT, 0.0), atol=1e-9)
