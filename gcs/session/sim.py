"""`asmc-gcs sim`: N simulated vehicles on the bus, like PX4's `make px4_sitl` or ArduPilot's `sim_vehicle.py`.

Instance i (docs/architecture.md, section 2): sysid i+1, name ``mambo<i+1>``, HIL port 4560+i, GCS port 14550 and API
port 14540+i (as PX4 SITL: the controller sends there and nothing of ours listens, they are for QGroundControl and for
MAVSDK/MAVProxy programs), onboard port 14030+i (PX4's onboard link: the bridge listens there).
Each vehicle is three processes: ``python -m sitl`` (real time, forever), ``python -m asmc_link.onboard``
(``run.autostart=false``: it waits on the ground for arm and commands) and its own
``python -m asmc_link.bridge`` (one bridge per vehicle, as the bridge's docstring recommends: its liveliness
token then means "this vehicle's bridge is up", and one busy vehicle never delays another's commands).

The Zenoh endpoint: ``sim`` hosts the ground station's listening session on ``--zenoh`` (default
``tcp/127.0.0.1:7447``) and every bridge connects to it, so ``asmc-gcs vehicles``, ``watch``, ``arm`` ... with
their default ``zenoh.connect`` find the vehicles at once. ``--connect`` joins an existing bus instead (a
router or a listening GCS at that endpoint).

`sim` prints the table of endpoints once every vehicle is on the bus, then waits until Ctrl-C (SIGINT or
SIGTERM) and stops every child (exit 0). If a child dies, it says which, of which vehicle and how ("bridge of
mambo1 killed by SIGKILL"), stops the rest and exits 1; with ``--respawn`` it starts a dead controller or
bridge again instead (run_sim). ``outcome.json`` in the log directory says how the session ended.

``Fleet`` (the launcher) is shared with ``asmc-gcs fly --vehicles N`` and the pytest kit (gcs/testkit.py).
"""

from __future__ import annotations

import copy
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from asmc_link.common import config as cfgmod
from gcs.session.processes import Child, respawn, spawn, stop

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
READY_TIMEOUT_S = 30.0
DEATH_GRACE_S = 0.5  # a child gone at the same moment as our Ctrl-C (the terminal signals the whole group)
MAX_RESPAWNS = 5  # per process of a vehicle, with --respawn: beyond that it is a crash loop, not a fault


class FleetError(Exception):
    """A fleet that could not start or lost a child; ``str(e)`` is one line."""


@dataclass
class Slot:
    """One simulated vehicle: its identity, endpoints, directory and processes."""

    instance: int
    name: str
    sysid: int
    host: str
    hil_port: int
    gcs_port: int
    api_port: int
    onboard_port: int
    endpoint: str
    dir: Path
    cfg: dict
    children: list[Child] = field(default_factory=list)

    def row(self) -> dict:
        return {"name": self.name, "sysid": self.sysid, "instance": self.instance,
                "hil": f"udp:{self.host}:{self.hil_port}", "gcs": f"udp:{self.host}:{self.gcs_port}",
                "api": f"udp:{self.host}:{self.api_port}", "onboard": f"udp:{self.host}:{self.onboard_port}",
                "zenoh": self.endpoint,
                "keys": f"asmc/{self.name}/**", "logs": str(self.dir), "seed": self.cfg["run"]["seed"]}


def vehicle_configs(cfg: dict, n: int, endpoint: str, *, mode: str | None = "realtime", autostart: bool = False,
                    ports: list[tuple[int, ...]] | None = None, gcs_port: int | None = None,
                    seeds: list[int] | None = None) -> list[dict]:
    """Per-vehicle resolved configurations: instance i (sysid i+1), the bridge connecting to ``endpoint``.

    Seeds: each vehicle of a fleet its own, so no two share their noise and disturbances: ``seeds[k]`` when
    given, else ``run.seed + k`` (one vehicle keeps ``run.seed``, so its flight is the single-vehicle one).

    ``ports``: explicit (hil_port, api_port[, onboard_port]) per vehicle (tests: free ports); default base + i.
    ``mode``:
    run.mode for every vehicle (None: as configured)."""
    if seeds is not None and len(seeds) != n:
        raise FleetError(f"--seeds lists {len(seeds)} seed(s) for {n} vehicle(s): give one per vehicle")
    out = []
    base_name = cfg["links"]["name"]
    first = int(cfg["links"]["instance"]) if n == 1 else 0
    for k in range(n):
        c = copy.deepcopy(cfg)
        links = c["links"]
        i = first + k
        links["instance"] = i
        if n > 1:
            links["name"] = f"{base_name}{i + 1}" if base_name else ""
        if ports is not None:
            hil, api, *onboard = ports[k]
            links["hil_port"], links["api_port"] = hil - i, api - i
            if onboard:
                links["onboard_port"] = onboard[0] - i
        if gcs_port is not None:
            links["gcs_port"] = gcs_port
        if mode is not None:
            c["run"]["mode"] = mode
        c["run"]["autostart"] = bool(autostart)
        c["run"]["seed"] = int(seeds[k]) if seeds is not None else int(cfg["run"]["seed"]) + k
        c["zenoh"]["connect"] = [endpoint]
        c["zenoh"]["listen"] = []
        out.append(c)
    return out


