"""The autopilot's declared parameter table (as PX4's *_params.yaml).

One declaration feeds the MAVLink parameter protocol (``ParamTable(PARAMS)``), the
docs (``python -m firmware_py.parameters --markdown docs/parameters.md``) and the CLI
(``--param NAME=VALUE``, ``--params-file PATH``).

Choices:
- Defaults are computed at import from the code that owns them: CoreConfig's field
  defaults with the bundled ``default`` gains, NavSettings(), FailsafeSettings(). Only the
  ranges are literal.
- x and y share their position gains (POS_XY_*): the airframe is symmetric. The observer
  has one parameter per group, translational velocity [vx vy vz] (*_VEL) and body rate
  [p q r] (*_RATE): the paper's own split of K (0.1 / 0.05). ``values_from_core`` refuses a
  config the table cannot hold (x != y, a non-uniform group, a polynomial calibration).
- Floats are float32, what PARAM_VALUE carries. The core reads each float parameter as the
  shortest decimal that rounds to its float32, so 1.33 set over MAVLink is 1.33 in the
  core and a table at its defaults gives exactly CoreConfig's defaults.
- Home is not a parameter. A float32 latitude in degrees is off by up to ~1 m, and int32
  parameters travel exactly only within +-2**24 (C-cast encoding, mavlink/params.py) while
  degE7 needs +-9e8. Home stays a ``frames.Home`` given on the command line, as PX4 SITL
  takes it from PX4_HOME_LAT/LON/ALT rather than from parameters.
- FS_GCS_ACTION defaults to continue: with no GCS the mission goes on (PX4's NAV_DLL_ACT
  defaults to disabled too). FS_FAULT_ACTION defaults to continue: the AFTC is meant to
  fly the mission through a fault. FS_PLANT_ACTION defaults to holding the last rotor
  command: in lockstep the plant's time stops with its state, so holding loses nothing
  and a plant that stalled (debugger, loaded machine) resumes, where motors off would end
  the flight.
"""
from __future__ import annotations

import argparse
import difflib
import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from firmware_py.core.config import FDI_METHODS, RECONFIG_MODES, CoreConfig, SmcGains, load_gains
from firmware_py.mavlink.params import FILE_VERSION, ParamDef, ParamTable, Value


class FailsafeAction(IntEnum):
    """What to do on loss of the GCS or on a detected fault."""
    CONTINUE = 0
    HOLD = 1
    LAND = 2
    RETURN = 3


class PlantAction(IntEnum):
    """What to do when the plant's state stops arriving."""
    MOTORS_OFF = 0
    HOLD_COMMAND = 1


@dataclass(frozen=True)
class NavSettings:
    """Mission and navigation settings (MIS_*, NAV_*, RTL_*); the defaults are the table's."""
    speed_m_s: float = 1.0
    steps: bool = False                 # True: the paper's discontinuous waypoint steps
    takeoff_alt_m: float = 2.5
    accel_m_s2: float = 1.0
    climb_speed_m_s: float = 1.0
    land_speed_m_s: float = 0.5
    rtl_alt_m: float = 5.0


@dataclass(frozen=True)
class FailsafeSettings:
    """Failsafe settings (FS_*); the defaults are the table's. A timeout of 0 disables."""
    gcs_timeout_s: float = 5.0
    gcs_action: FailsafeAction = FailsafeAction.CONTINUE
    plant_timeout_s: float = 0.5
    plant_action: PlantAction = PlantAction.HOLD_COMMAND
    fault_action: FailsafeAction = FailsafeAction.CONTINUE


# SMC channels in SmcGains order [z, phi, theta, psi]: name letter, label, error unit.
_CHANNELS = (("Z", "altitude z", "m"), ("R", "roll φ", "rad"),
             ("P", "pitch θ", "rad"), ("Y", "yaw ψ", "rad"))
_GAIN_FIELDS = (("c", "C"), ("k", "K"), ("ki", "KI"), ("phi", "PHI"), ("integ_max", "IMAX"))
_GROUPS = (("VEL", slice(0, 3), "[vx, vy, vz]"), ("RATE", slice(3, 6), "[p, q, r]"))
_OBSERVER = (("L", "obs_l"), ("K", "obs_k"), ("D", "obs_delta"))

