"""`python -m asmc_link.bridge.vehicle_bridge`: MAVLink <-> Zenoh for one or many vehicles (DESIGN.md section 4).

Per vehicle (instance i, name ``mambo<i+1>`` unless configured) the bridge

- listens on UDP ``links.host:links.api_port + i`` for the vehicle's MAVLink stream. The vehicle's address is
  learned from its frames: where they come from is where commands go (and it follows a restarted vehicle once
  its old address was quiet for ADDR_HOLD_S; meanwhile the vehicle's ids from a second address are dropped and
  counted, ``link.spoofed_frames``, as are other systems' frames, ``link.foreign_frames``);
- publishes JSON state ``asmc/<v>/state/<topic>`` (rate-limited per ``zenoh.state_rates_hz``), events
  ``asmc/<v>/event`` (STATUSTEXT, every COMMAND_ACK, flight-state / armed / link changes) and every raw frame
  on ``asmc/<v>/mav_raw/out`` (octet-stream, attachment = 8-byte big-endian wall microseconds: a tlog record
  is attachment + payload);
- declares the liveliness token ``asmc/<v>/alive``;
- answers late joiners: a GET on ``asmc/<v>/state/**`` (or one topic) returns the latest sample of each topic
  (``status`` is built fresh for the GET);
- serves ``asmc/<v>/cmd/<name>`` (GET ``cmd/**`` lists the commands) and ``asmc/<v>/param/<NAME>`` (get, set
  with payload ``{"value": x}``, list with ``param/**``: one reply sample per parameter, key
  ``asmc/<v>/param/<NAME>``, in index order, then a ``reply_err`` naming missing indices if any stayed missing);
- sends a GCS HEARTBEAT (MAV_TYPE_GCS, sysid ``zenoh.gcs_sysid``, component 190) to the vehicle at 1 Hz.

Commands are COMMAND_LONG sent like MAVSDK does: resent up to ``zenoh.command_retries`` times,
``zenoh.command_timeout_s`` apart (with ``confirmation`` counting the resends) until the COMMAND_ACK for that
command arrives; IN_PROGRESS extends the wait. The reply is JSON ``{"ok", "result", "result_name", "reason",
"command", "command_name", "attempts", "elapsed_s", "progress"}``, ``reason`` = the last STATUSTEXT seen since
the command was sent. No ACK, an unknown command name or a bad payload is a ``reply_err`` with JSON
``{"error": "timeout" | "unknown_command" | "bad_request" | "no_link", "message": ...}``.

Signing (asmc_link/signing.py, the controller's rules): with a key (``links.signing_key_file``, else the
environment variable named by ``links.signing_key_env``) every frame to the vehicle is signed, and a frame from
it is taken only with a good signature, newer than the last of its stream (or a message of
``links.signing_unsigned``); the rest is dropped (``bad_frames``) and counted by cause in the status topic's
``link.signing`` and the ``stats`` line (``signing_*``). A bridge without the key still reads a signed
vehicle, but the vehicle ignores its commands: they time out.

One bridge for one vehicle, or for many (``--vehicles N`` = instances base..base+N-1, or ``--instances
0,2,5``). Recommended: one bridge per vehicle (the default, what ``asmc-gcs sim`` starts beside each
simulator/controller pair), like one mavsdk_server per vehicle: a vehicle's bridge lives and dies with it, its
liveliness token then means exactly "this vehicle's bridge is up", one busy vehicle (50 Hz state, a long param
list) never delays another's commands behind the same Python interpreter lock, and a restart touches one
vehicle. One process for many is there for many light vehicles on a small machine: fewer processes and Zenoh
sessions; it costs nothing in the code (every vehicle has its own socket, threads and keys).

Threads: one receiver per vehicle (parse, state, raw, wake command waiters), one service thread (GCS
heartbeats, periodic status, link-loss events, late-joiner GETs) and a few workers (commands and parameters,
which block waiting for the vehicle). Zenoh callbacks only enqueue. SIGINT/SIGTERM: undeclare, close the
session and the sockets, print a ``stats`` line, exit 0.
"""

from __future__ import annotations

import argparse
import collections
import math
import queue
import signal
import socket
import struct
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from asmc_link.common import bus
from asmc_link.common import config as cfgmod
from asmc_link.common.cli import add_config_args, config_from_args
from asmc_link.common.mavio import RxStats, kernel_drops, mavlink, new_mav, parse_datagram, udp_socket
from asmc_link.common.protocol import FLIGHT_STATE_NAMES
from asmc_link.common.signing import Signing, key_from_config

GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
N_WORKERS = 4
RCVBUF_BYTES = 4 << 20
ADDR_HOLD_S = 1.0  # a vehicle component's address is kept while it sent within this long (see _on_frame)

# Mirrors asmc_link.onboard.autopilot.FlightState (HEARTBEAT custom_mode of a MAV_AUTOPILOT_GENERIC asmc vehicle).
FLIGHT_STATES = FLIGHT_STATE_NAMES
FLIGHT_STATE_IDS = {v: k for k, v in FLIGHT_STATES.items()}

# NAMED_VALUE_FLOAT "<PREFIX>_<TAG>" -> control topic: channels[channel][field]
CONTROL_FIELDS = {"PI": "gain", "S": "s", "D1": "delta1", "D2": "delta2", "DU": "du", "U": "u", "US": "usat"}
CONTROL_CHANNELS = {"Z": "z", "PHI": "phi", "THE": "theta", "PSI": "psi"}

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS
NAN = float("nan")
SETPOINT_WAIT_S = 0.2  # how long a setpoint reply waits for the vehicle's echo or objection

# type_mask of SET_POSITION_TARGET_LOCAL_NED: use z only
POS_MASK_Z_ONLY = 0b110111111011  # ignore x y vx vy vz ax ay az yaw yaw_rate (bit 9 force: 0)
ATT_MASK_ANGLES_ONLY = 0b01000111  # ignore body rates and thrust


def enum_name(enum: str, value: Any, prefix: str | None = None) -> str | None:
    if value is None:
        return None
    entry = mavlink.enums.get(enum, {}).get(int(value))
    if entry is None:
        return str(value)
    name = entry.name
    prefix = prefix if prefix is not None else enum + "_"
    return name[len(prefix):] if name.startswith(prefix) else name


def result_name(result: int | None) -> str | None:
    return enum_name("MAV_RESULT", result)


def command_name(cmd: int) -> str:
    return enum_name("MAV_CMD", cmd) or str(cmd)


def message_id(message: Any) -> int:
    """A MAVLink message id from an int or a name like ``ATTITUDE``."""
    if isinstance(message, bool):
        raise ValueError("expected a message name or id")
    if isinstance(message, (int, float)) and float(message).is_integer():
        return int(message)
    if isinstance(message, str):
        name = message.upper().removeprefix("MAVLINK_MSG_ID_")
        mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
        if mid is not None:
            return int(mid)
    raise ValueError(f"unknown MAVLink message {message!r}")


def command_id(command: Any) -> int:
    if isinstance(command, bool):
        raise ValueError("expected a MAV_CMD name or number")
    if isinstance(command, (int, float)) and float(command).is_integer():
        return int(command)
    if isinstance(command, str):
        name = command.upper()
        if not name.startswith("MAV_CMD_"):
            name = "MAV_CMD_" + name
        cid = getattr(mavlink, name, None)
        if cid is not None:
            return int(cid)
    raise ValueError(f"unknown MAV_CMD {command!r}")


