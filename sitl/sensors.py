"""Sensor models of the simulated Mambo: IMU, magnetometer, downward sonar, barometer, optical flow.

Each sensor reads the plant's truth (`sitl.plant.Plant`) and adds its errors. Randomness comes only from the
numpy Generator handed in; standard normals and uniforms are drawn from it in blocks and consumed in order
(a scalar draw from a Generator costs about 1 us), so a seed gives the same samples every run.
Frozen configs take the YAML keys of `sensors.<name>` exactly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from asmc_link.common.geometry import ned_to_body
from sitl.plant import Plant

BLOCK = 4096
P0_STD_PA = 101325.0  # standard sea-level pressure
_BARO_K = 2.25577e-5  # 1/m, standard atmosphere p = p0 (1 - k h)^n
_BARO_N = 5.25588
_COS_60 = 0.5


def _from_dict(cls: type, d: Mapping[str, Any], section: str) -> Any:
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(names))
    missing = [n for n in names if n not in d]
    if unknown or missing:
        raise ValueError(f"sensors.{section}: " + (f"unknown key {unknown[0]}" if unknown else
                                                   f"missing key {missing[0]}") + f", expected {names}")
    return cls(**{n: tuple(float(v) for v in d[n]) if isinstance(d[n], (list, tuple)) else float(d[n])
                  for n in names})


@dataclass(frozen=True)
class ImuConfig:
    gyro_noise_density_rad_s_rthz: float
    gyro_bias_init_rad_s: float  # std of the initial bias, per axis
    gyro_bias_rw_rad_s2_rthz: float
    accel_noise_density_m_s2_rthz: float
    accel_bias_init_m_s2: float
    accel_bias_rw_m_s3_rthz: float

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ImuConfig:
        return _from_dict(cls, d, "imu")


@dataclass(frozen=True)
class MagConfig:
    field_ned_gauss: tuple[float, float, float]
    noise_gauss: float

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MagConfig:
        return _from_dict(cls, d, "mag")


@dataclass(frozen=True)
class SonarConfig:
    rate_hz: float
    noise_m: float
    min_range_m: float
    max_range_m: float
    outlier_prob: float  # chance that a sample is a uniform random value in range
    mount_offset_m: float  # sensor height above the ground when landed

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SonarConfig:
        return _from_dict(cls, d, "sonar")


@dataclass(frozen=True)
class BaroConfig:
    rate_hz: float
    noise_pa: float
    bias_init_pa: float  # std of the constant bias
    ground_pressure_pa: float

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BaroConfig:
        return _from_dict(cls, d, "baro")


@dataclass(frozen=True)
class FlowConfig:
    """The downward camera's velocity output (PX4 OPTICAL_FLOW flow_comp_m: rate-compensated, in m/s)."""

    rate_hz: float  # must divide the control rate
    noise_m_s: float  # white noise on each body axis
    min_altitude_m: float  # below this height above the ground the flow is invalid (no texture in focus)
    max_altitude_m: float  # above it too (texture too small)
    quality: int  # reported quality of a valid sample, 1..255 (0 = invalid)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FlowConfig:
        c = _from_dict(cls, d, "flow")
        q = int(c.quality)
        if not (1 <= q <= 255 and q == c.quality):
            raise ValueError(f"sensors.flow.quality: expected an integer 1..255, got {c.quality!r}")
        if not (0.0 <= c.min_altitude_m < c.max_altitude_m) or c.noise_m_s < 0.0 or c.rate_hz <= 0.0:
            raise ValueError("sensors.flow: expected rate_hz > 0, noise_m_s >= 0, "
                             "0 <= min_altitude_m < max_altitude_m")
        return replace(c, quality=q)


class DrawBlocks:
    """Random numbers from `draw(BLOCK)` (e.g. rng.standard_normal), handed out in order, n at a time."""

    def __init__(self, draw: Callable[[int], np.ndarray], size: int = BLOCK):
        self._draw = draw
        self._size = size
        self._buf: list[float] = draw(size).tolist()
        self._i = 0

    def take(self, n: int) -> list[float]:
        i = self._i
        j = i + n
        if j > self._size:  # the unused tail is dropped: still deterministic
            self._buf = self._draw(self._size).tolist()
            i, j = 0, n
        self._i = j
        return self._buf[i:j]


def altitude_to_pressure_pa(altitude_m: float, p0_pa: float = P0_STD_PA) -> float:
    """Standard atmosphere: p = p0 (1 - 2.25577e-5 h)^5.25588."""
    return p0_pa * (1.0 - _BARO_K * altitude_m) ** _BARO_N


def pressure_to_altitude_m(p_pa: float, p0_pa: float = P0_STD_PA) -> float:
    """Inverse of `altitude_to_pressure_pa`: height above the level where the pressure is p0_pa."""
    return (1.0 - (p_pa / p0_pa) ** (1.0 / _BARO_N)) / _BARO_K


