"""Vehicle parameters: one frozen dataclass shared by the simulator (scaled by uncertainty) and the controller
(nominal), with the paper's channel model of eq. (4)-(5).

Frames (used everywhere in the project):
- world: NED (x north, y east, z down), metres; altitude h = -z (up positive) is the paper's z.
- body: FRD (x forward, y right, z down); roll phi, pitch theta, yaw psi are ZYX Euler angles body -> NED.
- quaternion (qw, qx, qy, qz) rotates body vectors into the world frame.

Rotor layout (x configuration), chosen so that eq. (4) holds with positive roll = right side down, positive
pitch = nose up, positive yaw = nose right (all FRD):
    motor 1 rear-left  (spins CCW seen from above)     motor 2 front-left  (CW)
    motor 3 front-right (CCW)                            motor 4 rear-right  (CW)
    u_z     = kt (w1^2 + w2^2 + w3^2 + w4^2)      thrust, N, along -z body
    u_phi   = kt (w1^2 + w2^2 - w3^2 - w4^2)      roll channel, torque = arm_m * u_phi
    u_theta = kt (-w1^2 + w2^2 + w3^2 - w4^2)     pitch channel, torque = arm_m * u_theta
    u_psi   = kd (w1^2 - w2^2 + w3^2 - w4^2)      yaw channel, torque = yaw_arm_m * u_psi
    Wbar    = w1 - w2 + w3 - w4                    rotor speed sum for the gyroscopic term

`yaw_arm_m`: eq. (5) multiplies every channel input by l, yaw included (b_psi = l/Iz). The paper profile keeps
that (yaw_arm_m = l) so the paper's numbers hold; the measured Mambo uses 1.0 because kd w^2 already is a
torque. Both the plant and the controller's model use the same formula, with their own parameter values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any


@dataclass(frozen=True)
class VehicleParams:
    """Plant or nominal parameters of one quadrotor (SI units, names carry them)."""

    name: str
    mass_kg: float
    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    jr_kg_m2: float  # rotor + motor inertia about the spin axis (gyroscopic term)
    arm_m: float  # l of eq. (5): lever of the roll and pitch channel inputs
    yaw_arm_m: float  # lever of the yaw channel input (see module docstring)
    kt_n_s2: float  # thrust coefficient, N / (rad/s)^2
    kd_n_m_s2: float  # rotor drag torque coefficient, N m / (rad/s)^2
    kfa_x: float  # aerodynamic friction of eq. (5), torque = kfa * rate^2 (N m s^2)
    kfa_y: float
    kfa_z: float
    drag_lin_n_s_m: float  # translational linear drag (rotor drag), N per m/s, body x and y
    drag_lin_z_n_s_m: float  # translational linear drag along body z
    w_min_rad_s: float  # motor speed limits while armed
    w_max_rad_s: float
    motor_tau_s: float  # first-order motor lag time constant
    u_max_z_n: float  # channel input limits of eq. (8) (saturation model)
    u_max_phi: float
    u_max_theta: float
    u_max_psi: float
    g_m_s2: float = 9.81

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any]) -> VehicleParams:
        return cls(name=name, **d)

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0, kt_scale: float = 1.0,
               kd_scale: float = 1.0) -> VehicleParams:
        """The same vehicle with uncertain parameters (the plant, against the controller's nominal model)."""
        return replace(
            self,
            mass_kg=self.mass_kg * mass_scale,
            ixx_kg_m2=self.ixx_kg_m2 * inertia_scale,
            iyy_kg_m2=self.iyy_kg_m2 * inertia_scale,
            izz_kg_m2=self.izz_kg_m2 * inertia_scale,
            kt_n_s2=self.kt_n_s2 * kt_scale,
            kd_n_m_s2=self.kd_n_m_s2 * kd_scale,
        )

    @property
    def hover_w_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the weight."""
        return math.sqrt(self.mass_kg * self.g_m_s2 / (4.0 * self.kt_n_s2))

    @property
    def u_max(self) -> tuple[float, float, float, float]:
        return (self.u_max_z_n, self.u_max_phi, self.u_max_theta, self.u_max_psi)

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name != "name"}


CHANNELS = ("z", "phi", "theta", "psi")
