"""One campaign flight, as a Dask task runs it: configuration, free ports, the flight (the two processes over
UDP as `asmc-gcs fly` does, or in one process), the outcome class and a flat row of metrics.

Outcome classes (first that applies):
- ``timeout``: the flight did not finish within its wall-time budget (its processes were killed);
- ``crashed``: a process died, the logs did not give telemetry, the metrics are not finite, or the vehicle lost
  control: true |roll| or |pitch| >= CRASH_TILT_RAD, or it touched the ground in the mission after take-off
  (true altitude <= TOUCH_ALT_M after TOUCH_AFTER_S of mission; the criteria the default gains were searched with);
- ``fence``: the estimated altitude passed ``limits.max_altitude_m + failsafe.fence_margin_m`` while flying
  (the controller's geofence breach; its landing is flown in FAILSAFE state);
- ``failsafe``: the state column of telemetry.csv shows FAILSAFE (6) at any row;
- ``complete``: none of these.

An in-process flight stops at its crash (`crash_reason`, the same criteria checked on the truth every step), so a
wide tuning space does not fly out 60 s of tumbling; its logs, telemetry and metrics (the same keys) cover the
flight up to the crash, and outcome.json says ``ended_by: crash: <reason>``.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from asmc_link.common import config as cfgmod
from asmc_link.common.protocol import FlightState
from gcs.campaign.spec import Flight, config_hash

OUTCOMES = ("complete", "crashed", "failsafe", "fence", "timeout")
CRASH_TILT_RAD = 1.2
TOUCH_ALT_M = 0.02
TOUCH_AFTER_S = 3.0
CHANNELS = ("z", "phi", "theta", "psi", "attitude")
METRICS = ("rmse", "iae", "ise", "max_abs_e", "cse", "csa", "ce")
METRIC_COLUMNS = tuple(f"{c}_{m}" for c in CHANNELS for m in METRICS) + ("est_attitude_rms_rad",
                                                                         "est_altitude_rms_m", "asmc_mechanism")
RISE_MIN = 1.5  # the ASMC's adaptation mechanism (paper Remark 2), as the search of the default gains checked it
FALL_MAX = 0.5


def free_udp_ports(k: int, host: str = "127.0.0.1") -> list[int]:
    """k distinct UDP ports free on ``host`` now (bound to port 0 together, so the kernel gives distinct ones;
    the same idea as gcs.testkit.free_udp_port). Another process may take one before the flight binds it: rare,
    and then the flight fails and Dask's retry flies it on new ports."""
    socks = []
    try:
        for _ in range(k):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def flight_config(flight: Flight) -> dict:
    """The flight's resolved configuration (ports still the defaults)."""
    return cfgmod.load_config(flight.scenario, overrides=flight.overrides())


def with_free_ports(cfg: dict) -> dict:
    """``links.*`` on free loopback ports, instance 0, so concurrent flights on one machine never collide."""
    hil, gcs, api, onboard = free_udp_ports(4, cfg["links"]["host"])
    cfg["links"].update(instance=0, hil_port=hil, gcs_port=gcs, api_port=api, onboard_port=onboard)
    return cfg


def _procs_with(text: str) -> list[int]:
    """Pids of this user's processes whose command line contains ``text`` (a run directory's path: only the
    flight's own children have it)."""
    me = os.getpid()
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == me:
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if text in cmd and "-m" in cmd:
            out.append(int(d.name))
    return out


def kill_flight_processes(run_dir: Path) -> int:
    """SIGKILL the controller/simulator processes of ``run_dir`` (left by a worker killed mid-flight, or a
    timed-out flight); returns how many."""
    n = 0
    for pid in _procs_with(str(run_dir) + "/"):
        try:
            os.kill(pid, signal.SIGKILL)
            n += 1
        except OSError:
            pass
    return n


def adaptation_mechanism(tel: dict[str, np.ndarray] | None, cfg: dict) -> float | None:
    """ASMC only: 1.0 if in every reference segment of every channel the adaptive gain Pi rises after the step
    (peak >= RISE_MIN x its value at the step) and ends the segment well below its peak (<= FALL_MAX x peak),
    else 0.0 (the requirement the default gains were searched with); None for other controllers or without telemetry."""
    if tel is None or cfg["controller"]["type"] != "asmc":
        return None
    mission = tel["state"] == float(FlightState.MISSION)
    if mission.sum() < 2:
        return None
    t = tel["t_s"][mission] - tel["t_s"][mission][0]
    for ch in ("z", "phi", "theta", "psi"):
        g_all = tel[f"gain_{ch}"][mission]
        ts = [float(p[0]) for p in cfg["scenario"]["references"][ch]] + [float(t[-1]) + 1.0]
        for a, b in zip(ts[:-1], ts[1:], strict=True):
            m = (t >= a) & (t < b)
            if m.sum() < 2:
                continue
            g = g_all[m]
            if not (g.max() >= RISE_MIN * g[0] and g[-1] <= FALL_MAX * g.max()):
                return 0.0
    return 1.0


