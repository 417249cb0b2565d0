"""The vehicle against the real tools its users fly it with: MAVSDK-Python (discovery, health, arm, takeoff, land,
parameters) and MAVProxy (parameters, arm), as real processes on the vehicle's GCS and API ports. MAVProxy
comes with the ``interop`` extra (`.ci/run` installs it); without it its test skips."""

from __future__ import annotations

import math
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import Vehicle, free_udp_port, mavsdk_vehicle, until
from pymavlink import mavutil

from asmc_link.common.config import load_config
from asmc_link.onboard.params import SETTINGS_PARAMS, f32

M = mavutil.mavlink
GAINS = load_config("hover-short")["controller"]["asmc"]["channels"]

N_PARAMS = 32 + len(SETTINGS_PARAMS)  # the ASMC gains (4 channels x 8) and the autopilot settings


# ---- real tools ----------------------------------------------------------------------------------------------

def test_real_mavsdk_connects_arms_takes_off_and_lands(tmp_path):
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action
    from mavsdk.plugins.telemetry import Telemetry

    with mavsdk_vehicle(tmp_path) as (system, _v):
        tel, action = Telemetry(system), Action(system)
        assert until(lambda: tel.position().relative_altitude_m is not None and not math.isnan(
            tel.position().relative_altitude_m))
        assert not tel.armed() and not tel.in_air()
        assert until(lambda: tel.home().latitude_deg == pytest.approx(47.397742, abs=1e-6))
        assert until(lambda: tel.health().is_armable)
        # the battery as MAVSDK reads it (BATTERY_STATUS): one full 1S cell, no longer 65.5 V and -1
        assert until(lambda: 0 < tel.battery().voltage_v < 10)
        bat = tel.battery()
        assert 4.0 < bat.voltage_v <= 4.2 and bat.remaining_percent >= 95 and bat.id == 0, bat
        h = tel.health()
        assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok and h.is_magnetometer_calibration_ok
        assert h.is_home_position_ok
        from mavsdk.plugins.action import ActionError

        action.set_takeoff_altitude(0.5)
        with pytest.raises(ActionError, match="DENIED"):
            action.takeoff()  # disarmed
        assert not tel.armed()
        action.arm()
        assert until(tel.armed, 5)
        action.takeoff()
        assert until(tel.in_air, 5)
        assert until(lambda: abs(tel.position().relative_altitude_m - 0.5) < 0.05)
        # under the hover's ~3.9 A the cell sags by i r0 = 0.2 V (filtered over 1 s, reported at 1 Hz)
        assert until(lambda: tel.battery().voltage_v < bat.voltage_v - 0.1, 10)
        assert 3.5 < tel.battery().voltage_v
        # parameters through MAVSDK's param plugin, in flight
        from mavsdk.plugins.param import Param, ParamError

        param = Param(system)
        assert len(param.get_all_params().float_params) == N_PARAMS
        assert param.get_param_float("ASMC_Z_LAM") == pytest.approx(f32(GAINS["z"]["lam"]))
        param.set_param_float("ASMC_Z_LAM", 2.75)
        assert param.get_param_float("ASMC_Z_LAM") == pytest.approx(2.75)
        with pytest.raises(ParamError):
            param.set_param_float("ASMC_THE_ALPHA", 0.2)  # alpha must be > 1/2: the echo keeps the old value
        assert param.get_param_float("ASMC_THE_ALPHA") == pytest.approx(f32(GAINS["theta"]["alpha"]))
        action.land()
        assert until(lambda: not tel.armed(), 20), "no disarm after landing"
        assert not tel.in_air()


def test_real_mavproxy_lists_and_sets_params_and_arms(tmp_path):
    """MAVProxy as a person would drive it: its console on a pipe, each command after the previous answer."""
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
    if not Path(exe).exists():
        pytest.skip("MAVProxy is not installed")
    gport = free_udp_port()
    v = Vehicle(tmp_path, gport)
    proc = subprocess.Popen([sys.executable, exe, f"--master=udpin:127.0.0.1:{gport}", f"--state-basedir={tmp_path}",
                             ], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=tmp_path, bufsize=1)
    lines: queue.Queue = queue.Queue()
    out: list[str] = []

    def read():
        for line in proc.stdout:
            lines.put(line)
            out.append(line)

    threading.Thread(target=read, daemon=True).start()

    def until(text: str, timeout: float = 15.0) -> str | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            if text in line:
                return line
        return None

    def do(cmd: str, expect: str) -> str | None:
        proc.stdin.write(cmd + "\n")
        proc.stdin.flush()
        return until(expect)

    try:
        assert until(f"Received {N_PARAMS} parameters", 60) is not None, "".join(out)
        assert f"{GAINS['z']['lam']:g}"[:3] in do("param show ASMC_Z_LAM", "ASMC_Z_LAM")
        proc.stdin.write("param set ASMC_Z_LAM 2.5\n")
        # MAVProxy's cache takes the vehicle's PARAM_VALUE echo: ask until it shows (bounded)
        for _ in range(20):
            if "2.5" in (do("param show ASMC_Z_LAM", "ASMC_Z_LAM") or ""):
                break
            until("ASMC_Z_LAM       2.5", 0.5)
        else:
            raise AssertionError("".join(out))
        assert do("arm throttle", "COMPONENT_ARM_DISARM: ACCEPTED") is not None, "".join(out)
        assert until("ARMED") is not None
        assert do("disarm", "COMPONENT_ARM_DISARM: ACCEPTED") is not None, "".join(out)
        assert until("DISARMED") is not None
        proc.stdin.close()  # end of input: MAVProxy quits
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        v.stop()
