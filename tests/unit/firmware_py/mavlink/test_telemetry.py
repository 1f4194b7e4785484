"""GCS telemetry: flight-mode encodings, the stream scheduler, and message builders
(every message packed and parsed with the project dialect)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from firmware_py.frames import R_EARTH_M, Home
from firmware_py.mavlink import modes, streams, telemetry
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.streams import DEFAULT_RATES_HZ, MESSAGE_IDS, StreamScheduler
from firmware_py.mavlink.telemetry import BUILDERS, VehicleSnapshot

HOME = Home(47.397742, 8.545594, 488.0)
ATTITUDE = MESSAGE_IDS["ATTITUDE"]


def wire(msgs: list) -> list:
    """Pack with the vehicle's MAVLink, parse with a fresh one."""
    tx = aftc.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = aftc.MAVLink(None)
    out = []
    for msg in msgs:
        decoded = rx.parse_buffer(msg.pack(tx)) or []
        assert len(decoded) == 1 and decoded[0].get_type() == msg.get_type()
        out.append(decoded[0])
    return out


def one(name: str, snap: VehicleSnapshot):
    (msg,) = wire(BUILDERS[name](snap))
    return msg


def snapshot(**changes) -> VehicleSnapshot:
    """In flight, mission mode, motor 1 isolated: 3 m east, 4 m north, 5 m up, facing east."""
    base = VehicleSnapshot(
        time_s=12.345678,
        x=np.array([3.0, 1.0, 4.0, 2.0, 5.0, 0.5, 0.1, 0.01, 0.2, 0.02, 0.0, 0.03]),
        ref=np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03, math.pi / 2, 0.1]),
        att_desired=np.array([0.0, 0.0, math.pi / 2]),
        u=np.array([10.0, 0.1, -0.2, 0.05]),
        sliding=np.array([0.01, -0.02, 0.03, -0.04]),
        w_cmd=np.array([400.0, 500.0, 600.0, 700.0]),
        w_max=800.0, thrust_max=25.0,
        armed=True, mode="mission", landed="in_air", status="active",
        loss_estimate=np.array([0.55, 0.01, -0.02, 0.0]),
        loss_applied=np.array([0.55, 0.0, 0.0, 0.0]),
        residual=np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]),
        detected=True, isolated_mask=0b0001, detection_time_s=10.5, reconfig="addition",
        mission_seq=2, mission_total=5, mission_state=aftc.MISSION_STATE_ACTIVE,
        home=HOME, plant_ok=True, gcs_ok=True, speed_mps=2.0, load=0.37, estimator=ESTIMATOR)
    return dataclasses.replace(base, **changes)


ESTIMATOR = {"flags": 831, "vel_ratio": 0.1, "pos_horiz_ratio": 0.2, "pos_vert_ratio": 0.3, "mag_ratio": 0.4,
             "hagl_ratio": 0.0, "tas_ratio": 0.0, "pos_horiz_accuracy": 0.5, "pos_vert_accuracy": 0.6}


def test_estimator_status_is_the_ekfs_and_absent_on_the_exact_state():
    m = one("ESTIMATOR_STATUS", snapshot())
    assert m.time_usec == 12345678 and m.flags == 831
    assert (m.vel_ratio, m.pos_horiz_ratio, m.mag_ratio, m.pos_vert_accuracy) == pytest.approx((0.1, 0.2, 0.4, 0.6))
    assert BUILDERS["ESTIMATOR_STATUS"](snapshot(estimator=None)) == []


# --- modes ---------------------------------------------------------------------------

def test_px4_custom_mode_numbers():
    assert modes.custom_mode_of("mission") == 0x04040000         # PX4 AUTO_MISSION
    assert {m.name: m.custom_mode for m in modes.MODES} == {
        "hold": 0x03040000, "takeoff": 0x02040000, "mission": 0x04040000,
        "land": 0x06040000, "rtl": 0x05040000, "rotor_loss": 0x0B040000}   # AUTO_EXTERNAL1
    assert modes.mode_info("rtl").standard_mode == aftc.MAV_STANDARD_MODE_SAFE_RECOVERY
    assert modes.mode_info("rtl").label == "Return"


