"""The paper's fault-magnitude map (§III-B): loss = p_i(v_eq), one polynomial per motor.

The fit is made on the ground side by `aftc calibrate` (gcs_scripts.research.calibrate),
from flights with known injected faults; the autopilot only loads the result.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

BUNDLED = "fdi_calibration.json"


@dataclass(frozen=True)
class Calibration:
    degree: int
    poly: tuple[tuple[float, ...], ...]        # per motor, highest power first
    points: tuple[tuple[tuple[float, float], ...], ...]   # per motor (loss, v_eq)
    note: str = ""


def bundled_path() -> Path:
    return Path(str(resources.files("firmware_py") / "data" / BUNDLED))


def load_calibration(path: str | Path | None = None) -> Calibration:
    p = Path(path) if path else bundled_path()
    data = json.loads(p.read_text())
    poly = tuple(tuple(float(c) for c in row) for row in data["poly"])
    if len(poly) != 4 or not all(poly):
        raise ValueError(f"{p}: calibration needs one polynomial per motor")
    pts = tuple(tuple((float(a), float(b)) for a, b in m) for m in data.get("points", [[]] * 4))
    return Calibration(int(data["degree"]), poly, pts, data.get("note", ""))


def calibration_json(cal: Calibration) -> str:
    return json.dumps({"degree": cal.degree, "note": cal.note,
                       "poly": [list(p) for p in cal.poly],
                       "points": [[list(x) for x in m] for m in cal.points]}, indent=1) + "\n"
