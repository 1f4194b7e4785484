"""A real third-party SDK, MAVSDK (PyPI `mavsdk` 4.x), connects to the vehicle and flies it.

mavsdk 4.x is the native binding: it loads MAVSDK's C++ library (libcmavsdk.so, in the
wheel) in this process; there is no mavsdk_server and no gRPC port (that API lives on as
`mavsdk-grpc`). MAVSDK is on the API link, bound to loopback only; the harness's pymavlink
keeps the GCS link. A small tap between the two copies every datagram through and records
the protocol frames (not the streams), so the test can check what MAVSDK actually sent and
what we answered, and a failure shows that exchange.

What MAVSDK does with our MAV_AUTOPILOT_GENERIC vehicle (v4.1.0, as recorded by the tap):
- it decodes HEARTBEAT.custom_mode as PX4's (AUTO.LOITER is HOLD, AUTO.MISSION is MISSION...);
- mission.start_mission(), action.hold(), action.return_to_launch() are all DO_SET_MODE
  (param1 129 = CUSTOM_MODE_ENABLED | SAFETY_ARMED copied from the heartbeat, param2 AUTO 4,
  param3 the sub mode); action.land() is NAV_LAND, action.takeoff() NAV_TAKEOFF with param7
  = its own takeoff altitude (kept locally for a generic autopilot: no parameter is set);
- a MissionItem is a NAV_WAYPOINT in MAV_FRAME_GLOBAL_RELATIVE_ALT (3), followed by a
  DO_CHANGE_SPEED in MAV_FRAME_MISSION (2) when it has a speed;
- VehicleAction.TAKEOFF / LAND become NAV_TAKEOFF / NAV_LAND with params 1-4 NaN, and
  loiter_time_s a NAV_DELAY in MAV_FRAME_MISSION: accepted (checked); gimbal and camera
  actions are UNSUPPORTED, rightly (there is neither);
- action.get_return_to_launch_altitude() is UNSUPPORTED for a generic autopilot (MAVSDK's
  side: it only knows PX4's and ArduPilot's parameter), so it is not used here;
- it sends PING (target 0/0) every 5 s, which we do not answer; PING is superseded by
  TIMESYNC in common.xml and MAVSDK only uses the answer for a latency figure;
- upload_mission() straight after another upload_mission() can fail BUSY, without a frame
  sent, although the first was acked and nothing else came from the vehicle: MAVSDK reports
  an upload's result before its transfer queue drops the finished work item (its own
  thread does that next), and refuses an upload while the last one's item is still queued.
  On a loaded 2-core machine its thread can lose that race (8 of 160 uploads straight
  after an upload, under two busy loops; a retry 0.5 ms later went through). So every
  upload here is followed by a download (`_upload`): MAVSDK's queue only starts it
  (MISSION_REQUEST_LIST) once the upload is gone, so the next upload cannot find it,
  whatever the timing (0 of 160 with the download between), and it checks what was stored.

The flight runs in lockstep: MAVSDK's timeouts are wall time and so are all our protocol
answers, so a plant slowed down by a loaded machine only makes the flight take longer in
wall time, while real time could overrun on two busy cores. The mission is short (4
waypoints 3 m apart, 2.5 m high) and landing is sped up (NAV_LAND_SPD, RTL_ALT) so the
whole session stays well under a minute even when the plant runs at about real time.
"""
from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import threading
import time
import traceback

import pytest

from mavsdk import logging as mavsdk_logging
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync

from firmware_py.frames import Home
from firmware_py.mavlink import modes
from firmware_py.mavlink.dialect import aftc
from sitl import free_ports, sitl

HOME = Home()
SPEED = 2.0                      # m/s, the MissionItems' speed (DO_CHANGE_SPEED items)
ALT = 2.5                        # m above home
CORNERS = ((0.0, 0.0), (3.0, 0.0), (3.0, 3.0), (0.0, 3.0))      # east, north (m)
TAKEOFF_ALT = 1.5
AP_ARGS = ("--param", "NAV_LAND_SPD=1.0", "--param", "RTL_ALT=2.0")
AUTO = modes.PX4_MAIN_AUTO

