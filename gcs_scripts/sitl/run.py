"""`aftc sitl`: a whole scenario across the three processes, with one command.

For each vehicle (instance N): start aftc-sim and aftc-autopilot, talk to the
autopilot on its API link (127.0.0.1:14540+N, PX4's port for scripts, so a ground
station on 14550 can watch), record everything it sends into a .tlog, ask for the
streams the figures need, upload the mission, schedule the faults through the
fault command, start the mission, wait until the vehicle says it is armable (SYS_STATUS
PREARM_CHECK), arm, follow it to its end, stop the processes,
then write the summary, the figures and a short report from the log alone.

Faults: in lockstep the plant's clock stands still until arming, so a fault is sent
before arming with its absolute onset (the run is exactly repeatable); in real time
it is sent right after arming with its onset as a delay.
"""
from __future__ import annotations

import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_py.files import write_atomic
from firmware_py.mavlink import ports
from firmware_py.mavlink.dialect import aftc
from gcs_scripts.link.command_client import run_command
from gcs_scripts.link.connection import connect
from sim_bridge.plant.world import PAPER, World
from gcs_scripts.sitl.processes import VehicleProcesses, default_ports, early_failure, realtime_args, start_vehicle

HEARD_TIMEOUT_S = 30.0
ARMABLE_TIMEOUT_S = 60.0      # wall s for the pre-arm checks to pass (the estimator to converge)
PROGRESS_LINE_S = 2.0         # without a terminal, a progress line this often (wall s)
KIND_CODE = {"loe": aftc.AFTC_FAULT_TYPE_LOE, "off": aftc.AFTC_FAULT_TYPE_OFF,
             "stuck": aftc.AFTC_FAULT_TYPE_STUCK}


class ScenarioError(Exception):
    """A run that could not be carried out (one line for the user)."""


@dataclass(frozen=True)
class Scenario:
    mission: tuple                       # MissionItems
    mission_name: str
    start: tuple | None = None           # plant pose (x, y, z, psi), paper frame
    faults: tuple = ()                   # per instance: tuple of MotorFault
    params: tuple = ()                   # (("NAME", value), ...) for every autopilot
    lockstep: bool = True
    speedup: float = 1.0
    realtime_scheduling: bool = False    # real time: each process on a CPU of its own, SCHED_FIFO
    instances: int = 1
    first_instance: int = 0
    max_sim_s: float = 600.0             # safety limit of simulated time
    wall_timeout_s: float = 600.0
    world: World = PAPER                 # each vehicle k draws as vehicle k of the world's seeds
    fdi_plugin: str = ""                 # a detector plug-in spec for every autopilot (fdi_plugin.py)


@dataclass
class VehicleResult:
    instance: int
    ok: bool = False
    reason: str = ""
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    tlog: Path | None = None
    texts: list = field(default_factory=list)


def _fly_one(sc: Scenario, v: VehicleProcesses, out: Path, result: VehicleResult,
             progress: dict) -> None:
    from gcs_scripts.link.mission_client import upload
    from gcs_scripts.logs.tlog import Recorder, stream_for_recording

    sysid = v.sysid
    try:
        conn = connect(f"udpin:127.0.0.1:{v.ports['api']}")
    except OSError as err:                   # e.g. another program holds the API port
        raise ScenarioError(f"vehicle {sysid}: cannot listen on its API link 127.0.0.1:{v.ports['api']}: "
                            f"{err.strerror or err}") from None
    target = (sysid, 1)
    texts: list[str] = []                    # the vehicle's STATUSTEXTs, however they were read

    def keep_text(_conn, m) -> None:         # a chunked text: emptied chunks, then the whole text
        if (m.get_type() == "STATUSTEXT" and m.text and m.get_srcSystem() == sysid
                and m.get_srcComponent() == 1):
            texts.append(m.text)
    conn.message_hooks.append(keep_text)
    tlog = out / "flight.tlog"
    result.tlog = tlog
    try:
        with Recorder(conn, tlog):
            deadline = time.monotonic() + HEARD_TIMEOUT_S
            state = None
            while state is None and time.monotonic() < deadline:
                if (why := early_failure(v)) is not None:
                    raise ScenarioError(why)
                state = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
                if state is not None and state.get_srcSystem() != sysid:
                    state = None
            if state is None:
                raise ScenarioError(f"vehicle {sysid}: no state heard within {HEARD_TIMEOUT_S:.0f} s")
            try:
                stream_for_recording(conn, sysid)
            except RuntimeError as err:
                raise ScenarioError(f"vehicle {sysid}: {err}") from None
            outcome = upload(conn, sc.mission, sysid)
            if not outcome.ok:
                raise ScenarioError(f"vehicle {sysid}: mission upload failed: {outcome.reason}")
            faults = sc.faults[v.instance - sc.first_instance] if sc.faults else ()
            if sc.lockstep:
                _inject(conn, target, faults, absolute=True)
            n = len(texts)
            if not (o := run_command(conn, target, aftc.MAV_CMD_MISSION_START, 0, 0)).accepted:
                raise ScenarioError(f"vehicle {sysid}: MISSION_START {o}: {_reason(conn, texts, n)}")
            _wait_armable(conn, v, sysid)
            t_wall0 = time.monotonic()
            n = len(texts)
            if not (o := run_command(conn, target, aftc.MAV_CMD_COMPONENT_ARM_DISARM, 1)).accepted:
                raise ScenarioError(f"vehicle {sysid}: arming {o}: {_reason(conn, texts, n)}")
            if not sc.lockstep:
                _inject(conn, target, faults, absolute=False)
            _follow(sc, conn, v, result, progress, t_wall0)
    finally:
        conn.close()