# Enumerated int32 parameters: the name of each value, for the docs and the CLI.
VALUE_NAMES: dict[str, tuple[str, ...]] = {
    "FDI_METHOD": FDI_METHODS,
    "RECONF_MODE": RECONFIG_MODES,
    "FS_GCS_ACTION": tuple(a.name.lower() for a in FailsafeAction),
    "FS_FAULT_ACTION": tuple(a.name.lower() for a in FailsafeAction),
    "FS_PLANT_ACTION": tuple(a.name.lower() for a in PlantAction),
}


def _choices(name: str) -> str:
    return ", ".join(f"{i} {n}" for i, n in enumerate(VALUE_NAMES[name]))


def _uniform(values: Sequence[float], what: str) -> float:
    if len(set(values)) != 1:
        raise ValueError(f"{what} = {tuple(values)} cannot be represented: one parameter holds them all")
    return values[0]


def _gain_values(gains: SmcGains) -> dict[str, Value]:
    return {f"SMC_{ch}_{suffix}": getattr(gains, field)[j]
            for field, suffix in _GAIN_FIELDS for j, (ch, _, _) in enumerate(_CHANNELS)}


def _core_values(config: CoreConfig) -> dict[str, Value]:
    """The parameters holding config, unchecked (ValueError if the table cannot hold it)."""
    if config.poly is not None:
        raise ValueError("poly (the polynomial calibration) cannot be represented: "
                         "it stays in CoreConfig, parameters give poly=None")
    out = _gain_values(config.gains)
    out |= {"POS_XY_KP": _uniform(config.kp[:2], "kp[x, y]"), "POS_Z_KP": config.kp[2],
            "POS_XY_KD": _uniform(config.kd[:2], "kd[x, y]"), "POS_Z_KD": config.kd[2],
            "POS_FF": int(config.feedforward), "POS_ANG_MAX": config.angle_max}
    for key, field in _OBSERVER:
        for group, sl, label in _GROUPS:
            out[f"SMO_{key}_{group}"] = _uniform(getattr(config, field)[sl], f"{field}{label}")
    out |= {"FDI_THR": config.fdi_threshold, "FDI_PERSIST": config.fdi_persistence_s,
            "FDI_MIN_ALT": config.fdi_min_alt_m, "FDI_FILT": config.fdi_filter_s,
            "FDI_ARM_DELAY": config.fdi_arm_delay_s, "FDI_METHOD": FDI_METHODS.index(config.fdi_method),
            "RECONF_MODE": RECONFIG_MODES.index(config.reconfig),
            "RECONF_MAX_LOSS": config.max_applied_loss}
    return out


