"""Robustness of the two processes (aftc-autopilot, aftc-sim) over real UDP on 127.0.0.1.

Bad input during a lockstep flight, SIGINT / SIGTERM, two instances side by side, bad
command-line arguments and the failsafes (loss of the plant's state, of the GCS). Real
processes started by tests/sitl.py on free ports; every wait is bounded and the
bounds are generous (a 2-core shared CI machine), the numbers asserted are real ones.
"""
from __future__ import annotations

import json
import math
import random
import re
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.generator.mavcrc import x25crc

from firmware_py.mavlink import modes
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil import PLANT_COMPID, actuator_message, odometry_message
from gcs_scripts.link.missions import helix_mission
from sitl import ROOT, free_ports, recv_from, sitl

NAN, INF = math.nan, math.inf
GCS_IDS = (255, 190)                         # the harness GCS's (sysid, compid)
INJECT = aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT
ARM = aftc.MAV_CMD_COMPONENT_ARM_DISARM
ACCEPTED, DENIED, UNSUPPORTED = aftc.MAV_RESULT_ACCEPTED, aftc.MAV_RESULT_DENIED, aftc.MAV_RESULT_UNSUPPORTED
ARMED_FLAG = aftc.MAV_MODE_FLAG_SAFETY_ARMED
SENSORS = (aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO | aftc.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | aftc.MAV_SYS_STATUS_SENSOR_GPS)
HELIX_START = ("--start", "20,10,0,0")       # the helix's first point, on the ground (paper frame)
HELIX_CENTRE_NED, HELIX_RADIUS = (10.0, 10.0), 10.0
HELIX_S = 300.0                              # the mission flown under bad input (the paper's is 100 s)


# ---- bad datagrams -----------------------------------------------------------------------

def _frame(msg, ids=GCS_IDS) -> bytes:
    return msg.pack(aftc.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1]))


