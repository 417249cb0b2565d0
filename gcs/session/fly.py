"""`asmc-gcs fly`: one command flies a whole session.

Two ways, one result (a run directory per vehicle: config.yaml, flight.tlog, telemetry.csv, metrics.json):

- ``fly_session`` (one vehicle in lockstep, the default): `asmc-controller` and `asmc-sitl` as two processes
  talking MAVLink over UDP on loopback, ``run.autostart`` true (the vehicle flies its loaded mission from boot),
  deterministic for a seed. It records the vehicle's GCS stream as flight.tlog. With ``bus`` it also runs the
  vehicle's bridge, so the session is on the Zenoh bus (``asmc-gcs watch`` from another terminal sees it).
- ``fly_fleet`` (real-time runs, and N > 1 vehicles, always in real time): flies the session the way a person
  would. It starts the vehicles (simulator + controller with ``run.autostart=false`` + one bridge each,
  gcs.session.sim.Fleet), opens a GroundStation, waits for every vehicle on the bus, arms each and starts its mission
  through the bridges' command queryables, waits for each mission to complete (the controller's "Mission
  complete" status text, or ``--duration`` seconds of vehicle time into the mission) and lands it, recording
  each vehicle's flight.tlog from ``asmc/<v>/mav_raw/out``.

Afterwards telemetry.csv and metrics.json (over the rows flown in MISSION state) go into each run directory and
the metrics table (or, for several vehicles, a summary table) is printed. Ctrl-C stops every child cleanly and
keeps what was logged (status 130). A child that dies (a crash, a ``kill -9``) makes `fly` stop the others
and exit 1 with one line saying which process of which vehicle and how ("controller of mambo1 killed by
SIGKILL", or "... exited with status 1: <its last error line>").

Every run directory ends with ``outcome.json``, written whatever happened: ``status`` (0, 1, 130), ``error``,
``complete`` (the flight ran to its end), every child's pid, return code and signal, and what each log holds
(``onboard.bin`` / ``sim.bin``: rows, last t_s, bytes of a cut last record; ``flight.tlog``: frames). After a
fault telemetry.csv and metrics.json are still written from the logs as far as they go (metrics.json then
carries ``complete: false`` and the error), or are absent when the logs do not join; outcome.json says which.
"""

from __future__ import annotations

import copy
import json
import queue
import signal
import subprocess
import sys
import threading
import time
import typing
from pathlib import Path

from asmc_link.common import config as cfgmod
from asmc_link.common.scenario import ReferenceSchedule
from asmc_link.common.signals import stop_reason, stop_status
from gcs.analysis import telemetry
from gcs.session.processes import Child, spawn, stop
from gcs.station.recorder import UdpTlogRecorder

MISSION_MARGIN_S = 15.0  # wall seconds beyond duration / speed before a mission counts as stuck
LANDING_TIMEOUT_S = 30.0


def make_run_dir(cfg: dict, output_dir: str | None, suffix: str | None = None) -> Path:
    base = Path(output_dir or cfg["run"]["output_dir"])
    stamp = time.strftime("%Y%m%d-%H%M%S")
    name = f"{stamp}-{cfg['scenario']['name']}-{cfg['controller']['type']}" + (f"-{suffix}" if suffix else "")
    d = base / name
    n = 1
    while d.exists():
        n += 1
        d = base / f"{name}-{n}"
    d.mkdir(parents=True)
    return d


def with_endpoint(cfg: dict, endpoint: str) -> dict:
    """The configuration with the bridge connecting to ``endpoint`` (the GCS listens there)."""
    c = copy.deepcopy(cfg)
    c["zenoh"]["connect"], c["zenoh"]["listen"] = [endpoint], []
    return c


