"""What every command of the CLI shares: the one-line error with its exit status, and the configuration
loaded from the common flags (--scenario, --config, --set) with its errors as exit 2."""

from __future__ import annotations

import argparse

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