def _command(target: tuple[int, int], command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return aftc.MAVLink_command_long_message(*target, command, 0, *p)


def _unknown_id_frame(rng: random.Random, base: bytes) -> bytes:
    """A MAVLink 2 frame with a message id the dialect does not have and a CRC that is
    right over the bytes (an unknown id has no crc_extra to add: any is as good)."""
    while (msg_id := rng.randrange(1, 1 << 24)) in aftc.mavlink_map:
        pass
    b = bytearray(base)
    b[7:10] = msg_id.to_bytes(3, "little")
    crc = x25crc(bytes(b[1:-2]))
    crc.accumulate(bytes([rng.randrange(256)]))
    b[-2:] = struct.pack("<H", crc.crc)
    return bytes(b)


def gcs_junk_templates(sysid: int) -> tuple[list, list]:
    """(valid frames used to make truncated / corrupted copies, protocol-bad messages).

    The protocol-bad ones must leave a flight alone whatever their number: commands
    and parameters out of range or NaN, requests for other systems, unknown commands,
    mission messages the protocol refuses or ignores."""
    us, other = (sysid, 1), (42, 1)
    bad = [
        aftc.MAVLink_param_set_message(*us, b"SMC_R_K", NAN, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_param_set_message(*us, b"SMC_R_K", INF, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_param_set_message(*us, b"SMC_R_K", -INF, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_param_set_message(*us, b"SMC_R_K", 1e9, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_param_set_message(*us, b"SMC_R_K", -5.0, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_param_set_message(*us, b"FS_GCS_ACTION", 2.5, aftc.MAV_PARAM_TYPE_INT32),
        aftc.MAVLink_param_set_message(*us, b"NO_SUCH_PARAM", 1.0, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_mission_count_message(*us, 65535, aftc.MAV_MISSION_TYPE_MISSION),
        aftc.MAVLink_mission_count_message(*us, 3, aftc.MAV_MISSION_TYPE_FENCE),
        aftc.MAVLink_mission_item_int_message(*us, 500, aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                              aftc.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, NAN,
                                              473977420, 85455940, 5.0, aftc.MAV_MISSION_TYPE_MISSION),
        aftc.MAVLink_mission_request_int_message(*us, 9999, aftc.MAV_MISSION_TYPE_MISSION),
        aftc.MAVLink_mission_set_current_message(*us, 9999),
        _command(us, ARM, NAN),
        _command(us, ARM, INF, 21196),
        _command(us, aftc.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 1e9),
        _command(us, aftc.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, INF),
        _command(us, aftc.MAV_CMD_DO_SET_MODE, NAN, 4, 6),
        _command(us, aftc.MAV_CMD_DO_SET_MODE, 1, 1e9, -3),
        _command(us, aftc.MAV_CMD_DO_SET_MODE, 1, 4, 99),
        _command(us, aftc.MAV_CMD_DO_SET_MODE, 0.5, 4.5, INF),
        _command(us, aftc.MAV_CMD_DO_CHANGE_SPEED, 1, NAN),
        _command(us, aftc.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, 1e9, 1e9, NAN),
        _command(us, aftc.MAV_CMD_SET_MESSAGE_INTERVAL, NAN, NAN),
        _command(us, aftc.MAV_CMD_REQUEST_MESSAGE, 1e12),
        _command(us, INJECT, 9, 0.5),
        _command(us, INJECT, 1, NAN),
        _command(us, INJECT, NAN, 2.0, 7),
        _command(us, 39999, 1, 2, 3),
        _command(us, 65000, NAN, NAN),
        aftc.MAVLink_set_mode_message(sysid, 0, 0xFFFFFFFF),
        # for another system: dropped whatever they ask
        _command(other, ARM, 0, 21196),
        _command(other, aftc.MAV_CMD_NAV_LAND),
        aftc.MAVLink_param_set_message(*other, b"SMC_R_K", 1.0, aftc.MAV_PARAM_TYPE_REAL32),
        aftc.MAVLink_mission_count_message(*other, 0, aftc.MAV_MISSION_TYPE_MISSION),
        aftc.MAVLink_mission_clear_all_message(*other, aftc.MAV_MISSION_TYPE_ALL),
        aftc.MAVLink_set_mode_message(42, 1, modes.custom_mode_of("land")),
        aftc.MAVLink_param_request_list_message(*other),
    ]
    valid = bad + [aftc.MAVLink_heartbeat_message(aftc.MAV_TYPE_GCS, aftc.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                   aftc.MAVLink_param_request_read_message(*us, b"SMC_R_K", -1)]
    return valid, bad


def hil_junk_templates(sysid: int) -> tuple[list, list]:
    """For the autopilot's HIL port: states and actuators from others (never the plant's
    own ids, which would take the autopilot's plant address over), and a NaN state."""
    x = [20.0, 0, 10.0, 0, 1.0, 0, 0, 0, 0, 0, 0, 0]
    odo = odometry_message(1_000_000, x)
    nan_odo = odometry_message(1_000_000, x)
    nan_odo.x = NAN
    act = actuator_message(0, [100.0] * 4, 1000.0, True, True)
    bad = [(odo, (42, PLANT_COMPID)), (odo, (sysid, 1)), (odo, GCS_IDS), (nan_odo, (42, PLANT_COMPID)),
           (act, (42, 1)), (aftc.MAVLink_command_ack_message(INJECT, 0, 0, 0, sysid, 1), (42, PLANT_COMPID)),
           (aftc.MAVLink_statustext_message(aftc.MAV_SEVERITY_WARNING, b"not the plant"), (42, PLANT_COMPID))]
    return bad, bad


def plant_junk_templates(sysid: int) -> tuple[list, list]:
    """For the plant: actuators from another system, stale actuators (a time_usec that is
    never the plant's), fault commands with motors / losses that do not exist."""
    plant = (sysid, PLANT_COMPID)
    act = actuator_message(0, [500.0] * 4, 1000.0, True, True)
    stale = actuator_message(1 << 62, [0.0] * 4, 1000.0, False, True)
    bad = [(act, (42, 1)), (act, GCS_IDS), (stale, (sysid, 1)),
           (_command(plant, INJECT, 9, 0.5), GCS_IDS), (_command(plant, INJECT, 1, NAN), GCS_IDS),
           (_command(plant, INJECT, 2, 5.0, 0, -1), GCS_IDS), (_command(plant, INJECT, NAN, INF, NAN), GCS_IDS),
           (_command(plant, aftc.MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS, 17), GCS_IDS),
           (_command(plant, aftc.MAV_CMD_INJECT_FAILURE, 99, 99, 99), GCS_IDS),
           (_command(plant, 39999), GCS_IDS), (_command((42, PLANT_COMPID), INJECT, 1, 1.0), GCS_IDS)]
    return bad, bad


def junk(rng: random.Random, n: int, templates: tuple[list, list]) -> list[bytes]:
    """n datagrams: random bytes (0..300), truncated frames, flipped CRCs, unknown ids,
    protocol-bad messages, each about a fifth."""
    valid, bad = ([_frame(*t) if isinstance(t, tuple) else _frame(t) for t in ts] for ts in templates)
    out = []
    for k in range(n):
        kind = k % 5
        if kind == 0:
            out.append(rng.randbytes(rng.randint(0, 300)))
        elif kind == 1:
            f = rng.choice(valid)
            out.append(f[:rng.randrange(1, len(f))])
        elif kind == 2:
            f = bytearray(rng.choice(valid))
            f[rng.choice((-1, -2))] ^= rng.randrange(1, 256)
            out.append(bytes(f))
        elif kind == 3:
            out.append(_unknown_id_frame(rng, rng.choice(valid)))
        else:
            out.append(rng.choice(bad))
    rng.shuffle(out)
    return out


def blast(targets: dict[str, tuple[list[bytes], tuple[str, int]]], rate_hz: float) -> dict[str, int]:
    """Send each target's datagrams, interleaved, at about rate_hz per target, from one
    plain socket; returns how many went out per target."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sent = dict.fromkeys(targets, 0)
    chunk = 25
    try:
        t0 = time.monotonic()
        n = max(len(d) for d, _ in targets.values())
        for i in range(0, n, chunk):
            for name, (datagrams, addr) in targets.items():
                for d in datagrams[i:i + chunk]:
                    try:
                        sock.sendto(d, addr)
                        sent[name] += 1
                    except OSError:         # ICMP unreachable of an earlier datagram, buffer full
                        pass
            ahead = t0 + (i + chunk) / rate_hz - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
    finally:
        sock.close()
    return sent


SUMMARY_LINK = re.compile(r"(\w+): rx (\d+) tx (\d+) bad (\d+) badsig (\d+) unknown (\d+) foreign (\d+)")


def link_counters(summary: str) -> dict[str, dict[str, int]]:
    """The per-link counters of the autopilot's exit summary."""
    return {m[1]: dict(zip(("rx", "tx", "bad", "badsig", "unknown", "foreign"), map(int, m.groups()[1:])))
            for m in SUMMARY_LINK.finditer(summary)}


def plant_counters(summary: str) -> dict[str, float]:
    """Sim time and the integer counters of the plant's exit summary."""
    m = re.search(r"stopped \(([^)]*)\) at t=([\d.]+) s: (.*)$", summary.strip())
    assert m, summary
    out: dict[str, float] = {"why": m[1], "time_s": float(m[2])}
    out |= {k: int(v) for k, v in re.findall(r"(\w+) (\d+)(?=,|$)", m[3])}
    return out


# ---- small helpers over the harness -------------------------------------------------------

def drain(s, limit_s: float = 5.0) -> None:
    """Drop what the GCS connection has buffered (telemetry never pauses: until empty)."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline and s.conn.recv_match(blocking=False) is not None:
        pass


def ask(s, send, kind, cond=None, tries: int = 3, timeout: float = 2.0):
    """send(), then the first `kind` of our vehicle satisfying cond; resent up to tries
    times (a datagram can be lost, or its frame spoiled by a truncated one before it)."""
    for _ in range(tries):
        send()
        m = s.recv(kind, timeout=timeout, cond=cond)
        if m is not None:
            return m
    return None


def statustext(s, text: str, timeout: float = 5.0):
    return s.recv("STATUSTEXT", timeout=timeout, cond=lambda m: m.text == text)


def ends_within(proc: subprocess.Popen, sig: int | None, bound: float) -> float:
    """Send sig (None: just wait) and return how long the process took to end (fails
    after bound + 5 s, leaving it to the harness to kill)."""
    t0 = time.monotonic()
    if sig is not None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=bound + 5.0)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{proc.args[2]} did not end {bound + 5:.0f} s after signal {sig}")
    return time.monotonic() - t0


def end_times(procs: list[subprocess.Popen], t0: float, limit: float) -> list[float]:
    """When each process ended, in s after t0 (polled every 10 ms; fails after limit)."""
    ended: dict[int, float] = {}
    while len(ended) < len(procs):
        for i, proc in enumerate(procs):
            if i not in ended and proc.poll() is not None:
                ended[i] = time.monotonic() - t0
        if time.monotonic() - t0 > limit:
            pytest.fail(f"not ended {limit:.0f} s after the signal: "
                        f"{[p.args[2] for i, p in enumerate(procs) if i not in ended]}")
        time.sleep(0.01)
    return [ended[i] for i in range(len(procs))]


def takeoff(s, altitude: float = 3.0) -> None:
    """Arm and climb (NAV_TAKEOFF arms a disarmed vehicle), until above 1.5 m, heartbeating
    at 5 Hz as a ground station does (a test with a short FS_GCS_TIMEOUT would otherwise see
    the link-loss failsafe land it mid-climb on a slow machine, as CI once did)."""
    assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, altitude) == ACCEPTED
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        s.heartbeat()
        if s.recv("LOCAL_POSITION_NED", timeout=0.2, cond=lambda m: -m.z > 1.5) is not None:
            return
    raise AssertionError("not above 1.5 m within 20 s of NAV_TAKEOFF")


def param_value(s, name: str):
    m = ask(s, lambda: s.conn.mav.param_request_read_send(s.sysid, 1, name.encode(), -1),
            "PARAM_VALUE", cond=lambda m: m.param_id == name)
    return None if m is None else m.param_value


def assert_summary(log: tuple[int, str], prog: str) -> str:
    """Exit code 0, one summary line from prog on stderr, no traceback; the summary."""
    code, err = log
    assert code == 0, err
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith(f"{prog}: ")]
    assert lines and (lines[-1].startswith("aftc-autopilot: periods") or "stopped" in lines[-1]), err
    return lines[-1]


class Track:
    """LOCAL_POSITION_NED against the reference (POSITION_TARGET_LOCAL_NED) of the same
    moment (within 50 ms of simulated time): tracking error and distance from the helix axis."""

    def __init__(self) -> None:
        self.target = None
        self.samples: list[tuple[float, float, float]] = []     # (sim s, error m, radius m)

    def feed(self, m) -> None:
        if m.get_type() == "POSITION_TARGET_LOCAL_NED":
            self.target = m
        elif m.get_type() == "LOCAL_POSITION_NED" and self.target is not None \
                and abs(m.time_boot_ms - self.target.time_boot_ms) <= 50:
            t = self.target
            self.samples.append((m.time_boot_ms * 1e-3, math.dist((m.x, m.y, m.z), (t.x, t.y, t.z)),
                                 math.dist((m.x, m.y), HELIX_CENTRE_NED)))


# ---- 1. bad input during a flight ---------------------------------------------------------

def test_bad_datagrams_on_every_port_during_a_lockstep_flight(tmp_path):
    rng = random.Random(20240601)
    (plant_port,) = free_ports(1)
    lo = "127.0.0.1"
    with sitl(tmp_path, sim_args=HELIX_START + ("--bind", f"{lo}:{plant_port}")) as s:
        p, sysid = s.ports, s.sysid
        targets = {"gcs": (junk(rng, 10_000, gcs_junk_templates(sysid)), (lo, p["gcs_bind"])),
                   "api": (junk(rng, 10_000, gcs_junk_templates(sysid)), (lo, p["api_bind"])),
                   "hil": (junk(rng, 10_000, hil_junk_templates(sysid)), (lo, p["hil"])),
                   "plant": (junk(rng, 10_000, plant_junk_templates(sysid)), (lo, plant_port))}
        s.heartbeat()
        items = helix_mission(duration_s=HELIX_S)        # long enough to be flying it at the end
        assert s.upload(items, timeout=30.0) == aftc.MAV_MISSION_ACCEPTED
        assert s.command(aftc.MAV_CMD_MISSION_START, 0, 0) == ACCEPTED
        assert s.command(ARM, 1) == ACCEPTED
        assert s.wait_sim_time(5.0, timeout=20.0) is not None

        # 40 000 bad datagrams, about 2000 a second to each port, while the helix is flown
        sent: dict[str, int] = {}
        blaster = threading.Thread(target=lambda: sent.update(blast(targets, rate_hz=2000.0)), daemon=True)
        blaster.start()
        track = Track()
        deadline = time.monotonic() + 60.0
        while blaster.is_alive() and time.monotonic() < deadline:
            m = s.recv(["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"], timeout=5.0)
            assert m is not None, "telemetry stopped under the bad input"
            track.feed(m)
        blaster.join(timeout=10.0)
        assert not blaster.is_alive()
        assert sent == dict.fromkeys(targets, 10_000)
        assert s.autopilot.poll() is None and s.sim.poll() is None
        during = track.samples
        assert len(during) >= 10, during
        t_first, t_last = during[0][0], during[-1][0]
        assert t_last - t_first > 2.0, (t_first, t_last)             # sim time went on
        worst = max(e for _, e, _ in during)
        assert worst < 0.5, worst                                   # on the reference (~3 cm nominal)
        assert all(abs(r - HELIX_RADIUS) < 0.5 for _, _, r in during)   # and the reference on the helix
        after = s.wait_sim_time(t_last + 2.0, timeout=20.0)
        assert after is not None

        # the protocols' answers, asked once the storm is over
        time.sleep(0.5)
        drain(s)
        assert param_value(s, "SMC_R_K") == 200.0                 # the storm's PARAM_SETs all refused
        for value, reason in ((NAN, "NaN"), (INF, "infinite"), (1e9, "out of range [0, 10000]")):
            assert s.set_param("SMC_P_K", value) == 200.0           # PARAM_VALUE with the old value
            assert statustext(s, f"SMC_P_K refused: {reason}") is not None
        mission = aftc.MAV_MISSION_TYPE_MISSION
        ack = ask(s, lambda: s.conn.mav.mission_count_send(sysid, 1, 65535, mission), "MISSION_ACK")
        assert ack is not None and ack.type == aftc.MAV_MISSION_NO_SPACE
        req = ask(s, lambda: s.conn.mav.mission_count_send(sysid, 1, 2, mission), "MISSION_REQUEST_INT")
        assert req is not None and req.seq == 0
        out_of_sequence = items[2].to_message((sysid, 1))
        out_of_sequence.seq = 1
        s.conn.mav.send(out_of_sequence)
        answers = []               # re-requests of item 0 (at once, then on the protocol's timer)
        t_end = time.monotonic() + 0.3
        while (m := s.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], timeout=max(0.01, t_end - time.monotonic()))):
            answers.append((m.get_type(), m.seq if m.get_type() == "MISSION_REQUEST_INT" else m.type))
        requests = [seq for kind, seq in answers if kind == "MISSION_REQUEST_INT"]
        assert requests and set(requests) == {0}, answers          # ignored: item 0 asked again
        assert ("MISSION_ACK", aftc.MAV_MISSION_ACCEPTED) not in answers
        s.conn.mav.mission_ack_send(sysid, 1, aftc.MAV_MISSION_OPERATION_CANCELLED, mission)
        current = s.recv("MISSION_CURRENT", timeout=5.0, cond=lambda m: m.total == len(items))
        assert current is not None                                   # the helix is still the mission
        assert s.command(ARM, NAN) == DENIED
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 1e9) == DENIED
        assert s.command(aftc.MAV_CMD_DO_SET_MODE, 1, 1e9, -3) == DENIED
        assert s.command(aftc.MAV_CMD_DO_SET_MODE, NAN, 4, 6) == DENIED
        assert s.command(INJECT, 9, 0.5) == DENIED                  # answered by the plant
        assert s.command(INJECT, 1, NAN) == DENIED
        assert s.command(39999, 1, 2, 3) == UNSUPPORTED
        now = s.sim_time()
        hb = s.recv("HEARTBEAT", timeout=5.0)
        assert hb.base_mode & ARMED_FLAG
        if now < HELIX_S - 10.0:                                   # no storm message changed the mode
            assert hb.custom_mode == modes.custom_mode_of("mission")

        # MISSION_COUNT 0 is a valid clear: the vehicle leaves the mission and holds where it is
        ack = ask(s, lambda: s.conn.mav.mission_count_send(sysid, 1, 0, mission), "MISSION_ACK")
        assert ack is not None and ack.type == aftc.MAV_MISSION_ACCEPTED
        hb = s.recv("HEARTBEAT", timeout=5.0, cond=lambda m: m.custom_mode == modes.custom_mode_of("hold"))
        assert hb is not None and hb.base_mode & ARMED_FLAG
        t_hold = s.sim_time()
        track = Track()
        while (m := s.recv(["LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"], timeout=5.0)) is not None:
            track.feed(m)
            if track.samples and track.samples[-1][0] > t_hold + 3.0:
                break
        assert track.samples and track.samples[-1][0] > t_hold + 3.0
        assert max(e for _, e, _ in track.samples) < 0.5
        assert s.autopilot.poll() is None and s.sim.poll() is None

    ap = link_counters(assert_summary(s.logs["autopilot"], "aftc-autopilot"))
    plant = plant_counters(assert_summary(s.logs["sim"], "aftc-sim"))
    print("autopilot", ap, "\nplant", plant)
    for link in ("gcs", "api", "hil"):
        for counter in ("bad", "unknown", "foreign"):
            assert ap[link][counter] > 0, (link, counter, ap)
        assert ap[link]["badsig"] == 0
    for counter in ("bad_datagrams", "foreign", "stale"):
        assert plant[counter] > 0, (counter, plant)


# ---- 2. SIGINT and SIGTERM ----------------------------------------------------------------

SIGNAL_BOUND_S = 2.0


@pytest.mark.parametrize("module,program", [("firmware_py.autopilot", "aftc-autopilot"),
                                            ("sim_bridge.hil.sim_process", "aftc-sim")])
def test_sigterm_during_start_up_is_one_line_and_status_0(tmp_path, module, program):
    """SIGTERM at moments of the start-up (imports, kernel loading, the shell not yet
    serving, serving): exit status 0 and one line on stderr, never a traceback. (Not within
    the interpreter's own first ~0.1 s, before any line of ours runs: the default action.)"""
    instance = "41" if program == "aftc-autopilot" else "43"      # the two may run at once
    for k, delay in enumerate((0.3, 0.6, 1.0, 1.6)):
        err = tmp_path / f"{k}.err"
        with err.open("w") as f:
            proc = subprocess.Popen([sys.executable, "-m", module, "--instance", instance, "--lockstep",
                                     *(("--data-dir", str(tmp_path / f"d{k}")) if program == "aftc-autopilot" else ())],
                                    cwd=ROOT, stdout=subprocess.DEVNULL, stderr=f)
            try:
                time.sleep(delay)
                proc.send_signal(signal.SIGTERM)
                code = proc.wait(timeout=20)
            finally:
                if proc.poll() is None:          # it hung: no process left behind
                    proc.kill()
                    proc.wait(timeout=10)
        text = err.read_text()
        lines = text.strip().splitlines()
        assert code == 0 and "Traceback" not in text and len(lines) == 1, (delay, code, text)
        assert lines[0].startswith(f"{program}: "), (delay, text)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signals_end_each_process_cleanly_idle_and_in_flight(tmp_path, sig):
    params = tmp_path / "ap0" / "params.json"
    # idle (disarmed on the ground): a parameter changed, then the autopilot, then the plant
    with sitl(tmp_path) as s:
        assert s.set_param("SMC_R_K", 150.0) == 150.0
        assert json.loads(params.read_text())["params"]["SMC_R_K"] == 150.0
        assert s.sim_time() is not None
        idle_ap = ends_within(s.autopilot, sig, SIGNAL_BOUND_S)
        assert s.sim.poll() is None                  # the plant waits for an autopilot
        idle_sim = ends_within(s.sim, sig, SIGNAL_BOUND_S)
    assert idle_ap < SIGNAL_BOUND_S and idle_sim < SIGNAL_BOUND_S, (idle_ap, idle_sim)
    assert_summary(s.logs["autopilot"], "aftc-autopilot")
    assert plant_counters(assert_summary(s.logs["sim"], "aftc-sim"))["why"] == sig.name
    saved = json.loads(params.read_text())                      # intact JSON, the new value
    assert saved["version"] == 1 and saved["params"]["SMC_R_K"] == 150.0
    assert sorted(f.name for f in params.parent.iterdir()) == ["params.json"]   # no temp file left

    # restarted on the same data dir: the value is read back; then both signalled in flight
    with sitl(tmp_path) as s:
        assert param_value(s, "SMC_R_K") == 150.0
        takeoff(s)
        t1 = s.sim_time()
        t2 = s.wait_sim_time(t1 + 1.0, timeout=10.0)
        assert t2 is not None                        # flying, the lockstep clock running
        t0 = time.monotonic()
        s.autopilot.send_signal(sig)
        s.sim.send_signal(sig)
        flight_ap, flight_sim = end_times([s.autopilot, s.sim], t0, SIGNAL_BOUND_S + 5.0)
    print(f"{sig.name}: idle autopilot {idle_ap:.3f} s, plant {idle_sim:.3f} s; "
          f"in flight autopilot {flight_ap:.3f} s, plant {flight_sim:.3f} s")
    assert flight_ap < SIGNAL_BOUND_S and flight_sim < SIGNAL_BOUND_S, (flight_ap, flight_sim)
    assert_summary(s.logs["autopilot"], "aftc-autopilot")
    sim = plant_counters(assert_summary(s.logs["sim"], "aftc-sim"))
    assert sim["why"] == sig.name and sim["time_s"] >= t2
    assert json.loads(params.read_text())["params"]["SMC_R_K"] == 150.0


# ---- 3. two instances side by side --------------------------------------------------------

def _sources(conn, window_s: float) -> tuple[set[int], set[int], int]:
    """(system ids of HEARTBEATs, of any message, message count) read off conn for window_s."""
    heartbeats, systems, n = set(), set(), 0
    deadline = time.monotonic() + window_s
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.2)
        if m is None or m.get_type() == "BAD_DATA":
            continue
        n += 1
        systems.add(m.get_srcSystem())
        if m.get_type() == "HEARTBEAT":
            heartbeats.add(m.get_srcSystem())
    return heartbeats, systems, n


def test_two_instances_fly_at_once_without_crosstalk(tmp_path):
    fault_at = 5.0
    with sitl(tmp_path, instance=0) as a, \
            sitl(tmp_path, instance=1, sim_args=("--fault", f"2:0.4@{fault_at:g}")) as b:
        assert (a.sysid, b.sysid) == (1, 2)
        assert a.data_dir != b.data_dir
        for s in (a, b):
            s.heartbeat()
            takeoff(s)
        for s in (a, b):
            heartbeats, systems, n = _sources(s.conn, 1.5)
            assert n > 20 and heartbeats == {s.sysid} and systems == {s.sysid}, (s.sysid, heartbeats, systems)

        # instance 1's plant loses 40 % of motor 2: detected and isolated there only
        det = b.recv("AFTC_FAULT_STATUS", timeout=40.0, cond=lambda m: m.detected and m.isolated_mask & 0b0010)
        assert det is not None
        assert det.isolated_mask == 0b0010 and fault_at <= det.detection_time < fault_at + 2.0
        later = b.recv("AFTC_FAULT_STATUS", timeout=20.0,
                       cond=lambda m: m.time_usec * 1e-6 > det.detection_time + 2.0)
        assert later is not None and later.detected and later.isolated_mask == 0b0010
        assert 0.3 < later.loss_estimate[1] < 0.5 and max(later.loss_estimate[j] for j in (0, 2, 3)) < 0.1
        truth = b.recv("AFTC_PLANT_TRUTH", timeout=10.0, cond=lambda m: m.time_usec > det.time_usec)
        assert truth is not None and truth.effectiveness[1] == pytest.approx(0.6, abs=1e-6)
        t_b = det.time_usec * 1e-6
        assert a.wait_sim_time(t_b + 3.0, timeout=40.0) is not None
        drain(a)
        for _ in range(10):
            st = a.recv("AFTC_FAULT_STATUS", timeout=5.0)
            assert st is not None and st.time_usec * 1e-6 > t_b
            assert st.detected == 0 and st.isolated_mask == 0 and max(st.loss_estimate) < 0.05
        truth = a.recv("AFTC_PLANT_TRUTH", timeout=10.0)
        assert truth is not None and list(truth.effectiveness) == [1.0] * 4
        for s in (a, b):
            lp = s.recv("LOCAL_POSITION_NED", timeout=5.0)
            assert lp is not None and -lp.z > 2.0                  # both still flying
            heartbeats, systems, _ = _sources(s.conn, 1.0)
            assert heartbeats == {s.sysid} and systems == {s.sysid}
    for s in (a, b):
        assert_summary(s.logs["autopilot"], "aftc-autopilot")
        assert_summary(s.logs["sim"], "aftc-sim")


def test_default_ports_of_instance_1(tmp_path):
    """The port scheme without flags: computed by the CLI always, and really used when the
    ports are free on this machine (someone else's 14550 must not fail the suite)."""
    from firmware_py.autopilot import Shell, parse_args
    from sim_bridge.hil import sim_process

    shell = Shell(parse_args(["--instance", "1", "--lockstep", "--data-dir", str(tmp_path / "d")]))
    assert shell.sysid == 2
    assert shell.gcs_bind == ("127.0.0.1", 18571) and shell.gcs_peer == ("127.0.0.1", 14550)
    assert shell.api_bind == ("127.0.0.1", 14581) and shell.api_peer == ("127.0.0.1", 14541)
    assert shell.hil_bind == ("127.0.0.1", 4561)
    sim_args = sim_process._parser().parse_args(["--instance", "1", "--lockstep"])
    assert sim_args.autopilot is None and sim_args.instance == 1     # main() sends to HIL_PORT + 1
    assert sim_process.HIL_PORT + sim_args.instance == 4561
    from gcs_scripts.sitl.processes import default_ports          # what `aftc sitl` starts them with
    assert default_ports(1) == {"gcs": 14550, "gcs_bind": 18571, "api": 14541, "api_bind": 14581, "hil": 4561}

    probes = []
    try:
        for port in (18571, 14581, 4561, 14550):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            probes.append(sock)
            sock.bind(("127.0.0.1", port))
    except OSError as err:
        print(f"default ports: one is taken here ({err}), checked as computed only")
        return
    finally:
        for sock in probes:
            sock.close()
    from gcs_scripts.link.connection import connect
    conn = connect("udpin:127.0.0.1:14550")
    ap = subprocess.Popen([sys.executable, "-m", "firmware_py.autopilot", "--instance", "1", "--lockstep",
                           "--data-dir", str(tmp_path / "d")], cwd=ROOT,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sim = subprocess.Popen([sys.executable, "-m", "sim_bridge.hil.sim_process", "--instance", "1", "--lockstep"],
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        seen = set()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not {"HEARTBEAT", "LOCAL_POSITION_NED"} <= seen:
            if ap.poll() is not None:
                break
            m = conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED"], blocking=True, timeout=0.5)
            if m is not None and m.get_srcSystem() == 2:   # every vehicle on default ports sends to 14550
                seen.add(m.get_type())
    finally:
        for proc in (sim, ap):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        errs = [proc.communicate(timeout=10)[1] for proc in (sim, ap)]
        conn.close()
    if ap.returncode == 2 and "cannot bind" in errs[1]:
        print(f"default ports: taken meanwhile ({errs[1].strip()}), checked as computed only")
        return
    assert seen == {"HEARTBEAT", "LOCAL_POSITION_NED"}, errs     # the plant found 4561 by itself
    assert (ap.returncode, sim.returncode) == (0, 0), errs
    print("default ports: flown on 18571 / 14581 / 4561, GCS on 14550")


# ---- 4. bad command lines -----------------------------------------------------------------

def _bad_argument_cases(tmp_path: Path, busy: str) -> dict[str, list[str]]:
    gains = tmp_path / "gains"
    gains.mkdir(exist_ok=True)
    (gains / "dir.json").mkdir(exist_ok=True)                     # exists, cannot be read
    (gains / "broken.json").write_text("{not json")
    (gains / "shape.json").write_text("123")                       # JSON, not an object
    (gains / "fields.json").write_text('{"c": [1, 2, 3, 4]}')      # an object, gains missing
    free = [f"127.0.0.1:{p}" for p in free_ports(2)]
    return {
        "instance negative": ["--instance", "-1"],
        "instance not a number": ["--instance", "abc"],
        "instance too big": ["--instance", "100"],
        "speedup 0": ["--speedup", "0"],
        "speedup nan": ["--speedup", "nan"],
        "lockstep and speedup": ["--lockstep", "--speedup", "2"],
        "gcs nonsense": ["--gcs", "nonsense"],
        "gcs port too big": ["--gcs", "127.0.0.1:70000"],
        "unknown parameter": ["--param", "UNKNOWN=1"],
        "parameter nan": ["--param", "SMC_R_K=nan"],
        "parameter out of range": ["--param", "SMC_R_K=1e9"],
        "parameter without value": ["--param", "SMC_R_K"],
        "home latitude 100": ["--home", "100,0,0"],
        "home not numbers": ["--home", "north,east,up"],
        "gains: a directory": ["--gains", str(gains / "dir.json")],
        "gains: broken JSON": ["--gains", str(gains / "broken.json")],
        "gains: not an object": ["--gains", str(gains / "shape.json")],
        "gains: fields missing": ["--gains", str(gains / "fields.json")],
        "gains: no such file": ["--gains", str(gains / "missing.json")],
        "gcs-bind in use": ["--gcs-bind", busy, "--api-bind", free[0], "--hil-bind", free[1]],
        "hil-bind in use": ["--gcs-bind", free[0], "--api-bind", free[1], "--hil-bind", busy],
        "cpu not a number": ["--cpu", "one"],
        "cpu not ours": ["--cpu", "4096"],
        "unknown flag": ["--frobnicate"],
    }


def _one_line_exit_2(code, out: str, err: str) -> bool:
    lines = err.splitlines()
    return (code == 2 and len(lines) == 1 and lines[0].startswith("aftc-autopilot: ")
            and "Traceback" not in err and not out)


@pytest.fixture
def busy_port():
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    yield f"127.0.0.1:{taken.getsockname()[1]}"
    taken.close()


def test_bad_autopilot_arguments_are_one_line_and_exit_2(tmp_path, busy_port, capsys):
    """Each case through the CLI's main() (the shell's own code, with its stderr); a few of
    them again as real processes below."""
    from firmware_py.autopilot import main
    wrong = {}
    for name, args in _bad_argument_cases(tmp_path, busy_port).items():
        try:
            code = main([*args, "--data-dir", str(tmp_path / "d")])
        except SystemExit as exit_:
            code = exit_.code
        out, err = capsys.readouterr()
        if not _one_line_exit_2(code, out, err):
            wrong[name] = (code, out, err)
        elif name.endswith("in use"):               # the address and the reason, on that one line
            assert busy_port in err and "in use" in err, err
    assert not wrong, wrong


def test_bad_autopilot_arguments_as_processes(tmp_path, busy_port):
    cases = _bad_argument_cases(tmp_path, busy_port)
    chosen = ("speedup 0", "parameter nan", "gains: not an object", "gcs-bind in use")
    procs = {name: subprocess.Popen([sys.executable, "-m", "firmware_py.autopilot", *cases[name],
                                     "--data-dir", str(tmp_path / "d")],
                                    cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in chosen}
    wrong = {}
    for name, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        if not _one_line_exit_2(proc.returncode, out, err):
            wrong[name] = (proc.returncode, out, err[-500:])
    assert not wrong, wrong


# ---- 5. failsafes -------------------------------------------------------------------------

EMERGENCY, ACTIVE, STANDBY = aftc.MAV_STATE_EMERGENCY, aftc.MAV_STATE_ACTIVE, aftc.MAV_STATE_STANDBY
CONTROL = (aftc.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | aftc.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | aftc.MAV_SYS_STATUS_SENSOR_YAW_POSITION | aftc.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | aftc.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)


def kill_plant(s) -> float:
    """SIGKILL the plant (no goodbye, its states just stop); the monotonic time of the kill."""
    s.sim.kill()
    t_kill = time.monotonic()
    assert ends_within(s.sim, None, 5.0) < 5.0
    return t_kill


@pytest.mark.parametrize("action,lockstep", [("motors_off", True), ("hold_command", True),
                                             pytest.param("motors_off", False, marks=pytest.mark.alone)],
                         ids=["motors_off-lockstep", "hold_command-lockstep", "motors_off-realtime"])
def test_plant_killed_in_a_hover_is_an_emergency_while_lost(tmp_path, action, lockstep):
    """What docs/mavlink.md promises a ground station that missed the STATUSTEXT (a second
    one, on the API link, reads only what repeats): EMERGENCY in every heartbeat while the
    plant is lost, with either FS_PLANT_ACTION, and SYS_STATUS's sensors and control
    unhealthy. Motors off disarms; its emergency ends when a plant is back (STANDBY). In
    real time once (the loss is timed on the wall clock either way)."""
    armed_while_lost = action == "hold_command"
    with sitl(tmp_path, lockstep=lockstep, ap_args=("--param", f"FS_PLANT_ACTION={action}")) as s:
        api = s.ground_station("api")
        try:
            s.heartbeat()
            takeoff(s)
            hb = recv_from(api, s.sysid, "HEARTBEAT", timeout=10.0)
            assert hb.base_mode & ARMED_FLAG and hb.system_status == ACTIVE
            st = recv_from(api, s.sysid, "SYS_STATUS", timeout=10.0)
            assert st.onboard_control_sensors_health & (SENSORS | CONTROL) == SENSORS | CONTROL
            t_kill = kill_plant(s)
            lost = statustext(s, "Plant state lost", timeout=10.0)
            assert lost is not None and lost.severity == aftc.MAV_SEVERITY_EMERGENCY
            t_lost = time.monotonic() - t_kill
            if not armed_while_lost:        # (armed: the three heartbeats below say it still is)
                assert statustext(s, "Disarmed", timeout=5.0) is not None
            hb = recv_from(api, s.sysid, "HEARTBEAT", timeout=10.0, cond=lambda m: m.system_status == EMERGENCY)
            assert hb is not None
            beats = [recv_from(api, s.sysid, "HEARTBEAT", timeout=5.0) for _ in range(3)]   # 1 Hz: ~3 s
            assert all(b is not None and b.system_status == EMERGENCY for b in beats), beats
            assert all(bool(b.base_mode & ARMED_FLAG) == armed_while_lost for b in beats), beats
            st = recv_from(api, s.sysid, "SYS_STATUS", timeout=10.0)
            assert st is not None and st.onboard_control_sensors_health & (SENSORS | CONTROL) == 0
            assert st.onboard_control_sensors_present & (SENSORS | CONTROL) == SENSORS | CONTROL
            # nothing hangs: the autopilot answers, refuses to arm without a plant, streams on
            assert param_value(s, "FS_PLANT_ACTION") == int(armed_while_lost)
            assert s.autopilot.poll() is None
            if not armed_while_lost:
                assert s.command(ARM, 1) == DENIED
                # a plant again: disarmed with its state, nothing left to be in emergency about
                s.start_another_sim()
                assert statustext(s, "Plant state regained", timeout=20.0) is not None
                hb = recv_from(api, s.sysid, "HEARTBEAT", timeout=10.0,
                               cond=lambda m: m.system_status != EMERGENCY)
                assert hb is not None and hb.system_status == STANDBY and not hb.base_mode & ARMED_FLAG
                st = recv_from(api, s.sysid, "SYS_STATUS", timeout=10.0,
                               cond=lambda m: m.onboard_control_sensors_health & SENSORS)
                assert st is not None
        finally:
            api.close()
    print(f"{action}: plant state lost reported {t_lost:.2f} s after the kill")
    assert 0.4 < t_lost < 5.0                          # FS_PLANT_TIMEOUT 0.5 s of wall time
    assert s.logs["sim"][0] == -signal.SIGKILL
    assert all(proc.poll() is not None for proc in s.restarted)
    assert_summary(s.logs["autopilot"], "aftc-autopilot")


HOLD_ALT = 5.0


def test_restarted_plant_is_taken_back_to_the_hold(tmp_path):
    """A hover at 5 m, the plant killed and a new one started on the ground (its clock
    from 0 again): the autopilot takes it from there, afresh, and flies back to the point
    it held without overshooting it by 0.5 m, the heartbeat ACTIVE again. In lockstep:
    tests/unit/firmware_py/test_node.py flies the real-time restart on an exact schedule."""
    lockstep = True
    with sitl(tmp_path, lockstep=lockstep) as s:   # FS_PLANT_ACTION: hold the command
        s.heartbeat()
        takeoff(s, HOLD_ALT)
        hold = modes.custom_mode_of("hold")
        assert s.recv("HEARTBEAT", timeout=30.0, cond=lambda m: m.custom_mode == hold) is not None
        target = s.recv("POSITION_TARGET_LOCAL_NED", timeout=10.0)
        held = (target.x, target.y, target.z)
        assert abs(-target.z - HOLD_ALT) < 1e-3 and abs(target.vz) < 1e-3
        kill_plant(s)
        assert statustext(s, "Plant state lost", timeout=10.0) is not None
        s.start_another_sim(("--start", "2,1,0,0.3"))        # elsewhere on the ground, yawed
        assert statustext(s, "Plant state regained", timeout=20.0) is not None
        samples, texts = [], []                              # (vehicle time s, altitude m, at the hold)
        deadline = time.monotonic() + 120.0

        def settled() -> bool:    # 4 s at the hold, at least 8 s after the new start, or 15 s
            span = samples[-1][0] - samples[0][0] if samples else 0.0
            return span >= 15.0 or span >= 8.0 and all(ok for ti, _, ok in samples if ti > samples[-1][0] - 4.0)

        while time.monotonic() < deadline and not settled():
            m = s.recv(["LOCAL_POSITION_NED", "STATUSTEXT"], timeout=5.0)
            assert m is not None, texts
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            else:
                samples.append((m.time_boot_ms * 1e-3, -m.z, math.dist((m.x, m.y, m.z), held) < 0.1))
        hb = s.recv("HEARTBEAT", timeout=10.0, cond=lambda m: m.system_status == ACTIVE)
        assert hb is not None and hb.base_mode & ARMED_FLAG and hb.custom_mode == hold, (hb, texts)
    t, alts, _ = zip(*samples)
    top = max(alts)
    print(f"{'lockstep' if lockstep else 'real time'}: after the restart lowest {min(alts):.2f} m, "
          f"highest {top:.4f} m: {top - HOLD_ALT:+.4f} m over the {HOLD_ALT} m hold")
    assert t[-1] - t[0] >= 8.0 and min(alts) < 0.5        # the new plant did start on the ground
    assert all(b >= a for a, b in zip(t, t[1:]))            # vehicle time never went back
    assert top <= HOLD_ALT + 0.5
    assert all(ok for ti, _, ok in samples if ti > t[-1] - 4.0), ("not back at the hold, or not staying", texts)
    assert all(proc.poll() is not None for proc in s.restarted)


@pytest.mark.alone                         # heartbeats at 5 Hz against a 1 s timeout
def test_gcs_heartbeat_lost_in_flight_lands(tmp_path):
    land, hold = modes.custom_mode_of("land"), modes.custom_mode_of("hold")
    with sitl(tmp_path, ap_args=("--param", "FS_GCS_TIMEOUT=1", "--param", "FS_GCS_ACTION=2")) as s:
        s.heartbeat()
        takeoff(s)
        # heartbeats at 5 Hz for 3 s of wall time, and until a HEARTBEAT and a vehicle time
        # have come after them (bounded): the link is up, the vehicle holds. Read while still
        # heartbeating: a read after the silence began would discard the text awaited below.
        t_end = time.monotonic() + 3.0
        texts, hb, t_up = [], None, None
        while time.monotonic() < t_end or hb is None or t_up is None:
            assert time.monotonic() < t_end + 20.0, "no HEARTBEAT or AFTC_FAULT_STATUS while heartbeating"
            s.heartbeat()
            t_last_heartbeat = time.monotonic()
            m = s.recv(["STATUSTEXT", "HEARTBEAT", "AFTC_FAULT_STATUS"], timeout=0.2)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
            elif m.get_type() == "HEARTBEAT":
                hb = m if time.monotonic() >= t_end - 1.0 else hb
            else:
                t_up = m.time_usec * 1e-6
        assert not [t for t in texts if t.startswith("GCS link lost")], texts
        assert hb.custom_mode == hold and hb.base_mode & ARMED_FLAG
        # then silence
        lost = statustext(s, "GCS link lost: land", timeout=10.0)
        assert lost is not None
        t_lost = time.monotonic() - t_last_heartbeat
        hb = s.recv("HEARTBEAT", timeout=5.0, cond=lambda m: m.custom_mode == land)
        assert hb is not None
        lp = s.recv("LOCAL_POSITION_NED", timeout=10.0, cond=lambda m: -m.z < 0.5)   # coming down
        assert lp is not None and lp.time_boot_ms * 1e-3 > t_up
        assert statustext(s, "Landing detected, disarmed", timeout=20.0) is not None
    print(f"GCS link loss reported {t_lost:.2f} s after the last heartbeat")
    assert 0.8 < t_lost < 5.0                          # FS_GCS_TIMEOUT 1 s of wall time
    assert_summary(s.logs["autopilot"], "aftc-autopilot")