@pytest.mark.parametrize("mode", modes.MODES, ids=lambda m: m.name)
def test_mode_round_trips(mode):
    assert modes.mode_from_custom(mode.custom_mode) == mode.name
    assert modes.mode_from_custom(mode.custom_mode | 0x1234) == mode.name   # reserved bits ignored
    flags = float(aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    assert modes.mode_from_set_mode(flags, 4.0, float(mode.sub)) == mode.name
    # MAVSDK adds SAFETY_ARMED when the vehicle is armed
    assert modes.mode_from_set_mode(flags + aftc.MAV_MODE_FLAG_SAFETY_ARMED, 4.0, mode.sub) == mode.name
    if mode.standard_mode != aftc.MAV_STANDARD_MODE_NON_STANDARD:
        assert modes.mode_from_standard(float(mode.standard_mode)) == mode.name
    else:                                      # MAV_STANDARD_MODE 0 names no mode to switch to
        assert modes.mode_from_standard(0.0) is None


def test_unknown_modes_are_none():
    flags = aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert modes.mode_from_set_mode(0, 4, 4) is None               # custom mode not enabled
    assert modes.mode_from_set_mode(flags, 4, 0) is None           # bare AUTO: ambiguous
    assert modes.mode_from_set_mode(flags, 3, 0) is None           # POSCTL: not flown here
    assert modes.mode_from_set_mode(flags, 4, 8) is None           # AUTO_FOLLOW_TARGET
    assert modes.mode_from_set_mode(flags, 4.5, 4) is None
    assert modes.mode_from_set_mode(math.nan, 4, 4) is None
    assert modes.mode_from_custom(0x01000000 | (6 << 16)) is None  # OFFBOARD
    assert modes.mode_from_custom(0) is None
    assert modes.mode_from_standard(aftc.MAV_STANDARD_MODE_NON_STANDARD) is None
    assert modes.mode_from_standard(aftc.MAV_STANDARD_MODE_ORBIT) is None
    assert modes.mode_from_standard(math.nan) is None


# --- scheduler -----------------------------------------------------------------------

def run(sched: StreamScheduler, t0: float, t1: float, dt: float) -> dict[str, int]:
    """Call due() at t0, t0 + dt, ... < t1 and count each name."""
    counts: dict[str, int] = {}
    for i in range(round((t1 - t0) / dt)):
        for name in sched.due(t0 + i * dt):
            counts[name] = counts.get(name, 0) + 1
    return counts


def test_default_rates():
    counts = run(StreamScheduler(), 0.0, 10.0, 0.002)      # the 500 Hz control period
    assert set(counts) == set(DEFAULT_RATES_HZ)
    for name, hz in DEFAULT_RATES_HZ.items():
        assert counts[name] == pytest.approx(10 * hz, abs=1), name
    assert counts["ATTITUDE"] == 500 and counts["HEARTBEAT"] == 10
    assert StreamScheduler().interval_us(MESSAGE_IDS["HEARTBEAT"]) == 1_000_000


def test_set_interval_100hz_then_disable_and_restore():
    sched = StreamScheduler()
    assert sched.set_interval(ATTITUDE, 10_000) == aftc.MAV_RESULT_ACCEPTED
    assert sched.interval_us(ATTITUDE) == 10_000
    assert run(sched, 0.0, 1.0, 0.001)["ATTITUDE"] == pytest.approx(100, abs=1)

    assert sched.set_interval(ATTITUDE, -1) == aftc.MAV_RESULT_ACCEPTED
    assert sched.interval_us(ATTITUDE) == -1
    assert "ATTITUDE" not in run(sched, 1.0, 2.0, 0.001)

    assert sched.set_interval(ATTITUDE, 0) == aftc.MAV_RESULT_ACCEPTED
    assert sched.interval_us(ATTITUDE) == 20_000                  # default 50 Hz
    assert run(sched, 2.0, 3.0, 0.001)["ATTITUDE"] == pytest.approx(50, abs=1)


def test_set_interval_refusals_and_cap():
    sched = StreamScheduler()
    denied = aftc.MAV_RESULT_DENIED
    assert sched.set_interval(ATTITUDE, math.nan) == denied
    assert sched.set_interval(ATTITUDE, math.inf) == denied
    assert sched.set_interval(ATTITUDE, -2) == denied
    assert sched.set_interval(ATTITUDE, -0.5) == denied
    assert sched.set_interval(ATTITUDE, 3e9) == denied            # beyond MESSAGE_INTERVAL's int32
    assert sched.set_interval(aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 1e6) == denied
    assert sched.set_interval(MESSAGE_IDS["HEARTBEAT"], -1) == denied
    assert sched.interval_us(ATTITUDE) == 20_000                  # unchanged
    assert sched.interval_us(aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    # faster than the control loop: capped at 500 Hz, accepted
    assert sched.set_interval(ATTITUDE, 100) == aftc.MAV_RESULT_ACCEPTED
    assert sched.interval_us(ATTITUDE) == 2_000
    (reply,) = wire([sched.message_interval(ATTITUDE)])
    assert (reply.message_id, reply.interval_us) == (ATTITUDE, 2_000)


def test_jump_sends_once_and_keeps_grid():
    sched = StreamScheduler({"ATTITUDE": 50.0})
    assert sched.next_deadline() == -math.inf                     # due at the first call
    assert sched.due(0.0) == ["ATTITUDE"]
    assert sched.next_deadline() == pytest.approx(0.02)
    assert sched.due(0.019) == []
    assert sched.due(10.005) == ["ATTITUDE"]                      # 500 periods late: once
    assert sched.next_deadline() == pytest.approx(10.02)          # grid 0 + n * 0.02 kept
    assert sched.due(10.015) == []
    assert sched.due(10.02) == ["ATTITUDE"]


def test_rate_change_reanchors_at_last_send_and_clock_reset():
    sched = StreamScheduler({"ATTITUDE": 1.0})
    sched.due(0.0)
    sched.set_interval(ATTITUDE, 10_000)
    assert sched.next_deadline() == pytest.approx(0.01)           # last send + new interval
    sched.due(0.01)
    assert sched.due(0.0) == ["ATTITUDE"]                         # clock went back: re-anchored
    assert sched.next_deadline() == pytest.approx(0.01)
    sched.set_interval(ATTITUDE, -1)
    assert sched.next_deadline() is None


def test_request_data_stream():
    sched = StreamScheduler()
    changed = sched.request_data_stream(aftc.MAV_DATA_STREAM_EXTRA1, 4, True)
    assert changed == ("ATTITUDE", "ATTITUDE_QUATERNION")
    assert sched.interval_us(ATTITUDE) == 250_000
    sched.request_data_stream(aftc.MAV_DATA_STREAM_POSITION, 10, False)
    assert sched.interval_us(MESSAGE_IDS["LOCAL_POSITION_NED"]) == -1
    assert sched.request_data_stream(99, 10, True) == ()
    sched.request_data_stream(aftc.MAV_DATA_STREAM_ALL, 0, True)  # rate 0: stop
    assert set(run(sched, 0.0, 2.0, 0.01)) == {"HEARTBEAT", "CURRENT_MODE", "HOME_POSITION"}
    sched.request_data_stream(aftc.MAV_DATA_STREAM_ALL, 2, True)
    assert run(sched, 2.0, 3.0, 0.01)["SERVO_OUTPUT_RAW"] == 2


# --- builders ------------------------------------------------------------------------

def test_builders_match_scheduler_and_all_pack():
    assert set(BUILDERS) == set(DEFAULT_RATES_HZ)
    snap = snapshot()
    for name, build in BUILDERS.items():
        msgs = wire(build(snap))
        assert msgs and all(m.get_msgId() == MESSAGE_IDS[name] for m in msgs), name


def test_position_in_ned_and_global():
    snap = snapshot()
    lpos = one("LOCAL_POSITION_NED", snap)
    assert (lpos.x, lpos.y, lpos.z) == pytest.approx((4.0, 3.0, -5.0))
    assert (lpos.vx, lpos.vy, lpos.vz) == pytest.approx((2.0, 1.0, -0.5))
    assert lpos.time_boot_ms == 12346           # rounded: 0.058 s must be 58 ms, not 57

    gpos = one("GLOBAL_POSITION_INT", snap)
    dlat = math.degrees(4.0 / R_EARTH_M)
    dlon = math.degrees(3.0 / (R_EARTH_M * math.cos(math.radians(HOME.lat_deg))))
    assert gpos.lat == round((HOME.lat_deg + dlat) * 1e7) and gpos.lat > round(HOME.lat_deg * 1e7)
    assert gpos.lon == round((HOME.lon_deg + dlon) * 1e7) and gpos.lon > round(HOME.lon_deg * 1e7)
    assert (gpos.alt, gpos.relative_alt) == (493_000, 5_000)
    assert (gpos.vx, gpos.vy, gpos.vz) == (200, 100, -50)
    assert gpos.hdg == 9000                                      # psi = 0 faces east

    gps = one("GPS_RAW_INT", snap)
    assert (gps.lat, gps.lon, gps.alt) == (gpos.lat, gpos.lon, gpos.alt)
    assert gps.fix_type == aftc.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible == 12
    assert gps.vel == 224 and gps.cog == 2657                    # atan2(east 1, north 2)
    assert gps.time_usec == 12_345_678
    still = dataclasses.replace(snap, x=np.r_[snap.x[:1], 0.0, snap.x[2:3], 0.0, snap.x[4:]])
    assert one("GPS_RAW_INT", still).cog == telemetry.UINT16_MAX

    hud = one("VFR_HUD", snap)
    assert hud.heading == 90 and hud.throttle == 40
    assert (hud.groundspeed, hud.alt, hud.climb) == pytest.approx((math.sqrt(5), 493.0, 0.5))


def test_attitude_in_ned():
    snap = snapshot()
    att = one("ATTITUDE", snap)
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, math.pi / 2))
    assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.01, -0.02, -0.03))
    level = dataclasses.replace(snap, x=np.zeros(12))              # level, facing east
    q = one("ATTITUDE_QUATERNION", level)
    assert [q.q1, q.q2, q.q3, q.q4] == pytest.approx([math.sqrt(0.5), 0, 0, math.sqrt(0.5)])


