"""`asmc-gcs record`: a vehicle's session from the bus, kept on disk.

- ``flight.tlog``: every frame of ``asmc/<v>/mav_raw/out`` in pymavlink's tlog format (the format of
  gcs/recorder.TlogWriter: 8-byte big-endian wall-clock microseconds, then the frame; the prefix is the
  bridge's reception time, the sample's attachment, or with ``clock="vehicle"`` the vehicle's own clock),
  readable by ``mavlogdump.py`` and MAVExplorer;
- ``<topic>.csv`` per state topic (attitude, altitude, ...): one row per sample, columns from the first sample
  with nested fields flattened (``channels.z.gain``, ``motors_norm.0``), plus ``recv_wall_s``;
- ``events.jsonl``: every event (status text, command results, state changes), one JSON object a line.

Files are flushed at least every 100 ms of wall time (the recording loop), the tlog also every 100 ms of
vehicle time (gcs.station.recorder.FlushClock: ATTITUDE ``time_boot_ms``, for vehicles faster than real time), so a
``kill -9`` of the recorder loses at most the last 100 ms; they are closed cleanly on Ctrl-C, SIGTERM or after
``duration``.
Zenoh callbacks only enqueue (gcs.station.client); the writing happens on the client's dispatcher thread.
"""

from __future__ import annotations

import csv
import json
import signal
import struct
import sys
import threading
import time
from pathlib import Path
from typing import Any

from gcs.station.recorder import CLOCKS, FlushClock, VehicleClock

FLUSH_S = 0.1


