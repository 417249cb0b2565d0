"""The controller's face toward ground stations (docs/architecture.md, section 4): a generic MAVLink
autopilot (MAV_AUTOPILOT_GENERIC, MAV_TYPE_QUADROTOR, component 1) that MAVProxy, MAVSDK and QGroundControl talk
to. This module is the socket, signing, the bounded read, addressing, STATUSTEXT out and the composition of the
protocols (streams, commands, setpoints, parameters, services); the vehicle (autopilot, commander, failsafe)
decides everything, the link only reports what it heard and sends what the vehicle says.

One ephemeral UDP socket sends to the GCS port (QGC/MAVProxy, 14550), the API port (MAVSDK/MAVProxy programs,
14540+i; nothing of ours listens there, as in PX4 SITL) and the onboard port (the bridge, 14030+i: PX4's onboard
link), and to whoever else talks to it (up to MAX_PEERS senders of a valid frame); everything goes to all of
them. Telemetry is scheduled on vehicle time (the simulator's clock), so lockstep and real time give the same
stream per simulated second; with no sensor steps, HEARTBEAT and SYS_STATUS go on by the wall clock and requests
are still served. A flight-state change sends HEARTBEAT and EXTENDED_SYS_STATE at once (and HOME_POSITION after
arming); every autopilot event goes out as STATUSTEXT with the severity the autopilot gave it.
Input is bounded per control tick: the socket is read every 4th tick (every tick while a backlog is left), at
    most POLL_MAX_DATAGRAMS datagrams and POLL_BUDGET_S of wall time per read, so a flood of setpoints or
    parameter requests delays its own answers (kept in the socket buffer; `poll_deferred` counts the reads cut
    short) instead of the control loop. Commands, setpoints and requests for another sysid/compid are ignored
    and counted (SYS_STATUS errors_count4).
Signing (asmc_link/common/signing.py): with a key (links.signing_key_file, else the environment variable named by
    links.signing_key_env: 64 hex digits, or a passphrase hashed with SHA-256 like MAVProxy's `signing setup`),
    every frame out is signed (timestamp from the wall clock) and every frame in must be signed with the key,
    newer than the last of its stream (link id, sysid, compid), except the messages of links.signing_unsigned
    (default RADIO_STATUS; never a command, setpoint or PARAM_SET). Rejected frames are dropped and counted in
    SYS_STATUS errors_count3 (GCS bad frames) and by cause (unsigned, bad signature, replay, too old) in the
    controller's stats line (signing_*).
What QGroundControl needs (tests/interop/test_qgc_like.py follows its source; each request is resent at most 3
    times, 3 s apart, and everything is answered at once, so its initial connect never waits on a timeout):
    AUTOPILOT_VERSION by REQUEST_MESSAGE (or 520), PROTOCOL_VERSION by REQUEST_MESSAGE 300 (or 519), a definite non-
    ACCEPTED ACK for AVAILABLE_MODES (so QGC shows the modes as Custom:0x<FlightState>), COMPONENT_METADATA and
    COMPONENT_INFORMATION (no metadata: no FTP download follows), PARAM_REQUEST_LIST to component 0 with no gap over 3
    s, MISSION_COUNT with the mission_type asked for. Instruments: HEARTBEAT from component 1, SYS_STATUS,
    ATTITUDE_QUATERNION, ALTITUDE, GLOBAL_POSITION_INT, VFR_HUD, EXTENDED_SYS_STATE, HOME_POSITION (streams.py). QGC's
    generic firmware plugin arms and disarms (400) but offers no guided takeoff or land; 22 and 21 work when sent. """

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from typing import Any

from asmc_link.common import config as cfgmod
from asmc_link.common.fastframe import pack_message
from asmc_link.common.mavio import RxStats, kernel_drops, new_mav, parse_datagram, udp_socket
from asmc_link.common.protocol import FlightState
from asmc_link.common.signing import Signing
from asmc_link.onboard.autopilot import Autopilot
from asmc_link.onboard.commander import Commander
from asmc_link.onboard.mavlink import services
from asmc_link.onboard.mavlink.commands import CommandProtocol
from asmc_link.onboard.mavlink.mission import MissionProtocol
from asmc_link.onboard.mavlink.parameters import ParamProtocol
from asmc_link.onboard.mavlink.port import GCS_COMPONENT, M, Port
from asmc_link.onboard.mavlink.setpoints import SetpointProtocol
from asmc_link.onboard.mavlink.streams import LinkCounts, Streams
from asmc_link.onboard.mission_vehicle import MissionVehicle
from asmc_link.onboard.params import ParamTable

MAX_PEERS = 4
POLL_MAX_DATAGRAMS = 32  # per read in the control loop (with a backlog, every tick: 6400 datagrams/s at 200 Hz)
POLL_BUDGET_S = 0.0015  # and at most this much wall time per read (the control period is 5 ms)
IDLE_POLL_MAX_DATAGRAMS = 512  # without sensor steps there is no deadline to protect:
IDLE_POLL_BUDGET_S = 0.02  # read more per call (idle runs every 50 ms)
GCS_RCVBUF_BYTES = 1 << 20
STATUSTEXT_LEN = 50
POLL_EVERY_TICKS = 4


