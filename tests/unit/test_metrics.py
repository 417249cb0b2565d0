"""Metrics on hand-computed arrays."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from gcs.analysis.metrics import compute_metrics, paper_table4, wrap_pi

DT = 0.01
T = np.arange(1000) * DT  # 10 s


def test_constant_error():
    ref = {"z": np.full(T.size, 1.1)}
    meas = {"z": np.full(T.size, 1.0)}
    m = compute_metrics(T, ref, meas, {}, DT)["full"]["z"]
    assert m["iae"] == pytest.approx(1.0)
    assert m["ise"] == pytest.approx(0.1)
    assert m["rmse"] == pytest.approx(0.1)
    assert m["max_abs_e"] == pytest.approx(0.1)


def test_sign_of_error_and_effort():
    ref = {"z": np.zeros(T.size)}
    meas = {"z": np.where(T < 5.0, 0.2, -0.2)}  # e = -0.2 then +0.2
    u = {"z": np.where(T < 5.0, 1.0, -0.5)}
    m = compute_metrics(T, ref, meas, u, DT)["full"]["z"]
    assert m["rmse"] == pytest.approx(0.2)
    assert m["iae"] == pytest.approx(2.0)
    assert m["ise"] == pytest.approx(0.4)
    assert m["cse"] == pytest.approx(500 * 1.0 * DT + 500 * 0.25 * DT)  # 6.25
    assert m["csa"] == pytest.approx(0.75)
    assert m["ce"] == pytest.approx(500 * 1.0 * DT + 500 * 0.5 * DT)  # 7.5


def test_attitude_is_the_sum_of_phi_theta_psi():
    ref = {c: np.zeros(T.size) for c in ("z", "phi", "theta", "psi")}
    meas = {"z": np.zeros(T.size), "phi": np.full(T.size, 0.1), "theta": np.full(T.size, -0.2),
            "psi": np.full(T.size, 0.3)}
    r = compute_metrics(T, ref, meas, None, DT)["full"]
    att = r["attitude"]
    assert att["rmse"] == pytest.approx(0.6)
    assert att["iae"] == pytest.approx(6.0)
    assert att["ise"] == pytest.approx(10 * (0.01 + 0.04 + 0.09))
    assert att["channels"] == ["phi", "theta", "psi"]
    assert r["z"]["rmse"] == 0.0
    assert "cse" not in r["z"]  # no u given


def test_yaw_error_wrapped():
    ref = {"psi": np.full(T.size, math.radians(179.0)), "phi": np.full(T.size, math.radians(179.0))}
    meas = {"psi": np.full(T.size, math.radians(-179.0)), "phi": np.full(T.size, math.radians(-179.0))}
    r = compute_metrics(T, ref, meas, None, DT)["full"]
    assert r["psi"]["rmse"] == pytest.approx(math.radians(2.0))  # 358 deg wraps to -2 deg
    assert r["phi"]["rmse"] == pytest.approx(math.radians(358.0))  # only yaw is an unbounded angle
    assert wrap_pi(np.array([3 * math.pi / 2]))[0] == pytest.approx(-math.pi / 2)
    assert abs(wrap_pi(np.array([2 * math.pi]))[0]) < 1e-12


def test_window_and_segments_and_json():
    ref = {"z": np.where(T < 4.0, 0.5, 1.0)}
    meas = {"z": np.where(T < 2.0, 0.0, ref["z"])}  # error 0.5 for 2 s, then tracked
    u = {"z": np.ones(T.size)}
    m = compute_metrics(T, ref, meas, u, DT, t_start_s=2.0, change_times=[4.0])
    assert m["full"]["z"]["iae"] == pytest.approx(1.0)
    assert m["window"]["z"]["iae"] == 0.0 and m["window"]["samples"] == 800
    assert m["window"]["z"]["csa"] == 1.0 and m["window"]["z"]["ce"] == pytest.approx(8.0)
    seg = m["segments"]["z"]
    assert [(s["t0_s"], s["t1_s"]) for s in seg] == [(0.0, 4.0), (4.0, pytest.approx(10.0))]
    assert seg[0]["iae"] == pytest.approx(1.0) and seg[1]["iae"] == 0.0
    assert m["samples"] == 1000 and m["dt_s"] == DT
    json.loads(json.dumps(m, allow_nan=False))
    # per-channel change times, and dt inferred from t_s
    m2 = compute_metrics(T, ref, meas, u, None, change_times={"z": [4.0]})
    assert m2["dt_s"] == pytest.approx(DT) and len(m2["segments"]["z"]) == 2


def test_non_finite_becomes_none_and_empty_window():
    meas = {"z": np.where(T < 1.0, np.nan, 0.0)}
    m = compute_metrics(T, {"z": np.zeros(T.size)}, meas, None, DT, t_start_s=100.0)
    assert m["full"]["z"]["rmse"] is None
    assert m["window"]["z"] == {"rmse": None, "iae": None, "ise": None, "max_abs_e": None}
    json.dumps(m, allow_nan=False)


def test_length_mismatch_is_an_error():
    with pytest.raises(ValueError):
        compute_metrics(T, {"z": np.zeros(5)}, {"z": np.zeros(T.size)}, None, DT)


def test_paper_table4():
    t = paper_table4()
    assert set(t) == {"asmc", "smc", "ref13"}
    assert t["asmc"]["z"] == {"rmse": 0.0045, "iae": 4.1315, "ise": 0.0861}
    assert t["smc"]["attitude"]["iae"] == 70.2531
    assert t["ref13"]["z"]["iae"] == 12.2090
    # the paper's ranking: ASMC < SMC < [13] on every number
    for ch in ("z", "attitude"):
        for k in ("rmse", "iae", "ise"):
            assert t["asmc"][ch][k] < t["smc"][ch][k] < t["ref13"][ch][k]
    t["asmc"]["z"]["rmse"] = 0.0  # a copy
    assert paper_table4()["asmc"]["z"]["rmse"] == 0.0045
