"""A payload picked up or dropped by the plant (events.py, Plant.payload), and the GPS outage
at the plant (Plant.set_gps, gps_outages): the model's numbers, the refusals, the noise kept."""
from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.airframe import load_airframe
from firmware_py.core.state import X_POS, X_VEL
from sim_bridge.plant import rigid_body
from sim_bridge.plant.body_params import BodyParams
from sim_bridge.plant.body_state import S_POS, S_RATE, S_VEL, S_WY
from sim_bridge.plant.events import LIFT_FRACTION, GpsOutage
from sim_bridge.plant.plant import Plant, initial_state
from sim_bridge.plant.world import from_flags

PELICAN = load_airframe("pelican")
SIX = from_flags(["--plant", "6dof", "--sensors", "ideal"])
G = PELICAN.gravity_mps2
M = PELICAN.mass_kg
L = PELICAN.arm_length_m


def hovering(world=SIX, z: float = 5.0) -> Plant:
    return Plant(PELICAN, x0=initial_state(z=z), world=world)


def test_a_payload_at_the_reference_point_adds_mass_only():
    body = BodyParams.from_airframe(PELICAN)
    loaded = body.with_payload(0.4, (0.0, 0.0, 0.0))
    assert loaded.mass_kg == pytest.approx(1.4)
    assert np.array_equal(loaded.inertia_kgm2, body.inertia_kgm2)      # a point mass at the CoM
    assert np.array_equal(loaded.motor_pos_m, body.motor_pos_m)
    assert np.array_equal(loaded.drag_center_m, body.drag_center_m)
    # In the plant: at the nominal hover speed the vehicle sinks at g m / (M + m), level, and its
    # reference point is where it was.
    p = hovering()
    w = p.body.hover_omega
    p.step([w] * 4)
    x0 = p.state
    p.payload(0.4)
    assert np.array_equal(p.state, x0)
    for _ in range(50):
        p.step([w] * 4)
    t = 0.1
    assert p.state[X_VEL[2]] == pytest.approx(-G * 0.4 / 1.4 * t, rel=1e-3)          # -0.28 m/s
    assert p.state[X_POS[2]] - x0[X_POS[2]] == pytest.approx(-0.5 * G * 0.4 / 1.4 * t * t, rel=2e-2)
    assert np.max(np.abs(p.S[0, list(S_RATE)])) < 1e-9


def test_an_offset_payload_torques_by_its_weight_and_is_trimmed_by_differential_thrust():
    """0.4 kg 5 cm forward and 10 cm below: CoM c = m r / (M + m) = (14.29, 0, -28.57) mm; the
    inertia about it by parallel axes; with equal rotors the torque about c is c_x T (nose down),
    the payload's weight torque m g x_p about the reference point less what the rotors' thrust
    deficit accelerates; the level hover trim is rotor 3 (at +x) 0.408 N above, rotor 1 0.408 N
    below the mean 3.43 N (T3 - T1 = c_x T / l)."""
    body = BodyParams.from_airframe(PELICAN)
    m, r = 0.4, np.array([0.05, 0.0, -0.1])
    loaded = body.with_payload(m, r)
    c = m * r / (M + m)
    assert c == pytest.approx([0.0142857, 0.0, -0.0285714], abs=1e-7)
    iyy = PELICAN.iyy_kgm2 + M * (c[0] ** 2 + c[2] ** 2) + m * ((r - c)[0] ** 2 + (r - c)[2] ** 2)
    assert loaded.inertia_kgm2[1, 1] == pytest.approx(iyy, rel=1e-12)                 # 0.01167
    assert loaded.inertia_kgm2[0, 2] == pytest.approx(-M * c[0] * c[2] - m * (r - c)[0] * (r - c)[2], rel=1e-12)
    assert loaded.mass_kg * G == pytest.approx(13.72)

    s = rigid_body.body_state_of(initial_state(z=5.0))
    bv = loaded.vector()
    w = body.hover_omega                                   # the nominal hover: T = M g
    d = rigid_body.derivative6_of(s, [w] * 4, np.ones(4), bv)
    thrust = M * G
    # Euler about the CoM with the product of inertia Ixz: [wx', wy', wz'] = I^-1 (0, c_x T, 0).
    expect = np.linalg.solve(loaded.inertia_kgm2, [0.0, c[0] * thrust, 0.0])
    assert d[list(S_RATE)] == pytest.approx(expect, rel=1e-9, abs=1e-12)
    assert d[S_WY] == pytest.approx(12.00, abs=0.01)                                   # rad/s^2, nose down
    assert c[0] * thrust * (M + m) == pytest.approx(m * G * r[0] * M, rel=1e-12)       # weight torque
    assert d[list(S_VEL)][2] == pytest.approx((thrust - (M + m) * G) / (M + m), rel=1e-9)

    total = (M + m) * G
    dt = c[0] * total / L                                  # T3 - T1
    assert dt / 2 == pytest.approx(0.4083, abs=1e-4)
    thrusts = np.array([total / 4 - dt / 2, total / 4, total / 4 + dt / 2, total / 4])
    trim = np.sqrt(thrusts / PELICAN.thrust_coeff_b)
    d = rigid_body.derivative6_of(s, trim, np.ones(4), bv)
    assert np.max(np.abs(d[list(S_VEL)])) < 1e-12
    assert abs(d[S_WY]) < 1e-12       # pitch balanced; roll and yaw nearly (d's cancel at the mean)
    assert np.max(np.abs(d[list(S_RATE)])) < 1e-3


