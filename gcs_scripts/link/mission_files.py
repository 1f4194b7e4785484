"""Missions as files: QGC WPL 110 text and QGroundControl `.plan` JSON.

Both read to and write from ``tuple[MissionItem, ...]`` (seq 0..n-1, MISSION_ITEM_INT
units: x/y int degE7 in global frames). Every problem in a file raises one
``MissionFileError`` naming the file, the line (WPL) or the item (plan) and what is
wrong, on one line.

Choices:
- **Item 0 of a WPL file is the home position** when it looks like one, as QGroundControl,
  Mission Planner and MAVProxy-from-ArduPilot write it: index 0, MAV_FRAME_GLOBAL (absolute
  altitude), command NAV_WAYPOINT (or 0, Mission Planner's placeholder). ``home_item=None``
  (auto) applies that rule, True always drops line 0 as home, False keeps every line as an
  item (a MAVProxy `wp save` from a PX4-like vehicle whose first item is an absolute-altitude
  waypoint). We always write such a home line (``home``), so our files read back the same
  by the rule and load correctly in QGC and Mission Planner; ``home=None`` writes none.
  (MAVProxy's `wp load` uploads line 0 too: for it, write with ``home=None``.)
- **x/y**: for a command with a location (the dialect's ``has_location``; unknown commands
  count as located, as MAVProxy does) in a global frame they are degrees, in a local frame
  metres (degE7 and metres * 1e4 in MISSION_ITEM_INT); a command without a location, or
  MAV_FRAME_MISSION, carries the integers as they are. The same rule serves both formats.
- **Latitude/longitude are written with 9 decimals, a quarter degE7 away from zero**
  (2.5e-8 deg, 3 mm): MAVProxy makes MISSION_ITEM_INT with int(deg * 1e7), which
  truncates (47.397742 -> 473977419); the offset survives truncation and rounding (how we
  read), so a reader of either kind gets the exact degE7.
- Params and z are written as the shortest decimal of their float32 (the wire's precision);
  NaN is ``NaN`` in WPL and ``null`` in a plan (what QGC writes for NaN yaw).
- ``.plan``: what QGC writes (fileType Plan, version 1, mission version 2, SimpleItems with
  params p1..p7, lat/lon in degrees, Altitude/AltitudeMode/AMSLAltAboveTerrain for located
  items, doJumpId = seq + 1, keys sorted). A plan carries no ``current`` flag: items read
  have current 0. ComplexItems (survey, corridor scan, structure scan) are refused with a
  clear error; a geofence or rally points are ignored and reported in ``MissionFile.notes``
  (this vehicle stores neither). DO_JUMP targets are kept as stored (this vehicle flies none).
"""
from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from firmware_py.files import write_atomic
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MISSION, MissionItem

WPL_HEADER = "QGC WPL 110"
WPL_COLUMNS = "INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X/LAT Y/LON Z/ALT AUTOCONTINUE"
FORMATS = ("wpl", "plan")
SUFFIXES = {".plan": "plan", ".waypoints": "wpl", ".wpl": "wpl", ".txt": "wpl", ".mission": "wpl"}
INT32_MAX = 2 ** 31 - 1

