"""Flight modes (issue 10, item 4): the one mode table (asmc_link.common.protocol.MODES) in PX4's custom_mode layout
as MAVSDK 4.1 and QGroundControl read it, MAV_STANDARD_MODE, the base_mode flags; the commander's decisions on a
real Autopilot flown in process (the simulator's plant, mocap on and off); and the bus's derivation of the flight
state from what the vehicle sends (HEARTBEAT + EXTENDED_SYS_STATE, built by the real stream builders) checked
against the autopilot's own state at every control step of a flight through every mode."""

from __future__ import annotations

import math

import pytest

from asmc_link.common import protocol as P
from asmc_link.common.mavio import mavlink as M
from asmc_link.common.mavio import new_mav
from asmc_link.common.protocol import FlightMode, FlightState
from asmc_link.onboard.mavlink import streams
from tests.unit.test_position_hold import Flight

MAV = new_mav(1, 1)


def test_the_table_is_px4s_layout_and_standard_modes():
    # px4_custom_mode.h: main MANUAL=1 ALTCTL=2 POSCTL=3 AUTO=4 ACRO=5 OFFBOARD=6 STABILIZED=7; AUTO sub READY=1
    # TAKEOFF=2 LOITER=3 MISSION=4 RTL=5 LAND=6; main in bits 16-23, sub in bits 24-31
    expect = {FlightMode.READY: 0x01040000, FlightMode.TAKEOFF: 0x02040000, FlightMode.HOLD: 0x03040000,
              FlightMode.MISSION: 0x04040000, FlightMode.RTL: 0x05040000, FlightMode.LAND: 0x06040000,
              FlightMode.ALTITUDE: 0x00020000, FlightMode.POSITION: 0x00030000, FlightMode.OFFBOARD: 0x00060000}
    assert {m: P.custom_mode(m) for m in FlightMode} == expect
    for m in FlightMode:
        assert P.mode_of_custom(P.custom_mode(m)) == m
        info = P.MODES[m]
        assert P.mode_of_main_sub(info.main, info.sub) == m and P.MODE_NAMES[info.name] == m
    assert P.mode_of_custom(0) is None and P.mode_of_custom(0x03040001) is None  # reserved bits set
    assert P.mode_of_main_sub(P.PX4_MAIN_POSCTL, 7) == FlightMode.POSITION  # sub ignored outside AUTO
    assert P.mode_of_main_sub(P.PX4_MAIN_AUTO, 0) is None and P.mode_of_main_sub(P.PX4_MAIN_MANUAL, 0) is None
    std = {M.MAV_STANDARD_MODE_POSITION_HOLD: FlightMode.POSITION, M.MAV_STANDARD_MODE_ALTITUDE_HOLD:
           FlightMode.ALTITUDE, M.MAV_STANDARD_MODE_MISSION: FlightMode.MISSION, M.MAV_STANDARD_MODE_LAND:
           FlightMode.LAND, M.MAV_STANDARD_MODE_TAKEOFF: FlightMode.TAKEOFF,
           M.MAV_STANDARD_MODE_SAFE_RECOVERY: FlightMode.RTL}
    assert {s: P.mode_of_standard(s) for s in range(10) if P.mode_of_standard(s)} == std
    # the named MAVLink numbers the contract spells out (it imports nothing) are pymavlink's
    assert (P.MODE_FLAG_CUSTOM_MODE_ENABLED, P.MODE_FLAG_AUTO_ENABLED, P.MODE_FLAG_GUIDED_ENABLED,
            P.MODE_FLAG_STABILIZE_ENABLED, P.MODE_FLAG_MANUAL_INPUT_ENABLED, P.MODE_FLAG_SAFETY_ARMED) == (
        M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, M.MAV_MODE_FLAG_AUTO_ENABLED, M.MAV_MODE_FLAG_GUIDED_ENABLED,
        M.MAV_MODE_FLAG_STABILIZE_ENABLED, M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED, M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert (P.LANDED_ON_GROUND, P.LANDED_IN_AIR, P.LANDED_TAKEOFF, P.LANDED_LANDING, P.MAV_STATE_CRITICAL) == (
        M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_TAKEOFF,
        M.MAV_LANDED_STATE_LANDING, M.MAV_STATE_CRITICAL)


def test_base_mode_flags_as_px4_sets_them():
    f = M
    auto = f.MAV_MODE_FLAG_AUTO_ENABLED | f.MAV_MODE_FLAG_GUIDED_ENABLED | f.MAV_MODE_FLAG_STABILIZE_ENABLED
    assert P.base_mode(FlightMode.HOLD, False) == f.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | auto
    assert P.base_mode(FlightMode.HOLD, True) == (f.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | auto
                                                  | f.MAV_MODE_FLAG_SAFETY_ARMED)
    assert P.base_mode(FlightMode.ALTITUDE, False) == (f.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                                       | f.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
                                                       | f.MAV_MODE_FLAG_STABILIZE_ENABLED)
    assert P.base_mode(FlightMode.POSITION, False) & f.MAV_MODE_FLAG_GUIDED_ENABLED
    assert not P.base_mode(FlightMode.POSITION, False) & f.MAV_MODE_FLAG_AUTO_ENABLED
    assert P.base_mode(FlightMode.OFFBOARD, True) & auto == auto


def _bus_state(f: Flight) -> FlightState:
    """The flight state as the bridge derives it from the frames the vehicle's streams build now."""
    st = f.ap.status()
    hb = streams.heartbeat(MAV, st)
    ess = streams.extended_sys_state(MAV, st)
    return P.flight_state_of(bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED),
                             hb.system_status == M.MAV_STATE_CRITICAL, P.mode_of_custom(hb.custom_mode),
                             ess.landed_state)