def param_type_name(t: int | None) -> str | None:
    return enum_name("MAV_PARAM_TYPE", t)


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


def _param_value(value: float, ptype: int) -> float | int:
    if ptype in (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_REAL64):
        return float(value)
    return int(round(value)) if math.isfinite(value) else value


class BadRequest(Exception):
    """A query the bridge cannot serve as asked: reply_err with its kind and message."""

    MAX_MESSAGE = 300  # a huge payload's field names are not echoed back whole

    def __init__(self, kind: str, message: str, **extra: Any):
        if len(message) > self.MAX_MESSAGE:
            message = message[:self.MAX_MESSAGE - 3] + "..."
        super().__init__(message)
        self.kind = kind
        self.extra = extra


# ---- rate limiting ------------------------------------------------------------------------------------

class TopicGate:
    """At most ``rate_hz`` samples per second of vehicle time, and per wall second (a small token bucket
    absorbs delivery jitter, so a 50 Hz stream passes a 50 Hz gate whole in real time, while a lockstep run
    faster than real time is thinned to the rate on the wall clock)."""

    BURST = 3.0

    def __init__(self, rate_hz: float):
        self.rate = float(rate_hz)
        self.min_dt_ms = 0.8 * 1000.0 / self.rate if self.rate > 0 else 0.0
        self.last_t: float | None = None
        self.tokens = self.BURST
        self.wall = time.monotonic()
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


class Waiter:
    """Messages matching ``pred``, handed over from the receiver thread."""

    def __init__(self, pred: Callable[[Any], bool]):
        self.pred = pred
        self.q: queue.SimpleQueue = queue.SimpleQueue()

    def get(self, timeout: float) -> Any | None:
        try:
            return self.q.get(timeout=max(0.0, timeout))
        except queue.Empty:
            return None


# ---- one vehicle --------------------------------------------------------------------------------------

