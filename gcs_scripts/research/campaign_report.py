"""A campaign's report from its results file alone: summary.md and, per trajectory, a heat
map of survival and RMS deviation (motor × loss, one panel per reconfiguration mode) and
detection delay / estimate error against loss.

Points that differ only by onset or noise seed are pooled: a cell survives if all its
flights survived, its colour is their median.
"""
from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from firmware_py.files import write_atomic
from gcs_scripts.logs import figures
from gcs_scripts.research.campaign import RESULTS, point_key, read_results
from gcs_scripts.research.reproduce import SURVIVAL_DEV_M, SURVIVAL_YAW_RAD, _largest, _table, survived

RMS_KEY = "rms_dev_from_fault_free_m"
RMS_FLOOR_M = 1e-4          # a 0 % loss deviates by exactly 0: shown at the colour scale's floor
CUT_SHORT = 1e9             # beyond the colour scale: drawn in the "over" colour


class Cells:
    """Results pooled by (trajectory, reconfig, motor, loss)."""

    def __init__(self, lines: list[dict]):
        self.by: dict[tuple, list[dict]] = defaultdict(list)
        for r in lines:
            p = point_key(r["point"])
            self.by[p.trajectory, p.reconfig, p.motor, p.loss].append(r["summary"])
        keys = list(self.by)
        self.trajectories = sorted({k[0] for k in keys}, key=_order)
        self.modes = sorted({k[1] for k in keys}, key=_order)
        self.motors = sorted({k[2] for k in keys})
        self.losses = sorted({k[3] for k in keys})
        self.flights_per_cell = max((len(v) for v in self.by.values()), default=0)

    def survived(self, tr, mode, motor, loss) -> bool | None:
        ss = self.by.get((tr, mode, motor, loss))
        return None if not ss else all(survived(s) for s in ss)

    def completed(self, tr, mode, motor, loss) -> bool:
        return all(s["completed"] for s in self.by.get((tr, mode, motor, loss), ()))

    def median(self, tr, mode, motor, loss, get) -> float:
        vals = [get(s) for s in self.by.get((tr, mode, motor, loss), ())]
        vals = [v for v in vals if v is not None]
        return float(np.median(vals)) if vals else np.nan

    def largest(self, tr, mode, motor) -> tuple[float, float | None] | None:
        flags = [self.survived(tr, mode, motor, loss) for loss in self.losses]
        if None in flags:                                   # an incomplete line of the grid
            return None
        return _largest(self.losses, flags)


def _order(name: str):
    known = ("helix", "square", "hover", "none", "addition", "scaling")
    return (known.index(name) if name in known else len(known), name)


def _rms(s):
    return s["tracking"][RMS_KEY]


def _delay(s):
    return s["fault_estimate"]["detection_delay_s"]


def _est_err(s):
    return s["fault_estimate"].get("max_est_err_after_1s")