def fly_session(cfg: dict, run_dir: Path, show_progress: bool = True, console=None, bus: bool = False) -> dict:
    """Fly one vehicle (lockstep or real time, ``run.autostart`` as configured); returns {'status': exit code,
    'metrics': ..., 'error': ...}. ``bus``: also run the vehicle's bridge (it connects per ``cfg['zenoh']``)."""
    cfgmod.dump_config(cfg, run_dir / "config.yaml")
    ports = cfgmod.instance_ports(cfg)
    host = cfg["links"]["host"]
    duration = cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"]
    clock = "vehicle" if cfg["run"]["mode"] == "lockstep" else "wall"  # a lockstep tlog spans simulated time
    recorder = UdpTlogRecorder(host, ports["gcs_port"], run_dir / "flight.tlog", clock=clock).start()
    common = ["--config", str(run_dir / "config.yaml")]
    children: list[Child] = []
    result: dict = {"status": 0, "run_dir": str(run_dir)}
    progress_t = [0.0]
    try:
        name = ports["name"]
        children.append(spawn("controller", "asmc_link.onboard",
                              [*common, "--log", str(run_dir / "onboard.bin")], run_dir / "controller.log",
                              vehicle=name))
        if bus:
            children.append(spawn("bridge", "asmc_link.bridge", common, run_dir / "bridge.log", vehicle=name))
            result["bus"] = {"vehicle": name, "zenoh": cfg["zenoh"]["connect"] or cfg["zenoh"]["listen"]}
        plan = cfg["scenario"].get("mission_plan")
        if plan and bus:  # the scenario's mission, uploaded before the simulator starts (deterministic)
            result["mission"] = _upload_before_start(cfg, name, plan)
        sim = spawn("simulator", "sitl", [*common, "--log", str(run_dir / "sim.bin"), "--progress"],
                    run_dir / "sitl.log", stdout=subprocess.PIPE, vehicle=name)
        children.append(sim)

        sim_ended = threading.Event()  # its stdout closed: it is exiting (so `fly` ends without polling late)

        def read_progress():
            for line in sim.proc.stdout:
                if line.startswith("progress "):
                    progress_t[0] = float(line.split()[1])
            sim_ended.set()

        reader = threading.Thread(target=read_progress, daemon=True)
        reader.start()
        _watch(children, sim, duration, progress_t, show_progress, console, sim_ended)
        dead = [c for c in children if c.proc.poll() is not None and (c is not sim or c.proc.returncode != 0)]
        if dead:
            result.update(status=1, error=dead[0].exit_line())
        else:
            result["complete"] = True
    except KeyboardInterrupt as e:  # Ctrl-C, SIGTERM or SIGHUP (asmc_link/common/signals.py)
        stop(children, signal.SIGINT)
        result.update(status=stop_status(e), error=stop_reason(e))
    except Exception as e:  # the mission upload: a refused item, no bridge (gcs.station errors, PlanError)
        from gcs.station.client import GcsError
        from gcs.station.plan import PlanError

        if not isinstance(e, (GcsError, PlanError)):
            raise
        result.update(status=1, error=f"mission upload: {str(e).splitlines()[0]}")
    finally:
        stop(children)
        recorder.stop()
    result["tlog_frames"] = recorder.writer.frames
    result["children"] = [c.record() for c in children]
    write_results(cfg, run_dir, result)
    return result


def _upload_before_start(cfg: dict, name: str, plan: str) -> dict:
    """scenario.mission_plan uploaded through the vehicle's bridge (the code of `asmc-gcs mission upload`), while
    the controller waits for its first sensor step: the autostart then flies it from the first step."""
    from gcs.station.client import GroundStation
    from gcs.station.plan import resolve_plan, upload_when_connected

    gs = GroundStation(cfg["zenoh"], connect_timeout_s=5.0).open()
    try:
        reply = upload_when_connected(gs, name, resolve_plan(plan))
    finally:
        gs.close()
    return {"plan": plan, "items": reply["items"], "result": reply.get("result_name")}


