"""Figures of a recorded flight, after the paper's Figs 2-11, plus sweep and divergence plots.

Everything is drawn from a `FlightSeries` (plain arrays, paper's z-up frame, SI
units, angles in rad), so the same figures can come from an offline simulation
(`series_from_record`) or from a MAVLink telemetry log. Each function writes small
PNGs (6.4 x 4 in at 90 dpi) and returns the path(s) written.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from firmware_py.core.reference import REF_POS  # noqa: E402
from firmware_py.core.state import X_ATT, X_POS  # noqa: E402

FIGSIZE = (6.4, 4.0)
DPI = 90
MOTOR_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red")
CONTROL_LABELS = ("$U_1$ (N)", "$U_2$ (N.m)", "$U_3$ (N.m)", "$U_4$ (N.m)")

_STYLE = {"font.size": 8, "axes.titlesize": 9, "legend.fontsize": 7}


def styled(fn):
    """Draw under this module's small-figure style without touching the global rcParams."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with plt.rc_context(_STYLE):
            return fn(*args, **kwargs)
    return wrapper


@dataclass(frozen=True, eq=False)
class FlightSeries:
    """One vehicle's flight as time series (T samples)."""
    t: np.ndarray                    # (T,) s
    pos: np.ndarray                  # (T, 3) x, y, z in m (z up)
    pos_ref: np.ndarray              # (T, 3) m
    att: np.ndarray                  # (T, 3) roll, pitch, yaw in rad
    att_ref: np.ndarray              # (T, 3) rad
    controls: np.ndarray             # (T, 4) U1 (N), U2..U4 (N.m)
    rotor_speeds: np.ndarray         # (T, 4) rad/s
    loss_est: np.ndarray             # (T, 4) estimated loss of effectiveness, 0..1
    loss_true: np.ndarray | None     # (T, 4) true loss, when known
    fault_onsets: list               # [(time s, motor 1..4, loss 0..1), ...]
    label: str = ""
    pos_fault_free: np.ndarray | None = None   # (T, 3) same flight without faults

    def __post_init__(self) -> None:
        n = len(self.t)
        for name, width in (("pos", 3), ("pos_ref", 3), ("att", 3), ("att_ref", 3),
                            ("controls", 4), ("rotor_speeds", 4), ("loss_est", 4),
                            ("loss_true", 4), ("pos_fault_free", 3)):
            v = getattr(self, name)
            if v is not None and np.shape(v) != (n, width):
                raise ValueError(f"{name} must have shape ({n}, {width}), got {np.shape(v)}")


def series_from_record(rec, vehicle: int = 0) -> FlightSeries:
    """A `FlightSeries` from a `sim_bridge.runners.offline.FlightRecord`.

    loss_est is the observer's filtered per-motor estimate (diag D_FFILT), loss_true is
    1 - the plant's effectiveness; vehicle 1 (the fault-free companion) has no faults.
    """
    from firmware_py.core.flight_core import D_ATT, D_FFILT, D_U   # numba only when needed
    x, d, cfg = rec.x[:, vehicle], rec.diag[:, vehicle], rec.config
    faults = cfg.faults if vehicle == 0 else ()
    companion = vehicle == 0 and rec.x.shape[1] > 1
    desc = ", ".join(str(f) for f in faults) or "none"
    return FlightSeries(
        t=rec.t.copy(), pos=x[:, X_POS].copy(), pos_ref=rec.ref[:, vehicle, REF_POS].copy(),
        att=x[:, X_ATT].copy(), att_ref=d[:, D_ATT:D_ATT + 3].copy(),
        controls=d[:, D_U:D_U + 4].copy(), rotor_speeds=rec.w[:, vehicle].copy(),
        loss_est=d[:, D_FFILT:D_FFILT + 4].copy(), loss_true=1.0 - rec.eff_true[:, vehicle],
        fault_onsets=[(f.onset_s, f.motor, f.loss) for f in faults],
        label=f"{cfg.trajectory}, {cfg.core.reconfig} reconfiguration, faults: {desc}",
        pos_fault_free=rec.x[:, 1, X_POS].copy() if companion else None)


# --------------------------------------------------------------------------- helpers

class Panel(NamedTuple):
    ylabel: str
    lines: list            # [(y, legend label, plot kwargs), ...]
    log: bool = False