def _fly_checked(f: Flight, seconds: float) -> None:
    for _ in range(int(seconds * f.sim.rate_hz)):
        f.run(1.0 / f.sim.rate_hz)
        assert _bus_state(f) == f.ap.state, (f.ap.state, f.ap.mode)


def test_every_mode_in_flight_and_the_bus_state_follows_the_vehicle_at_every_step():
    f = Flight("disturbance.wind.enabled=false")
    cm, ap = f.cm, f.ap
    f.run(0.5)
    assert ap.mode == FlightMode.READY and _bus_state(f) == FlightState.DISARMED
    assert cm.change_mode(FlightMode.HOLD).reason is None and ap.mode == FlightMode.HOLD  # remembered, disarmed
    assert cm.arm().reason is None and ap.state == FlightState.ARMED and _bus_state(f) == FlightState.ARMED
    assert cm.change_mode(FlightMode.TAKEOFF).reason is None and ap.state == FlightState.TAKEOFF
    _fly_checked(f, 6.0)
    assert ap.state == FlightState.FLYING and ap.mode == FlightMode.HOLD and ap.hold_ne is not None
    assert cm.change_mode(FlightMode.READY) == (M.MAV_RESULT_DENIED, "ready: in flight (flying), land first")
    assert cm.change_mode(FlightMode.ALTITUDE).reason is None
    assert ap.mode == FlightMode.ALTITUDE and ap.hold_ne is None and ap.setpoint[1:3] == (0.0, 0.0)
    _fly_checked(f, 0.5)
    assert cm.change_mode(FlightMode.POSITION).reason is None and ap.hold_ne is not None
    assert ap.mode == FlightMode.POSITION
    _fly_checked(f, 0.5)
    assert cm.setpoint(ap.setpoint[0], 0.05, 0.0, 0.0) is None and ap.mode == FlightMode.ALTITUDE  # a tilt
    assert cm.change_mode(FlightMode.HOLD).reason is None and ap.setpoint[1:3] == (0.0, 0.0)
    assert cm.position_setpoint(0.2, 0.0, 0.5, 0.0) is None and ap.mode == FlightMode.HOLD
    assert cm.velocity_setpoint(0.1, 0.0, 0.5, 0.0) is None and ap.mode == FlightMode.POSITION
    _fly_checked(f, 1.0)  # the velocity stream stops: hold
    assert ap.mode == FlightMode.HOLD
    assert cm.change_mode(FlightMode.MISSION).reason is None and ap.state == FlightState.MISSION
    _fly_checked(f, 0.5)
    assert cm.change_mode(FlightMode.LAND).reason is None and ap.state == FlightState.LANDING
    assert ap.mode == FlightMode.LAND
    _fly_checked(f, 6.0)
    assert ap.state == FlightState.DISARMED and ap.mode == FlightMode.READY


@pytest.mark.parametrize("mode, reason", [
    (FlightMode.MISSION, "disarmed"),
    (FlightMode.LAND, "not flying"),
    (FlightMode.TAKEOFF, "disarmed"),
])
def test_refusals_have_their_reason_and_change_nothing(mode, reason):
    f = Flight("sensors.mocap.enabled=false", "disturbance.wind.enabled=false")
    f.run(0.5)
    before = (f.ap.state, f.ap.mode, f.ap.setpoint, f.ap.hold_ne)
    assert f.cm.change_mode(mode) == (M.MAV_RESULT_DENIED, reason)
    assert (f.ap.state, f.ap.mode, f.ap.setpoint, f.ap.hold_ne) == before


def test_hold_without_an_absolute_position_holds_the_dead_reckoned_position_level():
    f = Flight("sensors.mocap.enabled=false", "disturbance.wind.enabled=false")
    f.run(0.5)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(5.0)
    assert f.cm.setpoint(0.5, 0.05, 0.0, 0.0) is None and f.ap.mode == FlightMode.ALTITUDE
    assert f.ap.hold_ne is None
    assert f.cm.change_mode(FlightMode.HOLD).reason is None
    assert f.ap.mode == FlightMode.HOLD and f.ap.setpoint[1:3] == (0.0, 0.0)
    assert f.ap.hold_ne is not None and not f.ap.position_ok and f.ap.local_position_ok  # on the flow
    f.run(2.0)
    assert f.ap.state == FlightState.FLYING and abs(f.sim.plant.state[2] + 0.5) < 0.1


