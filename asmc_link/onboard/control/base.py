"""What every flight controller takes and gives, per 5 ms tick.

Channels are ordered (z, phi, theta, psi) everywhere. z is altitude, up positive (the paper's z); angles are
ZYX Euler angles of the FRD body in NED; rates are body rates, which the paper's small-angle model of eq. (5)
uses as Euler rates. Channel inputs u are in the units of eq. (4): u_z in N, the others as `vehicle.py` says.
NamedTuples keep the 200 Hz loop cheap; parameters are frozen dataclasses.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

from asmc_link.common.scenario import Reference

__all__ = ["Controller", "ControlOutput", "Estimate", "Reference"]


class Estimate(NamedTuple):
    """The state the controller flies on (from the estimator, never from ground truth)."""

    z_m: float
    vz_m_s: float
    phi_rad: float
    theta_rad: float
    psi_rad: float
    p_rad_s: float
    q_rad_s: float
    r_rad_s: float


class ControlOutput(NamedTuple):
    """Per-channel 4-tuples. Controllers without a quantity report 0.0 for it."""

    u: tuple[float, float, float, float]  # unsaturated command of eq. (32)
    u_sat: tuple[float, float, float, float]  # g(u), what the mixer receives
    du: tuple[float, float, float, float]  # Delta u = u - g(u)
    delta1: tuple[float, float, float, float]  # auxiliary states, eq. (17)
    delta2: tuple[float, float, float, float]
    s: tuple[float, float, float, float]  # sliding variables, eq. (28)
    gain: tuple[float, float, float, float]  # adaptive gain Pi (ASMC) or fixed switching gain


class Controller(Protocol):
    """A four-channel flight controller (ASMC, SMC, baselines)."""

    def reset(self) -> None:
        """Back to initial conditions (auxiliary states 0, gains Pi(0))."""

    def step(self, est: Estimate, ref: Reference, wbar_rad_s: float, dt_s: float) -> ControlOutput:
        """One control tick. wbar_rad_s = w1 - w2 + w3 - w4 of the last motor command (gyroscopic term)."""
        ...
