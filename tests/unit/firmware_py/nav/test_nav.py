"""The navigator: mission items -> NavItems, flight modes and missions -> reference paths."""
import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from firmware_py.core.trajectories import Helix
from firmware_py.frames import Home
from firmware_py.mavlink.mission import MissionItem
from firmware_py.nav import (NavItem, PlanError, goto_path, hold_path, land_path, mission_path,
                             plan_from_items, rtl_path, takeoff_path)
from firmware_py.nav.path import LAND_BELOW_M, YAW_RATE

DT = 0.002           # the control period
NAN = math.nan
# a start row in flight: moving, accelerating and turning
MOVING = np.array([1.0, 2.0, 3.0, 1.5, -0.5, 0.3, 0.2, 0.1, 0.0, 0.3, 0.2])


def sampled(path, extra=2.0):
    t = np.arange(0.0, path.duration + extra, DT)
    return t, path.refs(t)


def speed(rows):
    return np.linalg.norm(rows[:, 3:6], axis=1)


def assert_smooth(rows, accel_max, tol=1e-9):
    """Continuous position and velocity at the control rate, bounded acceleration."""
    vmax = speed(rows).max()
    assert np.abs(np.diff(rows[:, 0:3], axis=0)).max() <= vmax * DT * 1.01 + 1e-9
    assert np.abs(np.diff(rows[:, 3:6], axis=0)).max() <= accel_max * DT * 1.01 + 1e-9
    assert np.linalg.norm(rows[:, 6:9], axis=1).max() <= accel_max + tol


def helix_plan(turns=1.0):
    """Waypoints every 10 degrees along the paper's helix, and the helix."""
    helix = Helix()
    t = np.arange(0.0, turns * 2 * math.pi / helix.rate + 1e-9, math.radians(10) / helix.rate)
    points = helix(t)[:, :3]
    return helix, tuple(NavItem(i, "waypoint", tuple(p)) for i, p in enumerate(points))


def rest_at(p, psi=0.0):
    row = np.zeros(11)
    row[0:3], row[9] = p, psi
    return row


# ---- paths ----------------------------------------------------------------------------

def test_helix_waypoints_are_flown_smoothly_along_the_helix():
    helix, plan = helix_plan()
    v = math.hypot(helix.radius * helix.rate, helix.climb)           # 1.005 m/s
    accel = 1.0
    path = mission_path(rest_at(plan[0].pos), plan, 0, v, accel)
    t, rows = sampled(path)
    # after the start ramp (1.5 v / accel s) the reference lags the helix by 0.75 v / accel
    exact = helix(t - 0.75 * v / accel)
    cruise = (t > 10.0) & (t < path.duration - 10.0)
    assert np.abs(rows[cruise, 0:3] - exact[cruise, 0:3]).max() < 0.05
    dv = np.linalg.norm(rows[cruise, 3:6] - exact[cruise, 3:6], axis=1)
    assert dv.max() < 0.02 * v
    centripetal = helix.radius * helix.rate ** 2
    assert_smooth(rows, math.hypot(accel, centripetal))
    assert np.abs(np.diff(rows[:, 6:9], axis=0)).max() < 0.02        # acceleration continuous too
    # it passes every waypoint, in order, without stopping in between
    times = [tr for _, tr in path.reached]
    assert np.all(np.diff(times) > 0)
    for (seq, tr), item in zip(path.reached[1:-1], plan[1:-1]):
        row = path.ref(tr)
        assert np.linalg.norm(row[0:3] - item.pos) < 1e-3 and np.linalg.norm(row[3:6]) > 0.99 * v
    assert np.linalg.norm(path.ref(path.duration)[3:9]) == 0.0
    assert path.item_at(times[10] - 0.01) == 10 and path.item_at(times[10] + 0.01) == 11


