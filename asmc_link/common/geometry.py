"""Frames and angles, once for every process: world NED, body FRD, quaternions (qw, qx, qy, qz) body -> NED,
ZYX Euler angles (roll, pitch, yaw), and the flat-earth map between local NED metres and geodetic degrees
around a home. Scalar functions use ``math`` (cheap at 200 Hz); the ``*_array`` ones take numpy arrays for
the ground-side analysis."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius: the flat-earth map of GLOBAL_POSITION_INT
_TWO_PI = 2.0 * math.pi


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi) by the modulo (the autopilot's references and errors)."""
    return (a + math.pi) % _TWO_PI - math.pi


def wrap_pi_atan2(a: float) -> float:
    """Angle wrapped to [-pi, pi] through atan2 (the attitude filter's innovations). Kept apart from
    ``wrap_pi``: the two differ in the last bit, and flights must stay bit-identical."""
    return math.atan2(math.sin(a), math.cos(a))


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> quaternion (qw, qx, qy, qz), body -> NED (MAVLink's q fields)."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def euler_from_quat(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float]:
    """Unit quaternion body -> NED -> ZYX Euler (roll, pitch, yaw), rad."""
    sp = 2.0 * (qw * qy - qx * qz)
    sp = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
    return (math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy)), math.asin(sp),
            math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))


def euler_from_any_quat(q: Sequence[Any]) -> tuple[float, float, float] | None:
    """ZYX Euler angles of a quaternion from outside (normalised first); None if q is not four finite numbers
    with a norm above 1e-6."""
    if len(q) != 4 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in q):
        return None
    n = math.sqrt(sum(c * c for c in q))
    if n < 1e-6:
        return None
    w, x, y, z = (c / n for c in q)
    return euler_from_quat(w, x, y, z)


def dcm_from_quat(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """Row-major rotation matrix body -> world of a unit quaternion."""
    return (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz), 2.0 * (qx * qz + qw * qy),
            2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz - qw * qx),
            2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))


def ned_to_body(q: Sequence[float], vn: float, ve: float, vd: float) -> tuple[float, float, float]:
    """R^T v: a NED vector in the body frame, for the quaternion q = (qw, qx, qy, qz)."""
    qw, qx, qy, qz = q
    return ((1.0 - 2.0 * (qy * qy + qz * qz)) * vn
            + 2.0 * ((qx * qy + qw * qz) * ve + (qx * qz - qw * qy) * vd),
            (1.0 - 2.0 * (qx * qx + qz * qz)) * ve
            + 2.0 * ((qx * qy - qw * qz) * vn + (qy * qz + qw * qx) * vd),
            (1.0 - 2.0 * (qx * qx + qy * qy)) * vd
            + 2.0 * ((qx * qz + qw * qy) * vn + (qy * qz - qw * qx) * ve))


def ned_to_geodetic(north_m: float, east_m: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """(lat, lon) in degrees of a local NED offset from home (lat0, lon0): flat earth, fine within kilometres."""
    lat = lat0_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = lon0_deg + math.degrees(east_m / (EARTH_RADIUS_M * max(1e-6, math.cos(math.radians(lat0_deg)))))
    return lat, lon


def geodetic_to_ned(lat_deg: float, lon_deg: float, lat0_deg: float, lon0_deg: float) -> tuple[float, float]:
    """(north, east) in metres of (lat, lon) from home (lat0, lon0): the inverse of ``ned_to_geodetic``."""
    north = math.radians(lat_deg - lat0_deg) * EARTH_RADIUS_M
    east = math.radians(lon_deg - lon0_deg) * EARTH_RADIUS_M * max(1e-6, math.cos(math.radians(lat0_deg)))
    return north, east


def wrap_pi_array(a: Any) -> Any:
    """Angles (numpy array) wrapped to [-pi, pi)."""
    import numpy as np

    return (np.asarray(a, dtype=float) + math.pi) % _TWO_PI - math.pi


def euler_from_quat_array(qw: Any, qx: Any, qy: Any, qz: Any) -> tuple[Any, Any, Any]:
    """ZYX Euler angles (roll, pitch, yaw) of numpy arrays of body -> NED quaternions."""
    import numpy as np

    roll = np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1.0, 1.0))
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return roll, pitch, yaw