def test_position_mode_flies_on_flow_and_is_refused_when_the_flow_is_lost():
    """No mocap: position mode is accepted on the flow's dead reckoning (PX4's local position); with the flow
    out (a dropout from 8 s) there is no valid position: refused with the reason, nothing changes, and the hold
    falls back to the level attitude mode until the flow is back."""
    f = Flight("sensors.mocap.enabled=false", "disturbance.wind.enabled=false",
               "faults.sensors=[{t_s: 8, duration_s: 3, sensor: flow, kind: dropout}]")
    f.run(0.5)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(5.0)
    assert f.cm.change_mode(FlightMode.POSITION).reason is None and f.ap.mode == FlightMode.POSITION
    f.cm.change_mode(FlightMode.HOLD)
    f.run(3.0)  # t = 8.5 s: the flow out for 0.5 s
    assert not f.ap.local_position_ok
    before = (f.ap.state, f.ap.mode, f.ap.setpoint, f.ap.hold_ne)
    assert f.cm.change_mode(FlightMode.POSITION) == (
        M.MAV_RESULT_DENIED, "position: no valid position (motion capture or optical flow)")
    assert (f.ap.state, f.ap.mode, f.ap.setpoint, f.ap.hold_ne) == before
    f.run(0.1)
    assert f.ap.ref.phi[0] == 0.0 and f.ap.ref.theta[0] == 0.0  # no position loop: level
    f.run(3.0)  # the flow back at 11 s
    assert f.ap.local_position_ok and f.cm.change_mode(FlightMode.POSITION).reason is None


def test_return_to_launch_climbs_flies_home_lands_and_disarms():
    """Mode rtl from 0.6 m north-east of home at 0.5 m: up to RTL_ALT (1 m) over the point, home, down, disarmed;
    positions from the simulator's truth; the bus state follows at every step (flying, then landing in rtl)."""
    f = Flight("disturbance.wind.enabled=false")
    cm, ap = f.cm, f.ap
    f.run(0.5)
    cm.arm()
    cm.takeoff(0.5)
    f.run(5.0)
    assert cm.position_setpoint(0.6, 0.6, 0.5, 0.0) is None
    track = f.run(6.0)
    n, e, _ = track[-1]
    assert abs(n - 0.6) < 0.05 and abs(e - 0.6) < 0.05
    assert cm.change_mode(FlightMode.RTL).reason is None
    assert ap.mode == FlightMode.RTL and ap.state == FlightState.FLYING and ap.rtl_climbing
    states, truth = [], []
    for _ in range(int(25 * f.sim.rate_hz)):
        truth += f.run(1.0 / f.sim.rate_hz)
        assert _bus_state(f) == ap.state, (ap.state, ap.mode)
        states.append(ap.state)
        if ap.state == FlightState.DISARMED:
            break
    assert ap.state == FlightState.DISARMED and ap.mode == FlightMode.READY
    assert FlightState.LANDING in states
    top = max(a for _, _, a in truth)
    assert 0.95 < top < 1.1, top  # RTL_ALT 1 m
    i_top = next(i for i, (_, _, a) in enumerate(truth) if a > 0.95)
    n0, e0, _ = truth[i_top]
    assert abs(n0 - 0.6) < 0.1 and abs(e0 - 0.6) < 0.1  # climbed over the point first
    n1, e1, a1 = truth[-1]
    assert abs(n1) < 0.1 and abs(e1) < 0.1 and a1 < 0.05, truth[-1]  # landed at home


def test_rtl_refused_without_an_absolute_position_and_on_the_ground():
    f = Flight("sensors.mocap.enabled=false", "disturbance.wind.enabled=false")
    f.run(0.5)
    assert f.cm.rtl() == (M.MAV_RESULT_DENIED, "rtl: not flying")
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(4.0)
    before = (f.ap.state, f.ap.mode, f.ap.setpoint)
    assert f.cm.change_mode(FlightMode.RTL) == (M.MAV_RESULT_DENIED, "rtl: no absolute position (motion capture)")
    assert (f.ap.state, f.ap.mode, f.ap.setpoint) == before


# ---- goto: MAV_CMD_DO_REPOSITION ------------------------------------------------------------------------------

HOME = (47.0, 8.0, 400.0)


def _goto_rig(*overrides: str):
    from asmc_link.onboard.mavlink.commands import CommandProtocol
    from asmc_link.onboard.mavlink.streams import LinkCounts, Streams
    from tests.unit.test_mavlink_commands import Wire

    f = Flight("disturbance.wind.enabled=false", *overrides)
    wire = Wire()
    st = Streams(wire.port, f.ap.status, f.ap.prearm_ok, lambda: LinkCounts(0, 0, 0, 0, 0, 0), HOME, 1)
    return f, wire, CommandProtocol(wire.port, f.cm, st, lambda: f.ap.status().t_us, lambda: None)


