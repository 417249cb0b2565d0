"""Position hold and SET_POSITION_TARGET_LOCAL_NED over the real MAVLink link (issue 10, items 2 and 3): a vehicle of
the test kit on the free-flight-hover scenario (mocap over the HIL link), calm air; a pymavlink program on the API
port (udpin, as MAVSDK) sees an absolute position in SYS_STATUS, sends a position setpoint 0.5 m north with NaN in
its ignored fields, and the reported position reaches it. Ground-truth numbers are tests/unit/test_position_hold.py's
(the estimate follows the truth within millimetres with mocap: tests/unit/test_nav_mocap_link.py)."""

from __future__ import annotations

import math
import time

from pymavlink import mavutil

M = mavutil.mavlink
POSITION_ONLY = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


def _positions(conn, sysid: int, seconds: float) -> list[tuple[float, float, float]]:
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        m = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
        if m is not None and m.get_srcSystem() == sysid:
            out.append((m.x, m.y, -m.z))
    return out


def test_position_setpoint_over_mavlink_with_mocap(asmc_fleet):
    (v,) = asmc_fleet(1, scenario="free-flight-hover", overrides=["disturbance.wind.enabled=false"])
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{v.api_port}", source_system=250)
    try:
        sys_status = conn.recv_match(type="SYS_STATUS", blocking=True, timeout=10)
        assert sys_status is not None
        gps = M.MAV_SYS_STATUS_SENSOR_GPS
        assert sys_status.onboard_control_sensors_health & gps, "mocap: the position is absolute"
        assert v.command("arm")["ok"] and v.command("takeoff", altitude_m=0.5)["ok"]
        track = _positions(conn, v.sysid, 8.0)
        assert track and abs(track[-1][2] - 0.5) < 0.08
        last = track[-20:]  # the last 2 s at 10 Hz: held at the start point
        assert max(math.hypot(n, e) for n, e, _ in last) < 0.05, last
        nan = float("nan")
        conn.mav.set_position_target_local_ned_send(0, v.sysid, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
                                                    0.5, 0.0, -0.5, nan, nan, nan, nan, nan, nan, 0.0, nan)
        track = _positions(conn, v.sysid, 8.0)
        last = track[-20:]
        assert max(math.hypot(n - 0.5, e) for n, e, _ in last) < 0.05, last
        # a used field that is NaN is refused with its reason, and changes nothing
        conn.mav.set_position_target_local_ned_send(0, v.sysid, 1, M.MAV_FRAME_LOCAL_NED, POSITION_ONLY,
                                                    nan, 0.0, -0.5, nan, nan, nan, nan, nan, nan, 0.0, nan)
        txt = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=5,
                              condition="'Setpoint rejected' in STATUSTEXT.text")
        assert txt is not None and "not finite" in txt.text
        track = _positions(conn, v.sysid, 2.0)
        assert max(math.hypot(n - 0.5, e) for n, e, _ in track[-10:]) < 0.05
    finally:
        conn.close()


VELOCITY_ONLY = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


def test_velocity_setpoint_stream_over_mavlink_then_its_loss_holds(asmc_fleet):
    (v,) = asmc_fleet(1, scenario="free-flight-hover", overrides=["disturbance.wind.enabled=false"])
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{v.api_port}", source_system=250)
    try:
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10) is not None
        assert v.command("arm")["ok"] and v.command("takeoff", altitude_m=0.5)["ok"]
        _positions(conn, v.sysid, 6.0)
        nan = float("nan")
        end = time.monotonic() + 2.0
        while time.monotonic() < end:  # an offboard stream: 20 Hz, 0.3 m/s north, z held at 0.5 m
            conn.mav.set_position_target_local_ned_send(0, v.sysid, 1, M.MAV_FRAME_LOCAL_NED, VELOCITY_ONLY,
                                                        nan, nan, -0.5, 0.3, 0.0, nan, nan, nan, nan, 0.0, nan)
            time.sleep(0.05)
        txt = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=5,
                              condition="'Velocity setpoints lost' in STATUSTEXT.text")
        assert txt is not None
        track = _positions(conn, v.sysid, 3.0)
        n_end = track[-1][0]
        assert 0.3 < n_end < 1.0, track[-5:]  # about 0.6 m flown, then held
        assert abs(track[-1][0] - track[-10][0]) < 0.03
    finally:
        conn.close()
