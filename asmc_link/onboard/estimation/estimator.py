"""The onboard estimator: attitude + velocity EKF and altitude KF, one `update` per 5 ms tick -> the
controller's Estimate.

Per tick: the attitude filter propagates attitude and world-frame velocity (INS) with the gyro and the
accelerometer and collects the optical-flow / magnetometer (and, without flow, accelerometer tilt) samples,
fused at 50 Hz (see attitude.py); the altitude filter propagates with a_up = -((R a)_z + g) from the attitude
estimate, then fuses the barometer and the sonar when this tick has them. The vertical channel is the altitude
filter's: after its update, its vertical velocity is handed to the attitude filter as a pseudo-measurement of
v_down (the innovation, fused at the next sub-step), so both filters agree on the vertical velocity that the
flow's prediction R^T v uses, and the sonar's view of the vertical velocity also corrects the tilt (in tilted,
accelerating flight a tilt error makes the INS's vertical acceleration wrong). The altitude filter's own
accelerometer bias is deliberately NOT fed into the INS: it absorbs the vertical acceleration error of a tilt
error too, and feeding it back would hide that error from the attitude filter (measured on paper-study: max
tilt error 0.034 rad with it, 0.019 without).
The first usable sample initialises both: tilt from the accelerometer, yaw from the tilt-compensated magnetometer
(or `reset(initial_yaw_rad)`), velocity zero, altitude from the sonar when valid, else
AltitudeConfig.initial_altitude_m (landed). Until then `update` returns an all-zero Estimate. Invalid
inputs are rejected and counted (see `counters`), never fused.
Horizontal position (issue 10, position.py's `PositionEstimator`, `position`): predicted every tick with the world
horizontal acceleration (R f)_{n,e} from the attitude filter's R and the specific force; corrected with motion
capture when a sample arrives (latency compensated), else with the flow's world velocity (dead reckoning; on the
ground without mocap a zero-velocity measurement keeps it from drifting). `position_ned`, `horizontal_velocity_ned`
and `position_ok` (absolute: mocap) report it.
"""

from __future__ import annotations

import math
from typing import Any

from asmc_link.onboard.control.base import Estimate
from asmc_link.onboard.estimation.altitude import AltitudeConfig, AltitudeFilter
from asmc_link.onboard.estimation.attitude import AttitudeConfig, AttitudeFilter
from asmc_link.onboard.estimation.position import (
    PositionConfig,
    PositionEstimator,
    accel_from_dcm,
    flow_to_world_dcm,
)

_ZERO = Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

Vec3 = tuple[float, float, float]


