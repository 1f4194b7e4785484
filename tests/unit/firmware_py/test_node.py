"""The autopilot node and the plant's HIL server without sockets: fake clock, lossy link.

Lockstep makes a flight independent of the link: losing datagrams costs resends,
never a different trajectory.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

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


def new_node(lockstep: bool = True, **params) -> tuple[AutopilotNode, Link]:
    table = ParamTable(PARAMS)
    for name, value in params.items():
        assert table.set(name, value) is None, name
    gcs_link = Link("gcs", 1, 1, 0, GCS)
    node = AutopilotNode(NodeConfig(1, lockstep, load_airframe(), Home()), table, [gcs_link],
                         Link("hil", 1, 1, 2, None), 0.0, 1.7e9)
    return node, gcs_link


def exchange(node: AutopilotNode, server: HilServer, wall: float, lose=lambda: False,
             to_gcs: list | None = None) -> tuple[bool, int]:
    """The datagrams of both sides delivered (lose(): that one is dropped); what the node
    sends its GCS link appended to to_gcs. (anything moved on the HIL link, datagrams lost)."""
    moved, lost = False, 0
    for frame in server.datagrams_to_send(wall):
        moved = True
        if lose():
            lost += 1
            continue
        node.receive_hil(frame, PLANT, wall)
    for link, frame, dest in node.datagrams_to_send():
        if link.name != "hil":
            if to_gcs is not None:
                to_gcs.append(frame)
            continue
        moved = True
        if lose():
            lost += 1
            continue
        server.receive_datagram(frame, wall)
    return moved, lost


def idle(node: AutopilotNode, server: HilServer | None, wall: float) -> float:
    """Nothing in flight: the wall clock on to the next timer, which fires."""
    timer = server.get_timer() if server is not None else None
    wall = max(wall, min(timer or wall, node.get_timer(wall)))
    if server is not None:
        server.handle_timer(wall)
    node.service(wall)
    return wall


def send_takeoff(node: AutopilotNode, gcs_link: Link, wall: float, altitude: float = 2.0) -> None:
    cmd = aftc.MAVLink_command_long_message(1, 1, aftc.MAV_CMD_NAV_TAKEOFF, 0, *[math.nan] * 6, altitude)
    node.receive_gcs(gcs_link, cmd.pack(aftc.MAVLink(None, 255, 190)), GCS, wall)


def run(drop: float, periods: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    node, gcs_link = new_node()
    plant = Plant(node.cfg.airframe)
    server = HilServer(plant, 1, True)
    wall = 0.0
    server.start(wall)
    lost = 0
    trace = {}
    takeoff_sent = False
    while plant.time_usec < periods * 2000 and wall < 600:
        wall += 1e-4
        moved, n = exchange(node, server, wall, lambda: rng.random() < drop)
        lost += n
        trace[plant.time_usec] = plant.state
        if not takeoff_sent and node.vehicle.x is not None:
            send_takeoff(node, gcs_link, wall)
            takeoff_sent = True
        if not moved:                       # nothing in flight: let the timers fire
            wall = idle(node, server, wall)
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
    node, gcs_link = new_node()
    server = HilServer(Plant(node.cfg.airframe), 1, True)
    server.start(0.0)
    node.datagrams_to_send()                        # start-up telemetry out of the way
    gcs = aftc.MAVLink(None, 255, 190)
    node.receive_gcs(gcs_link, aftc.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(gcs), GCS, 0.0)
    node.datagrams_to_send()
    wall, answered = 0.0, 0
    for i in range(60):                             # 0.1 s or more: ATTITUDE (50 Hz) is due
        wall += 0.002
        if i == 1:                                  # armed, the plant steps on every answer
            send_takeoff(node, gcs_link, wall)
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


# ---- the plant lost, stalled, restarted ------------------------------------------------

SENSORS_AND_CONTROL = (aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO | aftc.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | aftc.MAV_SYS_STATUS_SENSOR_GPS | aftc.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                       | aftc.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)


class Rig:
    """A node and its plant wired by hand on a fake wall clock, in lockstep or in real time
    (the plant stepped on its timer and the node ticked, every period), taking off.
    `gcs`: the frames the node sent its GCS link; `trace`: the plant's state by its time."""

    def __init__(self, lockstep: bool = True, altitude: float = 2.0, **params):
        self.node, gcs_link = new_node(lockstep, **params)
        self.lockstep, self.wall, self.gcs = lockstep, 0.0, []
        self.new_plant()
        exchange(self.node, self.server, self.wall)            # the first state
        if not lockstep:
            self.node.tick(self.wall)
        send_takeoff(self.node, gcs_link, self.wall, altitude)

    def new_plant(self) -> None:
        self.server = HilServer(Plant(self.node.cfg.airframe), 1, self.lockstep)
        self.server.start(self.wall)
        self.trace: dict = {}

    def fly(self, until_s: float, wall_s: float = 600.0) -> None:
        """Until the plant's clock reaches until_s, or for wall_s of wall time (the clock of
        a disarmed lockstep plant on the ground stands still)."""
        node, server, end = self.node, self.server, self.wall + wall_s
        while server.plant.time_usec < until_s * 1e6 and self.wall < end:
            if self.lockstep:
                self.wall += 1e-4
                moved, _ = exchange(node, server, self.wall, to_gcs=self.gcs)
                if not moved:
                    self.wall = idle(node, server, self.wall)
            else:
                self.wall += node.dt
                server.handle_timer(self.wall)
                exchange(node, server, self.wall, to_gcs=self.gcs)
                node.tick(self.wall)
                exchange(node, server, self.wall, to_gcs=self.gcs)
            self.trace[server.plant.time_usec] = server.plant.state

    def silence(self, seconds: float) -> None:
        """No state for `seconds` of wall time (the plant stalled, or gone): the node's timers
        (and, in real time, its loop) only."""
        end = self.wall + seconds
        while self.wall < end:
            if self.lockstep:
                self.wall += 0.01
                self.node.service(self.wall)
            else:
                self.wall += self.node.dt
                self.node.tick(self.wall)
            self.gcs += [frame for link, frame, _ in self.node.datagrams_to_send() if link.name == "gcs"]

    def seen(self, kind: str, after_text: str) -> list:
        """The messages of a kind the GCS link had since the STATUSTEXT after_text (last one)."""
        rx = aftc.MAVLink(None)
        msgs = [m for f in self.gcs for m in rx.parse_buffer(f) or []]
        texts = [getattr(m, "text", None) for m in msgs]
        assert after_text in texts, after_text
        return [m for m in msgs[len(texts) - texts[::-1].index(after_text):] if m.get_type() == kind]

    def assert_lost_seen(self, armed: bool) -> None:
        """What repeats while the plant is lost: EMERGENCY in the heartbeat, sensors and
        control unhealthy in SYS_STATUS."""
        beats, status = (self.seen(kind, "Plant state lost") for kind in ("HEARTBEAT", "SYS_STATUS"))
        assert len(beats) >= 1 and len(status) >= 3
        assert all(b.system_status == aftc.MAV_STATE_EMERGENCY for b in beats)
        assert all(bool(b.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED) == armed for b in beats)
        assert all(st.onboard_control_sensors_health & SENSORS_AND_CONTROL == 0 for st in status)


