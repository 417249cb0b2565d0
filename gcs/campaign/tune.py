"""`asmc-gcs tune`: Optuna TPE over one controller's gains, trials asked on the driver (ask/tell) and flown as
Dask tasks on the campaign engine; the study lives in the campaign directory's SQLite file (Optuna RDB storage
``sqlite:///DIR/campaign.sqlite``), next to the flights table, so a rerun resumes it.

Objective, per trial, the mean over the tune file's seeds (the same seeds for every controller: they come from
the file, never from the controller) of

    J = sum_ch w_ch RMSE_ch / reference_ch  +  effort_weight * sum_ch CSA_ch / u_max_ch   (ch = z, phi, theta, psi)

RMSE on ground truth against the reference over the mission (metrics.json); CSA = mean |saturated command|,
normalised by the vehicle profile's channel limit u_max_* (so effort is duration-free and unitless); the weights
w_ch default to 1 (``weights: {psi: 0}`` drops a channel no controller can track, reported apart). A flight
that is not ``complete`` (crashed, fence, failsafe, timeout) scores FAILED_J. For the ASMC a flight whose
adaptation mechanism fails (flight.adaptation_mechanism: Pi rises >= 1.5x after each step and ends <= 0.5x
its peak, in every segment) adds ``mechanism_penalty`` (default 1 for asmc, as the random search that found
the default gains ranked it).

Search spaces: those of the random search that found the default gains (bench/tune_gains.py, removed once
``tune`` replaced it; git history has it): each gain log-uniform in [lo, hi] (uniform when lo = 0), theta tied
to phi. TPE replaces its narrowing rounds and per-channel re-centring; its --base/--space JSON inputs are the
tune file's ``space`` here. The equal-budget tuning of the four controllers (issue 12) is
asmc_link/data/campaigns/tune-rig.yaml; its results are the gains files asmc_link/data/gains/*.yaml.

A trial left RUNNING by a killed tune is re-asked with the same gains (enqueued) and marked failed; its
flights that finished are in the flights table under the same keys and are not flown again.

Tune file (YAML; a campaign file's ``tune:`` section is read the same way)::

    scenario: hover-short
    seeds: [1, 2]
    duration_s: 4.0
    reference: {z: 0.05, phi: 0.05, theta: 0.05, psi: 0.2}   # m, rad, rad, rad
    effort_weight: 0.1
    mechanism_penalty: 1.0                                     # asmc only (default 1 for asmc, else 0)
    set: {run.hil_timeout_ms: 5}
    space: {vary: {z: {lam: [0.5, 20.0]}}, tie: {theta: phi}}  # optional: default SPACES[controller]
    weights: {psi: 0.0}                                        # optional: w_ch, default 1 each
    channels: [z, phi]                                         # optional: search only these channels of the
                                                               # space (the others fly the configured gains)
    around_defaults: 3.0                                       # optional: each range narrowed to [d / f, d f]
                                                               # around the configured gain d (inside the space)
    start_from_defaults: true                                  # optional: trial 0 flies the configured gains

What ``tune`` writes beside the study: DIR/best.json, and Optuna's figures (optuna.visualization.matplotlib)
DIR/report/tune_history.png and DIR/report/tune_importances.png, which ``campaign report DIR`` shows.
Importances: Optuna's default fANOVA evaluator needs scikit-learn (not a dependency); without it Optuna's own
PED-ANOVA evaluator (numpy/scipy only) is used, and the figure's title says which.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml  # type: ignore[import-untyped]

from asmc_link.common.config import ConfigError, load_config
from gcs.campaign.spec import Flight, format_value

CH4 = ("z", "phi", "theta", "psi")
FAILED_J = 100.0
DEFAULT_REFERENCE = {"z": 0.05, "phi": 0.05, "theta": 0.05, "psi": 0.2}
TUNE_KEYS = {"scenario", "seeds", "duration_s", "reference", "effort_weight", "mechanism_penalty", "set", "space",
             "weights", "channels", "around_defaults", "start_from_defaults"}

# The gain search spaces (those of the earlier random search, which found the default gains):
# {"vary": {channel: {gain: [lo, hi]}}, "tie": {"theta": "phi"}}
SPACES: dict[str, dict] = {
    "asmc": {  # pi_min fixed at 0.01; alpha > 1/2 (Theorem 1), kappa > 0.01 (kappa Pi above Pi dt); inside rules.py's
        # floors (z: alpha, beta >= 6, delta1's hover offset; bench/gain_floors.py)
        "vary": {
            "z": {"lam": [0.5, 20.0], "alpha": [6.0, 150.0], "beta": [6.0, 150.0], "pi_bar": [3.0, 300.0],
                  "kappa": [0.03, 1.0], "pi0": [0.1, 10.0], "boundary_layer": [0.01, 0.3]},
            "phi": {"lam": [0.3, 10.0], "alpha": [1.0, 150.0], "beta": [1.0, 150.0], "pi_bar": [3.0, 300.0],
                    "kappa": [0.03, 1.0], "pi0": [0.1, 10.0], "boundary_layer": [0.01, 0.3]},
            "psi": {"lam": [0.1, 10.0], "alpha": [0.6, 30.0], "beta": [0.3, 30.0], "pi_bar": [1.0, 100.0],
                    "kappa": [0.03, 1.0], "pi0": [0.02, 1.0], "boundary_layer": [0.01, 0.3]},
        },
        "tie": {"theta": "phi"},
    },
    "smc": {
        "vary": {
            "z": {"lam": [0.3, 20.0], "k": [0.2, 50.0], "boundary_layer": [0.005, 0.5]},
            "phi": {"lam": [0.3, 10.0], "k": [0.2, 50.0], "boundary_layer": [0.005, 0.5]},
            "psi": {"lam": [0.05, 3.0], "k": [0.02, 3.0], "boundary_layer": [0.005, 0.5]},
        },
        "tie": {"theta": "phi"},
    },
    "fts": {  # q = 0.6, r = 0.5, eps = 0.01 fixed by hand
        "vary": {
            "z": {"c1": [0.3, 2.0], "a": [0.5, 2.5], "b": [0.05, 1.0], "k1": [1.0, 8.0], "k2": [0.1, 3.0],
                  "gamma": [1.0, 40.0], "sigma": [0.003, 0.1], "rho0": [0.3, 2.0], "boundary_layer": [0.02, 0.2]},
            "phi": {"gamma": [0.5, 20.0], "sigma": [0.003, 0.1], "rho0": [0.2, 1.5],
                    "boundary_layer": [0.02, 0.2], "k1": [2.0, 8.0], "c1": [0.5, 1.2], "a": [0.6, 1.3]},
            "psi": {"gamma": [0.05, 2.0], "sigma": [0.01, 0.3], "boundary_layer": [0.02, 0.2]},
        },
        "tie": {"theta": "phi"},
    },
    "pid": {
        "vary": {
            "z": {"k_outer": [2.0, 12.0], "rate_max": [0.4, 2.0], "kp": [5.0, 25.0], "ki": [1.0, 25.0]},
            "phi": {"k_outer": [1.0, 6.0], "rate_max": [0.5, 3.0], "kp": [8.0, 50.0], "ki": [0.5, 15.0],
                    "kd": [0.0, 0.1]},
            "psi": {"k_outer": [0.2, 3.0], "rate_max": [0.1, 1.0], "kp": [0.5, 6.0], "ki": [0.05, 0.8],
                    "i_max": [0.03, 0.3]},
        },
        "tie": {"theta": "phi"},
    },
}


class TuneError(Exception):
    """A bad tune file or option: one line."""


@dataclass(frozen=True)
class TuneSpec:
    """What a tune study flies and scores."""

    controller: str
    scenario: str
    seeds: tuple[int, ...]
    duration_s: float | None
    reference: tuple[tuple[str, float], ...]
    effort_weight: float
    mechanism_penalty: float
    sets: tuple[str, ...]
    space: tuple[tuple[str, str, float, float], ...]  # (channel, gain, lo, hi)
    tie: tuple[tuple[str, str], ...]  # (channel, copies channel)
    sampler_seed: int
    source: str
    weights: tuple[tuple[str, float], ...] = tuple((c, 1.0) for c in sorted(CH4))
    start: tuple[tuple[str, float], ...] = ()  # the first trial's params ("z.lam", value): the configured gains

    @property
    def spec_hash(self) -> str:
        items: list[Any] = [self.controller, self.scenario, self.seeds, self.duration_s, self.reference,
                            self.effort_weight, self.mechanism_penalty, self.sets, self.space, self.tie,
                            self.sampler_seed]
        if any(w != 1.0 for _, w in self.weights):  # default weights keep the hash of studies made before them
            items.append(self.weights)
        if self.start:
            items.append(self.start)
        return hashlib.sha256(json.dumps(items).encode()).hexdigest()[:16]

    def gains(self, params: dict[str, float]) -> tuple[tuple[str, Any], ...]:
        """Trial params {"z.lam": v} as the sorted (config key, value) pairs a flight sets, ties applied."""
        out = {f"controller.{self.controller}.channels.{k}": float(v) for k, v in params.items()}
        for dst, src in self.tie:
            for k, v in params.items():
                ch, g = k.split(".", 1)
                if ch == src:
                    out[f"controller.{self.controller}.channels.{dst}.{g}"] = float(v)
        return tuple(sorted(out.items()))

    def flights(self, params: dict[str, float], runner: str) -> list[Flight]:
        g = self.gains(params)
        return [Flight(self.scenario, self.controller, s, 0, g, self.sets, self.duration_s, runner)
                for s in self.seeds]


def load_tune(controller: str, path: str | None = None, scenario: str | None = None,
              seeds: list[int] | None = None, duration_s: float | None = None, sampler_seed: int = 0) -> TuneSpec:
    """The tune file (optional) with the command line's options over it, validated through the config loader."""
    data: dict[str, Any] = {}
    src = path or "tune"
    if path:
        try:
            raw = yaml.safe_load(Path(path).read_text()) or {}
        except OSError as e:
            raise TuneError(f"{path}: cannot read: {e.strerror or e}") from None
        except yaml.YAMLError as e:
            raise TuneError(f"{path}: not YAML: {str(e).splitlines()[0]}") from None
        if not isinstance(raw, dict):
            raise TuneError(f"{path}: expected a mapping")
        data = raw["tune"] if isinstance(raw.get("tune"), dict) else raw  # a campaign file's tune section
        unknown = sorted(set(data) - TUNE_KEYS)
        if unknown:
            raise TuneError(f"{path}: unknown tune key {unknown[0]!r}; expected one of {', '.join(sorted(TUNE_KEYS))}")
    space = data.get("space") or SPACES.get(controller)
    if space is None:
        raise TuneError(f"{src}: no search space for controller {controller!r} (known: {', '.join(sorted(SPACES))}); "
                        f"give one under space:")
    scenario = scenario or data.get("scenario", "hover-short")
    seeds = seeds or data.get("seeds", [1])
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) and s >= 0 for s in seeds):
        raise TuneError(f"{src}: seeds: expected a list of integers >= 0, got {seeds!r}")
    dur = duration_s if duration_s is not None else data.get("duration_s")
    if dur is not None and (not isinstance(dur, (int, float)) or dur <= 0):
        raise TuneError(f"{src}: duration_s: expected seconds > 0, got {dur!r}")
    ref = {**DEFAULT_REFERENCE, **(data.get("reference") or {})}
    if set(ref) != set(CH4) or not all(isinstance(v, (int, float)) and v > 0 for v in ref.values()):
        raise TuneError(f"{src}: reference: expected {{z, phi, theta, psi}} > 0, got {ref!r}")
    ew = data.get("effort_weight", 0.1)
    if not isinstance(ew, (int, float)) or ew < 0:
        raise TuneError(f"{src}: effort_weight: expected a number >= 0, got {ew!r}")
    mp = data.get("mechanism_penalty", 1.0 if controller == "asmc" else 0.0)
    if not isinstance(mp, (int, float)) or mp < 0:
        raise TuneError(f"{src}: mechanism_penalty: expected a number >= 0, got {mp!r}")
    weights = {c: 1.0 for c in CH4}
    wraw = data.get("weights") or {}
    if not isinstance(wraw, dict) or not set(wraw) <= set(CH4) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in wraw.values()):
        raise TuneError(f"{src}: weights: expected {{channel: number >= 0}} over z, phi, theta, psi, got {wraw!r}")
    weights.update({k: float(v) for k, v in wraw.items()})
    if not any(weights.values()):
        raise TuneError(f"{src}: weights: expected at least one channel with a weight > 0, got {wraw!r}")
    sets = tuple(f"{k}={format_value(v)}" for k, v in (data.get("set") or {}).items())
    rows = []
    try:
        vary = space["vary"]
        only = data.get("channels")
        if only is not None:
            if not isinstance(only, list) or not only or not set(only) <= set(vary):
                raise TuneError(f"{src}: channels: expected a non-empty list of the space's channels "
                                f"({', '.join(vary)}), got {only!r}")
            vary = {ch: gs for ch, gs in vary.items() if ch in only}
        for ch, gs in vary.items():
            for g, (lo, hi) in gs.items():
                if not lo < hi or lo < 0:
                    raise TuneError(f"{src}: space.vary.{ch}.{g}: expected 0 <= low < high, got [{lo}, {hi}]")
                rows.append((str(ch), str(g), float(lo), float(hi)))
        tie = tuple(sorted((str(d), str(s)) for d, s in (space.get("tie") or {}).items() if s in vary))
    except (KeyError, TypeError, ValueError, AttributeError):
        raise TuneError(f"{src}: space: expected {{vary: {{channel: {{gain: [low, high]}}}}, tie: {{...}}}}") \
            from None
    around = data.get("around_defaults")
    if around is not None and (not isinstance(around, (int, float)) or isinstance(around, bool) or around <= 1):
        raise TuneError(f"{src}: around_defaults: expected a factor > 1, got {around!r}")
    start_flag = data.get("start_from_defaults", False)
    if not isinstance(start_flag, bool):
        raise TuneError(f"{src}: start_from_defaults: expected true or false, got {start_flag!r}")
    start: tuple[tuple[str, float], ...] = ()
    if around is not None or start_flag:
        rows, start = _around_defaults(src, controller, scenario, sets, rows, around, start_flag)
    spec = TuneSpec(controller, scenario, tuple(seeds), float(dur) if dur else None,
                    tuple(sorted((k, float(v)) for k, v in ref.items())), float(ew), float(mp), sets, tuple(rows), tie,
                    sampler_seed, src, tuple(sorted(weights.items())), start)
    mid = {f"{ch}.{g}": (lo + hi) / 2 for ch, g, lo, hi in spec.space}
    try:
        for f in spec.flights(mid, "processes")[:1]:
            load_config(f.scenario, overrides=f.overrides())
    except ConfigError as e:
        raise TuneError(f"{src}: {str(e).removeprefix('config error: ')}") from None
    return spec