def _mission_metrics(cfg: dict, tel: dict) -> dict:
    """metrics.json's ``mission``: the waypoints (NED m) and per leg the time and the cross-track error
    (gcs/analysis/metrics.leg_metrics) on ground truth, over the rows in MISSION state."""
    import numpy as np

    from asmc_link.common.protocol import FlightState
    from gcs.analysis.metrics import leg_metrics
    from gcs.station.plan import plan_waypoints, read_plan, resolve_plan

    h = cfg["links"]["home"]
    items, _ = read_plan(resolve_plan(cfg["scenario"]["mission_plan"]))
    wps = plan_waypoints(items, (h["latitude_deg"], h["longitude_deg"], h["altitude_amsl_m"]))
    m = tel["state"] == float(FlightState.MISSION)
    legs = leg_metrics(tel["t_s"][m], tel["true_x_m"][m], tel["true_y_m"][m], wps)
    xt = [lg["cross_track_max_m"] for lg in legs if lg["cross_track_max_m"] is not None]
    rms = [lg["cross_track_rms_m"] for lg in legs if lg["cross_track_rms_m"] is not None]
    return {"plan": cfg["scenario"]["mission_plan"], "waypoints_ned_m": [list(w) for w in wps], "legs": legs,
            "legs_reached": sum(lg["reached"] for lg in legs), "cross_track_max_m": max(xt, default=None),
            "cross_track_rms_m": float(np.sqrt(np.mean(np.square(rms)))) if rms else None,
            "mission_time_s": float(tel["t_s"][m][-1] - tel["t_s"][m][0]) if m.any() else None}


def write_results(cfg: dict, run_dir: Path, result: dict) -> None:
    """telemetry.csv and metrics.json of a flown run directory, into ``result`` (status 1 if they fail), then
    outcome.json (always)."""
    try:
        tel = telemetry.join_logs(run_dir / "onboard.bin", run_dir / "sim.bin")
        telemetry.write_csv(tel, run_dir / "telemetry.csv")
        sched = ReferenceSchedule.from_config(cfg)
        metrics = telemetry.flight_metrics(tel, 1.0 / cfg["run"]["control_rate_hz"],
                                           {c: sched.change_times(c) for c in telemetry.CHANNELS})
        metrics["vehicle_profile"] = cfg["vehicle"]["profile"]
        metrics["controller"] = cfg["controller"]["type"]
        metrics["scenario"] = cfg["scenario"]["name"]
        metrics["seed"] = cfg["run"]["seed"]
        if cfg["scenario"].get("mission_plan"):  # position tracking along the uploaded mission's legs
            metrics["mission"] = _mission_metrics(cfg, tel)
        if result["status"] != 0:
            metrics["complete"] = False
            metrics["error"] = result.get("error")
        telemetry.write_metrics(metrics, run_dir / "metrics.json")
        result["metrics"] = metrics
    except Exception as e:  # any log it cannot read (a full disk, a cut or empty log): outcome.json all the same
        result["telemetry_error"] = f"{type(e).__name__}: {e}" if not isinstance(e, (OSError, ValueError)) else str(e)
        if result["status"] == 0:
            result.update(status=1, error=f"could not build telemetry: {e}")
    write_outcome(run_dir, result)


def write_outcome(run_dir: Path, result: dict) -> None:
    """``outcome.json``: what happened to the run, whatever happened (see the module docstring)."""
    from asmc_link.common.binlog import binlog_info

    logs: dict = {}
    for name in ("onboard.bin", "sim.bin"):
        try:
            logs[name] = binlog_info(run_dir / name)
        except (OSError, ValueError) as e:
            logs[name] = {"error": str(e)}
    logs["flight.tlog"] = {"frames": result.get("tlog_frames", 0)}
    files = sorted(p.name for p in run_dir.iterdir() if p.is_file() and p.name != "outcome.json")
    out = {"status": result["status"], "error": result.get("error"), "complete": bool(result.get("complete")),
           "ended_by": result.get("ended_by"), "children": result.get("children", []), "logs": logs,
           "telemetry_error": result.get("telemetry_error"), "files": files}
    try:
        (run_dir / "outcome.json").write_text(json.dumps(out, indent=1, default=float) + "\n")
    except OSError:
        pass


