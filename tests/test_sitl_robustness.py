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
from gcs_scripts.missions import helix_mission
from sitl import ROOT, free_ports, sitl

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


# ---- bad datagrams -----------------------------------------------------------------------

def _frame(msg, ids=GCS_IDS, seq: int = 0) -> bytes:
    mav = aftc.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
    mav.seq = seq
    return msg.pack(mav)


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
    m = re.search(r"stopped \((\w+)\) at t=([\d.]+) s: (.*)$", summary.strip())
    assert m, summary
    out: dict[str, float] = {"why": m[1], "time_s": float(m[2])}
    out |= {k: int(v) for k, v in re.findall(r"(\w+) (\d+)(?=,|$)", m[3])}
    return out
