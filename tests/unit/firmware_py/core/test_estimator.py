"""The state estimator (firmware_py/core/estimator.py) against a synthetic truth.

The truth is analytic: a position p(t) and a yaw ψ(t) (hover, a circle at 2 m/s facing along
the track, a yaw spin); the attitude is the coordinated one (body z along the specific force
p̈ + g, then ψ); the IMU sample at t_k is the exact mean over [t_{k-1}, t_k] (gyro: the rotation
vector of R_{k-1}^T R_k over dt; accel: R_{k-1}^T (Δv/dt + g)), plus seeded noise and bias random
walks at PX4 Gazebo's densities and constant biases. GPS at 5 Hz describes the truth 120 ms
before it arrives, 1 m (0.1 m/s) white noise; baro at 50 Hz with an offset; magnetometer at
100 Hz.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from firmware_py.core import estimator_state as es
from firmware_py.core.estimator import (GRAVITY, reason_text, NEW_BARO, NEW_GPS, NEW_MAG, NGPS, NIMU, NNEW, EkfState,
                                        Estimator, ekf_batch_step)
from firmware_py.core.estimator_config import (GAZEBO_ACC_B_NOISE, GAZEBO_ACC_NOISE, GAZEBO_GYR_B_NOISE,
                                               GAZEBO_GYR_NOISE, EstimatorConfig)
from firmware_py.core.state import NX, X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z

DT = 0.002                                  # IMU at 500 Hz
GPS_EVERY, BARO_EVERY, MAG_EVERY = 100, 10, 5
GPS_DELAY = 0.12
DECL = EstimatorConfig().mag_decl            # the default home's declination (east of north)
FIELD_ENU = np.array([0.21 * math.sin(DECL), 0.21 * math.cos(DECL), -0.43])   # Gauss
BARO_OFFSET = 487.3                         # m: the baro reads an altitude above sea level


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def log_so3(R):
    """The rotation vector of R."""
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    angle = math.acos(cos)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w * (0.5 if angle < 1e-9 else angle / (2.0 * math.sin(angle)))


def quat_of(R):
    """(w, x, y, z) of a rotation matrix."""
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    return np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])


def rot_of(q):
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def motion(kind: str, t: np.ndarray):
    """Position, velocity, acceleration (ENU) and yaw of an analytic flight at times t."""
    n = len(t)
    p, v, a = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    p[:, 2] = 10.0
    yaw = np.zeros(n)
    if kind == "circle":                    # r = 5 m at 2 m/s, facing along the track
        r, w = 5.0, 0.4
        p[:, 0], p[:, 1] = r * np.cos(w * t), r * np.sin(w * t)
        v[:, 0], v[:, 1] = -r * w * np.sin(w * t), r * w * np.cos(w * t)
        a[:, 0], a[:, 1] = -r * w * w * np.cos(w * t), -r * w * w * np.sin(w * t)
        yaw = w * t + np.pi / 2
    elif kind == "spin":                    # hover turning at 1 rad/s
        yaw = 1.0 * t
    elif kind == "hover":
        yaw = np.full(n, 0.3)
    return p, v, a, yaw


def attitude(acc, yaw):
    """The coordinated attitude: body z along the specific force, yaw ψ (R = Rz Ry Rx)."""
    f = acc + np.array([0.0, 0.0, GRAVITY])
    u = rot_z(-yaw) @ (f / np.linalg.norm(f))
    phi, theta = -math.asin(u[1]), math.atan2(u[0], u[2])
    return rot_z(yaw) @ rot_y(theta) @ rot_x(phi)


@dataclass
class Flight:
    """Truth and sensor samples, one row per IMU period k (time k·DT)."""
    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    R: np.ndarray                 # (K, 3, 3)
    gyro: np.ndarray
    accel: np.ndarray
    gps: np.ndarray               # (K, NGPS) rows used where k % GPS_EVERY == 0
    baro: np.ndarray
    mag: np.ndarray
    bg: np.ndarray                # true biases, (K, 3)
    ba: np.ndarray
    gps_on: np.ndarray = field(default=None)

    def new(self, k: int) -> tuple[bool, bool, bool]:
        return bool(self.gps_on[k]), k % BARO_EVERY == 0, k % MAG_EVERY == 0


def fly(kind: str, duration: float, seed: int = 1, noise: bool = True, gyro_bias=(0.0, 0.0, 0.0),
        accel_bias=(0.0, 0.0, 0.0), gps_delay: float = GPS_DELAY, pad_tilt_deg: float = 0.0) -> Flight:
    """pad_tilt_deg: the whole flight tilted by this much about world x (a hover: a vehicle at
    rest on a sloping pad)."""
    rng = np.random.default_rng(seed)
    k_n = int(round(duration / DT)) + 1
    t = np.arange(k_n) * DT
    p, v, a, yaw = motion(kind, t)
    pad = rot_x(math.radians(pad_tilt_deg))
    R = np.array([pad @ attitude(a[k], yaw[k]) for k in range(k_n)])
    gyro, accel = np.zeros((k_n, 3)), np.zeros((k_n, 3))
    for k in range(1, k_n):
        gyro[k] = log_so3(R[k - 1].T @ R[k]) / DT
        accel[k] = R[k - 1].T @ ((v[k] - v[k - 1]) / DT + np.array([0.0, 0.0, GRAVITY]))
    gyro[0], accel[0] = gyro[1], accel[1]
    s = 1.0 if noise else 0.0
    bg = np.asarray(gyro_bias) + s * np.cumsum(rng.normal(0, GAZEBO_GYR_B_NOISE * math.sqrt(DT), (k_n, 3)), axis=0)
    ba = np.asarray(accel_bias) + s * np.cumsum(rng.normal(0, GAZEBO_ACC_B_NOISE * math.sqrt(DT), (k_n, 3)), axis=0)
    gyro = gyro + bg + s * rng.normal(0, GAZEBO_GYR_NOISE / math.sqrt(DT), (k_n, 3))
    accel = accel + ba + s * rng.normal(0, GAZEBO_ACC_NOISE / math.sqrt(DT), (k_n, 3))
    lag = int(round(gps_delay / DT))
    gps = np.zeros((k_n, NGPS))
    src = np.maximum(np.arange(k_n) - lag, 0)
    gps[:, 0:3] = p[src] + s * rng.normal(0, 1.0, (k_n, 3))
    gps[:, 3:6] = v[src] + s * rng.normal(0, 0.1, (k_n, 3))
    gps[:, 6:9] = (1.0, 1.0, 0.1)
    baro = p[:, 2] + BARO_OFFSET + s * rng.normal(0, 0.08, k_n)
    mag = np.einsum("kji,j->ki", R, FIELD_ENU) + s * rng.normal(0, 0.005, (k_n, 3))
    gps_on = (np.arange(k_n) % GPS_EVERY == 0) & (t >= gps_delay)
    return Flight(t, p, v, R, gyro, accel, gps, baro, mag, bg, ba, gps_on)


def run(flight: Flight, est: Estimator, k0: int = 0, k1: int | None = None, log=None) -> None:
    """Feed the flight's samples k0..k1-1 to est; log (if given) gets (k, x, q) each period."""
    k1 = len(flight.t) if k1 is None else k1
    for k in range(k0, k1):
        tk = flight.t[k]
        est.predict(tk, flight.gyro[k], flight.accel[k])
        gps_new, baro_new, mag_new = flight.new(k)
        if mag_new:                                   # the autopilot's order (estimation.py)
            est.fuse_mag(tk, flight.mag[k])
        if baro_new:
            est.fuse_baro(tk, flight.baro[k])
        if gps_new:
            g = flight.gps[k]
            est.fuse_gps(tk, g[0:3], g[3:6], g[6], g[7], g[8])
        if log is not None:
            log.append((k, est.x(), est.quaternion))


