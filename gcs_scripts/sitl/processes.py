"""Start and stop the SITL processes (aftc-sim, aftc-autopilot) for one or more vehicles.

One place that knows the command lines, used by `aftc sitl` and by the tests. Every
process is stopped on the way out (SIGTERM, then SIGKILL after a grace period), so
an error or a Ctrl-C never leaves strays behind.
"""
from __future__ import annotations

import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from firmware_py.mavlink import ports
from firmware_py.realtime import usable_cpus

STOP_GRACE_S = 5.0


@dataclass
class VehicleProcesses:
    instance: int
    autopilot: subprocess.Popen
    sim: subprocess.Popen | None
    ports: dict
    data_dir: Path
    logs: dict = field(default_factory=dict)      # name -> (exit code, stderr)

    @property
    def sysid(self) -> int:
        return ports.sysid_of(self.instance)

    def alive(self) -> bool:
        return self.autopilot.poll() is None and (self.sim is None or self.sim.poll() is None)

    def stop(self) -> None:
        for name, proc in (("sim", self.sim), ("autopilot", self.autopilot)):
            if proc is not None and name not in self.logs:
                self.logs[name] = stop_process(proc)


def default_ports(instance: int) -> dict:
    """PX4-style ports of an instance (the GCS port is shared by all)."""
    return {"gcs": ports.GCS_PORT, "gcs_bind": ports.LOCAL_GCS_PORT + instance,
            "api": ports.API_PORT + instance, "api_bind": ports.LOCAL_API_PORT + instance,
            "hil": ports.HIL_PORT + instance}


def _clock(lockstep: bool, speedup: float) -> list[str]:
    return ["--lockstep"] if lockstep else ["--speedup", repr(float(speedup))]


def _popen(cmd: list[str], log: Path, cwd: Path | None) -> subprocess.Popen:
    """Start cmd with its stderr in a file: a pipe nobody reads during a long run would
    fill up (64 KiB) and freeze the process."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "w") as err:
        proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=err, text=True)
    proc.log_path = log
    return proc


def start_autopilot(instance: int, port_map: dict, data_dir: Path, *, lockstep: bool = True,
                    speedup: float = 1.0, args=(), cwd: Path | None = None) -> subprocess.Popen:
    p = port_map
    return _popen(
        [sys.executable, "-m", "firmware_py.autopilot", "--instance", str(instance),
         *_clock(lockstep, speedup),
         "--gcs", f"127.0.0.1:{p['gcs']}", "--gcs-bind", f"127.0.0.1:{p['gcs_bind']}",
         "--api", f"127.0.0.1:{p['api']}", "--api-bind", f"127.0.0.1:{p['api_bind']}",
         "--hil-bind", f"127.0.0.1:{p['hil']}", "--data-dir", str(data_dir), *args],
        Path(data_dir).parent / f"{Path(data_dir).name}.autopilot.log", cwd)


def start_sim(instance: int, port_map: dict, *, lockstep: bool = True, speedup: float = 1.0,
              args=(), cwd: Path | None = None, log: Path | None = None) -> subprocess.Popen:
    if log is None:
        log = Path(tempfile.mkdtemp(prefix="aftc-sim-")) / "sim.log"
    return _popen(
        [sys.executable, "-m", "sim_bridge.hil.sim_process", "--instance", str(instance),
         *_clock(lockstep, speedup), "--autopilot", f"127.0.0.1:{port_map['hil']}", *args],
        log, cwd)


def realtime_args(k: int) -> tuple[list[str], list[str]]:
    """Flags for the k-th vehicle of a real-time run to be scheduled as PX4 and ArduPilot run
    on Linux: SCHED_FIFO with memory locked, and a CPU each, autopilot and plant on
    different CPUs, round robin over the CPUs this process may use. (autopilot, plant).

    The autopilot also polls the clock for the last 1.2 ms of each period rather than sleep
    to its deadline on the kernel timer: half of its CPU, for steadier figures on a virtual
    machine (all 7 runs of docs/performance.md within 0.08-0.13 % overruns, the timer's 11
    within 0.03-0.35 %)."""
    cpus = usable_cpus()
    ap, sim = cpus[(2 * k) % len(cpus)], cpus[(2 * k + 1) % len(cpus)]
    return ["--rt-priority", "--cpu", str(ap), "--poll-clock"], ["--rt-priority", "--cpu", str(sim)]


def start_vehicle(instance: int, *, data_dir: Path, lockstep: bool = True, speedup: float = 1.0,
                  port_map: dict | None = None, autopilot_args=(), sim_args=(), with_sim: bool = True,
                  cwd: Path | None = None) -> VehicleProcesses:
    p = port_map or default_ports(instance)
    ap = start_autopilot(instance, p, data_dir, lockstep=lockstep, speedup=speedup,
                         args=autopilot_args, cwd=cwd)
    sim = start_sim(instance, p, lockstep=lockstep, speedup=speedup, args=sim_args, cwd=cwd,
                    log=Path(data_dir).parent / f"{Path(data_dir).name}.sim.log") if with_sim else None
    return VehicleProcesses(instance, ap, sim, p, data_dir)


def stop_process(proc: subprocess.Popen, grace_s: float = STOP_GRACE_S) -> tuple[int, str]:
    """SIGTERM, wait; SIGKILL if it does not end. (exit code, stderr text)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=grace_s)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
        code = -9
    log = getattr(proc, "log_path", None)
    try:
        err = log.read_text(errors="replace") if log is not None else ""
    except OSError:
        err = ""
    return code, err


def early_failure(v: VehicleProcesses) -> str | None:
    """Why a vehicle's process died (first line of its stderr), or None if both run."""
    for name, proc in (("autopilot", v.autopilot), ("sim", v.sim)):
        if proc is not None and proc.poll() is not None:
            _, err = v.logs.get(name) or stop_process(proc)
            v.logs[name] = (proc.returncode, err)
            line = next((ln for ln in err.splitlines() if ln.strip()), "no message")
            return f"aftc-{'autopilot' if name == 'autopilot' else 'sim'} (instance {v.instance}) exited: {line}"
    return None
