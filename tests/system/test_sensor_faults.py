"""Sensor faults (config faults.sensors, sitl/sensor_faults.py), the estimator gating and coasting through them,
the health monitor (asmc_link/onboard/health.py) and the sensor-loss failsafe (controller.failsafe.sensor_*).

End-to-end behaviour flies the real processes (`asmc-gcs fly`, lockstep) and reads the run back: telemetry.csv,
the controller's `stats` line (estimator and health counters) and the STATUSTEXTs in flight.tlog. Estimator
convergence runs in one process (gcs/session/inprocess.py, the same Simulator and Autopilot objects)."""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import fly, free_udp_port, read_csv, read_stats, statustexts
from pymavlink import mavutil

from asmc_link.common.config import ConfigError, dump_config, load_config
from asmc_link.common.mavio import mavlink, new_mav
from asmc_link.common.protocol import FlightState
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.health import ALL, BARO, SONAR, SensorHealth
from asmc_link.onboard.hil_link import HilLink
from gcs.session.inprocess import to_step
from sitl.sensor_faults import MISSING_BITS, SONAR_UNKNOWN_M, SensorFault, SensorFaults
from sitl.sensors import pressure_to_altitude_m
from sitl.sim import SensorSample, Simulator

pytestmark = pytest.mark.faults  # python -m pytest -m faults: the whole fault-injection suite

# ---------------------------------------------------------------------------------------------------- helpers


def _faults(*events: str) -> list[str]:
    return ["--set", "faults.sensors=[" + ", ".join(events) + "]"]


def _fly_faults(tmp_path: Path, events: list[str], *extra: str, duration: float | None = None):
    """Fly hover-short with these fault events; returns (telemetry, controller stats, STATUSTEXT texts)."""
    args = ["--scenario", "hover-short", *_faults(*events), *extra]
    if duration is not None:
        args += ["--duration", str(duration)]
    proc, result = fly(tmp_path, *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run = Path(result["run_dir"])
    return read_csv(run / "telemetry.csv"), read_stats(run / "controller.log"), statustexts(run / "flight.tlog")


def _fly_in_process(cfg: dict, duration_s: float, every: int = 1):
    """The closed loop in one process; yields (sim, autopilot) after each step (every `every` steps)."""
    sim, ap = Simulator(cfg), Autopilot(cfg)
    pending = [((0.0, 0.0, 0.0, 0.0), False)]
    for k in range(int(round(duration_s * sim.rate_hz))):
        motors = ap.tick(to_step(sim.sample()))
        pending.append((motors, ap.armed))
        controls, armed = pending.pop(0)
        sim.step(controls, armed)
        if k % every == 0:
            yield sim, ap


def _euler(q) -> tuple[float, float, float]:
    qw, qx, qy, qz = q
    return (math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy)),
            math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx)))),
            math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)))


# ---------------------------------------------------------------------------------------------------- config


def test_sensor_fault_events_are_validated_and_normalised():
    cfg = load_config("hover-short", overrides=[
        "faults.sensors=[{t_s: 1, duration_s: 2, sensor: sonar, kind: dropout},"
        " {t_s: 0, duration_s: 1, sensor: gyro, kind: bias, value: [0.01, 0, 0]},"
        " {t_s: 3, duration_s: 1, sensor: baro, kind: absurd}]"])
    evs = cfg["faults"]["sensors"]
    assert evs[0] == {"t_s": 1.0, "duration_s": 2.0, "sensor": "sonar", "kind": "dropout", "value": None}
    assert evs[1]["value"] == [0.01, 0.0, 0.0]
    assert load_config(None)["faults"]["sensors"] == []
    fs = load_config(None)["controller"]["failsafe"]
    assert fs["sensor_timeout_s"] == 0.2 and fs["sensor_action"] == "land"