class GcsLink:
    """The GCS link of one vehicle: the only part of the MAVLink package the controller process talks to."""

    def __init__(self, cfg: dict, autopilot: Autopilot, hil: Any, wall_clock: Callable[[], float] = time.monotonic):
        ports = cfgmod.instance_ports(cfg)
        host = cfg["links"]["host"]
        self.cfg = cfg
        self.ap = autopilot
        self.hil = hil
        self.sysid = ports["sysid"]
        self._clock = wall_clock
        self.mav = new_mav(self.sysid, GCS_COMPONENT)
        self.signing = Signing.from_config(self.mav, cfg)  # None: no key; raises ConfigError for a bad one
        self.signed = self.signing is not None
        self.sock = udp_socket(host, 0)
        try:  # room for a burst while input is read at a bounded rate (see poll)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, GCS_RCVBUF_BYTES)
        except OSError:
            pass
        self.sock.setblocking(False)
        self.dests = [(host, ports["gcs_port"]), (host, ports["api_port"]), (host, ports["onboard_port"])]
        self.peers: list[tuple[str, int]] = []
        self.rx = RxStats()
        self.settings = autopilot.settings
        self.params = ParamTable(cfg["controller"]["type"], autopilot.controller, self.settings,
                                 autopilot.apply_settings)
        autopilot.apply_settings()
        home = cfg["links"].get("home", {})
        home_t = (float(home.get("latitude_deg", 0.0)), float(home.get("longitude_deg", 0.0)),
                  float(home.get("altitude_amsl_m", 0.0)))
        self.tick_stats: Any = None  # the control loop's timing (controller.TickStats), for SYS_STATUS load
        port = Port(self.mav, self._pack, self._send, self.statustext, wall_clock)
        self.port = port
        self.streams = Streams(port, autopilot.status, autopilot.prearm_ok, self._counts, home_t, self.sysid)
        self.streams.window_max_load = self._load
        self.streams.send_onboard = self._send_onboard
        self.commander = Commander(autopilot)
        self.commands = CommandProtocol(port, self.commander, self.streams, lambda: self._t_us, self._flush)
        self.setpoints = SetpointProtocol(port, self.commander, self._flush)
        self.parameters = ParamProtocol(port, self.params)
        self.mission = MissionProtocol(port, MissionVehicle(autopilot))  # (mission.py)
        mi = self.mission
        # message type -> (handler, addressed: dropped and counted unless for this sysid/compid)
        self._handlers: dict[str, tuple[Callable[[Any], None], bool]] = {
            "HEARTBEAT": (self._on_heartbeat, False),
            "COMMAND_LONG": (self.commands.on_command_long, True),
            "COMMAND_INT": (self.commands.on_command_int, True),
            "SET_ATTITUDE_TARGET": (self.setpoints.on_attitude_target, True),
            "SET_POSITION_TARGET_LOCAL_NED": (self.setpoints.on_position_target, True),
            "SET_POSITION_TARGET_GLOBAL_INT": (self.setpoints.on_position_target_global, True),
            "MANUAL_CONTROL": (self.setpoints.on_manual_control, False),  # (addressed by its `target` field)
            "PARAM_REQUEST_LIST": (self.parameters.on_request_list, True),
            "PARAM_REQUEST_READ": (self.parameters.on_request_read, True),
            "PARAM_SET": (self.parameters.on_set, True),
            "PING": (lambda m: services.on_ping(port, m), False),
            "TIMESYNC": (lambda m: services.on_timesync(port, m), False),
            # ---- the mission protocol (mission.py) ----
            "MISSION_REQUEST_LIST": (mi.on_request_list, True),
            "MISSION_COUNT": (mi.on_count, True),
            "MISSION_ITEM_INT": (mi.on_item, True),
            "MISSION_ITEM": (mi.on_item, True),
            "MISSION_REQUEST_INT": (mi.on_request, True),
            "MISSION_REQUEST": (mi.on_request, True),
            "MISSION_CLEAR_ALL": (mi.on_clear_all, True),
            "MISSION_SET_CURRENT": (mi.on_set_current, True),
            "MISSION_ACK": (mi.ack_received, True),
            # ---- end mission protocol ----
            "FILE_TRANSFER_PROTOCOL": (lambda m: services.on_ftp(port, m), True),
        }
        self._t_us = 0
        self._n = 0
        self._wall_sys = 0.0
        self._last_state = autopilot.status().state
        self._statustext_id = 0
        self.foreign_commands = 0
        self.poll_deferred = 0  # reads that stopped at POLL_MAX_DATAGRAMS / POLL_BUDGET_S with input waiting
        self._backlog = False

    @property
    def duplicate_commands(self) -> int:
        return self.commands.duplicate_commands

    @property
    def gcs_heartbeats(self) -> int:
        return self.ap.gcs_loss.heartbeats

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

    def _send_onboard(self, buf: bytes) -> None:
        """To the bridge's link alone (streams.Streams.emit_due: what PX4 sends only with a valid position)."""
        try:
            self.sock.sendto(buf, self.dests[2])
        except OSError:
            pass

    def _pack(self, msg: Any) -> bytes:
        if self.signing is not None:
            self.signing.refresh()  # the signing timestamp follows the wall clock
        return pack_message(self.mav, msg)  # pymavlink's frame, lean (fastframe); advances the sequence, signs

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT, in chunks with an id when longer than one message holds."""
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

    def _counts(self) -> LinkCounts:
        hil = self.hil
        hrx, grx, hst = hil.rx, self.rx, hil.stats
        lost = hst.lost + hst.out_of_order
        hk, gk = kernel_drops(hil.sock), kernel_drops(self.sock)  # receive buffer overflows (a file read, 1 Hz)
        strangers = getattr(hst, "strangers", 0)
        return LinkCounts(hrx.bad_frames + hrx.foreign_frames + strangers + hk, lost, hrx.datagrams + strangers + hk,
                          grx.bad_frames + gk, grx.foreign_frames, grx.datagrams + gk)

    def _load(self) -> int:
        ts = self.tick_stats
        return min(1000, int(1000 * ts.take_window_max() / ts.period_s)) if ts is not None else 0

    def _heartbeat(self, t_us: int) -> bytes:
        return self.streams.build(M.MAVLINK_MSG_ID_HEARTBEAT, t_us)[0]

    # ---- the control loop's hooks --------------------------------------------------------------------
    def on_tick(self, step: Any) -> None:
        """After each control step: the vehicle's failsafes, events, telemetry that is due, now and then the socket."""
        t_us = step.time_usec
        self._t_us = t_us
        streams = self.streams
        streams.stalled = False
        streams.sensors.on_step(step)
        ap = self.ap
        for e in ap.check_failsafes(t_us):  # the failsafe's own text first, the landing's events after
            self.statustext(e.text, e.severity)
        if ap.state is not self._last_state or ap.events:  # (the state alone: no snapshot)
            self._flush()
        if t_us >= streams.next_us:
            streams.emit_due(t_us)
        self.mission.on_tick(t_us)  # MISSION_ITEM_REACHED, MISSION_CURRENT (mission.py)
        self._n += 1
        if self._n % POLL_EVERY_TICKS == 0 or self._backlog:
            self.poll()
            if self._clock() - streams.heartbeat_wall_s >= 1.0:  # lockstep slower than real time: keep GCS links up
                self._send(self._heartbeat(t_us))

    def idle(self, wall_s: float) -> None:
        """No sensor steps: keep HEARTBEAT and SYS_STATUS alive on the wall clock and serve requests."""
        streams = self.streams
        streams.stalled = True
        if wall_s - streams.heartbeat_wall_s >= 1.0:
            self._send(self._heartbeat(self._t_us))
        if wall_s - self._wall_sys >= 1.0:
            self._wall_sys = wall_s
            self._send(streams.build(M.MAVLINK_MSG_ID_SYS_STATUS, self._t_us)[0])
        self.poll(IDLE_POLL_MAX_DATAGRAMS, IDLE_POLL_BUDGET_S)

    def _flush(self) -> None:
        """Flight-state change and autopilot events out now."""
        ap = self.ap
        st = ap.state  # (no snapshot unless the state changed: a flood of setpoints flushes after each one)
        if st is not self._last_state:
            was = self._last_state
            self._last_state = st
            t = self._t_us
            streams = self.streams
            self._send(self._heartbeat(t))
            self._send(streams.build(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, t)[0])
            if was == FlightState.DISARMED:
                self._send(streams.build(M.MAVLINK_MSG_ID_HOME_POSITION, t)[0])
        if ap.events:
            for e in ap.take_events():
                self.statustext(e.text, e.severity)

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
        self.setpoints.send_echo(self._t_us)
        self.mission.service()  # an upload's per-item timeout (mission.py)
        if self.parameters.streaming:
            self.parameters.stream()
        ap = self.ap
        if ap.state is not self._last_state or ap.events:  # (the state alone: no snapshot)
            self._flush()

    def handle(self, msg: Any, addr: Any = None) -> None:
        """One incoming message from a ground station (commands, setpoints, parameters, ...)."""
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == GCS_COMPONENT:
            return  # our own frames echoed back
        entry = self._handlers.get(msg.get_type())
        if entry is None:
            return
        handler, addressed = entry
        if addressed and not self._for_us(msg.target_system, msg.target_component):
            if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                self.foreign_commands += 1
            return
        handler(msg)

    def _for_us(self, target_system: int, target_component: int | None = 0) -> bool:
        if target_system in (0, self.sysid) and target_component in (0, GCS_COMPONENT, None):
            return True
        self.rx.foreign_frames += 1
        return False

    def _on_heartbeat(self, m: Any) -> None:
        if m.type == M.MAV_TYPE_GCS:
            self.ap.gcs_heartbeat(self._t_us)  # the vehicle's GCS-loss failsafe decides what it means

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
