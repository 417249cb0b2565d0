"""The vehicle's failsafes and limits (asmc_link/onboard/failsafe.py) on a real Autopilot from the real
configuration, with an injected wall clock and vehicle time: GCS loss after FS_GCS_TIMEOUT of vehicle time (and
the 2 s wall-time guard), the fence breach's landing decision, the setpoint limits, typed events."""

from __future__ import annotations

import math

from test_mavlink_commands import STEP_US, tick, vehicle

from asmc_link.common.config import load_config
from asmc_link.common.protocol import FlightState
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.commander import Commander
from asmc_link.onboard.events import CRITICAL, INFO, WARNING
from asmc_link.onboard.failsafe import FenceFailsafe, GcsLossFailsafe, setpoint_problem
from asmc_link.onboard.hil_link import SensorStep


class Clock:
    def __init__(self) -> None:
        self.now_s = 50.0

    def __call__(self) -> float:
        return self.now_s


def flying(*overrides: str) -> tuple[Autopilot, Clock]:
    """A real autopilot taking off (a flying state for the failsafes), with a fake wall clock."""
    clock = Clock()
    ap = Autopilot(load_config("hover-short", overrides=["run.autostart=false", *overrides]), wall_clock=clock)
    tick(ap, 3)
    cmd = Commander(ap)
    assert cmd.arm().result == 0 and cmd.takeoff(0.5).result == 0
    ap.take_events()
    return ap, clock


# ---- GCS loss ----------------------------------------------------------------------------------------------
def test_gcs_loss_lands_after_the_timeout_of_vehicle_time_and_two_seconds_of_wall_time():
    ap, clock = flying("controller.failsafe.gcs_timeout_s=1.5")
    t0 = ap.status().t_us
    ap.gcs_heartbeat(t0)
    timeout_us = 1_500_000
    clock.now_s += 5.0
    assert list(ap.check_failsafes(t0 + timeout_us - STEP_US)) == [] and ap.state == FlightState.TAKEOFF
    clock.now_s -= 4.0  # vehicle time is up, but only 1 s of wall time passed (fast lockstep): not yet
    assert list(ap.check_failsafes(t0 + timeout_us)) == [] and ap.state == FlightState.TAKEOFF
    clock.now_s += 1.0
    (e,) = ap.check_failsafes(t0 + timeout_us)
    assert (e.severity, e.text) == (CRITICAL, "GCS lost for 1.5 s: failsafe land")
    assert ap.state == FlightState.FAILSAFE
    assert [(x.severity, x.text) for x in ap.take_events()] == [(CRITICAL, "Failsafe: landing")]
    assert list(ap.check_failsafes(t0 + 2 * timeout_us)) == []  # once per loss


def test_gcs_loss_with_action_none_warns_and_flies_on():
    ap, clock = flying("controller.failsafe.action=none")
    ap.gcs_heartbeat(ap.status().t_us)
    clock.now_s += 10.0
    (e,) = ap.check_failsafes(ap.status().t_us + 3_000_000)
    assert (e.severity, e.text) == (WARNING, "GCS lost for 3.0 s (failsafe action none)")
    assert ap.state == FlightState.TAKEOFF and ap.events == []


def test_no_gcs_heartbeat_ever_no_failsafe_unless_configured_from_arming():
    ap, clock = flying()
    clock.now_s += 100.0
    assert list(ap.check_failsafes(ap.status().t_us + 60_000_000)) == [] and ap.state == FlightState.TAKEOFF
    ap, clock = flying("controller.failsafe.require_gcs_heartbeat=false")
    clock.now_s += 100.0
    (e,) = ap.check_failsafes(ap.status().t_us + 3_000_000)
    assert e.text.endswith("failsafe land") and ap.state == FlightState.FAILSAFE


def test_gcs_loss_only_in_the_air_and_a_heartbeat_rearms_it():
    clock = Clock()
    fs = GcsLossFailsafe(Autopilot(load_config("hover-short")).settings, clock)
    fs.heard(0)
    clock.now_s += 10.0
    assert fs.check(10_000_000, FlightState.ARMED) is None
    assert fs.check(10_000_000, FlightState.LANDING) is None
    trip = fs.check(10_000_000, FlightState.MISSION)
    assert trip is not None and trip.land and fs.tripped
    fs.heard(11_000_000)
    assert not fs.tripped and fs.heartbeats == 2
    assert fs.check(12_000_000, FlightState.MISSION) is None


