"""A real third-party ground station, MAVProxy (PyPI), flies the vehicle.

MAVProxy speaks its own dialect (`all`): our AFTC_* messages are unknown to it and
must be ignored, the standard ones must work. MAVProxy is on the GCS link; a pymavlink
connection on the API link checks what MAVProxy did from the vehicle's side. The
flight runs in lockstep, so a short square mission is over in seconds.

The session, as typed at MAVProxy's prompt (`mavproxy_session.mavproxy_command` gives
the command line):

    param show SMC_R_K
    param set MIS_SPEED 1.2
    param fetch MIS_SPEED
    param set MIS_STEPS 1       # the square flown as the paper's steps
    wp load square.txt          # QGC WPL 110, item 0 is the mission's first item
    wp list
    long MISSION_START          # not `mode AUTO`: for MAV_AUTOPILOT_GENERIC MAVProxy uses ArduCopter's numbers
    arm throttle
    long 52600 1 0.5 0 0        # MAV_CMD_AFTC_INJECT_MOTOR_FAULT: motor 1, 50 % loss, now
"""
from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from firmware_py.core.trajectories import Square
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.params.declarations import PARAMS
from gcs_scripts.link.connection import connect, use_dialect
from gcs_scripts.link.missions import helix_mission, square_mission
from mavproxy_session import start_mavproxy, wpl_text, write_wpl
from sitl import Sitl, free_ports, start_autopilot, start_sim, stop

SYSID = 1
SQUARE = Square(side=2.0, height=2.0, climb_s=3.0, first_corner_s=4.0, leg_s=3.0)
ARMED = aftc.MAV_MODE_FLAG_SAFETY_ARMED


def _same_item(got, want) -> bool:
    def same(a, b):
        return (math.isnan(a) and math.isnan(b)) or a == b
    return ((got.seq, got.frame, got.command, got.autocontinue, got.x, got.y)
            == (want.seq, want.frame, want.command, want.autocontinue, want.x, want.y)
            and all(same(a, b) for a, b in zip((got.param1, got.param2, got.param3, got.param4, got.z),
                                                 (*want.params, want.z))))


# ---- the QGC WPL file (no processes) ------------------------------------------------

@pytest.mark.parametrize("home", [Home(), Home(-33.8688197, -70.6692655, 520.0)], ids=["zurich", "south-west"])
def test_wpl_file_loads_back_as_the_mission_items(home):
    """What MAVProxy's `wp load` sends is exactly our items: MAVWPLoader parses the file,
    MAVProxy's own conversion (int(deg * 1e7), which truncates) makes MISSION_ITEM_INT."""
    from pymavlink import mavwp
    from MAVProxy.modules.lib.mission_item_protocol import MissionItemProtocolModule

    class _Module:                              # the one method the conversion calls
        has_location = MissionItemProtocolModule.has_location

    use_dialect()
    items = helix_mission(home=home, duration_s=20.0) + square_mission(home=home, square=SQUARE, land=True)
    items = tuple(dataclasses.replace(it, seq=k) for k, it in enumerate(items))
    text = wpl_text(items)
    assert text.splitlines()[0] == "QGC WPL 110" and len(text.splitlines()) == len(items) + 1
    assert all(len(line.split("\t")) == 12 for line in text.splitlines()[1:])
    loader = mavwp.MAVWPLoader(target_system=SYSID, target_component=1)
    with tempfile.TemporaryDirectory() as d:
        path = write_wpl(Path(d) / "m.txt", items)
        assert loader.load(str(path)) == len(items)
    sent = [MissionItemProtocolModule.wp_to_mission_item_int(_Module(), loader.wp(k)) for k in range(len(items))]
    bad = [(want, got) for want, got in zip(items, sent) if not _same_item(got, want)]
    assert not bad, bad[:2]
    # the plain 7-decimal text would not survive the truncation (why the file is written as it is)
    assert any(int(float(f"{it.y / 1e7:.7f}") * 1e7) != it.y for it in items if it.y)


# ---- the session --------------------------------------------------------------------------

