"""``asmc-gcs sim``: N simulated vehicles in real time until Ctrl-C (the session is gcs/session/sim.py)."""

from __future__ import annotations

import math

from gcs.cli.common import (
    CommandError,
    _config,
    check_endpoint,
    check_output_dir,
    check_speed,
    check_vehicles,
    parse_seeds,
    positive,
)
from gcs.session.sim import DEFAULT_ENDPOINT, FleetError, run_sim


def add_sim(sub) -> None:
    p = sub.add_parser("sim", help="start N simulated vehicles (simulator, controller, bridge each) until Ctrl-C",
                       description="Start N simulated vehicles in real time, each a simulator, a controller "
                                   "(waiting on the ground for commands) and a bridge onto the Zenoh bus; print "
                                   "their endpoints and serve until Ctrl-C. Instance i: sysid i+1, name "
                                   "mambo<i+1>, HIL port 4560+i, API port 14540+i (free for MAVSDK "
                                   "programs), onboard port 14030+i (the bridge).")
    p.add_argument("--vehicles", type=int, default=1, metavar="N", help="number of vehicles (default 1)")
    p.add_argument("--scenario", default="hover-short",
                   help="scenario loaded for mission-start (name or YAML path; default hover-short)")
    p.add_argument("--speed", type=positive, help="real-time speed factor (default run.speed)")
    p.add_argument("--zenoh", default=None, metavar="ENDPOINT",
                   help=f"Zenoh endpoint the GCS session listens on (default {DEFAULT_ENDPOINT})")
    p.add_argument("--connect", action="store_true",
                   help="connect to ENDPOINT (a router or a listening GCS) instead of listening there")
    p.add_argument("--log-dir",
                   help="where each vehicle's config, process logs and flight logs go (default runs/<time>-sim)")
    p.add_argument("--config", help="YAML layered over defaults and scenario")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    p.add_argument("--json", action="store_true", help="print the endpoints as one JSON line")
    p.add_argument("--no-logs", dest="logs", action="store_false",
                   help="keep no flight logs (default: flight.tlog, onboard.bin and sim.bin per vehicle in the log "
                        "directory, as PX4's SITL keeps its logs)")
    p.add_argument("--respawn", action="store_true",
                   help="start a controller or bridge that died again (default: a dead child ends the session, "
                        "exit 1)")
    p.add_argument("--seeds", type=parse_seeds, metavar="S1,S2,...",
                   help="one random seed per vehicle (default run.seed + i for vehicle i)")
    p.set_defaults(func=cmd_sim)


def cmd_sim(args) -> int:
    check_vehicles(args.vehicles)
    check_endpoint("--zenoh", args.zenoh)
    check_speed(args.speed)
    extra = [f"run.speed={args.speed}"] if args.speed is not None else []
    cfg = _config(args, extra)
    if not math.isfinite(cfg["run"]["speed"]) or cfg["run"]["speed"] <= 0:
        raise CommandError("--speed expects a factor > 0", status=2)
    check_output_dir("--log-dir", args.log_dir)
    endpoint = args.zenoh or DEFAULT_ENDPOINT
    try:
        return run_sim(cfg, args.vehicles, endpoint, connect=args.connect, workdir=args.log_dir, json_out=args.json,
                       respawn=args.respawn, seeds=args.seeds, logs=args.logs)
    except FleetError as e:
        raise CommandError(str(e)) from None
