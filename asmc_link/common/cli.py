"""Command-line pieces every program shares: the configuration flags and the exit-2 rule for bad config."""

from __future__ import annotations

import argparse
import sys

from asmc_link.common.config import ConfigError, load_config


def add_config_args(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--scenario", help="scenario name (shipped) or path to a scenario YAML")
    ap.add_argument("--config", help="YAML file layered over the defaults and the scenario")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                    help="override one configuration value (repeatable)")
    ap.add_argument("--instance", type=int, default=None, help="vehicle instance i (sysid i+1, ports base+i)")


def config_from_args(args: argparse.Namespace) -> dict:
    """The resolved configuration, or a one-line error and exit status 2."""
    overrides = list(args.overrides)
    if getattr(args, "instance", None) is not None:
        overrides.append(f"links.instance={args.instance}")
    try:
        return load_config(scenario=args.scenario, config_file=args.config, overrides=overrides)
    except ConfigError as e:
        print(str(e), file=sys.stderr)
        raise SystemExit(2) from None
