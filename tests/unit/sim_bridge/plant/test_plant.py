"""The plant: hover, free fall, drag sign, ground contact, faults."""
import math

import numpy as np
import pytest

from firmware_py.core.quad_model import derivative_of
from sim_bridge.plant import dynamics
from sim_bridge.plant.faults import FaultSchedule, MotorFault


def fly(airframe, x0, w_cmd, seconds, dt=0.002, substeps=2, eff=None, stuck=None, stuck_w=None):
    X = np.array([x0], float)
    W = np.array([w_cmd], float)
    Wc = W.copy()
    E = np.ones((1, 4)) if eff is None else np.array([eff], float)
    S = np.zeros((1, 4), bool) if stuck is None else np.array([stuck])
    SW = np.zeros((1, 4)) if stuck_w is None else np.array([stuck_w], float)
    status = np.zeros(1, dtype=np.int64)
    for _ in range(int(round(seconds / dt))):
        dynamics.step(X, W, Wc, E, S, SW, status, airframe.vector(), dt, substeps, 3.0, 0.8)
    return X[0], int(status[0])


def test_hover_speed_is_212_6(airframe):
    assert airframe.hover_omega == pytest.approx(212.6, abs=0.05)


def test_hover_holds_still(airframe):
    x0 = np.zeros(12)
    x0[4] = 5.0
    x, status = fly(airframe, x0, [airframe.hover_omega] * 4, 10.0)
    assert status == dynamics.AIRBORNE
    assert np.max(np.abs(x - x0)) < 1e-9


def test_free_fall_matches_analytic_with_linear_drag(airframe):
    x0 = np.zeros(12)
    x0[4] = 100.0
    T = 2.0
    x, _ = fly(airframe, x0, [0, 0, 0, 0], T)
    m, g, k = airframe.mass_kg, airframe.gravity_mps2, airframe.kftz
    vz = -(m * g / k) * (1 - math.exp(-k * T / m))
    z = 100.0 - (m * g / k) * (T - (m / k) * (1 - math.exp(-k * T / m)))
    assert x[5] == pytest.approx(vz, rel=1e-9)
    assert x[4] == pytest.approx(z, rel=1e-9)
    assert x[4] == pytest.approx(100.0 - 0.5 * g * T**2, abs=0.01)


@pytest.mark.parametrize("idx", [7, 9, 11])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_angular_drag_opposes_rate(airframe, idx, sign):
    x = np.zeros(12)
    x[idx] = sign * 3.0
    w = [airframe.hover_omega] * 4
    xd = derivative_of(x, w, np.ones(4), airframe.vector())
    assert np.sign(xd[idx]) == -sign
    expected = {7: airframe.kfax / airframe.ixx_kgm2, 9: airframe.kfay / airframe.iyy_kgm2,
                11: airframe.kfaz / airframe.izz_kgm2}[idx] * 9.0
    assert abs(xd[idx]) == pytest.approx(expected, rel=1e-12)


def test_rests_on_ground_and_cannot_fall_through(airframe):
    x, status = fly(airframe, np.zeros(12), [100.0] * 4, 3.0)
    assert status == dynamics.LANDED
    assert x[4] == 0.0 and x[5] == 0.0


def test_gentle_touchdown_lands_hard_impact_crashes(airframe):
    x0 = np.zeros(12)
    x0[4], x0[5] = 0.05, -0.5
    _, status = fly(airframe, x0, [150.0] * 4, 1.0)
    assert status == dynamics.LANDED
    x0[4], x0[5] = 2.0, -5.0
    _, status = fly(airframe, x0, [0.0] * 4, 2.0)
    assert status == dynamics.CRASHED


def test_rotor_speeds_bounded_to_omega_max(airframe):
    X = np.zeros((1, 12))
    X[0, 4] = 5
    W = np.zeros((1, 4))
    Wc = np.full((1, 4), 1e4)
    dynamics.step(X, W, Wc, np.ones((1, 4)), np.zeros((1, 4), bool), np.zeros((1, 4)),
                  np.zeros(1, dtype=np.int64), airframe.vector(), 0.002, 2, 3.0, 0.8)
    assert np.all(W == airframe.omega_max_rad_s)


def test_motor_lag_is_first_order(airframe):
    af = airframe.with_(motor_tau_s=0.05)
    X = np.zeros((1, 12))
    X[0, 4] = 50
    W = np.zeros((1, 4))
    Wc = np.full((1, 4), 300.0)
    for _ in range(25):  # 50 ms = one time constant
        dynamics.step(X, W, Wc, np.ones((1, 4)), np.zeros((1, 4), bool), np.zeros((1, 4)),
                      np.zeros(1, dtype=np.int64), af.vector(), 0.002, 2, 3.0, 0.8)
    assert W[0, 0] == pytest.approx(300 * (1 - math.exp(-1)), rel=1e-9)


def test_loss_of_motor1_pitches_down_yaws_and_loses_thrust(airframe):
    x = np.zeros(12)
    w = [airframe.hover_omega] * 4
    xd = derivative_of(x, w, np.array([0.45, 1, 1, 1]), airframe.vector())
    b, l, d = airframe.thrust_coeff_b, airframe.arm_length_m, airframe.drag_coeff_d
    w2 = airframe.hover_omega**2
    assert xd[9] == pytest.approx(-0.55 * b * l * w2 / airframe.iyy_kgm2, rel=1e-12)
    assert xd[11] == pytest.approx(0.55 * d * w2 / airframe.izz_kgm2, rel=1e-12)
    assert xd[5] == pytest.approx(-0.55 * b * w2 / airframe.mass_kg, rel=1e-12)
    assert xd[7] == 0.0


def test_fault_schedule_onset_and_stuck():
    fs = FaultSchedule([[MotorFault(1, 0.55, 40.0), MotorFault(3, 0.0, 10.0, "stuck")], []])
    W = np.full((2, 4), 200.0)
    fs.apply(9.99, W)
    assert np.all(fs.eff == 1) and not fs.stuck.any()
    W[0, 2] = 250.0
    fs.apply(10.0, W)
    assert fs.stuck[0, 2] and fs.stuck_w[0, 2] == 250.0
    fs.apply(40.0, W)
    assert fs.eff[0, 0] == pytest.approx(0.45) and np.all(fs.eff[1] == 1)


@pytest.mark.parametrize("spec,expect", [("1:0.55@40", (1, 0.55, 40.0, "loe")),
                                         ("2:30%@5", (2, 0.30, 5.0, "loe")),
                                         ("4:0@12:off", (4, 1.0, 12.0, "off")),
                                         ("3:0.2", (3, 0.2, 0.0, "loe"))])
def test_fault_spec_parsing(spec, expect):
    f = MotorFault.parse(spec)
    assert (f.motor, round(f.loss, 9), f.onset_s, f.kind) == expect


@pytest.mark.parametrize("bad", ["5:0.5@1", "0:0.5", "1:1.5@3", "1:nan@3", "1:0.5@-1", "x", "1:0.5@inf"])
def test_bad_fault_specs_are_refused(bad):
    with pytest.raises(ValueError):
        MotorFault.parse(bad)
