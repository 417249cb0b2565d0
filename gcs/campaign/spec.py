"""The campaign file: what to fly, validated up front, expanded into a deterministic list of flights.

A campaign file (YAML)::

    name: robustness              # optional; default: the file's stem
    scenarios: [hover-short]      # packaged names or paths
    controllers: [asmc, smc, fts, pid]
    seeds: 30                     # run.seed 1..30, or a list [1, 5, 9]
    draws: 8                      # random draws of the sampled parameters (default 1)
    campaign_seed: 0              # seeds the numpy Generator the draws come from
    duration_s: 2.0               # optional run.duration_s (default: the scenario's)
    keep_worst: 5                 # run directories kept for the N worst complete flights (--keep worst)
    rank_metric: attitude.rmse    # what "worst" means (a metric name as in the report)
    gains: [asmc-equal-budget]    # gains files (asmc_link/data/gains/<name>.yaml, or paths): --set overrides
                                  # for every flight, before `set`
    set: {run.hil_timeout_ms: 5}  # fixed --set overrides for every flight
    params:                       # any configuration key, as --set takes it
      uncertainty.mass_scale: {uniform: [0.8, 1.2]}
      uncertainty.inertia_scale: {normal: [1.5, 0.1]}           # mean, std
      sensors.imu.gyro_noise_density_rad_s_rthz: {loguniform: [5.0e-5, 5.0e-4]}
      vehicle.profile: {choice: [paper, mambo]}
      disturbance.channels.z.amplitude: {grid: [0.0, 0.5]}      # crossed with every draw
    sweep:                        # one factor at a time, instead of draws and params (see below)
      mass: {keys: [uncertainty.mass_scale], levels: [0.5, 1.0, 2.0]}
      noise: {keys: [sensors.imu.gyro_noise_density_rad_s_rthz, sensors.sonar.noise_m], levels: [0, 1, 4]}

Flights = scenarios x controllers x seeds x draws x grid points. The sampled values depend only on the campaign
seed and the draw index (never on the controller), so every controller flies the same seeds and the same
draws: the pairing the report's paired tests rely on holds by construction.

A ``sweep`` varies one factor at a time around the scenario: a factor's level L sets each of its keys to L x the
key's value in the scenario's configuration (with the campaign's ``gains`` and ``set``), every other key as the
scenario has it. Each factor's levels must include 1 (the nominal point, which every factor shares and which is
flown once, as draw 0); the other points follow as draws 1, 2, ... in the file's order. A sweep replaces
``params`` and ``draws`` (the two would cross into a grid, which one-at-a-time is not). Flights = scenarios x
controllers x seeds x sweep points.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml  # type: ignore[import-untyped]

from asmc_link.common.config import CONTROLLER_TYPES, ConfigError, load_config

KINDS = ("uniform", "normal", "loguniform", "choice", "grid")
TOP_KEYS = {"name", "scenarios", "controllers", "seeds", "draws", "campaign_seed", "duration_s", "keep_worst",
            "rank_metric", "set", "params", "tune", "gains", "sweep"}
RUNNERS = ("processes", "in-process")


class SpecError(Exception):
    """A bad campaign file: the one-line message names the file, the key and what was expected."""


@dataclass(frozen=True)
class Param:
    """One sampled configuration key: ``kind`` in KINDS; ``args`` its bounds (low, high), (mean, std) or values."""

    key: str
    kind: str
    args: tuple[Any, ...]

    def draw(self, rng: np.random.Generator) -> Any:
        """One value from ``rng`` (grid parameters are not drawn: they are crossed)."""
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a[0], a[1]))
        if self.kind == "normal":
            return float(rng.normal(a[0], a[1]))
        if self.kind == "loguniform":
            return float(math.exp(rng.uniform(math.log(a[0]), math.log(a[1]))))
        if self.kind == "choice":
            return a[int(rng.integers(len(a)))]
        raise ValueError(f"{self.key}: a {self.kind} parameter is not drawn")

    def examples(self) -> list[Any]:
        """Values that exercise the key's type and range check in the config loader."""
        if self.kind in ("choice", "grid"):
            return list(self.args)
        if self.kind == "normal":
            return [float(self.args[0])]
        return [float(self.args[0]), float(self.args[1])]


