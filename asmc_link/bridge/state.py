"""The vehicle's frames as the bus's state: JSON samples ``asmc/<v>/state/<topic>`` rate-limited per topic
(TopicGate), every sample stamped with the vehicle's ``time_boot_ms`` and ``pub_wall_s``; events
(STATUSTEXT, COMMAND_ACK, flight-state / armed / link changes); every raw frame on ``mav_raw/out``; the latest
sample of each topic kept for late joiners. Publishing goes through injected functions and clocks, so this
runs without Zenoh (tests/unit/test_bridge_state.py); BusOutputs are the real ones."""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from asmc_link.bridge.names import FLIGHT_STATES, command_name, enum_name, param_entry, result_name
from asmc_link.common import bus
from asmc_link.common.mavio import mavlink
from asmc_link.common.protocol import MODES, flight_state_of, mode_of_custom

# NAMED_VALUE_FLOAT "<PREFIX>_<TAG>" -> control topic: channels[channel][field]
CONTROL_FIELDS = {"PI": "gain", "S": "s", "D1": "delta1", "D2": "delta2", "DU": "du", "U": "u", "US": "usat"}
CONTROL_CHANNELS = {"Z": "z", "PHI": "phi", "THE": "theta", "PSI": "psi"}
ALT_LPN_HOLD_S = 1.0  # ALTITUDE drives the altitude topic only after this long without LOCAL_POSITION_NED

Put = Callable[[str, bytes], None]  # (state topic or "event", JSON payload)
PutRaw = Callable[[bytes, bytes], None]  # (frame bytes, attachment)
Clock = Callable[[], float]


class TopicGate:
    """At most ``rate_hz`` samples per second of vehicle time, and per wall second (a small token bucket
    absorbs delivery jitter, so a 50 Hz stream passes a 50 Hz gate whole in real time, while a lockstep run
    faster than real time is thinned to the rate on the wall clock)."""

    BURST = 3.0

    def __init__(self, rate_hz: float, wall: float | None = None):
        self.rate = float(rate_hz)
        self.min_dt_ms = 0.8 * 1000.0 / self.rate if self.rate > 0 else 0.0
        self.last_t: float | None = None
        self.tokens = self.BURST
        self.wall = time.monotonic() if wall is None else wall  # a monotonic clock's reading, s
        self.dropped = 0

    def allow(self, t_ms: float | None, wall: float) -> bool:
        if self.rate <= 0:
            return True
        self.tokens = min(self.BURST, self.tokens + (wall - self.wall) * self.rate)
        self.wall = wall
        if t_ms is not None and self.last_t is not None and 0 <= t_ms - self.last_t < self.min_dt_ms:
            self.dropped += 1
            return False
        if self.tokens < 1.0:
            self.dropped += 1
            return False
        self.tokens -= 1.0
        self.last_t = t_ms
        return True


class StatusTexts:
    """The vehicle's last STATUSTEXTs (multi-chunk texts joined), numbered, so that a query can ask for the
    reason the vehicle gave since it sent its request."""

    def __init__(self) -> None:
        self.seq = 0
        self._texts: collections.deque = collections.deque(maxlen=50)  # (seq, severity, text)
        self._chunks: dict[int, list[str]] = {}

    def add(self, sid: int, severity: int, text: str) -> str | None:
        """Take one STATUSTEXT chunk; the whole text once complete, else None."""
        if sid:  # MAVLink 2 multi-chunk text: a chunk shorter than 50 characters ends it
            chunks = self._chunks.setdefault(sid, [])
            chunks.append(text)
            if len(text) >= 50:
                return None
            text = "".join(self._chunks.pop(sid))
        self.seq += 1
        self._texts.append((self.seq, severity, text))
        return text

    def reason_since(self, mark: int) -> str | None:
        """The last STATUSTEXT received after ``mark`` (a value of ``seq``), if any."""
        texts = self._texts
        if texts and texts[-1][0] > mark:
            return texts[-1][2]
        return None

    def warning_since(self, mark: int) -> str | None:
        """The last STATUSTEXT of severity WARNING or worse after ``mark``, if any."""
        for seq, sev, text in reversed(self._texts):
            if seq <= mark:
                break
            if sev <= mavlink.MAV_SEVERITY_WARNING:
                return text
        return None


