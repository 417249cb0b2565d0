"""Horizontal position and velocity control (issue #10): the outer loop that turns a position (or velocity)
setpoint into the `Reference` the inner attitude/altitude controller (ASMC, SMC, fts, pid) tracks.

Frames: world NED, horizontal position (n, e) in m, velocity (vn, ve) in m/s; yaw psi (ZYX); altitude up.
Per tick, with dt the control period:

Position mode (`step`), P on position -> velocity setpoint, limited to the speed limit (norm, direction kept):
    v_sp = sat_Vmax( kp_pos (p_sp - p) + v_ff )                                   |v_sp| <= max_speed_m_s
    (an acceleration feedforward a_ff, a mission leg's profile, is added to a_sp below, before its limit)
Velocity mode (`step_velocity`): v_sp given (offboard velocity), limited the same way.
PI on velocity -> acceleration setpoint (world, horizontal), limited to the acceleration limit:
    e_v = v_sp - v,   a_sp = sat_Amax( kp_vel e_v + i + a_ff ),   Amax = min(max_accel_m_s2, g tan(max_tilt_rad))
    i <- i + ki_vel e_v dt  only if a_sp is not saturated, or if e_v points back into the limit
         (e_v . a_sp < 0): conditional integration, the anti-windup; and |i| <= Amax.
Acceleration -> roll/pitch at yaw psi, the exact ZYX inversion when the thrust holds the altitude
(T cos(phi) cos(theta) = m g; body z axis R e3 = (cos(phi) sin(theta), -sin(phi), cos(phi) cos(theta)) in the
heading frame):
    a_x =  cos(psi) a_n + sin(psi) a_e      (forward),    a_y = -sin(psi) a_n + cos(psi) a_e   (right)
    theta_ref = atan(-a_x / g),   phi_ref = atan(a_y cos(theta_ref) / g),   each clipped to +-max_tilt_rad
(|a| <= g tan(max_tilt) already keeps both inside the tilt limit). Yaw: psi_ref slews toward the setpoint's
yaw at most yaw_rate_max_rad_s (shortest way round), with that slew as the yaw reference rate. Altitude: the
setpoint's, passed through with the given climb-rate feedforward.

Output: `Reference(z=(altitude, vz_ff, 0), phi=(phi_ref, 0, 0), theta=(theta_ref, 0, 0), psi=(psi_ref,
psi_rate, 0))`; roll/pitch reference rates are 0, as the scenario steps' are. `last` holds the diagnostics of
the tick (v_sp, a_sp, saturation flags). Pure and in floats: no numpy, no allocation beyond the NamedTuples.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

from asmc_link.common.scenario import Reference

__all__ = ["PositionGains", "PositionSetpoint", "VelocitySetpoint", "PositionControlState", "PositionController"]


@dataclass(frozen=True)
class PositionGains:
    """The `controller.position` section."""

    kp_pos_1_s: float = 1.0
    max_speed_m_s: float = 1.0
    kp_vel_1_s: float = 2.5
    ki_vel_1_s2: float = 0.6
    max_accel_m_s2: float = 3.0
    max_tilt_rad: float = 0.35
    yaw_rate_max_rad_s: float = 1.0
    max_distance_m: float = 10.0  # the commander's horizontal geofence for position setpoints (not used here)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> PositionGains:
        d = dict(d or {})
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"controller.position.{unknown[0]}: unknown key, expected one of {', '.join(names)}")
        g = cls(**{k: float(v) for k, v in d.items()})
        if not (g.kp_pos_1_s >= 0 and g.max_speed_m_s > 0 and g.kp_vel_1_s >= 0 and g.ki_vel_1_s2 >= 0
                and g.max_accel_m_s2 > 0 and 0 < g.max_tilt_rad < math.pi / 2 and g.yaw_rate_max_rad_s > 0
                and g.max_distance_m > 0):
            raise ValueError(f"controller.position: gains >= 0, limits > 0, max_tilt_rad in (0, pi/2): {g}")
        return g

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> PositionGains:
        return cls.from_dict(cfg.get("controller", {}).get("position"))


class PositionSetpoint(NamedTuple):
    """Hold or go to a point: NED horizontal position, altitude up, yaw; optional velocity feedforward."""

    north_m: float
    east_m: float
    altitude_m: float
    yaw_rad: float
    vn_ff_m_s: float = 0.0
    ve_ff_m_s: float = 0.0
    vz_up_ff_m_s: float = 0.0
    an_ff_m_s2: float = 0.0  # acceleration feedforward (a mission leg's profile), added before the limit
    ae_ff_m_s2: float = 0.0


class VelocitySetpoint(NamedTuple):
    """Offboard velocity: NED horizontal velocity, altitude up (with its climb-rate feedforward), yaw."""

    vn_m_s: float
    ve_m_s: float
    altitude_m: float
    yaw_rad: float
    vz_up_ff_m_s: float = 0.0


class PositionControlState(NamedTuple):
    """Diagnostics of the last tick."""

    vn_sp_m_s: float
    ve_sp_m_s: float
    an_sp_m_s2: float
    ae_sp_m_s2: float
    speed_limited: bool
    accel_limited: bool
    i_n_m_s2: float
    i_e_m_s2: float


_IDLE = PositionControlState(0.0, 0.0, 0.0, 0.0, False, False, 0.0, 0.0)
_PI = math.pi
_TWO_PI = 2.0 * math.pi


class PositionController:
    """The cascade of the module docstring. `reset` at takeoff / mode entry (integrator 0, yaw ref = yaw)."""

    def __init__(self, gains: PositionGains, g_m_s2: float = 9.81):
        self.gains = gains
        self.g = float(g_m_s2)
        self.a_max = min(gains.max_accel_m_s2, self.g * math.tan(gains.max_tilt_rad))
        self.i_n = 0.0
        self.i_e = 0.0
        self.psi_ref: float | None = None
        self.last = _IDLE

    def reset(self, yaw_rad: float | None = None) -> None:
        self.i_n = self.i_e = 0.0
        self.psi_ref = yaw_rad
        self.last = _IDLE

    def step(self, north_m: float, east_m: float, vn_m_s: float, ve_m_s: float, psi_rad: float,
             sp: PositionSetpoint, dt_s: float) -> Reference:
        """Position mode: the estimate (n, e, vn, ve, psi) and the setpoint -> the inner loop's Reference."""
        kp = self.gains.kp_pos_1_s
        vn_sp = kp * (sp.north_m - north_m) + sp.vn_ff_m_s
        ve_sp = kp * (sp.east_m - east_m) + sp.ve_ff_m_s
        return self._velocity_loop(vn_sp, ve_sp, vn_m_s, ve_m_s, psi_rad, sp.altitude_m, sp.vz_up_ff_m_s,
                                   sp.yaw_rad, dt_s, sp.an_ff_m_s2, sp.ae_ff_m_s2)

    def step_velocity(self, vn_m_s: float, ve_m_s: float, psi_rad: float, sp: VelocitySetpoint,
                      dt_s: float) -> Reference:
        """Velocity mode (offboard velocity): the estimated velocity, yaw and the setpoint -> Reference."""
        return self._velocity_loop(sp.vn_m_s, sp.ve_m_s, vn_m_s, ve_m_s, psi_rad, sp.altitude_m, sp.vz_up_ff_m_s,
                                   sp.yaw_rad, dt_s)

    @property
    def last(self) -> PositionControlState:
        """Diagnostics of the last tick (built on demand: nothing is allocated for them per tick)."""
        vn_sp, ve_sp, an, ae, speed_limited, accel_limited = self._last
        return PositionControlState(vn_sp, ve_sp, an, ae, speed_limited, accel_limited, self.i_n, self.i_e)

    @last.setter
    def last(self, v: PositionControlState) -> None:
        self._last = (v[0], v[1], v[2], v[3], v[4], v[5])

    def _velocity_loop(self, vn_sp: float, ve_sp: float, vn: float, ve: float, psi: float, alt: float,
                       vz_ff: float, yaw_sp: float, dt: float, an_ff: float = 0.0, ae_ff: float = 0.0) -> Reference:
        gn = self.gains
        vmax = gn.max_speed_m_s
        s2 = vn_sp * vn_sp + ve_sp * ve_sp
        speed_limited = s2 > vmax * vmax
        if speed_limited:
            k = vmax / math.sqrt(s2)
            vn_sp *= k
            ve_sp *= k
        en = vn_sp - vn
        ee = ve_sp - ve
        kv = gn.kp_vel_1_s
        an = kv * en + self.i_n
        ae = kv * ee + self.i_e
        if an_ff or ae_ff:  # (only then: a hold's arithmetic stays exactly as it was)
            an += an_ff
            ae += ae_ff
        amax = self.a_max
        a2 = an * an + ae * ae
        accel_limited = a2 > amax * amax
        if accel_limited:
            k = amax / math.sqrt(a2)
            an *= k
            ae *= k
        # conditional integration: not while saturated, unless the error leads back inside the limit
        if not accel_limited or en * an + ee * ae < 0.0:
            ki = gn.ki_vel_1_s2 * dt
            i_n = self.i_n + ki * en
            i_e = self.i_e + ki * ee
            i2 = i_n * i_n + i_e * i_e
            if i2 > amax * amax:
                k = amax / math.sqrt(i2)
                i_n *= k
                i_e *= k
            self.i_n = i_n
            self.i_e = i_e
        # acceleration -> roll, pitch at the current yaw (exact ZYX inversion at constant altitude)
        c = math.cos(psi)
        s = math.sin(psi)
        g = self.g
        tmax = gn.max_tilt_rad
        theta = math.atan(-(c * an + s * ae) / g)
        theta = tmax if theta > tmax else (-tmax if theta < -tmax else theta)
        phi = math.atan((c * ae - s * an) * math.cos(theta) / g)
        phi = tmax if phi > tmax else (-tmax if phi < -tmax else phi)
        # yaw slew toward the setpoint, the short way round (wrap_pi inlined)
        pr = self.psi_ref
        if pr is None:
            pr = psi
        step_max = gn.yaw_rate_max_rad_s * dt
        d = (yaw_sp - pr + _PI) % _TWO_PI - _PI
        if d > step_max:
            d = step_max
        elif d < -step_max:
            d = -step_max
        pr = (pr + d + _PI) % _TWO_PI - _PI
        self.psi_ref = pr
        self._last = (vn_sp, ve_sp, an, ae, speed_limited, accel_limited)
        return Reference((alt, vz_ff, 0.0), (phi, 0.0, 0.0), (theta, 0.0, 0.0), (pr, d / dt if dt > 0 else 0.0, 0.0))
