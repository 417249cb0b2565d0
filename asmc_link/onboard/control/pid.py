"""Cascaded PID ('pid'), like the MathWorks Parrot Minidrone flight controller: what most users would fly.

Every channel i in (z, phi, theta, psi) has the same two-loop structure, per 5 ms tick:

  (P1) outer P on the position error -> rate setpoint, clamped:
           x2_sp = clamp(k_outer (x1d - x1) + x1d', +-rate_max)       (yaw error wrapped to [-pi, pi])
       for z: altitude -> climb-rate setpoint (m/s); for the angles: angle -> body-rate setpoint (rad/s).
  (P2) inner PID on the rate -> acceleration command:
           e2 = x2_sp - x2
           a  = kp e2 + I - kd D + x1d''
       D is the derivative ON MEASUREMENT: d(x2)/dt by backward difference, through a first-order low-pass of
       cutoff d_lpf_hz (no derivative kick on setpoint steps). I is the integral of ki e2 (ki inside the
       integral: changing ki in flight does not bump the output), |I| <= i_max.
  (P3) acceleration -> channel input through b_i of the nominal channel model (`control/model.py`):
           u_z = (g + a) / b_z = m (g + a) / (cos phi cos theta)    (hover-thrust feedforward, tilt-corrected)
           u_i = a / b_i = a I_i / l  for phi, theta, psi           (torque with the nominal inertia)
       No other model term (no gyroscopic or friction compensation): this is a PID, not a model inversion.
  (P4) u_sat = g(u) (the project's saturation model, eq. (7) or (8)), Delta u = u - g(u).
  (P5) anti-windup by clamping (conditional integration): after the output, I += dt ki e2 unless the channel
       is saturated and e2 has the sign of u (integrating would push further into the limit); then |I| is
       clamped to i_max. "Saturated" means the actuator's incremental gain dg/du has fallen below 10 %:
       |u| > u_max for 'hard' (eq. 7), |u| > atanh(sqrt(0.9)) u_max = 1.82 u_max for 'tanh' (eq. 8, where
       g(u) = 0.95 u_max). With the smooth model a command between u_max and 1.82 u_max still moves the plant
       (e.g. the 1.06 N hover thrust at phi = theta = 0.7 rad needs u_z = 1.67 N with u_z^max = 1.2 N), so the
       integrator must be allowed to get there.

For z, the cascade is an altitude PID in cascaded form: with e = z_d - z it equals
  a = kp k_outer e - kp vz + ki (k_outer integral(e) - z) + const (kd on the vertical acceleration, 0 by default)
plus the climb-rate limit rate_max, as in PX4's altitude controller. The MathWorks model flies a PD on
altitude with hover feedforward and a PID on angle with the gyro as derivative; the attitude cascade here
(P on angle, PID on rate) is the common cascaded form of the same idea. Like every controller of the project
it uses the body rates as Euler rates (the paper's small-angle model) and the nominal parameters only.

Output: delta1 = delta2 = 0, s = 0, gain = 0.

Gains (YAML controller.pid.channels.<ch>): chosen by a random search (about 570 flights of paper-study in one
process, `gcs/session/inprocess.py`, the last 220 on the real estimator) minimising RMSE(z) + sum of the attitude
RMSEs with no divergence and no ground contact, the same objective and a comparable effort as the 'fts'
baseline. It settled on what the actuator allows: k_outer * rate_max, the deceleration the outer loop asks
for when it arrives, is about 1.9 rad/s^2 for phi/theta (2.6 available with the 1.5x inertia, minus the 0.7
disturbance) and 0.12 rad/s^2 for yaw (0.15 available), so steps do not overshoot under saturation; the
altitude loop is stiff (kp 20, ki 18 on the climb rate) to ride the 0.7 sin(t) m/s^2 disturbance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from asmc_link.common.vehicle import CHANNELS, VehicleParams
from asmc_link.onboard.control.base import ControlOutput, Estimate, Reference
from asmc_link.onboard.control.gains import (
    ChannelController,
    ChannelGains,
    channel_gains,
    strict_kwargs,
)

_TAU = 2.0 * math.pi
_ZEROS = (0.0, 0.0, 0.0, 0.0)
TANH_SAT_FACTOR = math.atanh(math.sqrt(0.9))
"""(P5): with saturation 'tanh' a channel counts as saturated beyond this many u_max (dg/du < 0.1)."""


@dataclass(frozen=True)
class PIDChannelGains(ChannelGains):
    """One channel's gains (YAML controller.pid.channels.<ch>); units for z / for the angles."""

    k_outer: float  # (P1) outer P, 1/s
    rate_max: float  # (P1) rate setpoint limit, m/s / rad/s
    kp: float  # (P2) inner P, 1/s
    ki: float  # (P2) inner I, 1/s^2
    kd: float  # (P2) inner D on the measured rate, dimensionless
    i_max: float  # (P2) integral limit, m/s^2 / rad/s^2
    d_lpf_hz: float  # (P2) low-pass cutoff of the derivative

    def __post_init__(self) -> None:
        name = type(self).__name__
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"{name}.{f.name} must be a finite number, got {v!r}")
            if v < 0.0:
                raise ValueError(f"{name}.{f.name} must be >= 0, got {v!r}")
        for n in ("rate_max", "d_lpf_hz"):
            if getattr(self, n) <= 0.0:
                raise ValueError(f"{name}.{n} must be > 0, got {getattr(self, n)!r}")


