"""The controller's face toward ground stations (DESIGN.md section 3, GCS link and API link): a generic MAVLink
autopilot (MAV_AUTOPILOT_GENERIC, MAV_TYPE_QUADROTOR, component 1) that MAVProxy, MAVSDK and QGroundControl talk to.

One ephemeral UDP socket sends to the GCS port (QGC/MAVProxy, 14550) and the API port (the bridge / MAVSDK,
14540+i), and to whoever else talks to it; everything goes to all of them. Telemetry is scheduled on vehicle
time (the simulator's clock), so lockstep and real time give the same stream per simulated second; with no
sensor steps, HEARTBEAT and SYS_STATUS go on by the wall clock and requests are still served.

Telemetry (default rates, vehicle time; each changeable with MAV_CMD_SET_MESSAGE_INTERVAL):
    HEARTBEAT 1 Hz, SYS_STATUS 1 Hz, ATTITUDE and ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED,
    GLOBAL_POSITION_INT, ALTITUDE, VFR_HUD 10 Hz, EXTENDED_SYS_STATE 2 Hz, SERVO_OUTPUT_RAW 10 Hz, NAMED_VALUE_FLOAT
    10 Hz (16 per burst: PI_<CH>, S_<CH>, D1_<CH>, DU_<CH> for CH in Z PHI THE PSI: adaptive gain Pi, sliding
    variable s, auxiliary state delta1, saturation excess Delta u). HOME_POSITION, AUTOPILOT_VERSION and
    PROTOCOL_VERSION on request (HOME_POSITION also after arming). A flight-state change sends HEARTBEAT and
    EXTENDED_SYS_STATE at once.
    STATUSTEXT for every autopilot event and every denial.
SYS_STATUS errors: errors_comm = frames dropped on both links (bad, foreign, from a stranger, by the kernel);
    errors_count1 HIL frames dropped (bad, from another system id, datagrams from an address other than the
    simulator's, datagrams the kernel dropped with the receive buffer full), errors_count2 HIL steps lost or
    out of order, errors_count3 GCS frames dropped (bad, signing rejections included; kernel, buffer full),
    errors_count4 GCS frames for other systems; drop_rate_comm = dropped / received over the last SYS_STATUS
    period, in 1/100 %; load = the longest control-loop iteration since the last SYS_STATUS over the control
    period, in 1/10 % (MAVLink's "maximum usage of the mainloop time"; the controller sets `tick_stats`).
Input is bounded per control tick: the socket is read every 4th tick (every tick while a backlog is left), at
    most POLL_MAX_DATAGRAMS datagrams and POLL_BUDGET_S of wall time per read, so a flood of setpoints or
    parameter requests delays its own answers (kept in the socket buffer; `poll_deferred` counts the reads cut
    short) instead of the control loop. Only a sender of a valid frame becomes a peer that gets telemetry.
Commands (COMMAND_LONG, and COMMAND_INT), each answered by COMMAND_ACK with the true result; a denial also gets
    a STATUSTEXT with the reason and changes nothing: 400 arm/disarm (force 21196), 22 takeoff (param7 m; NaN:
    controller.limits.takeoff_altitude_m), 21 land, 300 mission start, 176 set mode (base mode with
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom mode = FlightState number), 511 set / 510 get message interval,
    512 request message, 520 autopilot capabilities, 519 protocol version, 410 home position; anything else
    UNSUPPORTED. A REQUEST_MESSAGE for a message we do not have is DENIED with an INFO STATUSTEXT (not WARNING).
    Commands for another sysid/compid are ignored and counted. A COMMAND_LONG retry (same command and params,
    confirmation > 0) and an identical COMMAND_INT right after the first get the first ACK again, unexecuted.
Setpoints: SET_ATTITUDE_TARGET (quaternion -> roll, pitch, yaw; rates and thrust are not used: altitude holds) and
    SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED; z -> altitude, yaw; x, y, velocities, accelerations
    are not controlled and ignored), honouring the type_mask ignore bits. Checked against the geofence
    [GF_ALT_MIN, GF_ALT_MAX] and LIM_TILT_MAX; a rejected one changes nothing and gets a STATUSTEXT (WARNING,
    the same reason at most once a second); an accepted one is echoed at once (once per socket read: the last
    one accepted in it) as POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET (both also streamable with
    MAV_CMD_SET_MESSAGE_INTERVAL: the reference being flown).
Parameters: see asmc_link/params.py. PARAM_REQUEST_LIST streams all, paced; PARAM_SET validates and echoes.
Failsafe: GCS heartbeats (HEARTBEAT with MAV_TYPE_GCS, any sysid) are tracked on vehicle time. Once one was
    seen (or, with controller.failsafe.require_gcs_heartbeat false, from arming), losing them for
    FS_GCS_TIMEOUT seconds of vehicle time, and for at least 2 s of wall time (a 1 Hz GCS heartbeat missed
    twice, so a fast lockstep cannot trip it between two heartbeats of a live GCS), while taking off, flying or
    flying the mission, does FS_GCS_ACTION (land: FAILSAFE state, CRITICAL, disarm on touchdown).
Signing (asmc_link/signing.py): with a key (links.signing_key_file, else the environment variable named by
    links.signing_key_env: 64 hex digits, or a passphrase hashed with SHA-256 like MAVProxy's `signing setup`),
    every frame out is signed (timestamp from the wall clock) and every frame in must be signed with the key,
    newer than the last of its stream (link id, sysid, compid), except the messages of links.signing_unsigned
    (default RADIO_STATUS; never a command, setpoint or PARAM_SET). Rejected frames are dropped and counted in
    SYS_STATUS errors_count3 (GCS bad frames) and by cause (unsigned, bad signature, replay, too old) in the
    controller's stats line (signing_*).
Also served so standard tools finish their connection sequence: PING, TIMESYNC, an empty mission list
    (MISSION_COUNT 0), MAVLink FTP answered by NAK (parameters then come by PARAM_REQUEST_LIST).
What QGroundControl needs (tests/test_qgc_like.py follows its source; each request is resent at most 3 times, 3 s
    apart, and everything below is answered at once, so its initial connect never waits on a timeout):
    AUTOPILOT_VERSION by REQUEST_MESSAGE (or 520), with the MAVLINK2 capability. PROTOCOL_VERSION by
    REQUEST_MESSAGE 300 (or 519): QGC >= 4.1 takes any failure there for a MAVLink 1 link (max version 100).
    A definite non-ACCEPTED ACK for AVAILABLE_MODES (so QGC shows the modes as Custom:0x<FlightState>), for
    COMPONENT_METADATA and COMPONENT_INFORMATION (no metadata: no FTP download follows); denials of REQUEST_MESSAGE
    are INFO because QGC reads texts of NOTICE and above aloud. PARAM_REQUEST_LIST to component 0, PARAM_VALUEs
    with no gap over 3 s. MISSION_COUNT carrying the mission_type asked for (QGC ignores any other); its MISSION_ACK
    is silently taken. Fence and rally are not requested: no MISSION_FENCE / MISSION_RALLY capability (the fence
    here is GF_ALT_MIN / GF_ALT_MAX). Instruments: HEARTBEAT from component 1 (armed flag; flight mode
    Custom:0x<n>), SYS_STATUS (ready to fly = PREARM_CHECK enabled and healthy; every enabled sensor healthy, so
    the optical flow is not enabled below its range, autopilot.QUIET_ALT_M, where it has nothing to measure),
    ATTITUDE_QUATERNION (preferred over ATTITUDE), ALTITUDE (preferred over GLOBAL_POSITION_INT's altitudes),
    GLOBAL_POSITION_INT (lat/lon not 0/0, or QGC ignores the position), VFR_HUD (ground speed, climb, throttle:
    nothing else gives them), EXTENDED_SYS_STATE (flying, landing), HOME_POSITION. No battery is modelled:
    SYS_STATUS carries MAVLink's unknown markers and there is no BATTERY_STATUS. QGC's generic firmware plugin arms
    and disarms (400) but offers no guided takeoff or land; 22 and 21 work when sent (COMMAND_LONG, confirmation 0,
    unused params 0, altitude relative to home).
"""

