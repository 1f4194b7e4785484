"""`aftc fdi-bench`: Monte-Carlo benchmark of the fault detectors on the batch simulator, on
all cores or a Dask cluster, appending one JSON line per flight to DIR/results.jsonl; then
DIR/report.md, DIR/stats.json and figures. Run it again with the same options to resume.

    aftc fdi-bench --out out/fdi                                  # realistic, 1000 + 1000 flights, residual vs inversion
    aftc fdi-bench --profile harsh --out out/fdi-harsh
    aftc fdi-bench --detectors residual,inversion,polynomial --fault-free 200 --faulty 200 --out out/fdi3
    aftc fdi-bench --cluster tcp://10.0.0.5:8786 --out out/fdi
    aftc fdi-bench report out/fdi                                 # report.md + PNGs from the file alone

Profiles: ideal (the paper's world), realistic (6-DOF, sensors, airframe draw, moderate
turbulence, wind 0-5 m/s), harsh (twice the scatter, severe turbulence, wind 0-8 m/s).
"""
from __future__ import annotations

import argparse
import functools
import time
from pathlib import Path

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import positive, positive_int
from gcs_scripts.cli.campaign import _names, _print
from gcs_scripts.research.executors import add_executor_options, executor_from


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: an integer >= 0") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r}: an integer >= 0")
    return v


def add_parser(sub) -> None:
    p = sub.add_parser("fdi-bench", help="Monte-Carlo benchmark of the fault detectors (resumable)",
                       description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--profile", default="realistic", help="ideal, realistic or harsh (default realistic)")
    p.add_argument("--fault-free", type=_count, default=1000, metavar="N", help="fault-free flights (default 1000)")
    p.add_argument("--faulty", type=_count, default=1000, metavar="N",
                   help="faulty flights: random motor, loss 5-95 %%, onset (default 1000)")
    p.add_argument("--detectors", type=_names, default=("residual", "inversion"), metavar="LIST",
                   help="residual, inversion, polynomial (default residual,inversion)")
    p.add_argument("--trajectories", type=_names, default=("helix", "square", "hover"), metavar="LIST",
                   help="drawn per flight from these (default helix,square,hover)")
    p.add_argument("--duration", type=positive, default=100.0, metavar="S", help="flight time, default 100")
    p.add_argument("--seed", type=_count, default=0, help="the draws' seed (default 0)")
    p.add_argument("--out", metavar="DIR", help="results.jsonl, report.md, stats.json and figures go here")
    add_executor_options(p, "one per core")
    p.add_argument("--per-task", type=positive_int, default=32, metavar="N", help="flights per batch task (1-64)")
    p.set_defaults(func=run)
    rsub = p.add_subparsers(dest="action", metavar="report")
    r = rsub.add_parser("report", help="report.md, stats.json and figures from DIR/results.jsonl")
    r.add_argument("dir", metavar="DIR")
    r.set_defaults(func=run_report)


def run_report(args) -> int:
    from gcs_scripts.research.campaign import ResultsError
    from gcs_scripts.research.fdi_report import report
    try:
        path = report(Path(args.dir))
    except (OSError, ValueError, ResultsError) as e:
        raise UserError(str(e)) from None
    print(f"report: {path}")
    return 0


def run(args) -> int:
    from gcs_scripts.research import fdi_bench
    from gcs_scripts.research.campaign import RESULTS, ResultsError
    from gcs_scripts.research.fdi_report import report

    if not args.out:
        raise UserError("fdi-bench: --out DIR is required")
    try:
        bench = fdi_bench.Bench(profile=args.profile, fault_free=args.fault_free, faulty=args.faulty,
                                detectors=args.detectors, trajectories=args.trajectories,
                                duration_s=args.duration, seed=args.seed)
    except ValueError as e:
        raise UserError(str(e)) from None
    out = Path(args.out)
    try:
        with executor_from(args, local_by_default=True, preload=fdi_bench.PRELOAD) as executor:
            t0 = time.perf_counter()
            prog = fdi_bench.run_bench(bench, out, executor, per_task=args.per_task, progress=functools.partial(_print, label="fdi-bench"))
    except (ResultsError, ValueError) as e:
        raise UserError(str(e)) from None
    wall = time.perf_counter() - t0
    print(f"fdi-bench: {prog.ran} flights flown in {wall:.1f} s"
          + (f" ({prog.ran / wall:.2f} flights/s)" if prog.ran else "")
          + f", {prog.done}/{prog.total} in {out / RESULTS}", flush=True)
    print(f"report: {report(out)}")
    return 0

