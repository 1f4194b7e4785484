"""Mission files: QGC WPL 110 and QGroundControl .plan, to and from MissionItems (no processes)."""
from __future__ import annotations

import dataclasses
import json
import math

import pytest

from firmware_py.core.trajectories import Square
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MissionItem
from gcs_scripts.link.mission_files import (
    MissionFileError, format_of, format_plan, format_wpl, parse_plan, parse_wpl, read_mission,
    write_mission,
)
from gcs_scripts.link.missions import helix_mission, square_mission
from mission_asserts import assert_same_items

HOMES = [Home(), Home(-33.8688197, -70.6692655, 520.0)]
HOME_IDS = ["zurich", "south-west"]


def missions(home: Home) -> dict[str, tuple[MissionItem, ...]]:
    return {"helix": helix_mission(home=home), "square": square_mission(home=home, land=True)}


# --- round trips -------------------------------------------------------------------------------

@pytest.mark.parametrize("home", HOMES, ids=HOME_IDS)
@pytest.mark.parametrize("name", ["helix", "square"])
def test_wpl_round_trip(home, name):
    items = missions(home)[name]
    text = format_wpl(items, home)
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110" and len(lines) == len(items) + 2
    assert all(len(line.split("\t")) == 12 for line in lines[1:])
    assert lines[1].split("\t")[:4] == ["0", "1", "0", "16"]              # the home line
    m = parse_wpl(text, "m.waypoints")
    assert m.home == Home(round(home.lat_deg * 1e7) / 1e7, round(home.lon_deg * 1e7) / 1e7, home.alt_m)
    assert_same_items(m.items, items)
    # and without the home line, every line is an item (our missions start with DO_CHANGE_SPEED)
    assert_same_items(parse_wpl(format_wpl(items, None), "m.waypoints").items, items)


@pytest.mark.parametrize("home", HOMES, ids=HOME_IDS)
@pytest.mark.parametrize("name", ["helix", "square"])
def test_plan_round_trip(home, name):
    items = missions(home)[name]
    text = format_plan(items, home)
    plan = json.loads(text)
    assert (plan["fileType"], plan["version"], plan["mission"]["version"]) == ("Plan", 1, 2)
    assert plan["mission"]["plannedHomePosition"] == [home.lat_deg, home.lon_deg, home.alt_m]
    assert {"geoFence", "rallyPoints", "groundStation"} <= plan.keys()
    first_wp = next(e for e in plan["mission"]["items"] if e["command"] == aftc.MAV_CMD_NAV_WAYPOINT)
    assert first_wp["params"][3] is None                                  # NaN yaw, as QGC writes it
    assert first_wp["AltitudeMode"] == 1 and first_wp["AMSLAltAboveTerrain"] is None
    assert [e["doJumpId"] for e in plan["mission"]["items"]] == list(range(1, len(items) + 1))
    m = parse_plan(text, "m.plan")
    assert m.home == home and m.format == "plan" and m.notes == ()
    assert_same_items(m.items, items)


def test_files_by_suffix_and_content(tmp_path):
    items = square_mission(land=True)
    for name, fmt in (("a.plan", "plan"), ("a.waypoints", "wpl"), ("a.txt", "wpl")):
        assert write_mission(tmp_path / name, items) == fmt == format_of(name)
        assert_same_items(read_mission(tmp_path / name).items, items)
    # the content decides over the suffix when reading
    (tmp_path / "plan.txt").write_text(format_plan(items))
    assert read_mission(tmp_path / "plan.txt").format == "plan"
    assert format_of("m.json") is None


def test_latitude_survives_truncating_readers():
    """QGC, Mission Planner and MAVProxy make degE7 with int(deg * 1e7)."""
    items = helix_mission(home=HOMES[1]) + helix_mission()
    for line in format_wpl(items, None).splitlines()[1:]:
        f = line.split("\t")
        if f[2] == "6":
            it = items[int(f[0])]
            assert int(float(f[8]) * 1e7) == it.x and int(float(f[9]) * 1e7) == it.y
            assert round(float(f[8]) * 1e7) == it.x


# --- other ground stations' files ---------------------------------------------------------------

