"""`aftc fly` and `aftc fault` against the real processes, in lockstep.

The commands run as subprocesses (real exit codes, stdout, stderr, no TTY) connected to
the autopilot's API link, since the harness's own connection holds the GCS port; a
second concurrent CLI writes to the API link's bound port (udpout), which the autopilot
answers as it answers any peer. Argument errors and the sans-I/O pieces run in-process.
"""
from __future__ import annotations

import argparse
import dataclasses
import io
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from firmware_py.core.trajectories import Square
from firmware_py.frames import Home
from firmware_py.mavlink.dialect import aftc
from gcs_scripts.cli import fault as cmd_fault
from gcs_scripts.cli import fly as cmd_fly
from gcs_scripts.link.mission_files import write_mission
from gcs_scripts.link.missions import square_mission
from sitl import ROOT, free_ports, sitl

# What gcs_scripts.cli.main.main does, for these two sub-commands only (main.py wires them later).
RUNNER = """
import argparse, sys
from gcs_scripts.cli import fault as cmd_fault, fly as cmd_fly
from gcs_scripts.cli.main import UserError
ap = argparse.ArgumentParser(prog="aftc")
sub = ap.add_subparsers(dest="command", required=True)
cmd_fly.add_parser(sub)
cmd_fault.add_parser(sub)
args = ap.parse_args()
try:
    sys.exit(args.func(args))
except UserError as e:
    print(f"aftc: error: {e}", file=sys.stderr)
    sys.exit(2)
"""
SMALL_SQUARE = Square(side=2, height=2, climb_s=3, first_corner_s=4, leg_s=3)


def aftc_cmd(*args) -> list[str]:
    return [sys.executable, "-c", RUNNER, *map(str, args)]


