"""Figures of merit of a flight, the same keys for every run (offline or over MAVLink).

All times are flight time in seconds; positions in m, angles in rad; motors 1-4.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.core.reference import REF_POS
from firmware_py.core.state import X_ATT, X_POS

ATT_SETTLE_S = 5.0        # attitude errors are judged from this long after onset
RIPPLE_CUTOFF_HZ = 2.0
RIPPLE_SKIP_S = 1.0       # the step at onset itself is not ripple
EST_TOL = 0.05


def _rms(v: np.ndarray, w: np.ndarray | None = None) -> float | None:
    """RMS of v; time-weighted by w (each sample's share of time) when the samples are
    unevenly spaced, as telemetry logs are (a lockstep run slowed below real time is
    sampled more densely)."""
    if not v.size:
        return None
    if w is None:
        return float(np.sqrt(np.mean(v**2)))
    return float(np.sqrt(np.sum(w * v**2) / np.sum(w)))


def _max(v: np.ndarray) -> float | None:
    return float(np.max(v)) if v.size else None


def ripple(t: np.ndarray, w: np.ndarray, t_from: float) -> float | None:
    """RMS of rotor-speed variation above RIPPLE_CUTOFF_HZ after t_from, over all rotors."""
    if t.size < 32:
        return None
    from scipy import signal                # 1 s to import (scipy.stats with it): only when a summary is made
    fs = 1.0 / float(np.median(np.diff(t)))
    sos = signal.butter(4, RIPPLE_CUTOFF_HZ, btype="highpass", fs=fs, output="sos")
    hp = signal.sosfiltfilt(sos, w, axis=0)
    sel = t >= t_from
    return _rms(hp[sel]) if sel.sum() > 8 else None


def summarize(*, t, pos, pos_ref, att, att_ref, rotor_speeds, onset, loss_est, completed,
              sim_time_s, wall_time_s, detected_at, isolated_motor, final_loss,
              faulty_motor=None, true_loss=None, pos_fault_free=None, end_reason="") -> dict:
    """Summary dict from aligned time series (T,) / (T,3) / (T,4); onset None if fault-free."""
    err = np.linalg.norm(pos - pos_ref, axis=1)
    wt = np.gradient(t) if t.size > 1 else np.ones_like(t)
    att_err = np.abs(att - att_ref)
    att_err[:, 2] = np.abs(np.angle(np.exp(1j * (att[:, 2] - att_ref[:, 2]))))
    before = t < onset if onset is not None else np.ones_like(t, bool)
    after = t >= onset if onset is not None else np.zeros_like(t, bool)
    settled = t >= (onset + ATT_SETTLE_S) if onset is not None else np.zeros_like(t, bool)
    dev = None
    if pos_fault_free is not None and onset is not None:
        n = min(len(pos_fault_free), len(pos))
        d = np.linalg.norm(pos[:n] - pos_fault_free[:n], axis=1)
        dev = _rms(d[after[:n]], wt[:n][after[:n]])
    out = {
        "completed": bool(completed),
        "end_reason": end_reason,
        "sim_time_s": float(sim_time_s),
        "wall_time_s": float(wall_time_s),
        "real_time_factor": float(sim_time_s / wall_time_s) if wall_time_s > 0 else None,
        "tracking": {
            "rms_pos_err_before_fault_m": _rms(err[before], wt[before]),
            "rms_pos_err_after_fault_m": _rms(err[after], wt[after]),
            "max_pos_err_after_fault_m": _max(err[after]),
            "max_att_err_after_fault_rad": _max(att_err[settled].max(axis=1)) if settled.any() else None,
            "max_yaw_err_after_fault_rad": _max(att_err[settled, 2]),
            "max_roll_pitch_err_after_fault_rad": _max(att_err[settled, :2].max(axis=1)) if settled.any() else None,
            "rms_dev_from_fault_free_m": dev,
        },
        "fault_estimate": {
            "detected_at_s": detected_at,
            "detection_delay_s": (detected_at - onset) if (detected_at is not None and onset is not None) else None,
            "isolated_motor": isolated_motor,
            "final_loss": [float(round(v, 4)) for v in final_loss],
        },
        "rotor_speed_ripple_rad_s": ripple(t, rotor_speeds, (onset + RIPPLE_SKIP_S) if onset is not None else ATT_SETTLE_S),
    }
    fe = out["fault_estimate"]
    if onset is not None and faulty_motor is not None and true_loss is not None:
        j = faulty_motor - 1
        sel = t >= onset
        e = np.abs(loss_est[sel, j] - true_loss)
        ts = t[sel]
        inside = np.nonzero(e <= EST_TOL)[0]
        first = float(ts[inside[0]] - onset) if inside.size else None
        outside = np.nonzero(e > EST_TOL)[0]
        if e.size == 0:
            conv = None
        elif outside.size == 0:
            conv = 0.0
        elif outside[-1] + 1 < e.size:
            conv = float(ts[outside[-1] + 1] - onset)
        else:
            conv = None
        i1 = np.searchsorted(t, onset + 1.0)
        fe["true_loss"] = float(true_loss)
        fe["faulty_motor"] = int(faulty_motor)
        fe["time_to_first_within_0.05_s"] = first      # from onset
        fe["time_to_stay_within_0.05_s"] = conv        # from onset, for the rest of the flight
        fe["max_est_err_after_1s"] = _max(e[ts >= onset + 1.0])
        fe["loss_at_onset_plus_1s"] = float(loss_est[i1, j]) if i1 < len(t) else None
        others = [k for k in range(4) if k != j]
        fe["max_healthy_estimate_after_1s"] = _max(np.abs(loss_est[t >= onset + 1.0][:, others]).ravel())
    else:
        fe["max_healthy_estimate_after_1s"] = _max(np.abs(loss_est[t >= ATT_SETTLE_S]).ravel())
    return out


def record_summary(rec) -> dict:
    """Summary of an offline FlightRecord (vehicle 0; vehicle 1 is its fault-free twin)."""
    from firmware_py.core.flight_core import D_ATT

    cfg = rec.config
    x = rec.x[:, 0]
    faults = sorted(cfg.faults, key=lambda f: f.onset_s)
    onset = faults[0].onset_s if faults else None
    pos = x[:, X_POS]
    iso = np.nonzero(rec.isolated[0])[0]
    isolated = int(np.argmax(np.where(rec.isolated[0], rec.f_est_final[0], -np.inf)) + 1) if iso.size else None
    first = faults[0] if faults else None
    filt = _filtered_estimate(rec)
    s = summarize(
        t=rec.t, pos=pos, pos_ref=rec.ref[:, 0, REF_POS], att=x[:, X_ATT],
        att_ref=rec.diag[:, 0, D_ATT:D_ATT + 3], rotor_speeds=rec.w[:, 0], onset=onset,
        loss_est=filt, completed=rec.completed, sim_time_s=rec.sim_time_s,
        wall_time_s=rec.wall_time_s,
        detected_at=float(rec.t_detect[0]) if rec.detected[0] else None,
        isolated_motor=isolated, final_loss=rec.f_est_final[0],
        faulty_motor=first.motor if first else None,
        true_loss=(first.loss if first and first.kind == "loe" else (1.0 if first else None)),
        pos_fault_free=rec.x[:, 1][:, X_POS] if rec.x.shape[1] > 1 else None,
        end_reason=rec.end_reason)
    s["scenario"] = {
        "trajectory": cfg.trajectory, "duration_s": cfg.duration_s,
        "faults": [str(f) for f in cfg.faults], "reconfig": cfg.core.reconfig,
        "gains": cfg.core.gains.name, "fdi_method": cfg.core.fdi_method,
        "feedforward": cfg.core.feedforward, "control_hz": cfg.control_hz,
        "physics_hz": cfg.control_hz * cfg.physics_substeps,
    }
    s["world"] = cfg.world.summary()
    if rec.t_takeoff is not None and cfg.world.sensors == "realistic":     # settled first
        s["world"]["takeoff_plant_time_s"] = float(rec.t_takeoff[0])
    if rec.x_est is not None:
        s["estimate_error"] = estimate_error(rec.x[:, 0], rec.x_est[:, 0])
        s["tracking"].update(estimate_tracking(rec.t, rec.x_est[:, 0, X_POS], rec.ref[:, 0, REF_POS], onset))
    return s


def estimate_tracking(t: np.ndarray, pos_est: np.ndarray, pos_ref: np.ndarray, onset: float | None) -> dict:
    """RMS distance of the autopilot's estimated position to the reference, before and after
    onset: the control's error as the autopilot sees it (the truth's error adds the estimator's)."""
    ok = np.all(np.isfinite(pos_est), axis=1)
    err = np.linalg.norm(pos_est - pos_ref, axis=1)
    before = ok & ((t < onset) if onset is not None else True)
    after = ok & (t >= onset) if onset is not None else np.zeros_like(ok)
    return {"rms_est_pos_err_before_fault_m": _rms(err[before]), "rms_est_pos_err_after_fault_m": _rms(err[after])}


def estimate_error(x: np.ndarray, x_est: np.ndarray) -> dict:
    """RMS of the autopilot's estimate against the truth (samples (T, NX), NaN rows skipped):
    attitude as the angle of the rotation between them and roll/pitch/yaw apart (deg),
    horizontal and vertical velocity (m/s), horizontal and vertical position (m)."""
    from firmware_py.core.state import X_PHI, X_PSI, X_THETA, X_VX, X_VY, X_VZ, X_X, X_Y, X_Z
    ok = np.all(np.isfinite(x_est), axis=1)
    x, xe = x[ok], x_est[ok]
    if not len(x):
        return {}

    def rms(a) -> float:
        return float(np.sqrt(np.mean(np.square(a))))

    d = xe - x
    yaw = (d[:, X_PSI] + np.pi) % (2 * np.pi) - np.pi
    return {"attitude_deg": float(np.degrees(rms(_rotation_angle(x[:, X_ATT], xe[:, X_ATT])))),
            "roll_deg": float(np.degrees(rms(d[:, X_PHI]))), "pitch_deg": float(np.degrees(rms(d[:, X_THETA]))),
            "yaw_deg": float(np.degrees(rms(yaw))),
            "velocity_horizontal_mps": rms(np.hypot(d[:, X_VX], d[:, X_VY])), "velocity_vertical_mps": rms(d[:, X_VZ]),
            "position_horizontal_m": rms(np.hypot(d[:, X_X], d[:, X_Y])), "position_vertical_m": rms(d[:, X_Z])}


def _rotation_angle(att: np.ndarray, att_est: np.ndarray) -> np.ndarray:
    """Angle (rad) of R_est^T R between two ZYX Euler attitudes, row by row."""
    from scipy.spatial.transform import Rotation
    r = Rotation.from_euler("ZYX", att[:, ::-1])
    r_est = Rotation.from_euler("ZYX", att_est[:, ::-1])
    return (r_est.inv() * r).magnitude()


def _filtered_estimate(rec) -> np.ndarray:
    """The firmware's filtered loss estimate, as detection sees it."""
    from firmware_py.core.flight_core import D_FFILT
    return rec.diag[:, 0, D_FFILT:D_FFILT + 4]


def clean_json(obj):
    """Replace non-finite floats by None so the JSON stays strict."""
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