@dataclass(frozen=True)
class Factor:
    """One factor of a one-at-a-time sweep: its level L sets every key in ``keys`` to L x the scenario's value."""

    name: str
    keys: tuple[str, ...]
    levels: tuple[float, ...]


@dataclass(frozen=True)
class SweepPoint:
    """One point of a sweep (a draw): ``factor`` at ``level``, or the nominal point (factor "nominal", level 1)
    shared by every factor."""

    draw: int
    factor: str
    level: float


@dataclass(frozen=True)
class Flight:
    """One flight of a campaign: everything that decides its outcome, and nothing else (no ports, no paths)."""

    scenario: str
    controller: str
    seed: int
    draw: int
    sampled: tuple[tuple[str, Any], ...]
    sets: tuple[str, ...] = ()
    duration_s: float | None = None
    runner: str = "processes"

    def overrides(self) -> list[str]:
        """The ``--set`` list that gives this flight's configuration (later wins: sampled over fixed)."""
        out = [f"controller.type={self.controller}", f"run.seed={self.seed}"]
        if self.duration_s:
            out.append(f"run.duration_s={self.duration_s:g}")
        out += list(self.sets)
        out += [f"{k}={format_value(v)}" for k, v in self.sampled]
        return out

    @property
    def key(self) -> str:
        """Deterministic flight key (the Dask key and the database's primary key)."""
        blob = json.dumps([self.scenario, self.controller, self.seed, self.draw, list(self.sampled),
                           list(self.sets), self.duration_s, self.runner], default=str)
        return f"{self.controller}-s{self.seed}-d{self.draw}-" + hashlib.sha256(blob.encode()).hexdigest()[:12]

    @property
    def pair_key(self) -> str:
        """What two controllers' flights share when they are paired: scenario, seed, draw and the values."""
        return json.dumps([self.scenario, self.seed, self.draw, list(self.sampled)], default=str)

    def replay(self) -> str:
        """The `asmc-gcs fly` command that flies this flight again (one process pair, lockstep)."""
        parts = ["asmc-gcs fly", f"--scenario {self.scenario}", f"--controller {self.controller}",
                 f"--seed {self.seed}"]
        if self.duration_s:
            parts.append(f"--duration {self.duration_s:g}")
        parts += [f"--set '{s}'" for s in self.sets]
        parts += [f"--set '{k}={format_value(v)}'" for k, v in self.sampled]
        return " ".join(parts)


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign file."""

    name: str
    path: str
    scenarios: tuple[str, ...]
    controllers: tuple[str, ...]
    seeds: tuple[int, ...]
    draws: int
    campaign_seed: int
    duration_s: float | None
    keep_worst: int
    rank_metric: str
    sets: tuple[str, ...]
    params: tuple[Param, ...]
    tune: dict[str, Any] = field(default_factory=dict, hash=False, compare=False)
    sweep: tuple[Factor, ...] = ()

    @property
    def spec_hash(self) -> str:
        """Identifies the campaign (not its file name): a database belongs to exactly one."""
        parts: list[Any] = [self.scenarios, self.controllers, self.seeds, self.draws, self.campaign_seed,
                            self.duration_s, self.sets, [(p.key, p.kind, p.args) for p in self.params]]
        if self.sweep:  # appended only when present: the hashes of existing campaign databases stay valid
            parts.append([(f.name, f.keys, f.levels) for f in self.sweep])
        blob = json.dumps(parts, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def sweep_points(self) -> list[SweepPoint]:
        """The sweep's points in draw order: the shared nominal point first, then each factor's other levels in
        the file's order (empty without a sweep)."""
        if not self.sweep:
            return []
        pts = [SweepPoint(0, "nominal", 1.0)]
        for f in self.sweep:
            pts += [SweepPoint(len(pts) + i, f.name, lv) for i, lv in enumerate(x for x in f.levels if x != 1.0)]
        return pts

    def sweep_values(self, scenario: str) -> list[tuple[tuple[str, Any], ...]]:
        """The values each sweep point sets on ``scenario`` (in draw order; the nominal point sets nothing)."""
        base = load_config(scenario, overrides=[f"controller.type={self.controllers[0]}", *self.sets])
        by_name = {f.name: f for f in self.sweep}
        out: list[tuple[tuple[str, Any], ...]] = []
        for p in self.sweep_points():
            if p.factor == "nominal":
                out.append(())
                continue
            out.append(tuple((k, p.level * float(_lookup(base, k))) for k in by_name[p.factor].keys))
        return out

    def draw_values(self) -> list[tuple[tuple[str, Any], ...]]:
        """The sampled values of every draw x grid point, in order; from one Generator seeded by the campaign
        seed, drawn in the file's parameter order, so the same file always gives the same list."""
        rng = np.random.Generator(np.random.PCG64(self.campaign_seed))
        random_params = [p for p in self.params if p.kind != "grid"]
        grid_params = [p for p in self.params if p.kind == "grid"]
        draws = [tuple((p.key, p.draw(rng)) for p in random_params) for _ in range(self.draws)]
        grid = list(itertools.product(*[[(p.key, v) for v in p.args] for p in grid_params])) or [()]
        return [d + tuple(g) for d in draws for g in grid]

    def flights(self, runner: str = "processes") -> list[Flight]:
        """Every flight, in a fixed order (scenario, draw, seed, controller): controllers of a pair adjacent."""
        out = []
        for sc in self.scenarios:
            values = self.sweep_values(sc) if self.sweep else self.draw_values()
            for i, vals in enumerate(values):
                for seed in self.seeds:
                    for c in self.controllers:
                        out.append(Flight(sc, c, seed, i, vals, self.sets, self.duration_s, runner))
        return out


