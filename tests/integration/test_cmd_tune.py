"""`aftc tune`: the batched step responses, the ESA driver, checkpoint/resume, baselines, the CLI."""
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_py.core.config import CoreConfig, load_gains
from gcs_scripts.research import tuning
from gcs_scripts.cli.main import main
from sim_bridge.runners.step_response import fitness, step_response, step_responses

ROOT = Path(__file__).resolve().parents[2]
# Small budgets: 12 herbivores per environment, 2 s step responses (about 50 flights an iteration).
SMALL = ["--herbivores", "12", "--max-herd", "12", "--carnivores", "2", "--duration", "2"]


def test_batch_members_equal_single_runs(airframe):
    rng = np.random.default_rng(0)
    cores = [CoreConfig(gains=load_gains(g)) for g in ("default", "table2")]
    vecs = [c.vector() for c in cores]
    for _ in range(4):                                       # random c, k on the default
        v = vecs[0].copy()
        v[0:8] *= rng.uniform(0.3, 2.0, 8)
        vecs.append(v)
    t, ref, out = step_responses(np.array(vecs), airframe, duration_s=2.0)
    for i, v in enumerate(vecs):
        single = step_responses(v[None], airframe, duration_s=2.0)[2][0]
        assert np.max(np.abs(single - out[i])) < 1e-9
    assert np.max(np.abs(step_response(cores[0], airframe, duration_s=2.0)[2] - out[0])) < 1e-9
    f = fitness(t, ref, out)
    assert f.shape == (6, 4) and np.all(f > 0) and np.all(f <= 10)
    assert np.allclose(f[1], fitness(t, ref, step_response(cores[1], airframe, duration_s=2.0)[2]), atol=1e-12)


def _cfg(**kw):
    from gcs_scripts.research.esa import EsaParams
    return tuning.TuneConfig(load_gains("table2"), EsaParams(herbivores=12, max_herd=12, carnivores=2),
                             step=tuning.StepSettings(duration_s=2.0), **kw)


def test_resume_after_interrupt_equals_uninterrupted(tmp_path):
    cfg = _cfg(max_iter=6)
    whole = tuning.run(cfg)
    ckpt = tmp_path / "run.ckpt.json"

    def stop_at_3(st):
        if st.iteration == 3:
            raise KeyboardInterrupt
    with pytest.raises(KeyboardInterrupt):
        tuning.run(cfg, checkpoint=ckpt, on_iteration=stop_at_3)
    cfg2, st = tuning.load_checkpoint(ckpt)
    assert cfg2 == cfg and st.iteration == 3 and not st.finished
    resumed = tuning.run(cfg2, st, ckpt)
    assert np.array_equal(resumed.c, whole.c) and np.array_equal(resumed.k, whole.k)
    assert np.array_equal(resumed.fitness, whole.fitness)
    assert resumed.flights == whole.flights and resumed.history == whole.history


def test_tuned_beats_table2_and_baselines_use_the_same_budget():
    cfg = _cfg(max_iter=8)
    res = tuning.run(cfg)
    base = tuning.gains_fitness(load_gains("table2"), cfg.step)
    assert res.total > base.sum() + 1.0                       # table2's z step is poor (fitness ~1)
    assert res.fitness[0] > 2 * base[0]
    obj = tuning.StepObjective(cfg.base, cfg.step)
    de = tuning.run_de(obj, tuning.box(), res.flights, seed=0)
    rnd = tuning.run_random(obj, tuning.box(), res.flights, seed=0)
    assert obj.flights == 2 * res.flights
    for tr in (de, rnd):
        assert tr.flights[-1] == res.flights and np.all(np.diff(tr.best) >= 0)
        assert np.isclose(tr.best[-1], obj.total(tr.x[None])[0])     # the best point re-flies to its fitness
    assert np.array_equal(tuning.run_de(obj, tuning.box(), 100, seed=0).best, tuning.run_de(obj, tuning.box(), 100, seed=0).best)


