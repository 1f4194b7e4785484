"""`aftc sitl` and `aftc plot` as the issue asks: the paper's helix flown across the three
processes matches the offline run of the analytic helix, three vehicles at once each
report their own fault, a user's mistakes and Ctrl-C end cleanly, and a log recorded
by MAVProxy plots.

Instances: every `aftc sitl` here runs with the hidden --first-instance at 60 or above.
Its ports (API 14540+N, local 14580+N / 18570+N, HIL 4560+N) are then clear of every
port of instances 0-15 that a developer may run meanwhile (instance 40's API port would
be instance 0's 14580). The ground stations' 14550 is only sent to, never bound.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from firmware_py.frames import Home
from firmware_py.mavlink import ports
from firmware_py.mavlink.dialect import aftc
from firmware_py.mavlink.mission import MissionItem
from gcs_scripts.cli.main import main
from gcs_scripts.link.connection import connect, use_dialect
from gcs_scripts.logs.series import read_flight
from gcs_scripts.logs.metrics import clean_json, record_summary
from gcs_scripts.link.mission_files import write_mission
from gcs_scripts.sitl.processes import start_vehicle
from mavproxy_session import start_mavproxy, write_wpl
from sim_bridge.plant.faults import MotorFault
from sim_bridge.runners.offline import SimConfig, simulate
from sitl import PAPER_WORLD, ROOT, free_ports

FIGURES = {"path3d", "attitude", "height", "controls", "rotors", "fault_estimate"}
HELIX_INSTANCE = 60
FLEET_INSTANCE = 61                  # 61, 62, 63
ERROR_INSTANCE = 64
PORT_INSTANCE = 65
SIGNAL_INSTANCE = 66                 # 66, 67, 68
MAVPROXY_INSTANCE = 69               # on free ports; only its system id comes from it
UNFLYABLE_INSTANCE = 70
RT_INSTANCE = 71
CRASH_INSTANCE = 72
REAL_WORLD_INSTANCE = 73


# What the `aftc` console script runs (as `python -m gcs_scripts` does).
AFTC = [sys.executable, "-c", "import sys; from gcs_scripts.cli.main import main; sys.exit(main())"]


def run_aftc(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*AFTC, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def sitl_processes(instance: int) -> list[str]:
    """aftc-sim / aftc-autopilot processes of an instance still running (from `ps`; -ww: a pipe
    would cut the lines at 80 columns, before the --instance of a long install path)."""
    out = subprocess.run(["ps", "-ww", "-eo", "pid,args"], capture_output=True, text=True, timeout=10).stdout
    rx = re.compile(rf"(sim_bridge\.hil\.sim_process|firmware_py\.autopilot|aftc-sim|aftc-autopilot)"
                    rf".*--instance {instance}(\s|$)")
    return [line.strip() for line in out.splitlines()[1:] if rx.search(line)]


def no_strays(instances, wait_s: float = 3.0) -> list[str]:
    deadline = time.monotonic() + wait_s
    while True:
        left = [p for i in instances for p in sitl_processes(i)]
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.2)


def pymavlink_messages(path: Path) -> list:
    """Every message pymavlink's own log reader (what MAVProxy and mavlogdump use) finds."""
    use_dialect()
    log = mavutil.mavlink_connection(str(path))
    out = []
    try:
        while (m := log.recv_match()) is not None:
            if m.get_type() != "BAD_DATA":
                out.append(m)
    finally:
        log.close()
    return out


def key_tree(d):
    """The nested keys of a summary (values dropped)."""
    return {k: key_tree(v) if isinstance(v, dict) else None for k, v in d.items()}