def _lookup(cfg: dict, key: str) -> Any:
    """The value at a dotted key of a resolved configuration (KeyError if a level is missing)."""
    node: Any = cfg
    for part in key.split("."):
        node = node[part]
    return node


def _sweep(src: str, body: Any, scenarios: tuple[str, ...], sets: tuple[str, ...],
           controller: str) -> tuple[Factor, ...]:
    """The ``sweep:`` mapping as factors, each key checked against every scenario's configuration: it must hold
    a finite, non-zero number there (a level scales it; 0 x L is 0 at every level)."""
    if not isinstance(body, dict) or not body:
        raise SpecError(f"{src}: sweep: expected a mapping FACTOR: {{keys: [...], levels: [...]}}, got {body!r}")
    bases = []
    for sc in scenarios:
        try:
            bases.append((sc, load_config(sc, overrides=[f"controller.type={controller}", *sets])))
        except ConfigError as e:
            raise _config_error(src, e) from None
    out = []
    seen_keys: dict[str, str] = {}
    for name, f in body.items():
        where = f"{src}: sweep.{name}"
        if name == "nominal":
            raise SpecError(f"{where}: 'nominal' is the name of the shared point at level 1; choose another name")
        if not isinstance(f, dict) or set(f) != {"keys", "levels"}:
            raise SpecError(f"{where}: expected {{keys: [KEY, ...], levels: [L, ...]}}, got {f!r}")
        keys = _list_of_str(where, "keys", f["keys"])
        lv = f["levels"]
        if not isinstance(lv, list) or len(lv) < 2 or not all(_num(x) for x in lv):
            raise SpecError(f"{where}: levels: expected a list of at least two finite numbers, got {lv!r}")
        levels = tuple(float(x) for x in lv)
        if len(set(levels)) != len(levels):
            raise SpecError(f"{where}: levels: {lv!r} repeats a level (the same flights twice)")
        if 1.0 not in levels:
            raise SpecError(f"{where}: levels: {lv!r} has no 1: expected the nominal level 1 among them (the "
                            "point every factor shares)")
        if any(x < 0 for x in levels):
            raise SpecError(f"{where}: levels: {lv!r}: expected levels >= 0 (a level multiplies the "
                            "scenario's value)")
        for k in keys:
            if k in seen_keys:
                raise SpecError(f"{where}: key {k} is also in factor {seen_keys[k]!r}: a key belongs to one "
                                "factor (one factor at a time)")
            seen_keys[k] = str(name)
            for sc, cfg in bases:
                try:
                    v = _lookup(cfg, k)
                except (KeyError, TypeError):
                    raise SpecError(f"{where}: unknown key {k} in scenario {sc}; expected a configuration key "
                                    "holding a number") from None
                if not _num(v) or float(v) == 0.0:
                    raise SpecError(f"{where}: {k} is {v!r} in scenario {sc}: expected a finite non-zero number "
                                    "(a level multiplies it)")
        out.append(Factor(str(name), keys, levels))
    return tuple(out)


