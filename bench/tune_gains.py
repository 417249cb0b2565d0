"""Random search over one controller's gains on a scenario flown in one process (gcs/session/inprocess.py's loop).

    python bench/tune_gains.py --controller asmc --runs 400 --seed 0 [--rounds 3] [--scenario paper-study]
                               [--sim-seed 1] [--base FILE.json] [--space FILE.json] [--out FILE.jsonl]

Prints progress to stderr and, at the end, one JSON object to stdout: the best gains (theta tied to phi), the
objective and the flight's metrics.

Objective (the one the 'fts' and 'pid' baselines were tuned with): J = RMSE(z) + sum of the RMSEs of phi,
theta, psi over the whole flight, on ground truth against the reference, flown with the real estimator
(`gcs.analysis.metrics`); +10 if the flight diverges (altitude >= 2 m or |phi|, |theta| >= 1.2 rad) and +1 if it
touches the ground after take-off (true altitude <= 0.02 m after t = 3 s). A flight is 'ok' when neither.

For 'asmc' the search also requires the paper's adaptation mechanism (Remark 2): in every reference segment of
every channel the adaptive gain Pi must rise after the step (peak >= RISE_MIN x its value at the step) and be
well below its peak at the end of the segment (end <= FALL_MAX x peak). A candidate without it gets +1 in the
ranking (J itself is reported unchanged).

Method: run 0 flies the base (the packaged defaults, or --base), every other run samples each searched gain
log-uniformly in its [lo, hi] of the space (uniform when lo = 0); theta always copies phi. With --rounds R the
runs are split into R rounds and round r >= 1 re-centres every range on the best flight so far, its
log-width shrunk by 2^-r and kept inside the original bounds. With --per-channel each round r >= 1 first
flies one extra candidate composed channel by channel (z; phi with theta; psi) from the flights with the
smallest RMSE on those channels (and, for 'asmc', the mechanism on them); it becomes the centre only if it
is the best flight. The spaces below are the ranges the published asmc and smc defaults were searched in;
those of fts and pid are the colleague's last rounds (control/fts.py, control/pid.py).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import random
import sys
from pathlib import Path

import numpy as np  # noqa: E402

from asmc_link.common.config import load_config  # noqa: E402
from asmc_link.onboard.autopilot import Autopilot  # noqa: E402
from gcs.analysis.metrics import compute_metrics  # noqa: E402
from gcs.campaign.tune import SPACES  # noqa: E402
from gcs.session.inprocess import to_step  # noqa: E402
from sitl.sim import Simulator  # noqa: E402

CHANNELS = ("z", "phi", "theta", "psi")
RISE_MIN = 1.5
FALL_MAX = 0.5

# The search spaces live once, in the Optuna tuner that replaces this script (gcs/campaign/tune.py):
# {"vary": {channel: {gain: [lo, hi]}}, "tie": {"theta": "phi"}}; gains not listed keep the base value.


def euler(q) -> tuple[float, float, float]:
    qw, qx, qy, qz = q
    roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    return roll, pitch, yaw


def fly(controller: str, gains: dict | None = None, scenario: str = "paper-study", seed: int | None = None,
        overrides: tuple[str, ...] = ()) -> dict:
    """One flight with the real estimator; metrics on ground truth; the objective as in the module docstring."""
    ov = [f"controller.type={controller}", *overrides]
    if seed is not None:
        ov.append(f"run.seed={seed}")
    cfg = load_config(scenario, overrides=ov)
    chs = cfg["controller"][controller]["channels"]
    for ch, g in (gains or {}).items():
        for k, v in g.items():
            chs[ch][k] = float(v)
    sim = Simulator(cfg)
    ap = Autopilot(cfg)
    dur = float(cfg["scenario"]["duration_s"])
    pending = [((0.0, 0.0, 0.0, 0.0), False)] * int(cfg["run"]["actuator_delay_steps"])
    n = int(round(dur * sim.rate_hz))
    T = np.empty(n)
    R = np.empty((n, 4))
    M = np.empty((n, 4))
    G = np.empty((n, 4))
    for k in range(n):
        s = sim.sample()
        st = sim.plant.state
        r, p, y = euler(st[6:10])
        motors = ap.tick(to_step(s))
        T[k] = sim.t_s
        ref = ap.ref
        R[k] = (ref.z[0], ref.phi[0], ref.theta[0], ref.psi[0])
        M[k] = (-st[2], r, p, y)
        G[k] = ap.out.gain
        pending.append((motors, ap.armed))
        c, a = pending.pop(0)
        sim.step(c, a)
    met = compute_metrics(T, {c: R[:, i] for i, c in enumerate(CHANNELS)},
                          {c: M[:, i] for i, c in enumerate(CHANNELS)}, None, 1.0 / sim.rate_hz)["full"]
    z = M[:, 0]
    late = z[T >= 3.0]
    d = {"rmse_z": met["z"]["rmse"], "rmse_att": met["attitude"]["rmse"],
         **{f"rmse_{c}": met[c]["rmse"] for c in CHANNELS[1:]},
         "zmax": float(z.max()), "zmin_after3": float(late.min()) if late.size else None,
         "attmax": float(np.abs(M[:, 1:3]).max())}
    bad = lambda v: v is None or not math.isfinite(v)  # noqa: E731
    div = bad(d["rmse_z"]) or bad(d["rmse_att"]) or not (d["zmax"] < 2.0 and d["attmax"] < 1.2)
    touch = d["zmin_after3"] is not None and d["zmin_after3"] <= 0.02
    d["diverged"], d["touched"], d["ok"] = div, touch, not div and not touch
    d["J"] = (10.0 if bad(d["rmse_z"]) or bad(d["rmse_att"]) else d["rmse_z"] + d["rmse_att"]) \
        + (10.0 if div else 0.0) + (1.0 if touch else 0.0)
    if controller == "asmc":
        d["gain_segments"] = gain_segments(T, G, cfg["scenario"]["references"])
        d["mechanism"] = all(mechanism_ok(segs) for segs in d["gain_segments"].values())
    return d


def gain_segments(T: np.ndarray, G: np.ndarray, references: dict) -> dict:
    """Per channel and reference segment: the gain at the step, its peak and its value at the segment's end."""
    out = {}
    for i, ch in enumerate(CHANNELS):
        ts = [float(p[0]) for p in references[ch]] + [float(T[-1]) + 1.0]
        segs = []
        for a, b in zip(ts[:-1], ts[1:], strict=True):
            m = (T >= a) & (T < b)
            if m.sum() < 2:
                continue
            g = G[m, i]
            segs.append({"t0": a, "start": float(g[0]), "peak": float(g.max()),
                         "t_peak": float(T[m][int(g.argmax())]), "end": float(g[-1])})
        out[ch] = segs
    return out


