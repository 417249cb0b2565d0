"""The ground-station CLI against real vehicles: `python -m gcs ...` subprocesses talking Zenoh to real bridges,
controllers and simulators (gcs.testkit: real time, free loopback ports, a private Zenoh endpoint). Tests
synchronise on telemetry with timeouts, never on bare sleeps."""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from pymavlink import mavutil

from gcs.testkit import free_tcp_port, free_udp_port, start_fleet, wait_until

ROOT = Path(__file__).resolve().parents[2]
ALT_TOL_M = 0.06


def last_json(proc: subprocess.CompletedProcess) -> dict:
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip().startswith("{")]
    assert lines, f"no JSON on stdout (rc {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(lines[-1])


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    return lines[0]


def consecutive_udp_ports(k: int) -> int:
    """p such that UDP p .. p+k-1 are all free on loopback."""
    for _ in range(100):
        p = free_udp_port()
        socks = []
        try:
            for j in range(1, k):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p + j))
            return p
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no run of free UDP ports")


def holds(v, topic: str, pred, seconds: float, what: str) -> None:
    """Every sample of ``topic`` for ``seconds`` satisfies ``pred`` (and some came)."""


    q: queue.SimpleQueue = queue.SimpleQueue()
    with v.gcs.subscribe(v.name, topic, q, latest=False):
        end = time.monotonic() + seconds
        n = 0
        while time.monotonic() < end:
            try:
                u = q.get(timeout=max(0.01, end - time.monotonic()))
            except queue.Empty:
                continue
            n += 1
            assert pred(u.data), f"{v.name}: {what} broken by {u.data}"
    assert n > 0, f"{v.name}: no {topic} sample in {seconds} s"


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """mambo1 and mambo2 on one private bus, shared by the tests of this module that leave them as found
    (mambo2 is never flown: it is the control vehicle for independence)."""
    with start_fleet(2, workdir=tmp_path_factory.mktemp("pair")) as fleet:
        yield fleet


# ---- reading the bus ------------------------------------------------------------------------------------

def test_late_joiner_sees_every_vehicle_and_its_state_within_a_second(pair):
    proc = pair.cli("vehicles", "--json")
    assert proc.returncode == 0, proc.stderr
    out = last_json(proc)
    assert out["ok"] and out["elapsed_s"] < 1.0, out["elapsed_s"]
    vs = {v["name"]: v for v in out["vehicles"]}
    assert set(vs) == {"mambo1", "mambo2"}
    for k, name in enumerate(("mambo1", "mambo2")):
        v = vs[name]
        assert v["sysid"] == k + 1 and v["connected"] and v["link_health"] == "ok", v
        assert v["heartbeat_age_s"] < 1.5
        att = v["latest"]["attitude"]
        assert time.time() - att["pub_wall_s"] < 1.0 and "roll_rad" in att
        assert {"attitude", "altitude", "status", "control", "motors"} <= v["latest"].keys()
    table = pair.cli("vehicles")
    assert table.returncode == 0 and "mambo1" in table.stdout and "mambo2" in table.stdout


def test_simulator_ground_truth_is_on_the_bus_and_agrees_with_the_estimate(pair):
    from asmc_link.common import bus

    v = pair[1]
    q: queue.SimpleQueue = queue.SimpleQueue()
    sub = v.gcs.session.declare_subscriber(bus.truth_key(v.name), q.put)
    try:
        truth = [bus.decode(q.get(timeout=5.0).payload) for _ in range(20)]
    finally:
        sub.undeclare()
    dt = [b["time_usec"] - a["time_usec"] for a, b in zip(truth, truth[1:], strict=False)]
    assert set(dt) == {20_000}, dt  # 50 Hz of vehicle time, none lost
    assert all(t["on_ground"] and abs(t["altitude_m"]) < 1e-9 for t in truth)
    est = v.latest("altitude")
    assert abs(est["altitude_m"] - truth[-1]["altitude_m"]) < 0.05


