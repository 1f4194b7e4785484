"""The ground side of COMMAND_LONG: send, resend, wait for the final ack (sans-I/O).

Per the command protocol: a command unanswered after `timeout_s` is sent again with
confirmation + 1, up to `retries` resends; an IN_PROGRESS ack means the vehicle took
it and a final ack will follow (the deadline is extended by `in_progress_s`);
any other ack ends it. `run_command` drives it over a mavutil connection.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

from firmware_py.mavlink.dialect import aftc

IN_PROGRESS = aftc.MAV_RESULT_IN_PROGRESS


def result_name(result: int | None) -> str:
    if result is None:
        return "no answer"
    entry = aftc.enums["MAV_RESULT"].get(result)
    return entry.name.removeprefix("MAV_RESULT_") if entry else str(result)


@dataclass
class CommandOutcome:
    result: int | None          # MAV_RESULT, None when the vehicle never answered
    sends: int
    progress: int = 0

    @property
    def accepted(self) -> bool:
        return self.result == aftc.MAV_RESULT_ACCEPTED

    def __str__(self) -> str:
        return result_name(self.result)


class CommandClient:
    def __init__(self, target: tuple[int, int], command: int, params, now: float, *,
                 timeout_s: float = 1.0, retries: int = 4, in_progress_s: float = 10.0):
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        if len(p) != 7:
            raise ValueError("a command has at most 7 parameters")
        self.target, self.command, self.params = target, command, p
        self.timeout_s, self.retries, self.in_progress_s = timeout_s, retries, in_progress_s
        self.sends = 0
        self.outcome: CommandOutcome | None = None
        self._out = [self._message()]
        self._deadline = now + timeout_s

    @property
    def done(self) -> bool:
        return self.outcome is not None

    def _message(self):
        self.sends += 1
        return aftc.MAVLink_command_long_message(self.target[0], self.target[1], self.command,
                                                 self.sends - 1, *self.params)

    def receive(self, msg, now: float) -> None:
        if self.done or msg.get_type() != "COMMAND_ACK" or msg.command != self.command:
            return
        if msg.get_srcSystem() != self.target[0]:      # any component: routed commands
            return
        if msg.result == IN_PROGRESS:
            self._deadline = now + self.in_progress_s
            return
        self.outcome = CommandOutcome(msg.result, self.sends, msg.progress)

    def messages_to_send(self, now: float) -> list:
        out, self._out = self._out, []
        return out

    def get_timer(self) -> float | None:
        return None if self.done else self._deadline

    def handle_timer(self, now: float) -> None:
        if self.done or now < self._deadline:
            return
        if self.sends > self.retries:
            self.outcome = CommandOutcome(None, self.sends)
            return
        self._out.append(self._message())
        self._deadline = now + self.timeout_s


def run_command(conn, target: tuple[int, int], command: int, *params, timeout_s: float = 1.0,
                retries: int = 4) -> CommandOutcome:
    """Send a command over a mavutil connection and wait (bounded) for its final ack."""
    client = CommandClient(target, command, params, time.monotonic(), timeout_s=timeout_s,
                           retries=retries)
    while not client.done:
        for msg in client.messages_to_send(time.monotonic()):
            conn.mav.send(msg)
        wait = max(0.0, min(0.25, (client.get_timer() or 0.0) - time.monotonic()))
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=wait)
        now = time.monotonic()
        if msg is not None:
            client.receive(msg, now)
        client.handle_timer(now)
    return client.outcome