# the protocol frames the tap records (streams are only copied)
_RECORDED = {"COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK", "SET_MODE", "MISSION_COUNT",
             "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_INT", "MISSION_REQUEST",
             "MISSION_REQUEST_LIST", "MISSION_ACK", "MISSION_SET_CURRENT", "MISSION_CLEAR_ALL",
             "MISSION_ITEM_REACHED", "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST",
             "PARAM_VALUE", "STATUSTEXT", "PING", "TIMESYNC", "REQUEST_DATA_STREAM"}
_RECORDED_IDS = {getattr(aftc, f"MAVLINK_MSG_ID_{name}") for name in _RECORDED}


def _frames(data: bytes):
    """(msgid, frame bytes) of each MAVLink frame in a datagram."""
    i = 0
    while i < len(data):
        if data[i] == 0xFD and i + 10 <= len(data):
            n = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif data[i] == 0xFE and i + 6 <= len(data):
            n, msgid = 8 + data[i + 1], data[i + 5]
        else:
            return
        yield msgid, data[i:i + n]
        i += n


class Tap:
    """UDP relay autopilot API link <-> MAVSDK, recording the protocol frames both ways.

    The autopilot sends to `listen` (the API port the tap binds) and reads from `ap`
    (its api_bind); MAVSDK is bound on `sdk`. Each entry: (wall s, "sdk" | "ap", message).
    """

    def __init__(self, listen: int, ap: int, sdk: int) -> None:
        self.log: list[tuple[float, str, object]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ap_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ap_side.bind(("127.0.0.1", listen))
        self._sdk_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sdk_side.bind(("127.0.0.1", 0))
        self._threads = [
            threading.Thread(target=self._pump, args=(self._ap_side, self._sdk_side, ("127.0.0.1", sdk), "ap"),
                             daemon=True),
            threading.Thread(target=self._pump, args=(self._sdk_side, self._ap_side, ("127.0.0.1", ap), "sdk"),
                             daemon=True)]
        for t in self._threads:
            t.start()

    def _pump(self, rx: socket.socket, tx: socket.socket, dest, who: str) -> None:
        parser = aftc.MAVLink(None)
        rx.settimeout(0.1)
        while not self._stop.is_set():
            try:
                data = rx.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            # recorded before it is passed on: once MAVSDK has an answer, the log has it too
            for msgid, frame in _frames(data):
                if msgid in _RECORDED_IDS:
                    with contextlib.suppress(Exception):
                        m = parser.decode(bytearray(frame))
                        with self._lock:
                            self.log.append((time.monotonic(), who, m))
            with contextlib.suppress(OSError):
                tx.sendto(data, dest)

    def sent(self, who: str, kind: str, since: float = 0.0, **fields) -> list:
        with self._lock:
            log = list(self.log)
        return [m for t, w, m in log if w == who and t >= since and m.get_type() == kind
                and all(getattr(m, k) == v for k, v in fields.items())]

    def kinds(self, who: str, kinds: set[str], since: float = 0.0) -> list[str]:
        """The types of `who`'s frames among `kinds`, in order, repeats (resends) collapsed."""
        with self._lock:
            names = [m.get_type() for t, w, m in self.log
                     if w == who and t >= since and m.get_type() in kinds]
        return [n for k, n in enumerate(names) if k == 0 or n != names[k - 1]]

    def dump(self, last: int = 40) -> str:
        with self._lock:
            log = self.log[-last:]
        return "\n".join(f"{t:.3f} {w}> {m}" for t, w, m in log)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self._ap_side.close()
        self._sdk_side.close()


class Watch:
    """Every value of some MAVSDK subscriptions from the connection on.

    A wait looks through the values recorded since a given time, so a short state (a
    takeoff over in 0.1 s of wall time in lockstep) or a change that came before the wait
    began is never missed, which a subscription opened late could do.
    """

    def __init__(self, **subscriptions) -> None:
        self.history: dict[str, list[tuple[float, object]]] = {name: [] for name in subscriptions}
        self._cond = asyncio.Condition()
        self._tasks = [asyncio.create_task(self._record(name, gen)) for name, gen in subscriptions.items()]

    async def _record(self, name: str, gen) -> None:
        async with contextlib.aclosing(gen) as g:
            async for v in g:
                async with self._cond:
                    self.history[name].append((time.monotonic(), v))
                    self._cond.notify_all()

    async def wait_at(self, name: str, cond, since: float = 0.0, timeout: float = 10.0):
        """(time, value): the first value of `name` recorded at or after `since` satisfying
        cond (TimeoutError after timeout)."""
        async with asyncio.timeout(timeout), self._cond:
            seen = 0
            while True:
                values = self.history[name]
                for t, v in values[seen:]:
                    if t >= since and cond(v):
                        return t, v
                seen = len(values)
                await self._cond.wait()

    async def wait(self, name: str, cond, since: float = 0.0, timeout: float = 10.0):
        return (await self.wait_at(name, cond, since, timeout))[1]

    def last(self, name: str):
        return self.history[name][-1][1] if self.history[name] else None

    def summary(self) -> str:
        """Each subscription's values, repeats collapsed."""
        out = []
        for name, values in self.history.items():
            changes = [v for k, (_, v) in enumerate(values) if k == 0 or repr(v) != repr(values[k - 1][1])]
            out.append(f"{name}: " + " ".join(_progress(v) if hasattr(v, "total") else str(getattr(v, "name", v))
                                              for v in changes[-30:]))
        return "\n".join(out)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)