# ---- fence -------------------------------------------------------------------------------------------------
def test_fence_breach_while_flying_lands_once_per_flight():
    ap, _ = flying()
    ap.est = ap.est._replace(z_m=3.31)  # GF_ALT_MAX 3 m + GF_ALT_MARGIN 0.3 m
    (e,) = ap.check_failsafes(ap.status().t_us)
    assert (e.severity, e.text) == (CRITICAL, "Fence breach 3.31 m > 3.30 m: failsafe land")
    assert ap.state == FlightState.FAILSAFE
    assert [x.text for x in ap.take_events()] == ["Failsafe: landing"]
    assert list(ap.check_failsafes(ap.status().t_us)) == []


def test_fence_inside_the_margin_is_not_a_breach_and_action_none_only_warns_once():
    ap, _ = flying("controller.failsafe.fence_action=none")
    ap.est = ap.est._replace(z_m=3.29)
    assert list(ap.check_failsafes(ap.status().t_us)) == []
    ap.est = ap.est._replace(z_m=3.5)
    (e,) = ap.check_failsafes(ap.status().t_us)
    assert (e.severity, e.text) == (WARNING, "Fence breach 3.50 m > 3.30 m (action none)")
    assert ap.state == FlightState.TAKEOFF
    assert list(ap.check_failsafes(ap.status().t_us)) == []


def test_fence_rearms_after_the_flight():
    settings = Autopilot(load_config("hover-short")).settings
    fence = FenceFailsafe(settings)
    assert fence.check(FlightState.FLYING, 4.0).land
    assert fence.check(FlightState.FLYING, 4.0) is None
    assert fence.check(FlightState.DISARMED, 0.0) is None and not fence.breached
    assert fence.check(FlightState.MISSION, 4.0) is not None
    assert fence.check(FlightState.DISARMED, None) is None


# ---- limits and events -------------------------------------------------------------------------------------
def test_setpoint_limits():
    s = Autopilot(load_config("hover-short")).settings
    assert setpoint_problem(s, 1.0, 0.1, -0.1, 3.0) is None
    assert setpoint_problem(s, 0.05, 0.0, 0.0, 0.0) == "0.05 m outside geofence [0.1, 3] m"
    assert setpoint_problem(s, math.inf, 0.0, 0.0, 0.0) == "altitude not a finite number"
    assert setpoint_problem(s, 1.0, math.nan, 0.0, 0.0) == "attitude not finite"
    assert setpoint_problem(s, 1.0, 0.0, -0.9, 0.0) == "tilt (0.00, -0.90) rad beyond 0.8"
    assert setpoint_problem(s, 1.0, 0.0, 0.0, -3.2) == "yaw -3.20 rad outside [-pi, pi]"
    assert setpoint_problem(s, 1.0, 0.0, 0.0, math.pi) is None


def test_a_setpoint_denied_by_the_vehicle_changes_nothing():
    ap = vehicle()
    before = (ap.state, ap.setpoint)
    assert Commander(ap).setpoint(1.0, 0.0, 0.0, 0.0) == "not flying"
    assert (ap.state, ap.setpoint) == before


def test_events_carry_the_severity_the_autopilot_gave_them():
    ap, clock = flying("controller.failsafe.sensor_timeout_s=0.2")
    ap.sensors_silent(1.0)
    assert [(e.severity, e.text) for e in ap.take_events()] == [
        (CRITICAL, "No sensor data for 1.0 s: failsafe land"), (CRITICAL, "Failsafe: landing")]
    ap = vehicle()
    Commander(ap).arm()
    assert [(e.severity, e.text) for e in ap.take_events()] == [(INFO, "Armed")]


def test_a_lost_sensor_is_a_warning_and_its_failsafe_critical():
    ap, _ = flying()
    t_us = ap.status().t_us
    for _ in range(50):  # 0.25 s of IMU samples that are not numbers, in the air
        t_us += STEP_US
        ap.tick(SensorStep(t_us, (math.nan,) * 3, (math.nan,) * 3, (0.2, 0.0, 0.4), 101325.0, (0.05, True), None))
    events = [(e.severity, e.text) for e in ap.take_events()]
    assert events[0] == (WARNING, "IMU lost")
    assert events[1][0] == CRITICAL and events[1][1].startswith("IMU invalid: failsafe land, open loop")
    assert ap.state == FlightState.FAILSAFE
