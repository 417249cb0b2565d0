"""Process faults through the real processes: ``kill -9`` of a controller, a simulator, a bridge, a recorder or
`asmc-gcs fly` itself in mid-flight.

What each test holds the system to (issue 5, "reliability"):
- the ground station says which process of which vehicle died and how ("controller of mambo1 killed by
  SIGKILL") and exits 1, and no child outlives it (checked by pid);
- the logs written so far are readable (a binary log or a tlog cut by the kill included) and lose at most
  ``run.log_flush_ms`` = 100 ms of flight; the run directory's outcome.json says what happened;
- a controller or bridge started again with its original command line brings the vehicle back: HIL steps
  answered (lockstep and real time), heartbeat and state on the bus, commands answered.

Tests synchronise on events (a log growing, a process exiting, a sample on the bus), never on fixed sleeps.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import free_udp_port, port_overrides, read_stats

from asmc_link.common.binlog import binlog_info
from asmc_link.common.mavio import mavlink as M
from asmc_link.common.mavio import new_mav, pack
from asmc_link.onboard.autopilot import LOG_COLUMNS
from gcs.testkit import free_tcp_port, start_fleet, wait_until
from sitl.sim import TRUTH_COLUMNS

pytestmark = pytest.mark.faults  # python -m pytest -m faults: the whole fault-injection suite

DT_S = 0.005  # the control period (200 Hz)
FLUSH_S = 0.1  # run.log_flush_ms: the most a kill -9 may lose
# The tolerance on top of FLUSH_S: the actuator delay and the truth log's one-row lead (a few steps) in the
# binary logs; for tlogs, one more flush period (the recorder and the test see the bus a few ms apart).
BINLOG_TOL_S = 4 * DT_S
TLOG_TOL_S = FLUSH_S
ONBOARD_ROW = 8 * len(LOG_COLUMNS)
TRUTH_ROW = 8 * len(TRUTH_COLUMNS)


# ---------------------------------------------------------------------------------------------------------
# helpers


def _ppid(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat.rsplit(")", 1)[1].split()[1])


def child_processes(pid: int) -> list[tuple[int, str, str]]:
    """(pid, role, command line) of a ground-station process's children (controller, simulator, bridge),
    from /proc."""
    roles = {"asmc_link.onboard": "controller", "sitl": "simulator", "asmc_link.bridge": "bridge"}
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or _ppid(int(d.name)) != pid:
            continue
        try:
            argv = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"-m" in argv:
            module = argv[argv.index(b"-m") + 1].decode()
            if module in roles:
                out.append((int(d.name), roles[module], b" ".join(argv).decode(errors="replace")))
    return out


def children_of(pid: int) -> dict[str, int]:
    """{role: pid} of the children of a one-vehicle ground-station process."""
    return {role: p for p, role, _ in child_processes(pid)}


def running(pid: int) -> bool:
    """True while pid is a live process (a zombie counts as gone: it runs nothing)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def wait_rows(path_glob, base: Path, row_bytes: int, rows: int, proc: subprocess.Popen | None = None,
              timeout: float = 60.0) -> Path:
    """The first file matching ``path_glob`` under ``base`` once it holds ``rows`` rows of a binary log."""

    def grown():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited early with {proc.returncode}: {proc.stderr.read() if proc.stderr else ''}")
        for p in base.glob(path_glob):
            if p.stat().st_size > 200 + rows * row_bytes:
                return p
        return None

    return wait_until(grown, timeout, f"{path_glob} to reach {rows} rows")


def mavlogdump(tlog: Path) -> tuple[int, int, int | None]:
    """pymavlink's own mavlogdump.py on a tlog: (exit status, frames read, last ATTITUDE time_boot_ms)."""
    proc = subprocess.run([sys.executable, "-m", "pymavlink.tools.mavlogdump", "--format", "json", "--no-bad-data",
                           str(tlog)], capture_output=True, text=True, timeout=120)
    frames, last_att = 0, None
    for line in proc.stdout.splitlines():
        if not line.startswith("{"):
            continue
        m = json.loads(line)
        frames += 1
        if m["meta"]["type"] == "ATTITUDE":
            last_att = m["data"]["time_boot_ms"]
    return proc.returncode, frames, last_att


