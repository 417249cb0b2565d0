"""The controller's channel model of eq. (5)-(6): chi_2i' = f_i(chi) + b_i(chi) u_i, from NOMINAL parameters.

The paper's small-angle model: body rates p, q, r are used as the Euler rates phi', theta', psi'. Friction is
made odd as in the simulator (-kfa rate |rate| instead of -kfa rate^2) so that it always opposes the motion.
b_i follow eq. (5) (docs/paper.md, sections 1 and 7: the typos after eq. (6)): b_z = cos(theta)cos(phi)/m,
b_phi = arm/Ix, b_theta = arm/Iy, b_psi = yaw_arm/Iz.
"""

from __future__ import annotations

import math

from asmc_link.common.vehicle import VehicleParams
from asmc_link.onboard.control.base import Estimate

TILT_COS_FLOOR = 0.1
"""cos(theta)cos(phi) is floored here (tilt beyond ~84 deg) so that u_z = (...) / b_z stays finite."""


class NominalModel:
    """f_i and b_i of eq. (5) with the coefficients precomputed once (the 200 Hz loop only multiplies)."""

    __slots__ = ("params", "g", "inv_m", "a_phi", "a_theta", "a_psi", "c_phi", "c_theta", "c_psi",
                 "j_phi", "j_theta", "b_phi", "b_theta", "b_psi")

    def __init__(self, nominal: VehicleParams) -> None:
        p = nominal
        ix, iy, iz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2
        self.params = p
        self.g = p.g_m_s2
        self.inv_m = 1.0 / p.mass_kg
        self.a_phi = (iy - iz) / ix  # gyroscopic body coupling
        self.a_theta = (iz - ix) / iy
        self.a_psi = (ix - iy) / iz
        self.c_phi = p.kfa_x / ix  # aerodynamic friction
        self.c_theta = p.kfa_y / iy
        self.c_psi = p.kfa_z / iz
        self.j_phi = p.jr_kg_m2 / ix  # rotor gyroscopic term
        self.j_theta = p.jr_kg_m2 / iy
        self.b_phi = p.arm_m / ix
        self.b_theta = p.arm_m / iy
        self.b_psi = p.yaw_arm_m / iz

    def f_b(self, est: Estimate, wbar_rad_s: float) -> tuple[tuple[float, float, float, float],
                                                              tuple[float, float, float, float]]:
        """(f, b), each ordered (z, phi, theta, psi), eq. (5)."""
        p = est.p_rad_s
        q = est.q_rad_s
        r = est.r_rad_s
        f = (
            -self.g,
            self.a_phi * q * r - self.c_phi * p * abs(p) - self.j_phi * q * wbar_rad_s,
            self.a_theta * r * p - self.c_theta * q * abs(q) + self.j_theta * p * wbar_rad_s,
            self.a_psi * q * p - self.c_psi * r * abs(r),
        )
        c = math.cos(est.theta_rad) * math.cos(est.phi_rad)
        if c < TILT_COS_FLOOR:
            c = TILT_COS_FLOOR
        b = (c * self.inv_m, self.b_phi, self.b_theta, self.b_psi)
        return f, b

    def f(self, est: Estimate, wbar_rad_s: float) -> tuple[float, float, float, float]:
        """f_i(chi) of eq. (5)."""
        return self.f_b(est, wbar_rad_s)[0]

    def b(self, est: Estimate) -> tuple[float, float, float, float]:
        """b_i(chi) of eq. (5)."""
        return self.f_b(est, 0.0)[1]
