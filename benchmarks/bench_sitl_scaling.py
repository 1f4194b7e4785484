"""How SITL costs grow with vehicles: `aftc sitl --instances N` in lockstep for N = 1, 2, 4, 8.

Each run flies the paper's helix mission (55 % loss of motor 1 at 40 s) on every vehicle,
each vehicle its own autopilot and plant process, all streaming to the one ground-station
script that records them. Reported per N: each vehicle's real-time factor (simulated time
over its wall time) and the aggregate (vehicle-seconds simulated per wall second).

Run: make bench  (or .venv/bin/python benchmarks/bench_sitl_scaling.py [--instances 1,2,4,8])
"""
from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LINE = re.compile(r"vehicle (\d+): (ok|FAILED) .*?, ([\d.]+) s simulated in ([\d.]+) s")


def run(n: int, out: Path) -> dict:
    aftc = str(Path(sys.executable).with_name("aftc"))
    t0 = time.perf_counter()
    proc = subprocess.run([aftc, "sitl", "--mission", "helix", "--fault", "1:0.55@40", "--lockstep",
                           "--instances", str(n), "--out", str(out)],
                          capture_output=True, text=True, timeout=1800)
    wall = time.perf_counter() - t0
    rows = [(int(v), ok == "ok", float(sim), float(w)) for v, ok, sim, w in LINE.findall(proc.stdout)]
    if proc.returncode or len(rows) != n:
        raise SystemExit(f"--instances {n} failed (exit {proc.returncode}):\n{proc.stdout[-1500:]}\n{proc.stderr[-1500:]}")
    rtf = [sim / w for _, _, sim, w in rows]
    return {"n": n, "rtf": rtf, "aggregate": sum(sim for _, _, sim, _ in rows) / max(w for *_, w in rows),
            "wall_s": wall}


def plot(results: list[dict], path: Path) -> None:
    from gcs_scripts.logs import figures
    fig, axes = figures.new_figure()
    ax = axes[0, 0]
    ns = [r["n"] for r in results]
    ax.plot(ns, [min(r["rtf"]) for r in results], "o-", label="slowest vehicle")
    ax.plot(ns, [sum(r["rtf"]) / len(r["rtf"]) for r in results], "s--", label="mean per vehicle")
    ax.plot(ns, [r["aggregate"] for r in results], "^-", label="aggregate (vehicle-s per wall s)")
    ax.axhline(1.0, color="k", lw=0.8, ls=":", label="real time")
    ax.set_xscale("log", base=2)
    ax.set_xticks(ns, [str(n) for n in ns])
    ax.set_xlabel("SITL instances at once (autopilot + plant each)")
    ax.set_ylabel("real-time factor")
    ax.set_title(f"Lockstep SITL on {os.cpu_count()} cores: 100 s helix per vehicle")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    figures.save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--instances", default="1,2,4,8")
    ap.add_argument("--plot", default="docs/figures/sitl_scaling.png")
    args = ap.parse_args(argv)
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (int(s) for s in args.instances.split(",")):
            r = run(n, Path(tmp) / f"n{n}")
            results.append(r)
            print(f"{n} instance(s): real-time factor per vehicle "
                  f"{', '.join(f'{v:.1f}' for v in r['rtf'])}x; aggregate {r['aggregate']:.1f} vehicle-s per s; "
                  f"command wall {r['wall_s']:.1f} s", flush=True)
    plot(results, Path(args.plot))
    print(f"figure: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
