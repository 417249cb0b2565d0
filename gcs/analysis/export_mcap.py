"""`asmc-gcs export RUN --mcap`: a run directory as one MCAP file for Foxglove (or any MCAP reader).

What goes in, all on the vehicle's clock (``t_s`` of the logs, the tlog's ``time_boot_ms``) anchored at the run's
wall start (the tlog's first record), so the file's dates are the flight's:

| topic | schema | from |
|---|---|---|
| ``/tf`` | foxglove.FrameTransform ``world`` -> ``ned`` (static) and ``ned`` -> ``base_link`` | sim.bin (truth) |
| ``/truth/pose`` | foxglove.PoseInFrame in ``ned`` (body FRD to NED, as the simulator integrates it) | sim.bin |
| ``/truth`` | JSON: altitude (up), vertical speed, roll/pitch/yaw, body rates, rotor speeds, on_ground | sim.bin |
| ``/reference``, ``/estimate`` | JSON: the four channels' reference; the estimator's state | onboard.bin |
| ``/commands`` | JSON: u (before saturation), usat (after), Delta u per channel; rotor commands | onboard.bin |
| ``/gains`` | JSON: the adaptive gain Pi, the sliding variable s, delta1, delta2 per channel | onboard.bin |
| ``/state`` | JSON: the flight state (number and name) | onboard.bin |
| ``/events`` | foxglove.Log: every STATUSTEXT, with its MAVLink severity as the level | flight.tlog |

``world`` is Foxglove's z-up frame; ``ned`` is rotated into it (x north -> y, z down -> -z) so the 3D panel shows
the vehicle upright. Scalar series are JSON with a JSON schema, so the Plot panel lists every field.
Written with foxglove-sdk's own MCAP writer (zstd chunks).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from asmc_link.common.binlog import read_binlog
from asmc_link.common.geometry import euler_from_quat_array
from asmc_link.common.protocol import FlightState

CHANNELS = ("z", "phi", "theta", "psi")
_SQRT_HALF = math.sqrt(0.5)


def _schema(title: str, fields: list[str], extra: dict | None = None) -> dict:
    """A JSON schema of numbers (``extra``: other properties), for Foxglove's Plot and Raw Message panels."""
    props: dict[str, Any] = {f: {"type": "number"} for f in fields}
    props.update(extra or {})
    return {"title": title, "type": "object", "properties": props}


def _anchor_ns(run_dir: Path) -> int:
    """The run's wall start in ns: the tlog's first record (a lockstep tlog is anchored there too), else the
    config's modification time."""
    tlog = run_dir / "flight.tlog"
    try:
        with open(tlog, "rb") as f:
            head = f.read(8)
        if len(head) == 8:
            return int.from_bytes(head, "big") * 1000
    except OSError:
        pass
    cfg = run_dir / "config.yaml"
    return int((cfg.stat().st_mtime if cfg.exists() else time.time()) * 1e9)


