"""aftc-sim: the plant (pure), its HIL server on a fake clock, and the process over real UDP.

The process tests play the autopilot with pymavlink over a plain UDP socket on
127.0.0.1 (ports chosen free by the OS); every wait is bounded.
"""
from __future__ import annotations

import math
import random
import signal
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from sitl import in_world

from firmware_py.airframe import load_airframe
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil import PLANT_COMPID, actuator_message, state_from_odometry
from sim_bridge.plant import dynamics
from sim_bridge.plant.faults import FaultSchedule, MotorFault
from sim_bridge.hil.server import HilServer
from sim_bridge.plant.plant import Plant, initial_state, noise_std

ROOT = Path(__file__).resolve().parents[2]
SYSID = 1
GCS = (255, 190)
PLANT = (SYSID, PLANT_COMPID)
DT_USEC = 2000
INJECT = aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT
CLEAR = aftc.MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS
FAILURE = aftc.MAV_CMD_INJECT_FAILURE
MOTOR_UNIT = aftc.FAILURE_UNIT_SYSTEM_MOTOR
ACCEPTED, DENIED, UNSUPPORTED = aftc.MAV_RESULT_ACCEPTED, aftc.MAV_RESULT_DENIED, aftc.MAV_RESULT_UNSUPPORTED
NAN = math.nan
PELICAN = load_airframe("pelican")
W_MAX, HOVER = PELICAN.omega_max_rad_s, PELICAN.hover_omega


def command_long(command, *params, target=PLANT):
    p = list(params) + [0.0] * (7 - len(params))
    return aftc.MAVLink_command_long_message(*target, command, 0, *p)


class Peer:
    """The autopilot's side of the link, sans socket: encodes answers (and GCS commands
    it forwards, keeping the GCS's ids) and decodes what the plant sends."""

    def __init__(self, sysid: int = SYSID) -> None:
        self.tx = aftc.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.gcs = aftc.MAVLink(None, srcSystem=GCS[0], srcComponent=GCS[1])
        self.rx = aftc.MAVLink(None)

    def answer(self, t: int, w=(0.0,) * 4, armed: bool = True) -> bytes:
        return actuator_message(t, w, W_MAX, armed, lockstep=True).pack(self.tx)

    def command(self, msg) -> bytes:
        return msg.pack(self.gcs)

    def decode(self, datagrams: list[bytes]) -> list:
        out = []
        for d in datagrams:
            msgs = self.rx.parse_buffer(d) or []
            assert len(msgs) == 1, "one message per datagram"
            out += msgs
        return out


def of_type(msgs, kind):
    return [m for m in msgs if m.get_type() == kind]


# ---------------------------------------------------------------- Plant (pure)

def test_plant_flies_bit_for_bit_like_the_offline_loop(airframe):
    """1 s: takeoff, attitude wiggles, an LOE scheduled at start, one injected at run time
    (onset between two periods) and a stuck rotor: X and W identical at every period."""
    af = airframe.vector()
    dt = 1.0 / 500.0
    steps = 500
    k = np.arange(steps)
    cmd = HOVER * 1.2 + np.stack([3 * np.sin(k / 17), 2 * np.cos(k / 11), -3 * np.sin(k / 13),
                                  2 * np.sin(k / 7)], axis=1)
    at_start = [MotorFault(1, 0.3, 0.5), MotorFault(3, 0.0, 0.7, "stuck")]
    at_run = MotorFault(2, 0.2, 0.305)                 # between 0.304 and 0.306: active from 0.306
    sched = FaultSchedule([at_start + [at_run]])
    X = np.array([initial_state()])
    W, Wc = np.zeros((1, 4)), np.zeros((1, 4))
    status = np.full(1, dynamics.LANDED, dtype=np.int64)
    plant = Plant(airframe, faults=at_start)
    top = 0.0
    for i in range(steps):
        if i == 100:
            plant.inject(at_run.motor, at_run.loss, at_run.kind, at_run.onset_s)
        sched.apply(i * dt, W)
        assert np.array_equal(plant.eff, sched.eff) and np.array_equal(plant.stuck_w, sched.stuck_w)
        Wc[0] = cmd[i]
        dynamics.step(X, W, Wc, sched.eff, sched.stuck, sched.stuck_w, status, af, dt, 2, 3.0, 0.8)
        plant.step(cmd[i])
        assert np.array_equal(plant.state, X[0]) and np.array_equal(plant.W, W), i
        assert plant.status[0] == status[0]
        top = max(top, X[0, 4])
    assert plant.time_usec == 1_000_000 and top > 0.5     # it flew
    assert plant.truth().stuck_mask == 0b100


