"""The vehicle's MAVLink parameters (docs/architecture.md, section 4): every controller gain per channel,
plus the autopilot's limits and failsafe settings. All values are float32 (MAV_PARAM_TYPE_REAL32).

Naming (at most 16 characters, the MAVLink param_id limit; upper case; index order is the order below):

    <CTRL>_<CH>_<GAIN>     a controller gain, e.g. ASMC_Z_LAM, ASMC_PHI_PIBAR, ASMC_THE_KAPPA, SMC_PSI_K
        CTRL  the flying controller type, upper case (ASMC, SMC, ...); only that controller's gains are listed
        CH    Z, PHI, THE, PSI  (channels z, phi, theta, psi)
        GAIN  the gain's name without underscores, upper case (lam -> LAM, pi_bar -> PIBAR, pi0 -> PI0),
              with boundary_layer -> BL
    GF_ALT_MIN, GF_ALT_MAX  geofence: commanded altitudes (takeoff, setpoints) must lie in [min, max], m
    LIM_TILT_MAX            largest commanded |roll| and |pitch|, rad (< pi/2)
    TKO_ALT                 takeoff altitude when MAV_CMD_NAV_TAKEOFF gives none (param7 NaN), m
    TKO_CLIMB_RATE          takeoff ramp rate, m/s
    LND_DESC_RATE           landing ramp rate, m/s
    RTL_ALT                 return to launch: climb to this altitude first if lower, m
    FS_GCS_TIMEOUT          GCS heartbeat loss timeout, s of vehicle time
    FS_GCS_ACTION           what GCS loss does while flying: 0 none, 1 land
    FS_SNS_TIMEOUT          sensor loss timeout (no usable IMU, or neither sonar nor baro), s of vehicle time
    FS_SNS_ACTION           what sensor loss does in the air: 0 land, 1 cut (motors off)
    GF_ALT_MARGIN           geofence breach: estimated altitude above GF_ALT_MAX + this while flying, m
    FS_FENCE_ACTION         what a geofence breach does: 0 none (warning only), 1 land
    MIS_TAKEOFF_ALT         PX4's name for TKO_ALT (the same setting): MAVSDK's action.takeoff() reads it for
                            any autopilot that is not ArduPilot and sends it as MAV_CMD_NAV_TAKEOFF param7
                            (without it: "Unknown parameter", param7 = 0, and the takeoff is refused)
    BAT1_CAPACITY           battery capacity for coulomb counting, mAh (PX4's name)
    BAT1_R_INTERNAL         battery internal resistance for the voltage seed's load correction, ohm
    BAT_LOW_THR             remaining charge (0..1) below which the low-battery warning is said
    BAT_CRIT_THR            remaining charge below which COM_LOW_BAT_ACT acts and arming is refused
    COM_LOW_BAT_ACT         what a critical battery does in flight: 0 warn, 1 rtl (home with an absolute
                            position, else land), 2 land (PX4's numbering)

The gains are the controller's own (`get_gain` / `set_gain`, settable in flight); the autopilot values live in
`AutopilotSettings`, seeded from `controller.limits` and `controller.failsafe`. Every parameter's bounds, units,
description and the reason for its range come from the one rule table (`asmc_link.common.rules`, the same rules
the configuration loader applies to the key behind it): a PARAM_SET outside them is refused with a one-line
reason naming the value and the unit, and `ParamTable.meta_at` gives QGC-style metadata. Names match exactly.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from asmc_link.common import config as cfgmod
from asmc_link.common import rules

CHANNEL_TAGS = {"z": "Z", "phi": "PHI", "theta": "THE", "psi": "PSI"}
GAIN_ABBREV = {"boundary_layer": "BL"}
PARAM_ID_LEN = 16
MAV_PARAM_TYPE_REAL32 = 9  # the only type served and accepted
FLOAT32_MAX = 3.4028234663852886e38
FAILSAFE_ACTIONS = cfgmod.FAILSAFE_ACTIONS  # FS_GCS_ACTION value = index
SENSOR_FAILSAFE_ACTIONS = cfgmod.SENSOR_FAILSAFE_ACTIONS  # FS_SNS_ACTION value = index
BATTERY_ACTIONS = rules.BATTERY_ACTIONS  # COM_LOW_BAT_ACT value = index

# (parameter, AutopilotSettings attribute, configuration key), in index order.
SETTINGS_PARAMS: tuple[tuple[str, str, str], ...] = (
    ("GF_ALT_MIN", "min_altitude_m", "controller.limits.min_altitude_m"),
    ("GF_ALT_MAX", "max_altitude_m", "controller.limits.max_altitude_m"),
    ("LIM_TILT_MAX", "max_tilt_rad", "controller.limits.max_tilt_rad"),
    ("TKO_ALT", "takeoff_altitude_m", "controller.limits.takeoff_altitude_m"),
    ("TKO_CLIMB_RATE", "climb_rate_m_s", "controller.limits.climb_rate_m_s"),
    ("LND_DESC_RATE", "descent_rate_m_s", "controller.limits.descent_rate_m_s"),
    ("FS_GCS_TIMEOUT", "gcs_timeout_s", "controller.failsafe.gcs_timeout_s"),
    ("FS_GCS_ACTION", "failsafe_action", "controller.failsafe.action"),
    ("FS_SNS_TIMEOUT", "sensor_timeout_s", "controller.failsafe.sensor_timeout_s"),
    ("FS_SNS_ACTION", "sensor_action", "controller.failsafe.sensor_action"),
    ("GF_ALT_MARGIN", "fence_margin_m", "controller.failsafe.fence_margin_m"),
    ("FS_FENCE_ACTION", "fence_action", "controller.failsafe.fence_action"),
    ("MIS_TAKEOFF_ALT", "takeoff_altitude_m", "controller.limits.takeoff_altitude_m"),  # PX4's name, MAVSDK's
    ("BAT1_CAPACITY", "battery_capacity_mah", "controller.battery.capacity_mah"),
    ("BAT1_R_INTERNAL", "battery_r_internal_ohm", "controller.battery.r_internal_ohm"),
    ("BAT_LOW_THR", "battery_low_thr", "controller.battery.low_threshold"),
    ("BAT_CRIT_THR", "battery_crit_thr", "controller.battery.critical_threshold"),
    ("COM_LOW_BAT_ACT", "battery_action", "controller.battery.action"),
    ("RTL_ALT", "rtl_altitude_m", "controller.limits.rtl_altitude_m"),
)
_KEY_OF_ATTR = {attr: key for _, attr, key in SETTINGS_PARAMS}
_KEY_OF_ATTR["require_gcs_heartbeat"] = "controller.failsafe.require_gcs_heartbeat"
_KEY_OF_ATTR["battery_voltage_filter_s"] = "controller.battery.voltage_filter_s"
_KEY_OF_ATTR["battery_current_filter_s"] = "controller.battery.current_filter_s"
# not a parameter, but LIM_TILT_MAX may not go below it (its rule: <= controller.limits.max_tilt_rad)
_KEY_OF_ATTR["position_max_tilt_rad"] = "controller.position.max_tilt_rad"


def f32(v: float) -> float:
    """v rounded to the nearest float32 (what travels in PARAM_VALUE)."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