_GLOBAL = frozenset({
    aftc.MAV_FRAME_GLOBAL, aftc.MAV_FRAME_GLOBAL_INT,
    aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT, aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    aftc.MAV_FRAME_GLOBAL_TERRAIN_ALT, aftc.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
# QGroundControl's AltitudeMode per frame: 1 relative, 2 absolute (AMSL), 4 terrain frame
_ALT_MODE = {
    aftc.MAV_FRAME_GLOBAL: 2, aftc.MAV_FRAME_GLOBAL_INT: 2,
    aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 1,
    aftc.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4, aftc.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: 4,
}
_HOME_COMMANDS = (0, aftc.MAV_CMD_NAV_WAYPOINT)   # 0: Mission Planner's placeholder


class MissionFileError(ValueError):
    """A file that is not a mission we can read; the message is one line."""


@dataclass(frozen=True)
class MissionFile:
    items: tuple[MissionItem, ...]
    home: Home | None = None          # WPL line 0 / plannedHomePosition, if the file has one
    format: str = "wpl"
    notes: tuple[str, ...] = ()       # what was read but ignored (a plan's fence, rally points)


# --- x/y and number conversions shared by both formats --------------------------------------

def has_location(command: int) -> bool:
    entry = aftc.enums["MAV_CMD"].get(command)
    return True if entry is None else bool(getattr(entry, "has_location", True))


def _xy_kind(frame: int, command: int) -> str:
    """'deg' (degE7), 'm' (metres * 1e4) or 'int' (carried as is)."""
    if frame == aftc.MAV_FRAME_MISSION or not has_location(command):
        return "int"
    return "deg" if frame in _GLOBAL else "m"


def _xy_from_float(value: float, kind: str) -> int:
    """File value -> MISSION_ITEM_INT integer; ValueError with the reason."""
    if not math.isfinite(value):
        raise ValueError("must be finite")
    scaled = value * {"deg": 1e7, "m": 1e4, "int": 1.0}[kind]
    if kind == "int" and scaled != round(scaled):
        raise ValueError("must be an integer (the command carries no position)")
    if abs(scaled) > INT32_MAX:
        raise ValueError("does not fit MISSION_ITEM_INT's int32")
    return round(scaled)


def _xy_text(value: int, kind: str) -> str:
    """MISSION_ITEM_INT integer -> exact decimal text (see the module docstring for 'deg')."""
    if kind == "int" or value == 0:
        return str(value)
    sign = "-" if value < 0 else ""
    if kind == "deg":
        q, r = divmod(abs(value) * 100 + 25, 10 ** 9)     # + a quarter degE7, in 1e-9 deg
        return f"{sign}{q}.{r:09d}"
    q, r = divmod(abs(value), 10 ** 4)
    return f"{sign}{q}.{r:04d}"


def _f32_text(v: float) -> str:
    """Shortest decimal that reads back as the same float32 ('nan', 'inf' as such)."""
    if not math.isfinite(v):    # NaN: what Python, Qt and .NET (Mission Planner) all parse
        return "NaN" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    with np.errstate(over="ignore"):
        return np.format_float_positional(np.float32(v), unique=True, trim="0")


def _f32(v: float) -> float | None:
    """As a JSON number: NaN -> None (null)."""
    return None if math.isnan(v) else float(_f32_text(v))


def _check_items(items: Sequence[MissionItem]) -> None:
    for k, it in enumerate(items):
        if not isinstance(it, MissionItem):
            raise TypeError(f"item {k} is not a MissionItem: {it!r}")


# --- QGC WPL 110 -----------------------------------------------------------------------------

def format_wpl(items: Sequence[MissionItem], home: Home | None = Home()) -> str:
    """QGC WPL 110 text: a home line at index 0 (unless home is None), then the items."""
    _check_items(items)
    lines = [WPL_HEADER]
    if home is not None:
        lat, lon = round(home.lat_deg * 1e7), round(home.lon_deg * 1e7)
        lines.append("\t".join(["0", "1", str(aftc.MAV_FRAME_GLOBAL), str(aftc.MAV_CMD_NAV_WAYPOINT),
                                "0", "0", "0", "0", _xy_text(lat, "deg"), _xy_text(lon, "deg"),
                                _f32_text(home.alt_m), "1"]))
    first = len(lines) - 1
    for k, it in enumerate(items):
        kind = _xy_kind(it.frame, it.command)
        lines.append("\t".join([
            str(first + k), str(it.current), str(it.frame), str(it.command),
            *(_f32_text(p) for p in it.params),
            _xy_text(it.x, kind), _xy_text(it.y, kind), _f32_text(it.z), str(it.autocontinue)]))
    return "\n".join(lines) + "\n"


def _int_field(text: str, name: str, lo: int, hi: int) -> int:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{name} {text!r} is not an integer") from None
    if not (math.isfinite(v) and v == int(v)):
        raise ValueError(f"{name} {text!r} is not an integer")
    if not lo <= v <= hi:
        raise ValueError(f"{name} {int(v)} is out of range {lo}..{hi}")
    return int(v)


def _float_field(text: str, name: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{name} {text!r} is not a number") from None


def parse_wpl(text: str, source: str = "<wpl>", *, home_item: bool | None = None) -> MissionFile:
    """QGC WPL 110 text -> items (and the home line's position); tabs or spaces between fields.

    home_item: None = line 0 is home if it looks like one (module docstring), True = line 0
    is home, False = there is no home line.
    """
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or lines[0].split() != WPL_HEADER.split():
        got = lines[0].strip()[:40] if lines else ""
        raise MissionFileError(f"{source}: line 1: expected {WPL_HEADER!r}, got {got!r}")
    items: list[MissionItem] = []
    home: Home | None = None
    index = 0                                   # expected INDEX of the next row
    for lineno, line in enumerate(lines[1:], start=2):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):     # blank and MAVProxy's comment lines
            continue
        fields = stripped.split()
        where = f"{source}: line {lineno}"
        if len(fields) != 12:
            raise MissionFileError(f"{where}: {len(fields)} fields, expected 12 ({WPL_COLUMNS})")
        try:
            row = _parse_row(fields, index)
        except ValueError as e:
            raise MissionFileError(f"{where}: {e}") from None
        seq, frame, command, current, autocontinue, params, x, y, z = row
        looks_like_home = frame == aftc.MAV_FRAME_GLOBAL and command in _HOME_COMMANDS
        index += 1
        if seq == 0 and (looks_like_home if home_item is None else home_item):
            home = _home(row, where)
            continue
        try:
            kind = _xy_kind(frame, command)
            xi = _int_xy(x, kind, "X/LAT" if kind == "deg" else "X")
            yi = _int_xy(y, kind, "Y/LON" if kind == "deg" else "Y")
        except ValueError as e:
            raise MissionFileError(f"{where}: {e}") from None
        items.append(MissionItem(len(items), frame, command, current, autocontinue,
                                 *params, xi, yi, z, MISSION))
    return MissionFile(tuple(items), home, "wpl")


def _parse_row(f: list[str], index: int):
    seq = _int_field(f[0], "INDEX", 0, 65534)
    if seq != index:
        raise ValueError(f"INDEX {seq}, expected {index} (rows must be numbered 0, 1, 2, ...)")
    current = _int_field(f[1], "CURRENT", 0, 1)
    frame = _int_field(f[2], "FRAME", 0, 255)
    command = _int_field(f[3], "COMMAND", 0, 65535)
    params = tuple(_float_field(f[4 + i], f"P{i + 1}") for i in range(4))
    x, y = _float_field(f[8], "X/LAT"), _float_field(f[9], "Y/LON")
    z = _float_field(f[10], "Z/ALT")
    autocontinue = _int_field(f[11], "AUTOCONTINUE", 0, 1)
    return seq, frame, command, current, autocontinue, params, x, y, z


def _int_xy(value: float, kind: str, name: str) -> int:
    try:
        return _xy_from_float(value, kind)
    except ValueError as e:
        raise ValueError(f"{name} {value!r} {e}") from None


def _home(row, where: str) -> Home:
    *_, x, y, z = row
    if not (math.isfinite(x) and math.isfinite(y)):
        raise MissionFileError(f"{where}: home line: latitude and longitude must be finite")
    try:     # to the degE7 it stands for (the quarter-degE7 offset of our writer goes away)
        return Home(round(x * 1e7) / 1e7, round(y * 1e7) / 1e7, z)
    except ValueError as e:
        raise MissionFileError(f"{where}: home line: {e}") from None


# --- QGroundControl .plan --------------------------------------------------------------------

def format_plan(items: Sequence[MissionItem], home: Home = Home(), *,
                firmware_type: int = aftc.MAV_AUTOPILOT_GENERIC,
                vehicle_type: int = aftc.MAV_TYPE_QUADROTOR,
                cruise_speed: float = 15.0, hover_speed: float | None = None) -> str:
    """A QGroundControl plan (what QGC writes). hover_speed None: the first DO_CHANGE_SPEED's
    speed (QGC's time estimates), else QGC's default 5 m/s."""
    _check_items(items)
    if hover_speed is None:
        hover_speed = next((it.param2 for it in items if it.command == aftc.MAV_CMD_DO_CHANGE_SPEED
                            and math.isfinite(it.param2) and it.param2 > 0), 5.0)
    out, modes = [], set()
    for k, it in enumerate(items):
        kind = _xy_kind(it.frame, it.command)
        xy = [it.x, it.y] if kind == "int" else [float(_xy_text(v, kind)) for v in (it.x, it.y)]
        entry = {"type": "SimpleItem", "command": it.command, "frame": it.frame,
                 "params": [*(_f32(p) for p in it.params), *xy, _f32(it.z)],
                 "autoContinue": bool(it.autocontinue), "doJumpId": k + 1}
        if kind == "deg":
            mode = _ALT_MODE[it.frame]
            modes.add(mode)
            entry.update({"AMSLAltAboveTerrain": None, "Altitude": _f32(it.z), "AltitudeMode": mode})
        out.append(entry)
    plan = {
        "fileType": "Plan", "version": 1, "groundStation": "aftc-sitl",
        "mission": {
            "version": 2, "firmwareType": firmware_type, "vehicleType": vehicle_type,
            "cruiseSpeed": cruise_speed, "hoverSpeed": _f32(hover_speed),
            "globalPlanAltitudeMode": modes.pop() if len(modes) == 1 else (1 if not modes else 0),
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m],
            "items": out,
        },
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
    }
    return json.dumps(plan, indent=4, sort_keys=True, allow_nan=False) + "\n"


def _need(obj, key: str, kind, where: str):
    if not isinstance(obj, dict) or key not in obj:
        raise MissionFileError(f"{where}: missing {key!r}")
    value = obj[key]
    if kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind)
    if not ok:
        raise MissionFileError(f"{where}: {key!r} must be {_KIND_NAMES.get(kind, kind.__name__)}, "
                               f"got {json.dumps(value)[:40]}")
    return value


