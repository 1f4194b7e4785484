"""The paper's scenarios flown over MAVLink by the real processes, in lockstep.

The fault (55 % loss of motor 1 at 40 s) is given to the plant only (aftc-sim
--fault); the autopilot learns of it through its observer, and the test watches
the estimate converge in its AFTC_FAULT_STATUS. The same mission flown by the
offline runner (same Vehicle and Plant code, no wire) must give the same
trajectory to better than 1 cm: the only difference is float32 on the wire.
"""
from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np

from firmware_py.core.trajectories import Square
from firmware_py.mavlink.dialect import aftc
from gcs_scripts.link.missions import helix_mission, square_mission
from sim_bridge.plant.faults import MotorFault
from sim_bridge.plant.world import from_flags
from sim_bridge.runners.offline import SimConfig, simulate
import fdi_plugins
from sitl import sitl

FAULT = "1:0.55@40"
POS_HZ = 100


def arm_when_ready(s, wall_timeout_s: float) -> list[str]:
    """Arm, asking again while the vehicle refuses (its estimator settling); the refusals' texts."""
    deadline = time.monotonic() + wall_timeout_s
    refusals = []
    while (r := s.command(aftc.MAV_CMD_COMPONENT_ARM_DISARM, 1)) != aftc.MAV_RESULT_ACCEPTED:
        assert r == aftc.MAV_RESULT_DENIED and time.monotonic() < deadline, (r, refusals)
        text = s.recv("STATUSTEXT", timeout=2.0)
        refusals.append(text.text if text is not None else "")
        time.sleep(0.2)
    return refusals


def fly(s, items, duration_s: float, wall_timeout_s: float = 120.0, settle_s: float = 0.0):
    """Upload, start, arm (waiting at most settle_s of wall time for the estimator); record
    (t, north, east, down) and fault status until duration_s of vehicle time."""
    s.heartbeat()
    interval = 1e6 / POS_HZ
    assert s.command(aftc.MAV_CMD_SET_MESSAGE_INTERVAL, aftc.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                     interval) == aftc.MAV_RESULT_ACCEPTED
    assert s.command(aftc.MAV_CMD_SET_MESSAGE_INTERVAL, aftc.MAVLINK_MSG_ID_AFTC_FAULT_STATUS,
                     interval) == aftc.MAV_RESULT_ACCEPTED
    assert s.upload(items) == aftc.MAV_MISSION_ACCEPTED
    assert s.command(aftc.MAV_CMD_MISSION_START, 0, 0) == aftc.MAV_RESULT_ACCEPTED
    s.refusals = arm_when_ready(s, settle_s)
    pos, status, texts, reached = [], [], [], []
    deadline = time.monotonic() + wall_timeout_s
    t_end = None
    while time.monotonic() < deadline:
        m = s.conn.recv_match(type=["LOCAL_POSITION_NED", "AFTC_FAULT_STATUS", "STATUSTEXT",
                                    "MISSION_ITEM_REACHED"], blocking=True, timeout=1.0)
        if m is None or m.get_srcSystem() != s.sysid:
            continue
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            pos.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))
            if m.time_boot_ms * 1e-3 >= duration_s:
                t_end = m.time_boot_ms * 1e-3
                break
        elif kind == "AFTC_FAULT_STATUS":
            status.append(m)
        elif kind == "MISSION_ITEM_REACHED":
            reached.append(m.seq)
        else:
            texts.append(m.text)
    assert t_end is not None, f"flight did not reach {duration_s} s of sim time in {wall_timeout_s} s"
    return np.array(pos), status, texts, reached


def compare(pos: np.ndarray, rec, dt: float, x=None) -> float:
    """Largest distance between the MAVLink trajectory and the offline one (rec.x, or x) at
    the same vehicle times (the record starts at rec.t[0], when the vehicle armed)."""
    k = np.round((pos[:, 0] - rec.t[0]) / dt).astype(int)
    ok = (k >= 0) & (k < len(rec.t))
    x = (rec.x if x is None else x)[k[ok], 0]
    east, north, up = x[:, 0], x[:, 2], x[:, 4]
    d = np.sqrt((pos[ok, 1] - north) ** 2 + (pos[ok, 2] - east) ** 2 + (pos[ok, 3] + up) ** 2)
    return float(d.max())


