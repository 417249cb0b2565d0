"""Fault campaign: one lockstep ``asmc-gcs fly`` per configured fault, against the fault-free flight. Prints JSON.

Run: python bench/fault_campaign.py --markdown           (about 1-2 minutes on 2 cores; a markdown table)
     python bench/fault_campaign.py > campaign.json      (the same, JSON on stdout)
     python bench/fault_campaign.py --only sonar,imu     (flights whose name contains one of these words)

Every flight is ``python -m gcs fly --json --lockstep`` with its own free HIL/GCS/API ports and one fault from the
configuration (``faults.hil.*`` or ``faults.sensors`` events, the sensor failsafe settings), at most ``--jobs``
(default 2) flights at a time. Groups:

- ``hil``: HIL link loss 1/5/20 %, duplication and reordering 5 %, on the paper's 60 s study (``--hil-scenario``).
  In lockstep the link resends after ``run.hil_timeout_ms`` (``--hil-timeout-ms``, default 5 ms as in
  bench_hil_faults.py, for every flight), so the flight is the fault-free one bit for bit
  (``identical_to_reference``: telemetry.csv byte-equal) and the cost is wall time and the resend counters.
- ``sensor``: each sensor fault kind once on hover-short (8 s hover at 0.5 m, faults from 3-5 s): sonar dropout,
  outliers, out of range; a gyro bias step; NaN and absurd IMU samples for 10 steps; baro NaN; mag and flow
  dropouts. These should be flown through (outcome ``completed``).
- ``failsafe``: the IMU lost (gyro NaN) beyond ``controller.failsafe.sensor_timeout_s`` with sensor_action land
  and cut, and sonar + baro lost together (land on the inertial estimate). These should end ``failed safe``.

Per flight: the exit status, the outcome (``completed``; ``failed safe``: the failsafe state was entered or the
vehicle disarmed before the end, and it ended disarmed on the ground; ``failed`` otherwise; ``error``: fly exited
non-zero), the final flight state, when it disarmed, the fastest descent after the fault, RMSE of z and of the
attitude from metrics.json (over the rows flown in MISSION state, as fly computes them: a flight that left
MISSION early is scored on fewer, take-off-heavy rows) and their ratio to the fault-free flight of the same
scenario, the largest |z - z_ref| in MISSION state after the fault (after 3 s for the reference and HIL rows),
the relevant counters of the controller's and simulator's ``stats`` lines (controller.log, sitl.log) and every
counter that differs from the fault-free flight (``changed_counters``, timing counters left out), the
STATUSTEXTs of flight.tlog that the fault-free flight did not send, fly's wall time and the simulator's own loop
time (in parentheses in the table).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from asmc_link.common.protocol import FlightState
from gcs.session.processes import parse_stats

HOVER = "hover-short"
TIMING_KEYS = ("wall_s", "tick_", "gcs_", "sim_time_s")  # counters that move between identical flights


@dataclass
class Flight:
    name: str
    group: str  # hil | sensor | failsafe | reference
    scenario: str
    sets: list[str] = field(default_factory=list)  # --set overrides: the fault
    counters: tuple[str, ...] = ()  # c.<controller key> / s.<simulator key> shown in the table
    fault_t_s: float = 3.0  # first fault onset (for max |e_z| after the fault; 3 s, after take-off, by default)
    duration_s: float | None = None


HIL_COUNTERS = ("s.resent", "s.timeouts", "s.fault_dropped_out", "s.fault_dropped_in", "s.fault_duplicated_out",
                "s.fault_duplicated_in", "s.fault_reordered_out", "s.fault_reordered_in", "c.duplicates",
                "c.out_of_order", "c.lost", "s.stale")


def sensors(*events: str) -> list[str]:
    return ["faults.sensors=[" + ", ".join(events) + "]"]


def campaign(hil_scenario: str) -> list[Flight]:
    fs = []
    fs.append(Flight(f"fault-free ({hil_scenario})", "reference", hil_scenario))
    for p in (0.01, 0.05, 0.2):
        fs.append(Flight(f"hil loss {p:.0%}", "hil", hil_scenario, [f"faults.hil.loss={p}"], HIL_COUNTERS))
    fs.append(Flight("hil duplicate 5%", "hil", hil_scenario, ["faults.hil.duplicate=0.05"], HIL_COUNTERS))
    fs.append(Flight("hil reorder 5%", "hil", hil_scenario, ["faults.hil.reorder=0.05"], HIL_COUNTERS))
    if hil_scenario != HOVER:
        fs.append(Flight(f"fault-free ({HOVER})", "reference", HOVER))
    sonar = ("c.health_sonar_lost", "c.sonar_rejected", "c.sonar_invalid", "c.sonar_resets", "c.coasted_steps")
    imu = ("c.gyro_rejected", "c.accel_rejected", "c.health_imu_bad", "c.health_imu_lost")
    fs += [
        Flight("sonar dropout 2 s", "sensor", HOVER, sensors("{t_s: 4, duration_s: 2, sensor: sonar, kind: dropout}"),
               sonar, 4.0),
        Flight("sonar outliers 1 s", "sensor", HOVER,
               sensors("{t_s: 3, duration_s: 1, sensor: sonar, kind: outlier}"), sonar, 3.0),
        Flight("sonar out_of_range 0.5 s", "sensor", HOVER,
               sensors("{t_s: 3, duration_s: 0.5, sensor: sonar, kind: out_of_range}"), sonar, 3.0),
        Flight("gyro bias step 0.05 rad/s", "sensor", HOVER,
               sensors("{t_s: 3, duration_s: 100, sensor: gyro, kind: bias, value: 0.05}"),
               ("c.gyro_rejected", "c.accel_gated", "c.accel_innovation_rejected", "c.accel_resets"), 3.0),
        Flight("IMU NaN 10 steps", "sensor", HOVER,
               sensors("{t_s: 3, duration_s: 0.05, sensor: gyro, kind: nan}",
                       "{t_s: 3.5, duration_s: 0.05, sensor: accel, kind: nan}"), imu, 3.0),
        Flight("IMU absurd 10 steps", "sensor", HOVER,
               sensors("{t_s: 3, duration_s: 0.05, sensor: gyro, kind: absurd}",
                       "{t_s: 3.5, duration_s: 0.05, sensor: accel, kind: absurd}"), imu, 3.0),
        Flight("baro NaN 1 s", "sensor", HOVER, sensors("{t_s: 3, duration_s: 1, sensor: baro, kind: nan}"),
               ("c.baro_invalid", "c.baro_rejected", "c.health_baro_lost", "c.baro_resets"), 3.0),
        Flight("mag dropout 2 s", "sensor", HOVER, sensors("{t_s: 3, duration_s: 2, sensor: mag, kind: dropout}"),
               ("c.health_mag_lost", "c.mag_used", "c.mag_rejected"), 3.0),
        Flight("flow dropout 2 s", "sensor", HOVER,
               sensors("{t_s: 3, duration_s: 2, sensor: flow, kind: dropout}"),
               ("c.health_flow_lost", "c.flow_used", "c.flow_invalid"), 3.0),
        Flight("IMU lost (gyro NaN 3 s), land", "failsafe", HOVER,
               [*sensors("{t_s: 3, duration_s: 3, sensor: gyro, kind: nan}"),
                "controller.failsafe.sensor_action=land"], imu, 3.0),
        Flight("IMU lost (gyro NaN 3 s), cut", "failsafe", HOVER,
               [*sensors("{t_s: 3, duration_s: 3, sensor: gyro, kind: nan}"),
                "controller.failsafe.sensor_action=cut"], imu, 3.0),
        Flight("sonar + baro lost, land", "failsafe", HOVER,
               sensors("{t_s: 3, duration_s: 10, sensor: sonar, kind: dropout}",
                       "{t_s: 3, duration_s: 10, sensor: baro, kind: nan}"),
               ("c.health_sonar_lost", "c.health_baro_lost", "c.coasted_steps"), 3.0),
    ]
    return fs


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def statustexts(tlog: Path) -> list[str]:
    try:
        mlog = mavutil.mavlink_connection(str(tlog))
    except OSError:
        return []
    out = []
    while (m := mlog.recv_match(type="STATUSTEXT")) is not None:
        out.append(m.text)
    return out


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        names = f.readline().strip().split(",")
    arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: arr[:, i] for i, n in enumerate(names)}


def fly(f: Flight, out: Path, hil_timeout_ms: float) -> dict:
    """One flight; the raw record (run dir, stats, telemetry summary), compared with the reference later."""
    cmd = [sys.executable, "-m", "gcs", "fly", "--json", "--lockstep", "--output-dir", str(out), "--scenario",
           f.scenario]
    if f.duration_s is not None:
        cmd += ["--duration", str(f.duration_s)]
    for o in (*(f"links.{n}_port={free_port()}" for n in ("hil", "gcs", "api")),
              f"run.hil_timeout_ms={hil_timeout_ms}", *f.sets):
        cmd += ["--set", o]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    wall = time.monotonic() - t0
    rec: dict = {"name": f.name, "group": f.group, "scenario": f.scenario, "fault": f.sets,
                 "exit_status": proc.returncode, "wall_s": round(wall, 2)}
    try:
        run = Path(json.loads(proc.stdout.strip().splitlines()[-1])["run_dir"])
    except (IndexError, KeyError, json.JSONDecodeError):
        runs = sorted(p for p in out.iterdir() if p.is_dir())
        if not runs:
            rec["error"] = proc.stderr.strip()[-500:]
            return rec
        run = runs[-1]
    rec["run_dir"] = str(run)
    outcome = json.loads((run / "outcome.json").read_text()) if (run / "outcome.json").exists() else {}
    rec["error"] = outcome.get("error") or (proc.stderr.strip()[-300:] if proc.returncode else None)
    rec["complete"] = outcome.get("complete")
    rec["ctrl"] = parse_stats((run / "controller.log").read_text()) if (run / "controller.log").exists() else {}
    rec["sim"] = parse_stats((run / "sitl.log").read_text()) if (run / "sitl.log").exists() else {}
    rec["sim_wall_s"] = rec["sim"].get("wall_s")
    rec["statustext"] = statustexts(run / "flight.tlog")
    if (run / "metrics.json").exists():
        m = json.loads((run / "metrics.json").read_text())["tracking"]["full"]
        rec["rmse_z_m"] = m["z"]["rmse"]
        rec["rmse_attitude_rad"] = m["attitude"]["rmse"]
    if (run / "telemetry.csv").exists():
        tel = read_csv(run / "telemetry.csv")
        t, st = tel["t_s"], tel["state"].astype(int)
        rec["final_state"] = FlightState(st[-1]).name
        failsafe = bool(np.any(st == FlightState.FAILSAFE))
        airborne = np.flatnonzero(st >= FlightState.TAKEOFF)
        disarmed_after = (np.flatnonzero((st == FlightState.DISARMED) & (np.arange(len(st)) > airborne[0]))
                          if len(airborne) else np.array([], int))
        rec["failsafe_state"] = failsafe
        rec["disarmed_at_s"] = round(float(t[disarmed_after[0]]), 3) if len(disarmed_after) else None
        on_ground = bool(tel["true_on_ground"][-1] == 1.0)
        if proc.returncode != 0:
            rec["outcome"] = "error"
        elif failsafe or len(disarmed_after):
            rec["outcome"] = "failed safe" if st[-1] == FlightState.DISARMED and on_ground else "failed"
        else:
            rec["outcome"] = "completed"
        after = t >= f.fault_t_s
        rec["min_vz_after_fault_m_s"] = round(float(np.min(tel["true_vz_m_s"][after])), 3)
        mission = after & (st == FlightState.MISSION)
        rec["max_abs_ez_after_fault_m"] = (round(float(np.max(np.abs(tel["true_z_m"][mission]
                                                                      - tel["ref_z_m"][mission]))), 4)
                                           if mission.any() else None)
        rec["_csv"] = (run / "telemetry.csv").read_bytes()
    else:
        rec["outcome"] = "error"
    return rec


def compare(rec: dict, ref: dict | None, f: Flight) -> dict:
    for k, ratio in (("rmse_z_m", "ratio_z"), ("rmse_attitude_rad", "ratio_attitude")):
        if ref and rec.get(k) is not None and ref.get(k):
            rec[ratio] = round(rec[k] / ref[k], 3)
    rec["identical_to_reference"] = (rec.get("_csv") == ref.get("_csv")) if ref and "_csv" in rec else None
    rec["counters"] = {c: (rec["ctrl"] if c.startswith("c.") else rec["sim"]).get(c[2:]) for c in f.counters}
    changed = {}
    if ref:
        for side, tag in (("ctrl", "c."), ("sim", "s.")):
            for k, v in rec.get(side, {}).items():
                if k.startswith(TIMING_KEYS):
                    continue
                r = ref.get(side, {}).get(k)
                if r != v:
                    changed[tag + k] = [r, v]
        seen = set(ref.get("statustext", []))
        rec["new_statustext"] = list(dict.fromkeys(x for x in rec.get("statustext", []) if x not in seen))
    rec["changed_counters"] = changed
    return rec


def fmt(x, nd=4) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.{nd}g}"
    return str(x)


def markdown(rows: list[dict]) -> str:
    head = ("flight", "scenario", "exit", "outcome", "final state", "RMSE z m (x ref)", "RMSE att rad (x ref)",
            "max abs e_z after m", "= ref", "counters", "new STATUSTEXT", "wall s (sim s)")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cnt = ", ".join(f"{k[2:]}={fmt(v)}" for k, v in r.get("counters", {}).items() if v not in (0, None))
        texts = "; ".join(r.get("new_statustext", []))
        if r.get("disarmed_at_s") is not None:
            texts = f"disarmed {r['disarmed_at_s']:.2f} s, min vz {r['min_vz_after_fault_m_s']:.2f} m/s; " + texts
        lines.append("| " + " | ".join([
            r["name"], r["scenario"], str(r["exit_status"]), r.get("outcome", "-"), r.get("final_state", "-"),
            f"{fmt(r.get('rmse_z_m'))} ({fmt(r.get('ratio_z'), 3)})",
            f"{fmt(r.get('rmse_attitude_rad'))} ({fmt(r.get('ratio_attitude'), 3)})",
            fmt(r.get("max_abs_ez_after_fault_m")),
            {True: "yes", False: "no", None: "-"}[r.get("identical_to_reference")],
            cnt or "-", texts.strip("; ") or "-",
            f"{fmt(r['wall_s'], 3)} ({fmt(r.get('sim_wall_s'), 3)})"]) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hil-scenario", default="paper-study", help="scenario of the HIL link rows (default "
                    "paper-study; hover-short for a quick run)")
    ap.add_argument("--hil-timeout-ms", type=float, default=5.0, help="run.hil_timeout_ms of every flight")
    ap.add_argument("--jobs", type=int, default=2, help="flights at a time (default 2)")
    ap.add_argument("--only", default="", help="comma separated words: only flights whose name contains one "
                    "(the reference flights always fly)")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table instead of the JSON")
    ap.add_argument("--json-out", type=Path, help="also write the JSON here")
    ap.add_argument("--keep", type=Path, help="keep the run directories under this folder")
    args = ap.parse_args()
    flights = campaign(args.hil_scenario)
    if args.only:
        words = [w.strip().lower() for w in args.only.split(",") if w.strip()]
        flights = [f for f in flights if f.group == "reference" or any(w in f.name.lower() for w in words)]
    base = args.keep or Path(tempfile.mkdtemp(prefix="fault-campaign-"))
    base.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()

    def one(i_f):
        i, f = i_f
        d = base / f"{i:02d}"
        d.mkdir(exist_ok=True)
        rec = fly(f, d, args.hil_timeout_ms)
        print(f"[{time.monotonic() - t0:6.1f} s] {f.name}: exit {rec['exit_status']}, {rec.get('outcome')}, "
              f"{rec['wall_s']} s", file=sys.stderr, flush=True)
        return rec

    try:
        with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
            recs = list(pool.map(one, enumerate(flights)))
    finally:
        if args.keep is None:
            shutil.rmtree(base, ignore_errors=True)
    refs = {r["scenario"]: r for r in recs if r["group"] == "reference"}
    rows = [compare(r, refs.get(r["scenario"]), f) for r, f in zip(recs, flights, strict=True)]
    if args.keep is None:
        for r in rows:
            r.pop("run_dir", None)
    for r in rows:
        for k in ("ctrl", "sim", "_csv"):
            r.pop(k, None)
    result = {
        "benchmark": "fault_campaign",
        "mode": "lockstep",
        "hil_scenario": args.hil_scenario,
        "sensor_scenario": HOVER,
        "hil_timeout_ms": args.hil_timeout_ms,
        "jobs": args.jobs,
        "cpus": os.cpu_count(),
        "total_wall_s": round(time.monotonic() - t0, 1),
        "flights": rows,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    text = json.dumps(result, indent=2, default=float)
    if args.json_out:
        args.json_out.write_text(text + "\n")
    print(markdown(rows) if args.markdown else text)
    bad = [r["name"] for r in rows if r["exit_status"] != 0]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
