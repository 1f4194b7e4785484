"""Cost of the state estimator (firmware_py/core/estimator.py) per IMU update, on one core.

Times the compiled kernels inside a compiled loop (no Python in between), as the flight core
and the batch simulator call them: predict alone, predict + a GPS fix every period (the worst
period), and a realistic mix (GPS 5 Hz, baro 50 Hz, magnetometer 100 Hz at 500 Hz IMU); then
the per-call cost of the Python wrapper `Estimator`.

    python benchmarks/bench_estimator.py
"""
from __future__ import annotations

import time

import numpy as np
from numba import njit

from firmware_py.core.estimator import (GRAVITY, EkfState, Estimator, ekf_fuse_baro, ekf_fuse_gps, ekf_fuse_mag,
                                        ekf_init_state, ekf_predict, ekf_scratch)
from firmware_py.core.estimator_config import EstimatorConfig

STEPS = 200_000
DT = 0.002


@njit(cache=False, error_model="numpy")
def _loop(es, ecp, steps, gps_every, baro_every, mag_every, seed):
    np.random.seed(seed)
    scr = ekf_scratch()
    gyro = np.zeros(3)
    accel = np.zeros(3)
    pos = np.zeros(3)
    vel = np.zeros(3)
    mag = np.array([0.0, 0.21, -0.43])
    ekf_init_state(0, es, ecp, 0.0, np.array([1.0, 0.0, 0.0, 0.0]), pos, vel)
    for k in range(1, steps + 1):
        t = k * 0.002
        for j in range(3):
            gyro[j] = 0.0076 * np.random.standard_normal()
            accel[j] = 0.09 * np.random.standard_normal()
            pos[j] = np.random.standard_normal()
            vel[j] = 0.1 * np.random.standard_normal()
        accel[2] += 9.80665
        ekf_predict(0, es, ecp, t, gyro, accel, scr)
        if gps_every > 0 and k % gps_every == 0:
            ekf_fuse_gps(0, es, ecp, t, pos, vel, 1.0, 1.0, 0.1, scr)
        if baro_every > 0 and k % baro_every == 0:
            ekf_fuse_baro(0, es, ecp, t, 100.0 + 0.08 * np.random.standard_normal(), scr)
        if mag_every > 0 and k % mag_every == 0:
            ekf_fuse_mag(0, es, ecp, t, mag, scr)


def per_update_us(gps_every: int, baro_every: int, mag_every: int) -> float:
    ecp = EstimatorConfig().vector()
    es = tuple(EkfState.new(1))
    _loop(es, ecp, 1000, gps_every, baro_every, mag_every, 0)          # compile
    best = np.inf
    for _ in range(3):
        es = tuple(EkfState.new(1))
        t0 = time.perf_counter()
        _loop(es, ecp, STEPS, gps_every, baro_every, mag_every, 1)
        best = min(best, time.perf_counter() - t0)
    return best / STEPS * 1e6


def wrapper_us() -> float:
    est = Estimator()
    est.initialize(0.0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    gyro, accel = np.zeros(3), np.array([0.0, 0.0, GRAVITY])
    n = 50_000
    t0 = time.perf_counter()
    for k in range(1, n + 1):
        est.predict(k * DT, gyro, accel)
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    rows = [("predict only", 0, 0, 0), ("predict + GPS fix every update", 1, 0, 0),
            ("predict + baro every update", 0, 1, 0), ("predict + magnetometer every update", 0, 0, 1),
            ("500 Hz mix: GPS 5 Hz, baro 50 Hz, mag 100 Hz", 100, 10, 5)]
    for name, g, b, m in rows:
        print(f"{name:48s} {per_update_us(g, b, m):6.2f} µs per IMU update (compiled loop)")
    print(f"{'Estimator.predict from Python':48s} {wrapper_us():6.2f} µs per call (dispatch included)")


if __name__ == "__main__":
    main()