def errors(flight: Flight, log, t_from: float) -> dict[str, float]:
    """RMS errors over the logged periods from t_from: attitude (°), horizontal velocity (m/s),
    position (m, 3D and horizontal)."""
    att, vel, pos, hpos = [], [], [], []
    for k, x, q in log:
        if flight.t[k] < t_from:
            continue
        att.append(np.degrees(np.linalg.norm(log_so3(rot_of(q) @ flight.R[k].T))))
        vel.append(np.hypot(x[X_VX] - flight.v[k, 0], x[X_VY] - flight.v[k, 1]))
        d = np.array([x[X_X], x[X_Y], x[X_Z]]) - flight.p[k]
        pos.append(np.linalg.norm(d))
        hpos.append(np.linalg.norm(d[:2]))
    rms = lambda e: float(np.sqrt(np.mean(np.square(e))))
    return {"att_deg": rms(att), "vel_h": rms(vel), "pos": rms(pos), "pos_h": rms(hpos)}


def started(flight: Flight, config: EstimatorConfig | None = None, att_err_deg: float = 10.0,
            pos_err: float = 1.0) -> Estimator:
    """An estimator started at the flight's first period from an attitude error about a tilted
    axis and a position error."""
    est = Estimator(config)
    axis = np.array([1.0, -1.0, 0.5]) / 1.5
    R0 = rot_of(np.r_[math.cos(math.radians(att_err_deg) / 2), math.sin(math.radians(att_err_deg) / 2) * axis]) \
        @ flight.R[0]
    est.initialize(flight.t[0], quat_of(R0), flight.p[0] + np.array([pos_err, 0.0, 0.0]), flight.v[0])
    return est


