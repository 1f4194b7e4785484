"""The navigator: mission items and flight modes -> a continuous reference trajectory.

plan.py converts MAVLink mission items to NavItems in the local frame; path.py builds a
Path (reference row as a function of time) for each mode; motion.py has the primitives.
Pure code: no clocks, no I/O; time is an argument.
"""
from firmware_py.nav.path import (Path, goto_path, hold_path, land_path, mission_path, rtl_path,
                                  takeoff_path)
from firmware_py.nav.plan import NavItem, PlanError, plan_from_items

__all__ = ["NavItem", "Path", "PlanError", "goto_path", "hold_path", "land_path", "mission_path",
           "plan_from_items", "rtl_path", "takeoff_path"]