async def _first(gen, cond=lambda v: True, timeout: float = 10.0):
    """The first value of a MAVSDK subscription satisfying cond (TimeoutError after timeout)."""
    async with contextlib.aclosing(gen) as g, asyncio.timeout(timeout):
        async for v in g:
            if cond(v):
                return v


async def _call(coro, timeout: float = 10.0):
    async with asyncio.timeout(timeout):
        return await coro


async def _upload(mis: MissionAsync, items: list[MissionItem]) -> list[MissionItem]:
    """Upload items, then download them: what the vehicle stored, in MAVSDK's terms.

    The download is also what makes a following upload safe: MAVSDK (4.1.0) answers BUSY
    while its previous upload's work item is still in its transfer queue, and it removes
    that item on its own thread only after telling us the result. Its queue starts the
    download (MISSION_REQUEST_LIST) only once the upload's item is gone, so when the
    download is done the next upload_mission() cannot be refused BUSY (see the docstring).
    """
    await _call(mis.upload_mission(MissionPlan(items)), 20.0)
    return (await _call(mis.download_mission(), 20.0)).mission_items


def _mission() -> list[MissionItem]:
    items = []
    for east, north in CORNERS:
        lat, lon, _ = HOME.to_global(east, north, 0.0)
        items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=ALT, speed_m_s=SPEED,
                                 is_fly_through=True, acceptance_radius_m=0.5))
    return items


def _progress(p) -> str:
    return f"{p.current}/{p.total}"


async def _session(s, tap: Tap, sdk_port: int, report: dict) -> None:
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await _call(sdk.add_any_connection(f"udpin://127.0.0.1:{sdk_port}"))
        drone = await _call(sdk.first_autopilot(timeout_s=15.0), 20.0)
        assert drone is not None, "MAVSDK found no autopilot on the API link"
        tel, act, mis = TelemetryAsync(drone), ActionAsync(drone), MissionAsync(drone)
        watch = Watch(mode=tel.subscribe_flight_mode(), armed=tel.subscribe_armed(),
                      landed=tel.subscribe_landed_state(), progress=mis.subscribe_mission_progress())
        report["watch"] = watch
        try:
            await _fly(s, tap, drone, tel, act, mis, watch, report)
        finally:
            await watch.close()
            for plugin in (mis, act, tel):
                plugin.destroy()


