"""The 6-DOF rigid-body plant (sim_bridge/plant/rigid_body.py) against the paper's model, an
independent integration of Euler's equations, conservation laws and hand-computed numbers."""
from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_py.airframe import load_airframe
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.flight_core import ND, CoreState, FlightCore
from firmware_py.core.quad_model import derivative_of
from firmware_py.core.state import (NX, X_ATT, X_P, X_PHI, X_POS, X_PSI, X_Q, X_R, X_RATE,
                                    X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z)
from firmware_py.core.trajectories import make_trajectory
from sim_bridge.plant import dynamics
from sim_bridge.plant import rigid_body as rb
from sim_bridge.plant.body_params import BodyParams
from sim_bridge.plant.body_state import (NS, S_POS, S_PZ, S_QUAT, S_QW, S_QX, S_QY, S_QZ, S_RATE,
                                         S_VEL, S_VX, S_VY, S_VZ, S_WY, S_WZ)

AF = load_airframe("pelican")
G = AF.gravity_mps2



def _as_paper(bp: BodyParams) -> BodyParams:
    """The rigid body with only the paper's drag (no rotor drag), to compare with its model."""
    return dataclasses.replace(bp, rotor_drag=0.0)

def _plant_arrays(n=1):
    """W, W_cmd, faults (no fault), flag (airborne), WIND, F_SPEC for n vehicles."""
    faults = (np.ones((n, 4)), np.zeros((n, 4), dtype=np.bool_), np.zeros((n, 4)))
    return (np.zeros((n, 4)), np.zeros((n, 4)), faults, np.full(n, dynamics.AIRBORNE),
            np.zeros((n, 3)), np.zeros((n, 3)))


def _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC, dt=1e-3, substeps=2):
    rb.step6(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC, dt, substeps, 3.0, 0.8)


