"""`asmc-gcs compare`: fly several controllers (or ASMC ablation variants, or the ASMC under each saturation
pairing) on the same scenario and seeds.

Every flight is a real session (``gcs.session.fly.fly_session``: simulator and controller processes over MAVLink),
with its own free loopback ports so that two can fly at once (``jobs``, at most 2 by default on a 2-core
machine). All flights of a study share the scenario, vehicle profile, uncertainty, disturbances and, per seed,
the noise; only the controller (or the variant's ``--set`` list) differs.

The study directory ``<output-dir>/<time>-compare-<scenario>/`` (``-ablation-`` for ablations, ``-pairings-``
for the saturation pairings) holds:

- ``<label>-seed<N>/``: one run directory per flight (docs/architecture.md, section 6, with its own plots/);
- ``metrics.json``: per label per seed the run's ``tracking.full`` metrics, and per label the mean and the
  sample standard deviation (ddof = 1; 0 for one seed) over the seeds, the ratios label / baseline (ASMC,
  or the ablation baseline) for ours and for the paper's Table 4;
- ``table.md``: the same as Markdown tables, ours (mean ± std) beside the paper's Table 4;
- ``plots/``: the overlaid figures (``gcs.analysis.plots``, first seed of each label) and ``metrics_bars.png``
  (Fig. 18 layout: ours and the paper's, normalised to the baseline).

Metrics are those of ``gcs.analysis.metrics`` over the mission (``tracking.full``), on ground truth against the
reference, effort on the saturated input u_sat. The paper's absolute numbers cannot be reproduced as defined
(docs/paper.md, section 7): read the ratios and the ranking.
"""

from __future__ import annotations

import copy
import json
import math
import socket
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asmc_link.common.config import ConfigError, load_config

CHANNELS = ("z", "phi", "theta", "psi")
ERROR_KEYS = ("rmse", "iae", "ise")
EFFORT_KEYS = ("cse", "csa", "ce")
CHANNEL_KEYS = (*ERROR_KEYS, "max_abs_e", *EFFORT_KEYS)
DEFAULT_CONTROLLERS = ("asmc", "smc", "fts", "pid")
# Our controller name -> its column in the paper's Table 4 (fts: the [13] Labbadi-Cherkaoui FTSMC baseline).
PAPER_KEY = {"asmc": "asmc", "smc": "smc", "fts": "ref13"}
MAX_JOBS = 2
# The saturation pairings of `controller.saturation` (asmc_link/onboard/control/saturation.py, issue 12 item 2),
# side by side for the ASMC (`compare --pairings`): what the plant receives and what drives the auxiliary system.
# The baseline is the default, tanh. bench/paper_pairings.py flies the same list in-process and adds the settled
# altitude offsets and delta1_z that this table does not have.
PAIRINGS: tuple[tuple[str, str], ...] = (
    ("tanh", "the default: the mixer receives g(u) of eq. (8), Delta u = u - g(u) (model and plant agree)"),
    ("hard", "eq. (7) on both sides: the mixer receives clip(u), Delta u = u - clip(u) (0 inside the limit)"),
    ("paper", "as printed: the plant hard-saturated (eq. 7), g(u) only the controller's model, Delta u = u - g(u)"),
    ("delivered", "the mixer receives clip(u), Delta u = u - the channels of the rotor speeds it commanded"),
)


class CompareError(Exception):
    def __init__(self, message: str, status: int = 1):
        super().__init__(message)
        self.status = status


# ---------------------------------------------------------------------------------------------------------
# What flies


@dataclass(frozen=True)
class Variant:
    """One line of a study: a label, what it is, and its --set list (a function of the baseline config)."""

    name: str
    description: str
    overrides: Callable[[dict], list[str]]


def _flip_switching(c: dict) -> list[str]:
    return [f"controller.asmc.switching={'tanh' if c['controller']['asmc']['switching'] == 'sign' else 'sign'}"]


def _flip_uncertainty(c: dict) -> list[str]:
    return [f"uncertainty.inertia_scale={1.0 if c['uncertainty']['inertia_scale'] != 1.0 else 1.5}"]


def _ablation_name(v: Variant, c: dict) -> str:
    if v.name == "switching":
        return "switching-" + ("tanh" if c["controller"]["asmc"]["switching"] == "sign" else "sign")
    if v.name == "inertia":
        return "inertia-" + ("1.0" if c["uncertainty"]["inertia_scale"] != 1.0 else "1.5")
    return v.name


