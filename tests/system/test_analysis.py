"""`asmc-gcs report` and `asmc-gcs compare` (incl. --ablations) on real short flights."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import fly

from gcs.session import compare

PNG_SIG = b"\x89PNG\r\n\x1a\n"
RUN_FIGS = {f"{kind}_{ch}.png" for kind in ("tracking", "input", "gain") for ch in ("z", "phi", "theta", "psi")}
RUN_FIGS |= {"aux_delta1.png", "experiment_altitude.png"}  # hover-short is altitude-only


def gcs(*args: str, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcs", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def blank_png_size(tmp_path_factory) -> int:
    """Size of an empty figure of the same size and dpi: a drawn figure must be larger."""
    from matplotlib.figure import Figure

    from gcs.analysis import plots

    p = tmp_path_factory.mktemp("blank") / "blank.png"
    fig = Figure(figsize=plots.SIZE, dpi=plots.DPI)
    fig.savefig(p, dpi=plots.DPI)
    return p.stat().st_size


def assert_png(path: Path, blank: int) -> None:
    data = Path(path).read_bytes()
    assert data[:8] == PNG_SIG, path
    assert len(data) > 3 * blank, (path, len(data), blank)


def last_json(proc: subprocess.CompletedProcess) -> dict:
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def hover_run(tmp_path_factory) -> Path:
    proc, result = fly(tmp_path_factory.mktemp("run"), "--scenario", "hover-short", "--duration", "3")
    assert proc.returncode == 0, proc.stderr
    return Path(result["run_dir"])


def test_report_one_run(hover_run, blank_png_size):
    proc = gcs("report", str(hover_run), "--json")
    assert proc.returncode == 0, proc.stderr
    out = last_json(proc)
    files = [Path(f) for f in out["runs"][str(hover_run)]]
    assert {f.name for f in files} == RUN_FIGS
    assert {p.name for p in (hover_run / "plots").glob("*.png")} == RUN_FIGS
    for f in files:
        assert_png(f, blank_png_size)
    assert out["overlay"] == []


def test_report_errors(tmp_path):
    proc = gcs("report", str(tmp_path / "nope"))
    assert proc.returncode != 0
    assert len(proc.stderr.strip().splitlines()) == 1 and "no such run directory" in proc.stderr
    proc = gcs("report", str(tmp_path), "--json")  # a directory without telemetry
    assert proc.returncode != 0 and last_json(proc)["ok"] is False


def test_report_overlay_of_runs(hover_run, tmp_path, blank_png_size):
    proc = gcs("report", str(hover_run), str(hover_run), "--no-run-plots", "--output-dir", str(tmp_path / "ov"),
               "--json")
    assert proc.returncode == 0, proc.stderr
    out = last_json(proc)
    assert out["runs"] == {} and Path(out["overlay_dir"]) == tmp_path / "ov"
    assert {Path(f).name for f in out["overlay"]} == RUN_FIGS
    assert_png(tmp_path / "ov" / "tracking_z.png", blank_png_size)


def test_help():
    for cmd in ("compare", "report"):
        proc = gcs(cmd, "--help")
        assert proc.returncode == 0 and "usage: asmc-gcs " + cmd in proc.stdout


def test_unknown_controller_fails_before_flying(tmp_path):
    out = tmp_path / "out"
    proc = gcs("compare", "--scenario", "hover-short", "--controllers", "asmc,nosuch", "--output-dir", str(out))
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "nosuch" in lines[0] and "registry" in lines[0], proc.stderr
    assert not out.exists()  # nothing flew, no directory was made
    proc = gcs("compare", "--controllers", "nosuch", "--json", "--output-dir", str(out))
    assert proc.returncode != 0 and last_json(proc)["ok"] is False and not out.exists()


def test_bad_config_fails_before_flying(tmp_path):
    proc = gcs("compare", "--scenario", "hover-short", "--set", "controller.asmc.channels.z.alpha=0.1",
               "--output-dir", str(tmp_path / "out"))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_compare_two_controllers_two_seeds(tmp_path, blank_png_size):
    proc = gcs("compare", "--scenario", "hover-short", "--duration", "3", "--controllers", "asmc,smc",
               "--seeds", "1,2", "--output-dir", str(tmp_path), "--no-run-plots", "--json")
    assert proc.returncode == 0, proc.stderr
    out = last_json(proc)
    d = Path(out["dir"])
    data = json.loads((d / "metrics.json").read_text())
    assert data["kind"] == "compare" and data["labels"] == ["asmc", "smc"] and data["seeds"] == [1, 2]
    for c in ("asmc", "smc"):
        assert set(data["runs"][c]) == {"1", "2"}
        for s in ("1", "2"):
            row = data["runs"][c][s]
            assert row["status"] == 0 and (d / row["run_dir"] / "telemetry.csv").is_file()
            assert (d / row["run_dir"] / "config.yaml").is_file()
        z = data["summary"][c]["z"]["rmse"]
        vals = [data["runs"][c][s]["tracking"]["z"]["rmse"] for s in ("1", "2")]
        assert z["n"] == 2 and z["mean"] == pytest.approx(sum(vals) / 2)
        assert z["std"] == pytest.approx(abs(vals[0] - vals[1]) / 2 ** 0.5)
        assert data["summary"][c]["attitude"]["iae"]["mean"] is not None
    assert data["ratios"]["asmc"]["z"]["rmse"] == pytest.approx(1.0)
    assert data["paper"]["ratios"]["smc"]["z"]["rmse"] == pytest.approx(0.0072 / 0.0045)
    # same scenario, vehicle, uncertainty, seed: only the controller differs
    cfgs = [yaml.safe_load((d / data["runs"][c]["1"]["run_dir"] / "config.yaml").read_text()) for c in ("asmc", "smc")]
    assert [c["controller"].pop("type") for c in cfgs] == ["asmc", "smc"]
    assert cfgs[0]["links"]["gcs_port"] != cfgs[1]["links"]["gcs_port"]  # each flight has its own ports
    for c in cfgs:
        c.pop("links")
    assert cfgs[0] == cfgs[1]
    table = (d / "table.md").read_text()
    assert "paper (Table 4)" in table and "0.0045" in table and "70.25" in table and "± " in table
    assert "CSE" in table and "smc" in table
    assert_png(d / "plots" / "metrics_bars.png", blank_png_size)
    for name in ("tracking_z.png", "input_phi.png", "gain_z.png", "aux_delta1.png"):
        assert_png(d / "plots" / name, blank_png_size)
    # report over the compare directory re-makes the overlays
    proc = gcs("report", str(d), "--no-run-plots", "--json")
    assert proc.returncode == 0, proc.stderr
    assert Path(last_json(proc)["overlay_dir"]) == d / "plots"


def test_ablations(tmp_path):
    proc = gcs("compare", "--ablations", "--scenario", "hover-short", "--duration", "3", "--seeds", "1",
               "--output-dir", str(tmp_path), "--no-plots", "--json")
    assert proc.returncode == 0, proc.stderr
    d = Path(last_json(proc)["dir"])
    data = json.loads((d / "metrics.json").read_text())
    # hover-short flies tanh switching and no inertia mismatch: the variants flip both
    assert data["kind"] == "ablation" and data["baseline"] == "baseline"
    assert data["labels"] == ["baseline", "fixed-gain", "no-aux", "switching-sign", "inertia-1.5"]
    assert data["variants"]["no-aux"]["controller"] == "asmc"
    assert "controller.asmc.auxiliary=false" in data["variants"]["no-aux"]["overrides"]
    assert all(data["runs"][lab]["1"]["status"] == 0 for lab in data["labels"])
    table = (d / "table.md").read_text()
    for lab in data["labels"]:
        assert f"| {lab} |" in table
    assert "controller.asmc.switching=sign" in table and "uncertainty.inertia_scale=1.5" in table
    assert "paper (Table 4)" not in table
    cfg = (d / "fixed-gain-seed1" / "config.yaml").read_text()
    assert "pi_bar: 1.0e-09" in cfg


def test_ablations_reject_controllers():
    proc = gcs("compare", "--ablations", "--controllers", "asmc")
    assert proc.returncode == 2 and "--ablations" in proc.stderr


def test_pairings_side_by_side(tmp_path):
    """`compare --pairings`: the ASMC under each saturation pairing through the real processes, one table, ratios
    to the default tanh; the pairing reaches the flight's configuration and changes what the plant receives."""
    proc = gcs("compare", "--pairings", "--scenario", "hover-short", "--duration", "3", "--seeds", "1",
               "--output-dir", str(tmp_path), "--no-run-plots", "--json")
    assert proc.returncode == 0, proc.stderr
    d = Path(last_json(proc)["dir"])
    data = json.loads((d / "metrics.json").read_text())
    assert data["kind"] == "pairings" and data["baseline"] == "tanh"
    assert data["labels"] == [name for name, _ in compare.PAIRINGS] == ["tanh", "hard", "paper", "delivered"]
    assert all(data["runs"][lab]["1"]["status"] == 0 for lab in data["labels"])
    for lab in data["labels"]:
        assert yaml.safe_load((d / f"{lab}-seed1" / "config.yaml").read_text())["controller"]["saturation"] == lab
    table = (d / "table.md").read_text()
    assert table.startswith("# ASMC saturation pairings") and "paper (Table 4)" not in table
    for lab in data["labels"]:
        assert f"| {lab} |" in table
    # at hover u_z is ~0.5 u_max: tanh delivers g(u) < u, the clipping pairings deliver u itself
    csa = {lab: data["summary"][lab]["z"]["csa"]["mean"] for lab in data["labels"]}
    assert csa["hard"] != csa["tanh"] and csa["paper"] != csa["tanh"]
    assert (d / "plots" / "metrics_bars.png").stat().st_size > 0  # the overlays know a pairings directory


