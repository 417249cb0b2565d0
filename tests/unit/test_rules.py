"""The one rule table (asmc_link/common/rules.py): complete, explained, consistent with the defaults, and what the
loader enforces (one-line errors naming the layer, key, value and expectation; exit 2). No processes, no sockets."""

from __future__ import annotations

import argparse
import math

import pytest

from asmc_link.common import cli, rules
from asmc_link.common.config import ConfigError, defaults, list_scenarios, load_config
from asmc_link.common.typed import typed

_KIND_OF = {bool: "flag", int: "integer", float: "number", str: "text"}


def _default_leaves():
    return list(rules.leaves(defaults(), frozenset({("zenoh", "config")})))


def test_every_rule_has_a_reason_and_a_description():
    for r in rules.RULES:
        assert r.reason.strip(), r.key
        assert r.description.strip(), r.key
        assert "\n" not in r.reason and "\n" not in r.description, r.key


def test_every_rule_matches_a_default_key_of_its_kind():
    leaves = _default_leaves()
    for r in rules.RULES:
        hits = [(p, v) for p, v in leaves if rules.rule_for(p) is r]
        assert hits, f"rule {r.key} matches no key of defaults.yaml (or a rule before it wins)"
        for p, v in hits:
            kind = _KIND_OF[type(v)]
            assert kind == r.kind or (r.kind == "choice" and kind == "text"), (r.key, p, kind)


def test_bounds_are_ordered_and_choices_given():
    for r in rules.RULES:
        if r.min is not None and r.max is not None:
            assert r.min < r.max, r.key
        if r.kind == "choice":
            assert r.choices or r.check is not None, r.key


def test_first_match_wins_specific_before_pattern():
    assert rules.rule_for("controller.asmc.channels.phi.alpha").min == 0.5
    assert rules.rule_for("controller.smc.channels.z.lam") is rules.rule_for("controller.smc.channels.psi.lam")
    # the ASMC's gains have per-channel floors (issue 13) ahead of the pattern every other controller shares
    assert rules.rule_for("controller.asmc.channels.z.lam").key == "controller.asmc.channels.z.lam"
    assert rules.rule_for("controller.smc.channels.z.lam").key == "controller.*.channels.*.lam"
    assert rules.rule_for("controller.pid.channels.z.nope") is None
    assert rules.rule_for(("zenoh", "state_rates_hz", "attitude")).units == "Hz"


def test_units_follow_the_channel():
    r = rules.rule_for("controller.asmc.channels.z.pi0")
    assert rules.units_of(r, "controller.asmc.channels.z.pi0") == "m/s^2"
    assert rules.units_of(r, "controller.asmc.channels.psi.pi0") == "rad/s^2"


def test_bounds_text():
    r = rules.rule_for("controller.asmc.channels.phi.alpha")
    assert rules.bounds_text(r) == "in (0.5, 200]"
    assert rules.bounds_text(rules.rule_for("controller.asmc.channels.z.alpha")) == "in [6, 200]"
    assert rules.bounds_text(rules.rule_for("run.speed")) == "in (0, 1000]"
    assert rules.bounds_text(rules.rule_for("zenoh.command_timeout_s")) == "> 0"
    assert rules.bounds_text(rules.rule_for("zenoh.command_retries")) == ">= 0"


def test_nan_never_passes_a_bounded_rule():
    for r in rules.RULES:
        if r.kind == "number" and (r.min is not None or r.max is not None):
            assert not rules.in_bounds(r, math.nan), r.key


@pytest.mark.parametrize("scenario", [None, *list_scenarios()])
def test_the_defaults_and_every_shipped_scenario_load_and_convert(scenario):
    cfg = load_config(scenario)
    t = typed(cfg)
    assert t.run.control_rate_hz == cfg["run"]["control_rate_hz"]
    assert t.controller.limits.max_altitude_m == cfg["controller"]["limits"]["max_altitude_m"]


def test_typed_views_are_frozen_and_complete():
    t = typed(load_config())
    with pytest.raises(AttributeError):
        t.run.speed = 2.0  # type: ignore[misc]
    assert t.vehicle.nominal.mass_kg == 0.063
    assert t.run.control_period_s == pytest.approx(0.005)


# ---- the loader enforces the table ------------------------------------------------------------------------