_KIND_NAMES = {int: "an integer", float: "a number", list: "a list", dict: "an object",
               str: "a string", bool: "true or false"}


def parse_plan(text: str, source: str = "<plan>") -> MissionFile:
    """A QGroundControl plan -> its SimpleItems as items, plannedHomePosition as home."""
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionFileError(f"{source}: line {e.lineno}: invalid JSON: {e.msg}") from None
    if not isinstance(plan, dict):
        raise MissionFileError(f"{source}: not a QGroundControl plan (a JSON object is expected)")
    if plan.get("fileType") != "Plan":
        raise MissionFileError(f"{source}: not a QGroundControl plan (fileType is "
                               f"{json.dumps(plan.get('fileType'))}, expected \"Plan\")")
    if plan.get("version") != 1:
        raise MissionFileError(f"{source}: plan version {json.dumps(plan.get('version'))} "
                               "is not supported (1 is)")
    mission = _need(plan, "mission", dict, source)
    if mission.get("version") != 2:
        raise MissionFileError(f"{source}: mission version {json.dumps(mission.get('version'))} is "
                               "not supported (2 is: open and save the plan in a recent QGroundControl)")
    raw_items = _need(mission, "items", list, f"{source}: mission")
    home = None
    if "plannedHomePosition" in mission:
        hp = mission["plannedHomePosition"]
        if not (isinstance(hp, list) and len(hp) == 3
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in hp)):
            raise MissionFileError(f"{source}: mission.plannedHomePosition must be [lat, lon, alt]")
        try:
            home = Home(*map(float, hp))
        except ValueError as e:
            raise MissionFileError(f"{source}: mission.plannedHomePosition: {e}") from None
    items = tuple(_plan_item(raw, k, f"{source}: mission.items[{k}]") for k, raw in enumerate(raw_items))
    return MissionFile(items, home, "plan", _ignored(plan, source))


