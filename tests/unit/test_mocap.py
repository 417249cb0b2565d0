"""Navigation core (issue #10): the motion-capture sampler."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asmc_link.common.config import ConfigError, load_config
from asmc_link.common.geometry import quat_from_euler
from sitl.mocap import Mocap, MocapConfig
from sitl.sim import Simulator

RATE = 200.0


def state_at(t):
    s = [0.0] * 17
    s[0:3] = [math.sin(t), 0.5 * math.cos(0.3 * t), -0.5 - 0.1 * math.sin(2 * t)]
    s[6:10] = quat_from_euler(0.1 * math.sin(t), -0.05 * math.cos(t), 0.5 * t % (2 * math.pi) - math.pi)
    return s


def run(cfg, seconds=200.0, seed=4):
    m = Mocap(cfg, np.random.default_rng(seed), RATE)
    out = []
    for k in range(int(seconds * RATE)):
        t = k / RATE
        s = m.sample(state_at(t), t)
        if s is not None:
            out.append((k, s))
    return m, out


@pytest.mark.parametrize("rate_hz,latency", [(100.0, 2), (50.0, 0), (50.0, 7)])
def test_rate_latency_noise_over_a_long_run(rate_hz, latency):
    cfg = MocapConfig(True, rate_hz, 0.001, 0.004, latency, 0.0)
    m, out = run(cfg)
    assert len(out) == pytest.approx(200.0 * rate_hz, abs=latency + 1)
    every = int(RATE / rate_hz)
    for k, s in out:
        assert round(s.t_capture_s * RATE) % every == 0
        assert k == round(s.t_capture_s * RATE) + latency
        assert s.t_s == pytest.approx(s.t_capture_s + latency / RATE)
    err = np.array([[s.position_ned_m[i] - state_at(s.t_capture_s)[i] for i in range(3)] for _, s in out])
    assert err.std(axis=0) == pytest.approx([0.001] * 3, rel=0.05)
    assert abs(err.mean()) < 1e-4
    from asmc_link.common.geometry import euler_from_quat, wrap_pi

    att = np.array([[wrap_pi(a - b) for a, b in zip(s.euler_rad, euler_from_quat(*state_at(s.t_capture_s)[6:10]),
                                                     strict=True)] for _, s in out])
    assert att.std(axis=0) == pytest.approx([0.004] * 3, rel=0.05)
    assert euler_from_quat(*out[0][1].q) == pytest.approx(out[0][1].euler_rad, abs=1e-9)


def test_dropout_fraction():
    cfg = MocapConfig(True, 100.0, 0.001, 0.002, 2, 0.2)
    m, out = run(cfg)
    assert m.captures == 20000
    assert m.dropped / m.captures == pytest.approx(0.2, abs=0.01)
    assert len(out) == m.captures - m.dropped - len(m._queue)


def test_deterministic_for_a_seed():
    cfg = MocapConfig(True, 100.0, 0.001, 0.002, 2, 0.1)
    assert run(cfg, 10.0, 3)[1] == run(cfg, 10.0, 3)[1]
    assert run(cfg, 10.0, 3)[1] != run(cfg, 10.0, 5)[1]


def test_the_simulator_sends_each_delivered_sample_as_att_pos_mocap_and_changes_nothing_else():
    cfg = load_config("hover-short", overrides=["sensors.mocap.enabled=true", "sensors.mocap.rate_hz=50"])
    sim = Simulator(cfg)
    base = Simulator(load_config("hover-short"))
    from asmc_link.common.mavio import RxStats, new_mav, parse_datagram

    mav_a, mav_b = new_mav(1, 158), new_mav(1, 158)
    got = 0
    for _ in range(100):
        a, b = sim.sample(), base.sample()
        assert a == b  # the sensors and their random streams are untouched
        ma = parse_datagram(new_mav(2, 1), sim.encode(mav_a, a), RxStats())
        mb = parse_datagram(new_mav(2, 1), base.encode(mav_b, b), RxStats())
        mocap = [m for m in ma if m.get_type() == "ATT_POS_MOCAP"]
        assert [m.get_type() for m in ma if m.get_type() != "ATT_POS_MOCAP"] == [m.get_type() for m in mb]
        s = sim.mocap_sample
        if s is None:
            assert not mocap
        else:  # one ATT_POS_MOCAP, stamped with the capture time, NED position (float32)
            (m,) = mocap
            assert m.time_usec == round(s.t_capture_s * 1e6) < a.time_usec
            assert (m.x, m.y, m.z) == pytest.approx(s.position_ned_m, abs=1e-6)
        got += s is not None
        sim.step((0.0,) * 4, False)
        base.step((0.0,) * 4, False)
    assert got == 25  # 50 Hz from a 200 Hz loop (captures at steps 0, 4, ..., 96, 2 steps late)
    assert sim.last_mocap is not None and base.mocap is None and base.last_mocap is None


def test_mocap_keys_are_validated():
    with pytest.raises(ConfigError, match="sensors.mocap.rate_hz"):
        load_config(overrides=["sensors.mocap.rate_hz=120"])  # does not divide 200 Hz
    with pytest.raises(ConfigError, match="sensors.mocap.dropout_prob"):
        load_config(overrides=["sensors.mocap.dropout_prob=1.5"])
