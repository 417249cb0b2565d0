"""Mixer: channel inputs (u_z, u_phi, u_theta, u_psi) <-> rotor speeds, eq. (4) as `vehicle.py` defines it.

Forward (eq. 4), with S_i = w_i^2:
    u_z = kt (S1+S2+S3+S4), u_phi = kt (S1+S2-S3-S4), u_theta = kt (-S1+S2+S3-S4), u_psi = kd (S1-S2+S3-S4)
Inverse, with T = u_z/kt, R = u_phi/kt, P = u_theta/kt, Y = u_psi/kd:
    S1 = (T+R-P+Y)/4, S2 = (T+R+P-Y)/4, S3 = (T-R+P+Y)/4, S4 = (T-R-P-Y)/4
(The levers arm_m / yaw_arm_m belong to the channel model b_i, not to the mixer.)

Desaturation, when the demand does not fit in [w_min^2, w_max^2] (priority as PX4's multirotor mixer: roll and
pitch first, then thrust, yaw given up first). Everything is linear in S. Rotors 1, 3 carry +yaw and the
roll/pitch terms +-a, rotors 2, 4 carry -yaw and +-b (a = (R-P)/4, b = (R+P)/4), so with the collective c
and the yaw term Y the pair sums P = c + Y and Q = c - Y must satisfy P in [S_min+|a|, S_max-|a|],
Q in [S_min+|b|, S_max-|b|]. Hence:
  1. roll/pitch: if max(|a|, |b|) > (S_max - S_min)/2 they are scaled together (roll:pitch ratio kept);
  2. thrust: c stays at the demand if some yaw between 0 and the demanded yaw fits, else c moves to the
     nearest collective that fits with such a yaw (less thrust near w_max, more near w_min);
  3. yaw: with c fixed, Y is the fitting value between 0 and the demand closest to the demand.
A thrust demand u_z <= 0 gives every rotor w_min (armed idle).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from asmc_link.common.vehicle import VehicleParams

_REL_TOL = 1e-12  # rounding allowance of the fit tests, relative to w_max^2


class MixResult(NamedTuple):
    w: tuple[float, float, float, float]  # rotor speeds, rad/s, inside [w_min, w_max]
    achieved: tuple[float, float, float, float]  # channels the speeds give, eq. (4)
    saturated: bool  # True when the demand could not be met exactly


class Mixer:
    """Inverse and forward eq. (4) for one vehicle's kt, kd and speed limits."""

    def __init__(self, params: VehicleParams) -> None:
        self.params = params
        self._kt = params.kt_n_s2
        self._kd = params.kd_n_m_s2
        self._inv_kt4 = 0.25 / params.kt_n_s2
        self._inv_kd4 = 0.25 / params.kd_n_m_s2
        self.w_min = params.w_min_rad_s
        self.w_max = params.w_max_rad_s
        self._smin = params.w_min_rad_s ** 2
        self._smax = params.w_max_rad_s ** 2
        self._tol = _REL_TOL * self._smax
        self.last: MixResult | None = None

    def channels(self, w) -> tuple[float, float, float, float]:
        """Eq. (4): (u_z, u_phi, u_theta, u_psi) of rotor speeds (w1, w2, w3, w4)."""
        w1, w2, w3, w4 = w
        s1, s2, s3, s4 = w1 * w1, w2 * w2, w3 * w3, w4 * w4
        kt = self._kt
        return (kt * (s1 + s2 + s3 + s4), kt * (s1 + s2 - s3 - s4), kt * (-s1 + s2 + s3 - s4),
                self._kd * (s1 - s2 + s3 - s4))

    def motor_speeds(self, u_sat) -> tuple[float, float, float, float]:
        """Rotor speeds for the channel demands (see `mix`); the full result is kept in `self.last`."""
        return self.mix(u_sat).w

    def mix(self, u_sat) -> MixResult:
        """Inverse eq. (4) with the desaturation priority of the module docstring."""
        uz, uphi, uth, upsi = u_sat
        smin = self._smin
        smax = self._smax
        tol = self._tol
        if uz <= 0.0:  # armed idle
            w = self.w_min
            achieved = self.channels((w, w, w, w))
            res = MixResult((w, w, w, w), achieved,
                            achieved[0] != uz or uphi != 0.0 or uth != 0.0 or upsi != 0.0)
            self.last = res
            return res
        c = uz * self._inv_kt4  # collective per rotor, demanded
        rr = uphi * self._inv_kt4
        pp = uth * self._inv_kt4
        y = upsi * self._inv_kd4  # yaw per rotor, demanded
        a = rr - pp  # rotor 1: +a, rotor 3: -a
        bb = rr + pp  # rotor 2: +bb, rotor 4: -bb
        pa = abs(a)
        pb = abs(bb)
        half = 0.5 * (smax - smin)
        sat = False
        big = pa if pa > pb else pb
        if big > half + tol:  # 1. roll/pitch cannot fit even alone: scale both
            k = half / big
            a *= k
            bb *= k
            pa *= k
            pb *= k
            sat = True
        pa_lo = smin + pa  # P = c + Y range
        pa_hi = smax - pa
        qb_lo = smin + pb  # Q = c - Y range
        qb_hi = smax - pb
        ys_lo = y if y < 0.0 else 0.0  # allowed yaw: between 0 and the demand
        ys_hi = y if y > 0.0 else 0.0
        lo = max(pa_lo - c, c - qb_hi, ys_lo)  # yaw that fits with the demanded collective
        hi = min(pa_hi - c, c - qb_lo, ys_hi)
        if lo <= hi + tol:  # 3. thrust kept; yaw reduced if it must
            yy = y if y < hi else hi
            if yy < lo:
                yy = lo
            if yy != y and abs(yy - y) > tol:
                sat = True
            else:
                yy = y
        else:  # 2. thrust shifted to the nearest collective that fits with some yaw in [0, demand]
            yf_lo = max(0.5 * (pa_lo - qb_hi), ys_lo)
            yf_hi = min(0.5 * (pa_hi - qb_lo), ys_hi)
            y_up = min(max(0.5 * (pb - pa), yf_lo), yf_hi)  # maximises min(pa_hi - Y, qb_hi + Y)
            c_max = min(pa_hi - y_up, qb_hi + y_up)
            y_dn = min(max(0.5 * (pa - pb), yf_lo), yf_hi)  # minimises max(pa_lo - Y, qb_lo + Y)
            c_min = max(pa_lo - y_dn, qb_lo + y_dn)
            if c > c_max:
                c = c_max
                yy = y_up
            elif c < c_min:
                c = c_min
                yy = y_dn
            else:  # only reached through rounding: keep c, nearest fitting yaw
                yy = min(max(y, max(pa_lo - c, c - qb_hi)), min(pa_hi - c, c - qb_lo))
            sat = True
        y = yy
        # the final clip only removes rounding (the steps above already fit)
        s1 = min(max(c + a + y, smin), smax)
        s2 = min(max(c + bb - y, smin), smax)
        s3 = min(max(c - a + y, smin), smax)
        s4 = min(max(c - bb - y, smin), smax)
        kt = self._kt
        res = MixResult((math.sqrt(s1), math.sqrt(s2), math.sqrt(s3), math.sqrt(s4)),
                        (kt * (s1 + s2 + s3 + s4), kt * (s1 + s2 - s3 - s4), kt * (-s1 + s2 + s3 - s4),
                         self._kd * (s1 - s2 + s3 - s4)), sat)
        self.last = res
        return res
