"""HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION: round trips, byte-identical fast frames, and
pymavlink's own parser reading the fields as PX4 documents them (NED / FRD)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.core.state import NX, X_ATT, X_PSI, X_RATE, X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z
from firmware_py.frames import Home
from firmware_py.mavlink import hil_sensors as H
from firmware_py.mavlink.dialect import aftc

rng = np.random.default_rng(3)
HOME = Home()
G = 9.80665


def random_state():
    return rng.normal(size=NX) * [30, 3, 30, 3, 10, 1, 0.3, 1, 0.3, 1, 3, 1]


def parse(frame: bytes):
    msgs = aftc.MAVLink(None).parse_buffer(frame)
    assert msgs is not None and len(msgs) == 1
    return msgs[0]


def level_at_rest_sensor_frame(mav, psi_north: bool = True) -> bytes:
    field_n, field_u = 0.214, -0.43             # gauss: facing north, body x = north, z = up
    return H.encode_hil_sensor(mav, 1_000_000, (0.0, 0.0, G), (0.0, 0.0, 0.0), (field_n, 0.01, field_u),
                               955.3, 488.0, 11.8, H.FIELDS_ACCEL | H.FIELDS_GYRO | H.FIELDS_MAG | H.FIELDS_BARO)


def test_fields_updated_bits_are_gazebos():
    assert (H.FIELDS_ACCEL, H.FIELDS_GYRO, H.FIELDS_MAG, H.FIELDS_BARO) == (0x7, 0x38, 0x1C0, 0x1A00)


def test_hil_sensor_as_px4_reads_it():
    mav = aftc.MAVLink(None, 1, 25)
    msg = parse(level_at_rest_sensor_frame(mav))
    assert msg.get_type() == "HIL_SENSOR" and msg.time_usec == 1_000_000
    assert msg.zacc == pytest.approx(-G, rel=1e-6) and msg.xacc == 0.0         # FRD: z down
    assert msg.xmag > 0.2 and msg.ymag == pytest.approx(-0.01) and msg.zmag > 0.4   # field points down
    assert msg.abs_pressure == pytest.approx(955.3) and msg.fields_updated == 0x1BFF
    got = H.hil_sensor_from_message(msg)
    assert got.accel == pytest.approx((0, 0, G)) and got.mag == pytest.approx((0.214, 0.01, -0.43))


def test_hil_sensor_round_trip_and_fast_frames_equal_pymavlink():
    mav, ref = aftc.MAVLink(None, 2, 25), aftc.MAVLink(None, 2, 25)
    for k in range(40):
        acc, gyro, mag = rng.normal(size=3) * 5, rng.normal(size=3), rng.normal(size=3) * 0.5
        args = (2000 * k, acc, gyro, mag, 950 + rng.normal(), 500 + rng.normal(), 12.0, 0x3F | (k % 2) * 0x1C0)
        fast = H.encode_hil_sensor(mav, *args, diff_pressure_hpa=0.5, sensor_id=1)
        slow = H.hil_sensor_message(*args, diff_pressure_hpa=0.5, sensor_id=1).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert fast == slow
        sysid, compid, got = H.decode_hil_sensor(fast)
        assert (sysid, compid) == (2, 25)
        assert got == H.hil_sensor_from_message(parse(fast))
        assert np.allclose(got.accel, acc, rtol=1e-6) and np.allclose(got.gyro, gyro, rtol=1e-6, atol=1e-7)
        assert np.allclose(got.mag, mag, rtol=1e-6, atol=1e-7)
        assert got.fields_updated == args[-1] and got.sensor_id == 1 and got.diff_pressure_hpa == 0.5
    assert H.decode_hil_sensor(fast[:-2]) is None


def test_hil_gps_as_px4_reads_it_and_round_trip():
    mav = aftc.MAVLink(None, 1, 25)
    pos, vel = (30.0, 40.0, 12.0), (1.0, 2.0, 0.5)          # 30 m east, 40 m north; flying NNE, climbing
    frame = H.encode_hil_gps(mav, 5_000_000, pos, vel, HOME, eph_m=1.0, epv_m=1.5, satellites=12)
    msg = parse(frame)
    assert msg.get_type() == "HIL_GPS"
    lat, lon, alt = HOME.to_global(*pos)
    assert msg.lat == round(lat * 1e7) and msg.lon == round(lon * 1e7) and msg.alt == round(alt * 1000)
    assert msg.lat > round(HOME.lat_deg * 1e7) and msg.lon > round(HOME.lon_deg * 1e7)
    assert (msg.vn, msg.ve, msg.vd) == (200, 100, -50)                       # NED cm/s, climbing
    assert (msg.eph, msg.epv, msg.fix_type, msg.satellites_visible) == (100, 150, 3, 12)
    assert msg.vel == round(math.hypot(1, 2) * 100)
    assert msg.cog == round(math.degrees(math.atan2(1.0, 2.0)) * 100)
    got = H.hil_gps_from_message(msg, HOME)
    assert got == H.decode_hil_gps(frame, HOME)[2]
    assert np.allclose(got.pos_enu, pos, atol=0.01) and np.allclose(got.vel_enu, vel, atol=0.005)
    assert (got.eph_m, got.epv_m, got.alt_m) == (1.0, 1.5, pytest.approx(alt, abs=5e-4))
    west = parse(H.encode_hil_gps(mav, 0, pos, (-3.0, 0.0, 0.0), HOME))
    assert west.cog == 27000 and west.ve == -300


def test_hil_gps_clamps_and_unknown_accuracy():
    mav = aftc.MAVLink(None, 1, 25)
    msg = parse(H.encode_hil_gps(mav, 0, (0, 0, 0), (500.0, 0, 0), HOME, eph_m=math.nan, epv_m=1e6))
    assert msg.ve == 32767 and msg.eph == H.UINT16_UNKNOWN and msg.epv == H.UINT16_UNKNOWN - 1
    assert math.isnan(H.hil_gps_from_message(msg, HOME).eph_m)


def test_hil_state_quaternion_as_px4_reads_it():
    mav = aftc.MAVLink(None, 1, 25)
    x = np.zeros(NX)
    x[X_PSI] = math.pi / 2                                       # facing north: yaw 0 in NED
    x[X_VX], x[X_VY], x[X_VZ] = 1.0, 2.0, 0.5
    x[X_Z] = 10.0
    msg = parse(H.encode_hil_state(mav, 7, x, HOME, (0.0, 0.0, G), true_airspeed_mps=2.3))
    assert msg.get_type() == "HIL_STATE_QUATERNION"
    assert msg.attitude_quaternion == pytest.approx([1, 0, 0, 0], abs=1e-7)
    assert (msg.vx, msg.vy, msg.vz) == (200, 100, -50)
    assert msg.zacc == -1000 and msg.xacc == 0                  # mG, FRD
    assert msg.alt == round((HOME.alt_m + 10) * 1000) and msg.true_airspeed == 230
    x[X_THETA] = 0.2                                             # paper theta > 0: nose down (pitch < 0)
    q = parse(H.encode_hil_state(mav, 7, x, HOME)).attitude_quaternion
    w, qx, qy, qz = q
    assert math.asin(2 * (w * qy - qz * qx)) == pytest.approx(-0.2, abs=1e-6)


def test_hil_state_round_trip_and_fast_frames_equal_pymavlink():
    mav, ref = aftc.MAVLink(None, 4, 25), aftc.MAVLink(None, 4, 25)
    for k in range(40):
        x, f = random_state(), rng.normal(size=3) * 3 + [0, 0, G]
        fast = H.encode_hil_state(mav, 2000 * k, x, HOME, f, ind_airspeed_mps=3.0)
        slow = H.hil_state_message(2000 * k, x, HOME, f, ind_airspeed_mps=3.0).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert fast == slow
        _, _, got = H.decode_hil_state(fast, HOME, psi_near=x[X_PSI])
        assert got.time_usec == 2000 * k and got.ind_airspeed_mps == 3.0
        assert np.allclose(got.x[[X_X, X_Y, X_Z]], x[[X_X, X_Y, X_Z]], atol=0.01)        # mm / degE7
        assert np.allclose(got.x[[X_VX, X_VY, X_VZ]], x[[X_VX, X_VY, X_VZ]], atol=0.005)  # cm/s
        att = list(X_ATT + X_RATE)
        assert np.allclose(got.x[att], x[att], atol=1e-5)
        assert np.allclose(got.specific_force, f, atol=G / 1000)                            # mG
        gps = H.encode_hil_gps(mav, 0, x[[X_X, X_Y, X_Z]], x[[X_VX, X_VY, X_VZ]], HOME)
        ref.seq = (ref.seq + 1) % 256
        assert H.decode_hil_state(gps, HOME) is None and H.decode_hil_gps(fast, HOME) is None
