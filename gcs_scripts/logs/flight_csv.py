"""Time series of a flight as CSV (vehicle 0), paper frame (z up), SI units."""
from __future__ import annotations

import io

import numpy as np

from firmware_py.core.flight_core import D_ATT, D_FFILT, D_U
from firmware_py.core.reference import REF_POS

COLUMNS = (["t"] + ["x", "vx", "y", "vy", "z", "vz", "phi", "p", "theta", "q", "psi", "r"]   # state.py's order
           + ["xd", "yd", "zd", "phi_d", "theta_d", "psi_d"] + [f"U{i}" for i in range(1, 5)]
           + [f"w_cmd{i}" for i in range(1, 5)] + [f"w{i}" for i in range(1, 5)]
           + [f"loss_est{i}" for i in range(1, 5)] + [f"loss_true{i}" for i in range(1, 5)])


def record_to_csv(rec) -> str:
    cols = [rec.t[:, None], rec.x[:, 0], rec.ref[:, 0, REF_POS], rec.diag[:, 0, D_ATT:D_ATT + 3],
            rec.diag[:, 0, D_U:D_U + 4], rec.w_cmd[:, 0], rec.w[:, 0],
            rec.diag[:, 0, D_FFILT:D_FFILT + 4], 1.0 - rec.eff_true[:, 0]]
    buf = io.StringIO()
    np.savetxt(buf, np.hstack(cols), delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
    return buf.getvalue()
