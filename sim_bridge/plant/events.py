"""The plant's run-time world events besides motor faults: a payload picked up or dropped, and
a GPS outage (fixes no longer delivered). Pure values and their checks; `plant.Plant` schedules
them as it schedules motor faults (docs/world_models.md, "Payload" and "GPS outage").

Choices:
- A payload is a point mass m_p at r_p (body FLU, m, from the body's reference point: the
  airframe's own CoM, where its rotors are placed). Mass 0 is a drop of what is carried.
- Refused (ValueError naming the values): a mass that is negative, NaN or infinite; an offset
  not of three finite numbers or farther than the arm length from the reference point (a payload
  hangs within the rotor circle); a payload whose loaded hover thrust (M + m_p) g exceeds
  LIFT_FRACTION of the rotors' full thrust sum_i b_i w_max^2 (70 %: the rest is the authority
  the controller needs to tilt and to hold the shifted CoM); a drop when nothing is carried; a
  pick-up while something is (drop it first).
- A GPS outage `START:DURATION` (simulated s, START >= 0, DURATION > 0) is two events: off at
  START, on at START + DURATION.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

LIFT_FRACTION = 0.7


@dataclass(frozen=True)
class PayloadChange:
    """Carry mass_kg at offset_flu from onset_s on; mass 0: drop what is carried."""
    mass_kg: float
    offset_flu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    onset_s: float = 0.0

    def __post_init__(self) -> None:
        m = self.mass_kg
        if not (isinstance(m, float | int) and math.isfinite(m) and m >= 0):
            raise ValueError(f"payload mass must be a finite number >= 0 kg, got {m!r}")
        try:
            r = tuple(float(v) for v in self.offset_flu)
        except (TypeError, ValueError):
            raise ValueError(f"payload offset must be 3 numbers (x, y, z m, body FLU), got {self.offset_flu!r}") from None
        if len(r) != 3 or not all(math.isfinite(v) for v in r):
            raise ValueError(f"payload offset must be 3 finite numbers (x, y, z m, body FLU), got {self.offset_flu!r}")
        if not (math.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ValueError(f"payload onset must be a finite number >= 0 s, got {self.onset_s!r}")
        object.__setattr__(self, "mass_kg", float(m))
        object.__setattr__(self, "offset_flu", r)

    @property
    def is_drop(self) -> bool:
        return self.mass_kg == 0.0


def check_payload(change: PayloadChange, carried_kg: float, *, mass_kg: float, thrust_max_n: float,
                  gravity: float, arm_m: float) -> None:
    """ValueError unless `change` can happen to a vehicle of mass_kg (without payload) that
    carries carried_kg, with rotors of thrust_max_n in all and arms of arm_m."""
    if change.is_drop:
        if carried_kg == 0.0:
            raise ValueError("no payload to drop: the vehicle carries nothing")
        return
    if carried_kg > 0.0:
        raise ValueError(f"already carrying a payload of {carried_kg:g} kg: drop it first")
    r = float(np.linalg.norm(change.offset_flu))
    if r > arm_m:
        raise ValueError(f"payload offset {list(change.offset_flu)} m is {r:.3g} m from the reference "
                         f"point, beyond the arm length {arm_m:.3g} m")
    hover = (mass_kg + change.mass_kg) * gravity
    if hover > LIFT_FRACTION * thrust_max_n:
        raise ValueError(f"payload {change.mass_kg:g} kg too heavy: hover thrust {hover:.3g} N with it is above "
                         f"{LIFT_FRACTION:.0%} of the rotors' {thrust_max_n:.3g} N (4 b w_max^2) "
                         f"(at most {LIFT_FRACTION * thrust_max_n / gravity - mass_kg:.3g} kg)")


@dataclass(frozen=True)
class GpsChange:
    """GPS fixes delivered (on) or not (off) from onset_s on."""
    on: bool
    onset_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.onset_s) and self.onset_s >= 0):
            raise ValueError(f"GPS outage onset must be a finite number >= 0 s, got {self.onset_s!r}")


@dataclass(frozen=True)
class GpsOutage:
    """No GPS fix delivered from start_s for duration_s (simulated seconds)."""
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise ValueError(f"GPS outage start must be a finite number >= 0 s, got {self.start_s!r}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise ValueError(f"GPS outage duration must be a finite number > 0 s, got {self.duration_s!r}")

    @property
    def changes(self) -> tuple[GpsChange, GpsChange]:
        return GpsChange(False, self.start_s), GpsChange(True, self.start_s + self.duration_s)

    @classmethod
    def parse(cls, spec: str) -> "GpsOutage":
        """`30:10`: off at 30 s of simulated time, back at 40 s."""
        start, sep, duration = spec.partition(":")
        try:
            if not sep:
                raise ValueError
            values = float(start), float(duration)
        except ValueError:
            raise ValueError(f"bad GPS outage {spec!r}: expected START:DURATION in simulated s, e.g. 30:10") from None
        return cls(*values)

    def __str__(self) -> str:
        return f"{self.start_s:g}:{self.duration_s:g}"
