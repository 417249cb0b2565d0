"""The yaw swing at the 40 s step of paper-study-rig (issue 12, item 7), as an ablation; prints one JSON object.

    python bench/yaw_swing.py [--seed 1] [--cases asmc,smc] [--markdown]

At t = 40 s psi_d steps 0.7 -> -0.5 rad while theta_d steps -0.5 -> 0.7 rad at phi ~ 0.7 rad, and psi first
climbs to about +1.5 rad: the wrong way. Each case removes one candidate cause and measures whether the swing
goes: the controller (SMC, [13], PID), the ASMC's yaw adaptive gain (fixed: pi_bar 1e-9) and auxiliary system
(off), the wrap of the yaw error at +-pi (the largest |psi_d - psi| is printed: below pi, the wrap never acts),
the yaw disturbance (0), the sign of the yaw step (reversed: 0.7 -> 1.9), and the Euler kinematics
psi' = (q sin phi + r cos phi) / cos theta, which eq. (5) drops (it takes r for psi'): no roll during the pitch
step (phi_d 0 from 35 s), or no pitch step (theta_d held at -0.5).

Per case: ``swing_rad``, the largest move of psi away from the new reference in the 6 s after the step (psi - psi
at the step, signed towards the wrong side; the step is found in the telemetry's ref_psi_rad), when it peaks,
and over 40-42 s the integrals of the two kinematic terms, q sin(phi) / cos(theta) (the pitch rate seen as yaw)
and r cos(phi) / cos(theta) (what the yaw torque moves), from the simulator's ground truth; and the flight's
outcome (an ablation may crash at another time of the flight: the swing is measured all the same).
Flights are in-process campaign flights (bench/paper_pairings.py ``fly``), 60 s each.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from paper_pairings import fly  # noqa: E402

SCENARIO = "paper-study-rig"
STEP_S = 40.0
AFTER_S = 6.0
KIN_S = 2.0
# Yaw only: with every channel's gain fixed the study crashes long before 40 s (roll/pitch need the adaptation).
FIXED_YAW_GAIN = ("controller.asmc.channels.psi.pi_bar=1e-9",)
# (label, controller, --set list, what it removes)
CASES: tuple[tuple[str, str, tuple[str, ...], str], ...] = (
    ("asmc", "asmc", (), "nothing: the ASMC as configured"),
    ("smc", "smc", (), "the ASMC: the classical SMC"),
    ("fts", "fts", (), "the ASMC: [13]"),
    ("pid", "pid", (), "the ASMC: the PID"),
    ("asmc fixed yaw gain", "asmc", FIXED_YAW_GAIN, "the yaw channel's adaptive gain (Pi_psi stays at Pi(0))"),
    ("asmc no aux", "asmc", ("controller.asmc.auxiliary=false",), "the auxiliary system (delta = 0)"),
    ("asmc no yaw disturbance", "asmc", ("disturbance.channels.psi.amplitude=0.0",), "the yaw disturbance"),
    ("asmc yaw step reversed", "asmc", ("scenario.references.psi=[[0.0, -0.5], [15.0, 0.7], [40.0, 1.9]]",),
     "the sign of the yaw step (+1.2 rad instead of -1.2)"),
    ("asmc no roll at 40 s", "asmc", ("scenario.references.phi=[[0.0, 0.5], [20.0, -0.5], [35.0, 0.0]]",),
     "sin(phi) in the kinematics: phi_d 0 from 35 s"),
    ("asmc no pitch step", "asmc", ("scenario.references.theta=[[0.0, -0.5]]",),
     "q in the kinematics: theta_d held at -0.5"),
)


def swing(tel: dict) -> dict:
    """The wrong-way move of psi after the last yaw step (the 40 s one), and the kinematic integrals."""
    ref = tel["ref_psi_rad"]
    i0 = int(np.flatnonzero(np.diff(ref) != 0)[-1] + 1)  # the first row with the new reference
    t = tel["t_s"] - tel["t_s"][i0] + STEP_S
    psi, phi, th = tel["true_psi_rad"], tel["true_phi_rad"], tel["true_theta_rad"]
    q, r = tel["true_q_rad_s"], tel["true_r_rad_s"]
    w = (t >= STEP_S) & (t <= STEP_S + AFTER_S)
    wrong = -np.sign(ref[i0] - ref[i0 - 1])  # the side away from the new reference
    away = wrong * (psi[w] - psi[i0])
    k = int(np.argmax(away))
    kw = (t >= STEP_S) & (t <= STEP_S + KIN_S)
    dt = float(np.median(np.diff(t)))
    return {"psi_at_step_rad": float(psi[i0]), "swing_rad": float(max(away[k], 0.0)),
            "peak_psi_rad": float(psi[w][k]), "peak_t_s": float(t[w][k]),
            "q_term_rad": float(np.sum(q[kw] * np.sin(phi[kw]) / np.cos(th[kw])) * dt),
            "r_term_rad": float(np.sum(r[kw] * np.cos(phi[kw]) / np.cos(th[kw])) * dt),
            "step_t_s": float(tel["t_s"][i0]), "step_rad": float(ref[i0] - ref[i0 - 1]),
            "max_abs_psi_error_rad": float(np.max(np.abs(ref - psi)))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cases", help="comma-separated case labels to fly (default: all)")
    ap.add_argument("--markdown", action="store_true", help="also print docs/paper.md's table (to stderr)")
    a = ap.parse_args()
    labels = [c[0] for c in CASES]
    chosen = labels if a.cases is None else [x.strip() for x in a.cases.split(",") if x.strip()]
    bad = [x for x in chosen if x not in labels]
    if bad or not chosen:
        raise SystemExit(f"yaw_swing: --cases: {bad[0] if bad else a.cases!r} is not a case; expected some of "
                         f"{', '.join(labels)}")
    out = []
    with tempfile.TemporaryDirectory(prefix="yaw-swing-") as d:
        for label, ctrl, sets, removes in (c for c in CASES if c[0] in chosen):
            row, tel = fly(SCENARIO, ctrl, a.seed, sets, Path(d), require_complete=False)
            out.append({"case": label, "controller": ctrl, "sets": list(sets), "removes": removes,
                        "outcome": row["outcome"], "reason": row["reason"], **swing(tel)})
    print(json.dumps({"scenario": SCENARIO, "seed": a.seed, "cases": out}, indent=1))
    if a.markdown:
        lines = ["| case (what it removes) | psi at 40 s | wrong-way swing (rad) | peak at (s) | "
                 "int q sin(phi)/cos(theta), 40-42 s | int r cos(phi)/cos(theta) | max abs psi error | outcome |",
                 "|---|---|---|---|---|---|---|---|"]
        for c in out:
            lines.append(f"| {c['case']} ({c['removes']}) | {c['psi_at_step_rad']:.2f} | {c['swing_rad']:.2f} | "
                         f"{c['peak_t_s']:.1f} | {c['q_term_rad']:+.2f} | {c['r_term_rad']:+.2f} | "
                         f"{c['max_abs_psi_error_rad']:.2f} | {c['outcome']} |")
        print("\n".join(lines), file=sys.stderr)


if __name__ == "__main__":
    main()
