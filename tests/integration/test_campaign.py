"""Fault campaigns (issue 5): the grid, the results file and its resume after a kill, local
processes and a Dask cluster giving the same flights, the CLI and the report."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import pytest

from gcs_scripts.research import campaign
from gcs_scripts.research.campaign import Grid, Point, ResultsError, make_tasks, parse_results, pending, run_task
from gcs_scripts.research.executors import local_executor
from gcs_scripts.logs.metrics import clean_json, record_summary
from gcs_scripts.research.reproduce import survived
from sim_bridge.runners.offline import simulate

# 24 short flights: the fault at 3 s, once the vehicle is up and the detector armed.
SMALL = Grid(motors=(1, 3), losses=(0.0, 0.5, 0.95), onsets=(3.0,), trajectories=("helix", "square"),
             reconfigs=("none", "scaling"), duration_s=5.0)


def _by_point(lines):
    return {campaign.point_key(r["point"]): r["summary"] for r in lines}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The small grid flown in one go on two local processes."""
    out = tmp_path_factory.mktemp("whole")
    with local_executor(2, campaign.PRELOAD) as ex:
        prog = campaign.run_campaign(SMALL, out, ex, per_task=4)
    assert (prog.done, prog.ran, prog.total) == (24, 24, 24)
    return out, campaign.read_results(out / campaign.RESULTS)


def test_the_default_grid_is_the_papers_scenario_on_every_motor():
    g = Grid()
    pts = g.points()
    assert len(pts) == 4 * 20 * 2 * 3 == 480
    assert sorted({p.loss for p in pts}) == [round(0.05 * i, 2) for i in range(20)]
    assert {p.onset_s for p in pts} == {40.0} and g.duration_s == 100.0 and g.log_hz == 50.0
    assert pts[0] == Point("helix", "none", 0, 40.0, 1, 0.0) and pts[-1] == Point("square", "scaling", 0, 40.0, 4, 0.95)
    cfg = campaign.sim_config(g, pts[5])
    assert [str(f) for f in cfg.faults] == ["1:0.25@40"] and cfg.core.reconfig == "none"
    assert campaign.sim_config(g, pts[5], faulty=False).faults == ()


@pytest.mark.parametrize("kw,needle", [
    ({"motors": (0, 1)}, "motors are 1-4"), ({"losses": (0.5, 1.2)}, "losses"),
    ({"onsets": (120.0,)}, "onsets"), ({"trajectories": ("circle",)}, "unknown trajectory"),
    ({"reconfigs": ("magic",)}, "unknown reconfiguration"), ({"motors": (1, 1)}, "repeated"),
    ({"noise_seeds": (0, 1)}, "without noise"), ({"log_hz": 300.0}, "log rate"), ({"gains": "nosuch"}, "unknown gains"),
])
def test_a_bad_grid_is_refused(kw, needle):
    with pytest.raises(ValueError, match=needle):
        Grid(**kw)


def test_tasks_share_a_twin_and_split_evenly():
    pts = Grid().points()
    tasks = make_tasks(Grid(), pts, per_task=32)
    assert sorted(p for t in tasks for p in t.points) == sorted(pts)          # each point once
    assert all(len({p.twin_key for p in t.points}) == 1 for t in tasks)
    assert sorted({len(t.points) for t in tasks}) == [26, 27]                  # 80 per twin -> 27, 27, 26
    assert len(tasks) == 18
    with pytest.raises(ValueError):
        make_tasks(Grid(), pts, per_task=64)                                   # 64 + twin > 64 vehicles


def test_a_batch_flight_with_its_twin_is_the_flight_simulate_gives():
    """Bit-identical summaries, so the survival verdict is simulate's."""
    pts = [Point("helix", "scaling", 0, 3.0, 1, 0.5), Point("square", "none", 0, 3.0, 3, 0.95)]
    got = [l for p in pts for l in run_task(campaign.Task(SMALL, (p,)))]
    for p, line in zip(pts, got):
        want = clean_json(record_summary(simulate(campaign.sim_config(SMALL, p))))
        for k in ("wall_time_s", "real_time_factor"):
            want.pop(k)
        assert line["summary"] == want
    assert [survived(l["summary"]) for l in got] == [True, False]
    assert got[0]["summary"]["tracking"]["rms_dev_from_fault_free_m"] > 1e-4          # the twin is used


