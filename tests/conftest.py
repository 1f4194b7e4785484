"""Shared fixtures. Tests live in two folders:

- `tests/unit/`, mirroring the packages: pure code, sans-I/O protocols on fake clocks,
  kernels and figures; no process, no socket (`make test-fast`).
- `tests/integration/`: real processes, real UDP sockets on 127.0.0.1, third-party
  clients (MAVProxy, MAVSDK) and long closed-loop scenarios; marked `slow`.

Helper modules (sitl.py, mavlink_link.py, ...) sit beside this file, which puts their
folder on sys.path for every test.
"""
import fcntl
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
# (~90 s) and the autopilot's one-call estimator (~40 s, its predict and fusions with it). Both
# are compiled in a process of their own on the machine's other core, the estimator first,
# while the unit tests that need neither run; the unit tests on the estimator, then those on
# the batch loop (their modules import them), come after and wait for the warm-up (bounded),
# so that nothing is compiled twice at the same time. On a warm cache the process only loads
# them and none waits. It never fails a test: if the warm-up dies, a test compiles for itself.
_WARM_UP = """
import sys
from pathlib import Path
import numpy as np
from firmware_py.core.estimator import Estimator
Estimator().step(0.0, np.zeros(3), np.zeros(3), np.zeros(3), 0.0, (np.zeros(3), np.zeros(3), 1.0, 1.0, 0.0))
Path(sys.argv[1]).write_text("estimator")
from sim_bridge.runners.batch import simulate_batch
from sim_bridge.runners.offline import SimConfig
simulate_batch([SimConfig(trajectory="hover", duration_s=0.01)])
Path(sys.argv[1] + "-batch").write_text("batch")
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
_LOCKS = Path(f"{_MARKER}-locks")       # and -locks.rw: pytest_runtest_protocol
_UNIT = Path(__file__).parent / "unit"
# what a unit module imports that puts it after the others: (stage it waits for, its imports)
_STAGES = (("batch", ("from sim_bridge.runners", "from gcs_scripts.research")),
           ("estimator", ("from firmware_py.core.estimator import", "from firmware_py.estimation import")))


def _stage_of(path: Path, seen: dict) -> str | None:
    if path not in seen:
        text = path.read_text(encoding="utf-8")
        seen[path] = next((stage for stage, imports in _STAGES if any(i in text for i in imports)), None)
    return seen[path]


def pytest_collection_modifyitems(config, items):
    seen: dict = {}
    order = {}
    for item in items:
        path = Path(item.fspath)
        if _INTEGRATION in path.parents:
            item.add_marker(pytest.mark.slow)
            order[item] = 3
        elif _UNIT in path.parents and (stage := _stage_of(path, seen)):
            item.add_marker(pytest.mark.warm_up(stage))
            order[item] = 2 if stage == "batch" else 1
        else:
            order[item] = 0
    items.sort(key=order.__getitem__)        # stable: within a group, as collected


def _worker(config) -> bool:
    """A pytest-xdist worker (the controller, or a serial run, owns the session's processes)."""
    return hasattr(config, "workerinput")


def _parallel(config) -> bool:
    return bool(getattr(config.option, "numprocesses", None)) and not getattr(config.option, "dist", "") == "no"


def pytest_configure(config):
    """The warm-up is started once per session, before any xdist worker (which inherits
    AFTC_WARM_UP from the environment). With workers, every vehicle process the tests start
    waits for its partner in epoll (AFTC_HIL_POLL_US=0): two lockstep pairs polling their
    sockets on two cores took the cores their partners needed (the same three integration
    files: 171 s polling, 100 s not)."""
    if _worker(config) or config.option.collectonly:
        return
    if _parallel(config):
        os.environ.setdefault("AFTC_HIL_POLL_US", "0")
    for m in _MARKERS:
        m.unlink(missing_ok=True)
    _LOCKS.write_bytes(b"")
    config._aftc_warm_up = subprocess.Popen([sys.executable, "-c", _WARM_UP, str(_MARKER)], cwd=_ROOT,
                                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    os.environ["AFTC_WARM_UP"] = f"{_MARKER}:{config._aftc_warm_up.pid}"
    os.environ["AFTC_TEST_LOCKS"] = str(_LOCKS)


def pytest_unconfigure(config):
    proc = getattr(config, "_aftc_warm_up", None)
    if proc is None:
        return
    for m in (*_MARKERS, _LOCKS, Path(f"{_LOCKS}.rw")):
        m.unlink(missing_ok=True)
    if proc.poll() is None:
        proc.kill()
    proc.wait(timeout=30)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """A test marked alone runs while no other test does; the others share. Alone: the tests
    that measure real-time behaviour (deadlines met, a link's timeout in seconds), those
    whose CLI process races a lockstep vehicle (its start, seconds on a loaded machine, is
    many seconds of the vehicle's time: a command late, a reading missed), and floods of
    datagrams that a busy receiver would partly drop. A readers-writer
    lock on a file (flock) around the whole protocol (the module fixtures' flights set up
    and torn down in it too), with a turnstile so that a waiting wall-clock test is not
    starved by the other worker's next tests. Serial runs take it uncontended."""
    path = os.environ.get("AFTC_TEST_LOCKS")
    if not path or not Path(path).exists():
        yield
        return
    alone = item.get_closest_marker("alone") is not None
    with open(path, "rb") as turnstile, open(path + ".rw", "ab") as rw:
        fcntl.flock(turnstile, fcntl.LOCK_EX)
        try:
            fcntl.flock(rw, fcntl.LOCK_EX if alone else fcntl.LOCK_SH)
        finally:
            if not alone:
                fcntl.flock(turnstile, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(rw, fcntl.LOCK_UN)
            if alone:
                fcntl.flock(turnstile, fcntl.LOCK_UN)


@pytest.fixture(autouse=True)
def _warm_up_stage_reached(request):
    """A unit test on the estimator or the batch loop waits for the warm-up to have compiled it."""
    if (marker := request.node.get_closest_marker("warm_up")) is not None:
        from sitl import warm_up_reached
        warm_up_reached(marker.args[0])


@pytest.fixture(scope="session")
def airframe():
    return load_airframe("pelican")


@pytest.fixture(scope="session")
def core_config():
    return CoreConfig(gains=load_gains("default"))