def short_mission(hold_s: float = 1.0, east: float = 1.0, up: float = 1.2) -> tuple[MissionItem, ...]:
    """Take off, fly east, hold, land: about 9 s of flight (FDI is armed from about 2 s:
    FDI_MIN_ALT 0.5 m, then FDI_ARM_DELAY 1 s)."""
    home = Home()
    frame = aftc.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def item(seq, command, east, up, p1=0.0):
        lat, lon, _ = home.to_global(east, 0.0, up)
        return MissionItem(seq, frame, command, 0, 1, p1, 0.0, 0.0, math.nan,
                           int(round(lat * 1e7)), int(round(lon * 1e7)), float(up))
    return (item(0, aftc.MAV_CMD_NAV_TAKEOFF, 0.0, up),
            item(1, aftc.MAV_CMD_NAV_WAYPOINT, east, up, p1=hold_s),
            item(2, aftc.MAV_CMD_NAV_LAND, east, 0.0))


# ---- 1. the paper's helix over MAVLink against the analytic helix offline -----------------

@pytest.fixture(scope="module")
def helix(tmp_path_factory):
    out = tmp_path_factory.mktemp("sitl_helix")
    t0 = time.monotonic()
    rc = main(["sitl", "--mission", "helix", "--fault", "1:0.55@40", "--lockstep", *PAPER_WORLD,
               "--first-instance", str(HELIX_INSTANCE), "--out", str(out)])
    wall = time.monotonic() - t0
    rec = simulate(SimConfig(trajectory="helix", faults=(MotorFault.parse("1:0.55@40"),), duration_s=100))
    return {"rc": rc, "out": out, "vdir": out / f"vehicle{ports.sysid_of(HELIX_INSTANCE)}",
            "wall": wall, "rec": rec, "offline": record_summary(rec)}


@pytest.mark.timeout(150)
def test_helix_run_writes_every_output(helix):
    assert helix["rc"] == 0
    vdir, sysid = helix["vdir"], ports.sysid_of(HELIX_INSTANCE)
    assert no_strays([HELIX_INSTANCE]) == []
    assert {p.stem.removeprefix("flight_") for p in vdir.glob("flight_*.png")} == FIGURES
    assert all(p.stat().st_size > 10_000 for p in vdir.glob("*.png"))
    log = (vdir / "processes.log").read_text()
    assert "sim: exit 0" in log and "autopilot: exit 0" in log
    report = (helix["out"] / "report.md").read_text()
    assert f"## Vehicle {sysid}: completed (mission finished)" in report
    assert "Faults: 1:0.55@40." in report and "| isolated motor | 1 |" in report
    for link in re.findall(r"!\[[^]]*\]\(([^)]+)\)", report):      # every figure it shows exists
        assert (helix["out"] / link).is_file(), link
    # the summary: the keys of `aftc simulate`'s JSON, all of them, nested too
    summary = json.loads((vdir / "summary.json").read_text())
    offline = clean_json(helix["offline"])
    assert key_tree(summary) == key_tree(offline)
    assert summary["completed"] is True and summary["sim_time_s"] == pytest.approx(100.0, abs=3.0)
    assert summary["scenario"]["trajectory"] == "helix" and summary["scenario"]["faults"] == ["1:0.55@40"]
    assert summary["scenario"]["reconfig"] == offline["scenario"]["reconfig"] == "addition"


@pytest.mark.timeout(150)
def test_helix_log_reads_with_pymavlink_and_mavlogdump(helix):
    path = helix["vdir"] / "flight.tlog"
    sysid = ports.sysid_of(HELIX_INSTANCE)
    msgs = [m for m in pymavlink_messages(path) if m.get_srcSystem() == sysid]
    kinds = {m.get_type() for m in msgs}
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE", "AFTC_FAULT_STATUS", "AFTC_CONTROL",
            "AFTC_PLANT_TRUTH", "STATUSTEXT"} <= kinds
    texts = [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("Motor 1 loss") for t in texts)
    n_pos = sum(m.get_type() == "LOCAL_POSITION_NED" for m in msgs)
    assert n_pos > 100 * 30 * 0.9                         # 30 Hz over 100 s of vehicle time
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--types", "LOCAL_POSITION_NED",
                          str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    kinds = [line.split()[2] for line in out.stdout.splitlines() if len(line.split()) > 2]
    assert kinds.count("LOCAL_POSITION_NED") == n_pos


