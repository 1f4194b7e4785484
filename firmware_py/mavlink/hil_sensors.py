"""HIL sensor messages: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, to and from our frames.

Our side is ENU world / FLU body, SI units; the wire is NED / FRD in the units of MAVLink's
common.xml (as PX4 reads them). Converted here once:

    body FLU -> FRD:  (x, y, z) -> (x, -y, -z)      (accel, gyro, mag; HIL_STATE's rates, accel)
    world ENU -> NED: (e, n, u) -> (n, e, -u)       (velocities)
    position: ENU metres from `Home` <-> lat/lon (degE7), altitude AMSL (mm), frames.Home

HIL_SENSOR: xacc.. m/s^2 (specific force: a level vehicle at rest reads zacc = -g), gyro
rad/s, mag gauss, abs_pressure and diff_pressure hPa, pressure_alt m, temperature deg C,
fields_updated (HIL_SENSOR_UPDATED_FLAGS bits: accel 0x7, gyro 0x38, mag 0x1C0, baro 0x1A00),
id (sensor instance).
HIL_GPS: lat/lon degE7, alt mm AMSL, eph/epv cm, vel (ground speed) cm/s, vn/ve/vd cm/s NED,
cog cdeg in [0, 36000), fix_type, satellites_visible, id, yaw 0 (not available). Fields out of
their integer range are clamped (eph/epv to 65534: 65535 means unknown).
HIL_STATE_QUATERNION: attitude quaternion (w, x, y, z) of FRD in NED, rollspeed.. rad/s FRD,
lat/lon/alt as HIL_GPS, vx/vy/vz cm/s NED, ind/true airspeed cm/s, xacc.. mG (specific force,
body FRD, g0 = 9.80665; PX4's Gazebo bridge writes m/s^2 * 1000 there, PX4's receiver reads
mG as common.xml says).
"""
from __future__ import annotations

import math
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np

from firmware_py.core.state import X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z
from firmware_py.frames import (Home, NedState, euler_from_quaternion, euler_to_ned, quaternion_from_euler,
                                state_from_ned)
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.fastframe import FrameCodec

G0 = 9.80665
FIELDS_ACCEL = (aftc.HIL_SENSOR_UPDATED_XACC | aftc.HIL_SENSOR_UPDATED_YACC | aftc.HIL_SENSOR_UPDATED_ZACC)
FIELDS_GYRO = (aftc.HIL_SENSOR_UPDATED_XGYRO | aftc.HIL_SENSOR_UPDATED_YGYRO | aftc.HIL_SENSOR_UPDATED_ZGYRO)
FIELDS_MAG = (aftc.HIL_SENSOR_UPDATED_XMAG | aftc.HIL_SENSOR_UPDATED_YMAG | aftc.HIL_SENSOR_UPDATED_ZMAG)
FIELDS_ABS_PRESSURE = aftc.HIL_SENSOR_UPDATED_ABS_PRESSURE
FIELDS_PRESSURE_ALT = aftc.HIL_SENSOR_UPDATED_PRESSURE_ALT
FIELDS_TEMPERATURE = aftc.HIL_SENSOR_UPDATED_TEMPERATURE
FIELDS_BARO = FIELDS_ABS_PRESSURE | FIELDS_PRESSURE_ALT | FIELDS_TEMPERATURE
FIELDS_IMU = FIELDS_ACCEL | FIELDS_GYRO
UINT16_UNKNOWN = 65535

Vec3 = tuple[float, float, float]


def flu_to_frd(v) -> Vec3:
    return float(v[0]), -float(v[1]), -float(v[2])


frd_to_flu = flu_to_frd          # the same reflection both ways


def _int(value: float, lo: int, hi: int) -> int:
    return int(min(hi, max(lo, round(value))))


class HilSensor(NamedTuple):
    time_usec: int
    accel: Vec3                  # m/s^2, body FLU (specific force)
    gyro: Vec3                   # rad/s, body FLU
    mag: Vec3                    # gauss, body FLU
    abs_pressure_hpa: float
    diff_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float
    fields_updated: int
    sensor_id: int


class HilGps(NamedTuple):
    time_usec: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_m: float                 # AMSL
    pos_enu: Vec3                # m from home
    vel_enu: Vec3                # m/s
    eph_m: float                 # nan: unknown
    epv_m: float
    satellites: int
    gps_id: int


class HilState(NamedTuple):
    time_usec: int
    x: np.ndarray                # the paper's state (NX), ENU / FLU
    specific_force: Vec3         # m/s^2, body FLU
    ind_airspeed_mps: float
    true_airspeed_mps: float


# ---- HIL_SENSOR ------------------------------------------------------------------------------

def _sensor_values(time_usec, accel_flu, gyro_flu, mag_flu, abs_pressure_hpa, pressure_alt_m,
                   temperature_c, fields_updated, diff_pressure_hpa, sensor_id) -> tuple:
    """Wire-order values of HIL_SENSOR."""
    return (int(time_usec), *flu_to_frd(accel_flu), *flu_to_frd(gyro_flu), *flu_to_frd(mag_flu),
            float(abs_pressure_hpa), float(diff_pressure_hpa), float(pressure_alt_m), float(temperature_c),
            int(fields_updated), int(sensor_id))


