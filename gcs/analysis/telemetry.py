"""After a flight: join the controller's onboard log and the simulator's ground truth into telemetry.csv and
compute metrics.json (definitions in gcs/analysis/metrics.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from asmc_link.common.binlog import read_binlog
from asmc_link.common.geometry import euler_from_quat_array, wrap_pi_array
from asmc_link.common.protocol import FlightState
from gcs.analysis.metrics import compute_metrics

CHANNELS = ("z", "phi", "theta", "psi")


def join_logs(onboard_path: str | Path, truth_path: str | Path) -> dict[str, np.ndarray]:
    """Rows where both logs have the same step time (the onboard row and the state its sensors saw)."""
    ob = read_binlog(onboard_path)
    tr = read_binlog(truth_path)
    k_ob = np.round(ob["t_s"] * 1e6).astype(np.int64)
    k_tr = np.round(tr["t_s"] * 1e6).astype(np.int64)
    common, i_ob, i_tr = np.intersect1d(k_ob, k_tr, assume_unique=False, return_indices=True)
    roll, pitch, yaw = euler_from_quat_array(tr["qw"], tr["qx"], tr["qy"], tr["qz"])
    out: dict[str, np.ndarray] = {"t_s": common * 1e-6, "state": ob["state"][i_ob]}
    for c in CHANNELS:
        unit = "m" if c == "z" else "rad"
        out[f"ref_{c}_{unit}"] = ob[f"ref_{c}_{unit}"][i_ob]
    out["true_z_m"] = -tr["z_ned_m"][i_tr]
    out["true_phi_rad"], out["true_theta_rad"], out["true_psi_rad"] = roll[i_tr], pitch[i_tr], yaw[i_tr]
    out["true_vz_m_s"] = -tr["vz_ned_m_s"][i_tr]
    for name in ("x_m", "y_m", "p_rad_s", "q_rad_s", "r_rad_s", "on_ground"):
        out[f"true_{name}"] = tr[name][i_tr]
    for name in ob:
        if name.startswith(("est_", "u_", "usat_", "du_", "delta1_", "delta2_", "s_", "gain_", "w")):
            out[name] = ob[name][i_ob]
    return out


def write_csv(tel: dict[str, np.ndarray], path: str | Path) -> None:
    names = list(tel)
    arr = np.column_stack([tel[n] for n in names])
    np.savetxt(path, arr, delimiter=",", header=",".join(names), comments="", fmt="%.9g")


def flight_metrics(tel: dict[str, np.ndarray], dt_s: float, change_times=None) -> dict:
    """Metrics over the scenario (rows in MISSION state), on ground truth against the reference."""
    mask = tel["state"] == float(FlightState.MISSION)
    if not mask.any():
        mask = np.ones_like(tel["t_s"], dtype=bool)
    ref = {c: tel[f"ref_{c}_{'m' if c == 'z' else 'rad'}"][mask] for c in CHANNELS}
    meas = {c: tel[f"true_{c}_{'m' if c == 'z' else 'rad'}"][mask] for c in CHANNELS}
    u = {c: tel[f"usat_{c}"][mask] for c in CHANNELS}
    t = tel["t_s"][mask]
    if change_times is not None:  # scenario times are relative to the mission start
        change_times = {c: [t[0] + ct for ct in times] for c, times in change_times.items()}
    m = compute_metrics(t, ref, meas, u, dt_s, change_times=change_times)
    est_err = {
        "attitude_rms_rad": float(np.sqrt(np.mean(sum(
            wrap_pi_array(tel[f"est_{c}_rad"][mask] - tel[f"true_{c}_rad"][mask]) ** 2 for c in ("phi", "theta", "psi"))
            / 3.0))),
        "altitude_rms_m": float(np.sqrt(np.mean((tel["est_z_m"][mask] - tel["true_z_m"][mask]) ** 2))),
    }
    return {"tracking": m, "estimation": est_err, "samples": int(mask.sum())}


def write_metrics(metrics: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(metrics, indent=2, sort_keys=True) + "\n")
