"""Horizontal position estimate (issue #10): a Kalman filter per horizontal axis, state (position, velocity).

World NED, horizontal axes n and e, each with the same model (so one 2x2 covariance P serves both):
    predict, every tick, with the world horizontal acceleration a (see below), dt the control period:
        p <- p + v dt + a dt^2 / 2,   v <- v + a dt,   P <- F P F^T + Q,   F = [[1, dt], [0, 1]],
        Q = s_a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]  (s_a = accel_noise_m_s2: a per-sample std)
    a: the accelerometer's specific force rotated into NED, a = (R f)_{n,e}   (`accel_from_specific_force`;
       the vertical (R f)_d + g is the altitude filter's), or the tilt-derived thrust acceleration at level
       flight, a = -g (b3_n, b3_e) / (cos(phi) cos(theta))   (`accel_from_tilt`, with no accelerometer).
    correct with motion capture (H = [1, 0], noise mocap_noise_m), when a sample arrives: its latency is
       compensated by moving the measurement forward with the estimated velocity, z' = z + v (t - t_capture);
    correct with optical flow (H = [0, 1], noise flow_noise_m_s): the flow's body velocity (the HIL's
       flow_comp_m_x/y: the rate-compensated flow rate times the height) turned into a world horizontal
       velocity with the attitude and the vertical velocity (`flow_to_world`).
Gates: both axes' innovations together, y_n^2 + y_e^2 > gate_sigma^2 S (S the innovation variance) ->
rejected and counted. Status:
    position_ok: a mocap sample was fused within mocap_timeout_s: the position is absolute (mocap frame);
    relative:    no mocap, but flow within mocap_timeout_s: dead reckoning, the position drifts (bounded rate);
A mocap sample after a timeout (or the first one) resets the position to it (P_pp = R, no gate): the jump from
the dead-reckoned position is taken at once, with the velocity kept.
Pure class, plain floats, no numpy: cheap at 200 Hz.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

__all__ = ["PositionConfig", "PositionEstimate", "PositionEstimator", "accel_from_specific_force",
           "accel_from_dcm", "accel_from_tilt", "flow_to_world", "flow_to_world_dcm"]


@dataclass(frozen=True)
class PositionConfig:
    """The `estimator.position` section."""

    accel_noise_m_s2: float = 0.5
    mocap_noise_m: float = 0.002
    flow_noise_m_s: float = 0.1
    mocap_timeout_s: float = 0.3
    gate_sigma: float = 5.0
    initial_velocity_std_m_s: float = 0.1  # not in the config: at rest at start

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> PositionConfig:
        d = dict(d or {})
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"estimator.position.{unknown[0]}: unknown key, expected one of {', '.join(names)}")
        c = cls(**{k: float(v) for k, v in d.items()})
        if not all(getattr(c, n) > 0 for n in names):
            raise ValueError(f"estimator.position: expected numbers > 0, got {c}")
        return c


class PositionEstimate(NamedTuple):
    north_m: float
    east_m: float
    vn_m_s: float
    ve_m_s: float
    pos_std_m: float  # per axis
    vel_std_m_s: float
    position_ok: bool  # absolute (mocap within the timeout)
    relative: bool  # dead reckoning on flow


def accel_from_specific_force(q: Sequence[float], fx: float, fy: float, fz: float) -> tuple[float, float]:
    """World horizontal acceleration (n, e) from the accelerometer (FRD specific force) and the attitude
    quaternion (qw, qx, qy, qz) body -> NED: (R f)_n, (R f)_e (gravity has no horizontal part)."""
    qw, qx, qy, qz = q
    an = (1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * ((qx * qy - qw * qz) * fy + (qx * qz + qw * qy) * fz)
    ae = 2.0 * ((qx * qy + qw * qz) * fx + (qy * qz - qw * qx) * fz) + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy
    return an, ae


def accel_from_dcm(R: Sequence[float], fx: float, fy: float, fz: float) -> tuple[float, float]:
    """`accel_from_specific_force` with the row-major rotation matrix body -> NED (the attitude filter's R):
    the first two rows of R f."""
    return R[0] * fx + R[1] * fy + R[2] * fz, R[3] * fx + R[4] * fy + R[5] * fz


def flow_to_world_dcm(R: Sequence[float], vx_body: float, vy_body: float, vd_m_s: float) -> tuple[float, float]:
    """`flow_to_world` with the row-major rotation matrix body -> NED (the attitude filter's R)."""
    r00, r01, r10, r11 = R[0], R[1], R[3], R[4]
    bx = vx_body - R[6] * vd_m_s
    by = vy_body - R[7] * vd_m_s
    det = r00 * r11 - r10 * r01
    return (r11 * bx - r10 * by) / det, (r00 * by - r01 * bx) / det


def accel_from_tilt(phi: float, theta: float, psi: float, g: float = 9.81) -> tuple[float, float]:
    """World horizontal acceleration of a thrust that holds the altitude, from the ZYX attitude alone:
    -g (b3_n, b3_e) / (cos(phi) cos(theta)), b3 the body z axis in NED. No drag: it overestimates the
    acceleration in fast flight."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    k = -g / (cf * ct)
    return k * (cp * st * cf + sp * sf), k * (sp * st * cf - cp * sf)


def flow_to_world(q: Sequence[float], vx_body: float, vy_body: float, vd_m_s: float) -> tuple[float, float]:
    """World horizontal velocity (n, e) from the flow's body velocity (x, y) and the vertical velocity:
    solves the first two rows of v_body = R^T v for (vn, ve) given vd (a 2x2 system, regular below 90 deg)."""
    qw, qx, qy, qz = q
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r10 = 2.0 * (qx * qy + qw * qz)
    r20 = 2.0 * (qx * qz - qw * qy)
    r01 = 2.0 * (qx * qy - qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r21 = 2.0 * (qy * qz + qw * qx)
    bx = vx_body - r20 * vd_m_s
    by = vy_body - r21 * vd_m_s
    det = r00 * r11 - r10 * r01
    return (r11 * bx - r10 * by) / det, (r00 * by - r01 * bx) / det


class PositionEstimator:
    """The filter of the module docstring. One `predict` per tick; `update_mocap`, `update_flow` when a
    sample is there; `estimate()` for the controller."""

    def __init__(self, cfg: PositionConfig, dt_s: float = 0.005):
        self.cfg = cfg
        self.dt = float(dt_s)
        dt = self.dt
        s2 = cfg.accel_noise_m_s2 ** 2
        self._q = (s2 * dt ** 4 / 4.0, s2 * dt ** 3 / 2.0, s2 * dt * dt)
        self._r_mocap = cfg.mocap_noise_m ** 2
        self._r_flow = cfg.flow_noise_m_s ** 2
        self._gate2 = cfg.gate_sigma ** 2
        self.counters = {"mocap": 0, "mocap_rejected": 0, "mocap_resets": 0, "flow": 0, "flow_rejected": 0}
        self.reset()

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> PositionEstimator:
        return cls(PositionConfig.from_dict(cfg.get("estimator", {}).get("position")),
                   1.0 / float(cfg["run"]["control_rate_hz"]))

    def reset(self, north_m: float = 0.0, east_m: float = 0.0) -> None:
        """At rest at (north, east) of a relative frame (until mocap gives the absolute one)."""
        self.t_s = 0.0
        self.pn, self.vn, self.pe, self.ve = float(north_m), 0.0, float(east_m), 0.0
        self.p00 = 0.0
        self.p01 = 0.0
        self.p11 = self.cfg.initial_velocity_std_m_s ** 2
        self.t_mocap = -math.inf
        self.t_flow = -math.inf

    def predict(self, an_m_s2: float, ae_m_s2: float) -> None:
        dt = self.dt
        h = 0.5 * dt * dt
        self.pn += self.vn * dt + an_m_s2 * h
        self.pe += self.ve * dt + ae_m_s2 * h
        self.vn += an_m_s2 * dt
        self.ve += ae_m_s2 * dt
        q00, q01, q11 = self._q
        p01, p11 = self.p01, self.p11
        self.p00 += dt * (2.0 * p01 + dt * p11) + q00
        self.p01 = p01 + dt * p11 + q01
        self.p11 = p11 + q11
        self.t_s += dt

    @property
    def position_ok(self) -> bool:
        return self.t_s - self.t_mocap <= self.cfg.mocap_timeout_s

    @property
    def relative(self) -> bool:
        return not self.position_ok and self.t_s - self.t_flow <= self.cfg.mocap_timeout_s

    def update_mocap(self, north_m: float, east_m: float, t_capture_s: float | None = None) -> bool:
        """Fuse a mocap position (NED n, e); t_capture_s: when it was true (latency compensation). Returns
        whether it was fused."""
        if not (math.isfinite(north_m) and math.isfinite(east_m)):
            self.counters["mocap_rejected"] += 1
            return False
        lag = 0.0 if t_capture_s is None else max(0.0, self.t_s - t_capture_s)
        zn = north_m + self.vn * lag
        ze = east_m + self.ve * lag
        r = self._r_mocap
        if not self.position_ok:  # first sample, or back after a dropout: take the position
            self.pn, self.pe = zn, ze
            self.p00, self.p01 = r, 0.0
            self.t_mocap = self.t_s
            self.counters["mocap_resets"] += 1
            self.counters["mocap"] += 1
            return True
        p00, p01, p11 = self.p00, self.p01, self.p11
        s = p00 + r
        yn = zn - self.pn
        ye = ze - self.pe
        if yn * yn + ye * ye > self._gate2 * s:
            self.counters["mocap_rejected"] += 1
            return False
        k0 = p00 / s
        k1 = p01 / s
        self.pn += k0 * yn
        self.pe += k0 * ye
        self.vn += k1 * yn
        self.ve += k1 * ye
        self.p00 = (1.0 - k0) * p00
        self.p01 = (1.0 - k0) * p01
        self.p11 = p11 - k1 * p01
        self.t_mocap = self.t_s
        self.counters["mocap"] += 1
        return True

    def update_flow(self, vn_m_s: float, ve_m_s: float) -> bool:
        """Fuse a world horizontal velocity from the flow (`flow_to_world`). Returns whether it was fused."""
        if not (math.isfinite(vn_m_s) and math.isfinite(ve_m_s)):
            self.counters["flow_rejected"] += 1
            return False
        p00, p01, p11 = self.p00, self.p01, self.p11
        s = p11 + self._r_flow
        yn = vn_m_s - self.vn
        ye = ve_m_s - self.ve
        if yn * yn + ye * ye > self._gate2 * s:
            self.counters["flow_rejected"] += 1
            return False
        k0 = p01 / s
        k1 = p11 / s
        self.pn += k0 * yn
        self.pe += k0 * ye
        self.vn += k1 * yn
        self.ve += k1 * ye
        self.p00 = p00 - k0 * p01
        self.p01 = (1.0 - k1) * p01
        self.p11 = (1.0 - k1) * p11
        self.t_flow = self.t_s
        self.counters["flow"] += 1
        return True

    def estimate(self) -> PositionEstimate:
        ok = self.position_ok
        return PositionEstimate(self.pn, self.pe, self.vn, self.ve, math.sqrt(max(0.0, self.p00)),
                                math.sqrt(max(0.0, self.p11)), ok,
                                (not ok) and self.t_s - self.t_flow <= self.cfg.mocap_timeout_s)
