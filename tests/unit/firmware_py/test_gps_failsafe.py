"""The GPS-loss failsafe (FS_GPS_TIMEOUT, FS_GPS_ACTION) of the Vehicle on a realistic plant.

The clock is the plant's (a fake one: simulated time, stepped by the test); the vehicle is fed
as over the HIL link (sim_bridge/runners/offline.py `_period`: HIL_GPS fixes, then HIL_SENSOR),
and a GPS outage is the fixes not handed to `Vehicle.gps` for a while: the IMU, magnetometer
and barometer go on. The vehicle settles, arms, takes off to 2.5 m and hovers, then loses GPS.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from firmware_py.core.state import X_X, X_Y, X_Z
from firmware_py.mavlink.dialect import aftc
from firmware_py.vehicle import Vehicle, vehicle_config
from sim_bridge.plant.plant import Plant
from sim_bridge.plant.world import from_flags
from sim_bridge.runners.offline import SimConfig, _period, autopilot_table

SENSORS = from_flags(["--plant", "6dof", "--sensors", "realistic", "--world-seed", "4"])
HOVER_AT = 8.0                 # s after arming: the takeoff to 2.5 m is over


@dataclasses.dataclass
class Flight:
    texts: list[tuple[float, int, str]]       # (s after arming, severity, text)
    modes: list[tuple[float, str]]            # (s after arming, mode) at each change
    status: list[tuple[float, str]]           # (s after arming, system status) at each change
    vehicle: Vehicle
    plant: Plant
    outage_xy: tuple[float, float] | None     # the true horizontal position when GPS went


def fly(outage: tuple[float, float], duration: float, params: tuple = ()) -> Flight:
    """Armed at t0, takeoff; no GPS fix handed to the vehicle during t0 + outage (s); for duration s."""
    cfg = SimConfig(world=SENSORS, params=params)
    v = Vehicle(vehicle_config(autopilot_table(cfg), cfg.airframe, cfg.home))
    p = Plant(cfg.airframe, world=SENSORS)
    w = _period(v, p)
    while v.settling and p.time_s < 60.0:
        p.step(w)
        w = _period(v, p)
    assert v.arm() is None and v.takeoff() is None
    t0, texts, modes, status, xy = p.time_s, [], [], [], None
    gps = v.gps
    while p.time_s < t0 + duration:
        rel = p.time_s - t0
        dark = outage[0] <= rel < outage[1]
        if dark and xy is None:
            xy = (float(p.state[X_X]), float(p.state[X_Y]))
        v.gps = (lambda *a: None) if dark else gps           # the fixes lost on the way
        p.step(w)
        w = _period(v, p)
        if not modes or modes[-1][1] != v.mode:
            modes.append((rel, v.mode))
        if not status or status[-1][1] != v.system_status:
            status.append((rel, v.system_status))
        texts += [(rel, *payload) for kind, payload in v.drain_events() if kind == "text"]
        if not v.armed:
            break
    v.gps = gps
    return Flight(texts, modes, status, v, p, xy)


def gps_texts(f: Flight) -> list[tuple[float, int, str]]:
    return [t for t in f.texts if "GPS" in t[2]]


def test_gps_lost_beyond_the_timeout_lands_on_dead_reckoning_and_its_return_is_reported_latched():
    f = fly(outage=(HOVER_AT, HOVER_AT + 5.0), duration=40.0)
    lost, back = gps_texts(f)
    # lost: FS_GPS_TIMEOUT (3 s) after the last fix fused (<= 0.2 s before the outage), one period late
    assert lost[1] == aftc.MAV_SEVERITY_CRITICAL and lost[2].startswith("GPS lost 3.0 s: land"), lost
    assert HOVER_AT + 2.8 < lost[0] < HOVER_AT + 3.0 + 0.01, lost
    assert ("land" in [m for t, m in f.modes if abs(t - lost[0]) < 0.01]), f.modes
    assert any(s == "critical" for t, s in f.status if abs(t - lost[0]) < 0.01), f.status
    assert back[2] == "GPS regained, land latched" and HOVER_AT + 5.0 <= back[0] < HOVER_AT + 5.3, back
    assert [m for t, m in f.modes if t > back[0]] == [], f.modes           # still landing: latched
    assert not f.vehicle.armed and f.plant.state[X_Z] < 0.1                  # landed, disarmed
    assert any(t[2] == "Landing detected, disarmed" for t in f.texts), f.texts
    # down from 2.5 m at 0.5 m/s while the dead-reckoned position held the reference: the vehicle
    # came down within 2 m of where it lost GPS
    drift = np.hypot(f.plant.state[X_X] - f.outage_xy[0], f.plant.state[X_Y] - f.outage_xy[1])
    print(f"GPS lost at {lost[0] - HOVER_AT:.3f} s of outage, landed {drift:.2f} m from there")
    assert drift < 2.0


def test_no_action_below_the_timeout_and_none_when_disabled():
    short = fly(outage=(HOVER_AT, HOVER_AT + 2.5), duration=HOVER_AT + 5.0)
    assert gps_texts(short) == [] and [m for t, m in short.modes] == ["takeoff", "hold"], short.modes
    assert short.vehicle.armed and short.vehicle.system_status == "active"
    off = fly(outage=(HOVER_AT, HOVER_AT + 6.0), duration=HOVER_AT + 7.0, params=(("FS_GPS_TIMEOUT", 0.0),))
    assert gps_texts(off) == [] and [m for t, m in off.modes] == ["takeoff", "hold"], off.modes
    assert off.vehicle.armed


def test_continue_reports_and_refuses_position_modes_until_gps_is_back():
    f = fly(outage=(HOVER_AT, HOVER_AT + 60.0), duration=HOVER_AT + 4.0,
            params=(("FS_GPS_ACTION", 0),))
    (lost,) = gps_texts(f)
    assert lost[2] == "GPS lost 3.0 s" and [m for t, m in f.modes] == ["takeoff", "hold"], (lost, f.modes)
    v = f.vehicle
    assert v.gps_lost and v.set_mode("rtl") == "GPS lost: hold or land only"
    assert v.start_mission() is not None and v.set_mode("land") is None and v.mode == "land"
