"""Position hold with motion capture (issue 10, item 3), flown in process (the Simulator and Autopilot of the real
processes, gcs/session/inprocess.py) on the free-flight-hover scenario (free-flight aerodynamics, mocap on), measured
on the simulator's ground truth: the takeoff holds the start point, a position setpoint is reached and held; without
mocap the takeoff holds on the flow's dead reckoning (it drifted metres in the attitude mode before) and a position
setpoint is refused with its reason."""

from __future__ import annotations

import math

import pytest

from asmc_link.common.config import load_config
from asmc_link.common.protocol import FlightMode, FlightState
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.commander import Commander
from gcs.session.inprocess import to_step
from sitl.sim import Simulator


class Flight:
    def __init__(self, *overrides: str):
        cfg = load_config("free-flight-hover", overrides=["run.autostart=false", *overrides])
        self.sim, self.ap = Simulator(cfg), Autopilot(cfg)
        self.cm = Commander(self.ap)
        self._pending = [((0.0,) * 4, False)] * int(cfg["run"]["actuator_delay_steps"])

    def run(self, seconds: float) -> list[tuple[float, float, float]]:
        """Truth (north, east, altitude) after each step."""
        sim, ap, out = self.sim, self.ap, []
        for _ in range(int(round(seconds * sim.rate_hz))):
            ap.tick(to_step(sim.sample(), sim.mocap_sample))
            self._pending.append((ap.motors_norm, ap.armed))
            c, a = self._pending.pop(0)
            sim.step(c, a)
            s = sim.plant.state
            out.append((s[0], s[1], -s[2]))
        return out


def _stats(track, n0: float, e0: float) -> tuple[float, float, float]:
    d = [math.hypot(n - n0, e - e0) for n, e, _ in track]
    mn = sum(n for n, _, _ in track) / len(track) - n0
    me = sum(e for _, e, _ in track) / len(track) - e0
    return max(d), math.sqrt(sum(x * x for x in d) / len(d)), math.hypot(mn, me)


# measured (seed 1): calm air hold max 1.0 cm, rms 0.5 cm; the scenario's wind (0.5 m/s steady, 0.2 m/s gusts) max
# 7.9 cm, rms 5.5 cm, mean offset 3.1 cm with the default gains (controller.position.*)
@pytest.mark.parametrize("wind, max_cm, rms_cm, mean_cm", [(False, 2.0, 1.0, 1.0), (True, 12.0, 7.0, 5.0)])
def test_takeoff_holds_the_start_point_and_a_setpoint_half_a_metre_north_is_reached(wind, max_cm, rms_cm, mean_cm):
    f = Flight(f"disturbance.wind.enabled={'true' if wind else 'false'}")
    f.run(1.0)
    assert f.cm.arm().reason is None and f.cm.takeoff(0.5).reason is None
    assert f.ap.hold_ne is not None  # mocap: the takeoff holds where it started
    climb = f.run(10.0)
    assert f.ap.state == FlightState.FLYING and abs(climb[-1][2] - 0.5) < 0.05
    peak, rms, mean = _stats(climb[-1000:], 0.0, 0.0)  # the last 5 s, from the start point (the origin)
    assert peak < max_cm / 100 and rms < rms_cm / 100 and mean < mean_cm / 100, (peak, rms, mean)
    assert f.cm.position_setpoint(0.5, 0.0, 0.5, 0.0) is None
    go = f.run(10.0)
    reached = next(i for i, (n, e, _) in enumerate(go) if math.hypot(n - 0.5, e) < 0.05) / f.sim.rate_hz
    assert reached < 4.0
    peak, rms, mean = _stats(go[-600:], 0.5, 0.0)
    assert mean < min(0.05, mean_cm / 100) and peak < max_cm / 100, (peak, rms, mean)


