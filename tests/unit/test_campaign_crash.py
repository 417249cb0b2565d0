"""An in-process campaign flight stops at its crash (gcs/campaign/flight.py, issue 15 item 4): a wide tuning space
does not fly out the whole duration of a tumbling vehicle, and the row keeps the same metrics keys."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from asmc_link.common.binlog import read_binlog
from gcs.campaign.flight import CRASH_TILT_RAD, METRIC_COLUMNS, TOUCH_AFTER_S, crash_reason, fly_flight
from gcs.campaign.spec import Flight

DURATION_S = 8.0


def in_process(*sets: str) -> Flight:
    return Flight("hover-short", "asmc", 1, 0, (), tuple(sets), DURATION_S, "in-process")


def test_crash_reason_is_the_classify_criteria():
    assert crash_reason(0.0, 0.0, 0.5, None) is None
    assert crash_reason(-CRASH_TILT_RAD, 0.0, 0.5, None) == f"tilt {CRASH_TILT_RAD:.2f} rad >= {CRASH_TILT_RAD}"
    assert crash_reason(0.0, CRASH_TILT_RAD * 1.01, 0.5, 1.0) is not None
    assert crash_reason(0.0, 0.0, 0.0, None) is None  # on the ground before the mission: take-off
    assert crash_reason(0.0, 0.0, 0.0, TOUCH_AFTER_S * 0.99) is None
    assert crash_reason(0.0, 0.0, 0.0, TOUCH_AFTER_S) == "touched the ground in the mission"


def test_a_crashing_flight_stops_at_the_crash_with_the_same_metrics_keys(tmp_path: Path):
    ok = fly_flight(in_process(), str(tmp_path))
    bad = fly_flight(in_process("disturbance.channels.phi.amplitude=100"), str(tmp_path))
    assert ok["outcome"] == "complete" and ok["status"] == 0
    assert bad["outcome"] == "crashed" and bad["status"] == 0
    assert bad["reason"].startswith("tilt ") and bad["reason"].endswith(f">= {CRASH_TILT_RAD}")
    assert set(bad["metrics"]) == set(ok["metrics"]) == {*METRIC_COLUMNS}
    assert all(np.isfinite(bad["metrics"][m]) for m in ("z_rmse", "attitude_rmse", "attitude_iae", "z_cse"))
    # the flight ended at the crash: the truth log stops there, and its last attitude is past the limit
    truth = read_binlog(Path(bad["run_dir"]) / "sim.bin")
    full = read_binlog(Path(ok["run_dir"]) / "sim.bin")
    assert full["t_s"][-1] == pytest.approx(DURATION_S)
    assert truth["t_s"][-1] < DURATION_S - 1.0
    qw, qx, qy, qz = (float(truth[k][-1]) for k in ("qw", "qx", "qy", "qz"))
    roll = np.arctan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = np.arcsin(np.clip(2 * (qw * qy - qz * qx), -1, 1))
    assert max(abs(roll), abs(pitch)) >= CRASH_TILT_RAD
    outcome = json.loads((Path(bad["run_dir"]) / "outcome.json").read_text())
    assert outcome["complete"] is False and outcome["ended_by"] == f"crash: {bad['reason']}"
    assert json.loads((Path(ok["run_dir"]) / "outcome.json").read_text())["complete"] is True
