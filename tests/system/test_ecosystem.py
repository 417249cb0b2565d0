"""The everyday ecosystem (issue #14): tlogs on the vehicle's clock, the CLI's small habits, sim's logs, MCAP
export and the live Foxglove server. Each test goes through the real processes where the feature crosses them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import fly

from asmc_link.common.mavio import mavlink, new_mav, pack
from gcs.station.record import RawTlogWriter
from gcs.station.recorder import TlogWriter, VehicleClock, vehicle_time_us


def tlog_span(tlog: Path) -> tuple[int, float, set[str]]:
    """pymavlink's mavlogdump.py (the script in the venv's bin) on a tlog: (exit status, seconds between the
    first and the last record's timestamp, message types)."""
    script = Path(sys.executable).with_name("mavlogdump.py")
    proc = subprocess.run([sys.executable, str(script), "--format", "json", "--no-bad-data", str(tlog)],
                          capture_output=True, text=True, timeout=120)
    stamps, types = [], set()
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            m = json.loads(line)
            stamps.append(m["meta"]["timestamp"])
            types.add(m["meta"]["type"])
    return proc.returncode, (max(stamps) - min(stamps)) if stamps else 0.0, types


# ---- 1. the tlog carries the vehicle's clock ---------------------------------------------------------------

def test_vehicle_clock_reads_the_frames_time_fields_and_stays_monotone():
    mav = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    att = pack(mav, mav.attitude_encode(1234, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # trailing zeros trimmed
    alt = pack(mav, mav.altitude_encode(5_000_001, 1.0, 1.0, 0.5, 0.5, 0.0, 0.0))
    hb = pack(mav, mav.heartbeat_encode(2, 0, 0, 0, 0))
    assert vehicle_time_us(att) == 1_234_000 and vehicle_time_us(alt) == 5_000_001 and vehicle_time_us(hb) is None
    c = VehicleClock(wall_start_s=1000.0)
    assert c.stamp_us(hb) == 1_000_000_000  # before any time: the session's wall start
    assert c.stamp_us(att) == 1_001_234_000
    assert c.stamp_us(hb) == 1_001_234_000  # no time of its own: the latest
    restarted = pack(mav, mav.attitude_encode(10, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert c.stamp_us(restarted) == 1_001_234_000  # the vehicle's clock went back: the log's does not
    later = pack(mav, mav.attitude_encode(1010, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert c.stamp_us(later) == 1_002_234_000


def test_both_tlog_writers_stamp_vehicle_time_when_asked(tmp_path):
    mav = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    parser = new_mav(255, 190)
    raw, parsed = RawTlogWriter(tmp_path / "raw.tlog", "vehicle"), TlogWriter(tmp_path / "parsed.tlog", "vehicle")
    for t_ms in range(0, 10_001, 20):  # 10 s of vehicle time written in milliseconds of wall time
        frame = pack(mav, mav.attitude_encode(t_ms, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
        raw.write_frame(frame, wall_us=int(time.time() * 1e6))
        parsed.write(parser.parse_char(frame))
    raw.close()
    parsed.close()
    for name in ("raw.tlog", "parsed.tlog"):
        status, span, _ = tlog_span(tmp_path / name)
        assert status == 0 and abs(span - 10.0) < 1e-3, (name, span)


def test_lockstep_tlog_spans_the_simulated_flight_and_realtime_clock_is_wall(tmp_path):
    """hover-short for 4 s in lockstep takes a fraction of a second of wall time; its tlog, read by
    mavlogdump.py, spans the 4 s flown (the controller streams from boot to the simulator's end), with the date
    of the session's start."""
    t0 = time.time()
    proc, result = fly(tmp_path, "--scenario", "hover-short", "--duration", "4", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    status, span, types = tlog_span(Path(result["run_dir"]) / "flight.tlog")
    assert status == 0 and "ATTITUDE" in types
    assert 3.5 < span < 4.5, span
    first = subprocess.run([sys.executable, str(Path(sys.executable).with_name("mavlogdump.py")), "--format",
                            "json", str(Path(result["run_dir"]) / "flight.tlog")], capture_output=True, text=True)
    stamp0 = json.loads(next(ln for ln in first.stdout.splitlines() if ln.startswith("{")))["meta"]["timestamp"]
    assert t0 - 1 < stamp0 < time.time()  # anchored at the session's wall start


# ---- 5. small habits of good CLIs ---------------------------------------------------------------------------

def gcs_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout)


def test_version_and_did_you_mean():
    from importlib.metadata import version

    out = gcs_cli("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"asmc-gcs {version('asmc-link')}"
    out = gcs_cli("flyy", "--scenario", "hover-short")
    assert out.returncode == 2 and out.stderr.strip() == "asmc-gcs: unknown command 'flyy': did you mean 'fly'?"
    out = gcs_cli("xyzzy")
    assert out.returncode == 2 and "unknown command 'xyzzy'" in out.stderr and "--help" in out.stderr
    assert gcs_cli("fly", "--help").returncode == 0  # a real command is untouched


def test_a_taken_zenoh_port_is_one_line_naming_the_port_and_the_flag():
    import socket

    from gcs.testkit import free_tcp_port

    port = free_tcp_port()
    holder = socket.socket()
    holder.bind(("127.0.0.1", port))
    holder.listen()
    try:
        ep = f"tcp/127.0.0.1:{port}"
        for args, flag in ((("sim", "--zenoh", ep), "--zenoh"),
                           (("vehicles", "--zenoh", ep, "--zenoh-listen"), "--zenoh"),
                           (("router", "--listen", ep), "--listen")):
            out = gcs_cli(*args)
            lines = out.stderr.strip().splitlines()
            assert out.returncode == 1 and len(lines) == 1, (args, out.stderr)
            assert ep in lines[0] and flag in lines[0] and "taken" in lines[0], lines[0]
            assert len(lines[0]) < 200 and ".rs:" not in lines[0], lines[0]
    finally:
        holder.close()


def test_speed_warning_only_when_the_machine_does_not_keep_up():
    from gcs.session.fly import speed_warning

    kept = {"achieved": 9.7, "sim_s": 9.7, "wall_s": 1.0, "sent": 1940, "missed": 3}
    assert speed_warning(10.0, {"mambo1": kept}) is None
    slow = {"achieved": 5.5, "sim_s": 18.4, "wall_s": 3.3, "sent": 3676, "missed": 3667}
    assert "kept up 5.5x" in speed_warning(100.0, {"mambo1": kept, "mambo2": slow})


def test_fly_realtime_at_100x_says_the_machine_cannot_keep_up(tmp_path):
    from gcs.testkit import free_tcp_port

    # 30 s: at any speed this machine reaches (under 60x) the run lasts the 0.5 s of wall time it is judged on
    proc, result = fly(tmp_path, "--realtime", "--speed", "100", "--scenario", "hover-short", "--duration", "30",
                       "--no-progress", "--zenoh", f"tcp/127.0.0.1:{free_tcp_port()}")
    warnings = [ln for ln in proc.stderr.splitlines() if "warning: asked for 100x real time" in ln]
    assert len(warnings) == 1 and "lower --speed" in warnings[0], proc.stderr
    assert result["speed_warning"] in warnings[0]


# ---- 2. sim keeps logs by default ---------------------------------------------------------------------------

def test_sim_leaves_a_readable_tlog_and_the_onboard_log_per_vehicle(tmp_path):
    """`asmc-gcs sim --vehicles 2`, stopped by SIGINT once both tlogs hold frames: each vehicle's directory has
    flight.tlog (mavlogdump reads its HEARTBEATs), onboard.bin and sim.bin."""
    import signal

    from test_cli import consecutive_udp_ports

    from asmc_link.common.binlog import binlog_info
    from gcs.testkit import free_tcp_port, free_udp_port, wait_until

    logs = tmp_path / "sim"
    cmd = [sys.executable, "-m", "gcs", "sim", "--vehicles", "2", "--json", "--log-dir", str(logs), "--zenoh",
           f"tcp/127.0.0.1:{free_tcp_port()}", "--set", f"links.hil_port={consecutive_udp_ports(2)}",
           "--set", f"links.api_port={consecutive_udp_ports(2)}", "--set", f"links.gcs_port={free_udp_port()}",
           "--set", f"links.onboard_port={consecutive_udp_ports(2)}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = json.loads(proc.stdout.readline() or "{}")
        assert ready.get("ok"), proc.stderr.read() if proc.poll() is not None else ready
        dirs = [Path(v["logs"]) for v in ready["vehicles"]]
        wait_until(lambda: all((d / "flight.tlog").stat().st_size > 2000 for d in dirs), 20, "tlog frames")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    for d in dirs:
        status, span, types = tlog_span(d / "flight.tlog")
        assert status == 0 and "HEARTBEAT" in types and "ATTITUDE" in types, (d, types)
        for name in ("onboard.bin", "sim.bin"):
            assert binlog_info(d / name)["rows"] > 0, (d, name)
        exported = gcs_cli("export", str(d), "--mcap", "--json")  # a sim vehicle's directory is a run too
        assert exported.returncode == 0 and json.loads(exported.stdout)["messages"]["/truth"] > 0, exported.stderr


# ---- 4. MCAP and Foxglove -----------------------------------------------------------------------------------

def test_export_mcap_reads_back_with_foxglove_schemas_and_every_row(tmp_path):
    from mcap.reader import make_reader

    from asmc_link.common.binlog import read_binlog

    proc, result = fly(tmp_path, "--scenario", "hover-short", "--duration", "4", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    run = Path(result["run_dir"])
    out = gcs_cli("export", str(run), "--mcap", "--json", timeout=120)
    assert out.returncode == 0, out.stderr
    exported = json.loads(out.stdout.strip().splitlines()[-1])
    rows_sim = len(read_binlog(run / "sim.bin")["t_s"])
    rows_ob = len(read_binlog(run / "onboard.bin")["t_s"])
    with open(exported["path"], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        got = {c.topic: (summary.schemas[c.schema_id].name, c.message_encoding,
                         summary.statistics.channel_message_counts[cid]) for cid, c in summary.channels.items()}
        f.seek(0)
        last: dict[str, dict] = {}
        times: list[int] = []
        for _schema, channel, message in make_reader(f).iter_messages(topics=["/truth", "/gains"]):
            last[channel.topic] = json.loads(message.data)
            times.append(message.log_time)
    assert got["/tf"] == ("foxglove.FrameTransform", "protobuf", rows_sim + 1)
    assert got["/truth/pose"] == ("foxglove.PoseInFrame", "protobuf", rows_sim)
    assert got["/truth"] == ("asmc.Truth", "json", rows_sim)
    for topic, name in (("/reference", "asmc.Reference"), ("/estimate", "asmc.Estimate"),
                        ("/commands", "asmc.Commands"), ("/gains", "asmc.Gains")):
        assert got[topic] == (name, "json", rows_ob), topic
    assert got["/events"][:2] == ("foxglove.Log", "protobuf") and got["/events"][2] >= 1
    assert got["/state"][2] >= 1  # a lockstep flight is in its mission from boot: changes only
    assert abs(last["/truth"]["z_m"] - 0.5) < 0.2 and "gain_z" in last["/gains"]
    assert 3.5 < (max(times) - min(times)) / 1e9 < 4.6  # the vehicle's clock: the 4 s flown
    assert exported["messages"]["/truth"] == rows_sim


def test_live_foxglove_server_streams_the_vehicles_state_to_a_websocket_client(tmp_path):
    """`asmc-gcs foxglove` on a fleet's bus; a client of the Foxglove WebSocket protocol (the `websockets`
    package) gets serverInfo and the advertised channels, subscribes to mambo1's attitude and receives it."""
    import signal
    import struct

    from websockets.sync.client import connect

    from gcs.testkit import free_tcp_port, start_fleet

    port = free_tcp_port()
    with start_fleet(1, workdir=tmp_path / "fleet") as fleet:
        server = subprocess.Popen([sys.executable, "-m", "gcs", "foxglove", "--port", str(port), "--json",
                                   "--zenoh", fleet.endpoint], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True)
        try:
            ready = json.loads(server.stdout.readline() or "{}")
            assert ready.get("event") == "serving" and ready["port"] == port, server.stderr.read()
            # foxglove-sdk 0.30 serves foxglove.sdk.v1, the successor of foxglove.websocket.v1 with the same
            # serverInfo / advertise / subscribe / messageData exchange; a client offering both gets it
            with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"],
                         open_timeout=10) as ws:
                assert ws.subprotocol in ("foxglove.websocket.v1", "foxglove.sdk.v1")
                info = json.loads(ws.recv(timeout=10))
                assert info["op"] == "serverInfo", info
                channels: dict[str, int] = {}
                end = time.monotonic() + 15
                while "/mambo1/attitude" not in channels and time.monotonic() < end:
                    msg = ws.recv(timeout=10)
                    if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                        channels.update({c["topic"]: c["id"] for c in json.loads(msg)["channels"]})
                assert "/mambo1/attitude" in channels and "/tf" in channels, channels
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": 7, "channelId": channels["/mambo1/attitude"]}]}))
                samples = []
                while len(samples) < 10 and time.monotonic() < end + 10:
                    msg = ws.recv(timeout=10)
                    if isinstance(msg, bytes) and msg[0] == 0x01:  # messageData
                        sub_id, _log_time = struct.unpack_from("<IQ", msg, 1)
                        assert sub_id == 7
                        samples.append(json.loads(msg[13:]))
            assert len(samples) == 10 and all("roll_rad" in s and "time_boot_ms" in s for s in samples), samples
            server.send_signal(signal.SIGINT)
            out, err = server.communicate(timeout=20)
            assert server.returncode == 0, err
            stats = json.loads(out.strip().splitlines()[-1])
            assert stats["messages"] > 50 and "/mambo1/status" in stats["topics"], stats
        finally:
            if server.poll() is None:
                server.kill()
                server.wait()


def test_watch_shows_the_setpoint_and_each_vehicles_liveliness(tmp_path):
    """`watch` shows the setpoint from the vehicle's own echo (POSITION_TARGET_LOCAL_NED / ATTITUDE_TARGET on the
    raw frames) and marks a vehicle whose bridge is gone LOST, from the liveliness tokens."""
    from gcs.testkit import start_fleet

    with start_fleet(1, workdir=tmp_path / "fleet") as fleet:
        v = fleet[0]
        v.command("arm")
        v.command("takeoff", altitude_m=0.5)
        v.wait_for("status", lambda s: s["flight_state"] == "flying", timeout=20)
        proc = subprocess.Popen([sys.executable, "-m", "gcs", "watch", "--all", "--json", "--duration", "30",
                                 "--rate", "5", "--zenoh", fleet.endpoint], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        try:
            seen: list = []
            phase = "start"
            assert proc.stdout is not None
            for line in proc.stdout:
                view = json.loads(line)["vehicles"].get("mambo1", {})
                seen.append((view.get("alive"), view.get("altitude_setpoint_m"), view.get("attitude_setpoint")))
                if phase == "start" and view.get("alive") is True:
                    v.command("setpoint", altitude_m=0.7, roll_rad=0.05)
                    phase = "setpoint"
                elif phase == "setpoint" and view.get("altitude_setpoint_m") == pytest.approx(0.7, abs=1e-3):
                    assert view["attitude_setpoint"]["roll_deg"] == pytest.approx(math.degrees(0.05), abs=0.01)
                    fleet.launcher.child("mambo1", "bridge").proc.kill()
                    phase = "killed"
                elif phase == "killed" and view.get("alive") is False:
                    phase = "lost"
                    break
            assert phase == "lost", seen[-5:]
        finally:
            proc.kill()
            proc.wait()
