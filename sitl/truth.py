"""The simulator's ground truth on the Zenoh bus (`asmc/<vehicle>/sim/truth`; SITL only; docs/architecture.md,
section 5).

Published from the simulation loop at `run.truth_rate_hz` of vehicle time when the simulator is started with
`--bus`; the bridge never sees it (it is not MAVLink), so tests and the watch can compare estimate and truth.
"""

from __future__ import annotations

import math
import time

from asmc_link.common import bus


class TruthPublisher:
    def __init__(self, zenoh_cfg: dict, vehicle: str):
        self.session = bus.open_session(zenoh_cfg)
        self.pub = self.session.declare_publisher(bus.truth_key(vehicle), encoding=bus.JSON)
        self.published = 0

    def publish(self, time_usec: int, state: list[float], on_ground: bool, link: dict | None = None) -> None:
        """One sample; ``link``: the simulator's HIL counters so far (steps sent, missed answers, late steps),
        so a fleet benchmark can count deadlines over a window of its choice."""
        qw, qx, qy, qz = state[6:10]
        roll = math.atan2(2 * (qw * qx + qy * qz), 1 - 2 * (qx * qx + qy * qy))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (qw * qy - qz * qx))))
        yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        self.pub.put(bus.encode({
            "time_usec": time_usec, "pub_wall_s": time.time(),
            "north_m": state[0], "east_m": state[1], "altitude_m": -state[2],
            "vn_m_s": state[3], "ve_m_s": state[4], "vz_m_s": -state[5],
            "q_wxyz": [qw, qx, qy, qz], "roll_rad": roll, "pitch_rad": pitch, "yaw_rad": yaw,
            "p_rad_s": state[10], "q_rad_s": state[11], "r_rad_s": state[12],
            "motors_rad_s": state[13:17], "on_ground": on_ground, "link": link,
        }))
        self.published += 1

    def close(self) -> None:
        try:
            self.pub.undeclare()
            self.session.close()
        except Exception:  # closing a session that lost its peers must not hide the simulator's exit status
            pass
