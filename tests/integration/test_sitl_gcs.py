"""What a ground station sees and does over the GCS link, against the real processes."""
from __future__ import annotations

import math
import time

import pytest

from firmware_py.mavlink import modes
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.hil import PLANT_COMPID
from gcs_scripts.link.connection import connect
from gcs_scripts.link.missions import square_mission
from sitl import sitl


def test_heartbeat_telemetry_and_identity(tmp_path):
    with sitl(tmp_path, instance=3) as s:
        hb = s.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
        assert s.sysid == 4 and hb.type == aftc.MAV_TYPE_QUADROTOR
        assert hb.autopilot == aftc.MAV_AUTOPILOT_GENERIC
        assert hb.base_mode & aftc.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        assert not hb.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == modes.custom_mode_of("hold")
        assert hb.system_status == aftc.MAV_STATE_STANDBY
        for kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
                     "GPS_RAW_INT", "SYS_STATUS", "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW",
                     "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED", "MISSION_CURRENT",
                     "AFTC_FAULT_STATUS", "AFTC_CONTROL", "NAMED_VALUE_FLOAT", "VFR_HUD"):
            assert s.recv(kind, timeout=5) is not None, kind
        home = s.recv("HOME_POSITION", timeout=5)
        assert abs(home.latitude - 473977420) <= 1 and abs(home.altitude - 488000) <= 1
        gp = s.recv("GLOBAL_POSITION_INT")
        assert abs(gp.lat - home.latitude) < 5 and abs(gp.relative_alt) < 20
        ext = s.recv("EXTENDED_SYS_STATE")
        assert ext.landed_state == aftc.MAV_LANDED_STATE_ON_GROUND
        sys_status = s.recv("SYS_STATUS")
        motors = aftc.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        assert sys_status.onboard_control_sensors_health & motors
        # AUTOPILOT_VERSION on request, advertising what is implemented
        assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        ver = s.recv("AUTOPILOT_VERSION")
        caps = ver.capabilities
        assert caps & aftc.MAV_PROTOCOL_CAPABILITY_MISSION_INT and caps & aftc.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert caps & aftc.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        assert not caps & aftc.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
        assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AVAILABLE_MODES, 0) == 0
        names = set()
        for _ in range(len(modes.MODES)):
            m = s.recv("AVAILABLE_MODES")
            names.add(modes.mode_from_custom(m.custom_mode))
        assert names == {m.name for m in modes.MODES}
        assert s.command(12345) == aftc.MAV_RESULT_UNSUPPORTED
        # stream rates: SET_MESSAGE_INTERVAL then GET_MESSAGE_INTERVAL
        assert s.command(aftc.MAV_CMD_SET_MESSAGE_INTERVAL, aftc.MAVLINK_MSG_ID_ATTITUDE, 4000) == 0
        assert s.command(aftc.MAV_CMD_GET_MESSAGE_INTERVAL, aftc.MAVLINK_MSG_ID_ATTITUDE) == 0
        assert s.recv("MESSAGE_INTERVAL", cond=lambda m: m.message_id == aftc.MAVLINK_MSG_ID_ATTITUDE).interval_us == 4000


def test_parameters_listed_set_refused_and_persisted(tmp_path):
    with sitl(tmp_path) as s:
        s.conn.mav.param_request_list_send(s.sysid, 1)
        seen, count = {}, None
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (count is None or len(seen) < count):
            m = s.recv("PARAM_VALUE", timeout=2)
            if m is not None:
                seen[m.param_id] = m.param_value
                count = m.param_count
        assert count is not None and len(seen) == count >= 50
        assert "SMC_R_K" in seen and "FDI_THR" in seen and "RECONF_MODE" in seen
        assert math.isclose(s.set_param("MIS_SPEED", 1.25), 1.25, rel_tol=1e-6)
        old = seen["SMC_R_K"]
        assert s.set_param("SMC_R_K", float("nan")) == old            # refused, old value echoed
        assert s.recv("STATUSTEXT", cond=lambda m: "SMC_R_K" in m.text) is not None
        assert s.set_param("RECONF_MODE", 7) == seen["RECONF_MODE"]     # out of range
    with sitl(tmp_path, with_sim=False) as s:                         # same data dir: restarted
        s.conn.mav.param_request_read_send(s.sysid, 1, b"MIS_SPEED", -1)
        m = s.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_SPEED")
        assert math.isclose(m.param_value, 1.25, rel_tol=1e-6)