def _declare() -> tuple[ParamDef, ...]:
    core = _core_values(CoreConfig(gains=load_gains("default")))
    nav, fs = NavSettings(), FailsafeSettings()
    defs: list[ParamDef] = []

    def p(name: str, type_: str, default: Value, lo: Value, hi: Value, unit: str, text: str) -> None:
        defs.append(ParamDef(name, type_, default, lo, hi, unit, text))

    def c(name: str, lo: Value, hi: Value, unit: str, text: str, type_: str = "float") -> None:
        p(name, type_, core[name], lo, hi, unit, text)

    for ch, label, u in _CHANNELS:
        c(f"SMC_{ch}_C", 0.0, 1000.0, "1/s", f"SMC sliding-surface slope c of the {label} channel, "
          "s = ė + c·e (eq 13, notes item 3): the slow pole")
        c(f"SMC_{ch}_K", 0.0, 10000.0, f"{u}/s²", f"SMC switching gain k of the {label} channel, "
          "k·sat(s/φ) (eqs 14-15): authority against disturbances and motor loss")
        c(f"SMC_{ch}_KI", 0.0, 100000.0, "1/s³", f"SMC integral gain ki of the {label} channel, "
          "+ ki·∫e (eq 44); integrates only inside the boundary layer")
        c(f"SMC_{ch}_PHI", 0.001, 100.0, f"{u}/s", f"SMC boundary-layer width φ of the {label} channel, "
          "sat(s/φ): k/φ is the fast pole")
        c(f"SMC_{ch}_IMAX", 0.0, 100.0, f"{u}·s", f"Clamp on the {label} channel's error integral ∫e "
          "(anti-windup): ki·IMAX is its largest integral command")
    tilt_only = "only shapes the tilt of eqs (38)-(39); altitude is the SMC z channel"
    c("POS_XY_KP", 0.0, 100.0, "1/s²", "Position-loop proportional gain kp on x and y (eq 37)")
    c("POS_Z_KP", 0.0, 100.0, "1/s²", f"Position-loop kp on z: {tilt_only}")
    c("POS_XY_KD", 0.0, 100.0, "1/s", "Position-loop derivative gain kd on x and y (eq 37)")
    c("POS_Z_KD", 0.0, 100.0, "1/s", f"Position-loop kd on z: {tilt_only}")
    c("POS_FF", 0, 1, "", "1: feed-forward of the reference velocity and acceleration (notes item 6); "
      "0: eq (37) as printed", "int32")
    c("POS_ANG_MAX", 0.01, 1.4, "rad",
      "Clamp on the desired roll and pitch angles (manufacturer's 0.31 rad, notes item 7)")
    for group, _, label in _GROUPS:
        vel = group == "VEL"
        c(f"SMO_L_{group}", 0.0, 1000.0, "1/s",
          f"Observer Luenberger gain η on {label}, L·e (eq 20, notes item 8)")
        c(f"SMO_K_{group}", 0.0, 100.0, "m/s²" if vel else "rad/s²",
          f"Observer sliding gain K on {label}, v_dis = K·sat(e/δ) (eq 22)")
        c(f"SMO_D_{group}", 0.0001, 10.0, "m/s" if vel else "rad/s",
          f"Observer sat() width δ on {label}: smaller is closer to sign(e)")
    c("FDI_THR", 0.001, 1.0, "", "Estimated loss of effectiveness (0-1) above which a motor counts as faulty")
    c("FDI_PERSIST", 0.0, 10.0, "s", "Time a motor's estimate must stay above FDI_THR before it is isolated")
    c("FDI_MIN_ALT", 0.0, 100.0, "m",
      "FDI is off below this altitude (the observer does not model the ground)")
    c("FDI_FILT", 0.0, 10.0, "s", "Time constant of the low-pass filter on the loss estimates")
    c("FDI_ARM_DELAY", 0.0, 60.0, "s", "FDI starts only after this long above FDI_MIN_ALT")
    c("FDI_METHOD", 0, len(FDI_METHODS) - 1, "", f"Loss estimator: {_choices('FDI_METHOD')} "
      "(the paper's, fitted by `aftc calibrate`; notes item 9)", "int32")
    c("RECONF_MODE", 0, len(RECONFIG_MODES) - 1, "", "Reconfiguration from the estimated loss: "
      f"{_choices('RECONF_MODE')} (eqs 30, 32; notes items 10, 10b)", "int32")
    c("RECONF_MAX_LOSS", 0.0, 0.99, "",
      "Clip on the loss the reconfiguration applies (scaling divides by 1 - loss)")
    p("LOOP_RATE", "int32", 500, 50, 2000, "Hz", "Control loop rate; takes effect at restart")
    p("MIS_SPEED", "float", nav.speed_m_s, 0.1, 20.0, "m/s", "Horizontal speed between mission waypoints")
    p("MIS_STEPS", "int32", int(nav.steps), 0, 1, "", "0: smooth path between waypoints; "
      "1: the paper's discontinuous reference steps to the next waypoint")
    p("MIS_TKOFF_ALT", "float", nav.takeoff_alt_m, 0.5, 100.0, "m",
      "Takeoff altitude above home when the command gives none")
    p("NAV_ACC", "float", nav.accel_m_s2, 0.1, 20.0, "m/s²",
      "Acceleration limit of the navigation reference")
    p("NAV_CLIMB_SPD", "float", nav.climb_speed_m_s, 0.1, 10.0, "m/s", "Climb speed (takeoff, return climb)")
    p("NAV_LAND_SPD", "float", nav.land_speed_m_s, 0.1, 2.0, "m/s",
      "Descent speed when landing (the plant calls a touchdown above 3 m/s a crash)")
    p("RTL_ALT", "float", nav.rtl_alt_m, 1.0, 100.0, "m",
      "Return altitude above home; climbs to it first if lower")
    p("FS_GCS_TIMEOUT", "float", fs.gcs_timeout_s, 0.0, 300.0, "s",
      "GCS heartbeat silence that counts as link loss; 0 disables")
    p("FS_GCS_ACTION", "int32", int(fs.gcs_action), 0, len(FailsafeAction) - 1, "",
      f"On GCS link loss: {_choices('FS_GCS_ACTION')}")
    p("FS_PLANT_TIMEOUT", "float", fs.plant_timeout_s, 0.0, 10.0, "s",
      "Silence of the plant's state that counts as its loss; 0 disables")
    p("FS_PLANT_ACTION", "int32", int(fs.plant_action), 0, len(PlantAction) - 1, "",
      f"On loss of the plant's state: {_choices('FS_PLANT_ACTION')} "
      "(the last rotor speeds, until it returns)")
    p("FS_FAULT_ACTION", "int32", int(fs.fault_action), 0, len(FailsafeAction) - 1, "",
      f"On a detected motor fault: {_choices('FS_FAULT_ACTION')} (continue: the AFTC flies the mission on)")
    p("COM_ARM_CHECKS", "int32", 1, 0, 1, "", "1: run the pre-arm checks before arming; 0: skip them")
    p("SYS_FAILURE_EN", "int32", 1, 0, 1, "",
      "1: accept MAV_CMD_INJECT_FAILURE and route it to the plant (as PX4's parameter of the same name)")
    return tuple(defs)