def _rms(t, err, lo, hi=math.inf):
    """RMS of err over lo <= t < hi, each sample weighted by the time it stands for.

    Weighted, because a log's samples are not evenly spaced in vehicle time: telemetry runs
    on the autopilot's link time, max(vehicle, wall) elapsed, so where a lockstep run is
    slowed below real time (a loaded machine) the streams sample it more densely. A plain
    mean moved with the machine's load (the same lockstep flight: 5.74 mm after the fault
    unloaded, 5.27 mm under load; weighted, 5.74 mm both); metrics.summarize weights too.
    """
    w = np.gradient(t)
    sel = (t >= lo) & (t < hi)
    return float(np.sqrt(np.sum(w[sel] * err[sel] ** 2) / np.sum(w[sel])))


@pytest.mark.timeout(150)
def test_helix_figures_match_the_offline_analytic_helix(helix):
    """Within 5 % of the offline run of the analytic helix, where 5 % means something.

    The SITL vehicle flies the helix as a mission, 10-degree waypoints joined by a path
    that starts from rest and stops at the end; offline flies eqs (41)-(43) themselves,
    which start at 1 m/s from a vehicle resting on the ground. Both track the same curve
    to a fraction of a millimetre between the two transients, and the fault (at 40 s,
    far from either end) hits both alike:
    - after the fault: the RMS (40 s to the end, and 40-60 s) and the peak position errors
      are the fault's transient (~6 mm RMS, ~29 mm peak), the same in both: relative 5 %;
    - before the fault the summaries' RMS differ by design (offline ~5 cm, nearly all of it
      the analytic reference's start at full speed; SITL a few mm): compared over 10-40 s,
      where both are ~0.3 mm, set by the controller's lag on the curve and by how the
      waypoint path approximates it. Relative 5 % of 0.3 mm would test float32 telemetry
      and the spline, not the flight: absolute 0.2 mm;
    - detection (time, delay) and the loss estimate one second after onset: relative 5 %;
      the isolated motor exactly; final losses: the faulty motor's relative 5 %, the
      healthy motors' are ~0 (relative meaningless): absolute 0.01.
    """
    sitl = json.loads((helix["vdir"] / "summary.json").read_text())
    off = helix["offline"]
    st, ot = sitl["tracking"], off["tracking"]
    sf, of = sitl["fault_estimate"], off["fault_estimate"]
    rel = 0.05
    s = read_flight(helix["vdir"] / "flight.tlog").series
    rec = helix["rec"]
    sitl_err = np.linalg.norm(s.pos - s.pos_ref, axis=1)
    off_err = np.linalg.norm(rec.x[:, 0][:, [0, 2, 4]] - rec.ref[:, 0, :3], axis=1)
    onset = 40.0
    # the summary's figures are those of the log's series, time-weighted (see _rms)
    assert st["rms_pos_err_after_fault_m"] == pytest.approx(_rms(s.t, sitl_err, onset), rel=1e-9)
    assert st["rms_pos_err_after_fault_m"] == pytest.approx(ot["rms_pos_err_after_fault_m"], rel=rel)
    assert _rms(rec.t, off_err, onset) == pytest.approx(ot["rms_pos_err_after_fault_m"], rel=1e-3)

    assert _rms(s.t, sitl_err, onset) == pytest.approx(ot["rms_pos_err_after_fault_m"], rel=rel)
    assert _rms(s.t, sitl_err, onset, 60.0) == pytest.approx(_rms(rec.t, off_err, onset, 60.0), rel=rel)
    assert st["max_pos_err_after_fault_m"] == pytest.approx(ot["max_pos_err_after_fault_m"], rel=rel)
    before_sitl, before_off = _rms(s.t, sitl_err, 10.0, onset), _rms(rec.t, off_err, 10.0, onset)
    assert before_off < 1e-3 and before_sitl == pytest.approx(before_off, abs=2e-4)
    assert st["rms_pos_err_before_fault_m"] < 0.02 < ot["rms_pos_err_before_fault_m"]   # the two starts

    assert sf["isolated_motor"] == of["isolated_motor"] == 1
    assert sf["faulty_motor"] == 1 and sf["true_loss"] == pytest.approx(0.55)
    assert sf["detected_at_s"] == pytest.approx(of["detected_at_s"], rel=rel)
    assert sf["detection_delay_s"] == pytest.approx(of["detection_delay_s"], rel=rel)
    assert sf["loss_at_onset_plus_1s"] == pytest.approx(of["loss_at_onset_plus_1s"], rel=rel)
    assert sf["final_loss"][0] == pytest.approx(of["final_loss"][0], rel=rel)
    assert sf["final_loss"][1:] == pytest.approx(of["final_loss"][1:], abs=0.01)