def _around_defaults(src: str, controller: str, scenario: str, sets: tuple[str, ...], rows: list, around,
                     start_flag: bool) -> tuple[list, tuple[tuple[str, float], ...]]:
    """The space's rows narrowed to [d / around, d around] around each configured gain d (kept inside the
    space; a gain at 0 keeps its range), and the configured gains clipped into them as the first trial."""
    try:
        cfg = load_config(scenario, overrides=[f"controller.type={controller}", *sets])
        chans = cfg["controller"][controller]["channels"]
    except (ConfigError, KeyError) as e:
        raise TuneError(f"{src}: cannot read the configured {controller} gains: {e}") from None
    out, start = [], []
    for ch, g, lo, hi in rows:
        d = chans.get(ch, {}).get(g)
        if not isinstance(d, (int, float)):
            raise TuneError(f"{src}: space.vary.{ch}.{g}: not a gain of controller.{controller}.channels.{ch}")
        if around is not None and d > 0 and min(hi, d * around) > max(lo, d / around):
            lo, hi = max(lo, d / around), min(hi, d * around)
        out.append((ch, g, lo, hi))
        start.append((f"{ch}.{g}", float(min(max(d, lo), hi))))
    return out, tuple(sorted(start)) if start_flag else ()


def flight_score(row: dict, spec: TuneSpec, u_max: dict[str, float]) -> float:
    """J of one flight (module docstring)."""
    m = row["metrics"]
    if row["outcome"] != "complete" or any(m.get(f"{c}_rmse") is None for c in CH4):
        return FAILED_J
    ref, w = dict(spec.reference), dict(spec.weights)
    j = sum(w[c] * m[f"{c}_rmse"] / ref[c] for c in CH4)
    if spec.effort_weight:
        j += spec.effort_weight * sum((m.get(f"{c}_csa") or 0.0) / u_max[c] for c in CH4)
    if spec.mechanism_penalty and m.get("asmc_mechanism") == 0.0:
        j += spec.mechanism_penalty
    return float(j)