class Fleet:
    """Start, watch and stop the processes of several vehicles (simulator, controller, bridge each)."""

    def __init__(self, cfgs: list[dict], dirs: list[Path], *, logs: bool = False, bridge: bool = True):
        if len(cfgs) != len(dirs):
            raise ValueError("one directory per vehicle")
        self.logs = logs
        self.bridge = bridge
        self.slots: list[Slot] = []
        for c, d in zip(cfgs, dirs, strict=True):
            p = cfgmod.instance_ports(c)
            self.slots.append(Slot(p["instance"], p["name"], p["sysid"], p["host"], p["hil_port"], p["gcs_port"],
                                   p["api_port"], p["onboard_port"],
                                   (c["zenoh"]["connect"] or c["zenoh"]["listen"] or [""])[0],
                                   Path(d), c))
        names = [s.name for s in self.slots]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle names must differ: {', '.join(names)}")

    @property
    def children(self) -> list[Child]:
        return [c for s in self.slots for c in s.children]

    def start(self) -> Fleet:
        """Per vehicle: controller, bridge, then the simulator (which sends to the controller's HIL port)."""
        try:
            for s in self.slots:
                s.dir.mkdir(parents=True, exist_ok=True)
                conf = s.dir / "config.yaml"
                cfgmod.dump_config(s.cfg, conf, header=f"{s.name}: sysid {s.sysid}, instance {s.instance}")
                common = ["--config", str(conf)]
                ctl = [*common, "--log", str(s.dir / "onboard.bin")] if self.logs else common
                s.children.append(spawn("controller", "asmc_link.onboard", ctl, s.dir / "controller.log",
                                        vehicle=s.name))
                if self.bridge:
                    s.children.append(spawn("bridge", "asmc_link.bridge", common, s.dir / "bridge.log",
                                            vehicle=s.name))
                sim = [*common, "--duration", "inf"] + (["--log", str(s.dir / "sim.bin")] if self.logs else [])
                if self.bridge:
                    sim.append("--bus")  # ground truth on asmc/<vehicle>/sim/truth
                s.children.append(spawn("simulator", "sitl", sim, s.dir / "sitl.log", vehicle=s.name))
        except BaseException:
            self.stop()
            raise
        return self

    def child(self, vehicle: str, role: str) -> Child:
        """The process of ``role`` (controller, bridge, simulator) of ``vehicle``."""
        for s in self.slots:
            if s.name == vehicle:
                for c in s.children:
                    if c.name == role:
                        return c
        raise KeyError(f"no {role} of {vehicle}")

    def respawn(self, vehicle: str, role: str) -> Child:
        """Start a dead controller or bridge again with its original command line (same config, same ports);
        its stderr log continues below the old one. A restarted controller's onboard log goes to
        ``onboard.<n>.bin`` (n = 1, 2, ...) so the log of the flight before the fault is kept whole. The
        simulator is the vehicle's world: a dead one is not restarted (the vehicle would teleport to the
        ground), and neither is a child that still runs."""
        if role == "simulator":
            raise ValueError("a dead simulator is not restarted: the vehicle's world is gone")
        old = self.child(vehicle, role)
        args = list(old.args)
        if "--log" in args:
            i = args.index("--log") + 1
            base = Path(args[i])
            stem = base.name.split(".")[0]
            n = 1
            while (base.parent / f"{stem}.{n}{base.suffix}").exists():
                n += 1
            args[i] = str(base.parent / f"{stem}.{n}{base.suffix}")
        new = respawn(old, args)
        for s in self.slots:
            if s.name == vehicle:
                s.children[s.children.index(old)] = new
        return new

    def dead(self) -> tuple[Slot, Child] | None:
        for s in self.slots:
            for c in s.children:
                if c.proc.poll() is not None:
                    return s, c
        return None

    @staticmethod
    def death_line(child: Child) -> str:
        """'controller of mambo1 killed by SIGKILL (log .../controller.log)'."""
        return f"{child.exit_line()} (log {child.log_path})"

    def check(self) -> None:
        d = self.dead()
        if d is not None:
            raise FleetError(self.death_line(d[1]))

    def pids(self) -> dict[str, dict[str, int]]:
        """``{vehicle: {role: pid}}`` of the running children (for scripts that check or signal them)."""
        return {s.name: {c.name: c.proc.pid for c in s.children} for s in self.slots}

    def records(self) -> list[dict]:
        """Every child's name, vehicle, pid, return code and signal (an outcome.json's ``children``)."""
        return [c.record() for c in self.children]

    def wait_ready(self, gs, timeout: float = READY_TIMEOUT_S, stop_event: threading.Event | None = None) -> None:
        """Until every vehicle's bridge is live and connected to its vehicle, with an attitude sample."""
        end = time.monotonic() + timeout
        pending = {s.name for s in self.slots}
        last: dict = {}
        while pending:
            self.check()
            if stop_event is not None and stop_event.is_set():
                raise KeyboardInterrupt
            for v in gs.vehicles(timeout=0.3):
                last[v["name"]] = v
                if v["name"] in pending and v["connected"] and v["flight_state"] is not None:
                    if gs.latest(v["name"], "attitude", timeout=0.3) is not None:
                        pending.discard(v["name"])
            if not pending:
                return
            if time.monotonic() > end:
                seen = ", ".join(f"{n}: {'connected' if last[n]['connected'] else 'no MAVLink yet'}"
                                 for n in sorted(pending) if n in last)
                raise FleetError(f"{', '.join(sorted(pending))} not on the bus after {timeout:g} s"
                                 + (f" ({seen})" if seen else " (no bridge liveliness token)"))
            time.sleep(0.1)

    def stop(self, sig=signal.SIGINT) -> None:
        """SIGINT first (every child closes its logs and sockets), SIGKILL after the grace period."""
        stop(self.children, sig)


