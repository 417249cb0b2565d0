"""External disturbances on the plant: the paper's channel sinusoids and timed force/torque events.

Channel disturbances (docs/paper.md, section 6) are added to the channel accelerations,
d_i(t) = amplitude sin(omega t + phase):
- z: up acceleration, m/s^2 -> NED force (0, 0, -m d_z) with the plant mass;
- phi, theta, psi: rad/s^2 about body x, y, z -> body torque I_axis d with the plant inertia, so the angular
  acceleration really is d whatever the uncertainty scaling.
Events add a constant NED force and body torque on [t_s, t_s + duration_s) (e.g. the pushes of scenario 01).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from asmc_link.common.vehicle import CHANNELS, VehicleParams

ZERO3 = (0.0, 0.0, 0.0)
_EVENT_KEYS = ("t_s", "duration_s", "force_up_n", "force_ned_n", "torque_body_n_m")


@dataclass(frozen=True)
class ChannelDisturbance:
    """d(t) = amplitude sin(omega_rad_s t + phase_rad), in the channel's acceleration unit."""

    amplitude: float = 0.0
    omega_rad_s: float = 0.0
    phase_rad: float = 0.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ChannelDisturbance:
        return cls(float(d["amplitude"]), float(d["omega_rad_s"]), float(d["phase_rad"]))

    def value(self, t_s: float) -> float:
        return self.amplitude * math.sin(self.omega_rad_s * t_s + self.phase_rad)


@dataclass(frozen=True)
class DisturbanceEvent:
    """A constant push on [t_s, t_s + duration_s): NED force (force_ned_n plus force_up_n upward), body
    torque."""

    t_s: float
    duration_s: float
    force_up_n: float = 0.0
    force_ned_n: tuple[float, float, float] = ZERO3
    torque_body_n_m: tuple[float, float, float] = ZERO3

    @classmethod
    def from_dict(cls, d: Any, where: str = "disturbance.events[?]") -> DisturbanceEvent:
        """Validated: a clear ValueError naming the bad key and what was expected."""
        if not isinstance(d, Mapping):
            raise ValueError(f"{where}: expected a mapping with keys {', '.join(_EVENT_KEYS)}, got {d!r}")
        unknown = sorted(set(d) - set(_EVENT_KEYS))
        if unknown:
            raise ValueError(f"{where}.{unknown[0]}: unknown key, expected one of {', '.join(_EVENT_KEYS)}")
        for key in ("t_s", "duration_s"):
            if key not in d:
                raise ValueError(f"{where}.{key}: missing, expected a number of seconds")
        t_s = _number(d["t_s"], f"{where}.t_s", "a number of seconds")
        duration_s = _number(d["duration_s"], f"{where}.duration_s", "a number of seconds >= 0")
        if duration_s < 0.0:
            raise ValueError(f"{where}.duration_s: expected a number of seconds >= 0, got {duration_s}")
        force_up_n = _number(d.get("force_up_n", 0.0), f"{where}.force_up_n", "a number of newtons (up)")
        return cls(t_s, duration_s, force_up_n,
                   _vector3(d.get("force_ned_n", ZERO3), f"{where}.force_ned_n", "[north, east, down] N"),
                   _vector3(d.get("torque_body_n_m", ZERO3), f"{where}.torque_body_n_m", "[x, y, z] N m"))


@dataclass(frozen=True)
class DisturbanceConfig:
    """The `disturbance` section: per-channel sinusoids (z, phi, theta, psi) and events."""

    channels: Mapping[str, ChannelDisturbance] = field(
        default_factory=lambda: {c: ChannelDisturbance() for c in CHANNELS})
    events: tuple[DisturbanceEvent, ...] = ()

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> DisturbanceConfig:
        raw = d.get("channels") or {}
        unknown = sorted(set(raw) - set(CHANNELS))
        if unknown:
            raise ValueError(f"disturbance.channels.{unknown[0]}: unknown channel, expected one of "
                             f"{', '.join(CHANNELS)}")
        channels = {c: ChannelDisturbance.from_dict(raw[c]) if c in raw else ChannelDisturbance()
                    for c in CHANNELS}
        events = d.get("events") or []
        if not isinstance(events, Sequence) or isinstance(events, str):
            raise ValueError(f"disturbance.events: expected a list of events, got {events!r}")
        return cls(channels, tuple(DisturbanceEvent.from_dict(e, f"disturbance.events[{i}]")
                                   for i, e in enumerate(events)))


def _number(v: Any, where: str, expected: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"{where}: expected {expected}, got {v!r}")
    return float(v)


def _vector3(v: Any, where: str, expected: str) -> tuple[float, float, float]:
    if isinstance(v, (str, bytes)) or not isinstance(v, Sequence) or len(v) != 3:
        raise ValueError(f"{where}: expected a list of 3 numbers {expected}, got {v!r}")
    x, y, z = (_number(c, where, f"a list of 3 numbers {expected}") for c in v)
    return (x, y, z)


class Disturbance:
    """Evaluates the configured disturbance as the plant's external force (NED, N) and torque (body, N m)."""

    def __init__(self, cfg: DisturbanceConfig, plant_params: VehicleParams):
        self.cfg = cfg
        p = plant_params
        # (amplitude * scale, omega, phase, output index 0..3 = fz, tx, ty, tz) for the non-zero channels
        scale = {"z": -p.mass_kg, "phi": p.ixx_kg_m2, "theta": p.iyy_kg_m2, "psi": p.izz_kg_m2}
        self._waves = tuple((ch.amplitude * scale[name], ch.omega_rad_s, ch.phase_rad, i)
                            for i, (name, ch) in enumerate((n, cfg.channels[n]) for n in CHANNELS)
                            if ch.amplitude != 0.0)
        self._events = tuple((e.t_s, e.t_s + e.duration_s,
                              (e.force_ned_n[0], e.force_ned_n[1], e.force_ned_n[2] - e.force_up_n),
                              e.torque_body_n_m) for e in cfg.events)

    def at(self, t_s: float, plant: object = None
           ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(force_ned_n, torque_body_n_m) at time t_s. `plant` (state or Plant) is accepted for disturbances
        that depend on it; the configured ones do not."""
        out = [0.0, 0.0, 0.0, 0.0]  # fz, tx, ty, tz
        if self._waves:
            sin = math.sin
            for a, w, ph, i in self._waves:
                out[i] += a * sin(w * t_s + ph)
        fn = fe = 0.0
        fz, tx, ty, tz = out
        for t0, t1, f, tau in self._events:
            if t0 <= t_s < t1:
                fn += f[0]
                fe += f[1]
                fz += f[2]
                tx += tau[0]
                ty += tau[1]
                tz += tau[2]
        return (fn, fe, fz), (tx, ty, tz)
