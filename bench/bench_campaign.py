"""Campaign engine benchmark; prints one JSON object.

    python bench/bench_campaign.py [--flights 8] [--duration 2] [--trials 20]

- the same flights (hover-short, asmc and smc alternating over seeds, ``--duration`` s, two processes over UDP)
  on a LocalCluster with 1 worker and with 2 workers, side by side: flights/min (cluster start-up apart);
- the engine's overhead per flight: the 1-worker campaign's wall time per flight minus that of the same flights
  flown bare with ``fly_session`` one after another in this process (no Dask, no SQLite);
- the wall time of a small tune (``--trials`` trials, one seed, in-process flights, 2 workers).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from gcs.campaign.engine import Engine, run_campaign
from gcs.campaign.flight import flight_config, with_free_ports
from gcs.campaign.spec import Flight
from gcs.campaign.store import Store
from gcs.campaign.tune import load_tune, run_tune
from gcs.session.fly import fly_session


def flights(n: int, duration_s: float, runner: str = "processes", scenario: str = "hover-short") -> list[Flight]:
    return [Flight(scenario, ("asmc", "smc")[i % 2], 1 + i // 2, 0, (), (), duration_s, runner) for i in range(n)]


def campaign(fs: list[Flight], workers: int, root: Path) -> dict:
    d = root / f"w{workers}"
    t0 = time.monotonic()
    with Engine(n_workers=workers) as eng:
        startup = time.monotonic() - t0
        store = Store(d)
        store.claim(f"bench-{workers}", "bench", "bench")
        c = run_campaign(eng, fs, store, str(d), show_progress=False)
        store.close()
    return {"workers": workers, "flights": len(fs), "wall_s": c["wall_s"], "cluster_start_s": round(startup, 2),
            "flights_per_min": round(60.0 * len(fs) / c["wall_s"], 1), "failed": c["failed"]}


def bare(fs: list[Flight], root: Path) -> dict:
    t0 = time.monotonic()
    for i, f in enumerate(fs):
        d = root / f"bare{i}"
        d.mkdir(parents=True)
        fly_session(with_free_ports(flight_config(f)), d, show_progress=False)
    wall = time.monotonic() - t0
    return {"flights": len(fs), "wall_s": round(wall, 3), "per_flight_s": round(wall / len(fs), 3)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--flights", type=int, default=8)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--in-process-duration", type=float, default=60.0,
                    help="simulated seconds of each in-process flight (the 1 vs 2 worker comparison without UDP)")
    a = ap.parse_args(argv)
    fs = flights(a.flights, a.duration)
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        root = Path(tmp)
        out: dict = {"scenario": "hover-short", "duration_s": a.duration, "cpus": os.cpu_count(),
                     "load_avg_at_start": os.getloadavg()}
        b = bare(fs, root)
        c1 = campaign(fs, 1, root)
        c2 = campaign(fs, 2, root)
        out["bare_fly_session"] = b
        out["campaign"] = [c1, c2]
        out["speedup_2_vs_1"] = round(c1["wall_s"] / c2["wall_s"], 2)
        # in-process flights (one core each): the same comparison where a flight does not already use two cores
        fi = flights(a.flights, a.in_process_duration, "in-process", "paper-study")
        i1, i2 = campaign(fi, 1, root / "ip"), campaign(fi, 2, root / "ip")
        out["campaign_in_process"] = {"scenario": "paper-study", "duration_s": a.in_process_duration,
                                      "runs": [i1, i2], "speedup_2_vs_1": round(i1["wall_s"] / i2["wall_s"], 2)}
        out["engine_overhead_per_flight_s"] = round(c1["wall_s"] / len(fs) - b["per_flight_s"], 3)
        spec = load_tune("smc", None, scenario="hover-short", seeds=[1], duration_s=a.duration)
        t0 = time.monotonic()
        with Engine(n_workers=2) as eng:
            store = Store(root / "tune")
            store.claim(spec.spec_hash, "bench", "tune", "tune")
            r = run_tune(eng, spec, store, root / "tune", a.trials, in_process=True, show_progress=False)
            store.close()
        out["tune"] = {"trials": r["trials"], "workers": 2, "in_process": True, "wall_s": r["wall_s"],
                       "wall_with_cluster_start_s": round(time.monotonic() - t0, 2), "objective": r["objective"]}
        out["load_avg_at_end"] = os.getloadavg()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
