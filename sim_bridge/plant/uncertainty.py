"""Airframe uncertainty: how far the plant's true vehicle is from the nominal airframe.

A spec gives half-widths of relative scatter; `draw(spec, seed)` turns it into one vehicle's
scales, which the plant multiplies into its copy of the airframe (the autopilot keeps the
nominal one):

    none       every scale 1, tau the nominal airframe's motor time constant
    realistic  mass=10%,inertia=20%,b=5%,d=5%,motor=3%,arm=2%,tau=20-50ms
    SPEC       any of mass, inertia, b, d, motor, arm as N% and tau as A-Bms (or A-Bs, or one
               value), comma-separated; a key left out is not scattered

Distributions: every scale is uniform on [1 - h, 1 + h], tau uniform on [A, B], all
independent. Uniform, not a truncated normal, because a spec reads as a tolerance band:
uniform never leaves it, needs no arbitrary sigma-to-bound ratio, and puts more of the draws
near the edges, which is what a robustness campaign is after. Inertia is scattered per
axis; b and d are a common factor (the propeller and air density, uniform +-b / +-d) times a
per-motor factor (manufacturing, uniform +-motor, drawn separately for b and d).

Random numbers (rng.py, stream STREAM_UNCERTAINTY of (seed, vehicle)): 19 uniforms in
[0, 1) in this order, whatever the spec (so one key does not move another's draw): mass,
inertia x, y, z, b common, b motors 1-4, d common, d motors 1-4, arm, tau motors 1-4.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from firmware_py.airframe import Airframe, load_airframe
from sim_bridge.plant.rng import STREAM_UNCERTAINTY, generator

SCALE_KEYS = ("mass", "inertia", "b", "d", "motor", "arm")
N_UNIFORMS = 19


@dataclass(frozen=True)
class UncertaintySpec:
    """Half-widths of the relative scatter (0.1 = +-10 %) and the motor time constant range."""
    mass: float = 0.0
    inertia: float = 0.0
    b: float = 0.0
    d: float = 0.0
    motor: float = 0.0
    arm: float = 0.0
    tau_s: tuple[float, float] | None = None      # (low, high) s; None: the nominal airframe's

    def __post_init__(self) -> None:
        for key in SCALE_KEYS:
            h = getattr(self, key)
            if not (math.isfinite(h) and 0.0 <= h < 1.0):
                raise ValueError(f"uncertainty {key} must be within [0, 100) %, got {h!r}")
        if self.tau_s is not None:
            lo, hi = self.tau_s
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise ValueError(f"uncertainty tau must be 0 <= low <= high, got {self.tau_s!r}")


NONE = UncertaintySpec()
REALISTIC = UncertaintySpec(mass=0.10, inertia=0.20, b=0.05, d=0.05, motor=0.03, arm=0.02,
                            tau_s=(0.020, 0.050))


@dataclass(frozen=True)
class UncertaintyDraw:
    """One vehicle's true airframe relative to the nominal: multiply mass, inertia (x, y, z),
    each motor's thrust coefficient b and drag coefficient d, the arm; tau_s per motor (s)."""
    mass_scale: float
    inertia_scale: tuple[float, float, float]
    b_scale: tuple[float, float, float, float]
    d_scale: tuple[float, float, float, float]
    arm_scale: float
    tau_s: tuple[float, float, float, float]
    seed: int

    def __post_init__(self) -> None:
        for name, n in (("inertia_scale", 3), ("b_scale", 4), ("d_scale", 4), ("tau_s", 4)):
            if len(getattr(self, name)) != n:
                raise ValueError(f"uncertainty draw {name} must have {n} values")
        scales = (self.mass_scale, self.arm_scale, *self.inertia_scale, *self.b_scale, *self.d_scale)
        if not all(math.isfinite(s) and s > 0 for s in scales):
            raise ValueError("uncertainty draw scales must be finite and > 0")
        if not all(math.isfinite(t) and t >= 0 for t in self.tau_s):
            raise ValueError("uncertainty draw tau_s must be finite and >= 0")