def rank(d: dict) -> float:
    return d["J"] + (0.0 if d.get("mechanism", True) else 1.0)


def mechanism_ok(segments: list[dict]) -> bool:
    return all(s["peak"] >= RISE_MIN * s["start"] and s["end"] <= FALL_MAX * s["peak"] for s in segments)


def per_channel_base(records: list[dict], space: dict, tie: dict) -> dict | None:
    """A base composed channel by channel: for each searched channel (with the channels tied to it), the gains
    of the 'ok' flight with the smallest RMSE on those channels (+1 if their adaptation mechanism fails)."""
    ok = [r for r in records if r["ok"]]
    if not ok:
        return None
    base = copy.deepcopy(ok[0]["gains"])
    for ch in space:
        group = [ch] + [d for d, src in tie.items() if src == ch]

        def cost(r, group=group):
            c = sum(r["metrics"][f"rmse_{g}"] for g in group)
            segs = r.get("gain_segments")
            return c + (0.0 if segs is None or all(mechanism_ok(segs[g]) for g in group) else 1.0)

        best = min(ok, key=cost)
        for g in group:
            base[g] = copy.deepcopy(best["gains"][g])
    return base


def sample(base: dict, ranges: dict, tie: dict, rnd: random.Random) -> dict:
    g = copy.deepcopy(base)
    for ch, ks in ranges.items():
        for k, (lo, hi) in ks.items():
            g[ch][k] = math.exp(rnd.uniform(math.log(lo), math.log(hi))) if lo > 0 else rnd.uniform(lo, hi)
    for dst, src in tie.items():
        g[dst] = dict(g[src])
    return g


