"""Mixer: eq. (4) forward and inverse, limits and the desaturation priority (roll/pitch > thrust > yaw)."""

from __future__ import annotations

import math
import random
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

import asmc_link
from asmc_link.common.vehicle import VehicleParams
from asmc_link.onboard.mixer import Mixer

_DEFAULTS = yaml.safe_load((Path(asmc_link.__file__).parent / "data" / "defaults.yaml").read_text())


def _profile(name: str) -> VehicleParams:
    return VehicleParams.from_dict(name, _DEFAULTS["vehicle"]["profiles"][name])


PROFILES = [_profile("paper"), _profile("mambo")]


def _scales(p: VehicleParams) -> tuple[float, float, float, float]:
    """Full-scale value of each channel, for relative comparisons."""
    s = p.w_max_rad_s ** 2
    return (4 * p.kt_n_s2 * s, 4 * p.kt_n_s2 * s, 4 * p.kt_n_s2 * s, 4 * p.kd_n_m_s2 * s)


def _inside(p: VehicleParams, w) -> bool:
    return all(p.w_min_rad_s - 1e-9 <= wi <= p.w_max_rad_s + 1e-9 for wi in w)


def test_channels_is_eq4():
    p = PROFILES[0]
    m = Mixer(p)
    w = (1500.0, 1600.0, 1700.0, 1800.0)
    s = [x * x for x in w]
    kt, kd = p.kt_n_s2, p.kd_n_m_s2
    expect = (kt * sum(s), kt * (s[0] + s[1] - s[2] - s[3]), kt * (-s[0] + s[1] + s[2] - s[3]),
              kd * (s[0] - s[1] + s[2] - s[3]))
    assert m.channels(w) == pytest.approx(expect, rel=1e-12)


@pytest.mark.parametrize("p", PROFILES, ids=lambda p: p.name)
def test_round_trip_inside_limits(p):
    """channels -> speeds -> channels within 1e-9 relative for random feasible demands (seeded)."""
    m = Mixer(p)
    rng = random.Random(42)
    scale = _scales(p)
    for _ in range(2000):
        w = tuple(rng.uniform(p.w_min_rad_s, p.w_max_rad_s) for _ in range(4))
        u = m.channels(w)
        if u[0] <= 0.0:
            continue
        res = m.mix(u)
        assert not res.saturated
        assert m.motor_speeds(u) == res.w
        u2 = m.channels(res.w)
        for a, b, sc in zip(u, u2, scale, strict=True):
            assert abs(a - b) <= 1e-9 * sc
        for a, b, sc in zip(u, res.achieved, scale, strict=True):
            assert abs(a - b) <= 1e-9 * sc
        assert res.w == pytest.approx(w, rel=1e-9)


def test_hover_gives_hover_speed():
    for p in PROFILES:
        m = Mixer(p)
        res = m.mix((p.mass_kg * p.g_m_s2, 0.0, 0.0, 0.0))
        assert res.w == pytest.approx((p.hover_w_rad_s,) * 4, rel=1e-12)
        assert not res.saturated


@pytest.mark.parametrize("p", PROFILES, ids=lambda p: p.name)
def test_no_thrust_is_armed_idle(p):
    m = Mixer(p)
    for u in ((0.0, 0.0, 0.0, 0.0), (-1.0, 1e-3, -1e-3, 1e-4), (-0.1, 0.0, 0.0, 0.0)):
        assert m.motor_speeds(u) == (p.w_min_rad_s,) * 4
    assert m.mix((-1.0, 0.0, 0.0, 0.0)).saturated


@pytest.mark.parametrize("p", PROFILES, ids=lambda p: p.name)
def test_speeds_always_inside_limits(p):
    m = Mixer(p)
    rng = random.Random(7)
    sc = _scales(p)
    for _ in range(3000):
        u = (rng.uniform(-0.1, 1.5) * sc[0], rng.uniform(-1, 1) * sc[1], rng.uniform(-1, 1) * sc[2],
             rng.uniform(-1, 1) * sc[3])
        res = m.mix(u)
        assert _inside(p, res.w)
        assert all(math.isfinite(x) for x in res.achieved)
        assert m.channels(res.w) == pytest.approx(res.achieved, rel=1e-9, abs=1e-12 * sc[0])


def test_yaw_given_up_before_roll_pitch():
    p = PROFILES[1]  # mambo: w_min > 0, both limits matter
    m = Mixer(p)
    kt, kd, smax = p.kt_n_s2, p.kd_n_m_s2, p.w_max_rad_s ** 2
    u = (p.mass_kg * p.g_m_s2, 0.3 * kt * smax, 0.2 * kt * smax, 2.0 * kd * smax)  # huge yaw
    res = m.mix(u)
    assert res.saturated
    assert res.achieved[0] == pytest.approx(u[0], rel=1e-9)
    assert res.achieved[1] == pytest.approx(u[1], rel=1e-9)
    assert res.achieved[2] == pytest.approx(u[2], rel=1e-9)
    assert 0.0 < res.achieved[3] < u[3]
    assert _inside(p, res.w)
    # some rotor is at a limit: the yaw could not be larger
    assert any(abs(w - p.w_max_rad_s) < 1e-6 or abs(w - p.w_min_rad_s) < 1e-6 for w in res.w)
    # negative yaw symmetric
    res2 = m.mix((u[0], u[1], u[2], -u[3]))
    assert res2.achieved[3] < 0.0 and res2.achieved[1] == pytest.approx(u[1], rel=1e-9)