def test_noisy_points_fly_with_the_same_draws_as_their_twin():
    g = replace(SMALL, noise=(0.01, 0.02, 0.002, 0.01), noise_seeds=(3, 4))
    pts = [Point("helix", "scaling", 3, 3.0, 1, 0.0), Point("helix", "scaling", 3, 3.0, 1, 0.5)]
    a, b = (l["summary"] for l in run_task(campaign.Task(g, tuple(pts))))
    assert a["tracking"]["rms_dev_from_fault_free_m"] == 0.0                        # 0 % loss: the twin exactly
    want = clean_json(record_summary(simulate(campaign.sim_config(g, pts[1]))))
    assert {k: v for k, v in want.items() if k not in ("wall_time_s", "real_time_factor")} == b
    other = run_task(campaign.Task(g, (Point("helix", "scaling", 4, 3.0, 1, 0.5),)))[0]["summary"]
    assert other["tracking"]["rms_pos_err_before_fault_m"] != b["tracking"]["rms_pos_err_before_fault_m"]


def _line(i: int) -> bytes:
    p = Point("helix", "none", 0, 3.0, 1, i / 10)
    return json.dumps({"point": p._asdict(), "settings": SMALL.settings(), "summary": {"i": i}}).encode() + b"\n"


def test_parsing_drops_a_torn_last_line_only():
    good = _line(1) + _line(2)
    assert parse_results(good) == ([json.loads(_line(1)), json.loads(_line(2))], len(good))
    torn = good + _line(3)[:40]
    lines, n = parse_results(torn)
    assert len(lines) == 2 and n == len(good)
    assert parse_results(good + b"{\"point\": 1}\n")[1] == len(good)             # damaged last line
    assert parse_results(good + _line(3)[:-1])[1] == len(good)                    # no newline: not whole
    with pytest.raises(ResultsError, match="line 2"):
        parse_results(_line(1) + b"garbage\n" + _line(2))
    assert parse_results(b"") == ([], 0)


def test_a_results_file_of_other_settings_is_not_resumed():
    lines, _ = parse_results(_line(1))
    assert pending(SMALL.points(), lines, SMALL.settings()) == [p for p in SMALL.points()
                                                                  if p != Point("helix", "none", 0, 3.0, 1, 0.1)]
    with pytest.raises(ResultsError, match="other settings"):
        pending(SMALL.points(), lines, replace(SMALL, duration_s=9.0).settings())


def test_resume_after_an_interruption_loses_nothing(tmp_path, uninterrupted):
    _, whole = uninterrupted
    # What a kill leaves: the first tasks' lines, the last one torn mid-way.
    tasks = make_tasks(SMALL, SMALL.points(), per_task=4)
    first = [l for t in tasks[:3] for l in run_task(t)]
    data = b"".join(json.dumps(l).encode() + b"\n" for l in first)
    path = tmp_path / campaign.RESULTS
    path.write_bytes(data[:-60])
    with ThreadPoolExecutor(1) as ex:                       # the file's bookkeeping, not the executor, is tested
        prog = campaign.run_campaign(SMALL, tmp_path, ex, per_task=4)
    assert prog.total == 24 and prog.ran == 24 - (len(first) - 1)               # the torn point flown again
    assert path.read_bytes().startswith(data[:data.rindex(b"\n", 0, len(data) - 1) + 1])
    lines, n = parse_results(path.read_bytes())
    assert n == path.stat().st_size and len(lines) == 24                        # whole lines, no duplicate
    assert _by_point(lines) == _by_point(whole)
    again = campaign.run_campaign(SMALL, tmp_path, None)                        # complete: nothing to do
    assert (again.done, again.ran) == (24, 0)


def test_a_killed_campaign_resumes_from_its_file(tmp_path, uninterrupted):
    """SIGKILL of the whole CLI (parent and workers) mid-campaign, then the same command again."""
    _, whole = uninterrupted
    args = [sys.executable, "-m", "gcs_scripts.cli.main", "campaign", "--motors", "1,3", "--losses", "0,0.5,0.95",
            "--onsets", "3", "--trajectories", "helix,square", "--reconfig", "none,scaling", "--duration", "5",
            "--per-task", "1", "--workers", "1", "--plant", "paper", "--out", str(tmp_path)]
    path = tmp_path / campaign.RESULTS
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not path.exists() or path.read_bytes().count(b"\n") < 3):
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    flown = len(parse_results(path.read_bytes())[0])
    assert 3 <= flown < 24
    r = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"{24 - flown} flights flown" in r.stdout
    assert _by_point(campaign.read_results(path)) == _by_point(whole)


def test_a_dask_cluster_flies_the_same_flights(tmp_path, uninterrupted):
    distributed = pytest.importorskip("distributed")
    _, whole = uninterrupted
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with distributed.Client(cluster, timeout=60) as client:
            with client.get_executor() as ex:
                prog = campaign.run_campaign(SMALL, tmp_path, ex, per_task=4)
            assert len(client.scheduler_info()["workers"]) == 2
    finally:
        cluster.close(timeout=30)
    assert prog.ran == 24
    assert _by_point(campaign.read_results(tmp_path / campaign.RESULTS)) == _by_point(whole)


