"""LOCAL_POSITION_NED as PX4 sends it (issue 10): only while the horizontal position is valid (PX4's xy_valid:
motion capture, or dead reckoning on a fresh optical flow), because MAVSDK sets health.is_local_position_ok on
every one that arrives. Through the real controller and simulator processes, pymavlink on the GCS port (one of the
links MAVSDK and QGroundControl use): mocap off and the flow out for the whole flight, so the position is valid on
the ground (the vehicle knows it rests) and not in the air. The bridge's link gets it always (unit test
tests/unit/test_nav_mocap_link.py)."""

from __future__ import annotations

import math
import time

from conftest import ack_ok
from pymavlink import mavutil

M = mavutil.mavlink
NO_FLOW = "faults.sensors=[{t_s: 0, duration_s: 100000, sensor: flow, kind: dropout}]"


def test_no_local_position_ned_on_the_gcs_port_without_a_valid_position(vehicle_gcs):
    v, gcs = vehicle_gcs("sensors.mocap.enabled=false", NO_FLOW)
    assert gcs.wait("LOCAL_POSITION_NED", timeout=5) is not None  # on the ground: at rest, valid
    assert ack_ok(gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1))
    assert ack_ok(gcs.command(M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 0.5))
    assert gcs.wait("ALTITUDE", lambda m: m.altitude_relative > 0.3, timeout=15) is not None
    time.sleep(0.5)  # (the dead reckoning's 0.3 s timeout, and frames already on their way)
    i = gcs.mark()
    assert gcs.wait("ALTITUDE", lambda m: False, timeout=1.5, since=i) is None  # 1.5 s of telemetry
    assert len(gcs.collect("ALTITUDE", i)) >= 10  # the link is alive ...
    assert gcs.collect("LOCAL_POSITION_NED", i) == []  # ... without a local position
    glob = gcs.collect("GLOBAL_POSITION_INT", i)
    assert glob and all(abs(m.relative_alt - 500) < 250 for m in glob)  # the altitude is still there
    sys_status = gcs.collect("SYS_STATUS", i)
    assert sys_status and not sys_status[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
    assert ack_ok(gcs.command(M.MAV_CMD_NAV_LAND, *([math.nan] * 7)))
    assert gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                    and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=20) is not None
    assert gcs.wait("LOCAL_POSITION_NED", timeout=3) is not None  # landed: at rest again