def _reposition(wire, proto, north_m, east_m, z, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, speed=-1.0,
                yaw=float("nan")):
    from asmc_link.common.geometry import ned_to_geodetic
    from tests.unit.test_mavlink_commands import _gcs, ack, from_gcs

    lat, lon = ned_to_geodetic(north_m, east_m, HOME[0], HOME[1])
    wire.clear()
    wire.now_s += 10.0  # (not a retry of the last one: outside the duplicate window)
    proto.on_command_int(from_gcs(_gcs.command_int_encode(1, 1, frame, M.MAV_CMD_DO_REPOSITION, 0, 0, speed,
                                                          M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw,
                                                          round(lat * 1e7), round(lon * 1e7), z)))
    return ack(wire), wire.texts


def test_goto_flies_there_and_holds_in_hold_mode():
    f, wire, proto = _goto_rig()
    f.run(0.5)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(5.0)
    assert f.cm.change_mode(FlightMode.ALTITUDE).reason is None
    a, texts = _reposition(wire, proto, 1.0, -0.5, HOME[2] + 0.8, frame=M.MAV_FRAME_GLOBAL_INT)  # AMSL
    assert a.result == M.MAV_RESULT_ACCEPTED and texts == [], texts
    assert f.ap.mode == FlightMode.HOLD and f.ap.hold_ne == pytest.approx((1.0, -0.5), abs=0.02)  # 1e-7 deg
    track = f.run(8.0)
    n, e, alt = track[-1]
    assert abs(n - 1.0) < 0.03 and abs(e + 0.5) < 0.03 and abs(alt - 0.8) < 0.03, track[-1]  # truth
    a, _ = _reposition(wire, proto, 0.0, 0.0, float("nan"), yaw=0.5)  # NaN altitude: keep 0.8 m
    assert a.result == M.MAV_RESULT_ACCEPTED and f.ap.setpoint[0] == pytest.approx(0.8, abs=1e-4)  # (float32 z)
    assert f.ap.setpoint[3] == pytest.approx(0.5)


@pytest.mark.parametrize("kw, reason", [
    ({"north_m": 12.0, "east_m": 0.0, "z": 0.5}, "outside the 10 m geofence radius"),
    ({"north_m": 1.0, "east_m": 0.0, "z": 5.0}, "5.00 m outside geofence [0.1, 3] m"),
    ({"north_m": 1.0, "east_m": 0.0, "z": 0.5, "speed": 2.0}, "ground speed 2 m/s unsupported (-1: the default)"),
    ({"north_m": 1.0, "east_m": 0.0, "z": 0.5, "frame": M.MAV_FRAME_LOCAL_NED},
     "frame 1 unsupported (GLOBAL or GLOBAL_RELATIVE_ALT)"),
])
def test_goto_refusals_have_their_reason_and_change_nothing(kw, reason):
    f, wire, proto = _goto_rig()
    f.run(0.5)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(4.0)
    before = (f.ap.state, f.ap.mode, f.ap.setpoint, f.ap.hold_ne)
    a, texts = _reposition(wire, proto, **kw)
    assert a.result == M.MAV_RESULT_DENIED and len(texts) == 1 and reason in texts[0][1], texts
    assert texts[0][1].startswith("Goto denied: ")
    assert (f.ap.state, f.ap.mode, f.ap.setpoint, f.ap.hold_ne) == before


def test_goto_refused_on_the_ground_without_mocap_and_as_command_long():
    from tests.unit.test_mavlink_commands import ack, long

    f, wire, proto = _goto_rig("sensors.mocap.enabled=false")
    f.run(0.5)
    assert _reposition(wire, proto, 1.0, 0.0, 0.5)[1] == [(M.MAV_SEVERITY_WARNING, "Goto denied: not flying")]
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(4.0)
    assert _reposition(wire, proto, 1.0, 0.0, 0.5)[1] == [
        (M.MAV_SEVERITY_WARNING, "Goto denied: no absolute position (motion capture)")]
    wire.clear()
    proto.on_command_long(long(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, float("nan"), 47.0, 8.0, 0.5))
    assert ack(wire).result == M.MAV_RESULT_DENIED
    assert wire.texts == [(M.MAV_SEVERITY_WARNING, "Goto denied: send it as COMMAND_INT (lat/lon in 1e7 degrees)")]


# ---- offboard ---------------------------------------------------------------------------------------------------

POS_YAW = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
           | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
           | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
           | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)  # position and yaw used, as MAVSDK's set_position_ned
NAN = float("nan")


def _offboard_rig():
    from asmc_link.onboard.mavlink.setpoints import SetpointProtocol

    f, wire, proto = _goto_rig()
    sp = SetpointProtocol(wire.port, f.cm, lambda: None)
    f.run(0.5)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(4.0)
    return f, wire, proto, sp


def _local(n, e, alt, mask=POS_YAW, vx=NAN):
    from tests.unit.test_mavlink_commands import _gcs, from_gcs

    return from_gcs(_gcs.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, n, e, -alt,
                                                              vx, NAN, NAN, NAN, NAN, NAN, 0.0, NAN))


def _fly_streaming(f, sp, msg, seconds, hz=20.0):
    track = []
    for _ in range(int(seconds * hz)):
        sp.on_position_target(msg) if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" \
            else sp.on_position_target_global(msg)
        track += f.run(1.0 / hz)
    return track


