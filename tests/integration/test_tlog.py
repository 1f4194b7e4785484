"""Telemetry logs: the .tlog writer and reader, the recorder, crash safety, pymavlink's
tools on our logs, and a lockstep flight's figures and summary from its log alone."""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from firmware_py.mavlink.dialect import aftc
from gcs_scripts.cli import plot as cmd_plot
from gcs_scripts.logs import metrics
from gcs_scripts.logs import tlog
from gcs_scripts.cli.main import UserError
from gcs_scripts.link.connection import connect, use_dialect
from gcs_scripts.logs.series import LogError, read_flight, series_from_tlog, summary_from_tlog
from sitl import ROOT, sitl

NAN = math.nan
T0 = 1_700_000_000.0          # a plausible wall clock for synthetic logs


def _mav(sysid=1, compid=1, key: bytes | None = None):
    mav = aftc.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = 1
    return mav


def _unknown_frame(msgid: int = 60000, seq: int = 0) -> bytes:
    """A MAVLink 2 frame of an id no dialect knows (its CRC cannot be checked)."""
    payload = b"\x01\x02\x03"
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, seq, 1, 1, msgid & 0xFFFF, msgid >> 16)
    return header + payload + b"\xaa\xbb"


def _sample_frames() -> list[bytes]:
    mav, signed = _mav(), _mav(key=b"k" * 32)
    return [
        aftc.MAVLink_heartbeat_message(2, 0, 0, 0, 3, 3).pack(mav),
        aftc.MAVLink_local_position_ned_message(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3).pack(mav),
        aftc.MAVLink_aftc_fault_status_message(1_000_000, [0, 0.4, 0, 0], [0] * 4, [0] * 6, 1.25, 1, 2, 1).pack(mav),
        aftc.MAVLink_attitude_message(1000, 0.1, -0.2, 0.3, 0, 0, 0).pack(mav, force_mavlink1=True),
        aftc.MAVLink_statustext_message(6, b"hello").pack(signed),
        _unknown_frame(),
    ]


def _write_log(path: Path, frames, links=None) -> None:
    with tlog.TlogWriter(path) as w:
        for i, f in enumerate(frames):
            w.write_frame(f, t_wall=T0 + 0.01 * i, link=(links or [0] * len(frames))[i])


# ------------------------------------------------------------------ format, reader, writer

def test_round_trip_through_our_reader_and_pymavlink(tmp_path):
    frames = _sample_frames()
    links = [0, 0, 0, 3, 0, 1]
    path = tmp_path / "a.tlog"
    _write_log(path, frames, links)
    data = path.read_bytes()
    # the format itself: 8-byte big-endian us (link in the low bits) + the frame, back to back
    assert len(data) == sum(8 + len(f) for f in frames)
    assert struct.unpack(">Q", data[:8])[0] == int(T0 * 1e6) & ~3
    assert data[8:8 + len(frames[0])] == frames[0]

    recs = list(tlog.iter_records(path))
    assert [r.frame for r in recs] == frames
    assert [r.link for r in recs] == links
    assert [r.t_wall for r in recs] == pytest.approx([T0 + 0.01 * i for i in range(len(frames))], abs=5e-6)

    msgs = list(tlog.messages(path))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT", "LOCAL_POSITION_NED", "AFTC_FAULT_STATUS",
                                             "ATTITUDE", "STATUSTEXT", "UNKNOWN_60000"]
    assert msgs[2].loss_estimate[1] == pytest.approx(0.4) and msgs[2].isolated_mask == 2
    assert msgs[4].text == "hello" and msgs[3]._link == 3
    # only some types: the others skipped by id (MAVLink 2 and 1 headers), the rest the same
    some = list(tlog.messages(path, types=frozenset({"ATTITUDE", "STATUSTEXT", "HEARTBEAT"})))
    assert [m.get_type() for m in some] == ["HEARTBEAT", "ATTITUDE", "STATUSTEXT"]
    assert [bytes(m.get_msgbuf()) for m in some] == [bytes(msgs[k].get_msgbuf()) for k in (0, 3, 4)]

    # pymavlink's own reader (mavlogfile, what mavlogdump and MAVProxy use), our dialect
    use_dialect()
    log = mavutil.mavlink_connection(str(path))
    got = []
    while (m := log.recv_match()) is not None:
        got.append((m.get_type(), m._link, round(m._timestamp, 3), bytes(m.get_msgbuf())))
    log.close()
    assert got == [(m.get_type(), m._link, round(m._timestamp, 3), bytes(m.get_msgbuf())) for m in msgs]


