"""Rigid-body Mambo: 6-DOF dynamics, rotors, first-order motors and a flat ground, integrated with RK4.

State: a flat list of 17 floats (cheap in CPython, no numpy for one vehicle)
    [0:3]   position NED, m               [3:6]   velocity NED, m/s
    [6:10]  quaternion (qw, qx, qy, qz), body (FRD) -> NED
    [10:13] body rates p, q, r, rad/s     [13:17] motor speeds w1..w4, rad/s

Forces and torques (frames, rotor layout and the mixing of eq. (4) are those of `asmc_link.common.vehicle`):
- thrust kt sum(w^2) along -z body; roll/pitch torque arm_m * u_phi/u_theta, yaw torque yaw_arm_m * u_psi;
- Euler's equation I w' = tau - w x I w (gives eq. (5)'s (Iy-Iz)/Ix q r terms);
- gyroscopic rotor torque with Wbar = w1 - w2 + w3 - w4, signed as eq. (5) prints it:
  tau_x = -Jr q Wbar, tau_y = +Jr p Wbar (so the controller's model and the plant agree);
- aerodynamic friction -kfa_i rate_i |rate_i| (eq. (5)'s -Kfa rate^2 made odd, so it always opposes motion);
- linear translational drag in the body frame (drag_lin_n_s_m on body x, y; drag_lin_z_n_s_m on body z);
- gravity, plus an external force (NED) and torque (body) held over the step.

Free-flight aerodynamics (optional, `AeroParams`; off unless a `Plant` is given one, so the default flights
stay bit-identical): the model of RotorPy (spencerfolk/rotorpy, rotorpy/vehicles/multirotor.py,
`compute_body_wrench`), with the airspeed va = R^T (v - wind) in the body frame:
- parasitic (body) drag, quadratic:      D = -|va| diag(c_Dx, c_Dy, c_Dz) va
- rotor drag ("H force"), summed over the four rotors: H = -(w1 + w2 + w3 + w4) diag(k_d, k_d, k_z) va
- the linear drag above, then on the airspeed too: -diag(c, c, cz) va.
All act at the centre of mass (RotorPy puts H at the hubs; with four equal rotors the hub moments cancel, and
the flapping moment and translational lift, k_flap = k_h = 0 in RotorPy's Crazyflie, are left out). The
wind (NED, m/s) is held over the step like the external force (`sitl.disturbances.Wind`).

Test rig (`rig="gimbal_rail"`, config `vehicle.rig`; default "free" integrates the free flight above, bit for
bit): the body sits in a gimbal riding a vertical rail, as on an attitude test stand. It rotates freely and moves
along the vertical only. The rail's reaction cancels the horizontal component of every force (thrust, drag,
external pushes, wind drag), so the horizontal acceleration is 0, and the horizontal velocity and position stay
exactly 0 from the reset on (by construction: RK4 stages see vn = ve = 0). The rail has no friction: the vertical
force is the free-flight one. The gimbal passes no torque: the attitude dynamics are unchanged. The accelerometer
reads the rail's reaction too: the specific force is R^T (0, 0, d' - g) with d' the vertical acceleration.

Motors: w' = (w_cmd - w) / motor_tau_s with the command held over the step. That linear ODE is solved
exactly, and RK4 of the rigid body evaluates the exact motor speeds at its stage times (t, t+h/2, t+h):
same model, no integration error in the motors, four fewer RK4 states.

Ground (flat, altitude 0), applied after every RK4 substep:
- below the ground -> altitude set to 0, downward velocity removed, contact starts (the vertical speed at
  that moment is `touchdown_speed_m_s`);
- in contact, at the start of each substep: if the free dynamics would not accelerate the vehicle upward
  (thrust and external forces do not beat gravity), it rests: velocity and body rates are set to zero
  (ground friction and reaction), attitude and position are held, only the motors evolve; otherwise it lifts
  off and integrates freely. A resting vehicle's accelerometer reads the ground reaction: R^T (0, 0, -g).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

from asmc_link.common.geometry import euler_from_quat, ned_to_body, quat_from_euler
from asmc_link.common.vehicle import VehicleParams

ZERO3 = (0.0, 0.0, 0.0)
N_STATE = 17


class BodyCoeffs(NamedTuple):
    """Rigid-body constants of the derivative, pre-divided (a tuple: one unpack per call)."""

    drag_xy_s: float  # drag_lin / mass, 1/s
    drag_zr_s: float  # (drag_lin_z - drag_lin) / mass, 1/s
    euler_x: float  # (Iy - Iz) / Ix
    euler_y: float  # (Iz - Ix) / Iy
    euler_z: float  # (Ix - Iy) / Iz
    fric_x: float  # kfa_x / Ix, 1/rad
    fric_y: float
    fric_z: float


class RotorCoeffs(NamedTuple):
    """Mixing constants of eq. (4) times their levers, divided by mass or inertia."""

    thrust: float  # kt / m
    roll: float  # arm_m kt / Ix
    pitch: float  # arm_m kt / Iy
    yaw: float  # yaw_arm_m kd / Iz
    gyro_x: float  # Jr / Ix
    gyro_y: float  # Jr / Iy


def body_coeffs(p: VehicleParams) -> BodyCoeffs:
    ix, iy, iz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2
    m = p.mass_kg
    return BodyCoeffs(p.drag_lin_n_s_m / m, (p.drag_lin_z_n_s_m - p.drag_lin_n_s_m) / m,
                      (iy - iz) / ix, (iz - ix) / iy, (ix - iy) / iz,
                      p.kfa_x / ix, p.kfa_y / iy, p.kfa_z / iz)


def rotor_coeffs(p: VehicleParams) -> RotorCoeffs:
    ix, iy, iz = p.ixx_kg_m2, p.iyy_kg_m2, p.izz_kg_m2
    return RotorCoeffs(p.kt_n_s2 / p.mass_kg, p.arm_m * p.kt_n_s2 / ix, p.arm_m * p.kt_n_s2 / iy,
                       p.yaw_arm_m * p.kd_n_m_s2 / iz, p.jr_kg_m2 / ix, p.jr_kg_m2 / iy)


def rotor_inputs(rc: RotorCoeffs, w1: float, w2: float, w3: float, w4: float, ext_x: float, ext_y: float,
                 ext_z: float) -> tuple[float, float, float, float, float, float]:
    """What four rotor speeds do to the body, in acceleration units (eq. (4) x-configuration):
    (thrust/m m/s^2, roll/pitch/yaw torque / I rad/s^2 plus ext_*, Jr Wbar / Ix, Jr Wbar / Iy 1/s).
    ext_*: the external body torque / I, added here once per motor state rather than in every derivative."""
    kt, kr, kp, ky, gx, gy = rc
    s1 = w1 * w1
    s2 = w2 * w2
    s3 = w3 * w3
    s4 = w4 * w4
    wbar = w1 - w2 + w3 - w4
    return (kt * (s1 + s2 + s3 + s4), kr * (s1 + s2 - s3 - s4) + ext_x, kp * (s2 + s3 - s1 - s4) + ext_y,
            ky * (s1 - s2 + s3 - s4) + ext_z, gx * wbar, gy * wbar)


def motion_derivative(c: BodyCoeffs, vn: float, ve: float, vd: float, qw: float, qx: float, qy: float,
                      qz: float, p: float, q: float, r: float, a_thrust: float, ax: float, ay: float,
                      az: float, gwx: float, gwy: float, an: float, ae: float, ad: float) -> tuple:
    """The free-flight physics: d/dt of (velocity NED, quaternion, body rates), 10 floats (position' is the
    velocity). a_thrust, ax..gwy: `rotor_inputs`; an, ae, ad: external force / m plus gravity, NED.
    Scalars in and out: this runs 8 times per 5 ms control step."""
    dxy, dzr, ex, ey, ez, kx, ky, kz = c
    # body z axis in NED (third column of R). Thrust acts along -b3; the body drag -diag(c, c, cz) R^T v
    # rotated back to NED is -c v - (cz - c)(b3.v) b3.
    b3n = 2.0 * (qx * qz + qw * qy)
    b3e = 2.0 * (qy * qz - qw * qx)
    b3d = 1.0 - 2.0 * (qx * qx + qy * qy)
    k = -a_thrust - dzr * (b3n * vn + b3e * ve + b3d * vd)
    # quaternion kinematics q' = 1/2 q (x) (0, p, q, r)
    hp = 0.5 * p
    hq = 0.5 * q
    hr = 0.5 * r
    # Euler's equation, gyroscopic term signed as eq. (5), friction -kfa w|w|
    return (
        k * b3n - dxy * vn + an,
        k * b3e - dxy * ve + ae,
        k * b3d - dxy * vd + ad,
        -qx * hp - qy * hq - qz * hr,
        qw * hp + qy * hr - qz * hq,
        qw * hq + qz * hp - qx * hr,
        qw * hr + qx * hq - qy * hp,
        ex * q * r - gwx * q - kx * p * abs(p) + ax,
        ey * r * p + gwy * p - ky * q * abs(q) + ay,
        ez * p * q - kz * r * abs(r) + az,
    )


@dataclass(frozen=True)
class AeroParams:
    """Free-flight aerodynamics (the `aero` section of the configuration), RotorPy's form (module docstring).

    Parasitic drag c_D in N / (m/s)^2 per body axis; rotor drag k_d (body x, y) and induced-inflow drag k_z
    (body z) in N / (rad/s * m/s) = kg/rad, per rotor. All zero: no aerodynamics beyond the linear drag."""

    drag_body_x_n_s2_m2: float = 0.0
    drag_body_y_n_s2_m2: float = 0.0
    drag_body_z_n_s2_m2: float = 0.0
    rotor_drag_xy_kg_rad: float = 0.0
    rotor_drag_z_kg_rad: float = 0.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> AeroParams:
        d = dict(d or {})
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"aero.{unknown[0]}: unknown key, expected one of {', '.join(names)}")
        out = {}
        for n in names:
            v = d.get(n, 0.0)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (v >= 0.0 and math.isfinite(v)):
                raise ValueError(f"aero.{n}: expected a finite number >= 0, got {v!r}")
            out[n] = float(v)
        return cls(**out)

    @property
    def is_zero(self) -> bool:
        return not any(getattr(self, f.name) for f in fields(self))


class AeroCoeffs(NamedTuple):
    """`AeroParams` and the linear drag, divided by the mass (per-step constants of the aero derivative)."""

    lin_xy_s: float  # drag_lin / m, 1/s
    lin_z_s: float  # drag_lin_z / m, 1/s
    cdx_m: float  # c_Dx / m, 1/m
    cdy_m: float
    cdz_m: float
    kd: float  # k_d / m, s/rad ... times rad/s gives 1/s
    kz: float


def aero_coeffs(p: VehicleParams, a: AeroParams) -> AeroCoeffs:
    m = p.mass_kg
    return AeroCoeffs(p.drag_lin_n_s_m / m, p.drag_lin_z_n_s_m / m, a.drag_body_x_n_s2_m2 / m,
                      a.drag_body_y_n_s2_m2 / m, a.drag_body_z_n_s2_m2 / m, a.rotor_drag_xy_kg_rad / m,
                      a.rotor_drag_z_kg_rad / m)


def rotor_inputs_aero(rc: RotorCoeffs, w1: float, w2: float, w3: float, w4: float, ext_x: float, ext_y: float,
                      ext_z: float) -> tuple[float, float, float, float, float, float, float]:
    """`rotor_inputs` plus the sum of the rotor speeds (rad/s) that scales the rotor drag."""
    return (*rotor_inputs(rc, w1, w2, w3, w4, ext_x, ext_y, ext_z), w1 + w2 + w3 + w4)


def body_drag_accel(ac: AeroCoeffs, qw: float, qx: float, qy: float, qz: float, van: float, vae: float,
                    vad: float, wsum: float) -> tuple[float, float, float]:
    """Drag / m in NED (m/s^2) for the NED airspeed va (module docstring): R diag(k_i) R^T va with
    k_i = lin_i + c_Di |va| + k_i sum(w)."""
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    bx = r00 * van + r10 * vae + r20 * vad
    by = r01 * van + r11 * vae + r21 * vad
    bz = r02 * van + r12 * vae + r22 * vad
    speed = math.sqrt(van * van + vae * vae + vad * vad)
    rotor = ac.kd * wsum
    fx = -(ac.lin_xy_s + ac.cdx_m * speed + rotor) * bx
    fy = -(ac.lin_xy_s + ac.cdy_m * speed + rotor) * by
    fz = -(ac.lin_z_s + ac.cdz_m * speed + ac.kz * wsum) * bz
    return (r00 * fx + r01 * fy + r02 * fz, r10 * fx + r11 * fy + r12 * fz, r20 * fx + r21 * fy + r22 * fz)


def motion_derivative_aero(c: tuple, vn: float, ve: float, vd: float, qw: float, qx: float, qy: float,
                           qz: float, p: float, q: float, r: float, a_thrust: float, ax: float, ay: float,
                           az: float, gwx: float, gwy: float, wsum: float, an: float, ae: float,
                           ad: float) -> tuple:
    """`motion_derivative` with the free-flight drag: c = (BodyCoeffs, AeroCoeffs, wind n, e, d m/s);
    the linear drag of BodyCoeffs is replaced by the one on the airspeed in AeroCoeffs."""
    bc, ac, wn, we, wd = c
    _, _, ex, ey, ez, kx, ky, kz = bc
    dn, de, dd = body_drag_accel(ac, qw, qx, qy, qz, vn - wn, ve - we, vd - wd, wsum)
    b3n = 2.0 * (qx * qz + qw * qy)
    b3e = 2.0 * (qy * qz - qw * qx)
    b3d = 1.0 - 2.0 * (qx * qx + qy * qy)
    hp = 0.5 * p
    hq = 0.5 * q
    hr = 0.5 * r
    return (
        dn - a_thrust * b3n + an,
        de - a_thrust * b3e + ae,
        dd - a_thrust * b3d + ad,
        -qx * hp - qy * hq - qz * hr,
        qw * hp + qy * hr - qz * hq,
        qw * hq + qz * hp - qx * hr,
        qw * hr + qx * hq - qy * hp,
        ex * q * r - gwx * q - kx * p * abs(p) + ax,
        ey * r * p + gwy * p - ky * q * abs(q) + ay,
        ez * p * q - kz * r * abs(r) + az,
    )


RIGS = ("free", "gimbal_rail")


def on_rail(f: Callable[..., tuple]) -> Callable[..., tuple]:
    """The derivative f on the gimbal-and-rail rig: the rail's reaction cancels the horizontal force (module
    docstring), everything else is f's."""
    def rail(*a: Any) -> tuple:
        d = f(*a)
        return (0.0, 0.0, *d[2:])
    return rail


