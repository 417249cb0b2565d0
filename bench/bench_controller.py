"""Controller cost per 5 ms tick (estimator + controller + mixer) over the paper's study, and estimation error
against ground truth in hover and over the study. Prints JSON. Run: python bench/bench_controller.py"""

from __future__ import annotations

import json
import math
import sys

import numpy as np  # noqa: E402

from asmc_link.common.config import load_config  # noqa: E402
from gcs.session.inprocess import fly_in_process  # noqa: E402


def euler(q):
    qw, qx, qy, qz = q
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def estimation_errors(rows, t_from: float = 1.0) -> dict:
    att, alt = [], []
    for t, st, est in rows:
        if t < t_from or est is None:
            continue
        r, p, y = euler(st[6:10])
        dy = (est.psi_rad - y + math.pi) % (2 * math.pi) - math.pi
        att.append(((est.phi_rad - r) ** 2 + (est.theta_rad - p) ** 2 + dy ** 2) / 3.0)
        alt.append((est.z_m + st[2]) ** 2)
    return {"attitude_rms_rad": math.sqrt(sum(att) / len(att)), "altitude_rms_m": math.sqrt(sum(alt) / len(alt))}


def main() -> int:
    out = {"benchmark": "controller_tick_and_estimation"}
    for scenario in ("paper-study", "hover-short"):
        cfg = load_config(scenario)
        dur = cfg["scenario"]["duration_s"]
        _, ticks, rows = fly_in_process(cfg, dur, record=True)
        us = np.array(ticks[200:]) * 1e6  # skip the first second (imports warming, filter start)
        entry = {"tick_median_us": float(np.median(us)), "tick_p99_us": float(np.percentile(us, 99)),
                 "ticks": len(us), **estimation_errors(rows)}
        out[scenario] = entry
    out["target"] = {"tick_median_us_max": 50}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
