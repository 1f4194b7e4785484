"""`aftc fault inject|clear|payload|drop|gps|watch`: motor faults and other plant events at run
time, and what the vehicle sees.

Choices:
- inject / clear go to the autopilot (component 1), which forwards them to the plant and
  acks IN_PROGRESS, then with the plant's answer (docs/mavlink.md). --via dialect (default)
  sends MAV_CMD_AFTC_INJECT_MOTOR_FAULT (p1 motor, p2 loss, p3 type, p4 delay = --in,
  p5 absolute onset = --at, 0 when unused: the plant reads 0 as "use the delay") and
  MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS; --via inject-failure sends PX4's MAV_CMD_INJECT_FAILURE
  (motor unit, OFF / STUCK, instance = motor, onset now; OK clears), so only --type off or
  stuck and no --at / --in.
- Every argument is checked by argparse (exit 2, before any network I/O): motor 1-4, loss
  0-1 or 0-100% and finite, --at > 0, --in >= 0, not both; --loss is required for loe and
  ignored for off / stuck (an off motor has no thrust, a stuck one keeps its speed).
- payload / drop send MAV_CMD_AFTC_PAYLOAD (p1 mass, p2-p4 offset, p5 delay = --in, p6 onset
  = --at; drop is mass 0); --mass > 0 and finite, --offset three finite numbers X,Y,Z (m,
  body FLU, default 0,0,0); the plant refuses what it cannot carry (too heavy, too far from
  the reference point, nothing to drop) with its reason. gps --off / --on sends
  MAV_CMD_INJECT_FAILURE (FAILURE_UNIT_SENSOR_GPS, FAILURE_TYPE_OFF / _OK), onset now.
- A refusal prints the vehicle's (or the plant's) STATUSTEXT reason and exits 1.
- watch prints one line per AFTC_FAULT_STATUS, thinned to ~2 Hz of wall time (the stream
  is 10 Hz of vehicle time, ~170 lines/s in a fast lockstep run) but always printed when
  detection, isolation or reconfiguration changes, and every STATUSTEXT of the vehicle
  and of the plant. A vehicle without our dialect (no AFTC_FAULT_STATUS for 1 s) is shown
  from NAMED_VALUE_FLOAT FLOSS1..4 instead. It runs --duration s of wall time, or until
  Ctrl-C (exit 0 either way).
"""
from __future__ import annotations

import argparse
import math
import sys
import time

from gcs_scripts.cli.arg_types import checked, integer, number as _number, positive as _positive
from gcs_scripts.cli.fly import LINK_LOST_S, VEHICLE_WAIT_S, VehicleLink, command_name, link_options

KINDS = ("loe", "off", "stuck")
WATCH_PERIOD_S = 0.5
FALLBACK_AFTER_S = 1.0
TIMEOUT_HELP = "wait at most S s for the vehicle (default 10)"


_motor = checked(integer, lambda v: 1 <= v <= 4, "motor must be 1-4", "motor")


def _loss(text: str) -> float:
    t = text.strip()
    pct = t.endswith("%")
    v = _number(t[:-1] if pct else t) / (100.0 if pct else 1.0)
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"loss must be within 0-1 (or 0-100%): {text!r}")
    return v


_onset = checked(_number, lambda v: v > 0, "must be > 0 (simulated seconds)", "onset")
_delay = checked(_number, lambda v: v >= 0, "must be >= 0 (simulated seconds)", "delay")
_mass = checked(_number, lambda v: v > 0, "payload mass must be > 0 kg (drop it with `aftc fault drop`)", "mass")


