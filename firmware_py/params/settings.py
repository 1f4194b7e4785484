"""The vehicle's navigation and failsafe settings and its failsafe actions.

parameters.toml declares the parameters that set them (MIS_*, NAV_*, RTL_*, FS_*) with these
defaults and these actions' names; tests/unit/firmware_py/params/test_parameters.py keeps the
two equal.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class FailsafeAction(IntEnum):
    """What to do on loss of the GCS or of GPS, or on a detected fault."""
    CONTINUE = 0
    HOLD = 1
    LAND = 2
    RETURN = 3


class PlantAction(IntEnum):
    """What to do when the plant's state stops arriving."""
    MOTORS_OFF = 0
    HOLD_COMMAND = 1


@dataclass(frozen=True)
class NavSettings:
    """Mission and navigation settings (MIS_*, NAV_*, RTL_*); the defaults are the table's."""
    speed_m_s: float = 1.0
    steps: bool = False                 # True: the paper's discontinuous waypoint steps
    takeoff_alt_m: float = 2.5
    accel_m_s2: float = 1.0
    climb_speed_m_s: float = 1.0
    land_speed_m_s: float = 0.5
    rtl_alt_m: float = 5.0


@dataclass(frozen=True)
class FailsafeSettings:
    """Failsafe settings (FS_*); the defaults are the table's. A timeout of 0 disables."""
    gcs_timeout_s: float = 5.0
    gcs_action: FailsafeAction = FailsafeAction.CONTINUE
    plant_timeout_s: float = 0.5
    plant_action: PlantAction = PlantAction.HOLD_COMMAND
    fault_action: FailsafeAction = FailsafeAction.CONTINUE
    gps_timeout_s: float = 3.0
    gps_action: FailsafeAction = FailsafeAction.LAND      # CONTINUE, HOLD or LAND (no RETURN)
