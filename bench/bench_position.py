"""Cost per 5 ms tick of the navigation outer loop (issue #10): the horizontal position KF (predict with the
rotated specific force; flow and mocap updates) and the position controller, on synthetic inputs, median of
many ticks; beside it the existing controller tick (estimator + ASMC + mixer, in process) it adds to, against
the whole tick's 50 us target. Prints JSON. Run: python bench/bench_position.py [--ticks N]"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from asmc_link.common.config import load_config
from asmc_link.common.geometry import dcm_from_quat, quat_from_euler
from asmc_link.onboard.control.position import PositionController, PositionGains, PositionSetpoint
from asmc_link.onboard.estimation.position import PositionEstimator, accel_from_dcm, flow_to_world_dcm


def bench_position(cfg, ticks: int) -> dict:
    est = PositionEstimator.from_config(cfg)
    ctl = PositionController(PositionGains.from_config(cfg))
    dt = est.dt
    sp = PositionSetpoint(0.3, -0.2, 0.5, 0.1)
    perf = time.perf_counter
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((ticks, 4)).tolist()
    # the attitude filter's rotation matrix R (body -> NED, row-major) is an input of the loop, not its cost
    rs = [dcm_from_quat(*quat_from_euler(0.05 * math.sin(k * dt), -0.04 * math.cos(k * dt), 0.1))
          for k in range(ticks)]
    total, predict, flow, mocap, control = [], [], [], [], []
    for k in range(ticks):
        psi = 0.1
        n = noise[k]
        r = rs[k]
        t0 = perf()
        est.predict(*accel_from_dcm(r, 0.1 * n[0], 0.1 * n[1], -9.81))
        t1 = perf()
        if k % 4 == 0:  # flow at 50 Hz
            est.update_flow(*flow_to_world_dcm(r, 0.05 * n[2], 0.05 * n[3], 0.0))
        t2 = perf()
        if k % 2 == 0:  # mocap at 100 Hz
            est.update_mocap(0.001 * n[2], 0.001 * n[3], est.t_s - 0.01)
        t3 = perf()
        ctl.step(est.pn, est.pe, est.vn, est.ve, psi, sp, dt)
        t4 = perf()
        total.append(t4 - t0)
        predict.append(t1 - t0)
        if k % 4 == 0:
            flow.append(t2 - t1)
        if k % 2 == 0:
            mocap.append(t3 - t2)
        control.append(t4 - t3)

    def med(x):
        return float(np.median(np.array(x[len(x) // 10:]) * 1e6))

    return {"ticks": ticks, "position_loop_median_us": med(total),
            "position_loop_p99_us": float(np.percentile(np.array(total[ticks // 10:]) * 1e6, 99)),
            "predict_with_attitude_median_us": med(predict), "flow_update_median_us": med(flow),
            "mocap_update_median_us": med(mocap), "controller_median_us": med(control)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=200_000)
    ap.add_argument("--no-baseline", action="store_true", help="skip the in-process controller tick")
    args = ap.parse_args()
    cfg = load_config("hover-short")
    out: dict = {"benchmark": "position_loop_tick", **bench_position(cfg, args.ticks)}
    if not args.no_baseline:
        from gcs.session.inprocess import fly_in_process

        _, ticks, _ = fly_in_process(cfg, 8.0)
        base = float(np.median(np.array(ticks[200:]) * 1e6))
        out["controller_tick_median_us"] = base
        out["controller_plus_position_median_us"] = base + out["position_loop_median_us"]
    out["target"] = {"whole_tick_median_us_max": 50}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