# ---------------------------------------------------------------------------------------------------------
# the command


def print_endpoints(slots: list[Slot], endpoint: str, hosting: bool, out=None) -> None:
    """The endpoint table, plain text so it stays whole in any terminal width and in logs."""
    out = out or sys.stdout
    rows: list[tuple[str, ...]] = [
        ("vehicle", "sysid", "seed", "HIL (sim->controller)", "GCS (QGC/MAVProxy)", "API (MAVSDK)",
         "onboard (bridge)", "Zenoh keys")]
    for s in slots:
        r = s.row()
        rows.append((s.name, str(s.sysid), str(r["seed"]), r["hil"], r["gcs"], r["api"], r["onboard"], r["keys"]))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    lines = [f"asmc-gcs sim: {len(slots)} vehicle{'s' if len(slots) != 1 else ''} up"]
    for k, row in enumerate(rows):
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
        if k == 0:
            lines.append("  " + "  ".join("-" * w for w in widths))
    role = "the GCS session listens on" if hosting else "bridges and ground stations connect to"
    lines.append(f"Zenoh: {role} {endpoint}   e.g. asmc-gcs vehicles --zenoh {endpoint}")
    lines.append(f"logs: {slots[0].dir.parent}")
    lines.append("ready: asmc-gcs vehicles | watch | arm | takeoff 0.5 | setpoint --alt 0.8 | land | param ... ; "
                 "Ctrl-C stops every vehicle")
    print("\n".join(lines), file=out, flush=True)


