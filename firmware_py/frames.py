"""Frame conversions, done once at the MAVLink boundary.

The paper's model is z-up. We read its world frame as ENU (x east, y north, z up,
the ROS REP-103 convention for z-up worlds) and its body frame as FLU (x forward,
y left, z up); MAVLink is NED / FRD. Then, exactly:

    north = y, east = x, down = -z
    roll_ned = phi, pitch_ned = -theta, yaw_ned = pi/2 - psi
    body rates: p_frd = p, q_frd = -q, r_frd = -r

The paper's small-angle model identifies the body rates (p, q, r) with the Euler
rates it integrates (phi', theta', psi'); the wire carries them as body rates.

Global positions come from a configurable home on a flat earth (equirectangular,
WGS-84 equatorial radius): millimetre-exact over the few hundred metres flown.

State vector x (NX = 12): [x, x', y, y', z, z', phi, phi', theta, theta', psi, psi'] (indices:
firmware_py/core/state.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from firmware_py.core.state import (NX, X_P, X_PHI, X_PSI, X_Q, X_R, X_THETA, X_VX, X_VY, X_VZ, X_X,
                                    X_Y, X_Z)

R_EARTH_M = 6378137.0


def wrap_pi(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Home:
    """Where the local frame's origin is on the earth (altitude above mean sea level)."""
    lat_deg: float = 47.397742       # PX4 SITL's default home (Zurich)
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and abs(self.lat_deg) < 89.0):
            raise ValueError(f"home latitude must be within +-89 deg, got {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and abs(self.lon_deg) <= 180.0):
            raise ValueError(f"home longitude must be within +-180 deg, got {self.lon_deg!r}")
        if not (math.isfinite(self.alt_m) and -1000.0 <= self.alt_m <= 20000.0):
            raise ValueError(f"home altitude must be within [-1000, 20000] m, got {self.alt_m!r}")

    def to_global(self, east: float, north: float, up: float) -> tuple[float, float, float]:
        """Local ENU metres -> (latitude deg, longitude deg, altitude AMSL m)."""
        lat = self.lat_deg + math.degrees(north / R_EARTH_M)
        lon = self.lon_deg + math.degrees(east / (R_EARTH_M * math.cos(math.radians(self.lat_deg))))
        return lat, lon, self.alt_m + up

    def to_local(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """(latitude, longitude, altitude AMSL) -> local ENU metres (east, north, up)."""
        north = math.radians(lat_deg - self.lat_deg) * R_EARTH_M
        dlon = (lon_deg - self.lon_deg + 180.0) % 360.0 - 180.0
        east = math.radians(dlon) * R_EARTH_M * math.cos(math.radians(self.lat_deg))
        return east, north, alt_amsl_m - self.alt_m


def euler_to_ned(phi: float, theta: float, psi: float) -> tuple[float, float, float]:
    """Paper's (phi, theta, psi) ENU/FLU -> MAVLink (roll, pitch, yaw) NED/FRD, yaw in [-pi, pi)."""
    return phi, -theta, wrap_pi(math.pi / 2 - psi)


def euler_from_ned(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """Inverse of euler_to_ned (psi wrapped to [-pi, pi))."""
    return roll, -pitch, wrap_pi(math.pi / 2 - yaw)


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX Euler -> [w, x, y, z] (MAVLink's order), w >= 0."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
         cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
    return q if q[0] >= 0 else [-c for c in q]


def euler_from_quaternion(q) -> tuple[float, float, float]:
    """[w, x, y, z] -> ZYX (roll, pitch, yaw); normalises first (float32 on the wire)."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0 or not math.isfinite(n):
        raise ValueError("quaternion is zero or not finite")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


class NedState(NamedTuple):
    """The vehicle state as MAVLink sees it (a NamedTuple: built twice a period on the HIL
    path, where a frozen dataclass's __init__ cost ~2 µs)."""
    pos: tuple[float, float, float]       # north, east, down (m)
    vel: tuple[float, float, float]       # m/s, NED
    euler: tuple[float, float, float]     # roll, pitch, yaw (rad), FRD w.r.t. NED
    rates: tuple[float, float, float]     # p, q, r (rad/s), FRD


def state_to_ned(x) -> NedState:
    """Paper state (NX) -> NedState."""
    return NedState(
        pos=(float(x[X_Y]), float(x[X_X]), -float(x[X_Z])),
        vel=(float(x[X_VY]), float(x[X_VX]), -float(x[X_VZ])),
        euler=euler_to_ned(float(x[X_PHI]), float(x[X_THETA]), float(x[X_PSI])),
        rates=(float(x[X_P]), -float(x[X_Q]), -float(x[X_R])))


def state_from_ned(s: NedState, psi_near: float | None = None) -> np.ndarray:
    """NedState -> paper state (NX). psi is unwrapped to the branch nearest psi_near."""
    phi, theta, psi = euler_from_ned(*s.euler)
    if psi_near is not None and math.isfinite(psi_near):
        psi = psi_near + wrap_pi(psi - psi_near)
    n, e, d = s.pos
    vn, ve, vd = s.vel
    p, q, r = s.rates
    x = np.empty(NX)
    x[X_X], x[X_Y], x[X_Z] = e, n, -d
    x[X_VX], x[X_VY], x[X_VZ] = ve, vn, -vd
    x[X_PHI], x[X_THETA], x[X_PSI] = phi, theta, psi
    x[X_P], x[X_Q], x[X_R] = p, -q, -r
    return x
