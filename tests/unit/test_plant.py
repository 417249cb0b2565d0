"""The rigid-body plant (sitl.plant) and its disturbance inputs (sitl.disturbances), on the paper profile."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
import yaml

from asmc_link.common.geometry import euler_from_quat, quat_from_euler
from asmc_link.common.vehicle import VehicleParams
from sitl.disturbances import Disturbance, DisturbanceConfig
from sitl.plant import Plant, derivative

DEFAULTS = yaml.safe_load((Path(__file__).parents[2] / "asmc_link" / "data" / "defaults.yaml").read_text())
PAPER = VehicleParams.from_dict("paper", DEFAULTS["vehicle"]["profiles"]["paper"])
MAMBO = VehicleParams.from_dict("mambo", DEFAULTS["vehicle"]["profiles"]["mambo"])
G = PAPER.g_m_s2
DT = 0.005
NO_DRAG = replace(PAPER, drag_lin_n_s_m=0.0, drag_lin_z_n_s_m=0.0)


def hover_state(params: VehicleParams = PAPER, altitude_m: float = 10.0,
                w: float | None = None) -> list[float]:
    s = [0.0] * 17
    s[2] = -altitude_m
    s[6] = 1.0
    s[13:17] = [params.hover_w_rad_s if w is None else w] * 4
    return s


# ---- equilibrium, free fall, torques -----------------------------------------------------------------------

def test_hover_equilibrium_holds_for_two_seconds():
    plant = Plant(PAPER, DT, 2)
    w = PAPER.hover_w_rad_s
    plant.reset(altitude_m=1.0, motor_w_rad_s=w)
    for _ in range(400):
        plant.step((w, w, w, w))
        assert abs(plant.altitude_m - 1.0) < 1e-9
    assert max(abs(v) for v in plant.state[3:6] + plant.state[10:13]) < 1e-9
    assert all(abs(a) < 1e-12 for a in plant.euler())
    assert not plant.on_ground
    fx, fy, fz = plant.specific_force_body()  # thrust carries the weight: the accelerometer reads -g
    assert abs(fx) < 1e-12 and abs(fy) < 1e-12 and fz == pytest.approx(-G, rel=1e-9)


def test_free_fall_drops_half_g_t_squared():
    plant = Plant(NO_DRAG, DT, 2)
    plant.reset(altitude_m=10.0)
    for _ in range(200):  # 1 s
        plant.step((0.0, 0.0, 0.0, 0.0))
        assert not plant.on_ground
    assert 10.0 - plant.altitude_m == pytest.approx(0.5 * G * 1.0**2, rel=1e-6)
    assert plant.state[5] == pytest.approx(G * 1.0, rel=1e-6)
    assert all(abs(f) < 1e-9 for f in plant.specific_force_body())  # weightless


@pytest.mark.parametrize("axis, inertia", [(0, PAPER.ixx_kg_m2), (1, PAPER.iyy_kg_m2), (2, PAPER.izz_kg_m2)])
def test_known_body_torque_gives_known_angular_acceleration(axis, inertia):
    plant = Plant(PAPER, DT, 2)
    w = PAPER.hover_w_rad_s
    plant.reset(altitude_m=5.0, motor_w_rad_s=w)
    torque = [0.0, 0.0, 0.0]
    torque[axis] = 2.0e-6
    plant.step((w, w, w, w), (0.0, 0.0, 0.0), tuple(torque))
    rates = plant.state[10:13]
    assert rates[axis] / DT == pytest.approx(2.0e-6 / inertia, rel=1e-4)  # friction kfa rate^2 is ~1e-8 of it
    assert all(abs(r) < 1e-12 for i, r in enumerate(rates) if i != axis)


def test_euler_equation_and_friction_terms():
    s = hover_state(PAPER)
    s[10:13] = [0.7, -1.1, 0.4]
    d = derivative(PAPER, s, s[13:17])
    ix, iy, iz = PAPER.ixx_kg_m2, PAPER.iyy_kg_m2, PAPER.izz_kg_m2
    p, q, r = s[10:13]
    assert d[10] == pytest.approx((iy - iz) / ix * q * r - PAPER.kfa_x / ix * p * abs(p), rel=1e-12)
    assert d[11] == pytest.approx((iz - ix) / iy * r * p - PAPER.kfa_y / iy * q * abs(q), rel=1e-12)
    assert d[12] == pytest.approx((ix - iy) / iz * p * q - PAPER.kfa_z / iz * r * abs(r), rel=1e-12)


def test_friction_always_opposes_the_rate():
    for rate in (2.0, -2.0):
        s = hover_state(PAPER)
        s[10] = rate
        assert derivative(PAPER, s, s[13:17])[10] * rate < 0.0


def test_linear_drag_in_body_frame():
    s = hover_state(NO_DRAG)
    s[3], s[5] = 1.0, 0.5  # north 1 m/s, down 0.5 m/s, level
    p = PAPER
    d = derivative(p, s, s[13:17])
    assert d[3] == pytest.approx(-p.drag_lin_n_s_m / p.mass_kg * 1.0, rel=1e-9)
    assert d[5] == pytest.approx(-p.drag_lin_z_n_s_m / p.mass_kg * 0.5, rel=1e-6)


# ---- rotors and motors -------------------------------------------------------------------------------------

@pytest.mark.parametrize("motors, axis", [((0, 1), 10), ((1, 2), 11), ((0, 2), 12)])
def test_rotor_mixing_signs(motors, axis):
    """More on motors 1,2 -> +roll; 2,3 -> +pitch; 1,3 -> +yaw (vehicle.py layout), and nothing else."""
    s = hover_state(PAPER)
    for i in motors:
        s[13 + i] *= 1.05
    d = derivative(PAPER, s, s[13:17])
    assert d[axis] > 0.0
    for other in {10, 11, 12} - {axis}:
        assert abs(d[other]) < 1e-9 * abs(d[axis])


def test_rotor_torque_magnitudes_follow_eq4():
    s = hover_state(PAPER)
    s[13:17] = [1900.0, 1850.0, 1700.0, 1750.0]
    d = derivative(PAPER, s, s[13:17])
    w1, w2, w3, w4 = s[13:17]
    p = PAPER
    lkt = p.arm_m * p.kt_n_s2
    assert d[10] == pytest.approx(lkt * (w1**2 + w2**2 - w3**2 - w4**2) / p.ixx_kg_m2, rel=1e-12)
    assert d[11] == pytest.approx(lkt * (-w1**2 + w2**2 + w3**2 - w4**2) / p.iyy_kg_m2, rel=1e-12)
    assert d[12] == pytest.approx(p.yaw_arm_m * p.kd_n_m_s2 * (w1**2 - w2**2 + w3**2 - w4**2) / p.izz_kg_m2,
                                  rel=1e-12)
    assert d[5] == pytest.approx(G - p.kt_n_s2 * sum(w * w for w in s[13:17]) / p.mass_kg, rel=1e-12)


def test_gyroscopic_term_has_the_sign_of_eq5():
    """phi'' gets -Jr/Ix theta' Wbar, theta'' gets +Jr/Iy phi' Wbar."""
    p = replace(PAPER, kfa_x=0.0, kfa_y=0.0, kfa_z=0.0)
    s = hover_state(p)
    s[13:17] = [1900.0, 1700.0, 1900.0, 1700.0]  # Wbar = 400, no roll/pitch torque
    wbar = 400.0
    s[11] = 0.8  # pitch rate only
    d = derivative(p, s, s[13:17])
    assert d[10] == pytest.approx(-p.jr_kg_m2 / p.ixx_kg_m2 * 0.8 * wbar, rel=1e-12)
    s[11], s[10] = 0.0, 0.8  # roll rate only
    d = derivative(p, s, s[13:17])
    assert d[11] == pytest.approx(p.jr_kg_m2 / p.iyy_kg_m2 * 0.8 * wbar, rel=1e-12)


def test_motor_lag_reaches_63_percent_at_tau():
    for dt, substeps in ((DT, 2), (0.001, 1)):
        plant = Plant(PAPER, dt, substeps)
        plant.reset(altitude_m=100.0)
        n = round(PAPER.motor_tau_s / dt)
        for _ in range(n):
            plant.step((1000.0, 1000.0, 1000.0, 1000.0))
        assert plant.state[13] == pytest.approx(1000.0 * (1.0 - math.exp(-1.0)), rel=1e-9)


def test_motor_command_clipping_and_stop():
    plant = Plant(MAMBO, DT, 2)
    plant.reset(altitude_m=50.0, motor_w_rad_s=1000.0)
    for _ in range(400):
        plant.step((100.0, 5000.0, 0.0, 1500.0))
    w = plant.state[13:17]
    assert w[0] == pytest.approx(MAMBO.w_min_rad_s, rel=1e-6)  # below w_min while armed -> w_min
    assert w[1] == pytest.approx(MAMBO.w_max_rad_s, rel=1e-6)
    assert w[2] == pytest.approx(0.0, abs=1e-3)  # exactly 0 = stopped
    assert w[3] == pytest.approx(1500.0, rel=1e-6)


# ---- integrator --------------------------------------------------------------------------------------------

def _tumble(substeps: int) -> list[float]:
    p = replace(NO_DRAG, kfa_x=0.0, kfa_y=0.0, kfa_z=0.0)  # smooth right-hand side
    plant = Plant(p, 0.02, substeps)
    cmd = (1900.0, 1700.0, 1900.0, 1700.0)  # constant yaw torque and gyroscopic coupling
    plant.reset(altitude_m=1000.0, roll_rad=0.3, pitch_rad=-0.2, yaw_rad=1.0)
    plant.state[13:17] = cmd
    plant.state[3:6] = [1.0, -0.5, 0.2]
    plant.state[10:13] = [3.0, -2.0, 1.0]
    for _ in range(50):  # 1 s
        plant.step(cmd)
    return plant.state


def test_rk4_error_shrinks_sixteen_fold_when_the_step_halves():
    ref = _tumble(64)
    errs = [max(abs(a - b) for a, b in zip(_tumble(n)[:13], ref[:13], strict=True)) for n in (1, 2)]
    assert errs[1] < 1e-5
    assert errs[0] / errs[1] > 8.0, errs


def test_quaternion_stays_normalised_and_euler_round_trips():
    s = _tumble(1)
    assert math.fsum(c * c for c in s[6:10]) == pytest.approx(1.0, abs=1e-14)
    angles = (0.3, -0.4, 2.5)
    assert euler_from_quat(*quat_from_euler(*angles)) == pytest.approx(angles, abs=1e-12)
    plant = Plant(PAPER, DT)
    plant.reset(altitude_m=1.0, roll_rad=0.1, pitch_rad=0.2, yaw_rad=-0.3)
    assert plant.euler() == pytest.approx((0.1, 0.2, -0.3), abs=1e-12)


# ---- ground ------------------------------------------------------------------------------------------------

def test_ground_holds_a_dropped_vehicle():
    plant = Plant(PAPER, DT, 2)
    plant.reset(altitude_m=0.2)
    for _ in range(200):
        plant.step((0.0, 0.0, 0.0, 0.0))
        assert plant.altitude_m >= 0.0
    assert plant.altitude_m == 0.0
    assert plant.on_ground
    # drag slows the fall a little; detection at the end of a 2.5 ms substep adds up to g h
    assert plant.touchdown_speed_m_s == pytest.approx(math.sqrt(2.0 * G * 0.2), rel=0.03)
    assert plant.state[3:6] == [0.0, 0.0, 0.0] and plant.state[10:13] == [0.0, 0.0, 0.0]
    fx, fy, fz = plant.specific_force_body()
    assert abs(fx) < 1e-12 and abs(fy) < 1e-12 and fz == pytest.approx(-G, rel=1e-12)


def test_resting_vehicle_stays_until_thrust_beats_weight():
    plant = Plant(PAPER, DT, 2)
    plant.reset()
    w = PAPER.hover_w_rad_s
    for _ in range(100):  # below hover thrust, with a torque and a sideways push: it stays put
        plant.step((0.95 * w,) * 4, (0.05, 0.0, 0.0), (1e-5, 0.0, 0.0))
        assert plant.on_ground and plant.altitude_m == 0.0 and plant.state[0] == 0.0
    assert plant.state[10:13] == [0.0, 0.0, 0.0]
    assert plant.specific_force_body() == pytest.approx((0.0, 0.0, -G), abs=1e-12)
    for _ in range(100):  # above hover: lifts off
        plant.step((1.1 * w,) * 4)
    assert not plant.on_ground and plant.altitude_m > 0.01


def test_downward_push_keeps_it_on_the_ground():
    plant = Plant(PAPER, DT, 2)
    w = PAPER.hover_w_rad_s
    plant.reset(motor_w_rad_s=1.05 * w)
    thrust = 4.0 * PAPER.kt_n_s2 * (1.05 * w) ** 2
    push_down = thrust - PAPER.mass_kg * G + 0.01
    for _ in range(50):
        plant.step((1.05 * w,) * 4, (0.0, 0.0, push_down))
        assert plant.on_ground and plant.altitude_m == 0.0


# ---- disturbances ------------------------------------------------------------------------------------------

def _disturbance_cfg(**channels) -> DisturbanceConfig:
    d = {"channels": {c: {"amplitude": 0.0, "omega_rad_s": 1.0, "phase_rad": 0.0}
                      for c in ("z", "phi", "theta", "psi")}, "events": []}
    d["channels"].update(channels)
    return DisturbanceConfig.from_dict(d)


def test_channel_disturbances_are_channel_accelerations_on_the_plant():
    plant_params = PAPER.scaled(inertia_scale=1.5)
    cfg = _disturbance_cfg(z={"amplitude": 0.7, "omega_rad_s": 1.0, "phase_rad": 0.0},
                           phi={"amplitude": 0.7, "omega_rad_s": 0.5, "phase_rad": 0.0},
                           psi={"amplitude": 0.2, "omega_rad_s": 0.5, "phase_rad": 1.0})
    dist = Disturbance(cfg, plant_params)
    t = 2.0
    force, torque = dist.at(t)
    assert force == pytest.approx((0.0, 0.0, -plant_params.mass_kg * 0.7 * math.sin(t)))
    assert torque == pytest.approx((plant_params.ixx_kg_m2 * 0.7 * math.sin(0.5 * t), 0.0,
                                    plant_params.izz_kg_m2 * 0.2 * math.sin(0.5 * t + 1.0)))
    # in the plant, the disturbance really is the added angular / up acceleration
    w = plant_params.hover_w_rad_s
    s = hover_state(plant_params)
    d = derivative(plant_params, s, s[13:17], force, torque)
    assert d[10] == pytest.approx(0.7 * math.sin(0.5 * t), rel=1e-9)
    assert -d[5] == pytest.approx(0.7 * math.sin(t), rel=1e-9)
    assert w > 0


def test_events_act_on_their_window_only():
    d = {"channels": {}, "events": [
        {"t_s": 1.0, "duration_s": 0.5, "force_up_n": -0.2},
        {"t_s": 1.2, "duration_s": 1.0, "force_ned_n": [0.1, 0.0, 0.0], "torque_body_n_m": [0.0, 1e-5, 0.0]}]}
    dist = Disturbance(DisturbanceConfig.from_dict(d), PAPER)
    assert dist.at(0.99) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert dist.at(1.0) == ((0.0, 0.0, 0.2), (0.0, 0.0, 0.0))
    assert dist.at(1.3) == ((0.1, 0.0, 0.2), (0.0, 1e-5, 0.0))
    assert dist.at(1.5) == ((0.1, 0.0, 0.0), (0.0, 1e-5, 0.0))
    assert dist.at(2.2) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_defaults_disturbance_section_loads_and_is_zero():
    dist = Disturbance(DisturbanceConfig.from_dict(DEFAULTS["disturbance"]), PAPER)
    assert dist.at(3.0) == ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@pytest.mark.parametrize("event, key", [
    ({"duration_s": 1.0}, "t_s"),
    ({"t_s": 1.0, "duration_s": -1.0}, "duration_s"),
    ({"t_s": 1.0, "duration_s": 1.0, "force_ned_n": [1.0, 2.0]}, "force_ned_n"),
    ({"t_s": 1.0, "duration_s": 1.0, "torque_body_n_m": "x"}, "torque_body_n_m"),
    ({"t_s": "soon", "duration_s": 1.0}, "t_s"),
    ({"t_s": 1.0, "duration_s": 1.0, "force_up": 1.0}, "force_up"),
    ({"t_s": 1.0, "duration_s": 1.0, "force_up_n": True}, "force_up_n"),
])
def test_bad_events_are_rejected_naming_the_key(event, key):
    with pytest.raises(ValueError, match=rf"events\[0\]\.{key}"):
        DisturbanceConfig.from_dict({"channels": {}, "events": [event]})
