"""Layered YAML configuration (docs/architecture.md, section 7).

Layers, later wins: packaged defaults (``asmc_link/data/defaults.yaml``) < scenario file < ``--config FILE``
< ``--set key.path=value`` (each ``--set`` is its own layer, in command-line order).

A scenario or config file is a partial overlay of the defaults' structure: mappings merge key by key, lists
and scalars replace. The defaults are the schema:

- a key that is not in the defaults is an error (free-form places below excepted);
- a value must have the default's type: an int is accepted (and stored as a float) where a float is expected,
  a bool is never a number; lists are checked element-wise by the type of the default's first element, and a
  numeric list keeps the default's length (``sensors.mag.field_ned_gauss`` is 3 numbers);
- after merging, every value is checked against its rule in the one rule table ``asmc_link.common.rules``
  (type, bounds, units, description, the reason for the range; the parameter protocol uses the same table).

Free-form places:
- ``vehicle.profiles.<name>``: a new profile must have exactly the keys of the ``paper`` profile;
- ``disturbance.events``: a list of ``{t_s, duration_s, force_up_n, force_ned_n: [3], torque_body_n_m: [3]}``
  (t_s and duration_s required; missing optional keys are filled with zeros);
- ``faults.sensors``: a list of ``{t_s, duration_s, sensor, kind, value}`` (see ``_check_sensor_faults``);
- ``scenario.references.<channel>``: ``[[t_s, value], ...]``, t_s strictly increasing from 0;
- ``zenoh.config``: any mapping, passed through to Zenoh unvalidated.

Every error is a ``ConfigError`` with a one-line message that names the file (or ``--set``), the dotted key
path, the value and what was expected::

    config error: runs.yaml: controller.asmc.channels.phi.alpha = 0.3: expected a number > 0.5 (eq. 17 ...)

``typed(cfg)`` gives the same configuration as typed, frozen Structs (``asmc_link/common/typed.py``).

Programs turn it into exit status 2 without a traceback: decorate ``main`` with ``exit_on_config_error``, or
call ``config_error_exit(err)`` in an ``except ConfigError`` block.
"""

from __future__ import annotations

import argparse
import copy
import difflib
import functools
import math
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import yaml  # type: ignore[import-untyped]

from asmc_link.common import rules as _rules
from asmc_link.common.vehicle import VehicleParams

__all__ = [
    "ConfigError",
    "load_config",
    "dump_config",
    "vehicle_params",
    "plant_params",
    "instance_ports",
    "exit_on_config_error",
    "config_error_exit",
    "add_config_arguments",
    "config_from_args",
    "list_scenarios",
    "scenario_path",
    "register_controller_type",
    "CONTROLLER_TYPES",
    "DEFAULT_SCENARIO",
    "RANGES",
    "typed",
]

DEFAULT_SCENARIO = "paper-study"  # what `asmc-gcs fly` flies with no scenario argument
DEFAULTS_SOURCE = "defaults.yaml"
SET_SOURCE = "--set"

# controller.type: the names live in rules.CONTROLLER_TYPES (one set); register_controller_type() extends it.
CONTROLLER_TYPES: set[str] = _rules.CONTROLLER_TYPES


def register_controller_type(name: str) -> None:
    """Make ``controller.type: <name>`` valid (its gains section, if any, must still be in defaults.yaml)."""
    CONTROLLER_TYPES.add(name)


# ----------------------------------------------------------------------------------------------------------
# Errors


class ConfigError(Exception):
    """A configuration problem. ``str(err)`` is the one-line message for the user."""

    def __init__(self, source: str, path: str = "", expected: str = "", value: Any = ...) -> None:
        self.source = source
        self.path = path
        self.expected = expected
        self.value = value
        msg = f"config error: {source}: "
        if path:
            msg += path
            if value is not ...:
                msg += f" = {_fmt(value)}"
            msg += ": "
        msg += expected
        super().__init__(msg)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, str):
        return repr(v)
    if isinstance(v, (int, float)):
        return repr(v)
    try:
        s = yaml.safe_dump(v, default_flow_style=True, width=10_000).strip()
        if s.endswith("\n..."):
            s = s[:-4].strip()
    except yaml.YAMLError:
        s = repr(v)
    return s if len(s) <= 80 else s[:77] + "..."


