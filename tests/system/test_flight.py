"""Integration: the simulator and the controller as two real processes over MAVLink/UDP on loopback."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import fly, free_udp_port, port_overrides, read_csv, read_stats
from pymavlink import mavutil

from asmc_link.onboard.autopilot import LOG_COLUMNS


def test_short_flight_reaches_and_holds_half_a_metre(tmp_path, run_dir_of):
    proc, result = fly(tmp_path, "--scenario", "hover-short")
    assert proc.returncode == 0, proc.stderr
    run = run_dir_of(result)
    for name in ("config.yaml", "flight.tlog", "telemetry.csv", "metrics.json"):
        assert (run / name).stat().st_size > 0, name
    tel = read_csv(run / "telemetry.csv")
    t, z = tel["t_s"], tel["true_z_m"]
    after = t >= 5.0
    assert after.sum() > 400
    assert np.all(np.abs(z[after] - 0.5) < 0.05), f"max error after 5 s {np.max(np.abs(z[after] - 0.5)):.3f} m"
    assert np.all(z >= 0.0), "the vehicle went below the ground"
    # the controller flew on estimates, and they agree with the truth
    assert np.max(np.abs(tel["est_z_m"][after] - z[after])) < 0.05


def test_lockstep_is_deterministic(tmp_path, run_dir_of):
    runs = []
    for i in range(2):
        proc, result = fly(tmp_path / str(i), "--scenario", "hover-short", "--duration", "3", "--seed", "7")
        assert proc.returncode == 0, proc.stderr
        runs.append((run_dir_of(result) / "telemetry.csv").read_bytes())
    assert runs[0] == runs[1]
    proc, result = fly(tmp_path / "other", "--scenario", "hover-short", "--duration", "3", "--seed", "8")
    assert (run_dir_of(result) / "telemetry.csv").read_bytes() != runs[0], "the seed changes nothing"


def test_tlog_reads_back_with_pymavlink(tmp_path, run_dir_of):
    proc, result = fly(tmp_path, "--scenario", "hover-short", "--duration", "2")
    assert proc.returncode == 0, proc.stderr
    mlog = mavutil.mavlink_connection(str(run_dir_of(result) / "flight.tlog"))
    types = {}
    while (m := mlog.recv_match()) is not None:
        types[m.get_type()] = types.get(m.get_type(), 0) + 1
    assert types.get("HEARTBEAT", 0) >= 2
    assert types.get("ATTITUDE", 0) >= 90  # 50 Hz for 2 s of vehicle time
    assert "BAD_DATA" not in types


def test_realtime_takes_about_its_simulated_time(tmp_path):
    """The simulator in real time at speed factor 1 paces 3 s of simulated time over about 3 s of wall time."""
    ctrl_port = free_udp_port()
    ctrl, sim = _start_pair(tmp_path, ctrl_port, ctrl_port, 3.0, ["run.mode=realtime", "run.speed=1.0"])
    try:
        assert sim.wait(timeout=60) == 0, (tmp_path / "sitl.log").read_text()
    finally:
        ctrl.send_signal(signal.SIGTERM)
        ctrl.wait(timeout=10)
    stats = read_stats(tmp_path / "sitl.log")
    assert stats["sim_time_s"] == pytest.approx(3.0)
    assert 2.95 <= stats["wall_s"] <= 3.5, stats
    assert stats["answers"] > 0.95 * 600, stats  # the controller kept up


def test_paper_study_flies_inside_the_envelope(tmp_path, run_dir_of):
    proc, result = fly(tmp_path)  # the default scenario: the paper's 60 s study
    assert proc.returncode == 0, proc.stderr
    run = run_dir_of(result)
    tel = read_csv(run / "telemetry.csv")
    assert tel["t_s"][-1] >= 59.9
    assert np.all(tel["true_z_m"] >= 0.0)
    assert np.max(tel["true_z_m"]) < 2.0, "altitude diverged"
    for c in ("phi", "theta"):
        assert np.max(np.abs(tel[f"true_{c}_rad"])) < 1.2, f"{c} diverged"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["vehicle_profile"] == "paper"
    assert np.isfinite(metrics["tracking"]["full"]["z"]["rmse"])


class LossyRelay:
    """A UDP relay between simulator and controller that drops and duplicates datagrams on a fixed pattern."""

    def __init__(self, target_port: int, drop_every: int, dup_every: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.target = ("127.0.0.1", target_port)
        self.sim_addr = None
        self.n = 0
        self.dropped = self.duplicated = 0
        self.drop_every, self.dup_every = drop_every, dup_every
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._loop, daemon=True)
        self.thread.start()

    def _loop(self):
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(4096)
            except OSError:
                continue
            if addr != self.target:
                self.sim_addr = addr
                dest = self.target
            else:
                dest = self.sim_addr
            self.n += 1
            if self.n % self.drop_every == 0:
                self.dropped += 1
                continue
            self.sock.sendto(data, dest)
            if self.n % self.dup_every == 0:
                self.duplicated += 1
                self.sock.sendto(data, dest)

    def close(self):
        self._stop.set()
        self.thread.join()
        self.sock.close()


def _start_pair(tmp_path: Path, sim_hil_port: int, ctrl_hil_port: int, duration: float, overrides=()):
    """Controller and simulator started by hand, so a relay can sit between them."""
    from asmc_link.common.config import dump_config, load_config

    gcs, api = free_udp_port(), free_udp_port()
    cfg = load_config("hover-short", overrides=[f"links.gcs_port={gcs}", f"links.api_port={api}",
                                                f"links.onboard_port={free_udp_port()}",
                                                "run.hil_timeout_ms=20", *overrides])
    cfg_path = tmp_path / "config.yaml"
    dump_config(cfg, cfg_path)
    ctrl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", "--config", str(cfg_path),
                             "--set", f"links.hil_port={ctrl_hil_port}", "--log", str(tmp_path / "onboard.bin")],
                            stderr=open(tmp_path / "controller.log", "w"))
    deadline = time.monotonic() + 30
    while "asmc-controller:" not in (tmp_path / "controller.log").read_text():  # listening
        assert ctrl.poll() is None and time.monotonic() < deadline, (tmp_path / "controller.log").read_text()
        time.sleep(0.02)
    sim = subprocess.Popen([sys.executable, "-m", "sitl", "--config", str(cfg_path), "--duration", str(duration),
                            "--set", f"links.hil_port={sim_hil_port}", "--log", str(tmp_path / "sim.bin")],
                           stderr=open(tmp_path / "sitl.log", "w"))
    return ctrl, sim


def _fly_pair(tmp_path: Path, relay_args=None):
    tmp_path.mkdir(parents=True, exist_ok=True)
    ctrl_port = free_udp_port()
    relay = LossyRelay(ctrl_port, *relay_args) if relay_args else None
    ctrl, sim = _start_pair(tmp_path, relay.port if relay else ctrl_port, ctrl_port, 2.0)
    try:
        assert sim.wait(timeout=120) == 0, (tmp_path / "sitl.log").read_text()
    finally:
        ctrl.send_signal(signal.SIGTERM)
        ctrl.wait(timeout=10)
        if relay:
            relay.close()
    from gcs.analysis.telemetry import join_logs

    return join_logs(tmp_path / "onboard.bin", tmp_path / "sim.bin"), relay


def test_lost_and_duplicated_datagrams_are_resent_counted_and_change_nothing(tmp_path):
    clean, _ = _fly_pair(tmp_path / "clean")
    lossy, relay = _fly_pair(tmp_path / "lossy", relay_args=(37, 53))
    assert relay.dropped > 10 and relay.duplicated > 10
    sim_stats = read_stats(tmp_path / "lossy" / "sitl.log")
    ctrl_stats = read_stats(tmp_path / "lossy" / "controller.log")
    assert sim_stats["resent"] > 0 and sim_stats["timeouts"] > 0
    assert sim_stats["stale"] > 0 or ctrl_stats["duplicates"] > 0
    assert ctrl_stats["duplicates"] > 0
    # lockstep: the same flight, bit for bit, despite the faults
    assert len(clean["t_s"]) == len(lossy["t_s"]) == 400
    for key in ("true_z_m", "est_z_m", "usat_z", "w1_rad_s"):
        np.testing.assert_array_equal(clean[key], lossy[key])


def test_interrupt_stops_both_children_and_keeps_the_logs(tmp_path):
    cmd = [sys.executable, "-m", "gcs", "fly", "--json", "--output-dir", str(tmp_path), *port_overrides(),
           "--scenario", "hover-short", "--realtime", "--duration", "30"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    onboard = None
    while time.monotonic() < deadline:
        found = list(tmp_path.glob("*/onboard.bin"))
        if found and found[0].stat().st_size > 2.0 * 200 * 8 * len(LOG_COLUMNS):  # 2 s of onboard log
            onboard = found[0]
            break
        time.sleep(0.1)
    assert onboard is not None, "the flight never started"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    result = json.loads(out.strip().splitlines()[-1])
    run = Path(result["run_dir"])
    tel = read_csv(run / "telemetry.csv")
    assert tel["t_s"][-1] > 1.9
    # no child left behind
    assert subprocess.run(["pgrep", "-f", str(run)], capture_output=True).returncode == 1


def test_a_child_that_cannot_start_fails_fly_with_its_error(tmp_path):
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        proc, result = fly(tmp_path, "--scenario", "hover-short", "--set", f"links.hil_port={port}", timeout=60)
    finally:
        busy.close()
    assert proc.returncode != 0
    assert "controller" in proc.stderr and "Address already in use" in proc.stderr, proc.stderr


def test_bad_config_exits_2_with_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "gcs", "fly", "--output-dir", str(tmp_path), "--set",
                           "controller.asmc.channels.phi.alpha=0.3"], capture_output=True, text=True)
    assert proc.returncode == 2
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "controller.asmc.channels.phi.alpha" in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
