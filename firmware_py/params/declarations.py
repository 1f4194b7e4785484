"""The declared parameters, read from parameters.toml: PARAMS (in the file's order), BY_NAME,
VALUE_NAMES (the value names of the enumerated int32 parameters)."""
from __future__ import annotations

import difflib
import tomllib
from collections.abc import Sequence
from importlib import resources

import numpy as np

from firmware_py.mavlink.params import ParamDef

DATA = "parameters.toml"
FIELDS = ("type", "default", "min", "max", "unit", "description")


def _value_names(d: ParamDef, labels: object) -> tuple[str, ...]:
    """An enumeration's value names, checked: one lower-case name per int32 value 0..max."""
    names = tuple(labels) if isinstance(labels, list) else ()
    if not (d.type == "int32" and names and all(isinstance(n, str) and n == n.lower() for n in names)
            and (d.min, d.max) == (0, len(names) - 1)):
        raise ValueError(f"{DATA} [{d.name}]: values are the lower-case names of an int32's values "
                         "0 (min) to max, one each")
    return names


def load(text: str) -> tuple[tuple[ParamDef, ...], dict[str, tuple[str, ...]]]:
    """The declarations of a parameters.toml text, in its order, and its enumerations' value
    names; ValueError (naming the entry) if one is malformed."""
    defs: list[ParamDef] = []
    value_names: dict[str, tuple[str, ...]] = {}
    for name, entry in tomllib.loads(text).items():
        if not isinstance(entry, dict) or set(entry) - {"values"} != set(FIELDS):
            raise ValueError(f"{DATA} [{name}]: expected the keys {', '.join(FIELDS)} "
                             "(and values, for an enumeration)")
        if not all(isinstance(entry[k], str) for k in ("type", "unit", "description")):
            raise ValueError(f"{DATA} [{name}]: type, unit and description are strings")
        d = ParamDef(name, **{k: entry[k] for k in FIELDS})
        if "values" in entry:
            value_names[name] = _value_names(d, entry["values"])
        defs.append(d)
    return tuple(defs), value_names


PARAMS, VALUE_NAMES = load((resources.files("firmware_py.params") / DATA).read_text(encoding="utf-8"))
BY_NAME: dict[str, ParamDef] = {d.name: d for d in PARAMS}


def decimal_text(value: float) -> str:
    """The shortest decimal that rounds to value's float32: what a float parameter means."""
    return np.format_float_positional(np.float32(value), unique=True, trim="-")


def decimal(value: float) -> float:
    return float(decimal_text(value))


def unknown(name: str, names: Sequence[str]) -> str:
    """The message refusing an unknown parameter name, with the close ones."""
    close = difflib.get_close_matches(name.upper(), names, n=3, cutoff=0.6)
    hint = f"did you mean {', '.join(close)}?" if close else "the list is in docs/parameters.md"
    return f"unknown parameter {name!r}; {hint}"