def _offset(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"offset must be X,Y,Z (m, body FLU): {text!r}")
    return tuple(_number(v) for v in parts)


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add `fault` and its actions to the `aftc` sub-command parsers; sets func=run."""
    p = subparsers.add_parser("fault", help="inject, clear or watch motor faults at run time",
                              description="Motor faults injected in the simulated plant through the "
                                          "autopilot, and the vehicle's fault estimates live.")
    sub = p.add_subparsers(dest="fault_command", required=True, metavar="ACTION")

    inj = sub.add_parser("inject", help="inject a motor fault in the plant",
                         description="Inject a motor fault: a loss of effectiveness (loe), a motor off, "
                                     "or a rotor stuck at its speed; now, at a simulated time, or after a delay.")
    inj.add_argument("--motor", type=_motor, required=True, metavar="N", help="motor 1-4")
    inj.add_argument("--loss", type=_loss, metavar="F", help="loss 0-1 or 0-100%% (required for loe)")
    inj.add_argument("--type", choices=KINDS, default="loe", help="fault type (default loe)")
    _when(inj)
    _via(inj)
    link_options(inj, VEHICLE_WAIT_S, TIMEOUT_HELP)
    inj.set_defaults(fault_parser=inj)

    clr = sub.add_parser("clear", help="clear injected motor faults",
                         description="Clear the plant's injected faults on one motor, or all.")
    clr.add_argument("--motor", type=_motor, metavar="N", help="motor 1-4 (default all)")
    _via(clr)
    link_options(clr, VEHICLE_WAIT_S, TIMEOUT_HELP)
    clr.set_defaults(fault_parser=clr)

    pay = sub.add_parser("payload", help="pick up a payload in the plant",
                         description="A point mass picked up at an offset from the body's reference point "
                                     "(the autopilot is not told); now, at a simulated time, or after a delay.")
    pay.add_argument("--mass", type=_mass, required=True, metavar="KG", help="payload mass (kg, > 0)")
    pay.add_argument("--offset", type=_offset, default=(0.0, 0.0, 0.0), metavar="X,Y,Z",
                     help="where it hangs, m, body FLU (x forward, y left, z up) from the reference point (default 0,0,0)")
    _when(pay)
    link_options(pay, VEHICLE_WAIT_S, TIMEOUT_HELP)
    pay.set_defaults(fault_parser=pay)

    drop = sub.add_parser("drop", help="drop the payload the plant carries",
                          description="Drop the payload picked up with `aftc fault payload`.")
    _when(drop)
    link_options(drop, VEHICLE_WAIT_S, TIMEOUT_HELP)
    drop.set_defaults(fault_parser=drop)

    gps = sub.add_parser("gps", help="switch the plant's GPS off or back on",
                         description="A GPS outage at the plant (MAV_CMD_INJECT_FAILURE, FAILURE_UNIT_SENSOR_GPS): "
                                     "no HIL_GPS sent while off; onset now. Needs realistic sensors.")
    state = gps.add_mutually_exclusive_group(required=True)
    state.add_argument("--off", dest="gps_on", action="store_false", help="stop sending GPS fixes")
    state.add_argument("--on", dest="gps_on", action="store_true", help="send them again")
    link_options(gps, VEHICLE_WAIT_S, TIMEOUT_HELP)
    gps.set_defaults(fault_parser=gps)

    w = sub.add_parser("watch", help="print the vehicle's fault estimates and events live",
                       description="One line per fault status (~2 Hz): vehicle time, loss estimate per "
                                   "motor, detection, isolated motors, reconfiguration; and the vehicle's "
                                   "and the plant's STATUSTEXTs. Falls back to NAMED_VALUE_FLOAT FLOSS1..4 "
                                   "on a vehicle without AFTC_FAULT_STATUS.")
    w.add_argument("--duration", type=_positive, metavar="S", help="stop after S s (default: at Ctrl-C)")
    link_options(w, VEHICLE_WAIT_S, TIMEOUT_HELP)
    w.set_defaults(fault_parser=w)
    p.set_defaults(func=run)
    return p


def _when(p: argparse.ArgumentParser) -> None:
    when = p.add_mutually_exclusive_group()
    when.add_argument("--at", type=_onset, metavar="T", help="onset at simulated time T s")
    when.add_argument("--in", dest="delay", type=_delay, metavar="S", help="onset S simulated s from now")


def _via(p: argparse.ArgumentParser) -> None:
    p.add_argument("--via", choices=["dialect", "inject-failure"], default="dialect",
                   help="dialect: MAV_CMD_AFTC_*_MOTOR_FAULT(S) (default); inject-failure: "
                        "MAV_CMD_INJECT_FAILURE as PX4 (off / stuck only, onset now)")


def run(args) -> int:
    return {"inject": _inject, "clear": _clear, "payload": _payload, "drop": _payload, "gps": _gps,
            "watch": _watch}[args.fault_command](args)


# --- inject / clear ------------------------------------------------------------------------------

def inject_params(args) -> tuple[int, tuple[float, ...]]:
    """(command, params) of an inject request (arguments already checked)."""
    from firmware_py.mavlink.dialect import aftc
    if args.via == "inject-failure":
        failure = aftc.FAILURE_TYPE_OFF if args.type == "off" else aftc.FAILURE_TYPE_STUCK
        return aftc.MAV_CMD_INJECT_FAILURE, (aftc.FAILURE_UNIT_SYSTEM_MOTOR, failure, args.motor)
    code = {"loe": aftc.AFTC_FAULT_TYPE_LOE, "off": aftc.AFTC_FAULT_TYPE_OFF,
            "stuck": aftc.AFTC_FAULT_TYPE_STUCK}[args.type]
    loss = args.loss if args.type == "loe" else 0.0
    return aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, (args.motor, loss, code, args.delay or 0.0, args.at or 0.0)


def payload_params(args) -> tuple[int, tuple[float, ...]]:
    """(command, params) of a payload or drop request (arguments already checked)."""
    from firmware_py.mavlink.dialect import aftc
    mass, offset = (args.mass, args.offset) if args.fault_command == "payload" else (0.0, (0.0, 0.0, 0.0))
    return aftc.MAV_CMD_AFTC_PAYLOAD, (mass, *offset, args.delay or 0.0, args.at or 0.0)


def describe(args) -> str:
    if args.fault_command == "payload":
        what = f"payload {args.mass:g} kg at {','.join(f'{v:g}' for v in args.offset)} m"
    elif args.fault_command == "drop":
        what = "payload drop"
    else:
        what = f"motor {args.motor} " + (f"loss {100 * args.loss:g}% (loe)" if args.type == "loe" else args.type)
    if args.at is not None:
        return f"{what} at t={args.at:g} s"
    if args.delay:
        return f"{what} in {args.delay:g} s"
    return f"{what} now"


def _check_inject(args) -> None:
    p = args.fault_parser
    if args.via == "inject-failure":
        if args.type == "loe":
            p.error("--via inject-failure injects --type off or stuck only (MAV_CMD_INJECT_FAILURE has no partial loss)")
        if args.at is not None or args.delay is not None:
            p.error("--at / --in need --via dialect (MAV_CMD_INJECT_FAILURE acts now)")
    if args.type == "loe" and args.loss is None:
        p.error("--loss is required for a loss of effectiveness (--type loe)")


def _send(args, command: int, params, done: str, not_done: str) -> int:
    from gcs_scripts.link.command_client import result_name
    link = VehicleLink.open(args, args.timeout)
    try:
        outcome, reason = link.command(command, *params)
    finally:
        link.close()
    if outcome.accepted:
        print(f"{done}: ACCEPTED", flush=True)
        return 0
    if outcome.result is None:
        print(f"aftc fault: {not_done}: no answer to {command_name(command)} ({outcome.sends} tries)",
              file=sys.stderr)
    else:
        print(f"aftc fault: {not_done}: {result_name(outcome.result)}: {reason}", file=sys.stderr)
    return 1


def _inject(args) -> int:
    _check_inject(args)
    command, params = inject_params(args)
    what = describe(args)
    return _send(args, command, params, f"fault injected: {what}", f"fault not injected: {what}")


def _payload(args) -> int:
    command, params = payload_params(args)
    what = describe(args)
    return _send(args, command, params, f"{what}: sent", f"{what} refused")


def _gps(args) -> int:
    from firmware_py.mavlink.dialect import aftc
    failure = aftc.FAILURE_TYPE_OK if args.gps_on else aftc.FAILURE_TYPE_OFF
    what = f"GPS {'on' if args.gps_on else 'off'}"
    return _send(args, aftc.MAV_CMD_INJECT_FAILURE, (aftc.FAILURE_UNIT_SENSOR_GPS, failure, 0),
                 f"{what}: sent", f"{what} refused")


def _clear(args) -> int:
    from firmware_py.mavlink.dialect import aftc
    motor = args.motor or 0
    if args.via == "inject-failure":
        command, params = aftc.MAV_CMD_INJECT_FAILURE, (aftc.FAILURE_UNIT_SYSTEM_MOTOR, aftc.FAILURE_TYPE_OK, motor)
    else:
        command, params = aftc.MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS, (motor,)
    what = f"motor {motor}" if motor else "all motors"
    return _send(args, command, params, f"faults cleared: {what}", f"faults not cleared: {what}")


# --- watch ---------------------------------------------------------------------------------------

def _severity(sev: int) -> str:
    from firmware_py.mavlink.dialect import aftc
    entry = aftc.enums["MAV_SEVERITY"].get(sev)
    return entry.name.removeprefix("MAV_SEVERITY_") if entry else str(sev)


def _reconfig(mode: int) -> str:
    from firmware_py.mavlink.dialect import aftc
    entry = aftc.enums["AFTC_RECONFIG_MODE"].get(mode)
    return entry.name.removeprefix("AFTC_RECONFIG_").lower() if entry else str(mode)


def _t(t: float | None) -> str:
    return "t=      ? s" if t is None else f"t={t:8.2f} s"


def _losses(values) -> str:
    # + 0.0: a tiny negative estimate shows as 0.0, not -0.0
    return "loss " + " ".join(f"{round(100 * v, 1) + 0.0:5.1f}%" for v in values)


class FaultWatch:
    """Messages of one vehicle in, lines out (sans-I/O): ``receive(msg, now) -> list[str]``.

    now is wall time (the thinning and the fallback); the vehicle time shown is the
    messages' own (AFTC_FAULT_STATUS.time_usec, time_boot_ms)."""

    def __init__(self, now: float, period_s: float = WATCH_PERIOD_S,
                 fallback_after_s: float = FALLBACK_AFTER_S) -> None:
        self.period_s, self.fallback_after_s = period_s, fallback_after_s
        self.t: float | None = None
        self._status_seen = now          # so FLOSS lines wait fallback_after_s from the start too
        self._last_line = -math.inf
        self._last_key = None
        self._floss: dict[int, float] = {}
        self._text_detected = False

    def receive(self, m, now: float) -> list[str]:
        kind, comp = m.get_type(), m.get_srcComponent()
        if comp == 1:
            if kind == "AFTC_FAULT_STATUS":
                self.t = m.time_usec * 1e-6
            elif (ms := getattr(m, "time_boot_ms", None)) is not None:
                self.t = ms * 1e-3
        if kind == "STATUSTEXT":
            if not m.text:                     # an early chunk of a long text: the last has it all
                return []
            who = {1: "vehicle", 25: "plant"}.get(comp, f"component {comp}")
            if comp == 1 and "detected" in m.text.lower() and "landing" not in m.text.lower():
                self._text_detected = True
            return [f"{_t(self.t)}  {who} {_severity(m.severity)}: {m.text}"]
        if kind == "AFTC_FAULT_STATUS" and comp == 1:
            self._status_seen = now
            key = (m.detected, m.isolated_mask, m.reconfig_mode)
            if key == self._last_key and now - self._last_line < self.period_s:
                return []
            self._last_key, self._last_line = key, now
            if m.detected:
                iso = [str(j + 1) for j in range(4) if m.isolated_mask >> j & 1]
                state = (f"detected at {m.detection_time:.2f} s" if math.isfinite(m.detection_time)
                         else "detected") + f"  isolated {','.join(iso) or 'none'}"
            else:
                state = "no fault"
            return [f"{_t(self.t)}  {_losses(m.loss_estimate)}  {state}  reconfig {_reconfig(m.reconfig_mode)}"]
        if kind == "NAMED_VALUE_FLOAT" and comp == 1 and m.name.startswith("FLOSS") and m.name[5:].isdigit():
            motor = int(m.name[5:])
            if not 1 <= motor <= 4:
                return []
            self._floss[motor] = m.value
            if (motor != 4 or len(self._floss) < 4 or now - self._status_seen < self.fallback_after_s
                    or now - self._last_line < self.period_s):
                return []
            self._last_line = now
            state = "detected (STATUSTEXT)" if self._text_detected else "no fault reported"
            return [f"{_t(self.t)}  {_losses(self._floss[k] for k in range(1, 5))}  {state}  (FLOSS1..4)"]
        return []


def _watch(args) -> int:
    link = VehicleLink.open(args, args.timeout)
    watch = FaultWatch(time.monotonic())
    end = math.inf if args.duration is None else time.monotonic() + args.duration
    print(f"watching the faults of vehicle {args.sysid}"
          + (f" for {args.duration:g} s" if args.duration else " (Ctrl-C to stop)"), file=sys.stderr, flush=True)
    try:
        while (left := end - time.monotonic()) > 0:
            m = link.poll(min(left, 0.25))
            if m is not None:
                for line in watch.receive(m, time.monotonic()):
                    print(line, flush=True)
            if time.monotonic() - link.last_heard > LINK_LOST_S:
                print(f"aftc fault: link lost: no heartbeat from vehicle {args.sysid} for {LINK_LOST_S:g} s",
                      file=sys.stderr)
                return 1
    except KeyboardInterrupt:
        pass
    finally:
        link.close()
    return 0
