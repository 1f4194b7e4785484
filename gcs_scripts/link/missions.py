"""The paper's paths as MAVLink missions (what a ground station uploads).

Helix: waypoints sampled from eqs (41)-(43) every `step_deg` of the turn, in
GLOBAL_RELATIVE_ALT_INT around the home, preceded by DO_CHANGE_SPEED at the
helix's speed sqrt((r w)^2 + climb^2), flown with the smooth path (MIS_STEPS = 0).
Square: NAV_TAKEOFF to the height, then the corners as waypoints holding
`leg_s` each, flown as the paper's steps (MIS_STEPS = 1), and a final LAND if asked.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.core.reference import REF_X, REF_Y, REF_Z
from firmware_py.core.trajectories import Helix, Square
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MissionItem

FRAME = aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _item(seq: int, command: int, east: float, north: float, up: float, home: Home,
          p1: float = 0.0, p2: float = 0.0, p3: float = 0.0, p4: float = math.nan,
          frame: int = FRAME) -> MissionItem:
    lat, lon, _ = home.to_global(east, north, up)
    return MissionItem(seq, frame, command, 0, 1, p1, p2, p3, p4,
                       int(round(lat * 1e7)), int(round(lon * 1e7)), float(up))


def _speed(seq: int, speed: float) -> MissionItem:
    return MissionItem(seq, aftc.MAV_FRAME_MISSION, aftc.MAV_CMD_DO_CHANGE_SPEED, 0, 1,
                       1.0, float(speed), -1.0, 0.0, 0, 0, 0.0)


def helix_mission(home: Home = Home(), helix: Helix = Helix(), duration_s: float = 100.0,
                  step_deg: float = 10.0) -> tuple[MissionItem, ...]:
    if not (math.isfinite(step_deg) and 1.0 <= step_deg <= 90.0):
        raise ValueError("helix step must be within [1, 90] degrees")
    speed = math.hypot(helix.radius * helix.rate, helix.climb)
    dt = math.radians(step_deg) / helix.rate
    n = int(math.floor(duration_s / dt + 1e-9))
    times = np.arange(n + 1) * dt
    ref = helix(times)
    items = [_speed(0, speed)]
    for k, row in enumerate(ref):
        items.append(_item(len(items), aftc.MAV_CMD_NAV_WAYPOINT, row[REF_X], row[REF_Y], row[REF_Z], home))
    return tuple(items)


def square_mission(home: Home = Home(), square: Square = Square(), land: bool = False,
                   speed: float = 1.0) -> tuple[MissionItem, ...]:
    corners = square.corners()
    x0, y0 = corners[0]
    items = [_speed(0, speed),
             _item(1, aftc.MAV_CMD_NAV_TAKEOFF, x0, y0, square.height, home, p4=math.nan)]
    # The reference sits at the start corner until the first step, then each corner for a leg.
    holds = [square.first_corner_s - square.climb_s] + [square.leg_s] * (len(corners) - 1)
    for (x, y), hold in zip(corners, holds):
        items.append(_item(len(items), aftc.MAV_CMD_NAV_WAYPOINT, x, y, square.height, home, p1=hold))
    if land:
        x, y = corners[-1]
        items.append(_item(len(items), aftc.MAV_CMD_NAV_LAND, x, y, 0.0, home))
    return tuple(items)
