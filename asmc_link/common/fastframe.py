"""Lean MAVLink 2 frames for the per-step HIL exchange (issue 15): pack and parse the few message types that
cross the simulator link every step without building pymavlink message objects or running its byte-by-byte
parser.

A frame here is exactly what pymavlink makes (tests/unit/test_fastframe.py checks it byte for byte, both ways):
``FD len incompat=0 compat=0 seq sysid compid msgid[3] payload crc16``, the payload packed in wire order with
pymavlink's own precomputed struct layout, trailing zero bytes cut (MAVLink 2 payload truncation, at least one
byte kept), the X.25 CRC (CRC-16/MCRF4XX, fastcrc as pymavlink uses it) over everything after the magic byte
plus the message's CRC extra. Everything else stays pymavlink's: a signed link (``mav.signing.sign_outgoing``)
packs with pymavlink, and a datagram with anything the lean parser does not know (another message, MAVLink 1,
a signed or bad frame, trailing bytes) is handed whole to ``mavio.parse_datagram``, which counts and drops
what is bad exactly as before. The speed-up is all in the common case; the odd case is unchanged.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable
from typing import Any

from fastcrc.crc16 import mcrf4xx

from asmc_link.common.mavio import RxStats, mavlink, pack, parse_datagram

MAGIC_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sysid, compid, msgid 0-15, msgid 16-23
_HEAD = struct.Struct("<BBBBBBHB")  # the same after the magic byte: what the parser reads
HEADER_LEN = _HEADER.size  # 10
CRC_LEN = 2


class LeanMessage:
    """A decoded frame with pymavlink's attribute names and the accessors this project uses (``_type``,
    ``get_type``, ``get_srcSystem``, ``get_srcComponent``, ``get_seq``, ``get_msgId``); arrays are lists, as in
    pymavlink. One subclass per message type (``Layout.cls``)."""

    __slots__ = ("_src_system", "_src_component", "_seq", "_msgbuf")
    _src_system: int
    _src_component: int
    _seq: int
    _msgbuf: bytes
    _type = "UNKNOWN"
    _msgid = -1  # not ``id``: HIL_SENSOR has a field of that name

    def get_type(self) -> str:
        return self._type

    def get_msgId(self) -> int:  # noqa: N802 - pymavlink's name
        return self._msgid

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._src_system

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._src_component

    def get_seq(self) -> int:
        return self._seq

    def get_msgbuf(self) -> bytes:
        """The frame's exact bytes, as received (a recorder or a raw stream passes them on)."""
        return self._msgbuf

    def __repr__(self) -> str:
        fields = ", ".join(f"{n} : {getattr(self, n)}" for n in self.__slots__ if not n.startswith("_"))
        return f"{self._type} {{{fields}}}"