def test_mavproxy_loads_our_wpl_as_the_mission():
    """pymavlink's MAVWPLoader (MAVProxy's `wp load`) reads our file; MAVProxy's own conversion
    gives exactly our MISSION_ITEM_INTs (item 0 of the loader is the home line)."""
    from pymavlink import mavwp
    mip = pytest.importorskip("MAVProxy.modules.lib.mission_item_protocol")

    class _Module:
        has_location = mip.MissionItemProtocolModule.has_location

    from gcs_scripts.link.connection import use_dialect
    use_dialect()
    items = helix_mission(home=HOMES[1]) + square_mission(land=True)
    items = tuple(dataclasses.replace(it, seq=k) for k, it in enumerate(items))
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "m.waypoints"
        write_mission(path, items, home=HOMES[1])
        assert loader.load(str(path)) == len(items) + 1
    sent = [mip.MissionItemProtocolModule.wp_to_mission_item_int(_Module(), loader.wp(k + 1))
            for k in range(len(items))]
    got = [MissionItem.from_message(m) for m in sent]
    assert_same_items([dataclasses.replace(g, seq=k) for k, g in enumerate(got)], items)


@pytest.mark.parametrize("with_home", [True, False], ids=["arducopter-home", "no-home"])
def test_wpl_written_by_mavwp(tmp_path, with_home):
    """MAVProxy's `wp save` (MAVWPLoader.save, '%f': 6 decimals, about 0.1 m) reads as the same
    items: with ArduPilot's home as item 0, or from a vehicle like ours whose item 0 is a
    DO_CHANGE_SPEED."""
    from pymavlink import mavwp
    from gcs_scripts.link.connection import use_dialect
    use_dialect()
    home = HOMES[1]
    items = square_mission(home=home, land=True)
    loader = mavwp.MAVWPLoader(target_system=1, target_component=1)
    if with_home:
        loader.add(aftc.MAVLink_mission_item_message(1, 1, 0, aftc.MAV_FRAME_GLOBAL, aftc.MAV_CMD_NAV_WAYPOINT,
                                                     1, 1, 0, 0, 0, 0, home.lat_deg, home.lon_deg, home.alt_m))
    for it in items:
        deg = it.frame != aftc.MAV_FRAME_MISSION
        loader.add(aftc.MAVLink_mission_item_message(
            1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue, *it.params,
            it.x / 1e7 if deg else it.x, it.y / 1e7 if deg else it.y, it.z))
    path = tmp_path / "saved.txt"
    loader.save(str(path))
    m = read_mission(path)
    assert (m.home is not None) == with_home
    assert_same_items(m.items, items, xy_tol=5, float_tol=1e-6)


MISSION_PLANNER = """QGC WPL 110
0\t1\t0\t16\t0\t0\t0\t0\t-35.363262\t149.165237\t584.090000\t1
1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t-35.36326200\t149.16523700\t20.000000\t1
2\t0\t3\t16\t0.00000000\t0.00000000\t0.00000000\t0.00000000\t-35.36234540\t149.16497190\t20.000000\t1
3 0 3 178 0 5 -1 0 0 0 0 1
4\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1
"""


def test_mission_planner_file():
    """Line 0 is the home; fields may be separated by spaces; CRLF and a BOM are fine."""
    m = parse_wpl("\ufeff" + MISSION_PLANNER.replace("\n", "\r\n"), "mp.waypoints")
    assert m.home == Home(-35.363262, 149.165237, 584.09)
    assert [it.command for it in m.items] == [22, 16, 178, 21]
    assert [it.seq for it in m.items] == [0, 1, 2, 3]
    assert (m.items[1].x, m.items[1].y, m.items[1].z) == (-353623454, 1491649719, 20.0)
    assert (m.items[2].param2, m.items[2].x) == (5.0, 0)       # DO_CHANGE_SPEED: no location
    # told there is no home line, line 0 is an item
    assert len(parse_wpl(MISSION_PLANNER, "mp", home_item=False).items) == 5
    assert parse_wpl(MISSION_PLANNER, "mp", home_item=False).home is None


def test_home_item_true_drops_line_0_whatever_it_is():
    items = square_mission()
    m = parse_wpl(format_wpl(items, None), "m", home_item=True)
    assert_same_items(m.items, [dataclasses.replace(it, seq=k) for k, it in enumerate(items[1:])])