def test_fault_onset_is_the_first_period_starting_at_or_after_it():
    plant = Plant()
    plant.inject(1, 0.5, onset_s=0.005)
    plant.inject(2, 0.4, onset_s=0.004)                # exactly a period start: active for the step from it
    plant.step(np.zeros(4))
    assert plant.eff[0].tolist() == [1, 1, 1, 1] and plant.drain_events() == []
    plant.step(np.zeros(4))                            # t = 0.004
    assert plant.eff[0].tolist() == [1, 0.6, 1, 1]
    plant.step(np.zeros(4))                            # t = 0.006
    assert plant.eff[0].tolist() == [0.5, 0.6, 1, 1]
    assert [e.text() for e in plant.drain_events()] == [
        "Plant: motor 2 loss 40% (loe) at 0.004 s", "Plant: motor 1 loss 50% (loe) at 0.006 s"]
    plant.inject(3, 0.0, "off", onset_s=0.0)           # past: now
    assert plant.eff[0, 2] == 0 and plant.truth().fault_type == (0, 0, 1, 0)
    plant.inject(4, 0.3, onset_s=0.010)
    plant.inject(4, 0.6, onset_s=0.008)                # the latest onset wins, whatever the order
    plant.step(np.zeros(4))
    plant.step(np.zeros(4))                            # t = 0.010
    assert plant.eff[0, 3] == pytest.approx(0.7)
    plant.inject(1, 0.9, onset_s=1.0)
    plant.clear(1)                                     # clears the pending fault too
    plant.clear(0)
    for _ in range(600):
        plant.step(np.zeros(4))
    assert plant.eff[0].tolist() == [1, 1, 1, 1]
    assert [e.text() for e in plant.drain_events()][-2:] == [
        "Plant: motor 1 healthy at 0.010 s", "Plant: all motors healthy at 0.010 s"]
    with pytest.raises(ValueError):
        plant.inject(5, 0.5)
    with pytest.raises(ValueError):
        plant.inject(1, NAN)


def test_stuck_rotor_keeps_its_speed_at_onset():
    plant = Plant(x0=initial_state(z=5.0))
    plant.step(np.full(4, HOVER))
    plant.inject(2, 0.0, "stuck")
    for _ in range(10):
        plant.step(np.full(4, 400.0))
    truth = plant.truth()
    assert truth.rotor_speed.tolist() == [400.0, HOVER, 400.0, 400.0]
    assert truth.stuck_mask == 0b10 and truth.fault_type[1] == 2 and truth.effectiveness[1] == 1.0


def test_noise_is_on_the_measured_state_only_and_seeded():
    x0 = initial_state(1.0, 2.0, 5.0, 0.3)
    clean, a, b = Plant(x0=x0), Plant(x0=x0, noise=noise_std(pos=0.1, att=0.01), noise_seed=7), \
        Plant(x0=x0, noise=noise_std(pos=0.1, att=0.01), noise_seed=7)
    assert np.array_equal(clean.measured(), x0)
    for p in (clean, a, b):
        p.step(np.full(4, HOVER))
    assert np.array_equal(a.state, clean.state)        # truth unaffected
    assert np.array_equal(a.measured(), b.measured())  # reproducible
    assert np.array_equal(a.measured(), a.measured())  # one draw per period
    err = a.measured() - a.state
    assert np.all(err[[0, 2, 4, 6, 8, 10]] != 0) and np.all(err[[1, 3, 5, 7, 9, 11]] == 0)