def test_truncated_tail_and_corruption_are_survived(tmp_path):
    frames = _sample_frames()[:3] * 3
    path = tmp_path / "b.tlog"
    _write_log(path, frames)
    data = bytearray(path.read_bytes())
    rec0 = 8 + len(frames[0])
    data[rec0 + 8] = 0x00                       # second record's marker destroyed
    data += struct.pack(">Q", int(T0 * 1e6)) + frames[1][:7]      # a half-written last record
    path.write_bytes(bytes(data))
    recs = list(tlog.iter_records(path))
    assert [r.frame for r in recs] == [frames[0]] + frames[2:]
    assert tlog.is_tlog(path)


def test_writer_flushes_while_idle_and_on_close(tmp_path):
    path = tmp_path / "c.tlog"
    w = tlog.TlogWriter(path, flush_interval_s=0.1)
    frame = _sample_frames()[1]
    w.write_frame(frame)               # the first write after open is not yet due
    deadline = time.monotonic() + 2.0
    while path.stat().st_size == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert path.stat().st_size == 8 + len(frame)     # the daemon thread flushed it
    for _ in range(10):
        w.write_frame(frame)
    w.close()
    assert len(list(tlog.iter_records(path))) == 11
    with pytest.raises(ValueError):
        w.write_frame(frame)


_CHILD = r"""
import sys, time
sys.path.insert(0, {root!r})
from firmware_py.mavlink.dialect import aftc
from gcs_scripts.logs.tlog import TlogWriter
mav = aftc.MAVLink(None, srcSystem=1, srcComponent=1)
w = TlogWriter(sys.argv[1])
i = 0
while True:
    w.write_frame(aftc.MAVLink_named_value_int_message(i, b"SEQ", i).pack(mav))
    i += 1
    if i % 200 == 0:
        print(i, time.monotonic(), flush=True)     # CLOCK_MONOTONIC: one clock for both processes
        if sys.argv[2] == "idle" and i == 600:
            time.sleep(60)                  # idle: only the flusher thread can save the last writes
        time.sleep(0.002)
"""


@pytest.mark.parametrize("mode", ["busy", "idle"])
def test_sigkilled_writer_leaves_a_readable_log(tmp_path, mode):
    path = tmp_path / "killed.tlog"
    child = subprocess.Popen([sys.executable, "-c", _CHILD.format(root=str(ROOT)), str(path), mode],
                             stdout=subprocess.PIPE, text=True)
    reported = []                               # (frames written, monotonic time by then)
    try:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and not (reported and reported[-1][0] >= 600):
            line = child.stdout.readline()
            if not line:
                break
            reported.append(tuple(float(v) for v in line.split()))
        assert reported and reported[-1][0] >= 600, "writer did not get going"
        time.sleep(0.7)                         # the writer goes on (busy) or sleeps (idle)
        t_kill = time.monotonic()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=5)
        reported += [tuple(float(v) for v in line.split()) for line in child.stdout]
    finally:
        child.kill()
        child.wait(timeout=5)
        child.stdout.close()
    assert child.returncode == -signal.SIGKILL
    seqs = [m.value for m in tlog.messages(path)]
    assert seqs == list(range(len(seqs))), "not a clean prefix"
    # Written 0.5 s before the writer's last report: it ran on after them for twice its flush
    # interval, so they were flushed. (Counted on the writer's own progress, not on the kill's
    # wall time: on a loaded machine the writer may not run at all in its last half second.)
    last = max(t for _, t in reported)
    must_have = max((n for n, t in reported if t <= min(t_kill, last) - 0.5), default=0)
    assert len(seqs) >= must_have
    if mode == "idle":
        assert len(seqs) == 600
    # pymavlink reads it to the same end
    use_dialect()
    log = mavutil.mavlink_connection(str(path))
    n = 0
    while log.recv_match(type="NAMED_VALUE_INT") is not None:
        n += 1
    log.close()
    assert n == len(seqs)