from __future__ import annotations

import math
import socket
import struct
import time
from collections import deque

from asmc_link.common import config as cfgmod
from asmc_link.common.mavio import (
    MAVLINK_MSG_ID_PROTOCOL_VERSION,
    MAVLink_protocol_version_message,
    RxStats,
    kernel_drops,
    mavlink,
    new_mav,
    pack,
    parse_datagram,
    udp_socket,
)
from asmc_link.common.protocol import FlightState
from asmc_link.common.signing import Signing
from asmc_link.onboard.autopilot import QUIET_ALT_M
from asmc_link.onboard.health import BARO, FLOW, IMU, MAG, SONAR
from asmc_link.onboard.params import AutopilotSettings, ParamTable

CHANNEL_TAGS = ("Z", "PHI", "THE", "PSI")
M = mavlink
GCS_COMPONENT = M.MAV_COMP_ID_AUTOPILOT1


# message id -> default interval in microseconds of vehicle time (0 = not streamed by default)
DEFAULT_INTERVALS_US = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1_000_000,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1_000_000,
    M.MAVLINK_MSG_ID_ATTITUDE: 20_000,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 20_000,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 100_000,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 100_000,
    M.MAVLINK_MSG_ID_ALTITUDE: 100_000,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 500_000,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 100_000,
    M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 100_000,
    M.MAVLINK_MSG_ID_VFR_HUD: 100_000,
    M.MAVLINK_MSG_ID_HOME_POSITION: 0,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: 0,
    MAVLINK_MSG_ID_PROTOCOL_VERSION: 0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0,
}
# POSITION_TARGET_LOCAL_NED echo: z, vz and yaw used (x, y, vx, vy, accelerations, yaw rate ignored)
TARGET_POS_MASK = 0b101111011011
TARGET_ATT_MASK = 0b01000111  # attitude only: no body rates, no thrust

CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
UID_PREFIX = 0x41534D43 << 32  # "ASMC", then the sysid

FORCE_DISARM_MAGIC = 21196.0
FLYING_STATES = (FlightState.TAKEOFF, FlightState.FLYING, FlightState.MISSION)
FAILSAFE_MIN_WALL_S = 2.0
SENSOR_FRESH_US = 500_000
DUP_WINDOW_S = 2.0
PARAM_BURST = 4
PARAM_GAP_S = 0.002
SETPOINT_TEXT_GAP_S = 1.0
MAX_PEERS = 4
POLL_MAX_DATAGRAMS = 32  # per read in the control loop (with a backlog, every tick: 6400 datagrams/s at 200 Hz)
POLL_BUDGET_S = 0.0015  # and at most this much wall time per read (the control period is 5 ms)
IDLE_POLL_MAX_DATAGRAMS = 512  # without sensor steps there is no deadline to protect:
IDLE_POLL_BUDGET_S = 0.02  # read more per call (idle runs every 50 ms)
GCS_RCVBUF_BYTES = 1 << 20
STATUSTEXT_LEN = 50
EARTH_RADIUS_M = 6_378_137.0

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
           | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_LASER_POSITION)
CONTROL_BITS = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)

LANDED_STATE = {
    FlightState.DISARMED: M.MAV_LANDED_STATE_ON_GROUND,
    FlightState.ARMED: M.MAV_LANDED_STATE_ON_GROUND,
    FlightState.TAKEOFF: M.MAV_LANDED_STATE_TAKEOFF,
    FlightState.FLYING: M.MAV_LANDED_STATE_IN_AIR,
    FlightState.MISSION: M.MAV_LANDED_STATE_IN_AIR,
    FlightState.LANDING: M.MAV_LANDED_STATE_LANDING,
    FlightState.FAILSAFE: M.MAV_LANDED_STATE_LANDING,
}

COMMAND_NAMES = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: "Arm/disarm", M.MAV_CMD_NAV_TAKEOFF: "Takeoff", M.MAV_CMD_NAV_LAND: "Land",
    M.MAV_CMD_MISSION_START: "Mission start", M.MAV_CMD_DO_SET_MODE: "Set mode",
    M.MAV_CMD_SET_MESSAGE_INTERVAL: "Message interval", M.MAV_CMD_GET_MESSAGE_INTERVAL: "Message interval",
    M.MAV_CMD_REQUEST_MESSAGE: "Request message", M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: "Capabilities",
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: "Protocol version",
    M.MAV_CMD_GET_HOME_POSITION: "Home position",
}


def _finite(*vals) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals)


