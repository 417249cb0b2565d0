"""`asmc-gcs`: the asmc-link ground station."""

from __future__ import annotations

import argparse
import json
import sys

from asmc_link.common.signals import install_stop_handlers
from gcs.cli import analysis as commands_analysis
from gcs.cli import campaign as commands_campaign
from gcs.cli import certs, commands
from gcs.cli import vehicle as commands_vehicle
from gcs.cli.common import CommandError


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="asmc-gcs", description=__doc__)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands.add_fly(sub)
    commands_analysis.add_compare(sub)
    commands_analysis.add_report(sub)
    commands_vehicle.add_vehicle_commands(sub)
    certs.add_certs(sub)
    commands_campaign.add_commands(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    install_stop_handlers()  # Ctrl-C, SIGTERM and SIGHUP: one clean stop (asmc_link/common/signals.py)
    try:
        return int(args.func(args) or 0)
    except CommandError as e:
        if getattr(args, "json", False):
            print(json.dumps({"ok": False, "error": str(e), **getattr(e, "details", {})}, default=str))
        print(f"asmc-gcs {args.command}: {e}", file=sys.stderr)
        return e.status


if __name__ == "__main__":
    sys.exit(main())
