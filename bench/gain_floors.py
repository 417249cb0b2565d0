"""The smallest controller gains that still fly the takeoff (issue 13): the measurement behind the gains' lower
bounds in asmc_link/common/rules.py; prints one JSON object.

    python bench/gain_floors.py [--controller asmc] [--seeds 1,2] [--corner]

The flight is the one tests/system/test_param_extremes.py flies on the real processes: ``hover-short`` waiting
for commands, arm at 1 s, MAV_CMD_NAV_TAKEOFF to 0.5 m, 10 s more, flown in process (the simulator and the
autopilot objects in one loop, lockstep, as gcs/session/inprocess.py). It ``flies`` if the ground truth reaches
0.5 m +- 5 cm within 8 s of the takeoff, ends within +- 8 cm of it, never climbs above 0.75 m, and roll, pitch and
yaw stay within 0.2 rad of level (the references are 0).

For each gain of each channel (theta tied to phi, as the tuning ties them) the value is swept down from its
default by factors of sqrt(10) to 1e-6 of it, the others at their defaults, and ``floor`` is the smallest value
above which every swept value flew for every seed. ``--corner`` flies every gain of the controller at its rule's
lower bound at once (an open bound: the next float32 above it), and each gain alone at its bound.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import struct
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from asmc_link.common import rules  # noqa: E402
from asmc_link.common.config import load_config  # noqa: E402
from asmc_link.onboard.autopilot import Autopilot  # noqa: E402
from asmc_link.onboard.commander import Commander  # noqa: E402
from gcs.session.inprocess import to_step  # noqa: E402
from sitl.sim import Simulator  # noqa: E402

TAKEOFF_M = 0.5
CHANNEL_SETS = {"z": ("z",), "phi": ("phi", "theta"), "psi": ("psi",)}  # theta tied to phi


def takeoff_flight(cfg: dict, arm_s: float = 1.0, after_s: float = 10.0) -> dict:
    """Fly the takeoff in process; the ground truth's verdict (``flies``) and its numbers."""
    try:
        sim, ap = Simulator(cfg), Autopilot(cfg)
    except ValueError as e:  # the controller's own checks (alpha > 1/2, ...)
        return {"flies": False, "why": f"refused: {e}"}
    cm = Commander(ap)
    pending = [((0.0,) * 4, False)] * int(cfg["run"]["actuator_delay_steps"])
    rate = sim.rate_hz
    alt: list[float] = []
    tilt = 0.0
    why = None
    for i in range(int(round((arm_s + after_s) * rate))):
        if i == int(round(arm_s * rate)):
            why = cm.arm().reason or cm.takeoff(TAKEOFF_M).reason
            if why is not None:
                return {"flies": False, "why": f"refused: {why}"}
        ap.tick(to_step(sim.sample(), sim.mocap_sample))
        pending.append((ap.motors_norm, ap.armed))
        c, a = pending.pop(0)
        sim.step(c, a)
        if i >= arm_s * rate:
            s = sim.plant.state
            alt.append(-s[2])
            q = s[6:10]
            w, x, y, z = q
            roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
            pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
            yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
            tilt = max(tilt, abs(roll), abs(pitch), abs(yaw))
            if not all(map(math.isfinite, (alt[-1], tilt))):
                return {"flies": False, "why": "non-finite state"}
    reach = next((k for k, a in enumerate(alt) if abs(a - TAKEOFF_M) < 0.05), None)
    top, last = max(alt), alt[-1]
    out = {"reached_s": None if reach is None else round(reach / rate, 2), "last_m": round(last, 3),
           "top_m": round(top, 3), "tilt_rad": round(tilt, 3)}
    fails = []
    if reach is None or reach > 8.0 * rate:
        fails.append("not reached within 8 s")
    if abs(last - TAKEOFF_M) > 0.08:
        fails.append(f"ends at {last:.3f} m")
    if top > TAKEOFF_M + 0.25:
        fails.append(f"climbs to {top:.3f} m")
    if tilt > 0.2:
        fails.append(f"tilts {tilt:.3f} rad")
    out.update(flies=not fails, why="; ".join(fails))
    return out


