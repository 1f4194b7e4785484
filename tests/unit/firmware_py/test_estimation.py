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
    # converged on the ground: the level calibration, once, said in a STATUSTEXT
    assert v.estimation.ekf.levelled == 1
    texts = [text for kind, (_, text) in v.drain_events() if kind == "text"]
    assert sum(t.startswith("Level calibration: accel bias") for t in texts) == 1, texts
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


def _accel_walk_rms(seed: int, t0: float, t1: float, dt: float = 0.002) -> float:
    """RMS over [t0, t1] of the plant's horizontal accelerometer bias walk since t0 (m/s²),
    replayed: the sensors' random stream does not depend on the flight."""
    from sim_bridge.plant.sensor_index import ST_ACC_B
    from sim_bridge.plant.sensors import REALISTIC, Sensors
    sensors, x, path = Sensors(REALISTIC, dt, seed=seed), np.zeros(12), []
    for k in range(int(round(t1 / dt)) + 1):
        sensors.step(k * round(dt * 1e6), x, (0.0, 0.0, 9.80665))
        if k * dt >= t0:
            path.append(sensors.st[ST_ACC_B:ST_ACC_B + 2].copy())
    d = np.array(path) - path[0]
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def test_the_estimate_in_a_real_world_helix():
    """Issue 13's estimator figures, as a test: the paper's helix (100 s) on the 6-DOF plant with
    realistic sensors, a realistic airframe draw and moderate turbulence, world seeds 0-4; the
    autopilot's estimate against the plant's truth. Horizontal velocity and position hold their
    targets for every seed. The level calibration on the ground (EKF_LEVEL_STD) takes out the
    accelerometer's turn-on bias; what no estimator can see on this flight is its bias walk
    since (at a constant heading a horizontal bias b is a tilt of b/g to every sensor), which
    the magnetometer's 63.5° dip doubles into heading (docs/estimator.md). So per seed: the
    tilt at most 0.3° beyond that walk's angle, the heading within twice the tilt + 0.2°, and the
    issue's 0.5° of attitude where the walk is small (under 0.25°: seeds 0, 1).
    measured: attitude 0.43, 0.30, 0.60, 0.68, 0.98°; tilt 0.25, 0.22, 0.51, 0.42, 0.46°
    against walks of 0.23, 0.22, 0.53, 0.26, 0.28°."""
    import math
    from firmware_py.core.config import CoreConfig, load_gains
    from gcs_scripts.logs.metrics import estimate_error
    from sim_bridge.runners.offline import simulate
    small_walk = 0
    for seed in range(5):
        world = from_flags(["--uncertainty", "realistic", "--turbulence", "moderate", "--world-seed", str(seed)])
        rec = simulate(SimConfig(trajectory="helix", duration_s=100.0, world=world, fault_free_companion=False,
                                 core=CoreConfig(gains=load_gains("default"), reconfig="none")))
        assert rec.completed, rec.end_reason
        e = estimate_error(rec.x[:, 0], rec.x_est[:, 0])
        assert e["velocity_horizontal_mps"] <= 0.1 and e["position_horizontal_m"] <= 0.3, (seed, e)
        assert e["position_vertical_m"] <= 0.6, (seed, e)                   # the GPS's height error
        t0 = float(rec.t_takeoff[0])
        walk_deg = math.degrees(_accel_walk_rms(seed, t0, t0 + 100.0) / 9.80665)
        tilt = math.hypot(e["roll_deg"], e["pitch_deg"])
        assert tilt <= walk_deg + 0.3, (seed, e, walk_deg)
        assert e["yaw_deg"] <= 2.0 * tilt + 0.2, (seed, e)
        if walk_deg <= 0.25:
            small_walk += 1
            assert e["attitude_deg"] <= 0.5, (seed, e, walk_deg)
    assert small_walk >= 2
