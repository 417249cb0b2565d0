"""The whole `asmc-gcs fly` against RotorPy's simulation of the same vehicle, per simulated second. Prints JSON.
Run: python bench/bench_rotorpy.py [--repeats 3] [--scenario paper-study] [--vehicle mambo]

Ours: the whole command as a user runs it (a subprocess: start-up, the lockstep flight of two processes over UDP,
joining the logs, metrics), wall time. RotorPy (spencerfolk/rotorpy 3.0.0, the optional `bench` extra:
``pip install -e '.[bench]'``): `rotorpy.simulate.simulate` of its `Multirotor` with the same vehicle (our
profile's mass, inertia, lever arm, kt, kd, motor time constant and speed limits mapped to its quad params) flown
by its own SE3 controller at our control rate along a reference of the same shape (the scenario's altitude and
yaw steps, held in place horizontally), for the same simulated time; only the simulate call is timed (no
imports, no set-up: the comparison is conservative for us). Both alternate in the same rounds (medians), so
machine noise hits both alike; the CPU times (ours: the command and its two children, all three processes) are
printed too, the steadier figure on a shared machine. Issue 15's target: ours >= 10x faster per simulated second.

Frames: our body frame is FRD over NED, RotorPy's FLU over ENU-like z up; the rotor layout of eq. (4)
(`asmc_link.common.vehicle`: rotors 1, 2 on the left, 2, 3 in front, 1 and 3 turning so that their drag torque
is +z FRD) becomes r1 = (-a, a), r2 = (a, a), r3 = (a, -a), r4 = (-a, -a) and directions (-1, 1, -1, 1) in FLU.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from asmc_link.common.config import load_config  # noqa: E402


def rotorpy_params(profile: dict[str, Any]) -> dict[str, Any]:
    """Our vehicle profile (defaults.yaml vehicle.profiles.*) as RotorPy's quad_params (crazyflie_params.py's
    keys). The yaw coefficient k_m is kd times the yaw lever (eq. (4)'s b_psi); no drag beyond ours (zeros:
    RotorPy's aero model is then a no-op but still evaluated)."""
    import numpy as np

    a = profile["arm_m"]
    return {
        "mass": profile["mass_kg"], "Ixx": profile["ixx_kg_m2"], "Iyy": profile["iyy_kg_m2"],
        "Izz": profile["izz_kg_m2"], "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0,
        "num_rotors": 4,
        "rotor_pos": {"r1": np.array([-a, a, 0.0]), "r2": np.array([a, a, 0.0]),
                      "r3": np.array([a, -a, 0.0]), "r4": np.array([-a, -a, 0.0])},
        "rotor_directions": np.array([-1, 1, -1, 1]),
        "rI": np.zeros(3),
        "c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0,
        "k_eta": profile["kt_n_s2"], "k_m": profile["kd_n_m_s2"] * profile["yaw_arm_m"],
        "k_d": 0.0, "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0,
        "tau_m": profile["motor_tau_s"],
        "rotor_speed_min": profile["w_min_rad_s"], "rotor_speed_max": profile["w_max_rad_s"],
        "motor_noise_std": 0.0,
        "k_w": 1, "k_v": 10, "kp_att": 310.0, "kd_att": 57.0,
    }


class StepsTrajectory:
    """RotorPy trajectory (traj_template.py's `update(t) -> flat outputs`): piecewise-constant altitude and yaw
    from the scenario's references, x = y = 0 (our study's attitude steps have no position counterpart)."""

    def __init__(self, z_steps: list[list[float]], psi_steps: list[list[float]]) -> None:
        self._z = sorted((float(t), float(v)) for t, v in z_steps)
        self._psi = sorted((float(t), float(v)) for t, v in psi_steps)

    @staticmethod
    def _at(steps: list[tuple[float, float]], t: float) -> float:
        value = steps[0][1]
        for ts, v in steps:
            if t >= ts:
                value = v
        return value

    def update(self, t: float) -> dict[str, Any]:
        import numpy as np

        zero = np.zeros(3)
        return {"x": np.array([0.0, 0.0, self._at(self._z, t)]), "x_dot": zero, "x_ddot": zero,
                "x_dddot": zero, "x_ddddot": zero, "yaw": -self._at(self._psi, t), "yaw_dot": 0.0,
                "yaw_ddot": 0.0}


def rotorpy_flight(cfg: dict[str, Any], sim_s: float) -> tuple[float, float, dict[str, Any]]:
    """Wall and CPU seconds of RotorPy's `simulate` over ``sim_s`` at our control rate, and what it flew."""
    import numpy as np
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.estimators.nullestimator import NullEstimator
    from rotorpy.sensors.external_mocap import MotionCapture
    from rotorpy.sensors.imu import Imu
    from rotorpy.simulate import simulate
    from rotorpy.vehicles.multirotor import Multirotor
    from rotorpy.wind.default_winds import NoWind
    from rotorpy.world import World

    profile = cfg["vehicle"]["profiles"][cfg["vehicle"]["profile"]]
    rate_hz = float(cfg["run"]["control_rate_hz"])
    w_hover = math.sqrt(profile["mass_kg"] * profile["g_m_s2"] / (4.0 * profile["kt_n_s2"]))
    params = rotorpy_params(profile)
    refs = cfg["scenario"]["references"]
    traj = StepsTrajectory(refs["z"], refs["psi"])
    z0 = float(cfg["scenario"]["initial"]["altitude_m"])
    state0 = {"x": np.array([0.0, 0.0, z0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
              "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, w_hover)}
    vehicle = Multirotor(params, initial_state=state0)
    controller = SE3Control(params)
    world = World.empty((-50.0, 50.0, -50.0, 50.0, -50.0, 50.0))
    imu = Imu(p_BS=np.zeros(3), R_BS=np.eye(3), sampling_rate=rate_hz)
    mocap = MotionCapture(sampling_rate=rate_hz, with_artifacts=False)
    t0 = time.perf_counter()
    c0 = time.process_time()
    out = simulate(world, state0, vehicle, controller, traj, NoWind(), imu, mocap, NullEstimator(), sim_s,
                   1.0 / rate_hz, 0.25, False, terminate=False)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    t, state, exit_status = out[0], out[1], out[8]
    z_ref = np.array([traj.update(ti)["x"][2] for ti in t])
    z_err = float(np.sqrt(np.mean((np.asarray(state["x"])[:, 2] - z_ref) ** 2)))
    return wall, cpu, {"sim_s": float(t[-1]), "steps": len(t), "exit": str(exit_status.value), "z_rmse_m": z_err}


def our_flight(args: argparse.Namespace, tmp: Path) -> tuple[float, float, dict[str, Any]]:
    """Wall and CPU seconds of the whole `asmc-gcs fly` (a subprocess, as a user runs it; the CPU time of it and
    of its controller and simulator, user + system)."""
    cmd = [sys.executable, "-m", "gcs", "fly", "--scenario", args.scenario, "--vehicle", args.vehicle,
           "--output-dir", str(tmp), "--json", *[f"--set={s}" for s in args.overrides]]
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if proc.returncode != 0:
        raise SystemExit(f"asmc-gcs fly failed (exit {proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
    result = json.loads(proc.stdout)
    return wall, cpu, {"complete": result["complete"], "tlog_frames": result["tlog_frames"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="rounds (medians; at least 3 for a result)")
    ap.add_argument("--scenario", default="paper-study")
    ap.add_argument("--vehicle", default="mambo", help="the vehicle profile both simulate")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="key.path=value for our fly")
    args = ap.parse_args()
    if args.repeats < 1:
        print(f"--repeats: expected >= 1, got {args.repeats}", file=sys.stderr)
        return 2
    try:
        import rotorpy  # noqa: F401
    except ImportError as exc:
        print(f"skipped: rotorpy is not importable ({exc}); install the bench extra: pip install -e '.[bench]'")
        return 0
    cfg = load_config(args.scenario, overrides=[f"vehicle.profile={args.vehicle}", *args.overrides])
    sim_s = float(cfg["run"]["duration_s"] or cfg["scenario"]["duration_s"])
    ours, theirs, ours_cpu, theirs_cpu = [], [], [], []
    ours_info: dict[str, Any] = {}
    theirs_info: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.repeats):
            wall, cpu, ours_info = our_flight(args, Path(d) / f"ours{i}")
            ours.append(wall)
            ours_cpu.append(cpu)
            wall, cpu, theirs_info = rotorpy_flight(cfg, sim_s)
            theirs.append(wall)
            theirs_cpu.append(cpu)
    ours_med, theirs_med = statistics.median(ours), statistics.median(theirs)
    print(json.dumps({
        "scenario": args.scenario, "vehicle": args.vehicle, "sim_s": sim_s, "repeats": args.repeats,
        "ours": {"what": "the whole asmc-gcs fly (subprocess)", "wall_s": ours, "median_wall_s": ours_med,
                 "wall_per_sim_s": ours_med / sim_s, "real_time_factor": sim_s / ours_med,
                 "cpu_s": ours_cpu, **ours_info},
        "rotorpy": {"what": "rotorpy.simulate.simulate only, SE3Control", "version": _version("rotorpy"),
                    "wall_s": theirs, "median_wall_s": theirs_med, "wall_per_sim_s": theirs_med / sim_s,
                    "real_time_factor": sim_s / theirs_med, "cpu_s": theirs_cpu, **theirs_info},
        "ratio_per_sim_s": theirs_med / ours_med,
        "cpu_ratio": statistics.median(theirs_cpu) / statistics.median(ours_cpu),
        "target": ">= 10 (ours faster per simulated second)",
    }, indent=2))
    return 0


def _version(dist: str) -> str:
    from importlib.metadata import version

    return version(dist)


if __name__ == "__main__":
    raise SystemExit(main())
