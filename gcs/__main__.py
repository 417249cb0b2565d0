"""`asmc-gcs`: the asmc-link ground station."""

from __future__ import annotations

import argparse
import difflib
import json
import sys

from asmc_link.common.signals import install_stop_handlers
from gcs.cli import analysis as commands_analysis
from gcs.cli import campaign as commands_campaign
from gcs.cli import certs, commands, export, foxglove
from gcs.cli import vehicle as commands_vehicle
from gcs.cli.common import CommandError


def version() -> str:
    """The installed distribution's version (pyproject.toml), so bug reports can say what ran."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return dist_version("asmc-link")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown"


class _VersionAction(argparse.Action):
    """``--version``: looked up only when asked (the distribution's metadata costs 30 ms of every command)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):  # noqa: A002
        super().__init__(option_strings, dest, nargs=0, default=default,
                         help=help or "show the installed version and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"asmc-gcs {version()}")  # on stdout, as argparse's own version action
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="asmc-gcs", description=__doc__)
    ap.add_argument("--version", action=_VersionAction)
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands.add_fly(sub)
    commands_analysis.add_compare(sub)
    commands_analysis.add_report(sub)
    commands_vehicle.add_vehicle_commands(sub)
    certs.add_certs(sub)
    commands_campaign.add_commands(sub)
    export.add_export(sub)
    foxglove.add_foxglove(sub)
    return ap


def _commands(ap: argparse.ArgumentParser) -> list[str]:
    for a in ap._actions:  # noqa: SLF001 - argparse keeps its subcommands here
        if isinstance(a, argparse._SubParsersAction):  # noqa: SLF001
            return list(a.choices)
    return []


def unknown_command(ap: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """"unknown command 'flyy': did you mean 'fly'?" when the first word is no command, else None: argparse's
    own message lists every choice in one long line and suggests nothing."""
    words = [a for a in argv if not a.startswith("-")]
    if not words or argv[0].startswith("-"):
        return None
    names = _commands(ap)
    word = words[0]
    if word in names:
        return None
    close = difflib.get_close_matches(word, names, n=3, cutoff=0.6)
    hint = (f"did you mean {' or '.join(repr(c) for c in close)}?" if close
            else "`asmc-gcs --help` lists the commands")
    return f"asmc-gcs: unknown command {word!r}: {hint}"


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    bad = unknown_command(ap, argv)
    if bad is not None:
        print(bad, file=sys.stderr)
        return 2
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
