"""Attitude + velocity Kalman filter with gyro bias: a multiplicative (error-state) EKF, pure Python floats.

Nominal state: unit quaternion q (body FRD -> world NED, as in `vehicle.py`), gyro bias b (rad/s, body) and the
world-frame velocity v (NED, m/s), propagated as an INS: v' = R(q) a + g (a = the accelerometer's specific
force).
Error state (9): dtheta (world-frame small rotation, R_true = Exp(dtheta) R_est), db = b_true - b_est and
dv = v_true - v_est. Covariance P: symmetric 9x9, stored as the 45 floats of its upper triangle (row by row).

Why the velocity: in sustained tilted flight the accelerometer shows thrust and drag, not gravity, so the
tilt is not observable from it. The optical-flow velocity makes it observable through the INS: a tilt error
dtheta makes the predicted velocity drift, dv' = -[R a]x dtheta (about g dtheta in hover), which the flow sees.

Propagation, every tick: q <- q (x) Exp(w dt) with w = the bias-corrected gyro, trapezoidal over the last two
samples; v <- v + (R a + g) dt with the new R. Error dynamics dtheta' = -R db - R n_g, db' = n_b,
dv' = -[R a]x dtheta + n_a. The filter sums R_k dt and (R a)_k dt every tick and propagates P once per
sub-step of `update_every` ticks (4 = 50 Hz) with Phi = [[I, -sum R dt, 0], [0, I, 0], [-[sum R a dt]x, 0, I]]
(first order in the sub-step: the dv-db term -[R a]x R T^2/2, order g T^2 = 4e-3 of db, is neglected) and the
process noise of all those ticks: (gyro_noise dt)^2 per tick on dtheta, gyro_bias_rw^2 dt on db (a random-walk
density, rad/s/sqrt(s)) and (velocity_accel_noise dt)^2 on dv (a per-sample std: it covers the accelerometer
noise and the unmodelled horizontal accelerometer bias, which this filter turns into a tilt error b/g).

Measurements, fused once per sub-step as sequential scalar updates (each costs one 45-float covariance update):
- optical flow (when the sample's quality is > 0): the body-frame horizontal velocity, (R^T v)_x,y. To first
  order in the error, row i (c_i = column i of R_est) is H = [c_i x v, 0, c_i] on (dtheta, db, dv), noise
  flow_noise_m_s. The innovation is formed at the tick the sample arrives (with that tick's R and v) and fused
  at the next sub-step. Gate: the normalised innovation (2 dof) above flow_gate_sigma^2 is rejected
  (`flow_innovation_rejected`); after flow_reset_after_s of consecutive rejections the horizontal velocity is
  decorrelated and widened to the innovation and the sample fused (`flow_resets`): the INS lost the velocity.
  Samples that are non-finite or beyond flow_max_m_s are rejected (`flow_rejected`), quality 0 is
  `flow_invalid`. At most one flow sample is fused per sub-step (the latest).
- vertical velocity (pseudo-measurement): the altitude filter owns the vertical channel (sonar, baro); its
  vertical velocity is fused as a measurement of v_down (H = e_vd, noise vz_noise_m_s) so that the full 3D
  velocity rotated into the body (the flow's prediction) is consistent with it. The estimator hands in the
  innovation, `vz_innovation` (None: no pseudo-measurement).
- accelerometer tilt, ONLY while no valid flow sample came in the last flow_timeout_s (landed, taking off,
  no texture, too high; otherwise those samples are skipped and counted in `accel_flow_skipped`): u = R_est a /
  |a| (world frame). Level truth gives u = (0, 0, -1); to first order u_x = dtheta_y, u_y = -dtheta_x, noise
  accel_noise / g per sample. A sample is used only when | |a| - g | <= accel_gate (else `accel_gated`).
  accel_noise is deliberately loose: in flight the accelerometer sees thrust and drag, not gravity. Second
  gate, per sub-step: the normalised innovation (2 dof) above accel_innovation_gate_sigma^2 is rejected
  (`accel_innovation_rejected`): it catches thrust-only samples of a tilted vehicle whose |a| is still near g
  (tilts below ~0.39 rad). After accel_reset_after_s of consecutive rejections the tilt covariance is widened
  (`accel_resets`) so a lost filter re-levels. Without flow the tilt is only as good as these gates: with
  flow they are not needed and, while drag builds up, would pull the tilt wrong.
  The accelerometer bias is not a state: a residual horizontal bias b tilts the estimate by b/g.
- magnetometer heading: m_w = R_est m (world frame, i.e. tilt-compensated with the estimated roll/pitch);
  dtheta_z = wrap(decl - atan2(m_w,y, m_w,x)), decl = the heading of the reference field, noise
  mag_noise / |horizontal field|. H is the full Jacobian of that heading, [-mN mD, -mE mD, |m_h|^2] / |m_h|^2
  on dtheta: with a tilt error the tilt-compensated heading is off too (by mD/mN = 2 rad/rad about north for
  the default field), so ignoring it makes yaw inconsistent; the price is that the magnetometer also informs
  the tilt about that one axis. Samples whose norm is off the reference norm by more than mag_gate_ratio are
  skipped (`mag_gated`).
After the updates the error is folded in: q <- Exp(dtheta) (x) q, b <- b + db, v <- v + dv (reset Jacobian ~ I,
ignored).

Invalid samples (non-finite, |gyro| > gyro_max, |accel| > accel_max) are rejected and counted; a rejected gyro
or accelerometer sample is replaced by the last valid one so the state keeps propagating.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from asmc_link.common.geometry import dcm_from_quat, quat_from_euler
from asmc_link.common.geometry import wrap_pi_atan2 as wrap_pi

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class AttitudeConfig:
    """estimator.attitude keys (the first nine, CONFIG_KEYS), then fixed design values (not in the config
    file)."""

    gyro_noise_rad_s: float = 0.003  # per-sample std of the gyro in the prediction
    gyro_bias_rw_rad_s2: float = 1.0e-4  # bias random-walk density, rad/s per sqrt(s)
    accel_noise_m_s2: float = 0.5
    accel_gate_m_s2: float = 0.8
    mag_noise_gauss: float = 0.01
    initial_bias_std_rad_s: float = 0.01
    velocity_accel_noise_m_s2: float = 0.3  # per-sample std of the specific force in the velocity prediction
    flow_noise_m_s: float = 0.1  # optical-flow velocity noise, per body axis
    vz_noise_m_s: float = 0.05  # the altitude filter's vertical velocity as a pseudo-measurement
    mag_field_ned_gauss: tuple[float, float, float] = (0.21, 0.0, 0.43)  # from sensors.mag.field_ned_gauss
    initial_tilt_std_rad: float = 0.1  # after initialisation from one accelerometer sample
    initial_yaw_std_rad: float = 0.3  # after initialisation from one magnetometer sample (pi without one)
    initial_velocity_std_m_s: float = 0.1  # initialised landed, at rest
    update_every: int = 4  # ticks per covariance / measurement sub-step (4 ticks = 50 Hz at 200 Hz)
    gyro_max_rad_s: float = 35.0  # 2000 deg/s: larger is a corrupt sample
    accel_max_m_s2: float = 160.0  # 16 g
    mag_gate_ratio: float = 0.5  # skip magnetometer samples with | |m| / |m_ref| - 1 | above this
    accel_innovation_gate_sigma: float = 5.0  # tilt innovation gate (normalised, 2 dof), per sub-step
    accel_reset_after_s: float = 5.0  # that long gated by innovation: widen the tilt covariance
    flow_gate_sigma: float = 5.0  # flow innovation gate (normalised, 2 dof)
    flow_reset_after_s: float = 0.5  # that long gated by innovation: re-anchor the horizontal velocity
    flow_timeout_s: float = 0.2  # no valid flow for this long: back to the accelerometer tilt correction
    flow_max_m_s: float = 100.0  # a larger flow velocity is a corrupt sample

    CONFIG_KEYS = ("gyro_noise_rad_s", "gyro_bias_rw_rad_s2", "accel_noise_m_s2", "accel_gate_m_s2",
                   "mag_noise_gauss", "initial_bias_std_rad_s", "velocity_accel_noise_m_s2", "flow_noise_m_s",
                   "vz_noise_m_s")

    @classmethod
    def from_dict(cls, d: dict[str, Any], mag_field_ned_gauss: Any = None) -> AttitudeConfig:
        names = {f.name for f in fields(cls)}
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k not in names:
                raise ValueError(f"estimator.attitude: unknown key {k!r}")
            kw[k] = int(v) if k == "update_every" else (tuple(float(x) for x in v)
                                                        if k == "mag_field_ned_gauss" else float(v))
        if mag_field_ned_gauss is not None:
            kw["mag_field_ned_gauss"] = tuple(float(x) for x in mag_field_ned_gauss)
        return cls(**kw)


class AttitudeFilter:
    """Error-state EKF of attitude + gyro bias + velocity. Call `initialize*` once, then `step` every tick."""

    __slots__ = (
        "cfg", "g", "dt", "initialized",
        "qw", "qx", "qy", "qz", "bx", "by", "bz", "vn", "ve", "vd", "P", "R",
        "p", "q", "r", "_gx", "_gy", "_gz", "_wpx", "_wpy", "_wpz", "_ax", "_ay", "_az", "awz",
        "vz_innovation",
        "_ms", "_sax", "_say", "_saz", "_ntick", "_sux", "_suy", "_nacc", "_smx", "_smy", "_nmag",
        "_qth", "_qb", "_qv", "_racc", "_rmag", "_rflow", "_rvz", "_hmag", "_decl", "_mlo2", "_mhi2",
        "_gyro_max", "_acc_max2", "_gate", "_n", "_g2", "_fg2", "_fmax", "_acc_reset", "_acc_streak",
        "_flow_reset", "_flow_streak", "_flow_timeout", "_k", "_k_flow", "_flow_y",
        "accel_innovation_rejected", "accel_resets", "accel_flow_skipped",
        "accel_ok", "gyro_rejected", "accel_rejected", "accel_gated", "accel_used", "mag_rejected",
        "mag_gated", "mag_used", "flow_used", "flow_invalid", "flow_rejected", "flow_innovation_rejected",
        "flow_resets",
    )

    vz_innovation: float | None  # set by the estimator: -(altitude filter vz) - v_down, None = not available
    _flow_y: tuple[float, ...] | None  # the pending flow sample: innovations and Jacobian rows

    def __init__(self, cfg: AttitudeConfig, g_m_s2: float = 9.81, dt_s: float = 0.005) -> None:
        self.cfg = cfg
        self.g = float(g_m_s2)
        self.dt = float(dt_s)
        self._n = max(1, int(cfg.update_every))
        self._qth = (cfg.gyro_noise_rad_s * self.dt) ** 2  # per tick, on each dtheta axis
        self._qb = cfg.gyro_bias_rw_rad_s2 ** 2 * self.dt  # per tick, on each bias axis
        self._qv = (cfg.velocity_accel_noise_m_s2 * self.dt) ** 2  # per tick, on each velocity axis
        self._racc = (cfg.accel_noise_m_s2 / self.g) ** 2  # per sample, on each tilt component
        self._rflow = cfg.flow_noise_m_s ** 2
        self._rvz = cfg.vz_noise_m_s ** 2
        mx, my, mz = cfg.mag_field_ned_gauss
        hh = math.hypot(mx, my)
        self._decl = math.atan2(my, mx)
        mref = math.sqrt(mx * mx + my * my + mz * mz)
        self._mlo2 = (mref * max(0.0, 1.0 - cfg.mag_gate_ratio)) ** 2
        self._mhi2 = (mref * (1.0 + cfg.mag_gate_ratio)) ** 2
        self._rmag = (cfg.mag_noise_gauss / hh) ** 2 if hh > 1e-6 else math.inf
        # d(heading innovation)/d(dtheta): the tilt-compensated heading also moves with a tilt error, through
        # the vertical field (2.05 rad/rad about north for the default field)
        h2 = max(hh * hh, 1e-12)
        self._hmag = (-mx * mz / h2, -my * mz / h2, 1.0)
        self._gyro_max = cfg.gyro_max_rad_s
        self._acc_max2 = cfg.accel_max_m_s2 ** 2
        self._gate = cfg.accel_gate_m_s2
        self._g2 = cfg.accel_innovation_gate_sigma ** 2
        self._fg2 = cfg.flow_gate_sigma ** 2
        self._fmax = cfg.flow_max_m_s
        sub = self._n * self.dt
        self._acc_reset = max(1, int(round(cfg.accel_reset_after_s / sub)))
        self._flow_reset = max(1, int(round(cfg.flow_reset_after_s / sub)))
        self._flow_timeout = int(round(cfg.flow_timeout_s / self.dt))
        self.reset()

    # ------------------------------------------------------------------ set-up
    def reset(self) -> None:
        """Uninitialised, counters cleared."""
        self.initialized = False
        self.qw, self.qx, self.qy, self.qz = 1.0, 0.0, 0.0, 0.0
        self.bx = self.by = self.bz = 0.0
        self.vn = self.ve = self.vd = 0.0
        self.P = [0.0] * 45
        self.R = dcm_from_quat(1.0, 0.0, 0.0, 0.0)
        self.p = self.q = self.r = 0.0
        self._gx = self._gy = self._gz = 0.0
        self._wpx = self._wpy = self._wpz = 0.0
        self._ax, self._ay, self._az = 0.0, 0.0, -self.g
        self.awz = -self.g
        self.vz_innovation = None
        self.accel_ok = False
        self.gyro_rejected = self.accel_rejected = self.accel_gated = self.accel_used = 0
        self.mag_rejected = self.mag_gated = self.mag_used = 0
        self.accel_innovation_rejected = self.accel_resets = self._acc_streak = self.accel_flow_skipped = 0
        self.flow_used = self.flow_invalid = self.flow_rejected = self.flow_innovation_rejected = 0
        self.flow_resets = self._flow_streak = 0
        self._k = 0
        self._k_flow = -(10 ** 9)
        self._clear_sums()

    def _clear_sums(self) -> None:
        self._ms = [0.0] * 9
        self._sax = self._say = self._saz = 0.0
        self._ntick = 0
        self._sux = self._suy = 0.0
        self._nacc = 0
        self._smx = self._smy = 0.0
        self._nmag = 0
        self._flow_y = None

    def initialize(self, roll: float, pitch: float, yaw: float,
                   bias: tuple[float, float, float] = (0.0, 0.0, 0.0), tilt_std_rad: float | None = None,
                   yaw_std_rad: float | None = None, bias_std_rad_s: float | None = None,
                   velocity_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
                   velocity_std_m_s: float | None = None) -> None:
        """Start from a given state and standard deviations (tests start it wrong on purpose)."""
        c = self.cfg
        ts = c.initial_tilt_std_rad if tilt_std_rad is None else tilt_std_rad
        ys = c.initial_yaw_std_rad if yaw_std_rad is None else yaw_std_rad
        bs = c.initial_bias_std_rad_s if bias_std_rad_s is None else bias_std_rad_s
        vs = c.initial_velocity_std_m_s if velocity_std_m_s is None else velocity_std_m_s
        self.qw, self.qx, self.qy, self.qz = quat_from_euler(roll, pitch, yaw)
        self.bx, self.by, self.bz = (float(b) for b in bias)
        self.vn, self.ve, self.vd = (float(v) for v in velocity_ned)
        P = [0.0] * 45
        for i, v in zip(_DIAG, (ts * ts, ts * ts, ys * ys, bs * bs, bs * bs, bs * bs, vs * vs, vs * vs, vs * vs),
                        strict=True):
            P[i] = v
        self.P = P
        self.R = dcm_from_quat(self.qw, self.qx, self.qy, self.qz)
        self._clear_sums()
        self._acc_streak = self._flow_streak = 0
        self._k_flow = self._k - 10 ** 9
        self.vz_innovation = None
        self._wpx = self._wpy = self._wpz = None  # type: ignore[assignment]  # first step: no trapezoid
        self.initialized = True

    def initialize_from_sensors(self, accel: tuple[float, float, float],
                                mag: tuple[float, float, float] | None, yaw_rad: float | None = None) -> bool:
        """Tilt from the accelerometer's gravity direction, yaw from the tilt-compensated magnetometer (or
        yaw_rad), velocity zero (landed). False (and still uninitialised) when the accelerometer sample is
        unusable."""
        ax, ay, az = accel
        n2 = ax * ax + ay * ay + az * az
        if not (1e-6 < n2 < self._acc_max2):
            return False
        roll = math.atan2(-ay, -az)
        pitch = math.atan2(ax, math.sqrt(ay * ay + az * az))
        ys = self.cfg.initial_yaw_std_rad
        if yaw_rad is not None:
            yaw = float(yaw_rad)
        else:
            yaw = 0.0
            ok = False
            if mag is not None:
                mx, my, mz = mag
                if self._mag_valid(mx, my, mz):
                    R = dcm_from_quat(*quat_from_euler(roll, pitch, 0.0))
                    mwx = R[0] * mx + R[1] * my + R[2] * mz
                    mwy = R[3] * mx + R[4] * my + R[5] * mz
                    yaw = wrap_pi(self._decl - math.atan2(mwy, mwx))
                    ok = math.isfinite(yaw)
            if not ok:
                yaw, ys = 0.0, math.pi
        self.initialize(roll, pitch, yaw, yaw_std_rad=ys)
        self._ax, self._ay, self._az = float(ax), float(ay), float(az)
        R = self.R
        self.awz = R[6] * ax + R[7] * ay + R[8] * az
        return True

    def _mag_valid(self, mx: float, my: float, mz: float) -> bool:
        return self._mlo2 <= mx * mx + my * my + mz * mz <= self._mhi2  # False for NaN

    # ------------------------------------------------------------------ every tick
    def step(self, gyro: tuple[float, float, float], accel: tuple[float, float, float],
             mag: tuple[float, float, float] | None, flow: tuple[float, float, int] | None = None) -> None:
        """One tick: propagate attitude and velocity, collect the accel / mag / flow samples; fuse every
        `update_every` ticks. flow: (vx_body, vy_body, quality) or None."""
        gx, gy, gz = gyro
        lim = self._gyro_max
        if -lim < gx < lim and -lim < gy < lim and -lim < gz < lim:  # False for NaN
            self._gx, self._gy, self._gz = gx, gy, gz
        else:
            self.gyro_rejected += 1
            gx, gy, gz = self._gx, self._gy, self._gz
        wx, wy, wz = gx - self.bx, gy - self.by, gz - self.bz
        self.p, self.q, self.r = wx, wy, wz
        if self._wpx is None:
            hx, hy, hz = wx, wy, wz
        else:
            hx, hy, hz = 0.5 * (wx + self._wpx), 0.5 * (wy + self._wpy), 0.5 * (wz + self._wpz)
        self._wpx, self._wpy, self._wpz = wx, wy, wz
        # q <- q (x) Exp(w dt): half-angle vector h, cos|h| and sin|h|/|h| to 4th order
        dt = self.dt
        k = 0.5 * dt
        hx *= k
        hy *= k
        hz *= k
        n2 = hx * hx + hy * hy + hz * hz
        c = 1.0 - 0.5 * n2 + n2 * n2 / 24.0
        s = 1.0 - n2 / 6.0 + n2 * n2 / 120.0
        hx *= s
        hy *= s
        hz *= s
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        nw = qw * c - qx * hx - qy * hy - qz * hz
        nx = qw * hx + qx * c + qy * hz - qz * hy
        ny = qw * hy - qx * hz + qy * c + qz * hx
        nz = qw * hz + qx * hy - qy * hx + qz * c
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw * inv, nx * inv, ny * inv, nz * inv
        self.qw, self.qx, self.qy, self.qz = qw, qx, qy, qz
        # rotation matrix body -> world
        x2, y2, z2 = qx + qx, qy + qy, qz + qz
        wx2, wy2, wz2 = qw * x2, qw * y2, qw * z2
        xx, xy, xz = qx * x2, qx * y2, qx * z2
        yy, yz, zz = qy * y2, qy * z2, qz * z2
        r00, r01, r02 = 1.0 - yy - zz, xy - wz2, xz + wy2
        r10, r11, r12 = xy + wz2, 1.0 - xx - zz, yz - wx2
        r20, r21, r22 = xz - wy2, yz + wx2, 1.0 - xx - yy
        R = (r00, r01, r02, r10, r11, r12, r20, r21, r22)
        self.R = R
        m = self._ms
        self._ms = [m[0] + r00, m[1] + r01, m[2] + r02, m[3] + r10, m[4] + r11, m[5] + r12,
                    m[6] + r20, m[7] + r21, m[8] + r22]
        self._k += 1
        aided = self._k - self._k_flow <= self._flow_timeout
        # accelerometer: the INS input, and (without flow) the gravity direction in the world frame
        ax, ay, az = accel
        a2 = ax * ax + ay * ay + az * az
        if a2 < self._acc_max2:  # False for NaN
            self.accel_ok = True
            self._ax, self._ay, self._az = ax, ay, az
            awx = r00 * ax + r01 * ay + r02 * az
            awy = r10 * ax + r11 * ay + r12 * az
            awz = r20 * ax + r21 * ay + r22 * az
            if aided:
                self.accel_flow_skipped += 1
            else:
                an = math.sqrt(a2)
                if -self._gate <= an - self.g <= self._gate:
                    ia = 1.0 / an
                    self._sux += awx * ia
                    self._suy += awy * ia
                    self._nacc += 1
                else:
                    self.accel_gated += 1
        else:
            self.accel_ok = False
            self.accel_rejected += 1
            ax, ay, az = self._ax, self._ay, self._az
            awx = r00 * ax + r01 * ay + r02 * az
            awy = r10 * ax + r11 * ay + r12 * az
            awz = r20 * ax + r21 * ay + r22 * az
        # INS velocity
        self.awz = awz
        self._sax += awx
        self._say += awy
        self._saz += awz
        vn = self.vn + awx * dt
        ve = self.ve + awy * dt
        vd = self.vd + (awz + self.g) * dt
        self.vn, self.ve, self.vd = vn, ve, vd
        # magnetometer: field in the world frame (tilt-compensated with the estimate)
        if mag is not None:
            mx, my, mz = mag
            m2 = mx * mx + my * my + mz * mz
            if self._mlo2 <= m2 <= self._mhi2:  # False for NaN
                self._smx += r00 * mx + r01 * my + r02 * mz
                self._smy += r10 * mx + r11 * my + r12 * mz
                self._nmag += 1
            elif m2 < 1e6:
                self.mag_gated += 1
            else:
                self.mag_rejected += 1
        # optical flow: innovation and Jacobian at this tick's R and v, fused at the sub-step
        if flow is not None:
            fx, fy, quality = flow
            lim = self._fmax
            if not (-lim < fx < lim and -lim < fy < lim):  # False for NaN
                self.flow_rejected += 1
            elif not (quality > 0):
                self.flow_invalid += 1
            else:
                self._k_flow = self._k
                # row i: dv part c_i (column i of R), dtheta part c_i x v
                self._flow_y = (fx - (r00 * vn + r10 * ve + r20 * vd),
                                r10 * vd - r20 * ve, r20 * vn - r00 * vd, r00 * ve - r10 * vn, r00, r10, r20,
                                fy - (r01 * vn + r11 * ve + r21 * vd),
                                r11 * vd - r21 * ve, r21 * vn - r01 * vd, r01 * ve - r11 * vn, r01, r11, r21)
        self._ntick += 1
        if self._ntick >= self._n:
            self._substep()

    # ------------------------------------------------------------------ every `update_every` ticks
    def _propagate(self) -> list[float]:
        """P <- Phi P Phi^T + Q over the sub-step, Phi = [[I, M, 0], [0, I, 0], [A, 0, I]] with
        M = -dt sum R, A = -[S]x, S = dt sum R a (so A x = x cross S). Block by block (3x3, row-major)."""
        n = self._ntick
        dt = self.dt
        M = [-dt * v for v in self._ms]
        s0, s1, s2 = dt * self._sax, dt * self._say, dt * self._saz
        P = self.P
        tt = [P[i] for i in _B_TT]
        tb = [P[i] for i in _B_TB]
        tv = [P[i] for i in _B_TV]
        bb = [P[i] for i in _B_BB]
        bv = [P[i] for i in _B_BV]
        vv = [P[i] for i in _B_VV]
        # left (T = Phi P): rows t += M rows b ; rows v += A rows t
        Ttt = _mmt(tt, M, tb)  # M Pbt, Pbt = Ptb^T
        Ttb = _mm(tb, M, bb)
        Ttv = _mm(tv, M, bv)
        Tvt = _ax(_tr(tv), tt, s0, s1, s2)
        Tvb = _ax(_tr(bv), tb, s0, s1, s2)
        Tvv = _ax(vv, tv, s0, s1, s2)
        # right (P' = T Phi^T): columns t += columns b M^T ; columns v += columns t A^T
        Ntt = _mmt(Ttt, Ttb, M)
        Ntv = _xa(Ttv, Ttt, s0, s1, s2)
        Nvv = _xa(Tvv, Tvt, s0, s1, s2)
        # P'_bv = Pbv + Pbt A^T = (A Ptb)^T + Pbv = Tvb^T
        qt = n * self._qth
        qb = n * self._qb
        qv = n * self._qv
        return [
            Ntt[0] + qt, Ntt[1], Ntt[2], Ttb[0], Ttb[1], Ttb[2], Ntv[0], Ntv[1], Ntv[2],
            Ntt[4] + qt, Ntt[5], Ttb[3], Ttb[4], Ttb[5], Ntv[3], Ntv[4], Ntv[5],
            Ntt[8] + qt, Ttb[6], Ttb[7], Ttb[8], Ntv[6], Ntv[7], Ntv[8],
            bb[0] + qb, bb[1], bb[2], Tvb[0], Tvb[3], Tvb[6],
            bb[4] + qb, bb[5], Tvb[1], Tvb[4], Tvb[7],
            bb[8] + qb, Tvb[2], Tvb[5], Tvb[8],
            Nvv[0] + qv, Nvv[1], Nvv[2],
            Nvv[4] + qv, Nvv[5],
            Nvv[8] + qv,
        ]

    def _substep(self) -> None:
        P = self._propagate()
        dx = [0.0] * 9
        na, nm = self._nacc, self._nmag
        if na:
            inv = 1.0 / na
            r = self._racc * inv
            y1 = self._sux * inv  # u_x = dtheta_y
            y0 = -self._suy * inv  # -u_y = dtheta_x
            if y1 * y1 / (P[9] + r) + y0 * y0 / (P[0] + r) <= self._g2:  # innovation gate (2 dof)
                ph = [P[i] for i in _COL[1]]
                _update(P, dx, ph, y1, ph[1], r)
                ph = [P[i] for i in _COL[0]]
                _update(P, dx, ph, y0 - dx[0], ph[0], r)
                self.accel_used += na
                self._acc_streak = 0
            else:
                self.accel_innovation_rejected += 1
                self._acc_streak += 1
                if self._acc_streak >= self._acc_reset:  # lost: widen the tilt uncertainty, the gate opens
                    self._acc_streak = 0
                    self.accel_resets += 1
                    v = self.cfg.initial_tilt_std_rad ** 2
                    P[0] += v
                    P[9] += v
        if nm:
            y = self._decl - math.atan2(self._smy, self._smx)
            y = (y + math.pi) % _TWO_PI - math.pi
            h0, h1, h2 = self._hmag
            ph = [h0 * P[a] + h1 * P[b] + h2 * P[c] for a, b, c in _COL3]  # P H^T
            s = h0 * ph[0] + h1 * ph[1] + h2 * ph[2]
            _update(P, dx, ph, y - (h0 * dx[0] + h1 * dx[1] + h2 * dx[2]), s, self._rmag / nm)
            self.mag_used += nm
        yz = self.vz_innovation
        if yz is not None:
            ph = [P[i] for i in _COL[8]]
            _update(P, dx, ph, yz - dx[8], ph[8], self._rvz)
        fy = self._flow_y
        if fy is not None:
            self._fuse_flow(P, dx, fy)
        self.P = P
        self._ms = [0.0] * 9
        self._sax = self._say = self._saz = 0.0
        self._ntick = self._nacc = self._nmag = 0
        self._sux = self._suy = self._smx = self._smy = 0.0
        self._flow_y = None
        # fold the error into the nominal state: q <- Exp(dtheta) (x) q (world frame), b <- b + db, v <- v + dv
        hx, hy, hz = 0.5 * dx[0], 0.5 * dx[1], 0.5 * dx[2]
        a2 = hx * hx + hy * hy + hz * hz
        c = 1.0 - 0.5 * a2  # cos and sin/x to 2nd order; the quaternion is renormalised
        sn = 1.0 - a2 / 6.0
        hx *= sn
        hy *= sn
        hz *= sn
        qw, qx, qy, qz = self.qw, self.qx, self.qy, self.qz
        nw = c * qw - hx * qx - hy * qy - hz * qz
        nx = c * qx + hx * qw + hy * qz - hz * qy
        ny = c * qy - hx * qz + hy * qw + hz * qx
        nz = c * qz + hx * qy - hy * qx + hz * qw
        inv = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        qw, qx, qy, qz = nw * inv, nx * inv, ny * inv, nz * inv
        self.qw, self.qx, self.qy, self.qz = qw, qx, qy, qz
        self.R = dcm_from_quat(qw, qx, qy, qz)
        self.bx += dx[3]
        self.by += dx[4]
        self.bz += dx[5]
        self.vn += dx[6]
        self.vd += dx[8]
        self.ve += dx[7]

    def _fuse_flow(self, P: list[float], dx: list[float], f: tuple[float, ...]) -> None:
        """The two flow rows, gated together (2 dof); a long lock-out re-anchors the horizontal velocity."""
        y0, a0, a1, a2, c0, c1, c2, y1, b0, b1, b2, d0, d1, d2 = f
        r = self._rflow
        ph0 = [a0 * P[i0] + a1 * P[i1] + a2 * P[i2] + c0 * P[i6] + c1 * P[i7] + c2 * P[i8]
               for i0, i1, i2, i6, i7, i8 in _ROWS_TV]
        ph1 = [b0 * P[i0] + b1 * P[i1] + b2 * P[i2] + d0 * P[i6] + d1 * P[i7] + d2 * P[i8]
               for i0, i1, i2, i6, i7, i8 in _ROWS_TV]
        e0 = y0 - (a0 * dx[0] + a1 * dx[1] + a2 * dx[2] + c0 * dx[6] + c1 * dx[7] + c2 * dx[8])
        e1 = y1 - (b0 * dx[0] + b1 * dx[1] + b2 * dx[2] + d0 * dx[6] + d1 * dx[7] + d2 * dx[8])
        s0 = a0 * ph0[0] + a1 * ph0[1] + a2 * ph0[2] + c0 * ph0[6] + c1 * ph0[7] + c2 * ph0[8]
        s1 = b0 * ph1[0] + b1 * ph1[1] + b2 * ph1[2] + d0 * ph1[6] + d1 * ph1[7] + d2 * ph1[8]
        if not (e0 * e0 / (s0 + r) + e1 * e1 / (s1 + r) <= self._fg2):
            self.flow_innovation_rejected += 1
            self._flow_streak += 1
            if self._flow_streak < self._flow_reset:
                return
            # lost the velocity: decorrelate v_n, v_e and widen them to the innovation, then fuse this sample
            self._flow_streak = 0
            self.flow_resets += 1
            v = e0 * e0 + e1 * e1 + self.cfg.initial_velocity_std_m_s ** 2
            for j in (6, 7):
                for i in _COL[j]:
                    P[i] = 0.0
                P[_DIAG[j]] = v
            self._fuse_flow(P, dx, f)
            return
        self._flow_streak = 0
        self.flow_used += 1
        _update(P, dx, ph0, e0, s0, r)
        ph1 = [b0 * P[i0] + b1 * P[i1] + b2 * P[i2] + d0 * P[i6] + d1 * P[i7] + d2 * P[i8]
               for i0, i1, i2, i6, i7, i8 in _ROWS_TV]
        s1 = b0 * ph1[0] + b1 * ph1[1] + b2 * ph1[2] + d0 * ph1[6] + d1 * ph1[7] + d2 * ph1[8]
        e1 = y1 - (b0 * dx[0] + b1 * dx[1] + b2 * dx[2] + d0 * dx[6] + d1 * dx[7] + d2 * dx[8])
        _update(P, dx, ph1, e1, s1, r)

    # ------------------------------------------------------------------ outputs
    @property
    def flow_aided(self) -> bool:
        """A valid flow sample came within flow_timeout_s: the accelerometer tilt correction is off."""
        return self._k - self._k_flow <= self._flow_timeout

    @property
    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in rad, ZYX of FRD in NED, yaw in [-pi, pi]."""
        R = self.R
        s = -R[6]
        return (math.atan2(R[7], R[8]), math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)),
                math.atan2(R[3], R[0]))

    @property
    def bias(self) -> tuple[float, float, float]:
        return (self.bx, self.by, self.bz)

    @property
    def bias_std_rad_s(self) -> tuple[float, float, float]:
        P = self.P
        return (math.sqrt(P[_DIAG[3]]), math.sqrt(P[_DIAG[4]]), math.sqrt(P[_DIAG[5]]))

    @property
    def velocity_ned(self) -> tuple[float, float, float]:
        return (self.vn, self.ve, self.vd)

    @property
    def velocity_std_m_s(self) -> tuple[float, float, float]:
        P = self.P
        return tuple(math.sqrt(max(P[_DIAG[i]], 0.0)) for i in (6, 7, 8))  # type: ignore[return-value]

    @property
    def angle_std_rad(self) -> tuple[float, float, float]:
        """Standard deviations of (roll, pitch, yaw): the world-frame error covariance mapped to Euler errors,
        d(roll) = u_x / cos(pitch), d(pitch) = u_y, d(yaw) = dtheta_z + tan(pitch) u_x, u = Rz(-yaw) dth."""
        _, pitch, yaw = self.euler
        cy, sy = math.cos(yaw), math.sin(yaw)
        cp = max(math.cos(pitch), 1e-6)
        tp = math.sin(pitch) / cp
        J = ((cy / cp, sy / cp, 0.0), (-sy, cy, 0.0), (cy * tp, sy * tp, 1.0))
        P = self.P
        out = []
        for row in J:
            v = 0.0
            for i in range(3):
                for j in range(3):
                    v += row[i] * P[_COL[i][j]] * row[j]
            out.append(math.sqrt(max(v, 0.0)))
        return (out[0], out[1], out[2])

    def covariance(self) -> list[list[float]]:
        """The full 9x9 error covariance (dtheta, db, dv), for tests and diagnostics."""
        P = self.P
        return [[P[_COL[i][j]] for j in range(9)] for i in range(9)]

    @property
    def counters(self) -> dict[str, int]:
        return {"gyro_rejected": self.gyro_rejected, "accel_rejected": self.accel_rejected,
                "accel_gated": self.accel_gated, "accel_used": self.accel_used,
                "accel_innovation_rejected": self.accel_innovation_rejected,
                "accel_resets": self.accel_resets, "accel_flow_skipped": self.accel_flow_skipped,
                "mag_rejected": self.mag_rejected, "mag_gated": self.mag_gated, "mag_used": self.mag_used,
                "flow_used": self.flow_used, "flow_invalid": self.flow_invalid,
                "flow_rejected": self.flow_rejected, "flow_innovation_rejected": self.flow_innovation_rejected,
                "flow_resets": self.flow_resets}


