"""The world a vehicle flies in: which physics, which sensors, how far the true airframe is
from the autopilot's model, and the wind. One value, the same flags in every runner.

    --plant 6dof|paper          full rigid body (rigid_body.py) or the paper's eqs 1-11
    --sensors ideal|realistic   exact state (ODOMETRY) or IMU, magnetometer, barometer, GPS
    --uncertainty none|realistic|SPEC   the true airframe drawn around the nominal one
    --wind SPEED@DIR  --turbulence none|light|moderate|severe  --gust SPEED@DIR:DUR:ONSET
    --world-seed N              seeds the draw, the turbulence and the sensor noise (each on
                                its own stream, rng.py); --uncertainty-seed, --wind-seed and
                                --sensor-seed override one of them

The command lines fly `DEFAULT` unless told (6-DOF plant, realistic sensors, no uncertainty, no
wind: what a SITL user expects); `--plant paper` alone means ideal sensors too (the paper's
model has no accelerometer to read). The paper's world (`PAPER`: paper plant, ideal sensors, no
uncertainty, no wind) is what `aftc reproduce` pins, and the library's default (SimConfig,
Plant), so that code written against the paper keeps its exact figures. Choices: the paper plant cannot feel wind (its drag is on the ground
speed, and eqs 1-11 have no air-relative velocity), so wind asks for the 6-DOF plant, and so do
realistic sensors (an accelerometer reads the rigid body's specific force); on the
paper plant an uncertainty draw applies what its model has (mass, inertia, the mean of the
per-motor b and d, the arm, the mean motor time constant).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace

import numpy as np

from firmware_py.airframe import Airframe
from sim_bridge.plant.body_params import BodyParams
from sim_bridge.plant.uncertainty import NONE, UncertaintyDraw, UncertaintySpec, draw, parse_uncertainty
from sim_bridge.plant.wind_params import WindParams, parse_gust, parse_turbulence, parse_wind

PLANTS = ("6dof", "paper")
SENSORS = ("realistic", "ideal")


@dataclass(frozen=True)
class World:
    plant: str = "paper"
    sensors: str = "ideal"
    uncertainty: UncertaintySpec = NONE
    uncertainty_text: str = "none"            # as given, for summaries and child processes
    wind: WindParams = field(default_factory=WindParams)
    uncertainty_seed: int = 0
    wind_seed: int = 0
    sensor_seed: int = 0

    def __post_init__(self) -> None:
        if self.plant not in PLANTS:
            raise ValueError(f"unknown plant {self.plant!r} ({', '.join(PLANTS)})")
        if self.sensors not in SENSORS:
            raise ValueError(f"unknown sensors {self.sensors!r} ({', '.join(SENSORS)})")
        for name in ("uncertainty_seed", "wind_seed", "sensor_seed"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {v!r}")
        if self.plant == "paper" and self.windy:
            raise ValueError("wind needs --plant 6dof: the paper's model has no air-relative velocity")
        if self.plant == "paper" and self.sensors == "realistic":
            raise ValueError("--sensors realistic needs --plant 6dof: the paper's model gives no "
                             "specific force for an accelerometer")

    @property
    def windy(self) -> bool:
        w = self.wind
        return w.speed_mps > 0 or w.turbulence != "none" or bool(w.gusts)

    @property
    def ideal(self) -> bool:
        """The paper's world exactly: what today's exactness tests and `aftc reproduce` need."""
        return self == PAPER

    def draw(self, airframe: Airframe, vehicle: int = 0) -> UncertaintyDraw:
        return draw(self.uncertainty, self.uncertainty_seed, vehicle=vehicle, airframe=airframe)

    def body(self, airframe: Airframe, vehicle: int = 0) -> BodyParams:
        """The true rigid body of vehicle `vehicle` (6-DOF plant)."""
        return BodyParams.from_airframe(airframe, self.draw(airframe, vehicle))

    def true_airframe(self, airframe: Airframe, vehicle: int = 0) -> Airframe:
        """The true airframe for the paper plant: the draw's scales its model can hold."""
        if self.uncertainty == NONE:
            return airframe
        d = self.draw(airframe, vehicle)
        ix, iy, iz = d.inertia_scale
        return replace(airframe, name=f"{airframe.name} (drawn)", mass_kg=airframe.mass_kg * d.mass_scale,
                       ixx_kgm2=airframe.ixx_kgm2 * ix, iyy_kgm2=airframe.iyy_kgm2 * iy,
                       izz_kgm2=airframe.izz_kgm2 * iz,
                       thrust_coeff_b=airframe.thrust_coeff_b * float(np.mean(d.b_scale)),
                       drag_coeff_d=airframe.drag_coeff_d * float(np.mean(d.d_scale)),
                       arm_length_m=airframe.arm_length_m * d.arm_scale,
                       motor_tau_s=float(np.mean(d.tau_s)))

    def summary(self) -> dict:
        """The world as the JSON summaries report it."""
        w = self.wind
        return {"plant": self.plant, "sensors": self.sensors, "uncertainty": self.uncertainty_text,
                "wind_mps": w.speed_mps, "wind_from_deg": w.from_deg, "turbulence": w.turbulence,
                "gusts": [[g.amplitude_mps, g.from_deg, g.duration_s, g.onset_s] for g in w.gusts],
                "uncertainty_seed": self.uncertainty_seed, "wind_seed": self.wind_seed,
                "sensor_seed": self.sensor_seed}

    def to_args(self) -> list[str]:
        """The flags that give this world to another process (aftc-sim)."""
        w = self.wind
        out = ["--plant", self.plant, "--sensors", self.sensors, "--uncertainty", self.uncertainty_text,
               "--wind", f"{w.speed_mps!r}@{w.from_deg!r}", "--turbulence", w.turbulence,
               "--uncertainty-seed", str(self.uncertainty_seed), "--wind-seed", str(self.wind_seed),
               "--sensor-seed", str(self.sensor_seed)]
        for g in w.gusts:
            out += ["--gust", f"{g.amplitude_mps!r}@{g.from_deg!r}:{g.duration_s!r}:{g.onset_s!r}"]
        return out


