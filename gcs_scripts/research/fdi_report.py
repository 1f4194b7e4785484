"""The FDI benchmark's statistics, figures and report, from DIR/results.jsonl alone.

Definitions (docs/fdi_benchmark.md):
- false alarm: a detection in a fault-free flight; the rate is per flight-hour of fault-free
  flight, with its 95 % upper bound (Poisson; three over the hours when none was seen);
- detection: a faulty flight detected at or after onset; isolation is correct when the
  motors isolated are exactly the faulty one; delay is t_detect - onset;
- loss-estimate error: |mean estimate over onset + 1..3 s - true loss|, flights still flying then;
- ROC: each detector's own test statistic (the residual detector's CUSUM, loss x s; the
  inversion's and polynomial's time above FDI_THR, s; a plug-in's largest loss estimate,
  its own statistic unknown to the bench) against a threshold: false alarms per
  hour from its maximum over fault-free flights, detection from its maximum within 1 s of
  onset over faulty flights of at least MIN_LOSS.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gcs_scripts.research.campaign import RESULTS

MIN_LOSS = 0.20                    # the targets' losses: >= 20 %
BIN_EDGES = np.round(np.arange(0.05, 0.951, 0.10), 2)     # 0.05 .. 0.95 in tenths
DETECT_TARGET = 0.99
OVER_S = 0.5                       # a flight that crashed this soon after onset (the 95th-percentile delay the targets allow) was over before a detector could act


def _pct(v, q):
    return float(np.percentile(v, q)) if len(v) else None


def fa_upper_95(count: int, hours: float) -> float | None:
    """The 95 % upper confidence bound of a Poisson rate seen `count` times in `hours`."""
    from scipy.stats import chi2
    if hours <= 0:
        return None
    return float(chi2.ppf(0.95, 2 * (count + 1)) / 2.0 / hours)


def threshold_of(detector: str, fdi: dict) -> float | None:
    """The threshold a detector's test statistic (D_STAT) is held against (a plug-in's: unknown)."""
    from gcs_scripts.research.fdi_bench import is_plugin
    if is_plugin(detector):
        return None
    return fdi["fdi_cusum_h"] if detector == "residual" else fdi["fdi_persistence_s"]


def tail_fit(maxima, threshold: float, flight_s: float) -> dict:
    """The false-alarm rate the fault-free flights' statistics imply at `threshold`: an
    exponential tail (peaks over the 90th percentile of the per-flight maxima, the limit
    law of a CUSUM's excursions) gives P(max > h) per flight, times flights per hour; and the
    threshold that rate would need for one false alarm per 1000 flight-hours."""
    m = np.sort(np.asarray(maxima, dtype=float))
    if len(m) < 20 or flight_s <= 0:
        return {}
    u = float(np.percentile(m, 90))
    exc = m[m > u] - u
    p_u = len(exc) / len(m)
    sigma = float(np.mean(exc)) if len(exc) else 0.0
    per_hour = 3600.0 / flight_s
    out = {"u": u, "sigma": sigma, "p_u": p_u, "threshold": threshold, "max_seen": float(m[-1])}
    if sigma > 0:
        out["fa_per_hour_at_threshold"] = float(p_u * math.exp(-(threshold - u) / sigma) * per_hour) \
            if threshold > u else float(np.mean(m > threshold) * per_hour)
        out["threshold_for_1e-3_per_hour"] = float(u + sigma * math.log(p_u * per_hour / 1e-3))
    return out


def detector_stats(lines: list[dict], threshold: float | None = None) -> dict:
    """Every figure of one detector's flights (threshold: its statistic's, for the tail fit)."""
    free = [r for r in lines if not r["flight"]["faulty"]]
    faulty = [r for r in lines if r["flight"]["faulty"] and r["result"]["flown_s"] >= r["flight"]["onset_s"]]
    hours = sum(r["result"]["flown_s"] for r in free) / 3600.0
    fa = sum(r["result"]["detected"] for r in free)
    early = sum(1 for r in faulty if r["result"]["detected"] and r["result"]["t_detect"] < r["flight"]["onset_s"])
    rows = []
    for r in faulty:
        f, res = r["flight"], r["result"]
        det = res["detected"] and res["t_detect"] >= f["onset_s"]
        rows.append({"loss": f["loss"], "motor": f["motor"], "detected": det,
                     "correct": det and res["isolated"] == [f["motor"]],
                     "delay": res["t_detect"] - f["onset_s"] if det else None,
                     "est_err": abs(res["estimate"] - f["loss"]) if res["estimate"] is not None else None,
                     "completed": res["completed"], "isolated": res["isolated"],
                     "over": not res["completed"] and res["flown_s"] - f["onset_s"] < OVER_S,
                     "stat_after": res["stat_after"]})
    big = [x for x in rows if x["loss"] >= MIN_LOSS]
    delays = [x["delay"] for x in big if x["detected"]]
    errs = [x["est_err"] for x in big if x["est_err"] is not None]
    bins = []
    for lo, hi in zip(BIN_EDGES[:-1], BIN_EDGES[1:]):
        b = [x for x in rows if lo <= x["loss"] < hi or (hi == BIN_EDGES[-1] and x["loss"] == hi)]
        n = len(b)
        flying = [x for x in b if not x["over"]]
        bins.append({"lo": float(lo), "hi": float(hi), "n": n, "over": n - len(flying),
                     "detection_flying": sum(x["detected"] for x in flying) / len(flying) if flying else None,
                     "detection": sum(x["detected"] for x in b) / n if n else None,
                     "isolation": sum(x["correct"] for x in b) / n if n else None,
                     "survival": sum(x["completed"] for x in b) / n if n else None,
                     "delay_median": _pct([x["delay"] for x in b if x["detected"]], 50)})
    smallest = None
    for b in reversed(bins):              # the lowest bin from which every bin detects >= 99 %
        if b["detection_flying"] is None or b["detection_flying"] >= DETECT_TARGET:
            smallest = b["lo"] if b["n"] else smallest
        else:
            break
    confusion = np.zeros((4, 6), dtype=int)     # true motor x (isolated 1-4, none, several)
    for x in rows:
        col = 4 if not x["isolated"] else (x["isolated"][0] - 1 if len(x["isolated"]) == 1 else 5)
        confusion[x["motor"] - 1, col] += 1
    return {"fault_free_flights": len(free), "flight_hours": hours, "false_alarms": fa,
            "false_alarms_per_hour": fa / hours if hours else None, "fa_upper_95_per_hour": fa_upper_95(fa, hours),
            "early_detections_in_faulty": early, "faulty_flights": len(rows), "faulty_flights_min_loss": len(big),
            "detection_min_loss": sum(x["detected"] for x in big) / len(big) if big else None,
            "isolation_min_loss": sum(x["correct"] for x in big) / len(big) if big else None,
            "delay_median_s": _pct(delays, 50), "delay_p95_s": _pct(delays, 95), "delays_s": delays,
            "est_err_median": _pct(errs, 50), "est_err_p95": _pct(errs, 95), "est_err_n": len(errs),
            "smallest_loss_detected_99": smallest, "bins": bins, "confusion": confusion.tolist(),
            "roc": roc(free, big, hours),
            "tail": tail_fit([r["result"]["stat_before"] for r in free], threshold,
                             np.mean([r["result"]["flown_s"] for r in free])) if threshold is not None and free else {}}


def roc(free: list[dict], big: list[dict], hours: float) -> list[tuple[float, float, float]]:
    """(threshold, false alarms per hour, detection probability) over the statistic's values."""
    s_free = np.array([r["result"]["stat_before"] for r in free], dtype=float)
    s_big = np.array([x["stat_after"] if x["stat_after"] is not None else 0.0 for x in big], dtype=float)
    values = np.unique(np.concatenate([s_free, s_big, [0.0]]))
    if len(values) > 200:
        values = np.unique(np.quantile(values, np.linspace(0, 1, 200)))
    out = []
    for h in values:
        fa = float(np.sum(s_free >= h) / hours) if hours else math.nan
        det = float(np.mean(s_big >= h)) if len(s_big) else math.nan
        out.append((float(h), fa, det))
    return out