def test_targets():
    snap = snapshot()
    att = one("ATTITUDE_TARGET", snap)
    assert list(att.q) == pytest.approx([1.0, 0.0, 0.0, 0.0], abs=1e-7)   # psi_d = pi/2: north
    assert att.thrust == pytest.approx(0.4) and att.type_mask == 0b111
    pos = one("POSITION_TARGET_LOCAL_NED", snap)
    assert pos.coordinate_frame == aftc.MAV_FRAME_LOCAL_NED and pos.type_mask == 0
    assert (pos.x, pos.y, pos.z) == pytest.approx((2.0, 1.0, -3.0))
    assert (pos.vx, pos.vy, pos.vz) == pytest.approx((0.2, 0.1, -0.3))
    assert (pos.afx, pos.afy, pos.afz) == pytest.approx((0.02, 0.01, -0.03))
    assert (pos.yaw, pos.yaw_rate) == pytest.approx((0.0, -0.1), abs=1e-7)


def test_heartbeat_status_and_modes():
    snap = snapshot()
    hb = one("HEARTBEAT", snap)
    assert (hb.type, hb.autopilot) == (aftc.MAV_TYPE_QUADROTOR, aftc.MAV_AUTOPILOT_GENERIC)
    assert hb.base_mode == 1 | 4 | 8 | 16 | 128                  # custom, auto, guided, stabilize, armed
    assert hb.custom_mode == 0x04040000 and hb.system_status == aftc.MAV_STATE_ACTIVE
    idle = one("HEARTBEAT", dataclasses.replace(snap, armed=False, mode="hold", status="standby"))
    assert idle.base_mode == 1 | 4 | 8 | 16 and idle.custom_mode == 0x03040000
    assert idle.system_status == aftc.MAV_STATE_STANDBY

    mode = one("CURRENT_MODE", dataclasses.replace(snap, mode="land", intended_mode="mission"))
    assert mode.standard_mode == aftc.MAV_STANDARD_MODE_LAND
    assert (mode.custom_mode, mode.intended_custom_mode) == (0x06040000, 0x04040000)
    assert one("CURRENT_MODE", snap).intended_custom_mode == 0x04040000

    ext = one("EXTENDED_SYS_STATE", snap)
    assert (ext.vtol_state, ext.landed_state) == (aftc.MAV_VTOL_STATE_MC, aftc.MAV_LANDED_STATE_IN_AIR)
    mc = one("MISSION_CURRENT", snap)
    assert (mc.seq, mc.total, mc.mission_state, mc.mission_mode) == (2, 5, aftc.MISSION_STATE_ACTIVE, 1)
    none = one("MISSION_CURRENT", dataclasses.replace(snap, mode="hold", mission_total=0, mission_seq=0))
    assert (none.total, none.mission_mode) == (telemetry.UINT16_MAX, 2)
    home = one("HOME_POSITION", snap)
    assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488_000)
    assert list(home.q) == [1.0, 0.0, 0.0, 0.0]


