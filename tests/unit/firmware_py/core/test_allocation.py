"""Allocation eqs (25), (33)-(36), reconfiguration gains and saturation priority."""
import numpy as np
import pytest

from firmware_py.core.allocation import (ADDITION, NONE, SCALING, allocate, controls_of,
                                         gamma_matrix, motor_gains)


def alloc(u, af, gains=(1, 1, 1, 1)):
    w = np.zeros(4)
    allocate(np.asarray(u, float), np.asarray(gains, float), af, w)
    return w


@pytest.mark.parametrize("u", [[9.8, 0, 0, 0], [12.0, 0.05, -0.08, 0.01], [7.0, -0.1, 0.1, -0.02]])
def test_round_trip_unsaturated(airframe, u):
    af = airframe.vector()
    w = alloc(u, af)
    back = np.zeros(4)
    controls_of(w, af, back)
    assert back == pytest.approx(u, rel=1e-9, abs=1e-12)
    assert gamma_matrix(af) @ (w**2) == pytest.approx(u, rel=1e-9, abs=1e-12)


def test_inverse_is_exact_inverse_of_gamma(airframe):
    af = airframe.vector()
    G = gamma_matrix(af)
    for u in np.random.default_rng(1).normal(size=(20, 4)) * [1, 0.05, 0.05, 0.005] + [10, 0, 0, 0]:
        w = alloc(u, af)
        assert w**2 == pytest.approx(np.linalg.solve(G, u), rel=1e-9)


def test_saturation_keeps_roll_pitch_and_sheds_yaw_then_thrust(airframe):
    af = airframe.vector()
    wmax = airframe.omega_max_rad_s
    u = np.array([55.0, 0.0, 0.6, 0.3])   # more thrust and yaw than four rotors have
    w = alloc(u, af)
    assert np.all(w <= wmax + 1e-9) and np.all(w >= 0)
    got = np.zeros(4)
    controls_of(w, af, got)
    assert got[2] == pytest.approx(0.6, rel=1e-6)      # pitch torque delivered whole
    assert got[0] < 55.0 and abs(got[3]) < 0.3


def test_reconfiguration_gains():
    f = np.array([0.55, 0.0, 0.2, 0.0])
    out = np.zeros(4)
    motor_gains(f, ADDITION, out)
    assert out == pytest.approx(1 + f)
    motor_gains(f, SCALING, out)
    assert out == pytest.approx(1 / (1 - f))
    motor_gains(f, NONE, out)
    assert np.all(out == 1)


def test_scaling_restores_delivered_controls_exactly(airframe):
    af = airframe.vector()
    u = np.array([10.0, 0.02, -0.03, 0.004])
    f = np.array([0.55, 0, 0, 0])
    g = np.zeros(4)
    motor_gains(f, SCALING, g)
    w = alloc(u, af, g)
    delivered = gamma_matrix(af) @ ((1 - f) * w**2)
    assert delivered == pytest.approx(u, rel=1e-9)
