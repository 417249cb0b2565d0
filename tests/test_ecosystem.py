"""The everyday ecosystem (issue #14): tlogs on the vehicle's clock, the CLI's small habits, sim's logs, MCAP
export and the live Foxglove server. Each test goes through the real processes where the feature crosses them."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

from conftest import fly

from asmc_link.common.mavio import mavlink, new_mav, pack
from gcs.station.record import RawTlogWriter
from gcs.station.recorder import TlogWriter, VehicleClock, vehicle_time_us


def tlog_span(tlog: Path) -> tuple[int, float, set[str]]:
    """pymavlink's mavlogdump.py (the script in the venv's bin) on a tlog: (exit status, seconds between the
    first and the last record's timestamp, message types)."""
    script = Path(sys.executable).with_name("mavlogdump.py")
    proc = subprocess.run([sys.executable, str(script), "--format", "json", "--no-bad-data", str(tlog)],
                          capture_output=True, text=True, timeout=120)
    stamps, types = [], set()
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            m = json.loads(line)
            stamps.append(m["meta"]["timestamp"])
            types.add(m["meta"]["type"])
    return proc.returncode, (max(stamps) - min(stamps)) if stamps else 0.0, types


# ---- 1. the tlog carries the vehicle's clock ---------------------------------------------------------------

def test_vehicle_clock_reads_the_frames_time_fields_and_stays_monotone():
    mav = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    att = pack(mav, mav.attitude_encode(1234, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))  # trailing zeros trimmed
    alt = pack(mav, mav.altitude_encode(5_000_001, 1.0, 1.0, 0.5, 0.5, 0.0, 0.0))
    hb = pack(mav, mav.heartbeat_encode(2, 0, 0, 0, 0))
    assert vehicle_time_us(att) == 1_234_000 and vehicle_time_us(alt) == 5_000_001 and vehicle_time_us(hb) is None
    c = VehicleClock(wall_start_s=1000.0)
    assert c.stamp_us(hb) == 1_000_000_000  # before any time: the session's wall start
    assert c.stamp_us(att) == 1_001_234_000
    assert c.stamp_us(hb) == 1_001_234_000  # no time of its own: the latest
    restarted = pack(mav, mav.attitude_encode(10, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert c.stamp_us(restarted) == 1_001_234_000  # the vehicle's clock went back: the log's does not
    later = pack(mav, mav.attitude_encode(1010, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert c.stamp_us(later) == 1_002_234_000


def test_both_tlog_writers_stamp_vehicle_time_when_asked(tmp_path):
    mav = new_mav(1, mavlink.MAV_COMP_ID_AUTOPILOT1)
    parser = new_mav(255, 190)
    raw, parsed = RawTlogWriter(tmp_path / "raw.tlog", "vehicle"), TlogWriter(tmp_path / "parsed.tlog", "vehicle")
    for t_ms in range(0, 10_001, 20):  # 10 s of vehicle time written in milliseconds of wall time
        frame = pack(mav, mav.attitude_encode(t_ms, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))
        raw.write_frame(frame, wall_us=int(time.time() * 1e6))
        parsed.write(parser.parse_char(frame))
    raw.close()
    parsed.close()
    for name in ("raw.tlog", "parsed.tlog"):
        status, span, _ = tlog_span(tmp_path / name)
        assert status == 0 and abs(span - 10.0) < 1e-3, (name, span)


def test_lockstep_tlog_spans_the_simulated_flight_and_realtime_clock_is_wall(tmp_path):
    """hover-short for 4 s in lockstep takes a fraction of a second of wall time; its tlog, read by
    mavlogdump.py, spans the 4 s flown (the controller streams from boot to the simulator's end), with the date
    of the session's start."""
    t0 = time.time()
    proc, result = fly(tmp_path, "--scenario", "hover-short", "--duration", "4", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    status, span, types = tlog_span(Path(result["run_dir"]) / "flight.tlog")
    assert status == 0 and "ATTITUDE" in types
    assert 3.5 < span < 4.5, span
    first = subprocess.run([sys.executable, str(Path(sys.executable).with_name("mavlogdump.py")), "--format",
                            "json", str(Path(result["run_dir"]) / "flight.tlog")], capture_output=True, text=True)
    stamp0 = json.loads(next(ln for ln in first.stdout.splitlines() if ln.startswith("{")))["meta"]["timestamp"]
    assert t0 - 1 < stamp0 < time.time()  # anchored at the session's wall start