def test_sys_status():
    motors = aftc.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    prearm = aftc.MAV_SYS_STATUS_PREARM_CHECK
    xy = aftc.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    gps = aftc.MAV_SYS_STATUS_SENSOR_GPS
    s = one("SYS_STATUS", snapshot())
    assert s.onboard_control_sensors_present & (motors | prearm | xy | gps) == motors | prearm | xy | gps
    assert s.onboard_control_sensors_enabled & xy and s.onboard_control_sensors_health & gps
    assert not s.onboard_control_sensors_health & motors          # fault detected
    assert s.load == 370
    assert (s.voltage_battery, s.current_battery, s.battery_remaining) == (65535, -1, -1)
    healthy = one("SYS_STATUS", snapshot(detected=False, armed=False))
    assert healthy.onboard_control_sensors_health & motors
    assert not healthy.onboard_control_sensors_enabled & (xy | motors)


def test_sys_status_on_the_exact_state_is_todays_bits_to_the_bit():
    s = one("SYS_STATUS", snapshot(detected=False))
    assert (s.onboard_control_sensors_present, s.onboard_control_sensors_enabled,
            s.onboard_control_sensors_health) == (0x1000FC23, 0x1000FC23, 0x1000FC23)   # as before health.py
    assert (s.errors_count1, s.errors_count2, s.errors_count3, s.errors_count4) == (0, 0, 0, 0)


