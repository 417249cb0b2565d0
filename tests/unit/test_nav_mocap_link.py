"""Motion capture over the HIL link (issue 10, item 2): the simulator's ATT_POS_MOCAP is parsed by the controller's
HIL link, fused by the estimator's horizontal position filter, reported by LOCAL_POSITION_NED, and SYS_STATUS
says the position is absolute (MAVSDK's is_local/global_position_ok) only with mocap."""

from __future__ import annotations

from asmc_link.common.config import load_config
from asmc_link.common.mavio import new_mav
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.hil_link import _mocap_of
from asmc_link.onboard.mavlink import streams
from asmc_link.onboard.mavlink.port import M
from gcs.session.inprocess import to_step
from sitl.sim import Simulator


def _fly(overrides: list[str], seconds: float) -> tuple[Simulator, Autopilot]:
    cfg = load_config("free-flight-hover", overrides=overrides)
    sim, ap = Simulator(cfg), Autopilot(cfg)
    pending = [((0.0,) * 4, False)] * int(cfg["run"]["actuator_delay_steps"])
    for _ in range(int(seconds * sim.rate_hz)):
        ap.tick(to_step(sim.sample(), sim.mocap_sample))
        pending.append((ap.motors_norm, ap.armed))
        c, a = pending.pop(0)
        sim.step(c, a)
    return sim, ap


def _bits(ap: Autopilot) -> tuple[int, int, int]:
    st = ap.status()
    return streams.sensor_bits(st, st.t_us, streams.SensorSeen(), False, lambda: True)


def test_mocap_sample_with_its_lag():
    assert _mocap_of((990_000, 1.0, 2.0, -0.5), 1_000_000) == (1.0, 2.0, -0.5, 0.01)
    assert _mocap_of(None, 1_000_000) is None
    assert _mocap_of((1_005_000, 1.0, 2.0, -0.5), 1_000_000) is None  # stamped after the step: refused


def test_mocap_position_is_fused_and_reported_as_absolute():
    sim, ap = _fly([], 6.0)
    s = sim.plant.state
    n, e = ap.estimator.position_ned
    assert abs(s[0]) + abs(s[1]) > 0.1  # (it moved: the wind, no position loop here)
    assert abs(n - s[0]) < 0.01 and abs(e - s[1]) < 0.01
    st = ap.status()
    assert st.position_ok and st.horizontal[:2] == (n, e)
    msg = streams.local_position(new_mav(1, 1), st, st.t_us)[0]
    assert (msg.x, msg.y) == (n, e)
    present, enabled, health = _bits(ap)
    for b in (M.MAV_SYS_STATUS_SENSOR_GPS, M.MAV_SYS_STATUS_SENSOR_VISION_POSITION):
        assert present & enabled & health & b


def test_without_mocap_the_position_is_dead_reckoned_and_not_ok():
    sim, ap = _fly(["sensors.mocap.enabled=false"], 6.0)
    assert not ap.status().position_ok and not ap.estimator.position.position_ok
    present, _, health = _bits(ap)
    assert not present & M.MAV_SYS_STATUS_SENSOR_GPS and not health & M.MAV_SYS_STATUS_SENSOR_GPS
