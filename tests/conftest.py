"""Shared fixtures. Tests live in two folders:

- `tests/unit/`, mirroring the packages: pure code, sans-I/O protocols on fake clocks,
  kernels and figures; no process, no socket (`make test-fast`).
- `tests/integration/`: real processes, real UDP sockets on 127.0.0.1, third-party
  clients (MAVProxy, MAVSDK) and long closed-loop scenarios; marked `slow`.

Helper modules (sitl.py, mavlink_link.py, ...) sit beside this file, which puts their
folder on sys.path for every test.
"""
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from firmware_py.airframe import load_airframe
from firmware_py.core.config import CoreConfig, load_gains

_INTEGRATION = Path(__file__).parent / "integration"
_ROOT = Path(__file__).resolve().parents[1]

# The loops that take longest to compile on a fresh clone (numba): the batch simulator's loop
# (~70 s), the batch estimator and the autopilot's one-call estimator (~30 s). Compiled in a
# process of their own on the machine's other core while the first tests run, they are in the
# cache (firmware_py/core/jit.py) by the time most of their tests come; with a warm cache the
# process only loads them. It never fails a test: a test that comes first compiles for itself.
# The batch loop goes first: offline.simulate flies trajectories on it, and unit tests call that
# from the start, where the estimator's own tests compile the estimator in the main process anyway.
_WARM_UP = """
import sys
from pathlib import Path
import numpy as np
from sim_bridge.runners.batch import simulate_batch
from sim_bridge.runners.offline import SimConfig
simulate_batch([SimConfig(trajectory="hover", duration_s=0.01)])
from firmware_py.core.estimator import Estimator
Estimator().step(0.0, np.zeros(3), np.zeros(3), np.zeros(3), 0.0, (np.zeros(3), np.zeros(3), 1.0, 1.0, 0.0))
Path(sys.argv[1]).write_text("estimator")
from firmware_py.core.estimator import NGPS, NIMU, NNEW, EkfState, ekf_batch_step
from firmware_py.core.estimator_config import EstimatorConfig
from firmware_py.core.state import NX
ekf_batch_step(tuple(EkfState.new(1)), EstimatorConfig().vector()[None], 0.0, np.zeros((1, NIMU)),
               np.zeros((1, NGPS)), np.zeros(1), np.zeros((1, 3)), np.zeros((1, NNEW), dtype=np.bool_),
               np.zeros((1, NX)))
"""
# A process on realistic sensors compiles the autopilot's estimator (Estimator.step) when its
# first HIL_SENSOR comes, if no one has yet: longer than a test waits for state, so those tests
# wait for the warm-up's marker first (sitl.estimator_compiled, which finds it through
# AFTC_WARM_UP = "marker:pid").
_MARKER = Path(tempfile.gettempdir()) / f"aftc-warm-up-{os.getpid()}"


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _INTEGRATION in Path(item.fspath).parents:
            item.add_marker(pytest.mark.slow)



@pytest.fixture(scope="session", autouse=True)
def _compile_the_slowest_kernels_on_the_other_core():
    _MARKER.unlink(missing_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", _WARM_UP, str(_MARKER)], cwd=_ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ["AFTC_WARM_UP"] = f"{_MARKER}:{proc.pid}"
    yield
    _MARKER.unlink(missing_ok=True)
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


@pytest.fixture(scope="session")
def airframe():
    return load_airframe("pelican")


@pytest.fixture(scope="session")
def core_config():
    return CoreConfig(gains=load_gains("default"))
