"""Shared fixtures. Tests live in two folders:

- `tests/unit/`, mirroring the packages: pure code, sans-I/O protocols on fake clocks,
  kernels and figures; no process, no socket (`make test-fast`).
- `tests/integration/`: real processes, real UDP sockets on 127.0.0.1, third-party
  clients (MAVProxy, MAVSDK) and long closed-loop scenarios; marked `slow`.

Helper modules (sitl.py, mavlink_link.py, ...) sit beside this file, which puts their
folder on sys.path for every test.
"""
from pathlib import Path

import pytest

from firmware_py.airframe import load_airframe
from firmware_py.core.config import CoreConfig, load_gains

_INTEGRATION = Path(__file__).parent / "integration"


def pytest_collection_modifyitems(config, items):
    for item in items:
        if _INTEGRATION in Path(item.fspath).parents:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def airframe():
    return load_airframe("pelican")


@pytest.fixture(scope="session")
def core_config():
    return CoreConfig(gains=load_gains("default"))
