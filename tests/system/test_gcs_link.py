"""The controller as a generic MAVLink autopilot, through the real controller and simulator processes.

The test is the ground station: pymavlink listening on the vehicle's GCS port (udpin), system 255 component 190,
sending MAV_TYPE_GCS heartbeats at 1 Hz, commands the way MAVSDK's standard mode does (COMMAND_LONG, resent with
a growing confirmation field until a COMMAND_ACK arrives). Every wait is on messages and bounded.
The real tools (MAVSDK, MAVProxy) fly the same vehicle in tests/interop/test_real_tools.py.
"""

from __future__ import annotations

import math
import time

import pytest
from conftest import SYSID, Gcs, ack_ok
from pymavlink import mavutil

from asmc_link.common.config import load_config
from asmc_link.common.protocol import MODES, FlightMode, custom_mode

READY, HOLD = custom_mode(FlightMode.READY), custom_mode(FlightMode.HOLD)
M = mavutil.mavlink
GAINS = load_config("hover-short")["controller"]["asmc"]["channels"]  # the packaged defaults the vehicle flies


def f32(x: float) -> float:
    """A value as MAVLink float32 carries it."""
    import struct

    return struct.unpack("<f", struct.pack("<f", x))[0]

_ok = ack_ok


def _altitude_reaches(gcs: Gcs, target: float, tol: float = 0.05, timeout: float = 15.0):
    return gcs.wait("ALTITUDE", lambda m: abs(m.altitude_relative - target) < tol, timeout)


def _takeoff(gcs: Gcs, alt: float = 0.5):
    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert _ok(gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), alt))
    assert _altitude_reaches(gcs, alt) is not None, "never reached the takeoff altitude"


# ---- discovery, arm, takeoff, land (MAVSDK standard mode's sequence) ------------------------------------------

def test_discover_arm_takeoff_land_like_mavsdk(vehicle_gcs):
    v, gcs = vehicle_gcs()
    hb = gcs.state()
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_GENERIC
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_STANDBY
    assert hb.custom_mode == READY  # PX4 AUTO/READY (disarmed: the armed flag)

    i = gcs.mark()
    ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert _ok(ack)
    ver = gcs.wait("AUTOPILOT_VERSION", since=i)
    assert ver is not None and ver.uid != 0
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED):
        assert ver.capabilities & cap
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1))  # the legacy way
    assert gcs.wait("AUTOPILOT_VERSION", since=i).uid == ver.uid
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION))
    home = gcs.wait("HOME_POSITION", since=i)
    assert home.latitude == round(v.cfg["links"]["home"]["latitude_deg"] * 1e7)
    assert _ok(gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1e6))

    sys_status = gcs.wait("SYS_STATUS")
    for bit in (M.MAV_SYS_STATUS_SENSOR_3D_GYRO, M.MAV_SYS_STATUS_SENSOR_3D_ACCEL, M.MAV_SYS_STATUS_SENSOR_3D_MAG,
                M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, M.MAV_SYS_STATUS_SENSOR_LASER_POSITION):
        assert sys_status.onboard_control_sensors_present & bit
        assert sys_status.onboard_control_sensors_health & bit, hex(sys_status.onboard_control_sensors_health)
    assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    ext = gcs.wait("EXTENDED_SYS_STATE")
    assert ext.landed_state == M.MAV_LANDED_STATE_ON_GROUND

    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert gcs.wait("HEARTBEAT", lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, since=i) is not None
    assert gcs.wait("HOME_POSITION", since=i) is not None, "no HOME_POSITION after arming"
    assert gcs.statustext("Armed", i) is not None

    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 0.5))
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_TAKEOFF, since=i)
    assert _altitude_reaches(gcs, 0.5) is not None
    assert gcs.wait("LOCAL_POSITION_NED", lambda m: abs(m.z + 0.5) < 0.05) is not None
    assert gcs.wait("GLOBAL_POSITION_INT", lambda m: abs(m.relative_alt - 500) < 50) is not None
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR, timeout=10)
    assert gcs.statustext("Takeoff complete", i, timeout=10) is not None

    # disarming in flight needs the force code
    ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    assert gcs.state().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED

    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_NAV_LAND))
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_LANDING, since=i)
    disarmed = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                        and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=15, since=i)
    assert disarmed is not None, "no disarm on touchdown"
    assert gcs.statustext("Landed", i) is not None
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND)
    assert gcs.wait("ALTITUDE").altitude_relative < 0.1