def test_square_in_steps_mode_gives_the_corners_every_hold():
    corners = [(0, 0), (10, 0), (10, 10), (0, 10), (0, 0)]
    plan = (NavItem(0, "takeoff", (NAN, NAN, 5.0)),) + tuple(
        NavItem(i + 1, "waypoint", (x, y, 5.0), hold_s=20.0) for i, (x, y) in enumerate(corners))
    path = mission_path(np.zeros(11), plan, 0, 1.0, 1.0, "steps")
    # smooth climb of 5 m at 1 m/s, ramps of 1.5 s: 1.5 + 3.5 + 1.5 s
    climb = 6.5
    assert path.reached == ((0, climb),) + tuple((i + 1, climb + 20.0 * i) for i in range(5))
    assert path.duration == pytest.approx(climb + 100.0)
    t, rows = sampled(path)
    assert_smooth(rows[t < climb], 1.0)
    assert rows[t < climb, 2].max() <= 5.0 and path.ref(climb)[2] == pytest.approx(5.0)
    for i, (x, y) in enumerate(corners):
        t_corner = climb + 20.0 * i
        for tk in (t_corner + 1e-6, t_corner + 10.0, t_corner + 20.0 - 1e-6):
            np.testing.assert_allclose(path.ref(tk), [x, y, 5, 0, 0, 0, 0, 0, 0, 0, 0], atol=1e-9)
        assert path.item_at(t_corner + 10.0) == i + 1
    assert np.all(rows[t > climb, 3:9] == 0.0)


def test_steps_hold_zero_means_distance_over_speed():
    plan = (NavItem(0, "waypoint", (0.0, 0.0, 2.0)), NavItem(1, "waypoint", (6.0, 8.0, 2.0)),
            NavItem(2, "waypoint", (6.0, 8.0, 5.0)))
    path = mission_path(rest_at((0, 0, 2)), plan, 0, 2.0, 1.0, "steps")
    assert [tr for _, tr in path.reached] == pytest.approx([0.0, 0.0, 5.0])
    assert path.duration == pytest.approx(6.5)


BUILDERS = {
    "hold": lambda s: hold_path(s, 1.0),
    "goto": lambda s: goto_path(s, (-5.0, 4.0, 6.0), 2.0, 1.0, yaw=-2.0),
    "takeoff": lambda s: takeoff_path(s, 10.0, 1.0, 1.0),
    "land": lambda s: land_path(s, 0.5, 1.0),
    "rtl": lambda s: rtl_path(s, np.zeros(3), 5.0, 2.0, 1.0, 0.5, 1.0),
    "mission": lambda s: mission_path(s, helix_plan(0.3)[1], 0, 1.5, 1.0),
    "steps": lambda s: mission_path(s, helix_plan(0.1)[1], 0, 1.5, 1.0, "steps"),
}


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_every_path_continues_the_start_row(name):
    path = BUILDERS[name](MOVING)
    np.testing.assert_allclose(path.ref(0.0), MOVING, atol=1e-9)
    np.testing.assert_allclose(path.ref(-1.0), MOVING, atol=1e-9)
    t, rows = sampled(path)
    np.testing.assert_allclose(path.refs(t[::101]), [path.ref(x) for x in t[::101]], atol=1e-12)
    # the brake keeps velocity continuous and acceleration within max(decel, |a0|) = 1
    assert_smooth(rows[t < 2.0], 1.0, tol=1e-6)
    if name != "steps":                          # then tangential and lateral accel <= 1 each
        assert_smooth(rows, math.sqrt(2.0))
    # psi_rate is psi's derivative, within the yaw-rate limit
    np.testing.assert_allclose(np.gradient(rows[1:-1, 9], DT), rows[1:-1, 10], atol=2e-3)
    assert np.abs(rows[:, 10]).max() <= max(YAW_RATE, MOVING[10]) + 1e-9
    np.testing.assert_array_equal(path.ref(path.duration + 5.0)[3:9], 0.0)


def test_hold_brakes_within_the_stopping_distance():
    v, decel = 2.0, 1.0
    start = rest_at((0, 0, 5))
    start[3] = v
    path = hold_path(start, decel)
    t, rows = sampled(path, 5.0)
    stop = path.ref(path.duration)[0]
    # v²/(2 decel) is a bang-bang brake; a continuous deceleration costs half as much again
    assert v ** 2 / (2 * decel) < stop <= v ** 2 / (2 * decel) + 0.25 * v ** 2 / decel + 1e-9
    assert np.all(np.diff(rows[:, 0]) >= 0.0)                        # never backs up
    assert np.abs(rows[:, 6]).max() <= decel + 1e-9
    assert_smooth(rows, decel)
    assert np.abs(rows[t >= path.duration] - [stop, 0, 5, 0, 0, 0, 0, 0, 0, 0, 0]).max() < 1e-9


