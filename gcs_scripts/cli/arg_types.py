"""argparse value types shared by the `aftc` sub-commands: a bad value is one line, exit 2."""
from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    return v


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def checked(parse: Callable[[str], float], ok: Callable[[float], bool], message: str, name: str):
    """An argparse type: parse, then refuse a value that is not ok with `message: 'text'`."""
    def value(text: str):
        v = parse(text)
        if not ok(v):
            raise argparse.ArgumentTypeError(f"{message}: {text!r}")
        return v
    value.__name__ = name
    return value


positive = checked(number, lambda v: v > 0, "must be > 0", "positive")
non_negative = checked(number, lambda v: v >= 0, "must be >= 0", "non_negative")
count = checked(integer, lambda v: v >= 0, "must be >= 0", "count")              # an integer >= 0
positive_int = checked(integer, lambda v: v >= 1, "must be >= 1", "positive_int")
sysid = checked(integer, lambda v: 1 <= v <= 255, "must be within 1..255", "sysid")
