"""The autopilot's GCS telemetry: MAVLink messages built from a vehicle snapshot.

Pure functions: the autopilot fills a ``VehicleSnapshot`` every control period and,
for each name ``StreamScheduler.due(now)`` returns, sends ``BUILDERS[name](snap)``.
Frames are converted only through ``firmware_py.frames`` (paper z-up ENU/FLU -> NED/FRD).

Choices where the spec leaves room:
- HEARTBEAT: MAV_AUTOPILOT_GENERIC with PX4's custom_mode encoding (``modes``; MAVSDK
  decodes PX4 modes for any non-ArduPilot autopilot) and PX4's base_mode flags for AUTO
  modes. system_status comes from ``status``.
- Messages of the measured state (ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED,
  GLOBAL_POSITION_INT, GPS_RAW_INT, VFR_HUD) are skipped (``[]``) while there is no
  state or it is not finite; the others only read the autopilot's own variables.
- SYS_STATUS: on the plant's exact state (``sensor_bits`` None), gyro, accel and GPS are the
  plant's state; they and rate, attitude, yaw, altitude and position control are healthy
  while it is fresh (no control without it); PREARM_CHECK is healthy when the vehicle could
  arm (plant state fresh). Flying on sensors, the gyro, accel, mag, absolute pressure, GPS,
  AHRS and PREARM_CHECK bits are ``sensor_bits`` (firmware_py/health.py: sample freshness,
  the estimator's refusals and test ratios) and errors_count1..4 the estimator's refused
  samples (``errors``: bad, backwards, gate rejections, resets); the controls are healthy
  while the plant's datagrams arrive. Both: the controls and the motor outputs are enabled
  while armed; MOTOR_OUTPUTS is unhealthy once a fault is detected. Battery fields are
  "not sent".
- GPS_RAW_INT is a perfect receiver with nominal good-fix numbers (3D, 12 satellites,
  DOP 1.0, 0.3 m / 0.5 m accuracy); cog is UINT16_MAX below 0.1 m/s, where the
  direction of motion is undefined. The flat earth has no geoid: alt_ellipsoid = alt.
- SERVO_OUTPUT_RAW: armed, 1000 + 1000 * w_cmd / w_max us (clamped to [1000, 2000]);
  disarmed, 900 us on all four (PX4's default disarmed PWM), so a GCS tells "disarmed"
  from "armed at zero speed". Outputs 5-16 are 0 (unused).
- ESC_STATUS is not sent: the pymavlink common.xml this dialect builds on lacks
  ESC_INFO / ESC_STATUS. The rotor speed commands are in AFTC_CONTROL.rotor_cmd.
- ATTITUDE_TARGET: body rates 0 and ignored in type_mask; thrust U1 / thrust_max.
  POSITION_TARGET_LOCAL_NED: the full reference (position, velocity, acceleration,
  yaw, yaw rate), type_mask 0.
- MISSION_CURRENT: total UINT16_MAX without a mission (spec), mission_mode 1 in
  mission mode, else 2 (suspended).
- CURRENT_MODE.intended_custom_mode: ``intended_mode`` (a field added to the snapshot
  for modes left on a failsafe), the current mode when None.
- AVAILABLE_MODES: mode_name is empty for standard modes, as the spec asks (a GCS names
  them itself); the one non-standard mode, rotor_loss, is named and not user-selectable.
- AUTOPILOT_VERSION advertises only what the protocol modules implement
  (``DEFAULT_CAPABILITIES``); flight_sw_version is the package version.
- Integer fields are rounded and clamped to their range; a non-finite value sends the
  field's "unknown" value where it has one, else 0.
"""
from __future__ import annotations

import importlib.metadata
import math
import re
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_py.core.reference import REF_ACC, REF_POS, REF_PSI, REF_PSI_RATE, REF_VEL
from firmware_py.core.state import NX, X_POS, X_PSI, X_R, X_VEL
from firmware_py.frames import Home, NedState, euler_to_ned, quaternion_from_euler, state_to_ned

from . import modes
from .dialect import aftc
from .params import CAPABILITIES as PARAM_CAPABILITIES
from .wire import Message

