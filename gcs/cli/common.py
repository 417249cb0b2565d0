"""What every command of the CLI shares: the one-line error with its exit status, and the configuration
loaded from the common flags (--scenario, --config, --set) with its errors as exit 2."""

from __future__ import annotations

import argparse
import math
import struct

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


def parse_seeds(text: str) -> list[int]:
    """``--seeds 1,2,3``: integers >= 0 (an argparse type: a bad list is a usage error, exit 2)."""
    try:
        seeds = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers >= 0") from None
    if not seeds or any(s < 0 for s in seeds):
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated integers >= 0")
    return seeds


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a number") from None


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
