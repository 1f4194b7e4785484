"""Ground side of the mission protocol against the vehicle machine, with a fake clock and a
lossy link (over UDP against the real autopilot: tests/integration/test_mission_client_udp.py)."""
from __future__ import annotations

import dataclasses
import math

import pytest

from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MissionProtocol
from gcs_scripts.link.mission_client import MissionClient, result_name
from gcs_scripts.link.missions import helix_mission

from mavlink_link import Link
from mission_asserts import assert_same_items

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
