"""The parameter protocol's table (asmc_link/onboard/params.py) against the rule table: bounds, units and reasons
for every parameter, exact names, REAL32 only, and the same verdicts as the configuration loader. No processes,
no sockets: a real controller and AutopilotSettings in this process."""

from __future__ import annotations

import copy
import functools
import math

import pytest

from asmc_link.common import rules
from asmc_link.common.config import ConfigError, load_config, vehicle_params
from asmc_link.onboard.control.factory import make_controller
from asmc_link.onboard.params import SETTINGS_PARAMS, AutopilotSettings, ParamTable, f32, gain_param_name

TYPES = sorted(rules.BUILTIN_CONTROLLERS)


@functools.cache
def _cfg(kind: str) -> dict:
    return load_config(overrides=[f"controller.type={kind}"])


def table(kind: str = "asmc") -> ParamTable:
    """A fresh table over a fresh controller and settings (the configuration is loaded once per type)."""
    cfg = copy.deepcopy(_cfg(kind))
    ctrl = make_controller(cfg["controller"], vehicle_params(cfg))
    return ParamTable(kind, ctrl, AutopilotSettings.from_config(cfg))


def _all_params():
    for kind in TYPES:
        t = table(kind)
        for i, name in enumerate(t.names):
            yield kind, name, i


ALL = list(_all_params())


def _num(v: float) -> str:
    return rules._g(f32(v)) if math.isfinite(v) else rules._g(v)


def _bad_values(m) -> list[float]:
    lo = m.min if m.min_open else m.min - max(abs(m.min) * 1e-2, 1e-2)
    hi = m.max if m.max_open else m.max + max(abs(m.max) * 1e-2, 1e-2)
    return [lo, hi, math.nan, math.inf, -math.inf]


def test_the_names_are_the_documented_ones():
    t = table("asmc")
    assert t.names[:2] == ["ASMC_Z_LAM", "ASMC_Z_ALPHA"]
    assert t.names[-len(SETTINGS_PARAMS):] == [n for n, _, _ in SETTINGS_PARAMS]
    assert gain_param_name("asmc", "theta", "boundary_layer") == "ASMC_THE_BL"


@pytest.mark.parametrize("kind, name, i", ALL, ids=[f"{k}-{n}" for k, n, _ in ALL])
def test_every_parameter_has_metadata_from_the_rule_table(kind, name, i):
    m = table(kind).meta_at(i)
    assert m.name == name
    assert m.min is not None and m.max is not None and m.min < m.max, name
    assert m.description and m.reason, name
    assert rules.rule_for(m.key) is not None


@pytest.mark.parametrize("kind, name, i", ALL, ids=[f"{k}-{n}" for k, n, _ in ALL])
def test_every_parameter_refuses_outside_its_bounds_nan_and_inf(kind, name, i):
    t = table(kind)
    m = t.meta_at(i)
    before = t.value_at(i)
    for v in _bad_values(m):
        why = t.set_at(i, v)
        assert why is not None, (name, v)
        assert "\n" not in why and _num(v) in why, (name, v, why)
        if not m.values:
            assert why.startswith("must be ") and (not m.units or f" {m.units}," in why), (name, why)
            assert m.reason in why
        if not math.isfinite(v):
            assert why.startswith("must be a finite number"), (name, why)
        assert t.value_at(i) == before, name


@pytest.mark.parametrize("kind, name, i", ALL, ids=[f"{k}-{n}" for k, n, _ in ALL])
def test_accepted_values_round_trip(kind, name, i):
    t = table(kind)
    m = t.meta_at(i)
    v0 = t.value_at(i)
    assert t.set_at(i, v0) is None and t.value_at(i) == v0
    if m.values:
        return
    mid = (m.min + m.max) / 2
    v = v0 + 0.01 * (mid - v0)  # a little toward the middle: inside the bounds and the cross-key rules
    assert t.set_at(i, v) is None, name
    assert t.value_at(i) == f32(v)


@pytest.mark.parametrize("name", ["FS_GCS_ACTION", "FS_SNS_ACTION", "FS_FENCE_ACTION"])
def test_enums_take_an_index_and_refuse_non_integers(name):
    t = table()
    i = t.index_of(name)
    m = t.meta_at(i)
    assert m.values and (m.min, m.max) == (0.0, len(m.values) - 1)
    for bad in (0.5, -1.0, 2.0, 1e9, math.nan, math.inf):
        why = t.set_at(i, bad)
        assert why is not None and why.startswith("must be ") and "0 (" in why and _num(bad) in why, (bad, why)
    for k in range(len(m.values)):
        assert t.set_at(i, float(k)) is None and t.value_at(i) == float(k)


KNOWN_BAD = [("ASMC_Z_PI0", 1e9), ("ASMC_PSI_ALPHA", 1e6), ("LND_DESC_RATE", 1e-30), ("TKO_CLIMB_RATE", 1e-30),
             ("FS_SNS_TIMEOUT", 0.015), ("GF_ALT_MAX", 3.4e38), ("FS_GCS_ACTION", 0.5), ("FS_SNS_ACTION", 2.0),
             ("LIM_TILT_MAX", 1.2)]
KNOWN_BAD += [(f"ASMC_{ch}_{g}", v) for ch in ("Z", "PHI", "THE", "PSI") for g, v in
              (("LAM", 1e9), ("PIBAR", 1e9), ("BETA", 3.4e38))]
KNOWN_BAD += [(f"ASMC_{ch}_PIMIN", 5.0) for ch in ("PHI", "THE", "PSI")]
# the floors (issue 13): at 1e-30 each of these was taken, and all of them together kept the vehicle grounded
KNOWN_BAD += [(f"ASMC_{ch}_{g}", 1e-30) for ch in ("Z", "PHI", "THE", "PSI")
              for g in ("LAM", "BETA", "KAPPA", "PIMIN", "PI0", "BL")]
