"""Actuator saturation models of eq. (7)-(8) and the excess Delta u = u - g(u) driving the auxiliary system.

'tanh' is the paper's smooth model g(u) = u_max tanh(u / u_max) (eq. 8): it is what the mixer receives, so the
plant sees it, and Delta u is never exactly 0 (about u^3 / (3 u_max^2) for small u). 'hard' is the clip of
eq. (7): Delta u = 0 exactly while |u| <= u_max, so the auxiliary system stays at rest when nothing saturates.
"""

from __future__ import annotations

import math

SATURATIONS = ("tanh", "hard")


def g_tanh(u: float, u_max: float) -> float:
    """Eq. (8): smooth saturation."""
    return u_max * math.tanh(u / u_max)


def g_hard(u: float, u_max: float) -> float:
    """Eq. (7): clip to [-u_max, u_max]."""
    if u > u_max:
        return u_max
    if u < -u_max:
        return -u_max
    return u


def saturation_function(kind: str):
    """The g(u, u_max) of a saturation name; ValueError for an unknown name."""
    if kind == "tanh":
        return g_tanh
    if kind == "hard":
        return g_hard
    raise ValueError(f"unknown saturation {kind!r}; allowed: {', '.join(SATURATIONS)}")


def delta_u(u: float, u_max: float, kind: str = "tanh") -> float:
    """Delta u = u - g(u) (below eq. 19), the command excess the actuator does not deliver."""
    return u - saturation_function(kind)(u, u_max)