def _rot(q):
    """R (body -> world) of a unit quaternion (w, x, y, z), plain numpy."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _x12(**values):
    x = np.zeros(NX)
    for name, v in values.items():
        x[globals()[name]] = v
    return x


# ---------------------------------------------------------------------------------------------
# Closed loop: the autopilot's core flying either plant from the same start.

def _fly(six_dof, traj, duration, start, af=AF, bp=None, hz=500.0):
    """The core on `dynamics` (paper's model) or on `rigid_body`; the paper-state log (T, NX)."""
    dt = 1.0 / hz
    steps = int(round(duration * hz))
    ref = traj(np.arange(steps) * dt)
    core, cs = FlightCore(CoreConfig(gains=load_gains("default")), af, dt), CoreState.new(1)
    X = start[None].copy()
    S = rb.body_state_of(start)[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    flag[:] = dynamics.LANDED
    diag = np.zeros((1, ND))
    bp = _as_paper(BodyParams.from_airframe(af)).vector() if bp is None else bp
    log = np.empty((steps, NX))
    for k in range(steps):
        core.step(cs, X, np.full((1, 3), np.nan), ref[k:k + 1], k * dt, W_cmd, diag)
        if six_dof:
            rb.step6(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC, dt, 2, 3.0, 0.8)
            rb.paper_states(S, X)
        else:
            dynamics.step(X, W, W_cmd, *faults, flag, af.vector(), dt, 2, 3.0, 0.8)
        log[k] = X[0]
    assert flag[0] != dynamics.CRASHED
    return log, ref


CLOSED_LOOP = {
    # name: trajectory, start, bound on position (m), bound on attitude (rad).
    # A take-off to 2 m with a 1.1 m lateral offset: tilts of 0.15 rad, no yaw asked.
    "hover": (make_trajectory("hover", x=1.0, y=-0.5, z=2.0), _x12(), 1e-3, 5e-3),
    # Eqs (41)-(43) from rest below the start: the take-off jerk tilts it 0.24 rad in roll.
    "helix": (make_trajectory("helix"), _x12(X_X=20.0, X_Y=10.0), 1e-3, 2e-3),
    # The offset hover with 0.3 rad of yaw to undo while tilted.
    "hover-yaw": (make_trajectory("hover", x=1.0, y=-0.5, z=2.0), _x12(X_PSI=0.3), 0.03, 0.03),
}


def _small_angle_error(log, hz=500.0):
    """Per axis, the integral of |Euler-angle rate - body rate| along a flight: what the
    paper's model (phi' = p, theta' = q, psi' = r) drops, accumulated without feedback."""
    f, th = log[:, X_PHI], log[:, X_THETA]
    q, r = log[:, X_Q], log[:, X_R]
    turn = q * np.sin(f) + r * np.cos(f)
    rates = np.c_[np.tan(th) * turn, q * (np.cos(f) - 1.0) - r * np.sin(f),
                  turn / np.cos(th) - r]
    return np.abs(rates).sum(axis=0) / hz


@pytest.mark.parametrize("name", sorted(CLOSED_LOOP))
def test_closed_loop_flight_agrees_with_the_paper_model(name):
    """The models differ by what the small-angle model drops: Euler rates = body rates (its
    integral along the flight bounds each angle's difference: measured hover 0.53/0.20/3.8
    mrad against 1.1/0.37/11, helix 0.018/0.22/0.85 against 0.018/0.27/1.9, hover-yaw
    11/9.1/3.2 against 34/23/13), and, orders smaller, the gyroscopic sign (2 I_r/I_x q gamma)
    and drag in body vs world axes ((K_z - K_x)/m tilt v ~ 1e-5 m/s^2), hence the 1.5x and
    1e-5 rad. Positions: measured 2.2e-5 m (hover), 1.1e-4 m (helix), 1.2e-2 m (hover-yaw,
    the only case with a first-order term, tan(theta) r). A wrong sign diverges by metres."""
    traj, start, pos_bound, att_bound = CLOSED_LOOP[name]
    paper, ref = _fly(False, traj, 20.0, start)
    body, _ = _fly(True, traj, 20.0, start)
    pos = np.abs(paper[:, list(X_POS)] - body[:, list(X_POS)]).max()
    att = np.abs(paper[:, list(X_ATT)] - body[:, list(X_ATT)]).max(axis=0)
    assert np.abs(paper[-1, list(X_POS)] - ref[-1, :3]).max() < 0.3    # it flew the path
    assert np.abs(paper[:, list(X_ATT)]).max() > 0.05                    # and it tilted
    assert pos < pos_bound, pos
    assert att.max() < att_bound, att
    assert np.all(att < 1.5 * _small_angle_error(body) + 1e-5), (att, _small_angle_error(body))


def test_closed_loop_with_motor_lag_and_rotor_reaction_stays_close():
    """With a 30 ms motor the rotors' reaction torque (I_r dw/dt, absent from the paper's
    model) is on; it nudges yaw (measured 3.8e-3 rad) but the flights stay together."""
    af = AF.with_(motor_tau_s=0.03)
    bp = _as_paper(BodyParams.from_airframe(af))
    assert bp.rotor_reaction
    traj, start, _, _ = CLOSED_LOOP["helix"]
    paper, _ = _fly(False, traj, 20.0, start, af=af)
    body, _ = _fly(True, traj, 20.0, start, af=af, bp=bp.vector())
    assert np.abs(paper[:, list(X_POS)] - body[:, list(X_POS)]).max() < 0.01
    assert np.abs(paper[:, X_PSI] - body[:, X_PSI]).max() < 0.02


# ---------------------------------------------------------------------------------------------
# Rotation alone: precession against an independent integration, conservation.

SPIN_INERTIA = np.array([[0.010, 0.0005, -0.0003], [0.0005, 0.015, 0.0004],
                         [-0.0003, 0.0004, 0.022]])


def _free_body():
    """No rotors, no drag, asymmetric full inertia (gravity only moves the CoM)."""
    base = BodyParams.from_airframe(AF)
    return dataclasses.replace(base, inertia_kgm2=SPIN_INERTIA, lin_drag=np.zeros(3),
                               ang_drag=np.zeros(3), rotor_inertia_kgm2=0.0).vector()


def _spin_start():
    s = rb.body_state_of(_x12(X_PHI=0.25, X_PSI=0.3))
    s[list(S_RATE)] = (1.0, -0.5, 20.0)              # 20 rad/s of yaw, a transverse rate
    s[S_PZ] = 1e6                                    # far from the ground
    return s


def _spin(s0, duration, hz, substeps):
    S = s0[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    bp = _free_body()
    out = [S[0].copy()]
    for _ in range(int(round(duration * hz))):
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC, 1.0 / hz, substeps)
        out.append(S[0].copy())
    return np.array(out)


def _euler_reference(s0, t):
    """Euler's equations and q' = q (x) (0, w) / 2 in plain numpy, by scipy at rtol 1e-10."""
    inertia, inv = SPIN_INERTIA, np.linalg.inv(SPIN_INERTIA)

    def f(_, y):
        (qw, qx, qy, qz), w = y[:4], y[4:]
        p, q, r = w
        qdot = 0.5 * np.array([-qx * p - qy * q - qz * r, qw * p + qy * r - qz * q,
                               qw * q - qx * r + qz * p, qw * r + qx * q - qy * p])
        return np.r_[qdot, inv @ -np.cross(w, inertia @ w)]

    y0 = np.r_[s0[list(S_QUAT)], s0[list(S_RATE)]]
    sol = solve_ivp(f, (0.0, t[-1]), y0, t_eval=t, rtol=1e-10, atol=1e-12, method="DOP853")
    return sol.y.T


def test_precession_matches_an_independent_integration():
    """RK4 at 2 kHz on a 20 rad/s spin: h w = 0.01, a global error ~ T w (h w)^4 / 100 ~ 1e-8
    in the rates (measured 5.7e-9 rad/s, 1.6e-10 in q). Halving the step from 1 kHz cuts the
    error ~12x (4th order), so what is left is truncation, not a different model."""
    s0, t = _spin_start(), np.arange(5001) * 1e-3
    ref = _euler_reference(s0, t)
    fine, coarse = _spin(s0, 5.0, 1000.0, 2), _spin(s0, 5.0, 1000.0, 1)
    tilt = np.degrees(np.arccos([_rot(q)[2, 2] for q in ref[:, :4]]))
    assert tilt.max() - tilt.min() > 10.0                  # the precession is visible
    err = np.abs(fine[:, list(S_RATE)] - ref[:, 4:]).max()
    err_q = np.abs(fine[:, list(S_QUAT)] - ref[:, :4]).max()
    err_coarse = np.abs(coarse[:, list(S_RATE)] - ref[:, 4:]).max()
    assert err < 2e-8, err
    assert err_q < 2e-9, err_q
    assert err_coarse / err > 8.0


def test_torque_free_spin_conserves_world_momentum_and_energy():
    s = _spin(_spin_start(), 10.0, 1000.0, 1)
    momentum = np.array([_rot(x[list(S_QUAT)]) @ SPIN_INERTIA @ x[list(S_RATE)] for x in s])
    energy = np.array([0.5 * x[list(S_RATE)] @ SPIN_INERTIA @ x[list(S_RATE)] for x in s])
    drift = np.abs(momentum - momentum[0]).max() / np.linalg.norm(momentum[0])
    assert drift < 1e-6, drift                             # measured 1.5e-10
    assert np.abs(energy - energy[0]).max() / energy[0] < 1e-6
    assert np.abs(np.linalg.norm(s[:, list(S_QUAT)], axis=1) - 1.0).max() < 1e-12


def test_rotor_spin_up_reacts_on_the_body():
    """A lagging rotor 1 (spin +1) spinning up in free space turns the body the other way:
    I_zz r + I_r w_1 = 0 (its thrust and drag torque are off: eff = 0)."""
    bp = dataclasses.replace(BodyParams.from_airframe(AF.with_(motor_tau_s=0.05)),
                             ang_drag=np.zeros(3))
    S = _spin_start()[None].copy()
    S[0, list(S_RATE)] = 0.0
    W, W_cmd, (_, stuck, stuck_w), flag, WIND, F_SPEC = _plant_arrays()
    W_cmd[0, 0] = 300.0
    for _ in range(100):
        _step(S, W, W_cmd, (np.zeros((1, 4)), stuck, stuck_w), flag, bp.vector(), WIND, F_SPEC)
    assert 0.8 * 300.0 < W[0, 0] < 300.0
    assert S[0, S_WZ] == pytest.approx(-AF.irotor_kgm2 * W[0, 0] / AF.izz_kgm2, rel=1e-9)
    off = dataclasses.replace(bp, rotor_reaction=False).vector()
    S[0, list(S_RATE)], W[:] = 0.0, 0.0
    for _ in range(100):
        _step(S, W, W_cmd, (np.zeros((1, 4)), stuck, stuck_w), flag, off, WIND, F_SPEC)
    assert S[0, S_WZ] == 0.0


def test_each_motor_follows_its_own_lag():
    draw = SimpleNamespace(tau_s=np.array([0.05, 0.0, 0.02, 0.0]))
    bp = BodyParams.from_airframe(AF, draw).vector()
    S = _spin_start()[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    W_cmd[:] = 200.0, 200.0, 200.0, 900.0
    _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC, dt=2e-3, substeps=2)
    expected = [200.0 * (1 - np.exp(-2e-3 / 0.05)), 200.0, 200.0 * (1 - np.exp(-2e-3 / 0.02)),
                AF.omega_max_rad_s]
    np.testing.assert_allclose(W[0], expected, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# Equilibria and the accelerometer.

def test_hover_equilibrium_stays_put_and_reads_g():
    bp = BodyParams.from_airframe(AF)
    S = rb.body_state_of(_x12(X_X=1.0, X_Y=2.0, X_Z=5.0, X_PSI=0.7))[None].copy()
    s0 = S[0].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    W_cmd[:] = bp.hover_omega
    for _ in range(1000):
        _step(S, W, W_cmd, faults, flag, bp.vector(), WIND, F_SPEC)
    assert np.abs(S[0] - s0).max() < 1e-9
    np.testing.assert_allclose(F_SPEC[0], (0.0, 0.0, G), atol=1e-9)


def test_resting_on_the_ground_reads_g_and_free_fall_reads_zero():
    bp = BodyParams.from_airframe(AF).vector()
    S = rb.body_state_of(_x12(X_PSI=1.2))[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    W_cmd[:] = 100.0                                     # spinning, not enough to lift
    for _ in range(500):
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    assert flag[0] == dynamics.LANDED
    np.testing.assert_allclose(F_SPEC[0], (0.0, 0.0, G), atol=1e-12)
    assert rb.paper_state_of(S[0])[X_PSI] == pytest.approx(1.2, abs=1e-12)   # yaw kept
    assert S[0, S_PZ] == 0.0
    # Free fall for 0.2 s from 100 m: only drag, K_z v / m < 6.4e-4 * 2 m/s.
    S = rb.body_state_of(_x12(X_Z=100.0, X_PHI=0.3))[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    for _ in range(200):
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    assert np.abs(F_SPEC[0]).max() < 2e-3
    assert S[0, S_VZ] == pytest.approx(-G * 0.2, rel=1e-3)


def test_wind_drags_the_body_along():
    """A 3 m/s wind on a level hover: the airframe's drag plus the rotors' (c sum |w_i|),
    the latter ~100 times the former (Table I's kft is 5.6e-4 N/(m/s))."""
    body = BodyParams.from_airframe(AF)
    s = rb.body_state_of(_x12(X_Z=5.0))
    w = np.full(4, AF.hover_omega)
    sdot = rb.derivative6_of(s, w, np.ones(4), body.vector(), (3.0, 0.0, 0.0))
    rotor = body.rotor_drag * w.sum()
    assert sdot[S_VX] == pytest.approx((AF.kftx + rotor) * 3.0 / AF.mass_kg, rel=1e-12)
    assert rotor > 50 * AF.kftx
    assert sdot[S_VY] == pytest.approx(0.0, abs=1e-12)
    plain = rb.derivative6_of(s, w, np.ones(4), _as_paper(body).vector(), (3.0, 0.0, 0.0))
    assert plain[S_VX] == pytest.approx(AF.kftx * 3.0 / AF.mass_kg, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Signs and coefficients against the paper's model.

def test_torque_signs_reproduce_the_paper():
    """Small deflection from hover, small angles, no rates: body accelerations equal the
    paper's (which has no gyroscopic term at zero rates)."""
    bp = BodyParams.from_airframe(AF).vector()
    x = _x12(X_Z=3.0, X_PHI=1e-3, X_THETA=-2e-3, X_PSI=0.4)
    for dw in ([8.0, 0, 0, 0], [0, 8.0, 0, 0], [0, 0, 8.0, 0], [0, 0, 0, 8.0], [3.0, -5, 2, 7]):
        w = AF.hover_omega + np.array(dw)
        paper = derivative_of(x, w, np.ones(4), AF.vector())
        body = rb.derivative6_of(rb.body_state_of(x), w, np.ones(4), bp)
        np.testing.assert_allclose(body[list(S_RATE)], paper[list(X_RATE)], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(body[list(S_VEL)], paper[[X_VX, X_VY, X_VZ]], rtol=1e-9,
                                   atol=1e-12)
        assert np.abs(paper[list(X_RATE)]).max() > 1.0       # a real torque was compared


def test_gyroscopic_term_is_physical_and_opposite_to_the_paper():
    """-w x H with H = I_r (w1 - w2 + w3 - w4) z: pdot gets -I_r/I_x q gamma, the paper +."""
    bp = BodyParams.from_airframe(AF).vector()
    x = _x12(X_Z=3.0, X_P=0.0, X_Q=-0.2)
    w = AF.hover_omega + np.array([5.0, -3.0, 2.0, 7.0])
    gamma = w[0] - w[1] + w[2] - w[3]
    paper = derivative_of(x, w, np.ones(4), AF.vector())
    body = rb.derivative6_of(rb.body_state_of(x), w, np.ones(4), bp)
    gyro = AF.irotor_kgm2 / AF.ixx_kgm2 * x[X_Q] * gamma
    assert body[S_RATE[0]] - paper[X_P] == pytest.approx(-2.0 * gyro, rel=1e-9)


def test_ten_percent_less_thrust_on_motor_1_pitches_nose_up():
    """b_1 0.9 b at hover speed: tau_y = l (0.9 b - b) w^2 (motor 1 at -x), thrust 0.1 b w^2
    short; roll and yaw untouched."""
    draw = SimpleNamespace(b_scale=np.array([0.9, 1.0, 1.0, 1.0]))
    bp = BodyParams.from_airframe(AF, draw).vector()
    w = np.full(4, AF.hover_omega)
    sdot = rb.derivative6_of(rb.body_state_of(_x12(X_Z=3.0)), w, np.ones(4), bp)
    lost = 0.1 * AF.thrust_coeff_b * w[0] ** 2
    assert sdot[S_WY] == pytest.approx(-AF.arm_length_m * lost / AF.iyy_kgm2, rel=1e-12)
    assert sdot[S_RATE[0]] == pytest.approx(0.0, abs=1e-12)
    assert sdot[S_WZ] == pytest.approx(0.0, abs=1e-12)
    assert sdot[S_VX + 2] == pytest.approx(-lost / AF.mass_kg, rel=1e-9)


def test_state_conversions_round_trip():
    x = _x12(X_X=1.0, X_Y=-2.0, X_Z=3.0, X_VX=0.1, X_VY=0.2, X_VZ=-0.3, X_PHI=0.4,
             X_THETA=-0.5, X_PSI=2.9, X_P=0.7, X_Q=-0.8, X_R=0.9)
    s = rb.body_state_of(x)
    assert np.linalg.norm(s[list(S_QUAT)]) == pytest.approx(1.0, abs=1e-15)
    np.testing.assert_allclose(rb.paper_state_of(s), x, atol=1e-14)
    # R of the quaternion is Rz(psi) Ry(theta) Rx(phi), the paper's.
    cf, sf, ct, st = np.cos(0.4), np.sin(0.4), np.cos(-0.5), np.sin(-0.5)
    cp, sp = np.cos(2.9), np.sin(2.9)
    rz = np.array([[cp, -sp, 0], [sp, cp, 0], [0, 0, 1]])
    ry = np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])
    rx = np.array([[1, 0, 0], [0, cf, -sf], [0, sf, cf]])
    np.testing.assert_allclose(_rot(s[list(S_QUAT)]), rz @ ry @ rx, atol=1e-15)
    assert (S_QW, S_QX, S_QY, S_QZ) == S_QUAT and len(S_POS) == 3 and NS == 13


# ---------------------------------------------------------------------------------------------
# Payload and validation.

def test_payload_parallel_axes_by_hand():
    """0.2 kg at (0.1, 0, -0.05) on the 1 kg Pelican: CoM (1/60, 0, -1/120); about it the
    inertia gains mu (|r|^2 E - r r^T) with mu = 1 * 0.2 / 1.2 = 1/6."""
    bp = BodyParams.from_airframe(AF).with_payload(0.2, (0.1, 0.0, -0.05))
    assert bp.mass_kg == pytest.approx(1.2)
    mu = 1.0 / 6.0
    ixz = -mu * 0.1 * -0.05                                  # -mu x z
    expected = np.array([[8.1e-3 + mu * 0.0025, 0.0, ixz],
                         [0.0, 8.1e-3 + mu * 0.0125, 0.0],
                         [ixz, 0.0, 14.2e-3 + mu * 0.01]])
    np.testing.assert_allclose(bp.inertia_kgm2, expected, rtol=1e-12)
    np.testing.assert_allclose(bp.inertia_kgm2[0], (8.516666666666667e-3, 0.0, 8.333333333333e-4),
                               rtol=1e-9)
    np.testing.assert_allclose(bp.motor_pos_m[2], (0.24 - 1 / 60, 0.0, 1 / 120), rtol=1e-12)
    np.testing.assert_allclose(bp.drag_center_m, (-1 / 60, 0.0, 1 / 120), rtol=1e-12)


def test_payload_at_the_nose_tips_it_nose_down():
    """Equal rotor speeds, payload forward (+x): the CoM moves forward, the rear motors'
    longer lever pitches the nose down (theta > 0 in FLU), and the tilt pushes it forward."""
    bp = BodyParams.from_airframe(AF).with_payload(0.1, (0.05, 0.0, 0.0))
    S = rb.body_state_of(_x12(X_Z=10.0))[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    W_cmd[:] = bp.hover_omega
    for _ in range(300):
        _step(S, W, W_cmd, faults, flag, bp.vector(), WIND, F_SPEC)
    x = rb.paper_state_of(S[0])
    assert x[X_THETA] > 0.05 and x[X_Q] > 0.0
    assert abs(x[X_PHI]) < 1e-9 and abs(x[X_PSI]) < 1e-9
    assert x[X_VX] > 0.0


@pytest.mark.parametrize("change, field", [
    ({"mass_kg": 0.0}, "mass_kg"),
    ({"mass_kg": float("nan")}, "mass_kg"),
    ({"inertia_kgm2": np.diag([1e-2, -1e-3, 1e-2])}, "inertia_kgm2"),
    ({"inertia_kgm2": np.array([[1e-2, 1e-3, 0], [0, 1e-2, 0], [0, 0, 1e-2]])}, "inertia_kgm2"),
    ({"b": (5e-5, 5e-5, 0.0, 5e-5)}, "b"),
    ({"d": (1e-6, -1e-6, 1e-6, 1e-6)}, "d"),
    ({"tau_s": (0.0, 0.0, -0.01, 0.0)}, "tau_s"),
    ({"omega_max_rad_s": 0.0}, "omega_max_rad_s"),
    ({"lin_drag": (0.0, float("inf"), 0.0)}, "lin_drag"),
    ({"spin": (1.0, 1.0, 0.5, -1.0)}, "spin"),
])
def test_validation_names_the_field(change, field):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(BodyParams.from_airframe(AF), **change)


def test_draw_scales_the_airframe():
    draw = SimpleNamespace(mass_scale=1.1, inertia_scale=np.array([1.0, 1.2, 0.9]),
                           b_scale=np.array([1.0, 1.0, 0.95, 1.0]), d_scale=np.ones(4),
                           arm_scale=0.9, tau_s=np.full(4, 0.02))
    bp = BodyParams.from_airframe(AF, draw)
    assert bp.mass_kg == pytest.approx(1.1)
    np.testing.assert_allclose(np.diag(bp.inertia_kgm2), (8.1e-3, 9.72e-3, 12.78e-3))
    assert bp.b[2] == pytest.approx(0.95 * AF.thrust_coeff_b)
    np.testing.assert_allclose(bp.motor_pos_m[3], (0.0, 0.216, 0.0))
    assert bp.rotor_reaction and not BodyParams.from_airframe(AF).rotor_reaction
    with pytest.raises(ValueError, match="b must be > 0"):
        BodyParams.from_airframe(AF, SimpleNamespace(b_scale=np.array([1.0, 0.0, 1.0, 1.0])))


def test_ground_impact_and_tilted_touchdown_crash():
    bp = BodyParams.from_airframe(AF).vector()
    for x, crashed in ((_x12(X_Z=1.0), True),                       # 4.4 m/s > 3 m/s
                       (_x12(X_Z=0.05), False),                     # 1 m/s: lands
                       (_x12(X_Z=0.05, X_THETA=0.9), True)):        # tilted past 0.8 rad
        S = rb.body_state_of(x)[None].copy()
        W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
        for _ in range(1000):
            _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
        assert (flag[0] == dynamics.CRASHED) == crashed
        if not crashed:
            assert flag[0] == dynamics.LANDED and S[0, S_PZ] == 0.0


def test_a_body_sliding_on_its_legs_is_braked_by_friction_and_the_accelerometer_feels_it():
    """Motors off, resting level at 1 m/s east: Coulomb friction (GROUND_FRICTION 0.5) takes
    0.5 g, so it stops after v / (0.5 g) = 0.204 s and 0.102 m, and F_SPEC reads -0.5 g on
    body x (the paper's model stops it in one substep, a 100 g blow no IMU would read)."""
    bp = BodyParams.from_airframe(AF).vector()
    S = rb.body_state_of(_x12(X_VX=1.0))[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    flag[:] = dynamics.LANDED
    for _ in range(100):                                 # 0.1 s
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    assert flag[0] == dynamics.LANDED
    assert S[0, S_VX] == pytest.approx(1.0 - rb.GROUND_FRICTION * G * 0.1, abs=1e-4)   # and a little drag
    np.testing.assert_allclose(F_SPEC[0], (-rb.GROUND_FRICTION * G, 0.0, G), atol=1e-3)
    for _ in range(200):
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    assert S[0, S_VX] == 0.0
    assert S[0, S_POS[0]] == pytest.approx(1.0 / (2 * rb.GROUND_FRICTION * G), abs=2e-3)
    np.testing.assert_allclose(F_SPEC[0], (0.0, 0.0, G), atol=1e-12)


def test_a_tilted_touchdown_settles_level_at_the_levelling_rate():
    """0.1 rad of pitch at z = 0, falling at 0.2 m/s: it lands, and the legs level it at
    GROUND_LEVEL_RATE (10 rad/s): 0.05 rad left after 5 ms, level (yaw kept) after 10 ms. The
    touchdown's impulse is in F_SPEC: the 0.2 m/s stopped within the first 1 ms period."""
    bp = BodyParams.from_airframe(AF).vector()
    S = rb.body_state_of(_x12(X_THETA=0.1, X_VZ=-0.2, X_PSI=0.7))[None].copy()
    W, W_cmd, faults, flag, WIND, F_SPEC = _plant_arrays()
    _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    assert flag[0] == dynamics.LANDED
    assert F_SPEC[0, 2] > G + 0.15 / 1e-3                    # 0.2 m/s (less the fall) in 1 ms
    for _ in range(4):
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    tilt = np.arccos(_rot(S[0, S_QUAT])[2, 2])
    assert tilt == pytest.approx(0.1 - rb.GROUND_LEVEL_RATE * 5e-3, abs=2e-3)
    for _ in range(6):
        _step(S, W, W_cmd, faults, flag, bp, WIND, F_SPEC)
    x = rb.paper_state_of(S[0])
    assert x[X_PHI] == 0.0 and x[X_THETA] == 0.0 and x[X_PSI] == pytest.approx(0.7, abs=1e-12)
    np.testing.assert_allclose(F_SPEC[0], (0.0, 0.0, G), atol=1e-9)
