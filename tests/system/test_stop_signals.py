"""Stopping `asmc-gcs fly` and its children by signal, and its numeric flags (hardening issue, items 2, 3, 6).

SIGTERM and SIGHUP are Ctrl-C: the same clean stop, the same files (outcome.json, telemetry.csv), exit 128 +
the signal; a second signal during the stop cannot interrupt it (no traceback, outcome.json written). Tests
synchronise on events: the simulator's log growing, the process exiting.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import port_overrides

from asmc_link.common.config import load_config
from gcs.session.sim import FleetError, vehicle_configs
from gcs.testkit import wait_until

pytestmark = pytest.mark.faults


def _start_fly(tmp_path: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "gcs", "fly", "--json", "--no-progress", "--output-dir", str(tmp_path),
           *port_overrides()]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _mid_flight(tmp_path: Path) -> Path:
    """The run directory, once the simulator has logged a few seconds of flight (the paper study is 60 s)."""
    def grown():
        for d in tmp_path.iterdir():
            log = d / "sim.bin"
            if log.exists() and log.stat().st_size > 200_000:
                return d
        return None

    return wait_until(grown, 60, "the simulator's log to grow")


def _stopped(proc: subprocess.Popen, run_dir: Path) -> tuple[int, str, dict]:
    _, err = proc.communicate(timeout=30)
    outcome = json.loads((run_dir / "outcome.json").read_text())
    return proc.returncode, err, outcome


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_of_fly_stop_it_as_ctrl_c_does(tmp_path, sig):
    proc = _start_fly(tmp_path)
    run_dir = _mid_flight(tmp_path)
    proc.send_signal(sig)
    rc, err, outcome = _stopped(proc, run_dir)
    name = signal.Signals(sig).name
    assert rc == 128 + sig, err
    assert f"stopped by {name}" in err and "Traceback" not in err, err
    assert outcome["status"] == 128 + sig and outcome["error"] == f"stopped by {name}"
    assert not outcome["complete"]
    assert (run_dir / "telemetry.csv").stat().st_size > 0
    for c in outcome["children"]:
        assert c["returncode"] is not None, c  # every child ended
    # the simulator ended on its stats line, not a KeyboardInterrupt traceback
    sitl_log = (run_dir / "sitl.log").read_text()
    assert "Traceback" not in sitl_log and sitl_log.strip().splitlines()[-1].startswith("stats "), sitl_log[-800:]


def test_two_ctrl_c_in_quick_succession_still_stop_cleanly(tmp_path):
    proc = _start_fly(tmp_path)
    run_dir = _mid_flight(tmp_path)
    proc.send_signal(signal.SIGINT)
    # the second one while the first stop is under way: fly stops its children with SIGINT and waits for
    # them, so it is still running when the simulator's stats line (its last words) appears
    wait_until(lambda: "stats " in (run_dir / "sitl.log").read_text() or proc.poll() is not None, 30,
               "the simulator to stop")
    proc.send_signal(signal.SIGINT)
    rc, err, outcome = _stopped(proc, run_dir)
    assert rc == 130, err
    assert "Traceback" not in err, err
    assert outcome["status"] == 130 and outcome["error"] == "interrupted"
    assert "Traceback" not in (run_dir / "sitl.log").read_text()


@pytest.mark.parametrize("flag, value", [("--duration", "-5"), ("--duration", "0"), ("--duration", "nan"),
                                         ("--speed", "0"), ("--speed", "inf"), ("--seed", "-1")])
def test_bad_numeric_flags_exit_2_with_one_line_and_fly_nothing(tmp_path, flag, value):
    proc = subprocess.run([sys.executable, "-m", "gcs", "fly", "--output-dir", str(tmp_path), flag, value],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and flag in lines[0] and "expected" in lines[0], proc.stderr
    assert not any(tmp_path.iterdir())  # no run directory: nothing flown


def test_sitl_refuses_a_negative_duration():
    proc = subprocess.run([sys.executable, "-m", "sitl", "--duration", "-5"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "--duration" in proc.stderr


def test_each_vehicle_of_a_fleet_has_its_own_seed_printed_and_overridable(capsys):
    cfg = load_config()
    base = cfg["run"]["seed"]
    assert [c["run"]["seed"] for c in vehicle_configs(cfg, 3, "tcp/127.0.0.1:7447")] == [base, base + 1, base + 2]
    assert vehicle_configs(cfg, 1, "tcp/127.0.0.1:7447")[0]["run"]["seed"] == base  # one vehicle: as configured
    assert [c["run"]["seed"] for c in vehicle_configs(cfg, 2, "x", seeds=[7, 9])] == [7, 9]
    with pytest.raises(FleetError, match="one per vehicle"):
        vehicle_configs(cfg, 2, "x", seeds=[7])
    proc = subprocess.run([sys.executable, "-m", "gcs", "sim", "--seeds", "1,x"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and "--seeds" in proc.stderr


@pytest.mark.parametrize("argv, needle", [
    (["arm", "--timeout", "-1"], "--timeout"), (["arm", "--timeout", "nan"], "--timeout"),
    (["vehicles", "--wait", "-1"], "--wait"), (["vehicles", "--wait", "nan"], "--wait"),
    (["setpoint", "--yaw", "10"], "--yaw 10 rad"), (["setpoint", "--yaw", "200", "--deg"], "--yaw 200 deg"),
    (["setpoint", "--roll", "1.6"], "--roll"), (["param", "set", "TKO_ALT", "nan"], "VALUE"),
    (["watch", "--rate", "0"], "--rate"), (["takeoff", "inf"], "ALT"),
])
def test_vehicle_commands_check_the_users_numbers_before_sending_anything(argv, needle):
    """Checked before any bus is opened (the endpoint here has nothing on it): exit 2 naming the flag."""
    proc = subprocess.run([sys.executable, "-m", "gcs", *argv, "--zenoh", "tcp/127.0.0.1:9"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert needle in proc.stderr.strip().splitlines()[-1] and "Traceback" not in proc.stderr, proc.stderr


def test_param_values_print_at_their_float32_precision():
    import struct

    from gcs.cli.common import f32_shortest

    widened = struct.unpack("<f", struct.pack("<f", 0.8))[0]
    assert widened != 0.8 and f32_shortest(widened) == 0.8
    assert f32_shortest(2.5) == 2.5 and math.isnan(f32_shortest(float("nan")))  # NaN passes through, no error


def test_a_bridge_whose_port_is_taken_says_so_in_one_line():
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        proc = subprocess.run([sys.executable, "-m", "asmc_link.bridge", "--set", f"links.onboard_port={port}",
                               "--set", "zenoh.listen=[]", "--set", "zenoh.connect=[]"],
                              capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "cannot listen on udp" in proc.stderr


@pytest.mark.parametrize("make, needle", [
    (lambda p: p.write_text("a: " + "[" * 100_000), "nested too deeply"),
    (lambda p: None, "larger than"),  # /dev/zero: endless
])
def test_a_hostile_configuration_file_is_one_line_and_exit_2(tmp_path, make, needle):
    path = tmp_path / "deep.yaml"
    make(path)
    target = str(path) if path.exists() else "/dev/zero"
    proc = subprocess.run([sys.executable, "-m", "sitl", "--config", target], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr and "Traceback" not in proc.stderr, proc.stderr[-500:]