def statustexts(tlog: Path) -> list[tuple[float, int, str]]:
    """(vehicle time s, severity, text) of every STATUSTEXT of a tlog; the time is the latest ``time_boot_ms``
    before it (STATUSTEXT carries none), so it lines up with the binary logs in lockstep and in real time."""
    from pymavlink import mavutil

    out: list[tuple[float, int, str]] = []
    if not tlog.exists():
        return out
    mlog = mavutil.mavlink_connection(str(tlog), dialect="common")
    t_s = 0.0
    while True:
        m = mlog.recv_match(type=["ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "STATUSTEXT"])
        if m is None:
            break
        if m.get_type() == "STATUSTEXT":
            out.append((t_s, int(m.severity), str(m.text)))
        else:
            t_s = max(t_s, m.time_boot_ms / 1000.0)
    mlog.close()
    return out


# MAV_SEVERITY (0 emergency .. 7 debug) -> foxglove LogLevel
def _level(severity: int):
    from foxglove.messages import LogLevel

    if severity <= 2:
        return LogLevel.Fatal
    if severity == 3:
        return LogLevel.Error
    if severity == 4:
        return LogLevel.Warning
    if severity <= 6:
        return LogLevel.Info
    return LogLevel.Debug


def export_mcap(run_dir: str | Path, out: str | Path | None = None, overwrite: bool = True) -> dict:
    """Write ``run_dir`` as MCAP (default ``run_dir/flight.mcap``); ``{path, messages: {topic: n}, seconds}``."""
    import foxglove
    from foxglove.channels import FrameTransformChannel, LogChannel, PoseInFrameChannel
    from foxglove.messages import FrameTransform, Log, Pose, PoseInFrame, Quaternion, Timestamp, Vector3

    t0 = time.perf_counter()
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "flight.mcap"
    ob = read_binlog(run_dir / "onboard.bin")
    tr = read_binlog(run_dir / "sim.bin")
    anchor = _anchor_ns(run_dir)
    counts: dict[str, int] = {}

    def ns(t_s: float) -> int:
        return anchor + int(round(t_s * 1e9))

    def stamp(t_s: float) -> Timestamp:
        n = ns(t_s)
        return Timestamp(sec=n // 1_000_000_000, nsec=n % 1_000_000_000)

    ctx = foxglove.Context()
    writer = foxglove.open_mcap(out, allow_overwrite=overwrite, context=ctx)
    try:
        tf = FrameTransformChannel("/tf", context=ctx)
        pose = PoseInFrameChannel("/truth/pose", context=ctx)
        events = LogChannel("/events", context=ctx)
        truth_fields = ["z_m", "vz_m_s", "x_m", "y_m", "phi_rad", "theta_rad", "psi_rad", "p_rad_s", "q_rad_s",
                        "r_rad_s", "w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s", "on_ground"]
        ref_fields = [f"ref_{c}_{'m' if c == 'z' else 'rad'}" for c in CHANNELS]
        est_fields = [n for n in ob if n.startswith("est_")]
        cmd_fields = [n for n in ob if n.startswith(("u_", "usat_", "du_"))] + [n for n in ob if n.startswith("w")]
        gain_fields = [n for n in ob if n.startswith(("gain_", "s_", "delta1_", "delta2_"))]
        json_channels = {
            "/truth": (truth_fields, "asmc.Truth"), "/reference": (ref_fields, "asmc.Reference"),
            "/estimate": (est_fields, "asmc.Estimate"), "/commands": (cmd_fields, "asmc.Commands"),
            "/gains": (gain_fields, "asmc.Gains")}
        chans = {topic: foxglove.Channel(topic, schema=_schema(title, fields), context=ctx)
                 for topic, (fields, title) in json_channels.items()}
        state_ch = foxglove.Channel("/state", schema=_schema("asmc.FlightState", ["state"],
                                                             {"name": {"type": "string"}}), context=ctx)

        t_tr = tr["t_s"]
        t_first = float(min(t_tr[0] if len(t_tr) else 0.0, ob["t_s"][0] if len(ob["t_s"]) else 0.0))
        # the static frame: world (z up, Foxglove's convention) <- ned
        tf.log(FrameTransform(timestamp=stamp(t_first), parent_frame_id="world", child_frame_id="ned",
                              translation=Vector3(x=0.0, y=0.0, z=0.0),
                              rotation=Quaternion(x=_SQRT_HALF, y=_SQRT_HALF, z=0.0, w=0.0)), log_time=ns(t_first))
        counts["/tf"] = 1
        roll, pitch, yaw = euler_from_quat_array(tr["qw"], tr["qx"], tr["qy"], tr["qz"])
        truth = {"z_m": -tr["z_ned_m"], "vz_m_s": -tr["vz_ned_m_s"], "x_m": tr["x_m"], "y_m": tr["y_m"],
                 "phi_rad": roll, "theta_rad": pitch, "psi_rad": yaw,
                 **{k: tr[k] for k in truth_fields if k in tr}}
        cols = np.column_stack([truth[k] for k in truth_fields]).tolist() if len(t_tr) else []
        for i, t in enumerate(t_tr.tolist()):
            n = ns(t)
            ts = stamp(t)
            pos = Vector3(x=float(tr["x_m"][i]), y=float(tr["y_m"][i]), z=float(tr["z_ned_m"][i]))
            q = Quaternion(x=float(tr["qx"][i]), y=float(tr["qy"][i]), z=float(tr["qz"][i]), w=float(tr["qw"][i]))
            tf.log(FrameTransform(timestamp=ts, parent_frame_id="ned", child_frame_id="base_link", translation=pos,
                                  rotation=q), log_time=n)
            pose.log(PoseInFrame(timestamp=ts, frame_id="ned", pose=Pose(position=pos, orientation=q)), log_time=n)
            chans["/truth"].log(dict(zip(truth_fields, cols[i], strict=True)), log_time=n)
        counts["/tf"] += len(t_tr)
        counts["/truth/pose"] = counts["/truth"] = len(t_tr)

        t_ob = ob["t_s"].tolist()
        for topic, (fields, _) in json_channels.items():
            if topic == "/truth":
                continue
            rows = np.column_stack([ob[f] for f in fields]).tolist() if fields and t_ob else []
            for t, row in zip(t_ob, rows, strict=False):
                chans[topic].log(dict(zip(fields, row, strict=True)), log_time=ns(t))
            counts[topic] = len(rows)
        names = {int(s): s.name.lower() for s in FlightState}
        last_state = None
        counts["/state"] = 0
        for t, s in zip(t_ob, ob["state"].tolist(), strict=True):
            if s != last_state:  # a change, not 200 Hz of the same number
                state_ch.log({"state": s, "name": names.get(int(s), str(int(s)))}, log_time=ns(t))
                counts["/state"] += 1
                last_state = s
        texts = statustexts(run_dir / "flight.tlog")
        for t, sev, text in texts:
            events.log(Log(timestamp=stamp(t), level=_level(sev), message=text, name="vehicle", file="", line=0),
                       log_time=ns(t))
        counts["/events"] = len(texts)
        writer.write_metadata("asmc-link", _metadata(run_dir))
    finally:
        writer.close()
    return {"path": str(out), "messages": counts, "seconds": round(time.perf_counter() - t0, 3),
            "bytes": out.stat().st_size}


def _metadata(run_dir: Path) -> dict[str, str]:
    """The run's identity (from metrics.json when there is one) as MCAP metadata."""
    meta = {"run_dir": str(run_dir.resolve())}
    try:
        m = json.loads((run_dir / "metrics.json").read_text())
        meta.update({k: str(m[k]) for k in ("scenario", "controller", "vehicle_profile", "seed") if k in m})
    except (OSError, ValueError):
        pass
    return meta