QGC_PLAN = {
    "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
    "geoFence": {"circles": [], "polygons": [{"inclusion": True, "polygon": [[47.39, 8.54], [47.4, 8.54], [47.4, 8.55]], "version": 1}], "version": 2},
    "rallyPoints": {"points": [[47.398, 8.546, 20]], "version": 2},
    "mission": {
        "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
        "plannedHomePosition": [47.3977419, 8.5455938, 488.003], "vehicleType": 2, "version": 2,
        "items": [
            {"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 1, "autoContinue": True,
             "command": 22, "doJumpId": 1, "frame": 3, "params": [0, 0, 0, None, 47.3977419, 8.5455938, 50],
             "type": "SimpleItem"},
            {"autoContinue": True, "command": 178, "doJumpId": 2, "frame": 2,
             "params": [1, 3, -1, 0, 0, 0, 0], "type": "SimpleItem"},
            {"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 1, "autoContinue": True,
             "command": 16, "doJumpId": 3, "frame": 3, "params": [0, 0, 0, None, 47.3987419, 8.5465938, 50],
             "type": "SimpleItem"},
            {"autoContinue": True, "command": 20, "doJumpId": 4, "frame": 2,
             "params": [0, 0, 0, 0, 0, 0, 0], "type": "SimpleItem"},
        ],
    },
}


def test_qgc_plan():
    m = parse_plan(json.dumps(QGC_PLAN), "qgc.plan")
    assert m.home == Home(47.3977419, 8.5455938, 488.003)
    assert [it.command for it in m.items] == [22, 178, 16, 20]
    t = m.items[0]
    assert (t.frame, t.x, t.y, t.z, t.autocontinue, t.current) == (3, 473977419, 85455938, 50.0, 1, 0)
    assert math.isnan(t.param4)
    assert m.items[2].x == 473987419
    assert len(m.notes) == 2 and "geofence" in m.notes[0] and "rally" in m.notes[1]


# --- errors: one line naming the file, the line or item, and what is wrong -----------------------

