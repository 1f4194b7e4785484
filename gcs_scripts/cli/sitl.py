"""`aftc sitl`: start the plant and the autopilot, fly a mission with faults, report.

    aftc sitl --mission helix --fault 1:0.55@40 --lockstep --out out/sitl
    aftc sitl --mission square --instances 3 --fault 0=1:0.55@40 --fault 1=2:0.3@30 ...
    aftc sitl --speedup 1 --no-script          # the two processes, for QGroundControl / MAVProxy
    aftc sitl --speedup 1 --rt --no-script     # the same, each on a CPU of its own, SCHED_FIFO

Writes, per vehicle, DIR/vehicleN/: flight.tlog (mavlogdump.py and MAVExplorer read it),
summary.json (the keys of `aftc simulate`), the figures, processes.log; and DIR/report.md.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import threading
import time
from pathlib import Path

from firmware_py.errors import UserError
from firmware_py.files import write_atomic
from firmware_py.mavlink import ports
from firmware_py.realtime import usable_cpus


def _fault_arg(text: str):
    from sim_bridge.plant.faults import MotorFault
    instance, sep, spec = text.partition("=")
    try:
        f = MotorFault.parse(spec if sep else text)
        return (int(instance) if sep else None, f)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_parser(sub) -> None:
    p = sub.add_parser("sitl", help="fly a scenario across the three processes",
                       description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--mission", default="helix", metavar="helix|square|FILE",
                   help="the paper's helix or square, or a WPL / .plan file (default helix)")
    p.add_argument("--fault", type=_fault_arg, action="append", default=[], metavar="[I=]M:L@T",
                   help="plant fault, e.g. 1:0.55@40 (all vehicles) or 1=2:0.3@30 (instance 1 only)")
    p.add_argument("--reconfig", choices=["none", "addition", "scaling"], default="addition")
    p.add_argument("--fdi-plugin", metavar="SPEC", default="",
                   help="a fault detector plug-in for every autopilot (MODULE:CLASS, FILE.py:CLASS or "
                        "bundled:METHOD; docs/fdi.md); the bundled one runs beside it and takes over if it fails")
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", help="as fast as the CPUs allow (default)")
    clock.add_argument("--speedup", type=float, default=None, metavar="X", help="real time times X")
    p.add_argument("--rt", action="store_true",
                   help="real time: each process on a CPU of its own under SCHED_FIFO, as PX4 "
                        "and ArduPilot run on Linux (the processes' --cpu and --rt-priority; the "
                        "autopilot's --poll-clock)")
    p.add_argument("--instances", type=int, default=1, help="vehicles at once (default 1)")
    p.add_argument("--first-instance", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="autopilot parameter for every vehicle (docs/parameters.md); repeatable")
    p.add_argument("--max-time", type=float, default=600.0, metavar="S",
                   help="stop after this much simulated time (default 600)")
    p.add_argument("--out", default="out/sitl", metavar="DIR")
    p.add_argument("--no-script", action="store_true",
                   help="start the processes and wait (Ctrl-C ends), for a GCS to fly them")
    from sim_bridge.plant import world
    world.add_arguments(p)
    p.set_defaults(func=run)


def _mission(name: str):
    from gcs_scripts.link import missions
    if name == "helix":
        return missions.helix_mission(), (20.0, 10.0, 0.0, 0.0), (("MIS_STEPS", 0),)
    if name == "square":
        return missions.square_mission(), None, (("MIS_STEPS", 1),)
    from gcs_scripts.link.mission_files import MissionFileError, read_items
    try:
        items = read_items(Path(name))
    except (OSError, MissionFileError) as err:
        raise UserError(str(err)) from None
    if not items:
        raise UserError(f"{name}: the mission has no items")
    return items, None, ()


def run(args) -> int:
    started = time.monotonic()
    if not 1 <= args.instances <= 16:
        raise UserError("--instances must be within 1..16")
    if not 0 <= args.first_instance <= ports.MAX_INSTANCE - args.instances:
        raise UserError("--first-instance out of range")
    clash = ports.GCS_PORT - ports.API_PORT              # the instance whose API port is 14550
    if args.first_instance <= clash < args.first_instance + args.instances:
        raise UserError(f"--instances {args.instances}: vehicle {ports.sysid_of(clash)}'s API link would be "
                        f"UDP {ports.GCS_PORT}, the ground stations' port (API ports are "
                        f"{ports.API_PORT}+N, as PX4's): at most {clash - args.first_instance} vehicles")
    lockstep = args.speedup is None
    speedup = 1.0 if lockstep else args.speedup
    if not (math.isfinite(speedup) and 0.01 <= speedup <= 100):
        raise UserError("--speedup must be within [0.01, 100]")
    if args.rt and lockstep:
        raise UserError("--rt is for real time (--speedup X): a lockstep pair polls each other")
    if args.rt and 2 * args.instances > (n_cpus := len(usable_cpus())):
        sys.stderr.write(f"aftc sitl: --rt: {2 * args.instances} processes on "
                         f"{n_cpus} CPUs must share them; expect more overruns\n")
    if not (math.isfinite(args.max_time) and args.max_time > 0):
        raise UserError("--max-time must be > 0")
    for f in args.fault:
        if f[0] is not None and not 0 <= f[0] < args.instances:
            raise UserError(f"--fault {f[0]}=...: there are instances 0..{args.instances - 1}")
    params = []
    for text in args.param:
        name, sep, value = text.partition("=")
        if not sep:
            raise UserError(f"--param {text!r}: expected NAME=VALUE")
        params.append((name.strip(), value.strip()))
    params.append(("RECONF_MODE", args.reconfig))
    from sim_bridge.plant import world
    try:
        the_world = world.from_args(args)
    except ValueError as err:
        raise UserError(str(err)) from None
    if args.fdi_plugin:
        from firmware_py.fdi_plugin import absolute_spec, load_detector
        try:
            load_detector(args.fdi_plugin)                  # a bad spec said here, not by a dead autopilot
        except ValueError as err:
            raise UserError(f"--fdi-plugin: {err}") from None
        args.fdi_plugin = absolute_spec(args.fdi_plugin)   # the autopilots run elsewhere
    out = Path(args.out)
    if args.no_script:
        return _interactive(args, lockstep, speedup, params, out, the_world)
    items, start, mission_params = _mission(args.mission)
    from gcs_scripts.sitl.run import Scenario, run_scenario      # after the checks: a mistake costs no import
    faults = tuple(tuple(f for i, f in args.fault if i is None or i == k) for k in range(args.instances))
    sc = Scenario(mission=items, mission_name=args.mission, start=start, faults=faults,
                  params=tuple(mission_params) + tuple(params), lockstep=lockstep, speedup=speedup,
                  realtime_scheduling=args.rt, instances=args.instances, first_instance=args.first_instance,
                  max_sim_s=args.max_time, world=the_world, fdi_plugin=args.fdi_plugin)
    t0 = time.monotonic()
    with _sigterm_interrupts():
        results = run_scenario(sc, out)
    flown = time.monotonic()
    report = write_outputs(sc, results, out, flown - t0)
    for r in results:
        status = "ok" if r.ok else "FAILED"
        print(f"vehicle {ports.sysid_of(r.instance)}: {status} ({r.reason}), "
              f"{r.sim_time_s:.1f} s simulated in {r.wall_s:.1f} s")
    print(f"report: {report}")
    print(_time_budget(started, flown, time.monotonic(), max((r.wall_s for r in results), default=0.0)))
    return 0 if all(r.ok for r in results) else 1


def _time_budget(started: float, flown: float, done: float, flight_s: float) -> str:
    """Where the command's wall time went: the flight (arming to its end, the longest
    vehicle's), the rest of the scenario (imports, processes up, mission upload, the
    estimator settling on the ground, processes stopped), the report and figures."""
    return (f"time: {done - started:.1f} s in all: flight {flight_s:.1f} s, start-up and shut-down "
            f"{flown - started - flight_s:.1f} s, report {done - flown:.1f} s")


@contextlib.contextmanager
def _sigterm_interrupts():
    """SIGTERM (kill, a CI runner, systemd) ends the run as Ctrl-C does: through the
    `finally` that stops the vehicles' processes, not by the default action, which would
    leave aftc-sim and aftc-autopilot running on their own."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def write_outputs(sc, results, out: Path, wall_s: float) -> Path:
    """summary.json and figures per vehicle from its log alone, and the report."""
    from gcs_scripts.cli.plot import plot_log_flight
    from gcs_scripts.logs.series import flight_summary, read_flight
    from gcs_scripts.logs.metrics import clean_json

    lines = [f"# SITL run: {sc.mission_name}", "",
             f"{'lockstep' if sc.lockstep else f'real time x{sc.speedup:g}'}, {sc.instances} vehicle(s), "
             f"{wall_s:.1f} s wall in all.", "",
             f"World: {_world_line(sc.world)}.", ""]
    for r in results:
        sysid = ports.sysid_of(r.instance)
        vdir = out / f"vehicle{sysid}"
        faults = sc.faults[r.instance - sc.first_instance] if sc.faults else ()
        lines.append(f"## Vehicle {sysid}: {'completed' if r.ok else 'FAILED'} ({r.reason})")
        lines.append("")
        lines.append(f"Faults: {', '.join(str(f) for f in faults) or 'none'}. Log: `{vdir.name}/flight.tlog`.")
        if r.tlog is None or not r.tlog.exists() or r.tlog.stat().st_size == 0:
            lines += ["", "No telemetry recorded.", ""]
            continue
        try:
            flight = read_flight(r.tlog, sysid=sysid)
            summary = flight_summary(flight)
            pngs = plot_log_flight(flight, vdir, "flight")
        except ValueError as err:
            lines += ["", f"Log could not be analysed: {err}", ""]
            continue
        summary["scenario"] = _scenario(sc, faults, summary["sim_time_s"])
        summary["world"] = sc.world.summary()
        write_atomic(vdir / "summary.json", json.dumps(clean_json(summary), indent=1) + "\n")
        tr, fe = summary.get("tracking", {}), summary.get("fault_estimate", {})
        lines += ["", "| figure | value |", "|---|---|"]
        for label, value in (("simulated time (s)", summary.get("sim_time_s")),
                             ("RMS position error before the fault (m)", tr.get("rms_pos_err_before_fault_m")),
                             ("RMS position error after the fault (m)", tr.get("rms_pos_err_after_fault_m")),
                             ("fault detected at (s)", fe.get("detected_at_s")),
                             ("isolated motor", fe.get("isolated_motor")),
                             ("estimated loss at the end", fe.get("final_loss"))):
            lines.append(f"| {label} | {_fmt(value)} |")
        lines += [""] + [f"![{p.stem}]({vdir.name}/{p.name})" for p in pngs] + [""]
        if r.texts:
            lines += ["Messages:", ""] + [f"- {t:.2f} s: {text}" for t, text in r.texts[:20]] + [""]
    report = out / "report.md"
    write_atomic(report, "\n".join(lines) + "\n")
    return report