def run_sim(cfg: dict, n: int, endpoint: str, *, connect: bool = False, workdir: Path | None = None,
            json_out: bool = False, console=None, stop_event: threading.Event | None = None,
            respawn: bool = False, seeds: list[int] | None = None, logs: bool = True) -> int:
    """Start n vehicles and serve until SIGINT/SIGTERM (or ``stop_event``); the exit status.

    A child that dies is reported by name, vehicle and signal ("bridge of mambo1 killed by SIGKILL"). By
    default, as PX4's and ArduPilot's SITL launchers do, that ends the session: the other children are stopped
    and the status is 1. With ``respawn`` (``--respawn``) sim is a supervisor for the controllers and bridges:
    a dead one is started again with its command line (the ground station sees the vehicle lost, then back),
    at most MAX_RESPAWNS times each; a dead simulator still ends the session. ``outcome.json`` in the log
    directory records how the session ended, every child's pid and exit, and each restart.

    ``logs`` (the default, as PX4's SITL keeps its ulogs): each vehicle's directory gets ``flight.tlog`` (its
    raw frames from the bus, wall time) and the controller's ``onboard.bin`` and the simulator's ``sim.bin``."""
    from rich.console import Console

    from gcs.station.client import EndpointInUse, GroundStation

    console = console or Console(stderr=json_out)
    stop_event = stop_event or threading.Event()
    if n < 1:
        raise FleetError("--vehicles expects N >= 1")
    workdir = Path(workdir or Path(cfg["run"]["output_dir"]) / f"{time.strftime('%Y%m%d-%H%M%S')}-sim")
    zc = dict(cfg["zenoh"])
    zc.update(listen=[] if connect else [endpoint], connect=[endpoint] if connect else [])
    try:
        gs = GroundStation(zc).open()
    except EndpointInUse as e:
        raise FleetError(f"{e}: move this session with --zenoh tcp/127.0.0.1:<port>, or join it with --connect") \
            from None
    except Exception as e:  # zenoh's error says why (address in use, bad endpoint)
        raise FleetError(f"cannot {'connect to' if connect else 'listen on'} {endpoint}: {e} "
                         f"(another asmc-gcs sim or GCS there? pass --zenoh tcp/127.0.0.1:<port> or --connect)") \
            from None
    assert gs.session is not None  # open() succeeded
    if connect and not (list(gs.session.info.peers_zid()) or list(gs.session.info.routers_zid())):
        gs.close()
        raise FleetError(f"nothing answers on Zenoh at {endpoint} (start `asmc-gcs router` there, or drop --connect)")
    cfgs = vehicle_configs(cfg, n, endpoint, seeds=seeds)
    fleet = Fleet(cfgs, [workdir / cfgmod.instance_ports(c)["name"] for c in cfgs], logs=logs)
    tlogs: list = []
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda signum, frame: stop_event.set())
    status = 0
    error = None
    restarts: list[dict] = []
    try:
        fleet.start()
        if logs:
            tlogs = start_tlogs(gs, fleet)
        fleet.wait_ready(gs, stop_event=stop_event)
        if json_out:
            pids = fleet.pids()
            print(json.dumps({"ok": True, "zenoh": endpoint, "hosting": not connect, "logs": str(workdir),
                              "vehicles": [{**s.row(), "pids": pids[s.name]} for s in fleet.slots]}), flush=True)
        else:
            print_endpoints(fleet.slots, endpoint, not connect)
        while not stop_event.wait(0.2):
            d = fleet.dead()
            if d is None or stop_event.wait(DEATH_GRACE_S):
                continue
            slot, child = d
            done = sum(1 for r in restarts if r["vehicle"] == slot.name and r["name"] == child.name)
            if not respawn or child.name == "simulator" or done >= MAX_RESPAWNS:
                raise FleetError(fleet.death_line(child))
            new = fleet.respawn(slot.name, child.name)
            restarts.append({**child.record(), "new_pid": new.proc.pid, "wall_time": time.time()})
            msg = {"ok": True, "event": "restarted", "vehicle": slot.name, "process": child.name,
                   "died": child.exit_line(), "pid": new.proc.pid}
            if json_out:
                print(json.dumps(msg), flush=True)
            print(f"asmc-gcs sim: {child.exit_line()}; started it again (pid {new.proc.pid})", file=sys.stderr,
                  flush=True)
    except KeyboardInterrupt:
        pass
    except FleetError as e:
        if not stop_event.is_set():  # else: the children saw the same Ctrl-C first
            error = str(e)
            if json_out:
                print(json.dumps({"ok": False, "error": error}), flush=True)
            print(f"asmc-gcs sim: {e}; stopping the other vehicles", file=sys.stderr, flush=True)
            status = 1
    finally:
        fleet.stop()
        close_tlogs(tlogs)
        gs.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        _write_outcome(workdir, status, error, fleet, restarts)
    if status == 0:
        console.print(f"asmc-gcs sim: stopped {len(fleet.slots)} vehicle(s); logs in {workdir}")
    return status


def start_tlogs(gs, fleet: Fleet) -> list:
    """Each vehicle's ``flight.tlog`` from its raw frames on the bus (as ``fly --vehicles N`` records):
    ``[(subscription, RawTlogWriter)]``, subscribed before the vehicles come up so the log starts at boot."""
    from gcs.station.record import RawTlogWriter

    out = []
    for slot in fleet.slots:
        slot.dir.mkdir(parents=True, exist_ok=True)
        writer = RawTlogWriter(slot.dir / "flight.tlog")
        out.append((gs.raw_frames(slot.name, writer.on_raw), writer))
    return out


def close_tlogs(tlogs: list) -> None:
    for sub, writer in tlogs:
        sub.close()
        writer.close()


def _write_outcome(workdir: Path, status: int, error: str | None, fleet: Fleet, restarts: list[dict]) -> None:
    """``outcome.json``: how the session ended, so a log directory says what happened after a fault."""
    try:
        workdir.mkdir(parents=True, exist_ok=True)
        (workdir / "outcome.json").write_text(json.dumps(
            {"command": "sim", "status": status, "error": error, "children": fleet.records(),
             "restarts": restarts}, indent=1) + "\n")
    except OSError:
        pass
