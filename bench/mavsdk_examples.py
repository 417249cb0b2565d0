"""MAVSDK-Python's own example programs against ``asmc-gcs sim``, each unchanged, and what happened; prints JSON.

    python bench/mavsdk_examples.py --examples /tmp/mavsdk-examples --python /tmp/mavsdk3/bin/python

The examples hard-code PX4 SITL's API port (``udpin://0.0.0.0:14540`` or ``udp://:14540``), so the vehicle
must run on the default ports. On a shared machine those may be another session's: the runner therefore
re-runs itself in a private network namespace (``unshare -n``, its own 127.0.0.1) where the default ports are
free; ``--host-network`` skips that (then the ports must be free). For each example, a fresh ``asmc-gcs sim``
(``--scenario``, default ``px4-examples``: motion capture on, fence for 10-25 m) and the example run with
``--python`` (MAVSDK-Python 3.x, the asyncio ``System()`` API, with its bundled mavsdk_server). While the
example runs, the runner listens where QGroundControl would (the GCS port 14550) and follows the vehicle:
armed, in air, relative altitude, position.

Judged outcome (``outcome``):
- ``pass``: the example exited 0 within ``--timeout``, and an example that takes off was seen in the air;
  goto: it reached its target (within 1.5 m horizontally and vertically of 47.397606, 8.543060, home + 20 m),
  which ends it (it loops for ever by design); manual_control: it printed "-- Starting manual control" and the
  vehicle stayed armed and in the air for ``--manual-s`` seconds of the random stick inputs after it and went at
  least 0.3 m from where they took over (a vehicle ignoring them hovers in place), which ends it (it loops for
  ever by design).
- ``fail``: a non-zero exit (the last lines say why), or 0 without the flight it asks for.
- ``timeout``: still running at ``--timeout`` (killed).

Per example: exit code, outcome, seconds, what the vehicle did (``seen``), and the example's last lines.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ("takeoff_and_land", "telemetry_takeoff_and_land", "all_params", "mission", "goto",
            "offboard_position_ned", "offboard_velocity_ned", "offboard_attitude", "manual_control")
FLIES = {"takeoff_and_land", "telemetry_takeoff_and_land", "mission", "goto", "offboard_position_ned",
         "offboard_velocity_ned", "offboard_attitude", "manual_control"}
DEFAULT_PORTS = {"hil": 4560, "api": 14540, "gcs": 14550, "onboard": 14030}
ZENOH_PORT = 7447
GOTO_TARGET = (47.397606, 8.543060, 20.0)  # lat, lon, metres above home (goto.py)
GOTO_TOL_M = 1.5
EARTH_R_M = 6371000.0
INSIDE_ENV = "ASMC_EXAMPLES_NETNS"
MANUAL_MOVE_M = 0.3  # manual_control: how far the sticks must move the vehicle (ignoring them, it holds within ~3 cm)


def moved_m(a: dict[str, Any] | None, b: dict[str, Any]) -> float:
    """Distance between two snapshots' positions (horizontal and vertical together), 0 without positions."""
    if a is None or a["lat_deg"] is None or b["lat_deg"] is None:
        return 0.0
    dn = math.radians(b["lat_deg"] - a["lat_deg"]) * EARTH_R_M
    de = math.radians(b["lon_deg"] - a["lon_deg"]) * EARTH_R_M * math.cos(math.radians(a["lat_deg"]))
    return max(math.hypot(dn, de), abs(b["rel_alt_m"] - a["rel_alt_m"]))


class Watcher:
    """The vehicle as a ground station on the GCS port sees it: a pymavlink listener on its own thread."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        self.lock = threading.Lock()
        self.seen: dict[str, Any] = {"heartbeat": False, "armed": False, "ever_armed": False, "in_air": False,
                                     "ever_in_air": False, "max_rel_alt_m": None, "rel_alt_m": None,
                                     "lat_deg": None, "lon_deg": None, "home": None, "statustexts": []}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from pymavlink import mavutil

        mav = mavutil.mavlink
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            t = m.get_type()
            with self.lock:
                s = self.seen
                if t == "HEARTBEAT" and m.type != mav.MAV_TYPE_GCS:
                    s["heartbeat"] = True
                    s["armed"] = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                    s["ever_armed"] |= s["armed"]
                elif t == "EXTENDED_SYS_STATE":
                    s["in_air"] = m.landed_state in (mav.MAV_LANDED_STATE_IN_AIR, mav.MAV_LANDED_STATE_TAKEOFF,
                                                     mav.MAV_LANDED_STATE_LANDING)
                    s["ever_in_air"] |= s["in_air"]
                elif t == "GLOBAL_POSITION_INT":
                    rel = m.relative_alt / 1000.0
                    s["rel_alt_m"], s["lat_deg"], s["lon_deg"] = rel, m.lat / 1e7, m.lon / 1e7
                    s["max_rel_alt_m"] = rel if s["max_rel_alt_m"] is None else max(s["max_rel_alt_m"], rel)
                    if s["home"] is None:
                        s["home"] = (m.lat / 1e7, m.lon / 1e7)
                elif t == "STATUSTEXT":
                    s["statustexts"].append(m.text)

    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            return {**self.seen, "statustexts": list(self.seen["statustexts"][-8:])}

    def goto_error_m(self) -> float | None:
        """Distance (horizontal and vertical together) from goto.py's target, or None before a position."""
        s = self.snapshot()
        if s["lat_deg"] is None or s["rel_alt_m"] is None:
            return None
        lat, lon, up = GOTO_TARGET
        dn = math.radians(s["lat_deg"] - lat) * EARTH_R_M
        de = math.radians(s["lon_deg"] - lon) * EARTH_R_M * math.cos(math.radians(lat))
        return max(math.hypot(dn, de), abs(s["rel_alt_m"] - up))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.conn.close()


