"""Telemetry encoding and stream rates under absurd values and requests (issue 13): a real Autopilot, the real
Streams with an injected send and clock (the Wire of test_mavlink_commands), real pymavlink frames."""

from __future__ import annotations

import math

from asmc_link.common.binlog import BinLogWriter, read_binlog
from asmc_link.onboard.mavlink import streams as streams_mod
from asmc_link.onboard.mavlink.port import M
from asmc_link.onboard.mavlink.streams import DEFAULT_INTERVALS_US, MAX_STREAM_HZ, TELEMETRY_BUDGET_FPS, Streams
from tests.unit.test_mavlink_commands import STEP_US, Wire, commands_for, long, tick, vehicle


def _absurd_streams(wire: Wire, ap, **est_fields) -> Streams:
    """Streams over `ap` whose status shows a diverged controller (s_z 1e39, Pi NaN), NaN motors and an
    estimate with the given absurd fields."""
    def status():
        st = ap.status()
        out = st.out._replace(s=(1e39, -1e39, math.inf, 0.0), gain=(math.nan, 1e300, 0.0, 0.0))
        est = st.est._replace(**est_fields) if st.est is not None else None
        return st._replace(out=out, motors_norm=(math.nan, 1e39, -1e39, 0.5), est=est)
    from tests.unit.test_mavlink_commands import LinkCounts
    return Streams(wire.port, status, ap.prearm_ok, lambda: LinkCounts(0, 0, 0, 0, 0, 0), (47.0, 8.0, 400.0), 1)


def test_unencodable_values_are_clamped_or_dropped_and_counted_never_raised():
    ap = vehicle()
    wire = Wire()
    s = _absurd_streams(wire, ap, z_m=1e39, vz_m_s=math.nan, psi_rad=math.nan, phi_rad=-1e39)
    t_us = ap.status().t_us
    for _ in range(3):  # every stream, several times: never raises
        s.emit_due(t_us)
        for mid in DEFAULT_INTERVALS_US:
            s.build(mid, t_us)
        t_us += 1_000_000
    nvf = {m.name: m.value for m in wire.messages("NAMED_VALUE_FLOAT")}
    assert nvf["S_Z"] == streams_mod.FLT_MAX and nvf["S_PHI"] == -streams_mod.FLT_MAX
    assert nvf["S_THE"] == math.inf and math.isnan(nvf["PI_Z"]) and nvf["PI_PHI"] == streams_mod.FLT_MAX
    servo = wire.messages("SERVO_OUTPUT_RAW")[-1]
    assert (servo.servo1_raw, servo.servo2_raw, servo.servo3_raw, servo.servo4_raw) == (0, 65535, 0, 1500)
    att = wire.messages("ATTITUDE")[-1]
    assert att.roll == -streams_mod.FLT_MAX
    assert wire.messages("ALTITUDE")[-1].altitude_local == streams_mod.FLT_MAX
    assert wire.messages("HEARTBEAT") and wire.messages("SYS_STATUS")  # the rest still flows
    assert s.encode_clamped > 0 and s.encode_dropped > 0  # GLOBAL_POSITION_INT: NaN heading into an int
    warnings = [t for sev, t in wire.texts if sev == M.MAV_SEVERITY_WARNING and t.startswith("Telemetry:")]
    assert warnings and len(warnings) == len(set(warnings))  # once per message id, not per frame
    # SYS_STATUS errors_count4 carries them (and an onboard log's failures: streams.py, test_logging_faults.py)
    wire.clear()
    failures = s.encode_clamped + s.encode_dropped
    s.log_status = lambda: (False, 1)
    wire.sent.extend(s.build(M.MAVLINK_MSG_ID_SYS_STATUS, t_us))
    ss = wire.messages("SYS_STATUS")[-1]
    assert ss.errors_count4 == failures + 1 and failures > 0
    assert ss.onboard_control_sensors_enabled & M.MAV_SYS_STATUS_LOGGING
    assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_LOGGING