class VehicleState:
    """Received frames -> state samples and events of one vehicle (``handle`` runs on the receiver thread)."""

    def __init__(self, name: str, rates_hz: dict[str, float], hb_timeout_s: float, put: Put, put_raw: PutRaw,
                 mono: Clock = time.monotonic, wall: Clock = time.time):
        self.name = name
        self.hb_timeout_s = hb_timeout_s
        self._put = put
        self._put_raw = put_raw
        self.clock_mono = mono
        self.clock_wall = wall
        self.lock = threading.Lock()
        self.latest: dict[str, dict] = {}
        now = mono()
        self.gates = {t: TopicGate(r, now) for t, r in rates_hz.items()}
        self.published: collections.Counter[str] = collections.Counter()
        self.raw_frames = 0
        self._raw_wall: float | None = None  # the last datagram's wall time and its attachment (raw)
        self._raw_att = b""
        self._handlers: dict[str, Callable[[Any, float], None] | None] = {}  # message type -> handler (handle)
        self.texts = StatusTexts()
        self.params: dict[str, dict] = {}  # the last PARAM_VALUE of each name (its type, for param set)

        self.t_boot_ms: int | None = None
        self.last_hb_mono: float | None = None
        self.connected = False
        self.hb: dict[str, Any] = {}
        self.sys_status: dict[str, Any] = {}
        self.ext_state: dict[str, Any] = {}
        self._landed: int | None = None  # EXTENDED_SYS_STATE landed_state, for the flight state (flight_state_of)
        self._hb_mode: tuple[bool, bool, Any, bool] | None = None  # (armed, critical, mode, generic) last heard
        self.version: dict[str, Any] = {}
        self.att: dict[str, Any] = {}
        self._q: list[float] | None = None
        self._pos: dict[str, Any] = {}
        self._alt: dict[str, Any] = {}
        self._alt_from_lpn_mono = 0.0
        self._home: dict[str, Any] | None = None
        self._est_named: dict[str, float] = {}
        self._est_status: dict[str, Any] | None = None
        self._nvf_t: int | None = None
        self._nvf_cur: dict[str, float] = {}
        self._nvf_done = False
        self._nvf_prev_names: set[str] = set()
        self.mission: dict[str, Any] | None = None  # MISSION_CURRENT / MISSION_ITEM_REACHED (status "mission")

    # ---- publishing ------------------------------------------------------------------------------------
    def raw(self, m: Any, wall: float) -> None:
        """The frame as received on ``mav_raw/out`` (attachment: the datagram's wall time, made once per
        datagram)."""
        if wall != self._raw_wall:
            self._raw_wall, self._raw_att = wall, bus.wall_us_attachment(wall)
        self._put_raw(m.get_msgbuf(), self._raw_att)
        self.raw_frames += 1

    def note_time(self, m: Any) -> None:
        """Follow the vehicle's clock (``time_boot_ms`` of any message that has it)."""
        t = getattr(m, "time_boot_ms", None)
        if t is not None:
            self.t_boot_ms = int(t)

    def _vt(self, m: Any = None) -> int | None:
        if m is not None:
            t = getattr(m, "time_boot_ms", None)
            if t is not None:
                return int(t)
            tu = getattr(m, "time_usec", None)
            if tu is not None:
                return int(tu) // 1000
        return self.t_boot_ms

    def publish(self, topic: str, sample: dict, t_ms: int | None, wall: float | None = None) -> bool:
        """Rate-limit, stamp (vehicle time, wall time of publication), keep as latest, put."""
        if not self.gates[topic].allow(t_ms, self.clock_mono()):
            return False
        sample = {"time_boot_ms": t_ms, **sample, "pub_wall_s": self.clock_wall()}
        with self.lock:
            self.latest[topic] = sample
        self._put(topic, bus.encode(sample))
        self.published[topic] += 1
        return True

    def event(self, kind: str, **fields: Any) -> None:
        """An event on ``asmc/<v>/event``; a failing put is not the receiver's problem."""
        ev = {"kind": kind, "vehicle": self.name, "time_boot_ms": self.t_boot_ms, **fields,
              "pub_wall_s": self.clock_wall()}
        try:
            self._put("event", bus.encode(ev))
            self.published["event"] += 1
        except Exception:
            pass

    def publish_status(self, sample: dict) -> None:
        """The status sample (not rate-gated: the service loop paces it)."""
        sample["pub_wall_s"] = self.clock_wall()
        with self.lock:
            self.latest["status"] = sample
        self._put("status", bus.encode(sample))
        self.published["status"] += 1

    def snapshot(self) -> dict[str, dict]:
        """The latest sample of each topic (for late joiners)."""
        with self.lock:
            return dict(self.latest)

    def check_link(self) -> None:
        """A ``link lost`` event once the vehicle's HEARTBEAT is older than ``hb_timeout_s``."""
        last = self.last_hb_mono
        if self.connected and last is not None and self.clock_mono() - last > self.hb_timeout_s:
            self.connected = False
            self.event("link", state="lost", heartbeat_age_s=round(self.clock_mono() - last, 3))

    def heartbeat_age_s(self, mono: float) -> float | None:
        return None if self.last_hb_mono is None else round(mono - self.last_hb_mono, 3)

    # ---- frames ----------------------------------------------------------------------------------------
    def handle(self, m: Any, wall: float) -> None:
        """Update state from one of the vehicle's frames (messages without a handler are only counted)."""
        kind = m.get_type()
        try:
            handler = self._handlers[kind]
        except KeyError:
            handler = self._handlers[kind] = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(m, wall)

    def _on_heartbeat(self, m: Any, wall: float) -> None:
        if m.type == mavlink.MAV_TYPE_GCS:
            return
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        generic = m.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
        mode = mode_of_custom(m.custom_mode) if generic else None
        mode_name = MODES[mode].name if mode is not None else f"custom_{m.custom_mode}"
        critical = m.system_status == mavlink.MAV_STATE_CRITICAL
        state = FLIGHT_STATES[flight_state_of(armed, critical, mode, self._landed)] if generic \
            else f"custom_{m.custom_mode}"
        prev = self.hb
        hb = {"sysid": m.get_srcSystem(), "compid": m.get_srcComponent(),
              "mav_type": enum_name("MAV_TYPE", m.type), "autopilot": enum_name("MAV_AUTOPILOT", m.autopilot),
              "base_mode": m.base_mode, "custom_mode": m.custom_mode, "flight_mode": mode_name,
              "flight_state": state, "armed": armed,
              "system_status": enum_name("MAV_STATE", m.system_status), "system_status_id": m.system_status,
              "mavlink_version": m.mavlink_version}
        self.hb = hb
        self._hb_mode = (armed, critical, mode, generic)
        self.last_hb_mono = self.clock_mono()
        if not self.connected:
            self.connected = True
            self.event("link", state="regained" if prev else "connected", sysid=hb["sysid"])
        if prev:
            if prev["flight_mode"] != mode_name:
                self.event("flight_mode", from_mode=prev["flight_mode"], to_mode=mode_name,
                           custom_mode=m.custom_mode)
            if prev["flight_state"] != state:
                self.event("flight_state", from_state=prev["flight_state"], to_state=state, flight_mode=mode_name)
            if prev["armed"] != armed:
                self.event("armed", armed=armed)
            if prev["system_status_id"] != m.system_status:
                self.event("system_status", from_status=prev["system_status"], to_status=hb["system_status"])
        self.publish("heartbeat", hb, self.t_boot_ms)

    def _on_sys_status(self, m: Any, wall: float) -> None:
        self.sys_status = {
            "sensors_present": m.onboard_control_sensors_present,
            "sensors_enabled": m.onboard_control_sensors_enabled,
            "sensors_health": m.onboard_control_sensors_health,
            "load_pct": m.load / 10.0,
            "battery_voltage_v": m.voltage_battery / 1000.0 if m.voltage_battery != 0xFFFF else None,
            "battery_remaining_pct": m.battery_remaining if m.battery_remaining >= 0 else None,
            "vehicle_drop_rate_comm_pct": m.drop_rate_comm / 100.0,
            "vehicle_errors_comm": m.errors_comm,
            # errors_count1..4 (an asmc controller: HIL frames dropped, HIL steps lost, GCS frames dropped or
            # ignored, telemetry encode + onboard log failures; see asmc_link/onboard/mavlink/streams.py)
            "vehicle_errors_count": [m.errors_count1, m.errors_count2, m.errors_count3, m.errors_count4],
        }

    def _on_extended_sys_state(self, m: Any, wall: float) -> None:
        self.ext_state = {"landed_state": enum_name("MAV_LANDED_STATE", m.landed_state),
                          "vtol_state": enum_name("MAV_VTOL_STATE", m.vtol_state)}
        self._landed = m.landed_state
        hb = self.hb
        if not hb or self._hb_mode is None or not self._hb_mode[3]:
            return
        armed, critical, mode, _ = self._hb_mode
        state = FLIGHT_STATES[flight_state_of(armed, critical, mode, self._landed)]
        if state != hb["flight_state"]:  # (the phase changed within a mode: landing in rtl, armed -> flying)
            self.hb = dict(hb, flight_state=state)
            self.event("flight_state", from_state=hb["flight_state"], to_state=state, flight_mode=hb["flight_mode"])

    def _on_autopilot_version(self, m: Any, wall: float) -> None:
        self.version = {"uid": m.uid, "flight_sw_version": m.flight_sw_version, "capabilities": m.capabilities}

    def _on_attitude(self, m: Any, wall: float) -> None:
        t = int(m.time_boot_ms)
        att = {"roll_rad": m.roll, "pitch_rad": m.pitch, "yaw_rad": m.yaw, "roll_rate_rad_s": m.rollspeed,
               "pitch_rate_rad_s": m.pitchspeed, "yaw_rate_rad_s": m.yawspeed}
        self.att = att
        self.publish("attitude", att, t, wall)
        self._publish_estimate(t, wall)

    def _on_attitude_quaternion(self, m: Any, wall: float) -> None:
        self._q = [m.q1, m.q2, m.q3, m.q4]

    def _publish_estimate(self, t: int, wall: float) -> None:
        est = dict(self.att)
        if self._q is not None:
            est["q_wxyz"] = self._q
        if self._alt:
            est["altitude_m"] = self._alt.get("altitude_m")
            est["vz_m_s"] = self._alt.get("vz_m_s")
        if self._est_named:
            est["named"] = dict(self._est_named)
        if self._est_status is not None:
            est["estimator_status"] = self._est_status
        self.publish("estimate", est, t, wall)

    def _on_estimator_status(self, m: Any, wall: float) -> None:
        self._est_status = {"flags": m.flags, "vel_ratio": m.vel_ratio, "pos_vert_ratio": m.pos_vert_ratio,
                            "hagl_ratio": m.hagl_ratio, "mag_ratio": m.mag_ratio}

    def _on_local_position_ned(self, m: Any, wall: float) -> None:
        t = int(m.time_boot_ms)
        self._pos.update({"north_m": m.x, "east_m": m.y, "down_m": m.z, "vn_m_s": m.vx, "ve_m_s": m.vy,
                          "vd_m_s": m.vz})
        self._alt.update({"altitude_m": -m.z, "vz_m_s": -m.vz, "source": "LOCAL_POSITION_NED"})
        self._alt_from_lpn_mono = self.clock_mono()
        self.publish("altitude", dict(self._alt), t, wall)
        self._publish_position(t, wall)

    def _on_altitude(self, m: Any, wall: float) -> None:
        t = int(m.time_usec) // 1000
        self._alt.update({"altitude_local_m": m.altitude_local, "altitude_relative_m": m.altitude_relative,
                          "altitude_amsl_m": m.altitude_amsl, "bottom_clearance_m": m.bottom_clearance})
        if self.clock_mono() - self._alt_from_lpn_mono > ALT_LPN_HOLD_S:  # no LOCAL_POSITION_NED: ALTITUDE drives it
            self._alt.update({"altitude_m": m.altitude_local, "source": "ALTITUDE"})
            self._alt.setdefault("vz_m_s", None)
            self.publish("altitude", dict(self._alt), t, wall)

    def _on_global_position_int(self, m: Any, wall: float) -> None:
        self._pos.update({"lat_deg": m.lat * 1e-7, "lon_deg": m.lon * 1e-7, "alt_amsl_m": m.alt / 1000.0,
                          "relative_alt_m": m.relative_alt / 1000.0,
                          "heading_deg": m.hdg / 100.0 if m.hdg != 0xFFFF else None})
        self._publish_position(int(m.time_boot_ms), wall)

    @property
    def home(self) -> dict[str, Any] | None:
        """The vehicle's HOME_POSITION (lat_deg, lon_deg, alt_amsl_m, ...), None until heard."""
        return self._home

    def _on_home_position(self, m: Any, wall: float) -> None:
        self._home = {"lat_deg": m.latitude * 1e-7, "lon_deg": m.longitude * 1e-7, "alt_amsl_m": m.altitude / 1000.0,
                      "north_m": m.x, "east_m": m.y, "down_m": m.z}

    def _publish_position(self, t: int, wall: float) -> None:
        pos = dict(self._pos)
        pos["frame"] = "local_ned"
        if self._home is not None:
            pos["home"] = self._home
        self.publish("position", pos, t, wall)

    def _on_servo_output_raw(self, m: Any, wall: float) -> None:
        pwm = [getattr(m, f"servo{k}_raw", 0) or 0 for k in range(1, 17)]
        while pwm and pwm[-1] == 0:
            pwm.pop()
        norm = [min(1.0, max(0.0, (p - 1000) / 1000.0)) for p in pwm]
        self.publish("motors", {"time_usec": int(m.time_usec), "port": m.port, "pwm_us": pwm, "motors_norm": norm,
                                "source": "SERVO_OUTPUT_RAW"}, self._vt(m), wall)

    def _on_actuator_output_status(self, m: Any, wall: float) -> None:
        n = max(0, min(int(m.active), len(m.actuator))) if m.active else len(m.actuator)
        vals = list(m.actuator[:n])
        self.publish("motors", {"time_usec": int(m.time_usec), "motors_norm": vals,
                                "source": "ACTUATOR_OUTPUT_STATUS"}, self._vt(m), wall)

    def _on_named_value_float(self, m: Any, wall: float) -> None:
        name = m.name if isinstance(m.name, str) else m.name.decode(errors="replace")
        name = name.rstrip("\x00")
        t = int(m.time_boot_ms)
        prefix, _, tag = name.partition("_")
        if prefix not in CONTROL_FIELDS or tag not in CONTROL_CHANNELS:
            self._est_named[name] = m.value
            return
        if self._nvf_t is not None and t != self._nvf_t and self._nvf_cur:
            if not self._nvf_done:
                self._flush_control(wall)
            self._nvf_cur = {}
            self._nvf_done = False
        self._nvf_t = t
        self._nvf_cur[name] = m.value
        if not self._nvf_done and self._nvf_prev_names and self._nvf_prev_names <= self._nvf_cur.keys():
            self._flush_control(wall)

    def _flush_control(self, wall: float) -> None:
        self._nvf_done = True
        self._nvf_prev_names = set(self._nvf_cur)
        chans: dict[str, dict[str, float]] = {}
        for name, v in self._nvf_cur.items():
            prefix, _, tag = name.partition("_")
            chans.setdefault(CONTROL_CHANNELS[tag], {})[CONTROL_FIELDS[prefix]] = v
        self.publish("control", {"channels": chans}, self._nvf_t, wall)

    def _on_statustext(self, m: Any, wall: float) -> None:
        text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        text = self.texts.add(getattr(m, "id", 0) or 0, m.severity, text.rstrip("\x00"))
        if text is None:
            return
        self.event("statustext", severity=m.severity, severity_name=enum_name("MAV_SEVERITY", m.severity),
                   text=text)

    def _on_command_ack(self, m: Any, wall: float) -> None:
        self.event("command_ack", command=m.command, command_name=command_name(m.command), result=m.result,
                   result_name=result_name(m.result), progress=getattr(m, "progress", None),
                   result_param2=getattr(m, "result_param2", None),
                   target_system=getattr(m, "target_system", None))

    # ---- mission progress (status "mission", event "mission_item_reached") ----
    def _on_mission_current(self, m: Any, wall: float) -> None:
        ms = self.mission or {"reached": None}
        ms.update(current=int(m.seq), total=int(getattr(m, "total", 0) or 0),
                  state=enum_name("MISSION_STATE", getattr(m, "mission_state", 0), "MISSION_STATE_"))
        self.mission = ms

    def _on_mission_item_reached(self, m: Any, wall: float) -> None:
        ms = self.mission or {"current": None, "total": None, "state": None}
        ms["reached"] = int(m.seq)
        self.mission = ms
        self.event("mission_item_reached", seq=int(m.seq))

    def _on_param_value(self, m: Any, wall: float) -> None:
        self.params[m.param_id] = param_entry(m)

    # ---- status ----------------------------------------------------------------------------------------
    def status_sample(self, mono: float, ids: tuple[int | None, int | None], link: dict, uptime_s: float,
                      counters: dict) -> dict:
        """The status topic: the vehicle as last heard, its link (``link``: VehicleLink.status) and the
        bridge's own counters (``counters``: the queries' counts, after the publishing ones)."""
        hb = self.hb
        return {
            "time_boot_ms": self.t_boot_ms,
            "vehicle": self.name,
            "sysid": ids[0],
            "compid": ids[1],
            "connected": self.connected,
            "heartbeat_age_s": self.heartbeat_age_s(mono),
            "flight_state": hb.get("flight_state"),
            "flight_mode": hb.get("flight_mode"),
            "custom_mode": hb.get("custom_mode"),
            "armed": hb.get("armed"),
            "system_status": hb.get("system_status"),
            "system_status_id": hb.get("system_status_id"),
            "mav_type": hb.get("mav_type"),
            "autopilot": hb.get("autopilot"),
            **self.ext_state,
            **self.sys_status,
            "autopilot_version": self.version or None,
            "mission": dict(self.mission) if self.mission else None,  # current, total, state, reached
            "link": link,
            "bridge": {
                "uptime_s": round(uptime_s, 3),
                "published": dict(self.published),
                "rate_limited": {t: g.dropped for t, g in self.gates.items() if g.dropped},
                "raw_frames": self.raw_frames,
                **counters,
            },
        }