def _nan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def quaternion_to_euler(q) -> tuple[float, float, float] | None:
    """ZYX Euler angles of the unit quaternion q = (w, x, y, z); None if q is not a usable quaternion."""
    if len(q) != 4 or not _finite(*q):
        return None
    n = math.sqrt(sum(c * c for c in q))
    if n < 1e-6:
        return None
    w, x, y, z = (c / n for c in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def _version_word() -> int:
    try:
        from importlib.metadata import version

        parts = [int(p) for p in version("asmc-link").split(".")[:3]]
    except Exception:  # noqa: BLE001 - not installed: version 0.0.0
        parts = [0, 0, 0]
    parts += [0] * (3 - len(parts))
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | M.FIRMWARE_VERSION_TYPE_DEV


class GcsLink:
    def __init__(self, cfg: dict, autopilot, hil):
        ports = cfgmod.instance_ports(cfg)
        host = cfg["links"]["host"]
        self.cfg = cfg
        self.ap = autopilot
        self.hil = hil
        self.sysid = ports["sysid"]
        self.mav = new_mav(self.sysid, GCS_COMPONENT)
        self.signing = Signing.from_config(self.mav, cfg)  # None: no key; raises ConfigError for a bad one
        self.signed = self.signing is not None
        self.sock = udp_socket(host, 0)
        try:  # room for a burst while input is read at a bounded rate (see poll)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, GCS_RCVBUF_BYTES)
        except OSError:
            pass
        self.sock.setblocking(False)
        self.dests = [(host, ports["gcs_port"]), (host, ports["api_port"])]
        self.peers: list[tuple[str, int]] = []
        self.rx = RxStats()
        self.settings = AutopilotSettings.from_config(cfg)
        self.params = ParamTable(cfg["controller"]["type"], autopilot.controller, self.settings,
                                 self._settings_changed)
        self._settings_changed()
        home = cfg["links"].get("home", {})
        self.home = (float(home.get("latitude_deg", 0.0)), float(home.get("longitude_deg", 0.0)),
                     float(home.get("altitude_amsl_m", 0.0)))
        self._mission_zmax = max((v for _, v in cfg["scenario"]["references"]["z"]), default=0.0)
        self.intervals_us = dict(DEFAULT_INTERVALS_US)
        self._due_us = {mid: 0 for mid in self.intervals_us}
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            M.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output,
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._named_values,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            MAVLINK_MSG_ID_PROTOCOL_VERSION: self._protocol_version,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target,
            M.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
        }
        self._handlers = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "PING": self._on_ping,
            "TIMESYNC": self._on_timesync,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_COUNT": self._on_mission_count,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
        }
        self._version_word = _version_word()
        self._next_us = 0
        self._t_us = 0
        self._poll_every = 4
        self._n = 0
        self._wall_hb = 0.0
        self._wall_sys = 0.0
        self._stalled = True
        self._last_state = autopilot.state
        self._statustext_id = 0
        self._drop_prev = (0, 0)
        self._fence_breached = False  # once per flight with action none
        self.foreign_commands = 0
        self.duplicate_commands = 0
        self.poll_deferred = 0  # reads that stopped at POLL_MAX_DATAGRAMS / POLL_BUDGET_S with input waiting
        self._backlog = False
        self._echo_target = None  # the last setpoint accepted in the current read, echoed at its end
        self.tick_stats = None  # the control loop's timing (controller.TickStats), for SYS_STATUS load
        # sensors: last vehicle time each one delivered a sample
        self._seen_us = {"mag": -1, "baro": -1, "sonar": -1, "flow": -1}
        self._flow_seen = False
        # parameters being streamed
        self._param_queue: deque[int] = deque()
        self._param_wall = 0.0
        # commands: last command per source -> (kind, command, params, ack bytes, wall time)
        self._last_cmd: dict[tuple[int, int], tuple] = {}
        self._setpoint_texts: dict[str, float] = {}
        # failsafe
        self._gcs_hb_seen = False
        self._gcs_hb_us = 0
        self._gcs_hb_wall = 0.0
        self._fs_armed = False
        self._fs_tripped = False
        self.gcs_heartbeats = 0

    def _settings_changed(self) -> None:
        ap, s = self.ap, self.settings
        ap.climb_rate_m_s = s.climb_rate_m_s
        ap.descent_rate_m_s = s.descent_rate_m_s
        if hasattr(ap, "set_sensor_failsafe"):
            ap.set_sensor_failsafe(s.sensor_timeout_s, s.sensor_action)
        self._timeout_us = int(s.gcs_timeout_s * 1e6)

    # ---- output --------------------------------------------------------------------------------------
    def _send(self, buf: bytes) -> None:
        for d in self.dests:
            try:
                self.sock.sendto(buf, d)
            except OSError:
                pass
        for d in self.peers:
            try:
                self.sock.sendto(buf, d)
            except OSError:
                pass

    def _pack(self, msg) -> bytes:
        if self.signing is not None:
            self.signing.refresh()  # the signing timestamp follows the wall clock
        return pack(self.mav, msg)  # (advances the sequence number, signs when set up)

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        data = text.encode("utf-8", "replace")
        if len(data) <= STATUSTEXT_LEN:
            self._send(self._pack(self.mav.statustext_encode(severity, data)))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        chunks = [data[i:i + STATUSTEXT_LEN] for i in range(0, len(data), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")
        for seq, c in enumerate(chunks):
            self._send(self._pack(self.mav.statustext_encode(severity, c, self._statustext_id, seq)))

    # ---- telemetry builders --------------------------------------------------------------------------
    def _heartbeat(self, t_us: int) -> list[bytes]:
        ap = self.ap
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        st = ap.state
        if st != FlightState.DISARMED:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        if st == FlightState.FAILSAFE:
            status = M.MAV_STATE_CRITICAL
        elif st != FlightState.DISARMED:
            status = M.MAV_STATE_ACTIVE
        else:
            status = M.MAV_STATE_STANDBY
        self._wall_hb = time.monotonic()
        return [self._pack(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, base,
                                                     int(st), status))]

    def _sys_status(self, t_us: int) -> list[bytes]:
        ap, hil = self.ap, self.hil
        present = (SENSORS | CONTROL_BITS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK
                   | M.MAV_SYS_STATUS_GEOFENCE)
        if self._flow_seen:
            present |= M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
        enabled = present if ap.state != FlightState.DISARMED else present & ~CONTROL_BITS
        if ap.est is None or ap.est.z_m < QUIET_ALT_M:  # the flow below its range (on the ground): not in use, so
            enabled &= ~M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW  # not "enabled and unhealthy" (QGC: all sensors healthy)
        health = CONTROL_BITS | M.MAV_SYS_STATUS_GEOFENCE  # the fence is enforced on every command
        fresh = t_us - SENSOR_FRESH_US
        if not self._stalled and ap.est is not None:
            health |= M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS
            seen = self._seen_us
            if seen["mag"] >= fresh:
                health |= M.MAV_SYS_STATUS_SENSOR_3D_MAG
            if seen["baro"] >= fresh:
                health |= M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            if seen["sonar"] >= fresh:
                health |= M.MAV_SYS_STATUS_SENSOR_LASER_POSITION
            if seen["flow"] >= fresh:
                health |= M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
            # a sensor that delivers only NaN, absurd or rejected samples is present but not healthy (health.py);
            # sonar and flow below their range are expected to be lost and stay as they are
            lost = ap.health.lost
            if lost[IMU]:
                health &= ~(M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                            | M.MAV_SYS_STATUS_AHRS)
            if lost[BARO]:
                health &= ~M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            if lost[MAG]:
                health &= ~M.MAV_SYS_STATUS_SENSOR_3D_MAG
            if ap.est.z_m >= QUIET_ALT_M:
                if lost[SONAR]:
                    health &= ~M.MAV_SYS_STATUS_SENSOR_LASER_POSITION
                if lost[FLOW]:
                    health &= ~M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
            if ap.armed or ap.deny_arm() is None:
                health |= M.MAV_SYS_STATUS_PREARM_CHECK
        hrx, grx, hst = hil.rx, self.rx, hil.stats
        lost = hst.lost + hst.out_of_order
        hk, gk = kernel_drops(hil.sock), kernel_drops(self.sock)  # receive buffer overflows (a file read, 1 Hz)
        hil_drop = hrx.bad_frames + hrx.foreign_frames + getattr(hst, "strangers", 0) + hk
        gcs_bad = grx.bad_frames + gk
        bad = hil_drop + gcs_bad + grx.foreign_frames
        got = hrx.datagrams + getattr(hst, "strangers", 0) + hk + grx.datagrams + gk + lost
        d_bad, d_got = bad + lost - self._drop_prev[0], got - self._drop_prev[1]
        self._drop_prev = (bad + lost, got)
        drop = min(10000, int(10000 * d_bad / d_got)) if d_got > 0 else 0
        ts = self.tick_stats
        load = min(1000, int(1000 * ts.take_window_max() / ts.period_s)) if ts is not None else 0
        c = 0xFFFF
        return [self._pack(self.mav.sys_status_encode(
            present, enabled, health, load, 0xFFFF, -1, -1, drop, min(bad, c), min(hil_drop, c),
            min(lost, c), min(gcs_bad, c), min(grx.foreign_frames, c)))]

    def _attitude(self, t_us: int) -> list[bytes]:
        est = self.ap.est
        if est is None:
            return []
        return [self._pack(self.mav.attitude_encode(t_us // 1000, est.phi_rad, est.theta_rad, est.psi_rad,
                                                    est.p_rad_s, est.q_rad_s, est.r_rad_s))]

    def _attitude_quaternion(self, t_us: int) -> list[bytes]:
        est = self.ap.est
        if est is None:
            return []
        q = euler_to_quaternion(est.phi_rad, est.theta_rad, est.psi_rad)
        return [self._pack(self.mav.attitude_quaternion_encode(t_us // 1000, *q, est.p_rad_s, est.q_rad_s,
                                                               est.r_rad_s))]

    def _horizontal(self) -> tuple[float, float, float, float]:
        """(x, y, vx, vy) NED from the estimator where it has them, else 0."""
        x = y = vx = vy = 0.0
        estimator = self.ap.estimator
        try:
            pos = getattr(estimator, "position_ned", None)
            if pos is not None:
                x, y = float(pos[0]), float(pos[1])
            vel = getattr(estimator, "velocity_ned", None)
            if vel is not None:
                vx, vy = float(vel[0]), float(vel[1])
        except Exception:  # noqa: BLE001 - an estimator without usable horizontal state
            return 0.0, 0.0, 0.0, 0.0
        if not _finite(x, y, vx, vy):
            return 0.0, 0.0, 0.0, 0.0
        return x, y, vx, vy

    def _local_position(self, t_us: int) -> list[bytes]:
        est = self.ap.est
        if est is None:
            return []
        x, y, vx, vy = self._horizontal()
        return [self._pack(self.mav.local_position_ned_encode(t_us // 1000, x, y, -est.z_m, vx, vy,
                                                              -est.vz_m_s))]

    def _global_position(self, t_us: int) -> list[bytes]:
        est = self.ap.est
        if est is None:
            return []
        x, y, vx, vy = self._horizontal()
        lat0, lon0, alt0 = self.home
        lat = lat0 + math.degrees(x / EARTH_RADIUS_M)
        lon = lon0 + math.degrees(y / (EARTH_RADIUS_M * max(1e-6, math.cos(math.radians(lat0)))))
        hdg = int(round(math.degrees(est.psi_rad) * 100.0)) % 36000

        def cm(v: float) -> int:
            return max(-32768, min(32767, int(round(v * 100.0))))

        return [self._pack(self.mav.global_position_int_encode(
            t_us // 1000, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 + est.z_m) * 1000.0)),
            int(round(est.z_m * 1000.0)), cm(vx), cm(vy), cm(-est.vz_m_s), hdg))]

    def _altitude(self, t_us: int) -> list[bytes]:
        est = self.ap.est
        if est is None:
            return []
        amsl = self.home[2] + est.z_m
        return [self._pack(self.mav.altitude_encode(t_us, amsl, amsl, est.z_m, est.z_m, self.home[2],
                                                    est.z_m))]

    def _extended_sys_state(self, t_us: int) -> list[bytes]:
        return [self._pack(self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED,
                                                              LANDED_STATE[self.ap.state]))]

    def _servo_output(self, t_us: int) -> list[bytes]:
        pwm = [int(1000 + 1000 * m) for m in self.ap.motors_norm] + [0] * 12
        return [self._pack(self.mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm[:8], *pwm[8:16]))]

    def _named_values(self, t_us: int) -> list[bytes]:
        out = self.ap.out
        mav = self.mav
        t_ms = t_us // 1000
        msgs = []
        for prefix, values in (("PI", out.gain), ("S", out.s), ("D1", out.delta1), ("DU", out.du)):
            for tag, v in zip(CHANNEL_TAGS, values, strict=True):
                msgs.append(pack(mav, mav.named_value_float_encode(t_ms, f"{prefix}_{tag}".encode(), v)))
        return msgs

    def _home_position(self, t_us: int) -> list[bytes]:
        lat, lon, alt = self.home
        return [self._pack(self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                         int(round(alt * 1000.0)), 0.0, 0.0, 0.0,
                                                         [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, t_us))]

    def _vfr_hud(self, t_us: int) -> list[bytes]:
        """QGroundControl's ground speed, climb rate and throttle come only from VFR_HUD (airspeed: no sensor, ground
        speed in still air)."""
        est = self.ap.est
        if est is None:
            return []
        _, _, vx, vy = self._horizontal()
        gs = math.hypot(vx, vy)
        hdg = int(round(math.degrees(est.psi_rad))) % 360
        thr = int(round(100.0 * sum(self.ap.motors_norm) / 4.0))
        return [self._pack(self.mav.vfr_hud_encode(gs, gs, hdg, max(0, min(100, thr)), self.home[2] + est.z_m,
                                                   est.vz_m_s))]

    def _protocol_version(self, t_us: int) -> list[bytes]:
        return [self._pack(MAVLink_protocol_version_message(200, 100, 200, bytes(8), bytes(8)))]

    def _autopilot_version(self, t_us: int) -> list[bytes]:
        return [self._pack(self.mav.autopilot_version_encode(
            CAPABILITIES, self._version_word, 0, 0, 0, list(b"asmclink"), [0] * 8, [0] * 8, 0, 0,
            UID_PREFIX | self.sysid, list(b"asmc-link-sysid" + bytes([self.sysid, 0, 0]))))]

    def _target(self) -> tuple[float, float, float, float, float]:
        """(altitude, climb rate, roll, pitch, yaw) the controller is flying to: the reference in the air."""
        ap = self.ap
        if ap.state in (FlightState.DISARMED, FlightState.ARMED):
            a, r, p, y = ap.setpoint
            return a, 0.0, r, p, y
        ref = ap.ref
        return ref.z[0], ref.z[1], ref.phi[0], ref.theta[0], ref.psi[0]

    def _position_target(self, t_us: int, target=None) -> list[bytes]:
        a, v, _, _, y = target or self._target()
        return [self._pack(self.mav.position_target_local_ned_encode(
            t_us // 1000, M.MAV_FRAME_LOCAL_NED, TARGET_POS_MASK, 0.0, 0.0, -a, 0.0, 0.0, -v, 0.0, 0.0, 0.0, y,
            0.0))]

    def _attitude_target(self, t_us: int, target=None) -> list[bytes]:
        _, _, r, p, y = target or self._target()
        return [self._pack(self.mav.attitude_target_encode(t_us // 1000, TARGET_ATT_MASK,
                                                           euler_to_quaternion(r, p, y), 0.0, 0.0, 0.0, 0.0))]

    # ---- the control loop's hooks --------------------------------------------------------------------
    def on_tick(self, step) -> None:
        """After each control step: failsafe, events, telemetry that is due, and now and then the socket."""
        t_us = step.time_usec
        self._t_us = t_us
        self._stalled = False
        if step.mag is not None:
            self._seen_us["mag"] = t_us
        if step.pressure_pa is not None:
            self._seen_us["baro"] = t_us
        if step.sonar is not None:
            self._seen_us["sonar"] = t_us
        flow = getattr(step, "flow", None)
        if flow is not None:
            self._flow_seen = True
            if flow[2] > 0:
                self._seen_us["flow"] = t_us
        ap = self.ap
        if self._fs_armed and not self._fs_tripped and t_us - self._gcs_hb_us >= self._timeout_us \
                and ap.state in FLYING_STATES:
            self._check_failsafe()
        if ap.state in FLYING_STATES and ap.est is not None \
                and ap.est.z_m > self.settings.max_altitude_m + self.settings.fence_margin_m:
            self._fence_breach(ap.est.z_m)
        elif self._fence_breached and ap.state not in FLYING_STATES:
            self._fence_breached = False
        if ap.state is not self._last_state or ap.events:
            self._flush()
        if t_us >= self._next_us:
            self._emit_due(t_us)
        self._n += 1
        if self._n % self._poll_every == 0 or self._backlog:
            self.poll()
            if time.monotonic() - self._wall_hb >= 1.0:  # lockstep slower than real time: keep GCS links up
                self._send(self._heartbeat(t_us)[0])

    def _emit_due(self, t_us: int) -> None:
        bufs = []
        nxt = None
        builders = self._builders
        for mid, interval in self.intervals_us.items():
            if interval <= 0:
                continue
            due = self._due_us[mid]
            if t_us >= due:
                bufs.extend(builders[mid](t_us))
                due = max(due + interval, t_us + 1) if due else t_us + interval
                self._due_us[mid] = due
            nxt = due if nxt is None or due < nxt else nxt
        self._next_us = nxt if nxt is not None else t_us + 1_000_000
        for b in bufs:
            self._send(b)

    def idle(self, wall_s: float) -> None:
        """No sensor steps: keep HEARTBEAT and SYS_STATUS alive on the wall clock and serve requests."""
        self._stalled = True
        if wall_s - self._wall_hb >= 1.0:
            self._send(self._heartbeat(self._t_us)[0])
        if wall_s - self._wall_sys >= 1.0:
            self._wall_sys = wall_s
            self._send(self._sys_status(self._t_us)[0])
        self.poll(IDLE_POLL_MAX_DATAGRAMS, IDLE_POLL_BUDGET_S)

    def _flush(self) -> None:
        """Flight-state change and autopilot events out now."""
        ap = self.ap
        st = ap.state
        if st is not self._last_state:
            was = self._last_state
            self._last_state = st
            t = self._t_us
            self._send(self._heartbeat(t)[0])
            self._send(self._extended_sys_state(t)[0])
            if was == FlightState.DISARMED:
                self._send(self._home_position(t)[0])
                if not self.settings.require_gcs_heartbeat and not self._gcs_hb_seen:
                    self._fs_armed = True
                    self._gcs_hb_us = t
                    self._gcs_hb_wall = time.monotonic()
        if ap.events:
            events = list(ap.events)
            ap.events.clear()
            for e in events:
                sev = (M.MAV_SEVERITY_CRITICAL if e.startswith("Failsafe") or "failsafe" in e else
                       M.MAV_SEVERITY_WARNING if e.endswith((" lost", " invalid")) else M.MAV_SEVERITY_INFO)
                self.statustext(e, sev)

    def _fence_breach(self, z_m: float) -> None:
        """The estimate left the altitude geofence while flying (a push the controller could not hold): land, or
        with FS_FENCE_ACTION none say so once per flight."""
        if self._fence_breached:
            return
        self._fence_breached = True
        s = self.settings
        what = f"Fence breach {z_m:.2f} m > {s.max_altitude_m + s.fence_margin_m:.2f} m"  # one STATUSTEXT
        if s.fence_action == "land":
            self.statustext(f"{what}: failsafe land", M.MAV_SEVERITY_CRITICAL)
            self.ap.land(failsafe=True)
        else:
            self.statustext(f"{what} (action none)", M.MAV_SEVERITY_WARNING)

    def _check_failsafe(self) -> None:
        wall = time.monotonic()
        if wall - self._gcs_hb_wall < FAILSAFE_MIN_WALL_S:
            return
        self._fs_tripped = True
        lost_s = (self._t_us - self._gcs_hb_us) * 1e-6
        if self.settings.failsafe_action == "land":
            self.statustext(f"GCS lost for {lost_s:.1f} s: failsafe land", M.MAV_SEVERITY_CRITICAL)
            self.ap.land(failsafe=True)
        else:
            self.statustext(f"GCS lost for {lost_s:.1f} s (failsafe action none)", M.MAV_SEVERITY_WARNING)

    # ---- input ---------------------------------------------------------------------------------------
    def poll(self, max_datagrams: int = POLL_MAX_DATAGRAMS, budget_s: float = POLL_BUDGET_S) -> None:
        """Serve what ground stations sent, bounded (module docstring); the rest waits for the next read."""
        end = time.perf_counter() + budget_s
        self._backlog = False
        for n in range(max_datagrams + 1):
            if n == max_datagrams or (n and time.perf_counter() > end):
                self.poll_deferred += 1  # (counted even if the socket happens to be empty now)
                self._backlog = True
                break
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            msgs = parse_datagram(self.mav, data, self.rx)
            if msgs and addr not in self.dests and addr not in self.peers:
                self.peers.append(addr)
                if len(self.peers) > MAX_PEERS:
                    self.peers.pop(0)
            for m in msgs:
                self.handle(m, addr)
        if self._echo_target is not None:
            self._send_echo()
        if self._param_queue:
            self._stream_params()
        ap = self.ap
        if ap.state is not self._last_state or ap.events:
            self._flush()

    def handle(self, msg, addr) -> None:
        """One incoming message from a ground station (commands, setpoints, parameters, ...)."""
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == GCS_COMPONENT:
            return  # our own frames echoed back
        h = self._handlers.get(msg.get_type())
        if h is not None:
            h(msg, addr)

    def _for_us(self, target_system: int, target_component: int | None = 0) -> bool:
        if target_system in (0, self.sysid) and target_component in (0, GCS_COMPONENT, None):
            return True
        self.rx.foreign_frames += 1
        return False

    def _on_heartbeat(self, m, addr) -> None:
        if m.type != M.MAV_TYPE_GCS:
            return
        self.gcs_heartbeats += 1
        self._gcs_hb_seen = True
        self._gcs_hb_us = self._t_us
        self._gcs_hb_wall = time.monotonic()
        self._fs_armed = True
        self._fs_tripped = False

    # ---- commands ------------------------------------------------------------------------------------
    def _on_command_long(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            self.foreign_commands += 1
            return
        params = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
        self._command("long", m, m.command, params, None, m.confirmation > 0)

    def _on_command_int(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            self.foreign_commands += 1
            return
        params = (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
        self._command("int", m, m.command, params, m.frame, True)

    def _command(self, kind: str, m, command: int, params, frame, may_repeat: bool) -> None:
        src = (m.get_srcSystem(), m.get_srcComponent())
        key_params = struct.pack("<7f", *params) + bytes([frame or 0])
        now = time.monotonic()
        last = self._last_cmd.get(src)
        if may_repeat and last is not None and last[0] == kind and last[1] == command and last[2] == key_params \
                and now - last[4] < DUP_WINDOW_S:
            self.duplicate_commands += 1
            self._send(last[3])
            return
        result, reason, after = self._execute(command, params, frame)
        ack = self._pack(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))
        self._last_cmd[src] = (kind, command, key_params, ack, now)
        self._send(ack)
        for b in after:
            self._send(b)
        if result != M.MAV_RESULT_ACCEPTED:
            what = COMMAND_NAMES.get(command, f"Command {command}")
            if result == M.MAV_RESULT_UNSUPPORTED:
                self.statustext(reason or f"{what}: unsupported", M.MAV_SEVERITY_INFO)
            else:  # a message we do not have: INFO, as QGroundControl asks for several on every connect and reads
                # texts of NOTICE and above aloud
                sev = M.MAV_SEVERITY_INFO if command == M.MAV_CMD_REQUEST_MESSAGE else M.MAV_SEVERITY_WARNING
                self.statustext(f"{what} denied: {reason}" if reason else f"{what} denied", sev)
        self._flush()

    def _execute(self, command: int, p, frame) -> tuple[int, str | None, list[bytes]]:
        """(MAV_RESULT, reason, messages to send after the ACK)."""
        ACC, DEN = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return self._arm()
            if p[0] == 0.0:
                return self._disarm(p[1] == FORCE_DISARM_MAGIC)
            return DEN, "param1 must be 1 (arm) or 0 (disarm)", []
        if command == M.MAV_CMD_NAV_TAKEOFF:
            alt = p[6]
            if frame is not None and not _nan(alt):
                if frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
                    alt = alt - self.home[2]
                elif frame not in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                    return DEN, f"frame {frame} unsupported", []
            return self._takeoff(alt)
        if command == M.MAV_CMD_NAV_LAND:
            return self._land()
        if command == M.MAV_CMD_MISSION_START:
            return self._mission_start()
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._set_mode(p[0], p[1], p[2])
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(p[0], p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self._get_interval(p[0])
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(p[0], p[1])
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return ACC, None, self._autopilot_version(self._t_us)
        if command == M.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            return ACC, None, self._protocol_version(self._t_us)
        if command == M.MAV_CMD_GET_HOME_POSITION:
            return ACC, None, self._home_position(self._t_us)
        return M.MAV_RESULT_UNSUPPORTED, f"Command {command} unsupported", []

    def _arm(self):
        ap = self.ap
        if ap.armed:
            return M.MAV_RESULT_ACCEPTED, None, []
        reason = ap.deny_arm()
        if reason is not None:
            res = M.MAV_RESULT_TEMPORARILY_REJECTED if ap.est is None else M.MAV_RESULT_DENIED
            return res, reason, []
        ap.arm()
        return M.MAV_RESULT_ACCEPTED, None, []

    def _disarm(self, force: bool):
        ap = self.ap
        if not ap.armed:
            return M.MAV_RESULT_ACCEPTED, None, []
        reason = ap.deny_disarm(force)
        if reason is not None:
            return M.MAV_RESULT_DENIED, reason, []
        flying = ap.state not in (FlightState.DISARMED, FlightState.ARMED)
        ap.disarm()
        if flying:
            ap.events.append("Disarmed in flight (forced)")
        return M.MAV_RESULT_ACCEPTED, None, []

    def _fence_problem(self, alt: float) -> str | None:
        s = self.settings
        if not _finite(alt):
            return "altitude not a finite number"
        if not s.min_altitude_m <= alt <= s.max_altitude_m:
            return f"{alt:.2f} m outside geofence [{s.min_altitude_m:g}, {s.max_altitude_m:g}] m"
        return None

    def _takeoff(self, alt):
        if _nan(alt):
            alt = self.settings.takeoff_altitude_m
        reason = self.ap.deny_takeoff() or self._fence_problem(alt)
        if reason is not None:
            res = M.MAV_RESULT_TEMPORARILY_REJECTED if reason == "no sensor data yet" else M.MAV_RESULT_DENIED
            return res, reason, []
        self.ap.takeoff(float(alt))
        return M.MAV_RESULT_ACCEPTED, None, []

    def _land(self):
        ap = self.ap
        if ap.state in (FlightState.LANDING, FlightState.FAILSAFE):
            return M.MAV_RESULT_ACCEPTED, None, []
        reason = ap.deny_land()
        if reason is not None:
            return M.MAV_RESULT_DENIED, reason, []
        ap.land()
        return M.MAV_RESULT_ACCEPTED, None, []

    def _mission_start(self):
        reason = self.ap.deny_mission_start()
        if reason is None and self._mission_zmax > self.settings.max_altitude_m:
            reason = f"scenario reaches {self._mission_zmax:g} m > geofence {self.settings.max_altitude_m:g} m"
        if reason is not None:
            return M.MAV_RESULT_DENIED, reason, []
        self.ap.mission_start()
        return M.MAV_RESULT_ACCEPTED, None, []

    def _set_mode(self, base, custom, sub):
        DEN = M.MAV_RESULT_DENIED
        if not _finite(base) or not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DEN, "only custom modes (param1 bit 0)", []
        if not _finite(custom) or custom != int(custom) or int(custom) not in FlightState._value2member_map_:
            return DEN, f"unknown custom mode {custom:g}", []
        if _finite(sub) and sub != 0:
            return DEN, "no sub modes", []
        mode = FlightState(int(custom))
        ap = self.ap
        if mode == ap.state:
            return M.MAV_RESULT_ACCEPTED, None, []
        if mode == FlightState.DISARMED:
            return self._disarm(False)
        if mode == FlightState.ARMED:
            if ap.state != FlightState.DISARMED:
                return DEN, f"{ap.state.name} -> ARMED: land first", []
            return self._arm()
        if mode == FlightState.TAKEOFF:
            return self._takeoff(self.settings.takeoff_altitude_m)
        if mode == FlightState.FLYING:
            reason = ap.deny_hold()
            if reason is not None:
                return DEN, reason, []
            ap.hold()
            return M.MAV_RESULT_ACCEPTED, None, []
        if mode == FlightState.MISSION:
            return self._mission_start()
        if mode == FlightState.LANDING:
            return self._land()
        return DEN, f"{mode.name} cannot be commanded", []

    def _set_interval(self, mid, interval):
        DEN = M.MAV_RESULT_DENIED
        if not _finite(mid) or int(mid) not in self._builders:
            return DEN, f"message {mid:g} not available", []
        mid = int(mid)
        if not _finite(interval) or (interval < 0 and interval != -1):
            return DEN, "interval must be -1, 0 or > 0 us", []
        if interval == -1:
            self.intervals_us[mid] = 0
        elif interval == 0:
            self.intervals_us[mid] = DEFAULT_INTERVALS_US[mid]
        else:
            self.intervals_us[mid] = max(1, int(interval))
        self._due_us[mid] = 0
        self._next_us = 0
        return M.MAV_RESULT_ACCEPTED, None, []

    def _interval_msg(self, mid: int) -> bytes:
        if mid not in self._builders:
            iv = 0
        else:
            iv = self.intervals_us[mid] or -1
        return self._pack(self.mav.message_interval_encode(mid & 0xFFFF, iv))

    def _get_interval(self, mid):
        if not _finite(mid) or mid < 0:
            return M.MAV_RESULT_DENIED, "bad message id", []
        return M.MAV_RESULT_ACCEPTED, None, [self._interval_msg(int(mid))]

    def _request_message(self, mid, p2):
        if not _finite(mid) or mid < 0:
            return M.MAV_RESULT_DENIED, "bad message id", []
        mid = int(mid)
        if mid == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL and _finite(p2):
            return M.MAV_RESULT_ACCEPTED, None, [self._interval_msg(int(p2))]
        b = self._builders.get(mid)
        if b is None:
            return M.MAV_RESULT_DENIED, f"message {mid} not available", []
        msgs = b(self._t_us)
        if not msgs:
            return M.MAV_RESULT_TEMPORARILY_REJECTED, f"message {mid}: no estimate yet", []
        return M.MAV_RESULT_ACCEPTED, None, msgs

    # ---- setpoints -----------------------------------------------------------------------------------
    def _reject_setpoint(self, reason: str) -> None:
        now = time.monotonic()
        if now - self._setpoint_texts.get(reason, -1e9) >= SETPOINT_TEXT_GAP_S:
            self._setpoint_texts[reason] = now
            self.statustext(f"Setpoint rejected: {reason}", M.MAV_SEVERITY_WARNING)

    def _base_setpoint(self) -> tuple[float, float, float, float]:
        ap = self.ap
        if ap.state == FlightState.MISSION:
            r = ap.ref
            return r.z[0], r.phi[0], r.theta[0], r.psi[0]
        return ap.setpoint

    def _apply_setpoint(self, alt, roll, pitch, yaw) -> None:
        s = self.settings
        reason = self.ap.deny_setpoint()
        if reason is None:
            reason = self._fence_problem(alt)
        if reason is None and not _finite(roll, pitch, yaw):
            reason = "attitude not finite"
        if reason is None and (abs(roll) > s.max_tilt_rad or abs(pitch) > s.max_tilt_rad):
            reason = f"tilt ({roll:.2f}, {pitch:.2f}) rad beyond {s.max_tilt_rad:g}"
        if reason is None and not -math.pi <= yaw <= math.pi:
            reason = f"yaw {yaw:.2f} rad outside [-pi, pi]"
        if reason is not None:
            self._reject_setpoint(reason)
            return
        self.ap.set_setpoint(float(alt), float(roll), float(pitch), float(yaw))
        self._flush()
        # the echo (MAVLink has no ACK for setpoints): sent at the end of this read, once for the last target
        # accepted in it, so a burst of setpoints costs one echo, not one each
        self._echo_target = (float(alt), 0.0, float(roll), float(pitch), float(yaw))

    def _send_echo(self) -> None:
        target, self._echo_target = self._echo_target, None
        for b in self._position_target(self._t_us, target) + self._attitude_target(self._t_us, target):
            self._send(b)

    def _on_attitude_target(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        if m.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            return
        e = quaternion_to_euler(list(m.q))
        if e is None:
            self._reject_setpoint("quaternion not usable")
            return
        alt = self._base_setpoint()[0]
        self._apply_setpoint(alt, *e)

    def _on_position_target(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        if m.coordinate_frame != M.MAV_FRAME_LOCAL_NED:
            self._reject_setpoint(f"frame {m.coordinate_frame} unsupported (use LOCAL_NED)")
            return
        mask = m.type_mask
        use_z = not mask & M.POSITION_TARGET_TYPEMASK_Z_IGNORE
        use_yaw = not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        if not use_z and not use_yaw:
            return
        alt, roll, pitch, yaw = self._base_setpoint()
        if use_z:
            if not _finite(m.z):
                self._reject_setpoint("z not finite")
                return
            alt = -m.z
        if use_yaw:
            yaw = m.yaw
        self._apply_setpoint(alt, roll, pitch, yaw)

    # ---- parameters ----------------------------------------------------------------------------------
    def _param_value(self, index: int) -> bytes:
        p = self.params
        return self._pack(self.mav.param_value_encode(p.name_at(index).encode(), p.value_at(index),
                                                      M.MAV_PARAM_TYPE_REAL32, len(p), index))

    def _on_param_request_list(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._param_queue = deque(range(len(self.params)))
        self._stream_params()

    def _stream_params(self) -> None:
        now = time.monotonic()
        if now - self._param_wall < PARAM_GAP_S:
            return
        self._param_wall = now
        q = self._param_queue
        for _ in range(PARAM_BURST):
            if not q:
                break
            self._send(self._param_value(q.popleft()))

    def _lookup(self, param_id, index: int) -> int | None:
        if index is not None and index >= 0:
            return index if index < len(self.params) else None
        name = param_id.decode("ascii", "replace") if isinstance(param_id, bytes) else str(param_id)
        return self.params.index_of(name.rstrip("\x00"))

    def _on_param_request_read(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        i = self._lookup(m.param_id, m.param_index)
        if i is None:
            what = m.param_id if m.param_index < 0 else f"#{m.param_index}"
            self.statustext(f"Unknown parameter {what}", M.MAV_SEVERITY_WARNING)
            return
        self._send(self._param_value(i))

    def _on_param_set(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        i = self._lookup(m.param_id, -1)
        if i is None:
            self.statustext(f"Unknown parameter {m.param_id}", M.MAV_SEVERITY_WARNING)
            return
        reason = self.params.set_at(i, m.param_value)
        self._send(self._param_value(i))
        if reason is not None:
            self.statustext(f"{self.params.name_at(i)} unchanged: {reason}", M.MAV_SEVERITY_WARNING)

    # ---- the rest of a standard connection sequence --------------------------------------------------
    def _on_ping(self, m, addr) -> None:
        if m.target_system == 0 and m.target_component == 0:
            self._send(self._pack(self.mav.ping_encode(m.time_usec, m.seq, m.get_srcSystem(),
                                                       m.get_srcComponent())))

    def _on_timesync(self, m, addr) -> None:
        if m.tc1 == 0:
            self._send(self._pack(self.mav.timesync_encode(time.monotonic_ns(), m.ts1)))

    def _on_mission_request_list(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._send(self._pack(self.mav.mission_count_encode(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                            getattr(m, "mission_type", 0))))

    def _on_mission_count(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._send(self._pack(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                          M.MAV_MISSION_UNSUPPORTED,
                                                          getattr(m, "mission_type", 0))))
        self.statustext("Mission upload unsupported: MISSION_START flies the scenario", M.MAV_SEVERITY_INFO)

    def _on_mission_clear_all(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        self._send(self._pack(self.mav.mission_ack_encode(m.get_srcSystem(), m.get_srcComponent(),
                                                          M.MAV_MISSION_ACCEPTED,
                                                          getattr(m, "mission_type", 0))))

    def _on_ftp(self, m, addr) -> None:
        if not self._for_us(m.target_system, m.target_component):
            return
        req = bytes(m.payload)
        if len(req) < 12:
            return
        seq, session, opcode = struct.unpack_from("<HBB", req, 0)
        err = 10 if opcode == 4 else 7  # FileNotFound for OpenFileRO, else UnknownCommand
        payload = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, 129, 1, opcode, 0, 0, 0) + bytes([err])
        payload += bytes(251 - len(payload))
        self._send(self._pack(self.mav.file_transfer_protocol_encode(0, m.get_srcSystem(),
                                                                     m.get_srcComponent(), list(payload))))

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