PAPER = World()
DEFAULT = World(plant="6dof", sensors="realistic")


def _arg(parse):
    """An argparse type from a parser raising ValueError: its message becomes the error."""
    def value(text: str):
        try:
            return parse(text)
        except ValueError as e:
            raise argparse.ArgumentTypeError(str(e)) from None
    value.__name__ = parse.__name__
    return value


def _uncertainty(text: str) -> str:
    """The spec as typed, once it parses (the World keeps both)."""
    parse_uncertainty(text)
    return str(text).strip()


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise ValueError(f"a seed must be an integer >= 0, got {text!r}") from None
    if v < 0:
        raise ValueError(f"a seed must be an integer >= 0, got {text!r}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The world's flags (module docstring) on a parser, DEFAULT's values their defaults;
    `from_args` reads them back."""
    default = DEFAULT
    g = p.add_argument_group("world (plant physics, sensors, airframe uncertainty, wind)")
    g.add_argument("--plant", choices=PLANTS, default=default.plant,
                   help=f"truth dynamics: 6dof rigid body or the paper's model (default {default.plant})")
    g.add_argument("--sensors", choices=SENSORS, default=None,
                   help=f"what the autopilot gets: noisy sensors through its estimator, or the exact state "
                        f"(default {default.sensors} on the 6dof plant, ideal on the paper's)")
    g.add_argument("--uncertainty", type=_arg(_uncertainty), default=default.uncertainty_text,
                   metavar="none|realistic|SPEC",
                   help="true airframe drawn around the nominal one, e.g. mass=10%%,b=5%%,tau=20-50ms "
                        f"(default {default.uncertainty_text})")
    g.add_argument("--wind", type=_arg(parse_wind), default=None, metavar="SPEED@DIR",
                   help="steady wind, m/s from DIR degrees (meteorological), e.g. 5@270 (6dof plant)")
    g.add_argument("--turbulence", type=_arg(parse_turbulence), default=default.wind.turbulence,
                   metavar="none|light|moderate|severe", help="Dryden turbulence (MIL-HDBK-1797 low altitude)")
    g.add_argument("--gust", type=_arg(parse_gust), action="append", default=[], metavar="SPEED@DIR:DUR:ONSET",
                   help="a discrete 1-cos gust, e.g. 4@270:2:10 (repeatable)")
    g.add_argument("--world-seed", type=_arg(_seed), default=0, metavar="N",
                   help="seed of the airframe draw, the turbulence and the sensor noise (default 0)")
    for name in ("uncertainty", "wind", "sensor"):
        g.add_argument(f"--{name}-seed", type=_arg(_seed), default=None, metavar="N",
                       help=f"the {name} seed alone (default: --world-seed)")


def from_args(args: argparse.Namespace) -> World:
    """The World of parsed `add_arguments` flags (ValueError if they do not make one)."""
    speed, direction = args.wind if args.wind is not None else (0.0, 0.0)
    seed = args.world_seed
    sensors = args.sensors or (DEFAULT.sensors if args.plant == DEFAULT.plant else "ideal")
    return World(plant=args.plant, sensors=sensors,
                 uncertainty=parse_uncertainty(args.uncertainty), uncertainty_text=args.uncertainty,
                 wind=WindParams(speed_mps=speed, from_deg=direction, turbulence=args.turbulence,
                                 gusts=tuple(args.gust)),
                 uncertainty_seed=seed if args.uncertainty_seed is None else args.uncertainty_seed,
                 wind_seed=seed if args.wind_seed is None else args.wind_seed,
                 sensor_seed=seed if args.sensor_seed is None else args.sensor_seed)


def from_flags(flags) -> World:
    """The World of command-line flags (tests, scripts): `from_flags(["--plant", "6dof"])`."""
    p = argparse.ArgumentParser(prog="world", exit_on_error=False)
    add_arguments(p)
    try:
        return from_args(p.parse_args(list(flags)))
    except argparse.ArgumentError as e:
        raise ValueError(str(e)) from None