# covariance: the 45 floats of the upper triangle of the symmetric 9x9, row by row
_U: dict[tuple[int, int], int] = {}
for _i in range(9):
    for _j in range(_i, 9):
        _U[(_i, _j)] = len(_U)
_COL = [[_U[(min(i, j), max(i, j))] for j in range(9)] for i in range(9)]  # column i of P as flat indices
_COL3 = [(_COL[0][a], _COL[1][a], _COL[2][a]) for a in range(9)]  # rows of P[:, 0:3]
_ROWS_TV = [(_COL[0][a], _COL[1][a], _COL[2][a], _COL[6][a], _COL[7][a], _COL[8][a]) for a in range(9)]
_DIAG = [_U[(i, i)] for i in range(9)]


def _block(r0: int, c0: int) -> list[int]:
    return [_COL[r0 + i][c0 + j] for i in range(3) for j in range(3)]


_B_TT, _B_TB, _B_TV = _block(0, 0), _block(0, 3), _block(0, 6)
_B_BB, _B_BV, _B_VV = _block(3, 3), _block(3, 6), _block(6, 6)


# 3x3 blocks as row-major 9-lists; each helper returns c + (product), so no separate additions
def _tr(a: list[float]) -> list[float]:
    return [a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]]


def _mm(c: list[float], a: list[float], b: list[float]) -> list[float]:
    """c + a b."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = c
    return [c0 + a0 * b0 + a1 * b3 + a2 * b6, c1 + a0 * b1 + a1 * b4 + a2 * b7, c2 + a0 * b2 + a1 * b5 + a2 * b8,
            c3 + a3 * b0 + a4 * b3 + a5 * b6, c4 + a3 * b1 + a4 * b4 + a5 * b7, c5 + a3 * b2 + a4 * b5 + a5 * b8,
            c6 + a6 * b0 + a7 * b3 + a8 * b6, c7 + a6 * b1 + a7 * b4 + a8 * b7, c8 + a6 * b2 + a7 * b5 + a8 * b8]


def _mmt(c: list[float], a: list[float], b: list[float]) -> list[float]:
    """c + a b^T."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = c
    return [c0 + a0 * b0 + a1 * b1 + a2 * b2, c1 + a0 * b3 + a1 * b4 + a2 * b5, c2 + a0 * b6 + a1 * b7 + a2 * b8,
            c3 + a3 * b0 + a4 * b1 + a5 * b2, c4 + a3 * b3 + a4 * b4 + a5 * b5, c5 + a3 * b6 + a4 * b7 + a5 * b8,
            c6 + a6 * b0 + a7 * b1 + a8 * b2, c7 + a6 * b3 + a7 * b4 + a8 * b5, c8 + a6 * b6 + a7 * b7 + a8 * b8]