CIRCLE_BIASES = {"gyro_bias": (0.01, -0.01, 0.01), "accel_bias": (0.2, -0.2, 0.2)}
CONVERGED_AFTER = 20.0                      # s: the accuracy is measured from here on


@pytest.fixture(scope="module")
def circle():
    return fly("circle", 60.0, **CIRCLE_BIASES)


def flown(flight: Flight, config: EstimatorConfig | None = None) -> tuple[Estimator, list]:
    est = started(flight, config)
    log: list = []
    run(flight, est, 1, None, log)
    return est, log


@pytest.fixture(scope="module")
def circle_flown(circle):
    return flown(circle)


def test_circle_converges_from_10_degrees_and_1_m(circle, circle_flown):
    # measured (seed 1): attitude 0.15°, horizontal velocity 0.066 m/s, position 0.26 m (3D)
    est, log = circle_flown
    e = errors(circle, log, CONVERGED_AFTER)
    print("circle errors after convergence:", e)
    assert e["att_deg"] <= 0.5 and e["vel_h"] <= 0.1 and e["pos"] <= 0.3
    assert est.converged() == (True, "")
    assert est.counters()["rejected_gps_pos"] == 0 and est.counters()["rejected_mag"] == 0


def test_biases_are_recovered(circle, circle_flown):
    # measured: gyro within 3e-4 rad/s, accel within 0.011 m/s² of the truth (0.01 rad/s, 0.2 m/s²)
    est, _ = circle_flown
    gyro_err = np.abs(est.gyro_bias - circle.bg[-1])
    accel_err = np.abs(est.accel_bias - circle.ba[-1])
    print("bias errors:", gyro_err, accel_err)
    assert gyro_err.max() <= 0.002 and accel_err.max() <= 0.05


def test_the_delayed_horizon_beats_fusing_the_old_fix_as_current(circle, circle_flown):
    # measured: position 0.26 m (latency handled) against 0.34 m (the 120 ms-old fix as current)
    _, log = circle_flown
    _, log_as_current = flown(circle, EstimatorConfig(gps_delay_s=0.0))
    handled, as_current = errors(circle, log, CONVERGED_AFTER), errors(circle, log_as_current, CONVERGED_AFTER)
    print("delay handled:", handled, "fused as current:", as_current)
    assert handled["pos"] < 0.8 * as_current["pos"] and handled["vel_h"] < as_current["vel_h"]