@pytest.mark.parametrize("value, path, needle", [
    ("[{t_s: 1, duration_s: 1, sensor: sonar, kind: dropout, when: 3}]", "faults.sensors[0].when", "unknown key"),
    ("[{t_s: 1, duration_s: 1, sensor: lidar, kind: dropout}]", "faults.sensors[0].sensor", "unknown sensor"),
    ("[{t_s: 1, duration_s: 1, sensor: sonar, kind: melt}]", "faults.sensors[0].kind", "unknown kind"),
    ("[{t_s: 1, duration_s: 1, sensor: gyro}]", "faults.sensors[0].kind", "missing"),
    ("[{t_s: 1, duration_s: 0, sensor: gyro, kind: nan}]", "faults.sensors[0].duration_s", "> 0"),
    ("[{t_s: -1, duration_s: 1, sensor: gyro, kind: nan}]", "faults.sensors[0].t_s", ">= 0"),
    ("[{t_s: 1, duration_s: 1, sensor: gyro, kind: bias}]", "faults.sensors[0].value", "needs a value"),
    ("[{t_s: 1, duration_s: 1, sensor: gyro, kind: bias, value: [1, 2]}]", "faults.sensors[0].value",
     "list of 3 numbers"),
    ("[{t_s: 1, duration_s: 1, sensor: gyro, kind: nan, value: 2}]", "faults.sensors[0].value", "no value"),
    ("[{t_s: 1, duration_s: 1, sensor: gyro, kind: out_of_range}]", "faults.sensors[0].kind", "sonar or flow"),
    ("[{t_s: 1, duration_s: 1, sensor: baro, kind: absurd, value: 1e39}]", "faults.sensors[0].value", "3.4e38"),
    ("{t_s: 1}", "faults.sensors", "expected a list"),
])
def test_bad_sensor_fault_events_are_one_line_errors(value, path, needle):
    with pytest.raises(ConfigError) as e:
        load_config(None, overrides=[f"faults.sensors={value}"])
    msg = str(e.value)
    assert "\n" not in msg and path in msg and needle in msg, msg


@pytest.mark.parametrize("setting, needle", [
    ("controller.failsafe.sensor_timeout_s=0", "[0.1, 10]"),
    ("controller.failsafe.sensor_action=hover", "land, cut"),
])
def test_sensor_failsafe_settings_have_ranges(setting, needle):
    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_config(None, overrides=[setting])


# ---------------------------------------------------------------------------------------------------- health


def test_health_reports_lost_after_the_timeout_and_back_at_the_next_good_sample():
    h = SensorHealth(0.2)
    dt = 0.005
    events = []
    for k in range(200):  # 1 s: IMU good until 0.5 s, then bad; sonar samples every 4th tick, bad from 0.3 s
        t = k * dt
        sonar = None if k % 4 else (t < 0.3 or t >= 0.8)
        ev = h.update(t, t < 0.5 or t >= 0.9, True if k % 4 == 0 else None, sonar, True, None)
        events += [(round(t, 3), e) for e in ev or ()]
    # last good IMU at 0.495 -> lost at 0.695 exactly (0.2 s of vehicle time), back at 0.9
    assert (0.695, "IMU lost") in events and (0.9, "IMU back") in events
    # last good sonar at 0.28 -> lost at 0.48; back at the first good sample (0.8)
    assert (0.48, "Sonar lost") in events and (0.8, "Sonar back") in events
    # flow never sampled: lost 0.2 s after the start, then stays lost
    assert (0.2, "Flow lost") in events
    assert len(events) == 5, events
    c = h.counts
    assert c["health_imu_bad"] == 80 and c["health_imu_good"] == 120 and c["health_imu_lost"] == 1
    assert c["health_sonar_bad"] == 25 and c["health_sonar_lost"] == 1
    assert not h.altitude_lost and h.lost[BARO] is False


def test_health_altitude_lost_needs_sonar_and_baro_and_quiet_sensors_are_tracked_silently():
    h = SensorHealth(0.1)
    for k in range(40):
        ev = h.update(k * 0.005, True, False, True, True, True, report=0)
        assert ev is None  # nothing reported, but tracked
    assert h.lost[BARO] and not h.lost[SONAR] and not h.altitude_lost
    for k in range(40, 80):
        h.update(k * 0.005, True, False, False, True, True, report=ALL & ~(1 << SONAR))
    assert h.altitude_lost and not h.imu_lost
    assert h.update(0.4, True, True, True, True, True, report=ALL) == ["Baro back", "Sonar back"]
    h.restart(1.0)
    assert not any(h.lost) and h.update(1.05, False, None, None, None, None) is None
    assert h.update(1.2, False, None, None, None, None) == ["IMU lost", "Baro lost", "Sonar lost", "Mag lost",
                                                             "Flow lost"]
    assert h.imu_lost and h.altitude_lost