# ---- 2. three vehicles at once ---------------------------------------------------------------

@pytest.mark.timeout(150)
def test_three_vehicles_each_report_their_own_fault(tmp_path):
    mission = tmp_path / "short.txt"
    write_mission(mission, short_mission(), format="wpl")
    faults = {0: (1, 0.55, 3.0), 1: (2, 0.3, 3.5), 2: (3, 0.2, 4.0)}
    out = tmp_path / "fleet"
    args = ["sitl", "--instances", "3", "--first-instance", str(FLEET_INSTANCE), "--mission", str(mission),
            "--max-time", "60", "--out", str(out), *PAPER_WORLD]
    for k, (motor, loss, onset) in faults.items():
        args += ["--fault", f"{k}={motor}:{loss}@{onset:g}"]
    t0 = time.monotonic()
    assert main(args) == 0
    wall = time.monotonic() - t0
    instances = [FLEET_INSTANCE + k for k in faults]
    assert no_strays(instances) == []
    report = (out / "report.md").read_text()
    assert "3 vehicle(s)" in report
    for k, (motor, loss, onset) in faults.items():
        sysid = ports.sysid_of(FLEET_INSTANCE + k)
        vdir = out / f"vehicle{sysid}"
        s = json.loads((vdir / "summary.json").read_text())
        fe = s["fault_estimate"]
        assert s["completed"] is True, s["end_reason"]
        assert s["sim_time_s"] > onset + 2.0
        assert fe["faulty_motor"] == motor and fe["true_loss"] == pytest.approx(loss)   # its own fault...
        assert fe["isolated_motor"] == motor                                           # ...found on its motor
        assert 0 < fe["detection_delay_s"] < 0.5
        assert fe["final_loss"][motor - 1] == pytest.approx(loss, abs=0.05)
        assert max(abs(v) for j, v in enumerate(fe["final_loss"]) if j != motor - 1) < 0.05
        assert s["scenario"]["faults"] == [f"{motor}:{loss:g}@{onset:g}"]
        assert {p.stem.removeprefix("flight_") for p in vdir.glob("flight_*.png")} == FIGURES
        # its log holds its own vehicle only
        flight = read_flight(vdir / "flight.tlog")
        assert flight.sysid == sysid and [f[1] for f in flight.faults] == [motor]
        section = report.split(f"## Vehicle {sysid}:")[1].split("## Vehicle")[0]
        assert section.startswith(" completed (mission finished)")
        assert f"Faults: {motor}:{loss:g}@{onset:g}." in section and f"| isolated motor | {motor} |" in section
    print(f"three vehicles: {wall:.1f} s wall")


