"""COMMAND_LONG / COMMAND_INT dispatcher over an encoded link, fake clock."""
from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from firmware_py.mavlink.command import Command, CommandDenied, CommandDispatcher, Outcome

from mavlink_link import Link

VEHICLE = (1, 1)
GCS = (255, 190)
OTHER_GCS = (254, 190)
ARM = mavlink2.MAV_CMD_COMPONENT_ARM_DISARM
TAKEOFF = mavlink2.MAV_CMD_NAV_TAKEOFF
REPOSITION = mavlink2.MAV_CMD_DO_REPOSITION


def long(command: int, *params: float, confirmation: int = 0, target=VEHICLE):
    p = list(params) + [0.0] * (7 - len(params))
    return mavlink2.MAVLink_command_long_message(*target, command, confirmation, *p)


class Vehicle:
    """A dispatcher with a few handlers that count their calls."""

    def __init__(self) -> None:
        self.proto = CommandDispatcher(*VEHICLE, resend_window_s=3.0)
        self.calls: list[Command] = []
        self.proto.register(ARM, self.arm)
        self.proto.register(TAKEOFF, self.takeoff)
        self.proto.register(REPOSITION, self.reposition)

    def arm(self, cmd: Command) -> int:
        self.calls.append(cmd)
        return mavlink2.MAV_RESULT_ACCEPTED

    def takeoff(self, cmd: Command) -> Outcome:
        self.calls.append(cmd)
        altitude = cmd.number(7, lo=0.5, hi=100.0)      # NaN / out of range -> DENIED
        if altitude > 50.0:
            return Outcome(mavlink2.MAV_RESULT_TEMPORARILY_REJECTED, "too high for now")
        return Outcome()

    def reposition(self, cmd: Command) -> int:
        self.calls.append(cmd)
        return mavlink2.MAV_RESULT_ACCEPTED

    def send(self, msgs: list, now: float = 0.0, src=GCS) -> list:
        for msg in Link(src).carry(msgs):
            self.proto.receive(msg, now)
        return Link(VEHICLE).carry(self.proto.messages_to_send(now))


def test_ack_addressed_to_sender() -> None:
    v = Vehicle()
    [ack] = v.send([long(ARM, 1.0)])
    assert ack.get_type() == "COMMAND_ACK"
    assert (ack.command, ack.result) == (ARM, mavlink2.MAV_RESULT_ACCEPTED)
    assert (ack.target_system, ack.target_component) == GCS
    [cmd] = v.calls
    assert cmd.sender == GCS and cmd.params[0] == 1.0 and cmd.frame is None


def test_unknown_command_unsupported() -> None:
    v = Vehicle()
    [ack] = v.send([long(mavlink2.MAV_CMD_DO_SET_SERVO, 1, 1500)])
    assert (ack.command, ack.result) == (mavlink2.MAV_CMD_DO_SET_SERVO, mavlink2.MAV_RESULT_UNSUPPORTED)


def test_resend_within_window_is_idempotent() -> None:
    v = Vehicle()
    [first] = v.send([long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0)], now=0.0)
    [again] = v.send([long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0, confirmation=1)], now=1.0)
    [third] = v.send([long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0, confirmation=2)], now=3.5)  # window slides
    assert len(v.calls) == 1
    assert first.result == again.result == third.result == mavlink2.MAV_RESULT_ACCEPTED
    assert (again.target_system, again.target_component) == GCS


def test_resend_after_window_or_fresh_command_runs_again() -> None:
    v = Vehicle()
    v.send([long(ARM, 1.0)], now=0.0)
    v.send([long(ARM, 1.0, confirmation=1)], now=10.0)      # too late to be a resend
    v.send([long(ARM, 1.0)], now=10.5)                      # confirmation 0: a new command
    assert len(v.calls) == 3


def test_resend_from_other_sender_is_a_new_command() -> None:
    v = Vehicle()
    v.send([long(ARM, 1.0)], now=0.0)
    [ack] = v.send([long(ARM, 1.0, confirmation=1)], now=0.5, src=OTHER_GCS)
    assert len(v.calls) == 2 and (ack.target_system, ack.target_component) == OTHER_GCS


def test_resend_repeats_a_refusal_without_rerunning() -> None:
    v = Vehicle()
    ack, text = v.send([long(TAKEOFF, 0, 0, 0, 0, 0, 0, 80.0)])
    assert ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert text.get_type() == "STATUSTEXT" and "too high" in text.text
    [again] = v.send([long(TAKEOFF, 0, 0, 0, 0, 0, 0, 80.0, confirmation=1)], now=0.5)
    assert again.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED and len(v.calls) == 1