PARAMS: tuple[ParamDef, ...] = _declare()
_BY_NAME = {d.name: d for d in PARAMS}


def _decimal_text(value: float) -> str:
    """The shortest decimal that rounds to value's float32: what a float parameter means."""
    return np.format_float_positional(np.float32(value), unique=True, trim="-")


def _decimal(value: float) -> float:
    return float(_decimal_text(value))


def _unknown(name: str, names: Sequence[str]) -> str:
    close = difflib.get_close_matches(name.upper(), names, n=3, cutoff=0.6)
    hint = f"did you mean {', '.join(close)}?" if close else "the list is in docs/parameters.md"
    return f"unknown parameter {name!r}; {hint}"


def _checked(values: Mapping[str, Value]) -> dict[str, Value]:
    for name, value in values.items():
        try:
            _BY_NAME[name].coerce(value)
        except ValueError as refused:
            raise ValueError(f"{name} = {value!r}: {refused}") from None
    return dict(values)


def resolve(values: Mapping[str, Value]) -> dict[str, Value]:
    """Every parameter: the given values (validated), defaults for the rest.

    Floats are read as their float32's shortest decimal. ValueError names an unknown
    parameter (with the close ones) or an invalid value.
    """
    out: dict[str, Value] = {}
    for name in values:
        if name not in _BY_NAME:
            raise ValueError(_unknown(name, list(_BY_NAME)))
    for d in PARAMS:
        raw = values.get(d.name, d.default)
        try:
            v = d.coerce(raw)
        except ValueError as refused:
            raise ValueError(f"{d.name} = {raw!r}: {refused}") from None
        out[d.name] = v if d.type == "int32" else _decimal(v)
    return out


def gains_values(gains: SmcGains) -> dict[str, Value]:
    """The SMC_* parameters holding gains (e.g. from ``--gains FILE``); ValueError if out of range."""
    return _checked(_gain_values(gains))


def values_from_core(config: CoreConfig) -> dict[str, Value]:
    """The core's parameters holding config; ValueError naming what they cannot hold."""
    return _checked(_core_values(config))


