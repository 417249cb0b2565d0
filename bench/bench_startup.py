"""Start-up cost: the wall time of `asmc-gcs fly --duration 1` (start-up, a 1 s lockstep flight, joining the logs,
metrics: nearly all of it is start-up and tear-down), and of each process's imports and configuration load
(`python -c`: the simulator, the controller, the bridge, the ground station's `fly`). Prints JSON.
Run: python bench/bench_startup.py [--repeats 5] [--against REV]

With ``--against REV`` the same commands run from REV's tree in the same rounds, alternating, so machine noise
hits both alike; the ratios are REV's medians over this checkout's, of the wall time and of the CPU time (the
steadier of the two on a shared machine)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from bench.revision import ROOT, checkout  # noqa: E402

# what each process does before its first step: its imports and loading the default configuration
PROCESSES = {
    "simulator": "import sitl.sim, asmc_link.common.config as c; c.load_config('paper-study')",
    "controller": "import asmc_link.onboard.controller, asmc_link.common.config as c; c.load_config('paper-study')",
    "bridge": "import asmc_link.bridge.process, asmc_link.common.config as c; c.load_config('paper-study')",
    "gcs fly": "import gcs.__main__ as m, gcs.session.fly; m.build_parser(); "
               "import asmc_link.common.config as c; c.load_config('paper-study')",
}


def timed(cmd: list[str], tree: Path) -> tuple[float, float]:
    """(wall s, CPU s) of ``cmd`` run from ``tree``; the CPU time (user + system, the command and every child it
    waited for) is what a loaded machine disturbs least."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[1:4])} failed in {tree}: {proc.stderr.strip().splitlines()[-1:]}")
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def commands(tmp: Path) -> dict[str, list[str]]:
    out = {name: [sys.executable, "-c", code] for name, code in PROCESSES.items()}
    out["fly --duration 1"] = [sys.executable, "-m", "gcs", "fly", "--duration", "1", "--json", "--output-dir",
                               str(tmp)]
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--against", metavar="REV", help="also time REV's tree in the same rounds")
    args = ap.parse_args()
    if args.repeats < 1:
        print(f"--repeats: expected >= 1, got {args.repeats}", file=sys.stderr)
        return 2
    with contextlib.ExitStack() as stack, tempfile.TemporaryDirectory() as d:
        other = stack.enter_context(checkout(args.against)) if args.against else None
        ours: dict[str, list[tuple[float, float]]] = {}
        theirs: dict[str, list[tuple[float, float]]] = {}
        for i in range(args.repeats):  # each command of both trees back to back, the order alternating
            for name, cmd in commands(Path(d) / "runs").items():
                trees = [(ROOT, ours)] if other is None else [(ROOT, ours), (other, theirs)][::1 - 2 * (i % 2)]
                for tree, into in trees:
                    into.setdefault(name, []).append(timed(cmd, tree))
    def med(d: dict[str, list[tuple[float, float]]], j: int) -> dict[str, float]:
        return {k: round(statistics.median(x[j] for x in v), 4) for k, v in d.items()}

    report: dict = {"benchmark": "startup", "repeats": args.repeats, "cpus": os.cpu_count(),
                    "pycache": "off" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "on",
                    "median_wall_s": med(ours, 0), "median_cpu_s": med(ours, 1)}
    if other is not None:
        report["against"] = args.against
        report["against_median_wall_s"] = med(theirs, 0)
        report["against_median_cpu_s"] = med(theirs, 1)
        for j, what in ((0, "wall"), (1, "cpu")):
            a, b = med(ours, j), med(theirs, j)
            report[f"speedup_over_against_{what}"] = {k: round(b[k] / a[k], 3) for k in a}
    report["time"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
