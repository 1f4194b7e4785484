"""`aftc mission upload|download|clear`: missions to and from a vehicle over MAVLink.

The paper's helix and square are placed around the vehicle's own home (HOME_POSITION,
asked for), so a vehicle started with --home gets them where it is. Files are QGC WPL 110
or QGroundControl plans (``gcs_scripts.link.mission_files``). Every command first waits for
the vehicle's HEARTBEAT (which also tells a udpin connection where to send). ``--timeout``
bounds that wait and any stall of the transfer (requests are resent every 1.5 s within it).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from firmware_py.errors import UserError
from gcs_scripts.cli.arg_types import non_negative as _non_negative, number as _number
from gcs_scripts.cli.arg_types import positive as _positive, sysid as _sysid

DEFAULT_CONNECT = "udpin:127.0.0.1:14550"
BUILTIN = ("helix", "square")
HELIX_OPTIONS = {"center": "--center", "radius": "--radius", "rate": "--rate", "climb": "--climb",
                 "duration": "--duration", "step_deg": "--step-deg"}
SQUARE_OPTIONS = {"side": "--side", "height": "--height", "leg_s": "--leg-s", "land": "--land"}
FILE_OPTIONS = {"home_line": "--home-line"}
HOME_WAIT_S = 3.0


def _pair(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected X,Y (east,north metres), got {text!r}")
    return _number(parts[0]), _number(parts[1])


def _link_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--connect", default=DEFAULT_CONNECT, metavar="ADDR",
                   help=f"mavutil address of the vehicle's link (default {DEFAULT_CONNECT})")
    p.add_argument("--sysid", type=_sysid, default=1, metavar="N", help="vehicle system id (default 1)")
    p.add_argument("--timeout", type=_positive, default=10.0, metavar="S",
                   help="wait at most S s for the vehicle, and for each step of the transfer (default 10)")
    p.add_argument("--signing-key", metavar="KEY", help="MAVLink 2 signing key (64 hex digits or a passphrase)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add `mission` and its actions to the `aftc` sub-command parsers; sets func=run."""
    p = subparsers.add_parser("mission", help="upload, download or clear a vehicle's mission",
                              description="Missions to and from a vehicle over MAVLink: the paper's helix "
                                          "and square, QGC WPL 110 and QGroundControl .plan files.")
    sub = p.add_subparsers(dest="mission_command", required=True, metavar="ACTION")

    up = sub.add_parser("upload", help="upload the paper's helix or square, or a mission file",
                        description="Upload helix or square (placed around the vehicle's home) "
                                    "or a QGC WPL 110 / QGroundControl .plan file.")
    up.add_argument("mission", metavar="helix|square|FILE")
    h = up.add_argument_group("helix (firmware_py.core.trajectories.Helix)")
    h.add_argument("--center", type=_pair, metavar="X,Y", help="centre east,north of home, m (default 10,10)")
    h.add_argument("--radius", type=_positive, metavar="R", help="m (default 10)")
    h.add_argument("--rate", type=_positive, metavar="W", help="turn rate, rad/s (default 0.1)")
    h.add_argument("--climb", type=_non_negative, metavar="C", help="climb rate, m/s (default 0.1)")
    h.add_argument("--duration", type=_positive, metavar="S", help="flight time, s (default 100)")
    h.add_argument("--step-deg", type=_positive, metavar="D", help="one waypoint every D degrees, 1-90 (default 10)")
    s = up.add_argument_group("square (firmware_py.core.trajectories.Square)")
    s.add_argument("--side", type=_positive, metavar="S", help="m (default 10)")
    s.add_argument("--height", type=_positive, metavar="H", help="m above home (default 5)")
    s.add_argument("--leg-s", type=_positive, metavar="L", help="time at each corner, s (default 20)")
    s.add_argument("--land", action="store_true", default=None, help="land at the last corner")
    f = up.add_argument_group("file")
    f.add_argument("--home-line", choices=["auto", "yes", "no"], metavar="auto|yes|no",
                   help="is line 0 of a WPL file the home position (not uploaded)? auto (default): "
                        "if it is a MAV_FRAME_GLOBAL waypoint, as QGC, Mission Planner and ArduPilot write it")
    _link_options(up)

    down = sub.add_parser("download", help="save the vehicle's mission to a file",
                          description="Download the mission into a QGC WPL 110 file (line 0 the vehicle's "
                                      "home) or a QGroundControl .plan.")
    down.add_argument("file", metavar="FILE")
    down.add_argument("--format", choices=["wpl", "plan"],
                      help="default from the suffix: .plan -> plan; .waypoints, .wpl, .txt, .mission -> wpl")
    down.add_argument("--no-home-line", action="store_true",
                      help="WPL without the home line 0 (MAVProxy's `wp load` uploads line 0 as an item)")
    _link_options(down)

    clr = sub.add_parser("clear", help="clear the vehicle's mission")
    _link_options(clr)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from gcs_scripts.link.mission_files import MissionFileError
    try:
        return {"upload": _upload, "download": _download, "clear": _clear}[args.mission_command](args)
    except MissionFileError as e:
        raise UserError(str(e)) from None


# --- the actions ---------------------------------------------------------------------------------

def _given(args, options: dict) -> list[str]:
    return [flag for name, flag in options.items() if getattr(args, name, None) is not None]