def core_config_from(values: Mapping[str, Value]) -> CoreConfig:
    """CoreConfig from parameter values (missing names at their defaults), poly=None."""
    v = resolve(values)
    gains = SmcGains(name="params", **{field: tuple(v[f"SMC_{ch}_{suffix}"] for ch, _, _ in _CHANNELS)
                                       for field, suffix in _GAIN_FIELDS})
    observer = {field: (v[f"SMO_{key}_VEL"],) * 3 + (v[f"SMO_{key}_RATE"],) * 3 for key, field in _OBSERVER}
    return CoreConfig(
        gains=gains,
        kp=(v["POS_XY_KP"], v["POS_XY_KP"], v["POS_Z_KP"]),
        kd=(v["POS_XY_KD"], v["POS_XY_KD"], v["POS_Z_KD"]),
        feedforward=bool(v["POS_FF"]), angle_max=v["POS_ANG_MAX"], **observer,
        fdi_threshold=v["FDI_THR"], fdi_persistence_s=v["FDI_PERSIST"], fdi_min_alt_m=v["FDI_MIN_ALT"],
        fdi_filter_s=v["FDI_FILT"], fdi_arm_delay_s=v["FDI_ARM_DELAY"],
        fdi_method=FDI_METHODS[v["FDI_METHOD"]], reconfig=RECONFIG_MODES[v["RECONF_MODE"]],
        max_applied_loss=v["RECONF_MAX_LOSS"])


def nav_settings_from(values: Mapping[str, Value]) -> NavSettings:
    v = resolve(values)
    return NavSettings(speed_m_s=v["MIS_SPEED"], steps=bool(v["MIS_STEPS"]), takeoff_alt_m=v["MIS_TKOFF_ALT"],
                       accel_m_s2=v["NAV_ACC"], climb_speed_m_s=v["NAV_CLIMB_SPD"],
                       land_speed_m_s=v["NAV_LAND_SPD"], rtl_alt_m=v["RTL_ALT"])


def failsafe_settings_from(values: Mapping[str, Value]) -> FailsafeSettings:
    v = resolve(values)
    return FailsafeSettings(gcs_timeout_s=v["FS_GCS_TIMEOUT"], gcs_action=FailsafeAction(v["FS_GCS_ACTION"]),
                            plant_timeout_s=v["FS_PLANT_TIMEOUT"],
                            plant_action=PlantAction(v["FS_PLANT_ACTION"]),
                            fault_action=FailsafeAction(v["FS_FAULT_ACTION"]))


# --- command line ---------------------------------------------------------------------

_FILE_SHAPE = f'{{"version": {FILE_VERSION}, "params": {{NAME: VALUE}}}}'


def add_param_arguments(parser: argparse.ArgumentParser) -> None:
    """--param NAME=VALUE (repeatable) and --params-file PATH; see params_from_args."""
    group = parser.add_argument_group("parameters (docs/parameters.md)")
    group.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                       help="set a parameter, e.g. SMC_R_K=150 or RECONF_MODE=scaling; repeatable, "
                            "applied after --params-file")
    group.add_argument("--params-file", metavar="PATH",
                       help=f"JSON parameter file as the autopilot saves it: {_FILE_SHAPE}")


def _set(table: ParamTable, where: str, name: str, raw: object) -> str | None:
    """Set one parameter from the CLI or a file; the error message, or None."""
    key = name.upper()             # names are all upper case; accept smc_r_k
    if key not in table:
        return f"{where}: {_unknown(name, table.names)}"
    value = raw
    if isinstance(raw, str):
        labels = VALUE_NAMES.get(key, ())
        if raw.strip().lower() in labels:
            value = labels.index(raw.strip().lower())
        else:
            try:
                value = float(raw)
            except ValueError:
                named = f" nor one of {', '.join(labels)}" if labels else ""
                return f"{where}: {raw!r} is not a number{named}"
    reason = table.set(key, value)
    return None if reason is None else f"{where}: {reason}"


def _file_errors(path: Path, table: ParamTable) -> list[str]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return [f"--params-file {path}: no such file"]
    except (OSError, UnicodeDecodeError, ValueError) as e:
        return [f"--params-file {path}: unreadable ({e.__class__.__name__}: {e})"]
    params = data.get("params") if isinstance(data, dict) else None
    if not isinstance(params, dict) or data.get("version") != FILE_VERSION:
        return [f"--params-file {path}: expected {_FILE_SHAPE}"]
    errors = (_set(table, f"--params-file {path}: {name} = {value!r}", name, value)
              for name, value in params.items())
    return [e for e in errors if e is not None]