def run_aftc(*args, timeout: float = 30.0) -> subprocess.CompletedProcess:
    return subprocess.run(aftc_cmd(*args), capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def api(s) -> str:
    return f"udpin:127.0.0.1:{s.ports['api']}"


def api_out(s) -> str:
    return f"udpout:127.0.0.1:{s.ports['api_bind']}"


def one_error_line(r, code: int, needle: str) -> None:
    assert r.returncode == code, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert needle in last, r.stderr


def parse(argv):
    ap = argparse.ArgumentParser(prog="aftc")
    sub = ap.add_subparsers(dest="command", required=True)
    cmd_fly.add_parser(sub)
    cmd_fault.add_parser(sub)
    return ap.parse_args(argv)


# --- no network ------------------------------------------------------------------------------

@pytest.mark.parametrize("argv,needle", [
    (["fault", "inject", "--motor", "0", "--loss", "0.5"], "motor must be 1-4"),
    (["fault", "inject", "--motor", "5", "--loss", "0.5"], "motor must be 1-4"),
    (["fault", "inject", "--motor", "1", "--loss", "1.5"], "loss must be within 0-1"),
    (["fault", "inject", "--motor", "1", "--loss", "nan"], "must be finite"),
    (["fault", "inject", "--motor", "1", "--loss", "0.5", "--at", "40", "--in", "2"], "not allowed with"),
    (["fault", "inject", "--motor", "1"], "--loss is required"),
    (["fault", "inject", "--motor", "1", "--loss", "0.5", "--via", "inject-failure"], "off or stuck only"),
    (["fault", "inject", "--motor", "1", "--type", "off", "--via", "inject-failure", "--in", "1"], "need --via dialect"),
    (["fault", "clear", "--motor", "0"], "motor must be 1-4"),
    (["fault", "watch", "--duration", "-1"], "must be > 0"),
    (["fault", "payload", "--mass", "0"], "payload mass must be > 0 kg (drop it with `aftc fault drop`): '0'"),
    (["fault", "payload", "--mass", "nan"], "must be finite: 'nan'"),
    (["fault", "payload", "--mass", "0.4", "--offset", "0,0"], "offset must be X,Y,Z (m, body FLU): '0,0'"),
    (["fault", "payload", "--mass", "0.4", "--offset", "0,inf,0"], "must be finite: 'inf'"),
    (["fault", "payload", "--mass", "0.4", "--at", "-3"], "must be > 0 (simulated seconds): '-3'"),
    (["fault", "drop", "--in", "-1"], "must be >= 0 (simulated seconds): '-1'"),
    (["fault", "gps"], "one of the arguments --off --on is required"),
    (["fly", "--takeoff-alt", "0.1"], "within [0.5, 100]"),
    (["fly", "--timeout", "nan"], "must be finite"),
])
def test_bad_arguments_exit_2_with_one_line_before_any_io(argv, needle, capsys, monkeypatch):
    def no_network(*a, **k):
        raise AssertionError("network I/O before the arguments were checked")
    monkeypatch.setattr("gcs_scripts.link.connection.connect", no_network)
    with pytest.raises(SystemExit) as e:
        args = parse(argv)
        args.func(args)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("aftc ") and ": error: " in err[-1] and needle in err[-1], err


def test_inject_parameters_of_both_routes():
    a = parse(["fault", "inject", "--motor", "1", "--loss", "55%", "--at", "40"])
    assert cmd_fault.inject_params(a) == (aftc.MAV_CMD_AFTC_INJECT_MOTOR_FAULT,
                                          (1, 0.55, aftc.AFTC_FAULT_TYPE_LOE, 0.0, 40.0))
    assert cmd_fault.describe(a) == "motor 1 loss 55% (loe) at t=40 s"
    a = parse(["fault", "inject", "--motor", "2", "--loss", "0.3", "--in", "1.5"])
    assert cmd_fault.inject_params(a)[1] == (2, 0.3, aftc.AFTC_FAULT_TYPE_LOE, 1.5, 0.0)
    a = parse(["fault", "inject", "--motor", "4", "--type", "stuck", "--via", "inject-failure"])
    assert cmd_fault.inject_params(a) == (aftc.MAV_CMD_INJECT_FAILURE,
                                          (aftc.FAILURE_UNIT_SYSTEM_MOTOR, aftc.FAILURE_TYPE_STUCK, 4))
    assert cmd_fault.describe(a) == "motor 4 stuck now"


def test_payload_parameters():
    a = parse(["fault", "payload", "--mass", "0.4", "--offset", "0.05,0,-0.1", "--at", "30"])
    assert cmd_fault.payload_params(a) == (aftc.MAV_CMD_AFTC_PAYLOAD, (0.4, 0.05, 0.0, -0.1, 0.0, 30.0))
    assert cmd_fault.describe(a) == "payload 0.4 kg at 0.05,0,-0.1 m at t=30 s"
    a = parse(["fault", "drop", "--in", "2"])
    assert cmd_fault.payload_params(a) == (aftc.MAV_CMD_AFTC_PAYLOAD, (0.0, 0.0, 0.0, 0.0, 2.0, 0.0))
    assert cmd_fault.describe(a) == "payload drop in 2 s"


def _decoded(msg, comp: int = 1):
    mav = aftc.MAVLink(None, srcSystem=1, srcComponent=comp)
    return mav.decode(bytearray(msg.pack(mav)))


def test_watch_falls_back_to_named_values_without_the_dialect():
    w = cmd_fault.FaultWatch(now=0.0)
    lines = []
    for k, now in enumerate((0.2, 1.5, 1.7, 2.2)):
        for i, v in enumerate((0.01, 0.42, 0.0, 0.02)):
            lines += w.receive(_decoded(aftc.MAVLink_named_value_float_message(1000 * k, f"FLOSS{i + 1}".encode(), v)), now)
    lines += w.receive(_decoded(aftc.MAVLink_statustext_message(
        aftc.MAV_SEVERITY_CRITICAL, b"Motor 2 loss 42% detected, reconfigured: addition")), 2.3)
    lines += w.receive(_decoded(aftc.MAVLink_statustext_message(aftc.MAV_SEVERITY_INFO, b"Fault on motor 2"), 25), 2.3)
    for i, v in enumerate((0.01, 0.43, 0.0, 0.02)):
        lines += w.receive(_decoded(aftc.MAVLink_named_value_float_message(4000, f"FLOSS{i + 1}".encode(), v)), 2.8)
    # nothing in the first second (AFTC_FAULT_STATUS may still come), then ~2 Hz
    assert len([ln for ln in lines if "FLOSS" in ln]) == 3, lines
    assert "42.0%" in lines[0] and "no fault reported" in lines[0] and lines[0].startswith("t=    1.00 s")
    assert "vehicle CRITICAL: Motor 2 loss 42% detected" in lines[2] and "plant INFO: Fault on motor 2" in lines[3]
    assert "detected (STATUSTEXT)" in lines[-1] and "43.0%" in lines[-1]
    # our dialect: FLOSS lines stop, status lines at ~2 Hz and at every change
    status = lambda t, det, mask: _decoded(aftc.MAVLink_aftc_fault_status_message(
        int(t * 1e6), [0, 0.4, 0, 0], [0, 0.4 * det, 0, 0], [0] * 6, 40.25 if det else math.nan, det, mask, 1))
    out = [w.receive(status(40.0, 0, 0), 3.0), w.receive(status(40.1, 0, 0), 3.1),
           w.receive(status(40.3, 1, 0b10), 3.2), w.receive(status(40.4, 1, 0b10), 3.3),
           w.receive(_decoded(aftc.MAVLink_named_value_float_message(4100, b"FLOSS4", 0.0)), 3.4),
           w.receive(status(40.9, 1, 0b10), 3.75)]
    assert [len(o) for o in out] == [1, 0, 1, 0, 0, 1], out
    assert "no fault" in out[0][0] and "reconfig addition" in out[0][0]
    assert "detected at 40.25 s  isolated 2" in out[2][0] and out[2][0].startswith("t=   40.30 s")


def test_progress_bar_redraws_on_a_terminal_and_prints_lines_elsewhere():
    tty = io.StringIO()
    bar = cmd_fly.ProgressBar(tty, tty=True)
    bar.update(1, 8, 0, 2.0)
    bar.message("vehicle: Armed")
    bar.update(2, 8, 1, 3.0)
    bar.close()
    assert tty.getvalue().count("\r") == 3 and tty.getvalue().endswith("\n")
    assert "\r\x1b[Kvehicle: Armed\n" in tty.getvalue()
    plain = io.StringIO()
    bar = cmd_fly.ProgressBar(plain, tty=False)
    for _ in range(3):
        bar.update(1, 8, 0, 2.0)          # unchanged: printed once
    bar.update(7, 8, 7, 9.0)
    lines = plain.getvalue().splitlines()
    assert lines == ["mission [###.....................] item 2/8, 1 reached, t=2.0 s",
                     "mission [########################] item 8/8, 8 reached, t=9.0 s"]


def test_no_vehicle_exits_2_within_the_timeout():
    port = free_ports(1)[0]
    for argv in (["fly", "--timeout", "1"], ["fault", "inject", "--motor", "1", "--loss", "0.5", "--timeout", "1"]):
        t0 = time.monotonic()
        r = run_aftc(*argv, "--connect", f"udpin:127.0.0.1:{port}")
        assert time.monotonic() - t0 < 6.0                       # 1 s wait + interpreter start
        one_error_line(r, 2, "no vehicle (sysid 1) heard")


# --- real processes --------------------------------------------------------------------------

@pytest.mark.alone
def test_fly_missions_to_their_end_then_refusals(tmp_path):
    items = square_mission(square=SMALL_SQUARE, land=True)
    plan = tmp_path / "square.waypoints"
    write_mission(plan, items, format="wpl", home=Home())
    with sitl(tmp_path, ap_args=("--param", "MIS_STEPS=1")) as s:
        r = run_aftc("fly", "--connect", api(s), "--mission", plan, "--timeout", "40", timeout=60)
        assert r.returncode == 0, (r.stdout, r.stderr)
        assert f"uploaded {len(items)} items" in r.stdout and "armed, mission started" in r.stdout
        assert "landed and disarmed" in r.stdout.splitlines()[-1]
        progress = [ln for ln in r.stderr.splitlines() if ln.startswith("mission [")]
        n = len(items)
        assert {f"item {k}/{n}" for k in range(1, n + 1)} <= {ln.split("] ")[1].split(",")[0] for ln in progress}
        assert progress[-1].startswith("mission [" + "#" * 24 + "]") and f"{n} reached" in progress[-1]
        assert "vehicle: Landing detected, disarmed" in r.stderr
        hb = s.recv("HEARTBEAT", cond=lambda m: m.get_srcComponent() == 1)
        assert not hb.base_mode & aftc.MAV_MODE_FLAG_SAFETY_ARMED

        # no takeoff item, no LAND: fly takes off (NAV_TAKEOFF) first and lands (NAV_LAND) at the end
        tiny = Square(side=1, height=1, climb_s=2, first_corner_s=2, leg_s=1)
        corners = tuple(it for it in square_mission(square=tiny) if it.command != aftc.MAV_CMD_NAV_TAKEOFF)
        write_mission(plan, corners, format="wpl", home=Home())
        r = run_aftc("fly", "--connect", api(s), "--mission", plan, "--takeoff-alt", "1", "--timeout", "40", timeout=60)
        assert r.returncode == 0, (r.stdout, r.stderr)
        steps = [ln.split(" after ")[0] for ln in r.stdout.splitlines()]
        assert steps[-4:] == ["armed, taking off to 1 m", "mission started", "mission finished",
                              "landed and disarmed"], r.stdout
        assert "vehicle: Mission finished, holding" in r.stderr

        # a mission the vehicle cannot fly: its refusal and reason, exit 1
        bad = items + (dataclasses.replace(items[2], seq=n),)      # a waypoint after the LAND
        assert s.upload(bad) == aftc.MAV_MISSION_ACCEPTED
        r = run_aftc("fly", "--connect", api(s), "--timeout", "20")
        one_error_line(r, 1, "aftc fly: failed: mission start DENIED: ")
        assert f"mission item {n}" in r.stderr.splitlines()[-1]
        # no mission at all: a user error
        s.conn.mav.mission_clear_all_send(s.sysid, 1, aftc.MAV_MISSION_TYPE_MISSION)
        assert s.recv("MISSION_ACK") is not None
        r = run_aftc("fly", "--connect", api(s), "--timeout", "20")
        one_error_line(r, 2, "vehicle 1 has no mission")


@pytest.mark.alone
def test_fly_fails_when_the_vehicle_disarms_in_flight(tmp_path):
    items = square_mission(square=SMALL_SQUARE)                 # no LAND: fly would land it
    with sitl(tmp_path, ap_args=("--param", "MIS_STEPS=1")) as s:
        assert s.upload(items) == aftc.MAV_MISSION_ACCEPTED
        fly = subprocess.Popen(aftc_cmd("fly", "--connect", api(s), "--timeout", "40"), cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert s.recv("LOCAL_POSITION_NED", timeout=20, cond=lambda m: m.z < -1.5) is not None
            assert s.command(aftc.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196) == aftc.MAV_RESULT_ACCEPTED
            out, err = fly.communicate(timeout=20)
        finally:
            fly.kill()
        assert fly.returncode == 1, (out, err)
        last = err.strip().splitlines()[-1]
        assert last.startswith("aftc fly: failed: ") and ("disarmed in flight" in last or "crashed" in last), err


@pytest.mark.alone
def test_fault_inject_both_routes_clear_and_watch_in_hover(tmp_path):
    with sitl(tmp_path) as s:
        s.heartbeat()
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 2.0) == aftc.MAV_RESULT_ACCEPTED
        assert s.recv("LOCAL_POSITION_NED", timeout=30, cond=lambda m: m.z < -1.9) is not None
        watch = subprocess.Popen(aftc_cmd("fault", "watch", "--duration", "3", "--connect", api(s)), cwd=ROOT,
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert "watching the faults of vehicle 1" in watch.stderr.readline()   # it heard the vehicle
            r = run_aftc("fault", "inject", "--motor", "2", "--loss", "0.4", "--in", "0.5", "--connect", api_out(s))
            assert r.returncode == 0, r.stderr
            assert r.stdout.strip() == "fault injected: motor 2 loss 40% (loe) in 0.5 s: ACCEPTED"
            truth = s.recv("AFTC_PLANT_TRUTH", timeout=10, cond=lambda m: m.effectiveness[1] < 0.99)
            assert truth is not None and math.isclose(truth.effectiveness[1], 0.6, abs_tol=1e-6)
            out, err = watch.communicate(timeout=15)
        finally:
            watch.kill()
        assert watch.returncode == 0, err
        lines = out.splitlines()
        status = [ln for ln in lines if " loss " in ln and "reconfig addition" in ln]
        assert any("no fault" in ln for ln in status) and any("isolated 2" in ln for ln in status), out
        assert any("vehicle CRITICAL: Motor 2 loss" in ln and "detected" in ln for ln in lines), out
        assert 2 <= len(status) <= 3 * 2 * 3, out                  # thinned to ~2 Hz (+ changes)

        r = run_aftc("fault", "clear", "--connect", api(s))
        assert r.returncode == 0 and r.stdout.strip() == "faults cleared: all motors: ACCEPTED", r.stderr
        assert s.recv("AFTC_PLANT_TRUTH", timeout=10, cond=lambda m: min(m.effectiveness) == 1.0) is not None

        # the standard route: MAV_CMD_INJECT_FAILURE, a stuck rotor, then OK to clear it
        r = run_aftc("fault", "inject", "--motor", "3", "--loss", "1", "--type", "stuck", "--via", "inject-failure",
                 "--connect", api(s))
        assert r.returncode == 0 and r.stdout.strip() == "fault injected: motor 3 stuck now: ACCEPTED", r.stderr
        assert s.recv("AFTC_PLANT_TRUTH", timeout=10, cond=lambda m: m.stuck_mask == 0b100) is not None
        r = run_aftc("fault", "clear", "--motor", "3", "--via", "inject-failure", "--connect", api(s))
        assert r.returncode == 0 and r.stdout.strip() == "faults cleared: motor 3: ACCEPTED", r.stderr
        assert s.recv("AFTC_PLANT_TRUTH", timeout=10, cond=lambda m: m.stuck_mask == 0) is not None

        # refused: the reason and exit 1
        assert s.set_param("SYS_FAILURE_EN", 0) == 0
        r = run_aftc("fault", "inject", "--motor", "1", "--type", "off", "--via", "inject-failure", "--connect", api(s))
        one_error_line(r, 1, "aftc fault: fault not injected: motor 1 off now: DENIED: ")
        assert "SYS_FAILURE_EN = 0" in r.stderr.splitlines()[-1]


def vehicle_reports(s, kinds: tuple[str, ...], until_s: float, texts: list[str], wall_timeout_s: float):
    """Our vehicle's messages of `kinds` and LOCAL_POSITION_NED, up to and including the first
    LOCAL_POSITION_NED at vehicle time >= until_s; the STATUSTEXTs meanwhile go to texts.
    Bounded by wall_timeout_s; heartbeats sent, so the ground station stays alive (no GCS-loss
    failsafe)."""
    deadline = time.monotonic() + wall_timeout_s
    beat = 0.0
    while time.monotonic() < deadline:
        if time.monotonic() - beat > 0.5:
            s.heartbeat()
            beat = time.monotonic()
        m = s.recv([*kinds, "LOCAL_POSITION_NED", "STATUSTEXT"], timeout=5.0)
        assert m is not None, "the vehicle stopped reporting"
        if m.get_type() == "STATUSTEXT":
            texts.append(m.text)
            continue
        yield m
        if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms * 1e-3 >= until_s:
            return
    raise AssertionError(f"vehicle time did not reach {until_s} s within {wall_timeout_s} s")


def altitudes(s, until_s: float, wall_timeout_s: float = 60.0) -> tuple[np.ndarray, list[str]]:
    """(vehicle time s, altitude m) of LOCAL_POSITION_NED up to vehicle time until_s, and the
    STATUSTEXTs seen meanwhile (vehicle_reports)."""
    texts: list[str] = []
    rows = [(m.time_boot_ms * 1e-3, -m.z) for m in vehicle_reports(s, (), until_s, texts, wall_timeout_s)]
    return np.array(rows), texts


@pytest.mark.alone
def test_a_6dof_vehicle_picks_up_a_payload_through_the_cli_and_keeps_flying(tmp_path):
    """1 kg (the airframe's own mass) 10 cm forward, 5 cm left and 10 cm below, picked up in a
    2 m hover: the autopilot is not told; its residual detector takes the weight as the thrust
    scale (a uniform deficit, no motor isolated) and the allocation adapts to it. Measured:
    the altitude dips 38 mm about 0.44 s after the pick-up and climbs back (2.0005 m 9-10 s
    after), tilts < 0.04 rad while its rotors take the shifted CoM. The pick-up is timed 8 s
    of vehicle time ahead; a lockstep vehicle, 10-20x faster than the clock, may pass that
    while the CLI starts on a loaded machine, and the plant then picks it up at once (the
    schedule's exactness: tests/unit/sim_bridge/plant/test_payload.py)."""
    with sitl(tmp_path, sim_args=("--plant", "6dof", "--sensors", "ideal")) as s:
        s.heartbeat()
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 2.0) == aftc.MAV_RESULT_ACCEPTED
        m = s.recv("LOCAL_POSITION_NED", timeout=30, cond=lambda m: m.z < -1.99)
        assert m is not None
        t_pick = math.ceil(m.time_boot_ms * 1e-3) + 8.0
        r = run_aftc("fault", "payload", "--mass", "1", "--offset", "0.1,0.05,-0.1", "--at", t_pick,
                     "--connect", api_out(s))
        assert r.returncode == 0, r.stderr
        assert r.stdout.strip() == f"payload 1 kg at 0.1,0.05,-0.1 m at t={t_pick:g} s: sent: ACCEPTED"
        alt, texts = altitudes(s, t_pick + 12.0)   # to 10 s after a pick-up up to 2 s late
        r = run_aftc("fault", "payload", "--mass", "0.5", "--connect", api_out(s))
        one_error_line(r, 1, "payload 0.5 kg at 0,0,0 m now refused: DENIED: AFTC_PAYLOAD: already carrying a payload of 1 kg")
    t_sent = t_pick
    t_pick = plant_time(texts, "Plant: payload 1 kg picked up at (0.1, 0.05, -0.1) m FLU at ")
    assert t_sent <= t_pick < t_sent + 2.0, (t_sent, t_pick)
    before = alt[(alt[:, 0] > t_pick - 2) & (alt[:, 0] < t_pick), 1]
    after = alt[alt[:, 0] >= t_pick]
    low = after[np.argmin(after[:, 1])]
    late = after[after[:, 0] >= t_pick + 9.0, 1]
    print(f"payload: altitude {before.mean():.4f} m before, lowest {low[1]:.4f} m at +{low[0] - t_pick:.2f} s, "
          f"{late.mean():.4f} m 9-10 s after")
    assert abs(before.mean() - 2.0) < 0.005
    assert 0.01 < 2.0 - low[1] < 0.05 and low[0] - t_pick < 1.0           # it dips, within a second
    assert late.min() > low[1] + 0.005 and abs(late.mean() - 2.0) < 0.015   # and climbs back


def estimator_until(s, until_s: float, wall_timeout_s: float = 120.0) -> tuple[list, list[str]]:
    """(vehicle time s, flags, pos_horiz_accuracy) of ESTIMATOR_STATUS up to vehicle time until_s
    (the time of the LOCAL_POSITION_NED before each), and the STATUSTEXTs (vehicle_reports)."""
    rows, texts, t = [], [], None
    for m in vehicle_reports(s, ("ESTIMATOR_STATUS",), until_s, texts, wall_timeout_s):
        if m.get_type() == "LOCAL_POSITION_NED":
            t = m.time_boot_ms * 1e-3
        elif t is not None:
            rows.append((t, m.flags, m.pos_horiz_accuracy))
    return rows, texts


@pytest.mark.alone
def test_gps_outage_through_the_cli_shows_in_the_estimator_and_recovers(tmp_path):
    """On realistic sensors (6-DOF), `aftc fault gps --off` in a 2 m hover: the plant stops
    sending HIL_GPS, the EKF's horizontal accuracy grows and after its 5 s aiding timeout
    (EKF_NOAID_TOUT) ESTIMATOR_STATUS drops EST_POS_HORIZ_ABS; `--on` brings it back. The
    autopilot's GPS-loss failsafe has meanwhile landed the vehicle on dead reckoning."""
    horiz_abs = aftc.ESTIMATOR_POS_HORIZ_ABS
    with sitl(tmp_path, sim_args=("--plant", "6dof", "--sensors", "realistic", "--world-seed", "5")) as s:
        s.heartbeat()
        deadline = time.monotonic() + 120.0
        while s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, 2.0) != aftc.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < deadline, "the estimator did not converge"
            time.sleep(0.2)
        m = s.recv("LOCAL_POSITION_NED", timeout=60, cond=lambda m: m.z < -1.9)
        assert m is not None
        before, _ = estimator_until(s, m.time_boot_ms * 1e-3 + 2.0)
        r = run_aftc("fault", "gps", "--off", "--connect", api_out(s))
        assert r.returncode == 0 and r.stdout.strip() == "GPS off: sent: ACCEPTED", r.stderr
        during, texts, t_off = until_plant_says(s, before[-1][0], "Plant: GPS off (no fixes delivered) at ", 12.0)
        r = run_aftc("fault", "gps", "--on", "--connect", api_out(s))
        assert r.returncode == 0 and r.stdout.strip() == "GPS on: sent: ACCEPTED", r.stderr
        after, texts_after, t_on = until_plant_says(s, during[-1][0], "Plant: GPS back at ", 5.0)
        last = s.recv("LOCAL_POSITION_NED", timeout=5.0)
    assert all(f & horiz_abs for _, f, _ in before)
    acc0 = max(a for _, _, a in before)
    lost = [t for t, f, _ in during if not f & horiz_abs]
    acc_max = max(a for _, _, a in during)
    back = [t for t, f, _ in after if f & horiz_abs and t > t_on]
    assert lost and back, (during, after)
    print(f"GPS outage ({t_off:.3f} s to {t_on:.3f} s): accuracy {acc0:.2f} m before, {acc_max:.2f} m at most; "
          f"EST_POS_HORIZ_ABS lost {lost[0] - t_off:.2f} s after the plant's off, back {back[0] - t_on:.2f} s "
          f"after its on; accuracy {after[-1][2]:.2f} m {after[-1][0] - t_on:.1f} s after; altitude {-last.z:.2f} m")
    assert acc0 < 1.0 and acc_max > 2 * acc0
    assert 4.5 < lost[0] - t_off < 5.0 + 0.6    # 5 s aiding timeout from the last fix fused (<= 0.2 s before)
    assert back[0] - t_on < 0.6 + 0.4 and after[-1][2] < 1.5   # the next fix (0.2 s + 0.12 s late), 2 Hz
    # the GPS-loss failsafe (FS_GPS_TIMEOUT 3 s, FS_GPS_ACTION land) acted on the long outage
    assert any("GPS lost" in t for t in texts), texts
    assert -last.z < 0.5, -last.z                            # landed on dead reckoning


def until_plant_says(s, t_from: float, prefix: str, then_s: float) -> tuple[list, list[str], float]:
    """estimator_until from vehicle time t_from until the plant's STATUSTEXT `prefix T s` has
    come and then_s more: the rows, the texts, T. (The messages read may be a backlog: a
    lockstep vehicle runs ahead while a CLI starts, and the socket holds what came meanwhile.)"""
    rows, texts = [], []
    deadline = time.monotonic() + 120.0
    while not any(x.startswith(prefix) for x in texts):
        assert time.monotonic() < deadline, (prefix, texts)
        more, said = estimator_until(s, (rows[-1][0] if rows else t_from) + 1.0)
        rows, texts = rows + more, texts + said
    t = plant_time(texts, prefix)
    more, said = estimator_until(s, t + then_s)
    return rows + more, texts + said, t


def plant_time(texts: list[str], prefix: str) -> float:
    """The simulated time of the plant's STATUSTEXT `prefix T s`."""
    found = [float(x[len(prefix):].removesuffix(" s")) for x in texts if x.startswith(prefix)]
    assert len(found) == 1, (prefix, texts)
    return found[0]
