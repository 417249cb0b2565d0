"""A tlog recorder: every MAVLink frame received on a UDP port, written as pymavlink's tlog format
(8-byte big-endian microsecond wall-clock timestamp, then the frame).

Nothing lost: the file reaches the disk every 100 ms of wall time *and* every 100 ms of vehicle time
(``time_boot_ms`` of the vehicle's ATTITUDE frames), whichever comes first, and on an idle socket too. Wall time
alone is not enough: a lockstep flight runs 40x faster than real time, so 100 ms of wall time would be four
seconds of flight in the buffer when the recording process is killed. A ``kill -9`` therefore loses at most
the frames of the last 100 ms of vehicle time (and a cut last frame, which ``mavlogdump.py`` skips).

The record prefix is wall time (``clock="wall"``, real-time sessions) or vehicle time (``clock="vehicle"``,
lockstep sessions: VehicleClock). A lockstep flight of 60 s passes in 1.5-3 s of wall time, so a wall-stamped
tlog would plot as a 3 s flight in MAVExplorer or PlotJuggler; stamped with the vehicle's own clock it spans
the simulated 60 s, anchored at the session's wall start so the absolute date stays meaningful.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path

from asmc_link.common.fastframe import split_frames
from asmc_link.common.mavio import RxStats, new_mav, parse_datagram, udp_socket

FLUSH_S = 0.1  # wall seconds
FLUSH_VEHICLE_MS = 100  # vehicle milliseconds (ATTITUDE.time_boot_ms)
_ATTITUDE_ID = 30
# messages whose first wire field is the vehicle's clock: id -> (bytes, microseconds per unit)
_TIME_FIELDS = {30: (4, 1000), 31: (4, 1000), 32: (4, 1000), 33: (4, 1000), 251: (4, 1000), 141: (8, 1)}
CLOCKS = ("wall", "vehicle")


def attitude_time_ms(frame: bytes) -> int | None:
    """``time_boot_ms`` of a raw MAVLink 2 ATTITUDE frame (its first payload field), else None: the
    vehicle's clock, read without parsing the frame, so the writers can flush on vehicle time."""
    if len(frame) >= 14 and frame[0] == 0xFD and frame[7] == _ATTITUDE_ID and frame[8] == 0 and frame[9] == 0:
        return int.from_bytes(frame[10:14], "little")
    return None


def vehicle_time_us(frame: bytes) -> int | None:
    """The vehicle's clock in a raw MAVLink 2 frame, microseconds: ``time_boot_ms`` of ATTITUDE,
    ATTITUDE_QUATERNION, LOCAL_POSITION_NED, GLOBAL_POSITION_INT, NAMED_VALUE_FLOAT, ``time_usec`` of ALTITUDE
    (each the payload's first field; MAVLink 2 trims trailing zero bytes, hence the padding); else None."""
    if len(frame) < 10 or frame[0] != 0xFD or frame[8] != 0 or frame[9] != 0:
        return None
    spec = _TIME_FIELDS.get(frame[7])
    if spec is None:
        return None
    size, scale = spec
    n = min(frame[1], size)
    return int.from_bytes(frame[10:10 + n].ljust(size, b"\0"), "little") * scale


class VehicleClock:
    """Tlog timestamps on the vehicle's clock: the session's wall start plus the vehicle time of the latest
    frame that carries it (frames without a time field get the latest one). Monotone: a vehicle that restarts
    (its clock goes back) continues from the last stamp."""

    def __init__(self, wall_start_s: float | None = None):
        self.offset_us = int((time.time() if wall_start_s is None else wall_start_s) * 1e6)
        self.last_vehicle_us: int | None = None
        self.last_us = self.offset_us

    def stamp_us(self, frame: bytes) -> int:
        tv = vehicle_time_us(frame)
        if tv is not None:
            if self.last_vehicle_us is not None and tv < self.last_vehicle_us:
                self.offset_us = self.last_us - tv  # restarted: carry on from where the log is
            self.last_vehicle_us = tv
            self.last_us = max(self.last_us, self.offset_us + tv)
        return self.last_us


class FlushClock:
    """When to flush: FLUSH_S of wall time or FLUSH_VEHICLE_MS of vehicle time since the last flush."""

    def __init__(self) -> None:
        self.wall = time.monotonic()
        self.vehicle_ms: int | None = None

    def due(self, frame: bytes) -> bool:
        tb = attitude_time_ms(frame)
        if tb is not None:
            if self.vehicle_ms is None or tb < self.vehicle_ms:  # first frame, or the vehicle restarted
                self.vehicle_ms = tb
            elif tb - self.vehicle_ms >= FLUSH_VEHICLE_MS:
                return True
        return time.monotonic() - self.wall >= FLUSH_S

    def flushed(self, frame: bytes | None = None) -> None:
        self.wall = time.monotonic()
        tb = attitude_time_ms(frame) if frame is not None else None
        if tb is not None:
            self.vehicle_ms = tb


class TlogWriter:
    """Frames in, tlog out; `write` takes whole pymavlink messages (their exact received bytes). ``clock``:
    "wall" stamps each frame with its reception time, "vehicle" with VehicleClock (lockstep sessions)."""

    def __init__(self, path: str | Path, clock: str = "wall"):
        if clock not in CLOCKS:
            raise ValueError(f"clock {clock!r}: expected one of {', '.join(CLOCKS)}")
        self._f = open(path, "wb")  # noqa: SIM115 - closed in close()
        self._clock = FlushClock()
        self.vehicle_clock = VehicleClock() if clock == "vehicle" else None
        self.frames = 0

    def write(self, msg, t_wall_s: float | None = None) -> None:
        self.write_frame(bytes(msg.get_msgbuf()), t_wall_s)

    def write_frame(self, frame: bytes, t_wall_s: float | None = None) -> None:
        """One frame's exact bytes (a parsed message's ``get_msgbuf()``, or a frame fastframe split off)."""
        if self.vehicle_clock is not None:
            t_us = self.vehicle_clock.stamp_us(frame)
        else:
            t_us = int((time.time() if t_wall_s is None else t_wall_s) * 1e6)
        self._f.write(struct.pack(">Q", t_us) + frame)
        self.frames += 1
        if self._clock.due(frame):
            self._f.flush()
            self._clock.flushed(frame)

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._clock.flushed()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


class UdpTlogRecorder:
    """Listens on host:port in a thread and records what arrives; `on_message` sees each message too."""

    def __init__(self, host: str, port: int, path: str | Path, on_message=None, clock: str = "wall"):
        self.sock = udp_socket(host, port)
        self.sock.settimeout(FLUSH_S)
        self.writer = TlogWriter(path, clock)
        self.mav = new_mav(255, 190)
        self.rx = RxStats()
        self.on_message = on_message
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="tlog-recorder", daemon=True)

    def start(self) -> UdpTlogRecorder:
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except TimeoutError:
                self.writer.flush()  # nothing arrived for FLUSH_S: what is buffered goes to disk
                continue
            except OSError:
                break
            now = time.time()
            frames = split_frames(data) if self.on_message is None else None
            if frames is not None:  # the common case: whole good frames, written as they came (fastframe)
                self.rx.datagrams += 1
                self.rx.frames += len(frames)
                for f in frames:
                    self.writer.write_frame(f, now)
                continue
            for m in parse_datagram(self.mav, data, self.rx):
                self.writer.write(m, now)
                if self.on_message is not None:
                    self.on_message(m)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.writer.close()
        self.sock.close()
