"""`python -m asmc_link.bridge`: MAVLink <-> Zenoh for one or many vehicles (docs/architecture.md, section 5).

Per vehicle (instance i, name ``mambo<i+1>`` unless configured) the bridge

- listens on UDP ``links.host:links.onboard_port + i`` (the controller's onboard link; the API port
  14540+i stays free for MAVSDK programs) for the vehicle's MAVLink stream. The vehicle's address is
  learned from its frames: where they come from is where commands go (and it follows a restarted vehicle once
  its old address was quiet for ADDR_HOLD_S; meanwhile the vehicle's ids from a second address are dropped and
  counted, ``link.spoofed_frames``, as are other systems' frames, ``link.foreign_frames``);
- publishes JSON state ``asmc/<v>/state/<topic>`` (rate-limited per ``zenoh.state_rates_hz``), events
  ``asmc/<v>/event`` (STATUSTEXT, every COMMAND_ACK, flight-state / armed / link changes) and every raw frame
  on ``asmc/<v>/mav_raw/out`` (octet-stream, attachment = 8-byte big-endian wall microseconds: a tlog record
  is attachment + payload);
- declares the liveliness token ``asmc/<v>/alive``;
- answers late joiners: a GET on ``asmc/<v>/state/**`` (or one topic) returns the latest sample of each topic
  (``status`` is built fresh for the GET);
- serves ``asmc/<v>/cmd/<name>`` (GET ``cmd/**`` lists the commands) and ``asmc/<v>/param/<NAME>`` (get, set
  with payload ``{"value": x}``, list with ``param/**``: one reply sample per parameter, key
  ``asmc/<v>/param/<NAME>``, in index order, then a ``reply_err`` naming missing indices if any stayed missing);
- sends a GCS HEARTBEAT (MAV_TYPE_GCS, sysid ``zenoh.gcs_sysid``, component 190) to the vehicle at 1 Hz.

Commands are COMMAND_LONG sent like MAVSDK does: resent up to ``zenoh.command_retries`` times,
``zenoh.command_timeout_s`` apart (with ``confirmation`` counting the resends) until the COMMAND_ACK for that
command arrives; IN_PROGRESS extends the wait. The reply is JSON ``{"ok", "result", "result_name", "reason",
"command", "command_name", "attempts", "elapsed_s", "progress"}``, ``reason`` = the last STATUSTEXT seen since
the command was sent. No ACK, an unknown command name or a bad payload is a ``reply_err`` with JSON
``{"error": "timeout" | "unknown_command" | "bad_request" | "no_link", "message": ...}``.

Signing (asmc_link/common/signing.py, the controller's rules): with a key (``links.signing_key_file``, else the
environment variable named by ``links.signing_key_env``) every frame to the vehicle is signed, and a frame from
it is taken only with a good signature, newer than the last of its stream (or a message of
``links.signing_unsigned``); the rest is dropped (``bad_frames``) and counted by cause in the status topic's
``link.signing`` and the ``stats`` line (``signing_*``). A bridge without the key still reads a signed
vehicle, but the vehicle ignores its commands: they time out.

One bridge for one vehicle, or for many (``--vehicles N`` = instances base..base+N-1, or ``--instances
0,2,5``). Recommended: one bridge per vehicle (the default, what ``asmc-gcs sim`` starts beside each
simulator/controller pair), like one mavsdk_server per vehicle: a vehicle's bridge lives and dies with it, its
liveliness token then means exactly "this vehicle's bridge is up", one busy vehicle (50 Hz state, a long param
list) never delays another's commands behind the same Python interpreter lock, and a restart touches one
vehicle. One process for many is there for many light vehicles on a small machine: fewer processes and Zenoh
sessions; it costs nothing in the code (every vehicle has its own socket, threads and keys).

Threads: one receiver per vehicle (parse, state, raw, wake command waiters), one service thread (GCS
heartbeats, periodic status, link-loss events, late-joiner GETs) and a few workers (commands and parameters,
which block waiting for the vehicle). Zenoh callbacks only enqueue. SIGINT/SIGTERM: undeclare, close the
session and the sockets, print a ``stats`` line, exit 0.

The parts: ``link.py`` (the MAVLink client side: socket, parsing, the vehicle's address, sending, signing),
``state.py`` (frames -> state samples, events, mav_raw, latest samples), ``requests.py`` (what a query asks
for, BadRequest), ``queries.py`` (the MAVLink transactions behind cmd/param queries), ``vehicle.py``
(VehicleBridge: those parts of one vehicle wired to Zenoh), ``names.py`` (MAVLink names and ids), this
module (several vehicles, the service loop, workers, the command line).
"""

from __future__ import annotations

import argparse
import queue
import signal
import sys
import threading
import time

from asmc_link.bridge.vehicle import VehicleBridge
from asmc_link.common import bus
from asmc_link.common import config as cfgmod
from asmc_link.common.cli import add_config_args, config_from_args
from asmc_link.common.signing import key_from_config

CMD_WORKERS = 2  # commands, setpoints, stream-rate requests
PARAM_WORKERS = 2  # parameter reads, sets and lists: a flood of slow ones cannot starve a command
N_WORKERS = CMD_WORKERS + PARAM_WORKERS
POOLS = {"cmd": CMD_WORKERS, "param": PARAM_WORKERS}
POOL_OF = {"cmd": "cmd", "rates": "cmd", "param": "param"}