def check_fault_status(status, texts, onset=40.0, loss=0.55):
    detected = [m for m in status if m.detected]
    assert detected, "fault never detected"
    t_det = detected[0].detection_time
    assert onset < t_det < onset + 0.5
    assert detected[0].isolated_mask == 0b0001
    after = [m for m in status if m.time_usec * 1e-6 >= onset + 1.0]
    assert after and abs(after[0].loss_estimate[0] - loss) < 0.05
    assert max(abs(v) for v in after[0].loss_estimate[1:]) < 0.02
    # before the fault every estimate stays well under the residual detector's CUSUM drift
    # (FDI_CUSUM_K 0.08): 0.039 at most on the square's corners (the paper's inversion: < 0.01)
    before = [m for m in status if m.time_usec * 1e-6 < onset]
    assert before and max(max(abs(v) for v in m.loss_estimate) for m in before) < 0.05
    said = [t for t in texts if re.match(r"Motor 1 loss \d+% detected, reconfigured: addition", t)]
    assert said, texts
    assert abs(int(said[0].split()[3][:-1]) - 100 * loss) <= 10
    return t_det


def test_helix_mission_lockstep_matches_offline(tmp_path):
    """The helix to 15 s past the fault (the whole mission: aftc sitl's run, test_cmd_sitl.py).
    Both processes poll their HIL socket after answering, as they do by default (the suite's
    parallel runs set AFTC_HIL_POLL_US=0 for the others)."""
    items = helix_mission()
    poll = ("--hil-poll-us", "1000")
    with sitl(tmp_path, sim_args=("--start", "20,10,0,0", "--fault", FAULT, *poll), ap_args=poll) as s:
        pos, status, texts, reached = fly(s, items, 55.0)
    t_det = check_fault_status(status, texts)
    assert reached == sorted(reached) and len(reached) >= 25               # about half of it by 55 s
    rec = simulate(SimConfig(mission=items, start=(20, 10, 0, 0), faults=(MotorFault.parse(FAULT),),
                             duration_s=55.0, log_hz=500.0))
    assert rec.completed
    assert math.isclose(t_det, rec.t_detect[0], abs_tol=0.005)
    worst = compare(pos, rec, 1 / 500)
    assert worst < 0.01, f"lockstep and offline trajectories differ by {worst:.4f} m"
    err = np.linalg.norm(rec.x[:, 0, [0, 2, 4]] - rec.ref[:, 0, :3], axis=1)
    assert np.sqrt(np.mean(err[rec.t >= 40] ** 2)) < 0.2


def test_square_mission_in_steps_lockstep_matches_offline(tmp_path):
    items = square_mission()
    params = (("MIS_STEPS", 1),)
    with sitl(tmp_path, sim_args=("--fault", FAULT), ap_args=("--param", "MIS_STEPS=1")) as s:
        pos, status, texts, reached = fly(s, items, 62.0)        # three corners, the fault between
    check_fault_status(status, texts)
    assert reached[:4] == [0, 1, 2, 3]
    rec = simulate(SimConfig(mission=items, params=params, faults=(MotorFault.parse(FAULT),),
                             duration_s=62.0, log_hz=500.0))
    assert rec.completed
    worst = compare(pos, rec, 1 / 500)
    assert worst < 0.01, f"lockstep and offline trajectories differ by {worst:.4f} m"
    # the corners were flown: the vehicle visited each within 0.3 m
    for cx, cy in Square().corners()[1:4]:
        d = np.hypot(rec.x[:, 0, 0] - cx, rec.x[:, 0, 2] - cy)
        assert d.min() < 0.3


WORLD = ("--plant", "6dof", "--sensors", "ideal", "--uncertainty", "mass=5%,inertia=10%,b=3%,motor=2%", "--wind", "4@250",
         "--turbulence", "moderate", "--world-seed", "7")


