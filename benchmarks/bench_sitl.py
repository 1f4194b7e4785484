"""Two-process SITL speed: lockstep real-time factor, where a period's time goes, and
real-time jitter.

Run: make bench  (or .venv/bin/python benchmarks/bench_sitl.py [--realtime-s 60]).

1. Lockstep: aftc-sim + aftc-autopilot on loopback fly the 100 s helix mission (55 %
   loss of motor 1 at 40 s) while a pymavlink GCS receives the default telemetry
   streams on the GCS and API links; real-time factor = simulated s / wall s from
   arming to t = 100 s, and each process's CPU time.
2. Per period, in one process without sockets: HIL codec (encode + decode, both ways),
   autopilot control (Vehicle.control: navigator + core), node overhead
   (housekeeping, telemetry), physics (Plant.step), and a UDP round trip between two
   processes with the lockstep fast path.
3. Real time at speedup 1 for --realtime-s s (a hovering vehicle), in each of
   REALTIME_SETUPS: the autopilot's period lateness p50 / p99 / max, overruns, and CPU use
   of each process; beside it, in the same seconds, the machine's own floor: the deadlines
   cyclictest (Debian's rt-tests) misses on each CPU, or where it is not installed a bare
   Python loop sleeping to 2 ms deadlines, run before.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from firmware_py.airframe import load_airframe  # noqa: E402
from firmware_py.node import AutopilotNode, NodeConfig  # noqa: E402
from firmware_py.frames import Home  # noqa: E402
from firmware_py.mavlink import hil  # noqa: E402
from firmware_py.mavlink.dialect import aftc  # noqa: E402
from firmware_py.mavlink.link import Link  # noqa: E402
from firmware_py.mavlink.params import ParamTable  # noqa: E402
from firmware_py.params.declarations import PARAMS  # noqa: E402
from firmware_py.realtime import usable_cpus  # noqa: E402
from gcs_scripts.link.missions import helix_mission  # noqa: E402
from sim_bridge.plant.plant import Plant, initial_state  # noqa: E402
from sitl import sitl  # noqa: E402


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_implementation()} {platform.python_version()}"


def _cpu(log: str) -> float:
    m = re.search(r"cpu ([0-9.]+) s", log)
    return float(m.group(1)) if m else float("nan")


def _busy(log: str) -> float:
    m = re.search(r"hil busy ([0-9.]+) s", log)
    return float(m.group(1)) if m else float("nan")


def lockstep_helix(tmp: Path, world: tuple[str, ...] = ()) -> dict:
    """The paper's helix mission in lockstep, in the paper's world or (world flags) another:
    in a world with sensors the vehicle arms once its estimator has converged on the ground
    (its plant clock running), and the flight is timed from the arming."""
    items = helix_mission()
    received = {"n": 0}
    with sitl(tmp, sim_args=("--start", "20,10,0,0", "--fault", "1:0.55@40", *world)) as s:
        s.heartbeat()
        assert s.upload(items) == aftc.MAV_MISSION_ACCEPTED
        assert s.command(aftc.MAV_CMD_MISSION_START) == 0
        deadline = time.monotonic() + 120
        while s.command(aftc.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:      # the estimator settling
            assert time.monotonic() < deadline, "never armed"
            s.heartbeat()
            time.sleep(0.2)
        t_arm = time.monotonic()
        t_sim, t_sim0, deadline = 0.0, None, time.monotonic() + 300
        while (t_sim0 is None or t_sim < t_sim0 + 100.0) and time.monotonic() < deadline:
            m = s.conn.recv_match(blocking=True, timeout=1.0)
            if m is None:
                continue
            received["n"] += 1
            if m.get_type() == "AFTC_FAULT_STATUS":
                t_sim = m.time_usec * 1e-6
                t_sim0 = t_sim if t_sim0 is None else t_sim0
        wall = time.monotonic() - t_arm
    flown = t_sim - (t_sim0 or 0.0)
    periods = t_sim * 500                       # the busy counters cover the settling too
    ap, sim = s.logs["autopilot"][1], s.logs["sim"][1]
    return {"world": " ".join(world) or "paper", "sim_s": flown, "armed_at_plant_s": t_sim0, "wall_s": wall,
            "real_time_factor": flown / wall, "gcs_messages_per_sim_s": received["n"] / flown,
            "cpu_autopilot_s": _cpu(ap), "cpu_plant_s": _cpu(sim),
            # time each process spends answering the other, per control period (the rest of
            # a period is the round trip and the other side's work)
            "autopilot_busy_us_per_period": 1e6 * _busy(ap) / periods,
            "plant_busy_us_per_period": 1e6 * _busy(sim) / periods,
            "wall_us_per_period": 1e6 * wall / (flown * 500)}


def per_period_costs(n: int = 20000) -> dict:
    """The same exchange as the two processes, in one process, timed piece by piece."""
    af = load_airframe()
    gcs, api, link = (Link("gcs", 1, 1, 0, ("127.0.0.1", 1)), Link("api", 1, 1, 1, ("127.0.0.1", 2)),
                      Link("hil", 1, 1, 2, None))
    node = AutopilotNode(NodeConfig(1, True, af, Home()), ParamTable(PARAMS), [gcs, api], link, 0.0, 1.7e9)
    plant = Plant(af, x0=initial_state(20, 10, 0, 0))
    node.vehicle.control(0.0, plant.measured())
    node.vehicle.set_mission(helix_mission())
    node.vehicle.start_mission(0)
    node.vehicle.arm()
    mav_p = aftc.MAVLink(None, 1, hil.PLANT_COMPID)
    mav_a = aftc.MAVLink(None, 1, 1)

    t_codec = t_ctrl = t_phys = t_node = 0.0
    clock = time.perf_counter
    wall = 0.0
    for _ in range(n):
        wall += 1e-4
        c0 = clock()
        frame = hil.encode_odometry(mav_p, plant.time_usec, plant.measured())
        _, _, t_usec, x = hil.decode_odometry(frame)
        c1 = clock()
        w = node.vehicle.control(t_usec / 1e6, x).copy()
        c2 = clock()
        node._w = w
        node._last_t_usec = t_usec
        node._send_actuators(t_usec) if node.plant_addr else None
        node._advance(wall, t_usec / 1e6)
        node._after_control(wall)
        node.datagrams_to_send()
        c3 = clock()
        act = hil.encode_actuators(mav_a, t_usec, w, af.omega_max_rad_s, True, True)
        _, _, _, w_cmd, _, _, _ = hil.decode_actuators(act, af.omega_max_rad_s)
        c4 = clock()
        plant.step(w_cmd)
        c5 = clock()
        t_codec += (c1 - c0) + (c4 - c3)
        t_ctrl += c2 - c1
        t_node += c3 - c2
        t_phys += c5 - c4
    us = lambda t: 1e6 * t / n
    return {"periods": n, "codec_us": us(t_codec), "control_us": us(t_ctrl),
            "node_telemetry_us": us(t_node), "physics_us": us(t_phys),
            "total_compute_us": us(t_codec + t_ctrl + t_node + t_phys)}


_PING = r'''
import socket, sys, time
from firmware_py.mavlink.udp import spin_receive
role, a, b, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.setblocking(False)
s.bind(("127.0.0.1", a if role == "a" else b))
peer = ("127.0.0.1", b if role == "a" else a)
got = []
if role == "a":
    time.sleep(0.5); t = time.perf_counter()
    for i in range(n):
        s.sendto(b"x" * 245, peer)
        while not spin_receive(s, lambda d, ad: None, max_burst=1):
            pass
    print((time.perf_counter() - t) / n * 1e6)
    s.sendto(b"q", peer)
else:
    def h(d, ad):
        got.append(d)
        s.sendto(b"y" * 92, peer)
    while not got or got[-1] != b"q":
        spin_receive(s, h, max_burst=1)
'''


def udp_round_trip(n: int = 20000) -> float:
    from sitl import free_ports
    a, b = free_ports(2)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    echo = subprocess.Popen([sys.executable, "-c", _PING, "b", str(a), str(b), str(n)], env=env)
    out = subprocess.run([sys.executable, "-c", _PING, "a", str(a), str(b), str(n)], env=env,
                         capture_output=True, text=True, timeout=120)
    echo.wait(timeout=10)
    return float(out.stdout.strip())


_SLEEP_LOOP = r'''
import sys, time
period, n_end = 0.002, int(float(sys.argv[1]) / 0.002)
start, lates = time.monotonic(), []
for n in range(1, n_end + 1):
    target = start + n * period
    d = target - time.monotonic()
    if d > 0:
        time.sleep(d)
    lates.append(time.monotonic() - target)
lates.sort()
over = sum(1 for x in lates if x > period)
print(over, len(lates), lates[len(lates) // 2] * 1e3, lates[int(0.99 * (len(lates) - 1))] * 1e3, lates[-1] * 1e3)
'''


def sleep_loop_baseline(seconds: float) -> dict:
    """The machine's own noise: a bare Python loop sleeping to 2 ms deadlines, nothing else."""
    out = subprocess.run([sys.executable, "-c", _SLEEP_LOOP, str(seconds)], capture_output=True,
                         text=True, timeout=seconds + 60)
    over, n, p50, p99, mx = out.stdout.split()
    return {"seconds": seconds, "overruns": int(over), "periods": int(n),
            "overrun_fraction": int(over) / int(n),
            "lateness_ms": {"p50": float(p50), "p99": float(p99), "max": float(mx)}}


