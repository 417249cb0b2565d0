"""The yaw swing at the study's 40 s step (issue 12, item 7) pinned down in a 7 s flight on the rig.

The 40 s moment of paper-study-rig, without its disturbances: phi held at 0.7 rad, and at t = 4 s theta_d steps
-0.5 -> 0.7 rad while psi_d steps 0.7 -> -0.5 rad. psi first swings the wrong way (up), whichever controller
flies, although the yaw rate r goes the right way (down): the pitch step's q enters psi through the Euler
kinematics psi' = (q sin phi + r cos phi) / cos theta, which eq. (5) drops, and 0.15 rad/s^2 of yaw authority
cannot cancel it. Remove either factor of q sin phi (no roll, or no pitch step) and the swing is gone.
bench/yaw_swing.py measures the same on the full study with more ablations (docs/paper.md, section 7).
"""

from __future__ import annotations

import math

import pytest

from asmc_link.common.config import load_config
from asmc_link.common.geometry import euler_from_quat
from asmc_link.onboard.autopilot import Autopilot
from gcs.session.inprocess import to_step
from sitl.sim import Simulator

STEP_S = 4.0
DURATION_S = 6.5


def fly(controller: str = "asmc", phi_rad: float = 0.7, pitch_step: bool = True) -> list[tuple[float, ...]]:
    """(t, phi, theta, psi, q, r) of the true state per control step."""
    theta = f"[[0.0, -0.5], [{STEP_S}, 0.7]]" if pitch_step else "[[0.0, -0.5]]"
    ov = ["run.seed=1", f"controller.type={controller}", f"scenario.duration_s={DURATION_S}",
          "scenario.references.z=[[0.0, 0.5]]", f"scenario.references.phi=[[0.0, {phi_rad}]]",
          f"scenario.references.theta={theta}", f"scenario.references.psi=[[0.0, 0.7], [{STEP_S}, -0.5]]",
          "scenario.initial.yaw_rad=0.7", *(f"disturbance.channels.{c}.amplitude=0.0" for c in ("z", "phi",
                                                                                                  "theta", "psi"))]
    cfg = load_config("paper-study-rig", overrides=ov)
    sim, ap = Simulator(cfg), Autopilot(cfg)
    pending = [((0.0, 0.0, 0.0, 0.0), False)] * int(cfg["run"]["actuator_delay_steps"])
    out = []
    for _ in range(int(round(DURATION_S * sim.rate_hz))):
        motors = ap.tick(to_step(sim.sample()))
        pending.append((motors, ap.armed))
        controls, armed = pending.pop(0)
        sim.step(controls, armed)
        s = sim.plant.state
        out.append((sim.t_s, *euler_from_quat(*s[6:10]), s[11], s[12]))
    return out


def after_step(rows: list[tuple[float, ...]]) -> dict[str, float]:
    """The wrong-way swing of psi in the 2 s after the step, and the two kinematic terms' integrals over it."""
    i0 = next(i for i, r in enumerate(rows) if r[0] >= STEP_S)
    w = [r for r in rows if STEP_S <= r[0] <= STEP_S + 2.0]
    dt = rows[1][0] - rows[0][0]
    return {"psi0": rows[i0][3], "phi0": rows[i0][1], "swing": max(r[3] for r in w) - rows[i0][3],
            "q_term": sum(q * math.sin(ph) / math.cos(th) for _, ph, th, _, q, _ in w) * dt,
            "r_term": sum(r * math.cos(ph) / math.cos(th) for _, ph, th, _, _, r in w) * dt,
            "max_abs_error": max(abs(-0.5 - r[3]) for r in w)}


@pytest.mark.parametrize("controller", ["asmc", "smc"])
def test_pitch_step_at_large_roll_swings_yaw_the_wrong_way(controller):
    a = after_step(fly(controller))
    assert a["phi0"] == pytest.approx(0.7, abs=0.05) and a["psi0"] == pytest.approx(0.7, abs=0.1)
    assert a["swing"] > 0.4  # psi climbs towards +1.2 rad although psi_d went to -0.5
    assert a["r_term"] < 0.0  # the yaw torque turns the body the right way ...
    assert a["q_term"] > a["swing"]  # ... and the pitch rate seen through sin(phi) more than undoes it
    assert a["max_abs_error"] < math.pi  # the yaw error never reaches the wrap at +-pi


@pytest.mark.parametrize("case", [{"phi_rad": 0.0}, {"pitch_step": False}])
def test_swing_goes_without_roll_or_without_the_pitch_step(case):
    a = after_step(fly("asmc", **case))
    assert a["swing"] < 0.02
    assert a["q_term"] < 0.05  # no pitch rate pushing psi up (yawing at a roll angle itself shows in q, < 0)
