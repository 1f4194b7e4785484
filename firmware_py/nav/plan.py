"""Mission items -> navigation items in the local frame (ENU metres from home, z up).

One NavItem per MissionItem, same order and seq, so an index into the plan is the
mission seq. Choices:
- Position components that are NaN mean "where the vehicle is when the item starts":
  TAKEOFF is always (NaN, NaN, altitude) plus its x, y only if lat/lon are not both 0;
  LAND is (x, y, NaN) or (NaN, NaN, NaN) for lat = lon = 0 (its altitude is ignored: it
  descends to the ground). RTL and DO_CHANGE_SPEED have pos None.
- GLOBAL(_INT) altitudes are AMSL, GLOBAL_RELATIVE_ALT(_INT) above home; nothing else
  (terrain frames, local frames) is flown.
- Rejected (PlanError): unknown commands or frames; any item after a LAND or an RTL
  (the vehicle disarms at touchdown, so it could never be reached); a position more
  than MAX_DISTANCE_M from home or lower than MIN_ALT_M; a takeoff below
  TAKEOFF_MIN_ALT_M; a speed that is neither -1, -2 nor in (0, MAX_SPEED_M_S];
  DO_CHANGE_SPEED of climb or descent speed (types 2, 3; 0 air and 1 ground speed are
  the same in still air).
- Yaw: MAVLink's (deg, clockwise from north) -> psi = pi/2 - radians(yaw), wrapped to
  [-pi, pi); NaN keeps the heading. WAYPOINT, TAKEOFF and LAND carry one in param4
  (LOITER_TIME's param4 is not a yaw).
- Ignored: waypoint pass radius (the reference passes through the point), loiter radius
  (a loiter holds the point), takeoff pitch, land abort altitude and precision mode.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from firmware_py.frames import Home, wrap_pi
from firmware_py.mavlink.mission import MissionItem

MAX_DISTANCE_M = 10_000.0     # from home, 3-D
MIN_ALT_M = -0.5              # relative to home: below is underground
TAKEOFF_MIN_ALT_M = 0.5       # the vehicle's own takeoff command refuses less
MAX_SPEED_M_S = 20.0          # what the vehicle's change_speed accepts

KINDS = ("waypoint", "takeoff", "land", "loiter", "rtl", "speed")
_KIND = {
    mav.MAV_CMD_NAV_WAYPOINT: "waypoint",
    mav.MAV_CMD_NAV_TAKEOFF: "takeoff",
    mav.MAV_CMD_NAV_LAND: "land",
    mav.MAV_CMD_NAV_LOITER_TIME: "loiter",
    mav.MAV_CMD_NAV_DELAY: "loiter",             # here, for param1 s (MAVSDK's loiter time)
    mav.MAV_CMD_NAV_RETURN_TO_LAUNCH: "rtl",
    mav.MAV_CMD_DO_CHANGE_SPEED: "speed",
}
_RELATIVE = frozenset({mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
_AMSL = frozenset({mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT})


class PlanError(ValueError):
    """A mission item that cannot be flown."""

    def __init__(self, seq: int, reason: str) -> None:
        super().__init__(f"mission item {seq}: {reason}")
        self.seq, self.reason = seq, reason


@dataclass(frozen=True)
class NavItem:
    """One item to fly, in the paper's frame (x east, y north, z up from home)."""
    seq: int
    kind: str                                           # one of KINDS
    pos: tuple[float, float, float] | None = None       # NaN component: keep the current one
    hold_s: float = 0.0                                 # waypoint hold / loiter time
    yaw: float = math.nan                               # psi (rad) to turn to; NaN: keep
    speed: float = -1.0                                 # 'speed': m/s, -1 no change, -2 the default
    radius: float = 0.0                                 # waypoint acceptance radius (m)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"NavItem kind must be one of {KINDS}, got {self.kind!r}")