AUTOPILOT = aftc.MAV_AUTOPILOT_GENERIC
VEHICLE_TYPE = aftc.MAV_TYPE_QUADROTOR
MAVLINK_VERSION = 3                   # HEARTBEAT.mavlink_version
UINT16_MAX = 65535

DEFAULT_CAPABILITIES = (aftc.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                        | aftc.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                        | aftc.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                        | PARAM_CAPABILITIES)          # PARAM_ENCODE_C_CAST

PWM_DISARMED, PWM_MIN, PWM_MAX = 900, 1000, 2000
GPS_SATELLITES = 12
GPS_DOP = 100                         # HDOP / VDOP * 100
GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MMS = 300, 500, 100
COG_MIN_SPEED = 0.1                   # m/s
UID_PREFIX = 0x41465443 << 32         # "AFTC"; the low bits are the system id

_STATE = {"boot": aftc.MAV_STATE_BOOT, "standby": aftc.MAV_STATE_STANDBY,
          "active": aftc.MAV_STATE_ACTIVE, "critical": aftc.MAV_STATE_CRITICAL,
          "emergency": aftc.MAV_STATE_EMERGENCY}
_LANDED = {"on_ground": aftc.MAV_LANDED_STATE_ON_GROUND, "takeoff": aftc.MAV_LANDED_STATE_TAKEOFF,
           "in_air": aftc.MAV_LANDED_STATE_IN_AIR, "landing": aftc.MAV_LANDED_STATE_LANDING}
_MODES = frozenset(m.name for m in modes.MODES)
_RECONFIG = {"none": aftc.AFTC_RECONFIG_NONE, "addition": aftc.AFTC_RECONFIG_ADDITION,
             "scaling": aftc.AFTC_RECONFIG_SCALING}


@dataclass(frozen=True)
class VehicleSnapshot:
    """What the telemetry reads, filled by the autopilot every control period.

    Arrays are not copied: hand over arrays the autopilot will not modify afterwards.
    """
    time_s: float                 # vehicle clock (simulated time in lockstep), since boot
    x: np.ndarray | None          # (NX) measured state, paper frame; None before the first state
    ref: np.ndarray               # (NREF) [xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psid, psi_rate_d]
    att_desired: np.ndarray       # (3) phi_d, theta_d, psi_d (paper frame)
    u: np.ndarray                 # (4) U1 thrust (N), U2..U4 torques (N m)
    sliding: np.ndarray           # (4) sliding variables z, phi, theta, psi
    w_cmd: np.ndarray             # (4) rotor speed commands, rad/s
    w_max: float                  # rad/s, max rotor speed
    thrust_max: float             # N, thrust at w_max on all rotors (for normalised thrust)
    armed: bool
    mode: str                     # a modes name
    landed: str                   # "on_ground" | "takeoff" | "in_air" | "landing"
    status: str                   # "boot" | "standby" | "active" | "critical" | "emergency"
    loss_estimate: np.ndarray     # (4) filtered loss estimate
    loss_applied: np.ndarray      # (4) loss used by the reconfiguration
    residual: np.ndarray          # (6) observer injection
    detected: bool
    isolated_mask: int            # bit i: motor i+1 isolated
    detection_time_s: float       # NaN if none
    reconfig: str                 # "none" | "addition" | "scaling"
    mission_seq: int
    mission_total: int
    mission_state: int            # MISSION_STATE
    home: Home
    plant_ok: bool                # plant state fresh
    gcs_ok: bool
    speed_mps: float              # current horizontal speed setpoint (mission speed)
    load: float                   # control-loop CPU load 0..1
    intended_mode: str | None = None   # mode last commanded by the user, if not `mode`
    estimator: dict | None = None      # ESTIMATOR_STATUS fields when flying on sensors, else None
    sensor_bits: tuple[int, int, int] | None = None   # flying on sensors: (present, enabled, health)
    errors: tuple[int, int, int, int] = (0, 0, 0, 0)  # SYS_STATUS errors_count1..4 (estimator refusals)
    heading_held: bool = True          # False in the relaxed hover after a rotor loss (yaw given up)

    def __post_init__(self) -> None:
        # A bad name would otherwise only fail inside a builder, at message rate.
        for label, value, allowed in (("status", self.status, _STATE), ("landed", self.landed, _LANDED),
                                      ("reconfig", self.reconfig, _RECONFIG), ("mode", self.mode, _MODES),
                                      ("intended_mode", self.intended_mode or self.mode, _MODES)):
            if value not in allowed:
                raise ValueError(f"{label} {value!r} not in {sorted(allowed)}")


