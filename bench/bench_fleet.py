"""How many vehicles fly in real time at 200 Hz on this machine with under 1 % missed control deadlines, and
the CPU each one costs. Prints JSON.

For N = 1, 2, 4, 6, 8, 10, 12 (stopping once the miss rate passes 1 %): start N vehicles like the pytest kit
(gcs.testkit.start_fleet: simulator + controller + bridge each, real time, the GroundStation on a private
loopback endpoint), arm and take off every one to 0.5 m through the GroundStation, hover ``--seconds``
(default 15), stop the fleet and read each vehicle's ``stats`` lines (sitl.log: ``sent``, ``missed`` = steps
integrated without the controller's answer to their step within its budget of one control period after the
sensors left, sitl/link.py ``SimLink.poll``; ``late_steps`` = pacing overruns, ``sim_time_s``, ``wall_s``;
controller.log: ``steps``). ``ok`` (and so the answer) uses the whole run, start-up, arming and take-off
included; ``hover_missed_pct`` counts the hover window alone, from the counters each simulator puts in its
``sim/truth`` samples. CPU: utime + stime of every child from /proc/<pid>/stat over the hover window, divided by
the window's wall time and N (1.0 = one core). Bridges run at nice 5 (gcs/session/processes.py ``NICENESS``).

Startup correction: the simulator starts its real-time clock before it opens its Zenoh session for the ground
truth (sitl/sim.py ``run``: ``RealTimeClock`` is made before ``TruthPublisher``), so the first
``(sim_time_s - wall_s) * rate`` steps are overdue the moment the loop starts and are all counted late and
missed. ``missed_pct`` subtracts that burst (``startup_steps``); ``missed_pct_raw`` does not.

Run: python bench/bench_fleet.py [--seconds 15] [--ns 1,2,4,6,8,10,12]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.session.processes import parse_stats  # noqa: E402
from gcs.testkit import start_fleet  # noqa: E402

MISS_LIMIT_PCT = 1.0
TARGET_N = 16  # issue 15: sixteen vehicles in real time
RATE_HZ = 200.0
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_ticks(pid: int) -> int | None:
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = raw[raw.rindex(")") + 2:].split()  # after "pid (comm) "
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14, 15 of stat)


def sim_link(v) -> dict:
    """The simulator's HIL counters so far, from its latest ground-truth sample on the bus."""
    return v.wait_for("sim/truth", lambda d: d.get("link") is not None, timeout=5.0)["link"]


def trial(n: int, seconds: float) -> dict:
    res: dict = {"n": n}
    t_start = time.monotonic()
    with start_fleet(n, ready_timeout=30.0 + 5.0 * n) as fleet:
        res["start_s"] = round(time.monotonic() - t_start, 2)
        for v in fleet:
            v.command("arm")
            v.command("takeoff", altitude_m=0.5)
        hover_fail = []
        for v in fleet:
            try:
                v.wait_for("altitude", lambda a: abs(a["altitude_m"] - 0.5) < 0.1, timeout=20)
            except TimeoutError as e:
                hover_fail.append(f"{v.name}: {e}")
        kinds = {c.proc.pid: c.name for c in fleet.launcher.children}  # role: controller, bridge, simulator
        c0 = {pid: cpu_ticks(pid) for pid in kinds}
        link0 = {v.name: sim_link(v) for v in fleet}
        w0 = time.monotonic()
        end = w0 + seconds
        while time.monotonic() < end:
            fleet.check_alive()
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))
        c1 = {pid: cpu_ticks(pid) for pid in kinds}
        link1 = {v.name: sim_link(v) for v in fleet}
        window = time.monotonic() - w0
        alts = {}
        for v in fleet:
            a = v.latest("altitude")
            alts[v.name] = round(a["altitude_m"], 3) if a else None
        vehicles = list(fleet)
    # the fleet is stopped: every stats line is written
    by_kind: dict[str, float] = {}
    for pid, kind in kinds.items():
        if c0[pid] is not None and c1[pid] is not None:
            by_kind[kind] = by_kind.get(kind, 0.0) + (c1[pid] - c0[pid]) / CLK_TCK
    tot = dict(sent=0, missed=0, late_steps=0, startup_steps=0, controller_steps=0)
    per = []
    for v in vehicles:
        s = parse_stats(v.log("sitl"))
        c = parse_stats(v.log("controller"))
        startup = max(0, round((s.get("sim_time_s", 0.0) - s.get("wall_s", 0.0)) * RATE_HZ))
        startup = min(startup, s.get("missed", 0))
        tot["sent"] += s.get("sent", 0)
        tot["missed"] += s.get("missed", 0)
        tot["late_steps"] += s.get("late_steps", 0)
        tot["startup_steps"] += startup
        tot["controller_steps"] += c.get("steps", 0)
        per.append({"vehicle": v.name, "sent": s.get("sent"), "missed": s.get("missed"),
                    "late_steps": s.get("late_steps"), "startup_steps": startup, "controller_steps": c.get("steps"),
                    "altitude_m": alts.get(v.name)})
    hover_steps = sum(link1[k]["steps"] - link0[k]["steps"] for k in link0)
    hover_missed = sum(link1[k]["missed"] - link0[k]["missed"] for k in link0)
    hover_late = sum(link1[k]["late_steps"] - link0[k]["late_steps"] for k in link0)
    sent = max(1, tot["sent"])
    cpu_total = sum(by_kind.values())
    res.update({
        "hover_window_s": round(window, 2), **tot,
        "missed_pct": round(100.0 * (tot["missed"] - tot["startup_steps"]) / sent, 3),
        "missed_pct_raw": round(100.0 * tot["missed"] / sent, 3),
        "late_pct": round(100.0 * max(0, tot["late_steps"] - tot["startup_steps"]) / sent, 3),
        "hover_steps": hover_steps, "hover_missed": hover_missed,
        "hover_missed_pct": round(100.0 * hover_missed / max(1, hover_steps), 3),
        "hover_late_pct": round(100.0 * hover_late / max(1, hover_steps), 3),
        "cpu_per_vehicle_cores": round(cpu_total / window / n, 4),
        "cpu_per_vehicle_by_process": {k: round(t / window / n, 4) for k, t in sorted(by_kind.items())},
        "cpu_total_cores": round(cpu_total / window, 3),
        "hover_failures": hover_fail,
        "vehicles": per,
    })
    res["ok"] = bool(res["missed_pct"] < MISS_LIMIT_PCT and not hover_fail)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="hover window per N (default 15)")
    ap.add_argument("--ns", default="1,2,4,6,8,10,12")
    args = ap.parse_args(argv)
    trials = []
    best = 0
    for n in [int(x) for x in args.ns.split(",")]:
        try:
            r = trial(n, args.seconds)
        except BaseException as e:  # a fleet that cannot start or fly counts as a failure at this N
            if isinstance(e, KeyboardInterrupt):
                raise
            r = {"n": n, "ok": False, "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"}
        print(json.dumps({k: r.get(k) for k in ("n", "ok", "missed_pct", "missed_pct_raw", "hover_missed_pct",
                                                 "cpu_per_vehicle_cores", "error")}), file=sys.stderr, flush=True)
        trials.append(r)
        if not r["ok"]:
            break
        best = n
    print(json.dumps({"bench": "fleet", "cpus": os.cpu_count(), "rate_hz": RATE_HZ, "miss_limit_pct": MISS_LIMIT_PCT,
                      "hover_s": args.seconds, "max_vehicles_real_time": best, "target": TARGET_N,
                      "meets_target": best >= TARGET_N, "trials": trials}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