def _watch(children, sim, duration, progress_t, show_progress, console, sim_ended: threading.Event) -> None:
    """Until the simulator finishes: progress bar, and stop at once if any child dies. ``sim_ended`` wakes it
    the moment the simulator closes its stdout, instead of up to one 50 ms poll later."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    cols = [TextColumn("flying"), BarColumn(), TextColumn("{task.completed:5.1f}/{task.total:.0f} s sim"),
            TimeElapsedColumn()]
    with Progress(*cols, console=console, transient=False, disable=not show_progress) as bar:
        task = bar.add_task("fly", total=duration)
        while True:
            bar.update(task, completed=progress_t[0])
            if sim.proc.poll() is not None:
                bar.update(task, completed=progress_t[0])
                return
            for c in children:
                if c is not sim and c.proc.poll() is not None:
                    return
            if sim_ended.wait(0.05):
                sim.proc.wait()  # its stdout closes as it exits: the return code follows at once
                bar.update(task, completed=progress_t[0])
                return


def print_metrics(metrics: dict, console) -> None:
    from rich.table import Table

    tr = metrics["tracking"]["full"]
    table = Table(title=f"{metrics['scenario']} · {metrics['controller']} · vehicle {metrics['vehicle_profile']}"
                        f" · seed {metrics['seed']}")
    table.add_column("channel")
    keys = ("rmse", "iae", "ise", "cse", "csa", "ce")
    for k in keys:
        table.add_column(k.upper(), justify="right")
    for ch in ("z", "phi", "theta", "psi", "attitude"):
        row = tr.get(ch, {})
        table.add_row(ch, *[f"{row[k]:.4g}" if row.get(k) is not None else "" for k in keys])
    console.print(table)
    est = metrics["estimation"]
    console.print(f"estimation error vs truth: attitude RMS {est['attitude_rms_rad']:.4f} rad, "
                  f"altitude RMS {est['altitude_rms_m']:.4f} m")



# ---------------------------------------------------------------------------------------------------------
# The bus: who hosts the GCS endpoint


def open_bus(endpoint: str, zenoh_cfg: dict | None = None):
    """A GroundStation for a fly session: listening on ``endpoint`` (docs/architecture.md, section 2: the GCS
    listens, the others connect), or, when something already listens there (a running `asmc-gcs sim`, a router),
    connected to it. Returns (GroundStation, hosting)."""
    from gcs.station.client import GroundStation

    base = {k: v for k, v in (zenoh_cfg or {}).items() if k not in ("listen", "connect")}
    try:
        return GroundStation({**base, "mode": "peer", "listen": [endpoint], "connect": []}).open(), True
    except Exception:  # noqa: BLE001 - in use: join whoever listens there
        pass
    return GroundStation({**base, "mode": "peer", "listen": [], "connect": [endpoint]}).open(), False


def names_taken(gs, names: list[str], endpoint: str) -> str | None:
    """The one-line reason a session joining someone else's bus cannot fly ``names`` there (a vehicle of that
    name is already live: two of them would answer every request), or None."""
    clash = sorted(set(names) & set(gs.live_vehicles(timeout=0.5)))
    if not clash:
        return None
    return (f"{', '.join(clash)} already on the bus at {endpoint} (an `asmc-gcs sim` or another fly?); "
            f"fly with --zenoh tcp/127.0.0.1:<free port>")


# ---------------------------------------------------------------------------------------------------------
# Real time and several vehicles: the session flown through the bus


class _Vehicle:
    """One vehicle's progress through arm -> mission -> land -> disarmed."""

    def __init__(self, slot, cfg: dict, duration_s: float):
        self.slot = slot
        self.name = slot.name
        self.cfg = cfg
        self.duration_ms = duration_s * 1000.0
        self.phase = "waiting"  # waiting, mission, landing, done, failed
        self.t_mission_ms: float | None = None
        self.t_ms: float | None = None
        self.t_land_ms: float | None = None
        self.mission_wall = 0.0
        self.land_wall = 0.0
        self.ended_by = None
        self.events: list[str] = []
        self.tlog: typing.Any = None  # a RawTlogWriter once the bus flight starts
        self.result: dict = {"status": 0, "vehicle": slot.name, "run_dir": str(slot.dir)}

    @property
    def mission_s(self) -> float:
        if self.t_mission_ms is None or self.t_ms is None:
            return 0.0
        t = self.t_ms if self.t_land_ms is None else self.t_land_ms
        return max(0.0, (t - self.t_mission_ms) / 1000.0)


