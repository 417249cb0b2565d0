"""The vehicle as QGroundControl sees it: QGC's initial connect sequence for a generic MAVLink autopilot, the
telemetry its instruments read, and the commands it sends, with QGC's timeouts and retries.

QGroundControl cannot run here (no display, no binary), so this test plays it from its source (mavlink/
qgroundcontrol; constants as of QGC 4.x, the newer request paths with the older ones they replaced):
  - src/comm/MAVLinkProtocol.cc, src/Vehicle/MultiVehicleManager.cc (_sendGCSHeartbeat): system 255, component
    190 (MAV_COMP_ID_MISSIONPLANNER), MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, MAV_MODE_MANUAL_ARMED, 1 Hz; a vehicle
    is created on its first HEARTBEAT; outbound switches to MAVLink 2 on the first MAVLink 2 frame.
  - src/Vehicle/Vehicle.cc, Vehicle.h: COMMAND_LONG always with confirmation 0 and unused params 0; the ACK awaited
    3000 ms (_mavCommandAckTimeoutMSecs, checked every 500 ms); only MAV_CMD_REQUEST_MESSAGE,
    REQUEST_AUTOPILOT_CAPABILITIES, REQUEST_PROTOCOL_VERSION and PREFLIGHT_STORAGE are resent (3 tries,
    _sendMavCommandShouldRetry), everything else (arm, takeoff, land) is sent once; requestMessage waits 1000 ms
    after an ACCEPTED ACK for the message and takes any other result as a failure at once. HEARTBEAT (component
    of the first heartbeat only): armed flag, base/custom mode; SYS_STATUS: ready to fly = PREARM_CHECK enabled
    and healthy, all sensors healthy = enabled & health == enabled; ATTITUDE ignored once ATTITUDE_QUATERNION
    comes; ALTITUDE takes precedence over GLOBAL_POSITION_INT's altitudes; GLOBAL_POSITION_INT at 0/0 is
    ignored; VFR_HUD is the only source of ground speed, climb rate and throttle; EXTENDED_SYS_STATE gives
    flying / landing; HOME_POSITION the home.
  - src/Vehicle/InitialConnectStateMachine.cc/.h: AUTOPILOT_VERSION (REQUEST_MESSAGE; QGC 4.0: MAV_CMD_REQUEST_
    AUTOPILOT_CAPABILITIES), PROTOCOL_VERSION (REQUEST_MESSAGE 300 in QGC >= 4.1: any failure sets max protocol
    100, i.e. MAVLink 1; QGC 4.0: MAV_CMD_REQUEST_PROTOCOL_VERSION, where a non-ACCEPTED ACK falls back to the
    MAVLINK2 capability bit but an ACCEPTED one without the message within 1 s means MAVLink 1), standard modes,
    component information, parameters, mission, geofence and rally points (these two only when
    GeoFenceManager/RallyPointManager::supported(): MISSION_FENCE / MISSION_RALLY capability and protocol >= 200).
  - src/Vehicle/StandardModes.cc: REQUEST_MESSAGE AVAILABLE_MODES, param2 0; a non-ACCEPTED ACK ends the step.
  - src/Vehicle/ComponentInformation/RequestMetaDataTypeStateMachine.cc: REQUEST_MESSAGE COMPONENT_METADATA, then
    COMPONENT_INFORMATION; without either there is no URI, so no MAVLink FTP download follows.
  - src/FactSystem/ParameterManager.cc: PARAM_REQUEST_LIST to component 0 (MAV_COMP_ID_ALL); 5000 ms for the
    first PARAM_VALUE (4 more tries), 3000 ms without one before missing indices are asked by PARAM_REQUEST_READ
    by index (in batches, 5 tries each); parameters by FTP only for ArduPilot.
  - src/MissionManager/PlanManager.cc/.h: MISSION_REQUEST_LIST (target component 1, mission_type), 1500 ms for
    the MISSION_COUNT (5 retries), a MISSION_COUNT of another mission_type ignored; count 0 ends the read with
    MISSION_ACK ACCEPTED.
  - src/FirmwarePlugin/FirmwarePlugin.cc/.h (the generic plugin): flight mode "Custom:0x<custom_mode>" with
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; no flight modes to set, isCapable() false, guidedModeTakeoff/Land and
    startTakeoff "not supported by Vehicle": QGC arms (Vehicle::setArmed: 400, param1 1, sent once) and waits
    1500 ms for the armed heartbeat (_armVehicleAndValidate). Takeoff (22) and land (21) below are sent the way
    Vehicle::sendMavCommand sends any command (a custom build, or the plugins that offer them).
  - src/Vehicle/VehicleLinkManager.h: no HEARTBEAT for 3500 ms is communication lost.
The client is pymavlink on the GCS port (udpin, as QGC listens on 14550), through tests/conftest.py's `Gcs` and
`vehicle_gcs` (real controller and simulator processes in real time). Every wait is on messages and bounded by the
time QGC would allow; on loopback nothing may need a retry.
"""