@pytest.fixture
def vehicle(tmp_path):
    """Lockstep autopilot + plant; MAVProxy on the GCS link, pymavlink on the API link."""
    ports = dict(zip(("gcs", "gcs_bind", "api", "api_bind", "hil"), free_ports(5)))
    conn = connect(f"udpin:127.0.0.1:{ports['api']}")
    procs = []
    mp = None
    try:
        mp = start_mavproxy(f"udpin:127.0.0.1:{ports['gcs']}", SYSID, tmp_path / "mavproxy")
        ap = start_autopilot(tmp_path / "ap", ports, 0, True, 1.0)
        procs.append(ap)
        sim = start_sim(ports, 0, True, 1.0)
        procs.append(sim)
        s = Sitl(ap, sim, conn, SYSID, ports, tmp_path / "ap")
        assert s.recv("LOCAL_POSITION_NED", timeout=30.0) is not None, "no plant state on the API link"
        yield mp, s
    finally:
        if mp is not None:
            mp.close()
        for proc in reversed(procs):
            stop(proc)
        conn.close()


def _read_param(s: Sitl, name: str, timeout: float = 5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s.conn.mav.param_request_read_send(SYSID, 1, name.encode(), -1)
        m = s.recv("PARAM_VALUE", timeout=1.0, cond=lambda m: m.param_id == name)
        if m is not None:
            return m.param_value
    return None


def _download(s: Sitl, timeout: float = 15.0):
    """The mission over the API link, asking again while the vehicle is busy.

    MAVProxy sends no MISSION_ACK after its download (`wp list`): the vehicle ends that
    transfer at its timeout (1.5 s) and answers another GCS MAV_MISSION_DENIED until then.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        s.conn.mav.mission_request_list_send(SYSID, 1, aftc.MAV_MISSION_TYPE_MISSION)
        m = s.recv(["MISSION_COUNT", "MISSION_ACK"], timeout=2.0)
        if m is not None and m.get_type() == "MISSION_COUNT":
            break
        if m is not None:
            time.sleep(0.3)                     # DENIED: the other transfer is still open
    else:
        return None
    items = []
    while len(items) < m.count and time.monotonic() < deadline:
        s.conn.mav.mission_request_int_send(SYSID, 1, len(items), aftc.MAV_MISSION_TYPE_MISSION)
        it = s.recv("MISSION_ITEM_INT", timeout=1.0, cond=lambda it: it.seq == len(items))
        if it is not None:
            items.append(it)
    s.conn.mav.mission_ack_send(SYSID, 1, aftc.MAV_MISSION_ACCEPTED, aftc.MAV_MISSION_TYPE_MISSION)
    return items if len(items) == m.count else None


def _tlog(path: Path) -> list:
    use_dialect()
    log = mavutil.mavlink_connection(str(path))
    out = []
    while (m := log.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out.append(m)
    log.close()
    return out


@pytest.mark.timeout(180)
def test_mavproxy_flies_a_mission_through_a_motor_fault(vehicle, tmp_path):
    mp, s = vehicle
    # heartbeat and telemetry
    mp.expect(rf"^Detected vehicle {SYSID}:1 on link 0", timeout=30)
    n = int(mp.expect(r"^Received (\d+) parameters", timeout=30).group(1))
    assert n == len(PARAMS)
    att = mp.command("status ATTITUDE", r"^\d+: ATTITUDE \{.*yaw : (\S+),")
    assert math.isfinite(float(att.group(1)))
    hb = mp.command("status HEARTBEAT", r"^\d+: HEARTBEAT \{type : (\d+), autopilot : (\d+), base_mode : (\d+)")
    assert (int(hb.group(1)), int(hb.group(2))) == (aftc.MAV_TYPE_QUADROTOR, aftc.MAV_AUTOPILOT_GENERIC)
    assert not int(hb.group(3)) & ARMED

    # parameters: show, set, read back by MAVProxy and by pymavlink on the other link
    k = mp.command("param show SMC_R_K", r"^SMC_R_K\s+(\S+)")
    assert float(k.group(1)) == pytest.approx(_read_param(s, "SMC_R_K"))
    for name, value in (("MIS_SPEED", 1.2), ("MIS_STEPS", 1)):     # a float, an int32 (C-cast)
        mp.send(f"param set {name} {value}")    # silent when the vehicle echoes the value
        deadline = time.monotonic() + 10
        while (v := _read_param(s, name)) != pytest.approx(value) and time.monotonic() < deadline:
            pass
        assert v == pytest.approx(value), name
        assert float(mp.command(f"param fetch {name}", rf"^{name} = (\S+)").group(1)) == pytest.approx(value)

    # the mission: wp load uploads the file's items as they are, item 0 included
    items = square_mission(square=SQUARE, land=True)
    wpl = write_wpl(tmp_path / "square.txt", items)
    mp.command(f"wp load {wpl}", r"^Got MISSION_ACK: TYPE_MISSION: ACCEPTED", timeout=15)
    mark = mp.mark()
    mp.command("wp list", r"^Saved \d+ waypoints", timeout=15)
    listed = [line.split() for line in mp.lines[mark:] if " p1=" in line]
    assert [(int(c), int(f)) for c, f, *_ in listed] == [(it.command, it.frame) for it in items]
    assert all(round(float(lat) * 1e7) == it.x and round(float(lon) * 1e7) == it.y
               for (_, _, lat, lon, *_), it in zip(listed, items) if it.frame != aftc.MAV_FRAME_MISSION)
    got = _download(s)
    assert got is not None and len(got) == len(items)
    assert all(_same_item(g, w) for g, w in zip(got, items)), (got, items)

    # fly: start the mission (DO_SET_MODE by name does not know our modes), arm
    mp.command("long MISSION_START", r"^Got COMMAND_ACK: MISSION_START: ACCEPTED")
    armed_at = mp.mark()
    mp.command("arm throttle", r"^Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
    mp.expect(r"^ARMED$", timeout=15, since=armed_at)
    # in the air at the first corner: a motor fault, through MAVProxy's `long`
    mp.expect(r"^waypoint [2-6]$", timeout=30, since=armed_at)
    fault_at = mp.mark()
    mp.command("long 52600 1 0.5 0 0", r"COMMAND_ACK \{command : 52600, result : 0\b", timeout=15)
    mp.expect(r"^AP: Motor 1 loss \d+% detected", timeout=30, since=fault_at)
    mp.expect(r"^AP: Landing detected, disarmed", timeout=60, since=fault_at)
    mp.expect(r"^DISARMED$", timeout=15, since=fault_at)
    # landed: MAVProxy's latest EXTENDED_SYS_STATE says so (within one stream period)
    deadline = time.monotonic() + 10
    while True:
        ess = mp.command("status EXTENDED_SYS_STATE", r"^\d+: EXTENDED_SYS_STATE \{.*landed_state : (\d+)")
        if int(ess.group(1)) == aftc.MAV_LANDED_STATE_ON_GROUND or time.monotonic() > deadline:
            break
        time.sleep(0.2)                          # the next ESS is one stream period away
    assert int(ess.group(1)) == aftc.MAV_LANDED_STATE_ON_GROUND
    hb = mp.command("status HEARTBEAT", r"^\d+: HEARTBEAT \{.*base_mode : (\d+)")
    assert not int(hb.group(1)) & ARMED
    mp.close()

    # the tlog MAVProxy wrote (issue 4 plots it): the whole flight, our messages included
    msgs = [m for m in _tlog(mp.tlog) if (m.get_srcSystem(), m.get_srcComponent()) == (SYSID, 1)]
    kinds = {m.get_type() for m in msgs}
    assert {"HEARTBEAT", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "AFTC_FAULT_STATUS"} <= kinds
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("Motor 1 loss") for t in texts) and "Landing detected, disarmed" in texts
    armed = [bool(m.base_mode & ARMED) for m in msgs if m.get_type() == "HEARTBEAT"]
    assert True in armed and armed[-1] is False
    landed = [m.landed_state for m in msgs if m.get_type() == "EXTENDED_SYS_STATE"]
    # (failed once in a full run, passed alone and under load: the message says what was logged)
    assert aftc.MAV_LANDED_STATE_IN_AIR in landed and landed[-1] == aftc.MAV_LANDED_STATE_ON_GROUND, (
        f"EXTENDED_SYS_STATE landed states in MAVProxy's log, in order of first appearance: "
        f"{dict.fromkeys(landed)}; {len(landed)} of them among {len(msgs)} messages")
    top = max(m.relative_alt for m in msgs if m.get_type() == "GLOBAL_POSITION_INT") / 1000
    assert top == pytest.approx(SQUARE.height, abs=0.5)
    fault = [m for m in msgs if m.get_type() == "AFTC_FAULT_STATUS"]
    assert fault[-1].detected and fault[-1].loss_estimate[0] > 0.3

