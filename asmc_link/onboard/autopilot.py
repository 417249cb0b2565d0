"""The onboard autopilot without its sockets: estimator -> reference -> controller -> mixer, and the flight
states around them. One `tick` per sensor step; everything here is deterministic given the sensor stream.

Flight states (MAVLink system status in brackets):
    DISARMED [STANDBY]  motors stopped
    ARMED    [ACTIVE]   on the ground, motors at idle, control law held at its initial state
    TAKEOFF  [ACTIVE]   climbing to the takeoff altitude along a ramp
    FLYING   [ACTIVE]   holding the setpoint (altitude and attitude)
    MISSION  [ACTIVE]   flying the loaded scenario's reference schedule (MAV_CMD_MISSION_START)
    LANDING  [ACTIVE]   descending along a ramp; disarms on touchdown
    FAILSAFE [CRITICAL] landing because of a failsafe; disarms on touchdown

Sensor-loss failsafe (controller.failsafe.sensor_timeout_s / sensor_action, parameters FS_SNS_TIMEOUT /
FS_SNS_ACTION): `health.SensorHealth` tracks, per sensor, the vehicle time of the last sample the estimator
could use. In the air, no usable IMU sample (gyro and accelerometer) for the timeout, or neither sonar nor
baro (no altitude sensor), trips it once per flight: `cut` stops the motors at once (disarm); `land` without
the altitude sensors is the closed-loop failsafe landing on the inertial estimate (with a time backstop: motors
off after the ramp's time plus ALT_LOSS_EXTRA_S), and without the IMU, which nothing can replace, an open-loop
level descent: all four motors at OPEN_LOOP_THRUST of the nominal hover thrust for the time a fall from the last
estimated altitude takes at that thrust, plus OPEN_LOOP_SETTLE_S, then motors off. Sensor lost/back transitions
are events (STATUSTEXT), reported in the air only (sonar and flow not below QUIET_ALT_M: below their range).

Position hold (issue 10): while the horizontal position estimate is valid (`local_position_ok`: absolute with
motion capture, `Estimator.position_ok`, or dead-reckoned on optical flow, PX4's local position without a global one),
TAKEOFF holds the point where it started, FLYING and LANDING hold the point where the takeoff ended, or the last
position setpoint (`set_position_setpoint`, SET_POSITION_TARGET_LOCAL_NED), through
`control.position.PositionController` (controller.position.*): it makes the roll/pitch references, altitude and yaw
stay the setpoint's. On flow the position is the integral of the flow velocity: the velocity feedback stops the
run-away of the attitude mode (drift of metres in 30 s from the tilt estimate's error), the position drifts slowly
(bench/position_hold.py). Setpoints in the mocap frame, goto, missions and RTL still need the absolute position.
An attitude setpoint with a tilt ends the hold (the paper's altitude/attitude mode); without any valid position
that mode is all there is, as before. MISSION flies the scenario's schedule, unchanged.
A velocity setpoint (`set_velocity_setpoint`, SET_POSITION_TARGET_LOCAL_NED with vx, vy used) flies the velocity
loop (`step_velocity`) while setpoints keep coming; VELOCITY_SETPOINT_TIMEOUT_S without one (PX4's offboard loss
time) holds the position where the vehicle is then.

Battery (issue 10 item 7): each BATTERY_STATUS of the HIL stream updates the monitor (`battery.update`, the estimate
in `self.battery` and the status); `check_failsafes` runs the low-battery failsafe (`failsafe.BatteryFailsafe`)
after the others, and arming is refused below BAT_CRIT_THR.

Flight modes (`protocol.FlightMode`, the table `protocol.MODES`: what the pilot chose, apart from the state, the
phase; the HEARTBEAT custom_mode in PX4's layout). The mode each state flies in:
    ready    DISARMED, ARMED (at boot, after landing; arming or disarming leaves a flight-only mode for it)
    hold, position, altitude   selectable on the ground (remembered), flown in FLYING: hold = the position held
             (absolute or dead-reckoned position) or altitude and level attitude; position = the same, needs a valid
             position (flow will do), velocity setpoints fly it; altitude = the paper's mode, attitude setpoints,
             no position loop
    takeoff  TAKEOFF only (then hold, as PX4 loiters after a takeoff)
    mission  MISSION only
    land     LANDING and FAILSAFE only
    rtl      FLYING (climb to RTL_ALT over the point, at most the fence; then home, the local origin), then
             LANDING at home (mode rtl kept), disarm; needs the absolute position (`rtl`)
    offboard FLYING: entered with a setpoint accepted in the last OFFBOARD_STREAM_S, the latest flown (the altitude
             along the climb / descent ramp, or a velocity setpoint's climb rate, or an attitude setpoint's thrust
             instead of the altitude loop); that long without one holds (`_check_offboard`, PX4's offboard loss).
             ARMED: selectable without a stream (it waits OFFBOARD_STREAM_S, then hold); setpoints are stored on
             the ground and one asking up lifts off into FLYING (`_offboard_liftoff`, as PX4)
Sticks (MANUAL_CONTROL, `manual_input`): flown in FLYING in mode position (body-frame velocity) and altitude
(tilt angles), with climb and yaw rates (`_stick_reference`); STICK_TIMEOUT_S without one while they drive: hold.
A goto (MAV_CMD_DO_REPOSITION) is a position setpoint that ends in hold.
A setpoint flown outside offboard (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED: the GCS setpoints of
before) leaves the mode it flies: altitude for a tilt, position for a velocity, hold for a held point. The bus
derives the state from the HEARTBEAT and EXTENDED_SYS_STATE with `protocol.flight_state_of`, which these rules
keep exact. Commands arrive through
the GCS link and are decided by `commander.Commander`, which asks `deny_<command>` first: None means allowed, a
string is the reason for a denial, and then nothing changes. The command methods themselves only act. The GCS-loss
and fence failsafes (`failsafe.py`) are the vehicle's too: the link reports GCS heartbeats (`gcs_heartbeat`) and
calls `check_failsafes` after each step. Events are typed (`events.Event`: severity and text); the outside reads
the vehicle through `status()`, a read-only `VehicleStatus`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import NamedTuple

from asmc_link.common import config as cfgmod
from asmc_link.common.protocol import FlightMode, FlightState
from asmc_link.common.scenario import ReferenceSchedule
from asmc_link.onboard import battery as batmon
from asmc_link.onboard import navigator as nav  # (uploaded missions)
from asmc_link.onboard.control.base import ControlOutput, Estimate, Reference
from asmc_link.onboard.control.factory import make_controller
from asmc_link.onboard.control.position import (
    PositionController,
    PositionGains,
    PositionSetpoint,
    VelocitySetpoint,
)
from asmc_link.onboard.estimation.estimator import Estimator
from asmc_link.onboard.events import Event, critical, info, warning
from asmc_link.onboard.failsafe import BatteryFailsafe, FenceFailsafe, GcsLossFailsafe, battery_arm_problem
from asmc_link.onboard.health import ALL as REPORT_ALL
from asmc_link.onboard.health import BARO, FLOW, IMU, SONAR, SensorHealth
from asmc_link.onboard.hil_link import SensorStep
from asmc_link.onboard.mixer import Mixer
from asmc_link.onboard.params import AutopilotSettings
from asmc_link.onboard.status import VehicleStatus, horizontal_of

# modes that exist only in flight (or its start): arming and disarming leave them for ready
FLIGHT_ONLY_MODES = (FlightMode.TAKEOFF, FlightMode.MISSION, FlightMode.LAND, FlightMode.RTL, FlightMode.OFFBOARD)
ON_GROUND = (FlightState.DISARMED, FlightState.ARMED)  # the estimator may assume altitude 0
AIRBORNE = (FlightState.TAKEOFF, FlightState.FLYING, FlightState.MISSION, FlightState.LANDING,
            FlightState.FAILSAFE)

LOG_COLUMNS = (
    ["t_s", "state"]
    + [f"ref_{c}" for c in ("z_m", "phi_rad", "theta_rad", "psi_rad")]
    + ["est_z_m", "est_vz_m_s", "est_phi_rad", "est_theta_rad", "est_psi_rad", "est_p_rad_s", "est_q_rad_s",
       "est_r_rad_s"]
    + [f"{q}_{c}" for q in ("u", "usat", "du", "delta1", "delta2", "s", "gain") for c in ("z", "phi", "theta", "psi")]
    + ["w1_rad_s", "w2_rad_s", "w3_rad_s", "w4_rad_s"]
)

ZERO4 = (0.0, 0.0, 0.0, 0.0)
IDLE_OUTPUT = ControlOutput(ZERO4, ZERO4, ZERO4, ZERO4, ZERO4, ZERO4, ZERO4)

CLIMB_RATE_M_S = 0.5
DESCENT_RATE_M_S = 0.4
TOUCHDOWN_ALT_M = 0.04
TOUCHDOWN_HOLD_S = 0.5
LAND_FLOOR_M = -0.2  # the landing ramp ends below the ground, so the vehicle is pressed onto it
LAND_FLOOR_MAX_ALT_M = 0.3  # ramp at the floor and the estimate below this: landed (the estimate is poor
                            # within the sonar's minimum range, so it cannot be asked for a clean zero)
OPEN_LOOP_THRUST = 0.9  # IMU lost, action land: this fraction of the nominal hover thrust, level, open loop
OPEN_LOOP_SETTLE_S = 0.5  # ... for the fall time at that thrust plus this, then motors off
ALT_LOSS_EXTRA_S = 2.0  # altitude sensors lost, action land: motors off at the latest this long after the ramp
HIL_SILENCE_MIN_S = 0.5  # no sensor datagram at all: at least this long (wall), so that a scheduling stall of a
                         # loaded machine is not taken for a dead simulator
MAX_COAST_STEPS = 20  # a gap of up to this many lost sensor steps (real time) is integrated on the held IMU
                      # sample; a longer one is a stall or a restart and is not bridged
OFFBOARD_STREAM_S = 0.5  # offboard: entered only with a setpoint this recent, left (to hold) this long without one
VELOCITY_SETPOINT_TIMEOUT_S = 0.5  # no velocity setpoint for this long: hold the position (PX4 offboard loss)
STICK_TIMEOUT_S = 0.5  # manual control: no MANUAL_CONTROL for this long while the sticks drive: hold (stick loss)
STICK_BRAKE_M_S = 0.1  # position mode, horizontal sticks centred: brake on the velocity loop, then hold below this
OFFBOARD_LIFTOFF_M = 0.05  # offboard on the ground: an altitude setpoint this far above the estimate lifts off
RTL_ACCEPT_M = 0.1  # return to launch: home reached within this horizontal distance ...
RTL_ACCEPT_SPEED_M_S = 0.1  # ... at most this fast, then the landing (PX4: NAV_ACC_RAD, then land)
RTL_ALT_ACCEPT_M = 0.05  # the climb is done within this of the return altitude
LAND_HOLD_MIN_ALT_M = 0.1  # landing holds the position above this estimated altitude, level below it
QUIET_ALT_M = 0.15  # below this estimated altitude sonar and flow losses are expected (their minimum range)
REPORT_LOW = REPORT_ALL & ~((1 << SONAR) | (1 << FLOW))
NO_EVENTS: tuple[Event, ...] = ()


def slew_altitude(z_m: float, target_m: float, climb_m_s: float, descent_m_s: float,
                  dt_s: float) -> tuple[float, float]:
    """One step of the altitude ramp toward target_m at the climb / descent rates: (altitude, its rate)."""
    if target_m > z_m:
        z = min(target_m, z_m + climb_m_s * dt_s)
        return z, (climb_m_s if z < target_m else 0.0)
    if target_m < z_m:
        z = max(target_m, z_m - descent_m_s * dt_s)
        return z, (-descent_m_s if z > target_m else 0.0)
    return z_m, 0.0


def climb_at(z_m: float, up_m_s: float, climb_m_s: float, descent_m_s: float, floor_m: float, ceiling_m: float,
             dt_s: float) -> tuple[float, float]:
    """One step of the altitude at a commanded climb rate (up, clipped to the climb / descent rates), held inside
    [floor_m, ceiling_m]: (altitude, its rate)."""
    v = min(climb_m_s, max(-descent_m_s, up_m_s))
    z = z_m + v * dt_s
    if v > 0.0 and z > ceiling_m:
        return max(z_m, ceiling_m), 0.0
    if v < 0.0 and z < floor_m:
        return min(z_m, floor_m), 0.0
    return z, v


def _health_event(text: str) -> Event:
    """health.SensorHealth's transitions are "<sensor> lost" (WARNING) or "<sensor> back" (INFO)."""
    return warning(text) if text.endswith(" lost") else info(text)