class JobQueues:
    """One queue per pool (POOLS); `put` stamps each job with its arrival time (where a query's deadline
    counts from: bridge/queries.py) and files it by kind. Duck-types the SimpleQueue the vehicles put to."""

    def __init__(self) -> None:
        self.queues: dict[str, queue.SimpleQueue] = {k: queue.SimpleQueue() for k in POOLS}

    def put(self, job: tuple | None, pool: str | None = None) -> None:
        if job is None:
            self.queues[pool or "cmd"].put(None)
            return
        kind = job[0]
        self.queues[POOL_OF.get(kind, "cmd")].put((*job[:3], time.monotonic()))


class Bridge:
    """The vehicles of one process on one Zenoh session: the service loop and the query workers."""

    def __init__(self, cfg: dict, instances: list[int], names: list[str] | None = None):
        self.cfg = cfg
        self.session = bus.open_session(cfg["zenoh"])
        self.inbox = bus.Inbox()
        self.jobs = JobQueues()
        self.vehicles: list[VehicleBridge] = []
        self.workers: list[threading.Thread] = []  # set before anything can fail: close() reads it
        try:
            for k, i in enumerate(instances):
                name = names[k] if names else (None if len(instances) == 1 else f"mambo{i + 1}")
                self.vehicles.append(VehicleBridge(cfg, i, name, self.session, self.inbox))
        except BaseException:
            self.close()
            raise
        self.stop = threading.Event()
        self.status_period = 1.0 / max(0.1, float(cfg["zenoh"]["state_rates_hz"]["status"]) or 10.0)
        self.workers = [threading.Thread(target=self._worker, args=(pool,), name=f"{pool}-worker{k}", daemon=True)
                        for pool, n in POOLS.items() for k in range(n)]

    def start(self) -> None:
        for w in self.workers:
            w.start()
        for v in self.vehicles:
            v.start(self.jobs)  # type: ignore[arg-type]  # (JobQueues: a put like a SimpleQueue)

    def _worker(self, pool: str) -> None:
        jobs = self.jobs.queues[pool]
        while True:
            job = jobs.get()
            if job is None:
                return
            kind, v, query, arrival = job
            v.queries.run_job(kind, query, v.rates, arrival)

    def serve(self) -> None:
        """The service loop until ``stop``: late-joiner GETs, heartbeats, status, link checks."""
        next_hb = next_status = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                for v in self.vehicles:
                    v.send_heartbeat()
                    v.check_link()
            if now >= next_status:
                next_status += self.status_period
                if next_status < now:
                    next_status = now + self.status_period
                for v in self.vehicles:
                    v.publish_status()
            item = self.inbox.get(timeout=max(0.0, min(next_hb, next_status) - time.monotonic()))
            if item is None:
                continue
            (kind, v), query = item
            v.note_query()
            if kind == "state":
                try:
                    v.answer_state(query)
                except Exception as e:
                    print(f"asmc-bridge {v.name}: state query: {e!r}", file=sys.stderr, flush=True)
                finally:
                    bus.finish(query)
            else:
                self.jobs.put((kind, v, query))

    def close(self) -> None:
        for pool, n in POOLS.items():
            if self.workers:
                for _ in range(n):
                    self.jobs.put(None, pool)
        for w in self.workers:
            if w.is_alive():
                w.join(timeout=1.0)
        for v in self.vehicles:
            v.close()
        try:
            self.session.close()
        except Exception:
            pass


def validate(cfg: dict) -> None:
    """What the loader cannot check: the signing key (a missing, unreadable or bad key is a config error, exit
    2). The zenoh section's ranges are the rule table's (asmc_link/common/rules.py), checked at load."""
    key_from_config(cfg)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asmc-bridge", description=__doc__.splitlines()[0])
    add_config_args(ap)
    ap.add_argument("--vehicles", type=int, default=1,
                    help="serve N vehicles: instances links.instance .. +N-1 (default 1; one bridge per "
                         "vehicle is recommended)")
    ap.add_argument("--instances", help="comma-separated instance numbers to serve (instead of --vehicles)")
    ap.add_argument("--names", help="comma-separated vehicle names, one per instance (default mambo<i+1>, "
                                    "or links.name for a single vehicle)")
    args = ap.parse_args(argv)
    cfg = config_from_args(args)
    try:
        validate(cfg)
    except cfgmod.ConfigError as e:
        print(str(e), file=sys.stderr)
        return 2
    base = cfg["links"]["instance"]
    if args.instances:
        try:
            instances = [int(x) for x in args.instances.split(",") if x.strip()]
        except ValueError:
            print("asmc-bridge: --instances expects comma-separated integers", file=sys.stderr)
            return 2
    else:
        if args.vehicles < 1:
            print("asmc-bridge: --vehicles expects N >= 1", file=sys.stderr)
            return 2
        instances = list(range(base, base + args.vehicles))
    names = [x.strip() for x in args.names.split(",")] if args.names else None
    if names is not None and len(names) != len(instances):
        print(f"asmc-bridge: --names gives {len(names)} names for {len(instances)} vehicles", file=sys.stderr)
        return 2
    try:
        bridge = Bridge(cfg, instances, names)
    except OSError as e:
        print(f"asmc-bridge: cannot listen on udp {cfg['links']['host']}: {e.strerror or e}", file=sys.stderr)
        return 1
    except ValueError as e:
        print(f"asmc-bridge: {e}", file=sys.stderr)
        return 2

    def _stop(signum, frame):  # noqa: ARG001
        bridge.stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    for v in bridge.vehicles:
        print(f"asmc-bridge: {v.name} udp:{v.host}:{v.port} -> zenoh {bus.vehicle_root(v.name)}/**",
              file=sys.stderr, flush=True)
    bridge.start()
    try:
        bridge.serve()
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        for v in bridge.vehicles:
            print(v.stats_line(), file=sys.stderr, flush=True)
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
