"""The ASMC gains' lower bounds (issue 13): every gain at its rule's floor at once still takes off to its target,
flown in process (lockstep, the simulator's plant) by bench/gain_floors.py's takeoff, the flight the parameter
extremes test flies on the real processes; and the floors sit below every shipped gain set."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import yaml

from asmc_link.common import rules
from asmc_link.common.config import load_config

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import gain_floors  # noqa: E402

CHANNELS = ("z", "phi", "theta", "psi")
GAINS_DIR = Path(__file__).resolve().parents[2] / "asmc_link" / "data" / "gains"


def _floors() -> dict[tuple[str, str], float]:
    cfg = load_config("hover-short")
    chans = cfg["controller"]["asmc"]["channels"]
    lows = {(ch, g): gain_floors.lower_bound("asmc", ch, g) for ch in chans for g in chans[ch]}
    assert all(v is not None and v > 0 for v in lows.values()), lows  # every gain has a floor above 0
    for ch in chans:
        lows[(ch, "pi0")] = max(lows[(ch, "pi0")], lows[(ch, "pi_min")])
    return lows  # type: ignore[return-value]


@pytest.mark.parametrize("seed", [1, 2])
def test_every_gain_at_its_floor_at_once_still_takes_off(seed):
    cfg = gain_floors.base_config("asmc", seed)
    res = gain_floors.takeoff_flight(gain_floors.with_gains(cfg, "asmc", _floors()))
    assert res["flies"], res


def test_below_the_floors_the_takeoff_fails():
    """The floors are needed: every gain at a tenth of its floor does not reach the target (the test can fail)."""
    cfg = gain_floors.base_config("asmc", 1)
    lows = {k: v / 10 if k[1] != "alpha" or k[0] == "z" else v for k, v in _floors().items()}
    res = gain_floors.takeoff_flight(gain_floors.with_gains(cfg, "asmc", lows))
    assert not res["flies"], res


def test_the_defaults_and_the_shipped_gain_sets_are_inside_the_floors():
    sets = [load_config("hover-short")["controller"]["asmc"]["channels"]]
    sets += [yaml.safe_load(p.read_text())["controller"]["asmc"]["channels"] for p in GAINS_DIR.glob("asmc-*.yaml")]
    for chans in sets:
        for ch in CHANNELS:
            for g, v in chans.get(ch, {}).items():
                r = rules.rule_for(f"controller.asmc.channels.{ch}.{g}")
                assert r is not None and rules.in_bounds(r, v), (ch, g, v, r and rules.bounds_text(r))


def test_the_tuners_search_box_is_inside_the_rules():
    """`asmc-gcs tune` samples the ASMC's gains from SPACES: a box reaching below a floor would make its trials
    configuration errors."""
    from gcs.campaign.tune import SPACES

    for ch, gains in SPACES["asmc"]["vary"].items():
        for g, (lo, hi) in gains.items():
            r = rules.rule_for(f"controller.asmc.channels.{ch}.{g}")
            assert r is not None and rules.in_bounds(r, lo) and rules.in_bounds(r, hi), (ch, g, lo, hi)