def crash_reason(roll_rad: float, pitch_rad: float, altitude_m: float, mission_s: float | None) -> str | None:
    """The crash criteria of `classify` on one step of truth (``mission_s``: seconds since the MISSION state
    began, None before it): a one-line reason, or None while the vehicle is under control."""
    tilt = max(abs(roll_rad), abs(pitch_rad))
    if tilt >= CRASH_TILT_RAD:
        return f"tilt {tilt:.2f} rad >= {CRASH_TILT_RAD}"
    if mission_s is not None and mission_s >= TOUCH_AFTER_S and altitude_m <= TOUCH_ALT_M:
        return "touched the ground in the mission"
    return None


def classify(result: dict, cfg: dict, run_dir: Path, timed_out: bool,
             tel: dict[str, np.ndarray] | None = None) -> tuple[str, str | None]:
    """The outcome class and a one-line reason (module docstring); ``tel`` the joined telemetry, if read."""
    if timed_out:
        return "timeout", result.get("error")
    if result.get("status", 1) != 0 or "metrics" not in result:
        return "crashed", result.get("error") or result.get("telemetry_error") or "no metrics"
    tr = result["metrics"]["tracking"]["full"]
    if not all(math.isfinite(tr[c]["rmse"]) for c in ("z", "attitude")):
        return "crashed", "metrics not finite"
    if result.get("crash"):  # an in-process flight stopped at its crash
        return "crashed", result["crash"]
    if tel is not None:
        tilt = np.maximum(np.abs(tel["true_phi_rad"]), np.abs(tel["true_theta_rad"]))
        if np.nanmax(tilt) >= CRASH_TILT_RAD:
            return "crashed", f"tilt {np.nanmax(tilt):.2f} rad >= {CRASH_TILT_RAD}"
        mission = tel["state"] == float(FlightState.MISSION)
        if mission.any():
            t0 = tel["t_s"][mission][0]
            late = mission & (tel["t_s"] >= t0 + TOUCH_AFTER_S)
            if late.any() and np.min(tel["true_z_m"][late]) <= TOUCH_ALT_M:
                return "crashed", "touched the ground in the mission"
        lim = cfg["controller"]["limits"]["max_altitude_m"] + cfg["controller"]["failsafe"]["fence_margin_m"]
        flying = tel["state"] >= float(FlightState.TAKEOFF)
        if (flying & (tel["est_z_m"] > lim)).any():
            return "fence", f"estimated altitude above {lim:g} m"
        if (tel["state"] == float(FlightState.FAILSAFE)).any():
            return "failsafe", "FAILSAFE state in telemetry"
    return "complete", None


def _telemetry(run_dir: Path) -> dict[str, np.ndarray] | None:
    from gcs.analysis import telemetry

    try:
        return telemetry.join_logs(run_dir / "onboard.bin", run_dir / "sim.bin")
    except (OSError, ValueError, KeyError, IndexError):
        return None


def flat_metrics(metrics: dict | None) -> dict[str, float | None]:
    """METRIC_COLUMNS from metrics.json (None where absent)."""
    out: dict[str, float | None] = dict.fromkeys(METRIC_COLUMNS)
    if not metrics:
        return out
    full = metrics.get("tracking", {}).get("full", {})
    for c in CHANNELS:
        for m in METRICS:
            v = (full.get(c) or {}).get(m)
            out[f"{c}_{m}"] = float(v) if v is not None else None
    est = metrics.get("estimation") or {}
    out["est_attitude_rms_rad"] = est.get("attitude_rms_rad")
    out["est_altitude_rms_m"] = est.get("altitude_rms_m")
    return out


