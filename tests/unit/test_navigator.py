"""The navigator alone (onboard/navigator.py): a simulated point that follows its setpoint exactly flies a
mission, so each rule (leg profile, acceptance, hold, speed change, land, return to launch, end) is checked on
the navigator's own output."""

from __future__ import annotations

import math

import pytest

from asmc_link.common.mavio import mavlink as M
from asmc_link.common.mission_items import MissionItem
from asmc_link.onboard import navigator as nav

CFG = nav.NavConfig(speed_m_s=0.5, acceptance_radius_m=0.1, alt_acceptance_m=0.1)
HOME = nav.Home(47.397742, 8.545594, 488.0)
DT = 0.005


def item(seq, cmd, n=None, e=None, alt=None, hold=0.0, radius=0.0, speed=None, yaw=None):
    return nav.NavItem(seq, cmd, n, e, alt, hold, radius, yaw, speed)


def fly(items, t_end=60.0, lag=None, start=(0.0, 0.0, 0.0)):
    """Fly with the vehicle at the setpoint (lag: None), or at the setpoint of `lag` seconds ago."""
    st = nav.start(0, start, 0.0, 0.0, CFG)
    pos = start
    log = []
    hist: list = []
    t = 0.0
    while t < t_end:
        st, out = nav.step(tuple(items), st, pos, t, CFG)
        log.append((t, out, st))
        hist.append((out.north_m, out.east_m, out.alt_m))
        if lag is None:
            pos = hist[-1]
        else:
            pos = hist[max(0, len(hist) - 1 - int(lag / DT))]
        if out.finished or out.land:
            break
        t += DT
    return log


def reached_times(log):
    return {seq: t for t, out, _ in log for seq in out.reached}


def test_takeoff_then_waypoint_legs_at_the_mission_speed_with_hold():
    items = [item(0, M.MAV_CMD_NAV_TAKEOFF, alt=1.0), item(1, M.MAV_CMD_NAV_WAYPOINT, 1.5, 0.0, 1.0, hold=1.0),
             item(2, M.MAV_CMD_NAV_WAYPOINT, 1.5, 1.5, 1.0)]
    log = fly(items)
    r = reached_times(log)
    assert list(r) == [0, 1, 2]
    assert r[0] == pytest.approx(0.0, abs=0.006)  # the point is one step behind its setpoint: takeoff at once
    # 1.5 m at 0.5 m/s, 0.25 m/s^2 up and down: 2 s + 1 s + 2 s, then the 1 s hold
    assert nav.LEG_ACCEL_M_S2 == 0.25
    assert r[1] - r[0] == pytest.approx(5.0 + 1.0, abs=0.02)
    assert r[2] - r[1] == pytest.approx(5.0, abs=0.02)
    speeds = [math.hypot(o.vn_ff_m_s, o.ve_ff_m_s) for _, o, _ in log]
    assert max(speeds) == pytest.approx(0.5, abs=1e-9)
    assert log[-1][1].finished and not log[-1][1].land
    o = log[-1][1]
    assert (o.north_m, o.east_m, o.alt_m) == (1.5, 1.5, 1.0)


def test_the_setpoint_stays_on_the_leg_and_altitude_is_interpolated_along_it():
    items = [item(0, M.MAV_CMD_NAV_WAYPOINT, 2.0, 2.0, 2.0)]
    log = fly(items, start=(0.0, 0.0, 1.0))
    for _, o, _ in log:
        assert abs(o.north_m - o.east_m) < 1e-9  # on the diagonal
        assert o.alt_m == pytest.approx(1.0 + o.north_m / 2.0, abs=1e-9)


def test_an_item_is_reached_only_inside_its_acceptance_radius_then_its_hold():
    items = [item(0, M.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 0.0, radius=0.3, hold=0.5)]
    st = nav.start(0, (0.0, 0.0, 0.0), 0.0, 0.0, CFG)
    t = 10.0  # long after the setpoint arrived
    st, out = nav.step(tuple(items), st, (0.5, 0.0, 0.0), t, CFG)
    assert out.reached == () and st.inside_s is None  # 0.5 m away: outside 0.3 m
    st, out = nav.step(tuple(items), st, (0.75, 0.0, 0.0), t + 0.1, CFG)
    assert out.reached == () and st.inside_s == t + 0.1
    st, out = nav.step(tuple(items), st, (0.75, 0.0, 0.0), t + 0.55, CFG)
    assert out.reached == ()  # 0.45 s of 0.5 s held
    st, out = nav.step(tuple(items), st, (0.75, 0.0, 0.0), t + 0.65, CFG)
    assert out.reached == (0,) and out.finished
    st2 = nav.start(0, (0.0, 0.0, 0.0), 0.0, 0.0, CFG)
    st2, out = nav.step(tuple(items), st2, (1.0, 0.0, 0.5), t, CFG)
    assert st2.inside_s is None  # the right place at the wrong altitude


def test_a_lagging_vehicle_reaches_late_but_in_order():
    items = [item(0, M.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 1.0), item(1, M.MAV_CMD_NAV_WAYPOINT, 1.0, 1.0, 1.0)]
    r_fast = reached_times(fly(items, start=(0.0, 0.0, 1.0)))
    r_lag = reached_times(fly(items, lag=1.5, start=(0.0, 0.0, 1.0)))
    assert list(r_lag) == [0, 1] and r_lag[0] > r_fast[0] + 0.5


def test_change_speed_is_reached_at_once_and_sets_the_leg_speed():
    items = [item(0, M.MAV_CMD_DO_CHANGE_SPEED, speed=0.25), item(1, M.MAV_CMD_NAV_WAYPOINT, 2.0, 0.0, 1.0)]
    log = fly(items, start=(0.0, 0.0, 1.0))
    r = reached_times(log)
    assert r[0] == 0.0  # (a DO item needs no position)
    assert max(math.hypot(o.vn_ff_m_s, o.ve_ff_m_s) for _, o, _ in log) == pytest.approx(0.25)


