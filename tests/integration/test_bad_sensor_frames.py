"""Bad sensor frames never crash the autopilot (real aftc-autopilot, real UDP on 127.0.0.1).

The test is the plant: it sends HIL_SENSOR (and HIL_GPS before every 100th) to the autopilot's
HIL port in lockstep, waiting (bounded) for each answer, for a vehicle at rest at home; then
NaN, absurd and backwards samples, truncated and garbage datagrams, then GPS frames stopping.
The autopilot stays alive and answers, SYS_STATUS shows the health bits and, in
errors_count1..4, the estimator's refusals (bad, backwards, gate rejections, resets), and it
refuses to arm on garbage.
"""
from __future__ import annotations

import math
import random
import socket
import time

from firmware_py.frames import Home
from firmware_py.health import ACCEL, AHRS, BARO, GPS, GYRO, MAG, PREARM
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil import PLANT_COMPID
from firmware_py.mavlink.hil_sensors import FIELDS_BARO, FIELDS_IMU, FIELDS_MAG, hil_gps_message, hil_sensor_message
from sitl import estimator_compiled, sitl

G = 9.80665
MAG_FLU = (0.0, 0.21, -0.43)          # gauss: facing east, the field north (body left) and down
SENSORS_OK = GYRO | ACCEL | MAG | BARO | GPS | AHRS
HOME = Home()                          # the autopilot's default --home


class FakePlant:
    """Lockstep sender of sensor frames; every wait bounded."""

    def __init__(self, s):
        self.s = s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.5)
        self.dest = ("127.0.0.1", s.ports["hil"])
        self.mav = aftc.MAVLink(None, srcSystem=s.sysid, srcComponent=PLANT_COMPID)
        self.k = 0                      # period number
        self.t_usec = 0
        self.answers = self.unanswered = 0
        self.last = {}                  # newest message of each kind from the vehicle
        self.texts = []

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def period(self, *, gyro=(0.0, 0.0, 0.0), accel=(0.0, 0.0, G), mag=MAG_FLU, alt=0.0, dt_usec=2000,
               gps: bool = True, gps_kw=None, fields=None) -> None:
        """One control period: a HIL_GPS every 100th (5 Hz), the HIL_SENSOR, its answer awaited."""
        self.k += 1
        self.t_usec += dt_usec
        if gps and self.k % 100 == 0:
            kw = {"eph_m": 1.0, "epv_m": 1.0, **(gps_kw or {})}
            pos, vel = kw.pop("pos", (0.0, 0.0, 0.0)), kw.pop("vel", (0.0, 0.0, 0.0))
            self.send(hil_gps_message(self.t_usec, pos, vel, HOME, **kw).pack(self.mav))
        if fields is None:
            fields = FIELDS_IMU | (FIELDS_MAG if self.k % 5 == 0 else 0) | (FIELDS_BARO if self.k % 10 == 0 else 0)
        self.send(hil_sensor_message(self.t_usec, accel, gyro, mag, 1013.25, alt, 20.0, fields).pack(self.mav))
        try:
            self.sock.recv(512)
            self.answers += 1
        except socket.timeout:
            self.unanswered += 1
        self.drain()

    def drain(self) -> None:
        while (m := self.s.conn.recv_match(blocking=False)) is not None:
            if m.get_srcSystem() == self.s.sysid:
                self.last[m.get_type()] = m
                if m.get_type() == "STATUSTEXT":
                    self.texts.append(m.text)

    def run_until(self, cond, sim_s: float, wall_s: float = 30.0, **kw):
        """Periods until cond(self) (checked on each new SYS_STATUS) or sim_s / wall_s: the SYS_STATUS."""
        end_k, deadline = self.k + round(sim_s * 500), time.monotonic() + wall_s
        self.drain()
        self.last.pop("SYS_STATUS", None)          # only one sent from now on
        while self.k < end_k and time.monotonic() < deadline:
            self.period(**kw)
            st = self.last.get("SYS_STATUS")
            if st is not None and cond(st):
                return st
        return None


def healthy(bits):
    return lambda st: st.onboard_control_sensors_health & (SENSORS_OK | PREARM) == bits


