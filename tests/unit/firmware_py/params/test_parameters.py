"""The autopilot's declared parameter table: names, defaults from the code, mappings, CLI, docs."""
from __future__ import annotations

import argparse
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from firmware_py.core.config import load_gains
from firmware_py.mavlink.params import ParamTable
from firmware_py.params import docs
from firmware_py.params.binding import (core_config_from, failsafe_settings_from, gains_values, nav_settings_from,
                                        values_from_core)
from firmware_py.params.cli import add_param_arguments, params_from_args
from firmware_py.params.declarations import BY_NAME, PARAMS
from firmware_py.params.settings import FailsafeAction, FailsafeSettings, NavSettings, PlantAction

DOC = Path(__file__).resolve().parents[4] / "docs" / "parameters.md"
DEFAULTS = {d.name: d.default for d in PARAMS}
GAIN_FIELDS = ("c", "k", "ki", "phi", "integ_max")


def test_names_fit_param_id_unique_upper_and_grouped():
    names = [d.name for d in PARAMS]
    assert len(names) == len(set(names)) == len(ParamTable(PARAMS))
    assert all(len(n) <= 16 and n == n.upper() and n.isascii() for n in names)
    assert {n.split("_")[0] for n in names} == set(docs.GROUP_TITLES)
    assert all(d.description for d in PARAMS)
    assert len([n for n in names if n.startswith("SMC_")]) == 20


def test_declared_entries_the_brief_fixes():
    loop = BY_NAME["LOOP_RATE"]
    assert (loop.type, loop.default, loop.min, loop.max, loop.unit) == ("int32", 500, 50, 2000, "Hz")
    assert "restart" in loop.description
    assert DEFAULTS["MIS_TKOFF_ALT"] == 2.5 and DEFAULTS["RTL_ALT"] == 5.0
    assert DEFAULTS["FS_FAULT_ACTION"] == 0 and DEFAULTS["SYS_FAILURE_EN"] == 1
    assert BY_NAME["SMC_R_C"].unit == "1/s" and BY_NAME["SMC_Z_K"].unit == "m/s²"


@pytest.mark.parametrize("source", ["declared", "table"])
def test_defaults_are_exactly_the_core_defaults(source, core_config):
    # The table stores float32; read back as shortest decimals they are the float64 defaults.
    values = DEFAULTS if source == "declared" else ParamTable(PARAMS).values()
    cfg = core_config_from(values)
    np.testing.assert_array_equal(cfg.vector(), core_config.vector())
    assert cfg.poly is None and cfg.gains.name == "params"
    assert values_from_core(core_config) == {k: DEFAULTS[k] for k in values_from_core(core_config)}


def test_settings_defaults_are_the_tables():
    assert nav_settings_from({}) == NavSettings()
    assert failsafe_settings_from({}) == FailsafeSettings()
    nav = nav_settings_from({"MIS_STEPS": 1, "NAV_LAND_SPD": 0.3})
    assert nav.steps is True and nav.land_speed_m_s == 0.3
    fs = failsafe_settings_from({"FS_FAULT_ACTION": 2, "FS_PLANT_ACTION": 0})
    assert fs.fault_action is FailsafeAction.LAND and fs.plant_action is PlantAction.MOTORS_OFF


def test_table2_gains_through_the_table_and_back():
    table2 = load_gains("table2")
    table = ParamTable(PARAMS)
    for name, value in gains_values(table2).items():
        assert table.set(name, value) is None
    gains = core_config_from(table.values()).gains
    assert all(getattr(gains, f) == getattr(table2, f) for f in GAIN_FIELDS)
    assert table["SMC_R_K"] == pytest.approx(0.916, rel=1e-7) and gains.k[1] == 0.916


def test_enumerations_and_float32_readback():
    table = ParamTable(PARAMS)
    assert table.set("RECONF_MODE", 2) is None and table.set("FDI_METHOD", 1) is None
    assert table.set("POS_XY_KD", 2.7) is None and table.set("POS_FF", 0) is None
    cfg = core_config_from(table.values())
    assert (cfg.reconfig, cfg.fdi_method, cfg.feedforward) == ("scaling", "polynomial", False)
    assert table["POS_XY_KD"] != 2.7 and cfg.kd == (2.7, 2.7, 3.0)


def test_values_from_core_names_what_it_cannot_hold(core_config):
    cases = {
        "obs_k[p, q, r]": core_config.with_(obs_k=(0.1, 0.1, 0.1, 0.05, 0.05, 0.06)),
        "kp[x, y]": core_config.with_(kp=(2.0, 2.5, 2.0)),
        "poly": core_config.with_(poly=((1.0, 0.0),) * 4),
        "SMC_R_K": core_config.with_(gains=replace(core_config.gains, k=(40.0, 2e5, 200.0, 40.0))),
    }
    for what, cfg in cases.items():
        with pytest.raises(ValueError, match=re.escape(what)):
            values_from_core(cfg)
    scaled = core_config.with_(reconfig="scaling", angle_max=0.4, obs_l=(30.0,) * 3 + (50.0,) * 3)
    np.testing.assert_array_equal(core_config_from(values_from_core(scaled)).vector(), scaled.vector())