# ---- bad input gets a definite answer and changes nothing ----------------------------------------------------

def test_denials_unsupported_duplicates_and_foreign_commands(vehicle_gcs):
    v, gcs = vehicle_gcs()
    i = gcs.mark()
    ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 0.5)
    assert ack.result == M.MAV_RESULT_DENIED
    assert gcs.statustext("disarmed", i) is not None
    hb = gcs.state()
    assert hb.custom_mode == READY and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED

    assert gcs.command(31337).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 99999, 1e5).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -5).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 1, 0).result == M.MAV_RESULT_DENIED  # PX4 MANUAL: not ours
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 1, 42).result == M.MAV_RESULT_DENIED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 0, 4, 3).result == M.MAV_RESULT_DENIED  # not a custom mode

    # for another system or component: ignored, no ACK
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=0, timeout=1.0, target=(7, 1)) is None
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=0, timeout=1.0, target=(SYSID, 42)) is None
    assert not gcs.state().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED

    # a retry (confirmation > 0) of a command already executed gets the same ACK and is not run again
    i = gcs.mark()
    cmd = gcs.conn.mav.command_long_encode(SYSID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, *([math.nan] * 6))
    gcs.send(cmd)
    first = gcs.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM, since=i)
    assert _ok(first)
    j = gcs.mark()
    gcs.send(gcs.conn.mav.command_long_encode(SYSID, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1, *([math.nan] * 6)))
    again = gcs.wait("COMMAND_ACK", lambda m: m.command == M.MAV_CMD_COMPONENT_ARM_DISARM, since=j)
    assert _ok(again)
    gcs.state()  # a heartbeat later: all statustexts of the arming are in
    assert len([m for m in gcs.collect("STATUSTEXT", i) if m.text == "Armed"]) == 1

    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))
    assert gcs.wait("HEARTBEAT", lambda m: m.custom_mode == READY and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert gcs.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_DENIED  # not flying
    assert gcs.command(M.MAV_CMD_MISSION_START).result == M.MAV_RESULT_DENIED  # disarmed

    # outside the geofence: denied, nothing changes
    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    i = gcs.mark()
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 25.0).result == M.MAV_RESULT_DENIED
    assert gcs.statustext("geofence", i) is not None
    hb = gcs.state()  # still armed on the ground, ready
    assert hb.custom_mode == READY and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    # a setpoint on the ground while armed is stored (PX4: flown only in offboard) and echoed; it flies nothing
    i = gcs.mark()
    gcs.send(gcs.conn.mav.set_position_target_local_ned_encode(0, SYSID, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111011,
                                                               0, 0, -0.8, 0, 0, 0, 0, 0, 0, 0, 0))
    assert gcs.wait("POSITION_TARGET_LOCAL_NED", lambda m: abs(m.z + 0.8) < 1e-6, since=i) is not None
    hb = gcs.state()
    assert hb.custom_mode == READY and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND) is not None
    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0))


