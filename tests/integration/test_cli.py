"""The `aftc` CLI as a user runs it: real processes, real files."""
import json
import subprocess
import sys

import pytest

REQUIRED = ["completed", "sim_time_s", "wall_time_s"]
TRACKING = ["rms_pos_err_before_fault_m", "rms_pos_err_after_fault_m", "max_pos_err_after_fault_m",
            "max_att_err_after_fault_rad", "max_yaw_err_after_fault_rad", "rms_dev_from_fault_free_m"]
ESTIMATE = ["detected_at_s", "isolated_motor", "final_loss"]


def aftc(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gcs_scripts.cli.main", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_simulate_writes_json_and_csv(tmp_path):
    j, c = tmp_path / "s.json", tmp_path / "s.csv"
    r = aftc("simulate", "--trajectory", "helix", "--duration", "45", "--fault", "1:0.55@40",
             "--reconfig", "addition", "--gains", "default", "--json", str(j), "--csv", str(c))
    assert r.returncode == 0, r.stderr
    s = json.loads(j.read_text())
    for k in REQUIRED:
        assert k in s
    for k in TRACKING:
        assert k in s["tracking"]
    for k in ESTIMATE:
        assert k in s["fault_estimate"]
    assert "rotor_speed_ripple_rad_s" in s
    assert s["completed"] is True and s["sim_time_s"] == pytest.approx(45.0)
    assert s["fault_estimate"]["isolated_motor"] == 1
    lines = c.read_text().splitlines()
    assert lines[0].startswith("t,x,vx,y,vy,z")
    assert len(lines) > 45 * 200


def test_gains_file_is_accepted(tmp_path):
    g = tmp_path / "g.json"
    g.write_text(json.dumps({"c": [4, 12, 12, 8], "k": [40, 200, 200, 40], "ki": [10, 2000, 2000, 400],
                             "phi": [1, 1.33, 1.33, 1], "integ_max": [0.6, 0.1, 0.1, 0.1]}))
    r = aftc("simulate", "--trajectory", "hover", "--duration", "5", "--gains", str(g),
             "--json", str(tmp_path / "o.json"))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "o.json").read_text())["scenario"]["gains"] == "g"


@pytest.mark.parametrize("args,needle", [
    (["--trajectory", "circle"], "invalid choice"),
    (["--fault", "5:0.3@10"], "motor must be 1-4"),
    (["--fault", "1:1.5@10"], "loss must be"),
    (["--fault", "1:nan@10"], "loss must be"),
    (["--duration", "nan"], "must be finite"),
    (["--duration", "-1"], "must be > 0"),
    (["--reconfig", "magic"], "invalid choice"),
    (["--gains", "nosuchgains"], "unknown gains"),
    (["--plant", "paper", "--wind", "5@270"], "wind needs --plant 6dof"),
    (["--plant", "6dof", "--wind", "nan@270"], "wind speed must be a finite number, got 'nan'"),
    (["--plant", "6dof", "--turbulence", "hurricane"], "unknown turbulence level 'hurricane'"),
    (["--uncertainty", "mass=-3%"], "uncertainty mass must be within"),
    (["--plant", "paper", "--sensors", "realistic"], "needs --plant 6dof"),
])
def test_bad_input_gives_one_clear_line(tmp_path, args, needle):
    out = tmp_path / "never.json"
    r = aftc("simulate", "--duration", "1", *args, "--json", str(out))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert needle in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith(("aftc: error:", "aftc simulate: error:"))
    assert not out.exists()


def test_bad_gains_file_is_reported(tmp_path):
    g = tmp_path / "bad.json"
    g.write_text('{"c": [1, 2, 3], "k": [1, 1, 1, 1]}')
    r = aftc("simulate", "--duration", "1", "--gains", str(g))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "needs 4 values" in r.stderr
    g.write_text("{not json")
    r = aftc("simulate", "--duration", "1", "--gains", str(g))
    assert r.returncode == 2 and "Traceback" not in r.stderr


def test_help_for_every_command():
    for cmd in ["simulate", "reproduce", "calibrate"]:
        r = aftc(cmd, "--help")
        assert r.returncode == 0 and "usage: aftc" in r.stdout
