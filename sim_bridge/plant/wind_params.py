"""The wind's description and its parsing, without the kernels (wind.py): a command line can
read `--wind 5@270 --turbulence moderate --gust 4@270:2:10` without loading numba."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}


def _finite(name: str, value: float, text: str) -> float:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {text!r}")
    return value


@dataclass(frozen=True)
class Gust:
    """A discrete 1 - cos gust: peak horizontal speed (m/s) from `from_deg`, plus up_mps."""
    amplitude_mps: float
    from_deg: float
    duration_s: float
    onset_s: float
    up_mps: float = 0.0

    def __post_init__(self) -> None:
        for name in ("amplitude_mps", "from_deg", "duration_s", "onset_s", "up_mps"):
            _finite(f"gust {name}", getattr(self, name), str(getattr(self, name)))
        if self.amplitude_mps < 0:
            raise ValueError(f"gust amplitude must be >= 0 m/s, got {self.amplitude_mps!r}")
        if not self.duration_s > 0:
            raise ValueError(f"gust duration must be > 0 s, got {self.duration_s!r}")

    def row(self) -> np.ndarray:
        e, n = to_enu(self.amplitude_mps, self.from_deg)
        return np.array([e, n, self.up_mps, self.duration_s, self.onset_s])


@dataclass(frozen=True)
class WindParams:
    speed_mps: float = 0.0                # steady wind
    from_deg: float = 0.0                 # where it comes from, clockwise from north
    turbulence: str = "none"              # none / light / moderate / severe
    min_airspeed_mps: float = 1.0         # Dryden's V floor (hover)
    gusts: tuple[Gust, ...] = ()

    def __post_init__(self) -> None:
        _finite("wind speed", self.speed_mps, str(self.speed_mps))
        _finite("wind direction", self.from_deg, str(self.from_deg))
        if self.speed_mps < 0:
            raise ValueError(f"wind speed must be >= 0 m/s, got {self.speed_mps!r}")
        if self.turbulence not in W20_KT:
            raise ValueError(f"unknown turbulence level {self.turbulence!r} (none, light, moderate, severe)")
        if not (math.isfinite(self.min_airspeed_mps) and self.min_airspeed_mps > 0):
            raise ValueError(f"minimum airspeed must be > 0 m/s, got {self.min_airspeed_mps!r}")
        if not all(isinstance(g, Gust) for g in self.gusts):
            raise ValueError("gusts must be Gust values")


def to_enu(speed: float, from_deg: float) -> tuple[float, float]:
    """(east, north) velocity of air coming from `from_deg` at `speed`."""
    a = math.radians(from_deg)
    return -speed * math.sin(a), -speed * math.cos(a)


def parse_wind(text: str) -> tuple[float, float]:
    """'SPEED@DIR' -> (speed m/s, from-direction deg). ValueError naming the bad value."""
    speed_text, at, dir_text = str(text).strip().partition("@")
    if not at:
        raise ValueError(f"wind must be SPEED@DIR (m/s @ deg from), got {text!r}")
    try:
        speed, direction = float(speed_text), float(dir_text)
    except ValueError:
        raise ValueError(f"wind must be SPEED@DIR with numbers, got {text!r}") from None
    _finite("wind speed", speed, speed_text)
    _finite("wind direction", direction, dir_text)
    if speed < 0:
        raise ValueError(f"wind speed must be >= 0 m/s, got {speed_text!r}")
    if not 0 <= direction <= 360:
        raise ValueError(f"wind direction must be within 0-360 deg, got {dir_text!r}")
    return speed, direction


def parse_turbulence(text: str) -> str:
    level = str(text).strip().lower()
    if level not in W20_KT:
        raise ValueError(f"unknown turbulence level {text!r} (none, light, moderate, severe)")
    return level


def parse_gust(text: str) -> Gust:
    """'SPEED@DIR:DURATION:ONSET' (m/s, deg from, s, s), e.g. '4@270:2:10'."""
    parts = str(text).strip().split(":")
    if len(parts) != 3:
        raise ValueError(f"gust must be SPEED@DIR:DURATION:ONSET, got {text!r}")
    speed, direction = parse_wind(parts[0])
    try:
        duration, onset = float(parts[1]), float(parts[2])
    except ValueError:
        raise ValueError(f"gust duration and onset must be numbers, got {text!r}") from None
    _finite("gust duration", duration, parts[1])
    _finite("gust onset", onset, parts[2])
    return Gust(speed, direction, duration, onset)
