"""The mission executor (PX4's navigator is the model), pure: given the stored items, the position estimate and the
time, which item is current, the setpoint to fly, which items were reached and when the mission ends.

Items come from the mission protocol (`mavlink.mission.MissionItem`) and are turned into `NavItem`s in the
vehicle's frame: north/east metres from home (the mocap origin; global frames by a flat-earth projection around
`links.home`, good to millimetres over a lab), altitude above home (GLOBAL: AMSL minus home's; RELATIVE_ALT: as
is; LOCAL_NED: -z), yaw from param4 in degrees (NaN: keep the yaw).

Legs: each positioned item is flown from where the previous one ended (its target, or where the mission started)
by a setpoint that moves along the straight leg at the mission speed (`NavConfig.speed_m_s`, DO_CHANGE_SPEED
changes it), speeding up and slowing down at LEG_ACCEL_M_S2, with that velocity and acceleration as
feedforward, altitude interpolated along the leg. An item is reached when the
setpoint has arrived, the vehicle is inside its acceptance radius (param2 of NAV_WAYPOINT, else the default) and
within `alt_acceptance_m` of its altitude, and then stayed for its hold time (NAV_WAYPOINT param1, NAV_LOITER_TIME
param1). NAV_TAKEOFF climbs over the point where it begins; a mission started on the ground whose first item is
no takeoff climbs to that item's altitude first (PX4 does the same). After the last item the mission has ended:
hold there (`finished`). NAV_LAND flies to its point (x = y = 0 in a global frame: where it is) and then lands (`land`);
NAV_RETURN_TO_LAUNCH flies home at the altitude it has, then lands. DO_CHANGE_SPEED is reached at once."""

from __future__ import annotations

import math
from typing import NamedTuple

