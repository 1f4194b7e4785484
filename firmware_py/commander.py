"""MAVLink commands of the vehicle itself: COMMAND_LONG / COMMAND_INT -> Vehicle calls.

`Commander(vehicle, set_current).handlers()` gives the handler of each command, which
the node registers on its CommandDispatcher (acks, resends and unknown commands are the
dispatcher's business); `set_current` is how a MISSION_START tells the mission protocol
its current item. The commander knows the vehicle and that callback, not the node.
A Vehicle refusal (a reason string) becomes MAV_RESULT_DENIED with that reason as
STATUSTEXT. Fault commands are not here: they belong to the plant and the node routes
them (see node.py).

Choices where MAVLink leaves room:
- NAV_TAKEOFF param7 is the altitude above home (NaN: MIS_TKOFF_ALT); in a
  COMMAND_INT with a GLOBAL (AMSL) frame it is AMSL.
- DO_REPOSITION takes lat/lon (COMMAND_INT degE7, COMMAND_LONG degrees) and the
  altitude in the command's frame (COMMAND_LONG: AMSL, as PX4); NaN keeps the
  current value of that coordinate.
- MISSION_START param1 is the first item (param2, the last, is accepted and ignored:
  the mission runs to its end).
- Arming with param2 = 21196 skips the pre-arm checks (MAVLink's magic number);
  disarming with it is allowed in the air.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from firmware_py.mavlink import modes
from firmware_py.mavlink.command import Command, CommandDenied
from firmware_py.mavlink.dialect import aftc

if TYPE_CHECKING:
    from firmware_py.vehicle import Vehicle

FORCE = 21196
ACCEPTED = aftc.MAV_RESULT_ACCEPTED
_GLOBAL_AMSL = {aftc.MAV_FRAME_GLOBAL, aftc.MAV_FRAME_GLOBAL_INT}
_GLOBAL_REL = {aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT, aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


def _check(reason: str | None) -> int:
    if reason:
        raise CommandDenied(reason)
    return ACCEPTED


def _latlon(cmd: Command) -> tuple[float, float]:
    """param5/6 as degrees (COMMAND_INT carries degE7 integers)."""
    lat, lon = cmd.params[4], cmd.params[5]
    if cmd.frame is not None:
        return lat / 1e7, lon / 1e7
    return lat, lon


class Commander:
    """The vehicle's commands: one method per MAV_CMD, each returning MAV_RESULT_ACCEPTED or
    raising CommandDenied with the vehicle's reason."""

    def __init__(self, vehicle: Vehicle, set_current: Callable[[int], None]) -> None:
        self.vehicle = vehicle
        self.set_current = set_current          # the mission protocol's current item

    def handlers(self) -> dict[int, Callable[[Command], int]]:
        """MAV_CMD id -> handler, for CommandDispatcher.register."""
        v = self.vehicle
        return {
            aftc.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            aftc.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            aftc.MAV_CMD_NAV_LAND: lambda cmd: _check(v.set_mode("land")),
            aftc.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda cmd: _check(v.set_mode("rtl")),
            aftc.MAV_CMD_DO_SET_MODE: self.set_mode,
            aftc.MAV_CMD_DO_SET_STANDARD_MODE: self.set_standard_mode,
            aftc.MAV_CMD_MISSION_START: self.mission_start,
            aftc.MAV_CMD_DO_REPOSITION: self.reposition,
            aftc.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            aftc.MAV_CMD_NAV_LOITER_UNLIM: lambda cmd: _check(v.set_mode("hold")),
            aftc.MAV_CMD_DO_PAUSE_CONTINUE:
                lambda cmd: _check(v.set_mode("hold") if cmd.number(1, 0, 1) < 0.5
                                   else v.start_mission(v.mission_seq)),
        }

    def arm_disarm(self, cmd: Command) -> int:
        v = self.vehicle
        arm = cmd.number(1, 0, 1)
        force = cmd.params[1] == FORCE
        return _check(v.arm(force) if arm >= 0.5 else v.disarm(force))

    def takeoff(self, cmd: Command) -> int:
        v = self.vehicle
        alt = cmd.params[6]
        if math.isnan(alt):
            return _check(v.takeoff(None))
        if not math.isfinite(alt):
            raise CommandDenied("param7 (altitude) is not a number")
        if cmd.frame in _GLOBAL_AMSL:
            alt -= v.cfg.home.alt_m
        reason = v.takeoff(alt)
        if reason is None and not v.armed:
            reason = v.arm()
        return _check(reason)

    def set_mode(self, cmd: Command) -> int:
        base = cmd.number(1, 0, 255)
        name = modes.mode_from_set_mode(int(base), cmd.number(2, 0, 255), cmd.number(3, 0, 255))
        if name is None:
            raise CommandDenied("mode not supported")
        return _check(self._enter(name))

    def set_standard_mode(self, cmd: Command) -> int:
        name = modes.mode_from_standard(int(cmd.number(1, 0, 255)))
        if name is None:
            raise CommandDenied("standard mode not supported")
        return _check(self._enter(name))

    def _enter(self, name: str) -> str | None:
        if name == "takeoff":
            return self.vehicle.takeoff(None)
        return self.vehicle.set_mode(name)

    def mission_start(self, cmd: Command) -> int:
        first = cmd.params[0]
        first = 0 if not math.isfinite(first) or first < 0 else int(first)
        reason = self.vehicle.start_mission(first)
        if reason is None:
            self.set_current(first)
        return _check(reason)

    def reposition(self, cmd: Command) -> int:
        v = self.vehicle
        speed = cmd.params[0]
        lat, lon = _latlon(cmd)
        alt = cmd.params[6]
        ref = v.reference_position()
        east, north, up = ref
        if math.isfinite(lat) and math.isfinite(lon) and (lat, lon) != (0.0, 0.0):
            if not (abs(lat) <= 90 and abs(lon) <= 180):
                raise CommandDenied("latitude/longitude out of range")
            east, north, _ = v.cfg.home.to_local(lat, lon, v.cfg.home.alt_m)
        if math.isfinite(alt):
            up = alt if cmd.frame in _GLOBAL_REL else alt - v.cfg.home.alt_m
        target = np.array([east, north, up])
        if np.hypot(target[0], target[1]) > 10_000:
            raise CommandDenied("target more than 10 km from home")
        return _check(v.reposition(target, speed if math.isfinite(speed) and speed > 0 else None))

    def change_speed(self, cmd: Command) -> int:
        v = self.vehicle
        speed = cmd.params[1]
        if speed in (-1.0, -2.0):            # "no change" / "default" per the spec
            return _check(v.change_speed(v.cfg.nav.speed_m_s) if speed == -2.0 else None)
        return _check(v.change_speed(cmd.number(2, 0.1, 20.0)))
