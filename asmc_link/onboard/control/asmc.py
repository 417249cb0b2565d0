"""Finite-time adaptive sliding-mode controller (ASMC) of Sidi Brahim et al. 2023, eq. (17)-(34), per channel.

Per channel i in (z, phi, theta, psi), every tick of length dt:
  1. auxiliary system, eq. (18)-(19), explicit Euler over the tick that just ended, driven by that tick's
     b_i Delta u_i (b_i at that tick's state):
         delta1 += dt (delta2 - alpha delta1);  delta2 += dt (-beta delta2 - b_i Delta u_i).
     (The current command is not known yet when delta is needed, so Delta u acts one tick later.)
     delta1' = delta2 - alpha delta1 is then evaluated exactly from eq. (18) at the new state.
  2. modified error and surface, eq. (28): e = chi1 - chi1d - delta1, e' = chi2 - chi1d' - delta1',
     s = e' + lam e.  (The yaw error chi1 - chi1d is wrapped to [-pi, pi].)
  3. control law, eq. (32):
     u = (-f - lam e' + chi2d' - alpha beta delta1 - (alpha+beta) delta1' - Pi sw(s)) / b
     with sw = sign (as printed) or tanh(s / boundary_layer); then u_sat = g(u), Delta u = u - g(u)
     (the pairing of plant and model: `saturation.py`; 'delivered' replaces Delta u after the mixer).
  4. adaptive gain, eq. (33)-(34), explicit Euler: eta = |s| - kappa Pi;
     Pi' = pi_bar |s| sign(eta) if Pi > pi_min else pi_min; Pi is then kept >= pi_min.
     The reported gain is the Pi used in this tick's u; the update acts from the next tick.
Units: s and Pi are in the channel's rate and acceleration units (m/s, m/s^2 for z; rad/s, rad/s^2 otherwise).

Worth knowing: a constant Delta u settles delta1 at -b Delta u / (alpha beta), and the loop tracks
chi1d + delta1. With saturation 'tanh' Delta u is never 0, so hover (u_z about half of u_z^max) sits below
the reference by b_z Delta u_z / (alpha_z beta_z): 0.12 m for alpha = beta = 3, 1 mm for 32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from asmc_link.common.vehicle import CHANNELS, VehicleParams
from asmc_link.onboard.control.base import ControlOutput, Estimate, Reference
from asmc_link.onboard.control.gains import (
    ChannelController,
    ChannelGains,
    SwitchedConfig,
    check_positive,
    tracking,
)


def auxiliary_step(d1: float, d2: float, b_du: float, alpha: float, beta: float,
                   dt: float) -> tuple[float, float]:
    """Eq. (18)-(19), one explicit Euler step: (delta1, delta2) after dt with input b_i Delta u_i."""
    return d1 + dt * (d2 - alpha * d1), d2 + dt * (-beta * d2 - b_du)


def adapt_gain(pi: float, s: float, kappa: float, pi_bar: float, pi_min: float, dt: float) -> float:
    """Eq. (33)-(34), one explicit Euler step of the adaptive gain Pi, kept >= pi_min."""
    if pi > pi_min:
        a = abs(s)
        eta = a - kappa * pi  # eq. (33)
        pi += dt * pi_bar * a * (1.0 if eta > 0.0 else (-1.0 if eta < 0.0 else 0.0))
    else:
        pi += dt * pi_min
    return pi if pi > pi_min else pi_min


@dataclass(frozen=True)
class ASMCChannelGains(ChannelGains):
    """One channel's ASMC gains (YAML controller.asmc.channels.<ch>); the paper gives no values for them."""

    lam: float  # lambda of the surface, eq. (28)
    alpha: float  # auxiliary system, eq. (18); Theorem 1 needs alpha > 1/2
    beta: float  # auxiliary system, eq. (19)
    pi_bar: float  # adaptation rate, eq. (34)
    kappa: float  # adaptation threshold, eq. (33)
    pi_min: float  # floor of Pi, eq. (34)
    pi0: float  # Pi(0)
    boundary_layer: float  # width of tanh(s / boundary_layer) when switching is 'tanh'

    def __post_init__(self) -> None:
        check_positive(self, *(f.name for f in fields(self)))
        if self.alpha <= 0.5:
            raise ValueError(f"ASMCChannelGains.alpha must be > 1/2 (Theorem 1), got {self.alpha!r}")


