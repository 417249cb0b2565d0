"""The ground-station subcommands: argument parsing and output; the work lives in the modules they call."""

from __future__ import annotations

import argparse
import errno
import json
import sys

from gcs.cli.common import (
    MAX_SEED,
    CommandError,
    _config,
    check_endpoint,
    check_output_dir,
    check_positive,
    check_speed,
    check_vehicles,
)

DEFAULT_ZENOH = "tcp/127.0.0.1:7447"
# Lockstep, one vehicle: run the bridge by default? Measured on 2 cores, paper-study 60 s: the flight's wall time
# 4.5-4.7 s without the bridge, 5.5-5.6 s with it (+20 %), the whole command 5.8 s -> 7.0-8.1 s; telemetry
# stays bit-identical. Off by default (--bus turns it on); every real-time and fleet run is on the bus.
LOCKSTEP_BUS = False


def add_fly(sub) -> None:
    p = sub.add_parser("fly", help="fly a whole session (simulator + controller) and report metrics",
                       description="Fly a scenario through the real simulator and controller processes over "
                                   "MAVLink; write a run directory and print the metrics table.")
    p.add_argument("--scenario", default="paper-study", help="scenario name or YAML path (default paper-study)")
    p.add_argument("--controller", help="controller type (asmc, smc, ...)")
    p.add_argument("--vehicle", help="vehicle profile (paper, mambo)")
    p.add_argument("--seed", type=int, help="random seed for noise and disturbances")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", dest="mode", action="store_const", const="lockstep", help="(default)")
    mode.add_argument("--realtime", dest="mode", action="store_const", const="realtime")
    p.add_argument("--speed", type=float, help="real-time speed factor")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the scenario's)")
    p.add_argument("--output-dir", help="where run directories go (default runs/)")
    p.add_argument("--config", help="YAML layered over defaults and scenario")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    p.add_argument("--vehicles", type=int, default=1, metavar="N",
                   help="fly N vehicles at once, in real time (sysid i+1, name mambo<i+1>, ports base+i): "
                        "each is armed, flies its mission and lands through the bus, one run directory each")
    p.add_argument("--zenoh", metavar="ENDPOINT",
                   help="Zenoh endpoint of the session's GCS (it listens there, the bridges connect; if "
                        "something already listens, fly joins it); default tcp/127.0.0.1:7447")
    bus = p.add_mutually_exclusive_group()
    bus.add_argument("--bus", dest="bus", action="store_true", default=None,
                     help="lockstep, one vehicle: also run its bridge, so the session is on the Zenoh bus")
    bus.add_argument("--no-bus", dest="bus", action="store_false",
                     help="lockstep, one vehicle: no bridge (the default; real-time and fleet runs always "
                          "use the bus)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_fly)


def cmd_fly(args: argparse.Namespace) -> int:
    from rich.console import Console

    from gcs.session.fly import fly_session, make_run_dir, print_metrics

    check_vehicles(args.vehicles)
    check_endpoint("--zenoh", args.zenoh)
    check_positive("--duration", args.duration, "simulated seconds")
    check_speed(args.speed)
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        raise CommandError(f"--seed {args.seed}: expected an integer in 0..2**63-1", status=2)
    if args.vehicles > 1:
        if args.mode == "lockstep":
            raise CommandError("--lockstep flies one vehicle; several vehicles fly side by side in real time "
                               "(drop --lockstep)", status=2)
        args.mode = "realtime"
    extra = []
    for key, val in (("controller.type", args.controller), ("vehicle.profile", args.vehicle),
                     ("run.seed", args.seed), ("run.mode", args.mode), ("run.speed", args.speed),
                     ("run.duration_s", args.duration)):
        if val is not None:
            extra.append(f"{key}={val}")
    cfg = _config(args, extra)
    check_output_dir("--output-dir", args.output_dir)
    console = Console(stderr=args.json)
    progress = not args.no_progress and not args.json
    endpoint = args.zenoh or DEFAULT_ZENOH
    if args.vehicles > 1 or cfg["run"]["mode"] == "realtime":
        from gcs.session.fly import fly_fleet, print_summary

        result = fly_fleet(cfg, args.vehicles, args.output_dir, endpoint, show_progress=progress, console=console)
        if result.get("speed_warning"):
            print(f"asmc-gcs fly: {result['speed_warning']}", file=sys.stderr, flush=True)
        if args.json:
            print(json.dumps(result, default=float))
        elif args.vehicles > 1:
            print_summary(result, console)
        elif "metrics" in result:
            print_metrics(result["metrics"], console)
        if result["status"] != 0:
            print(f"asmc-gcs fly: {result.get('error', 'failed')}", file=sys.stderr)
        else:
            console.print("runs written to " + ", ".join(result["run_dirs"]))
        return result["status"]
    bus = LOCKSTEP_BUS if args.bus is None else args.bus
    if cfg["scenario"].get("mission_plan"):
        from gcs.station.plan import PlanError, read_plan, resolve_plan

        try:
            read_plan(resolve_plan(cfg["scenario"]["mission_plan"]))
        except PlanError as e:
            raise CommandError(str(e), status=2) from None
        if args.bus is False:
            raise CommandError("scenario.mission_plan is uploaded through the bridge: drop --no-bus", status=2)
        bus = True
    hub = None
    if bus:
        from asmc_link.common.config import instance_ports
        from gcs.session.fly import names_taken, open_bus, with_endpoint

        cfg = with_endpoint(cfg, endpoint)
        hub, hosting = open_bus(endpoint, cfg["zenoh"])  # the GCS end of the bus, for ground stations to join
        if not hosting and (clash := names_taken(hub, [instance_ports(cfg)["name"]], endpoint)):
            hub.close()
            raise CommandError(clash, status=2)
    try:
        run_dir = make_run_dir(cfg, args.output_dir)
    except OSError as e:
        if hub is not None:
            hub.close()
        raise CommandError(f"--output-dir {args.output_dir or cfg['run']['output_dir']}: cannot create the run "
                           f"directory ({e.strerror or e})", status=2) from None
    try:
        result = fly_session(cfg, run_dir, show_progress=progress, console=console, bus=bus)
    except OSError as e:
        if e.errno != errno.EADDRINUSE:
            raise
        raise CommandError(f"a UDP port of the session is in use ({e.strerror}): another fly or sim on the same "
                           "links.* ports? stop it or --set other ports") from None
    finally:
        if hub is not None:
            hub.close()
    if args.json:
        print(json.dumps(result, default=float))
    elif "metrics" in result:
        print_metrics(result["metrics"], console)
    if result["status"] != 0:
        print(f"asmc-gcs fly: {result.get('error', 'failed')}", file=sys.stderr)
    else:
        console.print(f"run written to {run_dir}")
    return result["status"]