def test_thrust_shifted_to_keep_roll_pitch():
    p = PROFILES[1]
    m = Mixer(p)
    kt, smax, smin = p.kt_n_s2, p.w_max_rad_s ** 2, p.w_min_rad_s ** 2
    roll = 0.4 * kt * (smax - smin)
    # too much thrust: collective lowered, roll kept
    hi = m.mix((4 * kt * smax * 0.98, roll, 0.0, 0.0))
    assert hi.saturated and hi.achieved[1] == pytest.approx(roll, rel=1e-9)
    assert hi.achieved[0] < 4 * kt * smax * 0.98
    assert max(hi.w) == pytest.approx(p.w_max_rad_s, rel=1e-9)
    # too little thrust: collective raised, roll kept
    lo = m.mix((4 * kt * smin * 1.02, roll, 0.0, 0.0))
    assert lo.saturated and lo.achieved[1] == pytest.approx(roll, rel=1e-9)
    assert lo.achieved[0] > 4 * kt * smin * 1.02
    assert min(lo.w) == pytest.approx(p.w_min_rad_s, rel=1e-9)


def test_roll_pitch_scaled_together_when_they_cannot_fit():
    p = PROFILES[1]
    m = Mixer(p)
    kt, smax, smin = p.kt_n_s2, p.w_max_rad_s ** 2, p.w_min_rad_s ** 2
    u = (p.mass_kg * p.g_m_s2, 1.5 * kt * (smax - smin), 0.75 * kt * (smax - smin), 1e-5)
    res = m.mix(u)
    assert res.saturated and _inside(p, res.w)
    assert res.achieved[1] / res.achieved[2] == pytest.approx(2.0, rel=1e-9)  # ratio kept
    assert res.achieved[1] < u[1]
    assert res.achieved[3] == pytest.approx(0.0, abs=1e-15)  # yaw given up
    assert max(res.w) == pytest.approx(p.w_max_rad_s) and min(res.w) == pytest.approx(p.w_min_rad_s)


def test_paper_profile_zero_w_min():
    p = PROFILES[0]
    assert p.w_min_rad_s == 0.0
    m = Mixer(p)
    res = m.mix((0.01, 0.0, 0.0, 1e-4))  # tiny thrust, yaw wants a negative w^2
    assert _inside(p, res.w) and res.saturated
    assert res.achieved[0] == pytest.approx(0.01, rel=1e-9)


def test_params_limits_respected_after_replace():
    p = replace(PROFILES[1], w_min_rad_s=1000.0, w_max_rad_s=2000.0)
    m = Mixer(p)
    for u in ((0.6, 0.0, 0.0, 0.0), (0.2, 0.1, -0.1, 1e-3), (2.0, 0.0, 0.0, -1e-3)):
        assert _inside(p, m.motor_speeds(u))


@pytest.mark.parametrize("p", PROFILES, ids=lambda p: p.name)
def test_priority_on_random_demands(p):
    """Roll/pitch met whenever they fit alone; thrust met whenever it fits with them and zero yaw;
    yaw always between 0 and its demand."""
    m = Mixer(p)
    rng = random.Random(11)
    kt = p.kt_n_s2
    smin, smax = p.w_min_rad_s ** 2, p.w_max_rad_s ** 2
    sc = _scales(p)
    for _ in range(5000):
        u = (rng.uniform(0.0, 1.2) * sc[0], rng.uniform(-0.6, 0.6) * sc[1], rng.uniform(-0.6, 0.6) * sc[2],
             rng.uniform(-0.6, 0.6) * sc[3])
        res = m.mix(u)
        assert _inside(p, res.w)
        c, a, b = u[0] / (4 * kt), (u[1] - u[2]) / (4 * kt), (u[1] + u[2]) / (4 * kt)
        rp = max(abs(a), abs(b))
        if 2 * rp <= (smax - smin) * (1 - 1e-9):
            assert res.achieved[1] == pytest.approx(u[1], rel=1e-9, abs=1e-9 * sc[1])
            assert res.achieved[2] == pytest.approx(u[2], rel=1e-9, abs=1e-9 * sc[2])
            if smin + rp <= c * (1 - 1e-9) and c * (1 + 1e-9) <= smax - rp:
                assert res.achieved[0] == pytest.approx(u[0], rel=1e-9)
        ya = res.achieved[3]
        assert ya * u[3] >= -1e-12 * sc[3] ** 2 and abs(ya) <= abs(u[3]) * (1 + 1e-9) + 1e-12 * sc[3]
        if not res.saturated:
            assert res.achieved == pytest.approx(u, rel=1e-9, abs=1e-9 * sc[3])