def plan_from_items(items: Iterable[MissionItem], home: Home) -> tuple[NavItem, ...]:
    """Convert a stored mission; raises PlanError for the first item that cannot be flown."""
    plan: list[NavItem] = []
    for item in items:
        if plan and plan[-1].kind in ("land", "rtl"):
            raise PlanError(item.seq, f"follows the {plan[-1].kind.upper()} at item {plan[-1].seq}: "
                                      "the vehicle disarms at touchdown")
        plan.append(_nav_item(item, home))
    return tuple(plan)


def _nav_item(item: MissionItem, home: Home) -> NavItem:
    kind = _KIND.get(item.command)
    if kind is None:
        raise PlanError(item.seq, f"command {item.command} is not flown")
    seq = item.seq
    if kind == "rtl":
        return NavItem(seq, kind)
    if item.command == mav.MAV_CMD_NAV_DELAY:
        if not (math.isfinite(item.param1) and item.param1 >= 0.0):
            raise PlanError(seq, f"delay {item.param1} s must be finite and >= 0")
        return NavItem(seq, kind, (math.nan,) * 3, hold_s=float(item.param1))
    if kind == "speed":
        if item.param1 in (2, 3):
            raise PlanError(seq, "climb/descent speed changes are not supported")
        v = item.param2
        if not (v in (-1.0, -2.0) or 0.0 < v <= MAX_SPEED_M_S):
            raise PlanError(seq, f"speed {v} m/s: must be -1, -2 or within (0, {MAX_SPEED_M_S}]")
        return NavItem(seq, kind, speed=float(v))
    here = kind in ("takeoff", "land") and item.x == 0 and item.y == 0
    east, north, up = _local(item, home, here)
    yaw = math.nan if kind == "loiter" or not math.isfinite(item.param4) \
        else wrap_pi(math.pi / 2 - math.radians(item.param4))
    if kind == "takeoff":
        if up < TAKEOFF_MIN_ALT_M:
            raise PlanError(seq, f"takeoff altitude {up:.2f} m is below {TAKEOFF_MIN_ALT_M} m")
        pos = (math.nan, math.nan, up) if here else (east, north, up)
        return NavItem(seq, kind, pos, yaw=yaw)
    if kind == "land":
        return NavItem(seq, kind, (math.nan,) * 3 if here else (east, north, math.nan), yaw=yaw)
    if up < MIN_ALT_M:
        raise PlanError(seq, f"altitude {up:.2f} m is below ground (< {MIN_ALT_M} m from home)")
    hold = 0.0 if math.isnan(item.param1) else item.param1          # NaN: the default, no hold
    if not (math.isfinite(hold) and hold >= 0.0):
        raise PlanError(seq, f"hold time {item.param1} s must be finite and >= 0")
    radius = item.param2 if kind == "waypoint" and math.isfinite(item.param2) else 0.0
    return NavItem(seq, kind, (east, north, up), hold_s=float(hold), yaw=yaw, radius=float(radius))


def _local(item: MissionItem, home: Home, here: bool) -> tuple[float, float, float]:
    if item.frame in _RELATIVE:
        alt = home.alt_m + item.z
    elif item.frame in _AMSL:
        alt = item.z
    else:
        raise PlanError(item.seq, f"frame {item.frame} is not flown (global AMSL or relative altitude only)")
    east, north, up = home.to_local(item.x * 1e-7, item.y * 1e-7, alt)
    if item.command != mav.MAV_CMD_NAV_LAND and not math.isfinite(up):
        raise PlanError(item.seq, f"altitude {item.z} is not finite")
    distance = math.hypot(0.0 if here else math.hypot(east, north),
                          0.0 if item.command == mav.MAV_CMD_NAV_LAND else up)
    if distance > MAX_DISTANCE_M:
        raise PlanError(item.seq, f"{distance / 1000:.1f} km from home "
                                  f"(more than {MAX_DISTANCE_M / 1000:.0f} km)")
    return east, north, up