from __future__ import annotations

import math
import struct
import sys
import time

from conftest import SYSID, Gcs, ack_ok
from pymavlink import mavutil

from asmc_link.common.geometry import euler_from_any_quat
from asmc_link.common.mavio import MAVLINK_MSG_ID_PROTOCOL_VERSION, register_protocol_version

M = mavutil.mavlink
COMP = 1  # MAV_COMP_ID_AUTOPILOT1: QGC's default component, from the first HEARTBEAT

# QGroundControl's constants (see the module docstring for where each comes from)
ACK_TIMEOUT_S = 3.0  # Vehicle::_mavCommandAckTimeoutMSecs
MAX_TRIES = 3  # Vehicle::_mavCommandMaxRetryCount, for the retried request commands
MESSAGE_WAIT_S = 1.0  # Vehicle::_waitForMavlinkMessage(..., 1000) after the ACK of a REQUEST_MESSAGE
PARAM_FIRST_S = 5.0  # ParameterManager _initialRequestTimeoutTimer
PARAM_GAP_S = 3.0  # ParameterManager _waitingParamTimeoutTimer
PLAN_ACK_S = 1.5  # PlanManager::_ackTimeoutMilliseconds
ARM_VALIDATE_S = 1.5  # FirmwarePlugin::_armVehicleAndValidate
COMM_LOST_S = 3.5  # VehicleLinkManager::_heartbeatMaxElpasedMSecs
RETRIED = (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_REQUEST_PROTOCOL_VERSION)

MSG_AVAILABLE_MODES = 435
MSG_COMPONENT_INFORMATION = 395
MSG_COMPONENT_METADATA = 397
FTP_OPEN_FILE_RO, FTP_NAK, FTP_ERR_FILE_NOT_FOUND = 4, 129, 10


def _register_protocol_version(gcs: Gcs) -> None:
    """PROTOCOL_VERSION is not in pymavlink's generated dialects: teach the GCS connection's dialect to decode it."""
    dialect = sys.modules[type(gcs.conn.mav).__module__]
    register_protocol_version(dialect)


def qgc_command(gcs: Gcs, cmd: int, *params: float):
    """A COMMAND_LONG as Vehicle::_sendMavCommandFromList sends it: confirmation 0, unused params 0, the ACK awaited
    3 s, resent (unchanged) only for the request commands. (ACK, tries, seconds to the ACK)."""
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    tries = MAX_TRIES if cmd in RETRIED else 1
    t0 = time.monotonic()
    for n in range(1, tries + 1):
        i = gcs.mark()
        gcs.send(gcs.conn.mav.command_long_encode(SYSID, COMP, cmd, 0, *p))
        ack = gcs.wait("COMMAND_ACK", lambda m: m.command == cmd and m.get_srcComponent() == COMP, ACK_TIMEOUT_S,
                       since=i)
        if ack is not None:
            assert ack.target_system == 255 and ack.target_component == 190, ack
            return ack, n, time.monotonic() - t0
    return None, tries, time.monotonic() - t0