def test_a_stalled_lockstep_plant_is_an_emergency_then_resumes_its_flight_unchanged():
    """Its clock stood still with its state: the same timeline, nothing re-initialised, the
    flight the same to the bit as one without the stall (lockstep's repeatability)."""
    clean = Rig()
    clean.fly(4.0)
    rig = Rig()
    rig.fly(3.0)
    assert rig.node.vehicle.system_status == "active"
    rig.silence(2.5)                                     # > FS_PLANT_TIMEOUT (0.5 s)
    rig.assert_lost_seen(armed=True)
    rig.fly(4.0)
    assert rig.seen("HEARTBEAT", "Plant state regained")[-1].system_status == aftc.MAV_STATE_ACTIVE
    common = sorted(set(clean.trace) & set(rig.trace))
    assert len(common) > 400
    assert all(np.array_equal(clean.trace[t], rig.trace[t]) for t in common)


HOLD_M = 5.0


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "realtime"])
@pytest.mark.parametrize("action", [0, 1], ids=["motors_off", "hold_command"])
def test_a_restarted_plant_is_taken_from_where_it_is(action, lockstep):
    """The new plant's clock starts at 0, on the ground: in lockstep not stale states but a
    new timeline (vehicle time goes on); the core afresh, back up to the 5 m hold without
    overshoot (hold_command); disarmed, the emergency over (motors_off)."""
    rig = Rig(lockstep, HOLD_M, FS_PLANT_ACTION=action)
    rig.fly(9.0)
    v = rig.node.vehicle
    assert v.mode == "hold" and abs(v.reference_position()[2] - HOLD_M) < 1e-9
    t_before = v.t
    rig.silence(2.5)
    rig.assert_lost_seen(armed=bool(action))
    assert v.armed == bool(action)
    rig.new_plant()
    rig.fly(15.0, wall_s=600.0 if action or not lockstep else 3.0)
    assert v.t > t_before and rig.node.stats["stale_states"] == 0
    status = rig.seen("SYS_STATUS", "Plant state regained")
    assert status and all(st.onboard_control_sensors_health & aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO
                          for st in status[1:])
    beat = rig.seen("HEARTBEAT", "Plant state regained")[-1]
    alt = np.array([x[4] for x in rig.trace.values()])
    if action:
        assert beat.system_status == aftc.MAV_STATE_ACTIVE and v.armed and v.t > t_before + 14.0
        assert alt.min() < 0.1 and alt.max() < HOLD_M + 0.05 and abs(alt[-1] - HOLD_M) < 0.02
    else:
        assert beat.system_status == aftc.MAV_STATE_STANDBY and not v.armed
        assert v.prearm_failure() is None                # it can be armed again on the ground


def test_a_landing_taken_back_on_the_ground_ends_in_touchdown():
    """Landing when the plant went, a new one on the ground: the landing goes on from
    there and ends as landings do (touchdown detected, disarmed), not pressing down armed."""
    rig = Rig()
    rig.fly(5.0)
    v = rig.node.vehicle
    assert v.set_mode("land") is None
    rig.fly(6.0)
    rig.silence(1.0)
    rig.new_plant()
    rig.fly(10.0, wall_s=30.0)
    assert not v.armed and v.mode == "land"
    texts = [m.text for m in rig.seen("STATUSTEXT", "Plant state regained")]
    assert "Landing detected, disarmed" in texts