def test_offboard_needs_a_stream_flies_the_latest_setpoint_and_holds_when_it_stops():
    f, wire, proto, sp = _offboard_rig()
    before = (f.ap.mode, f.ap.setpoint, f.ap.hold_ne)
    assert f.cm.change_mode(FlightMode.OFFBOARD) == (M.MAV_RESULT_DENIED,
                                                     "offboard: no setpoint stream (none in the last 0.5 s)")
    assert (f.ap.mode, f.ap.setpoint, f.ap.hold_ne) == before
    target = _local(0.5, -0.3, 0.7)  # NaN in every ignored field: legal
    _fly_streaming(f, sp, target, 0.3)
    assert sp.rejected == 0 and wire.texts == []
    assert f.cm.change_mode(FlightMode.OFFBOARD).reason is None and f.ap.mode == FlightMode.OFFBOARD
    track = _fly_streaming(f, sp, target, 6.0)
    n, e, alt = track[-1]
    assert abs(n - 0.5) < 0.03 and abs(e + 0.3) < 0.03 and abs(alt - 0.7) < 0.03, track[-1]  # truth
    assert f.ap.mode == FlightMode.OFFBOARD  # setpoints in offboard leave the mode alone
    f.ap.take_events()
    f.run(0.45)
    assert f.ap.mode == FlightMode.OFFBOARD
    f.run(0.1)  # 0.5 s without a setpoint: hold there
    assert f.ap.mode == FlightMode.HOLD and f.ap.state == FlightState.FLYING
    assert "Offboard lost: holding" in [e.text for e in f.ap.take_events()]
    held = f.run(2.0)
    assert abs(held[-1][0] - 0.5) < 0.05 and abs(held[-1][1] + 0.3) < 0.05


def test_a_nan_in_a_used_field_is_refused_and_counted_and_global_targets_fly():
    from asmc_link.common.geometry import ned_to_geodetic
    from tests.unit.test_mavlink_commands import _gcs, from_gcs

    f, wire, proto, sp = _offboard_rig()
    before = (f.ap.mode, f.ap.setpoint, f.ap.hold_ne)
    sp.on_position_target(_local(NAN, 0.0, 0.5))
    sp.on_position_target(_local(0.2, 0.0, NAN))
    assert sp.rejected == 2 and (f.ap.mode, f.ap.setpoint, f.ap.hold_ne) == before
    assert [t for _, t in wire.texts] == ["Setpoint rejected: x/y not finite", "Setpoint rejected: z not finite"]
    sp.on_position_target(_local(0.2, 0.0, 0.5, mask=POS_YAW & ~M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE))
    assert sp.rejected == 3 and wire.texts[-1][1] == "Setpoint rejected: yaw_rate not finite"
    lat, lon = ned_to_geodetic(-0.4, 0.4, *sp.home[:2])
    msg = from_gcs(_gcs.set_position_target_global_int_encode(
        0, 1, 1, M.MAV_FRAME_GLOBAL_INT, POS_YAW, round(lat * 1e7), round(lon * 1e7), sp.home[2] + 0.6,
        NAN, NAN, NAN, NAN, NAN, NAN, 0.0, NAN))
    track = _fly_streaming(f, sp, msg, 6.0)
    n, e, alt = track[-1]
    assert abs(n + 0.4) < 0.03 and abs(e - 0.4) < 0.03 and abs(alt - 0.6) < 0.03, track[-1]
    bad = from_gcs(_gcs.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, POS_YAW, 0, 0, 0.5,
                                                              NAN, NAN, NAN, NAN, NAN, NAN, 0.0, NAN))
    sp.on_position_target_global(bad)
    assert sp.rejected == 4 and "frame 1 unsupported" in wire.texts[-1][1]


# ---- offboard from the ground (PX4: setpoints stored while armed, offboard started on the ground flies them) -----

VEL_YAW = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
           | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
           | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
           | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)  # velocity and yaw used, as MAVSDK's set_velocity_ned


def _ground_rig():
    from asmc_link.onboard.mavlink.setpoints import SetpointProtocol

    f, wire, proto = _goto_rig()
    sp = SetpointProtocol(wire.port, f.cm, lambda: None)
    f.run(0.5)
    return f, wire, sp


def _vel(vn, ve, vd, yaw=0.0):
    from tests.unit.test_mavlink_commands import _gcs, from_gcs

    return from_gcs(_gcs.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_YAW, NAN, NAN,
                                                              NAN, vn, ve, vd, NAN, NAN, NAN, yaw, NAN))