def _dotted(path: Sequence[Any]) -> str:
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out


# ----------------------------------------------------------------------------------------------------------
# YAML: safe loader with YAML 1.2 floats and bools (1e-4 is a number, "no" is a string)


# libyaml's parser when PyYAML has it (parsing defaults.yaml: ~10x faster, a tenth of a second off every
# process's start-up); the constructor and the resolvers below are the same Python ones either way.
class _Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):  # type: ignore[misc]
    pass


_Loader.yaml_implicit_resolvers = {
    ch: [(tag, rx) for tag, rx in lst if tag not in ("tag:yaml.org,2002:float", "tag:yaml.org,2002:bool")]
    for ch, lst in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
# YAML 1.2 booleans only: yes/no/on/off stay strings.
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
            |[-+]?\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
            |[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+
            |[-+]?\.(?:inf|Inf|INF)
            |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


def _yaml_load(text: str, source: str) -> Any:
    try:
        return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        if "maximum nesting depth" in problem:  # libyaml's limit: the same message as the Python parser's below
            raise ConfigError(source, "", "invalid YAML: nested too deeply") from None
        raise ConfigError(source, "", f"invalid YAML: {where}{problem}") from None
    except RecursionError:  # 100 000 nested brackets: the parser recurses per level
        raise ConfigError(source, "", "invalid YAML: nested too deeply") from None


MAX_FILE_BYTES = 1 << 20  # a configuration or scenario file: 1 MiB is a hundred times the defaults


def _read_yaml_file(path: Path, source: str) -> dict[str, Any]:
    try:
        with open(path, "rb") as f:  # bounded: --config /dev/zero must not read for ever
            raw = f.read(MAX_FILE_BYTES + 1)
        if len(raw) > MAX_FILE_BYTES:
            raise ConfigError(source, "", f"larger than {MAX_FILE_BYTES // 1024} KiB: not a configuration file")
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(source, "", "not UTF-8 text") from None
    except FileNotFoundError:
        raise ConfigError(source, "", "no such file") from None
    except OSError as e:
        raise ConfigError(source, "", f"cannot read: {e.strerror or e}") from None
    data = _yaml_load(text, source)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(source, "", f"expected a mapping at the top level, got {type(data).__name__}")
    return data


# ----------------------------------------------------------------------------------------------------------
# Packaged files


def _data_dir() -> Any:
    return resources.files("asmc_link") / "data"


@functools.lru_cache(maxsize=1)
def _defaults_cached() -> dict[str, Any]:
    text = (_data_dir() / "defaults.yaml").read_text(encoding="utf-8")
    data = _yaml_load(text, DEFAULTS_SOURCE)
    if not isinstance(data, dict):
        raise ConfigError(DEFAULTS_SOURCE, "", "expected a mapping at the top level")
    return data


def defaults() -> dict[str, Any]:
    """A fresh copy of the packaged defaults, unvalidated (use ``load_config()`` for the validated form)."""
    return copy.deepcopy(_defaults_cached())


def list_scenarios() -> list[str]:
    """Names of the packaged scenarios (``asmc_link/data/scenarios/<name>.yaml``)."""
    d = _data_dir() / "scenarios"
    try:
        return sorted(p.name[:-5] for p in d.iterdir() if p.name.endswith(".yaml"))
    except (FileNotFoundError, NotADirectoryError):
        return []


def scenario_path(scenario: str) -> tuple[Path, str]:
    """Resolve a scenario argument to (file, label for messages): a packaged name or a path to a YAML file."""
    looks_like_path = scenario.endswith((".yaml", ".yml")) or "/" in scenario or "\\" in scenario
    if not looks_like_path:
        p = _data_dir() / "scenarios" / f"{scenario}.yaml"
        if p.is_file():
            return Path(str(p)), f"scenarios/{scenario}.yaml"
        if not Path(scenario).is_file():
            names = ", ".join(list_scenarios()) or "(none installed)"
            raise ConfigError(f"scenario {scenario!r}", "",
                              f"no such scenario; expected one of {names}, or a path to a .yaml file")
    return Path(scenario), scenario


# ----------------------------------------------------------------------------------------------------------
# Structural validation of one layer (unknown keys, types), returning a normalised copy


_EVENT_KEYS: dict[str, Any] = {
    "t_s": None,  # required
    "duration_s": None,  # required
    "force_up_n": 0.0,
    "force_ned_n": [0.0, 0.0, 0.0],
    "torque_body_n_m": [0.0, 0.0, 0.0],
}
# Element types of lists whose default is empty (otherwise the default's first element decides).
_LIST_ELEMENT: dict[tuple[str, ...], type] = {("zenoh", "listen"): str, ("zenoh", "connect"): str}
_NUM = "a number"


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _type_name(default: Any) -> str:
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    if isinstance(default, float):
        return _NUM
    if isinstance(default, str):
        return "a string"
    if isinstance(default, list):
        return "a list"
    if isinstance(default, dict):
        return "a mapping"
    return type(default).__name__


def _check_scalar(value: Any, default: Any, path: Sequence[Any], source: str) -> Any:
    p = _dotted(path)
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(source, p, "expected true or false", value)
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, p, "expected an integer", value)
        return value
    if isinstance(default, float):
        if isinstance(value, bool):
            raise ConfigError(source, p, "expected a number (a bool is not a number)", value)
        if not _is_num(value):
            raise ConfigError(source, p, "expected a number", value)
        if not math.isfinite(value):
            raise ConfigError(source, p, "expected a finite number", value)
        return float(value)
    if isinstance(default, str):
        if not isinstance(value, str):
            raise ConfigError(source, p, "expected a string", value)
        return value
    return value


def _check_list(value: Any, default: list[Any], path: tuple[Any, ...], source: str) -> list[Any]:
    p = _dotted(path)
    if not isinstance(value, list):
        raise ConfigError(source, p, f"expected a list{_list_hint(default, path)}", value)
    elem: Any = None
    if default:
        elem = default[0]
    elif path in _LIST_ELEMENT:
        elem = _LIST_ELEMENT[path]()
    if elem is None:
        return copy.deepcopy(value)
    if _is_num(elem) and len(value) != len(default):
        raise ConfigError(source, p, f"expected a list of {len(default)} numbers", value)
    out = []
    for i, v in enumerate(value):
        if isinstance(elem, (dict, list)):
            out.append(_check_node(v, elem, (*path, i), source))
        else:
            out.append(_check_scalar(v, elem, (*path, i), source))
    return out


def _list_hint(default: list[Any], path: tuple[Any, ...]) -> str:
    if default and _is_num(default[0]):
        return f" of {len(default)} numbers"
    if (default and isinstance(default[0], str)) or path in _LIST_ELEMENT:
        return " of strings"
    return ""


def _unknown(key: Any, allowed: Iterable[str], path: tuple[Any, ...], source: str, value: Any) -> ConfigError:
    allowed = list(allowed)
    hint = ""
    close = difflib.get_close_matches(str(key), allowed, n=1)
    if close:
        hint = f" (did you mean {close[0]!r}?)"
    return ConfigError(source, _dotted((*path, key)),
                       f"unknown key; expected one of {', '.join(allowed)}{hint}", value)


def _check_mapping(value: Any, schema: dict[str, Any], path: tuple[Any, ...], source: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(source, _dotted(path), "expected a mapping", value)
    out: dict[str, Any] = {}
    for k, v in value.items():
        if k not in schema:
            raise _unknown(k, schema.keys(), path, source, v)
        out[k] = _check_node(v, schema[k], (*path, k), source)
    return out


def _check_node(value: Any, default: Any, path: tuple[Any, ...], source: str) -> Any:
    special = _SPECIAL.get(path)
    if special is not None:
        return special(value, default, path, source)
    if isinstance(default, dict):
        return _check_mapping(value, default, path, source)
    if isinstance(default, list):
        return _check_list(value, default, path, source)
    return _check_scalar(value, default, path, source)


def _check_profiles(value: Any, default: dict[str, Any], path: tuple[Any, ...],
                    source: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(source, _dotted(path), "expected a mapping of profile name -> parameters", value)
    schema = default["paper"]
    out: dict[str, Any] = {}
    for name, prof in value.items():
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_][A-Za-z0-9_.-]*", name):
            raise ConfigError(source, _dotted((*path, str(name))),
                              "expected a profile name of letters, digits, '_', '-', '.'", prof)
        if prof is not None and not isinstance(prof, dict):
            raise ConfigError(source, _dotted((*path, name)),
                              "expected a mapping with the keys of the 'paper' profile", prof)
        out[name] = _check_mapping(prof, schema, (*path, name), source)
    return out


def _check_events(value: Any, default: Any, path: tuple[Any, ...], source: str) -> list[dict[str, Any]]:
    p = _dotted(path)
    if value is None:
        return []
    if not isinstance(value, list):
        raise ConfigError(source, p, "expected a list of events {t_s, duration_s, force_up_n, force_ned_n: "
                          "[n, e, d], torque_body_n_m: [x, y, z]}", value)
    out = []
    for i, ev in enumerate(value):
        ep = (*path, i)
        if not isinstance(ev, dict):
            raise ConfigError(source, _dotted(ep), "expected a mapping {t_s, duration_s, force_up_n, "
                              "force_ned_n, torque_body_n_m}", ev)
        for k in ev:
            if k not in _EVENT_KEYS:
                raise _unknown(k, _EVENT_KEYS.keys(), ep, source, ev[k])
        for k in ("t_s", "duration_s"):
            if k not in ev:
                raise ConfigError(source, _dotted((*ep, k)), "missing; every event needs t_s and duration_s")
        e: dict[str, Any] = {}
        for k, d in _EVENT_KEYS.items():
            if k in ev:
                if isinstance(d, list):
                    e[k] = _check_list(ev[k], d, (*ep, k), source)
                else:
                    e[k] = _check_scalar(ev[k], 0.0, (*ep, k), source)
            else:
                e[k] = copy.deepcopy(d)
        if e["t_s"] < 0:
            raise ConfigError(source, _dotted((*ep, "t_s")), "expected a time >= 0", e["t_s"])
        if e["duration_s"] <= 0:
            raise ConfigError(source, _dotted((*ep, "duration_s")), "expected a duration > 0",
                              e["duration_s"])
        out.append(e)
    return out


SENSOR_FAULT_SENSORS = ("sonar", "baro", "gyro", "accel", "mag", "flow")
SENSOR_FAULT_KINDS = ("dropout", "out_of_range", "outlier", "bias", "nan", "absurd", "freeze")
_SENSOR_FAULT_KEYS = ("t_s", "duration_s", "sensor", "kind", "value")
_SENSOR_FAULT_AXES = {"sonar": 1, "baro": 1, "gyro": 3, "accel": 3, "mag": 3, "flow": 2}
_FLOAT32_MAX = 3.4e38  # a value must travel in a MAVLink float


def _check_sensor_faults(value: Any, default: Any, path: tuple[Any, ...], source: str) -> list[dict[str, Any]]:
    """``faults.sensors``: each event ``{t_s, duration_s, sensor, kind, value}`` -> the same keys, value None,
    a float or a list of floats (one per axis: 3 for gyro/accel/mag, 2 for flow vx/vy). value is required for
    bias, optional for outlier (None: random in range) and absurd (None: 1e6), not allowed otherwise;
    out_of_range only for sonar and flow (what can report an invalid sample)."""
    p = _dotted(path)
    if value is None:
        return []
    if not isinstance(value, list):
        raise ConfigError(source, p, "expected a list of events {t_s, duration_s, sensor, kind, value}", value)
    out = []
    for i, ev in enumerate(value):
        ep = (*path, i)
        if not isinstance(ev, dict):
            raise ConfigError(source, _dotted(ep), "expected a mapping {t_s, duration_s, sensor, kind, value}", ev)
        for k in ev:
            if k not in _SENSOR_FAULT_KEYS:
                raise _unknown(k, _SENSOR_FAULT_KEYS, ep, source, ev[k])
        for k in ("t_s", "duration_s", "sensor", "kind"):
            if k not in ev:
                raise ConfigError(source, _dotted((*ep, k)),
                                  "missing; every sensor fault needs t_s, duration_s, sensor and kind")
        t = _check_scalar(ev["t_s"], 0.0, (*ep, "t_s"), source)
        d = _check_scalar(ev["duration_s"], 0.0, (*ep, "duration_s"), source)
        if t < 0:
            raise ConfigError(source, _dotted((*ep, "t_s")), "expected a time >= 0", t)
        if d <= 0:
            raise ConfigError(source, _dotted((*ep, "duration_s")), "expected a duration > 0", d)
        sensor, kind = ev["sensor"], ev["kind"]
        if sensor not in SENSOR_FAULT_SENSORS:
            raise ConfigError(source, _dotted((*ep, "sensor")),
                              f"unknown sensor; expected one of {', '.join(SENSOR_FAULT_SENSORS)}", sensor)
        if kind not in SENSOR_FAULT_KINDS:
            raise ConfigError(source, _dotted((*ep, "kind")),
                              f"unknown kind; expected one of {', '.join(SENSOR_FAULT_KINDS)}", kind)
        if kind == "out_of_range" and sensor not in ("sonar", "flow"):
            raise ConfigError(source, _dotted((*ep, "kind")), "expected a sonar or flow sensor for out_of_range",
                              kind)
        v = ev.get("value")
        vp = _dotted((*ep, "value"))
        if v is None:
            if kind == "bias":
                raise ConfigError(source, vp, "missing; a bias needs a value (a number, or a list per axis)")
        elif kind not in ("outlier", "bias", "absurd"):
            raise ConfigError(source, vp, f"expected no value for kind {kind}", v)
        elif isinstance(v, list):
            n = _SENSOR_FAULT_AXES[sensor]
            if n == 1 or len(v) != n:
                raise ConfigError(source, vp, f"expected a number{f' or a list of {n} numbers' if n > 1 else ''}"
                                  f" for {sensor}", v)
            v = [_check_scalar(x, 0.0, (*ep, "value", j), source) for j, x in enumerate(v)]
        else:
            v = _check_scalar(v, 0.0, (*ep, "value"), source)
        if v is not None and any(abs(x) >= _FLOAT32_MAX for x in (v if isinstance(v, list) else [v])):
            raise ConfigError(source, vp, "expected a magnitude below 3.4e38 (a MAVLink float)", v)
        out.append({"t_s": t, "duration_s": d, "sensor": sensor, "kind": kind, "value": v})
    return out


_REF_LIMITS = {
    "z": (lambda v: v >= 0.0, "expected an altitude >= 0 (the ground is at 0)"),
    "phi": (lambda v: abs(v) < math.pi / 2, "expected an angle in (-pi/2, pi/2)"),
    "theta": (lambda v: abs(v) < math.pi / 2, "expected an angle in (-pi/2, pi/2)"),
    "psi": (lambda v: True, ""),
}


def _check_references(value: Any, default: dict[str, Any], path: tuple[Any, ...],
                      source: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(source, _dotted(path), "expected a mapping of channel -> [[t_s, value], ...]",
                          value)
    out: dict[str, Any] = {}
    for ch, sched in value.items():
        if ch not in default:
            raise _unknown(ch, default.keys(), path, source, sched)
        cp = (*path, ch)
        what = "expected a list of [t_s, value] pairs with increasing t_s starting at 0"
        if not isinstance(sched, list) or not sched:
            raise ConfigError(source, _dotted(cp), what, sched)
        pts: list[list[float]] = []
        for i, pt in enumerate(sched):
            ip = (*cp, i)
            if not isinstance(pt, list) or len(pt) != 2:
                raise ConfigError(source, _dotted(ip), "expected a pair [t_s, value]", pt)
            t = _check_scalar(pt[0], 0.0, (*ip, 0), source)
            v = _check_scalar(pt[1], 0.0, (*ip, 1), source)
            if i == 0 and t != 0.0:
                raise ConfigError(source, _dotted((*ip, 0)),
                                  "expected 0.0: the first pair starts at t_s = 0", t)
            if i > 0 and t <= pts[-1][0]:
                raise ConfigError(source, _dotted((*ip, 0)),
                                  f"expected a time > {pts[-1][0]!r} (t_s strictly increasing)", t)
            ok, exp = _REF_LIMITS.get(ch, (lambda v: True, ""))
            if not ok(v):
                raise ConfigError(source, _dotted((*ip, 1)), exp, v)
            pts.append([t, v])
        out[ch] = pts
    return out


def _check_passthrough(value: Any, default: Any, path: tuple[Any, ...], source: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ConfigError(source, _dotted(path), "expected a mapping of Zenoh config keys", value)
    return copy.deepcopy(value)


def _check_signing_unsigned(value: Any, default: Any, path: tuple[Any, ...], source: str) -> list[str]:
    """links.signing_unsigned: pymavlink message names, none of them a command (asmc_link/common/signing.py)."""
    from asmc_link.common.signing import unsigned_list_problem  # (signing imports this module)

    names = _check_list(value, default, path, source)
    problem = unsigned_list_problem(names)
    if problem is not None:
        raise ConfigError(source, _dotted(path), problem, value)
    return names


_SPECIAL: dict[tuple[Any, ...], Callable[[Any, Any, tuple[Any, ...], str], Any]] = {
    ("vehicle", "profiles"): _check_profiles,
    ("disturbance", "events"): _check_events,
    ("links", "signing_unsigned"): _check_signing_unsigned,
    ("faults", "sensors"): _check_sensor_faults,
    ("scenario", "references"): _check_references,
    ("zenoh", "config"): _check_passthrough,
}

# Paths whose value is one unit for merging and provenance (a layer replaces it whole, or merges freely).
_LEAF_DICTS = {("zenoh", "config")}


# ----------------------------------------------------------------------------------------------------------
# Merging with provenance (which layer set each value, for error messages)


def _merge(base: dict[str, Any], over: dict[str, Any], source: str, prov: dict[tuple[Any, ...], str],
           path: tuple[Any, ...] = ()) -> None:
    for k, v in over.items():
        p = (*path, k)
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            if p in _LEAF_DICTS:
                _deep_update(base[k], v)
                prov[p] = source
            else:
                _merge(base[k], v, source, prov, p)
        else:  # a scalar, a list, or a new mapping (a new profile): the layer that set it owns it
            base[k] = copy.deepcopy(v)
            prov[p] = source


def _deep_update(base: dict[str, Any], over: dict[str, Any]) -> None:
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _deep_update(base[k], v)
        else:
            base[k] = copy.deepcopy(v)


def _source_of(prov: dict[tuple[Any, ...], str], path: tuple[Any, ...]) -> str:
    for n in range(len(path), 0, -1):
        s = prov.get(tuple(path[:n]))
        if s is not None:
            return s
    return DEFAULTS_SOURCE


# ----------------------------------------------------------------------------------------------------------
# Ranges: the one rule table (asmc_link/common/rules.py), shared with the parameter protocol and the bridge

RANGES = _rules.RULES  # the old name of the table
FAILSAFE_ACTIONS = _rules.FAILSAFE_ACTIONS  # FS_GCS_ACTION value = index
SENSOR_FAILSAFE_ACTIONS = _rules.SENSOR_FAILSAFE_ACTIONS  # FS_SNS_ACTION value = index
_UNRULED = frozenset({("zenoh", "config")})  # passed through unvalidated


def _check_ranges(cfg: dict[str, Any], prov: dict[tuple[Any, ...], str]) -> None:
    for path, v in _rules.leaves(cfg, _UNRULED):
        rule = _rules.rule_for(path)
        if rule is None:
            continue
        exp = _rules.expectation(rule, v, _rules.Ctx(cfg, path))
        if exp is not None:
            raise ConfigError(_source_of(prov, path), _dotted(path), exp, v)


def _check_profiles_complete(cfg: dict[str, Any], prov: dict[tuple[Any, ...], str]) -> None:
    profiles = cfg["vehicle"]["profiles"]
    keys = list(profiles["paper"].keys())
    for name, prof in profiles.items():
        missing = [k for k in keys if k not in prof]
        if missing:
            path = ("vehicle", "profiles", name)
            raise ConfigError(_source_of(prov, path), _dotted(path),
                              f"missing {', '.join(missing)}; "
                              "expected exactly the keys of the 'paper' profile")


# ----------------------------------------------------------------------------------------------------------
# The API


def _parse_set(item: str) -> dict[str, Any]:
    if "=" not in item:
        raise ConfigError(SET_SOURCE, "", f"expected key.path=value, got {item!r}")
    key, raw = item.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ConfigError(SET_SOURCE, "", f"expected key.path=value with a dotted key path, got {item!r}")
    if raw.strip() == "":
        value: Any = ""
    else:
        try:
            value = yaml.load(raw, Loader=_Loader)  # noqa: S506
        except yaml.YAMLError:
            value = raw  # not YAML: take it as a string (the type check decides)
    over: dict[str, Any] = {}
    node = over
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return over


def load_config(scenario: str | None = None, config_file: str | None = None,
                overrides: Sequence[str] = ()) -> dict[str, Any]:
    """The fully resolved, validated configuration as a plain dict.

    ``scenario``: a packaged scenario name (``asmc_link/data/scenarios/<name>.yaml``) or a path to a YAML
    file;
    None = no scenario layer (the packaged defaults' scenario). ``config_file``: the ``--config`` file.
    ``overrides``: ``key.path=value`` strings, values parsed as YAML (``a.b.c=1.5``, ``x.y=[1, 2]``).
    Raises ``ConfigError``.
    """
    base = defaults()
    schema = _defaults_cached()
    prov: dict[tuple[Any, ...], str] = {}
    cfg = _check_mapping(base, schema, (), DEFAULTS_SOURCE)

    layers: list[tuple[str, dict[str, Any]]] = []
    if scenario is not None:
        path, label = scenario_path(scenario)
        data = _read_yaml_file(path, label)
        sc = data.get("scenario")
        if sc is None or (isinstance(sc, dict) and "name" not in sc):
            # A scenario file that does not name itself is named after its file.
            data["scenario"] = {**(sc or {}), "name": path.stem}
        layers.append((label, data))
    if config_file is not None:
        layers.append((config_file, _read_yaml_file(Path(config_file), config_file)))
    for item in overrides:
        layers.append((SET_SOURCE, _parse_set(item)))

    for source, data in layers:
        over = _check_mapping(data, schema, (), source)
        _merge(cfg, over, source, prov)

    _check_profiles_complete(cfg, prov)
    _check_ranges(cfg, prov)
    return cfg


def typed(cfg: dict[str, Any]) -> Any:
    """``cfg`` as typed, frozen Structs (``typed(cfg).run.control_rate_hz``; ``asmc_link.common.typed``).

    msgspec is imported here, on first use, so that a process that only needs the dict does not pay for it."""
    from asmc_link.common.typed import typed as _typed

    return _typed(cfg)


def dump_config(cfg: dict[str, Any], path: str | Path, header: str | None = None) -> None:
    """Write ``cfg`` as YAML; ``load_config(config_file=path)`` gives the same dict back."""
    # libyaml's emitter when PyYAML has it (4x faster; the text is the same for every shipped scenario)
    text = yaml.dump(cfg, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), sort_keys=False,
                     default_flow_style=False, allow_unicode=True, width=110)
    lines = ["# asmc-link resolved configuration (load with --config this file)"]
    if header:
        lines += [f"# {h}" for h in header.splitlines()]
    Path(path).write_text("\n".join(lines) + "\n" + text, encoding="utf-8")


def vehicle_params(cfg: dict[str, Any]) -> VehicleParams:
    """The nominal parameters of the selected profile (what the controller knows)."""
    name = cfg["vehicle"]["profile"]
    return VehicleParams.from_dict(name, dict(cfg["vehicle"]["profiles"][name]))


def plant_params(cfg: dict[str, Any]) -> VehicleParams:
    """The simulated plant: the nominal profile scaled by the ``uncertainty`` section."""
    u = cfg["uncertainty"]
    return vehicle_params(cfg).scaled(mass_scale=u["mass_scale"], inertia_scale=u["inertia_scale"],
                                      kt_scale=u["kt_scale"], kd_scale=u["kd_scale"])


def instance_ports(cfg: dict[str, Any]) -> dict[str, Any]:
    """Identity and endpoints of this instance (docs/architecture.md, section 2)."""
    links = cfg["links"]
    i = int(links["instance"])
    return {
        "instance": i,
        "sysid": i + 1,
        "compid": 1,
        "name": links["name"] or f"mambo{i + 1}",
        "host": links["host"],
        "hil_port": links["hil_port"] + i,
        "gcs_port": links["gcs_port"],
        "api_port": links["api_port"] + i,
        "onboard_port": links["onboard_port"] + i,
    }


# ----------------------------------------------------------------------------------------------------------
# CLI helpers


def config_error_exit(err: ConfigError) -> None:
    """Print the one-line message to stderr and exit with status 2 (no traceback)."""
    print(str(err), file=sys.stderr)
    raise SystemExit(2)


def exit_on_config_error(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Decorator for CLI entry points: a ``ConfigError`` becomes one line on stderr and exit status 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except ConfigError as e:
            config_error_exit(e)

    return wrapper


def add_config_arguments(parser: argparse.ArgumentParser, scenario: bool = False) -> None:
    """Add ``--config FILE`` and repeatable ``--set key.path=value`` (and ``--scenario`` if asked)."""
    if scenario:
        parser.add_argument("--scenario", default=None,
                            help=f"scenario name ({', '.join(list_scenarios())}) or path to a .yaml file")
    parser.add_argument("--config", metavar="FILE", default=None, help="YAML overlay of the configuration")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                        help="override one value, e.g. --set run.speed=2 (repeatable; value parsed as YAML)")


def config_from_args(args: argparse.Namespace, scenario: str | None = None) -> dict[str, Any]:
    """``load_config`` from the arguments of ``add_config_arguments`` (``scenario`` beats --scenario)."""
    sc = scenario if scenario is not None else getattr(args, "scenario", None)
    return load_config(sc, getattr(args, "config", None), getattr(args, "overrides", ()) or ())