def test_sys_status_on_sensors_sends_the_vehicles_sensor_bits_and_the_estimators_refusals():
    gyro, mag, gps = (aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO, aftc.MAV_SYS_STATUS_SENSOR_3D_MAG,
                      aftc.MAV_SYS_STATUS_SENSOR_GPS)
    ahrs, prearm = aftc.MAV_SYS_STATUS_AHRS, aftc.MAV_SYS_STATUS_PREARM_CHECK
    motors, xy = aftc.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS, aftc.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    snap = snapshot(detected=False, sensor_bits=(gyro | mag | ahrs | prearm, gyro | mag | ahrs | prearm, gyro | prearm),
                    errors=(3, 70000, 12, 1))
    s = one("SYS_STATUS", snap)
    assert s.onboard_control_sensors_present & (gyro | mag | ahrs | prearm | gps) == gyro | mag | ahrs | prearm
    assert s.onboard_control_sensors_present & (motors | xy) == motors | xy
    assert s.onboard_control_sensors_health & (gyro | mag | ahrs | prearm) == gyro | prearm
    assert s.onboard_control_sensors_health & (motors | xy) == motors | xy      # plant there, no fault
    assert (s.errors_count1, s.errors_count2, s.errors_count3, s.errors_count4) == (3, 65535, 12, 1)
    lost = one("SYS_STATUS", dataclasses.replace(snap, plant_ok=False))
    assert lost.onboard_control_sensors_health & xy == 0