def new_figure(nrows: int = 1, ncols: int = 1, **kw):
    return plt.subplots(nrows, ncols, figsize=FIGSIZE, dpi=DPI, layout="constrained",
                        squeeze=False, **kw)


def save_figure(fig, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _finite(a) -> np.ndarray:
    """Non-finite samples (a diverged flight) as NaN, so they are left out of the plot."""
    a = np.asarray(a, dtype=float)
    return np.where(np.isfinite(a), a, np.nan)


def _mark_times(ax, onsets: Sequence = (), t_end: float | None = None) -> None:
    """Vertical lines at the fault onsets and, for a flight cut short, where its record ends."""
    for t0, motor, loss in onsets:
        ax.axvline(t0, color="k", ls=":", lw=1.0,
                   label=f"fault: motor {motor}, {100 * loss:.0f} % loss")
    if t_end is not None:
        ax.axvline(t_end, color="tab:red", ls="-.", lw=1.0, label=f"record ends ({t_end:.1f} s)")


def _draw(ax, t, panel: Panel, onsets=(), t_end=None, legend: bool = True) -> None:
    for y, lab, kw in panel.lines:
        ax.plot(t, _finite(y), label=lab, **kw)
    _mark_times(ax, onsets, t_end)
    if panel.log:
        ax.set_yscale("log")
    ax.set_ylabel(panel.ylabel)
    ax.grid(alpha=0.3)
    n_labels = len(ax.get_legend_handles_labels()[1])
    if legend and n_labels:
        ax.legend(loc="best", ncols=2 if n_labels > 5 else 1)


def _title(fig, title: str, label: str = "") -> None:
    fig.suptitle(f"{title}\n{label}" if label else title, fontsize=9)


def _panels(path, t, panels: list[Panel], title: str, label: str = "", onsets=(),
            ncols: int = 1, t_end: float | None = None) -> Path:
    """A figure of time plots, one panel each, sharing the time axis.

    A panel gets a legend only if its lines are labelled unlike the previous panel's.
    """
    fig, axes = new_figure(-(-len(panels) // ncols), ncols, sharex=True)
    previous = None
    for ax, panel in zip(axes.flat, panels):
        labels = [lab for _, lab, _ in panel.lines]
        _draw(ax, t, panel, onsets, t_end, legend=labels != previous)
        previous = labels
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    _title(fig, title, label)
    return save_figure(fig, path)


def _actual_vs_desired(actual, desired) -> list:
    return [(actual, "actual", {"lw": 1.2}), (desired, "desired", {"ls": "--", "lw": 1.0})]


def _per_motor(a, what: str = "", **kw) -> list:
    return [(a[:, i], f"motor {i + 1}{what}", {"color": MOTOR_COLORS[i], "lw": 0.9, **kw})
            for i in range(4)]


def _onset_position(s: FlightSeries) -> np.ndarray | None:
    if not s.fault_onsets or len(s.t) == 0:
        return None
    return s.pos[min(np.searchsorted(s.t, s.fault_onsets[0][0]), len(s.t) - 1)]


# --------------------------------------------------------------------------- figures

@styled
def plot_path3d(series: FlightSeries, path) -> Path:
    """Reference (dashed) and actual (solid) 3-D paths, fault-free path and fault onset."""
    s = series
    fig = plt.figure(figsize=FIGSIZE, dpi=DPI, layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(*_finite(s.pos_ref).T, "k--", lw=1.0, label="reference")
    ax.plot(*_finite(s.pos).T, color="tab:blue", lw=1.2, label="actual")
    if s.pos_fault_free is not None:
        ax.plot(*_finite(s.pos_fault_free).T, color="tab:green", ls=":", lw=1.2,
                label="fault-free")
    p0 = _onset_position(s)
    if p0 is not None:
        ax.scatter(*p0, color="tab:red", s=30, depthshade=False, label="fault onset")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(loc="upper left")
    _title(fig, "Path", s.label)
    return save_figure(fig, path)


@styled
def plot_flight(series: FlightSeries, out_dir, prefix: str) -> list[Path]:
    """The paper's Figs 2-10 for one flight: path, attitude, height, controls, rotors, FDI."""
    s, out = series, Path(out_dir)
    kw = {"label": s.label, "onsets": s.fault_onsets}
    angles = ("roll $\\phi$", "pitch $\\theta$", "yaw $\\psi$")
    loss = _per_motor(s.loss_est, " estimated")
    if s.loss_true is not None:
        loss += _per_motor(s.loss_true, " true", ls="--")
    return [
        plot_path3d(s, out / f"{prefix}_path3d.png"),
        _panels(out / f"{prefix}_attitude.png", s.t,
                [Panel(f"{a} (rad)", _actual_vs_desired(s.att[:, i], s.att_ref[:, i]))
                 for i, a in enumerate(angles)], "Attitude", **kw),
        _panels(out / f"{prefix}_height.png", s.t,
                [Panel("height z (m)", _actual_vs_desired(s.pos[:, 2], s.pos_ref[:, 2]))],
                "Height", **kw),
        _panels(out / f"{prefix}_controls.png", s.t,
                [Panel(u, [(s.controls[:, i], None, {"lw": 0.9})])
                 for i, u in enumerate(CONTROL_LABELS)], "Controls", ncols=2, **kw),
        _panels(out / f"{prefix}_rotors.png", s.t,
                [Panel("rotor speed (rad/s)", _per_motor(s.rotor_speeds))], "Rotor speeds", **kw),
        _panels(out / f"{prefix}_fault_estimate.png", s.t,
                [Panel("loss of effectiveness (-)", loss)], "Fault estimate", **kw),
    ]


@styled
def plot_rotor_comparison(series_by_mode: dict[str, FlightSeries], out_path,
                          window: tuple[float, float] = (38, 50)) -> Path:
    """Rotor speeds of several reconfiguration modes side by side, zoomed on `window` (s)."""
    fig, axes = new_figure(1, len(series_by_mode), sharey=True)
    for ax, (mode, s) in zip(axes[0], series_by_mode.items()):
        k = (s.t >= window[0]) & (s.t <= window[1])
        onsets = [f for f in s.fault_onsets if window[0] <= f[0] <= window[1]]
        first = ax is axes[0, 0]
        _draw(ax, s.t[k], Panel("rotor speed (rad/s)" if first else "",
                                _per_motor(s.rotor_speeds[k])), onsets, legend=first)
        ax.set_xlim(*window)
        ax.set_title(mode)
        ax.set_xlabel("time (s)")
    _title(fig, "Rotor speeds by reconfiguration mode")
    return save_figure(fig, out_path)


@styled
def plot_sweep(losses: Sequence[float], survived_by_mode: dict[str, list[bool]],
               rms_by_mode: dict[str, list[float | None]], out_path, title: str) -> Path:
    """Survival (top) and RMS position error (bottom) against the loss, one line per mode."""
    pct = 100.0 * np.asarray(losses, dtype=float)
    n = len(survived_by_mode)
    # Small vertical offsets keep coincident survival curves apart.
    surv = [(np.asarray(v, dtype=float) + 0.04 * (i - (n - 1) / 2), mode, {"marker": "o"})
            for i, (mode, v) in enumerate(survived_by_mode.items())]
    rms = [(np.array([np.nan if v is None else v for v in r], dtype=float), mode,
            {"marker": "o"}) for mode, r in rms_by_mode.items()]
    fig, axes = new_figure(2, 1, sharex=True)
    _draw(axes[0, 0], pct, Panel("outcome", surv))
    _draw(axes[1, 0], pct, Panel("RMS position error (m)", rms))
    axes[0, 0].set_yticks([0, 1], ["crashed /\ndiverged", "survived"])
    axes[0, 0].set_ylim(-0.3, 1.3)
    axes[1, 0].set_xlabel("loss of effectiveness (%)")
    _title(fig, title)
    return save_figure(fig, out_path)


@styled
def plot_divergence(series: FlightSeries, out_path, title: str) -> Path:
    """Position error (log scale) and roll/pitch against time, up to where the record ends."""
    s = series
    err = np.linalg.norm(_finite(s.pos) - _finite(s.pos_ref), axis=1)
    panels = [Panel("position error (m)", [(np.maximum(err, 1e-4), "|p - p_d|", {"lw": 1.0})],
                    log=True),
              Panel("roll $\\phi$ (rad)", _actual_vs_desired(s.att[:, 0], s.att_ref[:, 0])),
              Panel("pitch $\\theta$ (rad)", _actual_vs_desired(s.att[:, 1], s.att_ref[:, 1]))]
    t_end = float(s.t[-1]) if len(s.t) else None
    return _panels(out_path, s.t, panels, title, s.label, s.fault_onsets, t_end=t_end)
