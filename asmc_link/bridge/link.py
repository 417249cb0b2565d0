"""The MAVLink client side of one vehicle: the UDP socket on ``links.onboard_port + i``, parsing with RxStats,
following the vehicle's address (a restarted vehicle is followed once its old address was quiet for
ADDR_HOLD_S; its ids from a second address meanwhile are a spoofer's and dropped), dropping other systems'
frames, sequence-number gaps, and sending (signed when there is a key) with our own sequence numbers."""

from __future__ import annotations

import collections
import socket
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

from asmc_link.common.fastframe import LeanParser
from asmc_link.common.mavio import RxStats, kernel_drops, mavlink, new_mav, udp_socket
from asmc_link.common.signing import Signing, key_from_config

GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
RCVBUF_BYTES = 4 << 20
ADDR_HOLD_S = 1.0  # a vehicle component's address is kept while it sent within this long (see _accept)
RECV_TIMEOUT_S = 0.2  # how often the receiver looks at its stop flag

# the controller's default telemetry streams (asmc_link/onboard/mavlink/streams.py DEFAULT_INTERVALS_US, plus
# MISSION_CURRENT): a datagram made only of these is parsed by fastframe.LeanParser instead of pymavlink's byte
# loop; any other datagram (a COMMAND_ACK, PARAM_VALUE, STATUSTEXT, MISSION_* that a query waits for, a signed or
# bad frame) goes to pymavlink whole, as before
LEAN_TYPES = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
              "GLOBAL_POSITION_INT", "ALTITUDE", "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW", "NAMED_VALUE_FLOAT",
              "VFR_HUD", "BATTERY_STATUS", "HOME_POSITION", "MISSION_CURRENT")

Address = tuple[str, int]
FrameFn = Callable[[Any, float], None]  # (message, wall time of the datagram in s)


def _ignore(*_args: Any) -> None:
    return None


