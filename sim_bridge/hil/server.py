"""The plant side of the HIL exchange with the autopilot, sans-I/O.

Bytes in (`receive_datagram`), bytes out (`datagrams_to_send`), one timer
(`get_timer` / `handle_timer`); `now` is the wall clock (monotonic s). Every datagram
out goes to the autopilot, which routes acks and plant truth on to ground stations.

Lockstep: the plant sends ODOMETRY(t) and waits for the autopilot's
HIL_ACTUATOR_CONTROLS with time_usec == t (from system `sysid`, component 1), steps
one period with its rotor commands and sends ODOMETRY(t + dt) at once. With realistic
sensors (world.py) the state is what PX4's simulators send instead: the period's HIL_GPS
fixes (those delivered at t, their latency past; time_usec t as Gazebo's bridge sends it),
then HIL_SENSOR(t), the lockstep message; and HIL_STATE_QUATERNION (ground truth, for logs
only) with the plant truth. Choices:
- An unanswered state is resent every `resend_s` (that is also how the plant waits
  for an autopilot that is not up yet); answers with another time_usec are stale,
  counted and ignored.
- Disarmed (or before any actuator message) and LANDED: time stands still, nothing to
  simulate; the state is repeated every `idle_s` so the autopilot keeps running and
  an armed flight starts at a deterministic time. Commands are still answered. Unless
  the autopilot flags its answer SETTLING (its estimator is converging on the ground):
  then the clock runs, the sensors with it, until the estimator is ready, at a simulated
  time the sensors alone decide.
- Disarmed means rotors commanded to 0 whatever the controls say (as PX4's Gazebo
  bridge), so a vehicle disarmed in the air falls.

Real time (`speedup` X): step n is due at start + n * dt / X on the wall clock, one
step per timer, ODOMETRY after each. Fallen behind by more than `max_lag_periods`,
the schedule skips ahead (no burst of catch-up steps) and the skipped periods are
counted as lag. Rotor commands are the latest received (zero-order hold); none for
`command_timeout_s` (autopilot gone) or disarmed: rotors commanded to 0.

Both: AFTC_PLANT_TRUTH every `truth_period_s` of simulated time and whenever a fault
takes effect or is cleared, a payload is picked up or dropped, the GPS goes off or comes
back (then with a STATUSTEXT from the plant); commands
COMMAND_LONG / COMMAND_INT for (sysid, PLANT_COMPID) go to fault_commands through a
CommandDispatcher (acks to the sender's ids). Undecodable bytes are counted per
datagram, never raised; a datagram carries whole frames, so a truncated frame at its
end is dropped with it rather than joined to the next datagram.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py import first_period
from firmware_py.mavlink.command import CommandDispatcher
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil_sensors import encode_hil_gps, encode_hil_sensor, encode_hil_state
from firmware_py.mavlink.hil import (PLANT_COMPID, decode_actuators, encode_odometry, is_armed, is_settling,
                                     rotor_commands)
from firmware_py.mavlink.wire import statustext
from sim_bridge.plant import dynamics
from sim_bridge.hil import fault_commands
from sim_bridge.plant.plant import Plant

AUTOPILOT_COMPID = aftc.MAV_COMP_ID_AUTOPILOT1
# AFTC_PLANT_TRUTH.status: 0 landed, 1 airborne, 2 crashed (dynamics numbers them otherwise).
WIRE_STATUS = {dynamics.LANDED: 0, dynamics.AIRBORNE: 1, dynamics.CRASHED: 2}


class HilServer:
    """One plant on one HIL link. `stats()`: sim time and the counters states_sent,
    actuators (accepted), stale, foreign (actuators from another system/component),
    bad_datagrams, resends (unanswered states), lag_periods, command_timeouts."""

    def __init__(self, plant: Plant, sysid: int, lockstep: bool, *, speedup: float = 1.0,
                 resend_s: float = 0.1, idle_s: float = 0.02, truth_period_s: float = 0.02,
                 command_timeout_s: float = 0.5, max_lag_periods: int = 4,
                 duration_s: float | None = None):
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError("speedup must be a finite number > 0")
        self.plant, self.sysid, self.lockstep = plant, sysid, lockstep
        self.resend_s, self.idle_s = resend_s, idle_s
        self.command_timeout_s, self.max_lag_periods = command_timeout_s, max_lag_periods
        self._truth_period = max(1, round(truth_period_s * 1e6))
        self._end_usec = None if duration_s is None else math.ceil(duration_s * 1e6 - 1e-3)
        self._wall_period = plant.dt / speedup
        self._w_max = plant.airframe.omega_max_rad_s
        self._tx = aftc.MAVLink(None, srcSystem=sysid, srcComponent=PLANT_COMPID)
        self._rx = aftc.MAVLink(None)
        self._rx.robust_parsing = True
        self.commands = CommandDispatcher(sysid, PLANT_COMPID)
        fault_commands.register(self.commands, plant)
        self._out: list[bytes] = []
        self._w_cmd = np.zeros(4)
        self._next_truth = 0
        self._sensor_t, self._sensor_out = -1, []
        self._last_send: float | None = None     # wall time of the last ODOMETRY
        self._answered = False                   # lockstep: current state answered (idle)
        self._start = 0.0                        # real time: wall time of step 0
        self._k = 0                              # real time: steps taken
        self._last_command = -math.inf           # real time: wall time of the last actuators
        self.done = False                        # duration reached
        self.counters = dict(states_sent=0, actuators=0, stale=0, foreign=0, bad_datagrams=0,
                             resends=0, lag_periods=0, command_timeouts=0)

    def start(self, now: float) -> None:
        """Send the initial state and start the clock."""
        self._start = now
        self._send_state(now)

    def receive_datagram(self, data: bytes, now: float) -> None:
        fast = decode_actuators(data, self._w_max)           # the lockstep hot path
        if fast is not None:
            sysid, compid, t_usec, w, armed, _, settling = fast
            if (sysid, compid) != (self.sysid, AUTOPILOT_COMPID):
                self.counters["foreign"] += 1
            else:
                self._on_actuators(t_usec, w, armed, now, settling)
            return
        try:
            msgs = self._rx.parse_buffer(data) or []
        except Exception:        # robust parsing reports framing/CRC errors; anything else is garbage too
            msgs = [None]
        bad = self._rx.buf_len() > 0
        if bad:
            self._reset_parser()
        for msg in msgs:
            if msg is None or msg.get_type() == "BAD_DATA":
                bad = True
            else:
                self._handle(msg, now)
        self.counters["bad_datagrams"] += bad

    def datagrams_to_send(self, now: float) -> list[bytes]:
        out, self._out = self._out, []
        return out

    def get_timer(self) -> float | None:
        if self._last_send is None or self.done:
            return None
        if self.lockstep:
            return self._last_send + (self.idle_s if self._answered else self.resend_s)
        return self._start + (self._k + 1) * self._wall_period

    def handle_timer(self, now: float) -> None:
        deadline = self.get_timer()
        if deadline is None or now < deadline:
            return
        if self.lockstep:
            self.counters["resends"] += not self._answered
            self._send_state(now)
            return
        behind = int((now - deadline) / self._wall_period)
        if behind > self.max_lag_periods:
            self._start += behind * self._wall_period
            self.counters["lag_periods"] += behind
        self._k += 1
        if now - self._last_command > self.command_timeout_s and np.any(self._w_cmd):
            self._w_cmd = np.zeros(4)
            self.counters["command_timeouts"] += 1
        self._step(now)

    def stats(self) -> dict:
        return dict(time_s=self.plant.time_s, **self.counters)

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS":
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.sysid, AUTOPILOT_COMPID):
                self.counters["foreign"] += 1
            else:
                self._actuators(msg, now)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self.commands.receive(msg, now)
            for reply in self.commands.messages_to_send(now):
                self._emit(reply)
            self._report()

    def _actuators(self, msg, now: float) -> None:
        self._on_actuators(msg.time_usec, rotor_commands(msg, self._w_max), is_armed(msg), now,
                           is_settling(msg))

    def _on_actuators(self, t_usec: int, w, armed: bool, now: float, settling: bool = False) -> None:
        if self.lockstep and t_usec != self.plant.time_usec:
            self.counters["stale"] += 1
            return
        self.counters["actuators"] += 1
        self._w_cmd = w if armed else np.zeros(4)
        if not self.lockstep:
            self._last_command = now
        elif self.done or (not armed and not settling and self.plant.status[0] == dynamics.LANDED):
            self._answered = True
        else:
            self._step(now)

    def _step(self, now: float) -> None:
        self.plant.step(self._w_cmd)
        self._send_state(now)
        self.done = self._end_usec is not None and self.plant.time_usec >= self._end_usec

    def _send_state(self, now: float) -> None:
        t = self.plant.time_usec
        if self.plant.sensors is None:
            self._out.append(encode_odometry(self._tx, t, self.plant.measured()))
        else:
            self._out += self._sensor_frames(t)
        self.counters["states_sent"] += 1
        if self.counters["states_sent"] == 1:
            first_period.mark("plant")
        self._last_send, self._answered = now, False
        self._report(periodic=t >= self._next_truth)
        if t >= self._next_truth:
            self._next_truth = (t // self._truth_period + 1) * self._truth_period

    def _sensor_frames(self, t: int) -> list[bytes]:
        """The period's HIL_GPS fixes then HIL_SENSOR (a resend repeats them unchanged)."""
        if self._sensor_t != t:
            p, r = self.plant, self.plant.reading
            frames = [encode_hil_gps(self._tx, t, f.pos_enu, f.vel_enu, p.sensors.home, eph_m=f.eph_m,
                                     epv_m=f.epv_m, fix_type=f.fix_type, satellites=f.satellites)
                      for f in p.gps_fixes]
            frames.append(encode_hil_sensor(self._tx, t, r.accel, r.gyro, r.mag, r.abs_pressure_hpa,
                                            r.pressure_alt_m, r.temperature_c, r.fields_updated))
            self._sensor_t, self._sensor_out = t, frames
        return self._sensor_out

    def _report(self, periodic: bool = False) -> None:
        """Plant truth if due or if faults changed, then the plant's fault messages."""
        events = self.plant.drain_events()
        if periodic or events:
            truth = self.plant.truth()
            self._emit(aftc.MAVLink_aftc_plant_truth_message(
                truth.time_usec, truth.effectiveness.tolist(), truth.rotor_speed.tolist(),
                list(truth.fault_type), truth.stuck_mask, WIRE_STATUS[truth.status]))
            p = self.plant
            if p.sensors is not None:                      # ground truth for logs and metrics
                self._out.append(encode_hil_state(self._tx, p.time_usec, p.state, p.sensors.home,
                                                  p.specific_force[0]))
        for event in events:
            severity = aftc.MAV_SEVERITY_INFO if event.is_recovery else aftc.MAV_SEVERITY_WARNING
            for msg in statustext(event.text(), severity):
                self._emit(msg)

    def _emit(self, msg) -> None:
        self._out.append(msg.pack(self._tx))
        self._tx.seq = (self._tx.seq + 1) % 256      # pack() leaves the sequence to send()

    def _reset_parser(self) -> None:
        self._rx.buf = bytearray()
        self._rx.buf_index = 0
        self._rx.expected_length = aftc.HEADER_LEN_V1 + 2
