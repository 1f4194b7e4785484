"""Physical parameters of the 6-DOF rigid-body plant (rigid_body.py), and their packed vector.

Everything is in the body FLU frame with its origin at the centre of mass (CoM). Rotors are
numbered as in the paper (docs/rigid_body.md): motor 1 at -x, 2 at -y, 3 at +x, 4 at +y, all
thrusting along body +z; spin +1 is a rotor turning about +z (counter-clockwise seen from
above), whose drag reaction on the body is about -z. Motors 1 and 3 spin +1, 2 and 4 spin -1:
that reproduces the paper's tau_z = d (-q1 + q2 - q3 + q4).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from firmware_py.airframe import Airframe

# Index of each entry of BodyParams.vector(). Scalars first; then the symmetric inertia and
# its inverse (upper triangle); drag; then per-motor blocks of 4, entry i at BASE + i.
(BP_M, BP_INV_M, BP_G, BP_MG, BP_IR, BP_WMAX, BP_RXN,
 BP_IXX, BP_IXY, BP_IXZ, BP_IYY, BP_IYZ, BP_IZZ,
 BP_JXX, BP_JXY, BP_JXZ, BP_JYY, BP_JYZ, BP_JZZ,
 BP_KLX, BP_KLY, BP_KLZ, BP_KAX, BP_KAY, BP_KAZ, BP_CPX, BP_CPY, BP_CPZ) = range(28)
BP_B0 = 28       # thrust coefficient b_i (N/(rad/s)^2)
BP_D0 = 32       # drag-torque coefficient d_i (N m/(rad/s)^2)
BP_SPIN0 = 36    # spin direction, +1 or -1
BP_TAU0 = 40     # motor time constant (s), 0 = instant
BP_RX0 = 44      # rotor position x, y, z (m, body FLU, from the CoM)
BP_RY0 = 48
BP_RZ0 = 52
# Derived, so a kernel multiplies: torque per unit eff*w^2 of rotor i about x, y, z
# (y_i b_i, -x_i b_i, -spin_i d_i), and rotor angular momentum per unit speed spin_i I_r.
BP_TX0 = 56
BP_TY0 = 60
BP_TZ0 = 64
BP_HR0 = 68
BP_KRD = 72     # rotor drag per unit rotor speed (N/(rad/s)/(m/s)), in-plane
NBP = 73

# Where each motor sits on an arm of length 1 (paper numbering) and how it spins.
_ARMS = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_SPIN = np.array([1.0, -1.0, 1.0, -1.0])


def _arr(value, shape, name) -> np.ndarray:
    a = np.array(value, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class BodyParams:
    mass_kg: float
    inertia_kgm2: np.ndarray            # (3, 3) about the CoM, symmetric positive definite
    rotor_inertia_kgm2: float           # each rotor about its axis
    motor_pos_m: np.ndarray             # (4, 3) from the CoM
    spin: np.ndarray                    # (4,) +1 / -1
    b: np.ndarray                       # (4,) thrust T_i = b_i w_i^2
    d: np.ndarray                       # (4,) drag torque Q_i = d_i w_i^2
    tau_s: np.ndarray                   # (4,) first-order motor lag, 0 = instant
    omega_max_rad_s: float
    lin_drag: np.ndarray                # (3,) N/(m/s), body axes, on the air-relative velocity
    ang_drag: np.ndarray                # (3,) N m/(rad/s)^2, body axes, -K w|w|
    gravity_mps2: float
    drag_center_m: np.ndarray = field(default_factory=lambda: np.zeros(3))  # where lin drag acts
    rotor_reaction: bool = True         # the body feels -I_r dw/dt of each rotor
    # Rotor drag (blade flapping and induced drag): each rotor pushes back on the in-plane
    # air-relative velocity with c |w_i|. PX4's Gazebo iris value; Table I's kft alone is
    # 5.6e-4 N/(m/s), which a 5 m/s wind barely feels (0.003 m/s^2), against ~0.07 N/(m/s)
    # of rotor drag at hover speed, what makes a real quadrotor drift downwind.
    rotor_drag: float = 8.06428e-5
    name: str = ""

    def __post_init__(self) -> None:
        shapes = {"inertia_kgm2": (3, 3), "motor_pos_m": (4, 3), "spin": (4,), "b": (4,),
                  "d": (4,), "tau_s": (4,), "lin_drag": (3,), "ang_drag": (3,),
                  "drag_center_m": (3,)}
        for key, shape in shapes.items():
            object.__setattr__(self, key, _arr(getattr(self, key), shape, key))
        for key in ("mass_kg", "rotor_inertia_kgm2", "omega_max_rad_s", "gravity_mps2", "rotor_drag"):
            object.__setattr__(self, key, float(getattr(self, key)))
        self._validate()

    def _validate(self) -> None:
        for key in ("mass_kg", "rotor_inertia_kgm2", "omega_max_rad_s", "gravity_mps2", "rotor_drag",
                    "inertia_kgm2", "motor_pos_m", "spin", "b", "d", "tau_s", "lin_drag",
                    "ang_drag", "drag_center_m"):
            v = np.asarray(getattr(self, key))
            if not np.all(np.isfinite(v)):
                raise ValueError(f"body {self.name}: {key} is not finite: {v.tolist()}")
        positive = {"mass_kg": self.mass_kg, "omega_max_rad_s": self.omega_max_rad_s,
                    "b": self.b, "d": self.d}
        for key, v in positive.items():
            if np.any(np.asarray(v) <= 0):
                raise ValueError(f"body {self.name}: {key} must be > 0, got {np.asarray(v).tolist()}")
        non_negative = {"tau_s": self.tau_s, "rotor_inertia_kgm2": self.rotor_inertia_kgm2,
                        "lin_drag": self.lin_drag, "ang_drag": self.ang_drag, "rotor_drag": self.rotor_drag,
                        "gravity_mps2": self.gravity_mps2}
        for key, v in non_negative.items():
            if np.any(np.asarray(v) < 0):
                raise ValueError(f"body {self.name}: {key} must be >= 0, got {np.asarray(v).tolist()}")
        if not np.all(np.abs(self.spin) == 1.0):
            raise ValueError(f"body {self.name}: spin must be +1 or -1, got {self.spin.tolist()}")
        inertia = self.inertia_kgm2
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=1e-15):
            raise ValueError(f"body {self.name}: inertia_kgm2 is not symmetric: {inertia.tolist()}")
        if np.linalg.eigvalsh(inertia).min() <= 0:
            raise ValueError(f"body {self.name}: inertia_kgm2 is not positive definite: "
                             f"{inertia.tolist()}")

    @classmethod
    def from_airframe(cls, af: Airframe, draw=None,
                      rotor_reaction: bool | None = None) -> "BodyParams":
        """Table I as a rigid body: arm length -> rotor positions, kft -> linear drag, kfa ->
        angular drag. `draw` (an UncertaintyDraw or anything with its attributes; a missing
        one is neutral) scales mass, the principal inertias, b_i, d_i and the arm, and gives
        the motors' time constants tau_s (s, replacing the airframe's motor_tau_s).
        rotor_reaction None: on when every motor has a lag (an instant motor's reaction is an
        impulse each command step, docs/rigid_body.md)."""
        mass_scale = float(getattr(draw, "mass_scale", 1.0))
        inertia_scale = np.broadcast_to(np.asarray(getattr(draw, "inertia_scale", 1.0), float), (3,))
        b_scale = np.broadcast_to(np.asarray(getattr(draw, "b_scale", 1.0), float), (4,))
        d_scale = np.broadcast_to(np.asarray(getattr(draw, "d_scale", 1.0), float), (4,))
        arm_scale = float(getattr(draw, "arm_scale", 1.0))
        tau = getattr(draw, "tau_s", None)
        tau = np.full(4, af.motor_tau_s) if tau is None else np.broadcast_to(np.asarray(tau, float), (4,))
        inertia = np.diag([af.ixx_kgm2, af.iyy_kgm2, af.izz_kgm2]) * inertia_scale
        if rotor_reaction is None:
            rotor_reaction = bool(np.all(tau > 0))
        return cls(
            mass_kg=af.mass_kg * mass_scale, inertia_kgm2=inertia,
            rotor_inertia_kgm2=af.irotor_kgm2, motor_pos_m=_ARMS * af.arm_length_m * arm_scale,
            spin=_SPIN, b=af.thrust_coeff_b * b_scale, d=af.drag_coeff_d * d_scale, tau_s=tau,
            omega_max_rad_s=af.omega_max_rad_s, lin_drag=(af.kftx, af.kfty, af.kftz),
            ang_drag=(af.kfax, af.kfay, af.kfaz), gravity_mps2=af.gravity_mps2,
            rotor_reaction=bool(rotor_reaction), name=af.name)

    def with_payload(self, mass_kg: float, offset_body_m) -> "BodyParams":
        """These params with a point mass added at offset_body_m (body FLU, from the current
        CoM): the new mass, the inertia about the new CoM (parallel axes), and the rotor
        positions and the drag centre measured from the new CoM."""
        m = float(mass_kg)
        r = _arr(offset_body_m, (3,), "offset_body_m")
        if not (np.isfinite(m) and m >= 0) or not np.all(np.isfinite(r)):
            raise ValueError(f"payload: mass_kg must be finite and >= 0 and offset_body_m finite, "
                             f"got {m}, {r.tolist()}")
        total = self.mass_kg + m
        c = m * r / total                                  # the new CoM, in the old frame
        inertia = (self.inertia_kgm2 + self.mass_kg * _shift(c) + m * _shift(r - c))
        return replace(self, mass_kg=total, inertia_kgm2=inertia, motor_pos_m=self.motor_pos_m - c,
                       drag_center_m=self.drag_center_m - c)

    @property
    def hover_omega(self) -> float:
        """The one rotor speed of all four that carries the weight: sqrt(m g / sum b)."""
        return float(np.sqrt(self.mass_kg * self.gravity_mps2 / self.b.sum()))

    def vector(self) -> np.ndarray:
        """Packed float64 vector in the order of the BP_* indices above."""
        v = np.zeros(NBP)
        inertia, inv = self.inertia_kgm2, np.linalg.inv(self.inertia_kgm2)
        v[BP_M], v[BP_INV_M], v[BP_G] = self.mass_kg, 1.0 / self.mass_kg, self.gravity_mps2
        v[BP_MG], v[BP_IR] = self.mass_kg * self.gravity_mps2, self.rotor_inertia_kgm2
        v[BP_WMAX], v[BP_RXN] = self.omega_max_rad_s, float(self.rotor_reaction)
        upper = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
        for k, (a, b) in enumerate(upper):
            v[BP_IXX + k] = inertia[a, b]
            v[BP_JXX + k] = 0.5 * (inv[a, b] + inv[b, a])
        v[BP_KLX:BP_KLX + 3] = self.lin_drag
        v[BP_KAX:BP_KAX + 3] = self.ang_drag
        v[BP_CPX:BP_CPX + 3] = self.drag_center_m
        v[BP_KRD] = self.rotor_drag
        pos = self.motor_pos_m
        for base, values in ((BP_B0, self.b), (BP_D0, self.d), (BP_SPIN0, self.spin),
                             (BP_TAU0, self.tau_s), (BP_RX0, pos[:, 0]), (BP_RY0, pos[:, 1]),
                             (BP_RZ0, pos[:, 2]), (BP_TX0, pos[:, 1] * self.b),
                             (BP_TY0, -pos[:, 0] * self.b), (BP_TZ0, -self.spin * self.d),
                             (BP_HR0, self.spin * self.rotor_inertia_kgm2)):
            v[base:base + 4] = values
        return v


def _shift(r: np.ndarray) -> np.ndarray:
    """Inertia of a unit point mass at r about the origin: |r|^2 E - r r^T."""
    return float(r @ r) * np.eye(3) - np.outer(r, r)