# --- numeric helpers -----------------------------------------------------------------

def _int(value: float, lo: int, hi: int, invalid: int = 0) -> int:
    """value rounded and clamped to [lo, hi]; invalid if it is not finite."""
    return min(max(round(value), lo), hi) if math.isfinite(value) else invalid


def _ms(t: float) -> int:
    return round(t * 1e3) & 0xFFFFFFFF      # rounded (0.058 s * 1e3 is 57.999...); wraps as uint32


def _us(t: float) -> int:
    return max(round(t * 1e6), 0)


def _deg_e7(deg: float) -> int:
    return round(deg * 1e7)


def _cdeg(angle_rad: float) -> int:
    """Angle -> centidegrees in 0..35999."""
    return round(math.degrees(angle_rad) % 360.0 * 100.0) % 36000


_memo: list = [None, None, None]      # the last snapshot, its NedState and its target


def _ned(snap: VehicleSnapshot) -> NedState | None:
    """The snapshot's state in NED, converted once per snapshot (several builders need it)."""
    if _memo[0] is not snap:
        ok = snap.x is not None and np.all(np.isfinite(snap.x))
        _memo[:] = [snap, state_to_ned(snap.x) if ok else None, None]
    return _memo[1]


def _global(snap: VehicleSnapshot, ned: NedState) -> tuple[float, float, float]:
    """(lat deg, lon deg, alt AMSL m) of the vehicle."""
    north, east, down = ned.pos
    return snap.home.to_global(east, north, -down)


def _target_ned(ref: np.ndarray):
    """Reference (paper frame) -> NED position, velocity, acceleration, yaw, yaw rate.

    Packs the reference as paper states so state_to_ned does the conversion (frames.py
    has no function for references): positions and velocities with psi, psi', then the
    accelerations in the position slots.
    """
    x = np.zeros(NX)
    x[list(X_POS)], x[list(X_VEL)] = ref[REF_POS], ref[REF_VEL]
    x[X_PSI], x[X_R] = ref[REF_PSI], ref[REF_PSI_RATE]
    acc = np.zeros(NX)
    acc[list(X_POS)] = ref[REF_ACC]
    s = state_to_ned(x)
    return s.pos, s.vel, state_to_ned(acc).pos, s.euler[2], s.rates[2]


def _thrust(snap: VehicleSnapshot) -> float:
    """U1 normalised to [0, 1] (0 if not finite)."""
    t = float(snap.u[0]) / snap.thrust_max
    return min(max(t, 0.0), 1.0) if math.isfinite(t) else 0.0


# --- streamed messages ---------------------------------------------------------------

def heartbeat(snap: VehicleSnapshot) -> list[Message]:
    base = aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | modes.BASE_MODE_FLAGS
    if snap.armed:
        base |= aftc.MAV_MODE_FLAG_SAFETY_ARMED
    return [aftc.MAVLink_heartbeat_message(VEHICLE_TYPE, AUTOPILOT, base, modes.custom_mode_of(snap.mode),
                                           _STATE[snap.status], MAVLINK_VERSION)]


