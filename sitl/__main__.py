"""`asmc-sitl` / `python -m sitl`: the simulated Mambo, speaking MAVLink HIL to the controller."""

from __future__ import annotations

import argparse
import sys

from asmc_link.common.cli import add_config_args, config_from_args
from asmc_link.common.signals import install_stop_handlers


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asmc-sitl", description=__doc__)
    add_config_args(ap)
    ap.add_argument("--log", help="write ground truth at the control rate to this binary log")
    ap.add_argument("--progress", action="store_true", help="print 'progress <t_s>' lines each simulated second")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds to run (default: run.duration_s or the scenario's; inf = forever)")
    ap.add_argument("--bus", action="store_true", help="publish ground truth on Zenoh (asmc/<vehicle>/sim/truth)")
    args = ap.parse_args(argv)
    if args.duration is not None and not (args.duration > 0):  # NaN fails too; inf is "forever"
        print(f"asmc-sitl: --duration {args.duration}: expected simulated seconds > 0 (or inf)", file=sys.stderr)
        return 2
    cfg = config_from_args(args)
    from sitl.link import ControllerSilent
    from sitl.sim import run

    # SIGINT and SIGTERM end the run as Ctrl-C does: the truth log is closed and the stats line printed. Set
    # explicitly: a process started with SIGINT ignored (a background job of a script) inherits that, and
    # Python then installs no KeyboardInterrupt handler, so the ground station's stop would go unheard.
    install_stop_handlers()  # SIGINT, SIGTERM, SIGHUP: stop once, finish the logs and the stats line
    try:
        return run(cfg, args.log, args.progress, args.duration, publish_truth=args.bus)
    except ControllerSilent as e:
        print(f"asmc-sitl: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
