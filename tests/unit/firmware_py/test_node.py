"""The autopilot node and the plant's HIL server without sockets: fake clock, lossy link.

Lockstep makes a flight independent of the link: losing datagrams costs resends,
never a different trajectory.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.airframe import load_airframe
from firmware_py.node import AutopilotNode, NodeConfig
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.link import Link
from firmware_py.mavlink.params import ParamTable
from firmware_py.params.declarations import PARAMS
from sim_bridge.hil.server import HilServer
from sim_bridge.plant.plant import Plant

GCS = ("127.0.0.1", 14550)
PLANT = ("127.0.0.1", 40000)


def run(drop: float, periods: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    af = load_airframe()
    gcs_link = Link("gcs", 1, 1, 0, GCS)
    node = AutopilotNode(NodeConfig(1, True, af, Home()), ParamTable(PARAMS), [gcs_link],
                         Link("hil", 1, 1, 2, None), 0.0, 1.7e9)
    plant = Plant(af)
    server = HilServer(plant, 1, True)
    gcs = aftc.MAVLink(None, 255, 190)
    wall = 0.0
    server.start(wall)
    lost = 0
    trace = {}
    takeoff_sent = False
    while plant.time_usec < periods * 2000 and wall < 600:
        wall += 1e-4
        moved = False
        for frame in server.datagrams_to_send(wall):
            moved = True
            if rng.random() < drop:
                lost += 1
                continue
            node.receive_hil(frame, PLANT, wall)
        for link, frame, dest in node.datagrams_to_send():
            if link.name != "hil":
                continue
            moved = True
            if rng.random() < drop:
                lost += 1
                continue
            server.receive_datagram(frame, wall)
        trace[plant.time_usec] = plant.state
        if not takeoff_sent and node.vehicle.x is not None:
            cmd = aftc.MAVLink_command_long_message(1, 1, aftc.MAV_CMD_NAV_TAKEOFF, 0,
                                                    *[math.nan] * 6, 2.0)
            node.receive_gcs(gcs_link, cmd.pack(gcs), GCS, wall)
            takeoff_sent = True
        if not moved:                       # nothing in flight: let the timers fire
            wall = max(wall, min(server.get_timer() or wall, node.get_timer(wall)))
            server.handle_timer(wall)
            node.service(wall)
    return trace, lost, server.stats(), node


def test_lockstep_flight_is_identical_despite_20_percent_loss():
    clean, lost0, _, node0 = run(0.0, 2000)
    lossy, lost, stats, node = run(0.2, 2000)
    assert lost0 == 0 and lost > 500
    assert stats["resends"] > 100
    common = sorted(set(clean) & set(lossy))
    assert len(common) >= 2000
    for t in common:
        assert np.array_equal(clean[t], lossy[t]), f"trajectories differ at {t} us"
    final = clean[common[-1]]
    assert final[4] > 1.0                      # it did take off (2 m target, 4 s of flight)
    assert node.vehicle.armed and node0.ticks == node.ticks


def test_the_plants_answer_comes_out_before_the_periods_telemetry():
    """In lockstep answer_to_send() gives the motor commands alone, as soon as the state is
    handled: the shell sends them first and the plant steps while the node does its
    telemetry, which datagrams_to_send() then gives, without the answer again."""
    af = load_airframe()
    gcs_link = Link("gcs", 1, 1, 0, GCS)
    node = AutopilotNode(NodeConfig(1, True, af, Home()), ParamTable(PARAMS), [gcs_link],
                         Link("hil", 1, 1, 2, None), 0.0, 1.7e9)
    server = HilServer(Plant(af), 1, True)
    server.start(0.0)
    node.datagrams_to_send()                        # start-up telemetry out of the way
    gcs = aftc.MAVLink(None, 255, 190)
    node.receive_gcs(gcs_link, aftc.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs), GCS, 0.0)
    node.datagrams_to_send()
    wall, answered = 0.0, 0
    for i in range(60):                             # 0.1 s or more: ATTITUDE (50 Hz) is due
        wall += 0.002
        if i == 1:                                  # armed, the plant steps on every answer
            cmd = aftc.MAVLink_command_long_message(1, 1, aftc.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 6, 2.0)
            node.receive_gcs(gcs_link, cmd.pack(gcs), GCS, wall)
            node.datagrams_to_send()
        if server.get_timer() is not None and server.get_timer() <= wall:
            server.handle_timer(wall)                # the plant's repeat of a held state
        for frame in server.datagrams_to_send(wall):
            node.receive_hil(frame, PLANT, wall)
            answer = node.answer_to_send()
            is_state = aftc.MAVLink(None).parse_char(frame).get_type() == "ODOMETRY"
            assert [link.name for link, _, _ in answer] == (["hil"] if is_state else [])
            for _, datagram, _ in answer:
                server.receive_datagram(datagram, wall)
                answered += 1
            rest = node.datagrams_to_send()
            assert all(link.name != "hil" for link, _, _ in rest)
    assert answered >= 50
    # and the period's telemetry did come, after the answers
    for frame in server.datagrams_to_send(wall + 0.002):
        node.receive_hil(frame, PLANT, wall + 0.002)
    node.answer_to_send()
    kinds = {aftc.MAVLink(None).parse_char(f).get_type() for link, f, _ in node.datagrams_to_send()
             if link.name == "gcs"}
    assert kinds, "no telemetry after the answer"
