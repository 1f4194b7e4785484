"""docs/parameters.md, rendered from the declarations:
``python -m firmware_py.params.docs --markdown docs/parameters.md``."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from firmware_py.mavlink.params import ParamDef, Value

from .declarations import PARAMS, decimal_text

# One section per name prefix, in declaration order.
GROUP_TITLES = {
    "SMC": "Sliding-mode controller, channels Z altitude, R roll, P pitch, Y yaw",
    "POS": "Position loop",
    "SMO": "Sliding-mode observer, groups VEL [vx, vy, vz] and RATE [p, q, r]",
    "FDI": "Fault detection and isolation",
    "RECONF": "Reconfiguration",
    "RL": "After a total rotor loss: relaxed hover and landing (docs/rotor_loss.md)",
    "LOOP": "Loop",
    "MIS": "Mission",
    "NAV": "Navigation",
    "RTL": "Return",
    "FS": "Failsafes",
    "COM": "Arming",
    "SYS": "System",
    "EKF": "State estimator (error-state EKF, docs/estimator.md)",
}

_INTRO = """\
# Parameters

Generated from `firmware_py/params/parameters.toml` by
`python -m firmware_py.params.docs --markdown docs/parameters.md`; do not edit by hand
(`tests/unit/firmware_py/params/test_parameters.py` fails when this file is stale).

Set them on the command line with `--param NAME=VALUE` (repeatable; an enumeration also by
name, `--param RECONF_MODE=scaling`) and `--params-file PATH` (the JSON the autopilot saves),
or over MAVLink with PARAM_SET. Floats are float32 on the wire; the core reads each as the
shortest decimal that rounds to it (1.33 stays 1.33). Defaults come from the code
(`CoreConfig`, the `default` gains, `NavSettings`, `FailsafeSettings`, `EstimatorConfig`).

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
    return str(int(v)) if d.type == "int32" else decimal_text(v)


def render_markdown(params: Sequence[ParamDef]) -> str:
    """The table as Markdown, one section per name prefix, in declaration order."""
    groups: dict[str, list[ParamDef]] = {}
    for d in params:
        groups.setdefault(d.name.split("_")[0], []).append(d)
    out = [_INTRO]
    for prefix, defs in groups.items():
        out += [f"\n## {prefix}: {GROUP_TITLES.get(prefix, prefix)}\n",
                "| name | type | default | min | max | unit | description |",
                "|---|---|---|---|---|---|---|"]
        out += [f"| `{d.name}` | {d.type} | {_number(d, d.default)} | {_number(d, d.min)} | "
                f"{_number(d, d.max)} | {d.unit} | {d.description.replace('|', chr(92) + '|')} |"
                for d in defs]
    return "\n".join(out) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m firmware_py.params.docs",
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
