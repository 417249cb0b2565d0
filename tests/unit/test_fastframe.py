"""The lean HIL frames (asmc_link/common/fastframe.py) are pymavlink's frames, byte for byte, both ways; and
whatever they do not know goes to pymavlink with the same result and the same counting."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from asmc_link.common.fastframe import Layout, LeanParser, layout, pack_message, split_frames
from asmc_link.common.mavio import RxStats, mavlink, new_mav, pack, parse_datagram

NAMES = ["HIL_SENSOR", "HIL_ACTUATOR_CONTROLS", "DISTANCE_SENSOR", "OPTICAL_FLOW", "ATT_POS_MOCAP",
         "HIL_STATE_QUATERNION", "BATTERY_STATUS"]


def _values(lay, rng: np.random.Generator, zero_tail: bool) -> dict:
    """Random field values (by name) that survive the wire: float32 floats, integers in their type's range."""
    cls = lay.msg_class
    out = {}
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))  # declaration order; array_lengths is in wire order
    for name, n in zip(cls.ordered_fieldnames, cls.array_lengths, strict=True):
        ftype = types[name]
        if ftype == "char":  # a string: printable ASCII up to the field's length
            out[name] = bytes(rng.integers(33, 127, size=int(rng.integers(1, max(n, 1), endpoint=True))).tolist())
            continue
        def one(ftype=ftype):
            if ftype == "float":
                return float(np.float32(rng.normal(0.0, 100.0)))
            if ftype == "double":
                return float(rng.normal(0.0, 100.0))
            bits = {"uint8_t": 8, "int8_t": 8, "uint16_t": 16, "int16_t": 16, "uint32_t": 32, "int32_t": 32,
                    "uint64_t": 64, "int64_t": 64}[ftype]
            lo, hi = (0, 2**bits - 1) if ftype.startswith("u") else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
            return int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if bits == 64 and lo == 0
                                    else np.int64)) if bits < 64 else int(rng.integers(0, 2**62))
        out[name] = [one() for _ in range(n)] if n else one()
    if zero_tail:  # trailing zero fields: MAVLink 2 cuts them off the payload
        for name in [f for f in cls.ordered_fieldnames[-3:] if types[f] != "char"]:
            out[name] = [0.0 if isinstance(v, float) else 0 for v in out[name]] if isinstance(out[name], list) \
                else (0.0 if isinstance(out[name], float) else 0)
    return out


def _wire(lay, values: dict) -> list:
    flat = []
    for name in lay.fieldnames:
        v = values[name]
        flat.extend(v if isinstance(v, list) else [v])
    return flat


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("zero_tail", [False, True])
def test_pack_is_pymavlinks_frame_and_parses_back(name: str, zero_tail: bool) -> None:
    rng = np.random.default_rng(7)
    lay = layout(name)
    ref_mav, lean_mav = new_mav(3, 158), new_mav(3, 158)
    ref_mav.seq = lean_mav.seq = 250  # crosses the wrap at 255
    rx = new_mav(3, 1)
    for _ in range(10):
        values = _values(lay, rng, zero_tail)
        want = pack(ref_mav, lay.msg_class(**values))
        got = lay.pack(lean_mav, *_wire(lay, values))
        assert got == want
        assert lean_mav.seq == ref_mav.seq and lean_mav.total_bytes_sent == ref_mav.total_bytes_sent
        (ref,) = parse_datagram(rx, want, RxStats())
        (lean,) = LeanParser(rx, NAMES).parse(got, RxStats())
        assert type(lean).__name__.startswith("Lean_")
        for f in lay.msg_class.fieldnames:
            assert getattr(lean, f) == getattr(ref, f), f
        assert (lean.get_type(), lean.get_srcSystem(), lean.get_srcComponent(), lean.get_seq(), lean.get_msgId()) \
            == (ref.get_type(), ref.get_srcSystem(), ref.get_srcComponent(), ref.get_seq(), ref.get_msgId())


def _datagram(mav) -> bytes:
    return (pack(mav, mav.distance_sensor_encode(1, 10, 400, 57, 0, 0, 25, 0))
            + pack(mav, mav.hil_sensor_encode(5000, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.25, 0.0,
                                              10.0, 25.0, 0x1FFF, 0)))


