"""Ground side of the mission protocol: against the vehicle machine with a fake clock and a
lossy link, then over UDP against the real autopilot, library and `aftc mission` CLI."""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

import pytest

from firmware_py.core.trajectories import Square
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MissionProtocol
from gcs_scripts import cmd_mission, mission_client
from gcs_scripts.mission_client import MissionClient, result_name
from gcs_scripts.mission_files import read_mission, write_mission
from gcs_scripts.missions import helix_mission, square_mission

from mavlink_link import Link
from sitl import free_ports, sitl
from test_mission_files import assert_same_items

VEHICLE = (1, 1)
GCS = (255, 190)
TIMEOUT = 1.5
RETRIES = 5


def sixty_items():
    items = helix_mission(step_deg=9.8)            # DO_CHANGE_SPEED + 59 waypoints
    assert len(items) == 60
    return items


def pump(client: MissionClient, vehicle: MissionProtocol, up: Link, down: Link,
         now: float = 0.0, limit: float = 600.0) -> float:
    """Deliver both ways until quiet, then jump the fake clock to the next deadline."""
    while not client.done and now < limit:
        moved = True
        while moved and not client.done:
            to_vehicle = up.carry(client.messages_to_send(now))
            to_client = down.carry(vehicle.messages_to_send(now))
            for m in to_vehicle:
                vehicle.receive(m, now)
            for m in to_client:
                client.receive(m, now)
            moved = bool(to_vehicle or to_client)
        timers = [t for t in (client.get_timer(), vehicle.get_timer()) if t is not None]
        if client.done or not timers:
            break
        now = max(now, min(timers))
        vehicle.handle_timer(now)
        client.handle_timer(now)
    for m in down.carry(vehicle.messages_to_send(now)):   # what the vehicle still had to say
        client.receive(m, now)
    return now


def drain(vehicle: MissionProtocol) -> list:
    events = []
    while (e := vehicle.next_event()) is not None:
        events.append(e)
    return events


# --- in-process: the vehicle's machine, fake clock --------------------------------------------

@pytest.mark.parametrize("seed", range(6))
def test_upload_and_download_sixty_items_with_20_percent_loss(seed):
    items = sixty_items()
    vehicle = MissionProtocol(*VEHICLE)
    up, down = Link(GCS, loss=0.2, seed=seed), Link(VEHICLE, loss=0.2, seed=1000 + seed)
    client = MissionClient.upload(VEHICLE, items, 0.0, own=GCS)
    now = pump(client, vehicle, up, down)
    assert client.result.ok, client.result.reason
    assert up.dropped and down.dropped
    assert_same_items(vehicle.items, items)
    # the download starts while the vehicle may still wait for a lost ack: allowed, same partner
    client = MissionClient.download(VEHICLE, now + 0.1, own=GCS)
    pump(client, vehicle, up, down, now + 0.1)
    assert client.result.ok, client.result.reason
    assert_same_items(client.result.items, items)


def test_upload_download_clear_without_loss_send_no_more_than_needed():
    items = sixty_items()
    vehicle = MissionProtocol(*VEHICLE)
    up, down = Link(GCS), Link(VEHICLE)
    client = MissionClient.upload(VEHICLE, items, 0.0, own=GCS)
    events = []
    while not client.done:
        pump(client, vehicle, up, down)
    while (e := client.next_event()) is not None:
        events.append(e)
    assert client.sends == 61 and [e.done for e in events] == list(range(1, 61))
    client = MissionClient.download(VEHICLE, 0.0, own=GCS)
    pump(client, vehicle, up, down)
    assert client.sends == 62 and len(client.result.items) == 60           # list, 60 requests, ack
    client = MissionClient.clear(VEHICLE, 0.0, own=GCS)
    pump(client, vehicle, up, down)
    assert client.result.ok and vehicle.items == ()
    client = MissionClient.download(VEHICLE, 0.0, own=GCS)
    pump(client, vehicle, up, down)
    assert client.result.ok and client.result.items == ()


