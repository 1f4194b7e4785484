"""Airframe uncertainty: parsing, bounds of realistic draws, determinism, refused specs."""
from __future__ import annotations

import re

import numpy as np
import pytest

from firmware_py.airframe import load_airframe
from sim_bridge.plant import uncertainty as U


def test_none_is_all_ones_and_the_nominal_tau():
    af = load_airframe("pelican").with_(motor_tau_s=0.03)
    d = U.draw("none", 5, airframe=af)
    assert d.mass_scale == 1.0 and d.arm_scale == 1.0
    assert d.inertia_scale == (1.0,) * 3 and d.b_scale == (1.0,) * 4 and d.d_scale == (1.0,) * 4
    assert d.tau_s == (0.03,) * 4 and d.seed == 5
    assert U.draw("none", 5).tau_s == (load_airframe("pelican").motor_tau_s,) * 4


def test_spec_parsing():
    s = U.parse_uncertainty("mass=10%,inertia=20%,b=5%,d=5%,motor=3%,arm=2%,tau=20-50ms")
    assert s == U.REALISTIC == U.parse_uncertainty(" Realistic ")
    assert U.parse_uncertainty("mass=4%") == U.UncertaintySpec(mass=0.04)
    assert U.parse_uncertainty("tau=0.03s").tau_s == (0.03, 0.03)
    assert U.parse_uncertainty("b=1.5%, tau=10-20ms").tau_s == pytest.approx((0.01, 0.02))


def test_same_seed_same_draw_and_different_seeds_differ():
    a, b = U.draw("realistic", 42), U.draw(U.REALISTIC, 42)
    assert a == b
    assert U.draw("realistic", 43) != a
    assert U.draw("realistic", 42, vehicle=1) != a
    # one key does not move another's draw
    assert U.draw("mass=10%", 42).mass_scale == a.mass_scale
    assert U.draw("arm=2%", 42).arm_scale == a.arm_scale


def test_realistic_draws_stay_within_bounds_and_fill_them():
    draws = [U.draw("realistic", s) for s in range(2000)]
    mass = np.array([d.mass_scale for d in draws])
    inertia = np.array([d.inertia_scale for d in draws])
    b = np.array([d.b_scale for d in draws])
    dd = np.array([d.d_scale for d in draws])
    arm = np.array([d.arm_scale for d in draws])
    tau = np.array([d.tau_s for d in draws])
    assert np.all(np.abs(mass - 1) <= 0.10) and np.all(np.abs(inertia - 1) <= 0.20)
    assert np.all(np.abs(arm - 1) <= 0.02)
    for k in (b, dd):
        assert np.all(k >= 0.95 * 0.97) and np.all(k <= 1.05 * 1.03)
    assert np.all(tau >= 0.020) and np.all(tau <= 0.050)
    assert mass.min() < 0.91 and mass.max() > 1.09                    # uniform: reaches the edges
    assert np.std(mass) == pytest.approx(0.10 / np.sqrt(3), rel=0.05)
    assert np.mean(tau) == pytest.approx(0.035, abs=0.001)
    ratio = b / b[:, :1]                                                # per-motor scatter only
    assert np.all(np.abs(ratio - 1) <= 1.03 / 0.97 - 1 + 1e-12) and np.std(ratio[:, 1]) > 0.01


@pytest.mark.parametrize("spec, token", [
    ("mass=10", "mass=10"), ("mass=abc%", "mass=abc%"), ("wings=3%", "wings"),
    ("mass=10%,,b=5%", "''"), ("tau=50-20ms", "tau=50-20ms"), ("tau=20", "tau=20"),
    ("mass=100%", "mass=100%"), ("mass=-5%", "mass=-5%"), ("mass=nan%", "mass=nan%"),
    ("mass=1%,mass=2%", "mass"), ("b", "'b'"), ("tau=x-yms", "tau=x-yms")])
def test_bad_specs_are_refused_naming_the_token(spec, token):
    with pytest.raises(ValueError, match=re.escape(token)):
        U.parse_uncertainty(spec)


def test_spec_and_draw_validate_their_values():
    with pytest.raises(ValueError, match="inertia"):
        U.UncertaintySpec(inertia=1.5)
    with pytest.raises(ValueError, match="b_scale"):
        U.UncertaintyDraw(1.0, (1.0,) * 3, (1.0,) * 3, (1.0,) * 4, 1.0, (0.0,) * 4, 0)