def self_aligned(flight: Flight, config: EstimatorConfig | None = None, n_imu: int = 10) -> Estimator:
    """An estimator given the first n_imu IMU samples at rest: the next magnetometer sample
    aligns it from their mean (run from n_imu on). The flights start in the air, so GPS gives
    the height (EKF_GPS_HGT 1) unless the config says otherwise."""
    est = Estimator(config or EstimatorConfig(gps_hgt=1.0))
    for k in range(n_imu):
        assert est.predict(flight.t[k], flight.gyro[k], flight.accel[k]) == 0
    return est


@pytest.mark.parametrize("kind", ["hover", "spin"])
def test_hover_and_yaw_spin_from_their_own_alignment(kind):
    # In hover a tilt error and a horizontal accel bias are one unobservable direction (the
    # filter's own tilt std stays ~1°, bounded by EKF_ABIAS_INIT): it starts from its own
    # alignment, as the vehicle does, and the bounds are looser than on the circle.
    # measured: hover 0.69°, 0.056 m/s, 0.23 m; spin 0.10°, 0.058 m/s, 0.25 m
    flight = fly(kind, 30.0, seed=4)
    est = self_aligned(flight)
    log: list = []
    run(flight, est, 10, None, log)
    e = errors(flight, log, CONVERGED_AFTER)
    print(kind, e)
    assert e["att_deg"] <= 1.0 and e["vel_h"] <= 0.1 and e["pos"] <= 0.4
    assert est.converged() == (True, "")


def test_alignment_from_the_first_samples_and_the_convergence_check():
    flight = fly("hover", 30.0, seed=5)
    est = Estimator(EstimatorConfig(gps_hgt=1.0))                       # the hover starts in the air
    assert est.converged() == (False, "not aligned (no accelerometer and magnetometer sample yet)")
    assert est.faults & es.F_NOT_ALIGNED
    for k in range(6):                                                  # kept for the alignment
        assert est.predict(flight.t[k], flight.gyro[k], flight.accel[k]) == 0
    assert not est.aligned and est.fuse_mag(flight.t[5], flight.mag[5]) == es.DID_RESET and est.aligned
    x = est.x()
    true_angles = (0.0, 0.0, 0.3)
    assert np.allclose([x[X_PHI], x[X_THETA], x[X_PSI]], true_angles, atol=math.radians(2.0))
    ok, why = est.converged()
    assert not ok and "GPS not fused long enough" in why
    log: list = []
    run(flight, est, 6, None, log)
    assert est.counters()["gps_resets"] == 1                             # the first fix
    assert est.converged() == (True, "")
    e = errors(flight, log, CONVERGED_AFTER)
    # measured (seed 5): attitude 1.6°, horizontal position 0.50 m: at rest the tilt / accel
    # bias direction is unobservable and this seed settles 1.6° off (seed 4: 0.7°, 0.22 m).
    print("self-aligned hover:", e)
    assert e["att_deg"] <= 2.0 and e["pos_h"] <= 0.6