def test_bad_sensor_frames_never_crash_the_autopilot_and_show_as_refusals(tmp_path):
    estimator_compiled()                          # a cold autopilot would compile it on the first frame
    with sitl(tmp_path, with_sim=False) as s:
        p = FakePlant(s)
        # 1. at rest, good samples: every sensor present, enabled and healthy, armable
        st = p.run_until(healthy(SENSORS_OK | PREARM), sim_s=30.0)
        assert st is not None, (p.last.get("SYS_STATUS"), p.answers, p.unanswered)
        assert st.onboard_control_sensors_present & SENSORS_OK == SENSORS_OK
        assert st.onboard_control_sensors_enabled & SENSORS_OK == SENSORS_OK
        assert (st.errors_count1, st.errors_count2, st.errors_count3) == (0, 0, 0)
        est = p.last.get("ESTIMATOR_STATUS")
        assert est is not None and est.pos_horiz_accuracy < 1.0
        # 2. garbage: NaN and absurd samples, time going backwards, bad datagrams
        rng = random.Random(7)
        nan = math.nan
        for k in range(200):
            p.period(gyro=(nan, 0.0, 0.0) if k % 4 == 0 else (1e9, 0.0, 0.0) if k % 4 == 1 else (0.0, 0.0, 0.0),
                     accel=(0.0, 0.0, 1e12) if k % 4 == 2 else (0.0, 0.0, G),
                     mag=(nan, nan, nan), alt=nan,
                     gps_kw={"vel": (300.0, 0.0, 0.0)}, dt_usec=-8000 if k % 4 == 3 else 2000,
                     fields=0xFFFFFFFF)
            frame = hil_sensor_message(p.t_usec, (0, 0, G), (0, 0, 0), MAG_FLU, 1013.0, 0.0, 20.0,
                                       FIELDS_IMU).pack(p.mav)
            p.send(frame[:rng.randrange(1, len(frame) - 1)])                 # truncated
            p.send(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))  # garbage
            p.send(b"\xfd" + bytes(rng.randrange(256) for _ in range(40)))   # a bad MAVLink 2 frame
        assert s.autopilot.poll() is None, "the autopilot died on bad sensor frames"
        # every IMU sample refused now: gyro, accel, AHRS and the pre-arm check unhealthy, the
        # refusals counted; arming refused
        st = p.run_until(lambda st: st.onboard_control_sensors_health & (GYRO | ACCEL | AHRS | PREARM) == 0,
                         sim_s=2.0, gyro=(nan, 0.0, 0.0), gps=False)
        assert st is not None, p.last.get("SYS_STATUS")
        print(f"refused: bad {st.errors_count1}, backwards {st.errors_count2}, gates {st.errors_count3}, "
              f"resets {st.errors_count4}; answered {p.answers}, unanswered {p.unanswered}")
        # 150 bad IMU samples, then the NaN stretch; 200 NaN magnetometer and baro samples, 2 GPS
        # fixes at 300 m/s; 50 samples before their sensor's last
        assert st.errors_count1 >= 150 + 200 + 200 + 2 and st.errors_count2 >= 50, st
        assert p.last["ESTIMATOR_STATUS"].flags & aftc.ESTIMATOR_ACCEL_ERROR
        s.conn.mav.command_long_send(s.sysid, 1, aftc.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        p.run_until(lambda st: "COMMAND_ACK" in p.last, sim_s=4.0, gyro=(nan, 0.0, 0.0), gps=False)
        assert p.last["COMMAND_ACK"].result == aftc.MAV_RESULT_DENIED, p.last.get("COMMAND_ACK")
        p.run_until(lambda st: any("unhealthy" in t or "too large" in t for t in p.texts), sim_s=1.0,
                    gyro=(nan, 0.0, 0.0), gps=False)
        print("texts:", p.texts)
        # the reason: the refused gyro, or (seen once with the machine loaded, the estimator's
        # yaw std grown past its convergence limit) the estimator's own
        assert any(t.endswith(("gyro unhealthy (stale or refused samples)", "std too large")) for t in p.texts), \
            p.texts
        assert not p.last["HEARTBEAT"].base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED
        # 3. good samples again, but the GPS frames stopped: everything healthy but GPS
        st = p.run_until(lambda st: st.onboard_control_sensors_health & SENSORS_OK == SENSORS_OK & ~GPS,
                         sim_s=10.0, gps=False)
        assert st is not None, p.last.get("SYS_STATUS")
        assert not st.onboard_control_sensors_health & PREARM              # no GPS: not armable
        assert s.autopilot.poll() is None
        beat = p.last.pop("HEARTBEAT")
        p.run_until(lambda st: "HEARTBEAT" in p.last, sim_s=4.0, gps=False)
        assert p.last.get("HEARTBEAT") is not None and beat is not None
        assert p.unanswered < 10, p.unanswered
