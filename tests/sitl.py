"""Start the real processes (aftc-sim, aftc-autopilot) on loopback and talk to them.

Every wait is bounded. Ports are picked free per test, so tests never depend on
14550 being available on a shared machine; sysids come from --instance.
"""
from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil import PLANT_COMPID
from gcs_scripts.link.connection import connect
from gcs_scripts.sitl import processes
from gcs_scripts.sitl.processes import start_vehicle, stop_process as stop  # noqa: F401 (re-exported)

ROOT = Path(__file__).resolve().parents[1]
# The plant's world for the tests that do not choose one: the paper's (exact state, no
# settling on the ground), whose figures the tests know; the command lines' default (6-DOF,
# realistic sensors) is flown by the tests that say so.
PAPER_WORLD = ("--plant", "paper")


def estimator_compiled(timeout: float = 600.0) -> None:
    """Wait (bounded) until the session's warm-up process (conftest.py) has compiled the
    autopilot's estimator, or has ended: a process on realistic sensors then loads it."""
    warm_up_reached("estimator", timeout)


def warm_up_reached(stage: str, timeout: float = 600.0) -> None:
    """Wait (bounded) until the warm-up process has compiled its `stage` (batch, estimator),
    or has ended."""
    marker, _, pid = os.environ.get("AFTC_WARM_UP", "").rpartition(":")
    if marker and stage != "estimator":
        marker = f"{marker}-{stage}"
    deadline = time.monotonic() + timeout
    while marker and time.monotonic() < deadline and not Path(marker).exists():
        try:
            os.kill(int(pid), 0)
        except (OSError, ValueError):
            return                                    # the warm-up has ended
        time.sleep(0.2)


def in_world(args) -> tuple[str, ...]:
    """aftc-sim's (or aftc sitl's) arguments, in the paper's world unless they name a plant."""
    args = tuple(args)
    return args if "--plant" in args else PAPER_WORLD + args


def free_ports(n: int) -> list[int]:
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