def test_a_tilt_setpoint_ends_the_hold_and_without_mocap_there_are_no_position_setpoints():
    f = Flight("disturbance.wind.enabled=false")
    f.run(1.0)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(4.0)
    assert f.ap.hold_ne is not None
    assert f.cm.setpoint(0.5, 0.05, 0.0, 0.0) is None
    assert f.ap.hold_ne is None  # the paper's altitude/attitude mode
    g = Flight("sensors.mocap.enabled=false", "disturbance.wind.enabled=false")
    g.run(1.0)
    g.cm.arm()
    g.cm.takeoff(0.5)
    g.run(4.0)
    held = g.ap.hold_ne
    assert held is not None and not g.ap.position_ok  # held on the flow's dead reckoning
    assert g.cm.position_setpoint(0.5, 0.0, 0.5, 0.0) == "no absolute position (motion capture)"
    assert g.ap.hold_ne == held


# measured (bench/position_hold.py, 30 s, seeds 1-3): calm air max 6.2-7.8 cm; wind max 10.8-17.6 cm. In the
# attitude mode (no position loop: before the flow fed the hold) 4.2-8.4 m calm, 8.1-15.2 m in wind.
@pytest.mark.parametrize("wind, max_m", [(False, 0.2), (True, 0.4)])
def test_flow_only_hold_stays_near_the_start_point(wind, max_m):
    """No mocap: the takeoff and the hold fly on the position filter's flow velocity and its integral; 30 s of
    hold stay within max_m of the start point on ground truth, and the estimate stays relative, never absolute."""
    f = Flight("sensors.mocap.enabled=false", f"disturbance.wind.enabled={'true' if wind else 'false'}")
    f.run(1.0)
    assert f.cm.arm().reason is None and f.cm.takeoff(0.5).reason is None
    assert f.ap.hold_ne is not None
    n0, e0 = f.sim.plant.state[0], f.sim.plant.state[1]
    f.run(5.0)
    assert f.ap.state == FlightState.FLYING and f.ap.mode == FlightMode.HOLD
    track = f.run(30.0)
    peak, _, _ = _stats(track, n0, e0)
    assert peak < max_m, peak
    p = f.ap.estimator.position
    assert p.relative and not p.position_ok and f.ap.hold_ne is not None


def test_position_setpoints_are_checked():
    f = Flight("disturbance.wind.enabled=false")
    f.run(1.0)
    assert f.cm.position_setpoint(0.5, 0.0, 0.5, 0.0) == "not flying"
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(4.0)
    hold = f.ap.hold_ne
    assert f.cm.position_setpoint(math.nan, 0.0, 0.5, 0.0) == "position not finite"
    assert "geofence radius" in (f.cm.position_setpoint(20.0, 0.0, 0.5, 0.0) or "")
    assert "outside geofence" in (f.cm.position_setpoint(0.0, 0.0, 30.0, 0.0) or "")
    assert f.ap.hold_ne == hold  # a refusal changes nothing


def test_velocity_setpoints_fly_the_velocity_loop_and_their_loss_holds_the_position():
    f = Flight("disturbance.wind.enabled=false")
    f.run(1.0)
    f.cm.arm()
    f.cm.takeoff(0.5)
    f.run(5.0)
    track = []
    for _ in range(60):  # 3 s of setpoints at 20 Hz (an offboard stream), 0.3 m/s north
        assert f.cm.velocity_setpoint(0.3, 0.0, 0.5, 0.0) is None
        track += f.run(0.05)
    n0, n1 = track[-200][0], track[-1][0]  # the last second
    assert (n1 - n0) == pytest.approx(0.3, abs=0.05) and abs(track[-1][1]) < 0.05
    stop_n = n1
    after = f.run(4.0)
    assert f.ap.vel_ne is None and f.ap.hold_ne is not None
    assert any(e.text == "Velocity setpoints lost: holding position" for e in f.ap.take_events())
    assert abs(after[-1][0] - stop_n) < 0.25  # stopped where the stream ended (plus the braking distance)
    assert abs(after[-1][0] - after[-200][0]) < 0.02  # and holds
    assert f.cm.velocity_setpoint(math.inf, 0.0, 0.5, 0.0) == "velocity not finite"