# ---------------------------------------------------------------------------------------------------- injection


def _sample(k: int, **kw) -> SensorSample:
    base = dict(time_usec=k * 5000, imu=(0.1, 0.2, -9.8, 0.01, 0.02, 0.03), mag=(0.2, 0.0, 0.4),
                baro=(101300.0, 15.0, 0.2), sonar=(0.5, True), truth_due=False, flow=(0.1, -0.1, 0.5, 255))
    base.update(kw)
    return SensorSample(**base)


def _injector(*events: dict) -> SensorFaults:
    return SensorFaults([SensorFault.from_dict(e, 0.005) for e in events], np.random.default_rng(3),
                        (0.05, 4.0), 101325.0)


def _ev(sensor: str, kind: str, value=None, t_s: float = 0.1, duration_s: float = 0.1) -> dict:
    return {"t_s": t_s, "duration_s": duration_s, "sensor": sensor, "kind": kind, "value": value}


def test_each_kind_changes_only_its_sensor_and_only_while_active():
    f = _injector(_ev("sonar", "dropout"))
    assert f.apply(19, _sample(19)).sonar == (0.5, True)  # t = 0.095 s: not yet
    assert f.apply(20, _sample(20)).sonar is None  # 0.1 s <= t
    assert f.apply(39, _sample(39)).sonar is None
    assert f.apply(40, _sample(40)).sonar == (0.5, True)  # t = 0.2 s: over
    s = _injector(_ev("gyro", "dropout")).apply(20, _sample(20))
    assert s.missing == MISSING_BITS["gyro"] and s.imu == _sample(20).imu
    s = _injector(_ev("gyro", "bias", 0.05)).apply(25, _sample(25))
    assert s.imu[3:] == pytest.approx((0.06, 0.07, 0.08)) and s.imu[:3] == _sample(25).imu[:3]
    s = _injector(_ev("accel", "bias", (0.0, 1.0, 0.0))).apply(25, _sample(25))
    assert s.imu[:3] == pytest.approx((0.1, 1.2, -9.8))
    s = _injector(_ev("mag", "nan")).apply(25, _sample(25))
    assert all(math.isnan(v) for v in s.mag) and s.imu == _sample(25).imu
    s = _injector(_ev("baro", "absurd")).apply(25, _sample(25))
    assert s.baro[0] == 1e6 and s.baro[2] < -1e4  # the altitude of that pressure, consistently absurd
    s = _injector(_ev("baro", "bias", 12.0)).apply(25, _sample(25))
    assert s.baro[0] == 101312.0 and s.baro[2] == pytest.approx(pressure_to_altitude_m(101312.0))  # consistent
    s = _injector(_ev("sonar", "nan")).apply(25, _sample(25))
    assert s.sonar == (SONAR_UNKNOWN_M, True)  # DISTANCE_SENSOR's uint16 cannot carry NaN: 65535 cm
    s = _injector(_ev("sonar", "out_of_range")).apply(25, _sample(25))
    assert s.sonar == (4.0, False)
    s = _injector(_ev("flow", "out_of_range")).apply(25, _sample(25))
    assert s.flow[3] == 0
    s = _injector(_ev("flow", "outlier", 2.5)).apply(25, _sample(25))
    assert s.flow[:2] == (2.5, 2.5)
    outs = [_injector(_ev("sonar", "outlier")).apply(25, _sample(25)).sonar for _ in range(3)]
    assert all(0.05 <= d <= 4.0 and ok for d, ok in outs)
    assert outs[0] == outs[1]  # seeded: the same injector seed, the same outlier


