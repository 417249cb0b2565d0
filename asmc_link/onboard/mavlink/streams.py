"""Telemetry streams (PX4's mavlink_messages: one function per message): what each message carries, its default
rate, and the scheduling on vehicle time that MAV_CMD_SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL /
REQUEST_MESSAGE change or use. Every message is built from the autopilot's read-only `VehicleStatus`.

Default intervals (vehicle time): HEARTBEAT, SYS_STATUS and BATTERY_STATUS 1 Hz, ATTITUDE and ATTITUDE_QUATERNION 50 Hz,
LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ALTITUDE, VFR_HUD, SERVO_OUTPUT_RAW, NAMED_VALUE_FLOAT 10 Hz (16 per
burst: PI_<CH>, S_<CH>, D1_<CH>, DU_<CH> for CH in Z PHI THE PSI: adaptive gain Pi, sliding variable s, auxiliary
state delta1, saturation excess Delta u), EXTENDED_SYS_STATE 2 Hz, HOME_POSITION 0.5 Hz (as PX4 streams it:
MAVSDK's telemetry.home() reports only HOME_POSITIONs that arrive after it is asked, and MAVSDK stops requesting
one once it has a home, so goto.py's `async for ... in drone.telemetry.home()` waited for ever on a vehicle that
sent it only on request); AUTOPILOT_VERSION, PROTOCOL_VERSION, POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET on
request (or with an interval).

SYS_STATUS errors: errors_comm = frames dropped on both links (bad, foreign, from a stranger, by the kernel);
errors_count1 HIL frames dropped (bad, from another system id, datagrams from an address other than the
simulator's, datagrams the kernel dropped with the receive buffer full), errors_count2 HIL steps lost or out of
order, errors_count3 GCS frames dropped or ignored (bad, signing rejections included; kernel, buffer full; frames
for other systems), errors_count4 the onboard faults that never stop the vehicle: telemetry frames clamped or
dropped (`encode_clamped` + `encode_dropped`, below) plus onboard-log write failures (the log's `log_errors`);
MAV_SYS_STATUS_LOGGING is present and enabled while the controller keeps an onboard log, and healthy until a write
of it fails (which of the two errors_count4 counts: the LOGGING health bit; both say themselves once by
STATUSTEXT); each count saturates at 65535; drop_rate_comm = dropped / received over the last SYS_STATUS period,
in 1/100 %; load = the longest control-loop iteration since the last SYS_STATUS over the control period, in 1/10 %.
Ready to fly (QGC) = PREARM_CHECK enabled and healthy, and every enabled sensor healthy: the optical flow is not enabled
below its range (autopilot.QUIET_ALT_M), where it has nothing to measure.

Battery (the onboard monitor, asmc_link/onboard/battery.py): BATTERY_STATUS at 1 Hz (id 0, MAV_BATTERY_TYPE_LIPO,
cell 1 = the filtered voltage in mV and the other cells UINT16_MAX, current in cA, consumed mAh, remaining %,
time_remaining s, charge_state OK / LOW / CRITICAL; temperature unknown: INT16_MAX; energy unknown: -1), the
message MAVSDK's telemetry.battery() and QGC read; SYS_STATUS voltage_battery (mV), current_battery (cA) and
battery_remaining (%) the same values (MAVSDK falls back to them without BATTERY_STATUS), and
MAV_SYS_STATUS_SENSOR_BATTERY present and enabled, healthy unless critical. Before the first battery sample (no
simulated battery): MAVLink's unknown markers (UINT16_MAX, -1, -1) and no BATTERY_STATUS.

Unencodable values never raise (a gain of 1e9 drove s_z to -7.7e5 and beyond float32, a NaN reached an integer
field): every streamed frame is packed through `Streams.pack_safe`, which on OverflowError / struct.error clamps
float fields to +-FLT_MAX and integer fields to their type's range and packs again (`encode_clamped`); a builder
that cannot make its message at all (NaN into an integer) drops that message (`encode_dropped`). Both are counted
in the controller's stats line and said once per message by a STATUSTEXT warning ("Telemetry: ..."). The
integer conversions of SERVO_OUTPUT_RAW and VFR_HUD clamp themselves (NaN: the field's neutral value).

Rates are capped as PX4 caps them (MAV_CMD_SET_MESSAGE_INTERVAL is accepted, the interval granted may be longer):
no stream faster than MAX_STREAM_HZ (200 Hz, the default control rate: telemetry is built once per control step,
a shorter interval only repeats the same sample), and all streams together within TELEMETRY_BUDGET_FPS frames per
second of vehicle time (a NAMED_VALUE_FLOAT burst counts 16). The ACK is ACCEPTED with the granted interval in
result_param2 (us), followed by a MESSAGE_INTERVAL with it, and GET_MESSAGE_INTERVAL reports it.
"""