def format_value(v: Any) -> str:
    """A value as --set parses it back (YAML): floats in full precision, strings as they are."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, dict)):
        return json.dumps(v)
    return str(v)


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(float(v))


def _param(src: str, key: str, body: Any) -> Param:
    where = f"{src}: params.{key}"
    if not isinstance(body, dict) or len(body) != 1:
        raise SpecError(f"{where}: expected one of {{{', '.join(KINDS)}: ...}}, got {body!r}")
    kind, a = next(iter(body.items()))
    if kind not in KINDS:
        raise SpecError(f"{where}: unknown distribution {kind!r}; expected one of {', '.join(KINDS)}")
    if kind in ("choice", "grid"):
        if not isinstance(a, list) or not a:
            raise SpecError(f"{where}: {kind} expects a non-empty list of values, got {a!r}")
        if kind == "grid" and len({json.dumps(x, default=str) for x in a}) != len(a):
            raise SpecError(f"{where}: grid {a!r} repeats a value (the same flights twice)")
        return Param(key, kind, tuple(a))
    if isinstance(a, dict):  # {low, high} / {mean, std}
        names = ("mean", "std") if kind == "normal" else ("low", "high")
        a = [a.get(names[0]), a.get(names[1])]
    if not isinstance(a, list) or len(a) != 2 or not all(_num(x) for x in a):
        what = "[mean, std]" if kind == "normal" else "[low, high]"
        raise SpecError(f"{where}: {kind} expects {what} as two finite numbers, got {a!r}")
    lo, hi = float(a[0]), float(a[1])
    if kind == "normal":
        if hi <= 0:
            raise SpecError(f"{where}: normal std = {hi:g}: expected std > 0")
    elif lo >= hi:
        raise SpecError(f"{where}: {kind} low = {lo:g} >= high = {hi:g}: expected low < high")
    if kind == "loguniform" and lo <= 0:
        raise SpecError(f"{where}: loguniform low = {lo:g}: expected low > 0")
    return Param(key, kind, (lo, hi))


def _list_of_str(src: str, key: str, v: Any) -> tuple[str, ...]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(x, str) and x for x in v):
        raise SpecError(f"{src}: {key}: expected a non-empty list of names, got {v!r}")
    if len(set(v)) != len(v):
        raise SpecError(f"{src}: {key}: {v!r} repeats a name (the same flights twice)")
    return tuple(v)


def packaged_campaigns() -> list[str]:
    """Names of the shipped campaign files (asmc_link/data/campaigns/*.yaml)."""
    from importlib import resources

    d = resources.files("asmc_link") / "data" / "campaigns"
    return sorted(f.name[:-5] for f in d.iterdir() if f.name.endswith(".yaml"))


def resolve(path: str | Path) -> Path:
    """A campaign file path, or the name of a shipped one (``compare-controllers``, ``robustness``)."""
    p = Path(path)
    if not p.exists() and p.suffix == "" and str(path) in packaged_campaigns():
        from importlib import resources

        return Path(str(resources.files("asmc_link") / "data" / "campaigns" / f"{path}.yaml"))
    return p


def packaged_gains() -> list[str]:
    """Names of the shipped gains files (asmc_link/data/gains/*.yaml)."""
    from importlib import resources

    d = resources.files("asmc_link") / "data" / "gains"
    return sorted(f.name[:-5] for f in d.iterdir() if f.name.endswith(".yaml")) if d.is_dir() else []


def gains_path(name: str) -> Path:
    """A gains file path, or the name of a shipped one (``asmc-equal-budget``)."""
    p = Path(name)
    if not p.exists() and p.suffix == "" and name in packaged_gains():
        from importlib import resources

        return Path(str(resources.files("asmc_link") / "data" / "gains" / f"{name}.yaml"))
    return p


def flatten(node: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """A nested mapping as (dotted key, leaf value) pairs, in the mapping's order."""
    if not isinstance(node, dict):
        return [(prefix, node)]
    return [kv for k, v in node.items() for kv in flatten(v, f"{prefix}.{k}" if prefix else str(k))]


def gains_sets(src: str, names: Any) -> tuple[str, ...]:
    """The ``gains:`` files (configuration overlays, e.g. a `tune` result) as --set overrides."""
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise SpecError(f"{src}: gains: expected a list of gains files (names in asmc_link/data/gains or paths), "
                        f"got {names!r}")
    out: list[str] = []
    for n in names:
        p = gains_path(n)
        try:
            data = yaml.safe_load(p.read_text())
        except OSError as e:
            raise SpecError(f"{src}: gains: {n}: cannot read ({e.strerror or e}); shipped: "
                            f"{', '.join(packaged_gains()) or 'none'}") from None
        except yaml.YAMLError as e:
            raise SpecError(f"{src}: gains: {n}: not YAML: {str(e).splitlines()[0]}") from None
        if not isinstance(data, dict) or not data:
            raise SpecError(f"{src}: gains: {n}: expected a mapping of configuration keys (a --config overlay)")
        out += [f"{k}={format_value(v)}" for k, v in flatten(data)]
    return tuple(out)


def load_spec(path: str | Path) -> CampaignSpec:
    """Parse and validate a campaign file (every flight's configuration through the real config loader).
    Raises SpecError with one line."""
    p = resolve(path)
    src = str(p)
    try:
        data = yaml.safe_load(p.read_text())
    except OSError as e:
        raise SpecError(f"{src}: cannot read: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        raise SpecError(f"{src}: not YAML: {str(e).splitlines()[0]}") from None
    if not isinstance(data, dict):
        raise SpecError(f"{src}: expected a mapping of campaign keys ({', '.join(sorted(TOP_KEYS))})")
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise SpecError(f"{src}: unknown campaign key {unknown[0]!r}; expected one of {', '.join(sorted(TOP_KEYS))}")
    scenarios = _list_of_str(src, "scenarios", data.get("scenarios", ["hover-short"]))
    controllers = _list_of_str(src, "controllers", data.get("controllers", ["asmc"]))
    bad = [c for c in controllers if c not in CONTROLLER_TYPES]
    if bad:
        raise SpecError(f"{src}: controllers: {bad[0]!r} is not a controller; "
                        f"expected {', '.join(sorted(CONTROLLER_TYPES))}")
    seeds_raw = data.get("seeds", 1)
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool) and seeds_raw >= 1:
        seeds = tuple(range(1, seeds_raw + 1))
    elif isinstance(seeds_raw, list) and seeds_raw and all(isinstance(s, int) and not isinstance(s, bool)
                                                           and s >= 0 for s in seeds_raw):
        seeds = tuple(seeds_raw)
        if len(set(seeds)) != len(seeds):
            raise SpecError(f"{src}: seeds: {list(seeds)} repeats a seed")
    else:
        raise SpecError(f"{src}: seeds: expected a count >= 1 or a list of seeds >= 0, got {seeds_raw!r}")
    draws = data.get("draws", 1)
    if not isinstance(draws, int) or isinstance(draws, bool) or draws < 1:
        raise SpecError(f"{src}: draws: expected an integer >= 1, got {draws!r}")
    cseed = data.get("campaign_seed", 0)
    if not isinstance(cseed, int) or isinstance(cseed, bool) or cseed < 0:
        raise SpecError(f"{src}: campaign_seed: expected an integer >= 0, got {cseed!r}")
    dur = data.get("duration_s")
    if dur is not None and (not _num(dur) or dur <= 0):
        raise SpecError(f"{src}: duration_s: expected seconds > 0, got {dur!r}")
    keep = data.get("keep_worst", 5)
    if not isinstance(keep, int) or isinstance(keep, bool) or keep < 0:
        raise SpecError(f"{src}: keep_worst: expected an integer >= 0, got {keep!r}")
    rank = data.get("rank_metric", "attitude.rmse")
    if not isinstance(rank, str) or "." not in rank:
        raise SpecError(f"{src}: rank_metric: expected CHANNEL.METRIC (e.g. attitude.rmse), got {rank!r}")
    sets_raw = data.get("set") or {}
    if not isinstance(sets_raw, dict):
        raise SpecError(f"{src}: set: expected a mapping key.path: value, got {sets_raw!r}")
    sets = gains_sets(src, data.get("gains") or []) + tuple(f"{k}={format_value(v)}" for k, v in sets_raw.items())
    params_raw = data.get("params") or {}
    if not isinstance(params_raw, dict):
        raise SpecError(f"{src}: params: expected a mapping key.path: {{distribution: ...}}")
    params = tuple(_param(src, str(k), v) for k, v in params_raw.items())
    tune = data.get("tune") or {}
    if not isinstance(tune, dict):
        raise SpecError(f"{src}: tune: expected a mapping")
    sweep: tuple[Factor, ...] = ()
    if "sweep" in data:
        if params or draws != 1:
            raise SpecError(f"{src}: sweep: cannot be combined with params or draws > 1 (one factor at a time "
                            "has no random draws); remove one")
        sweep = _sweep(src, data["sweep"], scenarios, sets, controllers[0])
    spec = CampaignSpec(str(data.get("name") or p.stem), src, scenarios, controllers, seeds, draws, cseed,
                        float(dur) if dur is not None else None, keep, rank, sets, params, tune, sweep)
    validate_configs(spec)
    return spec


def _config_error(src: str, e: ConfigError) -> SpecError:
    return SpecError(f"{src}: {str(e).removeprefix('config error: ')}")


def validate_configs(spec: CampaignSpec) -> None:
    """Every key and value through ``load_config(scenario, overrides=...)`` (the loader's own schema and range
    checks): first each parameter's example values alone (so the message names the parameter), then the full
    override list of one flight per scenario, controller and draw."""
    src = spec.path
    for sc in spec.scenarios:
        try:
            load_config(sc, overrides=[f"controller.type={spec.controllers[0]}", *spec.sets])
        except ConfigError as e:
            raise _config_error(src, e) from None
        for prm in spec.params:
            for v in prm.examples():
                try:
                    load_config(sc, overrides=[*spec.sets, f"{prm.key}={format_value(v)}"])
                except ConfigError as e:
                    raise SpecError(f"{src}: params.{prm.key}: {str(e).removeprefix('config error: ')}") from None
    seen: set[tuple[str, str, int]] = set()
    for f in spec.flights():  # the seed changes no key or range: one flight per scenario, controller and draw
        if (f.scenario, f.controller, f.draw) in seen:
            continue
        seen.add((f.scenario, f.controller, f.draw))
        try:
            load_config(f.scenario, overrides=f.overrides())
        except ConfigError as e:
            raise SpecError(f"{src}: flight {f.key} (draw {f.draw}): {str(e).removeprefix('config error: ')}") \
                from None


def config_hash(cfg: dict) -> str:
    """The resolved configuration's hash, without the per-flight ports and paths."""
    c = {k: v for k, v in cfg.items() if k != "links"}
    links = {k: v for k, v in cfg["links"].items() if not k.endswith("_port")}
    c["run"] = {k: v for k, v in cfg["run"].items() if k != "output_dir"}
    blob = json.dumps({**c, "links": links}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