@pytest.mark.parametrize("args, needle", [(("--pairings", "--controllers", "asmc"), "--pairings"),
                                          (("--pairings", "--ablations"), "choose one"),
                                          (("--pairings", "--set", "controller.saturation=hard"), "--set"),
                                          (("--pairings", "--set", "controller.type=smc"), "controller.type asmc")])
def test_pairings_refused_before_flying(tmp_path, args, needle):
    proc = gcs("compare", *args, "--output-dir", str(tmp_path / "out"))
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "out").exists()


def test_aggregate_mean_std():
    runs = [{"z": {"rmse": 1.0}, "attitude": {"iae": 2.0}}, {"z": {"rmse": 3.0}, "attitude": {"iae": None}}]
    agg = compare.aggregate(runs)
    assert agg["z"]["rmse"] == {"mean": 2.0, "std": pytest.approx(2 ** 0.5), "n": 2}
    assert agg["attitude"]["iae"] == {"mean": 2.0, "std": 0.0, "n": 1}
    assert agg["phi"]["rmse"] == {"mean": None, "std": None, "n": 0}
    r = compare.ratios({"a": agg, "b": compare.aggregate([{"z": {"rmse": 4.0}}])}, "a")
    assert r["b"]["z"]["rmse"] == pytest.approx(2.0) and r["b"]["phi"]["rmse"] is None
