"""The HIL link between the plant (aftc-sim) and the autopilot: message codec.

Plant -> autopilot: ODOMETRY, the full state at float32 precision
  frame_id MAV_FRAME_LOCAL_NED (position), child_frame_id MAV_FRAME_LOCAL_NED
  (velocity in the local frame, not the body), q attitude (w, x, y, z) NED/FRD,
  rollspeed/pitchspeed/yawspeed FRD body rates, time_usec the plant's clock.
  (HIL_STATE_QUATERNION carries velocities as int16 cm/s: too coarse.)
Autopilot -> plant: HIL_ACTUATOR_CONTROLS, controls[0..3] = rotor speed / W_MAX
  (linear in rotor speed, as PX4's Gazebo motor model: Omega = u * W_MAX),
  time_usec echoing the state it answers, mode with MAV_MODE_FLAG_SAFETY_ARMED,
  flags HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP in lockstep.

Everything converted here once; both processes use these functions.
"""
from __future__ import annotations

import math

import numpy as np

from firmware_py.frames import NedState, euler_from_quaternion, quaternion_from_euler, state_from_ned, state_to_ned
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.fastframe import FrameCodec

NAN21 = [math.nan] * 21
LOCKSTEP = aftc.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
ARMED = aftc.MAV_MODE_FLAG_SAFETY_ARMED
# Ours (HIL_ACTUATOR_CONTROLS_FLAGS defines bit 0 only): the autopilot's estimator is still
# settling on the ground, so a lockstep plant keeps its clock running while disarmed.
SETTLING = 1 << 8
N_CONTROLS = 16


def odometry_message(time_usec: int, x) -> aftc.MAVLink_odometry_message:
    """The plant's state (paper frame, 12) as ODOMETRY."""
    s = state_to_ned(x)
    return aftc.MAVLink_odometry_message(
        int(time_usec), aftc.MAV_FRAME_LOCAL_NED, aftc.MAV_FRAME_LOCAL_NED,
        s.pos[0], s.pos[1], s.pos[2], quaternion_from_euler(*s.euler),
        s.vel[0], s.vel[1], s.vel[2], s.rates[0], s.rates[1], s.rates[2],
        NAN21, NAN21, 0, aftc.MAV_ESTIMATOR_TYPE_NAIVE, 100)


def state_from_odometry(msg, psi_near: float | None = None) -> np.ndarray:
    """ODOMETRY -> paper state (12). ValueError if a field is not finite or frames differ."""
    if msg.frame_id != aftc.MAV_FRAME_LOCAL_NED or msg.child_frame_id != aftc.MAV_FRAME_LOCAL_NED:
        raise ValueError("ODOMETRY frames must both be MAV_FRAME_LOCAL_NED")
    values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.rollspeed, msg.pitchspeed,
              msg.yawspeed, *msg.q)
    if not all(math.isfinite(v) for v in values):
        raise ValueError("ODOMETRY has a non-finite field")
    ned = NedState((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), euler_from_quaternion(msg.q),
                   (msg.rollspeed, msg.pitchspeed, msg.yawspeed))
    return state_from_ned(ned, psi_near)


def actuator_message(time_usec: int, w_cmd, w_max: float, armed: bool, lockstep: bool,
                     settling: bool = False) -> aftc.MAVLink_hil_actuator_controls_message:
    """Rotor speed commands (rad/s, 4) as HIL_ACTUATOR_CONTROLS."""
    controls = [0.0] * N_CONTROLS
    for i in range(4):
        controls[i] = min(1.0, max(0.0, float(w_cmd[i]) / w_max))
    mode = ARMED if armed else 0
    return aftc.MAVLink_hil_actuator_controls_message(
        int(time_usec), controls, mode, (LOCKSTEP if lockstep else 0) | (SETTLING if settling else 0))


def rotor_commands(msg, w_max: float) -> np.ndarray:
    """HIL_ACTUATOR_CONTROLS -> rotor speed commands (rad/s, 4); NaN or out of [0, 1] clamps."""
    out = np.empty(4)
    for i in range(4):
        u = msg.controls[i]
        out[i] = 0.0 if not math.isfinite(u) else min(1.0, max(0.0, u)) * w_max
    return out


def is_armed(msg) -> bool:
    return bool(msg.mode & ARMED)


def is_settling(msg) -> bool:
    return bool(msg.flags & SETTLING)

# The plant is a component of the vehicle's system (same system id).
PLANT_COMPID = aftc.MAV_COMP_ID_USER1


# ---- the hot path: one frame each way per control period, packed directly ----------
_ODOMETRY = FrameCodec(aftc.MAVLink_odometry_message)
_ACTUATORS = FrameCodec(aftc.MAVLink_hil_actuator_controls_message)
_ODOM_TAIL = tuple(NAN21) * 2 + (aftc.MAV_FRAME_LOCAL_NED, aftc.MAV_FRAME_LOCAL_NED, 0,
                                 aftc.MAV_ESTIMATOR_TYPE_NAIVE, 100)
_ZEROS12 = (0.0,) * (N_CONTROLS - 4)


def encode_odometry(mav, time_usec: int, x) -> bytes:
    """Same bytes as odometry_message(time_usec, x).pack(mav) (mav unsigned)."""
    s = state_to_ned(x)
    return _ODOMETRY.encode(mav, (int(time_usec), *s.pos, *quaternion_from_euler(*s.euler),
                                  *s.vel, *s.rates) + _ODOM_TAIL)


def decode_odometry(frame: bytes, psi_near: float | None = None):
    """(sysid, compid, time_usec, x) of a lone ODOMETRY frame; None: not one (use pymavlink).

    ValueError if it is one but its content is not a usable state."""
    got = _ODOMETRY.decode(frame)
    if got is None:
        return None
    sysid, compid, v = got
    if v[56] != aftc.MAV_FRAME_LOCAL_NED or v[57] != aftc.MAV_FRAME_LOCAL_NED:
        raise ValueError("ODOMETRY frames must both be MAV_FRAME_LOCAL_NED")
    if not math.isfinite(sum(v[1:14])):                 # any NaN or inf makes the sum so
        raise ValueError("ODOMETRY has a non-finite field")
    ned = NedState(v[1:4], v[8:11], euler_from_quaternion(v[4:8]), v[11:14])
    return sysid, compid, v[0], state_from_ned(ned, psi_near)


def encode_actuators(mav, time_usec: int, w_cmd, w_max: float, armed: bool, lockstep: bool,
                     settling: bool = False) -> bytes:
    """Same bytes as actuator_message(...).pack(mav) (mav unsigned)."""
    u = [min(1.0, max(0.0, float(w_cmd[i]) / w_max)) for i in range(4)]
    flags = (LOCKSTEP if lockstep else 0) | (SETTLING if settling else 0)
    return _ACTUATORS.encode(mav, (int(time_usec), flags, *u, *_ZEROS12, ARMED if armed else 0))


def decode_actuators(frame: bytes, w_max: float):
    """(sysid, compid, time_usec, rotor commands (4), armed, lockstep, settling) of a lone
    frame, or None."""
    got = _ACTUATORS.decode(frame)
    if got is None:
        return None
    sysid, compid, v = got
    w = np.empty(4)
    for i in range(4):
        u = v[2 + i]
        w[i] = 0.0 if not math.isfinite(u) else min(1.0, max(0.0, u)) * w_max
    return sysid, compid, v[0], w, bool(v[18] & ARMED), bool(v[1] & LOCKSTEP), bool(v[1] & SETTLING)