# The ablations of the ASMC. Switching and uncertainty flip whatever the baseline has.
ABLATIONS: tuple[Variant, ...] = (
    Variant("baseline", "ASMC as configured", lambda c: []),
    Variant("fixed-gain", "no adaptation: pi_bar = 1e-9 on every channel, so Pi stays at pi0 (eq. 34 with "
            "Pi' ~ 0)", lambda c: [f"controller.asmc.channels.{ch}.pi_bar=1e-9" for ch in CHANNELS]),
    Variant("no-aux", "no auxiliary system: the same ASMC with eq. (17)-(19) switched off (delta = 0), "
            "everything else unchanged", lambda c: ["controller.asmc.auxiliary=false"]),
    Variant("switching", "the other switching function: sign(s) as printed in eq. (32) vs "
            "tanh(s / boundary_layer)", _flip_switching),
    Variant("inertia", "the other parameter uncertainty: plant inertia 1.5x the nominal (Delta I = 0.5 I) "
            "vs 1.0x (none)", _flip_uncertainty),
)


@dataclass
class Flight:
    label: str
    seed: int
    overrides: list[str]
    cfg: dict
    run_dir: Path | None = None
    result: dict = field(default_factory=dict)
    wall_s: float = 0.0


@dataclass
class Study:
    kind: str  # compare | ablation | pairings
    scenario: str
    labels: list[str]
    baseline: str
    variants: dict[str, dict]  # label -> {controller, overrides, description}
    seeds: list[int]
    flights: list[Flight]
    base_cfg: dict
    user_overrides: list[str]
    notes: list[str] = field(default_factory=list)


def known_controllers() -> list[str]:
    """Controller types the controller process can build (its factory registry)."""
    from asmc_link.onboard.control import factory

    return sorted(factory.REGISTRY)


def _load(scenario: str, config_file: str | None, overrides: Sequence[str]) -> dict:
    try:
        return load_config(scenario=scenario, config_file=config_file, overrides=list(overrides))
    except ConfigError as e:
        raise CompareError(str(e), status=2) from None


def _base_overrides(vehicle: str | None, duration: float | None) -> list[str]:
    out = []
    if vehicle is not None:
        out.append(f"vehicle.profile={vehicle}")
    if duration is not None:
        out.append(f"run.duration_s={duration}")
    return out


