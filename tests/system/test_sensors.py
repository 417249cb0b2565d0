"""Sensor models (sitl.sensors): noise levels, bias random walk, sonar validity and outliers, barometer,
optical flow, determinism; the flow through the simulator's datagram to the controller's SensorStep.
Paper profile, defaults.yaml sensor values."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from asmc_link.common.geometry import ned_to_body
from asmc_link.common.vehicle import VehicleParams
from sitl.plant import Plant
from sitl.sensors import (
    Baro,
    BaroConfig,
    Flow,
    FlowConfig,
    Imu,
    ImuConfig,
    Mag,
    MagConfig,
    Sonar,
    SonarConfig,
    altitude_to_pressure_pa,
    pressure_to_altitude_m,
)

DEFAULTS = yaml.safe_load((Path(__file__).parents[2] / "asmc_link" / "data" / "defaults.yaml").read_text())
PAPER = VehicleParams.from_dict("paper", DEFAULTS["vehicle"]["profiles"]["paper"])
S = DEFAULTS["sensors"]
IMU = ImuConfig.from_dict(S["imu"])
MAG = MagConfig.from_dict(S["mag"])
SONAR = SonarConfig.from_dict(S["sonar"])
BARO = BaroConfig.from_dict(S["baro"])
FLOW = FlowConfig.from_dict(S["flow"])
RATE = DEFAULTS["run"]["control_rate_hz"]
G = PAPER.g_m_s2


def plant_at(altitude_m: float = 0.0, roll_rad: float = 0.0, pitch_rad: float = 0.0, yaw_rad: float = 0.0,
             rates=(0.0, 0.0, 0.0)) -> Plant:
    plant = Plant(PAPER, 1.0 / RATE, 2)
    plant.reset(altitude_m=altitude_m, roll_rad=roll_rad, pitch_rad=pitch_rad, yaw_rad=yaw_rad)
    plant.state[10:13] = list(rates)
    return plant


def test_configs_take_the_yaml_keys_exactly():
    assert MAG.field_ned_gauss == (0.21, 0.0, 0.43)
    assert SONAR.max_range_m == 4.0 and BARO.ground_pressure_pa == 101325.0
    with pytest.raises(ValueError, match="unknown key"):
        ImuConfig.from_dict({**S["imu"], "gyro_noise": 1.0})
    with pytest.raises(ValueError, match="missing key noise_pa"):
        BaroConfig.from_dict({k: v for k, v in S["baro"].items() if k != "noise_pa"})


def test_imu_white_noise_matches_density_times_sqrt_rate():
    cfg = replace(IMU, gyro_bias_rw_rad_s2_rthz=0.0, accel_bias_rw_m_s3_rthz=0.0)
    imu = Imu(cfg, np.random.default_rng(7), RATE)
    plant = plant_at(rates=(0.1, -0.2, 0.3))
    x = np.array([imu.sample(plant) for _ in range(20000)])
    std = x.std(axis=0)
    for i in range(3):
        assert std[i] == pytest.approx(cfg.accel_noise_density_m_s2_rthz * math.sqrt(RATE), rel=0.05)
        assert std[3 + i] == pytest.approx(cfg.gyro_noise_density_rad_s_rthz * math.sqrt(RATE), rel=0.05)
    # the mean is truth + the (constant) bias: resting specific force (0, 0, -g), body rates
    truth = np.array([0.0, 0.0, -G, 0.1, -0.2, 0.3])
    bias = np.array(imu.accel_bias_m_s2 + imu.gyro_bias_rad_s)
    se = std / math.sqrt(len(x))
    assert np.all(np.abs(x.mean(axis=0) - truth - bias) < 5.0 * se)


def test_imu_bias_random_walk_variance_grows_linearly():
    cfg = replace(IMU, gyro_noise_density_rad_s_rthz=0.0, accel_noise_density_m_s2_rthz=0.0,
                  gyro_bias_init_rad_s=0.0, accel_bias_init_m_s2=0.0)
    plant = plant_at()
    n_runs, n_samples = 500, 256
    runs = np.empty((n_runs, n_samples, 6))
    for j in range(n_runs):
        imu = Imu(cfg, np.random.default_rng(1000 + j), RATE)
        runs[j] = [imu.sample(plant) for _ in range(n_samples)]
    bias = runs - np.array([0.0, 0.0, -G, 0.0, 0.0, 0.0])
    per_sample = np.array([cfg.accel_bias_rw_m_s3_rthz] * 3 + [cfg.gyro_bias_rw_rad_s2_rthz] * 3) ** 2 / RATE
    for k in (16, 64, 256):
        var = bias[:, k - 1, :].var(axis=0)
        assert np.all(np.abs(var / (k * per_sample) - 1.0) < 0.2), (k, var / (k * per_sample))


def test_imu_initial_bias_spread_matches_config():
    b = np.array([Imu(IMU, np.random.default_rng(j), RATE).accel_bias_m_s2 for j in range(2000)])
    assert b.std() == pytest.approx(IMU.accel_bias_init_m_s2, rel=0.05)


def test_mag_rotates_the_field_into_the_body():
    mag = Mag(replace(MAG, noise_gauss=0.0), np.random.default_rng(1))
    assert mag.sample(plant_at(1.0)) == pytest.approx((0.21, 0.0, 0.43), abs=1e-12)
    # nose east: body x sees the east component (0), body y (right = south) sees -north
    assert mag.sample(plant_at(1.0, yaw_rad=math.pi / 2)) == pytest.approx((0.0, -0.21, 0.43), abs=1e-12)
    noisy = Mag(MAG, np.random.default_rng(2))
    x = np.array([noisy.sample(plant_at(1.0)) for _ in range(5000)])
    assert x.std(axis=0) == pytest.approx([MAG.noise_gauss] * 3, rel=0.05)


def test_sonar_range_along_the_tilted_body_axis():
    sonar = Sonar(replace(SONAR, noise_m=0.0, outlier_prob=0.0), np.random.default_rng(1))
    assert sonar.sample(plant_at(1.0)) == (pytest.approx(1.0, abs=1e-12), True)
    d, valid = sonar.sample(plant_at(1.0, roll_rad=0.3, pitch_rad=-0.4))
    assert valid and d == pytest.approx(1.0 / (math.cos(0.3) * math.cos(0.4)), rel=1e-12)
    cfg = replace(SONAR, noise_m=0.0, outlier_prob=0.0, mount_offset_m=0.1)
    offset = Sonar(cfg, np.random.default_rng(1))
    assert offset.sample(plant_at(0.0)) == (pytest.approx(0.1, abs=1e-12), True)


def test_sonar_invalid_out_of_range_or_tilted():
    sonar = Sonar(replace(SONAR, outlier_prob=0.0), np.random.default_rng(3))
    for plant in (plant_at(0.0), plant_at(0.04), plant_at(4.2), plant_at(1.0, roll_rad=math.radians(61.0)),
                  plant_at(3.0, pitch_rad=0.9)):  # 3 / cos(0.9) = 4.8 m > max
        for _ in range(50):
            d, valid = sonar.sample(plant)
            assert not valid
            assert SONAR.min_range_m <= d <= SONAR.max_range_m
    assert all(sonar.sample(plant_at(1.0, roll_rad=math.radians(59.0)))[1] for _ in range(50))


def test_sonar_outlier_rate_matches_config():
    sonar = Sonar(SONAR, np.random.default_rng(11))
    plant = plant_at(1.0)
    n = 20000
    samples = [sonar.sample(plant) for _ in range(n)]
    assert all(valid for _, valid in samples)
    far = sum(abs(d - 1.0) > 6.0 * SONAR.noise_m for d, _ in samples)
    # an outlier is uniform on [min, max]; a fraction 12 sigma / span of them lands near the truth
    span = SONAR.max_range_m - SONAR.min_range_m
    expected = n * SONAR.outlier_prob * (1.0 - 12.0 * SONAR.noise_m / span)
    assert far == pytest.approx(expected, rel=0.2)
    inliers = np.array([d for d, _ in samples if abs(d - 1.0) <= 6.0 * SONAR.noise_m])
    assert inliers.std() == pytest.approx(SONAR.noise_m, rel=0.05)


def test_pressure_altitude_round_trips():
    for p0 in (101325.0, 95000.0):
        for h in (-20.0, 0.0, 0.5, 1.0, 100.0, 2500.0):
            assert pressure_to_altitude_m(altitude_to_pressure_pa(h, p0), p0) == pytest.approx(h, abs=1e-9)
    assert altitude_to_pressure_pa(0.0) == 101325.0
    assert altitude_to_pressure_pa(1000.0) == pytest.approx(89874.6, rel=1e-5)  # standard atmosphere table


def test_baro_pressure_temperature_and_altitude():
    exact = Baro(replace(BARO, noise_pa=0.0, bias_init_pa=0.0), np.random.default_rng(1))
    p, temp, alt = exact.sample(plant_at(1.0))
    assert p == pytest.approx(altitude_to_pressure_pa(1.0, BARO.ground_pressure_pa), rel=1e-15)
    assert temp == pytest.approx(15.0 - 0.0065, abs=1e-12)
    assert alt == pytest.approx(1.0, abs=1e-9)
    noisy = Baro(BARO, np.random.default_rng(5))
    x = np.array([noisy.sample(plant_at(1.0)) for _ in range(20000)])
    assert x[:, 0].std() == pytest.approx(BARO.noise_pa, rel=0.05)
    assert x[:, 0].mean() - p == pytest.approx(noisy.bias_pa, abs=5.0 * BARO.noise_pa / math.sqrt(len(x)))
    # near the ground dh/dp = 1 / (5.25588 * 2.25577e-5 * p0): about 8.3 cm per Pa
    m_per_pa = 1.0 / (5.25588 * 2.25577e-5 * BARO.ground_pressure_pa)
    assert x[:, 2].std() == pytest.approx(BARO.noise_pa * m_per_pa, rel=0.05)


def _sequences(seed: int) -> list:
    rng = np.random.default_rng(seed)  # one generator shared by all four, in a fixed call order
    imu, mag, sonar, baro = Imu(IMU, rng, RATE), Mag(MAG, rng), Sonar(SONAR, rng), Baro(BARO, rng)
    plant = plant_at(1.0, roll_rad=0.1)
    out = []
    for _ in range(5000):  # past the 4096-sample block refill
        out.append((imu.sample(plant), mag.sample(plant), sonar.sample(plant), baro.sample(plant)))
    return out


def test_same_seed_same_samples_different_seed_different():
    a, b, c = _sequences(42), _sequences(42), _sequences(43)
    assert a == b
    assert all(x[0] != y[0] and x[1] != y[1] and x[3] != y[3] for x, y in zip(a, c, strict=True))


# ------------------------------------------------------------------------------------------------ optical flow
def moving(altitude_m=1.0, roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0, vel=(3.0, -2.0, 0.5), rates=(0.0, 0.0, 0.0)):
    plant = plant_at(altitude_m, roll_rad, pitch_rad, yaw_rad, rates)
    plant.state[3:6] = list(vel)
    return plant


def test_flow_config_takes_the_yaml_keys_exactly():
    assert FLOW.rate_hz == 50.0 and FLOW.min_altitude_m == 0.1 and FLOW.quality == 255
    assert isinstance(FLOW.quality, int)
    with pytest.raises(ValueError, match="missing key quality"):
        FlowConfig.from_dict({k: v for k, v in S["flow"].items() if k != "quality"})
    with pytest.raises(ValueError, match="unknown key"):
        FlowConfig.from_dict({**S["flow"], "fov_deg": 40.0})
    with pytest.raises(ValueError, match="quality"):
        FlowConfig.from_dict({**S["flow"], "quality": 0})
    with pytest.raises(ValueError, match="min_altitude_m"):
        FlowConfig.from_dict({**S["flow"], "min_altitude_m": 5.0})


def test_flow_is_the_body_frame_horizontal_velocity_rate_compensated():
    flow = Flow(replace(FLOW, noise_m_s=0.0), np.random.default_rng(1))
    vx, vy, d, q = flow.sample(moving(1.0))
    assert (vx, vy) == (pytest.approx(3.0, abs=1e-12), pytest.approx(-2.0, abs=1e-12))
    assert d == pytest.approx(1.0) and q == FLOW.quality
    # nose east: body x sees the east component, body y (right = south) sees -north
    vx, vy, _, _ = flow.sample(moving(1.0, yaw_rad=math.pi / 2))
    assert (vx, vy) == (pytest.approx(-2.0, abs=1e-12), pytest.approx(-3.0, abs=1e-12))
    # tilted: R^T v, the vertical velocity shows too; the body rates do not (angular-rate compensated)
    plant = moving(1.0, roll_rad=0.4, pitch_rad=-0.3, yaw_rad=0.7, rates=(2.0, -1.5, 0.5))
    vb = ned_to_body(plant.state[6:10], *plant.state[3:6])
    vx, vy, d, q = flow.sample(plant)
    assert (vx, vy) == (pytest.approx(vb[0], abs=1e-12), pytest.approx(vb[1], abs=1e-12))
    assert d == pytest.approx(1.0 / (math.cos(0.4) * math.cos(0.3))) and q > 0


def test_flow_noise_std_matches_config():
    flow = Flow(FLOW, np.random.default_rng(4))
    plant = moving(1.0, roll_rad=0.2)
    vb = ned_to_body(plant.state[6:10], *plant.state[3:6])
    x = np.array([flow.sample(plant)[:2] for _ in range(20000)])
    assert x.std(axis=0) == pytest.approx([FLOW.noise_m_s] * 2, rel=0.05)
    assert np.all(np.abs(x.mean(axis=0) - vb[:2]) < 5.0 * FLOW.noise_m_s / math.sqrt(len(x)))


def test_flow_invalid_too_low_too_high_or_tilted():
    flow = Flow(FLOW, np.random.default_rng(3))
    lo, hi = FLOW.min_altitude_m, FLOW.max_altitude_m
    for plant in (plant_at(0.0), moving(0.9 * lo), moving(hi + 0.1), moving(1.0, roll_rad=math.radians(61.0)),
                  moving(1.0, roll_rad=0.8, pitch_rad=0.8)):  # cos 0.8 cos 0.8 = 0.49: 60.6 deg of tilt
        for _ in range(20):
            vx, vy, _, q = flow.sample(plant)
            assert q == 0 and vx == 0.0 and vy == 0.0
    assert flow.sample(moving(1.0, roll_rad=0.8))[2] > 0.0  # 46 deg: the ground distance is known ...
    assert flow.sample(moving(1.0, roll_rad=math.radians(61.0)))[2] == -1.0  # ... beyond 60 deg it is not
    for plant in (moving(1.1 * lo), moving(0.99 * hi), moving(1.0, roll_rad=math.radians(59.0))):
        assert all(flow.sample(plant)[3] == FLOW.quality for _ in range(20))


def test_flow_draws_do_not_depend_on_validity():
    a, b = Flow(FLOW, np.random.default_rng(9)), Flow(FLOW, np.random.default_rng(9))
    for _ in range(10):
        a.sample(plant_at(0.0))  # invalid
        b.sample(moving(1.0))
    assert a.sample(moving(1.0)) == b.sample(moving(1.0))


def _sim_cfg(**run):
    from asmc_link.common.config import load_config

    cfg = load_config("hover-short")
    cfg["run"].update(run)
    return cfg


def test_simulator_flow_has_its_own_seed_child_and_rate():
    from sitl.sim import Simulator

    cfg = _sim_cfg(seed=11)
    sim = Simulator(cfg)
    # the first four children are those of spawn(4): the other sensors' sequences did not change
    seeds = np.random.SeedSequence(11).spawn(4)
    imu = Imu(ImuConfig.from_dict(cfg["sensors"]["imu"]), np.random.default_rng(seeds[0]), sim.rate_hz)
    baro = Baro(BaroConfig.from_dict(cfg["sensors"]["baro"]), np.random.default_rng(seeds[3]))
    flow_ref = Flow(FlowConfig.from_dict(cfg["sensors"]["flow"]), np.random.default_rng(
        np.random.SeedSequence(11).spawn(5)[4]))
    samples = []
    for _ in range(12):
        s = sim.sample()
        assert s.imu == imu.sample(sim.plant)
        if s.baro is not None:
            assert s.baro == baro.sample(sim.plant)
        if s.flow is not None:
            assert s.flow == flow_ref.sample(sim.plant)
        samples.append(s)
        sim.step((0.0, 0.0, 0.0, 0.0), False)
    every = int(round(sim.rate_hz / cfg["sensors"]["flow"]["rate_hz"]))
    assert [s.flow is not None for s in samples] == [k % every == 0 for k in range(12)]
    assert samples[0].flow[3] == 0  # landed: invalid
    bad = _sim_cfg()
    bad["sensors"]["flow"]["rate_hz"] = 60.0
    with pytest.raises(ValueError, match="sensors.flow.rate_hz"):
        Simulator(bad)


def test_flow_reaches_the_controller_as_optical_flow_before_hil_sensor():
    import socket

    from asmc_link.common.mavio import mavlink, new_mav
    from asmc_link.onboard.hil_link import HilLink
    from sitl.sim import SensorSample, Simulator

    sim = Simulator(_sim_cfg())
    mav = new_mav(1, mavlink.MAV_COMP_ID_IMU)
    s = sim.sample()._replace(flow=(1.25, -0.5, 0.8, 255))
    data = sim.encode(mav, s)
    parser = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    types = [m.get_type() for m in parser.parse_buffer(data)]
    assert types.index("OPTICAL_FLOW") < types.index("HIL_SENSOR") == len(types) - 1
    link = HilLink("127.0.0.1", 0, 1, lockstep=True)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        tx.sendto(data, ("127.0.0.1", link.port))
        step = link.receive(2.0)
        assert step is not None and step.time_usec == s.time_usec
        assert step.flow == (pytest.approx(1.25), pytest.approx(-0.5), 255)
        # the next step without a flow sample has none
        s2 = SensorSample(s.time_usec + sim.step_us, s.imu, s.mag, None, None, False)
        tx.sendto(sim.encode(mav, s2), ("127.0.0.1", link.port))
        step = link.receive(2.0)
        assert step is not None and step.flow is None
    finally:
        tx.close()
        link.close()
