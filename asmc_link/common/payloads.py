"""What a Zenoh state sample must look like to be believed: the check every ground station applies to what it
reads off the bus, so that one malformed put (``{"roll_rad": "boom"}`` on ``state/attitude``) from anyone on an
open bus is dropped and counted instead of crashing every dashboard.

The rule is the project's naming convention: a field whose name ends in a unit (``_rad``, ``_m_s``, ``_hz``,
...) holds a number, a list of numbers, or null; ``armed``, ``connected`` and ``on_ground`` are booleans;
``sysid`` and ``time_boot_ms`` are integers. The payload is a JSON object. Nothing else is assumed, so a
bridge may add fields without breaking older ground stations.
"""

from __future__ import annotations

from typing import Any

UNIT_SUFFIXES = ("_rad", "_rad_s", "_deg", "_deg_s", "_m", "_m_s", "_m_s2", "_s", "_ms", "_us", "_hz", "_n",
                 "_n_m", "_pct", "_v", "_a", "_norm", "_pa", "_kg", "_gauss")
BOOLEAN_FIELDS = frozenset({"armed", "connected", "on_ground"})
INTEGER_FIELDS = frozenset({"sysid", "time_boot_ms"})


def _number(v: Any) -> bool:
    """An int or float (NaN allowed: the bridge says "unknown" with it), never a bool."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def sample_problem(data: Any) -> str | None:
    """None if ``data`` is a believable state sample, else a short reason naming the field."""
    if not isinstance(data, dict):
        return f"expected a JSON object, got {type(data).__name__}"
    for key, v in data.items():
        if not isinstance(key, str):
            return f"field {key!r}: expected a string key"
        if key in BOOLEAN_FIELDS:
            if v is not None and not isinstance(v, bool):
                return f"{key} = {v!r}: expected true or false"
        elif key in INTEGER_FIELDS:
            if v is not None and (not isinstance(v, int) or isinstance(v, bool)):
                return f"{key} = {v!r}: expected an integer"
        elif key.endswith(UNIT_SUFFIXES):
            if v is None or _number(v):
                continue
            if isinstance(v, list) and all(x is None or _number(x) for x in v):
                continue
            return f"{key} = {_short(v)}: expected a number (or a list of numbers)"
    return None


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."