def test_mission_upload_download_clear_and_fence(tmp_path):
    items = square_mission(land=True)
    with sitl(tmp_path) as s:
        assert s.upload(items) == aftc.MAV_MISSION_ACCEPTED
        got = s.download()
        assert [(m.seq, m.command, m.frame, m.x, m.y, m.param1) for m in got] == \
               [(i.seq, i.command, i.frame, i.x, i.y, i.param1) for i in items]
        assert all(math.isclose(m.z, i.z, abs_tol=1e-4) for m, i in zip(got, items))
        s.conn.mav.mission_count_send(s.sysid, 1, 3, aftc.MAV_MISSION_TYPE_FENCE)
        ack = s.recv("MISSION_ACK")
        assert ack.type == aftc.MAV_MISSION_UNSUPPORTED and ack.mission_type == aftc.MAV_MISSION_TYPE_FENCE
        s.conn.mav.mission_clear_all_send(s.sysid, 1, aftc.MAV_MISSION_TYPE_MISSION)
        assert s.recv("MISSION_ACK").type == aftc.MAV_MISSION_ACCEPTED
        assert s.command(aftc.MAV_CMD_MISSION_START, 0, 0) == aftc.MAV_RESULT_DENIED


def test_arm_takeoff_land_and_prearm_denial(tmp_path):
    with sitl(tmp_path) as s:
        s.heartbeat()
        assert s.command(aftc.MAV_CMD_MISSION_START) == aftc.MAV_RESULT_DENIED       # no mission
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 3.0) == aftc.MAV_RESULT_ACCEPTED
        hb = s.recv("HEARTBEAT", cond=lambda m: m.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb is not None and hb.system_status == aftc.MAV_STATE_ACTIVE
        top = s.recv("LOCAL_POSITION_NED", timeout=30, cond=lambda m: m.z < -2.9)
        assert top is not None
        hold = s.recv("HEARTBEAT", timeout=10, cond=lambda m: m.custom_mode == modes.custom_mode_of("hold"))
        assert hold is not None
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == aftc.MAV_RESULT_DENIED
        assert s.command(aftc.MAV_CMD_NAV_LAND) == aftc.MAV_RESULT_ACCEPTED
        landing = s.recv("EXTENDED_SYS_STATE", timeout=10,
                         cond=lambda m: m.landed_state == aftc.MAV_LANDED_STATE_LANDING)
        assert landing is not None
        assert s.recv("STATUSTEXT", timeout=60, cond=lambda m: "Landing detected" in m.text) is not None
        disarmed = s.recv("HEARTBEAT", timeout=10,
                          cond=lambda m: not m.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED)
        assert disarmed is not None


def _fly_hover(s, alt=2.0):
    s.heartbeat()
    assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, alt) == aftc.MAV_RESULT_ACCEPTED
    assert s.recv("LOCAL_POSITION_NED", timeout=30, cond=lambda m: m.z < -(alt - 0.1)) is not None


