"""Shared test helpers: free loopback ports, flying real sessions through `asmc-gcs fly`, and a pymavlink ground
station with a real-time controller + simulator pair (`vehicle_gcs`, for tests/system/test_gcs_link.py and
tests/interop/test_qgc_like.py)."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from gcs.session.processes import parse_stats
from gcs.testkit import free_udp_port  # noqa: F401  (the one free-port helper; tests import it from here too)

M = mavutil.mavlink


def port_overrides() -> list[str]:
    """--set arguments giving one vehicle its own free HIL, GCS and API ports."""
    hil, gcs, api, onboard = free_udp_port(), free_udp_port(), free_udp_port(), free_udp_port()
    return ["--set", f"links.hil_port={hil}", "--set", f"links.gcs_port={gcs}", "--set", f"links.api_port={api}",
            "--set", f"links.onboard_port={onboard}"]


def fly(tmp_path: Path, *args: str, timeout: float = 240.0) -> tuple[subprocess.CompletedProcess, dict]:
    """Run `asmc-gcs fly --json` and return the process and its JSON result."""
    cmd = [sys.executable, "-m", "gcs", "fly", "--json", "--output-dir", str(tmp_path), *port_overrides(), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    try:
        result = json.loads(proc.stdout.strip().splitlines()[-1])
    except (IndexError, json.JSONDecodeError):
        result = {}
    return proc, result


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        names = f.readline().strip().split(",")
    arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return {n: arr[:, i] for i, n in enumerate(names)}


def read_stats(log_path: Path) -> dict[str, float | int | str]:
    """The last `stats k=v ...` line a simulator or controller prints when it ends (processes.parse_stats)."""
    stats = parse_stats(Path(log_path).read_text())
    if not stats:
        raise AssertionError(f"no stats line in {log_path}")
    return stats


def statustexts(tlog: Path) -> list[str]:
    """Every STATUSTEXT in a tlog, in order (what a ground station showed of the vehicle's events)."""
    mlog = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := mlog.recv_match(type="STATUSTEXT")) is not None:
        out.append(m.text)
    return out


@pytest.fixture
def run_dir_of():
    def _get(result: dict) -> Path:
        assert "run_dir" in result, result
        return Path(result["run_dir"])

    return _get


# ---- a ground station and a vehicle in real time (tests/system/test_gcs_link.py, tests/interop/test_qgc_like.py)

SYSID = 1


