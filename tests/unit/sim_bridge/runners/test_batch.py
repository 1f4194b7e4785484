"""The batch simulator: N vehicles as arrays, each with its own gains, faults and
reference, and each member the same flight as when flown alone (issue 5: to 1e-9)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from firmware_py.core.config import CoreConfig, load_gains
from sim_bridge.runners.batch import simulate_batch
from sim_bridge.plant.faults import MotorFault
from sim_bridge.runners.offline import SimConfig, simulate

DEFAULT = CoreConfig(gains=load_gains("default"))


def _configs():
    g = load_gains("default")
    softer = replace(g, name="softer", k=tuple(0.8 * v for v in g.k))
    return [
        SimConfig(trajectory="helix", duration_s=12.0, faults=(MotorFault.parse("1:0.55@5"),)),
        SimConfig(trajectory="square", duration_s=12.0, faults=(MotorFault.parse("3:0.3@8"),),
                  core=DEFAULT.with_(reconfig="scaling")),
        SimConfig(trajectory="hover", duration_s=12.0, core=DEFAULT.with_(gains=softer)),
        SimConfig(trajectory="helix", duration_s=12.0, core=CoreConfig(gains=load_gains("table2"))),
    ]


def _same(a, b, tol=1e-9):
    assert a.completed == b.completed and a.end_reason == b.end_reason
    assert a.t.shape == b.t.shape
    for name in ("x", "ref", "w_cmd", "w", "diag", "eff_true"):      # diag: NaN where unobservable
        assert np.allclose(getattr(a, name), getattr(b, name), rtol=0, atol=tol, equal_nan=True), name
    assert np.array_equal(a.detected, b.detected) and np.array_equal(a.isolated, b.isolated)
    assert np.allclose(a.t_detect, b.t_detect, atol=tol) and np.allclose(a.f_est_final, b.f_est_final, atol=tol)


def test_each_member_of_a_batch_is_its_flight_alone():
    cfgs = _configs()
    batch = simulate_batch(cfgs)
    for cfg, rec in zip(cfgs, batch):
        _same(rec, simulate(replace(cfg, fault_free_companion=False)))
    assert batch[0].detected[0] and batch[0].isolated[0, 0]          # the helix's fault found
    assert not batch[2].detected[0]                                  # the fault-free hover


def test_a_batch_of_one_and_a_herd_on_one_reference():
    cfg = _configs()[0]
    alone = simulate(replace(cfg, fault_free_companion=False))
    _same(simulate_batch([cfg])[0], alone)
    herd = [replace(cfg, core=DEFAULT.with_(gains=replace(load_gains("default"), k=(k, 200.0, 200.0, 20.0))))
            for k in (6.0, 8.0, 10.0)]
    out = simulate_batch(herd)
    assert len({round(float(r.x[-1, 0, 4]), 9) for r in out}) == 3      # different gains fly differently


def test_a_batch_shares_the_loop_settings():
    with pytest.raises(ValueError, match="shares duration_s"):
        simulate_batch([SimConfig(duration_s=1.0), SimConfig(duration_s=2.0)])
    with pytest.raises(ValueError, match="empty"):
        simulate_batch([])


def test_noise_stuck_rotors_and_failures_are_each_members_own():
    noise = (0.01, 0.02, 0.002, 0.01)
    cfgs = [
        SimConfig(trajectory="helix", duration_s=8.0, faults=(MotorFault.parse("2:0.4@3"),),
                  noise=noise, noise_seed=7),
        SimConfig(trajectory="helix", duration_s=8.0, faults=(MotorFault.parse("2:0.4@3"),),
                  noise=noise, noise_seed=8),
        SimConfig(trajectory="hover", duration_s=8.0, faults=(MotorFault.parse("1:1@2:off"),),
                  core=DEFAULT.with_(reconfig="none")),
        SimConfig(trajectory="square", duration_s=8.0, faults=(MotorFault.parse("4:0@3:stuck"),)),
    ]
    seen = []
    batch = simulate_batch(cfgs, progress=lambda t, flying: seen.append((t, flying)))
    for cfg, rec in zip(cfgs, batch):
        _same(rec, simulate(replace(cfg, fault_free_companion=False)))
    assert not np.allclose(batch[0].x, batch[1].x)                     # seeds draw their own noise
    assert not batch[2].completed and batch[2].sim_time_s < 8.0        # motor off, no reconfiguration
    assert batch[2].t.size < batch[0].t.size
    assert batch[0].completed and batch[1].completed
    assert [t for t, _ in seen] == pytest.approx([2.0, 4.0, 6.0, 8.0])
    assert seen[-1][1] == 2                                            # the stuck rotor too ended early


def test_each_member_flies_its_own_world_as_alone():
    """Members on the rigid body with their own airframe draws, winds and gusts (and one
    without wind): each record is its offline flight alone, to the last bit."""
    from sim_bridge.plant.world import from_flags
    six = ["--plant", "6dof", "--sensors", "ideal"]
    worlds = [from_flags(six + ["--uncertainty", "realistic", "--world-seed", "1", "--wind", "3@90",
                                "--turbulence", "moderate", "--gust", "4@180:1.5:2"]),
              from_flags(six + ["--uncertainty", "realistic", "--world-seed", "2", "--wind", "5@300",
                                "--turbulence", "light"]),
              from_flags(six)]
    cfgs = [SimConfig(trajectory=t, duration_s=5.0, faults=(MotorFault.parse("3:0.5@2"),), world=w)
            for t, w in zip(("helix", "square", "hover"), worlds)]
    batch = simulate_batch(cfgs)
    for cfg, rec in zip(cfgs, batch):
        _same(rec, simulate(replace(cfg, fault_free_companion=False)))
    assert not np.array_equal(batch[0].x[-1], batch[1].x[-1])
    with pytest.raises(ValueError, match="shares its plant"):
        simulate_batch([cfgs[0], SimConfig(duration_s=5.0)])


def test_with_sensors_each_member_settles_and_flies_on_its_estimate_as_alone():
    """The default world (6-DOF, realistic sensors, the autopilot's EKF): every member settles
    on the ground for as long as its own sensors take, then flies on its estimate; each record
    is its flight alone to the last bit, the fault-free twin of offline.simulate draws the
    flight's noise, and a different sensor seed is a different flight."""
    from sim_bridge.plant.world import from_flags
    worlds = [from_flags(["--world-seed", "1"]),
              from_flags(["--world-seed", "2", "--uncertainty", "realistic", "--wind", "2@90",
                          "--turbulence", "light"]),
              from_flags(["--world-seed", "1"])]
    cfgs = [SimConfig(trajectory="helix", duration_s=10.0, faults=(MotorFault.parse("1:0.55@5"),), world=worlds[0]),
            SimConfig(trajectory="square", duration_s=10.0, world=worlds[1], core=DEFAULT.with_(reconfig="scaling")),
            SimConfig(trajectory="hover", duration_s=10.0, world=worlds[2])]
    batch = simulate_batch(cfgs)
    for cfg, rec in zip(cfgs, batch):
        alone = simulate(replace(cfg, fault_free_companion=False))
        _same(rec, alone)
        assert np.array_equal(rec.x_est, alone.x_est) and np.array_equal(rec.t_takeoff, alone.t_takeoff)
        assert rec.completed and 2.0 < rec.t_takeoff[0] < 30.0                # settled on the ground first
        err = np.abs(rec.x_est[:, 0] - rec.x[:, 0])
        assert err[:, [6, 8]].max() < np.radians(3.0) and err[:, [0, 2, 4]].max() < 1.5, err.max(axis=0)
    assert batch[0].t_takeoff[0] != batch[1].t_takeoff[0] or not np.array_equal(batch[0].x_est[:50], batch[1].x_est[:50])
    assert batch[0].detected[0] and batch[0].isolated[0, 0] and not batch[2].detected[0]
    twin = simulate(cfgs[0])                                                   # flight + fault-free twin
    assert twin.x.shape[1] == 2 and np.array_equal(twin.t_takeoff, batch[0].t_takeoff.repeat(2))
    k = np.searchsorted(twin.t, 4.9)                                           # before the fault: one flight
    assert np.array_equal(twin.x_est[:k, 0], twin.x_est[:k, 1]) and not twin.detected[1]
