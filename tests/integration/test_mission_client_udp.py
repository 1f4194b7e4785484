"""Ground side of the mission protocol over UDP against the real autopilot: the library and
the `aftc mission` CLI."""
from __future__ import annotations

import argparse
import sys
import time

import pytest

from firmware_py.core.trajectories import Square
from firmware_py.frames import Home
from gcs_scripts.cli import mission as cmd_mission
from gcs_scripts.link import mission_client
from gcs_scripts.link.mission_files import read_mission, write_mission
from gcs_scripts.link.missions import helix_mission, square_mission

from sitl import free_ports, sitl
from mission_asserts import assert_same_items


# --- real processes over UDP -------------------------------------------------------------------

@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    """The autopilot alone (missions need no plant): its GCS link on the harness's connection,
    its API link free for the CLI."""
    with sitl(tmp_path_factory.mktemp("mission"), with_sim=False) as s:
        yield s


def test_upload_and_download_helix_over_udp(vehicle):
    s = vehicle
    items = helix_mission()
    events = []
    up = mission_client.upload(s.conn, items, s.sysid, timeout=20.0, on_event=events.append)
    assert up.ok, up.reason
    assert events[-1].done == events[-1].total == len(items)
    down = mission_client.download(s.conn, s.sysid, timeout=20.0)
    assert down.ok, down.reason
    assert_same_items(down.items, items)
    home = mission_client.request_home(s.conn, s.sysid)
    assert home == Home()


def aftc_mission(argv: list[str], capsys) -> tuple[int, str, str]:
    """`aftc mission ...` as cli.main runs a sub-command: UserError -> one line, exit 2."""
    from gcs_scripts.cli.main import UserError
    ap = argparse.ArgumentParser(prog="aftc")
    cmd_mission.add_parser(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args(["mission", *argv])
    try:
        rc = args.func(args)
    except UserError as e:
        print(f"aftc: error: {e}", file=sys.stderr)
        rc = 2
    out, err = capsys.readouterr()
    return rc, out, err


def test_cli_upload_download_clear(vehicle, tmp_path, capsys):
    s = vehicle
    link = ["--connect", f"udpin:127.0.0.1:{s.ports['api']}", "--sysid", str(s.sysid), "--timeout", "5"]
    rc, out, err = aftc_mission(["upload", "square", "--side", "4", "--height", "3", "--land", *link], capsys)
    assert (rc, err) == (0, ""), err
    want = square_mission(square=Square(side=4.0, height=3.0), land=True)
    assert out == f"uploading {len(want)} items (square) to vehicle 1 ... accepted\n"
    for name in ("m.plan", "m.waypoints"):
        rc, out, err = aftc_mission(["download", str(tmp_path / name), *link], capsys)
        assert (rc, err) == (0, ""), err                     # "" : the vehicle's home was heard
        assert out.splitlines()[0] == f"downloading the mission of vehicle 1 ... {len(want)} items"
        m = read_mission(tmp_path / name)
        assert m.home == Home()
        assert_same_items(m.items, want)
    # for MAVProxy's `wp load`: no home line, line 0 is the first item
    rc, out, err = aftc_mission(["download", str(tmp_path / "mp.txt"), "--no-home-line", *link], capsys)
    assert rc == 0, err
    assert (tmp_path / "mp.txt").read_text().splitlines()[1].split("\t")[3] == str(want[0].command)
    assert_same_items(read_mission(tmp_path / "mp.txt", home_item=False).items, want)
    # a file back up (the helix, written by us), then clear
    write_mission(tmp_path / "helix.waypoints", helix_mission(duration_s=30.0))
    rc, out, err = aftc_mission(["upload", str(tmp_path / "helix.waypoints"), *link], capsys)
    assert rc == 0 and out.endswith("accepted\n"), err
    rc, out, err = aftc_mission(["clear", *link], capsys)
    assert (rc, out) == (0, "clearing the mission of vehicle 1 ... cleared\n"), err
    rc, out, err = aftc_mission(["download", str(tmp_path / "empty.plan"), *link], capsys)
    assert rc == 0 and read_mission(tmp_path / "empty.plan").items == ()


def test_cli_vehicle_refuses_an_item(vehicle, tmp_path, capsys):
    s = vehicle
    path = tmp_path / "bad.waypoints"
    path.write_text("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47.39\t8.54\tnan\t1\n")
    rc, out, err = aftc_mission(["upload", str(path), "--connect", f"udpin:127.0.0.1:{s.ports['api']}",
                                 "--timeout", "5"], capsys)
    assert rc == 2 and out.endswith("failed\n")
    assert err == "aftc: error: vehicle 1 refused item 0: MAV_MISSION_INVALID_PARAM7\n"


def test_cli_errors(tmp_path, capsys):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t47.39\t8.54\t10\n")
    port = free_ports(1)[0]
    link = ["--connect", f"udpin:127.0.0.1:{port}", "--timeout", "1"]
    rc, out, err = aftc_mission(["upload", str(bad), *link], capsys)
    assert rc == 2 and out == "" and err == f"aftc: error: {bad}: line 2: 11 fields, expected 12 " \
        "(INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X/LAT Y/LON Z/ALT AUTOCONTINUE)\n"
    for argv, what in ((["upload", "helix", "--side", "3"], "--side cannot be used with the helix"),
                       (["upload", "helix", "--step-deg", "120"], "helix: helix step must be within"),
                       (["upload", str(tmp_path / "nope.plan")], "no such file"),
                       (["download", str(tmp_path / "m.json")], "cannot tell the format")):
        rc, out, err = aftc_mission([*argv, *link], capsys)
        assert rc == 2 and what in err and err.count("\n") == 1, err
    start = time.monotonic()
    rc, out, err = aftc_mission(["clear", *link], capsys)
    assert time.monotonic() - start < 2.5
    assert (rc, err) == (2, f"aftc: error: no vehicle (sysid 1) heard on udpin:127.0.0.1:{port} within 1 s\n")