def _odd_datagrams() -> dict[str, bytes]:
    mav = new_mav(1, 158)
    good = _datagram(mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    v1 = mavlink.MAVLink(None, srcSystem=1, srcComponent=158)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    return {
        "empty": b"",
        "bad crc": bytes(bad_crc),
        "truncated": good[:-5],
        "trailing garbage": good + b"\x01\x02",
        "other message": good + pack(mav, mav.heartbeat_encode(6, 8, 0, 0, 0)),
        "mavlink 1": mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(v1, force_mavlink1=True),
    }


@pytest.mark.parametrize("case", list(_odd_datagrams()))
def test_anything_else_is_parsed_and_counted_by_pymavlink(case: str) -> None:
    data = _odd_datagrams()[case]
    want_stats, got_stats = RxStats(), RxStats()
    want = parse_datagram(new_mav(1, 1), data, want_stats)
    parser = LeanParser(new_mav(1, 1), NAMES)
    got = parser.parse(data, got_stats)
    assert [m.get_type() for m in got] == [m.get_type() for m in want]
    assert got_stats == want_stats
    assert parser.fallbacks == 1


def test_the_common_datagram_is_lean_with_the_same_counts() -> None:
    data = _datagram(new_mav(1, 158))
    want_stats, got_stats = RxStats(), RxStats()
    want = parse_datagram(new_mav(1, 1), data, want_stats)
    parser = LeanParser(new_mav(1, 1), NAMES)
    got = parser.parse(data, got_stats)
    assert parser.fallbacks == 0 and got_stats == want_stats
    assert [m.get_type() for m in got] == ["DISTANCE_SENSOR", "HIL_SENSOR"] == [m.get_type() for m in want]
    assert (got[0].time_boot_ms, got[1].time_usec) == (want[0].time_boot_ms, want[1].time_usec)


def test_a_signing_link_stays_pymavlinks() -> None:
    """Signed frames are made and checked by pymavlink: the lean path never bypasses a signature."""
    key = bytes(range(32))
    tx, rx = new_mav(1, 158), new_mav(1, 1)
    for m in (tx, rx):
        m.signing.secret_key = key
        m.signing.link_id = 0
    tx.signing.sign_outgoing = True
    lay = layout("HIL_ACTUATOR_CONTROLS")
    frame = lay.pack(tx, 123, 1, *([0.5] * 16), 129)
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
    parser = LeanParser(rx, NAMES)
    (m,) = parser.parse(frame, RxStats())
    assert m.time_usec == 123 and parser.fallbacks == 1
    unsigned = layout("HIL_ACTUATOR_CONTROLS").pack(new_mav(1, 158), 124, 1, *([0.5] * 16), 129)
    assert parser.parse(unsigned, RxStats()) == []  # pymavlink refuses an unsigned frame on a signed link


@pytest.mark.parametrize("zero_tail", [False, True])
def test_pack_message_is_pymavlinks_frame_for_every_message_of_the_dialect(zero_tail: bool) -> None:
    """pack_message (the GCS link's telemetry and the simulator's other HIL messages) against pymavlink's pack,
    for every message type of the common dialect, random values, the sequence number crossing its wrap; and a
    value its field cannot hold raises as pymavlink's pack does, without moving the sequence number."""
    rng = np.random.default_rng(11)
    ref_mav, lean_mav = new_mav(7, 1), new_mav(7, 1)
    ref_mav.seq = lean_mav.seq = 200
    classes = sorted(set(mavlink.mavlink_map.values()), key=lambda c: c.id)
    assert len(classes) > 200
    for cls in classes:
        lay = Layout(cls)
        for _ in range(3):
            values = _values(lay, rng, zero_tail)
            want = pack(ref_mav, cls(**values))
            assert pack_message(lean_mav, cls(**values)) == want, cls.msgname
            assert lean_mav.seq == ref_mav.seq and lean_mav.total_bytes_sent == ref_mav.total_bytes_sent
    bad = lean_mav.attitude_encode(2**40, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)  # time_boot_ms is a uint32
    seq = lean_mav.seq
    with pytest.raises(struct.error):
        pack(ref_mav, lean_mav.attitude_encode(2**40, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(struct.error):
        pack_message(lean_mav, bad)
    assert lean_mav.seq == seq


def test_split_frames_gives_the_bytes_pymavlink_parses_and_refuses_anything_odd() -> None:
    """The recorder's fast path: a datagram of several frames of any messages splits into exactly the frames
    pymavlink parses out of it (their get_msgbuf()); anything pymavlink would drop or count as bad, or that
    needs a key (signed), is None, so the caller hands it to pymavlink as before."""
    rng = np.random.default_rng(5)
    mav = new_mav(1, 1)
    classes = sorted(set(mavlink.mavlink_map.values()), key=lambda c: c.id)
    for _ in range(50):
        picks = [classes[int(i)] for i in rng.integers(0, len(classes), size=int(rng.integers(1, 8)))]
        data = b"".join(pack(mav, c(**_values(Layout(c), rng, bool(rng.integers(2))))) for c in picks)
        want = [bytes(m.get_msgbuf()) for m in parse_datagram(new_mav(255, 190), data, RxStats())]
        assert split_frames(data) == want and len(want) == len(picks)
    for case, data in _odd_datagrams().items():
        if case != "other message":  # (a HEARTBEAT is a known message: that datagram splits)
            assert split_frames(data) is None, case
    signer = new_mav(1, 1)
    signer.signing.secret_key, signer.signing.link_id, signer.signing.sign_outgoing = bytes(range(32)), 0, True
    assert split_frames(pack(signer, signer.heartbeat_encode(6, 8, 0, 0, 0))) is None
    unknown = bytearray(pack(mav, mav.heartbeat_encode(6, 8, 0, 0, 0)))
    unknown[7:10] = (0xFFFFFF).to_bytes(3, "little")  # no such message id
    assert split_frames(bytes(unknown)) is None


def test_the_lean_parser_decodes_every_message_of_the_dialect_as_pymavlink_does() -> None:
    """Every message type, strings (char[N], cut at the first NUL) and arrays included: the same field values,
    ids and frame bytes (get_msgbuf) as pymavlink's parse of the same frame."""
    rng = np.random.default_rng(13)
    mav = new_mav(4, 1)
    classes = sorted((c for c in set(mavlink.mavlink_map.values())  # (PROTOCOL_VERSION is mavio's own class)
                      if hasattr(mavlink, f"MAVLink_{c.msgname.lower()}_message")), key=lambda c: c.id)
    parser = LeanParser(new_mav(255, 190), [c.msgname for c in classes])
    for cls in classes:
        values = _values(Layout(cls), rng, False)
        frame = pack(mav, cls(**values))
        (ref,) = parse_datagram(new_mav(255, 190), frame, RxStats())
        (lean,) = parser.parse(frame, RxStats())
        assert type(lean).__name__.startswith("Lean_"), cls.msgname
        for f in cls.fieldnames:
            assert getattr(lean, f) == getattr(ref, f), (cls.msgname, f)
        assert lean.get_msgbuf() == bytes(ref.get_msgbuf()) and lean.get_seq() == ref.get_seq()
    assert parser.fallbacks == 0
