"""aftc reproduce's real-world section: the paper's helix through its fault in the real world
(6-DOF, sensors through the EKF, the realistic airframe draw, moderate turbulence), one seed."""
from gcs_scripts.research.reproduce import PaperFlights, _md_realistic, fly_realistic, realistic_row


def test_the_real_world_row_of_the_helix():
    real = fly_realistic(seeds=(0,), trajectories=("helix",), modes=("addition",))
    (summary,) = real["helix", "addition"]
    assert summary["world"]["plant"] == "6dof" and summary["scenario"]["fdi_method"] == "residual"
    row = realistic_row(real["helix", "addition"])
    assert row["completed"] == row["isolated_motor_1"] == 1
    assert 0.0 < row["delay_median_s"] < 0.3
    assert abs(row["loss_at_1s_median"] - 0.55) < 0.05
    assert 0.05 < row["rms_est_err_after_median_m"] <= 0.3            # the control's error
    assert row["rms_est_err_after_median_m"] < row["rms_err_after_median_m"] < 0.6   # the truth adds the GPS's
    ideal = dict(summary, world={"plant": "paper"})
    md = "\n".join(_md_realistic(real, PaperFlights({}, {("helix", "addition"): ideal}, None, {}, {})))
    assert "| helix | addition | realistic | 1 | 1 | 1 |" in md and "On the helix with addition" in md