def test_pick_up_and_drop_keep_every_point_s_velocity_momentum_and_energy():
    """Picked up while moving and turning, the reference point's state does not jump and the
    CoM moves to p + R c; dropped, linear momentum and kinetic energy are those of the body
    and the payload leaving with its point's velocity."""
    p = hovering()
    p.S[0, list(S_VEL)] = (1.0, -0.5, 0.2)
    p.S[0, list(S_RATE)] = (0.3, -0.2, 0.5)
    p.S[0, 6:10] = (math.cos(0.2), math.sin(0.2) * 0.6, math.sin(0.2) * 0.8, 0.0)   # tilted
    p.step([p.body.hover_omega] * 4)
    x0, s0 = p.state, p.S[0].copy()
    m, r = 0.5, np.array([0.08, -0.04, -0.12])
    p.payload(m, r)
    rot = np.array(rigid_body.rotation(s0)).reshape(3, 3)
    c = m * r / (M + m)
    assert np.allclose(p.state, x0, atol=1e-15)
    assert np.allclose(p.S[0, list(S_POS)], s0[list(S_POS)] + rot @ c, atol=1e-15)
    assert np.allclose(p.S[0, list(S_VEL)], s0[list(S_VEL)] + rot @ np.cross(s0[list(S_RATE)], c), atol=1e-15)

    for _ in range(20):
        p.step([p.body.hover_omega] * 4)
    s1, w = p.S[0].copy(), p.S[0, list(S_RATE)]
    rot = np.array(rigid_body.rotation(s1)).reshape(3, 3)
    loaded = p.body.with_payload(m, r)
    v_payload = s1[list(S_VEL)] + rot @ np.cross(w, r - c)
    momentum = (M + m) * s1[list(S_VEL)]
    energy = 0.5 * (M + m) * s1[list(S_VEL)] @ s1[list(S_VEL)] + 0.5 * w @ loaded.inertia_kgm2 @ w
    p.drop_payload()
    v_body = p.S[0, list(S_VEL)]
    assert np.allclose(M * v_body + m * v_payload, momentum, rtol=0, atol=1e-14)
    after = 0.5 * M * v_body @ v_body + 0.5 * w @ p.body.inertia_kgm2 @ w + 0.5 * m * v_payload @ v_payload
    assert after == pytest.approx(energy, rel=1e-13)
    assert np.allclose(p.state[list(X_VEL)], v_body, atol=1e-15)       # back at the reference point
    assert p.truth().payload_kg == 0.0
    assert [e.text() for e in p.drain_events()] == [
        "Plant: payload 0.5 kg picked up at (0.08, -0.04, -0.12) m FLU at 0.002 s",
        "Plant: payload 0.5 kg dropped at 0.042 s"]