def plan(scenario: str, seeds: Sequence[int], controllers: Sequence[str] | None = None, ablations: bool = False,
         overrides: Sequence[str] = (), config_file: str | None = None, vehicle: str | None = None,
         duration: float | None = None, pairings: bool = False) -> Study:
    """Every flight's resolved configuration, or CompareError before anything flies."""
    from gcs.analysis.metrics import PAPER_TABLE4_LABELS  # numpy: not at parser build

    if not seeds:
        raise CompareError("no seeds given", status=2)
    if len(set(seeds)) != len(seeds):
        raise CompareError(f"duplicate seeds in {','.join(map(str, seeds))}", status=2)
    user = [*_base_overrides(vehicle, duration), *overrides]
    base_cfg = _load(scenario, config_file, user)
    known = known_controllers()
    notes: list[str] = []
    variants: dict[str, dict] = {}
    if ablations and pairings:
        raise CompareError("--ablations and --pairings are two different studies: choose one", status=2)
    if pairings:
        if controllers:
            raise CompareError("--pairings flies the ASMC under each saturation pairing: leave out --controllers",
                               status=2)
        if base_cfg["controller"]["type"] != "asmc":
            raise CompareError(f"--pairings needs controller.type asmc, got {base_cfg['controller']['type']!r}",
                               status=2)
        if any(o.startswith("controller.saturation=") for o in user):
            raise CompareError("--pairings sets controller.saturation itself: leave it out of --set", status=2)
        for name, desc in PAIRINGS:
            variants[name] = {"controller": "asmc", "overrides": [f"controller.saturation={name}"],
                              "description": desc}
        kind = "pairings"
        baseline = PAIRINGS[0][0]
    elif ablations:
        if controllers:
            raise CompareError("--ablations flies ASMC variants: leave out --controllers", status=2)
        if base_cfg["controller"]["type"] != "asmc":
            raise CompareError(f"--ablations needs controller.type asmc, got {base_cfg['controller']['type']!r}",
                               status=2)
        for v in ABLATIONS:
            label = _ablation_name(v, base_cfg)
            ov = v.overrides(base_cfg)
            ctrl = next((o.split("=", 1)[1] for o in ov if o.startswith("controller.type=")), "asmc")
            variants[label] = {"controller": ctrl, "overrides": ov, "description": v.description}
        kind = "ablation"
        baseline = "baseline"
    else:
        if controllers is None:
            controllers = [c for c in DEFAULT_CONTROLLERS if c in known]
            missing = [c for c in DEFAULT_CONTROLLERS if c not in known]
            if missing:
                notes.append(f"not in the controller registry yet, skipped: {', '.join(missing)}")
        controllers = [c.strip() for c in controllers if c.strip()]
        if not controllers:
            raise CompareError("no controllers given", status=2)
        if len(set(controllers)) != len(controllers):
            raise CompareError(f"duplicate controllers in {','.join(controllers)}", status=2)
        unknown = [c for c in controllers if c not in known]
        if unknown:
            raise CompareError(f"unknown controller {', '.join(map(repr, unknown))}: the controller registry "
                               f"has {', '.join(known)} (nothing flown)", status=2)
        for c in controllers:
            variants[c] = {"controller": c, "overrides": [f"controller.type={c}"],
                           "description": PAPER_TABLE4_LABELS.get(PAPER_KEY.get(c, ""), c)}
        kind = "compare"
        baseline = "asmc" if "asmc" in controllers else controllers[0]
    flights = []
    for label, var in variants.items():
        for seed in seeds:
            ov = [*var["overrides"], *user, f"run.seed={seed}"]
            flights.append(Flight(label, int(seed), ov, _load(scenario, config_file, ov)))
    return Study(kind, base_cfg["scenario"]["name"], list(variants), baseline, variants, list(seeds), flights,
                 base_cfg, user, notes)


# ---------------------------------------------------------------------------------------------------------
# Flying


class _Ports:
    """Free loopback UDP ports, never the same one twice in a study."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._used: set[int] = set()

    def take(self) -> int:
        with self._lock:
            while True:
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind(("127.0.0.1", 0))
                    p = s.getsockname()[1]
                if p not in self._used:
                    self._used.add(p)
                    return p


def _fly_one(f: Flight, ports: _Ports | None) -> Flight:
    from gcs.session.fly import fly_session

    assert f.run_dir is not None
    cfg = copy.deepcopy(f.cfg)
    if ports is not None:
        cfg["links"]["instance"] = 0
        cfg["links"]["hil_port"], cfg["links"]["gcs_port"], cfg["links"]["api_port"] = (
            ports.take(), ports.take(), ports.take())
        cfg["links"]["onboard_port"] = ports.take()
    t0 = time.monotonic()
    try:
        f.result = fly_session(cfg, f.run_dir, show_progress=False)
    except Exception as e:  # noqa: BLE001 - one flight's failure is reported, the others go on
        f.result = {"status": 1, "error": f"{type(e).__name__}: {e}"}
    f.wall_s = time.monotonic() - t0
    return f


def make_study_dir(study: Study, output_dir: str | None) -> Path:
    base = Path(output_dir or study.base_cfg["run"]["output_dir"])
    name = f"{time.strftime('%Y%m%d-%H%M%S')}-{study.kind}-{study.scenario}"
    d, n = base / name, 1
    while d.exists():
        n += 1
        d = base / f"{name}-{n}"
    d.mkdir(parents=True)
    return d


def fly_all(study: Study, study_dir: Path, jobs: int = MAX_JOBS,
            on_done: Callable[[Flight, int, int], None] | None = None) -> None:
    """Fly every flight of the study, ``jobs`` at a time, each in ``study_dir/<label>-seed<N>/``."""
    fixed_ports = any(o.startswith("links.") for o in study.user_overrides)
    ports = None if fixed_ports else _Ports()
    if fixed_ports:
        jobs = 1  # the user chose the ports: flights cannot share them
    for f in study.flights:
        f.run_dir = study_dir / f"{f.label}-seed{f.seed}"
        f.run_dir.mkdir(parents=True)
    total = len(study.flights)
    if jobs <= 1:
        for i, f in enumerate(study.flights):
            _fly_one(f, ports)
            if on_done:
                on_done(f, i + 1, total)
        return
    pool = ThreadPoolExecutor(max_workers=jobs)
    try:
        futs = [pool.submit(_fly_one, f, ports) for f in study.flights]
        for i, fut in enumerate(as_completed(futs)):
            if on_done:
                on_done(fut.result(), i + 1, total)
    except KeyboardInterrupt:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


# ---------------------------------------------------------------------------------------------------------
# Aggregation


def _mean_std(vals: list[float | None]) -> dict[str, Any]:
    xs = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
    n = len(xs)
    if n == 0:
        return {"mean": None, "std": None, "n": 0}
    m = sum(xs) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1)) if n > 1 else 0.0
    return {"mean": m, "std": sd, "n": n}


def aggregate(tracking: list[dict]) -> dict[str, dict[str, dict[str, Any]]]:
    """Mean and sample std over seeds of each channel metric: {channel|attitude: {metric: {mean, std, n}}}."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for ch in (*CHANNELS, "attitude"):
        keys = ERROR_KEYS if ch == "attitude" else CHANNEL_KEYS
        out[ch] = {k: _mean_std([t.get(ch, {}).get(k) for t in tracking]) for k in keys}
    return out