def test_freeze_repeats_the_last_sample_before_the_event():
    f = _injector(_ev("gyro", "freeze"), _ev("baro", "freeze"))
    before = _sample(19, imu=(0.1, 0.2, -9.8, 0.5, 0.6, 0.7), baro=(101000.0, 15.0, 2.7))
    f.apply(19, before)
    for k in (20, 30, 39):
        s = f.apply(k, _sample(k, baro=None if k % 4 else (101300.0, 15.0, 0.2)))
        assert s.imu[3:] == (0.5, 0.6, 0.7) and s.imu[:3] == (0.1, 0.2, -9.8)
        assert s.baro is None if k % 4 else s.baro[0] == 101000.0
    assert f.apply(40, _sample(40)).imu[3:] == (0.01, 0.02, 0.03)


def test_no_events_no_injector_and_the_world_streams_do_not_move():
    cfg = load_config("hover-short")
    assert Simulator(cfg).sensor_faults is None
    late = load_config("hover-short", overrides=[
        "faults.sensors=[{t_s: 100, duration_s: 1, sensor: sonar, kind: outlier}]"])
    a, b = Simulator(cfg), Simulator(late)
    assert b.sensor_faults is not None
    for _ in range(400):
        assert a.sample() == b.sample()
        a.step((0.5, 0.5, 0.5, 0.5), True)
        b.step((0.5, 0.5, 0.5, 0.5), True)


def test_nan_absurd_and_dropouts_survive_the_mavlink_encoding():
    """pymavlink packs float32 NaN as is: what HIL_SENSOR / OPTICAL_FLOW carry, HilLink hands on; a dropout of
    the gyro clears its fields_updated bits and arrives as NaN (no sample); the sonar's NaN is 65535 cm."""
    cfg = load_config("hover-short", overrides=[
        "faults.sensors=[{t_s: 0, duration_s: 1, sensor: accel, kind: nan},"
        " {t_s: 0, duration_s: 1, sensor: gyro, kind: dropout}, {t_s: 0, duration_s: 1, sensor: mag, kind: dropout},"
        " {t_s: 0, duration_s: 1, sensor: baro, kind: absurd}, {t_s: 0, duration_s: 1, sensor: sonar, kind: nan},"
        " {t_s: 0, duration_s: 1, sensor: flow, kind: nan}]"])
    sim = Simulator(cfg)
    data = sim.encode(new_mav(1, mavlink.MAV_COMP_ID_IMU), sim.sample())
    hil = HilLink("127.0.0.1", 0, 1, lockstep=True)
    try:
        step = hil._handle(data, ("127.0.0.1", 9))
    finally:
        hil.close()
    assert step is not None
    assert all(math.isnan(v) for v in step.accel) and all(math.isnan(v) for v in step.gyro)
    assert step.mag is None
    assert step.pressure_pa == pytest.approx(1e6)
    assert step.sonar == (655.35, False)  # beyond max_distance: invalid
    assert math.isnan(step.flow[0]) and math.isnan(step.flow[1])


# ---------------------------------------------------------------------------------------------------- estimator


def test_gyro_bias_step_is_absorbed_by_the_bias_state():
    """A 0.05 rad/s step on every gyro axis at 3 s of hover: the attitude error stays bounded and the filter's
    bias estimate moves by the step (the simulator's own bias walks too: compared with its change)."""
    step = 0.05
    cfg = load_config("hover-short", overrides=[
        "scenario.duration_s=23", f"faults.sensors=[{{t_s: 3, duration_s: 100, sensor: gyro, kind: bias, "
        f"value: {step}}}]"])
    worst = 0.0
    b0 = None
    for sim, ap in _fly_in_process(cfg, 23.0, every=10):
        t = sim.t_s
        if b0 is None and t >= 2.9:
            b0 = (ap.estimator.gyro_bias_rad_s, sim.imu.gyro_bias_rad_s)
        if t > 1.0:
            roll, pitch, yaw = _euler(sim.plant.state[6:10])
            e = ap.est
            worst = max(worst, abs(e.phi_rad - roll), abs(e.theta_rad - pitch),
                        abs((e.psi_rad - yaw + math.pi) % (2 * math.pi) - math.pi))
    moved = [ap.estimator.gyro_bias_rad_s[i] - b0[0][i] - (sim.imu.gyro_bias_rad_s[i] - b0[1][i]) for i in range(3)]
    assert worst < 0.1, f"attitude error {worst:.3f} rad"
    assert moved == pytest.approx([step] * 3, abs=0.006), moved
    assert abs(ap.est.z_m - 0.5) < 0.05 and ap.state == FlightState.MISSION


