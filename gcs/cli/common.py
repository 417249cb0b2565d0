"""What every command of the CLI shares: the one-line error with its exit status, and the configuration
loaded from the common flags (--scenario, --config, --set) with its errors as exit 2."""

from __future__ import annotations

import argparse
import math
import os
import re
import struct
from pathlib import Path

from asmc_link.common import rules
from asmc_link.common.config import ConfigError, load_config


class CommandError(Exception):
    """A one-line failure reason and the exit status to leave with."""

    def __init__(self, message: str, status: int = 1):
        super().__init__(message)
        self.status = status


def _config(args: argparse.Namespace, extra: list[str]) -> dict:
    try:
        return load_config(scenario=args.scenario, config_file=args.config, overrides=[*extra, *args.overrides])
    except ConfigError as e:
        raise CommandError(str(e), status=2) from None


def check_positive(flag: str, value: float | None, what: str, allow_inf: bool = False) -> None:
    """A numeric flag that must be finite and > 0 (``allow_inf``: inf too): else exit 2 with one line."""
    if value is None:
        return
    if not (value > 0) or (math.isinf(value) and not allow_inf):
        raise CommandError(f"{flag} {value}: expected {what} > 0" + (" (or inf)" if allow_inf else ""), status=2)


def check_speed(value: float | None) -> None:
    """``--speed X``: inside run.speed's rule (asmc_link/common/rules.py: (0, 1000] and why), else exit 2."""
    if value is None:
        return
    rule = rules.rule_for("run.speed")
    assert rule is not None
    if not rules.in_bounds(rule, value) or math.isinf(value):
        raise CommandError(f"--speed {value:g}: expected a real-time speed factor {rules.bounds_text(rule)} "
                           f"({rule.reason})", status=2)


MAX_VEHICLES = 255  # MAVLink system ids 1..255: vehicle i is sysid i+1


def check_vehicles(n: int) -> None:
    """``--vehicles N``: 1..MAX_VEHICLES (each vehicle is a MAVLink system id), else exit 2."""
    if not 1 <= n <= MAX_VEHICLES:
        raise CommandError(f"--vehicles {n}: expected N in 1..{MAX_VEHICLES} (vehicle i is MAVLink sysid i+1)",
                           status=2)


def check_endpoint(flag: str, endpoint: str | None) -> None:
    """A Zenoh endpoint ``<protocol>/<address>`` (tcp/127.0.0.1:7447), else exit 2 before any process starts."""
    if endpoint is None:
        return
    if not re.fullmatch(r"[A-Za-z0-9_-]+/[^\s/][^\s]*", endpoint):
        raise CommandError(f"{flag} {endpoint!r}: expected a Zenoh endpoint <protocol>/<address>, e.g. "
                           "tcp/127.0.0.1:7447", status=2)


def check_output_dir(flag: str, path: str | None) -> None:
    """A directory the command will write into, checked before any work and without making it (a refused command
    leaves nothing behind): a file in its place, a file among its parents or no right to write where it would be
    made is exit 2 with one line, not a traceback after the work."""
    if path is None:
        return
    if not path:
        raise CommandError(f"{flag}: expected a directory, got ''", status=2)
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CommandError(f"{flag} {path}: expected a directory, it is a file", status=2)
    probe = p
    while not probe.exists():  # the nearest existing ancestor: the directory would be made in it
        probe = probe.parent
    if not probe.is_dir():
        raise CommandError(f"{flag} {path}: expected a directory it can create ({probe} is a file)", status=2)
    if not os.access(probe, os.W_OK | os.X_OK):
        what = "write" if probe == p else "create"
        raise CommandError(f"{flag} {path}: expected a directory it can {what}, {probe} is not writable", status=2)


def check_output_file(flag: str, path: str | None) -> None:
    """A file the command writes (``-``: stdout): not a directory, in an existing writable directory."""
    if path is None or path == "-":
        return
    if not path:
        raise CommandError(f"{flag}: expected a file name, got ''", status=2)
    p = Path(path)
    if p.is_dir():
        raise CommandError(f"{flag} {path}: expected a file, it is a directory", status=2)
    parent = p.parent
    if not parent.is_dir():
        what = "a file" if parent.exists() else "missing"
        raise CommandError(f"{flag} {path}: expected a file in an existing directory, {parent} is {what}", status=2)
    if not os.access(parent, os.W_OK | os.X_OK):
        raise CommandError(f"{flag} {path}: expected a file in a writable directory, {parent} is not", status=2)


MAX_SEED = 2**63 - 1  # run.seed's bound (campaigns store seeds as 64-bit SQLite INTEGERs)


def parse_seeds(text: str) -> list[int]:
    """``--seeds 1,2,3``: integers in 0..MAX_SEED (an argparse type: a bad list is a usage error, exit 2)."""
    want = f"{text!r}: expected comma-separated integers in 0..2**63-1"
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(want) from None
    if not seeds or any(not 0 <= s <= MAX_SEED for s in seeds):
        raise argparse.ArgumentTypeError(want)
    return seeds


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None


def integer_at_least(lo: int):
    """argparse type: an integer >= lo (counts, retries, seeds); else a usage error, exit 2."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {lo}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"{text!r}: expected an integer >= {lo}")
        return v
    parse.__name__ = f"integer >= {lo}"
    return parse


def positive(text: str) -> float:
    """argparse type: a finite number > 0 (seconds, rates, factors); else a usage error, exit 2."""
    v = _number(text)
    if not (v > 0) or math.isinf(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number > 0")
    return v


def non_negative(text: str) -> float:
    """argparse type: a finite number >= 0."""
    v = _number(text)
    if not (v >= 0) or math.isinf(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number >= 0")
    return v


def finite(text: str) -> float:
    """argparse type: any finite number (NaN and inf would travel as JSON null or break the encoding)."""
    v = _number(text)
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
    return v


def f32_shortest(v: float) -> float:
    """A MAVLink REAL32 value as the shortest decimal that is the same float32 (0.8, not 0.800000011920929):
    what the vehicle stores, without the float64 noise of its widening."""
    if not isinstance(v, float) or not math.isfinite(v):
        return v
    try:
        target = struct.pack("<f", v)
    except OverflowError:
        return v
    for digits in range(1, 10):
        s = float(f"{v:.{digits}g}")
        if struct.pack("<f", s) == target:
            return s
    return v