@pytest.mark.parametrize("operation,message", [
    ("upload", "no answer from vehicle 1 to MISSION_COUNT (6 tries, 1.5 s apart)"),
    ("download", "no answer from vehicle 1 to MISSION_REQUEST_LIST (6 tries, 1.5 s apart)"),
    ("clear", "no answer from vehicle 1 to MISSION_CLEAR_ALL (6 tries, 1.5 s apart)"),
])
def test_a_vehicle_that_never_answers(operation, message):
    client = MissionClient(operation, VEHICLE, 0.0, items=sixty_items(), own=GCS,
                           timeout_s=TIMEOUT, max_retries=RETRIES)
    sent, now = client.messages_to_send(0.0), 0.0
    while not client.done:
        now = client.get_timer()
        client.handle_timer(now)
        sent += client.messages_to_send(now)
    assert not client.result.ok and client.result.reason == message
    assert len(sent) == RETRIES + 1 and len({m.get_type() for m in sent}) == 1
    assert now == pytest.approx((RETRIES + 1) * TIMEOUT)
    assert client.get_timer() is None


def test_vehicle_refusal_names_the_item_and_the_result():
    items = list(sixty_items())
    items[3] = dataclasses.replace(items[3], z=math.nan)
    vehicle = MissionProtocol(*VEHICLE)
    client = MissionClient.upload(VEHICLE, items, 0.0, own=GCS)
    pump(client, vehicle, Link(GCS), Link(VEHICLE))
    assert client.result.reason == "vehicle 1 refused item 3: MAV_MISSION_INVALID_PARAM7"
    assert client.result.result == aftc.MAV_MISSION_INVALID_PARAM7
    assert vehicle.items == ()
    vehicle = MissionProtocol(*VEHICLE, capacity=10)
    client = MissionClient.upload(VEHICLE, items, 0.0, own=GCS)
    pump(client, vehicle, Link(GCS), Link(VEHICLE))
    assert client.result.reason == "vehicle 1 refused the mission of 60 items: MAV_MISSION_NO_SPACE"
    assert result_name(aftc.MAV_MISSION_DENIED) == "MAV_MISSION_DENIED"


def test_download_stall_cancels_and_says_where():
    vehicle = MissionProtocol(*VEHICLE)
    vehicle._items = tuple(sixty_items())
    up, down = Link(GCS), Link(VEHICLE)
    client = MissionClient.download(VEHICLE, 0.0, own=GCS)
    for m in up.carry(client.messages_to_send(0.0)):
        vehicle.receive(m, 0.0)
    for m in down.carry(vehicle.messages_to_send(0.0)):
        client.receive(m, 0.0)                   # the COUNT; from now on the vehicle is gone
    now = 0.0
    while not client.done:
        now = client.get_timer()
        client.handle_timer(now)
    out = client.messages_to_send(now)
    assert client.result.reason == ("download stalled: vehicle 1 did not send item 0 of 60 "
                                    "(6 tries, 1.5 s apart)")
    assert out[-1].get_type() == "MISSION_ACK" and out[-1].type == aftc.MAV_MISSION_OPERATION_CANCELLED


def test_stale_and_foreign_messages_are_ignored():
    items = sixty_items()[:3]
    client = MissionClient.upload(VEHICLE, items, 0.0, own=GCS)
    client.messages_to_send(0.0)
    down, other = Link(VEHICLE), Link((2, 1))
    accepted = aftc.MAVLink_mission_ack_message(*GCS, aftc.MAV_MISSION_ACCEPTED, 0)
    client.receive(down.carry([accepted])[0], 0.1)             # an older transfer's ack
    refused = aftc.MAVLink_mission_ack_message(*GCS, aftc.MAV_MISSION_DENIED, 0)
    client.receive(other.carry([refused])[0], 0.1)             # another vehicle
    to_other_gcs = aftc.MAVLink_mission_ack_message(254, 190, aftc.MAV_MISSION_DENIED, 0)
    client.receive(down.carry([to_other_gcs])[0], 0.1)         # addressed to another GCS
    fence = aftc.MAVLink_mission_ack_message(*GCS, aftc.MAV_MISSION_DENIED, aftc.MAV_MISSION_TYPE_FENCE)
    client.receive(down.carry([fence])[0], 0.1)
    assert not client.done
    # a legacy MISSION_REQUEST is answered with MISSION_ITEM_INT
    legacy = aftc.MAVLink_mission_request_message(*GCS, 2, 0)
    client.receive(down.carry([legacy])[0], 0.2)
    (reply,) = client.messages_to_send(0.2)
    assert reply.get_type() == "MISSION_ITEM_INT" and reply.seq == 2
    client.receive(down.carry([accepted])[0], 0.3)             # now the last item was sent
    assert client.result.ok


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
    from gcs_scripts.cli import UserError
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