from asmc_link.common.mavio import mavlink as M
from asmc_link.common.mission_items import (
    DO_CHANGE_SPEED,
    GLOBAL_FRAMES,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_RETURN_TO_LAUNCH,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    MissionItem,
)

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius (the flat-earth projection's scale)
LEG_ACCEL_M_S2 = 0.25  # the leg setpoint speeds up and slows down at this rate (a trapezoidal speed profile), given
                       # to the position loop as acceleration feedforward; without it the vehicle lagged its setpoint
                       # and overshot a corner (waypoints scenario: 0.175 m at 0.5 m/s^2, 0.10 m here; 0.017 m with)


def leg_profile(length_m: float, speed_m_s: float, accel_m_s2: float, t_s: float) -> tuple[float, float]:
    """(distance along the leg, speed) at t_s into it: a trapezoidal (or, on a short leg, triangular) profile."""
    s, v, _ = leg_profile_accel(length_m, speed_m_s, accel_m_s2, t_s)
    return s, v


def leg_profile_accel(length_m: float, speed_m_s: float, accel_m_s2: float,
                      t_s: float) -> tuple[float, float, float]:
    """`leg_profile` with the profile's acceleration along the leg: (distance, speed, acceleration)."""
    if t_s <= 0.0:
        return 0.0, 0.0, 0.0
    v = min(speed_m_s, math.sqrt(accel_m_s2 * length_m))
    ta = v / accel_m_s2
    da = 0.5 * v * ta
    tc = (length_m - 2.0 * da) / v if v > 0.0 else 0.0
    if t_s < ta:
        return 0.5 * accel_m_s2 * t_s * t_s, accel_m_s2 * t_s, accel_m_s2
    if t_s < ta + tc:
        return da + v * (t_s - ta), v, 0.0
    left = 2.0 * ta + tc - t_s
    if left <= 0.0:
        return length_m, 0.0, 0.0
    return length_m - 0.5 * accel_m_s2 * left * left, accel_m_s2 * left, -accel_m_s2


class Home(NamedTuple):
    latitude_deg: float
    longitude_deg: float
    altitude_amsl_m: float


class NavItem(NamedTuple):
    """An item in the vehicle's frame; None: not given (takeoff climbs where it is, RTL keeps its altitude)."""

    seq: int
    command: int
    north_m: float | None
    east_m: float | None
    alt_m: float | None
    hold_s: float
    radius_m: float  # 0: the default acceptance radius
    yaw_rad: float | None
    speed_m_s: float | None = None  # DO_CHANGE_SPEED


class NavConfig(NamedTuple):
    speed_m_s: float = 0.5
    acceptance_radius_m: float = 0.1
    alt_acceptance_m: float = 0.1


class NavState(NamedTuple):
    current: int  # the current item (index into the items)
    t0_s: float  # when it became current
    start: tuple[float, float, float]  # (north, east, altitude) where its leg starts
    yaw_rad: float
    speed_m_s: float
    inside_s: float | None = None  # since when the vehicle is inside the acceptance of the current item
    done: bool = False
    climb_to_m: float | None = None  # started on the ground without a NAV_TAKEOFF: climb here first (PX4 too)


class NavOutput(NamedTuple):
    north_m: float
    east_m: float
    alt_m: float
    yaw_rad: float
    vn_ff_m_s: float
    ve_ff_m_s: float
    reached: tuple[int, ...] = ()  # seqs reached this step
    finished: bool = False  # the mission ended this step (hold at the setpoint)
    land: bool = False  # the mission ended this step in a landing (NAV_LAND, NAV_RETURN_TO_LAUNCH)
    an_ff_m_s2: float = 0.0  # the leg profile's acceleration (feedforward to the position loop)
    ae_ff_m_s2: float = 0.0


def to_ned(home: Home, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """Flat-earth north/east metres of a point from home."""
    n = math.radians(lat_deg - home.latitude_deg) * EARTH_RADIUS_M
    e = math.radians(lon_deg - home.longitude_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg))
    return n, e


def nav_item(it: MissionItem, home: Home) -> NavItem:
    """A protocol item in the vehicle's frame (the protocol has checked command, frame and parameters)."""
    cmd, frame = it.command, it.frame
    yaw = math.radians(it.param4) if math.isfinite(it.param4) else None
    if cmd == DO_CHANGE_SPEED:
        return NavItem(it.seq, cmd, None, None, None, 0.0, 0.0, None, None if it.param2 == -1.0 else it.param2)
    if cmd == NAV_RETURN_TO_LAUNCH:
        return NavItem(it.seq, cmd, 0.0, 0.0, None, 0.0, 0.0, None)
    n: float | None
    e: float | None
    if frame in GLOBAL_FRAMES:
        n, e = to_ned(home, it.x * 1e-7, it.y * 1e-7)
        alt = it.z - home.altitude_amsl_m if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT) else it.z
        if cmd == NAV_LAND and it.x == 0 and it.y == 0:
            n = e = None
    else:  # LOCAL_NED: metres * 1e4, z down
        n, e, alt = it.x * 1e-4, it.y * 1e-4, -it.z
    if cmd == NAV_TAKEOFF:
        n = e = None
    hold = it.param1 if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
    radius = it.param2 if cmd == NAV_WAYPOINT else 0.0
    return NavItem(it.seq, cmd, n, e, None if cmd == NAV_LAND else alt, hold, radius, yaw)


def fence_problem(item: NavItem, min_alt_m: float, max_alt_m: float, max_distance_m: float
                  ) -> tuple[int, str] | None:
    """Why an item's point is outside the geofence (altitude [min_alt_m, max_alt_m], horizontal max_distance_m
    around home), as (MAV_MISSION_RESULT, reason), or None: checked at upload and again when the mission starts
    (the fence may have changed in between, GF_ALT_MIN / GF_ALT_MAX)."""
    if item.alt_m is not None and not min_alt_m <= item.alt_m <= max_alt_m:
        return (M.MAV_MISSION_INVALID_PARAM7, f"altitude {item.alt_m:.2f} m outside the geofence "
                f"[{min_alt_m:g}, {max_alt_m:g}] m")
    if item.north_m is not None and item.east_m is not None and math.hypot(item.north_m, item.east_m) > max_distance_m:
        return (M.MAV_MISSION_INVALID_PARAM5_X, f"({item.north_m:.2f}, {item.east_m:.2f}) m outside the "
                f"{max_distance_m:g} m geofence radius")
    return None


def start(index: int, position: tuple[float, float, float], yaw_rad: float, t_s: float, cfg: NavConfig,
          climb_to_m: float | None = None) -> NavState:
    """The mission from item `index`, its first leg starting at `position` (north, east, altitude); `climb_to_m`:
    first climb there over `position` (a mission started on the ground whose first item is no takeoff)."""
    return NavState(index, t_s, position, yaw_rad, cfg.speed_m_s, climb_to_m=climb_to_m)