def _plan_item(raw, k: int, where: str) -> MissionItem:
    kind = _need(raw, "type", str, where)
    if kind == "ComplexItem":
        name = raw.get("complexItemType", "?")
        raise MissionFileError(f"{where}: ComplexItem {name!r} is not supported: only SimpleItems "
                               "(in QGroundControl, convert it to waypoints first)")
    if kind != "SimpleItem":
        raise MissionFileError(f"{where}: unknown item type {kind!r} (SimpleItem expected)")
    command = _need(raw, "command", int, where)
    frame = _need(raw, "frame", int, where)
    if not 0 <= command <= 65535:
        raise MissionFileError(f"{where}: command {command} is out of range 0..65535")
    if not 0 <= frame <= 255:
        raise MissionFileError(f"{where}: frame {frame} is out of range 0..255")
    params = _need(raw, "params", list, where)
    if len(params) != 7 or not all(p is None or (isinstance(p, (int, float)) and not isinstance(p, bool))
                                   for p in params):
        raise MissionFileError(f"{where}: params must be a list of 7 numbers or null, got "
                               f"{json.dumps(params)[:60]}")
    auto = raw.get("autoContinue", True)
    if auto not in (True, False, 0, 1):
        raise MissionFileError(f"{where}: 'autoContinue' must be true or false, got {json.dumps(auto)}")
    if "doJumpId" in raw:
        _need(raw, "doJumpId", int, where)
    p = [math.nan if v is None else float(v) for v in params]
    xy_kind = _xy_kind(frame, command)
    xy = []
    for i, name in ((4, "param5 (latitude)" if xy_kind == "deg" else "param5"),
                    (5, "param6 (longitude)" if xy_kind == "deg" else "param6")):
        try:
            xy.append(_xy_from_float(p[i], xy_kind))
        except ValueError as e:
            raise MissionFileError(f"{where}: {name} {params[i]!r} {e}") from None
    return MissionItem(k, frame, command, 0, int(auto), p[0], p[1], p[2], p[3], xy[0], xy[1], p[6], MISSION)


