"""HIL link fault injection (``faults.hil``, sitl/faults.py) and the simulator's actuator-loss failsafe
(``run.actuator_timeout_s``), through the real processes: lockstep stays deterministic and recovers, real time
still flies, a silent controller gets its motors stopped."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import fly, free_udp_port, read_stats

from asmc_link.common.binlog import read_binlog
from asmc_link.common.config import dump_config, load_config
from gcs.analysis.telemetry import flight_metrics, join_logs
from sitl.faults import HilFaultConfig, HilFaults

pytestmark = pytest.mark.faults  # python -m pytest -m faults: the whole fault-injection suite

STEP_S = 0.005  # 200 Hz control rate


def _faults(p: float, jitter_ms: float = 0.0) -> list[str]:
    return [f"faults.hil.loss={p}", f"faults.hil.duplicate={p}", f"faults.hil.reorder={p}",
            f"faults.hil.jitter_ms={jitter_ms}"]


def _sets(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


# -- the decisions themselves -------------------------------------------------------------------------------


def test_fault_decisions_follow_the_probabilities_and_the_seed():
    cfg = HilFaultConfig(loss=0.2, duplicate=0.1, reorder=0.1)
    runs = []
    for _ in range(2):
        f = HilFaults(cfg, np.random.default_rng(np.random.SeedSequence(3)))
        runs.append([f.offer(i.to_bytes(2, "big"), 0.0) for i in range(5000)])
        st = f.stats
        assert 900 < st.dropped < 1100 and 350 < st.duplicated < 450 and 300 < st.reordered < 450, st
    assert runs[0] == runs[1], "same seed, different decisions"
    delivered = [d for out in runs[0] for d in out]
    assert len(delivered) == 5000 - st.dropped + st.duplicated - (f._held is not None)
    # a held datagram comes right after the one that overtook it (and its duplicate)
    swapped = [out for out in runs[0] if len(out) >= 2 and out[0] != out[-1]]
    assert len(swapped) > 300 and all(out[-1] < out[0] for out in swapped)


def test_delayed_datagrams_come_out_in_time_order_when_due():
    f = HilFaults(HilFaultConfig(delay_ms=10.0, jitter_ms=5.0), np.random.default_rng(0))
    for i in range(100):
        assert f.offer(bytes([i]), i * 1e-3) == []
    assert f.due(0.0099) == []
    out = f.due(0.2)
    assert sorted(out) == [bytes([i]) for i in range(100)] and f.next_due_s() is None
    assert f.stats.delayed == 100


def test_all_off_is_no_fault_object():
    from sitl.faults import hil_faults_from_config

    assert hil_faults_from_config(load_config("hover-short")) is None
    out, inc = hil_faults_from_config(load_config("hover-short", overrides=["faults.hil.loss=0.01"]))
    assert out.rng is not inc.rng


# -- lockstep: recovers by itself and flies the same flight ---------------------------------------------------


def test_lockstep_with_loss_duplication_and_reordering_both_ways_flies_the_same_flight(tmp_path, run_dir_of):
    common = ["--scenario", "hover-short", "--duration", "3", "--set", "run.hil_timeout_ms=5"]
    proc, clean = fly(tmp_path / "clean", *common, timeout=60)
    assert proc.returncode == 0, proc.stderr
    proc, lossy = fly(tmp_path / "lossy", *common, *_sets(_faults(0.2, jitter_ms=0.5)), timeout=60)
    assert proc.returncode == 0, proc.stderr
    run = run_dir_of(lossy)
    sim, ctrl = read_stats(run / "sitl.log"), read_stats(run / "controller.log")
    for d in ("out", "in"):
        for fault in ("dropped", "duplicated", "reordered", "delayed"):
            assert sim[f"fault_{fault}_{d}"] > 20, (fault, d, sim)
    assert sim["resent"] > 0 and sim["timeouts"] > 0 and sim["stale"] > 0, sim
    assert ctrl["duplicates"] > 0 and ctrl["out_of_order"] > 0, ctrl
    assert sim["answers"] == ctrl["steps"] == 600, (sim, ctrl)  # every step, run once
    a = (run_dir_of(clean) / "telemetry.csv").read_bytes()
    b = (run / "telemetry.csv").read_bytes()
    assert a == b, "faults changed the lockstep flight"


# -- real time ----------------------------------------------------------------------------------------------


def _start_realtime_pair(tmp_path: Path, duration_s: float, overrides: list[str]):
    """Controller and simulator in real time on free ports; the simulator prints `progress <t>` each simulated
    second on stdout (the events the tests synchronise on)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    cfg = load_config("hover-short", overrides=[
        f"links.hil_port={free_udp_port()}", f"links.gcs_port={free_udp_port()}",
        f"links.api_port={free_udp_port()}", f"links.onboard_port={free_udp_port()}",
        "run.mode=realtime", "run.speed=1.0", *overrides])
    cfg_path = tmp_path / "config.yaml"
    dump_config(cfg, cfg_path)
    ctrl_log = tmp_path / "controller.log"
    ctrl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", "--config", str(cfg_path),
                             "--log", str(tmp_path / "onboard.bin")], stderr=open(ctrl_log, "w"))
    deadline = time.monotonic() + 30
    while "asmc-controller:" not in ctrl_log.read_text():  # listening
        assert ctrl.poll() is None and time.monotonic() < deadline, ctrl_log.read_text()
        time.sleep(0.02)
    sim = subprocess.Popen([sys.executable, "-m", "sitl", "--config", str(cfg_path), "--duration", str(duration_s),
                            "--progress", "--log", str(tmp_path / "sim.bin")],
                           stdout=subprocess.PIPE, stderr=open(tmp_path / "sitl.log", "w"), text=True)
    return ctrl, sim