def first_altitude(items: tuple[NavItem, ...], index: int) -> float | None:
    """The altitude of the first item from `index` that has one, or None if it is a takeoff (it climbs itself)."""
    for it in items[index:]:
        if it.command == NAV_TAKEOFF:
            return None
        if it.alt_m is not None:
            return it.alt_m
    return None


def target(item: NavItem, leg_start: tuple[float, float, float]) -> tuple[float, float, float]:
    """Where an item goes (north, east, altitude); what it does not give is the leg start's."""
    n0, e0, a0 = leg_start
    return (n0 if item.north_m is None else item.north_m, e0 if item.east_m is None else item.east_m,
            a0 if item.alt_m is None else item.alt_m)


def step(items: tuple[NavItem, ...], st: NavState, position: tuple[float, float, float], t_s: float,
         cfg: NavConfig) -> tuple[NavState, NavOutput]:
    """One control period of the mission: the new state and what to fly."""
    reached: list[int] = []
    while not st.done and st.current < len(items) and items[st.current].command == DO_CHANGE_SPEED:
        it = items[st.current]
        reached.append(it.seq)
        st = st._replace(current=st.current + 1, t0_s=t_s, speed_m_s=st.speed_m_s if it.speed_m_s is None
                         else it.speed_m_s)
    if st.climb_to_m is not None:  # the implicit takeoff
        n0, e0, _ = st.start
        if abs(position[2] - st.climb_to_m) > cfg.alt_acceptance_m:
            return st, NavOutput(n0, e0, st.climb_to_m, st.yaw_rad, 0.0, 0.0, tuple(reached))
        st = st._replace(climb_to_m=None, t0_s=t_s, start=(n0, e0, st.climb_to_m))
    if st.done or st.current >= len(items):
        n, e, a = st.start
        out = NavOutput(n, e, a, st.yaw_rad, 0.0, 0.0, tuple(reached), finished=not st.done)
        return st._replace(done=True), out
    it = items[st.current]
    yaw = st.yaw_rad if it.yaw_rad is None else it.yaw_rad
    n0, e0, a0 = st.start
    tn, te, ta = target(it, st.start)
    dn, de = tn - n0, te - e0
    length = math.hypot(dn, de)
    if length > 1e-6:
        s, speed, acc = leg_profile_accel(length, st.speed_m_s, LEG_ACCEL_M_S2, t_s - st.t0_s)
        if s < length:
            f = s / length
            sp = (n0 + f * dn, e0 + f * de, a0 + f * (ta - a0))
            v = speed / length
            a = acc / length
            return st, NavOutput(*sp, yaw, v * dn, v * de, tuple(reached), an_ff_m_s2=a * dn, ae_ff_m_s2=a * de)
    radius = it.radius_m if it.radius_m > 0.0 else cfg.acceptance_radius_m
    pn, pe, pa = position
    inside = math.hypot(pn - tn, pe - te) <= radius and abs(pa - ta) <= cfg.alt_acceptance_m
    inside_s = (st.inside_s if st.inside_s is not None else t_s) if inside else None
    st = st._replace(inside_s=inside_s)
    if inside_s is None or t_s - inside_s < it.hold_s:
        return st, NavOutput(tn, te, ta, yaw, 0.0, 0.0, tuple(reached))
    reached.append(it.seq)
    nxt = NavState(st.current + 1, t_s, (tn, te, ta), yaw, st.speed_m_s)
    if it.command in (NAV_LAND, NAV_RETURN_TO_LAUNCH):
        return nxt._replace(done=True), NavOutput(tn, te, ta, yaw, 0.0, 0.0, tuple(reached), land=True)
    if nxt.current >= len(items) or all(x.command == DO_CHANGE_SPEED for x in items[nxt.current:]):
        reached.extend(x.seq for x in items[nxt.current:])
        return nxt._replace(done=True, current=len(items)), NavOutput(tn, te, ta, yaw, 0.0, 0.0, tuple(reached),
                                                                     finished=True)
    return nxt, NavOutput(tn, te, ta, yaw, 0.0, 0.0, tuple(reached))
