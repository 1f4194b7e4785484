"""The residual detector (FDI_METHOD residual, fdi.py) in the realistic world: a uniform
thrust deficit (a heavier vehicle, a weaker thrust coefficient) is estimated as the thrust
scale and isolates no motor, where the observer's inversion raised false alarms (issue 13's
table); a single motor's loss, injected at the plant alone, is isolated and estimated."""
import numpy as np
import pytest

from firmware_py.airframe import load_airframe
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.fdi import NDET, R_READY, loss_by_residual
from firmware_py.core.flight_core import D_FFILT, D_SCALE, D_STAT
from sim_bridge.plant.faults import MotorFault
from sim_bridge.plant.uncertainty import draw, parse_uncertainty
from sim_bridge.plant.world import World
from sim_bridge.runners.offline import SimConfig, simulate

PELICAN = load_airframe("pelican")


def _core(method="residual"):
    return CoreConfig(gains=load_gains("default"), fdi_method=method)


def _world(uncertainty="none", seed=0):
    return World(plant="6dof", sensors="realistic", uncertainty=parse_uncertainty(uncertainty),
                 uncertainty_text=uncertainty, uncertainty_seed=seed, sensor_seed=seed)


def _fly(method="residual", world=None, faults=(), trajectory="hover", duration=30.0):
    """The realistic world's plant (6-DOF, sensors through the EKF); the autopilot keeps the
    nominal airframe whatever the world's draw."""
    return simulate(SimConfig(trajectory=trajectory, duration_s=duration, faults=tuple(faults),
                              core=_core(method), world=world or _world(), fault_free_companion=False))


def _seed_drawn(spec, beyond, key):
    """The first uncertainty seed whose draw of `key` is `beyond` or more above 1 (below, if negative)."""
    return next(s for s in range(200) if (key(draw(spec, s, airframe=PELICAN)) - 1.0) / beyond >= 1.0)


@pytest.mark.parametrize("spec,sign,key,expected", [
    ("mass=10%", 1, lambda d: d.mass_scale, lambda d: 1.0 / d.mass_scale),      # heavier
    ("mass=10%", -1, lambda d: d.mass_scale, lambda d: 1.0 / d.mass_scale),     # lighter
    ("b=5%", -1, lambda d: float(np.mean(d.b_scale)), lambda d: float(np.mean(d.b_scale))),   # weaker rotors
])
def test_a_uniform_deficit_is_the_thrust_scale_not_a_motor(spec, sign, key, expected):
    seed = _seed_drawn(spec, sign * 0.8 * float(spec.split("=")[1][:-1]) / 100, key)
    world = _world(spec, seed)
    rec = _fly(world=world, trajectory="helix", duration=40.0)
    assert rec.completed
    assert not rec.detected[0], f"{spec}: isolated {np.nonzero(rec.isolated[0])[0] + 1} at {rec.t_detect[0]:.2f} s"
    t = rec.t
    scale = np.nanmedian(rec.diag[t > 10.0, 0, D_SCALE])
    assert scale == pytest.approx(expected(world.draw(PELICAN)), abs=0.015), spec
    # the relative losses stay well below the CUSUM's drift
    assert np.nanmax(np.abs(rec.diag[t > 5.0, 0, D_FFILT:D_FFILT + 4])) < 0.06


def test_the_inversion_false_alarms_where_the_residual_detector_does_not():
    """Issue 13's table, mass +10 %: the observer's inversion isolates a motor within seconds."""
    seed = _seed_drawn("mass=10%", 0.08, lambda d: d.mass_scale)
    assert _fly(method="inversion", world=_world("mass=10%", seed), trajectory="helix", duration=20.0).detected[0]


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
def test_a_single_motor_loss_is_isolated_and_estimated(motor):
    onset, loss = 12.0, 0.4
    rec = _fly(faults=[MotorFault(motor, loss, onset)], duration=onset + 4.0, world=_world(seed=motor))
    assert rec.completed
    assert rec.detected[0] and onset < rec.t_detect[0] < onset + 0.3
    assert list(np.nonzero(rec.isolated[0])[0] + 1) == [motor]
    t = rec.t
    est = np.mean(rec.diag[(t > onset + 1.0) & (t < onset + 3.0), 0, D_FFILT + motor - 1])
    assert est == pytest.approx(loss, abs=0.05)
    # D_STAT, the CUSUM's running maximum: below FDI_CUSUM_H before the isolation, above after
    stat = rec.diag[:, 0, D_STAT + motor - 1]
    assert np.all(np.diff(stat) >= 0.0) and stat[t < onset].max() < _core().fdi_cusum_h
    assert stat[np.searchsorted(t, rec.t_detect[0]) + 1] >= _core().fdi_cusum_h


def test_a_rotor_near_zero_gives_no_estimate():
    """Below the observable speed a rotor's effectiveness is unknown: every estimate NaN."""
    cp, af = _core().vector(), PELICAN.vector()
    det, out = np.zeros(NDET), np.zeros(4)
    x = np.zeros(12)
    w = np.array([0.0, 300.0, 300.0, 300.0])
    for _ in range(3):
        loss_by_residual(x, np.array([0.0, 0.0, 9.8]), w, np.zeros(4, bool), det, cp, af, 0.002, np.ones(4), out)
    assert det[R_READY] == 1.0
    assert np.all(np.isnan(out))