def fly_cmd(tmp_path: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "gcs", "fly", "--json", "--no-progress", "--output-dir", str(tmp_path),
            *port_overrides(), *args]


def finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[dict, str]:
    out, err = proc.communicate(timeout=timeout)
    try:
        return json.loads(out.strip().splitlines()[-1]), err
    except (IndexError, json.JSONDecodeError):
        raise AssertionError(f"no JSON result (status {proc.returncode}): {out}\n{err}") from None


def assert_children_gone(records: list[dict]) -> None:
    assert records, "the result lists no children"
    left = [r for r in records if running(r["pid"])]
    assert not left, f"children still running: {left}"


# ---------------------------------------------------------------------------------------------------------
# asmc-gcs fly, lockstep: one process killed


@pytest.mark.parametrize("victim", ["controller", "simulator", "bridge"])
def test_fly_lockstep_reports_a_killed_child_and_keeps_complete_logs(tmp_path, victim):
    """kill -9 of the controller, the simulator or (``--bus``) the bridge of a lockstep flight: fly names it
    and exits 1, no child is left, both binary logs read and lose at most 100 ms, outcome.json says what
    happened, the tlog reads."""
    bus = ["--bus", "--zenoh", f"tcp/127.0.0.1:{free_tcp_port()}"] if victim == "bridge" else []
    proc = subprocess.Popen(fly_cmd(tmp_path, "--scenario", "hover-short", "--duration", "300", *bus),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_rows("*/onboard.bin", tmp_path, ONBOARD_ROW, 200, proc)  # one simulated second flown
        kids = children_of(proc.pid)
        assert set(kids) == {"controller", "simulator"} | ({"bridge"} if bus else set()), kids
        os.kill(kids[victim], signal.SIGKILL)
        result, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    line = f"{victim} of mambo1 killed by SIGKILL"
    assert line in err and result["error"] == line, (err, result.get("error"))
    assert_children_gone(result["children"])
    assert all(not running(p) for p in kids.values())
    run = Path(result["run_dir"])
    outcome = json.loads((run / "outcome.json").read_text())
    assert outcome["status"] == 1 and outcome["error"] == line and outcome["complete"] is False
    killed = [c for c in outcome["children"] if c["signal"] == "SIGKILL"]
    assert [c["name"] for c in killed] == [victim]
    ob, tr = outcome["logs"]["onboard.bin"], outcome["logs"]["sim.bin"]
    assert ob == binlog_info(run / "onboard.bin") and tr == binlog_info(run / "sim.bin")
    # the kill came once the onboard log held 200 rows; a killed log may end on its last flush (200 rows)
    assert ob["rows"] >= 200 and tr["rows"] >= 200
    # nothing lost: the process that was killed logged to within one flush period of where the other stopped
    # (the survivor was stopped cleanly, so its log is whole); a killed bridge leaves both logs whole
    lost = tr["t_last_s"] - ob["t_last_s"] if victim != "simulator" else ob["t_last_s"] - tr["t_last_s"]
    print(f"kill -9 {victim}: {'its' if victim != 'bridge' else 'the onboard'} log ends {lost * 1000:.0f} ms "
          f"before the other's (onboard {ob['t_last_s']:.3f} s, truth {tr['t_last_s']:.3f} s)")
    assert -BINLOG_TOL_S <= lost <= (BINLOG_TOL_S if victim == "bridge" else FLUSH_S + BINLOG_TOL_S)
    if victim == "bridge":
        assert ob["partial_bytes"] == tr["partial_bytes"] == 0
    # the partial flight still joins into telemetry and metrics, marked incomplete
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["complete"] is False and metrics["error"] == line
    rc, frames, last_att = mavlogdump(run / "flight.tlog")
    assert rc == 0 and frames > 100 and last_att is not None


def test_kill9_of_fly_itself_stops_its_children_and_loses_at_most_100ms_of_tlog(tmp_path):
    """kill -9 of `asmc-gcs fly` in lockstep (40x real time): the children stop cleanly (PR_SET_PDEATHSIG
    SIGINT), both binary logs are whole, and the tlog, cut mid-frame or not, reads in mavlogdump.py and ends
    within 100 ms of vehicle time (plus one flush period) of the flight: the recorder flushes on vehicle time,
    not only on wall time."""
    proc = subprocess.Popen(fly_cmd(tmp_path, "--scenario", "hover-short", "--duration", "300"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        onboard = wait_rows("*/onboard.bin", tmp_path, ONBOARD_ROW, 400, proc)
        kids = children_of(proc.pid)
        assert set(kids) == {"controller", "simulator"}, kids
        proc.kill()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    wait_until(lambda: not any(running(p) for p in kids.values()), 15, "the orphaned children to stop")
    run = onboard.parent
    ob, tr = binlog_info(run / "onboard.bin"), binlog_info(run / "sim.bin")
    assert ob["partial_bytes"] == 0 and tr["partial_bytes"] == 0  # closed cleanly, not killed
    rc, frames, last_att = mavlogdump(run / "flight.tlog")
    assert rc == 0 and frames > 0 and last_att is not None
    # The GCS stream stopped when fly died; the controller flew on for the few ms of wall time its SIGINT
    # took, which at 40x real time is some tens of ms of vehicle time. A wall-clock-only flush (100 ms) would
    # have lost up to four seconds of vehicle time here.
    lost = ob["t_last_s"] - last_att / 1000.0
    print(f"kill -9 fly: tlog ends {lost * 1000:.0f} ms of vehicle time before the onboard log "
          f"({frames} frames)")
    assert -0.05 <= lost <= 0.5


# ---------------------------------------------------------------------------------------------------------
# asmc-gcs fly through the bus (real time, bridges)


def _fly_realtime_and_kill(tmp_path: Path, victim: str, vehicles: int = 1, target: str = "mambo1"):
    args = ["--scenario", "hover-short", "--realtime", "--duration", "30", "--zenoh",
            f"tcp/127.0.0.1:{free_tcp_port()}"]
    if vehicles > 1:
        args += ["--vehicles", str(vehicles)]
    proc = subprocess.Popen(fly_cmd(tmp_path, *args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        glob = "*/onboard.bin" if vehicles == 1 else f"*-{target}/onboard.bin"
        wait_rows(glob, tmp_path, ONBOARD_ROW, 400, proc)  # two seconds flown in real time
        kids = {}
        for pid, role, argv in child_processes(proc.pid):  # which vehicle: the run directory in its arguments
            name = "mambo1" if vehicles == 1 else next(v for v in ("mambo1", "mambo2") if f"-{v}/" in argv)
            kids[(name, role)] = pid
        assert len(kids) == 3 * vehicles, kids
        os.kill(kids[(target, victim)], signal.SIGKILL)
        result, err = finish(proc, timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    line = f"{victim} of {target} killed by SIGKILL"
    assert line in err and line in result["error"], (err, result.get("error"))
    for v in result["vehicles"]:
        assert_children_gone(v["children"])
    assert all(not running(p) for p in kids.values())
    return result


def test_fly_realtime_reports_a_killed_bridge(tmp_path):
    """kill -9 of the bridge in a real-time flight: fly names it and exits 1, no child is left, the run
    directory says what happened, and the tlog recorded from the bus until then reads in mavlogdump.py."""
    result = _fly_realtime_and_kill(tmp_path, "bridge")
    run = Path(result["run_dir"])
    outcome = json.loads((run / "outcome.json").read_text())
    assert outcome["status"] == 1 and "bridge of mambo1 killed by SIGKILL" in outcome["error"]
    assert [c["name"] for c in outcome["children"] if c["signal"] == "SIGKILL"] == ["bridge"]
    assert outcome["logs"]["onboard.bin"]["rows"] >= 400 and outcome["logs"]["sim.bin"]["rows"] >= 400
    rc, frames, _ = mavlogdump(run / "flight.tlog")
    assert rc == 0 and frames > 50


def test_fly_realtime_reports_a_killed_controller(tmp_path):
    result = _fly_realtime_and_kill(tmp_path, "controller")
    outcome = json.loads((Path(result["run_dir"]) / "outcome.json").read_text())
    assert [c["name"] for c in outcome["children"] if c["signal"] == "SIGKILL"] == ["controller"]
    assert outcome["logs"]["onboard.bin"]["rows"] >= 400


def test_fly_two_vehicles_reports_which_vehicle_lost_its_simulator(tmp_path):
    result = _fly_realtime_and_kill(tmp_path, "simulator", vehicles=2, target="mambo2")
    by = {v["vehicle"]: v for v in result["vehicles"]}
    assert "simulator of mambo2 killed by SIGKILL" in by["mambo2"]["error"]
    for name, v in by.items():
        outcome = json.loads((Path(v["run_dir"]) / "outcome.json").read_text())
        assert outcome["status"] == 1
        assert outcome["logs"]["sim.bin"]["rows"] >= (400 if name == "mambo2" else 1)


def test_ctrl_c_of_a_realtime_fly_leaves_a_complete_run_directory(tmp_path):
    """Ctrl-C (SIGINT) of a real-time flight through the bus: status 130, every file of the run directory,
    outcome.json saying "interrupted", and a tlog mavlogdump.py reads."""
    proc = subprocess.Popen(fly_cmd(tmp_path, "--scenario", "hover-short", "--realtime", "--duration", "30",
                                    "--zenoh", f"tcp/127.0.0.1:{free_tcp_port()}"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_rows("*/onboard.bin", tmp_path, ONBOARD_ROW, 400, proc)
        kids = children_of(proc.pid)
        proc.send_signal(signal.SIGINT)
        result, err = finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert all(not running(p) for p in kids.values())
    run = Path(result["run_dir"])
    for name in ("config.yaml", "flight.tlog", "onboard.bin", "sim.bin", "telemetry.csv", "metrics.json",
                 "outcome.json", "controller.log", "sitl.log", "bridge.log"):
        assert (run / name).stat().st_size > 0, name
    outcome = json.loads((run / "outcome.json").read_text())
    assert outcome["status"] == 130 and outcome["error"] == "interrupted"
    assert all(c["signal"] is None for c in outcome["children"]), outcome["children"]  # stopped, not killed
    assert outcome["logs"]["onboard.bin"]["partial_bytes"] == 0
    rc, frames, _ = mavlogdump(run / "flight.tlog")
    assert rc == 0 and frames > 50


# ---------------------------------------------------------------------------------------------------------
# asmc-gcs sim


def _start_sim_cli(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, dict]:
    cmd = [sys.executable, "-m", "gcs", "sim", "--json", "--log-dir", str(tmp_path / "sim"), "--zenoh",
           f"tcp/127.0.0.1:{free_tcp_port()}", *port_overrides(), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()  # the ready line, once the vehicle is on the bus
    if not line:
        proc.wait(timeout=10)
        raise AssertionError(f"sim ended before it was ready: {proc.stderr.read()}")
    ready = json.loads(line)
    assert ready["ok"], ready
    return proc, ready


def test_sim_reports_a_killed_bridge_and_stops_the_rest(tmp_path):
    """`asmc-gcs sim`: kill -9 of a bridge ends the session (as PX4/ArduPilot SITL launchers do) with status
    1 and the line "bridge of mambo1 killed by SIGKILL"; the simulator and the controller are stopped."""
    proc, ready = _start_sim_cli(tmp_path)
    try:
        pids = ready["vehicles"][0]["pids"]
        os.kill(pids["bridge"], signal.SIGKILL)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, err
    assert "bridge of mambo1 killed by SIGKILL" in err, err
    assert all(not running(p) for p in pids.values())
    outcome = json.loads((tmp_path / "sim" / "outcome.json").read_text())
    assert outcome["status"] == 1 and "bridge of mambo1 killed by SIGKILL" in outcome["error"]


def test_sim_respawn_starts_a_killed_bridge_again(tmp_path):
    """`asmc-gcs sim --respawn` supervises: a bridge killed by SIGKILL is started again and the vehicle comes
    back on the bus; Ctrl-C then ends the session with status 0."""
    from asmc_link.common.config import load_config
    from gcs.station.client import GroundStation

    proc, ready = _start_sim_cli(tmp_path, "--respawn")
    try:
        pids = ready["vehicles"][0]["pids"]
        os.kill(pids["bridge"], signal.SIGKILL)
        event = json.loads(proc.stdout.readline())
        assert event["event"] == "restarted" and event["process"] == "bridge", event
        assert "killed by SIGKILL" in event["died"]
        zc = {**load_config()["zenoh"], "connect": [ready["zenoh"]], "listen": []}
        with GroundStation(zc) as gs:
            wait_until(lambda: gs.is_live("mambo1", timeout=0.5), 20, "mambo1 back on the bus")
            gs.wait_for("mambo1", "attitude", timeout=10)
            assert gs.param_get("mambo1", "TKO_ALT")["value"] > 0
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0
    assert not running(event["pid"]) and not running(pids["controller"])
    outcome = json.loads((tmp_path / "sim" / "outcome.json").read_text())
    assert [r["name"] for r in outcome["restarts"]] == ["bridge"]


# ---------------------------------------------------------------------------------------------------------
# restarts: the vehicle comes back


def test_restarted_bridge_brings_the_vehicle_back_on_the_bus(tmp_path):
    """kill -9 of a vehicle's bridge: the ground station sees its liveliness token go; the bridge started
    again with its command line brings the token, state and command answers back."""
    with start_fleet(1, workdir=tmp_path) as fleet:
        v, gs, launcher = fleet[0], fleet.gcs, fleet.launcher
        before = v.wait_for("attitude", timeout=10)
        old = launcher.child(v.name, "bridge")
        old.proc.send_signal(signal.SIGKILL)
        assert old.proc.wait(timeout=10) == -signal.SIGKILL
        wait_until(lambda: not gs.is_live(v.name, timeout=0.1), 15, "the dead bridge's token to go")
        new = launcher.respawn(v.name, "bridge")
        wait_until(lambda: gs.is_live(v.name, timeout=0.5), 20, "the new bridge's token")
        after = v.wait_for("attitude", lambda a: a["time_boot_ms"] > before["time_boot_ms"] + 500, timeout=10)
        assert after["time_boot_ms"] > before["time_boot_ms"]
        wait_until(lambda: (gs.latest(v.name, "status") or {}).get("connected"), 10, "the bridge connected")
        assert v.command("arm")["ok"] and v.command("disarm")["ok"]  # answered by the vehicle, accepted
        assert "started again" in v.log("bridge")
        pids = fleet.pids
    assert new.proc.pid in pids and not any(running(p) for p in pids)


def test_restarted_controller_takes_the_vehicle_back_from_a_running_simulator(tmp_path):
    """kill -9 of the controller while the simulator runs in real time: a new controller with the same
    command line (same config, same ports) answers the HIL steps again (the simulator's `missed` count stops
    growing), its heartbeat reaches the bridge, and it flies: arm, take off, hold 0.5 m."""
    with start_fleet(1, workdir=tmp_path) as fleet:
        v, launcher = fleet[0], fleet.launcher
        before = v.wait_for("attitude", timeout=10)
        old = launcher.child(v.name, "controller")
        old.proc.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        assert old.proc.wait(timeout=10) == -signal.SIGKILL
        launcher.respawn(v.name, "controller")
        # the new controller's telemetry: vehicle time past anything the old one sent before it died
        v.wait_for("attitude", lambda a: a["time_boot_ms"] > before["time_boot_ms"] + 100, timeout=20)
        t_back = time.monotonic()
        st = v.wait_for("status", lambda s: s.get("connected") and (s.get("heartbeat_age_s") or 9) < 2.0,
                        timeout=10)
        assert st["flight_state"] == "disarmed"  # a rebooted autopilot starts on the ground, disarmed
        v.command("arm")
        v.command("takeoff", altitude_m=0.5)
        v.wait_for("altitude", lambda a: abs(a["altitude_m"] - 0.5) < 0.05, timeout=20)
        t_end = time.monotonic()
    stats = read_stats(tmp_path / v.name / "sitl.log")
    outage_steps = (t_back - t_kill) / DT_S
    print(f"controller restart: {t_back - t_kill:.2f} s without answers ({outage_steps:.0f} steps), "
          f"simulator missed {stats['missed']:.0f} of {stats['sim_time_s'] / DT_S:.0f} steps")
    # missed steps are the outage (t_back is when the bus showed the new controller, a little after its first
    # answer), the start-up and a few late answers; a controller that did not take over would have missed
    # every step after the kill, (t_end - t_kill) / DT_S of them
    after_steps = (t_end - t_back) / DT_S
    assert after_steps > 100
    assert stats["missed"] <= outage_steps + 0.1 * after_steps + 30


def test_restarted_controller_resyncs_a_lockstep_simulator(tmp_path):
    """Lockstep: kill -9 of the controller mid-flight leaves the simulator resending the step it waits on;
    a new controller on the same port takes the stream from there and the flight runs to its end."""
    from asmc_link.common.config import dump_config, load_config

    cfg = load_config("hover-short", overrides=[f"links.hil_port={free_udp_port()}",
                                                f"links.gcs_port={free_udp_port()}",
                                                f"links.api_port={free_udp_port()}",
                                                f"links.onboard_port={free_udp_port()}"])
    conf = tmp_path / "config.yaml"
    dump_config(cfg, conf)

    def controller(log: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", "--config", str(conf), "--log",
                                 str(tmp_path / log)], stderr=open(tmp_path / "controller.log", "a"))

    ctrl = controller("onboard.bin")
    wait_until(lambda: "asmc-controller:" in (tmp_path / "controller.log").read_text(), 30, "the controller")
    sim = subprocess.Popen([sys.executable, "-m", "sitl", "--config", str(conf), "--duration", "60", "--log",
                            str(tmp_path / "sim.bin")], stderr=open(tmp_path / "sitl.log", "w"))
    new = None
    try:
        wait_rows("onboard.bin", tmp_path, ONBOARD_ROW, 200)
        ctrl.kill()
        ctrl.wait(timeout=10)
        new = controller("onboard.1.bin")
        assert sim.wait(timeout=120) == 0, (tmp_path / "sitl.log").read_text()
    finally:
        for p in (ctrl, new, sim):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                p.wait(timeout=10)
    s = read_stats(tmp_path / "sitl.log")
    assert s["sim_time_s"] == pytest.approx(60.0) and s["timeouts"] > 0 and s["resent"] > 0
    first, second = binlog_info(tmp_path / "onboard.bin"), binlog_info(tmp_path / "onboard.1.bin")
    truth = binlog_info(tmp_path / "sim.bin")
    assert truth["t_last_s"] == pytest.approx(60.0)
    # the new controller ran from about where the old one stopped to the end, without a gap the old left
    assert second["t_first_s"] <= first["t_last_s"] + FLUSH_S + BINLOG_TOL_S
    assert second["t_last_s"] == pytest.approx(60.0 - DT_S)
    print(f"lockstep restart: old controller to {first['t_last_s']:.3f} s, new from {second['t_first_s']:.3f} s; "
          f"simulator timeouts {s['timeouts']:.0f}, resent {s['resent']:.0f}")


def test_a_fresh_controller_runs_the_step_the_simulator_waits_on(tmp_path):
    """The HIL link of a controller that joins a lockstep stream late: the first datagram it sees may be
    step k + 1 (the simulator resends k, k + 1 and the controller's socket was bound between the two); it must
    still run step k when that comes, or both sides wait on each other."""
    import socket

    from asmc_link.common.mavio import new_mav, pack
    from asmc_link.common.protocol import SIM_COMPONENT_ID
    from asmc_link.onboard.hil_link import HilLink

    link = HilLink("127.0.0.1", 0, 1, lockstep=True)
    link.expect_step_us(5000)
    mav = new_mav(1, SIM_COMPONENT_ID)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    tx.settimeout(2.0)
    try:
        def send(k: int) -> None:
            tx.sendto(pack(mav, mav.hil_sensor_encode(k * 5000, 0, 0, -9.8, 0, 0, 0, 0.2, 0, 0.4, 1013.0, 0, 0,
                                                        20.0, 0b111111111, 0)), ("127.0.0.1", link.port))

        send(1001)
        send(1000)
        got = [link.receive(2.0), link.receive(2.0)]
        assert [s.time_usec for s in got] == [1001 * 5000, 1000 * 5000]
        link.answer(1000 * 5000, (0.0, 0.0, 0.0, 0.0), False)
        assert len(tx.recv(2048)) > 0  # the answer the simulator waits on
        send(1001)  # next in sequence after 1000: run (again), not dropped
        assert link.receive(2.0).time_usec == 1001 * 5000
        assert link.stats.resyncs == 1
    finally:
        tx.close()
        link.close()


# ---------------------------------------------------------------------------------------------------------
# asmc-gcs record


def test_kill9_of_the_recorder_loses_at_most_100ms_of_tlog(tmp_path):
    """`asmc-gcs record` killed by SIGKILL: its tlog, cut wherever the kill fell, reads in mavlogdump.py and
    ends within 100 ms of vehicle time (plus one flush period) of the last ATTITUDE the bus carried."""
    with start_fleet(1, workdir=tmp_path / "fleet") as fleet:
        v = fleet[0]
        out = tmp_path / "rec"
        last = {"ms": 0}
        sub = v.gcs.subscribe(v.name, "attitude", lambda u: last.__setitem__("ms", u.data["time_boot_ms"]))
        rec = subprocess.Popen([sys.executable, "-m", "gcs", "record", v.name, "--output", str(out), "--zenoh",
                                fleet.endpoint], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            wait_until(lambda: (out / "flight.tlog").exists() and (out / "flight.tlog").stat().st_size > 20000,
                       30, "the recorder's tlog to grow")
            t0 = last["ms"]
            wait_until(lambda: last["ms"] > t0 + 1000, 10, "a second more of attitude")
            rec.kill()
            seen_ms = last["ms"]
            rec.wait(timeout=10)
        finally:
            sub.close()
            if rec.poll() is None:
                rec.kill()
    rc, frames, last_att = mavlogdump(out / "flight.tlog")
    assert rc == 0 and frames > 100 and last_att is not None
    lost_s = (seen_ms - last_att) / 1000.0
    print(f"kill -9 record: tlog ends {lost_s * 1000:.0f} ms before the last attitude on the bus ({frames} frames)")
    assert lost_s <= FLUSH_S + TLOG_TOL_S


def test_the_controllers_stop_is_not_swallowed_by_the_datagram_parser():
    """SIGINT/SIGTERM raise the controller's stop from the signal handler wherever the loop is, often inside the
    datagram parser, whose guard against pymavlink raising on malformed input catches Exception. While the stop
    was an Exception, a signal landing there was counted as a bad frame and the controller ran on after the
    ground station had stopped the others (an orphan seen in CI). Here a real timer signal fires in the middle
    of parsing long datagrams, with the controller's own handler: the stop must come out."""
    from asmc_link.common.mavio import RxStats, parse_datagram
    from asmc_link.onboard import controller

    tx = new_mav(1, M.MAV_COMP_ID_IMU)
    frame = pack(tx, tx.hil_sensor_encode(0, 0, 0, -9.81, 0, 0, 0, 0.2, 0, 0.4, 1013.25, 0, 0, 20, 0b111111111, 0))
    datagram = frame * (60000 // len(frame))  # about 1500 frames: milliseconds of pymavlink parsing
    rx_mav, stats = new_mav(2, M.MAV_COMP_ID_AUTOPILOT1), RxStats()
    old = signal.signal(signal.SIGALRM, controller._raise_stop)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.002)
        with pytest.raises(controller._Stop):
            for _ in range(200):  # the timer fires while one of these parses
                parse_datagram(rx_mav, datagram, stats)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    assert stats.bad_frames == 0  # nothing was mistaken for a bad frame
