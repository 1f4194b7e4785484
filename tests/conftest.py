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
# (~90 s), the batch estimator and the autopilot's one-call estimator (~40 s). The batch loop
# is compiled in a process of its own on the machine's other core while the first tests run;
# the unit tests that fly on it (their modules import the runners or the research tools)
# come after the others and wait for it (bounded), so that it is compiled once, not twice at
# the same time. On a warm cache the process only loads it and none waits. It never fails a
# test: if the warm-up dies, a test that needs the loop compiles it for itself. The
# estimator's own tests, among the first, compile the estimator meanwhile; the warm-up then
# loads it.
_WARM_UP = """
import sys
from pathlib import Path
import numpy as np
from sim_bridge.runners.batch import simulate_batch
from sim_bridge.runners.offline import SimConfig
simulate_batch([SimConfig(trajectory="hover", duration_s=0.01)])
Path(sys.argv[1] + "-batch").write_text("batch")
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
_MARKERS = (_MARKER, Path(f"{_MARKER}-batch"))
_UNIT = Path(__file__).parent / "unit"
_FLIES_BATCH = ("sim_bridge.runners", "gcs_scripts.research")


def _flies_on_the_batch_loop(path: Path, seen: dict) -> bool:
    if path not in seen:
        text = path.read_text(encoding="utf-8")
        seen[path] = any(f"from {m}" in text or f"import {m}" in text for m in _FLIES_BATCH)
    return seen[path]


def pytest_collection_modifyitems(config, items):
    seen: dict = {}
    for item in items:
        path = Path(item.fspath)
        if _INTEGRATION in path.parents:
            item.add_marker(pytest.mark.slow)
        elif _UNIT in path.parents and _flies_on_the_batch_loop(path, seen):
            item.add_marker(pytest.mark.batch_loop)
    # the unit tests on the batch loop after the other unit tests, integration last (a stable sort)
    items.sort(key=lambda it: 2 if it.get_closest_marker("slow") is not None
               else int(it.get_closest_marker("batch_loop") is not None))


@pytest.fixture(scope="session", autouse=True)
def _compile_the_slowest_kernels_on_the_other_core():
    for m in _MARKERS:
        m.unlink(missing_ok=True)
    proc = subprocess.Popen([sys.executable, "-c", _WARM_UP, str(_MARKER)], cwd=_ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ["AFTC_WARM_UP"] = f"{_MARKER}:{proc.pid}"
    yield
    for m in _MARKERS:
        m.unlink(missing_ok=True)
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


@pytest.fixture(autouse=True)
def _batch_loop_compiled(request):
    """A unit test on the batch loop waits for the warm-up to have compiled it (sitl.py)."""
    if request.node.get_closest_marker("batch_loop") is not None:
        from sitl import warm_up_reached
        warm_up_reached("batch")


@pytest.fixture(scope="session")
def airframe():
    return load_airframe("pelican")


@pytest.fixture(scope="session")
def core_config():
    return CoreConfig(gains=load_gains("default"))