def test_a_real_controller_driven_to_overflow_keeps_streaming():
    """The issue's crash: ASMC_Z_LAM=1e9 took s_z past float32 in flight. Here the controller's own output is
    driven there by feeding it an estimate of 1e39 m and the streams encode whatever it makes."""
    ap = vehicle()
    wire = Wire()
    from tests.unit.test_mavlink_commands import streams_for
    s = streams_for(wire, ap)
    ap.est = ap.est._replace(z_m=1e39) if ap.est is not None else None
    st = ap.status()
    assert st.est is not None and st.est.z_m == 1e39
    for mid in DEFAULT_INTERVALS_US:
        wire.sent.extend(s.build(mid, st.t_us))
    assert wire.messages("ALTITUDE")[-1].altitude_local == streams_mod.FLT_MAX
    assert s.encode_clamped > 0


def _frames_per_s(wire: Wire, s: Streams, ap, seconds: float = 2.0) -> float:
    """Frames sent per second of vehicle time by the schedule, at the control rate."""
    wire.clear()
    t_us = ap.status().t_us
    n_steps = int(seconds * 1e6 / STEP_US)
    for _ in range(n_steps):
        t_us += STEP_US
        if t_us >= s.next_us:
            s.emit_due(t_us)
    return len(wire.messages()) / seconds


def test_one_microsecond_on_every_stream_is_capped_and_acked_with_the_granted_interval():
    ap = vehicle()
    tick(ap, 3)
    wire = Wire()
    proto = commands_for(wire, ap)
    s = proto.streams
    base = _frames_per_s(wire, s, ap)
    assert 250 < base < 400  # the defaults (~314 frames/s)
    acks = []
    for mid in DEFAULT_INTERVALS_US:
        wire.clear()
        proto.on_command_long(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid), 1.0))
        (a,) = wire.messages("COMMAND_ACK")
        acks.append((mid, a.result, a.result_param2))
        if a.result == M.MAV_RESULT_ACCEPTED:
            (iv,) = wire.messages("MESSAGE_INTERVAL")
            assert iv.message_id == mid and iv.interval_us == a.result_param2 == s.intervals_us[mid]
            assert a.result_param2 >= 1e6 / MAX_STREAM_HZ  # never faster than one per control step
    assert all(r == M.MAV_RESULT_ACCEPTED for _, r, _ in acks[:4])
    rate = _frames_per_s(wire, s, ap)
    assert rate <= TELEMETRY_BUDGET_FPS * 1.02, rate  # before the cap: ~6200 frames/s
    assert rate > base
    # GET_MESSAGE_INTERVAL tells the truth
    wire.clear()
    proto.on_command_long(long(M.MAV_CMD_GET_MESSAGE_INTERVAL, float(M.MAVLINK_MSG_ID_ATTITUDE)))
    (iv,) = wire.messages("MESSAGE_INTERVAL")
    assert iv.interval_us == s.intervals_us[M.MAVLINK_MSG_ID_ATTITUDE] >= 5000
    # back to the defaults: the budget is freed again
    for mid in DEFAULT_INTERVALS_US:
        proto.on_command_long(long(M.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid), 0.0))
    assert s.intervals_us == DEFAULT_INTERVALS_US
    assert abs(_frames_per_s(wire, s, ap) - base) < 5


def test_a_log_on_a_full_disk_is_counted_and_never_raises(tmp_path, capsys):
    w = BinLogWriter("/dev/full", ["t_s", "x"], flush_rows=2, who="test")
    for i in range(10):
        w.write_row((i * 0.005, 1.0))
    w.close()
    assert w.failed and w.error is not None and w.error.errno == 28
    assert w.as_dict() == {"log_rows": 10, "log_rows_lost": 10, "log_errors": 1}
    assert capsys.readouterr().err.count("cannot write the log /dev/full") == 1
    ok = BinLogWriter(tmp_path / "a.bin", ["t_s", "x"], flush_rows=2)
    for i in range(5):
        ok.write_row((i * 0.005, 2.0))
    ok.close()
    assert not ok.failed and list(read_binlog(tmp_path / "a.bin")["x"]) == [2.0] * 5
    bad = BinLogWriter(tmp_path / "no" / "dir.bin", ["t_s"])  # cannot even open
    bad.write_row((0.0,))
    bad.close()
    assert bad.failed and bad.rows_lost == 1