def _stop(ctrl: subprocess.Popen) -> None:
    ctrl.send_signal(signal.SIGCONT)
    ctrl.send_signal(signal.SIGTERM)
    ctrl.wait(timeout=10)


def test_realtime_with_loss_and_jitter_still_reaches_and_holds_its_altitude(tmp_path, run_dir_of):
    proc, ref = fly(tmp_path / "ref", "--scenario", "hover-short", timeout=60)  # fault-free, lockstep
    assert proc.returncode == 0, proc.stderr
    ref_z_rmse = ref["metrics"]["tracking"]["full"]["z"]["rmse"]
    ctrl, sim = _start_realtime_pair(tmp_path / "rt", 8.0, [
        "faults.hil.loss=0.05", "faults.hil.jitter_ms=3.0", "faults.seed=5"])
    try:
        sim.communicate(timeout=60)
        assert sim.returncode == 0, (tmp_path / "rt" / "sitl.log").read_text()
    finally:
        _stop(ctrl)
    st = read_stats(tmp_path / "rt" / "sitl.log")
    assert st["fault_dropped_out"] > 40 and st["fault_dropped_in"] > 40 and st["fault_delayed_out"] > 1000, st
    assert st["missed"] > 0 and st["actuator_stops"] == 0, st
    assert read_stats(tmp_path / "rt" / "controller.log")["lost"] > 0
    tel = join_logs(tmp_path / "rt" / "onboard.bin", tmp_path / "rt" / "sim.bin")
    t, z = tel["t_s"], tel["true_z_m"]
    hold = t >= 5.0
    assert hold.sum() > 500
    assert np.max(np.abs(z[hold] - 0.5)) < 0.05, np.max(np.abs(z[hold] - 0.5))
    rmse = flight_metrics(tel, STEP_S)["tracking"]["full"]["z"]["rmse"]
    assert rmse < 1.3 * ref_z_rmse + 0.01, (rmse, ref_z_rmse)


def test_a_silent_controller_gets_its_motors_stopped_and_they_restart_when_it_answers(tmp_path):
    ctrl, sim = _start_realtime_pair(tmp_path, 8.0, [])
    stopped_at = resumed_at = None
    try:
        for line in sim.stdout:
            if not line.startswith("progress "):
                continue
            t = float(line.split()[1])
            if t >= 5.0 and stopped_at is None:
                ctrl.send_signal(signal.SIGSTOP)  # mid-hover: the controller goes silent
                stopped_at = t
            elif t >= 6.5 and resumed_at is None:
                ctrl.send_signal(signal.SIGCONT)
                resumed_at = t
        assert sim.wait(timeout=30) == 0, (tmp_path / "sitl.log").read_text()
    finally:
        _stop(ctrl)
    assert stopped_at is not None and resumed_at is not None
    log = (tmp_path / "sitl.log").read_text()
    assert "actuator loss: motors stopped at t=" in log and "actuator loss: answers back" in log, log
    assert read_stats(tmp_path / "sitl.log")["actuator_stops"] == 1
    tr = read_binlog(tmp_path / "sim.bin")
    t = tr["t_s"]
    w = np.column_stack([tr[f"w{i}_cmd"] for i in range(1, 5)])
    z = -tr["z_ned_m"]
    after = t > stopped_at
    zero = after & np.all(w == 0.0, axis=1)
    assert zero.any(), "the motors were never stopped"
    i0 = int(np.argmax(zero))  # the first stopped row
    # the last fresh answer: the last row before that whose command changed (answers change it every step)
    changed = np.flatnonzero(np.any(np.diff(w[: i0], axis=0) != 0.0, axis=1)) + 1
    t_last = t[changed[-1]]
    assert abs(z[changed[-1]] - 0.5) < 0.05, "not hovering when the controller stopped"
    assert t[i0] - t_last <= 0.2 + STEP_S + 1e-9, (t_last, t[i0])
    assert t[i0] - t_last >= 0.2 - STEP_S - 1e-9, "stopped before the timeout"
    # the motor lag spins the rotors down and the vehicle descends to the ground
    assert tr["w1_rad_s"][i0 + 40] < 0.5 * tr["w1_rad_s"][i0]
    stopped_rows = zero & (t < resumed_at)
    assert z[stopped_rows][-1] < 0.05 and z[stopped_rows][-1] < z[i0] - 0.4
    # answers back: the motors are commanded again
    assert np.any(np.all(w[t > resumed_at + 0.5] > 0.0, axis=1)), "the motors never restarted"


@pytest.mark.parametrize("key,value", [("faults.hil.loss", 1.5), ("faults.hil.jitter_ms", -1.0),
                                       ("run.actuator_timeout_s", 0.0)])
def test_out_of_range_fault_settings_are_config_errors(key, value):
    from asmc_link.common.config import ConfigError

    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config("hover-short", overrides=[f"{key}={value}"])