def test_mag_and_flow_dropouts_are_reported_and_a_short_gyro_freeze_is_flown_through():
    """Documents the limits too: a frozen gyro (plausible values) is not detected; in hover for 0.5 s it does
    no harm. Mag and flow dropouts are reported lost and back, and nothing trips a failsafe."""
    cfg = load_config("hover-short", overrides=[
        "faults.sensors=[{t_s: 3, duration_s: 1, sensor: mag, kind: dropout},"
        " {t_s: 4.5, duration_s: 1, sensor: flow, kind: dropout},"
        " {t_s: 6, duration_s: 0.5, sensor: gyro, kind: freeze}]"])
    events, worst = [], 0.0
    for sim, ap in _fly_in_process(cfg, 8.0):
        events += [(round(sim.t_s, 3), e.text) for e in ap.events]
        ap.events.clear()
        if sim.t_s > 2.5:
            worst = max(worst, abs(-sim.plant.state[2] - 0.5))
    texts = [e for _, e in events]
    assert texts[2:] == ["Mag lost", "Mag back", "Flow lost", "Flow back"], events
    assert worst < 0.03 and ap.state == FlightState.MISSION
    assert ap.health.counts["health_imu_lost"] == 0


# ---------------------------------------------------------------------------------------------------- flights


def test_sonar_dropout_coasts_on_baro_and_accel_and_is_reported(tmp_path):
    tel, stats, texts = _fly_faults(tmp_path, ["{t_s: 4, duration_s: 2, sensor: sonar, kind: dropout}"])
    t, z = tel["t_s"], tel["true_z_m"]
    during = (t >= 4.0) & (t < 6.5)
    err = np.max(np.abs(z[during] - 0.5))
    assert err < 0.05, f"altitude error {err:.3f} m during the dropout"
    assert np.max(np.abs(tel["est_z_m"][during] - z[during])) < 0.05
    assert "Sonar lost" in texts and "Sonar back" in texts
    assert texts.index("Sonar lost") < texts.index("Sonar back")
    assert stats["health_sonar_lost"] == 1 and stats["sonar_resets"] == 0
    assert not [x for x in texts if "failsafe" in x.lower()]


def _sys_status_health(tlog: Path) -> list[tuple[float, int]]:
    """(vehicle time s, SYS_STATUS onboard_control_sensors_health) through a tlog, the time taken from the
    ATTITUDE before each SYS_STATUS."""
    mlog = mavutil.mavlink_connection(str(tlog))
    t_s, out = None, []
    while (m := mlog.recv_match(type=["ATTITUDE", "SYS_STATUS"])) is not None:
        if m.get_type() == "ATTITUDE":
            t_s = m.time_boot_ms * 1e-3
        elif t_s is not None:
            out.append((t_s, m.onboard_control_sensors_health))
    return out


