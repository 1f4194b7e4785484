"""Comparing mission items as the wire carries them (float32 params, int32 coordinates)."""
from __future__ import annotations

import math

import numpy as np


def f32(v: float) -> float:
    return float(np.float32(v))


def same_float(a: float, b: float) -> bool:
    """Equal at float32 (the wire's precision); NaN equals NaN."""
    return (math.isnan(a) and math.isnan(b)) or f32(a) == f32(b)


def assert_same_items(got, want, xy_tol: int = 0, float_tol: float = 0.0) -> None:
    assert len(got) == len(want)
    for k, (g, w) in enumerate(zip(got, want)):
        assert (g.seq, g.frame, g.command, g.current, g.autocontinue, g.mission_type) == \
               (k, w.frame, w.command, w.current, w.autocontinue, w.mission_type), (k, g, w)
        assert isinstance(g.x, int) and isinstance(g.y, int)
        assert abs(g.x - w.x) <= xy_tol and abs(g.y - w.y) <= xy_tol, (k, g, w)
        for a, b in zip((*g.params, g.z), (*w.params, w.z)):
            ok = same_float(a, b) if float_tol == 0 else (
                (math.isnan(a) and math.isnan(b)) or abs(a - b) <= float_tol)
            assert ok, (k, g, w)