# ---------------------------------------------------------------- HilServer, fake clock

def test_lockstep_on_a_fake_clock():
    server, ap = HilServer(Plant(), SYSID, lockstep=True), Peer()
    server.start(0.0)
    out = ap.decode(server.datagrams_to_send(0.0))
    assert [m.get_type() for m in out] == ["ODOMETRY", "AFTC_PLANT_TRUTH"] and out[0].time_usec == 0
    assert out[1].status == 0                          # landed, on the wire
    server.handle_timer(0.05)                          # early: nothing
    assert server.datagrams_to_send(0.05) == [] and server.get_timer() == pytest.approx(0.1)
    server.handle_timer(0.1)                           # unanswered: resent
    assert [m.time_usec for m in ap.decode(server.datagrams_to_send(0.1))] == [0]
    server.receive_datagram(ap.answer(0, armed=False), 0.101)   # disarmed, landed: time stands still
    assert server.datagrams_to_send(0.101) == [] and server.get_timer() == pytest.approx(0.12)
    server.handle_timer(0.1201)
    assert [m.time_usec for m in ap.decode(server.datagrams_to_send(0.1201))] == [0]
    assert server.stats()["resends"] == 1
    now, t = 0.121, 0
    for _ in range(12):                                # armed: one period per answer, at once
        server.receive_datagram(ap.answer(t, [HOVER] * 4), now)
        odo = of_type(ap.decode(server.datagrams_to_send(now)), "ODOMETRY")
        assert [m.time_usec for m in odo] == [t + DT_USEC]
        t += DT_USEC
        now += 0.0001
    server.receive_datagram(ap.answer(t - DT_USEC), now)   # stale
    server.receive_datagram(Peer(sysid=7).answer(t), now)  # another vehicle's autopilot
    assert server.datagrams_to_send(now) == [] and server.plant.time_usec == t
    assert server.get_timer() == pytest.approx(now - 0.0001 + 0.1)
    s = server.stats()
    assert (s["states_sent"], s["actuators"], s["stale"], s["foreign"]) == (15, 13, 1, 1)


def test_truth_every_20_ms_of_sim_time_and_duration():
    server, ap = HilServer(Plant(), SYSID, lockstep=True, duration_s=0.05), Peer()
    server.start(0.0)
    truths = of_type(ap.decode(server.datagrams_to_send(0.0)), "AFTC_PLANT_TRUTH")
    t = 0
    while not server.done:
        server.receive_datagram(ap.answer(t, [HOVER * 1.1] * 4), 1.0)
        truths += of_type(ap.decode(server.datagrams_to_send(1.0)), "AFTC_PLANT_TRUTH")
        t += DT_USEC
    assert [m.time_usec for m in truths] == [0, 20000, 40000]
    assert server.plant.time_usec == 50000 and server.get_timer() is None
    assert truths[-1].status == 1                      # airborne
    assert truths[-1].rotor_speed[0] == pytest.approx(HOVER * 1.1, rel=1e-6)


def test_real_time_on_a_fake_clock():
    server, ap = HilServer(Plant(x0=initial_state(z=5.0)), SYSID, lockstep=False, speedup=2.0), Peer()
    server.start(10.0)
    server.datagrams_to_send(10.0)
    assert server.get_timer() == pytest.approx(10.001)     # 2 ms of sim time at 2x
    server.handle_timer(10.0009)
    assert server.datagrams_to_send(10.0009) == []
    server.handle_timer(10.001)
    assert [m.time_usec for m in of_type(ap.decode(server.datagrams_to_send(10.001)), "ODOMETRY")] == [2000]
    server.receive_datagram(ap.answer(123, [HOVER] * 4), 10.0012)   # any time_usec: latest wins
    server.handle_timer(10.002)
    assert server.plant.W[0].tolist() == pytest.approx([HOVER] * 4, rel=1e-6)
    for k in range(3, 6):                              # a little behind: catches up, no lag
        server.handle_timer(10.0052)
        assert server.plant.time_usec == k * DT_USEC
    server.handle_timer(11.0)                          # far behind: one step, then skip ahead
    assert server.plant.time_usec == 6 * DT_USEC
    s = server.stats()
    assert s["lag_periods"] > 990 and s["command_timeouts"] == 1   # no command for 1 s: rotors 0
    assert server.plant.W[0].tolist() == [0, 0, 0, 0]
    assert 11.0 - 1e-9 <= server.get_timer() <= 11.001 + 1e-9   # back on a schedule from now