@pytest.mark.parametrize("altitude, word", [(math.nan, "not a number"), (math.inf, "not a number"),
                                            (-3.0, "out of range")])
def test_nan_or_out_of_range_parameter_denied(altitude: float, word: str) -> None:
    v = Vehicle()
    ack, text = v.send([long(TAKEOFF, 0, 0, 0, 0, 0, 0, altitude)])
    assert (ack.command, ack.result) == (TAKEOFF, mavlink2.MAV_RESULT_DENIED)
    assert text.severity == mavlink2.MAV_SEVERITY_WARNING
    assert "param7" in text.text and word in text.text


def test_command_int_passes_frame_and_integer_position() -> None:
    v = Vehicle()
    msg = mavlink2.MAVLink_command_int_message(
        *VEHICLE, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, REPOSITION, 0, 0,
        -1.0, 0.0, 0.0, math.nan, 473977420, 85455940, 30.0)
    [ack] = v.send([msg])
    assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
    [cmd] = v.calls
    assert cmd.frame == mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert cmd.params[4:] == (473977420, 85455940, 30.0) and math.isnan(cmd.params[3])


@pytest.mark.parametrize("target, handled", [((1, 1), True), ((0, 0), True), ((1, 0), True),
                                             ((7, 1), False), ((1, 100), False)])
def test_addressing(target: tuple[int, int], handled: bool) -> None:
    v = Vehicle()
    replies = v.send([long(ARM, 1.0, target=target)])
    assert bool(replies) == handled and bool(v.calls) == handled


def test_handler_exception_acked_failed() -> None:
    proto = CommandDispatcher(*VEHICLE)
    proto.register(ARM, lambda cmd: 1 / 0)
    for msg in Link(GCS).carry([long(ARM, 1.0)]):
        proto.receive(msg, 0.0)
    ack, text = Link(VEHICLE).carry(proto.messages_to_send(0.0))
    assert ack.result == mavlink2.MAV_RESULT_FAILED and "ZeroDivisionError" in text.text


def test_handler_denies_by_raising() -> None:
    proto = CommandDispatcher(*VEHICLE)

    def arm(cmd: Command) -> int:
        raise CommandDenied("not while landing")
    proto.register(ARM, arm)
    for msg in Link(GCS).carry([long(ARM, 1.0)]):
        proto.receive(msg, 0.0)
    ack, text = Link(VEHICLE).carry(proto.messages_to_send(0.0))
    assert ack.result == mavlink2.MAV_RESULT_DENIED and "not while landing" in text.text


def test_in_progress_then_finish() -> None:
    proto = CommandDispatcher(*VEHICLE)
    proto.register(TAKEOFF, lambda cmd: Outcome(mavlink2.MAV_RESULT_IN_PROGRESS, progress=0))
    for msg in Link(GCS).carry([long(TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)]):
        proto.receive(msg, 0.0)
    proto.finish(GCS, TAKEOFF, Outcome(), 2.0)
    first, final = Link(VEHICLE).carry(proto.messages_to_send(2.0))
    assert first.result == mavlink2.MAV_RESULT_IN_PROGRESS
    assert final.result == mavlink2.MAV_RESULT_ACCEPTED and (final.target_system, final.target_component) == GCS


def test_duplicate_registration_refused() -> None:
    proto = CommandDispatcher(*VEHICLE)
    proto.register(ARM, lambda cmd: 0)
    with pytest.raises(ValueError):
        proto.register(ARM, lambda cmd: 0)


@pytest.mark.parametrize("seed", range(5))
def test_lossy_link_command_executed_once(seed: int) -> None:
    """A GCS retrying every 0.5 s with increasing confirmation until it gets an ack."""
    v = Vehicle()
    up, down = Link(GCS, 0.2, seed), Link(VEHICLE, 0.2, seed + 100)
    acks, now = [], 0.0
    for confirmation in range(10):           # bounded retries
        for msg in up.carry([long(ARM, 1.0, confirmation=confirmation)]):
            v.proto.receive(msg, now)
        acks += down.carry(v.proto.messages_to_send(now))
        if acks:
            break
        now += 0.5
    assert acks and acks[0].result == mavlink2.MAV_RESULT_ACCEPTED
    assert len(v.calls) == 1