KNOWN_BAD += [("TKO_ALT", 1e-30), ("MIS_TAKEOFF_ALT", 0.1), ("LIM_TILT_MAX", 1e-30), ("ASMC_Z_ALPHA", 1.0)]


def test_the_tilt_limit_stays_above_the_position_loops_tilt():
    t = table()
    i = t.index_of("LIM_TILT_MAX")
    why = t.set_at(i, 0.3)  # the position loop commands up to controller.position.max_tilt_rad = 0.35
    assert why is not None and "controller.position.max_tilt_rad = 0.35" in why, why
    assert t.value_at(i) == f32(0.8) and t.set_at(i, 0.4) is None and t.value_at(i) == f32(0.4)


@pytest.mark.parametrize("name, value", KNOWN_BAD)
def test_known_bad_values_are_refused(name, value):
    t = table()
    i = t.index_of(name)
    assert t.set_at(i, value) is not None


def test_names_match_exactly():
    t = table()
    assert t.index_of("TKO_ALT") is not None
    for name in ("tko_alt", "Tko_Alt", "TKO_ALT\x00junk", "TKO_ALT ", "TKO_AL"):
        assert t.index_of(name) is None, name


def test_only_real32_is_accepted():
    t = table()
    i = t.index_of("TKO_ALT")
    why = t.set_at(i, 0.7, param_type=6)  # MAV_PARAM_TYPE_INT32
    assert why is not None and "REAL32" in why and t.value_at(i) == f32(0.5)
    assert t.set_at(i, 0.7, param_type=9) is None and t.value_at(i) == f32(0.7)


def test_a_change_that_breaks_another_value_is_refused_naming_it():
    t = table()
    why = t.set_at(t.index_of("GF_ALT_MAX"), 0.3)  # below TKO_ALT 0.5
    assert why is not None and why.startswith("would make TKO_ALT = 0.5 invalid")
    assert t.value_at(t.index_of("GF_ALT_MAX")) == 3.0


def test_pi0_stays_above_pi_min_as_in_the_configuration():
    t = table()
    assert t.set_at(t.index_of("ASMC_Z_PIMIN"), 0.3) is None  # pi0 2.83
    why = t.set_at(t.index_of("ASMC_Z_PI0"), 0.2)
    assert why is not None and "pi_min" in why


@pytest.mark.parametrize("kind, name, i", [a for a in ALL if a[0] == "asmc"], ids=lambda a: str(a))
def test_the_loader_says_the_same_for_the_same_value(kind, name, i):
    t = table(kind)
    m = t.meta_at(i)
    if m.values:
        return
    v = m.max if m.max_open else m.max + max(abs(m.max) * 1e-2, 1e-2)
    why = t.set_at(i, v)
    with pytest.raises(ConfigError) as ei:
        load_config(overrides=[f"{m.key}={v!r}"])
    e = ei.value
    assert e.source == "--set" and e.path == m.key
    # the same bounds, units and reason: "expected a number in ... (reason)" vs "must be in ..., got v (reason)"
    said = str(e).split(": expected a number ", 1)[1]
    assert why.replace("must be ", "", 1).replace(f", got {_num(v)}", "") == said, (why, said)


def test_settings_problem_and_from_config():
    cfg = load_config()
    s = AutopilotSettings.from_config(cfg)
    assert s.problem() is None
    s.sensor_timeout_s = 0.015
    key, what, value = s.problem()
    assert key == "controller.failsafe.sensor_timeout_s" and "[0.1, 10] s" in what and value == 0.015
    assert s.as_config()["controller"]["limits"]["max_altitude_m"] == 3.0


def test_mis_takeoff_alt_is_px4s_name_for_tko_alt():
    """MAVSDK's action.takeoff() reads MIS_TAKEOFF_ALT for every autopilot but ArduPilot and sends it as the
    takeoff altitude: one setting under both names, each change seen through the other, the same refusals."""
    t = table()
    px4, ours = t.index_of("MIS_TAKEOFF_ALT"), t.index_of("TKO_ALT")
    assert px4 is not None and t.value_at(px4) == t.value_at(ours) == f32(0.5)
    assert t.set_at(px4, 1.5) is None and t.value_at(ours) == f32(1.5) and t.settings.takeoff_altitude_m == 1.5
    assert t.set_at(ours, 0.8) is None and t.value_at(px4) == f32(0.8)
    why = t.set_at(px4, 10.0)  # above GF_ALT_MAX 3
    assert why is not None and "geofence" in why and t.value_at(px4) == t.value_at(ours) == f32(0.8)
    assert t.meta_at(px4).units == t.meta_at(ours).units == "m"


# ---- survivors of bench/mutation.py (Cosmic Ray over params.py with these tests) ------------------------------

def test_a_value_must_be_a_real_number_not_text_or_a_bool():
    t = table()
    i = t.index_of("TKO_ALT")
    before = t.value_at(i)
    assert t.set_at(i, "0.7") == "not a number: '0.7'"
    assert t.set_at(i, True) == "not a number: True"
    assert t.value_at(i) == before


def test_names_longer_than_the_16_characters_of_param_id_are_refused():
    from asmc_link.onboard.params import gain_param_name as name

    with pytest.raises(ValueError, match="longer than 16 characters"):
        name("asmc", "z", "abcdefghij")  # ASMC_Z_ABCDEFGHIJ: 17
    assert name("asmc", "z", "abcdefghi") == "ASMC_Z_ABCDEFGHI"  # 16: the limit itself