def ratios(summary: dict, baseline: str) -> dict[str, dict[str, dict[str, float | None]]]:
    out: dict[str, dict[str, dict[str, float | None]]] = {}
    base = summary.get(baseline, {})
    for label, chans in summary.items():
        out[label] = {}
        for ch, ks in chans.items():
            out[label][ch] = {}
            for k, v in ks.items():
                b = base.get(ch, {}).get(k, {}).get("mean")
                out[label][ch][k] = v["mean"] / b if v["mean"] is not None and b else None
    return out


def paper_ratios(labels: Sequence[str], baseline: str) -> dict[str, dict[str, dict[str, float]]]:
    from gcs.analysis.metrics import paper_table4  # numpy: not at parser build

    t4 = paper_table4()
    pb = PAPER_KEY.get(baseline)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for label in labels:
        pk = PAPER_KEY.get(label)
        if pk is None or pb is None:
            continue
        out[label] = {ch: {k: t4[pk][ch][k] / t4[pb][ch][k] for k in ERROR_KEYS} for ch in ("z", "attitude")}
    return out


def _rel(p: Path | None, base: Path) -> str | None:
    if p is None:
        return None
    try:
        return str(p.relative_to(base))
    except ValueError:
        return str(p)


def collect(study: Study, study_dir: Path, wall_s: float) -> dict[str, Any]:
    """The study's metrics.json content."""
    from gcs.analysis.metrics import CONTRACT, PAPER_TABLE4_LABELS, paper_table4  # (numpy: see plan)

    runs: dict[str, dict[str, Any]] = {label: {} for label in study.labels}
    for f in study.flights:
        m = f.result.get("metrics") or {}
        row: dict[str, Any] = {"run_dir": _rel(f.run_dir, study_dir), "status": f.result.get("status", 1),
                               "wall_s": round(f.wall_s, 3)}
        if f.result.get("error"):
            row["error"] = f.result["error"]
        if m:
            row["tracking"] = m.get("tracking", {}).get("full", {})
            row["estimation"] = m.get("estimation", {})
            row["samples"] = m.get("samples")
        runs[f.label][str(f.seed)] = row
    summary = {label: aggregate([r["tracking"] for r in runs[label].values() if r.get("status") == 0
                                 and "tracking" in r]) for label in study.labels}
    c = study.base_cfg
    out: dict[str, Any] = {
        "kind": study.kind,
        "scenario": study.scenario,
        "vehicle_profile": c["vehicle"]["profile"],
        "duration_s": c["run"]["duration_s"] or c["scenario"]["duration_s"],
        "seeds": study.seeds,
        "labels": study.labels,
        "baseline": study.baseline,
        "variants": study.variants,
        "overrides": study.user_overrides,
        "uncertainty": c["uncertainty"],
        "disturbance": c["disturbance"],
        "metrics_window": "tracking.full: every sample in MISSION state; ground truth vs reference; effort on u_sat",
        "contract": CONTRACT,
        "std": "sample standard deviation over seeds (ddof = 1; 0 for one seed)",
        "runs": runs,
        "summary": summary,
        "ratios": ratios(summary, study.baseline),
        "wall_time_s": round(wall_s, 2),
        "notes": study.notes,
    }
    if study.kind == "compare":
        out["paper"] = {"table4": paper_table4(), "labels": PAPER_TABLE4_LABELS,
                        "key": {lab: PAPER_KEY[lab] for lab in study.labels if lab in PAPER_KEY},
                        "ratios": paper_ratios(study.labels, study.baseline)}
    return out