from __future__ import annotations

import math
import struct
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

from asmc_link.common.fastframe import pack_message
from asmc_link.common.geometry import ned_to_geodetic, quat_from_euler
from asmc_link.common.mavio import MAVLINK_MSG_ID_PROTOCOL_VERSION
from asmc_link.common.protocol import FlightState, base_mode, custom_mode
from asmc_link.onboard.autopilot import QUIET_ALT_M
from asmc_link.onboard.commander import ACCEPTED, DENIED, TEMPORARILY_REJECTED, Decision
from asmc_link.onboard.failsafe import finite
from asmc_link.onboard.health import BARO, FLOW, IMU, MAG, SONAR
from asmc_link.onboard.mavlink import services
from asmc_link.onboard.mavlink.port import M, Port
from asmc_link.onboard.status import VehicleStatus

CHANNEL_TAGS = ("Z", "PHI", "THE", "PSI")
Home = tuple[float, float, float]  # latitude_deg, longitude_deg, altitude_amsl_m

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
    M.MAVLINK_MSG_ID_BATTERY_STATUS: 1_000_000,
    M.MAVLINK_MSG_ID_HOME_POSITION: 2_000_000,  # PX4's 0.5 Hz (module docstring)
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: 0,
    MAVLINK_MSG_ID_PROTOCOL_VERSION: 0,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0,
}
# POSITION_TARGET_LOCAL_NED echo: z, vz and yaw used (x, y, vx, vy, accelerations, yaw rate ignored)
TARGET_POS_MASK = 0b101111011011
TARGET_ATT_MASK = 0b01000111  # attitude only: no body rates, no thrust
SENSOR_FRESH_US = 500_000
MAX_STREAM_HZ = 200.0
MIN_INTERVAL_US = int(1e6 / MAX_STREAM_HZ)
TELEMETRY_BUDGET_FPS = 1200.0  # frames/s of vehicle time, all streams: the defaults are ~314, 3.8x headroom
FRAMES_PER_MESSAGE = {M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 4 * 4}  # one message id, 16 frames a burst
FLT_MAX = 3.4028234663852886e38
Replies = Callable[[], list[bytes]]  # a command's answer after its COMMAND_ACK, packed when called


def no_replies() -> list[bytes]:
    return []


_INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767), "uint16_t": (0, 65535),
               "int32_t": (-(1 << 31), (1 << 31) - 1), "uint32_t": (0, (1 << 32) - 1),
               "int64_t": (-(1 << 63), (1 << 63) - 1), "uint64_t": (0, (1 << 64) - 1)}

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
Target = tuple[float, float, float, float, float]  # altitude, climb rate, roll, pitch, yaw


def clamp_int(v: float, lo: int, hi: int, nan: int) -> int:
    """round(v) within [lo, hi]; `nan` for NaN (an integer field cannot carry it)."""
    if v != v:
        return nan
    if v >= hi:
        return hi
    if v <= lo:
        return lo
    return int(round(v))


def _clamped_value(v: Any, ftype: str) -> Any:
    if isinstance(v, float):
        if ftype in ("float", "double"):
            return v if v != v or -FLT_MAX <= v <= FLT_MAX or ftype == "double" else math.copysign(FLT_MAX, v)
        lo, hi = _INT_RANGES.get(ftype, (0, 0))
        return clamp_int(v, lo, hi, 0)
    if isinstance(v, int) and ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        return min(hi, max(lo, v))
    if isinstance(v, int) and ftype == "float":
        return float(max(-FLT_MAX, min(FLT_MAX, v)))
    return v