def by_detector(lines: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in lines:
        out.setdefault(r["flight"]["detector"], []).append(r)
    return out


def _f(v, fmt="{:.3f}"):
    return "–" if v is None else fmt.format(v)


def markdown(stats: dict[str, dict], settings: dict, wall_s: float) -> str:
    from gcs_scripts.research.fdi_bench import PROFILES
    p = PROFILES[settings["profile"]]
    names = list(stats)
    out = [f"# FDI benchmark: profile `{p.name}`", "",
           f"World: {p.description}. Trajectories {', '.join(settings['trajectories'])}, "
           f"{settings['duration_s']:g} s flights, seed {settings['seed']}. Every flight is flown once per "
           f"detector with the same draws. Flight time computed: {wall_s / 60:.1f} min of worker time.", "",
           "| | " + " | ".join(f"`{n}`" for n in names) + " |", "|---|" + "---|" * len(names)]

    def row(label, fn):
        out.append(f"| {label} | " + " | ".join(fn(stats[n]) for n in names) + " |")
    row("fault-free flights (flight-hours)", lambda s: f"{s['fault_free_flights']} ({s['flight_hours']:.1f} h)")
    row("false alarms (per hour; 95 % upper bound)",
        lambda s: f"{s['false_alarms']} ({_f(s['false_alarms_per_hour'])}; ≤ {_f(s['fa_upper_95_per_hour'])})")
    row(f"faulty flights (loss ≥ {MIN_LOSS:.0%})", lambda s: f"{s['faulty_flights']} ({s['faulty_flights_min_loss']})")
    row(f"detection, loss ≥ {MIN_LOSS:.0%}", lambda s: _f(s["detection_min_loss"], "{:.1%}"))
    row(f"correct isolation, loss ≥ {MIN_LOSS:.0%}", lambda s: _f(s["isolation_min_loss"], "{:.1%}"))
    row("detection delay median / 95th (s)", lambda s: f"{_f(s['delay_median_s'])} / {_f(s['delay_p95_s'])}")
    row("loss-estimate error median / 95th (points)",
        lambda s: f"{_f(s['est_err_median'] and 100 * s['est_err_median'], '{:.1f}')} / "
                  f"{_f(s['est_err_p95'] and 100 * s['est_err_p95'], '{:.1f}')}")
    row(f"smallest loss detected at 99 % (bin from; crashed within {OVER_S:g} s of onset aside)",
        lambda s: _f(s["smallest_loss_detected_99"], "{:.2f}"))
    row(f"faulty flights crashed within {OVER_S:g} s of onset",
        lambda s: str(sum(b["over"] for b in s["bins"])))
    row("detections before onset in faulty flights", lambda s: str(s["early_detections_in_faulty"]))
    row("test statistic: threshold / largest fault-free maximum",
        lambda s: f"{_f(s['tail'].get('threshold'), '{:.4g}')} / {_f(s['tail'].get('max_seen'), '{:.4g}')}")
    row("false alarms per hour the tail fit gives at the threshold",
        lambda s: _f(s["tail"].get("fa_per_hour_at_threshold"), "{:.2g}"))
    row("threshold for 1e-3 false alarms per hour (tail fit)",
        lambda s: _f(s["tail"].get("threshold_for_1e-3_per_hour"), "{:.4g}"))
    out += ["", "## By loss", "", "Detection / correct isolation / flights that completed (survival), per loss bin.", ""]
    out += ["| loss | " + " | ".join(f"`{n}`" for n in names) + " |", "|---|" + "---|" * len(names)]
    for k, b0 in enumerate(stats[names[0]]["bins"]):
        cells = []
        for n in names:
            b = stats[n]["bins"][k]
            cells.append("–" if not b["n"] else
                         f"{b['detection']:.0%} / {b['isolation']:.0%} / {b['survival']:.0%} (n {b['n']})")
        out.append(f"| {b0['lo']:.2f}-{b0['hi']:.2f} | " + " | ".join(cells) + " |")
    out += ["", "## Confusion (true motor × isolated)", ""]
    for n in names:
        out += [f"`{n}`:", "", "| true \\ isolated | 1 | 2 | 3 | 4 | none | several |", "|---|---|---|---|---|---|---|"]
        for m, r in enumerate(stats[n]["confusion"]):
            out.append(f"| {m + 1} | " + " | ".join(str(v) for v in r) + " |")
        out.append("")
    out += ["Figures: `roc.png` (detection against false alarms per hour as each detector's threshold "
            "moves), `detection_by_loss.png`, `delay_cdf.png`.", ""]
    return "\n".join(out)


def figures(stats: dict[str, dict], out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for n, s in stats.items():
        r = np.array(s["roc"])
        if len(r):
            ax.step(np.maximum(r[:, 1], 1e-3), r[:, 2], where="post", label=n)
    ax.set_xscale("log")
    ax.set_xlabel("false alarms per flight-hour (1e-3: none)")
    ax.set_ylabel(f"detection probability, loss ≥ {MIN_LOSS:.0%}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    paths.append(_save(fig, out / "roc.png"))
    fig, ax = plt.subplots(figsize=(6, 4))
    for n, s in stats.items():
        c = [(b["lo"] + b["hi"]) / 2 for b in s["bins"] if b["n"]]
        ax.plot(c, [b["detection"] for b in s["bins"] if b["n"]], "o-", label=f"{n} detection")
        ax.plot(c, [b["isolation"] for b in s["bins"] if b["n"]], "x--", label=f"{n} isolation")
    ax.set_xlabel("loss of effectiveness")
    ax.set_ylabel("probability")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    paths.append(_save(fig, out / "detection_by_loss.png"))
    fig, ax = plt.subplots(figsize=(6, 4))
    for n, s in stats.items():
        d = np.sort(s["delays_s"])
        if len(d):
            ax.step(d, np.arange(1, len(d) + 1) / len(d), where="post", label=n)
    ax.set_xlabel("detection delay (s)")
    ax.set_ylabel(f"fraction of detected faults, loss ≥ {MIN_LOSS:.0%}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    paths.append(_save(fig, out / "delay_cdf.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt
    plt.close(fig)
    return path


def report(out: Path, figures_too: bool = True) -> Path:
    """DIR/report.md, DIR/stats.json and the figures from DIR/results.jsonl."""
    import json
    from firmware_py.files import write_atomic
    from gcs_scripts.research.fdi_bench import read_results
    lines = read_results(Path(out) / RESULTS)
    if not lines:
        raise ValueError(f"{Path(out) / RESULTS}: no flights")
    settings = lines[0]["settings"]
    groups = by_detector(lines)
    stats = {n: detector_stats(g, threshold_of(n, settings["fdi"])) for n, g in groups.items()}
    wall = sum(r.get("wall_s", 0.0) for r in lines)
    if figures_too:
        figures(stats, Path(out))
    write_atomic(Path(out) / "stats.json", json.dumps({"settings": settings, "detectors": stats}, indent=1) + "\n")
    path = Path(out) / "report.md"
    write_atomic(path, markdown(stats, settings, wall))
    return path