def test_setpoints_in_flight_and_out_of_range(vehicle_gcs):
    v, gcs = vehicle_gcs()
    _takeoff(gcs, 0.5)
    mav = gcs.conn.mav
    ignore_all_but_z = 0b110111111011
    # out of range: altitude above the geofence, tilt beyond the limit, NaN, wrong frame
    for msg, needle in (
        (mav.set_position_target_local_ned_encode(0, SYSID, 1, M.MAV_FRAME_LOCAL_NED, ignore_all_but_z,
                                                  0, 0, -10.0, 0, 0, 0, 0, 0, 0, 0, 0), "geofence"),
        (mav.set_attitude_target_encode(0, SYSID, 1, 0b111, [math.cos(0.6), math.sin(0.6), 0, 0], 0, 0, 0, 0.5),
         "tilt"),
        (mav.set_position_target_local_ned_encode(0, SYSID, 1, M.MAV_FRAME_LOCAL_NED, ignore_all_but_z,
                                                  0, 0, math.nan, 0, 0, 0, 0, 0, 0, 0, 0), "not finite"),
        (mav.set_position_target_local_ned_encode(0, SYSID, 1, M.MAV_FRAME_BODY_NED, ignore_all_but_z,
                                                  0, 0, -1.0, 0, 0, 0, 0, 0, 0, 0, 0), "frame"),
    ):
        i = gcs.mark()
        gcs.send(msg)
        assert gcs.statustext(needle, i) is not None, needle
    # nothing changed: still flying in hold (where the takeoff ended) and holding 0.5 m
    assert gcs.state().custom_mode == HOLD
    t_end = time.monotonic() + 1.0
    i = gcs.mark()
    while time.monotonic() < t_end:
        gcs.wait("ALTITUDE", timeout=1.0)
    assert all(abs(m.altitude_relative - 0.5) < 0.06 for m in gcs.collect("ALTITUDE", i))
    # a good altitude setpoint (z up to 0.8 m) and a good attitude setpoint (yaw 0.3 rad) are flown
    i = gcs.mark()
    gcs.send(mav.set_position_target_local_ned_encode(0, SYSID, 1, M.MAV_FRAME_LOCAL_NED, ignore_all_but_z,
                                                      0, 0, -0.8, 0, 0, 0, 0, 0, 0, 0, 0))
    assert _altitude_reaches(gcs, 0.8) is not None
    echo = gcs.wait("POSITION_TARGET_LOCAL_NED", since=i, timeout=1.0)  # the vehicle's echo of the target
    assert echo is not None and echo.z == pytest.approx(-0.8)
    gcs.send(mav.set_attitude_target_encode(0, SYSID, 1, 0b111, [math.cos(0.15), 0, 0, math.sin(0.15)], 0, 0, 0, 0))
    assert gcs.wait("ATTITUDE", lambda m: abs(m.yaw - 0.3) < 0.05, timeout=15) is not None
    assert _altitude_reaches(gcs, 0.8) is not None  # the attitude setpoint kept the altitude
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_NAV_LAND))
    assert gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                    and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=20, since=i) is not None


def _disarmed(gcs: Gcs, since: int, timeout: float = 20.0):
    return gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED,
                    timeout, since=since)


def test_mission_start_set_mode_and_command_int(vehicle_gcs):
    v, gcs = vehicle_gcs()
    mav = gcs.conn.mav
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    # MISSION_START flies the loaded scenario (hover-short: 0.5 m) in mode mission
    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_MISSION_START, 0, 0))
    assert gcs.wait("HEARTBEAT", lambda m: m.custom_mode == custom_mode(FlightMode.MISSION), since=i) is not None
    assert gcs.statustext("Mission start: hover-short", i) is not None
    assert _altitude_reaches(gcs, 0.5) is not None
    # mode hold (as MAVSDK sets it: AUTO/LOITER) holds where the mission is; mode land lands
    hold, ready, land = (MODES[m] for m in (FlightMode.HOLD, FlightMode.READY, FlightMode.LAND))
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_DO_SET_MODE, custom | M.MAV_MODE_FLAG_SAFETY_ARMED, hold.main, hold.sub))
    assert gcs.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, since=i) is not None
    assert gcs.statustext("Holding", i) is not None
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, custom, ready.main, ready.sub).result == M.MAV_RESULT_DENIED
    assert gcs.statustext("ready: in flight", i) is not None  # (the first of two chunks)
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 0.7).result == M.MAV_RESULT_DENIED
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_DO_SET_MODE, custom, land.main, land.sub))
    assert _disarmed(gcs, i) is not None

    # COMMAND_INT: arm, take off to 0.6 m above home (frame GLOBAL_RELATIVE_ALT_INT), land
    def command_int(cmd, frame, p1=0.0, z=0.0):
        j = gcs.mark()
        gcs.send(mav.command_int_encode(SYSID, 1, frame, cmd, 0, 0, p1, 0, 0, math.nan, 0, 0, z))
        return gcs.wait("COMMAND_ACK", lambda m: m.command == cmd, since=j)

    assert _ok(command_int(M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_FRAME_GLOBAL, 1.0))
    assert command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_BODY_NED, z=0.6).result == M.MAV_RESULT_DENIED
    assert _ok(command_int(M.MAV_CMD_NAV_TAKEOFF, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, z=0.6))
    assert _altitude_reaches(gcs, 0.6) is not None
    i = gcs.mark()
    assert _ok(command_int(M.MAV_CMD_NAV_LAND, M.MAV_FRAME_GLOBAL))
    assert _disarmed(gcs, i) is not None


