"""Classical sliding-mode controller, the paper's comparison baseline (Section V-A).

Same surface as eq. (28) but on the plain error e = chi1 - chi1d (no auxiliary system) and a fixed
switching gain k:  s = e' + lam e,  u = (-f - lam e' + chi2d' - k sw(s)) / b,  u_sat = g(u).
Output: delta1 = delta2 = 0, gain = k.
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

_ZEROS = (0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class SMCChannelGains(ChannelGains):
    """One channel's SMC gains (YAML controller.smc.channels.<ch>)."""

    lam: float  # surface slope
    k: float  # fixed switching gain (acceleration units), must exceed the lumped disturbance bound
    boundary_layer: float  # width of tanh(s / boundary_layer) when switching is 'tanh'

    def __post_init__(self) -> None:
        check_positive(self, *(f.name for f in fields(self)))


@dataclass(frozen=True)
class SMCConfig(SwitchedConfig):
    """YAML controller.smc: the switching function and the four channels' gains."""

    GAINS = SMCChannelGains


class SMC(ChannelController):
    """Four-channel classical SMC. Implements `Controller`; same gain get/set interface as `ASMC`."""

    def __init__(self, nominal: VehicleParams, gains: SMCConfig, saturation: str = "tanh") -> None:
        super().__init__(nominal, gains.channels, saturation, gains.switching)

    def _refresh(self, i: int) -> None:
        g = self.gains[CHANNELS[i]]
        self._k[i] = (g.lam, g.k, 1.0 / g.boundary_layer)

    def reset(self) -> None:
        """Stateless: nothing to reset."""

    def step(self, est: Estimate, ref: Reference, wbar_rad_s: float, dt_s: float) -> ControlOutput:
        f, b = self._model.f_b(est, wbar_rad_s)
        err, x2 = tracking(est, ref)
        ks, umaxs = self._k, self._umax
        sw_tanh = self._sw_tanh
        hard = self.saturation != "tanh"  # eq. (7) for hard, paper, delivered
        tanh = math.tanh
        uo = [0.0] * 4
        go = [0.0] * 4
        duo = [0.0] * 4
        so = [0.0] * 4
        ko = [0.0] * 4
        for i in range(4):
            lam, k, inv_bl = ks[i]
            r = ref[i]
            e = err[i]
            edot = x2[i] - r[1]
            s = edot + lam * e
            if sw_tanh:
                sw = tanh(s * inv_bl)
            else:
                sw = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
            u = (-f[i] - lam * edot + r[2] - k * sw) / b[i]
            um = umaxs[i]
            if hard:
                g = um if u > um else (-um if u < -um else u)
            else:
                g = um * tanh(u / um)
            uo[i] = u
            go[i] = g
            duo[i] = u - g
            so[i] = s
            ko[i] = k
        t = tuple  # the lists have length 4 by construction (mypy sees tuple[float, ...])
        return ControlOutput(t(uo), t(go), t(duo), _ZEROS, _ZEROS, t(so), t(ko))  # type: ignore[arg-type]
