"""Actuator saturation models of eq. (7)-(8) and the excess Delta u = u - g(u) driving the auxiliary system.

`controller.saturation` pairs what the plant gets (through the mixer) with the Delta u that drives the auxiliary
system of eq. (17)-(19):

| choice      | the mixer receives               | Delta u                                               |
|-------------|----------------------------------|-------------------------------------------------------|
| 'tanh'      | g(u) = u_max tanh(u / u_max)     | u - g(u) (eq. 8 on both sides)                        |
| 'hard'      | clip(u, u_max) (eq. 7)           | u - clip(u): exactly 0 while |u| <= u_max            |
| 'paper'     | clip(u, u_max) (eq. 6-7)         | u - u_max tanh(u / u_max): eq. (8) as the MODEL only  |
| 'delivered' | clip(u, u_max)                   | u - the channels the mixer's rotor speeds give, eq. (4)|

'paper' is the paper's pairing: the plant is hard-saturated (eq. 6-7) and g of eq. (8) is only the
controller's model of it. Its Delta u is never exactly 0 (about u^3 / (3 u_max^2) for small u: 1 % of u at
|u| = 0.17 u_max) and grows like |u| - u_max once saturated. 'delivered' measures instead of modelling: the
mixer's own limits (rotor speed range, yaw given up first) count too; the autopilot hands the mixer's result to
the controller (`ChannelController.deliver`) and the auxiliary system uses it from the next tick, as it uses
every Delta u. In every choice but 'tanh' the mixer receives the per-channel clip of eq. (7) (the channel limits
u_max are far inside the rotors' authority on the attitude channels: the paper profile's roll limit is 1e-3
against 2 kt w_max^2 = 0.65, so the rotors alone would not saturate them). The controllers without an
auxiliary system (smc, fts, pid) see only the plant side: 'paper' and 'delivered' fly them as 'hard'.
"""

from __future__ import annotations

import math

SATURATIONS = ("tanh", "hard", "paper", "delivered")
HARD_PLANT = ("hard", "paper", "delivered")
"""The choices whose plant gets the clip of eq. (7) (all but 'tanh')."""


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
    """The plant's g(u, u_max) of a saturation choice (what the mixer receives); ValueError for an unknown name."""
    if kind == "tanh":
        return g_tanh
    if kind in HARD_PLANT:
        return g_hard
    raise ValueError(f"unknown saturation {kind!r}; allowed: {', '.join(SATURATIONS)}")


def model_function(kind: str):
    """The g(u, u_max) that Delta u = u - g(u) uses: tanh for 'tanh' and 'paper', the clip for 'hard' and
    (before the mixer's result replaces it) 'delivered'."""
    return g_tanh if kind == "paper" else saturation_function(kind)


def delta_u(u: float, u_max: float, kind: str = "tanh") -> float:
    """Delta u = u - g(u) (below eq. 19), the command excess the actuator does not deliver (as modelled by the
    choice; 'delivered' measures it after the mixer instead, see the module docstring)."""
    return u - model_function(kind)(u, u_max)