def test_helix_on_the_rigid_body_in_turbulence_lockstep_matches_offline(tmp_path):
    """The 6-DOF plant, a drawn airframe and moderate turbulence with gusts of wind, no
    fault: the SITL flight completes and is the offline one to better than 1 cm (the same
    airframe and gust history from the same seed in both)."""
    items = helix_mission()
    with sitl(tmp_path, sim_args=("--start", "20,10,0,0", *WORLD)) as s:
        pos, status, texts, reached = fly(s, items, 40.0, wall_timeout_s=300.0)
    assert len(reached) >= len(items) // 3
    assert not [m for m in status if m.detected], texts       # no fault, and the wind is not one
    rec = simulate(SimConfig(mission=items, start=(20, 10, 0, 0), duration_s=40.0, log_hz=500.0,
                             world=from_flags(WORLD)))
    assert rec.completed
    worst = compare(pos, rec, 1 / 500)
    assert worst < 0.01, f"lockstep and offline trajectories differ by {worst:.4f} m"
    err = np.linalg.norm(rec.x[:, 0, [0, 2, 4]] - rec.ref[:, 0, :3], axis=1)
    assert 0.02 < np.sqrt(np.mean(err ** 2)) < 1.0          # the wind is felt, the path still flown


def test_a_detector_plug_in_that_raises_is_said_and_the_bundled_detector_detects_the_fault(tmp_path, monkeypatch):
    """The autopilot flies a detector plug-in (--fdi-plugin FILE.py:CLASS) that raises at 5 s;
    the plant alone has the fault (motor 1, 55 % at 15 s). STATUSTEXT and the autopilot's log
    say the plug-in failed; the bundled residual detector, warm beside it, detects the fault."""
    monkeypatch.setenv("AFTC_TEST_FAIL_AT", "5")
    plugin = f"{Path(fdi_plugins.__file__).resolve()}:Raising"
    with sitl(tmp_path, sim_args=("--start", "20,10,0,0", "--fault", "1:0.55@15"),
              ap_args=("--fdi-plugin", plugin)) as s:
        pos, status, texts, reached = fly(s, helix_mission(), 18.0)
    said = [t for t in texts if t.startswith("FDI plug-in raising raised RuntimeError")]
    assert len(said) == 1, texts
    check_fault_status(status, texts, onset=15.0)
    log = s.logs["autopilot"][1]
    assert "Traceback" in log and "RuntimeError: the test's detector gave up" in log, log[-2000:]


SENSORS = ("--plant", "6dof", "--sensors", "realistic", "--world-seed", "5")


def test_on_realistic_sensors_arming_waits_for_the_estimator_and_lockstep_matches_offline(tmp_path):
    """IMU, magnetometer, barometer and GPS on the HIL link, the autopilot on its EKF: it
    arms once the estimator has converged, on the ground at the simulated time the sensors
    decide (the lockstep plant's clock runs while it settles: a few seconds of wall time, so
    the refusals before are seen in tests/unit/firmware_py/test_estimation.py); then the
    lockstep flight is the offline one (the same sensor samples as the wire carries them)
    to better than 1 cm, estimate for estimate, and the estimate is within the EKF's
    accuracy of the truth."""
    items = helix_mission()
    with sitl(tmp_path, sim_args=("--start", "20,10,0,0", *SENSORS)) as s:
        pos, status, texts, reached = fly(s, items, 30.0, wall_timeout_s=300.0, settle_s=120.0)
        est = s.recv("ESTIMATOR_STATUS", timeout=10.0)
    assert est is not None and est.pos_horiz_accuracy < 1.0 and est.vel_ratio < 1.0
    rec = simulate(SimConfig(mission=items, start=(20, 10, 0, 0), duration_s=30.0, log_hz=500.0,
                             world=from_flags(SENSORS)))
    assert rec.completed and rec.x_est is not None
    assert 1.0 < rec.t[0] < 60.0                                       # armed once converged
    assert pos[0, 0] >= rec.t[0] - 1e-3                                # the SITL flight too
    worst = compare(pos, rec, 1 / 500, x=rec.x_est)
    assert worst < 0.01, f"lockstep and offline estimates differ by {worst:.4f} m"
    truth, estimate = rec.x[:, 0], rec.x_est[:, 0]
    from firmware_py.core.state import X_ATT, X_POS
    att_rms = np.degrees(np.sqrt(np.mean((estimate[:, list(X_ATT)[:2]] - truth[:, list(X_ATT)[:2]]) ** 2)))
    pos_rms = np.sqrt(np.mean(np.sum((estimate[:, list(X_POS)] - truth[:, list(X_POS)]) ** 2, axis=1)))
    print(f"estimator on the helix: roll/pitch RMS {att_rms:.3f} deg, position RMS {pos_rms:.3f} m")
    assert att_rms < 0.5 and pos_rms < 0.5