def _builtin(args, home):
    """The helix or square mission around home, from the options given (ValueError if invalid)."""
    from firmware_py.core.trajectories import Helix, Square
    from gcs_scripts.link.missions import helix_mission, square_mission
    if args.mission == "helix":
        kw = {k: getattr(args, k) for k in ("radius", "rate", "climb") if getattr(args, k) is not None}
        if args.center is not None:
            kw["cx"], kw["cy"] = args.center
        extra = {k: getattr(args, a) for k, a in (("duration_s", "duration"), ("step_deg", "step_deg"))
                 if getattr(args, a) is not None}
        return helix_mission(home=home, helix=Helix(**kw), **extra)
    kw = {k: getattr(args, k) for k in ("side", "height", "leg_s") if getattr(args, k) is not None}
    return square_mission(home=home, square=Square(**kw), land=bool(args.land))


def _mission_source(args):
    """Check the options and read a file before any network wait: (items or None, label)."""
    from gcs_scripts.link.mission_files import read_mission
    others = {"helix": SQUARE_OPTIONS | FILE_OPTIONS, "square": HELIX_OPTIONS | FILE_OPTIONS}
    if args.mission in BUILTIN:
        wrong = _given(args, others[args.mission])
        if wrong:
            raise UserError(f"{', '.join(wrong)} cannot be used with the {args.mission} mission")
        from firmware_py.frames import Home
        try:
            _builtin(args, Home())                  # validate now, placed around the real home later
        except ValueError as e:
            raise UserError(f"{args.mission}: {e}") from None
        return None, args.mission
    wrong = _given(args, HELIX_OPTIONS | SQUARE_OPTIONS)
    if wrong:
        raise UserError(f"{', '.join(wrong)} only apply to the helix or square mission, not to a file")
    if not Path(args.mission).exists():
        raise UserError(f"{args.mission}: no such file (the built-in missions are helix and square)")
    home_item = {"auto": None, None: None, "yes": True, "no": False}[args.home_line]
    mission = read_mission(args.mission, home_item=home_item)
    for note in mission.notes:
        print(f"aftc: note: {note}", file=sys.stderr)
    return mission.items, args.mission


class _Vehicle:
    """A connection that heard the vehicle's heartbeat; closed on exit."""

    def __init__(self, args) -> None:
        from gcs_scripts.link.connection import connect_to_vehicle
        self.args = args
        self.conn = connect_to_vehicle(args.connect, args.signing_key, args.sysid, args.timeout)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.conn.close()

    def transfer(self, operation: str, items=()):
        from gcs_scripts.link import mission_client
        a = self.args
        item_timeout = min(1.5, a.timeout)
        kw = dict(item_timeout=item_timeout, retries=max(1, math.ceil(a.timeout / item_timeout) - 1),
                  timeout=3 * a.timeout + 0.5 * len(items) + 5.0)
        if operation == "upload":
            return mission_client.upload(self.conn, items, a.sysid, **kw)
        if operation == "download":
            return mission_client.download(self.conn, a.sysid, **kw)
        return mission_client.clear(self.conn, a.sysid, **kw)

    def home(self):
        from gcs_scripts.link.mission_client import request_home
        return request_home(self.conn, self.args.sysid, timeout=min(HOME_WAIT_S, self.args.timeout))


def _fail(outcome) -> None:
    print("failed", flush=True)
    raise UserError(outcome.reason)


def _upload(args) -> int:
    items, label = _mission_source(args)
    with _Vehicle(args) as v:
        if items is None:
            home = v.home()
            if home is None:
                raise UserError(f"vehicle {args.sysid} sent no HOME_POSITION: cannot place the "
                                f"{label} around its home")
            items = _builtin(args, home)
        print(f"uploading {len(items)} items ({label}) to vehicle {args.sysid} ...", end=" ", flush=True)
        outcome = v.transfer("upload", items)
        if not outcome.ok:
            _fail(outcome)
    print("accepted")
    return 0


def _download(args) -> int:
    from firmware_py.frames import Home
    from gcs_scripts.link.mission_files import format_of, write_mission
    fmt = args.format or format_of(args.file)
    if fmt is None:
        raise UserError(f"cannot tell the format of {args.file} from its suffix: "
                        "give --format wpl or --format plan")
    if args.no_home_line and fmt != "wpl":
        raise UserError("--no-home-line is for WPL files (a .plan keeps its home apart)")
    with _Vehicle(args) as v:
        print(f"downloading the mission of vehicle {args.sysid} ...", end=" ", flush=True)
        outcome = v.transfer("download")
        if not outcome.ok:
            _fail(outcome)
        print(f"{len(outcome.items)} items")
        home = v.home()
    if args.no_home_line:
        home = None
    elif home is None:
        home = Home()
        print(f"aftc: note: vehicle {args.sysid} sent no HOME_POSITION: the file's home is the "
              f"default ({home.lat_deg}, {home.lon_deg}, {home.alt_m} m)", file=sys.stderr)
    try:
        write_mission(args.file, outcome.items, format=fmt, home=home)
    except OSError as e:
        raise UserError(f"cannot write {args.file}: {e.strerror or e}") from None
    print(f"written to {args.file} ({'QGC WPL 110' if fmt == 'wpl' else 'QGroundControl plan'})")
    return 0


def _clear(args) -> int:
    with _Vehicle(args) as v:
        print(f"clearing the mission of vehicle {args.sysid} ...", end=" ", flush=True)
        outcome = v.transfer("clear")
        if not outcome.ok:
            _fail(outcome)
    print("cleared")
    return 0