@pytest.mark.timeout(180)
def test_the_helix_through_a_fault_in_the_real_world_tracks_and_reports_against_the_plants_truth(tmp_path, capsys):
    """Issue 14's tracking target, lockstep over MAVLink: the paper's helix and its fault (motor 1,
    55 % at 40 s, at the plant alone) in the real world (6-DOF, sensors through the EKF, the
    realistic airframe draw, moderate turbulence). The figures are the plant's ground truth
    (HIL_STATE_QUATERNION, relayed to the log), as offline figures plot the truth; the
    telemetry's state, the autopilot's estimate, is compared with it (estimate_error) and with
    the reference (the control's error as the autopilot sees it: <= 0.3 m after the fault;
    the truth's adds the estimator's GPS drift, docs/reproduction.md)."""
    out = tmp_path / "out"
    assert main(["sitl", "--mission", "helix", "--fault", "1:0.55@40", "--lockstep",
                 "--first-instance", str(REAL_WORLD_INSTANCE), "--max-time", "200", "--out", str(out),
                 "--plant", "6dof", "--sensors", "realistic", "--uncertainty", "realistic",
                 "--turbulence", "moderate", "--world-seed", "1"]) == 0
    vdir = out / f"vehicle{ports.sysid_of(REAL_WORLD_INSTANCE)}"
    flight = read_flight(vdir / "flight.tlog")
    assert flight.sources["pos"] == flight.sources["att"] == "HIL_STATE_QUATERNION"
    s, est = flight.series, flight.estimate
    assert est is not None and s.pos.shape == est.pos.shape
    d = np.linalg.norm(s.pos - est.pos, axis=1)
    assert 0.0 < np.median(d) < 1.0                       # the truth, not the estimate, and near it
    summary = json.loads((vdir / "summary.json").read_text())
    e, tracking, fe = summary["estimate_error"], summary["tracking"], summary["fault_estimate"]
    print("SITL estimate against the plant's truth:", e, "tracking:", tracking)
    assert 0.0 < e["attitude_deg"] < 1.0 and 0.0 < e["position_horizontal_m"] < 0.5      # measured 0.38°, 0.20 m
    assert summary["completed"] and fe["isolated_motor"] == 1 and 0.0 < fe["detection_delay_s"] < 0.5
    assert abs(fe["final_loss"][0] - 0.55) < 0.05
    assert tracking["rms_est_pos_err_after_fault_m"] <= 0.3
    assert tracking["rms_pos_err_after_fault_m"] < 0.6
    assert any(text.startswith("Level calibration: accel bias") for _, _, text in flight.texts)
    # the time budget, the command's last line: its parts add up to the whole
    line = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("time:")][-1]
    m = re.fullmatch(r"time: ([0-9.]+) s in all: flight ([0-9.]+) s, start-up and shut-down ([0-9.]+) s, "
                     r"report ([0-9.]+) s", line)
    assert m, line
    total, *parts = map(float, m.groups())
    assert total == pytest.approx(sum(parts), abs=0.15) and parts[0] > 0.1


# ---- 3. a user's mistakes, a port in use, Ctrl-C ------------------------------------------

def _bad_mission(tmp_path: Path) -> Path:
    """A WPL file whose line 3 (the takeoff) names its command instead of numbering it."""
    good, bad = tmp_path / "good.txt", tmp_path / "bad.txt"
    write_mission(good, short_mission())
    rows = good.read_text().splitlines()                    # header, home, takeoff, ...
    assert "\t22\t" in rows[2]
    rows[2] = rows[2].replace("\t22\t", "\tTAKEOFF\t")
    bad.write_text("\n".join(rows) + "\n")
    return bad


