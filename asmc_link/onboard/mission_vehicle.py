"""The vehicle's side of the mission protocol (`mavlink.mission.MissionVehicle`): the decisions the protocol asks
for, over the autopilot. An upload or clear is refused while an uploaded mission is flown; an item is refused when
its point is outside the geofence (altitude GF_ALT_MIN..GF_ALT_MAX, horizontal controller.position.max_distance_m
around home), with MAV_MISSION_INVALID_PARAM7 (altitude) or MAV_MISSION_INVALID_PARAM5_X (horizontal)."""

from __future__ import annotations

from asmc_link.common.mavio import mavlink as M
from asmc_link.common.mission_items import MissionItem, Problem
from asmc_link.common.protocol import FlightState
from asmc_link.onboard import navigator as nav
from asmc_link.onboard.autopilot import Autopilot


def home_of(cfg: dict) -> nav.Home:
    h = cfg["links"].get("home", {})
    return nav.Home(float(h.get("latitude_deg", 0.0)), float(h.get("longitude_deg", 0.0)),
                    float(h.get("altitude_amsl_m", 0.0)))


class MissionVehicle:
    """Implements mavlink.mission.MissionVehicle for one autopilot."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self.home = home_of(ap.cfg)
        self.complete = False  # the last item was reached

    def flying_mission(self) -> bool:
        return self.ap.state == FlightState.MISSION and self.ap.nav is not None

    def mission_upload_problem(self) -> str | None:
        return "an uploaded mission is being flown" if self.flying_mission() else None

    def mission_item_problem(self, item: MissionItem) -> Problem | None:
        s = self.ap.settings
        return nav.fence_problem(nav.nav_item(item, self.home), s.min_altitude_m, s.max_altitude_m,
                                 self.ap.position_gains.max_distance_m)

    def mission_loaded(self, items: tuple[MissionItem, ...]) -> None:
        ap = self.ap
        ap.mission_items = tuple(nav.nav_item(i, self.home) for i in items)
        ap.mission_first = 0
        self.complete = False

    def mission_set_current(self, seq: int) -> str | None:
        ap = self.ap
        if self.flying_mission():
            assert ap.nav is not None
            n, e, a = ap.nav.start
            est = ap.est
            pos = ap.estimator.position_ned
            ap.nav = nav.start(seq, (pos[0], pos[1], est.z_m if est is not None else a), ap.nav.yaw_rad, ap.t_s,
                               ap.nav_cfg)
        ap.mission_first = seq
        return None

    def mission_progress(self) -> tuple[int, int]:
        ap = self.ap
        if not ap.mission_items:
            return 0, M.MISSION_STATE_NO_MISSION
        if self.flying_mission():
            assert ap.nav is not None
            return min(ap.nav.current, len(ap.mission_items) - 1), M.MISSION_STATE_ACTIVE
        if self.complete:
            return len(ap.mission_items) - 1, M.MISSION_STATE_COMPLETE
        return ap.mission_first, M.MISSION_STATE_NOT_STARTED

    def mission_take_reached(self) -> list[int]:
        ap = self.ap
        out = ap.mission_reached
        if not out:
            return out
        ap.mission_reached = []
        if ap.mission_items and out[-1] == ap.mission_items[-1].seq:
            self.complete = True
        return out