def test_offboard_position_from_the_ground_as_mavsdks_example_lifts_off_and_flies_there():
    f, wire, sp = _ground_rig()
    ground = _local(0.0, 0.0, 0.0)  # MAVSDK's first setpoint: z = 0, below the fence floor: the ground
    sp.on_position_target(ground)
    assert sp.rejected == 1 and wire.texts[-1][1] == "Setpoint rejected: not flying"  # disarmed: refused
    assert f.cm.arm().reason is None
    _fly_streaming(f, sp, ground, 0.3)
    assert sp.rejected == 1 and f.ap.state == FlightState.ARMED
    assert f.cm.change_mode(FlightMode.OFFBOARD).reason is None and f.ap.mode == FlightMode.OFFBOARD
    still = _fly_streaming(f, sp, ground, 1.0)  # the ground setpoint keeps it down
    assert f.ap.state == FlightState.ARMED and max(a for _, _, a in still) < 0.01
    track = _fly_streaming(f, sp, _local(0.3, -0.2, 0.8), 8.0)
    assert f.ap.state == FlightState.FLYING and f.ap.mode == FlightMode.OFFBOARD
    n, e, alt = track[-1]
    assert abs(n - 0.3) < 0.03 and abs(e + 0.2) < 0.03 and abs(alt - 0.8) < 0.03, track[-1]  # truth
    climb = [a for _, _, a in track[:200]]  # the first second: the altitude ramp, not a step
    assert max(climb) < 0.5 * 1.0 + 0.1, max(climb)
    assert _bus_state(f) == FlightState.FLYING


def test_offboard_velocity_from_the_ground_climbs_at_vz_within_the_climb_rate_and_the_loss_holds():
    f, wire, sp = _ground_rig()
    assert f.cm.arm().reason is None
    _fly_streaming(f, sp, _vel(0.0, 0.0, 0.0), 0.3)
    assert f.cm.change_mode(FlightMode.OFFBOARD).reason is None
    _fly_streaming(f, sp, _vel(0.0, 0.0, 0.0), 0.5)
    assert f.ap.state == FlightState.ARMED  # vz 0: stays down
    up = _fly_streaming(f, sp, _vel(0.0, 0.0, -0.3), 3.0)  # 0.3 m/s up for 3 s
    assert sp.rejected == 0 and f.ap.state == FlightState.FLYING
    rate = (up[-1][2] - up[-101][2]) / 0.5  # the climb rate of the last half second (truth)
    assert abs(rate - 0.3) < 0.05, rate
    fast = _fly_streaming(f, sp, _vel(0.0, 0.0, -2.0), 1.0)  # 2 m/s asked: the climb rate limit, 0.5 m/s
    rate = (fast[-1][2] - fast[-101][2]) / 0.5
    assert abs(rate - f.ap.climb_rate_m_s) < 0.07, rate
    side = _fly_streaming(f, sp, _vel(0.4, 0.0, 0.0), 3.0)  # level, north
    assert abs(side[-1][2] - side[0][2]) < 0.06
    assert (side[-1][0] - side[-101][0]) / 0.5 == pytest.approx(0.4, abs=0.05)
    f.ap.take_events()
    here = f.run(3.0)  # the stream stops: hold, at the altitude reached
    assert f.ap.mode == FlightMode.HOLD and "Offboard lost: holding" in [e.text for e in f.ap.take_events()]
    assert abs(here[-1][2] - side[-1][2]) < 0.05 and abs(here[-1][0] - f.ap.hold_ne[0]) < 0.05, (here[-1], f.ap.hold_ne)


def test_offboard_on_the_ground_waits_for_the_stream_and_its_loss_there_leaves_offboard():
    f, wire, sp = _ground_rig()
    assert f.cm.change_mode(FlightMode.OFFBOARD) == (M.MAV_RESULT_DENIED, "offboard: not flying")  # disarmed
    assert f.cm.arm().reason is None
    # armed, no stream: accepted (MAVSDK 3 sets offboard before its takeoff of a generic autopilot) ...
    assert f.cm.change_mode(FlightMode.OFFBOARD).reason is None and f.ap.mode == FlightMode.OFFBOARD
    f.run(0.4)
    assert f.ap.mode == FlightMode.OFFBOARD
    assert f.cm.takeoff(0.5).reason is None and f.ap.mode == FlightMode.TAKEOFF  # ... and its takeoff flies
    f.run(4.0)
    assert f.ap.state == FlightState.FLYING and f.ap.mode == FlightMode.HOLD
    assert f.cm.land().reason is None
    f.run(6.0)
    assert f.cm.arm().reason is None and f.cm.change_mode(FlightMode.OFFBOARD).reason is None
    f.ap.take_events()
    f.run(0.6)  # armed, no setpoint within 0.5 s of the switch: hold (on the ground)
    assert f.ap.state == FlightState.ARMED and f.ap.mode == FlightMode.HOLD
    assert "Offboard lost: on the ground, hold" in [e.text for e in f.ap.take_events()]
    _fly_streaming(f, sp, _local(0.0, 0.0, 0.0), 0.2)
    assert f.cm.change_mode(FlightMode.OFFBOARD).reason is None
    f.ap.take_events()
    f.run(0.6)
    assert f.ap.state == FlightState.ARMED and f.ap.mode == FlightMode.HOLD
    assert "Offboard lost: on the ground, hold" in [e.text for e in f.ap.take_events()]
    sp.on_position_target(_vel(0.0, 0.0, NAN))
    assert wire.texts[-1][1] == "Setpoint rejected: vz not finite"