def _scenario(sc, faults, sim_time_s: float) -> dict:
    """The `scenario` block of `aftc simulate`'s JSON (same keys) for a SITL vehicle: the
    core's settings as the autopilot derives them from the parameters it was given."""
    from argparse import Namespace

    from firmware_py.mavlink.params import ParamTable
    from firmware_py.params.binding import core_config_from
    from firmware_py.params.cli import params_from_args
    from firmware_py.params.declarations import PARAMS

    table = ParamTable(PARAMS)
    defaults = table.values()
    params_from_args(Namespace(param=[f"{n}={v}" for n, v in sc.params], params_file=None), table)
    values = table.values()
    core = core_config_from(values)
    smc_default = all(values[k] == defaults[k] for k in values if k.startswith("SMC_"))
    return {"trajectory": sc.mission_name, "duration_s": sim_time_s, "faults": [str(f) for f in faults],
            "reconfig": core.reconfig, "gains": "default" if smc_default else "params",
            "fdi_method": core.fdi_method, "feedforward": core.feedforward,
            "control_hz": float(values["LOOP_RATE"]),
            "physics_hz": PLANT_PHYSICS_HZ}


# aftc-sim as aftc sitl starts it (no --rate): 500 Hz, 2 RK4 substeps per period.
PLANT_PHYSICS_HZ = 1000.0