@pytest.mark.parametrize("route", ["autopilot", "plant", "inject_failure"])
def test_fault_commands_reach_the_plant_and_the_observer_detects(tmp_path, route):
    with sitl(tmp_path) as s:
        _fly_hover(s)
        t0 = s.sim_time()
        if route == "autopilot":       # the dialect command to the autopilot, which routes it
            r = s.command(aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, 2, 0.4, aftc.AFTC_FAULT_TYPE_LOE, 1.0)
        elif route == "plant":         # the dialect command straight to the plant's component
            r = s.command(aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, 2, 0.4, aftc.AFTC_FAULT_TYPE_LOE, 1.0,
                          component=PLANT_COMPID)
        else:                          # the standard command, as PX4 takes it
            r = s.command(aftc.MAV_CMD_INJECT_FAILURE, aftc.FAILURE_UNIT_SYSTEM_MOTOR,
                          aftc.FAILURE_TYPE_OFF, 2)
        assert r == aftc.MAV_RESULT_ACCEPTED
        truth = s.recv("AFTC_PLANT_TRUTH", timeout=10, cond=lambda m: m.effectiveness[1] < 0.99)
        assert truth is not None
        expected = 0.0 if route == "inject_failure" else 0.6
        assert math.isclose(truth.effectiveness[1], expected, abs_tol=1e-6)
        if route != "inject_failure":
            assert truth.time_usec * 1e-6 >= t0 + 1.0 - 0.05
        st = s.recv("AFTC_FAULT_STATUS", timeout=20, cond=lambda m: m.detected)
        assert st is not None and st.isolated_mask == 0b0010
        if route != "inject_failure":
            late = s.recv("AFTC_FAULT_STATUS", timeout=10,
                          cond=lambda m: m.time_usec > st.time_usec + 1_000_000)
            assert abs(late.loss_estimate[1] - 0.4) < 0.05
        hb = s.recv("HEARTBEAT", cond=lambda m: m.system_status == aftc.MAV_STATE_CRITICAL)
        assert hb is not None
        sys_status = s.recv("SYS_STATUS")
        assert not sys_status.onboard_control_sensors_health & aftc.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        named = s.recv("NAMED_VALUE_FLOAT", timeout=5, cond=lambda m: m.name == "FLOSS2")
        assert named is not None and named.value > 0.3
        # bad parameters: the plant refuses, the autopilot relays the refusal
        assert s.command(aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, 7, 0.4) == aftc.MAV_RESULT_DENIED
        assert s.command(aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT, 1, math.nan) == aftc.MAV_RESULT_DENIED


def test_failure_injection_can_be_disabled(tmp_path):
    with sitl(tmp_path, ap_args=("--param", "SYS_FAILURE_EN=0")) as s:
        r = s.command(aftc.MAV_CMD_INJECT_FAILURE, aftc.FAILURE_UNIT_SYSTEM_MOTOR, aftc.FAILURE_TYPE_OFF, 1)
        assert r == aftc.MAV_RESULT_DENIED


KEY = "correct horse battery staple"


