"""A logging failure never stops the flight software (issue 13): the controller's binary log on a full disk
(/dev/full: every write fails with ENOSPC, no root needed) in a real lockstep flight of two processes; and a ground
station sees it in SYS_STATUS: errors_count4 counts it and MAV_SYS_STATUS_LOGGING is no longer healthy."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import pytest
from pymavlink import mavutil

from asmc_link.common.binlog import read_binlog
from gcs.session.processes import parse_stats
from gcs.testkit import GcsTap, free_udp_port

LOGGING = mavutil.mavlink.MAV_SYS_STATUS_LOGGING


def test_controller_with_its_log_on_a_full_disk_flies_the_flight_and_says_so(tmp_path):
    hil, gcs, api = free_udp_port(), free_udp_port(), free_udp_port()
    common = ["--scenario", "hover-short", "--set", f"links.hil_port={hil}", "--set", f"links.gcs_port={gcs}",
              "--set", f"links.api_port={api}", "--set", "run.mode=lockstep"]
    texts: list[str] = []
    sys_status: list = []
    lock = threading.Lock()

    def on_message(m):
        if m.get_type() in ("STATUSTEXT", "SYS_STATUS"):
            with lock:
                (texts.append(m.text) if m.get_type() == "STATUSTEXT" else sys_status.append(m))

    tap = GcsTap(gcs, 1, on_message)
    ctl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", *common, "--log", "/dev/full"],
                           stderr=subprocess.PIPE, text=True)
    try:
        sim = subprocess.run([sys.executable, "-m", "sitl", *common, "--duration", "6", "--log",
                              str(tmp_path / "sim.bin")], capture_output=True, text=True, timeout=120)
        assert sim.returncode == 0, sim.stderr[-2000:]
        assert ctl.poll() is None, "the controller died"
    finally:
        ctl.send_signal(signal.SIGTERM)
        _, err = ctl.communicate(timeout=20)
        tap.close()
    assert ctl.returncode == 0, err[-3000:]
    stats = parse_stats(err)
    assert stats["log_errors"] == 1 and stats["log_rows_lost"] == stats["log_rows"] >= 1000, stats
    assert err.count("cannot write the log /dev/full") == 1
    with lock:
        failed = [t for t in texts if t.startswith("Onboard log failed")]
    assert failed == ["Onboard log failed: No space left on device"], texts
    with lock:
        last = sys_status[-1]
    # SYS_STATUS: the failure counted in errors_count4, the logging present and enabled but not healthy
    assert last.errors_count4 == 1 and stats["encode_clamped"] + stats["encode_dropped"] == 0, last
    assert last.onboard_control_sensors_present & LOGGING and last.onboard_control_sensors_enabled & LOGGING
    assert not last.onboard_control_sensors_health & LOGGING, f"{last.onboard_control_sensors_health:#x}"
    truth = read_binlog(tmp_path / "sim.bin")  # the flight itself: took off and hovered
    assert truth["t_s"][-1] > 5.5 and -truth["z_ned_m"][-1] > 0.3, truth["z_ned_m"][-1]


def _fly_and_tap(tmp_path, *ctl_args: str, sets: tuple[str, ...] = ()) -> tuple[list, dict]:
    """A 4 s lockstep hover-short of two real processes; every SYS_STATUS the GCS port saw, and the controller's
    stats line."""
    hil, gcs, api = free_udp_port(), free_udp_port(), free_udp_port()
    common = ["--scenario", "hover-short", "--set", f"links.hil_port={hil}", "--set", f"links.gcs_port={gcs}",
              "--set", f"links.api_port={api}", "--set", "run.mode=lockstep"]
    for s in sets:
        common += ["--set", s]
    got: list = []
    tap = GcsTap(gcs, 1, lambda m: got.append(m) if m.get_type() == "SYS_STATUS" else None)
    ctl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", *common, *ctl_args], stderr=subprocess.PIPE,
                           text=True)
    try:
        sim = subprocess.run([sys.executable, "-m", "sitl", *common, "--duration", "4"], capture_output=True,
                             text=True, timeout=120)
        assert sim.returncode == 0, sim.stderr[-2000:]
    finally:
        ctl.send_signal(signal.SIGTERM)
        _, err = ctl.communicate(timeout=20)
        tap.close()
    assert ctl.returncode == 0, err[-3000:]
    assert len(got) >= 3, "too few SYS_STATUS"
    return got, parse_stats(err)


@pytest.mark.parametrize("log", [True, False])
def test_a_good_log_is_healthy_and_counts_nothing(tmp_path, log):
    """The other side of the full-disk test: with a log that writes, LOGGING is present, enabled and healthy and
    errors_count4 is 0; without an onboard log, LOGGING is not present."""
    got, stats = _fly_and_tap(tmp_path, *(("--log", str(tmp_path / "onboard.bin")) if log else ()))
    last = got[-1]
    assert last.errors_count4 == 0 and stats.get("log_errors", 0) == 0, last
    present = bool(last.onboard_control_sensors_present & LOGGING)
    assert present == log and bool(last.onboard_control_sensors_health & LOGGING) == log, last

