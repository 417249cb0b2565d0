"""pymavlink plumbing shared by every MAVLink endpoint: one parser per peer, one datagram at a time.

UDP keeps datagram boundaries, MAVLink's stream parser does not: a truncated frame at the end of one datagram
would otherwise swallow the start of the next. `parse_datagram` parses a whole datagram and then drops any
partial frame left in the parser, counting it, so a bad datagram never poisons a good one.
"""

from __future__ import annotations

import os
import socket
import struct
from dataclasses import dataclass, fields

from pymavlink.dialects.v20 import common as mavlink

HEADER_LEN_V1 = mavlink.HEADER_LEN_V1


# ---- what the generated dialect lacks ------------------------------------------------------------------------

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    """PROTOCOL_VERSION (300), which this pymavlink's generated dialects leave out (QGroundControl asks for it)."""

    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version, min_version, max_version, spec_version_hash, library_version_hash):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash, self.library_version_hash = list(spec_version_hash), list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(mav, self.crc_extra, self.unpacker.pack(
            self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash),
            force_mavlink1=force_mavlink1)


def register_protocol_version(dialect) -> None:
    """Teach a pymavlink dialect module (``common`` here at import; a mavutil connection's ``ardupilotmega`` in
    a test) to decode PROTOCOL_VERSION, so every parser of the project reads what the vehicle sends."""
    dialect.mavlink_map.setdefault(MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message)


register_protocol_version(mavlink)


def new_mav(sysid: int, compid: int) -> mavlink.MAVLink:
    """A MAVLink 2 encoder/parser that reports bad frames instead of raising."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.robust_parsing = True
    return mav


@dataclass
class RxStats:
    """What one endpoint received and dropped (all counters, never reset while the process lives)."""

    datagrams: int = 0
    frames: int = 0
    bad_frames: int = 0  # CRC errors, garbage, truncated frames, unknown message ids
    foreign_frames: int = 0  # valid frames from a system id we do not serve

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def pack(mav: mavlink.MAVLink, msg) -> bytes:
    """Encode (and sign, when signing is set up) one message and advance the sequence number, as
    `MAVLink.send` does; `msg.pack` alone would send every frame with the same sequence number."""
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(buf)
    return buf


def parse_datagram(mav: mavlink.MAVLink, data: bytes, stats: RxStats) -> list:
    """All good messages of one datagram; bad and partial frames are counted in `stats` and dropped."""
    stats.datagrams += 1
    if not data:  # an empty datagram carries no frame: a drop like any other
        stats.bad_frames += 1
        return []
    try:
        msgs = mav.parse_buffer(data) or []
    except Exception:  # pymavlink raises on some malformed input even in robust mode
        msgs = []
        stats.bad_frames += 1
    good = []
    for m in msgs:
        if m._type == "BAD_DATA" or m.get_msgId() < 0:
            stats.bad_frames += 1
        else:
            good.append(m)
    if mav.buf_index < len(mav.buf):  # a partial frame left behind: drop it
        stats.bad_frames += 1
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = HEADER_LEN_V1 + 2
    mav.have_prefix_error = False
    stats.frames += len(good)
    return good


def udp_socket(host: str, port: int) -> socket.socket:
    """A UDP socket bound to host:port (port 0 = any free port)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((host, port))
    return s


def kernel_drops(sock: socket.socket) -> int:
    """Datagrams the kernel dropped for this UDP socket because its receive buffer was full: the ``drops`` column
    of /proc/net/udp (Linux), found by the socket's inode; 0 where that is not available. A file read (tens of
    microseconds): call it at a low rate (SYS_STATUS, 1 Hz), not per datagram."""
    try:
        ino = str(os.fstat(sock.fileno()).st_ino).encode()
        with open("/proc/net/udp", "rb") as f:
            data = f.read()
    except (OSError, ValueError):
        return 0
    key = b" " + ino + b" "
    i = data.find(key)
    while i >= 0:
        start = data.rfind(b"\n", 0, i) + 1
        end = data.find(b"\n", i)
        p = data[start:end if end >= 0 else len(data)].split()
        if len(p) > 12 and p[9] == ino:
            return int(p[12])
        i = data.find(key, i + 1)
    return 0