def test_recorder_keeps_the_exact_frames_received_and_sent(tmp_path):
    port = _free_port()
    conn = connect(f"udpin:127.0.0.1:{port}")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        frames = _sample_frames()
        bad_crc = bytearray(frames[1])
        bad_crc[-1] ^= 0xFF
        datagrams = [frames[0], frames[1] + frames[2], bytes(bad_crc), frames[3], frames[4], frames[5]]
        with tlog.Recorder(conn, tmp_path / "r.tlog") as rec:
            for d in datagrams:
                tx.sendto(d, ("127.0.0.1", port))
            seen, deadline = [], time.monotonic() + 5.0
            while len(seen) < 6 and time.monotonic() < deadline:
                m = conn.recv_match(blocking=True, timeout=0.2)
                if m is not None and m.get_type() != "BAD_DATA":
                    seen.append(m)
            conn.mav.heartbeat_send(aftc.MAV_TYPE_GCS, aftc.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert len(seen) == 6
        recs = list(tlog.iter_records(rec.path))
        assert [r.frame for r in recs if r.link == tlog.LINK_RECEIVED] == frames     # not the bad CRC
        sent = [r for r in recs if r.link == tlog.LINK_SENT]
        assert len(sent) == 1 and rec.sent == 1 and rec.received == 6
        assert not any(isinstance(h, tlog.Recorder) or getattr(h, "__self__", None) is rec
                       for h in conn.message_hooks)                                # detached
        assert conn.mav.send_callback is None
    finally:
        tx.close()
        conn.close()


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_mavlogdump_and_mavexplorer_read_our_log(tmp_path):
    path = tmp_path / "d.tlog"
    _write_log(path, _sample_frames())
    # mavlogdump knows only pymavlink's dialects (ardupilotmega by default): the standard
    # messages dump decoded, ours as UNKNOWN_<id> with their bytes, and it exits 0.
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", str(path)],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    kinds = [line.split()[2] for line in out.stdout.splitlines()]
    assert kinds == ["HEARTBEAT", "LOCAL_POSITION_NED", "UNKNOWN_52600", "ATTITUDE", "STATUSTEXT",
                     "UNKNOWN_60000"]
    assert "x : 1.0, y : 2.0, z : -3.0" in out.stdout
    js = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--format", "json",
                         "--types", "LOCAL_POSITION_NED", str(path)], capture_output=True, text=True, timeout=30)
    assert js.returncode == 0 and json.loads(js.stdout.splitlines()[0])["data"]["z"] == -3.0
    # MAVExplorer's reader (an index of the log by message id, mmap)
    use_dialect()
    mm = mavutil.mavmmaplog(str(path))
    try:
        assert mm.counts[aftc.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == 1
        assert mm.counts[aftc.MAVLINK_MSG_ID_AFTC_FAULT_STATUS] == 1
    finally:
        mm.close()


# ---------------------------------------------------------------------- a recorded flight

FAULT_ONSET, FAULT_MOTOR, FAULT_LOSS = 3.0, 2, 0.4
FLY_TO_S = 9.5                # onset + the summary's 5 s settling + margin


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A lockstep takeoff to 2 m with 40 % loss on motor 2 at 3 s in the plant, recorded."""
    tmp = tmp_path_factory.mktemp("flight")
    path = tmp / "flight.tlog"
    seen = []                                  # LOCAL_POSITION_NED as the GCS saw it
    with sitl(tmp, sim_args=("--fault", f"{FAULT_MOTOR}:{FAULT_LOSS}@{FAULT_ONSET}")) as s:
        with tlog.Recorder(s.conn, path) as rec:
            s.heartbeat()
            results = tlog.stream_for_recording(s.conn, s.sysid)
            with pytest.raises(tlog.StreamError, match="BATTERY_STATUS"):
                tlog.stream_for_recording(s.conn, s.sysid, {"BATTERY_STATUS": 10.0})
            assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 2.0) == aftc.MAV_RESULT_ACCEPTED
            deadline = time.monotonic() + 40.0
            while time.monotonic() < deadline:
                m = s.recv("LOCAL_POSITION_NED", timeout=2.0)
                if m is None:
                    continue
                seen.append((m.time_boot_ms * 1e-3, m.x, m.y, m.z))
                if seen[-1][0] >= FLY_TO_S:
                    break
                if len(seen) % 50 == 0:
                    s.heartbeat()
    assert seen and seen[-1][0] >= FLY_TO_S, "the flight did not reach its end in 40 s"
    return {"path": path, "seen": np.array(seen), "results": results, "recorder": rec}


def test_stream_for_recording_was_accepted(flight):
    assert set(flight["results"]) == set(tlog.RECORDING_RATES_HZ)
    assert all(r == aftc.MAV_RESULT_ACCEPTED for r in flight["results"].values())
    assert flight["recorder"].received > 1000


def test_series_from_the_log_alone(flight):
    f = read_flight(flight["path"])
    s = f.series
    assert f.sysid == 1 and not f.plant_clock_mapped
    assert {"controls", "att_ref", "loss_est", "loss_true", "rotor_speeds"} <= set(f.sources)
    assert f.sources["rotor_speeds"] == "AFTC_PLANT_TRUTH"
    # time: simulated, from the messages' own fields
    assert s.t[-1] >= FLY_TO_S - 0.1 and np.all(np.diff(s.t) > 0)
    assert 0.001 < np.median(np.diff(s.t)) < 0.025   # 50 Hz of link time, >= 50 Hz of sim time
    assert f.sim_time_s == pytest.approx(s.t[-1] - s.t[0]) and f.wall_time_s > 0
    # positions: what the GCS saw, converted to the paper's frame (x east, y north, z up)
    seen = flight["seen"]
    k = np.searchsorted(s.t, seen[:, 0])
    ok = (k < len(s.t)) & (s.t[np.minimum(k, len(s.t) - 1)] == seen[:, 0])
    assert ok.sum() > 0.9 * len(seen)
    np.testing.assert_allclose(s.pos[k[ok]], np.column_stack([seen[ok, 2], seen[ok, 1], -seen[ok, 3]]),
                               atol=1e-6)
    assert s.pos[-1, 2] == pytest.approx(2.0, abs=0.05) and s.pos_ref[-1, 2] == pytest.approx(2.0)
    # the fault: truth onset, estimate converging on motor 2, the others near 0
    assert f.faults == [(pytest.approx(FAULT_ONSET, abs=0.021), FAULT_MOTOR,
                         pytest.approx(FAULT_LOSS, abs=1e-6), "loe")]
    assert s.fault_onsets == [(f.faults[0][0], FAULT_MOTOR, f.faults[0][2])]
    before, late = s.t < FAULT_ONSET - 0.05, s.t > FAULT_ONSET + 1.0
    assert np.all(s.loss_true[before] == 0) and np.allclose(s.loss_true[late, 1], FAULT_LOSS)
    assert np.all(np.abs(s.loss_est[late, 1] - FAULT_LOSS) < 0.05)
    assert np.all(np.abs(s.loss_est[late][:, [0, 2, 3]]) < 0.05)
    assert FAULT_ONSET < f.detected_at < FAULT_ONSET + 0.5 and f.isolated_motor == FAULT_MOTOR
    assert f.final_loss[1] == pytest.approx(FAULT_LOSS, abs=0.02)
    assert f.completed and np.isfinite(s.rotor_speeds).all() and np.isfinite(s.controls).all()
    assert any("Motor 2 loss" in text for _, _, text in f.texts)


def _keys(d: dict) -> dict:
    return {k: _keys(v) if isinstance(v, dict) else None for k, v in d.items()}


def test_summary_from_the_log_has_the_keys_of_summarize(flight):
    summary = summary_from_tlog(flight["path"])
    t = np.linspace(0, 10, 501)
    z3, z4 = np.zeros((t.size, 3)), np.zeros((t.size, 4))
    reference = metrics.summarize(t=t, pos=z3, pos_ref=z3, att=z3, att_ref=z3, rotor_speeds=z4,
                                  onset=3.0, loss_est=z4, completed=True, sim_time_s=10, wall_time_s=1,
                                  detected_at=3.1, isolated_motor=2, final_loss=[0] * 4,
                                  faulty_motor=2, true_loss=0.4)
    assert _keys(summary) == _keys(reference)
    fe = summary["fault_estimate"]
    assert fe["faulty_motor"] == 2 and fe["isolated_motor"] == 2
    assert 0 < fe["detection_delay_s"] < 0.5 and fe["max_est_err_after_1s"] < 0.05
    assert summary["tracking"]["max_att_err_after_fault_rad"] is not None
    assert summary["completed"] and summary["real_time_factor"] > 0


def _plot(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="aftc")
    cmd_plot.add_parser(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args(["plot", *argv])
    return args.func(args)


FIGURES = {"path3d", "attitude", "height", "controls", "rotors", "fault_estimate"}


def test_plot_command_writes_the_figures_and_summary(flight, tmp_path, capsys):
    assert _plot([str(flight["path"]), "--out", str(tmp_path / "plots")]) == 0
    pngs = {p.stem.removeprefix("flight_") for p in (tmp_path / "plots").glob("*.png")}
    assert pngs == FIGURES
    assert all(p.stat().st_size > 1000 for p in (tmp_path / "plots").glob("*.png"))
    written = json.loads((tmp_path / "plots" / "summary.json").read_text())
    assert written == metrics.clean_json(summary_from_tlog(flight["path"]))
    assert "system 1" in capsys.readouterr().out


def test_mavlogdump_reads_the_flight_log(flight):
    out = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", str(flight["path"])],
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    kinds = [line.split()[2] for line in out.stdout.splitlines()]
    counts = read_flight(flight["path"]).counts
    assert kinds.count("LOCAL_POSITION_NED") == counts["LOCAL_POSITION_NED"]
    assert kinds.count("UNKNOWN_52601") == counts["AFTC_PLANT_TRUTH"]


def test_a_log_without_our_dialect_still_plots(flight, tmp_path):
    """As a recorder that drops the ids it does not know would leave it: standard messages only."""
    path = tmp_path / "standard.tlog"
    with tlog.TlogWriter(path) as w:
        for r in tlog.iter_records(flight["path"]):
            msgid = int.from_bytes(r.frame[7:10], "little") if r.frame[0] == 0xFD else r.frame[5]
            if msgid < 52600:
                w.write_frame(r.frame, t_wall=r.t_wall, link=r.link)
    f = read_flight(path)
    full = series_from_tlog(flight["path"])
    s = f.series
    assert "AFTC_CONTROL" not in f.counts and "AFTC_PLANT_TRUTH" not in f.counts
    assert f.sources["att_ref"] == "ATTITUDE_TARGET" and f.sources["rotor_speeds"] == "SERVO_OUTPUT_RAW"
    assert f.sources["loss_est"] == "NAMED_VALUE_FLOAT" and "controls" not in f.sources
    assert s.loss_true is None and s.fault_onsets == [] and np.isnan(s.controls).all()
    common, i, j = np.intersect1d(s.t, full.t, return_indices=True)
    assert len(common) > 0.9 * len(full.t)
    np.testing.assert_allclose(s.pos[i], full.pos[j], atol=1e-9)
    np.testing.assert_allclose(s.att[i], full.att[j], atol=1e-9)
    np.testing.assert_allclose(s.att_ref[i], full.att_ref[j], atol=2e-3)   # via a float32 quaternion
    assert f.isolated_motor == FAULT_MOTOR and f.detected_at is not None     # from the STATUSTEXT
    summary = summary_from_tlog(path)
    assert _keys(summary)["fault_estimate"].keys() >= {"detected_at_s", "isolated_motor", "final_loss"}
    assert _plot([str(path), "--out", str(tmp_path / "p")]) == 0
    pngs = {p.stem.removeprefix("flight_") for p in (tmp_path / "p").glob("*.png")}
    assert pngs == FIGURES - {"controls"}


# --------------------------------------------------------------------------- bad input

def test_plot_command_refuses_what_is_not_a_log(tmp_path):
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    junk = tmp_path / "junk.tlog"
    # random bytes but no MAVLink start byte (0xFD v2, 0xFE v1): urandom's could hold a frame
    # whose CRC checks by chance, which is then a log (seen once in CI-like runs)
    junk.write_bytes(bytes(b for b in random.Random(4096).randbytes(4400) if b not in (0xFD, 0xFE))[:4096])
    text = tmp_path / "notes.tlog"
    text.write_text("not a log at all\n" * 20)
    for path, why in ((tmp_path / "missing.tlog", "no such file"), (empty, "not a MAVLink telemetry log"),
                      (junk, "not a MAVLink telemetry log"), (text, "not a MAVLink telemetry log"),
                      (tmp_path, "is a directory")):
        with pytest.raises(UserError) as e:
            _plot([str(path), "--out", str(tmp_path / "out")])
        message = str(e.value)
        assert message.startswith(f"{path}: {why}") and "\n" not in message
    gcs_only = tmp_path / "gcs.tlog"                  # a log, but no vehicle in it
    _write_log(gcs_only, [aftc.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(_mav(255, 190))])
    with pytest.raises(UserError, match="no vehicle"):
        _plot([str(gcs_only), "--out", str(tmp_path / "out")])
    with pytest.raises(LogError):
        read_flight(gcs_only)
    assert not (tmp_path / "out").exists()