def test_signed_link_rejects_unsigned_commands(vehicle_gcs, tmp_path):
    key_file = tmp_path / "signing.key"
    key_file.write_text("correct horse battery staple\n")
    v, gcs = vehicle_gcs(f"links.signing_key_file={key_file}")
    hb = gcs.state()
    assert hb is not None and hb.get_msgbuf()[2] & 0x01, "the vehicle does not sign"  # incompat_flags: SIGNED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, retries=1, timeout=0.7) is None, "unsigned command ran"
    import hashlib

    gcs.conn.setup_signing(hashlib.sha256(b"correct horse battery staple").digest(), sign_outgoing=True)
    assert _ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    gcs.conn.setup_signing(hashlib.sha256(b"wrong").digest(), sign_outgoing=True)
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, retries=1, timeout=0.7) is None, "badly signed command ran"
    gcs.conn.disable_signing()  # (with the wrong key it would drop the vehicle's frames too)
    sys_status = gcs.wait("SYS_STATUS", timeout=3)
    assert sys_status.errors_count3 >= 4  # the rejected frames are counted (GCS link bad frames)
    assert gcs.state().base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


# ---- parameters ----------------------------------------------------------------------------------------------

def _param_list(gcs: Gcs, timeout: float = 10.0) -> dict[int, object]:
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_request_list_encode(SYSID, 1))
    got: dict[int, object] = {}
    first = gcs.wait("PARAM_VALUE", timeout=timeout, since=i)
    assert first is not None
    count = first.param_count
    deadline = time.monotonic() + timeout
    j = i
    while len(got) < count and time.monotonic() < deadline:
        m = gcs.wait("PARAM_VALUE", timeout=1.0, since=j)
        if m is None:
            break
        j = gcs.after
        assert m.param_count == count
        assert m.param_index not in got, f"duplicate {m.param_id}"
        got[m.param_index] = m
    assert len(got) == count, f"{len(got)} of {count}"
    return got


def test_param_list_read_set_and_in_flight(vehicle_gcs):
    v, gcs = vehicle_gcs()
    params = _param_list(gcs)
    names = {m.param_id: m for m in params.values()}
    assert sorted(params) == list(range(len(params)))
    assert len(names) == len(params)
    assert all(len(n) <= 16 and m.param_type == M.MAV_PARAM_TYPE_REAL32 for n, m in names.items())
    for ch in ("Z", "PHI", "THE", "PSI"):
        for g in ("LAM", "ALPHA", "BETA", "PIBAR", "KAPPA", "PIMIN", "PI0", "BL"):
            assert f"ASMC_{ch}_{g}" in names
    assert names["ASMC_Z_ALPHA"].param_value == pytest.approx(f32(GAINS["z"]["alpha"]))
    assert names["GF_ALT_MAX"].param_value == pytest.approx(3.0)
    assert names["LIM_TILT_MAX"].param_value == pytest.approx(0.8)

    # read by name and by index
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_request_read_encode(SYSID, 1, b"ASMC_PHI_KAPPA", -1))
    m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "ASMC_PHI_KAPPA", since=i)
    assert m is not None and m.param_value == pytest.approx(f32(GAINS["phi"]["kappa"]))
    idx = m.param_index
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_request_read_encode(SYSID, 1, b"", idx))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_index == idx, since=i).param_id == "ASMC_PHI_KAPPA"

    # a bad value is rejected: the unchanged value comes back, with a reason
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_set_encode(SYSID, 1, b"ASMC_PHI_ALPHA", 0.3, M.MAV_PARAM_TYPE_REAL32))
    m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "ASMC_PHI_ALPHA", since=i)
    assert m.param_value == pytest.approx(f32(GAINS["phi"]["alpha"]))
    assert gcs.statustext("ASMC_PHI_ALPHA unchanged", i) is not None
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_set_encode(SYSID, 1, b"LIM_TILT_MAX", 2.0, M.MAV_PARAM_TYPE_REAL32))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "LIM_TILT_MAX", since=i).param_value == pytest.approx(0.8)
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_set_encode(SYSID, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert gcs.statustext("Unknown parameter", i) is not None

    # in flight: raise the yaw channel's floor of Pi, and Pi (NAMED_VALUE_FLOAT PI_PSI) follows at once
    _takeoff(gcs, 0.5)
    before = gcs.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "PI_PSI")
    assert before.value < 0.25
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_set_encode(SYSID, 1, b"ASMC_PSI_PIMIN", 0.3, M.MAV_PARAM_TYPE_REAL32))
    echo = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "ASMC_PSI_PIMIN", since=i)
    assert echo.param_value == pytest.approx(0.3)
    assert gcs.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "PI_PSI" and m.value >= 0.3 - 1e-6, since=i)
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_request_read_encode(SYSID, 1, b"ASMC_PSI_PIMIN", -1))
    assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "ASMC_PSI_PIMIN", since=i).param_value == pytest.approx(0.3)
    assert _altitude_reaches(gcs, 0.5) is not None  # still flying fine
    # the list after the change: same count, the new value
    assert {m.param_id: m for m in _param_list(gcs).values()}["ASMC_PSI_PIMIN"].param_value == pytest.approx(0.3)


