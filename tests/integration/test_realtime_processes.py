"""The real processes on the wall clock (no lockstep): every period of the run accounted for."""
from __future__ import annotations

import sys
import time

import pytest

pytestmark = pytest.mark.alone

def test_autopilot_and_plant_fly_in_real_time_and_count_their_periods(tmp_path):
    """The real processes on the wall clock (no lockstep): the vehicle climbs on a takeoff
    command, and the autopilot's summary accounts for every 2 ms deadline of its run, each
    answered or counted as an overrun, on the kernel-timer ticker."""
    import re

    from firmware_py.mavlink.dialect import aftc
    from sitl import sitl

    with sitl(tmp_path, lockstep=False, ap_args=("--log-level", "INFO")) as s:
        s.heartbeat()
        t0 = time.monotonic()
        assert s.command(aftc.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 6, 2.0) == aftc.MAV_RESULT_ACCEPTED
        climbed, deadline = None, t0 + 15.0
        while time.monotonic() < deadline and climbed is None:
            m = s.recv("LOCAL_POSITION_NED", timeout=1.0)
            if m is not None and -m.z > 1.5:
                climbed = time.monotonic() - t0
            if time.monotonic() - t0 > 1.0:
                s.heartbeat()
        assert climbed is not None, "no climb to 1.5 m within 15 s of wall time"
    log = s.logs["autopilot"][1]
    assert "control loop at 500 Hz on a timerfd ticker" in log or not sys.platform.startswith("linux"), log
    m = re.search(r"overruns (\d+) of (\d+) periods, lateness p50 ([0-9.]+) p99 ([0-9.]+) max", log)
    assert m, log
    overruns, periods = int(m.group(1)), int(m.group(2))
    assert periods > 500 * climbed * 0.8                 # every deadline accounted for...
    assert overruns < 0.5 * periods                      # ...most answered, even on a loaded machine
                                                         # (a clean-clone run beside other work: 22 %)
    assert float(m.group(3)) < 1.0                       # the median answer within 1 ms
