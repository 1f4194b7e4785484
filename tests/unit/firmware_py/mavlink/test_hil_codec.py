"""Frames at the MAVLink boundary and the HIL codec, against pymavlink."""
from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py import frames
from firmware_py.mavlink import hil
from firmware_py.mavlink.dialect import aftc

rng = np.random.default_rng(7)


def random_state():
    return rng.normal(size=12) * [10, 2, 10, 2, 10, 1, 0.3, 1, 0.3, 1, 3, 1]


def test_enu_ned_conversions_are_exact_rotations():
    x = np.zeros(12)
    x[0], x[2], x[4] = 3.0, 4.0, 5.0          # 3 m east, 4 m north, 5 m up
    x[1], x[3], x[5] = 1.0, 2.0, -0.5
    s = frames.state_to_ned(x)
    assert s.pos == (4.0, 3.0, -5.0) and s.vel == (2.0, 1.0, 0.5)
    assert math.isclose(s.euler[2], math.pi / 2)           # psi 0 faces east: yaw 90 deg
    x[6], x[8], x[10] = 0.1, 0.2, 0.3
    x[7], x[9], x[11] = 0.4, 0.5, 0.6
    s = frames.state_to_ned(x)
    assert s.euler[:2] == (0.1, -0.2) and s.rates == (0.4, -0.5, -0.6)
    assert np.allclose(frames.state_from_ned(s, psi_near=0.3), x)


def test_quaternion_round_trip_and_unwrapped_yaw():
    for _ in range(200):
        r, p, y = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3.1, 3.1)
        q = frames.quaternion_from_euler(r, p, y)
        assert np.allclose(frames.euler_from_quaternion(q), (r, p, y), atol=1e-12)
    x = np.zeros(12)
    x[10] = 7.0                                             # more than a turn
    back = frames.state_from_ned(frames.state_to_ned(x), psi_near=6.9)
    assert math.isclose(back[10], 7.0, abs_tol=1e-12)
    with pytest.raises(ValueError):
        frames.euler_from_quaternion([0, 0, 0, 0])


def test_home_global_local_round_trip():
    home = frames.Home()
    lat, lon, alt = home.to_global(100.0, -50.0, 12.0)
    assert lat < home.lat_deg and lon > home.lon_deg and alt == home.alt_m + 12.0
    assert np.allclose(home.to_local(lat, lon, alt), (100.0, -50.0, 12.0), atol=1e-6)
    with pytest.raises(ValueError):
        frames.Home(95.0, 0.0, 0.0)


def test_fast_codec_is_byte_identical_to_pymavlink():
    mav = aftc.MAVLink(None, 3, hil.PLANT_COMPID)
    ref = aftc.MAVLink(None, 3, hil.PLANT_COMPID)
    for k in range(50):
        x = random_state()
        fast = hil.encode_odometry(mav, 2000 * k, x)
        slow = hil.odometry_message(2000 * k, x).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert fast == slow
        w = rng.uniform(0, 600, 4)
        fast = hil.encode_actuators(mav, 2000 * k, w, 523.0, k % 2 == 0, True, settling=k % 3 == 0)
        slow = hil.actuator_message(2000 * k, w, 523.0, k % 2 == 0, True, settling=k % 3 == 0).pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert fast == slow


def test_fast_decode_matches_pymavlink_and_rejects_what_it_must():
    mav = aftc.MAVLink(None, 2, hil.PLANT_COMPID)
    parser = aftc.MAVLink(None)
    x = random_state()
    frame = hil.encode_odometry(mav, 123456, x)
    sysid, compid, t, got = hil.decode_odometry(frame, psi_near=x[10])
    slow = hil.state_from_odometry(parser.parse_buffer(frame)[0], psi_near=x[10])
    assert (sysid, compid, t) == (2, hil.PLANT_COMPID, 123456)
    assert np.array_equal(got, slow)
    assert np.max(np.abs(got - x) / np.maximum(1, np.abs(x))) < 2e-7      # float32 on the wire
    bad = bytearray(frame)
    bad[20] ^= 0xFF                                          # payload corrupted: CRC fails
    assert hil.decode_odometry(bytes(bad)) is None
    assert hil.decode_odometry(frame[:-3]) is None           # truncated
    assert hil.decode_odometry(frame + frame) is None        # two frames: left to pymavlink
    act = hil.encode_actuators(mav, 5, [100, 200, 300, 400], 523.0, True, True)
    assert hil.decode_odometry(act) is None                  # another message
    nan = hil.odometry_message(1, x)
    nan.x = float("nan")
    with pytest.raises(ValueError):
        hil.decode_odometry(nan.pack(mav))
    _, _, t, w, armed, lockstep, settling = hil.decode_actuators(act, 523.0)
    assert t == 5 and armed and lockstep and not settling and np.allclose(w, [100, 200, 300, 400], rtol=1e-6)
    act = hil.encode_actuators(mav, 5, [0, 0, 0, 0], 523.0, False, True, settling=True)
    assert hil.decode_actuators(act, 523.0)[4:] == (False, True, True)
