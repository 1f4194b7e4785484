"""Flight modes and their MAVLink encodings (PX4's custom modes and the standard modes).

custom_mode is PX4's ``px4_custom_mode`` union: bits 16-23 main mode, bits 24-31 sub
mode, bits 0-15 reserved (0), so MAVSDK and QGC, which decode PX4 modes, name ours.
Every mode is a PX4 AUTO sub mode (main 4): READY 1, TAKEOFF 2, LOITER 3, MISSION 4,
RTL 5, LAND 6 (px4_custom_mode.h); AUTO_MISSION is 0x04040000.

Choices:
- The modes are ``hold`` (AUTO_LOITER), ``takeoff``, ``mission``, ``land``, ``rtl``; the
  vehicle boots in ``hold``, so AUTO_READY is not offered.
- ``rotor_loss``: the degraded mode the autopilot enters by itself on a total rotor loss
  (relaxed hover, then land: docs/rotor_loss.md). PX4 has no such mode; it is AUTO sub mode
  11 (PX4's first one for external modes, AUTO_EXTERNAL1), non-standard, named "Rotor loss"
  in AVAILABLE_MODES and not user-selectable (MAV_MODE_PROPERTY_NOT_USER_SELECTABLE).
- Standard modes: hold -> POSITION_HOLD (PX4 gives it to POSCTL; we have no stick mode
  and hold is what the vehicle does with centred sticks), rtl -> SAFE_RECOVERY (the
  standard name of return / RTL).
- MAV_CMD_DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in param1 (its other
  bits, e.g. SAFETY_ARMED that MAVSDK copies from the heartbeat, are ignored: arming is
  its own command), main AUTO in param2 and a sub mode of ours in param3. AUTO with sub
  0 (which older PX4 read as mission) and the other main modes (manual, position,
  offboard...) are not flown here: None, the caller refuses.
- Legacy SET_MODE: the caller checks base_mode's CUSTOM_MODE_ENABLED flag, then decodes
  custom_mode with ``mode_from_custom``; the reserved low 16 bits are ignored, as PX4 does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .dialect import aftc

PX4_MAIN_AUTO = 4

# What PX4 sets in base_mode in every AUTO_* mode, i.e. in all of ours.
BASE_MODE_FLAGS = (aftc.MAV_MODE_FLAG_AUTO_ENABLED | aftc.MAV_MODE_FLAG_GUIDED_ENABLED
                   | aftc.MAV_MODE_FLAG_STABILIZE_ENABLED)


@dataclass(frozen=True)
class FlightMode:
    name: str             # internal name
    label: str            # PX4's human name
    main: int             # PX4 main mode
    sub: int              # PX4 sub mode
    standard_mode: int    # MAV_STANDARD_MODE
    selectable: bool = True   # a ground station may ask for it

    @property
    def custom_mode(self) -> int:
        return (self.main << 16) | (self.sub << 24)


MODES: tuple[FlightMode, ...] = (
    FlightMode("hold", "Hold", PX4_MAIN_AUTO, 3, aftc.MAV_STANDARD_MODE_POSITION_HOLD),
    FlightMode("takeoff", "Takeoff", PX4_MAIN_AUTO, 2, aftc.MAV_STANDARD_MODE_TAKEOFF),
    FlightMode("mission", "Mission", PX4_MAIN_AUTO, 4, aftc.MAV_STANDARD_MODE_MISSION),
    FlightMode("land", "Land", PX4_MAIN_AUTO, 6, aftc.MAV_STANDARD_MODE_LAND),
    FlightMode("rtl", "Return", PX4_MAIN_AUTO, 5, aftc.MAV_STANDARD_MODE_SAFE_RECOVERY),
    FlightMode("rotor_loss", "Rotor loss", PX4_MAIN_AUTO, 11, aftc.MAV_STANDARD_MODE_NON_STANDARD, selectable=False),
)
_BY_NAME = {m.name: m for m in MODES}
_BY_MAIN_SUB = {(m.main, m.sub): m.name for m in MODES}
_BY_STANDARD = {m.standard_mode: m.name for m in MODES if m.standard_mode != aftc.MAV_STANDARD_MODE_NON_STANDARD}


def mode_info(name: str) -> FlightMode:
    """The mode called name (KeyError if there is none)."""
    return _BY_NAME[name]


def custom_mode_of(name: str) -> int:
    return _BY_NAME[name].custom_mode


def mode_from_custom(custom_mode: int) -> str | None:
    """HEARTBEAT / SET_MODE custom_mode -> mode name, None if not one of ours."""
    return _BY_MAIN_SUB.get(((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF))


def _whole(value: float) -> int | None:
    """A command param that must hold an integer, else None (NaN, fractions, inf)."""
    return int(value) if math.isfinite(value) and float(value).is_integer() else None


def mode_from_set_mode(base_mode: float, custom_main: float, custom_sub: float) -> str | None:
    """MAV_CMD_DO_SET_MODE params 1-3 -> mode name, None if not a mode we fly."""
    flags, main, sub = _whole(base_mode), _whole(custom_main), _whole(custom_sub)
    if flags is None or not flags & aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return None
    return _BY_MAIN_SUB.get((main, sub))


def mode_from_standard(standard_mode: float) -> str | None:
    """MAV_CMD_DO_SET_STANDARD_MODE param1 -> mode name, None if not offered."""
    return _BY_STANDARD.get(_whole(standard_mode))