class Layout:
    """One message type's wire layout, taken from pymavlink's generated class: struct, CRC extra, field order."""

    def __init__(self, msg_class: Any) -> None:
        self.msg_class = msg_class
        self.msgid: int = msg_class.id
        self.name: str = msg_class.msgname
        self.crc_extra = bytes([msg_class.crc_extra])
        self.struct: struct.Struct = msg_class.unpacker
        self.size: int = self.struct.size
        self.fieldnames: list[str] = list(msg_class.ordered_fieldnames)  # wire order
        wire_len = list(msg_class.array_lengths)  # in wire order, as ordered_fieldnames
        types = dict(zip(msg_class.fieldnames, msg_class.fieldtypes, strict=True))  # declaration order
        # (name, start, stop) in the unpacked tuple; stop -1: a scalar, -2: a string (char[N] unpacks as one item)
        self._slices: list[tuple[str, int, int]] = []
        i = 0
        for name, n in zip(self.fieldnames, wire_len, strict=True):
            if types[name] == "char":
                self._slices.append((name, i, -2))
                i += 1
            elif n:
                self._slices.append((name, i, i + n))
                i += n
            else:
                self._slices.append((name, i, -1))
                i += 1
        self.cls = type(f"Lean_{self.name}", (LeanMessage,),
                        {"__slots__": tuple(self.fieldnames), "_type": self.name, "_msgid": self.msgid})
        # the constructor from the unpacked tuple, generated once per type as namedtuple does: one assignment per
        # field (a list for an array) instead of a loop of setattr calls
        # (a string as pymavlink gives it: cut at its first NUL, ASCII)
        body = "".join(f"    m.{name} = v[{start}]\n" if stop == -1
                       else f"    m.{name} = v[{start}].split(b'\\0', 1)[0].decode('ascii', 'replace')\n" if stop == -2
                       else f"    m.{name} = list(v[{start}:{stop}])\n"
                       for name, start, stop in self._slices)
        namespace: dict[str, Any] = {}
        exec(f"def make(new, cls, v):\n    m = new(cls)\n{body}    return m\n", namespace)  # noqa: S102
        self._make = namespace["make"]
        self._msgid_lo = self.msgid & 0xFFFF
        self._msgid_hi = self.msgid >> 16

    def pack(self, mav: Any, *wire_values: Any) -> bytes:
        """One frame of this message from its field values in WIRE order (``fieldnames``; arrays flattened),
        with ``mav``'s system, component and sequence number, which it advances (as ``mavio.pack`` does). A
        signing link gets pymavlink's signed frame."""
        if mav.signing.sign_outgoing:
            return pack(mav, self.msg_class(**self._by_name(wire_values)))
        payload = self.struct.pack(*wire_values).rstrip(b"\0") or b"\0"
        seq = mav.seq
        head = _HEADER.pack(MAGIC_V2, len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent,
                            self._msgid_lo, self._msgid_hi)
        body = head[1:] + payload
        crc = mcrf4xx(body + self.crc_extra)
        mav.seq = (seq + 1) % 256
        mav.total_packets_sent += 1
        frame = head + payload + crc.to_bytes(2, "little")
        mav.total_bytes_sent += len(frame)
        return frame

    def _by_name(self, values: Any) -> dict[str, Any]:
        return {name: values[start] if stop < 0 else list(values[start:stop]) for name, start, stop in self._slices}

    def decode(self, payload: bytes) -> LeanMessage:
        """The message of a (possibly truncated) payload: zero bytes restored, then unpacked."""
        if len(payload) < self.size:
            payload = payload + bytes(self.size - len(payload))
        return self._make(object.__new__, self.cls, self.struct.unpack(payload))


_BY_CLASS: dict[type, tuple[Layout, Any]] = {}


def _wire_getter(cls: Any) -> Any:
    """A function of a message object giving its field values in wire order, arrays flattened, char arrays as
    the bytes pymavlink keeps for them (``_<name>_raw``): the argument list of the class's own generated
    ``pack``, built once per class as pymavlink's generator writes it."""
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    parts = []
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        if types[name] == "char":
            parts.append(f"m._{name}_raw")
        elif n:
            parts.extend(f"m.{name}[{k}]" for k in range(n))
        else:
            parts.append(f"m.{name}")
    namespace: dict[str, Any] = {}
    exec(f"def values(m):\n    return ({', '.join(parts)},)\n", namespace)  # noqa: S102
    return namespace["values"]


def pack_message(mav: Any, msg: Any) -> bytes:
    """``mavio.pack(mav, msg)`` byte for byte (tests/unit/test_fastframe.py), from the message's wire layout and
    fastcrc instead of pymavlink's header objects and CRC class: half the cost of every telemetry frame. It
    raises what pymavlink raises for a value its field cannot hold (struct.error, OverflowError), before the
    sequence number moves. A signing link packs with pymavlink."""
    if mav.signing.sign_outgoing:
        return pack(mav, msg)
    cls = type(msg)
    entry = _BY_CLASS.get(cls)
    if entry is None:
        entry = _BY_CLASS[cls] = (Layout(cls), _wire_getter(cls))
    lay, values = entry
    return lay.pack(mav, *values(msg))