def narrowed(space: dict, best: dict, r: int) -> dict:
    """The space's ranges re-centred on `best`, log-width (linear if lo = 0) times 2^-r, inside the bounds."""
    out = {}
    w = 0.5 ** r
    for ch, ks in space.items():
        out[ch] = {}
        for k, (lo, hi) in ks.items():
            c = min(max(float(best[ch][k]), lo), hi)
            if lo > 0:
                h = (hi / lo) ** (0.5 * w)
                out[ch][k] = [max(lo, c / h), min(hi, c * h)]
            else:
                h = 0.5 * w * (hi - lo)
                out[ch][k] = [max(lo, c - h), min(hi, c + h)]
    return out


def search(controller: str, runs: int, seed: int, rounds: int = 1, scenario: str = "paper-study",
           sim_seed: int | None = None, base: dict | None = None, space: dict | None = None,
           out_path: str | None = None, per_channel: bool = False, log=sys.stderr) -> dict:
    space = space or SPACES[controller]
    if base is None:
        base = copy.deepcopy(load_config(scenario)["controller"][controller]["channels"])
    tie = space.get("tie", {})
    rnd = random.Random(seed)
    per_round = [runs // rounds + (1 if r < runs % rounds else 0) for r in range(rounds)]
    fo = open(out_path, "w") if out_path else None
    best = None
    records: list[dict] = []
    i = 0
    try:
        for r, n_r in enumerate(per_round):
            # the round's first flight: the base (round 0) or the per-channel composition (--per-channel)
            first = copy.deepcopy(base) if r == 0 else (
                per_channel_base(records, space["vary"], tie) if per_channel else None)
            if r > 0 and first is not None and any(first == q["gains"] for q in records):
                first = None  # already flown
            centre = ranges = None
            for j in range(n_r):
                if j == 0 and first is not None:
                    g = first
                else:
                    if centre is None:  # then sample around the best flight so far
                        centre = base if r == 0 else best["gains"]
                        ranges = space["vary"] if r == 0 else narrowed(space["vary"], centre, r)
                    g = sample(centre, ranges, tie, rnd)
                d = fly(controller, g, scenario, sim_seed)
                rec = {"run": i, "round": r, "J": d["J"], "rank": rank(d), "ok": d["ok"],
                       "mechanism": d.get("mechanism"),
                       "metrics": {k: v for k, v in d.items() if k not in ("gain_segments",)},
                       "gains": g}
                if "gain_segments" in d:
                    rec["gain_segments"] = d["gain_segments"]
                if per_channel:
                    records.append(rec)
                if fo:
                    fo.write(json.dumps(rec) + "\n")
                    fo.flush()
                if best is None or rec["rank"] < best["rank"]:
                    best = rec
                    print(f"{i} r{r} J={d['J']:.4f} ok={d['ok']} mech={d.get('mechanism')} "
                          f"z={d['rmse_z']:.4f} att={d['rmse_att']:.4f}", file=log, flush=True)
                i += 1
    finally:
        if fo:
            fo.close()
    return {"controller": controller, "scenario": scenario, "runs": runs, "rounds": rounds, "seed": seed,
            "per_channel": per_channel,
            "objective": best["J"], "ok": best["ok"], "mechanism": best["mechanism"],
            "metrics": best["metrics"], "gains": best["gains"], "best_run": best["run"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", required=True, choices=sorted(SPACES))
    ap.add_argument("--runs", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random search")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--scenario", default="paper-study")
    ap.add_argument("--sim-seed", type=int, default=None, help="run.seed of the flights (default: the config's)")
    ap.add_argument("--base", help="JSON file {channel: {gain: value}} to start from (default: the packaged defaults)")
    ap.add_argument("--space", help='JSON file {"vary": {channel: {gain: [lo, hi]}}, "tie": {...}}')
    ap.add_argument("--per-channel", action="store_true",
                    help="re-centre each round on the best flight per channel group, not the best overall")
    ap.add_argument("--out", help="write every run as a JSON line here")
    a = ap.parse_args(argv)
    base = json.loads(Path(a.base).read_text()) if a.base else None
    space = json.loads(Path(a.space).read_text()) if a.space else None
    res = search(a.controller, a.runs, a.seed, a.rounds, a.scenario, a.sim_seed, base, space, a.out,
                 a.per_channel)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
