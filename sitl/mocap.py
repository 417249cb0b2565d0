"""Motion capture (Vicon / OptiTrack class) of the simulated vehicle: a pure, seeded sampler.

Every ``control_rate_hz / rate_hz`` control steps the capture takes the truth (position NED, attitude) and
adds white noise (``position_noise_m`` per axis, ``attitude_noise_rad`` per ZYX Euler angle); with probability
``dropout_prob`` the capture is lost; a kept one is delivered ``latency_steps`` control steps later, stamped
with its capture time. ``sample(plant_state, t_s)`` is called once per control step and returns the sample
delivered at that step, or None.

Randomness comes only from the numpy Generator handed in: 6 normals and 1 uniform per capture, drawn whether
the capture is lost or not, so the sequence does not depend on the flight. Not sent over the HIL link:
``sitl.sim.Simulator`` keeps the delivered samples (``mocap_sample``, ``last_mocap``) for whoever needs them.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from asmc_link.common.geometry import euler_from_quat, quat_from_euler

_BLOCK = 1024


@dataclass(frozen=True)
class MocapConfig:
    """The ``sensors.mocap`` section."""

    enabled: bool = False
    rate_hz: float = 100.0
    position_noise_m: float = 0.0005
    attitude_noise_rad: float = 0.002
    latency_steps: int = 2
    dropout_prob: float = 0.0

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> MocapConfig:
        d = dict(d or {})
        names = list(cls.__dataclass_fields__)
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"sensors.mocap.{unknown[0]}: unknown key, expected one of {', '.join(names)}")
        c = cls(**d)
        if not isinstance(c.enabled, bool):
            raise ValueError(f"sensors.mocap.enabled: expected true or false, got {c.enabled!r}")
        if isinstance(c.latency_steps, bool) or not isinstance(c.latency_steps, int) or c.latency_steps < 0:
            raise ValueError(f"sensors.mocap.latency_steps: expected an integer >= 0, got {c.latency_steps!r}")
        if not (c.rate_hz > 0 and c.position_noise_m >= 0 and c.attitude_noise_rad >= 0
                and 0.0 <= c.dropout_prob <= 1.0):
            raise ValueError("sensors.mocap: expected rate_hz > 0, noises >= 0, dropout_prob in [0, 1]")
        return cls(c.enabled, float(c.rate_hz), float(c.position_noise_m), float(c.attitude_noise_rad),
                   int(c.latency_steps), float(c.dropout_prob))


class MocapSample(NamedTuple):
    """One delivered motion-capture sample: what an onboard position filter gets."""

    t_capture_s: float  # when the pose was true (the filter should fuse it at this time)
    t_s: float  # when it was delivered (t_capture_s + latency)
    position_ned_m: tuple[float, float, float]
    euler_rad: tuple[float, float, float]  # roll, pitch, yaw (ZYX), noisy
    q: tuple[float, float, float, float]  # the same attitude as a quaternion body -> NED


class Mocap:
    """The sampler (module docstring). ``control_rate_hz``: how often ``sample`` is called."""

    def __init__(self, cfg: MocapConfig, rng: Any, control_rate_hz: float):
        r = control_rate_hz / cfg.rate_hz
        every = int(round(r))
        if every < 1 or abs(r - every) > 1e-9 * r:
            raise ValueError(f"sensors.mocap.rate_hz = {cfg.rate_hz!r} must divide the control rate "
                             f"{control_rate_hz!r}")
        self.cfg = cfg
        self.every = every
        self.rate_hz = control_rate_hz
        self._rng = rng
        self._n: list[float] = []
        self._u: list[float] = []
        self._i = 0
        self._queue: deque[tuple[int, MocapSample]] = deque()
        self.captures = 0
        self.dropped = 0
        self.delivered = 0

    def _draw(self) -> tuple[list[float], float]:
        i = self._i
        if i >= len(self._u):
            self._n = self._rng.standard_normal(6 * _BLOCK).tolist()
            self._u = self._rng.random(_BLOCK).tolist()
            i = 0
        self._i = i + 1
        return self._n[6 * i:6 * i + 6], self._u[i]

    def sample(self, plant_state: Sequence[float], t_s: float) -> MocapSample | None:
        """The sample delivered at control time t_s (None: nothing this step). Call once per control step."""
        k = int(round(t_s * self.rate_hz))
        if k % self.every == 0:
            c = self.cfg
            n, u = self._draw()
            self.captures += 1
            if u < c.dropout_prob:
                self.dropped += 1
            else:
                sp = c.position_noise_m
                sa = c.attitude_noise_rad
                roll, pitch, yaw = euler_from_quat(*plant_state[6:10])
                roll += sa * n[3]
                pitch += sa * n[4]
                yaw = math.atan2(math.sin(yaw + sa * n[5]), math.cos(yaw + sa * n[5]))
                s = MocapSample(t_s, t_s + c.latency_steps / self.rate_hz,
                                (plant_state[0] + sp * n[0], plant_state[1] + sp * n[1], plant_state[2] + sp * n[2]),
                                (roll, pitch, yaw), quat_from_euler(roll, pitch, yaw))
                self._queue.append((k + c.latency_steps, s))
        q = self._queue
        if q and q[0][0] <= k:
            self.delivered += 1
            return q.popleft()[1]
        return None