def test_fault_commands_on_a_fake_clock():
    server, ap = HilServer(Plant(x0=initial_state(z=5.0)), SYSID, lockstep=True), Peer()
    server.start(0.0)
    server.datagrams_to_send(0.0)

    def send(msg):
        server.receive_datagram(ap.command(msg), 0.0)
        return ap.decode(server.datagrams_to_send(0.0))

    def ack(msgs):
        (a,) = of_type(msgs, "COMMAND_ACK")
        assert (a.target_system, a.target_component) == GCS
        return a.result

    def texts(msgs):
        return [m.text for m in of_type(msgs, "STATUSTEXT")]

    out = send(command_long(INJECT, 1, 0.55, 0, 0, 0.004))    # absolute onset 4 ms
    assert ack(out) == ACCEPTED and not of_type(out, "AFTC_PLANT_TRUTH")
    t, seen = 0, []
    for _ in range(3):
        server.receive_datagram(ap.answer(t, [HOVER] * 4), 0.0)
        seen += ap.decode(server.datagrams_to_send(0.0))
        t += DT_USEC
    (truth,) = of_type(seen, "AFTC_PLANT_TRUTH")
    assert truth.time_usec == 4000 and truth.effectiveness[0] == pytest.approx(0.45)
    assert texts(seen) == ["Plant: motor 1 loss 55% (loe) at 0.004 s"]

    out = send(command_long(FAILURE, MOTOR_UNIT, aftc.FAILURE_TYPE_OFF, 2))
    assert ack(out) == ACCEPTED and texts(out)[-1] == "Plant: motor 2 loss 100% (off) at 0.006 s"
    (truth,) = of_type(out, "AFTC_PLANT_TRUTH")
    assert truth.effectiveness[1] == 0 and truth.fault_type[1] == aftc.AFTC_FAULT_TYPE_OFF
    out = send(command_long(FAILURE, MOTOR_UNIT, aftc.FAILURE_TYPE_STUCK, 3))
    assert ack(out) == ACCEPTED and of_type(out, "AFTC_PLANT_TRUTH")[0].stuck_mask == 0b100
    out = send(command_long(FAILURE, MOTOR_UNIT, aftc.FAILURE_TYPE_OK, 0))
    assert ack(out) == ACCEPTED and list(of_type(out, "AFTC_PLANT_TRUTH")[0].effectiveness) == [1] * 4
    assert ack(send(command_long(INJECT, 4, 0.2, 0, 0.01, NAN))) == ACCEPTED   # delay 10 ms: 0.016 s
    assert ack(send(command_long(INJECT, 1, 0.9, 0, 0.004, NAN))) == ACCEPTED
    assert ack(send(command_long(CLEAR, 1))) == ACCEPTED     # drops motor 1's pending fault
    out = send(aftc.MAVLink_command_int_message(*PLANT, 0, INJECT, 0, 0, 3, 0.25, 0, 0.002, -1, 0, 0))
    assert ack(out) == ACCEPTED                              # COMMAND_INT, x = -1: delay 2 ms
    for _ in range(10):
        server.plant.step(np.zeros(4))
    assert [(e.time_usec, e.motor, e.kind) for e in server.plant.drain_events()] == [
        (8000, 3, "loe"), (16000, 4, "loe")]
    assert ack(send(command_long(CLEAR, 0))) == ACCEPTED

    for params, why in [((5, 0.5), "param1 out of range [1, 4]"), ((1, NAN), "param2 is not a number"),
                        ((1, 1.5), "param2 out of range [0, 1]"), ((1.5, 0.5), "param1 must be a whole"),
                        ((1, 0.5, 3), "param3 out of range [0, 2]"),
                        ((1, 0.5, 0, NAN, NAN), "param4 is not a number")]:
        out = send(command_long(INJECT, *params))
        assert ack(out) == DENIED and why in "".join(texts(out))     # chunked if long
    assert ack(send(command_long(CLEAR, 7))) == DENIED
    assert ack(send(command_long(FAILURE, MOTOR_UNIT, aftc.FAILURE_TYPE_OFF, 5))) == DENIED
    gyro = aftc.FAILURE_UNIT_SENSOR_GYRO
    assert ack(send(command_long(FAILURE, gyro, aftc.FAILURE_TYPE_OFF, 0))) == UNSUPPORTED
    assert ack(send(command_long(FAILURE, MOTOR_UNIT, aftc.FAILURE_TYPE_GARBAGE, 1))) == UNSUPPORTED
    assert send(command_long(INJECT, 1, 0.5, target=(SYSID, 1))) == []   # the autopilot's, not ours
    assert server.plant.eff[0].tolist() == [1, 1, 1, 1]


