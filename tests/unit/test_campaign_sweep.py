"""The one-factor-at-a-time sweep of a campaign file (gcs/campaign/spec.py ``sweep``) and its report
(gcs/campaign/report.py ``analyse_sweep``): points, values, pairing, refusals (one line, exit 2, nothing flown)
and where each controller breaks. No processes, no cluster."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.__main__ import main as gcs_main
from gcs.campaign.report import analyse_sweep, holds, sweep_markdown
from gcs.campaign.spec import SpecError, load_spec

HEAD = "scenarios: [paper-study-rig]\ncontrollers: [asmc, smc]\nseeds: [1, 2]\n"
SWEEP = ("sweep:\n"
         "  mass: {keys: [uncertainty.mass_scale], levels: [0.5, 1.0, 2.0]}\n"
         "  inertia: {keys: [uncertainty.inertia_scale], levels: [1.0, 2.0]}\n"
         "  dist: {keys: [disturbance.channels.z.amplitude, disturbance.channels.psi.amplitude], "
         "levels: [0, 1, 4]}\n")


def spec_file(tmp_path: Path, body: str, name: str = "s") -> str:
    p = tmp_path / f"{name}.yaml"
    p.write_text(HEAD + body)
    return str(p)


def test_points_share_the_nominal_and_scale_the_scenario_values(tmp_path):
    spec = load_spec(spec_file(tmp_path, SWEEP))
    pts = [(p.draw, p.factor, p.level) for p in spec.sweep_points()]
    assert pts == [(0, "nominal", 1.0), (1, "mass", 0.5), (2, "mass", 2.0), (3, "inertia", 2.0),
                   (4, "dist", 0.0), (5, "dist", 4.0)]
    vals = spec.sweep_values("paper-study-rig")
    assert vals[0] == ()  # the nominal flight is the scenario as it is
    assert vals[1] == (("uncertainty.mass_scale", 0.5),)
    assert vals[3] == (("uncertainty.inertia_scale", 3.0),)  # 2 x the scenario's 1.5, not 2
    assert vals[5] == (("disturbance.channels.z.amplitude", 2.8), ("disturbance.channels.psi.amplitude", 0.4))
    flights = spec.flights("in-process")
    assert len(flights) == 6 * 2 * 2
    by_point: dict[tuple[int, int], set] = {}
    for f in flights:  # every controller flies the same values at each point and seed: paired
        by_point.setdefault((f.seed, f.draw), set()).add(f.sampled)
    assert all(len(v) == 1 for v in by_point.values())
    assert "--set 'uncertainty.mass_scale=2.0'" in next(f for f in flights if f.draw == 2).replay()


def test_the_sweep_is_part_of_the_campaign_hash(tmp_path):
    a = load_spec(spec_file(tmp_path, SWEEP, "a"))
    b = load_spec(spec_file(tmp_path, SWEEP.replace("[0.5, 1.0, 2.0]", "[0.5, 1.0, 3.0]"), "b"))
    plain = load_spec(spec_file(tmp_path, "", "c"))
    assert a.spec_hash != b.spec_hash != plain.spec_hash
    assert plain.sweep == () and plain.sweep_points() == []


BAD = {
    "no nominal level": ("sweep:\n  mass: {keys: [uncertainty.mass_scale], levels: [0.5, 2.0]}\n",
                         "expected the nominal level 1"),
    "negative level": ("sweep:\n  mass: {keys: [uncertainty.mass_scale], levels: [-1, 1]}\n", "levels >= 0"),
    "repeated level": ("sweep:\n  mass: {keys: [uncertainty.mass_scale], levels: [1, 1.0]}\n", "repeats a level"),
    "unknown key": ("sweep:\n  mass: {keys: [uncertainty.masss_scale], levels: [1, 2]}\n", "unknown key"),
    "zero base": ("sweep:\n  z: {keys: [disturbance.channels.z.phase_rad], levels: [1, 2]}\n",
                  "expected a finite non-zero number"),
    "text key": ("sweep:\n  p: {keys: [vehicle.profile], levels: [1, 2]}\n", "expected a finite non-zero number"),
    "key in two factors": ("sweep:\n  a: {keys: [uncertainty.mass_scale], levels: [1, 2]}\n"
                           "  b: {keys: [uncertainty.mass_scale], levels: [1, 3]}\n", "also in factor 'a'"),
    "with params": ("params:\n  uncertainty.kt_scale: {uniform: [0.9, 1.1]}\n"
                    "sweep:\n  mass: {keys: [uncertainty.mass_scale], levels: [1, 2]}\n", "cannot be combined"),
    "missing levels": ("sweep:\n  mass: {keys: [uncertainty.mass_scale]}\n", "expected {keys"),
    "nominal name": ("sweep:\n  nominal: {keys: [uncertainty.mass_scale], levels: [1, 2]}\n", "'nominal' is"),
    "out of range": ("sweep:\n  d: {keys: [disturbance.channels.z.amplitude], levels: [1, 1000]}\n",
                     "disturbance.channels.z.amplitude"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_sweep_is_refused_with_one_line(tmp_path, capsys, case):
    body, needle = BAD[case]
    p = spec_file(tmp_path, body)
    with pytest.raises(SpecError, match="sweep|amplitude"):
        load_spec(p)
    status = gcs_main(["campaign", "run", p, "--dir", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2
    assert len(err) == 1 and needle in err[0] and p in err[0], err
    assert not (tmp_path / "out").exists()


def test_holds_is_the_run_of_complete_levels_around_nominal():
    assert holds([0.5, 0.75, 1.0, 1.5, 2.0], [0.0, 1.0, 1.0, 1.0, 0.5]) == (0.75, 1.5)
    assert holds([0.0, 1.0, 4.0], [1.0, 1.0, 1.0]) == (0.0, 4.0)
    assert holds([0.5, 1.0, 2.0], [1.0, 0.5, 1.0]) is None  # the nominal itself fails
    assert holds([1.0, 2.0, 3.0], [1.0, 0.0, 1.0]) == (1.0, 1.0)  # a gap ends the run
    assert holds([0.5, 1.0, 2.0], [None, 1.0, 1.0]) == (1.0, 2.0)  # a level not flown (yet) ends it too


def test_analyse_sweep_per_level_and_controller(tmp_path):
    spec = load_spec(spec_file(tmp_path, SWEEP))

    def row(c: str, draw: int, seed: int, outcome: str, z: float) -> dict:
        return {"controller": c, "draw": draw, "seed": seed, "outcome": outcome,
                "metrics": {"z_rmse": z, "attitude_rmse": 10 * z}}

    rows = [row(c, d, s, "complete", 0.01 * (d + 1)) for c in ("asmc", "smc") for d in range(6) for s in (1, 2)]
    rows = [r for r in rows if not (r["controller"] == "smc" and r["draw"] == 2)]
    rows = [r for r in rows if not (r["controller"] == "asmc" and r["draw"] == 3)]  # inertia 2: not flown yet
    rows += [row("smc", 2, 1, "crashed", 9.0), row("smc", 2, 2, "complete", 0.5)]  # mass 2: one of two crashed
    sweep = analyse_sweep(rows, spec)
    mass = next(f for f in sweep if f["factor"] == "mass")
    assert mass["levels"] == [0.5, 1.0, 2.0]
    smc, asmc = mass["controllers"]["smc"], mass["controllers"]["asmc"]
    assert smc["success_rate"] == [1.0, 1.0, 0.5] and asmc["success_rate"] == [1.0, 1.0, 1.0]
    assert smc["mean"]["z_rmse"] == pytest.approx([0.02, 0.01, 0.5])  # the crashed flight's 9.0 not averaged
    assert smc["holds"] == (0.5, 1.0) and asmc["holds"] == (0.5, 2.0)
    dist = next(f for f in sweep if f["factor"] == "dist")
    assert dist["controllers"]["asmc"]["mean"]["attitude_rmse"] == pytest.approx([0.5, 0.1, 0.6])
    md = "\n".join(sweep_markdown(sweep))
    assert "### mass (uncertainty.mass_scale)" in md and "| 2 | 100% 0.03 / 0.3 | 50% 0.5 / 5 |" in md
    assert "| holds | 0.5-2 | 0.5-1 |" in md
    inertia = next(f for f in sweep if f["factor"] == "inertia")["controllers"]["asmc"]
    assert inertia["success_rate"] == [1.0, None] and inertia["holds"] == (1.0, 1.0)
    assert "| 2 | not flown | 100% 0.04 / 0.4 |" in md