@dataclass
class Sitl:
    autopilot: subprocess.Popen
    sim: subprocess.Popen | None
    conn: object
    sysid: int
    ports: dict
    data_dir: Path
    logs: dict = field(default_factory=dict)
    clock: tuple[bool, float] = (True, 1.0)           # (lockstep, speedup) of both processes
    instance: int = 0
    restarted: list = field(default_factory=list)    # plants started by start_another_sim

    def start_another_sim(self, extra: tuple[str, ...] = ()) -> subprocess.Popen:
        """A new aftc-sim on the same HIL port (the old one gone), with the same clock;
        `sitl` stops it at the end with the rest (logs["sim2"], ...)."""
        proc = start_sim(self.ports, self.instance, *self.clock, extra)
        self.restarted.append(proc)
        return proc

    # ---- helpers for tests ---------------------------------------------------------
    def recv(self, kind: str | list[str], timeout: float = 5.0, cond=None):
        """Next message of `kind` from our vehicle satisfying cond, or None after timeout."""
        return recv_from(self.conn, self.sysid, kind, timeout, cond)

    def ground_station(self, link: str = "api"):
        """Another ground station, on the port the vehicle sends a link of to (`ports`
        key: "api", the API link's): a pymavlink connection for recv_from; close it."""
        return connect(f"udpin:127.0.0.1:{self.ports[link]}", source_system=254)

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(aftc.MAV_TYPE_GCS, aftc.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, command: int, *params: float, component: int = 1, timeout: float = 5.0,
                final: bool = True) -> int | None:
        """COMMAND_LONG, resent like a GCS does; the first non-IN_PROGRESS ack's result."""
        p = list(params) + [0.0] * (7 - len(params))
        deadline = time.monotonic() + timeout
        confirmation = 0
        while time.monotonic() < deadline:
            self.conn.mav.command_long_send(self.sysid, component, command, confirmation, *p)
            ack = self.recv("COMMAND_ACK", timeout=min(1.0, deadline - time.monotonic()),
                            cond=lambda m: m.command == command)
            while ack is not None and final and ack.result == aftc.MAV_RESULT_IN_PROGRESS:
                ack = self.recv("COMMAND_ACK", timeout=max(0.1, deadline - time.monotonic()),
                                cond=lambda m: m.command == command)
            if ack is not None:
                return ack.result
            confirmation += 1
        return None

    def upload(self, items, timeout: float = 10.0) -> int | None:
        """Mission upload as a GCS: MISSION_COUNT, answer requests, return the ACK type."""
        c = self.conn
        deadline = time.monotonic() + timeout
        c.mav.mission_count_send(self.sysid, 1, len(items), aftc.MAV_MISSION_TYPE_MISSION)
        while time.monotonic() < deadline:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                          timeout=min(1.0, deadline - time.monotonic()))
            if m is None:
                c.mav.mission_count_send(self.sysid, 1, len(items), aftc.MAV_MISSION_TYPE_MISSION)
                continue
            if m.get_type() == "MISSION_ACK":
                return m.type
            c.mav.send(items[m.seq].to_message((self.sysid, 1)))
        return None

    def download(self, timeout: float = 10.0):
        c = self.conn
        deadline = time.monotonic() + timeout
        c.mav.mission_request_list_send(self.sysid, 1, aftc.MAV_MISSION_TYPE_MISSION)
        count = self.recv("MISSION_COUNT", timeout=timeout)
        if count is None:
            return None
        items = []
        while len(items) < count.count and time.monotonic() < deadline:
            c.mav.mission_request_int_send(self.sysid, 1, len(items), aftc.MAV_MISSION_TYPE_MISSION)
            m = self.recv("MISSION_ITEM_INT", timeout=1.0, cond=lambda m: m.seq == len(items))
            if m is not None:
                items.append(m)
        c.mav.mission_ack_send(self.sysid, 1, aftc.MAV_MISSION_ACCEPTED, aftc.MAV_MISSION_TYPE_MISSION)
        return items

    def set_param(self, name: str, value: float, timeout: float = 5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.conn.mav.param_set_send(self.sysid, 1, name.encode(), value, aftc.MAV_PARAM_TYPE_REAL32)
            m = self.recv("PARAM_VALUE", timeout=1.0, cond=lambda m: m.param_id == name)
            if m is not None:
                return m.param_value
        return None

    def sim_time(self, timeout: float = 5.0) -> float | None:
        m = self.recv("AFTC_FAULT_STATUS", timeout=timeout)
        return None if m is None else m.time_usec * 1e-6

    def wait_sim_time(self, t: float, timeout: float) -> float | None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            now = self.sim_time(timeout=min(2.0, deadline - time.monotonic()))
            if now is not None and now >= t:
                return now
        return None


def recv_from(conn, sysid: int, kind: str | list[str], timeout: float = 5.0, cond=None):
    """Next message of `kind` from system sysid on conn satisfying cond, or None after timeout."""
    kinds = [kind] if isinstance(kind, str) else kind
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        m = conn.recv_match(type=kinds, blocking=True, timeout=min(left, 0.5))
        if m is None or m.get_srcSystem() != sysid:
            continue
        if cond is None or cond(m):
            return m
    return None


def start_autopilot(data_dir: Path, ports: dict, instance: int, lockstep: bool, speedup: float,
                    extra: tuple[str, ...] = ()) -> subprocess.Popen:
    return processes.start_autopilot(instance, ports, data_dir, lockstep=lockstep, speedup=speedup,
                                     args=extra, cwd=ROOT)


def start_sim(ports: dict, instance: int, lockstep: bool, speedup: float,
              extra: tuple[str, ...] = ()) -> subprocess.Popen:
    return processes.start_sim(instance, ports, lockstep=lockstep, speedup=speedup, args=in_world(extra), cwd=ROOT)


@contextlib.contextmanager
def sitl(tmp_path: Path, *, instance: int = 0, lockstep: bool = True, speedup: float = 1.0,
         sim_args: tuple[str, ...] = (), ap_args: tuple[str, ...] = (), key: str | None = None,
         with_sim: bool = True):
    p = dict(zip(("gcs", "gcs_bind", "api", "api_bind", "hil"), free_ports(5)))
    if "realistic" in in_world(sim_args):
        estimator_compiled()
    data_dir = tmp_path / f"ap{instance}"
    conn = connect(f"udpin:127.0.0.1:{p['gcs']}", key=key)
    v = start_vehicle(instance, data_dir=data_dir, lockstep=lockstep, speedup=speedup, port_map=p,
                      autopilot_args=ap_args, sim_args=in_world(sim_args), with_sim=with_sim, cwd=ROOT)
    ap, sim = v.autopilot, v.sim
    s = Sitl(ap, sim, conn, 1 + instance, p, data_dir, clock=(lockstep, speedup), instance=instance)
    try:
        if s.recv("HEARTBEAT", timeout=20.0) is None:
            raise RuntimeError("no heartbeat from the autopilot: "
                               + (stop(ap)[1] if ap.poll() is not None else "still running"))
        if with_sim and s.recv("LOCAL_POSITION_NED", timeout=20.0) is None:
            raise RuntimeError("the autopilot reports no state from the plant")
        yield s
    finally:
        for k, proc in enumerate(s.restarted):
            s.logs[f"sim{k + 2}"] = stop(proc)
        v.stop()
        s.logs.update(v.logs)
        conn.close()


PLANT = PLANT_COMPID
NAN = math.nan
