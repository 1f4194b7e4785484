"""`aftc`: the project's command line. Each sub-command has --help.

Errors a user can make (firmware_py.errors.UserError, raised by any sub-command) end
with one line on stderr and exit status 2, never a traceback. Also `python -m gcs_scripts`.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from firmware_py.core.config import FDI_METHODS
from firmware_py.errors import UserError      # also gcs_scripts.cli.main.UserError, as it was
from firmware_py.files import write_atomic
from gcs_scripts.cli.arg_types import number, positive


def _fault(text: str):
    from sim_bridge.plant.faults import MotorFault
    try:
        return MotorFault.parse(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_flight_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that flies the offline closed loop."""
    p.add_argument("--trajectory", choices=["helix", "square", "hover"], default="helix")
    p.add_argument("--duration", type=positive, default=100.0, metavar="S",
                   help="flight time in seconds (default 100)")
    p.add_argument("--fault", type=_fault, action="append", default=[], metavar="MOTOR:LOSS@T",
                   help="plant fault, e.g. 1:0.55@40 (loss 0-1 or 55%%; append :off or :stuck); repeatable")
    p.add_argument("--reconfig", choices=["none", "addition", "scaling"], default="addition")
    p.add_argument("--gains", default="default", metavar="NAME|FILE",
                   help="bundled gain set (default, table2, ...) or a JSON gains file")
    p.add_argument("--fdi", choices=list(FDI_METHODS), default="residual",
                   help="fault detector: the IMU residual detector (default; docs/fdi.md), inversion of "
                        "the observer's injection (the paper's world's), or the paper's polynomial")
    p.add_argument("--fdi-plugin", metavar="SPEC", default="",
                   help="a fault detector plug-in (MODULE:CLASS, FILE.py:CLASS or bundled:METHOD; docs/fdi.md) "
                        "in place of --fdi's, which runs beside it and takes over if it fails; at Python speed")
    p.add_argument("--paper-position-loop", action="store_true",
                   help="eq (37) as printed: PD without reference feed-forward")
    p.add_argument("--control-hz", type=positive, default=500.0)
    p.add_argument("--physics-substeps", type=int, default=2, help="RK4 steps per control period")
    p.add_argument("--motor-tau", type=number, default=0.0, metavar="S",
                   help="first-order motor time constant in the plant (0: ideal motors)")
    from sim_bridge.plant import world
    world.add_arguments(p)


def sim_config_from(args):
    from firmware_py.airframe import load_airframe
    from firmware_py.core.config import CoreConfig, load_gains
    from sim_bridge.plant import world
    from sim_bridge.runners.flight import SimConfig

    if args.motor_tau < 0:
        raise UserError("--motor-tau must be >= 0")
    if args.physics_substeps < 1:
        raise UserError("--physics-substeps must be >= 1")
    try:
        core = CoreConfig(gains=load_gains(args.gains), reconfig=args.reconfig,
                          fdi_method=args.fdi, feedforward=not args.paper_position_loop)
        cfg = SimConfig(trajectory=args.trajectory, duration_s=args.duration,
                         faults=tuple(args.fault), core=core,
                         airframe=load_airframe("pelican").with_(motor_tau_s=args.motor_tau),
                         control_hz=args.control_hz, physics_substeps=args.physics_substeps,
                         world=world.from_args(args), fdi_plugin=args.fdi_plugin)
        if args.fdi_plugin:
            from firmware_py.fdi_plugin import load_detector
            load_detector(args.fdi_plugin)                # a bad spec said now, not mid-flight
    except (ValueError, OSError, json.JSONDecodeError) as e:
        raise UserError(str(e)) from None
    return cfg