def test_takeoff_reaches_the_altitude_and_stays():
    path = takeoff_path(rest_at((3, 4, 0), psi=1.0), 10.0, 1.5, 1.0)
    t, rows = sampled(path, 30.0)
    assert rows[:, 2].max() == pytest.approx(10.0) and np.all(np.diff(rows[:, 2]) >= 0.0)
    assert rows[:, 5].max() == pytest.approx(1.5)
    assert np.abs(rows[:, [0, 1, 9]] - [3, 4, 1]).max() < 1e-12
    assert np.abs(rows[t >= path.duration] - [3, 4, 10, 0, 0, 0, 0, 0, 0, 1, 0]).max() < 1e-9
    assert_smooth(rows, 1.0)
    # already higher: no descent
    assert takeoff_path(rest_at((0, 0, 12)), 10.0).ref(100.0)[2] == 12.0


def test_land_descends_through_the_ground_and_presses_down():
    path = land_path(rest_at((1, 2, 8)), 0.5, 1.0)
    t, rows = sampled(path, 10.0)
    touchdown = t[np.argmax(rows[:, 2] <= 0.0)]
    assert path.ref(touchdown)[5] == pytest.approx(-0.5, abs=1e-3)      # at the descent speed
    assert rows[:, 5].min() == pytest.approx(-0.5)
    assert path.ref(path.duration + 1)[2] == -LAND_BELOW_M
    assert_smooth(rows, 1.0)


def test_rtl_climbs_goes_home_and_lands():
    start = rest_at((30.0, -40.0, 2.0))
    start[3:6] = (1.0, 1.0, 0.0)
    path = rtl_path(start, np.zeros(3), 5.0, 3.0, 1.0, 0.5, 1.0)
    t, rows = sampled(path)
    assert rows[:, 2].max() == pytest.approx(5.0)
    top = rows[:, 2] > 4.999
    horizontal = np.hypot(rows[:, 0], rows[:, 1])
    assert horizontal[top][0] > 45.0 and horizontal[top][-1] < 1e-6       # flies home at rtl_alt
    assert np.all(horizontal[t > t[top][-1]] < 1e-6)                      # then descends there
    assert speed(rows).max() == pytest.approx(3.0)
    np.testing.assert_allclose(path.ref(path.duration + 1)[0:3], [0, 0, -LAND_BELOW_M], atol=1e-9)
    assert_smooth(rows, 1.0, tol=1e-6)
    # already above rtl_alt: goes home at its altitude
    high = rtl_path(rest_at((10, 0, 20)), np.zeros(3), 5.0)
    assert high.refs(np.arange(0, high.duration, 0.1))[:, 2].max() == 20.0


def test_goto_arrives_and_turns_at_the_yaw_rate():
    path = goto_path(rest_at((0, 0, 5)), (30.0, 40.0, 5.0), 2.0, 1.0, yaw=math.pi / 2)
    t, rows = sampled(path, 10.0)
    np.testing.assert_allclose(path.ref(path.duration + 1), [30, 40, 5, 0, 0, 0, 0, 0, 0, math.pi / 2, 0],
                               atol=1e-9)
    assert speed(rows).max() == pytest.approx(2.0)
    assert rows[:, 10].max() == pytest.approx(YAW_RATE)
    # straight line: the cross-track distance is zero
    assert np.abs(rows[:, 0] * 0.8 - rows[:, 1] * 0.6).max() < 1e-9
    assert_smooth(rows, 1.0)


def test_mission_speed_changes_holds_and_stops():
    plan = (NavItem(0, "waypoint", (0.0, 0.0, 5.0)), NavItem(1, "waypoint", (20.0, 0.0, 5.0)),
            NavItem(2, "speed", speed=3.0), NavItem(3, "waypoint", (60.0, 0.0, 5.0), hold_s=4.0),
            NavItem(4, "speed", speed=-2.0), NavItem(5, "waypoint", (80.0, 0.0, 5.0)),
            NavItem(6, "land", (NAN, NAN, NAN)))
    path = mission_path(rest_at((0, 0, 5)), plan, 0, 1.0, 1.0)
    t, rows = sampled(path, 5.0)
    x, v = rows[:, 0], rows[:, 3]
    assert v[(x > 5) & (x < 19)] == pytest.approx(1.0)               # no slowing at waypoint 1
    assert v[(x > 30) & (x < 50)] == pytest.approx(3.0)              # 3 m/s after it
    reached = dict(path.reached)
    assert reached[2] == reached[1] and path.item_at(reached[1] + 0.1) == 3
    hold = (t > reached[3]) & (t < reached[3] + 4.0)
    assert np.all(rows[hold, 0] == pytest.approx(60.0)) and np.all(speed(rows[hold]) == 0.0)
    assert path.item_at(reached[3] + 3.9) == 3 and path.item_at(reached[3] + 4.1) == 5
    assert v[(x > 65) & (x < 75)] == pytest.approx(1.0)              # back to the default
    assert path.ref(reached[6])[2] == pytest.approx(0.0, abs=1e-9)    # land reached at the ground
    assert path.ref(path.duration + 1)[0:3] == pytest.approx([80, 0, -LAND_BELOW_M])
    assert path.item_at(path.duration + 1) == 6
    assert_smooth(rows, 1.0)
    # resuming at item 3 from flight continues from the start row
    resumed = mission_path(MOVING, plan, 3, 3.0, 1.0)
    assert [s for s, _ in resumed.reached] == [3, 4, 5, 6]
    assert resumed.item_at(0.0) == 3