# ---- message rates -------------------------------------------------------------------------------------------

def _rate(gcs: Gcs, type_: str, seconds: float = 2.0) -> float:
    """Per second of vehicle time (ALTITUDE.time_usec), not wall time: a loaded machine cannot flake it."""
    return gcs.rates((type_,), seconds)[0][type_]


def test_set_message_interval_changes_the_attitude_rate(vehicle_gcs):
    v, gcs = vehicle_gcs()
    assert 40 <= _rate(gcs, "ATTITUDE") <= 60
    assert _ok(gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000))
    assert 7 <= _rate(gcs, "ATTITUDE") <= 13
    i = gcs.mark()
    assert _ok(gcs.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE))
    assert gcs.wait("MESSAGE_INTERVAL", since=i).interval_us == 100_000
    assert _ok(gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1))
    assert _rate(gcs, "ATTITUDE", 1.5) == 0
    assert _ok(gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0))
    assert 40 <= _rate(gcs, "ATTITUDE") <= 60
    # a message that is off by default can be streamed
    assert _ok(gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION, 250_000))
    assert 3 <= _rate(gcs, "HOME_POSITION") <= 5


# ---- failsafe ------------------------------------------------------------------------------------------------

def test_gcs_heartbeat_loss_lands_and_disarms(vehicle_gcs):
    v, gcs = vehicle_gcs("controller.failsafe.gcs_timeout_s=1.5")
    _takeoff(gcs, 0.5)
    i = gcs.mark()
    gcs.heartbeat.clear()
    crit = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.system_status == M.MAV_STATE_CRITICAL,
                    timeout=10, since=i)
    assert crit is not None and crit.custom_mode == custom_mode(FlightMode.LAND)  # the failsafe lands
    lost = gcs.statustext("failsafe land", i)
    assert lost is not None and lost.severity == M.MAV_SEVERITY_CRITICAL
    # 1.5 s of vehicle time, and at least 2 s of wall time, after the last GCS heartbeat
    assert 1.9 <= lost._t_wall - gcs.last_heartbeat <= 3.5
    assert gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                    and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=20, since=i) is not None
    assert gcs.statustext("Landed", i) is not None


def test_no_failsafe_without_a_gcs_heartbeat(vehicle_gcs):
    """A client that never sends a GCS heartbeat (like `fly` in lockstep) does not arm the failsafe."""
    v, gcs = vehicle_gcs("controller.failsafe.gcs_timeout_s=1.0", heartbeat=False)
    _takeoff(gcs, 0.5)
    i = gcs.mark()
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        gcs.wait("HEARTBEAT", timeout=end - time.monotonic())
    assert all(m.custom_mode == HOLD for m in gcs.collect("HEARTBEAT", i) if m.get_srcComponent() == 1)
    assert _ok(gcs.command(M.MAV_CMD_NAV_LAND))


def test_lockstep_faster_than_real_time_does_not_trip_the_failsafe(vehicle_gcs):
    """Lockstep runs vehicle time many times faster than the wall clock: a live GCS sending its 1 Hz heartbeat
    must not look lost between two heartbeats (the wall-clock guard), while the mission flies to the end."""
    v, gcs = vehicle_gcs("run.autostart=true", "controller.failsafe.gcs_timeout_s=1.0", mode="lockstep",
                         duration="150")
    done = gcs.statustext("Mission complete", 0, timeout=120)
    assert done is not None, v.sim_log.read_text()
    beats = [m for m in gcs.collect("HEARTBEAT", 0) if m.get_srcComponent() == 1]
    assert beats and all(m.system_status != M.MAV_STATE_CRITICAL for m in beats)  # no failsafe
    assert not [m for m in gcs.collect("STATUSTEXT", 0) if "GCS lost" in m.text]
    assert v.sim.wait(timeout=120) == 0
    assert gcs.heartbeats_sent >= 3, "the run was too short to show anything"
    t = [m.time_boot_ms for m in gcs.collect("ATTITUDE", 0)]
    assert t[-1] - t[0] > 140_000  # all of it was seen