# The real-time configurations measured: plain (the defaults: kernel timer, unpinned, normal
# priority); pinned, as `aftc sitl --rt` runs them and PX4 and ArduPilot run on Linux (each
# process on a CPU of its own under SCHED_FIFO, memory locked, the autopilot polling the clock
# for the last 1.2 ms of each period); and pinned on the kernel timer, which sleeps instead.
REALTIME_SETUPS = {
    "default": ((), ()),
    "pinned": (("--rt-priority", "--cpu", "0", "--poll-clock"), ("--rt-priority", "--cpu", "1")),
    "pinned_timer": (("--rt-priority", "--cpu", "0"), ("--rt-priority", "--cpu", "1")),
}


def start_floor(seconds: float) -> subprocess.Popen | None:
    """cyclictest (Debian's rt-tests), if installed, on each CPU beside the flight: a C loop at
    the top real-time priority, memory locked, waking at the same 2 ms deadlines. What it
    misses in the same seconds is the machine's floor (a virtual CPU the host does not run
    cannot run anything); a deadline it wakes for 2 ms late or more is one our loop would
    count as an overrun."""
    if shutil.which("cyclictest") is None:
        return None
    cpus = usable_cpus()
    return subprocess.Popen(["cyclictest", "-m", "-q", "-p", "90", "-i", "2000", "-l", str(int(seconds / 0.002)),
                             "-t", str(len(cpus)), "-a", ",".join(map(str, cpus)), "-h", "30000"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)


def read_floor(proc: subprocess.Popen | None) -> dict | None:
    if proc is None:
        return None
    out, _ = proc.communicate(timeout=120)
    rows = [list(map(int, line.split())) for line in out.splitlines() if line and not line.startswith("#")]
    cpus = len(rows[0]) - 1 if rows else 0
    late = [sum(r[c + 1] for r in rows if r[0] >= 2000) for c in range(cpus)]
    total = [sum(r[c + 1] for r in rows) for c in range(cpus)]
    mx = re.search(r"# Max Latencies:(.*)", out)
    return {"tool": "cyclictest -m -p 90 -i 2000", "per_cpu_late_2ms": late, "per_cpu_samples": total,
            "per_cpu_fraction": [a / b if b else float("nan") for a, b in zip(late, total)],
            "per_cpu_max_ms": [int(v) / 1e3 for v in mx.group(1).split()] if mx else None}


def realtime(tmp: Path, seconds: float, setup: str) -> dict:
    ap_flags, sim_flags = REALTIME_SETUPS[setup]
    with sitl(tmp, lockstep=False, ap_args=ap_flags, sim_args=sim_flags) as s:
        s.heartbeat()
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 6, 2.0) == 0
        floor = start_floor(seconds)
        end = time.monotonic() + seconds
        stop = threading.Event()

        def beat():
            while not stop.wait(1.0):
                s.heartbeat()
        threading.Thread(target=beat, daemon=True).start()
        while time.monotonic() < end:
            s.conn.recv_match(blocking=True, timeout=0.5)
        stop.set()
    log = s.logs["autopilot"][1]
    m = re.search(r"overruns (\d+) of (\d+) periods, lateness p50 ([0-9.]+) p99 ([0-9.]+) max ([0-9.]+) ms", log)
    return {"setup": setup, "autopilot_flags": list(ap_flags), "plant_flags": list(sim_flags),
            "seconds": seconds, "overruns": int(m.group(1)), "periods": int(m.group(2)),
            "overrun_fraction": int(m.group(1)) / int(m.group(2)),
            "lateness_ms": {"p50": float(m.group(3)), "p99": float(m.group(4)), "max": float(m.group(5))},
            "cpu_autopilot": _cpu(log) / seconds, "cpu_plant": _cpu(s.logs["sim"][1]) / seconds,
            "machine_floor": read_floor(floor)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--realtime-s", type=float, default=60.0, help="real-time run length (0: skip)")
    p.add_argument("--setups", nargs="+", choices=tuple(REALTIME_SETUPS), default=list(REALTIME_SETUPS),
                   help="real-time configurations to measure")
    p.add_argument("--json", default=str(ROOT / "out" / "bench_sitl.json"))
    args = p.parse_args(argv)
    out = {"machine": machine(), "load_avg_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        out["lockstep_helix_100s"] = lockstep_helix(Path(tmp) / "lockstep")
        print("lockstep:", json.dumps(out["lockstep_helix_100s"]))
        out["lockstep_helix_100s_6dof_ideal"] = lockstep_helix(Path(tmp) / "lockstep_6dof",
                                                               ("--plant", "6dof", "--sensors", "ideal"))
        print("lockstep, 6-DOF + exact state:", json.dumps(out["lockstep_helix_100s_6dof_ideal"]))
        out["lockstep_helix_100s_sensors"] = lockstep_helix(Path(tmp) / "lockstep_sensors",
                                                            ("--plant", "6dof", "--sensors", "realistic"))
        print("lockstep, 6-DOF + realistic sensors:", json.dumps(out["lockstep_helix_100s_sensors"]))
        rtf = {k: out[k]["real_time_factor"] for k in
               ("lockstep_helix_100s", "lockstep_helix_100s_6dof_ideal", "lockstep_helix_100s_sensors")}
        out["sensors_over_ideal"] = rtf["lockstep_helix_100s_sensors"] / rtf["lockstep_helix_100s_6dof_ideal"]
        print(f"realistic sensors / exact state, both on the 6-DOF plant: {out['sensors_over_ideal']:.0%} "
              f"of the lockstep speed (the paper's world: "
              f"{rtf['lockstep_helix_100s_sensors'] / rtf['lockstep_helix_100s']:.0%})")
        out["per_period"] = per_period_costs()
        out["per_period"]["udp_round_trip_us"] = udp_round_trip()
        print("per period:", json.dumps(out["per_period"]))
        if args.realtime_s > 0:
            if shutil.which("cyclictest") is None:
                out["sleep_loop_baseline"] = sleep_loop_baseline(min(args.realtime_s, 30.0))
                print("bare sleep loop (no cyclictest here):", json.dumps(out["sleep_loop_baseline"]))
            for setup in args.setups:
                out[f"realtime_{setup}"] = realtime(Path(tmp) / setup, args.realtime_s, setup)
                print(f"real time, {setup}:", json.dumps(out[f"realtime_{setup}"]))
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    print(f"written {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