@pytest.mark.timeout(120)
@pytest.mark.parametrize("args,needle", [
    pytest.param(["--mission", "{bad}"], r"bad\.txt: line 3: COMMAND", id="bad-line"),
    pytest.param(["--mission", "{tmp}/nowhere.txt"], r"nowhere\.txt: cannot read: No such file", id="no-file"),
    pytest.param(["--mission", "{empty}"], r"empty\.txt: the mission has no items", id="empty-mission"),
    pytest.param(["--fault", "5:0.3@10"], r"--fault: motor must be 1-4, got 5", id="motor-5"),
    pytest.param(["--fault", "1:1.5@10"], r"--fault: loss must be", id="loss-1.5"),
    pytest.param(["--instances", "0"], r"--instances must be within 1\.\.16", id="instances-0"),
    pytest.param(["--fault", "3=1:0.3@10"], r"--fault 3=\.\.\.: there are instances 0\.\.0", id="fault-instance"),
    pytest.param(["--instances", "11", "--first-instance", "0"], r"vehicle 11's API link would be UDP 14550",
                 id="api-port-14550"),
    pytest.param(["--speedup", "0"], r"--speedup must be within", id="speedup-0"),
    pytest.param(["--rt"], r"--rt is for real time", id="rt-in-lockstep"),
    pytest.param(["--param", "MIS_SPEED"], r"--param 'MIS_SPEED': expected NAME=VALUE", id="param-no-value"),
])
def test_mistakes_give_one_clear_line(tmp_path, args, needle):
    empty = tmp_path / "empty.txt"
    empty.write_text("QGC WPL 110\n")
    args = [a.format(bad=_bad_mission(tmp_path), tmp=tmp_path, empty=empty) for a in args]
    out = tmp_path / "out"
    r = run_aftc("sitl", "--first-instance", str(ERROR_INSTANCE), "--out", str(out), *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith(("aftc: error: ", "aftc sitl: error: ")) and re.search(needle, last), r.stderr
    assert not (out / "report.md").exists()                  # refused before anything started
    assert no_strays([ERROR_INSTANCE], wait_s=0) == []


@pytest.mark.timeout(120)
@pytest.mark.parametrize("base,needle", [
    pytest.param(ports.API_PORT, r"cannot listen on its API link 127\.0\.0\.1:{port}: Address already in use",
                 id="api-link"),                     # where aftc sitl hears the vehicle
    pytest.param(ports.LOCAL_API_PORT, r"aftc-autopilot \(instance \d+\) exited: aftc-autopilot: cannot bind "
                 r"127\.0\.0\.1:{port}: Address already in use", id="autopilot-api-bind"),
    pytest.param(ports.HIL_PORT, r"aftc-autopilot \(instance \d+\) exited: aftc-autopilot: cannot bind "
                 r"127\.0\.0\.1:{port}: Address already in use", id="hil"),
])
def test_a_port_in_use_is_a_clear_failure(tmp_path, base, needle):
    port = base + PORT_INSTANCE
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)       # no SO_REUSEADDR: nobody else binds it
    try:
        taken.bind(("127.0.0.1", port))
        t0 = time.monotonic()
        r = run_aftc("sitl", "--first-instance", str(PORT_INSTANCE), "--out", str(tmp_path / "out"))
        wall = time.monotonic() - t0
    finally:
        taken.close()
    assert r.returncode == 1 and "Traceback" not in r.stderr + r.stdout, (r.stdout, r.stderr)
    sysid = ports.sysid_of(PORT_INSTANCE)
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"vehicle {sysid}: FAILED"))
    assert re.search(needle.format(port=port), line), line
    assert wall < 30
    assert no_strays([PORT_INSTANCE]) == []
    assert "FAILED" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.timeout(120)
def test_a_crash_keeps_how_far_the_flight_got(tmp_path):
    """Motor 1 off at 4 s in a 3 m hold (the paper's plant; no recovery for a total loss yet):
    the vehicle crashes, and its line still gives the simulated time it got to and the wall
    time it took, where they once read 0.0 s in 0.0 s."""
    path = tmp_path / "hold.txt"
    write_mission(path, short_mission(hold_s=20.0, up=3.0))
    r = run_aftc("sitl", "--first-instance", str(CRASH_INSTANCE), "--mission", str(path),
                 "--fault", "1:1.0@4:off", "--plant", "paper", "--out", str(tmp_path / "out"))
    assert r.returncode == 1 and "Traceback" not in r.stderr + r.stdout, (r.stdout, r.stderr)
    sysid = ports.sysid_of(CRASH_INSTANCE)
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"vehicle {sysid}: FAILED"))
    m = re.search(r"crashed at t = ([\d.]+) s\), ([\d.]+) s simulated in ([\d.]+) s", line)
    assert m, line
    t_crash, simulated, wall = map(float, m.groups())
    assert 4.0 < t_crash < 15.0 and simulated == t_crash and wall > 0.0, line
    assert no_strays([CRASH_INSTANCE]) == []