BAD = [
    ("controller.asmc.channels.z.lam=1e9", "in [0.5, 50] 1/s"),
    ("controller.asmc.channels.phi.pi_bar=1e9", "in (0, 1000] 1/s^2"),
    ("controller.asmc.channels.theta.beta=3.4e38", "in [1, 200] 1/s"),
    ("controller.asmc.channels.phi.pi_min=5", "in [0.001, 1] rad/s^2"),
    ("controller.asmc.channels.z.lam=1e-30", "in [0.5, 50] 1/s"),  # the floors (issue 13)
    ("controller.asmc.channels.psi.pi0=0.01", "in [0.02, 20] rad/s^2"),
    ("controller.asmc.channels.z.beta=5", "in [6, 200] 1/s"),
    ("controller.asmc.channels.psi.alpha=1e6", "in (0.5, 200] 1/s"),
    ("controller.asmc.channels.z.pi0=1e9", "in [0.1, 20] m/s^2"),
    ("controller.limits.descent_rate_m_s=1e-30", "in [0.05, 1] m/s"),
    ("controller.limits.climb_rate_m_s=1e-30", "in [0.05, 3] m/s"),
    ("controller.failsafe.sensor_timeout_s=0.015", "in [0.1, 10] s"),
    ("controller.limits.max_altitude_m=3.4e38", "in (0, 50] m"),
    ("controller.limits.max_tilt_rad=1.2", "in (0, 1] rad"),
    ("controller.pid.channels.z.d_lpf_hz=150", "in (0, 100] Hz"),
    ("controller.fts.channels.z.gamma=1e6", "in [0, 200]"),
    ("zenoh.state_rates_hz.attitude=-1", ">= 0 Hz"),
    ("zenoh.command_timeout_s=0", "> 0 s"),
    ("zenoh.in_progress_timeout_s=0", "> 0 s"),
    ("zenoh.heartbeat_timeout_s=-1", "> 0 s"),
    ("zenoh.command_retries=-1", "an integer >= 0"),
    ("zenoh.gcs_sysid=0", "in [1, 255]"),
    ("zenoh.gcs_sysid=256", "in [1, 255]"),
]


@pytest.mark.parametrize("item, words", BAD)
def test_bad_values_are_one_line_errors_with_set_provenance_and_the_reason(item, words):
    key = item.split("=")[0]
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=[item])
    e = ei.value
    msg = str(e)
    assert e.source == "--set" and e.path == key, msg
    assert msg.startswith(f"config error: --set: {key} = ") and "\n" not in msg
    assert words in msg, msg
    assert rules.rule_for(key).reason in msg, msg


def test_a_file_layer_is_named(tmp_path):
    f = tmp_path / "runs.yaml"
    f.write_text("controller: {asmc: {channels: {z: {lam: 1.0e9}}}}\n")
    with pytest.raises(ConfigError) as ei:
        load_config(config_file=str(f))
    assert str(ei.value).startswith(f"config error: {f}: controller.asmc.channels.z.lam = 1000000000.0: "
                                    "expected a number in [0.5, 50] 1/s (")


def test_cli_exits_2_on_a_bad_set(capsys):
    args = argparse.Namespace(scenario=None, config=None, overrides=["controller.asmc.channels.z.lam=1e9"],
                              instance=None)
    with pytest.raises(SystemExit) as ei:
        cli.config_from_args(args)
    assert ei.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("config error: --set: controller.asmc.channels.z.lam = ")


def test_cross_key_rules_still_apply():
    with pytest.raises(ConfigError, match="pi_min = 0.5"):
        load_config(overrides=["controller.asmc.channels.z.pi_min=0.5", "controller.asmc.channels.z.pi0=0.2"])
    with pytest.raises(ConfigError, match="inside"):
        load_config(overrides=["controller.limits.takeoff_altitude_m=4.0"])
    with pytest.raises(ConfigError, match="divides"):
        load_config(overrides=["sensors.flow.rate_hz=60"])


def test_the_rule_index_finds_the_same_first_rule_as_scanning_the_table():
    """rule_for looks keys up in an index (every process validates hundreds at start-up); it must give the rule
    the plain in-order scan gives: for every key of every shipped scenario, every rule's own key with its
    wildcards filled in, and keys no rule has."""
    keys = set()
    for name in list_scenarios():
        keys.update(p for p, _ in rules.leaves(load_config(name), frozenset({("zenoh", "config")})))
    for r in rules.RULES:
        keys.add(tuple(r.key.replace("*", "x").replace("?", "y").split(".")))
        keys.add(tuple(r.key.replace("*", "").split(".")))
    keys |= {("run",), ("run", "nope"), ("controller", "asmc", "channels", "w", "lam"), ()}
    rules._CACHE.clear()
    found = {k: rules.rule_for(k) for k in keys}
    assert sum(v is not None for v in found.values()) > 200
    def by_scan(key):  # the first rule of the table, in order, that matches: what the index replaces
        return next((r for r, segs in rules._COMPILED if rules._matches(segs, key)), None)

    assert found == {k: by_scan(k) for k in keys}
