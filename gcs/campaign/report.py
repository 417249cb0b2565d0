"""`campaign report DIR` and `campaign export DIR`.

Statistics (over the flights that completed; a crashed flight has no meaningful RMSE):
- per controller and metric: mean with a 95 % Student t-interval, mean +- t_{0.975, n-1} s / sqrt(n)
  (scipy.stats.t); n = 1 gives no interval;
- success rate: complete / all flights of the controller, with the outcome counts;
- paired comparisons of every pair of controllers on the flights they share (same scenario, seed, draw and
  sampled values: paired by construction, see spec.py): mean difference, the paired t-test
  (scipy.stats.ttest_rel) and the Wilcoxon signed-rank test (scipy.stats.wilcoxon), two-sided p-values;
- figures (matplotlib, Agg): a box plot per metric across controllers, and each metric against each sampled
  numeric parameter;
- the worst flights per controller (by the campaign's rank metric, failures first) with the `asmc-gcs fly`
  command that replays each;
- for a sweep campaign (spec.py ``sweep``, one factor at a time), per factor and level and controller: the
  success rate and the mean of SWEEP_METRICS over the completed flights, the range of levels around the nominal
  over which every flight completed ("holds"), and a figure per factor (success and each metric against the
  level, a line per controller: where each controller breaks);
- for a `tune` directory, each Optuna study in the file: trials, the best J and its gains, and Optuna's figures
  (optimisation history, parameter importances; gcs/campaign/tune.py tune_figures), drawn again from the study.
Written to DIR/report/report.md, report.json and the PNGs.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from itertools import combinations
from pathlib import Path
from typing import Any

import numpy as np

from gcs.campaign.flight import METRIC_COLUMNS
from gcs.campaign.store import FIELDS, db_path, open_existing

REPORT_METRICS = ("z_rmse", "z_iae", "attitude_rmse", "attitude_iae", "phi_ce", "theta_ce", "psi_ce", "z_ce")
SWEEP_METRICS = ("z_rmse", "attitude_rmse")


class ReportError(ValueError):
    """A bad report option: one line."""


def mean_ci95(x: np.ndarray) -> tuple[float, float | None, float | None]:
    """Mean and the 95 % t-interval (None, None for fewer than 2 values)."""
    from scipy import stats

    m = float(np.mean(x))
    if x.size < 2:
        return m, None, None
    half = float(stats.t.ppf(0.975, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def paired(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Paired t-test and Wilcoxon signed-rank on a - b (None where undefined: n < 2, all differences 0)."""
    from scipy import stats

    d = a - b
    out: dict[str, Any] = {"n": int(d.size), "mean_diff": float(np.mean(d)) if d.size else None,
                           "t_p": None, "wilcoxon_p": None}
    if d.size >= 2 and np.any(d != 0):
        out["t_p"] = float(stats.ttest_rel(a, b).pvalue)
        try:
            out["wilcoxon_p"] = float(stats.wilcoxon(a, b).pvalue)
        except ValueError:
            pass
    return out