def params_from_args(args: argparse.Namespace, table: ParamTable) -> list[str]:
    """Apply --params-file, then each --param, to table; the errors, one line each.

    Values are numbers, or for an enumeration its value's name (VALUE_NAMES). An unknown
    name is answered with the close ones. Valid entries are applied even when others fail.
    """
    errors = _file_errors(Path(args.params_file), table) if args.params_file else []
    for item in args.param:
        name, sep, text = item.partition("=")
        if not sep or not name.strip():
            errors.append(f"--param {item!r}: expected NAME=VALUE")
        elif (error := _set(table, f"--param {item}", name.strip(), text)) is not None:
            errors.append(error)
    return errors


# --- documentation --------------------------------------------------------------------

_GROUP_TITLES = {
    "SMC": "Sliding-mode controller, channels Z altitude, R roll, P pitch, Y yaw",
    "POS": "Position loop",
    "SMO": "Sliding-mode observer, groups VEL [vx, vy, vz] and RATE [p, q, r]",
    "FDI": "Fault detection and isolation",
    "RECONF": "Reconfiguration",
    "LOOP": "Loop",
    "MIS": "Mission",
    "NAV": "Navigation",
    "RTL": "Return",
    "FS": "Failsafes",
    "COM": "Arming",
    "SYS": "System",
}

_INTRO = """\
# Parameters

Generated from `firmware_py/parameters.py` by
`python -m firmware_py.parameters --markdown docs/parameters.md`; do not edit by hand
(`tests/unit/firmware_py/params/test_parameters.py` fails when this file is stale).

Set them on the command line with `--param NAME=VALUE` (repeatable; an enumeration also by
name, `--param RECONF_MODE=scaling`) and `--params-file PATH` (the JSON the autopilot saves),
or over MAVLink with PARAM_SET. Floats are float32 on the wire; the core reads each as the
shortest decimal that rounds to it (1.33 stays 1.33). Defaults come from the code
(`CoreConfig`, the `default` gains, `NavSettings`, `FailsafeSettings`).

- x and y share their position gains; the observer has one parameter per group (velocity,
  body rate), the paper's own split of K. A configuration the table cannot hold (x ≠ y, a
  non-uniform group) is refused by `values_from_core`, naming it.
- The polynomial loss map of `FDI_METHOD` 1 is not a parameter: it is the calibration file
  written by `aftc calibrate`.
- Home is not a parameter: a float32 latitude in degrees is off by up to ~1 m and int32
  parameters are exact only within ±2^24 (degE7 needs ±9·10^8). It is given on the command
  line, as PX4 SITL takes it from PX4_HOME_LAT/LON/ALT.
- Failsafe defaults: with no GCS the mission goes on (PX4's NAV_DLL_ACT defaults to
  disabled); on a detected fault the AFTC flies on, which is its point; on loss of the
  plant's state the last rotor command is held (in lockstep the plant's time stops with its
  state, so a stalled plant resumes where motors off would end the flight).
"""


def _number(d: ParamDef, v: Value) -> str:
    return str(int(v)) if d.type == "int32" else _decimal_text(v)


def render_markdown(params: Sequence[ParamDef]) -> str:
    """The table as Markdown, one section per name prefix, in declaration order."""
    groups: dict[str, list[ParamDef]] = {}
    for d in params:
        groups.setdefault(d.name.split("_")[0], []).append(d)
    out = [_INTRO]
    for prefix, defs in groups.items():
        out += [f"\n## {prefix}: {_GROUP_TITLES.get(prefix, prefix)}\n",
                "| name | type | default | min | max | unit | description |",
                "|---|---|---|---|---|---|---|"]
        out += [f"| `{d.name}` | {d.type} | {_number(d, d.default)} | {_number(d, d.min)} | "
                f"{_number(d, d.max)} | {d.unit} | {d.description.replace('|', chr(92) + '|')} |"
                for d in defs]
    return "\n".join(out) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m firmware_py.parameters",
                                     description="Print or write the parameter table as Markdown.")
    parser.add_argument("--markdown", metavar="PATH", help="write it to PATH instead of printing it")
    args = parser.parse_args(argv)
    text = render_markdown(PARAMS)
    if args.markdown:
        Path(args.markdown).write_text(text, encoding="utf-8")
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
