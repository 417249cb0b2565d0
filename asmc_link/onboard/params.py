"""The vehicle's MAVLink parameters (DESIGN.md section 3, parameter protocol): every controller gain per channel,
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
    FS_GCS_TIMEOUT          GCS heartbeat loss timeout, s of vehicle time
    FS_GCS_ACTION           what GCS loss does while flying: 0 none, 1 land
    FS_SNS_TIMEOUT          sensor loss timeout (no usable IMU, or neither sonar nor baro), s of vehicle time
    FS_SNS_ACTION           what sensor loss does in the air: 0 land, 1 cut (motors off)
    GF_ALT_MARGIN           geofence breach: estimated altitude above GF_ALT_MAX + this while flying, m
    FS_FENCE_ACTION         what a geofence breach does: 0 none (warning only), 1 land

The gains are the controller's own (`get_gain` / `set_gain`, validated there, settable in flight); the autopilot
values live in `AutopilotSettings`, seeded from `controller.limits` and `controller.failsafe`.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from asmc_link.common import config as cfgmod

CHANNEL_TAGS = {"z": "Z", "phi": "PHI", "theta": "THE", "psi": "PSI"}
GAIN_ABBREV = {"boundary_layer": "BL"}
PARAM_ID_LEN = 16
FAILSAFE_ACTIONS = cfgmod.FAILSAFE_ACTIONS  # FS_GCS_ACTION value = index
SENSOR_FAILSAFE_ACTIONS = cfgmod.SENSOR_FAILSAFE_ACTIONS  # FS_SNS_ACTION value = index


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

    @classmethod
    def from_config(cls, cfg: dict) -> AutopilotSettings:
        lim = cfg["controller"]["limits"]
        fs = cfg["controller"]["failsafe"]
        s = cls(float(lim["min_altitude_m"]), float(lim["max_altitude_m"]), float(lim["max_tilt_rad"]),
                float(lim["takeoff_altitude_m"]), float(lim["climb_rate_m_s"]), float(lim["descent_rate_m_s"]),
                float(fs["gcs_timeout_s"]), str(fs["action"]), bool(fs["require_gcs_heartbeat"]),
                float(fs.get("sensor_timeout_s", 0.2)), str(fs.get("sensor_action", "land")),
                float(fs.get("fence_margin_m", 0.3)), str(fs.get("fence_action", "land")))
        err = s.problem()
        if err is not None:
            path, what, value = err
            raise cfgmod.ConfigError("configuration", path, what, value)
        return s

    def problem(self) -> tuple[str, str, object] | None:
        """(key path, expectation, value) of the first invalid value, or None."""
        if not 0.0 <= self.min_altitude_m:
            return "controller.limits.min_altitude_m", "expected a number >= 0", self.min_altitude_m
        if not self.max_altitude_m > self.min_altitude_m:
            return ("controller.limits.max_altitude_m", f"expected a number > min_altitude_m = {self.min_altitude_m}",
                    self.max_altitude_m)
        if not 0.0 < self.max_tilt_rad < math.pi / 2:
            return "controller.limits.max_tilt_rad", "expected an angle in (0, pi/2)", self.max_tilt_rad
        if not self.min_altitude_m <= self.takeoff_altitude_m <= self.max_altitude_m:
            return ("controller.limits.takeoff_altitude_m", "expected an altitude inside [min_altitude_m, "
                    "max_altitude_m]", self.takeoff_altitude_m)
        for name in ("climb_rate_m_s", "descent_rate_m_s"):
            v = getattr(self, name)
            if not 0.0 < v <= 5.0:
                return f"controller.limits.{name}", "expected a rate in (0, 5] m/s", v
        if not self.gcs_timeout_s > 0.0:
            return "controller.failsafe.gcs_timeout_s", "expected a number > 0", self.gcs_timeout_s
        if self.failsafe_action not in FAILSAFE_ACTIONS:
            return ("controller.failsafe.action", f"expected one of {', '.join(FAILSAFE_ACTIONS)}",
                    self.failsafe_action)
        if not 0.0 < self.sensor_timeout_s <= 10.0:
            return "controller.failsafe.sensor_timeout_s", "expected a time in (0, 10] s", self.sensor_timeout_s
        if self.sensor_action not in SENSOR_FAILSAFE_ACTIONS:
            return ("controller.failsafe.sensor_action", f"expected one of {', '.join(SENSOR_FAILSAFE_ACTIONS)}",
                    self.sensor_action)
        if not 0.0 <= self.fence_margin_m <= 10.0:
            return "controller.failsafe.fence_margin_m", "expected a distance in [0, 10] m", self.fence_margin_m
        if self.fence_action not in FAILSAFE_ACTIONS:
            return ("controller.failsafe.fence_action", f"expected one of {', '.join(FAILSAFE_ACTIONS)}",
                    self.fence_action)
        return None




# ---- the table -----------------------------------------------------------------------------------------------

@dataclass
class _Param:
    name: str
    get: Callable[[], float]
    set: Callable[[float], None]  # raises ValueError with the reason


class ParamTable:
    """Fixed list of named float32 parameters; index = position in the list (stable while the process lives)."""

    def __init__(self, controller_type: str, controller, settings: AutopilotSettings,
                 on_settings_change: Callable[[], None] | None = None):
        self.settings = settings
        self._on_settings_change = on_settings_change
        self._params: list[_Param] = []
        from asmc_link.common.vehicle import CHANNELS

        names = controller.gain_names() if hasattr(controller, "gain_names") else ()
        for ch in CHANNELS:
            for g in names:
                self._add(gain_param_name(controller_type, ch, g),
                          (lambda ch=ch, g=g: controller.get_gain(ch, g)),
                          (lambda v, ch=ch, g=g: controller.set_gain(ch, g, v)))
        for name, attr in (("GF_ALT_MIN", "min_altitude_m"), ("GF_ALT_MAX", "max_altitude_m"),
                           ("LIM_TILT_MAX", "max_tilt_rad"), ("TKO_ALT", "takeoff_altitude_m"),
                           ("TKO_CLIMB_RATE", "climb_rate_m_s"), ("LND_DESC_RATE", "descent_rate_m_s"),
                           ("FS_GCS_TIMEOUT", "gcs_timeout_s")):
            self._add(name, (lambda a=attr: getattr(settings, a)), (lambda v, a=attr: self._set_setting(a, v)))
        self._add("FS_GCS_ACTION", lambda: float(FAILSAFE_ACTIONS.index(settings.failsafe_action)),
                  self._set_action)
        self._add("FS_SNS_TIMEOUT", lambda: settings.sensor_timeout_s,
                  lambda v: self._set_setting("sensor_timeout_s", v))
        self._add("FS_SNS_ACTION", lambda: float(SENSOR_FAILSAFE_ACTIONS.index(settings.sensor_action)),
                  self._set_sensor_action)
        self._add("GF_ALT_MARGIN", lambda: settings.fence_margin_m, lambda v: self._set_setting("fence_margin_m", v))
        self._add("FS_FENCE_ACTION", lambda: float(FAILSAFE_ACTIONS.index(settings.fence_action)),
                  self._set_fence_action)
        self._index = {p.name: i for i, p in enumerate(self._params)}
        if len(self._index) != len(self._params):
            raise ValueError("duplicate parameter names")

    def _add(self, name: str, get, set_) -> None:
        self._params.append(_Param(name, get, set_))

    def _set_setting(self, attr: str, v: float) -> None:
        old = getattr(self.settings, attr)
        setattr(self.settings, attr, v)
        err = self.settings.problem()
        if err is not None:
            setattr(self.settings, attr, old)
            raise ValueError(err[1].replace("expected", "must be", 1))
        if self._on_settings_change is not None:
            self._on_settings_change()

    def _set_action(self, v: float) -> None:
        if v not in (0.0, 1.0):
            raise ValueError("must be 0 (none) or 1 (land)")
        self.settings.failsafe_action = FAILSAFE_ACTIONS[int(v)]

    def _set_fence_action(self, v: float) -> None:
        if v not in (0.0, 1.0):
            raise ValueError("must be 0 (none) or 1 (land)")
        self.settings.fence_action = FAILSAFE_ACTIONS[int(v)]

    def _set_sensor_action(self, v: float) -> None:
        if v not in (0.0, 1.0):
            raise ValueError("must be 0 (land) or 1 (cut)")
        self.settings.sensor_action = SENSOR_FAILSAFE_ACTIONS[int(v)]
        if self._on_settings_change is not None:
            self._on_settings_change()

    # ---- access ----
    def __len__(self) -> int:
        return len(self._params)

    @property
    def names(self) -> list[str]:
        return [p.name for p in self._params]

    def index_of(self, name: str) -> int | None:
        i = self._index.get(name)
        if i is None:
            i = self._index.get(name.upper())
        return i

    def name_at(self, index: int) -> str:
        return self._params[index].name

    def value_at(self, index: int) -> float:
        return f32(float(self._params[index].get()))

    def set_at(self, index: int, value: float) -> str | None:
        """Set parameter `index` to float32(value); None on success, else the reason (nothing changed)."""
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            return "not a finite number"
        p = self._params[index]
        try:
            p.set(f32(float(value)))
        except ValueError as e:
            return _short_reason(str(e))
        return None


def _short_reason(msg: str) -> str:
    # "ASMCChannelGains.alpha must be > 1/2 (Theorem 1), got 0.3" -> "must be > 1/2 (Theorem 1), got 0.3"
    i = msg.find(" must ")
    return msg[i + 1:] if i >= 0 else msg
