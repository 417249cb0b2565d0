"""The frames of one tick leave in as few datagrams as fit (streams.datagrams): PX4's and ArduPilot's UDP links
send several MAVLink frames per datagram, and every parser of the project and of MAVSDK/MAVProxy/QGC reads a
datagram as a byte stream. Order is kept, no datagram exceeds the limit unless one frame alone does."""

from __future__ import annotations

from asmc_link.common.mavio import RxStats, new_mav, pack, parse_datagram
from asmc_link.onboard.mavlink.streams import MAX_DATAGRAM_BYTES, datagrams


def _frames(n: int) -> list[bytes]:
    mav = new_mav(1, 1)
    return [pack(mav, mav.named_value_float_encode(i, b"x%d" % i, float(i))) for i in range(n)]


def test_frames_are_joined_in_order_and_every_one_parses_back():
    frames = _frames(7)
    out = datagrams(frames)
    assert len(out) == 1 and out[0] == b"".join(frames)
    msgs = parse_datagram(new_mav(255, 190), out[0], rx := RxStats())
    assert [m.value for m in msgs] == [float(i) for i in range(7)] and rx.bad_frames == 0


def test_datagrams_stay_under_the_limit_and_split_between_frames():
    frames = _frames(100)  # 100 x 30 bytes: more than one MTU
    out = datagrams(frames)
    assert len(out) > 1 and all(len(d) <= MAX_DATAGRAM_BYTES for d in out)
    assert b"".join(out) == b"".join(frames)
    got = [m.value for d in out for m in parse_datagram(new_mav(255, 190), d, RxStats())]
    assert got == [float(i) for i in range(100)]


def test_a_frame_longer_than_the_limit_goes_alone_and_nothing_is_sent_for_no_frames():
    frames = _frames(3)
    out = datagrams(frames, limit=len(frames[0]) - 1)
    assert out == frames
    assert datagrams([]) == []
