"""Detector plug-ins (firmware_py/fdi_plugin.py) on the batch simulator at Python speed, in the
realistic world (6-DOF, sensors through the EKF), the fault injected at the plant alone: the
bundled residual detector behind the protocol detects as the built-in one does; a plug-in is
what the reconfiguration follows; one that raises, stalls or returns NaN is contained and the
bundled detector, warm beside it, detects the fault that comes after."""
import numpy as np
import pytest

import fdi_plugins
from firmware_py import fdi_plugin
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.flight_core import D_FAPP
from firmware_py.fdi_plugin import BundledDetector, load_detector
from sim_bridge.plant.faults import MotorFault
from sim_bridge.plant.world import World
from sim_bridge.runners.batch import simulate_batch
from sim_bridge.runners.offline import SimConfig

ONSET_S = 8.0
REALISTIC = World(plant="6dof", sensors="realistic", sensor_seed=3)


def _cfg(plugin="", motor=2, loss=0.55, **kw):
    return SimConfig(trajectory="hover", duration_s=11.0, faults=(MotorFault(motor, loss, ONSET_S),),
                     core=CoreConfig(gains=load_gains("default")), world=REALISTIC, fault_free_companion=False,
                     fdi_plugin=plugin, **kw)


def test_the_bundled_residual_detector_behind_the_protocol_detects_as_the_built_in_one():
    built_in, plugged = (simulate_batch([_cfg(plugin)])[0] for plugin in ("", "bundled:residual"))
    for rec in (built_in, plugged):
        assert rec.completed and rec.detected[0]
        assert list(np.flatnonzero(rec.isolated[0]) + 1) == [2]
    assert plugged.detector_failures == ()
    # the same inputs, the estimate applied a period later (2 ms): the same detection
    assert plugged.t_detect[0] == pytest.approx(built_in.t_detect[0], abs=0.01)
    assert ONSET_S < plugged.t_detect[0] < ONSET_S + 0.3
    assert plugged.f_est_final[0, 1] == pytest.approx(built_in.f_est_final[0, 1], abs=0.03)
    assert plugged.f_est_final[0, 1] == pytest.approx(0.55, abs=0.06)
    after = plugged.t > plugged.t_detect[0] + 0.5
    assert np.all(plugged.diag[after, 0, D_FAPP + 1] > 0.4)        # the reconfiguration follows it


def test_the_reconfiguration_follows_the_plug_in_not_the_bundled_detector():
    """A plug-in that never detects: nothing is detected or compensated while it flies."""
    rec = simulate_batch([_cfg("fdi_plugins:Quiet", loss=0.3)])[0]
    assert rec.detector_failures == ()
    assert not rec.detected[0]
    assert np.all(rec.diag[:, 0, D_FAPP:D_FAPP + 4] == 0.0)


@pytest.mark.parametrize("name,words", [("Raising", "raised RuntimeError: the test's detector gave up"),
                                        ("NaNs", "not finite"), ("Stalling", "stalled: no answer within 0.2 s"),
                                        ("WrongShape", "shape")])
def test_a_plug_in_that_fails_is_contained_and_the_bundled_detector_flies_on(monkeypatch, name, words):
    monkeypatch.setattr(fdi_plugin, "BUDGET_S", 0.2)
    rec = simulate_batch([_cfg(f"fdi_plugins:{name}")])[0]
    assert rec.completed
    assert len(rec.detector_failures) == 1, rec.detector_failures
    t_fail, why = rec.detector_failures[0]
    assert words in why
    # WrongShape fails at its first call; the others at AFTC_TEST_FAIL_AT
    assert t_fail == pytest.approx(0.0 if name == "WrongShape" else fdi_plugins.FAIL_AT_S, abs=0.01)
    assert rec.detected[0] and list(np.flatnonzero(rec.isolated[0]) + 1) == [2]
    assert ONSET_S < rec.t_detect[0] < ONSET_S + 0.3
    assert rec.f_est_final[0, 1] == pytest.approx(0.55, abs=0.06)


def test_a_bad_row_takes_out_that_vehicle_alone():
    recs = simulate_batch([_cfg("fdi_plugins:NaNsOnSecond"), _cfg("fdi_plugins:NaNsOnSecond", motor=3)])
    assert recs[0].detector_failures == ()
    assert len(recs[1].detector_failures) == 1 and "not finite" in recs[1].detector_failures[0][1]
    for rec, motor in zip(recs, (2, 3)):
        assert rec.completed and list(np.flatnonzero(rec.isolated[0]) + 1) == [motor]


@pytest.mark.parametrize("spec,words", [
    ("no_such_module:X", "cannot import no_such_module"), ("fdi_plugins:Nope", "has no Nope"),
    ("fdi_plugins", "MODULE:CLASS"), ("missing/file.py:X", "no detector plug-in file"),
    ("bundled:kalman", "unknown bundled detector"), ("fdi_plugins:FAIL_AT_S", "raised TypeError"),
    ("fdi_plugins:NotADetector", "lacks the protocol"),
])
def test_a_bad_spec_is_said(spec, words):
    with pytest.raises(ValueError) as err:
        load_detector(spec)
    assert words in str(err.value)


def test_a_plug_in_by_file_path(tmp_path):
    path = tmp_path / "mine.py"
    path.write_text("from fdi_plugins import Quiet as Mine\n")
    assert load_detector(f"{path}:Mine").name == "quiet"
    assert isinstance(load_detector("bundled:inversion"), BundledDetector)


def test_fdi_bench_flies_a_plug_in_beside_the_bundled_detector():
    """The bench's flights of a plug-in (the bundled residual detector behind the protocol) and of
    the built-in detector, same draws: the same detections; the report takes the plug-in's
    statistic to be its largest loss estimate and makes no tail fit (its threshold is unknown)."""
    from gcs_scripts.research.fdi_bench import Bench, run_task
    from gcs_scripts.research.fdi_report import detector_stats, threshold_of
    bench = Bench(profile="realistic", fault_free=1, faulty=2, detectors=("residual", "bundled:residual"),
                  duration_s=20.0, trajectories=("hover",))
    flights = bench.flights()
    lines = {d: run_task(bench, [f for f in flights if f.detector == d]) for d in bench.detectors}
    for a, b in zip(*lines.values()):
        ra, rb = a["result"], b["result"]
        assert (ra["detected"], ra["isolated"]) == (rb["detected"], rb["isolated"])
        if ra["detected"]:
            assert rb["t_detect"] == pytest.approx(ra["t_detect"], abs=0.01)
    assert threshold_of("bundled:residual", bench.settings()["fdi"]) is None
    stats = detector_stats(lines["bundled:residual"], None)
    assert stats["tail"] == {} and stats["roc"]
    assert sum(r["result"]["detected"] for r in lines["residual"] if r["flight"]["faulty"]) >= 1
    with pytest.raises(ValueError, match="cannot import no_such_module"):
        Bench(detectors=("residual", "no_such_module:X"))