def test_payload_and_gps_commands_on_a_fake_clock():
    """MAV_CMD_AFTC_PAYLOAD (p1 mass, p2-p4 offset, p5 delay, p6 onset) and MAV_CMD_INJECT_FAILURE
    on the GPS unit, handled by the plant: announced when they happen, DENIED with the plant's
    reason."""
    from sim_bridge.plant.world import from_flags
    world = from_flags(["--plant", "6dof", "--sensors", "realistic"])
    server, ap = HilServer(Plant(x0=initial_state(z=5.0), world=world), SYSID, lockstep=True), Peer()
    server.start(0.0)
    server.datagrams_to_send(0.0)
    payload, gps = aftc.MAV_CMD_AFTC_PAYLOAD, aftc.FAILURE_UNIT_SENSOR_GPS

    def send(msg):
        server.receive_datagram(ap.command(msg), 0.0)
        return ap.decode(server.datagrams_to_send(0.0))

    def ack(msgs):
        (a,) = of_type(msgs, "COMMAND_ACK")
        return a.result

    def texts(msgs):
        return "".join(m.text for m in of_type(msgs, "STATUSTEXT"))

    hover = server.plant.body.hover_omega
    assert ack(send(command_long(payload, 0.4, 0.05, 0, -0.1, 0.004, NAN))) == ACCEPTED   # in 4 ms
    assert server.plant.truth().payload_kg == 0.0
    seen, t = [], 0
    for _ in range(3):
        server.receive_datagram(ap.answer(t, [hover] * 4), 0.0)
        seen += ap.decode(server.datagrams_to_send(0.0))
        t += DT_USEC
    assert texts(seen) == "Plant: payload 0.4 kg picked up at (0.05, 0, -0.1) m FLU at 0.004 s"
    assert server.plant.truth().payload_kg == 0.4 and server.plant.payload_offset == (0.05, 0.0, -0.1)
    for params, why in [((NAN,), "param1 is not a number"), ((-1.0,), "param1 out of range [0, inf]"),
                        ((0.2, NAN), "param2 is not a number"),
                        ((0.2,), "already carrying a payload of 0.4 kg: drop it first")]:
        out = send(command_long(payload, *params))
        assert ack(out) == DENIED and why in texts(out), texts(out)
    out = send(command_long(payload, 0.0))                                            # mass 0: drop now
    assert ack(out) == ACCEPTED and texts(out) == "Plant: payload 0.4 kg dropped at 0.006 s"
    for params, why in [((0.0,), "no payload to drop: the vehicle carries nothing"),
                        ((5.0,), "payload 5 kg too heavy: hover thrust 58.8 N"),
                        ((0.2, 0.3), "payload offset [0.3, 0.0, 0.0] m is 0.3 m from the reference point, "
                                     "beyond the arm length 0.24 m")]:
        out = send(command_long(payload, *params))
        assert ack(out) == DENIED and why in texts(out), texts(out)
    # COMMAND_INT: x (p5) whole seconds of delay, y (p6) the absolute onset: at 1 s
    out = send(aftc.MAVLink_command_int_message(*PLANT, 0, payload, 0, 0, 0.2, 0, 0, 0, 0, 1, 0))
    assert ack(out) == ACCEPTED and server.plant.truth().payload_kg == 0.0

    out = send(command_long(FAILURE, gps, aftc.FAILURE_TYPE_OFF, 0))
    assert ack(out) == ACCEPTED and texts(out) == "Plant: GPS off (no fixes delivered) at 0.006 s"
    assert of_type(out, "STATUSTEXT")[0].severity == aftc.MAV_SEVERITY_WARNING
    assert not server.plant.truth().gps_delivered
    out = send(command_long(FAILURE, gps, aftc.FAILURE_TYPE_OK, 1))
    assert ack(out) == ACCEPTED and texts(out) == "Plant: GPS back at 0.006 s"
    assert of_type(out, "STATUSTEXT")[0].severity == aftc.MAV_SEVERITY_INFO
    assert ack(send(command_long(FAILURE, gps, aftc.FAILURE_TYPE_GARBAGE, 0))) == UNSUPPORTED
    out = send(command_long(FAILURE, gps, aftc.FAILURE_TYPE_OFF, 2))
    assert ack(out) == DENIED and "param3 out of range [0, 1]" in texts(out)
    ideal = HilServer(Plant(x0=initial_state(z=5.0)), SYSID, lockstep=True)
    ideal.receive_datagram(ap.command(command_long(FAILURE, gps, aftc.FAILURE_TYPE_OFF, 0)), 0.0)
    out = ap.decode(ideal.datagrams_to_send(0.0))
    assert ack(out) == DENIED and "no GPS to switch: the plant has ideal sensors" in texts(out)
    assert server.plant.truth().gps_delivered