def test_plant_lost_in_flight():
    """What repeats while the plant is lost, armed: EMERGENCY, and the plant's sensors and
    every control loop (enabled, armed) unhealthy; the motors' health is the FDI's."""
    control = (aftc.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | aftc.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
               | aftc.MAV_SYS_STATUS_SENSOR_YAW_POSITION | aftc.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
               | aftc.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL)
    sensors = (aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO | aftc.MAV_SYS_STATUS_SENSOR_3D_ACCEL
               | aftc.MAV_SYS_STATUS_SENSOR_GPS)
    snap = snapshot(plant_ok=False, status="emergency", detected=False)
    hb = one("HEARTBEAT", snap)
    assert hb.system_status == aftc.MAV_STATE_EMERGENCY and hb.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED
    s = one("SYS_STATUS", snap)
    assert s.onboard_control_sensors_enabled & (sensors | control) == sensors | control
    assert s.onboard_control_sensors_health & (sensors | control | aftc.MAV_SYS_STATUS_PREARM_CHECK) == 0
    assert s.onboard_control_sensors_health & aftc.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS


def test_before_first_state():
    snap = snapshot(x=None, plant_ok=False, armed=False, status="boot", mode="hold", estimator=None)
    for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                 "GPS_RAW_INT", "VFR_HUD", "ESTIMATOR_STATUS"):
        assert BUILDERS[name](snap) == [], name
    assert BUILDERS["ATTITUDE"](snapshot(x=np.full(12, np.nan))) == []
    assert one("HEARTBEAT", snap).system_status == aftc.MAV_STATE_BOOT
    s = one("SYS_STATUS", snap)
    assert s.onboard_control_sensors_health & (aftc.MAV_SYS_STATUS_SENSOR_3D_GYRO
                                               | aftc.MAV_SYS_STATUS_PREARM_CHECK) == 0
    for name in set(BUILDERS) - {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                                 "GLOBAL_POSITION_INT", "GPS_RAW_INT", "VFR_HUD", "ESTIMATOR_STATUS"}:
        assert wire(BUILDERS[name](snap)), name


def test_snapshot_rejects_unknown_names():
    for field, bad in (("mode", "acro"), ("status", "flying"), ("landed", "air"), ("reconfig", "x"),
                       ("intended_mode", "offboard")):
        with pytest.raises(ValueError, match=field):
            snapshot(**{field: bad})


def test_motor_outputs_and_fdi():
    snap = snapshot()
    servo = one("SERVO_OUTPUT_RAW", snap)
    pwm = [servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw]
    assert pwm == [1500, 1625, 1750, 1875]
    assert servo.servo5_raw == 0 and servo.port == 0
    off = one("SERVO_OUTPUT_RAW", dataclasses.replace(snap, armed=False))
    assert [off.servo1_raw, off.servo4_raw] == [900, 900]
    over = one("SERVO_OUTPUT_RAW", dataclasses.replace(snap, w_cmd=np.array([900.0, -5.0, np.nan, 800.0])))
    assert [over.servo1_raw, over.servo2_raw, over.servo3_raw, over.servo4_raw] == [2000, 1000, 1000, 2000]

    fault = one("AFTC_FAULT_STATUS", snap)
    assert fault.time_usec == 12_345_678
    assert list(fault.loss_estimate) == pytest.approx([0.55, 0.01, -0.02, 0.0])
    assert list(fault.residual) == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert (fault.detected, fault.isolated_mask, fault.reconfig_mode) == (1, 1, aftc.AFTC_RECONFIG_ADDITION)
    assert fault.detection_time == pytest.approx(10.5)
    assert math.isnan(one("AFTC_FAULT_STATUS", snapshot(detection_time_s=math.nan)).detection_time)
    ctrl = one("AFTC_CONTROL", snap)
    assert list(ctrl.u) == pytest.approx([10.0, 0.1, -0.2, 0.05])
    assert list(ctrl.rotor_cmd) == [400.0, 500.0, 600.0, 700.0]
    assert list(ctrl.attitude_desired) == pytest.approx([0.0, 0.0, math.pi / 2])
    named = wire(BUILDERS["NAMED_VALUE_FLOAT"](snap))
    assert [n.name for n in named] == ["FLOSS1", "FLOSS2", "FLOSS3", "FLOSS4"]
    assert [n.value for n in named] == pytest.approx([0.55, 0.01, -0.02, 0.0])