class Gcs:
    """A pymavlink ground station in a thread: records every message, sends heartbeats while enabled."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190, heartbeat: bool = True, hb_base_mode: int = 0):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid)
        self.msgs: list = []
        self.cv = threading.Condition()
        self.lock = threading.Lock()
        self.heartbeat = threading.Event()
        self.last_heartbeat = 0.0
        self.heartbeats_sent = 0
        self.hb_base_mode = hb_base_mode  # QGroundControl sends MAV_MODE_MANUAL_ARMED
        if heartbeat:
            self.heartbeat.set()
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._rx, daemon=True), threading.Thread(target=self._hb, daemon=True)]
        for t in self._threads:
            t.start()

    def _rx(self):
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.1)
            except OSError:
                continue
            if m is None or m.get_type() == "BAD_DATA":
                continue
            m._t_wall = time.monotonic()
            with self.cv:
                self.msgs.append(m)
                self.cv.notify_all()

    def _hb(self):
        while not self._stop.wait(1.0):
            peers = getattr(self.conn, "clients", None) or self.conn.last_address  # udpin: the senders seen
            if self.heartbeat.is_set() and peers:
                with self.lock:
                    self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, self.hb_base_mode, 0,
                                                 M.MAV_STATE_ACTIVE)
                    self.last_heartbeat = time.monotonic()
                    self.heartbeats_sent += 1

    def send(self, msg) -> None:
        with self.lock:
            self.conn.mav.send(msg)

    def mark(self) -> int:
        with self.cv:
            return len(self.msgs)

    def wait(self, type_: str, pred=lambda m: True, timeout: float = 5.0, since: int | None = None):
        """The first message of this type matching pred after index `since` (default: now), or None."""
        i = self.mark() if since is None else since
        deadline = time.monotonic() + timeout
        with self.cv:
            while True:
                while i < len(self.msgs):
                    m = self.msgs[i]
                    i += 1
                    if m.get_type() == type_ and m.get_srcSystem() == SYSID and pred(m):
                        self.after = i  # index just past the match, for the next wait
                        return m
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self.cv.wait(left)

    def rates(self, types: tuple[str, ...], seconds: float = 2.0, clock: str = "ALTITUDE",
              timeout: float = 30.0) -> tuple[dict[str, float], int, int]:
        """Messages per second of VEHICLE time of each type, over `seconds` of it: the window runs from one `clock`
        message (a stream with time_usec, 10 Hz by default) to the first one `seconds` later by its time_usec, and
        counts what arrived in between, so a loaded machine that runs the vehicle slow cannot change the numbers.
        Starts after a HEARTBEAT (a changed interval has settled). (rates, first index, end index)."""
        self.wait("HEARTBEAT")
        first = self.wait(clock, timeout=timeout)
        assert first is not None, f"no {clock}: no vehicle clock to measure rates on"
        i = self.after
        last = self.wait(clock, lambda m: m.time_usec >= first.time_usec + seconds * 1e6, timeout=timeout, since=i)
        assert last is not None, f"the vehicle's clock ({clock}.time_usec) did not advance {seconds} s"
        j = self.after
        span_s = (last.time_usec - first.time_usec) / 1e6
        return {t: len(self.collect(t, i, j)) / span_s for t in types}, i, j

    def collect(self, type_: str, since: int, until: int | None = None) -> list:
        with self.cv:
            return [m for m in self.msgs[since:until] if m.get_type() == type_ and m.get_srcSystem() == SYSID]

    def command(self, cmd: int, *params: float, retries: int = 3, timeout: float = 0.5, target=(SYSID, 1)):
        """COMMAND_LONG like MAVSDK: resend with confirmation + 1 until the ACK comes; the ACK or None."""
        p = list(params) + [math.nan] * (7 - len(params))
        for conf in range(retries + 1):
            i = self.mark()
            self.send(self.conn.mav.command_long_encode(target[0], target[1], cmd, conf, *p))
            ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout, since=i)
            if ack is not None:
                return ack
        return None

    def statustext(self, needle: str, since: int, timeout: float = 3.0):
        return self.wait("STATUSTEXT", lambda m: needle.lower() in m.text.lower(), timeout, since=since)

    def state(self, timeout: float = 3.0):
        return self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout)

    def close(self):
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)
        self.conn.close()


class Vehicle:
    """Controller and simulator as two real processes, real time, waiting for commands (no autostart)."""

    def __init__(self, tmp_path: Path, gcs_port: int, *overrides: str, speed: float = 1.0,
                 mode: str = "realtime", duration: str = "inf"):
        from asmc_link.common.config import dump_config, load_config

        self.tmp = tmp_path
        self.hil, self.gcs_port, self.api_port = free_udp_port(), gcs_port, free_udp_port()
        self.onboard_port = free_udp_port()
        cfg = load_config("hover-short", overrides=[
            f"links.hil_port={self.hil}", f"links.gcs_port={self.gcs_port}", f"links.api_port={self.api_port}",
            f"links.onboard_port={self.onboard_port}",
            f"run.mode={mode}", f"run.speed={speed}", "run.autostart=false", *overrides])
        self.cfg = cfg
        path = tmp_path / "config.yaml"
        dump_config(cfg, path)
        self.ctrl_log = tmp_path / "controller.log"
        self.sim_log = tmp_path / "sitl.log"
        self.onboard, self.truth = tmp_path / "onboard.bin", tmp_path / "sim.bin"
        self.ctrl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", "--config", str(path),
                                      "--log", str(self.onboard)], stderr=open(self.ctrl_log, "w"))
        self.sim = subprocess.Popen([sys.executable, "-m", "sitl", "--config", str(path), "--duration", duration,
                                     "--log", str(self.truth)], stderr=open(self.sim_log, "w"))

    def stop(self):
        for p in (self.sim, self.ctrl):
            if p.poll() is None:
                p.send_signal(signal.SIGINT if p is self.sim else signal.SIGTERM)
        for p in (self.sim, self.ctrl):
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)


def until(pred, timeout: float = 20.0, step_s: float = 0.02) -> bool:
    """Poll ``pred`` until it is true (True) or ``timeout`` seconds pass (False): MAVSDK's telemetry getters are
    polled, they have no event to wait on."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return False


@contextlib.contextmanager
def mavsdk_vehicle(tmp_path: Path, *overrides: str):
    """A real-time vehicle (controller + simulator, configuration ``overrides``) and MAVSDK 4.1 connected to it as a
    ground station on its GCS port: yields (MAVSDK system, Vehicle); both stopped afterwards."""
    mavsdk = pytest.importorskip("mavsdk")
    gport = free_udp_port()
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    v = None
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{gport}")
        v = Vehicle(tmp_path, gport, *overrides)
        system = sdk.first_autopilot(30.0)
        assert system is not None, "MAVSDK found no autopilot"
        assert until(system.is_connected), "MAVSDK never connected"
        yield system, v
    finally:
        sdk.destroy()
        if v is not None:
            v.stop()


@pytest.fixture
def vehicle_gcs(tmp_path):
    """make(*overrides): a vehicle (configuration overrides key=value) and a GCS on its GCS port."""
    made = []

    def make(*overrides: str, heartbeat: bool = True, hb_base_mode: int = 0, **kw):
        gport = free_udp_port()
        gcs = Gcs(gport, heartbeat=heartbeat, hb_base_mode=hb_base_mode)  # bound first: no datagram is lost
        v = Vehicle(tmp_path, gport, *overrides, **kw)
        made.append((v, gcs))
        hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=30, since=0)
        assert hb is not None, v.ctrl_log.read_text()
        assert gcs.wait("ATTITUDE", timeout=30, since=0) is not None, "no sensor steps: " + v.sim_log.read_text()
        return v, gcs

    yield make
    for v, gcs in made:
        gcs.close()
        v.stop()


def ack_ok(ack) -> bool:
    return ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