class RawTlogWriter:
    """Raw MAVLink frames in, tlog out (same bytes as gcs.station.recorder.TlogWriter writes for parsed messages),
    flushed on the same clock (100 ms of wall or of vehicle time, whichever first). ``clock`` "vehicle" stamps
    the frames with the vehicle's clock (gcs.station.recorder.VehicleClock) instead of the bridge's wall time."""

    def __init__(self, path: str | Path, clock: str = "wall"):
        if clock not in CLOCKS:
            raise ValueError(f"clock {clock!r}: expected one of {', '.join(CLOCKS)}")
        self.vehicle_clock = VehicleClock() if clock == "vehicle" else None
        self.path = Path(path)
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._lock = threading.Lock()
        self._clock = FlushClock()
        self.frames = 0
        self.bytes = 0

    def write_frame(self, frame: bytes, wall_us: int | None = None) -> None:
        with self._lock:
            if self._f.closed:
                return
            if self.vehicle_clock is not None:
                t = self.vehicle_clock.stamp_us(frame)
            else:
                t = int(time.time() * 1e6) if wall_us is None else int(wall_us)
            rec = struct.pack(">Q", t) + bytes(frame)
            self._f.write(rec)
            self.frames += 1
            self.bytes += len(rec)
            if self._clock.due(frame):
                self._f.flush()
                self._clock.flushed(frame)

    def on_raw(self, raw) -> None:
        """A gcs.station.client RawFrame subscription target."""
        self.write_frame(raw.frame, raw.wall_us)

    def flush(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                self._clock.flushed()

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()
                self._f.close()


def flatten(obj: Any, prefix: str = "", out: dict | None = None) -> dict:
    """Nested dicts and lists as one level: ``{"a": {"b": 1}, "c": [2, 3]}`` -> ``a.b, c.0, c.1``."""
    out = {} if out is None else out
    if isinstance(obj, dict):
        for k, v in obj.items():
            flatten(v, f"{prefix}{k}.", out)
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            flatten(v, f"{prefix}{i}.", out)
    else:
        out[prefix[:-1]] = obj
    return out


class TopicCsv:
    def __init__(self, path: Path):
        self.path = path
        self._f = open(path, "w", newline="")  # noqa: SIM115 - closed in close()
        self._w: csv.DictWriter | None = None
        self.rows = 0

    def write(self, sample: dict, recv_wall_s: float) -> None:
        row = flatten(sample)
        row["recv_wall_s"] = round(recv_wall_s, 6)
        if self._w is None:
            self._w = csv.DictWriter(self._f, fieldnames=list(row), extrasaction="ignore", restval="")
            self._w.writeheader()
        self._w.writerow(row)
        self.rows += 1

    def flush(self) -> None:
        if not self._f.closed:
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            self._f.close()


class Recorder:
    """Record one vehicle from the bus into a directory until ``close``."""

    def __init__(self, gs, vehicle: str, out_dir: str | Path, clock: str = "wall"):
        self.gs = gs
        self.vehicle = vehicle
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.tlog = RawTlogWriter(self.dir / "flight.tlog", clock)
        self._lock = threading.Lock()
        self.csvs: dict[str, TopicCsv] = {}
        self._events = open(self.dir / "events.jsonl", "w")  # noqa: SIM115 - closed in close()
        self.events = 0
        self._subs: list = []
        self._closed = False
        self.t0 = time.monotonic()

    def start(self) -> Recorder:
        gs, v = self.gs, self.vehicle
        self._subs.append(gs.raw_frames(v, self.tlog.on_raw))
        self._subs.append(gs.subscribe(v, "*", self._on_state, latest=False))
        self._subs.append(gs.events(v, self._on_event))
        return self

    def _on_state(self, u) -> None:
        with self._lock:
            if self._closed or not isinstance(u.data, dict):
                return
            w = self.csvs.get(u.topic)
            if w is None:
                name = u.topic.replace("/", "_")
                w = self.csvs[u.topic] = TopicCsv(self.dir / f"{name}.csv")
            w.write(u.data, u.received_wall_s)

    def _on_event(self, u) -> None:
        with self._lock:
            if self._closed:
                return
            self._events.write(json.dumps({**(u.data or {}), "recv_wall_s": round(u.received_wall_s, 6)}) + "\n")
            self.events += 1

    def flush(self) -> None:
        self.tlog.flush()
        with self._lock:
            for w in self.csvs.values():
                w.flush()
            if not self._events.closed:
                self._events.flush()

    def close(self) -> dict:
        for s in self._subs:
            s.close()
        with self._lock:
            self._closed = True
            for w in self.csvs.values():
                w.close()
            self._events.close()
        self.tlog.close()
        return self.summary()

    def summary(self) -> dict:
        return {"vehicle": self.vehicle, "dir": str(self.dir), "tlog": str(self.tlog.path),
                "frames": self.tlog.frames, "bytes": self.tlog.bytes, "events": self.events,
                "csv": {t: {"path": str(w.path), "rows": w.rows} for t, w in sorted(self.csvs.items())},
                "elapsed_s": round(time.monotonic() - self.t0, 3)}


def record(gs, vehicle: str, out_dir: str | Path, duration: float | None = None, quiet: bool = False,
           clock: str = "wall") -> dict:
    """Record until ``duration`` seconds passed, or Ctrl-C / SIGTERM; the summary. ``clock`` "vehicle" for a
    vehicle faster than real time (a lockstep `fly --bus`), so the tlog spans its simulated time."""
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda signum, frame: stop.set())
    rec = Recorder(gs, vehicle, out_dir, clock).start()
    if not quiet:
        until = f"for {duration:g} s" if duration is not None else "until Ctrl-C"
        print(f"asmc-gcs record: {vehicle} -> {rec.dir} {until}", file=sys.stderr, flush=True)
    end = None if duration is None else rec.t0 + duration
    try:
        while not stop.is_set():
            now = time.monotonic()
            if end is not None and now >= end:
                break
            stop.wait(FLUSH_S if end is None else max(0.0, min(FLUSH_S, end - now)))
            rec.flush()
    finally:
        summary = rec.close()
        for sig, h in old.items():
            signal.signal(sig, h)
    return summary
