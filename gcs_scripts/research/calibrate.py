"""Calibration of the paper's polynomial loss estimator (§III-B), run on the ground.

For each motor and each loss on a grid, a hover flight gets that loss injected in
the plant at t = 6 s; once settled, the observer's injection on the motor's axis
(signed so that a loss gives a positive value) is averaged. loss = p(v) is fitted
by least squares, as the paper did with MATLAB's polyfit. The flights use the
inversion estimator in the loop so that every loss up to 0.9 can be flown.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from firmware_py.core.calibration import Calibration, bundled_path, calibration_json
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.fdi import POLY_AXIS, POLY_SIGN
from firmware_py.core.flight_core import D_INJ
from firmware_py.files import write_atomic
from sim_bridge.plant.faults import MotorFault
from sim_bridge.runners.offline import SimConfig, simulate

ONSET_S, DURATION_S, AVERAGE_S = 6.0, 14.0, 3.0
DEGREE = 5


def feature(rec, motor: int) -> float:
    """Mean signed injection on the motor's axis over the last AVERAGE_S of the flight."""
    j = motor - 1
    sel = rec.t >= rec.t[-1] - AVERAGE_S
    return float(POLY_SIGN[j] * rec.diag[sel, 0, D_INJ + POLY_AXIS[j]].mean())


def calibrate(out: Path | None = None, losses_step: float = 0.05, max_loss: float = 0.9) -> Path:
    losses = np.round(np.arange(losses_step, max_loss + 1e-9, losses_step), 6)
    core = CoreConfig(gains=load_gains("default"), reconfig="addition", fdi_method="inversion")
    polys, points = [], []
    for motor in range(1, 5):
        pts = [(0.0, 0.0)]
        for loss in losses:
            cfg = SimConfig(trajectory="hover", duration_s=DURATION_S, core=core,
                            faults=(MotorFault(motor, float(loss), ONSET_S),),
                            fault_free_companion=False, log_hz=100.0)
            rec = simulate(cfg)
            if rec.completed:
                pts.append((float(loss), feature(rec, motor)))
        arr = np.array(pts)
        polys.append(tuple(float(c) for c in np.polyfit(arr[:, 1], arr[:, 0], DEGREE)))
        points.append(tuple((round(a, 6), round(b, 6)) for a, b in pts))
    cal = Calibration(DEGREE, tuple(polys), tuple(points),
                      note=f"hover at 2 m, loss injected at {ONSET_S} s, v averaged over the last "
                           f"{AVERAGE_S} s of {DURATION_S} s; loss = polyval(poly, v), degree {DEGREE}")
    path = Path(out) if out else bundled_path()
    write_atomic(path, calibration_json(cal))
    return path