def test_smooth_mission_rounds_corners_and_stops_at_reversals():
    corners = [(0, 0), (10, 0), (10, 10), (0, 10), (0, 0), (10, 0)]      # a square, then back
    plan = tuple(NavItem(i, "waypoint", (x, y, 5.0)) for i, (x, y) in enumerate(corners))
    plan += (NavItem(6, "waypoint", (0.0, 0.0, 5.0)),)
    path = mission_path(rest_at((0, 0, 5)), plan, 0, 3.0, 1.0)
    t, rows = sampled(path)
    assert np.all(np.isfinite(rows))
    reached = dict(path.reached)
    assert [np.linalg.norm(path.ref(reached[i])[3:6]) > 0.5 for i in range(1, 7)] \
        == [True, True, True, True, False, False]                       # 180 deg at item 5: stop
    # 3 m/s is too fast for the rounded corners: the sections slow to keep v² kappa <= accel
    assert speed(rows).max() < 3.0
    assert_smooth(rows, math.sqrt(2.0))                                 # tangential + lateral


def test_mission_takeoff_then_yaw_turn_at_the_waypoint():
    plan = (NavItem(0, "takeoff", (NAN, NAN, 3.0), yaw=1.0),
            NavItem(1, "waypoint", (5.0, 0.0, 3.0), yaw=-math.pi / 2),
            NavItem(2, "rtl"))
    path = mission_path(rest_at((0, 0, 0)), plan, 0, 1.0, 1.0, rtl_alt=4.0)
    t, rows = sampled(path)
    reached = dict(path.reached)
    climb = t <= reached[0]
    np.testing.assert_allclose(rows[climb, 0:2], 0.0, atol=1e-12)    # vertical climb first
    assert path.ref(reached[0])[2] == pytest.approx(3.0)
    assert path.ref(reached[0] - 1e-3)[9] == pytest.approx(1.0)       # turned while climbing
    np.testing.assert_allclose(path.ref(reached[1]), [5, 0, 3, 0, 0, 0, 0, 0, 0, -math.pi / 2, 0], atol=1e-9)
    assert rows[:, 2].max() == pytest.approx(4.0)                    # RTL climbs to its altitude
    np.testing.assert_allclose(path.ref(path.duration)[0:3], [0, 0, -LAND_BELOW_M], atol=1e-9)
    np.testing.assert_allclose(np.gradient(rows[:, 9], DT)[1:-1], rows[1:-1, 10], atol=2e-3)


def test_empty_or_finished_mission_holds():
    path = mission_path(MOVING, helix_plan(0.1)[1], first_index=99)
    assert path.reached == () and path.item_at(1.0) == -1
    np.testing.assert_allclose(path.ref(100.0)[0:3], hold_path(MOVING).ref(100.0)[0:3])


# ---- plan ------------------------------------------------------------------------------

HOME = Home(47.0, 8.0, 500.0)
REL, AMSL = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_INT


def item(seq, command, east=0.0, north=0.0, z=0.0, frame=REL, p1=0.0, p2=0.0, p4=NAN, here=False):
    lat, lon, _ = HOME.to_global(east, north, 0.0)
    x, y = (0, 0) if here else (round(lat * 1e7), round(lon * 1e7))
    return MissionItem(seq, frame, command, 0, 1, p1, p2, 0.0, p4, x, y, z)