@dataclass(frozen=True)
class ASMCConfig(SwitchedConfig):
    """YAML controller.asmc: the switching function and the four channels' gains."""

    GAINS = ASMCChannelGains
    auxiliary: bool = True  # False: delta stays 0 (the ablation "without the auxiliary system")


class ASMC(ChannelController):
    """Four-channel ASMC with auxiliary anti-saturation system, eq. (17)-(34). Implements `Controller`."""

    def __init__(self, nominal: VehicleParams, gains: ASMCConfig, saturation: str = "tanh") -> None:
        self.auxiliary = bool(gains.auxiliary)
        super().__init__(nominal, gains.channels, saturation, gains.switching)

    def _refresh(self, i: int) -> None:
        g = self.gains[CHANNELS[i]]
        self._k[i] = (g.lam, g.alpha, g.beta, g.pi_bar, g.kappa, g.pi_min, 1.0 / g.boundary_layer,
                      g.alpha * g.beta, g.alpha + g.beta)

    # --- Controller protocol ---
    def reset(self) -> None:
        """Auxiliary states 0, Delta u 0, Pi = pi0."""
        self._d1 = [0.0] * 4
        self._d2 = [0.0] * 4
        self._bdu = [0.0] * 4
        self._pi = [self.gains[ch].pi0 for ch in CHANNELS]
        self._b_last: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    def step(self, est: Estimate, ref: Reference, wbar_rad_s: float, dt_s: float) -> ControlOutput:
        f, b = self._model.f_b(est, wbar_rad_s)
        err, x2 = tracking(est, ref)
        d1s, d2s, bdus, pis, ks, umaxs = self._d1, self._d2, self._bdu, self._pi, self._k, self._umax
        sw_tanh = self._sw_tanh
        hard = self.saturation != "tanh"  # the plant side: eq. (7) for hard, paper, delivered
        du_tanh = self.saturation == "paper"  # the paper's pairing: Delta u on the tanh model of eq. (8)
        self._b_last = b
        aux_on = self.auxiliary
        tanh = math.tanh
        aux = auxiliary_step
        adapt = adapt_gain
        dt = dt_s
        uo = [0.0] * 4
        go = [0.0] * 4
        duo = [0.0] * 4
        so = [0.0] * 4
        po = [0.0] * 4
        for i in range(4):
            lam, alpha, beta, pi_bar, kappa, pi_min, inv_bl, ab, apb = ks[i]
            # eq. (18)-(19): explicit Euler over the last tick, input b Delta u of the last tick
            d1, d2 = aux(d1s[i], d2s[i], bdus[i], alpha, beta, dt)
            d1dot = d2 - alpha * d1  # eq. (18)
            r = ref[i]
            # eq. (28): modified error, its derivative and the surface
            e = err[i] - d1
            edot = x2[i] - r[1] - d1dot
            s = edot + lam * e
            pi = pis[i]
            if sw_tanh:
                sw = tanh(s * inv_bl)
            else:
                sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            bi = b[i]
            # eq. (32)
            u = (-f[i] - lam * edot + r[2] - ab * d1 - apb * d1dot - pi * sw) / bi
            um = umaxs[i]
            if hard:  # eq. (7)
                g = um if u > um else (-um if u < -um else u)
            else:  # eq. (8)
                g = um * tanh(u / um)
            du = u - (um * tanh(u / um) if du_tanh else g)
            # eq. (33)-(34): Euler step of Pi, acting from the next tick
            pis[i] = adapt(pi, s, kappa, pi_bar, pi_min, dt)
            d1s[i] = d1
            d2s[i] = d2
            bdus[i] = bi * du if aux_on else 0.0
            uo[i] = u
            go[i] = g
            duo[i] = du
            so[i] = s
            po[i] = pi
        t = tuple  # the lists have length 4 by construction (mypy sees tuple[float, ...])
        return ControlOutput(t(uo), t(go), t(duo), t(d1s), t(d2s), t(so), t(po))  # type: ignore[arg-type]

    def deliver(self, out: ControlOutput, achieved) -> ControlOutput:
        """Saturation 'delivered': Delta u = u - what the mixer delivered; it drives the auxiliary system from
        the next tick (b of the tick that computed u)."""
        out = super().deliver(out, achieved)
        if self.auxiliary:
            b = self._b_last
            self._bdu = [b[i] * out.du[i] for i in range(4)]
        return out

    # --- inspection (tests, logs) ---
    @property
    def pi(self) -> tuple[float, float, float, float]:
        """Pi for the next tick."""
        return tuple(self._pi)