# ---------------------------------------------------------------------------------------------------------
# table.md


def fmt(v: float | None) -> str:
    return "–" if v is None else f"{v:.4g}"


def fmt_ms(s: dict[str, Any] | None) -> str:
    if not s or s.get("mean") is None:
        return "–"
    return f"{s['mean']:.4g} ± {s['std']:.2g}" if s.get("n", 0) > 1 else f"{s['mean']:.4g}"


def fmt_ratio(r: float | None) -> str:
    return "–" if r is None else f"×{r:.3g}"


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def table4_rows(data: dict) -> list[tuple[str, str, str, str, str, str]]:
    """(metric, label, ours mean ± std, ours ratio, paper value, paper ratio) of the Table 4 metrics."""
    paper = data.get("paper", {})
    t4, pkey, pr = paper.get("table4", {}), paper.get("key", {}), paper.get("ratios", {})
    rows = []
    for ch in ("z", "attitude"):
        for k in ERROR_KEYS:
            name = f"{'Σ attitude' if ch == 'attitude' else 'altitude'} {k.upper()}"
            for label in data["labels"]:
                s = data["summary"][label][ch][k]
                pv = t4.get(pkey.get(label, ""), {}).get(ch, {}).get(k)
                rows.append((name, label, fmt_ms(s), fmt_ratio(data["ratios"][label][ch][k]), fmt(pv),
                             fmt_ratio(pr.get(label, {}).get(ch, {}).get(k)) if pv is not None else "–"))
    return rows


def channel_cells(data: dict, ch: str, k: str) -> list[str]:
    return [f"{fmt_ms(data['summary'][lab][ch][k])} ({fmt_ratio(data['ratios'][lab][ch][k])})"
            for lab in data["labels"]]


