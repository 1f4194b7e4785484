"""The autopilot never reads the true fault: it is injected in the plant alone and
the firmware's observer finds it. Observer convergence per motor."""
import ast
import inspect
from pathlib import Path

import numpy as np
import pytest

import firmware_py
from firmware_py.core.config import CoreConfig, load_gains
from firmware_py.core.flight_core import D_FFILT, FlightCore
from sim_bridge.plant.faults import MotorFault
from sim_bridge.runners.offline import SimConfig, simulate

FIRMWARE = Path(firmware_py.__file__).parent
PAPER_FDI = CoreConfig(gains=load_gains("default"), fdi_method="inversion")


def test_firmware_never_imports_the_plant():
    offenders = []
    for py in FIRMWARE.rglob("*.py"):
        for node in ast.walk(ast.parse(py.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{py.name}: {n}" for n in names if n.split(".")[0] in ("sim_bridge", "gcs_scripts")]
    assert offenders == []


def test_firmware_never_reads_the_plant_truth_message():
    """AFTC_PLANT_TRUTH is relayed by its header alone: no firmware code names its fields,
    constructs it or decodes it (the only mention is the id the relay recognises)."""
    from firmware_py.mavlink.dialect import aftc
    fields = set(aftc.MAVLink_aftc_plant_truth_message.fieldnames) - {"time_usec", "status"}
    offenders = []
    for py in FIRMWARE.rglob("*.py"):
        if "dialect" in py.parts:
            continue
        for node in ast.walk(ast.parse(py.read_text())):
            if isinstance(node, ast.Attribute) and (node.attr in fields or "plant_truth_message" in node.attr):
                offenders.append(f"{py.name}:{node.lineno} .{node.attr}")
    assert offenders == []


def test_core_step_takes_no_fault_input():
    params = list(inspect.signature(FlightCore.step).parameters)
    assert params == ["self", "state", "X", "ACC", "REF", "t", "W_out", "diag"]


@pytest.mark.parametrize("motor", [1, 2, 3, 4])
@pytest.mark.parametrize("loss", [0.1, 0.4, 0.7])
def test_observer_finds_plant_fault_per_motor(motor, loss):
    """The paper's world and its FDI, the observer's inversion (the residual detector's own
    test, in the realistic world: test_residual_fdi.py)."""
    onset = 8.0
    rec = simulate(SimConfig(trajectory="hover", duration_s=onset + 3.0, core=PAPER_FDI,
                             faults=(MotorFault(motor, loss, onset),), fault_free_companion=False))
    assert rec.completed
    assert rec.detected[0] and onset < rec.t_detect[0] < onset + 0.3
    assert list(np.nonzero(rec.isolated[0])[0] + 1) == [motor]
    est = rec.diag[:, 0, D_FFILT:D_FFILT + 4]
    t = rec.t
    sel = t >= onset + 1.0
    assert np.max(np.abs(est[sel, motor - 1] - loss)) <= 0.05
    healthy = [j for j in range(4) if j != motor - 1]
    assert np.max(np.abs(est[sel][:, healthy])) <= 0.05
    assert np.all(np.abs(est[t < onset]) < 1e-6)          # nothing before the fault