class Estimator:
    """Attitude, velocity and altitude estimation from HIL_SENSOR / DISTANCE_SENSOR / OPTICAL_FLOW samples."""

    def __init__(self, att_cfg: AttitudeConfig, alt_cfg: AltitudeConfig, g_m_s2: float = 9.81,
                 p0_pa: float = 101325.0, dt_s: float = 0.005, pos_cfg: PositionConfig | None = None) -> None:
        self.g = float(g_m_s2)
        self.dt = float(dt_s)
        self.p0 = float(p0_pa)
        self.attitude = AttitudeFilter(att_cfg, self.g, self.dt)
        self.altitude = AltitudeFilter(alt_cfg, self.p0, self.dt)
        self.position = PositionEstimator(pos_cfg or PositionConfig(), self.dt)
        self._initial_yaw: float | None = None
        self.last = _ZERO

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> Estimator:
        """From the whole resolved config: estimator.*, sensors.baro.ground_pressure_pa,
        sensors.mag.field_ned_gauss (reference field of the heading), the flying vehicle profile's g,
        run.control_rate_hz."""
        est = cfg.get("estimator", {})
        sensors = cfg.get("sensors", {})
        mag_field = sensors.get("mag", {}).get("field_ned_gauss")
        att = AttitudeConfig.from_dict(est.get("attitude", {}), mag_field)
        alt = AltitudeConfig.from_dict(est.get("altitude", {}))
        veh = cfg.get("vehicle", {})
        prof = veh.get("profiles", {}).get(veh.get("profile", ""), {})
        g = float(prof.get("g_m_s2", 9.81))
        p0 = float(sensors.get("baro", {}).get("ground_pressure_pa", 101325.0))
        rate = float(cfg.get("run", {}).get("control_rate_hz", 200.0))
        pos = PositionConfig.from_dict(est.get("position"))
        return cls(att, alt, g, p0, 1.0 / rate, pos)

    def reset(self, initial_yaw_rad: float | None = None) -> None:
        """Uninitialised again (counters cleared); the next sample initialises, with this yaw if given."""
        self.attitude.reset()
        self.altitude.reset()
        self.position.reset()
        self._initial_yaw = initial_yaw_rad
        self.last = _ZERO

    @property
    def initialized(self) -> bool:
        return self.attitude.initialized

    def _initialize(self, gyro: Vec3, accel: Vec3, mag: Vec3 | None, sonar: Any, landed: bool = False) -> bool:
        att = self.attitude
        if not att.initialize_from_sensors(accel, mag, self._initial_yaw):
            att.accel_rejected += 1
            return False
        lim = att.cfg.gyro_max_rad_s
        if all(-lim < w < lim for w in gyro):
            att._gx, att._gy, att._gz = gyro
            att.p, att.q, att.r = gyro
        h = None  # landed at start-up: altitude 0, whatever one (possibly outlying) sonar sample says
        if sonar is not None and not landed:
            d, ok = _sonar_pair(sonar)
            R = att.R
            c = self.altitude.cfg
            if ok and 0.0 <= d <= c.sonar_max_m and R[8] >= c.sonar_min_cos_tilt:
                h = d * R[8]
        if h is None:
            self.altitude.initialize()
        else:
            self.altitude.initialize(h, altitude_std_m=self.altitude.cfg.sonar_noise_m)
        return True

    def update(self, gyro: Vec3, accel: Vec3, mag: Vec3 | None, pressure_pa: float | None,
               sonar: tuple[float, bool] | float | None,
               flow: tuple[float, float, int] | None = None, landed: bool = False,
               mocap: tuple[float, float, float, float] | None = None) -> Estimate:
        """One tick. gyro rad/s FRD, accel specific force m/s^2 FRD, mag gauss FRD (None: no sample),
        pressure Pa or None, sonar (distance_m, valid) or a bare distance (valid if finite) or None,
        flow (vx_body m/s, vy_body m/s, quality; 0 = invalid) from the optical flow or None.
        landed: the autopilot knows the vehicle rests on the ground (disarmed, or armed before take-off).
        mocap: (north_m, east_m, down_m, lag_s) of a motion-capture sample delivered this tick, or None."""
        att = self.attitude
        alt = self.altitude
        if not att.initialized:
            if not self._initialize(gyro, accel, mag, sonar, landed):
                return _ZERO
            if pressure_pa is not None:
                alt.update_baro(pressure_pa)
        else:
            att.step(gyro, accel, mag, flow)
            R = att.R
            alt.predict(-att.awz - self.g)
            if pressure_pa is not None:
                alt.update_baro(pressure_pa)
                if landed:
                    alt.update_landed()
            if sonar is not None:
                if sonar.__class__ is tuple:
                    alt.update_sonar(sonar[0], sonar[1], R[8])
                else:
                    d, ok = _sonar_pair(sonar)
                    alt.update_sonar(d, ok, R[8])
            self._horizontal(R, accel, flow, landed, mocap)
        # the vertical channel is the altitude filter's (see the module docstring)
        att.vz_innovation = -alt.v - att.vd
        R = att.R
        s = -R[6]
        est = Estimate(alt.h, alt.v, math.atan2(R[7], R[8]),
                       math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)), math.atan2(R[3], R[0]),
                       att.p, att.q, att.r)
        self.last = est
        return est

    def _horizontal(self, R: Any, accel: Vec3, flow: tuple[float, float, int] | None, landed: bool,
                    mocap: tuple[float, float, float, float] | None) -> None:
        """The horizontal position filter's tick (module docstring)."""
        pos = self.position
        fx, fy, fz = accel
        if fx == fx and fy == fy and fz == fz:  # (not NaN: an accelerometer sample this tick)
            an, ae = accel_from_dcm(R, fx, fy, fz)
            pos.predict(an, ae)
        else:
            pos.predict(0.0, 0.0)
        if mocap is not None:
            pos.update_mocap(mocap[0], mocap[1], pos.t_s - mocap[3])
        elif not pos.position_ok:
            if landed:
                pos.update_flow(0.0, 0.0)  # resting on the ground: zero velocity (no drift before take-off)
            elif flow is not None and flow[2] > 0:
                vn, ve = flow_to_world_dcm(R, flow[0], flow[1], -self.altitude.v)
                pos.update_flow(vn, ve)

    @property
    def position_ned(self) -> tuple[float, float]:
        """Horizontal position (north, east) m of the position filter: absolute when `position_ok` (mocap)."""
        p = self.position
        return p.pn, p.pe

    @property
    def horizontal_velocity_ned(self) -> tuple[float, float]:
        p = self.position
        return p.vn, p.ve

    @property
    def position_ok(self) -> bool:
        """The horizontal position is absolute (a mocap sample fused within estimator.position.mocap_timeout_s)."""
        return self.position.position_ok

    # ------------------------------------------------------------------ diagnostics
    @property
    def gyro_bias_rad_s(self) -> Vec3:
        return self.attitude.bias

    @property
    def gyro_bias_std_rad_s(self) -> Vec3:
        return self.attitude.bias_std_rad_s

    @property
    def angle_std_rad(self) -> Vec3:
        """(roll, pitch, yaw) standard deviations."""
        return self.attitude.angle_std_rad

    @property
    def velocity_ned(self) -> Vec3:
        """World-frame velocity of the attitude filter's INS (NED, m/s); its down component tracks -vz_m_s."""
        return self.attitude.velocity_ned

    @property
    def velocity_std_m_s(self) -> Vec3:
        return self.attitude.velocity_std_m_s

    @property
    def altitude_std_m(self) -> float:
        return self.altitude.altitude_std_m

    @property
    def vz_std_m_s(self) -> float:
        return self.altitude.vz_std_m_s

    @property
    def accel_bias_m_s2(self) -> float:
        """Vertical (up) accelerometer bias estimate."""
        return self.altitude.ba

    @property
    def baro_offset_m(self) -> float:
        return self.altitude.bb

    @property
    def counters(self) -> dict[str, int]:
        """Gate and rejection counters of both filters (cleared by reset)."""
        return {**self.attitude.counters, **self.altitude.counters}


def _sonar_pair(sonar: Any) -> tuple[float, bool]:
    if isinstance(sonar, (tuple, list)):
        d, ok = float(sonar[0]), bool(sonar[1])
    else:
        d = float(sonar)
        ok = True
    return d, ok and d == d