def aftc(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "gcs_scripts.cli.main", "campaign", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("args,needle", [
    (["--motors", "1,5"], "motors are 1-4"),
    (["--losses", "0:a"], "not a number"),
    (["--losses", "0.9:0.1:0.1"], "STOP >= START"),
    (["--onsets", "nan"], "must be finite"),
    (["--trajectories", "circle"], "unknown trajectory"),
    (["--reconfig", "none,magic"], "unknown reconfiguration"),
    (["--noise", "0.1,0.1"], "four std values"),
    (["--noise-seeds", "0,1"], "without noise"),
    (["--noise-seeds", "0.5"], "integers expected"),
    (["--plant", "paper", "--world-seeds", "0,1"], "without chance"),
    (["--world-seeds", "-1"], "world seeds are integers >= 0"),
    (["--turbulence", "hurricane"], "unknown turbulence level"),
    (["--duration", "-1"], "must be > 0"),
    (["--per-task", "80"], "--per-task"),
    (["--workers", "0"], "must be >= 1"),
    (["--workers", "2", "--cluster", "tcp://127.0.0.1:8786"], "--workers is for local"),
])
def test_bad_arguments_give_one_line_and_status_2(tmp_path, capsys, args, needle):
    from gcs_scripts.cli.main import main
    try:
        rc = main(["campaign", *args, "--out", str(tmp_path / "never")])
    except SystemExit as e:                                      # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2 and needle in err
    assert err.strip().splitlines()[-1].startswith(("aftc: error:", "aftc campaign: error:"))
    assert not (tmp_path / "never").exists()


def test_cli_refuses_a_missing_out_a_damaged_file_and_a_report_of_nothing(tmp_path, capsys):
    from gcs_scripts.cli.main import main
    assert main(["campaign", "--motors", "1"]) == 2
    assert "--out DIR is required" in capsys.readouterr().err
    assert main(["campaign", "report", str(tmp_path / "nothing")]) == 2
    assert "no results file" in capsys.readouterr().err
    (tmp_path / campaign.RESULTS).write_bytes(b"garbage\n" + _line(1))
    r = aftc("--duration", "8", "--onsets", "3", "--out", str(tmp_path))         # as a user runs it
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip() == "aftc: error: line 1 is not a campaign result"


def test_the_report_from_the_results_file_alone(tmp_path, capsys, uninterrupted):
    from gcs_scripts.cli.main import main
    src, whole = uninterrupted
    (tmp_path / campaign.RESULTS).write_bytes((src / campaign.RESULTS).read_bytes())
    assert main(["campaign", "report", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip() == f"report: {tmp_path / 'summary.md'}"
    md = (tmp_path / "summary.md").read_text()
    # 50 % survived on every motor and mode, 95 % on none: that is the largest-loss table
    for row in ("| helix | none | 50 % (95 %) | 50 % (95 %) |", "| square | scaling | 50 % (95 %) | 50 % (95 %) |"):
        assert row in md
    n_ok = sum(survived(s) for s in _by_point(whole).values())
    assert n_ok == 16 and f"{n_ok} survived" in md
    for name in ("campaign_helix_survival.png", "campaign_helix_detection.png", "campaign_square_survival.png"):
        assert (tmp_path / name).stat().st_size > 5000 and f"]({name})" in md


def test_a_world_seed_axis_flies_one_airframe_draw_wind_and_noise_each(tmp_path):
    """The command lines' world (6-DOF, realistic sensors) with an airframe draw and
    turbulence: two world seeds are two flights of each point, each with its own twin, and
    their lines carry the world; the same seed is the same flight as offline.simulate."""
    from sim_bridge.plant.world import from_flags
    from sim_bridge.runners.offline import simulate
    world = from_flags(["--uncertainty", "realistic", "--turbulence", "light", "--world-seed", "5"])
    grid = campaign.Grid(motors=(2,), losses=(0.5,), onsets=(3.0,), trajectories=("helix",), reconfigs=("scaling",),
                         duration_s=6.0, world=world, world_seeds=(0, 1))
    prog = campaign.run_campaign(grid, tmp_path, None)
    assert (prog.done, prog.ran) == (2, 2)
    lines = campaign.read_results(tmp_path / campaign.RESULTS)
    by_seed = {r["point"]["world_seed"]: r for r in lines}
    assert set(by_seed) == {0, 1} and all(r["settings"]["world"]["turbulence"] == "light" for r in lines)
    assert [by_seed[s]["summary"]["world"]["sensor_seed"] for s in (0, 1)] == [5, 6]
    a, b = (by_seed[s]["summary"] for s in (0, 1))
    assert a["tracking"] != b["tracking"]
    alone = simulate(campaign.sim_config(grid, campaign.point_key(by_seed[1]["point"])))
    assert alone.t_takeoff[0] == by_seed[1]["summary"]["world"]["takeoff_plant_time_s"]