def _ax(c: list[float], b: list[float], s0: float, s1: float, s2: float) -> list[float]:
    """c + A b with A = -[s]x: every column of b crossed with s."""
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = c
    return [c0 + b3 * s2 - b6 * s1, c1 + b4 * s2 - b7 * s1, c2 + b5 * s2 - b8 * s1,
            c3 + b6 * s0 - b0 * s2, c4 + b7 * s0 - b1 * s2, c5 + b8 * s0 - b2 * s2,
            c6 + b0 * s1 - b3 * s0, c7 + b1 * s1 - b4 * s0, c8 + b2 * s1 - b5 * s0]


def _xa(c: list[float], b: list[float], s0: float, s1: float, s2: float) -> list[float]:
    """c + b A^T with A = -[s]x (A^T = [s]x): every row of b crossed with s."""
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
    c0, c1, c2, c3, c4, c5, c6, c7, c8 = c
    return [c0 + b1 * s2 - b2 * s1, c1 + b2 * s0 - b0 * s2, c2 + b0 * s1 - b1 * s0,
            c3 + b4 * s2 - b5 * s1, c4 + b5 * s0 - b3 * s2, c5 + b3 * s1 - b4 * s0,
            c6 + b7 * s2 - b8 * s1, c7 + b8 * s0 - b6 * s2, c8 + b6 * s1 - b7 * s0]