def hil_sensor_message(time_usec: int, accel_flu, gyro_flu, mag_flu, abs_pressure_hpa: float,
                       pressure_alt_m: float, temperature_c: float, fields_updated: int, *,
                       diff_pressure_hpa: float = 0.0, sensor_id: int = 0) -> aftc.MAVLink_hil_sensor_message:
    """HIL_SENSOR from our body-FLU readings."""
    return aftc.MAVLink_hil_sensor_message(*_sensor_values(
        time_usec, accel_flu, gyro_flu, mag_flu, abs_pressure_hpa, pressure_alt_m, temperature_c,
        fields_updated, diff_pressure_hpa, sensor_id))


def hil_sensor_from_message(msg) -> HilSensor:
    """HIL_SENSOR -> our body-FLU readings."""
    return HilSensor(int(msg.time_usec), frd_to_flu((msg.xacc, msg.yacc, msg.zacc)),
                     frd_to_flu((msg.xgyro, msg.ygyro, msg.zgyro)), frd_to_flu((msg.xmag, msg.ymag, msg.zmag)),
                     float(msg.abs_pressure), float(msg.diff_pressure), float(msg.pressure_alt),
                     float(msg.temperature), int(msg.fields_updated), int(msg.id))


# ---- HIL_GPS ---------------------------------------------------------------------------------

def hil_gps_message(time_usec: int, pos_enu, vel_enu, home: Home, *, eph_m: float = 1.0,
                    epv_m: float = 1.0, fix_type: int = 3, satellites: int = 10,
                    gps_id: int = 0) -> aftc.MAVLink_hil_gps_message:
    """HIL_GPS from a position (ENU m from home) and velocity (ENU m/s)."""
    lat, lon, alt = home.to_global(float(pos_enu[0]), float(pos_enu[1]), float(pos_enu[2]))
    ve, vn, vu = (float(v) for v in vel_enu)
    cog = math.degrees(math.atan2(ve, vn)) % 360.0
    acc = [UINT16_UNKNOWN if not math.isfinite(a) else _int(a * 100, 0, UINT16_UNKNOWN - 1) for a in (eph_m, epv_m)]
    return aftc.MAVLink_hil_gps_message(
        int(time_usec), int(fix_type), _int(lat * 1e7, -2**31, 2**31 - 1), _int(lon * 1e7, -2**31, 2**31 - 1),
        _int(alt * 1000, -2**31, 2**31 - 1), acc[0], acc[1], _int(math.hypot(ve, vn) * 100, 0, UINT16_UNKNOWN - 1),
        _int(vn * 100, -32767, 32767), _int(ve * 100, -32767, 32767), _int(-vu * 100, -32767, 32767),
        _int(cog * 100, 0, 36000) % 36000, int(satellites), int(gps_id), 0)


def hil_gps_from_message(msg, home: Home) -> HilGps:
    """HIL_GPS -> position (ENU from home), velocity (ENU) and quality, SI units."""
    lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
    e, n, u = home.to_local(lat, lon, alt)
    eph, epv = (math.nan if a == UINT16_UNKNOWN else a * 0.01 for a in (msg.eph, msg.epv))
    return HilGps(int(msg.time_usec), int(msg.fix_type), lat, lon, alt, (e, n, u),
                  (msg.ve * 0.01, msg.vn * 0.01, -msg.vd * 0.01), eph, epv,
                  int(msg.satellites_visible), int(msg.id))


# ---- HIL_STATE_QUATERNION --------------------------------------------------------------------

def hil_state_message(time_usec: int, x, home: Home, specific_force_flu=(0.0, 0.0, G0), *,
                      ind_airspeed_mps: float = 0.0,
                      true_airspeed_mps: float = 0.0) -> aftc.MAVLink_hil_state_quaternion_message:
    """HIL_STATE_QUATERNION from the paper's state x (NX, ENU / FLU) and the specific force."""
    lat, lon, alt = home.to_global(float(x[X_X]), float(x[X_Y]), float(x[X_Z]))
    q = quaternion_from_euler(*euler_to_ned(float(x[X_PHI]), float(x[X_THETA]), float(x[X_PSI])))
    fx, fy, fz = flu_to_frd(specific_force_flu)
    mg = 1000.0 / G0
    return aftc.MAVLink_hil_state_quaternion_message(
        int(time_usec), q, float(x[X_P]), -float(x[X_Q]), -float(x[X_R]),
        _int(lat * 1e7, -2**31, 2**31 - 1), _int(lon * 1e7, -2**31, 2**31 - 1), _int(alt * 1000, -2**31, 2**31 - 1),
        _int(x[X_VY] * 100, -32767, 32767), _int(x[X_VX] * 100, -32767, 32767),
        _int(-x[X_VZ] * 100, -32767, 32767),
        _int(ind_airspeed_mps * 100, 0, UINT16_UNKNOWN - 1), _int(true_airspeed_mps * 100, 0, UINT16_UNKNOWN - 1),
        _int(fx * mg, -32767, 32767), _int(fy * mg, -32767, 32767), _int(fz * mg, -32767, 32767))