def test_cli_writes_gains_that_load_and_fly(tmp_path, capsys):
    out = tmp_path / "tuned.json"
    assert main(["tune", "--out", str(out), "--base", "table2", "--seed", "1", "--max-iter", "4", *SMALL]) == 0
    gains = load_gains(str(out))
    t2 = load_gains("table2")
    assert gains.ki == t2.ki and gains.phi == t2.phi and gains.integ_max == t2.integ_max
    assert all(1.0 <= c <= 20.0 for c in gains.c[:1]) and all(0.2 <= k <= 10.0 for k in gains.k[1:])
    err = capsys.readouterr().err
    assert "iteration 4/4" in err and "best fitness" in err        # the progress bar
    summary = tmp_path / "sim.json"
    assert main(["simulate", "--gains", str(out), "--trajectory", "hover", "--duration", "5",
                 "--json", str(summary)]) == 0
    assert json.loads(summary.read_text())["completed"]


def test_cli_same_seed_same_file_and_ctrl_c_resume(tmp_path):
    """A real Ctrl-C (SIGINT) leaves a valid checkpoint; --resume ends as an uninterrupted run."""
    args = ["--max-iter", "40", "--patience", "40", *SMALL]
    a = tmp_path / "a" / "g.json"
    assert main(["tune", "--out", str(a), *args]) == 0
    b = tmp_path / "b" / "g.json"
    ckpt = b.with_suffix(".ckpt.json")
    proc = subprocess.Popen([sys.executable, "-m", "gcs_scripts.cli.main", "tune", "--out", str(b), *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                if json.loads(ckpt.read_text())["state"]["iteration"] >= 2:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.01)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    assert "--resume" in err and "Traceback" not in err
    cfg, st = tuning.load_checkpoint(ckpt)
    assert 2 <= st.iteration < 40 and not b.exists()
    assert main(["tune", "--out", str(b), "--resume"]) == 0
    assert a.read_text() == b.read_text()


@pytest.mark.parametrize("argv,message", [
    (["--bounds", "phi:5:1:0.2:10"], "lower bound above upper bound"),
    (["--base", "no-such-gains"], "unknown gains"),
    (["--resume"], "cannot resume"),
    (["--out", "x.txt"], "must end in .json"),
])
def test_user_errors_are_one_line_exit_2(tmp_path, capsys, argv, message):
    out = ["--out", str(tmp_path / "g.json")] if "--out" not in argv else []
    assert main(["tune", *out, *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_corrupt_checkpoint_and_nan_option_are_refused(tmp_path, capsys):
    out = tmp_path / "g.json"
    out.with_suffix(".ckpt.json").write_text('{"version": 1, "config": {"base": {}}')
    assert main(["tune", "--out", str(out), "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot resume" in err[0]
    out.with_suffix(".ckpt.json").write_text('{"version": 1, "config": {}, "state": {}}')
    assert main(["tune", "--out", str(out), "--resume"]) == 2
    assert "corrupt checkpoint" in capsys.readouterr().err
    for bad in (["--aug-a", "nan"], ["--bounds", "phi:0.2:nan:0.2:10"], ["--herbivores", "-3"]):
        with pytest.raises(SystemExit) as e:
            main(["tune", "--out", str(out), *bad])
        assert e.value.code == 2
        assert "Traceback" not in capsys.readouterr().err


def test_flights_on_worker_processes_and_a_dask_cluster_give_the_same_gains(tmp_path):
    """--workers 2 (local processes) and a Dask LocalCluster fly the same flights as one process."""
    args = ["--max-iter", "3", "--seed", "4", *SMALL]
    here, there = tmp_path / "here.json", tmp_path / "workers.json"
    assert main(["tune", "--out", str(here), *args]) == 0
    assert main(["tune", "--out", str(there), "--workers", "2", *args]) == 0
    assert json.loads(here.read_text())["c"] == json.loads(there.read_text())["c"]
    assert json.loads(here.read_text())["k"] == json.loads(there.read_text())["k"]

    from distributed import Client, LocalCluster
    from gcs_scripts.cli.tune import add_parser, config_from
    import argparse
    sub = argparse.ArgumentParser().add_subparsers()
    cfg = config_from(add_parser(sub).parse_args(["--out", str(here), *args]))
    alone = tuning.run(cfg)
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with Client(cluster, timeout=30) as client:
            on_cluster = tuning.run(cfg, executor=client.get_executor())
    finally:
        cluster.close()
    assert np.array_equal(alone.c, on_cluster.c) and np.array_equal(alone.k, on_cluster.k)
    assert np.array_equal(alone.fitness, on_cluster.fitness) and alone.flights == on_cluster.flights