class VehicleBridge:
    def __init__(self, cfg: dict, instance: int, name: str | None, session: zenoh.Session, inbox: bus.Inbox):
        zc = cfg["zenoh"]
        links = cfg["links"]
        self.cfg = cfg
        self.instance = instance
        self.name = name or (links["name"] if links["name"] else f"mambo{instance + 1}")
        self.host = links["host"]
        self.port = links["api_port"] + instance
        self.expected_sysid = instance + 1
        self.session = session
        self.cmd_timeout = float(zc["command_timeout_s"])
        self.cmd_retries = int(zc["command_retries"])
        self.in_progress_timeout = float(zc["in_progress_timeout_s"])
        self.hb_timeout = float(zc["heartbeat_timeout_s"])
        self.request_rates = bool(zc["request_stream_rates"])
        self.rates = {t: float(zc["state_rates_hz"].get(t, 10.0)) for t in bus.STATE_TOPICS}

        self.sock = udp_socket(self.host, self.port)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass
        self.sock.settimeout(0.2)
        self.rx_mav = new_mav(0, 0)
        self.tx_mav = new_mav(int(zc["gcs_sysid"]), GCS_COMPID)
        # MAVLink 2 signing (asmc_link/signing.py), as the controller does it: sign what we send, and accept
        # from the vehicle only frames signed with the key (or of links.signing_unsigned)
        key = key_from_config(cfg)
        self.tx_signing = Signing.from_config(self.tx_mav, cfg, key=key) if key else None
        self.rx_signing = Signing.from_config(self.rx_mav, cfg, sign_outgoing=False, key=key) if key else None
        self.tx_lock = threading.Lock()
        self.rx = RxStats()

        # the vehicle as learned from its frames
        self.addr: tuple[str, int] | None = None
        self.sysid: int | None = None
        self.compid: int | None = None
        self.t_boot_ms: int | None = None
        self.last_hb_mono: float | None = None
        self.connected = False
        self.hb: dict[str, Any] = {}
        self.sys_status: dict[str, Any] = {}
        self.ext_state: dict[str, Any] = {}
        self.version: dict[str, Any] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self._comp_addr: dict[tuple[int, int], tuple[tuple[str, int], float]] = {}  # -> (address, last frame)
        self.spoofed_frames = 0  # the vehicle's ids from a second address (also counted in foreign_frames)
        self.seq_lost = 0
        self.seq_dup = 0
        self.msg_counts: collections.Counter = collections.Counter()
        self._rate_snaps: collections.deque = collections.deque()
        self.frame_rate_hz = 0.0
        self.msg_rates_hz: dict[str, float] = {}

        # state samples
        self.lock = threading.Lock()
        self.latest: dict[str, dict] = {}
        self.gates = {t: TopicGate(r) for t, r in self.rates.items()}
        self.published: collections.Counter[str] = collections.Counter()
        self.raw_frames = 0
        self.commands = 0
        self.command_resends = 0
        self.queries = 0
        self.query_errors: collections.Counter[str] = collections.Counter()  # error replies by kind
        self._att: dict[str, Any] = {}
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
        self._text_seq = 0
        self._texts: collections.deque = collections.deque(maxlen=50)  # (seq, severity, text)
        self._text_chunks: dict[int, list[str]] = {}
        self.params: dict[str, dict] = {}
        self._waiters: list[Waiter] = []
        self._wlock = threading.Lock()
        self._cmd_locks: dict[int, threading.Lock] = collections.defaultdict(threading.Lock)
        self._rates_requested_for: tuple | None = None
        self._jobs: queue.SimpleQueue | None = None
        self.t_start = time.monotonic()

        # Zenoh
        root = bus.vehicle_root(self.name)
        self.pubs = {t: session.declare_publisher(bus.state_key(self.name, t), encoding=bus.JSON)
                     for t in bus.STATE_TOPICS}
        self.pub_event = session.declare_publisher(bus.event_key(self.name), encoding=bus.JSON,
                                                   congestion_control=zenoh.CongestionControl.BLOCK,
                                                   reliability=zenoh.Reliability.RELIABLE)
        self.pub_raw = session.declare_publisher(bus.raw_out_key(self.name), encoding=bus.OCTETS,
                                                 congestion_control=zenoh.CongestionControl.BLOCK,
                                                 reliability=zenoh.Reliability.RELIABLE)
        self.queryables = [
            session.declare_queryable(f"{root}/state/**", inbox.callback(("state", self))),
            session.declare_queryable(f"{root}/cmd/**", inbox.callback(("cmd", self))),
            session.declare_queryable(f"{root}/param/**", inbox.callback(("param", self))),
        ]
        self.token = session.liveliness().declare_token(bus.alive_key(self.name))
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._rx_loop, name=f"rx-{self.name}", daemon=True)

    # ---- sending ---------------------------------------------------------------------------------------
    def send(self, msg) -> bool:
        addr = self.addr
        if addr is None:
            return False
        with self.tx_lock:
            if self.tx_signing is not None:
                self.tx_signing.refresh()  # the signing timestamp follows the wall clock
            buf = msg.pack(self.tx_mav)
            self.tx_mav.seq = (self.tx_mav.seq + 1) % 256  # pack() alone does not count (send() would)
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                return False
        return True

    def signing_hint(self) -> str:
        """Why a signing vehicle may be ignoring us, for timeout messages ("" when that is not it)."""
        if self.rx_signing is None and self.rx_mav.signing.sig_count > 0:
            return ("; the vehicle signs its frames and this bridge has no signing key, so it ignores our "
                    "commands (links.signing_key_file or links.signing_key_env)")
        return ""

    def send_heartbeat(self) -> None:
        self.send(self.tx_mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                               mavlink.MAV_STATE_ACTIVE))

    @property
    def target(self) -> tuple[int, int]:
        return (self.sysid if self.sysid is not None else self.expected_sysid,
                self.compid if self.compid is not None else 1)

    def _require_link(self) -> None:
        if self.addr is None:
            raise BadRequest("no_link", f"no MAVLink frame from {self.name} on udp {self.host}:{self.port} yet")

    # ---- receiving -------------------------------------------------------------------------------------
    def _rx_loop(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self.stop.is_set():
                    return
                time.sleep(0.05)
                continue
            wall = time.time()
            msgs = parse_datagram(self.rx_mav, data, self.rx)
            for m in msgs:
                try:
                    self._on_frame(m, addr, wall)
                except Exception as e:  # one odd message never stops the bridge
                    print(f"asmc-bridge {self.name}: {m.get_type()}: {e!r}", file=sys.stderr, flush=True)

    def _on_frame(self, m, addr, wall: float) -> None:
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        mtype = m.get_type()
        if self.sysid is None:
            if mtype == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS:
                self.rx.foreign_frames += 1
                return
            self.sysid, self.compid = src, comp
        if src != self.sysid:  # another system's frames are neither state nor the vehicle's raw stream
            self.rx.foreign_frames += 1
            return
        # each component of the vehicle talks from one address: the same ids from another address while that
        # one is live (a spoofer, a stale twin) are dropped; a restarted vehicle is followed once it went quiet
        now = time.monotonic()
        known = self._comp_addr.get((src, comp))
        if known is not None and known[0] != addr and now - known[1] < ADDR_HOLD_S:
            self.rx.foreign_frames += 1
            self.spoofed_frames += 1
            return
        self._comp_addr[(src, comp)] = (addr, now)
        self.pub_raw.put(m.get_msgbuf(), attachment=bus.wall_us_attachment(wall))
        self.raw_frames += 1
        if self.addr != addr and comp == self.compid:
            first = self.addr is None
            self.addr = addr
            self.event("link", state="address", address=f"{addr[0]}:{addr[1]}", first=first)
            self.send_heartbeat()
            self._schedule_rate_request()
        seq_key = (src, comp)
        seq = m.get_seq()
        last = self._last_seq.get(seq_key)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap == 255:
                self.seq_dup += 1
            elif gap:
                self.seq_lost += gap
        self._last_seq[seq_key] = seq
        self.msg_counts[mtype] += 1
        t = getattr(m, "time_boot_ms", None)
        if t is not None:
            self.t_boot_ms = int(t)
        if self._waiters:
            with self._wlock:
                for w in self._waiters:
                    if w.pred(m):
                        w.q.put(m)
        handler = getattr(self, f"_on_{mtype.lower()}", None)
        if handler is not None:
            handler(m, wall)

    # ---- state samples ---------------------------------------------------------------------------------
    def _vt(self, m=None) -> int | None:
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
        if not self.gates[topic].allow(t_ms, time.monotonic()):
            return False
        sample = {"time_boot_ms": t_ms, **sample, "pub_wall_s": time.time()}
        with self.lock:
            self.latest[topic] = sample
        self.pubs[topic].put(bus.encode(sample))
        self.published[topic] += 1
        return True

    def event(self, kind: str, **fields: Any) -> None:
        ev = {"kind": kind, "vehicle": self.name, "time_boot_ms": self.t_boot_ms, **fields,
              "pub_wall_s": time.time()}
        try:
            self.pub_event.put(bus.encode(ev))
            self.published["event"] += 1
        except Exception:
            pass

    def _on_heartbeat(self, m, wall: float) -> None:
        if m.type == mavlink.MAV_TYPE_GCS:
            return
        armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        generic = m.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
        state = FLIGHT_STATES.get(m.custom_mode, f"custom_{m.custom_mode}") if generic else f"custom_{m.custom_mode}"
        prev = self.hb
        hb = {"sysid": m.get_srcSystem(), "compid": m.get_srcComponent(),
              "mav_type": enum_name("MAV_TYPE", m.type), "autopilot": enum_name("MAV_AUTOPILOT", m.autopilot),
              "base_mode": m.base_mode, "custom_mode": m.custom_mode, "flight_state": state, "armed": armed,
              "system_status": enum_name("MAV_STATE", m.system_status), "system_status_id": m.system_status,
              "mavlink_version": m.mavlink_version}
        self.hb = hb
        self.last_hb_mono = time.monotonic()
        if not self.connected:
            self.connected = True
            self.event("link", state="regained" if prev else "connected", sysid=hb["sysid"])
        if prev:
            if prev["custom_mode"] != m.custom_mode:
                self.event("flight_state", from_state=prev["flight_state"], to_state=state,
                           custom_mode=m.custom_mode)
            if prev["armed"] != armed:
                self.event("armed", armed=armed)
            if prev["system_status_id"] != m.system_status:
                self.event("system_status", from_status=prev["system_status"], to_status=hb["system_status"])
        self.publish("heartbeat", hb, self.t_boot_ms)

    def _on_sys_status(self, m, wall: float) -> None:
        self.sys_status = {
            "sensors_present": m.onboard_control_sensors_present,
            "sensors_enabled": m.onboard_control_sensors_enabled,
            "sensors_health": m.onboard_control_sensors_health,
            "load_pct": m.load / 10.0,
            "battery_voltage_v": m.voltage_battery / 1000.0 if m.voltage_battery != 0xFFFF else None,
            "battery_remaining_pct": m.battery_remaining if m.battery_remaining >= 0 else None,
            "vehicle_drop_rate_comm_pct": m.drop_rate_comm / 100.0,
            "vehicle_errors_comm": m.errors_comm,
            # errors_count1..4 (an asmc controller: HIL frames dropped, HIL steps lost, GCS bad frames, GCS
            # frames for other systems; see asmc_link/gcs_link.py)
            "vehicle_errors_count": [m.errors_count1, m.errors_count2, m.errors_count3, m.errors_count4],
        }

    def _on_extended_sys_state(self, m, wall: float) -> None:
        self.ext_state = {"landed_state": enum_name("MAV_LANDED_STATE", m.landed_state),
                          "vtol_state": enum_name("MAV_VTOL_STATE", m.vtol_state)}

    def _on_autopilot_version(self, m, wall: float) -> None:
        self.version = {"uid": m.uid, "flight_sw_version": m.flight_sw_version, "capabilities": m.capabilities}

    def _on_attitude(self, m, wall: float) -> None:
        t = int(m.time_boot_ms)
        att = {"roll_rad": m.roll, "pitch_rad": m.pitch, "yaw_rad": m.yaw, "roll_rate_rad_s": m.rollspeed,
               "pitch_rate_rad_s": m.pitchspeed, "yaw_rate_rad_s": m.yawspeed}
        self._att = att
        self.publish("attitude", att, t, wall)
        self._publish_estimate(t, wall)

    def _on_attitude_quaternion(self, m, wall: float) -> None:
        self._q = [m.q1, m.q2, m.q3, m.q4]

    def _publish_estimate(self, t: int, wall: float) -> None:
        est = dict(self._att)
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

    def _on_estimator_status(self, m, wall: float) -> None:
        self._est_status = {"flags": m.flags, "vel_ratio": m.vel_ratio, "pos_vert_ratio": m.pos_vert_ratio,
                            "hagl_ratio": m.hagl_ratio, "mag_ratio": m.mag_ratio}

    def _on_local_position_ned(self, m, wall: float) -> None:
        t = int(m.time_boot_ms)
        self._pos.update({"north_m": m.x, "east_m": m.y, "down_m": m.z, "vn_m_s": m.vx, "ve_m_s": m.vy,
                          "vd_m_s": m.vz})
        self._alt.update({"altitude_m": -m.z, "vz_m_s": -m.vz, "source": "LOCAL_POSITION_NED"})
        self._alt_from_lpn_mono = time.monotonic()
        self.publish("altitude", dict(self._alt), t, wall)
        self._publish_position(t, wall)

    def _on_altitude(self, m, wall: float) -> None:
        t = int(m.time_usec) // 1000
        self._alt.update({"altitude_local_m": m.altitude_local, "altitude_relative_m": m.altitude_relative,
                          "altitude_amsl_m": m.altitude_amsl, "bottom_clearance_m": m.bottom_clearance})
        if time.monotonic() - self._alt_from_lpn_mono > 1.0:  # no LOCAL_POSITION_NED: ALTITUDE drives the topic
            self._alt.update({"altitude_m": m.altitude_local, "source": "ALTITUDE"})
            self._alt.setdefault("vz_m_s", None)
            self.publish("altitude", dict(self._alt), t, wall)

    def _on_global_position_int(self, m, wall: float) -> None:
        self._pos.update({"lat_deg": m.lat * 1e-7, "lon_deg": m.lon * 1e-7, "alt_amsl_m": m.alt / 1000.0,
                          "relative_alt_m": m.relative_alt / 1000.0,
                          "heading_deg": m.hdg / 100.0 if m.hdg != 0xFFFF else None})
        self._publish_position(int(m.time_boot_ms), wall)

    def _on_home_position(self, m, wall: float) -> None:
        self._home = {"lat_deg": m.latitude * 1e-7, "lon_deg": m.longitude * 1e-7, "alt_amsl_m": m.altitude / 1000.0,
                      "north_m": m.x, "east_m": m.y, "down_m": m.z}

    def _publish_position(self, t: int, wall: float) -> None:
        pos = dict(self._pos)
        pos["frame"] = "local_ned"
        if self._home is not None:
            pos["home"] = self._home
        self.publish("position", pos, t, wall)

    def _on_servo_output_raw(self, m, wall: float) -> None:
        pwm = [getattr(m, f"servo{k}_raw", 0) or 0 for k in range(1, 17)]
        while pwm and pwm[-1] == 0:
            pwm.pop()
        norm = [min(1.0, max(0.0, (p - 1000) / 1000.0)) for p in pwm]
        self.publish("motors", {"time_usec": int(m.time_usec), "port": m.port, "pwm_us": pwm, "motors_norm": norm,
                                "source": "SERVO_OUTPUT_RAW"}, self._vt(m), wall)

    def _on_actuator_output_status(self, m, wall: float) -> None:
        n = max(0, min(int(m.active), len(m.actuator))) if m.active else len(m.actuator)
        vals = list(m.actuator[:n])
        self.publish("motors", {"time_usec": int(m.time_usec), "motors_norm": vals,
                                "source": "ACTUATOR_OUTPUT_STATUS"}, self._vt(m), wall)

    def _on_named_value_float(self, m, wall: float) -> None:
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

    def _on_statustext(self, m, wall: float) -> None:
        text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
        text = text.rstrip("\x00")
        sid = getattr(m, "id", 0) or 0
        if sid:  # MAVLink 2 multi-chunk text: a chunk shorter than 50 characters ends it
            chunks = self._text_chunks.setdefault(sid, [])
            chunks.append(text)
            if len(text) >= 50:
                return
            text = "".join(self._text_chunks.pop(sid))
        self._text_seq += 1
        self._texts.append((self._text_seq, m.severity, text))
        self.event("statustext", severity=m.severity, severity_name=enum_name("MAV_SEVERITY", m.severity),
                   text=text)

    def _on_command_ack(self, m, wall: float) -> None:
        self.event("command_ack", command=m.command, command_name=command_name(m.command), result=m.result,
                   result_name=result_name(m.result), progress=getattr(m, "progress", None),
                   result_param2=getattr(m, "result_param2", None),
                   target_system=getattr(m, "target_system", None))

    def _on_param_value(self, m, wall: float) -> None:
        self.params[m.param_id] = self._param_entry(m)

    @staticmethod
    def _param_entry(m) -> dict:
        return {"name": m.param_id, "value": _param_value(m.param_value, m.param_type), "type": m.param_type,
                "type_name": param_type_name(m.param_type), "index": m.param_index, "count": m.param_count}

    # ---- status ----------------------------------------------------------------------------------------
    def _update_rates(self, mono: float) -> None:
        """Frame and message rates over the last second or so (snapshots at most every 0.1 s)."""
        snaps = self._rate_snaps
        if not snaps or mono - snaps[-1][0] >= 0.1:
            snaps.append((mono, self.rx.frames, collections.Counter(self.msg_counts)))
        while len(snaps) > 2 and mono - snaps[1][0] >= 1.0:
            snaps.popleft()
        t0, frames0, counts0 = snaps[0]
        _, frames, counts = snaps[-1]
        dt = snaps[-1][0] - t0
        if dt < 0.5:
            return
        self.frame_rate_hz = round((frames - frames0) / dt, 2)
        self.msg_rates_hz = {k: round((counts[k] - counts0.get(k, 0)) / dt, 2) for k in sorted(counts)}

    def status_sample(self) -> dict:
        mono = time.monotonic()
        self._update_rates(mono)
        age = None if self.last_hb_mono is None else round(mono - self.last_hb_mono, 3)
        hb = self.hb
        return {
            "time_boot_ms": self.t_boot_ms,
            "vehicle": self.name,
            "sysid": self.sysid,
            "compid": self.compid,
            "connected": self.connected,
            "heartbeat_age_s": age,
            "flight_state": hb.get("flight_state"),
            "custom_mode": hb.get("custom_mode"),
            "armed": hb.get("armed"),
            "system_status": hb.get("system_status"),
            "system_status_id": hb.get("system_status_id"),
            "mav_type": hb.get("mav_type"),
            "autopilot": hb.get("autopilot"),
            **self.ext_state,
            **self.sys_status,
            "autopilot_version": self.version or None,
            "link": {
                "udp": f"{self.host}:{self.port}",
                "vehicle_addr": f"{self.addr[0]}:{self.addr[1]}" if self.addr else None,
                **self.rx.as_dict(),
                "spoofed_frames": self.spoofed_frames,
                "kernel_drops": kernel_drops(self.sock),  # datagrams lost to a full receive buffer
                "seq_lost": self.seq_lost,
                "seq_duplicates": self.seq_dup,
                "signing": {"enabled": True, **self.rx_signing.stats.as_dict()} if self.rx_signing is not None
                else {"enabled": False},
                "frame_rate_hz": self.frame_rate_hz,
                "msg_rates_hz": self.msg_rates_hz,
            },
            "bridge": {
                "uptime_s": round(mono - self.t_start, 3),
                "published": dict(self.published),
                "rate_limited": {t: g.dropped for t, g in self.gates.items() if g.dropped},
                "raw_frames": self.raw_frames,
                "commands": self.commands,
                "command_resends": self.command_resends,
                "queries": self.queries,
                "query_errors": dict(self.query_errors),
            },
        }

    def publish_status(self) -> None:
        sample = self.status_sample()
        sample["pub_wall_s"] = time.time()
        with self.lock:
            self.latest["status"] = sample
        self.pubs["status"].put(bus.encode(sample))
        self.published["status"] += 1

    def check_link(self) -> None:
        if self.connected and self.last_hb_mono is not None and time.monotonic() - self.last_hb_mono > self.hb_timeout:
            self.connected = False
            self.event("link", state="lost", heartbeat_age_s=round(time.monotonic() - self.last_hb_mono, 3))

    # ---- late joiners ----------------------------------------------------------------------------------
    def answer_state(self, query: zenoh.Query) -> None:
        qk = query.key_expr
        with self.lock:
            items = dict(self.latest)
        items["status"] = {**self.status_sample(), "pub_wall_s": time.time()}
        for topic in bus.STATE_TOPICS:
            if topic not in items:
                continue
            key = bus.state_key(self.name, topic)
            if qk.intersects(zenoh.KeyExpr(key)):
                bus.reply_json(query, key, items[topic])

    # ---- waiting for the vehicle -----------------------------------------------------------------------
    def expect(self, pred: Callable[[Any], bool]) -> Waiter:
        w = Waiter(pred)
        with self._wlock:
            self._waiters = [*self._waiters, w]
        return w

    def unexpect(self, w: Waiter) -> None:
        with self._wlock:
            self._waiters = [x for x in self._waiters if x is not w]

    def _reason_since(self, mark: int) -> str | None:
        """The last STATUSTEXT received after ``mark`` (a value of ``_text_seq``), if any."""
        texts = self._texts
        if texts and texts[-1][0] > mark:
            return texts[-1][2]
        return None

    def _warning_since(self, mark: int) -> str | None:
        for seq, sev, text in reversed(self._texts):
            if seq <= mark:
                break
            if sev <= mavlink.MAV_SEVERITY_WARNING:
                return text
        return None

    def command_long(self, command: int, params: list[float]) -> dict:
        """COMMAND_LONG with MAVSDK-style resends until its COMMAND_ACK; the reply dict, or BadRequest."""
        self._require_link()
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        gcs_sysid = self.tx_mav.srcSystem
        with self._cmd_locks[command]:
            self.commands += 1
            t0 = time.monotonic()
            mark = self._text_seq
            w = self.expect(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command
                            and getattr(m, "target_system", 0) in (0, gcs_sysid))
            try:
                ack = None
                attempts = 0
                while ack is None and attempts <= self.cmd_retries:
                    if attempts:
                        self.command_resends += 1
                    ts, tc = self.target
                    self.send(self.tx_mav.command_long_encode(ts, tc, command, min(attempts, 255), *p[:7]))
                    attempts += 1
                    ack = w.get(self.cmd_timeout)
                progress = None
                if ack is not None and ack.result == IN_PROGRESS:
                    end = time.monotonic() + self.in_progress_timeout
                    while ack is not None and ack.result == IN_PROGRESS:
                        progress = getattr(ack, "progress", None)
                        nxt = w.get(end - time.monotonic())
                        if nxt is None:
                            break
                        ack = nxt
                if ack is None or ack.result == IN_PROGRESS:
                    what = "no COMMAND_ACK" if ack is None else "no final COMMAND_ACK after IN_PROGRESS"
                    raise BadRequest("timeout", f"{what} for {command_name(command)} from {self.name} after "
                                     f"{attempts} attempts in {time.monotonic() - t0:.1f} s{self.signing_hint()}",
                                     command=command, command_name=command_name(command), attempts=attempts,
                                     reason=self._reason_since(mark))
                if ack.result != ACCEPTED and self._reason_since(mark) is None:
                    end = time.monotonic() + 0.2  # the STATUSTEXT saying why may follow the ACK
                    while time.monotonic() < end and self._reason_since(mark) is None:
                        time.sleep(0.01)
                return {"ok": ack.result == ACCEPTED, "result": int(ack.result),
                        "result_name": result_name(ack.result), "reason": self._reason_since(mark),
                        "command": command, "command_name": command_name(command), "attempts": attempts,
                        "elapsed_s": round(time.monotonic() - t0, 3),
                        "progress": getattr(ack, "progress", None) if progress is None else progress,
                        "result_param2": getattr(ack, "result_param2", None)}
            finally:
                self.unexpect(w)

    def setpoint(self, args: dict) -> dict:
        """SET_POSITION_TARGET_LOCAL_NED (altitude) and/or SET_ATTITUDE_TARGET (angles). MAVLink has no ACK
        for these: the reply says whether the vehicle echoed the target (POSITION_TARGET_LOCAL_NED /
        ATTITUDE_TARGET) or objected with a STATUSTEXT warning within SETPOINT_WAIT_S."""
        self._require_link()
        keys = ("altitude_m", "roll_rad", "pitch_rad", "yaw_rad")
        vals = {}
        for k in keys:
            if k in args and args[k] is not None:
                v = args[k]
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise BadRequest("bad_request", f"setpoint: {k} must be a finite number, got {v!r}")
                vals[k] = float(v)
        extra = set(args) - set(keys)
        if extra:
            raise BadRequest("bad_request", f"setpoint: unknown field(s) {', '.join(sorted(extra))}; "
                             f"expected {', '.join(keys)}")
        if not vals:
            raise BadRequest("bad_request", f"setpoint: give at least one of {', '.join(keys)}")
        t0 = time.monotonic()
        mark = self._text_seq
        ts, tc = self.target
        t_ms = int((time.monotonic() - self.t_start) * 1000) & 0xFFFFFFFF
        want = set()
        if "altitude_m" in vals:
            want.add("POSITION_TARGET_LOCAL_NED")
        if vals.keys() & {"roll_rad", "pitch_rad", "yaw_rad"}:
            want.add("ATTITUDE_TARGET")
        w = self.expect(lambda m: m.get_type() in want)
        try:
            sent = []
            if "altitude_m" in vals:
                self.send(self.tx_mav.set_position_target_local_ned_encode(
                    t_ms, ts, tc, mavlink.MAV_FRAME_LOCAL_NED, POS_MASK_Z_ONLY, 0.0, 0.0, -vals["altitude_m"],
                    0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
                sent.append("SET_POSITION_TARGET_LOCAL_NED")
            if "ATTITUDE_TARGET" in want:
                yaw_now = self._att.get("yaw_rad", 0.0)
                q = euler_to_quat(vals.get("roll_rad", 0.0), vals.get("pitch_rad", 0.0),
                                  vals.get("yaw_rad", yaw_now))
                self.send(self.tx_mav.set_attitude_target_encode(t_ms, ts, tc, ATT_MASK_ANGLES_ONLY, q,
                                                                 0.0, 0.0, 0.0, 0.0))
                sent.append("SET_ATTITUDE_TARGET")
            self.commands += 1
            echoed: set[str] = set()
            end = time.monotonic() + min(SETPOINT_WAIT_S, self.cmd_timeout)
            while echoed != want and time.monotonic() < end and self._warning_since(mark) is None:
                m = w.get(min(0.02, end - time.monotonic()))
                if m is not None:
                    echoed.add(m.get_type())
            warning = self._warning_since(mark)
            return {"ok": warning is None, "result": None if warning is None else mavlink.MAV_RESULT_DENIED,
                    "result_name": "DENIED" if warning else ("ECHOED" if echoed == want else "SENT"),
                    "reason": warning or self._reason_since(mark), "sent": sent, "echoed": sorted(echoed),
                    "elapsed_s": round(time.monotonic() - t0, 3)}
        finally:
            self.unexpect(w)

    def _schedule_rate_request(self) -> None:
        if not self.request_rates or self._jobs is None:
            return
        self._jobs.put(("rates", self, None))

    def request_stream_rates(self) -> None:
        """Ask for the messages behind the fast topics at the topic rates (an UNSUPPORTED answer is fine)."""
        wanted = {"ATTITUDE": self.rates["attitude"],
                  "LOCAL_POSITION_NED": max(self.rates["altitude"], self.rates["position"])}
        for msg, hz in wanted.items():
            if hz <= 0:
                continue
            try:
                self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [message_id(msg), 1e6 / hz])
            except BadRequest:
                pass

    # ---- parameters ------------------------------------------------------------------------------------
    def _param_read(self, name: str, index: int = -1) -> Any | None:
        ts, tc = self.target
        w = self.expect(lambda m: m.get_type() == "PARAM_VALUE" and
                        (m.param_id == name if index < 0 else m.param_index == index))
        try:
            for attempt in range(self.cmd_retries + 1):
                if attempt:
                    self.command_resends += 1
                self.send(self.tx_mav.param_request_read_encode(ts, tc, name.encode() if index < 0 else b"", index))
                m = w.get(self.cmd_timeout)
                if m is not None:
                    return m
            return None
        finally:
            self.unexpect(w)

    def param_get(self, name: str) -> dict:
        self._require_link()
        mark = self._text_seq
        m = self._param_read(name)
        if m is None:
            raise BadRequest("timeout", f"no PARAM_VALUE for {name!r} from {self.name} after "
                             f"{self.cmd_retries + 1} requests (no such parameter?)", reason=self._reason_since(mark))
        return self._param_entry(m)

    def param_set(self, name: str, args: dict) -> dict:
        self._require_link()
        if "value" not in args:
            raise BadRequest("bad_request", "param set: payload must be {\"value\": number}")
        value = args["value"]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadRequest("bad_request", f"param set: value must be a number, got {value!r}")
        ptype = args.get("type")
        if isinstance(ptype, str):
            ptype = getattr(mavlink, "MAV_PARAM_TYPE_" + ptype.upper().removeprefix("MAV_PARAM_TYPE_"), None)
        if ptype is None:
            known = self.params.get(name)
            if known is None:
                known = self.param_get(name)
            ptype = known["type"]
        mark = self._text_seq
        ts, tc = self.target
        w = self.expect(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)
        try:
            echo = None
            for attempt in range(self.cmd_retries + 1):
                if attempt:
                    self.command_resends += 1
                self.send(self.tx_mav.param_set_encode(ts, tc, name.encode(), float(value), int(ptype)))
                echo = w.get(self.cmd_timeout)
                if echo is not None:
                    break
        finally:
            self.unexpect(w)
        if echo is None:
            raise BadRequest("timeout", f"no PARAM_VALUE echo for {name!r} from {self.name} after "
                             f"{self.cmd_retries + 1} PARAM_SET", reason=self._reason_since(mark))
        # (written so that a NaN request, which compares false with everything, counts as not accepted)
        accepted = abs(echo.param_value - _f32(value)) <= 1e-6 * max(1.0, abs(value))
        if not accepted and self._reason_since(mark) is None:  # the STATUSTEXT saying why follows the echo
            end = time.monotonic() + 0.2
            while time.monotonic() < end and self._reason_since(mark) is None:
                time.sleep(0.01)
        entry = self._param_entry(echo)
        return {**entry, "requested": value, "accepted": accepted, "reason": self._reason_since(mark)}

    def param_list(self) -> tuple[list[dict], list[int]]:
        """Every parameter (PARAM_REQUEST_LIST, then missing indices one by one); (entries, missing)."""
        self._require_link()
        ts, tc = self.target
        got: dict[int, dict] = {}
        count: int | None = None
        w = self.expect(lambda m: m.get_type() == "PARAM_VALUE")
        try:
            self.send(self.tx_mav.param_request_list_encode(ts, tc))
            rounds = 0
            while True:
                m = w.get(self.cmd_timeout)
                if m is not None:
                    count = m.param_count
                    if 0 <= m.param_index < 0xFFFF:
                        got[m.param_index] = self._param_entry(m)
                    if count is not None and len(got) >= count:
                        break
                    continue
                # stalled
                if rounds >= self.cmd_retries:
                    break
                rounds += 1
                self.command_resends += 1
                if count is None:
                    self.send(self.tx_mav.param_request_list_encode(ts, tc))
                else:
                    for i in range(count):
                        if i not in got:
                            self.send(self.tx_mav.param_request_read_encode(ts, tc, b"", i))
        finally:
            self.unexpect(w)
        if count is None:
            raise BadRequest("timeout", f"no PARAM_VALUE from {self.name} after {rounds + 1} PARAM_REQUEST_LIST")
        missing = [i for i in range(count) if i not in got]
        return [got[i] for i in sorted(got)], missing

    # ---- query dispatch (worker threads) ---------------------------------------------------------------
    def serve_cmd(self, query: zenoh.Query) -> None:
        parts = str(query.key_expr).split("/")
        if len(parts) < 4 or parts[1] != self.name or parts[2] != "cmd":
            return  # asmc/** and the like: not a command
        if is_wild(parts[3:]):  # cmd/** lists the commands
            for cname, doc in COMMAND_HELP.items():
                key = bus.cmd_key(self.name, cname)
                if query.key_expr.intersects(zenoh.KeyExpr(key)):
                    bus.reply_json(query, key, {"name": cname, **doc})
            return
        if len(parts) != 4:
            raise BadRequest("unknown_command", f"unknown command {'/'.join(parts[3:])!r}")
        name = parts[3]
        args = decode_args(query)
        if name not in COMMAND_HELP:
            raise BadRequest("unknown_command", f"unknown command {name!r}; expected one of "
                             f"{', '.join(COMMAND_HELP)}")
        if name == "setpoint":
            reply = self.setpoint(args)
        else:
            cmd, params = build_command(name, args)
            reply = self.command_long(cmd, params)
        bus.reply_json(query, bus.cmd_key(self.name, name), reply)

    def serve_param(self, query: zenoh.Query) -> None:
        parts = str(query.key_expr).split("/")
        if len(parts) < 4 or parts[1] != self.name or parts[2] != "param":
            return
        rest = parts[3:]
        if is_wild(rest):
            entries, missing = self.param_list()
            for e in entries:
                key = bus.param_key(self.name, e["name"])
                try:
                    if query.key_expr.intersects(zenoh.KeyExpr(key)):
                        bus.reply_json(query, key, e)
                except Exception:  # a name that is no valid key chunk
                    continue
            if missing:
                bus.reply_error(query, "incomplete", f"{len(missing)} of {len(entries) + len(missing)} "
                                f"parameters never arrived from {self.name}", missing_indices=missing)
            return
        if len(rest) != 1:
            raise BadRequest("bad_request", "expected param/<NAME>")
        name = rest[0]
        args = decode_args(query)
        reply = self.param_set(name, args) if args else self.param_get(name)
        bus.reply_json(query, bus.param_key(self.name, name), reply)

    # ---- lifecycle -------------------------------------------------------------------------------------
    def start(self, jobs: queue.SimpleQueue) -> None:
        self._jobs = jobs
        self.thread.start()

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=2.0)
        entities: list[Any] = [self.token, *self.queryables, *self.pubs.values(), self.pub_event, self.pub_raw]
        for ent in entities:
            try:
                ent.undeclare()
            except Exception:
                pass
        try:
            self.sock.close()
        except OSError:
            pass

    def stats_line(self) -> str:
        d = {"vehicle": self.name, **self.rx.as_dict(), "seq_lost": self.seq_lost, "raw_frames": self.raw_frames,
             "commands": self.commands, "command_resends": self.command_resends, "queries": self.queries,
             **{f"pub_{k}": v for k, v in sorted(self.published.items())}}
        if self.rx_signing is not None:
            d.update(self.rx_signing.stats.as_dict("signing_"))
        return "stats " + " ".join(f"{k}={v}" for k, v in d.items())


# ---- commands -----------------------------------------------------------------------------------------

COMMAND_HELP: dict[str, dict] = {
    "arm": {"command": "MAV_CMD_COMPONENT_ARM_DISARM", "args": {"force": "bool, optional"}},
    "disarm": {"command": "MAV_CMD_COMPONENT_ARM_DISARM", "args": {"force": "bool, optional"}},
    "takeoff": {"command": "MAV_CMD_NAV_TAKEOFF", "args": {"altitude_m": "m above home (param 7; "
                                                                        "absent = the vehicle's default)"}},
    "land": {"command": "MAV_CMD_NAV_LAND", "args": {}},
    "mission_start": {"command": "MAV_CMD_MISSION_START", "args": {}},
    "set_mode": {"command": "MAV_CMD_DO_SET_MODE", "args": {"custom_mode": "int or flight state name"}},
    "set_message_interval": {"command": "MAV_CMD_SET_MESSAGE_INTERVAL",
                             "args": {"message": "name or id", "interval_us": "us (0 default, -1 off)",
                                      "rate_hz": "alternative to interval_us (0 = off)"}},
    "request_message": {"command": "MAV_CMD_REQUEST_MESSAGE", "args": {"message": "name or id"}},
    "command_long": {"command": "any", "args": {"command": "MAV_CMD name or number", "params": "up to 7 numbers"}},
    "setpoint": {"command": "SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET",
                 "args": {"altitude_m": "m up", "roll_rad": "rad", "pitch_rad": "rad",
                          "yaw_rad": "rad (absent: current yaw)"}},
}


def _num(args: dict, key: str, default: float | None = None) -> float:
    v = args.get(key, default)
    if v is None:
        raise BadRequest("bad_request", f"missing {key}")
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BadRequest("bad_request", f"{key} must be a number, got {v!r}")
    return float(v)


def _only(name: str, args: dict, allowed: set[str]) -> None:
    extra = set(args) - allowed
    if extra:
        raise BadRequest("bad_request", f"{name}: unknown field(s) {', '.join(sorted(extra))}"
                         + (f"; expected {', '.join(sorted(allowed))}" if allowed else "; it takes none"))


def build_command(name: str, args: dict) -> tuple[int, list[float]]:
    """(MAV_CMD, params[7]) of a named command and its JSON arguments."""
    if name in ("arm", "disarm"):
        _only(name, args, {"force"})
        force = 21196.0 if args.get("force") else 0.0
        return mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0 if name == "arm" else 0.0, force]
    if name == "takeoff":
        _only(name, args, {"altitude_m"})
        alt = _num(args, "altitude_m", NAN) if "altitude_m" in args else NAN
        if math.isfinite(alt) and alt <= 0:
            raise BadRequest("bad_request", f"takeoff: altitude_m must be > 0, got {alt}")
        return mavlink.MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, NAN, NAN, NAN, alt]
    if name == "land":
        _only(name, args, set())
        return mavlink.MAV_CMD_NAV_LAND, [0.0, 0.0, 0.0, NAN, NAN, NAN, 0.0]
    if name == "mission_start":
        _only(name, args, set())
        return mavlink.MAV_CMD_MISSION_START, [0.0, 0.0]
    if name == "set_mode":
        _only(name, args, {"custom_mode"})
        mode = args.get("custom_mode")
        if isinstance(mode, str):
            if mode not in FLIGHT_STATE_IDS:
                raise BadRequest("bad_request", f"set_mode: unknown mode {mode!r}; expected one of "
                                 f"{', '.join(FLIGHT_STATE_IDS)} or a number")
            mode = FLIGHT_STATE_IDS[mode]
        return mavlink.MAV_CMD_DO_SET_MODE, [float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                                             _num({"custom_mode": mode}, "custom_mode")]
    if name in ("set_message_interval", "request_message"):
        allowed = {"message", "interval_us", "rate_hz"} if name == "set_message_interval" else {"message"}
        _only(name, args, allowed)
        try:
            mid = message_id(args.get("message"))
        except ValueError as e:
            raise BadRequest("bad_request", f"{name}: {e}") from None
        if name == "request_message":
            return mavlink.MAV_CMD_REQUEST_MESSAGE, [float(mid)]
        if "rate_hz" in args:
            hz = _num(args, "rate_hz")
            interval = 1e6 / hz if hz > 0 else -1.0
        else:
            interval = _num(args, "interval_us")
        return mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [float(mid), interval]
    if name == "command_long":
        _only(name, args, {"command", "params"})
        try:
            cmd = command_id(args.get("command"))
        except ValueError as e:
            raise BadRequest("bad_request", f"command_long: {e}") from None
        params = args.get("params", [])
        if not isinstance(params, list) or len(params) > 7:
            raise BadRequest("bad_request", "command_long: params must be a list of up to 7 numbers")
        out = []
        for p in params:
            if p is None:
                out.append(NAN)
            elif isinstance(p, bool) or not isinstance(p, (int, float)):
                raise BadRequest("bad_request", f"command_long: param {p!r} is not a number")
            else:
                out.append(float(p))
        return cmd, out
    raise BadRequest("unknown_command", f"unknown command {name!r}")


