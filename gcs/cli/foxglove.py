"""``asmc-gcs foxglove``: the live fleet as a Foxglove WebSocket server (gcs/station/foxglove.py)."""

from __future__ import annotations

import argparse
import sys

from gcs.cli.common import positive
from gcs.cli.export import require_foxglove
from gcs.cli.vehicle import EPILOG, EXIT_USAGE, VehicleCommandError, add_bus_args, emit, ground_station


def add_foxglove(sub) -> None:
    p = sub.add_parser("foxglove", help="serve the live fleet to Foxglove (WebSocket, ws://127.0.0.1:8765)",
                       description="A Foxglove WebSocket server fed from the bus: every live vehicle's state topics "
                                   "as JSON channels, its attitude and position as /tf, its status texts as "
                                   "foxglove.Log. In Foxglove: Open connection > Foxglove WebSocket > "
                                   "ws://HOST:PORT. Ctrl-C stops it.", epilog=EPILOG)
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765, Foxglove's; 0: any free)")
    p.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    add_bus_args(p, vehicle=False, timeout=False)
    p.set_defaults(func=cmd_foxglove)


def cmd_foxglove(args: argparse.Namespace) -> int:
    require_foxglove()
    from gcs.station.foxglove import serve

    if not 0 <= args.port <= 65535:
        raise VehicleCommandError("--port expects 0..65535", EXIT_USAGE)

    def announce(live) -> None:
        emit(args, {"event": "serving", "url": f"ws://{args.host}:{live.port}", "port": live.port}, None)
        print(f"asmc-gcs foxglove: serving the fleet on ws://{args.host}:{live.port} (Foxglove: Open connection > "
              f"Foxglove WebSocket); Ctrl-C stops", file=sys.stderr, flush=True)

    with ground_station(args) as gs:
        try:
            stats = serve(gs, args.host, args.port, args.duration, announce)
        except RuntimeError as e:  # foxglove-sdk: the port is taken, or the address is not ours
            raise VehicleCommandError(f"cannot serve on {args.host}:{args.port} ({str(e).splitlines()[0]}): "
                                      f"move it with --port", 1) from None
    emit(args, stats, f"asmc-gcs foxglove: {stats['messages']} messages on {len(stats['topics'])} topics, "
                      f"{stats['rate_hz']:.0f}/s")
    return 0
