"""Start-up: how long a command takes to its first control period, and in all.

Each process runs with AFTC_MARK_FIRST_PERIOD=1 and writes ``AFTC_FIRST_PERIOD <what> <s>``
to stderr at its first period (firmware_py/first_period.py: seconds since the process was
created, so the interpreter's start, every import and the compiled kernels' loading count):

1. `aftc simulate --trajectory helix --duration 100 --fault 1:0.55@40` (the flight and its
   fault-free twin), in the default world (6-DOF, sensors) and in the paper's: the first
   period (after the first stretch of flight, `simulate_batch`'s first progress call) and
   the whole command, timed by this process.
2. aftc-sim and aftc-autopilot started together in lockstep, as `aftc sitl` starts them:
   each one's first period (the plant's first state sent, the autopilot's first state
   handled).

Median and range of --runs runs (default 5), warm kernel and bytecode caches (a first,
uncounted run writes them); the machine noted.

    python benchmarks/bench_startup.py [--runs 5] [--json out/bench_startup.json]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from gcs_scripts.sitl.processes import start_vehicle  # noqa: E402
from sitl import free_ports  # noqa: E402

MARK = re.compile(r"AFTC_FIRST_PERIOD (\w+) ([0-9.]+|nan)")
SIMULATE = ["simulate", "--trajectory", "helix", "--duration", "100", "--fault", "1:0.55@40"]
WORLDS = {"default (6-DOF, sensors)": (), "paper (exact state)": ("--plant", "paper")}


def _env() -> dict:
    """The children's environment: the marker on, and Python's bytecode cache as a user has
    it (this sandbox sets PYTHONDONTWRITEBYTECODE=1, which recompiles every module at each
    start: ~0.9 s more here, the generated MAVLink dialect alone 0.4 s)."""
    env = {**os.environ, "AFTC_MARK_FIRST_PERIOD": "1"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def _marks(text: str) -> dict[str, float]:
    return {m[1]: float(m[2]) for m in MARK.finditer(text)}


def simulate_once(world: tuple[str, ...], tmp: Path) -> dict:
    cmd = [str(ROOT / ".venv" / "bin" / "aftc"), *SIMULATE, *world, "--json", str(tmp / "s.json")]
    t0 = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True, env=_env(), cwd=ROOT, timeout=300)
    wall = time.monotonic() - t0
    if done.returncode != 0:
        raise RuntimeError(f"aftc simulate failed: {done.stderr[-500:]}")
    flight = json.loads((tmp / "s.json").read_text())["wall_time_s"]
    return {"first_period_s": _marks(done.stderr).get("simulate", float("nan")), "whole_s": wall,
            "flight_wall_s": flight}


def processes_once(tmp: Path, world: tuple[str, ...]) -> dict:
    """Both processes started at once; their first periods from their logs (bounded 120 s)."""
    p = dict(zip(("gcs", "gcs_bind", "api", "api_bind", "hil"), free_ports(5)))
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(_env())                          # inherited by the two processes
    try:
        v = start_vehicle(0, data_dir=tmp / "ap", port_map=p, sim_args=world, cwd=ROOT)
    finally:
        os.environ.clear()
        os.environ.update(saved)
    try:
        deadline, marks = time.monotonic() + 120.0, {}
        while time.monotonic() < deadline and not {"plant", "autopilot"} <= marks.keys():
            time.sleep(0.05)
            for proc in (v.autopilot, v.sim):
                marks.update(_marks(Path(proc.log_path).read_text(errors="replace")))
    finally:
        v.stop()
    return {"plant_first_period_s": marks.get("plant", float("nan")),
            "autopilot_first_period_s": marks.get("autopilot", float("nan"))}


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "min": min(values), "max": max(values), "runs": values}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_startup.json"))
    args = ap.parse_args(argv)
    out = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "load_avg_before": os.getloadavg()}}
    with tempfile.TemporaryDirectory() as tmp:
        simulate_once((), Path(tmp))                   # writes the bytecode caches; not counted
        for name, world in WORLDS.items():
            runs = [simulate_once(world, Path(tmp)) for _ in range(args.runs)]
            out[f"simulate, {name}"] = {k: _stats([r[k] for r in runs]) for k in runs[0]}
            s = out[f"simulate, {name}"]
            print(f"aftc simulate, {name}: first period {s['first_period_s']['median']:.2f} s, whole command "
                  f"{s['whole_s']['median']:.2f} s (flight {s['flight_wall_s']['median']:.2f} s), "
                  f"median of {args.runs}")
        for name, world in (("default (6-DOF, sensors)", ("--plant", "6dof")), ("paper", ("--plant", "paper"))):
            runs = [processes_once(Path(tmp) / f"p{k}{len(world)}{name[0]}", world) for k in range(args.runs)]
            out[f"processes, {name}"] = {k: _stats([r[k] for r in runs]) for k in runs[0]}
            s = out[f"processes, {name}"]
            print(f"aftc-sim + aftc-autopilot, {name}: plant's first period {s['plant_first_period_s']['median']:.2f} s, "
                  f"autopilot's {s['autopilot_first_period_s']['median']:.2f} s, median of {args.runs}")
    out["load_avg_after"] = os.getloadavg()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