def test_a_sensor_delivering_nan_shows_unhealthy_in_sys_status_and_recovers(tmp_path):
    """What a ground station's sensor panel shows (QGC: "all sensors healthy"): the barometer sending NaN from
    3 to 6 s is present but unhealthy in SYS_STATUS from sensor_timeout_s after its last good sample until it
    is back; the IMU stays healthy throughout."""
    proc, result = fly(tmp_path, "--scenario", "hover-short",
                       *_faults("{t_s: 3, duration_s: 3, sensor: baro, kind: nan}"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = _sys_status_health(Path(result["run_dir"]) / "flight.tlog")
    baro, gyro = mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    before = [h for t, h in rows if 1.0 <= t < 2.9]
    during = [h for t, h in rows if 3.4 <= t < 5.9]
    after = [h for t, h in rows if 6.5 <= t < 7.5]  # (the last one may come from the idle path after the end)
    assert before and during and after, rows
    assert all(h & baro for h in before) and all(h & baro for h in after)
    assert not any(h & baro for h in during)
    assert all(h & gyro for t, h in rows if 1.0 <= t < 7.5)


def test_sonar_outliers_and_out_of_range_are_gated_and_counted(tmp_path):
    """A 1 s burst of random in-range outliers (reported valid), then 0.3 s without an echo: rejected by the gate
    (the lock-out does not re-anchor on outliers that disagree with each other), flagged invalid, altitude held."""
    tel, stats, texts = _fly_faults(tmp_path, [
        "{t_s: 3, duration_s: 1, sensor: sonar, kind: outlier}",
        "{t_s: 5, duration_s: 0.3, sensor: sonar, kind: out_of_range}"])
    t, z = tel["t_s"], tel["true_z_m"]
    after = t >= 2.5
    err = np.max(np.abs(z[after] - 0.5))
    assert err < 0.05, f"altitude error {err:.3f} m"
    assert stats["sonar_rejected"] >= 40, stats  # of the 50 outliers (a few land inside the gate by chance)
    assert stats["sonar_invalid"] >= 15, stats  # the 15 no-echo samples (and the take-off's below-range ones)
    assert stats["sonar_resets"] == 0, stats
    assert "Sonar lost" in texts


def test_nan_and_absurd_samples_for_a_few_steps_are_rejected_and_the_flight_goes_on(tmp_path):
    tel, stats, texts = _fly_faults(tmp_path, [
        "{t_s: 3.0, duration_s: 0.05, sensor: gyro, kind: nan}",
        "{t_s: 3.5, duration_s: 0.05, sensor: accel, kind: absurd}",
        "{t_s: 4.0, duration_s: 0.05, sensor: mag, kind: nan}",
        "{t_s: 4.5, duration_s: 0.1, sensor: baro, kind: nan}",
        "{t_s: 5.0, duration_s: 0.1, sensor: flow, kind: absurd}",
        "{t_s: 5.5, duration_s: 0.1, sensor: sonar, kind: absurd}"])
    assert stats["gyro_rejected"] == 10 and stats["accel_rejected"] == 10, stats
    assert stats["mag_rejected"] == 10 and stats["baro_invalid"] == 5, stats
    assert stats["flow_rejected"] == 5 and stats["sonar_invalid"] >= 5, stats
    assert stats["health_imu_bad"] >= 20 and stats["health_imu_lost"] == 0, stats
    t, z = tel["t_s"], tel["true_z_m"]
    after = t >= 2.5
    assert np.max(np.abs(z[after] - 0.5)) < 0.05
    for col in ("est_z_m", "est_phi_rad", "est_theta_rad", "est_psi_rad", "est_p_rad_s"):
        assert np.all(np.isfinite(tel[col])), col
    assert np.all(tel["state"] == float(FlightState.MISSION))
    assert not [x for x in texts if "failsafe" in x.lower() or "IMU" in x]


def test_imu_nan_beyond_the_timeout_with_action_cut_stops_the_motors(tmp_path):
    tel, stats, texts = _fly_faults(tmp_path, ["{t_s: 3, duration_s: 3, sensor: gyro, kind: nan}"],
                                    "--set", "controller.failsafe.sensor_action=cut", duration=6.0)
    assert "IMU lost" in texts and "IMU invalid: failsafe cut" in texts
    t = tel["t_s"]
    cut = t[np.argmax(tel["state"] == float(FlightState.DISARMED))]
    assert cut == pytest.approx(3.195, abs=0.006)  # last good sample 2.995 s + 0.2 s
    after = t >= cut + 0.01
    for i in range(1, 5):
        assert np.all(tel[f"w{i}_rad_s"][after] == 0.0)
    assert tel["true_on_ground"][-1] == 1.0 and stats["health_imu_lost"] == 1


def test_imu_nan_beyond_the_timeout_with_action_land_descends_open_loop_and_disarms(tmp_path):
    tel, stats, texts = _fly_faults(tmp_path, ["{t_s: 3, duration_s: 5, sensor: gyro, kind: nan}"], duration=6.0)
    fs = [x for x in texts if x.startswith("IMU invalid: failsafe land, open loop")]
    assert fs and len(fs[0]) <= 50, texts  # one STATUSTEXT, not chunked
    assert "Failsafe: motors off" in texts and texts.index(fs[0]) < texts.index("Failsafe: motors off")
    t, z, st = tel["t_s"], tel["true_z_m"], tel["state"]
    assert st[np.argmax(t >= 3.2)] == float(FlightState.FAILSAFE)
    off = t[np.argmax(st == float(FlightState.DISARMED))]
    assert 3.5 < off < 5.5, off
    descent = (t >= 3.2) & (t < off)
    ground = t[np.argmax((t > 3.2) & (tel["true_on_ground"] == 1.0))]
    assert ground < off, "motors off before touchdown"
    # level: open loop, equal motor speeds; a bounded touchdown speed
    assert np.max(np.abs(tel["true_phi_rad"][descent])) < 0.15 and np.max(np.abs(tel["true_theta_rad"][descent])) < 0.15
    assert np.min(tel["true_vz_m_s"][descent]) > -1.5
    assert np.all(tel["w1_rad_s"][descent] == tel["w3_rad_s"][descent])
    assert np.all(tel["w1_rad_s"][t > off + 0.01] == 0.0) and z[-1] == pytest.approx(0.0, abs=0.02)


def test_altitude_sensors_lost_lands_on_the_inertial_estimate(tmp_path):
    tel, stats, texts = _fly_faults(tmp_path, ["{t_s: 3, duration_s: 10, sensor: sonar, kind: dropout}",
                                               "{t_s: 3, duration_s: 10, sensor: baro, kind: nan}"])
    assert "Altitude sensors lost: failsafe land" in texts and "Landed" in texts
    t, st = tel["t_s"], tel["state"]
    assert st[np.argmax(t >= 3.2)] == float(FlightState.FAILSAFE)
    assert st[-1] == float(FlightState.DISARMED) and tel["true_on_ground"][-1] == 1.0
    assert np.min(tel["true_vz_m_s"][t >= 3.0]) > -0.8  # the closed-loop ramp, not a fall


# ---------------------------------------------------------------------------------------------------- real time


def test_total_loss_of_sensor_datagrams_in_real_time_cuts_the_motors(tmp_path):
    """The simulator stops (its --duration ends) with the vehicle in the air: the controller's idle path, on the
    wall clock (0.5 s at least, whatever sensor_timeout_s), trips the sensor failsafe (action cut) and says so;
    its HEARTBEAT then shows it disarmed."""
    hil, gcs, api = free_udp_port(), free_udp_port(), free_udp_port()
    cfg = load_config("hover-short", overrides=[
        f"links.hil_port={hil}", f"links.gcs_port={gcs}", f"links.api_port={api}",
        f"links.onboard_port={free_udp_port()}", "run.mode=realtime",
        "controller.failsafe.sensor_action=cut"])
    cfg_path = tmp_path / "config.yaml"
    dump_config(cfg, cfg_path)
    gcs_conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs}", source_system=250)
    ctrl = subprocess.Popen([sys.executable, "-m", "asmc_link.onboard", "--config", str(cfg_path)],
                            stderr=open(tmp_path / "controller.log", "w"))
    sim = None
    try:
        deadline = time.monotonic() + 30
        while "asmc-controller:" not in (tmp_path / "controller.log").read_text():
            assert ctrl.poll() is None and time.monotonic() < deadline
            time.sleep(0.02)
        sim = subprocess.Popen([sys.executable, "-m", "sitl", "--config", str(cfg_path), "--duration", "1.0"],
                               stderr=open(tmp_path / "sitl.log", "w"))
        texts = []
        deadline = time.monotonic() + 30
        while not any("failsafe cut" in x for x in texts):
            assert time.monotonic() < deadline, texts
            m = gcs_conn.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
            if m is not None:
                texts.append(m.text)
        assert sim.wait(timeout=10) == 0
        fs = [x for x in texts if x.startswith("No sensor data for") and x.endswith(": failsafe cut")]
        assert fs, texts
        silent_s = float(fs[0].split(" for ")[1].split(" s")[0])
        assert 0.5 <= silent_s < 2.0, fs  # not before HIL_SILENCE_MIN_S of wall time, and soon after it
        while True:  # the next heartbeat after it: disarmed
            hb = gcs_conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0)
            assert hb is not None
            if hb.get_srcSystem() == 1:
                break
        assert not hb.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        if sim is not None and sim.poll() is None:
            sim.kill()
        ctrl.send_signal(signal.SIGTERM)
        ctrl.wait(timeout=10)
        gcs_conn.close()