_CRC_EXTRA: dict[int, bytes] = {}


def split_frames(data: bytes) -> list[bytes] | None:
    """The frames of a datagram of whole, unsigned MAVLink 2 frames of known messages with good CRCs, as the
    exact bytes they came in (what a tlog keeps, what ``parse_datagram`` would return as ``get_msgbuf()`` of
    each); None for anything else (empty, MAVLink 1, signed, an unknown id, a bad CRC, a cut frame, trailing
    bytes), which the caller hands to pymavlink to parse and count as before. For a recorder: no message
    objects, no byte-by-byte parser. The framing checks are LeanParser._lean's, written out again on purpose:
    one shared span finder costs the 200 Hz lean parse 0.85 us (13 %) per datagram, measured."""
    out: list[bytes] = []
    i, n = 0, len(data)
    if n == 0:
        return None
    extras = _CRC_EXTRA
    if not extras:
        extras.update({mid: bytes([cls.crc_extra]) for mid, cls in mavlink.mavlink_map.items()})
    while i < n:
        if data[i] != MAGIC_V2 or i + HEADER_LEN > n or data[i + 2]:  # incompat flags: signed
            return None
        end = i + HEADER_LEN + data[i + 1] + CRC_LEN
        extra = extras.get(data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16))
        if extra is None or end > n:
            return None
        if mcrf4xx(data[i + 1:end - 2] + extra) != data[end - 2] | (data[end - 1] << 8):
            return None
        out.append(data[i:end])
        i = end
    return out


def layout(name: str) -> Layout:
    """The Layout of a message of pymavlink's common dialect by its name (``"HIL_SENSOR"``)."""
    return Layout(getattr(mavlink, f"MAVLink_{name.lower()}_message"))


class LeanParser:
    """Parses datagrams made only of unsigned MAVLink 2 frames of the given types; anything else goes whole to
    ``mavio.parse_datagram`` (same messages, same counting in ``RxStats``)."""

    def __init__(self, mav: Any, names: Iterable[str]) -> None:
        self.mav = mav
        self.layouts: dict[int, Layout] = {lay.msgid: lay for lay in (layout(n) for n in names)}
        self.fallbacks = 0  # datagrams handed to pymavlink

    def parse(self, data: bytes, stats: RxStats) -> list:
        """The good messages of one datagram, as ``mavio.parse_datagram`` gives them (lean objects when lean). A
        link that checks signatures is always parsed by pymavlink."""
        msgs = self._lean(data) if self.mav.signing.secret_key is None else None
        if msgs is None:
            self.fallbacks += 1
            return parse_datagram(self.mav, data, stats)
        stats.datagrams += 1
        stats.frames += len(msgs)
        return msgs

    def _lean(self, data: bytes) -> list | None:
        out: list = []
        i, n = 0, len(data)
        layouts = self.layouts
        if n == 0:
            return None
        while i < n:
            if data[i] != MAGIC_V2 or i + HEADER_LEN > n:
                return None
            plen, incompat, _compat, seq, sysid, compid, id_lo, id_hi = _HEAD.unpack_from(data, i + 1)
            end = i + HEADER_LEN + plen + CRC_LEN
            lay = layouts.get(id_lo | (id_hi << 16))
            if incompat or lay is None or end > n or plen > lay.size:
                return None
            crc = data[end - 2] | (data[end - 1] << 8)
            if mcrf4xx(data[i + 1:end - 2] + lay.crc_extra) != crc:
                return None
            m = lay.decode(data[i + HEADER_LEN:end - 2])
            m._src_system, m._src_component, m._seq, m._msgbuf = sysid, compid, seq, data[i:end]
            out.append(m)
            i = end
        return out