# --- on request ----------------------------------------------------------------------

def test_autopilot_version():
    (v,) = wire([telemetry.autopilot_version(7, version="0.1.0")])
    caps = v.capabilities
    for cap in ("MISSION_INT", "COMMAND_INT", "MAVLINK2", "PARAM_ENCODE_C_CAST"):
        assert caps & getattr(aftc, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    for cap in ("PARAM_ENCODE_BYTEWISE", "PARAM_FLOAT", "MISSION_FLOAT", "SET_POSITION_TARGET_LOCAL_NED",
                "MISSION_FENCE", "MISSION_RALLY", "FTP"):
        assert not caps & getattr(aftc, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
    assert v.flight_sw_version == 0x000100FF                      # 0.1.0 official
    assert v.uid != telemetry.autopilot_version(8).uid
    assert telemetry.flight_sw_version("1.2.3rc1") == 0x010203C0
    assert telemetry.flight_sw_version("0.2.dev3") == 0x00020000
    assert telemetry.flight_sw_version("0.2.0+local") & 0xFF == aftc.FIRMWARE_VERSION_TYPE_OFFICIAL


def test_available_modes():
    every = wire(telemetry.available_modes())
    assert [m.mode_index for m in every] == [1, 2, 3, 4, 5, 6]
    assert {m.number_modes for m in every} == {6}
    assert [(m.standard_mode, m.custom_mode) for m in every] == [
        (m.standard_mode, m.custom_mode) for m in modes.MODES]
    # standard modes unnamed and selectable; the rotor-loss mode named, the autopilot's own
    assert [(m.mode_name, m.properties) for m in every] == [("", 0)] * 5 + [
        ("Rotor loss", aftc.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE)]
    (mission,) = wire(telemetry.available_modes_one(3))
    assert (mission.standard_mode, mission.custom_mode) == (aftc.MAV_STANDARD_MODE_MISSION, 0x04040000)
    assert len(telemetry.available_modes_one(0)) == 6
    assert telemetry.available_modes_one(7) == [] and telemetry.available_modes_one(-1) == []


def test_status_texts():
    assert telemetry.fault_text(1, 0.55, "addition") == "Motor 1 loss 55% detected, reconfigured: addition"
    assert telemetry.fault_text(2, 0.3, "none") == "Motor 2 loss 30% detected, not reconfigured"
    assert telemetry.fault_text(3, math.nan, "scaling") == "Motor 3 loss ?% detected, reconfigured: scaling"
    assert len(telemetry.fault_text(4, 1.7, "addition")) <= 50     # clamped to 100%
    assert telemetry.isolation_text(3, 0.2) == "Motor 3 loss 20% isolated"


def test_stream_names_are_message_names():
    for name, msg_id in MESSAGE_IDS.items():
        assert aftc.mavlink_map[msg_id].msgname == name
    assert set(streams.DATA_STREAMS[aftc.MAV_DATA_STREAM_ALL]) <= set(DEFAULT_RATES_HZ)