def write_table(data: dict, path: Path) -> None:
    from gcs.analysis.metrics import PAPER_TABLE4_LABELS  # numpy: not at parser build

    base = data["baseline"]
    title = {"compare": "Controller comparison", "ablation": "ASMC ablations",
             "pairings": "ASMC saturation pairings"}.get(data["kind"], data["kind"])
    lines = [f"# {title}: scenario {data['scenario']}", ""]
    dist = data["disturbance"]["channels"]
    lines += [
        f"- vehicle profile **{data['vehicle_profile']}**; uncertainty (plant / nominal): "
        + ", ".join(f"{k} {v:g}" for k, v in data["uncertainty"].items()),
        "- channel disturbances d = A sin(w t): "
        + ", ".join(f"{ch} {d['amplitude']:g} sin({d['omega_rad_s']:g} t)" for ch, d in dist.items())
        + f"; {len(data['disturbance']['events'])} force/torque events",
        f"- seeds {', '.join(map(str, data['seeds']))}; {data['duration_s']:g} s simulated per flight; "
        f"extra settings: {' '.join(data['overrides']) or 'none'}",
        f"- metrics: {data['contract']}",
        f"- window: {data['metrics_window']}",
        f"- mean ± std: {data['std']}; (×r) = mean / mean of **{base}**",
    ]
    for n in data.get("notes", []):
        lines.append(f"- note: {n}")
    if data["kind"] == "compare":
        lines += ["- the paper's Table 4 numbers cannot be reproduced as defined (docs/paper.md, section 7: a 0.5 m "
                  "step from rest alone gives an altitude RMSE far above 0.0045): compare the ratios and the "
                  "ranking, not the absolute values. The paper's column [13] ("
                  + PAPER_TABLE4_LABELS["ref13"].removeprefix("[13] ") + ") is shown beside our fts."]
    lines.append("")
    lines += ["## Variants", "", _row(["label", "controller", "what", "--set"]), _row(["---"] * 4)]
    for lab in data["labels"]:
        v = data["variants"][lab]
        lines.append(_row([lab, v["controller"], v["description"],
                           " ".join(f"`{o}`" for o in v["overrides"]) or "–"]))
    lines.append("")
    if data["kind"] == "compare":
        lines += ["## Table 4 metrics: ours beside the paper", "",
                  _row(["metric", "controller", "ours (mean ± std)", f"ours / {base}", "paper (Table 4)",
                        f"paper / {base}"]), _row(["---"] * 6)]
        lines += [_row(r) for r in table4_rows(data)]
    else:
        lines += ["## Altitude and Σ attitude errors", "",
                  _row(["metric", "variant", "ours (mean ± std)", f"/ {base}"]), _row(["---"] * 4)]
        lines += [_row(r[:4]) for r in table4_rows(data)]
    lines += ["", "## Tracking error per channel (mean ± std (× ratio))", "",
              _row(["channel", "metric", *data["labels"]]), _row(["---"] * (2 + len(data["labels"])))]
    for ch in (*CHANNELS, "attitude"):
        for k in (*ERROR_KEYS, "max_abs_e") if ch != "attitude" else ERROR_KEYS:
            lines.append(_row([ch if ch != "attitude" else "Σ attitude", k.upper(), *channel_cells(data, ch, k)]))
    lines += ["", "## Control effort on u_sat per channel (Fig. 18 metrics; the paper gives no numbers)", "",
              _row(["channel", "metric", *data["labels"]]), _row(["---"] * (2 + len(data["labels"])))]
    for ch in CHANNELS:
        for k in EFFORT_KEYS:
            lines.append(_row([ch, k.upper(), *channel_cells(data, ch, k)]))
    lines += ["", "## Flights", "", _row(["label", "seed", "status", "run directory", "wall s"]),
              _row(["---"] * 5)]
    for lab in data["labels"]:
        for seed, r in data["runs"][lab].items():
            st = "ok" if r["status"] == 0 else f"failed ({r['status']}): {r.get('error', '')}"
            lines.append(_row([lab, seed, st, f"`{r['run_dir']}`", f"{r['wall_s']:.1f}"]))
    lines += ["", f"Wall time of the study: {data['wall_time_s']:.1f} s.", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


# ---------------------------------------------------------------------------------------------------------
# The whole study


def run_study(study: Study, output_dir: str | None = None, jobs: int = MAX_JOBS, figures: bool = True,
              run_plots: bool = True, on_done: Callable[[Flight, int, int], None] | None = None) -> dict[str, Any]:
    """Fly, collect, write metrics.json, table.md and figures. Returns {'status', 'dir', 'data', 'files', ...}."""
    t0 = time.monotonic()
    study_dir = make_study_dir(study, output_dir)
    interrupted = False
    try:
        fly_all(study, study_dir, jobs=jobs, on_done=on_done)
    except KeyboardInterrupt:
        interrupted = True
    data = collect(study, study_dir, time.monotonic() - t0)
    files = {"metrics": str(study_dir / "metrics.json"), "table": str(study_dir / "table.md")}
    (study_dir / "metrics.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    failed = [f for f in study.flights if f.result.get("status", 1) != 0]
    ok = len(study.flights) - len(failed)
    if figures and ok and not interrupted:
        from gcs.analysis import plots
        from gcs.analysis.report import report

        rep = report([study_dir], run_plots=run_plots)
        files["overlay"] = rep["overlay"]
        if run_plots:
            files["runs"] = rep["runs"]
        paper = data.get("paper", {})
        title = (f"Fig. 18 layout — {study.kind} on {study.scenario} · vehicle {data['vehicle_profile']} · "
                 f"seeds {', '.join(map(str, study.seeds))}")
        files["bars"] = str(plots.plot_bars(data["summary"], study.labels, study.baseline,
                                            study_dir / "plots" / "metrics_bars.png",
                                            paper=paper.get("table4"), paper_key=paper.get("key"), title=title))
    data["wall_time_s"] = round(time.monotonic() - t0, 2)
    data["files"] = {k: v for k, v in files.items() if k != "runs"}
    (study_dir / "metrics.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    write_table(data, study_dir / "table.md")
    result: dict[str, Any] = {"status": 0, "dir": str(study_dir), "data": data, "files": files}
    if interrupted:
        result.update(status=130, error="interrupted")
    elif failed:
        f = failed[0]
        result.update(status=1, error=f"{len(failed)} of {len(study.flights)} flights failed; first: "
                                      f"{f.label} seed {f.seed}: {f.result.get('error', 'failed')}")
    return result