def euler_to_quat(roll: float, pitch: float, yaw: float) -> list[float]:
    """[w, x, y, z] of the ZYX (yaw, pitch, roll) rotation, as MAVLink's q fields."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy]


def is_wild(chunks: list[str]) -> bool:
    return any(("*" in c) or ("$" in c) for c in chunks)


def decode_args(query: zenoh.Query) -> dict:
    try:
        args = bus.decode(query.payload)
    except (ValueError, RecursionError) as e:  # RecursionError: nested too deep
        raise BadRequest("bad_request", f"payload is not JSON: {e}") from None
    if args is None:
        return {}
    if not isinstance(args, dict):
        raise BadRequest("bad_request", "payload must be a JSON object")
    return args


# ---- the process --------------------------------------------------------------------------------------

class Bridge:
    def __init__(self, cfg: dict, instances: list[int], names: list[str] | None = None):
        self.cfg = cfg
        self.session = bus.open_session(cfg["zenoh"])
        self.inbox = bus.Inbox()
        self.jobs: queue.SimpleQueue = queue.SimpleQueue()
        self.vehicles: list[VehicleBridge] = []
        try:
            for k, i in enumerate(instances):
                name = names[k] if names else (None if len(instances) == 1 else f"mambo{i + 1}")
                self.vehicles.append(VehicleBridge(cfg, i, name, self.session, self.inbox))
        except BaseException:
            self.close()
            raise
        self.stop = threading.Event()
        self.status_period = 1.0 / max(0.1, float(cfg["zenoh"]["state_rates_hz"]["status"]) or 10.0)
        self.workers = [threading.Thread(target=self._worker, name=f"worker{k}", daemon=True)
                        for k in range(N_WORKERS)]

    def start(self) -> None:
        for w in self.workers:
            w.start()
        for v in self.vehicles:
            v.start(self.jobs)

    def _worker(self) -> None:
        while True:
            job = self.jobs.get()
            if job is None:
                return
            kind, v, query = job
            try:
                if kind == "rates":
                    v.request_stream_rates()
                elif kind == "cmd":
                    v.serve_cmd(query)
                elif kind == "param":
                    v.serve_param(query)
            except BadRequest as e:
                v.query_errors[e.kind] += 1
                if query is not None:
                    bus.reply_error(query, e.kind, str(e), vehicle=v.name, **e.extra)
            except Exception as e:
                v.query_errors["internal"] += 1
                if query is not None:
                    bus.reply_error(query, "internal", f"{type(e).__name__}: {e}", vehicle=v.name)
                print(f"asmc-bridge {v.name}: {kind}: {e!r}", file=sys.stderr, flush=True)
            finally:
                if query is not None:
                    bus.finish(query)

    def serve(self) -> None:
        """The service loop until ``stop``: late-joiner GETs, heartbeats, status, link checks."""
        next_hb = next_status = time.monotonic()
        while not self.stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                for v in self.vehicles:
                    v.send_heartbeat()
                    v.check_link()
            if now >= next_status:
                next_status += self.status_period
                if next_status < now:
                    next_status = now + self.status_period
                for v in self.vehicles:
                    v.publish_status()
            item = self.inbox.get(timeout=max(0.0, min(next_hb, next_status) - time.monotonic()))
            if item is None:
                continue
            (kind, v), query = item
            v.queries += 1
            if kind == "state":
                try:
                    v.answer_state(query)
                except Exception as e:
                    print(f"asmc-bridge {v.name}: state query: {e!r}", file=sys.stderr, flush=True)
                finally:
                    bus.finish(query)
            else:
                self.jobs.put((kind, v, query))

    def close(self) -> None:
        for _ in self.workers:
            self.jobs.put(None)
        for w in self.workers:
            if w.is_alive():
                w.join(timeout=1.0)
        for v in self.vehicles:
            v.close()
        try:
            self.session.close()
        except Exception:
            pass


def validate(cfg: dict) -> None:
    key_from_config(cfg)  # a missing, unreadable or bad signing key is a config error (exit 2)
    zc = cfg["zenoh"]
    for topic, hz in zc["state_rates_hz"].items():
        if hz < 0:
            raise cfgmod.ConfigError("configuration", f"zenoh.state_rates_hz.{topic}", "expected a rate >= 0", hz)
    for key in ("command_timeout_s", "in_progress_timeout_s", "heartbeat_timeout_s"):
        if zc[key] <= 0:
            raise cfgmod.ConfigError("configuration", f"zenoh.{key}", "expected a number > 0", zc[key])
    if zc["command_retries"] < 0:
        raise cfgmod.ConfigError("configuration", "zenoh.command_retries", "expected an integer >= 0",
                                 zc["command_retries"])
    if not 1 <= zc["gcs_sysid"] <= 255:
        raise cfgmod.ConfigError("configuration", "zenoh.gcs_sysid", "expected 1..255", zc["gcs_sysid"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="asmc-bridge", description=__doc__.splitlines()[0])
    add_config_args(ap)
    ap.add_argument("--vehicles", type=int, default=1,
                    help="serve N vehicles: instances links.instance .. +N-1 (default 1; one bridge per "
                         "vehicle is recommended)")
    ap.add_argument("--instances", help="comma-separated instance numbers to serve (instead of --vehicles)")
    ap.add_argument("--names", help="comma-separated vehicle names, one per instance (default mambo<i+1>, "
                                    "or links.name for a single vehicle)")
    args = ap.parse_args(argv)
    cfg = config_from_args(args)
    try:
        validate(cfg)
    except cfgmod.ConfigError as e:
        print(str(e), file=sys.stderr)
        return 2
    base = cfg["links"]["instance"]
    if args.instances:
        try:
            instances = [int(x) for x in args.instances.split(",") if x.strip()]
        except ValueError:
            print("asmc-bridge: --instances expects comma-separated integers", file=sys.stderr)
            return 2
    else:
        if args.vehicles < 1:
            print("asmc-bridge: --vehicles expects N >= 1", file=sys.stderr)
            return 2
        instances = list(range(base, base + args.vehicles))
    names = [x.strip() for x in args.names.split(",")] if args.names else None
    if names is not None and len(names) != len(instances):
        print(f"asmc-bridge: --names gives {len(names)} names for {len(instances)} vehicles", file=sys.stderr)
        return 2
    try:
        bridge = Bridge(cfg, instances, names)
    except OSError as e:
        print(f"asmc-bridge: cannot listen on udp {cfg['links']['host']}: {e.strerror or e}", file=sys.stderr)
        return 1
    except ValueError as e:
        print(f"asmc-bridge: {e}", file=sys.stderr)
        return 2

    def _stop(signum, frame):  # noqa: ARG001
        bridge.stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    for v in bridge.vehicles:
        print(f"asmc-bridge: {v.name} udp:{v.host}:{v.port} -> zenoh {bus.vehicle_root(v.name)}/**",
              file=sys.stderr, flush=True)
    bridge.start()
    try:
        bridge.serve()
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        for v in bridge.vehicles:
            print(v.stats_line(), file=sys.stderr, flush=True)
        bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
