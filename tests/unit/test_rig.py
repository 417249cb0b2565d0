"""The gimbal-and-rail test rig (issue 12, item 1; sitl/plant.py) and the saturation pairings (item 2;
asmc_link/onboard/control/saturation.py)."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
import yaml

import asmc_link
from asmc_link.common.geometry import euler_from_quat, quat_from_euler
from asmc_link.common.vehicle import CHANNELS, VehicleParams
from asmc_link.onboard.control.base import Estimate
from asmc_link.onboard.control.model import NominalModel
from asmc_link.onboard.control.saturation import HARD_PLANT, SATURATIONS, delta_u, g_hard, saturation_function
from asmc_link.onboard.mixer import Mixer
from sitl.plant import Plant, derivative

DEFAULTS = yaml.safe_load((Path(asmc_link.__file__).parent / "data" / "defaults.yaml").read_text())
PAPER = VehicleParams.from_dict("paper", DEFAULTS["vehicle"]["profiles"]["paper"])
MAMBO = VehicleParams.from_dict("mambo", DEFAULTS["vehicle"]["profiles"]["mambo"])


def random_state(rng: random.Random, p: VehicleParams, vz: float) -> list[float]:
    """Tilt below 60 deg (cos(phi) cos(theta) far above the model's floor), rates up to 3 rad/s, rotor speeds
    anywhere in [w_min, w_max]; horizontal velocity 0 (the rig's), vertical speed vz (up)."""
    s = [0.0] * 17
    s[2] = -1.0
    s[5] = -vz
    s[6:10] = quat_from_euler(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-3.0, 3.0))
    s[10:13] = [rng.uniform(-3.0, 3.0) for _ in range(3)]
    s[13:17] = [rng.uniform(max(p.w_min_rad_s, 300.0), p.w_max_rad_s) for _ in range(4)]
    return s


def eq5(p: VehicleParams, s: list[float]) -> tuple[float, float, float, float]:
    """f_i + b_i u_i of eq. (5) (the controller's NominalModel with the plant's own parameters, zero
    uncertainty), u of eq. (4) from the rotor speeds, Wbar of the same speeds."""
    phi, theta, psi = euler_from_quat(*s[6:10])
    est = Estimate(-s[2], -s[5], phi, theta, psi, s[10], s[11], s[12])
    w = s[13:17]
    f, b = NominalModel(p).f_b(est, w[0] - w[1] + w[2] - w[3])
    u = Mixer(p).channels(w)
    return tuple(f[i] + b[i] * u[i] for i in range(4))  # type: ignore[return-value]


@pytest.mark.parametrize("params", [PAPER, MAMBO], ids=["paper", "mambo"])
def test_rig_channel_accelerations_are_eq5(params):
    """On the rig, for random attitudes, rates and rotor speeds: the plant's z'' and body angular accelerations
    p', q', r' are eq. (5)'s f_i + b_i u_i.

    - Angular: exact (to rounding). Euler's equation in the body frame, the rotor gyroscopic term and the odd
      friction are eq. (5)'s terms; what eq. (5) neglects there is kinematic, not dynamic: it uses the body
      rates as Euler rates (phi'' = p' + d/dt(sin(phi) tan(theta) q + cos(phi) tan(theta) r)), so the
      comparison is on the body rates, the chi_2 the controller measures with the gyro.
    - Vertical at vz = 0: exact (horizontal velocity is 0 on the rig, so the drag vanishes).
    - Vertical at vz != 0: the plant's body-frame linear drag, which eq. (5) neglects, and nothing else:
      z'' - eq.(5) = -(c + (c_z - c) cos^2(phi) cos^2(theta)) / m * vz, checked to rounding.
    """
    rng = random.Random(12)
    m = params.mass_kg
    c, cz = params.drag_lin_n_s_m, params.drag_lin_z_n_s_m
    for _ in range(200):
        for vz in (0.0, rng.uniform(-3.0, 3.0)):
            s = random_state(rng, params, vz)
            d = derivative(params, s, s[13:17], rig="gimbal_rail")
            assert d[3] == 0.0 and d[4] == 0.0  # the rail cancels the horizontal force
            fz, fphi, fth, fpsi = eq5(params, s)
            phi, theta, _ = euler_from_quat(*s[6:10])
            c2 = (math.cos(phi) * math.cos(theta)) ** 2
            drag = -(c + (cz - c) * c2) / m * vz
            assert -d[5] == pytest.approx(fz + drag, rel=1e-12, abs=1e-12)
            for got, want in zip(d[10:13], (fphi, fth, fpsi), strict=True):
                assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_rig_and_free_differ_only_in_the_horizontal_force():
    """Same state with no horizontal velocity: the rig's derivative is the free one with the horizontal
    acceleration removed (rail without friction: the vertical force is the free one; torques unchanged)."""
    rng = random.Random(3)
    for _ in range(50):
        s = random_state(rng, PAPER, rng.uniform(-2.0, 2.0))
        free = derivative(PAPER, s, s[13:17], force_ned_n=(0.05, -0.02, 0.01))
        rig = derivative(PAPER, s, s[13:17], force_ned_n=(0.05, -0.02, 0.01), rig="gimbal_rail")
        assert rig[3:5] == [0.0, 0.0] and free[3:5] != [0.0, 0.0]
        assert rig[:3] + rig[5:] == free[:3] + free[5:]
    with pytest.raises(ValueError, match="unknown rig"):
        Plant(PAPER, 0.005, rig="rail")


def test_default_plant_is_free_flight():
    p = Plant(PAPER, 0.005)
    assert p.rig == "free"
    assert DEFAULTS["vehicle"]["rig"] == "free"


@pytest.fixture(scope="module")
def rig_flight():
    """paper-study-rig, ASMC, the paper's pairing, seed 1: the 60 s study in one process, with the controller's
    output kept per tick."""
    from asmc_link.common.config import load_config
    from asmc_link.onboard.autopilot import Autopilot
    from gcs.session.inprocess import to_step
    from sitl.sim import Simulator

    cfg = load_config("paper-study-rig", overrides=["controller.saturation=paper", "run.seed=1"])
    sim = Simulator(cfg)
    ap = Autopilot(cfg)
    n = int(round(60.0 * sim.rate_hz))
    delay = int(cfg["run"]["actuator_delay_steps"])
    pending = [((0.0, 0.0, 0.0, 0.0), False)] * delay
    states, outs = [], []
    for _ in range(n):
        motors = ap.tick(to_step(sim.sample()))
        pending.append((motors, ap.armed))
        controls, armed = pending.pop(0)
        sim.step(controls, armed)
        states.append(list(sim.plant.state))
        outs.append((ap.state, ap.out))
    return cfg, states, outs


def test_rig_study_stays_at_the_horizontal_origin(rig_flight):
    """The 60 s study on the rig: horizontal position and velocity exactly 0 at every step, by construction
    (in free flight the same flight ends ~1.5 km away); the vehicle flies (off the ground after take-off)."""
    _, states, _ = rig_flight
    assert len(states) == 12000
    assert all(s[0] == 0.0 and s[1] == 0.0 and s[3] == 0.0 and s[4] == 0.0 for s in states)
    assert min(-s[2] for s in states[400:]) > 0.1


def test_saturation_pairings_plant_side_and_model_side():
    """What the mixer gets and what drives the auxiliary system, per choice (saturation.py's table)."""
    assert SATURATIONS == ("tanh", "hard", "paper", "delivered")
    um = 1.2
    for u in (-3.0, -1.2, -0.3, 0.0, 0.6, 1.19, 2.4):
        for kind in HARD_PLANT:
            assert saturation_function(kind)(u, um) == g_hard(u, um)
        assert delta_u(u, um, "paper") == u - um * math.tanh(u / um)
        assert delta_u(u, um, "hard") == u - g_hard(u, um)
        assert delta_u(u, um, "tanh") == delta_u(u, um, "paper")


def test_paper_pairing_delta_u_small_inside_the_limit_large_when_saturated():
    """The paper's pairing cannot give Delta u = 0 inside the limit (u - u_max tanh(u / u_max) != 0 for any
    u != 0); what holds is a bound: |Delta u| <= |u|^3 / (3 u_max^2), i.e. below 1/3 (u/u_max)^2 of |u|:
    under 0.33 % of u at |u| <= 0.1 u_max, 3 % at 0.3 u_max, 8.3 % at 0.5 u_max (hover thrust on the paper
    profile is 0.52 u_max_z). Saturated, Delta u grows like |u| - u_max: at 2 u_max it is 1.04 u_max."""
    um = 1.0
    for x in [i / 100.0 for i in range(1, 101)]:
        du = delta_u(x * um, um, "paper")
        assert 0.0 < du <= x ** 3 / 3.0 * um
    assert delta_u(0.1, um, "paper") / 0.1 < 0.0034
    assert delta_u(0.3, um, "paper") / 0.3 < 0.03
    assert delta_u(2.0, um, "paper") == pytest.approx(2.0 - math.tanh(2.0))
    for x in (1.5, 2.0, 5.0, 20.0):  # saturated: within tanh's tail of |u| - u_max
        assert x - 1.0 <= delta_u(x, um, "paper") <= x - math.tanh(1.0)


def test_paper_pairing_in_the_study_delta_u_only_large_while_saturated(rig_flight):
    """In the study on the rig (paper's pairing): per channel, on the ticks where |u| <= 0.5 u_max, |Delta u|
    stays within the bound of the tanh model (<= |u|^3 / (3 u_max^2) <= u_max / 24); on the ticks where
    |u| > u_max it is at least |u| - u_max. The plant gets clip(u) on every tick (u_sat)."""
    cfg, _, outs = rig_flight
    umax = VehicleParams.from_dict("paper", cfg["vehicle"]["profiles"]["paper"]).u_max
    n_sat = [0] * 4
    for _st, out in outs:
        if out.u == (0.0,) * 4:
            continue
        for i in range(4):
            u, um, du = out.u[i], umax[i], out.du[i]
            assert out.u_sat[i] == g_hard(u, um)
            if abs(u) <= 0.5 * um:
                assert abs(du) <= abs(u) ** 3 / (3 * um * um) + 1e-15
            elif abs(u) > um:
                n_sat[i] += 1
                assert abs(du) >= abs(u) - um - 1e-15
    assert all(n > 0 for n in n_sat), dict(zip(CHANNELS, n_sat, strict=True))


def test_delivered_pairing_uses_the_mixers_channels():
    """'delivered': Delta u = u - the channels of the rotor speeds the mixer commanded; 0 to rounding while
    nothing saturates, the full excess when the mixer gives something up."""
    from asmc_link.onboard.control.asmc import ASMC, ASMCConfig
    from asmc_link.onboard.control.base import ControlOutput

    ctl = ASMC(PAPER, ASMCConfig.from_dict(DEFAULTS["controller"]["asmc"]), saturation="delivered")
    mixer = Mixer(PAPER)
    z4 = (0.0,) * 4
    u = (0.6, 2e-4, -3e-4, 5e-5)
    out = ControlOutput(u, u, z4, z4, z4, z4, z4)
    w = mixer.motor_speeds(u)
    got = ctl.deliver(out, mixer.channels(w))
    assert all(abs(d) < 1e-15 for d in got.du)
    big = (2.0, 0.0, 0.0, 0.0)  # more thrust than the rotors give (4 kt w_max^2 = 1.307 N)
    w = mixer.motor_speeds(big)
    got = ctl.deliver(ControlOutput(big, big, z4, z4, z4, z4, z4), mixer.channels(w))
    assert got.du[0] == pytest.approx(2.0 - 4 * PAPER.kt_n_s2 * PAPER.w_max_rad_s ** 2)


@pytest.mark.parametrize("name", ["paper-study", "paper-study-yaw07"])
def test_rig_scenarios_are_the_study_on_the_rig(name):
    """paper-study-rig and paper-study-yaw07-rig differ from the free-flight studies in the rig and the name
    only; the free-flight studies (the README's published numbers) stay free."""
    from asmc_link.common.config import load_config

    free, rig = load_config(name), load_config(f"{name}-rig")
    assert free["vehicle"]["rig"] == "free" and rig["vehicle"]["rig"] == "gimbal_rail"
    assert rig["scenario"]["name"] == f"{name}-rig"
    rig["vehicle"]["rig"] = "free"
    rig["scenario"]["name"] = name
    assert rig == free
