"""The simulator loop object (no sockets): bad actuator commands, seeding, the sensor schedule."""

from __future__ import annotations

import math

from asmc_link.common.config import load_config
from asmc_link.common.mavio import RxStats, new_mav, parse_datagram
from sitl.sim import Simulator


def test_nan_and_out_of_range_commands_are_clipped_and_counted():
    sim = Simulator(load_config("hover-short"))
    for _ in range(50):
        sim.step((float("nan"), 2.0, -1.0, 0.5), armed=True)
    assert sim.bad_commands == 50
    assert all(math.isfinite(v) for v in sim.plant.state)
    assert sim.plant.altitude_m >= 0.0


def test_one_datagram_per_step_with_sonar_and_baro_at_their_rates():
    cfg = load_config("hover-short")
    sim = Simulator(cfg)
    mav, rx = new_mav(255, 0), RxStats()
    counts: dict[str, int] = {}
    for _ in range(200):  # one simulated second
        for m in parse_datagram(mav, sim.encode(new_mav(1, 200), sim.sample()), rx):
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
        sim.step((0.0, 0.0, 0.0, 0.0), armed=False)
    assert counts["HIL_SENSOR"] == 200
    assert counts["DISTANCE_SENSOR"] == int(cfg["sensors"]["sonar"]["rate_hz"])
    assert counts["HIL_STATE_QUATERNION"] == int(cfg["run"]["truth_rate_hz"])
    assert rx.bad_frames == 0


def test_same_seed_same_world_other_seed_other_noise():
    a, b, c = (Simulator(load_config("hover-short", overrides=[f"run.seed={s}"])) for s in (3, 3, 4))
    sa, sb, sc = a.sample(), b.sample(), c.sample()
    assert sa == sb
    assert sa.imu != sc.imu


def test_a_disarmed_vehicle_stays_on_the_ground_in_its_own_estimate():
    """Sonar below its minimum range, baro noise and 1 % sonar outliers for a minute on the ground: the landed
    constraint keeps the altitude estimate at 0 (it once wandered to 0.75 m and took off from there)."""
    from asmc_link.onboard.autopilot import Autopilot
    from gcs.session.inprocess import to_step

    for seed in (1, 6):
        cfg = load_config("hover-short", overrides=["run.autostart=false", f"run.seed={seed}"])
        sim, ap = Simulator(cfg), Autopilot(cfg)
        worst = 0.0
        for _ in range(200 * 60):
            motors = ap.tick(to_step(sim.sample()))
            sim.step(motors, ap.armed)
            worst = max(worst, abs(ap.est.z_m))
        assert worst < 0.02, (seed, worst)