def rk4_body_step(c: Any, x: Sequence[float], h: float, k1: Sequence[float], u_mid: Sequence[float],
                  u_end: Sequence[float], a_ext: Sequence[float], f: Callable[..., tuple] = motion_derivative
                  ) -> list[float]:
    """One classical RK4 step of state[0:13] over h; returns the 13 new values (quaternion not normalised).
    k1 = motion_derivative at x (the caller needs it for the ground test); u_mid, u_end: `rotor_inputs` at
    t + h/2 and t + h; a_ext: external force / m + gravity, NED. Written out in scalars: no stage lists.
    f: the derivative (`motion_derivative`, or `motion_derivative_aero` with c = `aero_coeffs_with_wind` and
    u from `rotor_inputs_aero`)."""
    an, ae, ad = a_ext
    hh = 0.5 * h
    pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, p, q, r = x[:13]
    an1, ae1, ad1, dw1, dx1, dy1, dz1, dp1, dq1, dr1 = k1
    vn2, ve2, vd2 = vn + hh * an1, ve + hh * ae1, vd + hh * ad1
    an2, ae2, ad2, dw2, dx2, dy2, dz2, dp2, dq2, dr2 = f(
        c, vn2, ve2, vd2, qw + hh * dw1, qx + hh * dx1, qy + hh * dy1, qz + hh * dz1,
        p + hh * dp1, q + hh * dq1, r + hh * dr1, *u_mid, an, ae, ad)
    vn3, ve3, vd3 = vn + hh * an2, ve + hh * ae2, vd + hh * ad2
    an3, ae3, ad3, dw3, dx3, dy3, dz3, dp3, dq3, dr3 = f(
        c, vn3, ve3, vd3, qw + hh * dw2, qx + hh * dx2, qy + hh * dy2, qz + hh * dz2,
        p + hh * dp2, q + hh * dq2, r + hh * dr2, *u_mid, an, ae, ad)
    vn4, ve4, vd4 = vn + h * an3, ve + h * ae3, vd + h * ad3
    an4, ae4, ad4, dw4, dx4, dy4, dz4, dp4, dq4, dr4 = f(
        c, vn4, ve4, vd4, qw + h * dw3, qx + h * dx3, qy + h * dy3, qz + h * dz3,
        p + h * dp3, q + h * dq3, r + h * dr3, *u_end, an, ae, ad)
    h6 = h / 6.0
    return [
        pn + h6 * (vn + 2.0 * (vn2 + vn3) + vn4),
        pe + h6 * (ve + 2.0 * (ve2 + ve3) + ve4),
        pd + h6 * (vd + 2.0 * (vd2 + vd3) + vd4),
        vn + h6 * (an1 + 2.0 * (an2 + an3) + an4),
        ve + h6 * (ae1 + 2.0 * (ae2 + ae3) + ae4),
        vd + h6 * (ad1 + 2.0 * (ad2 + ad3) + ad4),
        qw + h6 * (dw1 + 2.0 * (dw2 + dw3) + dw4),
        qx + h6 * (dx1 + 2.0 * (dx2 + dx3) + dx4),
        qy + h6 * (dy1 + 2.0 * (dy2 + dy3) + dy4),
        qz + h6 * (dz1 + 2.0 * (dz2 + dz3) + dz4),
        p + h6 * (dp1 + 2.0 * (dp2 + dp3) + dp4),
        q + h6 * (dq1 + 2.0 * (dq2 + dq3) + dq4),
        r + h6 * (dr1 + 2.0 * (dr2 + dr3) + dr4),
    ]