def rested_and_levelled(flight: Flight, level: bool) -> tuple[Estimator, list]:
    """A self-aligned estimator at rest through the flight; if `level`, the level calibration
    when it first converges (checked at each GPS fix), as the autopilot does on the ground."""
    est = self_aligned(flight)
    log: list = []
    k, k_n = 10, len(flight.t)
    while k < k_n:
        k_next = min(k_n, (k // GPS_EVERY + 1) * GPS_EVERY + 1)
        run(flight, est, k, k_next, log)
        k = k_next
        if level and est.levelled == 0 and est.converged()[0]:
            assert est.level() in (es.DID_POS, 0)
    return est, log


def test_the_level_calibration_separates_the_accel_bias_from_the_tilt():
    # At rest a horizontal accel bias b is a tilt of b/g to every sensor; roll and pitch fused
    # as zero once (EKF_LEVEL_STD 0.005 rad) put it in the bias. measured (seed 4, 30 s, from
    # 10 s): attitude 4.3° -> 0.84° (the bias walk after, 0.03 m/s² on x, is again unseen);
    # bias error x, y (0.31, 0.22) -> (0.07, 0.01) m/s²
    flight = fly("hover", 30.0, seed=4, accel_bias=(0.2, -0.2, 0.1))
    plain, plain_log = rested_and_levelled(flight, False)
    cal, cal_log = rested_and_levelled(flight, True)
    e_plain, e_cal = errors(flight, plain_log, 10.0), errors(flight, cal_log, 10.0)
    print("hover without / with the level calibration:", e_plain, e_cal, cal.accel_bias, flight.ba[-1])
    assert plain.levelled == 0 and cal.levelled == 1
    assert e_plain["att_deg"] >= 2.0 and e_cal["att_deg"] <= 0.3 * e_plain["att_deg"]
    off = lambda e: np.abs(e.accel_bias[:2] - flight.ba[-1, :2])
    assert np.all(off(cal) <= 0.5 * off(plain)) and off(cal).max() <= 0.1
    assert cal.converged() == (True, "")


@pytest.mark.parametrize("pad_deg, taken", [(1.0, True), (5.0, False)])
def test_the_level_calibration_is_as_good_as_the_pad_and_refuses_a_slope(pad_deg, taken):
    # No accel bias, the pad tilted: 1° is within the gate and is taken as level (the tilt
    # error becomes the pad's, ~1°); 5° fails it (3 stds of the ~1.1° the filter allows at
    # rest) and nothing is fused. measured: 1°: 1.10°; 5°: refused, 0.41° (what it is without)
    flight = fly("hover", 20.0, seed=4, pad_tilt_deg=pad_deg)
    est, log = rested_and_levelled(flight, True)
    e = errors(flight, log, 12.0)
    print(pad_deg, est.levelled, e)
    if taken:
        assert est.levelled == 1 and 0.7 * pad_deg <= e["att_deg"] <= 1.3 * pad_deg
    else:
        assert est.levelled == -1 and e["att_deg"] <= 0.6


def state_of(est: Estimator) -> np.ndarray:
    return np.concatenate([a.ravel() for a in est.state[:3]])


def twins(flight: Flight, k_end: int) -> tuple[Estimator, Estimator]:
    a, b = started(flight), started(flight)
    run(flight, a, 1, k_end)
    run(flight, b, 1, k_end)
    return a, b


def test_nan_inf_absurd_and_backwards_samples_are_ignored_and_counted(circle):
    k = 5000                                         # 10 s in, a period with GPS, baro and mag
    est, twin = twins(circle, k)
    t = circle.t[k - 1]
    g = circle.gps[k - 100]
    nan3, inf3 = np.full(3, np.nan), np.array([np.inf, 0.0, 0.0])
    assert est.predict(t + 0.001, nan3, circle.accel[k]) == es.IGNORED_BAD
    assert est.predict(t + 0.001, circle.gyro[k], [0.0, 0.0, 1e4]) == es.IGNORED_BAD
    assert est.predict(t - 0.5, circle.gyro[k], circle.accel[k]) == es.IGNORED_BACKWARDS
    assert est.fuse_gps(t, inf3, g[3:6], 1.0, 1.0, 0.1) == es.IGNORED_BAD
    assert est.fuse_gps(t, g[0:3], g[3:6], np.nan, 1.0, 0.1) == es.IGNORED_BAD
    assert est.fuse_gps(t - 1.0, g[0:3], g[3:6], 1.0, 1.0, 0.1) == es.IGNORED_BACKWARDS
    assert est.fuse_baro(t, np.nan) == es.IGNORED_BAD and est.fuse_baro(t - 1.0, 490.0) == es.IGNORED_BACKWARDS
    assert est.fuse_mag(t, nan3) == es.IGNORED_BAD and est.fuse_mag(t, [0.0, 0.0, 50.0]) == es.IGNORED_BAD
    assert est.fuse_mag(t - 1.0, circle.mag[k]) == es.IGNORED_BACKWARDS
    np.testing.assert_array_equal(state_of(est), state_of(twin))          # untouched, to the bit
    c = est.counters()
    assert (c["bad_imu"], c["backwards_imu"], c["bad_gps"], c["backwards_gps"]) == (2, 1, 2, 1)
    assert (c["bad_baro"], c["backwards_baro"], c["bad_mag"], c["backwards_mag"]) == (1, 1, 2, 1)
    assert est.faults & es.F_TIME_BACKWARDS and est.faults & es.F_BAD_IMU
    assert est.estimator_status()["flags"] & es.EST_ACCEL_ERROR
    run(circle, est, k, k + 1000)
    run(circle, twin, k, k + 1000)
    np.testing.assert_array_equal(state_of(est), state_of(twin))
    assert not est.faults & (es.F_BAD_IMU | es.F_BAD_INPUT | es.F_TIME_BACKWARDS)


@pytest.mark.parametrize("outlier", ["position 100 m", "velocity 50 m/s"])
def test_gps_outliers_fail_their_gate(circle, outlier):
    k = 10000                                        # a GPS period, 20 s in
    est, twin = twins(circle, k)
    twin.predict(circle.t[k], circle.gyro[k], circle.accel[k])       # the twin gets no fix at all
    twin.fuse_baro(circle.t[k], circle.baro[k])
    twin.fuse_mag(circle.t[k], circle.mag[k])
    est.predict(circle.t[k], circle.gyro[k], circle.accel[k])
    g = circle.gps[k].copy()
    g[0 if outlier.startswith("position") else 3] += 100.0 if outlier.startswith("position") else 50.0
    code = est.fuse_gps(circle.t[k], g[0:3], g[3:6], g[6], g[7], g[8])
    est.fuse_baro(circle.t[k], circle.baro[k])
    est.fuse_mag(circle.t[k], circle.mag[k])
    rejected = "rejected_gps_pos" if outlier.startswith("position") else "rejected_gps_vel"
    assert est.counters()[rejected] == 1 and code >= 0
    ratios = est.estimator_status()
    assert (ratios["pos_horiz_ratio"] if outlier.startswith("position") else ratios["vel_ratio"]) > 100.0
    assert est.estimator_status()["flags"] & es.EST_GPS_GLITCH
    # Against a twin that got no fix at all the state moved only by the fix's other, good half
    # (a normal fusion: centimetres, a few cm/s), never by the 100 m or the 50 m/s.
    x, x_twin = est.x(), twin.x()
    assert np.abs(x[[X_X, X_Y, X_Z]] - x_twin[[X_X, X_Y, X_Z]]).max() < 0.3
    assert np.abs(x[[X_VX, X_VY, X_VZ]] - x_twin[[X_VX, X_VY, X_VZ]]).max() < 0.1


def test_a_10_s_gps_outage_coasts_on_the_imu_and_recovers(circle):
    flight = fly("circle", 60.0, seed=1, **CIRCLE_BIASES)
    t_out, t_back = 30.0, 40.0
    flight.gps_on[(flight.t >= t_out) & (flight.t < t_back)] = False
    est = started(flight)
    k_out, k_back = int(t_out / DT), int(t_back / DT)
    run(flight, est, 1, k_out)
    var_h = []
    flags_at = {}
    for k0 in range(k_out, k_back, 500):             # 1 s at a time
        run(flight, est, k0, k0 + 500)
        var_h.append(est.covariance_diagonal[es.E_PX] + est.covariance_diagonal[es.E_PY])
        flags_at[round(flight.t[k0 + 499])] = est.faults
    assert all(b > a for a, b in zip(var_h, var_h[1:]))          # growing horizontal variance
    assert flags_at[31] & es.F_DEAD_RECKONING and not flags_at[31] & es.F_AIDING_TIMEOUT
    assert flags_at[36] & es.F_AIDING_TIMEOUT                     # > EKF_NOAID_TOUT = 5 s
    assert est.converged()[1].endswith("no GPS fused for EKF_NOAID_TOUT")
    assert not est.estimator_status()["flags"] & es.EST_POS_HORIZ_ABS
    drift = np.hypot(*(est.x()[[X_X, X_Y]] - flight.p[k_back - 1, :2]))
    log: list = []
    run(flight, est, k_back, len(flight.t), log)
    after = errors(flight, [row for row in log if flight.t[row[0]] >= t_back + 5.0], 0.0)
    print(f"outage: drift {drift:.2f} m after 10 s, horizontal variance {var_h[0]:.3f} -> {var_h[-1]:.3f} m², "
          f"errors 5 s after the return {after}")
    assert not est.faults & (es.F_AIDING_TIMEOUT | es.F_DEAD_RECKONING)
    assert after["pos"] <= 0.5 and after["vel_h"] <= 0.15
    assert est.converged() == (True, "")


def test_estimator_status_has_the_mavlink_fields(circle_flown):
    from pymavlink.dialects.v20 import common
    est, _ = circle_flown
    status = est.estimator_status()
    assert set(status) == set(common.MAVLink_estimator_status_message.fieldnames) - {"time_usec"}
    good = es.EST_ATTITUDE | es.EST_VELOCITY_HORIZ | es.EST_VELOCITY_VERT | es.EST_POS_HORIZ_REL | \
        es.EST_POS_HORIZ_ABS | es.EST_POS_VERT_ABS
    assert status["flags"] & good == good and not status["flags"] & es.EST_CONST_POS_MODE
    assert 0.0 < status["pos_horiz_accuracy"] < 1.0 and status["hagl_ratio"] == status["tas_ratio"] == 0.0
    assert all(status[k] < 1.0 for k in ("vel_ratio", "pos_horiz_ratio", "pos_vert_ratio", "mag_ratio"))


def test_the_batch_kernel_is_the_single_vehicle_wrapper():
    flights = [fly(kind, 4.0, seed=s) for s, kind in enumerate(("circle", "spin", "hover"))]
    configs = [EstimatorConfig(), EstimatorConfig(gps_delay_s=0.05, gps_hgt=1.0), EstimatorConfig(head_noise=0.1)]
    singles = []
    for f, c in zip(flights, configs):
        est = Estimator(c)
        run(f, est)                                  # aligns itself from the first samples
        singles.append(est)
    n = len(flights)
    state = EkfState.new(n)
    arrays = tuple(state)
    ecp = np.array([c.vector() for c in configs])
    X = np.empty((n, NX))
    for k in range(len(flights[0].t)):
        imu = np.array([np.r_[f.gyro[k], f.accel[k]] for f in flights])
        new = np.array([f.new(k) for f in flights])
        ekf_batch_step(arrays, ecp, flights[0].t[k], imu, np.array([f.gps[k] for f in flights]),
                       np.array([f.baro[k] for f in flights]), np.array([f.mag[k] for f in flights]), new, X)
    for i, est in enumerate(singles):
        np.testing.assert_allclose(X[i], est.x(), rtol=0, atol=1e-12)
        for a, b in zip(state, est.state):
            np.testing.assert_allclose(a[i], b[0], rtol=0, atol=1e-12)


def test_one_call_step_is_the_separate_calls():
    """Estimator.step (what the autopilot calls each period) = predict and fusions one by one."""
    f = fly("circle", 4.0, seed=3)
    one, many = Estimator(), Estimator()
    run(f, many)
    for k in range(len(f.t)):
        gps_new, baro_new, mag_new = f.new(k)
        g = f.gps[k]
        one.step(f.t[k], f.gyro[k], f.accel[k], f.mag[k] if mag_new else None, f.baro[k] if baro_new else None,
                 (g[0:3], g[3:6], g[6], g[7], g[8]) if gps_new else None)
    np.testing.assert_array_equal(one.last_x, many.x())
    assert one.converged() == many.converged() == (one.why == 0, reason_text(one.why))
    for a, b in zip(one.state, many.state):
        np.testing.assert_array_equal(a, b)
