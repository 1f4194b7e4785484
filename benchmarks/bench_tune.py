"""ESA with the paper's settings, run to the end: wall time, flights, cost per flight (issue 5: <= 60 s).

Run: .venv/bin/python benchmarks/bench_tune.py [extra `aftc tune` options]. Runs the real
command (`aftc tune`, default options = the paper's Appendix C) in a subprocess after a
warm-up that loads the compiled kernels, and prints the figures for docs/tuning.md.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(extra: list[str]) -> None:
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "tuned.json"
        # Warm-up: numba loads (or, on a fresh clone, compiles) the step-response kernel.
        subprocess.run([sys.executable, "-m", "gcs_scripts.cli.main", "tune", "--out", str(Path(d) / "w.json"),
                        "--herbivores", "4", "--max-iter", "1", "--duration", "0.1"],
                       cwd=ROOT, check=True, capture_output=True)
        cmd = [sys.executable, "-m", "gcs_scripts.cli.main", "tune", "--out", str(out), *extra]
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        wall = time.perf_counter() - t0
        ckpt = json.loads(out.with_suffix(".ckpt.json").read_text())
        flights = ckpt["state"]["flights"] + 1          # + the last flight of the four bests
        iters = ckpt["state"]["iteration"]
        gains = json.loads(out.read_text())
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}, "
          f"load average before {load0:.2f}, after {os.getloadavg()[0]:.2f}")
    print(f"command: aftc tune --out FILE {' '.join(extra)}")
    print(f"wall time: {wall:.1f} s (whole command, Python start-up and kernel loading included)")
    print(f"flights evaluated: {flights} in {iters} iterations; {1e3 * wall / flights:.2f} ms per flight")
    print(f"result: c = {gains['c']}, k = {gains['k']}; {gains['note']}")
    print("budget (<= 60 s):", "met" if wall <= 60.0 else "NOT met")


if __name__ == "__main__":
    main(sys.argv[1:])