def hil_state_from_message(msg, home: Home, psi_near: float | None = None) -> HilState:
    """HIL_STATE_QUATERNION -> the paper's state (psi nearest psi_near), specific force (FLU)."""
    e, n, u = home.to_local(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
    ned = NedState((n, e, -u), (msg.vx * 0.01, msg.vy * 0.01, msg.vz * 0.01),
                   euler_from_quaternion(msg.attitude_quaternion),
                   (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
    g = G0 / 1000.0
    return HilState(int(msg.time_usec), state_from_ned(ned, psi_near),
                    frd_to_flu((msg.xacc * g, msg.yacc * g, msg.zacc * g)),
                    msg.ind_airspeed * 0.01, msg.true_airspeed * 0.01)


# ---- frames (bytes) --------------------------------------------------------------------------

_SENSOR = FrameCodec(aftc.MAVLink_hil_sensor_message)
_GPS = FrameCodec(aftc.MAVLink_hil_gps_message)
_STATE = FrameCodec(aftc.MAVLink_hil_state_quaternion_message)


def _wire(msg) -> tuple:
    """A message's payload values in wire order, arrays expanded (FrameCodec's layout)."""
    out = []
    for name, n in zip(msg.ordered_fieldnames, msg.array_lengths):
        v = getattr(msg, name)
        out.extend(v if n else (v,))
    return tuple(out)


def _from_wire(cls, values) -> SimpleNamespace:
    fields, k = {}, 0
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths):
        fields[name] = list(values[k:k + n]) if n else values[k]
        k += n or 1
    return SimpleNamespace(**fields)


def encode_hil_sensor(mav, time_usec: int, accel_flu, gyro_flu, mag_flu, abs_pressure_hpa: float,
                      pressure_alt_m: float, temperature_c: float, fields_updated: int, *,
                      diff_pressure_hpa: float = 0.0, sensor_id: int = 0) -> bytes:
    """Same bytes as hil_sensor_message(...).pack(mav) (mav unsigned)."""
    return _SENSOR.encode(mav, _sensor_values(time_usec, accel_flu, gyro_flu, mag_flu, abs_pressure_hpa,
                                              pressure_alt_m, temperature_c, fields_updated,
                                              diff_pressure_hpa, sensor_id))


def encode_hil_gps(mav, *args, **kwargs) -> bytes:
    """Same bytes as hil_gps_message(*args, **kwargs).pack(mav) (mav unsigned)."""
    return _GPS.encode(mav, _wire(hil_gps_message(*args, **kwargs)))


def encode_hil_state(mav, *args, **kwargs) -> bytes:
    """Same bytes as hil_state_message(*args, **kwargs).pack(mav) (mav unsigned)."""
    return _STATE.encode(mav, _wire(hil_state_message(*args, **kwargs)))


# HIL_SENSOR's wire order, which decode_hil_sensor reads by position (the lockstep hot path):
# checked against the dialect at import, so it cannot drift.
_SENSOR_ORDER = ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag",
                 "abs_pressure", "diff_pressure", "pressure_alt", "temperature", "fields_updated", "id")
if tuple(aftc.MAVLink_hil_sensor_message.ordered_fieldnames) != _SENSOR_ORDER:
    raise ImportError("HIL_SENSOR's field order changed in the dialect: update decode_hil_sensor")


def decode_hil_sensor(frame: bytes):
    """(sysid, compid, HilSensor) of a lone HIL_SENSOR frame; None: not one (use pymavlink).
    hil_sensor_from_message on the wire's values by position (FRD -> FLU: y, z negated)."""
    got = _SENSOR.decode(frame)
    if got is None:
        return None
    sysid, compid, v = got
    return sysid, compid, HilSensor(v[0], (v[1], -v[2], -v[3]), (v[4], -v[5], -v[6]), (v[7], -v[8], -v[9]),
                                    v[10], v[11], v[12], v[13], v[14], v[15])


def decode_hil_gps(frame: bytes, home: Home):
    """(sysid, compid, HilGps) of a lone HIL_GPS frame, or None."""
    got = _GPS.decode(frame)
    if got is None:
        return None
    sysid, compid, v = got
    return sysid, compid, hil_gps_from_message(_from_wire(aftc.MAVLink_hil_gps_message, v), home)


def decode_hil_state(frame: bytes, home: Home, psi_near: float | None = None):
    """(sysid, compid, HilState) of a lone HIL_STATE_QUATERNION frame, or None."""
    got = _STATE.decode(frame)
    if got is None:
        return None
    sysid, compid, v = got
    return sysid, compid, hil_state_from_message(_from_wire(aftc.MAVLink_hil_state_quaternion_message, v),
                                                 home, psi_near)
