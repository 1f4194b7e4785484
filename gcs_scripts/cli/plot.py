"""`aftc plot LOG --out DIR`: the paper's figures and the summary of a flight, from its
telemetry log (.tlog) alone.

    aftc plot out/sitl/vehicle1/flight.tlog --out out/plot
    aftc plot mavproxy.tlog --out out/plot --sysid 2

Writes DIR/PREFIX_*.png (figures.plot_flight: path, attitude, height, controls, rotor
speeds, fault estimate) and DIR/summary.json (the keys of `aftc simulate`). A figure
whose signals the log does not hold (a log recorded without the aftc dialect has no
controls; without estimates, no fault estimate) is not written.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import sysid as _sysid

# Figure name suffix -> the FlightSeries fields of which at least one must hold data.
_NEEDS = {"controls": ("controls",), "rotors": ("rotor_speeds",),
          "fault_estimate": ("loss_est", "loss_true")}


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("plot", help="figures and summary of a flight from its telemetry log",
                       description=__doc__.split("\n\n")[0],
                       epilog=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", metavar="LOG", help="MAVLink telemetry log (.tlog)")
    p.add_argument("--out", required=True, metavar="DIR", help="where to write the figures and summary.json")
    p.add_argument("--sysid", type=_sysid, default=None, metavar="N",
                   help="vehicle's system id (default: the first vehicle heard in the log)")
    p.add_argument("--prefix", default="flight", help="figure file name prefix (default flight)")
    p.set_defaults(func=run)
    return p


def _check_log(path: Path) -> None:
    from gcs_scripts.logs.tlog import is_tlog

    if not path.exists():
        raise UserError(f"{path}: no such file")
    if path.is_dir():
        raise UserError(f"{path}: is a directory, not a MAVLink telemetry log")
    try:
        with path.open("rb") as f:
            f.read(1)
    except OSError as e:
        raise UserError(f"{path}: cannot read: {e.strerror or e}") from None
    if not is_tlog(path):
        raise UserError(f"{path}: not a MAVLink telemetry log")


def plot_log_flight(flight, out_dir, prefix: str = "flight") -> list[Path]:
    """figures.plot_flight for a LogFlight, keeping only the figures whose data the log held.

    plot_flight has no notion of an absent signal, so it draws every figure and those
    left empty (all NaN) are removed; a stale file of the same name goes with them.
    """
    import numpy as np

    from gcs_scripts.logs import figures

    s = flight.series
    written = figures.plot_flight(s, out_dir, prefix)
    kept = []
    for path in written:
        needs = _NEEDS.get(path.stem.removeprefix(f"{prefix}_"))
        if needs and not any(getattr(s, name) is not None and np.isfinite(getattr(s, name)).any()
                             for name in needs):
            path.unlink(missing_ok=True)
            continue
        kept.append(path)
    return kept


def run(args) -> int:
    from firmware_py.files import write_atomic
    from gcs_scripts.logs.series import LogError, flight_summary, read_flight
    from gcs_scripts.logs.metrics import clean_json

    log = Path(args.log)
    _check_log(log)
    try:
        flight = read_flight(log, args.sysid)
    except LogError as e:
        raise UserError(f"{log}: {e}") from None
    except OSError as e:
        raise UserError(f"{log}: cannot read: {e.strerror or e}") from None
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"--out {out}: {e.strerror or e}") from None
    if not os.access(out, os.W_OK):
        raise UserError(f"--out {out}: not writable")
    summary = clean_json(flight_summary(flight))
    pngs = plot_log_flight(flight, out, args.prefix)
    write_atomic(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    fe = summary["fault_estimate"]
    tr = summary["tracking"]
    missing = sorted({"controls", "rotor_speeds", "loss_est", "loss_true", "pos_ref", "att_ref"}
                     - set(flight.sources))
    print(f"system {flight.sysid}: {summary['sim_time_s']:.1f} s of flight, "
          f"{'completed' if summary['completed'] else 'FAILED: ' + summary['end_reason']}"
          f" | rms pos err before/after fault {_f(tr['rms_pos_err_before_fault_m'])}/"
          f"{_f(tr['rms_pos_err_after_fault_m'])} m | detected at {_f(fe['detected_at_s'])} s,"
          f" motor {fe['isolated_motor']}"
          + (f" | not in the log: {', '.join(missing)}" if missing else ""))
    print(f"wrote {len(pngs)} figures and summary.json to {out}")
    return 0


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"