def test_a_scheduled_payload_comes_at_its_onset_and_the_truth_says_what_is_carried():
    p = hovering()
    p.payload(0.3, (0.0, 0.02, 0.0), onset_s=0.01)
    p.drop_payload(onset_s=0.02)
    with pytest.raises(ValueError, match="already scheduled at 0.02 s, after 0.015 s"):
        p.payload(0.2, onset_s=0.015)
    carried = []
    for _ in range(12):
        p.step([p.body.hover_omega] * 4)
        carried.append((p.time_usec, p.truth().payload_kg, p.truth().payload_offset_flu))
    assert [t for t, kg, _ in carried if kg == 0.3] == list(range(10000, 20000, 2000))
    assert {r for _, kg, r in carried if kg == 0.3} == {(0.0, 0.02, 0.0)}
    assert carried[-1][1:] == (0.0, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("args, needle", [
    ((-0.1,), "payload mass must be a finite number >= 0 kg, got -0.1"),
    ((math.nan,), "payload mass must be a finite number >= 0 kg, got nan"),
    ((0.2, (0.0, math.inf, 0.0)), "payload offset must be 3 finite numbers (x, y, z m, body FLU), got (0.0, inf, 0.0)"),
    ((0.2, (0.1, 0.2)), "payload offset must be 3 finite numbers"),
    ((0.2, (0.2, 0.0, -0.2)), "payload offset [0.2, 0.0, -0.2] m is 0.283 m from the reference point, "
                              "beyond the arm length 0.24 m"),
    ((3.5,), "payload 3.5 kg too heavy: hover thrust 44.1 N with it is above 70% of the rotors' 59.3 N "
             "(4 b w_max^2) (at most 3.24 kg)"),
])
def test_payloads_the_plant_cannot_carry_are_refused_naming_the_values(args, needle):
    p = hovering()
    with pytest.raises(ValueError) as error:
        p.payload(*args)
    assert needle in str(error.value)
    assert p.truth().payload_kg == 0.0 and not p.drain_events()


def test_the_lift_margin_and_the_drop_refusals():
    thrust_max = 4 * PELICAN.thrust_coeff_b * PELICAN.omega_max_rad_s ** 2
    heaviest = LIFT_FRACTION * thrust_max / G - M                       # 3.24 kg
    p = hovering()
    with pytest.raises(ValueError, match="no payload to drop: the vehicle carries nothing"):
        p.drop_payload()
    p.payload(heaviest - 1e-6)
    with pytest.raises(ValueError, match="already carrying a payload of 3.2"):
        p.payload(0.1)
    p.drop_payload()
    with pytest.raises(ValueError, match="too heavy"):
        p.payload(heaviest + 1e-6)


def test_the_paper_plant_takes_the_mass_and_refuses_an_offset():
    p = hovering(world=from_flags(["--plant", "paper"]))
    with pytest.raises(ValueError, match=r"payload offset \[0.05, 0.0, 0.0\] m: the paper plant has no centre of mass"):
        p.payload(0.4, (0.05, 0.0, 0.0))
    p.payload(0.4)
    for _ in range(50):
        p.step([PELICAN.hover_omega] * 4)
    assert p.state[X_VEL[2]] == pytest.approx(-G * 0.4 / 1.4 * 0.1, rel=1e-3)
    p.drop_payload()
    v = p.state[X_VEL[2]]
    for _ in range(50):
        p.step([PELICAN.hover_omega] * 4)
    assert p.state[X_VEL[2]] == pytest.approx(v, abs=3e-5)     # carried again; drag 1.8e-4 m/s^2 at 0.28 m/s


# --- GPS outage --------------------------------------------------------------------------------

SENSING = from_flags(["--plant", "6dof", "--sensors", "realistic", "--world-seed", "3"])


def fly_level(p: Plant, seconds: float) -> list:
    out = []
    for _ in range(round(seconds / p.dt)):
        p.step([p.body.hover_omega] * 4)
        out.append((p.time_usec, p.reading, list(p.gps_fixes)))
    return out


def test_a_gps_outage_stops_delivery_only_and_the_noise_stays_the_same():
    plain = fly_level(hovering(SENSING), 3.0)
    p = hovering(SENSING)
    p.set_gps(False, onset_s=1.0)
    p.set_gps(True, onset_s=2.0)
    out = fly_level(p, 3.0)
    events = [(e.time_usec, e.kind, e.text()) for e in p.drain_events()]
    assert events == [(1_000_000, "gps_off", "Plant: GPS off (no fixes delivered) at 1.000 s"),
                      (2_000_000, "gps_on", "Plant: GPS back at 2.000 s")]
    delivered = 0
    for (t, reading, fixes), (t0, reading0, fixes0) in zip(out, plain):
        assert t == t0 and reading == reading0                 # IMU, mag, baro: the same numbers
        if 1_000_000 <= t < 2_000_000:
            assert fixes == []
        else:
            assert fixes == fixes0                             # the same fixes after it
            delivered += len(fixes)
    assert delivered == 10 and sum(len(f) for _, _, f in plain) == 15    # 5 Hz, 120 ms late: 0.12 ... 2.92 s


def test_scheduled_outages_and_their_refusals():
    p = Plant(PELICAN, x0=initial_state(z=5.0), world=SENSING, gps_outages=[GpsOutage.parse("0.4:0.2")])
    seen = [(t, bool(f)) for t, _, f in fly_level(p, 1.0) if f]
    assert [t for t, _ in seen] == [120_000, 320_000, 720_000, 920_000]     # not 0.4 s's, due at 0.52 s
    assert p.truth().gps_delivered
    assert GpsOutage.parse(" 30 : 10 ") == GpsOutage(30.0, 10.0)
    for bad, needle in [("30", "expected START:DURATION"), ("a:1", "expected START:DURATION"),
                        ("-1:5", "start must be a finite number >= 0 s, got -1.0"),
                        ("5:0", "duration must be a finite number > 0 s, got 0.0"),
                        ("5:nan", "duration must be a finite number > 0 s, got nan")]:
        with pytest.raises(ValueError, match=needle):
            GpsOutage.parse(bad)
    with pytest.raises(ValueError, match="needs realistic sensors"):
        Plant(PELICAN, world=SIX, gps_outages=[GpsOutage(1.0, 1.0)])
    with pytest.raises(ValueError, match="no GPS to switch: the plant has ideal sensors"):
        hovering().set_gps(False)