def analyse(rows: list[dict], rank_metric: str, worst_n: int, metrics: tuple[str, ...] = REPORT_METRICS,
            baseline: str | None = None) -> dict[str, Any]:
    """The report's numbers from the store's rows: ``metrics`` (flights-table metric names), paired comparisons
    of every pair of controllers, or only of ``baseline`` against each other one."""
    controllers = sorted({r["controller"] for r in rows})
    rep: dict[str, Any] = {"flights": len(rows), "controllers": {}, "paired": [], "worst": {},
                           "ci": "95 % Student t-interval", "tests": "paired t-test and Wilcoxon signed-rank",
                           "metrics": list(metrics)}
    ok = [r for r in rows if r["outcome"] == "complete"]
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        good = [r for r in ok if r["controller"] == c]
        outcomes: dict[str, int] = {}
        for r in mine:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        stats = {}
        for m in metrics:
            x = np.array([r["metrics"][m] for r in good if r["metrics"].get(m) is not None], dtype=float)
            if x.size:
                mean, lo, hi = mean_ci95(x)
                stats[m] = {"n": int(x.size), "mean": mean, "ci95": [lo, hi]}
        rep["controllers"][c] = {"flights": len(mine), "success_rate": len(good) / len(mine) if mine else 0.0,
                                 "outcomes": outcomes, "metrics": stats}
        col = rank_metric.replace(".", "_")
        bad = [r for r in mine if r["outcome"] != "complete"]
        worst = bad + sorted([r for r in good if r["metrics"].get(col) is not None],
                             key=lambda r: -r["metrics"][col])
        rep["worst"][c] = [{"flight_key": r["flight_key"], "outcome": r["outcome"], "reason": r["reason"],
                            rank_metric: r["metrics"].get(col), "run_dir": r["run_dir"] if r["kept"] else None,
                            "replay": r["replay"]} for r in worst[:worst_n]]
    by_pair: dict[tuple[str, str, str], dict[str, dict]] = {}
    for r in ok:
        key = (r["scenario"], r["runner"], json.dumps([r["seed"], r["draw"], r["sampled"]], sort_keys=True))
        by_pair.setdefault(key, {})[r["controller"]] = r
    pairs = list(combinations(controllers, 2)) if baseline is None else [(baseline, c) for c in controllers
                                                                          if c != baseline]
    for a, b in pairs:
        both = [v for v in by_pair.values() if a in v and b in v]
        for m in metrics:
            xa = np.array([v[a]["metrics"][m] for v in both if v[a]["metrics"].get(m) is not None
                           and v[b]["metrics"].get(m) is not None], dtype=float)
            xb = np.array([v[b]["metrics"][m] for v in both if v[a]["metrics"].get(m) is not None
                           and v[b]["metrics"].get(m) is not None], dtype=float)
            rep["paired"].append({"a": a, "b": b, "metric": m, **paired(xa, xb)})
    return rep


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.4g}"


def holds(levels: list[float], success: list[float | None]) -> tuple[float, float] | None:
    """The widest run of levels around the nominal 1 over which every flight completed (success 1; None, a level
    not flown yet, ends the run too), as (lowest, highest); None if the nominal itself failed or is not flown."""

    def ok(i: int) -> bool:
        v = success[i]
        return v is not None and v >= 1.0

    i0 = levels.index(1.0)
    if not ok(i0):
        return None
    lo = hi = i0
    while lo > 0 and ok(lo - 1):
        lo -= 1
    while hi < len(levels) - 1 and ok(hi + 1):
        hi += 1
    return levels[lo], levels[hi]


def analyse_sweep(rows: list[dict], spec: Any, metrics: tuple[str, ...] = SWEEP_METRICS) -> list[dict[str, Any]]:
    """Per factor of ``spec.sweep`` (a CampaignSpec): for each level (ascending) and controller the flights, the
    success rate and the mean of each metric over the completed flights (None if none completed), and the range
    of levels each controller holds. Rows are matched to points by their draw (the nominal point is draw 0)."""
    controllers = sorted({r["controller"] for r in rows})
    draw_of: dict[tuple[str, float], int] = {(p.factor, p.level): p.draw for p in spec.sweep_points()}
    out = []
    for f in spec.sweep:
        levels = sorted(f.levels)
        per: dict[str, dict[str, Any]] = {}
        for c in controllers:
            succ: list[float | None] = []
            means: dict[str, list[float | None]] = {m: [] for m in metrics}
            n_flights = []
            for lv in levels:
                d = 0 if lv == 1.0 else draw_of[(f.name, lv)]
                mine = [r for r in rows if r["controller"] == c and r["draw"] == d]
                good = [r for r in mine if r["outcome"] == "complete"]
                n_flights.append(len(mine))
                succ.append(len(good) / len(mine) if mine else None)
                for m in metrics:
                    x = [r["metrics"][m] for r in good if r["metrics"].get(m) is not None]
                    means[m].append(float(np.mean(x)) if x else None)
            per[c] = {"flights": n_flights, "success_rate": succ, "mean": means, "holds": holds(levels, succ)}
        out.append({"factor": f.name, "keys": list(f.keys), "levels": levels, "controllers": per})
    return out


