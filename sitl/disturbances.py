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


# ----------------------------------------------------------------------------------------------------------
# Wind: steady plus gusts, acting through the airspeed (sitl.plant with an `AeroParams`)


@dataclass(frozen=True)
class WindConfig:
    """The `disturbance.wind` section. Wind velocity (NED, m/s, the air's motion over the ground):

        w(t) = steady_ned_m_s + g(t),  per axis i  g_i[k+1] = a g_i[k] + gust_std_m_s[i] sqrt(1 - a^2) n_i[k],
        a = exp(-dt / gust_time_constant_s),  n ~ N(0, 1) from the seeded Generator handed in.

    A first-order Gauss-Markov process (Dryden's turbulence spectrum to first order: the longitudinal Dryden
    filter is sigma sqrt(2 L / (pi V)) / (1 + L/V s), i.e. a time constant tau = L / V; MIL-F-8785C). It
    starts in its stationary distribution, so the gust std is gust_std_m_s at every time."""

    enabled: bool = False
    steady_ned_m_s: tuple[float, float, float] = ZERO3
    gust_std_m_s: tuple[float, float, float] = ZERO3
    gust_time_constant_s: float = 1.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> WindConfig:
        d = dict(d or {})
        w = "disturbance.wind"
        keys = ("enabled", "steady_ned_m_s", "gust_std_m_s", "gust_time_constant_s")
        unknown = sorted(set(d) - set(keys))
        if unknown:
            raise ValueError(f"{w}.{unknown[0]}: unknown key, expected one of {', '.join(keys)}")
        enabled = d.get("enabled", False)
        if not isinstance(enabled, bool):
            raise ValueError(f"{w}.enabled: expected true or false, got {enabled!r}")
        steady = _vector3(d.get("steady_ned_m_s", ZERO3), f"{w}.steady_ned_m_s", "[north, east, down] m/s")
        std = _vector3(d.get("gust_std_m_s", ZERO3), f"{w}.gust_std_m_s", "[north, east, down] m/s >= 0")
        if min(std) < 0.0:
            raise ValueError(f"{w}.gust_std_m_s: expected standard deviations >= 0, got {list(std)}")
        tau = _number(d.get("gust_time_constant_s", 1.0), f"{w}.gust_time_constant_s", "a time > 0")
        if tau <= 0.0:
            raise ValueError(f"{w}.gust_time_constant_s: expected a time > 0, got {tau}")
        return cls(enabled, steady, std, tau)


class Wind:
    """The wind of `WindConfig`, stepped once per control period: `step()` returns the wind (NED m/s) to hold
    over the coming period and then advances the gusts. Deterministic for the Generator's seed."""

    def __init__(self, cfg: WindConfig, rng: Any, dt_s: float, block: int = 1024):
        self.cfg = cfg
        self._rng = rng
        self._block = block
        a = math.exp(-dt_s / cfg.gust_time_constant_s)
        self._a = a
        b = math.sqrt(max(0.0, 1.0 - a * a))
        self._b = tuple(s * b for s in cfg.gust_std_m_s)
        self._gusty = any(s > 0.0 for s in cfg.gust_std_m_s)
        self._buf: list[float] = []
        self._i = 0
        self.gust = [0.0, 0.0, 0.0]
        if self._gusty:
            n0, n1, n2 = self._take3()
            sn, se, sd = cfg.gust_std_m_s
            self.gust = [sn * n0, se * n1, sd * n2]  # stationary start
        self.current: tuple[float, float, float] = self._total()

    def _take3(self) -> tuple[float, float, float]:
        i = self._i
        if i + 3 > len(self._buf):
            self._buf = self._rng.standard_normal(3 * self._block).tolist()
            i = 0
        self._i = i + 3
        b = self._buf
        return b[i], b[i + 1], b[i + 2]

    def _total(self) -> tuple[float, float, float]:
        sn, se, sd = self.cfg.steady_ned_m_s
        g = self.gust
        return (sn + g[0], se + g[1], sd + g[2])

    def step(self) -> tuple[float, float, float]:
        out = self.current
        if self._gusty:
            n0, n1, n2 = self._take3()
            a = self._a
            bn, be, bd = self._b
            g = self.gust
            g[0] = a * g[0] + bn * n0
            g[1] = a * g[1] + be * n1
            g[2] = a * g[2] + bd * n2
            self.current = self._total()
        return out