def run_tune(engine, spec: TuneSpec, store, campaign_dir: Path, n_trials: int, in_process: bool = False,
             timeout_s: float | None = None, retries: int = 1, show_progress: bool = True,
             console=None) -> dict[str, Any]:
    """Until the study has ``n_trials`` finished trials: ask (up to one trial per worker in the air), fly its
    seeds as Dask tasks, tell the mean J. Returns the best trial and the --set lines for its gains."""
    import optuna
    from distributed import as_completed
    from optuna.distributions import BaseDistribution, FloatDistribution
    from optuna.trial import TrialState
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    runner = "in-process" if in_process else "processes"
    storage = f"sqlite:///{store.path}"
    name = f"tune-{spec.controller}-{spec.spec_hash}"
    # The sampler's seed advances with the trials already in the study: a resumed study reseeded with the same
    # seed would draw its random start-up trials again (the same gains, flights found in the table, nothing
    # learnt). Deterministic for a given history, which is all a resume can promise.
    try:
        n_before = len(optuna.load_study(study_name=name, storage=storage).trials)
    except KeyError:
        n_before = 0
    sampler = optuna.samplers.TPESampler(seed=spec.sampler_seed + n_before, constant_liar=True)
    study = optuna.create_study(study_name=name, storage=storage, direction="minimize", sampler=sampler,
                                load_if_exists=True)
    if n_before == 0 and spec.start:  # a new study: its first trial flies the configured gains
        study.enqueue_trial(dict(spec.start))
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):  # left by a killed tune
        study.enqueue_trial(t.params)
        study.tell(t.number, state=TrialState.FAIL)
    dists: dict[str, BaseDistribution] = {f"{ch}.{g}": FloatDistribution(lo, hi, log=lo > 0)
                                          for ch, g, lo, hi in spec.space}
    cfg = load_config(spec.scenario)
    prof = cfg["vehicle"]["profiles"][cfg["vehicle"]["profile"]]
    u_max = {c: float(prof[f"u_max_{c}" if c != "z" else "u_max_z_n"]) for c in CH4}
    finished = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))
    done_rows = {r["flight_key"]: r for r in store.rows()}
    width = max(1, engine.n_workers // len(spec.seeds) + (1 if engine.n_workers % len(spec.seeds) else 0))
    ac = as_completed()
    fut_of: dict[Any, tuple[int, Flight]] = {}
    trials: dict[int, dict[str, Any]] = {}
    t0 = time.monotonic()
    flown = 0

    def tell_if_done(num: int) -> None:
        nonlocal finished
        tr = trials[num]
        if len(tr["scores"]) == len(spec.seeds):
            study.tell(tr["trial"], sum(tr["scores"]) / len(tr["scores"]))
            finished += 1
            del trials[num]

    def launch() -> None:
        t = study.ask(dists)
        trials[t.number] = {"trial": t, "scores": []}
        for f in spec.flights(t.params, runner):
            if f.key in done_rows:
                trials[t.number]["scores"].append(flight_score(done_rows[f.key], spec, u_max))
            else:
                fut = engine.submit(f, str(campaign_dir), timeout_s, retries)
                fut_of[fut] = (t.number, f)
                ac.add(fut)
        tell_if_done(t.number)

    cols = [TextColumn(f"tune {spec.controller}"), BarColumn(), TextColumn("{task.completed}/{task.total} trials"),
            TextColumn("best {task.fields[best]}"), TimeElapsedColumn(), TextColumn("left"), TimeRemainingColumn()]
    from gcs.campaign.engine import failed_row

    with Progress(*cols, console=console, disable=not show_progress) as bar:
        task = bar.add_task("tune", total=n_trials, completed=min(finished, n_trials), best="-")
        while finished + len(trials) < n_trials and len(trials) < width:
            launch()
        while trials:
            fut = next(ac)
            num, f = fut_of.pop(fut)
            try:
                row = fut.result()
            except Exception as e:  # noqa: BLE001 - a failed flight scores FAILED_J
                row = failed_row(f, str(campaign_dir), f"{type(e).__name__}: {e}")
            fut.release()
            store.add(row)
            done_rows[row["flight_key"]] = row
            flown += 1
            trials[num]["scores"].append(flight_score(row, spec, u_max))
            tell_if_done(num)
            while finished + len(trials) < n_trials and len(trials) < width:
                launch()
            try:
                best = f"{study.best_value:.4g}"
            except ValueError:
                best = "-"
            bar.update(task, completed=min(finished, n_trials), best=best)
    best_t = study.best_trial
    gains = spec.gains(best_t.params)
    res = {"controller": spec.controller, "study": study.study_name, "storage": storage, "trials": finished,
           "flights_flown": flown, "wall_s": round(time.monotonic() - t0, 3), "best_trial": best_t.number,
           "objective": best_t.value, "params": best_t.params,
           "set": [f"{k}={format_value(v)}" for k, v in gains], "seeds": list(spec.seeds),
           "scenario": spec.scenario}
    res["figures"] = tune_figures(study, Path(campaign_dir) / "report")
    (Path(campaign_dir) / "best.json").write_text(json.dumps(res, indent=1) + "\n")
    return res


def importance_evaluator():
    """fANOVA (Optuna's default) when scikit-learn is installed, else Optuna's PED-ANOVA: (evaluator, name)."""
    import importlib.util

    from optuna.importance import FanovaImportanceEvaluator, PedAnovaImportanceEvaluator

    if importlib.util.find_spec("sklearn") is not None:
        return FanovaImportanceEvaluator(seed=0), "fANOVA"
    return PedAnovaImportanceEvaluator(), "PED-ANOVA"


def tune_figures(study, out: Path) -> list[str]:
    """Optuna's matplotlib figures of a study: optimisation history, and parameter importances (needs >= 2
    complete trials with different values). Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import warnings

    import matplotlib.pyplot as plt
    from optuna.exceptions import ExperimentalWarning
    from optuna.trial import TrialState
    from optuna.visualization import matplotlib as ovm

    out.mkdir(parents=True, exist_ok=True)
    files = []
    done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)  # optuna.visualization.matplotlib is "experimental"
        if done:
            ax = ovm.plot_optimization_history(study, target_name="J")
            ax.set_title(f"{study.study_name}: optimisation history ({len(done)} trials)", fontsize=9)
            files.append(_save(ax, out / "tune_history.png", plt))
        if len({t.value for t in done}) >= 2:
            ev, name = importance_evaluator()
            ax = ovm.plot_param_importances(study, evaluator=ev, target_name="J")
            ax.set_title(f"{study.study_name}: parameter importances ({name})", fontsize=9)
            files.append(_save(ax, out / "tune_importances.png", plt))
    return files


def _save(ax, path: Path, plt) -> str:
    ax.set_title("", loc="left")  # Optuna titles some plots on the left: one title, ours
    fig = ax.get_figure()
    fig.set_size_inches(8, 5)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def best_gains_yaml(res: dict[str, Any]) -> str:
    """The best gains as a --config overlay."""
    out: dict[str, Any] = {}
    for item in res["set"]:
        k, v = item.split("=", 1)
        node = out
        parts = k.split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = float(v)
    return yaml.safe_dump(copy.deepcopy(out), sort_keys=True)
