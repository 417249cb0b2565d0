"""How well the vehicle holds a horizontal position (issue 10): with motion capture, and on optical flow alone
(dead reckoning), in calm air and in the free-flight-hover scenario's drag and wind. Flown in one process (the
same Simulator and Autopilot objects as the real processes, gcs/session/inprocess.py): arm, take off to 0.5 m,
hold; the horizontal distance of the true position from the point where the takeoff started, over the hold
(after the takeoff), from ground truth. Without mocap the hold flies on the flow's dead reckoning (the position
filter's velocity from the flow, its position the integral). Per run also: the estimated velocity's error against the
truth (RMS and the norm of its mean: the flow's bias) and the dead-reckoned position's error at the end.
The ablation cases (flow only) show where the drift came from: `altitude` flies the paper's attitude/altitude mode
from the end of the takeoff (no position loop: what the vehicle did without mocap before), `kp_pos_1_s=0` the loop
with velocity feedback alone (the position is not fed back). Prints JSON.
Run: python bench/position_hold.py [--hold-s 30] [--seeds 1,2,3]"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from asmc_link.common.config import load_config  # noqa: E402
from asmc_link.common.protocol import FlightState  # noqa: E402
from asmc_link.onboard.autopilot import Autopilot  # noqa: E402
from gcs.session.inprocess import to_step  # noqa: E402
from sitl.sim import Simulator  # noqa: E402

FLOW = "sensors.mocap.enabled=false"
VEL_ONLY = "controller.position.kp_pos_1_s=0"
CASES = {  # name: (scenario, overrides, mode flown after the takeoff)
    "calm, mocap": ("hover-short", ["sensors.mocap.enabled=true"], "hold"),
    "calm, flow only": ("hover-short", [FLOW], "hold"),
    "drag and wind, mocap": ("free-flight-hover", ["sensors.mocap.enabled=true"], "hold"),
    "drag and wind, flow only": ("free-flight-hover", [FLOW], "hold"),
    # ablation (flow only): no position loop at all; velocity feedback alone
    "ablation: calm, flow only, altitude mode": ("hover-short", [FLOW], "altitude"),
    "ablation: calm, flow only, velocity feedback only": ("hover-short", [FLOW, VEL_ONLY], "hold"),
    "ablation: drag and wind, flow only, altitude mode": ("free-flight-hover", [FLOW], "altitude"),
    "ablation: drag and wind, flow only, velocity feedback only": ("free-flight-hover", [FLOW, VEL_ONLY], "hold"),
}


def hold(scenario: str, overrides: list[str], seed: int, hold_s: float, mode: str = "hold") -> dict:
    cfg = load_config(scenario, overrides=[*overrides, f"run.seed={seed}", "run.autostart=false"])
    sim, ap = Simulator(cfg), Autopilot(cfg)
    pending = [((0.0, 0.0, 0.0, 0.0), False)] * int(cfg["run"]["actuator_delay_steps"])
    start = None
    d: list[float] = []
    ev: list[tuple[float, float]] = []  # estimated minus true horizontal velocity
    t_end = None
    while True:
        motors = ap.tick(to_step(sim.sample(), sim.mocap_sample))
        pending.append((motors, ap.armed))
        sim.step(*pending.pop(0))
        st = sim.plant.state
        if start is None and sim.t_s > 1.0:  # the filters settled on the ground
            assert ap.deny_arm() is None, ap.deny_arm()
            ap.arm()
            ap.takeoff(0.5)
            start = (st[0], st[1])
        if start is not None and ap.state == FlightState.FLYING:
            if t_end is None:
                t_end = sim.t_s + hold_s
                if mode == "altitude":
                    ap.altitude_mode()
            d.append(math.hypot(st[0] - start[0], st[1] - start[1]))
            p = ap.estimator.position
            ev.append((p.vn - st[3], p.ve - st[4]))
            if sim.t_s >= t_end:
                break
        if sim.t_s > hold_s + 30.0:
            raise SystemExit(f"{scenario} {overrides}: no hold after {sim.t_s:.0f} s (state {ap.state.name})")
    p = ap.estimator.position
    mean_n, mean_e = statistics.fmean(e[0] for e in ev), statistics.fmean(e[1] for e in ev)
    return {"rms_m": math.sqrt(sum(x * x for x in d) / len(d)), "max_m": max(d), "final_m": d[-1],
            "position_ok": bool(ap.estimator.position_ok), "held": ap.hold_ne is not None,
            "vel_err_rms_m_s": math.sqrt(statistics.fmean(a * a + b * b for a, b in ev)),
            "vel_err_mean_m_s": math.hypot(mean_n, mean_e),
            "dr_err_final_m": math.hypot(p.pn - st[0], p.pe - st[1])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hold-s", type=float, default=30.0)
    ap.add_argument("--seeds", default="1,2,3")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    out: dict = {"benchmark": "position_hold", "hold_s": args.hold_s, "seeds": seeds, "cases": {}}
    for name, (scenario, overrides, mode) in CASES.items():
        runs = [hold(scenario, overrides, s, args.hold_s, mode) for s in seeds]
        out["cases"][name] = {"scenario": scenario, "overrides": overrides, "mode": mode,
                              **{f"{k}_median": statistics.median(r[k] for r in runs)
                                 for k in ("rms_m", "max_m", "final_m", "vel_err_rms_m_s", "vel_err_mean_m_s",
                                           "dr_err_final_m")},
                              "runs": runs}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