def _wait_armable(conn, v: VehicleProcesses, sysid: int, timeout_s: float = ARMABLE_TIMEOUT_S) -> None:
    """Until the vehicle's SYS_STATUS says its pre-arm checks pass (PREARM_CHECK healthy,
    MAVSDK's is_armable): on sensors its estimator converges on the ground first, a few
    simulated seconds. A vehicle that does not report the bit, or the deadline, goes on to
    the arming, whose refusal then says why."""
    bit = aftc.MAV_SYS_STATUS_PREARM_CHECK
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if (why := early_failure(v)) is not None:
            raise ScenarioError(why)
        m = conn.recv_match(type="SYS_STATUS", blocking=True, timeout=0.5)
        if m is None or m.get_srcSystem() != sysid or m.get_srcComponent() != 1:
            continue
        if not m.onboard_control_sensors_present & bit or m.onboard_control_sensors_health & bit:
            return


def _inject(conn, target, faults, absolute: bool) -> None:
    for f in faults:
        onset = f.onset_s
        p = (f.motor, f.loss, KIND_CODE[f.kind], 0.0 if absolute else onset, onset if absolute else 0.0)
        o = run_command(conn, target, aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, *p)
        if not o.accepted:
            raise ScenarioError(f"vehicle {target[0]}: fault {f} refused: {o}")


def _reason(conn, texts: list, n: int) -> str:
    """The vehicle's STATUSTEXTs since texts[n] (its refusal reason comes just before or after
    the ack: run_command reads past it, the message hook keeps it), waiting 0.5 s for one."""
    deadline = time.monotonic() + 0.5
    while len(texts) == n and time.monotonic() < deadline:
        conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.1)
    return "; ".join(texts[n:]) or "no reason given"


def _follow(sc: Scenario, conn, v: VehicleProcesses, result: VehicleResult, progress: dict,
            t_wall0: float) -> None:
    """Until the mission is over (finished, landed and disarmed) or a limit is hit."""
    sysid = v.sysid
    flying = True
    deadline = t_wall0 + sc.wall_timeout_s
    t_sim = 0.0
    try:                                     # a failure's line keeps how far the flight got
        while time.monotonic() < deadline:
            if not v.alive():
                raise ScenarioError(early_failure(v) or f"vehicle {sysid}: a process stopped")
            m = conn.recv_match(type=["MISSION_CURRENT", "HEARTBEAT", "STATUSTEXT", "AFTC_FAULT_STATUS",
                                      "AFTC_PLANT_TRUTH"], blocking=True, timeout=0.5)
            if m is None or m.get_srcSystem() != sysid:
                continue
            kind = m.get_type()
            if kind == "AFTC_FAULT_STATUS":
                t_sim = m.time_usec * 1e-6
                progress[v.instance] = (progress.get(v.instance, (0, 0, 0.0))[:2]) + (t_sim,)
            elif kind == "MISSION_CURRENT":
                progress[v.instance] = (m.seq, m.total, t_sim)
            elif kind == "STATUSTEXT":
                if m.text:                       # the earlier chunks of a long text come emptied
                    result.texts.append((t_sim, m.text))
                if m.text.startswith("Mission finished"):
                    flying = False
            elif kind == "AFTC_PLANT_TRUTH" and m.status == 2:
                raise ScenarioError(f"vehicle {sysid}: crashed at t = {t_sim:.1f} s")
            elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                if not m.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED and t_sim > 1.0:
                    flying = False                   # landed and disarmed itself
            if not flying or t_sim >= sc.max_sim_s:
                result.ok = True
                result.reason = "mission finished" if not flying else f"stopped at {sc.max_sim_s:g} s"
                return
        raise ScenarioError(f"vehicle {sysid}: not finished after {sc.wall_timeout_s:.0f} s of wall time")
    finally:
        result.sim_time_s, result.wall_s = t_sim, time.monotonic() - t_wall0


