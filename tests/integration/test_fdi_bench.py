"""`aftc fdi-bench` (issue 14): the draws, a small benchmark on local processes, its resume,
a Dask cluster flying the same flights, the report's statistics and the CLI's refusals."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from gcs_scripts.research import fdi_bench
from gcs_scripts.research.campaign import RESULTS, ResultsError
from gcs_scripts.research.executors import local_executor
from gcs_scripts.research.fdi_bench import Bench, draw_flight, read_results, run_bench
from gcs_scripts.research.fdi_report import detector_stats, fa_upper_95, report

# 5 fault-free and 5 faulty 30-s flights in the realistic world, each flown by two detectors.
SMALL = Bench(profile="realistic", fault_free=5, faulty=5, detectors=("residual", "inversion"), duration_s=30.0)


def _results(lines):
    return {fdi_bench.flight_key(r["flight"]): r["result"] for r in lines}


@pytest.fixture(scope="module")
def whole(tmp_path_factory):
    out = tmp_path_factory.mktemp("fdi")
    with local_executor(2, fdi_bench.PRELOAD) as ex:
        prog = run_bench(SMALL, out, ex, per_task=4)
    assert (prog.done, prog.ran, prog.total) == (20, 20, 20)
    return out, read_results(out / RESULTS)


def test_draws_are_the_seeds_alone_and_shared_by_the_detectors():
    a, b = draw_flight(SMALL, True, 3), draw_flight(Bench(fault_free=0, faulty=9, duration_s=30.0), True, 3)
    assert a == b                                     # the counts do not move a draw
    assert draw_flight(SMALL, True, 3) != draw_flight(SMALL, True, 4)
    assert draw_flight(SMALL, False, 3).motor == 0
    flights = SMALL.flights()
    assert len(flights) == 20
    by_det = {d: [f._replace(detector="") for f in flights if f.detector == d] for d in SMALL.detectors}
    assert by_det["residual"] == by_det["inversion"]
    f = draw_flight(SMALL, True, 0)
    assert 1 <= f.motor <= 4 and 0.05 <= f.loss <= 0.95 and 7.5 <= f.onset_s <= 22.5
    assert 0.0 <= f.wind_mps <= 5.0


@pytest.mark.parametrize("kw,needle", [({"profile": "stormy"}, "unknown profile"),
                                       ({"detectors": ("oracle",)}, "unknown detector"),
                                       ({"detectors": ("residual", "residual")}, "repeated"),
                                       ({"duration_s": 5.0}, "duration"),
                                       ({"fault_free": 0, "faulty": 0}, "at least one flight")])
def test_a_bad_bench_is_refused(kw, needle):
    with pytest.raises(ValueError, match=needle):
        Bench(**kw)


def test_the_small_bench_and_its_statistics(whole):
    out, lines = whole
    assert len(lines) == 20
    stats = {d: detector_stats([r for r in lines if r["flight"]["detector"] == d]) for d in SMALL.detectors}
    res = stats["residual"]
    assert res["fault_free_flights"] == 5 and res["flight_hours"] == pytest.approx(5 * 30 / 3600)
    # the residual detector: no false alarm, every fault of 20 % or more found on its motor
    assert res["false_alarms"] == 0 and res["early_detections_in_faulty"] == 0
    assert res["faulty_flights_min_loss"] >= 3
    assert res["detection_min_loss"] == 1.0 and res["isolation_min_loss"] == 1.0
    assert 0.0 < res["delay_median_s"] < 0.3
    assert sum(map(sum, res["confusion"])) == 5
    assert res["fa_upper_95_per_hour"] == pytest.approx(fa_upper_95(0, 5 * 30 / 3600))
    # the observer's inversion in the same flights false-alarms (issue 13's table, statistically)
    inv = stats["inversion"]
    assert inv["false_alarms"] + inv["early_detections_in_faulty"] > 0
    # the ROC starts where every flight exceeds the threshold and falls to none
    roc = res["roc"]
    assert roc[0][2] == 1.0 and roc[-1][1] == 0.0


def test_the_report_is_written_from_the_file_alone(whole):
    out, _ = whole
    path = report(out)
    text = path.read_text()
    assert "| false alarms" in text and "`residual`" in text and "`inversion`" in text
    for png in ("roc.png", "detection_by_loss.png", "delay_cdf.png"):
        assert (out / png).stat().st_size > 1000
    stats = json.loads((out / "stats.json").read_text())
    assert set(stats["detectors"]) == {"residual", "inversion"}


def test_a_grown_bench_flies_only_the_new_flights(tmp_path, whole):
    _, lines = whole
    part = Bench(profile="realistic", fault_free=2, faulty=3, detectors=("residual", "inversion"), duration_s=30.0)
    assert run_bench(part, tmp_path, per_task=8).ran == 10
    prog = run_bench(SMALL, tmp_path, per_task=8)
    assert (prog.ran, prog.done) == (10, 20)
    assert _results(read_results(tmp_path / RESULTS)) == _results(lines)


def test_a_file_of_another_bench_is_not_resumed(tmp_path, whole):
    out, _ = whole
    other = Bench(profile="harsh", fault_free=1, faulty=0, duration_s=30.0)
    with pytest.raises(ResultsError, match="another benchmark"):
        run_bench(other, out)


def test_a_dask_cluster_flies_the_same_flights(tmp_path, whole):
    distributed = pytest.importorskip("distributed")
    _, lines = whole
    part = Bench(profile="realistic", fault_free=2, faulty=2, detectors=("residual",), duration_s=30.0)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        prog = run_bench(part, tmp_path, client.get_executor(), per_task=2)
    assert prog.ran == 4
    mine = _results(read_results(tmp_path / RESULTS))
    assert mine == {k: v for k, v in _results(lines).items() if k in mine}


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs_scripts.cli.main", "fdi-bench", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("args,needle", [
    (["--profile", "stormy", "--out", "X"], "unknown profile"),
    (["--detectors", "oracle", "--out", "X"], "unknown detector"),
    (["--fault-free", "-3", "--out", "X"], "an integer >= 0"),
    (["--fault-free", "2"], "--out DIR is required"),
])
def test_bad_arguments_give_one_line_and_status_2(tmp_path, args, needle):
    """One error line (argparse's usage above it for a malformed option), nothing flown."""
    r = _cli(*[a.replace("X", str(tmp_path / "o")) for a in args])
    assert r.returncode == 2 and needle in r.stderr.strip().splitlines()[-1], r.stderr
    assert not (tmp_path / "o").exists()


def test_the_cli_reports_a_damaged_file_in_one_line(tmp_path):
    (tmp_path / RESULTS).write_text("{\"flight\": 1}\nnot json\n")
    r = _cli("report", str(tmp_path))
    assert r.returncode == 2 and r.stderr.strip() == "aftc: error: line 1 is not a fdi-bench result"