def test_return_to_launch_flies_home_at_its_altitude_then_lands():
    items = [item(0, M.MAV_CMD_NAV_WAYPOINT, 1.0, 1.0, 1.5), item(1, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0)]
    log = fly(items, start=(0.0, 0.0, 1.5))
    t, o, st = log[-1]
    assert o.land and not o.finished and o.reached == (1,) and st.done
    assert (o.north_m, o.east_m, o.alt_m) == (0.0, 0.0, 1.5)
    assert all(x[1].alt_m == 1.5 for x in log)


def test_land_here_and_land_at_a_point():
    here = nav.nav_item(MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND, 1, 0, 0, 0,
                                    math.nan, 0, 0, 0.0), HOME)
    assert (here.north_m, here.east_m, here.alt_m) == (None, None, None)
    log = fly([here], start=(0.3, 0.2, 1.0))
    assert log[-1][1].land and (log[-1][1].north_m, log[-1][1].east_m) == (0.3, 0.2)
    there = nav.nav_item(MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_LAND, 1, 0, 0, 0, math.nan,
                                     10000, -5000, -1.0), HOME)
    assert (there.north_m, there.east_m) == (1.0, -0.5)


def test_frames_global_relative_and_local_give_the_same_point():
    lat = HOME.latitude_deg + math.degrees(1.0 / nav.EARTH_RADIUS_M)
    x = int(round(lat * 1e7))
    y = int(round(HOME.longitude_deg * 1e7))
    rel = nav.nav_item(MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 16, 1, 0, 0, 0, 90.0, x, y, 1.0), HOME)
    amsl = nav.nav_item(MissionItem(0, M.MAV_FRAME_GLOBAL_INT, 16, 1, 0, 0, 0, math.nan, x, y, 489.0), HOME)
    loc = nav.nav_item(MissionItem(0, M.MAV_FRAME_LOCAL_NED, 16, 1, 0, 0, 0, math.nan, 10000, 0, -1.0), HOME)
    for it in (rel, amsl, loc):
        assert it.north_m == pytest.approx(1.0, abs=0.01) and it.east_m == pytest.approx(0.0, abs=0.01)
        assert it.alt_m == pytest.approx(1.0)
    assert rel.yaw_rad == pytest.approx(math.pi / 2) and amsl.yaw_rad is None


def test_leg_profile_is_continuous_and_ends_at_the_leg_length():
    for length in (0.1, 0.5, 3.0):
        prev = 0.0
        for k in range(2000):
            s, v = nav.leg_profile(length, 0.5, 0.5, k * 0.005)
            assert prev - 1e-12 <= s <= length and v >= 0.0
            assert s - prev <= 0.5 * 0.005 + 1e-9
            prev = s
        assert prev == length


def test_a_mission_started_on_the_ground_without_takeoff_climbs_first():
    items = (item(0, M.MAV_CMD_NAV_WAYPOINT, 1.0, 0.0, 1.2),)
    assert nav.first_altitude(items, 0) == 1.2
    assert nav.first_altitude((item(0, M.MAV_CMD_NAV_TAKEOFF, alt=1.0),) + items, 0) is None
    st = nav.start(0, (0.0, 0.0, 0.0), 0.0, 0.0, CFG, climb_to_m=1.2)
    st, out = nav.step(items, st, (0.0, 0.0, 0.5), 5.0, CFG)
    assert (out.north_m, out.east_m, out.alt_m, out.vn_ff_m_s) == (0.0, 0.0, 1.2, 0.0)  # straight up
    st, out = nav.step(items, st, (0.0, 0.0, 1.15), 6.0, CFG)
    assert st.climb_to_m is None and st.t0_s == 6.0 and st.start == (0.0, 0.0, 1.2)
    assert out.alt_m == 1.2 and out.north_m == 0.0  # the leg starts now, at that altitude


def test_leg_profile_acceleration_is_the_speeds_derivative_and_the_step_gives_it_along_the_leg():
    for length in (0.1, 1.5):
        for k in range(1, 2000):
            t = k * 0.005
            s, v, a = nav.leg_profile_accel(length, 0.5, 0.25, t)
            assert (s, v) == nav.leg_profile(length, 0.5, 0.25, t)
            _, v2, _ = nav.leg_profile_accel(length, 0.5, 0.25, t + 1e-6)
            if abs(v2 - v) > 1e-12 or a != 0.0:  # (away from the phase switches: a = dv/dt)
                assert a in (0.25, -0.25, 0.0) and (v2 - v) / 1e-6 == pytest.approx(a, abs=1e-3)
    items = (item(0, M.MAV_CMD_NAV_WAYPOINT, 0.0, 1.5, 1.0),)  # a leg east
    st = nav.start(0, (0.0, 0.0, 1.0), 0.0, 0.0, CFG)
    _, out = nav.step(items, st, (0.0, 0.0, 1.0), 0.5, CFG)  # speeding up
    assert out.an_ff_m_s2 == pytest.approx(0.0, abs=1e-12) and out.ae_ff_m_s2 == pytest.approx(nav.LEG_ACCEL_M_S2)
    _, out = nav.step(items, st, (0.0, 0.5, 1.0), 2.5, CFG)  # cruising
    assert out.ae_ff_m_s2 == 0.0 and out.ve_ff_m_s == pytest.approx(0.5)
    _, out = nav.step(items, st, (0.0, 1.2, 1.0), 4.5, CFG)  # slowing down
    assert out.ae_ff_m_s2 == pytest.approx(-nav.LEG_ACCEL_M_S2)
