"""The vehicle's answer to commands and setpoints (PX4's commander): allowed or denied, with the MAV_RESULT and the
reason, and on acceptance the act. The GCS link decodes and answers; every decision is made here. A denial
changes nothing."""

from __future__ import annotations

import math
from typing import NamedTuple

from asmc_link.common.mavio import mavlink as M
from asmc_link.common.protocol import (
    MODES,
    FlightMode,
    FlightState,
    mode_name,
    mode_of_main_sub,
    mode_of_standard,
)
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.events import info
from asmc_link.onboard.failsafe import fence_problem, finite, setpoint_problem

ACCEPTED = M.MAV_RESULT_ACCEPTED
DENIED = M.MAV_RESULT_DENIED
TEMPORARILY_REJECTED = M.MAV_RESULT_TEMPORARILY_REJECTED


class Decision(NamedTuple):
    """MAV_RESULT and, unless accepted, the reason (STATUSTEXT)."""

    result: int
    reason: str | None = None


OK = Decision(ACCEPTED)
MODE_LIST = ", ".join(f"{i.name} {i.main}/{i.sub}" for i in MODES.values())
STANDARD_LIST = ", ".join(f"{i.name} {i.standard}" for i in MODES.values() if i.standard)


class Commander:
    """Arm, disarm, take off, land, mission, mode and setpoints of one autopilot."""

    def __init__(self, autopilot: Autopilot) -> None:
        self.ap = autopilot
        self.settings = autopilot.settings
        refs = autopilot.cfg["scenario"]["references"]["z"]
        self.mission_zmax_m = max((v for _, v in refs), default=0.0)

    def arm(self) -> Decision:
        ap = self.ap
        if ap.armed:
            return OK
        reason = ap.deny_arm()
        if reason is not None:
            return Decision(TEMPORARILY_REJECTED if ap.est is None else DENIED, reason)
        ap.arm()
        return OK

    def disarm(self, force: bool) -> Decision:
        ap = self.ap
        if not ap.armed:
            return OK
        reason = ap.deny_disarm(force)
        if reason is not None:
            return Decision(DENIED, reason)
        flying = ap.state not in (FlightState.DISARMED, FlightState.ARMED)
        ap.disarm()
        if flying:
            ap.events.append(info("Disarmed in flight (forced)"))
        return OK

    def takeoff(self, altitude_m: float) -> Decision:
        """To altitude_m above home; NaN: TKO_ALT."""
        if isinstance(altitude_m, float) and math.isnan(altitude_m):
            altitude_m = self.settings.takeoff_altitude_m
        reason = self.ap.deny_takeoff() or fence_problem(self.settings, altitude_m)
        if reason is not None:
            return Decision(TEMPORARILY_REJECTED if reason == "no sensor data yet" else DENIED, reason)
        self.ap.takeoff(float(altitude_m))
        return OK

    def land(self) -> Decision:
        ap = self.ap
        if ap.state in (FlightState.LANDING, FlightState.FAILSAFE):
            return OK
        reason = ap.deny_land()
        if reason is not None:
            return Decision(DENIED, reason)
        ap.land()
        return OK

    def rtl(self) -> Decision:
        """Return to launch (MAV_CMD_NAV_RETURN_TO_LAUNCH, mode rtl): in flight, with an absolute position (PX4
        refuses RTL without a global position)."""
        ap = self.ap
        if ap.mode == FlightMode.RTL and ap.state in (FlightState.FLYING, FlightState.LANDING):
            return OK
        reason = ap.deny_hold()
        if reason is None and not ap.position_ok:
            reason = "no absolute position (motion capture)"
        if reason is not None:
            return Decision(DENIED, f"rtl: {reason}")
        ap.rtl()
        return OK

    def mission_start(self) -> Decision:
        s = self.settings
        reason = self.ap.deny_mission_start()
        # ---- uploaded mission (navigator.py): needs an absolute position; its items are fenced at upload and ----
        # ---- again here (deny_mission_start: the fence may have changed) ----
        if self.ap.mission_items:
            if reason is None and not self.ap.position_ok:
                reason = "uploaded mission needs an absolute position (motion capture)"
            if reason is not None:
                return Decision(DENIED, reason)
            self.ap.mission_start()
            return OK
        # ---- end uploaded mission ----
        if reason is None and self.mission_zmax_m > s.max_altitude_m:
            reason = f"scenario reaches {self.mission_zmax_m:g} m > geofence {s.max_altitude_m:g} m"
        if reason is not None:
            return Decision(DENIED, reason)
        self.ap.mission_start()
        return OK

    def set_mode(self, base: float, main: float, sub: float) -> Decision:
        """MAV_CMD_DO_SET_MODE as MAVSDK and QGroundControl send it to a PX4-like vehicle: param1 with
        MAV_MODE_FLAG_CUSTOM_MODE_ENABLED (other flags ignored), param2 the PX4 main mode, param3 the sub mode
        (AUTO only; NaN: 0)."""
        if not finite(base) or not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Decision(DENIED, "only custom modes (param1 bit 0)")
        if isinstance(sub, float) and math.isnan(sub):
            sub = 0.0
        if not finite(main, sub) or main != int(main) or sub != int(sub):
            return Decision(DENIED, f"mode {main:g}/{sub:g} not an integer main/sub mode")
        mode = mode_of_main_sub(int(main), int(sub))
        if mode is None:
            return Decision(DENIED, f"unknown mode {int(main)}/{int(sub)}; expected one of {MODE_LIST}")
        return self.change_mode(mode)

    def set_standard_mode(self, standard: float) -> Decision:
        """MAV_CMD_DO_SET_STANDARD_MODE: param1 a MAV_STANDARD_MODE we fly (module protocol's table)."""
        if not finite(standard) or standard != int(standard):
            return Decision(DENIED, f"standard mode {standard:g} not an integer")
        mode = mode_of_standard(int(standard))
        if mode is None:
            return Decision(DENIED, f"standard mode {int(standard)} unsupported; expected one of {STANDARD_LIST}")
        return self.change_mode(mode)

    def change_mode(self, mode: FlightMode) -> Decision:
        """To `mode`, through that mode's checks (the command it stands for); a refusal changes nothing."""
        ap = self.ap
        st = ap.state
        if mode == ap.mode and mode not in (FlightMode.HOLD, FlightMode.ALTITUDE, FlightMode.POSITION):
            return OK  # (hold, altitude, position again: hold here, level, as selecting them does)
        name = mode_name(mode)
        on_ground = st in (FlightState.DISARMED, FlightState.ARMED)
        if mode == FlightMode.READY:
            if not on_ground:
                return Decision(DENIED, f"ready: in flight ({st.name.lower()}), land first")
            ap.select_mode(mode)
            return OK
        if mode == FlightMode.TAKEOFF:
            return self.takeoff(self.settings.takeoff_altitude_m)
        if mode == FlightMode.MISSION:
            return self.mission_start()
        if mode == FlightMode.LAND:
            return self.land()
        if mode == FlightMode.RTL:
            return self.rtl()
        if mode == FlightMode.OFFBOARD:
            # on the ground (armed) without a stream too: MAVSDK 3 switches a generic autopilot to offboard before
            # its takeoff (ArduPilot's GUIDED path); the mode waits OFFBOARD_STREAM_S for setpoints, then holds
            reason = None if st == FlightState.ARMED else ap.deny_hold()  # (PX4: offboard from the ground too)
            if reason is None and st != FlightState.ARMED and not ap.offboard_stream_ok():
                reason = "no setpoint stream (none in the last 0.5 s)"
            if reason is not None:
                return Decision(DENIED, f"offboard: {reason}")
            ap.offboard()
            return OK
        if mode == FlightMode.POSITION and not ap.local_position_ok:  # (PX4: flow's local position will do)
            return Decision(DENIED, "position: no valid position (motion capture or optical flow)")
        if mode in (FlightMode.HOLD, FlightMode.POSITION, FlightMode.ALTITUDE):
            if on_ground:
                ap.select_mode(mode)  # (PX4: selected on the ground, flown after the takeoff)
                return OK
            reason = ap.deny_hold()
            if reason is not None:
                return Decision(DENIED, f"{name}: {reason}")
            if mode == FlightMode.ALTITUDE:
                ap.altitude_mode()
            else:
                ap.hold(mode, level=True)
            return OK
        return Decision(DENIED, f"{name}: not available yet")

    # ---- setpoints ----------------------------------------------------------------------------------
    def base_setpoint(self) -> tuple[float, float, float, float]:
        """(altitude, roll, pitch, yaw) a partial setpoint completes: the mission's reference, else the setpoint."""
        ap = self.ap
        if ap.state == FlightState.MISSION:
            r = ap.ref
            return r.z[0], r.phi[0], r.theta[0], r.psi[0]
        if ap.state == FlightState.ARMED:  # on the ground: the ground (not the last flight's setpoint)
            return 0.0, 0.0, 0.0, ap.est.psi_rad if ap.est is not None else 0.0
        return ap.setpoint

    def _checked_alt(self, alt_m: float) -> float:
        """The altitude the fence checks: on the ground (armed) one below the fence floor is the ground, stored
        as it is (it keeps the vehicle down, as MAVSDK's first offboard setpoint at z = 0 does)."""
        floor = self.settings.min_altitude_m
        if self.ap.state == FlightState.ARMED and finite(alt_m) and alt_m < floor:
            return floor
        return alt_m

    def setpoint(self, alt_m: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
                 thrust: float | None = None) -> str | None:
        """Fly this setpoint: None if accepted (and set), else the reason (nothing changed). `thrust` (0..1 of
        the vehicle's maximum, SET_ATTITUDE_TARGET's): flown in offboard instead of the altitude loop."""
        ap = self.ap
        reason = ap.deny_setpoint()
        check_alt = self._checked_alt(alt_m)
        if thrust is not None and ap.mode == FlightMode.OFFBOARD and ap.state == FlightState.FLYING:
            alt_m = ap.ref.z[0]  # (the thrust flies, not an altitude: the one reached is kept for a hold)
            check_alt = min(max(alt_m, self.settings.min_altitude_m), self.settings.max_altitude_m)
        if reason is None:
            reason = setpoint_problem(self.settings, check_alt, roll_rad, pitch_rad, yaw_rad)
        if reason is None and thrust is not None and not (finite(thrust) and 0.0 <= thrust <= 1.0):
            reason = f"thrust {thrust} outside [0, 1]" if finite(thrust) else "thrust not finite"
        if reason is not None:
            return reason
        ap.set_setpoint(float(alt_m), float(roll_rad), float(pitch_rad), float(yaw_rad),
                        None if thrust is None else float(thrust))
        return None

    def position_setpoint(self, north_m: float, east_m: float, alt_m: float, yaw_rad: float) -> str | None:
        """Fly to and hold a horizontal position (NED, m, the mocap frame) at alt_m, yaw_rad: None if accepted,
        else the reason (nothing changed). Needs an absolute position (motion capture) and a point inside the
        geofence: the altitude fence and controller.position.max_distance_m around home (the origin)."""
        ap = self.ap
        reason = ap.deny_setpoint()
        if reason is None and not finite(north_m, east_m):
            reason = "position not finite"
        if reason is None:
            reason = setpoint_problem(self.settings, self._checked_alt(alt_m), 0.0, 0.0, yaw_rad)
        if reason is None:
            r = ap.position_gains.max_distance_m
            if math.hypot(north_m, east_m) > r:
                reason = f"({north_m:.2f}, {east_m:.2f}) m outside the {r:g} m geofence radius"
        if reason is None and not ap.position_ok:
            reason = "no absolute position (motion capture)"
        if reason is not None:
            return reason
        ap.set_position_setpoint(float(north_m), float(east_m), float(alt_m), float(yaw_rad))
        return None

    def goto(self, north_m: float, east_m: float, alt_m: float | None, yaw_rad: float | None) -> Decision:
        """MAV_CMD_DO_REPOSITION: fly to (north, east) NED m from home at alt_m (None: the altitude flown), yaw_rad
        (None: keep), and hold there (mode hold): the position setpoint's checks (in flight, absolute position,
        inside the altitude fence and the horizontal geofence controller.position.max_distance_m)."""
        alt0, _, _, yaw0 = self.base_setpoint()
        alt = alt0 if alt_m is None else alt_m
        yaw = yaw0 if yaw_rad is None else yaw_rad
        if finite(yaw):
            yaw = math.atan2(math.sin(yaw), math.cos(yaw))
        stream_t = self.ap.offboard_sp_t_s
        reason = self.ap.deny_hold() or self.position_setpoint(north_m, east_m, alt, yaw)  # (in flight only)
        if reason is not None:
            return Decision(DENIED, reason)
        self.ap.offboard_sp_t_s = stream_t  # (a goto is not a sample of an offboard setpoint stream)
        self.ap.select_mode(FlightMode.HOLD)  # (also from offboard or rtl: PX4 holds at the point)
        return OK

    def velocity_setpoint(self, vn_m_s: float, ve_m_s: float, alt_m: float, yaw_rad: float,
                          vz_up_m_s: float | None = None) -> str | None:
        """Fly at a horizontal velocity (NED m/s; the position loop's speed limit applies) at alt_m, or at the
        climb rate vz_up_m_s (up; the climb / descent rate limits apply, and the altitude fence), yaw_rad while
        setpoints keep coming: None if accepted, else the reason (nothing changed). Needs an absolute position
        (what a lost setpoint stream holds) and a vehicle inside the horizontal geofence."""
        ap = self.ap
        reason = ap.deny_setpoint()
        if reason is None and not finite(vn_m_s, ve_m_s):
            reason = "velocity not finite"
        if reason is None and vz_up_m_s is not None and not finite(vz_up_m_s):
            reason = "vz not finite"
        check_alt = self._checked_alt(alt_m)
        if vz_up_m_s is not None and ap.state in (FlightState.TAKEOFF, FlightState.FLYING, FlightState.MISSION):
            # a climb rate flies from the reference's altitude, not from a given one; the climb keeps the fence
            alt_m = ap.ref.z[0]
            check_alt = min(max(alt_m, self.settings.min_altitude_m), self.settings.max_altitude_m)
        if reason is None:
            reason = setpoint_problem(self.settings, check_alt, 0.0, 0.0, yaw_rad)
        if reason is None and not ap.position_ok:
            reason = "no absolute position (motion capture)"
        if reason is None:
            n, e = ap.estimator.position_ned
            r = ap.position_gains.max_distance_m
            if math.hypot(n, e) > r and n * vn_m_s + e * ve_m_s > 0.0:
                reason = f"outside the {r:g} m geofence radius: only a velocity back toward home"
        if reason is not None:
            return reason
        ap.set_velocity_setpoint(float(vn_m_s), float(ve_m_s), float(alt_m), float(yaw_rad),
                                 None if vz_up_m_s is None else float(vz_up_m_s))
        return None
