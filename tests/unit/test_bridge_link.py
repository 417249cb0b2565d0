"""The bridge's lean parse of the vehicle's telemetry (fastframe.LeanParser over bridge.link.LEAN_TYPES): a
datagram of the default streams, packed by pymavlink as the controller packs a tick's frames together, gives
the messages pymavlink gives, field by field, with the same ids, sequence numbers and frame bytes (what mav_raw/out
publishes); a datagram with anything else is pymavlink's whole."""

from __future__ import annotations

import pytest

from asmc_link.bridge.link import LEAN_TYPES
from asmc_link.common.fastframe import LeanMessage, LeanParser
from asmc_link.common.mavio import RxStats, mavlink, new_mav, pack, parse_datagram


def telemetry(mav: mavlink.MAVLink) -> list:
    """One message of each lean type, with values that show a shifted or truncated field."""
    return [
        mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, 209, 0x30000, 4),
        mav.sys_status_encode(1, 2, 3, 456, 11_900, 120, 87, 5, 6, 7, 8, 9, 10),
        mav.attitude_encode(1234, 0.1, -0.2, 3.0, 0.01, -0.02, 0.03),
        mav.attitude_quaternion_encode(1234, 1.0, 0.0, 0.0, 0.0, 0.1, 0.2, 0.3, [0.5, 0.0, 0.0, 0.5]),
        mav.local_position_ned_encode(1234, 1.5, -2.5, -0.5, 0.1, 0.2, -0.3),
        mav.global_position_int_encode(1234, 473_977_420, 85_455_940, 488_000, 500, 1, 2, 3, 18_000),
        mav.altitude_encode(1_234_000, 488.0, 488.0, 0.5, 0.5, 0.5, 0.4),
        mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, mavlink.MAV_LANDED_STATE_IN_AIR),
        mav.servo_output_raw_encode(1_234_000, 0, 1500, 1510, 1490, 1505, 0, 0, 0, 0, 1001, 0, 0, 0, 0, 0, 0, 1999),
        mav.named_value_float_encode(1234, b"PI_Z", 12.5),
        mav.named_value_float_encode(1234, b"D1_PSI", -0.25),
        mav.named_value_float_encode(1234, b"ABCDEFGHIJ", 7.0),  # all ten characters, no NUL
        mav.vfr_hud_encode(0.5, 0.5, 90, 42, 488.0, -0.1),
        mav.battery_status_encode(0, 0, 1, 0x7FFF, [3900] + [0xFFFF] * 9, 250, 12, -1, 80, 600, 1),
        mav.home_position_encode(473_977_420, 85_455_940, 488_000, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                 0.0, 0.0, 0.0, 1_000_000),
        mav.mission_current_encode(2, 5, mavlink.MISSION_STATE_ACTIVE),
    ]


def datagram(msgs: list, sysid: int = 1, compid: int = 1, seq0: int = 250) -> bytes:
    mav = new_mav(sysid, compid)
    mav.seq = seq0  # wraps within the datagram
    return b"".join(pack(mav, m) for m in msgs)


def assert_same(lean: list, ref: list) -> None:
    assert [m.get_type() for m in lean] == [m.get_type() for m in ref]
    for a, b in zip(lean, ref, strict=True):
        assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq(), a.get_msgId()) == \
            (b.get_srcSystem(), b.get_srcComponent(), b.get_seq(), b.get_msgId())
        assert bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())
        for name in b.get_fieldnames():
            assert getattr(a, name) == getattr(b, name), f"{b.get_type()}.{name}"


def test_every_lean_type_is_in_the_sample() -> None:
    assert sorted(m.get_type() for m in telemetry(new_mav(1, 1))) == sorted([*LEAN_TYPES, "NAMED_VALUE_FLOAT",
                                                                             "NAMED_VALUE_FLOAT"])


def test_a_telemetry_datagram_parses_as_pymavlink_parses_it() -> None:
    data = datagram(telemetry(new_mav(1, 1)))
    parser, stats = LeanParser(new_mav(0, 0), LEAN_TYPES), RxStats()
    lean = parser.parse(data, stats)
    ref_stats = RxStats()
    ref = parse_datagram(new_mav(0, 0), data, ref_stats)
    assert all(isinstance(m, LeanMessage) for m in lean) and parser.fallbacks == 0
    assert_same(lean, ref)
    assert stats == ref_stats
    names = [m.name for m in lean if m.get_type() == "NAMED_VALUE_FLOAT"]
    assert names == ["PI_Z", "D1_PSI", "ABCDEFGHIJ"]  # str as from pymavlink, its value the next field's


@pytest.mark.parametrize("other", ["command_ack", "statustext", "param_value"])
def test_a_datagram_with_anything_else_is_pymavlinks(other: str) -> None:
    mav = new_mav(1, 1)
    extra = {"command_ack": lambda: mav.command_ack_encode(400, 0),
             "statustext": lambda: mav.statustext_encode(4, b"Takeoff"),
             "param_value": lambda: mav.param_value_encode(b"ASMC_GAIN", 1.5, 9, 3, 0)}[other]()
    data = datagram([*telemetry(mav)[:3], extra])
    parser, stats = LeanParser(new_mav(0, 0), LEAN_TYPES), RxStats()
    msgs = parser.parse(data, stats)
    assert parser.fallbacks == 1 and not any(isinstance(m, LeanMessage) for m in msgs)
    assert_same(msgs, parse_datagram(new_mav(0, 0), data, RxStats()))
    assert stats.frames == 4 and stats.datagrams == 1


def test_a_bad_crc_is_counted_as_pymavlink_counts_it() -> None:
    data = bytearray(datagram(telemetry(new_mav(1, 1))[:3]))
    data[-1] ^= 0xFF  # the last frame's CRC
    stats, ref_stats = RxStats(), RxStats()
    msgs = LeanParser(new_mav(0, 0), LEAN_TYPES).parse(bytes(data), stats)
    ref = parse_datagram(new_mav(0, 0), bytes(data), ref_stats)
    assert [m.get_type() for m in msgs] == [m.get_type() for m in ref] == ["HEARTBEAT", "SYS_STATUS"]
    assert stats == ref_stats and stats.bad_frames >= 1