@dataclass(frozen=True)
class PIDConfig:
    """YAML controller.pid: the four channels' gains."""

    channels: Mapping[str, PIDChannelGains]

    def __post_init__(self) -> None:
        channel_gains(type(self).__name__, self.channels, PIDChannelGains)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PIDConfig:
        kw = strict_kwargs(cls, d)
        kw["channels"] = channel_gains(cls.__name__, kw["channels"], PIDChannelGains)
        return cls(**kw)


class PID(ChannelController):
    """Four-channel cascaded PID. Implements `Controller`; same gain get/set interface as `ASMC`."""

    def __init__(self, nominal: VehicleParams, gains: PIDConfig, saturation: str = "tanh") -> None:
        super().__init__(nominal, gains.channels, saturation, None)

    def _refresh(self, i: int) -> None:
        g = self.gains[CHANNELS[i]]
        self._k[i] = (g.k_outer, g.rate_max, g.kp, g.ki, g.kd, g.i_max, _TAU * g.d_lpf_hz)

    # --- Controller protocol ---
    def reset(self) -> None:
        """Integrators 0, derivative filters empty."""
        self._i = [0.0] * 4
        self._d = [0.0] * 4
        self._x2_prev: list[float | None] = [None] * 4

    def step(self, est: Estimate, ref: Reference, wbar_rad_s: float, dt_s: float) -> ControlOutput:
        _, bb = self._model.f_b(est, wbar_rad_s)
        g0 = self._model.g
        rz, rphi, rth, rpsi = ref
        err = (rz[0] - est.z_m, rphi[0] - est.phi_rad, rth[0] - est.theta_rad,
               math.remainder(rpsi[0] - est.psi_rad, _TAU))
        x2 = (est.vz_m_s, est.p_rad_s, est.q_rad_s, est.r_rad_s)
        ints, ds, prevs, ks, umaxs = self._i, self._d, self._x2_prev, self._k, self._umax
        hard = self.saturation != "tanh"  # eq. (7) for hard, paper, delivered
        sat_k = 1.0 if hard else TANH_SAT_FACTOR
        tanh = math.tanh
        dt = dt_s
        uo = [0.0] * 4
        go = [0.0] * 4
        duo = [0.0] * 4
        for i in range(4):
            k_outer, rate_max, kp, ki, kd, i_max, wc = ks[i]
            rf = ref[i]
            # (P1)
            sp = k_outer * err[i] + rf[1]
            sp = rate_max if sp > rate_max else (-rate_max if sp < -rate_max else sp)
            # (P2): derivative on measurement, first-order low-pass (exact discretisation)
            xi = x2[i]
            xp = prevs[i]
            if xp is not None and dt > 0.0:
                beta = 1.0 - math.exp(-wc * dt)
                ds[i] += beta * ((xi - xp) / dt - ds[i])
            prevs[i] = xi
            e2 = sp - xi
            acc = kp * e2 + ints[i] - kd * ds[i] + rf[2]
            # (P3)
            u = (g0 + acc) / bb[0] if i == 0 else acc / bb[i]
            um = umaxs[i]
            # (P4)
            if hard:
                g = um if u > um else (-um if u < -um else u)
            else:
                g = um * tanh(u / um)
            # (P5) conditional integration, then the clamp
            if not (abs(u) > sat_k * um and e2 * u > 0.0):
                v = ints[i] + dt * ki * e2
                ints[i] = i_max if v > i_max else (-i_max if v < -i_max else v)
            uo[i] = u
            go[i] = g
            duo[i] = u - g
        t = tuple  # the lists have length 4 by construction (mypy sees tuple[float, ...])
        return ControlOutput(t(uo), t(go), t(duo), _ZEROS, _ZEROS, _ZEROS, _ZEROS)  # type: ignore[arg-type]

    # --- inspection (tests, logs) ---
    @property
    def integrators(self) -> tuple[float, float, float, float]:
        """The integral terms I (acceleration units) for the next tick."""
        return tuple(self._i)  # type: ignore[return-value]