def test_garbage_is_counted_and_never_raises():
    server, ap = HilServer(Plant(), SYSID, lockstep=True), Peer()
    server.start(0.0)
    server.datagrams_to_send(0.0)
    rng = random.Random(1)
    good = ap.answer(0)
    for i in range(2000):
        n = rng.randrange(1, 300)
        data = bytearray(rng.randbytes(n))
        if i % 3 == 0:
            data[0] = 0xFD                             # looks like a MAVLink 2 frame
        server.receive_datagram(bytes(data), 0.0)
    server.receive_datagram(good[:20], 0.0)            # truncated: must not join the next datagram
    server.receive_datagram(good[:-1] + bytes([good[-1] ^ 0xFF]), 0.0)   # bad CRC
    assert server.datagrams_to_send(0.0) == [] and server.plant.time_usec == 0
    server.receive_datagram(good, 0.0)
    assert of_type(ap.decode(server.datagrams_to_send(0.0)), "ODOMETRY")[0].time_usec == DT_USEC
    assert server.stats()["bad_datagrams"] == 2002


# ---------------------------------------------------------------- the process over UDP

class UdpAutopilot(Peer):
    """A plain UDP socket on 127.0.0.1 playing the autopilot; learns the plant's address."""

    def __init__(self) -> None:
        super().__init__()
        self.rx.robust_parsing = True
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.plant_addr = None

    def recv(self, timeout: float) -> list:
        """The messages of one datagram, [] on timeout."""
        self.sock.settimeout(max(timeout, 1e-4))
        try:
            data, addr = self.sock.recvfrom(65536)
        except TimeoutError:
            return []
        self.plant_addr = addr
        return self.rx.parse_buffer(data) or []

    def next_state(self, timeout: float = 2.0, others: list | None = None):
        """The next ODOMETRY (AssertionError after timeout); other messages go to `others`."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            for m in self.recv(left):
                if m.get_type() == "ODOMETRY":
                    return m
                if others is not None:
                    others.append(m)
        raise AssertionError("no ODOMETRY from the plant")

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.plant_addr)


@contextmanager
def aftc_sim(ap: UdpAutopilot, *args: str):
    proc = subprocess.Popen([sys.executable, "-m", "sim_bridge.hil.sim_process", "--autopilot",
                             f"127.0.0.1:{ap.port}", *in_world(args)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        proc.stderr.close()
        ap.sock.close()


def terminate(proc) -> str:
    """SIGTERM: must exit 0 within 2 s; returns the summary line."""
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    assert proc.wait(5) == 0
    assert time.monotonic() - t0 < 2.0
    lines = proc.stderr.read().splitlines()
    assert len(lines) == 1 and lines[0].startswith("aftc-sim: stopped (SIGTERM)"), lines
    return lines[0]


def counter(summary: str, name: str) -> int:
    return int(summary.split(f"{name} ")[1].split(",")[0])


def test_lockstep_handshake_over_udp():
    ap = UdpAutopilot()
    with aftc_sim(ap, "--lockstep") as proc:
        first = ap.next_state(timeout=20.0)            # process start-up included
        t0 = time.monotonic()
        again = ap.next_state(timeout=1.0)             # not answered: resent after ~0.1 s
        assert first.time_usec == again.time_usec == 0 and time.monotonic() - t0 > 0.07
        gaps, last = [], time.monotonic()
        for _ in range(5):                             # disarmed on the ground: time stands still
            ap.send(ap.answer(0, armed=False))
            assert ap.next_state().time_usec == 0
            gaps.append(time.monotonic() - last)
            last = time.monotonic()
        assert sorted(gaps)[2] < 0.06                  # repeated every ~20 ms, not resent at 100 ms
        t = 0
        for _ in range(200):                           # armed: exactly one period per answer
            ap.send(ap.answer(t))
            state = ap.next_state()
            assert state.time_usec == t + DT_USEC
            t = state.time_usec
        ap.send(ap.answer(t - DT_USEC))                # stale: ignored
        t0 = time.monotonic()
        late = [ap.next_state(timeout=1.0), ap.next_state(timeout=1.0)]
        assert [m.time_usec for m in late] == [t, t] and time.monotonic() - t0 > 0.15
        summary = terminate(proc)
    assert counter(summary, "stale") == 1 and counter(summary, "resends") >= 3
    assert counter(summary, "actuators") == 205 and counter(summary, "bad_datagrams") == 0


@pytest.mark.alone              # 2005 datagrams at once: a loaded machine's receive buffer drops some
def test_hover_faults_and_garbage_over_udp():
    ap = UdpAutopilot()
    with aftc_sim(ap, "--lockstep", "--start", "0,0,5,0") as proc:
        state = ap.next_state(timeout=20.0)
        seen: list = []

        def fly(until_usec: int):
            nonlocal state
            while state.time_usec < until_usec:
                ap.send(ap.answer(state.time_usec, [HOVER] * 4))
                state = ap.next_state(others=seen)

        def command(msg, result=ACCEPTED):
            ap.send(ap.command(msg))
            deadline = time.monotonic() + 2.0
            while not of_type(seen, "COMMAND_ACK"):
                seen.extend(ap.recv(deadline - time.monotonic()))
                assert time.monotonic() < deadline, "no COMMAND_ACK"
            (a,) = of_type(seen, "COMMAND_ACK")
            assert (a.command, a.result, a.target_system, a.target_component) == (msg.command, result, *GCS)
            seen.remove(a)

        fly(100_000)
        command(command_long(INJECT, 1, 0.55, aftc.AFTC_FAULT_TYPE_LOE, 0, 0.2))
        command(command_long(INJECT, 1, 1.2), DENIED)
        command(command_long(INJECT, NAN, 0.5), DENIED)
        fly(250_000)
        command(command_long(FAILURE, MOTOR_UNIT, aftc.FAILURE_TYPE_OFF, 2))
        fly(262_000)                                   # the truth of 0.26 s follows its state
        x = state_from_odometry(state)
        assert x[4] == pytest.approx(5.0, abs=0.01) and abs(x[6]) < 0.05   # hovered until 0.2 s
        truths = {m.time_usec: m for m in of_type(seen, "AFTC_PLANT_TRUTH")}
        assert truths[180_000].effectiveness[0] == 1.0
        assert truths[200_000].effectiveness[0] == pytest.approx(0.45)
        assert truths[200_000].effectiveness[1] == 1.0 and truths[260_000].effectiveness[1] == 0.0
        texts = [m.text for m in of_type(seen, "STATUSTEXT")]
        assert "Plant: motor 1 loss 55% (loe) at 0.200 s" in texts
        assert "Plant: motor 2 loss 100% (off) at 0.250 s" in texts
        assert any("param2 out of range" in s for s in texts)
        assert any("param1 is not a number" in s for s in texts)

        rng = random.Random(2)
        good = ap.answer(state.time_usec, [HOVER] * 4)
        for i in range(2000):
            data = bytearray(rng.randbytes(rng.randrange(1, 280)))
            data[0] = 0xFD if i % 2 else data[0]
            ap.send(bytes(data))
            if i % 50 == 49:
                time.sleep(0.003)                      # stay within the plant's socket buffer
        for cut in (1, 10, 30, len(good) - 1):
            ap.send(good[:cut])                        # truncated
        ap.send(good[:12] + bytes([good[12] ^ 0x55]) + good[13:])   # garbled payload
        ap.send(good)
        times = {state.time_usec}                      # resends of the waiting state arrived meanwhile
        while max(times) == state.time_usec:
            times.add(ap.next_state(timeout=2.0).time_usec)
        assert times == {state.time_usec, state.time_usec + DT_USEC}   # the lockstep goes on
        summary = terminate(proc)
    assert counter(summary, "bad_datagrams") == 2005


def test_real_time_with_duration_over_udp():
    ap = UdpAutopilot()
    with aftc_sim(ap, "--speedup", "4", "--duration", "0.4", "--start", "0,0,5,0") as proc:
        states = [ap.next_state(timeout=20.0)]
        arrival = [time.monotonic()]
        while states[-1].time_usec < 400_000:
            states.append(ap.next_state(timeout=2.0))
            arrival.append(time.monotonic())
        assert proc.wait(5) == 0                       # exits by itself
        summary = proc.stderr.read()
    assert [m.time_usec for m in states] == list(range(0, 400_001, DT_USEC))
    assert 0.08 < arrival[-1] - arrival[0] < 1.0       # 0.4 s of sim time at 4x: 0.1 s
    z = -states[-1].z
    assert z == pytest.approx(5.0 - 0.5 * 9.8 * 0.4 ** 2, abs=0.02)   # no autopilot: rotors off, falls
    assert "stopped (duration reached) at t=0.400 s" in summary


@pytest.mark.parametrize("args", [["--rate", "abc"], ["--fault", "9:0.5@1"], ["--lockstep", "--speedup", "2"],
                                  ["--start", "0,0,-1,0"], ["--noise-std", "pos=-1"], ["--cpu", "4096"],
                                  ["--bogus"], ["--gps-outage", "30"], ["--gps-outage", "5:-1"],
                                  ["--plant", "paper", "--gps-outage", "5:10"]])   # the last: ideal sensors have no GPS
def test_bad_cli_argument_is_one_line_and_exit_2(args):
    r = subprocess.run([sys.executable, "-m", "sim_bridge.hil.sim_process", *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("aftc-sim: error:") and "Traceback" not in r.stderr
