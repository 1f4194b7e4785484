"""Flying on sensors: arming waits for the estimator, and the truth the plant also sends
(HIL_STATE_QUATERNION, for logs) never reaches the controller."""
from __future__ import annotations

import numpy as np

from firmware_py.core.state import X_Z

from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil_sensors import encode_hil_state
from sim_bridge.hil.server import HilServer
from sim_bridge.plant.plant import Plant
from sim_bridge.plant.world import from_flags
from sim_bridge.runners.offline import SimConfig, _period, autopilot_table
from firmware_py.vehicle import Vehicle, vehicle_config
from test_node import PLANT, exchange, idle, new_node

SENSORS = from_flags(["--plant", "6dof", "--sensors", "realistic", "--world-seed", "4"])


def test_arming_is_refused_with_the_estimators_reason_until_it_has_converged():
    cfg = SimConfig(world=SENSORS)
    v = Vehicle(vehicle_config(autopilot_table(cfg), cfg.airframe, cfg.home))
    p = Plant(cfg.airframe, world=SENSORS)
    w = _period(v, p)
    assert v.settling and v.arm() is not None
    reasons = set()
    while v.settling and p.time_s < 60.0:
        reasons.add(v.arm())
        assert not v.armed
        p.step(w)
        w = _period(v, p)
    assert not v.settling and 1.0 < p.time_s < 60.0, p.time_s
    assert None not in reasons and any("GPS" in r for r in reasons), reasons
    assert v.arm() is None and v.armed
    status = v.snapshot().estimator
    assert status is not None and status["pos_horiz_accuracy"] < 1.0


def _fly(with_truth: bool, flying: int = 500) -> list[bytes]:
    """The node on a realistic plant, on the ground then armed; what it answers the plant.
    with_truth: every state also followed by a HIL_STATE_QUATERNION of a wild made-up truth."""
    node, _ = new_node()
    plant = Plant(node.cfg.airframe, world=SENSORS)
    server = HilServer(plant, 1, True)
    server.start(0.0)
    rng = np.random.default_rng(0)
    mav = aftc.MAVLink(None, 1, 0)
    mav.srcComponent = 25                         # the plant's component (hil.PLANT_COMPID)
    answers, wall, armed_at = [], 0.0, None
    for _ in range(40000):                        # bounded: settling is ~2600 periods
        if armed_at is None and not node.vehicle.settling and node.vehicle.x is not None:
            assert node.vehicle.arm() is None
            armed_at = len(answers)
        if armed_at is not None and len(answers) > armed_at + flying:
            break
        for frame in server.datagrams_to_send(wall):
            node.receive_hil(frame, PLANT, wall)
            if with_truth:
                fake = rng.normal(size=12) * 10.0
                node.receive_hil(encode_hil_state(mav, plant.time_usec, fake, plant.sensors.home), PLANT, wall)
        for link, frame, dest in node.datagrams_to_send():
            if link.name == "hil":
                answers.append(frame)
                server.receive_datagram(frame, wall)
        wall += 0.001
        if not answers or server.get_timer() is not None and server.get_timer() <= wall:
            wall = idle(node, server, wall)
    assert armed_at is not None and node.vehicle.armed and plant.state[X_Z] > 0.0      # it took off
    return answers


def test_the_controller_never_reads_the_truth_the_plant_sends_for_logs():
    plain, fed = _fly(False), _fly(True)
    assert plain == fed
    assert len(plain) > 1000
