"""Airframe description (the paper's Table I) shared by the plant and the autopilot.

The plant uses it as physical truth; the autopilot uses its own copy as its model
of the vehicle. Both load it from a data file so no constant is scattered in code.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields, replace
from importlib import resources
from pathlib import Path

import numpy as np

# Index of each field in the packed vector handed to the compiled kernels.
M, IX, IY, IZ, IR, B, L, D, G, KFAX, KFAY, KFAZ, KFTX, KFTY, KFTZ, WMAX, TAU = range(17)
# Ratios of them the model's equations use, packed after the fields so the kernels
# multiply instead of divide (a division costs as much as the rest of a multiply-add chain):
# thrust b/m and drag K/m per unit mass; per body axis the gyroscopic (I_j - I_k)/I_i, rotor
# inertia I_r/I_i, drag K/I_i and control torque per unit Ω² (l·b/I_i, or d/I_z in yaw).
(BM, KFTX_M, KFTY_M, KFTZ_M, GX, IRX, KFAX_I, LBX, GY, IRY, KFAY_I, LBY, GZ, KFAZ_I,
 DZ) = range(17, 32)


@dataclass(frozen=True)
class Airframe:
    name: str
    mass_kg: float
    ixx_kgm2: float
    iyy_kgm2: float
    izz_kgm2: float
    irotor_kgm2: float
    thrust_coeff_b: float
    arm_length_m: float
    drag_coeff_d: float
    gravity_mps2: float
    kfax: float
    kfay: float
    kfaz: float
    kftx: float
    kfty: float
    kftz: float
    omega_max_rad_s: float
    motor_tau_s: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not np.isfinite(v):
                raise ValueError(f"airframe {self.name}: {f.name} is not finite")
        for key in ("mass_kg", "ixx_kgm2", "iyy_kgm2", "izz_kgm2", "thrust_coeff_b",
                    "arm_length_m", "drag_coeff_d", "gravity_mps2", "omega_max_rad_s"):
            if getattr(self, key) <= 0:
                raise ValueError(f"airframe {self.name}: {key} must be > 0")
        if self.motor_tau_s < 0:
            raise ValueError(f"airframe {self.name}: motor_tau_s must be >= 0")

    def vector(self) -> np.ndarray:
        """Packed float64 vector in the order of the index constants above."""
        return np.array([
            self.mass_kg, self.ixx_kgm2, self.iyy_kgm2, self.izz_kgm2, self.irotor_kgm2,
            self.thrust_coeff_b, self.arm_length_m, self.drag_coeff_d, self.gravity_mps2,
            self.kfax, self.kfay, self.kfaz, self.kftx, self.kfty, self.kftz,
            self.omega_max_rad_s, self.motor_tau_s,
            # derived (see BM ... DZ)
            self.thrust_coeff_b / self.mass_kg, self.kftx / self.mass_kg, self.kfty / self.mass_kg,
            self.kftz / self.mass_kg,
            (self.iyy_kgm2 - self.izz_kgm2) / self.ixx_kgm2, self.irotor_kgm2 / self.ixx_kgm2,
            self.kfax / self.ixx_kgm2, self.arm_length_m * self.thrust_coeff_b / self.ixx_kgm2,
            (self.izz_kgm2 - self.ixx_kgm2) / self.iyy_kgm2, self.irotor_kgm2 / self.iyy_kgm2,
            self.kfay / self.iyy_kgm2, self.arm_length_m * self.thrust_coeff_b / self.iyy_kgm2,
            (self.ixx_kgm2 - self.iyy_kgm2) / self.izz_kgm2, self.kfaz / self.izz_kgm2,
            self.drag_coeff_d / self.izz_kgm2,
        ], dtype=np.float64)

    @property
    def hover_omega(self) -> float:
        """Rotor speed that holds the vehicle still: sqrt(m g / 4 b)."""
        return float(np.sqrt(self.mass_kg * self.gravity_mps2 / (4.0 * self.thrust_coeff_b)))

    def with_(self, **changes) -> "Airframe":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)


def load_airframe(name_or_path: str = "pelican") -> Airframe:
    """Load a bundled airframe by name, or any JSON file by path."""
    p = Path(name_or_path)
    if p.suffix == ".json" and p.exists():
        text = p.read_text()
    else:
        res = resources.files("firmware_py") / "data" / "airframes" / f"{name_or_path}.json"
        if not res.is_file():
            raise ValueError(f"unknown airframe {name_or_path!r} (no bundled file, no such path)")
        text = res.read_text()
    data = json.loads(text)
    known = {f.name for f in fields(Airframe)}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"airframe file has unknown keys: {sorted(unknown)}")
    return Airframe(**{k: (float(v) if k not in ("name", "source") else v) for k, v in data.items()})
