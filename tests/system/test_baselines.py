"""The two baselines: 'fts' (adaptive backstepping fast terminal SMC, reconstruction of the paper's [13]) and
'pid' (cascaded PID like the MathWorks Parrot Minidrone flight controller).

Closed loops fly the real Simulator and Autopilot objects in one process (gcs/session/inprocess.py) on the real
estimator, and once through the real processes (`asmc-gcs fly`).
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import fly, read_csv

import asmc_link
from asmc_link.common.config import ConfigError, load_config
from asmc_link.common.geometry import euler_from_quat
from asmc_link.common.vehicle import CHANNELS, VehicleParams
from asmc_link.onboard.control.base import ControlOutput, Estimate, Reference
from asmc_link.onboard.control.factory import REGISTRY, make_controller
from asmc_link.onboard.control.fts import FTS, FTSChannelGains, FTSConfig, terminal
from asmc_link.onboard.control.pid import PID, TANH_SAT_FACTOR, PIDChannelGains, PIDConfig
from gcs.session.inprocess import fly_in_process

DEFAULTS = yaml.safe_load((Path(asmc_link.__file__).parent / "data" / "defaults.yaml").read_text())
PAPER = VehicleParams.from_dict("paper", DEFAULTS["vehicle"]["profiles"]["paper"])
FTS_KEYS = ("c1", "a", "b", "q", "k1", "k2", "r", "gamma", "sigma", "rho0", "eps", "boundary_layer")
PID_KEYS = ("k_outer", "rate_max", "kp", "ki", "kd", "i_max", "d_lpf_hz")
BASELINES = ("fts", "pid")
DT = 0.005
LEVEL = Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def fts_ctl(saturation: str = "tanh") -> FTS:
    return FTS(PAPER, FTSConfig.from_dict(copy.deepcopy(DEFAULTS["controller"]["fts"])), saturation)


def pid_ctl(saturation: str = "tanh") -> PID:
    return PID(PAPER, PIDConfig.from_dict(copy.deepcopy(DEFAULTS["controller"]["pid"])), saturation)


def hold(z=0.0, phi=0.0, theta=0.0, psi=0.0) -> Reference:
    return Reference((z, 0.0, 0.0), (phi, 0.0, 0.0), (theta, 0.0, 0.0), (psi, 0.0, 0.0))


def truth_track(rows):
    """(t, altitude, roll, pitch) arrays of the ground truth recorded by fly_in_process."""
    t = np.array([r[0] for r in rows])
    z = np.array([-r[1][2] for r in rows])
    eul = np.array([euler_from_quat(*r[1][6:10]) for r in rows])
    return t, z, eul[:, 0], eul[:, 1]


# ------------------------------------------------------------------------------------ config and factory
@pytest.mark.parametrize("kind", BASELINES)
def test_defaults_validate_and_the_factory_builds_each_baseline(kind):
    cfg = load_config("hover-short", overrides=[f"controller.type={kind}"])
    ctl = make_controller(cfg["controller"], PAPER)
    assert isinstance(ctl, FTS if kind == "fts" else PID)
    assert kind in REGISTRY
    keys = FTS_KEYS if kind == "fts" else PID_KEYS
    assert ctl.gain_names() == keys
    for ch in CHANNELS:
        assert tuple(cfg["controller"][kind]["channels"][ch]) == keys  # names as in the YAML
        for k in keys:
            assert ctl.get_gain(ch, k) == cfg["controller"][kind]["channels"][ch][k]


@pytest.mark.parametrize("kind", BASELINES)
def test_every_gain_has_a_mavlink_parameter_name(kind):
    params = pytest.importorskip("asmc_link.onboard.params")
    ctl = make_controller(load_config("hover-short", overrides=[f"controller.type={kind}"])["controller"], PAPER)
    names = {params.gain_param_name(kind, ch, g) for ch in CHANNELS for g in ctl.gain_names()}
    assert len(names) == 4 * len(ctl.gain_names())  # at most 16 characters (else ValueError) and unique


@pytest.mark.parametrize("override", [
    "controller.fts.channels.z.q=1.0", "controller.fts.channels.phi.q=0.0", "controller.fts.channels.psi.r=1.5",
    "controller.fts.channels.theta.a=0.0", "controller.fts.channels.z.gamma=-1.0",
    "controller.fts.channels.z.eps=0.0", "controller.fts.channels.z.boundary_layer=0.0",
    "controller.pid.channels.phi.kp=-1.0", "controller.pid.channels.psi.rate_max=0.0",
    "controller.pid.channels.z.d_lpf_hz=0.0", "controller.pid.channels.z.kd=-0.1",
    "controller.pid.channels.z.nope=1.0", "controller.fts.switching=soft",
])
def test_config_rejects_bad_baseline_gains(override):
    with pytest.raises(ConfigError):
        load_config("hover-short", overrides=[override])


# ------------------------------------------------------------------------------- gain get/set interface
@pytest.mark.parametrize("kind", BASELINES)
def test_gain_round_trip_and_rejection(kind):
    ctl = fts_ctl() if kind == "fts" else pid_ctl()
    for ch in CHANNELS:
        for k in ctl.gain_names():
            v = ctl.get_gain(ch, k)
            new = v * 0.9 if k in ("q", "r") else v * 1.25 + 0.01
            ctl.set_gain(ch, k, new)
            assert ctl.get_gain(ch, k) == pytest.approx(new)
            ctl.set_gain(ch, k, v)
            assert ctl.get_gain(ch, k) == v
    with pytest.raises(ValueError, match="unknown channel"):
        ctl.set_gain("x", ctl.gain_names()[0], 1.0)
    with pytest.raises(ValueError, match="unknown gain"):
        ctl.get_gain("z", "lam")
    bad = ([("q", 1.0), ("q", 0.0), ("r", 1.0), ("a", 0.0), ("b", -1.0), ("sigma", -0.1), ("eps", 0.0),
            ("boundary_layer", 0.0), ("gamma", math.nan), ("k1", math.inf), ("c1", "abc")]
           if kind == "fts" else
           [("kp", -1.0), ("ki", -0.5), ("rate_max", 0.0), ("d_lpf_hz", 0.0), ("kd", math.nan),
            ("i_max", math.inf), ("k_outer", "abc")])
    for name, value in bad:
        before = ctl.get_gain("phi", name)
        with pytest.raises(ValueError):
            ctl.set_gain("phi", name, value)
        assert ctl.get_gain("phi", name) == before  # a rejected value leaves the gain alone


def test_gain_dataclasses_reject_missing_and_unknown_keys():
    d = dict(DEFAULTS["controller"]["fts"]["channels"]["z"])
    with pytest.raises(ValueError, match="unknown keys"):
        FTSChannelGains.from_dict({**d, "lam": 1.0})
    d = dict(DEFAULTS["controller"]["pid"]["channels"]["z"])
    del d["kp"]
    with pytest.raises(ValueError, match="missing keys"):
        PIDChannelGains.from_dict(d)
    with pytest.raises(ValueError, match="channels"):
        PIDConfig.from_dict({"channels": {"z": DEFAULTS["controller"]["pid"]["channels"]["z"]}})


def test_set_gain_in_flight_keeps_the_state_and_reset_restores_it():
    ctl = fts_ctl()
    for _ in range(50):
        ctl.step(LEVEL, hold(z=0.5, phi=0.2), 0.0, DT)
    rho = ctl.rho
    assert rho != tuple(ctl.get_gain(ch, "rho0") for ch in CHANNELS)
    ctl.set_gain("z", "rho0", 0.7)
    ctl.set_gain("z", "k1", 3.0)
    assert ctl.rho == rho  # no reset in flight
    ctl.reset()
    assert ctl.rho[0] == 0.7
    pid = pid_ctl()
    for _ in range(50):
        pid.step(LEVEL, hold(z=0.01, phi=0.001), 0.0, DT)
    ints = pid.integrators
    assert ints[0] > 0.0 and ints[1] > 0.0
    pid.set_gain("phi", "ki", 2.0 * pid.get_gain("phi", "ki"))
    assert pid.integrators == ints
    pid.reset()
    assert pid.integrators == (0.0, 0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------------- outputs (contract)
@pytest.mark.parametrize("kind", BASELINES)
@pytest.mark.parametrize("saturation", ["tanh", "hard"])
def test_outputs_follow_the_contract(kind, saturation):
    ctl = fts_ctl(saturation) if kind == "fts" else pid_ctl(saturation)
    est = Estimate(0.3, 0.1, 0.05, -0.02, 0.4, 0.1, -0.2, 0.05)
    out = ctl.step(est, hold(0.5, 0.3, -0.2, 0.1), 100.0, DT)
    assert isinstance(out, ControlOutput)
    umax = PAPER.u_max
    for i in range(4):
        assert all(math.isfinite(x[i]) for x in out)
        assert abs(out.u_sat[i]) <= umax[i] + 1e-15
        assert out.du[i] == pytest.approx(out.u[i] - out.u_sat[i])
        if saturation == "tanh":
            assert out.u_sat[i] == pytest.approx(umax[i] * math.tanh(out.u[i] / umax[i]))
    assert out.delta1 == out.delta2 == (0.0, 0.0, 0.0, 0.0)
    if kind == "pid":
        assert out.s == out.gain == (0.0, 0.0, 0.0, 0.0)
    else:
        assert out.gain == tuple(ctl.get_gain(ch, "rho0") for ch in CHANNELS)  # rho used in this tick
        assert all(s != 0.0 for s in out.s)


def test_pid_hover_feedforward_is_tilt_corrected():
    ctl = pid_ctl()
    phi, theta = 0.4, -0.3
    est = Estimate(0.5, 0.0, phi, theta, 0.0, 0.0, 0.0, 0.0)
    out = ctl.step(est, hold(0.5, phi, theta, 0.0), 0.0, DT)
    assert out.u[0] == pytest.approx(PAPER.mass_kg * PAPER.g_m_s2 / (math.cos(phi) * math.cos(theta)))
    assert out.u[1:] == pytest.approx((0.0, 0.0, 0.0))


def test_pid_derivative_acts_on_the_measurement_not_the_setpoint():
    ctl = pid_ctl()
    ctl.set_gain("phi", "kd", 0.1)
    ctl.step(LEVEL, hold(), 0.0, DT)
    a = ctl.step(LEVEL, hold(), 0.0, DT).u[1]
    b = ctl.step(LEVEL, hold(phi=0.1), 0.0, DT).u[1]  # a setpoint step: no derivative kick
    kp, ko = ctl.get_gain("phi", "kp"), ctl.get_gain("phi", "k_outer")
    assert b - a == pytest.approx(kp * min(ko * 0.1, ctl.get_gain("phi", "rate_max")) / (PAPER.arm_m / PAPER.ixx_kg_m2))
    moving = Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0)
    c = ctl.step(moving, hold(phi=0.1), 0.0, DT).u[1]  # the measured rate jumps: the D term answers
    assert c < b - kp * 0.5 / (PAPER.arm_m / PAPER.ixx_kg_m2)


# ---------------------------------------------------------------------------------------- anti-windup
@pytest.mark.parametrize("saturation", ["tanh", "hard"])
def test_pid_integrator_does_not_grow_while_saturated(saturation):
    ref = hold(z=5.0, phi=1.0, theta=-1.0, psi=2.0)  # far away

    def make(params):
        ctl = PID(params, PIDConfig.from_dict(copy.deepcopy(DEFAULTS["controller"]["pid"])), saturation)
        for ch in CHANNELS:  # a stiff inner loop: every channel saturates on this error
            ctl.set_gain(ch, "kp", 100.0)
            ctl.set_gain(ch, "rate_max", 1.0)
        return ctl

    ctl = make(PAPER)
    k = 1.0 if saturation == "hard" else TANH_SAT_FACTOR
    for _ in range(400):
        out = ctl.step(LEVEL, ref, 0.0, DT)
        assert all(abs(out.u[i]) > k * PAPER.u_max[i] for i in range(4))
        assert ctl.integrators == (0.0, 0.0, 0.0, 0.0)
    # the same error on an actuator that does not saturate: the integrators grow, in the error's direction,
    # up to i_max
    big = make(replace(PAPER, u_max_z_n=1e9, u_max_phi=1e9, u_max_theta=1e9, u_max_psi=1e9))
    for _ in range(20):
        big.step(LEVEL, ref, 0.0, DT)
    ints = big.integrators
    assert ints[0] > 0.0 and ints[1] > 0.0 and ints[2] < 0.0 and ints[3] > 0.0
    for _ in range(4000):
        big.step(LEVEL, ref, 0.0, DT)
    assert big.integrators == pytest.approx(tuple(math.copysign(big.get_gain(ch, "i_max"), x)
                                                  for ch, x in zip(CHANNELS, ints, strict=True)))


def test_pid_integrator_still_unwinds_while_saturated_against_the_error():
    ctl = pid_ctl()
    ctl.set_gain("phi", "kd", 1.0)
    ctl.set_gain("phi", "kp", 50.0)
    out = ctl.step(Estimate(0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0), hold(phi=-0.001), 0.0, DT)
    assert out.u[1] < -TANH_SAT_FACTOR * PAPER.u_max_phi  # saturated along the error: held
    assert ctl.integrators[1] == 0.0
    # the rate drops to 0: the derivative on the measurement saturates the output positive while the rate
    # error is still negative, so integrating moves away from the limit and is allowed
    out = ctl.step(LEVEL, hold(phi=-0.001), 0.0, DT)
    assert out.u[1] > TANH_SAT_FACTOR * PAPER.u_max_phi
    assert ctl.integrators[1] < 0.0


# ------------------------------------------------------------------------------- fts terminal term
@pytest.mark.parametrize("q", [0.2, 0.5, 0.6, 0.9])
@pytest.mark.parametrize("eps", [1e-4, 0.01, 0.1])
def test_fts_terminal_term_is_finite_and_c1_at_zero_and_at_eps(q, eps):
    v, d = terminal(0.0, q, eps)
    assert v == 0.0 and d == pytest.approx((2.0 - q) * eps ** (q - 1.0)) and math.isfinite(d)
    for z1 in (1e-300, -1e-300, 5e-324, eps / 2, -eps / 2):
        v, d = terminal(z1, q, eps)
        assert math.isfinite(v) and math.isfinite(d) and 0.0 < d <= (2.0 - q) * eps ** (q - 1.0) + 1e-12
        assert v * z1 >= 0.0
    for z1 in (eps, -eps):  # value and slope continuous at |z1| = eps
        below = terminal(z1 * (1 - 1e-9), q, eps)
        above = terminal(z1, q, eps)
        assert below[0] == pytest.approx(above[0], rel=1e-6) and below[1] == pytest.approx(above[1], rel=1e-6)
        assert above[0] == pytest.approx(math.copysign(eps ** q, z1))
    assert terminal(2.0, q, eps) == pytest.approx((2.0 ** q, q * 2.0 ** (q - 1.0)))
    assert terminal(-2.0, q, eps)[0] == pytest.approx(-(2.0 ** q))


def test_fts_is_finite_on_the_reference_and_follows_the_reconstructed_law():
    ctl = fts_ctl("hard")
    ctl.switching = "sign"
    out = ctl.step(Estimate(0.5, 0.0, 0.1, -0.1, 0.2, 0.0, 0.0, 0.0), hold(0.5, 0.1, -0.1, 0.2), 0.0, DT)
    assert all(math.isfinite(u) for u in out.u) and out.s == (0.0, 0.0, 0.0, 0.0)
    assert out.u[0] == pytest.approx(PAPER.mass_kg * PAPER.g_m_s2 / (math.cos(0.1) ** 2))
    assert out.u[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # one channel by hand: (B1)-(B4) of control/fts.py, friction and coupling 0 (rates 0)
    ctl = fts_ctl("hard")
    g = {k: ctl.get_gain("phi", k) for k in FTS_KEYS}
    z1 = -0.2
    out = ctl.step(LEVEL, hold(phi=0.2), 0.0, DT)
    sig, _ = terminal(z1, g["q"], g["eps"])
    s = (g["c1"] + g["a"]) * z1 + g["b"] * sig
    expect = (-z1 - g["k1"] * s + g["k2"] * abs(s) ** g["r"] - g["rho0"] * math.tanh(s / g["boundary_layer"]))
    assert out.s[1] == pytest.approx(s)
    assert out.u[1] == pytest.approx(expect / (PAPER.arm_m / PAPER.ixx_kg_m2))


def test_fts_adaptive_gain_grows_off_the_surface_and_leaks_on_it():
    ctl = fts_ctl()
    for _ in range(200):
        out = ctl.step(LEVEL, hold(phi=0.3), 0.0, DT)
    assert ctl.rho[1] > ctl.get_gain("phi", "rho0")
    high = ctl.rho[1]
    for _ in range(200):
        ctl.step(LEVEL, hold(), 0.0, DT)  # on the surface: s = 0, rho leaks towards 0
    sigma = ctl.get_gain("phi", "sigma")
    gamma = ctl.get_gain("phi", "gamma")
    assert ctl.rho[1] == pytest.approx(high * (1.0 - DT * gamma * sigma) ** 200)
    assert out.gain[1] > 0.0


# ---------------------------------------------------------------------- closed loop, real estimator
@pytest.mark.parametrize("kind", BASELINES)
def test_hover_short_in_process_reaches_and_holds_half_a_metre(kind):
    cfg = load_config("hover-short", overrides=[f"controller.type={kind}"])
    _, _, rows = fly_in_process(cfg, cfg["scenario"]["duration_s"], record=True)
    t, z, phi, theta = truth_track(rows)
    after = t >= 5.0
    assert after.sum() > 400
    err = np.abs(z[after] - 0.5)
    assert np.all(err < 0.05), f"{kind}: max error after 5 s {err.max():.3f} m"
    assert np.all(z >= 0.0)
    assert np.max(np.abs(phi[after])) < 0.05 and np.max(np.abs(theta[after])) < 0.05


@pytest.mark.parametrize("kind", BASELINES)
def test_paper_study_in_process_does_not_diverge(kind):
    cfg = load_config("paper-study", overrides=[f"controller.type={kind}"])
    _, _, rows = fly_in_process(cfg, cfg["scenario"]["duration_s"], record=True)
    t, z, phi, theta = truth_track(rows)
    assert t[-1] >= 59.9
    airborne = t >= t[np.argmax(z > 0.3)]  # after take-off
    assert np.all((z[airborne] >= 0.0) & (z[airborne] <= 2.0)), f"{kind}: altitude left [0, 2] m"
    assert np.max(np.abs(phi)) < 1.2 and np.max(np.abs(theta)) < 1.2, f"{kind}: attitude diverged"


# -------------------------------------------------------------------------------- the real processes
@pytest.mark.parametrize("kind", BASELINES)
def test_hover_short_through_the_real_processes(kind, tmp_path, run_dir_of):
    proc, result = fly(tmp_path, "--scenario", "hover-short", "--controller", kind)
    assert proc.returncode == 0, proc.stderr
    run = run_dir_of(result)
    assert yaml.safe_load((run / "config.yaml").read_text())["controller"]["type"] == kind
    tel = read_csv(run / "telemetry.csv")
    t, z = tel["t_s"], tel["true_z_m"]
    after = t >= 5.0
    assert after.sum() > 400
    assert np.all(np.abs(z[after] - 0.5) < 0.05), f"max error after 5 s {np.max(np.abs(z[after] - 0.5)):.3f} m"
    if kind == "fts":
        assert np.all(np.isfinite(tel["gain_z"])) and np.any(tel["gain_z"] != 0.0)  # rho is logged