class Sticks(NamedTuple):
    """MANUAL_CONTROL normalised (PX4's conventions): x forward (pitch), y right (roll), r yaw right, each in
    [-1, 1]; z the climb stick in [-1, 1] (the message's 0..1000 with 500 the centre)."""

    x: float
    y: float
    z: float
    r: float


class Autopilot:
    def __init__(self, cfg: dict, wall_clock: Callable[[], float] = time.monotonic):
        self.cfg = cfg
        self.nominal = cfgmod.vehicle_params(cfg)
        self.dt_s = 1.0 / float(cfg["run"]["control_rate_hz"])
        self._step_us = 1e6 * self.dt_s
        self._last_us: int | None = None
        self.coasted_steps = 0  # lost sensor steps (real time) the estimator predicted through
        self.estimator = Estimator.from_config(cfg)
        self.controller = make_controller(cfg["controller"], self.nominal)
        self.mixer = Mixer(self.nominal)
        self._deliver = cfg["controller"].get("saturation") == "delivered"
        self.schedule = ReferenceSchedule.from_config(cfg)
        self.state = FlightState.DISARMED
        self.mode = FlightMode.READY  # what the pilot chose (the HEARTBEAT custom_mode); the module docstring
        self.t_s = 0.0
        self.est: Estimate | None = None
        self.out: ControlOutput = IDLE_OUTPUT
        self.ref: Reference = self._hold_ref(0.0, 0.0, 0.0, 0.0)
        self.w = ZERO4
        self.motors_norm = ZERO4
        self.mission_t0_s = 0.0
        self.mission_done = False
        self.takeoff_alt_m = 0.0
        self._ramp_z = 0.0
        self._touchdown_s = 0.0
        self.setpoint = (0.0, 0.0, 0.0, 0.0)  # altitude_m, roll, pitch, yaw
        self.events: list[Event] = []  # for the GCS link to send (STATUSTEXT), severity decided here
        self.known_landed = True  # False after a disarm in flight, until the estimate says landed
        self.autostart = bool(cfg["run"]["autostart"])
        limits = cfg.get("controller", {}).get("limits", {})
        self.climb_rate_m_s = float(limits.get("climb_rate_m_s", CLIMB_RATE_M_S))
        self.descent_rate_m_s = float(limits.get("descent_rate_m_s", DESCENT_RATE_M_S))
        self._w_max = self.nominal.w_max_rad_s
        self._wbar = 0.0
        fs = cfg.get("controller", {}).get("failsafe", {})
        self.sensor_timeout_s = float(fs.get("sensor_timeout_s", 0.2))
        self.sensor_action = str(fs.get("sensor_action", "land"))
        self.health = SensorHealth(self.sensor_timeout_s)
        self._imu_fs = self._alt_fs = self._link_fs = False  # tripped this flight (cleared by arming)
        self._motors_off_s: float | None = None  # failsafe landing: motors off at this vehicle time at the latest
        self._open_loop = False  # IMU-loss landing: motors held at _w_open_loop
        n = self.nominal
        self._w_open_loop = math.sqrt(OPEN_LOOP_THRUST * n.mass_kg * n.g_m_s2 / (4.0 * n.kt_n_s2))
        self._status: VehicleStatus | None = None
        # controller.limits and controller.failsafe, live (the parameters change them): the vehicle's policy
        self.settings = AutopilotSettings.from_config(cfg)
        self.gcs_loss = GcsLossFailsafe(self.settings, wall_clock)
        self.fence = FenceFailsafe(self.settings)
        self.battery: batmon.BatteryEstimate | None = None  # the battery monitor's estimate (no sample yet: None)
        self.battery_fs = BatteryFailsafe(self.settings)
        self._bat_params = self._battery_params()
        self.position_gains = PositionGains.from_config(cfg)
        self.position_ctrl = PositionController(self.position_gains, self.nominal.g_m_s2)
        # ---- uploaded mission (navigator.py; the commander loads and starts it) ----
        ms = cfg["controller"]["mission"]
        self.nav_cfg = nav.NavConfig(float(ms["speed_m_s"]), float(ms["acceptance_radius_m"]),
                                     float(ms["alt_acceptance_m"]))
        self.mission_items: tuple[nav.NavItem, ...] = ()  # the uploaded mission (empty: the scenario's schedule)
        self.mission_first = 0  # the item an uploaded mission starts at (MISSION_SET_CURRENT)
        self.nav: nav.NavState | None = None  # flying the uploaded mission
        self.mission_reached: list[int] = []  # items reached, for MISSION_ITEM_REACHED
        # ---- end uploaded mission ----
        self.hold_ne: tuple[float, float] | None = None  # the horizontal point held (NED m), None: attitude mode
        self.vel_ne: tuple[float, float] | None = None  # velocity setpoint (NED m/s) flown instead of hold_ne
        self.vel_up_m_s: float | None = None  # with vel_ne: its climb rate (up), flown instead of the altitude
        self.sticks: Sticks | None = None  # the last MANUAL_CONTROL (manual_input)
        self._sticks_t_s = -math.inf  # its vehicle time
        self.sticks_driving = False  # the sticks fly the vehicle (mode position or altitude, in flight, fresh)
        self._stick_yaw = 0.0  # the yaw the yaw stick has turned to
        self.thrust_sp: float | None = None  # the attitude setpoint's collective thrust (0..1 of T_max), offboard
        self.thrust_max_n = 4.0 * n.kt_n_s2 * n.w_max_rad_s ** 2  # thrust 1: every rotor at w_max
        self._vel_t_s = 0.0  # vehicle time of the last velocity setpoint
        self.offboard_sp_t_s: float | None = None  # vehicle time of the last accepted setpoint (the stream)
        self._offboard_t_s = 0.0  # vehicle time offboard was entered
        self.rtl_climbing = False  # return to launch: climbing to its altitude (else flying home)
        self._rtl_alt_m = 0.0  # the altitude it returns at

    def apply_settings(self) -> None:
        """The settings changed (PARAM_SET): rates and the sensor failsafe follow them."""
        s = self.settings
        self.climb_rate_m_s = s.climb_rate_m_s
        self.descent_rate_m_s = s.descent_rate_m_s
        self.set_sensor_failsafe(s.sensor_timeout_s, s.sensor_action)
        self._bat_params = self._battery_params()

    def _battery_params(self) -> batmon.MonitorParams:
        s = self.settings
        return batmon.MonitorParams(s.battery_capacity_mah, s.battery_r_internal_ohm, s.battery_low_thr,
                                    s.battery_crit_thr, s.battery_voltage_filter_s, s.battery_current_filter_s)

    # ---- what the outside sees ----------------------------------------------------------------------
    def status(self) -> VehicleStatus:
        """The read-only snapshot (VehicleStatus); rebuilt only after a tick or a command changed something."""
        st = self._status
        if st is None:
            state = self.state
            st = self._status = VehicleStatus(
                self._last_us or 0, state, state != FlightState.DISARMED, self.est, self.ref, self.setpoint,
                self.out, self.motors_norm, tuple(self.health.lost), horizontal_of(self.estimator),
                bool(getattr(self.estimator, "position_ok", False)), self.mode, battery=self.battery,
                local_position_ok=self.local_position_ok)
        return st

    def prearm_ok(self) -> bool:
        """Armed, or arming would be allowed now (SYS_STATUS PREARM_CHECK). Not in the snapshot: asking it
        latches `known_landed` (deny_arm), so it is asked exactly when SYS_STATUS is built, as before."""
        return self.armed or self.deny_arm() is None

    def take_events(self) -> list[Event]:
        """The events since the last call, oldest first (the GCS link sends them as STATUSTEXT)."""
        out = self.events
        self.events = []
        return out

    # ---- the vehicle's failsafes on what the GCS link reports ---------------------------------------
    def gcs_heartbeat(self, t_us: int) -> None:
        """The GCS link heard a ground station's HEARTBEAT at vehicle time t_us."""
        self.gcs_loss.heard(t_us)

    def check_failsafes(self, t_us: int) -> Sequence[Event]:
        """After each control step (and its log row): GCS loss, then the altitude fence; the failsafe's own
        STATUSTEXT first (returned, to be sent at once), the landing's events follow in `events`."""
        gcs = self.gcs_loss.check(t_us, self.state)
        if gcs is not None and gcs.land:
            self.land(failsafe=True)
        est = self.est
        fence = self.fence.check(self.state, est.z_m if est is not None else None)
        if fence is not None and fence.land:
            self.land(failsafe=True)
        bat = self.battery_fs.check(self.state, self.battery)
        if bat is not None and bat.land:
            returning = self.mode == FlightMode.RTL
            if (self.settings.battery_action == "rtl" and self.position_ok and not returning
                    and self.state in (FlightState.FLYING, FlightState.MISSION)):
                self.rtl()  # home first (PX4's COM_LOW_BAT_ACT return); without a position: land where it is
            elif not returning:
                self.land(failsafe=True)
        if gcs is None and fence is None and bat is None:
            return NO_EVENTS  # the usual case: nothing allocated in the 5 ms tick
        return [t.event for t in (gcs, fence, bat) if t is not None]

    def set_sensor_failsafe(self, timeout_s: float, action: str) -> None:
        """FS_SNS_TIMEOUT / FS_SNS_ACTION changed (the GCS link's parameters)."""
        self.sensor_timeout_s = float(timeout_s)
        self.sensor_action = action
        self.health.timeout_s = float(timeout_s)

    # ---- commands (the GCS link validates and answers; these only act) -------------------------------
    @property
    def armed(self) -> bool:
        return self.state != FlightState.DISARMED

    @property
    def on_ground(self) -> bool:
        """The estimate says landed (or there is no estimate yet)."""
        est = self.est
        return est is None or (est.z_m < 0.2 and abs(est.vz_m_s) < 0.5)

    def deny_arm(self) -> str | None:
        if self.est is None:
            return "no sensor data yet"
        if self.health.imu_lost:
            return "IMU unhealthy"
        low = battery_arm_problem(self.settings, self.battery)
        if low is not None:
            return low
        if self.state == FlightState.DISARMED and not self.known_landed:
            if not self.on_ground:  # disarmed in flight: wait until the estimate says it is down
                return f"not on the ground ({self.est.z_m:.2f} m)"
            self.known_landed = True
        return None

    def deny_disarm(self, force: bool = False) -> str | None:
        if self.state in AIRBORNE and not force:
            return "in flight (force: param2=21196)"
        return None

    def deny_takeoff(self) -> str | None:
        st = self.state
        if st == FlightState.DISARMED:
            return "disarmed"
        if st != FlightState.ARMED:
            return f"already airborne ({st.name})"
        if self.est is None:
            return "no sensor data yet"
        return None

    def deny_land(self) -> str | None:
        if self.state in (FlightState.DISARMED, FlightState.ARMED):
            return "not flying"
        return None

    def deny_mission_start(self) -> str | None:
        st = self.state
        if st == FlightState.DISARMED:
            return "disarmed"
        if st in (FlightState.LANDING, FlightState.FAILSAFE):
            return f"{st.name.lower()}"
        s = self.settings  # an uploaded mission's items against the fence again: it may have changed since the upload
        for it in self.mission_items[self.mission_first:]:
            p = nav.fence_problem(it, s.min_altitude_m, s.max_altitude_m, self.position_gains.max_distance_m)
            if p is not None:
                return f"mission item {it.seq}: {p[1]}"
        return None

    def deny_setpoint(self) -> str | None:
        """Setpoints are stored while armed on the ground too (PX4 stores them in any mode; they fly only in
        offboard, which may start on the ground: `_offboard_liftoff`)."""
        if self.state == FlightState.ARMED:
            return None
        return self.deny_hold()

    def deny_hold(self) -> str | None:
        st = self.state
        if st in (FlightState.TAKEOFF, FlightState.FLYING, FlightState.MISSION):
            return None
        return "not flying" if st in (FlightState.DISARMED, FlightState.ARMED) else st.name.lower()

    def arm(self) -> None:
        self.state = FlightState.ARMED
        self._status = None
        self.controller.reset()
        self.health.restart(self.t_s)
        self._imu_fs = self._alt_fs = self._link_fs = self._open_loop = False
        self._motors_off_s = None
        self.gcs_loss.on_arm(self._last_us or 0)
        self.battery_fs.on_arm()
        self.hold_ne = self.vel_ne = None
        if self.mode in FLIGHT_ONLY_MODES:
            self.mode = FlightMode.READY
        self.events.append(info("Armed"))

    def disarm(self, landed: bool = False) -> None:
        """Motors off; `landed`: on touchdown (otherwise a disarm from a flying state was forced in flight)."""
        if self.state in AIRBORNE and not landed:
            self.known_landed = False
        self.state = FlightState.DISARMED
        if self.mode in FLIGHT_ONLY_MODES:
            self.mode = FlightMode.READY
        self._status = None
        self.events.append(info("Disarmed"))

    def takeoff(self, altitude_m: float) -> None:
        z = self.est.z_m if self.est else 0.0
        self.takeoff_alt_m = altitude_m
        self._ramp_z = z
        yaw = self.est.psi_rad if self.est else 0.0
        self.setpoint = (altitude_m, 0.0, 0.0, yaw)
        self.state = FlightState.TAKEOFF
        self.mode = FlightMode.TAKEOFF
        self._status = None
        self._hold_here(yaw)
        self.events.append(info(f"Takeoff to {altitude_m:.2f} m"))

    def rtl(self) -> None:
        """Return to launch (the commander checked the absolute position): climb to RTL_ALT if lower (at most the
        fence), over the point where it is, then fly home (the local origin), then land there and disarm."""
        est = self.est
        z = est.z_m if est is not None else self.ref.z[0]
        s = self.settings
        self._rtl_alt_m = min(max(z, s.rtl_altitude_m), s.max_altitude_m)
        self._ramp_z = max(self.ref.z[0], z) if est is not None else self.ref.z[0]
        self.rtl_climbing = True
        yaw = self.ref.psi[0]
        self.setpoint = (self._rtl_alt_m, 0.0, 0.0, yaw)
        if self.hold_ne is None:
            self._hold_here(yaw)
        self.vel_ne = None
        self.mode = FlightMode.RTL
        self.state = FlightState.FLYING
        self._status = None
        self.events.append(info(f"Return to launch at {self._rtl_alt_m:.2f} m"))

    def _rtl_reference(self) -> Reference:
        """RTL in FLYING: the climb ramp over the point held, then home at the return altitude; home reached
        (RTL_ACCEPT_M, RTL_ACCEPT_SPEED_M_S): the landing, mode rtl kept."""
        alt, yaw = self._rtl_alt_m, self.setpoint[3]
        est = self.est
        if self.rtl_climbing:
            self._ramp_z = min(alt, self._ramp_z + self.climb_rate_m_s * self.dt_s)
            if self._ramp_z >= alt and est is not None and abs(est.z_m - alt) < RTL_ALT_ACCEPT_M:
                self.rtl_climbing = False
                self.hold_ne = (0.0, 0.0)
                self.events.append(info("Returning home"))
        else:
            p = self.estimator.position
            if math.hypot(p.pn, p.pe) < RTL_ACCEPT_M and math.hypot(p.vn, p.ve) < RTL_ACCEPT_SPEED_M_S:
                self.land(keep_mode=True)
                return self._reference()
        v = self.climb_rate_m_s if self.rtl_climbing and self._ramp_z < alt else 0.0
        return self._position_hold(
            Reference((self._ramp_z, v, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (yaw, 0.0, 0.0)))

    def land(self, failsafe: bool = False, keep_mode: bool = False) -> None:
        # the descent ramp starts where the vehicle is when that is above its reference (pushed up through a
        # geofence, say): a ramp from the reference would cut the thrust and drop it
        if self.nav is not None:  # an uploaded mission (navigator.py) ends: the landing holds the point it was at
            self.nav = None
            if self.hold_ne is None and self.local_position_ok:
                self._hold_here(self.ref.psi[0])
        est = self.est
        self._ramp_z = max(self.ref.z[0], est.z_m) if est is not None else self.ref.z[0]
        self._touchdown_s = 0.0
        self.state = FlightState.FAILSAFE if failsafe else FlightState.LANDING
        if not keep_mode or failsafe:
            self.mode = FlightMode.LAND
        self._status = None
        self.events.append(critical("Failsafe: landing") if failsafe else info("Landing"))

    def set_setpoint(self, altitude_m: float, roll_rad: float, pitch_rad: float, yaw_rad: float,
                     thrust: float | None = None) -> None:
        """Fly this attitude at this altitude; `thrust` (0..1 of thrust_max_n, the commander checked it): in
        offboard the collective instead of the altitude loop (`thrust_active`)."""
        self.setpoint = (altitude_m, roll_rad, pitch_rad, yaw_rad)
        self.thrust_sp = thrust
        self.offboard_sp_t_s = self.t_s
        self._status = None
        if roll_rad != 0.0 or pitch_rad != 0.0:
            self.hold_ne = self.vel_ne = None  # a tilt asked for: the attitude mode
        elif self.hold_ne is None and self.state == FlightState.MISSION:
            self._hold_here(yaw_rad)
        if self.state in (FlightState.MISSION, FlightState.TAKEOFF):
            self.state = FlightState.FLYING
        self._setpoint_mode()

    def offboard_stream_ok(self) -> bool:
        """A setpoint was accepted within OFFBOARD_STREAM_S (PX4: offboard needs a live setpoint stream)."""
        t = self.offboard_sp_t_s
        return t is not None and self.t_s - t <= OFFBOARD_STREAM_S

    def offboard(self) -> None:
        """Mode offboard (the commander checked the stream): the latest setpoint keeps being flown (it is already:
        setpoints are flown as they arrive), its altitude reached along the climb / descent ramp from the
        reference's; on the ground (ARMED) the setpoints lift it off (`_offboard_liftoff`); a lost stream holds
        (`_check_offboard`)."""
        self.mode = FlightMode.OFFBOARD
        self._offboard_t_s = self.t_s
        self._ramp_z = self.ref.z[0]
        self._status = None
        self.events.append(info("Offboard"))

    def _check_offboard(self) -> None:
        """In offboard, OFFBOARD_STREAM_S without a setpoint: hold where it is (PX4's offboard loss failsafe); on
        the ground (entered at least that long ago) the mode hold (remembered, as selected on the ground). Else,
        on the ground, the liftoff."""
        if self.offboard_stream_ok():
            if self.state == FlightState.ARMED:
                self._offboard_liftoff()
            return
        if self.state == FlightState.FLYING:
            self.events.append(warning("Offboard lost: holding"))
            self.hold(FlightMode.HOLD, level=True)
        elif self.state == FlightState.ARMED and self.t_s - self._offboard_t_s > OFFBOARD_STREAM_S:
            self.events.append(warning("Offboard lost: on the ground, hold"))
            self.select_mode(FlightMode.HOLD)

    def _offboard_liftoff(self) -> None:
        """Offboard on the ground: a setpoint asking up (an altitude above the ground inside the fence, or a
        velocity with a climb rate) starts the flight (FLYING, PX4 flies offboard setpoints from the ground), the
        altitude from the estimate along the ramp (`_offboard_ref`), the position loop toward the setpoint's
        point (or here)."""
        est = self.est
        if est is None:
            return
        up = self.vel_up_m_s if self.vel_ne is not None else None
        alt = self.setpoint[0]
        if self.thrust_sp is not None:
            n = self.nominal
            if self.thrust_sp * self.thrust_max_n <= n.mass_kg * n.g_m_s2:  # (no more than the weight: stays down)
                return
        elif up is not None:
            if up <= 0.0:
                return
        elif alt < self.settings.min_altitude_m or alt < est.z_m + OFFBOARD_LIFTOFF_M:
            return
        self.controller.reset()
        self._ramp_z = est.z_m
        self.position_ctrl.reset(est.psi_rad)
        if self.hold_ne is None and self.vel_ne is None and self.setpoint[1:3] == (0.0, 0.0):
            self._hold_here(est.psi_rad)
        self.state = FlightState.FLYING
        self._status = None
        self.events.append(info("Offboard takeoff"))

    def manual_input(self, sticks: Sticks) -> None:
        """A MANUAL_CONTROL (the link checked and normalised it): flown in flight in mode position or altitude."""
        self.sticks = sticks
        self._sticks_t_s = self.t_s

    def _stick_reference(self, s: Sticks) -> Reference | None:
        """Mode position or altitude in flight with sticks: the sticks' reference, or None (no fresh sticks: the
        mode's own hold; sticks that drove and stopped for STICK_TIMEOUT_S: the stick loss, hold here).
        Both modes: z -> climb rate (climb / descent rate limits, inside the altitude fence), r -> yaw rate (up to
        controller.position.yaw_rate_max_rad_s). Position: x, y -> horizontal velocity in the body-yaw frame up
        to controller.position.max_speed_m_s (centred: brake, then hold the point). Altitude: x, y -> pitch
        (forward: nose down), roll, up to controller.position.max_tilt_rad."""
        if self.t_s - self._sticks_t_s > STICK_TIMEOUT_S:
            if self.sticks_driving:
                self.sticks_driving = False
                self.events.append(warning("Manual control lost: holding"))
                self.hold(FlightMode.HOLD, level=True)
            return None
        est = self.est
        if est is None:
            return None
        gains = self.position_gains
        if not self.sticks_driving:
            self.sticks_driving = True
            self._ramp_z = self.ref.z[0]
            self._stick_yaw = self.ref.psi[0]
            self.vel_ne = None
            self.events.append(info("Manual control"))
        dt = self.dt_s
        st = self.settings
        z, vz = climb_at(self._ramp_z, s.z * (self.climb_rate_m_s if s.z > 0.0 else self.descent_rate_m_s),
                         self.climb_rate_m_s, self.descent_rate_m_s, st.min_altitude_m, st.max_altitude_m, dt)
        self._ramp_z = z
        rate = s.r * gains.yaw_rate_max_rad_s
        self._stick_yaw = yaw = math.atan2(math.sin(self._stick_yaw + rate * dt), math.cos(self._stick_yaw + rate * dt))
        if self.mode == FlightMode.ALTITUDE or not self.local_position_ok:
            tilt = gains.max_tilt_rad
            self.setpoint = (z, s.y * tilt, -s.x * tilt, yaw)
            return Reference((z, vz, 0.0), (s.y * tilt, 0.0, 0.0), (-s.x * tilt, 0.0, 0.0), (yaw, rate, 0.0))
        p = self.estimator.position
        pc = self.position_ctrl
        self.setpoint = (z, 0.0, 0.0, yaw)
        if s.x == 0.0 and s.y == 0.0:
            if self.hold_ne is None and math.hypot(p.vn, p.ve) < STICK_BRAKE_M_S:
                self.hold_ne = (p.pn, p.pe)
            if self.hold_ne is not None:
                r = pc.step(p.pn, p.pe, p.vn, p.ve, est.psi_rad,
                            PositionSetpoint(self.hold_ne[0], self.hold_ne[1], z, yaw, 0.0, 0.0, vz), dt)
                return Reference((z, vz, 0.0), r.phi, r.theta, r.psi)
            vn = ve = 0.0
        else:
            self.hold_ne = None
            c, sn, vmax = math.cos(est.psi_rad), math.sin(est.psi_rad), gains.max_speed_m_s
            vn = vmax * (s.x * c - s.y * sn)
            ve = vmax * (s.x * sn + s.y * c)
        r = pc.step_velocity(p.vn, p.ve, est.psi_rad, VelocitySetpoint(vn, ve, z, yaw, vz), dt)
        return Reference((z, vz, 0.0), r.phi, r.theta, r.psi)

    @property
    def thrust_active(self) -> bool:
        """An attitude setpoint's thrust is flown: in offboard, in flight (outside offboard it is ignored: the
        altitude holds, as the GCS attitude setpoints of before)."""
        return self.thrust_sp is not None and self.mode == FlightMode.OFFBOARD and self.state == FlightState.FLYING

    @staticmethod
    def _with_thrust(out: ControlOutput, u_z: float) -> ControlOutput:
        """The controller's output with the altitude channel's command replaced by the collective u_z (N)."""
        u, us, du = out.u, out.u_sat, out.du
        return out._replace(u=(u_z, u[1], u[2], u[3]), u_sat=(u_z, us[1], us[2], us[3]), du=(0.0, du[1], du[2], du[3]))

    def _offboard_ref(self, sp: tuple[float, float, float, float]) -> Reference:
        """FLYING in offboard (or a velocity setpoint with a climb rate): the altitude reference moves toward the
        setpoint's at the climb / descent rates, or at the velocity setpoint's climb rate (clipped to those
        rates, inside the altitude fence)."""
        up = self.vel_up_m_s if self.vel_ne is not None else None
        s = self.settings
        est = self.est
        if self.thrust_sp is not None and self.mode == FlightMode.OFFBOARD and est is not None:
            # thrust given: the altitude channel follows the estimate (no error to act on, nothing to wind up);
            # its output is replaced by the thrust (tick), the attitude channels track the setpoint
            self._ramp_z = est.z_m
            return Reference((est.z_m, est.vz_m_s, 0.0), (sp[1], 0.0, 0.0), (sp[2], 0.0, 0.0), (sp[3], 0.0, 0.0))
        if up is None:
            z, v = slew_altitude(self._ramp_z, sp[0], self.climb_rate_m_s, self.descent_rate_m_s, self.dt_s)
        else:
            z, v = climb_at(self._ramp_z, up, self.climb_rate_m_s, self.descent_rate_m_s, s.min_altitude_m,
                            s.max_altitude_m, self.dt_s)
        self._ramp_z = z
        return Reference((z, v, 0.0), (sp[1], 0.0, 0.0), (sp[2], 0.0, 0.0), (sp[3], 0.0, 0.0))

    def _setpoint_mode(self) -> None:
        """The mode a setpoint flown outside offboard leaves (see the module docstring): position for a velocity
        setpoint, hold for a held point (a position setpoint, or a level one while holding), else altitude."""
        if self.mode == FlightMode.OFFBOARD or self.state not in AIRBORNE:
            return
        self.mode = FlightMode.POSITION if self.vel_ne is not None else \
            FlightMode.HOLD if self.hold_ne is not None else FlightMode.ALTITUDE
        self._status = None

    @property
    def position_ok(self) -> bool:
        """The horizontal position estimate is absolute (motion capture): position setpoints, goto, missions."""
        return self.estimator.position_ok

    @property
    def local_position_ok(self) -> bool:
        """The horizontal position estimate is valid: absolute (mocap) or dead-reckoned on a fresh flow velocity
        (PX4's xy_valid without a global position): position hold and the position mode fly on it."""
        pos = self.estimator.position
        return pos.position_ok or pos.relative

    def _hold_here(self, yaw_rad: float) -> None:
        """Hold the estimated horizontal position from now, if it is valid (else the attitude mode stays)."""
        self.vel_ne = None
        if self.local_position_ok:
            self.hold_ne = self.estimator.position_ned
            self.position_ctrl.reset(yaw_rad)
        else:
            self.hold_ne = None

    def set_position_setpoint(self, north_m: float, east_m: float, altitude_m: float, yaw_rad: float) -> None:
        """Fly to and hold (north, east) NED at altitude_m, yaw_rad (the commander checked it)."""
        if self.hold_ne is None:
            self.position_ctrl.reset(self.est.psi_rad if self.est else yaw_rad)
        self.hold_ne = (float(north_m), float(east_m))
        self.vel_ne = None
        self.set_setpoint(altitude_m, 0.0, 0.0, yaw_rad)
        self._setpoint_mode()

    def set_velocity_setpoint(self, vn_m_s: float, ve_m_s: float, altitude_m: float, yaw_rad: float,
                              vz_up_m_s: float | None = None) -> None:
        """Fly at (vn, ve) NED m/s, altitude_m (or, given, the climb rate vz_up_m_s: the altitude follows it), yaw_rad
        while setpoints keep coming (the commander checked it)."""
        if self.hold_ne is None and self.vel_ne is None:
            self.position_ctrl.reset(self.est.psi_rad if self.est else yaw_rad)
        if vz_up_m_s is not None and (self.vel_ne is None or self.vel_up_m_s is None) \
                and self.mode != FlightMode.OFFBOARD:
            self._ramp_z = self.ref.z[0]  # (the climb starts at the reference; offboard has its ramp already)
        self.set_setpoint(altitude_m, 0.0, 0.0, yaw_rad)
        self.hold_ne = self.estimator.position_ned  # (where the vehicle is: what a lost setpoint stream holds)
        self.vel_ne = (float(vn_m_s), float(ve_m_s))
        self.vel_up_m_s = None if vz_up_m_s is None else float(vz_up_m_s)
        self._vel_t_s = self.t_s
        self._setpoint_mode()

    def hold(self, mode: FlightMode = FlightMode.HOLD, level: bool = False) -> None:
        """Hold the reference's altitude and yaw, and the position (the one held already, else here) while it is
        absolute, level; TAKEOFF/MISSION -> FLYING, mode `mode`. Without an absolute position: the reference's
        attitude as well (the hold of before, kept for the callers that hold at the end of a flight phase, so
        the default flights stay the same), or with `level` (the mode hold, the offboard loss) level, holding the
        dead-reckoned position if there is one (`local_position_ok`)."""
        r = self.ref
        self.setpoint = (r.z[0], r.phi[0], r.theta[0], r.psi[0])
        self._status = None
        self.vel_ne = None
        if self.estimator.position_ok or (level and self.local_position_ok):
            if self.hold_ne is None:
                self._hold_here(r.psi[0])
            self.setpoint = (r.z[0], 0.0, 0.0, r.psi[0])
        else:
            self.hold_ne = None
            if level:
                self.setpoint = (r.z[0], 0.0, 0.0, r.psi[0])
        self.mode = mode
        if self.state != FlightState.FLYING:
            self.state = FlightState.FLYING
            self.events.append(info(f"Holding {r.z[0]:.2f} m"))

    def altitude_mode(self) -> None:
        """Mode altitude (the paper's): the reference's altitude and yaw, level, no position loop; attitude
        setpoints tilt it from here. TAKEOFF/MISSION -> FLYING."""
        r = self.ref
        self.setpoint = (r.z[0], 0.0, 0.0, r.psi[0])
        self.hold_ne = self.vel_ne = None
        self.mode = FlightMode.ALTITUDE
        self._status = None
        if self.state != FlightState.FLYING:
            self.state = FlightState.FLYING
            self.events.append(info(f"Altitude mode at {r.z[0]:.2f} m"))

    def select_mode(self, mode: FlightMode) -> None:
        """The mode label alone: on the ground the mode the pilot chose (hold, position, altitude, ready), flown
        after a takeoff; in the air only where the commander set up what the mode flies (a goto: hold)."""
        self.mode = mode
        self._status = None

    def mission_start(self) -> None:
        self.mission_t0_s = self.t_s
        self.mission_done = False
        self.hold_ne = self.vel_ne = None
        if self.state == FlightState.ARMED:
            self.controller.reset()
        # ---- uploaded mission: fly the items from mission_first (the commander checked the position) ----
        self.nav = None
        if self.mission_items:
            est, p = self.est, self.estimator.position_ned
            z = est.z_m if est is not None else 0.0
            yaw = est.psi_rad if est is not None else 0.0
            climb = None
            if self.state == FlightState.ARMED:
                self._ramp_z = z
                climb = nav.first_altitude(self.mission_items, self.mission_first)
            elif self.state in AIRBORNE:
                self._ramp_z = self.ref.z[0]
            self.position_ctrl.reset(yaw)
            self.nav = nav.start(self.mission_first, (p[0], p[1], self._ramp_z), yaw, self.t_s, self.nav_cfg,
                                 climb)
            self.state = FlightState.MISSION
            self.mode = FlightMode.MISSION
            self._status = None
            self.events.append(info(f"Mission start: {len(self.mission_items)} items"))
            return
        # ---- end uploaded mission ----
        self.state = FlightState.MISSION
        self.mode = FlightMode.MISSION
        self._status = None
        self.events.append(info(f"Mission start: {self.cfg['scenario']['name']}"))

    # ---- uploaded mission: the navigator's setpoint through the position loop --------------------------------
    def _nav_reference(self, st: nav.NavState) -> Reference:
        est = self.est
        if est is None or not self.estimator.position_ok:
            self.events.append(warning("Mission paused: no absolute position"))
            self.nav = None
            self.hold()
            return self._hold_ref(*self.setpoint)
        p = self.estimator.position
        st, out = nav.step(self.mission_items, st, (p.pn, p.pe, est.z_m), self.t_s, self.nav_cfg)
        self.nav = st
        self.mission_reached.extend(out.reached)
        for seq in out.reached:
            self.events.append(info(f"Mission item {seq} reached"))
        dz = out.alt_m - self._ramp_z  # the altitude moves at the climb / descent rates
        vz = 0.0
        if dz > 0.0:
            vz = self.climb_rate_m_s if dz > self.climb_rate_m_s * self.dt_s else 0.0
            self._ramp_z = min(out.alt_m, self._ramp_z + self.climb_rate_m_s * self.dt_s)
        elif dz < 0.0:
            vz = -self.descent_rate_m_s if -dz > self.descent_rate_m_s * self.dt_s else 0.0
            self._ramp_z = max(out.alt_m, self._ramp_z - self.descent_rate_m_s * self.dt_s)
        r = self.position_ctrl.step(p.pn, p.pe, p.vn, p.ve, est.psi_rad,
                                    PositionSetpoint(out.north_m, out.east_m, self._ramp_z, out.yaw_rad,
                                                     out.vn_ff_m_s, out.ve_ff_m_s, vz, out.an_ff_m_s2,
                                                     out.ae_ff_m_s2), self.dt_s)
        ref = Reference((self._ramp_z, vz, 0.0), r.phi, r.theta, r.psi)
        if out.finished or out.land:
            self.events.append(info("Mission complete"))
            self.nav = None
            self.hold_ne = (out.north_m, out.east_m)
            self.setpoint = (self._ramp_z, 0.0, 0.0, out.yaw_rad)
            self.ref = ref
            if out.land:
                self.land()
            else:
                self.state = FlightState.FLYING
                self.mode = FlightMode.HOLD  # PX4 loiters at the end of a mission
                self._status = None
        return ref
    # ---- end uploaded mission ----

    # ---- the 200 Hz step ----------------------------------------------------------------------------
    @staticmethod
    def _hold_ref(z: float, phi: float, theta: float, psi: float) -> Reference:
        return Reference((z, 0.0, 0.0), (phi, 0.0, 0.0), (theta, 0.0, 0.0), (psi, 0.0, 0.0))

    def _reference(self) -> Reference:
        st = self.state
        if st == FlightState.MISSION:
            if self.nav is not None:  # an uploaded mission (navigator.py)
                return self._nav_reference(self.nav)
            tm = self.t_s - self.mission_t0_s
            if tm >= self.schedule.duration_s and not self.mission_done:
                self.mission_done = True
                self.events.append(info("Mission complete"))
                ref = self.schedule.at(tm)  # the schedule ended: hold its last reference (PX4 holds at the end)
                self.ref = ref
                self.hold()
                return ref
            return self.schedule.at(tm)
        if st == FlightState.FLYING and self.mode == FlightMode.RTL:
            return self._rtl_reference()
        if st == FlightState.FLYING and self.sticks is not None and self.mode in (FlightMode.POSITION,
                                                                                   FlightMode.ALTITUDE):
            stick_ref = self._stick_reference(self.sticks)
            if stick_ref is not None:
                return stick_ref
        elif self.sticks_driving:
            self.sticks_driving = False  # (another mode or state took over)
        sp = self.setpoint
        if st == FlightState.FLYING and (self.mode == FlightMode.OFFBOARD or (
                self.vel_ne is not None and self.vel_up_m_s is not None)):
            return self._position_hold(self._offboard_ref(sp))
        if st == FlightState.TAKEOFF:
            self._ramp_z = min(sp[0], self._ramp_z + self.climb_rate_m_s * self.dt_s)
            if self._ramp_z >= sp[0] and self.est is not None and abs(self.est.z_m - sp[0]) < 0.05:
                self.state = FlightState.FLYING
                self.mode = FlightMode.HOLD  # (PX4: loiter after takeoff)
                self.events.append(info("Takeoff complete"))
                if self.hold_ne is None:
                    self._hold_here(sp[3])
            v = self.climb_rate_m_s if self._ramp_z < sp[0] else 0.0
            return self._position_hold(
                Reference((self._ramp_z, v, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (sp[3], 0.0, 0.0)))
        if st in (FlightState.LANDING, FlightState.FAILSAFE):
            self._ramp_z = max(LAND_FLOOR_M, self._ramp_z - self.descent_rate_m_s * self.dt_s)
            yaw = self.est.psi_rad if self.est else 0.0
            ref = Reference((self._ramp_z, -self.descent_rate_m_s, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
                            (yaw, 0.0, 0.0))
            if st == FlightState.LANDING and self.est is not None and self.est.z_m > LAND_HOLD_MIN_ALT_M:
                return self._position_hold(ref)
            return ref
        return self._position_hold(self._hold_ref(*sp))

    def _position_hold(self, ref: Reference) -> Reference:
        """`ref` with the roll/pitch references of the position loop toward `hold_ne`, while the position is
        valid (`local_position_ok`); else `ref` as it is (the attitude mode)."""
        hold = self.hold_ne
        est = self.est
        if hold is None or est is None or not self.local_position_ok:
            return ref
        p = self.estimator.position
        vel = self.vel_ne
        if vel is not None:
            if self.t_s - self._vel_t_s <= VELOCITY_SETPOINT_TIMEOUT_S:
                r = self.position_ctrl.step_velocity(p.vn, p.ve, est.psi_rad,
                                                     VelocitySetpoint(vel[0], vel[1], ref.z[0], ref.psi[0], ref.z[1]),
                                                     self.dt_s)
                return Reference(ref.z, r.phi, r.theta, ref.psi)
            self.vel_ne = None  # the setpoint stream stopped: hold here
            if self.vel_up_m_s is not None:  # (at the altitude the climb rate reached)
                self.setpoint = (ref.z[0], 0.0, 0.0, self.setpoint[3])
            self.hold_ne = hold = (p.pn, p.pe)
            self.mode = FlightMode.HOLD
            self.events.append(warning("Velocity setpoints lost: holding position"))
        r = self.position_ctrl.step(p.pn, p.pe, p.vn, p.ve, est.psi_rad,
                                    PositionSetpoint(hold[0], hold[1], ref.z[0], ref.psi[0], 0.0, 0.0, ref.z[1]),
                                    self.dt_s)
        return Reference(ref.z, r.phi, r.theta, ref.psi)

    def _check_touchdown(self) -> None:
        est = self.est
        if est is None:
            return
        if self._ramp_z <= LAND_FLOOR_M and est.z_m < LAND_FLOOR_MAX_ALT_M:
            self.events.append(info("Landed"))
            self.disarm(landed=True)
            return
        if est.z_m < TOUCHDOWN_ALT_M and abs(est.vz_m_s) < 0.2:
            self._touchdown_s += self.dt_s
            if self._touchdown_s >= TOUCHDOWN_HOLD_S:
                self.events.append(info("Landed"))
                self.disarm(landed=True)
        else:
            self._touchdown_s = 0.0

    def tick(self, step: SensorStep) -> tuple[float, float, float, float]:
        """Run one control period on a sensor step; returns motor speeds / w_max."""
        t = self.t_s = step.time_usec * 1e-6
        estimator = self.estimator
        att, alt = estimator.attitude, estimator.altitude
        sonar, pressure, mag, flow = step.sonar, step.pressure_pa, step.mag, step.flow
        # what the estimator makes of this tick's samples, from its counters (health monitor)
        g0 = att.gyro_rejected
        s0 = alt.sonar_used if sonar is not None else 0
        b0 = alt.baro_used if pressure is not None else 0
        m0 = att.mag_rejected + att.mag_gated if mag is not None else 0
        f0 = att.flow_rejected + att.flow_invalid if flow is not None else 0
        on_ground = self.state in ON_GROUND
        last, self._last_us = self._last_us, step.time_usec
        if last is not None:
            # Real time loses steps: predict through the gap on this step's IMU sample (zero-order hold), so
            # the estimate's time keeps up with the vehicle's. Lockstep never has a gap.
            gap = int(round((step.time_usec - last) / self._step_us))
            if 1 < gap <= MAX_COAST_STEPS:
                self.coasted_steps += gap - 1
                for _ in range(gap - 1):
                    estimator.update(step.gyro, step.accel, None, None, None, None, on_ground)
        est = estimator.update(step.gyro, step.accel, mag, pressure, sonar, flow, on_ground, step.mocap)
        self.est = est
        if step.battery is not None:
            self.battery = batmon.update(self._bat_params, self.battery, t, *step.battery)
        if self.autostart and self.state == FlightState.DISARMED and (
                not self.mission_items or self.estimator.position_ok):  # (an uploaded mission needs mocap)
            self.autostart = False
            self.arm()
            self.mission_start()
        st = self.state
        airborne = st in AIRBORNE
        health = self.health
        hev = health.update(
            t, att.gyro_rejected == g0 and att.accel_ok,
            None if pressure is None else alt.baro_used != b0,
            None if sonar is None else alt.sonar_used != s0,
            None if mag is None else att.mag_rejected + att.mag_gated == m0,
            None if flow is None else att.flow_rejected + att.flow_invalid == f0,
            (REPORT_ALL if est.z_m >= QUIET_ALT_M else REPORT_LOW) if airborne else 0)
        if hev is not None:
            self.events.extend(_health_event(e) for e in hev)
        if self.mode == FlightMode.OFFBOARD:
            self._check_offboard()
            st = self.state
            airborne = st in AIRBORNE
        if airborne and (health.n_lost or self._motors_off_s is not None):
            lost = health.lost
            if (lost[IMU] and not self._imu_fs) or (lost[SONAR] and lost[BARO] and not self._alt_fs):
                self._sensor_failsafe()
                st = self.state
            elif self._motors_off_s is not None and t >= self._motors_off_s:
                self.events.append(critical("Failsafe: motors off"))
                self.disarm()
                st = self.state
        if self._open_loop and st in AIRBORNE:
            wo = self._w_open_loop
            w = (wo, wo, wo, wo)
            self.ref = self._hold_ref(0.0, 0.0, 0.0, est.psi_rad)
            self.out = IDLE_OUTPUT
        elif st in AIRBORNE:
            ref = self._reference()
            self.ref = ref
            out = self.controller.step(est, ref, self._wbar, self.dt_s)
            if self.thrust_sp is not None and self.thrust_active:
                out = self._with_thrust(out, self.thrust_sp * self.thrust_max_n)
            self.out = out
            w = self.mixer.motor_speeds(out.u_sat)
            if self._deliver:  # saturation 'delivered': Delta u = u - what the mixer's speeds give (eq. 4)
                out = self.out = self.controller.deliver(out, self.mixer.channels(w))  # type: ignore[attr-defined]
            if st in (FlightState.LANDING, FlightState.FAILSAFE):
                self._check_touchdown()
        elif st == FlightState.ARMED:
            self.ref = self._hold_ref(est.z_m, 0.0, 0.0, est.psi_rad)
            self.out = IDLE_OUTPUT
            wi = self.nominal.w_min_rad_s
            w = (wi, wi, wi, wi)
        else:
            self.out = IDLE_OUTPUT
            w = ZERO4
        if self.state == FlightState.DISARMED:
            w = ZERO4
        self.w = w
        self._wbar = w[0] - w[1] + w[2] - w[3]
        inv = 1.0 / self._w_max
        self.motors_norm = (w[0] * inv, w[1] * inv, w[2] * inv, w[3] * inv)
        self._status = None
        return self.motors_norm

    # ---- sensor-loss failsafe -----------------------------------------------------------------------
    def _sensor_failsafe(self) -> None:
        """The IMU, or both altitude sensors, lost in the air (see the module docstring). Trips once per flight
        and cause; an IMU loss during an altitude-loss landing still escalates."""
        imu = self.health.imu_lost and not self._imu_fs
        if imu:
            self._imu_fs = True
            what = "IMU invalid"
        else:
            self._alt_fs = True
            what = "Altitude sensors lost"
        if self.sensor_action == "cut":
            self.events.append(critical(f"{what}: failsafe cut"))
            self.disarm()
            return
        est = self.est
        if imu:
            a = (1.0 - OPEN_LOOP_THRUST) * self.nominal.g_m_s2
            h0 = max(0.0, est.z_m) if est is not None else 0.0
            v0 = est.vz_m_s if est is not None else 0.0
            fall_s = (v0 + math.sqrt(max(0.0, v0 * v0 + 2.0 * a * h0))) / a
            self._open_loop = True
            self.mode = FlightMode.LAND
            self._motors_off_s = self.t_s + max(0.0, fall_s) + OPEN_LOOP_SETTLE_S
            self.state = FlightState.FAILSAFE
            self.events.append(critical(f"{what}: failsafe land, open loop {self._motors_off_s - self.t_s:.1f} s"))
            return
        self.events.append(critical(f"{what}: failsafe land"))
        self.land(failsafe=True)
        self._motors_off_s = self.t_s + (max(0.0, self._ramp_z) - LAND_FLOOR_M) / self.descent_rate_m_s \
            + ALT_LOSS_EXTRA_S

    def sensors_silent(self, silent_s: float, speed: float = 1.0) -> None:
        """No HIL_SENSOR datagram at all for silent_s of wall time (the controller's idle path, real time only:
        in lockstep the vehicle's time stands still); speed: the real-time factor (vehicle s per wall s). Trips
        after sensor_timeout_s of vehicle time, and not before HIL_SILENCE_MIN_S of wall time. Nothing can be
        commanded without steps, so: cut disarms at once; land puts the vehicle in the failsafe landing it flies
        when (if) the sensors come back."""
        if self._link_fs or self.state not in AIRBORNE or silent_s < HIL_SILENCE_MIN_S \
                or silent_s * speed < self.sensor_timeout_s:
            return
        self._link_fs = True
        what = f"No sensor data for {silent_s:.1f} s"
        if self.sensor_action == "cut":
            self.events.append(critical(f"{what}: failsafe cut"))
            self.disarm()
        else:
            self.events.append(critical(f"{what}: failsafe land"))
            self.land(failsafe=True)

    def log_row(self) -> list[float]:
        est, ref, out = self.est, self.ref, self.out
        assert est is not None  # a row is logged only after a tick
        return [self.t_s, float(self.state), ref.z[0], ref.phi[0], ref.theta[0], ref.psi[0], *est,
                *out.u, *out.u_sat, *out.du, *out.delta1, *out.delta2, *out.s, *out.gain, *self.w]

