"""Figures drawn from real (short) simulated flights: files written, readable, sized right."""
import matplotlib.image as mpimg
import numpy as np
import pytest

from firmware_py.core.config import CoreConfig, load_gains
from gcs_scripts.logs import figures
from gcs_scripts.logs.figures import FlightSeries
from sim_bridge.plant.faults import MotorFault
from sim_bridge.runners.offline import SimConfig, simulate

FAULT = MotorFault(1, 0.55, 40.0)
W_PX, H_PX = 6.4 * 90, 4.0 * 90


def _flight(reconfig="addition"):
    core = CoreConfig(gains=load_gains("default"), reconfig=reconfig)
    return simulate(SimConfig(trajectory="helix", duration_s=45, faults=(FAULT,), core=core))


@pytest.fixture(scope="module")
def rec():
    return _flight()


@pytest.fixture(scope="module")
def series(rec):
    return figures.series_from_record(rec)


@pytest.fixture(scope="module")
def diverged():
    r = simulate(SimConfig(trajectory="helix", duration_s=40,
                           core=CoreConfig(gains=load_gains("table2"))))
    assert not r.completed and r.t[-1] < 39.0, "Table II gains were expected to diverge"
    return figures.series_from_record(r)


def assert_png(path):
    assert path.exists() and path.stat().st_size > 1000
    img = mpimg.imread(path)
    assert img.ndim == 3 and img.shape[2] in (3, 4)
    h, w = img.shape[:2]
    assert abs(w - W_PX) <= 2 and abs(h - H_PX) <= 2, img.shape
    assert img[..., :3].std() > 0.01          # not a blank canvas


def test_series_from_record(rec, series):
    T = len(rec.t)
    for name, width in (("pos", 3), ("pos_ref", 3), ("att", 3), ("att_ref", 3),
                        ("controls", 4), ("rotor_speeds", 4), ("loss_est", 4),
                        ("loss_true", 4), ("pos_fault_free", 3)):
        assert getattr(series, name).shape == (T, width), name
    np.testing.assert_array_equal(series.loss_true, 1.0 - rec.eff_true[:, 0])
    np.testing.assert_array_equal(series.pos[:, 2], rec.x[:, 0, 4])
    assert series.fault_onsets == [(40.0, 1, 0.55)]
    assert series.loss_true[-1, 0] == pytest.approx(0.55)
    assert series.loss_est[-1, 0] == pytest.approx(0.55, abs=0.05)
    companion = figures.series_from_record(rec, vehicle=1)
    assert companion.fault_onsets == [] and companion.pos_fault_free is None
    assert not companion.loss_true.any()


def test_flight_series_checks_shapes(series):
    with pytest.raises(ValueError, match="pos"):
        FlightSeries(series.t, series.pos[:-1], series.pos_ref, series.att, series.att_ref,
                     series.controls, series.rotor_speeds, series.loss_est, None, [])


def test_plot_flight(series, tmp_path):
    paths = figures.plot_flight(series, tmp_path / "out", "helix")
    kinds = ("path3d", "attitude", "height", "controls", "rotors", "fault_estimate")
    assert [p.name for p in paths] == [f"helix_{k}.png" for k in kinds]
    for p in paths:
        assert_png(p)


def test_plot_flight_without_truth_or_faults(series, tmp_path):
    bare = FlightSeries(series.t, series.pos, series.pos_ref, series.att, series.att_ref,
                        series.controls, series.rotor_speeds, series.loss_est, None, [])
    for p in figures.plot_flight(bare, tmp_path, "bare"):
        assert_png(p)


def test_plot_rotor_comparison(series, tmp_path):
    modes = {"addition": series, "scaling": figures.series_from_record(_flight("scaling"))}
    p = figures.plot_rotor_comparison(modes, tmp_path / "rotors.png", window=(38, 45))
    assert p == tmp_path / "rotors.png"
    assert_png(p)


def test_plot_sweep(tmp_path):
    losses = [0.1, 0.3, 0.5, 0.7]
    survived = {"addition": [True, True, True, False], "scaling": [True, True, False, False]}
    rms = {"addition": [0.05, 0.1, 0.3, None], "scaling": [0.05, 0.2, None, None]}
    p = figures.plot_sweep(losses, survived, rms, tmp_path / "sweep.png", "Loss sweep, helix")
    assert_png(p)


def test_plot_divergence(diverged, tmp_path):
    p = figures.plot_divergence(diverged, tmp_path / "div.png", "Table II gains")
    assert_png(p)


def test_plot_divergence_non_finite_tail(diverged, tmp_path):
    pos = diverged.pos.copy()
    pos[-10:] = np.nan
    pos[-1] = np.inf
    broken = FlightSeries(diverged.t, pos, diverged.pos_ref, diverged.att, diverged.att_ref,
                          diverged.controls, diverged.rotor_speeds, diverged.loss_est,
                          diverged.loss_true, diverged.fault_onsets, "non-finite tail")
    assert_png(figures.plot_divergence(broken, tmp_path / "div.png", "non-finite"))
