"""parameters.toml against the code: its defaults are the code's own defaults, its enumerations
the code's enums; and the loader refuses a malformed entry, naming it."""
from __future__ import annotations

from dataclasses import fields

import pytest

from firmware_py.core.config import FDI_METHODS, RECONFIG_MODES, ROTOR_LOSS_MODES, CoreConfig, load_gains
from firmware_py.core.estimator_config import EstimatorConfig
from firmware_py.params import declarations
from firmware_py.params.binding import (estimator_config_from, failsafe_settings_from, nav_settings_from,
                                        values_from_core)
from firmware_py.params.declarations import BY_NAME, PARAMS, VALUE_NAMES
from firmware_py.params.settings import FailsafeAction, FailsafeSettings, NavSettings, PlantAction

DEFAULTS = {d.name: d.default for d in PARAMS}
# No code owns these defaults: the table is their only truth.
TABLE_ONLY = {"LOOP_RATE", "COM_ARM_CHECKS", "SYS_FAILURE_EN"}


def disagreements(defaults: dict[str, float | int]) -> list[str]:
    """Where declared defaults (by name) differ from CoreConfig(gains=load_gains("default")),
    NavSettings(), FailsafeSettings() and EstimatorConfig(), one line each."""
    core = values_from_core(CoreConfig(gains=load_gains("default")))
    out = [f"{name} = {defaults[name]!r} declared, {value!r} in CoreConfig"
           for name, value in core.items() if defaults[name] != value]
    for settings, read in ((NavSettings(), nav_settings_from), (FailsafeSettings(), failsafe_settings_from),
                           (EstimatorConfig(), estimator_config_from)):
        declared = read(defaults)
        out += [f"{type(settings).__name__}.{f.name} = {getattr(declared, f.name)!r} declared, "
                f"{getattr(settings, f.name)!r} in the code"
                for f in fields(settings) if getattr(declared, f.name) != getattr(settings, f.name)]
    return out


def test_declared_defaults_are_the_codes_defaults():
    assert disagreements(DEFAULTS) == []


def test_a_declared_default_unlike_the_codes_is_named():
    changed = DEFAULTS | {"SMC_R_K": 150.0, "NAV_ACC": 2.0, "FS_PLANT_ACTION": 0}
    assert disagreements(changed) == [
        "SMC_R_K = 150.0 declared, 200.0 in CoreConfig",
        "NavSettings.accel_m_s2 = 2.0 declared, 1.0 in the code",
        "FailsafeSettings.plant_action = <PlantAction.MOTORS_OFF: 0> declared, "
        "<PlantAction.HOLD_COMMAND: 1> in the code"]


def test_every_default_but_the_table_only_ones_has_an_owner_in_the_code():
    core = set(values_from_core(CoreConfig(gains=load_gains("default"))))
    bound = {n for n in DEFAULTS if n.split("_")[0] in ("MIS", "NAV", "RTL", "FS", "EKF")}
    assert len(bound) == len(fields(NavSettings)) + len(fields(FailsafeSettings)) + len(fields(EstimatorConfig))
    assert core | bound | TABLE_ONLY == set(DEFAULTS) and not core & bound


def test_enumerations_are_the_codes():
    actions = tuple(a.name.lower() for a in FailsafeAction)
    assert VALUE_NAMES == {"FDI_METHOD": FDI_METHODS, "RECONF_MODE": RECONFIG_MODES, "RL_MODE": ROTOR_LOSS_MODES,
                           "FS_GCS_ACTION": actions, "FS_FAULT_ACTION": actions,
                           "FS_GPS_ACTION": actions[:3],           # no return without GPS
                           "FS_PLANT_ACTION": tuple(a.name.lower() for a in PlantAction)}
    for enum in (FailsafeAction, PlantAction):       # the values are the names' indices
        assert [a.value for a in enum] == list(range(len(enum)))


def test_enumerations_descriptions_list_their_values():
    for name, labels in VALUE_NAMES.items():
        assert ", ".join(f"{i} {label}" for i, label in enumerate(labels)) in BY_NAME[name].description


ENTRY = '[X_A]\ntype = "int32"\ndefault = 0\nmin = 0\nmax = 1\nunit = ""\ndescription = "d"\n'


def test_load_reads_an_entry():
    defs, names = declarations.load(ENTRY + 'values = ["off", "on"]\n')
    assert [(d.name, d.type, d.default, d.min, d.max) for d in defs] == [("X_A", "int32", 0, 0, 1)]
    assert names == {"X_A": ("off", "on")}


@pytest.mark.parametrize("text, message", [
    (ENTRY.replace("min", "minimum"), "[X_A]: expected the keys type, default, min, max"),
    (ENTRY.replace('unit = ""\n', ""), "[X_A]: expected the keys"),
    (ENTRY.replace('"d"', "1"), "[X_A]: type, unit and description are strings"),
    (ENTRY.replace("default = 0", "default = 2"), "X_A: default outside [min, max]"),
    (ENTRY + 'values = ["off"]\n', "[X_A]: values are the lower-case names"),
    (ENTRY + 'values = ["off", "ON"]\n', "[X_A]: values are the lower-case names"),
    (ENTRY.replace('"int32"', '"float"') + 'values = ["off", "on"]\n', "[X_A]: values are"),
    (ENTRY + ENTRY, "X_A"),                      # tomllib: a table defined twice
])
def test_load_refuses_a_malformed_entry(text, message):
    with pytest.raises(ValueError) as refused:
        declarations.load(text)
    assert message in str(refused.value)
