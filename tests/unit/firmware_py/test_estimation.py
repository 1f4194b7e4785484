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


def test_the_estimate_in_a_real_world_helix():
    """Issue 13's estimator figures, as a test: the paper's helix (100 s) on the 6-DOF plant with
    realistic sensors, a realistic airframe draw and moderate turbulence, world seeds 0-4; the
    autopilot's estimate against the plant's truth. Horizontal velocity and position hold their
    targets for every seed; the tilt holds 0.5 deg beyond what no estimator can see on this
    flight (the issue's 0.5 deg is met only where that is small: seeds 0, 1): the accelerometer's horizontal bias (its turn-on bias and
    up to 0.1 m/s^2 of bias walk), which at a constant heading is the same to every sensor as a
    tilt of b/g (docs/estimator.md)."""
    import math
    from firmware_py.core.config import CoreConfig, load_gains
    from gcs_scripts.logs.metrics import estimate_error
    from sim_bridge.plant.sensor_index import ST_ACC_T0
    from sim_bridge.plant.sensors import REALISTIC, Sensors
    from sim_bridge.runners.offline import simulate
    tilts = []
    for seed in range(5):
        world = from_flags(["--uncertainty", "realistic", "--turbulence", "moderate", "--world-seed", str(seed)])
        rec = simulate(SimConfig(trajectory="helix", duration_s=100.0, world=world, fault_free_companion=False,
                                 core=CoreConfig(gains=load_gains("default"), reconfig="none")))
        assert rec.completed, rec.end_reason
        e = estimate_error(rec.x[:, 0], rec.x_est[:, 0])
        assert e["velocity_horizontal_mps"] <= 0.1 and e["position_horizontal_m"] <= 0.3, (seed, e)
        assert e["position_vertical_m"] <= 0.6, (seed, e)                   # the GPS's height error
        tilt = math.hypot(e["roll_deg"], e["pitch_deg"])
        bias = Sensors(REALISTIC, seed=seed).st[ST_ACC_T0:ST_ACC_T0 + 2]
        assert tilt <= 0.5 + math.degrees((math.hypot(*bias) + 0.1) / 9.80665), (seed, e, bias)
        tilts.append(tilt)
    assert min(tilts) <= 0.5, tilts