def _ignored(plan: dict, source: str) -> tuple[str, ...]:
    notes = []
    fence = plan.get("geoFence")
    if isinstance(fence, dict):
        n = sum(len(fence.get(k) or []) for k in ("polygons", "circles") if isinstance(fence.get(k), list))
        if n:
            notes.append(f"{source}: geofence ({n} shapes) ignored: this vehicle stores no fence")
    rally = plan.get("rallyPoints")
    if isinstance(rally, dict) and isinstance(rally.get("points"), list) and rally["points"]:
        notes.append(f"{source}: {len(rally['points'])} rally points ignored: this vehicle stores none")
    return tuple(notes)


# --- files -----------------------------------------------------------------------------------

def format_of(path: str | os.PathLike[str]) -> str | None:
    """'wpl' or 'plan' from the file's suffix, None if the suffix does not say."""
    return SUFFIXES.get(Path(path).suffix.lower())


def sniff_format(text: str) -> str | None:
    head = text.lstrip("\ufeff \t\r\n")
    if head.split(None, 2)[:2] == ["QGC", "WPL"]:
        return "wpl"
    if head.startswith("{"):
        return "plan"
    return None


def read_mission(path: str | os.PathLike[str], *, format: str | None = None,
                 home_item: bool | None = None) -> MissionFile:
    """Read a WPL or plan file; the format is given, else sniffed from the content, else the suffix."""
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise MissionFileError(f"{path}: not a text file") from None
    except OSError as e:
        raise MissionFileError(f"{path}: cannot read: {e.strerror or e}") from None
    fmt = format or sniff_format(text) or format_of(path)
    if fmt == "wpl":
        return parse_wpl(text, str(path), home_item=home_item)
    if fmt == "plan":
        return parse_plan(text, str(path))
    if fmt is None:
        raise MissionFileError(f"{path}: neither a QGC WPL 110 file nor a QGroundControl plan")
    raise ValueError(f"unknown mission file format {fmt!r}: choose one of {FORMATS}")


def read_items(path: str | os.PathLike[str], **kwargs) -> tuple[MissionItem, ...]:
    return read_mission(path, **kwargs).items


def mission_text(items: Iterable[MissionItem], format: str, home: Home | None = Home()) -> str:
    items = tuple(items)
    if format == "wpl":
        return format_wpl(items, home)
    if format == "plan":
        return format_plan(items, home if home is not None else Home())
    raise ValueError(f"unknown mission file format {format!r}: choose one of {FORMATS}")


def write_mission(path: str | os.PathLike[str], items: Iterable[MissionItem], *,
                  format: str | None = None, home: Home | None = Home()) -> str:
    """Write atomically; format None: from the suffix (.plan -> plan, anything else -> WPL).
    Returns the format written."""
    fmt = format or format_of(path) or "wpl"
    write_atomic(path, mission_text(items, fmt, home))
    return fmt