def fly_fleet(cfg: dict, n: int, output_dir: str | None, endpoint: str, show_progress: bool = True,
              console=None) -> dict:
    """Fly n vehicles through the bus (``run.mode`` as configured: the CLI sends real-time runs and every
    fleet here); one run directory each.

    Returns ``{'status', 'vehicles': [per-vehicle result like fly_session's], 'error'?}`` and, for one
    vehicle, that vehicle's ``run_dir`` and ``metrics`` at the top level too."""
    from gcs.session.sim import Fleet, FleetError, vehicle_configs
    from gcs.station.client import GcsError
    from gcs.station.plan import PlanError
    from gcs.station.record import RawTlogWriter

    duration = float(cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"])
    speed = float(cfg["run"]["speed"]) if cfg["run"]["mode"] == "realtime" else 1.0
    cfgs = vehicle_configs(cfg, n, endpoint, mode=None, autostart=False)
    names = [cfgmod.instance_ports(c)["name"] for c in cfgs]
    dirs = [make_run_dir(c, output_dir, suffix=name if n > 1 else None) for c, name in zip(cfgs, names, strict=True)]
    out: dict = {"status": 0, "zenoh": endpoint, "vehicles": []}
    gs, hosting = open_bus(endpoint, cfg["zenoh"])
    out["hosting"] = hosting
    fleet = None
    vs: list[_Vehicle] = []
    subs = []
    try:
        if not hosting and (clash := names_taken(gs, names, endpoint)):
            raise FleetError(clash)
        fleet = Fleet(cfgs, dirs, logs=True)
        vs = [_Vehicle(s, c, duration) for s, c in zip(fleet.slots, cfgs, strict=True)]
        fleet.start()
        fleet.wait_ready(gs)
        events: queue.SimpleQueue = queue.SimpleQueue()
        status: dict[str, dict] = {}
        for v in vs:
            tlog = v.tlog = RawTlogWriter(v.slot.dir / "flight.tlog")
            subs.append(gs.raw_frames(v.name, tlog.on_raw))
            subs.append(gs.events(v.name, events.put))
            subs.append(gs.subscribe(v.name, "status", lambda u: status.__setitem__(u.vehicle, u.data)))
        plan = cfg["scenario"].get("mission_plan")
        for v in vs:  # as a person would: (upload the scenario's mission,) arm, then start the loaded mission
            if plan:
                from gcs.station.plan import resolve_plan, upload_plan

                upload_plan(gs, v.name, resolve_plan(plan))
            gs.command(v.name, "arm")
            gs.command(v.name, "mission_start")
            v.phase, v.mission_wall = "mission", time.monotonic()
        _fly_until_landed(gs, fleet, vs, events, status, duration, speed, show_progress, console)
    except KeyboardInterrupt as e:
        out.update(status=stop_status(e), error=stop_reason(e))
    except (FleetError, GcsError, TimeoutError, PlanError) as e:
        out.update(status=1, error=str(e).splitlines()[0])
    finally:
        for sub in subs:
            sub.close()
        for v in vs:
            if v.tlog is not None:
                v.tlog.close()
        if fleet is not None:
            fleet.stop()
        gs.close()
    for v in vs:
        r = v.result
        r.update(mission_s=round(v.mission_s, 3), ended_by=v.ended_by, phase=v.phase,
                 tlog_frames=v.tlog.frames if v.tlog else 0, children=[c.record() for c in v.slot.children],
                 complete=out["status"] == 0 and v.phase == "done")
        if out["status"] and not r.get("error"):
            r.update(status=out["status"], error=out.get("error"))
        write_results(v.cfg, v.slot.dir, r)
        out["vehicles"].append(r)
    if cfg["run"]["mode"] == "realtime" and vs:
        warn = speed_warning(speed, {v.name: sim_speed(v.slot.dir / "sitl.log") for v in vs})
        if warn:
            out["speed_warning"] = warn
    if out["status"] == 0:
        bad = [r for r in out["vehicles"] if r["status"]]
        if bad:
            out.update(status=1, error=f"{bad[0]['vehicle']}: {bad[0].get('error')}")
    out["run_dirs"] = [r["run_dir"] for r in out["vehicles"]]
    if n == 1 and out["vehicles"]:
        out["run_dir"] = out["vehicles"][0]["run_dir"]
        if "metrics" in out["vehicles"][0]:
            out["metrics"] = out["vehicles"][0]["metrics"]
    return out


SLOW_SPEED_RATIO = 0.8  # below this share of the asked speed the run is reported as not kept up
SLOW_MISSED_SHARE = 0.1  # or with more than this share of steps flown without the controller's answer


def sim_speed(sitl_log: Path) -> dict | None:
    """The simulator's achieved speed from its closing ``stats`` line: ``{achieved, sim_s, wall_s, sent,
    missed}``, None without one (a killed simulator)."""
    try:
        lines = [ln for ln in sitl_log.read_text(errors="replace").splitlines() if ln.startswith("stats ")]
    except OSError:
        return None
    if not lines:
        return None
    kv = dict(f.split("=", 1) for f in lines[-1].split()[1:] if "=" in f)
    try:
        sim_s, wall_s = float(kv["sim_time_s"]), float(kv["wall_s"])
        sent, missed = int(kv.get("sent", 0)), int(kv.get("missed", 0))
    except (KeyError, ValueError):
        return None
    return {"achieved": round(sim_s / wall_s, 2) if wall_s > 0 else None, "sim_s": sim_s, "wall_s": wall_s,
            "sent": sent, "missed": missed}


def speed_warning(asked: float, speeds: dict[str, dict | None]) -> str | None:
    """One line when the machine could not fly as fast as asked (``--realtime --speed X``): the simulator ran
    slower than X, or the controller missed its deadline on many steps; None when it kept up."""
    worst = None
    for name, sp in speeds.items():
        if not sp or not sp["achieved"] or sp["wall_s"] < 0.5:
            continue
        missed = sp["missed"] / sp["sent"] if sp["sent"] else 0.0
        if sp["achieved"] < SLOW_SPEED_RATIO * asked or missed > SLOW_MISSED_SHARE:
            if worst is None or sp["achieved"] < worst[1]["achieved"]:
                worst = (name, sp, missed)
    if worst is None:
        return None
    name, sp, missed = worst
    return (f"warning: asked for {asked:g}x real time, this machine kept up {sp['achieved']:g}x ({name}'s simulator: "
            f"{sp['sim_s']:.1f} s simulated in {sp['wall_s']:.1f} s; the controller missed {sp['missed']} of "
            f"{sp['sent']} steps, {missed:.0%}): the flight is not the one asked for, lower --speed")


def _fly_until_landed(gs, fleet, vs, events, status, duration, speed, show_progress, console) -> None:
    """Until every vehicle is landed and disarmed: mission end -> land, child deaths, timeouts, progress."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from gcs.session.sim import FleetError

    by_name = {v.name: v for v in vs}
    cols = [TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:5.1f}/{task.total:.0f} s"),
            TextColumn("{task.fields[phase]}"), TimeElapsedColumn()]
    with Progress(*cols, console=console, transient=False, disable=not show_progress) as bar:
        tasks = {v.name: bar.add_task(v.name, total=duration, phase=v.phase) for v in vs}
        while any(v.phase not in ("done", "failed") for v in vs):
            fleet.check()
            for v in vs:  # frames stop when a bridge dies: what is buffered goes to disk within 100 ms anyway
                if v.tlog is not None:
                    v.tlog.flush()
            while True:
                try:
                    u = events.get_nowait()
                except queue.Empty:
                    break
                v = by_name.get(u.vehicle)
                e = u.data or {}
                if v is None:
                    continue
                kind = e.get("kind")
                if kind == "statustext":
                    v.events.append(e.get("text", ""))
                if kind == "flight_state" and e.get("to_state") == "mission" and v.t_mission_ms is None:
                    v.t_mission_ms = e.get("time_boot_ms")
                if v.phase == "mission" and kind == "statustext" and e.get("text") == "Mission complete":
                    v.ended_by = "mission complete"
                if v.phase in ("mission", "landing") and (
                        (kind == "armed" and e.get("armed") is False)
                        or (kind == "statustext" and e.get("text") == "Landed")):
                    v.phase = "done"
                    v.ended_by = v.ended_by or "disarmed"
                if kind == "flight_state" and e.get("to_state") == "failsafe":
                    v.result["failsafe"] = True
            now = time.monotonic()
            for v in vs:
                st = status.get(v.name) or {}
                if st.get("time_boot_ms") is not None:
                    v.t_ms = st["time_boot_ms"]
                    if v.t_mission_ms is None and st.get("flight_state") == "mission":
                        v.t_mission_ms = v.t_ms
                if v.phase == "mission":
                    if v.ended_by is None and v.t_mission_ms is not None and v.mission_s >= duration:
                        v.ended_by = "duration"
                    if v.ended_by is not None:
                        gs.command(v.name, "land")
                        v.phase, v.land_wall, v.t_land_ms = "landing", now, v.t_ms
                    elif now - v.mission_wall > duration / speed + MISSION_MARGIN_S:
                        raise FleetError(f"{v.name}: mission not over after {now - v.mission_wall:.0f} s "
                                         f"(vehicle time {v.mission_s:.1f} s of {duration:g})")
                elif v.phase == "landing" and now - v.land_wall > LANDING_TIMEOUT_S:
                    raise FleetError(f"{v.name}: not landed {LANDING_TIMEOUT_S:g} s after the land command "
                                     f"(state {st.get('flight_state')})")
                bar.update(tasks[v.name], completed=min(duration, v.mission_s), phase=v.phase)
            time.sleep(0.05)


def print_summary(result: dict, console) -> None:
    from rich.table import Table

    t = Table(title=f"fly: {len(result['vehicles'])} vehicles")
    for col in ("vehicle", "status", "mission s", "ended by", "RMSE z m", "RMSE att rad", "tlog frames"):
        t.add_column(col)
    for r in result["vehicles"]:
        tr = (r.get("metrics") or {}).get("tracking", {}).get("full", {})
        rz = (tr.get("z") or {}).get("rmse")
        ra = (tr.get("attitude") or {}).get("rmse")
        t.add_row(r["vehicle"], "ok" if r["status"] == 0 else f"{r['status']}: {r.get('error')}",
                  f"{r.get('mission_s', 0):.1f}", str(r.get("ended_by") or "-"),
                  f"{rz:.4g}" if rz is not None else "-", f"{ra:.4g}" if ra is not None else "-",
                  str(r.get("tlog_frames", 0)))
    console.print(t)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use `asmc-gcs fly`")
