"""A logging failure never stops the flight software (issue 13): the controller's binary log on a full disk
(/dev/full: every write fails with ENOSPC, no root needed) in a real lockstep flight of two processes."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

from asmc_link.common.binlog import read_binlog
from gcs.session.processes import parse_stats
from gcs.testkit import GcsTap, free_udp_port


def test_controller_with_its_log_on_a_full_disk_flies_the_flight_and_says_so(tmp_path):
    hil, gcs, api = free_udp_port(), free_udp_port(), free_udp_port()
    common = ["--scenario", "hover-short", "--set", f"links.hil_port={hil}", "--set", f"links.gcs_port={gcs}",
              "--set", f"links.api_port={api}", "--set", "run.mode=lockstep"]
    texts: list[str] = []
    lock = threading.Lock()

    def on_message(m):
        if m.get_type() == "STATUSTEXT":
            with lock:
                texts.append(m.text)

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
    truth = read_binlog(tmp_path / "sim.bin")  # the flight itself: took off and hovered
    assert truth["t_s"][-1] > 5.5 and -truth["z_ned_m"][-1] > 0.3, truth["z_ned_m"][-1]