async def _fly(s, tap: Tap, drone, tel, act, mis, watch: Watch, report: dict) -> None:
    def mode_is(mode):
        return lambda m: m == mode

    # ---- connection and telemetry -----------------------------------------------------
    assert await drone.is_connected()      # (is_connected_state() reports changes only)
    assert await drone.get_system_id() == s.sysid
    assert await drone.autopilot_type() == Autopilot.GENERIC
    assert await drone.vehicle_type() == Vehicle.MULTICOPTER
    pos = await _first(tel.subscribe_position(), lambda p: math.isfinite(p.latitude_deg))
    assert pos.latitude_deg == pytest.approx(HOME.lat_deg, abs=1e-5)
    assert pos.longitude_deg == pytest.approx(HOME.lon_deg, abs=1e-5)
    assert pos.absolute_altitude_m == pytest.approx(HOME.alt_m, abs=0.2)
    assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.2)
    home = await _first(tel.subscribe_home(), lambda h: math.isfinite(h.latitude_deg))
    assert (home.latitude_deg, home.longitude_deg) == pytest.approx((HOME.lat_deg, HOME.lon_deg), abs=1e-6)
    att = await _first(tel.subscribe_attitude_euler(), lambda a: math.isfinite(a.yaw_deg))
    assert abs(att.roll_deg) < 1 and abs(att.pitch_deg) < 1 and -180 <= att.yaw_deg <= 180
    assert await watch.wait("mode", lambda m: True) == FlightMode.HOLD          # boots in hold = AUTO.LOITER
    assert await watch.wait("armed", lambda a: True) is False
    assert await watch.wait("landed", lambda v: v != LandedState.UNKNOWN) == LandedState.ON_GROUND
    health = await _first(tel.subscribe_health(), lambda h: h.is_armable)
    assert health.is_global_position_ok and health.is_home_position_ok

    # ---- mission upload and download --------------------------------------------------
    items = _mission()
    t = time.monotonic()
    got = await _upload(mis, items)
    # 4 waypoints became NAV_WAYPOINT + DO_CHANGE_SPEED pairs, all accepted
    sent = tap.sent("sdk", "MISSION_ITEM_INT", t)
    assert [(m.command, m.frame) for m in sent] == [
        (aftc.MAV_CMD_NAV_WAYPOINT, aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT),
        (aftc.MAV_CMD_DO_CHANGE_SPEED, aftc.MAV_FRAME_MISSION)] * len(items)
    assert [m.type for m in tap.sent("ap", "MISSION_ACK", t)] == [aftc.MAV_MISSION_ACCEPTED]
    assert len(got) == len(items)
    for g, w in zip(got, items):
        assert (g.latitude_deg, g.longitude_deg) == pytest.approx((w.latitude_deg, w.longitude_deg), abs=1e-7)
        assert g.relative_altitude_m == pytest.approx(ALT)
        assert g.speed_m_s == pytest.approx(SPEED) and g.is_fly_through
        assert g.acceptance_radius_m == pytest.approx(0.5)

    # MAVSDK's takeoff and land items (NAV_TAKEOFF / NAV_LAND with params 1-4 NaN, the spec's
    # "default") and its loiter time (NAV_DELAY) are accepted too; then the flight mission again
    t = time.monotonic()
    lat, lon, _ = HOME.to_global(0.0, 0.0, 0.0)
    action = MissionItem.VehicleAction
    extra = [MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=ALT,
                         vehicle_action=action.TAKEOFF),
             MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=ALT, loiter_time_s=2.0),
             MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=0.0,
                         vehicle_action=action.LAND)]
    back = await _upload(mis, extra)
    commands = [m.command for m in tap.sent("sdk", "MISSION_ITEM_INT", t)]
    assert {aftc.MAV_CMD_NAV_TAKEOFF, aftc.MAV_CMD_NAV_DELAY, aftc.MAV_CMD_NAV_LAND} <= set(commands)
    assert [m.type for m in tap.sent("ap", "MISSION_ACK", t)] == [aftc.MAV_MISSION_ACCEPTED]
    assert [b.vehicle_action for b in back] == [e.vehicle_action for e in extra]
    assert [b.loiter_time_s for b in back] == pytest.approx([e.loiter_time_s for e in extra], nan_ok=True)
    t = time.monotonic()
    assert len(await _upload(mis, items)) == len(items)
    assert [m.type for m in tap.sent("ap", "MISSION_ACK", t)] == [aftc.MAV_MISSION_ACCEPTED]
    # no upload began before the download after the previous one (what keeps MAVSDK from BUSY)
    assert tap.kinds("sdk", {"MISSION_COUNT", "MISSION_REQUEST_LIST"}) == \
        ["MISSION_COUNT", "MISSION_REQUEST_LIST"] * 3

    # ---- arm, start the mission ---------------------------------------------------------
    t_arm = t = time.monotonic()
    await _call(act.arm())
    assert await watch.wait("armed", bool, t) is True
    t = time.monotonic()
    await _call(mis.start_mission())
    set_mode = tap.sent("sdk", "COMMAND_LONG", t, command=aftc.MAV_CMD_DO_SET_MODE)
    assert [(m.param2, m.param3) for m in set_mode] == [(AUTO, 4)]          # AUTO.MISSION
    assert set_mode[0].param1 == aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | aftc.MAV_MODE_FLAG_SAFETY_ARMED
    await watch.wait("mode", mode_is(FlightMode.MISSION), t)
    await watch.wait("landed", lambda v: v == LandedState.IN_AIR, t, 20.0)
    report["airborne_s"] = time.monotonic() - t_arm

    # ---- pause (hold) half way, resume ------------------------------------------------------
    await watch.wait("progress", lambda p: p.current >= 2, t, 30.0)
    t = time.monotonic()
    await _call(act.hold())
    assert [(m.param2, m.param3) for m in tap.sent("sdk", "COMMAND_LONG", t,
                                                  command=aftc.MAV_CMD_DO_SET_MODE)] == [(AUTO, 3)]
    await watch.wait("mode", mode_is(FlightMode.HOLD), t)
    paused = await _call(mis.mission_progress())
    assert 2 <= paused.current < paused.total == len(items), _progress(paused)
    assert not await _call(mis.is_mission_finished())
    t = time.monotonic()
    await _call(mis.start_mission())
    t_mission, _ = await watch.wait_at("mode", mode_is(FlightMode.MISSION), t)
    end = await watch.wait("progress", lambda p: p.current == p.total, t, 30.0)
    assert end.total == len(items)
    resumed = [p.current for tp, p in watch.history["progress"] if tp >= t]
    assert min(resumed) >= paused.current, resumed                    # resumed, not restarted
    assert await _call(mis.is_mission_finished())
    # the mission's end: hold in the air above the last waypoint
    await watch.wait("mode", mode_is(FlightMode.HOLD), t_mission, 10.0)
    pos = await _call(tel.position())
    assert pos.relative_altitude_m == pytest.approx(ALT, abs=0.5)
    last_lat, last_lon, _ = HOME.to_global(*CORNERS[-1], 0.0)
    assert (pos.latitude_deg, pos.longitude_deg) == pytest.approx((last_lat, last_lon), abs=1e-5)

    # ---- land where it is ---------------------------------------------------------------------
    t = time.monotonic()
    await _call(act.land())
    assert tap.sent("sdk", "COMMAND_LONG", t, command=aftc.MAV_CMD_NAV_LAND)
    await watch.wait("mode", mode_is(FlightMode.LAND), t)
    await watch.wait("armed", lambda a: not a, t, 30.0)
    await watch.wait("landed", lambda v: v == LandedState.ON_GROUND, t)
    report["flight1_s"] = time.monotonic() - t_arm

    # ---- second flight: takeoff, return to launch ---------------------------------------------
    t_arm = t = time.monotonic()
    await _call(act.set_takeoff_altitude(TAKEOFF_ALT))
    await _call(act.arm())
    await _call(act.takeoff())
    takeoff = tap.sent("sdk", "COMMAND_LONG", t, command=aftc.MAV_CMD_NAV_TAKEOFF)
    assert [m.param7 for m in takeoff] == [TAKEOFF_ALT]       # MAVSDK's own altitude; ours: above home
    t_up, _ = await watch.wait_at("mode", mode_is(FlightMode.TAKEOFF), t)
    await watch.wait("mode", mode_is(FlightMode.HOLD), t_up, 20.0)           # takeoff done
    report["takeoff_s"] = time.monotonic() - t_arm
    pos = await _call(tel.position())
    assert pos.relative_altitude_m == pytest.approx(TAKEOFF_ALT, abs=0.3)
    t = time.monotonic()
    await _call(act.return_to_launch())
    assert [(m.param2, m.param3) for m in tap.sent("sdk", "COMMAND_LONG", t,
                                                  command=aftc.MAV_CMD_DO_SET_MODE)] == [(AUTO, 5)]
    await watch.wait("mode", mode_is(FlightMode.RETURN_TO_LAUNCH), t)
    await watch.wait("armed", lambda a: not a, t, 30.0)
    await watch.wait("landed", lambda v: v == LandedState.ON_GROUND, t)
    report["rtl_s"] = time.monotonic() - t
    pos = await _call(tel.position())
    assert (pos.latitude_deg, pos.longitude_deg) == pytest.approx((HOME.lat_deg, HOME.lon_deg), abs=1e-5)
    assert pos.relative_altitude_m == pytest.approx(0.0, abs=0.3)
    report["flight2_s"] = time.monotonic() - t_arm

    # the modes MAVSDK saw, in order; every command it sent was acked ACCEPTED
    modes_seen = [m for k, (_, m) in enumerate(watch.history["mode"])
                  if k == 0 or m != watch.history["mode"][k - 1][1]]
    assert modes_seen == [FlightMode.HOLD, FlightMode.MISSION, FlightMode.HOLD, FlightMode.MISSION,
                          FlightMode.HOLD, FlightMode.LAND, FlightMode.TAKEOFF, FlightMode.HOLD,
                          FlightMode.RETURN_TO_LAUNCH], watch.summary()
    acks = [(m.command, m.result) for m in tap.sent("ap", "COMMAND_ACK")]
    assert acks and all(r == aftc.MAV_RESULT_ACCEPTED for _, r in acks), acks
    assert not tap.sent("sdk", "PARAM_SET")         # set_takeoff_altitude stayed in MAVSDK


