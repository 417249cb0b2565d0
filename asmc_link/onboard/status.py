"""The vehicle as the outside sees it: a read-only snapshot of the autopilot (`Autopilot.status()`), so that the
telemetry streams and logs never reach into the autopilot's attributes."""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from asmc_link.common.protocol import FlightMode, FlightState
from asmc_link.onboard.control.base import ControlOutput, Estimate, Reference


class VehicleStatus(NamedTuple):
    """What the vehicle shows the outside (telemetry streams, logs): built at most once per tick and after a command,
    only when asked for, read-only (a NamedTuple: a frozen dataclass costs several microseconds more to build, in a
    5 ms control period)."""

    t_us: int  # vehicle time of the last sensor step (0 before the first)
    state: FlightState
    armed: bool
    est: Estimate | None
    ref: Reference
    setpoint: tuple[float, float, float, float]  # altitude_m, roll, pitch, yaw
    out: ControlOutput
    motors_norm: tuple[float, float, float, float]
    sensors_lost: tuple[bool, ...]  # per health.IMU .. health.FLOW
    horizontal: tuple[float, float, float, float]  # x, y, vx, vy NED from the estimator where it has them, else 0
    position_ok: bool = False  # the horizontal position is absolute (motion capture), not dead-reckoned
    mode: FlightMode = FlightMode.READY  # the flight mode (HEARTBEAT custom_mode)
    battery: Any = None  # battery.BatteryEstimate of the battery monitor, None before its first sample
    local_position_ok: bool = False  # the horizontal position is valid: absolute, or dead-reckoned on fresh flow

    @property
    def target(self) -> tuple[float, float, float, float, float]:
        """(altitude, climb rate, roll, pitch, yaw) the controller is flying to: the reference in the air."""
        if self.state in (FlightState.DISARMED, FlightState.ARMED):
            a, r, p, y = self.setpoint
            return a, 0.0, r, p, y
        ref = self.ref
        return ref.z[0], ref.z[1], ref.phi[0], ref.theta[0], ref.psi[0]


def horizontal_of(estimator: Any) -> tuple[float, float, float, float]:
    """(x, y, vx, vy) NED from the estimator where it has them (finite), else zeros."""
    x = y = vx = vy = 0.0
    try:
        pos = getattr(estimator, "position_ned", None)
        if pos is not None:
            x, y = float(pos[0]), float(pos[1])
        vel = getattr(estimator, "velocity_ned", None)
        if vel is not None:
            vx, vy = float(vel[0]), float(vel[1])
    except Exception:  # noqa: BLE001 - an estimator without usable horizontal state
        return 0.0, 0.0, 0.0, 0.0
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(vx) and math.isfinite(vy)):
        return 0.0, 0.0, 0.0, 0.0
    return x, y, vx, vy