class VehicleLink:
    """One vehicle's MAVLink link. The receiver thread (``run``) hands each frame of the vehicle to three
    callbacks, in this order: ``on_raw`` (every accepted frame), ``on_address`` (the vehicle's address was
    learned or changed: the new address and whether it is the first) and ``on_frame`` (after counting)."""

    def __init__(self, cfg: dict, instance: int, name: str, on_raw: FrameFn = _ignore,
                 on_address: Callable[[Address, bool], None] = _ignore, on_frame: FrameFn = _ignore):
        links = cfg["links"]
        self.name = name
        self.host = links["host"]
        self.port = links["onboard_port"] + instance
        self.expected_sysid = instance + 1
        self.on_raw = on_raw
        self.on_address = on_address
        self.on_frame = on_frame

        self.sock = udp_socket(self.host, self.port)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        except OSError:
            pass
        self.sock.settimeout(RECV_TIMEOUT_S)
        self.rx_mav = new_mav(0, 0)
        self.tx_mav = new_mav(int(cfg["zenoh"]["gcs_sysid"]), GCS_COMPID)
        # MAVLink 2 signing (asmc_link/common/signing.py), as the controller does it: sign what we send, and accept
        # from the vehicle only frames signed with the key (or of links.signing_unsigned)
        key = key_from_config(cfg)
        self.tx_signing = Signing.from_config(self.tx_mav, cfg, key=key) if key else None
        self.rx_signing = Signing.from_config(self.rx_mav, cfg, sign_outgoing=False, key=key) if key else None
        self.tx_lock = threading.Lock()
        self.rx = RxStats()
        # the telemetry lean (its messages carry their frame bytes for the raw stream); a link with a key, or any
        # other datagram, is pymavlink's (after rx_signing)
        self.parser = LeanParser(self.rx_mav, LEAN_TYPES)

        # the vehicle as learned from its frames
        self.addr: Address | None = None
        self.sysid: int | None = None
        self.compid: int | None = None
        self._last_seq: dict[tuple[int, int], int] = {}
        self._comp_addr: dict[tuple[int, int], tuple[Address, float]] = {}  # -> (address, last frame)
        self.spoofed_frames = 0  # the vehicle's ids from a second address (also counted in foreign_frames)
        self.seq_lost = 0
        self.seq_dup = 0
        self.msg_counts: collections.Counter = collections.Counter()
        self._rate_snaps: collections.deque = collections.deque()
        self.frame_rate_hz = 0.0
        self.msg_rates_hz: dict[str, float] = {}

    # ---- sending ---------------------------------------------------------------------------------------
    def send(self, msg: Any) -> bool:
        """Pack (signed if we have a key), count our sequence number, send to the vehicle; False if it has no
        address yet or the socket refused."""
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

    def send_heartbeat(self) -> None:
        """Our GCS HEARTBEAT (MAV_TYPE_GCS), which the vehicle's GCS failsafe watches."""
        self.send(self.tx_mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                               mavlink.MAV_STATE_ACTIVE))

    def signing_hint(self) -> str:
        """Why a signing vehicle may be ignoring us, for timeout messages ("" when that is not it)."""
        if self.rx_signing is None and self.rx_mav.signing.sig_count > 0:
            return ("; the vehicle signs its frames and this bridge has no signing key, so it ignores our "
                    "commands (links.signing_key_file or links.signing_key_env)")
        return ""

    @property
    def target(self) -> tuple[int, int]:
        """(target_system, target_component) of our requests: the vehicle's ids, or the expected ones."""
        return (self.sysid if self.sysid is not None else self.expected_sysid,
                self.compid if self.compid is not None else 1)

    # ---- receiving -------------------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> None:
        """The receiver loop until ``stop``: parse each datagram, hand the vehicle's frames on."""
        while not stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if stop.is_set():
                    return
                time.sleep(0.05)
                continue
            self.receive(data, addr, time.time())

    def receive(self, data: bytes, addr: Address, wall: float) -> None:
        """One datagram from ``addr`` received at ``wall``: parse it, hand each frame on."""
        mono = time.monotonic()
        for m in self.parser.parse(data, self.rx):
            try:
                self.handle(m, addr, wall, mono)
            except Exception as e:  # one odd message never stops the bridge
                print(f"asmc-bridge {self.name}: {m.get_type()}: {e!r}", file=sys.stderr, flush=True)

    def handle(self, m: Any, addr: Address, wall: float, mono: float) -> None:
        """One parsed frame from ``addr`` (its datagram received at ``wall`` and ``mono``, the wall and monotonic
        clocks): drop a stranger's, else raw, address, counters, then ``on_frame``."""
        if not self._accept(m, addr, mono):
            return
        comp = m.get_srcComponent()
        self.on_raw(m, wall)
        if self.addr != addr and comp == self.compid:
            first = self.addr is None
            self.addr = addr
            self.on_address(addr, first)
        seq_key = (m.get_srcSystem(), comp)
        seq = m.get_seq()
        last = self._last_seq.get(seq_key)
        if last is not None:
            gap = (seq - last - 1) % 256
            if gap == 255:
                self.seq_dup += 1
            elif gap:
                self.seq_lost += gap
        self._last_seq[seq_key] = seq
        self.msg_counts[m.get_type()] += 1
        self.on_frame(m, wall)

    def _accept(self, m: Any, addr: Address, now: float) -> bool:
        """Whether a frame is the vehicle's: the first non-GCS system heard is the vehicle; other systems'
        frames, and the vehicle's ids from a second live address, are counted and dropped."""
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        if self.sysid is None:
            if m.get_type() == "HEARTBEAT" and m.type == mavlink.MAV_TYPE_GCS:
                self.rx.foreign_frames += 1
                return False
            self.sysid, self.compid = src, comp
        if src != self.sysid:  # another system's frames are neither state nor the vehicle's raw stream
            self.rx.foreign_frames += 1
            return False
        # each component of the vehicle talks from one address: the same ids from another address while that
        # one is live (a spoofer, a stale twin) are dropped; a restarted vehicle is followed once it went quiet
        known = self._comp_addr.get((src, comp))
        if known is not None and known[0] != addr and now - known[1] < ADDR_HOLD_S:
            self.rx.foreign_frames += 1
            self.spoofed_frames += 1
            return False
        self._comp_addr[(src, comp)] = (addr, now)
        return True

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

    def status(self, mono: float) -> dict:
        """The status topic's ``link`` part (rates updated to ``mono``)."""
        self._update_rates(mono)
        return {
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
        }

    def signing_stats(self) -> dict:
        """``signing_*`` counters for the stats line ({} without a key)."""
        return self.rx_signing.stats.as_dict("signing_") if self.rx_signing is not None else {}

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
