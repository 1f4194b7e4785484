"""`aftc fly`: fly the vehicle's mission from the ground to the end, as a GCS does.

Steps: wait for the vehicle (exit 2 if none), upload a mission if asked (the same sources
as `aftc mission upload`, through cmd_mission), download it (a vehicle with no mission is
a user error, exit 2), take off, start it, follow it with a progress bar on stderr, land
unless it landed itself or --no-land, wait for the disarm. A flight that goes wrong ends
with one line on stderr and exit 1.

Choices:
- Takeoff: a mission whose first NAV item is NAV_TAKEOFF takes off itself: MISSION_START
  (allowed disarmed) then arming starts it from the ground, as `aftc sitl` does. Without
  one, the mission's path would leave the ground towards its first waypoint (in steps mode
  a jump), so NAV_TAKEOFF to --takeoff-alt (default the vehicle's MIS_TKOFF_ALT) comes
  first; it arms, and MISSION_START is sent once the vehicle holds at the top. A vehicle
  already armed is not taken off: the mission starts where it is.
- The end of the mission: STATUSTEXT "Mission finished" or MISSION_CURRENT COMPLETE (the
  vehicle then holds), or, for a mission ending in LAND / RTL, the disarm at touchdown.
  Any other disarm, a mode other than mission while armed (a failsafe, another GCS), a
  HEARTBEAT in MAV_STATE_EMERGENCY, a crash in the plant's truth, 5 s without heartbeat
  or --timeout fail the flight. A disarm or a mode change is judged after a short grace
  (1 s, 2 s) because the telemetry saying why (texts, MISSION_CURRENT) may trail it.
- A state change counts only from a HEARTBEAT received after the ack of the command that
  caused it: the vehicle acts on a command before acking it and UDP on loopback keeps
  order, so such a heartbeat already shows the new state.
- --timeout is the wall-clock limit of the whole command (default 600 s); the vehicle must
  be heard within min(timeout, 10 s).
- We send a GCS HEARTBEAT every second (a udpout link is learned from it, and the vehicle's
  GCS-loss failsafe sees a GCS). Ctrl-C leaves the vehicle flying what it flies.

`VehicleLink` (the connection and the vehicle's state, commands with their DENIED reason)
is shared with `aftc fault`.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import checked, number as _number, positive as _positive, sysid as _sysid
from gcs_scripts.cli.mission import DEFAULT_CONNECT, FILE_OPTIONS, HELIX_OPTIONS, HOME_WAIT_S, SQUARE_OPTIONS

VEHICLE_WAIT_S = 10.0        # the longest wait for a first heartbeat
LINK_LOST_S = 5.0            # no vehicle heartbeat for this long: the link is lost
GCS_HEARTBEAT_S = 1.0
REASON_WAIT_S = 0.5          # a DENIED ack's STATUSTEXT reason follows the ack
DISARM_GRACE_S = 1.0
MODE_GRACE_S = 2.0
PROGRESS_PERIOD_S = 5.0      # non-TTY: a progress line at least this often
AUTOPILOT = 1                # component of the vehicle's autopilot
PLANT = 25                   # the plant (MAV_COMP_ID_USER1), whose texts the autopilot relays


class FlightFailed(Exception):
    """The flight went wrong (exit 1, one line)."""


# --- the link ----------------------------------------------------------------------------------

def link_options(p: argparse.ArgumentParser, timeout_default: float, timeout_help: str) -> None:
    p.add_argument("--connect", default=DEFAULT_CONNECT, metavar="ADDR",
                   help=f"mavutil address of the vehicle's link (default {DEFAULT_CONNECT})")
    p.add_argument("--sysid", type=_sysid, default=1, metavar="N", help="vehicle system id (default 1)")
    p.add_argument("--timeout", type=_positive, default=timeout_default, metavar="S", help=timeout_help)
    p.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing key (64 hex digits or a passphrase)")


class VehicleLink:
    """One vehicle over a mavutil connection, seen as a GCS sees it.

    ``poll`` reads one message of the vehicle's system (any component) and keeps: the
    autopilot's last HEARTBEAT and how many were received (``heartbeats``, so a caller can
    ask for one received after some point), when the vehicle was last heard, the vehicle
    time (time_boot_ms / AFTC_FAULT_STATUS), and every STATUSTEXT. ``on_message`` sees
    every message. A GCS heartbeat goes out every second."""

    def __init__(self, conn, sysid: int) -> None:
        self.conn, self.sysid = conn, sysid
        self.target = (sysid, AUTOPILOT)
        self.heartbeat = None
        self.heartbeats = 0
        self.last_heard = time.monotonic()
        self.vehicle_time: float | None = None
        self.texts: list[tuple[int, int, str]] = []         # (component, severity, text)
        self.on_message: Callable | None = None
        self._next_beat = 0.0

    @classmethod
    def open(cls, args, wait_s: float) -> VehicleLink:
        """Connect and wait for the vehicle's heartbeat; UserError (exit 2) if there is none."""
        from gcs_scripts.link.connection import connect_to_vehicle
        return connect_to_vehicle(args.connect, args.signing_key, args.sysid, wait_s, heard=cls._heard)

    @classmethod
    def _heard(cls, conn, sysid: int, wait_s: float) -> VehicleLink | None:
        """The link once it has the vehicle's heartbeat (polled as always), None after wait_s."""
        link = cls(conn, sysid)
        deadline = time.monotonic() + wait_s
        while link.heartbeat is None and (left := deadline - time.monotonic()) > 0:
            link.poll(min(left, 0.25))
        return link if link.heartbeat is not None else None

    def close(self) -> None:
        self.conn.close()

    def beat(self) -> None:
        """Our GCS heartbeat, at most once a second."""
        from firmware_py.mavlink.dialect import aftc
        now = time.monotonic()
        if now >= self._next_beat:
            self._next_beat = now + GCS_HEARTBEAT_S
            self.conn.mav.heartbeat_send(aftc.MAV_TYPE_GCS, aftc.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def poll(self, timeout: float):
        """The next message from the vehicle's system within timeout s, or None."""
        from firmware_py.mavlink.dialect import aftc
        self.beat()
        # mavutil's recv_match returns before reading anything when its timeout is ~0
        m = self.conn.recv_match(blocking=True, timeout=max(timeout, 0.005))
        if m is None or m.get_type() == "BAD_DATA" or m.get_srcSystem() != self.sysid:
            return None
        kind, comp = m.get_type(), m.get_srcComponent()
        if kind == "HEARTBEAT":
            if m.type == aftc.MAV_TYPE_GCS:
                return None                      # another GCS of the same system id
            self.last_heard = time.monotonic()
            if comp == AUTOPILOT:
                self.heartbeat = m
                self.heartbeats += 1
        elif kind == "STATUSTEXT" and m.text:          # "" : an early chunk of a long text
            self.texts.append((comp, m.severity, m.text))
        if comp == AUTOPILOT:
            if kind == "AFTC_FAULT_STATUS":
                self.vehicle_time = m.time_usec * 1e-6
            elif (ms := getattr(m, "time_boot_ms", None)) is not None:
                self.vehicle_time = ms * 1e-3
        if self.on_message is not None:
            self.on_message(m)
        return m

    def drain(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.poll(min(left, 0.1))

    @property
    def armed(self) -> bool:
        from firmware_py.mavlink.dialect import aftc
        return bool(self.heartbeat is not None and self.heartbeat.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str | None:
        """The autopilot's mode by our names (hold, takeoff, mission, land, rtl), None if not ours."""
        from firmware_py.mavlink import modes
        return None if self.heartbeat is None else modes.mode_from_custom(self.heartbeat.custom_mode)

    def command(self, command: int, *params: float, timeout_s: float = 1.0, retries: int = 4):
        """COMMAND_LONG to the autopilot until its final ack: (CommandOutcome, reason).

        reason: for a refusal, the vehicle's STATUSTEXT of WARNING or worse received since
        the command was sent (it follows the ack), else "no reason given"."""
        from firmware_py.mavlink.dialect import aftc
        from gcs_scripts.link.command_client import CommandClient
        mark = len(self.texts)
        client = CommandClient(self.target, command, params, time.monotonic(), timeout_s=timeout_s,
                               retries=retries)
        while not client.done:
            for msg in client.messages_to_send(time.monotonic()):
                self.conn.mav.send(msg)
            wait = min(0.25, (client.get_timer() or 0.0) - time.monotonic())
            m = self.poll(max(wait, 0.0))
            now = time.monotonic()
            if m is not None:
                client.receive(m, now)
            client.handle_timer(now)
        outcome = client.outcome
        if outcome.result is None or outcome.accepted:
            return outcome, ""
        end = time.monotonic() + REASON_WAIT_S
        while True:
            warnings = [t for _, sev, t in self.texts[mark:] if sev <= aftc.MAV_SEVERITY_WARNING]
            if warnings or (left := end - time.monotonic()) <= 0:
                return outcome, warnings[-1] if warnings else "no reason given"
            self.poll(min(left, 0.1))


def command_name(command: int) -> str:
    from firmware_py.mavlink.dialect import aftc
    entry = aftc.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else str(command)


# --- progress ----------------------------------------------------------------------------------

class ProgressBar:
    """Mission progress on a stream: a bar redrawn in place on a terminal; elsewhere a line
    when the current or reached item changes, and every PROGRESS_PERIOD_S otherwise.
    ``message`` prints a line above the bar; after ``close`` only messages are printed."""

    WIDTH = 24

    def __init__(self, stream=None, tty: bool | None = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.tty = self.stream.isatty() if tty is None else tty
        self.shown = False                     # tty: a bar is on the current line
        self.closed = False                    # the mission is over: no more updates
        self.state: tuple | None = None
        self._last_line = 0.0
        self._last_key = None

    def line(self, current: int, total: int, reached: int, t: float | None) -> str:
        done = max(0, min(total, reached + 1)) if total > 0 else 0
        filled = self.WIDTH * done // total if total > 0 else 0
        tt = "" if t is None else f", t={t:.1f} s"
        return (f"mission [{'#' * filled}{'.' * (self.WIDTH - filled)}] item {min(current + 1, total)}/{total}"
                f", {done} reached{tt}")

    def update(self, current: int, total: int, reached: int, t: float | None) -> None:
        if self.closed:
            return
        self.state = (current, total, reached, t)
        now = time.monotonic()
        key = (current, total, reached)
        if self.tty:
            self.stream.write("\r" + self.line(*self.state) + "\x1b[K")
            self.shown = True
        elif key != self._last_key or now - self._last_line >= PROGRESS_PERIOD_S:
            self.stream.write(self.line(*self.state) + "\n")
            self._last_line, self._last_key = now, key
        else:
            return
        self.stream.flush()

    def message(self, text: str) -> None:
        if self.tty and self.shown:
            self.stream.write("\r\x1b[K" + text + "\n" + self.line(*self.state) + "\x1b[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        self.closed = True
        if self.tty and self.shown:
            self.stream.write("\n")
            self.stream.flush()
            self.shown = False


# --- the flight --------------------------------------------------------------------------------

class _Flight:
    """What the vehicle does, from the messages it sends; `wait` raises FlightFailed."""

    def __init__(self, link: VehicleLink, deadline: float, timeout: float, bar: ProgressBar) -> None:
        self.link, self.deadline, self.timeout, self.bar = link, deadline, timeout, bar
        self.items: tuple = ()
        self.lands = False                 # the mission ends in LAND / RTL
        self.armed_mark: int | None = None  # heartbeats count when the arming was acked
        self.mission_mark: int | None = None
        self.in_mission = False            # a heartbeat after MISSION_START showed mission mode
        self.last_armed_mode: str | None = None
        self.current, self.reached, self.total = 0, -1, 0
        self.finished = False
        self.landing = False               # we commanded NAV_LAND
        self.landed = False
        self.landing_text = False
        self.alarm = ""                    # the last WARNING-or-worse text since arming
        self.t0: float | None = None       # vehicle time at arming
        self._suspect: tuple[float, str] | None = None
        link.on_message = self._on_message

    # -- messages
    def _on_message(self, m) -> None:
        from firmware_py.mavlink.dialect import aftc
        kind, comp = m.get_type(), m.get_srcComponent()
        if kind == "STATUSTEXT" and m.text:
            who = "plant" if comp == PLANT else "vehicle"
            self.bar.message(f"{who}: {m.text}")
            if self.armed_mark is not None and m.severity <= aftc.MAV_SEVERITY_WARNING:
                self.alarm = m.text
            if self.mission_mark is not None and m.text.startswith("Mission finished"):
                self.finished = True
            if self.armed_mark is not None and m.text.startswith("Landing detected"):
                self.landing_text = True
        elif kind == "AFTC_PLANT_TRUTH" and m.status == 2 and self.armed_mark is not None:
            disarmed = self.link.heartbeats > self.armed_mark and not self.link.armed
            self._fail_now(f"the vehicle crashed{self._where()}{' after disarming in flight' if disarmed else ''}")
        elif comp != AUTOPILOT or self.mission_mark is None:
            return
        elif kind == "MISSION_CURRENT":
            self.current, self.total = m.seq, m.total
            if self.in_mission and getattr(m, "mission_state", 0) == aftc.MISSION_STATE_COMPLETE:
                self.finished = True
            self._show()
        elif kind == "MISSION_ITEM_REACHED":
            self.reached = max(self.reached, m.seq)
            self._show()

    def _show(self) -> None:
        t = self.link.vehicle_time
        total = self.total if 0 < self.total < 65535 else len(self.items)
        self.bar.update(self.current, total, self.reached,
                        None if t is None or self.t0 is None else t - self.t0)

    def _where(self) -> str:
        n = len(self.items)
        return f" at item {min(self.current + 1, n)}/{n}" if self.mission_mark is not None and n else ""

    def _why(self) -> str:
        return f" ({self.alarm})" if self.alarm else ""

    def _fail_now(self, reason: str) -> None:
        self._suspect = (-math.inf, reason)

    # -- commands
    def command(self, what: str, command: int, *params: float) -> None:
        from gcs_scripts.link.command_client import result_name
        outcome, reason = self.link.command(command, *params)
        if outcome.result is None:
            raise FlightFailed(f"{what}: no answer to {command_name(command)} ({outcome.sends} tries)")
        if not outcome.accepted:
            raise FlightFailed(f"{what} {result_name(outcome.result)}: {reason}")

    # -- waiting
    def _check(self) -> None:
        from firmware_py.mavlink.dialect import aftc
        link, now = self.link, time.monotonic()
        if now - link.last_heard > LINK_LOST_S:
            raise FlightFailed(f"link lost: no heartbeat from vehicle {link.sysid} for {LINK_LOST_S:g} s{self._where()}")
        if now > self.deadline:
            raise FlightFailed(f"timeout: the flight did not end within {self.timeout:g} s{self._where()}")
        hb = link.heartbeat
        after_arm = self.armed_mark is not None and link.heartbeats > self.armed_mark
        if after_arm and hb.system_status == aftc.MAV_STATE_EMERGENCY:
            raise FlightFailed(f"vehicle {link.sysid} in EMERGENCY{self._where()}{self._why()}")
        if after_arm and link.armed:
            self.last_armed_mode = link.mode
        if self.mission_mark is not None and link.heartbeats > self.mission_mark and link.armed:
            if link.mode == "mission":
                self.in_mission = True
            elif self.in_mission and not (self.finished or self.landing) and self._suspect is None:
                self._suspect = (now + MODE_GRACE_S, f"vehicle left the mission: now in "
                                 f"{link.mode or 'an unknown'} mode{self._where()}")
        if after_arm and not link.armed and not self.landed:
            mission_landed = (self.lands and self.last_armed_mode == "mission"
                              and (self.landing_text or self.reached >= len(self.items) - 1))
            if self.landing or mission_landed:
                self.landed = True
                self._suspect = None
            elif self._suspect is None:
                self._suspect = (now + DISARM_GRACE_S, f"vehicle disarmed in flight{self._where()}")

    def wait(self, done: Callable[[], bool]) -> None:
        while True:
            self._check()
            if done():
                return
            if self._suspect is not None and time.monotonic() >= self._suspect[0]:
                raise FlightFailed(self._suspect[1] + self._why())
            self.link.poll(0.25)
            # a grace ends when what justified the state arrives
            if self._suspect is not None and self._suspect[0] > -math.inf and (self.finished or self.landed):
                self._suspect = None

    # -- the steps
    def fly(self, args, items, label: str | None) -> int:
        from firmware_py.mavlink.dialect import aftc
        from gcs_scripts.cli import mission as cmd_mission
        from gcs_scripts.link import mission_client
        link = self.link
        if label is not None:
            if items is None:
                home = mission_client.request_home(link.conn, link.sysid, timeout=HOME_WAIT_S)
                if home is None:
                    raise UserError(f"vehicle {link.sysid} sent no HOME_POSITION: cannot place the "
                                    f"{label} around its home")
                items = cmd_mission._builtin(args, home)
            out = mission_client.upload(link.conn, items, link.sysid)
            if not out.ok:
                raise FlightFailed(f"mission upload failed: {out.reason}")
            print(f"uploaded {len(items)} items ({label}) to vehicle {link.sysid}", flush=True)
        out = mission_client.download(link.conn, link.sysid)
        if not out.ok:
            raise FlightFailed(f"cannot read the vehicle's mission: {out.reason}")
        if not out.items:
            raise UserError(f"vehicle {link.sysid} has no mission: give --mission helix|square|FILE "
                            "or upload one with `aftc mission upload`")
        link.last_heard = time.monotonic()     # the transfers read mission messages only
        self.items = out.items
        n = len(self.items)
        nav = [it for it in self.items if it.command <= aftc.MAV_CMD_NAV_LAST]
        takes_off = bool(nav) and nav[0].command == aftc.MAV_CMD_NAV_TAKEOFF
        self.lands = self.items[-1].command in (aftc.MAV_CMD_NAV_LAND, aftc.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        end = "lands" if self.lands else "holds at its end"
        print(f"mission of {n} items ({'takes off' if takes_off else 'no takeoff item'}, {end})", flush=True)
        if args.takeoff_alt is not None and (takes_off or link.armed):
            print("aftc: note: --takeoff-alt ignored: " + ("the vehicle is already armed" if link.armed
                  else f"the mission takes off itself (item {nav[0].seq})"), file=sys.stderr)

        was_armed = link.armed
        if was_armed:
            print("vehicle already armed: the mission starts where it is", flush=True)
            self._arm_mark()
            self.command("mission start", aftc.MAV_CMD_MISSION_START, 0, 0)
        elif takes_off:
            self.command("mission start", aftc.MAV_CMD_MISSION_START, 0, 0)
            self.command("arming", aftc.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            self._arm_mark()
        else:
            alt = math.nan if args.takeoff_alt is None else args.takeoff_alt
            self.command("takeoff", aftc.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, alt)
            self._arm_mark()
            print(f"armed, taking off to {'MIS_TKOFF_ALT' if math.isnan(alt) else f'{alt:g} m'}", flush=True)
            mark = link.heartbeats
            self.wait(lambda: link.heartbeats > mark and link.mode == "hold")
            self.command("mission start", aftc.MAV_CMD_MISSION_START, 0, 0)
        self.mission_mark = link.heartbeats
        print("armed, mission started" if takes_off and not was_armed else "mission started", flush=True)
        self.wait(lambda: self.finished or self.landed)
        if not self.landed:
            self.reached = max(self.reached, n - 1)
            self._show()
            if args.no_land:
                self.bar.close()
                print(f"mission finished{self._elapsed()}; the vehicle holds (--no-land)", flush=True)
                return 0
            self.bar.close()
            print(f"mission finished{self._elapsed()}, landing", flush=True)
            self.command("landing", aftc.MAV_CMD_NAV_LAND)
            self.landing = True
            self.wait(lambda: self.landed)
        self.bar.close()
        print(f"landed and disarmed{self._elapsed()}", flush=True)
        return 0

    def _arm_mark(self) -> None:
        self.armed_mark = self.link.heartbeats
        self.t0 = self.link.vehicle_time

    def _elapsed(self) -> str:
        t = self.link.vehicle_time
        return "" if t is None or self.t0 is None else f" after {t - self.t0:.1f} s of flight"


# --- the command -------------------------------------------------------------------------------

_takeoff_alt = checked(_number, lambda v: 0.5 <= v <= 100.0, "must be within [0.5, 100] m", "takeoff_alt")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add `fly` to the `aftc` sub-command parsers; sets func=run."""
    p = subparsers.add_parser(
        "fly", help="fly the vehicle's mission to its end and land",
        description="Wait for the vehicle, optionally upload a mission, take off, fly the mission "
                    "with a progress bar on stderr, land and wait for the disarm. Exit 0 when landed "
                    "(or holding with --no-land), 1 when the flight went wrong, 2 on a usage error "
                    "or without a vehicle.")
    p.add_argument("--mission", metavar="helix|square|FILE",
                   help="upload this first: the paper's helix or square around the vehicle's home, or a "
                        "QGC WPL 110 / .plan file (default: fly the mission the vehicle has)")
    p.add_argument("--takeoff-alt", type=_takeoff_alt, metavar="M",
                   help="for a mission without NAV_TAKEOFF: take off to M m first (default MIS_TKOFF_ALT)")
    p.add_argument("--no-land", action="store_true", help="end holding where the mission ends")
    link_options(p, 600.0, "give up after S s of wall time (default 600); the vehicle must be "
                           f"heard within min(S, {VEHICLE_WAIT_S:g}) s")
    # cmd_mission's mission sources read these; fly takes the built-in missions' defaults
    p.set_defaults(func=run, **{k: None for k in HELIX_OPTIONS | SQUARE_OPTIONS | FILE_OPTIONS})
    return p


def run(args) -> int:
    from gcs_scripts.cli import mission as cmd_mission
    from gcs_scripts.link.mission_files import MissionFileError
    deadline = time.monotonic() + args.timeout
    items, label = None, None
    if args.mission is not None:
        try:                                   # checked and read before any network wait
            items, label = cmd_mission._mission_source(args)
        except MissionFileError as e:
            raise UserError(str(e)) from None
    link = VehicleLink.open(args, min(args.timeout, VEHICLE_WAIT_S))
    bar = ProgressBar()
    try:
        return _Flight(link, deadline, args.timeout, bar).fly(args, items, label)
    except FlightFailed as e:
        bar.close()
        print(f"aftc fly: failed: {e}", file=sys.stderr)
        return 1
    finally:
        bar.close()
        link.close()
