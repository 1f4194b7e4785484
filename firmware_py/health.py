"""SYS_STATUS's sensor bits when the autopilot flies on its sensors: what it knows, as bits.

A pure function of `HealthInputs` (times on the estimator's clock, the EKF's fault word and test
ratios, the pre-arm verdict) to the present / enabled / health bitmasks of MAV_SYS_STATUS_SENSOR
_3D_GYRO, _3D_ACCEL, _3D_MAG, _ABSOLUTE_PRESSURE, _GPS, MAV_SYS_STATUS_AHRS and
MAV_SYS_STATUS_PREARM_CHECK. The vehicle fills the inputs (`Vehicle.health_inputs`), the
telemetry sends the bits; with ideal sensors (the plant's exact state) none of this runs and
SYS_STATUS keeps its bits from the plant's state (telemetry.py).

As PX4's health checks (sensor and estimator checks) judge them, a sensor is
- present once one of its samples has come (HIL_SENSOR's fields_updated bits, or a HIL_GPS with a
  3D fix: the node drops the others), enabled while present (the estimator uses every one);
- healthy while its last sample came within its staleness limit **and** the estimator accepted a
  sample within it (a stream of NaN, absurd or backwards samples arrives but is refused), and
  the estimator does not refuse its measurements: the magnetometer and the barometer on their
  low-passed test ratio (> 1: rejected most of the time; one sample beyond the 2.6-sigma heading
  gate in a hundred is normal), the GPS on the last fix's test ratios (> 1: that fix was refused).
  Gyro and accelerometer share the IMU sample's sanity check (the estimator refuses the sample
  whole, so both are unhealthy while it does).
- AHRS healthy: aligned, the IMU healthy, GPS aiding not timed out (EKF_NOAID_TOUT).
- PREARM_CHECK healthy while disarmed when the pre-arm checks pass (MAVSDK's "armable"); armed,
  healthy (they passed at arming and are not re-run in flight).
Everything is unhealthy while the plant's datagrams have stopped (plant_ok false: FS_PLANT_TIMEOUT).
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from firmware_py.core.estimator_state import F_AIDING_TIMEOUT, F_BAD_IMU
from firmware_py.mavlink.dialect import aftc

# Staleness limits (s of sensor time): a few periods of each stream (IMU 500 Hz, mag 100 Hz,
# baro 50 Hz, GPS 5 Hz: 1 s as the estimator's own DEAD_RECKONING_S).
IMU_STALE_S = 0.1
MAG_STALE_S = 0.5
BARO_STALE_S = 0.5
GPS_STALE_S = 1.0

GYRO = aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO
ACCEL = aftc.MAV_SYS_STATUS_SENSOR_3D_ACCEL
MAG = aftc.MAV_SYS_STATUS_SENSOR_3D_MAG
BARO = aftc.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
GPS = aftc.MAV_SYS_STATUS_SENSOR_GPS
AHRS = aftc.MAV_SYS_STATUS_AHRS
PREARM = aftc.MAV_SYS_STATUS_PREARM_CHECK
SENSOR_BITS = GYRO | ACCEL | MAG | BARO | GPS | AHRS | PREARM

NEVER = math.nan


@dataclass(frozen=True)
class HealthInputs:
    now: float                        # newest HIL_SENSOR time (s, the estimator's clock)
    plant_ok: bool                    # the plant's datagrams arrive (FS_PLANT_TIMEOUT)
    seen: Mapping[str, float]         # last sample that came: gyro, accel, mag, baro, gps (NaN: never)
    accepted: Mapping[str, float]     # StateEstimation.health_inputs(): t_imu, t_mag, t_baro, t_gps, trf_*
    ratios: Mapping[str, float]       # Estimator.test_ratios(): the last sample's of each
    faults: int                       # Estimator.faults (F_* bits)
    aligned: bool
    armed: bool
    prearm_ok: bool                   # Vehicle.prearm_failure() is None


@dataclass(frozen=True)
class HealthBits:
    present: int
    enabled: int
    health: int


def _fresh(now: float, t: float, limit: float) -> bool:
    return now - t <= limit                      # False for a sample never seen (NaN)


def sensor_bits(h: HealthInputs) -> HealthBits:
    """The present / enabled / health bits of SENSOR_BITS from what the autopilot knows."""
    now, seen, acc, r = h.now, h.seen, h.accepted, h.ratios
    present = AHRS | PREARM
    for bit, name in ((GYRO, "gyro"), (ACCEL, "accel"), (MAG, "mag"), (BARO, "baro"), (GPS, "gps")):
        if not math.isnan(seen.get(name, NEVER)):
            present |= bit
    imu_ok = (_fresh(now, acc["t_imu"], IMU_STALE_S) and not h.faults & F_BAD_IMU)
    healthy = {
        GYRO: imu_ok and _fresh(now, seen.get("gyro", NEVER), IMU_STALE_S),
        ACCEL: imu_ok and _fresh(now, seen.get("accel", NEVER), IMU_STALE_S),
        MAG: (_fresh(now, seen.get("mag", NEVER), MAG_STALE_S) and _fresh(now, acc["t_mag"], MAG_STALE_S)
              and acc["trf_mag"] <= 1.0),
        BARO: (_fresh(now, seen.get("baro", NEVER), BARO_STALE_S) and _fresh(now, acc["t_baro"], BARO_STALE_S)
               and acc["trf_baro"] <= 1.0),
        GPS: (_fresh(now, seen.get("gps", NEVER), GPS_STALE_S) and _fresh(now, acc["t_gps"], GPS_STALE_S)
              and max(r["gps_vel"], r["gps_pos_horiz"], r["gps_pos_vert"]) <= 1.0),
    }
    healthy[AHRS] = (h.aligned and healthy[GYRO] and healthy[ACCEL] and not h.faults & F_AIDING_TIMEOUT)
    health = 0
    if h.plant_ok:
        for bit, ok in healthy.items():
            health |= bit if ok and present & bit else 0
    if h.armed or h.prearm_ok:
        health |= PREARM
    return HealthBits(present, present, health)
