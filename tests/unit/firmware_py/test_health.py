"""SYS_STATUS's sensor bits on sensors (firmware_py/health.py): inputs on a fake clock -> bitmasks."""
from __future__ import annotations

import dataclasses
import math

import pytest

from firmware_py.core.estimator_state import F_AIDING_TIMEOUT, F_BAD_IMU, F_GPS_POS_REJECT
from firmware_py.health import (ACCEL, AHRS, BARO, BARO_STALE_S, GPS, GPS_STALE_S, GYRO, IMU_STALE_S, MAG,
                                MAG_STALE_S, PREARM, SENSOR_BITS, HealthInputs, sensor_bits)

NOW = 100.0
ALL = GYRO | ACCEL | MAG | BARO | GPS | AHRS | PREARM


def inputs(**changes) -> HealthInputs:
    """Everything fresh and accepted at NOW (a GPS fix 0.15 s old), ratios well inside their gates."""
    seen = {"gyro": NOW, "accel": NOW, "mag": NOW - 0.01, "baro": NOW - 0.02, "gps": NOW - 0.15}
    accepted = {"t_imu": NOW, "t_mag": NOW - 0.01, "t_baro": NOW - 0.02, "t_gps": NOW - 0.15,
                "t_gps_fused": NOW - 0.15, "trf_gps_vel": 0.1, "trf_gps_pos_horiz": 0.1,
                "trf_gps_pos_vert": 0.1, "trf_baro": 0.2, "trf_mag": 0.3}
    ratios = {"gps_vel": 0.2, "gps_pos_horiz": 0.3, "gps_pos_vert": 0.1, "baro": 0.4, "mag": 0.5}
    base = HealthInputs(now=NOW, plant_ok=True, seen=seen, accepted=accepted, ratios=ratios, faults=0,
                        aligned=True, armed=False, prearm_ok=True)
    return dataclasses.replace(base, **changes)


def with_(mapping_name: str, **values) -> HealthInputs:
    base = inputs()
    return dataclasses.replace(base, **{mapping_name: {**getattr(base, mapping_name), **values}})


def test_all_fresh_and_accepted_is_all_present_enabled_healthy():
    b = sensor_bits(inputs())
    assert (b.present, b.enabled, b.health) == (ALL, ALL, ALL)
    assert ALL == SENSOR_BITS


@pytest.mark.parametrize("name, key, limit, bits", [
    ("gyro", "t_imu", IMU_STALE_S, GYRO | ACCEL | AHRS),       # the IMU sample is refused whole
    ("mag", "t_mag", MAG_STALE_S, MAG),
    ("baro", "t_baro", BARO_STALE_S, BARO),
    ("gps", "t_gps", GPS_STALE_S, GPS),
])
def test_a_sensor_is_unhealthy_once_its_accepted_samples_are_older_than_its_limit(name, key, limit, bits):
    at_limit = sensor_bits(with_("accepted", **{key: NOW - limit}))
    beyond = sensor_bits(with_("accepted", **{key: NOW - limit - 1e-3}))
    assert at_limit.health == ALL
    assert beyond.health == ALL & ~bits and beyond.present == ALL      # still present: it has been seen


@pytest.mark.parametrize("name, limit, bits", [("gyro", IMU_STALE_S, GYRO | AHRS), ("accel", IMU_STALE_S, ACCEL | AHRS),
                                               ("mag", MAG_STALE_S, MAG), ("baro", BARO_STALE_S, BARO),
                                               ("gps", GPS_STALE_S, GPS)])
def test_a_sensor_whose_samples_stopped_coming_is_unhealthy(name, limit, bits):
    assert sensor_bits(with_("seen", **{name: NOW - 0.9 * limit})).health == ALL
    assert sensor_bits(with_("seen", **{name: NOW - 1.1 * limit})).health == ALL & ~bits


def test_a_sensor_never_seen_is_not_present():
    b = sensor_bits(with_("seen", gps=math.nan, mag=math.nan))
    assert b.present == ALL & ~(GPS | MAG) and b.enabled == b.present
    assert b.health & (GPS | MAG) == 0


def test_refused_measurements_are_unhealthy():
    assert sensor_bits(with_("ratios", gps_pos_horiz=1.01)).health == ALL & ~GPS       # last fix refused
    assert sensor_bits(with_("ratios", gps_vel=1.0)).health == ALL                     # at the gate: fused
    assert sensor_bits(with_("ratios", mag=3.0)).health == ALL          # one heading outlier: normal
    assert sensor_bits(with_("accepted", trf_mag=1.2)).health == ALL & ~MAG            # refused for a while
    assert sensor_bits(with_("accepted", trf_baro=1.5)).health == ALL & ~BARO


def test_the_imu_sanity_fault_and_the_aiding_timeout():
    assert sensor_bits(inputs(faults=F_BAD_IMU)).health == ALL & ~(GYRO | ACCEL | AHRS)
    assert sensor_bits(inputs(faults=F_AIDING_TIMEOUT)).health == ALL & ~AHRS
    assert sensor_bits(inputs(faults=F_GPS_POS_REJECT)).health == ALL    # the ratios tell, not this bit
    assert sensor_bits(inputs(aligned=False)).health == ALL & ~AHRS


def test_plant_lost_is_nothing_healthy_and_prearm_follows_the_checks():
    assert sensor_bits(inputs(plant_ok=False, prearm_ok=False)).health == 0
    assert sensor_bits(inputs(prearm_ok=False)).health == ALL & ~PREARM
    assert sensor_bits(inputs(prearm_ok=False, armed=True)).health == ALL      # armed: they passed