def sweep_markdown(sweep: list[dict[str, Any]]) -> list[str]:
    """The sweep's tables: per factor a row per level, a cell per controller (success, then the metrics)."""
    if not sweep:
        return []
    ms = list(next(iter(sweep[0]["controllers"].values()))["mean"]) if sweep[0]["controllers"] else []
    lines = ["", "## Robustness sweep (one factor at a time)", "",
             f"Each cell: success rate over the level's flights, then the mean {' / '.join(ms)} of the completed "
             "ones; a level multiplies the factor's keys in the scenario. \"holds\": the levels around 1 over which "
             "every flight completed (-: not even the nominal)."]
    for f in sweep:
        cs = list(f["controllers"])
        lines += ["", f"### {f['factor']} ({', '.join(f['keys'])})", "",
                  "| level | " + " | ".join(cs) + " |", "|---" * (1 + len(cs)) + "|"]
        for i, lv in enumerate(f["levels"]):
            cells = []
            for c in cs:
                d = f["controllers"][c]
                if d["success_rate"][i] is None:
                    cells.append("not flown")
                    continue
                vals = " / ".join(_fmt(d["mean"][m][i]) for m in ms)
                cells.append(f"{d['success_rate'][i]:.0%} {vals}")
            lines.append(f"| {lv:g} | " + " | ".join(cells) + " |")
        hold = []
        for c in cs:
            h = f["controllers"][c]["holds"]
            hold.append("-" if h is None else f"{h[0]:g}-{h[1]:g}")
        lines.append("| holds | " + " | ".join(hold) + " |")
    return lines


def draw_sweep_figures(sweep: list[dict[str, Any]], out: Path) -> list[str]:
    """One figure per factor: success rate and each metric against the level, a line per controller (a metric's
    point is missing where no flight of that level completed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for f in sweep:
        cs = list(f["controllers"])
        ms = list(f["controllers"][cs[0]]["mean"]) if cs else []
        fig, axes = plt.subplots(1, 1 + len(ms), figsize=(4.2 * (1 + len(ms)), 3.4))
        lv = f["levels"]
        for c in cs:
            d = f["controllers"][c]
            axes[0].plot(lv, [np.nan if s is None else 100 * s for s in d["success_rate"]], marker="o", label=c)
            for ax, m in zip(axes[1:], ms, strict=True):
                ys = [np.nan if v is None else v for v in d["mean"][m]]
                ax.plot(lv, ys, marker="o", label=c)
        axes[0].set_ylabel("success (%)")
        axes[0].set_ylim(-5, 105)
        for ax, m in zip(axes[1:], ms, strict=True):
            ax.set_ylabel(f"{m} (mean of completed)")
        for ax in axes:
            ax.set_xlabel(f"{f['factor']} level (x scenario value)")
            ax.axvline(1.0, color="0.8", lw=0.8, zorder=0)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{f['factor']}: where each controller breaks", fontsize=10)
        fig.tight_layout()
        fn = out / f"sweep_{f['factor']}.png"
        fig.savefig(fn, dpi=90)
        plt.close(fig)
        files.append(str(fn))
    return files


def markdown(rep: dict[str, Any]) -> str:
    metrics = rep.get("metrics", REPORT_METRICS)
    lines = [f"# Campaign report ({rep['flights']} flights)", "",
             f"Means over completed flights with the {rep['ci']}; paired tests: {rep['tests']} (two-sided).", "",
             "| controller | flights | success | outcomes | " + " | ".join(metrics) + " |",
             "|---" * (4 + len(metrics)) + "|"]
    for c, d in rep["controllers"].items():
        cells = []
        for m in metrics:
            s = d["metrics"].get(m)
            if s is None:
                cells.append("-")
            else:
                lo, hi = s["ci95"]
                cells.append(_fmt(s["mean"]) + ("" if lo is None else f" [{_fmt(lo)}, {_fmt(hi)}]"))
        oc = ", ".join(f"{k} {v}" for k, v in sorted(d["outcomes"].items()))
        lines.append(f"| {c} | {d['flights']} | {d['success_rate']:.0%} | {oc} | " + " | ".join(cells) + " |")
    lines += ["", "## Paired comparisons (a - b on the same seeds and draws)", "",
              "| a | b | metric | n | mean a-b | t-test p | Wilcoxon p |", "|---|---|---|---|---|---|---|"]
    for p in rep["paired"]:
        lines.append(f"| {p['a']} | {p['b']} | {p['metric']} | {p['n']} | {_fmt(p['mean_diff'])} | "
                     f"{_fmt(p['t_p'])} | {_fmt(p['wilcoxon_p'])} |")
    lines += sweep_markdown(rep.get("sweep", []))
    lines += ["", "## Worst flights", ""]
    for c, ws in rep["worst"].items():
        for w in ws:
            lines.append(f"- {c} `{w['flight_key']}` {w['outcome']}"
                         + (f" ({w['reason']})" if w["reason"] else "")
                         + f", run dir {w['run_dir'] or 'removed'}: `{w['replay']}`")
    for t in rep.get("tune", []):
        lines += ["", f"## Tuning study {t['study']}", "",
                  f"{t['trials']} complete trials ({t['failed']} failed); best J = {_fmt(t['best_value'])} "
                  f"(trial {t['best_trial']}); trial 0 J = {_fmt(t['first_value'])}:", "",
                  "```", *(f"{k} = {v:.4g}" for k, v in sorted(t["best_params"].items())), "```"]
        lines += [f"![{Path(f).stem}]({Path(f).name})" for f in t["figures"]]
    if rep.get("figures"):
        lines += ["", "## Figures", ""] + [f"![{Path(f).stem}]({Path(f).name})" for f in rep["figures"]]
    return "\n".join(lines) + "\n"


def draw_figures(rows: list[dict], out: Path, metrics: tuple[str, ...] = REPORT_METRICS,
                 per_parameter: bool = True) -> list[str]:
    """Box plot per metric across controllers; each metric against each numeric sampled parameter (unless
    ``per_parameter`` is False: a sweep draws its own figures per factor instead)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["outcome"] == "complete"]
    controllers = sorted({r["controller"] for r in ok})
    files = []
    for m in metrics:
        data = [[r["metrics"][m] for r in ok if r["controller"] == c and r["metrics"].get(m) is not None]
                for c in controllers]
        if not any(data):
            continue
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.boxplot(data, tick_labels=controllers)
        ax.set_title(m)
        fig.tight_layout()
        f = out / f"box_{m}.png"
        fig.savefig(f, dpi=90)
        plt.close(fig)
        files.append(str(f))
    params = sorted({k for r in ok for k, v in r["sampled"].items()
                     if isinstance(v, (int, float)) and not isinstance(v, bool)}) if per_parameter else []
    for p in params:
        for m in ("z_rmse", "attitude_rmse"):
            fig, ax = plt.subplots(figsize=(5, 3.5))
            for c in controllers:
                pts = [(r["sampled"][p], r["metrics"][m]) for r in ok if r["controller"] == c
                       and p in r["sampled"] and r["metrics"].get(m) is not None]
                if pts:
                    xs, ys = zip(*pts, strict=True)
                    ax.scatter(xs, ys, label=c, s=12)
            ax.set_xlabel(p)
            ax.set_ylabel(m)
            ax.legend(fontsize=7)
            fig.tight_layout()
            f = out / f"{m}_vs_{p}.png"
            fig.savefig(f, dpi=90)
            plt.close(fig)
            files.append(str(f))
    return files


