"""The autopilot's MAVLink node without I/O: links, protocols, routing and the vehicle.

Datagrams and times in (`receive_gcs`, `receive_hil`, `tick`, `service`), datagrams
out (`datagrams_to_send`), next deadline (`get_timer`, wall clock). The asyncio
shell (`autopilot.py`) only moves bytes and time.

Clocks:
- vehicle time: the plant's timestamps in lockstep (a restarted plant's, whose clock
  starts again, offset to continue it), the loop's own schedule in real time. The
  controller, navigator and FDI run on it.
- link time: paces the telemetry streams. In a lockstep flight (armed, plant there) it
  is the vehicle time alone, its grids started afresh at the flight's first step, so
  the streams sample the flight at the same simulated instants however fast or loaded
  the machine (a report is the same to the last digit); a HEARTBEAT still goes out at
  least every HEARTBEAT_FLOOR_S of wall time, for a ground station's link check. Else
  it advances by max(vehicle time elapsed, wall time elapsed): streams flow while the
  plant's clock stands still (disarmed on the ground) and in real time.
- wall time: protocol timeouts and failsafes (a ground station answers and sends
  heartbeats in wall time, whatever the simulation's speed).

Routing (a MAVLink router's rules): frames for the plant's component go to the HIL
link untouched; what the plant sends other than its state (acks, STATUSTEXT,
AFTC_PLANT_TRUTH) is relayed to the GCS links without being interpreted; frames
for other systems are dropped and counted. Replies to a request go to the link it
came from; timer-driven output and telemetry go to every GCS link.

Fault commands sent to the autopilot (compid 1) are forwarded to the plant as the
autopilot's own COMMAND_LONG and the GCS is acked IN_PROGRESS, then with the
plant's answer. The vehicle never sees their parameters.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from firmware_py import first_period
from firmware_py.airframe import Airframe
from firmware_py.commander import Commander
from firmware_py.core.state import X_PSI
from firmware_py.fdi_plugin import Detector, PluggedDetector
from firmware_py.frames import Home
from firmware_py.mavlink import ftp, hil, modes, telemetry
from firmware_py.mavlink.command import Command, CommandDenied, CommandDispatcher, Outcome
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil_sensors import HilGps, decode_hil_gps, decode_hil_sensor
from firmware_py.mavlink.link import Addr, Link, signing_timestamp
from firmware_py.mavlink.mission import CurrentChanged, MissionCleared, MissionProtocol, MissionUploaded
from firmware_py.mavlink.params import ParamChanged, ParamProtocol, ParamTable
from firmware_py.mavlink.streams import StreamScheduler
from firmware_py.mavlink.wire import statustext
from firmware_py.vehicle import Vehicle, vehicle_config

log = logging.getLogger("aftc.autopilot")

COMPID = aftc.MAV_COMP_ID_AUTOPILOT1
PLANT_COMMANDS = (aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, aftc.MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS,
                  aftc.MAV_CMD_AFTC_PAYLOAD, aftc.MAV_CMD_INJECT_FAILURE)
PLANT_ACK_TIMEOUT_S = 0.5
PLANT_ACK_RETRIES = 3
SERVICE_PERIOD_S = 0.01          # wall: how often the shell should call service() at least
HOUSEKEEPING_S = 0.002           # wall: protocol timers, failsafes, events at most this often
HEARTBEAT_FLOOR_S = 1.0          # wall: a HEARTBEAT at least this often when paced by the plant


@dataclass(frozen=True)
class NodeConfig:
    sysid: int
    lockstep: bool
    airframe: Airframe
    home: Home
    speedup: float = 1.0
    detector: Detector | None = None      # a detector plug-in (fdi_plugin.py) flown in the loop


@dataclass
class _PendingPlantCommand:
    sender: tuple[int, int]
    msg: object
    deadline: float
    tries: int


_TRUTH_IDS = (aftc.MAVLINK_MSG_ID_AFTC_PLANT_TRUTH, aftc.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)


def _is_plant_truth(frame: bytes, sysid: int) -> bool:
    """One unsigned MAVLink 2 AFTC_PLANT_TRUTH or HIL_STATE_QUATERNION frame from our plant
    (by its header alone: the autopilot never decodes the plant's truth, it relays it)."""
    return (len(frame) > 12 and frame[0] == 0xFD and frame[2] == 0 and len(frame) == frame[1] + 12
            and frame[5] == sysid and frame[6] == hil.PLANT_COMPID
            and frame[7] | frame[8] << 8 | frame[9] << 16 in _TRUTH_IDS)


class AutopilotNode:
    def __init__(self, cfg: NodeConfig, table: ParamTable, gcs_links: list[Link], hil_link: Link,
                 wall_now: float, unix_now: float):
        self.cfg = cfg
        self.table = table
        self.links = gcs_links
        self.hil = hil_link
        vcfg = vehicle_config(table, cfg.airframe, cfg.home)
        plugged = (None if cfg.detector is None
                   else PluggedDetector(cfg.detector, 1, cfg.airframe, 1.0 / vcfg.control_hz))
        self.vehicle = Vehicle(vcfg, plugged)
        self.dt = self.vehicle.dt
        self.params = ParamProtocol(table, cfg.sysid, COMPID)
        self.mission = MissionProtocol(cfg.sysid, COMPID)
        self.mission.state_of = self.vehicle.mission_state
        self.commands = CommandDispatcher(cfg.sysid, COMPID)
        self.streams = StreamScheduler()
        self._out: list[tuple[Link, bytes, Addr]] = []
        self._answer: list[tuple[Link, bytes, Addr]] = []    # motor commands for the plant
        self._period_rest: tuple[float, float] | None = None  # lockstep: telemetry still to do
        self._wall0 = self._wall_last = wall_now
        self._link_now = 0.0
        self._sim_last = 0.0
        self._sim_paced = False                  # link time = vehicle time (a lockstep flight)
        self._heartbeat_wall = -math.inf
        self._unix0 = unix_now
        self.plant_addr: Addr | None = None
        self._last_state_wall: float | None = None
        self._last_t_usec = -1                   # lockstep: the plant's last timestamp run
        self._t_offset_usec = 0                  # lockstep: vehicle time - the plant's time
        self._last_armed = False
        self._newest: tuple[int, np.ndarray] | None = None
        self._w = np.zeros(4)
        self._gcs_seen: float | None = None
        self._pending: dict[int, _PendingPlantCommand] = {}
        self.ticks = 0
        self._housekept = -math.inf
        self._last_mode, self._last_armed_sent = None, None
        self.stats = {"states": 0, "stale_states": 0, "bad_states": 0, "foreign": 0,
                      "relayed": 0, "routed_to_plant": 0, "stale_gps": 0}
        self._gps_usec = -1
        for c, handler in Commander(self.vehicle, self.mission.set_current).handlers().items():
            self.commands.register(c, handler)
        for c in PLANT_COMMANDS:
            self.commands.register(c, self._route_to_plant)
        d = self.commands
        d.register(aftc.MAV_CMD_REQUEST_MESSAGE, self._request_message)
        d.register(aftc.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                   lambda cmd: self._reply(telemetry.autopilot_version(cfg.sysid)))
        d.register(aftc.MAV_CMD_GET_HOME_POSITION,
                   lambda cmd: self._reply(*telemetry.BUILDERS["HOME_POSITION"](self.vehicle.snapshot())))
        d.register(aftc.MAV_CMD_SET_MESSAGE_INTERVAL, self._set_interval)
        d.register(aftc.MAV_CMD_GET_MESSAGE_INTERVAL, self._get_interval)
        self._post_ack: list = []
        self._reply_link: Link | None = None

    # ---- clocks ----------------------------------------------------------------
    @property
    def link_now(self) -> float:
        return self._link_now

    def _advance(self, wall: float, sim: float | None = None) -> None:
        d_wall = max(0.0, wall - self._wall_last)
        d_sim = 0.0
        if sim is not None:
            d_sim = max(0.0, sim - self._sim_last)
            self._sim_last = sim
        self._wall_last = max(self._wall_last, wall)
        flying = self.cfg.lockstep and self.vehicle.armed and self.vehicle.plant_ok
        if flying and d_sim > 0.0 and not self._sim_paced:
            self._sim_paced = True
            self.streams.regrid()          # every grid from this simulated instant
        elif not flying:
            self._sim_paced = False
        self._link_now += d_sim if self._sim_paced else max(d_wall, d_sim)

    # ---- input: ground stations --------------------------------------------------
    def receive_gcs(self, link: Link, data: bytes, addr: Addr, wall: float) -> None:
        self._finish_period()
        self._advance(wall)
        for msg in link.receive(data, addr, wall):
            self._on_gcs_message(link, msg, wall)
        self._flush(link)

    def _on_gcs_message(self, link: Link, msg, wall: float) -> None:
        sysid = self.cfg.sysid
        kind = msg.get_type()
        target_sys = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if kind == "HEARTBEAT":
            if msg.type == aftc.MAV_TYPE_GCS:
                if self._gcs_seen is not None and not self.vehicle.gcs_ok:
                    self._text(aftc.MAV_SEVERITY_INFO, "GCS link regained")
                self._gcs_seen = wall
                self.vehicle.gcs_ok = True
            return
        if target_sys not in (0, sysid):
            link.stats.not_for_us += 1
            return
        if target_comp == hil.PLANT_COMPID:
            self._to_plant(msg.get_msgbuf())
            return
        if target_comp not in (0, COMPID):
            link.stats.not_for_us += 1
            return
        if kind == "SETUP_SIGNING":
            self._setup_signing(msg)
            return
        if kind == "FILE_TRANSFER_PROTOCOL":
            if (reply := ftp.answer(msg)) is not None:
                self._reply(reply)
            return
        if kind == "REQUEST_DATA_STREAM":
            self.streams.request_data_stream(msg.req_stream_id, msg.req_message_rate, msg.start_stop)
            return
        if kind == "SET_MODE":
            custom = msg.base_mode & aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            name = modes.mode_from_custom(msg.custom_mode) if custom else None
            reason = self.vehicle.set_mode(name) if name else "mode not supported"
            if reason:
                self._text(aftc.MAV_SEVERITY_WARNING, f"SET_MODE: {reason}")
            return
        now = wall
        self._reply_link = link
        self.params.receive(msg, now)
        self.mission.receive(msg, now)
        self.commands.receive(msg, now)
        self._reply_link = None
        self._drain_protocol_events()

    def _setup_signing(self, msg) -> None:
        key = bytes(msg.secret_key)
        stamp = max(msg.initial_timestamp, signing_timestamp(self._unix0 + self._wall_last - self._wall0))
        for link in self.links:
            link.set_key(key, stamp)
        self._text(aftc.MAV_SEVERITY_NOTICE, "Signing " + ("enabled" if any(key) else "disabled"))
        self.on_signing_key(key if any(key) else None)

    def on_signing_key(self, key: bytes | None) -> None:
        """Overridden by the shell to persist the key."""

    # ---- input: the plant ----------------------------------------------------------
    def receive_hil(self, data: bytes, addr: Addr, wall: float) -> None:
        self._finish_period()
        v = self.vehicle
        try:
            fast = hil.decode_odometry(data, None if v.x is None else float(v.x[X_PSI]))
        except ValueError:
            self.stats["bad_states"] += 1
            return
        if fast is None:                            # realistic sensors: HIL_SENSOR, HIL_GPS
            fast = self._decode_sensors(data)
        if fast is not None:                        # the lockstep hot path: one state frame
            sysid, compid, t_usec, x = fast
            if (sysid, compid) != (self.cfg.sysid, hil.PLANT_COMPID):
                self.stats["foreign"] += 1
                return
            self.plant_addr = addr
            self.hil.stats.received += 1
            if isinstance(x, HilGps):
                self._on_gps(x)
            else:
                self._on_state(t_usec, x, wall)
            return
        if _is_plant_truth(data, self.cfg.sysid):
            # relayed as it came, never decoded: the autopilot does not read the plant's truth
            self.plant_addr = addr
            self.stats["relayed"] += 1
            for link in self.links:
                frame = link.relay(data)
                for dest in link.destinations(wall):
                    self._out.append((link, frame, dest))
            return
        for msg in self.hil.receive(data, addr, wall):
            if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.cfg.sysid, hil.PLANT_COMPID):
                self.stats["foreign"] += 1
                continue
            self.plant_addr = addr
            kind = msg.get_type()
            if kind == "ODOMETRY":
                try:
                    x = hil.state_from_odometry(msg, None if v.x is None else float(v.x[X_PSI]))
                except ValueError:
                    self.stats["bad_states"] += 1
                    continue
                self._on_state(int(msg.time_usec), x, wall)
            elif (kind == "COMMAND_ACK" and msg.target_system == self.cfg.sysid
                  and msg.target_component == COMPID):
                self._on_plant_ack(msg)
            else:
                self.stats["relayed"] += 1
                frame = msg.get_msgbuf()
                for link in self.links:
                    for dest in link.destinations(wall):
                        self._out.append((link, link.relay(frame), dest))

    def _decode_sensors(self, data: bytes):
        """(sysid, compid, time_usec, HilSensor or HilGps) of a lone sensor frame, or None."""
        got = decode_hil_sensor(data) or decode_hil_gps(data, self.cfg.home)
        if got is None:
            return None
        sysid, compid, m = got
        return sysid, compid, m.time_usec, m

    def _on_gps(self, fix: HilGps) -> None:
        if fix.time_usec <= self._gps_usec or fix.fix_type < aftc.GPS_FIX_TYPE_3D_FIX:
            self.stats["stale_gps"] += 1              # a resent period's fix, or no 3D fix
            return
        self._gps_usec = fix.time_usec
        self.vehicle.gps(fix.pos_enu, fix.vel_enu, fix.eph_m, fix.epv_m)

    def _measure(self, t: float, m) -> np.ndarray | None:
        """The state to fly on: ODOMETRY's as it is, HIL_SENSOR's through the estimator."""
        if isinstance(m, np.ndarray):
            return m
        return self.vehicle.estimate(t, m.gyro, m.accel, m.mag, m.pressure_alt_m, m.fields_updated)

    def _on_state(self, t_usec: int, x, wall: float) -> None:
        v = self.vehicle
        self.stats["states"] += 1
        if self.stats["states"] == 1:
            first_period.mark("autopilot")
        self._last_state_wall = wall
        if not v.plant_ok:
            self._plant_back(t_usec)
        if not self.cfg.lockstep:
            est = self._measure((t_usec + self._t_offset_usec) / 1e6, x)
            if est is not None:
                self._newest = (t_usec, est)
            return
        same, sensors = t_usec == self._last_t_usec, not isinstance(x, np.ndarray)
        if same and v.armed and self._last_armed or same and sensors and v.armed == self._last_armed:
            self.stats["stale_states"] += 1          # a resend: answer again, do not re-run
        elif v.armed and t_usec < self._last_t_usec:
            self.stats["stale_states"] += 1
            return
        else:
            t = (t_usec + self._t_offset_usec) / 1e6
            # an estimator never takes a sample twice: armed on a resent one, fly its estimate
            est = v.x if same and sensors else self._measure(t, x)
            self._w = v.control(t, est).copy() if est is not None else np.zeros(4)
            self._last_t_usec, self._last_armed = t_usec, v.armed
            self.ticks += 1
        self._send_actuators(t_usec)
        # The rest of the period (telemetry) waits until the shell has sent the answer
        # (answer_to_send): the plant then steps while this node does it.
        self._period_rest = (wall, (t_usec + self._t_offset_usec) / 1e6)

    def _plant_back(self, t_usec: int) -> None:
        """The plant's first state, or its first since it was declared lost. In lockstep a
        timestamp before the last one run is a restarted plant: a new timeline, which the
        vehicle's clock continues (never going back) and no state of it is stale. A plant
        that only stalled in lockstep continues its timeline, its clock having stood still
        with its state; in real time the plant's time went on without the controller."""
        same_timeline = self.cfg.lockstep and t_usec >= self._last_t_usec
        if self.cfg.lockstep and not same_timeline:
            self._t_offset_usec += self._last_t_usec + round(self.dt * 1e6) - t_usec
            self._last_t_usec = -1
        self.vehicle.plant_regained(same_timeline)

    def _finish_period(self) -> None:
        if self._period_rest is not None:
            wall, t = self._period_rest
            self._period_rest = None
            self._advance(wall, t)
            self._after_control(wall)

    def answer_to_send(self) -> list[tuple[Link, bytes, Addr]]:
        """Only the motor commands the last state asked for: in lockstep a shell sends them
        before the rest (datagrams_to_send), so the plant steps while the node works on."""
        out, self._answer = self._answer, []
        return out

    def tick(self, wall: float) -> None:
        """One real-time control period (the shell calls it on its schedule)."""
        v = self.vehicle
        t = self.ticks * self.dt
        self.ticks += 1
        if self._newest is not None:
            t_usec, x = self._newest
            if v.plant_ok:                 # else hold the last command (FS_PLANT_ACTION)
                self._w = v.control(t, x).copy()
            self._send_actuators(t_usec)
        self._advance(wall, t)
        self._after_control(wall)

    def _send_actuators(self, t_usec: int) -> None:
        if self.plant_addr is None:
            return
        frame = hil.encode_actuators(self.hil.mav, t_usec, self._w, self.cfg.airframe.omega_max_rad_s,
                                     self.vehicle.armed, self.cfg.lockstep, settling=self.vehicle.settling)
        self._answer.append((self.hil, frame, self.plant_addr))

    def _to_plant(self, frame: bytes) -> None:
        if self.plant_addr is None:
            return
        self.stats["routed_to_plant"] += 1
        self._out.append((self.hil, frame, self.plant_addr))

    # ---- fault commands, routed to the plant -----------------------------------------
    def _route_to_plant(self, cmd: Command) -> Outcome:
        if self.plant_addr is None:
            raise CommandDenied("plant not connected")
        if cmd.command == aftc.MAV_CMD_INJECT_FAILURE and not self.table["SYS_FAILURE_EN"]:
            raise CommandDenied("failure injection disabled (SYS_FAILURE_EN = 0)")
        if cmd.command in self._pending and self._pending[cmd.command].sender != cmd.sender:
            raise CommandDenied("another fault command is in progress")
        p = cmd.params
        msg = aftc.MAVLink_command_long_message(self.cfg.sysid, hil.PLANT_COMPID, cmd.command, 0, *p)
        self._pending[cmd.command] = _PendingPlantCommand(cmd.sender, msg, self._wall_last + PLANT_ACK_TIMEOUT_S, 1)
        self._out.append((self.hil, self.hil.pack(msg), self.plant_addr))
        return Outcome(aftc.MAV_RESULT_IN_PROGRESS)

    def _on_plant_ack(self, msg) -> None:
        pending = self._pending.pop(msg.command, None)
        if pending is None or msg.result == aftc.MAV_RESULT_IN_PROGRESS:
            return
        self.commands.finish(pending.sender, msg.command,
                             Outcome(msg.result, progress=msg.progress, result_param2=msg.result_param2),
                             self._wall_last)
        self._flush()

    def _plant_timeouts(self, wall: float) -> None:
        for command, p in list(self._pending.items()):
            if wall < p.deadline:
                continue
            if p.tries >= PLANT_ACK_RETRIES or self.plant_addr is None:
                del self._pending[command]
                self.commands.finish(p.sender, command,
                                     Outcome(aftc.MAV_RESULT_FAILED, "plant did not answer"), wall)
                continue
            p.tries += 1
            p.deadline = wall + PLANT_ACK_TIMEOUT_S
            p.msg.confirmation = p.tries - 1
            self._out.append((self.hil, self.hil.pack(p.msg), self.plant_addr))

    # ---- requests for messages ----------------------------------------------------------
    def _reply(self, *msgs) -> int:
        self._post_ack.extend(msgs)
        return aftc.MAV_RESULT_ACCEPTED

    def _request_message(self, cmd: Command) -> int:
        msg_id = int(cmd.number(1, 0, 2 ** 24 - 1))
        snap = self.vehicle.snapshot()
        if msg_id == aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return self._reply(telemetry.autopilot_version(self.cfg.sysid))
        if msg_id == aftc.MAVLINK_MSG_ID_AVAILABLE_MODES:
            index = cmd.params[1]
            index = int(index) if math.isfinite(index) else 0
            msgs = telemetry.available_modes() if index == 0 else telemetry.available_modes_one(index)
            if not msgs:
                raise CommandDenied(f"no mode {index}")
            return self._reply(*msgs)
        if msg_id == aftc.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self._get_interval(Command(cmd.command, (cmd.params[1],) + cmd.params[1:], cmd.sender))
        entry = aftc.mavlink_map.get(msg_id)
        builder = telemetry.BUILDERS.get(entry.msgname) if entry else None
        if builder is None:
            raise CommandDenied(f"message {msg_id} not available")
        msgs = builder(snap)
        if not msgs:
            raise CommandDenied(f"message {entry.msgname} not available yet")
        return self._reply(*msgs)

    def _set_interval(self, cmd: Command) -> int:
        msg_id = cmd.number(1, 0, 2 ** 24 - 1)
        return self.streams.set_interval(int(msg_id), cmd.params[1])

    def _get_interval(self, cmd: Command) -> int:
        msg_id = int(cmd.number(1, 0, 2 ** 24 - 1))
        return self._reply(aftc.MAVLink_message_interval_message(msg_id, self.streams.interval_us(msg_id)))

    # ---- periodic work --------------------------------------------------------------
    def service(self, wall: float) -> None:
        """Timers, telemetry and failsafes; called by the shell at least every SERVICE_PERIOD_S."""
        self._finish_period()
        self._advance(wall)
        self._housekept = wall
        self._housekeeping(wall)
        self._after_control(wall)

    def _after_control(self, wall: float) -> None:
        # Housekeeping at most every HOUSEKEEPING_S of wall time (a lockstep flight calls
        # this thousands of times a second); vehicle events and telemetry every period.
        if wall - self._housekept >= HOUSEKEEPING_S or self.vehicle.events:
            self._housekept = wall
            self._housekeeping(wall)
        due = self.streams.due(self._link_now)
        if self.vehicle.mode != self._last_mode or self.vehicle.armed != self._last_armed_sent:
            # the spec wants CURRENT_MODE on every change; a HEARTBEAT tells a GCS at once
            self._last_mode, self._last_armed_sent = self.vehicle.mode, self.vehicle.armed
            due = list(dict.fromkeys(due + ["CURRENT_MODE", "HEARTBEAT"]))
        elif self._sim_paced and self._heartbeat_overdue(wall) and "HEARTBEAT" not in due:
            due.append("HEARTBEAT")        # a lockstep flight slower than real time
        if "HEARTBEAT" in due:
            self._heartbeat_wall = wall
        if due:
            snap = self.vehicle.snapshot()
            for name in due:
                for msg in telemetry.BUILDERS[name](snap):
                    self._broadcast(msg)

    def _heartbeat_overdue(self, wall: float) -> bool:
        since = wall - self._heartbeat_wall
        return since >= HEARTBEAT_FLOOR_S and since >= self.streams.interval_us(aftc.MAVLINK_MSG_ID_HEARTBEAT) * 1e-6

    def _housekeeping(self, wall: float) -> None:
        now = wall
        for proto in (self.params, self.mission):
            timer = proto.get_timer()
            if timer is not None and timer <= now:
                proto.handle_timer(now)
        self._drain_protocol_events()
        self._plant_timeouts(wall)
        self._failsafes(wall)
        for kind, payload in self.vehicle.drain_events():
            if kind == "text":
                self._text(*payload)
            elif kind == "reached":
                self._broadcast(aftc.MAVLink_mission_item_reached_message(payload))
            elif kind == "log":
                log.error("%s", payload)
        if self.mission.current != self.vehicle.mission_seq and not self.mission.busy:
            if 0 <= self.vehicle.mission_seq < len(self.mission.items):
                self.mission.set_current(self.vehicle.mission_seq)
        self._flush()

    def _failsafes(self, wall: float) -> None:
        fs = self.vehicle.cfg.failsafe
        if (self._last_state_wall is not None and self.vehicle.plant_ok
                and wall - self._last_state_wall > fs.plant_timeout_s):
            self.vehicle.plant_lost()
        if (fs.gcs_timeout_s > 0 and self._gcs_seen is not None and self.vehicle.gcs_ok
                and wall - self._gcs_seen > fs.gcs_timeout_s):
            self.vehicle.gcs_lost()

    def _drain_protocol_events(self) -> None:
        while (ev := self.mission.next_event()) is not None:
            if isinstance(ev, MissionUploaded):
                reason = self.vehicle.set_mission(self.mission.items)
                if reason:
                    self._text(aftc.MAV_SEVERITY_WARNING, f"Mission not flyable: {reason}")
                else:
                    self._text(aftc.MAV_SEVERITY_INFO, f"Mission of {len(self.mission.items)} items accepted")
            elif isinstance(ev, MissionCleared):
                self.vehicle.set_mission(())
            elif isinstance(ev, CurrentChanged):
                self.vehicle.set_current(ev.seq)
        changed = False
        while (ev := self.params.next_event()) is not None:
            changed |= isinstance(ev, ParamChanged)
        if changed:
            self.on_params_changed()
            try:
                self.vehicle.reconfigure(vehicle_config(self.table, self.cfg.airframe, self.cfg.home))
            except ValueError as err:
                self._text(aftc.MAV_SEVERITY_WARNING, f"Parameters not applied: {err}"[:50])

    def on_params_changed(self) -> None:
        """Overridden by the shell to persist the table."""

    # ---- output -------------------------------------------------------------------------
    def _text(self, severity: int, text: str) -> None:
        log.info("%s", text)
        for msg in statustext(text, severity):
            self._broadcast(msg)

    def _broadcast(self, msg) -> None:
        # Unsigned links share one frame (one sequence number for the component, as
        # MAVLink allows); a signing link needs its own signature.
        shared = None
        for link in self.links:
            if link.signing:
                frame = link.pack(msg)
            else:
                if shared is None:
                    shared = link.pack(msg)
                frame = shared
            for dest in link.destinations(self._wall_last):
                self._out.append((link, frame, dest))

    def _flush(self, reply_link: Link | None = None) -> None:
        """Protocol output: to the link a request came from, else to every GCS link."""
        msgs = []
        for proto in (self.params, self.mission, self.commands):
            msgs += proto.messages_to_send(self._wall_last)
        msgs += self._post_ack
        self._post_ack = []
        if not msgs:
            return
        links = [reply_link] if reply_link is not None else self.links
        for link in links:
            dests = link.destinations(self._wall_last)
            for msg in msgs:
                frame = link.pack(msg)
                for dest in dests:
                    self._out.append((link, frame, dest))

    def datagrams_to_send(self) -> list[tuple[Link, bytes, Addr]]:
        """Everything to send, the plant's answer first; finishes the period's work first."""
        self._finish_period()
        out, self._answer, self._out = self._answer + self._out, [], []
        return out

    def get_timer(self, wall: float) -> float:
        """Next wall-clock deadline (protocol timers are wall time; link time never runs slower)."""
        deadline = wall + SERVICE_PERIOD_S
        for proto in (self.params, self.mission):
            t = proto.get_timer()
            if t is not None:
                deadline = min(deadline, t)
        nxt = self.streams.next_deadline()
        if nxt is not None and not self._sim_paced:      # paced by the plant's states
            deadline = min(deadline, wall + max(0.0, nxt - self._link_now))
        return deadline