def start_sim(scenario: str, sets: list[str], log_dir: Path) -> subprocess.Popen:
    """`asmc-gcs sim` on the default ports; returns once it printed its endpoints (or raises with its error)."""
    cmd = [sys.executable, "-m", "gcs", "sim", "--scenario", scenario, "--json", "--log-dir", str(log_dir),
           "--zenoh", f"tcp/127.0.0.1:{ZENOH_PORT}"]
    for s in sets:
        cmd += ["--set", s]
    log_dir.mkdir(parents=True, exist_ok=True)
    err_path = log_dir / "sim.err"
    with err_path.open("w") as err_file:  # the child keeps its own descriptor
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=err_file, text=True,
                                start_new_session=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()  # the endpoints line, or the error
    try:
        ready = json.loads(line) if line.strip() else {"ok": False}
    except json.JSONDecodeError:
        ready = {"ok": False, "error": line.strip()}
    if not ready.get("ok"):
        stop_sim(proc)
        err = ready.get("error") or err_path.read_text(errors="replace").strip().splitlines()[-1:]
        raise RuntimeError(f"asmc-gcs sim did not start: {err}")
    return proc


def stop_sim(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


def stop_example(proc: subprocess.Popen) -> None:
    """Ctrl-C as a person ends the looping examples; then the group (mavsdk_server) if it lingers."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def first_error(lines: list[str]) -> str | None:
    """The exception line of the example's first traceback (MAVSDK's error and its origin), if any."""
    inside = False
    for line in lines:
        if line.startswith("Traceback (most recent call last)"):
            inside = True
        elif inside and line and not line.startswith(" "):
            return line
    return None


def judge(name: str, rc: int | None, judged: str | None, seen: dict[str, Any]) -> str:
    if judged is not None:
        return judged
    if rc is None:
        return "timeout"
    if rc != 0:
        return "fail"
    if name in FLIES and not seen["ever_in_air"]:
        return "fail"
    return "pass"


def run_one(name: str, path: Path, python: str, args: argparse.Namespace, log_root: Path) -> dict[str, Any]:
    sim = start_sim(args.scenario, args.set, log_root / name)
    watcher = Watcher(DEFAULT_PORTS["gcs"])
    out_path = log_root / f"{name}.out"
    t0 = time.monotonic()
    rc: int | None = None
    judged: str | None = None
    note = ""
    try:
        with out_path.open("w") as out:
            proc = subprocess.Popen([python, "-u", str(path)], cwd=path.parent, stdout=out, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            manual_since: float | None = None
            failed_at: float | None = None
            manual_from: dict[str, Any] | None = None
            manual_max = 0.0  # the farthest the vehicle went from manual_from under the sticks
            while True:
                try:
                    rc = proc.wait(timeout=0.2)
                    break
                except subprocess.TimeoutExpired:
                    pass
                now = time.monotonic()
                text = out_path.read_text(errors="replace")
                if "Traceback (most recent call last)" in text:  # MAVSDK-Python's threads keep a failed
                    if failed_at is None:  # example alive: give it a moment to exit, then end it
                        failed_at = now
                    elif now - failed_at > 3.0:
                        judged, note = "fail", "raised (see error) and did not exit"
                        stop_example(proc)
                        rc = proc.returncode
                        break
                if now - t0 > args.timeout:
                    stop_example(proc)
                    rc = None
                    break
                if name == "goto":
                    err = watcher.goto_error_m()
                    if err is not None and err < GOTO_TOL_M:
                        judged, note = "pass", f"reached the target within {err:.2f} m"
                        stop_example(proc)
                        rc = proc.returncode
                        break
                if name == "manual_control":
                    s = watcher.snapshot()
                    started = "-- Starting manual control" in text
                    if started and manual_since is None:
                        manual_since = now
                    if manual_since is not None and not (s["armed"] and s["in_air"]):
                        judged, note = "fail", "the vehicle came down (or disarmed) under manual control"
                        stop_example(proc)
                        rc = proc.returncode
                        break
                    if started and manual_from is None and s["lat_deg"] is not None:
                        manual_from = s
                    # the farthest from where the sticks took over (random sticks: where it ends is a random walk)
                    manual_max = max(manual_max, moved_m(manual_from, s))
                    if manual_since is not None and now - manual_since >= args.manual_s:
                        moved = manual_max
                        if moved >= MANUAL_MOVE_M:
                            judged = "pass"
                            note = (f"armed and in the air for {args.manual_s:g} s of manual inputs, moved "
                                    f"{moved:.1f} m under them")
                        else:
                            judged = "fail"
                            note = (f"in the air for {args.manual_s:g} s but moved only {moved:.2f} m under the "
                                    f"sticks (< {MANUAL_MOVE_M:g} m: MANUAL_CONTROL not flown)")
                        stop_example(proc)
                        rc = proc.returncode
                        break
    finally:
        seconds = time.monotonic() - t0
        seen = watcher.snapshot()
        watcher.close()
        stop_sim(sim)
    lines = out_path.read_text(errors="replace").splitlines()
    return {"exit_code": rc, "outcome": judge(name, rc, judged, seen), "note": note, "error": first_error(lines),
            "seconds": round(seconds, 1),
            "seen": {k: (round(v, 2) if isinstance(v, float) else v) for k, v in seen.items() if k != "home"},
            "last_lines": lines[-args.lines:], "output": str(out_path), "logs": str(log_root / name)}


def ports_free() -> list[str]:
    """Default ports another process holds (UDP, and Zenoh's TCP)."""
    taken = []
    for what, port in DEFAULT_PORTS.items():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                taken.append(f"{what} udp {port}")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", ZENOH_PORT))
        except OSError:
            taken.append(f"zenoh tcp {ZENOH_PORT}")
    return taken


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=Path, required=True, help="directory with MAVSDK-Python's examples/*.py")
    ap.add_argument("--python", required=True, help="a Python with mavsdk 3.x (the asyncio System() API)")
    ap.add_argument("--only", default=",".join(EXAMPLES), help="comma-separated example names (default: all nine)")
    ap.add_argument("--scenario", default="px4-examples", help="scenario for asmc-gcs sim (default px4-examples)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY.PATH=VALUE", help="passed to asmc-gcs sim")
    ap.add_argument("--timeout", type=float, default=360.0, help="seconds per example (default 360; mission: ~235)")
    ap.add_argument("--manual-s", type=float, default=20.0, help="manual_control: seconds in the air to pass")
    ap.add_argument("--lines", type=int, default=8, help="last lines of each example kept (default 8)")
    ap.add_argument("--log-dir", type=Path, default=None, help="keep outputs and sim logs here (default: a temp dir)")
    ap.add_argument("--host-network", action="store_true",
                    help="run on this host's 127.0.0.1 instead of a private network namespace")
    args = ap.parse_args()
    names = [n for n in args.only.split(",") if n]
    missing = [n for n in names if not (args.examples / f"{n}.py").is_file()]
    if missing:
        print(f"mavsdk_examples: no {', '.join(m + '.py' for m in missing)} in {args.examples}", file=sys.stderr)
        return 2
    if not Path(args.python).exists() and shutil.which(args.python) is None:
        print(f"mavsdk_examples: --python {args.python}: not found (expected a Python with mavsdk 3.x)",
              file=sys.stderr)
        return 2
    if not args.host_network and os.environ.get(INSIDE_ENV) != "1":
        unshare = shutil.which("unshare")
        probe = subprocess.run([unshare, "-n", "true"], capture_output=True) if unshare else None
        if unshare is not None and probe is not None and probe.returncode == 0:
            env = dict(os.environ, **{INSIDE_ENV: "1"})
            script = "ip link set lo up && exec \"$@\""
            return subprocess.run([unshare, "-n", "sh", "-c", script, "sh", sys.executable, *sys.argv],
                                  env=env).returncode
        print("mavsdk_examples: cannot make a network namespace (unshare -n needs root or user namespaces); "
              "using this host's ports", file=sys.stderr)
    taken = ports_free()
    if taken:
        print(f"mavsdk_examples: default ports taken: {', '.join(taken)} (the examples need 14540; stop the other "
              "session or run without --host-network as root)", file=sys.stderr)
        return 2
    log_root = args.log_dir or Path(tempfile.mkdtemp(prefix="mavsdk-examples-"))
    log_root.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    for name in names:
        try:
            results[name] = run_one(name, (args.examples / f"{name}.py").resolve(), args.python, args, log_root)
        except RuntimeError as e:
            results[name] = {"exit_code": None, "outcome": "fail", "note": str(e), "seconds": 0.0}
        print(f"mavsdk_examples: {name}: {results[name]['outcome']} ({results[name]['seconds']} s)",
              file=sys.stderr, flush=True)
    summary = {n: r["outcome"] for n, r in results.items()}
    print(json.dumps({"scenario": args.scenario, "sets": args.set, "logs": str(log_root), "summary": summary,
                      "examples": results}, indent=1))
    return 0 if all(v == "pass" for v in summary.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