def qgc_request_message(gcs: Gcs, msg_id: int, type_: str, param2: float = 0.0):
    """Vehicle::requestMessage: MAV_CMD_REQUEST_MESSAGE, then the message within 1 s of an ACCEPTED ACK.
    (ACK, message or None)."""
    i = gcs.mark()
    ack, tries, _ = qgc_command(gcs, M.MAV_CMD_REQUEST_MESSAGE, msg_id, param2)
    assert ack is not None, f"REQUEST_MESSAGE {msg_id}: no COMMAND_ACK in {tries} x {ACK_TIMEOUT_S} s"
    assert tries == 1, f"REQUEST_MESSAGE {msg_id} needed {tries} tries on loopback"
    if ack.result != M.MAV_RESULT_ACCEPTED:
        return ack, None
    msg = gcs.wait(type_, timeout=MESSAGE_WAIT_S, since=i)
    assert msg is not None, f"REQUEST_MESSAGE {msg_id} ACCEPTED but no {type_} within {MESSAGE_WAIT_S} s"
    return ack, msg


def _rates(gcs: Gcs, types: tuple[str, ...], seconds: float = 2.0) -> tuple[dict[str, float], int, int]:
    """Messages per second of vehicle time of each type over `seconds` of it, after a HEARTBEAT (a 1 Hz message may
    count 1 in 2 s: >= 0.4 per s; the HEARTBEAT's gaps, what QGC's link-loss timer sees, are checked on their own,
    in wall time)."""
    return gcs.rates(types, seconds)