def external_accels(p: VehicleParams, force_ned_n: Sequence[float], torque_body_n_m: Sequence[float]
                    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(external force / m + gravity NED m/s^2, external torque / I body rad/s^2)."""
    fn, fe, fd = force_ned_n
    tx, ty, tz = torque_body_n_m
    m = p.mass_kg
    return ((fn / m, fe / m, fd / m + p.g_m_s2),
            (tx / p.ixx_kg_m2, ty / p.iyy_kg_m2, tz / p.izz_kg_m2))


_RAIL = on_rail(motion_derivative)
_RAIL_AERO = on_rail(motion_derivative_aero)


def check_rig(rig: str) -> None:
    if rig not in RIGS:
        raise ValueError(f"unknown rig {rig!r}; allowed: {', '.join(RIGS)}")


def derivative(params: VehicleParams, state: Sequence[float], w_cmd_rad_s: Sequence[float],
               force_ned_n: Sequence[float] = ZERO3, torque_body_n_m: Sequence[float] = ZERO3,
               aero: AeroParams | None = None, wind_ned_m_s: Sequence[float] = ZERO3,
               rig: str = "free") -> list[float]:
    """d/dt of the full 17-float state in free flight (the reference form, for tests; `Plant` uses the same
    pieces, with the motors solved exactly). aero: the free-flight drag on the airspeed v - wind.
    rig: "gimbal_rail" cancels the horizontal force (module docstring)."""
    check_rig(rig)
    a_ext, alpha_ext = external_accels(params, force_ned_n, torque_body_n_m)
    w1, w2, w3, w4 = state[13:17]
    vn, ve, vd, qw, qx, qy, qz, p, q, r = state[3:13]
    if aero is None:
        u = rotor_inputs(rotor_coeffs(params), w1, w2, w3, w4, *alpha_ext)
        f = _RAIL if rig == "gimbal_rail" else motion_derivative
        d = f(body_coeffs(params), vn, ve, vd, qw, qx, qy, qz, p, q, r, *u, *a_ext)
    else:
        u7 = rotor_inputs_aero(rotor_coeffs(params), w1, w2, w3, w4, *alpha_ext)
        c = (body_coeffs(params), aero_coeffs(params, aero), *wind_ned_m_s)
        fa = _RAIL_AERO if rig == "gimbal_rail" else motion_derivative_aero
        d = fa(c, vn, ve, vd, qw, qx, qy, qz, p, q, r, *u7, *a_ext)
    tau = params.motor_tau_s
    motors = [(c - w) / tau if tau > 0.0 else 0.0 for c, w in zip(w_cmd_rad_s, state[13:17], strict=True)]
    return list(state[3:6]) + list(d) + motors


class Plant:
    """One simulated vehicle: `step` advances dt_s with `substeps` RK4 substeps, the ground after each."""

    def __init__(self, params: VehicleParams, dt_s: float, substeps: int = 2, aero: AeroParams | None = None,
                 rig: str = "free"):
        """aero: None (the default) integrates the original model, bit for bit; an `AeroParams`, even all
        zeros, integrates the free-flight drag on the airspeed (the wind of `step` counts only then).
        rig: "free" (the default, free flight) or "gimbal_rail" (vertical motion only, module docstring)."""
        check_rig(rig)
        self.rig = rig
        self._rail = rig == "gimbal_rail"
        if dt_s <= 0.0 or substeps < 1:
            raise ValueError(f"Plant needs dt_s > 0 and substeps >= 1, got dt_s={dt_s}, substeps={substeps}")
        self.params = params
        self.dt_s = dt_s
        self.substeps = int(substeps)
        self._bc = body_coeffs(params)
        self._rc = rotor_coeffs(params)
        self.aero = aero
        self._ac = aero_coeffs(params, aero) if aero is not None else None
        self.wind_ned_m_s: tuple[float, float, float] = ZERO3  # held over the last step (aero only)
        self._h = dt_s / self.substeps
        tau = params.motor_tau_s
        # exact first-order motor response over half and whole substeps (tau <= 0: instantaneous)
        self._decay_half = math.exp(-0.5 * self._h / tau) if tau > 0.0 else 0.0
        self._decay_full = math.exp(-self._h / tau) if tau > 0.0 else 0.0
        self.state: list[float] = [0.0] * N_STATE
        self.on_ground = True
        self.touchdown_speed_m_s = 0.0
        self._resting = True
        self._a_ext: tuple[float, float, float] = (0.0, 0.0, params.g_m_s2)
        self.reset()

    def reset(self, altitude_m: float = 0.0, roll_rad: float = 0.0, pitch_rad: float = 0.0,
              yaw_rad: float = 0.0, motor_w_rad_s: float = 0.0) -> None:
        """At rest at altitude_m (>= 0) and the given attitude; all four motors spinning at motor_w_rad_s."""
        if altitude_m < 0.0:
            raise ValueError(f"altitude_m must be >= 0 (the ground is at 0), got {altitude_m}")
        s = [0.0] * N_STATE
        s[2] = -altitude_m
        s[6:10] = quat_from_euler(roll_rad, pitch_rad, yaw_rad)
        s[13:17] = [motor_w_rad_s] * 4
        self.state[:] = s
        self.on_ground = altitude_m == 0.0
        self._resting = self.on_ground
        self.touchdown_speed_m_s = 0.0
        self._a_ext = (0.0, 0.0, self.params.g_m_s2)

    @property
    def hover_w_rad_s(self) -> float:
        return self.params.hover_w_rad_s

    @property
    def altitude_m(self) -> float:
        return 0.0 - self.state[2]

    def euler(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) rad, ZYX."""
        return euler_from_quat(*self.state[6:10])

    def step(self, w_cmd_rad_s: Sequence[float], force_ned_n: Sequence[float] = ZERO3,
             torque_body_n_m: Sequence[float] = ZERO3, wind_ned_m_s: Sequence[float] = ZERO3) -> None:
        """Advance dt_s. Motor command held over the step, clipped to [w_min, w_max] (exactly 0 = stopped:
        target 0); external NED force, body torque and (with aero) the wind held too."""
        p = self.params
        lo = p.w_min_rad_s
        hi = p.w_max_rad_s
        c1, c2, c3, c4 = w_cmd_rad_s
        c1 = 0.0 if c1 == 0.0 else (lo if c1 < lo else (hi if c1 > hi else c1))
        c2 = 0.0 if c2 == 0.0 else (lo if c2 < lo else (hi if c2 > hi else c2))
        c3 = 0.0 if c3 == 0.0 else (lo if c3 < lo else (hi if c3 > hi else c3))
        c4 = 0.0 if c4 == 0.0 else (lo if c4 < lo else (hi if c4 > hi else c4))
        a_ext, (ex, ey, ez) = external_accels(p, force_ned_n, torque_body_n_m)
        an, ae, ad = a_ext
        self._a_ext = a_ext
        bc: Any = self._bc
        rc = self._rc
        f: Callable[..., tuple] = motion_derivative
        rk4 = rk4_body_step
        inputs: Callable[..., tuple] = rotor_inputs
        if self._ac is not None:
            wn, we, wd = wind_ned_m_s
            self.wind_ned_m_s = (wn, we, wd)
            bc = (bc, self._ac, wn, we, wd)
            f = motion_derivative_aero
            inputs = rotor_inputs_aero
        if self._rail:
            f = _RAIL_AERO if self._ac is not None else _RAIL
        h = self._h
        dh = self._decay_half
        df = self._decay_full
        sqrt = math.sqrt
        x = self.state
        w1, w2, w3, w4 = x[13], x[14], x[15], x[16]
        on_ground = self.on_ground
        resting = False
        u = inputs(rc, w1, w2, w3, w4, ex, ey, ez)  # at the start of the substep
        for _ in range(self.substeps):
            k1 = f(bc, x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], *u, an, ae, ad)
            # exact motor speeds at t + h/2 and t + h
            m1 = c1 + (w1 - c1) * dh
            m2 = c2 + (w2 - c2) * dh
            m3 = c3 + (w3 - c3) * dh
            m4 = c4 + (w4 - c4) * dh
            w1 = c1 + (w1 - c1) * df
            w2 = c2 + (w2 - c2) * df
            w3 = c3 + (w3 - c3) * df
            w4 = c4 + (w4 - c4) * df
            u_end = inputs(rc, w1, w2, w3, w4, ex, ey, ez)
            if on_ground and k1[2] >= 0.0 and x[5] >= 0.0:
                # resting: the ground cancels whatever does not lift the vehicle off
                resting = True
                x = x[:]
                x[3] = x[4] = x[5] = x[10] = x[11] = x[12] = 0.0
                x[13], x[14], x[15], x[16] = w1, w2, w3, w4
            else:
                resting = on_ground = False
                x = rk4(bc, x, h, k1, inputs(rc, m1, m2, m3, m4, ex, ey, ez), u_end, a_ext, f)
                qw, qx, qy, qz = x[6], x[7], x[8], x[9]
                n = 1.0 / sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
                x[6] = qw * n
                x[7] = qx * n
                x[8] = qy * n
                x[9] = qz * n
                x += (w1, w2, w3, w4)
                if x[2] > 0.0:  # below the ground: contact
                    x[2] = 0.0
                    if x[5] > 0.0:
                        self.touchdown_speed_m_s = x[5]
                        x[5] = 0.0
                    on_ground = True
            u = u_end
        self.state[:] = x
        self.on_ground = on_ground
        self._resting = resting

    def specific_force_body(self) -> tuple[float, float, float]:
        """What an ideal accelerometer reads, FRD m/s^2: (thrust + drag + external + ground) / mass, i.e.
        acceleration minus gravity. Resting on the ground: R^T (0, 0, -g)."""
        x = self.state
        q = x[6:10]
        bc = self._bc
        an, ae, ad = self._a_ext
        if self._resting:
            return ned_to_body(q, 0.0, 0.0, -self.params.g_m_s2)
        if self._rail:  # the rail's reaction is sensed: only the vertical acceleration is left
            w1, w2, w3, w4 = x[13], x[14], x[15], x[16]
            if self._ac is not None:
                u7 = rotor_inputs_aero(self._rc, w1, w2, w3, w4, 0.0, 0.0, 0.0)
                d = motion_derivative_aero((bc, self._ac, *self.wind_ned_m_s), x[3], x[4], x[5], x[6], x[7],
                                           x[8], x[9], x[10], x[11], x[12], *u7, an, ae, ad)
            else:
                u6 = rotor_inputs(self._rc, w1, w2, w3, w4, 0.0, 0.0, 0.0)
                d = motion_derivative(bc, x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12], *u6,
                                      an, ae, ad)
            return ned_to_body(q, 0.0, 0.0, d[2] - self.params.g_m_s2)
        if self._ac is not None:  # free-flight drag: (acceleration - gravity) from the derivative itself
            w1, w2, w3, w4 = x[13], x[14], x[15], x[16]
            u = rotor_inputs_aero(self._rc, w1, w2, w3, w4, 0.0, 0.0, 0.0)
            d = motion_derivative_aero((bc, self._ac, *self.wind_ned_m_s), x[3], x[4], x[5], x[6], x[7], x[8],
                                       x[9], x[10], x[11], x[12], *u, an, ae, ad)
            return ned_to_body(q, d[0], d[1], d[2] - self.params.g_m_s2)
        dxy = bc.drag_xy_s
        vn, ve, vd = x[3], x[4], x[5]
        bx, by, bz = ned_to_body(q, an - dxy * vn, ae - dxy * ve, ad - self.params.g_m_s2 - dxy * vd)
        w1, w2, w3, w4 = x[13], x[14], x[15], x[16]
        a_thrust = self._rc.thrust * (w1 * w1 + w2 * w2 + w3 * w3 + w4 * w4)
        qw, qx, qy, qz = q
        vbz = (2.0 * ((qx * qz + qw * qy) * vn + (qy * qz - qw * qx) * ve)
               + (1.0 - 2.0 * (qx * qx + qy * qy)) * vd)
        return bx, by, bz - a_thrust - bc.drag_zr_s * vbz
