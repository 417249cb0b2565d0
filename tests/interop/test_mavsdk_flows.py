"""The flows of MAVSDK-Python's example programs that the vehicle flies today (issue 10; the examples themselves,
unchanged, run with mavsdk 3.x through ``bench/mavsdk_examples.py``), flown here with real MAVSDK 4.1 (the native
binding of the test extra) against a real controller + simulator pair on free ports:

- takeoff_and_land / telemetry_takeoff_and_land: wait for health (global, local and home position ok: motion
  capture on), arm, take off to MIS_TAKEOFF_ALT (PX4's parameter, which MAVSDK's takeoff reads), land, disarm
  on touchdown; the altitude and the horizontal hold checked on the simulator's ground truth (sim.bin);
- without motion capture MAVSDK must not see an absolute position: is_global_position_ok stays false on the
  ground and in the air (SYS_STATUS has no GPS or vision-position bit then). is_local_position_ok follows PX4:
  PX4 streams LOCAL_POSITION_NED only with a valid horizontal estimate (xy_valid, which flow dead reckoning is),
  and MAVSDK sets the flag on every one it receives (telemetry_impl.cpp, process_position_velocity_ned) and from
  SYS_STATUS's flow / vision / GPS bits; so it is true on flow, and false in the air with the flow out too (the
  vehicle then sends LOCAL_POSITION_NED to the bridge's link alone);
- all_params: MAVSDK's param plugin lists every parameter with the vehicle's values.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import Vehicle, free_udp_port, until

from asmc_link.common.binlog import read_binlog
from asmc_link.common.config import load_config
from asmc_link.onboard.params import SETTINGS_PARAMS, f32

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import LandedState, Telemetry  # noqa: E402

MOCAP = "sensors.mocap.enabled=true"


@pytest.fixture
def mavsdk_vehicle(tmp_path):
    """make(*overrides): a real-time vehicle and MAVSDK 4.1 (a ground station) on its GCS port; the system."""
    made: list = []

    def make(*overrides: str):
        gport = free_udp_port()
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        sdk.add_any_connection(f"udpin://127.0.0.1:{gport}")
        v = Vehicle(tmp_path, gport, *overrides)
        made.append((sdk, v))
        system = sdk.first_autopilot(30.0)
        assert system is not None, "MAVSDK found no autopilot: " + v.ctrl_log.read_text()
        assert until(system.is_connected)
        return v, system

    yield make
    for sdk, v in made:
        sdk.destroy()
        v.stop()


def test_mavsdk_takeoff_and_land_with_mocap_on_ground_truth(mavsdk_vehicle):
    v, system = mavsdk_vehicle(MOCAP, "controller.limits.max_altitude_m=5")
    tel, action, param = Telemetry(system), Action(system), Param(system)

    def health_ok() -> bool:
        h = tel.health()
        return h.is_global_position_ok and h.is_home_position_ok and h.is_local_position_ok and h.is_armable

    assert until(health_ok, 30), f"health never ok with motion capture: {tel.health()}"
    # MAVSDK 3.x's takeoff sends MIS_TAKEOFF_ALT (PX4's name, the same setting as TKO_ALT) as NAV_TAKEOFF param7
    # (bench/mavsdk_examples.py flies that); 4.1 sends the altitude set_takeoff_altitude keeps in MAVSDK
    param.set_param_float("MIS_TAKEOFF_ALT", 1.0)
    assert param.get_param_float("TKO_ALT") == pytest.approx(1.0)
    action.set_takeoff_altitude(1.2)
    action.arm()
    assert until(tel.armed, 5)
    action.takeoff()
    assert until(tel.in_air, 5)
    assert until(lambda: tel.landed_state() == LandedState.IN_AIR, 20), "takeoff never complete"
    # takeoff completes once the estimate is within 5 cm; MAVSDK's last GLOBAL_POSITION_INT may be from just before
    assert until(lambda: abs(tel.position().relative_altitude_m - 1.2) < 0.05, 3), tel.position()
    p = tel.position()
    assert p.latitude_deg == pytest.approx(47.397742, abs=2e-6)  # the home point, held with mocap (~0.2 m)
    assert p.longitude_deg == pytest.approx(8.545594, abs=3e-6)
    time.sleep(2.0)  # hover: the truth below must show the hold, not only the climb
    action.land()
    assert until(lambda: not tel.armed(), 30), "no disarm after landing"
    assert not tel.in_air()
    v.stop()
    truth = read_binlog(v.truth)
    up = -truth["z_ned_m"]
    assert up.max() == pytest.approx(1.2, abs=0.1)  # the altitude MIS_TAKEOFF_ALT asked for, on ground truth
    assert np.hypot(truth["x_m"], truth["y_m"]).max() < 0.1  # mocap holds the take-off point horizontally
    flying = up > 1.1
    assert flying.sum() * (truth["t_s"][1] - truth["t_s"][0]) > 2.0  # at altitude for the hover
    assert up[-1] < 0.02 and truth["on_ground"][-1] == 1  # landed


def test_without_mocap_mavsdk_sees_no_absolute_position(mavsdk_vehicle):
    v, system = mavsdk_vehicle()
    tel, action = Telemetry(system), Action(system)
    assert until(lambda: tel.health().is_home_position_ok and tel.health().is_armable, 30), tel.health()
    samples = []
    end = time.monotonic() + 2.5  # more than two SYS_STATUS periods
    while time.monotonic() < end:
        samples.append(tel.health())
        time.sleep(0.1)
    assert not any(h.is_global_position_ok for h in samples), "a global position without motion capture"
    action.set_takeoff_altitude(0.5)
    action.arm()
    action.takeoff()
    assert until(tel.in_air, 5)
    assert until(lambda: abs(tel.position().relative_altitude_m - 0.5) < 0.05, 20)
    end = time.monotonic() + 2.5
    while time.monotonic() < end:
        h = tel.health()
        assert not h.is_global_position_ok, "flow dead reckoning reported as a global position"
        assert h.is_local_position_ok, "flow dead reckoning is a valid local position (PX4's xy_valid)"
        time.sleep(0.1)
    action.land()
    assert until(lambda: not tel.armed(), 30)


def test_without_mocap_and_flow_mavsdk_sees_no_local_position_in_the_air(mavsdk_vehicle):
    """The flow out for the whole flight: valid on the ground (the vehicle knows it rests), not in the air."""
    v, system = mavsdk_vehicle("faults.sensors=[{t_s: 0, duration_s: 100000, sensor: flow, kind: dropout}]")
    tel, action = Telemetry(system), Action(system)
    assert until(lambda: tel.health().is_local_position_ok and tel.health().is_armable, 30), tel.health()
    action.set_takeoff_altitude(0.5)
    action.arm()
    action.takeoff()
    assert until(lambda: tel.position().relative_altitude_m > 0.3, 20)
    assert until(lambda: not tel.health().is_local_position_ok, 3), tel.health()  # (the next SYS_STATUS)
    end = time.monotonic() + 1.5
    while time.monotonic() < end:  # and no LOCAL_POSITION_NED sets it again
        assert not tel.health().is_local_position_ok
        time.sleep(0.1)
    action.land()
    assert until(lambda: not tel.armed(), 30)


def test_mavsdk_all_params_lists_every_parameter_with_its_value(mavsdk_vehicle):
    """all_params.py: get_all_params, then every int and float parameter (all are REAL32 here)."""
    v, system = mavsdk_vehicle()
    params = Param(system).get_all_params()
    cfg = load_config("hover-short")
    gains = cfg["controller"]["asmc"]["channels"]
    tags = {"z": "Z", "phi": "PHI", "theta": "THE", "psi": "PSI"}
    want = {f"ASMC_{tags[ch]}_{('BL' if g == 'boundary_layer' else g.replace('_', '').upper())}": f32(val)
            for ch, gs in gains.items() for g, val in gs.items()}
    for name, _attr, key in SETTINGS_PARAMS:
        section, leaf = key.split(".")[1:]
        raw = cfg["controller"][section][leaf]
        if isinstance(raw, str):
            continue  # a choice: its index (checked by test_params)
        want[name] = f32(float(raw))
    got = {p.name: p.value for p in params.float_params}
    assert list(params.int_params) == []
    assert set(got) == {n for n, _a, _k in SETTINGS_PARAMS} | {n for n in want if n.startswith("ASMC_")}
    assert len(got) == 32 + len(SETTINGS_PARAMS)  # the ASMC gains + the settings (MIS_TAKEOFF_ALT: TKO_ALT's PX4 name)
    for name, value in want.items():
        assert math.isclose(got[name], value, rel_tol=0, abs_tol=0), (name, got[name], value)
    assert got["MIS_TAKEOFF_ALT"] == got["TKO_ALT"]