def clamp_fields(msg: Any) -> None:
    """Every field of `msg` made encodable in place: floats within +-FLT_MAX (NaN stays: a float field carries
    it), integers within their type's range."""
    for name, ftype, n in zip(msg.fieldnames, msg.fieldtypes, msg.array_lengths, strict=True):
        v = getattr(msg, name)
        if n and isinstance(v, (list, tuple)):
            setattr(msg, name, [_clamped_value(x, ftype) for x in v])
        else:
            setattr(msg, name, _clamped_value(v, ftype))


# ---- one function per message ------------------------------------------------------------------------------
# ---- battery (BATTERY_STATUS, SYS_STATUS's battery fields) ------------------------------------------------------
CHARGE_STATE = (M.MAV_BATTERY_CHARGE_STATE_OK, M.MAV_BATTERY_CHARGE_STATE_LOW, M.MAV_BATTERY_CHARGE_STATE_CRITICAL)


def battery_status(mav: Any, st: VehicleStatus) -> list[Any]:
    """BATTERY_STATUS of the monitor's estimate ([] before its first sample)."""
    b = st.battery
    if b is None:
        return []
    cells = [clamp_int(b.voltage_v * 1000.0, 0, 65534, 0)] + [0xFFFF] * 9
    t_left = 0 if not math.isfinite(b.time_remaining_s) else clamp_int(b.time_remaining_s, 0, (1 << 31) - 1, 0)
    return [mav.battery_status_encode(
        0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 0x7FFF, cells,
        clamp_int(b.current_a * 100.0, -1, 32767, -1), clamp_int(b.consumed_mah, 0, (1 << 31) - 1, -1), -1,
        clamp_int(b.remaining * 100.0, 0, 100, -1), t_left, CHARGE_STATE[min(b.warning, 2)])]


def battery_sys_fields(st: VehicleStatus) -> tuple[int, int, int]:
    """SYS_STATUS (voltage_battery mV, current_battery cA, battery_remaining %), unknown markers without one."""
    b = st.battery
    if b is None:
        return 0xFFFF, -1, -1
    return (clamp_int(b.voltage_v * 1000.0, 0, 65534, 0xFFFF), clamp_int(b.current_a * 100.0, -1, 32767, -1),
            clamp_int(b.remaining * 100.0, 0, 100, -1))


def battery_bits(st: VehicleStatus, present: int, enabled: int, health: int) -> tuple[int, int, int]:
    """SYS_STATUS bits with MAV_SYS_STATUS_SENSOR_BATTERY: present and enabled with a battery reading, healthy
    unless the monitor says critical."""
    b = st.battery
    if b is None:
        return present, enabled, health
    bit = M.MAV_SYS_STATUS_SENSOR_BATTERY
    return present | bit, enabled | bit, (health | bit) if b.warning < 2 else (health & ~bit)


def heartbeat(mav: Any, st: VehicleStatus) -> Any:
    """The flight mode in PX4's layout (custom_mode main/sub, base_mode flags as PX4 sets them: protocol.MODES);
    MAV_STATE CRITICAL in a failsafe, ACTIVE armed, STANDBY disarmed."""
    s = st.state
    armed = s != FlightState.DISARMED
    if s == FlightState.FAILSAFE:
        status = M.MAV_STATE_CRITICAL
    elif armed:
        status = M.MAV_STATE_ACTIVE
    else:
        status = M.MAV_STATE_STANDBY
    return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, base_mode(st.mode, armed),
                                custom_mode(st.mode), status)


class SensorSeen:
    """Vehicle time each optional sensor last delivered a sample in a step the link saw (SYS_STATUS health)."""

    def __init__(self) -> None:
        self.seen_us = {"mag": -1, "baro": -1, "sonar": -1, "flow": -1}
        self.flow_present = False

    def on_step(self, step: Any) -> None:
        t_us, seen = step.time_usec, self.seen_us
        if step.mag is not None:
            seen["mag"] = t_us
        if step.pressure_pa is not None:
            seen["baro"] = t_us
        if step.sonar is not None:
            seen["sonar"] = t_us
        flow = getattr(step, "flow", None)
        if flow is not None:
            self.flow_present = True
            if flow[2] > 0:
                seen["flow"] = t_us