class Imu:
    """Accelerometer (specific force) and gyro, FRD: truth + bias (random walk) + white noise."""

    def __init__(self, cfg: ImuConfig, rng: np.random.Generator, rate_hz: float):
        self.cfg = cfg
        self.rate_hz = rate_hz
        b0 = rng.standard_normal(6)
        self._bias = [cfg.accel_bias_init_m_s2 * b for b in b0[:3].tolist()] + \
                     [cfg.gyro_bias_init_rad_s * b for b in b0[3:].tolist()]
        rt = math.sqrt(rate_hz)
        self._std = (cfg.accel_noise_density_m_s2_rthz * rt, cfg.gyro_noise_density_rad_s_rthz * rt,
                     cfg.accel_bias_rw_m_s3_rthz / rt, cfg.gyro_bias_rw_rad_s2_rthz / rt)
        self._n = DrawBlocks(rng.standard_normal)

    @property
    def accel_bias_m_s2(self) -> tuple[float, float, float]:
        return tuple(self._bias[:3])  # type: ignore[return-value]

    @property
    def gyro_bias_rad_s(self) -> tuple[float, float, float]:
        return tuple(self._bias[3:])  # type: ignore[return-value]

    def sample(self, plant: Plant) -> tuple[float, float, float, float, float, float]:
        """(ax, ay, az m/s^2, gx, gy, gz rad/s), FRD. The bias walks one step per sample."""
        fx, fy, fz = plant.specific_force_body()
        s = plant.state
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = self._n.take(12)
        sa, sg, wa, wg = self._std
        b = self._bias
        b0 = b[0] + wa * n6
        b1 = b[1] + wa * n7
        b2 = b[2] + wa * n8
        b3 = b[3] + wg * n9
        b4 = b[4] + wg * n10
        b5 = b[5] + wg * n11
        b[:] = (b0, b1, b2, b3, b4, b5)
        return (fx + b0 + sa * n0, fy + b1 + sa * n1, fz + b2 + sa * n2,
                s[10] + b3 + sg * n3, s[11] + b4 + sg * n4, s[12] + b5 + sg * n5)


class Mag:
    """Magnetometer: the constant NED field rotated into the body, plus white noise, gauss."""

    def __init__(self, cfg: MagConfig, rng: np.random.Generator):
        self.cfg = cfg
        self._field = tuple(cfg.field_ned_gauss)
        self._n = DrawBlocks(rng.standard_normal)

    def sample(self, plant: Plant) -> tuple[float, float, float]:
        mx, my, mz = ned_to_body(plant.state[6:10], *self._field)
        n0, n1, n2 = self._n.take(3)
        s = self.cfg.noise_gauss
        return mx + s * n0, my + s * n1, mz + s * n2


class Sonar:
    """Downward ultrasonic range finder along body +z (FRD down) to the flat ground.

    Order of the checks: tilted beyond 60 deg -> (max_range_m, False), no echo; else with probability
    outlier_prob a uniform value in [min_range_m, max_range_m], reported valid (what the estimator must gate);
    else (altitude + mount_offset) / (cos roll cos pitch) + noise, valid only inside [min, max] (an invalid
    reading is clamped to the range so it can always be sent)."""

    def __init__(self, cfg: SonarConfig, rng: np.random.Generator):
        self.cfg = cfg
        self._n = DrawBlocks(rng.standard_normal)
        self._u = DrawBlocks(rng.random)

    def sample(self, plant: Plant) -> tuple[float, bool]:
        c = self.cfg
        lo = c.min_range_m
        hi = c.max_range_m
        u0, u1 = self._u.take(2)
        (n,) = self._n.take(1)
        s = plant.state
        qx, qy = s[7], s[8]
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)  # cos(roll) cos(pitch): body z . NED down
        if cos_tilt < _COS_60:
            return hi, False
        if u0 < c.outlier_prob:
            return lo + (hi - lo) * u1, True
        d = (c.mount_offset_m - s[2]) / cos_tilt + c.noise_m * n
        if d < lo:
            return lo, False
        if d > hi:
            return hi, False
        return d, True


class Baro:
    """Barometer: standard-atmosphere pressure at the plant altitude + constant bias + white noise.

    Returns (pressure_pa, temperature_c, pressure_alt_m); the altitude is the measured pressure inverted with
    ground_pressure_pa as p0 (so it is height above the ground plus the errors). Temperature: ISA lapse from
    15 degC at the ground, noiseless."""

    def __init__(self, cfg: BaroConfig, rng: np.random.Generator):
        self.cfg = cfg
        self.bias_pa = cfg.bias_init_pa * float(rng.standard_normal())
        self._n = DrawBlocks(rng.standard_normal)

    def sample(self, plant: Plant) -> tuple[float, float, float]:
        c = self.cfg
        h = 0.0 - plant.state[2]
        p0 = c.ground_pressure_pa
        (n,) = self._n.take(1)
        p = p0 * (1.0 - _BARO_K * h) ** _BARO_N + self.bias_pa + c.noise_pa * n
        return p, 15.0 - 0.0065 * h, (1.0 - (p / p0) ** (1.0 / _BARO_N)) / _BARO_K


class Flow:
    """Optical-flow velocity: the body-frame horizontal velocity (R^T v)_x,y, angular-rate compensated (what a
    downward camera's flow times the ground distance gives once the rotation-induced flow is removed), plus
    white noise. Invalid (quality 0, velocity reported as 0) below min_altitude_m (also resting on the ground),
    above max_altitude_m, or tilted beyond 60 deg. Two normals are drawn per sample whatever the validity, so
    the sequence does not depend on the flight. The ground distance is along the camera axis (body z),
    -1 (unknown) beyond 60 deg of tilt."""

    def __init__(self, cfg: FlowConfig, rng: np.random.Generator):
        self.cfg = cfg
        self._n = DrawBlocks(rng.standard_normal)

    def sample(self, plant: Plant) -> tuple[float, float, float, int]:
        """(vx_body m/s, vy_body m/s, ground_distance_m, quality)."""
        c = self.cfg
        n0, n1 = self._n.take(2)
        s = plant.state
        qx, qy = s[7], s[8]
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy)
        h = -s[2]
        if cos_tilt < _COS_60:
            return 0.0, 0.0, -1.0, 0
        dist = h / cos_tilt if h > 0.0 else 0.0
        if not (c.min_altitude_m <= h <= c.max_altitude_m):
            return 0.0, 0.0, dist, 0
        vx, vy, _ = ned_to_body(s[6:10], s[3], s[4], s[5])
        sn = c.noise_m_s
        return vx + sn * n0, vy + sn * n1, dist, c.quality
