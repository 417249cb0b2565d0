"""HIL link datagram loss (``faults.hil.loss``, both directions) against flight quality and wall time. Prints JSON.

Run: python bench/bench_hil_faults.py            (the paper's 60 s study; about 6 minutes, real time dominates)
     python bench/bench_hil_faults.py --scenario hover-short --levels 0,0.05   (quick)

Per loss level, two flights of the same scenario and seed, simulator and controller as two processes on
loopback:

- lockstep (``asmc-gcs fly``): the link recovers by resending after ``run.hil_timeout_ms``, so the flight is the
  fault-free one bit for bit (``identical_to_fault_free``) and the cost is wall time (``wall_s``, the
  simulator's own loop time, and the resend counters);
- real time at speed 1 (controller + simulator started directly, then the same telemetry.csv / metrics.json as
  ``fly`` writes): a lost sensor datagram is a control step not run, a lost answer a step flown on the
  previous command, so the cost is tracking (RMSE of z and of the attitude, from the run's metrics.json).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from asmc_link.common.config import dump_config, load_config
from gcs.session.fly import write_results
from gcs.session.processes import parse_stats


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def read_stats(text: str) -> dict[str, float | int | str]:
    stats = parse_stats(text)
    if not stats:
        raise SystemExit(f"no stats line in:\n{text[-2000:]}")
    return stats


def summary(run_dir: Path) -> dict:
    m = json.loads((run_dir / "metrics.json").read_text())["tracking"]["full"]
    sim = read_stats((run_dir / "sitl.log").read_text())
    keys = ("wall_s", "resent", "timeouts", "stale", "missed", "fault_dropped_out", "fault_dropped_in",
            "actuator_stops", "late_steps")
    return {"rmse_z_m": m["z"]["rmse"], "rmse_attitude_rad": m["attitude"]["rmse"],
            **{k: sim[k] for k in keys if k in sim}}


def lockstep(scenario: str, overrides: list[str], out: Path) -> Path:
    ports = [f"links.{n}_port={free_port()}" for n in ("hil", "gcs", "api")]
    cmd = [sys.executable, "-m", "gcs", "fly", "--json", "--output-dir", str(out), "--scenario", scenario]
    for o in (*ports, *overrides):
        cmd += ["--set", o]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"lockstep flight failed: {proc.stderr.strip()[-2000:]}")
    return Path(json.loads(proc.stdout.strip().splitlines()[-1])["run_dir"])


def realtime(scenario: str, overrides: list[str], out: Path) -> Path:
    out.mkdir(parents=True)
    cfg = load_config(scenario, overrides=[*overrides, "run.mode=realtime", "run.speed=1.0",
                                           *(f"links.{n}_port={free_port()}" for n in ("hil", "gcs", "api"))])
    dump_config(cfg, out / "config.yaml")
    ctrl_log = out / "controller.log"
    ctrl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", "--config", str(out / "config.yaml"),
                             "--log", str(out / "onboard.bin")], stderr=open(ctrl_log, "w"))
    try:
        deadline = time.monotonic() + 60
        while "asmc-controller:" not in ctrl_log.read_text():  # listening
            if ctrl.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"controller did not start: {ctrl_log.read_text()[-2000:]}")
            time.sleep(0.05)
        with open(out / "sitl.log", "w") as log:
            rc = subprocess.run([sys.executable, "-m", "sitl", "--config", str(out / "config.yaml"),
                                 "--log", str(out / "sim.bin")], stderr=log).returncode
        if rc != 0:
            raise SystemExit(f"simulator failed: {(out / 'sitl.log').read_text()[-2000:]}")
    finally:
        ctrl.send_signal(signal.SIGTERM)
        ctrl.wait(timeout=30)
    result = {"status": 0}
    write_results(cfg, out, result)
    if result["status"] != 0:
        raise SystemExit(result.get("error"))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="paper-study")
    ap.add_argument("--levels", default="0,0.01,0.05,0.2", help="loss probabilities, comma separated")
    ap.add_argument("--hil-timeout-ms", type=float, default=5.0, help="lockstep resend timeout (default 5)")
    ap.add_argument("--no-realtime", action="store_true", help="lockstep only")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    levels = [float(x) for x in args.levels.split(",")]
    base = [*args.overrides, f"run.hil_timeout_ms={args.hil_timeout_ms}"]
    cfg = load_config(args.scenario, overrides=base)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        clean_csv = None
        for i, p in enumerate(levels):
            ov = [*base, f"faults.hil.loss={p}"]
            ls = lockstep(args.scenario, ov, tmp / f"ls{i}")
            csv = (ls / "telemetry.csv").read_bytes()
            if p == 0.0:
                clean_csv = csv
            row = {"loss": p, "lockstep": {**summary(ls),
                                           "identical_to_fault_free": None if clean_csv is None
                                           else csv == clean_csv}}
            if not args.no_realtime:
                row["realtime"] = summary(realtime(args.scenario, ov, tmp / f"rt{i}"))
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    print(json.dumps({
        "benchmark": "hil_faults",
        "scenario": args.scenario,
        "simulated_s": cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"],
        "seed": cfg["run"]["seed"],
        "faults_seed": cfg["faults"]["seed"],
        "hil_timeout_ms": args.hil_timeout_ms,
        "fault": "faults.hil.loss, each direction independently",
        "cpus": os.cpu_count(),
        "levels": rows,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
