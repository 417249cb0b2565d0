"""Navigation core (issue #10): the horizontal outer loop on a point mass with a first-order attitude."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from asmc_link.common.config import ConfigError, load_config
from asmc_link.onboard.control.position import (
    PositionController,
    PositionGains,
    PositionSetpoint,
    VelocitySetpoint,
)

G = 9.81
DT = 0.005


class PointMass:
    """Horizontal point mass at constant altitude: a = g (-tan(theta), tan(phi) / cos(theta)) rotated by yaw
    (the thrust holds the altitude), attitude following its reference with a first-order lag tau, optional
    linear drag and a constant external acceleration (a push or a wind)."""

    def __init__(self, tau_s=0.08, drag_1_s=0.0, push=(0.0, 0.0)):
        self.n = self.e = self.vn = self.ve = 0.0
        self.phi = self.theta = 0.0
        self.psi = 0.0
        self.tau = tau_s
        self.drag = drag_1_s
        self.push = push

    def step(self, ref, dt=DT):
        k = dt / self.tau
        self.phi += k * (ref.phi[0] - self.phi)
        self.theta += k * (ref.theta[0] - self.theta)
        self.psi = ref.psi[0]
        ax = -G * math.tan(self.theta)
        ay = G * math.tan(self.phi) / math.cos(self.theta)
        c, s = math.cos(self.psi), math.sin(self.psi)
        an = c * ax - s * ay - self.drag * self.vn + self.push[0]
        ae = s * ax + c * ay - self.drag * self.ve + self.push[1]
        self.vn += an * dt
        self.ve += ae * dt
        self.n += self.vn * dt
        self.e += self.ve * dt


def fly(ctl, plant, sp, seconds, log=None):
    for _ in range(int(round(seconds / DT))):
        ref = ctl.step(plant.n, plant.e, plant.vn, plant.ve, plant.psi, sp, DT)
        plant.step(ref)
        if log is not None:
            log.append((plant.n, plant.e, plant.vn, plant.ve, ref, ctl.last))
    return plant


@pytest.fixture
def gains():
    return PositionGains.from_config(load_config())


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_a_one_metre_step_settles_with_bounded_overshoot(gains, yaw):
    ctl = PositionController(gains)
    plant = PointMass()
    plant.psi = yaw
    ctl.reset(yaw)
    log = []
    sp = PositionSetpoint(1.0, 0.0, 0.5, yaw)
    fly(ctl, plant, sp, 10.0, log)
    ns = [r[0] for r in log]
    assert max(ns) < 1.10  # overshoot < 10 %
    t90 = next(i for i, n in enumerate(ns) if n > 0.9) * DT
    assert t90 < 4.0
    assert abs(plant.n - 1.0) < 0.01 and abs(plant.e) < 0.01
    assert max(abs(r[1]) for r in log) < 0.02  # the cross axis stays put whatever the heading
    ref = log[-1][4]
    assert ref.z == (0.5, 0.0, 0.0) and ref.psi[0] == pytest.approx(yaw)


@pytest.mark.parametrize("variant", [{}, {"max_accel_m_s2": 1.0}, {"max_tilt_rad": 0.08}])
def test_limits_speed_tilt_and_acceleration(gains, variant):
    gains = replace(gains, **variant)
    ctl = PositionController(gains)
    plant = PointMass()
    log = []
    fly(ctl, plant, PositionSetpoint(30.0, -20.0, 1.0, 0.0), 12.0, log)
    speeds = [math.hypot(r[2], r[3]) for r in log]
    assert max(speeds) <= gains.max_speed_m_s * 1.10  # the PI overshoots the limited setpoint a little
    assert max(math.hypot(r[5].vn_sp_m_s, r[5].ve_sp_m_s) for r in log) <= gains.max_speed_m_s + 1e-12
    assert max(abs(r[4].phi[0]) for r in log) <= gains.max_tilt_rad + 1e-12
    assert max(abs(r[4].theta[0]) for r in log) <= gains.max_tilt_rad + 1e-12
    amax = min(gains.max_accel_m_s2, G * math.tan(gains.max_tilt_rad))
    assert max(math.hypot(r[5].an_sp_m_s2, r[5].ae_sp_m_s2) for r in log) <= amax + 1e-9
    assert any(r[5].speed_limited for r in log)
    assert any(r[5].accel_limited for r in log) == bool(variant)


def test_no_windup_after_a_long_saturation(gains):
    """A push the tilt limit cannot beat for 5 s (the integrator would wind up), then released: the vehicle
    comes back without a large overshoot and the integrator stayed within the acceleration limit."""
    ctl = PositionController(gains)
    plant = PointMass(push=(6.0, 0.0))  # more than g tan(0.35) = 3.6 m/s^2
    log = []
    fly(ctl, plant, PositionSetpoint(0.0, 0.0, 0.5, 0.0), 5.0, log)
    amax = min(gains.max_accel_m_s2, G * math.tan(gains.max_tilt_rad))
    assert all(math.hypot(r[5].i_n_m_s2, r[5].i_e_m_s2) <= amax + 1e-9 for r in log)
    assert plant.n > 1.0  # it was blown away
    plant.push = (0.0, 0.0)
    plant.n, plant.vn = 1.0, 0.0  # released 1 m downwind, at rest
    log2 = []
    fly(ctl, plant, PositionSetpoint(0.0, 0.0, 0.5, 0.0), 10.0, log2)
    assert min(r[0] for r in log2) > -0.15  # a wound-up integral would throw it far past the setpoint
    assert abs(plant.n) < 0.01


def test_integral_removes_a_steady_push(gains):
    ctl = PositionController(gains)
    plant = PointMass(push=(0.5, -0.3), drag_1_s=0.3)
    fly(ctl, plant, PositionSetpoint(0.0, 0.0, 0.5, 0.0), 30.0)
    assert abs(plant.n) < 0.01 and abs(plant.e) < 0.01


def test_velocity_mode_tracks_and_yaw_slews(gains):
    ctl = PositionController(gains)
    plant = PointMass(drag_1_s=0.3)
    sp = VelocitySetpoint(0.4, -0.3, 0.8, 3.0)
    log = []
    for _ in range(int(8.0 / DT)):
        ref = ctl.step_velocity(plant.vn, plant.ve, plant.psi, sp, DT)
        plant.step(ref)
        log.append(ref)
    assert plant.vn == pytest.approx(0.4, abs=0.01) and plant.ve == pytest.approx(-0.3, abs=0.01)
    rates = [r.psi[1] for r in log]
    assert max(abs(x) for x in rates) <= gains.yaw_rate_max_rad_s + 1e-9
    assert log[-1].psi[0] == pytest.approx(3.0) and log[-1].z[0] == 0.8
    # yaw takes the short way round: from 3.0 to -3.0 is 0.28 rad, not 6 rad
    ctl.reset(3.0)
    ref = ctl.step_velocity(0.0, 0.0, 3.0, VelocitySetpoint(0.0, 0.0, 0.8, -3.0), DT)
    assert ref.psi[1] > 0.0


def test_position_gains_are_validated():
    import asmc_link.onboard.control.position  # noqa: F401 - registers the rules

    with pytest.raises(ConfigError, match="controller.position.max_tilt_rad"):
        load_config(overrides=["controller.position.max_tilt_rad=0.9"])  # above controller.limits.max_tilt_rad
    with pytest.raises(ValueError):
        PositionGains.from_dict({"max_speed_m_s": 0.0})


def test_acceleration_feedforward_tracks_an_accelerating_setpoint_with_less_lag(gains):
    """A setpoint accelerating at 0.25 m/s^2 (a mission leg's profile): with its acceleration as feedforward the
    position lags it less than with the velocity feedforward alone, and a zero feedforward changes nothing."""
    def lag(with_ff: bool) -> float:
        ctl, plant = PositionController(gains), PointMass()
        ctl.reset(0.0)
        worst = 0.0
        for k in range(int(2.0 / DT)):
            t = k * DT
            sp = PositionSetpoint(0.125 * t * t, 0.0, 1.0, 0.0, 0.25 * t, 0.0, 0.0, 0.25 if with_ff else 0.0, 0.0)
            plant.step(ctl.step(plant.n, plant.e, plant.vn, plant.ve, plant.psi, sp, DT))
            worst = max(worst, 0.125 * t * t - plant.n)
        return worst

    assert lag(True) < 0.5 * lag(False), (lag(True), lag(False))
    a, b = PositionController(gains), PositionController(gains)
    a.reset(0.0)
    b.reset(0.0)
    ra = a.step(0.1, 0.0, 0.0, 0.0, 0.0, PositionSetpoint(0.0, 0.0, 1.0, 0.0), DT)
    rb = b.step(0.1, 0.0, 0.0, 0.0, 0.0, PositionSetpoint(0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0), DT)
    assert ra == rb