def test_watch_once_json_shows_the_dashboard_data(pair):
    proc = pair[1].cli("watch", "--once", "--json")
    assert proc.returncode == 0, proc.stderr
    snap = last_json(proc)["vehicles"]["mambo2"]
    assert snap["flight_state"] == "disarmed" and snap["armed"] is False and snap["link_health"] == "ok"
    assert abs(snap["attitude"]["roll_deg"]) < 5 and snap["altitude"]["altitude_m"] is not None
    assert len(snap["motors"]["motors_norm"]) == 4 and set(snap["gains"]) == {"z", "phi", "theta", "psi"}
    assert 40 <= snap["topics"]["attitude"]["rate_hz"] <= 60, snap["topics"]["attitude"]
    assert snap["topics"]["attitude"]["age_s"] < 0.5 and snap["frame_rate_hz"] > 100
    assert 4.0 < snap["battery"]["voltage_v"] <= 4.2 and snap["battery"]["remaining_pct"] >= 95  # a full 1S cell
    live = pair.cli("watch", "--all", "--duration", "1", "--json", "--rate", "10")
    assert live.returncode == 0, live.stderr
    frames = [json.loads(ln) for ln in live.stdout.splitlines() if ln.startswith("{")]
    assert 8 <= len(frames) <= 12, len(frames)  # a steady 10 Hz for 1 s
    assert set(frames[-1]["vehicles"]) == {"mambo1", "mambo2"}


