"""Navigation core (issue #10): the horizontal position KF on synthetic data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asmc_link.common.config import load_config
from asmc_link.common.geometry import ned_to_body, quat_from_euler
from asmc_link.onboard.estimation.position import (
    PositionConfig,
    PositionEstimator,
    accel_from_specific_force,
    accel_from_tilt,
    flow_to_world,
)

DT = 0.005
MOCAP_NOISE = 0.002


def truth(t):
    """A wandering horizontal trajectory: position, velocity, acceleration per axis (n, e)."""
    w1, w2 = 0.7, 0.45
    p = (0.6 * math.sin(w1 * t), 0.4 * math.cos(w2 * t) - 0.4)
    v = (0.6 * w1 * math.cos(w1 * t), -0.4 * w2 * math.sin(w2 * t))
    a = (-0.6 * w1 * w1 * math.sin(w1 * t), -0.4 * w2 * w2 * math.cos(w2 * t))
    return p, v, a


def run(seconds, mocap=lambda t: True, flow=True, seed=1, accel_bias=(0.05, -0.04), cfg=None):
    """Returns (estimator, list of (t, true p, estimate)). Accelerometer: truth + bias + white 0.1 m/s^2 at
    200 Hz; mocap 100 Hz, 2 mm, 2 steps late; flow 50 Hz, 0.05 m/s."""
    rng = np.random.default_rng(seed)
    est = PositionEstimator(cfg or PositionConfig.from_dict(load_config()["estimator"]["position"]), DT)
    log = []
    pending = []
    n = int(round(seconds / DT))
    noise = rng.standard_normal((n, 6)).tolist()
    for k in range(n):
        t = k * DT
        p, v, a = truth(t)
        nk = noise[k]
        est.predict(a[0] + accel_bias[0] + 0.1 * nk[0], a[1] + accel_bias[1] + 0.1 * nk[1])
        tn = t + DT  # the state the prediction reached
        p, v, _ = truth(tn)
        if k % 2 == 0 and mocap(tn):
            pending.append((k + 2, tn, p[0] + MOCAP_NOISE * nk[2], p[1] + MOCAP_NOISE * nk[3]))
        while pending and pending[0][0] <= k:
            _, tc, zn, ze = pending.pop(0)
            est.update_mocap(zn, ze, tc)
        if flow and k % 4 == 0:
            est.update_flow(v[0] + 0.05 * nk[4], v[1] + 0.05 * nk[5])
        log.append((tn, p, est.estimate()))
    return est, log


def test_with_mocap_the_error_is_within_the_mocap_noise():
    est, log = run(30.0)
    err = np.array([[e.north_m - p[0], e.east_m - p[1]] for t, p, e in log if t > 2.0])
    rms = float(np.sqrt((err ** 2).mean()))
    assert rms < MOCAP_NOISE  # filtered below the raw noise
    assert all(e.position_ok and not e.relative for t, _, e in log if t > 0.1)
    assert est.counters["mocap_rejected"] == 0 and est.counters["mocap_resets"] == 1


def test_flow_only_drift_over_30_s_is_bounded():
    est, log = run(30.0, mocap=lambda t: False)
    drift = [math.hypot(e.north_m - p[0], e.east_m - p[1]) for _, p, e in log]
    assert all(e.relative and not e.position_ok for t, _, e in log if t > 0.1)
    final = drift[-1]
    print(f"flow-only drift after 30 s: {final:.3f} m (max {max(drift):.3f} m)")
    assert final < 0.3 and max(drift) < 0.3
    # the covariance admits the drift: the filter knows it is dead reckoning
    assert log[-1][2].pos_std_m > 0.05
    # deterministic
    _, log2 = run(30.0, mocap=lambda t: False)
    assert log2[-1][2] == log[-1][2]


def test_mocap_dropout_then_recovery():
    cfg = PositionConfig.from_dict(load_config()["estimator"]["position"])
    est, log = run(20.0, mocap=lambda t: not (8.0 <= t < 12.0), cfg=cfg)
    by_t = {round(t, 3): e for t, _, e in log}
    assert by_t[7.9].position_ok
    assert not by_t[round(8.0 + cfg.mocap_timeout_s + 0.05, 3)].position_ok and by_t[9.0].relative
    err_gap = max(math.hypot(e.north_m - p[0], e.east_m - p[1]) for t, p, e in log if 8.0 <= t < 12.0)
    assert err_gap < 0.1  # 4 s on flow
    assert by_t[12.1].position_ok
    assert est.counters["mocap_resets"] == 2  # the first sample and the return
    err_back = max(math.hypot(e.north_m - p[0], e.east_m - p[1]) for t, p, e in log if t > 12.1)
    assert err_back < 4 * MOCAP_NOISE


def test_without_flow_or_mocap_it_is_neither():
    est, log = run(2.0, mocap=lambda t: False, flow=False)
    assert not log[-1][2].position_ok and not log[-1][2].relative


def test_an_outlier_is_gated():
    est, _ = run(3.0)
    n0 = est.counters["mocap_rejected"]
    assert not est.update_mocap(est.pn + 1.0, est.pe)
    assert est.counters["mocap_rejected"] == n0 + 1
    assert not est.update_mocap(float("nan"), 0.0)


def test_the_helpers_agree_with_the_frames():
    g = 9.81
    q = quat_from_euler(0.1, -0.2, 0.8)
    # thrust holding altitude at that attitude: specific force = -T/m along body z, T/m = g / (c phi c theta)
    f = -g / (math.cos(0.1) * math.cos(-0.2))
    an, ae = accel_from_specific_force(q, 0.0, 0.0, f)
    assert (an, ae) == pytest.approx(accel_from_tilt(0.1, -0.2, 0.8, g), abs=1e-12)
    # nose down at yaw 0 accelerates north
    assert accel_from_tilt(0.0, -0.1, 0.0)[0] > 0.0 and accel_from_tilt(0.1, 0.0, 0.0)[1] > 0.0
    v = (0.7, -0.4, 0.15)
    bx, by, _ = ned_to_body(q, *v)
    assert flow_to_world(q, bx, by, v[2]) == pytest.approx(v[:2], abs=1e-12)


def test_the_dcm_helpers_match_the_quaternion_ones():
    from asmc_link.common.geometry import dcm_from_quat
    from asmc_link.onboard.estimation.position import accel_from_dcm, flow_to_world_dcm

    q = quat_from_euler(-0.2, 0.15, -2.0)
    r = dcm_from_quat(*q)
    assert accel_from_dcm(r, 0.3, -0.2, -9.5) == pytest.approx(accel_from_specific_force(q, 0.3, -0.2, -9.5))
    assert flow_to_world_dcm(r, 0.4, 0.1, -0.2) == pytest.approx(flow_to_world(q, 0.4, 0.1, -0.2))
