"""The plant's commands: physical motor faults injected and cleared at run time.

Handlers for firmware_py.mavlink.command.CommandDispatcher (sans-I/O); the plant is
component PLANT_COMPID of the vehicle's system and the autopilot forwards commands
addressed to it from ground stations.

- MAV_CMD_AFTC_INJECT_MOTOR_FAULT (dialect): p1 motor 1-4, p2 loss 0-1 (read for
  AFTC_FAULT_TYPE_LOE only: off is a total loss, stuck keeps the rotor's speed),
  p3 AFTC_FAULT_TYPE, p4 delay (simulated s, >= 0) from now, p5 absolute onset
  (simulated s > 0; 0, NaN or negative: use the delay, so a GCS that leaves the
  unused params at 0 gets the delay; an onset already past means now).
  Over COMMAND_INT p5 is the integer field x, whole seconds (0 to use the delay).
- MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS: p1 motor 1-4, 0 all.
- MAV_CMD_AFTC_PAYLOAD (dialect): p1 mass kg (0 drops the payload carried), p2-p4 offset
  x, y, z (m, body FLU, from the reference point), p5 delay, p6 absolute onset (as the
  motor fault's p4, p5; over COMMAND_INT x and y, whole seconds). A payload the plant
  refuses (too heavy, too far, nothing to drop, ...: events.py) is DENIED with its reason.
- MAV_CMD_INJECT_FAILURE (as PX4's failure injector): p1 FAILURE_UNIT_SYSTEM_MOTOR,
  p2 FAILURE_TYPE_OK (clear), _OFF, _STUCK, p3 instance 0 = all motors, 1-4 one; or p1
  FAILURE_UNIT_SENSOR_GPS, p2 _OFF (HIL_GPS no longer sent; the receiver keeps running)
  or _OK (sent again), p3 instance 0 or 1 (one receiver). Other units and types
  UNSUPPORTED; onset now.

A NaN or out-of-range parameter is DENIED with the reason (STATUSTEXT); integers must
be whole numbers. Times travel as float32 and are read as the decimal the sender
wrote (0.2, not 0.200000003), a payload's mass and offset too. The onset itself is
announced by the plant when it happens.
"""
from __future__ import annotations


import numpy as np

from firmware_py.mavlink.command import Command, CommandDenied, CommandDispatcher, Outcome
from firmware_py.mavlink.dialect import aftc
from sim_bridge.plant.faults import FAULT_KINDS
from sim_bridge.plant.plant import Plant


def register(dispatcher: CommandDispatcher, plant: Plant) -> None:
    dispatcher.register(aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, lambda cmd: inject_motor_fault(plant, cmd))
    dispatcher.register(aftc.MAV_CMD_AFTC_CLEAR_MOTOR_FAULTS, lambda cmd: clear_motor_faults(plant, cmd))
    dispatcher.register(aftc.MAV_CMD_AFTC_PAYLOAD, lambda cmd: payload(plant, cmd))
    dispatcher.register(aftc.MAV_CMD_INJECT_FAILURE, lambda cmd: inject_failure(plant, cmd))


def inject_motor_fault(plant: Plant, cmd: Command) -> Outcome:
    motor = _integer(cmd, 1, 1, 4)
    kind = FAULT_KINDS[_integer(cmd, 3, 0, len(FAULT_KINDS) - 1)]
    loss = cmd.number(2, 0.0, 1.0) if kind == "loe" else 0.0
    plant.inject(motor, loss, kind, _onset(plant, cmd, 4, 5))
    return Outcome()


def payload(plant: Plant, cmd: Command) -> Outcome:
    mass = _decimal(cmd.number(1, 0.0))
    offset = tuple(_decimal(cmd.number(k)) for k in (2, 3, 4))
    onset = _onset(plant, cmd, 5, 6)
    try:
        plant.payload(mass, offset, onset)
    except ValueError as error:
        raise CommandDenied(str(error)) from None
    return Outcome()


def _onset(plant: Plant, cmd: Command, delay: int, absolute: int) -> float:
    """The onset of param<absolute> if > 0, else now + param<delay> (>= 0)."""
    if not cmd.params[absolute - 1] > 0:                  # 0, negative or NaN
        return plant.time_s + _decimal(cmd.number(delay, 0.0))
    return _decimal(cmd.number(absolute, 0.0))


def clear_motor_faults(plant: Plant, cmd: Command) -> Outcome:
    plant.clear(_integer(cmd, 1, 0, 4))
    return Outcome()


def inject_failure(plant: Plant, cmd: Command) -> Outcome:
    unit = _integer(cmd, 1, 0, 255)
    failure = _integer(cmd, 2, 0, 255)
    if unit == aftc.FAILURE_UNIT_SENSOR_GPS:
        return _gps_failure(plant, failure, _integer(cmd, 3, 0, 1))
    instance = _integer(cmd, 3, 0, 4)
    if unit != aftc.FAILURE_UNIT_SYSTEM_MOTOR:
        return Outcome(aftc.MAV_RESULT_UNSUPPORTED, f"plant simulates motor and GPS failures only, not unit {unit}")
    if failure == aftc.FAILURE_TYPE_OK:
        plant.clear(instance)
        return Outcome()
    kind = {aftc.FAILURE_TYPE_OFF: "off", aftc.FAILURE_TYPE_STUCK: "stuck"}.get(failure)
    if kind is None:
        return Outcome(aftc.MAV_RESULT_UNSUPPORTED, f"failure type {failure} not simulated")
    for motor in range(1, 5) if instance == 0 else (instance,):
        plant.inject(motor, 0.0, kind)
    return Outcome()


def _gps_failure(plant: Plant, failure: int, instance: int) -> Outcome:
    if failure not in (aftc.FAILURE_TYPE_OFF, aftc.FAILURE_TYPE_OK):
        return Outcome(aftc.MAV_RESULT_UNSUPPORTED, f"GPS failure type {failure} not simulated (OFF and OK only)")
    try:
        plant.set_gps(failure == aftc.FAILURE_TYPE_OK)
    except ValueError as error:
        raise CommandDenied(str(error)) from None
    return Outcome()


def _decimal(value: float) -> float:
    """A float32 param as the shortest decimal that rounds to it: what the sender meant.

    0.2 travels as 0.200000003, which would put the onset one period late.
    """
    return float(str(np.float32(value)))


def _integer(cmd: Command, index: int, lo: int, hi: int) -> int:
    value = cmd.number(index, lo, hi)
    if value != int(value):
        raise CommandDenied(f"param{index} must be a whole number")
    return int(value)
