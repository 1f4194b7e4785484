"""SMC step responses: the paper's tuning experiment (z = 1 m, phi = theta = psi = 0.3 rad at t = 1 s)."""
import numpy as np
import pytest

from firmware_py.core.config import CoreConfig, load_gains
from sim_bridge.runners.step_response import fitness, step_response


@pytest.mark.parametrize("channel,settle_s", [(0, 1.0), (1, 1.0), (2, 1.0), (3, 1.5)])
def test_default_gains_step_response(airframe, core_config, channel, settle_s):
    t, ref, out = step_response(core_config, airframe, duration_s=5.0, channels=(channel,))
    e = ref[:, channel] - out[:, channel]
    step = ref[-1, channel] - ref[0, channel]
    after = t >= 1.0 + settle_s
    assert np.max(np.abs(e[after])) < 0.05 * step         # within 5 % after settle_s
    overshoot = np.max(-(e[t >= 1.0]) * np.sign(step)) / step
    assert overshoot < 0.10
    others = [c for c in range(4) if c != channel]
    assert np.max(np.abs(out[:, others] - ref[:, others])) < 0.02   # channels decoupled


def test_all_steps_at_once_and_fitness(airframe, core_config):
    t, ref, out = step_response(core_config, airframe, duration_s=5.0)
    fit = fitness(t, ref, out)
    assert fit.shape == (4,)
    assert np.all(fit > 5.0) and np.all(fit <= 10.0)    # 1 / (mse + 0.1) <= 10


def test_table2_roll_has_little_authority(airframe):
    """k_phi = 0.916 rad/s^2 (Table II) cannot move roll by 0.3 rad quickly."""
    core = CoreConfig(gains=load_gains("table2"))
    t, ref, out = step_response(core, airframe, duration_s=3.0, channels=(1,))
    t2, ref2, out2 = step_response(CoreConfig(gains=load_gains("default")), airframe,
                                   duration_s=3.0, channels=(1,))
    assert np.mean((ref - out)[:, 1] ** 2) > 3 * np.mean((ref2 - out2)[:, 1] ** 2)
