"""What the four-channel controllers share: strict gain dataclasses, the live gain table behind the GCS
parameter protocol, and a base class holding the nominal model, the saturation and the switching choice."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields, replace
from typing import Any, ClassVar

from asmc_link.common.vehicle import CHANNELS, VehicleParams
from asmc_link.onboard.control.model import NominalModel
from asmc_link.onboard.control.saturation import SATURATIONS

SWITCHINGS = ("sign", "tanh")
TAU = 2.0 * math.pi


def strict_kwargs(cls: type, d: Mapping[str, Any]) -> dict[str, Any]:
    """d as constructor arguments of dataclass cls, ValueError unless its keys are exactly cls's fields."""
    names = [f.name for f in fields(cls)]
    unknown = sorted(set(d) - set(names))
    missing = [n for n in names if n not in d]
    if unknown or missing:
        raise ValueError(f"{cls.__name__}: unknown keys {unknown}, missing keys {missing}; expected {names}")
    return dict(d)


class ChannelGains:
    """Base of one channel's gain dataclass: ``from_dict`` takes exactly the dataclass's fields."""

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]):
        return cls(**strict_kwargs(cls, d))


def tracking(est, ref) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """Per channel (z, phi, theta, psi): the error estimate - reference (yaw wrapped to [-pi, pi]) and the
    measured rate (vertical speed up, body rates), as the sliding-mode laws use them."""
    rz, rphi, rth, rpsi = ref
    return ((est.z_m - rz[0], est.phi_rad - rphi[0], est.theta_rad - rth[0],
             math.remainder(est.psi_rad - rpsi[0], TAU)),
            (est.vz_m_s, est.p_rad_s, est.q_rad_s, est.r_rad_s))


def check_positive(owner: object, *names: str) -> None:
    """ValueError unless each named attribute is a finite number > 0."""
    for n in names:
        v = getattr(owner, n)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0.0:
            raise ValueError(f"{type(owner).__name__}.{n} must be a finite number > 0, got {v!r}")


def check_switching(switching: str) -> None:
    if switching not in SWITCHINGS:
        raise ValueError(f"unknown switching {switching!r}; allowed: {', '.join(SWITCHINGS)}")


def check_saturation(saturation: str) -> None:
    if saturation not in SATURATIONS:
        raise ValueError(f"unknown saturation {saturation!r}; allowed: {', '.join(SATURATIONS)}")


def channel_gains(owner: str, channels: Any, gains_cls: Any) -> dict[str, Any]:
    """The `channels` mapping of a controller config, each value parsed into `gains_cls`."""
    if not isinstance(channels, Mapping):
        raise ValueError(f"{owner}.channels must be a mapping channel -> gains")
    if sorted(channels) != sorted(CHANNELS):
        raise ValueError(f"{owner}.channels must have exactly {CHANNELS}, got {sorted(channels)}")
    return {k: v if isinstance(v, gains_cls) else gains_cls.from_dict(v) for k, v in channels.items()}


@dataclass(frozen=True)
class SwitchedConfig:
    """YAML controller.<type> of a sliding-mode controller: the switching function and the four channels'
    gains; subclasses name their per-channel gains dataclass in GAINS."""

    GAINS: ClassVar[type]
    switching: str
    channels: Mapping[str, Any]

    def __post_init__(self) -> None:
        check_switching(self.switching)
        channel_gains(type(self).__name__, self.channels, self.GAINS)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]):
        kw = strict_kwargs(cls, {**{f.name: f.default for f in fields(cls) if f.init and f.default is not MISSING},
                                 **d})
        kw["channels"] = channel_gains(cls.__name__, kw["channels"], cls.GAINS)
        return cls(**kw)


class GainTable:
    """The live per-channel gains of a controller, settable by name in flight (GCS parameter protocol).

    Indexing by channel gives that channel's frozen gains dataclass; `set_value` replaces it with a validated
    copy and calls `on_change(channel_index)` so the controller refreshes its hot-path constants. No state is
    reset.
    """

    def __init__(self, gains: Mapping[str, Any], on_change) -> None:
        self._gains = {ch: gains[ch] for ch in CHANNELS}
        self._on_change = on_change
        self._names = tuple(f.name for f in fields(self._gains[CHANNELS[0]]))

    def names(self) -> tuple[str, ...]:
        return self._names

    def __getitem__(self, channel: str):
        return self._gains[channel]

    def __iter__(self):
        return iter(CHANNELS)

    def __len__(self) -> int:
        return len(CHANNELS)

    def items(self):
        return self._gains.items()

    def value(self, channel: str, name: str) -> float:
        self._check(channel, name)
        return float(getattr(self._gains[channel], name))

    def set_value(self, channel: str, name: str, value: float) -> None:
        """ValueError for an unknown channel or name or an invalid value (the old gains then stay)."""
        self._check(channel, name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"gain {channel}.{name}: not a number: {value!r}") from None
        self._gains[channel] = replace(self._gains[channel], **{name: v})  # validates
        self._on_change(CHANNELS.index(channel))

    def _check(self, channel: str, name: str) -> None:
        if channel not in self._gains:
            raise ValueError(f"unknown channel {channel!r}; allowed: {', '.join(CHANNELS)}")
        if name not in self._names:
            raise ValueError(f"unknown gain {name!r}; allowed: {', '.join(self._names)}")


class ChannelController:
    """Base of the four-channel controllers: subclasses define `_refresh(i)` (hot-path constants of channel
    i from its gains), `reset` and `step`. `switching` is None for controllers without a switching term."""

    def __init__(self, nominal: VehicleParams, channels: Mapping[str, Any], saturation: str,
                 switching: str | None = None) -> None:
        check_saturation(saturation)
        self.nominal = nominal
        self.saturation = saturation
        if switching is not None:
            self.switching = switching
        self._model = NominalModel(nominal)
        self._umax = nominal.u_max
        self._k: list[tuple[float, ...]] = [()] * 4
        self.gains = GainTable(channels, self._refresh)
        for i in range(4):
            self._refresh(i)
        self.reset()

    @property
    def switching(self) -> str:
        """'sign' or 'tanh' (tanh(s / boundary_layer)); settable in flight."""
        return self._switching

    @switching.setter
    def switching(self, value: str) -> None:
        check_switching(value)
        self._switching = value
        self._sw_tanh = value == "tanh"

    # --- gains (GCS parameter protocol) ---
    def gain_names(self) -> tuple[str, ...]:
        """Names settable per channel with `set_gain`."""
        return self.gains.names()

    def get_gain(self, channel: str, name: str) -> float:
        return self.gains.value(channel, name)

    def set_gain(self, channel: str, name: str, value: float) -> None:
        """Change one gain in flight (validated; initial values such as pi0 act at the next reset)."""
        self.gains.set_value(channel, name, value)

    def deliver(self, out, achieved):
        """Saturation 'delivered': `out` (this tick's `ControlOutput`) with Delta u = u - achieved, the channel
        inputs of the rotor speeds the mixer commanded (`MixResult.achieved`). The autopilot calls it after
        mixing; controllers with an auxiliary system also take it as their next Delta u."""
        u = out.u
        return out._replace(du=(u[0] - achieved[0], u[1] - achieved[1], u[2] - achieved[2], u[3] - achieved[3]))

    def _refresh(self, i: int) -> None:
        raise NotImplementedError

    def reset(self) -> None:
        raise NotImplementedError
