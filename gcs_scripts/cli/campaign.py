"""`aftc campaign`: fly a grid of motor faults on the batch simulator, on all cores or a
Dask cluster, appending one JSON line per flight to DIR/results.jsonl; then DIR/summary.md
and figures. Run it again with the same options to resume an interrupted campaign.

    aftc campaign --out out/campaign                     # the paper's scenario, 960 flights, 6-DOF + sensors
    aftc campaign --plant paper --out out/paper          # the same in the paper's world (exact state)
    aftc campaign --uncertainty realistic --turbulence moderate --world-seeds 0:9 --out out/real
    aftc campaign --motors 1 --losses 0:0.9:0.1 --trajectories helix --duration 60 --out out/c1
    aftc campaign --noise 0.01,0.02,0.002,0.01 --noise-seeds 0:4 --out out/noisy
    aftc campaign --cluster tcp://10.0.0.5:8786 --out out/campaign
    aftc campaign report out/campaign                    # summary.md + PNGs from the file alone

A list is a,b,c or START:STOP:STEP (STOP included), e.g. --losses 0:0.95:0.05.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import number, positive, positive_int
from gcs_scripts.research.executors import add_executor_options, executor_from


def _values(text: str) -> tuple[float, ...]:
    """a,b,c or START:STOP[:STEP] (STOP included; values rounded to 1e-10 so 0:0.95:0.05
    gives 0.15, not 0.15000000000000002)."""
    if ":" not in text:
        vals = tuple(number(v) for v in text.split(",") if v.strip())
        if not vals:
            raise argparse.ArgumentTypeError(f"{text!r}: no values")
        return vals
    parts = [number(v) for v in text.split(":")]
    start, stop, step = parts if len(parts) == 3 else (*parts, 1.0) if len(parts) == 2 else (0, -1, 0)
    if step <= 0 or stop < start:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:STOP:STEP with STOP >= START, STEP > 0")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > 10000:
        raise argparse.ArgumentTypeError(f"{text!r}: {n} values, at most 10000")
    return tuple(round(start + i * step, 10) for i in range(n))


def _ints(text: str) -> tuple[int, ...]:
    vals = _values(text)
    if any(v != int(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: integers expected")
    return tuple(int(v) for v in vals)


def _names(text: str) -> tuple[str, ...]:
    vals = tuple(v.strip() for v in text.split(",") if v.strip())
    if not vals:
        raise argparse.ArgumentTypeError(f"{text!r}: no values")
    return vals


def _noise(text: str) -> tuple:
    vals = _values(text)
    if len(vals) != 4:
        raise argparse.ArgumentTypeError(f"{text!r}: four std values POS,VEL,ATT,RATE")
    return vals


def add_parser(sub) -> None:
    from sim_bridge.plant import world
    p = sub.add_parser("campaign", help="fly a grid of motor faults and report survival (resumable)",
                       description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_argument_group("grid")
    g.add_argument("--motors", type=_ints, default=(1, 2, 3, 4), metavar="LIST", help="default 1,2,3,4")
    g.add_argument("--losses", type=_values, default=None, metavar="LIST", help="loss 0-1, default 0:0.95:0.05")
    g.add_argument("--onsets", type=_values, default=(40.0,), metavar="LIST", help="fault time (s), default 40")
    g.add_argument("--trajectories", type=_names, default=("helix", "square"), metavar="LIST",
                   help="helix, square, hover; default helix,square")
    g.add_argument("--reconfig", type=_names, default=("none", "addition", "scaling"), metavar="LIST",
                   help="none, addition, scaling; default all three")
    g.add_argument("--noise", type=_noise, default=(0.0, 0.0, 0.0, 0.0), metavar="P,V,A,R",
                   help="sensor noise std: position (m), velocity (m/s), attitude (rad), rate (rad/s)")
    g.add_argument("--noise-seeds", type=_ints, default=(0,), metavar="LIST", help="default 0")
    g.add_argument("--duration", type=positive, default=100.0, metavar="S", help="flight time, default 100")
    g.add_argument("--gains", default="default", metavar="NAME|FILE")
    g.add_argument("--log-hz", type=positive, default=50.0, help="log rate, must divide 500 (default 50)")
    g.add_argument("--world-seeds", type=_ints, default=(0,), metavar="LIST",
                   help="offsets of the world's seeds, one airframe draw, gust history and sensor noise "
                        "each (default 0)")
    world.add_arguments(p)
    p.add_argument("--out", metavar="DIR", help="results.jsonl, summary.md and figures go here")
    add_executor_options(p, "one per core")
    p.add_argument("--per-task", type=positive_int, default=32, metavar="N",
                   help="flights per batch task (1-63, default 32), plus their fault-free twin")
    p.set_defaults(func=run)
    rsub = p.add_subparsers(dest="action", metavar="report")
    r = rsub.add_parser("report", help="summary.md and figures from DIR/results.jsonl")
    r.add_argument("dir", metavar="DIR")
    r.set_defaults(func=run_report)


def run_report(args) -> int:
    from gcs_scripts.research.campaign_report import report
    try:
        path = report(Path(args.dir))
    except (OSError, ValueError) as e:
        raise UserError(str(e)) from None
    print(f"report: {path}")
    return 0


def run(args) -> int:
    from gcs_scripts.research import campaign
    from sim_bridge.plant import world
    from gcs_scripts.research.campaign_report import report

    if not args.out:
        raise UserError("campaign: --out DIR is required")
    if not 1 <= args.per_task <= campaign.MAX_VEHICLES - 1:
        raise UserError(f"--per-task must be within 1..{campaign.MAX_VEHICLES - 1}")
    try:
        grid = campaign.Grid(motors=args.motors, losses=args.losses or campaign.DEFAULT_LOSSES,
                             onsets=args.onsets, trajectories=args.trajectories, reconfigs=args.reconfig,
                             noise_seeds=args.noise_seeds, duration_s=args.duration, noise=args.noise,
                             log_hz=args.log_hz, gains=args.gains, world=world.from_args(args),
                             world_seeds=args.world_seeds)
    except (ValueError, OSError) as e:
        raise UserError(str(e)) from None
    out = Path(args.out)
    try:
        with executor_from(args, local_by_default=True, preload=campaign.PRELOAD) as executor:
            t0 = time.perf_counter()
            prog = campaign.run_campaign(grid, out, executor, per_task=args.per_task, progress=_print)
    except campaign.ResultsError as e:
        raise UserError(str(e)) from None
    wall = time.perf_counter() - t0
    print(f"campaign: {prog.ran} flights flown in {wall:.1f} s"
          + (f" ({prog.ran / wall:.2f} flights/s)" if prog.ran else "")
          + f", {prog.done}/{prog.total} in {out / campaign.RESULTS}", flush=True)
    print(f"report: {report(out)}")
    return 0


def _print(prog, label: str = "campaign") -> None:
    """A run's progress line on stderr (rewritten in place on a terminal): campaigns and fdi-bench."""
    end = "\r" if sys.stderr.isatty() and prog.done < prog.total else "\n"
    print(prog.line(label), file=sys.stderr, end=end, flush=True)

