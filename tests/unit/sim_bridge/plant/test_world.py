"""The world as one value: flags in and out, refusals that name the value, and the same
airframe and wind in the offline loop and in the Plant (the HIL server's) for one seed."""
from __future__ import annotations

import numpy as np
import pytest

from firmware_py.airframe import load_airframe
from sim_bridge.plant.faults import MotorFault
from sim_bridge.plant.plant import Plant
from sim_bridge.plant.world import DEFAULT, PAPER, World, from_flags
from sim_bridge.runners.offline import SimConfig, initial_state_at, simulate

WINDY = ["--plant", "6dof", "--sensors", "ideal", "--uncertainty", "realistic", "--wind", "4@250", "--turbulence", "moderate",
         "--gust", "3@200:2:5", "--world-seed", "11", "--sensor-seed", "2"]


def test_flags_round_trip_and_seeds():
    w = from_flags(WINDY)
    assert (w.uncertainty_seed, w.wind_seed, w.sensor_seed) == (11, 11, 2)
    assert from_flags(w.to_args()) == w
    assert w.summary()["turbulence"] == "moderate" and w.summary()["gusts"] == [[3.0, 200.0, 2.0, 5.0]]
    assert from_flags([]) == DEFAULT == World(plant="6dof", sensors="realistic")   # what SITL users expect
    assert from_flags(["--plant", "paper"]) == PAPER and PAPER.ideal and not w.ideal


@pytest.mark.parametrize("flags, says", [
    (["--plant", "paper", "--wind", "5@270"], "wind needs --plant 6dof"),
    (["--plant", "paper", "--sensors", "realistic"], "6dof"),
    (["--plant", "6dof", "--wind", "nan@270"], "'nan'"),
    (["--plant", "6dof", "--wind=-2@270"], "'-2'"),
    (["--plant", "6dof", "--turbulence", "hurricane"], "'hurricane'"),
    (["--uncertainty", "mass=ten%"], "'mass=ten%'"),
    (["--uncertainty", "weight=10%"], "'weight'"),
    (["--world-seed", "-1"], "'-1'"),
    (["--plant", "9dof"], "9dof"),
])
def test_bad_worlds_are_refused_naming_the_value(flags, says):
    with pytest.raises(ValueError, match=says.replace("(", r"\(")):
        from_flags(flags)


def test_the_paper_plant_takes_the_draw_it_can_hold():
    af = load_airframe("pelican")
    w = from_flags(["--uncertainty", "mass=10%,b=5%,motor=3%", "--world-seed", "3"])
    true = w.true_airframe(af)
    d = w.draw(af)
    assert true.mass_kg == pytest.approx(af.mass_kg * d.mass_scale)
    assert true.thrust_coeff_b == pytest.approx(af.thrust_coeff_b * np.mean(d.b_scale))
    assert true.mass_kg != af.mass_kg and PAPER.true_airframe(af) is af
    body = w.body(af)
    assert body.b == pytest.approx(af.thrust_coeff_b * np.array(d.b_scale))


def test_offline_loop_and_plant_fly_the_same_airframe_in_the_same_wind():
    """The offline run's rotor commands replayed on a Plant of the same world: the same
    states to the last bit (same draw, same gusts, same turbulence for one seed)."""
    w = from_flags(WINDY)
    cfg = SimConfig(trajectory="helix", duration_s=6.0, faults=(MotorFault.parse("2:0.3@3"),),
                    fault_free_companion=False, log_hz=500.0, world=w)
    rec = simulate(cfg)
    assert rec.completed
    plant = Plant(cfg.airframe, x0=rec.x[0, 0], faults=cfg.faults, world=w)
    for k in range(len(rec.t) - 1):
        plant.step(rec.w_cmd[k, 0])
        assert np.array_equal(plant.state, rec.x[k + 1, 0]), k
    other = Plant(cfg.airframe, x0=rec.x[0, 0], faults=cfg.faults, world=from_flags(WINDY[:-4]))
    for k in range(200):
        other.step(rec.w_cmd[k, 0])
    assert not np.array_equal(other.state, rec.x[200, 0])         # another seed, another world
    assert np.abs(rec.x[:, 0, 0] - rec.ref[:, 0, 0]).max() > 0.05   # the wind did push it
