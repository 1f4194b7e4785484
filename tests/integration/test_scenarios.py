"""The paper's scenarios through the offline closed loop, asserted on the issue's figures."""
import pytest

from firmware_py.core.config import CoreConfig, load_gains
from gcs_scripts.logs.metrics import record_summary
from sim_bridge.plant.faults import MotorFault
from sim_bridge.runners.offline import SimConfig, simulate

PAPER_FAULT = (MotorFault(1, 0.55, 40.0),)


def run(trajectory="helix", faults=PAPER_FAULT, reconfig="addition", duration=100.0, **core):
    """The paper's scenario in the paper's world with the paper's FDI (the observer's
    inversion, as `aftc reproduce` flies it) unless another fdi_method is given."""
    core.setdefault("fdi_method", "inversion")
    cfg = SimConfig(trajectory=trajectory, duration_s=duration, faults=faults,
                    core=CoreConfig(gains=load_gains(core.pop("gains", "default")), reconfig=reconfig, **core))
    return record_summary(simulate(cfg))


@pytest.fixture(scope="module")
def helix_addition():
    return run("helix")


@pytest.fixture(scope="module")
def square_addition():
    return run("square")


def check_estimate(s, motor=1, loss=0.55):
    fe = s["fault_estimate"]
    assert fe["isolated_motor"] == motor
    assert fe["detection_delay_s"] is not None and fe["detection_delay_s"] < 1.0
    assert abs(fe["loss_at_onset_plus_1s"] - loss) <= 0.05
    assert fe["time_to_first_within_0.05_s"] <= 1.0
    assert fe["max_healthy_estimate_after_1s"] <= 0.05
    assert abs(fe["final_loss"][motor - 1] - loss) <= 0.05


def test_helix_paper_scenario(helix_addition):
    s = helix_addition
    assert s["completed"]
    assert s["tracking"]["rms_pos_err_after_fault_m"] <= 0.20
    assert s["tracking"]["max_att_err_after_fault_rad"] <= 0.02
    check_estimate(s)


def test_square_paper_scenario(square_addition):
    s = square_addition
    assert s["completed"]
    assert s["tracking"]["rms_dev_from_fault_free_m"] <= 0.20
    assert s["tracking"]["max_yaw_err_after_fault_rad"] <= 0.02
    check_estimate(s)


@pytest.mark.parametrize("trajectory", ["helix", "square"])
def test_fault_free_flights_raise_no_alarm(trajectory):
    s = run(trajectory, faults=())
    assert s["completed"]
    assert s["fault_estimate"]["detected_at_s"] is None
    assert s["fault_estimate"]["isolated_motor"] is None
    assert max(abs(v) for v in s["fault_estimate"]["final_loss"]) < 0.01


@pytest.mark.parametrize("trajectory", ["helix", "square"])
def test_active_beats_passive(trajectory, helix_addition, square_addition):
    active = helix_addition if trajectory == "helix" else square_addition
    passive = run(trajectory, reconfig="none")
    assert active["tracking"]["rms_dev_from_fault_free_m"] < passive["tracking"]["rms_dev_from_fault_free_m"] \
        or not passive["completed"]


MOTORS, LOSSES, ONSETS = [1, 2, 3, 4], [0.1, 0.4, 0.7], [23.7, 40.0, 61.3]


@pytest.mark.parametrize("motor", MOTORS)
@pytest.mark.parametrize("loss", LOSSES)
@pytest.mark.parametrize("onset", ONSETS)
def test_any_motor_any_onset_any_loss_on_helix(motor, loss, onset):
    s = run("helix", faults=(MotorFault(motor, loss, onset),), duration=onset + 12.0)
    assert s["completed"]
    assert s["tracking"]["rms_pos_err_after_fault_m"] <= 0.20
    assert s["tracking"]["max_att_err_after_fault_rad"] <= 0.02
    check_estimate(s, motor, loss)


@pytest.mark.parametrize("motor", MOTORS)
def test_square_any_motor(motor):
    s = run("square", faults=(MotorFault(motor, 0.4, 47.0),), duration=65.0)
    assert s["completed"]
    assert s["tracking"]["rms_dev_from_fault_free_m"] <= 0.20
    assert s["tracking"]["max_yaw_err_after_fault_rad"] <= 0.02
    check_estimate(s, motor, 0.4)


def test_addition_survives_beyond_the_papers_55_percent():
    s = run("helix", faults=(MotorFault(1, 0.80, 40.0),), duration=60.0)
    assert s["completed"]
    assert s["tracking"]["rms_pos_err_after_fault_m"] <= 0.20


def test_table2_gains_diverge_on_the_helix():
    s = run("helix", faults=(), gains="table2", duration=60.0)
    assert not s["completed"] and "diverged" in s["end_reason"]
