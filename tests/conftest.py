import pytest

from firmware_py.airframe import load_airframe
from firmware_py.core.config import CoreConfig, load_gains


@pytest.fixture(scope="session")
def airframe():
    return load_airframe("pelican")


@pytest.fixture(scope="session")
def core_config():
    return CoreConfig(gains=load_gains("default"))
