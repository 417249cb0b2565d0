"""Per-step cost of the flight cores: cProfile over the in-process loop of bench_lockstep.py (`fly_in_process`, the
same Simulator and Autopilot objects as the two processes, no MAVLink), grouped by part. Prints JSON.
Run: python bench/profile_core.py [--scenario paper-study] [--duration 60] [--top 25]

Each part's figure is the exclusive time (cProfile's tottime) of the functions in its files, in microseconds per
control step; the profiler's own overhead per call inflates the parts with many small calls, so compare the
table of two revisions, not its absolute numbers to the unprofiled wall time (also printed)."""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from asmc_link.common.config import load_config  # noqa: E402
from gcs.session.inprocess import fly_in_process  # noqa: E402

# part -> path fragments of its files (first match wins, in this order)
PARTS = {
    "plant (RK4, ground)": ["sitl/plant.py"],
    "sensors": ["sitl/sensors.py", "sitl/sensor_faults.py", "sitl/mocap.py"],
    "simulator (rest)": ["sitl/"],
    "estimator": ["onboard/estimation/"],
    "ASMC": ["onboard/control/asmc.py"],
    "control (rest)": ["onboard/control/"],
    "mixer": ["onboard/mixer.py"],
    "autopilot (rest)": ["asmc_link/onboard/"],
    "common (geometry, ...)": ["asmc_link/common/"],
    "in-process loop": ["gcs/session/inprocess.py"],
}


def part_of(filename: str) -> str:
    for part, frags in PARTS.items():
        if any(f in filename for f in frags):
            return part
    return "builtins and libraries"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="paper-study")
    ap.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    ap.add_argument("--top", type=int, default=25, help="functions listed by exclusive time")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    args = ap.parse_args()
    cfg = load_config(args.scenario, overrides=args.overrides)
    sim_s = args.duration or cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"]
    steps = int(round(sim_s * cfg["run"]["control_rate_hz"]))
    wall_plain = fly_in_process(cfg, sim_s)[0]
    prof = cProfile.Profile()
    prof.enable()
    wall_prof = fly_in_process(cfg, sim_s)[0]
    prof.disable()
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    parts: dict[str, float] = {}
    funcs = []
    for (filename, line, name), (_cc, ncalls, tottime, _cum, _callers) in stats.items():
        part = part_of(filename)
        parts[part] = parts.get(part, 0.0) + tottime
        short = filename.split("/site-packages/")[-1].split("/wt-")[-1]
        funcs.append((tottime, ncalls, f"{short}:{line}({name})"))
    funcs.sort(reverse=True)
    total = sum(parts.values())
    print(json.dumps({
        "scenario": args.scenario, "simulated_s": sim_s, "steps": steps,
        "wall_s_unprofiled": wall_plain, "us_per_step_unprofiled": 1e6 * wall_plain / steps,
        "wall_s_profiled": wall_prof,
        "us_per_step_by_part": {k: round(1e6 * v / steps, 1)
                                for k, v in sorted(parts.items(), key=lambda kv: -kv[1])},
        "share_by_part": {k: round(v / total, 3) for k, v in sorted(parts.items(), key=lambda kv: -kv[1])},
        "top_functions_us_per_step": [
            {"function": f, "calls_per_step": round(n / steps, 2), "us": round(1e6 * t / steps, 2)}
            for t, n, f in funcs[:args.top]],
    }, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
