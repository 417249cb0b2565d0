"""Why the ASMC's altitude RMSE grows on a lighter plant (the robustness sweep, docs/paper.md section 9); prints
one JSON object.

    python bench/light_plant.py [--seed 1] [--mass-scales 0.5,0.75,1.0]

The ASMC on paper-study-rig with the plant's mass scaled (the controller keeps the nominal model): per mass
scale, over the last 2 s of each altitude segment after the first (bench/paper_pairings.py ``settled_offsets``),
the settled offset true z - reference, the mean adaptive gain Pi_z and surface s_z, kappa_z Pi_z (where the
adaptive law of eq. (34) stops: |s| = kappa Pi) and the error that leaves, kappa_z Pi_z / lambda_z. A lighter
plant responds more to the nominal-model command: a constant lumped disturbance that Pi_z has to balance, so
Pi_z settles higher and the offset kappa Pi / lambda with it. ``ablations``: at the first mass scale, the same
flight without the auxiliary system and with the z gain fixed (pi_bar 1e-9): outcome and altitude RMSE.
In-process campaign flights, 60 s each.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from paper_pairings import SETTLE_S, fly, settled_offsets  # noqa: E402

from asmc_link.common.config import load_config  # noqa: E402


def windows(tel: dict) -> np.ndarray:
    """The rows of the settled windows settled_offsets averages over."""
    t, ref = tel["t_s"], tel["ref_z_m"]
    edges = [float(t[0])] + [float(t[i]) for i in np.flatnonzero(np.diff(ref) != 0) + 1] + [float(t[-1])]
    m = np.zeros(t.size, dtype=bool)
    for a, b in zip(edges[1:-1], edges[2:], strict=True):
        m |= (t >= b - SETTLE_S) & (t < b) & (t > a)
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--mass-scales", default="0.5,0.75,1.0")
    a = ap.parse_args()
    z = load_config("paper-study-rig")["controller"]["asmc"]["channels"]["z"]
    out = []
    with tempfile.TemporaryDirectory(prefix="light-plant-") as d:
        for ms in (float(x) for x in a.mass_scales.split(",")):
            row, tel = fly("paper-study-rig", "asmc", a.seed, (f"uncertainty.mass_scale={ms!r}",), Path(d))
            offs, _ = settled_offsets(tel)
            w = windows(tel)
            pi, s = float(np.mean(tel["gain_z"][w])), float(np.mean(tel["s_z"][w]))
            out.append({"mass_scale": ms, "z_rmse_m": row["metrics"]["z_rmse"],
                        "settled_z_offset_m": offs, "mean_pi_z": pi, "mean_s_z": s,
                        "kappa_pi_z": z["kappa"] * pi, "kappa_pi_over_lambda_m": z["kappa"] * pi / z["lam"]})
        abl = []
        first = out[0]["mass_scale"]
        for name, sets in (("no auxiliary system", ("controller.asmc.auxiliary=false",)),
                           ("z gain fixed", ("controller.asmc.channels.z.pi_bar=1e-9",))):
            row, _ = fly("paper-study-rig", "asmc", a.seed, (f"uncertainty.mass_scale={first!r}", *sets), Path(d),
                         require_complete=False)
            abl.append({"case": name, "mass_scale": first, "outcome": row["outcome"], "reason": row["reason"],
                        "z_rmse_m": row["metrics"]["z_rmse"]})
    print(json.dumps({"seed": a.seed, "kappa_z": z["kappa"], "lambda_z": z["lam"], "cases": out,
                      "ablations": abl}, indent=1))


if __name__ == "__main__":
    main()