# ---- SET_ATTITUDE_TARGET with thrust in offboard (PX4: thrust 0..1, here of T_max = 4 kt w_max^2) --------------

def _att(roll, pitch, yaw, thrust, mask=0b00000111, roll_rate=0.0):
    from asmc_link.common.geometry import quat_from_euler
    from tests.unit.test_mavlink_commands import _gcs, from_gcs

    return from_gcs(_gcs.set_attitude_target_encode(0, 1, 1, mask, list(quat_from_euler(roll, pitch, yaw)),
                                                    roll_rate, 0.0, 0.0, thrust))


def _stream(f, send, seconds, hz):
    """``send()`` at ``hz`` while the rig flies; truth (n, e, alt, vn, ve, vup, roll, pitch, yaw) per step."""
    from asmc_link.common.geometry import euler_from_any_quat

    out = []
    for _ in range(int(seconds * hz)):
        send()
        for _ in range(int(f.sim.rate_hz / hz)):
            f.run(1.0 / f.sim.rate_hz)
            s = f.sim.plant.state
            out.append((s[0], s[1], -s[2], s[3], s[4], -s[5], *euler_from_any_quat(list(s[6:10]))))
    return out


def _stream_att(f, sp, msg, seconds, hz=20.0):
    """SET_ATTITUDE_TARGET at ``hz``; truth (altitude, climb rate, roll, pitch, yaw) per step."""
    return [row[2:3] + row[5:] for row in _stream(f, lambda: sp.on_attitude_target(msg), seconds, hz)]


def test_offboard_attitude_and_thrust_from_the_ground_fly_the_collective_and_track_the_attitude():
    f, wire, sp = _ground_rig()
    ap, n = f.ap, f.ap.nominal
    hover = n.mass_kg * n.g_m_s2 / ap.thrust_max_n  # the nominal hover point, T/T_max (0.47 for the Mambo)
    assert f.cm.arm().reason is None
    _stream_att(f, sp, _att(0.0, 0.0, 0.0, 0.0), 0.3)
    assert f.cm.change_mode(FlightMode.OFFBOARD).reason is None
    down = _stream_att(f, sp, _att(0.0, 0.0, 0.0, hover * 0.9), 1.0)  # below the weight: stays down
    assert ap.state == FlightState.ARMED and max(a for a, *_ in down) < 0.01
    up = _stream_att(f, sp, _att(0.0, 0.0, 0.0, hover * 1.15), 1.5)
    assert ap.state == FlightState.FLYING and ap.thrust_active and sp.rejected == 0
    acc = (up[50][1] - up[0][1]) / 0.25  # truth vertical acceleration at liftoff: (T/mg - 1) g (1.47 m/s^2) ...
    assert 0.7 * 0.15 * n.g_m_s2 < acc < 1.1 * 0.15 * n.g_m_s2, acc
    assert up[-1][1] > 1.0, up[-1]  # ... less as the climb speeds up (the plant's drag and inflow): 1.4 m/s at 1.5 s
    assert ap.out.u_sat[0] == pytest.approx(hover * 1.15 * ap.thrust_max_n)  # the collective is the setpoint's
    coast = _stream_att(f, sp, _att(0.0, 0.0, 0.0, hover), 1.0)  # hover thrust: the climb rate stays (no altitude loop)
    assert coast[-1][1] > 0.5 * up[-1][1] and coast[-1][0] > coast[0][0] + 0.2, (coast[0], coast[-1])
    roll = _stream_att(f, sp, _att(0.2, 0.0, 0.0, hover / math.cos(0.2)), 1.5)
    assert abs(roll[-1][2] - 0.2) < 0.02 and abs(roll[-1][3]) < 0.02, roll[-1]  # truth roll, pitch
    for bad, reason in ((_att(0.0, 0.0, 0.0, NAN), "thrust not finite"), (_att(0.0, 0.0, 0.0, 1.5), "outside [0, 1]"),
                        (_att(0.0, 0.0, 0.0, 0.5, mask=0b10000000), "thrust without an attitude"),
                        (_att(0.0, 0.0, 0.0, 0.5, mask=0b00000110, roll_rate=0.3), "body rates unsupported")):
        wire.now_s += 2.0
        before = (ap.setpoint, ap.thrust_sp)
        sp.on_attitude_target(bad)
        assert reason in wire.texts[-1][1] and (ap.setpoint, ap.thrust_sp) == before
    f.ap.take_events()
    f.run(1.0)  # the stream stops: hold, the altitude loop back, at the altitude reached
    assert ap.mode == FlightMode.HOLD and not ap.thrust_active
    held = f.run(3.0)
    assert abs(held[-1][2] - held[-201][2]) < 0.03, (held[-201], held[-1])


# ---- MANUAL_CONTROL in mode position and altitude (PX4's conventions; MAVSDK's manual_control example) ---------

def _mc(x, y, z, r, target=1):
    from tests.unit.test_mavlink_commands import _gcs, from_gcs

    return from_gcs(_gcs.manual_control_encode(target, x, y, z, r, 0))