def gain_param_name(controller_type: str, channel: str, gain: str) -> str:
    tag = CHANNEL_TAGS[channel]
    g = GAIN_ABBREV.get(gain, gain.replace("_", "")).upper()
    name = f"{controller_type.upper()}_{tag}_{g}"
    if len(name) > PARAM_ID_LEN:
        raise ValueError(f"parameter name {name!r} is longer than {PARAM_ID_LEN} characters")
    return name


def gain_key(controller_type: str, channel: str, gain: str) -> str:
    """The configuration key behind a gain parameter: controller.<type>.channels.<channel>.<gain>."""
    return f"controller.{controller_type}.channels.{channel}.{gain}"


def _nested(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for dotted, v in flat.items():
        node = out
        *head, last = dotted.split(".")
        for k in head:
            node = node.setdefault(k, {})
        node[last] = v
    return out


# ---- the autopilot's own settings ----------------------------------------------------------------------------

@dataclass
class AutopilotSettings:
    """controller.limits and controller.failsafe, live (changed by PARAM_SET)."""

    min_altitude_m: float
    max_altitude_m: float
    max_tilt_rad: float
    takeoff_altitude_m: float
    climb_rate_m_s: float
    descent_rate_m_s: float
    gcs_timeout_s: float
    failsafe_action: str
    require_gcs_heartbeat: bool
    sensor_timeout_s: float = 0.2
    sensor_action: str = "land"
    fence_margin_m: float = 0.3
    fence_action: str = "land"
    battery_capacity_mah: float = 660.0
    battery_r_internal_ohm: float = 0.07
    battery_low_thr: float = 0.15
    battery_crit_thr: float = 0.07
    battery_action: str = "land"
    battery_voltage_filter_s: float = 1.0
    battery_current_filter_s: float = 1.0
    rtl_altitude_m: float = 1.0
    position_max_tilt_rad: float = 0.35  # controller.position.max_tilt_rad: the tilt the position loop commands

    @classmethod
    def from_config(cls, cfg: dict) -> AutopilotSettings:
        from asmc_link.common.typed import typed  # (msgspec is imported on first use only)

        c = typed(cfg).controller
        lim, fs, bat = c.limits, c.failsafe, c.battery
        s = cls(lim.min_altitude_m, lim.max_altitude_m, lim.max_tilt_rad, lim.takeoff_altitude_m,
                lim.climb_rate_m_s, lim.descent_rate_m_s, fs.gcs_timeout_s, fs.action, fs.require_gcs_heartbeat,
                fs.sensor_timeout_s, fs.sensor_action, fs.fence_margin_m, fs.fence_action,
                bat.capacity_mah, bat.r_internal_ohm, bat.low_threshold, bat.critical_threshold, bat.action,
                bat.voltage_filter_s, bat.current_filter_s, lim.rtl_altitude_m, c.position.max_tilt_rad)
        err = s.problem()
        if err is not None:
            path, what, value = err
            raise cfgmod.ConfigError("configuration", path, what, value)
        return s

    def as_config(self) -> dict[str, Any]:
        """The settings in the configuration's shape ({"controller": {"limits": ..., "failsafe": ...}}; with the
        position loop's tilt, which LIM_TILT_MAX must not go below)."""
        return _nested({key: getattr(self, attr) for attr, key in _KEY_OF_ATTR.items()})

    def problem(self) -> tuple[str, str, object] | None:
        """(key path, expectation, value) of the first value its rule (asmc_link.common.rules) refuses, or None."""
        cfg = self.as_config()
        for attr, key in _KEY_OF_ATTR.items():
            rule = rules.rule_for(key)
            v = getattr(self, attr)
            exp = None if rule is None else rules.expectation(rule, v, rules.Ctx(cfg, tuple(key.split("."))))
            if exp is not None:
                return key, exp, v
        return None


# ---- the table -----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParamMeta:
    """One parameter's metadata, as QGC's parameter metadata has it (from the rule table).

    ``min``/``max`` are the bounds (``min_open``/``max_open``: the bound itself is refused); an enum parameter
    (``values`` non-empty) takes the index of a value: 0 .. len(values) - 1."""

    name: str
    key: str  # the configuration key behind it
    units: str
    min: float | None
    max: float | None
    min_open: bool
    max_open: bool
    description: str
    reason: str
    values: tuple[str, ...] = ()


def _meta(name: str, key: str) -> ParamMeta:
    rule = rules.rule_for(key)
    if rule is None:  # a controller registered without rules: its own validation only
        return ParamMeta(name, key, "", None, None, False, False, "", "")
    if rule.kind == "choice":
        n = len(rule.choices)
        return ParamMeta(name, key, "", 0.0, float(n - 1), False, False, rule.description, rule.reason,
                         tuple(str(c) for c in rule.choices))
    return ParamMeta(name, key, rules.units_of(rule, key), rule.min, rule.max, rule.min_open, rule.max_open,
                     rule.description, rule.reason)


def meta_by_name(cfg: dict) -> dict[str, ParamMeta]:
    """Every parameter name the vehicle can have (each registered controller's gains and the settings) with its
    metadata, from the configuration alone: what a ground station shows beside PARAM_VALUE (QGC reads the same
    from parameter metadata), without a vehicle."""
    out = {name: _meta(name, key) for name, _attr, key in SETTINGS_PARAMS}
    for kind, section in cfg["controller"].items():
        channels = section.get("channels") if isinstance(section, dict) else None
        if not isinstance(channels, dict):
            continue
        for ch, gains in channels.items():
            if ch not in CHANNEL_TAGS or not isinstance(gains, dict):
                continue
            for gain in gains:
                try:
                    name = gain_param_name(kind, ch, gain)
                except ValueError:
                    continue
                out[name] = _meta(name, gain_key(kind, ch, gain))
    return out


@dataclass
class _Param:
    name: str
    key: str
    get: Callable[[], float]
    set: Callable[[float], None]  # raises ValueError with the reason
    meta: ParamMeta


class ParamTable:
    """Fixed list of named float32 parameters; index = position in the list (stable while the process lives)."""

    def __init__(self, controller_type: str, controller, settings: AutopilotSettings,
                 on_settings_change: Callable[[], None] | None = None):
        self.settings = settings
        self._controller = controller
        self._type = controller_type
        self._on_settings_change = on_settings_change
        self._params: list[_Param] = []
        from asmc_link.common.vehicle import CHANNELS

        names = controller.gain_names() if hasattr(controller, "gain_names") else ()
        self._gain_names = tuple(names)
        for ch in CHANNELS:
            for g in names:
                self._add(gain_param_name(controller_type, ch, g), gain_key(controller_type, ch, g),
                          (lambda ch=ch, g=g: controller.get_gain(ch, g)),
                          (lambda v, ch=ch, g=g: self._set_gain(ch, g, v)))
        for name, attr, key in SETTINGS_PARAMS:
            rule = rules.rule_for(key)
            if rule is not None and rule.kind == "choice":
                self._add(name, key, (lambda a=attr, r=rule: float(r.choices.index(getattr(settings, a)))),
                          (lambda v, a=attr, r=rule: self._set_choice(a, r, v)))
            else:
                self._add(name, key, (lambda a=attr: getattr(settings, a)),
                          (lambda v, a=attr: self._set_setting(a, v)))
        self._index = {p.name: i for i, p in enumerate(self._params)}
        if len(self._index) != len(self._params):
            raise ValueError("duplicate parameter names")

    def _add(self, name: str, key: str, get, set_) -> None:
        self._params.append(_Param(name, key, get, set_, _meta(name, key)))

    # ---- setters: the rule first (bounds, units, reason), then the owner's own validation ----
    def _gains_config(self, channel: str, gain: str, v: float) -> dict[str, Any]:
        c = self._controller
        gains = {g: c.get_gain(channel, g) for g in self._gain_names}
        gains[gain] = v
        return {"controller": {self._type: {"channels": {channel: gains}}}}

    def _set_gain(self, channel: str, gain: str, v: float) -> None:
        key = gain_key(self._type, channel, gain)
        rule = rules.rule_for(key)
        if rule is not None:
            why = rules.param_reason(rule, v, rules.Ctx(self._gains_config(channel, gain, v), tuple(key.split("."))))
            if why is not None:
                raise ValueError(why)
        try:
            self._controller.set_gain(channel, gain, v)
        except ValueError as e:
            raise ValueError(_short_reason(str(e))) from None

    def _set_setting(self, attr: str, v: float) -> None:
        s = self.settings
        key = _KEY_OF_ATTR[attr]
        rule = rules.rule_for(key)
        old = getattr(s, attr)
        setattr(s, attr, v)
        try:
            if rule is not None:
                why = rules.param_reason(rule, v, rules.Ctx(s.as_config(), tuple(key.split("."))))
                if why is not None:
                    raise ValueError(why)
            err = s.problem()  # another value the change makes invalid (TKO_ALT outside the new fence)
            if err is not None:
                path, what, value = err
                shown = rules._g(value) if isinstance(value, (int, float)) else repr(value)
                raise ValueError(f"would make {self._name_of_key(path)} = {shown} invalid: "
                                 + what.replace("expected", "must be", 1))
        except ValueError:
            setattr(s, attr, old)
            raise
        self._changed()

    def _set_choice(self, attr: str, rule: rules.Rule, v: float) -> None:
        if not (v.is_integer() and 0 <= v < len(rule.choices)):
            opts = " or ".join(f"{i} ({c})" for i, c in enumerate(rule.choices))
            finite = "" if math.isfinite(v) else "a finite number: "
            raise ValueError(f"must be {finite}{opts}, got {rules._g(v)} ({rule.description})")
        setattr(self.settings, attr, rule.choices[int(v)])
        self._changed()

    def _changed(self) -> None:
        if self._on_settings_change is not None:
            self._on_settings_change()

    def _name_of_key(self, key: str) -> str:
        return next((p.name for p in self._params if p.key == key), key)

    # ---- access ----
    def __len__(self) -> int:
        return len(self._params)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def index_of(self, name: str) -> int | None:
        """The index of exactly this name (MAVLink param ids are case-sensitive), or None."""
        return self._index.get(name)

    def name_at(self, index: int) -> str:
        return self._params[index].name

    def meta_at(self, index: int) -> ParamMeta:
        """Min, max, units, description and the reason for the range of parameter `index`."""
        return self._params[index].meta

    def value_at(self, index: int) -> float:
        return f32(float(self._params[index].get()))

    def set_at(self, index: int, value: float, param_type: int | None = None) -> str | None:
        """Set parameter `index` to float32(value); None on success, else the one-line reason (nothing changed).

        ``param_type`` (PARAM_SET.param_type, if the caller has it): anything but REAL32 is refused."""
        if param_type is not None and param_type != MAV_PARAM_TYPE_REAL32:
            return f"param_type {param_type} refused: every parameter is REAL32 ({MAV_PARAM_TYPE_REAL32})"
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            return f"not a number: {value!r}"
        p = self._params[index]
        v = float(value)
        if math.isfinite(v):
            if abs(v) > FLOAT32_MAX:
                return f"{rules._g(v)} does not fit a float32"
            v = f32(v)
        elif rules.rule_for(p.key) is None:
            return f"not a finite number, got {rules._g(v)}"
        try:
            p.set(v)  # NaN and inf fail the rule's bounds, with its units and reason
        except ValueError as e:
            return str(e)
        return None


def _short_reason(msg: str) -> str:
    # "ASMCChannelGains.alpha must be > 1/2 (Theorem 1), got 0.3" -> "must be > 1/2 (Theorem 1), got 0.3"
    i = msg.find(" must ")
    return msg[i + 1:] if i >= 0 else msg