@pytest.mark.parametrize("name, value, reason", [
    ("SMC_R_PHI", 0.0, "out of range"),
    ("SMC_Z_K", -1.0, "out of range"),
    ("FDI_THR", math.nan, "NaN"),
    ("RECONF_MAX_LOSS", 1.0, "out of range"),
    ("RECONF_MODE", 3, "out of range"),
    ("FS_GCS_ACTION", 1.5, "not an integer"),
    ("LOOP_RATE", 10, "out of range"),
])
def test_table_refuses_invalid_values_with_a_reason(name, value, reason):
    table = ParamTable(PARAMS)
    assert reason in table.set(name, value)
    assert table[name] == ParamTable(PARAMS)[name]


def test_core_config_from_refuses_unknown_and_invalid():
    with pytest.raises(ValueError, match="did you mean SMC_R_K"):
        core_config_from({"SMC_R_KK": 1.0})
    with pytest.raises(ValueError, match="SMC_Y_PHI = 0.0: out of range"):
        core_config_from({"SMC_Y_PHI": 0.0})


def _cli(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_param_arguments(parser)
    return parser.parse_args(argv)


def test_cli_applies_file_then_params(tmp_path):
    saved = ParamTable(PARAMS)
    saved.set("SMC_R_K", 150.0)
    saved.set("NAV_ACC", 2.0)
    saved.save(tmp_path / "p.json")
    table = ParamTable(PARAMS)
    args = _cli(["--params-file", str(tmp_path / "p.json"), "--param", "NAV_ACC=3",
                 "--param", "reconf_mode=scaling", "--param", "FS_PLANT_ACTION=motors_off"])
    assert params_from_args(args, table) == []
    got = [table[n] for n in ("SMC_R_K", "NAV_ACC", "RECONF_MODE", "FS_PLANT_ACTION")]
    assert got == [150.0, 3.0, 2, 0]


@pytest.mark.parametrize("item, message", [
    ("SMC_R_KK=3", "--param SMC_R_KK=3: unknown parameter 'SMC_R_KK'; did you mean SMC_R_K"),
    ("XYZZY=1", "the list is in docs/parameters.md"),
    ("SMC_R_K=abc", "--param SMC_R_K=abc: 'abc' is not a number"),
    ("RECONF_MODE=scalin", "not a number nor one of none, addition, scaling"),
    ("SMC_R_K=-5", "--param SMC_R_K=-5: out of range [0, 10000]"),
    ("FDI_THR=nan", "NaN"),
    ("SMC_R_K", "--param 'SMC_R_K': expected NAME=VALUE"),
])
def test_cli_errors(item, message):
    table = ParamTable(PARAMS)
    errors = params_from_args(_cli(["--param", item, "--param", "NAV_ACC=2"]), table)
    assert len(errors) == 1 and message in errors[0]
    assert table["NAV_ACC"] == 2.0           # the valid one is still applied


def test_cli_params_file_errors(tmp_path):
    table = ParamTable(PARAMS)

    def errors_of(name: str, content: str | None = None) -> list[str]:
        if content is not None:
            (tmp_path / name).write_text(content)
        return params_from_args(_cli(["--params-file", str(tmp_path / name)]), table)

    assert "nope.json: no such file" in errors_of("nope.json")[0]
    assert "unreadable" in errors_of("bad.json", "{")[0]
    flat = errors_of("flat.json", json.dumps({"SMC_R_K": 1}))
    assert 'expected {"version": 1, "params": {NAME: VALUE}}' in flat[0]
    errors = errors_of("typo.json", json.dumps({"version": 1, "params": {"FDI_TRH": 0.1, "FDI_THR": 2}}))
    assert len(errors) == 2 and "did you mean FDI_THR" in errors[0] and "out of range" in errors[1]


def test_markdown_has_every_parameter_and_the_doc_is_current(tmp_path):
    text = docs.render_markdown(PARAMS)
    assert all(f"| `{d.name}` |" in text for d in PARAMS)
    assert "| `SMC_R_PHI` | float | 1.33 | 0.001 | 100 | rad/s |" in text
    assert docs.main(["--markdown", str(tmp_path / "p.md")]) == 0
    assert (tmp_path / "p.md").read_text(encoding="utf-8") == text
    assert DOC.read_text(encoding="utf-8") == text, \
        "docs/parameters.md is stale: python -m firmware_py.params.docs --markdown docs/parameters.md"


def test_estimator_parameters_build_its_configuration_vector():
    from firmware_py.core.estimator_config import EstimatorConfig
    from firmware_py.core.estimator_state import EC_GPS_DELAY, EC_GPS_P_GATE, NEC
    from firmware_py.params.binding import estimator_config_from, estimator_vector_from
    assert estimator_config_from({}) == EstimatorConfig()
    v = estimator_vector_from({"EKF_GPS_DELAY": 0.2, "EKF_GPS_P_GATE": 3.0})
    assert v.shape == (NEC,) and v[EC_GPS_DELAY] == 0.2 and v[EC_GPS_P_GATE] == 3.0
    np.testing.assert_array_equal(estimator_vector_from(DEFAULTS), EstimatorConfig().vector())
