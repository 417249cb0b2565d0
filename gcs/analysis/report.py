"""`asmc-gcs report`: the paper's figures from run directories (docs/architecture.md, section 6).

One run directory (``telemetry.csv``, ``config.yaml``, ``metrics.json``) gets ``RUN/plots/*.png`` in the
layout of the paper's Figs. 6-17 (and Figs. 20-26 for altitude-only scenarios such as the experiments
hover-push and altitude-steps); see ``gcs.analysis.plots`` for the list. Several runs, or a compare directory written
by ``asmc-gcs compare``, also get overlaid figures (one line per controller or variant, one figure per
channel): in ``COMPARE/plots/`` for a compare directory, else in ``--output-dir`` (default: the runs' common
parent directory + ``/overlay-plots``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml  # type: ignore[import-untyped]

from asmc_link.common.protocol import FlightState

COMPARE_MANIFEST = "metrics.json"  # a compare directory's metrics.json has kind compare, ablation or pairings


class ReportError(Exception):
    """A one-line reason why a report cannot be made."""


@dataclass
class Run:
    """One flight on disk, loaded for plotting."""

    path: Path
    tel: dict[str, np.ndarray]
    cfg: dict[str, Any]
    metrics: dict[str, Any] | None
    label: str = ""
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))  # time since the mission started, s

    @property
    def scenario(self) -> str:
        return str(self.cfg.get("scenario", {}).get("name", "?"))

    @property
    def controller(self) -> str:
        return str(self.cfg.get("controller", {}).get("type", "?"))

    @property
    def profile(self) -> str:
        return str(self.cfg.get("vehicle", {}).get("profile", "?"))

    @property
    def seed(self) -> Any:
        return self.cfg.get("run", {}).get("seed", "?")

    def u_max(self, channel: str) -> float | None:
        try:
            prof = self.cfg["vehicle"]["profiles"][self.profile]
            return float(prof["u_max_z_n" if channel == "z" else f"u_max_{channel}"])
        except (KeyError, TypeError, ValueError):
            return None

    def altitude_only(self) -> bool:
        """True when phi, theta and psi references are constant 0 (the experiments' layout applies)."""
        refs = self.cfg.get("scenario", {}).get("references", {})
        try:
            return all(all(float(v) == 0.0 for _, v in refs[ch]) for ch in ("phi", "theta", "psi"))
        except (KeyError, TypeError, ValueError):
            return False

    def push_events(self) -> list[tuple[float, float]]:
        evs = self.cfg.get("disturbance", {}).get("events", []) or []
        out = []
        for e in evs:
            try:
                out.append((float(e["t_s"]), float(e["duration_s"])))
            except (KeyError, TypeError, ValueError):
                continue
        return out


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as f:
        names = f.readline().strip().split(",")
    arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if arr.shape[0] == 0 or arr.shape[1] != len(names):
        raise ReportError(f"{path}: no telemetry rows")
    return {n: arr[:, i] for i, n in enumerate(names)}


def _read_config(path: Path) -> dict[str, Any]:
    from asmc_link.common.config import ConfigError, load_config

    try:
        return load_config(config_file=str(path))
    except ConfigError:  # a run from an older schema: plot what it says anyway
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
        if not isinstance(data, dict):
            raise ReportError(f"{path}: not a configuration mapping") from None
        return data


def load_run(path: str | Path, label: str | None = None) -> Run:
    p = Path(path)
    if not p.is_dir():
        raise ReportError(f"{p}: no such run directory")
    csv = p / "telemetry.csv"
    if not csv.is_file():
        raise ReportError(f"{p}: no telemetry.csv (not a run directory, or the flight wrote no telemetry)")
    try:
        tel = read_csv(csv)
    except (OSError, ValueError) as e:
        raise ReportError(f"{csv}: unreadable: {e}") from None
    for col in ("t_s", "state", "ref_z_m", "true_z_m", "usat_z", "u_z", "gain_z", "delta1_z"):
        if col not in tel:
            raise ReportError(f"{csv}: no column {col}")
    cfg_path = p / "config.yaml"
    cfg = _read_config(cfg_path) if cfg_path.is_file() else {}
    metrics = None
    if (p / "metrics.json").is_file():
        try:
            metrics = json.loads((p / "metrics.json").read_text())
        except (OSError, ValueError):
            metrics = None
    run = Run(p, tel, cfg, metrics)
    run.label = label or run.controller
    mission = np.flatnonzero(tel["state"] == float(FlightState.MISSION))
    t0 = tel["t_s"][mission[0]] if mission.size else tel["t_s"][0]
    run.t = tel["t_s"] - t0
    return run


def is_compare_dir(path: str | Path) -> bool:
    m = Path(path) / COMPARE_MANIFEST
    if not m.is_file() or (Path(path) / "telemetry.csv").exists():
        return False
    try:
        return json.loads(m.read_text()).get("kind") in ("compare", "ablation", "pairings")
    except (OSError, ValueError, AttributeError):
        return False


def compare_runs(compare_dir: str | Path) -> tuple[list[tuple[str, Any, Path]], dict[str, Any]]:
    """(label, seed, run_dir) of every successful flight of a compare directory, in flight order."""
    d = Path(compare_dir)
    manifest = json.loads((d / COMPARE_MANIFEST).read_text())
    out = []
    for label in manifest.get("labels", []):
        for seed, row in manifest.get("runs", {}).get(label, {}).items():
            if row.get("status") == 0:
                rd = Path(row["run_dir"])
                out.append((label, seed, rd if rd.is_absolute() else d / rd))
    return out, manifest


def _unique_labels(runs: list[Run]) -> None:
    """Controller names, plus the seed or directory name where two runs would share a label."""
    labels = [r.controller for r in runs]
    if len(set(labels)) < len(labels):
        labels = [f"{r.controller} seed {r.seed}" for r in runs]
    if len(set(labels)) < len(labels):
        labels = [r.path.name for r in runs]
    for r, lab in zip(runs, labels, strict=True):
        r.label = lab


def report(paths: list[str | Path], output_dir: str | Path | None = None, run_plots: bool = True,
           overlay: bool | None = None) -> dict[str, Any]:
    """Write the figures; returns {'runs': {run_dir: [png, ...]}, 'overlay_dir': ..., 'overlay': [png, ...]}.

    ``paths``: run directories and/or compare directories. ``run_plots``: each run's own figures into
    RUN/plots. ``overlay``: overlaid figures (default: when there is more than one run or a compare dir).
    """
    from gcs.analysis import plots

    if not paths:
        raise ReportError("no run directory given")
    runs: list[Run] = []
    overlay_dir: Path | None = Path(output_dir) if output_dir else None
    compare_dir = None
    labelled = False
    for p in paths:
        if is_compare_dir(p):
            entries, _manifest = compare_runs(p)
            if not entries:
                raise ReportError(f"{p}: the comparison has no successful flight")
            compare_dir = Path(p)
            for label, _seed, rd in entries:
                runs.append(load_run(rd, label=label))
            labelled = True
        else:
            runs.append(load_run(p))
    if not labelled:
        _unique_labels(runs)
    result: dict[str, Any] = {"runs": {}, "overlay": [], "overlay_dir": None}
    if run_plots:
        for r in runs:
            result["runs"][str(r.path)] = [str(x) for x in plots.plot_run(r, r.path / "plots")]
    if overlay is None:
        overlay = len(runs) > 1 or compare_dir is not None
    if overlay:
        if compare_dir is not None:
            # one line per label: its first seed (lines of several seeds differ only by noise)
            seen: dict[str, Run] = {}
            for r in runs:
                seen.setdefault(r.label, r)
            chosen = list(seen.values())
            overlay_dir = overlay_dir or compare_dir / "plots"
        else:
            chosen = runs
            if overlay_dir is None:
                parent = Path(os.path.commonpath([str(r.path.resolve()) for r in runs]))
                if parent in [r.path.resolve() for r in runs]:
                    parent = parent.parent
                overlay_dir = parent / "overlay-plots"
        result["overlay_dir"] = str(overlay_dir)
        result["overlay"] = [str(x) for x in plots.plot_overlay(chosen, overlay_dir)]
    return result