def write_report(campaign_dir: Path, worst_n: int = 5, figures: bool = True, echo: bool = True,
                 console=None, metrics: tuple[str, ...] = REPORT_METRICS,
                 baseline: str | None = None) -> dict[str, Any]:
    """Analyse DIR's database and write DIR/report/ (report.md, report.json, PNGs); print the markdown."""
    store = open_existing(campaign_dir)
    try:
        rows = store.rows()
        meta = store.meta()
    finally:
        store.close()
    rank_metric = "attitude.rmse"
    spec_path = meta.get("spec_path")
    spec = None
    if spec_path and Path(spec_path).exists() and meta.get("kind", "campaign") == "campaign":
        try:
            import yaml  # type: ignore[import-untyped]

            raw = yaml.safe_load(Path(spec_path).read_text()) or {}
            rank_metric = raw.get("rank_metric", rank_metric)
            if isinstance(raw, dict) and "sweep" in raw:
                spec = sweep_spec(spec_path, meta.get("spec_hash"))
        except (OSError, ValueError):
            pass
    known = set(METRIC_COLUMNS)
    bad = [m for m in metrics if m not in known]
    if bad:
        raise ReportError(f"--metrics: {bad[0]!r} is not a metric; expected flights-table names such as "
                          f"z_rmse, phi_rmse, attitude_rmse, z_ce")
    present = sorted({r["controller"] for r in rows})
    if baseline is not None and baseline not in present:
        raise ReportError(f"--baseline: {baseline!r} flew no flight here; controllers: {', '.join(present)}")
    rep = analyse(rows, rank_metric, worst_n, tuple(metrics), baseline)
    rep["campaign"] = meta
    out = Path(campaign_dir) / "report"
    out.mkdir(exist_ok=True)
    if spec is not None and rows:
        rep["sweep"] = analyse_sweep(rows, spec)
    if figures and rows:
        rep["figures"] = draw_figures(rows, out, tuple(metrics), per_parameter=spec is None)
        if spec is not None:
            rep["figures"] += draw_sweep_figures(rep["sweep"], out)
    if meta.get("kind") == "tune":
        rep["tune"] = tune_studies(db_path(campaign_dir), out if figures else None)
    (out / "report.json").write_text(json.dumps(rep, indent=1, default=float) + "\n")
    md = markdown(rep)
    (out / "report.md").write_text(md)
    if echo:
        print(md, file=sys.stdout)
        print(f"report written to {out}", file=sys.stderr)
    return rep


