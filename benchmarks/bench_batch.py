"""Batch simulator throughput: vehicle-steps per second and peak memory against batch size.

Each size runs in a fresh process (so its peak resident memory is its own): a mixed herd
flying the helix, each vehicle with its own loss of one motor (motor 1-4, 10-60 %) at 1 s,
500 Hz control, RK4 at 1 kHz, logged at LOG_HZ. Throughput is vehicles x periods / wall
time of simulate_batch (best of 3, kernels compiled beforehand); the figure plots it.

Then the same herd at N = 1000 in the command lines' default world (6-DOF rigid body,
realistic sensors, the autopilot's EKF; issue 13's target: >= 500 000 vehicle-steps/s):
20 s flights, each first settling on the ground until its estimator has converged (~5 s,
simulated with sensors and estimator but no controller). Its throughput counts the flight's
periods only over the whole wall time, settling included (conservative); the settling's
periods are reported beside it.

Run: make bench  (or .venv/bin/python benchmarks/bench_batch.py [--sizes 1,10,...] [--plot PNG])
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

SIZES = (1, 10, 100, 1000, 10000)
PERIODS = 2_000_000          # vehicle-periods per measurement, at least 1 s of flight each
LOG_HZ = (50.0, 250.0)       # a campaign's log rate and the offline runner's default


def _configs(n: int, duration: float, log_hz: float, sensed: bool = False):
    from sim_bridge.plant.faults import MotorFault
    from sim_bridge.plant.world import DEFAULT, PAPER
    from sim_bridge.runners.offline import SimConfig
    return [SimConfig(trajectory="helix", duration_s=duration, log_hz=log_hz, world=DEFAULT if sensed else PAPER,
                      faults=(MotorFault(1 + i % 4, 0.1 + 0.5 * (i % 6) / 5, 1.0),)) for i in range(n)]


def one(n: int, log_hz: float, threads: int | None, sensed: bool = False, duration: float | None = None) -> dict:
    """Measure size n in this process (the child's side)."""
    from firmware_py.core.jit import set_threads, threads as jit_threads
    from sim_bridge.runners.batch import simulate_batch
    if threads:
        set_threads(threads)
    simulate_batch(_configs(2, 0.1, log_hz, sensed))             # load the compiled kernels
    base_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    duration = duration or min(100.0, max(20.0 if sensed else 1.0, round(PERIODS / n / 500.0, 1)))
    cfgs = _configs(n, duration, log_hz, sensed)
    steps = n * int(round(duration * 500))
    best = float("inf")
    cpu = 0.0
    for _ in range(3 if n * duration <= 20000 else 1):
        c0, t0 = time.process_time(), time.perf_counter()
        recs = simulate_batch(cfgs)
        wall = time.perf_counter() - t0
        if wall < best:
            best, cpu = wall, time.process_time() - c0
        failed = [str(r.config.faults[0]) for r in recs if not r.completed]
        assert not failed, f"benchmark flights failed: {failed[:5]}"
        settle_steps = sum(int(round(float(r.t_takeoff[0]) * 500)) for r in recs)
        del recs
    peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"n": n, "log_hz": log_hz, "threads": min(n, jit_threads()), "duration_s": duration,
            "vehicle_steps_per_s": steps / best, "us_per_vehicle_step": best / steps * 1e6,
            "cpu_per_wall": cpu / best, "peak_rss_mib": peak_kib / 1024,
            "peak_over_base_mib": (peak_kib - base_kib) / 1024, "sensed": sensed,
            "settling_steps_per_vehicle": settle_steps / n}


def measure(n: int, log_hz: float, threads: int | None = None, sensed: bool = False,
            duration: float | None = None) -> dict:
    cmd = [sys.executable, __file__, "--child", str(n), "--log-hz", str(log_hz)]
    if duration:
        cmd += ["--duration", str(duration)]
    if threads:
        cmd += ["--threads", str(threads)]
    if sensed:
        cmd += ["--sensed"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    if out.returncode:
        raise SystemExit(f"size {n} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def plot(rows: list[dict], path: Path) -> None:
    from gcs_scripts.logs import figures
    fig, axes = figures.new_figure()
    ax = axes[0, 0]
    for key in sorted({(r["log_hz"], r["threads"]) for r in rows}):
        sel = [r for r in rows if (r["log_hz"], r["threads"]) == key]
        ax.plot([r["n"] for r in sel], [r["vehicle_steps_per_s"] / 1e6 for r in sel], "o-",
                label=f"log {key[0]:g} Hz, {key[1]} thread{'s' if key[1] > 1 else ''}")
    ax.axhline(1.0, color="k", lw=0.8, ls="--", label="target at N = 1000")
    ax.set_xscale("log")
    ax.set_xlabel("vehicles in the batch (N)")
    ax.set_ylabel("million vehicle-steps / s")
    ax.set_title("Batch simulator throughput")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    figures.save_figure(fig, path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default=",".join(map(str, SIZES)))
    ap.add_argument("--plot", default="docs/figures/batch_throughput.png")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--log-hz", type=float, default=LOG_HZ[0], help=argparse.SUPPRESS)
    ap.add_argument("--threads", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--sensed", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--sensed-only", action="store_true", help="only the default world's N = 1000 figure")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="flight time (default: 20 s on sensors, as many periods as the sizes need in the paper's world); "
                         "100 is aftc fdi-bench's")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(one(args.child, args.log_hz, args.threads, args.sensed, args.duration)))
        return 0
    if args.sensed_only:
        _sensed_row(args.duration)
        return 0
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    sizes = [int(s) for s in args.sizes.split(",")]
    rows = []
    for log_hz in LOG_HZ:
        for n in sizes:
            rows.append(measure(n, log_hz))
            r = rows[-1]
            print(f"N = {n:6d}, log {log_hz:5.0f} Hz, {r['threads']} threads: "
                  f"{r['vehicle_steps_per_s'] / 1e6:6.3f} M vehicle-steps/s "
                  f"({r['us_per_vehicle_step']:.2f} us each, cpu/wall {r['cpu_per_wall']:.2f}), "
                  f"peak RSS {r['peak_rss_mib']:.0f} MiB (+{r['peak_over_base_mib']:.0f} over the loaded process)",
                  flush=True)
    rows.append(measure(1000, LOG_HZ[0], threads=1))
    r = rows[-1]
    print(f"N =   1000, log {LOG_HZ[0]:5.0f} Hz, 1 thread: {r['vehicle_steps_per_s'] / 1e6:6.3f} M vehicle-steps/s "
          f"({r['us_per_vehicle_step']:.2f} us each)")
    _sensed_row()
    plot(rows, Path(args.plot))
    print(f"figure: {args.plot}")
    return 0


def _sensed_row(duration: float | None = None) -> None:
    r = measure(1000, LOG_HZ[0], sensed=True, duration=duration)
    print(f"N =   1000, log {LOG_HZ[0]:5.0f} Hz, 6-DOF + sensors + EKF + residual FDI, {r['threads']} threads: "
          f"{r['vehicle_steps_per_s'] / 1e6:6.3f} M flight vehicle-steps/s over the whole wall time "
          f"({r['us_per_vehicle_step']:.2f} us each; {r['duration_s']:g} s flights after "
          f"{r['settling_steps_per_vehicle'] / 500:.2f} s of settling on average, cpu/wall {r['cpu_per_wall']:.2f}), "
          f"peak RSS {r['peak_rss_mib']:.0f} MiB", flush=True)


if __name__ == "__main__":
    sys.exit(main())