def sensor_bits(st: VehicleStatus, t_us: int, seen: SensorSeen, stalled: bool,
                prearm_ok: Callable[[], bool]) -> tuple[int, int, int]:
    """SYS_STATUS (present, enabled, health) bits."""
    present = (SENSORS | CONTROL_BITS | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK
               | M.MAV_SYS_STATUS_GEOFENCE)
    if seen.flow_present:
        present |= M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
    enabled = present if st.state != FlightState.DISARMED else present & ~CONTROL_BITS
    est = st.est
    if est is None or est.z_m < QUIET_ALT_M:  # the flow below its range (on the ground): not in use, so not
        enabled &= ~M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW  # "enabled and unhealthy" (QGC: all sensors healthy)
    health = CONTROL_BITS | M.MAV_SYS_STATUS_GEOFENCE  # the fence is enforced on every command
    fresh = t_us - SENSOR_FRESH_US
    if not stalled and est is not None:
        health |= M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS
        s = seen.seen_us
        if s["mag"] >= fresh:
            health |= M.MAV_SYS_STATUS_SENSOR_3D_MAG
        if s["baro"] >= fresh:
            health |= M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        if s["sonar"] >= fresh:
            health |= M.MAV_SYS_STATUS_SENSOR_LASER_POSITION
        if s["flow"] >= fresh:
            health |= M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
        # a sensor that delivers only NaN, absurd or rejected samples is present but not healthy (health.py);
        # sonar and flow below their range are expected to be lost and stay as they are
        lost = st.sensors_lost
        if lost[IMU]:
            health &= ~(M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_AHRS)
        if lost[BARO]:
            health &= ~M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        if lost[MAG]:
            health &= ~M.MAV_SYS_STATUS_SENSOR_3D_MAG
        if est.z_m >= QUIET_ALT_M:
            if lost[SONAR]:
                health &= ~M.MAV_SYS_STATUS_SENSOR_LASER_POSITION
            if lost[FLOW]:
                health &= ~M.MAV_SYS_STATUS_SENSOR_OPTICAL_FLOW
        if prearm_ok():
            health |= M.MAV_SYS_STATUS_PREARM_CHECK
    if st.position_ok:  # an absolute position (motion capture): MAVSDK's is_local/global_position_ok follow the GPS bit
        pos = M.MAV_SYS_STATUS_SENSOR_VISION_POSITION | M.MAV_SYS_STATUS_SENSOR_GPS
        present |= pos
        enabled |= pos
        health |= pos
    return present, enabled, health


class LinkCounts(NamedTuple):
    """Frame counts of both links for SYS_STATUS (cumulative)."""

    hil_drop: int  # HIL frames dropped: bad, foreign, strangers, kernel
    hil_lost: int  # HIL steps lost or out of order
    hil_got: int  # HIL datagrams received, strangers and kernel drops included
    gcs_bad: int  # GCS frames dropped: bad (signing included), kernel
    gcs_foreign: int  # GCS frames for other systems
    gcs_got: int  # GCS datagrams received, kernel drops included


def attitude(mav: Any, st: VehicleStatus, t_us: int) -> list[Any]:
    est = st.est
    if est is None:
        return []
    return [mav.attitude_encode(t_us // 1000, est.phi_rad, est.theta_rad, est.psi_rad, est.p_rad_s, est.q_rad_s,
                                est.r_rad_s)]