def _percent(key: str, value: str, token: str) -> float:
    if not value.endswith("%"):
        raise ValueError(f"uncertainty {key} must be a percentage like 10%, got {token!r}")
    try:
        h = float(value[:-1]) / 100.0
    except ValueError:
        raise ValueError(f"uncertainty {key} is not a number: {token!r}") from None
    if not (math.isfinite(h) and 0.0 <= h < 1.0):
        raise ValueError(f"uncertainty {key} must be within [0, 100) %, got {token!r}")
    return h


def _tau(value: str, token: str) -> tuple[float, float]:
    unit = 1e-3 if value.endswith("ms") else 1.0 if value.endswith("s") else None
    if unit is None:
        raise ValueError(f"uncertainty tau needs a unit (ms or s), got {token!r}")
    body = value[:-2] if unit == 1e-3 else value[:-1]
    lo_text, dash, hi_text = body.partition("-")
    try:
        lo, hi = float(lo_text), float(hi_text if dash else lo_text)
    except ValueError:
        raise ValueError(f"uncertainty tau must be A-B{'ms' if unit == 1e-3 else 's'}, got {token!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
        raise ValueError(f"uncertainty tau must be 0 <= low <= high, got {token!r}")
    return lo * unit, hi * unit


def parse_uncertainty(text: str) -> UncertaintySpec:
    """'none', 'realistic' or a SPEC (module docstring). ValueError naming the bad token."""
    t = str(text).strip()
    if t.lower() == "none":
        return NONE
    if t.lower() == "realistic":
        return REALISTIC
    values: dict = {}
    for token in (s.strip() for s in t.split(",")):
        key, eq, value = token.partition("=")
        key, value = key.strip().lower(), value.strip().lower()
        if not eq or not key or not value:
            raise ValueError(f"uncertainty item must be KEY=VALUE, got {token!r}")
        if key not in (*SCALE_KEYS, "tau"):
            raise ValueError(f"unknown uncertainty key {key!r} in {token!r} "
                             f"({', '.join(SCALE_KEYS)}, tau)")
        if key in values or (key == "tau" and "tau_s" in values):
            raise ValueError(f"uncertainty key {key!r} given twice")
        if key == "tau":
            values["tau_s"] = _tau(value, token)
        else:
            values[key] = _percent(key, value, token)
    return UncertaintySpec(**values)


def draw(spec: UncertaintySpec | str, seed: int, *, vehicle: int = 0,
         airframe: Airframe | None = None) -> UncertaintyDraw:
    """One vehicle's draw: the same (spec, seed, vehicle) always gives the same draw.
    `airframe` (default: pelican) gives the nominal tau when the spec has none."""
    if isinstance(spec, str):
        spec = parse_uncertainty(spec)
    u = generator(seed, vehicle, STREAM_UNCERTAINTY).random(N_UNIFORMS).tolist()

    def scale(h: float, k: int) -> float:
        return 1.0 + h * (2.0 * u[k] - 1.0)

    b_common, d_common = scale(spec.b, 4), scale(spec.d, 9)
    if spec.tau_s is None:
        nominal = (airframe or load_airframe("pelican")).motor_tau_s
        tau = (nominal,) * 4
    else:
        lo, hi = spec.tau_s
        tau = tuple(lo + (hi - lo) * u[15 + i] for i in range(4))
    return UncertaintyDraw(
        mass_scale=scale(spec.mass, 0),
        inertia_scale=tuple(scale(spec.inertia, 1 + i) for i in range(3)),
        b_scale=tuple(b_common * scale(spec.motor, 5 + i) for i in range(4)),
        d_scale=tuple(d_common * scale(spec.motor, 10 + i) for i in range(4)),
        arm_scale=scale(spec.arm, 14),
        tau_s=tau, seed=int(seed))