def base_config(controller: str, seed: int) -> dict:
    return load_config("hover-short", overrides=["run.autostart=false", f"controller.type={controller}",
                                                 f"run.seed={seed}"])


def with_gains(cfg: dict, controller: str, gains: dict[tuple[str, str], float]) -> dict:
    """cfg with gains[(channel, gain)] set (behind the loader's back: the sweep goes below the rules)."""
    c = copy.deepcopy(cfg)
    for (ch, g), v in gains.items():
        c["controller"][controller]["channels"][ch][g] = v
    return c


def sweep(controller: str, seeds: list[int]) -> dict:
    cfgs = {s: base_config(controller, s) for s in seeds}
    chans = cfgs[seeds[0]]["controller"][controller]["channels"]
    out: dict = {}
    for tag, chs in CHANNEL_SETS.items():
        for gain, default in chans[chs[0]].items():
            tried = []
            floor = default
            for k in range(13):
                v = default * 10 ** (-k / 2)
                res = [takeoff_flight(with_gains(cfgs[s], controller, {(ch, gain): v for ch in chs}))
                       for s in seeds]
                ok = all(r["flies"] for r in res)
                tried.append({"value": float(f"{v:.4g}"), "flies": ok,
                              "why": "; ".join(r["why"] for r in res if r["why"])})
                if not ok:
                    break
                floor = v
            out[f"{tag}.{gain}"] = {"default": default, "floor": float(f"{floor:.4g}"),
                                    "lowest_tried": tried[-1]}
            print(f"{tag}.{gain}: default {default:g}, flies down to {floor:.4g}; {tried[-1]}", file=sys.stderr)
    return out


def next_up(x: float) -> float:
    """The next float32 above x (what an open lower bound lets through)."""
    b = struct.unpack("<I", struct.pack("<f", x))[0]
    return struct.unpack("<f", struct.pack("<I", b + 1))[0] if x > 0 else 1e-30


def lower_bound(controller: str, ch: str, gain: str) -> float | None:
    r = rules.rule_for(f"controller.{controller}.channels.{ch}.{gain}")
    if r is None or r.min is None:
        return None
    return next_up(r.min) if r.min_open else r.min


def corner(controller: str, seeds: list[int]) -> dict:
    cfgs = {s: base_config(controller, s) for s in seeds}
    chans = cfgs[seeds[0]]["controller"][controller]["channels"]
    lows = {(ch, g): lower_bound(controller, ch, g) for ch, gs in chans.items() for g in gs}
    lows = {k: v for k, v in lows.items() if v is not None}
    # pi0 >= pi_min is a cross-key rule: at the corner pi0 sits at its own bound or pi_min, whichever is higher
    for ch in chans:
        if (ch, "pi0") in lows and (ch, "pi_min") in lows:
            lows[(ch, "pi0")] = max(lows[(ch, "pi0")], lows[(ch, "pi_min")])
    out: dict = {"all_at_lower_bounds": [takeoff_flight(with_gains(cfgs[s], controller, lows)) for s in seeds]}
    alone = {}
    for tag, chs in CHANNEL_SETS.items():
        for g in chans[chs[0]]:
            if (chs[0], g) not in lows:
                continue
            res = [takeoff_flight(with_gains(cfgs[s], controller, {(ch, g): lows[(ch, g)] for ch in chs}))
                   for s in seeds]
            alone[f"{tag}.{g}"] = {"bound": lows[(chs[0], g)], "flies": all(r["flies"] for r in res),
                                   "why": "; ".join(r["why"] for r in res if r["why"])}
    out["each_alone_at_its_bound"] = alone
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="asmc")
    ap.add_argument("--seeds", default="1,2")
    ap.add_argument("--corner", action="store_true", help="fly the rules' lower bounds instead of the sweep")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    t0 = time.perf_counter()
    res = corner(args.controller, seeds) if args.corner else sweep(args.controller, seeds)
    res["wall_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(res, indent=1))
    ok = (all(r["flies"] for r in res["all_at_lower_bounds"])
          and all(v["flies"] for v in res["each_alone_at_its_bound"].values())) if args.corner else True
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
