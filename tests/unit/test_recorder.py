"""The UDP tlog recorder (gcs/station/recorder.py): datagrams of several frames (the controller sends a tick's
telemetry as one) are written frame by frame, byte for byte, on the vehicle's clock; a bad datagram is parsed by
pymavlink and its bad frame counted and dropped, as before the fast path. Real UDP on loopback."""

from __future__ import annotations

import socket
import struct
import time

from asmc_link.common.mavio import new_mav, pack
from gcs.station.recorder import UdpTlogRecorder
from gcs.testkit import free_udp_port


def _tlog(path) -> list[tuple[int, bytes]]:
    data, out, i = path.read_bytes(), [], 0
    while i < len(data):
        (t_us,) = struct.unpack(">Q", data[i:i + 8])
        n = 12 + data[i + 9]  # header 10 + payload + CRC 2 (unsigned MAVLink 2)
        out.append((t_us, data[i + 8:i + 8 + n]))
        i += 8 + n
    return out


def test_frames_of_a_datagram_are_recorded_each_and_a_bad_one_is_counted(tmp_path):
    mav = new_mav(1, 1)
    tick1 = [pack(mav, mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)),
             pack(mav, mav.altitude_encode(1_000_000, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5)),
             pack(mav, mav.heartbeat_encode(2, 0, 0, 0, 3))]
    tick2 = [pack(mav, mav.attitude_encode(1020, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))]
    bad = bytearray(pack(mav, mav.attitude_encode(1040, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    bad[-1] ^= 0xFF
    good_after_bad = pack(mav, mav.attitude_encode(1060, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    port = free_udp_port()
    rec = UdpTlogRecorder("127.0.0.1", port, tmp_path / "flight.tlog", clock="vehicle").start()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for d in (b"".join(tick1), b"".join(tick2), bytes(bad) + good_after_bad):
            tx.sendto(d, ("127.0.0.1", port))
        deadline = time.monotonic() + 10.0
        while rec.rx.datagrams < 3 and time.monotonic() < deadline:  # all three taken off the socket
            time.sleep(0.005)
    rec.stop()
    got = _tlog(tmp_path / "flight.tlog")
    assert [f for _, f in got] == [*tick1, *tick2, good_after_bad]
    assert rec.writer.frames == 5 and rec.rx.frames == 5 and rec.rx.bad_frames == 1
    t = [t_us for t_us, _ in got]  # vehicle clock: ATTITUDE's time_boot_ms, ALTITUDE's time_usec
    assert t[1] - t[0] == 0 and t[3] - t[0] == 20_000 and t[4] - t[0] == 60_000
