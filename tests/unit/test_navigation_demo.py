"""Navigation core (issue #10), the real test: the real plant (free-flight aerodynamics on) and the real
onboard estimator + ASMC inner loop, with the position KF and outer loop of this issue on top, in one process
(no sockets; `gcs.session.inprocess.to_step`). The outer loop is put into the autopilot by a test subclass
that replaces the mission's reference schedule (the flight-mode integration is a later step of the issue)."""

from __future__ import annotations

import math

from asmc_link.common.config import load_config
from asmc_link.common.geometry import quat_from_euler
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.control.position import PositionController, PositionGains, PositionSetpoint
from asmc_link.onboard.estimation.position import (
    PositionEstimator,
    accel_from_specific_force,
    flow_to_world,
)
from gcs.session.inprocess import to_step
from sitl.sim import Simulator

AERO = ["aero.drag_body_x_n_s2_m2=1.05e-2", "aero.drag_body_y_n_s2_m2=1.05e-2",
        "aero.drag_body_z_n_s2_m2=2.1e-2", "aero.rotor_drag_xy_kg_rad=1.45e-6", "aero.rotor_drag_z_kg_rad=1.07e-6"]
MIN_FLOW_ALT_M = 0.15


class NavAutopilot(Autopilot):
    """The autopilot with the outer loop flying the mission: position setpoint (north, east) from `target`,
    altitude and yaw from the scenario's schedule."""

    def __init__(self, cfg, target=(0.0, 0.0)):
        super().__init__(cfg)
        self.pos = PositionEstimator.from_config(cfg)
        self.pos_ctl = PositionController(PositionGains.from_config(cfg), self.nominal.g_m_s2)
        self.target = target
        self.mocap = None  # the harness puts this step's mocap sample here
        self._step = None

    def tick(self, step):
        self._step = step
        return super().tick(step)

    def _reference(self):
        ref = super()._reference()
        est = self.est
        q = quat_from_euler(est.phi_rad, est.theta_rad, est.psi_rad)
        pos = self.pos
        pos.t_s = self.t_s - self.dt_s  # one clock with the autopilot (predict adds dt)
        pos.predict(*accel_from_specific_force(q, *self._step.accel))
        m = self.mocap
        if m is not None:
            pos.update_mocap(m.position_ned_m[0], m.position_ned_m[1], m.t_capture_s)
        f = self._step.flow
        if f is not None and f[2] > 0 and est.z_m > MIN_FLOW_ALT_M:
            pos.update_flow(*flow_to_world(q, f[0], f[1], -est.vz_m_s))
        sp = PositionSetpoint(self.target[0], self.target[1], ref.z[0], ref.psi[0])
        return self.pos_ctl.step(pos.pn, pos.pe, pos.vn, pos.ve, est.psi_rad, sp, self.dt_s)


def fly(overrides, seconds, target=(0.0, 0.0)):
    cfg = load_config("hover-short", overrides=[*AERO, *overrides, f"scenario.duration_s={seconds}"])
    sim = Simulator(cfg)
    ap = NavAutopilot(cfg, target)
    pending = [((0.0,) * 4, False)]  # run.actuator_delay_steps = 1
    rows = []
    for _ in range(int(round(seconds * sim.rate_hz))):
        step = to_step(sim.sample())
        ap.mocap = sim.mocap_sample
        motors = ap.tick(step)
        pending.append((motors, ap.armed))
        sim.step(*pending.pop(0))
        s = sim.plant.state
        rows.append((sim.t_s, s[0], s[1], -s[2], ap.pos.estimate()))
    return rows


def test_holds_position_within_a_few_cm_with_mocap_in_calm_air():
    rows = fly(["sensors.mocap.enabled=true"], 20.0)
    hold = [r for r in rows if r[0] > 4.0]
    err = [math.hypot(n, e) for _, n, e, _, _ in hold]
    rms = math.sqrt(sum(x * x for x in err) / len(err))
    print(f"mocap hold: rms {rms * 100:.2f} cm, max {max(err) * 100:.2f} cm")
    assert max(err) < 0.05 and rms < 0.03
    assert all(r[4].position_ok for r in hold)
    assert all(abs(h - 0.5) < 0.05 for _, _, _, h, _ in hold)


def test_goes_to_a_point_one_metre_away_with_mocap():
    rows = fly(["sensors.mocap.enabled=true"], 14.0, target=(1.0, -0.5))
    n, e = rows[-1][1], rows[-1][2]
    assert math.hypot(n - 1.0, e + 0.5) < 0.05
    assert max(r[1] for r in rows) < 1.15  # bounded overshoot


def test_drift_on_flow_alone():
    rows = fly([], 30.0)
    hold = [r for r in rows if r[0] > 4.0]
    assert all(r[4].relative and not r[4].position_ok for r in hold)
    drift = [math.hypot(n, e) for _, n, e, _, _ in hold]
    est_err = [math.hypot(n - r.north_m, e - r.east_m) for _, n, e, _, r in hold]
    print(f"flow-only: true drift from the start point {drift[-1] * 100:.1f} cm after 30 s (max "
          f"{max(drift) * 100:.1f} cm); estimate error {est_err[-1] * 100:.1f} cm")
    assert max(drift) < 0.5


def test_holds_position_in_a_breeze_with_mocap():
    rows = fly(["sensors.mocap.enabled=true", "disturbance.wind.enabled=true",
                "disturbance.wind.steady_ned_m_s=[0.5, 0.0, 0.0]", "disturbance.wind.gust_std_m_s=[0.2, 0.2, 0.05]"],
               20.0)
    hold = [r for r in rows if r[0] > 4.0]
    err = [math.hypot(n, e) for _, n, e, _, _ in hold]
    rms = math.sqrt(sum(x * x for x in err) / len(err))
    print(f"mocap hold in 0.5 m/s wind, 0.2 m/s gusts: rms {rms * 100:.2f} cm, max {max(err) * 100:.2f} cm")
    assert max(err) < 0.15