def fly_in_process_logged(cfg: dict, run_dir: Path) -> dict:
    """The flight in one process (gcs/session/inprocess.py's loop and its ``to_step``), writing onboard.bin
    and sim.bin as the two processes do, then the same telemetry.csv / metrics.json / outcome.json
    (``write_results``). ``fly_in_process`` itself keeps no logs, hence this loop: it is that loop plus the
    two log writers, nothing else."""
    from asmc_link.common.binlog import BinLogWriter
    from asmc_link.onboard.autopilot import LOG_COLUMNS, Autopilot
    from gcs.session.fly import write_results
    from gcs.session.inprocess import to_step
    from sitl.sim import TRUTH_COLUMNS, Simulator

    cfgmod.dump_config(cfg, run_dir / "config.yaml")
    sim = Simulator(cfg)
    ap = Autopilot(cfg)
    duration = cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"]
    n = int(round(duration * sim.rate_hz))
    delay = int(cfg["run"]["actuator_delay_steps"])
    pending = [((0.0, 0.0, 0.0, 0.0), False)] * delay
    ob = BinLogWriter(run_dir / "onboard.bin", LOG_COLUMNS, 1000)
    tr = BinLogWriter(run_dir / "sim.bin", TRUTH_COLUMNS, 1000)
    result: dict[str, Any] = {"status": 0, "run_dir": str(run_dir)}
    mission = FlightState.MISSION
    mission_t0: float | None = None
    plant = sim.plant
    try:
        tr.write_row(sim.truth_row((0.0, 0.0, 0.0, 0.0)))
        for _ in range(n):
            step = to_step(sim.sample())
            motors = ap.tick(step)
            ob.write_row(ap.log_row())
            pending.append((motors, ap.armed))
            controls, armed = pending.pop(0)
            tr.write_row(sim.truth_row(sim.step(controls, armed)))
            if mission_t0 is None and ap.state == mission:
                mission_t0 = sim.t_s
            roll, pitch, _ = plant.euler()
            crash = crash_reason(roll, pitch, plant.altitude_m, None if mission_t0 is None else sim.t_s - mission_t0)
            if crash is not None:  # the rest would be tumbling: stop here (module docstring)
                result.update(crash=crash, ended_by=f"crash: {crash}")
                break
        result["complete"] = "crash" not in result
    except Exception as e:  # noqa: BLE001 - a numerical blow-up is a crashed flight, not a dead worker
        result.update(status=1, error=f"in-process flight failed: {type(e).__name__}: {e}")
    finally:
        ob.close()
        tr.close()
    write_results(cfg, run_dir, result)
    return result


def fly_flight(flight: Flight, campaign_dir: str, timeout_s: float | None = None) -> dict:
    """Fly ``flight`` into ``campaign_dir/runs/<key>/`` and return its database row (store.ROW_FIELDS).
    Runs on a Dask worker: pure for a given flight (ports and wall time aside), so a retry flies it again."""
    from gcs.session.fly import fly_session

    run_dir = Path(campaign_dir) / "runs" / flight.key
    kill_flight_processes(run_dir)  # orphans of an earlier attempt on a worker that was killed
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    cfg = flight_config(flight)
    chash = config_hash(cfg)
    duration = float(cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"])
    if timeout_s is None:
        timeout_s = 30.0 + duration  # lockstep flies ~40x real time: this only catches a hung flight
    wall0 = time.monotonic()
    timed_out = threading.Event()
    if flight.runner == "in-process":
        result = fly_in_process_logged(cfg, run_dir)
        timed_out_flag = time.monotonic() - wall0 > timeout_s
    else:
        cfg = with_free_ports(cfg)
        done = threading.Event()

        def watchdog() -> None:
            if not done.wait(timeout_s):
                timed_out.set()
                kill_flight_processes(run_dir)

        threading.Thread(target=watchdog, daemon=True).start()
        try:
            result = fly_session(cfg, run_dir, show_progress=False)
        finally:
            done.set()
        timed_out_flag = timed_out.is_set()
    wall_s = time.monotonic() - wall0
    tel = _telemetry(run_dir) if "metrics" in result else None
    outcome, reason = classify(result, cfg, run_dir, timed_out_flag, tel)
    metrics = flat_metrics(result.get("metrics"))
    metrics["asmc_mechanism"] = adaptation_mechanism(tel, cfg)
    try:
        from distributed import get_worker

        worker = get_worker().address
    except (ImportError, ValueError):
        worker = f"local-{os.getpid()}"
    return {"flight_key": flight.key, "scenario": flight.scenario, "controller": flight.controller,
            "seed": flight.seed, "draw": flight.draw, "sampled": dict(flight.sampled), "config_hash": chash,
            "runner": flight.runner, "outcome": outcome, "reason": reason, "status": int(result.get("status", 1)),
            "wall_s": round(wall_s, 4), "worker": worker, "run_dir": str(run_dir),
            "metrics": metrics, "replay": flight.replay()}