def _progress_line(progress: dict, n: int) -> str:
    parts = []
    for i, (seq, total, t) in sorted(progress.items()):
        width = 20
        filled = int(width * (seq + 1) / total) if total and total < 65535 else 0
        parts.append(f"v{ports.sysid_of(i)}: [{'#' * filled}{'.' * (width - filled)}] item {seq + 1}/{total} t={t:6.1f}s")
    return "  ".join(parts)


def run_scenario(sc: Scenario, out: Path, *, show_progress: bool = True) -> list[VehicleResult]:
    """Fly the scenario; returns one result per vehicle. Processes are always stopped."""
    out.mkdir(parents=True, exist_ok=True)
    vehicles: list[VehicleProcesses] = []
    results = [VehicleResult(sc.first_instance + k) for k in range(sc.instances)]
    progress: dict = {}
    errors: list[str] = []
    try:
        for k in range(sc.instances):
            inst = sc.first_instance + k
            vdir = out / f"vehicle{ports.sysid_of(inst)}"
            data = vdir / "autopilot-data"
            shutil.rmtree(data, ignore_errors=True)      # a run starts from the declared defaults
            sim_args = ["--start", ",".join(str(float(c)) for c in sc.start)] if sc.start else []
            sim_args += [*sc.world.to_args(), "--world-vehicle", str(k)]
            ap_args = [a for name, value in sc.params for a in ("--param", f"{name}={value}")]
            ap_args += ["--fdi-plugin", sc.fdi_plugin] if sc.fdi_plugin else []
            if sc.lockstep and 2 * sc.instances > (os.cpu_count() or 1):
                # more processes than cores: polling for the partner would take the core
                # the partner needs, so wait in epoll
                ap_args += ["--hil-poll-us", "0"]
                sim_args = sim_args + ["--hil-poll-us", "0"]
            if sc.realtime_scheduling:
                rt_ap, rt_sim = realtime_args(k)
                ap_args, sim_args = ap_args + rt_ap, sim_args + rt_sim
            vehicles.append(start_vehicle(inst, data_dir=data, lockstep=sc.lockstep, speedup=sc.speedup,
                                          port_map=default_ports(inst), autopilot_args=ap_args,
                                          sim_args=sim_args))
        threads = []
        tty = sys.stderr.isatty()
        next_line = 0.0
        for v, r in zip(vehicles, results):
            vdir = out / f"vehicle{v.sysid}"

            def work(v=v, r=r, vdir=vdir):
                try:
                    _fly_one(sc, v, vdir, r, progress)
                except ScenarioError as err:
                    r.reason = str(err)
                    errors.append(str(err))
                except Exception as err:          # never a traceback for the user: say what broke
                    r.reason = f"{type(err).__name__}: {err}"
                    errors.append(r.reason)
            threads.append(threading.Thread(target=work, daemon=True))
        for t in threads:
            t.start()
        try:
            while any(t.is_alive() for t in threads):
                for t in threads:
                    t.join(timeout=0.5)
                if show_progress and progress:
                    line = _progress_line(progress, sc.instances)[:200]
                    if tty:                      # redrawn in place
                        sys.stderr.write("\r" + line)
                        sys.stderr.flush()
                    elif time.monotonic() >= next_line:   # a log: a line every few seconds
                        sys.stderr.write(line + "\n")
                        next_line = time.monotonic() + PROGRESS_LINE_S
        finally:                             # the next line (or "interrupted") on a line of its own
            if show_progress and progress and tty:
                sys.stderr.write("\n")
    finally:
        for v in vehicles:
            v.stop()
    for v in vehicles:
        write_atomic(out / f"vehicle{v.sysid}" / "processes.log",
                     "".join(f"{name}: exit {code}\n{err}" for name, (code, err) in v.logs.items()))
    return results
