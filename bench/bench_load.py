"""Missed control deadlines with and without a 1 kHz setpoint/parameter flood on the GCS link, side by side.
Prints JSON.

Per phase ("without_flood", then "with_flood"; ``--repeats`` alternates the pair): start one vehicle like the
pytest kit (gcs.testkit.start_fleet: simulator + controller + bridge, real time), bind the vehicle's GCS port
(the controller's GCS link sends there, which tells us the link's address), arm and take off to 0.5 m through
the bus, then hover ``--seconds``. With the flood, the hover window carries ``--rate`` datagrams per second to
the GCS link, in turn SET_POSITION_TARGET_LOCAL_NED (0.5 m), SET_ATTITUDE_TARGET (level), PARAM_REQUEST_READ
ASMC_Z_LAM and PARAM_SET TKO_ALT 0.5 (pymavlink frames; they keep the hover and change nothing), and the
answers (PARAM_VALUE at the GCS port) are counted.

After the fleet stops, the simulator's ``stats`` line gives ``sent`` and ``missed`` (steps integrated without a
fresh actuator answer, sitl/link.py SimLink.poll) and the controller's gives its tick time (``tick_mean_us``,
``tick_p99_us``, ``tick_max_us``, ``tick_over`` = iterations longer than the 5 ms period) and how often its
bounded GCS read was cut short (``gcs_poll_deferred``). The counts cover the whole run (start, takeoff, hover):
both phases fly the same procedure, so their difference is the flood's. ``missed_pct`` subtracts the
simulator's start-up burst as bench/bench_fleet.py does. The SYS_STATUS ``load`` seen during the window
(longest iteration per second over the period) is reported too. On a shared machine the absolute numbers move
with everything else running; compare the two phases of one run.

Run: python bench/bench_load.py [--seconds 15] [--rate 1000] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import threading
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from asmc_link.common.mavio import mavlink  # noqa: E402
from gcs.session.processes import parse_stats  # noqa: E402
from gcs.testkit import (  # noqa: E402
    FLOOD_READ_PARAM,
    FLOOD_SET_PARAM,
    GcsTap,
    send_paced,
    setpoint_param_flood,
    start_fleet,
)

M = mavlink
ALT = 0.5
RATE_HZ = 200.0
CLK_TCK = os.sysconf("SC_CLK_TCK")
READ_PARAM, SET_PARAM = FLOOD_READ_PARAM, FLOOD_SET_PARAM


def cpu_s(pid: int) -> float | None:
    """utime + stime of a process so far, seconds (/proc/<pid>/stat)."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    f = raw[raw.rindex(")") + 2:].split()
    return (int(f[11]) + int(f[12])) / CLK_TCK


def phase(flood: bool, seconds: float, rate_hz: float) -> dict:
    res: dict = {"flood_rate_hz": rate_hz if flood else 0.0, "window_s": seconds}
    with start_fleet(1) as fleet:
        v = fleet[0]
        loads: list[int] = []  # SYS_STATUS load (1/10 %) while the flood phase's window is open
        window = threading.Event()

        def on_message(m) -> None:
            if window.is_set() and m.get_type() == "SYS_STATUS":
                loads.append(m.load)

        port = GcsTap(v.gcs_port, v.sysid, on_message)
        try:
            v.command("arm")
            v.command("takeoff", altitude_m=ALT)
            v.wait_for("sim/truth", lambda s: abs(s["altitude_m"] - ALT) < 0.03, timeout=20, what="hovering")
            dst = port.wait_addr()
            alts: list[float] = []
            sub = v.gcs.subscribe(v.name, "sim/truth", lambda u: alts.append(u.data["altitude_m"]), latest=False)
            c0 = Counter(port.counts)
            kinds = {c.proc.pid: c.name.rsplit(" ", 1)[-1] for c in fleet.launcher.children}
            cpu0 = {pid: cpu_s(pid) for pid in kinds}
            me0 = time.process_time()
            window.set()
            t0 = time.monotonic()
            sent = 0
            if flood:
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    mix = setpoint_param_flood(v.sysid, ALT)
                    sent = int(rate_hz * seconds)
                    send_paced(s, dst, [mix[i % len(mix)] for i in range(sent)], rate_hz)
                finally:
                    s.close()
            else:
                while time.monotonic() - t0 < seconds:
                    fleet.check_alive()
                    time.sleep(0.2)
            wall = time.monotonic() - t0
            res["window_wall_s"] = round(wall, 2)
            cpu = {kinds[pid]: (cpu_s(pid) or 0.0) - (c or 0.0) for pid, c in cpu0.items()}
            cpu["bench (flooder, GCS port, bus)"] = time.process_time() - me0
            res["cpu_cores"] = {k: round(v / wall, 3) for k, v in cpu.items()}
            with open("/proc/loadavg") as f:
                res["loadavg_1min"] = float(f.read().split()[0])
            window.clear()
            want = sent // 4
            end = time.monotonic() + 5.0
            def answered(name: str) -> int:
                return port.counts[("PARAM_VALUE", name)] - c0[("PARAM_VALUE", name)]

            while time.monotonic() < end and (answered(READ_PARAM) < want or answered(SET_PARAM) < want):
                time.sleep(0.05)
            sub.close()
            fleet.check_alive()
            res.update({
                "datagrams_sent": sent,
                "requests_unanswered": max(0, want - answered(READ_PARAM)) + max(0, want - answered(SET_PARAM)),
                "true_altitude_m": [round(min(alts), 4), round(max(alts), 4)] if alts else None,
                "sys_status_load_pct_max": max(loads) / 10.0 if loads else None,
                "sys_status_load_pct_median": sorted(loads)[len(loads) // 2] / 10.0 if loads else None,
            })
        finally:
            port.close()
    s = parse_stats(v.log("sitl"))
    c = parse_stats(v.log("controller"))
    startup = min(s.get("missed", 0), max(0, round((s.get("sim_time_s", 0.0) - s.get("wall_s", 0.0)) * RATE_HZ)))
    sent_steps = max(1, s.get("sent", 0))
    res.update({
        "sim_steps": s.get("sent"), "missed": s.get("missed"), "late_steps": s.get("late_steps"),
        "startup_steps": startup,
        "missed_pct": round(100.0 * (s.get("missed", 0) - startup) / sent_steps, 3),
        "missed_pct_raw": round(100.0 * s.get("missed", 0) / sent_steps, 3),
        "controller": {k: c.get(k) for k in ("steps", "tick_mean_us", "tick_p99_us", "tick_max_us", "tick_over",
                                             "gcs_datagrams", "gcs_poll_deferred", "strangers")},
    })
    return res


def measure(seconds: float = 15.0, rate_hz: float = 1000.0, repeats: int = 1) -> dict:
    """Both phases (``repeats`` times, alternating); the last pair's numbers plus every run."""
    runs = []
    for _ in range(repeats):
        runs.append({"without_flood": phase(False, seconds, rate_hz), "with_flood": phase(True, seconds, rate_hz)})
    out = {"benchmark": "bench_load", "control_rate_hz": RATE_HZ, "seconds": seconds, "rate_hz": rate_hz,
           "date": time.strftime("%Y-%m-%d %H:%M"), **runs[-1]}
    if repeats > 1:
        out["runs"] = runs
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="hover window per phase (default 15)")
    ap.add_argument("--rate", type=float, default=1000.0, help="flood datagrams per second (default 1000)")
    ap.add_argument("--repeats", type=int, default=1, help="pairs of phases, alternating (default 1)")
    args = ap.parse_args()
    print(json.dumps(measure(args.seconds, args.rate, args.repeats), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