@pytest.mark.timeout(120)
def test_a_mission_the_vehicle_will_not_fly_says_why(tmp_path):
    """A file that reads but that the vehicle refuses to fly (a waypoint after the LAND, which
    disarms): exit 1 and the vehicle's own reason on the vehicle's line."""
    items = short_mission()
    extra = MissionItem(3, items[1].frame, aftc.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, math.nan,
                        items[1].x, items[1].y, 1.5)
    path = tmp_path / "after_land.txt"
    write_mission(path, items + (extra,))
    r = run_aftc("sitl", "--first-instance", str(UNFLYABLE_INSTANCE), "--mission", str(path),
                 "--out", str(tmp_path / "out"))
    assert r.returncode == 1 and "Traceback" not in r.stderr + r.stdout, (r.stdout, r.stderr)
    sysid = ports.sysid_of(UNFLYABLE_INSTANCE)
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith(f"vehicle {sysid}: FAILED"))
    assert "MISSION_START DENIED: " in line and "follows the LAND at item 2" in line, line
    assert no_strays([UNFLYABLE_INSTANCE]) == []


@pytest.mark.timeout(120)
@pytest.mark.parametrize("how", ["ctrl-c", "sigint", "sigterm"])
def test_interrupting_a_run_stops_everything_and_keeps_the_log(tmp_path, how):
    """Ctrl-C at a terminal signals the whole process group (aftc, aftc-sim, aftc-autopilot);
    `kill -INT` / `kill` signal aftc alone. Either way: out within seconds, exit 130, the
    processes gone, and the log so far readable."""
    instance = SIGNAL_INSTANCE + ["ctrl-c", "sigint", "sigterm"].index(how)
    out = tmp_path / "out"
    tlog = out / f"vehicle{ports.sysid_of(instance)}" / "flight.tlog"
    proc = subprocess.Popen([*AFTC, "sitl", "--mission", "helix", *PAPER_WORLD,
                             "--first-instance", str(instance), "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (tlog.exists() and tlog.stat().st_size > 200_000) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        assert tlog.exists() and tlog.stat().st_size > 200_000, "the flight never started"
        assert sitl_processes(instance), "no processes to stop"
        t0 = time.monotonic()
        if how == "ctrl-c":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT if how == "sigint" else signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=20)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    assert proc.returncode == 130, (proc.returncode, stderr[-2000:])
    assert took < 8, f"{took:.1f} s to stop"
    assert "Traceback" not in stderr + stdout
    assert stderr.strip().splitlines()[-1] == "aftc: interrupted"
    assert no_strays([instance]) == []
    msgs = pymavlink_messages(tlog)
    sysid = ports.sysid_of(instance)
    assert sum(m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == sysid for m in msgs) > 50
    flight = read_flight(tlog)                    # and it still plots
    assert flight.sysid == sysid and flight.sim_time_s > 1.0


def _may_set_fifo() -> bool:
    child = subprocess.Popen(["sleep", "5"])
    try:
        os.sched_setscheduler(child.pid, os.SCHED_FIFO, os.sched_param(1))
        return True
    except PermissionError:
        return False
    finally:
        child.kill()
        child.wait(timeout=5)


@pytest.mark.timeout(60)
@pytest.mark.alone
def test_rt_gives_each_process_a_cpu_and_fifo(tmp_path):
    """aftc sitl --speedup 1 --rt: autopilot and plant each pinned to a CPU, different ones
    where there are two, under SCHED_FIFO where the OS allows it (else running, warned)."""
    proc = subprocess.Popen([*AFTC, "sitl", "--speedup", "1", "--rt", "--no-script", *PAPER_WORLD,
                             "--first-instance", str(RT_INSTANCE), "--out", str(tmp_path / "out")],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline, found = time.monotonic() + 30, []
        while len(found) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            found = sitl_processes(RT_INSTANCE)
            time.sleep(0.2)
        assert len(found) == 2, found
        time.sleep(3.0)                         # both past start-up (the kernels loaded)
        cpus, fifo = {}, {}
        for line in sitl_processes(RT_INSTANCE):
            pid = int(line.split()[0])
            kind = "sim" if ("sim_bridge.hil.sim_process" in line or "aftc-sim" in line) else "autopilot"
            cpus[kind] = os.sched_getaffinity(pid)
            if kind == "autopilot":
                assert "--poll-clock" in line, line
            fifo[kind] = os.sched_getscheduler(pid) == os.SCHED_FIFO
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert len(cpus["autopilot"]) == 1 and len(cpus["sim"]) == 1, cpus
    if len(os.sched_getaffinity(0)) >= 2:
        assert cpus["autopilot"] != cpus["sim"], cpus
    assert fifo == ({"autopilot": True, "sim": True} if _may_set_fifo() else {"autopilot": False, "sim": False})
    assert "Traceback" not in out + err
    assert no_strays([RT_INSTANCE]) == []


# ---- 4. aftc plot on MAVProxy's log --------------------------------------------------------

@pytest.mark.timeout(150)
@pytest.mark.alone
def test_plot_of_a_log_recorded_by_mavproxy(tmp_path):
    """MAVProxy flies the short mission (wp load, MISSION_START, arm throttle, a fault by
    `long 52600`), its --logfile is the log; `aftc plot` draws it and sums it up."""
    sysid = ports.sysid_of(MAVPROXY_INSTANCE)
    port_map = dict(zip(("gcs", "gcs_bind", "api", "api_bind", "hil"), free_ports(5)))
    wpl = write_wpl(tmp_path / "short.txt", short_mission(hold_s=4.0, east=1.5, up=1.5))   # no home line
    api = connect(f"udpin:127.0.0.1:{port_map['api']}")         # to know when the plant is there
    mp = start_mavproxy(f"udpin:127.0.0.1:{port_map['gcs']}", sysid, tmp_path / "mavproxy")
    v = start_vehicle(MAVPROXY_INSTANCE, data_dir=tmp_path / "ap", lockstep=True, port_map=port_map, cwd=ROOT,
                      sim_args=PAPER_WORLD)
    try:
        mp.expect(rf"^Detected vehicle {sysid}:1 on link 0", timeout=30)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            m = api.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if m is not None and m.get_srcSystem() == sysid:
                break
        else:
            pytest.fail("the autopilot reports no state from the plant")
        mp.command(f"wp load {wpl}", r"^Got MISSION_ACK: TYPE_MISSION: ACCEPTED", timeout=15)
        # the plant's clock stands still until arming: a fault at 6 s of flight, sent now
        mp.command("long 52600 1 0.55 0 0 6", r"COMMAND_ACK \{command : 52600, result : 0\b", timeout=15)
        mp.command("long MISSION_START", r"^Got COMMAND_ACK: MISSION_START: ACCEPTED")
        armed_at = mp.mark()
        mp.command("arm throttle", r"^Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED")
        mp.expect(r"^AP: Motor 1 loss \d+% detected", timeout=60, since=armed_at)
        mp.expect(r"^AP: Landing detected, disarmed", timeout=60, since=armed_at)
    finally:
        mp.close()
        v.stop()
        api.close()
    assert mp.tlog.stat().st_size > 50_000
    out = tmp_path / "plot"
    assert main(["plot", str(mp.tlog), "--out", str(out)]) == 0
    assert {p.stem.removeprefix("flight_") for p in out.glob("flight_*.png")} == FIGURES
    assert all(p.stat().st_size > 10_000 for p in out.glob("*.png"))
    s = json.loads((out / "summary.json").read_text())
    assert s["completed"] is True
    tr, fe = s["tracking"], s["fault_estimate"]
    assert fe["isolated_motor"] == 1 and fe["faulty_motor"] == 1 and fe["true_loss"] == pytest.approx(0.55)
    assert fe["detected_at_s"] == pytest.approx(6.1, abs=0.1)
    assert fe["final_loss"][0] == pytest.approx(0.55, abs=0.05)
    assert tr["rms_pos_err_before_fault_m"] < 0.05 and tr["max_pos_err_after_fault_m"] < 0.3
    # the positions: up 1.5 m, 1.5 m east, back on the ground (paper frame: x east, y north, z up)
    f = read_flight(mp.tlog)
    assert f.sysid == sysid
    pos = f.series.pos
    assert pos[:, 2].max() == pytest.approx(1.5, abs=0.1)
    assert pos[-1] == pytest.approx([1.5, 0.0, 0.0], abs=0.1)
    assert np.abs(pos[:, 1]).max() < 0.1