class BusOutputs:
    """The Zenoh publishers of one vehicle (state topics, events, raw frames) behind VehicleState's put
    functions: events and raw frames reliable and blocking (none may be lost), state best effort."""

    def __init__(self, session: zenoh.Session, name: str):
        self.pubs = {t: session.declare_publisher(bus.state_key(name, t), encoding=bus.JSON)
                     for t in bus.STATE_TOPICS}
        self.pubs["event"] = session.declare_publisher(bus.event_key(name), encoding=bus.JSON,
                                                       congestion_control=zenoh.CongestionControl.BLOCK,
                                                       reliability=zenoh.Reliability.RELIABLE)
        self.pub_raw = session.declare_publisher(bus.raw_out_key(name), encoding=bus.OCTETS,
                                                 congestion_control=zenoh.CongestionControl.BLOCK,
                                                 reliability=zenoh.Reliability.RELIABLE)

    def put(self, topic: str, payload: bytes) -> None:
        self.pubs[topic].put(payload)

    def put_raw(self, frame: bytes, attachment: bytes) -> None:
        self.pub_raw.put(frame, attachment=attachment)

    def entities(self) -> list[Any]:
        """Everything to undeclare, in the old order: state publishers, events, raw."""
        return [*self.pubs.values(), self.pub_raw]


def answer_state(query: zenoh.Query, name: str, items: dict[str, dict]) -> None:
    """Reply to a GET on ``state/**`` (or one topic) with the latest sample of each topic asked for."""
    qk = query.key_expr
    for topic in bus.STATE_TOPICS:
        if topic not in items:
            continue
        key = bus.state_key(name, topic)
        if qk.intersects(zenoh.KeyExpr(key)):
            bus.reply_json(query, key, items[topic])
