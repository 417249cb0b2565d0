"""Navigation core (issue #10): free-flight aerodynamics and wind in the plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from asmc_link.common.config import ConfigError, load_config, plant_params
from asmc_link.common.geometry import ned_to_body, quat_from_euler
from sitl.disturbances import Wind, WindConfig
from sitl.plant import AeroParams, Plant, derivative
from sitl.sim import Simulator

FREE = "free-flight-hover"


@pytest.fixture(scope="module")
def mambo():
    cfg = load_config(FREE)
    return plant_params(cfg), AeroParams.from_dict(cfg["aero"])


def terminal_state(p, a, tilt_rad):
    """The model's own equilibrium flying north at pitch -tilt with the altitude held (v_down = 0): the body-x
    force balance gives v for a thrust, the body-z one the thrust for v; iterated to a fixed point."""
    m, g = p.mass_kg, p.g_m_s2
    q = quat_from_euler(0.0, -tilt_rad, 0.0)
    gx, _, gz = ned_to_body(q, 0.0, 0.0, m * g)
    thrust = m * g / math.cos(tilt_rad)
    for _ in range(60):
        wsum = 4.0 * math.sqrt(thrust / (4.0 * p.kt_n_s2))
        cx = ned_to_body(q, 1.0, 0.0, 0.0)[0]
        # gx = (lin + cD v + kd W) v cx: a quadratic in v
        aq, bq = a.drag_body_x_n_s2_m2 * cx, (p.drag_lin_n_s_m + a.rotor_drag_xy_kg_rad * wsum) * cx
        v = (-bq + math.sqrt(bq * bq + 4.0 * aq * gx)) / (2.0 * aq)
        bz = ned_to_body(q, v, 0.0, 0.0)[2]
        thrust = gz - (p.drag_lin_z_n_s_m + a.drag_body_z_n_s2_m2 * v + a.rotor_drag_z_kg_rad * wsum) * bz
    return v, math.sqrt(thrust / (4.0 * p.kt_n_s2))


def test_terminal_speed_at_constant_tilt_matches_the_model_and_is_a_few_m_s(mambo):
    p, a = mambo
    v, w = terminal_state(p, a, 0.3)
    assert 2.0 < v < 6.0  # a 63 g quadrotor at 17 deg: a few m/s (3.38 with the cited values)
    plant = Plant(p, 0.005, 2, aero=a)
    plant.reset(altitude_m=20.0, pitch_rad=-0.3, motor_w_rad_s=w)
    for _ in range(200 * 15):
        plant.step((w, w, w, w))
    vn, ve, vd = plant.state[3:6]
    assert vn == pytest.approx(v, rel=1e-6)
    assert abs(ve) < 1e-9 and abs(vd) < 1e-6
    assert plant.euler()[1] == pytest.approx(-0.3, abs=1e-9)  # four equal rotors: no drag moment
    # unaccelerated: the accelerometer reads gravity's reaction only, thrust and drag included
    q = plant.state[6:10]
    assert plant.specific_force_body() == pytest.approx(ned_to_body(q, 0.0, 0.0, -p.g_m_s2), abs=1e-6)


def test_without_aero_the_same_tilt_runs_away(mambo):
    p, _ = mambo
    w = math.sqrt(p.mass_kg * p.g_m_s2 / math.cos(0.3) / (4.0 * p.kt_n_s2))
    plant = Plant(p, 0.005, 2)
    plant.reset(altitude_m=20.0, pitch_rad=-0.3, motor_w_rad_s=w)
    for _ in range(200 * 15):
        plant.step((w, w, w, w))
    assert plant.state[3] > 15.0  # the linear term alone: tens of m/s (issue #10)


def test_drag_opposes_the_airspeed(mambo):
    p, a = mambo
    rng = np.random.default_rng(3)
    for _ in range(50):
        s = [0.0] * 17
        s[3:6] = rng.normal(0.0, 3.0, 3).tolist()
        s[6:10] = quat_from_euler(*rng.uniform(-0.6, 0.6, 3).tolist())
        s[13:17] = [1800.0] * 4
        wind = tuple(rng.normal(0.0, 2.0, 3).tolist())
        d_aero = derivative(p, s, s[13:17], aero=a, wind_ned_m_s=wind)
        d_none = derivative(p, s, s[13:17], aero=AeroParams(), wind_ned_m_s=wind)
        d_still = derivative(p, s, s[13:17], aero=AeroParams(), wind_ned_m_s=tuple(s[3:6]))  # no airspeed
        drag = [x - y for x, y in zip(d_aero[3:6], d_still[3:6], strict=True)]
        va = [v - w for v, w in zip(s[3:6], wind, strict=True)]
        assert sum(f * v for f, v in zip(drag, va, strict=True)) < 0.0  # dissipative
        assert sum(f * v for f, v in zip([x - y for x, y in zip(d_none[3:6], d_still[3:6], strict=True)],
                                         va, strict=True)) < 0.0
    # the linear model of the default path and the aero path with zero coefficients agree without wind
    s = [0.0] * 17
    s[3:6] = [1.0, -0.5, 0.3]
    s[6:10] = quat_from_euler(0.2, -0.1, 0.4)
    s[13:17] = [1500.0, 1600.0, 1700.0, 1800.0]
    assert derivative(p, s, s[13:17], aero=AeroParams()) == pytest.approx(derivative(p, s, s[13:17]), abs=1e-12)


def test_wind_moves_a_hovering_vehicle_downwind_deterministically(mambo):
    p, a = mambo

    def fly(seed):
        wind = Wind(WindConfig(True, (1.0, -0.5, 0.0), (0.2, 0.2, 0.0), 1.0), np.random.default_rng(seed), 0.005)
        plant = Plant(p, 0.005, 2, aero=a)
        w = p.hover_w_rad_s
        plant.reset(altitude_m=20.0, motor_w_rad_s=w)
        for _ in range(200 * 10):
            plant.step((w, w, w, w), wind_ned_m_s=wind.step())
        return list(plant.state)

    s1, s2, s3 = fly(7), fly(7), fly(8)
    assert s1 == s2 and s1 != s3
    assert s1[0] > 3.0 and s1[1] < -1.0  # carried along the mean wind (10 s at up to 1 m/s)
    assert abs(s1[1] / s1[0] + 0.5) < 0.3


def test_wind_gusts_have_the_configured_std_and_correlation():
    cfg = WindConfig(True, (0.5, 0.0, 0.0), (0.3, 0.1, 0.0), 0.5)
    wind = Wind(cfg, np.random.default_rng(1), 0.005)
    xs = np.array([wind.step() for _ in range(200_000)])
    assert xs[:, 0].mean() == pytest.approx(0.5, abs=0.03)
    assert xs[:, 0].std() == pytest.approx(0.3, rel=0.1)
    assert xs[:, 1].std() == pytest.approx(0.1, rel=0.1)
    assert np.all(xs[:, 2] == 0.0)
    g = xs[:, 0] - 0.5
    lag = 100  # 0.5 s = one time constant: correlation e^-1
    assert np.corrcoef(g[:-lag], g[lag:])[0, 1] == pytest.approx(math.exp(-1.0), abs=0.08)


def test_defaults_keep_the_original_plant_and_the_scenario_turns_aero_on():
    sim = Simulator(load_config("hover-short"))
    assert sim.plant.aero is None and sim.wind is None and sim.mocap is None
    sim = Simulator(load_config(FREE))
    assert sim.plant.aero is not None and not sim.plant.aero.is_zero and sim.wind is not None
    assert sim.mocap is not None


def test_aero_keys_are_validated():
    import sitl.disturbances  # noqa: F401 - registers the rules

    with pytest.raises(ConfigError, match="aero.rotor_drag_xy_kg_rad"):
        load_config(overrides=["aero.rotor_drag_xy_kg_rad=-1.0"])
    with pytest.raises(ConfigError, match="gust_time_constant_s"):
        load_config(overrides=["disturbance.wind.gust_time_constant_s=0"])
    with pytest.raises(ValueError, match="gust_std_m_s"):
        WindConfig.from_dict({"gust_std_m_s": [0.1, -0.1, 0.0]})