@figures.styled
def plot_heatmap(c: Cells, tr: str, path: Path) -> Path:
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(1, len(c.modes), figsize=(3.3 * len(c.modes) + 0.8, 2.6), dpi=figures.DPI,
                             layout="constrained", squeeze=False, sharey=True)
    norm = LogNorm(vmin=1e-3, vmax=1e2)
    # A flight cut short deviated only until it crashed: its own colour, not a small RMS.
    cmap = plt.get_cmap("viridis").with_extremes(over="tab:red", under=plt.get_cmap("viridis")(0.0))
    # one cell per grid value (the losses need not be evenly spaced), labelled by value
    step = max(1, len(c.losses) // 8)
    im = None
    for ax, mode in zip(axes[0], c.modes):
        rms = np.array([[c.median(tr, mode, m, l, _rms) if c.completed(tr, mode, m, l) else CUT_SHORT
                         for l in c.losses] for m in c.motors])
        im = ax.pcolormesh(np.maximum(rms, RMS_FLOOR_M), norm=norm, cmap=cmap)
        for i, m in enumerate(c.motors):
            for j, l in enumerate(c.losses):
                if c.survived(tr, mode, m, l) is False:
                    ax.plot(j + 0.5, i + 0.5, "x", color="w", ms=5, mew=1.2)
        ax.set_title(mode)
        ax.set_xlabel("loss of effectiveness (%)")
        ax.set_xticks(np.arange(0, len(c.losses), step) + 0.5,
                      [f"{100 * l:.0f}" for l in c.losses[::step]])
        ax.set_yticks(np.arange(len(c.motors)) + 0.5, [str(m) for m in c.motors])
    axes[0, 0].set_ylabel("motor")
    fig.colorbar(im, ax=axes[0].tolist(), label="RMS deviation from\nfault-free flight (m)", extend="max")
    fig.suptitle(f"{tr}: RMS deviation after the fault; red: crashed or diverged, × = not survived", fontsize=9)
    return figures.save_figure(fig, path)


@figures.styled
def plot_detection(c: Cells, tr: str, path: Path) -> Path:
    import matplotlib.pyplot as plt

    losses = np.array(c.losses) * 100
    fig, axes = plt.subplots(2, len(c.modes), figsize=(3.3 * len(c.modes), 4.2), dpi=figures.DPI,
                             layout="constrained", squeeze=False, sharex=True, sharey="row")
    for k, mode in enumerate(c.modes):
        for m in c.motors:
            # symmetric motors give equal curves: styles keep the one drawn below visible
            kw = {"color": figures.MOTOR_COLORS[m - 1], "marker": ".", "label": f"motor {m}",
                  "ls": ("-", "--", ":", "-.")[m - 1], "lw": 2.2 - 0.4 * (m - 1)}
            axes[0, k].plot(losses, [c.median(tr, mode, m, l, _delay) for l in c.losses], **kw)
            axes[1, k].plot(losses, [c.median(tr, mode, m, l, _est_err) for l in c.losses], **kw)
        axes[0, k].set_title(mode)
        axes[1, k].set_xlabel("loss of effectiveness (%)")
        for ax in axes[:, k]:
            ax.grid(alpha=0.3)
        axes[1, k].set_yscale("log")
    axes[0, 0].set_ylabel("detection delay (s)")
    axes[1, 0].set_ylabel("max |F̂ − F| after +1 s")
    axes[0, 0].legend(loc="best")
    fig.suptitle(f"{tr}: fault detection and estimation (undetected: no point)", fontsize=9)
    return figures.save_figure(fig, path)


def _pct(v) -> str:
    return f"{100 * v:.0f} %"


def report(out: Path) -> Path:
    """DIR/summary.md and DIR/campaign_*.png from DIR/results.jsonl."""
    out = Path(out)
    path = out / RESULTS
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no results file")
    lines = read_results(path)
    if not lines:
        raise ValueError(f"{path}: no complete flight yet")
    c = Cells(lines)
    st = lines[0]["settings"]
    onsets = sorted({point_key(r["point"]).onset_s for r in lines})
    seeds = sorted({point_key(r["point"]).noise_seed for r in lines})
    n_ok = sum(survived(r["summary"]) for r in lines)
    md = ["# Fault campaign", "",
          f"{len(lines)} flights of {st['duration_s']:g} s from `{RESULTS}`: trajectories "
          f"{', '.join(c.trajectories)}; reconfiguration {', '.join(c.modes)}; motors "
          f"{', '.join(map(str, c.motors))}; losses {_pct(c.losses[0])}-{_pct(c.losses[-1])} ({len(c.losses)} values); "
          f"onsets {', '.join(f'{o:g}' for o in onsets)} s; noise std {st['noise']} (pos, vel, att, rate), seeds "
          f"{', '.join(map(str, seeds))}; gains {st['gains']}; logged at {st['log_hz']:g} Hz. "
          f"{n_ok} survived.", "",
          f"Survived (`reproduce.survived`): flew to the end, RMS deviation from the same flight without the "
          f"fault ≤ {SURVIVAL_DEV_M:g} m after onset, yaw error ≤ {SURVIVAL_YAW_RAD:g} rad from 5 s after onset."
          + (f" A cell pools {c.flights_per_cell} flights (onsets × seeds): it survives if all did." if
             c.flights_per_cell > 1 else ""), "",
          "## Largest loss survived", "",
          "Largest loss survived below the first loss lost (first lost in brackets).", ""]
    rows = []
    for tr in c.trajectories:
        for mode in c.modes:
            row = [tr, mode]
            for m in c.motors:
                lg = c.largest(tr, mode, m)
                row.append("incomplete" if lg is None else
                           f"{_pct(lg[0])} ({_pct(lg[1]) if lg[1] is not None else 'none lost'})")
            rows.append(row)
    md += [_table(["path", "reconfig"] + [f"motor {m}" for m in c.motors], rows), ""]

    md += ["## Per mode", "",
           "Over all motors and losses flown: survivals, median RMS deviation from the fault-free flight "
           "among survivors, median detection delay, worst estimate error after +1 s among survivors.", ""]
    rows = []
    for tr in c.trajectories:
        for mode in c.modes:
            ss = [s for k, v in c.by.items() if k[:2] == (tr, mode) for s in v]
            ok = [s for s in ss if survived(s)]
            dev = [v for s in ok if (v := _rms(s)) is not None]
            delay = [v for s in ss if (v := _delay(s)) is not None]
            err = [v for s in ok if (v := _est_err(s)) is not None]
            rows.append([tr, mode, f"{len(ok)}/{len(ss)}", float(np.median(dev)) if dev else None,
                         float(np.median(delay)) if delay else None, max(err) if err else None])
    md += [_table(["path", "reconfig", "survived", "median RMS dev. [m]", "median detection delay [s]",
                   "worst |F̂−F| after +1 s"], rows), ""]
    md += ["## Figures", ""]
    for tr in c.trajectories:
        for kind, fn in (("survival", plot_heatmap), ("detection", plot_detection)):
            p = fn(c, tr, out / f"campaign_{tr}_{kind}.png")
            md.append(f"![{tr} {kind}]({p.name})")
        md.append("")
    report_path = out / "summary.md"
    write_atomic(report_path, "\n".join(md))
    return report_path