_SENSORS = (aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO | aftc.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | aftc.MAV_SYS_STATUS_SENSOR_GPS)
_CONTROL = (aftc.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | aftc.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | aftc.MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | aftc.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | aftc.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
_MOTORS = aftc.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
_PREARM = aftc.MAV_SYS_STATUS_PREARM_CHECK


def sys_status(snap: VehicleSnapshot) -> list[Message]:
    flown = _CONTROL | _MOTORS if snap.armed else 0
    motors = 0 if snap.detected else _MOTORS
    if snap.sensor_bits is None:                 # the plant's exact state
        present = _SENSORS | _CONTROL | _MOTORS | _PREARM
        enabled = _SENSORS | _PREARM | flown
        health = (_SENSORS | _CONTROL | _PREARM if snap.plant_ok else 0) | motors
    else:
        s_present, s_enabled, s_health = snap.sensor_bits
        present = s_present | _CONTROL | _MOTORS
        enabled = s_enabled | flown
        health = s_health | (_CONTROL if snap.plant_ok else 0) | motors
    if not snap.heading_held:                    # a rotor lost: the vehicle spins, yaw given up
        health &= ~aftc.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    errors = [_int(n, 0, UINT16_MAX) for n in snap.errors]
    return [aftc.MAVLink_sys_status_message(
        present, enabled, health, _int(snap.load * 1000, 0, 1000),
        UINT16_MAX, -1, -1,                      # battery voltage, current, remaining: not sent
        0, 0, *errors)]


def estimator_status(snap: VehicleSnapshot) -> list[Message]:
    """ESTIMATOR_STATUS of the EKF (none when the vehicle flies on the plant's exact state)."""
    e = snap.estimator
    if e is None:
        return []
    return [aftc.MAVLink_estimator_status_message(
        _us(snap.time_s), e["flags"], e["vel_ratio"], e["pos_horiz_ratio"], e["pos_vert_ratio"],
        e["mag_ratio"], e["hagl_ratio"], e["tas_ratio"], e["pos_horiz_accuracy"], e["pos_vert_accuracy"])]


def attitude(snap: VehicleSnapshot) -> list[Message]:
    ned = _ned(snap)
    if ned is None:
        return []
    return [aftc.MAVLink_attitude_message(_ms(snap.time_s), *ned.euler, *ned.rates)]


def attitude_quaternion(snap: VehicleSnapshot) -> list[Message]:
    ned = _ned(snap)
    if ned is None:
        return []
    return [aftc.MAVLink_attitude_quaternion_message(
        _ms(snap.time_s), *quaternion_from_euler(*ned.euler), *ned.rates)]


def local_position_ned(snap: VehicleSnapshot) -> list[Message]:
    ned = _ned(snap)
    if ned is None:
        return []
    return [aftc.MAVLink_local_position_ned_message(_ms(snap.time_s), *ned.pos, *ned.vel)]


def global_position_int(snap: VehicleSnapshot) -> list[Message]:
    ned = _ned(snap)
    if ned is None:
        return []
    lat, lon, alt = _global(snap, ned)
    vn, ve, vd = (_int(v * 100, -32768, 32767) for v in ned.vel)
    return [aftc.MAVLink_global_position_int_message(
        _ms(snap.time_s), _deg_e7(lat), _deg_e7(lon), round(alt * 1e3), round(-ned.pos[2] * 1e3),
        vn, ve, vd, _cdeg(ned.euler[2]) if snap.heading_held else UINT16_MAX)]


def gps_raw_int(snap: VehicleSnapshot) -> list[Message]:
    ned = _ned(snap)
    if ned is None:
        return []
    lat, lon, alt = _global(snap, ned)
    vn, ve, _ = ned.vel
    speed = math.hypot(vn, ve)
    cog = _cdeg(math.atan2(ve, vn)) if speed >= COG_MIN_SPEED else UINT16_MAX
    alt_mm = round(alt * 1e3)
    return [aftc.MAVLink_gps_raw_int_message(
        _us(snap.time_s), aftc.GPS_FIX_TYPE_3D_FIX, _deg_e7(lat), _deg_e7(lon), alt_mm,
        GPS_DOP, GPS_DOP, _int(speed * 100, 0, UINT16_MAX - 1), cog, GPS_SATELLITES,
        alt_mm, GPS_H_ACC_MM, GPS_V_ACC_MM, GPS_VEL_ACC_MMS, 0, 0)]


def home_position(snap: VehicleSnapshot) -> list[Message]:
    home = snap.home
    return [aftc.MAVLink_home_position_message(
        _deg_e7(home.lat_deg), _deg_e7(home.lon_deg), round(home.alt_m * 1e3),
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, _us(snap.time_s))]


def extended_sys_state(snap: VehicleSnapshot) -> list[Message]:
    return [aftc.MAVLink_extended_sys_state_message(aftc.MAV_VTOL_STATE_MC, _LANDED[snap.landed])]


def vfr_hud(snap: VehicleSnapshot) -> list[Message]:
    ned = _ned(snap)
    if ned is None:
        return []
    speed = math.hypot(ned.vel[0], ned.vel[1])
    _, _, alt = _global(snap, ned)
    return [aftc.MAVLink_vfr_hud_message(speed, speed, _cdeg(ned.euler[2]) // 100,
                                         round(_thrust(snap) * 100), alt, -ned.vel[2])]


def servo_output_raw(snap: VehicleSnapshot) -> list[Message]:
    if snap.armed:
        pwm = [_int(PWM_MIN + (PWM_MAX - PWM_MIN) * float(w) / snap.w_max, PWM_MIN, PWM_MAX, PWM_MIN)
               for w in snap.w_cmd]
    else:
        pwm = [PWM_DISARMED] * 4
    return [aftc.MAVLink_servo_output_raw_message(_us(snap.time_s) & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)]


def attitude_target(snap: VehicleSnapshot) -> list[Message]:
    q = quaternion_from_euler(*euler_to_ned(*(float(a) for a in snap.att_desired)))
    ignore_rates = (aftc.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | aftc.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | aftc.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
    return [aftc.MAVLink_attitude_target_message(_ms(snap.time_s), ignore_rates, q, 0.0, 0.0, 0.0,
                                                 _thrust(snap))]


def position_target_local_ned(snap: VehicleSnapshot) -> list[Message]:
    pos, vel, acc, yaw, yaw_rate = _target_ned(snap.ref)
    return [aftc.MAVLink_position_target_local_ned_message(
        _ms(snap.time_s), aftc.MAV_FRAME_LOCAL_NED, 0, *pos, *vel, *acc, yaw, yaw_rate)]


def mission_current(snap: VehicleSnapshot) -> list[Message]:
    total = snap.mission_total if snap.mission_total > 0 else UINT16_MAX
    return [aftc.MAVLink_mission_current_message(
        _int(snap.mission_seq, 0, UINT16_MAX), _int(total, 0, UINT16_MAX), snap.mission_state,
        1 if snap.mode == "mission" else 2)]


def current_mode(snap: VehicleSnapshot) -> list[Message]:
    mode = modes.mode_info(snap.mode)
    intended = modes.custom_mode_of(snap.intended_mode or snap.mode)
    return [aftc.MAVLink_current_mode_message(mode.standard_mode, mode.custom_mode, intended)]


def aftc_fault_status(snap: VehicleSnapshot) -> list[Message]:
    return [aftc.MAVLink_aftc_fault_status_message(
        _us(snap.time_s), [float(v) for v in snap.loss_estimate], [float(v) for v in snap.loss_applied],
        [float(v) for v in snap.residual], snap.detection_time_s, int(snap.detected),
        snap.isolated_mask & 0x0F, _RECONFIG[snap.reconfig])]


def aftc_control(snap: VehicleSnapshot) -> list[Message]:
    return [aftc.MAVLink_aftc_control_message(
        _us(snap.time_s), [float(v) for v in snap.u], [float(v) for v in snap.sliding],
        [float(v) for v in snap.w_cmd], [float(v) for v in snap.att_desired])]


def named_value_float(snap: VehicleSnapshot) -> list[Message]:
    """The loss estimates as FLOSS1..FLOSS4: plotted live by any GCS (QGC's MAVLink inspector)."""
    t = _ms(snap.time_s)
    return [aftc.MAVLink_named_value_float_message(t, f"FLOSS{i + 1}".encode(), float(v))
            for i, v in enumerate(snap.loss_estimate)]


BUILDERS: dict[str, Callable[[VehicleSnapshot], list[Message]]] = {
    "HEARTBEAT": heartbeat,
    "SYS_STATUS": sys_status,
    "EXTENDED_SYS_STATE": extended_sys_state,
    "CURRENT_MODE": current_mode,
    "HOME_POSITION": home_position,
    "ATTITUDE": attitude,
    "ATTITUDE_QUATERNION": attitude_quaternion,
    "LOCAL_POSITION_NED": local_position_ned,
    "GLOBAL_POSITION_INT": global_position_int,
    "GPS_RAW_INT": gps_raw_int,
    "VFR_HUD": vfr_hud,
    "SERVO_OUTPUT_RAW": servo_output_raw,
    "ATTITUDE_TARGET": attitude_target,
    "POSITION_TARGET_LOCAL_NED": position_target_local_ned,
    "MISSION_CURRENT": mission_current,
    "AFTC_FAULT_STATUS": aftc_fault_status,
    "AFTC_CONTROL": aftc_control,
    "NAMED_VALUE_FLOAT": named_value_float,
    "ESTIMATOR_STATUS": estimator_status,
}


# --- on request ----------------------------------------------------------------------

def _package_version() -> str:
    try:
        return importlib.metadata.version("aftc-sitl")
    except importlib.metadata.PackageNotFoundError:      # run from a source tree, not installed
        return "0.0.0"


VERSION = _package_version()
_PRERELEASE = (("rc", aftc.FIRMWARE_VERSION_TYPE_RC), ("b", aftc.FIRMWARE_VERSION_TYPE_BETA),
               ("a", aftc.FIRMWARE_VERSION_TYPE_ALPHA))


def flight_sw_version(version: str) -> int:
    """'major.minor[.patch][suffix]' -> AUTOPILOT_VERSION.flight_sw_version bytes
    (major)(minor)(patch)(FIRMWARE_VERSION_TYPE): no suffix (or a +local one) is
    OFFICIAL, rc / b / a are RC / BETA / ALPHA, anything else (dev, post) DEV."""
    m = re.fullmatch(r"(\d+)\.(\d+)(?:\.(\d+))?(.*)", version)
    if m is None:
        raise ValueError(f"not a version: {version!r}")
    suffix = m[4].lstrip(".-")
    if not suffix or suffix.startswith("+"):
        kind = aftc.FIRMWARE_VERSION_TYPE_OFFICIAL
    else:
        kind = next((k for p, k in _PRERELEASE if suffix.startswith(p)), aftc.FIRMWARE_VERSION_TYPE_DEV)
    major, minor, patch = (min(int(g or 0), 255) for g in m.groups()[:3])
    return (major << 24) | (minor << 16) | (patch << 8) | kind


def autopilot_version(sysid: int, capabilities: int = DEFAULT_CAPABILITIES,
                      version: str = VERSION) -> Message:
    """AUTOPILOT_VERSION, the reply to MAV_CMD_REQUEST_MESSAGE(148); uid from sysid so
    simulated vehicles are told apart."""
    zeros = [0] * 8
    return aftc.MAVLink_autopilot_version_message(
        capabilities, flight_sw_version(version), 0, 0, 0, zeros, zeros, zeros, 0, 0,
        UID_PREFIX | (sysid & 0xFF))


def available_modes() -> list[Message]:
    """AVAILABLE_MODES for every mode, in modes.MODES order (mode_index from 1)."""
    n = len(modes.MODES)
    return [aftc.MAVLink_available_modes_message(
        n, i + 1, m.standard_mode, m.custom_mode, 0 if m.selectable else aftc.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE,
        b"" if m.standard_mode != aftc.MAV_STANDARD_MODE_NON_STANDARD else m.label.encode())
        for i, m in enumerate(modes.MODES)]


def available_modes_one(index: int) -> list[Message]:
    """MAV_CMD_REQUEST_MESSAGE(435) param2: 0 all modes, 1..n that one, else [] (deny)."""
    every = available_modes()
    if index == 0:
        return every
    return [every[index - 1]] if 1 <= index <= len(every) else []


# --- status texts (<= 50 chars, one STATUSTEXT each) -----------------------------------

def _percent(loss: float) -> str:
    return f"{_int(loss * 100, 0, 100)}%" if math.isfinite(loss) else "?%"


def fault_text(motor: int, loss: float, reconfig: str) -> str:
    """At detection (the first isolation): 'Motor 1 loss 55% detected, reconfigured: addition'."""
    done = "not reconfigured" if reconfig == "none" else f"reconfigured: {reconfig}"
    return f"Motor {motor} loss {_percent(loss)} detected, {done}"


def isolation_text(motor: int, loss: float) -> str:
    """A further motor isolated after the detection: 'Motor 3 loss 20% isolated'."""
    return f"Motor {motor} loss {_percent(loss)} isolated"