def attitude_quaternion(mav: Any, st: VehicleStatus, t_us: int) -> list[Any]:
    est = st.est
    if est is None:
        return []
    q = quat_from_euler(est.phi_rad, est.theta_rad, est.psi_rad)
    return [mav.attitude_quaternion_encode(t_us // 1000, *q, est.p_rad_s, est.q_rad_s, est.r_rad_s)]


def local_position(mav: Any, st: VehicleStatus, t_us: int) -> list[Any]:
    est = st.est
    if est is None:
        return []
    x, y, vx, vy = st.horizontal
    return [mav.local_position_ned_encode(t_us // 1000, x, y, -est.z_m, vx, vy, -est.vz_m_s)]


def _cm(v: float) -> int:
    return max(-32768, min(32767, int(round(v * 100.0))))


def global_position(mav: Any, st: VehicleStatus, t_us: int, home: Home) -> list[Any]:
    """lat/lon from home and the local position (never 0/0, or QGC ignores the position)."""
    est = st.est
    if est is None:
        return []
    x, y, vx, vy = st.horizontal
    lat0, lon0, alt0 = home
    lat, lon = ned_to_geodetic(x, y, lat0, lon0)
    hdg = int(round(math.degrees(est.psi_rad) * 100.0)) % 36000
    return [mav.global_position_int_encode(
        t_us // 1000, int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((alt0 + est.z_m) * 1000.0)),
        int(round(est.z_m * 1000.0)), _cm(vx), _cm(vy), _cm(-est.vz_m_s), hdg)]


def altitude(mav: Any, st: VehicleStatus, t_us: int, home: Home) -> list[Any]:
    est = st.est
    if est is None:
        return []
    amsl = home[2] + est.z_m
    return [mav.altitude_encode(t_us, amsl, amsl, est.z_m, est.z_m, home[2], est.z_m)]


def extended_sys_state(mav: Any, st: VehicleStatus) -> Any:
    return mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, LANDED_STATE[st.state])


def _pwm(m: float) -> int:
    v = 1000.0 + 1000.0 * m
    return int(v) if 0.0 <= v <= 65535.0 else (65535 if v > 65535.0 else 0)  # NaN and below: 0 (no output)


def servo_output(mav: Any, st: VehicleStatus, t_us: int) -> list[Any]:
    pwm = [_pwm(m) for m in st.motors_norm] + [0] * 12
    return [mav.servo_output_raw_encode(t_us & 0xFFFFFFFF, 0, *pwm[:8], *pwm[8:16])]


def named_values(mav: Any, st: VehicleStatus, t_us: int) -> list[Any]:
    out = st.out
    t_ms = t_us // 1000
    msgs = []
    for prefix, values in (("PI", out.gain), ("S", out.s), ("D1", out.delta1), ("DU", out.du)):
        for tag, v in zip(CHANNEL_TAGS, values, strict=True):
            msgs.append(mav.named_value_float_encode(t_ms, f"{prefix}_{tag}".encode(), v))
    return msgs


def vfr_hud(mav: Any, st: VehicleStatus, home: Home) -> list[Any]:
    """QGroundControl's ground speed, climb rate and throttle come only from VFR_HUD (airspeed: no sensor, ground
    speed in still air)."""
    est = st.est
    if est is None:
        return []
    _, _, vx, vy = st.horizontal
    gs = math.hypot(vx, vy)
    hdg = clamp_int(math.degrees(est.psi_rad) if abs(est.psi_rad) < 1e6 else 0.0, -(1 << 20), 1 << 20, 0) % 360
    thr = clamp_int(100.0 * sum(st.motors_norm) / 4.0, 0, 100, 0)
    return [mav.vfr_hud_encode(gs, gs, hdg, thr, home[2] + est.z_m, est.vz_m_s)]


def position_target(mav: Any, t_us: int, target: Target) -> Any:
    a, v, _, _, y = target
    return mav.position_target_local_ned_encode(t_us // 1000, M.MAV_FRAME_LOCAL_NED, TARGET_POS_MASK, 0.0, 0.0,
                                                -a, 0.0, 0.0, -v, 0.0, 0.0, 0.0, y, 0.0)


def attitude_target(mav: Any, t_us: int, target: Target) -> Any:
    _, _, r, p, y = target
    return mav.attitude_target_encode(t_us // 1000, TARGET_ATT_MASK, quat_from_euler(r, p, y), 0.0, 0.0, 0.0, 0.0)


# ---- the schedule ------------------------------------------------------------------------------------------
MAX_DATAGRAM_BYTES = 1400  # under a 1500-byte Ethernet MTU with IP and UDP headers: no fragments on a real network


def datagrams(frames: list[bytes], limit: int = MAX_DATAGRAM_BYTES) -> list[bytes]:
    """Frames sent together, in order, as few datagrams of at most ``limit`` bytes, split between frames (a
    frame longer than the limit goes alone). Every MAVLink parser reads a datagram as a byte stream."""
    out: list[bytes] = []
    cur: list[bytes] = []
    size = 0
    for f in frames:
        if cur and size + len(f) > limit:
            out.append(b"".join(cur))
            cur, size = [], 0
        cur.append(f)
        size += len(f)
    if cur:
        out.append(b"".join(cur))
    return out


class Streams:
    """Message intervals and the due times on vehicle time; builds any streamable message on request."""

    def __init__(self, port: Port, status: Callable[[], VehicleStatus], prearm_ok: Callable[[], bool],
                 counts: Callable[[], LinkCounts], home: Home, sysid: int) -> None:
        self.port = port
        self._status = status
        self._prearm_ok = prearm_ok
        self._counts = counts
        self.home = home
        self.sysid = sysid
        self.version_word = services.version_word()
        self.intervals_us = dict(DEFAULT_INTERVALS_US)
        self._due_us = {mid: 0 for mid in self.intervals_us}
        self.next_us = 0
        self.sensors = SensorSeen()
        self.stalled = True  # no sensor steps lately (the idle path): IMU and AHRS not healthy
        self.heartbeat_wall_s = 0.0  # wall time of the last HEARTBEAT built
        self.window_max_load: Callable[[], int] = lambda: 0  # SYS_STATUS load (the controller's tick timing)
        # the onboard log (the controller sets it): None without one, else (still writing, write failures)
        self.log_status: Callable[[], tuple[bool, int] | None] = lambda: None
        # to the bridge's link alone (None: to every link): LOCAL_POSITION_NED without a valid position
        self.send_onboard: Callable[[bytes], None] | None = None
        self._drop_prev = (0, 0)
        self.encode_clamped = 0  # frames packed after clamping a field (module docstring)
        self.encode_dropped = 0  # messages dropped: their builder could not make them
        self._encode_reported: set[int] = set()
        self.granted_us = 0  # the interval the last SET_MESSAGE_INTERVAL got (its ACK's result_param2)
        self.granted_mid = -1  # and its message
        mav, home_ = port.mav, home
        self._builders: dict[int, Callable[[VehicleStatus, int], list[Any]]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: lambda st, t: [self._sys_status(st, t)],
            M.MAVLINK_MSG_ID_ATTITUDE: lambda st, t: attitude(mav, st, t),
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: lambda st, t: attitude_quaternion(mav, st, t),
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: lambda st, t: local_position(mav, st, t),
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: lambda st, t: global_position(mav, st, t, home_),
            M.MAVLINK_MSG_ID_ALTITUDE: lambda st, t: altitude(mav, st, t, home_),
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: lambda st, t: [extended_sys_state(mav, st)],
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: lambda st, t: servo_output(mav, st, t),
            M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: lambda st, t: named_values(mav, st, t),
            M.MAVLINK_MSG_ID_VFR_HUD: lambda st, t: vfr_hud(mav, st, home_),
            M.MAVLINK_MSG_ID_BATTERY_STATUS: lambda st, t: battery_status(mav, st),
            M.MAVLINK_MSG_ID_HOME_POSITION: lambda st, t: [services.home_position(mav, home_, t)],
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                lambda st, t: [services.autopilot_version(mav, self.sysid, self.version_word)],
            MAVLINK_MSG_ID_PROTOCOL_VERSION: lambda st, t: [services.protocol_version()],
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: lambda st, t: [position_target(mav, t, st.target)],
            M.MAVLINK_MSG_ID_ATTITUDE_TARGET: lambda st, t: [attitude_target(mav, t, st.target)],
        }

    def _heartbeat(self, st: VehicleStatus, t_us: int) -> list[Any]:
        self.heartbeat_wall_s = self.port.clock()
        return [heartbeat(self.port.mav, st)]

    def _sys_status(self, st: VehicleStatus, t_us: int) -> Any:
        present, enabled, health = sensor_bits(st, t_us, self.sensors, self.stalled, self._prearm_ok)
        present, enabled, health = battery_bits(st, present, enabled, health)
        v_mv, i_ca, pct = battery_sys_fields(st)
        log = self.log_status()
        log_errors = 0
        if log is not None:
            present |= M.MAV_SYS_STATUS_LOGGING
            enabled |= M.MAV_SYS_STATUS_LOGGING
            if log[0]:
                health |= M.MAV_SYS_STATUS_LOGGING
            log_errors = log[1]
        c = self._counts()
        bad = c.hil_drop + c.gcs_bad + c.gcs_foreign
        got = c.hil_got + c.gcs_got + c.hil_lost
        d_bad, d_got = bad + c.hil_lost - self._drop_prev[0], got - self._drop_prev[1]
        self._drop_prev = (bad + c.hil_lost, got)
        drop = min(10000, int(10000 * d_bad / d_got)) if d_got > 0 else 0
        m = 0xFFFF
        return self.port.mav.sys_status_encode(
            present, enabled, health, self.window_max_load(), v_mv, i_ca, pct, drop, min(bad, m), min(c.hil_drop, m),
            min(c.hil_lost, m), min(c.gcs_bad + c.gcs_foreign, m),
            min(self.encode_clamped + self.encode_dropped + log_errors, m))

    def has(self, mid: int) -> bool:
        return mid in self._builders

    def _encode_failed(self, mid: int, what: str) -> None:
        if mid not in self._encode_reported:  # once per message id: a diverging gain fails every burst
            self._encode_reported.add(mid)
            text = f"Telemetry: {what} in message {mid}"
            print(f"asmc-controller: {text}", file=sys.stderr, flush=True)
            self.port.statustext(text, M.MAV_SEVERITY_WARNING)

    def pack_safe(self, packer: Callable[[Any], bytes], msg: Any, mid: int) -> bytes | None:
        """`packer(msg)`; a field it cannot encode (beyond float32, an integer out of range) is clamped and the
        frame packed again, counted; None (counted) if even that fails. The packers raise before they advance
        the sequence number, so a failed attempt costs no sequence gap."""
        try:
            return packer(msg)
        except (OverflowError, struct.error, ValueError, TypeError):
            pass
        try:
            clamp_fields(msg)
            buf = packer(msg)
        except (OverflowError, struct.error, ValueError, TypeError):
            self.encode_dropped += 1
            self._encode_failed(mid, "unencodable value, frame dropped")
            return None
        self.encode_clamped += 1
        self._encode_failed(mid, "value beyond its field clamped")
        return buf

    def build(self, mid: int, t_us: int) -> list[bytes]:
        """Message `mid` now, packed ([] without an estimate for the estimate's messages, or when its values
        cannot be encoded at all: counted in encode_dropped)."""
        return self.pack_messages(mid, self.messages(mid, t_us))

    def messages(self, mid: int, t_us: int) -> list[Any]:
        """Message `mid` now, not yet packed (no sequence number taken): `build` in two steps, so a reply can
        be decided before its COMMAND_ACK and packed after it."""
        try:
            return self._builders[mid](self._status(), t_us)
        except (OverflowError, ValueError, TypeError, ArithmeticError):  # NaN or inf into an integer
            self.encode_dropped += 1
            self._encode_failed(mid, "unencodable value, message dropped")
            return []

    def pack_messages(self, mid: int, msgs: list[Any]) -> list[bytes]:
        """The messages of `mid` packed in order (each takes the next sequence number); unencodable: dropped."""
        if mid == M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:  # a burst of 16: one signing timestamp refresh less each
            mav = self.port.mav
            packer: Callable[[Any], bytes] = lambda m: pack_message(mav, m)  # noqa: E731
        else:
            packer = self.port.pack
        out = []
        for m in msgs:
            b = self.pack_safe(packer, m, mid)
            if b is not None:
                out.append(b)
        return out

    def emit_due(self, t_us: int) -> None:
        """Send every stream due at t_us and schedule its next time. LOCAL_POSITION_NED without a valid horizontal
        position goes to the bridge's link alone (`send_onboard`): PX4 sends it only while its local position is
        valid (xy_valid: with flow too), and MAVSDK's is_local_position_ok follows it; the bridge needs it always.
        The frames keep their order (their sequence numbers) and leave together, as few datagrams per link as
        fit (`datagrams`), as ArduPilot's UDP links send whole frames packed into each packet (AP_HAL's
        mavlink_packetise): one sendto per link per tick instead of one per frame, x1.09 on the lockstep study
        (bench/bench_lockstep.py --against the revision before)."""
        bufs: list[bytes] = []
        onboard_from = onboard_to = -1  # bufs[onboard_from:onboard_to] go to the bridge alone
        nxt = None
        for mid, interval in self.intervals_us.items():
            if interval <= 0:
                continue
            due = self._due_us[mid]
            if t_us >= due:
                if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED and self.send_onboard is not None \
                        and not self._status().local_position_ok:
                    onboard_from = len(bufs)
                    bufs.extend(self.build(mid, t_us))
                    onboard_to = len(bufs)
                else:
                    bufs.extend(self.build(mid, t_us))
                due = max(due + interval, t_us + 1) if due else t_us + interval
                self._due_us[mid] = due
            nxt = due if nxt is None or due < nxt else nxt
        self.next_us = nxt if nxt is not None else t_us + 1_000_000
        send = self.port.send
        if onboard_to < 0:
            parts = [(send, bufs)]
        else:
            assert self.send_onboard is not None
            parts = [(send, bufs[:onboard_from]), (self.send_onboard, bufs[onboard_from:onboard_to]),
                     (send, bufs[onboard_to:])]
        for out, frames in parts:
            for d in datagrams(frames):
                out(d)

    # ---- MAV_CMD_SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE ---------------------------
    def frames_per_s(self, skip: int | None = None) -> float:
        """Frames per second of vehicle time the streams send now (all but `skip`)."""
        return sum(FRAMES_PER_MESSAGE.get(mid, 1) * 1e6 / iv for mid, iv in self.intervals_us.items()
                   if iv > 0 and mid != skip)

    def granted_interval(self, mid: int, interval_us: float) -> int | None:
        """The interval a request for `interval_us` gets: at least MIN_INTERVAL_US and long enough for all the
        streams to stay within TELEMETRY_BUDGET_FPS; None when the budget leaves this stream not even 1 Hz."""
        left = TELEMETRY_BUDGET_FPS - self.frames_per_s(skip=mid)
        frames = FRAMES_PER_MESSAGE.get(mid, 1)
        if left < frames:  # less than one message a second left
            return None
        return max(MIN_INTERVAL_US, int(interval_us), math.ceil(frames * 1e6 / left))

    def set_interval(self, mid: float, interval_us: float) -> Decision:
        """MAV_CMD_SET_MESSAGE_INTERVAL: the decision; the interval granted (capped: module docstring) in
        `granted_us` for the ACK's result_param2, and `interval_msg(granted_mid)` to send after the ACK."""
        if not finite(mid) or int(mid) not in self._builders:
            return Decision(DENIED, f"message {mid:g} not available")
        mid = int(mid)
        if not finite(interval_us) or (interval_us < 0 and interval_us != -1):
            return Decision(DENIED, "interval must be -1, 0 or > 0 us")
        if interval_us == -1:
            self.intervals_us[mid] = 0
        else:
            want = DEFAULT_INTERVALS_US[mid] if interval_us == 0 else max(1, int(interval_us))
            if want > 0:
                granted = self.granted_interval(mid, want)
                if granted is None:
                    return Decision(TEMPORARILY_REJECTED, f"telemetry budget of {TELEMETRY_BUDGET_FPS:g} frames/s "
                                    "used by the other streams")
                want = granted
            self.intervals_us[mid] = want
        self._due_us[mid] = 0
        self.next_us = 0
        iv = self.intervals_us[mid]
        self.granted_us = iv if iv > 0 else -1
        self.granted_mid = mid
        return Decision(ACCEPTED)

    def interval_msg(self, mid: int) -> bytes:
        """MESSAGE_INTERVAL for mid: 0 not available, -1 not streamed."""
        iv = (self.intervals_us[mid] or -1) if mid in self._builders else 0
        return self.port.pack(self.port.mav.message_interval_encode(mid & 0xFFFF, iv))

    # The replies are returned unpacked (a function packing them): the caller packs its COMMAND_ACK first, so
    # the sequence numbers (and signing timestamps) go up in the order the frames are sent.
    def get_interval(self, mid: float) -> tuple[Decision, Replies]:
        if not finite(mid) or mid < 0:
            return Decision(DENIED, "bad message id"), no_replies
        return Decision(ACCEPTED), lambda: [self.interval_msg(int(mid))]

    def request_message(self, mid: float, p2: float, t_us: int) -> tuple[Decision, Replies]:
        if not finite(mid) or mid < 0:
            return Decision(DENIED, "bad message id"), no_replies
        mid = int(mid)
        if mid == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL and finite(p2):
            return Decision(ACCEPTED), lambda: [self.interval_msg(int(p2))]
        if mid not in self._builders:
            return Decision(DENIED, f"message {mid} not available"), no_replies
        msgs = self.messages(mid, t_us)
        if not msgs:
            return Decision(TEMPORARILY_REJECTED, f"message {mid}: no estimate yet"), no_replies
        return Decision(ACCEPTED), lambda: self.pack_messages(mid, msgs)