def _update(P: list[float], dx: list[float], ph: list[float], e: float, hph: float, r: float) -> None:
    """Sequential scalar Kalman update in place: ph = P H^T, e = the innovation (measurement - H x_est - H dx),
    hph = H P H^T, r = the measurement variance. P -= ph ph^T / s written out: a loop over the 45 index pairs
    costs twice as much in CPython."""
    s = hph + r
    if not (s > 0.0) or e != e:
        return
    si = 1.0 / s
    g = e * si
    dx[:] = [d + v * g for d, v in zip(dx, ph)]  # noqa: B905 (both 9 long; strict= costs in CPython)
    q0, q1, q2, q3, q4, q5, q6, q7, q8 = ph
    k0, k1, k2, k3, k4, k5, k6, k7, k8 = [v * si for v in ph]
    P[:] = [
        P[0] - k0 * q0, P[1] - k0 * q1, P[2] - k0 * q2, P[3] - k0 * q3, P[4] - k0 * q4, P[5] - k0 * q5,
        P[6] - k0 * q6, P[7] - k0 * q7, P[8] - k0 * q8,
        P[9] - k1 * q1, P[10] - k1 * q2, P[11] - k1 * q3, P[12] - k1 * q4, P[13] - k1 * q5, P[14] - k1 * q6,
        P[15] - k1 * q7, P[16] - k1 * q8,
        P[17] - k2 * q2, P[18] - k2 * q3, P[19] - k2 * q4, P[20] - k2 * q5, P[21] - k2 * q6, P[22] - k2 * q7,
        P[23] - k2 * q8,
        P[24] - k3 * q3, P[25] - k3 * q4, P[26] - k3 * q5, P[27] - k3 * q6, P[28] - k3 * q7, P[29] - k3 * q8,
        P[30] - k4 * q4, P[31] - k4 * q5, P[32] - k4 * q6, P[33] - k4 * q7, P[34] - k4 * q8,
        P[35] - k5 * q5, P[36] - k5 * q6, P[37] - k5 * q7, P[38] - k5 * q8,
        P[39] - k6 * q6, P[40] - k6 * q7, P[41] - k6 * q8,
        P[42] - k7 * q7, P[43] - k7 * q8,
        P[44] - k8 * q8,
    ]