def _check_consistent(gcs: Gcs, i: int, j: int, home_amsl: float) -> float:
    """The instruments agree: ATTITUDE = ATTITUDE_QUATERNION (same time_boot_ms), ALTITUDE = GLOBAL_POSITION_INT
    (same time) = VFR_HUD (the one sent with it), heading = yaw. The mean relative altitude."""
    quats = {m.time_boot_ms: m for m in gcs.collect("ATTITUDE_QUATERNION", i, j)}
    pairs = [(a, quats[a.time_boot_ms]) for a in gcs.collect("ATTITUDE", i, j) if a.time_boot_ms in quats]
    assert len(pairs) >= 10, "ATTITUDE and ATTITUDE_QUATERNION not sent together"
    for a, q in pairs:
        e = euler_from_any_quat((q.q1, q.q2, q.q3, q.q4))
        assert e is not None and abs(q.q1 ** 2 + q.q2 ** 2 + q.q3 ** 2 + q.q4 ** 2 - 1.0) < 1e-4
        for x, y in zip(e, (a.roll, a.pitch, a.yaw), strict=True):
            assert abs(math.remainder(x - y, 2 * math.pi)) < 1e-3, (e, a)
    gpis = {m.time_boot_ms: m for m in gcs.collect("GLOBAL_POSITION_INT", i, j)}
    alts = [m for m in gcs.collect("ALTITUDE", i, j) if m.time_usec // 1000 in gpis]
    assert len(alts) >= 5
    for alt in alts:
        g = gpis[alt.time_usec // 1000]
        assert g.lat != 0 and g.lon != 0  # QGC drops a 0/0 position
        assert abs(alt.altitude_relative - g.relative_alt / 1000.0) < 0.002
        assert abs(alt.altitude_amsl - g.alt / 1000.0) < 0.002
        assert abs(alt.altitude_amsl - home_amsl - alt.altitude_relative) < 0.002
    with gcs.cv:
        window = gcs.msgs[i:j]
    last_alt = None
    checked = 0
    for m in window:
        if m.get_srcSystem() != SYSID:
            continue
        if m.get_type() == "ALTITUDE":
            last_alt = m
        elif m.get_type() == "VFR_HUD" and last_alt is not None:
            assert abs(m.alt - last_alt.altitude_amsl) < 0.05, (m, last_alt)
            assert 0 <= m.throttle <= 100 and 0 <= m.heading < 360
            checked += 1
    assert checked >= 5, "VFR_HUD not with ALTITUDE"
    atts = {a.time_boot_ms: a for a, _ in pairs}
    for t, g in gpis.items():
        if t in atts:
            assert abs(math.remainder(g.hdg / 100.0 - math.degrees(atts[t].yaw), 360.0)) < 0.01
    return sum(m.altitude_relative for m in alts) / len(alts)


def test_qgc_connects_shows_the_instruments_arms_takes_off_and_lands(vehicle_gcs):
    v, gcs = vehicle_gcs(hb_base_mode=M.MAV_MODE_MANUAL_ARMED)  # QGC's GCS heartbeat
    _register_protocol_version(gcs)
    home_amsl = v.cfg["links"]["home"]["altitude_amsl_m"]

    # ---- the vehicle is created on its first HEARTBEAT: generic firmware plugin, multirotor --------------------
    hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == COMP, since=0)
    assert hb.autopilot == M.MAV_AUTOPILOT_GENERIC and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # flight mode shown as Custom:0x<custom_mode>
    assert not hb.base_mode & M.MAV_MODE_FLAG_DECODE_POSITION_SAFETY  # disarmed
    t_connect = time.monotonic()

    # ---- 1. AUTOPILOT_VERSION (REQUEST_MESSAGE; QGC 4.0: MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) ---------------
    ack, ver = qgc_request_message(gcs, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    assert ack_ok(ack), ack
    assert ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and ver.uid != 0
    assert ver.flight_sw_version != 0  # QGC shows major.minor.patch from it
    i = gcs.mark()
    ack, tries, _ = qgc_command(gcs, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack_ok(ack) and tries == 1
    assert gcs.wait("AUTOPILOT_VERSION", timeout=MESSAGE_WAIT_S, since=i).uid == ver.uid

    # ---- 2. PROTOCOL_VERSION: both ways must give MAVLink 2 (200), never the MAVLink 1 fallback ----------------
    ack, pv = qgc_request_message(gcs, MAVLINK_MSG_ID_PROTOCOL_VERSION, "PROTOCOL_VERSION")
    assert ack_ok(ack), f"REQUEST_MESSAGE PROTOCOL_VERSION {ack.result}: QGC >= 4.1 would fall back to MAVLink 1"
    assert pv.max_version == 200 and pv.min_version <= 200 <= pv.max_version
    i = gcs.mark()
    ack, tries, _ = qgc_command(gcs, M.MAV_CMD_REQUEST_PROTOCOL_VERSION, 1)
    assert ack is not None and tries == 1
    if ack_ok(ack):  # ACCEPTED: the message must follow within 1 s, else QGC 4.0 sets MAVLink 1
        assert gcs.wait("PROTOCOL_VERSION", timeout=MESSAGE_WAIT_S, since=i).max_version == 200
    # (not ACCEPTED: QGC 4.0 would take 200 from the MAVLINK2 capability bit, checked above)

    # ---- 3. standard modes: AVAILABLE_MODES, or a definite "no" that ends the step at once ----------------------
    ack, _ = qgc_request_message(gcs, MSG_AVAILABLE_MODES, "AVAILABLE_MODES")
    assert ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED), ack

    # ---- 4. component information: COMPONENT_METADATA, then COMPONENT_INFORMATION; no URI, so no FTP -----------
    i = gcs.mark()
    for mid, type_ in ((MSG_COMPONENT_METADATA, "COMPONENT_METADATA"),
                       (MSG_COMPONENT_INFORMATION, "COMPONENT_INFORMATION")):
        ack, _ = qgc_request_message(gcs, mid, type_)
        assert ack.result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED), ack  # (pymavlink cannot decode them)
    # the denials are INFO: QGC reads STATUSTEXT of NOTICE and above aloud, and this happens on every connect
    assert gcs.statustext(f"message {MSG_COMPONENT_INFORMATION}", i) is not None  # the reason, after its ACK
    loud = [m for m in gcs.collect("STATUSTEXT", i) if m.severity <= M.MAV_SEVERITY_NOTICE]
    assert not loud, [m.text for m in loud]
    # MAVLink FTP, were a GCS to try it: a NAK at once (QGC would then fall back)
    i = gcs.mark()
    path = b"@MAV_COMP_METADATA/general.json"
    req = struct.pack("<HBBBBBBI", 1, 0, FTP_OPEN_FILE_RO, len(path), 0, 0, 0, 0) + path
    gcs.send(gcs.conn.mav.file_transfer_protocol_encode(0, SYSID, COMP, list(req.ljust(251, b"\0"))))
    ftp = gcs.wait("FILE_TRANSFER_PROTOCOL", timeout=1.0, since=i)
    assert ftp is not None, "no FTP answer"
    seq, _, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(ftp.payload), 0)
    assert (seq, opcode, req_opcode, size, ftp.payload[12]) == (2, FTP_NAK, FTP_OPEN_FILE_RO, 1,
                                                                FTP_ERR_FILE_NOT_FOUND)

    # ---- 5. parameters: PARAM_REQUEST_LIST to all components, every index without QGC's re-requests -------------
    i = gcs.mark()
    t0 = time.monotonic()
    gcs.send(gcs.conn.mav.param_request_list_encode(SYSID, M.MAV_COMP_ID_ALL))
    first = gcs.wait("PARAM_VALUE", timeout=PARAM_FIRST_S, since=i)
    assert first is not None, f"no PARAM_VALUE within {PARAM_FIRST_S} s: QGC would resend PARAM_REQUEST_LIST"
    count = first.param_count
    got = {first.param_index: first}
    j = gcs.after
    while len(got) < count:
        m = gcs.wait("PARAM_VALUE", timeout=PARAM_GAP_S, since=j)
        assert m is not None, f"{len(got)} of {count} params, then {PARAM_GAP_S} s of silence: QGC would re-request"
        j = gcs.after
        assert m.param_count == count and m.param_index not in got, m
        got[m.param_index] = m
    param_s = time.monotonic() - t0
    assert sorted(got) == list(range(count)) and count > 30
    assert all(m.get_srcComponent() == COMP and m.param_type == M.MAV_PARAM_TYPE_REAL32 for m in got.values())
    assert len({m.param_id for m in got.values()}) == count
    # the path QGC takes for a missing index: PARAM_REQUEST_READ by index, empty name
    k = count // 2
    i = gcs.mark()
    gcs.send(gcs.conn.mav.param_request_read_encode(SYSID, COMP, b"", k))
    again = gcs.wait("PARAM_VALUE", lambda m: m.param_index == k, timeout=PARAM_GAP_S, since=i)
    assert again is not None and again.param_id == got[k].param_id and again.param_value == got[k].param_value

    # ---- 6. the plan: mission, fence, rally all empty; QGC's MISSION_ACK taken silently ------------------------
    # (real QGC asks for fence and rally only with the MISSION_FENCE / MISSION_RALLY capabilities: not given here)
    i_plan = gcs.mark()
    for mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        i = gcs.mark()
        gcs.send(gcs.conn.mav.mission_request_list_encode(SYSID, COMP, mission_type))
        cnt = gcs.wait("MISSION_COUNT", timeout=PLAN_ACK_S, since=i)
        assert cnt is not None, f"no MISSION_COUNT for type {mission_type} in {PLAN_ACK_S} s: QGC would retry"
        assert cnt.mission_type == mission_type, "QGC ignores a MISSION_COUNT of another mission_type"
        assert cnt.count == 0 and (cnt.target_system, cnt.target_component) == (255, 190)
        gcs.send(gcs.conn.mav.mission_ack_encode(SYSID, COMP, M.MAV_MISSION_ACCEPTED, mission_type))
    t_done = time.monotonic()
    gcs.state()  # a heartbeat later: anything the acks caused is in
    assert len(gcs.collect("MISSION_COUNT", i_plan)) == 3  # one answer each, nothing resent
    assert not gcs.collect("MISSION_ACK", i_plan), "the vehicle answered QGC's MISSION_ACK"
    assert not [m for m in gcs.collect("STATUSTEXT", i_plan) if m.severity <= M.MAV_SEVERITY_WARNING]

    # ---- initial connect complete: no step waited on a timeout -------------------------------------------------
    assert t_done - t_connect < 5.0, f"initial connect took {t_done - t_connect:.1f} s on loopback"
    assert param_s < 2.0, f"{count} parameters took {param_s:.1f} s"

    # ---- the fly view's instruments on the ground --------------------------------------------------------------
    i = gcs.mark()
    ack, home = qgc_request_message(gcs, M.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
    assert ack_ok(ack)
    assert home.latitude == round(v.cfg["links"]["home"]["latitude_deg"] * 1e7)
    assert abs(home.altitude / 1000.0 - home_amsl) < 1e-3
    types = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "ALTITUDE",
             "VFR_HUD", "EXTENDED_SYS_STATE")
    rates, i, j = _rates(gcs, types)
    for t, lo in (("HEARTBEAT", 0.4), ("SYS_STATUS", 0.4), ("ATTITUDE_QUATERNION", 25), ("GLOBAL_POSITION_INT", 5),
                  ("ALTITUDE", 5), ("VFR_HUD", 4), ("EXTENDED_SYS_STATE", 1)):
        assert rates[t] >= lo, (t, rates)
    beats = [m._t_wall for m in gcs.collect("HEARTBEAT", 0) if m.get_srcComponent() == COMP]
    assert max(b - a for a, b in zip(beats, beats[1:], strict=False)) < COMM_LOST_S / 2
    ss = gcs.collect("SYS_STATUS", i, j)[-1]
    en, health = ss.onboard_control_sensors_enabled, ss.onboard_control_sensors_health
    assert en & M.MAV_SYS_STATUS_PREARM_CHECK and health & M.MAV_SYS_STATUS_PREARM_CHECK, "QGC: not ready to fly"
    assert en & health == en, f"QGC: unhealthy sensors {en & ~health:#x}"
    assert ss.onboard_control_sensors_present & en == en
    # QGC's battery indicator: SYS_STATUS's battery fields (a full 1S cell, the avionics' 0.2 A) and BATTERY_STATUS
    assert 4000 < ss.voltage_battery <= 4200 and 10 <= ss.current_battery <= 40 and ss.battery_remaining >= 95
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    bat = gcs.wait("BATTERY_STATUS", timeout=3, since=i)
    assert bat is not None and abs(bat.voltages[0] - ss.voltage_battery) < 50 and bat.battery_remaining >= 95
    assert all(m.landed_state == M.MAV_LANDED_STATE_ON_GROUND for m in gcs.collect("EXTENDED_SYS_STATE", i, j))
    assert abs(_check_consistent(gcs, i, j, home_amsl)) < 0.05
    assert all(abs(m.climb) < 0.05 and m.groundspeed < 0.05 for m in gcs.collect("VFR_HUD", i, j))

    # ---- arm as QGC does (sent once, the armed heartbeat within 1.5 s) -----------------------------------------
    i = gcs.mark()
    ack, tries, _ = qgc_command(gcs, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack_ok(ack) and tries == 1, ack
    armed = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == COMP
                     and m.base_mode & M.MAV_MODE_FLAG_DECODE_POSITION_SAFETY, timeout=ARM_VALIDATE_S, since=i)
    assert armed is not None, f"no armed HEARTBEAT within {ARM_VALIDATE_S} s of the command"
    assert gcs.wait("HOME_POSITION", timeout=1.0, since=i) is not None

    # ---- takeoff and land the way Vehicle::sendMavCommand sends them -------------------------------------------
    i = gcs.mark()
    ack, tries, _ = qgc_command(gcs, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0.5)
    assert ack_ok(ack) and tries == 1, ack
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_TAKEOFF, since=i)
    assert gcs.wait("VFR_HUD", lambda m: m.climb > 0.05, timeout=5.0, since=i) is not None, "no climb shown"
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR, timeout=15,
                    since=i) is not None
    assert gcs.wait("ALTITUDE", lambda m: abs(m.altitude_relative - 0.5) < 0.05, timeout=15, since=i) is not None
    rates, i2, j2 = _rates(gcs, ("ATTITUDE_QUATERNION", "ALTITUDE", "VFR_HUD"))
    assert rates["ATTITUDE_QUATERNION"] >= 25 and rates["ALTITUDE"] >= 5 and rates["VFR_HUD"] >= 4, rates
    assert abs(_check_consistent(gcs, i2, j2, home_amsl) - 0.5) < 0.1
    assert gcs.state().base_mode & M.MAV_MODE_FLAG_DECODE_POSITION_SAFETY  # still armed, still in the air
    assert gcs.wait("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_IN_AIR

    i = gcs.mark()
    ack, tries, _ = qgc_command(gcs, M.MAV_CMD_NAV_LAND)
    assert ack_ok(ack) and tries == 1, ack
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_LANDING, since=i)
    assert gcs.wait("VFR_HUD", lambda m: m.climb < -0.05, timeout=5.0, since=i) is not None, "no descent shown"
    disarmed = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == COMP
                        and not m.base_mode & M.MAV_MODE_FLAG_DECODE_POSITION_SAFETY, timeout=15, since=i)
    assert disarmed is not None, "no disarm on touchdown"
    assert gcs.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_ON_GROUND, since=i)
    assert gcs.wait("ALTITUDE").altitude_relative < 0.1
    assert gcs.wait("VFR_HUD").throttle == 0