def test_plan_converts_frames_yaw_and_params():
    items = [item(0, mav.MAV_CMD_NAV_TAKEOFF, z=10.0, here=True, p4=90.0),
             item(1, mav.MAV_CMD_NAV_WAYPOINT, 100.0, 50.0, 12.0, p1=3.0, p2=0.5, p4=0.0),
             item(2, mav.MAV_CMD_NAV_WAYPOINT, -20.0, 30.0, 515.0, frame=AMSL, p4=45.0),
             item(3, mav.MAV_CMD_DO_CHANGE_SPEED, frame=mav.MAV_FRAME_MISSION, p1=1.0, p2=4.0),
             item(4, mav.MAV_CMD_NAV_LOITER_TIME, 5.0, 5.0, 8.0, p1=7.0),
             item(5, mav.MAV_CMD_NAV_LAND, 5.0, -5.0)]
    plan = plan_from_items(items, HOME)
    assert [n.kind for n in plan] == ["takeoff", "waypoint", "waypoint", "speed", "loiter", "land"]
    assert [n.seq for n in plan] == list(range(6))
    takeoff, wp, wp_amsl, spd, loiter, land = plan
    assert math.isnan(takeoff.pos[0]) and math.isnan(takeoff.pos[1]) and takeoff.pos[2] == 10.0
    assert takeoff.yaw == pytest.approx(0.0)                          # 90 deg = east = psi 0
    np.testing.assert_allclose(wp.pos, (100.0, 50.0, 12.0), atol=0.02)   # degE7 ~ 1 cm
    assert (wp.hold_s, wp.radius, wp.yaw) == (3.0, 0.5, pytest.approx(math.pi / 2))   # north
    np.testing.assert_allclose(wp_amsl.pos, (-20.0, 30.0, 15.0), atol=0.02)
    assert wp_amsl.yaw == pytest.approx(math.pi / 4)
    assert spd.speed == 4.0 and spd.pos is None
    assert loiter.hold_s == 7.0 and math.isnan(loiter.yaw)
    np.testing.assert_allclose(land.pos[:2], (5.0, -5.0), atol=0.02)
    assert math.isnan(land.pos[2])
    assert plan_from_items([item(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, 2, p4=270.0)], HOME)[0].yaw \
        == pytest.approx(-math.pi)                                    # west, wrapped to [-pi, pi)
    assert np.all(np.isnan(plan_from_items([item(0, mav.MAV_CMD_NAV_LAND, here=True)], HOME)[0].pos))
    # the plan flies: the land descends at its position
    path = mission_path(np.zeros(11), plan, 0)
    np.testing.assert_allclose(path.ref(path.duration)[0:3], (*land.pos[:2], -LAND_BELOW_M), atol=1e-9)


@pytest.mark.parametrize("items, seq, reason", [
    ([item(0, mav.MAV_CMD_NAV_LAND, here=True), item(1, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, 5)], 1, "LAND"),
    ([item(0, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH), item(1, mav.MAV_CMD_DO_CHANGE_SPEED, p2=2.0)], 1, "RTL"),
    ([item(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, 5), item(1, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, -0.6)], 1, "below"),
    ([item(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, 400.0, frame=AMSL)], 0, "below"),
    ([item(0, mav.MAV_CMD_NAV_WAYPOINT, 10_001.0, 0.0, 5)], 0, "km from home"),
    ([item(0, mav.MAV_CMD_NAV_WAYPOINT, 5, 5, 5, here=True)], 0, "km from home"),    # (0, 0) is far
    ([item(0, mav.MAV_CMD_NAV_TAKEOFF, z=0.3, here=True)], 0, "takeoff altitude"),
    ([item(0, mav.MAV_CMD_DO_CHANGE_SPEED, p2=0.0)], 0, "speed"),
    ([item(0, mav.MAV_CMD_DO_CHANGE_SPEED, p2=25.0)], 0, "speed"),
    ([item(0, mav.MAV_CMD_DO_CHANGE_SPEED, p1=2.0, p2=1.0)], 0, "climb"),
    ([item(0, mav.MAV_CMD_NAV_LOITER_UNLIM, 1, 1, 5)], 0, "not flown"),
    ([item(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, 5, frame=mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)], 0, "frame"),
    ([item(0, mav.MAV_CMD_NAV_WAYPOINT, 1, 1, NAN)], 0, "not finite"),
])
def test_plan_rejects_what_cannot_be_flown(items, seq, reason):
    with pytest.raises(PlanError) as err:
        plan_from_items(items, HOME)
    assert err.value.seq == seq and reason in err.value.reason


def test_plan_accepts_speed_sentinels_and_an_empty_mission():
    plan = plan_from_items([item(0, mav.MAV_CMD_DO_CHANGE_SPEED, p2=-1.0),
                            item(1, mav.MAV_CMD_DO_CHANGE_SPEED, p2=-2.0)], HOME)
    assert [n.speed for n in plan] == [-1.0, -2.0]
    assert plan_from_items([], HOME) == ()
