"""Altitude Kalman filter: sonar + barometer + vertical acceleration, innovation-gated. Pure Python floats.

State x = [h (m, up), v (m/s, up), ba (m/s^2, accelerometer bias along up), bb (m, barometer offset)]:
    h' = v,   v' = a_up - ba + w_a,   ba' = w_ba,   bb' = w_bb
a_up = -((R a)_z + g) is the accelerometer's specific force rotated to NED by the attitude estimate, plus
gravity, sign flipped to "up". The state is propagated every tick (exact for a constant input over the tick);
the covariance lazily, over the time T elapsed since its last propagation, whenever a measurement arrives or a
sigma is read: Phi(T) = [[1, T, -T^2/2, 0], [0, 1, -T, 0], [0, 0, 1, 0], [0, 0, 0, 1]] and the continuous
white-noise Q(T), which compose exactly, so reading sigmas never changes the result. Noise densities: w_a from
accel_noise_m_s2 read as a per-sample (one tick) std, q_a = accel_noise^2 dt; w_ba = accel_bias_rw_m_s3 and
w_bb = baro_bias_rw_m_s, both read as random-walk densities (per sqrt(s)).

Measurements (sequential scalar updates, P stored as the 10 floats of its upper triangle):
- sonar, only when flagged valid: z = distance * cos(roll) cos(pitch), H = [1, 0, 0, 0], R = sonar_noise^2.
- barometer: z = pressure_to_altitude_m(p, p0), H = [1, 0, 0, 1], R = baro_noise^2. The offset bb (pressure
  bias and p0 mismatch, in metres) is initialised at the first baro sample as z - h, with the covariance that
  goes with it (P_bb = P_hh + R, P_bx = -P_hx).
Each is gated: the normalised innovation squared y^2 / S above gate_sigma^2 (chi-square, 1 dof) is rejected
and counted. Lock-out guard: after `sonar_reset_after` consecutive sonar rejections that agree with each other
(each within sonar_reset_step_m of the previous one: a burst of outliers does not, a true altitude the state
lost track of does; a disagreeing one restarts the count) the altitude is
re-anchored on the sonar (h = z, its cross-covariances dropped, the baro offset re-initialised at the next
baro sample); after `baro_reset_after` consecutive baro rejections the baro offset is re-initialised.
Both are counted.
Without valid sonar, the filter coasts on baro + accel (the offset bb was learnt while the sonar was valid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

_ISA_K = 2.25577e-5  # 1/m
_ISA_N = 5.25588
_ISA_INV_N = 1.0 / _ISA_N


def pressure_to_altitude_m(p_pa: float, p0_pa: float) -> float:
    """Standard atmosphere, the inverse of p = p0 (1 - 2.25577e-5 h)^5.25588 (h in m above the p0 level)."""
    return (1.0 - (p_pa / p0_pa) ** _ISA_INV_N) / _ISA_K


@dataclass(frozen=True)
class AltitudeConfig:
    """estimator.altitude keys (first six), then fixed design values (not in the config file)."""

    accel_noise_m_s2: float = 0.2
    accel_bias_rw_m_s3: float = 2.0e-3
    sonar_noise_m: float = 0.01
    baro_noise_m: float = 0.2
    baro_bias_rw_m_s: float = 0.02
    gate_sigma: float = 4.0
    initial_altitude_m: float = 0.0  # used when the first sample has no valid sonar: assumed landed
    initial_altitude_std_m: float = 0.1
    initial_velocity_std_m_s: float = 0.1
    initial_accel_bias_std_m_s2: float = 0.1
    sonar_reset_after: int = 10  # consecutive gated sonar samples before re-anchoring (0.2 s at 50 Hz)
    sonar_reset_step_m: float = 0.1  # ... each within this of the previous (2 m/s at 50 Hz + noise)
    baro_reset_after: int = 25  # consecutive gated baro samples before re-initialising the offset
    sonar_min_cos_tilt: float = 0.3  # no sonar fusion beyond ~72 deg of tilt
    pressure_min_pa: float = 1.0e4  # outside [min, max]: an absurd sample
    pressure_max_pa: float = 2.0e5
    sonar_max_m: float = 100.0

    CONFIG_KEYS = ("accel_noise_m_s2", "accel_bias_rw_m_s3", "sonar_noise_m", "baro_noise_m",
                   "baro_bias_rw_m_s", "gate_sigma")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> AltitudeConfig:
        names = {f.name: f for f in fields(cls)}
        kw: dict[str, Any] = {}
        for k, v in d.items():
            if k not in names:
                raise ValueError(f"estimator.altitude: unknown key {k!r}")
            kw[k] = int(v) if k in ("sonar_reset_after", "baro_reset_after") else float(v)
        return cls(**kw)


class AltitudeFilter:
    """4-state altitude KF. `initialize`, then per tick `predict(a_up)` and, when present, `update_sonar`,
    `update_baro`. Public counters: sonar_used / sonar_rejected (gate) / sonar_invalid (flag or absurd) /
    sonar_resets, baro_used / baro_rejected / baro_invalid / baro_resets."""

    __slots__ = (
        "cfg", "p0", "dt", "initialized", "h", "v", "ba", "bb", "P", "_nt", "_qa", "_qab", "_qbb",
        "_rs", "_rb", "_g2", "_bb_ready", "_sonar_streak", "_baro_streak", "last_sonar_nis", "last_baro_nis",
        "_streak_z",
        "sonar_used", "sonar_rejected", "sonar_invalid", "sonar_resets",
        "baro_used", "baro_rejected", "baro_invalid", "baro_resets",
    )

    def __init__(self, cfg: AltitudeConfig, p0_pa: float = 101325.0, dt_s: float = 0.005) -> None:
        self.cfg = cfg
        self.p0 = float(p0_pa)
        self.dt = float(dt_s)
        self._qa = cfg.accel_noise_m_s2 ** 2 * self.dt
        self._qab = cfg.accel_bias_rw_m_s3 ** 2
        self._qbb = cfg.baro_bias_rw_m_s ** 2
        self._rs = cfg.sonar_noise_m ** 2
        self._rb = cfg.baro_noise_m ** 2
        self._g2 = cfg.gate_sigma ** 2
        self.reset()

    def reset(self) -> None:
        self.initialized = False
        self.h = self.v = self.ba = self.bb = 0.0
        self.P = [0.0] * 10
        self._nt = 0
        self._bb_ready = False
        self._sonar_streak = self._baro_streak = 0
        self._streak_z = 0.0
        self.last_sonar_nis = self.last_baro_nis = 0.0
        self.sonar_used = self.sonar_rejected = self.sonar_invalid = self.sonar_resets = 0
        self.baro_used = self.baro_rejected = self.baro_invalid = self.baro_resets = 0

    def initialize(self, altitude_m: float | None = None, vz_m_s: float = 0.0, accel_bias_m_s2: float = 0.0,
                   baro_offset_m: float | None = None, altitude_std_m: float | None = None,
                   vz_std_m_s: float | None = None, accel_bias_std_m_s2: float | None = None,
                   baro_offset_std_m: float = 1.0) -> None:
        """Start from a given state. baro_offset_m None: learnt from the first barometer sample."""
        c = self.cfg
        hs = c.initial_altitude_std_m if altitude_std_m is None else altitude_std_m
        vs = c.initial_velocity_std_m_s if vz_std_m_s is None else vz_std_m_s
        bs = c.initial_accel_bias_std_m_s2 if accel_bias_std_m_s2 is None else accel_bias_std_m_s2
        self.h = c.initial_altitude_m if altitude_m is None else float(altitude_m)
        self.v = float(vz_m_s)
        self.ba = float(accel_bias_m_s2)
        self.P = [hs * hs, 0.0, 0.0, 0.0, vs * vs, 0.0, 0.0, bs * bs, 0.0, baro_offset_std_m ** 2]
        self._bb_ready = baro_offset_m is not None
        self.bb = float(baro_offset_m) if baro_offset_m is not None else 0.0
        self._nt = 0
        self._sonar_streak = self._baro_streak = 0
        self.initialized = True

    # ------------------------------------------------------------------ every tick
    def predict(self, a_up_m_s2: float) -> None:
        """Propagate the state over one tick with the measured vertical acceleration (finite, m/s^2 up)."""
        dt = self.dt
        a = a_up_m_s2 - self.ba
        self.h += (self.v + 0.5 * a * dt) * dt
        self.v += a * dt
        self._nt += 1

    def _propagate_cov(self) -> None:
        n = self._nt
        if n == 0:
            return
        self._nt = 0
        T = n * self.dt
        c = -0.5 * T * T
        d = -T
        phh, phv, pha, phb, pvv, pva, pvb, paa, pab, pbb = self.P
        # A = Phi P (rows h and v change)
        ahh = phh + T * phv + c * pha
        ahv = phv + T * pvv + c * pva
        aha = pha + T * pva + c * paa
        ahb = phb + T * pvb + c * pab
        avv = pvv + d * pva
        ava = pva + d * paa
        avb = pvb + d * pab
        # P' = A Phi^T, plus Q(T)
        qa, qab = self._qa, self._qab
        T2 = T * T
        T3 = T2 * T
        self.P = [
            ahh + T * ahv + c * aha + qa * T3 / 3.0 + qab * T2 * T3 / 20.0,
            ahv + d * aha + qa * T2 / 2.0 + qab * T2 * T2 / 8.0,
            aha - qab * T3 / 6.0,
            ahb,
            avv + d * ava + qa * T + qab * T3 / 3.0,
            ava - qab * T2 / 2.0,
            avb,
            paa + qab * T,
            pab,
            pbb + self._qbb * T,
        ]

    def _fuse(self, y: float, with_bb: bool, r: float) -> float:
        """Gated scalar update, H = [1, 0, 0, with_bb]. Returns the normalised innovation squared; the
        update is applied only when it is inside the gate."""
        P = self.P
        phh, phv, pha, phb, pvv, pva, pvb, paa, pab, pbb = P
        if with_bb:
            k0, k1, k2, k3 = phh + phb, phv + pvb, pha + pab, phb + pbb  # P H^T
        else:
            k0, k1, k2, k3 = phh, phv, pha, phb
        s = (k0 + k3 if with_bb else k0) + r
        nis = y * y / s
        if not (nis <= self._g2):
            return nis
        i = 1.0 / s
        e = y * i
        self.h += k0 * e
        self.v += k1 * e
        self.ba += k2 * e
        self.bb += k3 * e
        self.P = [phh - k0 * k0 * i, phv - k0 * k1 * i, pha - k0 * k2 * i, phb - k0 * k3 * i,
                  pvv - k1 * k1 * i, pva - k1 * k2 * i, pvb - k1 * k3 * i,
                  paa - k2 * k2 * i, pab - k2 * k3 * i, pbb - k3 * k3 * i]
        return nis

    def update_sonar(self, distance_m: float, valid: bool, cos_tilt: float) -> bool:
        """Sonar distance along body down; cos_tilt = cos(roll) cos(pitch) of the attitude estimate."""
        c = self.cfg
        if not valid or not (0.0 <= distance_m <= c.sonar_max_m) or not (cos_tilt >= c.sonar_min_cos_tilt):
            self.sonar_invalid += 1
            self._sonar_streak = 0  # the lock-out counts rejections in a row, not isolated outliers
            return False
        self._propagate_cov()
        z = distance_m * cos_tilt
        nis = self._fuse(z - self.h, False, self._rs)
        self.last_sonar_nis = nis
        if nis <= self._g2:
            self.sonar_used += 1
            self._sonar_streak = 0
            return True
        self.sonar_rejected += 1
        if self._sonar_streak and not (-c.sonar_reset_step_m <= z - self._streak_z <= c.sonar_reset_step_m):
            self._sonar_streak = 0  # rejected samples that disagree with each other: outliers, not a lost state
        self._streak_z = z
        self._sonar_streak += 1
        if self._sonar_streak >= c.sonar_reset_after:  # lock-out: the state, not the sonar, is wrong
            self._sonar_streak = 0
            self.sonar_resets += 1
            P = self.P
            self.h = z
            self.P = [self._rs, 0.0, 0.0, 0.0, P[4], P[5], P[6], P[7], P[8], P[9]]
            self._bb_ready = False
        return False

    def update_landed(self, noise_m: float = 0.01) -> None:
        """Landed constraint (as PX4's land detector gives its EKF): the vehicle rests on the ground, so the
        altitude is 0. Keeps a disarmed vehicle's estimate from wandering on baro noise while the sonar is
        below its minimum range; a far-off estimate is re-anchored at 0."""
        self._propagate_cov()
        if self._fuse(-self.h, False, noise_m * noise_m) > self._g2:
            self.h = 0.0
            self.v = 0.0

    def update_baro(self, pressure_pa: float) -> bool:
        c = self.cfg
        if not (c.pressure_min_pa <= pressure_pa <= c.pressure_max_pa):  # False for NaN
            self.baro_invalid += 1
            return False
        self._propagate_cov()
        z = pressure_to_altitude_m(pressure_pa, self.p0)
        if not self._bb_ready:
            self._init_baro_offset(z)
            self.baro_used += 1
            return True
        nis = self._fuse(z - self.h - self.bb, True, self._rb)
        self.last_baro_nis = nis
        if nis <= self._g2:
            self.baro_used += 1
            self._baro_streak = 0
            return True
        self.baro_rejected += 1
        self._baro_streak += 1
        if self._baro_streak >= c.baro_reset_after:
            self._baro_streak = 0
            self.baro_resets += 1
            self._init_baro_offset(z)
        return False

    def _init_baro_offset(self, z: float) -> None:
        phh, phv, pha, _, pvv, pva, _, paa, _, _ = self.P
        self.bb = z - self.h
        self.P = [phh, phv, pha, -phh, pvv, pva, -phv, paa, -pha, phh + self._rb]
        self._bb_ready = True

    # ------------------------------------------------------------------ outputs
    def _cov(self) -> list[float]:
        self._propagate_cov()
        return self.P

    @property
    def altitude_std_m(self) -> float:
        return math.sqrt(max(self._cov()[0], 0.0))

    @property
    def vz_std_m_s(self) -> float:
        return math.sqrt(max(self._cov()[4], 0.0))

    @property
    def accel_bias_std_m_s2(self) -> float:
        return math.sqrt(max(self._cov()[7], 0.0))

    @property
    def baro_offset_std_m(self) -> float:
        return math.sqrt(max(self._cov()[9], 0.0))

    @property
    def counters(self) -> dict[str, int]:
        return {"sonar_used": self.sonar_used, "sonar_rejected": self.sonar_rejected,
                "sonar_invalid": self.sonar_invalid, "sonar_resets": self.sonar_resets,
                "baro_used": self.baro_used, "baro_rejected": self.baro_rejected,
                "baro_invalid": self.baro_invalid, "baro_resets": self.baro_resets}