def sweep_spec(spec_path: str, spec_hash: str | None) -> Any:
    """The sweep campaign's spec, read again from its file; refused (ReportError) if the file no longer is the
    campaign the database holds (the points are matched to rows by draw index)."""
    from gcs.campaign.spec import SpecError, load_spec

    try:
        spec = load_spec(spec_path)
    except SpecError as e:
        raise ReportError(f"the sweep's campaign file no longer loads: {e}") from None
    if spec.spec_hash != spec_hash:
        raise ReportError(f"{spec_path} has changed since the campaign ran (spec {spec.spec_hash}, the database's "
                          f"{spec_hash}): its sweep points cannot be matched to the flights")
    return spec


def tune_studies(db: Path, out: Path | None) -> list[dict[str, Any]]:
    """Each Optuna study in a tune directory's database: trials, best value and gains, and (out given) its
    figures drawn again."""
    import optuna
    from optuna.trial import TrialState

    from gcs.campaign.tune import tune_figures

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = f"sqlite:///{db}"
    res = []
    for name in sorted(optuna.get_all_study_names(storage)):
        study = optuna.load_study(study_name=name, storage=storage)
        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        failed = study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
        best = study.best_trial if done else None
        first = min(done, key=lambda t: t.number) if done else None  # trial 0: the defaults with start_from_defaults
        res.append({"study": name, "trials": len(done), "failed": len(failed),
                    "best_trial": best.number if best else None, "best_value": best.value if best else None,
                    "best_params": best.params if best else {},
                    "first_value": first.value if first else None,
                    "figures": tune_figures(study, out) if out is not None else []})
    return res


def export(campaign_dir: Path, csv_path: str | None = None, parquet_path: str | None = None) -> int:
    """The flights table flat (sampled values as ``p_<key>`` columns, metrics as columns) to CSV and/or
    Parquet; returns the number of rows."""
    store = open_existing(campaign_dir)
    try:
        rows = store.rows()
    finally:
        store.close()
    pkeys = sorted({k for r in rows for k in r["sampled"]})
    names = [f for f in FIELDS if f != "sampled"] + [f"p_{k}" for k in pkeys] + list(METRIC_COLUMNS)
    flat = [{**{f: r[f] for f in FIELDS if f != "sampled"}, **{f"p_{k}": r["sampled"].get(k) for k in pkeys},
             **{c: r["metrics"].get(c) for c in METRIC_COLUMNS}} for r in rows]
    if parquet_path:
        import pyarrow as pa
        import pyarrow.parquet as pq

        cols = {n: [f.get(n) for f in flat] for n in names}
        for n in cols:  # a mixed column (a choice of numbers and names) as text
            kinds = {type(v) for v in cols[n] if v is not None}
            if len(kinds) > 1 and not kinds <= {int, float}:
                cols[n] = [None if v is None else str(v) for v in cols[n]]
        pq.write_table(pa.table(cols), parquet_path)
    if csv_path:
        fh = sys.stdout if csv_path == "-" else open(csv_path, "w", newline="")  # noqa: SIM115
        try:
            w = csv.DictWriter(fh, fieldnames=names)
            w.writeheader()
            w.writerows(flat)
        finally:
            if fh is not sys.stdout:
                fh.close()
    return len(rows)