def cmd_simulate(args) -> int:
    cfg = sim_config_from(args)                  # checked before the simulator's imports
    from gcs_scripts.logs.metrics import clean_json, record_summary
    from sim_bridge.runners.offline import simulate

    rec = simulate(cfg)
    summary = clean_json(record_summary(rec))
    text = json.dumps(summary, indent=2)
    if args.json:
        write_atomic(Path(args.json), text + "\n")
    if args.csv:
        from gcs_scripts.logs.flight_csv import record_to_csv
        write_atomic(Path(args.csv), record_to_csv(rec))
    tr, fe = summary["tracking"], summary["fault_estimate"]
    print(f"{'completed' if summary['completed'] else 'FAILED: ' + summary['end_reason']}"
          f" | {summary['sim_time_s']:.1f} s flown in {summary['wall_time_s']:.2f} s"
          f" | rms pos err before/after fault {_f(tr['rms_pos_err_before_fault_m'])}/"
          f"{_f(tr['rms_pos_err_after_fault_m'])} m | detected at {_f(fe['detected_at_s'])} s,"
          f" motor {fe['isolated_motor']}, loss {fe['final_loss']}")
    if est := summary.get("estimate_error"):
        print(f"world: {cfg.world.plant} plant, {cfg.world.sensors} sensors, take-off at plant time "
              f"{summary['world']['takeoff_plant_time_s']:.2f} s | estimate vs truth, rms: attitude "
              f"{_f(est.get('attitude_deg'))} deg, horizontal velocity {_f(est.get('velocity_horizontal_mps'))} m/s, "
              f"horizontal position {_f(est.get('position_horizontal_m'))} m")
    if not args.json:
        print(text)
    return 0 if summary["completed"] else 1


def _f(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def cmd_reproduce(args) -> int:
    from gcs_scripts.research.reproduce import reproduce
    reproduce(Path(args.out), sweep=args.sweep, quick=args.quick)
    return 0


def cmd_calibrate(args) -> int:
    from gcs_scripts.research.calibrate import calibrate
    path = calibrate(out=Path(args.out) if args.out else None, losses_step=args.step)
    print(f"calibration written to {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="aftc", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("simulate", help="fly plant and controller in one process, faster than real time",
                       description="Offline closed loop (no network). Writes a JSON summary and a CSV of the flight.")
    add_flight_options(p)
    p.add_argument("--json", metavar="PATH", help="write the JSON summary here (else printed)")
    p.add_argument("--csv", metavar="PATH", help="write the time series of the flight here")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("reproduce", help="the paper's scenarios, figures and report",
                       description="Runs passive/addition/scaling on helix and square, writes PNGs and a markdown report.")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--no-sweep", dest="sweep", action="store_false", help="skip the loss sweep 0-90 %% per mode")
    p.add_argument("--quick", action="store_true", help="only the six paper scenarios and their figures")
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("calibrate", help="fit the paper's polynomial map from observer injection to loss",
                       description="Flies hover with known injected faults per motor and fits loss = p(v_eq).")
    p.add_argument("--out", metavar="PATH", help="where to write the calibration JSON (default: the bundled file)")
    p.add_argument("--step", type=positive, default=0.05, help="loss step of the calibration grid")
    p.set_defaults(func=cmd_calibrate)

    from gcs_scripts.cli import campaign as cmd_campaign
    from gcs_scripts.cli import fault as cmd_fault
    from gcs_scripts.cli import fdi_bench as cmd_fdi_bench
    from gcs_scripts.cli import fly as cmd_fly
    from gcs_scripts.cli import mission as cmd_mission
    from gcs_scripts.cli import plot as cmd_plot
    from gcs_scripts.cli import sitl as cmd_sitl
    from gcs_scripts.cli import tune as cmd_tune
    cmd_tune.add_parser(sub)
    cmd_campaign.add_parser(sub)
    cmd_fdi_bench.add_parser(sub)
    cmd_mission.add_parser(sub)
    cmd_fly.add_parser(sub)
    cmd_fault.add_parser(sub)
    cmd_sitl.add_parser(sub)
    cmd_plot.add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except UserError as e:
        print(f"aftc: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("aftc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