def _sticks(f, sp, msg, seconds, hz=10.0):
    """MANUAL_CONTROL at `hz` (MAVSDK's example: 10 Hz); truth (n, e, alt, vn, ve, vup, roll, pitch, yaw) per step."""
    return _stream(f, lambda: sp.on_manual_control(msg), seconds, hz)


def test_manual_control_in_position_mode_flies_body_frame_velocity_climb_and_yaw_rate_and_its_loss_holds():
    f, wire, sp = _ground_rig()
    ap, g = f.ap, f.ap.position_gains
    sp.on_manual_control(_mc(0, 0, 500, 0))  # as the example: sticks before arming, then the takeoff
    assert f.cm.arm().reason is None and f.cm.takeoff(0.5).reason is None
    f.run(4.0)
    assert f.cm.change_mode(FlightMode.POSITION).reason is None  # MAVSDK's start_position_control
    centre = _sticks(f, sp, _mc(0, 0, 500, 0), 2.0)
    assert ap.sticks_driving and max(math.hypot(n, e) for n, e, *_ in centre) < 0.03
    assert abs(centre[-1][2] - 0.5) < 0.03
    fwd = _sticks(f, sp, _mc(1000, 0, 500, 0), 3.0)  # full forward at yaw 0: north at max_speed
    assert fwd[-1][3] == pytest.approx(g.max_speed_m_s, abs=0.08) and abs(fwd[-1][4]) < 0.05, fwd[-1]
    assert abs(fwd[-1][2] - 0.5) < 0.05
    turn = _sticks(f, sp, _mc(0, 0, 500, 500), 2.0)  # yaw stick half right: yaw rate half the maximum
    rate = (turn[-1][8] - turn[-101][8]) / 0.5
    assert rate == pytest.approx(0.5 * g.yaw_rate_max_rad_s, abs=0.05), rate
    yaw = turn[-1][8]
    right = _sticks(f, sp, _mc(0, 1000, 500, 0), 3.0)  # full right: (-sin, cos) of the yaw, at max_speed
    vn, ve = right[-1][3], right[-1][4]
    heading = math.atan2(ve, vn) - (yaw + math.pi / 2)
    assert abs(math.atan2(math.sin(heading), math.cos(heading))) < 0.12 and math.hypot(vn, ve) > 0.85, (yaw, vn, ve)
    up = _sticks(f, sp, _mc(0, 0, 1000, 0), 2.0)  # full climb stick: the climb rate limit
    assert (up[-1][2] - up[-101][2]) / 0.5 == pytest.approx(ap.climb_rate_m_s, abs=0.06)
    stop = _sticks(f, sp, _mc(0, 0, 500, 0), 3.0)  # centred: brake, then hold the point
    assert math.hypot(stop[-1][3], stop[-1][4]) < 0.03 and abs(stop[-1][5]) < 0.03
    sp.on_manual_control(_mc(0, 0, -100, 0))
    assert wire.texts[-1] == (M.MAV_SEVERITY_WARNING, "Manual control rejected: z -100 outside [0, 1000]")
    sp.on_manual_control(_mc(1000, 0, 500, 0, target=7))  # another vehicle's: ignored
    ap.take_events()
    held = f.run(3.0)  # no MANUAL_CONTROL for 0.5 s while the sticks drive: hold
    assert ap.mode == FlightMode.HOLD and not ap.sticks_driving
    assert "Manual control lost: holding" in [e.text for e in ap.take_events()]
    assert math.hypot(held[-1][0] - stop[-1][0], held[-1][1] - stop[-1][1]) < 0.03
    assert abs(held[-1][2] - stop[-1][2]) < 0.03


def test_manual_control_in_altitude_mode_flies_roll_pitch_angles_and_climb_rate():
    f, wire, sp = _ground_rig()
    ap, tilt = f.ap, f.ap.position_gains.max_tilt_rad
    assert f.cm.arm().reason is None and f.cm.takeoff(0.5).reason is None
    f.run(4.0)
    assert f.cm.change_mode(FlightMode.ALTITUDE).reason is None
    pitch = _sticks(f, sp, _mc(500, 0, 500, 0), 1.0)  # half forward: nose down half the tilt
    assert pitch[-1][7] == pytest.approx(-0.5 * tilt, abs=0.02) and abs(pitch[-1][6]) < 0.02, pitch[-1]
    assert pitch[-1][3] > 0.3  # truth: it accelerates forward
    roll = _sticks(f, sp, _mc(0, -1000, 500, 0), 1.0)  # full left
    assert roll[-1][6] == pytest.approx(-tilt, abs=0.02) and abs(roll[-1][7]) < 0.02, roll[-1]
    down = _sticks(f, sp, _mc(0, 0, 0, 0), 1.0)  # full descent stick: the descent rate limit
    assert (down[-1][2] - down[-101][2]) / 0.5 == pytest.approx(-ap.descent_rate_m_s, abs=0.06)
    assert ap.mode == FlightMode.ALTITUDE and ap.state == FlightState.FLYING