def test_signing_refuses_unsigned_and_wrongly_signed(tmp_path):
    with sitl(tmp_path, key=KEY, ap_args=("--signing-key", KEY)) as s:
        # signed both ways: commands work
        assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        unsigned = connect(f"udpout:127.0.0.1:{s.ports['gcs_bind']}", source_system=250)
        wrong = connect(f"udpout:127.0.0.1:{s.ports['gcs_bind']}", source_system=251, key="wrong key")
        try:
            for c in (unsigned, wrong):
                for _ in range(5):
                    c.mav.command_long_send(s.sysid, 1, aftc.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
                    c.mav.param_set_send(s.sysid, 1, b"MIS_SPEED", 3.0, aftc.MAV_PARAM_TYPE_REAL32)
            time.sleep(0.5)
            hb = s.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
            assert not hb.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED
            s.conn.mav.param_request_read_send(s.sysid, 1, b"MIS_SPEED", -1)
            m = s.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_SPEED")
            assert math.isclose(m.param_value, 1.0)
            assert s.conn.mav.signing.goodsig_count > 0       # what we receive is signed
        finally:
            unsigned.close()
            wrong.close()
    log = s.logs["autopilot"][1]
    badsig = int(log.split("gcs:")[1].split("badsig ")[1].split()[0])
    assert badsig >= 20


def test_setup_signing_from_the_gcs(tmp_path):
    from firmware_py.mavlink.link import signing_key
    with sitl(tmp_path) as s:
        key = signing_key(KEY)
        s.conn.mav.setup_signing_send(s.sysid, 1, list(key), 0)
        assert s.recv("STATUSTEXT", cond=lambda m: "Signing enabled" in m.text) is not None
        # from now on our unsigned commands are refused ...
        assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=2) is None
        s.conn.setup_signing(key, sign_outgoing=True)
        # ... and signed ones accepted
        assert s.command(aftc.MAV_CMD_REQUEST_MESSAGE, aftc.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
    assert (tmp_path / "ap0" / "signing_key").read_text().strip() == key.hex()


def test_reposition_change_speed_and_return_to_launch(tmp_path):
    from firmware_py.frames import Home
    with sitl(tmp_path) as s:
        _fly_hover(s, alt=2.0)
        lat, lon, _ = Home().to_global(6.0, 8.0, 0.0)           # 6 m east, 8 m north of home
        assert s.command(aftc.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1) == aftc.MAV_RESULT_ACCEPTED
        assert s.command(aftc.MAV_CMD_DO_CHANGE_SPEED, 1, math.nan) == aftc.MAV_RESULT_DENIED
        s.conn.mav.command_int_send(s.sysid, 1, aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                    aftc.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, math.nan,
                                    int(round(lat * 1e7)), int(round(lon * 1e7)), 3.0)
        ack = s.recv("COMMAND_ACK", cond=lambda m: m.command == aftc.MAV_CMD_DO_REPOSITION)
        assert ack.result == aftc.MAV_RESULT_ACCEPTED
        there = s.recv("LOCAL_POSITION_NED", timeout=40,      # arrived and holding there
                       cond=lambda m: math.hypot(m.x - 8.0, m.y - 6.0) < 0.1 and abs(m.z + 3.0) < 0.1
                       and math.hypot(m.vx, m.vy) < 0.05)
        assert there is not None
        assert s.command(aftc.MAV_CMD_NAV_RETURN_TO_LAUNCH) == aftc.MAV_RESULT_ACCEPTED
        hb = s.recv("HEARTBEAT", cond=lambda m: m.custom_mode == modes.custom_mode_of("rtl"))
        assert hb is not None
        assert s.recv("STATUSTEXT", timeout=90, cond=lambda m: "Landing detected" in m.text) is not None
        home = s.recv("LOCAL_POSITION_NED")
        assert math.hypot(home.x, home.y) < 0.2 and abs(home.z) < 0.1


def test_mavlink_ftp_is_answered_at_once_on_real_sockets(tmp_path):
    """A ground station probing MAVLink FTP (MAVProxy, QGroundControl ask for parameter and
    metadata files) hears its NAK or ACK within a second, not its own timeout."""
    import struct
    header = struct.Struct("<HBBBBBBI")
    with sitl(tmp_path, with_sim=False) as s:
        for seq, opcode, want in ((10, 4, aftc.MAV_FTP_OPCODE_NAK), (20, 2, aftc.MAV_FTP_OPCODE_ACK)):
            path = b"@PARAM/param.pck"
            body = header.pack(seq, 0, opcode, len(path), 0, 0, 0, 0) + path
            t0 = time.monotonic()
            s.conn.mav.file_transfer_protocol_send(0, s.sysid, 1, list(body.ljust(251, b"\0")))
            m = s.recv("FILE_TRANSFER_PROTOCOL", timeout=5.0)
            assert m is not None and time.monotonic() - t0 < 1.0
            got = header.unpack_from(bytes(m.payload))
            assert (got[0], got[2], got[4]) == (seq + 1, want, opcode), got
            if want == aftc.MAV_FTP_OPCODE_NAK:
                assert bytes(m.payload)[header.size] == aftc.MAV_FTP_ERR_FILENOTFOUND
