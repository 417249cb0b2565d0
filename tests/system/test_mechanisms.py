"""The ASMC's mechanisms, seen in flights of the paper's 60 s study through the real processes (lockstep).

- the adaptive gain rises at each reference step and falls back once the sliding mode is reached (Remark 2:
  no over-estimation);
- the auxiliary state is zero until an input saturates, moves while it does, and dies out after;
- with the auxiliary system, overshoot under saturation is smaller than without it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import fly, read_csv

from asmc_link.common.config import load_config
from asmc_link.common.scenario import ReferenceSchedule

SCHEDULE = ReferenceSchedule.from_config(load_config("paper-study"))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Three flights of the study: as configured, with the hard saturation model, without the auxiliary system."""
    runs = {}
    for name, sets in (("asmc", []), ("hard", ["--set", "controller.saturation=hard"]),
                       ("no_aux", ["--set", "controller.asmc.auxiliary=false"])):
        proc, result = fly(tmp_path_factory.mktemp(name), *sets)
        assert proc.returncode == 0, proc.stderr
        runs[name] = read_csv(Path(result["run_dir"]) / "telemetry.csv")
    return runs


def _segments(channel: str):
    times = [0.0, *SCHEDULE.change_times(channel), 60.0]
    return list(zip(times[:-1], times[1:], strict=False))


@pytest.mark.parametrize("channel", ["z", "phi", "theta", "psi"])
def test_adaptive_gain_rises_at_each_step_and_falls_back(study, channel):
    tel = study["asmc"]
    t, gain = tel["t_s"], tel[f"gain_{channel}"]
    for a, b in _segments(channel):
        g = gain[(t >= a) & (t < b)]
        start, peak, end = g[0], g.max(), g[-1]
        assert peak > 1.05 * start, f"{channel} [{a}, {b}): Pi did not rise at the step ({start:.3f} -> {peak:.3f})"
        assert end < peak - 0.1 * (peak - start), (
            f"{channel} [{a}, {b}): Pi did not fall back after the sliding mode (start {start:.3f}, peak "
            f"{peak:.3f}, end {end:.3f})")


@pytest.mark.parametrize("channel", ["phi", "theta", "psi"])
def test_auxiliary_state_moves_exactly_while_an_input_saturates(study, channel):
    tel = study["hard"]  # with a hard limit, Delta u is 0 exactly when the input does not saturate
    u_max = load_config("paper-study")["vehicle"]["profiles"]["paper"][f"u_max_{channel}"]
    saturated = np.abs(tel[f"u_{channel}"]) > u_max
    d1 = tel[f"delta1_{channel}"]
    assert saturated.any(), f"{channel} never saturated in the study"
    first = int(np.argmax(saturated))
    assert np.all(d1[:first + 1] == 0.0), "delta moved before any saturation"
    assert np.all(tel[f"du_{channel}"][~saturated] == 0.0) and np.all(tel[f"du_{channel}"][saturated] != 0.0)
    assert d1[first + 2] != 0.0, "delta did not respond to the saturation"
    # after the last saturated tick it dies out (eq. 18-19 are stable without input)
    last = len(saturated) - 1 - int(np.argmax(saturated[::-1]))
    tail = np.abs(d1[last:])
    if len(tail) > 600:  # at least 3 s without saturation to watch
        assert tail[-1] < 0.05 * tail.max()


def test_the_auxiliary_system_reduces_overshoot_under_saturation(study):
    """Yaw saturates for seconds at its 15 s step (authority 0.15 rad/s^2): the overshoot with the auxiliary
    system is well below the overshoot without it."""
    def overshoot(tel, step_t: float) -> float:
        t, ref, psi = tel["t_s"], tel["ref_psi_rad"], tel["true_psi_rad"]
        m = (t >= step_t) & (t < step_t + 12.0)
        target, before = ref[m][0], ref[t < step_t][-1]
        err = np.remainder(psi[m] - target + np.pi, 2 * np.pi) - np.pi
        return float(np.max(err * np.sign(target - before)) / abs(target - before))

    step = SCHEDULE.change_times("psi")[0]
    with_aux, without = overshoot(study["asmc"], step), overshoot(study["no_aux"], step)
    assert with_aux < 0.5 * without, (with_aux, without)