@pytest.mark.timeout(120)
def test_mavsdk_flies_a_mission(tmp_path):
    """MAVSDK connects, reads telemetry, uploads / downloads a mission, flies it with a
    pause, lands; then takes off and returns to launch. Every wait bounded."""
    logs: list[tuple[str, str]] = []

    def on_log(level, message, _file, _line):
        logs.append((level.name, message))
        return True                                   # not on stdout

    mavsdk_logging.log_subscribe(on_log)
    report: dict = {}
    t0 = time.monotonic()
    try:
        with sitl(tmp_path, ap_args=AP_ARGS) as s:
            sdk_port = free_ports(1)[0]
            tap = Tap(s.ports["api"], s.ports["api_bind"], sdk_port)
            try:
                asyncio.run(asyncio.wait_for(_session(s, tap, sdk_port, report), 90.0))
            except Exception as e:
                warnings = [f"{lvl}: {msg}" for lvl, msg in logs if lvl in ("WARN", "ERROR")]
                steps = [f for f in traceback.extract_tb(e.__traceback__) if f.name == "_fly"]
                where = (f"at _fly line {steps[-1].lineno}: {steps[-1].line}\n" if steps else "") \
                    + f"{type(e).__name__}: {e}"
                seen = report["watch"].summary() if "watch" in report else ""
                raise AssertionError(f"{where}\n-- MAVSDK saw:\n{seen}\n-- MAVSDK warnings:\n"
                                     + "\n".join(warnings[-20:])
                                     + "\n-- protocol frames (tap):\n" + tap.dump()) from e
            finally:
                tap.close()
    finally:
        mavsdk_logging.log_unsubscribe()
    report["total_s"] = time.monotonic() - t0
    print("mavsdk session:", {k: round(v, 1) for k, v in report.items() if isinstance(v, float)})
    assert s.logs["autopilot"][0] == 0 and s.logs["sim"][0] == 0, s.logs
