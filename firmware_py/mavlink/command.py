"""COMMAND_LONG / COMMAND_INT dispatcher (sans-I/O): run a handler, ack the sender.

Choices:
- Commands are ours when target_system is ours or 0 and target_component is ours
  or 0 (a command for another component of this system, e.g. a camera, is not ours).
- Unknown command: COMMAND_ACK MAV_RESULT_UNSUPPORTED, nothing else.
- A COMMAND_LONG resend (confirmation > 0) of the same command from the same sender
  within ``resend_window_s`` of the previous copy gets the previous ack again without
  running the handler twice: the GCS resends because our ack was lost, and e.g. a
  takeoff must not be executed twice. COMMAND_INT has no confirmation field, so every
  COMMAND_INT runs its handler.
- A handler's reason text goes out as one STATUSTEXT WARNING after the ack (first
  execution only). A handler exception is acked MAV_RESULT_FAILED and logged, so one
  faulty handler cannot take the link down.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2

from .wire import Message, Sender, addressed_to, sender_of, statustext

log = logging.getLogger(__name__)


class CommandDenied(Exception):
    """Raised by a handler (or Command.number) to ack MAV_RESULT_DENIED with a reason."""


@dataclass(frozen=True)
class Command:
    """A received command. For COMMAND_INT, params[4:6] are the raw integers x, y
    (degE7 in global frames) and frame is set; for COMMAND_LONG frame is None."""
    command: int
    params: tuple[float, float, float, float, float, float, float]
    sender: Sender
    confirmation: int = 0
    frame: int | None = None

    def number(self, index: int, lo: float = -math.inf, hi: float = math.inf) -> float:
        """param<index> (1..7) if a finite number in [lo, hi], else CommandDenied."""
        value = self.params[index - 1]
        if not math.isfinite(value):
            raise CommandDenied(f"param{index} is not a number")
        if not lo <= value <= hi:
            raise CommandDenied(f"param{index} out of range [{lo:g}, {hi:g}]")
        return value


@dataclass(frozen=True)
class Outcome:
    result: int = mavlink2.MAV_RESULT_ACCEPTED
    reason: str | None = None       # sent as STATUSTEXT WARNING
    progress: int = 0               # COMMAND_ACK.progress / result_param1
    result_param2: int = 0


Handler = Callable[[Command], "Outcome | int"]   # an int is a bare MAV_RESULT


def command_name(command: int) -> str:
    from firmware_py.mavlink.dialect import aftc      # the project's commands too; lazy: generated
    entry = aftc.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry else str(command)


class CommandDispatcher:
    """Routes COMMAND_LONG / COMMAND_INT to handlers registered per MAV_CMD id."""

    def __init__(self, sysid: int, compid: int, *, resend_window_s: float = 3.0) -> None:
        self.sysid, self.compid = sysid, compid
        self.resend_window_s = resend_window_s
        self._handlers: dict[int, Handler] = {}
        self._recent: dict[tuple[Sender, int], tuple[Outcome, float]] = {}   # -> (ack, last seen)
        self._out: list[Message] = []

    def register(self, command: int, handler: Handler) -> None:
        if command in self._handlers:
            raise ValueError(f"{command_name(command)} already has a handler")
        self._handlers[command] = handler

    def receive(self, msg: Message, now: float) -> None:
        kind = msg.get_type()
        if kind not in ("COMMAND_LONG", "COMMAND_INT") or not addressed_to(msg, self.sysid, self.compid):
            return
        if kind == "COMMAND_LONG":
            cmd = Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.param5, msg.param6, msg.param7),
                          sender_of(msg), msg.confirmation)
        else:
            cmd = Command(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.x, msg.y, msg.z), sender_of(msg), frame=msg.frame)
        self._forget_before(now - self.resend_window_s)
        key = (cmd.sender, cmd.command)
        if cmd.confirmation > 0 and key in self._recent:
            outcome = self._recent[key][0]
            self._recent[key] = (outcome, now)
            self._out.append(self._ack(cmd.sender, cmd.command, outcome))
            return
        outcome = self._run(cmd)
        self.finish(cmd.sender, cmd.command, outcome, now)

    def finish(self, sender: Sender, command: int, outcome: Outcome, now: float) -> None:
        """Ack a command; also for a handler that answered IN_PROGRESS and ends later."""
        if outcome.result != mavlink2.MAV_RESULT_UNSUPPORTED:
            self._recent[(sender, command)] = (outcome, now)
        self._out.append(self._ack(sender, command, outcome))
        if outcome.reason:
            self._out.extend(statustext(f"{command_name(command)}: {outcome.reason}"))

    def messages_to_send(self, now: float) -> list[Message]:
        out, self._out = self._out, []
        return out

    def get_timer(self) -> float | None:
        return None          # no timers: the resend cache is pruned lazily

    def handle_timer(self, now: float) -> None:
        pass

    def _run(self, cmd: Command) -> Outcome:
        handler = self._handlers.get(cmd.command)
        if handler is None:
            return Outcome(mavlink2.MAV_RESULT_UNSUPPORTED)
        try:
            outcome = handler(cmd)
        except CommandDenied as denied:
            return Outcome(mavlink2.MAV_RESULT_DENIED, str(denied))
        except Exception as error:
            log.exception("handler of %s failed", command_name(cmd.command))
            return Outcome(mavlink2.MAV_RESULT_FAILED, f"error {type(error).__name__}")
        return outcome if isinstance(outcome, Outcome) else Outcome(int(outcome))

    def _forget_before(self, cutoff: float) -> None:
        for key in [k for k, (_, seen) in self._recent.items() if seen < cutoff]:
            del self._recent[key]

    @staticmethod
    def _ack(target: Sender, command: int, outcome: Outcome) -> Message:
        return mavlink2.MAVLink_command_ack_message(
            command, outcome.result, outcome.progress, outcome.result_param2, target[0], target[1])