def test_record_writes_a_tlog_pymavlink_reads_without_gaps(pair, tmp_path):
    out = tmp_path / "rec"
    proc = pair[1].cli("record", "--output", str(out), "--duration", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    summary = last_json(proc)
    assert summary["frames"] > 300
    mlog = mavutil.mavlink_connection(str(out / "flight.tlog"))
    seqs, types = [], set()
    while (m := mlog.recv_match()) is not None:
        types.add(m.get_type())
        if m.get_type() != "BAD_DATA":
            seqs.append(m.get_seq())
            assert abs(m._timestamp - time.time()) < 60
    assert "BAD_DATA" not in types and {"HEARTBEAT", "ATTITUDE", "NAMED_VALUE_FLOAT"} <= types
    assert len(seqs) == summary["frames"]
    gaps = [(a, b) for a, b in zip(seqs, seqs[1:], strict=False) if (b - a) % 256 != 1]
    assert not gaps, f"{len(gaps)} sequence gaps, first {gaps[:5]}"
    header = (out / "attitude.csv").read_text().splitlines()[0].split(",")
    assert {"time_boot_ms", "roll_rad", "pub_wall_s", "recv_wall_s"} <= set(header)
    assert (out / "control.csv").exists() and "channels.z.gain" in (out / "control.csv").read_text().splitlines()[0]


def test_record_flushes_as_it_goes_and_closes_cleanly_on_sigint(pair, tmp_path):
    out = tmp_path / "rec"
    cmd = [sys.executable, "-m", "gcs", "record", "mambo2", "--output", str(out), "--zenoh", pair.endpoint, "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        tlog = out / "flight.tlog"
        size1 = wait_until(lambda: tlog.exists() and tlog.stat().st_size, 10, "the first flushed frames")
        wait_until(lambda: tlog.stat().st_size > size1, 1.0, "the tlog to grow (flushed every 100 ms)")
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout.strip().splitlines()[-1])
    assert summary["frames"] > 0 and tlog.stat().st_size == summary["bytes"]
    mlog = mavutil.mavlink_connection(str(tlog))
    n = 0
    while (m := mlog.recv_match()) is not None:
        assert m.get_type() != "BAD_DATA"
        n += 1
    assert n == summary["frames"]
    assert summary["csv"]["attitude"]["rows"] > 0
    rows = (out / "attitude.csv").read_text().splitlines()
    assert len(rows) == summary["csv"]["attitude"]["rows"] + 1  # header + every row, the last one whole


# ---- bad input: a definite answer and no change ---------------------------------------------------------

def test_takeoff_while_disarmed_is_denied_and_changes_nothing(pair):
    v = pair[1]
    proc = v.cli("takeoff", "0.5")
    assert proc.returncode == 1
    line = one_line_error(proc)
    assert "DENIED" in line and "disarmed" in line, line
    st = v.status()
    assert st["flight_state"] == "disarmed" and st["armed"] is False
    js = v.cli("takeoff", "0.5", "--json")
    err = last_json(js)
    assert js.returncode == 1 and err["ok"] is False and err["result_name"] == "DENIED" and "disarmed" in err["reason"]


def test_unknown_command_and_vehicle_and_ambiguity_exit_nonzero_with_the_reason(pair):
    v = pair[1]
    proc = v.cli("command", "fly_to_the_moon")
    assert proc.returncode == 2 and "unknown command 'fly_to_the_moon'" in one_line_error(proc)
    proc = pair.cli("arm", "--vehicle", "ghost")
    assert proc.returncode == 4 and "no vehicle 'ghost'" in one_line_error(proc)
    proc = pair.cli("arm")  # two vehicles live: which one?
    assert proc.returncode == 2 and "choose one with --vehicle" in one_line_error(proc)
    bad = subprocess.run([sys.executable, "-m", "gcs", "no-such-subcommand"], capture_output=True, text=True)
    assert bad.returncode == 2
    assert v.status()["armed"] is False and pair[0].status()["armed"] is False
    nobus = subprocess.run([sys.executable, "-m", "gcs", "vehicles", "--zenoh", f"tcp/127.0.0.1:{free_tcp_port()}"],
                           capture_output=True, text=True, timeout=30)
    assert nobus.returncode == 4 and "nothing on the Zenoh bus" in one_line_error(nobus)


# ---- a flight through the CLI ---------------------------------------------------------------------------

@pytest.mark.parametrize("mode", ["--lockstep", "--realtime"])
def test_fly_onto_a_bus_where_its_vehicle_already_flies_is_refused_before_it_starts(pair, tmp_path, mode):
    """A second session joining a bus that already has a mambo1 would put two repliers behind every request
    ("2 repliers disagree" mid-flight): refused in one line, exit non-zero, no run directory, and the
    vehicle already there unharmed."""
    proc = pair.cli("fly", mode, "--bus", "--duration", "1", "--output-dir", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode != 0
    line = [ln for ln in proc.stderr.splitlines() if ln.strip()][-1]
    assert "mambo1 already on the bus" in line and "--zenoh" in line, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert not list((tmp_path / "out").glob("*/sim.bin")), "a flight started"
    assert pair.vehicles[0].latest("heartbeat") is not None


def test_fly_mambo1_through_the_cli_while_mambo2_stays_put(pair):
    v, other = pair[0], pair[1]
    seen_other: list = []  # everything mambo2 says while mambo1 flies
    watch_other = other.gcs.subscribe(other.name, "*", seen_other.append, latest=False)
    assert v.cli("arm").returncode == 0
    v.wait_for("status", lambda s: s["armed"], timeout=3, what="armed")
    proc = v.cli("takeoff", "0.5", "--json")
    assert proc.returncode == 0, proc.stderr
    assert last_json(proc)["reply"]["result_name"] == "ACCEPTED"
    v.wait_for("altitude", lambda a: abs(a["altitude_m"] - 0.5) < 0.03, timeout=15, what="altitude 0.5 m")
    v.wait_for("status", lambda s: s["flight_state"] == "flying", timeout=5, what="flying")
    holds(v, "altitude", lambda a: abs(a["altitude_m"] - 0.5) < ALT_TOL_M, 1.0, "holding 0.5 m")

    # flight modes (issue 10): hold after the takeoff, as PX4 loiters; position flies on the flow's dead reckoning
    # (motion capture is off here); altitude is the paper's mode; ready is for the ground: refused with the
    # vehicle's reason, exit 1
    assert v.status()["flight_mode"] == "hold"
    proc = v.cli("mode", "position", "--wait", "--json")
    assert proc.returncode == 0, proc.stderr
    assert last_json(proc)["reply"]["result_name"] == "ACCEPTED" and v.status()["flight_mode"] == "position"
    proc = v.cli("mode", "altitude", "--wait", "--json")
    assert proc.returncode == 0, proc.stderr
    assert last_json(proc)["reply"]["result_name"] == "ACCEPTED"
    assert v.status()["flight_mode"] == "altitude" and v.status()["flight_state"] == "flying"
    proc = v.cli("mode", "ready")
    line = one_line_error(proc)
    assert proc.returncode == 1 and "DENIED" in line and "in flight" in line, line
    assert v.status()["flight_mode"] == "altitude"
    bad = v.cli("mode", "flying")
    assert bad.returncode == 2 and "invalid choice: 'flying'" in bad.stderr and "hold" in bad.stderr
    modes = {x["name"]: x["flight_mode"] for x in last_json(pair.cli("vehicles", "--json"))["vehicles"]}
    assert modes == {"mambo1": "altitude", "mambo2": "ready"}
    holds(v, "altitude", lambda a: abs(a["altitude_m"] - 0.5) < ALT_TOL_M, 0.5, "0.5 m in altitude mode")

    # the dashboard while flying: armed, adaptive gains and motors live
    snap = last_json(v.cli("watch", "--once", "--json"))["vehicles"]["mambo1"]
    assert snap["armed"] and snap["flight_state"] == "flying" and snap["flight_mode"] == "altitude"
    assert all(snap["gains"][c] is not None and snap["gains"][c] > 0 for c in ("z", "phi", "theta", "psi"))
    assert all(0.1 < m < 1.0 for m in snap["motors"]["motors_norm"])

    # above the geofence: denied with the reason, the vehicle keeps its altitude
    proc = v.cli("setpoint", "--alt", "10")
    assert proc.returncode == 1
    line = one_line_error(proc)
    assert "DENIED" in line and "geofence" in line, line
    holds(v, "altitude", lambda a: abs(a["altitude_m"] - 0.5) < ALT_TOL_M, 0.5, "0.5 m after a rejected setpoint")

    # a gain set in flight reads back
    p0 = v.param_get("ASMC_PSI_LAM")
    new = round(p0 * 1.25 + 0.1, 3)
    proc = v.cli("param", "set", "ASMC_PSI_LAM", str(new), "--json")
    assert proc.returncode == 0, proc.stderr
    assert last_json(proc)["value"] == pytest.approx(new, rel=1e-6)
    got = last_json(v.cli("param", "get", "ASMC_PSI_LAM", "--json"))
    assert got["value"] == pytest.approx(new, rel=1e-6)
    assert "ASMC_PSI_LAM" in v.cli("param", "list").stdout
    # with units, ranges and descriptions from the rule table, and enums decoded
    listed = {p["name"]: p for p in last_json(v.cli("param", "list", "--json"))["params"]}
    assert listed["ASMC_PSI_LAM"]["meta"]["units"] == "1/s" and listed["ASMC_PSI_LAM"]["meta"]["range"] == "[0.1, 50]"
    assert listed["FS_GCS_ACTION"]["meta"]["values"] == ["none", "land"]
    table = v.cli("param", "list", "--filter", "FS_GCS_ACTION").stdout
    assert "(land)" in table or "(none)" in table, table

    # a setpoint moves it
    proc = v.cli("setpoint", "--alt", "0.8")
    assert proc.returncode == 0, proc.stderr
    v.wait_for("altitude", lambda a: abs(a["altitude_m"] - 0.8) < 0.03, timeout=15, what="altitude 0.8 m")
    holds(v, "altitude", lambda a: abs(a["altitude_m"] - 0.8) < ALT_TOL_M, 0.5, "holding 0.8 m")

    # land: down and disarmed
    proc = v.cli("land", "--wait", "--wait-timeout", "20")
    assert proc.returncode == 0, proc.stderr
    st = v.wait_for("status", lambda s: s["armed"] is False and s["flight_state"] == "disarmed", timeout=5,
                    what="disarmed")
    assert st.get("landed_state") in (None, "ON_GROUND")
    assert v.latest("altitude")["altitude_m"] < 0.3
    v.gcs.param_set(v.name, "ASMC_PSI_LAM", p0)

    # all along, the other vehicle was never armed, its motors never turned and it stayed level
    watch_other.close()
    by_topic: dict[str, list] = {}
    for u in seen_other:
        by_topic.setdefault(u.topic, []).append(u.data)
    assert len(by_topic.get("status", [])) > 50 and len(by_topic.get("motors", [])) > 50, sorted(by_topic)
    assert all(s["armed"] is False and s["flight_state"] == "disarmed" for s in by_topic["status"])
    assert all(m == 0.0 for s in by_topic["motors"] for m in s["motors_norm"])
    assert all(abs(a["roll_rad"]) < 0.05 and abs(a["pitch_rad"]) < 0.05 for a in by_topic["attitude"])
    assert other.param_get("ASMC_PSI_LAM") != pytest.approx(new)


# ---- whole sessions -------------------------------------------------------------------------------------

def test_fly_two_vehicles_in_real_time_writes_two_run_dirs(tmp_path):
    hil, api, gcs = consecutive_udp_ports(2), consecutive_udp_ports(2), free_udp_port()
    onboard = consecutive_udp_ports(2)
    cmd = [sys.executable, "-m", "gcs", "fly", "--vehicles", "2", "--realtime", "--duration", "5", "--scenario",
           "hover-short", "--json", "--output-dir", str(tmp_path), "--zenoh", f"tcp/127.0.0.1:{free_tcp_port()}",
           "--set", f"links.hil_port={hil}", "--set", f"links.api_port={api}", "--set", f"links.gcs_port={gcs}",
           "--set", f"links.onboard_port={onboard}"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=90)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = last_json(proc)
    assert len(result["vehicles"]) == 2 and len(set(result["run_dirs"])) == 2
    for r, name in zip(result["vehicles"], ("mambo1", "mambo2"), strict=True):
        assert r["vehicle"] == name and r["status"] == 0 and r["ended_by"] == "duration"
        run = Path(r["run_dir"])
        for f in ("config.yaml", "flight.tlog", "telemetry.csv", "metrics.json"):
            assert (run / f).stat().st_size > 0, (run, f)
        m = json.loads((run / "metrics.json").read_text())
        assert 4.5 * 200 <= m["samples"] <= 5.5 * 200, m["samples"]  # the mission rows: 5 s at 200 Hz
        assert m["tracking"]["full"]["z"]["rmse"] < 0.3
        conf = yaml.safe_load((run / "config.yaml").read_text())
        assert conf["links"]["instance"] == int(name[-1]) - 1 and conf["run"]["autostart"] is False
        mlog = mavutil.mavlink_connection(str(run / "flight.tlog"))
        sysids = set()
        while (msg := mlog.recv_match(type="HEARTBEAT")) is not None:
            sysids.add(msg.get_srcSystem())
        assert sysids == {int(name[-1])}


def test_sim_serves_vehicles_and_stops_cleanly_on_sigint(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    logs = tmp_path / "simlogs"
    cmd = [sys.executable, "-m", "gcs", "sim", "--vehicles", "1", "--zenoh", endpoint, "--log-dir", str(logs),
           "--set", f"links.hil_port={free_udp_port()}", "--set", f"links.api_port={free_udp_port()}",
           "--set", f"links.onboard_port={free_udp_port()}",
           "--set", f"links.gcs_port={free_udp_port()}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        lines = []
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if line.startswith("ready:"):
                break
        text = "".join(lines)
        assert "ready:" in text, text + proc.stderr.read() if proc.poll() is not None else text
        assert "mambo1" in text and endpoint in text and "asmc/mambo1/**" in text
        vs = subprocess.run([sys.executable, "-m", "gcs", "vehicles", "--json", "--zenoh", endpoint],
                            capture_output=True, text=True, timeout=30)
        assert vs.returncode == 0, vs.stderr
        assert [v["name"] for v in last_json(vs)["vehicles"]] == ["mambo1"]
        def children():
            out = subprocess.run(["pgrep", "-f", str(logs)], capture_output=True, text=True).stdout.split()
            return [int(p) for p in out if int(p) != proc.pid]

        assert len(wait_until(children, 5, "sim's children")) == 3  # simulator, controller, bridge
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0, proc.stderr.read()
        assert children() == [], "a child outlived sim"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_testkit_fixture_and_teardown_leave_nothing(asmc_vehicle):
    v = asmc_vehicle
    assert v.name == "mambo1" and v.sysid == 1
    assert v.status()["connected"]
    with pytest.raises(Exception, match="DENIED"):
        v.command("takeoff", altitude_m=0.5)
    with start_fleet(1) as fleet:
        pids = fleet.pids
        assert fleet[0].param_get("GF_ALT_MAX") == pytest.approx(3.0)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_goto_and_return_to_launch_through_the_cli_with_motion_capture(tmp_path):
    """`asmc-gcs goto` (the bridge's COMMAND_INT DO_REPOSITION) and `mode rtl` on a vehicle with motion capture:
    the point is reached and held in hold, the return lands at home; positions from the bus's truth topic."""
    with start_fleet(1, workdir=tmp_path, overrides=["sensors.mocap.enabled=true"]) as fleet:
        v = fleet[0]
        assert v.cli("arm").returncode == 0
        v.wait_for("status", lambda s: s["armed"], timeout=3, what="armed")
        assert v.cli("takeoff", "0.5", "--wait").returncode == 0
        proc = v.cli("goto", "--north", "0.8", "--east", "-0.4", "--alt", "0.7", "--wait", "--json")
        assert proc.returncode == 0, proc.stderr
        assert last_json(proc)["reply"]["command_name"] == "DO_REPOSITION"
        v.wait_for("sim/truth", lambda t: math.hypot(t["north_m"] - 0.8, t["east_m"] + 0.4) < 0.05
                   and abs(t["altitude_m"] - 0.7) < 0.05, timeout=10, what="truth at the point")
        assert v.status()["flight_mode"] == "hold"
        far = v.cli("goto", "--north", "30", "--east", "0")
        line = one_line_error(far)
        assert far.returncode == 1 and "DENIED" in line and "geofence" in line, line
        usage = v.cli("goto", "--north", "1")
        assert usage.returncode == 2 and "give --north and --east" in one_line_error(usage)
        proc = v.cli("mode", "rtl", "--wait")
        assert proc.returncode == 0, proc.stderr
        v.wait_for("status", lambda s: s["armed"] is False, timeout=30, what="disarmed after the return")
        v.wait_for("sim/truth", lambda t: math.hypot(t["north_m"], t["east_m"]) < 0.1 and t["altitude_m"] < 0.05,
                   timeout=3, what="truth: landed at home")
