"""Adaptive backstepping fast terminal sliding-mode controller ('fts'): the paper's comparison baseline [13].

[13] M. Labbadi, M. Cherkaoui, "Robust adaptive backstepping fast terminal sliding mode controller for
uncertain quadrotor UAV", Aerospace Science and Technology 93 (2019) 105306.

SOURCE: the full text of [13] could not be found (searched: documentation, web pages, code; no preprint, no
implementation). What follows is a RECONSTRUCTION of the standard adaptive backstepping fast terminal SMC
that the title names, not [13]'s printed equations; no equation numbers of [13] are cited because none were
seen. Every choice below is ours.

Per channel i in (z, phi, theta, psi), on the same channel model as the ASMC (`control/model.py`, eq. (5)-(6)
of Sidi Brahim et al.): x1' = x2, x2' = f_i(chi) + b_i(chi) u_i + d_i, |d_i| <= D_i unknown.

  (B1) backstepping error            z1 = x1 - x1d                   (yaw: wrapped to [-pi, pi])
  (B2) virtual control               alpha1 = x1d' - c1 z1,    z2 = x2 - alpha1 = z1' + c1 z1
  (B3) fast terminal surface         s = z2 + a z1 + b sig(z1)
       with sig(z1) = |z1|^q sign(z1), 0 < q < 1, made non-singular (see N below)
  (B4) control law, from V = z1^2/2 + s^2/2 + (rho - D)^2 / (2 gamma):
       u = ( -f + x1d'' - (c1 + a + b sig'(z1)) z1' - z1 - k1 s - k2 |s|^r sign(s) - rho sw(s) ) / b_i
       so that s' = -z1 - k1 s - k2 |s|^r sign(s) - rho sw(s) + d  (the -z1 cancels the z1 s cross term of
       V', z1' = s - (c1 + a) z1 - b sig(z1)); k2 |s|^r sign(s), 0 < r < 1, is the fast terminal
       (power-rate) reaching term.
  (B5) adaptive estimate of the disturbance bound D (explicit Euler, acting from the next tick):
       rho' = gamma (|s| - sigma rho),  rho >= 0.
       sigma = 0 is the textbook law rho' = gamma |s|; it never stops growing with tanh switching, noise or
       a saturated actuator (|s| never reaches 0), so sigma > 0 (sigma-modification / leakage) bounds it
       at rho <= max|s| / sigma.
  (B6) u_sat = g(u) with the project's saturation model (eq. (7) or (8)); Delta u = u - g(u). [13] has no
       anti-windup; none is added.

N (singularity): sig'(z1) = q |z1|^(q-1) is infinite at z1 = 0. Inside |z1| < eps, sig is replaced by the
  C1 continuation sig(z1) = l1 z1 + l2 z1 |z1|, l1 = (2 - q) eps^(q-1), l2 = (q - 1) eps^(q-2) (same value and
  slope at |z1| = eps), so sig'(z1) <= (2 - q) eps^(q-1) everywhere and sig'(0) = l1 is finite.
Switching sw(s): 'sign' or tanh(s / boundary_layer) (as in `asmc.py`).
Units: s, z2 in the channel's rate units; rho in acceleration units (m/s^2 or rad/s^2).
Output: delta1 = delta2 = 0, s = the fast terminal surface, gain = rho used this tick.

Gains (YAML controller.fts.channels.<ch>; [13]'s values are not known): chosen by a random search (about 900
flights of paper-study in one process, `gcs/session/inprocess.py`, the last 400 on the real estimator) minimising
RMSE(z) + sum of the attitude RMSEs with no divergence and no ground contact, the same objective and a comparable effort
as the 'pid' baseline. Fixed by hand: q = 0.6, r = 0.5, eps = 0.01, switching tanh. What the search
settled on, and why it is plausible:
  - surface slopes c1 + a bounded by the authority: on s = 0 a step of size E needs a deceleration of about
    (c1 + a)^2 E, so phi/theta (2.6 rad/s^2 with the 1.5x plant inertia, minus the 0.7 disturbance) get
    c1 + a = 1.45 and yaw (0.15 rad/s^2) 0.4; larger slopes overshoot under saturation and then cost altitude;
  - a small leakage sigma (0.005 .. 0.08) with a fast gamma: rho has to stay near the lumped disturbance
    (on z the 0.7 m/s^2 sine plus about 0.8 m/s^2 that the tanh saturation model withholds at hover; rho_z
    averages 0.6 .. 1.1 m/s^2 over the study, k1 s does the rest); a large sigma keeps rho near
    |s| / sigma, small, and the altitude then rides the disturbance (+-8 cm);
  - k1 s does most of the work inside the boundary layer; k2 |s|^r adds the finite-time reaching.
The channel has no integral action: hover-short sits about 9 mm low (the tanh saturation's deficit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from asmc_link.common.vehicle import CHANNELS, VehicleParams
from asmc_link.onboard.control.base import ControlOutput, Estimate, Reference
from asmc_link.onboard.control.gains import (
    ChannelController,
    ChannelGains,
    SwitchedConfig,
    tracking,
)

_ZEROS = (0.0, 0.0, 0.0, 0.0)


def terminal(z1: float, q: float, eps: float) -> tuple[float, float]:
    """(sig(z1), sig'(z1)) of the non-singular terminal term N: |z1|^q sign(z1) outside |z1| < eps, the C1
    continuation l1 z1 + l2 z1 |z1| inside. Both finite for every finite z1, z1 = 0 included."""
    a = abs(z1)
    if a >= eps:
        p = a ** q
        return (p if z1 > 0.0 else -p), q * p / a
    l1 = (2.0 - q) * eps ** (q - 1.0)
    l2 = (q - 1.0) * eps ** (q - 2.0)
    return l1 * z1 + l2 * z1 * a, l1 + 2.0 * l2 * a


def _check(owner: object, positive: tuple[str, ...], nonneg: tuple[str, ...], open01: tuple[str, ...]) -> None:
    name = type(owner).__name__
    for n in positive + nonneg + open01:
        v = getattr(owner, n)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise ValueError(f"{name}.{n} must be a finite number, got {v!r}")
    for n in positive:
        if getattr(owner, n) <= 0.0:
            raise ValueError(f"{name}.{n} must be > 0, got {getattr(owner, n)!r}")
    for n in nonneg:
        if getattr(owner, n) < 0.0:
            raise ValueError(f"{name}.{n} must be >= 0, got {getattr(owner, n)!r}")
    for n in open01:
        if not 0.0 < getattr(owner, n) < 1.0:
            raise ValueError(f"{name}.{n} must be in (0, 1), got {getattr(owner, n)!r}")


@dataclass(frozen=True)
class FTSChannelGains(ChannelGains):
    """One channel's gains (YAML controller.fts.channels.<ch>); equation tags as in the module docstring."""

    c1: float  # backstepping gain of the virtual control (B2), 1/s
    a: float  # linear gain of the surface (B3), 1/s
    b: float  # terminal gain of the surface (B3)
    q: float  # terminal exponent (B3), 0 < q < 1
    k1: float  # linear reaching gain (B4), 1/s
    k2: float  # power-rate reaching gain (B4)
    r: float  # power-rate exponent (B4), 0 < r < 1
    gamma: float  # adaptation rate (B5); 0 freezes rho at rho0
    sigma: float  # leakage of the adaptation (B5), 1/(channel rate unit); 0 = textbook law
    rho0: float  # rho(0), acceleration units
    eps: float  # half-width of the non-singular region of the terminal term (N), channel units
    boundary_layer: float  # width of tanh(s / boundary_layer) when switching is 'tanh'

    def __post_init__(self) -> None:
        _check(self, positive=("a", "b", "eps", "boundary_layer"),
               nonneg=("c1", "k1", "k2", "gamma", "sigma", "rho0"), open01=("q", "r"))


@dataclass(frozen=True)
class FTSConfig(SwitchedConfig):
    """YAML controller.fts: the switching function and the four channels' gains."""

    GAINS = FTSChannelGains


class FTS(ChannelController):
    """Four-channel adaptive backstepping fast terminal SMC (reconstruction of [13]). Implements `Controller`;
    same gain get/set interface as `ASMC`."""

    def __init__(self, nominal: VehicleParams, gains: FTSConfig, saturation: str = "tanh") -> None:
        super().__init__(nominal, gains.channels, saturation, gains.switching)

    def _refresh(self, i: int) -> None:
        g = self.gains[CHANNELS[i]]
        self._k[i] = (g.c1, g.a, g.b, g.q, g.k1, g.k2, g.r, g.gamma, g.sigma, g.eps, 1.0 / g.boundary_layer)

    # --- Controller protocol ---
    def reset(self) -> None:
        """rho = rho0 on every channel."""
        self._rho = [self.gains[ch].rho0 for ch in CHANNELS]

    def step(self, est: Estimate, ref: Reference, wbar_rad_s: float, dt_s: float) -> ControlOutput:
        f, bb = self._model.f_b(est, wbar_rad_s)
        err, x2 = tracking(est, ref)
        rhos, ks, umaxs = self._rho, self._k, self._umax
        sw_tanh = self._sw_tanh
        hard = self.saturation != "tanh"  # eq. (7) for hard, paper, delivered
        tanh = math.tanh
        uo = [0.0] * 4
        go = [0.0] * 4
        duo = [0.0] * 4
        so = [0.0] * 4
        po = [0.0] * 4
        for i in range(4):
            c1, a, b, q, k1, k2, r, gamma, sigma, eps, inv_bl = ks[i]
            rf = ref[i]
            z1 = err[i]  # (B1)
            z1dot = x2[i] - rf[1]
            sig, dsig = terminal(z1, q, eps)  # (N)
            s = z1dot + c1 * z1 + a * z1 + b * sig  # (B2)-(B3): z2 + a z1 + b sig(z1)
            rho = rhos[i]
            if sw_tanh:
                sw = tanh(s * inv_bl)
            else:
                sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            abs_s = abs(s)
            pr = abs_s ** r if s > 0.0 else (-(abs_s ** r) if s < 0.0 else 0.0)
            # (B4)
            u = (-f[i] + rf[2] - (c1 + a + b * dsig) * z1dot - z1 - k1 * s - k2 * pr - rho * sw) / bb[i]
            um = umaxs[i]
            if hard:
                g = um if u > um else (-um if u < -um else u)
            else:
                g = um * tanh(u / um)
            # (B5)
            nr = rho + dt_s * gamma * (abs_s - sigma * rho)
            rhos[i] = nr if nr > 0.0 else 0.0
            uo[i] = u
            go[i] = g
            duo[i] = u - g
            so[i] = s
            po[i] = rho
        t = tuple  # the lists have length 4 by construction (mypy sees tuple[float, ...])
        return ControlOutput(t(uo), t(go), t(duo), _ZEROS, _ZEROS, t(so), t(po))  # type: ignore[arg-type]

    # --- inspection (tests, logs) ---
    @property
    def rho(self) -> tuple[float, float, float, float]:
        """The adaptive bound estimate for the next tick."""
        return tuple(self._rho)  # type: ignore[return-value]