GOOD = "1\t0\t3\t16\t0\t0\t0\t0\t47.39\t8.54\t10\t1"
WPL_ERRORS = [
    ("QGC WPL 100\n", "line 1", "expected 'QGC WPL 110'"),
    ("", "line 1", "expected 'QGC WPL 110'"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n1\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\n", "line 3", "11 fields, expected 12"),
    (f"QGC WPL 110\n{GOOD.replace('1', '0', 1)}\n{GOOD.replace('16', 'abc')}\n", "line 3", "COMMAND 'abc' is not an integer"),
    (f"QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n{GOOD.replace(chr(9) + '3' + chr(9), chr(9) + '300' + chr(9), 1)}\n", "line 3", "FRAME 300 is out of range 0..255"),
    ("QGC WPL 110\n0\t0\t3\t16\tx\t0\t0\t0\t1\t2\t3\t1\n", "line 2", "P1 'x' is not a number"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1000\t2\t3\t1\n", "line 2", "X/LAT 1000.0 does not fit"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\tnan\t2\t3\t1\n", "line 2", "X/LAT nan must be finite"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t2\n", "line 2", "AUTOCONTINUE 2 is out of range 0..1"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n\n# comment\n2\t0\t3\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 5", "INDEX 2, expected 1"),
    ("QGC WPL 110\n0\t0\t2\t178\t1\t5\t-1\t0\t0.5\t0\t0\t1\n", "line 2", "X 0.5 must be an integer"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t89.5\t2\t3\t1\n", "line 2", "home line: home latitude"),
]


@pytest.mark.parametrize("text,where,what", WPL_ERRORS)
def test_wpl_errors(tmp_path, text, where, what):
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(MissionFileError) as e:
        read_mission(path, format="wpl")
    msg = str(e.value)
    assert msg.startswith(f"{path}: {where}: ") and what in msg and "\n" not in msg, msg


def _plan(**changes):
    plan = json.loads(json.dumps(QGC_PLAN))
    item = plan["mission"]["items"][1]
    for key, value in changes.items():
        if value is KeyError:
            del item[key]
        else:
            item[key] = value
    return json.dumps(plan, indent=4)


PLAN_ERRORS = [
    ('{"fileType": "Plan",\n "version": 1,\n  "mission": [}', "line 3", "invalid JSON"),
    (json.dumps({"fileType": "Mission", "version": 1}), "", "fileType is \"Mission\""),
    (json.dumps({"fileType": "Plan", "version": 2}), "", "plan version 2 is not supported"),
    (json.dumps({"fileType": "Plan", "version": 1, "mission": {"version": 2}}), "mission", "missing 'items'"),
    (_plan(type="ComplexItem", complexItemType="survey"), "mission.items[1]", "ComplexItem 'survey' is not supported"),
    (_plan(type="Fancy"), "mission.items[1]", "unknown item type 'Fancy'"),
    (_plan(params=[1, 2, 3]), "mission.items[1]", "params must be a list of 7 numbers"),
    (_plan(params=[1, 2, 3, "a", 0, 0, 0]), "mission.items[1]", "params must be a list of 7 numbers"),
    (_plan(command="16"), "mission.items[1]", "'command' must be an integer"),
    (_plan(command=KeyError), "mission.items[1]", "missing 'command'"),
    (_plan(frame=999), "mission.items[1]", "frame 999 is out of range"),
    (_plan(autoContinue="yes"), "mission.items[1]", "'autoContinue' must be true or false"),
    (_plan(params=[1, 3, -1, 0, 0.5, 0, 0]), "mission.items[1]", "param5 0.5 must be an integer"),
]


@pytest.mark.parametrize("text,where,what", PLAN_ERRORS)
def test_plan_errors(tmp_path, text, where, what):
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(MissionFileError) as e:
        read_mission(path)
    msg = str(e.value)
    prefix = f"{path}: {where}: " if where else f"{path}: "
    assert msg.startswith(prefix) and what in msg and "\n" not in msg, msg


def test_unreadable_files(tmp_path):
    with pytest.raises(MissionFileError, match="cannot read"):
        read_mission(tmp_path / "missing.plan")
    (tmp_path / "junk.txt").write_text("hello\n")
    with pytest.raises(MissionFileError, match="line 1: expected 'QGC WPL 110'"):
        read_mission(tmp_path / "junk.txt")
    (tmp_path / "junk.bin").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(MissionFileError, match="neither|not a text file"):
        read_mission(tmp_path / "junk.bin")


def test_square_with_other_parameters_round_trips():
    items = square_mission(square=Square(side=3.5, height=2.25, leg_s=7.0), land=True)
    assert_same_items(parse_plan(format_plan(items), "p").items, items)
    assert_same_items(parse_wpl(format_wpl(items), "w").items, items)


def test_other_frames_and_commands_round_trip():
    """Absolute altitude, a local frame (metres), negative and zero coordinates, a command
    without a location, an unknown command in MAV_FRAME_MISSION, float32 extremes."""
    F = aftc
    items = (
        MissionItem(0, F.MAV_FRAME_GLOBAL, F.MAV_CMD_NAV_WAYPOINT, 1, 1, 0.0, 0.0, 0.0, 90.0, -899999999, -1799999999, 1234.5),
        MissionItem(1, F.MAV_FRAME_LOCAL_NED, F.MAV_CMD_NAV_WAYPOINT, 0, 0, 1e-9, 3.4e38, -0.0, 1.0, 123456, -7, -5.25),
        MissionItem(2, F.MAV_FRAME_GLOBAL_INT, F.MAV_CMD_NAV_LOITER_TIME, 0, 1, 5.0, 0.0, 2.0, math.nan, 0, 1, 10.0),
        MissionItem(3, F.MAV_FRAME_GLOBAL_RELATIVE_ALT, F.MAV_CMD_DO_SET_SERVO, 0, 1, 5.0, 1500.0, 0.0, 0.0, 0, 0, 0.0),
        MissionItem(4, F.MAV_FRAME_MISSION, 31000, 0, 1, 1.0, 2.0, 3.0, 4.0, -12, 2 ** 31 - 1, 7.0),
        MissionItem(5, F.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, F.MAV_CMD_NAV_LAND, 0, 1, 0.0, 0.0, 0.0, math.nan, 1, -1, 0.0),
    )
    wpl = format_wpl(items)
    assert "NaN" in wpl and "\t12.3456\t-0.0007\t" in wpl
    assert_same_items(parse_wpl(wpl, "w").items, items)
    plan = format_plan(items)
    modes = [e.get("AltitudeMode") for e in json.loads(plan)["mission"]["items"]]
    assert modes == [2, None, 2, None, None, 4]
    no_current = [dataclasses.replace(it, current=0) for it in items]     # a plan has no such flag
    assert_same_items(parse_plan(plan, "p").items, no_current)