def _world_line(w) -> str:
    wind = "no wind" if not w.windy else (f"wind {w.wind.speed_mps:g} m/s from {w.wind.from_deg:g} deg, "
                                          f"turbulence {w.wind.turbulence}, {len(w.wind.gusts)} gust(s)")
    return (f"{w.plant} plant, {w.sensors} sensors, uncertainty {w.uncertainty_text}, {wind}; seeds "
            f"{w.uncertainty_seed}/{w.wind_seed}/{w.sensor_seed} (airframe/wind/sensors)")


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, list):
        return ", ".join(_fmt(x) for x in v)
    return str(v)


def _interactive(args, lockstep: bool, speedup: float, params, out: Path, the_world) -> int:
    from gcs_scripts.sitl.processes import default_ports, early_failure, realtime_args, start_vehicle

    faults = [(i, f) for i, f in args.fault]
    vehicles = []
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    try:
        for k in range(args.instances):
            inst = args.first_instance + k
            sim_args = [a for i, f in faults if i is None or i == k for a in ("--fault", str(f))]
            sim_args += [*the_world.to_args(), "--world-vehicle", str(k)]
            ap_args = [a for name, value in params for a in ("--param", f"{name}={value}")]
            ap_args += ["--fdi-plugin", args.fdi_plugin] if args.fdi_plugin else []
            if args.rt:
                rt_ap, rt_sim = realtime_args(k)
                ap_args, sim_args = ap_args + rt_ap, sim_args + rt_sim
            vehicles.append(start_vehicle(inst, data_dir=out / f"vehicle{ports.sysid_of(inst)}" / "autopilot-data",
                                          lockstep=lockstep, speedup=speedup, port_map=default_ports(inst),
                                          autopilot_args=ap_args, sim_args=sim_args))
        print(f"{len(vehicles)} vehicle(s) up, {'lockstep' if lockstep else f'real time x{speedup:g}'}; "
              f"ground stations: UDP 127.0.0.1:{ports.GCS_PORT} (sysids "
              f"{', '.join(str(v.sysid) for v in vehicles)}). Ctrl-C stops.", flush=True)
        while not stop:
            for v in vehicles:
                if (why := early_failure(v)) is not None:
                    print(why)
                    return 1
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        for v in vehicles:
            v.stop()
    return 0
