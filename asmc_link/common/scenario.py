"""Reference schedules of a scenario (``scenario.references`` in the configuration).

Each channel is piecewise constant: ``[[t_s, value], ...]`` with t_s strictly increasing from 0 (validated
by ``asmc_link.common.config``). The value at time t is that of the last breakpoint with t_s <= t (the first value
before 0). Steps carry no rate or acceleration: ``at(t)`` gives each channel ``(value, 0.0, 0.0)``, as the
``Reference`` NamedTuple below says (position, rate, acceleration).

Cheap at 200 Hz: all channels' breakpoints are merged once into one sorted list of segment start times, and a
``Reference`` is prebuilt per segment, so ``at(t)`` is one bisection and no allocation.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

from asmc_link.common.vehicle import CHANNELS

__all__ = ["Reference", "Schedule", "ReferenceSchedule"]


class Reference(NamedTuple):
    """Per channel: position, rate, acceleration of the reference (chi_1d, chi_1d', chi_2d')."""

    z: tuple[float, float, float]
    phi: tuple[float, float, float]
    theta: tuple[float, float, float]
    psi: tuple[float, float, float]


class Schedule:
    """A piecewise-constant signal from ``[[t_s, value], ...]`` (t_s strictly increasing)."""

    __slots__ = ("times", "values")

    def __init__(self, points: Iterable[Sequence[float]]) -> None:
        pts = [(float(t), float(v)) for t, v in points]
        if not pts:
            raise ValueError("a schedule needs at least one [t_s, value] point")
        for (t0, _), (t1, _) in zip(pts, pts[1:], strict=False):
            if not t1 > t0:
                raise ValueError(f"schedule times must increase strictly, got {t0} then {t1}")
        self.times: list[float] = [t for t, _ in pts]
        self.values: list[float] = [v for _, v in pts]

    def __call__(self, t_s: float) -> float:
        i = bisect_right(self.times, t_s) - 1
        return self.values[i if i > 0 else 0]

    value = __call__

    def change_times(self) -> list[float]:
        """Times after the start at which the value actually changes."""
        steps = zip(self.times[1:], self.values, self.values[1:], strict=False)
        return [t for t, v0, v1 in steps if v1 != v0]

    def __repr__(self) -> str:
        return f"Schedule({[[t, v] for t, v in zip(self.times, self.values, strict=False)]})"


class ReferenceSchedule:
    """The four channel schedules of a scenario, with its initial state and duration."""

    def __init__(self, schedules: dict[str, Schedule], initial: dict[str, float] | None = None,
                 duration_s: float = math.inf) -> None:
        missing = [ch for ch in CHANNELS if ch not in schedules]
        if missing:
            raise ValueError(f"reference schedules missing for {', '.join(missing)}")
        self.schedules = {ch: schedules[ch] for ch in CHANNELS}
        self.initial: dict[str, float] = dict(initial or {})
        self.duration_s = float(duration_s)
        starts = sorted({t for s in self.schedules.values() for t in s.times})
        self._starts = starts
        self._refs = [
            Reference(*((self.schedules[ch](t), 0.0, 0.0) for ch in CHANNELS))  # type: ignore[arg-type]
            for t in starts
        ]

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> ReferenceSchedule:
        sc = cfg["scenario"]
        refs = sc["references"]
        return cls({ch: Schedule(refs[ch]) for ch in CHANNELS}, initial=sc["initial"],
                   duration_s=sc["duration_s"])

    def at(self, t_s: float) -> Reference:
        """The reference at time t_s: per channel (value, 0.0, 0.0)."""
        i = bisect_right(self._starts, t_s) - 1
        return self._refs[i if i > 0 else 0]

    __call__ = at

    def values_at(self, t_s: float) -> tuple[float, float, float, float]:
        """The four reference positions (z, phi, theta, psi) at t_s."""
        r = self.at(t_s)
        return (r.z[0], r.phi[0], r.theta[0], r.psi[0])

    def change_times(self, channel: str | None = None) -> list[float]:
        """Sorted times after 0 at which any channel's reference (or the given channel's) steps."""
        if channel is not None:
            return self.schedules[channel].change_times()
        return sorted({t for s in self.schedules.values() for t in s.change_times()})

    def segments(self, channel: str | None = None, t_end_s: float | None = None) -> list[tuple[float, float]]:
        """(start, end) of the constant-reference segments up to t_end_s (default: the scenario duration)."""
        end = self.duration_s if t_end_s is None else float(t_end_s)
        edges = [0.0] + [t for t in self.change_times(channel) if t < end] + [end]
        return list(zip(edges[:-1], edges[1:], strict=False))
