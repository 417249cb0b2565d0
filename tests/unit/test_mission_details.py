"""Uploaded-mission details (issue 10), flown in process over the real Autopilot, its Commander, MissionVehicle and
MissionProtocol (free-flight-hover: mocap on, calm air), positions from the simulator's ground truth: LAND in the
middle of a mission holds the point where it began while the vehicle descends; a fence changed after the upload
(GF_ALT_MAX lowered) refuses the mission's start with the item and the reason, and nothing changes."""

from __future__ import annotations

import math

from asmc_link.common.mavio import mavlink as M
from asmc_link.common.protocol import FlightState
from asmc_link.onboard.mavlink.mission import MissionProtocol
from asmc_link.onboard.mission_vehicle import MissionVehicle
from tests.unit.test_mavlink_commands import Wire, _gcs
from tests.unit.test_mission_protocol import upload
from tests.unit.test_position_hold import Flight


def local(seq: int, n: float, e: float, alt: float, cmd: int = M.MAV_CMD_NAV_WAYPOINT):
    """A MISSION_ITEM_INT in MAV_FRAME_LOCAL_NED (metres x 1e4, z down)."""
    return _gcs.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_LOCAL_NED, cmd, 0, 1, 0.0, 0.0, 0.0, math.nan,
                                        int(round(n * 1e4)), int(round(e * 1e4)), -alt)


LINE = [local(0, 0.0, 0.0, 0.8, M.MAV_CMD_NAV_TAKEOFF), local(1, 1.5, 0.0, 0.8), local(2, 1.5, 1.5, 0.8)]


def _mission_rig():
    f = Flight("disturbance.wind.enabled=false")
    wire = Wire()
    proto = MissionProtocol(wire.port, MissionVehicle(f.ap))
    assert upload(proto, wire, LINE).type == M.MAV_MISSION_ACCEPTED
    f.run(1.0)
    return f


def test_land_during_a_mission_holds_the_point_it_began_at():
    f = _mission_rig()
    assert f.cm.arm().reason is None and f.cm.mission_start().reason is None
    while not (f.ap.nav is not None and f.ap.nav.current == 1 and f.sim.plant.state[0] > 0.5):
        f.run(0.05)  # on the first leg, 0.5 m north of home, moving at the mission speed
        assert f.ap.state == FlightState.MISSION
    assert f.cm.land().reason is None and f.ap.state == FlightState.LANDING
    assert f.ap.nav is None and f.ap.hold_ne is not None
    hn, he = f.ap.hold_ne
    track = []
    while f.ap.state != FlightState.DISARMED and len(track) < 20 * 200:
        track += f.run(1.0 / 200)
    assert f.ap.state == FlightState.DISARMED
    # measured: the braking from 0.55 m/s takes it 0.24 m past the point held, it lands 0.06 m from it (the last
    # 0.1 m of the descent is level, no position loop); before, it flew on along the leg: 0.83 m, still moving
    assert f.ap.hold_ne == (hn, he)  # the point held stayed put
    assert max(math.hypot(n - hn, e - he) for n, e, _ in track) < 0.35
    n, e, a = track[-1]
    assert math.hypot(n - hn, e - he) < 0.12 and a < 0.05, track[-1]


def test_a_fence_lowered_after_the_upload_refuses_the_start_with_the_item_and_the_reason():
    f = _mission_rig()
    f.ap.settings.max_altitude_m = 0.6  # (GF_ALT_MAX lowered after the upload)
    assert f.cm.arm().reason is None
    d = f.cm.mission_start()
    assert d.result == M.MAV_RESULT_DENIED
    assert d.reason == "mission item 0: altitude 0.80 m outside the geofence [0.1, 0.6] m", d.reason
    assert f.ap.state == FlightState.ARMED and f.ap.nav is None
    f.ap.settings.max_altitude_m = 2.0
    assert f.cm.mission_start().reason is None and f.ap.state == FlightState.MISSION
