"""The README's saturation-pairing table and hover-push figures (issue 12, items 2 and 6); prints one JSON object.

    python bench/paper_pairings.py [--seeds 1,2,3] [--push-seeds 1,2] [--markdown]

Every flight is a campaign flight (gcs/campaign/flight.py ``fly_flight``, runner in-process: the simulator and
the controller objects in one loop, as ``asmc-gcs campaign --in-process`` flies them), one after another in this
process (one core, about 1 min in all).

- ``pairings``: the ASMC with each ``controller.saturation`` (tanh, hard, paper, delivered) and the SMC with
  tanh and hard, on ``paper-study-rig``, seeds ``--seeds``: mean and sample std (ddof 1) over the seeds of the
  per-channel RMSE and the attitude sum; and, for the altitude, the settled offset after each altitude step
  (mean of true z - reference over the last 2 s of each z segment, the first from rest excluded) and the mean
  delta1_z over the same windows.
- ``hover_push``: the ASMC on ``hover-push`` (-0.15 N for 0.3 s at 20 s and 32 s, seeds ``--push-seeds``), the
  same push held 1 s and 3 s (first seed), and ``hover-push-headroom`` (-0.55 N, 0.3 s): per push the drop from
  the mean altitude over the 5 s before it, and the recovery time from the push's start until the altitude is
  back within max(2 cm, 10 % of the drop) of that mean for good (until the next push or the end).
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
from pathlib import Path

import numpy as np

from gcs.campaign.flight import fly_flight
from gcs.campaign.spec import Flight
from gcs.session.compare import PAIRINGS as ASMC_PAIRINGS

# The ASMC under each pairing `asmc-gcs compare --pairings` flies (one list, gcs/session/compare.py), and the SMC
# under two of them. compare flies the real processes and prints the RMSE/IAE/effort table; this bench flies them
# in-process and adds what compare does not measure: the settled altitude offsets, delta1_z and hover-push.
PAIRINGS = tuple(("asmc", name) for name, _ in ASMC_PAIRINGS) + (("smc", "tanh"), ("smc", "hard"))
CH = ("z", "phi", "theta", "psi")
SETTLE_S = 2.0
PRE_S = 5.0


def fly(scenario: str, controller: str, seed: int, sets: tuple[str, ...], root: Path,
        require_complete: bool = True) -> tuple[dict, dict]:
    """One in-process campaign flight: (its database row, its telemetry columns as arrays); exits unless it
    completed (``require_complete``)."""
    row = fly_flight(Flight(scenario, controller, seed, 0, (), sets, None, "in-process"), str(root))
    if require_complete and row["outcome"] != "complete":
        raise SystemExit(f"paper_pairings: {row['flight_key']} ended {row['outcome']}: {row['reason']}")
    data = np.genfromtxt(Path(row["run_dir"]) / "telemetry.csv", delimiter=",", names=True, dtype=float)
    return row, {n: np.asarray(data[n]) for n in data.dtype.names}


def settled_offsets(tel: dict) -> tuple[list[float], list[float]]:
    """(true z - reference, delta1_z) averaged over the last SETTLE_S of each altitude segment after the first."""
    t, ref = tel["t_s"], tel["ref_z_m"]
    edges = [float(t[0])] + [float(t[i]) for i in np.flatnonzero(np.diff(ref) != 0) + 1] + [float(t[-1])]
    offs, d1 = [], []
    for a, b in zip(edges[1:-1], edges[2:], strict=True):
        w = (t >= b - SETTLE_S) & (t < b) & (t > a)
        offs.append(float(np.mean(tel["true_z_m"][w] - ref[w])))
        d1.append(float(np.mean(tel["delta1_z"][w])))
    return offs, d1


def mean_std(xs: list[float]) -> dict:
    return {"mean": statistics.fmean(xs), "std": statistics.stdev(xs) if len(xs) > 1 else None, "n": len(xs)}


def pairings(seeds: list[int], root: Path) -> list[dict]:
    out = []
    for ctrl, sat in PAIRINGS:
        per = {c: [] for c in (*CH, "attitude")}
        offs: list[float] = []
        d1: list[float] = []
        for s in seeds:
            row, tel = fly("paper-study-rig", ctrl, s, (f"controller.saturation={sat}",), root)
            for c in per:
                per[c].append(float(row["metrics"][f"{c}_rmse"]))
            o, d = settled_offsets(tel)
            offs += o
            d1 += d
        out.append({"controller": ctrl, "saturation": sat, "seeds": seeds,
                    "rmse": {c: mean_std(v) for c, v in per.items()},
                    "settled_z_offset_m": {"min": min(offs), "max": max(offs)},
                    "settled_delta1_z_m": {"min": min(d1), "max": max(d1)}})
    return out


def push_response(tel: dict, pushes: list[tuple[float, float]]) -> list[dict]:
    """Drop and recovery of each push (t_s, duration_s) of one flight."""
    t, z = tel["t_s"], tel["true_z_m"]
    res = []
    for i, (tp, dur) in enumerate(pushes):
        end = pushes[i + 1][0] if i + 1 < len(pushes) else float(t[-1]) + 1.0
        pre = float(np.mean(z[(t >= tp - PRE_S) & (t < tp)]))
        w = (t >= tp) & (t < end)
        drop = pre - float(np.min(z[w]))
        tol = max(0.02, 0.1 * drop)
        tw, out = t[w], np.abs(z[w] - pre) > tol
        last_out = float(tw[np.flatnonzero(out)[-1]]) if out.any() else tp
        res.append({"t_s": tp, "duration_s": dur, "drop_m": drop, "recovery_s": last_out - tp + float(t[1] - t[0]),
                    "tolerance_m": tol})
    return res


def push_events(force_n: float, dur: float) -> str:
    ev = ", ".join(f"{{t_s: {tp}, duration_s: {dur}, force_up_n: {force_n}, force_ned_n: [0.0, 0.0, 0.0], "
                   f"torque_body_n_m: [0.0, 0.0, 0.0]}}" for tp in (20.0, 32.0))
    return f"disturbance.events=[{ev}]"


def hover_push(seeds: list[int], root: Path) -> list[dict]:
    cases = [("hover-push", s, (), -0.15, 0.3) for s in seeds]
    cases += [("hover-push", seeds[0], (push_events(-0.15, d),), -0.15, d) for d in (1.0, 3.0)]
    cases += [("hover-push-headroom", seeds[0], (), -0.55, 0.3)]
    out = []
    for sc, s, sets, force, dur in cases:
        _, tel = fly(sc, "asmc", s, sets, root)
        out.append({"scenario": sc, "seed": s, "force_up_n": force, "push_s": dur,
                    "pushes": push_response(tel, [(20.0, dur), (32.0, dur)])})
    return out


def markdown(res: dict) -> str:
    lines = ["| pairing | z (m) | phi (rad) | theta (rad) | psi (rad) | attitude sum (rad) | settled z - ref (cm) |",
             "|---|---|---|---|---|---|---|"]
    for p in res["pairings"]:
        name = f"`{p['saturation']}`" if p["controller"] == "asmc" else f"SMC, `{p['saturation']}`"
        cells = [f"{p['rmse'][c]['mean']:.4f} ± {p['rmse'][c]['std']:.4f}" for c in (*CH, "attitude")]
        o = p["settled_z_offset_m"]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {100 * o['min']:.1f} .. {100 * o['max']:.1f} |")
    lines += ["", "| scenario, push | seed | drop (cm), push 1 / 2 | recovery (s), push 1 / 2 |", "|---|---|---|---|"]
    for h in res["hover_push"]:
        a, b = h["pushes"]
        lines.append(f"| `{h['scenario']}`: {h['force_up_n']} N, {h['push_s']:g} s | {h['seed']} | "
                     f"{100 * a['drop_m']:.1f} / {100 * b['drop_m']:.1f} | "
                     f"{a['recovery_s']:.2f} / {b['recovery_s']:.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3", help="run seeds of the pairing flights")
    ap.add_argument("--push-seeds", default="1,2", help="run seeds of the hover-push flights")
    ap.add_argument("--markdown", action="store_true", help="also print the README's tables (to stderr)")
    a = ap.parse_args()
    seeds = [int(s) for s in a.seeds.split(",")]
    push_seeds = [int(s) for s in a.push_seeds.split(",")]
    with tempfile.TemporaryDirectory(prefix="paper-pairings-") as d:
        res = {"pairings": pairings(seeds, Path(d)), "hover_push": hover_push(push_seeds, Path(d))}
    print(json.dumps(res, indent=1))
    if a.markdown:
        import sys

        print(markdown(res), file=sys.stderr)


if __name__ == "__main__":
    main()
