"""Detector plug-ins for the tests (firmware_py/fdi_plugin.py's protocol), flown by path:
`--fdi-plugin tests/fdi_plugins.py:Raising`. Each flies the bundled residual detector until
AFTC_TEST_FAIL_AT (s of flight time, default 5) and then misbehaves its own way."""
import os
import time

import numpy as np

from firmware_py.fdi_plugin import BundledDetector, Estimate

FAIL_AT_S = float(os.environ.get("AFTC_TEST_FAIL_AT", "5"))


class _Misbehaving(BundledDetector):
    def __init__(self) -> None:
        super().__init__("residual")
        self.name = type(self).__name__.lower()

    def update(self, m):
        est = super().update(m)
        return self.misbehave(est) if m.t >= FAIL_AT_S else est


class Raising(_Misbehaving):
    def misbehave(self, est):
        raise RuntimeError("the test's detector gave up")


class Stalling(_Misbehaving):
    def misbehave(self, est):
        time.sleep(30)
        return est


class NaNs(_Misbehaving):
    def misbehave(self, est):
        return Estimate(np.full_like(est.loss, np.nan), est.isolated)


class NaNsOnSecond(_Misbehaving):
    """NaN on vehicle 1 of a batch only."""
    def misbehave(self, est):
        loss = est.loss.copy()
        loss[1:2] = np.nan
        return Estimate(loss, est.isolated, est.thrust_scale)


class Quiet:
    """A plug-in of the protocol alone (no bundled code): never detects anything."""
    name = "quiet"

    def reset(self, n, airframe, dt):
        self.n = n

    def update(self, m):
        return Estimate(np.zeros((self.n, 4)), np.zeros((self.n, 4), dtype=bool))


class WrongShape(Quiet):
    def update(self, m):
        return Estimate(np.zeros((self.n, 3)), np.zeros((self.n, 3), dtype=bool))


class NotADetector:
    name = "nothing"
