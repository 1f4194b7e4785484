"""The command line's parameters: --param NAME=VALUE (repeatable) and --params-file PATH."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from firmware_py.mavlink.params import FILE_VERSION, ParamTable

from .declarations import VALUE_NAMES, unknown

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
        return f"{where}: {unknown(name, table.names)}"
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
